//! What the tests and benchmarks of the workspace share, kept out of the libraries (a
//! dev-dependency only): [`shared`] finds the team's read-only real data and skips (or, in CI,
//! fails) a test without it, and [`python_with`] the Python peers; [`cpu`] has the CPU-time clocks the benchmarks report.

pub mod cpu;
pub mod shared;

pub use shared::{python_with, shared_data, shared_root, shared_spec, skip, unavailable};
