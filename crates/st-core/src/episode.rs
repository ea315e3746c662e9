//! One recorded episode: what a robot (or the simulator) saw and did, step by step.
//!
//! An [`Episode`] is a plain container, the unit of the episode store in `st_data::store` and of
//! RLDS episodes read by `st_data::rlds`. Per-step data lives in [`Step`]s, one per control step,
//! in order. How to record one:
//!
//! ```
//! use st_core::episode::{Episode, EpisodeMeta, Step};
//! use st_core::{Action, Rgb8Image};
//! let mut ep = Episode::new("put carrot on plate", EpisodeMeta {
//!     task: "widowx_carrot_on_plate".into(),
//!     episode_id: "0".into(),
//!     seed: Some(0),
//!     source: "st-sim".into(),
//!     ..EpisodeMeta::default()
//! });
//! for t in 0..3 {
//!     let mut step = Step::new(Rgb8Image::new(4, 4), Action::from_array([0.0; 7]), [0.0; 7]);
//!     step.metrics.insert("is_success".into(), (t == 2).into());
//!     ep.push(step);
//! }
//! assert_eq!(ep.len(), 3);
//! assert!(ep.check().is_ok());
//! ```
//!
//! Conventions: `state` is the 7-D end-effector state `[x, y, z, roll, pitch, yaw, gripper]` (as
//! Bridge stores it); `action` is the command issued *at* that step (Bridge: the first action of
//! an episode is all zeros). Depth, when given, is metric (metres) and aligned with `rgb`.

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::{Action, DepthMap, Intrinsics, Pose, Rgb8Image};

/// A per-step metric value: a number or a flag (e.g. `"is_success": true`, `"reward": 0.5`).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Metric {
    /// A flag.
    Bool(bool),
    /// A number.
    Number(f64),
}

impl From<bool> for Metric {
    fn from(v: bool) -> Self {
        Metric::Bool(v)
    }
}

impl From<f64> for Metric {
    fn from(v: f64) -> Self {
        Metric::Number(v)
    }
}

impl Metric {
    /// The value as a number (`true` is 1, `false` 0).
    #[must_use]
    pub fn as_f64(self) -> f64 {
        match self {
            Metric::Bool(b) => f64::from(u8::from(b)),
            Metric::Number(x) => x,
        }
    }
}

/// One control step of an episode.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// Camera image of this step.
    pub rgb: Rgb8Image,
    /// Metric depth aligned with `rgb`, when recorded.
    pub depth: Option<DepthMap>,
    /// The action issued at this step.
    pub action: Action,
    /// The 7-D end-effector state `[x, y, z, roll, pitch, yaw, gripper]` at this step.
    pub state: [f32; 7],
    /// Per-step metrics and flags (sorted by name), e.g. `is_first`, `is_last`, `reward`.
    pub metrics: BTreeMap<String, Metric>,
}

impl Step {
    /// A step with no depth and no metrics.
    #[must_use]
    pub fn new(rgb: Rgb8Image, action: Action, state: [f32; 7]) -> Self {
        Self {
            rgb,
            depth: None,
            action,
            state,
            metrics: BTreeMap::new(),
        }
    }
}

/// Who recorded an episode and under which settings.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMeta {
    /// Task name (e.g. a SimplerEnv task id), empty when unknown.
    #[serde(default)]
    pub task: String,
    /// Episode id within its source (Bridge: `episode_metadata/episode_id`).
    #[serde(default)]
    pub episode_id: String,
    /// Seed that produced the episode, for simulated episodes.
    #[serde(default)]
    pub seed: Option<u64>,
    /// Where it came from: `st-sim`, `bridge_dataset`, a file path, ...
    #[serde(default)]
    pub source: String,
    /// Original file path (Bridge: `episode_metadata/file_path`), empty when none.
    #[serde(default)]
    pub file_path: String,
    /// Free-form extra key/values (sorted).
    #[serde(default)]
    pub extra: BTreeMap<String, String>,
}

/// A whole episode: the instruction, the steps, the camera and metadata.
#[derive(Clone, Debug, PartialEq)]
pub struct Episode {
    /// Natural-language instruction.
    pub instruction: String,
    /// The steps, in time order.
    pub steps: Vec<Step>,
    /// Intrinsics of the step images, when known.
    pub intrinsics: Option<Intrinsics>,
    /// Camera pose in the world (camera-to-world), when known and fixed.
    pub camera_pose: Option<Pose>,
    /// Episode-level metrics (e.g. final success), sorted by name.
    pub metrics: BTreeMap<String, Metric>,
    /// Metadata.
    pub meta: EpisodeMeta,
}

impl Episode {
    /// An empty episode.
    #[must_use]
    pub fn new(instruction: impl Into<String>, meta: EpisodeMeta) -> Self {
        Self {
            instruction: instruction.into(),
            steps: Vec::new(),
            intrinsics: None,
            camera_pose: None,
            metrics: BTreeMap::new(),
            meta,
        }
    }

    /// Appends a step.
    pub fn push(&mut self, step: Step) {
        self.steps.push(step);
    }

    /// Number of steps.
    #[must_use]
    pub fn len(&self) -> usize {
        self.steps.len()
    }

    /// Whether the episode has no steps.
    #[must_use]
    pub fn is_empty(&self) -> bool {
        self.steps.is_empty()
    }

    /// The actions as flat 7-vectors.
    #[must_use]
    pub fn actions(&self) -> Vec<[f32; 7]> {
        self.steps.iter().map(|s| s.action.to_array()).collect()
    }

    /// The states as 7-vectors.
    #[must_use]
    pub fn states(&self) -> Vec<[f32; 7]> {
        self.steps.iter().map(|s| s.state).collect()
    }

    /// Checks consistency: every frame has the size of the first, depth (where present) matches
    /// the frame size, and actions and states are finite.
    pub fn check(&self) -> Result<()> {
        let Some(first) = self.steps.first() else {
            return Ok(());
        };
        let (w, h) = (first.rgb.width, first.rgb.height);
        for (t, s) in self.steps.iter().enumerate() {
            if (s.rgb.width, s.rgb.height) != (w, h) {
                return Err(CoreError::Invalid(format!(
                    "episode step {t}: rgb is {}x{}, expected {w}x{h} like step 0",
                    s.rgb.width, s.rgb.height
                )));
            }
            if let Some(d) = &s.depth {
                if (d.width, d.height) != (w, h) {
                    return Err(CoreError::Invalid(format!(
                        "episode step {t}: depth is {}x{}, expected {w}x{h} like the rgb",
                        d.width, d.height
                    )));
                }
            }
            if !s.action.is_finite() || !s.state.iter().all(|v| v.is_finite()) {
                return Err(CoreError::Invalid(format!(
                    "episode step {t}: action or state is not finite"
                )));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn check_finds_size_mismatch() {
        let mut ep = Episode::new("x", EpisodeMeta::default());
        ep.push(Step::new(Rgb8Image::new(2, 2), Action::default(), [0.0; 7]));
        ep.push(Step::new(Rgb8Image::new(3, 2), Action::default(), [0.0; 7]));
        let e = ep.check().unwrap_err().to_string();
        assert!(e.contains("step 1"), "{e}");
    }
}
