//! Recording episodes into an episode store (`stvla sim record`): the scripted experts (plan,
//! DART-style noisy, reactive from perturbed starts) or a learner's rollouts labelled by the
//! reactive expert (DAgger), each visited state stored with its frame, depth, end-effector
//! state, the label, the simulator's flags and the objects' positions (training-only auxiliary
//! targets). A rerun skips the episodes the store already holds with the same settings.

use std::path::PathBuf;

use st_core::episode::{Episode, EpisodeMeta, Metric, Step};
use st_data::EpisodeStore;
use st_policy::Policy;
use st_sim::rollout::{
    run_expert, run_noisy_expert, run_reactive_expert, EpisodeRecord, StepRecord,
};
use st_sim::{Env, Task};

use crate::closed_loop::{ee_state, run_dagger_episode};
use crate::error::Result;

/// Who acts in the recorded episodes.
pub enum Recorder<'a> {
    /// The reference rollouts' expert, planned from the settled poses.
    Plan,
    /// The plan expert with Gaussian noise (metres, per axis) on its executed translations; the
    /// stored actions are its clean ones (DART-style data).
    Noisy {
        /// The noise's standard deviation in metres.
        action_noise: f64,
    },
    /// The reactive expert (acts from the current state), after this many random actions.
    Reactive {
        /// Random actions before the expert takes over (stored with the expert's labels).
        perturb_steps: usize,
    },
    /// DAgger: the learner acts (each step the expert's action with probability `beta`), every
    /// visited state labelled by the reactive expert.
    Dagger {
        /// The learner.
        policy: &'a mut dyn Policy,
        /// What to call it in the episodes' metadata (its checkpoint or address).
        name: String,
        /// The expert's share of the executed actions, 0..1.
        beta: f64,
    },
}

/// What to record.
pub struct RecordPlan {
    /// The tasks, each with every episode id.
    pub tasks: Vec<Task>,
    /// Episode ids (layouts of the environment's layout set).
    pub episodes: Vec<usize>,
    /// Seed recorded with each episode (and driving its randomness).
    pub seed: u64,
    /// The episode store (created if missing, appended to otherwise).
    pub out: PathBuf,
    /// Store the depth maps.
    pub depth: bool,
    /// Store only the episodes that succeeded.
    pub only_successful: bool,
}

/// What a recording did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct RecordSummary {
    /// Episodes run (not counting the skipped ones).
    pub ran: usize,
    /// Episodes written into the store.
    pub stored: usize,
    /// Episodes skipped because the store already held them.
    pub skipped: usize,
    /// Episodes run that succeeded.
    pub n_success: usize,
    /// Episodes run whose source object was grasped.
    pub n_grasped: usize,
}

/// Records `plan`'s episodes in `env` (whose image size and layouts they take) with `who`.
pub fn record(env: &mut Env, plan: &RecordPlan, who: &mut Recorder<'_>) -> Result<RecordSummary> {
    let mut store = EpisodeStore::open_or_create(&plan.out)?;
    // Episodes already stored with the same settings (a rerun of a stopped recording) are
    // skipped: with equal settings they would come out bit-identical.
    let recorded = (0..store.len())
        .map(|i| store.read_meta(i))
        .collect::<Result<Vec<_>, _>>()?;
    let total = plan.tasks.len() * plan.episodes.len();
    let bar = st_core::progress::bar(Some(total as u64), "episodes", true);
    let mut sum = RecordSummary::default();
    for &task in &plan.tasks {
        for &id in &plan.episodes {
            bar.set_message(format!("{} {id}", task.alias()));
            let meta = episode_meta(env, plan, who, task, id);
            if recorded.contains(&meta) {
                sum.skipped += 1;
                bar.inc(1);
                continue;
            }
            let mut ep = Episode::new(task.instruction(), meta);
            let rec = run(env, plan, who, task, id, &mut ep)?;
            sum.ran += 1;
            sum.n_success += usize::from(rec.score.success);
            sum.n_grasped += usize::from(rec.score.grasped);
            bar.inc(1);
            if plan.only_successful && !rec.score.success {
                continue;
            }
            ep.metrics
                .insert("success".into(), Metric::Bool(rec.score.success));
            ep.metrics
                .insert("grasped".into(), Metric::Bool(rec.score.grasped));
            store.write_episode(&ep)?;
            sum.stored += 1;
        }
    }
    bar.finish_and_clear();
    Ok(sum)
}

/// The metadata an episode is stored with; equal metadata means an equal episode.
fn episode_meta(
    env: &Env,
    plan: &RecordPlan,
    who: &Recorder<'_>,
    task: Task,
    id: usize,
) -> EpisodeMeta {
    let mut meta = EpisodeMeta {
        task: task.simpler_name().into(),
        episode_id: id.to_string(),
        seed: Some(plan.seed),
        source: "st-sim".into(),
        ..EpisodeMeta::default()
    };
    let cfg = env.config();
    let mut put = |k: &str, v: String| {
        meta.extra.insert(k.into(), v);
    };
    put("assets", cfg.assets.describe());
    match who {
        Recorder::Dagger { name, beta, .. } => {
            put("policy", name.clone());
            put("dagger_beta", beta.to_string());
            put("label", "reactive expert".into());
        }
        _ => put("policy", "scripted".into()),
    }
    put("layouts", cfg.layouts.to_string());
    let reactive = matches!(who, Recorder::Reactive { .. } | Recorder::Dagger { .. });
    put("expert", if reactive { "reactive" } else { "plan" }.into());
    match who {
        Recorder::Reactive { perturb_steps } if *perturb_steps > 0 => {
            put("perturb_steps", perturb_steps.to_string());
        }
        Recorder::Noisy { action_noise } if *action_noise > 0.0 => {
            put("action_noise_m", action_noise.to_string());
        }
        _ => {}
    }
    meta
}

/// Runs one episode, pushing each visited state with its label into `ep` and taking the
/// camera's intrinsics and pose from the observations.
fn run(
    env: &mut Env,
    plan: &RecordPlan,
    who: &mut Recorder<'_>,
    task: Task,
    id: usize,
    ep: &mut Episode,
) -> Result<EpisodeRecord> {
    // The observation waiting for its action, with the objects' base-frame positions at that
    // time (the training-only auxiliary targets, `st_data::privileged`).
    let mut pending: Option<(st_sim::Observation, [f64; 3], [f64; 3])> = None;
    let (depth, max, seed) = (plan.depth, task.max_steps(), plan.seed);
    let mut cb = |obs: &st_sim::Observation, r: &StepRecord| -> st_sim::error::Result<()> {
        ep.intrinsics = Some(obs.intrinsics);
        ep.camera_pose = Some(obs.camera_pose);
        if let Some((prev, src, tgt)) = pending.take() {
            let mut step = Step::new(
                prev.rgb.clone(),
                st_core::Action::from_array(r.label.unwrap_or(r.action)),
                ee_state(&prev),
            );
            if depth {
                step.depth = Some(prev.depth.clone());
            }
            let f = r.flags;
            for (k, v) in [
                ("is_src_obj_grasped", f.is_src_obj_grasped),
                ("consecutive_grasp", f.consecutive_grasp),
                ("moved_correct_obj", f.moved_correct_obj),
                ("moved_wrong_obj", f.moved_wrong_obj),
                ("src_on_target", f.src_on_target),
                ("success", f.success),
                ("is_first", r.t == 1),
                ("is_last", r.t == max),
            ] {
                step.metrics.insert(k.into(), Metric::Bool(v));
            }
            st_data::privileged::record_object_positions(&mut step.metrics, src, tgt);
            ep.push(step);
        }
        let base = |p: &[f64; 7]| task.world_to_base([p[0], p[1], p[2]]);
        pending = Some((
            obs.clone(),
            base(&r.src_pose_world),
            base(&r.tgt_pose_world),
        ));
        Ok(())
    };
    Ok(match who {
        Recorder::Dagger { policy, beta, .. } => {
            run_dagger_episode(env, &mut **policy, task, id, seed, *beta, Some(&mut cb))?
        }
        Recorder::Reactive { perturb_steps } => {
            run_reactive_expert(env, task, id, seed, *perturb_steps, Some(&mut cb))?
        }
        Recorder::Noisy { action_noise } if *action_noise > 0.0 => {
            run_noisy_expert(env, task, id, seed, *action_noise, Some(&mut cb))?
        }
        Recorder::Noisy { .. } | Recorder::Plan => run_expert(env, task, id, seed, Some(&mut cb))?,
    })
}
