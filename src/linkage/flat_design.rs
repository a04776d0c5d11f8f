//! The flat design a linkage is built from: per rod segment its joints, rod, family, rest length,
//! rest curvatures and rest polyline (docs/design/MATH.md §1.8–§1.10), plus the joint positions of
//! the flat layout. The layout stage produces it from a spline design; the reference reader
//! produces it from a stored linkage.
//!
//! [`FlatDesign::rod_chains`] recovers the curve network of §1.1 from the segments alone (every
//! rod as an ordered chain of joints with its family), which is what turns a stored linkage
//! without spline variables back into the topology of a spline design.

use std::collections::{BTreeMap, VecDeque};

use thiserror::Error;

use crate::geom::network::{Family, PlanarDesign};

/// One rod segment of a flat design, in the reference segment order.
#[derive(Clone, Debug, PartialEq)]
pub struct DesignSegment {
    pub start_joint: usize,
    pub end_joint: usize,
    /// Rod (maximal chain of continuing segments) the segment belongs to.
    pub rod: usize,
    /// Family of the segment's rod when the source states it: the curve family of a spline
    /// design, or the reference linkage's own label (a segment listed in a joint's `segments_A`
    /// is family A). `None` when unknown; [`FlatDesign::segment_families`] then derives it.
    pub family: Option<Family>,
    /// Rest length between the two joint centres (docs/design/MATH.md §1.9).
    pub rest_length: f64,
    /// Rest curvature κ̄1 at the segment's interior vertices 1..S−1 (docs/design/MATH.md §1.8).
    pub rest_kappa: Vec<f64>,
    /// The rest polyline (S + 1 points, z = 0).
    pub rest_polyline: Vec<[f64; 3]>,
}

/// Everything later stages need from the layout.
#[derive(Clone, Debug, PartialEq)]
pub struct FlatDesign {
    pub num_joints: usize,
    pub num_rods: usize,
    /// Joint positions of the flat layout.
    pub joint_positions: Vec<[f64; 3]>,
    pub segments: Vec<DesignSegment>,
    /// The spline design it came from, when there is one (`None` for imported linkages).
    pub design: Option<PlanarDesign>,
    pub subdivision: usize,
    pub mult: Option<usize>,
}

/// One rod of a flat design as an ordered curve (a curve of the network of docs/design/MATH.md
/// §1.1).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RodChain {
    /// Rod index (`DesignSegment::rod`).
    pub rod: usize,
    pub family: Family,
    /// Joints from one end of the rod to the other. A closed rod starts and ends at the same
    /// joint (the start joint of its lowest-numbered segment).
    pub joints: Vec<usize>,
    /// For every link `joints[k] → joints[k+1]`: the stored segment and whether the chain runs
    /// against the segment's stored direction (`true` = reversed: its rest curvatures read
    /// backwards with flipped sign, docs/design/MATH.md §1.8).
    pub segments: Vec<(usize, bool)>,
}

impl RodChain {
    /// Whether the rod is a closed loop.
    pub fn is_closed(&self) -> bool {
        self.joints.len() > 1 && self.joints.first() == self.joints.last()
    }
}

/// Why the rods of a flat design do not form chains of joints.
#[derive(Debug, Error, Clone, PartialEq, Eq)]
pub enum FlatDesignError {
    #[error("the flat design has no segments")]
    NoSegments,
    #[error("segment {segment} has a free end; a curve must start and end at joints")]
    FreeEnd { segment: usize },
    #[error("segment {segment} names joint {joint}, but there are only {num_joints} joints")]
    JointOutOfRange {
        segment: usize,
        joint: usize,
        num_joints: usize,
    },
    #[error("segment {segment} names rod {rod}, but there are only {num_rods} rods")]
    RodOutOfRange {
        segment: usize,
        rod: usize,
        num_rods: usize,
    },
    #[error("rod {rod} has no segments")]
    EmptyRod { rod: usize },
    #[error("segment {segment} is labelled {label:?}, but another segment of rod {rod} is labelled {other:?}")]
    FamilyConflict {
        rod: usize,
        segment: usize,
        label: Family,
        other: Family,
    },
    #[error("rods {a} and {b} meet at joint {joint} but the families cannot be told apart (the rods do not alternate between A and B)")]
    FamilyColouring { joint: usize, a: usize, b: usize },
    #[error("rod {rod} has {count} segments at joint {joint}; a rod passes a joint at most once")]
    Branch {
        rod: usize,
        joint: usize,
        count: usize,
    },
    #[error("the segments of rod {rod} do not form one chain")]
    Disconnected { rod: usize },
}

impl FlatDesign {
    /// Number of design variables n_q (None when the layout has no spline design).
    pub fn n_q(&self) -> Option<usize> {
        self.design.as_ref().map(|d| d.q.len())
    }

    /// The family of every segment. Stated labels (`DesignSegment::family`) win; they must agree
    /// within a rod. Rods without a label get one by alternation: two different rods meeting at
    /// a joint belong to different families (one rod per family passes a joint, MATH.md §0,
    /// §1.1), propagated from the labelled rods, and a connected group without any label starts
    /// with A at its lowest-numbered rod (so that an unlabelled reference model gets its own
    /// labels back: the A rod at every joint is the family-0 curve, MATH.md §0). Stated labels
    /// are not checked against each other across rods; the network validation does that.
    pub fn segment_families(&self) -> Result<Vec<Family>, FlatDesignError> {
        if self.segments.is_empty() {
            return Err(FlatDesignError::NoSegments);
        }
        let nr = self.num_rods;
        let mut label: Vec<Option<Family>> = vec![None; nr];
        let mut labelled_by = vec![usize::MAX; nr];
        for (s, seg) in self.segments.iter().enumerate() {
            if seg.rod >= nr {
                return Err(FlatDesignError::RodOutOfRange {
                    segment: s,
                    rod: seg.rod,
                    num_rods: nr,
                });
            }
            let Some(f) = seg.family else { continue };
            match label[seg.rod] {
                None => {
                    label[seg.rod] = Some(f);
                    labelled_by[seg.rod] = s;
                }
                Some(other) if other != f => {
                    return Err(FlatDesignError::FamilyConflict {
                        rod: seg.rod,
                        segment: s,
                        label: f,
                        other,
                    })
                }
                Some(_) => {}
            }
        }
        if label.iter().any(Option::is_none) {
            // Rod adjacency through shared joints (both endpoints count, free ends skipped).
            let mut at_joint: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
            for seg in &self.segments {
                for j in [seg.start_joint, seg.end_joint] {
                    if j != usize::MAX {
                        let rods = at_joint.entry(j).or_default();
                        if !rods.contains(&seg.rod) {
                            rods.push(seg.rod);
                        }
                    }
                }
            }
            let mut neighbours: Vec<Vec<(usize, usize)>> = vec![Vec::new(); nr];
            for (&j, rods) in &at_joint {
                for (i, &a) in rods.iter().enumerate() {
                    for &b in &rods[i + 1..] {
                        neighbours[a].push((b, j));
                        neighbours[b].push((a, j));
                    }
                }
            }
            let stated: Vec<bool> = label.iter().map(Option::is_some).collect();
            let other = |f: Family| match f {
                Family::A => Family::B,
                Family::B => Family::A,
            };
            // Seeds: the labelled rods first (in rod order), then each unreached group.
            let mut queue: VecDeque<usize> = (0..nr).filter(|&r| stated[r]).collect();
            let mut next_seed = 0;
            loop {
                while let Some(r) = queue.pop_front() {
                    let f = label[r].unwrap_or(Family::A);
                    for &(n, j) in &neighbours[r] {
                        match label[n] {
                            None => {
                                label[n] = Some(other(f));
                                queue.push_back(n);
                            }
                            Some(g) if g == f && !(stated[n] && stated[r]) => {
                                return Err(FlatDesignError::FamilyColouring {
                                    joint: j,
                                    a: r,
                                    b: n,
                                })
                            }
                            Some(_) => {}
                        }
                    }
                }
                while next_seed < nr && label[next_seed].is_some() {
                    next_seed += 1;
                }
                if next_seed == nr {
                    break;
                }
                label[next_seed] = Some(Family::A);
                queue.push_back(next_seed);
            }
        }
        Ok(self
            .segments
            .iter()
            .map(|seg| label[seg.rod].unwrap_or(Family::A))
            .collect())
    }

    /// Every rod as an ordered chain of joints, in rod order (docs/design/MATH.md §1.1: every
    /// curve starts and ends at a joint).
    ///
    /// The segments of a rod are linked through the joints they share. An open rod is walked
    /// from one end to the other, a closed rod from the start joint of its lowest-numbered
    /// segment along that segment. The direction is then chosen so that most segments keep
    /// their stored direction (fewest reversals, which keeps the stored κ̄ signs); on a tie an
    /// open rod starts at its lower-numbered end joint and a closed rod keeps the direction of
    /// its lowest-numbered segment. Both choices only depend on the data, so the result is
    /// deterministic.
    pub fn rod_chains(&self) -> Result<Vec<RodChain>, FlatDesignError> {
        let families = self.segment_families()?;
        let mut by_rod: Vec<Vec<usize>> = vec![Vec::new(); self.num_rods];
        for (s, seg) in self.segments.iter().enumerate() {
            for j in [seg.start_joint, seg.end_joint] {
                if j == usize::MAX {
                    return Err(FlatDesignError::FreeEnd { segment: s });
                }
                if j >= self.num_joints {
                    return Err(FlatDesignError::JointOutOfRange {
                        segment: s,
                        joint: j,
                        num_joints: self.num_joints,
                    });
                }
            }
            by_rod[seg.rod].push(s);
        }
        if let Some(rod) = by_rod.iter().position(Vec::is_empty) {
            return Err(FlatDesignError::EmptyRod { rod });
        }
        let mut chains = Vec::with_capacity(self.num_rods);
        for (rod, segs) in by_rod.iter().enumerate() {
            // Joint → incident segments of this rod (a segment from a joint to itself counts
            // twice there, like a closed rod of one segment).
            let mut incident: BTreeMap<usize, Vec<usize>> = BTreeMap::new();
            for &s in segs {
                let seg = &self.segments[s];
                incident.entry(seg.start_joint).or_default().push(s);
                incident.entry(seg.end_joint).or_default().push(s);
            }
            if let Some((&joint, list)) = incident.iter().find(|(_, l)| l.len() > 2) {
                return Err(FlatDesignError::Branch {
                    rod,
                    joint,
                    count: list.len(),
                });
            }
            let ends: Vec<usize> = incident
                .iter()
                .filter(|(_, l)| l.len() == 1)
                .map(|(&j, _)| j)
                .collect();
            let (start, first) = match ends.as_slice() {
                // The map is ordered, so ends[0] is the lower-numbered end.
                [a, _] => (*a, incident[a][0]),
                [] => {
                    let s = segs[0];
                    (self.segments[s].start_joint, s)
                }
                _ => return Err(FlatDesignError::Disconnected { rod }),
            };
            let mut used = vec![false; self.segments.len()];
            let mut joints = vec![start];
            let mut links = Vec::with_capacity(segs.len());
            let mut at = start;
            let mut next = Some(first);
            while let Some(s) = next {
                used[s] = true;
                let seg = &self.segments[s];
                let reversed = seg.start_joint != at;
                at = if reversed {
                    seg.start_joint
                } else {
                    seg.end_joint
                };
                joints.push(at);
                links.push((s, reversed));
                next = incident[&at].iter().copied().find(|&t| !used[t]);
            }
            if links.len() != segs.len() {
                return Err(FlatDesignError::Disconnected { rod });
            }
            let reversals = links.iter().filter(|l| l.1).count();
            if 2 * reversals > links.len() {
                joints.reverse();
                links.reverse();
                for l in &mut links {
                    l.1 = !l.1;
                }
            }
            chains.push(RodChain {
                rod,
                family: families[segs[0]],
                joints,
                segments: links,
            });
        }
        Ok(chains)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A segment between two joints with the given rod and label (rest data irrelevant here).
    fn seg(a: usize, b: usize, rod: usize, family: Option<Family>) -> DesignSegment {
        DesignSegment {
            start_joint: a,
            end_joint: b,
            rod,
            family,
            rest_length: 1.0,
            rest_kappa: vec![0.0; 2],
            rest_polyline: vec![[0.0; 3]; 4],
        }
    }

    fn flat(num_joints: usize, num_rods: usize, segments: Vec<DesignSegment>) -> FlatDesign {
        FlatDesign {
            num_joints,
            num_rods,
            joint_positions: vec![[0.0; 3]; num_joints],
            segments,
            design: None,
            subdivision: 3,
            mult: None,
        }
    }

    /// A 2 × 2 grid of joints 0 1 / 2 3: rods 0 (0–1) and 1 (2–3) of family A, rods 2 (0–2)
    /// and 3 (1–3) of family B.
    fn square(labels: bool) -> FlatDesign {
        let l = |f| if labels { Some(f) } else { None };
        flat(
            4,
            4,
            vec![
                seg(0, 1, 0, l(Family::A)),
                seg(2, 3, 1, l(Family::A)),
                seg(0, 2, 2, l(Family::B)),
                seg(1, 3, 3, l(Family::B)),
            ],
        )
    }

    #[test]
    fn chains_follow_the_majority_direction_and_mark_reversed_segments() {
        // A three-segment rod 0–1–2–3 with its middle segment stored backwards.
        let d = flat(
            4,
            1,
            vec![
                seg(0, 1, 0, Some(Family::A)),
                seg(2, 1, 0, Some(Family::A)),
                seg(2, 3, 0, Some(Family::A)),
            ],
        );
        let c = d.rod_chains().unwrap();
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].joints, vec![0, 1, 2, 3]);
        assert_eq!(c[0].segments, vec![(0, false), (1, true), (2, false)]);
        assert!(!c[0].is_closed());
        // Stored mostly backwards: the chain runs 3 → 0 so that two of three keep their direction.
        let d = flat(
            4,
            1,
            vec![seg(1, 0, 0, None), seg(1, 2, 0, None), seg(3, 2, 0, None)],
        );
        let c = d.rod_chains().unwrap();
        assert_eq!(c[0].joints, vec![3, 2, 1, 0]);
        assert_eq!(c[0].segments, vec![(2, false), (1, true), (0, false)]);
        assert_eq!(c[0].family, Family::A);
    }

    #[test]
    fn closed_rod_starts_at_its_lowest_segment() {
        // Triangle 4 → 2 → 7 → 4 listed out of order, one segment stored backwards.
        let d = flat(
            8,
            1,
            vec![seg(2, 7, 0, None), seg(4, 2, 0, None), seg(4, 7, 0, None)],
        );
        let c = d.rod_chains().unwrap();
        assert_eq!(c[0].joints, vec![2, 7, 4, 2]);
        assert_eq!(c[0].segments, vec![(0, false), (2, true), (1, false)]);
        assert!(c[0].is_closed());
    }

    #[test]
    fn families_are_derived_by_alternation_when_unlabelled() {
        let fam = square(false).segment_families().unwrap();
        assert_eq!(fam, vec![Family::A, Family::A, Family::B, Family::B]);
        // A stated label propagates: rod 3 labelled A makes rods 0, 1 B.
        let mut d = square(false);
        d.segments[3].family = Some(Family::A);
        let fam = d.segment_families().unwrap();
        assert_eq!(fam, vec![Family::B, Family::B, Family::A, Family::A]);
        assert_eq!(
            square(true).segment_families().unwrap(),
            square(false).segment_families().unwrap()
        );
    }

    #[test]
    fn broken_rod_structures_are_reported() {
        let mut d = square(true);
        d.segments[1].end_joint = usize::MAX;
        assert_eq!(d.rod_chains(), Err(FlatDesignError::FreeEnd { segment: 1 }));

        // Segment 1 moved to rod 0: rod 1 is left without segments ...
        let mut d = square(true);
        d.segments[1].rod = 0;
        assert_eq!(d.rod_chains(), Err(FlatDesignError::EmptyRod { rod: 1 }));
        // ... and once rod 1 has a segment again, rod 0 consists of two separate pieces.
        d.segments.push(seg(0, 3, 1, Some(Family::A)));
        assert_eq!(
            d.rod_chains(),
            Err(FlatDesignError::Disconnected { rod: 0 })
        );

        let d = flat(
            4,
            1,
            vec![seg(0, 1, 0, None), seg(1, 2, 0, None), seg(1, 3, 0, None)],
        );
        assert_eq!(
            d.rod_chains(),
            Err(FlatDesignError::Branch {
                rod: 0,
                joint: 1,
                count: 3
            })
        );

        let mut d = square(true);
        d.segments[0].family = Some(Family::B);
        d.segments.push(seg(1, 4, 0, Some(Family::A)));
        d.num_joints = 5;
        assert!(matches!(
            d.segment_families(),
            Err(FlatDesignError::FamilyConflict { rod: 0, .. })
        ));

        // Three rods pairwise meeting (a triangle of rods) cannot alternate.
        let d = flat(
            3,
            3,
            vec![seg(0, 1, 0, None), seg(1, 2, 1, None), seg(2, 0, 2, None)],
        );
        assert!(matches!(
            d.segment_families(),
            Err(FlatDesignError::FamilyColouring { .. })
        ));
    }
}
