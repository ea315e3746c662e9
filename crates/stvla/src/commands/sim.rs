//! `stvla sim`: the Bridge tabletop simulator (run, render, replay, record).

use std::path::{Path, PathBuf};

use anyhow::Context;
use st_sim::rollout::{
    load_actions, replay, replay_json, run_expert, run_noisy_expert, run_reactive_expert,
    write_render, StepRecord,
};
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
            let text = serde_json::to_string_pretty(&replay_json(&initial, &rec))?;
            st_core::io::write_atomic(&a.out, text.as_bytes())?;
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
    use st_core::episode::{Episode, EpisodeMeta, Metric, Step};
    let tasks = parse_tasks(&a.tasks)?;
    let ids = parse_episodes(&a.episodes, cfg.layouts)?;
    let reactive = match a.expert.as_str() {
        "plan" => a.policy.is_some(),
        "reactive" => true,
        other => anyhow::bail!("--expert {other:?}: expected `plan` or `reactive`"),
    };
    let mut learner = match &a.policy {
        Some(p) => {
            if a.perturb_steps > 0 || a.action_noise > 0.0 {
                anyhow::bail!(
                    "--policy (DAgger) takes --beta, not --perturb-steps or --action-noise"
                );
            }
            let source = PolicySource::parse(p)?;
            let mut stvla = a.stvla.clone();
            stvla.seed = a.seed;
            Some(source.factory(&stvla)?()?)
        }
        None => None,
    };
    if a.perturb_steps > 0 && !reactive {
        anyhow::bail!("--perturb-steps needs --expert reactive (the plan expert cannot recover)");
    }
    if reactive && a.action_noise > 0.0 {
        anyhow::bail!("--action-noise is for --expert plan; use --perturb-steps with reactive");
    }
    let mut env = env(cfg, a.width, a.height, true)?;
    let mut store = st_data::EpisodeStore::open_or_create(&a.out)?;
    // Episodes already stored with the same settings (a rerun of a stopped recording) are
    // skipped: with equal settings they would come out bit-identical.
    let recorded = (0..store.len())
        .map(|i| store.read_meta(i))
        .collect::<Result<Vec<_>, _>>()?;
    let mut n_skipped = 0usize;
    let bar = st_core::progress::bar(Some((tasks.len() * ids.len()) as u64), "episodes", true);
    let (mut n_sr, mut n_gcs, mut n_stored) = (0usize, 0usize, 0usize);
    for &task in &tasks {
        for &id in &ids {
            bar.set_message(format!("{} {id}", task.alias()));
            let mut meta = EpisodeMeta {
                task: task.simpler_name().into(),
                episode_id: id.to_string(),
                seed: Some(a.seed),
                source: "st-sim".into(),
                ..EpisodeMeta::default()
            };
            meta.extra
                .insert("assets".into(), env.config().assets.describe());
            let who = a.policy.as_deref().unwrap_or("scripted");
            meta.extra.insert("policy".into(), who.into());
            if a.policy.is_some() {
                meta.extra.insert("dagger_beta".into(), a.beta.to_string());
                meta.extra.insert("label".into(), "reactive expert".into());
            }
            meta.extra.insert("layouts".into(), cfg.layouts.to_string());
            let expert_name = if reactive { "reactive" } else { "plan" };
            meta.extra.insert("expert".into(), expert_name.into());
            if a.perturb_steps > 0 {
                meta.extra
                    .insert("perturb_steps".into(), a.perturb_steps.to_string());
            }
            if a.action_noise > 0.0 {
                meta.extra
                    .insert("action_noise_m".into(), a.action_noise.to_string());
            }
            if recorded.contains(&meta) {
                n_skipped += 1;
                bar.inc(1);
                continue;
            }
            let mut ep = Episode::new(task.instruction(), meta);
            // The observation waiting for its action, with the objects' base-frame positions
            // at that time (the training-only auxiliary targets, `st_data::privileged`).
            let mut pending: Option<(st_sim::Observation, [f64; 3], [f64; 3])> = None;
            let no_depth = a.no_depth;
            let max = task.max_steps();
            let mut cb = |obs: &st_sim::Observation, r: &StepRecord| -> st_sim::error::Result<()> {
                if let Some((prev, src, tgt)) = pending.take() {
                    let mut step = Step::new(
                        prev.rgb.clone(),
                        st_core::Action::from_array(r.label.unwrap_or(r.action)),
                        st_eval::closed_loop::ee_state(&prev),
                    );
                    if !no_depth {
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
            let rec = if let Some(policy) = learner.as_mut() {
                st_eval::closed_loop::run_dagger_episode(
                    &mut env,
                    policy.as_mut(),
                    task,
                    id,
                    a.seed,
                    a.beta,
                    Some(&mut cb),
                )?
            } else if reactive {
                run_reactive_expert(&mut env, task, id, a.seed, a.perturb_steps, Some(&mut cb))?
            } else if a.action_noise > 0.0 {
                run_noisy_expert(&mut env, task, id, a.seed, a.action_noise, Some(&mut cb))?
            } else {
                run_expert(&mut env, task, id, a.seed, Some(&mut cb))?
            };
            n_sr += usize::from(rec.score.success);
            n_gcs += usize::from(rec.score.grasped);
            bar.inc(1);
            if a.only_successful && !rec.score.success {
                continue;
            }
            let cam = if task.is_sink() {
                st_sim::camera::Camera::sink()
            } else {
                st_sim::camera::Camera::flat()
            }
            .at_resolution(a.width, a.height);
            ep.intrinsics = Some(cam.intrinsics);
            ep.camera_pose = Some(st_sim::math::to_pose(&cam.cam_to_world()));
            ep.metrics
                .insert("success".into(), Metric::Bool(rec.score.success));
            ep.metrics
                .insert("grasped".into(), Metric::Bool(rec.score.grasped));
            store.write_episode(&ep)?;
            n_stored += 1;
        }
    }
    bar.finish_and_clear();
    let n = tasks.len() * ids.len() - n_skipped;
    let skipped = if n_skipped > 0 {
        format!("; {n_skipped} skipped, already in the store")
    } else {
        String::new()
    };
    if a.json {
        let summary = serde_json::json!({"out": a.out, "ran": n, "stored": n_stored,
            "skipped": n_skipped, "n_success": n_sr, "n_grasped": n_gcs});
        println!("{}", serde_json::to_string_pretty(&summary)?);
    } else {
        println!(
            "ran {n} episodes, stored {n_stored} into {} (SR {n_sr}/{n}, GCS {n_gcs}/{n}){skipped}",
            a.out.display()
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
    st_core::io::write_atomic(
        &a.out.join("metrics.json"),
        serde_json::to_string_pretty(&metrics)?.as_bytes(),
    )?;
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
