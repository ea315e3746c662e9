//! Synthetic textured images with exactly known motion, shared by the tracker tests.
#![allow(dead_code, clippy::cast_possible_truncation)]

use st_core::Rgb8Image;

/// A smooth random texture defined at every real coordinate: a sum of sinusoids with
/// wavelengths between 6 and 40 px, so any warp of it is known exactly.
pub struct Texture {
    waves: Vec<[f32; 4]>, // kx, ky, phase, amplitude
}

fn splitmix(state: &mut u64) -> f32 {
    *state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
    let mut z = *state;
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^= z >> 31;
    (z >> 40) as f32 / (1u64 << 24) as f32
}

impl Texture {
    /// A texture from a seed.
    pub fn new(seed: u64) -> Self {
        Self::with_wavelengths(seed, 6.0, 40.0)
    }

    /// A texture from a seed with wavelengths in `lo..hi` px.
    pub fn with_wavelengths(seed: u64, lo: f32, hi: f32) -> Self {
        let mut s = seed;
        let waves = (0..24)
            .map(|_| {
                let lambda = lo + (hi - lo) * splitmix(&mut s);
                let theta = std::f32::consts::TAU * splitmix(&mut s);
                let k = std::f32::consts::TAU / lambda;
                [
                    k * theta.cos(),
                    k * theta.sin(),
                    std::f32::consts::TAU * splitmix(&mut s),
                    10.0 * (0.3 + splitmix(&mut s)),
                ]
            })
            .collect();
        Self { waves }
    }

    /// Intensity at a real coordinate, roughly 0..255.
    pub fn at(&self, x: f32, y: f32) -> f32 {
        let v: f32 = self
            .waves
            .iter()
            .map(|w| w[3] * (w[0] * x + w[1] * y + w[2]).sin())
            .sum();
        (128.0 + v).clamp(0.0, 255.0)
    }

    /// Renders `w x h` where pixel `(x, y)` shows the texture at `map(x, y)` (the inverse warp).
    pub fn render(&self, w: usize, h: usize, map: impl Fn(f32, f32) -> [f32; 2]) -> Rgb8Image {
        let mut img = Rgb8Image::new(w, h);
        for y in 0..h {
            for x in 0..w {
                let [sx, sy] = map(x as f32, y as f32);
                let v = self.at(sx, sy).round() as u8;
                img.set_pixel(x, y, [v, v, v]);
            }
        }
        img
    }
}

/// The median of a list (sorted copy).
pub fn median(v: &[f32]) -> f32 {
    let mut s = v.to_vec();
    s.sort_by(f32::total_cmp);
    s[s.len() / 2]
}
