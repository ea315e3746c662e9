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

impl From<st_core::TrackError> for TraceError {
    fn from(e: st_core::TrackError) -> Self {
        match e {
            st_core::TrackError::Invalid(m) => Self::Invalid(m),
            st_core::TrackError::Failed { tracker, message } => Self::Tracker { tracker, message },
            st_core::TrackError::Core(e) => Self::Core(e),
        }
    }
}

impl From<TraceError> for st_core::TrackError {
    fn from(e: TraceError) -> Self {
        match e {
            TraceError::Tracker { tracker, message } => Self::Failed { tracker, message },
            TraceError::Core(e) => Self::Core(e),
            e @ (TraceError::SizeMismatch { .. } | TraceError::Invalid(_)) => {
                Self::Invalid(e.to_string())
            }
        }
    }
}
