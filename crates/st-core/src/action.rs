//! The 7-D end-effector action.

use serde::{Deserialize, Serialize};

/// A 7-D end-effector action: translation delta (m), rotation delta (axis-angle or roll-pitch-yaw,
/// rad, as the consumer states) and an absolute gripper command (1 open, 0 closed for WidowX).
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Action {
    /// `[dx, dy, dz]` in metres.
    pub translation: [f32; 3],
    /// `[rx, ry, rz]` in radians.
    pub rotation: [f32; 3],
    /// Gripper command.
    pub gripper: f32,
}

impl Action {
    /// From the flat 7-vector `[x, y, z, rx, ry, rz, gripper]`.
    #[must_use]
    pub fn from_array(a: [f32; 7]) -> Self {
        Self {
            translation: [a[0], a[1], a[2]],
            rotation: [a[3], a[4], a[5]],
            gripper: a[6],
        }
    }

    /// The flat 7-vector `[x, y, z, rx, ry, rz, gripper]`.
    #[must_use]
    pub fn to_array(&self) -> [f32; 7] {
        let [x, y, z] = self.translation;
        let [rx, ry, rz] = self.rotation;
        [x, y, z, rx, ry, rz, self.gripper]
    }

    /// Whether every component is finite.
    #[must_use]
    pub fn is_finite(&self) -> bool {
        self.to_array().iter().all(|v| v.is_finite())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn array_round_trip() {
        let a = [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0];
        assert_eq!(Action::from_array(a).to_array(), a);
        assert!(!Action::from_array([f32::NAN; 7]).is_finite());
    }
}
