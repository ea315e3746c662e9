//! The training loop and its run directory.
//!
//! ```text
//! RUN/
//!   config.json            the TrainConfig
//!   data.json              training/validation episodes, sample counts, training statistics
//!   base/                  the random base checkpoint (preset runs only)
//!   metrics.jsonl          one object per logged step: step, epoch, loss, lr, samples_per_s, grad_norm
//!                          (and aux_loss with the auxiliary head)
//!   val_metrics.jsonl      one object per validation (step 0: untrained, then every epoch):
//!                          step, epoch, loss, token_accuracy, first_action_accuracy, action_l1
//!   loss.png               the loss curve
//!   checkpoints/step-NNNNNNNN/   trainable tensors (model.safetensors, or the adapter files),
//!                                optimizer.safetensors, state.json (and aux_head.safetensors)
//!   checkpoints/latest     name of the newest complete checkpoint
//!   final/                 the trained tensors (adapter files or model.safetensors)
//! ```
//!
//! The sample order of epoch `e` is a seeded permutation (seed, e), so it is the same for every
//! model trained with the same seed and data; a checkpoint records the optimizer step, from
//! which the epoch and the position in its order follow, so a resumed run continues with
//! exactly the samples, moments and dropout masks it would have seen.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

use candle_core::Tensor;
use rand::{Rng, SeedableRng};
use serde::{Deserialize, Serialize};
use st_core::json::{read_json, write_json};
use st_model::checkpoint::{read_tensors, write_tensors};
use st_model::lora::{ADAPTER_CONFIG, ADAPTER_WEIGHTS};
use st_model::processor::ProcessorConfig;
use st_model::Checkpoint;

use crate::aux::AuxHead;
use crate::config::{TrainConfig, TrainMode};
use crate::data::{load_dataset, store_dir, Dataset, SampleSources, TextEncoder};
use crate::error::{Result, TrainError};
use crate::loss::{batch_loss, prediction_quality, SlotTables};
use crate::model::TrainModel;
use crate::optim::{clip_grad_norm, AdamW, AdamWParams};

/// A mean loss and the gradients of it by variable name.
pub type LossAndGrads = (f64, BTreeMap<String, Tensor>);

/// One logged optimizer step (a line of `metrics.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepMetrics {
    /// Optimizer steps done (1-based).
    pub step: u64,
    /// Epoch of the step (0-based).
    pub epoch: u64,
    /// Mean training loss of the step's samples.
    pub loss: f64,
    /// Learning rate used.
    pub lr: f64,
    /// Training throughput of the step.
    pub samples_per_s: f64,
    /// Global gradient norm before clipping.
    pub grad_norm: f64,
    /// Mean squared error of the auxiliary head (unweighted; `loss` includes it weighted).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aux_loss: Option<f64>,
}

/// One validation (a line of `val_metrics.jsonl`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValMetrics {
    /// Optimizer steps done.
    pub step: u64,
    /// Epoch just finished (0-based).
    pub epoch: u64,
    /// Mean loss.
    pub loss: f64,
    /// Fraction of the 12 action ids predicted right (teacher forcing, greedy).
    pub token_accuracy: f64,
    /// Fraction of the first action's 3 ids predicted right (teacher forcing: its translation id
    /// from the prompt alone). Lower than `token_accuracy` when the chunk's later actions repeat
    /// the first, which teacher forcing lets a model copy; the first action is what a policy
    /// executes.
    #[serde(default)]
    pub first_action_accuracy: f64,
    /// Mean absolute error of the decoded actions, normalised units.
    pub action_l1: f64,
    /// Examples evaluated.
    pub examples: usize,
    /// Mean squared error of the auxiliary head on these examples (decimetres², unweighted;
    /// not part of `loss`), when the head is on: whether the image tokens locate the objects.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub aux_loss: Option<f64>,
}

/// Split and statistics of a run (`data.json`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct DataInfo {
    /// Training episodes.
    pub train_episodes: Vec<usize>,
    /// Validation episodes.
    pub val_episodes: Vec<usize>,
    /// Training samples.
    pub train_samples: usize,
    /// Validation samples.
    pub val_samples: usize,
    /// Statistics of the training targets.
    pub stats: st_data::stats::DatasetStats,
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct CheckpointState {
    step: u64,
    adam_t: u64,
    dropout_calls: u64,
    /// BLAKE3 of every other file of the checkpoint, checked on resume (absent in checkpoints
    /// written before digests were recorded).
    #[serde(default)]
    digests: BTreeMap<String, String>,
}

/// Runtime switches that are not part of the run's config.
#[derive(Debug, Clone, Copy, Default)]
pub struct RunOptions {
    /// Draw a progress bar on stderr.
    pub progress: bool,
    /// Stop (after a checkpoint) once this many optimizer steps are done in total.
    pub stop_after: Option<u64>,
}

/// What a call to [`Trainer::train`] did.
#[derive(Debug, Clone)]
pub struct TrainSummary {
    /// Optimizer steps done in total.
    pub steps: u64,
    /// Steps of the whole run.
    pub total_steps: u64,
    /// Every logged step of the run so far.
    pub history: Vec<StepMetrics>,
    /// The last validation, if any.
    pub last_val: Option<ValMetrics>,
    /// Whether the run is complete.
    pub finished: bool,
}

/// A training run.
#[derive(Debug)]
pub struct Trainer {
    /// Settings.
    pub cfg: TrainConfig,
    /// The run directory.
    pub run: PathBuf,
    /// The model and its variables.
    pub model: TrainModel,
    /// Training and validation examples.
    pub data: Dataset,
    /// Optimizer.
    pub opt: AdamW,
    /// Optimizer steps done.
    pub step: u64,
    tables: SlotTables,
    history: Vec<StepMetrics>,
    val_history: Vec<ValMetrics>,
    /// The base checkpoint directory.
    pub base_dir: PathBuf,
    /// The base's processor config (grids, intrinsics).
    pub processor: ProcessorConfig,
    /// The auxiliary head (`aux_weight > 0`).
    aux: Option<AuxHead>,
    /// Every trainable variable: the model's and the auxiliary head's.
    vars: BTreeMap<String, candle_core::Var>,
}

fn io_err(p: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::io(p, e)
}

/// Keeps the lines of the JSONL file at `path` whose row passes `keep` (rewritten atomically,
/// byte for byte as they were, so logged floats are not re-rounded) and returns those rows.
fn truncate_jsonl<T: serde::de::DeserializeOwned>(
    path: &Path,
    keep: impl Fn(&T) -> bool,
) -> Result<Vec<T>> {
    if !path.exists() {
        return Ok(Vec::new());
    }
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let (mut rows, mut kept) = (Vec::new(), String::new());
    for (i, line) in text.lines().enumerate() {
        if line.trim().is_empty() {
            continue;
        }
        let row: T = serde_json::from_str(line).map_err(|e| TrainError::Json {
            path: path.to_path_buf(),
            message: format!("line {}: {e}", i + 1),
        })?;
        if keep(&row) {
            kept.push_str(line);
            kept.push('\n');
            rows.push(row);
        }
    }
    st_core::io::write_atomic(path, kept.as_bytes())?;
    Ok(rows)
}

fn write_jsonl<T: Serialize>(path: &Path, rows: &[T]) -> Result<()> {
    let mut text = String::new();
    for r in rows {
        text.push_str(&serde_json::to_string(r).map_err(|e| TrainError::Json {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?);
        text.push('\n');
    }
    st_core::io::write_atomic(path, text.as_bytes())?;
    Ok(())
}

fn append_jsonl<T: Serialize>(path: &Path, row: &T) -> Result<()> {
    let line = serde_json::to_string(row).map_err(|e| TrainError::Json {
        path: path.to_path_buf(),
        message: e.to_string(),
    })?;
    let mut f = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(path)
        .map_err(io_err(path))?;
    writeln!(f, "{line}").map_err(io_err(path))
}

/// The seeded sample order of `epoch` over `n` samples (Fisher-Yates on ChaCha8).
#[must_use]
pub fn epoch_order(n: usize, seed: u64, epoch: u64) -> Vec<usize> {
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(
        seed ^ epoch.wrapping_add(1).wrapping_mul(0xA076_1D64_78BD_642F),
    );
    let mut v: Vec<usize> = (0..n).collect();
    for i in (1..n).rev() {
        let j = rng.random_range(0..=i);
        v.swap(i, j);
    }
    v
}

/// The base checkpoint directory of a run: `cfg.base`, or `RUN/base` (written for a preset
/// when missing).
pub fn base_dir(cfg: &TrainConfig, run: &Path) -> Result<PathBuf> {
    if let Some(b) = &cfg.base {
        return Ok(b.clone());
    }
    let preset = cfg.preset.as_deref().unwrap_or("tiny");
    let dir = run.join("base");
    if !dir.join("model.safetensors").exists() {
        let mcfg = st_model::SpatialVlaConfig::preset_or_file(preset)?;
        st_model::init::write_random_checkpoint(&dir, &mcfg, cfg.init_seed, None)?;
    }
    Ok(dir)
}

/// The statistics of the base checkpoint in `dir`: those under `key`, else its only ones.
fn read_base_stats(dir: &Path, key: &str) -> Result<st_data::stats::DatasetStats> {
    let path = dir.join("processor_config.json");
    let v: serde_json::Value = read_json(&path)?;
    let all = v
        .get("statistics")
        .and_then(|s| s.as_object())
        .cloned()
        .unwrap_or_default();
    let entry = match (all.get(key), all.len()) {
        (Some(e), _) => e.clone(),
        (None, 1) => all.values().next().cloned().unwrap_or_default(),
        _ => {
            return Err(TrainError::Json {
                path,
                message: format!(
                    "statistics: no `{key}` among {:?}; name one with --stats-key",
                    all.keys().collect::<Vec<_>>()
                ),
            })
        }
    };
    serde_json::from_value(entry).map_err(|e| TrainError::Json {
        path,
        message: format!("statistics: {e} (expected mean/std/min/max/q01/q99/mask, num_transitions, num_trajectories)"),
    })
}

/// Replaces the `bin_policy` of `dir/processor_config.json`, keeping every other field.
fn write_bin_policy(dir: &Path, bins: &st_model::processor::BinPolicy) -> Result<()> {
    let path = dir.join("processor_config.json");
    let mut v: serde_json::Value = read_json(&path)?;
    let bins = serde_json::to_value(bins).map_err(|e| TrainError::Json {
        path: path.clone(),
        message: e.to_string(),
    })?;
    match v.as_object_mut() {
        Some(o) => {
            o.insert("bin_policy".into(), bins);
            o.insert(
                "_note".into(),
                serde_json::json!(
                    "random checkpoint written by `stvla train --preset`: grids fitted to the \
                     training targets (equal-probability Gaussian bins)"
                ),
            );
        }
        None => {
            return Err(TrainError::Json {
                path,
                message: "expected a JSON object".into(),
            })
        }
    }
    Ok(write_json(&path, &v)?)
}

/// The text encoder of a checkpoint: its tokenizer, else byte ids.
pub fn text_encoder(ckpt: &Checkpoint) -> Result<TextEncoder> {
    if ckpt.tokenizer_path.is_some() {
        Ok(TextEncoder::Tokenizer(Box::new(ckpt.tokenizer()?)))
    } else {
        Ok(TextEncoder::Bytes {
            image_token_index: ckpt.config.image_token_index,
        })
    }
}

impl Trainer {
    fn build(cfg: TrainConfig, run: &Path) -> Result<Self> {
        cfg.validate()?;
        let base = base_dir(&cfg, run)?;
        let ckpt = Checkpoint::open(&base)?;
        let mut processor = ckpt.processor.clone().ok_or_else(|| TrainError::Run {
            dir: base.clone(),
            message: "base checkpoint has no processor_config.json (needed for the grids)".into(),
        })?;
        let text = text_encoder(&ckpt)?;
        let sources = SampleSources::from_config(&cfg, &ckpt, &base)?;
        let store = store_dir(&cfg, run)?;
        let base_stats = if cfg.base_stats {
            Some(read_base_stats(&base, &cfg.stats_key)?)
        } else {
            None
        };
        let mut data = load_dataset(
            &cfg,
            &store,
            &ckpt.config,
            &processor,
            &text,
            &sources,
            base_stats,
        )?;
        if cfg.fit_grids && data.bin_policy != processor.bin_policy {
            write_bin_policy(&base, &data.bin_policy)?;
            processor.bin_policy = data.bin_policy.clone();
        }
        let lora = (cfg.mode == TrainMode::Lora).then(|| cfg.lora_config());
        let dev = cfg.device.resolve()?;
        let model = TrainModel::from_checkpoint(&ckpt, cfg.mode, lora, &dev)?;
        data.intrinsics = data.intrinsics.to_device(&dev)?;
        let aux = if cfg.aux_weight > 0.0 {
            Some(AuxHead::new(
                ckpt.config.text_config.hidden_size,
                cfg.seed,
                &dev,
            )?)
        } else {
            None
        };
        let mut vars = model.vars.clone();
        if let Some(a) = &aux {
            vars.extend(a.vars.clone());
        }
        let opt = AdamW::new(
            &vars,
            AdamWParams {
                beta1: cfg.beta1,
                beta2: cfg.beta2,
                eps: cfg.eps,
                weight_decay: cfg.weight_decay,
            },
        )?;
        let tables = SlotTables::new(&processor.bin_policy, ckpt.config.action_token_begin_idx)?
            .to_device(&dev)?;
        Ok(Self {
            cfg,
            run: run.to_path_buf(),
            model,
            data,
            opt,
            step: 0,
            tables,
            history: Vec::new(),
            val_history: Vec::new(),
            base_dir: base,
            processor,
            aux,
            vars,
        })
    }

    /// Starts a new run in `run` (which must not hold a run yet).
    pub fn create(cfg: TrainConfig, run: &Path) -> Result<Self> {
        if run.join("config.json").exists() {
            return Err(TrainError::Run {
                dir: run.to_path_buf(),
                message: "already holds a run (config.json); resume it or pick another --out"
                    .into(),
            });
        }
        cfg.validate()?;
        std::fs::create_dir_all(run).map_err(io_err(run))?;
        // Left by a start that failed before config.json: its seed or source may differ.
        for (stale, remove) in [
            (run.join("base"), cfg.base.is_none()),
            (run.join("rlds_store"), true),
        ] {
            if remove && stale.exists() {
                std::fs::remove_dir_all(&stale).map_err(io_err(&stale))?;
            }
        }
        let t = Self::build(cfg, run)?;
        // Written once the data and model are ready, so a failed start leaves no half run.
        write_json(&run.join("config.json"), &t.cfg)?;
        write_json(
            &run.join("data.json"),
            &DataInfo {
                train_episodes: t.data.train_episodes.clone(),
                val_episodes: t.data.val_episodes.clone(),
                train_samples: t.data.train.len(),
                val_samples: t.data.val.len(),
                stats: t.data.stats.clone(),
            },
        )?;
        Ok(t)
    }

    /// Reopens the run in `run` at its latest checkpoint (or at the start when it has none).
    pub fn resume(run: &Path) -> Result<Self> {
        Self::resume_from(run, None)
    }

    /// Reopens the run in `run` at the checkpoint `from` (a name under `checkpoints/`, e.g.
    /// `step-00000500`), or at the latest when `None`. The checkpoint's files are checked against
    /// the digests recorded when it was written before anything is loaded; a damaged one is
    /// refused, naming the newest intact checkpoint before it.
    pub fn resume_from(run: &Path, from: Option<&str>) -> Result<Self> {
        let cfg: TrainConfig = read_json(&run.join("config.json"))?;
        let ck = match from {
            Some(name) => Some(named_checkpoint(run, name)?),
            None => latest_checkpoint(run)?,
        };
        if let Some(ck) = &ck {
            verify_checkpoint(run, ck)?;
        }
        remove_partial_writes(run)?;
        let mut t = Self::build(cfg, run)?;
        let info: DataInfo = read_json(&run.join("data.json"))?;
        if info.train_episodes != t.data.train_episodes
            || info.val_episodes != t.data.val_episodes
            || info.train_samples != t.data.train.len()
        {
            return Err(TrainError::Run {
                dir: run.to_path_buf(),
                message: format!(
                    "the data changed since the run started: data.json has training episodes \
                     {:?} ({} samples), the store now gives {:?} ({} samples)",
                    info.train_episodes,
                    info.train_samples,
                    t.data.train_episodes,
                    t.data.train.len()
                ),
            });
        }
        if let Some(ck) = &ck {
            t.load_checkpoint(ck)?;
        }
        let step = t.step;
        t.history = truncate_jsonl(&run.join("metrics.jsonl"), |m: &StepMetrics| m.step <= step)?;
        t.val_history = truncate_jsonl(&run.join("val_metrics.jsonl"), |m: &ValMetrics| {
            m.step <= step
        })?;
        Ok(t)
    }

    /// Optimizer steps per epoch.
    #[must_use]
    pub fn steps_per_epoch(&self) -> u64 {
        self.data.train.len().div_ceil(self.cfg.samples_per_step()) as u64
    }

    /// Optimizer steps of the whole run.
    #[must_use]
    pub fn total_steps(&self) -> u64 {
        self.steps_per_epoch() * self.cfg.epochs as u64
    }

    /// The training-sample indices of optimizer step `step` (0-based).
    #[must_use]
    pub fn step_samples(&self, step: u64) -> Vec<usize> {
        let spe = self.steps_per_epoch().max(1);
        let (epoch, k) = (step / spe, (step % spe) as usize);
        let order = epoch_order(self.data.train.len(), self.cfg.seed, epoch);
        let sps = self.cfg.samples_per_step();
        order[k * sps..((k + 1) * sps).min(order.len())].to_vec()
    }

    /// Loss and gradients (by variable name) of the mean loss over `samples`, run in
    /// micro-batches of `batch_size`; within a micro-batch, samples of equal length (and prompt
    /// length) go through the model as one batch.
    pub fn loss_and_grads(&self, samples: &[usize]) -> Result<LossAndGrads> {
        Ok(self.losses_and_grads(samples)?.0)
    }

    /// [`Self::loss_and_grads`] and the mean auxiliary loss (when the head is on).
    fn losses_and_grads(&self, samples: &[usize]) -> Result<(LossAndGrads, Option<f64>)> {
        let mut acc: BTreeMap<String, Tensor> = BTreeMap::new();
        let mut total = 0f64;
        let mut aux_total = 0f64;
        let aux = self.aux.as_ref().map(|a| (a, self.cfg.aux_weight));
        let n = samples.len() as f64;
        for micro in samples.chunks(self.cfg.batch_size.max(1)) {
            let mut groups: BTreeMap<(usize, usize), Vec<&crate::data::Example>> = BTreeMap::new();
            for &i in micro {
                let ex = self.data.train.get(i).ok_or_else(|| {
                    TrainError::Data(format!("sample {i} out of {}", self.data.train.len()))
                })?;
                groups
                    .entry((ex.input_ids.len(), ex.prompt_len))
                    .or_default()
                    .push(ex);
            }
            for exs in groups.values() {
                let (loss, _) = batch_loss(
                    &self.model.model,
                    exs,
                    &self.data.intrinsics,
                    self.cfg.loss,
                    &self.tables,
                    aux,
                )?;
                let g = exs.len() as f64;
                total += f64::from(loss.total.to_scalar::<f32>()?) * g;
                aux_total += loss.aux.unwrap_or(0.0) * g;
                let grads = (loss.total * (g / n))?.backward()?;
                for (k, var) in &self.vars {
                    let gr = match grads.get(var.as_tensor()) {
                        Some(gr) => gr.clone(),
                        None => var.zeros_like()?,
                    };
                    let next = match acc.remove(k) {
                        Some(a) => (a + gr)?,
                        None => gr,
                    };
                    acc.insert(k.clone(), next);
                }
            }
        }
        Ok(((total / n, acc), aux.map(|_| aux_total / n)))
    }

    /// Evaluates `examples` (no updates): mean loss, token accuracy, action error.
    pub fn evaluate(&self, examples: &[crate::data::Example]) -> Result<ValMetrics> {
        self.model.set_training(false);
        let (mut loss, mut correct, mut first, mut tokens, mut l1) =
            (0f64, 0usize, 0usize, 0usize, 0f64);
        let mut aux_total = 0f64;
        let aux = self.aux.as_ref().map(|a| (a, 0.0));
        for ex in examples {
            let (out, mut predicted) = batch_loss(
                &self.model.model,
                &[ex],
                &self.data.intrinsics,
                self.cfg.loss,
                &self.tables,
                aux,
            )?;
            loss += f64::from(out.total.to_scalar::<f32>()?);
            aux_total += out.aux.unwrap_or(0.0);
            let predicted = predicted.pop().unwrap_or_default();
            let q = prediction_quality(ex, &predicted, &self.tables)?;
            correct += q.correct;
            first += q.first_correct;
            tokens += ex.action_ids.len();
            l1 += q.l1;
        }
        let n = examples.len().max(1) as f64;
        let spe = self.steps_per_epoch().max(1);
        Ok(ValMetrics {
            step: self.step,
            epoch: self.step.saturating_sub(1) / spe,
            loss: loss / n,
            token_accuracy: correct as f64 / tokens.max(1) as f64,
            first_action_accuracy: first as f64 / (3 * examples.len()).max(1) as f64,
            action_l1: l1 / n,
            examples: examples.len(),
            aux_loss: aux.map(|_| aux_total / n),
        })
    }

    /// Runs optimizer steps until the run is complete (or `opts.stop_after`).
    pub fn train(&mut self, opts: RunOptions) -> Result<TrainSummary> {
        let total = self.total_steps();
        let spe = self.steps_per_epoch().max(1);
        let bar = st_core::progress::bar(Some(total), "steps", opts.progress);
        bar.set_position(self.step);
        let metrics_path = self.run.join("metrics.jsonl");
        if self.step == 0 && self.val_history.is_empty() && !self.data.val.is_empty() {
            // The untrained model's validation, as the baseline at step 0.
            let v = self.evaluate(&self.data.val)?;
            write_jsonl(
                &self.run.join("val_metrics.jsonl"),
                std::slice::from_ref(&v),
            )?;
            self.val_history.push(v);
        }
        let mut last_val = self.val_history.last().cloned();
        while self.step < total {
            if opts.stop_after.is_some_and(|s| self.step >= s) {
                break;
            }
            let t0 = Instant::now();
            let samples = self.step_samples(self.step);
            self.model.set_training(true);
            let ((loss, mut grads), aux_loss) = self.losses_and_grads(&samples)?;
            if !loss.is_finite() {
                return Err(TrainError::Diverged {
                    step: self.step + 1,
                    loss,
                });
            }
            let grad_norm = clip_grad_norm(&mut grads, self.cfg.max_grad_norm)?;
            let lr = self.cfg.lr_at(self.step, total);
            self.opt.step(&self.vars, &grads, lr)?;
            let epoch = self.step / spe;
            self.step += 1;
            let dt = t0.elapsed().as_secs_f64().max(1e-9);
            let m = StepMetrics {
                step: self.step,
                epoch,
                loss,
                lr,
                samples_per_s: samples.len() as f64 / dt,
                grad_norm,
                aux_loss,
            };
            if self.step.is_multiple_of(self.cfg.log_every) || self.step == total {
                append_jsonl(&metrics_path, &m)?;
                self.history.push(m.clone());
            }
            bar.set_position(self.step);
            bar.set_message(format!(
                "epoch {epoch} loss {loss:.4} lr {lr:.2e} {:.2} samples/s",
                m.samples_per_s
            ));
            let epoch_end = self.step.is_multiple_of(spe);
            if epoch_end && !self.data.val.is_empty() {
                let v = self.evaluate(&self.data.val)?;
                append_jsonl(&self.run.join("val_metrics.jsonl"), &v)?;
                self.val_history.push(v.clone());
                last_val = Some(v);
            }
            let periodic = self.cfg.checkpoint_every > 0
                && self.step.is_multiple_of(self.cfg.checkpoint_every);
            let stopping = opts.stop_after.is_some_and(|s| self.step >= s);
            if periodic || stopping || self.step == total {
                self.save_checkpoint()?;
            }
            if epoch_end || periodic {
                self.write_plot()?;
            }
        }
        bar.finish_and_clear();
        let finished = self.step >= total;
        if finished {
            self.save_final()?;
            self.write_plot()?;
        }
        Ok(TrainSummary {
            steps: self.step,
            total_steps: total,
            history: self.history.clone(),
            last_val,
            finished,
        })
    }

    fn write_plot(&self) -> Result<()> {
        let train: Vec<(f64, f64)> = self
            .history
            .iter()
            .map(|m| (m.step as f64, m.loss))
            .collect();
        let val: Vec<(f64, f64)> = self
            .val_history
            .iter()
            .map(|m| (m.step as f64, m.loss))
            .collect();
        crate::plot::write_loss_png(&self.run.join("loss.png"), &train, &val)
    }

    /// Writes the trainable tensors into `dir`: the adapter files (LoRA) or `model.safetensors`,
    /// and the auxiliary head's `aux_head.safetensors` when it is on.
    pub fn write_trainable(&self, dir: &Path) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(io_err(dir))?;
        match &self.model.adapters {
            Some(a) => {
                let base = self.cfg.base.as_ref().map(|b| b.display().to_string());
                a.save(dir, base.as_deref())?;
            }
            None => write_tensors(&dir.join("model.safetensors"), &self.model.snapshot()?)?,
        }
        if let Some(a) = &self.aux {
            a.save(dir)?;
        }
        Ok(())
    }

    fn save_checkpoint(&self) -> Result<()> {
        let root = self.run.join("checkpoints");
        std::fs::create_dir_all(&root).map_err(io_err(&root))?;
        let name = format!("step-{:08}", self.step);
        let tmp = root.join(format!(".tmp-{name}-{}", std::process::id()));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
        }
        self.write_trainable(&tmp)?;
        write_tensors(
            &tmp.join("optimizer.safetensors"),
            &self.opt.state_tensors()?,
        )?;
        let calls = self.model.adapters.as_ref().map_or(0, |a| a.state.calls());
        let digests = st_core::digest::dir_digests(&tmp, |n| n != "state.json")?;
        write_json(
            &tmp.join("state.json"),
            &CheckpointState {
                step: self.step,
                adam_t: self.opt.t,
                dropout_calls: calls,
                digests,
            },
        )?;
        let dst = root.join(&name);
        if dst.exists() {
            std::fs::remove_dir_all(&dst).map_err(io_err(&dst))?;
        }
        std::fs::rename(&tmp, &dst).map_err(io_err(&dst))?;
        st_core::io::write_atomic(&root.join("latest"), name.as_bytes())?;
        Ok(())
    }

    fn load_checkpoint(&mut self, dir: &Path) -> Result<()> {
        let st: CheckpointState = read_json(&dir.join("state.json"))?;
        let dev = candle_core::Device::Cpu;
        let file = if self.model.adapters.is_some() {
            dir.join(ADAPTER_WEIGHTS)
        } else {
            dir.join("model.safetensors")
        };
        let vals: BTreeMap<String, Tensor> = read_tensors(&file, &dev)?.into_iter().collect();
        self.model.restore(&vals, dir)?;
        if let Some(a) = &self.aux {
            a.load(dir)?;
        }
        let opt: BTreeMap<String, Tensor> = read_tensors(&dir.join("optimizer.safetensors"), &dev)?
            .into_iter()
            .collect();
        self.opt
            .load_state(&opt, st.adam_t)
            .map_err(|e| TrainError::Run {
                dir: dir.to_path_buf(),
                message: e.to_string(),
            })?;
        self.step = st.step;
        if let Some(a) = &self.model.adapters {
            a.state.set_calls(st.dropout_calls);
        }
        Ok(())
    }

    fn save_final(&self) -> Result<()> {
        let dst = self.run.join("final");
        let tmp = self.run.join(format!(".tmp-final-{}", std::process::id()));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp).map_err(io_err(&tmp))?;
        }
        self.write_trainable(&tmp)?;
        if dst.exists() {
            std::fs::remove_dir_all(&dst).map_err(io_err(&dst))?;
        }
        std::fs::rename(&tmp, &dst).map_err(io_err(&dst))
    }
}

/// The newest complete checkpoint of a run, if any.
pub fn latest_checkpoint(run: &Path) -> Result<Option<PathBuf>> {
    let p = run.join("checkpoints").join("latest");
    if !p.exists() {
        return Ok(None);
    }
    let name = std::fs::read_to_string(&p).map_err(io_err(&p))?;
    let dir = run.join("checkpoints").join(name.trim());
    if !dir.join("state.json").exists() {
        return Err(TrainError::Run {
            dir: run.to_path_buf(),
            message: format!(
                "checkpoints/latest names {} which is incomplete",
                dir.display()
            ),
        });
    }
    Ok(Some(dir))
}

/// Removes the `.tmp-*` folders an interrupted run left in `run` and `run/checkpoints` (a
/// checkpoint or `final/` being written when it stopped; complete ones are renamed into place).
fn remove_partial_writes(run: &Path) -> Result<()> {
    for dir in [run.to_path_buf(), run.join("checkpoints")] {
        for entry in std::fs::read_dir(&dir).into_iter().flatten().flatten() {
            if entry.file_name().to_string_lossy().starts_with(".tmp-") {
                let p = entry.path();
                std::fs::remove_dir_all(&p).map_err(io_err(&p))?;
            }
        }
    }
    Ok(())
}

/// The checkpoint `name` of `run` (refused when it is not a complete checkpoint).
fn named_checkpoint(run: &Path, name: &str) -> Result<PathBuf> {
    let dir = run.join("checkpoints").join(name);
    if name.contains(['/', '\\']) || !dir.join("state.json").exists() {
        return Err(TrainError::Run {
            dir: run.to_path_buf(),
            message: format!(
                "--from {name}: no complete checkpoint checkpoints/{name} (has: {})",
                checkpoint_names(run).join(", ")
            ),
        });
    }
    Ok(dir)
}

/// The names of `run`'s complete checkpoints, oldest first.
fn checkpoint_names(run: &Path) -> Vec<String> {
    let root = run.join("checkpoints");
    let mut names: Vec<String> = std::fs::read_dir(&root)
        .into_iter()
        .flatten()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with("step-") && root.join(n).join("state.json").exists())
        .collect();
    names.sort();
    names
}

/// Problems of checkpoint `dir`: an unreadable `state.json`, or files that differ from their
/// recorded digests (empty when intact).
fn checkpoint_problems(dir: &Path) -> Vec<String> {
    match read_json::<CheckpointState>(&dir.join("state.json")) {
        Ok(st) => st_core::digest::mismatches(dir, &st.digests),
        Err(e) => vec![e.to_string()],
    }
}

/// Refuses a damaged checkpoint `ck` of `run`, naming the newest intact one before it.
fn verify_checkpoint(run: &Path, ck: &Path) -> Result<()> {
    let problems = checkpoint_problems(ck);
    if problems.is_empty() {
        return Ok(());
    }
    let this = ck
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_default();
    let previous = checkpoint_names(run)
        .into_iter()
        .rev()
        .filter(|n| *n < this)
        .find(|n| checkpoint_problems(&run.join("checkpoints").join(n)).is_empty());
    let hint = match previous {
        Some(p) => format!(
            "; the newest intact checkpoint before it is {p}: `stvla train resume {} --from {p}`",
            run.display()
        ),
        None => "; no intact checkpoint before it".into(),
    };
    Err(TrainError::Run {
        dir: run.to_path_buf(),
        message: format!(
            "checkpoint {this} is damaged: {}{hint}",
            problems.join("; ")
        ),
    })
}

/// The folder holding a run's trained tensors: `final/`, else the latest checkpoint.
pub fn trained_dir(run: &Path) -> Result<PathBuf> {
    let f = run.join("final");
    if f.join(ADAPTER_CONFIG).exists() || f.join("model.safetensors").exists() {
        return Ok(f);
    }
    latest_checkpoint(run)?.ok_or_else(|| TrainError::Run {
        dir: run.to_path_buf(),
        message: "no final/ and no checkpoint: nothing trained yet".into(),
    })
}
