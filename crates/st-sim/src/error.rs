//! The error type of `st-sim`.

use std::path::PathBuf;

/// What went wrong in the simulator, always naming the input.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        source: std::io::Error,
    },
    /// An asset file exists but its content is not what was expected.
    #[error("{path}: {message}")]
    Asset {
        /// The file.
        path: PathBuf,
        /// What was wrong.
        message: String,
    },
    /// An asset the scene needs is missing from the assets folder.
    #[error("assets folder {root}: missing {what} ({path})")]
    MissingAsset {
        /// The assets folder.
        root: PathBuf,
        /// What is missing.
        what: String,
        /// The expected file.
        path: PathBuf,
    },
    /// A task name that is none of the four tasks.
    #[error("unknown task {0:?}: expected spoon, carrot, stack, eggplant or one of widowx_spoon_on_towel, widowx_carrot_on_plate, widowx_stack_cube, widowx_put_eggplant_in_basket")]
    UnknownTask(String),
    /// An episode id outside `0..24`.
    #[error("episode id {0} is out of range: expected 0..24")]
    EpisodeOutOfRange(usize),
    /// An action with a NaN or infinite component.
    #[error("action {index} has a non-finite component: {values:?}")]
    NonFiniteAction {
        /// Step index of the action.
        index: usize,
        /// The action's 7 values.
        values: [f32; 7],
    },
    /// A value or argument outside what is allowed.
    #[error("{0}")]
    Invalid(String),
    /// `step` was called before `reset`.
    #[error("the environment has no episode: call reset first")]
    NotReset,
    /// An error from `st-core` (image I/O).
    #[error(transparent)]
    Core(#[from] st_core::CoreError),
}

/// Result alias of `st-sim`.
pub type Result<T, E = SimError> = std::result::Result<T, E>;
