//! Augmented Lagrangian for inequality constraints `c_i(x) ≥ 0` in the Powell–Hestenes–
//! Rockafellar form (docs/design/MATH.md §8.9):
//!
//! `L(x; λ, ρ) = f(x) + Σ_i ψ(c_i(x), λ_i, ρ)`, with
//! `ψ(c, λ, ρ) = −λc + ρ/2·c²` if `c − λ/ρ < 0`, else `−λ²/(2ρ)`,
//!
//! continuously differentiable in `c` with `∂ψ/∂c = −max(0, λ − ρc)`. After an inner solve the
//! multipliers become `λ ← max(0, λ − ρc)`, so `∇L` is the gradient of the ordinary Lagrangian
//! at the updated multipliers.

/// `ψ(c, λ, ρ)` and `∂ψ/∂c`.
pub fn psi(c: f64, lambda: f64, rho: f64) -> (f64, f64) {
    if c - lambda / rho < 0.0 {
        (-lambda * c + 0.5 * rho * c * c, -lambda + rho * c)
    } else {
        (-lambda * lambda / (2.0 * rho), 0.0)
    }
}

/// The merit `L = f + Σ ψ(c_i, λ_i, ρ)`; its gradient `∇f + Σ ∂ψ/∂c_i·∇c_i` goes into `grad`.
/// `jacobian` is row-major `m × n` (row `i` is `∇c_i`).
pub fn merit(
    f: f64,
    grad_f: &[f64],
    c: &[f64],
    jacobian: &[f64],
    lambda: &[f64],
    rho: f64,
    grad: &mut [f64],
) -> f64 {
    let n = grad_f.len();
    grad.copy_from_slice(grad_f);
    let mut value = f;
    for i in 0..c.len() {
        let (p, dp) = psi(c[i], lambda[i], rho);
        value += p;
        if dp != 0.0 {
            for (gj, aj) in grad.iter_mut().zip(&jacobian[i * n..(i + 1) * n]) {
                *gj += dp * aj;
            }
        }
    }
    value
}

/// First-order multiplier update `λ_i ← max(0, λ_i − ρ c_i)`.
pub fn update_multipliers(lambda: &mut [f64], c: &[f64], rho: f64) {
    for (l, ci) in lambda.iter_mut().zip(c) {
        *l = (*l - rho * ci).max(0.0);
    }
}

/// Largest constraint violation `max_i max(0, −c_i)` (0 without constraints).
pub fn max_violation(c: &[f64]) -> f64 {
    c.iter().fold(0.0, |m, ci| m.max(-ci))
}

/// Violation-and-complementarity measure `max_i |min(c_i, λ_i/ρ)|` (0 without constraints):
/// zero exactly when `x` is feasible and every constraint with a positive multiplier is active.
/// The penalty grows when it does not fall by the required factor from one round to the next.
pub fn violation_measure(c: &[f64], lambda: &[f64], rho: f64) -> f64 {
    c.iter()
        .zip(lambda)
        .fold(0.0, |m, (ci, li)| m.max(ci.min(li / rho).abs()))
}
