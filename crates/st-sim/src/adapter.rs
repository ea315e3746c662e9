//! SimplerEnv's WidowX post-processing of a policy's raw action, so every policy speaks one action
//! space: raw `[dx, dy, dz, roll, pitch, yaw, open]` (Bridge's: metres, static x-y-z Euler angles,
//! gripper openness 0..1) becomes the environment's `[dx, dy, dz, rx, ry, rz, gripper]` with
//! `action_scale` 1.0, roll/pitch/yaw turned into an axis-angle vector and the gripper
//! `2 * (open > 0.5) - 1` (no sticky gripper), as `python/stvla_client` does for real SimplerEnv.

use nalgebra::Rotation3;
use st_core::Action;

/// The environment action of a raw policy action.
#[must_use]
pub fn env_action(raw: &[f32; 7]) -> Action {
    let r = raw.map(f64::from);
    let axang = Rotation3::from_euler_angles(r[3], r[4], r[5]).scaled_axis();
    let gripper = if r[6] > 0.5 { 1.0 } else { -1.0 };
    Action::from_array([
        raw[0],
        raw[1],
        raw[2],
        axang.x as f32,
        axang.y as f32,
        axang.z as f32,
        gripper,
    ])
}

/// The raw policy action whose [`env_action`] is `a` for a rotation about base z only (what the
/// scripted expert emits): yaw = rz, openness `(gripper + 1) / 2`.
#[must_use]
pub fn raw_action_of_yaw_only(a: &Action) -> [f32; 7] {
    let v = a.to_array();
    [v[0], v[1], v[2], v[3], v[4], v[5], f32::midpoint(v[6], 1.0)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn euler_to_axangle_matches_transforms3d() {
        // python/stvla_client/rotation.py (tested against transforms3d) gives these.
        let a = env_action(&[0.01, 0.02, 0.03, 0.1, -0.2, 0.3, 0.7]).to_array();
        let want = [0.128_923_f32, -0.183_426, 0.308_748];
        for (got, w) in a[3..6].iter().zip(want) {
            assert!((got - w).abs() < 1e-4, "{a:?}");
        }
        assert_eq!(a[6], 1.0);
        assert_eq!(env_action(&[0.0; 7]).to_array()[6], -1.0);
    }

    #[test]
    fn expert_actions_survive_the_round_trip() {
        let a = Action::from_array([0.02, -0.01, 0.0, 0.0, 0.0, 0.25, -1.0]);
        let back = env_action(&raw_action_of_yaw_only(&a)).to_array();
        for (x, y) in back.iter().zip(a.to_array()) {
            assert!((x - y).abs() < 1e-6, "{back:?}");
        }
    }
}
