//! The settings of one training run, saved as the run's `config.json`.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};
use st_core::DepthSource;
use st_data::targets::TargetConfig;
use st_traces::TraceMode;

use crate::error::{Result, TrainError};

/// Which parameters are trained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TrainMode {
    /// Every parameter (tiny models from scratch).
    Full,
    /// LoRA adapters on the target modules; the base stays frozen.
    Lora,
}

/// The training loss.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LossKind {
    /// Cross-entropy on the suffix tokens (12 action tokens and eos), as SpatialVLA trains.
    #[default]
    Ce,
    /// MSE between the expected normalised action under each slot's predicted bin distribution
    /// and the target (the paper's wording).
    Mse,
}

/// Learning-rate schedule after the warm-up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Schedule {
    /// Constant learning rate.
    #[default]
    Constant,
    /// Cosine decay to zero at the last step.
    Cosine,
}

/// What the action targets are.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TargetKind {
    /// SpatialVLA's Bridge targets: the achieved state deltas `s[t+1] - s[t]` (the default).
    #[default]
    StateDeltas,
    /// The recorded (commanded) actions. For DART-style episodes, whose executed motion carries
    /// the injected noise, these are the clean labels; the state deltas are not.
    Actions,
}

impl TargetKind {
    /// The `st-data` transform: both drop the first step and binarise the gripper.
    #[must_use]
    pub fn config(self) -> TargetConfig {
        match self {
            Self::StateDeltas => TargetConfig::spatialvla(),
            Self::Actions => TargetConfig {
                state_deltas: false,
                drop_last: false,
                ..TargetConfig::spatialvla()
            },
        }
    }
}

impl std::str::FromStr for TargetKind {
    type Err = TrainError;
    fn from_str(s: &str) -> Result<Self> {
        match s {
            "state-deltas" => Ok(Self::StateDeltas),
            "actions" => Ok(Self::Actions),
            other => Err(TrainError::Config(format!(
                "targets `{other}`: expected state-deltas or actions"
            ))),
        }
    }
}

/// LoRA settings of a run.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LoraSettings {
    /// Rank.
    pub r: usize,
    /// Alpha (the update is scaled by alpha / r).
    pub alpha: f64,
    /// Dropout on the adapter input.
    pub dropout: f32,
    /// Gaussian (SpatialVLA's script) instead of Kaiming-uniform `A`.
    pub gaussian_init: bool,
}

impl Default for LoraSettings {
    fn default() -> Self {
        Self {
            r: 32,
            alpha: 32.0,
            dropout: 0.0,
            gaussian_init: false,
        }
    }
}

/// Every setting of a run (`RUN/config.json`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainConfig {
    /// Base checkpoint directory (HF layout); `None` with `preset`.
    pub base: Option<PathBuf>,
    /// Model preset (`tiny`) for a random base written into `RUN/base`.
    pub preset: Option<String>,
    /// Seed of the random base weights (with `preset`).
    pub init_seed: u64,
    /// Episode store.
    pub data: PathBuf,
    /// Training episodes drawn from the store (by `seed`); `None` takes every episode not held out.
    pub episodes: Option<usize>,
    /// Held-out validation episodes (drawn from the rest by `seed`).
    pub val_episodes: usize,
    /// Traces of the samples.
    pub traces: TraceMode,
    /// Observation buffer of the trace pipeline.
    pub buffer: usize,
    /// Latest positions kept per trace; `None` runs each trace through the whole buffer.
    pub trace_window: Option<usize>,
    /// Full training or LoRA.
    pub mode: TrainMode,
    /// LoRA settings (used with [`TrainMode::Lora`]).
    pub lora: LoraSettings,
    /// Peak learning rate.
    pub lr: f64,
    /// Warm-up steps (linear up to `lr`).
    pub warmup_steps: u64,
    /// Schedule after the warm-up.
    pub schedule: Schedule,
    /// AdamW beta1.
    pub beta1: f64,
    /// AdamW beta2.
    pub beta2: f64,
    /// AdamW epsilon.
    pub eps: f64,
    /// Decoupled weight decay.
    pub weight_decay: f64,
    /// Clip the global gradient norm to this (0: no clipping).
    pub max_grad_norm: f64,
    /// Epochs over the training samples.
    pub epochs: usize,
    /// Samples per micro-batch.
    pub batch_size: usize,
    /// Micro-batches per optimizer step.
    pub grad_accum: usize,
    /// Seed of the sample order, episode choice, adapter init and dropout.
    pub seed: u64,
    /// The loss.
    pub loss: LossKind,
    /// Log every this many optimizer steps.
    pub log_every: u64,
    /// Write a checkpoint every this many optimizer steps (0: only the final one).
    pub checkpoint_every: u64,
    /// Key of the training statistics in the exported `processor_config.json`.
    pub stats_key: String,
    /// Folder of the traced-depth cache (`None`: no cache).
    pub trace_cache: Option<PathBuf>,
    /// Where each frame's depth comes from: the episode's own, or ZoeDepth on the RGB image
    /// (the base checkpoint's `vision_zoe_model.*`, as SpatialVLA trains on Bridge).
    #[serde(default)]
    pub depth: DepthSource,
    /// CoTracker3 instead of Lucas–Kanade for the traces.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cotracker: Option<CoTrackerSettings>,
    /// Fit the preset's action grids to the training targets (SpatialVLA's equal-probability
    /// Gaussian bins, written into `RUN/base/processor_config.json`) instead of keeping its
    /// uniform placeholders. Only with `preset`: a trained base's tokens mean its own grids.
    #[serde(default)]
    pub fit_grids: bool,
    /// Normalise the targets with the base checkpoint's statistics instead of recomputing them
    /// from the training data. SpatialVLA recomputes them and then adapts its grids and action
    /// embeddings to the new data; without that adaptation, recomputed statistics move the
    /// targets to other bins than the base learned. Only with `base`.
    #[serde(default)]
    pub base_stats: bool,
    /// What the action targets are.
    #[serde(default)]
    pub targets: TargetKind,
    /// Weight of the training-only auxiliary loss: the squared error of a linear head that
    /// predicts the source and target objects' offsets from the TCP (decimetres, recorded by
    /// the simulator) from the hidden state of the last prompt position, the one the first
    /// action id is predicted from. 0 turns it off; it needs episodes recorded with the object
    /// positions (`st_data::privileged`). Not part of the exported model.
    #[serde(default)]
    pub aux_weight: f64,
    /// Where the model trains (`cpu`, `cuda[:N]`, `auto`); the weights and the optimizer state
    /// stay in f32 there.
    #[serde(default)]
    pub device: st_model::DeviceChoice,
}

/// CoTracker3 as the trace model of a run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct CoTrackerSettings {
    /// Converted weights (safetensors).
    pub weights: PathBuf,
    /// Model resolution `[H, W]`.
    pub resolution: [usize; 2],
}

impl Default for TrainConfig {
    fn default() -> Self {
        Self {
            base: None,
            preset: Some("tiny".into()),
            init_seed: 0,
            data: PathBuf::new(),
            episodes: None,
            val_episodes: 0,
            traces: TraceMode::C,
            buffer: 30,
            trace_window: None,
            mode: TrainMode::Full,
            lora: LoraSettings::default(),
            lr: 5e-5,
            warmup_steps: 0,
            schedule: Schedule::Constant,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-8,
            weight_decay: 0.0,
            max_grad_norm: 1.0,
            epochs: 2,
            batch_size: 1,
            grad_accum: 1,
            seed: 0,
            loss: LossKind::Ce,
            log_every: 1,
            checkpoint_every: 0,
            stats_key: "train".into(),
            trace_cache: None,
            depth: DepthSource::Observation,
            cotracker: None,
            fit_grids: false,
            base_stats: false,
            targets: TargetKind::StateDeltas,
            aux_weight: 0.0,
            device: st_model::DeviceChoice::Cpu,
        }
    }
}

impl TrainConfig {
    /// Checks every setting, naming the bad one.
    pub fn validate(&self) -> Result<()> {
        let bad = |m: String| Err(TrainError::Config(m));
        if self.base.is_some() == self.preset.is_some() {
            return bad("give exactly one of `base` (a checkpoint dir) and `preset`".into());
        }
        if self.base_stats && self.base.is_none() {
            return bad("base_stats needs `base`: a preset has no statistics of its own".into());
        }
        if self.fit_grids && self.base.is_some() {
            return bad(
                "fit_grids needs `preset`: refitting a trained base's grids would change what its \
                 action tokens mean"
                    .into(),
            );
        }
        if !(self.lr.is_finite() && self.lr > 0.0) {
            return bad(format!("lr must be a positive number, got {}", self.lr));
        }
        for (name, b) in [("beta1", self.beta1), ("beta2", self.beta2)] {
            if !(0.0..1.0).contains(&b) {
                return bad(format!("{name} must be in [0, 1), got {b}"));
            }
        }
        if !(self.eps.is_finite() && self.eps > 0.0) {
            return bad(format!("eps must be positive, got {}", self.eps));
        }
        if !(self.weight_decay.is_finite() && self.weight_decay >= 0.0) {
            return bad(format!(
                "weight_decay must be >= 0, got {}",
                self.weight_decay
            ));
        }
        if !(self.max_grad_norm.is_finite() && self.max_grad_norm >= 0.0) {
            return bad(format!(
                "max_grad_norm must be >= 0, got {}",
                self.max_grad_norm
            ));
        }
        if self.epochs == 0 || self.batch_size == 0 || self.grad_accum == 0 {
            return bad(format!(
                "epochs, batch_size and grad_accum must be at least 1 (got {}, {}, {})",
                self.epochs, self.batch_size, self.grad_accum
            ));
        }
        if self.log_every == 0 {
            return bad("log_every must be at least 1".into());
        }
        if self.episodes == Some(0) {
            return bad("episodes must be at least 1".into());
        }
        if self.traces != TraceMode::None && self.buffer < 2 {
            return bad(format!(
                "buffer must be at least 2 frames, got {}",
                self.buffer
            ));
        }
        if let Some(w) = self.trace_window.filter(|&w| w < 2) {
            return bad(format!(
                "trace_window must be at least 2 positions, got {w}"
            ));
        }
        if self.mode == TrainMode::Lora {
            self.lora_config().validate()?;
        }
        if !(self.aux_weight.is_finite() && self.aux_weight >= 0.0) {
            return bad(format!(
                "aux_weight must be a number >= 0, got {}",
                self.aux_weight
            ));
        }
        if self.cotracker.is_some() && self.traces == TraceMode::None {
            return bad("a CoTracker3 tracker needs traces a, b or c (traces is none)".into());
        }
        Ok(())
    }

    /// Samples per optimizer step.
    #[must_use]
    pub fn samples_per_step(&self) -> usize {
        self.batch_size * self.grad_accum
    }

    /// The LoRA config of the adapters.
    #[must_use]
    pub fn lora_config(&self) -> st_model::lora::LoraConfig {
        let mut c = st_model::lora::LoraConfig::spatialvla(self.lora.r, self.lora.alpha);
        c.dropout = self.lora.dropout;
        c.seed = self.seed;
        if self.lora.gaussian_init {
            c.init = st_model::lora::LoraInit::Gaussian;
        }
        c
    }

    /// The learning rate of optimizer step `step` (0-based) of `total`.
    #[must_use]
    pub fn lr_at(&self, step: u64, total: u64) -> f64 {
        if step < self.warmup_steps {
            return self.lr * (step + 1) as f64 / self.warmup_steps as f64;
        }
        match self.schedule {
            Schedule::Constant => self.lr,
            Schedule::Cosine => {
                let span = total.saturating_sub(self.warmup_steps).max(1) as f64;
                let p = ((step - self.warmup_steps) as f64 / span).min(1.0);
                self.lr * 0.5 * (1.0 + (std::f64::consts::PI * p).cos())
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn schedule_warms_up_then_decays() {
        let c = TrainConfig {
            lr: 1.0,
            warmup_steps: 4,
            schedule: Schedule::Cosine,
            ..TrainConfig::default()
        };
        assert_eq!(c.lr_at(0, 14), 0.25);
        assert_eq!(c.lr_at(3, 14), 1.0);
        assert_eq!(c.lr_at(4, 14), 1.0);
        assert!((c.lr_at(9, 14) - 0.5).abs() < 1e-12);
        assert!(c.lr_at(13, 14) < 0.03);
        let k = TrainConfig {
            lr: 2.0,
            ..TrainConfig::default()
        };
        assert_eq!(k.lr_at(100, 10), 2.0);
    }

    #[test]
    fn validation_names_the_setting() {
        let c = TrainConfig {
            lr: -1.0,
            ..TrainConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().contains("lr"));
        let c = TrainConfig {
            base: Some("x".into()),
            ..TrainConfig::default()
        };
        assert!(c.validate().unwrap_err().to_string().contains("base"));
        for w in [f64::NAN, -0.5] {
            let c = TrainConfig {
                aux_weight: w,
                ..TrainConfig::default()
            };
            assert!(c.validate().unwrap_err().to_string().contains("aux_weight"));
        }
    }
}
