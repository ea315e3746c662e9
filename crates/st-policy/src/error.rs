//! The error type of `st-policy`.

/// What went wrong in a policy.
#[derive(Debug, thiserror::Error)]
pub enum PolicyError {
    /// The observation is not what the policy needs (a missing key, a wrong shape).
    #[error("bad observation: {0}")]
    BadObservation(String),
    /// The policy could not be built (a missing or malformed file).
    #[error("{0}")]
    Setup(String),
    /// The policy failed while computing actions.
    #[error("inference failed: {0}")]
    Inference(String),
}

/// Result alias of `st-policy`.
pub type Result<T, E = PolicyError> = std::result::Result<T, E>;
