//! The simulator's scripted expert as a policy: it plans from the privileged expert state that
//! `stvla sim` and `stvla eval` send with each observation (`observation/privileged`).

use st_sim::adapter::raw_action_of_yaw_only;
use st_sim::expert::{Expert, ExpertState, Params};
use st_sim::Task;

use st_policy::{ActionChunk, Policy, PolicyError, PolicyMetadata, PolicyObservation};

/// The scripted expert of `st-sim`, one raw action per call (Bridge's action space, like every
/// policy here: [`st_sim::adapter::env_action`] turns it into the simulator's).
#[derive(Clone, Debug, Default)]
pub struct ScriptedPolicy {
    expert: Option<Expert>,
}

impl ScriptedPolicy {
    /// A policy that plans at the first step of each episode.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }
}

impl Policy for ScriptedPolicy {
    fn metadata(&self) -> PolicyMetadata {
        PolicyMetadata {
            policy: "scripted".into(),
            action_horizon: 1,
            action_dim: 7,
            image_size: None,
            uses_depth: false,
        }
    }

    fn reset(&mut self) {
        self.expert = None;
    }

    fn infer(&mut self, obs: &PolicyObservation) -> Result<ActionChunk, PolicyError> {
        let v = obs.privileged.as_deref().ok_or_else(|| {
            PolicyError::BadObservation(
                "the scripted policy needs `observation/privileged` (the simulator's expert \
                 state, which `stvla sim run` and `stvla eval` send)"
                    .into(),
            )
        })?;
        let state = ExpertState::from_slice(v)
            .map_err(|e| PolicyError::BadObservation(format!("observation/privileged: {e}")))?;
        let expert = match &mut self.expert {
            Some(e) => e,
            None => {
                let task = Task::from_instruction(&obs.prompt).ok_or_else(|| {
                    PolicyError::BadObservation(format!(
                        "prompt {:?} is none of the four tasks' instructions ({})",
                        obs.prompt,
                        Task::ALL.map(Task::instruction).join("; ")
                    ))
                })?;
                self.expert
                    .insert(Expert::new(&state, Params::for_task(task)))
            }
        };
        let a = expert.act(&state.tcp_target_base);
        Ok(ActionChunk {
            actions: vec![raw_action_of_yaw_only(&a)],
        })
    }
}
