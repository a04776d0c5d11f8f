//! The global DOF layout of a linkage (docs/design/MATH.md §4.4):
//! `[segment 0: free vertex positions, free edge angles | segment 1 … | joint 0: p, ω, α, len_A,
//! len_B | joint 1 …]`. A jointed segment end gives its two terminal vertices and its terminal
//! edge to the joint, so a segment of `S` edges jointed at both ends has
//! `3(S + 1) + S − 14` DOFs (29 for S = 10).

/// Variables per joint: position (3), rotation (3), opening angle, two joint-edge lengths.
pub const JOINT_DOFS: usize = 9;
/// Offset of α inside a joint's block.
pub const JOINT_ALPHA: usize = 6;

/// Which vertices and edges of a segment are free, and where its block starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SegmentDofs {
    pub offset: usize,
    pub num_vertices: usize,
    pub start_jointed: bool,
    pub end_jointed: bool,
}

impl SegmentDofs {
    /// Free vertex range `[first, last)`.
    pub fn free_vertices(&self) -> std::ops::Range<usize> {
        let first = if self.start_jointed { 2 } else { 0 };
        let last = if self.end_jointed {
            self.num_vertices - 2
        } else {
            self.num_vertices
        };
        first..last.max(first)
    }

    /// Free edge range `[first, last)`.
    pub fn free_edges(&self) -> std::ops::Range<usize> {
        let ne = self.num_vertices - 1;
        let first = usize::from(self.start_jointed);
        let last = if self.end_jointed { ne - 1 } else { ne };
        first..last.max(first)
    }

    pub fn num_dofs(&self) -> usize {
        3 * self.free_vertices().len() + self.free_edges().len()
    }

    /// Global index of coordinate `c` of free vertex `v`.
    pub fn vertex_dof(&self, v: usize, c: usize) -> usize {
        self.offset + 3 * (v - self.free_vertices().start) + c
    }

    /// Global index of the angle of free edge `e`.
    pub fn edge_dof(&self, e: usize) -> usize {
        self.offset + 3 * self.free_vertices().len() + (e - self.free_edges().start)
    }
}

/// DOF offsets of all segments and joints.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct DofLayout {
    pub segments: Vec<SegmentDofs>,
    pub joint_offset: Vec<usize>,
    pub num_dofs: usize,
}

impl DofLayout {
    /// `segments[s] = (num_vertices, start_jointed, end_jointed)`.
    pub fn new(segments: &[(usize, bool, bool)], num_joints: usize) -> Self {
        let mut offset = 0;
        let segs = segments
            .iter()
            .map(|&(num_vertices, start_jointed, end_jointed)| {
                let s = SegmentDofs {
                    offset,
                    num_vertices,
                    start_jointed,
                    end_jointed,
                };
                offset += s.num_dofs();
                s
            })
            .collect();
        let joint_offset = (0..num_joints).map(|j| offset + JOINT_DOFS * j).collect();
        DofLayout {
            segments: segs,
            joint_offset,
            num_dofs: offset + JOINT_DOFS * num_joints,
        }
    }

    /// Index of joint `j`'s opening angle.
    pub fn alpha_dof(&self, j: usize) -> usize {
        self.joint_offset[j] + JOINT_ALPHA
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linkage::average_angle::AverageAngleMap;

    fn load(model: &str) -> serde_json::Value {
        let p = format!(
            "{}/tests/data/{model}/flat_initial.json.gz",
            env!("CARGO_MANIFEST_DIR")
        );
        crate::import::read_json(std::path::Path::new(&p)).unwrap()
    }

    /// Builds the DOF vector of a stored reference state with our layout and compares it with
    /// the `derived.dofs_*` vectors of the file (exact: it is a permutation of stored numbers,
    /// plus the average-angle map whose round-off is ~1e-15).
    fn check_model(model: &str, expected_dofs: usize, expected_avg_index: usize) {
        let v = load(model);
        let segs = v["segments"].as_array().unwrap();
        let joints = v["joints"].as_array().unwrap();
        let spec: Vec<(usize, bool, bool)> = segs
            .iter()
            .map(|s| {
                (
                    s["rod"]["rest_points"].as_array().unwrap().len(),
                    !s["start_joint"].is_null(),
                    !s["end_joint"].is_null(),
                )
            })
            .collect();
        let layout = DofLayout::new(&spec, joints.len());
        assert_eq!(layout.num_dofs, expected_dofs);
        let mut x = vec![0.0; layout.num_dofs];
        for (s, seg) in segs.iter().enumerate() {
            let d = &layout.segments[s];
            let pts = seg["rod"]["deformed_state"]["points"].as_array().unwrap();
            let th = seg["rod"]["deformed_state"]["thetas"].as_array().unwrap();
            for vtx in d.free_vertices() {
                for c in 0..3 {
                    x[d.vertex_dof(vtx, c)] = pts[vtx][c].as_f64().unwrap();
                }
            }
            for e in d.free_edges() {
                x[d.edge_dof(e)] = th[e].as_f64().unwrap();
            }
        }
        for (j, joint) in joints.iter().enumerate() {
            let o = layout.joint_offset[j];
            for c in 0..3 {
                x[o + c] = joint["pos"][c].as_f64().unwrap();
                x[o + 3 + c] = joint["omega"][c].as_f64().unwrap();
            }
            x[o + 6] = joint["alpha"].as_f64().unwrap();
            x[o + 7] = joint["len_A"].as_f64().unwrap();
            x[o + 8] = joint["len_B"].as_f64().unwrap();
        }
        let stored: Vec<f64> = v["derived"]["dofs_joint_angle_vars"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        assert_eq!(x, stored, "{model}: joint-angle DOF vector");

        // Average-angle form (no free joints in the reference models: all are actuated).
        let map = AverageAngleMap::new((0..joints.len()).collect()).unwrap();
        assert_eq!(
            layout.alpha_dof(map.average_angle_joint()),
            expected_avg_index
        );
        let alphas: Vec<f64> = (0..joints.len()).map(|j| x[layout.alpha_dof(j)]).collect();
        let mut tilde = vec![0.0; alphas.len()];
        map.forward(&alphas, &mut tilde);
        let stored_avg: Vec<f64> = v["derived"]["dofs_average_angle_vars"]
            .as_array()
            .unwrap()
            .iter()
            .map(|x| x.as_f64().unwrap())
            .collect();
        let mut max_err = 0.0f64;
        for (i, (&ours, &theirs)) in x.iter().zip(&stored_avg).enumerate() {
            let ours = match (0..joints.len()).find(|&j| layout.alpha_dof(j) == i) {
                Some(j) => tilde[j],
                None => ours,
            };
            max_err = max_err.max((ours - theirs).abs());
        }
        // Partial sums of ~nJ terms of size ~1: round-off well below 1e-12.
        assert!(
            max_err < 1e-12,
            "{model}: average-angle DOFs differ by {max_err:e}"
        );
    }

    #[test]
    fn reproduces_the_stored_dof_vectors() {
        check_model("dome02", 3288, 3285);
        check_model("shell02", 5334, 5331);
    }

    #[test]
    fn segment_jointed_at_both_ends_has_29_dofs() {
        let s = SegmentDofs {
            offset: 0,
            num_vertices: 11,
            start_jointed: true,
            end_jointed: true,
        };
        assert_eq!(s.num_dofs(), 29);
        assert_eq!(s.free_vertices(), 2..9);
        assert_eq!(s.free_edges(), 1..9);
    }
}
