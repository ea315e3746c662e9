//! The observation of one control step.

use crate::{DepthMap, Intrinsics, Pose, Rgb8Image};

/// What a policy sees at one control step.
#[derive(Clone, Debug)]
pub struct Observation {
    /// Camera image.
    pub rgb: Rgb8Image,
    /// Metric depth aligned with `rgb`, when the source has it.
    pub depth: Option<DepthMap>,
    /// Intrinsics of `rgb`.
    pub intrinsics: Intrinsics,
    /// Camera pose in the world (camera-to-world), when known.
    pub camera_pose: Option<Pose>,
    /// Natural-language instruction.
    pub instruction: String,
}
