//! The BEiT backbone (`BeitBackbone`, Bao et al. 2021, <https://arxiv.org/abs/2106.08254>) as
//! ZoeDepth uses it: patch embedding + CLS, pre-norm layers with layer scale and a relative
//! position bias table per layer (bilinearly resized to the input's patch grid as in MiDaS v3.1),
//! and the hidden states at `out_indices` as token sequences.
//!
//! Weight names below `backbone.`: `embeddings.{cls_token, patch_embeddings.projection}`,
//! `encoder.layer.N.{attention.attention.{query,key,value,relative_position_bias},
//! attention.output.dense, intermediate.dense, output.dense, layernorm_before, layernorm_after,
//! lambda_1, lambda_2}`.

use candle_core::{Module, Result, Tensor};
use candle_nn::VarBuilder;

use super::config::BeitConfig;
use super::layers::{attention, linear};
use crate::interp::{self, Mode};
use crate::models::siglip::LayerNorm;
use crate::ops::OpsMode;

/// One `relative_position_bias` table: `[(2Wh-1)(2Ww-1) + 3, heads]`.
#[derive(Debug, Clone)]
pub struct RelativePositionBias {
    table: Tensor,
    window: (usize, usize),
    heads: usize,
}

impl RelativePositionBias {
    /// Loads `relative_position_bias_table` for the pre-training window.
    pub fn new(window: (usize, usize), heads: usize, vb: VarBuilder) -> Result<Self> {
        let n = (2 * window.0 - 1) * (2 * window.1 - 1) + 3;
        Ok(Self {
            table: vb.get((n, heads), "relative_position_bias_table")?,
            window,
            heads,
        })
    }

    /// The bias `[heads, N+1, N+1]` for a patch grid `(wh, ww)`.
    pub fn bias(&self, wh: usize, ww: usize) -> Result<Tensor> {
        let (oh, ow) = (2 * self.window.0 - 1, 2 * self.window.1 - 1);
        let (nh, nw) = (2 * wh - 1, 2 * ww - 1);
        let old = oh * ow;
        let sub = self.table.narrow(0, 0, old)?;
        let extra = self.table.narrow(0, old, 3)?;
        let table = if (oh, ow) == (nh, nw) {
            self.table.clone()
        } else {
            // HF reshapes the table as (old_width, old_height) before resizing to
            // (new_height, new_width).
            let sub = sub
                .reshape((1, ow, oh, self.heads))?
                .permute((0, 3, 1, 2))?
                .contiguous()?;
            let sub = interp::resize(&sub, nh, nw, Mode::Bilinear, false)?;
            let sub = sub.permute((0, 2, 3, 1))?.reshape((nh * nw, self.heads))?;
            Tensor::cat(&[sub, extra], 0)?
        };
        let index = relative_position_index(wh, ww);
        let n = wh * ww + 1;
        let idx = Tensor::from_vec(index, n * n, table.device())?;
        table
            .index_select(&idx, 0)?
            .reshape((n, n, self.heads))?
            .permute((2, 0, 1))?
            .contiguous()
    }
}

/// The relative position index of a `(wh, ww)` grid plus CLS, flattened `[(N+1)^2]`
/// (`BeitRelativePositionBias.generate_relative_position_index`).
#[must_use]
pub fn relative_position_index(wh: usize, ww: usize) -> Vec<u32> {
    let area = wh * ww;
    let n = area + 1;
    let num = (2 * wh - 1) * (2 * ww - 1) + 3;
    let mut idx = vec![0u32; n * n];
    for i in 0..area {
        let (yi, xi) = (i / ww, i % ww);
        for j in 0..area {
            let (yj, xj) = (j / ww, j % ww);
            let dy = yi + wh - 1 - yj;
            let dx = xi + ww - 1 - xj;
            #[allow(clippy::cast_possible_truncation)]
            let v = (dy * (2 * ww - 1) + dx) as u32;
            idx[(i + 1) * n + j + 1] = v;
        }
    }
    #[allow(clippy::cast_possible_truncation)]
    let (a, b, c) = ((num - 3) as u32, (num - 2) as u32, (num - 1) as u32);
    idx[..n].fill(a);
    for i in 0..n {
        idx[i * n] = b;
    }
    idx[0] = c;
    idx
}

/// Self-attention (`attention.attention` + `attention.output.dense`).
#[derive(Debug, Clone)]
pub struct BeitAttention {
    query: candle_nn::Linear,
    key: candle_nn::Linear,
    value: candle_nn::Linear,
    dense: candle_nn::Linear,
    relative_position_bias: Option<RelativePositionBias>,
    heads: usize,
}

impl BeitAttention {
    /// Loads one layer's `attention`.
    pub fn new(cfg: &BeitConfig, vb: VarBuilder) -> Result<Self> {
        let h = cfg.hidden_size;
        let a = vb.pp("attention");
        let w = cfg.window();
        let relative_position_bias = if cfg.use_relative_position_bias {
            Some(RelativePositionBias::new(
                (w, w),
                cfg.num_attention_heads,
                a.pp("relative_position_bias"),
            )?)
        } else {
            None
        };
        Ok(Self {
            query: linear(h, h, true, a.pp("query"))?,
            key: linear(h, h, false, a.pp("key"))?,
            value: linear(h, h, true, a.pp("value"))?,
            dense: linear(h, h, true, vb.pp("output").pp("dense"))?,
            relative_position_bias,
            heads: cfg.num_attention_heads,
        })
    }

    /// `[B, N+1, h]` -> `[B, N+1, h]` on a `(wh, ww)` patch grid.
    pub fn forward(
        &self,
        xs: &Tensor,
        grid: (usize, usize),
        shared: Option<&Tensor>,
    ) -> Result<Tensor> {
        let q = self.query.forward(xs)?;
        let k = self.key.forward(xs)?;
        let v = self.value.forward(xs)?;
        let own = match &self.relative_position_bias {
            Some(r) => Some(r.bias(grid.0, grid.1)?),
            None => None,
        };
        let bias = match (own, shared) {
            (Some(a), Some(b)) => Some((a + b)?),
            (Some(a), None) => Some(a),
            (None, Some(b)) => Some(b.clone()),
            (None, None) => None,
        };
        let out = attention(&q, &k, &v, self.heads, bias.as_ref())?;
        self.dense.forward(&out)
    }
}

/// One BEiT layer (`encoder.layer.N`).
#[derive(Debug, Clone)]
pub struct BeitLayer {
    layernorm_before: LayerNorm,
    attention: BeitAttention,
    layernorm_after: LayerNorm,
    intermediate: candle_nn::Linear,
    output: candle_nn::Linear,
    lambda_1: Option<Tensor>,
    lambda_2: Option<Tensor>,
}

impl BeitLayer {
    /// Loads one layer.
    pub fn new(cfg: &BeitConfig, vb: VarBuilder) -> Result<Self> {
        let (h, eps) = (cfg.hidden_size, cfg.layer_norm_eps);
        let (lambda_1, lambda_2) = if cfg.layer_scale_init_value > 0.0 {
            (Some(vb.get(h, "lambda_1")?), Some(vb.get(h, "lambda_2")?))
        } else {
            (None, None)
        };
        Ok(Self {
            layernorm_before: LayerNorm::new(h, eps, OpsMode::Fused, vb.pp("layernorm_before"))?,
            attention: BeitAttention::new(cfg, vb.pp("attention"))?,
            layernorm_after: LayerNorm::new(h, eps, OpsMode::Fused, vb.pp("layernorm_after"))?,
            intermediate: linear(
                h,
                cfg.intermediate_size,
                true,
                vb.pp("intermediate").pp("dense"),
            )?,
            output: linear(cfg.intermediate_size, h, true, vb.pp("output").pp("dense"))?,
            lambda_1,
            lambda_2,
        })
    }

    /// `[B, N+1, h]` -> `[B, N+1, h]`.
    pub fn forward(
        &self,
        xs: &Tensor,
        grid: (usize, usize),
        shared: Option<&Tensor>,
    ) -> Result<Tensor> {
        let mut a = self
            .attention
            .forward(&self.layernorm_before.forward(xs)?, grid, shared)?;
        if let Some(l) = &self.lambda_1 {
            a = a.broadcast_mul(l)?;
        }
        let h = (a + xs)?;
        let mut m = self.output.forward(&crate::vmath::gelu_erf(
            &self
                .intermediate
                .forward(&self.layernorm_after.forward(&h)?)?,
        )?)?;
        if let Some(l) = &self.lambda_2 {
            m = m.broadcast_mul(l)?;
        }
        m + h
    }
}

/// The backbone: embeddings and encoder.
#[derive(Debug, Clone)]
pub struct Beit {
    cls_token: Tensor,
    patch_w: Tensor,
    patch_b: Tensor,
    position_embeddings: Option<Tensor>,
    shared_bias: Option<RelativePositionBias>,
    layers: Vec<BeitLayer>,
    out_indices: Vec<usize>,
    cfg: BeitConfig,
}

impl Beit {
    /// Loads `backbone.*`.
    pub fn new(cfg: &BeitConfig, vb: VarBuilder) -> Result<Self> {
        let (h, c, p) = (cfg.hidden_size, cfg.num_channels, cfg.patch_size);
        let e = vb.pp("embeddings");
        let cls_token = e.get((1, 1, h), "cls_token")?;
        let pe = e.pp("patch_embeddings").pp("projection");
        let w = pe.get((h, c, p, p), "weight")?;
        let patch_w = w.reshape((h, c * p * p))?.t()?.contiguous()?;
        let patch_b = pe.get(h, "bias")?;
        let win = cfg.window();
        let position_embeddings = if cfg.use_absolute_position_embeddings {
            Some(e.get((1, win * win + 1, h), "position_embeddings")?)
        } else {
            None
        };
        let enc = vb.pp("encoder");
        let shared_bias = if cfg.use_shared_relative_position_bias {
            Some(RelativePositionBias::new(
                (win, win),
                cfg.num_attention_heads,
                enc.pp("relative_position_bias"),
            )?)
        } else {
            None
        };
        let layers = (0..cfg.num_hidden_layers)
            .map(|i| BeitLayer::new(cfg, enc.pp("layer").pp(i)))
            .collect::<Result<Vec<_>>>()?;
        let out_indices = cfg
            .feature_indices()
            .map_err(|e| candle_core::Error::Msg(e.to_string()))?;
        Ok(Self {
            cls_token,
            patch_w,
            patch_b,
            position_embeddings,
            shared_bias,
            layers,
            out_indices,
            cfg: cfg.clone(),
        })
    }

    /// The patch size.
    #[must_use]
    pub fn patch_size(&self) -> usize {
        self.cfg.patch_size
    }

    /// `[B, C, H, W]` -> CLS + patch tokens `[B, N+1, h]` and the patch grid.
    pub fn embed(&self, pixel_values: &Tensor) -> Result<(Tensor, (usize, usize))> {
        let (b, c, hh, ww) = pixel_values.dims4()?;
        let p = self.cfg.patch_size;
        if c != self.cfg.num_channels || hh < p || ww < p {
            candle_core::bail!(
                "pixel_values: expected [B, {}, H >= {p}, W >= {p}], got [{b}, {c}, {hh}, {ww}]",
                self.cfg.num_channels
            );
        }
        let (gh, gw) = (hh / p, ww / p);
        let x = pixel_values
            .narrow(2, 0, gh * p)?
            .narrow(3, 0, gw * p)?
            .reshape((b, c, gh, p, gw, p))?
            .permute((0, 2, 4, 1, 3, 5))?
            .contiguous()?
            .reshape((b * gh * gw, c * p * p))?;
        let h = self.cfg.hidden_size;
        let mut x = x
            .matmul(&self.patch_w)?
            .broadcast_add(&self.patch_b)?
            .reshape((b, gh * gw, h))?;
        let mut cls = self.cls_token.clone();
        if let Some(pos) = &self.position_embeddings {
            let win = self.cfg.window();
            let grid = pos
                .narrow(1, 1, win * win)?
                .reshape((1, win, win, h))?
                .permute((0, 3, 1, 2))?
                .contiguous()?;
            let grid = interp::resize(&grid, gh, gw, Mode::Bicubic, false)?;
            let grid = grid.flatten_from(2)?.transpose(1, 2)?;
            x = x.broadcast_add(&grid)?;
            cls = cls.broadcast_add(&pos.narrow(1, 0, 1)?)?;
        }
        let cls = cls.broadcast_as((b, 1, h))?.contiguous()?;
        Ok((Tensor::cat(&[cls, x], 1)?, (gh, gw)))
    }

    /// The hidden states at `out_indices` (each `[B, N+1, h]`) and the patch grid.
    pub fn forward(&self, pixel_values: &Tensor) -> Result<(Vec<Tensor>, (usize, usize))> {
        let (mut xs, grid) = self.embed(pixel_values)?;
        let shared = match &self.shared_bias {
            Some(s) => Some(s.bias(grid.0, grid.1)?),
            None => None,
        };
        let last = self.out_indices.iter().copied().max().unwrap_or(0);
        let mut feats: Vec<Option<Tensor>> = vec![None; self.out_indices.len()];
        let mut keep = |i: usize, xs: &Tensor| {
            for (slot, &ix) in feats.iter_mut().zip(&self.out_indices) {
                if ix == i {
                    *slot = Some(xs.clone());
                }
            }
        };
        keep(0, &xs);
        for (i, layer) in self.layers.iter().enumerate().take(last) {
            xs = layer.forward(&xs, grid, shared.as_ref())?;
            keep(i + 1, &xs);
        }
        let feats = feats
            .into_iter()
            .map(|f| f.ok_or_else(|| candle_core::Error::Msg("backbone feature missing".into())))
            .collect::<Result<Vec<_>>>()?;
        Ok((feats, grid))
    }

    /// Runs layer `i` alone on `[B, N+1, h]` tokens of a `(wh, ww)` grid (for benchmarks).
    pub fn forward_layer(&self, i: usize, xs: &Tensor, grid: (usize, usize)) -> Result<Tensor> {
        match self.layers.get(i) {
            Some(l) => l.forward(xs, grid, None),
            None => candle_core::bail!("no backbone layer {i}"),
        }
    }
}
