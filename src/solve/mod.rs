//! Numerical engines that know nothing of rods: sparse symmetric factorisation, Newton.
//!
//! * [`sparse`] — symmetric sparse patterns and the sparse Cholesky (the only faer user);
//! * [`problem`] — the small trait an energy exposes to the solver;
//! * [`newton`] — the Newton equilibrium solver of MATH.md §7 (Hessian modification with the
//!   mass metric, negative-curvature steps, bounds with an active set, Armijo line search);
//! * [`bench`] — timing helpers for the factorisation on DER-rod-like patterns.

pub mod bench;
pub mod continuation;
pub mod newton;
pub mod problem;
pub mod sparse;

pub use newton::{
    IterationInfo, NewtonOptions, NewtonReport, NewtonSolver, NewtonStatus, SolveError,
};
pub use problem::Problem;
pub use sparse::{SparseCholesky, SparseError, SubPattern, SymmetricPattern};
