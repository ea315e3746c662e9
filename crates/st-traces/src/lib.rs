//! Spatial Traces: observation buffer, point trackers, trace selection, traces drawn into depth
//! and onto RGB, and the per-episode `SpatialTraces` step pipeline (arXiv 2508.09032).

pub mod buffer;
pub mod depth_render;
pub mod error;
pub mod grid;
pub mod lk;
pub mod pipeline;
pub mod rgb_render;
pub mod select;
pub mod tracker;

pub use error::TraceError;
pub use tracker::{PointTracker, Tracks};
pub use grid::{grid_queries, GridConfig};
pub use lk::{LkConfig, LucasKanade, StreamingLk};
