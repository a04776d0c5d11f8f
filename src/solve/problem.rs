//! The trait the Newton solver drives.
//!
//! The solver knows nothing of rods: a problem exposes its variables, energy, gradient, a fixed
//! Hessian sparsity pattern with values, a metric for the Hessian modification (the lumped mass
//! matrix for linkages, docs/design/MATH.md §7.3), optional lower bounds, and two length scales
//! used by the negative-curvature step (§7.4).

use super::sparse::SymmetricPattern;

/// An energy minimisation problem in `n` variables with a sparse symmetric Hessian.
///
/// State model: the problem owns its current variables. [`Problem::set_vars`] moves it to a
/// (trial) point; all evaluations refer to the last point set. Path-dependent problems (DER
/// reference frames) keep a *source* state that only [`Problem::begin_iteration`] updates, so
/// every trial point of one line search is evaluated against the same source (docs/design/MATH.md
/// §2.10, §7.5).
/// A problem's whole state, saved by [`Problem::save_state`] to return to it exactly.
pub struct SavedState {
    vars: Vec<f64>,
    /// What the variables alone do not determine (e.g. a linkage's source frames).
    extra: Option<Box<dyn std::any::Any>>,
}

impl SavedState {
    pub fn new(vars: Vec<f64>, extra: Option<Box<dyn std::any::Any>>) -> Self {
        SavedState { vars, extra }
    }

    pub fn vars(&self) -> &[f64] {
        &self.vars
    }

    pub fn extra<T: 'static>(&self) -> Option<&T> {
        self.extra.as_ref().and_then(|e| e.downcast_ref())
    }
}

pub trait Problem {
    /// Number of variables `n` (fixed for the problem's lifetime).
    fn num_vars(&self) -> usize;

    /// Current variables (length `n`).
    fn vars(&self) -> &[f64];

    /// Moves to the point `x` (length `n`), evaluated relative to the current source state;
    /// e.g. recomputes closest points of an attraction term.
    fn set_vars(&mut self, x: &[f64]);

    /// Called at the start of every Newton iteration (docs/design/MATH.md §7.2 step 1): update
    /// source frames, fold joint rotations (ω → 0), recompute closest points. May change the
    /// *representation* of the current state (the solver re-reads [`Problem::vars`] afterwards)
    /// but must not change the energy.
    fn begin_iteration(&mut self) {}

    /// Energy at the current point. May return `+∞` (or NaN) for an invalid state (e.g. an
    /// inverted element); the line search then backtracks.
    fn energy(&mut self) -> f64;

    /// Gradient at the current point, written into `g` (length `n`; the solver zero-fills it
    /// before the call so implementations may accumulate).
    fn gradient(&mut self, g: &mut [f64]);
    /// Energy and gradient at the current point (`g` zero-filled before the call). The default
    /// calls [`Problem::energy`] and [`Problem::gradient`]; a problem whose gradient pass yields
    /// the energy anyway (or that can prepare its Hessian in the same pass, because the solver
    /// asks for it next in all but the last iteration of a solve) overrides it.
    fn energy_gradient(&mut self, g: &mut [f64]) -> f64 {
        let e = self.energy();
        self.gradient(g);
        e
    }

    /// [`Problem::energy_gradient`] at a point where the solver expects to stop (its gradient
    /// predicted below the tolerance), so that it will likely not ask for the Hessian there: a
    /// problem that prepares its Hessian in the gradient pass can skip that work. If the
    /// solver does ask, [`Problem::hessian_values`] must still be right. The default calls
    /// [`Problem::energy_gradient`].
    fn energy_gradient_without_hessian(&mut self, g: &mut [f64]) -> f64 {
        self.energy_gradient(g)
    }

    /// Sparsity pattern of the Hessian; must not change during the problem's lifetime.
    fn hessian_pattern(&self) -> &SymmetricPattern;

    /// Hessian values in [`Problem::hessian_pattern`] (zero-filled before the call).
    fn hessian_values(&mut self, values: &mut [f64]);

    /// Metric values (e.g. the lumped mass matrix mapped to these variables) in the *same*
    /// pattern, zero-filled before the call; entries may stay 0. The metric should be positive
    /// semi-definite. If it is zero on all free variables the solver falls back to the identity.
    fn metric_values(&mut self, values: &mut [f64]);

    /// Lower bounds (length `n`, `-∞` where unbounded), or `None` if there are none.
    fn lower_bounds(&self) -> Option<&[f64]> {
        None
    }

    /// Characteristic length `L_char` (for linkages the shortest segment rest length): the
    /// negative-curvature step displaces vertices by `10⁻²·L_char` (docs/design/MATH.md §7.4).
    fn characteristic_length(&self) -> f64;

    /// The current state, for [`Problem::restore_state`]. [`Problem::begin_iteration`] may
    /// change what the variables are relative to (a linkage's source frames), so after further
    /// iterations `set_vars` of the saved variables would not return to the same state; a
    /// problem with such a representation saves it too. The default saves the variables.
    fn save_state(&self) -> SavedState {
        SavedState::new(self.vars().to_vec(), None)
    }

    /// Returns to a state [`Problem::save_state`] saved.
    fn restore_state(&mut self, state: &SavedState) {
        self.set_vars(state.vars());
    }

    /// Largest vertex displacement induced by the variable step `d` (length `n`).
    ///
    /// The default, `max_i |d_i|`, is right when all variables are positions; a linkage
    /// overrides it to measure centreline vertices only (angles are not lengths).
    fn displacement_norm(&self, d: &[f64]) -> f64 {
        d.iter().fold(0.0, |m, v| m.max(v.abs()))
    }
}
