//! An openpi-compatible websocket policy server ([`server`]) and a Rust client of the same
//! protocol ([`RemotePolicy`]), over the wire format in [`protocol`].
//!
//! ```no_run
//! use std::sync::Arc;
//! use st_policy::{Policy, ReplayPolicy};
//! let factory: st_policy::PolicyFactory =
//!     Arc::new(|| Ok(Box::new(ReplayPolicy::new(vec![[0.0; 7]], 1)?) as Box<dyn Policy>));
//! st_serve::server::run_until_ctrl_c("127.0.0.1", 8000, factory, Default::default()).unwrap();
//! ```

pub mod client;
pub mod error;
pub mod protocol;
pub mod server;

pub use client::RemotePolicy;
pub use error::ServeError;
pub use server::{serve, ServerConfig};
