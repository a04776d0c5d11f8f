//! Building blocks of the construction of a linkage from a planar network (MATH.md §4.7,
//! §1.11): the joint frames from the two rod directions at every joint (with the majority rule
//! for the normal), and the frozen linear map from segment rest lengths to edge rest lengths
//! with its per-joint controllers.

use nalgebra::Vector3;

use super::terminal::SegmentEnd;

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
    /// and every rod's rest lengths (VALIDATION.md §4: 2e-16; we allow 1e-14 relative).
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
}
