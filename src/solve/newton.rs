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

/// Errors that prevent a solve from starting (bad input), as opposed to numerical outcomes,
/// which are reported as a [`NewtonStatus`].
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SolveError {
    /// A vector or pattern has the wrong size.
    #[error("{what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// What was checked.
        what: &'static str,
        /// Expected size.
        expected: usize,
        /// Actual size.
        got: usize,
    },
    /// A fixed-variable index is out of range.
    #[error("fixed variable {index} out of range (n = {n})")]
    FixedIndexOutOfRange {
        /// The offending index.
        index: usize,
        /// Number of variables.
        n: usize,
    },
    /// An option has an invalid value.
    #[error("invalid Newton option {name}: {reason}")]
    InvalidOption {
        /// Option name.
        name: &'static str,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// `solve_with_last_factor` without a valid factorisation.
    #[error("no factorisation available: call factorize_free_hessian or solve first")]
    NoFactorization,
    /// The Hessian could not be factorised: the shift overflowed or the values were invalid.
    #[error("free Hessian could not be factorised ({0:?})")]
    FactorizationFailed(NewtonStatus),
    /// Failure inside the sparse layer other than "not positive definite".
    #[error(transparent)]
    Sparse(#[from] SparseError),
}

/// Solver parameters. Defaults are the reference Newton defaults of docs/design/MATH.md §7.8.
#[derive(Debug, Clone, PartialEq)]
pub struct NewtonOptions {
    /// Absolute tolerance on `‖g_free‖₂` (energy/length units; pitfall 11).
    pub grad_tol: f64,
    /// Maximum number of Newton iterations (steps).
    pub niter: usize,
    /// Initial persistent shift `β₀` of the Hessian modification.
    pub beta: f64,
    /// Floor of the persistent shift; the effective floor is `min(beta, beta_min)`.
    pub beta_min: f64,
    /// Scale the shift by `s = ‖H‖₂/‖M‖₂` ("hessianScaledBeta"); otherwise `s = 1`.
    pub hessian_scaled_beta: bool,
    /// Add a negative-curvature step near indefinite stationary points (§7.4).
    pub negative_curvature: bool,
    /// Armijo sufficient-decrease constant.
    pub armijo_c1: f64,
    /// Maximum number of trial points per line search.
    pub max_backtracks: usize,
    /// Maximum number of consecutive gradient-descent fallback steps.
    pub gd_fallbacks: usize,
    /// Abort threshold for the shift `τ` (§7.3: 10⁸⁰).
    pub max_shift: f64,
    /// Relative tolerance of the ‖H‖₂, ‖M‖₂ Lanczos estimates.
    pub norm_estimate_tol: f64,
    /// Re-estimate the norms when `trace(H)` changed by more than this fraction.
    pub trace_change_reestimate: f64,
    /// Maximum shift-invert iterations for the negative-curvature eigenvector.
    pub nc_max_iters: usize,
    /// Relative tolerance on the Rayleigh quotient of the shift-invert iteration.
    pub nc_tol: f64,
    /// The negative-curvature step is tried when `‖g_free‖ < nc_grad_factor·grad_tol`.
    pub nc_grad_factor: f64,
    /// Largest displacement of the negative-curvature step, relative to `L_char`.
    pub nc_displacement: f64,
    /// Release an active bound when `−g_i > bound_release_factor·‖g_free‖₂`.
    pub bound_release_factor: f64,
    /// Report `UnderConstrained` after this many consecutive iterations with
    /// `‖g_free‖ < grad_tol` whose last factorisation needed a shift.
    pub under_constrained_patience: usize,
    /// A Cholesky pivot `≤ min_pivot_rel·max diag` counts as a failed factorisation, so that an
    /// exactly singular Hessian (unpinned rigid motions) always needs a shift (pitfall 22,
    /// docs/design/VALIDATION.md §5) instead of "factoring" on round-off.
    pub min_pivot_rel: f64,
    /// Double a step taken on a shifted (indefinite) factorisation and accepted at full length,
    /// at most 6 times, while the energy keeps decreasing: along negative curvature the
    /// quadratic model gives the step no natural length (our choice, not the reference's).
    pub grow_indefinite_steps: bool,
}

impl Default for NewtonOptions {
    fn default() -> Self {
        Self {
            grad_tol: 2e-8,
            niter: 100,
            beta: 1e-8,
            beta_min: 1e-10,
            hessian_scaled_beta: true,
            negative_curvature: true,
            armijo_c1: 1e-2,
            max_backtracks: 25,
            gd_fallbacks: 3,
            max_shift: 1e80,
            norm_estimate_tol: 1e-2,
            trace_change_reestimate: 0.5,
            nc_max_iters: 8,
            nc_tol: 1e-6,
            nc_grad_factor: 100.0,
            nc_displacement: 1e-2,
            bound_release_factor: 10.0,
            under_constrained_patience: 5,
            min_pivot_rel: 1e-13,
            grow_indefinite_steps: true,
        }
    }
}

impl NewtonOptions {
    /// Checks that every option is in its valid range.
    pub fn validate(&self) -> Result<(), SolveError> {
        let bad = |name, reason| Err(SolveError::InvalidOption { name, reason });
        if !(self.grad_tol >= 0.0) {
            return bad("grad_tol", "must be >= 0");
        }
        if !(self.beta > 0.0 && self.beta.is_finite()) {
            return bad("beta", "must be finite and > 0");
        }
        if !(self.beta_min > 0.0) {
            return bad("beta_min", "must be > 0");
        }
        if !(self.armijo_c1 > 0.0 && self.armijo_c1 < 1.0) {
            return bad("armijo_c1", "must lie in (0, 1)");
        }
        if self.max_backtracks == 0 {
            return bad("max_backtracks", "must be >= 1");
        }
        if !(self.max_shift > self.beta) {
            return bad("max_shift", "must exceed beta");
        }
        if !(self.norm_estimate_tol > 0.0) {
            return bad("norm_estimate_tol", "must be > 0");
        }
        if !(self.trace_change_reestimate >= 0.0) {
            return bad("trace_change_reestimate", "must be >= 0");
        }
        if !(self.nc_tol > 0.0 && self.nc_displacement > 0.0 && self.nc_grad_factor >= 0.0) {
            return bad("nc_*", "tolerances and displacement must be > 0");
        }
        if !(self.bound_release_factor >= 0.0) {
            return bad("bound_release_factor", "must be >= 0");
        }
        if self.under_constrained_patience == 0 {
            return bad("under_constrained_patience", "must be >= 1");
        }
        if !(self.min_pivot_rel >= 0.0 && self.min_pivot_rel < 1.0) {
            return bad("min_pivot_rel", "must lie in [0, 1)");
        }
        Ok(())
    }
}

/// Outcome of a Newton solve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum NewtonStatus {
    /// `‖g_free‖ < grad_tol` and the last factorisation needed no shift.
    Converged,
    /// `niter` steps without reaching the gradient tolerance.
    IterationLimit,
    /// `niter` reached with a small gradient, but the Hessian was still indefinite/singular.
    IndefiniteAtEnd,
    /// Newton line search and gradient-descent fallbacks all failed.
    LineSearchFailed,
    /// The shift `τ` exceeded `max_shift` (e.g. NaN Hessian, or a hopeless indefiniteness).
    ShiftOverflow,
    /// A small gradient with a shift needed repeatedly: a null space the fixed variables do not
    /// remove (unpinned rigid motions, disconnected parts). Never reported as convergence.
    UnderConstrained,
    /// The current (accepted) state has a non-finite energy, gradient or Hessian.
    InvalidState,
}

/// Wall-clock time spent in the phases of a solve.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct NewtonTimings {
    /// Hessian and metric evaluation, reduction and active-set decoupling.
    pub assembly: Duration,
    /// Numeric factorisations (including failed attempts).
    pub factorization: Duration,
    /// Triangular solves (Newton step and shift-invert iterations).
    pub solve: Duration,
    /// Line searches (energy evaluations at trial points).
    pub line_search: Duration,
    /// ‖H‖₂ / ‖M‖₂ estimates.
    pub norm_estimates: Duration,
    /// Symbolic analysis (only when the pattern or the fixed set changed).
    pub symbolic: Duration,
    /// Whole solve.
    pub total: Duration,
}

/// Result of [`NewtonSolver::solve`].
#[derive(Debug, Clone, PartialEq)]
pub struct NewtonReport {
    /// Outcome.
    pub status: NewtonStatus,
    /// Number of accepted steps.
    pub iterations: usize,
    /// Energy of the final state.
    pub energy: f64,
    /// `‖g_free‖₂` of the final state (fixed and bound-active variables excluded).
    pub free_gradient_norm: f64,
    /// Shift `τ` of every successful factorisation, in order (0 = unmodified Hessian).
    pub shifts: Vec<f64>,
    /// Number of numeric factorisation attempts (failed ones included).
    pub factorizations: usize,
    /// Number of accepted gradient-descent fallback steps.
    pub gd_steps: usize,
    /// Number of steps that included a negative-curvature direction.
    pub nc_steps: usize,
    /// Number of variables in the active bound set at the end.
    pub active_bounds: usize,
    /// Timings.
    pub timings: NewtonTimings,
}

impl NewtonReport {
    /// Whether the solve converged.
    pub fn converged(&self) -> bool {
        self.status == NewtonStatus::Converged
    }
}

/// What an observer sees after every accepted step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IterationInfo {
    /// 0-based iteration index.
    pub iteration: usize,
    /// Energy before the step.
    pub energy: f64,
    /// Energy after the step.
    pub new_energy: f64,
    /// `‖g_free‖₂` before the step.
    pub free_gradient_norm: f64,
    /// Shift `τ` of this iteration's factorisation.
    pub tau: f64,
    /// Accepted step length.
    pub step_length: f64,
    /// Whether a negative-curvature direction was added.
    pub negative_curvature: bool,
    /// Whether the step is a gradient-descent fallback.
    pub gradient_descent: bool,
    /// Size of the active bound set after the step.
    pub active_bounds: usize,
}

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
}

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

        for k in 0..=opts.niter {
            // 1. Callback (source frames, rotation folding, closest points).
            problem.begin_iteration();
            self.ws.x.copy_from_slice(problem.vars());

            // 2. Energy and free gradient.
            self.ws.g.fill(0.0);
            let e = problem.energy_gradient(&mut self.ws.g);
            self.gradient_current = true;
            report.energy = e;
            if !e.is_finite() || self.ws.g.iter().any(|v| !v.is_finite()) {
                report.free_gradient_norm = f64::NAN;
                return Ok(NewtonStatus::InvalidState);
            }
            let mut gn = self.free_gradient();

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

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};

    type EnergyFn = Box<dyn Fn(&[f64]) -> f64>;
    type GradFn = Box<dyn Fn(&[f64], &mut [f64])>;
    /// Calls the sink with (i, j, value) for each unordered Hessian pair (i ≤ j) once.
    type HessFn = Box<dyn Fn(&[f64], &mut dyn FnMut(usize, usize, f64))>;

    /// A synthetic problem defined by closures, with an identity (or absent) metric.
    struct TestProblem {
        x: Vec<f64>,
        pattern: SymmetricPattern,
        energy: EnergyFn,
        grad: GradFn,
        hess: HessFn,
        lb: Option<Vec<f64>>,
        identity_metric: bool,
        /// Diagonal metric overriding the identity when set.
        metric_diag: Option<Vec<f64>>,
        infinite_evals: usize,
        begin_calls: usize,
    }

    impl TestProblem {
        fn new(
            x0: Vec<f64>,
            entries: Vec<(usize, usize)>,
            energy: EnergyFn,
            grad: GradFn,
            hess: HessFn,
        ) -> Self {
            let n = x0.len();
            Self {
                x: x0,
                pattern: SymmetricPattern::from_entries(n, entries).unwrap(),
                energy,
                grad,
                hess,
                lb: None,
                identity_metric: true,
                metric_diag: None,
                infinite_evals: 0,
                begin_calls: 0,
            }
        }
    }

    impl Problem for TestProblem {
        fn num_vars(&self) -> usize {
            self.x.len()
        }
        fn vars(&self) -> &[f64] {
            &self.x
        }
        fn set_vars(&mut self, x: &[f64]) {
            self.x.copy_from_slice(x);
        }
        fn begin_iteration(&mut self) {
            self.begin_calls += 1;
        }
        fn energy(&mut self) -> f64 {
            let e = (self.energy)(&self.x);
            if !e.is_finite() {
                self.infinite_evals += 1;
            }
            e
        }
        fn gradient(&mut self, g: &mut [f64]) {
            (self.grad)(&self.x, g);
        }
        fn hessian_pattern(&self) -> &SymmetricPattern {
            &self.pattern
        }
        fn hessian_values(&mut self, values: &mut [f64]) {
            let p = &self.pattern;
            (self.hess)(&self.x, &mut |i, j, v| {
                let s = p.slot(i, j).expect("entry in pattern");
                values[s] += v;
            });
        }
        fn metric_values(&mut self, values: &mut [f64]) {
            if let Some(m) = &self.metric_diag {
                for (k, &v) in m.iter().enumerate() {
                    values[self.pattern.diag_slot(k)] = v;
                }
            } else if self.identity_metric {
                for k in 0..self.pattern.n() {
                    values[self.pattern.diag_slot(k)] = 1.0;
                }
            }
        }
        fn lower_bounds(&self) -> Option<&[f64]> {
            self.lb.as_deref()
        }
        fn characteristic_length(&self) -> f64 {
            1.0
        }
    }

    /// Prints the measured numbers of a solve (visible with --nocapture).
    fn show(what: &str, r: &NewtonReport) {
        println!(
            "{what}: {:?} after {} its ({} factorisations, {} NC, {} GD), E = {:.3e}, \
             |g_free| = {:.1e}, shifts {:?}",
            r.status,
            r.iterations,
            r.factorizations,
            r.nc_steps,
            r.gd_steps,
            r.energy,
            r.free_gradient_norm,
            r.shifts
        );
    }

    fn opts(grad_tol: f64, niter: usize) -> NewtonOptions {
        NewtonOptions {
            grad_tol,
            niter,
            ..NewtonOptions::default()
        }
    }

    /// φ(s) = ½(s−1)² + ¼(s−1)⁴: a convex nonlinear spring of rest length 1.
    fn phi(s: f64) -> (f64, f64, f64) {
        let u = s - 1.0;
        (
            0.5 * u * u + 0.25 * u.powi(4),
            u + u.powi(3),
            1.0 + 3.0 * u * u,
        )
    }

    /// Chain of `n` nodes on a line with springs φ between neighbours (translation invariant).
    fn spring_chain(x0: Vec<f64>) -> TestProblem {
        let n = x0.len();
        let entries = (0..n - 1).map(|i| (i, i + 1)).collect();
        TestProblem::new(
            x0,
            entries,
            Box::new(|x| x.windows(2).map(|w| phi(w[1] - w[0]).0).sum()),
            Box::new(|x, g| {
                for i in 0..x.len() - 1 {
                    let d = phi(x[i + 1] - x[i]).1;
                    g[i] -= d;
                    g[i + 1] += d;
                }
            }),
            Box::new(|x, h| {
                for i in 0..x.len() - 1 {
                    let k = phi(x[i + 1] - x[i]).2;
                    h(i, i, k);
                    h(i + 1, i + 1, k);
                    h(i, i + 1, -k);
                }
            }),
        )
    }

    /// E = ½ Σ a_i (x_i − c_i)²: Newton must land on c in exactly one step.
    #[test]
    fn convex_separable_quadratic_converges_in_one_iteration() {
        let n = 50;
        let a: Vec<f64> = (0..n).map(|i| 1.0 + 99.0 * (i as f64 / n as f64)).collect();
        let c: Vec<f64> = (0..n).map(|i| (0.3 * i as f64).sin()).collect();
        let (a1, c1, a2, c2, a3) = (a.clone(), c.clone(), a.clone(), c.clone(), a.clone());
        let mut p = TestProblem::new(
            vec![0.0; n],
            vec![],
            Box::new(move |x| {
                x.iter()
                    .zip(&a1)
                    .zip(&c1)
                    .map(|((x, a), c)| 0.5 * a * (x - c) * (x - c))
                    .sum()
            }),
            Box::new(move |x, g| {
                for i in 0..x.len() {
                    g[i] = a2[i] * (x[i] - c2[i]);
                }
            }),
            Box::new(move |x, h| {
                for i in 0..x.len() {
                    h(i, i, a3[i]);
                }
            }),
        );
        let mut solver = NewtonSolver::new();
        let r = solver.solve(&mut p, &[], &opts(1e-10, 20)).unwrap();
        show("convex_separable_quadratic_converges_in_one_iteration", &r);
        assert_eq!(r.status, NewtonStatus::Converged);
        assert_eq!(r.iterations, 1);
        assert_eq!(r.shifts[0], 0.0);
        // One exact Newton step on a diagonal quadratic: x = c up to one rounding of a/a.
        for i in 0..n {
            assert!((p.x[i] - c[i]).abs() < 1e-14, "{} vs {}", p.x[i], c[i]);
        }
        // Restarting at the minimiser: converged after 0 iterations (one probe factorisation).
        let r = solver.solve(&mut p, &[], &opts(1e-10, 20)).unwrap();
        show("convex_separable_quadratic_converges_in_one_iteration", &r);
        assert_eq!((r.status, r.iterations), (NewtonStatus::Converged, 0));
        assert_eq!(solver.symbolic_analyses(), 1);
    }

    /// Chain with both ends fixed at 0 and L: the minimiser stretches every spring equally,
    /// x_i = i·L/(n−1). Fixed variables must not move at all. 31 solves reuse one analysis.
    #[test]
    fn nonlinear_spring_chain_with_fixed_ends() {
        let n = 40;
        let len = 60.0;
        let x0: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / (n - 1) as f64;
                if i == n - 1 {
                    len
                } else {
                    t * len * 0.5 + 0.8 * (7.0 * t).sin()
                }
            })
            .collect();
        let mut p = spring_chain(x0);
        let fixed = [0, n - 1];
        let mut solver = NewtonSolver::new();
        let r = solver.solve(&mut p, &fixed, &opts(1e-11, 100)).unwrap();
        show("nonlinear_spring_chain_with_fixed_ends", &r);
        assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
        assert_eq!(p.x[0], 0.0);
        assert_eq!(p.x[n - 1], len);
        // ‖g‖ < 1e-11 and the chain's smallest stiffness eigenvalue ≳ k_min·π²/n² ≈ 6e-3
        // bound the position error by ~2e-9; allow 1e-8.
        for i in 0..n {
            let exact = i as f64 * len / (n - 1) as f64;
            assert!(
                (p.x[i] - exact).abs() < 1e-8,
                "x[{i}] = {} vs {exact}",
                p.x[i]
            );
        }
        assert!(r.iterations <= 15, "{} iterations", r.iterations);
        assert_eq!(p.begin_calls, r.iterations + 1);
        // Continuation-like reuse: move the end 30 times; the analysis is never redone.
        for step in 1..=30 {
            let mut x = p.x.clone();
            x[n - 1] = len + step as f64;
            p.set_vars(&x);
            let r = solver.solve(&mut p, &fixed, &opts(1e-11, 100)).unwrap();
            show("nonlinear_spring_chain_with_fixed_ends", &r);
            assert!(r.converged());
            let exact = (len + step as f64) / (n - 1) as f64;
            assert!((p.x[1] - exact).abs() < 1e-8);
        }
        assert_eq!(solver.symbolic_analyses(), 1);
    }

    /// Extended Rosenbrock function (Moré–Garbow–Hillstrom: independent 2-D Rosenbrock pairs
    /// 100(x_{2i+1} − x_{2i}²)² + (1 − x_{2i})², a sparse block pattern) from the classic start
    /// (−1.2, 1, ...): nonconvex, needs shifts and backtracking; unique minimiser all ones.
    /// (The *chained* variant has a second local minimum near x_0 ≈ −1, hence this one.)
    #[test]
    fn rosenbrock_chain_needs_line_search_and_converges() {
        let n = 10;
        let x0: Vec<f64> = (0..n)
            .map(|i| if i % 2 == 0 { -1.2 } else { 1.0 })
            .collect();
        let entries = (0..n / 2).map(|i| (2 * i, 2 * i + 1)).collect();
        let mut p = TestProblem::new(
            x0,
            entries,
            Box::new(|x| {
                x.chunks(2)
                    .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
                    .sum()
            }),
            Box::new(|x, g| {
                for i in (0..x.len()).step_by(2) {
                    let r = x[i + 1] - x[i] * x[i];
                    g[i] += -400.0 * r * x[i] - 2.0 * (1.0 - x[i]);
                    g[i + 1] += 200.0 * r;
                }
            }),
            Box::new(|x, h| {
                for i in (0..x.len()).step_by(2) {
                    let r = x[i + 1] - x[i] * x[i];
                    h(i, i, -400.0 * r + 800.0 * x[i] * x[i] + 2.0);
                    h(i, i + 1, -400.0 * x[i]);
                    h(i + 1, i + 1, 200.0);
                }
            }),
        );
        let mut backtracked = false;
        let mut solver = NewtonSolver::new();
        let r = solver
            .solve_observed(&mut p, &[], &opts(1e-10, 200), &mut |info| {
                backtracked |= info.step_length < 1.0;
            })
            .unwrap();
        show("rosenbrock", &r);
        assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
        assert!(backtracked, "this start needs the line search");
        // Minimiser's Hessian has smallest eigenvalue ~0.4 (dense check below), so
        // ‖x − 1‖ ≲ ‖g‖/0.4 < 1e-9; allow 1e-8.
        for &xi in &p.x {
            assert!((xi - 1.0).abs() < 1e-8, "{xi}");
        }
        let mut h = DMatrix::<f64>::zeros(n, n);
        (p.hess)(&p.x, &mut |i, j, v| {
            h[(i, j)] += v;
            if i != j {
                h[(j, i)] += v;
            }
        });
        assert!(h.symmetric_eigen().eigenvalues.min() > 0.1);
    }

    /// E = ½(x0 − c0)² + ½(x1 − c1)² + ½k(x0 − x1)² with x0 ≥ 0 and c0 < 0: the constrained
    /// minimiser has x0 = 0 (active) and x1 = c1/(1 + k).
    #[test]
    fn lower_bound_active_at_the_minimiser() {
        let (c0, c1, k) = (-1.0, 2.0, 0.5);
        let mut p = TestProblem::new(
            vec![3.0, -1.0],
            vec![(0, 1)],
            Box::new(move |x| {
                0.5 * (x[0] - c0).powi(2)
                    + 0.5 * (x[1] - c1).powi(2)
                    + 0.5 * k * (x[0] - x[1]).powi(2)
            }),
            Box::new(move |x, g| {
                g[0] = (x[0] - c0) + k * (x[0] - x[1]);
                g[1] = (x[1] - c1) - k * (x[0] - x[1]);
            }),
            Box::new(move |_, h| {
                h(0, 0, 1.0 + k);
                h(1, 1, 1.0 + k);
                h(0, 1, -k);
            }),
        );
        p.lb = Some(vec![0.0, f64::NEG_INFINITY]);
        let r = NewtonSolver::new()
            .solve(&mut p, &[], &opts(1e-12, 50))
            .unwrap();
        show("lower_bound_active_at_the_minimiser", &r);
        assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
        assert_eq!(r.active_bounds, 1);
        assert_eq!(p.x[0], 0.0);
        // Exact arithmetic gives c1/(1+k); a quadratic needs only round-off tolerance.
        assert!((p.x[1] - c1 / (1.0 + k)).abs() < 1e-12, "{}", p.x[1]);
    }

    /// Same energy with c0 = 2 > 0, starting on the bound x0 = 0: the bound must release and
    /// the unconstrained minimiser (solution of the 2×2 system) must be reached.
    #[test]
    fn lower_bound_releases() {
        let (c0, c1, k) = (2.0, -1.0, 0.5);
        let mut p = TestProblem::new(
            vec![0.0, -1.0 / (1.0 + k)],
            vec![(0, 1)],
            Box::new(move |x| {
                0.5 * (x[0] - c0).powi(2)
                    + 0.5 * (x[1] - c1).powi(2)
                    + 0.5 * k * (x[0] - x[1]).powi(2)
            }),
            Box::new(move |x, g| {
                g[0] = (x[0] - c0) + k * (x[0] - x[1]);
                g[1] = (x[1] - c1) - k * (x[0] - x[1]);
            }),
            Box::new(move |_, h| {
                h(0, 0, 1.0 + k);
                h(1, 1, 1.0 + k);
                h(0, 1, -k);
            }),
        );
        p.lb = Some(vec![0.0, f64::NEG_INFINITY]);
        let r = NewtonSolver::new()
            .solve(&mut p, &[], &opts(1e-12, 50))
            .unwrap();
        show("lower_bound_releases", &r);
        assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
        assert_eq!(r.active_bounds, 0);
        let h = DMatrix::from_row_slice(2, 2, &[1.0 + k, -k, -k, 1.0 + k]);
        let x = h.lu().solve(&DVector::from_vec(vec![c0, c1])).unwrap();
        assert!((p.x[0] - x[0]).abs() < 1e-12 && (p.x[1] - x[1]).abs() < 1e-12);
    }

    /// E = x⁴/4 − x²/2 + x + ½(y − x)² has a single minimiser, x = y = the real root of
    /// x³ − x + 1 = 0; the start x = 0.1 has an indefinite Hessian.
    #[test]
    fn nonconvex_start_uses_shifts_and_reaches_the_minimum() {
        let mut p = TestProblem::new(
            vec![0.1, 0.1],
            vec![(0, 1)],
            Box::new(|x| {
                x[0].powi(4) / 4.0 - x[0] * x[0] / 2.0 + x[0] + 0.5 * (x[1] - x[0]).powi(2)
            }),
            Box::new(|x, g| {
                g[0] = x[0].powi(3) - x[0] + 1.0 - (x[1] - x[0]);
                g[1] = x[1] - x[0];
            }),
            Box::new(|x, h| {
                h(0, 0, 3.0 * x[0] * x[0] - 1.0 + 1.0);
                h(0, 1, -1.0);
                h(1, 1, 1.0);
            }),
        );
        let r = NewtonSolver::new()
            .solve(&mut p, &[], &opts(1e-12, 100))
            .unwrap();
        show("nonconvex_start_uses_shifts_and_reaches_the_minimum", &r);
        assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
        assert!(r.shifts[0] > 0.0, "start must need a shift: {:?}", r.shifts);
        assert_eq!(*r.shifts.last().unwrap(), 0.0);
        // Real root of x³ − x + 1 (Cardano): −(∛((9+√69)/18) + ∛((9−√69)/18)).
        let s69 = 69f64.sqrt();
        let root = -(((9.0 + s69) / 18.0).cbrt() + ((9.0 - s69) / 18.0).cbrt());
        assert!(
            (p.x[0] - root).abs() < 1e-12 && (p.x[1] - root).abs() < 1e-12,
            "{:?}",
            p.x
        );
    }

    fn double_well() -> TestProblem {
        // E = (x² − 1)²/4 + y²/2: saddle at the origin, minima at (±1, 0).
        TestProblem::new(
            vec![0.0, 0.0],
            vec![],
            Box::new(|x| (x[0] * x[0] - 1.0).powi(2) / 4.0 + x[1] * x[1] / 2.0),
            Box::new(|x, g| {
                g[0] = x[0].powi(3) - x[0];
                g[1] = x[1];
            }),
            Box::new(|x, h| {
                h(0, 0, 3.0 * x[0] * x[0] - 1.0);
                h(1, 1, 1.0);
            }),
        )
    }

    /// Starting exactly at the saddle (zero gradient): only the negative-curvature step can
    /// leave it; the solver must end at a minimum (±1, 0), and never report convergence at
    /// the saddle when the step is disabled.
    #[test]
    fn saddle_start_escapes_with_negative_curvature_step() {
        let mut p = double_well();
        let r = NewtonSolver::new()
            .solve(&mut p, &[], &opts(1e-12, 100))
            .unwrap();
        show("saddle_start_escapes_with_negative_curvature_step", &r);
        assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
        assert!(r.nc_steps >= 1);
        assert!(
            (p.x[0].abs() - 1.0).abs() < 1e-12 && p.x[1].abs() < 1e-12,
            "{:?}",
            p.x
        );
        let mut p = double_well();
        let o = NewtonOptions {
            negative_curvature: false,
            ..opts(1e-12, 100)
        };
        let r = NewtonSolver::new().solve(&mut p, &[], &o).unwrap();
        show("saddle_start_escapes_with_negative_curvature_step", &r);
        assert_ne!(r.status, NewtonStatus::Converged);
        assert_eq!(p.x, vec![0.0, 0.0]);
    }

    /// Just off the saddle of the double well (x = 10⁻⁶, no negative-curvature step, shift
    /// held at τ = 10 with s = 1): each shifted step is d = −g/(H + 10) ≈ x/9, so plain steps
    /// grow x by ≈ 1.11 per iteration (≈ 130 iterations to leave the saddle). Doubling the
    /// accepted step while the energy falls (up to 64×) leaves it in a few, to the same
    /// minimum x = +1 (the side it leans to).
    #[test]
    fn indefinite_steps_grow_while_the_energy_falls() {
        let solve = |grow: bool| {
            let mut p = double_well();
            p.x = vec![1e-6, 0.0];
            let o = NewtonOptions {
                negative_curvature: false,
                hessian_scaled_beta: false,
                beta: 10.0,
                beta_min: 10.0,
                grow_indefinite_steps: grow,
                ..opts(1e-12, 400)
            };
            let r = NewtonSolver::new().solve(&mut p, &[], &o).unwrap();
            show("indefinite_steps_grow_while_the_energy_falls", &r);
            assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
            assert!(
                (p.x[0] - 1.0).abs() < 1e-12 && p.x[1].abs() < 1e-12,
                "{:?}",
                p.x
            );
            r.iterations
        };
        let (grown, plain) = (solve(true), solve(false));
        assert!(plain > 100, "plain shifted steps: {plain} iterations");
        assert!(grown < 25, "grown steps: {grown} iterations");
    }

    /// Unpinned spring chain: translation null space. The springs do relax (all lengths 1),
    /// but every factorisation needs a shift, so the status is UnderConstrained, never
    /// Converged (docs/design/VALIDATION.md §5).
    #[test]
    fn translation_null_space_reports_under_constrained() {
        let n = 30;
        let x0: Vec<f64> = (0..n)
            .map(|i| 1.3 * i as f64 + 0.2 * (i as f64).sin())
            .collect();
        let mut p = spring_chain(x0);
        let r = NewtonSolver::new()
            .solve(&mut p, &[], &opts(1e-10, 200))
            .unwrap();
        show("translation_null_space_reports_under_constrained", &r);
        assert_eq!(r.status, NewtonStatus::UnderConstrained, "{r:?}");
        assert!(r.shifts.iter().all(|&t| t > 0.0));
        for w in p.x.windows(2) {
            assert!((w[1] - w[0] - 1.0).abs() < 1e-9);
        }
        // With an iteration budget too short for the patience, it is IndefiniteAtEnd or a
        // plain iteration limit — still not Converged.
        let mut p = spring_chain((0..n).map(|i| 1.3 * i as f64).collect());
        let r = NewtonSolver::new()
            .solve(&mut p, &[], &opts(1e-10, 3))
            .unwrap();
        show("translation_null_space_reports_under_constrained", &r);
        assert_ne!(r.status, NewtonStatus::Converged);
        // Pinning one node removes the null space: converged.
        let r = NewtonSolver::new()
            .solve(&mut p, &[0], &opts(1e-10, 200))
            .unwrap();
        show("translation_null_space_reports_under_constrained", &r);
        assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
    }

    /// E = x − ln x (+∞ for x ≤ 0), minimiser x = 1. From x = 10 the full Newton step lands
    /// at x = −80: the line search must backtrack through infinite energies.
    #[test]
    fn infinite_energy_region_is_backtracked() {
        let mut p = TestProblem::new(
            vec![10.0],
            vec![],
            Box::new(|x| {
                if x[0] > 0.0 {
                    x[0] - x[0].ln()
                } else {
                    f64::INFINITY
                }
            }),
            Box::new(|x, g| g[0] = 1.0 - 1.0 / x[0]),
            Box::new(|x, h| h(0, 0, 1.0 / (x[0] * x[0]))),
        );
        let r = NewtonSolver::new()
            .solve(&mut p, &[], &opts(1e-12, 100))
            .unwrap();
        show("infinite_energy_region_is_backtracked", &r);
        assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
        assert!(p.infinite_evals >= 1);
        // g = 1 − 1/x < 1e-12 ⇒ |x − 1| < ~1e-12.
        assert!((p.x[0] - 1.0).abs() < 1e-11, "{}", p.x[0]);
    }

    /// factorize_free_hessian + solve_with_last_factor solve H_ff y = r_f exactly (dense LU as
    /// the oracle); fixed entries come back as 0.
    #[test]
    fn last_factor_solves_the_free_block() {
        let n = 12;
        let x0: Vec<f64> = (0..n).map(|i| 1.1 * i as f64).collect();
        let mut p = spring_chain(x0);
        let fixed = [0usize, 7];
        let mut solver = NewtonSolver::new();
        let tau = solver
            .factorize_free_hessian(&mut p, &fixed, &NewtonOptions::default())
            .unwrap();
        assert_eq!(tau, 0.0);
        let mut h = DMatrix::<f64>::zeros(n, n);
        (p.hess)(&p.x, &mut |i, j, v| {
            h[(i, j)] += v;
            if i != j {
                h[(j, i)] += v;
            }
        });
        let free: Vec<usize> = (0..n).filter(|i| !fixed.contains(i)).collect();
        let hff = DMatrix::from_fn(free.len(), free.len(), |a, b| h[(free[a], free[b])]);
        let mut rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).cos()).collect();
        let rf = DVector::from_iterator(free.len(), free.iter().map(|&i| rhs[i]));
        let y = hff.lu().solve(&rf).unwrap();
        solver.solve_with_last_factor(&mut rhs).unwrap();
        assert_eq!((rhs[0], rhs[7]), (0.0, 0.0));
        // Condition number of this 10×10 chain block is O(100): 1e-12 relative is ample.
        for (a, &i) in free.iter().enumerate() {
            assert!(
                (rhs[i] - y[a]).abs() < 1e-12 * y.amax(),
                "{} vs {}",
                rhs[i],
                y[a]
            );
        }
        assert!(solver.solve_with_last_factor(&mut [0.0; 3]).is_err());
    }

    /// The Lanczos norm estimate is within its 1e-2 tolerance of the exact spectral
    /// norm (dense symmetric eigen-decomposition as the oracle), for an indefinite matrix.
    #[test]
    fn lanczos_norm_matches_dense_spectral_norm() {
        let n = 40;
        let mut entries = Vec::new();
        for i in 0..n {
            entries.push((i, i));
            if i + 1 < n {
                entries.push((i, i + 1));
            }
            if i + 5 < n {
                entries.push((i, i + 5));
            }
        }
        let p = SymmetricPattern::from_entries(n, entries).unwrap();
        let mut v = vec![0.0; p.nnz()];
        let mut dense = DMatrix::<f64>::zeros(n, n);
        for c in 0..n {
            for s in p.col_ptr()[c]..p.col_ptr()[c + 1] {
                let r = p.row_idx()[s];
                let val = ((r * 7 + c * 3) as f64).sin() * if r == c { 3.0 } else { 1.0 };
                v[s] = val;
                dense[(r, c)] = val;
                dense[(c, r)] = val;
            }
        }
        let exact = dense.symmetric_eigen().eigenvalues.amax();
        let mask = vec![false; n];
        let (mut a, mut b, mut c) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let est = lanczos_norm(
            &p,
            &v,
            &mask,
            &mut a,
            &mut b,
            &mut c,
            &NewtonOptions::default(),
        );
        println!("Lanczos ‖A‖₂ estimate {est} vs exact {exact}");
        // The spec's tolerance (1e-2 relative). Ritz values lie inside the spectrum, so the
        // estimate is also a lower bound up to round-off.
        assert!(
            est <= exact * (1.0 + 1e-10) && est > (1.0 - 1e-2) * exact,
            "{est} vs {exact}"
        );
    }

    #[test]
    fn invalid_input_is_an_error_not_a_panic() {
        let mut p = spring_chain(vec![0.0, 1.0, 2.0]);
        let mut s = NewtonSolver::new();
        assert!(matches!(
            s.solve(&mut p, &[5], &NewtonOptions::default()),
            Err(SolveError::FixedIndexOutOfRange { index: 5, n: 3 })
        ));
        let bad = NewtonOptions {
            armijo_c1: 2.0,
            ..NewtonOptions::default()
        };
        assert!(s.solve(&mut p, &[], &bad).is_err());
        // Everything fixed: trivially converged, state untouched.
        let r = s
            .solve(&mut p, &[0, 1, 2], &NewtonOptions::default())
            .unwrap();
        show("invalid_input_is_an_error_not_a_panic", &r);
        assert_eq!((r.status, r.iterations), (NewtonStatus::Converged, 0));
    }

    /// Quadratic E = ½xᵀAx − bᵀx with variable 3 fixed: the equilibrium x_f(x_3) is affine, so
    /// the first-order sensitivity must predict a re-solve after moving x_3 exactly (up to the
    /// solves' round-off), and match the dense formula −A_ff⁻¹ A_f3.
    #[test]
    fn first_order_sensitivity_predicts_the_moved_equilibrium() {
        let n = 8;
        let mut a = DMatrix::<f64>::zeros(n, n);
        for i in 0..n {
            a[(i, i)] = 4.0 + i as f64 * 0.1;
            if i + 1 < n {
                a[(i, i + 1)] = -1.0;
                a[(i + 1, i)] = -1.0;
            }
            if i + 3 < n {
                a[(i, i + 3)] = 0.5;
                a[(i + 3, i)] = 0.5;
            }
        }
        let b: Vec<f64> = (0..n).map(|i| (i as f64).cos()).collect();
        let entries = (0..n)
            .flat_map(|i| (i..n).map(move |j| (i, j)))
            .filter(|&(i, j)| a[(i, j)] != 0.0)
            .collect();
        let (a1, a2, a3, b1, b2) = (a.clone(), a.clone(), a.clone(), b.clone(), b.clone());
        let mut p = TestProblem::new(
            vec![0.0; n],
            entries,
            Box::new(move |x| {
                let xv = DVector::from_column_slice(x);
                0.5 * xv.dot(&(&a1 * &xv)) - xv.dot(&DVector::from_column_slice(&b1))
            }),
            Box::new(move |x, g| {
                let gv = &a2 * DVector::from_column_slice(x) - DVector::from_column_slice(&b2);
                g.copy_from_slice(gv.as_slice());
            }),
            Box::new(move |_, h| {
                for j in 0..a3.ncols() {
                    for i in 0..=j {
                        if a3[(i, j)] != 0.0 {
                            h(i, j, a3[(i, j)]);
                        }
                    }
                }
            }),
        );
        let fixed = [3usize];
        let mut solver = NewtonSolver::new();
        assert!(solver
            .solve(&mut p, &fixed, &opts(1e-12, 10))
            .unwrap()
            .converged());
        let x0 = p.x.clone();
        let mut sens = vec![0.0; n];
        solver.first_order_sensitivity(3, &mut sens).unwrap();
        assert_eq!(solver.last_shift(), Some(0.0));
        let delta = 0.25;
        let mut x = x0.clone();
        x[3] += delta;
        p.set_vars(&x);
        assert!(solver
            .solve(&mut p, &fixed, &opts(1e-12, 10))
            .unwrap()
            .converged());
        let free: Vec<usize> = (0..n).filter(|&i| i != 3).collect();
        let aff = DMatrix::from_fn(n - 1, n - 1, |r, c| a[(free[r], free[c])]);
        let af3 = DVector::from_iterator(n - 1, free.iter().map(|&i| a[(i, 3)]));
        let dense = -aff.lu().solve(&af3).unwrap();
        // Well-conditioned 7×7 (diagonally dominant): 1e-12 covers both solves' round-off.
        for (k, &i) in free.iter().enumerate() {
            assert!((sens[i] - dense[k]).abs() < 1e-12);
            assert!((p.x[i] - (x0[i] + delta * sens[i])).abs() < 1e-12);
        }
        assert_eq!(sens[3], 0.0);
    }

    /// H = diag(1, −1) with metric diag(1, 0): no shift τ·s·M can fix the second pivot, so
    /// the schedule must stop at τ > 10⁸⁰ with ShiftOverflow.
    #[test]
    fn hopeless_indefiniteness_reports_shift_overflow() {
        let mut p = TestProblem::new(
            vec![0.5, 0.5],
            vec![],
            Box::new(|x| 0.5 * x[0] * x[0] - 0.5 * x[1] * x[1]),
            Box::new(|x, g| {
                g[0] = x[0];
                g[1] = -x[1];
            }),
            Box::new(|_, h| {
                h(0, 0, 1.0);
                h(1, 1, -1.0);
            }),
        );
        p.metric_diag = Some(vec![1.0, 0.0]);
        let r = NewtonSolver::new()
            .solve(&mut p, &[], &opts(1e-10, 10))
            .unwrap();
        show("hopeless_indefiniteness_reports_shift_overflow", &r);
        assert_eq!(r.status, NewtonStatus::ShiftOverflow);
        // Attempts: τ = 0, then τ = 1e-8·4^k for every k with 1e-8·4^k ≤ 1e80, i.e.
        // k ≤ log₄(1e88) = 146.2 → k = 0..=146: 1 + 147 = 148 factorisations.
        assert_eq!(r.factorizations, 148);
        assert_eq!(p.x, vec![0.5, 0.5]);
    }
}
