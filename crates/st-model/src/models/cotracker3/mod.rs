//! CoTracker3, offline model ("CoTracker3: Simpler and Better Point Tracking by Pseudo-Labelling
//! Real Videos", Karaev et al. 2024, <https://arxiv.org/abs/2410.11831>; upstream
//! <https://github.com/facebookresearch/co-tracker>, `cotracker/models/core/cotracker/
//! cotracker3_offline.py` and `cotracker3_online.py`, `blocks.py`, `cotracker.py`).
//!
//! One window of T frames: the feature CNN (`fnet`, stride 4) gives L2-normalised features and a
//! 4-level average-pooled pyramid; for `iters` refinements, the 7x7 neighbourhood of every track
//! position is correlated with the 7x7 neighbourhood of its query (49x49 per level), embedded by
//! `corr_mlp`, concatenated with visibility and confidence logits and a sin/cos encoding of the
//! displacements to the neighbouring frames (divided by `model_resolution / stride`), the
//! `time_emb` buffer (linearly resampled to T) is added, and the `EfficientUpdateFormer` predicts
//! increments of positions, visibility and confidence. Tensor names are those of the upstream
//! `state_dict`, so the struct tree is the weight tree.

mod corr;
pub mod fnet;
pub mod updateformer;
pub mod weights;

use std::collections::HashMap;
use std::path::Path;

use candle_core::{DType, Device, Module, Result as CResult, Tensor};
use candle_nn::{Linear, VarBuilder};
use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};
use corr::Level;
pub use fnet::{resize_bilinear_align_corners, BasicEncoder};
pub use updateformer::EfficientUpdateFormer;
pub use weights::{convert_pth, formula_weights, load_weights, tensor_shapes};

/// Settings of `CoTrackerThreeOffline` (field names as its constructor arguments).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CoTrackerConfig {
    /// Length of the stored `time_emb` table (60 for the offline checkpoint).
    pub window_len: usize,
    /// Feature stride (4).
    pub stride: usize,
    /// Correlation radius (3: 7x7 neighbourhoods).
    pub corr_radius: usize,
    /// Pyramid levels (4).
    pub corr_levels: usize,
    /// Virtual tracks of the space attention (64).
    pub num_virtual_tracks: usize,
    /// `(height, width)` the model was trained at; scales the displacement encoding, and the
    /// predictor resizes videos to it.
    pub model_resolution: (usize, usize),
    /// Feature channels (128).
    pub latent_dim: usize,
    /// Transformer width (384).
    pub hidden_size: usize,
    /// Attention heads (8).
    pub num_heads: usize,
    /// Transformer MLP ratio (4).
    pub mlp_ratio: usize,
    /// Time-attention blocks (3).
    pub time_depth: usize,
    /// Space-attention blocks (3).
    pub space_depth: usize,
}

impl CoTrackerConfig {
    /// The released offline model (`scaled_offline.pth`): window 60, resolution 384x512.
    #[must_use]
    pub fn offline() -> Self {
        Self {
            window_len: 60,
            stride: 4,
            corr_radius: 3,
            corr_levels: 4,
            num_virtual_tracks: 64,
            model_resolution: (384, 512),
            latent_dim: 128,
            hidden_size: 384,
            num_heads: 8,
            mlp_ratio: 4,
            time_depth: 3,
            space_depth: 3,
        }
    }

    /// The parity fixture's model: as [`Self::offline`] with `model_resolution = (96, 128)`.
    #[must_use]
    pub fn fixture() -> Self {
        Self {
            model_resolution: (96, 128),
            ..Self::offline()
        }
    }

    /// Width of a transformer input token: vis, conf, corr embeddings, displacement encoding (1110).
    #[must_use]
    pub fn input_dim(&self) -> usize {
        2 + self.corr_levels * 256 + 84
    }
}

/// `corr_mlp`: `Mlp(49*49 -> 384 -> 256)` with exact (erf) GELU.
#[derive(Clone, Debug)]
struct CorrMlp {
    fc1: Linear,
    fc2: Linear,
}

impl CorrMlp {
    fn new(inp: usize, vb: &VarBuilder) -> CResult<Self> {
        Ok(Self {
            fc1: crate::lora::plain_linear(inp, 384, true, vb.pp("fc1"))?,
            fc2: crate::lora::plain_linear(384, 256, true, vb.pp("fc2"))?,
        })
    }

    fn forward(&self, x: &Tensor) -> CResult<Tensor> {
        self.fc2
            .forward(&crate::vmath::gelu_erf(&self.fc1.forward(x)?)?)
    }
}

/// Tracks of one window: `coords` [T, N, 2] pixels (x, y), `vis` and `conf` [T, N] probabilities.
#[derive(Clone, Debug)]
pub struct TrackOutput {
    /// Positions [T, N, 2] in pixels of the model input.
    pub coords: Tensor,
    /// Visibility probabilities [T, N].
    pub vis: Tensor,
    /// Confidence probabilities [T, N].
    pub conf: Tensor,
}

/// Intermediate tensors of one forward, laid out as the parity fixture stores them (batch dropped).
#[derive(Clone, Debug, Default)]
pub struct ForwardDebug {
    /// Raw `fnet` output of frame 0 [C, H/4, W/4] (before L2 normalisation).
    pub fnet_frame0: Option<Tensor>,
    /// Correlation embeddings of iteration 0 [T, N, 256 * levels].
    pub corr_embs_iter0: Option<Tensor>,
    /// Transformer input of iteration 0 [N, T, 1110] (time embedding added).
    pub updateformer_in_iter0: Option<Tensor>,
    /// Transformer output of every iteration [N, T, 4].
    pub updateformer_out: Vec<Tensor>,
    /// Positions after every iteration [T, N, 2] (pixels).
    pub coords_iters: Vec<Tensor>,
}

/// `CoTrackerThreeOffline` for one video (batch 1).
#[derive(Clone, Debug)]
pub struct CoTracker3 {
    cfg: CoTrackerConfig,
    fnet: BasicEncoder,
    corr_mlp: CorrMlp,
    updateformer: EfficientUpdateFormer,
    time_emb: Vec<f32>,
    device: Device,
}

impl CoTracker3 {
    /// Builds the model from weights named as the upstream `state_dict`.
    pub fn new(cfg: &CoTrackerConfig, vb: VarBuilder) -> CResult<Self> {
        let r = 2 * cfg.corr_radius + 1;
        let time_emb = vb
            .get((1, cfg.window_len, cfg.input_dim()), "time_emb")?
            .flatten_all()?
            .to_vec1::<f32>()?;
        Ok(Self {
            cfg: cfg.clone(),
            fnet: BasicEncoder::new(cfg.latent_dim, cfg.stride, vb.pp("fnet"))?,
            corr_mlp: CorrMlp::new(r * r * r * r, &vb.pp("corr_mlp"))?,
            updateformer: EfficientUpdateFormer::new(cfg, vb.pp("updateformer"))?,
            time_emb,
            device: vb.device().clone(),
        })
    }

    /// Builds the model from checked tensors (see [`weights::check_weights`]).
    pub fn from_tensors(
        cfg: &CoTrackerConfig,
        tensors: HashMap<String, Tensor>,
        dev: &Device,
    ) -> Result<Self> {
        let vb = VarBuilder::from_tensors(tensors, DType::F32, dev);
        Ok(Self::new(cfg, vb)?)
    }

    /// Loads a converted checkpoint (`stvla model convert-cotracker`); a missing or misshaped
    /// tensor is an error naming it.
    pub fn load(path: &Path, cfg: &CoTrackerConfig, dev: &Device) -> Result<Self> {
        let tensors = load_weights(path, cfg, dev)?;
        Self::from_tensors(cfg, tensors, dev)
    }

    /// The model settings.
    #[must_use]
    pub fn config(&self) -> &CoTrackerConfig {
        &self.cfg
    }

    /// `time_emb` resampled to `t` frames (`F.interpolate(mode="linear", align_corners=False)`),
    /// `[t][input_dim]` flattened.
    fn time_embed(&self, t: usize) -> Vec<f32> {
        let d = self.cfg.input_dim();
        let n = self.cfg.window_len;
        if t == n {
            return self.time_emb.clone();
        }
        let scale = n as f32 / t as f32;
        let mut out = vec![0f32; t * d];
        for (o, row) in out.chunks_mut(d).enumerate() {
            let src = (scale * (o as f32 + 0.5) - 0.5).max(0.0);
            let i0 = (src as usize).min(n - 1);
            let i1 = if i0 < n - 1 { i0 + 1 } else { i0 };
            let l1 = src - i0 as f32;
            let l0 = 1.0 - l1;
            let (a, b) = (
                &self.time_emb[i0 * d..(i0 + 1) * d],
                &self.time_emb[i1 * d..(i1 + 1) * d],
            );
            for k in 0..d {
                row[k] = l0 * a[k] + l1 * b[k];
            }
        }
        out
    }

    /// Tracks `queries` (`(t, x, y)`: frame index and pixel position) through `video`
    /// [T, 3, H, W] with values in 0..255, with `iters` refinements.
    pub fn forward(
        &self,
        video: &Tensor,
        queries: &[[f32; 3]],
        iters: usize,
    ) -> Result<TrackOutput> {
        self.run(video, queries, iters, None)
    }

    /// As [`Self::forward`], also returning the intermediate tensors of the parity fixture.
    pub fn forward_debug(
        &self,
        video: &Tensor,
        queries: &[[f32; 3]],
        iters: usize,
    ) -> Result<(TrackOutput, ForwardDebug)> {
        let mut dbg = ForwardDebug::default();
        let out = self.run(video, queries, iters, Some(&mut dbg))?;
        Ok((out, dbg))
    }

    /// Level 0 of the pyramid: L2-normalised features `[T][H/4][W/4][C]` of `video` (frame by
    /// frame, to bound memory).
    fn features(&self, video: &Tensor, mut dbg: Option<&mut ForwardDebug>) -> Result<Level> {
        let (t, c, h, w) = video.dims4()?;
        let mut level: Option<Level> = None;
        for i in 0..t {
            let data = video
                .get(i)?
                .to_dtype(DType::F32)?
                .permute((1, 2, 0))?
                .contiguous()?
                .flatten_all()?
                .to_vec1::<f32>()?
                .into_iter()
                .map(|v| 2.0 * (v / 255.0) - 1.0)
                .collect();
            let mut f = self.fnet.forward_hwc(&fnet::Fm { h, w, c, data })?;
            if i == 0 {
                if let Some(d) = dbg.as_deref_mut() {
                    let raw = Tensor::from_vec(f.data.clone(), (f.h, f.w, f.c), &self.device)?;
                    d.fnet_frame0 = Some(raw.permute((2, 0, 1))?.contiguous()?);
                }
            }
            for px in f.data.chunks_mut(f.c) {
                let ss: f32 = px.iter().map(|v| v * v).sum();
                let norm = ss.max(1e-12).sqrt();
                for v in px.iter_mut() {
                    *v /= norm;
                }
            }
            let lvl = level.get_or_insert_with(|| Level {
                t,
                h: f.h,
                w: f.w,
                c: f.c,
                data: Vec::with_capacity(t * f.h * f.w * f.c),
            });
            lvl.data.extend_from_slice(&f.data);
        }
        level.ok_or_else(|| ModelError::Input {
            name: "video".into(),
            message: "expected at least one frame".into(),
        })
    }

    fn run(
        &self,
        video: &Tensor,
        queries: &[[f32; 3]],
        iters: usize,
        mut dbg: Option<&mut ForwardDebug>,
    ) -> Result<TrackOutput> {
        let cfg = &self.cfg;
        let (t, c, h, w) = video.dims4()?;
        let input_err = |message: String| ModelError::Input {
            name: "video".into(),
            message,
        };
        if c != 3 || t == 0 || h % cfg.stride != 0 || w % cfg.stride != 0 {
            return Err(input_err(format!(
                "expected [T>=1, 3, H, W] with H and W multiples of {}, got {:?}",
                cfg.stride,
                video.dims()
            )));
        }
        if t > cfg.window_len {
            return Err(input_err(format!(
                "{t} frames is more than the model's window of {}",
                cfg.window_len
            )));
        }
        let n = queries.len();
        let dev = &self.device;
        let stride = cfg.stride as f32;
        let r = cfg.corr_radius;
        let d2 = (2 * r + 1) * (2 * r + 1);

        // Stage times as `debug` events (`RUST_LOG=st_model::models::cotracker3=debug`).
        let mut clock = std::time::Instant::now();
        let mut lap = |what: &str| {
            tracing::debug!(
                stage = what,
                seconds = clock.elapsed().as_secs_f64(),
                "cotracker3 stage"
            );
            clock = std::time::Instant::now();
        };
        // Feature pyramid.
        let mut levels = vec![self.features(video, dbg.as_deref_mut())?];
        lap("fnet");
        for _ in 1..cfg.corr_levels {
            let next = corr::avg_pool2(&levels[levels.len() - 1]);
            levels.push(next);
        }
        let lc = levels[0].c;

        // Query support features per level: [N, C, 49] (transposed for the correlation matmul).
        let mut support = Vec::with_capacity(levels.len());
        for (li, lvl) in levels.iter().enumerate() {
            let s = 0.5f32.powi(li as i32);
            let mut buf = vec![0f32; n * d2 * lc];
            for (qi, q) in queries.iter().enumerate() {
                let tq = (q[0].max(0.0) as usize).min(t - 1);
                lvl.sample_patch(
                    tq,
                    q[1] / stride * s,
                    q[2] / stride * s,
                    r,
                    &mut buf[qi * d2 * lc..(qi + 1) * d2 * lc],
                );
            }
            let st = Tensor::from_vec(buf, (n, d2, lc), dev)?
                .transpose(1, 2)?
                .contiguous()?;
            support.push(st);
        }

        // State: coords [n][t][2] in feature pixels, vis and conf logits [n][t].
        let mut coords = vec![0f32; n * t * 2];
        for (qi, q) in queries.iter().enumerate() {
            for ti in 0..t {
                coords[(qi * t + ti) * 2] = q[1] / stride;
                coords[(qi * t + ti) * 2 + 1] = q[2] / stride;
            }
        }
        let mut vis = vec![0f32; n * t];
        let mut conf = vec![0f32; n * t];
        let time_emb = Tensor::from_vec(self.time_embed(t), (1, t, cfg.input_dim()), dev)?;
        let scale = [
            cfg.model_resolution.1 as f32 / stride,
            cfg.model_resolution.0 as f32 / stride,
        ];
        let chunk = (2600 / t).max(1);

        for it in 0..iters {
            // Correlation embeddings [N*T, 256*levels], points in chunks.
            let mut parts = Vec::new();
            let mut n0 = 0;
            while n0 < n {
                let n1 = (n0 + chunk).min(n);
                let mut per_level = Vec::with_capacity(levels.len());
                for (li, lvl) in levels.iter().enumerate() {
                    let s = 0.5f32.powi(li as i32);
                    let scaled: Vec<f32> = coords.iter().map(|v| v * s).collect();
                    let samples = corr::sample_window(lvl, &scaled, n0, n1, r, dev)?;
                    let q = support[li].narrow(0, n0, n1 - n0)?;
                    let corr = samples.matmul(&q)?; // [cn, T*49, 49]
                    let corr = corr.reshape(((n1 - n0) * t, d2 * d2))?;
                    per_level.push(self.corr_mlp.forward(&corr)?);
                }
                parts.push(Tensor::cat(&per_level, 1)?);
                n0 = n1;
            }
            let corr_embs = Tensor::cat(&parts, 0)?.reshape((n, t, cfg.corr_levels * 256))?;
            lap("correlation");

            // Displacement encoding and the vis / conf logits.
            let mut extra = vec![0f32; n * t * 86];
            for qi in 0..n {
                for ti in 0..t {
                    let p = |k: usize| &coords[(qi * t + k) * 2..(qi * t + k) * 2 + 2];
                    let cur = p(ti);
                    let mut x4 = [0f32; 4];
                    if ti + 1 < t {
                        let nx = p(ti + 1);
                        x4[0] = (cur[0] - nx[0]) / scale[0];
                        x4[1] = (cur[1] - nx[1]) / scale[1];
                    }
                    if ti > 0 {
                        let pv = p(ti - 1);
                        x4[2] = (cur[0] - pv[0]) / scale[0];
                        x4[3] = (cur[1] - pv[1]) / scale[1];
                    }
                    let row = &mut extra[(qi * t + ti) * 86..(qi * t + ti + 1) * 86];
                    row[0] = vis[qi * t + ti];
                    row[1] = conf[qi * t + ti];
                    row[2..6].copy_from_slice(&x4);
                    for s in 0..10 {
                        let f = (1u32 << s) as f32;
                        for (k, v) in x4.iter().enumerate() {
                            let xb = v * f;
                            row[6 + s * 4 + k] = xb.sin();
                            row[6 + 40 + s * 4 + k] = (xb + 0.5 * std::f32::consts::PI).sin();
                        }
                    }
                }
            }
            let extra = Tensor::from_vec(extra, (n, t, 86), dev)?;
            let x = Tensor::cat(
                &[
                    extra.narrow(2, 0, 2)?,
                    corr_embs.clone(),
                    extra.narrow(2, 2, 84)?,
                ],
                2,
            )?
            .broadcast_add(&time_emb)?;
            if it == 0 {
                if let Some(d) = dbg.as_deref_mut() {
                    d.corr_embs_iter0 = Some(corr_embs.transpose(0, 1)?.contiguous()?);
                    d.updateformer_in_iter0 = Some(x.clone());
                }
            }
            lap("inputs");
            let delta = self.updateformer.forward(&x)?;
            lap("updateformer");
            let dv = delta.flatten_all()?.to_vec1::<f32>()?;
            for k in 0..n * t {
                coords[2 * k] += dv[4 * k];
                coords[2 * k + 1] += dv[4 * k + 1];
                vis[k] += dv[4 * k + 2];
                conf[k] += dv[4 * k + 3];
            }
            if let Some(d) = dbg.as_deref_mut() {
                d.updateformer_out.push(delta);
                d.coords_iters.push(self.coords_tensor(&coords, n, t)?);
            }
        }
        let sig = |v: &[f32]| -> CResult<Tensor> {
            let mut o = vec![0f32; n * t];
            for qi in 0..n {
                for ti in 0..t {
                    o[ti * n + qi] = 1.0 / (1.0 + (-v[qi * t + ti]).exp());
                }
            }
            Tensor::from_vec(o, (t, n), dev)
        };
        Ok(TrackOutput {
            coords: self.coords_tensor(&coords, n, t)?,
            vis: sig(&vis)?,
            conf: sig(&conf)?,
        })
    }

    /// [T, N, 2] pixel positions from feature-pixel `coords` `[n][t][2]`.
    fn coords_tensor(&self, coords: &[f32], n: usize, t: usize) -> CResult<Tensor> {
        let stride = self.cfg.stride as f32;
        let mut o = vec![0f32; n * t * 2];
        for qi in 0..n {
            for ti in 0..t {
                o[(ti * n + qi) * 2] = coords[(qi * t + ti) * 2] * stride;
                o[(ti * n + qi) * 2 + 1] = coords[(qi * t + ti) * 2 + 1] * stride;
            }
        }
        Tensor::from_vec(o, (t, n, 2), &self.device)
    }
}
