//! `stvla train --dagger-rounds N`: DAgger (Ross, Gordon, Bagnell 2011) in the simulator.
//! Each round rolls the current policy out on new training layouts (each step the expert's
//! action with probability beta, DAgger's mixture), stores every visited state with the
//! reactive expert's action as its label into the store, continues training from the last
//! checkpoint on the aggregated store, and evaluates the result on held-out layouts.
//!
//! ```text
//! RUN/
//!   dagger.json             the settings (training template and rounds)
//!   rounds.jsonl            one line per finished round: beta, episodes, store size, GCS, SR
//!   rounds.png              mean GCS and SR per round on the held-out layouts
//!   round-NN/recorded.json  the round's rollouts are in the store
//!   round-NN/train/         the round's training run (`stvla train` layout)
//!   round-NN/ck/            its exported checkpoint, the next round's policy
//!   round-NN/eval/          its closed-loop evaluation (`stvla eval` layout)
//! ```
//!
//! Every stage is skipped when its output exists; a stopped recording skips the episodes it
//! stored, a stopped training resumes from its checkpoint and a stopped evaluation from its
//! finished episodes, so `stvla train resume RUN` continues exactly where a run stopped.

use std::path::{Path, PathBuf};

use anyhow::{bail, ensure, Context};
use serde::{Deserialize, Serialize};
use st_core::json::write_json;
use st_sim::LayoutSet;
use st_train::config::TrainConfig;
use st_train::{RunOptions, Trainer};

use super::eval::{evaluate, Setting};
use super::policy::StVlaArgs;
use super::sim::{env_config, record, RecordArgs};

/// The DAgger options of `stvla train`.
#[derive(clap::Args, Debug, Clone)]
pub struct DaggerArgs {
    /// DAgger: this many rounds of (roll out the current policy, label every visited state
    /// with the reactive expert, add them to --data, continue training, evaluate on held-out
    /// layouts), starting from --base. 0: plain training.
    #[arg(long, default_value_t = 0)]
    pub dagger_rounds: usize,
    /// Rollouts per task and round.
    #[arg(long, default_value_t = 24)]
    pub dagger_episodes: usize,
    /// The expert's share of the executed actions in round 1 (DAgger's beta).
    #[arg(long, default_value_t = 0.5)]
    pub dagger_beta: f64,
    /// Beta of round r is `dagger_beta * dagger_beta_decay^(r - 1)`.
    #[arg(long, default_value_t = 0.5)]
    pub dagger_beta_decay: f64,
    /// Layouts of the rollouts (never the held-out ones).
    #[arg(long, default_value = "random:100")]
    pub dagger_layouts: String,
    /// Episode id of the first rollout of round 1 (later rounds follow on): keep it past the
    /// ids the store's expert episodes used, so every round sees new layouts.
    #[arg(long, default_value_t = 1000)]
    pub dagger_first_episode: usize,
    /// Held-out layouts of each round's evaluation.
    #[arg(long, default_value = "random:200")]
    pub dagger_eval_layouts: String,
    /// Episodes per task of each round's evaluation.
    #[arg(long, default_value = "0..8")]
    pub dagger_eval_episodes: String,
    /// Frame size of the rollouts and evaluations, `WxH`.
    #[arg(long, default_value = "320x240", value_parser = parse_size)]
    pub dagger_image: (usize, usize),
    /// Assets folder (as `stvla sim --assets`).
    #[arg(long)]
    pub dagger_assets: Option<PathBuf>,
}

fn parse_size(s: &str) -> Result<(usize, usize), String> {
    let (w, h) = s
        .split_once('x')
        .ok_or_else(|| format!("expected WxH, got {s:?}"))?;
    let p = |v: &str| v.trim().parse::<usize>().map_err(|e| format!("{s:?}: {e}"));
    let (w, h) = (p(w)?, p(h)?);
    if w == 0 || h == 0 {
        return Err(format!("{s:?}: width and height must be positive"));
    }
    Ok((w, h))
}

/// What `RUN/dagger.json` holds.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct DaggerSettings {
    /// The training settings of every round (`base` is round 1's policy; later rounds start
    /// from the previous round's checkpoint, with its statistics).
    pub train: TrainConfig,
    /// Rounds.
    pub rounds: usize,
    /// Rollouts per task and round.
    pub episodes: usize,
    /// Round 1's beta.
    pub beta: f64,
    /// Beta's factor per round.
    pub beta_decay: f64,
    /// Layouts of the rollouts.
    pub layouts: String,
    /// First rollout id.
    pub first_episode: usize,
    /// Held-out layouts.
    pub eval_layouts: String,
    /// Evaluation episodes per task.
    pub eval_episodes: String,
    /// Frame size `[width, height]`.
    pub image: [usize; 2],
    /// Assets folder.
    pub assets: Option<PathBuf>,
}

/// One line of `rounds.jsonl`.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct RoundMetrics {
    /// Round (1-based).
    pub round: usize,
    /// The expert's share of the executed actions.
    pub beta: f64,
    /// Rollout episode ids of the round, `A..B`.
    pub episodes: String,
    /// Episodes in the store after the round's rollouts.
    pub store_episodes: usize,
    /// Training samples of the round's training.
    pub train_samples: usize,
    /// Mean GCS over tasks on the held-out layouts.
    pub mean_gcs: f64,
    /// Mean SR over tasks on the held-out layouts.
    pub mean_sr: f64,
    /// Per task `[gcs, sr]`.
    pub per_task: std::collections::BTreeMap<String, [f64; 2]>,
}

/// Settings from the command line (`train` already parsed from the training options).
pub fn settings(train: TrainConfig, a: &DaggerArgs) -> anyhow::Result<DaggerSettings> {
    let s = DaggerSettings {
        train,
        rounds: a.dagger_rounds,
        episodes: a.dagger_episodes,
        beta: a.dagger_beta,
        beta_decay: a.dagger_beta_decay,
        layouts: a.dagger_layouts.clone(),
        first_episode: a.dagger_first_episode,
        eval_layouts: a.dagger_eval_layouts.clone(),
        eval_episodes: a.dagger_eval_episodes.clone(),
        image: [a.dagger_image.0, a.dagger_image.1],
        assets: a.dagger_assets.clone(),
    };
    check(&s)?;
    Ok(s)
}

fn check(s: &DaggerSettings) -> anyhow::Result<()> {
    ensure!(s.rounds > 0, "--dagger-rounds must be at least 1");
    ensure!(s.episodes > 0, "--dagger-episodes must be at least 1");
    ensure!(
        (0.0..=1.0).contains(&s.beta) && (0.0..=1.0).contains(&s.beta_decay),
        "--dagger-beta and --dagger-beta-decay must be in 0..1 (got {} and {})",
        s.beta,
        s.beta_decay
    );
    let Some(base) = &s.train.base else {
        bail!("DAgger needs --base: the policy of the first round's rollouts");
    };
    ensure!(
        base.join("config.json").is_file(),
        "--base {}: not a checkpoint directory (no config.json)",
        base.display()
    );
    let train = LayoutSet::parse(&s.layouts)?;
    let held_out = LayoutSet::parse(&s.eval_layouts)?;
    ensure!(
        train != held_out,
        "--dagger-layouts and --dagger-eval-layouts are both {train}: the evaluation must use \
         layouts the rollouts never saw"
    );
    let last = s.first_episode + s.rounds * s.episodes;
    train.check_episode(last.saturating_sub(1))?;
    s.train.validate()?;
    Ok(())
}

/// Checks that every episode of the store carries expert labels: recorded by `stvla sim
/// record` with an expert (the plan or reactive one, or an earlier DAgger round's reactive
/// labels). A dataset without them (Bridge, a policy's own rollouts) cannot be aggregated with.
fn check_store(store: &Path) -> anyhow::Result<usize> {
    let s = st_data::EpisodeStore::open(store).with_context(|| {
        format!(
            "--data {}: DAgger aggregates into an episode store",
            store.display()
        )
    })?;
    for i in 0..s.len() {
        let m = s.read_meta(i)?;
        let labelled = m.source == "st-sim" && m.extra.contains_key("expert");
        ensure!(
            labelled,
            "--data {}: episode {i} ({} {}, source {:?}) has no expert labels (no `expert` in \
             its meta); DAgger needs a store recorded by `stvla sim record` (e.g. --expert \
             reactive)",
            store.display(),
            m.task,
            m.episode_id,
            m.source
        );
    }
    Ok(s.len())
}

/// Starts a DAgger run in `out`.
pub fn start(s: DaggerSettings, out: &Path, progress: bool) -> anyhow::Result<()> {
    let meta = out.join("dagger.json");
    ensure!(
        !meta.exists() && !out.join("config.json").exists(),
        "{} already holds a run; continue it with `stvla train resume {}` or pick another --out",
        out.display(),
        out.display()
    );
    check_store(&s.train.data)?;
    std::fs::create_dir_all(out).with_context(|| format!("creating {}", out.display()))?;
    write_json(&meta, &s)?;
    rounds(&s, out, progress)
}

/// Whether `run` is a DAgger run.
pub fn is_dagger_run(run: &Path) -> bool {
    run.join("dagger.json").is_file()
}

/// Continues the DAgger run in `run`.
pub fn resume(run: &Path, progress: bool) -> anyhow::Result<()> {
    let path = run.join("dagger.json");
    let s: DaggerSettings = serde_json::from_slice(
        &std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?,
    )
    .with_context(|| format!("{}: not DAgger settings", path.display()))?;
    check(&s)?;
    check_store(&s.train.data)?;
    rounds(&s, run, progress)
}

fn round_dir(run: &Path, r: usize) -> PathBuf {
    run.join(format!("round-{r:02}"))
}

fn learner_args(s: &DaggerSettings, seed: u64) -> StVlaArgs {
    StVlaArgs {
        traces: s.train.traces,
        buffer: s.train.buffer,
        trace_window: s.train.trace_window,
        depth: s.train.depth,
        seed,
        // The rollouts and evaluations run where the rounds train.
        compute: super::compute::ComputeArgs {
            device: s.train.device,
            dtype: st_model::Precision::F32,
        },
        ..StVlaArgs::default()
    }
}

fn rounds(s: &DaggerSettings, run: &Path, progress: bool) -> anyhow::Result<()> {
    let mut done: Vec<RoundMetrics> = Vec::new();
    let seed = s.train.seed;
    for r in 1..=s.rounds {
        let dir = round_dir(run, r);
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let policy = if r == 1 {
            s.train.base.clone().context("DAgger needs --base")?
        } else {
            round_dir(run, r - 1).join("ck")
        };
        let beta = s.beta * s.beta_decay.powi(i32::try_from(r - 1).unwrap_or(i32::MAX));
        let lo = s.first_episode + (r - 1) * s.episodes;
        let episodes = format!("{lo}..{}", lo + s.episodes);
        tracing::info!(
            "DAgger round {r}/{}: rollouts {episodes} of {} with beta {beta}",
            s.rounds,
            policy.display()
        );
        let recorded = dir.join("recorded.json");
        if !recorded.exists() {
            let mut env = env_config("train (DAgger rollouts)", s.assets.as_deref(), &s.layouts)?;
            env.width = s.image[0];
            env.height = s.image[1];
            record(
                &env,
                &RecordArgs {
                    tasks: "all".into(),
                    episodes: episodes.clone(),
                    seed: seed + r as u64,
                    out: s.train.data.clone(),
                    width: s.image[0],
                    height: s.image[1],
                    no_depth: false,
                    action_noise: 0.0,
                    only_successful: false,
                    expert: "reactive".into(),
                    perturb_steps: 0,
                    policy: Some(policy.display().to_string()),
                    beta,
                    stvla: learner_args(s, seed),
                    json: false,
                },
            )?;
            write_json(
                &recorded,
                &serde_json::json!({"episodes": episodes, "beta": beta}),
            )?;
        }
        let store_episodes = st_data::EpisodeStore::open(&s.train.data)?.len();
        let train_dir = dir.join("train");
        let ck = dir.join("ck");
        if !ck.join("config.json").exists() {
            let mut t = if train_dir.join("config.json").exists() {
                Trainer::resume(&train_dir)?
            } else {
                let cfg = TrainConfig {
                    base: Some(policy.clone()),
                    preset: None,
                    fit_grids: false,
                    base_stats: true,
                    ..s.train.clone()
                };
                Trainer::create(cfg, &train_dir)?
            };
            t.train(RunOptions {
                progress,
                stop_after: None,
            })?;
            drop(t);
            st_train::export::export(&train_dir, &ck)
                .with_context(|| format!("exporting {}", train_dir.display()))?;
        }
        let info_path = train_dir.join("data.json");
        let data: st_train::trainer::DataInfo = serde_json::from_slice(
            &std::fs::read(&info_path)
                .with_context(|| format!("reading {}", info_path.display()))?,
        )?;
        let train_samples = data.train_samples;
        let mut env = env_config(
            "train (DAgger evaluation)",
            s.assets.as_deref(),
            &s.eval_layouts,
        )?;
        env.width = s.image[0];
        env.height = s.image[1];
        let info = evaluate(&Setting {
            label: Some(format!("DAgger round {r}")),
            policy: ck.display().to_string(),
            stvla: learner_args(s, 0),
            tasks: "all".into(),
            episodes: s.eval_episodes.clone(),
            seed: 0,
            jobs: 1,
            video_width: 0,
            video_format: st_eval::video::VideoFormat::Gif,
            out: dir.join("eval"),
            shard: None,
            env,
        })?;
        done.push(RoundMetrics {
            round: r,
            beta,
            episodes,
            store_episodes,
            train_samples,
            mean_gcs: info.mean_over_tasks[0],
            mean_sr: info.mean_over_tasks[1],
            per_task: info
                .per_task
                .iter()
                .map(|t| (t.task.clone(), [t.rates.gcs, t.rates.sr]))
                .collect(),
        });
        write_rounds(run, &done)?;
        tracing::info!(
            "DAgger round {r}: held-out GCS {:.1} %, SR {:.1} %",
            100.0 * info.mean_over_tasks[0],
            100.0 * info.mean_over_tasks[1]
        );
    }
    println!(
        "DAgger run: {} ({} rounds; rounds.jsonl, rounds.png)",
        run.display(),
        s.rounds
    );
    Ok(())
}

fn write_rounds(run: &Path, done: &[RoundMetrics]) -> anyhow::Result<()> {
    let mut text = String::new();
    for m in done {
        text += &serde_json::to_string(m)?;
        text.push('\n');
    }
    st_core::io::write_atomic(&run.join("rounds.jsonl"), text.as_bytes())?;
    let bars: Vec<st_eval::chart::Bars> = done
        .iter()
        .map(|m| st_eval::chart::Bars {
            label: format!("round {} (beta {:.2})", m.round, m.beta),
            gcs: m.mean_gcs,
            sr: m.mean_sr,
        })
        .collect();
    let img = st_eval::chart::bar_chart("DAgger: held-out GCS and SR per round", &bars);
    let mut png = Vec::new();
    img.write_to(&mut std::io::Cursor::new(&mut png), image::ImageFormat::Png)
        .context("encoding rounds.png")?;
    st_core::io::write_atomic(&run.join("rounds.png"), &png)?;
    Ok(())
}
