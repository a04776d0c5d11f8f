//! The flat-quad non-inversion constraint of the design optimisation (docs/design/MATH.md §8.5,
//! the authors' `minArea`): for every quad of the joint grid, the larger over its two
//! triangulations of the smaller signed triangle area (times the quad's starting orientation)
//! is at least `minArea·ℓ_A·ℓ_B/(2·n_quads)`, on the flat joint positions of `q`. The areas and
//! their gradients are the planarisation's ([`FlatConstraints`]); this file finds the quads of a
//! curve network and maps the rows onto `q`.

use crate::design::planarise::constraints::FlatConstraints;
use crate::geom::network::{CurveNetwork, Family, PlanarDesign};

/// The joint after `j` along each family and the one before it (`None` at a curve's end).
#[derive(Clone, Copy, Default)]
struct Neighbours {
    next: [Option<usize>; 2],
    previous: [Option<usize>; 2],
}

/// The quads of the joint grid, each once, corners in the order `j`, A-next, then B-next of
/// that, then A-previous of that (whose B-previous must be `j` again): found by walking from
/// every joint. A network whose curves of one family do not run the same way closes fewer
/// quads; a joint with two curves of a family ending at it (one rod of two curves) links them.
pub fn joint_grid_quads(network: &CurveNetwork) -> Vec<[usize; 4]> {
    let mut around = vec![Neighbours::default(); network.num_joints];
    for curve in &network.curves {
        let f = curve.family.index();
        for pair in curve.joints.windows(2) {
            around[pair[0]].next[f] = Some(pair[1]);
            around[pair[1]].previous[f] = Some(pair[0]);
        }
    }
    let (a, b) = (Family::A.index(), Family::B.index());
    let mut quads = Vec::new();
    for j in 0..network.num_joints {
        let walk = || {
            let j1 = around[j].next[a]?;
            let j2 = around[j1].next[b]?;
            let j3 = around[j2].previous[a]?;
            (around[j3].previous[b]? == j).then_some([j, j1, j2, j3])
        };
        if let Some(quad) = walk() {
            quads.push(quad);
        }
    }
    quads
}

/// The largest joint-to-joint polyline length among the curves of `family` (`ℓ_X` of §8.5).
fn longest_polyline(design: &PlanarDesign, family: Family) -> f64 {
    design
        .network
        .curves
        .iter()
        .filter(|c| c.family == family)
        .map(|c| {
            c.joints
                .windows(2)
                .map(|p| {
                    let (u, v) = (design.joint_xy(p[0]), design.joint_xy(p[1]));
                    (u[0] - v[0]).hypot(u[1] - v[1])
                })
                .sum::<f64>()
        })
        .fold(0.0, f64::max)
}

/// The constraint rows of one design: one per quad.
pub(super) struct QuadAreaConstraint {
    constraints: FlatConstraints,
    num_joints: usize,
}

impl QuadAreaConstraint {
    /// The constraint of `design`'s quads with the factor `min_area`, orientations and
    /// lengths of the starting design; `None` when the network closes no quad.
    pub(super) fn new(design: &PlanarDesign, min_area: f64) -> Option<Self> {
        let quads = joint_grid_quads(&design.network);
        if quads.is_empty() {
            return None;
        }
        let num_joints = design.network.num_joints;
        let c0: Vec<[f64; 2]> = (0..num_joints).map(|j| design.joint_xy(j)).collect();
        let constraints = FlatConstraints::new(
            quads,
            &c0,
            min_area,
            longest_polyline(design, Family::A),
            longest_polyline(design, Family::B),
        );
        Some(QuadAreaConstraint {
            constraints,
            num_joints,
        })
    }

    /// Number of rows (quads).
    pub(super) fn len(&self) -> usize {
        self.constraints.len() / 5
    }

    /// The rows at the design vector `q` (`g_k ≥ 0` feasible) and, per row, `∂g_k/∂q` (dense
    /// over `q`, nonzero only on the joints' entries).
    pub(super) fn evaluate(&self, q: &[f64]) -> (Vec<f64>, Vec<Vec<f64>>) {
        let c: Vec<[f64; 2]> = (0..self.num_joints)
            .map(|j| [q[2 * j], q[2 * j + 1]])
            .collect();
        let rows = self.constraints.len();
        let n = 2 * self.num_joints;
        let mut values = vec![0.0; rows];
        let mut jacobian = vec![0.0; rows * n];
        self.constraints
            .evaluate(&c, &mut values, Some(&mut jacobian));
        // The planarisation's rows are an area and four corner angles per quad; the design
        // optimisation keeps the area (the corner angles of a flat C-shell are the joint angles
        // its soft-minimum constraint already bounds).
        let quads = self.len();
        let mut area_values = Vec::with_capacity(quads);
        let mut gradients = Vec::with_capacity(quads);
        for k in 0..quads {
            let row = 5 * k;
            area_values.push(values[row]);
            let mut g = vec![0.0; q.len()];
            g[..n].copy_from_slice(&jacobian[row * n..(row + 1) * n]);
            gradients.push(g);
        }
        (area_values, gradients)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::network::NetworkCurve;

    /// A 3 × 3 grid of joints (A along x, B along y), joint `j = 3·row + column`.
    fn grid() -> PlanarDesign {
        let mut curves = Vec::new();
        for r in 0..3 {
            curves.push(NetworkCurve {
                joints: (0..3).map(|c| 3 * r + c).collect(),
                family: Family::A,
                interior_control_points: vec![1, 1],
            });
        }
        for c in 0..3 {
            curves.push(NetworkCurve {
                joints: (0..3).map(|r| 3 * r + c).collect(),
                family: Family::B,
                interior_control_points: vec![1, 1],
            });
        }
        let network = CurveNetwork {
            num_joints: 9,
            curves,
        };
        let mut q = Vec::new();
        for j in 0..9 {
            q.push((j % 3) as f64 + 0.1 * (j as f64).sin());
            q.push((j / 3) as f64 + 0.1 * (j as f64).cos());
        }
        q.extend(std::iter::repeat_n(0.0, network.num_offsets()));
        PlanarDesign::new(network, q).unwrap()
    }

    #[test]
    fn a_grid_closes_each_quad_once() {
        let quads = joint_grid_quads(&grid().network);
        assert_eq!(
            quads,
            vec![[0, 1, 4, 3], [1, 2, 5, 4], [3, 4, 7, 6], [4, 5, 8, 7]]
        );
    }

    #[test]
    fn rows_are_positive_at_the_start_and_their_gradients_match_finite_differences() {
        let design = grid();
        let constraint = QuadAreaConstraint::new(&design, 0.1).unwrap();
        assert_eq!(constraint.len(), 4);
        let (values, gradients) = constraint.evaluate(&design.q);
        assert!(values.iter().all(|&v| v > 0.0), "{values:?}");
        let h = 1e-6;
        for i in 0..design.q.len() {
            let mut plus = design.q.clone();
            let mut minus = design.q.clone();
            plus[i] += h;
            minus[i] -= h;
            let (vp, _) = constraint.evaluate(&plus);
            let (vm, _) = constraint.evaluate(&minus);
            for k in 0..values.len() {
                let fd = (vp[k] - vm[k]) / (2.0 * h);
                // The rows are piecewise quadratic in q (min/max of triangle areas): central
                // differences are exact up to round-off away from a switch of the active piece.
                assert!(
                    (fd - gradients[k][i]).abs() < 1e-8,
                    "row {k}, q[{i}]: fd {fd} vs {}",
                    gradients[k][i]
                );
            }
        }
        // Folding a quad over makes its row negative.
        let mut folded = design.q.clone();
        folded[2 * 4] = 2.5;
        folded[2 * 4 + 1] = -0.5;
        let (v, _) = constraint.evaluate(&folded);
        assert!(v.iter().any(|&x| x < 0.0), "{v:?}");
    }
}
