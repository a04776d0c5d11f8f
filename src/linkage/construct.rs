//! Building blocks of the construction of a linkage from a planar network (docs/design/MATH.md
//! §4.7, §1.11): the joint frames from the two rod directions at every joint (with the majority
//! rule for the normal), and the frozen linear map from segment rest lengths to edge rest lengths
//! with its per-joint controllers.

use nalgebra::{Vector2, Vector3};

use super::flat_design::{DesignSegment, FlatDesign};
use super::joint::JointState;
use super::model::{Linkage, LinkageError, SectionData, Segment};
use super::terminal::SegmentEnd;
use crate::rod::der::{ElasticRod, RodMaterial, Stiffness};

type V3 = Vector3<f64>;

/// Joint frame data derived from the rod directions (§4.7 rules 3–6).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct JointFrame {
    /// Opening angle α ∈ [0, π).
    pub alpha: f64,
    /// `sign_B = ±1`.
    pub sign_b: f64,
    /// Bisector `t_s = unit(t_A + sign_B t_B)`.
    pub source_t: V3,
    /// Normal `n = ±ẑ`.
    pub normal: V3,
    /// `σ` of every incident segment, so that `σ n = +ẑ`.
    pub sigma: f64,
}

/// α and sign_B for directions `t_a`, `t_b` (in the plane ⟂ n) and normal `n` (rule 3).
fn angle_rule(t_a: &V3, t_b: &V3, n: &V3) -> (f64, f64) {
    let two_pi = 2.0 * std::f64::consts::PI;
    let mut phi = t_a.cross(t_b).dot(n).atan2(t_a.dot(t_b));
    if phi < 0.0 {
        phi += two_pi;
    }
    if phi < std::f64::consts::PI {
        (phi, 1.0)
    } else {
        (phi - std::f64::consts::PI, -1.0)
    }
}

/// Joint frames of a flat layout from the unit rod directions `(t_A, t_B)` at every joint
/// (oriented from X0 into X1, §4.1): rule 3 with `n = +ẑ`, then the majority rule 4 (if fewer
/// than half of the joints have α < π/2, all normals become −ẑ), bisector rule 5 and σ of rule 6.
pub fn flat_joint_frames(directions: &[(V3, V3)]) -> Vec<JointFrame> {
    let z = V3::z();
    let acute = directions
        .iter()
        .filter(|(a, b)| angle_rule(a, b, &z).0 < std::f64::consts::FRAC_PI_2)
        .count();
    // "Fewer than half": 2·acute < n.
    let n = if 2 * acute < directions.len() { -z } else { z };
    let sigma = if n == z { 1.0 } else { -1.0 };
    directions
        .iter()
        .map(|(a, b)| {
            let (alpha, sign_b) = angle_rule(a, b, &n);
            let t = a + b * sign_b;
            JointFrame {
                alpha,
                sign_b,
                source_t: t / t.norm(),
                normal: n,
                sigma,
            }
        })
        .collect()
}

/// The frozen linear map `L ↦ ē` of §1.11 (pitfall 5: built once, then only applied).
///
/// Joint-edge rest length `ē_{j,X} = L_{c(j,X)}/(S_c − 1)` with the controller `c(j,X)` = the
/// incident segment of rod X at joint j with the smallest construction-time length (ties → the
/// lower segment index); every other edge of segment s gets
/// `(L_s − ½ Σ_{jointed ends} ē_end)/((S − 1) − ½·#jointed ends)`.
#[derive(Clone, Debug, PartialEq)]
pub struct RestLengthMap {
    /// Per segment and edge: the `(segment, coefficient)` terms of its rest length.
    rows: Vec<Vec<Vec<(usize, f64)>>>,
    /// Controllers `c(j, X)` per joint (`[A, B]`; `None` if the joint has no such rod).
    controllers: Vec<[Option<usize>; 2]>,
}

impl RestLengthMap {
    /// `ends[s]` = the segment's start/end incidence, `num_edges[s]` its edge count `S`,
    /// `lengths0` the construction-time segment lengths (choose the controllers).
    /// Returns `None` for inconsistent sizes or segments with fewer than 3 edges.
    pub fn new(
        ends: &[[Option<SegmentEnd>; 2]],
        num_edges: &[usize],
        num_joints: usize,
        lengths0: &[f64],
    ) -> Option<Self> {
        let ns = ends.len();
        if num_edges.len() != ns || lengths0.len() != ns || num_edges.iter().any(|&e| e < 3) {
            return None;
        }
        let mut controllers: Vec<[Option<usize>; 2]> = vec![[None, None]; num_joints];
        for (s, se) in ends.iter().enumerate() {
            for e in se.iter().flatten() {
                let slot = controllers.get_mut(e.joint)?;
                let c = &mut slot[usize::from(e.rod_b)];
                // Segments are visited in index order, so a strict `<` keeps the lower index on
                // ties.
                match *c {
                    Some(cur) if lengths0[cur] <= lengths0[s] => {}
                    _ => *c = Some(s),
                }
            }
        }
        let joint_edge = |e: &SegmentEnd| -> Option<(usize, f64)> {
            let c = controllers[e.joint][usize::from(e.rod_b)]?;
            Some((c, 1.0 / (num_edges[c] as f64 - 1.0)))
        };
        let mut rows = Vec::with_capacity(ns);
        for (s, se) in ends.iter().enumerate() {
            let ne = num_edges[s];
            let jointed: Vec<(usize, f64)> = se
                .iter()
                .flatten()
                .map(joint_edge)
                .collect::<Option<Vec<_>>>()?;
            let denom = (ne as f64 - 1.0) - 0.5 * jointed.len() as f64;
            let mut free: Vec<(usize, f64)> = vec![(s, 1.0 / denom)];
            for &(c, w) in &jointed {
                free.push((c, -0.5 * w / denom));
            }
            // Merge terms of the same segment (a segment may control its own ends).
            free.sort_by_key(|t| t.0);
            let mut merged: Vec<(usize, f64)> = Vec::new();
            for (c, w) in free {
                match merged.last_mut() {
                    Some(last) if last.0 == c => last.1 += w,
                    _ => merged.push((c, w)),
                }
            }
            let mut seg_rows = vec![merged; ne];
            if let Some(e) = &se[0] {
                seg_rows[0] = vec![joint_edge(e)?];
            }
            if let Some(e) = &se[1] {
                seg_rows[ne - 1] = vec![joint_edge(e)?];
            }
            rows.push(seg_rows);
        }
        Some(RestLengthMap { rows, controllers })
    }

    /// Controllers `[A, B]` of every joint.
    pub fn controllers(&self) -> &[[Option<usize>; 2]] {
        &self.controllers
    }

    /// Coefficient terms of the rest length of edge `e` of segment `s`.
    pub fn terms(&self, s: usize, e: usize) -> &[(usize, f64)] {
        &self.rows[s][e]
    }

    /// Edge rest lengths of every segment for segment lengths `lengths`.
    pub fn apply(&self, lengths: &[f64]) -> Vec<Vec<f64>> {
        self.rows
            .iter()
            .map(|seg| {
                seg.iter()
                    .map(|terms| terms.iter().map(|&(c, w)| w * lengths[c]).sum())
                    .collect()
            })
            .collect()
    }
}

/// Builds a new linkage from a flat design (docs/design/MATH.md §4.7, §1.11, §1.12 "our choice"
/// seed):
///
/// * rods A/B from `rod_is_b` (family 1 = B) per rod of the design; at every joint the rod
///   direction runs from X0 into X1, where for A X0 is the segment ending at the joint (or, if
///   both start there, the lower index) and for a continuing B rod the order is chosen so that
///   the angle about +ẑ from t_A to t_B is below π (this reproduces the reference labels at
///   valence-4 joints; valence-3 kinked joints of shell02 may be labelled differently, which
///   changes signs of DOFs but not the energy);
/// * joint frames by [`flat_joint_frames`] from the rest polylines' joint-edge directions, joint
///   positions from the design, `len_X` = the joint-edge rest length;
/// * rest lengths through the frozen [`RestLengthMap`] (controllers from the design's segment
///   lengths), rest curvatures `(κ̄1, 0)`, densities 0.5 on joint edges shared by the two
///   segments of a continuing rod, homogeneous `material`;
/// * deformed state = the rest polylines lifted by the rod's layer offset (±h/2 along n) with
///   the terminal edges regenerated from the joints. All angles are 0: for a planar layout with `σn = +ẑ` this is exactly the
///   twist-minimising choice of rule 7 (terminal angles are 0 and reference twists vanish).
///   Finally all source frames are updated.
///
/// Returns the linkage and its rest-length map.
pub fn linkage_from_flat_design(
    design: &FlatDesign,
    rod_is_b: &[bool],
    material: RodMaterial,
    section: SectionData,
) -> Result<(Linkage, RestLengthMap), LinkageError> {
    let nj = design.num_joints;
    if design.joint_positions.len() != nj {
        return Err(invalid(
            "joint position count differs from num_joints".into(),
        ));
    }
    let incident = incident_segments(design, rod_is_b)?;
    let (directions, labelled) = label_joint_ends(design, &incident)?;
    let frames = flat_joint_frames(&directions);
    let ends = segment_ends(&labelled, &frames, section.height, design.segments.len());
    let num_edges: Vec<usize> = design
        .segments
        .iter()
        .map(|s| s.rest_polyline.len().saturating_sub(1))
        .collect();
    let lengths: Vec<f64> = design.segments.iter().map(|s| s.rest_length).collect();
    let map = RestLengthMap::new(&ends, &num_edges, nj, &lengths)
        .ok_or_else(|| invalid("inconsistent segment data for the rest-length map".into()))?;
    let edge_rest = map.apply(&lengths);
    let inputs = SegmentInputs {
        material,
        incident: &incident,
        ends: &ends,
        frames: &frames,
        edge_rest: &edge_rest,
        lengths: &lengths,
    };
    let segments = design
        .segments
        .iter()
        .enumerate()
        .map(|(s, seg)| build_segment(s, seg, &inputs))
        .collect::<Result<Vec<_>, _>>()?;
    let joints = joint_states(design, &frames, &map, &lengths, &num_edges);
    // `initial_min_rest_length` of the reference = the shortest edge of the rest polylines
    // (verified on dome02 and shell02), not of the mapped rest lengths.
    let min_rest = design
        .segments
        .iter()
        .flat_map(|seg| seg.rest_polyline.windows(2))
        .map(|w| (to_v(&w[1]) - to_v(&w[0])).norm())
        .fold(f64::INFINITY, f64::min);
    let mut linkage = Linkage::assemble(joints, segments, section, min_rest)?;
    linkage.begin_iteration()?;
    Ok((linkage, map))
}

/// Incident segments of every joint, per family: `(segment, is_start)`.
type Incident = Vec<[Vec<(usize, bool)>; 2]>;

/// The segment ends labelled at one joint, per family: `(segment, k, is_start)` with `k = 0`
/// for X0 and 1 for X1.
type JointLabels = [Vec<(usize, usize, bool)>; 2];

/// The rod directions `(t_A, t_B)` at one joint, from X0 into X1.
type JointDirections = (V3, V3);

fn invalid(m: String) -> LinkageError {
    LinkageError::Invalid(m)
}

fn to_v(a: &[f64; 3]) -> V3 {
    V3::new(a[0], a[1], a[2])
}

/// Incident segments per joint and family (family 1 = B from `rod_is_b`).
fn incident_segments(design: &FlatDesign, rod_is_b: &[bool]) -> Result<Incident, LinkageError> {
    let nj = design.num_joints;
    let family = |s: usize| -> Result<bool, LinkageError> {
        rod_is_b
            .get(design.segments[s].rod)
            .copied()
            .ok_or_else(|| invalid(format!("segment {s}: rod without a family")))
    };
    let mut incident: Incident = vec![[Vec::new(), Vec::new()]; nj];
    for (s, seg) in design.segments.iter().enumerate() {
        let x = usize::from(family(s)?);
        for (j, is_start) in [(seg.start_joint, true), (seg.end_joint, false)] {
            if j == usize::MAX {
                continue;
            }
            let inc = incident
                .get_mut(j)
                .ok_or_else(|| invalid(format!("segment {s} names joint {j} of {nj}")))?;
            inc[x].push((s, is_start));
        }
    }
    Ok(incident)
}

/// Labels the segment ends X0/X1 at every joint and returns, per joint, the rod directions
/// `(t_A, t_B)` from the joint edges (oriented from X0 into X1) and the labels.
fn label_joint_ends(
    design: &FlatDesign,
    incident: &Incident,
) -> Result<(Vec<JointDirections>, Vec<JointLabels>), LinkageError> {
    let nj = incident.len();
    let mut directions = Vec::with_capacity(nj);
    let mut labelled: Vec<JointLabels> = Vec::with_capacity(nj);
    for (j, inc) in incident.iter().enumerate() {
        let mut dir = [V3::zeros(); 2];
        let mut lab: JointLabels = [Vec::new(), Vec::new()];
        for x in 0..2 {
            let mut segs = inc[x].clone();
            if segs.is_empty() || segs.len() > 2 {
                return Err(invalid(format!(
                    "joint {j}: {} segments of rod {} (need 1 or 2)",
                    segs.len(),
                    if x == 0 { "A" } else { "B" }
                )));
            }
            // X0 = a segment ending here if there is one, else the lower index.
            segs.sort_by_key(|&(s, is_start)| (is_start, s));
            for (k, &(s, is_start)) in segs.iter().enumerate() {
                let sign = if is_start == (k == 1) { 1.0 } else { -1.0 };
                let pts = &design.segments[s].rest_polyline;
                let n = pts.len();
                if n < 4 {
                    return Err(invalid(format!(
                        "segment {s}: needs at least 4 rest points"
                    )));
                }
                let e = if is_start {
                    to_v(&pts[1]) - to_v(&pts[0])
                } else {
                    to_v(&pts[n - 1]) - to_v(&pts[n - 2])
                };
                dir[x] += e.normalize() * sign;
                lab[x].push((s, k, is_start));
            }
            dir[x] = dir[x].normalize();
        }
        // A continuing B rod is oriented so that the angle about +ẑ from t_A to t_B is below π
        // (sign_B = +1 before the majority rule), which reproduces the reference labels; a rod
        // end has no choice.
        if lab[1].len() == 2 && angle_rule(&dir[0], &dir[1], &V3::z()).1 < 0.0 {
            lab[1].reverse();
            for (k, l) in lab[1].iter_mut().enumerate() {
                l.1 = k;
            }
            dir[1] = -dir[1];
        }
        directions.push((dir[0], dir[1]));
        labelled.push(lab);
    }
    Ok((directions, labelled))
}

/// The ends `[start, end]` of every segment from the joint labels: joint, family, sign, layer
/// offset (`±h/2`, A above) and σ of the joint's frame.
fn segment_ends(
    labelled: &[JointLabels],
    frames: &[JointFrame],
    height: f64,
    ns: usize,
) -> Vec<[Option<SegmentEnd>; 2]> {
    let mut ends: Vec<[Option<SegmentEnd>; 2]> = vec![[None, None]; ns];
    for (j, lab) in labelled.iter().enumerate() {
        for (x, segs) in lab.iter().enumerate() {
            for &(s, k, is_start) in segs {
                ends[s][usize::from(!is_start)] = Some(SegmentEnd {
                    joint: j,
                    rod_b: x == 1,
                    sign: if is_start == (k == 1) { 1.0 } else { -1.0 },
                    offset: if x == 0 { 0.5 } else { -0.5 } * height,
                    sigma: frames[j].sigma,
                });
            }
        }
    }
    ends
}

/// What every segment's rod is built from, beyond its own design data.
struct SegmentInputs<'a> {
    material: RodMaterial,
    incident: &'a Incident,
    ends: &'a [[Option<SegmentEnd>; 2]],
    frames: &'a [JointFrame],
    /// Mapped edge rest lengths per segment.
    edge_rest: &'a [Vec<f64>],
    lengths: &'a [f64],
}

/// The rod of segment `s`: rest polyline, mapped rest lengths, rest curvatures `(κ̄1, 0)`,
/// densities 0.5 on joint edges shared with the continuing segment, and the seed state.
fn build_segment(
    s: usize,
    seg: &DesignSegment,
    inputs: &SegmentInputs,
) -> Result<Segment, LinkageError> {
    let rest: Vec<V3> = seg.rest_polyline.iter().map(to_v).collect();
    let rod_err = |source| LinkageError::Rod { segment: s, source };
    let mut rod =
        ElasticRod::new(&rest, Stiffness::Homogeneous(inputs.material)).map_err(rod_err)?;
    rod.set_rest_lengths(&inputs.edge_rest[s])
        .map_err(rod_err)?;
    let nv = rest.len();
    if seg.rest_kappa.len() + 2 != nv {
        return Err(invalid(format!(
            "segment {s}: rest_kappa needs {} values",
            nv - 2
        )));
    }
    let mut kappa = vec![Vector2::zeros(); nv];
    for (i, k) in seg.rest_kappa.iter().enumerate() {
        kappa[i + 1] = Vector2::new(*k, 0.0);
    }
    rod.set_rest_kappas(&kappa).map_err(rod_err)?;
    let mut density = vec![1.0; nv - 1];
    for (k, end) in inputs.ends[s].iter().enumerate() {
        if let Some(e) = end {
            if inputs.incident[e.joint][usize::from(e.rod_b)].len() == 2 {
                density[if k == 0 { 0 } else { nv - 2 }] = 0.5;
            }
        }
    }
    rod.set_densities(&density).map_err(rod_err)?;
    // Seed: the rest polyline lifted to the rod's layer (±h/2 along the common normal), so
    // that it meets the terminal edges placed by the joints without a vertical kink.
    if let Some(e) = inputs.ends[s].iter().flatten().next() {
        let lift = inputs.frames[e.joint].normal * e.offset;
        let lifted: Vec<V3> = rest.iter().map(|p| p + lift).collect();
        rod.set_state(&lifted, &vec![0.0; nv - 1])
            .map_err(rod_err)?;
    }
    Ok(Segment {
        rod,
        ends: inputs.ends[s],
        rest_length: inputs.lengths[s],
    })
}

/// The joint states: positions from the design, the frames' angle, source frame and sign_B,
/// and `len_X` = the joint-edge rest length of the controlling segment (0 without one).
fn joint_states(
    design: &FlatDesign,
    frames: &[JointFrame],
    map: &RestLengthMap,
    lengths: &[f64],
    num_edges: &[usize],
) -> Vec<JointState> {
    (0..design.num_joints)
        .map(|j| {
            let f = &frames[j];
            let joint_len = |x: usize| {
                map.controllers()[j][x]
                    .map(|c| lengths[c] / (num_edges[c] as f64 - 1.0))
                    .unwrap_or(0.0)
            };
            JointState {
                position: to_v(&design.joint_positions[j]),
                omega: V3::zeros(),
                alpha: f.alpha,
                len_a: joint_len(0),
                len_b: joint_len(1),
                source_t: f.source_t,
                source_normal: f.normal,
                sign_b: f.sign_b,
            }
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linkage::model::tests::load;

    /// The rule of §4.7 reproduces sign_B, the normal (sign), σ, t_s and α of every joint of
    /// the four stored flat states, from the joint-edge directions oriented from X0 into X1.
    #[test]
    fn joint_frame_rule_reproduces_the_flat_states() {
        for model in ["dome02", "shell02", "torus_symmetric", "flower01"] {
            let (r, l) = load(model, "flat_initial");
            let dirs: Vec<(V3, V3)> = l
                .joints()
                .iter()
                .map(|j| (j.edge_a().normalize(), j.edge_b().normalize()))
                .collect();
            let frames = flat_joint_frames(&dirs);
            let mut worst = 0.0f64;
            let mut worst_n = 0.0f64;
            let mut worst_exact = 0.0f64;
            for (i, (f, j)) in frames.iter().zip(l.joints()).enumerate() {
                assert_eq!(f.sign_b, j.sign_b, "{model} joint {i}");
                worst_n = worst_n.max((f.normal - j.source_normal).norm());
                // Same side (the flat equilibria are not exactly planar: shell02's joints tilt).
                assert!(f.normal.dot(&j.source_normal) > 0.5, "{model} joint {i}");
                worst = worst.max((f.alpha - j.alpha).abs());
                // About the stored (not exactly vertical) normal, rule 3 is exact.
                let (a_exact, sb) = angle_rule(&dirs[i].0, &dirs[i].1, &j.source_normal);
                assert_eq!(sb, j.sign_b);
                worst_exact = worst_exact.max((a_exact - j.alpha).abs());
                // Bisector: the tilt moves it by at most the normal's deviation.
                assert!((f.source_t - j.source_t).norm() < 2.0 * worst_n.max(1e-12) + 1e-12);
                // σ of the incident segments (entries of absent X1 segments are unused).
                let rj = &r.joints[i];
                for (k, seg) in [rj.segments_a, rj.segments_b].iter().flatten().enumerate() {
                    if seg.is_some() {
                        assert_eq!(rj.normal_signs[k], f.sigma, "{model} joint {i}");
                    }
                }
            }
            println!(
                "{model}: α about ±ẑ {worst:e}, about the stored n {worst_exact:e}, \
                 stored n deviates from ±ẑ by {worst_n:e}, n = {:?}",
                frames[0].normal.as_slice()
            );
            // About ±ẑ the angle differs by the tilt of the stored (not exactly planar) flat
            // equilibria; about the stored normal the rule is exact to round-off.
            assert!(worst_exact < 1e-12);
        }
    }

    /// The controller map built from the stored segment lengths reproduces the stored Mᵀ
    /// (edge order: free edges of every segment, then the (A, B) joint edges of every joint)
    /// and every rod's rest lengths (docs/design/VALIDATION.md §4: 2e-16; we allow 1e-14 relative).
    #[test]
    fn rest_length_map_reproduces_the_stored_map() {
        for model in ["dome02", "shell02"] {
            let (r, l) = load(model, "flat_initial");
            let ends: Vec<_> = l.segments().iter().map(|s| s.ends).collect();
            let ne: Vec<usize> = l.segments().iter().map(|s| s.rod.num_edges()).collect();
            let lengths = &r.per_segment_rest_length;
            let map = RestLengthMap::new(&ends, &ne, l.joints().len(), lengths).unwrap();
            // Column order of the stored Mᵀ.
            let mut cols: Vec<(usize, usize)> = Vec::new();
            for (s, seg) in l.segments().iter().enumerate() {
                let n = seg.rod.num_edges();
                let lo = usize::from(seg.ends[0].is_some());
                let hi = n - usize::from(seg.ends[1].is_some());
                cols.extend((lo..hi).map(|e| (s, e)));
            }
            let find = |j: usize, b: bool| -> (usize, usize) {
                for (s, seg) in l.segments().iter().enumerate() {
                    for (k, e) in seg.ends.iter().enumerate() {
                        if let Some(e) = e {
                            if e.joint == j && e.rod_b == b {
                                return (s, if k == 0 { 0 } else { seg.rod.num_edges() - 1 });
                            }
                        }
                    }
                }
                unreachable!("every joint has both rods in the reference models")
            };
            for j in 0..l.joints().len() {
                cols.push(find(j, false));
                cols.push(find(j, true));
            }
            let m = &r.segment_rest_len_to_edge_rest_len_map_transpose;
            assert_eq!(m.n, cols.len());
            let mut worst = 0.0f64;
            for (k, &(s, e)) in cols.iter().enumerate() {
                let mut ours = map.terms(s, e).to_vec();
                ours.sort_by_key(|t| t.0);
                let theirs: Vec<(usize, f64)> = (m.col_ptr[k]..m.col_ptr[k + 1])
                    .map(|p| (m.row_idx[p], m.values[p]))
                    .collect();
                assert_eq!(ours.len(), theirs.len(), "{model} edge column {k}");
                for (a, b) in ours.iter().zip(&theirs) {
                    assert_eq!(a.0, b.0, "{model} edge column {k}");
                    worst = worst.max((a.1 - b.1).abs());
                }
            }
            let edges = map.apply(lengths);
            let mut worst_len = 0.0f64;
            for (s, seg) in r.segments.iter().enumerate() {
                for (e, &want) in seg.rod.rest_lengths.iter().enumerate() {
                    worst_len = worst_len.max((edges[s][e] - want).abs() / want);
                }
            }
            println!("{model}: map coefficients {worst:e}, rest lengths {worst_len:e} relative");
            assert!(worst < 1e-15 && worst_len < 1e-14);
        }
    }

    /// A linkage built from the flat design of a stored flat state (rest polylines, segment
    /// lengths, rest curvatures; families from the stored A/B labels) has the stored rest
    /// lengths, densities, joint labels, signs and σ, and its flat equilibrium (Flat mode,
    /// gradTol 1e−9) has the stored flat energy (the stored state is that equilibrium; the
    /// energy error is quadratic in the residual position error, so 1e−8 relative is ample —
    /// measured 3e−12).
    #[test]
    fn construction_from_the_flat_design_of_dome02() {
        construct_and_compare("dome02", true);
    }

    /// shell02 (kinked one-segment curves, valence-3 joints): labels may differ at the kinked
    /// valence-3 joints, so only rest data and the flat equilibrium energy are compared.
    #[test]
    fn construction_from_the_flat_design_of_shell02() {
        construct_and_compare("shell02", false);
    }

    fn construct_and_compare(model: &str, compare_labels: bool) {
        use crate::linkage::problem::{LinkageProblem, SolveMode};
        use crate::solve::{NewtonOptions, NewtonSolver, Problem};
        let (r, stored) = load(model, "flat_initial");
        let mut design = r.to_flat_design();
        // `to_flat_design` carries the joint positions of the stored flat *equilibrium* (shell02's
        // joints moved by up to 2.1 from the layout); seed from the rest layout instead: the
        // joint sits at the midpoint of its joint edges.
        let mut acc = vec![([0.0f64; 3], 0.0f64); design.num_joints];
        for seg in &design.segments {
            let p = &seg.rest_polyline;
            let n = p.len();
            for (j, a, b) in [(seg.start_joint, 0, 1), (seg.end_joint, n - 2, n - 1)] {
                for (c, v) in acc[j].0.iter_mut().enumerate() {
                    *v += 0.5 * (p[a][c] + p[b][c]);
                }
                acc[j].1 += 1.0;
            }
        }
        for (pos, (sum, k)) in design.joint_positions.iter_mut().zip(&acc) {
            for (p, v) in pos.iter_mut().zip(sum) {
                *p = v / k;
            }
        }
        let rods = r.rod_of_segment();
        let mut rod_is_b = vec![false; design.num_rods];
        for j in &r.joints {
            for s in j.segments_b.iter().flatten() {
                rod_is_b[rods[*s]] = true;
            }
        }
        let m = &r.homogeneous_material;
        let mat = RodMaterial {
            stretch: m.stretching_stiffness,
            bend: m.bending_stiffness,
            twist: m.twisting_stiffness,
        };
        let (l, _) = linkage_from_flat_design(&design, &rod_is_b, mat, *stored.section()).unwrap();
        assert_eq!(l.num_dofs(), stored.num_dofs());
        for (s, (a, b)) in l.segments().iter().zip(stored.segments()).enumerate() {
            assert_eq!(a.rod.densities(), b.rod.densities(), "segment {s}");
            for (x, y) in a.rod.rest_lengths().iter().zip(b.rod.rest_lengths()) {
                assert!((x - y).abs() < 1e-14 * y, "segment {s}");
            }
            let key = |x: &Segment| x.ends.map(|e| e.map(|e| (e.joint, e.rod_b)));
            assert_eq!(key(a), key(b), "segment {s}");
            if !compare_labels {
                continue;
            }
            assert_eq!(
                a.ends
                    .map(|e| e.map(|e| (e.joint, e.rod_b, e.sign, e.sigma))),
                b.ends
                    .map(|e| e.map(|e| (e.joint, e.rod_b, e.sign, e.sigma))),
                "segment {s}"
            );
        }
        for (a, b) in l.joints().iter().zip(stored.joints()) {
            if !compare_labels {
                break;
            }
            assert_eq!(a.sign_b, b.sign_b);
            assert!((a.len_a - b.len_a).abs() < 1e-2 && (a.alpha - b.alpha).abs() < 1e-2);
        }
        assert!((l.initial_min_rest_length() - stored.initial_min_rest_length()).abs() < 1e-14);
        let e_seed = l.energy();
        let mut p = LinkageProblem::new(l, &[], None).unwrap();
        let fixed = p.fixed_vars(SolveMode::Flat);
        let opts = NewtonOptions {
            grad_tol: 1e-9,
            ..NewtonOptions::default()
        };
        let report = NewtonSolver::new().solve(&mut p, &fixed, &opts).unwrap();
        let e = p.energy();
        let want = r.derived.as_ref().unwrap().elastic_energy.total;
        println!(
            "{model} from flat design: seed energy {e_seed:e}, flat equilibrium {e:.16e} after {} \
             iterations ({:?}), stored {want:.16e}",
            report.iterations, report.status
        );
        assert!(report.converged());
        assert!((e - want).abs() < 1e-8 * want);
    }
}
