//! Limited-memory BFGS inverse Hessian and the box projection of the projected search.
//!
//! The search of [`super::Optimiser`] is a two-metric projection method: variables in the
//! ε-active set (within `ε` of a bound their gradient pushes toward) move by scaled steepest
//! descent, the others by the L-BFGS direction computed from the gradient with the active
//! components removed; trial points are projected onto the box.

use serde::{Deserialize, Serialize};

use crate::solve::vector::dot;

/// A pair is stored only when `sᵀy > CURVATURE_EPS·yᵀy` (with Armijo-only line searches `sᵀy`
/// may be negative or tiny; such a pair would make the inverse Hessian indefinite).
const CURVATURE_EPS: f64 = 2.2e-16;

/// The L-BFGS memory: the last curvature pairs `s = x⁺ − x`, `y = g⁺ − g` (oldest first) and the
/// scaling `γ = sᵀy / yᵀy` of the initial inverse Hessian `γI`, kept across [`LbfgsMemory::clear`].
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct LbfgsMemory {
    s: Vec<Vec<f64>>,
    y: Vec<Vec<f64>>,
    gamma: Option<f64>,
}

impl LbfgsMemory {
    /// An empty memory.
    pub fn new() -> Self {
        Self::default()
    }

    /// Number of stored pairs.
    pub fn len(&self) -> usize {
        self.s.len()
    }

    /// Whether no pair is stored.
    pub fn is_empty(&self) -> bool {
        self.s.is_empty()
    }

    /// Scaling `γ` of the newest pair ever stored, if any.
    pub fn gamma(&self) -> Option<f64> {
        self.gamma
    }

    /// Drops every pair (the scaling `γ` is kept).
    pub fn clear(&mut self) {
        self.s.clear();
        self.y.clear();
    }

    /// Whether every stored vector has length `n` and `γ` is finite and positive.
    pub(crate) fn is_consistent(&self, n: usize) -> bool {
        self.s.len() == self.y.len()
            && self.s.iter().chain(&self.y).all(|v| v.len() == n)
            && self.gamma.is_none_or(|g| g > 0.0 && g.is_finite())
    }

    /// Stores the pair `(s, y)` if it has positive curvature, dropping the oldest pairs beyond
    /// `capacity`. Returns whether it was stored.
    pub fn push(&mut self, s: Vec<f64>, y: Vec<f64>, capacity: usize) -> bool {
        let sy = dot(&s, &y);
        let yy = dot(&y, &y);
        if !(sy > CURVATURE_EPS * yy && sy.is_finite() && yy.is_finite()) {
            return false;
        }
        while self.s.len() >= capacity.max(1) {
            self.s.remove(0);
            self.y.remove(0);
        }
        self.gamma = Some(sy / yy);
        self.s.push(s);
        self.y.push(y);
        true
    }

    /// Replaces `q` by `H q`, with `H` the L-BFGS inverse Hessian (two-loop recursion) whose
    /// initial matrix is `γI`, `γ = default_gamma` while no pair was ever stored. `alpha` is
    /// scratch space.
    pub fn apply(&self, q: &mut [f64], default_gamma: f64, alpha: &mut Vec<f64>) {
        let k = self.s.len();
        alpha.clear();
        alpha.resize(k, 0.0);
        for ((a, s), y) in alpha.iter_mut().zip(&self.s).zip(&self.y).rev() {
            let rho = 1.0 / dot(y, s);
            *a = rho * dot(s, q);
            for (qj, yj) in q.iter_mut().zip(y) {
                *qj -= *a * yj;
            }
        }
        let gamma = self.gamma.unwrap_or(default_gamma);
        for qj in q.iter_mut() {
            *qj *= gamma;
        }
        for ((a, s), y) in alpha.iter().zip(&self.s).zip(&self.y) {
            let rho = 1.0 / dot(y, s);
            let b = rho * dot(y, q);
            for (qj, sj) in q.iter_mut().zip(s) {
                *qj += (a - b) * sj;
            }
        }
    }
}

/// `x` clamped to `[lower, upper]` (bounds validated: `lower ≤ upper`, no NaN).
pub fn clamp(x: f64, lower: f64, upper: f64) -> f64 {
    x.max(lower).min(upper)
}

/// Euclidean norm of the projected gradient `x − P(x − g)`: the gradient on free variables,
/// zero on a bound the gradient pushes against.
pub fn projected_gradient_norm(x: &[f64], g: &[f64], lower: &[f64], upper: &[f64]) -> f64 {
    let mut sum = 0.0;
    for i in 0..x.len() {
        let p = x[i] - clamp(x[i] - g[i], lower[i], upper[i]);
        sum += p * p;
    }
    sum.sqrt()
}

/// Marks in `active` the ε-active variables: within `eps` of a bound that the gradient pushes
/// toward (`g > 0` at the lower, `g < 0` at the upper bound). Returns how many there are.
pub fn epsilon_active_set(
    x: &[f64],
    g: &[f64],
    lower: &[f64],
    upper: &[f64],
    eps: f64,
    active: &mut [bool],
) -> usize {
    let mut count = 0;
    for i in 0..x.len() {
        let a = (x[i] <= lower[i] + eps && g[i] > 0.0) || (x[i] >= upper[i] - eps && g[i] < 0.0);
        active[i] = a;
        count += usize::from(a);
    }
    count
}
