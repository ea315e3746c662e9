//! Privileged object positions recorded with simulated episodes, for training-only auxiliary
//! targets (issue 23: a policy may learn from privileged state while training, but sees only
//! RGB, depth and the instruction at inference).
//!
//! The simulator's recorder stores, per step, the source and target objects' positions in the
//! robot base frame (metres) as the step metrics [`SOURCE_KEYS`] and [`TARGET_KEYS`], taken at
//! the time of the step's observation. [`object_offsets`] turns them into the auxiliary target
//! of that observation: each object's offset from the TCP (the step's `state[0..3]`), in
//! decimetres so that the values are of order one.
//!
//! ```
//! use st_core::episode::Step;
//! use st_core::{Action, Rgb8Image};
//! use st_data::privileged::{object_offsets, record_object_positions};
//! let mut step = Step::new(Rgb8Image::new(1, 1), Action::from_array([0.0; 7]), [0.3, 0.0, 0.1, 0.0, 0.0, 0.0, 1.0]);
//! assert_eq!(object_offsets(&step), None);
//! record_object_positions(&mut step.metrics, [0.4, 0.1, 0.0], [0.3, -0.1, 0.0]);
//! let o = object_offsets(&step).unwrap();
//! assert!((o[0] - 1.0).abs() < 1e-5 && (o[1] - 1.0).abs() < 1e-5 && (o[2] + 1.0).abs() < 1e-5);
//! ```

use std::collections::BTreeMap;

use st_core::episode::{Metric, Step};

/// Step metrics holding the source object's position in the base frame (metres).
pub const SOURCE_KEYS: [&str; 3] = ["source_base_x", "source_base_y", "source_base_z"];
/// Step metrics holding the target object's position in the base frame (metres).
pub const TARGET_KEYS: [&str; 3] = ["target_base_x", "target_base_y", "target_base_z"];
/// Number of auxiliary values per observation (source then target offset, x y z each).
pub const AUX_DIM: usize = 6;
/// The offsets are divided by this (metres): decimetres.
pub const AUX_SCALE_M: f32 = 0.1;

/// Writes the two objects' base-frame positions (metres) into a step's metrics.
pub fn record_object_positions(
    metrics: &mut BTreeMap<String, Metric>,
    source: [f64; 3],
    target: [f64; 3],
) {
    for (keys, p) in [(SOURCE_KEYS, source), (TARGET_KEYS, target)] {
        for (k, v) in keys.iter().zip(p) {
            metrics.insert((*k).to_string(), Metric::Number(v));
        }
    }
}

/// The auxiliary target of a step: (source - TCP, target - TCP) in the base frame, in
/// decimetres; `None` when the step does not carry the positions (or one is not finite).
#[must_use]
pub fn object_offsets(step: &Step) -> Option<[f32; AUX_DIM]> {
    let mut out = [0f32; AUX_DIM];
    for (j, keys) in [SOURCE_KEYS, TARGET_KEYS].iter().enumerate() {
        for (d, k) in keys.iter().enumerate() {
            let Some(Metric::Number(v)) = step.metrics.get(*k) else {
                return None;
            };
            let o = (*v as f32 - step.state[d]) / AUX_SCALE_M;
            if !o.is_finite() {
                return None;
            }
            out[3 * j + d] = o;
        }
    }
    Some(out)
}
