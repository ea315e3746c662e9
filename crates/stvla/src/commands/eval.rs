//! `stvla eval`: closed-loop evaluation in the simulator, with the paper's metrics, table and
//! chart; `stvla eval sweep CONFIG.toml` runs several policies/settings into one table; `--shard
//! K/N` runs one machine's share and `stvla eval merge` combines the shards.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use serde::Deserialize;
use st_eval::run::{run_label, write_summary};
use st_eval::video::VideoFormat;
use st_eval::{run_eval, EpisodeResult, EvalInfo, EvalPlan, Shard};
use st_sim::EnvConfig;

use super::policy::{default_checkpoint, PolicySource, StVlaArgs};
use super::sim::{env_config, parse_episodes, parse_tasks};

/// Arguments of `stvla eval`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    /// Sweeps.
    #[command(subcommand)]
    command: Option<Cmd>,
    /// The run.
    #[command(flatten)]
    run: RunArgs,
}

#[derive(clap::Subcommand, Debug)]
enum Cmd {
    /// Run every `[[run]]` of a TOML file into one combined table and chart.
    Sweep {
        /// The sweep file: top-level `out`, `tasks`, `episodes`, `seed`, `jobs`, `video_width`,
        /// `video_format`, `width`, `height`, `assets` and `[[run]]` tables with `label`, `policy`, `traces`,
        /// `buffer`, `trace_window`, `no_ensemble`, `unnorm_key`, `depth` (observation or zoe),
        /// `tracker` (lk or cotracker3) with `tracker_weights` and `tracker_resolution`, and
        /// `quantize`.
        config: PathBuf,
    },
    /// Combine the finished folders of `stvla eval --shard K/N` (all N shards of one run) into
    /// the folder one unsharded run writes.
    Merge {
        /// The shard folders.
        #[arg(required = true)]
        dirs: Vec<PathBuf>,
        /// The merged folder (must not exist).
        #[arg(long)]
        out: PathBuf,
        /// Print the merged `eval_info.json` instead of the table.
        #[arg(long)]
        json: bool,
    },
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    /// `scripted`, `ws://HOST:PORT`, or a checkpoint directory (default: the shipped default
    /// checkpoint, `checkpoints/default`).
    #[arg(long)]
    policy: Option<String>,
    /// Comma-separated tasks (spoon, carrot, stack, eggplant), or `all`.
    #[arg(long, default_value = "all")]
    tasks: String,
    /// Episode ids as `A..B` (end exclusive) or a comma list.
    #[arg(long, default_value = "0..24")]
    episodes: String,
    /// ST-VLA settings, for a checkpoint policy.
    #[command(flatten)]
    stvla: StVlaArgs,
    /// Seed of the episodes and of the trace sampling.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Episodes run in parallel (one simulator and one policy each), 1 to 256.
    #[arg(long, default_value_t = 1,
          value_parser = clap::builder::RangedU64ValueParser::<usize>::new().range(1..=MAX_JOBS as u64))]
    jobs: usize,
    /// Output folder; an interrupted run started again skips its finished episodes.
    #[arg(long, default_value = "out/eval")]
    out: PathBuf,
    /// Run only share K (0-based) of N of the (task, episode) pairs, for N machines; `stvla
    /// eval merge` combines the N folders (docs/sharded_eval.md).
    #[arg(long)]
    shard: Option<String>,
    /// Width of the per-episode videos with the traces drawn (0: no videos).
    #[arg(long, default_value_t = 320)]
    video_width: usize,
    /// Episode videos: `auto` (MP4 when ffmpeg is on PATH or `$STVLA_FFMPEG` names one, else
    /// GIF), `gif` or `mp4`.
    #[arg(long, default_value = "auto")]
    video_format: String,
    /// Row name in the table (default: the policy).
    #[arg(long)]
    label: Option<String>,
    /// Camera image width (intrinsics scale with it; match the training episodes' size).
    #[arg(long, default_value_t = 640)]
    width: usize,
    /// Camera image height.
    #[arg(long, default_value_t = 480)]
    height: usize,
    /// Assets folder (default: `$STVLA_ASSETS`, else the repository's bundled
    /// `assets/simpler_bridge`); `primitive` for primitive scenes.
    #[arg(long)]
    assets: Option<PathBuf>,
    /// Episode layouts: `canonical` (SimplerEnv's 24 per task, the benchmark) or `random:SEED`
    /// (held-out layouts drawn from a region covering SimplerEnv's; any episode id).
    #[arg(long, default_value = "canonical")]
    layouts: String,
    /// Print the run's `eval_info.json` instead of the table.
    #[arg(long)]
    json: bool,
}

/// Runs `stvla eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Some(Cmd::Sweep { config }) => sweep(&config),
        Some(Cmd::Merge { dirs, out, json }) => {
            let info = st_eval::merge(&dirs, &out)?;
            print_summary(&out, &info, json)
        }
        None => {
            let r = args.run;
            let policy = match r.policy.clone() {
                Some(p) => p,
                None => default_checkpoint()?.display().to_string(),
            };
            let mut env = env_config("eval", r.assets.as_deref(), &r.layouts)?;
            env.width = r.width;
            env.height = r.height;
            let info = evaluate(&Setting {
                label: r.label.clone(),
                policy,
                stvla: r.stvla.clone(),
                tasks: r.tasks.clone(),
                episodes: r.episodes.clone(),
                seed: r.seed,
                jobs: r.jobs,
                video_width: r.video_width,
                video_format: VideoFormat::parse(&r.video_format)?,
                out: r.out.clone(),
                shard: r.shard.as_deref().map(Shard::parse).transpose()?,
                env,
            })?;
            print_summary(&r.out, &info, r.json)
        }
    }
}

/// One evaluation: a policy, its settings and the episodes.
pub(crate) struct Setting {
    /// Row name.
    pub label: Option<String>,
    /// `scripted`, `ws://...` or a checkpoint directory.
    pub policy: String,
    /// ST-VLA settings.
    pub stvla: StVlaArgs,
    /// Tasks (`all` or a comma list).
    pub tasks: String,
    /// Episodes (`A..B` or a comma list).
    pub episodes: String,
    /// Seed.
    pub seed: u64,
    /// Parallel episodes.
    pub jobs: usize,
    /// Video width (0: none).
    pub video_width: usize,
    /// GIF or MP4.
    pub video_format: VideoFormat,
    /// Output folder.
    pub out: PathBuf,
    /// Only this share of the episodes.
    pub shard: Option<Shard>,
    /// The simulator.
    pub env: EnvConfig,
}

/// The most episodes one evaluation runs in parallel (sweep files and `--jobs` alike).
const MAX_JOBS: usize = 256;

pub(crate) fn evaluate(s: &Setting) -> anyhow::Result<EvalInfo> {
    let source = PolicySource::parse(&s.policy)?;
    let mut stvla = s.stvla.clone();
    let mut run = serde_json::json!({"policy": source.name(), "seed": s.seed,
        "image": [s.env.width, s.env.height], "layouts": s.env.layouts.to_string()});
    if let PolicySource::Checkpoint(dir) = &source {
        // Keyed by content, not path: new weights at the same path are a new run.
        run["checkpoint_digest"] = st_core::digest::folder_digest(dir, |n| {
            n.ends_with(".safetensors") || n.ends_with(".json")
        })?
        .into();
        run["traces"] = stvla.traces.name().into();
        run["buffer"] = stvla.buffer.into();
        if let Some(w) = stvla.trace_window {
            run["trace_window"] = w.into();
        }
        run["ensemble"] = (!stvla.no_ensemble).into();
        run["depth"] = stvla.depth.name().into();
        run["tracker"] = stvla.tracker.describe();
        // Other precisions and devices give other numbers: other runs (f32 on the CPU keeps
        // the keys of runs made before these settings existed).
        if stvla.compute.dtype != st_model::Precision::F32 {
            run["dtype"] = stvla.compute.dtype.to_string().into();
        }
        if stvla.compute.device != st_model::DeviceChoice::Cpu {
            run["device"] = stvla.compute.device.to_string().into();
        }
    }
    if let Some(q) = &stvla.quantize {
        run["quantize"] = q.display().to_string().into();
    }
    stvla.seed = s.seed;
    if let Some(l) = &s.label {
        run["label"] = l.clone().into();
    }
    anyhow::ensure!(
        (1..=MAX_JOBS).contains(&s.jobs),
        "jobs {}: expected 1 to {MAX_JOBS} parallel episodes",
        s.jobs
    );
    let tasks = parse_tasks(&s.tasks)?;
    let episodes = parse_episodes(&s.episodes, s.env.layouts)?;
    if let Some(shard) = s.shard {
        let names: Vec<&str> = tasks.iter().map(|t| t.alias()).collect();
        run["shard"] = shard.describe(&names, &episodes);
    }
    let factory = source.factory(&stvla)?;
    let plan = EvalPlan {
        tasks,
        episodes,
        seed: s.seed,
        jobs: s.jobs,
        video_width: s.video_width,
        video_format: s.video_format.clone(),
        env: s.env.clone(),
        needs_images: !matches!(source, PolicySource::Scripted),
        out: s.out.clone(),
        shard: s.shard,
        run,
    };
    let t0 = Instant::now();
    let total = plan.tasks.len() * plan.episodes.len();
    let bar = st_core::progress::bar(Some(total as u64), "episodes", true);
    let tally = std::sync::Mutex::new([0usize; 2]);
    let progress = |r: &EpisodeResult, done: usize, total: usize, skipped: bool| {
        let note = if skipped {
            "already done".to_string()
        } else {
            format!("{} steps, {:.1} s", r.steps, r.wall_s)
        };
        let elapsed = t0.elapsed().as_secs_f64();
        tracing::info!(
            "[{done}/{total}] {} {:02}: GCS={} SR={} ({note}; {elapsed:.0} s elapsed)",
            r.task,
            r.episode_id,
            u8::from(r.gcs),
            u8::from(r.sr)
        );
        let mut t = tally
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        t[0] += usize::from(r.gcs);
        t[1] += usize::from(r.sr);
        bar.set_position(done as u64);
        bar.set_message(format!("GCS {}/{done} SR {}/{done}", t[0], t[1]));
    };
    let info = run_eval(&plan, &factory, &progress);
    bar.finish_and_clear();
    Ok(info?)
}

/// Prints the run's rates per task and their mean, or with `json` its `eval_info.json`.
pub(crate) fn print_summary(out: &Path, info: &EvalInfo, json: bool) -> anyhow::Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(info)?);
        return Ok(());
    }
    for t in &info.per_task {
        let r = &t.rates;
        println!(
            "{:>9}: GCS {:5.1}%  SR {:5.1}%  ({} episodes)",
            t.task,
            100.0 * r.gcs,
            100.0 * r.sr,
            r.n_episodes
        );
    }
    println!(
        "     mean: GCS {:5.1}%  SR {:5.1}%  -> {}/{{eval_info.json,results.md,chart.png}}",
        100.0 * info.mean_over_tasks[0],
        100.0 * info.mean_over_tasks[1],
        out.display()
    );
    Ok(())
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepFile {
    out: PathBuf,
    #[serde(default = "all")]
    tasks: String,
    #[serde(default = "all_episodes")]
    episodes: String,
    #[serde(default)]
    seed: u64,
    #[serde(default = "one")]
    jobs: usize,
    #[serde(default)]
    video_width: usize,
    /// `auto` (default), `gif` or `mp4`.
    #[serde(default = "auto")]
    video_format: String,
    assets: Option<PathBuf>,
    #[serde(default = "width")]
    width: usize,
    #[serde(default = "height")]
    height: usize,
    /// `canonical` (default) or `random:SEED`.
    #[serde(default = "canonical")]
    layouts: String,
    run: Vec<SweepRun>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SweepRun {
    label: String,
    policy: String,
    #[serde(default = "default_traces")]
    traces: String,
    #[serde(default = "thirty")]
    buffer: usize,
    /// Latest positions kept per trace (default: the whole buffer).
    trace_window: Option<usize>,
    #[serde(default)]
    no_ensemble: bool,
    unnorm_key: Option<String>,
    #[serde(default)]
    depth: Option<String>,
    /// lk (default) or cotracker3.
    tracker: Option<String>,
    /// CoTracker3 weights (safetensors).
    tracker_weights: Option<PathBuf>,
    /// CoTracker3 model resolution `HxW`.
    tracker_resolution: Option<String>,
    /// A checkpoint whose action grid quantises the policy's actions.
    quantize: Option<PathBuf>,
    /// Where the checkpoint runs (`cpu`, `cuda`, `cuda:N`, `auto`; default cpu).
    #[serde(default)]
    device: st_model::DeviceChoice,
    /// Its precision (`f32`, `bf16`, `f16`; default f32).
    dtype: Option<String>,
}

fn all() -> String {
    "all".into()
}

fn auto() -> String {
    "auto".into()
}
fn canonical() -> String {
    "canonical".into()
}
fn all_episodes() -> String {
    "0..24".into()
}
fn width() -> usize {
    640
}
fn height() -> usize {
    480
}
fn one() -> usize {
    1
}
fn thirty() -> usize {
    30
}
fn default_traces() -> String {
    "c".into()
}

fn slug(label: &str) -> String {
    label
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() {
                c.to_ascii_lowercase()
            } else {
                '_'
            }
        })
        .collect()
}

fn sweep(config: &Path) -> anyhow::Result<()> {
    let text =
        std::fs::read_to_string(config).with_context(|| format!("reading {}", config.display()))?;
    let file: SweepFile =
        toml::from_str(&text).with_context(|| format!("{}: not a sweep file", config.display()))?;
    anyhow::ensure!(
        !file.run.is_empty(),
        "{}: no [[run]] table",
        config.display()
    );
    let mut env = env_config("eval", file.assets.as_deref(), &file.layouts)?;
    env.width = file.width;
    env.height = file.height;
    let mut rows = Vec::new();
    for (i, r) in file.run.iter().enumerate() {
        let traces = r
            .traces
            .parse()
            .with_context(|| format!("{}: run {} ({})", config.display(), i + 1, r.label))?;
        let out = file.out.join(format!("{:02}_{}", i + 1, slug(&r.label)));
        tracing::info!("== {} -> {}", r.label, out.display());
        let info = evaluate(&Setting {
            label: Some(r.label.clone()),
            policy: r.policy.clone(),
            stvla: StVlaArgs {
                traces,
                buffer: r.buffer,
                trace_window: r.trace_window,
                no_ensemble: r.no_ensemble,
                unnorm_key: r.unnorm_key.clone(),
                depth: match &r.depth {
                    Some(d) => d.parse().with_context(|| {
                        format!("{}: run {} ({})", config.display(), i + 1, r.label)
                    })?,
                    None => st_policy::DepthSource::Observation,
                },
                seed: file.seed,
                tracker: super::tracker::TrackerArgs::from_settings(
                    r.tracker.as_deref(),
                    r.tracker_weights.clone(),
                    r.tracker_resolution.as_deref(),
                )
                .with_context(|| format!("{}: run {} ({})", config.display(), i + 1, r.label))?,
                quantize: r.quantize.clone(),
                compute: super::compute::ComputeArgs {
                    device: r.device,
                    dtype: match &r.dtype {
                        Some(d) => d.parse().with_context(|| {
                            format!("{}: run {} ({})", config.display(), i + 1, r.label)
                        })?,
                        None => st_model::Precision::F32,
                    },
                },
                ..StVlaArgs::default()
            },
            tasks: file.tasks.clone(),
            episodes: file.episodes.clone(),
            seed: file.seed,
            jobs: file.jobs,
            video_width: file.video_width,
            video_format: VideoFormat::parse(&file.video_format)?,
            out,
            shard: None,
            env: env.clone(),
        })?;
        rows.push((run_label(&info.run), info));
    }
    write_summary(&file.out, &rows)?;
    let infos: Vec<_> = rows.iter().map(|(_, i)| i).collect();
    st_core::json::write_json(&file.out.join("sweep_info.json"), &infos)?;
    println!("{}", std::fs::read_to_string(file.out.join("results.md"))?);
    Ok(())
}
