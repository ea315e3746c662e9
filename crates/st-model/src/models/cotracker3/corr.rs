//! The correlation features of CoTracker3 (upstream `cotracker3_online.py`: `get_track_feat`,
//! `get_correlation_feat`, `get_support_points`; `model_utils.py`: `bilinear_sampler`,
//! `sample_features5d`), on plain channel-last buffers.
//!
//! Sampling follows `F.grid_sample(align_corners=True, padding_mode="border")` in pixel
//! coordinates: the coordinate is clamped to `[0, size-1]`, then interpolated bilinearly.
//! The support offsets are `(x + i - r, y + j - r)` for `i, j` in `0..2r+1`, flattened `i * (2r+1) + j`
//! (upstream's `meshgrid(dy, dx, indexing="ij")` puts the first index on x).

use candle_core::{Device, Result, Tensor};

/// One pyramid level: L2-normalised features [T, H, W, C], channel-last.
#[derive(Clone, Debug)]
pub(crate) struct Level {
    /// Frames.
    pub t: usize,
    /// Height.
    pub h: usize,
    /// Width.
    pub w: usize,
    /// Channels.
    pub c: usize,
    /// `[t][y][x][c]` values.
    pub data: Vec<f32>,
}

impl Level {
    /// Adds `weight` times the bilinear sample at pixel `(x, y)` of frame `t` to `out` (length C).
    #[inline]
    fn sample_into(&self, t: usize, x: f32, y: f32, out: &mut [f32]) {
        let (w, h, c) = (self.w, self.h, self.c);
        let xc = x.clamp(0.0, (w - 1) as f32);
        let yc = y.clamp(0.0, (h - 1) as f32);
        let x0f = xc.floor();
        let y0f = yc.floor();
        let fx = xc - x0f;
        let fy = yc - y0f;
        let x0 = x0f as usize;
        let y0 = y0f as usize;
        let x1 = (x0 + 1).min(w - 1);
        let y1 = (y0 + 1).min(h - 1);
        let base = t * h * w;
        let at = |yy: usize, xx: usize| {
            &self.data[(base + yy * w + xx) * c..(base + yy * w + xx + 1) * c]
        };
        let (a, b, cc, d) = (at(y0, x0), at(y0, x1), at(y1, x0), at(y1, x1));
        let w00 = (1.0 - fx) * (1.0 - fy);
        let w01 = fx * (1.0 - fy);
        let w10 = (1.0 - fx) * fy;
        let w11 = fx * fy;
        for k in 0..c {
            out[k] = w00 * a[k] + w01 * b[k] + w10 * cc[k] + w11 * d[k];
        }
    }

    /// Samples the (2r+1)^2 support points around `(x, y)` of frame `t` into `out`
    /// ((2r+1)^2 x C values).
    pub(crate) fn sample_patch(&self, t: usize, x: f32, y: f32, r: usize, out: &mut [f32]) {
        let d = 2 * r + 1;
        let c = self.c;
        for i in 0..d {
            for j in 0..d {
                let k = i * d + j;
                let px = x + i as f32 - r as f32;
                let py = y + j as f32 - r as f32;
                self.sample_into(t, px, py, &mut out[k * c..(k + 1) * c]);
            }
        }
    }
}

/// `avg_pool2d(2, stride=2)` of a level (odd sizes are floored).
pub(crate) fn avg_pool2(l: &Level) -> Level {
    let (h, w, c) = (l.h / 2, l.w / 2, l.c);
    let mut data = vec![0f32; l.t * h * w * c];
    for t in 0..l.t {
        for y in 0..h {
            for x in 0..w {
                let o = ((t * h + y) * w + x) * c;
                let src = |yy: usize, xx: usize| ((t * l.h + yy) * l.w + xx) * c;
                let (a, b) = (src(2 * y, 2 * x), src(2 * y, 2 * x + 1));
                let (e, f) = (src(2 * y + 1, 2 * x), src(2 * y + 1, 2 * x + 1));
                for k in 0..c {
                    data[o + k] =
                        (l.data[a + k] + l.data[b + k] + l.data[e + k] + l.data[f + k]) * 0.25;
                }
            }
        }
    }
    Level {
        t: l.t,
        h,
        w,
        c,
        data,
    }
}

/// Samples, for points `n0..n1` and every frame, the support patches around `coords`
/// (`[n][t][2]`, in this level's pixels) as a tensor [n1-n0, T*(2r+1)^2, C].
pub(crate) fn sample_window(
    l: &Level,
    coords: &[f32],
    n0: usize,
    n1: usize,
    r: usize,
    dev: &Device,
) -> Result<Tensor> {
    let d2 = (2 * r + 1) * (2 * r + 1);
    let per = d2 * l.c;
    let count = n1 - n0;
    let mut out = vec![0f32; count * l.t * per];
    let fill = |chunk: &mut [f32], first: usize| {
        for (k, slot) in chunk.chunks_mut(per).enumerate() {
            let idx = first + k;
            let (n, t) = (n0 + idx / l.t, idx % l.t);
            let p = (n * l.t + t) * 2;
            l.sample_patch(t, coords[p], coords[p + 1], r, slot);
        }
    };
    let total = count * l.t;
    let half = total / 2;
    if total >= 64 {
        let (a, b) = out.split_at_mut(half * per);
        std::thread::scope(|s| {
            s.spawn(|| fill(a, 0));
            fill(b, half);
        });
    } else {
        fill(&mut out, 0);
    }
    Tensor::from_vec(out, (count, l.t * d2, l.c), dev)
}
