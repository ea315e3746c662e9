//! ZoeDepth ("ZoeDepth: Zero-shot Transfer by Combining Relative and Metric Depth", Bhat et al.
//! 2023, <https://arxiv.org/abs/2302.12288>), as `transformers`' `ZoeDepthForDepthEstimation`
//! (<https://github.com/huggingface/transformers/blob/v4.47.1/src/transformers/models/zoedepth/modeling_zoedepth.py>):
//! BEiT backbone -> DPT neck -> relative head -> metric-bins head(s) (+ router).
//!
//! Weight names mirror the checkpoint: `backbone.*`, `neck.*`, `relative_head.*`,
//! `metric_head.*`; inside a SpatialVLA checkpoint they sit below `vision_zoe_model.`.
//! [`ZoeDepth::spatialvla_depth`] is SpatialVLA's depth path (reflect pad, bicubic resizes, crop).

pub mod beit;
pub mod config;
pub mod head;
pub mod layers;
pub mod neck;

use std::path::Path;

use candle_core::{DType, Device, Result, Tensor};
use candle_nn::VarBuilder;

pub use config::{BeitConfig, BinConfiguration, ZoeDepthConfig};

use crate::checkpoint::{LoadOptions, TensorStore};
use crate::error::ModelError;
use crate::interp::{self, Mode};

/// What `ZoeDepthForDepthEstimation.forward` returns.
#[derive(Debug, Clone)]
pub struct ZoeDepthOutput {
    /// Metric depth `[B, H', W']` in metres (H' = 2 x the last fused map, 2 x 8 x H / patch).
    pub predicted_depth: Tensor,
    /// The router's logits `[B, 2]` (models with several heads).
    pub domain_logits: Option<Tensor>,
}

/// The whole model.
#[derive(Debug, Clone)]
pub struct ZoeDepth {
    backbone: beit::Beit,
    neck: neck::Neck,
    relative_head: neck::RelativeHead,
    metric_head: head::MetricHead,
    cfg: ZoeDepthConfig,
    device: Device,
    dtype: DType,
}

/// The side SpatialVLA feeds ZoeDepth.
pub const SPATIALVLA_ZOE_SIZE: usize = 384;
/// The reflect padding SpatialVLA adds around its 224 px image.
pub const SPATIALVLA_ZOE_PAD: usize = 31;

impl ZoeDepth {
    /// Builds the model from `vb` (rooted where `backbone.*` lives).
    pub fn new(cfg: &ZoeDepthConfig, vb: VarBuilder) -> Result<Self> {
        cfg.validate()
            .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        let hidden = cfg.backbone_config.hidden_size;
        Ok(Self {
            backbone: beit::Beit::new(&cfg.backbone_config, vb.pp("backbone"))?,
            neck: neck::Neck::new(cfg, hidden, vb.pp("neck"))?,
            relative_head: neck::RelativeHead::new(cfg, vb.pp("relative_head"))?,
            metric_head: head::MetricHead::new(cfg, vb.pp("metric_head"))?,
            cfg: cfg.clone(),
            device: vb.device().clone(),
            dtype: vb.dtype(),
        })
    }

    /// Loads a `ZoeDepthForDepthEstimation` checkpoint directory (`model_type: zoedepth`), or
    /// the ZoeDepth inside a SpatialVLA checkpoint directory (`vision_zoe_model.*`); a missing or
    /// misshaped tensor is an error naming it.
    pub fn load(dir: &Path, opts: &LoadOptions) -> crate::Result<Self> {
        let path = dir.join("config.json");
        #[derive(serde::Deserialize)]
        struct Kind {
            #[serde(default)]
            model_type: String,
        }
        let kind: Kind = st_core::json::read_json(&path)?;
        if kind.model_type != "zoedepth" {
            return crate::Checkpoint::open(dir)?.load_zoedepth(opts);
        }
        let cfg = ZoeDepthConfig::from_file(&path)?;
        let store = TensorStore::open_dir(dir)?;
        Self::new(&cfg, store.var_builder(opts.dtype, &opts.device)).map_err(|e| {
            ModelError::Checkpoint {
                dir: dir.to_path_buf(),
                message: e.to_string(),
            }
        })
    }

    /// The configuration.
    #[must_use]
    pub fn config(&self) -> &ZoeDepthConfig {
        &self.cfg
    }

    /// The device of the weights.
    #[must_use]
    pub fn device(&self) -> &Device {
        &self.device
    }

    /// The backbone (for benchmarks of single layers).
    #[must_use]
    pub fn backbone(&self) -> &beit::Beit {
        &self.backbone
    }

    /// The neck (for benchmarks of single stages).
    #[must_use]
    pub fn neck(&self) -> &neck::Neck {
        &self.neck
    }

    /// The relative head (for benchmarks of single stages).
    #[must_use]
    pub fn relative_head(&self) -> &neck::RelativeHead {
        &self.relative_head
    }

    /// The metric head (for benchmarks of single stages).
    #[must_use]
    pub fn metric_head(&self) -> &head::MetricHead {
        &self.metric_head
    }

    /// `pixel_values` `[B, 3, H, W]` normalised as HF receives them -> depth in metres.
    pub fn forward(&self, pixel_values: &Tensor) -> Result<ZoeDepthOutput> {
        let (feats, grid) = self.backbone.forward(pixel_values)?;
        let neck = self.neck.forward(&feats, grid)?;
        let (relative, features) = self.relative_head.forward(&neck.fused)?;
        let out = self
            .metric_head
            .forward(&features, &neck.bottleneck, &neck.fused, &relative)?;
        Ok(ZoeDepthOutput {
            predicted_depth: out.depth.squeeze(1)?,
            domain_logits: out.domain_logits,
        })
    }

    /// SpatialVLA's depth path: pixels in [0, 1] `[B, 3, S, S]` -> reflect pad 31 ->
    /// bicubic (align corners) to 384 -> `(x - 0.5) / 0.5` -> model -> bicubic (align corners)
    /// to S + 62 -> crop 31 -> metres `[B, S, S]` (resizes in f32, the model in its dtype).
    pub fn spatialvla_depth(&self, pixels01: &Tensor) -> Result<Tensor> {
        let (_, _, h, w) = pixels01.dims4()?;
        let p = SPATIALVLA_ZOE_PAD;
        let x = interp::reflect_pad(&pixels01.to_dtype(DType::F32)?, p)?;
        let s = SPATIALVLA_ZOE_SIZE;
        let x = interp::resize(&x, s, s, Mode::Bicubic, true)?;
        let x = ((x - 0.5)? / 0.5)?.to_dtype(self.dtype)?;
        let d = self
            .forward(&x)?
            .predicted_depth
            .unsqueeze(1)?
            .to_dtype(DType::F32)?;
        let d = interp::resize(&d, h + 2 * p, w + 2 * p, Mode::Bicubic, true)?;
        d.narrow(2, p, h)?.narrow(3, p, w)?.squeeze(1)
    }
}
