//! Options of the outer optimiser and the errors that keep a run from starting.

// `!(a > b)` is used on purpose: it is also true when a value is NaN, which must be rejected.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

/// Errors that prevent a run from starting (bad input), as opposed to numerical outcomes, which
/// are reported as an [`OptimiserStatus`](super::OptimiserStatus).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum OptimiserError {
    /// An option has an invalid value.
    #[error("invalid optimiser option {name}: {reason}")]
    InvalidOption {
        /// Option name (the field of [`OptimiserOptions`]).
        name: &'static str,
        /// Why it is invalid.
        reason: &'static str,
    },
    /// A vector has the wrong size (starting point, or a field of a resumed state).
    #[error("{what}: expected {expected}, got {got}")]
    DimensionMismatch {
        /// What was checked.
        what: &'static str,
        /// Expected size.
        expected: usize,
        /// Actual size.
        got: usize,
    },
    /// A bound is NaN, or a lower bound exceeds its upper bound.
    #[error("invalid bounds for variable {index}: [{lower}, {upper}]")]
    InvalidBounds {
        /// Variable index.
        index: usize,
        /// Its lower bound.
        lower: f64,
        /// Its upper bound.
        upper: f64,
    },
    /// The starting point (or a resumed state) holds a NaN or infinite entry.
    #[error("{what} has a non-finite entry at index {index}")]
    NonFiniteInput {
        /// Which vector.
        what: &'static str,
        /// Index of the first bad entry.
        index: usize,
    },
    /// A resumed state is inconsistent (L-BFGS pairs, penalty or multipliers).
    #[error("invalid resumed state: {0}")]
    InvalidState(&'static str),
    /// A resumed state's iterate lies outside the problem's bounds.
    #[error("resumed state: variable {index} lies outside its bounds")]
    StateOutOfBounds {
        /// Variable index.
        index: usize,
    },
}

/// Parameters of [`Optimiser`](super::Optimiser). Defaults follow docs/design/MATH.md §8.9
/// (L-BFGS memory 10, feasibility 10⁻⁶, initial penalty 10, ×10 when the violation does not
/// halve, projected gradient below 10⁻² × initial) and the most common `ftol` of §8.10.
#[derive(Debug, Clone, PartialEq)]
pub struct OptimiserOptions {
    /// Number of curvature pairs `(s, y)` the L-BFGS memory keeps.
    pub memory: usize,
    /// Maximum number of outer iterations (accepted or failed steps, over all
    /// augmented-Lagrangian rounds). 0 evaluates the start only.
    pub max_iterations: usize,
    /// Relative objective change `|Jₖ − Jₖ₋₁| / max(|Jₖ|, |Jₖ₋₁|)` below which an iteration
    /// counts toward the `ftol` streak; 0 disables the rule.
    pub ftol: f64,
    /// Measure the objective change against the start's objective as well:
    /// `|Jₖ − Jₖ₋₁| / max(|Jₖ|, |Jₖ₋₁|, |J₀|)`. For objectives that fall towards zero (the
    /// planarisation's residuals), whose change relative to the current value stays large while
    /// the iterate creeps; false keeps the plain relative rule.
    pub ftol_against_start: bool,
    /// Number of consecutive iterations below `ftol` that end a round (the run, once feasible);
    /// the streak restarts after every multiplier update.
    pub ftol_iters: usize,
    /// Absolute tolerance on the projected-gradient norm of the merit function.
    pub pgtol: f64,
    /// Tolerance on the projected-gradient norm relative to its value at the start; 0 disables.
    pub pgtol_relative: f64,
    /// Largest constraint violation `max(0, −c_i)` (and complementarity `|min(c_i, λ_i/ρ)|`)
    /// allowed for a converged status.
    pub feasibility_tol: f64,
    /// Armijo sufficient-decrease constant.
    pub armijo_c1: f64,
    /// Largest step reduction per backtrack; a finite trial value may shorten the step further
    /// by quadratic interpolation (never below a tenth).
    pub backtrack_factor: f64,
    /// Trial points per line search before it fails (a failed evaluation counts as one).
    pub max_backtracks: usize,
    /// Largest Euclidean length of a search direction (the largest trust radius); `∞` for
    /// none.
    pub max_step: f64,
    /// Smallest trust radius, relative to `1 + ‖x‖₂`: a line search that finds no step halves
    /// the radius below its shortest trial and the run goes on from the same point, until the
    /// radius would fall below this ([`OptimiserStatus::StepCollapsed`](super::OptimiserStatus)).
    pub min_step: f64,
    /// Keep a trust radius between iterations: after rejected trials the next first trial is
    /// no longer than the accepted step, growing twofold after each clean full step on the
    /// radius. Off: every iteration's first trial is the full direction (up to `max_step`);
    /// only a line search that found no step shortens the next one.
    pub keep_trust_radius: bool,
    /// Upper limit `ε̄` of the ε-active set of the projected search: a variable within
    /// `min(ε̄, ‖projected gradient‖)` of a bound its gradient pushes toward moves by scaled
    /// steepest descent.
    pub active_set_epsilon: f64,
    /// Initial penalty `ρ₀` of the augmented Lagrangian.
    pub initial_penalty: f64,
    /// Factor applied to `ρ` when the violation measure did not fall by `violation_reduction`.
    pub penalty_growth: f64,
    /// Largest penalty. A convergence criterion met at this penalty while still infeasible is
    /// reported as converged-infeasible.
    pub max_penalty: f64,
    /// Required reduction of the violation measure from one round to the next (½ = halve).
    pub violation_reduction: f64,
}

impl Default for OptimiserOptions {
    fn default() -> Self {
        Self {
            memory: 10,
            max_iterations: 1000,
            ftol: 1e-5,
            ftol_against_start: false,
            ftol_iters: 3,
            pgtol: 0.0,
            pgtol_relative: 1e-2,
            feasibility_tol: 1e-6,
            armijo_c1: 1e-4,
            backtrack_factor: 0.5,
            max_backtracks: 20,
            max_step: f64::INFINITY,
            min_step: 1e-12,
            keep_trust_radius: false,
            active_set_epsilon: 1e-3,
            initial_penalty: 10.0,
            penalty_growth: 10.0,
            max_penalty: 1e10,
            violation_reduction: 0.5,
        }
    }
}

impl OptimiserOptions {
    /// Checks that every option is in its valid range; the error names the first bad option.
    pub fn validate(&self) -> Result<(), OptimiserError> {
        let bad = |name, reason| Err(OptimiserError::InvalidOption { name, reason });
        if self.memory == 0 {
            return bad("memory", "must be >= 1");
        }
        if !(self.ftol >= 0.0 && self.ftol.is_finite()) {
            return bad("ftol", "must be finite and >= 0");
        }
        if self.ftol_iters == 0 {
            return bad("ftol_iters", "must be >= 1");
        }
        if !(self.pgtol >= 0.0 && self.pgtol.is_finite()) {
            return bad("pgtol", "must be finite and >= 0");
        }
        if !(self.pgtol_relative >= 0.0 && self.pgtol_relative < 1.0) {
            return bad("pgtol_relative", "must lie in [0, 1)");
        }
        if !(self.feasibility_tol > 0.0 && self.feasibility_tol.is_finite()) {
            return bad("feasibility_tol", "must be finite and > 0");
        }
        if !(self.armijo_c1 > 0.0 && self.armijo_c1 < 1.0) {
            return bad("armijo_c1", "must lie in (0, 1)");
        }
        if !(self.backtrack_factor > 0.0 && self.backtrack_factor < 1.0) {
            return bad("backtrack_factor", "must lie in (0, 1)");
        }
        if self.max_backtracks == 0 {
            return bad("max_backtracks", "must be >= 1");
        }
        if !(self.max_step > 0.0) {
            return bad("max_step", "must be > 0 (infinity for no limit)");
        }
        if !(self.min_step > 0.0 && self.min_step < 1.0) {
            return bad("min_step", "must lie in (0, 1)");
        }
        if !(self.active_set_epsilon >= 0.0 && self.active_set_epsilon.is_finite()) {
            return bad("active_set_epsilon", "must be finite and >= 0");
        }
        if !(self.initial_penalty > 0.0 && self.initial_penalty.is_finite()) {
            return bad("initial_penalty", "must be finite and > 0");
        }
        if !(self.penalty_growth > 1.0 && self.penalty_growth.is_finite()) {
            return bad("penalty_growth", "must be finite and > 1");
        }
        if !(self.max_penalty >= self.initial_penalty && self.max_penalty.is_finite()) {
            return bad("max_penalty", "must be finite and >= initial_penalty");
        }
        if !(self.violation_reduction > 0.0 && self.violation_reduction < 1.0) {
            return bad("violation_reduction", "must lie in (0, 1)");
        }
        Ok(())
    }
}
