//! Closed-loop evaluation of any [`st_policy::Policy`] in the `st-sim` simulator.
//!
//! [`closed_loop::run_episode`] drives one episode: each observation (RGB, depth, intrinsics,
//! the end-effector state and the expert state for the scripted policy) goes to the policy, its
//! raw actions pass through SimplerEnv's WidowX post-processing ([`st_sim::adapter::env_action`])
//! and are executed in order, and the episode is scored with the simulator's metrics.

pub mod closed_loop;
pub mod error;

pub use closed_loop::{policy_observation, run_episode};
pub use error::EvalError;
