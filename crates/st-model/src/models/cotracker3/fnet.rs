//! The feature CNN of CoTracker3 (upstream `blocks.py`: `BasicEncoder`, `ResidualBlock`):
//! a stride-4 residual encoder with instance norms without affine parameters, whose four stages
//! are resized (bilinear, `align_corners=True`) to H/4 x W/4, concatenated and projected to
//! `latent_dim` channels.
//!
//! It runs channel-last on one image at a time: every convolution is an im2col matrix
//! [pixels, k*k*C_in] times the weight [k*k*C_in, C_out] (one large GEMM), which is several times
//! faster on the CPU than candle's tiled `conv2d`, and the output is already in the
//! [H, W, C] layout the correlation sampler reads.

use candle_core::{Device, Result, Tensor};
use candle_nn::VarBuilder;

/// A feature map of one image, channel-last: `data[(y * w + x) * c + k]`.
#[derive(Clone, Debug)]
pub(crate) struct Fm {
    /// Height.
    pub h: usize,
    /// Width.
    pub w: usize,
    /// Channels.
    pub c: usize,
    /// Values.
    pub data: Vec<f32>,
}

/// Runs `f(row_index, row)` over the rows (`row_len` values each) of `out` on two threads.
pub(crate) fn par_rows<F>(out: &mut [f32], row_len: usize, f: F)
where
    F: Fn(usize, &mut [f32]) + Sync,
{
    let rows = out.len() / row_len.max(1);
    if rows < 2 {
        for (i, r) in out.chunks_mut(row_len).enumerate() {
            f(i, r);
        }
        return;
    }
    let half = rows / 2;
    let (a, b) = out.split_at_mut(half * row_len);
    std::thread::scope(|s| {
        s.spawn(|| {
            for (i, r) in a.chunks_mut(row_len).enumerate() {
                f(i, r);
            }
        });
        for (i, r) in b.chunks_mut(row_len).enumerate() {
            f(half + i, r);
        }
    });
}

/// `nn.InstanceNorm2d` (no affine, biased variance, eps 1e-5) in place, then ReLU when `relu`.
fn instance_norm(x: &mut Fm, relu: bool) {
    let c = x.c;
    let p = x.h * x.w;
    let mut sum = vec![0f64; c];
    for px in x.data.chunks(c) {
        for (s, v) in sum.iter_mut().zip(px) {
            *s += f64::from(*v);
        }
    }
    let mean: Vec<f64> = sum.iter().map(|s| s / p as f64).collect();
    let mut var = vec![0f64; c];
    for px in x.data.chunks(c) {
        for ((s, v), m) in var.iter_mut().zip(px).zip(&mean) {
            let d = f64::from(*v) - m;
            *s += d * d;
        }
    }
    let mean32: Vec<f32> = mean.iter().map(|m| *m as f32).collect();
    let inv: Vec<f32> = var
        .iter()
        .map(|v| (1.0 / (v / p as f64 + 1e-5).sqrt()) as f32)
        .collect();
    for px in x.data.chunks_mut(c) {
        for ((v, m), s) in px.iter_mut().zip(&mean32).zip(&inv) {
            let y = (*v - m) * s;
            *v = if relu { y.max(0.0) } else { y };
        }
    }
}

/// A 2-D convolution with bias, as an im2col GEMM.
#[derive(Clone, Debug)]
struct Conv {
    /// Weight [k*k*C_in, C_out], rows ordered (ky, kx, c_in).
    w_t: Tensor,
    bias: Vec<f32>,
    k: usize,
    stride: usize,
    pad: usize,
    cin: usize,
    cout: usize,
}

impl Conv {
    fn new(
        vb: &VarBuilder,
        name: &str,
        (cin, cout): (usize, usize),
        k: usize,
        stride: usize,
        pad: usize,
    ) -> Result<Self> {
        let vb = vb.pp(name);
        let w = vb.get((cout, cin, k, k), "weight")?;
        let bias = vb.get(cout, "bias")?.to_vec1::<f32>()?;
        let w_t = w
            .permute((2, 3, 1, 0))?
            .contiguous()?
            .reshape((k * k * cin, cout))?;
        Ok(Self {
            w_t,
            bias,
            k,
            stride,
            pad,
            cin,
            cout,
        })
    }

    fn forward(&self, x: &Fm) -> Result<Fm> {
        let (k, s, pad, cin) = (self.k, self.stride, self.pad, self.cin);
        if x.c != cin {
            candle_core::bail!("conv: expected {cin} input channels, got {}", x.c);
        }
        let oh = (x.h + 2 * pad - k) / s + 1;
        let ow = (x.w + 2 * pad - k) / s + 1;
        let kk = k * k * cin;
        let p = oh * ow;
        let col = if k == 1 && s == 1 && pad == 0 {
            x.data.clone()
        } else {
            let mut col = vec![0f32; p * kk];
            par_rows(&mut col, kk, |i, row| {
                let (oy, ox) = (i / ow, i % ow);
                for ky in 0..k {
                    let iy = (oy * s + ky) as isize - pad as isize;
                    if iy < 0 || iy >= x.h as isize {
                        continue;
                    }
                    for kx in 0..k {
                        let ix = (ox * s + kx) as isize - pad as isize;
                        if ix < 0 || ix >= x.w as isize {
                            continue;
                        }
                        let src = (iy as usize * x.w + ix as usize) * cin;
                        let dst = (ky * k + kx) * cin;
                        row[dst..dst + cin].copy_from_slice(&x.data[src..src + cin]);
                    }
                }
            });
            col
        };
        let out = Tensor::from_vec(col, (p, kk), &Device::Cpu)?.matmul(&self.w_t)?;
        let mut data = out.flatten_all()?.to_vec1::<f32>()?;
        for px in data.chunks_mut(self.cout) {
            for (v, b) in px.iter_mut().zip(&self.bias) {
                *v += b;
            }
        }
        Ok(Fm {
            h: oh,
            w: ow,
            c: self.cout,
            data,
        })
    }
}

/// The 1-D interpolation matrix [out, inp] of bilinear resizing with `align_corners=True`.
fn interp_matrix_align_corners(inp: usize, out: usize) -> Vec<f32> {
    let mut m = vec![0f32; out * inp];
    for (o, (i0, i1, l1)) in taps_align_corners(inp, out).into_iter().enumerate() {
        m[o * inp + i0] += 1.0 - l1;
        m[o * inp + i1] += l1;
    }
    m
}

/// Source taps `(i0, i1, lambda1)` of each output index, `align_corners=True`.
fn taps_align_corners(inp: usize, out: usize) -> Vec<(usize, usize, f32)> {
    let scale = if out > 1 {
        (inp as f32 - 1.0) / (out as f32 - 1.0)
    } else {
        0.0
    };
    (0..out)
        .map(|o| {
            let src = scale * o as f32;
            let i0 = (src.floor() as usize).min(inp - 1);
            let i1 = (i0 + 1).min(inp - 1);
            (i0, i1, src - i0 as f32)
        })
        .collect()
}

/// Bilinear resize with `align_corners=True` of [B, C, H, W] to [B, C, oh, ow], as
/// `F.interpolate(x, (oh, ow), mode="bilinear", align_corners=True)`.
pub fn resize_bilinear_align_corners(x: &Tensor, oh: usize, ow: usize) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    if (h, w) == (oh, ow) {
        return Ok(x.clone());
    }
    let dev = x.device();
    let rx = Tensor::from_vec(interp_matrix_align_corners(w, ow), (ow, w), dev)?;
    let ry = Tensor::from_vec(interp_matrix_align_corners(h, oh), (oh, h), dev)?;
    let xs = x.contiguous()?.reshape((b * c * h, w))?.matmul(&rx.t()?)?;
    let xs = xs.reshape((b * c, h, ow))?;
    let ys = ry.broadcast_left(b * c)?.matmul(&xs)?;
    ys.reshape((b, c, oh, ow))
}

/// Resizes `x` to `oh x ow` (bilinear, `align_corners=True`) into channels
/// `c0..c0 + x.c` of `out` (`[oh][ow][out_c]`).
fn resize_into(x: &Fm, oh: usize, ow: usize, out: &mut [f32], out_c: usize, c0: usize) {
    let ty = taps_align_corners(x.h, oh);
    let tx = taps_align_corners(x.w, ow);
    let c = x.c;
    par_rows(out, out_c, |i, row| {
        let (y0, y1, ly) = ty[i / ow];
        let (x0, x1, lx) = tx[i % ow];
        let at = |yy: usize, xx: usize| &x.data[(yy * x.w + xx) * c..(yy * x.w + xx + 1) * c];
        let (a, b, cc, d) = (at(y0, x0), at(y0, x1), at(y1, x0), at(y1, x1));
        let dst = &mut row[c0..c0 + c];
        for k in 0..c {
            dst[k] = (1.0 - ly) * ((1.0 - lx) * a[k] + lx * b[k])
                + ly * ((1.0 - lx) * cc[k] + lx * d[k]);
        }
    });
}

/// `ResidualBlock` with instance norms (`fnet.layerK.{0,1}`).
#[derive(Clone, Debug)]
struct ResidualBlock {
    conv1: Conv,
    conv2: Conv,
    downsample: Option<Conv>,
}

impl ResidualBlock {
    fn new(cin: usize, cout: usize, stride: usize, vb: &VarBuilder) -> Result<Self> {
        let conv1 = Conv::new(vb, "conv1", (cin, cout), 3, stride, 1)?;
        let conv2 = Conv::new(vb, "conv2", (cout, cout), 3, 1, 1)?;
        let downsample = if stride == 1 {
            None
        } else {
            Some(Conv::new(vb, "downsample.0", (cin, cout), 1, stride, 0)?)
        };
        Ok(Self {
            conv1,
            conv2,
            downsample,
        })
    }

    fn forward(&self, x: &Fm) -> Result<Fm> {
        let mut y = self.conv1.forward(x)?;
        instance_norm(&mut y, true);
        let mut y = self.conv2.forward(&y)?;
        instance_norm(&mut y, true);
        let skip = match &self.downsample {
            Some(d) => {
                let mut s = d.forward(x)?;
                instance_norm(&mut s, false);
                s
            }
            None => x.clone(),
        };
        for (v, s) in y.data.iter_mut().zip(&skip.data) {
            *v = (*v + s).max(0.0);
        }
        Ok(y)
    }
}

/// `BasicEncoder(input_dim=3, output_dim=latent_dim, stride=4)` (`fnet`).
#[derive(Clone, Debug)]
pub struct BasicEncoder {
    conv1: Conv,
    layers: Vec<[ResidualBlock; 2]>,
    conv2: Conv,
    conv3: Conv,
    stride: usize,
}

impl BasicEncoder {
    /// Builds the encoder for `latent_dim` output channels at `stride` (upstream: 128, 4).
    pub fn new(latent_dim: usize, stride: usize, vb: VarBuilder) -> Result<Self> {
        let half = latent_dim / 2;
        let conv1 = Conv::new(&vb, "conv1", (3, half), 7, 2, 3)?;
        let dims = [
            (half, 1),
            (latent_dim / 4 * 3, 2),
            (latent_dim, 2),
            (latent_dim, 2),
        ];
        let mut layers = Vec::with_capacity(4);
        let mut cin = half;
        for (k, (dim, s)) in dims.iter().enumerate() {
            let lvb = vb.pp(format!("layer{}", k + 1));
            let b0 = ResidualBlock::new(cin, *dim, *s, &lvb.pp("0"))?;
            let b1 = ResidualBlock::new(*dim, *dim, 1, &lvb.pp("1"))?;
            layers.push([b0, b1]);
            cin = *dim;
        }
        let cat = half + latent_dim / 4 * 3 + 2 * latent_dim;
        let conv2 = Conv::new(&vb, "conv2", (cat, latent_dim * 2), 3, 1, 1)?;
        let conv3 = Conv::new(&vb, "conv3", (latent_dim * 2, latent_dim), 1, 1, 0)?;
        Ok(Self {
            conv1,
            layers,
            conv2,
            conv3,
            stride,
        })
    }

    /// Features `[H/stride][W/stride][latent_dim]` of one image given channel-last in [-1, 1].
    pub(crate) fn forward_hwc(&self, x: &Fm) -> Result<Fm> {
        let (oh, ow) = (x.h / self.stride, x.w / self.stride);
        let mut x = self.conv1.forward(x)?;
        instance_norm(&mut x, true);
        let cat_c = self.conv2.cin;
        let mut cat = vec![0f32; oh * ow * cat_c];
        let mut c0 = 0;
        for [b0, b1] in &self.layers {
            x = b1.forward(&b0.forward(&x)?)?;
            resize_into(&x, oh, ow, &mut cat, cat_c, c0);
            c0 += x.c;
        }
        let cat = Fm {
            h: oh,
            w: ow,
            c: cat_c,
            data: cat,
        };
        let mut y = self.conv2.forward(&cat)?;
        instance_norm(&mut y, true);
        self.conv3.forward(&y)
    }

    /// Features [B, latent_dim, H/stride, W/stride] of images [B, 3, H, W] scaled to [-1, 1].
    pub fn forward(&self, x: &Tensor) -> Result<Tensor> {
        let (b, c, h, w) = x.dims4()?;
        let mut outs = Vec::with_capacity(b);
        for i in 0..b {
            let data = x
                .get(i)?
                .permute((1, 2, 0))?
                .contiguous()?
                .flatten_all()?
                .to_vec1::<f32>()?;
            let f = self.forward_hwc(&Fm { h, w, c, data })?;
            let t = Tensor::from_vec(f.data, (f.h, f.w, f.c), x.device())?;
            outs.push(t.permute((2, 0, 1))?.contiguous()?);
        }
        Tensor::stack(&outs, 0)
    }
}
