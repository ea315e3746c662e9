//! Rigid-body math in f64 (nalgebra) and conversions to `st_core::Pose` (wxyz quaternions).

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};

/// A rigid transform.
pub type Iso = Isometry3<f64>;
/// A 3-vector.
pub type V3 = Vector3<f64>;
/// A unit quaternion.
pub type Quat = UnitQuaternion<f64>;

/// Builds a transform from a position and a `[w, x, y, z]` quaternion.
#[must_use]
pub fn iso_from(p: [f64; 3], q_wxyz: [f64; 4]) -> Iso {
    let q = Quat::from_quaternion(Quaternion::new(q_wxyz[0], q_wxyz[1], q_wxyz[2], q_wxyz[3]));
    Isometry3::from_parts(Translation3::new(p[0], p[1], p[2]), q)
}

/// A transform from a translation and roll-pitch-yaw (URDF convention: R = Rz(y) Ry(p) Rx(r)).
#[must_use]
pub fn iso_xyz_rpy(xyz: [f64; 3], rpy: [f64; 3]) -> Iso {
    Isometry3::from_parts(
        Translation3::new(xyz[0], xyz[1], xyz[2]),
        Quat::from_euler_angles(rpy[0], rpy[1], rpy[2]),
    )
}

/// A pure yaw rotation about world z.
#[must_use]
pub fn yaw(angle: f64) -> Quat {
    Quat::from_axis_angle(&V3::z_axis(), angle)
}

/// The `[w, x, y, z]` components of a rotation.
#[must_use]
pub fn wxyz(q: &Quat) -> [f64; 4] {
    [q.w, q.i, q.j, q.k]
}

/// Converts to the shared pose type.
#[must_use]
pub fn to_pose(iso: &Iso) -> st_core::Pose {
    let t = iso.translation.vector;
    st_core::Pose {
        p: [t.x, t.y, t.z],
        q: wxyz(&iso.rotation),
    }
}

/// Converts from the shared pose type.
#[must_use]
pub fn from_pose(p: &st_core::Pose) -> Iso {
    iso_from(p.p, p.q)
}

/// The pose as SimplerEnv's 7-vector `[x, y, z, qw, qx, qy, qz]`.
#[must_use]
pub fn pose7(iso: &Iso) -> [f64; 7] {
    let t = iso.translation.vector;
    let q = iso.rotation;
    [t.x, t.y, t.z, q.w, q.i, q.j, q.k]
}

/// Reads SimplerEnv's 7-vector `[x, y, z, qw, qx, qy, qz]`.
#[must_use]
pub fn from_pose7(v: &[f64; 7]) -> Iso {
    iso_from([v[0], v[1], v[2]], [v[3], v[4], v[5], v[6]])
}

/// The rotation-vector (axis * angle) of a rotation.
#[must_use]
pub fn rotvec(q: &Quat) -> V3 {
    q.scaled_axis()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pose7_round_trip() {
        let iso = iso_xyz_rpy([0.1, 0.2, 0.3], [0.3, -0.2, 1.0]);
        let back = from_pose7(&pose7(&iso));
        assert!((back.translation.vector - iso.translation.vector).norm() < 1e-12);
        assert!(back.rotation.angle_to(&iso.rotation) < 1e-9);
    }

    #[test]
    fn urdf_rpy_order() {
        // URDF rpy is fixed-axis roll then pitch then yaw: Rz(y) * Ry(p) * Rx(r).
        let q = Quat::from_euler_angles(0.1, 0.2, 0.3);
        let expect = Quat::from_axis_angle(&V3::z_axis(), 0.3)
            * Quat::from_axis_angle(&V3::y_axis(), 0.2)
            * Quat::from_axis_angle(&V3::x_axis(), 0.1);
        assert!(q.angle_to(&expect) < 1e-12);
    }
}
