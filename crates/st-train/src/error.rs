//! The error type of `st-train`: every variant names the file, setting or tensor it is about.

use std::path::PathBuf;

/// What went wrong while preparing data, training, checkpointing or exporting.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// A file or folder could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A JSON file could not be parsed or written.
    #[error("{path}: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// A training setting is invalid.
    #[error("training config: {0}")]
    Config(String),
    /// The data cannot be trained on (no samples, missing depth, ...).
    #[error("training data: {0}")]
    Data(String),
    /// A run directory or checkpoint is missing a file or inconsistent.
    #[error("run {dir}: {message}")]
    Run {
        /// The run (or checkpoint) directory.
        dir: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// The loss became NaN or infinite.
    #[error("step {step}: loss is {loss} (diverged; lower the learning rate)")]
    Diverged {
        /// Optimizer step.
        step: u64,
        /// The loss value.
        loss: f64,
    },
    /// From the model crate.
    #[error(transparent)]
    Model(#[from] st_model::ModelError),
    /// From the data crate.
    #[error(transparent)]
    Dataset(#[from] st_data::DataError),
    /// From candle's tensor operations.
    #[error("tensor operation: {0}")]
    Candle(#[from] candle_core::Error),
    /// From the core crate (image and atomic file I/O).
    #[error(transparent)]
    Core(#[from] st_core::CoreError),
}

impl TrainError {
    pub(crate) fn io(path: &std::path::Path, source: std::io::Error) -> Self {
        Self::Io {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Result alias of `st-train`.
pub type Result<T> = std::result::Result<T, TrainError>;
