//! Spatial Traces: observation buffer, point trackers, trace selection, traces drawn into depth
//! and onto RGB, and the per-episode `SpatialTraces` step pipeline (arXiv 2508.09032).

pub mod error;
pub mod tracker;

pub use error::TraceError;
pub use tracker::{PointTracker, Tracks};
