//! One closed-loop episode of a policy in the simulator.

use st_policy::{Policy, PolicyError, PolicyObservation};
use st_sim::adapter::env_action;
use st_sim::env::PrivilegedState;
use st_sim::expert::{ExpertState, ReactiveExpert};
use st_sim::rollout::{run_closed_loop, run_labelled, EpisodeRecord, Gaussian, OnStep};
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
    let mut controller = |obs: &Observation, s: &PrivilegedState| {
        let chunk = infer(policy, obs, s, &mut failure)?;
        Ok((chunk.iter().map(env_action).collect(), ""))
    };
    let result = run_closed_loop(env, task, episode_id, seed, &mut controller, on_step);
    policy_failure_first(result, failure)
}

/// The policy's raw actions for the observation; a failure is kept in `failure` (the simulator's
/// loop sees a [`SimError`] that stops it).
fn infer(
    policy: &mut dyn Policy,
    obs: &Observation,
    s: &PrivilegedState,
    failure: &mut Option<PolicyError>,
) -> st_sim::error::Result<Vec<[f32; 7]>> {
    match policy.infer(&policy_observation(obs, s)) {
        Ok(chunk) => Ok(chunk.actions),
        Err(e) => {
            let msg = e.to_string();
            *failure = Some(e);
            Err(SimError::Invalid(msg))
        }
    }
}

/// The episode, or the policy's error when the policy stopped it.
fn policy_failure_first(
    result: st_sim::error::Result<EpisodeRecord>,
    failure: Option<PolicyError>,
) -> Result<EpisodeRecord> {
    match (result, failure) {
        (_, Some(e)) => Err(EvalError::Policy(e)),
        (r, None) => Ok(r?),
    }
}

/// Runs episode `episode_id` of `task` with DAgger's mixture (Ross, Gordon, Bagnell 2011): at
/// each step the reactive expert ([`ReactiveExpert`]) labels the state, and the action sent is
/// the expert's with probability `beta` and the policy's (the first of its chunk) otherwise.
/// Every step's [`st_sim::rollout::StepRecord::label`] is the expert's action, so the visited
/// states become expert-labelled training samples. The mixture is drawn from `seed` and
/// `episode_id`: equal inputs (and a deterministic policy) give bit-identical episodes.
pub fn run_dagger_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    task: Task,
    episode_id: usize,
    seed: u64,
    beta: f64,
    on_step: Option<OnStep<'_>>,
) -> Result<EpisodeRecord> {
    if !(0.0..=1.0).contains(&beta) {
        return Err(EvalError::Invalid(format!(
            "beta (the expert's share of the executed actions) must be in 0..1, got {beta}"
        )));
    }
    policy.reset();
    let expert = ReactiveExpert::new(task);
    let mut coin = Gaussian::for_episode(seed, episode_id, 0xD1B5_4A32_D192_ED03);
    let mut failure: Option<PolicyError> = None;
    let mut controller = |obs: &Observation, s: &PrivilegedState| {
        let (a, phase) = expert.act(s);
        let label = a.to_array();
        if coin.uniform() <= beta {
            return Ok((label, label, phase));
        }
        let chunk = infer(policy, obs, s, &mut failure)?;
        let first = chunk
            .first()
            .map(env_action)
            .ok_or_else(|| SimError::Invalid("the policy returned an empty action chunk".into()))?;
        Ok((first.to_array(), label, "policy"))
    };
    let result = run_labelled(env, task, episode_id, seed, &mut controller, on_step);
    policy_failure_first(result, failure)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ScriptedPolicy;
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

    /// A policy that always asks for the same raw action.
    struct Still;
    impl Policy for Still {
        fn metadata(&self) -> st_policy::PolicyMetadata {
            ScriptedPolicy::new().metadata()
        }
        fn reset(&mut self) {}
        fn infer(
            &mut self,
            _: &PolicyObservation,
        ) -> std::result::Result<st_policy::ActionChunk, PolicyError> {
            Ok(st_policy::ActionChunk {
                actions: vec![[0.0, 0.0, 0.005, 0.0, 0.0, 0.0, 1.0]],
            })
        }
    }

    #[test]
    fn dagger_episodes_label_the_learners_states_with_the_expert() {
        let mut e = env(false);
        // beta 0: the learner acts at every step, the expert labels every state.
        let learner =
            run_dagger_episode(&mut e, &mut Still, Task::Carrot, 1, 0, 0.0, None).unwrap();
        assert!(!learner.score.success);
        let sent = env_action(&[0.0, 0.0, 0.005, 0.0, 0.0, 0.0, 1.0]);
        assert!(learner.steps.iter().all(|s| s.action == sent.to_array()));
        assert!(learner.steps.iter().all(|s| s.phase == "policy"));
        let labels: Vec<[f32; 7]> = learner.steps.iter().map(|s| s.label.unwrap()).collect();
        assert!(labels.iter().any(|l| l[..3] != sent.to_array()[..3]));
        // beta 1: the expert acts, and solves the episode.
        let expert = run_dagger_episode(&mut e, &mut Still, Task::Carrot, 1, 0, 1.0, None).unwrap();
        assert!(expert.score.success);
        assert!(expert.steps.iter().all(|s| s.label == Some(s.action)));
        // A mixture: both act, and the same seed gives the same episode.
        let a = run_dagger_episode(&mut e, &mut Still, Task::Carrot, 1, 3, 0.5, None).unwrap();
        let b = run_dagger_episode(&mut e, &mut Still, Task::Carrot, 1, 3, 0.5, None).unwrap();
        assert_eq!(a.steps, b.steps);
        let by_policy = a.steps.iter().filter(|s| s.phase == "policy").count();
        assert!(
            by_policy > 10 && by_policy < 50,
            "{by_policy} of 60 by the policy"
        );
        let err =
            run_dagger_episode(&mut e, &mut Still, Task::Carrot, 1, 0, 1.5, None).unwrap_err();
        assert!(err.to_string().contains("beta"), "{err}");
    }
}
