//! The run loop of the outer optimiser: projected L-BFGS iterations on the augmented-Lagrangian
//! merit, the round ends (multiplier and penalty updates), the stopping rules, the observer
//! records and the resumable state.
//!
//! One *iteration* is one search direction with its line search. One *round* is the inner
//! minimisation of the merit at fixed multipliers `λ` and penalty `ρ`; it ends when a
//! convergence criterion holds at the current point. Without constraints there is one round
//! and the method is plain bound-constrained L-BFGS.

// `!(a > b)` is used on purpose: it is also true when a value is NaN. Index loops over several
// parallel slices read more clearly than zipped iterator chains.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

use serde::{Deserialize, Serialize};

use super::auglag::{max_violation, merit, update_multipliers, violation_measure};
use super::lbfgs::{clamp, epsilon_active_set, projected_gradient_norm, LbfgsMemory};
use super::options::{OptimiserError, OptimiserOptions};
use super::{EvalFailure, OptProblem};
use crate::solve::vector::norm2;

/// Which convergence criterion held.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Criterion {
    /// Projected-gradient norm of the merit `≤ pgtol`.
    ProjectedGradient,
    /// Projected-gradient norm `≤ pgtol_relative ×` its value at the start.
    RelativeProjectedGradient,
    /// Relative objective change below `ftol` for `ftol_iters` consecutive iterations.
    ObjectiveChange,
}

/// Outcome of [`Optimiser::run`]: every stop reason is its own value.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum OptimiserStatus {
    /// The criterion held, the constraints are satisfied to `feasibility_tol` and every
    /// constraint with a positive multiplier is active to the same tolerance.
    Converged(Criterion),
    /// The criterion held at the largest penalty while a constraint is still violated by more
    /// than `feasibility_tol` (the constraints are probably incompatible).
    ConvergedInfeasible(Criterion),
    /// The `ftol` rule held while trial steps were being rejected: within the streak of small
    /// objective changes at least one trial point failed its evaluation, so the steps were cut
    /// back by the failures (a fold of the problem's inner solve, a region it cannot evaluate),
    /// not by a flat objective. The point is not shown stationary; its projected gradient is in
    /// the last record.
    Stalled,
    /// `max_iterations` iterations without convergence.
    IterationLimit,
    /// No acceptable step exists down to the smallest trust radius, `min_step · (1 + ‖x‖₂)`:
    /// every trial point, along the L-BFGS direction and then along steepest descent, failed
    /// its evaluation or raised the merit, each failed line search halving the radius below its
    /// shortest trial.
    StepCollapsed,
    /// The starting point could not be evaluated.
    InitialEvaluationFailed(EvalFailure),
    /// [`OptProblem::accept`] reported a change, and the evaluation at the accepted point
    /// then failed; the state holds the accepted point with its values from before the hook.
    AcceptedPointFailed(EvalFailure),
    /// The observer asked to stop.
    Interrupted,
}

impl OptimiserStatus {
    /// Whether the run converged to a feasible point.
    pub fn is_converged(&self) -> bool {
        matches!(self, OptimiserStatus::Converged(_))
    }
}

/// What the observer wants after an iteration.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Control {
    /// Keep going.
    Continue,
    /// Stop with [`OptimiserStatus::Interrupted`]; the state passed with the record resumes.
    Stop,
}

/// What the observer sees after every iteration.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IterationRecord {
    /// 1-based iteration count (over all rounds).
    pub iteration: usize,
    /// Augmented-Lagrangian round (number of multiplier updates before this iteration).
    pub round: usize,
    /// Objective `f` at the current point (after the accept hook).
    pub objective: f64,
    /// Merit `L(x; λ, ρ)` at the current point.
    pub merit: f64,
    /// Projected-gradient norm of the merit at the current point.
    pub projected_gradient_norm: f64,
    /// Largest constraint violation `max(0, −c_i)` at the current point.
    pub max_violation: f64,
    /// Accepted step length `α` along the search direction (0 when no step was accepted).
    pub step_length: f64,
    /// Euclidean length of the accepted step `x⁺ − x` (0 when none was accepted).
    pub step_norm: f64,
    /// Evaluations so far (a point's objective and constraints count as one).
    pub evaluations: usize,
    /// Failed evaluations so far.
    pub failed_evaluations: usize,
    /// Whether a step was accepted (false only for the iteration whose line search failed).
    pub accepted: bool,
    /// Penalty `ρ` in use.
    pub penalty: f64,
}

/// The whole optimiser state at the start of an iteration: enough to resume a run and repeat
/// the uninterrupted one bit for bit (`serde_json` with `float_roundtrip` keeps every bit).
/// All values refer to the current iterate `x` after the accept hook.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OptimiserState {
    /// Current iterate (inside the bounds).
    pub x: Vec<f64>,
    /// Objective `f(x)`.
    pub objective: f64,
    /// `∇f(x)`.
    pub objective_gradient: Vec<f64>,
    /// Constraint values `c(x)`.
    pub constraints: Vec<f64>,
    /// Constraint Jacobian, row-major `m × n`.
    pub constraint_jacobian: Vec<f64>,
    /// Multipliers `λ ≥ 0`.
    pub multipliers: Vec<f64>,
    /// Penalty `ρ`.
    pub penalty: f64,
    /// Merit `L(x; λ, ρ)`.
    pub merit: f64,
    /// `∇L(x; λ, ρ)`.
    pub merit_gradient: Vec<f64>,
    /// L-BFGS pairs and scaling.
    pub memory: LbfgsMemory,
    /// Iterations so far.
    pub iterations: usize,
    /// Evaluations so far.
    pub evaluations: usize,
    /// Failed evaluations so far.
    pub failed_evaluations: usize,
    /// Completed rounds (multiplier updates).
    pub rounds: usize,
    /// Consecutive iterations with a relative objective change below `ftol`.
    pub ftol_streak: usize,
    /// Objective at the start.
    pub initial_objective: f64,
    /// Projected-gradient norm of the merit at the start (reference of `pgtol_relative`).
    pub initial_projected_gradient: f64,
    /// Violation measure at the end of the previous round (at the start: at the start point).
    pub previous_violation_measure: f64,
    /// Trust radius: the longest first trial step of the next line search (`None`: only
    /// `max_step` bounds it, as before any trial was rejected). Set to the accepted step's
    /// length after rejected trials, doubled after a clean full step on it, halved below the
    /// shortest trial after a line search that found no step.
    #[serde(default)]
    pub trust_radius: Option<f64>,
    /// Trial points rejected (failed evaluations) during the current `ftol` streak: a streak
    /// with rejections ends the run as [`OptimiserStatus::Stalled`], not as converged.
    #[serde(default)]
    pub streak_rejections: usize,
}

/// Where [`Optimiser::run`] starts.
#[derive(Debug, Clone)]
pub enum Start<'a> {
    /// A fresh run from this point (projected onto the bounds first).
    Point(&'a [f64]),
    /// Resume from a state an observer saw or a report returned. The problem must be in the
    /// state it had then (warm starts, anchors as after `accept` at `state.x`): the optimiser
    /// neither re-evaluates nor calls the hook on resuming.
    State(Box<OptimiserState>),
}

/// Result of [`Optimiser::run`].
#[derive(Debug, Clone, PartialEq)]
pub struct OptimiserReport {
    /// Why the run stopped.
    pub status: OptimiserStatus,
    /// The final state (the last accepted iterate), resumable; `None` only when the starting
    /// point could not be evaluated.
    pub state: Option<OptimiserState>,
}

/// Bound-constrained L-BFGS in an augmented-Lagrangian loop (see the module docs of
/// [`super`]). Holds validated options; keeps no state between runs.
#[derive(Debug, Clone)]
pub struct Optimiser {
    options: OptimiserOptions,
}

/// Trial-point buffers, allocated once per run.
struct Workspace {
    x: Vec<f64>,
    gf: Vec<f64>,
    c: Vec<f64>,
    jac: Vec<f64>,
    gm: Vec<f64>,
    d: Vec<f64>,
    active: Vec<bool>,
    alpha: Vec<f64>,
}

/// A successfully evaluated trial point, in the workspace buffers.
struct Trial {
    objective: f64,
    merit: f64,
    alpha: f64,
}

/// What one iteration's line search (both directions) did.
struct Search {
    /// The accepted trial point, if any.
    trial: Option<Trial>,
    /// Trial points whose evaluation failed.
    failures: usize,
    /// Length of the shortest trial step tried (∞ when none was).
    shortest: f64,
    /// Whether the accepted direction was shortened to the trust radius.
    capped: bool,
}

fn first_non_finite(v: &[f64]) -> Option<usize> {
    v.iter().position(|a| !a.is_finite())
}

/// Objective and constraints at `x` into the buffers; non-finite values are failures.
fn evaluate_point<P: OptProblem + ?Sized>(
    problem: &mut P,
    x: &[f64],
    gf: &mut [f64],
    c: &mut [f64],
    jac: &mut [f64],
) -> Result<f64, EvalFailure> {
    gf.fill(0.0);
    let f = problem
        .evaluate(x, gf)
        .inspect_err(|failure| tracing::debug!(?failure, "evaluation failed"))?;
    if !f.is_finite() || first_non_finite(gf).is_some() {
        return Err(EvalFailure::NonFinite);
    }
    if !c.is_empty() {
        c.fill(0.0);
        jac.fill(0.0);
        problem.constraints(x, c, jac)?;
        if first_non_finite(c).is_some() || first_non_finite(jac).is_some() {
            return Err(EvalFailure::NonFinite);
        }
    }
    Ok(f)
}

fn relative_change(a: f64, b: f64) -> f64 {
    let d = (a - b).abs();
    if d == 0.0 {
        0.0
    } else {
        d / a.abs().max(b.abs())
    }
}

impl Optimiser {
    /// An optimiser with validated options.
    pub fn new(options: OptimiserOptions) -> Result<Self, OptimiserError> {
        options.validate()?;
        Ok(Self { options })
    }

    /// The options.
    pub fn options(&self) -> &OptimiserOptions {
        &self.options
    }

    /// [`Optimiser::run`] from `x0` without an observer.
    pub fn minimise<P: OptProblem + ?Sized>(
        &self,
        problem: &mut P,
        x0: &[f64],
    ) -> Result<OptimiserReport, OptimiserError> {
        self.run(problem, Start::Point(x0), &mut |_, _| Control::Continue)
    }

    /// Minimises `problem` from `start`. The observer is called after every iteration with its
    /// record and the state from which a resumed run repeats the rest of this one exactly.
    pub fn run<P: OptProblem + ?Sized>(
        &self,
        problem: &mut P,
        start: Start<'_>,
        observer: &mut dyn FnMut(&IterationRecord, &OptimiserState) -> Control,
    ) -> Result<OptimiserReport, OptimiserError> {
        let n = problem.num_vars();
        let m = problem.num_constraints();
        let (lower, upper) = read_bounds(problem, n)?;
        let mut ws = Workspace {
            x: vec![0.0; n],
            gf: vec![0.0; n],
            c: vec![0.0; m],
            jac: vec![0.0; m * n],
            gm: vec![0.0; n],
            d: vec![0.0; n],
            active: vec![false; n],
            alpha: Vec::new(),
        };

        let mut st = match start {
            Start::Point(x0) => match self.initial_state(problem, x0, &mut ws, &lower, &upper)? {
                Ok(st) => st,
                Err(e) => {
                    return Ok(OptimiserReport {
                        status: OptimiserStatus::InitialEvaluationFailed(e),
                        state: None,
                    })
                }
            },
            Start::State(s) => {
                check_state(&s, n, m, &lower, &upper)?;
                *s
            }
        };

        loop {
            let pg = match self.test_convergence(&mut st, &lower, &upper) {
                AtPoint::Stop(status) => return Ok(report(status, st)),
                AtPoint::RoundEnded => continue,
                AtPoint::Iterate { pg } => pg,
            };

            let search = self.line_search(problem, &mut st, &mut ws, &lower, &upper, pg);
            st.iterations += 1;
            let Some(trial) = search.trial else {
                // No step: re-plan from the same point with a radius below every trial tried
                // (the L-BFGS pairs are already dropped), until the radius collapses.
                st.streak_rejections += search.failures;
                let radius = 0.5
                    * search
                        .shortest
                        .min(st.trust_radius.unwrap_or(f64::INFINITY));
                let floor = opts_min_radius(&self.options, &st.x);
                // No trial point at all (every direction non-descent, or a projected step that
                // does not move x) leaves nothing to shrink: that too is a collapse.
                let collapsed = !(radius >= floor) || !search.shortest.is_finite();
                if !collapsed {
                    st.trust_radius = Some(radius);
                }
                let record = self.record(&st, &lower, &upper, 0.0, 0.0, false);
                let control = observer(&record, &st);
                if collapsed {
                    return Ok(report(OptimiserStatus::StepCollapsed, st));
                }
                if control == Control::Stop {
                    return Ok(report(OptimiserStatus::Interrupted, st));
                }
                continue;
            };
            let step_norm = self.move_to_trial(&mut st, &mut ws, &trial, search.failures);
            st.trust_radius = if !self.options.keep_trust_radius {
                None
            } else if search.failures > 0 {
                // The longest step known to evaluate, from here.
                Some(step_norm)
            } else if search.capped && trial.alpha == 1.0 {
                st.trust_radius.map(|r| 2.0 * r)
            } else {
                st.trust_radius
            };

            if problem.accept(&st.x) {
                if let Err(e) = reevaluate_accepted(problem, &mut st, &mut ws) {
                    let record = self.record(&st, &lower, &upper, trial.alpha, step_norm, true);
                    let _ = observer(&record, &st);
                    return Ok(report(OptimiserStatus::AcceptedPointFailed(e), st));
                }
            }

            let record = self.record(&st, &lower, &upper, trial.alpha, step_norm, true);
            if observer(&record, &st) == Control::Stop {
                return Ok(report(OptimiserStatus::Interrupted, st));
            }
        }
    }

    /// The state of a fresh run from `x0`, projected onto the bounds and evaluated there; the
    /// inner `Err` is a failed evaluation of the start (ends the run with a status).
    fn initial_state<P: OptProblem + ?Sized>(
        &self,
        problem: &mut P,
        x0: &[f64],
        ws: &mut Workspace,
        lower: &[f64],
        upper: &[f64],
    ) -> Result<Result<OptimiserState, EvalFailure>, OptimiserError> {
        let opts = &self.options;
        let n = lower.len();
        let m = ws.c.len();
        if x0.len() != n {
            return Err(OptimiserError::DimensionMismatch {
                what: "starting point",
                expected: n,
                got: x0.len(),
            });
        }
        if let Some(index) = first_non_finite(x0) {
            return Err(OptimiserError::NonFiniteInput {
                what: "starting point",
                index,
            });
        }
        let x: Vec<f64> = (0..n).map(|i| clamp(x0[i], lower[i], upper[i])).collect();
        let f = match evaluate_point(problem, &x, &mut ws.gf, &mut ws.c, &mut ws.jac) {
            Err(e) => return Ok(Err(e)),
            Ok(f) => f,
        };
        let multipliers = vec![0.0; m];
        let penalty = opts.initial_penalty;
        let mut merit_gradient = vec![0.0; n];
        let merit_value = merit(
            f,
            &ws.gf,
            &ws.c,
            &ws.jac,
            &multipliers,
            penalty,
            &mut merit_gradient,
        );
        let pg0 = projected_gradient_norm(&x, &merit_gradient, lower, upper);
        let v0 = violation_measure(&ws.c, &multipliers, penalty);
        Ok(Ok(OptimiserState {
            x,
            objective: f,
            objective_gradient: ws.gf.clone(),
            constraints: ws.c.clone(),
            constraint_jacobian: ws.jac.clone(),
            multipliers,
            penalty,
            merit: merit_value,
            merit_gradient,
            memory: LbfgsMemory::new(),
            iterations: 0,
            evaluations: 1,
            failed_evaluations: 0,
            rounds: 0,
            ftol_streak: 0,
            initial_objective: f,
            initial_projected_gradient: pg0,
            previous_violation_measure: v0,
            trust_radius: None,
            streak_rejections: 0,
        }))
    }

    /// Convergence at the current point: a criterion holding ends the round (or the run, when
    /// the point is feasible or the penalty is exhausted); without one the run iterates unless
    /// the iteration limit is reached.
    fn test_convergence(&self, st: &mut OptimiserState, lower: &[f64], upper: &[f64]) -> AtPoint {
        let opts = &self.options;
        let pg = projected_gradient_norm(&st.x, &st.merit_gradient, lower, upper);
        let criterion = if pg <= opts.pgtol {
            Some(Criterion::ProjectedGradient)
        } else if pg <= opts.pgtol_relative * st.initial_projected_gradient {
            Some(Criterion::RelativeProjectedGradient)
        } else if st.ftol_streak >= opts.ftol_iters {
            Some(Criterion::ObjectiveChange)
        } else {
            None
        };
        if let Some(criterion) = criterion {
            let v = violation_measure(&st.constraints, &st.multipliers, st.penalty);
            if v <= opts.feasibility_tol {
                let stalled = criterion == Criterion::ObjectiveChange && st.streak_rejections > 0;
                return AtPoint::Stop(if stalled {
                    OptimiserStatus::Stalled
                } else {
                    OptimiserStatus::Converged(criterion)
                });
            }
            if max_violation(&st.constraints) > opts.feasibility_tol
                && st.penalty >= opts.max_penalty
            {
                return AtPoint::Stop(OptimiserStatus::ConvergedInfeasible(criterion));
            }
            self.end_round(st, v);
            return AtPoint::RoundEnded;
        }
        if st.iterations >= opts.max_iterations {
            return AtPoint::Stop(OptimiserStatus::IterationLimit);
        }
        AtPoint::Iterate { pg }
    }

    /// Accepts the trial point in the workspace: the curvature pair on the merit at fixed
    /// (λ, ρ) enters the memory, the state moves there and the objective-change streak is
    /// updated (with the `failures` of this iteration's line search). Returns the step norm.
    fn move_to_trial(
        &self,
        st: &mut OptimiserState,
        ws: &mut Workspace,
        trial: &Trial,
        failures: usize,
    ) -> f64 {
        let opts = &self.options;
        let n = st.x.len();
        let s: Vec<f64> = (0..n).map(|i| ws.x[i] - st.x[i]).collect();
        let y: Vec<f64> = (0..n).map(|i| ws.gm[i] - st.merit_gradient[i]).collect();
        let step_norm = norm2(&s);
        st.memory.push(s, y, opts.memory);
        let previous_objective = st.objective;
        std::mem::swap(&mut st.x, &mut ws.x);
        std::mem::swap(&mut st.objective_gradient, &mut ws.gf);
        std::mem::swap(&mut st.constraints, &mut ws.c);
        std::mem::swap(&mut st.constraint_jacobian, &mut ws.jac);
        std::mem::swap(&mut st.merit_gradient, &mut ws.gm);
        st.objective = trial.objective;
        st.merit = trial.merit;
        let change = if opts.ftol_against_start {
            let scale = trial
                .objective
                .abs()
                .max(previous_objective.abs())
                .max(st.initial_objective.abs());
            (trial.objective - previous_objective).abs() / scale
        } else {
            relative_change(trial.objective, previous_objective)
        };
        if change < opts.ftol {
            st.ftol_streak += 1;
            st.streak_rejections += failures;
        } else {
            st.ftol_streak = 0;
            st.streak_rejections = 0;
        }
        step_norm
    }

    /// End of a round: multipliers `λ ← max(0, λ − ρc)`; the penalty grows (and the L-BFGS
    /// pairs, which carry the old penalty's curvature, are dropped) when the violation measure
    /// `v` did not fall by `violation_reduction`.
    fn end_round(&self, st: &mut OptimiserState, v: f64) {
        let opts = &self.options;
        update_multipliers(&mut st.multipliers, &st.constraints, st.penalty);
        if v > opts.violation_reduction * st.previous_violation_measure
            && st.penalty < opts.max_penalty
        {
            st.penalty = (st.penalty * opts.penalty_growth).min(opts.max_penalty);
            st.memory.clear();
        }
        st.previous_violation_measure = v;
        st.rounds += 1;
        st.ftol_streak = 0;
        st.streak_rejections = 0;
        refresh_merit(st);
    }

    /// One search direction and its projected backtracking line search from the current point:
    /// the L-BFGS direction, then (its pairs dropped) steepest descent, each no longer than the
    /// trust radius. On success the trial point's values are in the workspace.
    fn line_search<P: OptProblem + ?Sized>(
        &self,
        problem: &mut P,
        st: &mut OptimiserState,
        ws: &mut Workspace,
        lower: &[f64],
        upper: &[f64],
        pg: f64,
    ) -> Search {
        let opts = &self.options;
        let n = st.x.len();
        let eps = opts.active_set_epsilon.min(pg);
        epsilon_active_set(&st.x, &st.merit_gradient, lower, upper, eps, &mut ws.active);
        let default_gamma = 1.0 / norm2(&st.merit_gradient).max(1.0);
        let radius = st.trust_radius.unwrap_or(f64::INFINITY).min(opts.max_step);
        let mut search = Search {
            trial: None,
            failures: 0,
            shortest: f64::INFINITY,
            capped: false,
        };

        let mut use_memory = !st.memory.is_empty();
        loop {
            // Direction: L-BFGS on the free variables, scaled steepest descent on the ε-active.
            let g = &st.merit_gradient;
            let gamma = st.memory.gamma().unwrap_or(default_gamma);
            for i in 0..n {
                ws.d[i] = if ws.active[i] { 0.0 } else { g[i] };
            }
            if use_memory {
                st.memory.apply(&mut ws.d, default_gamma, &mut ws.alpha);
            } else {
                for di in ws.d.iter_mut() {
                    *di *= gamma;
                }
            }
            let mut slope_free = 0.0;
            for i in 0..n {
                if ws.active[i] {
                    ws.d[i] = -gamma * g[i];
                } else {
                    ws.d[i] = -ws.d[i];
                    slope_free += g[i] * ws.d[i];
                }
            }
            let descent = slope_free < 0.0 || (slope_free == 0.0 && !use_memory);
            if descent {
                let length = norm2(&ws.d);
                search.capped = length > radius;
                if search.capped {
                    let scale = radius / length;
                    for di in ws.d.iter_mut() {
                        *di *= scale;
                    }
                    slope_free *= scale;
                }
                let trial = self.backtrack(problem, st, ws, lower, upper, slope_free, &mut search);
                if trial.is_some() {
                    search.trial = trial;
                    return search;
                }
            }
            if !use_memory {
                return search;
            }
            // The quasi-Newton direction failed: forget the pairs, retry steepest descent.
            st.memory.clear();
            use_memory = false;
        }
    }

    /// Projected backtracking along `ws.d` with the two-metric Armijo condition
    /// `L(x(α)) ≤ L(x) + c₁·[α·Σ_free g_i d_i + Σ_active g_i (x_i(α) − x_i)]`; the failures and
    /// the shortest trial go into `search`.
    #[allow(clippy::too_many_arguments)]
    fn backtrack<P: OptProblem + ?Sized>(
        &self,
        problem: &mut P,
        st: &mut OptimiserState,
        ws: &mut Workspace,
        lower: &[f64],
        upper: &[f64],
        slope_free: f64,
        search: &mut Search,
    ) -> Option<Trial> {
        let opts = &self.options;
        let n = st.x.len();
        let min_shrink = opts.backtrack_factor.min(0.1);
        let mut alpha = 1.0;
        for _ in 0..opts.max_backtracks {
            let mut moved = false;
            let mut predicted = alpha * slope_free;
            let mut length2 = 0.0;
            for i in 0..n {
                let xi = clamp(st.x[i] + alpha * ws.d[i], lower[i], upper[i]);
                moved |= xi != st.x[i];
                if ws.active[i] {
                    predicted += st.merit_gradient[i] * (xi - st.x[i]);
                }
                length2 += (xi - st.x[i]) * (xi - st.x[i]);
                ws.x[i] = xi;
            }
            if !moved {
                return None;
            }
            search.shortest = search.shortest.min(length2.sqrt());
            st.evaluations += 1;
            let f = match evaluate_point(problem, &ws.x, &mut ws.gf, &mut ws.c, &mut ws.jac) {
                Ok(f) => f,
                Err(_) => {
                    st.failed_evaluations += 1;
                    search.failures += 1;
                    alpha *= opts.backtrack_factor;
                    continue;
                }
            };
            let value = merit(
                f,
                &ws.gf,
                &ws.c,
                &ws.jac,
                &st.multipliers,
                st.penalty,
                &mut ws.gm,
            );
            if value <= st.merit + opts.armijo_c1 * predicted {
                return Some(Trial {
                    objective: f,
                    merit: value,
                    alpha,
                });
            }
            // Minimiser of the quadratic through L(x), the secant slope and L(x(α)),
            // safeguarded to [min_shrink·α, backtrack_factor·α].
            let slope = predicted / alpha;
            let curvature = value - st.merit - slope * alpha;
            let mut next = opts.backtrack_factor * alpha;
            if curvature > 0.0 && value.is_finite() {
                let q = -slope * alpha * alpha / (2.0 * curvature);
                if q.is_finite() {
                    next = q.clamp(min_shrink * alpha, opts.backtrack_factor * alpha);
                }
            }
            alpha = next;
        }
        None
    }

    fn record(
        &self,
        st: &OptimiserState,
        lower: &[f64],
        upper: &[f64],
        step_length: f64,
        step_norm: f64,
        accepted: bool,
    ) -> IterationRecord {
        IterationRecord {
            iteration: st.iterations,
            round: st.rounds,
            objective: st.objective,
            merit: st.merit,
            projected_gradient_norm: projected_gradient_norm(
                &st.x,
                &st.merit_gradient,
                lower,
                upper,
            ),
            max_violation: max_violation(&st.constraints),
            step_length,
            step_norm,
            evaluations: st.evaluations,
            failed_evaluations: st.failed_evaluations,
            accepted,
            penalty: st.penalty,
        }
    }
}

/// What the convergence test decided at the current point.
enum AtPoint {
    /// The run ends with this status.
    Stop(OptimiserStatus),
    /// A round ended (multipliers and penalty updated): test again.
    RoundEnded,
    /// Iterate on, with the current projected-gradient norm.
    Iterate { pg: f64 },
}

/// The problem's bounds, refused when a lower bound exceeds its upper one (or either is NaN)
/// or a bound excludes every finite value.
fn read_bounds<P: OptProblem + ?Sized>(
    problem: &mut P,
    n: usize,
) -> Result<(Vec<f64>, Vec<f64>), OptimiserError> {
    let mut lower = vec![f64::NEG_INFINITY; n];
    let mut upper = vec![f64::INFINITY; n];
    problem.bounds(&mut lower, &mut upper);
    for i in 0..n {
        if !(lower[i] <= upper[i]) || lower[i] == f64::INFINITY || upper[i] == f64::NEG_INFINITY {
            return Err(OptimiserError::InvalidBounds {
                index: i,
                lower: lower[i],
                upper: upper[i],
            });
        }
    }
    Ok((lower, upper))
}

/// Re-evaluates the objective and constraints at the accepted point after the problem's
/// `accept` hook said they may have changed (warm starts, proximal anchors), and refreshes the
/// merit; a failure is counted and returned.
fn reevaluate_accepted<P: OptProblem + ?Sized>(
    problem: &mut P,
    st: &mut OptimiserState,
    ws: &mut Workspace,
) -> Result<(), EvalFailure> {
    st.evaluations += 1;
    match evaluate_point(problem, &st.x, &mut ws.gf, &mut ws.c, &mut ws.jac) {
        Err(e) => {
            st.failed_evaluations += 1;
            Err(e)
        }
        Ok(f) => {
            std::mem::swap(&mut st.objective_gradient, &mut ws.gf);
            std::mem::swap(&mut st.constraints, &mut ws.c);
            std::mem::swap(&mut st.constraint_jacobian, &mut ws.jac);
            st.objective = f;
            refresh_merit(st);
            Ok(())
        }
    }
}

/// The smallest trust radius at `x`: below it a failed line search ends the run.
fn opts_min_radius(opts: &OptimiserOptions, x: &[f64]) -> f64 {
    opts.min_step * (1.0 + norm2(x))
}

fn report(status: OptimiserStatus, state: OptimiserState) -> OptimiserReport {
    OptimiserReport {
        status,
        state: Some(state),
    }
}

/// Recomputes the merit and its gradient from the stored objective and constraints.
fn refresh_merit(st: &mut OptimiserState) {
    st.merit = merit(
        st.objective,
        &st.objective_gradient,
        &st.constraints,
        &st.constraint_jacobian,
        &st.multipliers,
        st.penalty,
        &mut st.merit_gradient,
    );
}

/// Checks a state to resume against the problem's dimensions and bounds.
fn check_state(
    s: &OptimiserState,
    n: usize,
    m: usize,
    lower: &[f64],
    upper: &[f64],
) -> Result<(), OptimiserError> {
    let dims: [(&'static str, usize, usize); 6] = [
        ("state.x", n, s.x.len()),
        ("state.objective_gradient", n, s.objective_gradient.len()),
        ("state.merit_gradient", n, s.merit_gradient.len()),
        ("state.constraints", m, s.constraints.len()),
        (
            "state.constraint_jacobian",
            m * n,
            s.constraint_jacobian.len(),
        ),
        ("state.multipliers", m, s.multipliers.len()),
    ];
    for (what, expected, got) in dims {
        if expected != got {
            return Err(OptimiserError::DimensionMismatch {
                what,
                expected,
                got,
            });
        }
    }
    if !s.memory.is_consistent(n) {
        return Err(OptimiserError::InvalidState(
            "L-BFGS pairs of the wrong length or a non-positive scaling",
        ));
    }
    let vectors: [(&'static str, &[f64]); 6] = [
        ("state.x", &s.x),
        ("state.objective_gradient", &s.objective_gradient),
        ("state.merit_gradient", &s.merit_gradient),
        ("state.constraints", &s.constraints),
        ("state.constraint_jacobian", &s.constraint_jacobian),
        ("state.multipliers", &s.multipliers),
    ];
    for (what, v) in vectors {
        if let Some(index) = first_non_finite(v) {
            return Err(OptimiserError::NonFiniteInput { what, index });
        }
    }
    let scalars = [
        s.objective,
        s.merit,
        s.penalty,
        s.initial_objective,
        s.initial_projected_gradient,
        s.previous_violation_measure,
    ];
    if let Some(index) = first_non_finite(&scalars) {
        return Err(OptimiserError::NonFiniteInput {
            what: "state scalars (objective, merit, penalty, initial values, violation)",
            index,
        });
    }
    if !(s.penalty > 0.0) {
        return Err(OptimiserError::InvalidState("penalty must be > 0"));
    }
    if s.multipliers.iter().any(|l| !(*l >= 0.0)) {
        return Err(OptimiserError::InvalidState("multipliers must be >= 0"));
    }
    if let Some(index) = (0..n).find(|&i| !(s.x[i] >= lower[i] && s.x[i] <= upper[i])) {
        return Err(OptimiserError::StateOutOfBounds { index });
    }
    Ok(())
}
