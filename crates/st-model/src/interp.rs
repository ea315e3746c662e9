//! Image resizing and padding as PyTorch computes them: `F.interpolate` in `bilinear` and
//! `bicubic` modes (with and without `align_corners`; bicubic uses A = -0.75 and clamps the
//! taps at the border) and `F.pad(mode="reflect")`, on `[B, C, H, W]` tensors.
//!
//! The source coordinates and weights are computed in f32 exactly as PyTorch's CPU kernels do;
//! on the CPU the resize runs separably (rows, then columns) over the taps; on other devices it
//! is two matrix products with the dense interpolation matrices, on the device.

use candle_core::{DType, Result, Tensor};

/// The interpolation kernel.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Two taps per axis (`mode="bilinear"`).
    Bilinear,
    /// Four taps per axis, cubic convolution with A = -0.75 (`mode="bicubic"`).
    Bicubic,
}

/// The taps of one output index: up to four (source index, weight) pairs.
#[derive(Debug, Clone, Copy)]
struct Taps {
    idx: [usize; 4],
    w: [f32; 4],
    n: usize,
}

fn cubic1(x: f32, a: f32) -> f32 {
    ((a + 2.0) * x - (a + 3.0)) * x * x + 1.0
}

fn cubic2(x: f32, a: f32) -> f32 {
    ((a * x - 5.0 * a) * x + 8.0 * a) * x - 4.0 * a
}

#[allow(clippy::cast_precision_loss)]
fn scale(input: usize, output: usize, align_corners: bool) -> f32 {
    if align_corners {
        if output > 1 {
            (input as f32 - 1.0) / (output as f32 - 1.0)
        } else {
            0.0
        }
    } else {
        input as f32 / output as f32
    }
}

#[allow(
    clippy::cast_precision_loss,
    clippy::cast_possible_truncation,
    clippy::cast_sign_loss,
    clippy::cast_possible_wrap
)]
fn taps(input: usize, output: usize, mode: Mode, align_corners: bool) -> Vec<Taps> {
    let s = scale(input, output, align_corners);
    let last = input.saturating_sub(1);
    (0..output)
        .map(|o| {
            let d = o as f32;
            match mode {
                Mode::Bilinear => {
                    let src = if align_corners {
                        s * d
                    } else {
                        (s * (d + 0.5) - 0.5).max(0.0)
                    };
                    let i0 = (src as usize).min(last);
                    let i1 = if i0 < last { i0 + 1 } else { i0 };
                    let l1 = src - i0 as f32;
                    Taps {
                        idx: [i0, i1, 0, 0],
                        w: [1.0 - l1, l1, 0.0, 0.0],
                        n: 2,
                    }
                }
                Mode::Bicubic => {
                    let src = if align_corners {
                        s * d
                    } else {
                        s * (d + 0.5) - 0.5
                    };
                    let f = src.floor();
                    let t = src - f;
                    let i = f as i64;
                    let a = -0.75;
                    let w = [
                        cubic2(t + 1.0, a),
                        cubic1(t, a),
                        cubic1(1.0 - t, a),
                        cubic2(2.0 - t, a),
                    ];
                    let c = |k: i64| (i + k).clamp(0, last as i64) as usize;
                    Taps {
                        idx: [c(-1), c(0), c(1), c(2)],
                        w,
                        n: 4,
                    }
                }
            }
        })
        .collect()
}

/// Resizes `[B, C, H, W]` to `[B, C, out_h, out_w]` as `F.interpolate(x, size=(out_h, out_w),
/// mode, align_corners)` does (computed in f32, returned in the input's dtype and device).
pub fn resize(
    x: &Tensor,
    out_h: usize,
    out_w: usize,
    mode: Mode,
    align_corners: bool,
) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    if (h, w) == (out_h, out_w) {
        return Ok(x.clone());
    }
    if h == 0 || w == 0 || out_h == 0 || out_w == 0 {
        candle_core::bail!("resize: empty size {h}x{w} -> {out_h}x{out_w}");
    }
    if !x.device().is_cpu() {
        return resize_matmul(x, out_h, out_w, mode, align_corners);
    }
    let planes = b * c;
    let src = x.to_dtype(DType::F32)?.flatten_all()?.to_vec1::<f32>()?;
    let tw = taps(w, out_w, mode, align_corners);
    let th = taps(h, out_h, mode, align_corners);
    // Columns first: [planes, h, out_w].
    let mut mid = vec![0f32; planes * h * out_w];
    for (row_in, row_out) in src.chunks_exact(w).zip(mid.chunks_exact_mut(out_w)) {
        for (o, t) in row_out.iter_mut().zip(&tw) {
            let mut acc = 0f32;
            for k in 0..t.n {
                acc += t.w[k] * row_in[t.idx[k]];
            }
            *o = acc;
        }
    }
    // Then rows: [planes, out_h, out_w].
    let mut out = vec![0f32; planes * out_h * out_w];
    for (p_in, p_out) in mid
        .chunks_exact(h * out_w)
        .zip(out.chunks_exact_mut(out_h * out_w))
    {
        for (row_out, t) in p_out.chunks_exact_mut(out_w).zip(&th) {
            for k in 0..t.n {
                let wk = t.w[k];
                let row_in = &p_in[t.idx[k] * out_w..(t.idx[k] + 1) * out_w];
                for (o, v) in row_out.iter_mut().zip(row_in) {
                    *o += wk * v;
                }
            }
        }
    }
    Tensor::from_vec(out, (b, c, out_h, out_w), x.device())?.to_dtype(x.dtype())
}

/// The dense `[out, input]` matrix of one axis's taps.
fn tap_matrix(input: usize, output: usize, mode: Mode, align_corners: bool) -> Vec<f32> {
    let mut m = vec![0f32; output * input];
    for (o, t) in taps(input, output, mode, align_corners).iter().enumerate() {
        for k in 0..t.n {
            m[o * input + t.idx[k]] += t.w[k];
        }
    }
    m
}

/// [`resize`] as `W_h x W_w^T` on `x`'s device (f32), for devices without the host loop.
fn resize_matmul(
    x: &Tensor,
    out_h: usize,
    out_w: usize,
    mode: Mode,
    align_corners: bool,
) -> Result<Tensor> {
    let (b, c, h, w) = x.dims4()?;
    let dev = x.device();
    let ww = Tensor::from_vec(tap_matrix(w, out_w, mode, align_corners), (out_w, w), dev)?;
    let wh = Tensor::from_vec(tap_matrix(h, out_h, mode, align_corners), (out_h, h), dev)?;
    let planes = x.to_dtype(DType::F32)?.reshape((b * c, h, w))?;
    let mid = planes.broadcast_matmul(&ww.t()?)?;
    wh.broadcast_left(b * c)?
        .matmul(&mid)?
        .reshape((b, c, out_h, out_w))?
        .to_dtype(x.dtype())
}

/// Reflect-pads the last two dimensions of `[B, C, H, W]` by `pad` on every side
/// (`F.pad(x, (pad,) * 4, mode="reflect")`; `pad` must be smaller than H and W).
pub fn reflect_pad(x: &Tensor, pad: usize) -> Result<Tensor> {
    let (_, _, h, w) = x.dims4()?;
    if pad == 0 {
        return Ok(x.clone());
    }
    if pad >= h || pad >= w {
        candle_core::bail!("reflect pad {pad} needs an image larger than {h}x{w}");
    }
    let index = |n: usize| -> Result<Tensor> {
        let idx: Vec<u32> = (0..n + 2 * pad)
            .map(|i| {
                let j = i as i64 - pad as i64;
                let r = if j < 0 {
                    -j
                } else if j >= n as i64 {
                    2 * (n as i64 - 1) - j
                } else {
                    j
                };
                #[allow(clippy::cast_possible_truncation, clippy::cast_sign_loss)]
                let r = r as u32;
                r
            })
            .collect();
        Tensor::from_vec(idx, n + 2 * pad, x.device())
    };
    x.index_select(&index(h)?, 2)?
        .index_select(&index(w)?, 3)?
        .contiguous()
}

#[cfg(test)]
mod tests {
    use super::*;
    use candle_core::Device;

    #[test]
    fn the_device_path_matches_the_host_loop() {
        let x = Tensor::randn(0f32, 1.0, (2, 3, 7, 11), &Device::Cpu).unwrap();
        for mode in [Mode::Bilinear, Mode::Bicubic] {
            for ac in [false, true] {
                for (oh, ow) in [(5, 16), (14, 22), (1, 3)] {
                    let a = resize(&x, oh, ow, mode, ac).unwrap();
                    let b = resize_matmul(&x, oh, ow, mode, ac).unwrap();
                    let d = crate::ops::max_abs_diff(&a, &b).unwrap();
                    assert!(d < 1e-5, "{mode:?} ac={ac} {oh}x{ow}: {d}");
                }
            }
        }
    }

    #[test]
    fn same_size_is_identity_and_weights_sum_to_one() {
        let x = Tensor::arange(0f32, 12.0, &Device::Cpu)
            .unwrap()
            .reshape((1, 1, 3, 4))
            .unwrap();
        let y = resize(&x, 3, 4, Mode::Bicubic, true).unwrap();
        let (a, b): (Vec<f32>, Vec<f32>) = (
            x.flatten_all().unwrap().to_vec1().unwrap(),
            y.flatten_all().unwrap().to_vec1().unwrap(),
        );
        assert_eq!(a, b);
        for mode in [Mode::Bilinear, Mode::Bicubic] {
            for ac in [false, true] {
                for t in taps(7, 19, mode, ac) {
                    let s: f32 = t.w[..t.n].iter().sum();
                    assert!((s - 1.0).abs() < 1e-6);
                }
            }
        }
    }

    #[test]
    fn reflect_pad_mirrors_without_repeating_the_edge() {
        let x = Tensor::arange(0f32, 4.0, &Device::Cpu)
            .unwrap()
            .reshape((1, 1, 1, 4))
            .unwrap();
        let x = x.repeat((1, 1, 3, 1)).unwrap();
        let y = reflect_pad(&x, 2).unwrap();
        let row: Vec<f32> = y
            .get(0)
            .unwrap()
            .get(0)
            .unwrap()
            .get(0)
            .unwrap()
            .to_vec1()
            .unwrap();
        assert_eq!(row, vec![2.0, 1.0, 0.0, 1.0, 2.0, 3.0, 2.0, 1.0]);
    }
}
