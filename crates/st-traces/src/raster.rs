//! Exact, aliased rasterisation of thick segments and filled triangles.
//!
//! Pixel `(x, y)` has its centre at the point `(x, y)` (the convention of [`crate::Tracks`]).
//! A *thick segment* of width `w` from `p0` to `p1` covers the pixels whose centre lies at a
//! Euclidean distance **strictly less** than `w / 2` from the segment (a capsule: round ends, no
//! anti-aliasing). So a width-2 line through pixel centres along a row covers that one row, and
//! one half-way between two rows covers both: over positions, the covered band is `w` pixels wide
//! on average. A segment of zero length covers a disc. A *filled triangle* covers the pixels whose
//! centre lies inside it or on its boundary.

/// Calls `f(x, y)` for every pixel of a `width` x `height` image covered by the thick segment
/// `p0`-`p1` of width `line_width` (see the module rule). Non-finite input covers nothing.
pub fn for_each_segment_pixel(
    p0: [f32; 2],
    p1: [f32; 2],
    line_width: f32,
    width: usize,
    height: usize,
    mut f: impl FnMut(usize, usize),
) {
    let r = line_width / 2.0;
    if r.is_nan()
        || r <= 0.0
        || !p0.iter().chain(&p1).all(|v| v.is_finite())
        || width == 0
        || height == 0
    {
        return;
    }
    let Some((x0, x1)) = pixel_range(p0[0].min(p1[0]) - r, p0[0].max(p1[0]) + r, width) else {
        return;
    };
    let Some((y0, y1)) = pixel_range(p0[1].min(p1[1]) - r, p0[1].max(p1[1]) + r, height) else {
        return;
    };
    let (ax, ay) = (f64::from(p0[0]), f64::from(p0[1]));
    let (dx, dy) = (f64::from(p1[0]) - ax, f64::from(p1[1]) - ay);
    let len2 = dx * dx + dy * dy;
    let r2 = f64::from(r) * f64::from(r);
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (px, py) = (x as f64 - ax, y as f64 - ay);
            let t = if len2 > 0.0 {
                ((px * dx + py * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let (ex, ey) = (px - t * dx, py - t * dy);
            if ex * ex + ey * ey < r2 {
                f(x, y);
            }
        }
    }
}

/// Calls `f(x, y)` for every pixel whose centre lies inside the triangle `a b c` or on its
/// boundary.
pub fn for_each_triangle_pixel(
    a: [f32; 2],
    b: [f32; 2],
    c: [f32; 2],
    width: usize,
    height: usize,
    mut f: impl FnMut(usize, usize),
) {
    if ![a, b, c].iter().flatten().all(|v| v.is_finite()) || width == 0 || height == 0 {
        return;
    }
    let xs = [a[0], b[0], c[0]];
    let ys = [a[1], b[1], c[1]];
    let fold_min = |v: [f32; 3]| v.iter().copied().fold(f32::INFINITY, f32::min);
    let fold_max = |v: [f32; 3]| v.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    let Some((x0, x1)) = pixel_range(fold_min(xs), fold_max(xs), width) else {
        return;
    };
    let Some((y0, y1)) = pixel_range(fold_min(ys), fold_max(ys), height) else {
        return;
    };
    let p = |q: [f32; 2]| (f64::from(q[0]), f64::from(q[1]));
    let (a, b, c) = (p(a), p(b), p(c));
    let edge = |u: (f64, f64), v: (f64, f64), x: f64, y: f64| {
        (v.0 - u.0) * (y - u.1) - (v.1 - u.1) * (x - u.0)
    };
    let area = edge(a, b, c.0, c.1);
    if area == 0.0 {
        return;
    }
    let s = area.signum();
    for y in y0..=y1 {
        for x in x0..=x1 {
            let (fx, fy) = (x as f64, y as f64);
            if s * edge(a, b, fx, fy) >= 0.0
                && s * edge(b, c, fx, fy) >= 0.0
                && s * edge(c, a, fx, fy) >= 0.0
            {
                f(x, y);
            }
        }
    }
}

/// The integer pixel indices `ceil(lo) ..= floor(hi)` clamped to `0..n`, or `None` when empty.
fn pixel_range(lo: f32, hi: f32, n: usize) -> Option<(usize, usize)> {
    let lo = lo.ceil().max(0.0);
    let hi = hi.floor().min(n as f32 - 1.0);
    if lo.is_nan() || hi.is_nan() || lo > hi {
        return None;
    }
    // Both are integral and inside 0..n here.
    Some((lo as usize, hi as usize))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn covered(p0: [f32; 2], p1: [f32; 2], w: f32) -> Vec<(usize, usize)> {
        let mut v = Vec::new();
        for_each_segment_pixel(p0, p1, w, 10, 10, |x, y| v.push((x, y)));
        v
    }

    #[test]
    fn width_two_on_a_row_covers_that_row() {
        assert_eq!(
            covered([2.0, 5.0], [4.0, 5.0], 2.0),
            vec![(2, 5), (3, 5), (4, 5)]
        );
    }

    #[test]
    fn width_two_between_rows_covers_both() {
        let v = covered([2.0, 4.5], [3.0, 4.5], 2.0);
        assert_eq!(v, vec![(2, 4), (3, 4), (2, 5), (3, 5)]);
    }

    #[test]
    fn clipped_and_degenerate() {
        assert_eq!(covered([-5.0, 0.0], [0.0, 0.0], 2.0), vec![(0, 0)]);
        assert!(covered([f32::NAN, 0.0], [0.0, 0.0], 2.0).is_empty());
        assert!(covered([20.0, 20.0], [30.0, 30.0], 2.0).is_empty());
        // A point of width 3 (radius 1.5) covers the 3x3 block (corners at 1.41 px).
        assert_eq!(covered([5.0, 5.0], [5.0, 5.0], 3.0).len(), 9);
    }

    #[test]
    fn triangle_inclusive() {
        let mut v = Vec::new();
        for_each_triangle_pixel([0.0, 0.0], [2.0, 0.0], [0.0, 2.0], 10, 10, |x, y| {
            v.push((x, y));
        });
        assert_eq!(v, vec![(0, 0), (1, 0), (2, 0), (0, 1), (1, 1), (0, 2)]);
    }
}
