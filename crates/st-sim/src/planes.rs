//! The polytope PhysX collides with: the planes of its cooked hull's polygons.
//!
//! PhysX's cooking ([`cook`]) keeps polygons, not triangles: adjacent faces within 3 degrees merge
//! when every point stays within the plane tolerance of the merged plane, and each polygon gets
//! PhysX's plane through its vertices' centroid. Its contact generation measures separations to
//! those planes, and a merged polygon's vertices lie up to the tolerance off its plane, so the
//! surface PhysX collides with is not the hull of its cooked vertices: on the sink's drainboard,
//! under the eggplant's resting vertex at the unlock of episode 2, PhysX's plane lies 0.313 mm
//! below the vertex where the hull's facet is 0.095 mm below it (and rapier, merging facets
//! within 1.5 degrees and keeping one facet's normal, put the vertex 0.008 mm into it). With these
//! polytopes for the scenery the eggplant rolls over in episode 2 as the reference's does.

use rapier3d::math::Vector;
use rapier3d::parry::transformation::try_convex_hull;

use crate::cooking::cook;
use crate::math::V3;

/// The vertices of the polytope bounded by the planes of PhysX's polygons of the hull of
/// `points` ([`cook`]), or the points themselves when PhysX's cooking is not reproduced for them.
#[must_use]
pub fn plane_polytope(points: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let Some(hull) = cook(points) else {
        return points.to_vec();
    };
    let planes: Vec<(V3, f64)> = hull
        .polygons
        .iter()
        .map(|(p, _)| {
            let n = V3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
            (n, -f64::from(p[3]))
        })
        .collect();
    let inside = hull
        .vertices
        .iter()
        .map(|v| V3::new(f64::from(v[0]), f64::from(v[1]), f64::from(v[2])))
        .sum::<V3>()
        / hull.vertices.len().max(1) as f64;
    intersect(&planes, &inside).unwrap_or_else(|| points.to_vec())
}

/// The vertices of `{x : n . x <= d}` over `planes`, through the dual: plane `(n, d)` (with
/// `d - n . c > 0` from the interior point `c`) maps to the dual point `n / (d - n . c)`; each facet
/// `m . y = 1` of the dual points' hull is the vertex `c + m`.
fn intersect(planes: &[(V3, f64)], c: &V3) -> Option<Vec<[f32; 3]>> {
    let mut dual = Vec::with_capacity(planes.len());
    for (n, d) in planes {
        let h = d - n.dot(c);
        if h <= 0.0 {
            return None;
        }
        dual.push(n / h);
    }
    let dual_pts: Vec<Vector> = dual
        .iter()
        .map(|y| Vector::new(y.x as f32, y.y as f32, y.z as f32))
        .collect();
    let (dual_verts, dual_tris) = try_convex_hull(&dual_pts).ok()?;
    // The hull's vertices are copies of the dual points: back to their f64 values.
    let exact: Vec<V3> = dual_verts
        .iter()
        .map(|q| {
            dual_pts.iter().position(|d| d == q).map_or(
                V3::new(f64::from(q.x), f64::from(q.y), f64::from(q.z)),
                |j| dual[j],
            )
        })
        .collect();
    let mut out: Vec<V3> = Vec::new();
    for t in dual_tris {
        let [a, b, e] = t.map(|i| exact[i as usize]);
        let m = nalgebra::Matrix3::from_rows(&[a.transpose(), b.transpose(), e.transpose()]);
        let Some(inv) = m.try_inverse() else {
            continue;
        };
        let x = c + inv * V3::new(1.0, 1.0, 1.0);
        if out.iter().all(|q| (q - x).norm() > 1e-7) {
            out.push(x);
        }
    }
    (out.len() >= 4).then(|| {
        out.iter()
            .map(|p| [p.x as f32, p.y as f32, p.z as f32])
            .collect()
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn box_points(lo: [f32; 3], hi: [f32; 3]) -> Vec<[f32; 3]> {
        let mut pts = Vec::new();
        for &x in &[lo[0], hi[0]] {
            for &y in &[lo[1], hi[1]] {
                for &z in &[lo[2], hi[2]] {
                    pts.push([x, y, z]);
                }
            }
        }
        pts
    }

    fn near(a: [f32; 3], b: [f32; 3]) -> bool {
        (0..3).all(|k| (a[k] - b[k]).abs() < 1e-6)
    }

    #[test]
    fn a_box_is_its_own_polytope() {
        let pts = box_points([-0.01, -0.02, 0.0], [0.01, 0.02, 0.03]);
        let out = plane_polytope(&pts);
        assert_eq!(out.len(), 8, "{out:?}");
        assert!(out.iter().all(|p| pts.iter().any(|q| near(*p, *q))));
    }

    #[test]
    fn a_shallow_roof_becomes_one_plane_through_its_corners_centroid() {
        // A 10 x 10 cm slab whose top is two triangles 1 degree apart (two opposite corners
        // raised 0.62 mm): PhysX merges them into one polygon; its plane passes through the four
        // corners' centroid, 0.31 mm below the raised corners and above the others.
        let mut pts = box_points([0.0, 0.0, 0.0], [0.1, 0.1, 0.01]);
        let lift = 0.1 * 2f32.sqrt() / 2.0 * 0.5f32.to_radians().tan();
        for p in &mut pts {
            if p[2] > 0.0 && ((p[0] == 0.0) == (p[1] == 0.0)) {
                p[2] += lift;
            }
        }
        let out = plane_polytope(&pts);
        let top: Vec<&[f32; 3]> = out.iter().filter(|p| p[2] > 0.005).collect();
        assert_eq!(top.len(), 4, "{out:?}");
        let mean = top.iter().map(|p| p[2]).sum::<f32>() / 4.0;
        let expect = 0.01 + lift / 2.0;
        assert!((mean - expect).abs() < 1e-6, "{mean} vs {expect}");
        let v = |p: &[f32; 3]| V3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]));
        let n = (v(top[1]) - v(top[0]))
            .cross(&(v(top[2]) - v(top[0])))
            .normalize();
        let off_plane = n.dot(&(v(top[3]) - v(top[0])));
        assert!(off_plane.abs() < 1e-7, "top not planar: {off_plane}");
        assert!(
            top.iter().all(|p| (p[2] - expect).abs() <= 0.51 * lift),
            "{top:?}"
        );
    }

    #[test]
    fn a_sharp_roof_keeps_both_facets() {
        let mut pts = box_points([0.0, 0.0, 0.0], [0.1, 0.1, 0.01]);
        pts.push([0.05, 0.05, 0.02]);
        let out = plane_polytope(&pts);
        assert!(out.iter().any(|p| near(*p, [0.05, 0.05, 0.02])), "{out:?}");
        assert_eq!(out.len(), 9);
    }
}
