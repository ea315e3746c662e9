//! Image preprocessing as SpatialVLA's eval does it: area interpolation to the model's square
//! input, RGB scaled to [0, 1] (SigLIP's `(x - 0.5) / 0.5` happens inside the model), depth kept
//! in metres.

use candle_core::{Device, Tensor};
use st_core::{DepthMap, Rgb8Image};

use crate::error::Result;

/// Area-interpolation weights along one axis: for each output cell, (source index, weight)
/// pairs covering `[i * in/out, (i+1) * in/out)`, weights summing to 1 (OpenCV INTER_AREA).
fn area_weights(n_in: usize, n_out: usize) -> Vec<Vec<(usize, f64)>> {
    let scale = n_in as f64 / n_out as f64;
    (0..n_out)
        .map(|o| {
            let (lo, hi) = (o as f64 * scale, (o + 1) as f64 * scale);
            let mut w = Vec::new();
            let mut s = lo.floor() as usize;
            while (s as f64) < hi && s < n_in {
                let a = lo.max(s as f64);
                let b = hi.min((s + 1) as f64);
                if b > a {
                    w.push((s, (b - a) / scale));
                }
                s += 1;
            }
            w
        })
        .collect()
}

/// Area-resizes a `w` x `h` single-channel plane to `ow` x `oh`.
#[must_use]
pub fn resize_area(src: &[f32], w: usize, h: usize, ow: usize, oh: usize) -> Vec<f32> {
    let wx = area_weights(w, ow);
    let wy = area_weights(h, oh);
    let mut tmp = vec![0f64; h * ow];
    for y in 0..h {
        for (ox, ws) in wx.iter().enumerate() {
            tmp[y * ow + ox] = ws.iter().map(|&(x, k)| k * f64::from(src[y * w + x])).sum();
        }
    }
    let mut out = vec![0f32; oh * ow];
    for (oy, ws) in wy.iter().enumerate() {
        for ox in 0..ow {
            out[oy * ow + ox] = ws.iter().map(|&(y, k)| k * tmp[y * ow + ox]).sum::<f64>() as f32;
        }
    }
    out
}

/// One term of OpenCV's area resize along an axis: output cell `di` takes `alpha` of source
/// cell `si` (`computeResizeAreaTab`: partial cells under 1e-3 are dropped, weights in f32).
struct AreaTap {
    di: usize,
    si: usize,
    alpha: f32,
}

/// OpenCV's `computeResizeAreaTab` for `ssize` -> `dsize` (`dsize <= ssize`).
fn cv_area_taps(ssize: usize, dsize: usize) -> Vec<AreaTap> {
    let scale = ssize as f64 / dsize as f64;
    let mut taps = Vec::new();
    for dx in 0..dsize {
        let fsx1 = dx as f64 * scale;
        let fsx2 = fsx1 + scale;
        let cell = scale.min(ssize as f64 - fsx1);
        let sx2 = (fsx2.floor() as usize).min(ssize - 1);
        let sx1 = (fsx1.ceil() as usize).min(sx2);
        if sx1 as f64 - fsx1 > 1e-3 {
            taps.push(AreaTap {
                di: dx,
                si: sx1 - 1,
                alpha: ((sx1 as f64 - fsx1) / cell) as f32,
            });
        }
        for sx in sx1..sx2 {
            taps.push(AreaTap {
                di: dx,
                si: sx,
                alpha: (1.0 / cell) as f32,
            });
        }
        if fsx2 - sx2 as f64 > 1e-3 {
            taps.push(AreaTap {
                di: dx,
                si: sx2,
                alpha: ((fsx2 - sx2 as f64).min(1.0).min(cell) / cell) as f32,
            });
        }
    }
    taps
}

/// Area-downsizes one 8-bit plane as `cv2.resize(..., interpolation=cv2.INTER_AREA)` does for a
/// non-integer factor, to the bit: f32 sums in OpenCV's order (`ResizeArea_Invoker`), rounded
/// half to even. Upsizing or an integer factor uses the exact [`resize_area`], rounded.
fn resize_area_u8(src: &[u8], w: usize, h: usize, ow: usize, oh: usize) -> Vec<u8> {
    let to_u8 = |v: f32| v.round_ties_even().clamp(0.0, 255.0) as u8;
    let integer = w.is_multiple_of(ow) && h.is_multiple_of(oh);
    if ow > w || oh > h || integer {
        let plane: Vec<f32> = src.iter().map(|&v| f32::from(v)).collect();
        return resize_area(&plane, w, h, ow, oh)
            .into_iter()
            .map(to_u8)
            .collect();
    }
    let (xtab, ytab) = (cv_area_taps(w, ow), cv_area_taps(h, oh));
    let mut out = vec![0u8; ow * oh];
    let mut sum = vec![0f32; ow];
    let mut buf = vec![0f32; ow];
    let mut prev_dy = ytab.first().map_or(0, |t| t.di);
    for t in &ytab {
        buf.fill(0.0);
        let row = &src[t.si * w..(t.si + 1) * w];
        for x in &xtab {
            buf[x.di] += f32::from(row[x.si]) * x.alpha;
        }
        if t.di != prev_dy {
            for (o, s) in out[prev_dy * ow..(prev_dy + 1) * ow].iter_mut().zip(&sum) {
                *o = to_u8(*s);
            }
            for (s, b) in sum.iter_mut().zip(&buf) {
                *s = t.alpha * b;
            }
            prev_dy = t.di;
        } else {
            for (s, b) in sum.iter_mut().zip(&buf) {
                *s += t.alpha * b;
            }
        }
    }
    for (o, s) in out[prev_dy * ow..(prev_dy + 1) * ow].iter_mut().zip(&sum) {
        *o = to_u8(*s);
    }
    out
}

/// RGB image -> `pixel_values` [1, 3, size, size] in [0, 1]: area-resized to whole 8-bit levels
/// exactly as `cv2.resize(img, (size, size), interpolation=cv2.INTER_AREA)` gives them to
/// SpatialVLA's processor in SimplerEnv's evaluation, then divided by 255.
pub fn rgb_to_pixels(img: &Rgb8Image, size: usize, dev: &Device) -> Result<Tensor> {
    let (w, h) = (img.width, img.height);
    let mut planes = Vec::with_capacity(3 * size * size);
    for c in 0..3 {
        let plane: Vec<u8> = img.data.iter().skip(c).step_by(3).copied().collect();
        planes.extend(
            resize_area_u8(&plane, w, h, size, size)
                .into_iter()
                .map(|v| f32::from(v) / 255.0),
        );
    }
    Ok(Tensor::from_vec(planes, (1, 3, size, size), dev)?)
}

/// Depth map (metres) -> `depth` [1, size, size], area-resized.
pub fn depth_to_tensor(depth: &DepthMap, size: usize, dev: &Device) -> Result<Tensor> {
    let d = resize_area(&depth.data, depth.width, depth.height, size, size);
    Ok(Tensor::from_vec(d, (1, size, size), dev)?)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn area_resize_is_block_mean_for_integer_factors_and_preserves_mean() {
        let src: Vec<f32> = (0..16).map(|v| v as f32).collect();
        let out = resize_area(&src, 4, 4, 2, 2);
        assert_eq!(out, vec![2.5, 4.5, 10.5, 12.5]);
        let src: Vec<f32> = (0..(640 * 480)).map(|v| (v % 7) as f32).collect();
        let out = resize_area(&src, 640, 480, 224, 224);
        let m_in: f64 = src.iter().map(|&v| f64::from(v)).sum::<f64>() / src.len() as f64;
        let m_out: f64 = out.iter().map(|&v| f64::from(v)).sum::<f64>() / out.len() as f64;
        assert!((m_in - m_out).abs() < 1e-4);
    }
}
