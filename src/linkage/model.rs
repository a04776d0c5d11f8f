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
use std::sync::Arc;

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
mod structure;

pub use snapshot::LinkageSnapshot;

use kernels::*;
use structure::{LinkageStructure, RodDof, SegmentMap};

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

/// The state of a linkage: what Newton iterations change and a snapshot saves (joint frames
/// and variables, rod states with their source frames and rest quantities, the DOF vector).
/// [`Linkage::save_state`] is a plain clone of it.
#[derive(Clone, Debug)]
pub struct LinkageState {
    joints: Vec<JointState>,
    segments: Vec<Segment>,
    dofs: Vec<f64>,
}

/// The workspace of a linkage: per-segment scratch and caches that every evaluation reuses (no
/// allocation in the hot path). It holds nothing a restored state needs.
#[derive(Clone, Debug)]
struct LinkageWorkspace {
    work: Vec<SegmentWork>,
    joint_duals: Vec<JointDuals>,
    /// Whether `joint_duals` and every `SegmentWork::terminal` belong to the current state
    /// (joint variables and rod source frames). The gradient, Hessian and metric passes of one
    /// Newton iteration share them; `set_dofs` and source-frame updates invalidate them.
    terminal_current: bool,
    /// Every segment's local Hessian values at its `SegmentMap::entries`, one segment after the
    /// other, summed by `reduce`. One flat buffer: the slot sums read it by a single index
    /// (per-segment buffers cost a second, scattered load per value).
    local_vals: Vec<f64>,
}

/// A rod linkage in joint-angle variables: its shared structure, its state and its workspace.
#[derive(Clone, Debug)]
pub struct Linkage {
    structure: Arc<LinkageStructure>,
    state: LinkageState,
    workspace: LinkageWorkspace,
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
    /// Number of DOFs (joint-angle form).
    pub fn num_dofs(&self) -> usize {
        self.structure.layout.num_dofs
    }

    /// The DOF layout (§4.4).
    pub fn layout(&self) -> &DofLayout {
        &self.structure.layout
    }

    /// Current DOFs.
    pub fn dofs(&self) -> &[f64] {
        &self.state.dofs
    }

    /// Joints (state and frames).
    pub fn joints(&self) -> &[JointState] {
        &self.state.joints
    }

    /// Segments (rods and incidence).
    pub fn segments(&self) -> &[Segment] {
        &self.state.segments
    }

    /// Every segment's centreline vertices as coordinate arrays (the form the records,
    /// meshes and views write).
    pub fn centerline_polylines(&self) -> Vec<Vec<[f64; 3]>> {
        self.state
            .segments
            .iter()
            .map(|s| s.rod.positions().iter().map(|p| [p.x, p.y, p.z]).collect())
            .collect()
    }

    /// Section data.
    pub fn section(&self) -> &SectionData {
        &self.structure.section
    }

    /// `initial_min_rest_length` (bounds of §4.8).
    pub fn initial_min_rest_length(&self) -> f64 {
        self.structure.initial_min_rest_length
    }

    /// Fixed Hessian sparsity pattern (joint-angle variables).
    pub fn hessian_pattern(&self) -> &SymmetricPattern {
        &self.structure.pattern
    }

    /// Global slots of joint `j`'s 9 × 9 block (`[a][b]`, either order gives the same slot).
    pub fn joint_block_slots(&self, j: usize) -> &[[usize; JOINT_DOFS]; JOINT_DOFS] {
        &self.structure.joint_block_slots[j]
    }

    /// Moves to the DOF vector `x` (any ω): joint variables, free rod variables and the
    /// regenerated terminal edges (θ unwrapped against the rods' source angles).
    pub fn set_dofs(&mut self, x: &[f64]) -> Result<(), LinkageError> {
        check_len("linkage dofs", self.structure.layout.num_dofs, x.len())?;
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(LinkageError::NonFinite(i));
        }
        self.workspace.terminal_current = false;
        self.state.dofs.copy_from_slice(x);
        for (j, &o) in self
            .state
            .joints
            .iter_mut()
            .zip(&self.structure.layout.joint_offset)
        {
            j.position = V3::new(x[o], x[o + 1], x[o + 2]);
            j.omega = V3::new(x[o + 3], x[o + 4], x[o + 5]);
            j.alpha = x[o + 6];
            j.len_a = x[o + 7];
            j.len_b = x[o + 8];
        }
        let joints = &self.state.joints;
        let layout = &self.structure.layout;
        self.state
            .segments
            .par_iter_mut()
            .zip(self.workspace.work.par_iter_mut())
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
        self.state.clone()
    }

    /// Returns to a state [`Linkage::save_state`] saved from this linkage.
    pub fn restore_state(&mut self, state: &LinkageState) -> Result<(), LinkageError> {
        check_len(
            "linkage joints",
            self.state.joints.len(),
            state.joints.len(),
        )?;
        check_len(
            "linkage segments",
            self.state.segments.len(),
            state.segments.len(),
        )?;
        self.state.joints.clone_from(&state.joints);
        self.state.segments.clone_from(&state.segments);
        // Regenerates the terminal edges and the work buffers from the restored frames (the
        // same state, recomputed).
        self.set_dofs(&state.dofs)
    }

    /// Start of a Newton iteration (docs/design/MATH.md §2.10, §4.2): fold every joint rotation
    /// into its frame (ω → 0), regenerate the terminal edges, and update every rod's source frame.
    /// The energy is unchanged (to round-off); the DOF vector's ω entries become 0.
    pub fn begin_iteration(&mut self) -> Result<(), LinkageError> {
        for (j, &o) in self
            .state
            .joints
            .iter_mut()
            .zip(&self.structure.layout.joint_offset)
        {
            j.reset_rotation();
            self.state.dofs[o + 3..o + 6].fill(0.0);
        }
        let x = self.state.dofs.clone();
        self.set_dofs(&x)?;
        for s in &mut self.state.segments {
            s.rod.update_source_frame();
        }
        self.workspace.terminal_current = false;
        Ok(())
    }

    /// Energy split (rods + barrier) at the current state.
    pub fn energy_breakdown(&self) -> EnergyBreakdown {
        let parts: Vec<[f64; 3]> = self
            .state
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
            .state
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
        if self.workspace.terminal_current {
            return;
        }
        let joints = &self.state.joints;
        self.workspace
            .joint_duals
            .par_iter_mut()
            .zip(joints.par_iter())
            .for_each(|(d, j)| *d = joint_duals(j));
        let duals = &self.workspace.joint_duals;
        self.state
            .segments
            .par_iter()
            .zip(self.workspace.work.par_iter_mut())
            .for_each(|(seg, w)| compute_terminal(seg, w, duals));
        self.workspace.terminal_current = true;
    }

    /// Per-segment evaluation into the workspaces: rod gradient (and Hessian) mapped to local
    /// variables. `hessian`: also the local Hessian.
    fn evaluate_segments(&mut self, hessian: bool) {
        self.ensure_terminal_derivatives();
        let maps = &self.structure.maps;
        let mut vals = split_by_offsets(
            &mut self.workspace.local_vals,
            &self.structure.local_offsets,
        );
        self.state
            .segments
            .par_iter()
            .zip(self.workspace.work.par_iter_mut())
            .zip(maps.par_iter())
            .zip(vals.par_iter_mut())
            .for_each(|(((seg, w), m), v)| evaluate_segment(seg, w, v, m, hessian));
    }

    /// Energy and gradient (joint-angle variables) at the current state; `g` is overwritten.
    pub fn energy_gradient(&mut self, g: &mut [f64]) -> Result<f64, LinkageError> {
        check_len("gradient", self.structure.layout.num_dofs, g.len())?;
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
        check_len("gradient", self.structure.layout.num_dofs, g.len())?;
        check_len("hessian values", self.structure.pattern.nnz(), values.len())?;
        self.evaluate_segments(true);
        g.fill(0.0);
        Ok(self.reduce(g, Some(values)))
    }

    /// Overwrites `values` (pattern slots) with the sums of the segments' local values.
    fn sum_local_values(&self, values: &mut [f64]) {
        const CHUNK: usize = 1 << 14;
        let local = &self.workspace.local_vals;
        values
            .par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, chunk)| {
                for (i, v) in chunk.iter_mut().enumerate() {
                    let q = c * CHUNK + i;
                    let mut sum = 0.0;
                    for &k in &self.structure.slot_sources
                        [self.structure.slot_source_ptr[q]..self.structure.slot_source_ptr[q + 1]]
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
        for (w, m) in self.workspace.work.iter().zip(&self.structure.maps) {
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
        for (j, joint) in self.state.joints.iter().enumerate() {
            let (e, d, dd) = joint_angle_barrier(joint.alpha);
            energy.barrier += e;
            g[self.structure.layout.alpha_dof(j)] += d;
            if let Some(v) = values.as_deref_mut() {
                v[self.structure.joint_block_slots[j][6][6]] += dd;
            }
        }
        energy.total()
    }

    /// Lumped mass metric mapped to linkage variables, `Jᵀ M_rod J` (§2.9, §7.3), written into
    /// `values` (overwritten, Hessian pattern).
    pub fn mass_values(&mut self, values: &mut [f64]) -> Result<(), LinkageError> {
        check_len("mass values", self.structure.pattern.nnz(), values.len())?;
        self.ensure_terminal_derivatives();
        let maps = &self.structure.maps;
        let sec = self.structure.section;
        let mut vals = split_by_offsets(
            &mut self.workspace.local_vals,
            &self.structure.local_offsets,
        );
        self.state
            .segments
            .par_iter()
            .zip(self.workspace.work.par_iter_mut())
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
        self.state.joints.iter().map(|j| j.position).collect()
    }

    /// All rod centreline vertices (every segment's full polyline).
    pub fn centreline_points(&self) -> impl Iterator<Item = &V3> {
        self.state
            .segments
            .iter()
            .flat_map(|s| s.rod.positions().iter())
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
        for seg in &mut self.state.segments {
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
        self.state.segments.iter().map(|s| s.rest_length).sum()
    }

    /// The central joint (§4.8): closest to the centroid of the joint positions, ties → lowest.
    pub fn central_joint(&self) -> usize {
        let n = self.state.joints.len() as f64;
        let c = self.state.joints.iter().map(|j| j.position).sum::<V3>() / n;
        let mut best = (f64::INFINITY, 0);
        for (i, j) in self.state.joints.iter().enumerate() {
            let d = (j.position - c).norm_squared();
            if d < best.0 {
                best = (d, i);
            }
        }
        best.1
    }

    /// Smallest rest length among segments (`L_char`).
    pub fn min_segment_rest_length(&self) -> f64 {
        self.state
            .segments
            .iter()
            .map(|s| s.rest_length)
            .fold(f64::INFINITY, f64::min)
    }

    /// Largest centreline-vertex displacement induced by a DOF step `d` to first order (free
    /// vertices directly; terminal vertices through the joint Jacobian at the current state).
    pub fn vertex_displacement_norm(&self, d: &[f64]) -> f64 {
        let mut m = 0.0f64;
        for dl in &self.structure.layout.segments {
            for v in dl.free_vertices() {
                let o = dl.vertex_dof(v, 0);
                m = m.max(V3::new(d[o], d[o + 1], d[o + 2]).norm());
            }
        }
        // Position rows of the terminal Jacobian do not involve the θ source frame, so any
        // frame will do here.
        let (ts, us, vs) = (V3::x(), V3::y(), V3::z());
        for seg in &self.state.segments {
            for end in seg.ends.iter().flatten() {
                let jd = joint_duals(&self.state.joints[end.joint]);
                let o = self.structure.layout.joint_offset[end.joint];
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
        for j in &mut self.state.joints {
            j.position = rotation * j.position + translation;
            j.source_t = rotation * j.source_t;
            j.source_normal = rotation * j.source_normal;
            // ω is a rotation vector in world coordinates: it rotates like a vector.
            j.omega = rotation * j.omega;
        }
        for s in &mut self.state.segments {
            s.rod.apply_rigid_motion(rotation, translation);
        }
        self.state.dofs = self.gather_dofs();
        let x = self.state.dofs.clone();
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

#[cfg(test)]
pub(crate) mod tests;
