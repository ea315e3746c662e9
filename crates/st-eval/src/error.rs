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
}

/// Result alias of `st-eval`.
pub type Result<T, E = EvalError> = std::result::Result<T, E>;
