//! The error type of `st-traces`.

/// What went wrong in `st-traces`, naming the input.
#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    /// Frames (or depth maps) that must share one size do not.
    #[error("{what}: expected {expected_w}x{expected_h}, got {got_w}x{got_h}")]
    SizeMismatch {
        /// Which input.
        what: String,
        /// Expected width.
        expected_w: usize,
        /// Expected height.
        expected_h: usize,
        /// Width given.
        got_w: usize,
        /// Height given.
        got_h: usize,
    },
    /// A parameter or input is not usable.
    #[error("{0}")]
    Invalid(String),
    /// A point tracker (for example a learned model) failed.
    #[error("tracker {tracker}: {message}")]
    Tracker {
        /// The tracker's name (`"cotracker3"`).
        tracker: String,
        /// What went wrong.
        message: String,
    },
    /// An error from `st-core` (file I/O, image decoding).
    #[error(transparent)]
    Core(#[from] st_core::CoreError),
}

/// Result alias of `st-traces`.
pub type Result<T, E = TraceError> = std::result::Result<T, E>;
