//! Whole episodes: a scripted rollout, open-loop replay of recorded actions with per-step records
//! in the reference rollouts' keys, and the `render` outputs (`rgb.png`, `depth_mm.png`,
//! `seg.png`, `state.json`) in the formats of `simpler_reference/initial/`.

use std::cell::RefCell;
use std::path::Path;

use serde::{Deserialize, Serialize};
use serde_json::json;
use st_core::Action;

use crate::env::{Env, Observation, PrivilegedState};
use crate::error::{Result, SimError};
use crate::expert::{Expert, ExpertState, Params, ReactiveExpert, MAX_ROT, MAX_TRANS};
use crate::math::{pose7, Iso};
use crate::metrics::{EpisodeScore, StepFlags};
use crate::tasks::Task;

/// One step of a rollout, with the keys of the reference rollouts.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StepRecord {
    /// Step index, 1-based.
    pub t: usize,
    /// Expert phase (empty for replays).
    #[serde(default)]
    pub phase: String,
    /// The action sent.
    pub action: [f32; 7],
    /// The expert's own action when the one sent was perturbed ([`run_noisy_expert`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub label: Option<[f32; 7]>,
    /// Controller target after the action, base frame `[x,y,z,qw,qx,qy,qz]`.
    pub tcp_target_base: [f64; 7],
    /// Measured TCP pose, base frame.
    pub tcp_base: [f64; 7],
    /// Joint positions.
    pub qpos: [f64; 8],
    /// Source pose in the world.
    pub src_pose_world: [f64; 7],
    /// Target pose in the world.
    pub tgt_pose_world: [f64; 7],
    /// Metric flags.
    #[serde(flatten)]
    pub flags: StepFlags,
    /// Always false (the episodes never stop early).
    pub terminated: bool,
    /// Horizon reached.
    pub truncated: bool,
}

/// A whole episode's record.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct EpisodeRecord {
    /// SimplerEnv task name.
    pub task: String,
    /// Episode id.
    pub episode_id: usize,
    /// Seed.
    pub seed: u64,
    /// Instruction.
    pub instruction: String,
    /// Steps.
    pub steps: Vec<StepRecord>,
    /// Scores.
    pub score: EpisodeScore,
}

fn record(
    t: usize,
    phase: &str,
    action: &Action,
    s: &PrivilegedState,
    flags: StepFlags,
    truncated: bool,
) -> StepRecord {
    StepRecord {
        t,
        phase: phase.to_string(),
        action: action.to_array(),
        label: None,
        tcp_target_base: pose7(&s.tcp_target_base),
        tcp_base: pose7(&s.tcp_base),
        qpos: s.qpos,
        src_pose_world: pose7(&s.source),
        tgt_pose_world: pose7(&s.target),
        flags,
        terminated: false,
        truncated,
    }
}

/// A per-step callback: the step's observation and record.
pub type OnStep<'a> = &'a mut dyn FnMut(&Observation, &StepRecord) -> Result<()>;

/// A closed-loop controller: from the newest observation and the privileged state, the next
/// actions to execute in order (at least one), and the phase name recorded with them.
pub type Controller<'a> =
    &'a mut dyn FnMut(&Observation, &PrivilegedState) -> Result<(Vec<Action>, &'static str)>;

/// Runs episode `episode_id` for its whole horizon under `controller`, which is asked for new
/// actions whenever the previous ones have been executed.
pub fn run_closed_loop(
    env: &mut Env,
    task: Task,
    episode_id: usize,
    seed: u64,
    controller: Controller<'_>,
    mut on_step: Option<OnStep<'_>>,
) -> Result<EpisodeRecord> {
    let mut obs = env.reset(task, episode_id, seed)?;
    if let Some(cb) = on_step.as_mut() {
        let s = env.state()?;
        let r = record(
            0,
            "initial",
            &Action::default(),
            &s,
            StepFlags::default(),
            false,
        );
        cb(&obs, &r)?;
    }
    let mut steps = Vec::with_capacity(task.max_steps());
    while steps.len() < task.max_steps() {
        let (actions, phase) = controller(&obs, &env.state()?)?;
        if actions.is_empty() {
            return Err(SimError::Invalid(format!(
                "the controller returned no action at step {}",
                steps.len() + 1
            )));
        }
        for a in actions.iter().take(task.max_steps() - steps.len()) {
            let (o, info) = env.step(a)?;
            obs = o;
            let r = record(info.t, phase, a, &env.state()?, info.flags, info.truncated);
            if let Some(cb) = on_step.as_mut() {
                cb(&obs, &r)?;
            }
            steps.push(r);
        }
    }
    Ok(finish(task, episode_id, seed, steps))
}

/// Runs the scripted expert for the whole horizon of episode `episode_id`.
pub fn run_expert(
    env: &mut Env,
    task: Task,
    episode_id: usize,
    seed: u64,
    on_step: Option<OnStep<'_>>,
) -> Result<EpisodeRecord> {
    let mut expert: Option<Expert> = None;
    let mut controller = |_: &Observation, s: &PrivilegedState| {
        let st = ExpertState::from_privileged(s);
        let e = expert.get_or_insert_with(|| Expert::new(&st, Params::for_task(task)));
        let a = e.act(&st.tcp_target_base);
        Ok((vec![a], e.phase_name()))
    };
    run_closed_loop(env, task, episode_id, seed, &mut controller, on_step)
}

/// Runs the scripted expert with Gaussian noise of standard deviation `sigma` metres added to
/// each axis of every executed translation (DART-style data for imitation learning: the expert
/// corrects the drift, so the episode visits states around its clean plan). Each step's
/// [`StepRecord::label`] holds the expert's clean action. The noise is drawn from `seed` and
/// `episode_id`, so equal inputs give bit-identical episodes.
pub fn run_noisy_expert(
    env: &mut Env,
    task: Task,
    episode_id: usize,
    seed: u64,
    sigma: f64,
    on_step: Option<OnStep<'_>>,
) -> Result<EpisodeRecord> {
    if !(sigma.is_finite() && sigma >= 0.0) {
        return Err(SimError::Invalid(format!(
            "action noise must be a finite non-negative number of metres, got {sigma}"
        )));
    }
    let mut noise = Gaussian::for_episode(seed, episode_id, 0x9E37_79B9_7F4A_7C15);
    let mut expert: Option<Expert> = None;
    let mut controller = |_: &Observation, s: &PrivilegedState| {
        let st = ExpertState::from_privileged(s);
        let e = expert.get_or_insert_with(|| Expert::new(&st, Params::for_task(task)));
        let clean = e.act(&st.tcp_target_base).to_array();
        let mut sent = clean;
        for v in &mut sent[..3] {
            *v += (sigma * noise.sample()) as f32;
        }
        Ok((sent, clean, e.phase_name()))
    };
    run_labelled(env, task, episode_id, seed, &mut controller, on_step)
}

/// Runs the reactive expert ([`ReactiveExpert`]) for the whole horizon of episode `episode_id`,
/// after `perturb_steps` random actions (translations uniform within the expert's clip per
/// axis, yaw within its rotation clip, the gripper open or closed at random, drawn from `seed`
/// and `episode_id`): the expert then starts from a perturbed state. Every step's
/// [`StepRecord::label`] is the reactive expert's action in the state the step started from
/// (the perturbing steps' too). Equal inputs give bit-identical episodes.
pub fn run_reactive_expert(
    env: &mut Env,
    task: Task,
    episode_id: usize,
    seed: u64,
    perturb_steps: usize,
    on_step: Option<OnStep<'_>>,
) -> Result<EpisodeRecord> {
    let expert = ReactiveExpert::new(task);
    let mut noise = Gaussian::for_episode(seed, episode_id, 0xA24B_AED4_963E_E407);
    let mut t = 0usize;
    let mut controller = |_: &Observation, s: &PrivilegedState| {
        t += 1;
        let (a, phase) = expert.act(s);
        let label = a.to_array();
        if t > perturb_steps {
            return Ok((label, label, phase));
        }
        let mut u = || 2.0 * noise.uniform() - 1.0;
        let sent = [
            (MAX_TRANS * u()) as f32,
            (MAX_TRANS * u()) as f32,
            (MAX_TRANS * u()) as f32,
            0.0,
            0.0,
            (MAX_ROT * u()) as f32,
            if u() > 0.0 { 1.0 } else { -1.0 },
        ];
        Ok((sent, label, "perturb"))
    };
    run_labelled(env, task, episode_id, seed, &mut controller, on_step)
}

/// A labelling controller: from the newest observation and the privileged state, the action to
/// send, its label and the phase name.
pub type Labeller<'a> =
    &'a mut dyn FnMut(&Observation, &PrivilegedState) -> Result<([f32; 7], [f32; 7], &'static str)>;

/// Runs `controller` closed loop, one action per step, and stores each step's label in
/// [`StepRecord::label`] (also in the records `on_step` sees).
pub fn run_labelled(
    env: &mut Env,
    task: Task,
    episode_id: usize,
    seed: u64,
    controller: Labeller<'_>,
    on_step: Option<OnStep<'_>>,
) -> Result<EpisodeRecord> {
    let labels = RefCell::new(Vec::<[f32; 7]>::new());
    let mut step = |o: &Observation, s: &PrivilegedState| {
        let (sent, label, phase) = controller(o, s)?;
        labels.borrow_mut().push(label);
        Ok((vec![Action::from_array(sent)], phase))
    };
    let mut user = on_step;
    let mut labelled = |o: &Observation, r: &StepRecord| -> Result<()> {
        let Some(cb) = user.as_mut() else {
            return Ok(());
        };
        let mut r = r.clone();
        r.label =
            r.t.checked_sub(1)
                .and_then(|i| labels.borrow().get(i).copied());
        cb(o, &r)
    };
    let mut rec = run_closed_loop(env, task, episode_id, seed, &mut step, Some(&mut labelled))?;
    for (step, label) in rec.steps.iter_mut().zip(labels.borrow().iter()) {
        step.label = Some(*label);
    }
    Ok(rec)
}

/// Standard normal samples from splitmix64 and the Box-Muller transform.
pub struct Gaussian {
    state: u64,
    spare: Option<f64>,
}

impl Gaussian {
    /// A stream seeded with `seed`.
    #[must_use]
    pub fn new(seed: u64) -> Self {
        Self {
            state: seed,
            spare: None,
        }
    }

    /// The stream of episode `episode_id` under `seed`; `salt` keeps the streams of different
    /// uses of one episode apart.
    #[must_use]
    pub fn for_episode(seed: u64, episode_id: usize, salt: u64) -> Self {
        Self::new(seed ^ (episode_id as u64).wrapping_mul(salt))
    }

    /// A uniform sample in (0, 1].
    pub fn uniform(&mut self) -> f64 {
        self.state = self.state.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.state;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^= z >> 31;
        // In (0, 1]: never 0, so the logarithm below stays finite.
        ((z >> 11) as f64 + 1.0) / 9_007_199_254_740_992.0
    }

    /// A standard normal sample.
    pub fn sample(&mut self) -> f64 {
        if let Some(s) = self.spare.take() {
            return s;
        }
        let u1 = self.uniform();
        let (a, b) = st_core::random::box_muller(u1, self.uniform());
        self.spare = Some(b);
        a
    }
}

fn finish(task: Task, episode_id: usize, seed: u64, steps: Vec<StepRecord>) -> EpisodeRecord {
    let flags: Vec<StepFlags> = steps.iter().map(|s| s.flags).collect();
    EpisodeRecord {
        task: task.simpler_name().to_string(),
        episode_id,
        seed,
        instruction: task.instruction().to_string(),
        score: EpisodeScore::from_steps(&flags),
        steps,
    }
}

/// The action file of `stvla sim replay`: `{"actions": [[7 floats], ...]}`, or a reference
/// rollout (its `steps[*].action`).
pub fn load_actions(path: &Path) -> Result<Vec<Action>> {
    let text = std::fs::read_to_string(path).map_err(|source| SimError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let v: serde_json::Value = serde_json::from_str(&text).map_err(|e| SimError::Asset {
        path: path.to_path_buf(),
        message: format!("not JSON: {e}"),
    })?;
    let list: Vec<serde_json::Value> = if let Some(a) = v.get("actions").and_then(|a| a.as_array())
    {
        a.clone()
    } else if let Some(s) = v.get("steps").and_then(|a| a.as_array()) {
        s.iter()
            .map(|s| s.get("action").cloned().unwrap_or(serde_json::Value::Null))
            .collect()
    } else {
        return Err(SimError::Asset {
            path: path.to_path_buf(),
            message: "expected {\"actions\": [[7 floats], ...]} or a rollout with steps[*].action"
                .into(),
        });
    };
    let mut out = Vec::with_capacity(list.len());
    for (i, a) in list.iter().enumerate() {
        let arr: Option<Vec<f64>> = a
            .as_array()
            .and_then(|x| x.iter().map(serde_json::Value::as_f64).collect());
        let Some(arr) = arr.filter(|x| x.len() == 7) else {
            return Err(SimError::Asset {
                path: path.to_path_buf(),
                message: format!("actions[{i}]: expected 7 numbers, got {a}"),
            });
        };
        let act = Action::from_array([
            arr[0] as f32,
            arr[1] as f32,
            arr[2] as f32,
            arr[3] as f32,
            arr[4] as f32,
            arr[5] as f32,
            arr[6] as f32,
        ]);
        if !act.is_finite() {
            return Err(SimError::NonFiniteAction {
                index: i,
                values: act.to_array(),
            });
        }
        out.push(act);
    }
    Ok(out)
}

/// Executes `actions` open loop from the reset of `episode_id`. All actions are checked before
/// anything runs.
pub fn replay(
    env: &mut Env,
    task: Task,
    episode_id: usize,
    seed: u64,
    actions: &[Action],
) -> Result<(StepRecord, EpisodeRecord)> {
    if let Some((i, a)) = actions.iter().enumerate().find(|(_, a)| !a.is_finite()) {
        return Err(SimError::NonFiniteAction {
            index: i,
            values: a.to_array(),
        });
    }
    env.reset(task, episode_id, seed)?;
    let initial = record(
        0,
        "initial",
        &Action::default(),
        &env.state()?,
        StepFlags::default(),
        false,
    );
    let mut steps = Vec::with_capacity(actions.len());
    for a in actions {
        let (_, info) = env.step(a)?;
        steps.push(record(
            info.t,
            "",
            a,
            &env.state()?,
            info.flags,
            info.truncated,
        ));
    }
    Ok((initial, finish(task, episode_id, seed, steps)))
}

/// The replay output JSON: header, `initial`, `steps`, `final`.
#[must_use]
pub fn replay_json(initial: &StepRecord, rec: &EpisodeRecord) -> serde_json::Value {
    json!({
        "task": rec.task,
        "episode_id": rec.episode_id,
        "seed": rec.seed,
        "instruction": rec.instruction,
        "n_steps": rec.steps.len(),
        "initial": {
            "tcp_target_base": initial.tcp_target_base,
            "tcp_base": initial.tcp_base,
            "qpos": initial.qpos,
            "src_pose_world": initial.src_pose_world,
            "tgt_pose_world": initial.tgt_pose_world,
        },
        "steps": rec.steps,
        "final": {"success": rec.score.success, "ever_grasped": rec.score.grasped},
        "score": rec.score,
    })
}

fn pq(iso: &Iso) -> serde_json::Value {
    let v = pose7(iso);
    json!({"p": [v[0], v[1], v[2]], "q_wxyz": [v[3], v[4], v[5], v[6]]})
}

/// Writes `rgb.png`, `depth_mm.png`, `seg.png` and `state.json` of the current observation into
/// `dir` (created if needed), each atomically.
pub fn write_render(env: &Env, obs: &Observation, dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|source| SimError::Io {
        path: dir.to_path_buf(),
        source,
    })?;
    let (task, episode_id, seed) = env.episode().ok_or(SimError::NotReset)?;
    let s = env.state()?;
    let models = env.models()?;
    st_core::io::save_rgb_png(&dir.join("rgb.png"), &obs.rgb)?;
    st_core::io::save_depth_mm(&dir.join("depth_mm.png"), &obs.depth)?;
    save_gray(
        &dir.join("seg.png"),
        obs.rgb.width,
        obs.rgb.height,
        &obs.seg,
    )?;
    let mut counts = [0usize; 5];
    for &l in &obs.seg {
        counts[usize::from(l.min(4))] += 1;
    }
    let k = obs.intrinsics;
    let cam = crate::math::from_pose(&obs.camera_pose);
    let w2c = cam.inverse().to_homogeneous();
    let rows: Vec<Vec<f64>> = (0..3)
        .map(|r| (0..4).map(|c| w2c[(r, c)]).collect())
        .collect();
    let base_inv = s.base.inverse();
    let state = json!({
        "task": task.simpler_name(),
        "env_id": task.env_id(),
        "episode_id": episode_id,
        "seed": seed,
        "instruction": task.instruction(),
        "max_episode_steps": task.max_steps(),
        "control_freq": 5,
        "sim_freq": 500,
        "control_mode": "arm_pd_ee_target_delta_pose_align2_gripper_pd_joint_pos",
        "robot_uid": "widowx",
        "assets": env.config().assets.describe(),
        "camera": {
            "name": "3rd_view_camera",
            "width": obs.rgb.width,
            "height": obs.rgb.height,
            "K": [[k.fx, 0.0, k.cx], [0.0, k.fy, k.cy], [0.0, 0.0, 1.0]],
            "extrinsic_world2cam_cv_3x4": rows,
            "cam_pose_world_cv": {"p": obs.camera_pose.p, "q_wxyz": obs.camera_pose.q},
        },
        "robot": {
            "base_pose_world": pq(&s.base),
            "tcp_link": crate::robot::TCP_LINK,
            "tcp_pose_world": pq(&(s.base * s.tcp_base)),
            "tcp_pose_base": pq(&s.tcp_base),
            "tcp_target_pose_base": pq(&s.tcp_target_base),
            "joint_names": crate::robot::ACTIVE_JOINTS,
            "qpos": s.qpos,
            "link_poses_world": s.links.iter().map(|(n, p)| (n.clone(), pose7(p).to_vec())).collect::<std::collections::BTreeMap<_, _>>(),
        },
        "source": {
            "name": models[0].0, "pose_world": pq(&s.source), "pose_base": pq(&(base_inv * s.source)),
            "com_world": [s.source_com.x, s.source_com.y, s.source_com.z],
            "bbox_extents_model": models[0].1,
        },
        "target": {
            "name": models[1].0, "pose_world": pq(&s.target), "pose_base": pq(&(base_inv * s.target)),
            "com_world": [s.target_com.x, s.target_com.y, s.target_com.z],
            "bbox_extents_model": models[1].1,
        },
        "seg_labels": {"0": "background/table", "1": "robot links", "2": "source object", "3": "target object", "4": "other task actors (sink)"},
        "seg_pixel_counts": {"0": counts[0], "1": counts[1], "2": counts[2], "3": counts[3], "4": counts[4]},
        "depth": {"file": "depth_mm.png", "dtype": "uint16", "unit": "mm", "definition": "z-depth along the optical axis, rounded; 0 = nothing hit"},
        "quaternion_order": "wxyz",
    });
    st_core::json::write_json(&dir.join("state.json"), &state)?;
    Ok(())
}

/// Writes an 8-bit single-channel PNG atomically.
pub fn save_gray(path: &Path, width: usize, height: usize, data: &[u8]) -> Result<()> {
    if data.len() != width * height {
        return Err(SimError::Invalid(format!(
            "{}: {} values for {width}x{height}",
            path.display(),
            data.len()
        )));
    }
    let mut bytes = Vec::new();
    let enc = image::codecs::png::PngEncoder::new(&mut bytes);
    image::ImageEncoder::write_image(
        enc,
        data,
        width as u32,
        height as u32,
        image::ExtendedColorType::L8,
    )
    .map_err(|e| SimError::Asset {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    st_core::io::write_atomic(path, &bytes)?;
    Ok(())
}
