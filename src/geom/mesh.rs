//! Triangle meshes: validation, bounding boxes, exact closest points with region classification
//! through an AABB tree (docs/design/MATH.md §6.3), the region-dependent Hessian blocks of the
//! squared distance (§6.4), and target-deviation statistics (§11.2).

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use thiserror::Error;

/// Errors from building a mesh or computing statistics.
#[derive(Debug, Error, PartialEq)]
pub enum MeshError {
    #[error("the mesh has no faces")]
    NoFaces,
    #[error("vertex {index} is not finite")]
    NonFiniteVertex { index: usize },
    #[error("face {face} names vertex {index}, but there are only {num_vertices} vertices")]
    IndexOutOfRange {
        face: usize,
        index: usize,
        num_vertices: usize,
    },
    #[error("face {face} repeats a vertex index (combinatorially degenerate)")]
    RepeatedIndex { face: usize },
    #[error("no samples to compute statistics of")]
    EmptySample,
    #[error("sample {index} is not finite")]
    NonFiniteSample { index: usize },
}

/// A validated triangle mesh: finite vertices, at least one face, every face naming three
/// distinct in-range vertices. Geometrically degenerate (zero-area) faces are allowed — scanned
/// meshes contain them — and handled by the closest-point code; see [`TriMesh::degenerate_faces`].
#[derive(Clone, Debug, PartialEq)]
pub struct TriMesh {
    vertices: Vec<Vector3<f64>>,
    faces: Vec<[usize; 3]>,
}

/// Where on a triangle a closest point lies (§6.3). Vertex and edge indices are global mesh
/// vertex indices; edges are stored with the smaller index first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Region {
    Face,
    Edge(usize, usize),
    Vertex(usize),
}

/// Result of a closest-point query.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeshClosestPoint {
    /// Closest point on the mesh.
    pub point: Vector3<f64>,
    /// `|p − point|²`.
    pub squared_distance: f64,
    /// Face on which the closest point was found (the smallest index among exact ties).
    pub face: usize,
    /// Face interior, edge or vertex (§6.3).
    pub region: Region,
    /// Barycentric coordinates of `point` in `face` (exact zeros off the face interior).
    pub barycentric: [f64; 3],
}

impl MeshClosestPoint {
    /// Euclidean distance `|p − point|`.
    pub fn distance(&self) -> f64 {
        self.squared_distance.sqrt()
    }
}

impl TriMesh {
    /// Validates and builds a mesh.
    pub fn new(vertices: Vec<Vector3<f64>>, faces: Vec<[usize; 3]>) -> Result<Self, MeshError> {
        if faces.is_empty() {
            return Err(MeshError::NoFaces);
        }
        if let Some(index) = vertices
            .iter()
            .position(|v| !v.iter().all(|c| c.is_finite()))
        {
            return Err(MeshError::NonFiniteVertex { index });
        }
        let nv = vertices.len();
        for (f, tri) in faces.iter().enumerate() {
            if let Some(&index) = tri.iter().find(|&&i| i >= nv) {
                return Err(MeshError::IndexOutOfRange {
                    face: f,
                    index,
                    num_vertices: nv,
                });
            }
            if tri[0] == tri[1] || tri[1] == tri[2] || tri[0] == tri[2] {
                return Err(MeshError::RepeatedIndex { face: f });
            }
        }
        Ok(TriMesh { vertices, faces })
    }

    /// Builds a mesh from plain arrays (the JSON layout).
    pub fn from_arrays(vertices: &[[f64; 3]], faces: &[[usize; 3]]) -> Result<Self, MeshError> {
        Self::new(
            vertices
                .iter()
                .map(|v| Vector3::new(v[0], v[1], v[2]))
                .collect(),
            faces.to_vec(),
        )
    }

    /// Vertex positions.
    pub fn vertices(&self) -> &[Vector3<f64>] {
        &self.vertices
    }

    /// Vertex positions as coordinate arrays (the form the writers take).
    pub fn vertex_arrays(&self) -> Vec<[f64; 3]> {
        self.vertices.iter().map(|v| [v.x, v.y, v.z]).collect()
    }

    /// Faces as vertex-index triples.
    pub fn faces(&self) -> &[[usize; 3]] {
        &self.faces
    }

    /// Axis-aligned bounding box `(min, max)` of all vertices.
    pub fn bbox(&self) -> (Vector3<f64>, Vector3<f64>) {
        bbox(&self.vertices)
    }

    /// Bounding-box diagonal of the vertices (`l0_T` of §11.2).
    pub fn bbox_diagonal(&self) -> f64 {
        bbox_diagonal(&self.vertices)
    }

    fn corners(&self, f: usize) -> [Vector3<f64>; 3] {
        let [a, b, c] = self.faces[f];
        [self.vertices[a], self.vertices[b], self.vertices[c]]
    }

    /// Unit normal of face `f` (right-hand rule on the vertex order), `None` if its area is zero
    /// or `f` is out of range.
    pub fn face_normal(&self, f: usize) -> Option<Vector3<f64>> {
        if f >= self.faces.len() {
            return None;
        }
        let [a, b, c] = self.corners(f);
        let n = (b - a).cross(&(c - a));
        let len = n.norm();
        (len > 0.0).then(|| n / len)
    }

    /// Faces whose area is at most `rel_tol` times the squared longest edge (numerically
    /// zero-area). Closest points still work on them; this is a diagnostic for importers.
    pub fn degenerate_faces(&self, rel_tol: f64) -> Vec<usize> {
        (0..self.faces.len())
            .filter(|&f| {
                let [a, b, c] = self.corners(f);
                let lmax = (b - a)
                    .norm_squared()
                    .max((c - b).norm_squared())
                    .max((a - c).norm_squared());
                0.5 * (b - a).cross(&(c - a)).norm() <= rel_tol * lmax
            })
            .collect()
    }

    /// Closest point of face `f` to `p`.
    pub fn closest_point_on_face(&self, f: usize, p: &Vector3<f64>) -> MeshClosestPoint {
        let [a, b, c] = self.corners(f);
        let (q, bary) = closest_point_triangle(p, &a, &b, &c);
        let tri = self.faces[f];
        MeshClosestPoint {
            point: q,
            squared_distance: (p - q).norm_squared(),
            face: f,
            region: region_from_barycentric(&tri, &bary),
            barycentric: bary,
        }
    }

    /// Exact closest point by testing every face (reference for the tree; O(#faces)).
    pub fn closest_point_brute_force(&self, p: &Vector3<f64>) -> MeshClosestPoint {
        let mut best = self.closest_point_on_face(0, p);
        for f in 1..self.faces.len() {
            let c = self.closest_point_on_face(f, p);
            if c.squared_distance < best.squared_distance {
                best = c;
            }
        }
        best
    }

    /// Hessian block of `½|p − P(p)|²` for the region of a closest point (§6.4):
    /// `n nᵀ` on a face, `I − ê êᵀ` on an edge, `I` at a vertex (region switches ignored).
    pub fn distance_hessian(&self, cp: &MeshClosestPoint) -> Matrix3<f64> {
        match cp.region {
            Region::Face => match self.face_normal(cp.face) {
                Some(n) => n * n.transpose(),
                // A face region is never reported for a zero-area face; identity is the safe
                // (convex) fallback should it ever happen.
                None => Matrix3::identity(),
            },
            Region::Edge(i, j) => {
                let e = self.vertices[j] - self.vertices[i];
                let len = e.norm();
                if len > 0.0 {
                    let e = e / len;
                    Matrix3::identity() - e * e.transpose()
                } else {
                    Matrix3::identity()
                }
            }
            Region::Vertex(_) => Matrix3::identity(),
        }
    }
}

/// Axis-aligned bounding box of points; `(+∞, −∞)` for an empty slice.
pub fn bbox(points: &[Vector3<f64>]) -> (Vector3<f64>, Vector3<f64>) {
    let mut lo = Vector3::repeat(f64::INFINITY);
    let mut hi = Vector3::repeat(f64::NEG_INFINITY);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (lo, hi)
}

/// Bounding-box diagonal of points (0 for fewer than one point).
pub fn bbox_diagonal(points: &[Vector3<f64>]) -> f64 {
    if points.is_empty() {
        return 0.0;
    }
    let (lo, hi) = bbox(points);
    (hi - lo).norm()
}

/// Thickness of a point cloud across its best-fitting plane: the extent of the points along
/// the direction of least variance (the smallest principal axis of their covariance), so it
/// does not depend on how the cloud is oriented. 0 for fewer than three points.
pub fn out_of_plane_extent(points: &[Vector3<f64>]) -> f64 {
    if points.len() < 3 {
        return 0.0;
    }
    let centre = points.iter().sum::<Vector3<f64>>() / points.len() as f64;
    let covariance = points
        .iter()
        .map(|p| (p - centre) * (p - centre).transpose())
        .sum::<Matrix3<f64>>();
    let eigen = covariance.symmetric_eigen();
    let (least, _) = eigen
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))
        .expect("three eigenvalues");
    let normal = eigen.eigenvectors.column(least).into_owned();
    let (lo, hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            let h = (p - centre).dot(&normal);
            (lo.min(h), hi.max(h))
        });
    hi - lo
}

/// Region from barycentric coordinates: a zero coordinate puts the point on the opposite edge,
/// two zeros on the remaining vertex (§6.3: "a barycentric coordinate equal to zero").
fn region_from_barycentric(tri: &[usize; 3], bary: &[f64; 3]) -> Region {
    let zeros = bary.iter().filter(|&&b| b == 0.0).count();
    match zeros {
        0 => Region::Face,
        1 => {
            let k = bary.iter().position(|&b| b == 0.0).unwrap_or(0);
            let (i, j) = (tri[(k + 1) % 3], tri[(k + 2) % 3]);
            Region::Edge(i.min(j), i.max(j))
        }
        _ => {
            let k = bary.iter().position(|&b| b != 0.0).unwrap_or(0);
            Region::Vertex(tri[k])
        }
    }
}

/// Closest point on segment `ab`, returned as the parameter `t ∈ [0, 1]` (exactly 0/1 at ends).
fn segment_param(p: &Vector3<f64>, a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    let ab = b - a;
    let len2 = ab.norm_squared();
    if len2 <= 0.0 {
        return 0.0;
    }
    // Finite because len2 > 0; clamp returns exactly 0 or 1 at the ends (vertex regions).
    ((p - a).dot(&ab) / len2).clamp(0.0, 1.0)
}

/// Exact closest point of triangle `abc` to `p` by Voronoi-region tests (Ericson, Real-Time
/// Collision Detection §5.1.5). Returns the point and its barycentric coordinates, which are
/// exactly zero in edge and vertex regions. Zero-area triangles fall back to the closest point
/// on their three edges so no division by zero can occur.
pub fn closest_point_triangle(
    p: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> (Vector3<f64>, [f64; 3]) {
    let ab = b - a;
    let ac = c - a;
    let ap = p - a;
    let d1 = ab.dot(&ap);
    let d2 = ac.dot(&ap);
    if d1 <= 0.0 && d2 <= 0.0 {
        return (*a, [1.0, 0.0, 0.0]);
    }
    let bp = p - b;
    let d3 = ab.dot(&bp);
    let d4 = ac.dot(&bp);
    if d3 >= 0.0 && d4 <= d3 {
        return (*b, [0.0, 1.0, 0.0]);
    }
    let cp = p - c;
    let d5 = ab.dot(&cp);
    let d6 = ac.dot(&cp);
    if d6 >= 0.0 && d5 <= d6 {
        return (*c, [0.0, 0.0, 1.0]);
    }
    let area2 = ab.cross(&ac).norm_squared();
    if area2 <= f64::EPSILON * f64::EPSILON * ab.norm_squared() * ac.norm_squared() {
        return degenerate_triangle_closest(p, a, b, c);
    }
    let vc = d1 * d4 - d3 * d2;
    if vc <= 0.0 && d1 >= 0.0 && d3 <= 0.0 {
        let v = d1 / (d1 - d3);
        return (a + ab * v, [1.0 - v, v, 0.0]);
    }
    let vb = d5 * d2 - d1 * d6;
    if vb <= 0.0 && d2 >= 0.0 && d6 <= 0.0 {
        let w = d2 / (d2 - d6);
        return (a + ac * w, [1.0 - w, 0.0, w]);
    }
    let va = d3 * d6 - d5 * d4;
    if va <= 0.0 && d4 - d3 >= 0.0 && d5 - d6 >= 0.0 {
        let w = (d4 - d3) / ((d4 - d3) + (d5 - d6));
        return (b + (c - b) * w, [0.0, 1.0 - w, w]);
    }
    let denom = 1.0 / (va + vb + vc);
    let v = vb * denom;
    let w = vc * denom;
    (a + ab * v + ac * w, [1.0 - v - w, v, w])
}

fn degenerate_triangle_closest(
    p: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> (Vector3<f64>, [f64; 3]) {
    let candidates = [(a, b, 0usize, 1usize), (b, c, 1, 2), (c, a, 2, 0)];
    let mut best = (*a, [1.0, 0.0, 0.0]);
    let mut best_d = f64::INFINITY;
    for (x, y, i, j) in candidates {
        let t = segment_param(p, x, y);
        let q = x + (y - x) * t;
        let d = (p - q).norm_squared();
        if d < best_d {
            best_d = d;
            let mut bary = [0.0; 3];
            bary[i] = 1.0 - t;
            bary[j] += t;
            best = (q, bary);
        }
    }
    best
}

/// Maximum faces per leaf of the AABB tree (small leaves: triangle tests dominate the cost).
const LEAF_SIZE: usize = 4;
/// Traversal stack capacity; depth of a median-split tree is ≤ log2(#faces) + 1 < 64.
const STACK: usize = 128;
/// Relative margin on box pruning: a triangle's rounded closest point can lie an ulp outside its
/// box, so prune only when the box is clearly farther (keeps tree = brute force bit for bit).
const PRUNE_MARGIN: f64 = 1e-10;

#[derive(Clone, Debug, PartialEq)]
struct Node {
    lo: [f64; 3],
    hi: [f64; 3],
    /// Leaf: first entry in `order`; internal: index of the right child (left child = self + 1).
    start_or_right: u32,
    /// Number of faces for a leaf, 0 for an internal node.
    count: u32,
}

/// A mesh with a bounding-volume hierarchy (flat arrays, built once) for exact closest-point
/// queries. Queries take `&self` and allocate nothing, so they can run in parallel.
#[derive(Clone, Debug, PartialEq)]
pub struct ClosestPointTree {
    mesh: TriMesh,
    nodes: Vec<Node>,
    order: Vec<u32>,
}

impl ClosestPointTree {
    /// Builds the tree by recursive median splits of face centroids along the longest axis.
    pub fn new(mesh: TriMesh) -> Self {
        let nf = mesh.faces.len();
        let centroids: Vec<Vector3<f64>> = (0..nf)
            .map(|f| {
                let [a, b, c] = mesh.corners(f);
                (a + b + c) / 3.0
            })
            .collect();
        let mut order: Vec<u32> = (0..nf as u32).collect();
        let mut nodes = Vec::with_capacity(2 * nf.div_ceil(LEAF_SIZE));
        build_node(&mesh, &centroids, &mut order, 0, &mut nodes);
        ClosestPointTree { mesh, nodes, order }
    }

    /// The mesh the tree was built on.
    pub fn mesh(&self) -> &TriMesh {
        &self.mesh
    }

    /// Exact closest point of the mesh to `p`; identical (bit for bit, including the face chosen
    /// among exact ties: the smallest index) to [`TriMesh::closest_point_brute_force`].
    pub fn closest_point(&self, p: &Vector3<f64>) -> MeshClosestPoint {
        self.closest_point_near(p, None)
    }

    /// [`Self::closest_point`] starting from face `hint` (e.g. the query's closest face at a
    /// nearby earlier position): its distance prunes the tree from the start. The result is
    /// the same as without the hint (same minimum and tie rule).
    pub fn closest_point_near(&self, p: &Vector3<f64>, hint: Option<usize>) -> MeshClosestPoint {
        let mut best: Option<MeshClosestPoint> = None;
        let mut best_d = f64::INFINITY;
        if let Some(f) = hint.filter(|&f| f < self.mesh.faces().len()) {
            let c = self.mesh.closest_point_on_face(f, p);
            best_d = c.squared_distance;
            best = Some(c);
        }
        let mut stack = [0u32; STACK];
        let mut top = 1usize;
        while top > 0 {
            top -= 1;
            let ni = stack[top] as usize;
            let node = &self.nodes[ni];
            if box_dist2(node, p) > best_d * (1.0 + PRUNE_MARGIN) {
                continue;
            }
            if node.count > 0 {
                let s = node.start_or_right as usize;
                for &f in &self.order[s..s + node.count as usize] {
                    let f = f as usize;
                    let c = self.mesh.closest_point_on_face(f, p);
                    let better = match &best {
                        None => true,
                        Some(b) => {
                            c.squared_distance < b.squared_distance
                                || (c.squared_distance == b.squared_distance && f < b.face)
                        }
                    };
                    if better {
                        best_d = c.squared_distance;
                        best = Some(c);
                    }
                }
            } else {
                let left = ni + 1;
                let right = node.start_or_right as usize;
                let dl = box_dist2(&self.nodes[left], p);
                let dr = box_dist2(&self.nodes[right], p);
                // Push the farther child first so the nearer is explored first (tightens
                // `best_d` early). Stack depth stays ≤ tree depth + 1.
                let (first, second) = if dl <= dr {
                    (right, left)
                } else {
                    (left, right)
                };
                if top + 2 <= STACK {
                    stack[top] = first as u32;
                    stack[top + 1] = second as u32;
                    top += 2;
                }
            }
        }
        // The root always contains at least one face (TriMesh has ≥ 1 face), so `best` is set;
        // the fallback keeps this total without a panic path.
        best.unwrap_or_else(|| self.mesh.closest_point_brute_force(p))
    }

    /// Closest points of many query points (parallel; output in input order).
    pub fn closest_points(&self, points: &[Vector3<f64>]) -> Vec<MeshClosestPoint> {
        points.par_iter().map(|p| self.closest_point(p)).collect()
    }

    /// See [`TriMesh::distance_hessian`].
    pub fn distance_hessian(&self, cp: &MeshClosestPoint) -> Matrix3<f64> {
        self.mesh.distance_hessian(cp)
    }
}

fn box_dist2(node: &Node, p: &Vector3<f64>) -> f64 {
    let mut d = 0.0;
    for k in 0..3 {
        let x = p[k];
        let e = if x < node.lo[k] {
            node.lo[k] - x
        } else if x > node.hi[k] {
            x - node.hi[k]
        } else {
            0.0
        };
        d += e * e;
    }
    d
}

/// Builds the subtree over `order` (a sub-slice starting at global position `offset`) in
/// depth-first order and returns its index.
fn build_node(
    mesh: &TriMesh,
    centroids: &[Vector3<f64>],
    order: &mut [u32],
    offset: usize,
    nodes: &mut Vec<Node>,
) -> usize {
    let mut lo = [f64::INFINITY; 3];
    let mut hi = [f64::NEG_INFINITY; 3];
    let mut clo = [f64::INFINITY; 3];
    let mut chi = [f64::NEG_INFINITY; 3];
    for &f in order.iter() {
        for v in mesh.corners(f as usize) {
            for k in 0..3 {
                lo[k] = lo[k].min(v[k]);
                hi[k] = hi[k].max(v[k]);
            }
        }
        let c = centroids[f as usize];
        for k in 0..3 {
            clo[k] = clo[k].min(c[k]);
            chi[k] = chi[k].max(c[k]);
        }
    }
    let index = nodes.len();
    nodes.push(Node {
        lo,
        hi,
        start_or_right: offset as u32,
        count: order.len() as u32,
    });
    if order.len() <= LEAF_SIZE {
        return index;
    }
    let axis = (0..3)
        .max_by(|&a, &b| (chi[a] - clo[a]).total_cmp(&(chi[b] - clo[b])))
        .unwrap_or(0);
    let mid = order.len() / 2;
    // Ties broken by face index so the build is deterministic for any input.
    order.select_nth_unstable_by(mid, |&x, &y| {
        centroids[x as usize][axis]
            .total_cmp(&centroids[y as usize][axis])
            .then(x.cmp(&y))
    });
    let (left, right) = order.split_at_mut(mid);
    build_node(mesh, centroids, left, offset, nodes);
    let r = build_node(mesh, centroids, right, offset + mid, nodes);
    nodes[index].count = 0;
    nodes[index].start_or_right = r as u32;
    index
}

/// Summary statistics of distances to a target (§11.2).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DeviationStats {
    /// Number of samples.
    pub count: usize,
    pub mean: f64,
    /// 50th percentile (same interpolation as the others).
    pub median: f64,
    /// Population standard deviation (divide by N).
    pub std: f64,
    pub min: f64,
    pub max: f64,
    /// 5th percentile, linear interpolation between order statistics.
    pub p5: f64,
    /// 95th percentile, linear interpolation between order statistics.
    pub p95: f64,
}

impl DeviationStats {
    /// All values (except `count`) multiplied by `factor`, e.g. `100/l0_T` for percentages.
    pub fn scaled(&self, factor: f64) -> DeviationStats {
        DeviationStats {
            count: self.count,
            mean: self.mean * factor,
            median: self.median * factor,
            std: self.std * factor,
            min: self.min * factor,
            max: self.max * factor,
            p5: self.p5 * factor,
            p95: self.p95 * factor,
        }
    }
}

/// Percentile `q ∈ [0, 1]` of sorted data with linear interpolation between order statistics at
/// position `q·(N − 1)` (the "linear" convention of common statistics packages).
pub fn percentile_sorted(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = q.clamp(0.0, 1.0) * (sorted.len() - 1) as f64;
    let i = h.floor() as usize;
    let j = (i + 1).min(sorted.len() - 1);
    sorted[i] + (h - i as f64) * (sorted[j] - sorted[i])
}

/// Mean, median, population std, min, max, 5th/95th percentiles of `values`.
pub fn deviation_statistics(values: &[f64]) -> Result<DeviationStats, MeshError> {
    if values.is_empty() {
        return Err(MeshError::EmptySample);
    }
    if let Some(index) = values.iter().position(|v| !v.is_finite()) {
        return Err(MeshError::NonFiniteSample { index });
    }
    let mut sorted = values.to_vec();
    sorted.sort_by(f64::total_cmp);
    let n = values.len() as f64;
    let mean = values.iter().sum::<f64>() / n;
    let var = values.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / n;
    Ok(DeviationStats {
        count: values.len(),
        mean,
        median: percentile_sorted(&sorted, 0.5),
        std: var.sqrt(),
        min: sorted[0],
        max: sorted[sorted.len() - 1],
        p5: percentile_sorted(&sorted, 0.05),
        p95: percentile_sorted(&sorted, 0.95),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::import::surface::read_mesh_json;
    use std::path::Path;

    use crate::testing::SplitMix64 as Rng;

    fn single_triangle() -> TriMesh {
        TriMesh::new(
            vec![
                Vector3::new(0.0, 0.0, 0.0),
                Vector3::new(2.0, 0.0, 0.0),
                Vector3::new(0.0, 2.0, 0.0),
            ],
            vec![[0, 1, 2]],
        )
        .unwrap()
    }

    /// A tilted square of side 2 lifted by ±0.25 at alternate corners: thickness 0.5 along the
    /// tilted normal, whatever the rotation; a flat cloud has none.
    #[test]
    fn out_of_plane_extent_is_rotation_free() {
        let rotation = nalgebra::Rotation3::from_euler_angles(0.3, -0.7, 1.1);
        let square = [
            (-1.0, -1.0, 0.25),
            (1.0, -1.0, -0.25),
            (1.0, 1.0, 0.25),
            (-1.0, 1.0, -0.25),
        ];
        let lifted: Vec<_> = square
            .iter()
            .map(|&(x, y, z)| rotation * Vector3::new(x, y, z))
            .collect();
        assert!((out_of_plane_extent(&lifted) - 0.5).abs() < 1e-12);
        let flat: Vec<_> = square
            .iter()
            .map(|&(x, y, _)| rotation * Vector3::new(x, y, 0.0))
            .collect();
        assert!(out_of_plane_extent(&flat) < 1e-12);
        assert_eq!(out_of_plane_extent(&flat[..2]), 0.0);
    }

    #[test]
    fn validation_errors() {
        let v = vec![Vector3::zeros(), Vector3::x(), Vector3::y()];
        assert_eq!(TriMesh::new(v.clone(), vec![]), Err(MeshError::NoFaces));
        assert_eq!(
            TriMesh::new(v.clone(), vec![[0, 1, 3]]),
            Err(MeshError::IndexOutOfRange {
                face: 0,
                index: 3,
                num_vertices: 3
            })
        );
        assert_eq!(
            TriMesh::new(v.clone(), vec![[0, 1, 1]]),
            Err(MeshError::RepeatedIndex { face: 0 })
        );
        let mut bad = v.clone();
        bad[2].z = f64::NAN;
        assert_eq!(
            TriMesh::new(bad, vec![[0, 1, 2]]),
            Err(MeshError::NonFiniteVertex { index: 2 })
        );
    }

    #[test]
    fn region_classification_on_constructed_cases() {
        let m = single_triangle();
        // (query, expected closest point, expected region)
        let cases = [
            (
                Vector3::new(0.5, 0.5, 3.0),
                Vector3::new(0.5, 0.5, 0.0),
                Region::Face,
            ),
            (
                Vector3::new(1.0, -1.0, 0.5),
                Vector3::new(1.0, 0.0, 0.0),
                Region::Edge(0, 1),
            ),
            (
                Vector3::new(-1.0, 1.0, -0.5),
                Vector3::new(0.0, 1.0, 0.0),
                Region::Edge(0, 2),
            ),
            (
                Vector3::new(2.0, 2.0, 0.0),
                Vector3::new(1.0, 1.0, 0.0),
                Region::Edge(1, 2),
            ),
            (
                Vector3::new(-1.0, -1.0, 1.0),
                Vector3::new(0.0, 0.0, 0.0),
                Region::Vertex(0),
            ),
            (
                Vector3::new(3.0, -0.5, 0.0),
                Vector3::new(2.0, 0.0, 0.0),
                Region::Vertex(1),
            ),
            (
                Vector3::new(-0.1, 5.0, 0.2),
                Vector3::new(0.0, 2.0, 0.0),
                Region::Vertex(2),
            ),
            // Exactly above an edge: barycentric zero → edge, not face.
            (
                Vector3::new(1.0, 0.0, 1.0),
                Vector3::new(1.0, 0.0, 0.0),
                Region::Edge(0, 1),
            ),
        ];
        for (q, expect, region) in cases {
            let c = m.closest_point_brute_force(&q);
            // The constructed points have exact binary coordinates: only round-off remains.
            assert!((c.point - expect).norm() < 1e-15, "{q}: {}", c.point);
            assert_eq!(c.region, region, "{q}");
            assert!((c.squared_distance - (q - expect).norm_squared()).abs() < 1e-14);
        }
        // Hessian blocks of §6.4.
        let face = m.closest_point_brute_force(&cases[0].0);
        assert_eq!(
            m.distance_hessian(&face),
            Matrix3::new(0., 0., 0., 0., 0., 0., 0., 0., 1.)
        );
        let edge = m.closest_point_brute_force(&cases[3].0);
        let h = m.distance_hessian(&edge);
        let e = Vector3::new(-1.0, 1.0, 0.0) / 2f64.sqrt();
        assert!((h - (Matrix3::identity() - e * e.transpose())).norm() < 1e-15);
        let vert = m.closest_point_brute_force(&cases[4].0);
        assert_eq!(m.distance_hessian(&vert), Matrix3::identity());
    }

    #[test]
    fn hessian_matches_finite_differences_of_gradient() {
        // ∇½d² = p − P(p); its FD Jacobian must equal the region block away from region
        // boundaries. Step 1e-6 with a linear (per region) gradient: FD error is round-off only.
        let m = single_triangle();
        for q in [
            Vector3::new(0.5, 0.4, 0.7),
            Vector3::new(1.0, -0.7, 0.3),
            Vector3::new(-0.6, -0.8, 0.4),
            Vector3::new(1.6, 1.4, -0.5),
        ] {
            let c = m.closest_point_brute_force(&q);
            let h = m.distance_hessian(&c);
            let g = |x: Vector3<f64>| x - m.closest_point_brute_force(&x).point;
            let eps = 1e-6;
            for k in 0..3 {
                let mut dx = Vector3::zeros();
                dx[k] = eps;
                let col = (g(q + dx) - g(q - dx)) / (2.0 * eps);
                assert!(
                    (col - h.column(k)).norm() < 1e-8,
                    "{q} col {k}: {col} vs {}",
                    h.column(k)
                );
            }
        }
    }

    #[test]
    fn degenerate_triangles_are_safe() {
        let m = TriMesh::new(
            vec![
                Vector3::zeros(),
                Vector3::new(1.0, 0.0, 0.0),
                Vector3::new(2.0, 0.0, 0.0),
            ],
            vec![[0, 1, 2]],
        )
        .unwrap();
        assert_eq!(m.degenerate_faces(1e-12), vec![0]);
        let c = m.closest_point_brute_force(&Vector3::new(1.5, 1.0, 0.0));
        // Collinear triangle = segment [0, 2] on the x axis.
        assert!((c.point - Vector3::new(1.5, 0.0, 0.0)).norm() < 1e-15);
        assert!(matches!(c.region, Region::Edge(..)));
        assert!(c.squared_distance.is_finite());
    }

    fn hexagon_mesh() -> TriMesh {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/hexagon_x/attraction_mesh.json.gz"
        );
        read_mesh_json(Path::new(path)).unwrap().mesh
    }

    #[test]
    fn tree_equals_brute_force_on_hexagon_mesh() {
        let mesh = hexagon_mesh();
        assert_eq!((mesh.vertices().len(), mesh.faces().len()), (722, 1346));
        let (lo, hi) = mesh.bbox();
        let tree = ClosestPointTree::new(mesh.clone());
        let mut rng = Rng(5);
        let ext = hi - lo;
        let mut queries: Vec<Vector3<f64>> = (0..2000)
            .map(|_| {
                // Boxes 20% larger than the mesh, so far points and points near the surface mix.
                Vector3::new(
                    lo.x - 0.2 * ext.x + 1.4 * ext.x * rng.next_f64(),
                    lo.y - 0.2 * ext.y + 1.4 * ext.y * rng.next_f64(),
                    lo.z - 0.2 * ext.z + 1.4 * ext.z * rng.next_f64(),
                )
            })
            .collect();
        // Mesh vertices and edge midpoints: exact ties between faces.
        queries.extend(mesh.vertices().iter().take(100).copied());
        for f in mesh.faces().iter().take(100) {
            queries.push((mesh.vertices()[f[0]] + mesh.vertices()[f[1]]) * 0.5);
        }
        let mut regions = [0usize; 3];
        for (q, c) in queries.iter().zip(tree.closest_points(&queries)) {
            let b = mesh.closest_point_brute_force(q);
            // Same triangle routine, same tie rule: results must be identical, not just close.
            assert_eq!(c, b, "query {q}");
            regions[match c.region {
                Region::Face => 0,
                Region::Edge(..) => 1,
                Region::Vertex(_) => 2,
            }] += 1;
        }
        // All three kinds of region occur in the random set.
        assert!(regions.iter().all(|&n| n > 0), "{regions:?}");
    }

    #[test]
    fn deviation_statistics_on_known_values() {
        let s = deviation_statistics(&[4.0, 1.0, 3.0, 2.0, 10.0]).unwrap();
        // Hand computation: sorted 1,2,3,4,10; mean 4; var = (9+4+1+0+36)/5 = 10.
        assert_eq!((s.min, s.max, s.median, s.mean), (1.0, 10.0, 3.0, 4.0));
        assert!((s.std - 10f64.sqrt()).abs() < 1e-15);
        // p5: h = 0.2 → 1 + 0.2·1 = 1.2; p95: h = 3.8 → 4 + 0.8·6 = 8.8.
        assert!((s.p5 - 1.2).abs() < 1e-15 && (s.p95 - 8.8).abs() < 1e-14);
        assert_eq!(deviation_statistics(&[]), Err(MeshError::EmptySample));
        assert_eq!(
            deviation_statistics(&[1.0, f64::NAN]),
            Err(MeshError::NonFiniteSample { index: 1 })
        );
        let even = deviation_statistics(&[1.0, 2.0, 3.0, 4.0]).unwrap();
        assert_eq!(even.median, 2.5);
    }

    /// Recomputes `derived.target_deviation` of dome02 deployed_initial (reference quantity,
    /// docs/design/VALIDATION.md §4: to 1e-9 relative) from its rod vertices and target mesh.
    #[test]
    fn target_deviation_matches_dome02_reference() {
        let path = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/tests/data/dome02/deployed_initial.json.gz"
        );
        let v: serde_json::Value = crate::import::read_json(Path::new(path)).unwrap();
        let arr3 = |x: &serde_json::Value| -> Vector3<f64> {
            let a = x.as_array().unwrap();
            Vector3::new(
                a[0].as_f64().unwrap(),
                a[1].as_f64().unwrap(),
                a[2].as_f64().unwrap(),
            )
        };
        let ts = &v["target_surface"];
        let verts: Vec<_> = ts["V"].as_array().unwrap().iter().map(arr3).collect();
        let faces: Vec<[usize; 3]> = ts["F"]
            .as_array()
            .unwrap()
            .iter()
            .map(|f| {
                let a = f.as_array().unwrap();
                [0, 1, 2].map(|k| a[k].as_u64().unwrap() as usize)
            })
            .collect();
        let tree = ClosestPointTree::new(TriMesh::new(verts, faces).unwrap());
        let mut samples: Vec<Vector3<f64>> = v["joints"]
            .as_array()
            .unwrap()
            .iter()
            .map(|j| arr3(&j["pos"]))
            .collect();
        let nj = samples.len();
        for seg in v["segments"].as_array().unwrap() {
            let pts = seg["rod"]["deformed_state"]["points"].as_array().unwrap();
            // Free centreline vertices: all but the two at each (jointed) end.
            samples.extend(pts[2..pts.len() - 2].iter().map(arr3));
        }
        let d: Vec<f64> = tree
            .closest_points(&samples)
            .iter()
            .map(|c| c.distance())
            .collect();
        let s = deviation_statistics(&d).unwrap();
        let td = &v["derived"]["target_deviation"];
        let r = &td["report"];
        let l0 = tree.mesh().bbox_diagonal();
        assert!((l0 - td["target_bbox_diagonal"].as_f64().unwrap()).abs() < 1e-12 * l0);
        assert_eq!(nj, td["num_joint_samples"].as_u64().unwrap() as usize);
        assert_eq!(
            samples.len() - nj,
            td["num_centerline_samples"].as_u64().unwrap() as usize
        );
        for (ours, key) in [
            (s.mean, "mean"),
            (s.median, "median"),
            (s.std, "std"),
            (s.min, "min"),
            (s.max, "max"),
            (s.p95, "95"),
            (s.p5, "5"),
        ] {
            let reference = r[key].as_f64().unwrap();
            eprintln!(
                "target deviation {key}: rel. diff {:e}",
                (ours - reference).abs() / reference
            );
            assert!(
                (ours - reference).abs() <= 1e-9 * reference,
                "{key}: {ours} vs {reference}"
            );
        }
        let pct = s.scaled(100.0 / l0);
        let rp = td["report_percent"]["mean"].as_f64().unwrap();
        assert!((pct.mean - rp).abs() <= 1e-9 * rp);
        let jmax = d[..nj].iter().cloned().fold(0.0, f64::max);
        let jref = td["joint_only_max"].as_f64().unwrap();
        assert!((jmax - jref).abs() <= 1e-9 * jref);
    }
}
