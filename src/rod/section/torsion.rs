//! Saint-Venant torsion by quadratic (P2) finite elements (docs/design/MATH.md §3.4).
//!
//! Warping function ψ: Δψ = 0 in Ω, ∂ψ/∂n = (y, −x)·n on ∂Ω. Weak form, using
//! `∫_{∂Ω} ((y, −x)·n) φ ds = ∫_Ω (y, −x)·∇φ dA` (the field (y, −x) is divergence free):
//!
//! `∫ ∇ψ·∇φ dA = ∫ (y, −x)·∇φ dA` for all φ,
//!
//! i.e. ψ minimises `∫ |∇ψ + (−y, x)|² dA`. This area form needs no boundary-edge bookkeeping and
//! is exactly equivalent. All integrands are quadratic on each triangle (gradients of P2 shape
//! functions are linear), so the three-point edge-midpoint rule integrates stiffness, load and
//! `J = ∫ |s|² dA` exactly. The Neumann problem fixes ψ up to a constant: node 0 is pinned.
//!
//! Linear solve: faer's sparse Cholesky (AMD ordering, supernodal/simplicial chosen by faer) on
//! the SPD system left after pinning. A P2 mesh of the default quality has a few thousand
//! unknowns; sparse factorisation keeps that at milliseconds, where a dense solve would be
//! O(n³) ≈ seconds.

use std::collections::HashMap;

use faer::linalg::solvers::Solve;
use faer::sparse::{SparseColMat, Triplet};
use faer::{Mat, Side};
use nalgebra::Vector2;
use thiserror::Error;

use super::mesh::TriMesh;

type V2 = Vector2<f64>;

/// Failures of the torsion solve.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum TorsionError {
    #[error("section mesh has no triangles")]
    EmptyMesh,
    #[error("degenerate triangle {0} in the section mesh")]
    DegenerateTriangle(usize),
    #[error("sparse assembly failed: {0}")]
    Assembly(String),
    #[error("sparse Cholesky failed (stiffness not positive definite): {0}")]
    Factorisation(String),
}

/// Result of the torsion analysis on a centred, principal-aligned section.
#[derive(Clone, Debug, PartialEq)]
pub struct Torsion {
    /// Torsion constant `J = ∫ |s|² dA` (multiply by G for the torsional stiffness).
    pub j: f64,
    /// Unit-twist shear strain `s = ∇ψ + (−y, x)` averaged to every mesh vertex (area-weighted
    /// mean of the per-triangle values at that vertex).
    pub vertex_shear: Vec<V2>,
    /// `max_vertices |s|` (τ_c = G × this).
    pub max_vertex_shear: f64,
    /// Warping function at the P2 nodes: mesh vertices first, then one node per edge.
    pub warping: Vec<f64>,
    /// Number of P2 nodes.
    pub num_nodes: usize,
}

/// Barycentric coordinates of the three edge midpoints (the quadrature points), weights A/3.
const QP: [[f64; 3]; 3] = [[0.5, 0.5, 0.0], [0.0, 0.5, 0.5], [0.5, 0.0, 0.5]];

/// Local P2 node order: vertices 0, 1, 2, then edge nodes (0,1), (1,2), (2,0).
const EDGES: [(usize, usize); 3] = [(0, 1), (1, 2), (2, 0)];

/// Gradients of the six P2 shape functions at barycentric point `l`, given the constant
/// barycentric gradients `g`.
#[inline]
fn p2_grads(l: &[f64; 3], g: &[V2; 3]) -> [V2; 6] {
    let mut out = [V2::zeros(); 6];
    for i in 0..3 {
        // N_i = λ_i (2 λ_i − 1)
        out[i] = g[i] * (4.0 * l[i] - 1.0);
    }
    for (k, &(i, j)) in EDGES.iter().enumerate() {
        // N_ij = 4 λ_i λ_j
        out[3 + k] = (g[i] * l[j] + g[j] * l[i]) * 4.0;
    }
    out
}

/// Barycentric gradients and area of a triangle.
fn bary(p: [V2; 3]) -> Option<([V2; 3], f64)> {
    let twice = (p[1] - p[0]).perp(&(p[2] - p[0]));
    if twice.abs() <= f64::MIN_POSITIVE || !twice.is_finite() {
        return None;
    }
    // ∇λ_i = rot90(p_{i+2} − p_{i+1}) / (2A) for a counter-clockwise triangle.
    let g = |a: V2, b: V2| V2::new(a.y - b.y, b.x - a.x) / twice;
    Some(([g(p[1], p[2]), g(p[2], p[0]), g(p[0], p[1])], 0.5 * twice))
}

/// Element-to-node map: 6 global P2 node ids per triangle.
fn p2_dofs(mesh: &TriMesh) -> (Vec<[usize; 6]>, usize) {
    let nv = mesh.vertices.len();
    let mut edge_id: HashMap<(usize, usize), usize> =
        HashMap::with_capacity(3 * mesh.triangles.len());
    let mut next = nv;
    let mut out = Vec::with_capacity(mesh.triangles.len());
    for t in &mesh.triangles {
        let mut d = [t[0], t[1], t[2], 0, 0, 0];
        for (k, &(i, j)) in EDGES.iter().enumerate() {
            let key = (t[i].min(t[j]), t[i].max(t[j]));
            // Ids assigned in first-seen order: deterministic (the map is never iterated).
            let id = *edge_id.entry(key).or_insert_with(|| {
                next += 1;
                next - 1
            });
            d[3 + k] = id;
        }
        out.push(d);
    }
    (out, next)
}

/// Solves the warping problem on `mesh` (assumed centred and principal-aligned) and evaluates J
/// and the vertex shear field.
pub fn solve_torsion(mesh: &TriMesh) -> Result<Torsion, TorsionError> {
    if mesh.triangles.is_empty() {
        return Err(TorsionError::EmptyMesh);
    }
    let (dofs, n) = p2_dofs(mesh);
    let mut geo = Vec::with_capacity(mesh.triangles.len());
    for (e, t) in mesh.triangles.iter().enumerate() {
        let p = [
            mesh.vertices[t[0]],
            mesh.vertices[t[1]],
            mesh.vertices[t[2]],
        ];
        let (g, a) = bary(p).ok_or(TorsionError::DegenerateTriangle(e))?;
        if a <= 0.0 {
            return Err(TorsionError::DegenerateTriangle(e));
        }
        geo.push((p, g, a));
    }

    // Assemble the reduced system (node 0 pinned → unknowns 1..n shifted by one), lower triangle.
    let mut trips: Vec<Triplet<usize, usize, f64>> = Vec::with_capacity(21 * dofs.len());
    let mut rhs = vec![0.0; n];
    for (d, (p, g, a)) in dofs.iter().zip(&geo) {
        let mut ke = [[0.0; 6]; 6];
        let mut fe = [0.0; 6];
        for l in &QP {
            let x = p[0] * l[0] + p[1] * l[1] + p[2] * l[2];
            let grads = p2_grads(l, g);
            let w = a / 3.0;
            let field = V2::new(x.y, -x.x);
            for i in 0..6 {
                fe[i] += w * field.dot(&grads[i]);
                for j in 0..=i {
                    ke[i][j] += w * grads[i].dot(&grads[j]);
                }
            }
        }
        for i in 0..6 {
            rhs[d[i]] += fe[i];
            for j in 0..=i {
                let (gi, gj) = (d[i], d[j]);
                if gi == 0 || gj == 0 {
                    continue;
                }
                let (r, c) = if gi >= gj { (gi, gj) } else { (gj, gi) };
                trips.push(Triplet::new(r - 1, c - 1, ke[i][j]));
            }
        }
    }
    let m = n - 1;
    let k = SparseColMat::<usize, f64>::try_new_from_triplets(m, m, &trips)
        .map_err(|e| TorsionError::Assembly(format!("{e:?}")))?;
    let llt = k
        .sp_cholesky(Side::Lower)
        .map_err(|e| TorsionError::Factorisation(format!("{e:?}")))?;
    let mut b = Mat::<f64>::from_fn(m, 1, |i, _| rhs[i + 1]);
    llt.solve_in_place(b.as_mut());
    let mut psi = vec![0.0; n];
    for i in 0..m {
        psi[i + 1] = b[(i, 0)];
    }

    // J (exact quadrature) and vertex-averaged shear.
    let nv = mesh.vertices.len();
    let mut j = 0.0;
    let mut acc = vec![V2::zeros(); nv];
    let mut wsum = vec![0.0; nv];
    let corners: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    for (d, (p, g, a)) in dofs.iter().zip(&geo) {
        let s_at = |l: &[f64; 3]| {
            let x = p[0] * l[0] + p[1] * l[1] + p[2] * l[2];
            let grads = p2_grads(l, g);
            let mut s = V2::new(-x.y, x.x);
            for i in 0..6 {
                s += grads[i] * psi[d[i]];
            }
            s
        };
        for l in &QP {
            j += a / 3.0 * s_at(l).norm_squared();
        }
        for (c, l) in corners.iter().enumerate() {
            acc[d[c]] += s_at(l) * *a;
            wsum[d[c]] += *a;
        }
    }
    let vertex_shear: Vec<V2> = acc
        .iter()
        .zip(&wsum)
        .map(|(s, &w)| if w > 0.0 { s / w } else { V2::zeros() })
        .collect();
    let max_vertex_shear = vertex_shear.iter().map(|s| s.norm()).fold(0.0, f64::max);
    Ok(Torsion {
        j,
        vertex_shear,
        max_vertex_shear,
        warping: psi,
        num_nodes: n,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rod::section::mesh::{triangulate, MeshParams};

    #[test]
    fn disc_has_zero_warping_and_polar_moment() {
        // For a regular polygon centred at the origin the P2 load vector vanishes identically:
        // on every edge the Neumann datum (y, −x)·n is linear and odd about the edge midpoint, so
        // only the endpoint values of a test function enter, and those contributions telescope
        // around the polygon. The discrete warping is then exactly zero and J_h equals the
        // polygon's polar moment to rounding (1e-12 relative). This checks the load assembly and
        // the exact quadrature of J independently of the mesh.
        let n = 200;
        let poly: Vec<V2> = (0..n)
            .map(|i| {
                let t = std::f64::consts::TAU * i as f64 / n as f64;
                V2::new(t.cos(), t.sin())
            })
            .collect();
        let mesh = triangulate(
            &poly,
            &MeshParams {
                max_area: 0.01,
                min_angle_deg: 20.0,
                max_vertices: 100_000,
            },
        )
        .unwrap();
        let tor = solve_torsion(&mesh).unwrap();
        let m = crate::rod::section::polygon::moments(&poly);
        let ip = m.mxx + m.myy;
        assert!((tor.j - ip).abs() < 1e-12 * ip, "J {} vs Ip {}", tor.j, ip);
        let max_psi = tor.warping.iter().fold(0.0f64, |m, &p| m.max(p.abs()));
        assert!(max_psi < 1e-12, "{max_psi}");
        // J ≤ I_p always: ψ = 0 is admissible in min ∫|∇ψ + (−y, x)|², and the minimiser can only
        // do better.
        assert!(tor.j <= ip * (1.0 + 1e-12));
    }
}
