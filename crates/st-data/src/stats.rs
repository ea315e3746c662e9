//! Normalisation statistics per action dimension, in the JSON shape of SpatialVLA's
//! `statistics` entry (`processor_config.json`):
//! `{"NAME": {"action": {"mean", "std", "max", "min", "q01", "q99", "mask"}, "num_transitions",
//! "num_trajectories"}}`.
//!
//! Quantiles use linear interpolation between order statistics (NumPy's default
//! `np.quantile`); `std` is the population standard deviation (`ddof = 0`), as Octo computes
//! them. `mask` says which dimensions are normalised: all but the gripper by default.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::error::{DataError, Result};

/// Statistics of one 7-D quantity.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DimStats {
    /// Mean per dimension.
    pub mean: Vec<f64>,
    /// Population standard deviation per dimension.
    pub std: Vec<f64>,
    /// Maximum per dimension.
    pub max: Vec<f64>,
    /// Minimum per dimension.
    pub min: Vec<f64>,
    /// 1 % quantile per dimension.
    pub q01: Vec<f64>,
    /// 99 % quantile per dimension.
    pub q99: Vec<f64>,
    /// Which dimensions are normalised.
    pub mask: Vec<bool>,
}

/// One dataset's entry of the `statistics` map.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DatasetStats {
    /// Action statistics.
    pub action: DimStats,
    /// Number of transitions (targets) counted.
    pub num_transitions: u64,
    /// Number of episodes counted.
    pub num_trajectories: u64,
}

/// Accumulates 7-D vectors, then computes [`DimStats`].
#[derive(Clone, Debug, Default)]
pub struct StatsAccumulator {
    columns: [Vec<f64>; 7],
    trajectories: u64,
}

/// NumPy's default (linear) quantile of sorted values.
#[must_use]
pub fn quantile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let pos = q * (sorted.len() - 1) as f64;
    let lo = pos.floor() as usize;
    let hi = pos.ceil() as usize;
    let frac = pos - lo as f64;
    sorted[lo] + (sorted[hi] - sorted[lo]) * frac
}

impl StatsAccumulator {
    /// An empty accumulator.
    #[must_use]
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds the targets of one episode.
    pub fn add_episode(&mut self, actions: &[[f32; 7]]) {
        self.trajectories += 1;
        for a in actions {
            for (col, &v) in self.columns.iter_mut().zip(a) {
                col.push(f64::from(v));
            }
        }
    }

    /// Number of vectors added.
    #[must_use]
    pub fn transitions(&self) -> usize {
        self.columns[0].len()
    }

    /// The statistics, with `mask` (`None`: all dimensions but the last).
    pub fn finish(&self, mask: Option<[bool; 7]>) -> Result<DatasetStats> {
        let n = self.transitions();
        if n == 0 {
            return Err(DataError::Invalid(
                "statistics: no transitions to compute them from".into(),
            ));
        }
        let mut s = DimStats {
            mean: Vec::new(),
            std: Vec::new(),
            max: Vec::new(),
            min: Vec::new(),
            q01: Vec::new(),
            q99: Vec::new(),
            mask: mask
                .unwrap_or([true, true, true, true, true, true, false])
                .to_vec(),
        };
        for col in &self.columns {
            let mean = col.iter().sum::<f64>() / n as f64;
            let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n as f64;
            let mut sorted = col.clone();
            sorted.sort_by(f64::total_cmp);
            s.mean.push(mean);
            s.std.push(var.sqrt());
            s.min.push(sorted[0]);
            s.max.push(sorted[n - 1]);
            s.q01.push(quantile_sorted(&sorted, 0.01));
            s.q99.push(quantile_sorted(&sorted, 0.99));
        }
        Ok(DatasetStats {
            action: s,
            num_transitions: n as u64,
            num_trajectories: self.trajectories,
        })
    }
}

/// Writes `{name: stats}` as JSON, atomically.
pub fn write_statistics(path: &Path, name: &str, stats: &DatasetStats) -> Result<()> {
    let mut map = BTreeMap::new();
    map.insert(name.to_string(), stats.clone());
    Ok(st_core::json::write_json(path, &map)?)
}

/// Reads a `statistics` JSON map (`{name: {action: ...}}`), as [`write_statistics`] writes it
/// and as SpatialVLA's `processor_config.json` holds it under `statistics`.
pub fn read_statistics(path: &Path) -> Result<BTreeMap<String, DatasetStats>> {
    let map: BTreeMap<String, DatasetStats> = st_core::json::read_json(path)?;
    for (k, v) in &map {
        let a = &v.action;
        for (field, len) in [
            ("mean", a.mean.len()),
            ("std", a.std.len()),
            ("max", a.max.len()),
            ("min", a.min.len()),
            ("q01", a.q01.len()),
            ("q99", a.q99.len()),
            ("mask", a.mask.len()),
        ] {
            if len != 7 {
                return Err(DataError::json(
                    path,
                    format!("`{k}.action.{field}` has {len} values, expected 7"),
                ));
            }
        }
    }
    Ok(map)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_match_numpy_linear() {
        // np.quantile([1, 2, 3, 4], 0.01) = 1.03, 0.99 -> 3.97
        let s = [1.0, 2.0, 3.0, 4.0];
        assert!((quantile_sorted(&s, 0.01) - 1.03).abs() < 1e-12);
        assert!((quantile_sorted(&s, 0.99) - 3.97).abs() < 1e-12);
        assert_eq!(quantile_sorted(&[5.0], 0.5), 5.0);
    }

    #[test]
    fn round_trip_and_shape() {
        let mut acc = StatsAccumulator::new();
        acc.add_episode(&[[1.0; 7], [3.0; 7]]);
        let s = acc.finish(None).unwrap();
        assert_eq!(s.action.mean, vec![2.0; 7]);
        assert_eq!(s.action.std, vec![1.0; 7]);
        assert!(!s.action.mask[6]);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("s.json");
        write_statistics(&p, "mine", &s).unwrap();
        let back = read_statistics(&p).unwrap();
        assert_eq!(back["mine"], s);
        assert!(StatsAccumulator::new().finish(None).is_err());
    }

    #[test]
    fn reads_spatialvla_excerpt_shape() {
        let Some(p) = st_testutil::shared_spec("spatialvla_processor_excerpt.json") else {
            return;
        };
        let v: serde_json::Value = serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap();
        let entry = v["statistics_excerpt"]["bridge_orig/1.0.0"].clone();
        let s: DatasetStats = serde_json::from_value(entry).unwrap();
        assert_eq!(s.num_trajectories, 60064);
        assert_eq!(
            s.action.mask,
            vec![true, true, true, true, true, true, false]
        );
    }
}
