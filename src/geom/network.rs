//! The topology of a planar C-shell design (docs/design/MATH.md §1.1–§1.3): joints, curves of two
//! families, interior control points per segment, and the design vector `q`.

use thiserror::Error;

/// Rod family. At every joint the family-A curve is rod A and the family-B curve is rod B.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Family {
    A,
    B,
}

impl Family {
    pub fn index(self) -> usize {
        match self {
            Family::A => 0,
            Family::B => 1,
        }
    }

    pub fn from_index(i: usize) -> Option<Family> {
        match i {
            0 => Some(Family::A),
            1 => Some(Family::B),
            _ => None,
        }
    }
}

/// One curve (= one rod of the linkage): an ordered chain of joints.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkCurve {
    /// Joint indices along the curve; consecutive pairs are the curve's segments.
    pub joints: Vec<usize>,
    pub family: Family,
    /// Number of interior control points of each segment (`joints.len() - 1` entries).
    pub interior_control_points: Vec<usize>,
}

impl NetworkCurve {
    pub fn num_segments(&self) -> usize {
        self.joints.len().saturating_sub(1)
    }
}

/// A segment of the network in the global segment order (curves in order, segments in curve order).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SegmentRef {
    pub curve: usize,
    /// Index of the segment inside its curve.
    pub local: usize,
    pub start_joint: usize,
    pub end_joint: usize,
    /// Offset of this segment's first interior control point in the offset block of `q`.
    pub first_offset: usize,
    pub num_offsets: usize,
}

#[derive(Debug, Error, PartialEq)]
pub enum NetworkError {
    #[error("the network has no curves")]
    NoCurves,
    #[error("curve {curve} has {count} joint(s); a curve needs at least two")]
    TooFewJoints { curve: usize, count: usize },
    #[error("curve {curve} names joint {joint}, but there are only {num_joints} joints")]
    JointOutOfRange {
        curve: usize,
        joint: usize,
        num_joints: usize,
    },
    #[error("curve {curve} has {given} interior-control-point counts for {segments} segments")]
    ControlPointCount {
        curve: usize,
        given: usize,
        segments: usize,
    },
    #[error("curve {curve} visits joint {joint} twice in a row (zero-length segment)")]
    RepeatedJoint { curve: usize, joint: usize },
    #[error("joint {joint} lies on no curve")]
    IsolatedJoint { joint: usize },
    #[error("joint {joint} has {count} incident segments of family {family:?}; at most one rod per family may pass a joint")]
    FamilyClash {
        joint: usize,
        family: Family,
        count: usize,
    },
    #[error("joint {joint} is not the crossing of an A and a B rod")]
    NotACrossing { joint: usize },
    #[error("design vector has {given} entries, the network needs n_q = {expected}")]
    DesignLength { given: usize, expected: usize },
    #[error("design vector entry {index} is not finite")]
    NonFinite { index: usize },
    #[error("segment {segment} joins joints {a} and {b}, which coincide")]
    DegenerateChord { segment: usize, a: usize, b: usize },
}

/// Joints plus curves; the topology part of a design.
#[derive(Clone, Debug, PartialEq)]
pub struct CurveNetwork {
    pub num_joints: usize,
    pub curves: Vec<NetworkCurve>,
}

impl CurveNetwork {
    /// Checks the rules every C-shell network obeys: each curve has at least two joints and a
    /// control-point count per segment; at every joint each family has one or two incident
    /// segments (one rod of that family ends there, or one rod passes through — possibly made of
    /// two curves that end there, as in shell02's one-segment curves), and both families meet.
    pub fn validate(&self) -> Result<(), NetworkError> {
        if self.curves.is_empty() {
            return Err(NetworkError::NoCurves);
        }
        let mut per_family = vec![[0usize; 2]; self.num_joints];
        for (c, curve) in self.curves.iter().enumerate() {
            if curve.joints.len() < 2 {
                return Err(NetworkError::TooFewJoints {
                    curve: c,
                    count: curve.joints.len(),
                });
            }
            if curve.interior_control_points.len() != curve.num_segments() {
                return Err(NetworkError::ControlPointCount {
                    curve: c,
                    given: curve.interior_control_points.len(),
                    segments: curve.num_segments(),
                });
            }
            for (k, &j) in curve.joints.iter().enumerate() {
                if j >= self.num_joints {
                    return Err(NetworkError::JointOutOfRange {
                        curve: c,
                        joint: j,
                        num_joints: self.num_joints,
                    });
                }
                if k > 0 && curve.joints[k - 1] == j {
                    return Err(NetworkError::RepeatedJoint { curve: c, joint: j });
                }
                // Incident segments: two where the curve passes, one where it ends.
                let incident = if k == 0 || k + 1 == curve.joints.len() {
                    1
                } else {
                    2
                };
                per_family[j][curve.family.index()] += incident;
            }
        }
        for (j, counts) in per_family.iter().enumerate() {
            if counts[0] == 0 && counts[1] == 0 {
                return Err(NetworkError::IsolatedJoint { joint: j });
            }
            for (f, &count) in counts.iter().enumerate() {
                if count > 2 {
                    return Err(NetworkError::FamilyClash {
                        joint: j,
                        family: Family::from_index(f).unwrap_or(Family::A),
                        count,
                    });
                }
            }
            if counts[0] == 0 || counts[1] == 0 {
                return Err(NetworkError::NotACrossing { joint: j });
            }
        }
        Ok(())
    }

    /// Rod index of every segment (global segment order). A rod is a maximal chain of segments
    /// of one family continuing through joints; two curves of one family ending at the same joint
    /// form one rod there. Rods are numbered in the order of their first segment.
    pub fn rod_of_segment(&self) -> Vec<usize> {
        let segs = self.segments();
        // The first segment of each family seen at each joint; a second one joins its rod.
        let mut first_at = vec![[usize::MAX; 2]; self.num_joints];
        let mut links = Vec::new();
        for (s, seg) in segs.iter().enumerate() {
            let f = self.curves[seg.curve].family.index();
            for j in [seg.start_joint, seg.end_joint] {
                match first_at[j][f] {
                    usize::MAX => first_at[j][f] = s,
                    other => links.push((other, s)),
                }
            }
        }
        label_components(segs.len(), links)
    }

    /// Number of rods (#R of the paper's Table 1).
    pub fn num_rods(&self) -> usize {
        self.rod_of_segment()
            .iter()
            .copied()
            .max()
            .map_or(0, |m| m + 1)
    }

    pub fn num_segments(&self) -> usize {
        self.curves.iter().map(NetworkCurve::num_segments).sum()
    }

    /// Number of perpendicular-offset design variables (`M` of docs/design/MATH.md §1.2).
    pub fn num_offsets(&self) -> usize {
        self.curves
            .iter()
            .flat_map(|c| c.interior_control_points.iter())
            .sum()
    }

    /// `n_q = 2·nJ + M`.
    pub fn num_design_vars(&self) -> usize {
        2 * self.num_joints + self.num_offsets()
    }

    /// All segments in the global segment order.
    pub fn segments(&self) -> Vec<SegmentRef> {
        let mut out = Vec::with_capacity(self.num_segments());
        let mut offset = 0;
        for (c, curve) in self.curves.iter().enumerate() {
            for k in 0..curve.num_segments() {
                let n = curve.interior_control_points[k];
                out.push(SegmentRef {
                    curve: c,
                    local: k,
                    start_joint: curve.joints[k],
                    end_joint: curve.joints[k + 1],
                    first_offset: offset,
                    num_offsets: n,
                });
                offset += n;
            }
        }
        out
    }

    /// Number of segments incident to each joint.
    pub fn joint_valence(&self) -> Vec<usize> {
        let mut valence = vec![0; self.num_joints];
        for seg in self.segments() {
            valence[seg.start_joint] += 1;
            valence[seg.end_joint] += 1;
        }
        valence
    }
}

/// A planar design: topology plus the design vector `q = [x0, y0, …, o_1, …, o_M]`.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanarDesign {
    pub network: CurveNetwork,
    pub q: Vec<f64>,
}

impl PlanarDesign {
    /// Validates the network, the length of `q`, finiteness, and non-degenerate chords.
    pub fn new(network: CurveNetwork, q: Vec<f64>) -> Result<Self, NetworkError> {
        network.validate()?;
        let expected = network.num_design_vars();
        if q.len() != expected {
            return Err(NetworkError::DesignLength {
                given: q.len(),
                expected,
            });
        }
        if let Some(index) = q.iter().position(|v| !v.is_finite()) {
            return Err(NetworkError::NonFinite { index });
        }
        let design = PlanarDesign { network, q };
        for (s, seg) in design.network.segments().iter().enumerate() {
            let a = design.joint_xy(seg.start_joint);
            let b = design.joint_xy(seg.end_joint);
            if (a[0] - b[0]).hypot(a[1] - b[1]) <= 1e-12 * (1.0 + a[0].abs().max(a[1].abs())) {
                return Err(NetworkError::DegenerateChord {
                    segment: s,
                    a: seg.start_joint,
                    b: seg.end_joint,
                });
            }
        }
        Ok(design)
    }

    pub fn joint_xy(&self, j: usize) -> [f64; 2] {
        [self.q[2 * j], self.q[2 * j + 1]]
    }

    /// The perpendicular offsets (`o` block of `q`).
    pub fn offsets(&self) -> &[f64] {
        &self.q[2 * self.network.num_joints..]
    }
}

/// Labels the connected components of the graph on `0..n` with the given edges, numbering
/// components in the order of their smallest member (union–find with path halving).
pub fn label_components(n: usize, edges: impl IntoIterator<Item = (usize, usize)>) -> Vec<usize> {
    fn find(p: &mut [usize], mut i: usize) -> usize {
        while p[i] != i {
            p[i] = p[p[i]];
            i = p[i];
        }
        i
    }
    let mut parent: Vec<usize> = (0..n).collect();
    for (a, b) in edges {
        if a < n && b < n {
            let (ra, rb) = (find(&mut parent, a), find(&mut parent, b));
            // Keep the smaller root so labels follow the smallest member.
            if ra < rb {
                parent[rb] = ra;
            } else {
                parent[ra] = rb;
            }
        }
    }
    let mut id = vec![usize::MAX; n];
    let mut next = 0;
    (0..n)
        .map(|i| {
            let r = find(&mut parent, i);
            if id[r] == usize::MAX {
                id[r] = next;
                next += 1;
            }
            id[r]
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn curve(joints: &[usize], family: Family) -> NetworkCurve {
        NetworkCurve {
            joints: joints.to_vec(),
            family,
            interior_control_points: vec![1; joints.len() - 1],
        }
    }

    #[test]
    fn one_segment_curves_meeting_at_a_joint_form_one_rod() {
        // shell02-like: two one-segment A curves meet at joint 1 and form one kinked rod; the
        // two B curves meet at joint 2.
        let net = CurveNetwork {
            num_joints: 3,
            curves: vec![
                curve(&[0, 1], Family::A),
                curve(&[1, 2], Family::A),
                curve(&[0, 2], Family::B),
                curve(&[1, 2], Family::B),
            ],
        };
        net.validate().unwrap();
        assert_eq!(net.rod_of_segment(), vec![0, 0, 1, 1]);
        assert_eq!(net.num_rods(), 2);
    }

    #[test]
    fn three_segments_of_a_family_at_a_joint_are_rejected() {
        let net = CurveNetwork {
            num_joints: 4,
            curves: vec![
                curve(&[0, 1, 2], Family::A),
                curve(&[1, 3], Family::A),
                curve(&[0, 1], Family::B),
                curve(&[2, 3], Family::B),
            ],
        };
        assert!(matches!(
            net.validate(),
            Err(NetworkError::FamilyClash {
                joint: 1,
                count: 3,
                ..
            })
        ));
    }

    #[test]
    fn components_are_labelled_by_smallest_member() {
        assert_eq!(label_components(5, [(4, 1), (3, 0)]), vec![0, 1, 2, 0, 1]);
    }
}
