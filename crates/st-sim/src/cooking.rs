//! PhysX's convex cooking of a collision piece, as SimplerEnv's SAPIEN cooks every one.
//!
//! PhysX does not collide with the convex hull of a piece's points but with its quickhull cooked
//! at `PxCookingParams::planeTolerance` (0.7 mm): starting from a tetrahedron of extreme points,
//! the point farthest outside the hull so far is added while one lies more than the tolerance
//! outside; the rest are dropped. PhysX 4.1 (SAPIEN 2.2.2) cooks the eggplant's 257 hull
//! vertices to 110 (this module: 112), the sink's 9534 (82 pieces) to 1537: flat facets where
//! the full hull has a fine rocker, which decides where the eggplant comes to rest (settled
//! 1.2-2.1 mm from the reference with the full hull, 0.2-0.5 mm with the cooked one).

use rapier3d::math::Vector;
use rapier3d::parry::transformation::try_convex_hull;

use crate::math::V3;

/// PhysX's default `PxCookingParams::planeTolerance` (metres).
pub const PLANE_TOLERANCE: f64 = 0.0007;

/// Indices of the lowest and highest point along each axis (the first found, as PhysX's
/// `computeMinMaxVerts` picks them).
fn extremes(p: &[V3]) -> ([usize; 3], [usize; 3]) {
    let (mut lo, mut hi) = ([0usize; 3], [0usize; 3]);
    for (i, v) in p.iter().enumerate() {
        for k in 0..3 {
            if v[k] > p[hi[k]][k] {
                hi[k] = i;
            } else if v[k] < p[lo[k]][k] {
                lo[k] = i;
            }
        }
    }
    (lo, hi)
}

/// PhysX's initial simplex: the extremes of the widest axis, the point farthest from their
/// line, the point farthest from that plane (`None` when the points are degenerate).
fn simplex(p: &[V3], (lo, hi): ([usize; 3], [usize; 3]), tolerance: f64) -> Option<[usize; 4]> {
    let extent = |k: usize| p[hi[k]][k] - p[lo[k]][k];
    let axis = (0..3).max_by(|&a, &b| extent(a).total_cmp(&extent(b)))?;
    let (s0, s1) = (hi[axis], lo[axis]);
    let u = p[s1] - p[s0];
    let ul = u.norm();
    if ul <= tolerance {
        return None;
    }
    let u = u / ul;
    let farthest = |score: &dyn Fn(&V3) -> f64, skip: &[usize]| {
        let mut best = (0.0, None);
        for (i, v) in p.iter().enumerate() {
            let s = score(v);
            if s > best.0 && !skip.contains(&i) {
                best = (s, Some(i));
            }
        }
        best
    };
    let (d2, s2) = farthest(&|v| u.cross(&(v - p[s0])).norm_squared(), &[s0, s1]);
    let s2 = s2.filter(|_| d2.sqrt() > tolerance)?;
    let n = u.cross(&(p[s2] - p[s0])).normalize();
    let d0 = p[s2].dot(&n);
    let (d3, s3) = farthest(&|v| (v.dot(&n) - d0).abs(), &[s0, s1, s2]);
    let s3 = s3.filter(|_| d3 > tolerance)?;
    Some([s0, s1, s2, s3])
}

/// The vertices PhysX's convex cooking keeps of a piece's points, or the points themselves when
/// they span no volume.
#[must_use]
pub fn cooked_hull_points(points: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let p: Vec<V3> = points.iter().map(|v| V3::from(v.map(f64::from))).collect();
    if p.len() < 4 {
        return points.to_vec();
    }
    let (lo, hi) = extremes(&p);
    let size = 0.5 * (0..3).map(|k| p[hi[k]][k] - p[lo[k]][k]).sum::<f64>();
    // PhysX scales both tolerances by the size when it exceeds one metre.
    let tolerance = 3.0 * f64::from(f32::EPSILON) * size.max(1.0);
    let plane_tolerance = PLANE_TOLERANCE * size.max(1.0);
    let Some(start) = simplex(&p, (lo, hi), tolerance) else {
        return points.to_vec();
    };
    let mut kept: Vec<usize> = start.to_vec();
    let mut candidates: Vec<usize> = (0..p.len()).filter(|i| !kept.contains(i)).collect();
    loop {
        let pts: Vec<Vector> = kept
            .iter()
            .map(|&i| Vector::new(points[i][0], points[i][1], points[i][2]))
            .collect();
        let Ok((verts, tris)) = try_convex_hull(&pts) else {
            return points.to_vec();
        };
        let vf: Vec<V3> = verts
            .iter()
            .map(|v| V3::new(f64::from(v.x), f64::from(v.y), f64::from(v.z)))
            .collect();
        let planes: Vec<(V3, f64)> = tris
            .iter()
            .filter_map(|t| {
                let [a, b, c] = t.map(|i| vf[i as usize]);
                let n = (b - a).cross(&(c - a));
                let l = n.norm();
                (l > 0.0).then(|| {
                    let n = n / l;
                    (n, n.dot(&a))
                })
            })
            .collect();
        let outside = |v: &V3| {
            planes
                .iter()
                .map(|(n, d)| n.dot(v) - d)
                .fold(f64::NEG_INFINITY, f64::max)
        };
        // Points within the tolerance of the hull so far are dropped for good (the hull only
        // grows); the farthest of the rest joins it.
        let mut next: Option<(usize, f64)> = None;
        candidates.retain(|&i| {
            let d = outside(&p[i]);
            if d > plane_tolerance && next.is_none_or(|(_, best)| d > best) {
                next = Some((i, d));
            }
            d > plane_tolerance
        });
        let Some((i, _)) = next else {
            return verts.iter().map(|v| [v.x, v.y, v.z]).collect();
        };
        kept.push(i);
        candidates.retain(|&c| c != i);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A dome: a 4 cm square base and a cap of radius 5 cm sampled finely enough that
    /// neighbouring points differ by far less than the tolerance from a facet.
    fn dome() -> Vec<[f32; 3]> {
        let mut pts = vec![
            [-0.02, -0.02, 0.0],
            [0.02, -0.02, 0.0],
            [0.02, 0.02, 0.0],
            [-0.02, 0.02, 0.0],
        ];
        for i in 0..=20 {
            for j in 0..=20 {
                let (x, y) = (-0.02 + 0.002 * i as f32, -0.02 + 0.002 * j as f32);
                let z = (0.05f32 * 0.05 - x * x - y * y).sqrt() - 0.04;
                pts.push([x, y, z]);
            }
        }
        pts
    }

    #[test]
    fn keeps_every_point_within_the_tolerance_of_the_cooked_hull() {
        let pts = dome();
        let cooked = cooked_hull_points(&pts);
        let all: Vec<Vector> = pts.iter().map(|v| Vector::new(v[0], v[1], v[2])).collect();
        let full = try_convex_hull(&all).expect("hull").0.len();
        assert!(
            cooked.len() < full / 2,
            "{} of {full} hull vertices",
            cooked.len()
        );
        assert!(
            cooked.iter().all(|c| pts.contains(c)),
            "cooked vertices are input points"
        );
        let cv: Vec<Vector> = cooked
            .iter()
            .map(|v| Vector::new(v[0], v[1], v[2]))
            .collect();
        let (v, t) = try_convex_hull(&cv).expect("cooked hull");
        let worst = pts
            .iter()
            .map(|q| {
                t.iter()
                    .map(|f| {
                        let [a, b, c] = f.map(|i| v[i as usize]);
                        let n = (b - a).cross(c - a).normalize();
                        f64::from(n.dot(Vector::new(q[0], q[1], q[2]) - a))
                    })
                    .fold(f64::NEG_INFINITY, f64::max)
            })
            .fold(f64::NEG_INFINITY, f64::max);
        assert!(worst <= PLANE_TOLERANCE + 1e-6, "a point {worst} m outside");
        assert!(worst > 0.5 * PLANE_TOLERANCE, "tolerance not used: {worst}");
    }

    #[test]
    fn a_box_keeps_its_corners_and_degenerate_input_passes_through() {
        let mut pts = Vec::new();
        for &x in &[-0.01f32, 0.01] {
            for &y in &[-0.02f32, 0.02] {
                for &z in &[0.0f32, 0.03] {
                    pts.push([x, y, z]);
                }
            }
        }
        pts.push([0.0, 0.0, 0.0301]);
        let cooked = cooked_hull_points(&pts);
        assert_eq!(cooked.len(), 8, "{cooked:?}");
        let flat = vec![
            [0.0f32, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
        ];
        assert_eq!(cooked_hull_points(&flat), flat);
    }
}
