//! A single-rod [`Problem`] for the analytic validation cases (docs/design/VALIDATION.md §1): one
//! [`ElasticRod`] with selectable fixed DOFs (clamps, pinned ends, planar restriction), dead
//! loads (potential `−f·x`), a conservative planar end moment (potential `−M·ψ`, `ψ` the
//! unwrapped in-plane angle of the last edge) and prescribed end rotations / displacements
//! (fixed DOFs set to a value).
//!
//! The Hessian pattern is built once from the rod's stencils (plus the end-moment block); every
//! stencil owns a table of value slots in that pattern, so an assembly writes values directly
//! into the fixed CSC array (no triplets, no sorting, no allocation). The metric is the rod's
//! lumped mass (docs/design/MATH.md §2.9) and [`Problem::begin_iteration`] updates the source frame
//! (docs/design/MATH.md §2.10 rule 1) together with the unwrapping reference of the end-moment
//! angle.
//!
//! Clamp conventions (docs/design/VALIDATION.md §1.0): a clamp always fixes the two vertices of the
//! end edge and its material angle; the conventions differ in *where* that edge sits relative to
//! the clamp point, i.e. in the rest geometry, which [`straight_points`] builds.

use nalgebra::Vector3;
use thiserror::Error;

use super::der::{DerError, ElasticRod};
use crate::solve::{
    NewtonOptions, NewtonReport, NewtonSolver, Problem, SolveError, SparseCholesky, SparseError,
    SymmetricPattern,
};

type V3 = Vector3<f64>;

/// Upper-triangle entries of a symmetric 6×6 / 11×11 stencil block.
const STRETCH_UPPER: usize = 21;
const BEND_UPPER: usize = 66;

/// Errors of the rod harness.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum HarnessError {
    /// Invalid rod input or state.
    #[error(transparent)]
    Der(#[from] DerError),
    /// The Newton solver refused to start.
    #[error(transparent)]
    Solve(#[from] SolveError),
    /// Pattern or factorisation failure other than indefiniteness.
    #[error(transparent)]
    Sparse(#[from] SparseError),
    /// A vertex, edge or coordinate index is out of range.
    #[error("{what} index {index} out of range (size {size})")]
    IndexOutOfRange {
        /// What was indexed.
        what: &'static str,
        /// The index.
        index: usize,
        /// The valid size.
        size: usize,
    },
    /// A load, moment or prescribed value is NaN or infinite.
    #[error("non-finite {0}")]
    NonFinite(&'static str),
    /// The mass section data are not positive and finite.
    #[error("section mass data must be positive and finite")]
    InvalidMass,
    /// The Hessian has more stored entries than a 32-bit slot table can address.
    #[error("Hessian pattern too large for 32-bit slots ({0} entries)")]
    PatternTooLarge(usize),
}

/// Where the clamped first edge sits relative to the clamp point (docs/design/VALIDATION.md §1.0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ClampConvention {
    /// Clamp at vertex 0, first edge rigid: free length `N·l`, first-order accurate.
    A,
    /// First (rigid) edge centred on the clamp point: free length `(N − ½)·l`, second order.
    C,
}

/// Cross-section data of the lumped mass (docs/design/MATH.md §2.9): area and `(I11, I22)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SectionMass {
    /// Cross-section area `A`.
    pub area: f64,
    /// `∫y² dA`.
    pub i11: f64,
    /// `∫x² dA`.
    pub i22: f64,
}

impl SectionMass {
    /// Solid disc of radius `r`: `A = πr²`, `I11 = I22 = πr⁴/4`.
    pub fn disc(r: f64) -> Self {
        let a = std::f64::consts::PI * r * r;
        Self {
            area: a,
            i11: a * r * r / 4.0,
            i22: a * r * r / 4.0,
        }
    }
}

/// Vertices of a straight rod along +x with `n_edges` uniform edges such that the *free* length
/// (clamp point to tip) is `length` under the given clamp convention: convention A starts at
/// the origin with `l = L/N`; convention C has `l = L/(N − ½)` and the first edge centred on the
/// origin, so the tip vertex lies at `x = L`. Returns the points and the edge length.
pub fn straight_points(n_edges: usize, length: f64, clamp: ClampConvention) -> (Vec<V3>, f64) {
    let n = n_edges.max(1);
    let (l, x0) = match clamp {
        ClampConvention::A => (length / n as f64, 0.0),
        ClampConvention::C => {
            let l = length / (n as f64 - 0.5);
            (l, -0.5 * l)
        }
    };
    let pts = (0..=n)
        .map(|i| V3::new(x0 + i as f64 * l, 0.0, 0.0))
        .collect();
    (pts, l)
}

/// Stretching-stiffness factors of [`RodHarness::solve_stretch_continuation`] for rods with
/// `k_s = 10⁸·B/L²`: a first stage at `100·B/L²`, then ×100 per stage up to the true value.
pub const STRETCH_CONTINUATION: [f64; 4] = [1e-6, 1e-4, 1e-2, 1.0];

/// One rod with boundary conditions and conservative loads, exposed to the Newton solver.
#[derive(Debug, Clone)]
pub struct RodHarness {
    rod: ElasticRod,
    vars: Vec<f64>,
    fixed: Vec<bool>,
    /// Dead load per DOF (zero on angles), before `load_scale`.
    force: Vec<f64>,
    /// End moment about +z on the last edge, before `load_scale`.
    moment: f64,
    load_scale: f64,
    /// Unwrapping reference of the end-moment angle: the last edge's in-plane direction and
    /// angle at the source state.
    psi_src: f64,
    e_src: [f64; 2],
    pattern: SymmetricPattern,
    stretch_slots: Vec<[u32; STRETCH_UPPER]>,
    bend_slots: Vec<[u32; BEND_UPPER]>,
    /// Slots of the end-moment block: `(x_{n−1}, y_{n−1}, x_n, y_n)` upper triangle.
    moment_slots: [u32; 10],
    mass: Vec<f64>,
    char_len: f64,
    /// `false` after `set_vars` received a state the rod rejected (non-finite).
    valid: bool,
}

/// Local-to-global upper-triangle slot table of a stencil with DOFs `dofs`.
fn slot_table<const N: usize, const U: usize>(
    pattern: &SymmetricPattern,
    dofs: &[usize; N],
) -> Result<[u32; U], HarnessError> {
    let mut out = [0u32; U];
    let mut k = 0;
    for p in 0..N {
        for q in p..N {
            let s = pattern
                .slot(dofs[p], dofs[q])
                .ok_or(SparseError::IndexOutOfRange {
                    row: dofs[p],
                    col: dofs[q],
                    n: pattern.n(),
                })?;
            out[k] = u32::try_from(s).map_err(|_| HarnessError::PatternTooLarge(pattern.nnz()))?;
            k += 1;
        }
    }
    Ok(out)
}

impl RodHarness {
    /// Wraps `rod` (its current state is the start) with no fixed DOFs and no loads.
    pub fn new(rod: ElasticRod, mass: SectionMass) -> Result<Self, HarnessError> {
        let ok = |v: f64| v > 0.0 && v.is_finite();
        if !(ok(mass.area) && ok(mass.i11) && ok(mass.i22)) {
            return Err(HarnessError::InvalidMass);
        }
        let n = rod.num_dofs();
        let nv = rod.num_vertices();
        let ne = rod.num_edges();
        let stretch_dofs: Vec<[usize; 6]> = (0..ne)
            .map(|j| rod.stretch_stencil(j, false).dofs)
            .collect();
        let bend_dofs: Vec<[usize; 11]> = (1..nv - 1)
            .map(|i| rod.bend_twist_stencil(i, false).dofs)
            .collect();
        let moment_dofs = [
            3 * (nv - 2),
            3 * (nv - 2) + 1,
            3 * (nv - 1),
            3 * (nv - 1) + 1,
        ];
        // Only the upper-triangle pairs of every block (the pattern is symmetric): this halves
        // the one-time sort of the pattern construction.
        fn upper(d: &[usize]) -> impl Iterator<Item = (usize, usize)> + '_ {
            d.iter()
                .enumerate()
                .flat_map(move |(p, &a)| d[p..].iter().map(move |&b| (a, b)))
        }
        let mut entries = Vec::with_capacity(ne * 21 + (nv - 2) * 66 + 10);
        for d in &stretch_dofs {
            entries.extend(upper(d));
        }
        for d in &bend_dofs {
            entries.extend(upper(d));
        }
        entries.extend(upper(&moment_dofs));
        let pattern = SymmetricPattern::from_entries(n, entries)?;
        if u32::try_from(pattern.nnz()).is_err() {
            return Err(HarnessError::PatternTooLarge(pattern.nnz()));
        }
        let stretch_slots = stretch_dofs
            .iter()
            .map(|d| slot_table::<6, STRETCH_UPPER>(&pattern, d))
            .collect::<Result<Vec<_>, _>>()?;
        let bend_slots = bend_dofs
            .iter()
            .map(|d| slot_table::<11, BEND_UPPER>(&pattern, d))
            .collect::<Result<Vec<_>, _>>()?;
        let moment_slots = slot_table::<4, 10>(&pattern, &moment_dofs)?;
        let mass = rod.lumped_mass(mass.area, mass.i11, mass.i22);
        let char_len: f64 = rod.rest_lengths().iter().sum();
        let vars = rod.dofs();
        let mut h = Self {
            rod,
            vars,
            fixed: vec![false; n],
            force: vec![0.0; n],
            moment: 0.0,
            load_scale: 1.0,
            psi_src: 0.0,
            e_src: [1.0, 0.0],
            pattern,
            stretch_slots,
            bend_slots,
            moment_slots,
            mass,
            char_len,
            valid: true,
        };
        let e = h.last_edge_xy();
        h.psi_src = e[1].atan2(e[0]);
        h.e_src = e;
        Ok(h)
    }

    /// The wrapped rod (current state).
    pub fn rod(&self) -> &ElasticRod {
        &self.rod
    }

    /// Position of vertex `i`.
    pub fn vertex(&self, i: usize) -> Result<V3, HarnessError> {
        self.rod
            .positions()
            .get(i)
            .copied()
            .ok_or(HarnessError::IndexOutOfRange {
                what: "vertex",
                index: i,
                size: self.rod.num_vertices(),
            })
    }

    /// Position of the last vertex.
    pub fn tip(&self) -> V3 {
        let p = self.rod.positions();
        p[p.len() - 1]
    }

    fn check_vertex(&self, i: usize) -> Result<(), HarnessError> {
        let nv = self.rod.num_vertices();
        if i < nv {
            Ok(())
        } else {
            Err(HarnessError::IndexOutOfRange {
                what: "vertex",
                index: i,
                size: nv,
            })
        }
    }

    fn check_edge(&self, j: usize) -> Result<(), HarnessError> {
        let ne = self.rod.num_edges();
        if j < ne {
            Ok(())
        } else {
            Err(HarnessError::IndexOutOfRange {
                what: "edge",
                index: j,
                size: ne,
            })
        }
    }

    /// Fixes the coordinates of vertex `i` selected by `mask` at their current values.
    pub fn fix_vertex_coords(&mut self, i: usize, mask: [bool; 3]) -> Result<(), HarnessError> {
        self.check_vertex(i)?;
        for (k, &m) in mask.iter().enumerate() {
            if m {
                self.fixed[3 * i + k] = true;
            }
        }
        Ok(())
    }

    /// Fixes all three coordinates of vertex `i` (a pin, or half a clamp).
    pub fn fix_vertex(&mut self, i: usize) -> Result<(), HarnessError> {
        self.fix_vertex_coords(i, [true; 3])
    }

    /// Fixes the material angle of edge `j` at its current value.
    pub fn fix_theta(&mut self, j: usize) -> Result<(), HarnessError> {
        self.check_edge(j)?;
        let k = self.rod.theta_dof(j);
        self.fixed[k] = true;
        Ok(())
    }

    /// Clamps the first edge: vertices 0, 1 and `θ_0` fixed (both conventions; the convention
    /// is in the geometry, see [`straight_points`]).
    pub fn clamp_start(&mut self) -> Result<(), HarnessError> {
        self.fix_vertex(0)?;
        self.fix_vertex(1)?;
        self.fix_theta(0)
    }

    /// Clamps the last edge: its two vertices and its material angle fixed.
    pub fn clamp_end(&mut self) -> Result<(), HarnessError> {
        let nv = self.rod.num_vertices();
        self.fix_vertex(nv - 2)?;
        self.fix_vertex(nv - 1)?;
        self.fix_theta(nv - 2)
    }

    /// Restricts the rod to the xy-plane: every z coordinate and every material angle fixed.
    /// Legitimate for planar problems with a section symmetric about the plane, where the
    /// planar equilibrium is a stationary point of the 3D energy; it also removes out-of-plane
    /// instabilities from the stability test of the solver.
    pub fn fix_out_of_plane(&mut self) {
        let nv = self.rod.num_vertices();
        for i in 0..nv {
            self.fixed[3 * i + 2] = true;
        }
        for j in 0..self.rod.num_edges() {
            let k = self.rod.theta_dof(j);
            self.fixed[k] = true;
        }
    }

    /// Indices of the fixed DOFs (for [`NewtonSolver::solve`]).
    pub fn fixed_dofs(&self) -> Vec<usize> {
        (0..self.fixed.len()).filter(|&k| self.fixed[k]).collect()
    }

    /// Sets all variables (rod DOF order) at once, e.g. an analytic pre-buckling state; the
    /// source frame is then updated so that the Hessian is exact there.
    pub fn set_state(&mut self, dofs: &[f64]) -> Result<(), HarnessError> {
        self.rod.set_dofs(dofs)?;
        self.vars.copy_from_slice(dofs);
        self.valid = true;
        self.begin_iteration();
        Ok(())
    }

    /// Adds the dead load `f` on vertex `i` (potential `−f·x_i`).
    pub fn add_dead_load(&mut self, i: usize, f: V3) -> Result<(), HarnessError> {
        self.check_vertex(i)?;
        if !(f.x.is_finite() && f.y.is_finite() && f.z.is_finite()) {
            return Err(HarnessError::NonFinite("dead load"));
        }
        for k in 0..3 {
            self.force[3 * i + k] += f[k];
        }
        Ok(())
    }

    /// Sets the conservative end moment about +z on the last edge (potential `−M·ψ`).
    pub fn set_end_moment(&mut self, m: f64) -> Result<(), HarnessError> {
        if !m.is_finite() {
            return Err(HarnessError::NonFinite("end moment"));
        }
        self.moment = m;
        Ok(())
    }

    /// Removes all loads (dead loads and end moment).
    pub fn clear_loads(&mut self) {
        self.force.fill(0.0);
        self.moment = 0.0;
    }

    /// Multiplier applied to every load and the end moment (for load ramps).
    pub fn set_load_scale(&mut self, s: f64) -> Result<(), HarnessError> {
        if !s.is_finite() {
            return Err(HarnessError::NonFinite("load scale"));
        }
        self.load_scale = s;
        Ok(())
    }

    fn last_edge_xy(&self) -> [f64; 2] {
        let p = self.rod.positions();
        let n = p.len();
        let e = p[n - 1] - p[n - 2];
        [e.x, e.y]
    }

    /// Unwrapped in-plane angle `ψ` of the last edge: the source angle plus the signed rotation
    /// from the source direction, so it is continuous through whole turns as long as a single
    /// Newton iteration turns the edge by less than π.
    pub fn end_angle(&self) -> f64 {
        let e = self.last_edge_xy();
        let s = self.e_src;
        let cross = s[0] * e[1] - s[1] * e[0];
        let dot = s[0] * e[0] + s[1] * e[1];
        self.psi_src + cross.atan2(dot)
    }

    /// Total potential energy: elastic energy `− f·x − M ψ`.
    pub fn total_energy(&self) -> f64 {
        if !self.valid {
            return f64::NAN;
        }
        let work: f64 = self.force.iter().zip(&self.vars).map(|(f, x)| f * x).sum();
        self.rod.energy() - self.load_scale * (work + self.moment * self.end_angle())
    }

    /// Elastic energy plus the load potential, gradient (overwritten) and Hessian values
    /// (overwritten, in [`Problem::hessian_pattern`]) in one pass over the stencils. Exact at
    /// the source frame (call [`Problem::begin_iteration`] first).
    pub fn assemble(&self, grad: &mut [f64], hess: &mut [f64]) -> Result<f64, HarnessError> {
        let n = self.vars.len();
        if grad.len() != n {
            return Err(SolveError::DimensionMismatch {
                what: "gradient output of assemble",
                expected: n,
                got: grad.len(),
            }
            .into());
        }
        self.assemble_impl(Some(grad), hess)
    }

    /// Shared assembly: the gradient is accumulated only when requested (Hessian-only calls
    /// from the solver need no scratch vector).
    fn assemble_impl(
        &self,
        mut grad: Option<&mut [f64]>,
        hess: &mut [f64],
    ) -> Result<f64, HarnessError> {
        if hess.len() != self.pattern.nnz() {
            return Err(SolveError::DimensionMismatch {
                what: "Hessian output of assemble",
                expected: self.pattern.nnz(),
                got: hess.len(),
            }
            .into());
        }
        if let Some(g) = grad.as_deref_mut() {
            g.fill(0.0);
        }
        hess.fill(0.0);
        let rod = &self.rod;
        let mut energy = 0.0;
        for (j, slots) in self.stretch_slots.iter().enumerate() {
            let s = rod.stretch_stencil(j, true);
            energy += s.energy;
            if let Some(g) = grad.as_deref_mut() {
                for (q, &d) in s.dofs.iter().enumerate() {
                    g[d] += s.gradient[q];
                }
            }
            let mut k = 0;
            for p in 0..6 {
                for q in p..6 {
                    hess[slots[k] as usize] += s.hessian[(p, q)];
                    k += 1;
                }
            }
        }
        for (i, slots) in self.bend_slots.iter().enumerate() {
            let s = rod.bend_twist_stencil(i + 1, true);
            energy += s.bend_energy + s.twist_energy;
            if let Some(g) = grad.as_deref_mut() {
                for (q, &d) in s.dofs.iter().enumerate() {
                    g[d] += s.gradient[q];
                }
            }
            let mut k = 0;
            for p in 0..11 {
                for q in p..11 {
                    hess[slots[k] as usize] += s.hessian[(p, q)];
                    k += 1;
                }
            }
        }
        if rod.has_invalid_rest_lengths() {
            energy = f64::INFINITY;
        }
        let work = match grad {
            Some(g) => self.add_load_terms(Some(g), Some(hess)),
            None => self.add_load_terms(None, Some(hess)),
        };
        Ok(energy - work)
    }

    /// Adds the load gradient (and Hessian) and returns the load *work* `f·x + M ψ` (scaled).
    fn add_load_terms(&self, mut grad: Option<&mut [f64]>, hess: Option<&mut [f64]>) -> f64 {
        let s = self.load_scale;
        let mut work: f64 = self
            .force
            .iter()
            .zip(&self.vars)
            .map(|(f, x)| s * f * x)
            .sum();
        if let Some(g) = grad.as_deref_mut() {
            for (g, f) in g.iter_mut().zip(&self.force) {
                *g -= s * f;
            }
        }
        let m = s * self.moment;
        if m != 0.0 {
            let nv = self.rod.num_vertices();
            let e = self.last_edge_xy();
            let r2 = e[0] * e[0] + e[1] * e[1];
            // ∂ψ/∂e = (−e_y, e_x)/r²; e = x_n − x_{n−1}.
            let dpsi = [-e[1] / r2, e[0] / r2];
            let (a, b) = (3 * (nv - 2), 3 * (nv - 1));
            if let Some(g) = grad {
                for k in 0..2 {
                    g[a + k] += m * dpsi[k];
                    g[b + k] -= m * dpsi[k];
                }
            }
            work += m * self.end_angle();
            if let Some(h) = hess {
                // ∂²ψ/∂e² = [[2xy, y²−x²], [y²−x², −2xy]]/r⁴; the potential is −Mψ and the
                // vertex blocks are (+, −; −, +) copies of the edge block.
                let r4 = r2 * r2;
                let (x, y) = (e[0], e[1]);
                let he = [
                    [-m * 2.0 * x * y / r4, -m * (y * y - x * x) / r4],
                    [-m * (y * y - x * x) / r4, m * 2.0 * x * y / r4],
                ];
                // Local order (x_{n−1}, y_{n−1}, x_n, y_n).
                let mut k = 0;
                for p in 0..4 {
                    for q in p..4 {
                        let sign = if (p < 2) == (q < 2) { 1.0 } else { -1.0 };
                        h[self.moment_slots[k] as usize] += sign * he[p % 2][q % 2];
                        k += 1;
                    }
                }
            }
        }
        work
    }

    /// Solves for equilibrium from the current state with the current loads.
    pub fn solve(
        &mut self,
        solver: &mut NewtonSolver,
        opts: &NewtonOptions,
    ) -> Result<NewtonReport, HarnessError> {
        let fixed = self.fixed_dofs();
        Ok(solver.solve(self, &fixed, opts)?)
    }

    /// Solves with a continuation in the stretching stiffness: the rod's `k_s` is scaled by
    /// each factor of `schedule` in turn (the last factor should be 1; it is restored to the
    /// original value afterwards in any case), each stage starting from the previous solution.
    ///
    /// Why: with `k_s ≫ B/L²` (the inextensible references use `k_s = 10⁸·B/L²`) the energy is a
    /// narrow curved valley around the inextensible configurations. A Cartesian Newton step
    /// rotates edges without shortening them only to first order, so for rotations `α` the
    /// trial strain is `≈ α²/2` and the line search cuts the step to nearly nothing: a tip-loaded
    /// cantilever at `PL²/B = 1` (N = 50) needs ≈ 250 iterations from the straight rod. With a soft
    /// first stage (`k_s ≈ 100·B/L²`, a wide valley) and ×100 stiffening per stage, every stage
    /// starts inside Newton's quadratic basin ([`STRETCH_CONTINUATION`]).
    pub fn solve_stretch_continuation(
        &mut self,
        solver: &mut NewtonSolver,
        opts: &NewtonOptions,
        schedule: &[f64],
    ) -> Result<Vec<NewtonReport>, HarnessError> {
        let (ks, bend, twist) = {
            let (a, b, c) = self.rod.stiffnesses();
            (a.to_vec(), b.to_vec(), c.to_vec())
        };
        let mut reports = Vec::with_capacity(schedule.len());
        let mut scaled = ks.clone();
        let mut outcome = Ok(());
        for &f in schedule {
            if !(f > 0.0 && f.is_finite()) {
                outcome = Err(HarnessError::NonFinite("stretch continuation factor"));
                break;
            }
            for (s, k) in scaled.iter_mut().zip(&ks) {
                *s = k * f;
            }
            if let Err(e) = self.rod.set_stiffnesses(&scaled, &bend, &twist) {
                outcome = Err(e.into());
                break;
            }
            match self.solve(solver, opts) {
                Ok(r) => reports.push(r),
                Err(e) => {
                    outcome = Err(e);
                    break;
                }
            }
        }
        // Restore the true stiffness whatever happened.
        self.rod.set_stiffnesses(&ks, &bend, &twist)?;
        outcome.map(|()| reports)
    }

    /// Whether the Hessian restricted to the free DOFs is positive definite at the current
    /// state (after a source-frame update, so the Hessian is exact): a plain Cholesky with the
    /// positivity test only, no shift and no relative pivot threshold, so that the answer flips
    /// exactly where the smallest eigenvalue crosses zero (up to round-off).
    pub fn is_stable(&mut self) -> Result<bool, HarnessError> {
        self.begin_iteration();
        let keep: Vec<bool> = self.fixed.iter().map(|&f| !f).collect();
        let sub = self.pattern.sub_pattern(&keep)?;
        let mut full = vec![0.0; self.pattern.nnz()];
        self.hessian_values(&mut full);
        let mut vals = vec![0.0; sub.pattern().nnz()];
        sub.gather_values(&full, &mut vals);
        let mut chol = SparseCholesky::analyse(sub.pattern())?;
        match chol.factorise(sub.pattern(), &vals, 0.0) {
            Ok(()) => Ok(true),
            Err(SparseError::NotPositiveDefinite { .. }) => Ok(false),
            Err(e) => Err(e.into()),
        }
    }

    /// Norm of the gradient restricted to the free DOFs at the current state.
    pub fn free_gradient_norm(&mut self) -> f64 {
        let mut g = vec![0.0; self.vars.len()];
        self.gradient(&mut g);
        g.iter()
            .zip(&self.fixed)
            .filter(|(_, &f)| !f)
            .map(|(v, _)| v * v)
            .sum::<f64>()
            .sqrt()
    }
}

impl Problem for RodHarness {
    fn num_vars(&self) -> usize {
        self.vars.len()
    }

    fn vars(&self) -> &[f64] {
        &self.vars
    }

    fn set_vars(&mut self, x: &[f64]) {
        self.vars.copy_from_slice(x);
        // A non-finite trial point is rejected by the rod; report it as an invalid state
        // (NaN energy) so that the line search backtracks.
        self.valid = self.rod.set_dofs(x).is_ok();
    }

    fn begin_iteration(&mut self) {
        if !self.valid {
            return;
        }
        self.rod.update_source_frame();
        self.psi_src = self.end_angle();
        self.e_src = self.last_edge_xy();
    }

    fn energy(&mut self) -> f64 {
        self.total_energy()
    }

    fn gradient(&mut self, g: &mut [f64]) {
        if !self.valid || self.rod.gradient_into(g).is_err() {
            g.fill(f64::NAN);
            return;
        }
        self.add_load_terms(Some(g), None);
    }

    fn hessian_pattern(&self) -> &SymmetricPattern {
        &self.pattern
    }

    fn hessian_values(&mut self, values: &mut [f64]) {
        if !self.valid || self.assemble_impl(None, values).is_err() {
            values.fill(f64::NAN);
        }
    }

    fn metric_values(&mut self, values: &mut [f64]) {
        for (k, &m) in self.mass.iter().enumerate() {
            values[self.pattern.diag_slot(k)] = m;
        }
    }

    fn characteristic_length(&self) -> f64 {
        self.char_len
    }

    fn displacement_norm(&self, d: &[f64]) -> f64 {
        let np = 3 * self.rod.num_vertices();
        d[..np.min(d.len())].iter().fold(0.0, |m, v| m.max(v.abs()))
    }
}

#[cfg(test)]
mod tests;
