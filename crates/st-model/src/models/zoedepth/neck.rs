//! The DPT neck of ZoeDepth (Ranftl et al. 2021, <https://arxiv.org/abs/2103.13413>):
//! reassemble (readout projection, 1x1 projection, resize by 4 / 2 / 1 / 0.5), 3x3 convs to the
//! fusion width, and the fusion stage (pre-activation residual units, bilinear x2 upsampling).
//! Plus the relative-depth head that reads the last fused map.
//!
//! Weight names below `neck.`: `reassemble_stage.{readout_projects.N.0, layers.N.{projection,
//! resize}}`, `convs.N`, `fusion_stage.layers.N.{projection, residual_layer{1,2}.convolution{1,2}}`;
//! and `relative_head.{conv1, conv2, conv3}`.

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::config::ZoeDepthConfig;
use super::layers::{linear, upsample2, BatchNorm, Conv2d, ConvTransposeBlock};
use crate::interp::{self, Mode};

/// How a reassembled map changes size.
#[derive(Debug, Clone)]
enum Resize {
    Up(ConvTransposeBlock),
    Same,
    Down(Conv2d),
}

/// One `reassemble_stage.layers.N`.
#[derive(Debug, Clone)]
struct ReassembleLayer {
    projection: Conv2d,
    resize: Resize,
}

impl ReassembleLayer {
    fn new(hidden: usize, channels: usize, factor: f64, vb: VarBuilder) -> Result<Self> {
        let projection = Conv2d::pointwise(hidden, channels, vb.pp("projection"))?;
        #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
        let resize = if factor > 1.0 {
            Resize::Up(ConvTransposeBlock::new(
                channels,
                channels,
                factor as usize,
                vb.pp("resize"),
            )?)
        } else if factor == 1.0 {
            Resize::Same
        } else {
            Resize::Down(Conv2d::new(
                channels,
                channels,
                3,
                (1.0 / factor) as usize,
                1,
                true,
                vb.pp("resize"),
            )?)
        };
        Ok(Self { projection, resize })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let x = self.projection.forward(x)?;
        match &self.resize {
            Resize::Up(t) => t.forward(&x),
            Resize::Same => Ok(x),
            Resize::Down(c) => c.forward(&x),
        }
    }
}

/// `ZoeDepthPreActResidualLayer`.
#[derive(Debug, Clone)]
struct ResidualUnit {
    convolution1: Conv2d,
    convolution2: Conv2d,
    batch_norm: Option<(BatchNorm, BatchNorm)>,
}

impl ResidualUnit {
    fn new(cfg: &ZoeDepthConfig, vb: VarBuilder) -> Result<Self> {
        let f = cfg.fusion_hidden_size;
        let bn = cfg.use_batch_norm_in_fusion_residual;
        let bias = cfg.use_bias_in_fusion_residual.unwrap_or(!bn);
        let batch_norm = if bn {
            Some((
                BatchNorm::new(f, cfg.batch_norm_eps, vb.pp("batch_norm1"))?,
                BatchNorm::new(f, cfg.batch_norm_eps, vb.pp("batch_norm2"))?,
            ))
        } else {
            None
        };
        Ok(Self {
            convolution1: Conv2d::same3(f, f, bias, vb.pp("convolution1"))?,
            convolution2: Conv2d::same3(f, f, bias, vb.pp("convolution2"))?,
            batch_norm,
        })
    }

    fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let mut h = self.convolution1.forward(&x.relu()?)?;
        if let Some((b1, _)) = &self.batch_norm {
            h = b1.forward(&h)?;
        }
        let mut h = self.convolution2.forward(&h.relu()?)?;
        if let Some((_, b2)) = &self.batch_norm {
            h = b2.forward(&h)?;
        }
        h + x
    }
}

/// `fusion_stage.layers.N`.
#[derive(Debug, Clone)]
struct FusionLayer {
    projection: Conv2d,
    residual_layer1: ResidualUnit,
    residual_layer2: ResidualUnit,
}

impl FusionLayer {
    fn new(cfg: &ZoeDepthConfig, vb: VarBuilder) -> Result<Self> {
        let f = cfg.fusion_hidden_size;
        Ok(Self {
            projection: Conv2d::pointwise(f, f, vb.pp("projection"))?,
            residual_layer1: ResidualUnit::new(cfg, vb.pp("residual_layer1"))?,
            residual_layer2: ResidualUnit::new(cfg, vb.pp("residual_layer2"))?,
        })
    }

    fn forward(&self, x: &Tensor, residual: Option<&Tensor>) -> Result<Tensor> {
        let mut h = x.clone();
        if let Some(r) = residual {
            let (_, _, hh, ww) = h.dims4()?;
            let r = interp::resize(r, hh, ww, Mode::Bilinear, false)?;
            h = (h + self.residual_layer1.forward(&r)?)?;
        }
        let h = self.residual_layer2.forward(&h)?;
        self.projection.forward(&upsample2(&h)?)
    }
}

/// Reassemble + convs + fusion (`neck`).
#[derive(Debug, Clone)]
pub struct Neck {
    readout_projects: Option<Vec<candle_nn::Linear>>,
    layers: Vec<ReassembleLayer>,
    convs: Vec<Conv2d>,
    fusion: Vec<FusionLayer>,
}

/// What the neck hands to the heads.
#[derive(Debug, Clone)]
pub struct NeckOutput {
    /// The fused maps, lowest resolution first (`hidden_states` in HF).
    pub fused: Vec<Tensor>,
    /// The last (lowest resolution) conv feature: the bottleneck.
    pub bottleneck: Tensor,
}

impl Neck {
    /// Loads `neck.*` for a backbone of width `hidden`.
    pub fn new(cfg: &ZoeDepthConfig, hidden: usize, vb: VarBuilder) -> Result<Self> {
        let rs = vb.pp("reassemble_stage");
        let readout_projects = if cfg.readout_type == "project" {
            Some(
                (0..cfg.neck_hidden_sizes.len())
                    .map(|i| {
                        linear(
                            2 * hidden,
                            hidden,
                            true,
                            rs.pp("readout_projects").pp(i).pp(0),
                        )
                    })
                    .collect::<Result<Vec<_>>>()?,
            )
        } else {
            None
        };
        let layers = cfg
            .neck_hidden_sizes
            .iter()
            .zip(&cfg.reassemble_factors)
            .enumerate()
            .map(|(i, (&c, &f))| ReassembleLayer::new(hidden, c, f, rs.pp("layers").pp(i)))
            .collect::<Result<Vec<_>>>()?;
        let convs = cfg
            .neck_hidden_sizes
            .iter()
            .enumerate()
            .map(|(i, &c)| Conv2d::same3(c, cfg.fusion_hidden_size, false, vb.pp("convs").pp(i)))
            .collect::<Result<Vec<_>>>()?;
        let fusion = (0..cfg.neck_hidden_sizes.len())
            .map(|i| FusionLayer::new(cfg, vb.pp("fusion_stage").pp("layers").pp(i)))
            .collect::<Result<Vec<_>>>()?;
        Ok(Self {
            readout_projects,
            layers,
            convs,
            fusion,
        })
    }

    /// Backbone features (each `[B, N+1, h]`) on a `(gh, gw)` grid -> fused maps.
    pub fn forward(&self, feats: &[Tensor], grid: (usize, usize)) -> Result<NeckOutput> {
        let (gh, gw) = grid;
        let mut convd = Vec::with_capacity(feats.len());
        for (i, f) in feats.iter().enumerate() {
            let (b, n1, h) = f.dims3()?;
            let tokens = f.narrow(1, 1, n1 - 1)?;
            let tokens = match &self.readout_projects {
                Some(rp) => {
                    let cls = f.narrow(1, 0, 1)?.broadcast_as((b, n1 - 1, h))?;
                    let cat = Tensor::cat(&[&tokens, &cls.contiguous()?], 2)?;
                    let lin = rp
                        .get(i)
                        .ok_or_else(|| candle_core::Error::Msg("readout project".into()))?;
                    crate::vmath::gelu_erf(&lin.forward(&cat)?)?
                }
                None => tokens,
            };
            let map = tokens
                .transpose(1, 2)?
                .contiguous()?
                .reshape((b, h, gh, gw))?;
            let layer = self
                .layers
                .get(i)
                .ok_or_else(|| candle_core::Error::Msg("reassemble layer".into()))?;
            let conv = self
                .convs
                .get(i)
                .ok_or_else(|| candle_core::Error::Msg("neck conv".into()))?;
            convd.push(conv.forward(&layer.forward(&map)?)?);
        }
        let bottleneck = convd
            .last()
            .cloned()
            .ok_or_else(|| candle_core::Error::Msg("no neck features".into()))?;
        let mut fused: Vec<Tensor> = Vec::with_capacity(convd.len());
        for (feat, layer) in convd.iter().rev().zip(&self.fusion) {
            let next = match fused.last() {
                None => layer.forward(feat, None)?,
                Some(prev) => layer.forward(prev, Some(feat))?,
            };
            fused.push(next);
        }
        Ok(NeckOutput { fused, bottleneck })
    }
}

/// `relative_head`: relative depth and the features the metric head conditions on.
#[derive(Debug, Clone)]
pub struct RelativeHead {
    projection: Option<Conv2d>,
    conv1: Conv2d,
    conv2: Conv2d,
    conv3: Conv2d,
    head_in_index: i64,
}

impl RelativeHead {
    /// Loads `relative_head.*`.
    pub fn new(cfg: &ZoeDepthConfig, vb: VarBuilder) -> Result<Self> {
        let f = cfg.fusion_hidden_size;
        let projection = if cfg.add_projection {
            Some(Conv2d::same3(256, 256, true, vb.pp("projection"))?)
        } else {
            None
        };
        Ok(Self {
            projection,
            conv1: Conv2d::same3(f, f / 2, true, vb.pp("conv1"))?,
            conv2: Conv2d::same3(f / 2, cfg.num_relative_features, true, vb.pp("conv2"))?,
            conv3: Conv2d::pointwise(cfg.num_relative_features, 1, vb.pp("conv3"))?,
            head_in_index: cfg.head_in_index,
        })
    }

    /// Fused maps -> (relative depth `[B, 1, H, W]`, features `[B, R, H, W]`).
    pub fn forward(&self, fused: &[Tensor]) -> Result<(Tensor, Tensor)> {
        let n = i64::try_from(fused.len()).map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        let i = if self.head_in_index < 0 {
            n + self.head_in_index
        } else {
            self.head_in_index
        };
        let x = usize::try_from(i)
            .ok()
            .and_then(|i| fused.get(i))
            .ok_or_else(|| candle_core::Error::Msg(format!("head_in_index {i} out of range")))?;
        let mut x = x.clone();
        if let Some(p) = &self.projection {
            x = p.forward(&x)?.relu()?;
        }
        let x = upsample2(&self.conv1.forward(&x)?)?;
        let features = self.conv2.forward(&x)?.relu()?;
        let depth = self.conv3.forward(&features)?.relu()?;
        Ok((depth, features))
    }
}
