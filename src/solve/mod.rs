//! Numerical engines that know nothing of rods: sparse symmetric factorisation, Newton, the
//! outer optimiser.
//!
//! * [`sparse`] — symmetric sparse patterns and the sparse Cholesky (the solvers' only way to
//!   faer; the torsion FEM of `rod::section` is the one other faer user);
//! * [`problem`] — the small trait an energy exposes to the solver;
//! * [`newton`] — the Newton equilibrium solver of docs/design/MATH.md §7 (Hessian modification
//!   with the mass metric, negative-curvature steps, bounds with an active set, Armijo line
//!   search);
//! * [`optimise`] — the outer optimiser of design optimisation (MATH.md §8.9): bound-constrained
//!   L-BFGS inside an augmented-Lagrangian loop for inequality constraints, over the
//!   [`OptProblem`] trait, with resumable state;
//! * [`options`] — range checks of options with one wording, and [`options::OptionError`],
//!   which names the option (the job manifest maps it onto `<section>.<option>`);
//! * [`vector`] — `dot` and `norm2` on slices, the one copy every layer uses;
//! * `bench` (test builds only) — timing of the factorisation on DER-rod-like patterns, run by
//!   an ignored test.

#[cfg(test)]
mod bench;
pub mod continuation;
pub mod newton;
pub mod optimise;
pub mod options;
pub mod problem;
pub mod sparse;
#[cfg(feature = "sqp")]
pub mod sqp;
pub mod vector;

pub use newton::{
    IterationInfo, NewtonOptions, NewtonReport, NewtonSolver, NewtonStatus, NewtonTimings,
    SolveError,
};
pub use optimise::{OptProblem, Optimiser, OptimiserOptions, OptimiserStatus};
pub use problem::{Problem, SavedState};
pub use sparse::{SparseCholesky, SparseError, SubPattern, SymmetricPattern};
