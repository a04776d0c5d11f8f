//! Newton equilibrium solver (docs/design/MATH.md §7): Hessian modification with a metric and the
//! τ/β shift schedule, negative-curvature steps, lower bounds with an active set, Armijo line
//! search with feasible-step clamping and gradient-descent fallbacks.
//!
//! [`NewtonSolver`] owns the symbolic factorisation and every workspace. It is meant to be kept
//! alive across the solves of one problem (a deployment continuation calls `solve` dozens of
//! times): the symbolic analysis is redone only when the Hessian pattern or the set of fixed
//! variables changes, and iterations do not allocate once the workspaces are sized.

// `!(a > b)` is used on purpose throughout: it is also true when a value is NaN, which must
// count as failure (a NaN pivot, energy or tolerance). Index loops mirror the CSC formulas
// (col_ptr ranges) more clearly than iterator chains.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

use std::time::{Duration, Instant};

use super::problem::Problem;
use super::sparse::{
    CholeskyOptions, FactorKind, FillOrdering, SparseCholesky, SparseError, SubPattern,
    SymmetricPattern,
};

mod eigen;
mod options;
mod report;
#[cfg(test)]
mod tests;

pub use eigen::Eigenpair;
pub use options::{NewtonOptions, SolveError};
pub use report::{IterationInfo, NewtonReport, NewtonStatus, NewtonTimings};

/// Rayleigh quotients within this fraction of `s = ‖H‖/‖M‖` of zero are null modes (rigid
/// motions, round-off), not negative curvature: stepping along them cannot lower the energy.
const NC_NULL_REL: f64 = 1e-10;

/// A step on an indefinite Hessian is doubled at most this many times while the energy
/// decreases (up to 64× its Newton length).
const INDEFINITE_MAX_EXPANSIONS: usize = 6;

/// Symbolic data tied to one (pattern, fixed set) pair.
#[derive(Debug)]
struct Structure {
    full_pattern: SymmetricPattern,
    fixed_mask: Vec<bool>,
    sub: SubPattern,
    chol: SparseCholesky,
}

/// Reusable buffers (sized once per problem dimension).
#[derive(Debug, Default)]
struct Workspace {
    // Full-size vectors.
    x: Vec<f64>,
    x_trial: Vec<f64>,
    g: Vec<f64>,
    d_full: Vec<f64>,
    lb: Vec<f64>,
    active: Vec<bool>,
    h_full: Vec<f64>,
    m_full: Vec<f64>,
    // Reduced (free-variable) vectors.
    sub_active: Vec<bool>,
    g_sub: Vec<f64>,
    d_sub: Vec<f64>,
    v_sub: Vec<f64>,
    t1: Vec<f64>,
    t2: Vec<f64>,
    h_sub: Vec<f64>,
    m_sub: Vec<f64>,
    a_sub: Vec<f64>,
}

/// Per-solve state of the Hessian modification.
#[derive(Debug, Clone, Copy)]
struct ShiftState {
    beta: f64,
    beta_min: f64,
}

/// Newton solver owning the factorisation and workspaces (see the module docs).
#[derive(Debug, Default)]
pub struct NewtonSolver {
    structure: Option<Structure>,
    ws: Workspace,
    analyses: usize,
    last_shift: Option<f64>,
    /// `(s, trace(H) at the estimate)` of the last `‖H‖₂/‖M‖₂` estimate for this structure.
    norm_scale: Option<(f64, f64)>,
    /// Whether `ws.g` is the gradient at the problem's current state.
    gradient_current: bool,
    /// The last measured contraction `C = ‖g_{k+1}‖ / ‖g_k‖²` of a full, unshifted Newton
    /// step, kept across the solves of one problem (a continuation's solves are alike): it
    /// predicts whether the next iterate will be converged (see [`HESSIAN_SKIP_MARGIN`]).
    contraction: Option<f64>,
}

/// An iterate whose gradient norm is predicted (from the last contraction, `C‖g‖²`) below this
/// fraction of the tolerance is evaluated without the Hessian: the solve will likely stop
/// there. The prediction only decides what is computed when, never the iterates: a wrong guess
/// costs one more gradient pass (the Hessian pass then recomputes it), a right one saves the
/// Hessian (on linkages about 90 % of an evaluation: dome02 0.23 ms for the gradient pass
/// against 2.0 ms with the Hessian, `linkage::problem::iteration_costs`).
const HESSIAN_SKIP_MARGIN: f64 = 0.25;

/// Numerical failure inside an iteration that ends the solve with a status.
enum Stop {
    Status(NewtonStatus),
    Error(SolveError),
}

impl From<SolveError> for Stop {
    fn from(e: SolveError) -> Self {
        Stop::Error(e)
    }
}

fn norm2(v: &[f64]) -> f64 {
    v.iter().map(|a| a * a).sum::<f64>().sqrt()
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

impl NewtonSolver {
    /// An empty solver; structures are built on the first solve.
    pub fn new() -> Self {
        Self::default()
    }

    /// How many symbolic analyses this solver has performed (for reuse checks).
    pub fn symbolic_analyses(&self) -> usize {
        self.analyses
    }

    /// Shift `τ` of the current factorisation, if any.
    pub fn last_shift(&self) -> Option<f64> {
        self.last_shift
    }

    /// The full gradient at the state where the last solve stopped, when that solve evaluated
    /// it there (every stop except an all-fixed problem or an error). Saves a gradient pass to
    /// callers that need, e.g., the torque `∂E/∂ᾱ` at the equilibrium.
    pub fn final_gradient(&self) -> Option<&[f64]> {
        self.gradient_current.then_some(self.ws.g.as_slice())
    }

    /// Minimises `problem` over the variables not listed in `fixed`, starting at its current
    /// variables; the problem is left at the final state.
    pub fn solve<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        fixed: &[usize],
        opts: &NewtonOptions,
    ) -> Result<NewtonReport, SolveError> {
        self.solve_observed(problem, fixed, opts, &mut |_| {})
    }

    /// [`NewtonSolver::solve`] with an observer called after every accepted step.
    pub fn solve_observed<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        fixed: &[usize],
        opts: &NewtonOptions,
        observer: &mut dyn FnMut(&IterationInfo),
    ) -> Result<NewtonReport, SolveError> {
        let t_total = Instant::now();
        opts.validate()?;
        let mut report = NewtonReport {
            status: NewtonStatus::IterationLimit,
            iterations: 0,
            energy: f64::NAN,
            free_gradient_norm: f64::NAN,
            shifts: Vec::with_capacity(opts.niter + 1),
            factorizations: 0,
            gd_steps: 0,
            nc_steps: 0,
            active_bounds: 0,
            timings: NewtonTimings::default(),
        };
        report.timings.symbolic = self.prepare(problem, fixed)?;
        self.last_shift = None;
        self.gradient_current = false;
        let outcome = self.run(problem, opts, &mut report, observer);
        report.timings.total = t_total.elapsed();
        match outcome {
            Ok(status) | Err(Stop::Status(status)) => {
                report.status = status;
                report.active_bounds = self.ws.active.iter().filter(|&&a| a).count();
                Ok(report)
            }
            Err(Stop::Error(e)) => Err(e),
        }
    }

    /// Factorises the Hessian restricted to the free variables (all variables not in `fixed`,
    /// no bound-active set) at the problem's current state, with the usual shift schedule
    /// starting from `τ = 0`. Returns the shift used (0 when `H_ff` is positive definite).
    pub fn factorize_free_hessian<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        fixed: &[usize],
        opts: &NewtonOptions,
    ) -> Result<f64, SolveError> {
        opts.validate()?;
        self.prepare(problem, fixed)?;
        self.last_shift = None;
        self.ws.active.fill(false);
        self.ws.sub_active.fill(false);
        let mut shift = ShiftState {
            beta: opts.beta,
            beta_min: opts.beta.min(opts.beta_min),
        };
        let mut report_sink = NewtonReport {
            status: NewtonStatus::IterationLimit,
            iterations: 0,
            energy: 0.0,
            free_gradient_norm: 0.0,
            shifts: Vec::new(),
            factorizations: 0,
            gd_steps: 0,
            nc_steps: 0,
            active_bounds: 0,
            timings: NewtonTimings::default(),
        };
        match self.assemble_and_factor(problem, opts, &mut shift, &mut report_sink) {
            Ok(tau) => Ok(tau),
            Err(Stop::Error(e)) => Err(e),
            Err(Stop::Status(status)) => Err(SolveError::FactorizationFailed(status)),
        }
    }

    /// First-order sensitivity of the free variables to the fixed variable `column`:
    /// `out_f = −(H_ff + τ s M_ff)⁻¹ H_{f,column}` (docs/design/MATH.md §7.7 prediction), with the
    /// Hessian values and the factorisation of the last assembly (`τ` =
    /// [`NewtonSolver::last_shift`], 0 at a stable equilibrium). `out` is full-length; non-free
    /// entries are set to 0.
    ///
    /// A continuation calls this after a converged solve (or after
    /// [`NewtonSolver::factorize_free_hessian`]) and predicts `x_f += out_f · Δ`.
    pub fn first_order_sensitivity(
        &mut self,
        column: usize,
        out: &mut [f64],
    ) -> Result<(), SolveError> {
        let st = self.structure.as_ref().ok_or(SolveError::NoFactorization)?;
        let n = st.full_pattern.n();
        if column >= n {
            return Err(SolveError::FixedIndexOutOfRange { index: column, n });
        }
        if out.len() != n {
            return Err(SolveError::DimensionMismatch {
                what: "output of first_order_sensitivity",
                expected: n,
                got: out.len(),
            });
        }
        st.full_pattern.column(&self.ws.h_full, column, out);
        out.iter_mut().for_each(|v| *v = -*v);
        self.solve_with_last_factor(out)
    }

    /// Solves `(H_ff + τ s M_ff) x_f = rhs_f` with the current factorisation (the last one of
    /// the last solve, or of [`NewtonSolver::factorize_free_hessian`]).
    ///
    /// `rhs` is a full-length vector (all variables); entries of fixed (and bound-active)
    /// variables are ignored and set to 0 on output.
    pub fn solve_with_last_factor(&mut self, rhs: &mut [f64]) -> Result<(), SolveError> {
        let st = self.structure.as_mut().ok_or(SolveError::NoFactorization)?;
        if !st.chol.is_factored() || self.last_shift.is_none() {
            return Err(SolveError::NoFactorization);
        }
        let n = st.full_pattern.n();
        if rhs.len() != n {
            return Err(SolveError::DimensionMismatch {
                what: "rhs of solve_with_last_factor",
                expected: n,
                got: rhs.len(),
            });
        }
        let ws = &mut self.ws;
        st.sub.gather_vec(rhs, &mut ws.t1);
        for (v, &a) in ws.t1.iter_mut().zip(&ws.sub_active) {
            if a {
                *v = 0.0;
            }
        }
        st.chol.solve_in_place(&mut ws.t1)?;
        rhs.fill(0.0);
        st.sub.scatter_vec(&ws.t1, rhs);
        Ok(())
    }

    /// Builds (or reuses) the reduced pattern and its symbolic analysis; sizes workspaces.
    fn prepare<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        fixed: &[usize],
    ) -> Result<Duration, SolveError> {
        let n = problem.num_vars();
        let pattern = problem.hessian_pattern();
        if pattern.n() != n {
            return Err(SolveError::DimensionMismatch {
                what: "Hessian pattern dimension",
                expected: n,
                got: pattern.n(),
            });
        }
        if problem.vars().len() != n {
            return Err(SolveError::DimensionMismatch {
                what: "length of vars()",
                expected: n,
                got: problem.vars().len(),
            });
        }
        if let Some(lb) = problem.lower_bounds() {
            if lb.len() != n {
                return Err(SolveError::DimensionMismatch {
                    what: "length of lower_bounds()",
                    expected: n,
                    got: lb.len(),
                });
            }
        }
        let mut fixed_mask = vec![false; n];
        for &i in fixed {
            if i >= n {
                return Err(SolveError::FixedIndexOutOfRange { index: i, n });
            }
            fixed_mask[i] = true;
        }
        let reuse = self
            .structure
            .as_ref()
            .is_some_and(|s| s.fixed_mask == fixed_mask && s.full_pattern == *pattern);
        let mut t_sym = Duration::ZERO;
        if !reuse {
            let t0 = Instant::now();
            let keep: Vec<bool> = fixed_mask.iter().map(|&f| !f).collect();
            let sub = pattern.sub_pattern(&keep)?;
            let chol = SparseCholesky::analyze_with(
                sub.pattern(),
                &newton_cholesky_options(sub.pattern()),
            )?;
            self.structure = Some(Structure {
                full_pattern: pattern.clone(),
                fixed_mask,
                sub,
                chol,
            });
            self.analyses += 1;
            self.norm_scale = None;
            t_sym = t0.elapsed();
        }
        let st = self.structure.as_ref().ok_or(SolveError::NoFactorization)?;
        let m = st.sub.pattern().n();
        let nnz_full = st.full_pattern.nnz();
        let nnz_sub = st.sub.pattern().nnz();
        let ws = &mut self.ws;
        for v in [
            &mut ws.x,
            &mut ws.x_trial,
            &mut ws.g,
            &mut ws.d_full,
            &mut ws.lb,
        ] {
            v.resize(n, 0.0);
        }
        ws.active.resize(n, false);
        ws.h_full.resize(nnz_full, 0.0);
        ws.m_full.resize(nnz_full, 0.0);
        ws.sub_active.resize(m, false);
        for v in [
            &mut ws.g_sub,
            &mut ws.d_sub,
            &mut ws.v_sub,
            &mut ws.t1,
            &mut ws.t2,
        ] {
            v.resize(m, 0.0);
        }
        for v in [&mut ws.h_sub, &mut ws.m_sub, &mut ws.a_sub] {
            v.resize(nnz_sub, 0.0);
        }
        Ok(t_sym)
    }

    /// The Newton loop (docs/design/MATH.md §7.2). Returns the final status.
    fn run<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        opts: &NewtonOptions,
        report: &mut NewtonReport,
        observer: &mut dyn FnMut(&IterationInfo),
    ) -> Result<NewtonStatus, Stop> {
        let m = self.structure.as_ref().map_or(0, |s| s.sub.pattern().n());

        // Bounds: copy, project the start onto them and mark variables at a bound as active.
        {
            let ws = &mut self.ws;
            match problem.lower_bounds() {
                Some(lb) => ws.lb.copy_from_slice(lb),
                None => ws.lb.fill(f64::NEG_INFINITY),
            }
            ws.x.copy_from_slice(problem.vars());
        }
        let mut projected = false;
        {
            let st = self.structure.as_ref().ok_or(SolveError::NoFactorization)?;
            let ws = &mut self.ws;
            ws.active.fill(false);
            ws.sub_active.fill(false);
            for (k, &i) in st.sub.to_full().iter().enumerate() {
                if ws.x[i] <= ws.lb[i] {
                    projected |= ws.x[i] < ws.lb[i];
                    ws.x[i] = ws.lb[i];
                    ws.active[i] = true;
                    ws.sub_active[k] = true;
                }
            }
        }
        if projected {
            problem.set_vars(&self.ws.x);
        }

        if m == 0 {
            // Everything is fixed: nothing to solve.
            report.energy = problem.energy();
            report.free_gradient_norm = 0.0;
            self.last_shift = Some(0.0);
            return Ok(if report.energy.is_finite() {
                NewtonStatus::Converged
            } else {
                NewtonStatus::InvalidState
            });
        }

        let mut shift = ShiftState {
            beta: opts.beta,
            beta_min: opts.beta.min(opts.beta_min),
        };
        let mut tiny_with_shift = 0usize;
        let mut consecutive_gd = 0usize;
        // The gradient norm at which the last accepted step was taken, if that step was a
        // full, unshifted Newton step (the quadratic regime).
        let mut last_full_newton_from: Option<f64> = None;

        for k in 0..=opts.niter {
            // 1. Callback (source frames, rotation folding, closest points).
            let t0 = Instant::now();
            problem.begin_iteration();
            self.ws.x.copy_from_slice(problem.vars());
            report.timings.frame_updates += t0.elapsed();

            // 2. Energy and free gradient (without the Hessian where the solve will likely stop).
            let t0 = Instant::now();
            self.ws.g.fill(0.0);
            let expect_stop = !opts.hessian_at_stop
                && match (last_full_newton_from, self.contraction) {
                    (Some(g_prev), Some(c)) => {
                        c * g_prev * g_prev < HESSIAN_SKIP_MARGIN * opts.grad_tol
                    }
                    _ => false,
                };
            let e = if expect_stop {
                problem.energy_gradient_without_hessian(&mut self.ws.g)
            } else {
                problem.energy_gradient(&mut self.ws.g)
            };
            report.timings.evaluation += t0.elapsed();
            self.gradient_current = true;
            report.energy = e;
            if !e.is_finite() || self.ws.g.iter().any(|v| !v.is_finite()) {
                report.free_gradient_norm = f64::NAN;
                return Ok(NewtonStatus::InvalidState);
            }
            let mut gn = self.free_gradient();
            if let Some(g_prev) = last_full_newton_from {
                if g_prev > 0.0 && gn.is_finite() {
                    self.contraction = Some(gn / (g_prev * g_prev));
                }
            }

            // Bound release (our ordering: before the convergence test, so that an active
            // variable violating the KKT sign condition can never be reported as converged).
            if self.release_bounds(gn, opts) {
                gn = self.free_gradient();
            }
            report.free_gradient_norm = gn;

            // 3. Convergence: small gradient and an unshifted last factorisation. In the first
            // iteration there is no previous factorisation: factor now to know (this keeps
            // "0 iterations" at a stable equilibrium and rejects singular starts).
            let tiny = gn < opts.grad_tol;
            let mut factored_now: Option<f64> = None;
            if tiny && self.last_shift.is_none() {
                let tau = self.assemble_and_factor(problem, opts, &mut shift, report)?;
                factored_now = Some(tau);
            }
            if tiny {
                match self.last_shift {
                    Some(0.0) => return Ok(NewtonStatus::Converged),
                    _ => {
                        tiny_with_shift += 1;
                        if tiny_with_shift >= opts.under_constrained_patience {
                            return Ok(NewtonStatus::UnderConstrained);
                        }
                    }
                }
            } else {
                tiny_with_shift = 0;
            }
            if k == opts.niter {
                return Ok(if tiny {
                    NewtonStatus::IndefiniteAtEnd
                } else {
                    NewtonStatus::IterationLimit
                });
            }

            // 5./6. Reduced Hessian, modified factorisation, Newton step.
            let tau = match factored_now {
                Some(t) => t,
                None => self.assemble_and_factor(problem, opts, &mut shift, report)?,
            };
            {
                let t0 = Instant::now();
                let ws = &mut self.ws;
                for (d, g) in ws.d_sub.iter_mut().zip(&ws.g_sub) {
                    *d = -g;
                }
                let st = self.structure.as_mut().ok_or(SolveError::NoFactorization)?;
                st.chol
                    .solve_in_place(&mut ws.d_sub)
                    .map_err(SolveError::from)?;
                report.timings.solve += t0.elapsed();
            }

            // 7. Negative-curvature augmentation.
            let mut nc = false;
            if opts.negative_curvature && tau > 0.0 && gn < opts.nc_grad_factor * opts.grad_tol {
                let t0 = Instant::now();
                nc = self.add_negative_curvature(problem, opts)?;
                report.timings.solve += t0.elapsed();
            }

            // 8. Line search with bounds; gradient-descent fallbacks.
            let t0 = Instant::now();
            let mut gd_step = false;
            // On an indefinite Hessian (τ > 0) the step has no natural length along the
            // negative curvature (the quadratic model is unbounded below there): let it grow
            // while the energy keeps falling.
            let mut accepted =
                self.line_search(problem, e, opts, opts.grow_indefinite_steps && tau > 0.0);
            if accepted.is_none() && consecutive_gd < opts.gd_fallbacks {
                let ws = &mut self.ws;
                for (d, g) in ws.d_sub.iter_mut().zip(&ws.g_sub) {
                    *d = -g;
                }
                nc = false;
                gd_step = true;
                accepted = self.line_search(problem, e, opts, false);
            }
            report.timings.line_search += t0.elapsed();
            let (alpha, e_new) = match accepted {
                Some(step) => {
                    self.gradient_current = false;
                    step
                }
                // Below the gradient tolerance no descent is measurable in round-off (e.g.
                // E ≈ 0 at a relaxed but unpinned state): keep the point and let the
                // small-gradient-with-shift counter decide (UnderConstrained), instead of
                // calling a numerically converged state a line-search failure.
                None if tiny => {
                    gd_step = false;
                    nc = false;
                    (0.0, e)
                }
                None => return Ok(NewtonStatus::LineSearchFailed),
            };
            if gd_step {
                consecutive_gd += 1;
                report.gd_steps += 1;
            } else {
                consecutive_gd = 0;
            }
            if nc {
                report.nc_steps += 1;
            }
            last_full_newton_from = (alpha == 1.0 && tau == 0.0 && !nc && !gd_step).then_some(gn);
            report.iterations += 1;
            report.energy = e_new;
            tracing::trace!(
                iteration = k,
                energy = e,
                gradient = gn,
                tau,
                step = alpha,
                negative_curvature = nc,
                gradient_descent = gd_step,
                "newton iteration"
            );
            observer(&IterationInfo {
                iteration: k,
                energy: e,
                new_energy: e_new,
                free_gradient_norm: gn,
                tau,
                step_length: alpha,
                negative_curvature: nc,
                gradient_descent: gd_step,
                active_bounds: self.ws.active.iter().filter(|&&a| a).count(),
            });
        }
        Ok(NewtonStatus::IterationLimit)
    }

    /// Computes `g_sub` (free gradient with active variables zeroed) and returns its norm.
    fn free_gradient(&mut self) -> f64 {
        let Some(st) = self.structure.as_ref() else {
            return 0.0;
        };
        let ws = &mut self.ws;
        st.sub.gather_vec(&ws.g, &mut ws.g_sub);
        for (v, &a) in ws.g_sub.iter_mut().zip(&ws.sub_active) {
            if a {
                *v = 0.0;
            }
        }
        norm2(&ws.g_sub)
    }

    /// Releases active variables whose gradient points into the interior (§7.2 step 4).
    fn release_bounds(&mut self, gn: f64, opts: &NewtonOptions) -> bool {
        let Some(st) = self.structure.as_ref() else {
            return false;
        };
        let ws = &mut self.ws;
        let threshold = (opts.bound_release_factor * gn).max(opts.grad_tol);
        let mut any = false;
        for (k, &i) in st.sub.to_full().iter().enumerate() {
            if ws.sub_active[k] && -ws.g[i] > threshold {
                ws.sub_active[k] = false;
                ws.active[i] = false;
                any = true;
            }
        }
        any
    }

    /// Assembles the reduced Hessian and factors it, modified to `H + τ s M` with the shift
    /// schedule of §7.3 when it is not positive definite. Returns `τ`.
    ///
    /// The metric `M` and the scale `s = ‖H‖₂/‖M‖₂` are only needed once a shift is: they are
    /// assembled (and `s` estimated) lazily, on the first failed factorisation. Near a stable
    /// equilibrium, i.e. in most iterations of a deployment, neither is computed.
    fn assemble_and_factor<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        opts: &NewtonOptions,
        shift: &mut ShiftState,
        report: &mut NewtonReport,
    ) -> Result<f64, Stop> {
        let t0 = Instant::now();
        let st = self.structure.as_mut().ok_or(SolveError::NoFactorization)?;
        let ws = &mut self.ws;
        ws.h_full.fill(0.0);
        problem.hessian_values(&mut ws.h_full);
        st.sub.gather_values(&ws.h_full, &mut ws.h_sub);
        let sp = st.sub.pattern();
        if ws.h_sub.iter().any(|v| !v.is_finite()) {
            return Err(Stop::Status(NewtonStatus::InvalidState));
        }
        let any_active = ws.sub_active.iter().any(|&a| a);
        if any_active {
            // Active variables are decoupled with a unit diagonal (and no metric), so their
            // step component is exactly 0 while the pattern, and the symbolic analysis, stay.
            decouple_active(sp, &ws.sub_active, &mut ws.h_sub, 1.0);
        }
        // Whether `ws.m_sub` holds the metric at this state (assembled on the first shift).
        let mut metric_current = false;
        report.timings.assembly += t0.elapsed();

        // Shift schedule: τ = 0, then max(4τ, β) until the factorisation succeeds.
        let mut tau = 0.0_f64;
        let outcome = loop {
            if tau > 0.0 {
                if !metric_current {
                    let t1 = Instant::now();
                    ws.m_full.fill(0.0);
                    problem.metric_values(&mut ws.m_full);
                    st.sub.gather_values(&ws.m_full, &mut ws.m_sub);
                    if ws.m_sub.iter().any(|v| !v.is_finite()) {
                        return Err(Stop::Status(NewtonStatus::InvalidState));
                    }
                    if any_active {
                        decouple_active(sp, &ws.sub_active, &mut ws.m_sub, 0.0);
                    }
                    if ws.m_sub.iter().all(|&v| v == 0.0) {
                        // No metric supplied on the free variables: use the identity.
                        for k in 0..sp.n() {
                            if !ws.sub_active[k] {
                                ws.m_sub[sp.diag_slot(k)] = 1.0;
                            }
                        }
                    }
                    metric_current = true;
                    report.timings.assembly += t1.elapsed();
                    // Scale s = ‖H‖₂/‖M‖₂, re-estimated when trace(H) moved by more than the
                    // threshold since the last estimate (kept across the solves of one
                    // structure: a continuation's consecutive Hessians are alike).
                    if opts.hessian_scaled_beta {
                        let tr = sp.trace(&ws.h_sub);
                        let stale = match self.norm_scale {
                            None => true,
                            Some((_, t_est)) => {
                                (tr - t_est).abs() > opts.trace_change_reestimate * t_est.abs()
                            }
                        };
                        if stale {
                            let t2 = Instant::now();
                            let (mask, b1, b2, b3) =
                                (&ws.sub_active, &mut ws.t1, &mut ws.t2, &mut ws.v_sub);
                            let hn = lanczos_norm(sp, &ws.h_sub, mask, b1, b2, b3, opts);
                            let mn = lanczos_norm(sp, &ws.m_sub, mask, b1, b2, b3, opts);
                            let scale = if hn > 0.0 && mn > 0.0 { hn / mn } else { 1.0 };
                            self.norm_scale = Some((scale, tr));
                            report.timings.norm_estimates += t2.elapsed();
                        }
                    }
                }
                let ts = tau * shift_scale(self.norm_scale, opts);
                for ((a, h), mv) in ws.a_sub.iter_mut().zip(&ws.h_sub).zip(&ws.m_sub) {
                    *a = h + ts * mv;
                }
            }
            report.factorizations += 1;
            let t3 = Instant::now();
            let values = if tau == 0.0 { &ws.h_sub } else { &ws.a_sub };
            let result = st.chol.factorize(sp, values, opts.min_pivot_rel);
            report.timings.factorization += t3.elapsed();
            match result {
                Ok(()) => break Ok(tau),
                Err(SparseError::NotPositiveDefinite { .. }) => {
                    tau = (4.0 * tau).max(shift.beta);
                    if tau > opts.max_shift {
                        break Err(Stop::Status(NewtonStatus::ShiftOverflow));
                    }
                }
                Err(e) => break Err(Stop::Error(e.into())),
            }
        };
        let tau = outcome?;
        shift.beta = (tau / 2.0).max(shift.beta_min);
        self.last_shift = Some(tau);
        report.shifts.push(tau);
        Ok(tau)
    }

    /// Adds the scaled, downhill eigenvector of the smallest generalised eigenvalue of (H, M)
    /// to `d_sub` (§7.4). Returns whether a step was added.
    fn add_negative_curvature<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        opts: &NewtonOptions,
    ) -> Result<bool, SolveError> {
        let scale_s = shift_scale(self.norm_scale, opts);
        let l_char = problem.characteristic_length();
        if !(l_char > 0.0 && l_char.is_finite()) {
            return Ok(false);
        }
        let st = self.structure.as_mut().ok_or(SolveError::NoFactorization)?;
        let ws = &mut self.ws;
        let sp = st.sub.pattern();
        // Deterministic start vector, away from any particular eigenvector.
        for (k, v) in ws.v_sub.iter_mut().enumerate() {
            *v = if ws.sub_active[k] {
                0.0
            } else {
                1.0 + 0.5 * (1.7 * k as f64 + 0.3).sin()
            };
        }
        let mut lambda = f64::NAN;
        for _ in 0..opts.nc_max_iters {
            // Shift-invert step: v ← (H + τ s M)⁻¹ M v, then M-normalise.
            sp.sym_matvec(&ws.m_sub, &ws.v_sub, &mut ws.t1);
            st.chol.solve_in_place(&mut ws.t1)?;
            sp.sym_matvec(&ws.m_sub, &ws.t1, &mut ws.t2);
            let mnorm = dot(&ws.t1, &ws.t2).sqrt();
            if !(mnorm > 0.0 && mnorm.is_finite()) {
                return Ok(false);
            }
            for (v, t) in ws.v_sub.iter_mut().zip(&ws.t1) {
                *v = t / mnorm;
            }
            sp.sym_matvec(&ws.h_sub, &ws.v_sub, &mut ws.t2);
            let new_lambda = dot(&ws.v_sub, &ws.t2);
            let done = (new_lambda - lambda).abs() <= opts.nc_tol * new_lambda.abs();
            lambda = new_lambda;
            if done {
                break;
            }
        }
        if !(lambda < -NC_NULL_REL * scale_s) {
            return Ok(false);
        }
        if dot(&ws.v_sub, &ws.g_sub) > 0.0 {
            ws.v_sub.iter_mut().for_each(|v| *v = -*v);
        }
        ws.d_full.fill(0.0);
        st.sub.scatter_vec(&ws.v_sub, &mut ws.d_full);
        let disp = problem.displacement_norm(&ws.d_full);
        if !(disp > 0.0 && disp.is_finite()) {
            return Ok(false);
        }
        let scale = opts.nc_displacement * l_char / disp;
        for (d, v) in ws.d_sub.iter_mut().zip(&ws.v_sub) {
            *d += scale * v;
        }
        Ok(true)
    }

    /// Armijo backtracking along `d_sub` from the state `ws.x` with energy `e0` (§7.5).
    /// On success the problem is at the accepted point, clamped variables have entered the
    /// active set, and `(step, energy)` is returned; on failure the problem is restored.
    fn line_search<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        e0: f64,
        opts: &NewtonOptions,
        expand: bool,
    ) -> Option<(f64, f64)> {
        let st = self.structure.as_ref()?;
        let ws = &mut self.ws;
        let gd = dot(&ws.g_sub, &ws.d_sub);
        if !(gd <= 0.0) {
            return None;
        }
        ws.d_full.fill(0.0);
        st.sub.scatter_vec(&ws.d_sub, &mut ws.d_full);
        // Largest feasible step over free, inactive variables strictly inside their bound.
        let mut a_max = f64::INFINITY;
        for &i in st.sub.to_full() {
            let (d, x, lb) = (ws.d_full[i], ws.x[i], ws.lb[i]);
            if !ws.active[i] && d < 0.0 && lb.is_finite() && x > lb {
                a_max = a_max.min((lb - x) / d);
            }
        }
        let mut a = (2.0 * a_max).min(1.0);
        let trial = |ws: &mut Workspace, problem: &mut P, a: f64| -> f64 {
            for &i in st.sub.to_full() {
                ws.x_trial[i] = (ws.x[i] + a * ws.d_full[i]).max(ws.lb[i]);
            }
            for (i, &f) in st.fixed_mask.iter().enumerate() {
                if f {
                    ws.x_trial[i] = ws.x[i];
                }
            }
            problem.set_vars(&ws.x_trial);
            problem.energy()
        };
        for backtrack in 0..opts.max_backtracks {
            let mut e = trial(ws, problem, a);
            let armijo = e <= e0 + opts.armijo_c1 * a * gd;
            // Round-off regime: the predicted decrease is below the energy's resolution.
            let roundoff = (a * gd).abs() < 1e-8 * e0.abs() && e - e0 <= 1e-10 * e0.abs();
            if e.is_finite() && (armijo || roundoff) {
                if expand && backtrack == 0 {
                    // Double the step while the energy keeps decreasing (and bounds allow),
                    // then return to the best point.
                    let mut expansions = 0;
                    while expansions < INDEFINITE_MAX_EXPANSIONS && 2.0 * a <= a_max {
                        let e2 = trial(ws, problem, 2.0 * a);
                        if !(e2 < e) {
                            break;
                        }
                        a *= 2.0;
                        e = e2;
                        expansions += 1;
                    }
                    if expansions < INDEFINITE_MAX_EXPANSIONS && 2.0 * a <= a_max {
                        // The last trial was rejected: the problem is not at `a`.
                        let _ = trial(ws, problem, a);
                    }
                }
                for (k, &i) in st.sub.to_full().iter().enumerate() {
                    if !ws.active[i]
                        && ws.lb[i].is_finite()
                        && ws.x[i] + a * ws.d_full[i] <= ws.lb[i]
                    {
                        ws.active[i] = true;
                        ws.sub_active[k] = true;
                    }
                }
                return Some((a, e));
            }
            a *= 0.5;
        }
        problem.set_vars(&ws.x);
        None
    }
}

/// Below this many free variables faer's own simplicial/supernodal heuristic is kept.
const FORCE_SUPERNODAL_FROM: usize = 1000;

/// Factorisation options of the Newton solver. On linkage Hessians faer's heuristic picks the
/// simplicial kernel up to ~10⁴ variables, where the supernodal one is already about twice as
/// fast (dome02, n = 3281: 0.87 ms vs 1.75 ms per numeric factorisation; shell02, n = 5327:
/// 1.3 ms vs 2.3 ms; `linkage::problem::iteration_costs`).
fn newton_cholesky_options(pattern: &SymmetricPattern) -> CholeskyOptions {
    CholeskyOptions {
        ordering: FillOrdering::Amd,
        kind: if pattern.n() >= FORCE_SUPERNODAL_FROM {
            FactorKind::Supernodal
        } else {
            FactorKind::Auto
        },
        ..CholeskyOptions::default()
    }
}

/// The scale `s` of the metric shift from the last norm estimate `(s, trace)` (1 without
/// `hessian_scaled_beta` or before any estimate).
fn shift_scale(norm_scale: Option<(f64, f64)>, opts: &NewtonOptions) -> f64 {
    match norm_scale {
        Some((s, _)) if opts.hessian_scaled_beta => s,
        _ => 1.0,
    }
}

/// Decouples the bound-active variables in the reduced values: their rows and columns are
/// zeroed and their diagonal set to `diag`.
fn decouple_active(sp: &SymmetricPattern, active: &[bool], values: &mut [f64], diag: f64) {
    let (cp, ri) = (sp.col_ptr(), sp.row_idx());
    for c in 0..sp.n() {
        for s in cp[c]..cp[c + 1] {
            let r = ri[s];
            if active[r] || active[c] {
                values[s] = if r == c { diag } else { 0.0 };
            }
        }
    }
}

/// Largest-magnitude eigenvalue `‖A‖₂` of a symmetric matrix by Lanczos iteration; `mask`
/// marks rows excluded from the estimate. Stops when the extreme Ritz values change by less
/// than a tenth of `opts.norm_estimate_tol` (the margin keeps the *error*, not just the last
/// change, below the tolerance). Uses the three caller-owned vectors and no allocation.
fn lanczos_norm(
    sp: &SymmetricPattern,
    values: &[f64],
    mask: &[bool],
    buf_a: &mut [f64],
    buf_b: &mut [f64],
    buf_c: &mut [f64],
    opts: &NewtonOptions,
) -> f64 {
    const MAX_LANCZOS: usize = 64;
    let mut alphas = [0.0_f64; MAX_LANCZOS];
    let mut betas = [0.0_f64; MAX_LANCZOS];
    let (mut q_prev, mut q, mut w) = (buf_a, buf_b, buf_c);
    for (k, x) in q.iter_mut().enumerate() {
        *x = if mask[k] {
            0.0
        } else {
            1.0 + 0.5 * (0.9 * k as f64 + 0.1).cos()
        };
    }
    let nq = norm2(q);
    if nq == 0.0 {
        return 0.0;
    }
    q.iter_mut().for_each(|x| *x /= nq);
    q_prev.fill(0.0);
    let mut beta_prev = 0.0;
    let mut est = 0.0;
    for j in 0..MAX_LANCZOS {
        sp.sym_matvec(values, q, w);
        for (x, &m) in w.iter_mut().zip(mask) {
            if m {
                *x = 0.0;
            }
        }
        let alpha = dot(q, w);
        for ((x, &a), &b) in w.iter_mut().zip(q.iter()).zip(q_prev.iter()) {
            *x -= alpha * a + beta_prev * b;
        }
        let beta = norm2(w);
        alphas[j] = alpha;
        let new_est = tridiagonal_abs_max(&alphas[..=j], &betas[..j]);
        if !new_est.is_finite() {
            return est;
        }
        let converged = j > 0 && (new_est - est).abs() <= 0.1 * opts.norm_estimate_tol * new_est;
        est = new_est;
        if converged || !(beta > 1e-14 * est.max(f64::MIN_POSITIVE)) {
            break;
        }
        betas[j] = beta;
        std::mem::swap(&mut q_prev, &mut q);
        std::mem::swap(&mut q, &mut w);
        q.iter_mut().for_each(|x| *x /= beta);
        beta_prev = beta;
    }
    est
}

/// `max |λ|` of the symmetric tridiagonal matrix (diagonal `a`, off-diagonal `b`), by Sturm
/// bisection for the two extreme eigenvalues (no allocation).
fn tridiagonal_abs_max(a: &[f64], b: &[f64]) -> f64 {
    let k = a.len();
    // Number of eigenvalues below x (Sturm sequence of the LDLᵀ pivots of T − xI).
    let count_below = |x: f64| -> usize {
        let mut cnt = 0;
        let mut d = 1.0;
        for i in 0..k {
            let off = if i > 0 { b[i - 1] * b[i - 1] / d } else { 0.0 };
            d = a[i] - x - off;
            if d == 0.0 {
                d = -f64::EPSILON * (a[i].abs() + x.abs() + f64::MIN_POSITIVE);
            }
            if d < 0.0 {
                cnt += 1;
            }
        }
        cnt
    };
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..k {
        let r =
            if i > 0 { b[i - 1].abs() } else { 0.0 } + if i < b.len() { b[i].abs() } else { 0.0 };
        lo = lo.min(a[i] - r);
        hi = hi.max(a[i] + r);
    }
    let bisect = |target: usize| -> f64 {
        // Smallest x with count_below(x) ≥ target, i.e. the target-th eigenvalue (1-based).
        let (mut l, mut h) = (lo, hi);
        for _ in 0..200 {
            let mid = 0.5 * (l + h);
            if mid <= l || mid >= h {
                break;
            }
            if count_below(mid) >= target {
                h = mid;
            } else {
                l = mid;
            }
        }
        0.5 * (l + h)
    };
    let lmin = bisect(1);
    let lmax = bisect(k);
    lmin.abs().max(lmax.abs())
}
