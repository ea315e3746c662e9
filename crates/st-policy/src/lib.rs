//! The `Policy` trait of the spatial-traces runtime and the policies behind it.
//!
//! A policy is stateful per episode (ST-VLA keeps the observation buffer of its traces), so episodes
//! are explicit: [`Policy::reset`] starts one, [`Policy::infer`] maps one observation to an action
//! chunk. Servers create one policy per connection through a [`PolicyFactory`].
//!
//! ```
//! use st_policy::{Policy, PolicyObservation, ReplayPolicy};
//! use st_core::Rgb8Image;
//! let mut p = ReplayPolicy::new(vec![[0.0; 7], [1.0; 7]], 1).unwrap();
//! let obs = PolicyObservation::new(Rgb8Image::new(4, 4), "put carrot on plate");
//! assert_eq!(p.infer(&obs).unwrap().actions, vec![[0.0; 7]]);
//! assert_eq!(p.infer(&obs).unwrap().actions, vec![[1.0; 7]]);
//! p.reset();
//! assert_eq!(p.infer(&obs).unwrap().actions, vec![[0.0; 7]]);
//! ```

pub mod error;
pub mod policy;
pub mod quantized;
pub mod replay;
pub mod stvla;

pub use error::PolicyError;
pub use policy::{
    ActionChunk, CancelFlag, Policy, PolicyFactory, PolicyMetadata, PolicyObservation,
};
pub use quantized::{ActionGrid, QuantizedPolicy};
pub use replay::ReplayPolicy;
pub use st_core::DepthSource;
pub use stvla::{StVlaConfig, StVlaModel, StVlaPolicy};
