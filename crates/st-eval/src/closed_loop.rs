//! One closed-loop episode of a policy in the simulator.

use st_policy::{Policy, PolicyError, PolicyObservation};
use st_sim::adapter::env_action;
use st_sim::env::PrivilegedState;
use st_sim::expert::ExpertState;
use st_sim::rollout::{run_closed_loop, EpisodeRecord, OnStep};
use st_sim::{Env, Observation, SimError, Task};

use crate::error::{EvalError, Result};

/// The end-effector state `[x, y, z, roll, pitch, yaw, open]` in the base frame (Bridge's
/// proprioception: static x-y-z Euler angles, gripper openness 0..1).
#[must_use]
pub fn ee_state(obs: &Observation) -> [f32; 7] {
    let t = st_sim::math::from_pose(&obs.tcp_pose);
    let (r, p, y) = t.rotation.euler_angles();
    let v = t.translation.vector;
    let open = ((obs.qpos[6] - 0.015) / (0.037 - 0.015)).clamp(0.0, 1.0);
    [v.x, v.y, v.z, r, p, y, open].map(|x| x as f32)
}

/// What the policy sees of a simulator observation: image, depth, intrinsics, end-effector
/// state, instruction and the expert state (`observation/privileged`).
#[must_use]
pub fn policy_observation(obs: &Observation, state: &PrivilegedState) -> PolicyObservation {
    let mut po = PolicyObservation::new(obs.rgb.clone(), &obs.instruction);
    po.depth = Some(obs.depth.clone());
    po.intrinsics = Some(obs.intrinsics);
    po.state = Some(ee_state(obs).to_vec());
    po.privileged = Some(ExpertState::from_privileged(state).to_vec());
    po
}

/// Runs episode `episode_id` of `task` under `policy` (reset first) for the whole horizon.
pub fn run_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    task: Task,
    episode_id: usize,
    seed: u64,
    on_step: Option<OnStep<'_>>,
) -> Result<EpisodeRecord> {
    policy.reset();
    let mut failure: Option<PolicyError> = None;
    let mut controller =
        |obs: &Observation, s: &PrivilegedState| match policy.infer(&policy_observation(obs, s)) {
            Ok(chunk) => Ok((chunk.actions.iter().map(env_action).collect(), "")),
            Err(e) => {
                let msg = e.to_string();
                failure = Some(e);
                Err(SimError::Invalid(msg))
            }
        };
    let result = run_closed_loop(env, task, episode_id, seed, &mut controller, on_step);
    match (result, failure) {
        (_, Some(e)) => Err(EvalError::Policy(e)),
        (r, None) => Ok(r?),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use st_policy::ScriptedPolicy;
    use st_sim::rollout::run_expert;
    use st_sim::{AssetSource, EnvConfig};

    fn env(render: bool) -> Env {
        Env::new(EnvConfig {
            assets: AssetSource::Primitives,
            width: 64,
            height: 48,
            render,
            layouts: st_sim::LayoutSet::Canonical,
        })
        .unwrap()
    }

    #[test]
    fn scripted_policy_reproduces_the_expert_rollout() {
        let mut e = env(false);
        let want = run_expert(&mut e, Task::Carrot, 3, 0, None).unwrap();
        let got =
            run_episode(&mut e, &mut ScriptedPolicy::new(), Task::Carrot, 3, 0, None).unwrap();
        assert_eq!(got.steps.len(), want.steps.len());
        for (g, w) in got.steps.iter().zip(&want.steps) {
            for (a, b) in g.action.iter().zip(w.action) {
                assert!(
                    (a - b).abs() < 1e-6,
                    "step {}: {:?} vs {:?}",
                    g.t,
                    g.action,
                    w.action
                );
            }
        }
        assert_eq!(got.score, want.score);
    }

    #[test]
    fn a_failing_policy_is_reported_as_such() {
        let mut e = env(false);
        struct Broken;
        impl Policy for Broken {
            fn metadata(&self) -> st_policy::PolicyMetadata {
                ScriptedPolicy::new().metadata()
            }
            fn reset(&mut self) {}
            fn infer(
                &mut self,
                _: &PolicyObservation,
            ) -> std::result::Result<st_policy::ActionChunk, PolicyError> {
                Err(PolicyError::Inference("boom".into()))
            }
        }
        let err = run_episode(&mut e, &mut Broken, Task::Spoon, 0, 0, None).unwrap_err();
        assert!(matches!(err, EvalError::Policy(_)), "{err}");
        assert!(err.to_string().contains("boom"), "{err}");
    }
}
