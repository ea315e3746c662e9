//! A fast simulator mirroring SimplerEnv's four WidowX Bridge tasks (spoon on towel, carrot on
//! plate, stack cubes, eggplant in basket): assets from a ManiSkill2_real2sim `data/` folder (or
//! primitives), rapier3d physics at 500 Hz, WidowX kinematics and the delta-EE controller at 5 Hz,
//! a z-buffer renderer of RGB, metric depth and segmentation with the real background photo,
//! SimplerEnv's metrics, scripted experts and replay of recorded actions.
//!
//! ```no_run
//! use st_sim::{Env, EnvConfig, Task};
//! let mut env = Env::new(EnvConfig::default())?;
//! let obs = env.reset(Task::Carrot, 3, 0)?;
//! let (obs, info) = env.step(&st_core::Action::from_array([0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 1.0]))?;
//! println!("{} {}x{} grasped={}", obs.instruction, obs.rgb.width, obs.rgb.height, info.flags.is_src_obj_grasped);
//! # Ok::<(), st_sim::SimError>(())
//! ```

pub mod adapter;
pub mod assets;
pub mod camera;
pub mod cooking;
pub mod diagnostics;
pub mod env;
pub mod error;
pub mod expert;
pub mod layouts;
pub mod mass;
pub mod math;
pub mod mesh;
pub mod metrics;
pub mod physics;
pub mod planes;
pub mod render;
pub mod robot;
pub mod rollout;
pub mod tasks;

pub use assets::AssetSource;
pub use env::{Env, EnvConfig, Observation, StepInfo};
pub use error::SimError;
pub use layouts::LayoutSet;
pub use metrics::{EpisodeScore, StepFlags};
pub use tasks::Task;
