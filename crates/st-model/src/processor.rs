//! `processor_config.json` of a SpatialVLA checkpoint: the action grids (`bin_policy`), chunk
//! size, per-dataset camera intrinsics and action statistics.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{ModelError, Result};
use st_core::json::read_json;

/// Bin boundaries of the spherical translation grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TranslationBins {
    /// Polar-angle boundaries in [0, pi].
    pub theta_bins: Vec<f64>,
    /// Azimuth boundaries in [-pi, pi].
    pub phi_bins: Vec<f64>,
    /// Radius boundaries in [0, sqrt 3].
    pub r_bins: Vec<f64>,
}

/// Bin boundaries of the rotation grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RotationBins {
    /// Roll boundaries in [-1, 1].
    pub roll_bins: Vec<f64>,
    /// Pitch boundaries in [-1, 1].
    pub pitch_bins: Vec<f64>,
    /// Yaw boundaries in [-1, 1].
    pub yaw_bins: Vec<f64>,
}

/// The adaptive action grids as shipped.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BinPolicy {
    /// Translation grid.
    pub translation: TranslationBins,
    /// Rotation grid.
    pub rotation: RotationBins,
}

/// Camera intrinsics of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct IntrinsicEntry {
    /// Image height the matrix refers to.
    pub height: usize,
    /// Image width the matrix refers to.
    pub width: usize,
    /// 3x3 pinhole matrix.
    pub intrinsic: [[f64; 3]; 3],
}

impl IntrinsicEntry {
    /// The matrix scaled to an `out_w` x `out_h` input (row 0 by out_w/width, row 1 by
    /// out_h/height), as SpatialVLAProcessor does.
    #[must_use]
    pub fn scaled(&self, out_w: usize, out_h: usize) -> [[f64; 3]; 3] {
        let mut k = self.intrinsic;
        let (sx, sy) = (
            out_w as f64 / self.width as f64,
            out_h as f64 / self.height as f64,
        );
        for v in &mut k[0] {
            *v *= sx;
        }
        for v in &mut k[1] {
            *v *= sy;
        }
        k
    }
}

/// Action statistics of a dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ActionStats {
    /// 1% quantiles.
    pub q01: Vec<f64>,
    /// 99% quantiles.
    pub q99: Vec<f64>,
    /// Which dims are normalised (absent: the first 6).
    #[serde(default)]
    pub mask: Option<Vec<bool>>,
}

/// Statistics of one dataset.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DatasetStats {
    /// Action statistics.
    pub action: ActionStats,
}

fn d_chunk() -> usize {
    4
}

/// The parts of `processor_config.json` the runtime uses.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ProcessorConfig {
    /// Actions per predicted chunk.
    #[serde(default = "d_chunk")]
    pub action_chunk_size: usize,
    /// The action grids.
    pub bin_policy: BinPolicy,
    /// Intrinsics per dataset key (and `default`).
    #[serde(default)]
    pub intrinsic_config: BTreeMap<String, IntrinsicEntry>,
    /// Statistics per dataset key (`unnorm_key`).
    #[serde(default)]
    pub statistics: BTreeMap<String, DatasetStats>,
}

impl ProcessorConfig {
    /// Reads and checks a `processor_config.json`.
    pub fn from_file(path: &Path) -> Result<Self> {
        let cfg: Self = read_json(path)?;
        let bad = |key: &str, msg: String| ModelError::Json {
            path: path.to_path_buf(),
            key: key.to_string(),
            message: msg,
        };
        let t = &cfg.bin_policy.translation;
        let r = &cfg.bin_policy.rotation;
        for (key, b) in [
            ("bin_policy.translation.theta_bins", &t.theta_bins),
            ("bin_policy.translation.phi_bins", &t.phi_bins),
            ("bin_policy.translation.r_bins", &t.r_bins),
            ("bin_policy.rotation.roll_bins", &r.roll_bins),
            ("bin_policy.rotation.pitch_bins", &r.pitch_bins),
            ("bin_policy.rotation.yaw_bins", &r.yaw_bins),
        ] {
            if b.len() < 2 || b.windows(2).any(|w| w[0] > w[1]) {
                return Err(bad(
                    key,
                    "expected at least 2 non-decreasing boundaries".into(),
                ));
            }
        }
        for (name, s) in &cfg.statistics {
            if s.action.q01.len() != s.action.q99.len() || s.action.q01.len() < 6 {
                return Err(bad(
                    &format!("statistics.{name}.action"),
                    "q01 and q99 must have the same length (at least 6)".into(),
                ));
            }
        }
        Ok(cfg)
    }

    /// The statistics key to use when none is named: the only one, else `bridge_orig/1.0.0`.
    #[must_use]
    pub fn default_unnorm_key(&self) -> String {
        match (self.statistics.len(), self.statistics.keys().next()) {
            (1, Some(k)) => k.clone(),
            _ => "bridge_orig/1.0.0".to_owned(),
        }
    }

    /// The statistics for `unnorm_key`; an unknown key is an error listing the known ones.
    pub fn stats(&self, unnorm_key: &str) -> Result<&ActionStats> {
        self.statistics
            .get(unnorm_key)
            .map(|s| &s.action)
            .ok_or_else(|| {
                ModelError::Action(format!(
                    "unnorm_key `{unnorm_key}` not in processor_config statistics (known: {})",
                    self.statistics
                        .keys()
                        .cloned()
                        .collect::<Vec<_>>()
                        .join(", ")
                ))
            })
    }
}
