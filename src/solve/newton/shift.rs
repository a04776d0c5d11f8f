//! Hessian modification (docs/design/MATH.md §7.3): the reduced Hessian is factored as
//! `H + τ s M` with the τ/β shift schedule when it is not positive definite; the metric `M` and
//! the scale `s = ‖H‖₂/‖M‖₂` are assembled and estimated lazily.

// `!(a > b)` is used on purpose: it is also true when a value is NaN. Index loops mirror the
// CSC formulas (col_ptr ranges).
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

use std::time::Instant;

use super::norm_estimate::lanczos_norm;
use super::{NewtonOptions, NewtonReport, NewtonSolver, NewtonStatus, SolveError, Stop};
use crate::solve::problem::Problem;
use crate::solve::sparse::{SparseError, SymmetricPattern};

/// Per-solve state of the Hessian modification.
#[derive(Debug, Clone, Copy)]
pub(super) struct ShiftState {
    beta: f64,
    beta_min: f64,
}

impl ShiftState {
    /// The schedule's state at the start of a solve (`β` from the options).
    pub(super) fn start(opts: &NewtonOptions) -> Self {
        ShiftState {
            beta: opts.beta,
            beta_min: opts.beta.min(opts.beta_min),
        }
    }
}

impl NewtonSolver {
    /// Assembles the reduced Hessian and factors it, modified to `H + τ s M` with the shift
    /// schedule of §7.3 when it is not positive definite. Returns `τ`.
    ///
    /// The metric `M` and the scale `s = ‖H‖₂/‖M‖₂` are only needed once a shift is: they are
    /// assembled (and `s` estimated) lazily, on the first failed factorisation. Near a stable
    /// equilibrium, i.e. in most iterations of a deployment, neither is computed.
    pub(super) fn assemble_and_factor<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        opts: &NewtonOptions,
        shift: &mut ShiftState,
        report: &mut NewtonReport,
    ) -> Result<f64, Stop> {
        let t0 = Instant::now();
        let st = self.structure.as_mut().ok_or(SolveError::NoFactorisation)?;
        let ws = &mut self.ws;
        ws.h_full.fill(0.0);
        problem.hessian_values(&mut ws.h_full);
        st.sub.gather_values(&ws.h_full, &mut ws.h_sub);
        let sp = st.sub.pattern();
        if ws.h_sub.iter().any(|v| !v.is_finite()) {
            return Err(Stop::Status(NewtonStatus::InvalidState));
        }
        let any_active = ws.sub_active.iter().any(|&a| a);
        if any_active {
            // Active variables are decoupled with a unit diagonal (and no metric), so their
            // step component is exactly 0 while the pattern, and the symbolic analysis, stay.
            decouple_active(sp, &ws.sub_active, &mut ws.h_sub, 1.0);
        }
        // Whether `ws.m_sub` holds the metric at this state (assembled on the first shift).
        let mut metric_current = false;
        report.timings.assembly += t0.elapsed();

        // Shift schedule: τ = 0, then max(4τ, β) until the factorisation succeeds.
        let mut tau = 0.0_f64;
        let outcome = loop {
            if tau > 0.0 {
                if !metric_current {
                    let t1 = Instant::now();
                    ws.m_full.fill(0.0);
                    problem.metric_values(&mut ws.m_full);
                    st.sub.gather_values(&ws.m_full, &mut ws.m_sub);
                    if ws.m_sub.iter().any(|v| !v.is_finite()) {
                        return Err(Stop::Status(NewtonStatus::InvalidState));
                    }
                    if any_active {
                        decouple_active(sp, &ws.sub_active, &mut ws.m_sub, 0.0);
                    }
                    if ws.m_sub.iter().all(|&v| v == 0.0) {
                        // No metric supplied on the free variables: use the identity.
                        for k in 0..sp.n() {
                            if !ws.sub_active[k] {
                                ws.m_sub[sp.diag_slot(k)] = 1.0;
                            }
                        }
                    }
                    metric_current = true;
                    report.timings.assembly += t1.elapsed();
                    // Scale s = ‖H‖₂/‖M‖₂, re-estimated when trace(H) moved by more than the
                    // threshold since the last estimate (kept across the solves of one
                    // structure: a continuation's consecutive Hessians are alike).
                    if opts.hessian_scaled_beta {
                        let tr = sp.trace(&ws.h_sub);
                        let stale = match self.norm_scale {
                            None => true,
                            Some((_, t_est)) => {
                                (tr - t_est).abs() > opts.trace_change_reestimate * t_est.abs()
                            }
                        };
                        if stale {
                            let t2 = Instant::now();
                            let (mask, b1, b2, b3) =
                                (&ws.sub_active, &mut ws.t1, &mut ws.t2, &mut ws.v_sub);
                            let hn = lanczos_norm(sp, &ws.h_sub, mask, b1, b2, b3, opts);
                            let mn = lanczos_norm(sp, &ws.m_sub, mask, b1, b2, b3, opts);
                            let scale = if hn > 0.0 && mn > 0.0 { hn / mn } else { 1.0 };
                            self.norm_scale = Some((scale, tr));
                            report.timings.norm_estimates += t2.elapsed();
                        }
                    }
                }
                let ts = tau * shift_scale(self.norm_scale, opts);
                for ((a, h), mv) in ws.a_sub.iter_mut().zip(&ws.h_sub).zip(&ws.m_sub) {
                    *a = h + ts * mv;
                }
            }
            report.factorisations += 1;
            let t3 = Instant::now();
            let values = if tau == 0.0 { &ws.h_sub } else { &ws.a_sub };
            let result = st.chol.factorise(sp, values, opts.min_pivot_rel);
            report.timings.factorisation += t3.elapsed();
            match result {
                Ok(()) => break Ok(tau),
                Err(SparseError::NotPositiveDefinite { .. }) => {
                    tau = (4.0 * tau).max(shift.beta);
                    if tau > opts.max_shift {
                        break Err(Stop::Status(NewtonStatus::ShiftOverflow));
                    }
                }
                Err(e) => break Err(Stop::Error(e.into())),
            }
        };
        let tau = outcome?;
        shift.beta = (tau / 2.0).max(shift.beta_min);
        self.last_shift = Some(tau);
        report.shifts.push(tau);
        Ok(tau)
    }
}

/// The scale `s` of the metric shift from the last norm estimate `(s, trace)` (1 without
/// `hessian_scaled_beta` or before any estimate).
pub(super) fn shift_scale(norm_scale: Option<(f64, f64)>, opts: &NewtonOptions) -> f64 {
    match norm_scale {
        Some((s, _)) if opts.hessian_scaled_beta => s,
        _ => 1.0,
    }
}

/// Decouples the bound-active variables in the reduced values: their rows and columns are
/// zeroed and their diagonal set to `diag`.
fn decouple_active(sp: &SymmetricPattern, active: &[bool], values: &mut [f64], diag: f64) {
    let (cp, ri) = (sp.col_ptr(), sp.row_idx());
    for c in 0..sp.n() {
        for s in cp[c]..cp[c + 1] {
            let r = ri[s];
            if active[r] || active[c] {
                values[s] = if r == c { diag } else { 0.0 };
            }
        }
    }
}
