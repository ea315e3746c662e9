//! The error type of `st-core`.

use std::path::PathBuf;

/// What went wrong in `st-core`, always naming the input.
#[derive(Debug, thiserror::Error)]
pub enum CoreError {
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// An image file could not be decoded or encoded.
    #[error("{path}: {message}")]
    Image {
        /// The file.
        path: PathBuf,
        /// What failed.
        message: String,
    },
    /// A buffer had the wrong size for the stated dimensions.
    #[error("{what}: expected {expected} values for {width}x{height}, got {got}")]
    Size {
        /// Which buffer.
        what: &'static str,
        /// Width in pixels.
        width: usize,
        /// Height in pixels.
        height: usize,
        /// Expected number of values.
        expected: usize,
        /// Number of values given.
        got: usize,
    },
    /// A JSON file could not be parsed (or a value of it had the wrong type) or encoded.
    #[error("{path}: {}{message}", key_part(key))]
    Json {
        /// The file.
        path: PathBuf,
        /// The dotted key path of the bad value (empty for a syntax error).
        key: String,
        /// What was wrong.
        message: String,
    },
    /// A value was outside what is allowed.
    #[error("{0}")]
    Invalid(String),
}

/// "key `K`: " before a JSON error's message, when it names a key.
fn key_part(key: &str) -> String {
    if key.is_empty() {
        String::new()
    } else {
        format!("key `{key}`: ")
    }
}

/// Result alias of `st-core`.
pub type Result<T, E = CoreError> = std::result::Result<T, E>;
