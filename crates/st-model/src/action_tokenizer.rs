//! SpatialVLA's adaptive action grids (upstream `action_tokenizer.py`, `SpatialActionTokenizer`):
//! each 7-D normalised action becomes 3 ids — a spherical translation bin
//! (theta x phi x r), a rotation bin (roll x pitch x yaw) and a gripper id — and back to bin
//! midpoints. Boundaries come from `bin_policy`, never recomputed. Also the quantile
//! (un)normalisation with a dataset's q01/q99.

use crate::error::{ModelError, Result};
use crate::processor::{ActionStats, BinPolicy};

/// Encodes and decodes actions on the shipped grids.
#[derive(Debug, Clone)]
pub struct ActionTokenizer {
    bins: BinPolicy,
    /// First action id (`action_token_begin_idx`).
    pub begin: u32,
    n_theta: usize,
    n_phi: usize,
    n_r: usize,
    n_roll: usize,
    n_pitch: usize,
    n_yaw: usize,
}

/// One decoded chunk.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedChunk {
    /// Normalised actions (translation and rotation in [-1, 1], gripper 0 or 1).
    pub actions: Vec<[f64; 7]>,
    /// Ids that were outside their slot's group and were clipped into it.
    pub clipped: usize,
}

/// `np.digitize(x, bins)` with `right=False`: the number of boundaries `<= x`.
#[must_use]
pub fn digitize(x: f64, bins: &[f64]) -> usize {
    bins.partition_point(|&b| b <= x)
}

fn midpoint(bins: &[f64], i: usize) -> f64 {
    0.5 * (bins[i] + bins[i + 1])
}

impl ActionTokenizer {
    /// A tokenizer over `bins` whose first action id is `begin`.
    #[must_use]
    pub fn new(bins: &BinPolicy, begin: u32) -> Self {
        let t = &bins.translation;
        let r = &bins.rotation;
        Self {
            n_theta: t.theta_bins.len() - 1,
            n_phi: t.phi_bins.len() - 1,
            n_r: t.r_bins.len() - 1,
            n_roll: r.roll_bins.len() - 1,
            n_pitch: r.pitch_bins.len() - 1,
            n_yaw: r.yaw_bins.len() - 1,
            bins: bins.clone(),
            begin,
        }
    }

    fn n_trans(&self) -> usize {
        self.n_theta * self.n_phi * self.n_r
    }
    fn n_rot(&self) -> usize {
        self.n_roll * self.n_pitch * self.n_yaw
    }

    /// Total number of action ids (translation + rotation + 2 gripper).
    #[must_use]
    pub fn vocab(&self) -> usize {
        self.n_trans() + self.n_rot() + 2
    }

    /// The 3 ids of one normalised action.
    #[must_use]
    pub fn encode(&self, a: &[f64; 7]) -> [u32; 3] {
        let t = &self.bins.translation;
        let [theta, phi, r, ..] = crate::bins::grid_coordinates(a);
        let inner = |b: &[f64], v: f64| digitize(v, &b[1..b.len() - 1]);
        let ti = inner(&t.theta_bins, theta);
        let pi = inner(&t.phi_bins, phi);
        let ri = inner(&t.r_bins, r);
        let trans = ti * self.n_phi * self.n_r + pi * self.n_r + ri;
        let rb = &self.bins.rotation;
        let rot_i = |b: &[f64], n: usize, v: f64| {
            (digitize(v, b) as i64 - 1).clamp(0, n as i64 - 1) as usize
        };
        let roll = rot_i(&rb.roll_bins, self.n_roll, a[3]);
        let pitch = rot_i(&rb.pitch_bins, self.n_pitch, a[4]);
        let yaw = rot_i(&rb.yaw_bins, self.n_yaw, a[5]);
        let rot = roll * self.n_pitch * self.n_yaw + pitch * self.n_yaw + yaw;
        let grip = usize::from(a[6] >= 0.5);
        let b = self.begin as usize;
        [
            (b + trans) as u32,
            (b + self.n_trans() + rot) as u32,
            (b + self.n_trans() + self.n_rot() + grip) as u32,
        ]
    }

    /// Decodes one triple of ids to bin midpoints; ids outside their slot's group are clipped
    /// into it (the second value says whether any was).
    #[must_use]
    pub fn decode(&self, ids: [u32; 3]) -> ([f64; 7], usize) {
        let b = i64::from(self.begin);
        let mut clipped = 0;
        let mut slot = |id: u32, lo: usize, n: usize| -> usize {
            let rel = i64::from(id) - b - lo as i64;
            if rel < 0 || rel >= n as i64 {
                clipped += 1;
            }
            rel.clamp(0, n as i64 - 1) as usize
        };
        let trans = slot(ids[0], 0, self.n_trans());
        let rot = slot(ids[1], self.n_trans(), self.n_rot());
        let grip = slot(ids[2], self.n_trans() + self.n_rot(), 2);
        let t = &self.bins.translation;
        let (ti, rest) = (
            trans / (self.n_phi * self.n_r),
            trans % (self.n_phi * self.n_r),
        );
        let (pi, ri) = (rest / self.n_r, rest % self.n_r);
        let theta = midpoint(&t.theta_bins, ti);
        let phi = midpoint(&t.phi_bins, pi);
        let r = midpoint(&t.r_bins, ri);
        let x = (r * theta.sin() * phi.cos()).clamp(-1.0, 1.0);
        let y = (r * theta.sin() * phi.sin()).clamp(-1.0, 1.0);
        let z = (r * theta.cos()).clamp(-1.0, 1.0);
        let rb = &self.bins.rotation;
        let (roll_i, rest) = (
            rot / (self.n_pitch * self.n_yaw),
            rot % (self.n_pitch * self.n_yaw),
        );
        let (pitch_i, yaw_i) = (rest / self.n_yaw, rest % self.n_yaw);
        (
            [
                x,
                y,
                z,
                midpoint(&rb.roll_bins, roll_i),
                midpoint(&rb.pitch_bins, pitch_i),
                midpoint(&rb.yaw_bins, yaw_i),
                grip as f64,
            ],
            clipped,
        )
    }

    /// Decodes a chunk of `3 * chunk` ids (extra ids are ignored; too few is an error).
    pub fn decode_chunk(&self, ids: &[u32], chunk: usize) -> Result<DecodedChunk> {
        if ids.len() < 3 * chunk {
            return Err(ModelError::Action(format!(
                "expected at least {} action ids for a chunk of {chunk}, got {}",
                3 * chunk,
                ids.len()
            )));
        }
        let mut actions = Vec::with_capacity(chunk);
        let mut clipped = 0;
        for c in ids[..3 * chunk].chunks_exact(3) {
            let (a, n) = self.decode([c[0], c[1], c[2]]);
            actions.push(a);
            clipped += n;
        }
        Ok(DecodedChunk { actions, clipped })
    }
}

fn is_normalised(stats: &ActionStats, i: usize) -> bool {
    match &stats.mask {
        Some(m) => m.get(i).copied().unwrap_or(false),
        None => i < 6,
    }
}

/// `clip(2 (a - q01) / (q99 - q01 + 1e-8) - 1, -1, 1)` on the masked dims.
#[must_use]
pub fn normalize(a: &[f64; 7], stats: &ActionStats) -> [f64; 7] {
    let mut out = *a;
    for (i, v) in out.iter_mut().enumerate() {
        if is_normalised(stats, i) {
            let (lo, hi) = (stats.q01[i], stats.q99[i]);
            *v = (2.0 * (*v - lo) / (hi - lo + 1e-8) - 1.0).clamp(-1.0, 1.0);
        }
    }
    out
}

/// `0.5 (a_n + 1)(q99 - q01) + q01` on the masked dims.
#[must_use]
pub fn unnormalize(a: &[f64; 7], stats: &ActionStats) -> [f64; 7] {
    let mut out = *a;
    for (i, v) in out.iter_mut().enumerate() {
        if is_normalised(stats, i) {
            let (lo, hi) = (stats.q01[i], stats.q99[i]);
            *v = 0.5 * (*v + 1.0) * (hi - lo) + lo;
        }
    }
    out
}
