//! Per-point iterative refinement of Bouguet's pyramidal Lucas–Kanade, following OpenCV's
//! `LKTrackerInvoker` step by step (coarse to fine, the same stopping rules), in `f32`.
//!
//! For each level the template window around the previous position is sampled once (image and
//! gradients, bilinear at the fixed sub-pixel offset), the 2x2 gradient matrix is formed and its
//! minimum eigenvalue checked, then Newton steps move the estimate in the next image. A step
//! needs the mismatch `sum (J - I) * grad I` at a sub-pixel position of the next image `J`; it is
//! linear in the four bilinear weights, so one pass over the window per integer cell gives four
//! correlations, and every step that stays in that cell costs a few flops (the results equal
//! OpenCV's to float rounding; about 1.7 window passes per level instead of 3.8 steps). Window
//! rows are stored with a stride rounded up to 8 and zeros in the extra columns, so the inner
//! loops run over whole vectors of [`super::lanes`] (4 or 8 lanes, one partial sum per lane);
//! nothing allocates per point.

use super::pyramid::{Level, Pyramid};

use super::lanes::{Isa, Lanes, Lerp, TailMask};

/// Window rows are padded to a multiple of this many lanes ([`super::lanes::Avx`]; the wider
/// [`super::lanes::Avx24`] is used only when the padded row is exactly its width).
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

/// Vectors of columns a template block carries from row to row in registers.
const BLOCK: usize = 4;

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

/// The integer corner and the sub-pixel offsets `[tx, ty]` of a window whose top-left is at `p`.
#[inline]
fn corner(p: [f32; 2]) -> (isize, isize, [f32; 2]) {
    let fx = p[0].floor();
    let fy = p[1].floor();
    (fx as isize, fy as isize, [p[0] - fx, p[1] - fy])
}

/// Row `r` of a window whose top-left sample is at index `base` of a plane with row stride
/// `ps`: `stride + 1` values (the last vector's right neighbours included).
#[inline(always)]
fn window_row(d: &[f32], base: usize, ps: usize, stride: usize, r: usize) -> &[f32] {
    let i = base + r * ps;
    &d[i..i + stride + 1]
}

/// The bilinear weights `[top-left, top-right, bottom-left, bottom-right]` of offsets `t`.
#[inline]
fn bilinear_weights([a, b]: [f32; 2]) -> [f32; 4] {
    [(1.0 - a) * (1.0 - b), a * (1.0 - b), (1.0 - a) * b, a * b]
}

/// Whether a window with top-left corner `(ix, iy)` may be sampled at this level (OpenCV's test).
#[inline]
fn inside(ix: isize, iy: isize, win: usize, level: &Level) -> bool {
    let w = win as isize;
    ix >= -w && ix < level.img.w as isize && iy >= -w && iy < level.img.h as isize
}

/// What a template window gives the Newton steps: its gradient matrix `[a11, a12, a22]` and
/// `sum I * [Ix, Iy]`.
#[derive(Clone, Copy, Debug)]
struct Template {
    g: [f32; 3],
    ig: [f32; 2],
}

/// Samples the template window centred on `pp` (this level's pixels) into `scratch` and
/// returns its [`Template`] sums, or `None` when the window leaves the level or the
/// minimum-eigenvalue test fails.
#[inline(always)]
fn load_template<L: Lanes>(
    l: L,
    lp: &Level,
    pp: [f32; 2],
    prm: &Params,
    stride: usize,
    keep_image: bool,
    scratch: &mut Scratch,
) -> Option<Template> {
    let win = prm.window;
    scratch.ensure(win * stride);
    let half = (win as f32 - 1.0) * 0.5;
    let (ix, iy, wt) = corner([pp[0] - half, pp[1] - half]);
    if !inside(ix, iy, win, lp) {
        return None;
    }
    let ps = lp.img.stride;
    let base = lp.img.index(ix, iy);
    let (hx, vy) = (Lerp::new(l, wt[0]), Lerp::new(l, wt[1]));
    let mask = TailMask::new(l, win, stride);
    let (mut s11, mut s12, mut s22) = (l.zero(), l.zero(), l.zero());
    let (mut sx, mut sy) = (l.zero(), l.zero());
    let (img, dx, dy) = (&lp.img.data[..], &lp.dx.data[..], &lp.dy.data[..]);
    // Blocks of up to BLOCK vectors of columns, row after row, carrying each row's horizontal
    // lerps to the next row in registers: every image row is loaded once.
    for c0 in (0..stride).step_by(BLOCK * L::N) {
        let nv = ((stride - c0) / L::N).min(BLOCK);
        let mut above = [[l.zero(); 3]; BLOCK];
        let (i_0, x_0, y_0) = (
            window_row(img, base, ps, stride, 0),
            window_row(dx, base, ps, stride, 0),
            window_row(dy, base, ps, stride, 0),
        );
        for (v, h) in above.iter_mut().enumerate().take(nv) {
            let c = c0 + v * L::N;
            *h = [hx.row(i_0, c), hx.row(x_0, c), hx.row(y_0, c)];
        }
        for r in 0..win {
            let (i_1, x_1, y_1) = (
                window_row(img, base, ps, stride, r + 1),
                window_row(dx, base, ps, stride, r + 1),
                window_row(dy, base, ps, stride, r + 1),
            );
            let o = r * stride;
            let iw = &mut scratch.iwin[o..o + stride];
            let gxw = &mut scratch.ixwin[o..o + stride];
            let gyw = &mut scratch.iywin[o..o + stride];
            for (v, h) in above.iter_mut().enumerate().take(nv) {
                let c = c0 + v * L::N;
                let below = [hx.row(i_1, c), hx.row(x_1, c), hx.row(y_1, c)];
                let iv = mask.apply(c, vy.mix(h[0], below[0]));
                let gx = mask.apply(c, vy.mix(h[1], below[1]));
                let gy = mask.apply(c, vy.mix(h[2], below[2]));
                *h = below;
                if keep_image {
                    l.store(iv, &mut iw[c..]);
                }
                l.store(gx, &mut gxw[c..]);
                l.store(gy, &mut gyw[c..]);
                s11 = l.mul_add(gx, gx, s11);
                s12 = l.mul_add(gx, gy, s12);
                s22 = l.mul_add(gy, gy, s22);
                sx = l.mul_add(iv, gx, sx);
                sy = l.mul_add(iv, gy, sy);
            }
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
    Some(Template {
        g: [a11, a12, a22],
        ig: [l.sum(sx), l.sum(sy)],
    })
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
    let (hx, vy) = (Lerp::new(l, wj[0]), Lerp::new(l, wj[1]));
    let mask = TailMask::new(l, win, stride);
    let z = l.zero();
    let (mut si, mut sj, mut sii, mut sjj, mut sij) = (z, z, z, z, z);
    for c in (0..stride).step_by(L::N) {
        let mut top = hx.row(window_row(&ln.img.data, base, ns, stride, 0), c);
        for r in 0..win {
            let bottom = hx.row(window_row(&ln.img.data, base, ns, stride, r + 1), c);
            // The template's padding columns are zero; mask the new window's too.
            let iv = l.load(&scratch.iwin[r * stride + c..]);
            let jv = mask.apply(c, vy.mix(top, bottom));
            top = bottom;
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
    pyr.levels.first().is_some_and(|lv| {
        load_template(l, lv, p, prm, window_stride(prm.window), false, scratch).is_some()
    })
}

/// Columns `c .. c + N` and `c + 1 .. c + N + 1` of `row`.
#[inline(always)]
fn pair<L: Lanes>(l: L, row: &[f32], c: usize) -> [L::V; 2] {
    let a = &row[c..c + L::N + 1];
    [l.load(a), l.load(&a[1..])]
}

/// The correlations `sum J(x + o) * [Ix, Iy](x)` of the template gradients in `scratch` with the
/// window of `j` whose top-left sample is at index `base` (row stride `js`), for the four
/// corner offsets `o` = (0, 0), (1, 0), (0, 1), (1, 1) of a bilinear cell. The image-mismatch
/// vector `sum (J - I) * [Ix, Iy]` at any sub-pixel position in that cell is then
/// `sum_o w_o * corr_o - sum I * [Ix, Iy]`, so Newton steps that stay in one cell cost no
/// window pass (the padding columns of the template have zero gradients).
#[inline(always)]
fn correlations<L: Lanes>(
    l: L,
    j: &[f32],
    base: usize,
    js: usize,
    scratch: &Scratch,
    win: usize,
    stride: usize,
) -> [[f32; 2]; 4] {
    let z = l.zero();
    let mut acc = [z; 8];
    for c in (0..stride).step_by(L::N) {
        let mut top = pair(l, window_row(j, base, js, stride, 0), c);
        for r in 0..win {
            let bottom = pair(l, window_row(j, base, js, stride, r + 1), c);
            let o = r * stride;
            let gxr = &scratch.ixwin[o..o + stride];
            let gyr = &scratch.iywin[o..o + stride];
            let (vx, vy) = (l.load(&gxr[c..]), l.load(&gyr[c..]));
            for (k, jv) in [top[0], top[1], bottom[0], bottom[1]]
                .into_iter()
                .enumerate()
            {
                acc[2 * k] = l.mul_add(jv, vx, acc[2 * k]);
                acc[2 * k + 1] = l.mul_add(jv, vy, acc[2 * k + 1]);
            }
            top = bottom;
        }
    }
    let [a0, a1, a2, a3, a4, a5, a6, a7] = acc;
    [
        [l.sum(a0), l.sum(a1)],
        [l.sum(a2), l.sum(a3)],
        [l.sum(a4), l.sum(a5)],
        [l.sum(a6), l.sum(a7)],
    ]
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
    // The common strides as constants, so that the window loops unroll and lose their bounds
    // checks.
    match window_stride(prm.window) {
        16 => track_point_with(l, prev, next, pt, prm, 16, scratch),
        24 => track_point_with(l, prev, next, pt, prm, 24, scratch),
        s => track_point_with(l, prev, next, pt, prm, s, scratch),
    }
}

/// [`track_point`] with the window buffers' row stride (`window_stride(prm.window)`).
#[inline(always)]
fn track_point_with<L: Lanes>(
    l: L,
    prev: &Pyramid,
    next: &Pyramid,
    pt: [f32; 2],
    prm: &Params,
    stride: usize,
    scratch: &mut Scratch,
) -> ([f32; 2], bool) {
    let win = prm.window;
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
        let Some(Template {
            g: [a11, a12, a22],
            ig,
        }) = load_template(l, lp, pp, prm, stride, level == 0, scratch)
        else {
            if level == 0 {
                status = false;
            }
            continue;
        };
        let inv_det = 1.0 / (a11 * a22 - a12 * a12);
        let mut np = [est[0] - half, est[1] - half];
        let mut prev_delta = [0.0f32; 2];
        let ns = ln.img.stride;
        let mut cell = None;
        let mut corr = [[0.0f32; 2]; 4];
        for j in 0..prm.iterations {
            let (jx, jy, wj) = corner(np);
            if !inside(jx, jy, win, ln) {
                if level == 0 {
                    status = false;
                }
                break;
            }
            if cell != Some((jx, jy)) {
                let nbase = ln.img.index(jx, jy);
                corr = correlations(l, &ln.img.data, nbase, ns, scratch, win, stride);
                cell = Some((jx, jy));
            }
            let w = bilinear_weights(wj);
            let mix = |d: usize| {
                w[0] * corr[0][d] + w[1] * corr[1][d] + w[2] * corr[2][d] + w[3] * corr[3][d]
                    - ig[d]
            };
            let (b1, b2) = (mix(0), mix(1));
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

#[cfg(test)]
mod tests {
    use super::super::lanes::{Sse, WithLanes};
    use super::*;

    /// The cell correlations mixed by the bilinear weights give the mismatch that sampling `J`
    /// bilinearly gives, at every sub-pixel offset of the cell.
    fn check_correlations<L: Lanes>(l: L, win: usize) {
        let (stride, js) = (window_stride(win), 40);
        let value = |i: usize, k: usize| ((i * 7919 + k * 104_729) % 1000) as f32 / 10.0;
        let j: Vec<f32> = (0..js * (win + 4)).map(|i| value(i, 1)).collect();
        let mut scratch = Scratch::default();
        scratch.ensure(win * stride);
        for r in 0..win {
            for c in 0..win {
                let o = r * stride + c;
                scratch.iwin[o] = value(o, 2);
                scratch.ixwin[o] = value(o, 3) - 50.0;
                scratch.iywin[o] = value(o, 4) - 50.0;
            }
        }
        let base = js + 2;
        let corr = correlations(l, &j, base, js, &scratch, win, stride);
        let ig: [f32; 2] = [&scratch.ixwin, &scratch.iywin].map(|g| {
            (0..win * stride)
                .map(|o| scratch.iwin[o] * g[o])
                .sum::<f32>()
        });
        for t in [[0.0, 0.0], [0.25, 0.75], [0.9, 0.1], [0.5, 0.5]] {
            let w = bilinear_weights(t);
            let (mut want, mut got) = ([0.0f32; 2], [0.0f32; 2]);
            for r in 0..win {
                for c in 0..win {
                    let at = |dr: usize, dc: usize| j[base + (r + dr) * js + c + dc];
                    let jv = w[0] * at(0, 0) + w[1] * at(0, 1) + w[2] * at(1, 0) + w[3] * at(1, 1);
                    let o = r * stride + c;
                    let d = jv - scratch.iwin[o];
                    want[0] += d * scratch.ixwin[o];
                    want[1] += d * scratch.iywin[o];
                }
            }
            for (d, g) in got.iter_mut().enumerate() {
                *g = (0..4).map(|k| w[k] * corr[k][d]).sum::<f32>() - ig[d];
            }
            for d in 0..2 {
                let tol = 1e-4 * want[d].abs().max(1000.0);
                assert!(
                    (got[d] - want[d]).abs() < tol,
                    "t {t:?}: {got:?} vs {want:?}"
                );
            }
        }
    }

    #[test]
    fn cell_correlations_give_the_bilinear_mismatch_on_sse_lanes() {
        for win in [5, 21] {
            check_correlations(Sse, win);
        }
    }

    struct Check(usize);
    impl WithLanes for Check {
        type Output = ();
        #[inline(always)]
        fn with<L: Lanes>(self, l: L) {
            check_correlations(l, self.0);
        }
    }

    #[test]
    fn cell_correlations_give_the_bilinear_mismatch_on_detected_lanes() {
        // Window 21 has the 24-wide rows of the AVX-512 lanes where the CPU has them.
        for win in [5, 21] {
            Isa::detect(window_stride(win)).run(Check(win));
        }
    }
}
