//! Candle models of ST-VLA: the SigLIP vision tower, Gemma2, the Ego3D position encoder and
//! the SpatialVLA / ST-VLA composition (plus plain PaliGemma2), SpatialVLA's action tokenizer
//! and chunk ensembler, ZoeDepth (metric depth from RGB, as inside SpatialVLA) and loading of HF
//! checkpoint directories (single or sharded safetensors, memory-mapped, f32/bf16/f16). The depth
//! map entering Ego3D is an input, so ST-VLA's traced depth is simply passed in place of the raw
//! one; [`ZoeDepthEstimator`] makes that depth from RGB when the observation has none.
//!
//! ```
//! use st_model::config::SpatialVlaConfig;
//! use st_model::init::tensor_shapes;
//! let shapes = tensor_shapes(&SpatialVlaConfig::tiny()).unwrap();
//! assert_eq!(shapes["spatial_embed_tokens.weight"], vec![8194, 64]);
//! ```

pub mod act;
pub mod action_tokenizer;
pub mod bins;
pub mod byte_tokenizer;
pub mod checkpoint;
pub mod config;
pub mod cotracker;
pub mod depth;
pub mod device;
pub mod ensemble;
pub mod error;
pub mod hub;
pub mod init;
pub mod inputs;
pub mod interp;
pub mod lora;
pub mod models;
pub mod ops;
pub mod preprocess;
pub mod processor;
pub mod prompt;
pub mod vmath;

pub use checkpoint::{Checkpoint, LoadOptions};
pub use config::SpatialVlaConfig;
pub use depth::ZoeDepthEstimator;
pub use device::{DeviceChoice, Precision};
pub use error::{ModelError, Result};
pub use models::spatialvla::{ModelInputs, SpatialVla};

pub use candle_core;
pub use candle_nn;
