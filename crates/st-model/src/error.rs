//! The error type of `st-model`: every variant names the file, tensor or key that was wrong.

use std::path::PathBuf;

/// Errors of model construction, checkpoint loading and inference.
#[derive(Debug, thiserror::Error)]
pub enum ModelError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// A JSON file could not be parsed or a key had the wrong type.
    #[error("{path}: key `{key}`: {message}")]
    Json {
        /// The file.
        path: PathBuf,
        /// The dotted key path (empty for a syntax error at the top level).
        key: String,
        /// What was wrong.
        message: String,
    },
    /// A configuration value is inconsistent or unsupported.
    #[error("config: {0}")]
    Config(String),
    /// A device or precision cannot be used (`--device`, `--dtype`, GPU memory).
    #[error("{0}")]
    Device(String),
    /// A safetensors file is unreadable or truncated.
    #[error("{path}: not a valid safetensors file: {message}")]
    Safetensors {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// A checkpoint tensor is missing, or has the wrong shape or dtype.
    #[error("checkpoint {dir}: {message}")]
    Checkpoint {
        /// The checkpoint directory.
        dir: PathBuf,
        /// What was wrong, naming the tensor.
        message: String,
    },
    /// A model input has the wrong shape, dtype or content.
    #[error("input `{name}`: {message}")]
    Input {
        /// The input tensor.
        name: String,
        /// What was expected.
        message: String,
    },
    /// The tokenizer failed to load or encode.
    #[error("tokenizer {path}: {message}")]
    Tokenizer {
        /// The tokenizer file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// An action or token id is out of range.
    #[error("action tokenizer: {0}")]
    Action(String),
    /// An error from candle's tensor operations.
    #[error("tensor operation: {0}")]
    Candle(#[from] candle_core::Error),
    /// An error from the shared core crate (image I/O, atomic writes).
    #[error(transparent)]
    Core(#[from] st_core::CoreError),
}

/// Result alias of `st-model`.
pub type Result<T> = std::result::Result<T, ModelError>;
