//! The rod linkage (docs/design/MATH.md §4): segments (each its own DER) whose terminal edges are
//! owned by rotational joints; energy, gradient and Hessian in the joint-angle variables of §4.4.
//!
//! Assembly strategy (performance and determinism):
//! * per segment, the rod's gradient and dense stand-alone Hessian are mapped to the segment's
//!   *local* linkage variables `[free DOFs | 9 of the start joint | 9 of the end joint]` with the
//!   terminal Jacobian of §4.6 (`H_loc = Jᵀ H_rod J + Σ g_r ∂²v_r`);
//! * the structural nonzeros of every `H_loc` and their global slots in one fixed
//!   [`SymmetricPattern`] are computed once at construction;
//! * segments are evaluated in parallel (rayon) into per-segment buffers, which are then summed
//!   into the global arrays sequentially in segment order, so results do not depend on the
//!   number of threads.

// Local index loops mirror the chain-rule formulas of docs/design/MATH.md §4.6.
#![allow(clippy::needless_range_loop)]

use nalgebra::{Matrix3, Vector3};
use rayon::prelude::*;
use thiserror::Error;

use super::barrier::joint_angle_barrier;
use super::dofs::{DofLayout, JOINT_DOFS};
use super::joint::JointState;
use super::terminal::{
    joint_duals, terminal_derivatives, terminal_positions, terminal_theta, JointDuals, SegmentEnd,
    TerminalDerivatives, JOINT_COLS,
};
use crate::rod::der::{DerError, ElasticRod, HessianSink};
use crate::solve::{SparseError, SymmetricPattern};

mod kernels;
mod rest;
mod snapshot;

pub use snapshot::LinkageSnapshot;

use kernels::*;

type V3 = Vector3<f64>;

/// Errors of the linkage layer.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum LinkageError {
    /// Inconsistent incidence or rod data in the input.
    #[error("invalid linkage: {0}")]
    Invalid(String),
    /// A rod rejected its data.
    #[error("segment {segment}: {source}")]
    Rod {
        /// Segment index.
        segment: usize,
        /// The rod error.
        source: DerError,
    },
    /// A vector had the wrong length.
    #[error("{what}: expected {expected} values, got {got}")]
    Length {
        /// Which argument.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Given length.
        got: usize,
    },
    /// A DOF vector contained NaN or infinity.
    #[error("non-finite linkage DOF {0}")]
    NonFinite(usize),
    /// Building the sparsity pattern failed (indicates a bug in the index maps).
    #[error("sparsity pattern: {0}")]
    Pattern(#[from] SparseError),
}

fn check_len(what: &'static str, expected: usize, got: usize) -> Result<(), LinkageError> {
    if expected == got {
        Ok(())
    } else {
        Err(LinkageError::Length {
            what,
            expected,
            got,
        })
    }
}

/// Energy split as in the reference's `elastic_energy` record.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct EnergyBreakdown {
    /// Σ stretching.
    pub stretch: f64,
    /// Σ bending.
    pub bend: f64,
    /// Σ twisting.
    pub twist: f64,
    /// Σ joint-angle barrier.
    pub barrier: f64,
}

impl EnergyBreakdown {
    /// Sum of all parts.
    pub fn total(&self) -> f64 {
        self.stretch + self.bend + self.twist + self.barrier
    }
}

/// Cross-section data the linkage needs beyond the rod stiffnesses.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SectionData {
    /// Area `A`.
    pub area: f64,
    /// `(I11, I22) = (∫y², ∫x²)` (for the lumped mass).
    pub inertia: [f64; 2],
    /// Young's modulus `E` (for the attraction prefactor `E·A·ΣL`).
    pub young_modulus: f64,
    /// Thickness `h` (extent along d2): terminal edges sit at `±h/2` along `n`.
    pub height: f64,
}

/// One segment: its rod and how its ends hang on joints.
#[derive(Clone, Debug)]
pub struct Segment {
    /// The segment's discrete elastic rod (full stand-alone state, terminal edges included).
    pub rod: ElasticRod,
    /// Start and end (None = free rod end).
    pub ends: [Option<SegmentEnd>; 2],
    /// Segment rest length `L_s` (design quantity; sum of its rest edge lengths in C-shells).
    pub rest_length: f64,
}

impl Segment {
    /// Whether the segment belongs to family B: it hangs on its joints as their rod B.
    pub fn is_family_b(&self) -> bool {
        self.ends.iter().flatten().any(|e| e.rod_b)
    }
}

/// Where a rod DOF goes in the segment's local linkage variables.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum RodDof {
    /// Local free variable index.
    Free(usize),
    /// Terminal quantity: end (0 start, 1 end) and row (0..7: tail xyz, tip xyz, θ).
    Terminal(usize, usize),
}

/// Fixed per-segment index data.
#[derive(Clone, Debug)]
struct SegmentMap {
    /// For each rod DOF, its local role.
    rod_dofs: Vec<RodDof>,
    /// Local index of the first variable of each jointed end.
    end_base: [Option<usize>; 2],
    /// Local → global DOF index.
    local_to_global: Vec<usize>,
    /// Structural entries `(a, b)` of the local Hessian with `global(a) ≤ global(b)` (ordered
    /// pairs, so summing them gives the upper triangle), and their global slots.
    entries: Vec<(u32, u32)>,
    slots: Vec<usize>,
    /// Structural entries of the rod's stand-alone Hessian, row by row (CSR).
    rod_row_ptr: Vec<usize>,
    rod_cols: Vec<u32>,
    /// The pull-back `Jᵀ H J` as a fixed plan (see [`PullBackPlan`]).
    plan: PullBackPlan,
}

/// Index lists of a segment's pull-back `H_loc = Jᵀ H_rod J`, built once from the rod's
/// structural entries, so that the hot loop has no per-entry role dispatch and computes each
/// free–terminal product once for both triangles.
#[derive(Clone, Debug, Default)]
struct PullBackPlan {
    /// Free–free structural entries: (dense rod index `i·nr + j`, dense local index).
    free_free: Vec<(u32, u32)>,
    /// Per jointed end: its local base and the rod DOF of each terminal row (tail xyz, tip
    /// xyz, θ).
    ends: [Option<(usize, [usize; 7])>; 2],
    /// Per end: (free rod DOF, its local index) structurally coupled to that end's terminal
    /// DOFs.
    free_terminal: [Vec<(usize, usize)>; 2],
    /// Whether the two ends' terminal DOFs are coupled (only for very short segments).
    ends_coupled: bool,
}

impl SegmentMap {
    fn num_local(&self) -> usize {
        self.local_to_global.len()
    }
}

/// Per-segment scratch, reused by every evaluation (no allocation in the hot path).
#[derive(Clone, Debug)]
struct SegmentWork {
    positions: Vec<V3>,
    thetas: Vec<f64>,
    rod_grad: Vec<f64>,
    local_grad: Vec<f64>,
    terminal: [Option<TerminalDerivatives>; 2],
    energy: EnergyBreakdown,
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

/// What [`Linkage::save_state`] keeps.
#[derive(Clone, Debug)]
pub struct LinkageState {
    joints: Vec<JointState>,
    segments: Vec<Segment>,
    dofs: Vec<f64>,
}

/// A rod linkage in joint-angle variables.
#[derive(Clone, Debug)]
pub struct Linkage {
    joints: Vec<JointState>,
    segments: Vec<Segment>,
    layout: DofLayout,
    section: SectionData,
    initial_min_rest_length: f64,
    dofs: Vec<f64>,
    maps: Vec<SegmentMap>,
    work: Vec<SegmentWork>,
    joint_duals: Vec<JointDuals>,
    /// Whether `joint_duals` and every `SegmentWork::terminal` belong to the current state
    /// (joint variables and rod source frames). The gradient, Hessian and metric passes of one
    /// Newton iteration share them; `set_dofs` and source-frame updates invalidate them.
    terminal_current: bool,
    pattern: SymmetricPattern,
    /// Every segment's local Hessian values at its `SegmentMap::entries`, one segment after the
    /// other (segment `s` at `local_offsets[s]..local_offsets[s + 1]`), summed by `reduce`.
    /// One flat buffer: the slot sums read it by a single index (per-segment buffers cost a
    /// second, scattered load per value).
    local_vals: Vec<f64>,
    local_offsets: Vec<usize>,
    /// For every slot of `pattern`, the indices into `local_vals` summed into it, in segment
    /// order: `slot_sources[slot_source_ptr[q]..slot_source_ptr[q + 1]]`. Summing by slot (a
    /// gather) runs in parallel and adds in the same order as a sequential pass over the
    /// segments.
    slot_source_ptr: Vec<usize>,
    slot_sources: Vec<u32>,
    /// Slots of each joint's 9 × 9 block (upper entries `(a, b)`, `a ≤ b` in joint-local
    /// order), used by the barrier and by attraction terms.
    joint_block_slots: Vec<[[usize; JOINT_DOFS]; JOINT_DOFS]>,
}

/// Indices of the terminal rod DOFs of an end: `(tail vertex, edge)`; the tip is `tail + 1`.
fn terminal_indices(nv: usize, end: usize) -> (usize, usize) {
    if end == 0 {
        (0, 0)
    } else {
        (nv - 2, nv - 2)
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
            joints,
            segments,
            layout,
            section,
            initial_min_rest_length,
            dofs: Vec::new(),
            maps,
            work,
            joint_duals: joint_duals_v,
            terminal_current: false,
            local_vals: vec![0.0; local_offsets[local_offsets.len() - 1]],
            local_offsets,
            slot_source_ptr,
            slot_sources,
            pattern,
            joint_block_slots,
        };
        linkage.dofs = linkage.gather_dofs();
        let x = linkage.dofs.clone();
        linkage.set_dofs(&x)?;
        Ok(linkage)
    }

    /// The DOF vector assembled from the rods' free variables and the joint variables.
    fn gather_dofs(&self) -> Vec<f64> {
        let mut x = vec![0.0; self.layout.num_dofs];
        for (s, d) in self.segments.iter().zip(&self.layout.segments) {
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
        for (j, o) in self.joints.iter().zip(&self.layout.joint_offset) {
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

    /// Number of DOFs (joint-angle form).
    pub fn num_dofs(&self) -> usize {
        self.layout.num_dofs
    }

    /// The DOF layout (§4.4).
    pub fn layout(&self) -> &DofLayout {
        &self.layout
    }

    /// Current DOFs.
    pub fn dofs(&self) -> &[f64] {
        &self.dofs
    }

    /// Joints (state and frames).
    pub fn joints(&self) -> &[JointState] {
        &self.joints
    }

    /// Segments (rods and incidence).
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Every segment's centreline vertices as coordinate arrays (the form the records,
    /// meshes and views write).
    pub fn centerline_polylines(&self) -> Vec<Vec<[f64; 3]>> {
        self.segments
            .iter()
            .map(|s| s.rod.positions().iter().map(|p| [p.x, p.y, p.z]).collect())
            .collect()
    }

    /// Section data.
    pub fn section(&self) -> &SectionData {
        &self.section
    }

    /// `initial_min_rest_length` (bounds of §4.8).
    pub fn initial_min_rest_length(&self) -> f64 {
        self.initial_min_rest_length
    }

    /// Fixed Hessian sparsity pattern (joint-angle variables).
    pub fn hessian_pattern(&self) -> &SymmetricPattern {
        &self.pattern
    }

    /// Global slots of joint `j`'s 9 × 9 block (`[a][b]`, either order gives the same slot).
    pub fn joint_block_slots(&self, j: usize) -> &[[usize; JOINT_DOFS]; JOINT_DOFS] {
        &self.joint_block_slots[j]
    }

    /// Moves to the DOF vector `x` (any ω): joint variables, free rod variables and the
    /// regenerated terminal edges (θ unwrapped against the rods' source angles).
    pub fn set_dofs(&mut self, x: &[f64]) -> Result<(), LinkageError> {
        check_len("linkage dofs", self.layout.num_dofs, x.len())?;
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(LinkageError::NonFinite(i));
        }
        self.terminal_current = false;
        self.dofs.copy_from_slice(x);
        for (j, &o) in self.joints.iter_mut().zip(&self.layout.joint_offset) {
            j.position = V3::new(x[o], x[o + 1], x[o + 2]);
            j.omega = V3::new(x[o + 3], x[o + 4], x[o + 5]);
            j.alpha = x[o + 6];
            j.len_a = x[o + 7];
            j.len_b = x[o + 8];
        }
        let joints = &self.joints;
        let layout = &self.layout;
        self.segments
            .par_iter_mut()
            .zip(self.work.par_iter_mut())
            .enumerate()
            .try_for_each(|(si, (seg, w))| {
                set_segment_state(seg, w, &layout.segments[si], joints, x).map_err(|source| {
                    LinkageError::Rod {
                        segment: si,
                        source,
                    }
                })
            })
    }

    /// The state that Newton iterations change (joint frames and variables, rod states and
    /// source frames, the DOF vector), without the fixed pattern and work buffers, for
    /// [`Linkage::restore_state`].
    pub fn save_state(&self) -> LinkageState {
        LinkageState {
            joints: self.joints.clone(),
            segments: self.segments.clone(),
            dofs: self.dofs.clone(),
        }
    }

    /// Returns to a state [`Linkage::save_state`] saved from this linkage.
    pub fn restore_state(&mut self, state: &LinkageState) -> Result<(), LinkageError> {
        check_len("linkage joints", self.joints.len(), state.joints.len())?;
        check_len(
            "linkage segments",
            self.segments.len(),
            state.segments.len(),
        )?;
        self.joints.clone_from(&state.joints);
        self.segments.clone_from(&state.segments);
        // Regenerates the terminal edges and the work buffers from the restored frames (the
        // same state, recomputed).
        self.set_dofs(&state.dofs)
    }

    /// Start of a Newton iteration (docs/design/MATH.md §2.10, §4.2): fold every joint rotation
    /// into its frame (ω → 0), regenerate the terminal edges, and update every rod's source frame.
    /// The energy is unchanged (to round-off); the DOF vector's ω entries become 0.
    pub fn begin_iteration(&mut self) -> Result<(), LinkageError> {
        for (j, &o) in self.joints.iter_mut().zip(&self.layout.joint_offset) {
            j.reset_rotation();
            self.dofs[o + 3..o + 6].fill(0.0);
        }
        let x = self.dofs.clone();
        self.set_dofs(&x)?;
        for s in &mut self.segments {
            s.rod.update_source_frame();
        }
        self.terminal_current = false;
        Ok(())
    }

    /// Energy split (rods + barrier) at the current state.
    pub fn energy_breakdown(&self) -> EnergyBreakdown {
        let parts: Vec<[f64; 3]> = self
            .segments
            .par_iter()
            .map(|s| {
                [
                    s.rod.energy_stretch(),
                    s.rod.energy_bend(),
                    s.rod.energy_twist(),
                ]
            })
            .collect();
        let mut e = EnergyBreakdown::default();
        for p in parts {
            e.stretch += p[0];
            e.bend += p[1];
            e.twist += p[2];
        }
        e.barrier = self
            .joints
            .iter()
            .map(|j| joint_angle_barrier(j.alpha).0)
            .sum();
        e
    }

    /// Total elastic energy (§4.5).
    pub fn energy(&self) -> f64 {
        self.energy_breakdown().total()
    }

    /// Joint duals and the terminal derivatives of every segment end at the current state,
    /// computed once per state (they cost about a quarter of a Hessian evaluation).
    fn ensure_terminal_derivatives(&mut self) {
        if self.terminal_current {
            return;
        }
        let joints = &self.joints;
        self.joint_duals
            .par_iter_mut()
            .zip(joints.par_iter())
            .for_each(|(d, j)| *d = joint_duals(j));
        let duals = &self.joint_duals;
        self.segments
            .par_iter()
            .zip(self.work.par_iter_mut())
            .for_each(|(seg, w)| compute_terminal(seg, w, duals));
        self.terminal_current = true;
    }

    /// Per-segment evaluation into the workspaces: rod gradient (and Hessian) mapped to local
    /// variables. `hessian`: also the local Hessian.
    fn evaluate_segments(&mut self, hessian: bool) {
        self.ensure_terminal_derivatives();
        let maps = &self.maps;
        let mut vals = split_by_offsets(&mut self.local_vals, &self.local_offsets);
        self.segments
            .par_iter()
            .zip(self.work.par_iter_mut())
            .zip(maps.par_iter())
            .zip(vals.par_iter_mut())
            .for_each(|(((seg, w), m), v)| evaluate_segment(seg, w, v, m, hessian));
    }

    /// Energy and gradient (joint-angle variables) at the current state; `g` is overwritten.
    pub fn energy_gradient(&mut self, g: &mut [f64]) -> Result<f64, LinkageError> {
        check_len("gradient", self.layout.num_dofs, g.len())?;
        self.evaluate_segments(false);
        g.fill(0.0);
        Ok(self.reduce(g, None))
    }

    /// Energy, gradient and Hessian values in [`Self::hessian_pattern`] (`g`, `values`
    /// overwritten). The Hessian is exact at the updated source (after
    /// [`Self::begin_iteration`]).
    pub fn energy_gradient_hessian(
        &mut self,
        g: &mut [f64],
        values: &mut [f64],
    ) -> Result<f64, LinkageError> {
        check_len("gradient", self.layout.num_dofs, g.len())?;
        check_len("hessian values", self.pattern.nnz(), values.len())?;
        self.evaluate_segments(true);
        g.fill(0.0);
        Ok(self.reduce(g, Some(values)))
    }

    /// Overwrites `values` (pattern slots) with the sums of the segments' local values.
    fn sum_local_values(&self, values: &mut [f64]) {
        const CHUNK: usize = 1 << 14;
        let local = &self.local_vals;
        values
            .par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, chunk)| {
                for (i, v) in chunk.iter_mut().enumerate() {
                    let q = c * CHUNK + i;
                    let mut sum = 0.0;
                    for &k in
                        &self.slot_sources[self.slot_source_ptr[q]..self.slot_source_ptr[q + 1]]
                    {
                        sum += local[k as usize];
                    }
                    *v = sum;
                }
            });
    }

    /// Fixed-order sum of the per-segment buffers plus the joint barrier (`values`, if given,
    /// is overwritten).
    fn reduce(&self, g: &mut [f64], mut values: Option<&mut [f64]>) -> f64 {
        let mut energy = EnergyBreakdown::default();
        for (w, m) in self.work.iter().zip(&self.maps) {
            energy.stretch += w.energy.stretch;
            energy.bend += w.energy.bend;
            energy.twist += w.energy.twist;
            for (a, &gi) in m.local_to_global.iter().enumerate() {
                g[gi] += w.local_grad[a];
            }
        }
        if let Some(v) = values.as_deref_mut() {
            self.sum_local_values(v);
        }
        for (j, joint) in self.joints.iter().enumerate() {
            let (e, d, dd) = joint_angle_barrier(joint.alpha);
            energy.barrier += e;
            g[self.layout.alpha_dof(j)] += d;
            if let Some(v) = values.as_deref_mut() {
                v[self.joint_block_slots[j][6][6]] += dd;
            }
        }
        energy.total()
    }

    /// Lumped mass metric mapped to linkage variables, `Jᵀ M_rod J` (§2.9, §7.3), written into
    /// `values` (overwritten, Hessian pattern).
    pub fn mass_values(&mut self, values: &mut [f64]) -> Result<(), LinkageError> {
        check_len("mass values", self.pattern.nnz(), values.len())?;
        self.ensure_terminal_derivatives();
        let maps = &self.maps;
        let sec = self.section;
        let mut vals = split_by_offsets(&mut self.local_vals, &self.local_offsets);
        self.segments
            .par_iter()
            .zip(self.work.par_iter_mut())
            .zip(maps.par_iter())
            .zip(vals.par_iter_mut())
            .for_each(|(((seg, w), m), vals)| {
                let nr = seg.rod.num_dofs();
                // Lumped diagonal into the rod buffer, then the same Jᵀ(·)J as the Hessian.
                let _ = seg.rod.lumped_mass_into(
                    sec.area,
                    sec.inertia[0],
                    sec.inertia[1],
                    &mut w.rod_grad,
                );
                with_scratch(nr, m, |rod, local| {
                    for i in 0..nr {
                        rod[i * nr + i] = w.rod_grad[i];
                    }
                    pull_back_hessian(rod, local, &w.terminal, None, m, nr);
                    gather_local(local, m, vals);
                });
            });
        self.sum_local_values(values);
        Ok(())
    }

    /// Joint positions.
    pub fn joint_positions(&self) -> Vec<V3> {
        self.joints.iter().map(|j| j.position).collect()
    }

    /// All rod centreline vertices (every segment's full polyline).
    pub fn centreline_points(&self) -> impl Iterator<Item = &V3> {
        self.segments.iter().flat_map(|s| s.rod.positions().iter())
    }

    /// Bounding-box diagonal of all rod centreline vertices (`l0` of §6.2).
    pub fn bbox_diagonal(&self) -> f64 {
        let pts: Vec<V3> = self.centreline_points().copied().collect();
        crate::geom::mesh::bbox_diagonal(&pts)
    }

    /// Makes the current state the rest state of every rod (`ElasticRod::adopt_current_as_rest`)
    /// and each segment's rest length `L_s` the length of its centreline between the joint
    /// centres (the midpoints of its terminal joint edges; the rod end at a free end). Applied
    /// to a flat equilibrium, it gives the exactly stress-free flat C-shell whose beams are the
    /// shapes the cutting stage exports.
    pub fn adopt_current_as_rest(&mut self) {
        for seg in &mut self.segments {
            seg.rod.adopt_current_as_rest();
            let len = seg.rod.lengths();
            let ne = len.len();
            let half = |jointed: bool, l: f64| if jointed { 0.5 * l } else { l };
            let inner: f64 = len[1..ne - 1].iter().sum();
            seg.rest_length = inner
                + half(seg.ends[0].is_some(), len[0])
                + half(seg.ends[1].is_some(), len[ne - 1]);
        }
    }

    /// `Σ_s L_s`.
    pub fn total_segment_rest_length(&self) -> f64 {
        self.segments.iter().map(|s| s.rest_length).sum()
    }

    /// The central joint (§4.8): closest to the centroid of the joint positions, ties → lowest.
    pub fn central_joint(&self) -> usize {
        let n = self.joints.len() as f64;
        let c = self.joints.iter().map(|j| j.position).sum::<V3>() / n;
        let mut best = (f64::INFINITY, 0);
        for (i, j) in self.joints.iter().enumerate() {
            let d = (j.position - c).norm_squared();
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }

    /// Smallest rest length among segments (`L_char`).
    pub fn min_segment_rest_length(&self) -> f64 {
        self.segments
            .iter()
            .map(|s| s.rest_length)
            .fold(f64::INFINITY, f64::min)
    }

    /// Largest centreline-vertex displacement induced by a DOF step `d` to first order (free
    /// vertices directly; terminal vertices through the joint Jacobian at the current state).
    pub fn vertex_displacement_norm(&self, d: &[f64]) -> f64 {
        let mut m = 0.0f64;
        for dl in &self.layout.segments {
            for v in dl.free_vertices() {
                let o = dl.vertex_dof(v, 0);
                m = m.max(V3::new(d[o], d[o + 1], d[o + 2]).norm());
            }
        }
        // Position rows of the terminal Jacobian do not involve the θ source frame, so any
        // frame will do here.
        let (ts, us, vs) = (V3::x(), V3::y(), V3::z());
        for seg in &self.segments {
            for end in seg.ends.iter().flatten() {
                let jd = joint_duals(&self.joints[end.joint]);
                let o = self.layout.joint_offset[end.joint];
                let td = terminal_derivatives(&jd, end, (&ts, &us, &vs));
                for v in 0..2 {
                    let mut disp = V3::zeros();
                    for c in 0..3 {
                        let row = &td.jac[3 * v + c];
                        disp[c] = (0..JOINT_COLS).map(|k| row[k] * d[o + k]).sum();
                    }
                    m = m.max(disp.norm());
                }
            }
        }
        m
    }

    /// Applies `x ↦ R x + t` to joints (positions, frames) and rods (positions, source and rest
    /// frames); the energy is invariant (for tests and alignment).
    pub fn apply_rigid_motion(
        &mut self,
        rotation: &Matrix3<f64>,
        translation: &V3,
    ) -> Result<(), LinkageError> {
        for j in &mut self.joints {
            j.position = rotation * j.position + translation;
            j.source_t = rotation * j.source_t;
            j.source_normal = rotation * j.source_normal;
            // ω is a rotation vector in world coordinates: it rotates like a vector.
            j.omega = rotation * j.omega;
        }
        for s in &mut self.segments {
            s.rod.apply_rigid_motion(rotation, translation);
        }
        self.dofs = self.gather_dofs();
        let x = self.dofs.clone();
        self.set_dofs(&x)
    }
}

/// `buf` cut at `offsets` (ascending, from 0 to `buf.len()`): one slice per segment.
fn split_by_offsets<'a>(buf: &'a mut [f64], offsets: &[usize]) -> Vec<&'a mut [f64]> {
    let mut out = Vec::with_capacity(offsets.len().saturating_sub(1));
    let mut rest = buf;
    for w in offsets.windows(2) {
        let (head, tail) = std::mem::take(&mut rest).split_at_mut(w[1] - w[0]);
        out.push(head);
        rest = tail;
    }
    out
}

/// The per-slot source lists of [`Linkage::sum_local_values`] (counting sort by slot, stable in
/// segment and entry order) as indices into the flat local-value buffer, and that buffer's
/// per-segment offsets.
#[allow(clippy::type_complexity)]
fn slot_sources_of(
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
fn segment_map(seg: &Segment, si: usize, layout: &DofLayout) -> SegmentMap {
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
fn pull_back_plan(m: &SegmentMap) -> PullBackPlan {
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
fn structural_entries(rod: &ElasticRod, m: &mut SegmentMap) -> Vec<(u32, u32)> {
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

#[cfg(test)]
pub(crate) mod tests;
