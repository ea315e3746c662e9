//! `stvla sim`: the Bridge tabletop simulator (run, render, replay, record).

use std::path::{Path, PathBuf};

use anyhow::Context;
use st_sim::rollout::{load_actions, replay, replay_json, write_render, StepRecord};
use st_sim::{AssetSource, Env, EnvConfig, LayoutSet, Task};

use super::policy::{PolicySource, StVlaArgs};

/// Arguments of `stvla sim`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Assets folder with ManiSkill2_real2sim's `data/` layout (default: `$STVLA_ASSETS`, else
    /// the repository's bundled `assets/simpler_bridge`); `primitive` for a primitive scene.
    #[arg(long, global = true)]
    assets: Option<PathBuf>,
    /// Episode layouts: `canonical` (SimplerEnv's 24 per task) or `random:SEED` (drawn from a
    /// region covering SimplerEnv's and beyond; any episode id).
    #[arg(long, global = true, default_value = "canonical")]
    layouts: String,
    /// What to do.
    #[command(subcommand)]
    command: Cmd,
}

#[derive(clap::Subcommand, Debug)]
enum Cmd {
    /// Run one episode with a policy; writes `episode.gif`, `metrics.json`.
    Run(RunArgs),
    /// Write the first observation after settling: rgb.png, depth_mm.png, seg.png, state.json.
    Render(RenderArgs),
    /// Execute a recorded action list open loop and write per-step poses and flags.
    Replay(ReplayArgs),
    /// Record scripted episodes (frames, depth, actions, states, metrics) into an episode store.
    Record(RecordArgs),
}

#[derive(clap::Args, Debug)]
pub(crate) struct RecordArgs {
    /// Comma-separated tasks, or `all`.
    #[arg(long, default_value = "all")]
    pub(crate) tasks: String,
    /// Episode ids as a range `A..B` (end exclusive) or a comma list.
    #[arg(long, default_value = "0..24")]
    pub(crate) episodes: String,
    /// Seed recorded with each episode.
    #[arg(long, default_value_t = 0)]
    pub(crate) seed: u64,
    /// The episode store folder (created if missing, appended to otherwise).
    #[arg(long)]
    pub(crate) out: PathBuf,
    /// Image width of the recorded frames (intrinsics scale with it).
    #[arg(long, default_value_t = 640)]
    pub(crate) width: usize,
    /// Image height.
    #[arg(long, default_value_t = 480)]
    pub(crate) height: usize,
    /// Leave depth out of the recorded steps.
    #[arg(long)]
    pub(crate) no_depth: bool,
    /// Gaussian noise (metres, per axis) added to the expert's executed translations; the
    /// stored actions are the expert's clean ones (DART-style data). 0 records the plain expert.
    #[arg(long, default_value_t = 0.0)]
    pub(crate) action_noise: f64,
    /// Store only the episodes the expert completed (success).
    #[arg(long)]
    pub(crate) only_successful: bool,
    /// `plan` (the reference rollouts' expert, planned from the settled poses) or `reactive`
    /// (acts from the current state; with `--perturb-steps` it starts from perturbed states).
    #[arg(long, default_value = "plan")]
    pub(crate) expert: String,
    /// Random actions before the reactive expert takes over (`--expert reactive`); those steps
    /// are stored with the reactive expert's action as their label, like every other.
    #[arg(long, default_value_t = 0)]
    pub(crate) perturb_steps: usize,
    /// DAgger data: roll out this learner (a checkpoint directory or `ws://HOST:PORT`) and label
    /// every visited state with the reactive expert's action (implies `--expert reactive`).
    #[arg(long)]
    pub(crate) policy: Option<String>,
    /// With `--policy`: the probability that a step executes the expert's action instead of the
    /// learner's (DAgger's beta; 0 = the learner only).
    #[arg(long, default_value_t = 0.0)]
    pub(crate) beta: f64,
    /// ST-VLA settings, for a checkpoint `--policy`.
    #[command(flatten)]
    pub(crate) stvla: StVlaArgs,
    /// Print the summary as JSON.
    #[arg(long)]
    pub(crate) json: bool,
}

#[derive(clap::Args, Debug)]
struct Common {
    /// spoon, carrot, stack, eggplant, or SimplerEnv's name (e.g. widowx_carrot_on_plate).
    #[arg(long)]
    task: String,
    /// Episode id (0..24 on canonical layouts).
    #[arg(long, default_value_t = 0)]
    episode: usize,
    /// Seed recorded with the episode.
    #[arg(long, default_value_t = 0)]
    seed: u64,
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    #[command(flatten)]
    common: Common,
    /// Policy: `scripted` (the privileged expert), `ws://HOST:PORT` (any openpi-protocol
    /// server) or a checkpoint directory (ST-VLA).
    #[arg(long, default_value = "scripted")]
    policy: String,
    /// ST-VLA settings, for a checkpoint policy.
    #[command(flatten)]
    stvla: StVlaArgs,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Width of the GIF frames (the sim renders at 640x480; 0 = no GIF).
    #[arg(long, default_value_t = 320)]
    gif_width: usize,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

#[derive(clap::Args, Debug)]
struct RenderArgs {
    #[command(flatten)]
    common: Common,
    /// Output folder.
    #[arg(long)]
    out: PathBuf,
    /// Image width (intrinsics scale with it).
    #[arg(long, default_value_t = 640)]
    width: usize,
    /// Image height.
    #[arg(long, default_value_t = 480)]
    height: usize,
}

#[derive(clap::Args, Debug)]
struct ReplayArgs {
    #[command(flatten)]
    common: Common,
    /// `{"actions": [[7 floats], ...]}` or a reference rollout JSON.
    #[arg(long)]
    actions: PathBuf,
    /// Output JSON.
    #[arg(long)]
    out: PathBuf,
}

/// The simulator settings for `assets` (resolved as `AssetSource::resolve` does), saying which
/// scenes are in use; `tool` names the command in that line.
pub(crate) fn env_config(
    tool: &str,
    assets: Option<&Path>,
    layouts: &str,
) -> anyhow::Result<EnvConfig> {
    let source = AssetSource::resolve(assets)?;
    let layouts = LayoutSet::parse(layouts)?;
    tracing::info!("stvla {tool}: {}, {layouts} layouts", source.describe());
    Ok(EnvConfig {
        assets: source,
        layouts,
        ..EnvConfig::default()
    })
}

fn env(cfg: &EnvConfig, width: usize, height: usize, render: bool) -> anyhow::Result<Env> {
    Ok(Env::new(EnvConfig {
        width,
        height,
        render,
        ..cfg.clone()
    })?)
}

fn task_of(c: &Common, layouts: LayoutSet) -> anyhow::Result<Task> {
    let t = Task::parse(&c.task)?;
    layouts.check_episode(c.episode)?;
    Ok(t)
}

/// Runs `stvla sim`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let cfg = env_config("sim", args.assets.as_deref(), &args.layouts)?;
    match args.command {
        Cmd::Render(a) => {
            let task = task_of(&a.common, cfg.layouts)?;
            let mut env = env(&cfg, a.width, a.height, true)?;
            let obs = env.reset(task, a.common.episode, a.common.seed)?;
            write_render(&env, &obs, &a.out)?;
            println!(
                "wrote {}/{{rgb.png,depth_mm.png,seg.png,state.json}}",
                a.out.display()
            );
            Ok(())
        }
        Cmd::Replay(a) => {
            let task = task_of(&a.common, cfg.layouts)?;
            let actions = load_actions(&a.actions)?;
            let mut env = env(&cfg, 640, 480, false)?;
            let (initial, rec) = replay(&mut env, task, a.common.episode, a.common.seed, &actions)?;
            st_core::json::write_json(&a.out, &replay_json(&initial, &rec))?;
            println!(
                "replayed {} actions: success={} grasped={} -> {}",
                rec.steps.len(),
                rec.score.success,
                rec.score.grasped,
                a.out.display()
            );
            Ok(())
        }
        Cmd::Run(a) => run_episode(&cfg, &a),
        Cmd::Record(a) => record(&cfg, &a),
    }
}

/// The most episodes one `--episodes` selection may name.
const MAX_EPISODES: usize = 100_000;

/// Parses `A..B` (end exclusive) or `a,b,c` (no id twice; at most [`MAX_EPISODES`]), every id
/// an episode of `layouts` (`0..24` on canonical layouts).
pub(crate) fn parse_episodes(s: &str, layouts: LayoutSet) -> anyhow::Result<Vec<usize>> {
    let ids: Vec<usize> = if let Some((a, b)) = s.split_once("..") {
        let a: usize = a
            .trim()
            .parse()
            .with_context(|| format!("--episodes {s:?}: bad start"))?;
        let b: usize = b
            .trim()
            .parse()
            .with_context(|| format!("--episodes {s:?}: bad end"))?;
        if b.saturating_sub(a) > MAX_EPISODES {
            anyhow::bail!(
                "--episodes {s:?} selects {} episodes; at most {MAX_EPISODES} per run (split it)",
                b - a
            );
        }
        (a..b).collect()
    } else {
        s.split(',')
            .map(|x| {
                x.trim()
                    .parse::<usize>()
                    .with_context(|| format!("--episodes {s:?}: bad id {x:?}"))
            })
            .collect::<anyhow::Result<_>>()?
    };
    if ids.is_empty() {
        anyhow::bail!("--episodes {s:?} selects no episode");
    }
    let mut seen = std::collections::BTreeSet::new();
    if let Some(dup) = ids.iter().find(|&&id| !seen.insert(id)) {
        anyhow::bail!("--episodes {s:?} names episode {dup} more than once");
    }
    for &id in &ids {
        layouts.check_episode(id)?;
    }
    Ok(ids)
}

pub(crate) fn parse_tasks(s: &str) -> anyhow::Result<Vec<Task>> {
    if s.trim() == "all" {
        return Ok(Task::ALL.to_vec());
    }
    Ok(s.split(',').map(Task::parse).collect::<Result<_, _>>()?)
}

pub(crate) fn record(cfg: &EnvConfig, a: &RecordArgs) -> anyhow::Result<()> {
    use st_eval::record::{RecordPlan, Recorder};
    let plan = RecordPlan {
        tasks: parse_tasks(&a.tasks)?,
        episodes: parse_episodes(&a.episodes, cfg.layouts)?,
        seed: a.seed,
        out: a.out.clone(),
        depth: !a.no_depth,
        only_successful: a.only_successful,
    };
    let reactive = match a.expert.as_str() {
        "plan" => a.policy.is_some(),
        "reactive" => true,
        other => anyhow::bail!("--expert {other:?}: expected `plan` or `reactive`"),
    };
    if a.policy.is_some() && (a.perturb_steps > 0 || a.action_noise > 0.0) {
        anyhow::bail!("--policy (DAgger) takes --beta, not --perturb-steps or --action-noise");
    }
    if a.perturb_steps > 0 && !reactive {
        anyhow::bail!("--perturb-steps needs --expert reactive (the plan expert cannot recover)");
    }
    if reactive && a.action_noise > 0.0 {
        anyhow::bail!("--action-noise is for --expert plan; use --perturb-steps with reactive");
    }
    let mut learner = match &a.policy {
        Some(p) => {
            let mut stvla = a.stvla.clone();
            stvla.seed = a.seed;
            Some(PolicySource::parse(p)?.factory(&stvla)?()?)
        }
        None => None,
    };
    let mut who = match (&a.policy, learner.as_mut()) {
        (Some(name), Some(policy)) => Recorder::Dagger {
            policy: policy.as_mut(),
            name: name.clone(),
            beta: a.beta,
        },
        _ if reactive => Recorder::Reactive {
            perturb_steps: a.perturb_steps,
        },
        _ if a.action_noise > 0.0 => Recorder::Noisy {
            action_noise: a.action_noise,
        },
        _ => Recorder::Plan,
    };
    let mut env = env(cfg, a.width, a.height, true)?;
    let s = st_eval::record::record(&mut env, &plan, &mut who)?;
    if a.json {
        let summary = serde_json::json!({"out": a.out, "ran": s.ran, "stored": s.stored,
            "skipped": s.skipped, "n_success": s.n_success, "n_grasped": s.n_grasped});
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        let skipped = if s.skipped > 0 {
            format!("; {} skipped, already in the store", s.skipped)
        } else {
            String::new()
        };
        let n = s.ran;
        println!(
            "ran {n} episodes, stored {} into {} (SR {}/{n}, GCS {}/{n}){skipped}",
            s.stored,
            a.out.display(),
            s.n_success,
            s.n_grasped
        );
    }
    Ok(())
}

fn run_episode(cfg: &EnvConfig, a: &RunArgs) -> anyhow::Result<()> {
    let task = task_of(&a.common, cfg.layouts)?;
    let source = PolicySource::parse(&a.policy)?;
    let mut policy = source.factory(&a.stvla)?()?;
    let want_gif = a.gif_width > 0;
    let needs_images = !matches!(source, PolicySource::Scripted);
    let mut env = env(cfg, 640, 480, want_gif || needs_images)?;
    let mut video = st_eval::video::Video::new(a.gif_width);
    let mut frame_error = None;
    let mut cb = |obs: &st_sim::Observation, _r: &StepRecord| -> st_sim::error::Result<()> {
        if want_gif {
            if let Err(e) = video.push(&obs.rgb, &[]) {
                frame_error.get_or_insert(e);
            }
        }
        Ok(())
    };
    let rec = st_eval::run_episode(
        &mut env,
        policy.as_mut(),
        task,
        a.common.episode,
        a.common.seed,
        Some(&mut cb),
    )?;
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;
    if let Some(e) = frame_error {
        return Err(e.into());
    }
    if want_gif {
        st_core::io::write_atomic(&a.out.join("episode.gif"), &video.encode_gif(200)?)?;
    }
    let metrics = serde_json::json!({
        "task": rec.task,
        "episode_id": rec.episode_id,
        "seed": rec.seed,
        "instruction": rec.instruction,
        "policy": source.name(),
        "steps": rec.steps,
        "gcs": rec.score.grasped,
        "sr": rec.score.success,
        "score": rec.score,
    });
    st_core::json::write_json(&a.out.join("metrics.json"), &metrics)?;
    if a.json {
        let summary = serde_json::json!({"out": a.out, "task": task.alias(),
            "episode_id": rec.episode_id, "seed": rec.seed, "gcs": rec.score.grasped,
            "sr": rec.score.success, "steps": rec.steps.len()});
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    println!(
        "{} episode {}: GCS={} SR={} ({} steps) -> {}",
        task.alias(),
        rec.episode_id,
        u8::from(rec.score.grasped),
        u8::from(rec.score.success),
        rec.steps.len(),
        a.out.display()
    );
    Ok(())
}
