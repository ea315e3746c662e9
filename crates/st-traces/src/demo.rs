//! A synthetic, deterministic RGB-D sequence for demos and tests: a textured table seen from
//! above at a slant, with a textured block sliding across it, and the scene's exact depth.
//!
//! Geometry (all exact by construction): the table is a plane whose depth grows linearly from
//! [`DemoConfig::table_near`] metres at the bottom row to [`DemoConfig::table_far`] at the top
//! row; the block is a square of side `block_frac * width` pixels whose top face lies
//! [`DemoConfig::block_height`] metres above the table (its depth is the table's depth at that
//! pixel minus the height). The block's top-left corner moves from `(0.08 w, 0.30 h)` to
//! `(0.62 w, 0.30 h)` over the sequence along a gentle vertical sine, so it moves by sub-pixel
//! amounts between samples of its texture. Textures are value noise (three octaves, smoothstep
//! interpolation) drawn from a ChaCha8 generator seeded with [`DemoConfig::seed`]; the same seed
//! gives bit-identical frames.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};
use st_core::{DepthMap, Rgb8Image};

use crate::error::{Result, TraceError};

/// Parameters of the demo sequence.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct DemoConfig {
    /// Frame width in pixels.
    pub width: usize,
    /// Frame height in pixels.
    pub height: usize,
    /// Number of frames.
    pub frames: usize,
    /// Texture seed.
    pub seed: u64,
    /// Block side as a fraction of the width.
    pub block_frac: f32,
    /// Table depth at the bottom row, metres.
    pub table_near: f32,
    /// Table depth at the top row, metres.
    pub table_far: f32,
    /// Height of the block's top face above the table, metres.
    pub block_height: f32,
}

impl Default for DemoConfig {
    fn default() -> Self {
        Self {
            width: 256,
            height: 256,
            frames: 40,
            seed: 0,
            block_frac: 0.25,
            table_near: 0.8,
            table_far: 1.2,
            block_height: 0.12,
        }
    }
}

/// One frame of the demo with its ground truth.
#[derive(Clone, Debug, PartialEq)]
pub struct DemoFrame {
    /// Camera image.
    pub rgb: Rgb8Image,
    /// Exact depth, metres.
    pub depth: DepthMap,
    /// The block's footprint `[x0, y0, x1, y1]` in pixel coordinates (pixels with
    /// `x0 <= x < x1`, `y0 <= y < y1` show the block).
    pub block: [f32; 4],
}

/// Value noise on a lattice of `cell` pixels, sampled anywhere with smoothstep interpolation.
struct Noise {
    cell: f32,
    nx: usize,
    ny: usize,
    values: Vec<f32>,
}

impl Noise {
    fn new(rng: &mut ChaCha8Rng, width: f32, height: f32, cell: f32) -> Self {
        let nx = (width / cell).ceil() as usize + 2;
        let ny = (height / cell).ceil() as usize + 2;
        let values = (0..nx * ny).map(|_| rng.random::<f32>()).collect();
        Self {
            cell,
            nx,
            ny,
            values,
        }
    }

    fn at(&self, x: f32, y: f32) -> f32 {
        let u = (x / self.cell).clamp(0.0, (self.nx - 2) as f32);
        let v = (y / self.cell).clamp(0.0, (self.ny - 2) as f32);
        let (i, j) = (u.floor() as usize, v.floor() as usize);
        let (i, j) = (i.min(self.nx - 2), j.min(self.ny - 2));
        let s = |t: f32| t * t * (3.0 - 2.0 * t);
        let (fu, fv) = (s(u - i as f32), s(v - j as f32));
        let g = |a: usize, b: usize| self.values[b * self.nx + a];
        let top = g(i, j) + (g(i + 1, j) - g(i, j)) * fu;
        let bottom = g(i, j + 1) + (g(i + 1, j + 1) - g(i, j + 1)) * fu;
        top + (bottom - top) * fv
    }
}

struct Texture(Vec<Noise>);

impl Texture {
    fn new(rng: &mut ChaCha8Rng, w: f32, h: f32, cells: &[f32]) -> Self {
        Self(cells.iter().map(|&c| Noise::new(rng, w, h, c)).collect())
    }

    /// Sum of octaves with weights 1/2, 1/3, 1/6 (in 0..1).
    fn at(&self, x: f32, y: f32) -> f32 {
        let weights = [0.5, 1.0 / 3.0, 1.0 / 6.0];
        self.0
            .iter()
            .zip(weights)
            .map(|(n, wgt)| wgt * n.at(x, y))
            .sum()
    }
}

fn to_u8(v: f32) -> u8 {
    v.round().clamp(0.0, 255.0) as u8
}

/// The block's top-left corner at frame `t` of `n`.
fn block_origin(cfg: &DemoConfig, t: usize) -> [f32; 2] {
    let (w, h) = (cfg.width as f32, cfg.height as f32);
    let s = if cfg.frames > 1 {
        t as f32 / (cfg.frames - 1) as f32
    } else {
        0.0
    };
    [
        w * (0.08 + 0.54 * s),
        h * (0.30 + 0.06 * (std::f32::consts::PI * 2.0 * s).sin()),
    ]
}

/// Generates the demo sequence.
pub fn demo_sequence(cfg: &DemoConfig) -> Result<Vec<DemoFrame>> {
    if cfg.width < 16 || cfg.height < 16 || cfg.frames == 0 {
        return Err(TraceError::Invalid(format!(
            "demo: expected at least 16x16 pixels and 1 frame, got {}x{} and {} frames",
            cfg.width, cfg.height, cfg.frames
        )));
    }
    if !(cfg.block_frac > 0.0 && cfg.block_frac < 0.4) {
        return Err(TraceError::Invalid(format!(
            "demo: block_frac must be within (0, 0.4), got {}",
            cfg.block_frac
        )));
    }
    let valid_depth = cfg.table_near > 0.0
        && cfg.table_far > 0.0
        && cfg.block_height >= 0.0
        && cfg.block_height < cfg.table_near.min(cfg.table_far);
    if !valid_depth {
        return Err(TraceError::Invalid(
            "demo: table depths must be positive and the block lower than the table's depth".into(),
        ));
    }
    let (w, h) = (cfg.width, cfg.height);
    let (wf, hf) = (w as f32, h as f32);
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed);
    let table = Texture::new(&mut rng, wf, hf, &[24.0, 9.0, 4.0]);
    let side = cfg.block_frac * wf;
    let block = Texture::new(&mut rng, side, side, &[10.0, 5.0, 2.5]);
    let table_depth =
        |y: usize| cfg.table_far + (cfg.table_near - cfg.table_far) * (y as f32 / (hf - 1.0));
    let mut out = Vec::with_capacity(cfg.frames);
    for t in 0..cfg.frames {
        let [bx, by] = block_origin(cfg, t);
        let footprint = [bx, by, bx + side, by + side];
        let mut rgb = Rgb8Image::new(w, h);
        let mut depth = DepthMap::filled(w, h, 0.0);
        for y in 0..h {
            for x in 0..w {
                let (xf, yf) = (x as f32, y as f32);
                let on_block = xf >= footprint[0]
                    && xf < footprint[2]
                    && yf >= footprint[1]
                    && yf < footprint[3];
                if on_block {
                    let v = block.at(xf - bx, yf - by);
                    rgb.set_pixel(
                        x,
                        y,
                        [
                            to_u8(40.0 + 90.0 * v),
                            to_u8(60.0 + 120.0 * v),
                            to_u8(120.0 + 135.0 * v),
                        ],
                    );
                    depth.set(x, y, table_depth(y) - cfg.block_height);
                } else {
                    let v = table.at(xf, yf);
                    rgb.set_pixel(
                        x,
                        y,
                        [
                            to_u8(120.0 + 130.0 * v),
                            to_u8(80.0 + 100.0 * v),
                            to_u8(40.0 + 60.0 * v),
                        ],
                    );
                    depth.set(x, y, table_depth(y));
                }
            }
        }
        out.push(DemoFrame {
            rgb,
            depth,
            block: footprint,
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deterministic_and_exact_depth() {
        let cfg = DemoConfig {
            width: 64,
            height: 48,
            frames: 3,
            ..DemoConfig::default()
        };
        let a = demo_sequence(&cfg).unwrap();
        let b = demo_sequence(&cfg).unwrap();
        assert_eq!(a, b);
        let f = &a[0];
        // Bottom-left corner is table at table_near; a block pixel is 0.12 m nearer.
        assert!((f.depth.get(0, 47) - 0.8).abs() < 1e-6);
        assert!((f.depth.get(0, 0) - 1.2).abs() < 1e-6);
        let (x, y) = (f.block[0].ceil() as usize, f.block[1].ceil() as usize);
        let table = 1.2 + (0.8 - 1.2) * (y as f32 / 47.0);
        assert!((f.depth.get(x, y) - (table - 0.12)).abs() < 1e-6);
        assert!(demo_sequence(&DemoConfig { frames: 0, ..cfg }).is_err());
    }
}
