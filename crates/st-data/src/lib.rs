//! Datasets: the Bridge RLDS/TFRecord reader, the project's episode store, training targets,
//! normalisation statistics and privileged object positions.
//!
//! - [`tfrecord`]: TFRecord framing with CRC-32C checks, streamed record by record.
//! - [`example`]: `tf.train.Example` as prost-derived structs.
//! - [`dataset`]: a TFDS folder (`dataset_info.json`, `features.json`, shard discovery).
//! - [`rlds`]: Bridge RLDS episodes (`bridge_dataset` 1.0.0, OXE `bridge` 0.1.0).
//! - [`targets`]: SpatialVLA's training targets from Bridge (drop first, binarise, deltas).
//! - [`stats`]: normalisation statistics in SpatialVLA's `statistics` JSON shape.
//! - [`store`]: the episode store the simulator records into and training reads from.
//! - [`privileged`]: object positions recorded for training-only auxiliary targets.
//!
//! ```
//! use st_data::store::sample_indices;
//! assert_eq!(sample_indices(10, 3, 0).unwrap(), sample_indices(10, 3, 0).unwrap());
//! ```

pub mod dataset;
pub mod error;
pub mod example;
pub mod privileged;
pub mod rlds;
pub mod stats;
pub mod store;
pub mod targets;
pub mod tfrecord;

pub use dataset::TfdsDataset;
pub use error::{DataError, RecordFault, Result};
pub use rlds::{RldsEpisode, RldsOptions, RldsReader};
pub use store::EpisodeStore;
