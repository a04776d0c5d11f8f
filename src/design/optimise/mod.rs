//! Design optimisation (docs/design/MATH.md §8): the objective `J` of the reference form, the
//! flat soft-minimum angle constraint, their adjoint gradients with respect to the (reduced)
//! spline design and the target angle, and equilibrium tracking — as an [`OptProblem`] for the
//! outer optimiser of `solve::optimise`. No I/O.
//!
//! * [`settings`] — weights, the target term, the inner attraction, constraint and re-solve
//!   settings with their defaults and validation;
//! * `objective` — the terms of `J` (where every weight enters), the flat soft-minimum angle
//!   constraint and their adjoint gradients, one part each;
//! * [`problem`] — [`DesignProblem`]: set-up (normalisations `E0`, `l0`, `rk0`), the evaluation
//!   that solves both equilibria and calls the parts of `objective`, the accept hook (warm
//!   starts, `R_ip` anchors, history), checkpoints;
//! * [`quads`] — the flat-quad non-inversion constraint (`min_area`) on the joints of `q`;
//! * `tracking` — one equilibrium followed from accepted iterate to accepted iterate, with the
//!   first-order prediction.
//!
//! [`OptProblem`]: crate::solve::optimise::OptProblem

mod objective;
pub mod problem;
pub mod quads;
pub mod settings;
mod tracking;

pub use problem::{
    AcceptMetric, AcceptedIterate, DesignCheckpoint, DesignError, DesignProblem, DomainCheck,
    Normalisation, ObjectiveTerms, PhaseTimes,
};
pub use settings::{DesignSettings, ObjectiveWeights, TargetTerm};
pub use tracking::SolveInfo;
