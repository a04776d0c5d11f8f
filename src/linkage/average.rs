//! Linkage derivatives in average-angle variables (docs/design/MATH.md §5.2): `x_ja = A x_avg` with
//! `A` the identity outside the actuated α slots, so `∇_avg = Aᵀ∇`, `H_avg = AᵀHA`, `M_avg = AᵀMA`.
//!
//! The pattern of `AᵀHA` and a list of `(source slot, target slot, coefficient)` transfers are
//! built once from the joint-angle pattern, so each transform is one pass over that list.

use super::average_angle::AverageAngleMap;
use super::dofs::DofLayout;
use crate::solve::{SparseError, SymmetricPattern};

/// Target slots per parallel task of [`AverageAngleSystem::transform_matrix`].
const TRANSFORM_CHUNK: usize = 1 << 14;

/// The average-angle change of variables of one linkage.
#[derive(Clone, Debug)]
pub struct AverageAngleSystem {
    map: AverageAngleMap,
    /// Global α slot of each actuated joint, in actuated order.
    alpha_slots: Vec<usize>,
    /// For each global DOF, the position in `alpha_slots` (usize::MAX if not actuated α).
    actuated_pos: Vec<usize>,
    pattern: SymmetricPattern,
    transfers: Vec<(usize, usize, f64)>,
    /// `transfers[chunk_start[c]..chunk_start[c + 1]]` are the transfers into target slots
    /// `c·TRANSFORM_CHUNK..(c + 1)·TRANSFORM_CHUNK` (they are sorted by target).
    chunk_start: Vec<usize>,
    scratch: Vec<f64>,
    gathered: Vec<f64>,
}

impl AverageAngleSystem {
    /// Builds the change of variables for `layout` with all joints actuated except `free`
    /// (needs ≥ 2 actuated joints), and the transformed pattern of the joint-angle `pattern`.
    /// Returns `None` if fewer than two joints are actuated.
    pub fn new(
        layout: &DofLayout,
        free: &[usize],
        pattern: &SymmetricPattern,
    ) -> Option<Result<Self, SparseError>> {
        let actuated: Vec<usize> = (0..layout.joint_offset.len())
            .filter(|j| !free.contains(j))
            .collect();
        let map = AverageAngleMap::new(actuated)?;
        let alpha_slots: Vec<usize> = map
            .actuated()
            .iter()
            .map(|&j| layout.alpha_dof(j))
            .collect();
        let n = layout.num_dofs;
        let mut actuated_pos = vec![usize::MAX; n];
        for (k, &s) in alpha_slots.iter().enumerate() {
            actuated_pos[s] = k;
        }
        let na = alpha_slots.len();
        // Row i of A as (column, coefficient).
        let row = |i: usize, out: &mut Vec<(usize, f64)>| {
            out.clear();
            let k = actuated_pos[i];
            if k == usize::MAX {
                out.push((i, 1.0));
                return;
            }
            if k + 1 < na {
                out.push((alpha_slots[k], 1.0));
            }
            if k >= 1 {
                out.push((alpha_slots[k - 1], -1.0));
            }
            out.push((alpha_slots[na - 1], 1.0));
        };
        let mut raw: Vec<(usize, (usize, usize), f64)> = Vec::new();
        let (mut ra, mut rb) = (Vec::new(), Vec::new());
        let (cp, ri) = (pattern.col_ptr(), pattern.row_idx());
        for c in 0..n {
            row(c, &mut rb);
            for (slot, &r) in ri.iter().enumerate().take(cp[c + 1]).skip(cp[c]) {
                row(r, &mut ra);
                for &(a, ca) in &ra {
                    for &(b, cb) in &rb {
                        let coef = ca * cb;
                        // A stored off-diagonal entry stands for (r, c) and (c, r): both land on
                        // the same upper target, except on the target diagonal where they add.
                        let w = if r != c && a == b { 2.0 * coef } else { coef };
                        if r == c && a > b {
                            continue;
                        }
                        raw.push((slot, (a.min(b), a.max(b)), w));
                    }
                }
            }
        }
        let pat = match SymmetricPattern::from_entries(n, raw.iter().map(|t| t.1)) {
            Ok(p) => p,
            Err(e) => return Some(Err(e)),
        };
        let mut transfers: Vec<(usize, usize, f64)> = raw
            .iter()
            .map(|&(s, (a, b), w)| (s, pat.slot(a, b).unwrap_or(usize::MAX), w))
            .collect();
        transfers.sort_by_key(|t| (t.1, t.0));
        // Merge duplicates so the transform is a plain gather-sum.
        let mut merged: Vec<(usize, usize, f64)> = Vec::with_capacity(transfers.len());
        for t in transfers {
            match merged.last_mut() {
                Some(last) if last.0 == t.0 && last.1 == t.1 => last.2 += t.2,
                _ => merged.push(t),
            }
        }
        merged.retain(|t| t.2 != 0.0);
        let chunks = pat.nnz().div_ceil(TRANSFORM_CHUNK);
        let chunk_start = (0..=chunks)
            .map(|c| merged.partition_point(|t| t.1 < c * TRANSFORM_CHUNK))
            .collect();
        Some(Ok(AverageAngleSystem {
            map,
            alpha_slots,
            actuated_pos,
            pattern: pat,
            transfers: merged,
            chunk_start,
            scratch: vec![0.0; na],
            gathered: vec![0.0; na],
        }))
    }

    /// The underlying α ↔ α̃ map.
    pub fn map(&self) -> &AverageAngleMap {
        &self.map
    }

    /// Index of the average-angle DOF ᾱ (the α slot of the last actuated joint).
    pub fn average_angle_dof(&self) -> usize {
        self.alpha_slots[self.alpha_slots.len() - 1]
    }

    /// Pattern of `AᵀHA`.
    pub fn pattern(&self) -> &SymmetricPattern {
        &self.pattern
    }

    /// Joint-angle DOFs → average-angle DOFs.
    pub fn to_average(&mut self, x: &[f64], out: &mut [f64]) {
        out.copy_from_slice(x);
        for (k, &s) in self.alpha_slots.iter().enumerate() {
            self.gathered[k] = x[s];
        }
        self.map.forward(&self.gathered, &mut self.scratch);
        for (k, &s) in self.alpha_slots.iter().enumerate() {
            out[s] = self.scratch[k];
        }
    }

    /// Average-angle DOFs (or a step in them: the map is linear) → joint-angle DOFs.
    pub fn to_joint_angle(&mut self, x_avg: &[f64], out: &mut [f64]) {
        out.copy_from_slice(x_avg);
        for (k, &s) in self.alpha_slots.iter().enumerate() {
            self.gathered[k] = x_avg[s];
        }
        self.map.inverse(&self.gathered, &mut self.scratch);
        for (k, &s) in self.alpha_slots.iter().enumerate() {
            out[s] = self.scratch[k];
        }
    }

    /// `g_avg = Aᵀ g` (in place).
    pub fn pull_back_gradient(&mut self, g: &mut [f64]) {
        for (k, &s) in self.alpha_slots.iter().enumerate() {
            self.gathered[k] = g[s];
        }
        self.map
            .pull_back_gradient(&self.gathered, &mut self.scratch);
        for (k, &s) in self.alpha_slots.iter().enumerate() {
            g[s] = self.scratch[k];
        }
    }

    /// `AᵀHA` values (pattern [`Self::pattern`]) from joint-angle values; `out` overwritten.
    ///
    /// Parallel over fixed chunks of target slots, each summed in the same order whatever the
    /// number of threads.
    pub fn transform_matrix(&self, values: &[f64], out: &mut [f64]) {
        use rayon::prelude::*;
        out.par_chunks_mut(TRANSFORM_CHUNK)
            .enumerate()
            .for_each(|(c, chunk)| {
                chunk.fill(0.0);
                let base = c * TRANSFORM_CHUNK;
                let range = self.chunk_start[c]..self.chunk_start[c + 1];
                for &(s, d, w) in &self.transfers[range] {
                    chunk[d - base] += w * values[s];
                }
            });
    }

    /// Whether global DOF `i` is an actuated α slot.
    pub fn is_actuated_alpha(&self, i: usize) -> bool {
        self.actuated_pos[i] != usize::MAX
    }
}
