//! `stvla data`: inspect, compute statistics of, export and sample datasets (Bridge RLDS/TFRecord
//! folders and the project's episode stores).

use std::path::{Path, PathBuf};

use anyhow::{bail, Context, Result};
use clap::Subcommand;
use serde::Serialize;
use st_core::progress::ProgressBar;
use st_data::rlds::{for_each_episode, write_episodes, DecodeImages, RldsOptions};
use st_data::stats::{write_statistics, StatsAccumulator};
use st_data::store::{sample_indices, EpisodeStore};
use st_data::targets::{build_targets, TargetConfig};
use st_data::TfdsDataset;

/// Arguments of `stvla data`.
#[derive(clap::Args, Debug)]
pub struct Args {
    #[command(subcommand)]
    command: DataCommand,
}

/// Where episodes come from, shared by every subcommand.
#[derive(clap::Args, Debug, Clone)]
struct SourceArgs {
    /// An RLDS dataset (TFDS version folder, a folder above it, or one shard) or an episode store.
    path: PathBuf,
    /// Split whose shards are read (RLDS only).
    #[arg(long, default_value = "train")]
    split: String,
    /// Camera key below `steps/observation/` (RLDS only; `image` for OXE `bridge` 0.1.0).
    #[arg(long, default_value = "image_0")]
    camera: String,
    /// Count and skip bad records (CRC, protobuf, JPEG) instead of stopping at the first.
    #[arg(long)]
    skip_corrupt: bool,
}

/// Switches of the training-target transform (all on: SpatialVLA's Bridge targets).
#[derive(clap::Args, Debug, Clone)]
struct TargetArgs {
    /// Raw actions: no transform at all.
    #[arg(long)]
    raw: bool,
    /// Keep the first step.
    #[arg(long)]
    keep_first: bool,
    /// Do not binarise the gripper.
    #[arg(long)]
    no_binarize: bool,
    /// Keep the recorded xyz/rpy instead of state deltas.
    #[arg(long)]
    no_state_deltas: bool,
    /// Keep the last step (only without state deltas).
    #[arg(long)]
    keep_last: bool,
}

impl TargetArgs {
    fn config(&self) -> TargetConfig {
        if self.raw {
            return TargetConfig::raw();
        }
        let deltas = !self.no_state_deltas;
        TargetConfig {
            drop_first: !self.keep_first,
            binarize_gripper: !self.no_binarize,
            state_deltas: deltas,
            drop_last: deltas || !self.keep_last,
        }
    }
}

#[derive(Subcommand, Debug)]
enum DataCommand {
    /// Per-episode summary (index, file path, length, instruction, image size, action sums, last
    /// state) and totals.
    Info {
        #[command(flatten)]
        src: SourceArgs,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
    /// Normalisation statistics of the training targets, in SpatialVLA's `statistics` JSON shape.
    Stats {
        #[command(flatten)]
        src: SourceArgs,
        #[command(flatten)]
        targets: TargetArgs,
        /// Output JSON file (an existing one is kept unless `--force`).
        #[arg(long)]
        out: PathBuf,
        /// Overwrite `--out` when it exists.
        #[arg(long)]
        force: bool,
        /// Key of the entry (default: the dataset name and version, e.g. `bridge_dataset/1.0.0`).
        #[arg(long)]
        name: Option<String>,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Export episodes to an episode store (PNG frames + JSON, to look at or train on).
    Export {
        #[command(flatten)]
        src: SourceArgs,
        /// Output store folder (must not hold a store yet).
        #[arg(long)]
        out: PathBuf,
        /// Export at most this many episodes.
        #[arg(long)]
        limit: Option<usize>,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Export a seeded random subset of episodes to an episode store.
    Sample {
        #[command(flatten)]
        src: SourceArgs,
        /// How many episodes.
        #[arg(long)]
        episodes: usize,
        /// Seed of the choice.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Output store folder (must not hold a store yet).
        #[arg(long)]
        out: PathBuf,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// A bar over the episodes of a source: `len` when known (a store's count, or what the
/// dataset's `dataset_info.json` says), a counting spinner otherwise.
fn episode_bar(len: Option<u64>) -> ProgressBar {
    st_core::progress::bar(len, "episodes", true)
}

/// Prints `summary` as JSON when asked, else `text`.
fn print_summary(json: bool, summary: &serde_json::Value, text: &str) -> Result<()> {
    if json {
        println!("{}", serde_json::to_string_pretty(summary)?);
    } else {
        println!("{text}");
    }
    Ok(())
}

/// One line of `stvla data info --json`.
#[derive(Serialize, Debug)]
struct InfoEpisode {
    index: usize,
    file_path: String,
    episode_id: serde_json::Value,
    length: usize,
    instruction: String,
    image_size: [usize; 2],
    action_sum: [f64; 7],
    state_last: [f32; 7],
}

/// `stvla data info --json`.
#[derive(Serialize, Debug)]
struct InfoReport {
    episodes: Vec<InfoEpisode>,
    total_episodes: usize,
    total_steps: usize,
    skipped_records: u64,
}

fn is_store(path: &Path) -> bool {
    path.join("index.json").is_file()
}

fn rlds_options(src: &SourceArgs, decode: DecodeImages) -> RldsOptions {
    RldsOptions {
        camera: src.camera.clone(),
        decode,
    }
}

fn summary(
    index: usize,
    file_path: String,
    episode_id: Option<String>,
    instruction: String,
    image_size: [usize; 2],
    actions: &[[f32; 7]],
    states: &[[f32; 7]],
) -> InfoEpisode {
    let mut action_sum = [0.0f64; 7];
    for a in actions {
        for (s, v) in action_sum.iter_mut().zip(a) {
            *s += f64::from(*v);
        }
    }
    let episode_id = match episode_id {
        Some(id) => id
            .parse::<i64>()
            .map_or_else(|_| serde_json::Value::String(id), serde_json::Value::from),
        None => serde_json::Value::Null,
    };
    InfoEpisode {
        index,
        file_path,
        episode_id,
        length: actions.len(),
        instruction,
        image_size,
        action_sum,
        state_last: states.last().copied().unwrap_or([0.0; 7]),
    }
}

/// Calls `f(position, actions, states)` for each episode of the source; returns the skip count.
fn for_each_trajectory(
    src: &SourceArgs,
    mut f: impl FnMut(usize, &[[f32; 7]], &[[f32; 7]]),
) -> Result<u64> {
    if is_store(&src.path) {
        let store = EpisodeStore::open(&src.path)?;
        let bar = episode_bar(Some(store.len() as u64));
        for i in 0..store.len() {
            let ep = store.read_episode(i)?;
            f(i, &ep.actions(), &ep.states());
            bar.inc(1);
        }
        bar.finish_and_clear();
        return Ok(0);
    }
    let ds = TfdsDataset::open(&src.path, &src.split)?;
    let opts = rlds_options(src, DecodeImages::None);
    let bar = episode_bar(ds.expected_episodes());
    let skipped = for_each_episode(&ds, &opts, src.skip_corrupt, |i, e| {
        f(i, &e.actions, &e.states);
        bar.inc(1);
        Ok(true)
    });
    bar.finish_and_clear();
    Ok(skipped?)
}

fn info(src: &SourceArgs) -> Result<InfoReport> {
    let mut episodes = Vec::new();
    let skipped = if is_store(&src.path) {
        let store = EpisodeStore::open(&src.path)?;
        let bar = episode_bar(Some(store.len() as u64));
        for i in 0..store.len() {
            bar.inc(1);
            let ep = store.read_episode(i)?;
            let e = &store.entries()[i];
            episodes.push(summary(
                i,
                ep.meta.file_path.clone(),
                (!ep.meta.episode_id.is_empty()).then(|| ep.meta.episode_id.clone()),
                ep.instruction.clone(),
                e.image_size,
                &ep.actions(),
                &ep.states(),
            ));
        }
        bar.finish_and_clear();
        0
    } else {
        let ds = TfdsDataset::open(&src.path, &src.split)?;
        let opts = rlds_options(src, DecodeImages::First);
        let bar = episode_bar(ds.expected_episodes());
        let skipped = for_each_episode(&ds, &opts, src.skip_corrupt, |i, e| {
            bar.inc(1);
            episodes.push(summary(
                i,
                e.file_path.clone(),
                e.episode_id.map(|v| v.to_string()),
                e.instruction.clone(),
                e.image_size,
                &e.actions,
                &e.states,
            ));
            Ok(true)
        });
        bar.finish_and_clear();
        skipped?
    };
    Ok(InfoReport {
        total_episodes: episodes.len(),
        total_steps: episodes.iter().map(|e| e.length).sum(),
        skipped_records: skipped,
        episodes,
    })
}

fn print_info(r: &InfoReport) {
    println!(
        "index  length    image  instruction                                   file_path                                 action_sum  /  state_last"
    );
    let fmt = |v: &[f64]| {
        v.iter()
            .map(|x| format!("{x:+.4}"))
            .collect::<Vec<_>>()
            .join(" ")
    };
    for e in &r.episodes {
        let tail = |s: &str, n: usize| {
            let c: Vec<char> = s.chars().collect();
            if c.len() > n {
                format!("...{}", c[c.len() - (n - 3)..].iter().collect::<String>())
            } else {
                s.to_string()
            }
        };
        let state: Vec<f64> = e.state_last.iter().map(|&v| f64::from(v)).collect();
        println!(
            "{:>5}  {:>6}  {:>7}  {:<44}  {:<40}  [{}]  /  [{}]",
            e.index,
            e.length,
            format!("{}x{}", e.image_size[0], e.image_size[1]),
            tail(&e.instruction, 44),
            tail(&e.file_path, 40),
            fmt(&e.action_sum),
            fmt(&state)
        );
    }
    println!(
        "total: {} episodes, {} steps, {} episodes skipped or lost (corrupt records)",
        r.total_episodes, r.total_steps, r.skipped_records
    );
}

fn stats(
    src: &SourceArgs,
    targets: &TargetArgs,
    out: &Path,
    name: Option<&str>,
    json: bool,
) -> Result<()> {
    let cfg = targets.config();
    let mut acc = StatsAccumulator::new();
    let mut err = None;
    let skipped = for_each_trajectory(src, |i, a, s| match build_targets(a, s, &cfg) {
        Ok(t) => acc.add_episode(&t.actions),
        Err(e) => {
            err.get_or_insert_with(|| format!("episode {i}: {e}"));
        }
    })?;
    if let Some(e) = err {
        bail!(e);
    }
    let stats = acc.finish(None)?;
    let key = match name {
        Some(n) => n.to_string(),
        None if is_store(&src.path) => "episode_store".to_string(),
        None => TfdsDataset::open(&src.path, &src.split)?.source_name(),
    };
    write_statistics(out, &key, &stats)?;
    print_summary(
        json,
        &serde_json::json!({"out": out, "key": key, "num_transitions": stats.num_transitions,
            "num_trajectories": stats.num_trajectories, "skipped_records": skipped}),
        &format!(
            "{}: statistics of {} transitions from {} episodes ({} skipped or lost) as `{key}`",
            out.display(),
            stats.num_transitions,
            stats.num_trajectories,
            skipped
        ),
    )
}

/// Streams episodes of the source whose position passes `keep` into a new store.
/// Returns `(written, skipped)`.
fn export(
    src: &SourceArgs,
    out: &Path,
    keep: impl Fn(usize) -> bool,
    limit: usize,
) -> Result<(usize, u64)> {
    let mut store = EpisodeStore::create(out)?;
    if is_store(&src.path) {
        let from = EpisodeStore::open(&src.path)?;
        let bar = episode_bar(Some(from.len() as u64));
        let mut n = 0usize;
        for i in (0..from.len()).filter(|&i| keep(i)).take(limit) {
            store.write_episode(&from.read_episode(i)?)?;
            n += 1;
            bar.set_position(i as u64 + 1);
        }
        bar.finish_and_clear();
        return Ok((n, 0));
    }
    let ds = TfdsDataset::open(&src.path, &src.split)?;
    let bar = episode_bar(ds.expected_episodes());
    let done = write_episodes(
        &ds,
        &rlds_options(src, DecodeImages::None),
        src.skip_corrupt,
        &mut store,
        |i| {
            bar.set_position(i as u64 + 1);
            keep(i)
        },
        limit,
        |err| tracing::warn!("skipping {err}"),
    );
    bar.finish_and_clear();
    Ok(done?)
}

/// The summary of an export; `picked`: the positions a sample chose.
fn print_export(
    out: &Path,
    (written, skipped): (usize, u64),
    picked: Option<&[usize]>,
    json: bool,
) -> Result<()> {
    let mut summary =
        serde_json::json!({"out": out, "written": written, "skipped_records": skipped});
    if let Some(p) = picked {
        summary["picked"] = p.into();
    }
    print_summary(
        json,
        &summary,
        &format!(
            "{}: wrote {written} episodes ({skipped} skipped or lost)",
            out.display()
        ),
    )
}

/// Runs `stvla data`.
pub fn run(args: Args) -> Result<()> {
    match args.command {
        DataCommand::Info { src, json } => {
            let r = info(&src)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&r)?);
            } else {
                print_info(&r);
            }
            Ok(())
        }
        DataCommand::Stats {
            src,
            targets,
            out,
            force,
            name,
            json,
        } => {
            if out.exists() && !force {
                bail!("{}: exists; pass --force to overwrite it", out.display());
            }
            stats(&src, &targets, &out, name.as_deref(), json)
        }
        DataCommand::Export {
            src,
            out,
            limit,
            json,
        } => {
            let done = export(&src, &out, |_| true, limit.unwrap_or(usize::MAX))?;
            print_export(&out, done, None, json)
        }
        DataCommand::Sample {
            src,
            episodes,
            seed,
            out,
            json,
        } => {
            let mut total = 0usize;
            for_each_trajectory(&src, |_, _, _| total += 1)?;
            let picked = sample_indices(total, episodes, seed)
                .with_context(|| format!("sampling from {}", src.path.display()))?;
            if !json {
                println!(
                    "picked {} of {total} episodes with seed {seed}: {picked:?}",
                    picked.len()
                );
            }
            let done = export(&src, &out, |i| picked.binary_search(&i).is_ok(), usize::MAX)?;
            print_export(&out, done, Some(&picked), json)
        }
    }
}
