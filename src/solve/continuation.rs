//! Continuation in one pinned control variable (docs/design/MATH.md §7.7): the deployment drives
//! the average-angle DOF `ᾱ` from its current value to a target in equal steps, predicting each
//! next equilibrium to first order from the factorisation of the current one, then correcting with
//! Newton. Generic over [`Problem`]: it knows nothing of linkages.

use std::time::Instant;

use super::newton::{NewtonOptions, NewtonReport, NewtonSolver, NewtonStatus, SolveError};
use super::problem::Problem;

/// How each step's starting point is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prediction {
    /// Only shift the control variable (the reference driver's behaviour).
    None,
    /// `x_f += (∂x_f/∂c)·Δ` with `H_ff ∂x_f/∂c = −H_{f,c}`, kept only if it does not raise the
    /// energy above the zeroth-order start.
    FirstOrder,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ContinuationOptions {
    pub steps: usize,
    pub step_newton: NewtonOptions,
    pub final_newton: NewtonOptions,
    pub prediction: Prediction,
}

impl ContinuationOptions {
    /// Checks the step count and both Newton option sets; [`continue_to`] calls it first.
    pub fn validate(&self) -> Result<(), SolveError> {
        if self.steps == 0 {
            return Err(SolveError::InvalidOption {
                name: "steps",
                reason: "must be >= 1",
            });
        }
        self.step_newton.validate()?;
        self.final_newton.validate()
    }
}

/// What happened in one step (or the final solve).
#[derive(Clone, Debug, PartialEq)]
pub struct StepRecord {
    /// 1-based step number; `steps + 1` for the final solve.
    pub step: usize,
    /// Value of the control variable at the end of the step.
    pub control: f64,
    pub energy: f64,
    /// `∂E/∂c` at the step's equilibrium (for a deployment: the actuation torque).
    pub torque: f64,
    pub iterations: usize,
    pub free_gradient_norm: f64,
    pub status: NewtonStatus,
    /// Whether the first-order prediction was used as the starting point.
    pub predicted: bool,
    /// Numeric factorisations of the step's last Newton solve (failed shift attempts included).
    pub factorizations: usize,
    /// Time of the last Newton solve by phase: assembly, factorisation, solves, line search,
    /// norm estimates (seconds).
    pub phase_times_s: [f64; 5],
    /// Whether the increment had to be halved (the step was done as two half steps).
    pub halved: bool,
    pub wall_time_s: f64,
}

/// Why a continuation stopped early.
#[derive(Clone, Debug, PartialEq)]
pub struct ContinuationFailure {
    pub step: usize,
    pub status: NewtonStatus,
    /// `‖g_free‖₂` where the failing solve stopped.
    pub residual: f64,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ContinuationReport {
    /// One record per step, then the final solve.
    pub steps: Vec<StepRecord>,
    pub total_iterations: usize,
    pub failure: Option<ContinuationFailure>,
    pub wall_time_s: f64,
}

/// Component `index` of the gradient at the problem's current state: from the solver's last
/// evaluation when it was made there, else computed.
fn gradient_component<P: Problem + ?Sized>(
    problem: &mut P,
    solver: &NewtonSolver,
    index: usize,
    g: &mut [f64],
) -> f64 {
    if let Some(last) = solver.final_gradient() {
        return last[index];
    }
    g.fill(0.0);
    problem.gradient(g);
    g[index]
}

/// The record of a finished step: state read from the problem, solve data from `rep`.
#[allow(clippy::too_many_arguments)]
fn record<P: Problem + ?Sized>(
    problem: &mut P,
    solver: &NewtonSolver,
    control: usize,
    g: &mut [f64],
    step: usize,
    rep: &NewtonReport,
    iterations: usize,
    predicted: bool,
    halved: bool,
    started: Instant,
) -> StepRecord {
    StepRecord {
        step,
        control: problem.vars()[control],
        energy: rep.energy,
        torque: gradient_component(problem, solver, control, g),
        iterations,
        free_gradient_norm: rep.free_gradient_norm,
        status: rep.status,
        predicted,
        factorizations: rep.factorizations,
        phase_times_s: [
            rep.timings.assembly.as_secs_f64(),
            rep.timings.factorization.as_secs_f64(),
            rep.timings.solve.as_secs_f64(),
            rep.timings.line_search.as_secs_f64(),
            rep.timings.norm_estimates.as_secs_f64(),
        ],
        halved,
        wall_time_s: started.elapsed().as_secs_f64(),
    }
}

/// Moves `problem`'s variable `control` (which must be listed in `fixed`) to `target` in
/// `opts.steps` equal increments, solving for equilibrium after each, then runs a final solve.
/// A step whose solve does not converge is retried once as two half steps; if that fails too,
/// the continuation stops and reports the step and its residual (the problem is left at the
/// last state reached). `observer` sees every record as it is produced.
pub fn continue_to<P: Problem + ?Sized>(
    problem: &mut P,
    solver: &mut NewtonSolver,
    control: usize,
    target: f64,
    fixed: &[usize],
    opts: &ContinuationOptions,
    observer: &mut dyn FnMut(&StepRecord),
) -> Result<ContinuationReport, SolveError> {
    opts.validate()?;
    let started = Instant::now();
    let n = problem.num_vars();
    if control >= n {
        return Err(SolveError::FixedIndexOutOfRange { index: control, n });
    }
    let steps = opts.steps;
    let start = problem.vars()[control];
    let delta = (target - start) / steps as f64;
    let mut report = ContinuationReport {
        steps: Vec::with_capacity(steps + 1),
        total_iterations: 0,
        failure: None,
        wall_time_s: 0.0,
    };
    let mut g = vec![0.0; n];
    let mut x = vec![0.0; n];
    let mut sensitivity = vec![0.0; n];
    // The equilibrium at the start of the step, to retry from.
    let mut last_good = problem.vars().to_vec();

    for step in 1..=steps {
        let t = Instant::now();
        let goal = if step == steps {
            target
        } else {
            start + delta * step as f64
        };
        // The first step follows a solve with other fixed variables (the flat pre-solve).
        let (rep, predicted) = advance(
            problem,
            solver,
            control,
            goal,
            fixed,
            opts,
            &mut x,
            &mut sensitivity,
            step > 1,
        )?;
        let mut iterations = rep.iterations;
        let mut halved = false;
        let mut final_rep = rep;
        if !final_rep.converged() {
            // Retry from the last equilibrium with two half increments.
            problem.set_vars(&last_good);
            halved = true;
            iterations = 0;
            let mid = 0.5 * (last_good[control] + goal);
            let mut ok = true;
            for (half, sub_goal) in [mid, goal].into_iter().enumerate() {
                // After restoring the last equilibrium the factorisation is the failed
                // solve's: refactorise for the first half step.
                let (r, _) = advance(
                    problem,
                    solver,
                    control,
                    sub_goal,
                    fixed,
                    opts,
                    &mut x,
                    &mut sensitivity,
                    half == 1,
                )?;
                iterations += r.iterations;
                let converged = r.converged();
                final_rep = r;
                if !converged {
                    ok = false;
                    break;
                }
            }
            if !ok {
                report.total_iterations += iterations;
                let record = record(
                    problem, solver, control, &mut g, step, &final_rep, iterations, predicted,
                    halved, t,
                );
                observer(&record);
                report.steps.push(record);
                report.failure = Some(ContinuationFailure {
                    step,
                    status: final_rep.status,
                    residual: final_rep.free_gradient_norm,
                });
                report.wall_time_s = started.elapsed().as_secs_f64();
                return Ok(report);
            }
        }
        report.total_iterations += iterations;
        let record = record(
            problem, solver, control, &mut g, step, &final_rep, iterations, predicted, halved, t,
        );
        observer(&record);
        report.steps.push(record);
        last_good.copy_from_slice(problem.vars());
    }

    // Final solve at the target.
    let t = Instant::now();
    let rep = solver.solve(problem, fixed, &opts.final_newton)?;
    report.total_iterations += rep.iterations;
    let record = record(
        problem,
        solver,
        control,
        &mut g,
        steps + 1,
        &rep,
        rep.iterations,
        false,
        false,
        t,
    );
    observer(&record);
    report.steps.push(record);
    if !rep.converged() {
        report.failure = Some(ContinuationFailure {
            step: steps + 1,
            status: rep.status,
            residual: rep.free_gradient_norm,
        });
    }
    report.wall_time_s = started.elapsed().as_secs_f64();
    Ok(report)
}

/// Sets the control variable to `goal` (zeroth order), optionally applies the first-order
/// prediction when it lowers the energy, and solves. `reuse_factor`: the solver's current
/// factorisation comes from a solve with these same fixed variables (so it may be reused).
#[allow(clippy::too_many_arguments)]
fn advance<P: Problem + ?Sized>(
    problem: &mut P,
    solver: &mut NewtonSolver,
    control: usize,
    goal: f64,
    fixed: &[usize],
    opts: &ContinuationOptions,
    x: &mut [f64],
    sensitivity: &mut [f64],
    reuse_factor: bool,
) -> Result<(NewtonReport, bool), SolveError> {
    let mut predicted = false;
    let step = goal - problem.vars()[control];
    if opts.prediction == Prediction::FirstOrder {
        // The sensitivity comes from the last unshifted factorisation of the previous solve:
        // it belongs to the iterate one Newton step before the equilibrium (or to the
        // equilibrium itself when the solve took 0 iterations), which at quadratic convergence
        // is as good as a fresh one and costs nothing. Only if that factorisation was shifted
        // is the Hessian refactorised at the equilibrium (source frames updated there first).
        let have_factor = (reuse_factor && solver.last_shift() == Some(0.0)) || {
            problem.begin_iteration();
            solver
                .factorize_free_hessian(problem, fixed, &opts.step_newton)
                .map(|tau| tau == 0.0)
                .unwrap_or(false)
        };
        if have_factor && solver.first_order_sensitivity(control, sensitivity).is_ok() {
            // The prediction is kept whenever its energy is finite. It used to be kept only if
            // its energy was below the zeroth-order state's, but after buckling a linear
            // prediction stretches the rods (a stiff, Newton-cheap error) while the
            // zeroth-order state is far off along the soft modes: on shell02 that test rejected
            // 15 good predictions and doubled the Newton iterations (390 vs 195).
            x.copy_from_slice(problem.vars());
            for (xi, si) in x.iter_mut().zip(sensitivity.iter()) {
                *xi += si * step;
            }
            x[control] = goal;
            problem.set_vars(x);
            let first = problem.energy();
            tracing::debug!(energy = first, "first-order prediction");
            predicted = first.is_finite();
        }
    }
    if !predicted {
        x.copy_from_slice(problem.vars());
        x[control] = goal;
        problem.set_vars(x);
    }
    let rep = solver.solve(problem, fixed, &opts.step_newton)?;
    Ok((rep, predicted))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::sparse::SymmetricPattern;

    /// E(x, t) = Σ_i (x_i⁴/4 + x_i²/2 − t·c_i·x_i) + ½ k Σ (x_{i+1} − x_i)², with the control
    /// `t` stored as the last variable (fixed). Equilibrium: x_i³ + x_i + k(Lx)_i = t c_i.
    struct Chain {
        x: Vec<f64>,
        c: Vec<f64>,
        k: f64,
        pattern: SymmetricPattern,
    }

    impl Chain {
        fn new(n: usize) -> Self {
            let c: Vec<f64> = (0..n).map(|i| 1.0 + 0.3 * i as f64).collect();
            let mut entries = Vec::new();
            for i in 0..n {
                entries.push((i, i));
                entries.push((i, n));
                if i + 1 < n {
                    entries.push((i, i + 1));
                }
            }
            entries.push((n, n));
            Chain {
                x: vec![0.0; n + 1],
                c,
                k: 0.5,
                pattern: SymmetricPattern::from_entries(n + 1, entries).unwrap(),
            }
        }
        fn n(&self) -> usize {
            self.c.len()
        }
    }

    impl Problem for Chain {
        fn num_vars(&self) -> usize {
            self.n() + 1
        }
        fn vars(&self) -> &[f64] {
            &self.x
        }
        fn set_vars(&mut self, x: &[f64]) {
            self.x.copy_from_slice(x);
        }
        fn energy(&mut self) -> f64 {
            let n = self.n();
            let t = self.x[n];
            let mut e = 0.0;
            for i in 0..n {
                let xi = self.x[i];
                e += xi.powi(4) / 4.0 + xi * xi / 2.0 - t * self.c[i] * xi;
                if i + 1 < n {
                    e += 0.5 * self.k * (self.x[i + 1] - xi).powi(2);
                }
            }
            e
        }
        fn gradient(&mut self, g: &mut [f64]) {
            let n = self.n();
            let t = self.x[n];
            for i in 0..n {
                let xi = self.x[i];
                g[i] += xi.powi(3) + xi - t * self.c[i];
                g[n] -= self.c[i] * xi;
                if i + 1 < n {
                    let d = self.k * (self.x[i + 1] - xi);
                    g[i] -= d;
                    g[i + 1] += d;
                }
            }
        }
        fn hessian_pattern(&self) -> &SymmetricPattern {
            &self.pattern
        }
        fn hessian_values(&mut self, v: &mut [f64]) {
            let n = self.n();
            for i in 0..n {
                let xi = self.x[i];
                let mut d = 3.0 * xi * xi + 1.0;
                if i > 0 {
                    d += self.k;
                }
                if i + 1 < n {
                    d += self.k;
                    v[self.pattern.slot(i, i + 1).unwrap()] -= self.k;
                }
                v[self.pattern.slot(i, i).unwrap()] += d;
                v[self.pattern.slot(i, n).unwrap()] -= self.c[i];
            }
        }
        fn metric_values(&mut self, v: &mut [f64]) {
            for i in 0..=self.n() {
                v[self.pattern.slot(i, i).unwrap()] = 1.0;
            }
        }
        fn characteristic_length(&self) -> f64 {
            1.0
        }
    }

    fn options(prediction: Prediction) -> ContinuationOptions {
        let newton = NewtonOptions {
            grad_tol: 1e-10,
            niter: 100,
            ..NewtonOptions::default()
        };
        ContinuationOptions {
            steps: 10,
            step_newton: newton.clone(),
            final_newton: newton,
            prediction,
        }
    }

    fn run(prediction: Prediction) -> (Chain, ContinuationReport) {
        let mut p = Chain::new(6);
        let mut solver = NewtonSolver::new();
        let control = p.n();
        let mut seen = 0;
        let rep = continue_to(
            &mut p,
            &mut solver,
            control,
            2.0,
            &[control],
            &options(prediction),
            &mut |_| seen += 1,
        )
        .unwrap();
        assert_eq!(seen, 11);
        (p, rep)
    }

    #[test]
    fn reaches_the_target_equilibrium() {
        let (mut p, rep) = run(Prediction::FirstOrder);
        assert!(rep.failure.is_none());
        assert_eq!(rep.steps.len(), 11);
        assert_eq!(p.x[p.n()], 2.0);
        let mut g = vec![0.0; p.num_vars()];
        p.gradient(&mut g);
        let free: f64 = g[..p.n()].iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(free < 1e-10, "{free}");
        // Torque = ∂E/∂t = −Σ c_i x_i at the final equilibrium.
        let torque: f64 = -(0..p.n()).map(|i| p.c[i] * p.x[i]).sum::<f64>();
        assert!((rep.steps[10].torque - torque).abs() < 1e-12);
        // Steps are equal increments of the control.
        for (k, s) in rep.steps[..10].iter().enumerate() {
            assert!((s.control - 0.2 * (k + 1) as f64).abs() < 1e-14);
        }
    }

    #[test]
    fn first_order_prediction_saves_newton_iterations() {
        let (_, with) = run(Prediction::FirstOrder);
        let (_, without) = run(Prediction::None);
        assert!(with.steps[..10].iter().all(|s| s.predicted));
        assert!(
            with.total_iterations < without.total_iterations,
            "{} vs {}",
            with.total_iterations,
            without.total_iterations
        );
    }
}
