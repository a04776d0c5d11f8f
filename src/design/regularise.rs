//! The regularisers and the flat-angle constraint of the design objective
//! (docs/design/MATH.md §8.2–§8.5), each with its exact gradient:
//!
//! * [`ControlPointLaplacian`] — `R_ip(q)`, the control-point Laplacian over both families with
//!   proximal anchors for the rows that have no neighbours (§8.3);
//! * [`RestCurvatureSmoothing`] — `R_κ(p)`, first differences of consecutive rest curvatures
//!   inside segments and across the joints of continuing rods (§8.4);
//! * [`soft_min`] — the LSE soft minimum of the flat joint angles and its softmax weights (§8.5).

use crate::geom::network::{CurveNetwork, Family};

/// Why a regulariser cannot be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum RegulariserError {
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    #[error("segment from joint {a} to joint {b} has coincident end joints")]
    DegenerateChord { a: usize, b: usize },
}

fn check(what: &'static str, expected: usize, got: usize) -> Result<(), RegulariserError> {
    if expected == got {
        Ok(())
    } else {
        Err(RegulariserError::Length {
            what,
            expected,
            got,
        })
    }
}

/// An interior control point: the segment's joints, `λ_m` and its offset variable (§1.3).
#[derive(Clone, Copy, Debug)]
struct InteriorPoint {
    a: usize,
    b: usize,
    lambda: f64,
    /// Index of its offset in `q`.
    offset: usize,
}

/// `R_ip = ½ Σ_i |(Lc)_i − r_i|²` over all control points `c_i(q)` (§8.3).
#[derive(Clone, Debug)]
pub struct ControlPointLaplacian {
    num_joints: usize,
    interior: Vec<InteriorPoint>,
    /// Out-neighbours of every control point after the curve-end removals (sorted, unique).
    neighbours: Vec<Vec<usize>>,
}

impl ControlPointLaplacian {
    pub fn new(network: &CurveNetwork) -> Self {
        let nj = network.num_joints;
        let mut interior = Vec::with_capacity(network.num_offsets());
        // Control-point lists of the curves (joints, interior ids nJ + offset index).
        let mut lists: Vec<(Family, Vec<usize>)> = Vec::with_capacity(network.curves.len());
        let segments = network.segments();
        let mut seg_iter = segments.iter();
        for curve in &network.curves {
            let mut list = vec![curve.joints[0]];
            for _ in 0..curve.num_segments() {
                let Some(s) = seg_iter.next() else { break };
                let n = s.num_offsets;
                for m in 1..=n {
                    let offset = s.first_offset + m - 1;
                    interior.push(InteriorPoint {
                        a: s.start_joint,
                        b: s.end_joint,
                        lambda: m as f64 / (n + 1) as f64,
                        offset: 2 * nj + offset,
                    });
                    list.push(nj + offset);
                }
                list.push(s.end_joint);
            }
            lists.push((curve.family, list));
        }
        let n = nj + interior.len();
        // Undirected family edges per point, then the directed out-neighbours.
        let mut family_edges: Vec<[Vec<usize>; 2]> = vec![[Vec::new(), Vec::new()]; n];
        for (family, list) in &lists {
            for w in list.windows(2) {
                family_edges[w[0]][family.index()].push(w[1]);
                family_edges[w[1]][family.index()].push(w[0]);
            }
        }
        let neighbours = family_edges
            .iter()
            .map(|per_family| {
                let mut out = Vec::new();
                for edges in per_family {
                    // The end of a family curve (exactly one incident edge of that family) keeps
                    // no edge to its neighbour; the neighbour keeps its edge to it.
                    if edges.len() != 1 {
                        out.extend_from_slice(edges);
                    }
                }
                out.sort_unstable();
                out.dedup();
                out
            })
            .collect();
        ControlPointLaplacian {
            num_joints: nj,
            interior,
            neighbours,
        }
    }

    pub fn num_control_points(&self) -> usize {
        self.num_joints + self.interior.len()
    }

    /// Control points `c(q)` (joints first, then the interior points in offset order).
    pub fn control_points(&self, q: &[f64]) -> Result<Vec<[f64; 2]>, RegulariserError> {
        check(
            "design variables",
            2 * self.num_joints + self.interior.len(),
            q.len(),
        )?;
        let mut c: Vec<[f64; 2]> = (0..self.num_joints)
            .map(|j| [q[2 * j], q[2 * j + 1]])
            .collect();
        for p in &self.interior {
            let (ca, cb) = (c[p.a], c[p.b]);
            let (nu, _) =
                left_normal(ca, cb).ok_or(RegulariserError::DegenerateChord { a: p.a, b: p.b })?;
            let o = q[p.offset];
            c.push([
                (1.0 - p.lambda) * ca[0] + p.lambda * cb[0] + o * nu[0],
                (1.0 - p.lambda) * ca[1] + p.lambda * cb[1] + o * nu[1],
            ]);
        }
        Ok(c)
    }

    /// Whether control point `i` has no neighbours (its row pulls it to its anchor).
    pub fn is_anchored(&self, i: usize) -> bool {
        self.neighbours[i].is_empty()
    }

    /// `R_ip` and its gradient with respect to `q` (overwritten). `anchors` are the control
    /// points at the last accepted iterate (only the anchored rows use them).
    pub fn value_and_gradient(
        &self,
        q: &[f64],
        anchors: &[[f64; 2]],
        grad: &mut [f64],
    ) -> Result<f64, RegulariserError> {
        let n = self.num_control_points();
        check("anchors", n, anchors.len())?;
        check("gradient", q.len(), grad.len())?;
        let c = self.control_points(q)?;
        // Residuals and ∂R/∂c = Lᵀ(Lc − r).
        let mut value = 0.0;
        let mut dc = vec![[0.0f64; 2]; n];
        for i in 0..n {
            let nb = &self.neighbours[i];
            let res = if nb.is_empty() {
                [c[i][0] - anchors[i][0], c[i][1] - anchors[i][1]]
            } else {
                let w = 1.0 / nb.len() as f64;
                let mut mean = [0.0; 2];
                for &j in nb {
                    mean[0] += w * c[j][0];
                    mean[1] += w * c[j][1];
                }
                [mean[0] - c[i][0], mean[1] - c[i][1]]
            };
            value += 0.5 * (res[0] * res[0] + res[1] * res[1]);
            if nb.is_empty() {
                dc[i][0] += res[0];
                dc[i][1] += res[1];
            } else {
                let w = 1.0 / nb.len() as f64;
                for &j in nb {
                    dc[j][0] += w * res[0];
                    dc[j][1] += w * res[1];
                }
                dc[i][0] -= res[0];
                dc[i][1] -= res[1];
            }
        }
        // Pull back through c(q): joints map by the identity; an interior point depends on its
        // segment's joints (also through the chord's left normal) and on its offset.
        grad.fill(0.0);
        for j in 0..self.num_joints {
            grad[2 * j] += dc[j][0];
            grad[2 * j + 1] += dc[j][1];
        }
        for (k, p) in self.interior.iter().enumerate() {
            let g = dc[self.num_joints + k];
            let (ca, cb) = (c[p.a], c[p.b]);
            let (nu, dnu_dcb) =
                left_normal(ca, cb).ok_or(RegulariserError::DegenerateChord { a: p.a, b: p.b })?;
            let o = q[p.offset];
            grad[p.offset] += g[0] * nu[0] + g[1] * nu[1];
            // ∂C/∂C_b = λ I + o ∂ν/∂C_b, ∂C/∂C_a = (1 − λ) I − o ∂ν/∂C_b.
            for col in 0..2 {
                let through_normal = o * (g[0] * dnu_dcb[0][col] + g[1] * dnu_dcb[1][col]);
                grad[2 * p.b + col] += p.lambda * g[col] + through_normal;
                grad[2 * p.a + col] += (1.0 - p.lambda) * g[col] - through_normal;
            }
        }
        Ok(value)
    }
}

/// The left normal `ν = (−τ_y, τ_x)` of the unit chord `τ` from `a` to `b`, and `∂ν/∂b`
/// (`= −∂ν/∂a`); `None` for coincident joints.
fn left_normal(a: [f64; 2], b: [f64; 2]) -> Option<([f64; 2], [[f64; 2]; 2])> {
    let d = [b[0] - a[0], b[1] - a[1]];
    let len = (d[0] * d[0] + d[1] * d[1]).sqrt();
    if len.is_nan() || len <= 0.0 {
        return None;
    }
    let t = [d[0] / len, d[1] / len];
    // ∂τ/∂b = (I − ττᵀ)/len; ν = Rot90·τ with Rot90 = [[0, −1], [1, 0]].
    let p = [
        [(1.0 - t[0] * t[0]) / len, -t[0] * t[1] / len],
        [-t[0] * t[1] / len, (1.0 - t[1] * t[1]) / len],
    ];
    Some(([-t[1], t[0]], [[-p[1][0], -p[1][1]], [p[0][0], p[0][1]]]))
}

/// `R_κ = ½ Σ (κ̄1_a − κ̄1_b)²` over the pairs of consecutive rest curvatures (§8.4), in the
/// layout of `p` (κ̄1 at vertices 1..S−1 of every segment first, then the segment lengths).
#[derive(Clone, Debug)]
pub struct RestCurvatureSmoothing {
    pairs: Vec<(usize, usize)>,
    num_kappa: usize,
}

impl RestCurvatureSmoothing {
    /// Pairs inside every segment (`S` edges each, segments in curve order) and, for every rod
    /// continuing through a joint, vertex `S − 1` of the incoming segment with vertex 1 of the
    /// outgoing one (all segments follow their curve's orientation in the spline design).
    pub fn new(network: &CurveNetwork, subdivision: usize) -> Self {
        let per = subdivision.saturating_sub(1);
        let mut pairs = Vec::new();
        let mut seg = 0;
        for curve in &network.curves {
            for k in 0..curve.num_segments() {
                let base = seg * per;
                for v in 0..per.saturating_sub(1) {
                    pairs.push((base + v, base + v + 1));
                }
                if k + 1 < curve.num_segments() && per > 0 {
                    pairs.push((base + per - 1, base + per));
                }
                seg += 1;
            }
        }
        RestCurvatureSmoothing {
            pairs,
            num_kappa: seg * per,
        }
    }

    pub fn num_pairs(&self) -> usize {
        self.pairs.len()
    }

    /// `R_κ` and `∂R_κ/∂p` (overwritten; zero on the length entries).
    pub fn value_and_gradient(&self, p: &[f64], grad: &mut [f64]) -> Result<f64, RegulariserError> {
        if p.len() < self.num_kappa {
            return Err(RegulariserError::Length {
                what: "rest parameters",
                expected: self.num_kappa,
                got: p.len(),
            });
        }
        check("gradient", p.len(), grad.len())?;
        grad.fill(0.0);
        let mut value = 0.0;
        for &(a, b) in &self.pairs {
            let d = p[a] - p[b];
            value += 0.5 * d * d;
            grad[a] += d;
            grad[b] -= d;
        }
        Ok(value)
    }
}

/// The soft minimum `−s·ln Σ_j exp(−α_j/s)` of `angles`, evaluated with the max shift, and its
/// softmax weights `∂α_min/∂α_j` (§8.5). `None` for an empty list.
pub fn soft_min(angles: &[f64], s: f64) -> Option<(f64, Vec<f64>)> {
    let min = angles.iter().copied().fold(f64::INFINITY, f64::min);
    if !min.is_finite() || s.is_nan() || s <= 0.0 {
        return None;
    }
    let weights: Vec<f64> = angles.iter().map(|a| (-(a - min) / s).exp()).collect();
    let sum: f64 = weights.iter().sum();
    let value = min - s * sum.ln();
    Some((value, weights.into_iter().map(|w| w / sum).collect()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::layout::{regular_grid, RegularGrid};
    use crate::testing::Lcg;

    /// A 4 × 5 grid with 2 interior control points per segment, perturbed joints and offsets.
    fn grid_design() -> (CurveNetwork, Vec<f64>) {
        let d = regular_grid(&RegularGrid {
            n_u: 4,
            n_v: 5,
            spacing_u: 10.0,
            spacing_v: 8.0,
            angle: 1.2,
            interior_control_points: 2,
        })
        .unwrap();
        let mut q = d.q.clone();
        for (v, r) in q.iter_mut().zip(Lcg::new(3).vec(d.q.len())) {
            *v += 0.7 * r;
        }
        (d.network, q)
    }

    #[test]
    fn laplacian_rows_follow_the_curve_end_rule() {
        let (network, _) = grid_design();
        let lap = ControlPointLaplacian::new(&network);
        assert_eq!(lap.num_control_points(), 20 + network.num_offsets());
        // Corner joints of the grid end one curve of each family: no neighbours, anchored.
        for corner in [0, 4, 15, 19] {
            assert!(lap.is_anchored(corner), "corner {corner}");
        }
        // An interior joint has two neighbours along each family; interior control points
        // two along their own curve.
        assert_eq!(lap.neighbours[6].len(), 4);
        assert!(!lap.is_anchored(20));
        assert_eq!(lap.neighbours[20].len(), 2);
        // A boundary (non-corner) joint keeps only its own continuing family.
        assert_eq!(lap.neighbours[1].len(), 2);
    }

    #[test]
    fn laplacian_gradient_matches_finite_differences() {
        let (network, q) = grid_design();
        let lap = ControlPointLaplacian::new(&network);
        let mut anchors = lap.control_points(&q).unwrap();
        for (a, r) in anchors
            .iter_mut()
            .zip(Lcg::new(5).vec(2 * lap.num_control_points()).chunks(2))
        {
            a[0] += r[0];
            a[1] += r[1];
        }
        let mut g = vec![0.0; q.len()];
        lap.value_and_gradient(&q, &anchors, &mut g).unwrap();
        let mut scratch = vec![0.0; q.len()];
        let h = 1e-6;
        let scale = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let mut worst = 0.0f64;
        for i in 0..q.len() {
            let mut qp = q.clone();
            qp[i] += h;
            let fp = lap.value_and_gradient(&qp, &anchors, &mut scratch).unwrap();
            qp[i] -= 2.0 * h;
            let fm = lap.value_and_gradient(&qp, &anchors, &mut scratch).unwrap();
            worst = worst.max(((fp - fm) / (2.0 * h) - g[i]).abs() / scale);
        }
        assert!(worst < 1e-7, "relative error {worst:.3e}");
    }

    #[test]
    fn laplacian_vanishes_on_straight_evenly_spaced_beams() {
        // A regular grid with zero offsets: interior points sit at the chord thirds, joints at
        // the averages of their neighbours, so only the anchored corners (at their anchors)
        // and the boundary rows contribute — all zero here.
        let d = regular_grid(&RegularGrid {
            n_u: 3,
            n_v: 3,
            spacing_u: 6.0,
            spacing_v: 6.0,
            angle: std::f64::consts::FRAC_PI_2,
            interior_control_points: 2,
        })
        .unwrap();
        let lap = ControlPointLaplacian::new(&d.network);
        let anchors = lap.control_points(&d.q).unwrap();
        let mut g = vec![0.0; d.q.len()];
        let v = lap.value_and_gradient(&d.q, &anchors, &mut g).unwrap();
        assert!(v < 1e-24, "{v}");
        assert!(g.iter().all(|x| x.abs() < 1e-12));
    }

    #[test]
    fn curvature_smoothing_pairs_and_gradient() {
        let (network, _) = grid_design();
        let s = 10;
        let smooth = RestCurvatureSmoothing::new(&network, s);
        let segments = network.num_segments();
        let continuing: usize = network
            .curves
            .iter()
            .map(|c| c.num_segments().saturating_sub(1))
            .sum();
        assert_eq!(smooth.num_pairs(), segments * (s - 2) + continuing);
        let p = Lcg::new(9).vec(segments * (s - 1) + segments);
        let mut g = vec![0.0; p.len()];
        let v = smooth.value_and_gradient(&p, &mut g).unwrap();
        // R_κ is quadratic: the central difference is exact up to round-off.
        let h = 1e-4;
        let mut scratch = vec![0.0; p.len()];
        for i in [0, 1, 8, 9, 17, p.len() - 1] {
            let mut pp = p.clone();
            pp[i] += h;
            let fp = smooth.value_and_gradient(&pp, &mut scratch).unwrap();
            pp[i] -= 2.0 * h;
            let fm = smooth.value_and_gradient(&pp, &mut scratch).unwrap();
            assert!(((fp - fm) / (2.0 * h) - g[i]).abs() < 1e-9, "entry {i}");
        }
        assert!(v > 0.0);
        assert!(g[p.len() - 1] == 0.0, "lengths do not enter R_κ");
    }

    #[test]
    fn soft_min_value_weights_and_gradient() {
        // MATH.md §8.5: dome02's stored flat state, min 0.380600, soft min 0.357323 — here a
        // small check of the formula and of the stable evaluation.
        let angles = [0.5, 0.38, 0.39, 1.2];
        let s = 0.01;
        let (v, w) = soft_min(&angles, s).unwrap();
        let direct = -s * angles.iter().map(|a| (-a / s).exp()).sum::<f64>().ln();
        assert!((v - direct).abs() < 1e-14);
        assert!(v < 0.38);
        assert!((w.iter().sum::<f64>() - 1.0).abs() < 1e-15);
        let h = 1e-7;
        for i in 0..angles.len() {
            let mut a = angles;
            a[i] += h;
            let fp = soft_min(&a, s).unwrap().0;
            a[i] -= 2.0 * h;
            let fm = soft_min(&a, s).unwrap().0;
            assert!(((fp - fm) / (2.0 * h) - w[i]).abs() < 1e-7, "entry {i}");
        }
        // Far-apart angles: no overflow, the minimum dominates.
        let (v, _) = soft_min(&[100.0, 0.1], s).unwrap();
        assert!((v - 0.1).abs() < 1e-12);
        assert!(soft_min(&[], s).is_none());
    }
}
