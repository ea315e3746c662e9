//! The ST-VLA policy: Spatial Traces drawn into the depth map (or, for the TraceVLA-style
//! baseline, onto a second RGB image), a SpatialVLA-architecture checkpoint, de-tokenised and
//! un-normalised action chunks, and SimplerEnv's chunk ensembling.

use std::path::Path;
use std::sync::Arc;

use st_core::{DepthEstimator, DepthSource, ObservationDepth, Rgb8Image};
use st_model::act::{act, ActRequest};
use st_model::cotracker::CoTrackerTracker;
use st_model::ensemble::ChunkEnsembler;
use st_model::processor::ProcessorConfig;
use st_model::prompt::InputMode;
use st_model::{Checkpoint, LoadOptions, SpatialVla, ZoeDepthEstimator};
use st_traces::{
    draw_traces_rgb, LkConfig, RgbRenderConfig, SpatialTraces, SpatialTracesConfig, TraceMode,
};

use crate::error::{PolicyError, Result};
use crate::policy::{ActionChunk, CancelFlag, Policy, PolicyMetadata, PolicyObservation};

/// Settings of the ST-VLA policy.
#[derive(Clone, Debug)]
pub struct StVlaConfig {
    /// How traces reach the model.
    pub traces: TraceMode,
    /// The Spatial Traces pipeline (its depth variant is set from [`StVlaConfig::traces`]).
    pub pipeline: SpatialTracesConfig,
    /// Lucas–Kanade settings (used when `tracker` is `None`).
    pub lk: LkConfig,
    /// CoTracker3 instead of Lucas–Kanade (window mode over the buffer); cloning shares the weights.
    pub tracker: Option<CoTrackerTracker>,
    /// Dataset statistics key for un-normalisation; `None` takes the only one, else
    /// `bridge_orig/1.0.0`.
    pub unnorm_key: Option<String>,
    /// Ensemble overlapping chunks (SimplerEnv's setting) and return one action per step;
    /// `false` returns the whole chunk.
    pub ensemble: bool,
    /// Separator token between the two images in TraceVLA mode.
    pub separator: u32,
    /// Prompts of more tokens are refused (attention memory grows with their square).
    pub max_prompt_tokens: usize,
}

impl Default for StVlaConfig {
    fn default() -> Self {
        Self {
            traces: TraceMode::C,
            pipeline: SpatialTracesConfig::default(),
            lk: LkConfig::default(),
            tracker: None,
            unnorm_key: None,
            ensemble: true,
            separator: st_model::prompt::TRACEVLA_SEPARATOR,
            max_prompt_tokens: st_model::prompt::DEFAULT_MAX_TEXT_TOKENS,
        }
    }
}

/// A loaded checkpoint shared by every policy instance (one per server connection).
pub struct StVlaModel {
    model: SpatialVla,
    processor: ProcessorConfig,
    tokenizer: tokenizers::Tokenizer,
    name: String,
    depth: Box<dyn DepthEstimator>,
}

impl StVlaModel {
    /// Loads a checkpoint directory (HF layout with `processor_config.json` and
    /// `tokenizer.json`); depth comes with the observations.
    pub fn load(dir: &Path) -> Result<Self> {
        Self::load_with_depth(dir, DepthSource::Observation, &LoadOptions::default())
    }

    /// Loads a checkpoint directory onto `opts`' device and dtype, with the depth taken from
    /// `depth`: the observation's, or ZoeDepth's estimate from RGB (the checkpoint's
    /// `vision_zoe_model.*`, as SpatialVLA does).
    pub fn load_with_depth(dir: &Path, depth: DepthSource, opts: &LoadOptions) -> Result<Self> {
        let setup = |e: st_model::ModelError| PolicyError::Setup(e.to_string());
        let ckpt = Checkpoint::open(dir).map_err(setup)?;
        let depth: Box<dyn DepthEstimator> = match depth {
            DepthSource::Observation => Box::new(ObservationDepth),
            DepthSource::Zoe => Box::new(ZoeDepthEstimator::new(
                ckpt.load_zoedepth(opts).map_err(setup)?,
                ckpt.config.vision_config.image_size,
            )),
        };
        let processor = ckpt.processor.clone().ok_or_else(|| {
            PolicyError::Setup(format!(
                "{}: no processor_config.json (needed for the action grids and statistics)",
                dir.display()
            ))
        })?;
        let tokenizer = ckpt.tokenizer().map_err(setup)?;
        let model = ckpt.load_model(opts).map_err(setup)?;
        let name = dir.file_name().map_or_else(
            || dir.display().to_string(),
            |n| n.to_string_lossy().into_owned(),
        );
        Ok(Self {
            model,
            processor,
            tokenizer,
            name,
            depth,
        })
    }

    /// Where the depth comes from (`observation` or `zoedepth`).
    #[must_use]
    pub fn depth_name(&self) -> &str {
        self.depth.name()
    }

    /// The model.
    #[must_use]
    pub fn model(&self) -> &SpatialVla {
        &self.model
    }

    /// The processor configuration.
    #[must_use]
    pub fn processor(&self) -> &ProcessorConfig {
        &self.processor
    }

    /// Token ids of an instruction as SpatialVLA's processor makes them
    /// ([`st_model::prompt::instruction_ids`]); more than `max_tokens` tokens are refused.
    pub fn text_ids(&self, instruction: &str, max_tokens: usize) -> Result<Vec<u32>> {
        st_model::prompt::instruction_ids(&self.tokenizer, instruction, max_tokens)
            .map_err(|e| PolicyError::BadObservation(e.to_string()))
    }
}

/// One episode's ST-VLA policy over a shared [`StVlaModel`]. Traces are computed at the
/// resolution of the images it receives, as `st-data` computes them for training, so serve and
/// evaluate at the training episodes' image size.
pub struct StVlaPolicy {
    shared: Arc<StVlaModel>,
    cfg: StVlaConfig,
    unnorm_key: String,
    traces: Option<SpatialTraces>,
    ensembler: ChunkEnsembler,
    text: Option<(String, Vec<u32>)>,
    last_traces: Vec<st_traces::Trace>,
    cancel: Option<CancelFlag>,
}

impl StVlaPolicy {
    /// A policy over `shared` with `cfg`; the pipeline and statistics key are checked here.
    pub fn new(shared: Arc<StVlaModel>, cfg: StVlaConfig) -> Result<Self> {
        let unnorm_key = cfg
            .unnorm_key
            .clone()
            .unwrap_or_else(|| shared.processor.default_unnorm_key());
        shared
            .processor
            .stats(&unnorm_key)
            .map_err(|e| PolicyError::Setup(e.to_string()))?;
        let traces = if cfg.traces == TraceMode::None {
            None
        } else {
            let mut pc = cfg.pipeline.clone();
            if let Some(v) = cfg.traces.depth_variant() {
                pc.depth.variant = v;
            }
            let pipeline = match &cfg.tracker {
                Some(t) => SpatialTraces::with_tracker(pc, Box::new(t.clone())),
                None => SpatialTraces::new(pc, cfg.lk),
            };
            Some(pipeline.map_err(|e| PolicyError::Setup(format!("spatial traces: {e}")))?)
        };
        let chunk = shared.processor.action_chunk_size;
        Ok(Self {
            shared,
            unnorm_key,
            traces,
            ensembler: ChunkEnsembler::new(chunk, -0.8),
            text: None,
            last_traces: Vec::new(),
            cancel: None,
            cfg,
        })
    }

    fn text_ids(&mut self, prompt: &str) -> Result<Vec<u32>> {
        if let Some((p, ids)) = &self.text {
            if p == prompt {
                return Ok(ids.clone());
            }
        }
        let ids = self.shared.text_ids(prompt, self.cfg.max_prompt_tokens)?;
        self.text = Some((prompt.to_owned(), ids.clone()));
        Ok(ids)
    }
}

impl Policy for StVlaPolicy {
    fn metadata(&self) -> PolicyMetadata {
        let s = self.shared.model.config().vision_config.image_size;
        PolicyMetadata {
            policy: format!(
                "st-vla:{} traces={} depth={}",
                self.shared.name,
                self.cfg.traces.name(),
                self.shared.depth.name()
            ),
            action_horizon: if self.cfg.ensemble {
                1
            } else {
                self.shared.processor.action_chunk_size
            },
            action_dim: 7,
            image_size: Some([s, s]),
            uses_depth: self.shared.depth.needs_observed_depth(),
        }
    }

    fn reset(&mut self) {
        if let Some(t) = &mut self.traces {
            t.reset();
        }
        self.ensembler.reset();
        self.last_traces.clear();
    }

    fn last_traces(&self) -> &[st_traces::Trace] {
        &self.last_traces
    }

    fn set_cancel(&mut self, cancel: CancelFlag) {
        self.cancel = Some(cancel);
    }

    fn infer(&mut self, obs: &PolicyObservation) -> Result<ActionChunk> {
        let estimated = self
            .shared
            .depth
            .estimate(&obs.image, obs.depth.as_ref())
            .map_err(|e| PolicyError::BadObservation(e.to_string()))?;
        let depth = &estimated;
        let text_ids = self.text_ids(&obs.prompt)?;
        let mut traced_rgb: Option<Rgb8Image> = None;
        let traced_depth = match &mut self.traces {
            None => None,
            Some(p) => {
                let out = p
                    .step(obs.image.clone(), depth.clone())
                    .map_err(|e| PolicyError::Inference(format!("spatial traces: {e}")))?;
                let traced = if self.cfg.traces == TraceMode::TraceVla {
                    traced_rgb = Some(
                        draw_traces_rgb(&obs.image, &out.traces, &RgbRenderConfig::default())
                            .map_err(|e| PolicyError::Inference(format!("trace overlay: {e}")))?,
                    );
                    None
                } else {
                    Some(out.traced_depth)
                };
                self.last_traces = out.traces;
                traced
            }
        };
        let req = ActRequest {
            rgb: &obs.image,
            depth: traced_depth.as_ref().unwrap_or(depth),
            traced_rgb: traced_rgb.as_ref(),
            text_ids,
            intrinsics_key: self.unnorm_key.clone(),
            unnorm_key: self.unnorm_key.clone(),
            mode: if traced_rgb.is_some() {
                InputMode::TraceVla {
                    separator: self.cfg.separator,
                }
            } else {
                InputMode::Single
            },
            cancel: self.cancel.as_deref(),
        };
        let out = act(&self.shared.model, &self.shared.processor, &req)
            .map_err(|e| PolicyError::Inference(e.to_string()))?;
        let to32 = |a: &[f64; 7]| a.map(|v| v as f32);
        let actions = if self.cfg.ensemble {
            let a = self
                .ensembler
                .step(&out.actions)
                .map_err(|e| PolicyError::Inference(e.to_string()))?;
            vec![to32(&a)]
        } else {
            out.actions.iter().map(to32).collect()
        };
        Ok(ActionChunk { actions })
    }
}
