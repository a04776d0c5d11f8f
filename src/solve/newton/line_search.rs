//! Armijo line search with feasible-step clamping (docs/design/MATH.md §7.5), and step growth on
//! an indefinite Hessian.

// `!(a > b)` is used on purpose: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord)]

use super::{dot, NewtonOptions, NewtonSolver, Workspace};
use crate::solve::problem::Problem;

/// A step on an indefinite Hessian is doubled at most this many times while the energy
/// decreases (up to 64× its Newton length).
const INDEFINITE_MAX_EXPANSIONS: usize = 6;

impl NewtonSolver {
    /// Armijo backtracking along `d_sub` from the state `ws.x` with energy `e0` (§7.5).
    /// On success the problem is at the accepted point, clamped variables have entered the
    /// active set, and `(step, energy)` is returned; on failure the problem is restored.
    pub(super) fn line_search<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
        e0: f64,
        opts: &NewtonOptions,
        expand: bool,
    ) -> Option<(f64, f64)> {
        let st = self.structure.as_ref()?;
        let ws = &mut self.ws;
        let gd = dot(&ws.g_sub, &ws.d_sub);
        if !(gd <= 0.0) {
            return None;
        }
        ws.d_full.fill(0.0);
        st.sub.scatter_vec(&ws.d_sub, &mut ws.d_full);
        // Largest feasible step over free, inactive variables strictly inside their bound.
        let mut a_max = f64::INFINITY;
        for &i in st.sub.to_full() {
            let (d, x, lb) = (ws.d_full[i], ws.x[i], ws.lb[i]);
            if !ws.active[i] && d < 0.0 && lb.is_finite() && x > lb {
                a_max = a_max.min((lb - x) / d);
            }
        }
        let mut a = (2.0 * a_max).min(1.0);
        let trial = |ws: &mut Workspace, problem: &mut P, a: f64| -> f64 {
            for &i in st.sub.to_full() {
                ws.x_trial[i] = (ws.x[i] + a * ws.d_full[i]).max(ws.lb[i]);
            }
            for (i, &f) in st.fixed_mask.iter().enumerate() {
                if f {
                    ws.x_trial[i] = ws.x[i];
                }
            }
            problem.set_vars(&ws.x_trial);
            problem.energy()
        };
        for backtrack in 0..opts.max_backtracks {
            let mut e = trial(ws, problem, a);
            let armijo = e <= e0 + opts.armijo_c1 * a * gd;
            // Round-off regime: the predicted decrease is below the energy's resolution.
            let roundoff = (a * gd).abs() < 1e-8 * e0.abs() && e - e0 <= 1e-10 * e0.abs();
            if e.is_finite() && (armijo || roundoff) {
                if expand && backtrack == 0 {
                    // Double the step while the energy keeps decreasing (and bounds allow),
                    // then return to the best point.
                    let mut expansions = 0;
                    while expansions < INDEFINITE_MAX_EXPANSIONS && 2.0 * a <= a_max {
                        let e2 = trial(ws, problem, 2.0 * a);
                        if !(e2 < e) {
                            break;
                        }
                        a *= 2.0;
                        e = e2;
                        expansions += 1;
                    }
                    if expansions < INDEFINITE_MAX_EXPANSIONS && 2.0 * a <= a_max {
                        // The last trial was rejected: the problem is not at `a`.
                        let _ = trial(ws, problem, a);
                    }
                }
                for (k, &i) in st.sub.to_full().iter().enumerate() {
                    if !ws.active[i]
                        && ws.lb[i].is_finite()
                        && ws.x[i] + a * ws.d_full[i] <= ws.lb[i]
                    {
                        ws.active[i] = true;
                        ws.sub_active[k] = true;
                    }
                }
                return Some((a, e));
            }
            a *= 0.5;
        }
        problem.set_vars(&ws.x);
        None
    }
}
