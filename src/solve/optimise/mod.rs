//! The outer optimiser of design optimisation (docs/design/MATH.md §8.9): bound-constrained
//! L-BFGS inside an augmented-Lagrangian loop for inequality constraints `c_i(x) ≥ 0`.
//!
//! It knows nothing of rods. A problem exposes its variables, box bounds, an objective with
//! gradient whose evaluation may *fail* (an equilibrium re-solve that did not converge, §8.8),
//! constraints with their Jacobian, and a hook called after every accepted iterate. Files by
//! concept:
//!
//! * [`options`] — [`OptimiserOptions`] with defaults and validation, [`OptimiserError`];
//! * [`lbfgs`] — the limited-memory inverse-Hessian (two-loop recursion) and the box projection
//!   with the ε-active set of the two-metric projected search;
//! * [`auglag`] — the Powell–Hestenes–Rockafellar merit for inequalities, the multiplier update
//!   and the violation measures;
//! * `driver` — [`Optimiser::run`]: the iteration, the stopping rules ([`OptimiserStatus`]),
//!   the per-iteration records and the resumable [`OptimiserState`].
//!
//! Determinism: no randomness, every sum in a fixed sequential order. A run resumed from the
//! state an observer saw after iteration `k` repeats the uninterrupted run bit for bit.

pub mod auglag;
mod driver;
pub mod lbfgs;
pub mod options;

#[cfg(test)]
mod tests;

pub use driver::{
    Control, Criterion, IterationRecord, Optimiser, OptimiserReport, OptimiserState,
    OptimiserStatus, Start,
};
pub use lbfgs::LbfgsMemory;
pub use options::{OptimiserError, OptimiserOptions};

/// Why an evaluation of the objective or the constraints failed. A failure is a value, not a
/// panic: the optimiser shortens its step and never accepts a failed point.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize, thiserror::Error,
)]
pub enum EvalFailure {
    /// An inner solve the evaluation depends on (e.g. an equilibrium re-solve) did not converge.
    #[error("inner solve did not converge")]
    InnerSolveFailed,
    /// The inner solve ended at an energy above its warm start (docs/design/MATH.md §8.8).
    #[error("inner solve raised the energy above its warm start")]
    EnergyIncreased,
    /// The point lies outside the region where the functions are defined.
    #[error("point outside the domain")]
    OutOfDomain,
    /// A value or gradient entry is NaN or infinite (also set by the optimiser when a problem
    /// returns such values without reporting a failure).
    #[error("non-finite value or gradient")]
    NonFinite,
}

/// A minimisation problem `min f(x)` subject to `lower ≤ x ≤ upper` and `c(x) ≥ 0`.
///
/// Call order at a trial point: [`OptProblem::evaluate`], then (if there are constraints and the
/// evaluation succeeded) [`OptProblem::constraints`] at the same `x`, so a problem may compute
/// both from one inner solve. [`OptProblem::accept`] is called once an iterate is accepted.
pub trait OptProblem {
    /// Number of variables `n` (fixed for the problem's lifetime).
    fn num_vars(&self) -> usize;

    /// Box bounds. `lower` and `upper` (length `n`) come filled with `−∞` and `+∞`; overwrite
    /// the bounded entries. Every `lower[i] ≤ upper[i]`; equal bounds fix a variable.
    fn bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
        let _ = (lower, upper);
    }

    /// Objective at `x`, with its gradient written into `grad` (length `n`, zero-filled before
    /// the call), or why it could not be evaluated.
    fn evaluate(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, EvalFailure>;

    /// Number of inequality constraints `m`.
    fn num_constraints(&self) -> usize {
        0
    }

    /// Constraint values `c_i(x)` (feasible when `≥ 0`) into `values` (length `m`) and their
    /// gradients into `jacobian`, row-major `m × n` (row `i` is `∇c_i`); both zero-filled
    /// before the call.
    fn constraints(
        &mut self,
        x: &[f64],
        values: &mut [f64],
        jacobian: &mut [f64],
    ) -> Result<(), EvalFailure> {
        let _ = (x, values, jacobian);
        Ok(())
    }

    /// Called after every accepted iterate `x` (the point last evaluated successfully): refresh
    /// warm starts, proximal anchors and the like. Return `true` if that may have changed the
    /// objective or the constraints at `x`; the optimiser then evaluates them again there.
    fn accept(&mut self, x: &[f64]) -> bool {
        let _ = x;
        false
    }
}
