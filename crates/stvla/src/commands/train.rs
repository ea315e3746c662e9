//! `stvla train`: LoRA fine-tuning of a checkpoint or full training of a tiny preset on an
//! episode store, `stvla train resume RUN`, and `stvla train export RUN --out DIR`.

use std::path::PathBuf;

use anyhow::{bail, ensure, Context};
use st_train::config::{
    CoTrackerSettings, LoraSettings, LossKind, Schedule, TrainConfig, TrainMode,
};
use st_train::{RunOptions, Trainer};

/// Arguments of `stvla train`.
#[derive(clap::Args, Debug)]
#[command(args_conflicts_with_subcommands = true)]
pub struct Args {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    run: RunArgs,
}

#[derive(clap::Subcommand, Debug)]
enum Command {
    /// Continue a run from its latest checkpoint (same data order, same result).
    Resume {
        /// The run directory.
        run: PathBuf,
        /// No progress bar.
        #[arg(long)]
        no_progress: bool,
        /// Stop (after writing a checkpoint) once this many optimizer steps are done in total.
        #[arg(long)]
        stop_after: Option<u64>,
        /// Resume from this checkpoint (a name under RUN/checkpoints/, e.g. step-00000500)
        /// instead of the latest.
        #[arg(long, value_name = "CHECKPOINT")]
        from: Option<String>,
        /// Print the summary as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Write a trained run as an HF-layout checkpoint directory (LoRA merged) that `stvla model`
    /// and `stvla serve` load.
    Export {
        /// The run directory.
        run: PathBuf,
        /// Output checkpoint directory.
        #[arg(long)]
        out: PathBuf,
    },
}

#[derive(clap::Args, Debug)]
struct RunArgs {
    /// DAgger rounds instead of one training (`--dagger-rounds N`).
    #[command(flatten)]
    dagger: super::dagger::DaggerArgs,
    /// Base checkpoint to fine-tune (LoRA by default): a directory in HF layout, or a hub id
    /// `org/name[@revision]` found in the local Hugging Face cache.
    #[arg(long, conflicts_with = "preset")]
    base: Option<PathBuf>,
    /// Train a random model of this preset (tiny or small), or of the architecture in a
    /// `config.json` file (a path ending in `.json`), from scratch (all parameters by default).
    #[arg(long)]
    preset: Option<String>,
    /// Seed of the preset's random weights.
    #[arg(long, default_value_t = 0)]
    init_seed: u64,
    /// Action grids of a --preset model: fit (equal-probability Gaussian bins fitted to the
    /// training targets, as SpatialVLA's are) or uniform (the placeholders). A --base keeps its own.
    #[arg(long, default_value = "fit")]
    grids: String,
    /// Statistics the targets are normalised with: data (recomputed from the training data, as
    /// SpatialVLA does) or base (the --base checkpoint's, so the targets fall in the bins the
    /// base learned).
    #[arg(long, default_value = "data")]
    stats: String,
    /// Action targets: state-deltas (the achieved motion s[t+1] - s[t], SpatialVLA's Bridge
    /// targets) or actions (the recorded commanded actions: the clean labels of DART-style
    /// episodes, whose executed motion carries the injected noise).
    #[arg(long, default_value = "state-deltas")]
    targets: String,
    /// Episode store (`stvla sim record`, `stvla data export`) or a Bridge RLDS dataset folder
    /// (converted once into RUN/rlds_store; it has no depth, so add --depth zoe).
    #[arg(long)]
    data: Option<PathBuf>,
    /// Training episodes drawn from the store by --seed (default: all not held out).
    #[arg(long)]
    episodes: Option<usize>,
    /// Held-out validation episodes (token accuracy and action error after each epoch).
    #[arg(long, default_value_t = 0)]
    val_episodes: usize,
    /// Spatial Traces in the depth: none, a, b or c; or tracevla (the TraceVLA-style baseline:
    /// raw depth, and a second image with the traces drawn on the frame).
    #[arg(long, default_value = "c")]
    traces: String,
    /// Observation buffer of the trace pipeline (frames).
    #[arg(long, default_value_t = 30)]
    buffer: usize,
    /// Keep only the latest N positions of each trace (TraceVLA's overlay: 10); by default a
    /// trace runs through the whole buffer.
    #[arg(long)]
    trace_window: Option<usize>,
    /// What to train: full or lora (default: lora with --base, full with --preset).
    #[arg(long)]
    mode: Option<String>,
    /// LoRA rank.
    #[arg(long, default_value_t = 32)]
    lora_rank: usize,
    /// LoRA alpha (update scaled by alpha / rank).
    #[arg(long, default_value_t = 32.0)]
    lora_alpha: f64,
    /// LoRA dropout.
    #[arg(long, default_value_t = 0.0)]
    lora_dropout: f32,
    /// Gaussian LoRA A init (SpatialVLA's script) instead of Kaiming-uniform.
    #[arg(long)]
    lora_gaussian: bool,
    /// Peak learning rate.
    #[arg(long, default_value_t = 5e-5)]
    lr: f64,
    /// Linear warm-up steps.
    #[arg(long, default_value_t = 0)]
    warmup_steps: u64,
    /// Schedule after the warm-up: constant or cosine.
    #[arg(long, default_value = "constant")]
    schedule: String,
    /// AdamW weight decay.
    #[arg(long, default_value_t = 0.0)]
    weight_decay: f64,
    /// AdamW beta1.
    #[arg(long, default_value_t = 0.9)]
    beta1: f64,
    /// AdamW beta2.
    #[arg(long, default_value_t = 0.999)]
    beta2: f64,
    /// AdamW epsilon.
    #[arg(long, default_value_t = 1e-8)]
    eps: f64,
    /// Clip the global gradient norm (0: off).
    #[arg(long, default_value_t = 1.0)]
    max_grad_norm: f64,
    /// Epochs.
    #[arg(long, default_value_t = 2)]
    epochs: usize,
    /// Samples per micro-batch.
    #[arg(long, default_value_t = 1)]
    batch_size: usize,
    /// Micro-batches per optimizer step.
    #[arg(long, default_value_t = 1)]
    grad_accum: usize,
    /// Seed of the episode split, sample order, adapter init and dropout.
    #[arg(long, default_value_t = 0)]
    seed: u64,
    /// Loss: ce (cross-entropy on the action tokens) or mse (expected action).
    #[arg(long, default_value = "ce")]
    loss: String,
    /// Weight of the training-only auxiliary loss: a linear head predicts the source and target
    /// objects' offsets from the TCP (recorded by `stvla sim record`) from the hidden state the
    /// first action id is predicted from. 0: off. Not part of the exported model.
    #[arg(long, default_value_t = 0.0)]
    aux_weight: f64,
    /// Where the model trains (`--dtype` must stay f32: the weights and the optimizer's moments
    /// are kept in f32).
    #[command(flatten)]
    compute: super::compute::ComputeArgs,
    /// Log every N optimizer steps.
    #[arg(long, default_value_t = 1)]
    log_every: u64,
    /// Checkpoint every N optimizer steps (0: only at the end).
    #[arg(long, default_value_t = 0)]
    checkpoint_every: u64,
    /// Statistics key written into the exported processor_config.json.
    #[arg(long, default_value = "train")]
    stats_key: String,
    /// Folder caching traced depth maps between runs.
    #[arg(long)]
    trace_cache: Option<PathBuf>,
    /// Where each frame's depth comes from: observation (the episode's own) or zoe (ZoeDepth
    /// on the RGB image with the base checkpoint's vision_zoe_model weights, as SpatialVLA
    /// trains on Bridge, whose RLDS has no depth).
    #[arg(long, default_value = "observation", value_parser = super::policy::parse_depth)]
    depth: st_core::DepthSource,
    /// The point tracker of the training traces (as at inference).
    #[command(flatten)]
    tracker: super::tracker::TrackerArgs,
    /// Run directory (created).
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar.
    #[arg(long)]
    no_progress: bool,
    /// Stop (after writing a checkpoint) once this many optimizer steps are done; continue
    /// later with `stvla train resume RUN`.
    #[arg(long)]
    stop_after: Option<u64>,
    /// Print the summary as JSON.
    #[arg(long)]
    json: bool,
}

impl RunArgs {
    fn config(&self) -> anyhow::Result<TrainConfig> {
        let Some(data) = self.data.clone() else {
            bail!("--data STORE is required (or use `stvla train resume RUN`)");
        };
        if self.base.is_none() && self.preset.is_none() {
            bail!("give --base DIR (fine-tune a checkpoint) or --preset tiny|small (train from scratch)");
        }
        let mode = match self.mode.as_deref() {
            None if self.base.is_some() => TrainMode::Lora,
            None => TrainMode::Full,
            Some("full") => TrainMode::Full,
            Some("lora") => TrainMode::Lora,
            Some(m) => bail!("--mode `{m}`: expected full or lora"),
        };
        let schedule = match self.schedule.as_str() {
            "constant" => Schedule::Constant,
            "cosine" => Schedule::Cosine,
            s => bail!("--schedule `{s}`: expected constant or cosine"),
        };
        let loss = match self.loss.as_str() {
            "ce" => LossKind::Ce,
            "mse" => LossKind::Mse,
            s => bail!("--loss `{s}`: expected ce or mse"),
        };
        let fit_grids = match self.grids.as_str() {
            "fit" => self.preset.is_some(),
            "uniform" if self.preset.is_some() => false,
            "uniform" => {
                bail!("--grids uniform is for --preset models: a --base keeps its own grids")
            }
            g => bail!("--grids `{g}`: expected fit or uniform"),
        };
        let base_stats = match self.stats.as_str() {
            "data" => false,
            "base" if self.base.is_some() => true,
            "base" => bail!("--stats base needs --base: a --preset model has no statistics"),
            s => bail!("--stats `{s}`: expected data or base"),
        };
        let traces: st_traces::TraceMode = self.traces.parse()?;
        let cotracker = self
            .tracker
            .cotracker_weights()?
            .map(|(w, (h, w_px))| CoTrackerSettings {
                weights: w.to_path_buf(),
                resolution: [h, w_px],
            });
        let base = match &self.base {
            Some(b) => Some(st_model::hub::resolve_checkpoint(b)?),
            None => None,
        };
        anyhow::ensure!(
            self.compute.dtype == st_model::Precision::F32,
            "--dtype {}: training keeps the weights and the optimizer's moments in f32 (--dtype \
             is for inference: model act, eval, serve)",
            self.compute.dtype
        );
        Ok(TrainConfig {
            base,
            preset: self.preset.clone(),
            init_seed: self.init_seed,
            data,
            episodes: self.episodes,
            val_episodes: self.val_episodes,
            traces,
            buffer: self.buffer,
            trace_window: self.trace_window,
            mode,
            lora: LoraSettings {
                r: self.lora_rank,
                alpha: self.lora_alpha,
                dropout: self.lora_dropout,
                gaussian_init: self.lora_gaussian,
            },
            lr: self.lr,
            warmup_steps: self.warmup_steps,
            schedule,
            beta1: self.beta1,
            beta2: self.beta2,
            eps: self.eps,
            weight_decay: self.weight_decay,
            max_grad_norm: self.max_grad_norm,
            epochs: self.epochs,
            batch_size: self.batch_size,
            grad_accum: self.grad_accum,
            seed: self.seed,
            loss,
            log_every: self.log_every,
            checkpoint_every: self.checkpoint_every,
            stats_key: self.stats_key.clone(),
            trace_cache: self.trace_cache.clone(),
            depth: self.depth,
            cotracker,
            fit_grids,
            base_stats,
            targets: self.targets.parse()?,
            aux_weight: self.aux_weight,
            device: self.compute.device,
        })
    }
}

fn report(t: &Trainer, s: &st_train::trainer::TrainSummary, json: bool) -> anyhow::Result<()> {
    let first = s.history.first().map_or(f64::NAN, |m| m.loss);
    let last = s.history.last().map_or(f64::NAN, |m| m.loss);
    let sps: Vec<f64> = s.history.iter().map(|m| m.samples_per_s).collect();
    let mean_sps = sps.iter().sum::<f64>() / sps.len().max(1) as f64;
    if json {
        // NaN (no logged step) is not JSON: null.
        let num = |v: f64| v.is_finite().then_some(v);
        let summary = serde_json::json!({"run": t.run, "finished": s.finished, "steps": s.steps,
            "total_steps": s.total_steps, "train_samples": t.data.train.len(),
            "trainable_params": t.model.trainable_params(), "loss_first": num(first),
            "loss_last": num(last), "samples_per_s": num(mean_sps), "validation": s.last_val});
        println!("{}", serde_json::to_string_pretty(&summary)?);
        return Ok(());
    }
    println!(
        "{} {}/{} steps ({} training samples, {} trainable parameters): loss {first:.4} -> \
         {last:.4}, {mean_sps:.2} samples/s",
        if s.finished { "finished" } else { "stopped at" },
        s.steps,
        s.total_steps,
        t.data.train.len(),
        t.model.trainable_params()
    );
    if let Some(v) = &s.last_val {
        println!(
            "validation ({} samples): loss {:.4}, token accuracy {:.3} (first action {:.3}), \
             action L1 {:.4}",
            v.examples, v.loss, v.token_accuracy, v.first_action_accuracy, v.action_l1
        );
    }
    println!("run: {}", t.run.display());
    Ok(())
}

/// Runs `stvla train`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Some(Command::Export { run, out }) => {
            st_train::export::export(&run, &out)
                .with_context(|| format!("exporting {}", run.display()))?;
            println!("exported {} to {}", run.display(), out.display());
            Ok(())
        }
        Some(Command::Resume {
            run,
            no_progress,
            stop_after,
            from,
            json,
        }) => {
            if super::dagger::is_dagger_run(&run) {
                ensure!(
                    stop_after.is_none() && from.is_none(),
                    "--stop-after and --from apply to one training; a DAgger run stops between \
                     stages (resume a round's training as its own run)"
                );
                return super::dagger::resume(&run, !no_progress);
            }
            let mut t = Trainer::resume_from(&run, from.as_deref())?;
            let s = t.train(RunOptions {
                progress: !no_progress,
                stop_after,
            })?;
            report(&t, &s, json)
        }
        None => {
            let cfg = args.run.config()?;
            let Some(out) = args.run.out.clone() else {
                bail!("--out RUN is required");
            };
            if args.run.dagger.dagger_rounds > 0 {
                let s = super::dagger::settings(cfg, &args.run.dagger)?;
                return super::dagger::start(s, &out, !args.run.no_progress);
            }
            let mut t = Trainer::create(cfg, &out)?;
            let s = t.train(RunOptions {
                progress: !args.run.no_progress,
                stop_after: args.run.stop_after,
            })?;
            report(&t, &s, args.run.json)
        }
    }
}
