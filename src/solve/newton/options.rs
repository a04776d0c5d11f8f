//! Newton solver options (with their validation) and the errors that keep a solve from
//! starting.

use super::super::sparse::SparseError;
use super::NewtonStatus;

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
    #[error("no factorisation available: call factorise_free_hessian or solve first")]
    NoFactorisation,
    /// The Hessian could not be factorised: the shift overflowed or the values were invalid.
    #[error("free Hessian could not be factorised ({0:?})")]
    FactorisationFailed(NewtonStatus),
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
    /// The caller needs the Hessian at the state where the solve stops (e.g. an adjoint
    /// factorises it there): the evaluation at a predicted stop then prepares the Hessian as
    /// every other one does, instead of the gradient alone
    /// ([`crate::solve::Problem::energy_gradient_without_hessian`]).
    pub hessian_at_stop: bool,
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
            hessian_at_stop: false,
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
