//! The polytope PhysX collides with: the planes of its cooked hull's polygons.
//!
//! PhysX's cooking does not keep the hull's triangles. It merges adjacent faces whose normals lie
//! within 3 degrees of each other into polygons (when every hull vertex stays within the plane
//! tolerance of the merged plane and the polygon stays convex), gives each polygon the plane of
//! its Newell normal through its vertices' centroid, and its contact generation measures
//! separations to those planes. A merged polygon's vertices lie up to the tolerance off its plane,
//! so the surface PhysX collides with is not the hull of its cooked vertices: on the sink's
//! drainboard, under the eggplant's resting vertex in episode 2, PhysX's plane lies 0.31 mm below
//! the vertex where the hull's facet is 0.09 mm below it (and rapier, which merges facets within
//! 1.5 degrees keeping one facet's normal, puts the vertex 0.01 mm into it).
//!
//! PhysX's normal of a non-planar polygon depends on which of its half-edges the hull builder
//! left as the polygon's first; this module takes the true Newell normal (the polygon's vector
//! area), from which PhysX's differs by up to about 0.1 mm over a drainboard facet. The scenes do
//! not use it yet: with rapier's per-point friction bound it loses eggplant episode 3 (IoU 0.10;
//! BENCHMARKS.md, "What eggplant ep2 needs"); the `physx_hulls` example writes an assets folder
//! with it to measure such changes.

use std::collections::HashMap;

use rapier3d::math::Vector;
use rapier3d::parry::transformation::try_convex_hull;

use crate::cooking::PLANE_TOLERANCE;
use crate::math::V3;

/// Adjacent faces within this angle merge into one polygon (PhysX's `MIN_ADJACENT_ANGLE`).
pub const MERGE_ANGLE_DEG: f64 = 3.0;

/// A convex polygon of the hull: its vertex loop (counter-clockwise seen from outside).
struct Polygon {
    ids: Vec<usize>,
    /// Unit Newell normal.
    normal: V3,
    /// Vector area's length.
    area: f64,
    /// Mean of the vertices.
    centroid: V3,
}

impl Polygon {
    fn new(ids: Vec<usize>, v: &[V3]) -> Option<Self> {
        let mut sum = V3::zeros();
        for (k, &i) in ids.iter().enumerate() {
            sum += v[i].cross(&v[ids[(k + 1) % ids.len()]]);
        }
        let len = sum.norm();
        if len <= 0.0 {
            return None;
        }
        let centroid = ids.iter().map(|&i| v[i]).sum::<V3>() / ids.len() as f64;
        Some(Self {
            ids,
            normal: sum / len,
            area: 0.5 * len,
            centroid,
        })
    }

    fn distance(&self, p: &V3) -> f64 {
        self.normal.dot(&(p - self.centroid))
    }

    /// Whether every turn of the loop bends the same way as the normal.
    fn is_convex(&self, v: &[V3]) -> bool {
        let n = self.ids.len();
        (0..n).all(|k| {
            let [a, b, c] = [k, (k + 1) % n, (k + 2) % n].map(|j| v[self.ids[j]]);
            (b - a).cross(&(c - b)).dot(&self.normal) >= 0.0
        })
    }
}

/// The loop of `a` with `b` spliced in across their shared edge `from -> to` of `a` (`b` holds
/// `to -> from`), or `None` when they share more than that edge.
fn splice(a: &[usize], b: &[usize], from: usize, to: usize) -> Option<Vec<usize>> {
    let ia = a.iter().position(|&i| i == from)?;
    let ib = b.iter().position(|&i| i == from)?;
    let mut out = a[..=ia].to_vec();
    let mut k = (ib + 1) % b.len();
    while b[k] != to {
        out.push(b[k]);
        k = (k + 1) % b.len();
    }
    out.extend_from_slice(&a[ia + 1..]);
    let mut seen = out.clone();
    seen.sort_unstable();
    seen.dedup();
    (seen.len() == out.len()).then_some(out)
}

/// The hull of `v` as PhysX's polygons: triangles merged as [`MERGE_ANGLE_DEG`] and the plane
/// tolerance allow, in the hull's face order, a larger polygon absorbing a smaller neighbour.
fn polygons(v: &[V3], tris: &[[u32; 3]], tolerance: f64) -> Vec<Polygon> {
    let centre = v.iter().sum::<V3>() / v.len() as f64;
    let mut faces: Vec<Option<Polygon>> = tris
        .iter()
        .map(|t| {
            let mut ids = t.map(|i| i as usize).to_vec();
            let p = Polygon::new(ids.clone(), v)?;
            if p.distance(&centre) > 0.0 {
                ids.reverse();
                return Polygon::new(ids, v);
            }
            Some(p)
        })
        .collect();
    let mut owner: HashMap<(usize, usize), usize> = HashMap::new();
    for (f, p) in faces.iter().enumerate() {
        if let Some(p) = p {
            for k in 0..p.ids.len() {
                owner.insert((p.ids[k], p.ids[(k + 1) % p.ids.len()]), f);
            }
        }
    }
    let min_dot = MERGE_ANGLE_DEG.to_radians().cos();
    for f in 0..faces.len() {
        'grow: while let Some(face) = &faces[f] {
            for k in 0..face.ids.len() {
                let (a, b) = (face.ids[k], face.ids[(k + 1) % face.ids.len()]);
                let Some(&g) = owner.get(&(b, a)) else {
                    continue;
                };
                let Some(other) = faces.get(g).and_then(Option::as_ref) else {
                    continue;
                };
                if g == f || face.normal.dot(&other.normal) <= min_dot || face.area < other.area {
                    continue;
                }
                let Some(merged) =
                    splice(&face.ids, &other.ids, a, b).and_then(|ids| Polygon::new(ids, v))
                else {
                    continue;
                };
                let flat = v.iter().all(|p| merged.distance(p) <= tolerance);
                if !flat || !merged.is_convex(v) {
                    continue;
                }
                for k in 0..merged.ids.len() {
                    owner.insert((merged.ids[k], merged.ids[(k + 1) % merged.ids.len()]), f);
                }
                faces[g] = None;
                faces[f] = Some(merged);
                continue 'grow;
            }
            break;
        }
    }
    faces.into_iter().flatten().collect()
}

/// The vertices of the polytope bounded by the planes of PhysX's polygons of the hull of
/// `points` (a piece's cooked vertices), or the points themselves when they span no volume.
#[must_use]
pub fn plane_polytope(points: &[[f32; 3]]) -> Vec<[f32; 3]> {
    let pts: Vec<Vector> = points
        .iter()
        .map(|p| Vector::new(p[0], p[1], p[2]))
        .collect();
    let Ok((verts, tris)) = try_convex_hull(&pts) else {
        return points.to_vec();
    };
    let v: Vec<V3> = verts
        .iter()
        .map(|p| V3::new(f64::from(p.x), f64::from(p.y), f64::from(p.z)))
        .collect();
    if v.len() < 4 {
        return points.to_vec();
    }
    let size: f64 = (0..3)
        .map(|k| {
            let (lo, hi) = v.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
                (lo.min(p[k]), hi.max(p[k]))
            });
            hi - lo
        })
        .sum::<f64>()
        * 0.5;
    let polys = polygons(&v, &tris, PLANE_TOLERANCE * size.max(1.0));
    // The planes' intersection through the dual: plane n.x = d (d - n.c > 0 from the interior
    // point c) maps to the dual point n / (d - n.c); each facet m.y = 1 of the dual points' hull is
    // the primal vertex c + m.
    let c = v.iter().sum::<V3>() / v.len() as f64;
    let mut dual = Vec::with_capacity(polys.len());
    for p in &polys {
        let h = p.normal.dot(&(p.centroid - c));
        if h <= 0.0 {
            return points.to_vec();
        }
        dual.push(p.normal / h);
    }
    let dual_pts: Vec<Vector> = dual
        .iter()
        .map(|y| Vector::new(y.x as f32, y.y as f32, y.z as f32))
        .collect();
    let Ok((dual_verts, dual_tris)) = try_convex_hull(&dual_pts) else {
        return points.to_vec();
    };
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
        let [a, b, cc] = t.map(|i| exact[i as usize]);
        let m = nalgebra::Matrix3::from_rows(&[a.transpose(), b.transpose(), cc.transpose()]);
        let Some(inv) = m.try_inverse() else {
            continue;
        };
        let x = c + inv * V3::new(1.0, 1.0, 1.0);
        if out.iter().all(|q| (q - x).norm() > 1e-7) {
            out.push(x);
        }
    }
    if out.len() < 4 {
        return points.to_vec();
    }
    out.iter()
        .map(|p| [p.x as f32, p.y as f32, p.z as f32])
        .collect()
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
        assert!(top.iter().all(|p| (p[2] - expect).abs() < 1e-6), "{top:?}");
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
