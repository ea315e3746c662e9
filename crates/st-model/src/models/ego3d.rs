//! The Ego3D position encoder of SpatialVLA ("SpatialVLA: Exploring Spatial Representations for
//! Visual-Language-Action Model", Qu et al. 2025, <https://arxiv.org/abs/2501.15830>; upstream
//! `model/modeling_spatialvla.py`: `backproject_patch` and `Ego3DPositionEmbeddingMLP`).
//!
//! Depth [B, H, W] in metres is area-averaged to (reso*hp) x (reso*wp) sub-patches, each centre
//! back-projected with the intrinsics scaled to the model input, grouped per SigLIP patch as
//! 12 values (2x2 sub-points in (sub_y, sub_x) order, xyz each), normalised `(p - (0,0,2)) / 2`,
//! encoded as `[v, sin(v 2^k), cos(v 2^k)]` per value and passed through
//! `Linear -> LayerNorm -> ReLU -> Linear` (`position_embedding_head.{0,1,3}`).
//! ST-VLA feeds the traced depth map in place of the raw one.

use candle_core::{DType, Module, Result, Tensor};
use candle_nn::VarBuilder;

use crate::lora::{self, Linear};
use crate::models::siglip::{LayerNorm, LinearVisitor};
use crate::ops::OpsMode;

/// Back-projects `depth` [B, H, W] (metres) with intrinsics `k` [B, 3, 3] into the per-patch
/// point groups [B, hp*wp, 3*reso^2] that the encoder reads.
pub fn backproject_patch(depth: &Tensor, k: &Tensor, patch: usize, reso: usize) -> Result<Tensor> {
    let (b, h, w) = depth.dims3()?;
    let (kb, k1, k2) = k.dims3()?;
    if kb != b || k1 != 3 || k2 != 3 {
        candle_core::bail!("intrinsics: expected [{b}, 3, 3], got [{kb}, {k1}, {k2}]");
    }
    if patch == 0 || reso == 0 || h % patch != 0 || w % patch != 0 {
        candle_core::bail!("depth: [{h}, {w}] is not a multiple of the patch size {patch}");
    }
    let (hp, wp) = (h / patch, w / patch);
    let (sh, sw) = (hp * reso, wp * reso);
    if h % sh != 0 || w % sw != 0 {
        candle_core::bail!("depth: [{h}, {w}] is not a multiple of the sub-patch grid {sh}x{sw}");
    }
    let (bh, bw) = (h / sh, w / sw);
    let kk = k.to_dtype(DType::F32)?.to_vec3::<f32>()?;
    if !depth.device().is_cpu() {
        return backproject_tensor(depth, &kk, (hp, wp), reso, (bh, bw));
    }
    let d = depth.to_dtype(DType::F32)?.to_vec3::<f32>()?;
    let per_patch = 3 * reso * reso;
    let mut out = vec![0f32; b * hp * wp * per_patch];
    for (bi, (img, kmat)) in d.iter().zip(kk.iter()).enumerate() {
        let inv = invert3(kmat);
        // Area interpolation to an integer factor = block means.
        let mut pooled = vec![0f32; sh * sw];
        for (sy, row) in pooled.chunks_mut(sw).enumerate() {
            for (sx, cell) in row.iter_mut().enumerate() {
                let mut acc = 0f32;
                for line in &img[sy * bh..(sy + 1) * bh] {
                    acc += line[sx * bw..(sx + 1) * bw].iter().sum::<f32>();
                }
                *cell = acc / (bh * bw) as f32;
            }
        }
        for py in 0..hp {
            for px in 0..wp {
                let base = ((bi * hp + py) * wp + px) * per_patch;
                for suby in 0..reso {
                    for subx in 0..reso {
                        let (sy, sx) = (py * reso + suby, px * reso + subx);
                        let u = (sx as f32 + 0.5) * bw as f32;
                        let v = (sy as f32 + 0.5) * bh as f32;
                        let z = pooled[sy * sw + sx];
                        let o = base + (suby * reso + subx) * 3;
                        for (c, inv_row) in inv.iter().enumerate() {
                            out[o + c] = (inv_row[0] * u + inv_row[1] * v + inv_row[2]) * z;
                        }
                    }
                }
            }
        }
    }
    Tensor::from_vec(out, (b, hp * wp, per_patch), depth.device())
}

/// [`backproject_patch`] in tensor ops on the depth's device: block means by average pooling,
/// the sub-patch centres through `K^-1` (inverted on the host from `kk`), regrouped per patch.
fn backproject_tensor(
    depth: &Tensor,
    kk: &[Vec<Vec<f32>>],
    (hp, wp): (usize, usize),
    reso: usize,
    (bh, bw): (usize, usize),
) -> Result<Tensor> {
    let dev = depth.device();
    let b = kk.len();
    let (sh, sw) = (hp * reso, wp * reso);
    let z = depth
        .to_dtype(DType::F32)?
        .unsqueeze(1)?
        .avg_pool2d((bh, bw))?
        .reshape((b, sh * sw, 1))?;
    #[allow(clippy::cast_precision_loss)]
    let pix: Vec<f32> = (0..sh * sw)
        .flat_map(|i| {
            let (sy, sx) = (i / sw, i % sw);
            [
                (sx as f32 + 0.5) * bw as f32,
                (sy as f32 + 0.5) * bh as f32,
                1.0,
            ]
        })
        .collect();
    let pix = Tensor::from_vec(pix, (sh * sw, 3), dev)?;
    let inv_t: Vec<f32> = kk
        .iter()
        .flat_map(|m| {
            let inv = invert3(m);
            (0..9).map(move |i| inv[i % 3][i / 3])
        })
        .collect();
    let inv_t = Tensor::from_vec(inv_t, (b, 3, 3), dev)?;
    let xyz = pix.broadcast_left(b)?.matmul(&inv_t)?.broadcast_mul(&z)?;
    xyz.reshape((b, hp, reso, wp, reso, 3))?
        .permute((0, 1, 3, 2, 4, 5))?
        .reshape((b, hp * wp, 3 * reso * reso))
}

fn invert3(m: &[Vec<f32>]) -> [[f32; 3]; 3] {
    let g = |r: usize, c: usize| f64::from(m[r][c]);
    let det = g(0, 0) * (g(1, 1) * g(2, 2) - g(1, 2) * g(2, 1))
        - g(0, 1) * (g(1, 0) * g(2, 2) - g(1, 2) * g(2, 0))
        + g(0, 2) * (g(1, 0) * g(2, 1) - g(1, 1) * g(2, 0));
    let mut inv = [[0f32; 3]; 3];
    for (r, row) in inv.iter_mut().enumerate() {
        for (c, cell) in row.iter_mut().enumerate() {
            // Cofactor of (c, r) for the adjugate.
            let (r0, r1) = ((c + 1) % 3, (c + 2) % 3);
            let (c0, c1) = ((r + 1) % 3, (r + 2) % 3);
            let cof = g(r0, c0) * g(r1, c1) - g(r0, c1) * g(r1, c0);
            *cell = (cof / det) as f32;
        }
    }
    inv
}

/// Checks intrinsics are invertible pinhole matrices (fx, fy non-zero).
pub fn check_intrinsics(k: &Tensor) -> Result<()> {
    for m in k.to_dtype(DType::F32)?.to_vec3::<f32>()? {
        if m[0][0] == 0.0 || m[1][1] == 0.0 || m[2][2] == 0.0 {
            candle_core::bail!("intrinsics: fx, fy and K[2][2] must be non-zero, got {m:?}");
        }
    }
    Ok(())
}

/// `position_embedding_3d`: the frequency encoding and its MLP.
#[derive(Debug, Clone)]
pub struct Ego3dPositionEmbedding {
    lin0: Linear,
    norm1: LayerNorm,
    lin3: Linear,
    n_freqs: usize,
    in_channels: usize,
}

impl Ego3dPositionEmbedding {
    /// Loads `position_embedding_head.{0,1,3}` for `in_channels` (= 3 reso^2) inputs and output
    /// width `dim` (the SigLIP width).
    pub fn new(
        in_channels: usize,
        n_freqs: usize,
        dim: usize,
        mode: OpsMode,
        vb: VarBuilder,
    ) -> Result<Self> {
        let vh = vb.pp("position_embedding_head");
        let feats = in_channels * (2 * n_freqs + 1);
        Ok(Self {
            lin0: lora::linear(feats, dim, vh.pp(0))?,
            norm1: LayerNorm::new(dim, 1e-5, mode, vh.pp(1))?,
            lin3: lora::linear(dim, dim, vh.pp(3))?,
            n_freqs,
            in_channels,
        })
    }

    /// Visits `position_embedding_head.0` and `.3` with their full names below `prefix`.
    pub fn for_each_linear(&mut self, prefix: &str, f: &mut LinearVisitor<'_>) -> Result<()> {
        f(
            &format!("{prefix}.position_embedding_head.0"),
            &mut self.lin0,
        )?;
        f(
            &format!("{prefix}.position_embedding_head.3"),
            &mut self.lin3,
        )
    }

    /// The sin/cos encoding [B, N, C] -> [B, N, C (2 n_freqs + 1)].
    pub fn frequency_encoding(&self, xyz: &Tensor) -> Result<Tensor> {
        let (b, n, c) = xyz.dims3()?;
        if c != self.in_channels {
            candle_core::bail!(
                "ego3d xyz: expected {} values per patch, got {c}",
                self.in_channels
            );
        }
        let mean: Vec<f32> = (0..c).map(|i| if i % 3 == 2 { 2.0 } else { 0.0 }).collect();
        let mean = Tensor::from_vec(mean, c, xyz.device())?.to_dtype(xyz.dtype())?;
        let xn = (xyz.broadcast_sub(&mean)? / 2.0)?;
        let freqs: Vec<f32> = (0..self.n_freqs).map(|k| (1u32 << k) as f32).collect();
        let freqs = Tensor::from_vec(freqs, self.n_freqs, xyz.device())?.to_dtype(xyz.dtype())?;
        let xf = xn.unsqueeze(3)?.broadcast_mul(&freqs)?;
        let enc = Tensor::cat(&[&xn.unsqueeze(3)?, &xf.sin()?, &xf.cos()?], 3)?;
        enc.reshape((b, n, ()))
    }

    /// Point groups [B, N, C] -> embeddings [B, N, dim].
    pub fn forward(&self, xyz: &Tensor) -> Result<Tensor> {
        let enc = self.frequency_encoding(xyz)?;
        let h = self.norm1.forward(&self.lin0.forward(&enc)?)?.relu()?;
        self.lin3.forward(&h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn the_device_path_matches_the_host_loop() {
        let d = Device::Cpu;
        let depth = (Tensor::rand(0.2f32, 3.0, (2, 32, 48), &d).unwrap())
            .contiguous()
            .unwrap();
        let k = Tensor::new(
            &[
                [[30.0f32, 0.5, 21.0], [0.0, 31.0, 14.0], [0.0, 0.0, 1.0]],
                [[25.0, 0.0, 20.0], [0.0, 24.0, 13.0], [0.0, 0.0, 1.0]],
            ],
            &d,
        )
        .unwrap();
        let host = backproject_patch(&depth, &k, 8, 2).unwrap();
        let kk = k.to_vec3::<f32>().unwrap();
        let dev = backproject_tensor(&depth, &kk, (4, 6), 2, (4, 4)).unwrap();
        assert_eq!(host.dims(), dev.dims());
        let diff = crate::ops::max_abs_diff(&host, &dev).unwrap();
        assert!(diff < 1e-5, "{diff}");
    }
}
