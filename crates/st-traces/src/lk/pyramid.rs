//! Image pyramids for Lucas–Kanade: OpenCV's 5-tap Gaussian `pyrDown`, Scharr gradients, and
//! padded planes so that every sampling window near the border needs no bounds checks.
//!
//! As OpenCV's `buildOpticalFlowPyramid` and `calcOpticalFlowPyrLK` do, image planes are padded
//! by reflection without the edge pixel (`BORDER_REFLECT_101`) and gradient planes by zeros.

#[cfg(test)]
use st_core::GrayImage;
use st_core::Rgb8Image;

/// A padded `f32` plane: pixel `(x, y)` of the `w x h` image lives at
/// `data[(y + pad) * stride + x + pad]`.
#[derive(Clone, Debug)]
pub(crate) struct Plane {
    /// Image width.
    pub w: usize,
    /// Image height.
    pub h: usize,
    /// Padding on every side.
    pub pad: usize,
    /// Row stride, `w + 2 * pad`.
    pub stride: usize,
    /// `(h + 2 * pad) * stride` values.
    pub data: Vec<f32>,
}

impl Plane {
    /// Index in `data` of image pixel `(x, y)`; `x, y >= -pad`.
    #[inline]
    pub fn index(&self, x: isize, y: isize) -> usize {
        // Callers check `x, y >= -(pad as isize)`, so the sum is non-negative.
        let row = (y + self.pad as isize) as usize;
        let col = (x + self.pad as isize) as usize;
        row * self.stride + col
    }
}

/// One pyramid level: the image and its Scharr gradients (divided by 32, so in intensity units
/// per pixel).
#[derive(Clone, Debug)]
pub(crate) struct Level {
    /// The image, reflect-101 padded.
    pub img: Plane,
    /// `d/dx`, zero padded.
    pub dx: Plane,
    /// `d/dy`, zero padded.
    pub dy: Plane,
}

/// A Gaussian pyramid with gradients, level 0 the full-resolution image.
#[derive(Clone, Debug)]
pub(crate) struct Pyramid {
    /// Levels, finest first.
    pub levels: Vec<Level>,
}

impl Plane {
    /// An all-zero `w x h` plane padded by `pad`.
    fn zeros(w: usize, h: usize, pad: usize) -> Self {
        let stride = w + 2 * pad;
        Self {
            w,
            h,
            pad,
            stride,
            data: vec![0.0; stride * (h + 2 * pad)],
        }
    }

    /// Row `y` of the image, without its padding.
    fn row_mut(&mut self, y: usize) -> &mut [f32] {
        let i = self.index(0, y as isize);
        &mut self.data[i..i + self.w]
    }

    /// Fills the padding by reflection without the edge pixel (`BORDER_REFLECT_101`) from the
    /// image inside.
    #[inline(always)]
    fn pad_reflect101(&mut self) {
        let (w, h, pad, stride) = (self.w, self.h, self.pad, self.stride);
        for y in 0..h {
            let row = &mut self.data[(y + pad) * stride..(y + pad + 1) * stride];
            for c in 0..pad {
                row[c] = row[pad + reflect101(c as isize - pad as isize, w)];
                let right = pad + w + c;
                row[right] = row[pad + reflect101((w + c) as isize, w)];
            }
        }
        for r in 0..pad {
            let top = pad + reflect101(r as isize - pad as isize, h);
            self.data
                .copy_within(top * stride..(top + 1) * stride, r * stride);
            let bottom = pad + h + r;
            let src = pad + reflect101((h + r) as isize, h);
            self.data
                .copy_within(src * stride..(src + 1) * stride, bottom * stride);
        }
    }
}

impl Level {
    /// Whether the planes have this size and padding (so that they can be rebuilt in place).
    fn fits(&self, w: usize, h: usize, pad: usize) -> bool {
        (self.img.w, self.img.h, self.img.pad) == (w, h, pad)
    }

    /// Zeroed planes of this size.
    fn zeros(w: usize, h: usize, pad: usize) -> Self {
        Self {
            img: Plane::zeros(w, h, pad),
            dx: Plane::zeros(w, h, pad),
            dy: Plane::zeros(w, h, pad),
        }
    }
}

impl Pyramid {
    /// An empty pyramid, to be filled by [`Pyramid::rebuild_rgb`].
    pub fn empty() -> Self {
        Self { levels: Vec::new() }
    }

    /// Builds up to `max_level + 1` levels of `gray`, stopping (as OpenCV does) before a level
    /// whose width or height would be at most `window`. Planes are padded by `pad` pixels.
    #[cfg(test)]
    pub fn build(gray: &GrayImage, window: usize, max_level: usize, pad: usize) -> Self {
        let mut p = Self::empty();
        let (w, h) = (gray.width, gray.height);
        p.resize_levels(w, h, window, max_level, pad);
        if let Some(base) = p.levels.first_mut() {
            for (y, src) in gray.data.chunks_exact(w).enumerate() {
                base.img.row_mut(y).copy_from_slice(src);
            }
        }
        p.fill_levels();
        p
    }

    /// Rebuilds this pyramid in place (reusing its buffers when the size is unchanged) from
    /// the grey values of `frame` (`0.299 R + 0.587 G + 0.114 B`, as
    /// [`st_core::Rgb8Image::to_gray`]), with the levels of [`Pyramid::build`].
    ///
    /// Inlined, so that run under [`crate::lk::lanes::Isa::run`] its loops are vectorised
    /// with the lanes' instructions.
    #[inline(always)]
    pub fn rebuild_rgb(&mut self, frame: &Rgb8Image, window: usize, max_level: usize, pad: usize) {
        let w = frame.width;
        self.resize_levels(w, frame.height, window, max_level, pad);
        if let Some(base) = self.levels.first_mut() {
            for (y, src) in frame.data.chunks_exact(3 * w).enumerate() {
                for (o, p) in base.img.row_mut(y).iter_mut().zip(src.chunks_exact(3)) {
                    *o =
                        0.299 * f32::from(p[0]) + 0.587 * f32::from(p[1]) + 0.114 * f32::from(p[2]);
                }
            }
        }
        self.fill_levels();
    }

    /// Sizes the levels for a `w x h` image (keeping the buffers of those that fit already).
    fn resize_levels(&mut self, w: usize, h: usize, window: usize, max_level: usize, pad: usize) {
        let mut sizes = vec![(w, h)];
        for _ in 0..max_level {
            let (pw, ph) = sizes[sizes.len() - 1];
            let (nw, nh) = (pw.div_ceil(2), ph.div_ceil(2));
            if nw <= window || nh <= window {
                break;
            }
            sizes.push((nw, nh));
        }
        self.levels.truncate(sizes.len());
        for (k, &(lw, lh)) in sizes.iter().enumerate() {
            match self.levels.get(k) {
                Some(l) if l.fits(lw, lh, pad) => {}
                Some(_) => self.levels[k] = Level::zeros(lw, lh, pad),
                None => self.levels.push(Level::zeros(lw, lh, pad)),
            }
        }
    }

    /// From the level-0 image inside its padding: its padding, its gradients and the coarser
    /// levels.
    #[inline(always)]
    fn fill_levels(&mut self) {
        let Some(base) = self.levels.first_mut() else {
            return;
        };
        base.img.pad_reflect101();
        scharr(base);
        let mut vrow = Vec::new();
        for k in 1..self.levels.len() {
            let (done, rest) = self.levels.split_at_mut(k);
            let (Some(finer), Some(level)) = (done.last(), rest.first_mut()) else {
                break;
            };
            pyr_down_padded(&finer.img, &mut level.img, &mut vrow);
            level.img.pad_reflect101();
            scharr(level);
        }
    }

    /// Width and height of level 0.
    pub fn size(&self) -> (usize, usize) {
        self.levels.first().map_or((0, 0), |l| (l.img.w, l.img.h))
    }
}

/// OpenCV's `borderInterpolate` with `BORDER_REFLECT_101` (`gfedcb|abcdefgh|gfedcba`).
#[inline(always)]
pub(crate) fn reflect101(mut p: isize, len: usize) -> usize {
    let n = len as isize;
    if n == 1 {
        return 0;
    }
    while p < 0 || p >= n {
        if p < 0 {
            p = -p;
        } else {
            p = 2 * n - 2 - p;
        }
    }
    p as usize
}

/// OpenCV's `pyrDown`: the 5x5 kernel `[1 4 6 4 1]^T [1 4 6 4 1] / 256`, every second pixel,
/// output `ceil(w/2) x ceil(h/2)`, reflect-101 borders (the reference for the in-place
/// builder's `pyr_down_padded`).
#[cfg(test)]
pub(crate) fn pyr_down(src: &GrayImage) -> GrayImage {
    let (w, h) = (src.width, src.height);
    let (dw, dh) = (w.div_ceil(2), h.div_ceil(2));
    let mut out = GrayImage::new(dw, dh);
    // Column indices needed for the horizontal pass, with the border folded in.
    let cols: Vec<[usize; 5]> = (0..dw)
        .map(|x| {
            let c = 2 * x as isize;
            [
                reflect101(c - 2, w),
                reflect101(c - 1, w),
                reflect101(c, w),
                reflect101(c + 1, w),
                reflect101(c + 2, w),
            ]
        })
        .collect();
    let mut vrow = vec![0.0f32; w];
    for y in 0..dh {
        let r = 2 * y as isize;
        let rows = [
            reflect101(r - 2, h),
            reflect101(r - 1, h),
            reflect101(r, h),
            reflect101(r + 1, h),
            reflect101(r + 2, h),
        ];
        let s: [&[f32]; 5] = rows.map(|ry| &src.data[ry * w..(ry + 1) * w]);
        for (x, v) in vrow.iter_mut().enumerate() {
            *v = s[0][x] + s[4][x] + 4.0 * (s[1][x] + s[3][x]) + 6.0 * s[2][x];
        }
        let orow = &mut out.data[y * dw..(y + 1) * dw];
        for (o, c) in orow.iter_mut().zip(&cols) {
            *o = (vrow[c[0]] + vrow[c[4]] + 4.0 * (vrow[c[1]] + vrow[c[3]]) + 6.0 * vrow[c[2]])
                * (1.0 / 256.0);
        }
    }
    out
}

/// OpenCV's `pyrDown` of the padded plane `src` (reflect-101 padding of at least 2) into the
/// image inside `dst` (`ceil(w/2) x ceil(h/2)`); the same sums as [`pyr_down`].
#[inline(always)]
fn pyr_down_padded(src: &Plane, dst: &mut Plane, vrow: &mut Vec<f32>) {
    let ss = src.stride;
    // Vertical pass over columns -2 .. w + 2 of the source.
    vrow.clear();
    vrow.resize(src.w + 4, 0.0);
    for y in 0..dst.h {
        let i0 = src.index(-2, 2 * y as isize - 2);
        let n = src.w + 4;
        let s: [&[f32]; 5] = std::array::from_fn(|k| &src.data[i0 + k * ss..i0 + k * ss + n]);
        for (x, v) in vrow.iter_mut().enumerate() {
            *v = s[0][x] + s[4][x] + 4.0 * (s[1][x] + s[3][x]) + 6.0 * s[2][x];
        }
        for (x, o) in dst.row_mut(y).iter_mut().enumerate() {
            let c = &vrow[2 * x..2 * x + 5];
            *o = (c[0] + c[4] + 4.0 * (c[1] + c[3]) + 6.0 * c[2]) * (1.0 / 256.0);
        }
    }
}

/// Scharr gradients (divided by 32) of the level's padded image into the inside of its
/// gradient planes; their padding stays zero.
#[inline(always)]
fn scharr(level: &mut Level) {
    let img = &level.img;
    let (w, stride) = (img.w, img.stride);
    let d = &img.data;
    for y in 0..img.h {
        let c = img.index(0, y as isize);
        // Rows above, at and below `y`, each shifted one pixel left (`*0`) and right (`*2`):
        // equal-length slices, so the loop below has no bounds checks and vectorises.
        let row = |start: usize| &d[start - 1..start - 1 + w + 2];
        let (u, m, b) = (row(c - stride), row(c), row(c + stride));
        let (u0, u1, u2) = (&u[..w], &u[1..=w], &u[2..]);
        let (m0, m2) = (&m[..w], &m[2..]);
        let (b0, b1, b2) = (&b[..w], &b[1..=w], &b[2..]);
        let dx = &mut level.dx.data[c..c + w];
        let dy = &mut level.dy.data[c..c + w];
        for x in 0..w {
            let gx = 3.0 * (u2[x] - u0[x] + b2[x] - b0[x]) + 10.0 * (m2[x] - m0[x]);
            let gy = 3.0 * (b0[x] - u0[x] + b2[x] - u2[x]) + 10.0 * (b1[x] - u1[x]);
            dx[x] = gx * (1.0 / 32.0);
            dy[x] = gy * (1.0 / 32.0);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reflect101_matches_opencv() {
        let got: Vec<usize> = (-4..9).map(|p| reflect101(p, 5)).collect();
        assert_eq!(got, vec![4, 3, 2, 1, 0, 1, 2, 3, 4, 3, 2, 1, 0]);
        assert_eq!(reflect101(-7, 3), 1);
        assert_eq!(reflect101(5, 1), 0);
    }

    #[test]
    fn pyr_down_keeps_constants_and_sizes() {
        let g = GrayImage::from_raw(7, 5, vec![3.5; 35]).unwrap();
        let d = pyr_down(&g);
        assert_eq!((d.width, d.height), (4, 3));
        assert!(d.data.iter().all(|&v| (v - 3.5).abs() < 1e-6));
    }

    #[test]
    fn pyr_down_of_a_ramp_matches_hand_value() {
        // f(x, y) = x: the kernel is symmetric, so interior outputs are exactly 2x; at x = 0
        // reflect-101 gives (2*2 + 4*2*1 + 6*0)/16 = 0.75.
        let g = GrayImage::from_raw(8, 4, (0..32).map(|i| (i % 8) as f32).collect()).unwrap();
        let d = pyr_down(&g);
        assert!((d.get(0, 0) - 0.75).abs() < 1e-6);
        assert!((d.get(1, 1) - 2.0).abs() < 1e-6);
        assert!((d.get(2, 0) - 4.0).abs() < 1e-6);
    }

    #[test]
    fn scharr_gradient_of_a_plane_is_its_slope() {
        let g = GrayImage::from_raw(
            9,
            9,
            (0..81)
                .map(|i| 2.0 * (i % 9) as f32 - 0.5 * (i / 9) as f32)
                .collect(),
        )
        .unwrap();
        let p = Pyramid::build(&g, 3, 0, 4);
        let l = &p.levels[0];
        let i = l.dx.index(4, 4);
        assert!((l.dx.data[i] - 2.0).abs() < 1e-5);
        assert!((l.dy.data[i] + 0.5).abs() < 1e-5);
        // zero padding outside, reflect-101 image padding
        assert_eq!(l.dx.data[l.dx.index(-1, 4)], 0.0);
        assert_eq!(
            l.img.data[l.img.index(-1, 0)],
            l.img.data[l.img.index(1, 0)]
        );
    }

    #[test]
    fn in_place_rgb_rebuild_matches_the_reference_pyramid() {
        let (w, h) = (67, 45);
        let data: Vec<u8> = (0..w * h * 3)
            .map(|i| ((i * 37 + i / 7) % 251) as u8)
            .collect();
        let rgb = Rgb8Image::from_raw(w, h, data).unwrap();
        let gray = rgb.to_gray();
        let mut p = Pyramid::empty();
        for _ in 0..2 {
            p.rebuild_rgb(&rgb, 5, 3, 9);
            assert_eq!(p.levels.len(), 4); // 67x45, 34x23, 17x12, 9x6
            let mut cur = gray.clone();
            for (k, l) in p.levels.iter().enumerate() {
                if k > 0 {
                    cur = pyr_down(&cur);
                }
                assert_eq!((l.img.w, l.img.h), (cur.width, cur.height));
                for y in -9..(cur.height as isize + 9) {
                    for x in -9..(cur.width as isize + 9) {
                        let want = cur.get(reflect101(x, cur.width), reflect101(y, cur.height));
                        assert_eq!(l.img.data[l.img.index(x, y)], want, "level {k} ({x}, {y})");
                    }
                }
                let inside = |x: isize, y: isize| {
                    x >= 0 && y >= 0 && x < cur.width as isize && y < cur.height as isize
                };
                for y in -9..(cur.height as isize + 9) {
                    for x in -9..(cur.width as isize + 9) {
                        if !inside(x, y) {
                            assert_eq!(l.dx.data[l.dx.index(x, y)], 0.0);
                            assert_eq!(l.dy.data[l.dy.index(x, y)], 0.0);
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn levels_stop_before_the_window_size() {
        let g = GrayImage::new(256, 256);
        assert_eq!(Pyramid::build(&g, 21, 3, 4).levels.len(), 4);
        let small = GrayImage::new(80, 60);
        // 80x60 -> 40x30 -> 20x15 (<= 21: stop)
        assert_eq!(Pyramid::build(&small, 21, 3, 4).levels.len(), 2);
    }
}
