//! Many episodes: spread over `jobs` worker threads (each with its own simulator and policy), each
//! episode's results written to its own folder as soon as it finishes, and the episodes already
//! finished in the output folder skipped when a run is started again.
//!
//! Layout of the output folder:
//! - `run.json`: the policy and settings; a rerun with other settings is refused;
//! - `episodes/TASK_NN/{result.json, steps.json, episode.gif|episode.mp4}`: per episode (`result.json` is
//!   written last and marks the episode finished);
//! - `eval_info.json`, `results.md`, `chart.png`: the run's summary.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Mutex;
use std::time::Instant;

use st_core::json::{read_json, write_json};
use st_policy::{ActionChunk, Policy, PolicyFactory, PolicyMetadata, PolicyObservation};
use st_sim::{Env, EnvConfig, Task};
use st_traces::Trace;

use crate::chart::{bar_chart, Bars};
use crate::closed_loop::run_episode;
use crate::error::{EvalError, Result};
use crate::report::{results_table, EpisodeResult, EvalInfo};
use crate::shard::Shard;
use crate::video::{Video, VideoFormat};

/// What to evaluate and where.
#[derive(Clone, Debug)]
pub struct EvalPlan {
    /// Tasks, in order.
    pub tasks: Vec<Task>,
    /// Episode ids of every task.
    pub episodes: Vec<usize>,
    /// Seed of every episode.
    pub seed: u64,
    /// Worker threads (episodes in parallel).
    pub jobs: usize,
    /// Width of the episode videos; 0 writes none.
    pub video_width: usize,
    /// How the episode videos are written.
    pub video_format: VideoFormat,
    /// The simulator (its `render` is switched on when the policy or the video needs images).
    pub env: EnvConfig,
    /// Whether the policy needs images (every policy but the scripted expert).
    pub needs_images: bool,
    /// The output folder.
    pub out: PathBuf,
    /// Only this share of the (task, episode) pairs (`--shard K/N`); the run's `run` should
    /// then carry [`Shard::describe`] as its `shard` block, for [`crate::shard::merge`].
    pub shard: Option<Shard>,
    /// The policy and its settings (stored in `run.json`, compared on resume); its `label`
    /// string, when present, names the row of the table.
    pub run: serde_json::Value,
}

/// Progress of a run: called once per finished (or found finished) episode with the count done
/// and the total.
pub type Progress<'a> = &'a (dyn Fn(&EpisodeResult, usize, usize, bool) + Sync);

fn create_dir(path: &Path) -> Result<()> {
    std::fs::create_dir_all(path).map_err(|e| EvalError::File {
        path: path.to_path_buf(),
        message: format!("cannot create folder: {e}"),
    })
}

/// The folder of one episode's outputs.
#[must_use]
pub fn episode_dir(out: &Path, task: Task, episode_id: usize) -> PathBuf {
    out.join("episodes")
        .join(format!("{}_{episode_id:02}", task.alias()))
}

fn check_run_file(out: &Path, run: &serde_json::Value) -> Result<()> {
    let path = out.join("run.json");
    if path.is_file() {
        let old: serde_json::Value = read_json(&path)?;
        if &old != run {
            return Err(EvalError::Mismatch(format!(
                "{} holds a run with other settings ({old}), not ({run}); choose another --out \
                 or remove it",
                path.display()
            )));
        }
        return Ok(());
    }
    Ok(write_json(&path, run)?)
}

/// Records the frames a policy sees, with its traces, into a [`Video`].
struct Recorder<'p> {
    inner: &'p mut dyn Policy,
    video: Video,
    failure: Option<EvalError>,
}

impl Policy for Recorder<'_> {
    fn metadata(&self) -> PolicyMetadata {
        self.inner.metadata()
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    fn infer(&mut self, obs: &PolicyObservation) -> st_policy::error::Result<ActionChunk> {
        let chunk = self.inner.infer(obs)?;
        if let Err(e) = self.video.push(&obs.image, self.inner.last_traces()) {
            self.failure.get_or_insert(e);
        }
        Ok(chunk)
    }

    fn last_traces(&self) -> &[Trace] {
        self.inner.last_traces()
    }
}

fn one_episode(
    env: &mut Env,
    policy: &mut dyn Policy,
    plan: &EvalPlan,
    task: Task,
    id: usize,
) -> Result<EpisodeResult> {
    let t0 = Instant::now();
    let dir = episode_dir(&plan.out, task, id);
    create_dir(&dir)?;
    let (record, video) = if plan.video_width > 0 {
        let mut rec = Recorder {
            inner: policy,
            video: Video::new(plan.video_width),
            failure: None,
        };
        let r = run_episode(env, &mut rec, task, id, plan.seed, None)?;
        if let Some(e) = rec.failure {
            return Err(e);
        }
        (r, Some(rec.video))
    } else {
        (run_episode(env, policy, task, id, plan.seed, None)?, None)
    };
    let mut video_path = None;
    if let Some(v) = video.filter(|v| !v.is_empty()) {
        let name = plan.video_format.file_name();
        // 5 frames per second: the control rate.
        v.write(&plan.video_format, &dir.join(name), 5)?;
        video_path = dir
            .strip_prefix(&plan.out)
            .ok()
            .map(|d| d.join(name).display().to_string());
    }
    write_json(&dir.join("steps.json"), &record)?;
    let result = EpisodeResult {
        task: task.alias().to_string(),
        episode_id: id,
        seed: plan.seed,
        gcs: record.score.grasped,
        sr: record.score.success,
        steps: record.steps.len(),
        success_steps: record.steps.iter().filter(|s| s.flags.success).count(),
        wall_s: t0.elapsed().as_secs_f64(),
        video: video_path,
    };
    write_json(&dir.join("result.json"), &result)?;
    Ok(result)
}

/// Runs (or resumes) the plan and writes the summary files; returns the summary.
pub fn run_eval(
    plan: &EvalPlan,
    factory: &PolicyFactory,
    progress: Progress<'_>,
) -> Result<EvalInfo> {
    create_dir(&plan.out)?;
    check_run_file(&plan.out, &plan.run)?;
    let all: Vec<(Task, usize)> = plan
        .tasks
        .iter()
        .flat_map(|&t| plan.episodes.iter().map(move |&e| (t, e)))
        .enumerate()
        .filter(|(i, _)| plan.shard.is_none_or(|s| s.takes(*i)))
        .map(|(_, p)| p)
        .collect();
    let total = all.len();
    let done = AtomicUsize::new(0);
    let mut results = Vec::with_capacity(total);
    let mut todo = Vec::new();
    for &(t, e) in &all {
        let path = episode_dir(&plan.out, t, e).join("result.json");
        match path.is_file().then(|| read_json::<EpisodeResult>(&path)) {
            Some(Ok(r)) => {
                progress(&r, done.fetch_add(1, Ordering::SeqCst) + 1, total, true);
                results.push(r);
            }
            _ => todo.push((t, e)),
        }
    }
    let next = AtomicUsize::new(0);
    let abort = AtomicBool::new(false);
    let finished = Mutex::new(Vec::new());
    let first_error: Mutex<Option<EvalError>> = Mutex::new(None);
    let mut env_cfg = plan.env.clone();
    env_cfg.render = plan.needs_images || plan.video_width > 0;
    let worker = || -> Result<()> {
        let mut env = Env::new(env_cfg.clone())?;
        let mut policy = factory()?;
        loop {
            let i = next.fetch_add(1, Ordering::SeqCst);
            if i >= todo.len() || abort.load(Ordering::SeqCst) {
                return Ok(());
            }
            let (t, e) = todo[i];
            let r = one_episode(&mut env, policy.as_mut(), plan, t, e)?;
            progress(&r, done.fetch_add(1, Ordering::SeqCst) + 1, total, false);
            if let Ok(mut f) = finished.lock() {
                f.push(r);
            }
        }
    };
    std::thread::scope(|s| {
        for _ in 0..plan.jobs.max(1).min(todo.len()) {
            s.spawn(|| {
                if let Err(e) = worker() {
                    abort.store(true, Ordering::SeqCst);
                    if let Ok(mut slot) = first_error.lock() {
                        slot.get_or_insert(e);
                    }
                }
            });
        }
    });
    if let Some(e) = first_error.into_inner().ok().flatten() {
        return Err(e);
    }
    results.extend(finished.into_inner().unwrap_or_default());
    let info = EvalInfo::new(plan.run.clone(), results);
    write_summary(&plan.out, &[(run_label(&plan.run), info.clone())])?;
    write_json(&plan.out.join("eval_info.json"), &info)?;
    Ok(info)
}

/// The table row name of a run: its `label`, else its `policy`.
#[must_use]
pub fn run_label(run: &serde_json::Value) -> String {
    run.get("label")
        .or_else(|| run.get("policy"))
        .and_then(serde_json::Value::as_str)
        .unwrap_or("policy")
        .to_string()
}

/// Writes `results.md` (the paper's table) and `chart.png` (mean GCS and SR per method) for
/// `rows` into `out`.
pub fn write_summary(out: &Path, rows: &[(String, EvalInfo)]) -> Result<()> {
    let refs: Vec<(String, &EvalInfo)> = rows.iter().map(|(l, i)| (l.clone(), i)).collect();
    let mut md = String::from("# Closed-loop results (GCS and SR in %)\n\n");
    md += &results_table(&refs);
    md += "\nMeans are over tasks (the paper's average). Per-episode results: `episodes/`.\n";
    st_core::io::write_atomic(&out.join("results.md"), md.as_bytes())?;
    let bars: Vec<Bars> = rows
        .iter()
        .map(|(l, i)| Bars {
            label: l.clone(),
            gcs: i.mean_over_tasks[0],
            sr: i.mean_over_tasks[1],
        })
        .collect();
    let img = bar_chart("Mean GCS and SR", &bars);
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .map_err(|e| EvalError::Output(format!("encoding chart.png: {e}")))?;
    st_core::io::write_atomic(&out.join("chart.png"), &png)?;
    Ok(())
}
