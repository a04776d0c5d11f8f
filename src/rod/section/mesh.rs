//! Quality triangulation of simple (possibly non-convex) polygons.
//!
//! Algorithm: incremental Bowyer–Watson Delaunay triangulation inside a large super-triangle, made
//! *conforming* to the polygon by splitting boundary segments that are missing or encroached
//! (a triangle apex inside the segment's diametral circle), then Ruppert-style refinement:
//! circumcentres of interior triangles that are too large or have an angle below the bound are
//! inserted, unless they encroach a segment, in which case that segment is split instead. The
//! result is a Delaunay mesh whose edges contain the polygon edges, graded from fine boundary
//! detail to the area bound in the interior (the reference uses the mesher "Triangle" with the
//! same two criteria, docs/design/MATH.md §3.2).
//!
//! Everything is deterministic: points are inserted in a fixed order and hash maps are only used
//! for lookups, never iterated.
//!
//! Cavity search is brute force over all triangles, with a cached circumcircle as a quick reject.
//! For the section meshes needed here (≤ ~10⁴ triangles) that costs milliseconds and avoids the
//! bookkeeping of point location.

use std::collections::VecDeque;
use std::hash::{BuildHasherDefault, Hasher};

use nalgebra::Vector2;
use thiserror::Error;

use super::polygon::orient;

type V2 = Vector2<f64>;

/// Multiplicative hasher for integer keys (the FxHash mixing step). The maps here are keyed by
/// vertex ids and sit in the innermost loops, where SipHash dominated the run time; hash-flooding
/// resistance is irrelevant for internally generated keys.
#[derive(Default, Clone, Copy)]
struct IdHasher(u64);

impl Hasher for IdHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(u64::from(b));
        }
    }
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn write_usize(&mut self, x: usize) {
        self.write_u64(x as u64);
    }
}

type HashMap<K, V> = std::collections::HashMap<K, V, BuildHasherDefault<IdHasher>>;

/// Even–odd point-in-polygon with the polygon edges bucketed into horizontal slabs, so a query
/// only tests the edges spanning its y (the test runs for every new triangle).
struct PolyIndex<'a> {
    poly: &'a [V2],
    y0: f64,
    inv_dy: f64,
    slabs: Vec<Vec<usize>>,
}

impl<'a> PolyIndex<'a> {
    fn new(poly: &'a [V2]) -> Self {
        let n = poly.len();
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in poly {
            lo = lo.min(p.y);
            hi = hi.max(p.y);
        }
        let ns = (n / 4).clamp(1, 256);
        let dy = ((hi - lo) / ns as f64).max(f64::MIN_POSITIVE);
        let mut slabs = vec![Vec::new(); ns];
        let slab = |y: f64| (((y - lo) / dy).floor().max(0.0) as usize).min(ns - 1);
        for i in 0..n {
            let (a, b) = (poly[i], poly[(i + 1) % n]);
            for s in slabs
                .iter_mut()
                .take(slab(a.y.max(b.y)) + 1)
                .skip(slab(a.y.min(b.y)))
            {
                s.push(i);
            }
        }
        PolyIndex {
            poly,
            y0: lo,
            inv_dy: 1.0 / dy,
            slabs,
        }
    }

    fn contains(&self, p: V2) -> bool {
        let ns = self.slabs.len();
        let f = (p.y - self.y0) * self.inv_dy;
        if !(f >= 0.0 && f < ns as f64 + 1.0) {
            return false;
        }
        let s = (f.floor() as usize).min(ns - 1);
        let n = self.poly.len();
        let mut inside = false;
        for &i in &self.slabs[s] {
            let (a, b) = (self.poly[i], self.poly[(i + 1) % n]);
            if (a.y > p.y) != (b.y > p.y) {
                let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
                if p.x < x {
                    inside = !inside;
                }
            }
        }
        inside
    }
}

/// Meshing failures (the input polygon is assumed valid and counter-clockwise).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SectionMeshError {
    #[error("invalid mesh parameters: {0}")]
    Params(String),
    #[error("mesh refinement exceeded {0} vertices (polygon too detailed or angles too acute)")]
    TooManyVertices(usize),
    #[error("triangulation failed: {0}")]
    Degenerate(String),
}

/// Quality bounds for [`triangulate`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshParams {
    /// Upper bound on the area of every triangle.
    pub max_area: f64,
    /// Angle bound (degrees): triangles with a smaller angle are refined. Ruppert's algorithm
    /// terminates for bounds up to ≈ 20.7° when the polygon has no angle below 60°; acute inputs
    /// stop improving once `max_vertices / 2` is reached.
    pub min_angle_deg: f64,
    /// Hard cap on the vertex count (guards against runaway refinement).
    pub max_vertices: usize,
}

/// A triangle mesh of a polygon.
#[derive(Clone, Debug, PartialEq)]
pub struct TriMesh {
    /// Vertex positions.
    pub vertices: Vec<V2>,
    /// Counter-clockwise vertex triples.
    pub triangles: Vec<[usize; 3]>,
    /// Boundary vertices in counter-clockwise order along the polygon (the polygon corners plus
    /// every inserted boundary point), starting at the polygon's first vertex.
    pub boundary: Vec<usize>,
}

impl TriMesh {
    /// Smallest interior angle over all triangles, in degrees.
    pub fn min_angle_deg(&self) -> f64 {
        let mut m = f64::INFINITY;
        for t in &self.triangles {
            for k in 0..3 {
                let a = self.vertices[t[k]];
                let b = self.vertices[t[(k + 1) % 3]];
                let c = self.vertices[t[(k + 2) % 3]];
                let (u, v) = (b - a, c - a);
                let ang = u.angle(&v).to_degrees();
                m = m.min(ang);
            }
        }
        m
    }

    /// Largest triangle area.
    pub fn max_area(&self) -> f64 {
        self.triangles
            .iter()
            .map(|t| {
                0.5 * orient(
                    self.vertices[t[0]],
                    self.vertices[t[1]],
                    self.vertices[t[2]],
                )
            })
            .fold(0.0, f64::max)
    }
}

#[derive(Clone, Copy, Debug)]
struct Tri {
    v: [usize; 3],
    cc: V2,
    r2: f64,
    alive: bool,
}

fn circumcircle(a: V2, b: V2, c: V2) -> (V2, f64) {
    // Relative to a for accuracy.
    let (u, w) = (b - a, c - a);
    let d = 2.0 * (u.x * w.y - u.y * w.x);
    let (u2, w2) = (u.norm_squared(), w.norm_squared());
    let ox = (w.y * u2 - u.y * w2) / d;
    let oy = (u.x * w2 - w.x * u2) / d;
    let o = V2::new(ox, oy);
    (a + o, o.norm_squared())
}

/// Is `p` strictly inside the circumcircle of the counter-clockwise triangle `(a, b, c)`?
/// Determinant evaluated relative to `p`, which keeps it accurate for nearby points.
fn in_circle(a: V2, b: V2, c: V2, p: V2) -> bool {
    let (ad, bd, cd) = (a - p, b - p, c - p);
    let det = ad.norm_squared() * (bd.x * cd.y - cd.x * bd.y)
        + bd.norm_squared() * (cd.x * ad.y - ad.x * cd.y)
        + cd.norm_squared() * (ad.x * bd.y - bd.x * ad.y);
    det > 0.0
}

struct Delaunay {
    pts: Vec<V2>,
    tris: Vec<Tri>,
    /// Directed edge (u, v) → the triangle that has it (counter-clockwise).
    edges: HashMap<(usize, usize), usize>,
    dead: usize,
    /// Scratch: per-triangle stamp for cavity membership.
    stamp: Vec<u32>,
    cur: u32,
    /// Starting triangle for point location (the last one created).
    hint: usize,
    /// Length scale for tolerances.
    scale: f64,
}

/// Outcome of a point insertion.
struct Inserted {
    vertex: usize,
    /// Vertex triples of the triangles removed.
    removed: Vec<[usize; 3]>,
    /// Indices of the triangles created.
    created: Vec<usize>,
}

impl Delaunay {
    fn new(lo: V2, hi: V2) -> Self {
        let c = 0.5 * (lo + hi);
        let d = (hi - lo).norm().max(f64::MIN_POSITIVE);
        // Far enough that no circumcircle of real points reaches the super vertices in practice,
        // close enough that rounding in the super triangle's circumcircle stays harmless.
        let s = 50.0 * d;
        let pts = vec![
            V2::new(c.x - s, c.y - s),
            V2::new(c.x + s, c.y - s),
            V2::new(c.x, c.y + s),
        ];
        let mut dt = Delaunay {
            pts,
            tris: Vec::new(),
            edges: HashMap::default(),
            dead: 0,
            stamp: Vec::new(),
            cur: 0,
            hint: 0,
            scale: d,
        };
        dt.add_tri([0, 1, 2]);
        dt
    }

    fn add_tri(&mut self, v: [usize; 3]) -> usize {
        let (cc, r2) = circumcircle(self.pts[v[0]], self.pts[v[1]], self.pts[v[2]]);
        let id = self.tris.len();
        self.tris.push(Tri {
            v,
            cc,
            r2,
            alive: true,
        });
        self.stamp.push(0);
        for k in 0..3 {
            self.edges.insert((v[k], v[(k + 1) % 3]), id);
        }
        id
    }

    fn kill_tri(&mut self, id: usize) {
        let v = self.tris[id].v;
        self.tris[id].alive = false;
        self.dead += 1;
        for k in 0..3 {
            let e = (v[k], v[(k + 1) % 3]);
            if self.edges.get(&e) == Some(&id) {
                self.edges.remove(&e);
            }
        }
    }

    /// Drops dead triangles once they dominate, so the brute-force scans stay proportional to
    /// the live mesh. Triangle indices change; callers keep vertex triples, not indices.
    fn maybe_compact(&mut self) {
        if self.dead < 1024 || self.dead * 2 < self.tris.len() {
            return;
        }
        self.tris.retain(|t| t.alive);
        self.dead = 0;
        self.stamp = vec![0; self.tris.len()];
        self.cur = 0;
        self.edges.clear();
        for (id, t) in self.tris.iter().enumerate() {
            for k in 0..3 {
                self.edges.insert((t.v[k], t.v[(k + 1) % 3]), id);
            }
        }
    }

    /// Index of the live triangle with vertices `v` (any rotation), if it still exists.
    fn find_tri(&self, v: [usize; 3]) -> Option<usize> {
        let id = *self.edges.get(&(v[0], v[1]))?;
        let t = &self.tris[id];
        (t.alive && t.v.contains(&v[2])).then_some(id)
    }

    fn next_stamp(&mut self) -> u32 {
        self.cur = self.cur.wrapping_add(1);
        if self.cur == 0 {
            self.stamp.iter_mut().for_each(|s| *s = 0);
            self.cur = 1;
        }
        self.cur
    }

    /// Visibility walk from the most recently created triangle to the triangle containing `p`
    /// (terminates on Delaunay triangulations). `None` if the walk leaves the super triangle or
    /// does not settle.
    fn locate(&self, p: V2) -> Option<usize> {
        let mut t = self.hint;
        if t >= self.tris.len() || !self.tris[t].alive {
            t = self.tris.iter().rposition(|t| t.alive)?;
        }
        let mut prev = usize::MAX;
        for _ in 0..self.tris.len() + 16 {
            let v = self.tris[t].v;
            let mut next = None;
            for k in 0..3 {
                let (u, w) = (v[k], v[(k + 1) % 3]);
                if orient(self.pts[u], self.pts[w], p) < 0.0 {
                    let n = *self.edges.get(&(w, u))?;
                    // Avoid stepping straight back (possible with rounding at a shared edge).
                    if n != prev {
                        next = Some(n);
                        break;
                    }
                }
            }
            match next {
                None => return Some(t),
                Some(n) => {
                    prev = t;
                    t = n;
                }
            }
        }
        None
    }

    /// Inserts `p`; returns `None` when `p` coincides with an existing vertex of the cavity or no
    /// valid cavity exists (then nothing changed).
    fn insert(&mut self, p: V2) -> Option<Inserted> {
        self.insert_near(p, self.hint)
    }

    /// As [`Self::insert`], starting point location at triangle `start` (e.g. the triangle
    /// whose circumcentre is inserted).
    fn insert_near(&mut self, p: V2, start: usize) -> Option<Inserted> {
        self.hint = start;
        let tol = 1e-13 * self.scale;
        let mark = self.next_stamp();
        let mut cavity: Vec<usize> = Vec::new();
        match self.locate(p) {
            Some(t0) => {
                // Grow the cavity from the containing triangle across edges whose far triangle
                // also has p in its circumcircle (connected by construction).
                cavity.push(t0);
                self.stamp[t0] = mark;
                let mut i = 0;
                while i < cavity.len() {
                    let v = self.tris[cavity[i]].v;
                    i += 1;
                    for k in 0..3 {
                        let (u, w) = (v[k], v[(k + 1) % 3]);
                        if let Some(&n) = self.edges.get(&(w, u)) {
                            if self.stamp[n] != mark {
                                let [a, b, c] = self.tris[n].v;
                                if in_circle(self.pts[a], self.pts[b], self.pts[c], p) {
                                    self.stamp[n] = mark;
                                    cavity.push(n);
                                }
                            }
                        }
                    }
                }
            }
            None => {
                // Walk failed (only conceivable through rounding): brute-force fallback.
                for (id, t) in self.tris.iter().enumerate() {
                    if !t.alive {
                        continue;
                    }
                    let d2 = (p - t.cc).norm_squared();
                    if d2 > t.r2 * (1.0 + 1e-9) {
                        continue;
                    }
                    let [a, b, c] = t.v;
                    if in_circle(self.pts[a], self.pts[b], self.pts[c], p) {
                        cavity.push(id);
                    }
                }
            }
        }
        for &id in &cavity {
            self.stamp[id] = mark;
        }
        // Make the cavity star-shaped with respect to p: rounding in the in-circle test can
        // otherwise leave a boundary edge that p does not see, producing inverted triangles.
        let mut boundary: Vec<(usize, usize)>;
        let mut guard = 0;
        loop {
            guard += 1;
            if guard > 1000 || cavity.is_empty() {
                for &id in &cavity {
                    self.stamp[id] = 0;
                }
                return None;
            }
            boundary = Vec::new();
            let mut fix: Option<(usize, Option<usize>)> = None; // (remove, add)
            'outer: for &id in &cavity {
                let v = self.tris[id].v;
                for k in 0..3 {
                    let (u, w) = (v[k], v[(k + 1) % 3]);
                    let nb = self.edges.get(&(w, u)).copied();
                    let inside = nb.is_some_and(|n| self.stamp[n] == mark);
                    if inside {
                        continue;
                    }
                    let o = orient(self.pts[u], self.pts[w], p);
                    if o <= tol * (self.pts[w] - self.pts[u]).norm() {
                        let [a, b, c] = v;
                        let contains_p = orient(self.pts[a], self.pts[b], p) >= -tol * self.scale
                            && orient(self.pts[b], self.pts[c], p) >= -tol * self.scale
                            && orient(self.pts[c], self.pts[a], p) >= -tol * self.scale;
                        fix = Some(if contains_p {
                            (usize::MAX, nb)
                        } else {
                            (id, None)
                        });
                        break 'outer;
                    }
                    boundary.push((u, w));
                }
            }
            match fix {
                None => break,
                Some((rm, add)) => {
                    if rm != usize::MAX {
                        self.stamp[rm] = 0;
                        cavity.retain(|&c| c != rm);
                    } else if let Some(n) = add {
                        self.stamp[n] = mark;
                        cavity.push(n);
                    } else {
                        // p on the outer hull edge: cannot happen inside the super triangle.
                        for &id in &cavity {
                            self.stamp[id] = 0;
                        }
                        return None;
                    }
                }
            }
        }
        // Reject duplicates: p (nearly) equal to a cavity vertex.
        for &(u, _) in &boundary {
            if (self.pts[u] - p).norm() <= 1e-12 * self.scale {
                for &id in &cavity {
                    self.stamp[id] = 0;
                }
                return None;
            }
        }
        let vertex = self.pts.len();
        self.pts.push(p);
        let mut removed = Vec::with_capacity(cavity.len());
        for &id in &cavity {
            removed.push(self.tris[id].v);
            self.kill_tri(id);
        }
        let mut created = Vec::with_capacity(boundary.len());
        for (u, w) in boundary {
            created.push(self.add_tri([u, w, vertex]));
        }
        if let Some(&last) = created.last() {
            self.hint = last;
        }
        Some(Inserted {
            vertex,
            removed,
            created,
        })
    }
}

/// Boundary segment bookkeeping (directed counter-clockwise, interior on the left).
struct Segments {
    list: Vec<(usize, usize, bool)>, // (a, b, alive)
    index: HashMap<(usize, usize), usize>,
}

impl Segments {
    fn add(&mut self, a: usize, b: usize) -> usize {
        let id = self.list.len();
        self.list.push((a, b, true));
        self.index.insert((a, b), id);
        id
    }
    fn remove(&mut self, id: usize) {
        let (a, b, _) = self.list[id];
        self.list[id].2 = false;
        self.index.remove(&(a, b));
    }
}

struct Mesher<'a> {
    dt: Delaunay,
    segs: Segments,
    inside: PolyIndex<'a>,
    /// Vertex ids of the polygon corners (for concentric-shell splitting at acute corners).
    corner_angle: HashMap<usize, f64>,
    seg_queue: VecDeque<usize>,
    max_vertices: usize,
    /// Triangles created since the refinement loop last looked (candidates for refinement).
    recent: Vec<usize>,
}

impl Mesher<'_> {
    /// After an insertion, re-examine every segment whose incident triangles changed.
    fn touch_segments(&mut self, ins: &Inserted) {
        for v in &ins.removed {
            for k in 0..3 {
                let (a, b) = (v[k], v[(k + 1) % 3]);
                for e in [(a, b), (b, a)] {
                    if let Some(&s) = self.segs.index.get(&e) {
                        self.seg_queue.push_back(s);
                    }
                }
            }
        }
    }

    fn check_vertices(&self) -> Result<(), SectionMeshError> {
        if self.dt.pts.len() > self.max_vertices {
            Err(SectionMeshError::TooManyVertices(self.max_vertices))
        } else {
            Ok(())
        }
    }

    /// Split point of segment (a, b): the midpoint, except next to an acute polygon corner where
    /// the split lies on a circle of power-of-two radius around the corner ("concentric shells",
    /// Ruppert/Shewchuk), which prevents endless mutual encroachment of the two corner edges.
    fn split_point(&self, a: usize, b: usize) -> V2 {
        let (pa, pb) = (self.dt.pts[a], self.dt.pts[b]);
        let l = (pb - pa).norm();
        let acute = |v: usize| self.corner_angle.get(&v).is_some_and(|&ang| ang < 60.0);
        let (ca, cb) = (acute(a), acute(b));
        if ca != cb {
            let (corner, other) = if ca { (pa, pb) } else { (pb, pa) };
            let unit = self.dt.scale * 2f64.powi(-30);
            let target = 0.5 * l;
            let k = (target / unit).log2().round();
            let mut r = unit * 2f64.powf(k);
            if r >= 0.75 * l || r <= 0.25 * l {
                r = target;
            }
            return corner + (other - corner) * (r / l);
        }
        0.5 * (pa + pb)
    }

    fn split_segment(&mut self, s: usize) -> Result<(), SectionMeshError> {
        let (a, b, alive) = self.segs.list[s];
        if !alive {
            return Ok(());
        }
        let m = self.split_point(a, b);
        let start = self.dt.edges.get(&(a, b)).copied().unwrap_or(self.dt.hint);
        let ins = self.dt.insert_near(m, start).ok_or_else(|| {
            SectionMeshError::Degenerate(format!(
                "could not split boundary segment {:?} -> {:?} at {:?} ({} vertices)",
                self.dt.pts[a],
                self.dt.pts[b],
                m,
                self.dt.pts.len()
            ))
        })?;
        self.segs.remove(s);
        let s1 = self.segs.add(a, ins.vertex);
        let s2 = self.segs.add(ins.vertex, b);
        self.seg_queue.push_back(s1);
        self.seg_queue.push_back(s2);
        self.touch_segments(&ins);
        self.recent.extend(ins.created.iter().copied());
        self.check_vertices()
    }

    /// Is segment s present in the triangulation and free of encroachment by its inner apex?
    fn segment_ok(&self, s: usize) -> bool {
        let (a, b, alive) = self.segs.list[s];
        if !alive {
            return true;
        }
        let Some(&t) = self.dt.edges.get(&(a, b)) else {
            return false;
        };
        let v = self.dt.tris[t].v;
        let c = v.into_iter().find(|&x| x != a && x != b).unwrap_or(a);
        let (pa, pb, pc) = (self.dt.pts[a], self.dt.pts[b], self.dt.pts[c]);
        // Apex strictly inside the diametral circle ⇔ obtuse angle at the apex.
        (pa - pc).dot(&(pb - pc)) >= 0.0
    }

    fn drain_segments(&mut self) -> Result<(), SectionMeshError> {
        while let Some(s) = self.seg_queue.pop_front() {
            if !self.segment_ok(s) {
                self.split_segment(s)?;
            }
        }
        Ok(())
    }

    /// Is the smallest angle of `t` at a vertex whose two incident triangle edges are both
    /// boundary segments?
    fn skinny_at_segment_corner(&self, t: &Tri) -> bool {
        let v = t.v;
        let p = [self.dt.pts[v[0]], self.dt.pts[v[1]], self.dt.pts[v[2]]];
        // The smallest angle is opposite the shortest edge; edge k joins v[k+1] and v[k+2].
        let len = |k: usize| (p[(k + 1) % 3] - p[(k + 2) % 3]).norm_squared();
        let k = (0..3)
            .min_by(|&i, &j| len(i).total_cmp(&len(j)))
            .unwrap_or(0);
        let is_seg = |a: usize, b: usize| {
            self.segs.index.contains_key(&(a, b)) || self.segs.index.contains_key(&(b, a))
        };
        is_seg(v[k], v[(k + 1) % 3]) && is_seg(v[k], v[(k + 2) % 3])
    }

    fn is_interior(&self, v: [usize; 3]) -> bool {
        if v.iter().any(|&x| x < 3) {
            return false;
        }
        let c = (self.dt.pts[v[0]] + self.dt.pts[v[1]] + self.dt.pts[v[2]]) / 3.0;
        self.inside.contains(c)
    }
}

/// Triangulates a valid, counter-clockwise simple polygon (see
/// [`super::polygon::validate_simple_polygon`]) with the given quality bounds.
pub fn triangulate(poly: &[V2], params: &MeshParams) -> Result<TriMesh, SectionMeshError> {
    check_params(poly, params)?;
    let (mut m, ids) = Mesher::conforming(poly, params)?;
    m.refine(params)?;
    m.extract(ids[0])
}

/// Refuses mesh parameters outside their ranges and polygons with fewer than 3 vertices.
fn check_params(poly: &[V2], params: &MeshParams) -> Result<(), SectionMeshError> {
    if !(params.max_area.is_finite() && params.max_area > 0.0) {
        return Err(SectionMeshError::Params(format!(
            "max_area must be positive, got {}",
            params.max_area
        )));
    }
    if !(params.min_angle_deg >= 0.0 && params.min_angle_deg <= 30.0) {
        return Err(SectionMeshError::Params(format!(
            "min_angle_deg must lie in [0, 30], got {}",
            params.min_angle_deg
        )));
    }
    if poly.len() < 3 {
        return Err(SectionMeshError::Params(
            "polygon has fewer than 3 vertices".into(),
        ));
    }
    Ok(())
}

/// The refinement criteria of Ruppert's algorithm: the area bound and the smallest angle.
struct QualityBounds {
    max_area: f64,
    /// `sin` of the smallest allowed angle.
    sin_min: f64,
}

impl QualityBounds {
    /// Is `t` too large, or (with `quality`) too skinny?
    fn bad(&self, dt: &Delaunay, t: &Tri, quality: bool) -> bool {
        let [a, b, c] = t.v;
        let (pa, pb, pc) = (dt.pts[a], dt.pts[b], dt.pts[c]);
        let area = 0.5 * orient(pa, pb, pc);
        if area > self.max_area {
            return true;
        }
        if !quality {
            return false;
        }
        let lmin2 = (pb - pa)
            .norm_squared()
            .min((pc - pb).norm_squared())
            .min((pa - pc).norm_squared());
        // Smallest angle θ satisfies sin θ = l_min / (2R).
        lmin2 < 4.0 * t.r2 * self.sin_min * self.sin_min * (1.0 - 1e-12)
    }
}

impl<'a> Mesher<'a> {
    /// The conforming Delaunay triangulation of the polygon: its vertices (ids returned in
    /// polygon order), their interior corner angles, and its edges as segments, split until
    /// none is encroached.
    fn conforming(
        poly: &'a [V2],
        params: &MeshParams,
    ) -> Result<(Self, Vec<usize>), SectionMeshError> {
        let n = poly.len();
        let (mut lo, mut hi) = (poly[0], poly[0]);
        for p in poly {
            lo = lo.inf(p);
            hi = hi.sup(p);
        }
        let mut m = Mesher {
            dt: Delaunay::new(lo, hi),
            segs: Segments {
                list: Vec::new(),
                index: HashMap::default(),
            },
            inside: PolyIndex::new(poly),
            corner_angle: HashMap::default(),
            seg_queue: VecDeque::new(),
            max_vertices: params.max_vertices.max(n + 3),
            recent: Vec::new(),
        };
        let mut ids = Vec::with_capacity(n);
        for &p in poly {
            let ins = m
                .dt
                .insert(p)
                .ok_or_else(|| SectionMeshError::Degenerate("duplicate polygon vertex".into()))?;
            ids.push(ins.vertex);
        }
        for i in 0..n {
            let (prev, cur, next) = (poly[(i + n - 1) % n], poly[i], poly[(i + 1) % n]);
            // Interior angle at a CCW corner.
            let (u, w) = (next - cur, prev - cur);
            let mut ang = w.y.atan2(w.x) - u.y.atan2(u.x);
            if ang < 0.0 {
                ang += std::f64::consts::TAU;
            }
            m.corner_angle.insert(ids[i], ang.to_degrees());
        }
        for i in 0..n {
            let s = m.segs.add(ids[i], ids[(i + 1) % n]);
            m.seg_queue.push_back(s);
        }
        m.drain_segments()?;
        m.recent.clear();
        Ok((m, ids))
    }
}

impl Mesher<'_> {
    /// Ruppert refinement: bad interior triangles are queued and refined (circumcentre
    /// insertion or segment splits) until none is left.
    fn refine(&mut self, params: &MeshParams) -> Result<(), SectionMeshError> {
        let bounds = QualityBounds {
            max_area: params.max_area,
            sin_min: params.min_angle_deg.to_radians().sin(),
        };
        let mut queue: VecDeque<[usize; 3]> = VecDeque::new();
        for t in self.dt.tris.iter().filter(|t| t.alive) {
            if self.is_interior(t.v) && bounds.bad(&self.dt, t, true) {
                queue.push_back(t.v);
            }
        }
        // Quality refinement stops at half the cap (acute inputs may never satisfy the angle
        // bound); the area bound is always enforced.
        let quality_cap = self.max_vertices / 2;
        let mut warned = false;
        while let Some(v) = queue.pop_front() {
            if !warned && self.dt.pts.len() >= quality_cap {
                warned = true;
                tracing::warn!(
                    "section mesh: angle refinement stopped at {} vertices; only the area bound is enforced",
                    self.dt.pts.len()
                );
            }
            let Some(id) = self.dt.find_tri(v) else {
                continue;
            };
            let quality = self.dt.pts.len() < quality_cap;
            let t = self.dt.tris[id];
            if !bounds.bad(&self.dt, &t, quality) {
                continue;
            }
            let area_bad = bounds.bad(&self.dt, &t, false);
            if !area_bad && self.skinny_at_segment_corner(&t) {
                // A small angle between two boundary segments is an input feature (an acute
                // polygon corner, after splitting): refining it would cascade into the corner
                // forever.
                continue;
            }
            if !self.refine_triangle(v, id, &t, area_bad, &mut queue)? {
                continue;
            }
            let quality = self.dt.pts.len() < quality_cap;
            for id in std::mem::take(&mut self.recent) {
                let t = self.dt.tris[id];
                if t.alive && self.is_interior(t.v) && bounds.bad(&self.dt, &t, quality) {
                    queue.push_back(t.v);
                }
            }
            self.dt.maybe_compact();
        }
        Ok(())
    }

    /// Refines the bad triangle `t` (vertices `v`, id `id`): splits the segments its
    /// circumcentre encroaches (and re-queues `v`), or inserts the circumcentre. Returns
    /// whether the mesh changed (false: the triangle is given up or skipped).
    fn refine_triangle(
        &mut self,
        v: [usize; 3],
        id: usize,
        t: &Tri,
        area_bad: bool,
        queue: &mut VecDeque<[usize; 3]>,
    ) -> Result<bool, SectionMeshError> {
        let c = t.cc;
        // Segments encroached by the circumcentre are split instead of inserting it.
        let mut enc: Vec<usize> = Vec::new();
        let mut too_short = false;
        for (s, &(a, b, alive)) in self.segs.list.iter().enumerate() {
            if !alive {
                continue;
            }
            let (pa, pb) = (self.dt.pts[a], self.dt.pts[b]);
            if (pa - c).dot(&(pb - c)) < 0.0 {
                enc.push(s);
                too_short |= (pb - pa).norm() < 1e-4 * self.dt.scale;
            }
        }
        if too_short && !area_bad {
            // Quality-only refinement that would split ever-shorter boundary segments (happens
            // near acute corners): give up on this triangle's angle instead.
            return Ok(false);
        }
        if !enc.is_empty() {
            for s in enc {
                self.split_segment(s)?;
            }
            self.drain_segments()?;
            queue.push_back(v);
        } else {
            if !self.inside.contains(c) {
                // Cannot happen for a conforming mesh without encroached segments; skip safely.
                return Ok(false);
            }
            match self.dt.insert_near(c, id) {
                Some(ins) => {
                    self.touch_segments(&ins);
                    self.recent.extend(ins.created.iter().copied());
                    self.check_vertices()?;
                    self.drain_segments()?;
                }
                None => return Ok(false),
            }
        }
        Ok(true)
    }

    /// The interior triangles with their vertices renumbered (dropping the super vertices),
    /// and the boundary walked from the polygon corner `start`.
    fn extract(&self, start: usize) -> Result<TriMesh, SectionMeshError> {
        let mut map = vec![usize::MAX; self.dt.pts.len()];
        let mut vertices = Vec::new();
        let mut triangles = Vec::new();
        for t in self.dt.tris.iter().filter(|t| t.alive) {
            if !self.is_interior(t.v) {
                continue;
            }
            let mut tri = [0; 3];
            for (slot, &g) in tri.iter_mut().zip(&t.v) {
                if map[g] == usize::MAX {
                    map[g] = vertices.len();
                    vertices.push(self.dt.pts[g]);
                }
                *slot = map[g];
            }
            triangles.push(tri);
        }
        let boundary = self.boundary_chain(&map, start)?;
        Ok(TriMesh {
            vertices,
            triangles,
            boundary,
        })
    }

    /// The boundary chain in local numbering (`map`), walked along the live segments from the
    /// polygon corner `start`.
    fn boundary_chain(&self, map: &[usize], start: usize) -> Result<Vec<usize>, SectionMeshError> {
        let mut next: HashMap<usize, usize> = HashMap::default();
        for &(a, b, alive) in &self.segs.list {
            if alive {
                next.insert(a, b);
            }
        }
        let mut boundary = Vec::with_capacity(next.len());
        let mut cur = start;
        loop {
            let local = map[cur];
            if local == usize::MAX {
                return Err(SectionMeshError::Degenerate(
                    "boundary vertex not used by any interior triangle".into(),
                ));
            }
            boundary.push(local);
            cur = *next
                .get(&cur)
                .ok_or_else(|| SectionMeshError::Degenerate("broken boundary chain".into()))?;
            if cur == start {
                break;
            }
            if boundary.len() > next.len() {
                return Err(SectionMeshError::Degenerate(
                    "boundary chain does not close".into(),
                ));
            }
        }
        Ok(boundary)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rod::section::polygon::signed_area;

    fn v(x: f64, y: f64) -> V2 {
        V2::new(x, y)
    }

    fn check_mesh(poly: &[V2], params: &MeshParams) -> TriMesh {
        let mesh = triangulate(poly, params).unwrap();
        let area: f64 = mesh
            .triangles
            .iter()
            .map(|t| {
                0.5 * orient(
                    mesh.vertices[t[0]],
                    mesh.vertices[t[1]],
                    mesh.vertices[t[2]],
                )
            })
            .sum();
        // Conforming mesh: triangle areas sum to the polygon area up to rounding (1e-13 relative
        // allows ~10⁴ additions of ulp-level errors).
        let a = signed_area(poly);
        assert!((area - a).abs() < 1e-13 * a, "area {area} vs {a}");
        // Every triangle positive (no inverted elements).
        for t in &mesh.triangles {
            assert!(
                orient(
                    mesh.vertices[t[0]],
                    mesh.vertices[t[1]],
                    mesh.vertices[t[2]]
                ) > 0.0
            );
        }
        // Every edge is shared by at most two triangles; boundary edges (count 1) are exactly the
        // boundary chain.
        let mut count: HashMap<(usize, usize), usize> = HashMap::default();
        for t in &mesh.triangles {
            for k in 0..3 {
                let (a, b) = (t[k], t[(k + 1) % 3]);
                *count.entry((a.min(b), a.max(b))).or_insert(0) += 1;
            }
        }
        let nb = count.values().filter(|&&c| c == 1).count();
        assert!(count.values().all(|&c| c <= 2));
        assert_eq!(nb, mesh.boundary.len());
        assert!(mesh.max_area() <= params.max_area);
        mesh
    }

    #[test]
    fn rectangle_mesh_meets_quality_bounds() {
        let poly = [v(-0.5, -0.1), v(0.5, -0.1), v(0.5, 0.1), v(-0.5, 0.1)];
        let params = MeshParams {
            max_area: 2e-4,
            min_angle_deg: 20.0,
            max_vertices: 100_000,
        };
        let mesh = check_mesh(&poly, &params);
        assert!(
            mesh.min_angle_deg() >= 20.0 - 1e-9,
            "{}",
            mesh.min_angle_deg()
        );
        // Determinism: a second run gives the identical mesh.
        assert_eq!(mesh, triangulate(&poly, &params).unwrap());
    }

    #[test]
    fn l_shape_and_acute_polygon_mesh() {
        let l = [
            v(0.0, 0.0),
            v(1.0, 0.0),
            v(1.0, 0.2),
            v(0.2, 0.2),
            v(0.2, 1.0),
            v(0.0, 1.0),
        ];
        let params = MeshParams {
            max_area: 1e-3,
            min_angle_deg: 20.0,
            max_vertices: 100_000,
        };
        let mesh = check_mesh(&l, &params);
        assert!(mesh.min_angle_deg() >= 20.0 - 1e-9);
        // A thin wedge with a 10° tip: only conformity and the area bound are guaranteed.
        let a = 10f64.to_radians();
        let wedge = [v(0.0, 0.0), v(1.0, 0.0), v(a.cos(), a.sin())];
        check_mesh(&wedge, &params);
        // A five-pointed star: 36° tips and re-entrant corners.
        let star: Vec<V2> = (0..10)
            .map(|i| {
                let r = if i % 2 == 0 { 1.0 } else { 0.382 };
                let t = std::f64::consts::PI * i as f64 / 5.0;
                v(r * t.cos(), r * t.sin())
            })
            .collect();
        let mesh = check_mesh(&star, &params);
        // 36° tips are below Ruppert's 60° guarantee, but the concentric-shell splits still
        // reach the 20° bound here (measured 26.2°).
        assert!(
            mesh.min_angle_deg() >= 20.0 - 1e-9,
            "{}",
            mesh.min_angle_deg()
        );
    }
}
