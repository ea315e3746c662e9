//! Any policy's actions passed through a checkpoint's action grid: normalised with its
//! statistics, turned into its three action tokens, decoded to the bins' midpoints and
//! un-normalised, as an ST-VLA checkpoint's own predictions are. Wrapping the scripted expert
//! measures what the grid alone costs: the success a model could reach if it always predicted
//! the expert's token.

use std::path::Path;

use st_model::action_tokenizer::{normalize, unnormalize, ActionTokenizer};
use st_model::processor::{ActionStats, ProcessorConfig};

use crate::error::{PolicyError, Result};
use crate::policy::{ActionChunk, Policy, PolicyMetadata, PolicyObservation};

/// A checkpoint's action grid and statistics, applied to single actions.
#[derive(Clone, Debug)]
pub struct ActionGrid {
    tokenizer: ActionTokenizer,
    stats: ActionStats,
    name: String,
}

impl ActionGrid {
    /// The grid of the checkpoint in `dir` (its `processor_config.json`), with the statistics of
    /// `unnorm_key` (default: the only key, else `bridge_orig/1.0.0`).
    pub fn from_checkpoint(dir: &Path, unnorm_key: Option<&str>) -> Result<Self> {
        let path = dir.join("processor_config.json");
        let processor =
            ProcessorConfig::from_file(&path).map_err(|e| PolicyError::Setup(e.to_string()))?;
        let key = unnorm_key.map_or_else(|| processor.default_unnorm_key(), str::to_owned);
        let stats = processor
            .stats(&key)
            .map_err(|e| PolicyError::Setup(format!("{}: {e}", path.display())))?
            .clone();
        Ok(Self {
            tokenizer: ActionTokenizer::new(&processor.bin_policy, 0),
            stats,
            name: dir.display().to_string(),
        })
    }

    /// `a` as the checkpoint would emit it: the midpoints of the bins `a` falls in.
    #[must_use]
    pub fn quantize(&self, a: &[f32; 7]) -> [f32; 7] {
        let n = normalize(&a.map(f64::from), &self.stats);
        let (decoded, _) = self.tokenizer.decode(self.tokenizer.encode(&n));
        unnormalize(&decoded, &self.stats).map(|v| v as f32)
    }
}

/// A policy whose every action is quantised by an [`ActionGrid`].
pub struct QuantizedPolicy {
    inner: Box<dyn Policy>,
    grid: ActionGrid,
}

impl QuantizedPolicy {
    /// Wraps `inner`.
    #[must_use]
    pub fn new(inner: Box<dyn Policy>, grid: ActionGrid) -> Self {
        Self { inner, grid }
    }
}

impl Policy for QuantizedPolicy {
    fn metadata(&self) -> PolicyMetadata {
        let mut m = self.inner.metadata();
        m.policy = format!("{} quantised by {}", m.policy, self.grid.name);
        m
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    fn infer(&mut self, obs: &PolicyObservation) -> Result<ActionChunk> {
        let chunk = self.inner.infer(obs)?;
        Ok(ActionChunk {
            actions: chunk
                .actions
                .iter()
                .map(|a| self.grid.quantize(a))
                .collect(),
        })
    }

    fn last_traces(&self) -> &[st_traces::Trace] {
        self.inner.last_traces()
    }

    fn set_cancel(&mut self, cancel: crate::policy::CancelFlag) {
        self.inner.set_cancel(cancel);
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, reason = "tests")]

    use super::*;
    use crate::ReplayPolicy;

    fn default_checkpoint() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../../checkpoints/default")
    }

    fn default_grid() -> ActionGrid {
        ActionGrid::from_checkpoint(&default_checkpoint(), None).unwrap()
    }

    #[test]
    fn quantised_actions_are_bin_midpoints_and_stay_put() {
        let grid = default_grid();
        let a = [0.004, -0.002, 0.003, 0.01, -0.02, 0.03, 0.7];
        let q = grid.quantize(&a);
        assert_ne!(q, a, "the grid moves an arbitrary action");
        assert_eq!(q[6], 1.0, "gripper >= 0.5 is open");
        for (x, y) in q.iter().zip(&a).take(6) {
            assert!((x - y).abs() < 0.02, "{q:?} vs {a:?}");
        }
        // A midpoint falls in its own bin.
        let qq = grid.quantize(&q);
        for (x, y) in qq.iter().zip(&q) {
            assert!((x - y).abs() < 1e-6, "{qq:?} vs {q:?}");
        }
    }

    #[test]
    fn the_wrapper_quantises_every_action_and_names_the_grid() {
        let grid = default_grid();
        let actions = vec![[0.004, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0; 7]];
        let inner = ReplayPolicy::new(actions.clone(), 2).unwrap();
        let mut p = QuantizedPolicy::new(Box::new(inner), grid.clone());
        let obs = PolicyObservation::new(st_core::Rgb8Image::new(4, 4), "put carrot on plate");
        let out = p.infer(&obs).unwrap().actions;
        let want: Vec<[f32; 7]> = actions.iter().map(|a| grid.quantize(a)).collect();
        assert_eq!(out, want);
        assert!(p.metadata().policy.contains("quantised by"));
        let e = ActionGrid::from_checkpoint(Path::new("/nonexistent"), None).unwrap_err();
        assert!(e.to_string().contains("processor_config.json"), "{e}");
        let e = ActionGrid::from_checkpoint(&default_checkpoint(), Some("nope")).unwrap_err();
        assert!(e.to_string().contains("nope"), "{e}");
    }
}
