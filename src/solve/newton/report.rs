//! What a Newton solve reports: its status, timings and per-iteration information.

use std::time::Duration;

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
    /// [`crate::solve::Problem::begin_iteration`] (a linkage: source-frame updates and the
    /// rotation folding).
    pub frame_updates: Duration,
    /// Energy and gradient at each iterate ([`crate::solve::Problem::energy_gradient`]; a
    /// linkage also computes its Hessian in that pass).
    pub evaluation: Duration,
    /// Hessian and metric values ([`crate::solve::Problem::hessian_values`]), reduction to the
    /// free variables and active-set decoupling.
    pub assembly: Duration,
    /// Numeric factorisations (including failed attempts).
    pub factorisation: Duration,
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

impl NewtonTimings {
    /// Adds `other`'s phases to these (the timings of several solves).
    pub fn accumulate(&mut self, other: &NewtonTimings) {
        self.frame_updates += other.frame_updates;
        self.evaluation += other.evaluation;
        self.assembly += other.assembly;
        self.factorisation += other.factorisation;
        self.solve += other.solve;
        self.line_search += other.line_search;
        self.norm_estimates += other.norm_estimates;
        self.symbolic += other.symbolic;
        self.total += other.total;
    }

    /// The time of the solve outside the named phases (convergence tests, bound handling, the
    /// solver's own bookkeeping).
    pub fn other(&self) -> Duration {
        self.total.saturating_sub(
            self.frame_updates
                + self.evaluation
                + self.assembly
                + self.factorisation
                + self.solve
                + self.line_search
                + self.norm_estimates
                + self.symbolic,
        )
    }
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
    pub factorisations: usize,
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
