//! Training examples: episodes of an [`EpisodeStore`] turned into model inputs and targets.
//!
//! Each sample (from `st-data`'s [`SampleIter`], so the Spatial Traces are computed by the same
//! pipeline as at inference, or from the raw depth with [`TraceMode::None`]) becomes the prompt
//! (`N x <image>`, `<bos>`, the lower-cased instruction, `"\n"`), the 12 target action ids of its
//! chunk (normalised with the training data's q01/q99, encoded on the base's grids) and `<eos>`.
//! Episodes are split into training and validation by the seed; the statistics are computed
//! from the training episodes only.

use std::path::{Path, PathBuf};
use std::sync::Arc;

use crate::samples::{SampleConfig, SampleDepth, SampleIter, SampleTracker, TrainingSample};
use candle_core::{Device, Tensor};
use rand::{Rng, SeedableRng};
use st_core::DepthSource;
use st_data::rlds::rlds_to_store;
use st_data::stats::{DatasetStats, StatsAccumulator};
use st_data::targets::{build_targets, Execution};
use st_data::{EpisodeStore, RldsOptions, TfdsDataset};
use st_model::action_tokenizer::{normalize, ActionTokenizer};
use st_model::bins::fit_bin_policy;
use st_model::cotracker::CoTrackerTracker;
use st_model::processor::{ActionStats, BinPolicy, ProcessorConfig};
use st_model::prompt::{prompt_ids, InputMode, TRACEVLA_SEPARATOR};
use st_model::{Checkpoint, LoadOptions, SpatialVlaConfig, ZoeDepthEstimator};
use st_traces::{PointTracker, TraceMode};

use crate::config::TrainConfig;
use crate::error::{Result, TrainError};

/// One training example, ready for the model.
#[derive(Debug, Clone)]
pub struct Example {
    /// Episode index in the store.
    pub episode: usize,
    /// Step of the frame.
    pub step: usize,
    /// Pixels [N, 3, S, S]: the frame, and for TraceVLA-style examples the traced frame; as u8
    /// (0..=255, the area-resized values rounded: a quarter of the memory of a whole store's
    /// examples) or f32 in [0, 1]. The loss turns u8 into `v / 255`.
    pub pixel_values: Tensor,
    /// (Traced) depth [N, S, S] in metres, one per image.
    pub depth: Tensor,
    /// Prompt, then the 12 action ids, then eos.
    pub input_ids: Vec<u32>,
    /// Length of the prompt (the bidirectional prefix).
    pub prompt_len: usize,
    /// The 12 target action ids.
    pub action_ids: Vec<u32>,
    /// The normalised target actions of the chunk (4 x 7).
    pub actions: Vec<[f64; 7]>,
    /// The privileged auxiliary target (object offsets from the TCP, decimetres), when recorded.
    pub aux: Option<[f32; st_data::privileged::AUX_DIM]>,
}

/// How instructions become ids.
#[derive(Debug, Clone)]
pub enum TextEncoder {
    /// The checkpoint's `tokenizer.json`.
    Tokenizer(Box<tokenizers::Tokenizer>),
    /// No tokenizer (tiny models): [`st_model::prompt::byte_text_ids`].
    Bytes {
        /// The model's `<image>` id (text ids stay below it).
        image_token_index: u32,
    },
}

impl TextEncoder {
    /// Ids of the lower-cased instruction followed by `"\n"` (no bos).
    pub fn encode(&self, instruction: &str) -> Result<Vec<u32>> {
        let text = format!("{}\n", instruction.trim().to_lowercase());
        match self {
            Self::Tokenizer(t) => Ok(t
                .encode(text.as_str(), false)
                .map_err(|e| TrainError::Data(format!("tokenizer on `{instruction}`: {e}")))?
                .get_ids()
                .to_vec()),
            Self::Bytes { image_token_index } => {
                Ok(st_model::prompt::byte_text_ids(&text, *image_token_index))
            }
        }
    }
}

/// The examples of a run and what they were made from.
#[derive(Debug, Clone)]
pub struct Dataset {
    /// Training examples, in store order (episode, step).
    pub train: Vec<Example>,
    /// Validation examples.
    pub val: Vec<Example>,
    /// Training episodes (store indices, sorted).
    pub train_episodes: Vec<usize>,
    /// Validation episodes (store indices, sorted).
    pub val_episodes: Vec<usize>,
    /// Statistics of the training targets (SpatialVLA's shape).
    pub stats: DatasetStats,
    /// Intrinsics [1, 3, 3] scaled to the model input.
    pub intrinsics: Tensor,
    /// The action grids the targets are encoded on: the base's, or fitted to the training
    /// targets ([`TrainConfig::fit_grids`]).
    pub bin_policy: BinPolicy,
}

/// Splits `0..n` into (train, val) episode lists, both sorted: a seeded shuffle, the first
/// `val` held out, then `train` (or all the rest).
pub fn split_episodes(
    n: usize,
    train: Option<usize>,
    val: usize,
    seed: u64,
) -> Result<(Vec<usize>, Vec<usize>)> {
    let want = train.unwrap_or(n.saturating_sub(val));
    if want == 0 || want + val > n {
        return Err(TrainError::Data(format!(
            "the store has {n} episodes; asked for {want} training and {val} validation episodes"
        )));
    }
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed ^ 0x5350_4c49_5400_0000);
    let mut all: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        all.swap(i, j);
    }
    let mut v = all[..val].to_vec();
    let mut t = all[val..val + want].to_vec();
    v.sort_unstable();
    t.sort_unstable();
    Ok((t, v))
}

/// Where the samples' depth and tracks come from, beyond the episodes and [`TrainConfig`].
#[derive(Debug, Clone, Default)]
pub struct SampleSources {
    /// Depth estimated from RGB (`--depth zoe`).
    pub depth: Option<SampleDepth>,
    /// A tracker other than Lucas–Kanade.
    pub tracker: Option<SampleTracker>,
}

impl SampleSources {
    /// The sources `cfg` asks for: ZoeDepth from the base checkpoint `ckpt` (in `base`) with
    /// `--depth zoe`, CoTracker3 from its weights with `cfg.cotracker`.
    pub fn from_config(cfg: &TrainConfig, ckpt: &Checkpoint, base: &Path) -> Result<Self> {
        let depth = match cfg.depth {
            DepthSource::Observation => None,
            DepthSource::Zoe => {
                let zoe = ckpt.load_zoedepth(&LoadOptions::default())?;
                let size = ckpt.config.vision_config.image_size;
                Some(SampleDepth {
                    estimator: Arc::new(ZoeDepthEstimator::new(zoe, size)),
                    id: format!("zoedepth {} at {size}", base.display()),
                })
            }
        };
        let tracker = match &cfg.cotracker {
            None => None,
            Some(c) => {
                let t =
                    CoTrackerTracker::load_offline(&c.weights, (c.resolution[0], c.resolution[1]))?;
                let id = format!(
                    "cotracker3 {} at {}x{}",
                    c.weights.display(),
                    c.resolution[0],
                    c.resolution[1]
                );
                let make = move || -> Box<dyn PointTracker> { Box::new(t.clone()) };
                Some(SampleTracker {
                    make: Arc::new(make),
                    id,
                })
            }
        };
        Ok(Self { depth, tracker })
    }
}

fn samples_of(
    store: &EpisodeStore,
    episodes: &[usize],
    cfg: &TrainConfig,
    sources: &SampleSources,
) -> Result<Vec<TrainingSample>> {
    let mut sc = SampleConfig {
        depth: sources.depth.clone(),
        tracker: sources.tracker.clone(),
        targets: cfg.targets.config(),
        ..SampleConfig::default()
    };
    match cfg.traces {
        TraceMode::None => return raw_samples(store, episodes, &sc),
        TraceMode::A => sc.traces.depth.variant = st_traces::DepthVariant::A,
        TraceMode::B => sc.traces.depth.variant = st_traces::DepthVariant::B,
        TraceMode::C => sc.traces.depth.variant = st_traces::DepthVariant::C,
        TraceMode::TraceVla => sc.overlay = true,
    }
    sc.traces.buffer = cfg.buffer;
    sc.traces.select.window = cfg.trace_window;
    sc.cache_dir.clone_from(&cfg.trace_cache);
    SampleIter::new(store, episodes.to_vec(), sc)?
        .map(|s| s.map_err(TrainError::from))
        .collect()
}

/// Samples with the untouched depth (no traces), chunked and padded as [`SampleIter`] does.
fn raw_samples(
    store: &EpisodeStore,
    episodes: &[usize],
    sc: &SampleConfig,
) -> Result<Vec<TrainingSample>> {
    let mut out = Vec::new();
    for &e in episodes {
        let ep = store.read_episode(e)?;
        let dir = store.episode_dir(e)?;
        let t = build_targets(&ep.actions(), &ep.states(), &sc.targets)?;
        let n = t.actions.len();
        for (i, &frame) in t.frames.iter().enumerate() {
            let step = &ep.steps[frame];
            let depth = sc.frame_depth(step, frame, &dir)?;
            let (mut actions, mut action_pad) = (Vec::new(), Vec::new());
            for k in 0..sc.chunk {
                actions.push(t.actions[(i + k).min(n - 1)]);
                action_pad.push(i + k >= n);
            }
            out.push(TrainingSample {
                episode: e,
                step: frame,
                instruction: ep.instruction.clone(),
                rgb: step.rgb.clone(),
                traced_depth: depth,
                num_traces: 0,
                traced_rgb: None,
                actions,
                action_pad,
                aux: st_data::privileged::object_offsets(step),
            });
        }
    }
    Ok(out)
}

/// The intrinsics of `processor` (`key`, else `default`) scaled to an `s` x `s` input, [1, 3, 3].
pub fn intrinsics_tensor(processor: &ProcessorConfig, key: &str, s: usize) -> Result<Tensor> {
    let entry = processor
        .intrinsic_config
        .get(key)
        .or_else(|| processor.intrinsic_config.get("default"))
        .ok_or_else(|| {
            TrainError::Data(format!(
                "processor_config.json has no intrinsic_config `{key}` or `default`"
            ))
        })?;
    let k = entry.scaled(s, s);
    let v: Vec<f32> = k.iter().flatten().map(|&x| x as f32).collect();
    Ok(Tensor::from_vec(v, (1, 3, 3), &Device::Cpu)?)
}

/// The q01/q99/mask of `stats` in the model crate's shape.
#[must_use]
pub fn action_stats(stats: &DatasetStats) -> ActionStats {
    ActionStats {
        q01: stats.action.q01.clone(),
        q99: stats.action.q99.clone(),
        mask: Some(stats.action.mask.clone()),
    }
}

/// The model's pixels of `img` at `s` x `s` as u8: the area-resized values times 255, rounded.
fn pixels_u8(img: &st_core::Rgb8Image, s: usize, dev: &Device) -> Result<Tensor> {
    let p = st_model::preprocess::rgb_to_pixels(img, s, dev)?;
    Ok(p.affine(255.0, 0.0)?
        .round()?
        .clamp(0f32, 255f32)?
        .to_dtype(candle_core::DType::U8)?)
}

fn to_examples(
    samples: Vec<TrainingSample>,
    model: &SpatialVlaConfig,
    tok: &ActionTokenizer,
    stats: &ActionStats,
    text: &TextEncoder,
) -> Result<Vec<Example>> {
    let s = model.vision_config.image_size;
    let dev = Device::Cpu;
    let mut out = Vec::with_capacity(samples.len());
    let mut cached: Option<(String, Vec<u32>)> = None;
    for smp in samples {
        let text_ids = match &cached {
            Some((i, ids)) if *i == smp.instruction => ids.clone(),
            _ => {
                let ids = text.encode(&smp.instruction)?;
                cached = Some((smp.instruction.clone(), ids.clone()));
                ids
            }
        };
        let mode = if smp.traced_rgb.is_some() {
            InputMode::TraceVla {
                separator: TRACEVLA_SEPARATOR,
            }
        } else {
            InputMode::Single
        };
        let mut input_ids = prompt_ids(
            mode,
            model.image_token_index,
            model.vision_config.num_patches(),
            model.bos_token_id,
            &text_ids,
        );
        let prompt_len = input_ids.len();
        let mut actions = Vec::with_capacity(smp.actions.len());
        let mut action_ids = Vec::with_capacity(3 * smp.actions.len());
        for a in &smp.actions {
            let a64: [f64; 7] = a.map(f64::from);
            let n = normalize(&a64, stats);
            action_ids.extend(tok.encode(&n));
            actions.push(n);
        }
        input_ids.extend(&action_ids);
        input_ids.push(model.eos_token_id);
        let mut pixel_values = pixels_u8(&smp.rgb, s, &dev)?;
        let mut depth = st_model::preprocess::depth_to_tensor(&smp.traced_depth, s, &dev)?;
        if let Some(traced) = &smp.traced_rgb {
            let t = pixels_u8(traced, s, &dev)?;
            pixel_values = Tensor::cat(&[&pixel_values, &t], 0)?;
            depth = Tensor::cat(&[&depth, &depth], 0)?;
        }
        out.push(Example {
            episode: smp.episode,
            step: smp.step,
            pixel_values,
            depth,
            input_ids,
            prompt_len,
            action_ids,
            actions,
            aux: smp.aux,
        });
    }
    Ok(out)
}

/// The episode store of `cfg.data`: the folder itself when it is a store; for a TFDS/RLDS
/// dataset folder (Bridge), a store converted from it once into `run/rlds_store` (Bridge has no
/// depth: train it with `--depth zoe`).
pub fn store_dir(cfg: &TrainConfig, run: &Path) -> Result<PathBuf> {
    if cfg.data.join("index.json").exists() {
        return Ok(cfg.data.clone());
    }
    let converted = run.join("rlds_store");
    if converted.join("index.json").exists() {
        return Ok(converted);
    }
    let Ok(ds) = TfdsDataset::open(&cfg.data, "train") else {
        return Err(TrainError::Data(format!(
            "{}: neither an episode store (no index.json) nor an RLDS dataset folder; record \
             a store with `stvla sim record`, or point --data at a Bridge RLDS folder \
             (bridge_dataset/1.0.0)",
            cfg.data.display()
        )));
    };
    tracing::info!(
        "converting the RLDS dataset {} into the episode store {}",
        cfg.data.display(),
        converted.display()
    );
    let n = rlds_to_store(&ds, &RldsOptions::default(), &converted)?;
    tracing::info!("{n} episodes converted");
    Ok(converted)
}

/// Loads the episode store at `store` (see [`store_dir`]), splits it, computes the training
/// statistics (or takes `base_stats`) and builds the examples for `model` with `processor`'s
/// grids and intrinsics, the depth and tracks from `sources`.
///
/// The statistics and grids come from the episodes' targets alone (`episode.json`); the frames
/// are then read episode by episode straight into examples, so memory holds the model-sized
/// examples, never the recorded frames of the whole store.
pub fn load_dataset(
    cfg: &TrainConfig,
    store: &Path,
    model: &SpatialVlaConfig,
    processor: &ProcessorConfig,
    text: &TextEncoder,
    sources: &SampleSources,
    base_stats: Option<DatasetStats>,
) -> Result<Dataset> {
    let store = EpisodeStore::open(store)?;
    let (train_episodes, val_episodes) =
        split_episodes(store.len(), cfg.episodes, cfg.val_episodes, cfg.seed)?;
    let tcfg = cfg.targets.config();
    let mut first_actions = Vec::with_capacity(train_episodes.len());
    let (mut learner, mut perturbed) = (0usize, 0usize);
    for &e in &train_episodes {
        let (meta, (actions, states)) = store.read_meta_and_actions(e)?;
        first_actions.push(build_targets(&actions, &states, &tcfg)?.actions);
        if tcfg.state_deltas {
            match Execution::of(&meta)? {
                Execution::Learner { .. } => learner += 1,
                Execution::Perturbed(_) => perturbed += 1,
                Execution::Labelled => {}
            }
        }
    }
    if learner + perturbed > 0 {
        tracing::warn!(
            "{learner} of the {} training episodes were recorded with a learner acting (DAgger) \
             and {perturbed} start with random actions: state-delta targets train on what those \
             steps executed, not on the expert's labels (--targets actions trains on the labels)",
            train_episodes.len()
        );
    }
    if first_actions.iter().all(Vec::is_empty) {
        return Err(TrainError::Data(format!(
            "{}: the training episodes {train_episodes:?} give no samples (too short?)",
            store.root().display()
        )));
    }
    let stats = match base_stats {
        Some(s) => s,
        None => {
            let mut acc = StatsAccumulator::new();
            for targets in &first_actions {
                acc.add_episode(targets);
            }
            acc.finish(None)?
        }
    };
    let astats = action_stats(&stats);
    let bin_policy = if cfg.fit_grids {
        let targets: Vec<[f64; 7]> = first_actions
            .iter()
            .flatten()
            .map(|a| normalize(&a.map(f64::from), &astats))
            .collect();
        fit_bin_policy(&targets, &processor.bin_policy).ok_or_else(|| {
            TrainError::Data("no training targets to fit the action grids to".into())
        })?
    } else {
        processor.bin_policy.clone()
    };
    let tok = ActionTokenizer::new(&bin_policy, model.action_token_begin_idx);
    let examples = |episodes: &[usize]| -> Result<Vec<Example>> {
        let mut out = Vec::new();
        for &e in episodes {
            let samples = samples_of(&store, &[e], cfg, sources)?;
            if cfg.aux_weight > 0.0 && samples.iter().any(|s| s.aux.is_none()) {
                return Err(TrainError::Data(format!(
                    "{}: episode {e} does not record the objects' positions (step metrics {} \
                     and {}), which --aux-weight needs; record the store again with this \
                     version's `stvla sim record`, or train with --aux-weight 0",
                    store.episode_dir(e)?.display(),
                    st_data::privileged::SOURCE_KEYS.join(", "),
                    st_data::privileged::TARGET_KEYS.join(", ")
                )));
            }
            out.extend(to_examples(samples, model, &tok, &astats, text)?);
        }
        Ok(out)
    };
    let s = model.vision_config.image_size;
    Ok(Dataset {
        train: examples(&train_episodes)?,
        val: examples(&val_episodes)?,
        train_episodes,
        val_episodes,
        stats,
        intrinsics: intrinsics_tensor(processor, &cfg.stats_key, s)?,
        bin_policy,
    })
}

/// Reads `processor_config.json` of a checkpoint dir.
pub fn read_processor(dir: &Path) -> Result<ProcessorConfig> {
    Ok(ProcessorConfig::from_file(
        &dir.join("processor_config.json"),
    )?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn split_is_seeded_disjoint_and_checked() {
        let (t, v) = split_episodes(10, Some(6), 2, 3).unwrap();
        assert_eq!((t.len(), v.len()), (6, 2));
        assert!(t.iter().all(|x| !v.contains(x)));
        assert_eq!(split_episodes(10, Some(6), 2, 3).unwrap(), (t, v));
        assert_eq!(split_episodes(10, None, 3, 0).unwrap().0.len(), 7);
        assert!(split_episodes(3, Some(3), 1, 0).is_err());
    }
}
