//! Per-point iterative refinement of Bouguet's pyramidal Lucas–Kanade, following OpenCV's
//! `LKTrackerInvoker` step by step (coarse to fine, the same stopping rules), in `f32`.
//!
//! For each level the template window around the previous position is sampled once (image and
//! gradients, with the four bilinear weights fixed by the sub-pixel offset), the 2x2 gradient
//! matrix is formed and its minimum eigenvalue checked, then Newton steps move the estimate in
//! the next image. Window rows are stored with a stride rounded up to 8 and zeros in the extra
//! columns, so the inner loops run over whole vectors of [`super::lanes`] (4 or 8 lanes, one
//! partial sum per lane); nothing allocates per point.

use super::pyramid::{Level, Pyramid};

use super::lanes::{Isa, Lanes, TailMask, Weights};

/// Lanes of the widest vectors ([`super::lanes::Avx`]); window rows are padded to a multiple.
pub(crate) const LANES: usize = 8;

/// The parameters the refinement reads (validated by the caller).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Params {
    /// Window side in pixels.
    pub window: usize,
    /// Maximum Newton steps per level.
    pub iterations: usize,
    /// Stop when the step is at most this long (pixels).
    pub epsilon: f32,
    /// OpenCV's minimum-eigenvalue threshold.
    pub min_eig: f32,
    /// The lanes the loops run with.
    pub isa: Isa,
}

/// Row stride of the window buffers: the window rounded up to [`LANES`].
pub(crate) fn window_stride(window: usize) -> usize {
    window.div_ceil(LANES) * LANES
}

/// The padding pyramids need for windows of this size.
pub(crate) fn padding_for(window: usize) -> usize {
    window_stride(window) + 2
}

/// Reusable window buffers (one set per tracker, not per point).
#[derive(Clone, Debug, Default)]
pub(crate) struct Scratch {
    iwin: Vec<f32>,
    ixwin: Vec<f32>,
    iywin: Vec<f32>,
}

impl Scratch {
    fn ensure(&mut self, n: usize) {
        if self.iwin.len() != n {
            self.iwin = vec![0.0; n];
            self.ixwin = vec![0.0; n];
            self.iywin = vec![0.0; n];
        }
    }
}

/// Bilinear weights and the integer corner for a window whose top-left is at `p`.
#[inline]
fn corner(p: [f32; 2]) -> (isize, isize, [f32; 4]) {
    let fx = p[0].floor();
    let fy = p[1].floor();
    let a = p[0] - fx;
    let b = p[1] - fy;
    (
        fx as isize,
        fy as isize,
        [(1.0 - a) * (1.0 - b), a * (1.0 - b), (1.0 - a) * b, a * b],
    )
}

/// Whether a window with top-left corner `(ix, iy)` may be sampled at this level (OpenCV's test).
#[inline]
fn inside(ix: isize, iy: isize, win: usize, level: &Level) -> bool {
    let w = win as isize;
    ix >= -w && ix < level.img.w as isize && iy >= -w && iy < level.img.h as isize
}

/// Samples the template window centred on `pp` (this level's pixels) into `scratch` and
/// returns the gradient matrix `[a11, a12, a22]`, or `None` when the window leaves the level or
/// the minimum-eigenvalue test fails.
#[inline(always)]
fn load_template<'a, L: Lanes>(
    l: L,
    lp: &'a Level,
    pp: [f32; 2],
    prm: &Params,
    scratch: &mut Scratch,
) -> Option<[f32; 3]> {
    let win = prm.window;
    let stride = window_stride(win);
    scratch.ensure(win * stride);
    let half = (win as f32 - 1.0) * 0.5;
    let (ix, iy, wt) = corner([pp[0] - half, pp[1] - half]);
    if !inside(ix, iy, win, lp) {
        return None;
    }
    let ps = lp.img.stride;
    let base = lp.img.index(ix, iy);
    let wt = Weights::new(l, wt);
    let mask = TailMask::new(l, win, stride);
    let (mut s11, mut s12, mut s22) = (l.zero(), l.zero(), l.zero());
    for r in 0..win {
        let i0 = base + r * ps;
        let rows = |d: &'a [f32]| (&d[i0..i0 + stride + 1], &d[i0 + ps..i0 + ps + stride + 1]);
        let (i_0, i_1) = rows(&lp.img.data);
        let (x_0, x_1) = rows(&lp.dx.data);
        let (y_0, y_1) = rows(&lp.dy.data);
        let o = r * stride;
        let iw = &mut scratch.iwin[o..o + stride];
        let gxw = &mut scratch.ixwin[o..o + stride];
        let gyw = &mut scratch.iywin[o..o + stride];
        for c in (0..stride).step_by(L::N) {
            let iv = mask.apply(c, wt.sample(i_0, i_1, c));
            let gx = mask.apply(c, wt.sample(x_0, x_1, c));
            let gy = mask.apply(c, wt.sample(y_0, y_1, c));
            l.store(iv, &mut iw[c..]);
            l.store(gx, &mut gxw[c..]);
            l.store(gy, &mut gyw[c..]);
            s11 = l.mul_add(gx, gx, s11);
            s12 = l.mul_add(gx, gy, s12);
            s22 = l.mul_add(gy, gy, s22);
        }
    }
    let (a11, a12, a22) = (l.sum(s11), l.sum(s12), l.sum(s22));
    // OpenCV's units: Scharr derivatives (32x ours) times 1/2^20, i.e. ours / 1024.
    let npix = (win * win) as f32;
    let (c11, c12, c22) = (a11 / 1024.0, a12 / 1024.0, a22 / 1024.0);
    let det_cv = c11 * c22 - c12 * c12;
    let min_eig = (c22 + c11 - ((c11 - c22) * (c11 - c22) + 4.0 * c12 * c12).sqrt()) / (2.0 * npix);
    if min_eig.is_nan() || min_eig < prm.min_eig || det_cv < f32::EPSILON {
        return None;
    }
    Some([a11, a12, a22])
}

/// Zero-mean normalised cross-correlation between the level-0 template left in `scratch` by the
/// last [`track_point`] and the window of `next` centred on `q`; -1 when the window cannot be
/// sampled or either patch is flat.
#[inline(always)]
pub(crate) fn ncc_at<L: Lanes>(
    l: L,
    next: &Pyramid,
    q: [f32; 2],
    prm: &Params,
    scratch: &Scratch,
) -> f32 {
    let Some(ln) = next.levels.first() else {
        return -1.0;
    };
    let win = prm.window;
    let stride = window_stride(win);
    if scratch.iwin.len() != win * stride {
        return -1.0;
    }
    let half = (win as f32 - 1.0) * 0.5;
    let (jx, jy, wj) = corner([q[0] - half, q[1] - half]);
    if !inside(jx, jy, win, ln) {
        return -1.0;
    }
    let ns = ln.img.stride;
    let base = ln.img.index(jx, jy);
    let wj = Weights::new(l, wj);
    let mask = TailMask::new(l, win, stride);
    let z = l.zero();
    let (mut si, mut sj, mut sii, mut sjj, mut sij) = (z, z, z, z, z);
    for r in 0..win {
        let i0 = base + r * ns;
        let r0 = &ln.img.data[i0..i0 + stride + 1];
        let r1 = &ln.img.data[i0 + ns..i0 + ns + stride + 1];
        let iw = &scratch.iwin[r * stride..(r + 1) * stride];
        for c in (0..stride).step_by(L::N) {
            // The template's padding columns are zero; mask the new window's too.
            let iv = l.load(&iw[c..]);
            let jv = mask.apply(c, wj.sample(r0, r1, c));
            si = l.add(si, iv);
            sj = l.add(sj, jv);
            sii = l.mul_add(iv, iv, sii);
            sjj = l.mul_add(jv, jv, sjj);
            sij = l.mul_add(iv, jv, sij);
        }
    }
    let (si, sj, sii, sjj, sij) = (l.sum(si), l.sum(sj), l.sum(sii), l.sum(sjj), l.sum(sij));
    let n = (win * win) as f32;
    let cov = sij - si * sj / n;
    let vi = sii - si * si / n;
    let vj = sjj - sj * sj / n;
    if vi <= 1e-6 * n || vj <= 1e-6 * n {
        return -1.0;
    }
    cov / (vi * vj).sqrt()
}

/// Whether the point `p` (level-0 pixels) of `pyr` passes the level-0 texture test.
#[inline(always)]
pub(crate) fn texture_ok<L: Lanes>(
    l: L,
    pyr: &Pyramid,
    p: [f32; 2],
    prm: &Params,
    scratch: &mut Scratch,
) -> bool {
    pyr.levels
        .first()
        .is_some_and(|lv| load_template(l, lv, p, prm, scratch).is_some())
}

/// The image-mismatch vector `sum (J - I) * [Ix, Iy]` over the window of `j` whose top-left
/// sample is at index `base` (row stride `js`) with bilinear weights `wj`, against the template
/// in `scratch` (its padding columns have zero gradients).
#[inline(always)]
#[allow(clippy::too_many_arguments)]
fn mismatch<L: Lanes>(
    l: L,
    j: &[f32],
    base: usize,
    js: usize,
    wj: [f32; 4],
    scratch: &Scratch,
    win: usize,
    stride: usize,
) -> (f32, f32) {
    let wj = Weights::new(l, wj);
    let (mut acc1, mut acc2) = (l.zero(), l.zero());
    for r in 0..win {
        let i0 = base + r * js;
        let r0 = &j[i0..i0 + stride + 1];
        let r1 = &j[i0 + js..i0 + js + stride + 1];
        let o = r * stride;
        let iw = &scratch.iwin[o..o + stride];
        let gx = &scratch.ixwin[o..o + stride];
        let gy = &scratch.iywin[o..o + stride];
        for c in (0..stride).step_by(L::N) {
            let d = l.sub(wj.sample(r0, r1, c), l.load(&iw[c..]));
            acc1 = l.mul_add(d, l.load(&gx[c..]), acc1);
            acc2 = l.mul_add(d, l.load(&gy[c..]), acc2);
        }
    }
    (l.sum(acc1), l.sum(acc2))
}

/// Tracks one point from `prev` to `next`. Returns the position in `next` (level-0 pixels) and
/// whether tracking succeeded (OpenCV's `status`).
#[inline(always)]
pub(crate) fn track_point<L: Lanes>(
    l: L,
    prev: &Pyramid,
    next: &Pyramid,
    pt: [f32; 2],
    prm: &Params,
    scratch: &mut Scratch,
) -> ([f32; 2], bool) {
    let win = prm.window;
    let stride = window_stride(win);
    scratch.ensure(win * stride);
    let half = (win as f32 - 1.0) * 0.5;
    let nlev = prev.levels.len().min(next.levels.len());
    let eps2 = prm.epsilon * prm.epsilon;
    let mut status = true;
    let mut est = [0.0f32; 2];
    for level in (0..nlev).rev() {
        let scale = 1.0 / (1u32 << level) as f32;
        let lp = &prev.levels[level];
        let ln = &next.levels[level];
        let pp = [pt[0] * scale, pt[1] * scale];
        est = if level == nlev - 1 {
            pp
        } else {
            [est[0] * 2.0, est[1] * 2.0]
        };
        let Some([a11, a12, a22]) = load_template(l, lp, pp, prm, scratch) else {
            if level == 0 {
                status = false;
            }
            continue;
        };
        let inv_det = 1.0 / (a11 * a22 - a12 * a12);
        let mut np = [est[0] - half, est[1] - half];
        let mut prev_delta = [0.0f32; 2];
        let ns = ln.img.stride;
        for j in 0..prm.iterations {
            let (jx, jy, wj) = corner(np);
            if !inside(jx, jy, win, ln) {
                if level == 0 {
                    status = false;
                }
                break;
            }
            let nbase = ln.img.index(jx, jy);
            let (b1, b2) = mismatch(l, &ln.img.data, nbase, ns, wj, scratch, win, stride);
            let delta = [
                (a12 * b2 - a22 * b1) * inv_det,
                (a12 * b1 - a11 * b2) * inv_det,
            ];
            np = [np[0] + delta[0], np[1] + delta[1]];
            est = [np[0] + half, np[1] + half];
            if delta[0] * delta[0] + delta[1] * delta[1] <= eps2 {
                break;
            }
            if j > 0
                && (delta[0] + prev_delta[0]).abs() < 0.01
                && (delta[1] + prev_delta[1]).abs() < 0.01
            {
                est = [est[0] - delta[0] * 0.5, est[1] - delta[1] * 0.5];
                break;
            }
            prev_delta = delta;
        }
    }
    (est, status)
}
