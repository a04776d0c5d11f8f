//! The combinatorics the planarisation terms need (docs/design/MATH.md §9.3): every joint's
//! neighbours along its A and its B curve, the segments, the quads and the curve-end joints of a
//! grid-like curve network (the square and the rhombus topologies of §12.1).

use thiserror::Error;

use crate::geom::network::{CurveNetwork, Family, NetworkError};

/// Why a network cannot be planarised.
#[derive(Debug, Error, PartialEq)]
pub enum TopologyError {
    #[error(transparent)]
    Network(#[from] NetworkError),
    #[error("joint {joint} lies on more than one family-{family:?} curve (curves {first} and {second}); the planarisation needs a grid-like network")]
    TwoCurvesOfOneFamily {
        joint: usize,
        family: Family,
        first: usize,
        second: usize,
    },
    #[error("joint {joint} is visited twice by curve {curve} (closed curves are not supported by the planarisation)")]
    RepeatedJoint { curve: usize, joint: usize },
    #[error("joint {joint} lies on no curve of family {family:?}")]
    MissingFamily { joint: usize, family: Family },
    #[error("the network has no quads (cells bounded by two A and two B segments)")]
    NoQuads,
}

/// Where a joint sits on its curve of one family.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct CurvePlace {
    pub curve: usize,
    pub prev: Option<usize>,
    pub next: Option<usize>,
}

impl CurvePlace {
    /// The edge used for the joint angle (§9.3): to the next joint, at the curve's last joint
    /// from the previous one, as `(from, to)`.
    pub fn angle_edge(&self, joint: usize) -> (usize, usize) {
        match (self.next, self.prev) {
            (Some(n), _) => (joint, n),
            (None, Some(p)) => (p, joint),
            // Not reached: a curve has at least two joints.
            (None, None) => (joint, joint),
        }
    }
}

/// The planarisation's view of a curve network.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanarisationTopology {
    pub num_joints: usize,
    /// Joint lists of the curves, with their families (the network's order).
    pub curves: Vec<(Vec<usize>, Family)>,
    /// Each joint's place on its A and its B curve.
    pub places: Vec<[CurvePlace; 2]>,
    /// Consecutive joint pairs of every curve, curve by curve.
    pub segments: Vec<[usize; 2]>,
    /// Quads `[j, A-next(j), B-next(A-next(j)), B-next(j)]` with `A-next(B-next(j))` equal to
    /// the third corner: corner 1, its A-neighbour, the opposite corner, its B-neighbour.
    pub quads: Vec<[usize; 4]>,
    /// Joints at which some curve ends (the "boundary" of the soft pinning term).
    pub curve_ends: Vec<usize>,
}

impl PlanarisationTopology {
    /// The `(from, to)` edges along joint `j`'s A and B curves that its joint angle `α_j` is
    /// measured between (§9.3).
    pub fn angle_edges(&self, j: usize) -> [(usize, usize); 2] {
        let [a, b] = self.places[j];
        [a.angle_edge(j), b.angle_edge(j)]
    }

    /// Reads the topology of a grid-like network: every joint on exactly one curve of each
    /// family, open curves.
    pub fn from_network(network: &CurveNetwork) -> Result<Self, TopologyError> {
        // The rules every C-shell network obeys (curve lengths, joint indices, both families
        // at every joint); the grid-like structure is checked below.
        network.validate()?;
        let nj = network.num_joints;
        let mut places: Vec<[Option<CurvePlace>; 2]> = vec![[None, None]; nj];
        let mut segments = Vec::new();
        let mut curves = Vec::with_capacity(network.curves.len());
        let mut is_end = vec![false; nj];
        for (c, curve) in network.curves.iter().enumerate() {
            let js = &curve.joints;
            let slot = curve.family.index();
            for (k, &j) in js.iter().enumerate() {
                if js[..k].contains(&j) {
                    return Err(TopologyError::RepeatedJoint { curve: c, joint: j });
                }
                if let Some(other) = places[j][slot] {
                    return Err(TopologyError::TwoCurvesOfOneFamily {
                        joint: j,
                        family: curve.family,
                        first: other.curve,
                        second: c,
                    });
                }
                places[j][slot] = Some(CurvePlace {
                    curve: c,
                    prev: (k > 0).then(|| js[k - 1]),
                    next: js.get(k + 1).copied(),
                });
            }
            segments.extend(js.windows(2).map(|w| [w[0], w[1]]));
            is_end[js[0]] = true;
            is_end[js[js.len() - 1]] = true;
            curves.push((js.clone(), curve.family));
        }
        let mut full = Vec::with_capacity(nj);
        for (j, p) in places.iter().enumerate() {
            match p {
                [Some(a), Some(b)] => full.push([*a, *b]),
                [None, _] => {
                    return Err(TopologyError::MissingFamily {
                        joint: j,
                        family: Family::A,
                    })
                }
                [_, None] => {
                    return Err(TopologyError::MissingFamily {
                        joint: j,
                        family: Family::B,
                    })
                }
            }
        }
        let mut quads = Vec::new();
        for (j, [a, b]) in full.iter().enumerate() {
            let (Some(ja), Some(jb)) = (a.next, b.next) else {
                continue;
            };
            let (Some(opposite), Some(check)) = (full[ja][1].next, full[jb][0].next) else {
                continue;
            };
            if opposite == check {
                quads.push([j, ja, opposite, jb]);
            }
        }
        if quads.is_empty() {
            return Err(TopologyError::NoQuads);
        }
        Ok(PlanarisationTopology {
            num_joints: nj,
            curves,
            places: full,
            segments,
            quads,
            curve_ends: (0..nj).filter(|&j| is_end[j]).collect(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::layout::{regular_grid, rhombus_grid, RegularGrid, RhombusGrid};

    #[test]
    fn square_grid_has_its_cells_as_quads_and_its_rim_as_curve_ends() {
        let design = regular_grid(&RegularGrid {
            n_u: 4,
            n_v: 5,
            ..RegularGrid::default()
        })
        .unwrap();
        let t = PlanarisationTopology::from_network(&design.network).unwrap();
        assert_eq!(t.num_joints, 20);
        assert_eq!(t.segments.len(), 4 * 4 + 5 * 3);
        assert_eq!(t.quads.len(), 3 * 4);
        // Joint (i, k) = i·5 + k: A curves are rows, B curves columns.
        assert!(t.quads.contains(&[0, 1, 6, 5]));
        assert!(t.quads.contains(&[13, 14, 19, 18]));
        // Curve ends: the first and last column and row ends: the rim minus nothing (every rim
        // joint ends a row or a column).
        let rim: Vec<usize> = (0..20)
            .filter(|&j| j / 5 == 0 || j / 5 == 3 || j % 5 == 0 || j % 5 == 4)
            .collect();
        assert_eq!(t.curve_ends, rim);
        // The angle edge at a row's last joint points from its predecessor.
        assert_eq!(t.places[4][0].angle_edge(4), (3, 4));
        assert_eq!(t.places[0][1].angle_edge(0), (0, 5));
    }

    #[test]
    fn rhombus_grid_quads_are_its_lattice_cells() {
        let design = rhombus_grid(&RhombusGrid {
            n_x: 6,
            n_y: 4,
            spacing_x: 1.0,
            spacing_y: 1.0,
            interior_control_points: 1,
        })
        .unwrap();
        let t = PlanarisationTopology::from_network(&design.network).unwrap();
        assert!(!t.quads.is_empty());
        // Every quad is a lattice rhombus: its diagonals are perpendicular and its four sides
        // equal (spacing √2 on a square lattice).
        let xy = |j: usize| design.joint_xy(j);
        for q in &t.quads {
            let side = |a: usize, b: usize| {
                let (p, r) = (xy(q[a]), xy(q[b]));
                ((p[0] - r[0]).powi(2) + (p[1] - r[1]).powi(2)).sqrt()
            };
            for (a, b) in [(0, 1), (1, 2), (2, 3), (3, 0)] {
                assert!((side(a, b) - 2f64.sqrt()).abs() < 1e-12, "quad {q:?}");
            }
        }
    }

    #[test]
    fn networks_that_are_not_grids_are_refused() {
        let design = regular_grid(&RegularGrid::default()).unwrap();
        // A row made of two curves that meet at joint 3 is a valid C-shell network (one rod
        // through the joint) but not a grid with one curve per family at every joint.
        let mut net = design.network.clone();
        let mut second = net.curves[0].clone();
        second.joints = net.curves[0].joints[3..].to_vec();
        second.interior_control_points = net.curves[0].interior_control_points[3..].to_vec();
        net.curves[0].joints.truncate(4);
        net.curves[0].interior_control_points.truncate(3);
        net.curves.push(second);
        assert!(net.validate().is_ok());
        assert!(matches!(
            PlanarisationTopology::from_network(&net),
            Err(TopologyError::TwoCurvesOfOneFamily { joint: 3, .. })
        ));
        let mut net = design.network.clone();
        net.curves[0].joints[2] = 99;
        assert!(matches!(
            PlanarisationTopology::from_network(&net),
            Err(TopologyError::Network(NetworkError::JointOutOfRange {
                joint: 99,
                ..
            }))
        ));
    }
}
