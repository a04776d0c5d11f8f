//! The spline map `q → p(q)` of docs/design/MATH.md §1 and its exact sparse Jacobian `∂p/∂q`.
//!
//! Per curve: control points (§1.3) → uniform-parameter spline `U` and constant-speed spline `C`
//! (§1.5) → DER sample parameters (§1.6) → samples with straightened interior joint edges (§1.7)
//! → rest curvatures (§1.8) and 19-chord segment lengths on `U` (§1.9). The result `p` (§1.10)
//! is `[κ̄1 of vertices 1..S−1 of every segment ; L of every segment]` in segment order.
//!
//! The curve pipeline is written once, generic over [`Scalar`], and run on `f64` for values and
//! on forward-mode [`Dual`] numbers for the Jacobian (§1.13). Curves are independent (a curve's
//! block of `p` depends only on the joints and offsets of that curve), so they are evaluated in
//! parallel with rayon and assembled in curve order, which keeps results bit-identical for any
//! number of threads.

use rayon::prelude::*;
use thiserror::Error;

use crate::geom::network::{CurveNetwork, PlanarDesign};
use crate::geom::scalar::{Dual, Scalar};
use crate::geom::spline::{NaturalCubicSpline, SplineError};

mod copies;
#[cfg(test)]
mod tests;

/// Settings of the spline map.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SplineMapOptions {
    /// `S`: DER edges per rod segment (§0). At least 3, so every segment keeps `S − 2 ≥ 1`
    /// full steps (§1.6).
    pub subdivision: usize,
    /// `μ`: oversampling factor of the constant-speed reparametrisation (§1.5). At least 1.
    pub mult: usize,
}

impl SplineMapOptions {
    /// The range of `S` a layout accepts (at least 3, see above).
    pub const MIN_SUBDIVISION: usize = 3;
    pub const MAX_SUBDIVISION: usize = 1000;
    /// The largest `μ` a layout accepts.
    pub const MAX_MULT: usize = 1000;
}

impl Default for SplineMapOptions {
    /// The reference settings `S = 10`, `μ = 5`.
    fn default() -> Self {
        SplineMapOptions {
            subdivision: 10,
            mult: 5,
        }
    }
}

/// Why the spline map could not be built or evaluated.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SplineMapError {
    #[error("subdivision S = {0} is too small (need S ≥ 3)")]
    SubdivisionTooSmall(usize),
    #[error("mult must be at least 1")]
    ZeroMult,
    #[error("the network has no curves")]
    NoCurves,
    #[error("curve {curve} has {count} joint(s); a curve needs at least two")]
    TooFewJoints { curve: usize, count: usize },
    #[error("curve {curve} has {given} interior-control-point counts for {segments} segments")]
    ControlPointCount {
        curve: usize,
        given: usize,
        segments: usize,
    },
    #[error("curve {curve} names joint {joint}, but there are only {num_joints} joints")]
    JointOutOfRange {
        curve: usize,
        joint: usize,
        num_joints: usize,
    },
    #[error("design vector has {given} entries, the network needs n_q = {expected}")]
    DesignLength { given: usize, expected: usize },
    #[error("design vector entry {index} is not finite")]
    NonFinite { index: usize },
    #[error("curve {curve}, segment {segment}: its two joints coincide (zero-length chord)")]
    ZeroChord { curve: usize, segment: usize },
    #[error("curve {curve}: {what} {index} and {next} coincide", next = index + 1)]
    CoincidentPoints {
        curve: usize,
        /// Which point sequence (control points, U samples, DER samples, …).
        what: &'static str,
        index: usize,
    },
    #[error("curve {curve}, segment {segment}: zero arc-length parameter range")]
    DegenerateSegment { curve: usize, segment: usize },
    #[error("curve {curve}: the constant-speed spline has a zero tangent at joint sample {index}")]
    ZeroTangent { curve: usize, index: usize },
    #[error("curve {curve}: the DER polyline reverses direction at point {index} (cusp)")]
    Cusp { curve: usize, index: usize },
    #[error("curve {curve}: spline construction failed: {source}")]
    Spline {
        curve: usize,
        #[source]
        source: SplineError,
    },
}

/// Rest quantities of all segments (§1.8–§1.10).
#[derive(Clone, Debug, PartialEq)]
pub struct RestState {
    /// `κ̄1` at the interior vertices `1..S−1` of every segment: `S − 1` values per segment, in
    /// segment order.
    pub rest_kappa: Vec<f64>,
    /// Rest length between the joint centres of every segment (§1.9), in segment order.
    pub segment_rest_length: Vec<f64>,
}

impl RestState {
    /// `p = [rest_kappa ; segment_rest_length]` (§1.10).
    pub fn to_p(&self) -> Vec<f64> {
        let mut p = Vec::with_capacity(self.rest_kappa.len() + self.segment_rest_length.len());
        p.extend_from_slice(&self.rest_kappa);
        p.extend_from_slice(&self.segment_rest_length);
        p
    }
}

/// Everything the linkage builder needs from the spline stage (§1.8, §1.12 "our choice").
#[derive(Clone, Debug, PartialEq)]
pub struct SplineMapEvaluation {
    /// The rest state `p`.
    pub rest: RestState,
    /// Per segment (segment order) its rest polyline: the `S + 1` points `Y_{k(S−1)+v}` of
    /// §1.8, z = 0. Consecutive segments of a curve share their joint edge.
    pub segment_rest_polylines: Vec<Vec<[f64; 3]>>,
    /// Per curve the `N = m·S + 3` DER samples `X` after straightening (§1.7), z = 0. Joint `k`
    /// of the curve is sample `1 + k·S`.
    pub curve_samples: Vec<Vec<[f64; 3]>>,
}

/// Intermediate quantities of one curve, for inspection and tests.
#[derive(Clone, Debug, PartialEq)]
pub struct CurveInspection {
    /// Curve index.
    pub curve: usize,
    /// Control-point ids of the curve (`curves_with_cp[c]`, §1.3).
    pub control_point_ids: Vec<usize>,
    /// `J_k`: position of joint `k` in the control-point list.
    pub joint_positions_in_cp_list: Vec<usize>,
    /// Control-point positions in curve order (z = 0).
    pub control_points: Vec<[f64; 3]>,
    /// `sKnots = refinedS[::μ]`: arc parameter of each control point.
    pub s_knots: Vec<f64>,
    /// `refinedS`: knots `s_k` of the constant-speed spline `C`.
    pub refined_s: Vec<f64>,
    /// The `N` sample parameters σ (§1.6).
    pub sample_params: Vec<f64>,
    /// `X_i = C(σ_i)` before straightening.
    pub samples_before_straightening: Vec<[f64; 3]>,
    /// The samples after straightening the interior joint edges (§1.7).
    pub samples_after_straightening: Vec<[f64; 3]>,
    /// The `m(S−1)` rest curvatures of the curve (§1.8).
    pub rest_kappa: Vec<f64>,
    /// The `m` segment rest lengths (§1.9).
    pub segment_rest_length: Vec<f64>,
}

/// A sparse matrix in compressed sparse row form.
#[derive(Clone, Debug, PartialEq)]
pub struct SparseJacobian {
    /// Number of rows (entries of `p`).
    pub nrows: usize,
    /// Number of columns (entries of `q`).
    pub ncols: usize,
    /// Row `r` occupies `row_ptr[r]..row_ptr[r+1]` of `col_idx` / `values`.
    pub row_ptr: Vec<usize>,
    /// Column indices, strictly increasing within each row.
    pub col_idx: Vec<usize>,
    /// Entry values.
    pub values: Vec<f64>,
}

impl SparseJacobian {
    /// Number of stored entries.
    pub fn nnz(&self) -> usize {
        self.values.len()
    }

    /// Entry `(r, c)` (0 if not stored). Panics if `r` is out of range.
    pub fn get(&self, r: usize, c: usize) -> f64 {
        let (lo, hi) = (self.row_ptr[r], self.row_ptr[r + 1]);
        match self.col_idx[lo..hi].binary_search(&c) {
            Ok(k) => self.values[lo + k],
            Err(_) => 0.0,
        }
    }

    /// `y = J x`. Panics if `x.len() != ncols`.
    pub fn mul_vec(&self, x: &[f64]) -> Vec<f64> {
        assert_eq!(x.len(), self.ncols, "J·x: wrong vector length");
        (0..self.nrows)
            .map(|r| {
                let (lo, hi) = (self.row_ptr[r], self.row_ptr[r + 1]);
                self.col_idx[lo..hi]
                    .iter()
                    .zip(&self.values[lo..hi])
                    .map(|(&c, &v)| v * x[c])
                    .sum()
            })
            .collect()
    }

    /// `x = Jᵀ y` (the adjoint pull-back `dJ/dq = (∂p/∂q)ᵀ dJ/dp`). Panics if
    /// `y.len() != nrows`.
    pub fn transpose_mul_vec(&self, y: &[f64]) -> Vec<f64> {
        assert_eq!(y.len(), self.nrows, "Jᵀ·y: wrong vector length");
        let mut x = vec![0.0; self.ncols];
        for (r, &yr) in y.iter().enumerate() {
            for k in self.row_ptr[r]..self.row_ptr[r + 1] {
                x[self.col_idx[k]] += self.values[k] * yr;
            }
        }
        x
    }
}

/// How to build the control points of one segment: local indices of the joint coordinates and
/// of the offsets (into the curve's local variable vector).
#[derive(Clone, Debug)]
struct SegmentRecipe {
    start: [usize; 2],
    end: [usize; 2],
    /// Local indices of the segment's interior offsets, from start to end.
    offsets: Vec<usize>,
}

/// Precomputed layout of one curve.
#[derive(Clone, Debug)]
struct CurveLayout {
    /// Global q indices this curve depends on, strictly increasing (= CSR column pattern).
    local_vars: Vec<usize>,
    segments: Vec<SegmentRecipe>,
    /// Control-point ids in curve order.
    cp_ids: Vec<usize>,
    /// `J_k`.
    joint_pos: Vec<usize>,
    /// Index of the curve's first segment in the global segment order.
    first_segment: usize,
}

impl CurveLayout {
    fn num_segments(&self) -> usize {
        self.segments.len()
    }
}

/// Per-curve results of the generic pipeline.
struct CurveEval<T> {
    refined_s: Vec<T>,
    sigma: Vec<T>,
    /// Only filled when requested (inspection).
    samples_before: Vec<[T; 2]>,
    samples: Vec<[T; 2]>,
    kappa: Vec<T>,
    lengths: Vec<T>,
}

/// The spline map of a fixed curve network: precomputed layouts and Jacobian pattern.
#[derive(Clone, Debug)]
pub struct SplineMap {
    options: SplineMapOptions,
    num_joints: usize,
    num_q: usize,
    num_segments: usize,
    curves: Vec<CurveLayout>,
    /// CSR row pointers of `∂p/∂q` (the pattern does not depend on `q`).
    row_ptr: Vec<usize>,
    /// Curves recorded as rigid copies of others (see `copies`).
    copies: Vec<Option<copies::RigidCopy>>,
}

impl SplineMap {
    /// Builds the map for a network. Only the structure the map needs is checked (curve lengths,
    /// joint indices, control-point counts); the crossing rules of `CurveNetwork::validate` are
    /// not required here.
    pub fn new(network: &CurveNetwork, options: SplineMapOptions) -> Result<Self, SplineMapError> {
        if options.subdivision < 3 {
            return Err(SplineMapError::SubdivisionTooSmall(options.subdivision));
        }
        if options.mult == 0 {
            return Err(SplineMapError::ZeroMult);
        }
        if network.curves.is_empty() {
            return Err(SplineMapError::NoCurves);
        }
        let nj = network.num_joints;
        let mut curves = Vec::with_capacity(network.curves.len());
        let mut offset = 0; // running index into the offset block of q
        let mut first_segment = 0;
        for (c, curve) in network.curves.iter().enumerate() {
            let m = curve.num_segments();
            if curve.joints.len() < 2 {
                return Err(SplineMapError::TooFewJoints {
                    curve: c,
                    count: curve.joints.len(),
                });
            }
            if curve.interior_control_points.len() != m {
                return Err(SplineMapError::ControlPointCount {
                    curve: c,
                    given: curve.interior_control_points.len(),
                    segments: m,
                });
            }
            if let Some(&j) = curve.joints.iter().find(|&&j| j >= nj) {
                return Err(SplineMapError::JointOutOfRange {
                    curve: c,
                    joint: j,
                    num_joints: nj,
                });
            }
            // Global q indices: joint coordinates, then this curve's offsets. A closed curve
            // visits its first joint twice; dedupe so every q entry has one local slot.
            let mut globals: Vec<usize> = curve
                .joints
                .iter()
                .flat_map(|&j| [2 * j, 2 * j + 1])
                .collect();
            let n_off: usize = curve.interior_control_points.iter().sum();
            globals.extend((0..n_off).map(|i| 2 * nj + offset + i));
            globals.sort_unstable();
            globals.dedup();
            let local = |g: usize| globals.partition_point(|&x| x < g);

            let mut segments = Vec::with_capacity(m);
            let mut cp_ids = vec![curve.joints[0]];
            let mut joint_pos = vec![0];
            for k in 0..m {
                let (a, b) = (curve.joints[k], curve.joints[k + 1]);
                let n = curve.interior_control_points[k];
                let offsets = (0..n).map(|i| local(2 * nj + offset + i)).collect();
                cp_ids.extend((0..n).map(|i| nj + offset + i));
                cp_ids.push(b);
                joint_pos.push(cp_ids.len() - 1);
                segments.push(SegmentRecipe {
                    start: [local(2 * a), local(2 * a + 1)],
                    end: [local(2 * b), local(2 * b + 1)],
                    offsets,
                });
                offset += n;
            }
            curves.push(CurveLayout {
                local_vars: globals,
                segments,
                cp_ids,
                joint_pos,
                first_segment,
            });
            first_segment += m;
        }
        let num_segments = first_segment;
        let num_q = 2 * nj + offset;

        let mut map = SplineMap {
            options,
            num_joints: nj,
            num_q,
            num_segments,
            curves,
            row_ptr: Vec::new(),
            copies: Vec::new(),
        };
        // Row r of ∂p/∂q stores all local variables of its curve: the spline solve couples the
        // whole curve, so these blocks are dense, and a q-independent pattern lets callers
        // reuse it across iterations.
        let mut row_ptr = Vec::with_capacity(map.num_params() + 1);
        row_ptr.push(0);
        let mut acc = 0;
        for r in 0..map.num_params() {
            acc += map.curves[map.curve_of_row(r)].local_vars.len();
            row_ptr.push(acc);
        }
        map.row_ptr = row_ptr;
        Ok(map)
    }

    /// Builds the map for a design's network.
    pub fn for_design(
        design: &PlanarDesign,
        options: SplineMapOptions,
    ) -> Result<Self, SplineMapError> {
        Self::new(&design.network, options)
    }

    /// The options.
    pub fn options(&self) -> SplineMapOptions {
        self.options
    }

    /// `n_q = 2·nJ + M`.
    pub fn num_design_vars(&self) -> usize {
        self.num_q
    }

    /// Number of segments.
    pub fn num_segments(&self) -> usize {
        self.num_segments
    }

    /// `n_p = n_S·S` (`S − 1` curvatures plus one length per segment).
    pub fn num_params(&self) -> usize {
        self.num_segments * self.options.subdivision
    }

    /// Number of control points (joints plus interior control points).
    pub fn num_control_points(&self) -> usize {
        self.num_joints + (self.num_q - 2 * self.num_joints)
    }

    /// `curves_with_cp[c]`: the control-point ids of curve `c` in curve order (§1.3).
    pub fn curve_control_point_ids(&self, c: usize) -> &[usize] {
        &self.curves[c].cp_ids
    }

    /// `J_k` of curve `c`: the position of its joint `k` in its control-point list.
    pub fn curve_joint_positions(&self, c: usize) -> &[usize] {
        &self.curves[c].joint_pos
    }

    /// Rows of `p` that hold curve `c`'s rest curvatures (contiguous).
    pub fn kappa_rows(&self, c: usize) -> std::ops::Range<usize> {
        let k = self.options.subdivision - 1;
        let l = &self.curves[c];
        l.first_segment * k..(l.first_segment + l.num_segments()) * k
    }

    /// Rows of `p` that hold curve `c`'s segment lengths (contiguous).
    pub fn length_rows(&self, c: usize) -> std::ops::Range<usize> {
        let base = self.num_segments * (self.options.subdivision - 1);
        let l = &self.curves[c];
        base + l.first_segment..base + l.first_segment + l.num_segments()
    }

    fn curve_of_row(&self, r: usize) -> usize {
        let nk = self.num_segments * (self.options.subdivision - 1);
        let seg = if r < nk {
            r / (self.options.subdivision - 1)
        } else {
            r - nk
        };
        // Curves are ordered by first segment: the last curve starting at or before `seg`.
        self.curves.partition_point(|l| l.first_segment <= seg) - 1
    }

    fn check_q(&self, q: &[f64]) -> Result<(), SplineMapError> {
        if q.len() != self.num_q {
            return Err(SplineMapError::DesignLength {
                given: q.len(),
                expected: self.num_q,
            });
        }
        match q.iter().position(|v| !v.is_finite()) {
            Some(index) => Err(SplineMapError::NonFinite { index }),
            None => Ok(()),
        }
    }

    fn local_values(&self, c: usize, q: &[f64]) -> Vec<f64> {
        self.curves[c].local_vars.iter().map(|&g| q[g]).collect()
    }

    /// All control points (§1.3): joints first, then the interior control points in offset
    /// order; z = 0.
    pub fn control_points(&self, q: &[f64]) -> Result<Vec<[f64; 3]>, SplineMapError> {
        self.check_q(q)?;
        let mut out = vec![[0.0; 3]; self.num_control_points()];
        for j in 0..self.num_joints {
            out[j] = [q[2 * j], q[2 * j + 1], 0.0];
        }
        for (c, layout) in self.curves.iter().enumerate() {
            let z = self.local_values(c, q);
            let pts = curve_control_points(c, layout, &z)?;
            for (&id, p) in layout.cp_ids.iter().zip(&pts) {
                out[id] = [p[0], p[1], 0.0];
            }
        }
        Ok(out)
    }

    /// Evaluates the whole map: rest state plus the rest polylines and curve samples.
    pub fn evaluate(&self, q: &[f64]) -> Result<SplineMapEvaluation, SplineMapError> {
        self.check_q(q)?;
        let evals = self.per_curve(|c| {
            let z = self.local_values(c, q);
            self.run_curve(c, &z, false)
        })?;
        let s = self.options.subdivision;
        let mut rest_kappa = Vec::with_capacity(self.num_segments * (s - 1));
        let mut segment_rest_length = Vec::with_capacity(self.num_segments);
        let mut segment_rest_polylines = Vec::with_capacity(self.num_segments);
        let mut curve_samples = Vec::with_capacity(self.curves.len());
        for (layout, ev) in self.curves.iter().zip(&evals) {
            rest_kappa.extend_from_slice(&ev.kappa);
            segment_rest_length.extend_from_slice(&ev.lengths);
            let y = remove_joint_samples(&ev.samples, layout.num_segments(), s);
            for k in 0..layout.num_segments() {
                segment_rest_polylines.push(
                    y[k * (s - 1)..=k * (s - 1) + s]
                        .iter()
                        .map(|p| [p[0], p[1], 0.0])
                        .collect(),
                );
            }
            curve_samples.push(ev.samples.iter().map(|p| [p[0], p[1], 0.0]).collect());
        }
        Ok(SplineMapEvaluation {
            rest: RestState {
                rest_kappa,
                segment_rest_length,
            },
            segment_rest_polylines,
            curve_samples,
        })
    }

    /// The rest state `p(q)` split into curvatures and lengths.
    pub fn rest_state(&self, q: &[f64]) -> Result<RestState, SplineMapError> {
        self.check_q(q)?;
        let evals = self.per_curve(|c| {
            let z = self.local_values(c, q);
            self.run_curve(c, &z, false)
        })?;
        let mut rest_kappa = Vec::with_capacity(self.num_segments * (self.options.subdivision - 1));
        let mut segment_rest_length = Vec::with_capacity(self.num_segments);
        for ev in &evals {
            rest_kappa.extend_from_slice(&ev.kappa);
            segment_rest_length.extend_from_slice(&ev.lengths);
        }
        Ok(RestState {
            rest_kappa,
            segment_rest_length,
        })
    }

    /// `p(q)` (§1.10).
    pub fn p(&self, q: &[f64]) -> Result<Vec<f64>, SplineMapError> {
        Ok(self.rest_state(q)?.to_p())
    }

    /// The CSR pattern of `∂p/∂q` with zero values (independent of `q`).
    pub fn jacobian_pattern(&self) -> SparseJacobian {
        let nnz = *self.row_ptr.last().unwrap_or(&0);
        let mut col_idx = Vec::with_capacity(nnz);
        for r in 0..self.num_params() {
            col_idx.extend_from_slice(&self.curves[self.curve_of_row(r)].local_vars);
        }
        SparseJacobian {
            nrows: self.num_params(),
            ncols: self.num_q,
            row_ptr: self.row_ptr.clone(),
            col_idx,
            values: vec![0.0; nnz],
        }
    }

    /// `p(q)` and the exact Jacobian `∂p/∂q` (forward-mode duals per curve, §1.13).
    pub fn p_and_jacobian(&self, q: &[f64]) -> Result<(Vec<f64>, SparseJacobian), SplineMapError> {
        let mut jac = self.jacobian_pattern();
        let mut p = vec![0.0; self.num_params()];
        self.p_and_jacobian_into(q, &mut p, &mut jac.values)?;
        Ok((p, jac))
    }

    /// Like [`SplineMap::p_and_jacobian`], writing into `p` (length `n_p`) and into the values
    /// of a pattern from [`SplineMap::jacobian_pattern`], so repeated evaluations reuse them.
    /// Panics if a buffer has the wrong length (a programming error, not an input error).
    pub fn p_and_jacobian_into(
        &self,
        q: &[f64],
        p: &mut [f64],
        jac_values: &mut [f64],
    ) -> Result<(), SplineMapError> {
        self.check_q(q)?;
        assert_eq!(p.len(), self.num_params(), "p buffer has the wrong length");
        assert_eq!(
            jac_values.len(),
            *self.row_ptr.last().unwrap_or(&0),
            "Jacobian buffer does not match the pattern"
        );
        // Rigid copies take their source's values and turned Jacobian block.
        let copy_of: Vec<Option<&copies::RigidCopy>> =
            (0..self.curves.len()).map(|c| self.copy_at(c, q)).collect();
        let evaluated = self.per_curve(|c| match copy_of[c] {
            Some(_) => Ok(None),
            None => self.curve_jacobian(c, q).map(Some),
        })?;
        for (c, own) in evaluated.iter().enumerate() {
            let d = self.curves[c].local_vars.len();
            let (turned, computed);
            let source = copy_of[c].and_then(|copy| Some((copy, evaluated[copy.source].as_ref()?)));
            let (values, block) = match (own, source) {
                (Some((values, block)), _) => (values, block),
                (None, Some((copy, (values, block)))) => {
                    turned = Self::copy_block(copy, block, d);
                    (values, &turned)
                }
                // Not reached: a source is never a copy itself (detect_rigid_copies).
                (None, None) => {
                    computed = self.curve_jacobian(c, q)?;
                    (&computed.0, &computed.1)
                }
            };
            let rows = self.kappa_rows(c).chain(self.length_rows(c));
            for (i, r) in rows.enumerate() {
                p[r] = values[i];
                let start = self.row_ptr[r];
                jac_values[start..start + d].copy_from_slice(&block[i * d..(i + 1) * d]);
            }
        }
        Ok(())
    }

    /// All intermediate quantities of curve `c` (for tests and debugging).
    pub fn inspect_curve(&self, q: &[f64], c: usize) -> Result<CurveInspection, SplineMapError> {
        self.check_q(q)?;
        let layout = &self.curves[c];
        let z = self.local_values(c, q);
        let cps = curve_control_points(c, layout, &z)?;
        let ev = self.run_curve(c, &z, true)?;
        let mu = self.options.mult;
        let to3 = |v: &Vec<[f64; 2]>| v.iter().map(|p| [p[0], p[1], 0.0]).collect();
        Ok(CurveInspection {
            curve: c,
            control_point_ids: layout.cp_ids.clone(),
            joint_positions_in_cp_list: layout.joint_pos.clone(),
            control_points: to3(&cps),
            s_knots: ev.refined_s.iter().step_by(mu).copied().collect(),
            refined_s: ev.refined_s.clone(),
            sample_params: ev.sigma.clone(),
            samples_before_straightening: to3(&ev.samples_before),
            samples_after_straightening: to3(&ev.samples),
            rest_kappa: ev.kappa,
            segment_rest_length: ev.lengths,
        })
    }

    /// Runs `f` on every curve in parallel and returns the results in curve order; on failure
    /// the error of the lowest-numbered failing curve (deterministic).
    fn per_curve<R: Send>(
        &self,
        f: impl Fn(usize) -> Result<R, SplineMapError> + Sync + Send,
    ) -> Result<Vec<R>, SplineMapError> {
        let results: Vec<Result<R, SplineMapError>> =
            (0..self.curves.len()).into_par_iter().map(f).collect();
        results.into_iter().collect()
    }

    /// Values and the dense Jacobian block (rows = the curve's kappa rows then length rows,
    /// row-major over the curve's local variables) of curve `c`. The dual capacity is the
    /// smallest of 8/16/32 that fits the local dimension; larger curves are evaluated in
    /// chunks of 64 directions.
    fn curve_jacobian(&self, c: usize, q: &[f64]) -> Result<(Vec<f64>, Vec<f64>), SplineMapError> {
        match self.curves[c].local_vars.len() {
            0..=8 => self.curve_jacobian_n::<8>(c, q),
            9..=16 => self.curve_jacobian_n::<16>(c, q),
            17..=32 => self.curve_jacobian_n::<32>(c, q),
            _ => self.curve_jacobian_n::<64>(c, q),
        }
    }

    fn curve_jacobian_n<const N: usize>(
        &self,
        c: usize,
        q: &[f64],
    ) -> Result<(Vec<f64>, Vec<f64>), SplineMapError> {
        let layout = &self.curves[c];
        let d = layout.local_vars.len();
        let rows = layout.num_segments() * self.options.subdivision;
        let mut values = Vec::with_capacity(rows);
        let mut block = vec![0.0; rows * d];
        let mut z: Vec<Dual<N>> = Vec::with_capacity(d);
        for chunk in (0..d).step_by(N) {
            let width = N.min(d - chunk);
            z.clear();
            z.extend(layout.local_vars.iter().enumerate().map(|(i, &g)| {
                let slot = (chunk..chunk + width).contains(&i).then(|| i - chunk);
                Dual::variable(q[g], slot)
            }));
            let ev = self.run_curve(c, &z, false)?;
            for (i, v) in ev.kappa.iter().chain(&ev.lengths).enumerate() {
                if chunk == 0 {
                    values.push(v.re);
                }
                block[i * d + chunk..i * d + chunk + width].copy_from_slice(&v.eps[..width]);
            }
        }
        Ok((values, block))
    }

    /// The curve pipeline of §1.5–§1.9 on the local variables `z` of curve `c`.
    fn run_curve<T: Scalar>(
        &self,
        c: usize,
        z: &[T],
        keep_before: bool,
    ) -> Result<CurveEval<T>, SplineMapError> {
        let layout = &self.curves[c];
        let s_div = self.options.subdivision;
        let mu = self.options.mult;
        let m = layout.num_segments();
        let spline_err = |source| SplineMapError::Spline { curve: c, source };

        // §1.3 control points, §1.5 step 1: uniform-parameter spline U.
        let cps = curve_control_points(c, layout, z)?;
        let n = cps.len();
        let nm1 = (n - 1) as f64;
        let scale = polygon_length(&cps);
        for i in 0..n - 1 {
            if is_degenerate(dist(&cps[i], &cps[i + 1]).value(), scale) {
                return Err(SplineMapError::CoincidentPoints {
                    curve: c,
                    what: "control points",
                    index: i,
                });
            }
        }
        // Uniform parameters as i·(1/(n−1)) (numpy-linspace order, like the reference): only
        // round-off depends on it, but it decides the side of a knot a sample falls on (§1.4).
        let t_knots: Vec<T> = (0..n)
            .map(|i| T::from_f64(i as f64 * (1.0 / nm1)))
            .collect();
        let u = NaturalCubicSpline::new(&t_knots, &cps).map_err(spline_err)?;

        // §1.5 steps 2–4: oversample U, normalised cumulative chord lengths, spline C.
        let nq = (n - 1) * mu;
        let qs: Vec<[T; 2]> = (0..=nq)
            .map(|k| u.eval(T::from_f64(k as f64 * (1.0 / nq as f64))))
            .collect();
        let mut zeta = Vec::with_capacity(nq + 1);
        zeta.push(T::zero());
        for k in 0..nq {
            let l = dist(&qs[k], &qs[k + 1]);
            if is_degenerate(l.value(), scale) {
                return Err(SplineMapError::CoincidentPoints {
                    curve: c,
                    what: "oversamples of the uniform spline",
                    index: k,
                });
            }
            let prev = zeta[k];
            zeta.push(prev + l);
        }
        let total = zeta[nq];
        let refined_s: Vec<T> = zeta.iter().map(|&x| x / total).collect();
        let cs = NaturalCubicSpline::new(&refined_s, &qs).map_err(spline_err)?;

        // §1.6 sample parameters.
        let s_joint: Vec<T> = layout
            .joint_pos
            .iter()
            .map(|&j| refined_s[j * mu])
            .collect();
        let ell: Vec<T> = (0..m).map(|k| s_joint[k + 1] - s_joint[k]).collect();
        for (k, l) in ell.iter().enumerate() {
            if is_degenerate(l.value(), 1.0) {
                return Err(SplineMapError::DegenerateSegment {
                    curve: c,
                    segment: k,
                });
            }
        }
        let sigma = sample_parameters(&ell, s_div);

        // §1.7 sampling and straightening of interior joint edges.
        let mut samples: Vec<[T; 2]> = sigma.iter().map(|&t| cs.eval(t)).collect();
        let samples_before = if keep_before {
            samples.clone()
        } else {
            Vec::new()
        };
        for k in 1..m {
            let i = 1 + k * s_div;
            // Both chord lengths from the unmodified samples: joint edges of neighbouring
            // joints never share a sample because S ≥ 3.
            let half =
                (dist(&samples[i], &samples[i - 1]) + dist(&samples[i + 1], &samples[i])) * 0.5;
            let d = cs.derivative(sigma[i]);
            let dn = norm(&d);
            if is_degenerate(dn.value(), 0.0) {
                return Err(SplineMapError::ZeroTangent { curve: c, index: i });
            }
            let t = [d[0] / dn, d[1] / dn];
            let x = samples[i];
            samples[i - 1] = [x[0] - half * t[0], x[1] - half * t[1]];
            samples[i + 1] = [x[0] + half * t[0], x[1] + half * t[1]];
        }

        // §1.8 rest curvatures on the polyline without the joint samples.
        let y = remove_joint_samples(&samples, m, s_div);
        let mut kappa = Vec::with_capacity(m * (s_div - 1));
        let mut ta = unit_edge(c, &y, 0, scale)?;
        for r in 1..=m * (s_div - 1) {
            let tb = unit_edge(c, &y, r, scale)?;
            let denom = ta[0] * tb[0] + ta[1] * tb[1] + 1.0;
            // 1 + cos(turning angle) → 0 means a reversal; the curvature would blow up.
            if denom.value() <= 1e-12 {
                return Err(SplineMapError::Cusp { curve: c, index: r });
            }
            kappa.push((ta[0] * tb[1] - ta[1] * tb[0]) * 2.0 / denom);
            ta = tb;
        }

        // §1.9 segment lengths: 19 chords of U between the joints' uniform parameters.
        let mut lengths = Vec::with_capacity(m);
        for k in 0..m {
            let ta = t_knots[layout.joint_pos[k]].value();
            let tb = t_knots[layout.joint_pos[k + 1]].value();
            let step = (tb - ta) / 19.0;
            let mut prev = u.eval(T::from_f64(ta));
            let mut len = T::zero();
            for r in 1..=19 {
                let cur = u.eval(T::from_f64(ta + r as f64 * step));
                let l = dist(&prev, &cur);
                if is_degenerate(l.value(), scale) {
                    return Err(SplineMapError::CoincidentPoints {
                        curve: c,
                        what: "length samples of the uniform spline",
                        index: r - 1,
                    });
                }
                len += l;
                prev = cur;
            }
            lengths.push(len);
        }

        Ok(CurveEval {
            refined_s,
            sigma,
            samples_before,
            samples,
            kappa,
            lengths,
        })
    }
}

/// Control points of curve `c` in curve order (§1.3), from its local variables.
fn curve_control_points<T: Scalar>(
    c: usize,
    layout: &CurveLayout,
    z: &[T],
) -> Result<Vec<[T; 2]>, SplineMapError> {
    let mut pts = Vec::with_capacity(layout.cp_ids.len());
    for (k, seg) in layout.segments.iter().enumerate() {
        let a = [z[seg.start[0]], z[seg.start[1]]];
        let b = [z[seg.end[0]], z[seg.end[1]]];
        if k == 0 {
            pts.push(a);
        }
        let n = seg.offsets.len();
        if n > 0 {
            let len = dist(&a, &b);
            let scale = a[0].value().abs().max(a[1].value().abs()) + 1.0;
            if is_degenerate(len.value(), scale) {
                return Err(SplineMapError::ZeroChord {
                    curve: c,
                    segment: k,
                });
            }
            let tau = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
            let nu = [-tau[1], tau[0]];
            for (i, &o) in seg.offsets.iter().enumerate() {
                // λ_m = m·(1/(n+1)) rather than m/(n+1): the reference's evaluation order
                // (numpy linspace), which reproduces its control points bit for bit.
                let lam = (i + 1) as f64 * (1.0 / (n + 1) as f64);
                let o = z[o];
                pts.push([
                    a[0] * (1.0 - lam) + b[0] * lam + nu[0] * o,
                    a[1] * (1.0 - lam) + b[1] * lam + nu[1] * o,
                ]);
            }
        }
        pts.push(b);
    }
    Ok(pts)
}

/// The `N = m·S + 3` sample parameters of §1.6 from the segments' normalised arc lengths.
fn sample_parameters<T: Scalar>(ell: &[T], s_div: usize) -> Vec<T> {
    let m = ell.len();
    let sf = s_div as f64;
    // Half joint edges g_k for interior joints k = 1..m−1 (index k−1 here).
    let g: Vec<T> = (1..m)
        .map(|k| ell[k - 1].min_by_value(ell[k]) / (2.0 * (sf - 1.0)))
        .collect();
    let h: Vec<T> = if m == 1 {
        vec![ell[0] / (sf - 1.0)]
    } else {
        (0..m)
            .map(|k| {
                if k == 0 {
                    (ell[0] - g[0]) / (sf - 1.5)
                } else if k == m - 1 {
                    (ell[m - 1] - g[m - 2]) / (sf - 1.5)
                } else {
                    (ell[k] - g[k - 1] - g[k]) / (sf - 2.0)
                }
            })
            .collect()
    };
    // Cumulative sums of the step sequence, ŝ_0 = 0.
    let mut cum: Vec<T> = Vec::with_capacity(m * s_div + 1);
    let mut acc = T::zero();
    cum.push(acc);
    let mut push = |step: T| {
        acc += step;
        cum.push(acc);
    };
    push(h[0] * 0.5);
    for k in 0..m {
        if k > 0 {
            push(g[k - 1]);
            push(g[k - 1]);
        }
        for _ in 0..s_div - 2 {
            push(h[k]);
        }
    }
    push(h[m - 1] * 0.5);
    let last = acc;
    let hat: Vec<T> = cum.iter().map(|&x| x / last).collect();
    let ns = m * s_div;
    let mut sigma = Vec::with_capacity(ns + 3);
    sigma.push(-hat[1]);
    sigma.extend_from_slice(&hat);
    sigma.push(hat[ns] * 2.0 - hat[ns - 1]);
    sigma
}

/// The polyline `Y` of §1.8: the samples without the joint samples `1 + k·S`, `k = 0..m`.
fn remove_joint_samples<T: Copy>(x: &[[T; 2]], m: usize, s_div: usize) -> Vec<[T; 2]> {
    let mut y = Vec::with_capacity(m * (s_div - 1) + 2);
    for (i, p) in x.iter().enumerate() {
        let is_joint = i >= 1 && (i - 1) % s_div == 0 && (i - 1) / s_div <= m;
        if !is_joint {
            y.push(*p);
        }
    }
    y
}

/// `unit(Y_{r+1} − Y_r)`, rejecting coincident points.
fn unit_edge<T: Scalar>(
    c: usize,
    y: &[[T; 2]],
    r: usize,
    scale: f64,
) -> Result<[T; 2], SplineMapError> {
    let e = [y[r + 1][0] - y[r][0], y[r + 1][1] - y[r][1]];
    let l = norm(&e);
    if is_degenerate(l.value(), scale) {
        return Err(SplineMapError::CoincidentPoints {
            curve: c,
            what: "DER polyline points",
            index: r,
        });
    }
    Ok([e[0] / l, e[1] / l])
}

#[inline]
fn norm<T: Scalar>(v: &[T; 2]) -> T {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

#[inline]
fn dist<T: Scalar>(a: &[T; 2], b: &[T; 2]) -> T {
    norm(&[b[0] - a[0], b[1] - a[1]])
}

fn polygon_length<T: Scalar>(pts: &[[T; 2]]) -> f64 {
    pts.windows(2).map(|w| dist(&w[0], &w[1]).value()).sum()
}

/// A length is degenerate if it is not clearly positive relative to `scale` (also catches NaN).
/// 1e-14 is a few hundred ulps of the curve size: anything smaller is round-off, and a square
/// root there would give meaningless (or infinite) derivatives.
#[inline]
fn is_degenerate(len: f64, scale: f64) -> bool {
    // `is_finite` is false for NaN, so NaN lengths count as degenerate too.
    !len.is_finite() || len <= 1e-14 * scale
}
