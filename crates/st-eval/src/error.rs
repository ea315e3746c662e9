//! The error type of `st-eval`.

/// What went wrong during an evaluation.
#[derive(Debug, thiserror::Error)]
pub enum EvalError {
    /// The simulator failed.
    #[error(transparent)]
    Sim(#[from] st_sim::SimError),
    /// The policy failed.
    #[error("policy: {0}")]
    Policy(#[from] st_policy::PolicyError),
    /// An output could not be made (a video, a chart).
    #[error("{0}")]
    Output(String),
    /// A file could not be read or written.
    #[error("{path}: {message}")]
    File {
        /// The file.
        path: std::path::PathBuf,
        /// What went wrong.
        message: String,
    },
    /// An argument outside what is allowed.
    #[error("{0}")]
    Invalid(String),
    /// The output folder holds a run with other settings.
    #[error("{0}")]
    Mismatch(String),
    /// The episode store (recording).
    #[error(transparent)]
    Data(#[from] st_data::DataError),
    /// A core I/O error (atomic writes).
    #[error(transparent)]
    Core(#[from] st_core::CoreError),
}

/// Result alias of `st-eval`.
pub type Result<T, E = EvalError> = std::result::Result<T, E>;
