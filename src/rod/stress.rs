//! Stresses of one rod (docs/design/MATH.md §10): Euler–Bernoulli bending plus axial strain for the
//! normal stress, Saint-Venant torsion for the shear, evaluated at the boundary points of the
//! cross-section and combined into a von Mises stress per centreline vertex.
//!
//! Stresses measure the change from the rest state (curved and stress-free for a C-shell), so a
//! rod at its rest state carries none.

use nalgebra::{Vector2, Vector3};

use super::der::ElasticRod;

type V2 = Vector2<f64>;

/// What the stress evaluation needs of a cross-section and its material.
#[derive(Clone, Debug, PartialEq)]
pub struct SectionStress {
    /// Boundary sample points `b = (b1, b2)` of the centred, principal-aligned section, in the
    /// rod's material `(d1, d2)` coordinates.
    pub boundary: Vec<V2>,
    /// Unit-twist shear field `s = ∇ψ + (−b2, b1)` at the same points (docs/design/MATH.md §3.4).
    pub unit_twist_shear: Vec<V2>,
    /// Young's modulus `E`.
    pub young_modulus: f64,
    /// Shear modulus `G`.
    pub shear_modulus: f64,
}

impl SectionStress {
    /// From a material's own section analysis (mesh boundary and unit-twist shear).
    pub fn of_material(material: &super::material::Material) -> Self {
        SectionStress {
            boundary: material.stress.boundary_points.clone(),
            unit_twist_shear: material.stress.boundary_shear.clone(),
            young_modulus: material.young_modulus,
            shear_modulus: material.shear_modulus,
        }
    }

    /// From a section analysis and the material's moduli.
    pub fn new(section: &super::section::SectionAnalysis, young: f64, shear: f64) -> Self {
        SectionStress {
            boundary: section.boundary_points(),
            unit_twist_shear: section.boundary_shear(),
            young_modulus: young,
            shear_modulus: shear,
        }
    }
}

/// Stress measures at one centreline vertex.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct VertexStress {
    /// Maximum von Mises stress over the section, rest-length-weighted mean over the incident
    /// edges.
    pub von_mises: f64,
    /// Largest and smallest normal stress `σ_zz` over the section (same weighting).
    pub normal_max: f64,
    pub normal_min: f64,
    /// Largest shear traction `|τ_s|` over the section.
    pub shear_max: f64,
    /// Axial strain `ε` (same weighting).
    pub axial_strain: f64,
    /// Magnitude of the curvature change `|k|` (same weighting; 0 at the rod's end vertices).
    pub curvature_change: f64,
    /// Twist rate change `τ` (0 at the rod's end vertices).
    pub twist_rate: f64,
}

/// Per-vertex stresses of `rod` in its current state (one entry per vertex).
///
/// For vertex `i` and each incident edge `j`: twist rate `τ_i = (m_i − m̄_i)/l_V` and curvature
/// change `k_i^{(j)} = (κ_i^{(j)} − κ̄_i)/l_V` with the Voronoi length `l_V = (ē_{i−1} + ē_i)/2`
/// (both 0 at the end vertices), axial strain `ε_j = l_j/ē_j − 1`; at each boundary point
/// `σ_zz = E(ε_j − k·b)`, `τ_s = Gτ_i s(b)` and `σ_vM = √(σ_zz² + 3|τ_s|²)`. The maxima over the
/// section are averaged over the incident edges with weights `ē_j`.
pub fn vertex_stresses(rod: &ElasticRod, section: &SectionStress) -> Vec<VertexStress> {
    let nv = rod.num_vertices();
    let ne = rod.num_edges();
    let rest_len = rod.rest_lengths();
    let lengths = rod.lengths();
    let (d1, d2) = rod.material_directors();
    let thetas = rod.thetas();
    let ref_twist = rod.reference_twists();
    let (e, g) = (section.young_modulus, section.shear_modulus);
    let max_shear_unit = section
        .unit_twist_shear
        .iter()
        .fold(0.0f64, |m, s| m.max(s.norm()));
    let mut out = Vec::with_capacity(nv);
    for i in 0..nv {
        let interior = i > 0 && i + 1 < nv;
        let (twist_rate, kb, lv) = if interior {
            let lv = 0.5 * (rest_len[i - 1] + rest_len[i]);
            let m = thetas[i] - thetas[i - 1] + ref_twist[i];
            (
                (m - rod.rest_twists()[i]) / lv,
                curvature_binormal(rod, i),
                lv,
            )
        } else {
            (0.0, Vector3::zeros(), 1.0)
        };
        let shear = g * twist_rate.abs() * max_shear_unit;
        let mut acc = VertexStress {
            twist_rate,
            shear_max: shear,
            ..VertexStress::default()
        };
        let mut weight = 0.0;
        for j in [i.wrapping_sub(1), i] {
            if j >= ne {
                continue;
            }
            let k = if interior {
                let kappa = V2::new(kb.dot(&d2[j]), -kb.dot(&d1[j]));
                (kappa - rod.rest_kappas()[i]) / lv
            } else {
                V2::zeros()
            };
            let eps = lengths[j] / rest_len[j] - 1.0;
            let (mut vm, mut smax, mut smin) = (0.0f64, f64::NEG_INFINITY, f64::INFINITY);
            for (b, s) in section.boundary.iter().zip(&section.unit_twist_shear) {
                let szz = e * (eps - k.dot(b));
                let ts = g * twist_rate * s.norm();
                vm = vm.max((szz * szz + 3.0 * ts * ts).sqrt());
                smax = smax.max(szz);
                smin = smin.min(szz);
            }
            let w = rest_len[j];
            weight += w;
            acc.von_mises += w * vm;
            acc.normal_max += w * smax;
            acc.normal_min += w * smin;
            acc.axial_strain += w * eps;
            acc.curvature_change += w * k.norm();
        }
        if weight > 0.0 {
            acc.von_mises /= weight;
            acc.normal_max /= weight;
            acc.normal_min /= weight;
            acc.axial_strain /= weight;
            acc.curvature_change /= weight;
        }
        out.push(acc);
    }
    out
}

/// Curvature binormal `κb_i = 2 t_{i−1} × t_i / (1 + t_{i−1}·t_i)` at interior vertex `i`.
fn curvature_binormal(rod: &ElasticRod, i: usize) -> Vector3<f64> {
    let t = rod.tangents();
    let (ta, tb) = (t[i - 1], t[i]);
    ta.cross(&tb) * (2.0 / (1.0 + ta.dot(&tb)))
}

/// Summary of a set of vertex von Mises stresses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StressSummary {
    pub max: f64,
    /// Index (in the given slice) of the maximum.
    pub argmax: usize,
    pub median: f64,
    pub p90: f64,
    pub p99: f64,
}

/// Maximum, median and percentiles (nearest rank) of `values`; `None` if empty.
pub fn summarise(values: &[f64]) -> Option<StressSummary> {
    if values.is_empty() {
        return None;
    }
    let (argmax, max) =
        values
            .iter()
            .copied()
            .enumerate()
            .fold(
                (0, f64::NEG_INFINITY),
                |(ia, a), (i, v)| {
                    if v > a {
                        (i, v)
                    } else {
                        (ia, a)
                    }
                },
            );
    let mut sorted = values.to_vec();
    sorted.sort_by(|a, b| a.total_cmp(b));
    let rank =
        |p: f64| sorted[((p * sorted.len() as f64).ceil() as usize).clamp(1, sorted.len()) - 1];
    Some(StressSummary {
        max,
        argmax,
        median: rank(0.5),
        p90: rank(0.9),
        p99: rank(0.99),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rod::der::{RodMaterial, Stiffness};
    use crate::rod::section::{SectionAnalysis, SectionOptions, SectionShape};

    type V3 = Vector3<f64>;

    const E: f64 = 2100.0;
    const G: f64 = 777.0;

    fn rectangle(width: f64, thickness: f64) -> (SectionAnalysis, SectionStress) {
        let sec = SectionAnalysis::new(
            &SectionShape::Rectangle { width, thickness },
            &SectionOptions::default(),
        )
        .unwrap();
        let s = SectionStress::new(&sec, E, G);
        (sec, s)
    }

    fn straight_rod(n_edges: usize, length: f64) -> ElasticRod {
        let pts: Vec<V3> = (0..=n_edges)
            .map(|i| V3::new(length * i as f64 / n_edges as f64, 0.0, 0.0))
            .collect();
        let mat = RodMaterial {
            stretch: 1.0,
            bend: [1.0, 1.0],
            twist: 1.0,
        };
        ElasticRod::new(&pts, Stiffness::Homogeneous(mat)).unwrap()
    }

    fn section(shape: SectionShape) -> SectionStress {
        let sec = SectionAnalysis::new(&shape, &SectionOptions::default()).unwrap();
        SectionStress::new(&sec, E, G)
    }

    /// Bends a straight rod onto a circular arc of radius `r` in the plane of its first
    /// material director (edges keep their rest length, no twist). Returns the vertex
    /// stresses, `c1` (the section's largest |d1| coordinate) and `r`.
    fn bent_onto_arc(sec: &SectionStress) -> (Vec<VertexStress>, f64, f64) {
        let (n, r) = (40, 10.0);
        let phi: f64 = 0.035; // turning angle per edge
        let edge = 2.0 * r * (phi / 2.0).sin();
        let mut rod = straight_rod(n, edge * n as f64);
        let d1 = rod.material_directors().0[0];
        let pts: Vec<V3> = (0..=n)
            .map(|i| {
                let a = phi * i as f64;
                V3::new(r * a.sin(), 0.0, 0.0) + d1 * (r * (1.0 - a.cos()))
            })
            .collect();
        let thetas = rod.thetas().to_vec();
        rod.set_state(&pts, &thetas).unwrap();
        let st = vertex_stresses(&rod, sec);
        for v in &st {
            assert!(v.twist_rate.abs() < 1e-12 && v.axial_strain.abs() < 1e-12);
        }
        // End vertices carry only the (zero) axial strain.
        assert!(st[0].von_mises < 1e-9 && st[n].von_mises < 1e-9);
        let c1 = sec.boundary.iter().fold(0.0f64, |m, b| m.max(b.x.abs()));
        (st, c1, r)
    }

    /// Interior vertices of a bent rod against E·κ·c within 1 % (issue 5). The discrete
    /// curvature 2 tan(φ/2)/ℓ exceeds 1/R by φ²/12 (here 1e−4).
    fn assert_bending(st: &[VertexStress], c1: f64, r: f64) {
        let expected = E * c1 / r;
        let n = st.len() - 1;
        for (i, v) in st.iter().enumerate().skip(1).take(n - 1) {
            let rel = (v.von_mises - expected).abs() / expected;
            assert!(
                rel < 0.01,
                "vertex {i}: {} vs {expected} ({rel:e})",
                v.von_mises
            );
        }
        println!(
            "bending: σ_vM {} vs E κ c = {expected} (c = {c1})",
            st[n / 2].von_mises
        );
    }

    /// A straight rectangular rod bent onto a circular arc: max von Mises E·κ·c with κ = 1/R
    /// and c the half-extent along the bending direction.
    #[test]
    fn uniform_bending_gives_e_kappa_c() {
        let (_, sec) = rectangle(0.5, 0.2);
        let (st, c1, r) = bent_onto_arc(&sec);
        assert!(
            (c1 - 0.25).abs() < 1e-12 || (c1 - 0.1).abs() < 1e-12,
            "c1 = {c1}"
        );
        assert_bending(&st, c1, r);
    }

    /// The same for an ellipse: c is the semi-axis along the bending direction.
    #[test]
    fn ellipse_bending_gives_e_kappa_c() {
        let sec = section(SectionShape::Ellipse {
            semi_axis_a: 0.25,
            semi_axis_b: 0.1,
        });
        let (st, c1, r) = bent_onto_arc(&sec);
        assert!(
            (c1 - 0.25).abs() < 1e-9 || (c1 - 0.1).abs() < 1e-9,
            "c1 = {c1}"
        );
        assert_bending(&st, c1, r);
    }

    /// An L section is neither symmetric nor axis-aligned in its principal frame: the
    /// extreme fibre distance must be measured from the centroid along the principal axis,
    /// which the test computes independently from the polygon's area moments.
    #[test]
    fn l_section_bending_uses_the_principal_frame() {
        let (a, b, h1, h2) = (0.6, 0.4, 0.1, 0.15);
        let sec = section(SectionShape::LShape { a, b, h1, h2 });
        let poly = [[0.0, 0.0], [a, 0.0], [a, h1], [h2, h1], [h2, b], [0.0, b]];
        // Area, centroid and central second moments of the polygon (Green's theorem).
        let (mut area, mut cx, mut cy, mut ixx, mut iyy, mut ixy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
        for k in 0..poly.len() {
            let ([x0, y0], [x1, y1]) = (poly[k], poly[(k + 1) % poly.len()]);
            let c = x0 * y1 - x1 * y0;
            area += c / 2.0;
            cx += (x0 + x1) * c / 6.0;
            cy += (y0 + y1) * c / 6.0;
            ixx += (y0 * y0 + y0 * y1 + y1 * y1) * c / 12.0;
            iyy += (x0 * x0 + x0 * x1 + x1 * x1) * c / 12.0;
            ixy += (x0 * y1 + 2.0 * x0 * y0 + 2.0 * x1 * y1 + x1 * y0) * c / 24.0;
        }
        let (cx, cy) = (cx / area, cy / area);
        let (ixx, iyy, ixy) = (
            ixx - area * cy * cy,
            iyy - area * cx * cx,
            ixy - area * cx * cy,
        );
        let angle = 0.5 * (2.0 * ixy).atan2(iyy - ixx);
        let extent = |theta: f64| {
            let (u, v) = (theta.cos(), theta.sin());
            poly.iter()
                .map(|p| ((p[0] - cx) * u + (p[1] - cy) * v).abs())
                .fold(0.0, f64::max)
        };
        let candidates = [extent(angle), extent(angle + std::f64::consts::FRAC_PI_2)];
        let (st, c1, r) = bent_onto_arc(&sec);
        assert!(
            candidates.iter().any(|c| (c - c1).abs() < 1e-6 * c),
            "c1 = {c1}, principal extents {candidates:?}"
        );
        assert_bending(&st, c1, r);
    }

    /// Vertex stresses of a straight rod of 20 edges and length 4 twisted at a uniform rate.
    fn twisted_uniformly(sec: &SectionStress, rate: f64) -> Vec<VertexStress> {
        let (n, length) = (20, 4.0);
        let mut rod = straight_rod(n, length);
        let edge = length / n as f64;
        let thetas: Vec<f64> = (0..n).map(|j| rate * edge * j as f64).collect();
        let pts = rod.positions().to_vec();
        rod.set_state(&pts, &thetas).unwrap();
        vertex_stresses(&rod, sec)
    }

    /// Uniform twist rate τ of a straight rectangular rod: the max shear is G·τ·b·k(a/b)
    /// (Saint-Venant, a ≥ b the sides, k from the series below), so σ_vM = √3 of it (issue 5:
    /// within 2 %).
    #[test]
    fn uniform_twist_matches_the_rectangle_torsion_formula() {
        let (a, b) = (0.5, 0.2);
        let (_, sec) = rectangle(a, b);
        let rate = 0.05;
        let st = twisted_uniformly(&sec, rate);
        let n = st.len() - 1;
        // k(a/b) = 1 − (8/π²) Σ_{n odd} 1/(n² cosh(nπa/(2b))) (Timoshenko & Goodier).
        let ratio = a / b;
        let series: f64 = (0..50)
            .map(|k| {
                let m = (2 * k + 1) as f64;
                1.0 / (m * m * (m * std::f64::consts::PI * ratio / 2.0).cosh())
            })
            .sum();
        let k = 1.0 - 8.0 / (std::f64::consts::PI.powi(2)) * series;
        let tau_max = G * rate * b * k;
        let expected = 3f64.sqrt() * tau_max;
        for (i, v) in st.iter().enumerate().skip(1).take(n - 1) {
            assert!(
                (v.twist_rate - rate).abs() < 1e-9 * rate,
                "vertex {i}: {}",
                v.twist_rate
            );
            let rel = (v.von_mises - expected).abs() / expected;
            assert!(
                rel < 0.02,
                "vertex {i}: {} vs {expected} ({rel:e})",
                v.von_mises
            );
        }
        println!(
            "twist: σ_vM {} vs √3·G·τ·b·k = {expected} (k = {k})",
            st[n / 2].von_mises
        );
    }

    /// Uniform twist of an elliptical rod: the max shear is 2Gτ a² b/(a² + b²) at the ends of
    /// the minor axis (Saint-Venant's elliptical solution, a ≥ b semi-axes).
    #[test]
    fn uniform_twist_matches_the_ellipse_torsion_formula() {
        let (a, b) = (0.25, 0.1);
        let sec = section(SectionShape::Ellipse {
            semi_axis_a: a,
            semi_axis_b: b,
        });
        let rate = 0.05;
        let st = twisted_uniformly(&sec, rate);
        let n = st.len() - 1;
        let expected = 3f64.sqrt() * 2.0 * G * rate * a * a * b / (a * a + b * b);
        for (i, v) in st.iter().enumerate().skip(1).take(n - 1) {
            let rel = (v.von_mises - expected).abs() / expected;
            // Issue 5 asks for 2 %; the warping function of an ellipse is the quadratic
            // −(a² − b²)/(a² + b²)·xy, which the section FEM reproduces exactly, so the
            // agreement is to round-off.
            assert!(
                rel < 1e-9,
                "vertex {i}: {} vs {expected} ({rel:e})",
                v.von_mises
            );
        }
        println!("ellipse twist: σ_vM {} vs {expected}", st[n / 2].von_mises);
    }

    /// The rest state carries no stress, and the summary picks the maximum and ranks.
    #[test]
    fn rest_state_is_stress_free_and_summary_ranks() {
        let rod = straight_rod(10, 2.0);
        let (_, sec) = rectangle(0.5, 0.2);
        let st = vertex_stresses(&rod, &sec);
        assert!(st.iter().all(|v| v.von_mises == 0.0));
        let s = summarise(&[3.0, 1.0, 4.0, 1.0, 5.0]).unwrap();
        assert_eq!((s.max, s.argmax, s.median), (5.0, 4, 3.0));
        assert!(summarise(&[]).is_none());
    }
}
