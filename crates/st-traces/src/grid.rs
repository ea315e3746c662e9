//! Query points on a regular grid with CoTracker's margin.
//!
//! The layout is CoTracker's `get_points_on_a_grid`: `size x size` points, row-major (rows of
//! constant `y`, top to bottom, `x` increasing within a row), `x` spaced evenly from `margin` to
//! `width - margin` and `y` from `margin` to `height - margin` (both ends included), with the
//! margin `width / 64` by default. A grid of size 1 is the single point `(width / 2, height / 2)`.

use crate::error::{Result, TraceError};

/// Where the grid of query points lies.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GridConfig {
    /// Points per side (the grid has `size * size` points); TraceVLA and the paper use 30.
    pub size: usize,
    /// Margin in pixels from the image edges; `None` means CoTracker's `width / 64`.
    pub margin: Option<f32>,
}

impl Default for GridConfig {
    fn default() -> Self {
        Self {
            size: 30,
            margin: None,
        }
    }
}

impl GridConfig {
    /// The margin in pixels for an image of the given width.
    #[must_use]
    pub fn margin_for(&self, width: usize) -> f32 {
        self.margin.unwrap_or(width as f32 / 64.0)
    }

    /// Checks that the grid fits an image of `width x height`: a finite, non-negative margin that
    /// leaves room for the points.
    pub fn validate(&self, width: usize, height: usize) -> Result<()> {
        let m = self.margin_for(width);
        if !m.is_finite() || m < 0.0 {
            return Err(TraceError::Invalid(format!(
                "grid margin: expected a finite value >= 0 px, got {m}"
            )));
        }
        if 2.0 * m > width as f32 || 2.0 * m > height as f32 {
            return Err(TraceError::Invalid(format!(
                "grid margin: {m} px on each side does not fit a {width}x{height} image"
            )));
        }
        Ok(())
    }
}

/// The `cfg.size * cfg.size` grid points `[x, y]` over an image of `width x height`, row-major.
#[must_use]
pub fn grid_queries(width: usize, height: usize, cfg: &GridConfig) -> Vec<[f32; 2]> {
    let n = cfg.size;
    if n == 0 {
        return Vec::new();
    }
    let (w, h) = (width as f32, height as f32);
    if n == 1 {
        return vec![[w / 2.0, h / 2.0]];
    }
    let m = cfg.margin_for(width);
    let xs = linspace(m, w - m, n);
    let ys = linspace(m, h - m, n);
    ys.iter()
        .flat_map(|&y| xs.iter().map(move |&x| [x, y]))
        .collect()
}

/// `n >= 2` evenly spaced values from `a` to `b` inclusive (as `torch.linspace`).
fn linspace(a: f32, b: f32, n: usize) -> Vec<f32> {
    let step = (b - a) / (n - 1) as f32;
    (0..n)
        .map(|i| if i == n - 1 { b } else { a + step * i as f32 })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_grid_is_30x30_with_width_over_64_margin() {
        let q = grid_queries(256, 256, &GridConfig::default());
        assert_eq!(q.len(), 900);
        assert_eq!(q[0], [4.0, 4.0]);
        assert_eq!(q[29], [252.0, 4.0]);
        assert_eq!(q[899], [252.0, 252.0]);
        // row-major: y constant within a row, x increasing
        assert!(q[..30].iter().all(|p| p[1] == 4.0));
        assert!(q[..30].windows(2).all(|w| w[1][0] > w[0][0]));
        assert!((q[1][0] - (4.0 + 248.0 / 29.0)).abs() < 1e-4);
    }

    #[test]
    fn margin_uses_width_for_both_axes() {
        let q = grid_queries(640, 480, &GridConfig::default());
        assert_eq!(q[0], [10.0, 10.0]);
        assert_eq!(q[899], [630.0, 470.0]);
    }

    #[test]
    fn explicit_margin_and_small_sizes() {
        let cfg = GridConfig {
            size: 3,
            margin: Some(0.0),
        };
        let q = grid_queries(10, 20, &cfg);
        assert_eq!(
            q,
            vec![
                [0.0, 0.0],
                [5.0, 0.0],
                [10.0, 0.0],
                [0.0, 10.0],
                [5.0, 10.0],
                [10.0, 10.0],
                [0.0, 20.0],
                [5.0, 20.0],
                [10.0, 20.0]
            ]
        );
        let one = GridConfig {
            size: 1,
            margin: None,
        };
        assert_eq!(grid_queries(10, 20, &one), vec![[5.0, 10.0]]);
        let zero = GridConfig {
            size: 0,
            margin: None,
        };
        assert!(grid_queries(10, 20, &zero).is_empty());
    }

    #[test]
    fn validate_rejects_bad_margins() {
        let bad = GridConfig {
            size: 30,
            margin: Some(-1.0),
        };
        assert!(bad
            .validate(64, 64)
            .unwrap_err()
            .to_string()
            .contains("grid margin"));
        let big = GridConfig {
            size: 30,
            margin: Some(40.0),
        };
        assert!(big.validate(64, 64).is_err());
        let nan = GridConfig {
            size: 30,
            margin: Some(f32::NAN),
        };
        assert!(nan.validate(64, 64).is_err());
        assert!(GridConfig::default().validate(64, 64).is_ok());
    }
}
