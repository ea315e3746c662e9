//! Image pyramids for Lucas–Kanade: OpenCV's 5-tap Gaussian `pyrDown`, Scharr gradients, and
//! padded planes so that every sampling window near the border needs no bounds checks.
//!
//! As OpenCV's `buildOpticalFlowPyramid` and `calcOpticalFlowPyrLK` do, image planes are padded
//! by reflection without the edge pixel (`BORDER_REFLECT_101`) and gradient planes by zeros.

use st_core::GrayImage;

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

impl Pyramid {
    /// Builds up to `max_level + 1` levels of `gray`, stopping (as OpenCV does) before a level
    /// whose width or height would be at most `window`. Planes are padded by `pad` pixels.
    pub fn build(gray: &GrayImage, window: usize, max_level: usize, pad: usize) -> Self {
        let mut levels = Vec::with_capacity(max_level + 1);
        let mut cur = gray.clone();
        for level in 0..=max_level {
            if level > 0 {
                let (nw, nh) = (cur.width.div_ceil(2), cur.height.div_ceil(2));
                if nw <= window || nh <= window {
                    break;
                }
                cur = pyr_down(&cur);
            }
            levels.push(make_level(&cur, pad));
        }
        Self { levels }
    }

    /// Width and height of level 0.
    pub fn size(&self) -> (usize, usize) {
        self.levels.first().map_or((0, 0), |l| (l.img.w, l.img.h))
    }
}

/// OpenCV's `borderInterpolate` with `BORDER_REFLECT_101` (`gfedcb|abcdefgh|gfedcba`).
#[inline]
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
/// output `ceil(w/2) x ceil(h/2)`, reflect-101 borders.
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

/// The level planes of one image: reflect-101 padded image, zero-padded Scharr gradients.
fn make_level(img: &GrayImage, pad: usize) -> Level {
    let (w, h) = (img.width, img.height);
    let stride = w + 2 * pad;
    let ph = h + 2 * pad;
    let plane = |data| Plane {
        w,
        h,
        pad,
        stride,
        data,
    };
    let mut padded = vec![0.0f32; stride * ph];
    let colmap: Vec<usize> = (0..stride)
        .map(|c| reflect101(c as isize - pad as isize, w))
        .collect();
    for (r, row) in padded.chunks_exact_mut(stride).enumerate() {
        let sy = reflect101(r as isize - pad as isize, h);
        let src = &img.data[sy * w..(sy + 1) * w];
        for (o, &c) in row.iter_mut().zip(&colmap) {
            *o = src[c];
        }
    }
    let mut dx = vec![0.0f32; stride * ph];
    let mut dy = vec![0.0f32; stride * ph];
    // Scharr on the image with reflect-101 borders: the padded plane already holds them.
    let img_plane = plane(padded);
    for y in 0..h {
        let c = img_plane.index(0, y as isize);
        let up = c - stride;
        let dn = c + stride;
        let d = &img_plane.data;
        for x in 0..w {
            let (u, m, b) = (up + x, c + x, dn + x);
            let gx =
                3.0 * (d[u + 1] - d[u - 1] + d[b + 1] - d[b - 1]) + 10.0 * (d[m + 1] - d[m - 1]);
            let gy = 3.0 * (d[b - 1] - d[u - 1] + d[b + 1] - d[u + 1]) + 10.0 * (d[b] - d[u]);
            dx[m] = gx * (1.0 / 32.0);
            dy[m] = gy * (1.0 / 32.0);
        }
    }
    Level {
        img: img_plane,
        dx: plane(dx),
        dy: plane(dy),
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
    fn levels_stop_before_the_window_size() {
        let g = GrayImage::new(256, 256);
        assert_eq!(Pyramid::build(&g, 21, 3, 4).levels.len(), 4);
        let small = GrayImage::new(80, 60);
        // 80x60 -> 40x30 -> 20x15 (<= 21: stop)
        assert_eq!(Pyramid::build(&small, 21, 3, 4).levels.len(), 2);
    }
}
