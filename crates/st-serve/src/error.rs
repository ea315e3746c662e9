//! The error type of `st-serve`.

/// What went wrong in the server or the client.
#[derive(Debug, thiserror::Error)]
pub enum ServeError {
    /// A message did not follow the protocol (bad msgpack, a missing key, a wrong dtype or shape).
    #[error("protocol: {0}")]
    Protocol(String),
    /// The policy failed.
    #[error(transparent)]
    Policy(#[from] st_policy::PolicyError),
    /// The server sent an error text frame.
    #[error("server error: {0}")]
    Remote(String),
    /// A server setting is unusable.
    #[error("server config: {0}")]
    Config(String),
    /// A socket or websocket failure.
    #[error("connection: {0}")]
    Connection(String),
}

/// Result alias of `st-serve`.
pub type Result<T, E = ServeError> = std::result::Result<T, E>;
