//! Newton equilibrium solver (docs/design/MATH.md §7): Hessian modification with a metric and the
//! τ/β shift schedule, negative-curvature steps, lower bounds with an active set, Armijo line
//! search with feasible-step clamping and gradient-descent fallbacks.
//!
//! [`NewtonSolver`] owns the symbolic factorisation and every workspace. It is meant to be kept
//! alive across the solves of one problem (a deployment continuation calls `solve` dozens of
//! times): the symbolic analysis is redone only when the Hessian pattern or the set of fixed
//! variables changes, and iterations do not allocate once the workspaces are sized.
//!
//! This file holds the loop and its phases; the concepts it drives are siblings: the active set
//! (`active_set.rs`), the Hessian modification (`shift.rs`, with the norm estimate in
//! `norm_estimate.rs`), negative-curvature steps (`negative_curvature.rs`) and the line search
//! (`line_search.rs`).

// `!(a > b)` is used on purpose throughout: it is also true when a value is NaN, which must
// count as failure (a NaN pivot, energy or tolerance). Index loops mirror the CSC formulas
// (col_ptr ranges) more clearly than iterator chains.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

use std::ops::ControlFlow;
use std::time::{Duration, Instant};

use super::problem::Problem;
use super::sparse::{
    CholeskyOptions, FactorKind, FillOrdering, SparseCholesky, SubPattern, SymmetricPattern,
};
use super::vector::{dot, norm2};

mod active_set;
mod eigen;
mod line_search;
mod negative_curvature;
mod norm_estimate;
mod options;
mod report;
mod shift;
#[cfg(test)]
mod tests;

pub use eigen::Eigenpair;
pub use options::{NewtonOptions, SolveError};
pub use report::{IterationInfo, NewtonReport, NewtonStatus, NewtonTimings};

#[cfg(test)]
use norm_estimate::lanczos_norm;
use shift::ShiftState;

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

/// State of the Newton loop carried from one iteration to the next.
struct LoopState {
    shift: ShiftState,
    /// Consecutive iterations with a gradient below the tolerance but a shifted factorisation.
    tiny_with_shift: usize,
    /// Consecutive gradient-descent fallback steps.
    consecutive_gd: usize,
    /// The gradient norm at which the last accepted step was taken, if that step was a
    /// full, unshifted Newton step (the quadratic regime).
    last_full_newton_from: Option<f64>,
}

/// One evaluated iterate: its index, energy and free gradient norm (after bound release).
struct Iterate {
    index: usize,
    energy: f64,
    gradient_norm: f64,
    /// Whether the free gradient norm is below the tolerance.
    tiny: bool,
}

/// The step the line search (or its fallback) accepted.
struct AcceptedStep {
    alpha: f64,
    new_energy: f64,
    negative_curvature: bool,
    gradient_descent: bool,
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
            factorisations: 0,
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
    pub fn factorise_free_hessian<P: Problem + ?Sized>(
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
        let mut shift = ShiftState::start(opts);
        let mut report_sink = NewtonReport {
            status: NewtonStatus::IterationLimit,
            iterations: 0,
            energy: 0.0,
            free_gradient_norm: 0.0,
            shifts: Vec::new(),
            factorisations: 0,
            gd_steps: 0,
            nc_steps: 0,
            active_bounds: 0,
            timings: NewtonTimings::default(),
        };
        match self.assemble_and_factor(problem, opts, &mut shift, &mut report_sink) {
            Ok(tau) => Ok(tau),
            Err(Stop::Error(e)) => Err(e),
            Err(Stop::Status(status)) => Err(SolveError::FactorisationFailed(status)),
        }
    }

    /// First-order sensitivity of the free variables to the fixed variable `column`:
    /// `out_f = −(H_ff + τ s M_ff)⁻¹ H_{f,column}` (docs/design/MATH.md §7.7 prediction), with the
    /// Hessian values and the factorisation of the last assembly (`τ` =
    /// [`NewtonSolver::last_shift`], 0 at a stable equilibrium). `out` is full-length; non-free
    /// entries are set to 0.
    ///
    /// A continuation calls this after a converged solve (or after
    /// [`NewtonSolver::factorise_free_hessian`]) and predicts `x_f += out_f · Δ`.
    pub fn first_order_sensitivity(
        &mut self,
        column: usize,
        out: &mut [f64],
    ) -> Result<(), SolveError> {
        let st = self.structure.as_ref().ok_or(SolveError::NoFactorisation)?;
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
    /// the last solve, or of [`NewtonSolver::factorise_free_hessian`]).
    ///
    /// `rhs` is a full-length vector (all variables); entries of fixed (and bound-active)
    /// variables are ignored and set to 0 on output.
    pub fn solve_with_last_factor(&mut self, rhs: &mut [f64]) -> Result<(), SolveError> {
        let st = self.structure.as_mut().ok_or(SolveError::NoFactorisation)?;
        if !st.chol.is_factored() || self.last_shift.is_none() {
            return Err(SolveError::NoFactorisation);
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
        let st = self.structure.as_ref().ok_or(SolveError::NoFactorisation)?;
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
        self.project_start_onto_bounds(problem)?;
        if m == 0 {
            return Ok(self.finish_all_fixed(problem, report));
        }
        let mut state = LoopState {
            shift: ShiftState::start(opts),
            tiny_with_shift: 0,
            consecutive_gd: 0,
            last_full_newton_from: None,
        };
        for k in 0..=opts.niter {
            let Some(it) =
                self.evaluate_iterate(problem, opts, report, k, state.last_full_newton_from)
            else {
                return Ok(NewtonStatus::InvalidState);
            };
            let factored_now =
                match self.convergence_test(problem, opts, report, &mut state, &it)? {
                    ControlFlow::Break(status) => return Ok(status),
                    ControlFlow::Continue(factored_now) => factored_now,
                };
            let tau =
                self.newton_direction(problem, opts, report, &mut state.shift, factored_now)?;
            let Some(step) =
                self.take_step(problem, opts, report, state.consecutive_gd, &it, tau)?
            else {
                return Ok(NewtonStatus::LineSearchFailed);
            };
            self.record_iteration(&it, tau, step, &mut state, report, observer);
        }
        Ok(NewtonStatus::IterationLimit)
    }

    /// The solve of a problem whose variables are all fixed: nothing to iterate, the status
    /// only says whether the energy there is finite.
    fn finish_all_fixed<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        report: &mut NewtonReport,
    ) -> NewtonStatus {
        report.energy = problem.energy();
        report.free_gradient_norm = 0.0;
        self.last_shift = Some(0.0);
        if report.energy.is_finite() {
            NewtonStatus::Converged
        } else {
            NewtonStatus::InvalidState
        }
    }

    /// Steps 1, 2 and 4 of an iteration: the frame callback, the energy and free gradient
    /// (without the Hessian where the solve will likely stop), the contraction of the last
    /// full Newton step, and bound release. Bound release comes before the convergence test,
    /// so that an active variable violating the KKT sign condition can never be reported as
    /// converged. `None` when the energy or gradient is not finite.
    fn evaluate_iterate<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        opts: &NewtonOptions,
        report: &mut NewtonReport,
        index: usize,
        last_full_newton_from: Option<f64>,
    ) -> Option<Iterate> {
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
            return None;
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
        Some(Iterate {
            index,
            energy: e,
            gradient_norm: gn,
            tiny: gn < opts.grad_tol,
        })
    }

    /// Step 3: convergence is a small gradient with an unshifted last factorisation; a small
    /// gradient with a shift for too long is under-constrained, and the last iteration stops
    /// at the limit. In the first iteration there is no previous factorisation: factor now to
    /// know (this keeps "0 iterations" at a stable equilibrium and rejects singular starts).
    /// Continues with the shift of a factorisation done here, if any.
    fn convergence_test<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        opts: &NewtonOptions,
        report: &mut NewtonReport,
        state: &mut LoopState,
        it: &Iterate,
    ) -> Result<ControlFlow<NewtonStatus, Option<f64>>, Stop> {
        let tiny = it.tiny;
        let mut factored_now: Option<f64> = None;
        if tiny && self.last_shift.is_none() {
            let tau = self.assemble_and_factor(problem, opts, &mut state.shift, report)?;
            factored_now = Some(tau);
        }
        if tiny {
            match self.last_shift {
                Some(0.0) => return Ok(ControlFlow::Break(NewtonStatus::Converged)),
                _ => {
                    state.tiny_with_shift += 1;
                    if state.tiny_with_shift >= opts.under_constrained_patience {
                        return Ok(ControlFlow::Break(NewtonStatus::UnderConstrained));
                    }
                }
            }
        } else {
            state.tiny_with_shift = 0;
        }
        if it.index == opts.niter {
            return Ok(ControlFlow::Break(if tiny {
                NewtonStatus::IndefiniteAtEnd
            } else {
                NewtonStatus::IterationLimit
            }));
        }
        Ok(ControlFlow::Continue(factored_now))
    }

    /// Steps 5 and 6: the reduced Hessian with its modified factorisation (unless the
    /// convergence test already factored at this iterate) and the Newton step `d_sub`.
    /// Returns the shift `τ`.
    fn newton_direction<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        opts: &NewtonOptions,
        report: &mut NewtonReport,
        shift: &mut ShiftState,
        factored_now: Option<f64>,
    ) -> Result<f64, Stop> {
        let tau = match factored_now {
            Some(t) => t,
            None => self.assemble_and_factor(problem, opts, shift, report)?,
        };
        let t0 = Instant::now();
        let ws = &mut self.ws;
        for (d, g) in ws.d_sub.iter_mut().zip(&ws.g_sub) {
            *d = -g;
        }
        let st = self.structure.as_mut().ok_or(SolveError::NoFactorisation)?;
        st.chol
            .solve_in_place(&mut ws.d_sub)
            .map_err(SolveError::from)?;
        report.timings.solve += t0.elapsed();
        Ok(tau)
    }

    /// Steps 7 and 8: the negative-curvature augmentation, then the line search with bounds
    /// and its gradient-descent fallback. `None` when no step is accepted above the gradient
    /// tolerance (a line-search failure); below it the point is kept with a zero step.
    fn take_step<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        opts: &NewtonOptions,
        report: &mut NewtonReport,
        consecutive_gd: usize,
        it: &Iterate,
        tau: f64,
    ) -> Result<Option<AcceptedStep>, Stop> {
        let (e, gn) = (it.energy, it.gradient_norm);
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
            None if it.tiny => {
                gd_step = false;
                nc = false;
                (0.0, e)
            }
            None => return Ok(None),
        };
        Ok(Some(AcceptedStep {
            alpha,
            new_energy: e_new,
            negative_curvature: nc,
            gradient_descent: gd_step,
        }))
    }

    /// Books an accepted step: the fallback and curvature counters, whether it was a full,
    /// unshifted Newton step (for the contraction), the report, the trace and the observer.
    fn record_iteration(
        &self,
        it: &Iterate,
        tau: f64,
        step: AcceptedStep,
        state: &mut LoopState,
        report: &mut NewtonReport,
        observer: &mut dyn FnMut(&IterationInfo),
    ) {
        let AcceptedStep {
            alpha,
            new_energy: e_new,
            negative_curvature: nc,
            gradient_descent: gd_step,
        } = step;
        let (k, e, gn) = (it.index, it.energy, it.gradient_norm);
        if gd_step {
            state.consecutive_gd += 1;
            report.gd_steps += 1;
        } else {
            state.consecutive_gd = 0;
        }
        if nc {
            report.nc_steps += 1;
        }
        state.last_full_newton_from = (alpha == 1.0 && tau == 0.0 && !nc && !gd_step).then_some(gn);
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
