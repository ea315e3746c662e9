//! Mass properties of a convex-compound shape, integrated and diagonalised in f64.
//!
//! parry (0.31) diagonalises the inertia tensor in f32 with an absolute threshold (`1e-20` on
//! squared cross products of the tensor's columns) below which it takes the x axis as the first
//! principal axis. A 20 g eggplant's tensor (entries about 5e-6 kg m^2) falls below it: its
//! principal frame came out as the mesh axes, where PhysX's (and the exact one) tilts the long
//! axis 8.6 degrees; the spoon's four small pieces got wrong frames before they were summed, and
//! its moment about the long axis came out 13 % low. Objects therefore get the mass properties
//! computed here.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion};
use rapier3d::math::{Rotation, Vector};
use rapier3d::prelude::{MassProperties, SharedShape};

use crate::math::V3;

/// Mass (kg), centre of mass and inertia tensor about it (kg m^2), in the shape's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct Inertia {
    /// Mass.
    pub mass: f64,
    /// Centre of mass.
    pub com: V3,
    /// Inertia tensor about the centre of mass.
    pub tensor: Matrix3<f64>,
}

impl Inertia {
    /// Principal moments (ascending) and the rotation whose columns are the principal axes.
    #[must_use]
    pub fn principal(&self) -> (V3, Rotation3<f64>) {
        let eig = self.tensor.symmetric_eigen();
        let mut order = [0usize, 1, 2];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let moments = V3::new(
            eig.eigenvalues[order[0]],
            eig.eigenvalues[order[1]],
            eig.eigenvalues[order[2]],
        );
        let mut axes = Matrix3::from_columns(&[
            eig.eigenvectors.column(order[0]).into_owned(),
            eig.eigenvectors.column(order[1]).into_owned(),
            eig.eigenvectors.column(order[2]).into_owned(),
        ]);
        if axes.determinant() < 0.0 {
            axes.set_column(2, &(-axes.column(2)));
        }
        (moments, Rotation3::from_matrix(&axes))
    }

    /// As rapier's mass properties (principal moments and frame).
    #[must_use]
    pub fn to_rapier(&self) -> MassProperties {
        let (moments, axes) = self.principal();
        let q = UnitQuaternion::from_rotation_matrix(&axes);
        let v = |p: V3| Vector::new(p.x as f32, p.y as f32, p.z as f32);
        MassProperties::with_principal_inertia_frame(
            v(self.com),
            self.mass as f32,
            v(moments),
            Rotation::from_xyzw(q.i as f32, q.j as f32, q.k as f32, q.w as f32).normalize(),
        )
    }
}

/// rapier's mass properties of `shape` at `density` (kg/m^3): [`inertia`]'s, or parry's where the
/// shape is not made of convex polyhedra.
#[must_use]
pub fn mass_properties(shape: &SharedShape, density: f64) -> MassProperties {
    inertia(shape, density).map_or_else(|| shape.mass_properties(density as f32), |i| i.to_rapier())
}

/// The mass properties of `shape` (a convex polyhedron or a compound of them, as
/// [`crate::physics::compound_shape`] builds) at `density` (kg/m^3); `None` for other shapes or
/// no volume.
#[must_use]
pub fn inertia(shape: &SharedShape, density: f64) -> Option<Inertia> {
    let parts: Vec<&SharedShape> = match shape.as_compound() {
        Some(c) => c.shapes().iter().map(|(_, s)| s).collect(),
        None => vec![shape],
    };
    let (mut volume, mut first, mut second) = (0.0, V3::zeros(), Matrix3::zeros());
    for part in parts {
        let (points, faces) = part.as_convex_polyhedron()?.to_trimesh();
        let p = |i: u32| {
            let v = points[i as usize];
            V3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z))
        };
        // Tetrahedra from the origin to each face (divergence theorem); the sign of the
        // part's total volume fixes the faces' orientation.
        let (mut vol, mut f, mut s) = (0.0, V3::zeros(), Matrix3::zeros());
        for t in &faces {
            let (a, b, c) = (p(t[0]), p(t[1]), p(t[2]));
            let v = a.dot(&b.cross(&c)) / 6.0;
            let sum = a + b + c;
            vol += v;
            f += sum * (v / 4.0);
            s +=
                (a * a.transpose() + b * b.transpose() + c * c.transpose() + sum * sum.transpose())
                    * (v / 20.0);
        }
        let sign = vol.signum();
        volume += sign * vol;
        first += f * sign;
        second += s * sign;
    }
    if volume <= 0.0 {
        return None;
    }
    let mass = density * volume;
    let com = first / volume;
    // Second moment about the centre of mass, then the inertia tensor tr(S) I - S.
    let s = (second - com * com.transpose() * volume) * density;
    let tensor = Matrix3::identity() * s.trace() - s;
    Some(Inertia { mass, com, tensor })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::physics::compound_shape;

    fn box_points(half: [f32; 3], centre: [f32; 3], rot: &Rotation3<f64>) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        for sx in [-1.0, 1.0] {
            for sy in [-1.0, 1.0] {
                for sz in [-1.0, 1.0] {
                    let p = rot
                        * V3::new(
                            f64::from(sx * half[0]),
                            f64::from(sy * half[1]),
                            f64::from(sz * half[2]),
                        );
                    pts.push([
                        p.x as f32 + centre[0],
                        p.y as f32 + centre[1],
                        p.z as f32 + centre[2],
                    ]);
                }
            }
        }
        pts
    }

    #[test]
    fn a_small_tilted_box_keeps_its_principal_axes() {
        // An eggplant-sized box (78 x 37 x 38 mm, 21 g), its long axis tilted 8.6 degrees about
        // y: the exact moments and the tilt, where parry's f32 solver returns the x axis (at
        // twice the density it finds the tilt).
        let rot = Rotation3::from_axis_angle(&V3::y_axis(), 8.6f64.to_radians());
        let half = [0.039f32, 0.0185, 0.019];
        let shape = compound_shape(&[box_points(half, [0.001, 0.0, 0.0], &rot)], false).unwrap();
        let inertia = inertia(&shape, 200.0).unwrap();
        let (a, b, c) = (0.078f64, 0.037, 0.038);
        let m = 200.0 * a * b * c;
        assert!((inertia.mass - m).abs() < 1e-6 * m, "{}", inertia.mass);
        assert!((inertia.com - V3::new(0.001, 0.0, 0.0)).norm() < 1e-7);
        let (moments, axes) = inertia.principal();
        // Ascending: about the long axis, then about z (a, b), then about y (a, c).
        let exact = [
            m * (b * b + c * c),
            m * (a * a + b * b),
            m * (a * a + c * c),
        ]
        .map(|v| v / 12.0);
        for (got, want) in moments.iter().zip(exact) {
            assert!((got - want).abs() < 1e-4 * want, "{moments:?} vs {exact:?}");
        }
        let long = axes * V3::x();
        let angle = long.dot(&(rot * V3::x())).abs().acos().to_degrees();
        assert!(angle < 0.01, "long axis {angle} degrees off");
        let parry = shape.mass_properties(200.0);
        assert!(
            (f64::from(parry.principal_inertia().x) - exact[0]).abs() < 1e-3 * exact[0],
            "parry's moments are right, only its frame is not"
        );
    }

    #[test]
    fn two_pieces_add_by_the_parallel_axis_theorem() {
        let id = Rotation3::identity();
        let half = [0.01f32, 0.005, 0.002];
        let pieces = [
            box_points(half, [-0.03, 0.0, 0.0], &id),
            box_points(half, [0.03, 0.0, 0.0], &id),
        ];
        let shape = compound_shape(&pieces, false).unwrap();
        let inertia = inertia(&shape, 1000.0).unwrap();
        let (a, b, c) = (0.02f64, 0.01, 0.004);
        let m = 1000.0 * a * b * c;
        assert!((inertia.mass - 2.0 * m).abs() < 1e-6 * m);
        let iy = 2.0 * (m * (a * a + c * c) / 12.0 + m * 0.03 * 0.03);
        assert!(
            (inertia.tensor[(1, 1)] - iy).abs() < 1e-4 * iy,
            "{}",
            inertia.tensor
        );
        assert!(inertia.tensor[(0, 1)].abs() < 1e-12);
    }
}
