//! The structure of a linkage, built once by [`Linkage::assemble`] and shared by its clones:
//! the per-segment index maps (local ↔ global DOFs, structural Hessian entries and their
//! slots), the pull-back plans, the fixed Hessian pattern and the slot-source plan that sums the
//! segments into it in segment order (docs/design/MATH.md §4.4, §4.6).

// Local index loops mirror the chain-rule formulas of docs/design/MATH.md §4.6.
#![allow(clippy::needless_range_loop)]

use std::sync::Arc;

use super::*;

/// Where a rod DOF goes in the segment's local linkage variables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum RodDof {
    /// Local free variable index.
    Free(usize),
    /// Terminal quantity: end (0 start, 1 end) and row (0..7: tail xyz, tip xyz, θ).
    Terminal(usize, usize),
}

/// Fixed per-segment index data.
#[derive(Clone, Debug)]
pub(super) struct SegmentMap {
    /// For each rod DOF, its local role.
    pub(super) rod_dofs: Vec<RodDof>,
    /// Local index of the first variable of each jointed end.
    pub(super) end_base: [Option<usize>; 2],
    /// Local → global DOF index.
    pub(super) local_to_global: Vec<usize>,
    /// Structural entries `(a, b)` of the local Hessian with `global(a) ≤ global(b)` (ordered
    /// pairs, so summing them gives the upper triangle), and their global slots.
    pub(super) entries: Vec<(u32, u32)>,
    pub(super) slots: Vec<usize>,
    /// Structural entries of the rod's stand-alone Hessian, row by row (CSR).
    pub(super) rod_row_ptr: Vec<usize>,
    pub(super) rod_cols: Vec<u32>,
    /// The pull-back `Jᵀ H J` as a fixed plan (see [`PullBackPlan`]).
    pub(super) plan: PullBackPlan,
}

/// Index lists of a segment's pull-back `H_loc = Jᵀ H_rod J`, built once from the rod's
/// structural entries, so that the hot loop has no per-entry role dispatch and computes each
/// free–terminal product once for both triangles.
#[derive(Clone, Debug, Default)]
pub(super) struct PullBackPlan {
    /// Free–free structural entries: (dense rod index `i·nr + j`, dense local index).
    pub(super) free_free: Vec<(u32, u32)>,
    /// Per jointed end: its local base and the rod DOF of each terminal row (tail xyz, tip
    /// xyz, θ).
    pub(super) ends: [Option<(usize, [usize; 7])>; 2],
    /// Per end: (free rod DOF, its local index) structurally coupled to that end's terminal
    /// DOFs.
    pub(super) free_terminal: [Vec<(usize, usize)>; 2],
    /// Whether the two ends' terminal DOFs are coupled (only for very short segments).
    pub(super) ends_coupled: bool,
}

impl SegmentMap {
    pub(super) fn num_local(&self) -> usize {
        self.local_to_global.len()
    }
}

/// The structure of a linkage, built once by [`Linkage::assemble`] and shared by its clones:
/// the DOF layout, the cross-section, the per-segment index maps, the fixed Hessian pattern and
/// the slot plans that sum the segments into it.
#[derive(Debug)]
pub(super) struct LinkageStructure {
    pub(super) layout: DofLayout,
    pub(super) section: SectionData,
    pub(super) initial_min_rest_length: f64,
    pub(super) maps: Vec<SegmentMap>,
    pub(super) pattern: SymmetricPattern,
    /// Segment `s`'s local Hessian values lie at `local_offsets[s]..local_offsets[s + 1]` of
    /// the workspace's `local_vals`.
    pub(super) local_offsets: Vec<usize>,
    /// For every slot of `pattern`, the indices into `local_vals` summed into it, in segment
    /// order: `slot_sources[slot_source_ptr[q]..slot_source_ptr[q + 1]]`. Summing by slot (a
    /// gather) runs in parallel and adds in the same order as a sequential pass over the
    /// segments.
    pub(super) slot_source_ptr: Vec<usize>,
    pub(super) slot_sources: Vec<u32>,
    /// Slots of each joint's 9 × 9 block (upper entries `(a, b)`, `a ≤ b` in joint-local
    /// order), used by the barrier and by attraction terms.
    pub(super) joint_block_slots: Vec<[[usize; JOINT_DOFS]; JOINT_DOFS]>,
}

/// Records which entries a rod emits.
struct MaskSink<'a> {
    n: usize,
    mask: &'a mut [bool],
}

impl HessianSink for MaskSink<'_> {
    fn add(&mut self, row: usize, col: usize, _value: f64) {
        self.mask[row * self.n + col] = true;
    }
}

impl Linkage {
    /// Builds the index maps, pattern and workspaces, then sets the rods' terminal edges from
    /// the joints.
    pub fn assemble(
        joints: Vec<JointState>,
        segments: Vec<Segment>,
        section: SectionData,
        initial_min_rest_length: f64,
    ) -> Result<Self, LinkageError> {
        let nj = joints.len();
        for (si, s) in segments.iter().enumerate() {
            if s.rod.num_vertices() < 4 {
                return Err(LinkageError::Invalid(format!(
                    "segment {si}: a jointed segment needs at least 4 vertices"
                )));
            }
            for e in s.ends.iter().flatten() {
                if e.joint >= nj {
                    return Err(LinkageError::Invalid(format!(
                        "segment {si} names joint {} of {nj}",
                        e.joint
                    )));
                }
            }
        }
        let spec: Vec<(usize, bool, bool)> = segments
            .iter()
            .map(|s| {
                (
                    s.rod.num_vertices(),
                    s.ends[0].is_some(),
                    s.ends[1].is_some(),
                )
            })
            .collect();
        let layout = DofLayout::new(&spec, nj);
        let mut maps: Vec<SegmentMap> = segments
            .iter()
            .enumerate()
            .map(|(si, s)| segment_map(s, si, &layout))
            .collect();
        // Structural pattern: local entries of every segment plus full joint blocks.
        let mut pairs: Vec<(usize, usize)> = Vec::new();
        let mut local_entries: Vec<Vec<(u32, u32)>> = Vec::with_capacity(segments.len());
        for (s, m) in segments.iter().zip(maps.iter_mut()) {
            let entries = structural_entries(&s.rod, m);
            pairs.extend(
                entries
                    .iter()
                    .map(|&(a, b)| (m.local_to_global[a as usize], m.local_to_global[b as usize])),
            );
            local_entries.push(entries);
        }
        for &o in &layout.joint_offset {
            for a in 0..JOINT_DOFS {
                for b in a..JOINT_DOFS {
                    pairs.push((o + a, o + b));
                }
            }
        }
        let pattern = SymmetricPattern::from_entries(layout.num_dofs, pairs)?;
        for (m, entries) in maps.iter_mut().zip(local_entries) {
            m.slots = entries
                .iter()
                .map(|&(a, b)| {
                    pattern
                        .slot(m.local_to_global[a as usize], m.local_to_global[b as usize])
                        .ok_or_else(|| LinkageError::Invalid("pattern slot missing".into()))
                })
                .collect::<Result<_, _>>()?;
            m.entries = entries;
            m.plan = pull_back_plan(m);
        }
        let (slot_source_ptr, slot_sources, local_offsets) = slot_sources_of(&maps, pattern.nnz())?;
        let mut joint_block_slots = Vec::with_capacity(nj);
        for &o in &layout.joint_offset {
            let mut blk = [[0usize; JOINT_DOFS]; JOINT_DOFS];
            for a in 0..JOINT_DOFS {
                for b in 0..JOINT_DOFS {
                    blk[a][b] = pattern
                        .slot(o + a, o + b)
                        .ok_or_else(|| LinkageError::Invalid("joint slot missing".into()))?;
                }
            }
            joint_block_slots.push(blk);
        }
        let work = segments
            .iter()
            .zip(&maps)
            .map(|(s, m)| {
                let nr = s.rod.num_dofs();
                let nl = m.num_local();
                SegmentWork {
                    positions: s.rod.positions().to_vec(),
                    thetas: s.rod.thetas().to_vec(),
                    rod_grad: vec![0.0; nr],
                    local_grad: vec![0.0; nl],
                    terminal: [None, None],
                    energy: EnergyBreakdown::default(),
                }
            })
            .collect();
        let joint_duals_v = joints.iter().map(joint_duals).collect();
        let mut linkage = Linkage {
            workspace: LinkageWorkspace {
                work,
                joint_duals: joint_duals_v,
                terminal_current: false,
                local_vals: vec![0.0; local_offsets[local_offsets.len() - 1]],
            },
            structure: Arc::new(LinkageStructure {
                layout,
                section,
                initial_min_rest_length,
                maps,
                pattern,
                local_offsets,
                slot_source_ptr,
                slot_sources,
                joint_block_slots,
            }),
            state: LinkageState {
                joints,
                segments,
                dofs: Vec::new(),
            },
        };
        linkage.state.dofs = linkage.gather_dofs();
        let x = linkage.state.dofs.clone();
        linkage.set_dofs(&x)?;
        Ok(linkage)
    }

    /// The DOF vector assembled from the rods' free variables and the joint variables.
    pub(super) fn gather_dofs(&self) -> Vec<f64> {
        let mut x = vec![0.0; self.structure.layout.num_dofs];
        for (s, d) in self
            .state
            .segments
            .iter()
            .zip(&self.structure.layout.segments)
        {
            let p = s.rod.positions();
            let t = s.rod.thetas();
            for v in d.free_vertices() {
                for c in 0..3 {
                    x[d.vertex_dof(v, c)] = p[v][c];
                }
            }
            for e in d.free_edges() {
                x[d.edge_dof(e)] = t[e];
            }
        }
        for (j, o) in self
            .state
            .joints
            .iter()
            .zip(&self.structure.layout.joint_offset)
        {
            for c in 0..3 {
                x[o + c] = j.position[c];
                x[o + 3 + c] = j.omega[c];
            }
            x[o + 6] = j.alpha;
            x[o + 7] = j.len_a;
            x[o + 8] = j.len_b;
        }
        x
    }
}

/// The per-slot source lists of [`Linkage::sum_local_values`] (counting sort by slot, stable in
/// segment and entry order) as indices into the flat local-value buffer, and that buffer's
/// per-segment offsets.
#[allow(clippy::type_complexity)]
pub(super) fn slot_sources_of(
    maps: &[SegmentMap],
    nnz: usize,
) -> Result<(Vec<usize>, Vec<u32>, Vec<usize>), LinkageError> {
    let mut offsets = Vec::with_capacity(maps.len() + 1);
    offsets.push(0usize);
    for m in maps {
        offsets.push(offsets[offsets.len() - 1] + m.entries.len());
    }
    if offsets[maps.len()] > u32::MAX as usize {
        return Err(LinkageError::Invalid(
            "too many local Hessian entries for 32-bit indices".into(),
        ));
    }
    let mut ptr = vec![0usize; nnz + 1];
    for m in maps {
        for &q in &m.slots {
            ptr[q + 1] += 1;
        }
    }
    for q in 0..nnz {
        ptr[q + 1] += ptr[q];
    }
    let mut next = ptr.clone();
    let mut sources = vec![0u32; ptr[nnz]];
    for (si, m) in maps.iter().enumerate() {
        for (k, &q) in m.slots.iter().enumerate() {
            sources[next[q]] = (offsets[si] + k) as u32;
            next[q] += 1;
        }
    }
    Ok((ptr, sources, offsets))
}

/// Local index map of a segment.
pub(super) fn segment_map(seg: &Segment, si: usize, layout: &DofLayout) -> SegmentMap {
    let d = &layout.segments[si];
    let nv = seg.rod.num_vertices();
    let ne = seg.rod.num_edges();
    let num_free = d.num_dofs();
    let mut local_to_global: Vec<usize> = (0..num_free).map(|k| d.offset + k).collect();
    let mut end_base = [None, None];
    for (k, end) in seg.ends.iter().enumerate() {
        if let Some(e) = end {
            end_base[k] = Some(local_to_global.len());
            let o = layout.joint_offset[e.joint];
            local_to_global.extend(o..o + JOINT_DOFS);
        }
    }
    let fv = d.free_vertices();
    let fe = d.free_edges();
    let mut rod_dofs = Vec::with_capacity(3 * nv + ne);
    for v in 0..nv {
        for c in 0..3 {
            let role = if fv.contains(&v) {
                RodDof::Free(3 * (v - fv.start) + c)
            } else if v < 2 {
                RodDof::Terminal(0, 3 * v + c)
            } else {
                RodDof::Terminal(1, 3 * (v + 2 - nv) + c)
            };
            rod_dofs.push(role);
        }
    }
    for e in 0..ne {
        let role = if fe.contains(&e) {
            RodDof::Free(3 * fv.len() + (e - fe.start))
        } else if e == 0 {
            RodDof::Terminal(0, 6)
        } else {
            RodDof::Terminal(1, 6)
        };
        rod_dofs.push(role);
    }
    SegmentMap {
        rod_dofs,
        end_base,
        local_to_global,
        entries: Vec::new(),
        slots: Vec::new(),
        rod_row_ptr: Vec::new(),
        rod_cols: Vec::new(),
        plan: PullBackPlan::default(),
    }
}

/// Builds the pull-back plan of a segment from its roles and the rod's structural entries.
pub(super) fn pull_back_plan(m: &SegmentMap) -> PullBackPlan {
    let nr = m.rod_dofs.len();
    let nl = m.num_local();
    let mut plan = PullBackPlan::default();
    let mut rows = [[usize::MAX; 7]; 2];
    for (r, role) in m.rod_dofs.iter().enumerate() {
        if let RodDof::Terminal(e, row) = *role {
            rows[e][row] = r;
        }
    }
    for e in 0..2 {
        if let Some(base) = m.end_base[e] {
            if rows[e].iter().all(|&r| r != usize::MAX) {
                plan.ends[e] = Some((base, rows[e]));
            }
        }
    }
    let mut coupled = [vec![false; nr], vec![false; nr]];
    for i in 0..nr {
        for &j in &m.rod_cols[m.rod_row_ptr[i]..m.rod_row_ptr[i + 1]] {
            let j = j as usize;
            match (m.rod_dofs[i], m.rod_dofs[j]) {
                (RodDof::Free(a), RodDof::Free(b)) => {
                    plan.free_free
                        .push(((i * nr + j) as u32, (a * nl + b) as u32));
                }
                (RodDof::Free(_), RodDof::Terminal(e, _)) => coupled[e][i] = true,
                (RodDof::Terminal(e, _), RodDof::Terminal(f, _)) if e != f => {
                    plan.ends_coupled = true;
                }
                _ => {}
            }
        }
    }
    for e in 0..2 {
        if plan.ends[e].is_none() {
            continue;
        }
        plan.free_terminal[e] = (0..nr)
            .filter(|&i| coupled[e][i])
            .filter_map(|i| match m.rod_dofs[i] {
                RodDof::Free(a) => Some((i, a)),
                RodDof::Terminal(..) => None,
            })
            .collect();
    }
    plan
}

/// Structural nonzeros of a segment's local Hessian: `Jᵀ H J` with the rod's emitted entry
/// set and the terminal Jacobian's block structure, plus the joint blocks (second-derivative
/// term). Returned as ordered pairs with `global(a) ≤ global(b)`.
pub(super) fn structural_entries(rod: &ElasticRod, m: &mut SegmentMap) -> Vec<(u32, u32)> {
    let nr = rod.num_dofs();
    let nl = m.num_local();
    let mut hmask = vec![false; nr * nr];
    rod.hessian_into(&mut MaskSink {
        n: nr,
        mask: &mut hmask,
    });
    m.rod_row_ptr = vec![0];
    m.rod_cols.clear();
    for i in 0..nr {
        m.rod_cols
            .extend((0..nr).filter(|&j| hmask[i * nr + j]).map(|j| j as u32));
        m.rod_row_ptr.push(m.rod_cols.len());
    }
    let m = &*m;
    let cols = |r: usize| -> Vec<usize> {
        match m.rod_dofs[r] {
            RodDof::Free(a) => vec![a],
            RodDof::Terminal(e, _) => match m.end_base[e] {
                Some(b) => (b..b + JOINT_DOFS).collect(),
                None => Vec::new(),
            },
        }
    };
    let mut lmask = vec![false; nl * nl];
    for i in 0..nr {
        let ci = cols(i);
        for j in 0..nr {
            if !hmask[i * nr + j] {
                continue;
            }
            for &a in &ci {
                for &b in &cols(j) {
                    lmask[a * nl + b] = true;
                }
            }
        }
    }
    for b in m.end_base.iter().flatten() {
        for a in *b..b + JOINT_DOFS {
            for c in *b..b + JOINT_DOFS {
                lmask[a * nl + c] = true;
            }
        }
    }
    let mut out = Vec::new();
    for a in 0..nl {
        for b in 0..nl {
            if lmask[a * nl + b] && m.local_to_global[a] <= m.local_to_global[b] {
                out.push((a as u32, b as u32));
            }
        }
    }
    out
}
