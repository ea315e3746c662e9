//! Camera intrinsics and rigid poses.

use serde::{Deserialize, Serialize};

/// Pinhole intrinsics in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Focal length along x.
    pub fx: f32,
    /// Focal length along y.
    pub fy: f32,
    /// Principal point x.
    pub cx: f32,
    /// Principal point y.
    pub cy: f32,
}

impl Intrinsics {
    /// Intrinsics from focal lengths and principal point.
    #[must_use]
    pub fn new(fx: f32, fy: f32, cx: f32, cy: f32) -> Self {
        Self { fx, fy, cx, cy }
    }

    /// The intrinsics of the same camera after resizing the image by `sx` horizontally and `sy`
    /// vertically (as SpatialVLA's processor scales them to the model's input size).
    #[must_use]
    pub fn scaled(self, sx: f32, sy: f32) -> Self {
        Self {
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: self.cx * sx,
            cy: self.cy * sy,
        }
    }

    /// The 3x3 matrix `K`, row-major.
    #[must_use]
    pub fn matrix(&self) -> [[f32; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }
}

/// A rigid pose: position in metres and orientation as a unit quaternion `[w, x, y, z]`
/// (SAPIEN's and SimplerEnv's order).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Position in metres.
    pub p: [f64; 3],
    /// Orientation quaternion `[w, x, y, z]`.
    pub q: [f64; 4],
}

impl Pose {
    /// The identity pose.
    pub const IDENTITY: Self = Self {
        p: [0.0; 3],
        q: [1.0, 0.0, 0.0, 0.0],
    };
}

impl Default for Pose {
    fn default() -> Self {
        Self::IDENTITY
    }
}
