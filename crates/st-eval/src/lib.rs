//! Closed-loop evaluation of any [`st_policy::Policy`] in the `st-sim` simulator.
//!
//! [`closed_loop::run_episode`] drives one episode: each observation (RGB, depth, intrinsics,
//! the end-effector state and the expert state for the scripted policy) goes to the policy, its
//! raw actions pass through SimplerEnv's WidowX post-processing ([`st_sim::adapter::env_action`])
//! and are executed in order, and the episode is scored with the simulator's metrics.
//! [`run::run_eval`] runs many episodes in parallel, resumably, and writes `eval_info.json`, the
//! paper's table (`results.md`) and its bar chart (`chart.png`).
//! [`record`] records episodes (experts, or DAgger rollouts labelled by the reactive expert)
//! into an episode store for training.
//! [`shard`] splits a run over machines (`--shard K/N`) and merges the finished shards.

pub mod chart;
pub mod closed_loop;
pub mod error;
pub mod record;
pub mod report;
pub mod run;
pub mod scripted;
pub mod shard;
pub mod video;

pub use closed_loop::{policy_observation, run_episode};
pub use error::EvalError;
pub use report::{EpisodeResult, EvalInfo, Rates, TaskMetrics, TaskRates, TASK_GROUP};
pub use run::{run_eval, EvalPlan};
pub use scripted::ScriptedPolicy;
pub use shard::{merge, Shard};
