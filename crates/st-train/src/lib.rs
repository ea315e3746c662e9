//! Training of ST-VLA models: LoRA fine-tuning of a base checkpoint as SpatialVLA does it
//! (rank 32 on every linear layer, AdamW, the same sample order for every model), and full
//! training of tiny models from scratch, on episodes of the project's episode store with Spatial
//! Traces computed by the same pipeline as at inference.
//!
//! - [`config`]: the run's settings ([`TrainConfig`], saved as `config.json`).
//! - [`data`]: episodes -> examples (prompt, target action ids, normalised targets), the split
//!   and the training statistics.
//! - [`model`]: the model with its trainable variables (full or LoRA).
//! - [`loss`]: cross-entropy on the action suffix, or MSE on the expected action.
//! - [`aux`]: the training-only auxiliary head on privileged object positions.
//! - [`optim`]: AdamW with savable state and gradient-norm clipping.
//! - [`trainer`]: the loop, the run directory, checkpoints, resume, validation.
//! - [`export`]: a trained run as an HF-layout checkpoint directory (adapters merged).
//! - [`plot`]: the loss-curve PNG.
//! - [`samples`]: training samples with Spatial Traces computed by `st-traces`, cached on disk.
//!
//! ```
//! use st_train::config::TrainConfig;
//! let c = TrainConfig { lr: 1e-3, warmup_steps: 2, ..TrainConfig::default() };
//! assert_eq!(c.lr_at(0, 10), 5e-4);
//! assert_eq!(st_train::trainer::epoch_order(5, 0, 1), st_train::trainer::epoch_order(5, 0, 1));
//! ```

pub mod aux;
pub mod config;
pub mod data;
pub mod error;
pub mod export;
pub mod loss;
pub mod model;
pub mod optim;
pub mod plot;
pub mod samples;
pub mod trainer;

pub use config::TrainConfig;
pub use error::{Result, TrainError};
pub use trainer::{RunOptions, Trainer};
