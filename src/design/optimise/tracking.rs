//! Equilibrium tracking inside the design optimisation (docs/design/MATH.md §8.8): every trial
//! design re-solves its equilibrium from the last *accepted* one, with the new rest state and
//! (for the deployed state) the new target angle, after a first-order prediction.
//!
//! The prediction `Δx_f = −H_ff⁻¹ g_f(x_acc; p_new, ᾱ_new)` uses the factorisation kept from the
//! accepted equilibrium. Because `g_f(x_acc; p_acc, ᾱ_acc) = 0` there, this is to first order
//! exactly the predictor `−H_ff⁻¹((∂²E/∂x_f∂p)Δp + H_{f,ᾱ}Δᾱ)` of §8.8, and it costs one gradient
//! pass and one back-solve instead of a mixed product per direction. It is kept only if it
//! lowers the energy.

use crate::linkage::construct::RestLengthMap;
use crate::linkage::model::{Linkage, LinkageError, LinkageSnapshot};
use crate::linkage::problem::LinkageProblem;
use crate::solve::optimise::EvalFailure;
use crate::solve::{NewtonOptions, NewtonSolver, Problem};

/// What one re-solve did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct SolveInfo {
    /// Newton iterations of the re-solve.
    pub iterations: usize,
    /// Whether the first-order prediction was kept.
    pub predicted: bool,
    /// Free-gradient norm at the end of the re-solve.
    pub gradient_norm: f64,
}

/// One equilibrium (the deployed or the flat state) followed through the optimisation.
pub(super) struct TrackedEquilibrium {
    pub(super) problem: LinkageProblem,
    fixed: Vec<usize>,
    /// The pinned average-angle variable (deployed state only).
    control: Option<usize>,
    options: NewtonOptions,
    /// Factorisation of the last successful re-solve (the adjoint solves use it).
    pub(super) solver: NewtonSolver,
    /// Factorisation at the accepted equilibrium (the prediction uses it).
    predictor: NewtonSolver,
    predictor_ready: bool,
    /// Whether `solver` holds the factorisation of the candidate.
    solver_holds_candidate: bool,
    accepted: Linkage,
    /// Whether `problem` holds the last successful re-solve (the candidate for acceptance).
    problem_holds_candidate: bool,
    /// Whether `problem` is in the accepted state (then a re-solve need not restore it).
    problem_is_accepted: bool,
    gradient: Vec<f64>,
    point: Vec<f64>,
    /// Whether re-solves start from the first-order prediction.
    prediction: bool,
    /// Newton iterations of every re-solve, failed ones included.
    total_iterations: usize,
}

impl TrackedEquilibrium {
    /// Tracks the equilibrium `problem` is in, with `fixed` variables (the pinned average angle
    /// `control` among them for the deployed state) and the Newton settings of every re-solve.
    pub(super) fn new(
        problem: LinkageProblem,
        fixed: Vec<usize>,
        control: Option<usize>,
        options: NewtonOptions,
        prediction: bool,
    ) -> Self {
        let n = problem.num_vars();
        // Every converged re-solve is factorised at its final state for the adjoint, so the
        // Hessian of that state's evaluation is always used: skipping it at a predicted stop
        // would only add a gradient pass when the Hessian is computed for the factorisation.
        let options = NewtonOptions {
            hessian_at_stop: true,
            ..options
        };
        TrackedEquilibrium {
            accepted: problem.linkage().clone(),
            problem,
            fixed,
            control,
            options,
            solver: NewtonSolver::new(),
            predictor: NewtonSolver::new(),
            predictor_ready: false,
            solver_holds_candidate: false,
            problem_holds_candidate: false,
            problem_is_accepted: true,
            gradient: vec![0.0; n],
            point: vec![0.0; n],
            prediction,
            total_iterations: 0,
        }
    }

    /// The last accepted equilibrium.
    pub(super) fn accepted(&self) -> &Linkage {
        &self.accepted
    }

    /// Replaces the accepted equilibrium by a snapshot (resuming from a checkpoint) and
    /// factorises the free Hessian there, as the uninterrupted run had it for its prediction.
    pub(super) fn restore_accepted(
        &mut self,
        map: &RestLengthMap,
        snapshot: &LinkageSnapshot,
    ) -> Result<(), LinkageError> {
        self.adopt_accepted(map, snapshot)?;
        // The uninterrupted run had this factorisation for its next prediction; without it the
        // resumed run would differ.
        match self
            .predictor
            .factorise_free_hessian(&mut self.problem, &self.fixed, &self.options)
        {
            Ok(0.0) => {
                self.predictor_ready = true;
                Ok(())
            }
            _ => Err(LinkageError::Invalid(
                "the checkpoint's accepted equilibrium is not stable (its free Hessian cannot be factorised unshifted)".into(),
            )),
        }
    }

    /// Replaces the accepted equilibrium by `snapshot`, a state reached another way (the design
    /// deployed again from flat), without the prediction's factorisation: the settle that must
    /// follow ([`Self::settle`]) brings the state onto this problem's potential and factorises
    /// there. Its attraction was built on another flat state, so the snapshot need not be an
    /// equilibrium of this potential, nor its Hessian definite before the settle.
    pub(super) fn adopt_accepted(
        &mut self,
        map: &RestLengthMap,
        snapshot: &LinkageSnapshot,
    ) -> Result<(), LinkageError> {
        self.accepted.restore_snapshot(map, snapshot)?;
        self.problem_holds_candidate = false;
        self.solver_holds_candidate = false;
        self.problem.restore(&self.accepted)?;
        self.problem_is_accepted = true;
        self.predictor_ready = false;
        Ok(())
    }

    /// Re-solves the equilibrium for the rest parameters `p` and (deployed state) the target
    /// angle, warm-started from the accepted equilibrium, and factorises the free Hessian there
    /// for the adjoint solves. A solve that does not converge within its cap, raises the energy
    /// above the warm start, or ends at an unstable equilibrium (the free Hessian needs a
    /// shift) is a failed evaluation, never a silent value.
    pub(super) fn solve(
        &mut self,
        map: &RestLengthMap,
        p: &[f64],
        target_angle: Option<f64>,
    ) -> Result<SolveInfo, EvalFailure> {
        self.solver_holds_candidate = false;
        self.problem_holds_candidate = false;
        // Most re-solves follow an accepted one, whose state the problem still holds: restoring
        // would copy the whole linkage for nothing.
        if !self.problem_is_accepted {
            self.problem
                .restore(&self.accepted)
                .map_err(|_| EvalFailure::OutOfDomain)?;
        }
        self.problem_is_accepted = false;
        self.problem
            .set_rest_params(map, p)
            .map_err(|_| EvalFailure::OutOfDomain)?;
        self.point.copy_from_slice(self.problem.vars());
        if let (Some(c), Some(a)) = (self.control, target_angle) {
            self.point[c] = a;
            self.problem.set_vars(&self.point);
        }
        let mut start_energy = self.problem.energy();
        if !start_energy.is_finite() {
            return Err(EvalFailure::OutOfDomain);
        }
        let mut info = SolveInfo::default();
        if self.prediction && self.predictor_ready {
            self.gradient.fill(0.0);
            self.problem.gradient(&mut self.gradient);
            if self.gradient.iter().all(|g| g.is_finite())
                && self
                    .predictor
                    .solve_with_last_factor(&mut self.gradient)
                    .is_ok()
            {
                let base = self.point.clone();
                for (x, d) in self.point.iter_mut().zip(&self.gradient) {
                    *x -= d;
                }
                self.problem.set_vars(&self.point);
                let e = self.problem.energy();
                if e < start_energy {
                    start_energy = e;
                    info.predicted = true;
                } else {
                    self.point.copy_from_slice(&base);
                    self.problem.set_vars(&self.point);
                }
            }
        }
        let report = self
            .solver
            .solve(&mut self.problem, &self.fixed, &self.options)
            .map_err(|_| EvalFailure::InnerSolveFailed)?;
        self.total_iterations += report.iterations;
        info.iterations = report.iterations;
        info.gradient_norm = report.free_gradient_norm;
        if !report.converged() {
            tracing::debug!(
                deployed = self.control.is_some(),
                status = ?report.status,
                iterations = report.iterations,
                gradient = report.free_gradient_norm,
                "equilibrium re-solve did not converge"
            );
            return Err(EvalFailure::InnerSolveFailed);
        }
        // Newton's line search accepts rises of up to 1e−10·|E| per iteration in its round-off
        // regime (solve::newton); anything beyond a hundred of those is a real rise.
        let tolerance = 1e-8 * start_energy.abs().max(f64::MIN_POSITIVE);
        if report.energy > start_energy + tolerance {
            return Err(EvalFailure::EnergyIncreased);
        }
        // The adjoint quantities (Hessian, mixed rest derivatives) are exact at the updated
        // source frame (MATH.md §2.10). A converged solve ends at the start of an iteration,
        // after its source-frame update and the energy-gradient-Hessian pass at this state, so
        // the factorisation reuses that Hessian instead of assembling it again.
        let shift = self
            .solver
            .factorise_free_hessian(&mut self.problem, &self.fixed, &self.options)
            .map_err(|_| EvalFailure::InnerSolveFailed)?;
        if shift > 0.0 {
            tracing::debug!(
                deployed = self.control.is_some(),
                shift,
                "equilibrium re-solve converged to a state whose Hessian is not positive definite"
            );
            return Err(EvalFailure::InnerSolveFailed);
        }
        self.problem_holds_candidate = true;
        self.solver_holds_candidate = true;
        Ok(info)
    }

    /// Scales the working attraction of the tracked problem by `factor` (a stage of an
    /// attraction schedule). The problem goes back to the accepted state, which is in
    /// equilibrium again only after [`Self::settle`] (or a restored checkpoint).
    pub(super) fn scale_attraction(&mut self, factor: f64) -> Result<(), LinkageError> {
        self.problem.restore(&self.accepted)?;
        self.problem.scale_attraction(factor);
        self.problem_is_accepted = true;
        self.problem_holds_candidate = false;
        self.solver_holds_candidate = false;
        self.predictor_ready = false;
        Ok(())
    }

    /// Re-solves the accepted equilibrium at its own design (rest parameters `p`, target angle)
    /// with up to `niter` Newton iterations and accepts the result: the settle after
    /// [`Self::scale_attraction`].
    pub(super) fn settle(
        &mut self,
        map: &RestLengthMap,
        p: &[f64],
        target_angle: Option<f64>,
        niter: usize,
    ) -> Result<SolveInfo, EvalFailure> {
        let cap = std::mem::replace(&mut self.options.niter, niter);
        let solved = self.solve(map, p, target_angle);
        self.options.niter = cap;
        let info = solved?;
        self.accept();
        Ok(info)
    }

    /// Newton iterations of every re-solve so far.
    pub(super) fn total_iterations(&self) -> usize {
        self.total_iterations
    }

    /// Makes the last successful re-solve the accepted equilibrium. The caller accepts only
    /// the point it evaluated last, and only after a successful evaluation.
    pub(super) fn accept(&mut self) {
        if self.problem_holds_candidate {
            self.accepted.clone_from(self.problem.linkage());
            self.problem_is_accepted = true;
            self.problem_holds_candidate = false;
            if self.solver_holds_candidate {
                std::mem::swap(&mut self.solver, &mut self.predictor);
                self.predictor_ready = true;
            } else {
                self.predictor_ready = false;
            }
            self.solver_holds_candidate = false;
        }
    }
}
