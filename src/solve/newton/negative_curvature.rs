//! Negative-curvature steps (docs/design/MATH.md §7.4): on an indefinite Hessian the Newton step
//! is augmented with the scaled, downhill eigenvector of the smallest generalised eigenvalue.

// `!(a > b)` is used on purpose: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::shift::shift_scale;
use super::{dot, NewtonOptions, NewtonSolver, SolveError};
use crate::solve::problem::Problem;

/// Rayleigh quotients within this fraction of `s = ‖H‖/‖M‖` of zero are null modes (rigid
/// motions, round-off), not negative curvature: stepping along them cannot lower the energy.
const NC_NULL_REL: f64 = 1e-10;

impl NewtonSolver {
    /// Adds the scaled, downhill eigenvector of the smallest generalised eigenvalue of (H, M)
    /// to `d_sub` (§7.4). Returns whether a step was added.
    pub(super) fn add_negative_curvature<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        opts: &NewtonOptions,
    ) -> Result<bool, SolveError> {
        let scale_s = shift_scale(self.norm_scale, opts);
        let l_char = problem.characteristic_length();
        if !(l_char > 0.0 && l_char.is_finite()) {
            return Ok(false);
        }
        let st = self.structure.as_mut().ok_or(SolveError::NoFactorisation)?;
        let ws = &mut self.ws;
        let sp = st.sub.pattern();
        // Deterministic start vector, away from any particular eigenvector.
        for (k, v) in ws.v_sub.iter_mut().enumerate() {
            *v = if ws.sub_active[k] {
                0.0
            } else {
                1.0 + 0.5 * (1.7 * k as f64 + 0.3).sin()
            };
        }
        let mut lambda = f64::NAN;
        for _ in 0..opts.nc_max_iters {
            // Shift-invert step: v ← (H + τ s M)⁻¹ M v, then M-normalise.
            sp.sym_matvec(&ws.m_sub, &ws.v_sub, &mut ws.t1);
            st.chol.solve_in_place(&mut ws.t1)?;
            sp.sym_matvec(&ws.m_sub, &ws.t1, &mut ws.t2);
            let mnorm = dot(&ws.t1, &ws.t2).sqrt();
            if !(mnorm > 0.0 && mnorm.is_finite()) {
                return Ok(false);
            }
            for (v, t) in ws.v_sub.iter_mut().zip(&ws.t1) {
                *v = t / mnorm;
            }
            sp.sym_matvec(&ws.h_sub, &ws.v_sub, &mut ws.t2);
            let new_lambda = dot(&ws.v_sub, &ws.t2);
            let done = (new_lambda - lambda).abs() <= opts.nc_tol * new_lambda.abs();
            lambda = new_lambda;
            if done {
                break;
            }
        }
        if !(lambda < -NC_NULL_REL * scale_s) {
            return Ok(false);
        }
        if dot(&ws.v_sub, &ws.g_sub) > 0.0 {
            ws.v_sub.iter_mut().for_each(|v| *v = -*v);
        }
        ws.d_full.fill(0.0);
        st.sub.scatter_vec(&ws.v_sub, &mut ws.d_full);
        let disp = problem.displacement_norm(&ws.d_full);
        if !(disp > 0.0 && disp.is_finite()) {
            return Ok(false);
        }
        let scale = opts.nc_displacement * l_char / disp;
        for (d, v) in ws.d_sub.iter_mut().zip(&ws.v_sub) {
            *d += scale * v;
        }
        Ok(true)
    }
}
