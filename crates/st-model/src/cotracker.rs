//! CoTracker3 behind the [`PointTracker`] trait of `st-core`, as upstream's `CoTrackerPredictor`
//! runs the offline model: the clip is resized to the model resolution (bilinear,
//! `align_corners=True`), the queries are scaled by `(res - 1) / (size - 1)`, a 6x6 support grid
//! on frame 0 is appended, the model runs 6 refinements, and the tracks are scaled back. A point
//! is visible where `vis * conf > 0.6`; the query point itself is set to its query position and
//! visible on frame 0.
//!
//! ```no_run
//! use st_model::cotracker::CoTrackerTracker;
//! use st_model::models::cotracker3::CoTrackerConfig;
//! let tracker = CoTrackerTracker::load(
//!     std::path::Path::new("scaled_offline.safetensors"),
//!     &CoTrackerConfig::offline(),
//! )
//! .unwrap();
//! ```

use std::path::Path;

use candle_core::{Device, Tensor};
use st_core::tracker::{PointTracker, TrackError, Tracks};
use st_core::Rgb8Image;

use crate::error::{ModelError, Result};
use crate::models::cotracker3::{resize_bilinear_align_corners, CoTracker3, CoTrackerConfig};

/// Upstream predictor's refinement count.
pub const PREDICTOR_ITERS: usize = 6;
/// Upstream predictor's visibility threshold on `vis * conf`.
pub const VISIBILITY_THRESHOLD: f32 = 0.6;
/// Upstream predictor's support grid (points per side) added to explicit queries.
pub const SUPPORT_GRID_SIZE: usize = 6;

/// Positions `[T][N]` in pixels and `vis * conf` scores `[T][N]` of tracked queries.
pub type QueryTracks = (Vec<Vec<[f32; 2]>>, Vec<Vec<f32>>);

/// The CoTracker3 offline model as a window-mode point tracker.
#[derive(Clone, Debug)]
pub struct CoTrackerTracker {
    model: CoTracker3,
    iters: usize,
    support_grid: usize,
}

/// CoTracker's `get_points_on_a_grid(size, (height, width))`: `(x, y)` points, row-major,
/// with margin `width / 64`.
#[must_use]
pub fn points_on_a_grid(size: usize, height: f32, width: f32) -> Vec<[f32; 2]> {
    if size == 0 {
        return Vec::new();
    }
    if size == 1 {
        return vec![[width / 2.0, height / 2.0]];
    }
    let margin = width / 64.0;
    let lin = |lo: f32, hi: f32, i: usize| lo + (hi - lo) * i as f32 / (size - 1) as f32;
    let mut out = Vec::with_capacity(size * size);
    for i in 0..size {
        for j in 0..size {
            out.push([
                lin(margin, width - margin, j),
                lin(margin, height - margin, i),
            ]);
        }
    }
    out
}

impl CoTrackerTracker {
    /// A tracker over a built model, with the predictor's 6 refinements and 6x6 support grid.
    #[must_use]
    pub fn new(model: CoTracker3) -> Self {
        Self {
            model,
            iters: PREDICTOR_ITERS,
            support_grid: SUPPORT_GRID_SIZE,
        }
    }

    /// Loads converted weights (`stvla model convert-cotracker`) on the CPU.
    pub fn load(weights: &Path, cfg: &CoTrackerConfig) -> Result<Self> {
        Ok(Self::new(CoTracker3::load(weights, cfg, &Device::Cpu)?))
    }

    /// Loads converted offline-model weights for videos resized to `resolution` (H, W).
    pub fn load_offline(weights: &Path, resolution: (usize, usize)) -> Result<Self> {
        let cfg = CoTrackerConfig {
            model_resolution: resolution,
            ..CoTrackerConfig::offline()
        };
        Self::load(weights, &cfg)
    }

    /// Sets the number of refinements (upstream predictor: 6).
    #[must_use]
    pub fn with_iters(mut self, iters: usize) -> Self {
        self.iters = iters;
        self
    }

    /// Sets the support grid size (0: none; upstream predictor: 6).
    #[must_use]
    pub fn with_support_grid(mut self, size: usize) -> Self {
        self.support_grid = size;
        self
    }

    /// The model.
    #[must_use]
    pub fn model(&self) -> &CoTracker3 {
        &self.model
    }

    /// Tracks `queries` (`(t, x, y)` in pixels of `frames`) through the clip: positions `[T][N]`
    /// in pixels of `frames`, and `vis * conf` `[T][N]`.
    pub fn track_queries(
        &self,
        frames: &[&Rgb8Image],
        queries: &[[f32; 3]],
    ) -> Result<QueryTracks> {
        let cfg = self.model.config();
        let input = |message: String| ModelError::Input {
            name: "frames".into(),
            message,
        };
        let first = frames
            .first()
            .ok_or_else(|| input("expected at least one frame".into()))?;
        let (w, h) = (first.width, first.height);
        if w < 2 || h < 2 {
            return Err(input(format!("frames of {w}x{h} are too small")));
        }
        if frames.len() > cfg.window_len {
            return Err(input(format!(
                "{} frames is more than the model's window of {}",
                frames.len(),
                cfg.window_len
            )));
        }
        let t = frames.len();
        let mut data = Vec::with_capacity(t * 3 * w * h);
        for (i, f) in frames.iter().enumerate() {
            if f.width != w || f.height != h || f.data.len() != w * h * 3 {
                return Err(input(format!(
                    "frame {i} is {}x{}, expected {w}x{h} like frame 0",
                    f.width, f.height
                )));
            }
            for c in 0..3 {
                data.extend(f.data.iter().skip(c).step_by(3).map(|&v| f32::from(v)));
            }
        }
        let (rh, rw) = cfg.model_resolution;
        let video = Tensor::from_vec(data, (t, 3, h, w), &Device::Cpu)?;
        let video = resize_bilinear_align_corners(&video, rh, rw)?;
        let sx = (rw as f32 - 1.0) / (w as f32 - 1.0);
        let sy = (rh as f32 - 1.0) / (h as f32 - 1.0);
        let mut q: Vec<[f32; 3]> = queries
            .iter()
            .map(|p| [p[0], p[1] * sx, p[2] * sy])
            .collect();
        q.extend(
            points_on_a_grid(self.support_grid, rh as f32, rw as f32)
                .into_iter()
                .map(|p| [0.0, p[0], p[1]]),
        );
        let out = self.model.forward(&video, &q, self.iters)?;
        let coords = out.coords.to_vec3::<f32>()?;
        let vis = out.vis.to_vec2::<f32>()?;
        let conf = out.conf.to_vec2::<f32>()?;
        let n = queries.len();
        let mut pos = vec![vec![[0f32; 2]; n]; t];
        let mut score = vec![vec![0f32; n]; t];
        for ti in 0..t {
            for qi in 0..n {
                let c = &coords[ti][qi];
                pos[ti][qi] = [c[0] / sx, c[1] / sy];
                score[ti][qi] = vis[ti][qi] * conf[ti][qi];
            }
        }
        // The query point itself, as the predictor overwrites it.
        for (qi, p) in queries.iter().enumerate() {
            let tq = (p[0].max(0.0) as usize).min(t - 1);
            pos[tq][qi] = [p[1], p[2]];
            score[tq][qi] = 1.0;
        }
        Ok((pos, score))
    }
}

impl PointTracker for CoTrackerTracker {
    fn name(&self) -> &str {
        "cotracker3"
    }

    fn track(
        &mut self,
        frames: &[&Rgb8Image],
        queries: &[[f32; 2]],
    ) -> std::result::Result<Tracks, TrackError> {
        let q: Vec<[f32; 3]> = queries.iter().map(|p| [0.0, p[0], p[1]]).collect();
        let (pos, score) = self
            .track_queries(frames, &q)
            .map_err(|e| TrackError::Failed {
                tracker: "cotracker3".into(),
                message: e.to_string(),
            })?;
        let t = pos.len();
        let points = (0..queries.len())
            .map(|qi| (0..t).map(|ti| pos[ti][qi]).collect())
            .collect();
        let visible = (0..queries.len())
            .map(|qi| {
                (0..t)
                    .map(|ti| score[ti][qi] > VISIBILITY_THRESHOLD)
                    .collect()
            })
            .collect();
        Ok(Tracks { points, visible })
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests")]
    use super::*;
    use crate::models::cotracker3::formula_weights;

    #[test]
    fn grid_is_cotrackers_get_points_on_a_grid() {
        // size 6 on (96, 128): margin 128/64 = 2, x in [2, 126], y in [2, 94], row-major.
        let g = points_on_a_grid(6, 96.0, 128.0);
        assert_eq!(g.len(), 36);
        let close =
            |a: [f32; 2], b: [f32; 2]| (a[0] - b[0]).abs() < 1e-5 && (a[1] - b[1]).abs() < 1e-5;
        assert!(close(g[0], [2.0, 2.0]));
        assert!(close(g[1], [26.8, 2.0]), "{:?}", g[1]);
        assert!(close(g[5], [126.0, 2.0]));
        assert!(close(g[6], [2.0, 20.4]), "{:?}", g[6]);
        assert!(close(g[35], [126.0, 94.0]));
        assert_eq!(points_on_a_grid(1, 96.0, 128.0), vec![[64.0, 48.0]]);
    }

    #[test]
    fn tracker_scales_back_and_checks_input() {
        let cfg = CoTrackerConfig::fixture();
        let dev = Device::Cpu;
        let model =
            CoTracker3::from_tensors(&cfg, formula_weights(&cfg, &dev).unwrap(), &dev).unwrap();
        let mut tracker = CoTrackerTracker::new(model).with_iters(2);
        let frames: Vec<Rgb8Image> = (0..3)
            .map(|t| {
                let mut img = Rgb8Image::new(40, 30);
                for (i, v) in img.data.iter_mut().enumerate() {
                    *v = ((i * 7 + t * 13) % 251) as u8;
                }
                img
            })
            .collect();
        let refs: Vec<&Rgb8Image> = frames.iter().collect();
        let tracks = tracker.track(&refs, &[[5.0, 6.0], [30.5, 20.25]]).unwrap();
        assert_eq!(tracks.len(), 2);
        assert_eq!(tracks.num_frames(), 3);
        // Frame 0 is the query itself, visible; later frames are estimates in frame pixels.
        assert_eq!(tracks.points[1][0], [30.5, 20.25]);
        assert!(tracks.visible[0][0] && tracks.visible[1][0]);
        for p in tracks.points.iter().flatten() {
            assert!(p[0].is_finite() && p[1].is_finite());
            assert!(
                (-20.0..60.0).contains(&p[0]) && (-20.0..50.0).contains(&p[1]),
                "{p:?}"
            );
        }
        // Deterministic.
        assert_eq!(
            tracker.track(&refs, &[[5.0, 6.0], [30.5, 20.25]]).unwrap(),
            tracks
        );

        let small = Rgb8Image::new(20, 30);
        let e = tracker
            .track(&[&frames[0], &small], &[[1.0, 1.0]])
            .unwrap_err()
            .to_string();
        assert!(e.contains("frame 1 is 20x30, expected 40x30"), "{e}");
        let many: Vec<&Rgb8Image> = (0..61).map(|_| &frames[0]).collect();
        let e = tracker.track(&many, &[[1.0, 1.0]]).unwrap_err().to_string();
        assert!(e.contains("61 frames") && e.contains("cotracker3"), "{e}");
    }
}
