//! The chunk ensembler used at evaluation (SimplerEnv's `ActionEnsembler`, temperature -0.8):
//! keep the last `horizon` predicted chunks; for the current step take each stored chunk's
//! prediction for it, weight them `exp(-temp * k)` with k = 0 for the oldest, normalise, and
//! return the weighted mean (about 0.58 / 0.26 / 0.12 / 0.05 from newest to oldest).

use std::collections::VecDeque;

use crate::error::{ModelError, Result};

/// Ensembles overlapping action chunks.
#[derive(Debug, Clone)]
pub struct ChunkEnsembler {
    horizon: usize,
    temperature: f64,
    history: VecDeque<Vec<[f64; 7]>>,
}

impl ChunkEnsembler {
    /// An ensembler over chunks of `horizon` actions with `temperature` (SpatialVLA: -0.8).
    #[must_use]
    pub fn new(horizon: usize, temperature: f64) -> Self {
        Self {
            horizon: horizon.max(1),
            temperature,
            history: VecDeque::new(),
        }
    }

    /// SpatialVLA's setting: horizon 4, temperature -0.8.
    #[must_use]
    pub fn spatialvla() -> Self {
        Self::new(4, -0.8)
    }

    /// Forgets all chunks (new episode).
    pub fn reset(&mut self) {
        self.history.clear();
    }

    /// Adds the chunk predicted at this step and returns the action to execute now.
    pub fn step(&mut self, chunk: &[[f64; 7]]) -> Result<[f64; 7]> {
        if chunk.len() < self.horizon {
            return Err(ModelError::Action(format!(
                "ensembler: chunk of {} actions, expected {}",
                chunk.len(),
                self.horizon
            )));
        }
        self.history.push_back(chunk[..self.horizon].to_vec());
        while self.history.len() > self.horizon {
            self.history.pop_front();
        }
        let n = self.history.len();
        let weights: Vec<f64> = (0..n)
            .map(|k| (-self.temperature * k as f64).exp())
            .collect();
        let total: f64 = weights.iter().sum();
        let mut out = [0f64; 7];
        // The oldest stored chunk (k = 0) was predicted n-1 steps ago: its entry n-1 is for now.
        for (k, (w, c)) in weights.iter().zip(self.history.iter()).enumerate() {
            let a = &c[n - 1 - k];
            for (o, v) in out.iter_mut().zip(a.iter()) {
                *o += w / total * v;
            }
        }
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_and_chunk_entries_match_the_spec() {
        let mut e = ChunkEnsembler::spatialvla();
        // The chunk predicted at step s holds 1 + i in dim s of its entry i (zeros elsewhere):
        // the output's dim s is that chunk's weight times 1 + the entry it was taken from.
        let chunk_at = |s: usize| -> Vec<[f64; 7]> {
            (0..4)
                .map(|i| {
                    let mut a = [0f64; 7];
                    a[s] = 1.0 + i as f64;
                    a
                })
                .collect()
        };
        let w = |k: usize, n: usize| {
            let ws: Vec<f64> = (0..n).map(|j| (0.8 * j as f64).exp()).collect();
            ws[k] / ws.iter().sum::<f64>()
        };
        for step in 0..6 {
            let out = e.step(&chunk_at(step % 7)).unwrap();
            let n = (step + 1).min(4);
            for (k, s) in (step + 1 - n..=step).enumerate() {
                // Stored chunk k (0 = oldest) was predicted at step s: its entry step - s is now.
                let want = w(k, n) * (1.0 + (step - s) as f64);
                assert!(
                    (out[s % 7] - want).abs() < 1e-12,
                    "step {step}: dim {s}: {out:?}"
                );
            }
        }
        // SpatialVLA's weights, newest to oldest.
        let full: Vec<f64> = (0..4).rev().map(|k| w(k, 4)).collect();
        for (a, b) in full.iter().zip([0.574, 0.258, 0.116, 0.052]) {
            assert!((a - b).abs() < 2e-3, "{full:?}");
        }
        assert!(e.step(&[[0.0; 7]; 2]).is_err());
    }
}
