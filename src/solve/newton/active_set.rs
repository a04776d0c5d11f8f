//! Lower bounds with an active set (docs/design/MATH.md §7.2): projecting the start onto the
//! bounds, the free gradient with active variables zeroed, and releasing bounds whose gradient
//! points into the interior. Clamping during the line search is in `line_search.rs`.

use super::{norm2, NewtonOptions, NewtonSolver, SolveError, Stop};
use crate::solve::problem::Problem;

impl NewtonSolver {
    /// Copies the bounds and the start into the workspace, projects the start onto the bounds
    /// and marks the variables at a bound as active (the problem is moved only if a variable
    /// was below its bound).
    pub(super) fn project_start_onto_bounds<P: Problem + ?Sized>(
        &mut self,
        problem: &mut P,
    ) -> Result<(), Stop> {
        {
            let ws = &mut self.ws;
            match problem.lower_bounds() {
                Some(lb) => ws.lb.copy_from_slice(lb),
                None => ws.lb.fill(f64::NEG_INFINITY),
            }
            ws.x.copy_from_slice(problem.vars());
        }
        let mut projected = false;
        {
            let st = self.structure.as_ref().ok_or(SolveError::NoFactorisation)?;
            let ws = &mut self.ws;
            ws.active.fill(false);
            ws.sub_active.fill(false);
            for (k, &i) in st.sub.to_full().iter().enumerate() {
                if ws.x[i] <= ws.lb[i] {
                    projected |= ws.x[i] < ws.lb[i];
                    ws.x[i] = ws.lb[i];
                    ws.active[i] = true;
                    ws.sub_active[k] = true;
                }
            }
        }
        if projected {
            problem.set_vars(&self.ws.x);
        }
        Ok(())
    }

    /// Computes `g_sub` (free gradient with active variables zeroed) and returns its norm.
    pub(super) fn free_gradient(&mut self) -> f64 {
        let Some(st) = self.structure.as_ref() else {
            return 0.0;
        };
        let ws = &mut self.ws;
        st.sub.gather_vec(&ws.g, &mut ws.g_sub);
        for (v, &a) in ws.g_sub.iter_mut().zip(&ws.sub_active) {
            if a {
                *v = 0.0;
            }
        }
        norm2(&ws.g_sub)
    }

    /// Releases active variables whose gradient points into the interior (§7.2 step 4).
    pub(super) fn release_bounds(&mut self, gn: f64, opts: &NewtonOptions) -> bool {
        let Some(st) = self.structure.as_ref() else {
            return false;
        };
        let ws = &mut self.ws;
        let threshold = (opts.bound_release_factor * gn).max(opts.grad_tol);
        let mut any = false;
        for (k, &i) in st.sub.to_full().iter().enumerate() {
            if ws.sub_active[k] && -ws.g[i] > threshold {
                ws.sub_active[k] = false;
                ws.active[i] = false;
                any = true;
            }
        }
        any
    }
}
