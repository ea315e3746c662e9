//! PhysX's convex cooking of a collision piece, as SimplerEnv's SAPIEN cooks every one.
//!
//! PhysX does not collide with the convex hull of a piece's points but with its quickhull cooked
//! at `PxCookingParams::planeTolerance` (0.7 mm): flat facets where the full hull has a fine
//! rocker, which decides where the eggplant comes to rest. This is PhysX 4.1's
//! `QuickHullConvexHullLib` (SAPIEN 2.2.2), ported step for step in f32: the input points
//! welded as `ConvexHullLib::cleanupVertices` does, the quickhull with its face merges, the
//! post-merge of faces within 3 degrees, and each polygon's plane as `computeNormalAndCentroid`
//! leaves it (a fan from the tail of the longest of the face's first three half-edges, through
//! the vertices' centroid). PhysX's contact generation measures separations to these planes,
//! which can lie up to the plane tolerance off the hull of the cooked vertices
//! ([`crate::planes`]). Checked against SAPIEN's cooked pieces in `tests/cooking.rs` and
//! BENCHMARKS.md ("Fidelity"): the eggplant's and the spoon's vertices are PhysX's.

use nalgebra::Vector3;

type P = Vector3<f32>;

/// PhysX's default `PxCookingParams::planeTolerance` (metres).
pub const PLANE_TOLERANCE: f32 = 0.0007;
/// `PxTolerancesScale::length` of SAPIEN's engine.
const SCALE_LENGTH: f32 = 0.1;
/// Faces within this angle are merged after the hull is built (`MIN_ADJACENT_ANGLE`).
const MIN_ADJACENT_ANGLE_DEG: f32 = 3.0;
/// PhysX's hard limit on the number of hull faces.
const MAX_FACES: usize = 255;
/// `PxConvexMeshDesc::vertexLimit`'s default.
const MAX_VERTICES: usize = 255;

/// A cooked convex piece: its vertices and polygons, as PhysX stores them.
#[derive(Clone, Debug, Default)]
pub struct CookedHull {
    /// The hull's vertices (a subset of the welded input points).
    pub vertices: Vec<[f32; 3]>,
    /// Each polygon's plane `n . x + d = 0` (outward unit normal) and vertex loop.
    pub polygons: Vec<([f32; 4], Vec<usize>)>,
}

#[derive(Clone, Copy, PartialEq, Eq)]
enum State {
    Visible,
    Deleted,
    NonConvex,
}

#[derive(Clone)]
struct Vertex {
    point: P,
    dist: f32,
    next: Option<usize>,
}

#[derive(Clone, Copy)]
struct Edge {
    tail: usize,
    prev: usize,
    next: usize,
    twin: usize,
    face: usize,
}

#[derive(Clone)]
struct Face {
    edge: usize,
    num_edges: usize,
    conflict: Option<usize>,
    normal: P,
    area: f32,
    centroid: P,
    offset: f32,
    state: State,
}

struct Hull {
    v: Vec<Vertex>,
    e: Vec<Edge>,
    f: Vec<Face>,
    /// Faces in creation order (PhysX's `mHullFaces`, deleted ones included).
    order: Vec<usize>,
    num_faces: usize,
    tolerance: f32,
    plane_tolerance: f32,
    unclaimed: Vec<usize>,
}

const NONE: usize = usize::MAX;

impl Hull {
    fn dist(&self, f: usize, p: &P) -> f32 {
        self.f[f].normal.dot(p) - self.f[f].offset
    }

    fn opp_face(&self, e: usize) -> usize {
        self.e[self.e[e].twin].face
    }

    fn opp_face_distance(&self, e: usize) -> f32 {
        let c = self.f[self.opp_face(e)].centroid;
        self.dist(self.e[e].face, &c)
    }

    fn point(&self, e: usize) -> P {
        self.v[self.e[e].tail].point
    }

    fn compute_normal(&mut self, f: usize) {
        let (normal, area, centroid, num) = normal_and_centroid(self, self.f[f].edge);
        let face = &mut self.f[f];
        face.normal = normal;
        face.area = area;
        face.centroid = centroid;
        face.num_edges = num;
        face.offset = normal.dot(&centroid);
    }

    fn add_point_to_face(&mut self, f: usize, vtx: usize, dist: f32) {
        self.v[vtx].dist = dist;
        match self.f[f].conflict {
            None => {
                self.f[f].conflict = Some(vtx);
                self.v[vtx].next = None;
            }
            Some(head) if self.v[head].dist > dist => {
                self.v[vtx].next = self.v[head].next;
                self.v[head].next = Some(vtx);
            }
            Some(head) => {
                self.v[vtx].next = Some(head);
                self.f[f].conflict = Some(vtx);
            }
        }
    }

    fn create_triangle(&mut self, a: usize, b: usize, c: usize) -> usize {
        let f = self.f.len();
        let e0 = self.e.len();
        for (k, tail) in [a, b, c].into_iter().enumerate() {
            self.e.push(Edge {
                tail,
                prev: e0 + (k + 2) % 3,
                next: e0 + (k + 1) % 3,
                twin: NONE,
                face: f,
            });
        }
        self.f.push(Face {
            edge: e0,
            num_edges: 3,
            conflict: None,
            normal: P::zeros(),
            area: 0.0,
            centroid: P::zeros(),
            offset: 0.0,
            state: State::Visible,
        });
        self.compute_normal(f);
        f
    }

    fn edge_at(&self, f: usize, i: usize) -> usize {
        let mut e = self.f[f].edge;
        for _ in 0..i {
            e = self.e[e].next;
        }
        e
    }

    fn set_twin(&mut self, a: usize, b: usize) {
        self.e[a].twin = b;
        self.e[b].twin = a;
    }

    fn add_simplex(&mut self, s: [usize; 4], flip: bool) {
        let t = if flip {
            [
                self.create_triangle(s[0], s[1], s[2]),
                self.create_triangle(s[3], s[1], s[0]),
                self.create_triangle(s[3], s[2], s[1]),
                self.create_triangle(s[3], s[0], s[2]),
            ]
        } else {
            [
                self.create_triangle(s[0], s[2], s[1]),
                self.create_triangle(s[3], s[0], s[1]),
                self.create_triangle(s[3], s[1], s[2]),
                self.create_triangle(s[3], s[2], s[0]),
            ]
        };
        for i in 0..3 {
            let k = (i + 1) % 3;
            if flip {
                let (a, b) = (self.edge_at(t[i + 1], 1), self.edge_at(t[k + 1], 0));
                self.set_twin(a, b);
                let (a, b) = (self.edge_at(t[i + 1], 2), self.edge_at(t[0], k));
                self.set_twin(a, b);
            } else {
                let (a, b) = (self.edge_at(t[i + 1], 0), self.edge_at(t[k + 1], 1));
                self.set_twin(a, b);
                let (a, b) = (self.edge_at(t[i + 1], 2), self.edge_at(t[0], (3 - i) % 3));
                self.set_twin(a, b);
            }
        }
        self.order.extend_from_slice(&t);
        self.num_faces = 4;
        for i in 0..self.v.len() {
            if s.contains(&i) {
                continue;
            }
            let p = self.v[i].point;
            let mut best = (self.tolerance, None);
            for &f in &t {
                let d = self.dist(f, &p);
                if d > best.0 {
                    best = (d, Some(f));
                }
            }
            if let (d, Some(f)) = best {
                self.add_point_to_face(f, i, d);
            }
        }
    }

    fn next_point(&self) -> Option<(usize, usize)> {
        let mut best = (self.plane_tolerance, None);
        for &f in &self.order {
            let face = &self.f[f];
            if face.state != State::Visible {
                continue;
            }
            if let Some(head) = face.conflict {
                if best.0 < self.v[head].dist {
                    best = (self.v[head].dist, Some((head, f)));
                }
            }
        }
        best.1
    }

    fn delete_face_points(&mut self, f: usize, absorbing: Option<usize>) {
        let mut cur = self.f[f].conflict;
        while let Some(vtx) = cur {
            cur = self.v[vtx].next;
            self.v[vtx].next = None;
            match absorbing {
                None => self.unclaimed.push(vtx),
                Some(a) => {
                    let p = self.v[vtx].point;
                    let d = self.dist(a, &p);
                    if d > self.tolerance {
                        self.add_point_to_face(a, vtx, d);
                    } else {
                        self.unclaimed.push(vtx);
                    }
                }
            }
        }
        self.f[f].conflict = None;
    }

    fn horizon(
        &mut self,
        eye: &P,
        edge0: Option<usize>,
        f: usize,
        horizon: &mut Vec<usize>,
        removed: &mut Vec<usize>,
    ) {
        self.delete_face_points(f, None);
        self.f[f].state = State::Deleted;
        removed.push(f);
        self.num_faces = self.num_faces.saturating_sub(1);
        let (edge0, mut edge) = match edge0 {
            None => (self.f[f].edge, self.f[f].edge),
            Some(e0) => (e0, self.e[e0].next),
        };
        loop {
            let opp = self.opp_face(edge);
            if self.f[opp].state == State::Visible {
                if self.dist(opp, eye) > self.tolerance {
                    let twin = self.e[edge].twin;
                    self.horizon(eye, Some(twin), opp, horizon, removed);
                } else {
                    horizon.push(edge);
                }
            }
            edge = self.e[edge].next;
            if edge == edge0 {
                break;
            }
        }
    }

    fn add_new_faces(&mut self, eye: usize, horizon: &[usize]) -> Vec<usize> {
        let mut new_faces = Vec::with_capacity(horizon.len());
        let (mut side_prev, mut side_begin) = (NONE, NONE);
        for &he in horizon {
            let head = self.e[self.e[he].twin].tail;
            let tail = self.e[he].tail;
            let f = self.create_triangle(eye, head, tail);
            self.order.push(f);
            self.num_faces += 1;
            let e2 = self.edge_at(f, 2);
            let twin = self.e[he].twin;
            self.set_twin(e2, twin);
            let side = self.f[f].edge;
            if side_prev == NONE {
                side_begin = side;
            } else {
                let n = self.e[side].next;
                self.set_twin(n, side_prev);
            }
            new_faces.push(f);
            side_prev = side;
        }
        let n = self.e[side_begin].next;
        self.set_twin(n, side_prev);
        new_faces
    }

    /// `QuickHullFace::connectHalfEdges`: returns a discarded face.
    fn connect(&mut self, face: usize, prev: usize, he: usize) -> Option<usize> {
        let mut discarded = None;
        if self.opp_face(prev) == self.opp_face(he) {
            let opp = self.opp_face(he);
            if prev == self.f[face].edge {
                self.f[face].edge = he;
            }
            let opp_edge;
            if self.f[opp].num_edges == 3 {
                opp_edge = self.e[self.e[self.e[he].twin].prev].twin;
                self.f[opp].state = State::Deleted;
                discarded = Some(opp);
            } else {
                opp_edge = self.e[self.e[he].twin].next;
                if self.f[opp].edge == self.e[opp_edge].prev {
                    self.f[opp].edge = opp_edge;
                }
                let pp = self.e[self.e[opp_edge].prev].prev;
                self.e[opp_edge].prev = pp;
                self.e[pp].next = opp_edge;
            }
            let pp = self.e[prev].prev;
            self.e[he].prev = pp;
            self.e[pp].next = he;
            self.set_twin(he, opp_edge);
            self.compute_normal(opp);
        } else {
            self.e[prev].next = he;
            self.e[he].prev = prev;
        }
        discarded
    }

    /// From the shared edge `he`, past every further edge its face shares with the opposite
    /// face: `(adj_prev, adj_next, opp_prev, opp_next)` around the shared run, `None` when the
    /// run goes all the way round (a degenerate merge).
    fn line_up(&self, he: usize) -> Option<(usize, usize, usize, usize)> {
        let opp_face = self.opp_face(he);
        let twin = self.e[he].twin;
        let (mut adj_prev, mut adj_next) = (self.e[he].prev, self.e[he].next);
        let (mut opp_prev, mut opp_next) = (self.e[twin].prev, self.e[twin].next);
        let brk = adj_prev;
        while self.opp_face(adj_prev) == opp_face {
            adj_prev = self.e[adj_prev].prev;
            opp_next = self.e[opp_next].next;
            if adj_prev == brk {
                return None;
            }
        }
        let brk = adj_next;
        while self.opp_face(adj_next) == opp_face {
            opp_prev = self.e[opp_prev].prev;
            adj_next = self.e[adj_next].next;
            if adj_next == brk {
                return None;
            }
        }
        Some((adj_prev, adj_next, opp_prev, opp_next))
    }

    /// `QuickHullFace::mergeAdjacentFace`: whether it completed, and the faces it discarded (the
    /// opposite face is discarded even when it aborts, as in PhysX).
    fn merge_adjacent(&mut self, face: usize, adj: usize) -> (bool, Vec<usize>) {
        let opp_face = self.opp_face(adj);
        let mut discarded = vec![opp_face];
        self.f[opp_face].state = State::Deleted;
        let Some((adj_prev, adj_next, opp_prev, opp_next)) = self.line_up(adj) else {
            return (false, discarded);
        };
        let stop = self.e[opp_prev].next;
        let mut h = opp_next;
        while h != stop {
            self.e[h].face = face;
            h = self.e[h].next;
        }
        if adj == self.f[face].edge {
            self.f[face].edge = adj_next;
        }
        if let Some(d) = self.connect(face, opp_prev, adj_next) {
            discarded.push(d);
        }
        if let Some(d) = self.connect(face, adj_prev, opp_next) {
            discarded.push(d);
        }
        self.compute_normal(face);
        (true, discarded)
    }

    /// `doAdjacentMerge`: whether it merged, `None` when the merge aborted.
    fn do_adjacent_merge(&mut self, face: usize, wrt_large: bool) -> Option<bool> {
        let start = self.f[face].edge;
        let mut he = start;
        let mut convex = true;
        loop {
            let opp = self.opp_face(he);
            let twin = self.e[he].twin;
            let merge = if wrt_large {
                let (mine, theirs) = if self.f[face].area > self.f[opp].area {
                    (he, twin)
                } else {
                    (twin, he)
                };
                if self.opp_face_distance(mine) > -self.tolerance {
                    true
                } else {
                    if self.opp_face_distance(theirs) > -self.tolerance {
                        convex = false;
                    }
                    false
                }
            } else {
                self.opp_face_distance(he) > -self.tolerance
                    || self.opp_face_distance(twin) > -self.tolerance
            };
            if merge {
                let (done, discarded) = self.merge_adjacent(face, he);
                if !done {
                    return None;
                }
                self.num_faces = self.num_faces.saturating_sub(discarded.len());
                for d in discarded {
                    self.delete_face_points(d, Some(face));
                }
                return Some(true);
            }
            he = self.e[he].next;
            if he == start {
                break;
            }
        }
        if !convex {
            self.f[face].state = State::NonConvex;
        }
        Some(false)
    }

    /// Merges `face` with its neighbours while `doAdjacentMerge` does; whether the last call
    /// aborted (PhysX resets its failure flag at every call, so only the last one counts).
    fn merge_all(&mut self, face: usize, wrt_large: bool) -> bool {
        loop {
            match self.do_adjacent_merge(face, wrt_large) {
                Some(true) => {}
                Some(false) => return false,
                None => return true,
            }
        }
    }

    /// `addPointToHull`: `Some(false)` when a merge failed (PhysX then rebuilds the hull with this
    /// point as the last), `None` at the face limit.
    fn add_point(&mut self, eye: usize, eye_face: usize) -> Option<bool> {
        // removeEyePointFromFace: the eye point heads the conflict list.
        self.f[eye_face].conflict = self.v[eye].next;
        let point = self.v[eye].point;
        let (mut horizon, mut removed) = (Vec::new(), Vec::new());
        self.horizon(&point, None, eye_face, &mut horizon, &mut removed);
        if self.num_faces + horizon.len() > MAX_FACES {
            return None;
        }
        let new_faces = self.add_new_faces(eye, &horizon);
        let mut failed = false;
        for &f in &new_faces {
            if self.f[f].state == State::Visible {
                failed = self.merge_all(f, true);
            }
        }
        if failed {
            return Some(false);
        }
        for &f in &new_faces {
            if self.f[f].state == State::NonConvex {
                self.f[f].state = State::Visible;
                failed = self.merge_all(f, false);
            }
        }
        if failed {
            return Some(false);
        }
        let unclaimed = std::mem::take(&mut self.unclaimed);
        for vtx in unclaimed {
            let p = self.v[vtx].point;
            let mut best = (self.tolerance, None);
            for &f in &new_faces {
                if self.f[f].state == State::Visible {
                    let d = self.dist(f, &p);
                    if d > best.0 {
                        best = (d, Some(f));
                    }
                }
            }
            if let (d, Some(f)) = best {
                self.add_point_to_face(f, vtx, d);
            }
        }
        Some(true)
    }

    /// `canMergeFaces`: the merged face's plane keeps every point within the plane tolerance,
    /// it stays convex, and only the two faces merge.
    fn can_merge(&self, he: usize) -> bool {
        let f1 = self.e[he].face;
        let twin = self.e[he].twin;
        // The merged loop, starting as PhysX's copy does.
        let start = if self.f[f1].edge != he {
            self.f[f1].edge
        } else {
            self.e[self.f[f1].edge].next
        };
        let mut loop_pts = Vec::new();
        let mut h = start;
        loop {
            if h == he {
                // Skip the shared edge: continue with f2's edges after its twin.
                let mut g = self.e[twin].next;
                while g != twin {
                    loop_pts.push(self.point(g));
                    g = self.e[g].next;
                }
            } else {
                loop_pts.push(self.point(h));
            }
            h = self.e[h].next;
            if h == start {
                break;
            }
        }
        let (normal, _, centroid, _) = normal_and_centroid_of(&loop_pts);
        let offset = normal.dot(&centroid);
        if self
            .v
            .iter()
            .any(|v| normal.dot(&v.point) - offset > self.plane_tolerance)
        {
            return false;
        }
        let n = loop_pts.len();
        for k in 0..n {
            let a = loop_pts[k];
            let mut edge = loop_pts[(k + 1) % n] - a;
            edge.normalize_mut();
            let out = -normal.cross(&edge);
            for j in 0..n {
                if (loop_pts[(k + 1 + j) % n] - a).dot(&out) > self.tolerance {
                    return false;
                }
            }
        }
        let Some((adj_prev, adj_next, opp_prev, opp_next)) = self.line_up(he) else {
            return false;
        };
        self.opp_face(opp_prev) != self.opp_face(adj_next)
            && self.opp_face(adj_prev) != self.opp_face(opp_next)
    }

    fn post_merge(&mut self) {
        let max_dot = MIN_ADJACENT_ANGLE_DEG.to_radians().cos();
        for i in 0..self.order.len() {
            let f = self.order[i];
            if self.f[f].state != State::Visible {
                continue;
            }
            'again: loop {
                let start = self.f[f].edge;
                let mut he = start;
                loop {
                    let opp = self.opp_face(he);
                    if self.f[f].normal.dot(&self.f[opp].normal) > max_dot
                        && self.f[f].area >= self.f[opp].area
                        && self.can_merge(he)
                    {
                        // PhysX ignores an aborted merge here and goes on.
                        let (_, discarded) = self.merge_adjacent(f, he);
                        self.num_faces = self.num_faces.saturating_sub(discarded.len());
                        for d in discarded {
                            self.delete_face_points(d, Some(f));
                        }
                        continue 'again;
                    }
                    he = self.e[he].next;
                    if he == start {
                        break 'again;
                    }
                }
            }
        }
    }
}

/// `computeNormalAndCentroid` on the loop starting at `edge`.
fn normal_and_centroid(h: &Hull, edge: usize) -> (P, f32, P, usize) {
    let mut pts = Vec::new();
    let mut e = edge;
    loop {
        pts.push(h.point(e));
        e = h.e[e].next;
        if e == edge {
            break;
        }
    }
    normal_and_centroid_of(&pts)
}

/// PhysX's normal of a vertex loop: over the first three edges the longest one's tail `p0`, then
/// `(p1 - p0) x (p_k - p0)` summed over the rest; the centroid is the vertices' mean.
fn normal_and_centroid_of(pts: &[P]) -> (P, f32, P, usize) {
    let n = pts.len();
    let mut start = 0;
    let mut max = 0.0f32;
    for i in 0..3.min(n) {
        let d = (pts[i] - pts[(i + 1) % n]).norm_squared();
        if d > max {
            max = d;
            start = i;
        }
    }
    let p0 = pts[start];
    let d = pts[(start + 1) % n] - p0;
    let mut normal = P::zeros();
    let mut centroid = p0;
    for k in 1..n {
        centroid += pts[(start + k) % n];
        normal += d.cross(&(pts[(start + k + 1) % n] - p0));
    }
    let area = normal.norm();
    if area > 0.0 {
        normal /= area;
    }
    centroid *= 1.0 / n as f32;
    (normal, area, centroid, n)
}

/// `ConvexHullLib::cleanupVertices`: points within 0.1 % of the box per axis weld into the one
/// farthest from the box centre.
fn weld(points: &[[f32; 3]]) -> Vec<P> {
    let mut lo = P::repeat(f32::MAX);
    let mut hi = P::repeat(f32::MIN);
    for p in points {
        let p = P::from(*p);
        lo = lo.inf(&p);
        hi = hi.sup(&p);
    }
    let dim = hi - lo;
    let eps = 1e-6 * SCALE_LENGTH;
    if dim.min() < eps || points.len() < 3 {
        return points.iter().map(|p| P::from(*p)).collect();
    }
    let recip = P::new(1.0 / dim.x, 1.0 / dim.y, 1.0 / dim.z);
    let center = ((lo + hi) * 0.5).component_mul(&recip);
    let mut out: Vec<P> = Vec::new();
    for p in points {
        let q = P::from(*p).component_mul(&recip);
        match out
            .iter_mut()
            .find(|v| (0..3).all(|k| (q[k] - v[k]).abs() < 0.001))
        {
            Some(v) => {
                if (q - center).norm_squared() > (*v - center).norm_squared() {
                    *v = q;
                }
            }
            None => out.push(q),
        }
    }
    out.iter().map(|v| v.component_mul(&dim)).collect()
}

/// The extreme points along each axis (the first found) and the two tolerances.
fn extremes(v: &[P]) -> ([usize; 3], [usize; 3], f32, f32) {
    let (mut lo, mut hi) = ([0usize; 3], [0usize; 3]);
    let (mut min, mut max) = (v[0], v[0]);
    for (i, p) in v.iter().enumerate().skip(1) {
        for k in 0..3 {
            if p[k] > max[k] {
                max[k] = p[k];
                hi[k] = i;
            } else if p[k] < min[k] {
                min[k] = p[k];
                lo[k] = i;
            }
        }
    }
    let size = (max - min).sum() * 0.5;
    let thickness = 3.0 * f32::EPSILON;
    (
        lo,
        hi,
        (thickness * size).max(thickness),
        (PLANE_TOLERANCE * size).max(PLANE_TOLERANCE),
    )
}

fn simplex(v: &[P], lo: [usize; 3], hi: [usize; 3], tol: f32) -> Option<([usize; 4], bool)> {
    let mut best = (0.0f32, 0usize);
    for k in 0..3 {
        let d = v[hi[k]][k] - v[lo[k]][k];
        if d > best.0 {
            best = (d, k);
        }
    }
    if best.0 <= tol {
        return None;
    }
    let (s0, s1) = (hi[best.1], lo[best.1]);
    let mut u = v[s1] - v[s0];
    u.normalize_mut();
    let (mut max, mut s2, mut normal) = (0.0f32, NONE, P::zeros());
    for (i, p) in v.iter().enumerate() {
        let x = u.cross(&(p - v[s0]));
        let l = x.norm_squared();
        if l > max && i != s0 && i != s1 {
            (max, s2, normal) = (l, i, x);
        }
    }
    if max.sqrt() <= tol || s2 == NONE {
        return None;
    }
    normal.normalize_mut();
    let d0 = v[s2].dot(&normal);
    let (mut max, mut s3) = (0.0f32, NONE);
    for (i, p) in v.iter().enumerate() {
        let d = (p.dot(&normal) - d0).abs();
        if d > max && i != s0 && i != s1 && i != s2 {
            (max, s3) = (d, i);
        }
    }
    if max <= tol || s3 == NONE {
        return None;
    }
    Some(([s0, s1, s2, s3], v[s3].dot(&normal) - d0 < 0.0))
}

/// PhysX's cooked hull of `points`, or `None` for input it would not cook the plain way
/// (degenerate points, more than 255 faces or vertices). A half-edge structure that breaks on
/// unusual input is caught and counts as `None`, so bad assets never panic the caller.
#[must_use]
pub fn cook(points: &[[f32; 3]]) -> Option<CookedHull> {
    std::panic::catch_unwind(|| cook_unguarded(points))
        .ok()
        .flatten()
}

fn cook_unguarded(points: &[[f32; 3]]) -> Option<CookedHull> {
    let pts = weld(points);
    if pts.len() < 4 {
        return None;
    }
    let (lo, hi, tolerance, plane_tolerance) = extremes(&pts);
    let (s, flip) = simplex(&pts, lo, hi, tolerance)?;
    let mut terminal = NONE;
    'build: loop {
        let mut h = Hull {
            v: pts
                .iter()
                .map(|&point| Vertex {
                    point,
                    dist: 0.0,
                    next: None,
                })
                .collect(),
            e: Vec::new(),
            f: Vec::new(),
            order: Vec::new(),
            num_faces: 0,
            tolerance,
            plane_tolerance,
            unclaimed: Vec::new(),
        };
        h.add_simplex(s, flip);
        while let Some((eye, face)) = h.next_point() {
            if eye == terminal {
                break;
            }
            if !h.add_point(eye, face)? {
                // A merge failed: rebuild with this point as the last one added, as PhysX does.
                terminal = eye;
                continue 'build;
            }
        }
        h.post_merge();
        let out = output(&h);
        // PhysX crops larger hulls with their planes (`expandHullOBB`): not ported.
        return (out.vertices.len() <= MAX_VERTICES).then_some(out);
    }
}

fn output(h: &Hull) -> CookedHull {
    let mut map = vec![NONE; h.v.len()];
    let mut out = CookedHull::default();
    for &f in &h.order {
        if h.f[f].state != State::Visible {
            continue;
        }
        let face = &h.f[f];
        let mut ids = Vec::new();
        let mut e = face.edge;
        loop {
            let t = h.e[e].tail;
            if map[t] == NONE {
                map[t] = out.vertices.len();
                let p = h.v[t].point;
                out.vertices.push([p.x, p.y, p.z]);
            }
            ids.push(map[t]);
            e = h.e[e].next;
            if e == face.edge {
                break;
            }
        }
        let n = face.normal;
        out.polygons.push(([n.x, n.y, n.z, -face.offset], ids));
    }
    out
}

/// The vertices PhysX's convex cooking keeps of a piece's points ([`cook`]), or the points
/// themselves when it would not cook them the plain way.
#[must_use]
pub fn cooked_hull_points(points: &[[f32; 3]]) -> Vec<[f32; 3]> {
    cook(points).map_or_else(|| points.to_vec(), |h| h.vertices)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_box_cooks_to_its_eight_corners_and_six_faces() {
        let mut pts = Vec::new();
        for &x in &[-0.01f32, 0.01] {
            for &y in &[-0.02f32, 0.02] {
                for &z in &[0.0f32, 0.03] {
                    pts.push([x, y, z]);
                }
            }
        }
        pts.push([0.0, 0.0, 0.015]);
        let hull = cook(&pts).expect("cooked");
        assert_eq!(hull.vertices.len(), 8);
        assert_eq!(hull.polygons.len(), 6, "{:?}", hull.polygons);
        for (plane, ids) in &hull.polygons {
            assert_eq!(ids.len(), 4);
            let n = P::new(plane[0], plane[1], plane[2]);
            assert!((n.norm() - 1.0).abs() < 1e-6);
            for &i in ids {
                let p = P::from(hull.vertices[i]);
                assert!((n.dot(&p) + plane[3]).abs() < 1e-6);
            }
        }
    }

    use rapier3d::math::Vector;
    use rapier3d::parry::transformation::try_convex_hull;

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
        // Welding rescales the points by the box size and back: input points up to rounding.
        assert!(
            cooked.iter().all(|c| pts
                .iter()
                .any(|p| (0..3).all(|k| (p[k] - c[k]).abs() < 1e-8))),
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
        assert!(
            worst <= f64::from(PLANE_TOLERANCE) + 1e-6,
            "a point {worst} m outside"
        );
        assert!(
            worst > 0.5 * f64::from(PLANE_TOLERANCE),
            "tolerance not used: {worst}"
        );
    }

    #[test]
    fn degenerate_input_passes_through() {
        let flat = vec![
            [0.0f32, 0.0, 0.0],
            [1.0, 0.0, 0.0],
            [0.0, 1.0, 0.0],
            [1.0, 1.0, 0.0],
        ];
        assert_eq!(cooked_hull_points(&flat), flat);
    }

    #[test]
    fn random_clouds_cook_without_panicking_and_stay_within_their_planes() {
        let mut state = 0x2545_f491_4f6c_dd1du64;
        let mut next = move || {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 40) as f32 / (1u64 << 24) as f32
        };
        let mut cooked = 0;
        for case in 0..200 {
            let n = 4 + case % 60;
            let mut pts: Vec<[f32; 3]> = (0..n)
                .map(|_| {
                    [
                        next() * 0.05,
                        next() * 0.03,
                        next() * (0.02 + 0.0001 * case as f32),
                    ]
                })
                .collect();
            // Duplicates and a flat cluster, as real collision meshes have.
            pts.push(pts[0]);
            pts.extend((0..5).map(|_| [next() * 0.05, next() * 0.03, 0.0]));
            let Some(hull) = cook(&pts) else {
                continue;
            };
            cooked += 1;
            assert!(hull.vertices.len() >= 4, "case {case}");
            for (plane, ids) in &hull.polygons {
                assert!(ids.len() >= 3, "case {case}");
                let n = P::new(plane[0], plane[1], plane[2]);
                for p in &pts {
                    let d = n.dot(&P::from(*p)) + plane[3];
                    assert!(
                        d < 2.0 * PLANE_TOLERANCE,
                        "case {case}: a point {d} m outside"
                    );
                }
            }
        }
        assert!(cooked > 150, "only {cooked} of 200 cooked");
    }
}
