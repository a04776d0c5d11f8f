//! The smallest generalised eigenpair of the free Hessian and the mass metric, `H v = μ M v`:
//! the stiffness of an equilibrium (paper Fig. 18c; docs/design/MATH.md §2.9 for `M`). It is
//! found by subspace iteration (a block of inverse iterations with Rayleigh–Ritz) with the same
//! factorisation of `H` the Newton solver uses: a few triangular solves per iteration on top
//! of one assembly.

use super::{dot, NewtonOptions, NewtonSolver, NewtonStatus, SolveError};
use crate::solve::problem::Problem;

/// The lowest mode of `H v = μ M v` on the free variables.
#[derive(Clone, Debug, PartialEq)]
pub struct Eigenpair {
    /// `μ` (energy per squared metric length).
    pub value: f64,
    /// The mode, `M`-normalised (`vᵀ M v = 1`), full length with 0 on the fixed variables.
    pub vector: Vec<f64>,
    /// Subspace iterations taken.
    pub iterations: usize,
    /// Relative residual `‖H v − μ M v‖ / (|μ| ‖M v‖)` at the end.
    pub residual: f64,
    pub converged: bool,
}

/// Vectors of the subspace iteration.
const BLOCK: usize = 8;

impl NewtonSolver {
    /// The smallest `μ` of `H_ff v = μ M_ff v` at the problem's current state, `f` = the
    /// variables not in `fixed`. `H_ff` must be positive definite (a stable equilibrium);
    /// otherwise the factorisation needs a shift and this returns
    /// `SolveError::FactorisationFailed(NewtonStatus::InvalidState)`. Stops when the relative
    /// residual is below `tol` or after `max_iterations` (then `converged` is false).
    pub fn smallest_generalised_eigenpair<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        fixed: &[usize],
        opts: &NewtonOptions,
        max_iterations: usize,
        tol: f64,
    ) -> Result<Eigenpair, SolveError> {
        let tau = self.factorise_free_hessian(problem, fixed, opts)?;
        if tau > 0.0 {
            return Err(SolveError::FactorisationFailed(NewtonStatus::InvalidState));
        }
        let st = self.structure.as_mut().ok_or(SolveError::NoFactorisation)?;
        let ws = &mut self.ws;
        let sp = st.sub.pattern();
        ws.m_full.fill(0.0);
        problem.metric_values(&mut ws.m_full);
        st.sub.gather_values(&ws.m_full, &mut ws.m_sub);
        if ws.m_sub.iter().any(|v| !v.is_finite()) {
            return Err(SolveError::FactorisationFailed(NewtonStatus::InvalidState));
        }
        // Subspace iteration with Rayleigh–Ritz: a block of vectors converges to the lowest
        // modes at the rate μ₁/μ_{b+1} instead of plain inverse iteration's μ₁/μ₂, which is
        // close to 1 for a gridshell's clustered soft modes (dome02: 5000 iterations did not
        // reach 1e−8).
        let n = sp.n();
        let b = BLOCK.min(n);
        let mut block: Vec<Vec<f64>> = (0..b)
            .map(|j| {
                (0..n)
                    .map(|k| {
                        1.0 + 0.5 * ((1.7 + 0.61 * j as f64) * k as f64 + 0.3 * j as f64).sin()
                    })
                    .collect()
            })
            .collect();
        let mut h_block = vec![vec![0.0; n]; b];
        let mut m_block = vec![vec![0.0; n]; b];
        let mut value = f64::NAN;
        let mut residual = f64::INFINITY;
        let mut iterations = 0;
        let mut lowest = vec![0.0; n];
        while iterations < max_iterations {
            iterations += 1;
            // W = H⁻¹ M V.
            for v in block.iter_mut() {
                sp.sym_matvec(&ws.m_sub, v, &mut ws.t1);
                st.chol.solve_in_place(&mut ws.t1)?;
                v.copy_from_slice(&ws.t1);
            }
            // M-orthonormalise W (modified Gram–Schmidt; a collapsed vector is replaced).
            for j in 0..b {
                for _pass in 0..2 {
                    for i in 0..j {
                        sp.sym_matvec(&ws.m_sub, &block[i], &mut ws.t2);
                        let c = dot(&block[j], &ws.t2);
                        let (head, tail) = block.split_at_mut(j);
                        for (x, y) in tail[0].iter_mut().zip(&head[i]) {
                            *x -= c * y;
                        }
                    }
                }
                sp.sym_matvec(&ws.m_sub, &block[j], &mut ws.t2);
                let norm = dot(&block[j], &ws.t2).sqrt();
                if !(norm > 0.0 && norm.is_finite()) {
                    return Err(SolveError::FactorisationFailed(NewtonStatus::InvalidState));
                }
                block[j].iter_mut().for_each(|x| *x /= norm);
            }
            // Rayleigh–Ritz: the block's projection of H, diagonalised.
            for j in 0..b {
                sp.sym_matvec(&ws.h_sub, &block[j], &mut h_block[j]);
                sp.sym_matvec(&ws.m_sub, &block[j], &mut m_block[j]);
            }
            let a = nalgebra::DMatrix::from_fn(b, b, |i, j| {
                0.5 * (dot(&block[i], &h_block[j]) + dot(&block[j], &h_block[i]))
            });
            let eig = a.symmetric_eigen();
            let mut order: Vec<usize> = (0..b).collect();
            order.sort_by(|&i, &j| eig.eigenvalues[i].total_cmp(&eig.eigenvalues[j]));
            let combine = |vs: &[Vec<f64>], col: usize, out: &mut Vec<f64>| {
                out.iter_mut().for_each(|x| *x = 0.0);
                for (i, v) in vs.iter().enumerate() {
                    let c = eig.eigenvectors[(i, col)];
                    for (o, x) in out.iter_mut().zip(v) {
                        *o += c * x;
                    }
                }
            };
            let first = order[0];
            value = eig.eigenvalues[first];
            combine(&block, first, &mut lowest);
            combine(&h_block, first, &mut ws.t1); // H v
            combine(&m_block, first, &mut ws.t2); // M v
            let r2: f64 = ws
                .t1
                .iter()
                .zip(&ws.t2)
                .map(|(h, m)| (h - value * m).powi(2))
                .sum();
            residual = r2.sqrt() / (value.abs() * dot(&ws.t2, &ws.t2).sqrt());
            if residual <= tol {
                break;
            }
            // The Ritz vectors, lowest first, start the next iteration.
            let mut next = vec![vec![0.0; n]; b];
            for (k, &col) in order.iter().enumerate() {
                combine(&block, col, &mut next[k]);
            }
            block = next;
        }
        ws.v_sub.copy_from_slice(&lowest);
        let mut vector = vec![0.0; problem.num_vars()];
        st.sub.scatter_vec(&ws.v_sub, &mut vector);
        Ok(Eigenpair {
            value,
            vector,
            iterations,
            residual,
            converged: residual <= tol,
        })
    }
}
