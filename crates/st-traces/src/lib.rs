//! Spatial Traces: observation buffer, point trackers, trace selection, traces drawn into depth
//! and onto RGB, and the per-episode `SpatialTraces` step pipeline (arXiv 2508.09032).

pub mod buffer;
pub mod demo;
pub mod depth_render;
pub mod error;
pub mod grid;
pub mod lk;
pub mod mode;
pub mod pipeline;
pub mod raster;
pub mod rgb_render;
pub mod select;
pub mod sheet;

pub use buffer::{BufferedFrame, ObservationBuffer};
pub use demo::{demo_sequence, DemoConfig, DemoFrame};
pub use depth_render::{draw_traces_into_depth, DepthRenderConfig, DepthVariant, TracedDepth};
pub use error::TraceError;
pub use grid::{grid_queries, GridConfig};
pub use lk::{LkConfig, LucasKanade, StreamingLk};
pub use mode::TraceMode;
pub use pipeline::{SpatialTraces, SpatialTracesConfig, StepOutput, TrackerMode};
pub use rgb_render::{draw_traces_rgb, RgbRenderConfig};
pub use select::{select_traces, ActivitySpan, NoTrace, SelectConfig, Selection, Trace};
pub use sheet::ContactSheet;
pub use st_core::tracker::{PointTracker, TrackError, Tracks};
