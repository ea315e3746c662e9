//! Small building blocks of ZoeDepth: 2-D convolutions (1x1 as a matmul), the stride = kernel
//! transposed convolution of the reassemble stage, BatchNorm (inference), softplus, and the
//! bilinear resizes the heads use.

use candle_core::{DType, Result, Tensor};
use candle_nn::VarBuilder;

use crate::interp::{self, Mode};

/// `nn.Conv2d` (dilation 1, groups 1); 1x1 stride-1 kernels run as a matmul.
#[derive(Debug, Clone)]
pub struct Conv2d {
    weight: Tensor,
    bias: Option<Tensor>,
    kernel: usize,
    stride: usize,
    padding: usize,
}

impl Conv2d {
    /// Loads `weight` [out, in, k, k] and, with `bias`, `bias` [out].
    pub fn new(
        cin: usize,
        cout: usize,
        kernel: usize,
        stride: usize,
        padding: usize,
        bias: bool,
        vb: VarBuilder,
    ) -> Result<Self> {
        let weight = vb.get((cout, cin, kernel, kernel), "weight")?;
        let bias = if bias {
            Some(vb.get(cout, "bias")?)
        } else {
            None
        };
        Ok(Self {
            weight,
            bias,
            kernel,
            stride,
            padding,
        })
    }

    /// A 1x1 convolution with bias.
    pub fn pointwise(cin: usize, cout: usize, vb: VarBuilder) -> Result<Self> {
        Self::new(cin, cout, 1, 1, 0, true, vb)
    }

    /// A 3x3 convolution, stride 1, padding 1.
    pub fn same3(cin: usize, cout: usize, bias: bool, vb: VarBuilder) -> Result<Self> {
        Self::new(cin, cout, 3, 1, 1, bias, vb)
    }

    /// `[B, in, H, W]` -> `[B, out, H', W']`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let cout = self.weight.dim(0)?;
        let y = if self.kernel == 1 && self.stride == 1 && self.padding == 0 {
            let (b, c, h, w) = x.dims4()?;
            let wm = self.weight.reshape((cout, c))?;
            let xs = x.reshape((b, c, h * w))?;
            let ys = (0..b)
                .map(|i| wm.matmul(&xs.get(i)?.contiguous()?))
                .collect::<Result<Vec<_>>>()?;
            Tensor::stack(&ys, 0)?.reshape((b, cout, h, w))?
        } else if self.kernel == 3 && self.stride == 1 && self.padding == 1 {
            conv3x3_same(x, &self.weight)?
        } else {
            x.contiguous()?
                .conv2d(&self.weight, self.padding, self.stride, 1, 1)?
        };
        match &self.bias {
            Some(bias) => y.broadcast_add(&bias.reshape((1, cout, 1, 1))?),
            None => Ok(y),
        }
    }
}

/// A 3x3 convolution with stride 1 and padding 1 (`weight` [out, in, 3, 3]) as matmuls:
/// `W [out, in * 9] @ col [in * 9, pixels]`, the `im2col` rows built from whole shifted input
/// rows (plain copies), over bands of rows so that `col` stays under 32 MB. candle's CPU
/// `conv2d` gathers every patch value with its own bounds checks (~65 % of ZoeDepth's neck and
/// heads). Other dtypes and devices take candle's `conv2d`.
fn conv3x3_same(x: &Tensor, weight: &Tensor) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    let cout = weight.dim(0)?;
    if x.dtype() != DType::F32 || !x.device().is_cpu() || weight.dims4()? != (cout, c, 3, 3) {
        return x.contiguous()?.conv2d(weight, 1, 1, 1, 1);
    }
    let wm = weight.reshape((cout, c * 9))?.contiguous()?;
    let data = x.contiguous()?.flatten_all()?.to_vec1::<f32>()?;
    let hw = h * w;
    let band = (32 * 1024 * 1024 / (4 * c * 9 * w).max(1)).clamp(1, h);
    let mut out = vec![0f32; b * cout * hw];
    for (img, dst) in data
        .chunks_exact(c * hw)
        .zip(out.chunks_exact_mut(cout * hw))
    {
        for y0 in (0..h).step_by(band) {
            let rows = band.min(h - y0);
            let n = rows * w;
            let mut col = vec![0f32; c * 9 * n];
            for (k, col_row) in col.chunks_exact_mut(n).enumerate() {
                let (ci, kh, kw) = (k / 9, (k % 9) / 3, k % 3);
                let plane = &img[ci * hw..(ci + 1) * hw];
                for (r, d) in col_row.chunks_exact_mut(w).enumerate() {
                    // Source row y0 + r + kh - 1; outside the image it stays zero.
                    let Some(sy) = (y0 + r + kh).checked_sub(1).filter(|&sy| sy < h) else {
                        continue;
                    };
                    let src = &plane[sy * w..(sy + 1) * w];
                    match kw {
                        0 => d[1..].copy_from_slice(&src[..w - 1]),
                        1 => d.copy_from_slice(src),
                        _ => d[..w - 1].copy_from_slice(&src[1..]),
                    }
                }
            }
            let col = Tensor::from_vec(col, (c * 9, n), x.device())?;
            let y = wm.matmul(&col)?.flatten_all()?.to_vec1::<f32>()?;
            for (co, yrow) in y.chunks_exact(n).enumerate() {
                dst[co * hw + y0 * w..co * hw + y0 * w + n].copy_from_slice(yrow);
            }
        }
    }
    Tensor::from_vec(out, (b, cout, h, w), x.device())
}

/// `nn.ConvTranspose2d` with kernel = stride and no padding: every input pixel becomes one
/// non-overlapping `f x f` block, so it is one matmul and a reshuffle.
#[derive(Debug, Clone)]
pub struct ConvTransposeBlock {
    /// [out * f * f, in].
    weight: Tensor,
    bias: Tensor,
    factor: usize,
    cout: usize,
}

impl ConvTransposeBlock {
    /// Loads `weight` [in, out, f, f] and `bias` [out].
    pub fn new(cin: usize, cout: usize, factor: usize, vb: VarBuilder) -> Result<Self> {
        let w = vb.get((cin, cout, factor, factor), "weight")?;
        let weight = w
            .reshape((cin, cout * factor * factor))?
            .t()?
            .contiguous()?;
        Ok(Self {
            weight,
            bias: vb.get(cout, "bias")?,
            factor,
            cout,
        })
    }

    /// `[B, in, H, W]` -> `[B, out, H f, W f]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let f = self.factor;
        let xs = x.reshape((b, c, h * w))?;
        let ys = (0..b)
            .map(|i| {
                self.weight
                    .matmul(&xs.get(i)?.contiguous()?)?
                    .reshape((self.cout, f, f, h, w))?
                    .permute((0, 3, 1, 4, 2))?
                    .reshape((self.cout, h * f, w * f))
            })
            .collect::<Result<Vec<_>>>()?;
        Tensor::stack(&ys, 0)?.broadcast_add(&self.bias.reshape((1, self.cout, 1, 1))?)
    }
}

/// `nn.BatchNorm2d` in eval mode.
#[derive(Debug, Clone)]
pub struct BatchNorm {
    scale: Tensor,
    shift: Tensor,
}

impl BatchNorm {
    /// Loads `weight`, `bias`, `running_mean`, `running_var` of width `c`.
    pub fn new(c: usize, eps: f64, vb: VarBuilder) -> Result<Self> {
        let w = vb.get(c, "weight")?;
        let b = vb.get(c, "bias")?;
        let mean = vb.get(c, "running_mean")?;
        let var = vb.get(c, "running_var")?;
        let scale = w.div(&(var + eps)?.sqrt()?)?;
        let shift = (b - mean.mul(&scale)?)?;
        Ok(Self {
            scale: scale.reshape((1, c, 1, 1))?,
            shift: shift.reshape((1, c, 1, 1))?,
        })
    }

    /// Normalises `[B, C, H, W]`.
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        x.broadcast_mul(&self.scale)?.broadcast_add(&self.shift)
    }
}

/// `F.softplus` (beta 1, threshold 20).
pub fn softplus(x: &Tensor) -> Result<Tensor> {
    let sp = (x.exp()? + 1.0)?.log()?;
    x.gt(20.0)?.where_cond(x, &sp)
}

/// Bilinear resize with `align_corners=True` to `(h, w)`.
pub fn resize_ac(x: &Tensor, h: usize, w: usize) -> Result<Tensor> {
    interp::resize(x, h, w, Mode::Bilinear, true)
}

/// Bilinear resize with `align_corners=True` to the spatial size of `like`.
pub fn resize_like(x: &Tensor, like: &Tensor) -> Result<Tensor> {
    let (_, _, h, w) = like.dims4()?;
    resize_ac(x, h, w)
}

/// Bilinear upsampling by 2 with `align_corners=True`.
pub fn upsample2(x: &Tensor) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    resize_ac(x, 2 * h, 2 * w)
}

/// A `Linear` loaded from `vb` (`weight` [out, in], optional `bias`).
pub(crate) use crate::lora::plain_linear as linear;

/// Multi-head scaled dot-product attention of `[B, N, H*d]` projections, plus an optional
/// additive bias broadcast to `[B, H, N, N]`.
pub fn attention(
    q: &Tensor,
    k: &Tensor,
    v: &Tensor,
    heads: usize,
    bias: Option<&Tensor>,
) -> Result<Tensor> {
    let (b, n, hd) = q.dims3()?;
    let d = hd / heads;
    let split = |t: &Tensor| -> Result<Tensor> {
        t.reshape((b, n, heads, d))?.transpose(1, 2)?.contiguous()
    };
    let (q, k, v) = (split(q)?, split(k)?, split(v)?);
    #[allow(clippy::cast_precision_loss)]
    let scale = 1.0 / (d as f64).sqrt();
    let mut att = (q.matmul(&k.t()?)? * scale)?;
    if let Some(bias) = bias {
        att = att.broadcast_add(bias)?;
    }
    let att = candle_nn::ops::softmax_last_dim(&att)?;
    att.matmul(&v)?.transpose(1, 2)?.reshape((b, n, hd))
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used)]
    use super::*;
    use candle_core::Device;

    #[test]
    fn conv3x3_matches_candles_conv2d() {
        let d = Device::Cpu;
        for (b, c, cout, h, w) in [(1, 3, 4, 5, 7), (2, 8, 5, 9, 1), (1, 16, 8, 12, 10)] {
            let x = Tensor::randn(0f32, 1.0, (b, c, h, w), &d).unwrap();
            let k = Tensor::randn(0f32, 1.0, (cout, c, 3, 3), &d).unwrap();
            let ours = conv3x3_same(&x, &k).unwrap();
            let theirs = x.conv2d(&k, 1, 1, 1, 1).unwrap();
            assert_eq!(ours.dims(), theirs.dims());
            let err = crate::ops::max_abs_diff(&ours, &theirs).unwrap();
            assert!(err < 1e-4, "{b}x{c}x{h}x{w} -> {cout}: {err}");
        }
    }
}
