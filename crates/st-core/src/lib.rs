//! Shared types of the spatial-traces runtime.
//!
//! Everything that crosses a crate boundary lives here: 8-bit RGB images, metric depth maps,
//! pinhole intrinsics, rigid poses, the 7-D end-effector action, episodes, the depth-estimator
//! and point-tracker traits, plus image and JSON file I/O with errors that name the file.
//!
//! ```
//! use st_core::{DepthMap, Intrinsics, Rgb8Image};
//! let rgb = Rgb8Image::new(4, 3);
//! let depth = DepthMap::filled(4, 3, 1.5);
//! assert_eq!(rgb.pixel(0, 0), [0, 0, 0]);
//! assert_eq!(depth.get(3, 2), 1.5);
//! let k = Intrinsics::new(100.0, 100.0, 2.0, 1.5).scaled(2.0, 2.0);
//! assert_eq!(k.fx, 200.0);
//! ```

pub mod action;
pub mod depth;
pub mod digest;
pub mod episode;
pub mod error;
pub mod font;
pub mod geometry;
pub mod image;
pub mod io;
pub mod json;
pub mod progress;
pub mod random;
pub mod tracker;

pub use action::Action;
pub use depth::{DepthEstimator, DepthSource, ObservationDepth};
pub use episode::{Episode, EpisodeMeta, Metric, Step};
pub use error::CoreError;
pub use geometry::{Intrinsics, Pose};
pub use image::{DepthMap, GrayImage, Rgb8Image};
pub use tracker::{PointTracker, TrackError, Tracks};
