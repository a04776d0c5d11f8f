//! Continuation in one pinned control variable (docs/design/MATH.md §7.7): the deployment drives
//! the average-angle DOF `ᾱ` from its current value to a target in equal steps, predicting each
//! next equilibrium to first order from the factorisation of the current one, then correcting with
//! Newton. Generic over [`Problem`]: it knows nothing of linkages.

use std::time::{Duration, Instant};

use super::newton::{
    NewtonOptions, NewtonReport, NewtonSolver, NewtonStatus, NewtonTimings, SolveError,
};
use super::problem::{Problem, SavedState};

/// How each step's starting point is chosen.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Prediction {
    /// Only shift the control variable (the reference driver's behaviour).
    None,
    /// `x_f += (∂x_f/∂c)·Δ` with `H_ff ∂x_f/∂c = −H_{f,c}`, kept when its energy is finite.
    FirstOrder,
}

#[derive(Clone, Debug, PartialEq)]
pub struct ContinuationOptions {
    pub steps: usize,
    pub step_newton: NewtonOptions,
    pub final_newton: NewtonOptions,
    pub prediction: Prediction,
    /// Whether the starting state is an equilibrium. When it is not (a flat pre-solve that
    /// stopped at its cap), the first step also finishes that solve's work: if its solve fails,
    /// it goes on from where it stopped for a second round of `step_newton.niter` iterations
    /// before the step is bisected (a bisection restarts from the step's start, which would
    /// throw that progress away).
    pub start_is_equilibrium: bool,
    /// A seeded random perturbation of some variables before every step's solve (to break a
    /// symmetric start), or `None`.
    pub perturbation: Option<Perturbation>,
}

/// Before each step's Newton solve (after the prediction), every variable of `vars` moves by
/// `amplitude · u`, `u` uniform in [−1, 1) from a splitmix64 stream seeded by `seed` and the
/// step's goal: the same seed repeats the same path, another seed gives another.
#[derive(Clone, Debug, PartialEq)]
pub struct Perturbation {
    pub vars: Vec<usize>,
    pub amplitude: f64,
    pub seed: u64,
}

impl Perturbation {
    /// Adds the perturbation of the step towards `goal` to `x`.
    fn apply(&self, goal: f64, x: &mut [f64]) {
        let mut state = self.seed ^ goal.to_bits().rotate_left(17);
        for &i in &self.vars {
            // splitmix64 (Steele, Lea, Flood 2014): one 64-bit word per draw.
            state = state.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = state;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            let unit = ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64;
            if let Some(xi) = x.get_mut(i) {
                *xi += self.amplitude * (2.0 * unit - 1.0);
            }
        }
    }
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
    pub factorisations: usize,
    /// Where the step's time went.
    pub timings: StepTimings,
    /// Increments the step was done in: 1, or more when its solve failed and the increment was
    /// bisected (see [`continue_to`]).
    pub substeps: usize,
    pub wall_time_s: f64,
}

/// Where a step's time went.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct StepTimings {
    /// The phases of all the step's Newton solves (a second round and bisected increments
    /// included).
    pub newton: NewtonTimings,
    /// First-order predictions: a refactorisation at the last equilibrium when its last
    /// factorisation was shifted, the sensitivity solve, and the predicted state and its energy.
    pub prediction: Duration,
    /// Saving the state to return to, and restoring it for a bisection.
    pub state_saves: Duration,
}

impl StepTimings {
    /// Adds `other`'s phases to these.
    pub fn accumulate(&mut self, other: &StepTimings) {
        self.newton.accumulate(&other.newton);
        self.prediction += other.prediction;
        self.state_saves += other.state_saves;
    }
}

/// Why a continuation stopped early.
#[derive(Clone, Debug, PartialEq)]
pub struct ContinuationFailure {
    pub step: usize,
    pub status: NewtonStatus,
    /// `‖g_free‖₂` where the failing solve stopped.
    pub residual: f64,
    /// The control value of the last equilibrium reached (the problem is left there).
    pub control_reached: f64,
    /// The control value the failing solve aimed at.
    pub control_goal: f64,
    /// The smallest increment tried, as a fraction of a step (1 for the final solve, which has
    /// no increment to bisect).
    pub smallest_fraction: f64,
}

/// How finely a failing step's increment is bisected before the continuation gives up: down to
/// 1/64 of a step (six halvings). Each halving quarters the prediction error of a smooth path,
/// so six of them reach a state ~4000× closer to the last equilibrium; a step that still fails
/// then is a fold or a jump of the path (the equilibrium does not continue), not a too-long
/// step, and more halvings would only spend Newton iterations.
pub const MIN_STEP_FRACTION: f64 = 1.0 / 64.0;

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
    substeps: usize,
    timings: StepTimings,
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
        factorisations: rep.factorisations,
        timings,
        substeps,
        wall_time_s: started.elapsed().as_secs_f64(),
    }
}

/// Moves `problem`'s variable `control` (which must be listed in `fixed`) to `target` in
/// `opts.steps` equal increments, solving for equilibrium after each, then runs a final solve.
/// A step whose solve does not converge is redone from its last equilibrium in bisected
/// increments: half the step, and after every failure half the increment that failed (after a
/// success the increment doubles again, up to half a step). When an increment of
/// [`MIN_STEP_FRACTION`] of a step fails too, the continuation stops and reports the step, the
/// control value of the last equilibrium and the residual (the problem is left at the failed
/// solve's last iterate).
/// `observer` sees every record as it is produced.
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
    // The equilibrium at the start of the step, to retry from (its whole state: the failed
    // solve's iterations move the frames the variables are relative to).
    let mut last_good = problem.save_state();

    for step in 1..=steps {
        let t = Instant::now();
        let mut timings = StepTimings::default();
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
            &mut timings,
        )?;
        let mut iterations = rep.iterations;
        let mut substeps = 1;
        let mut final_rep = rep;
        if !final_rep.converged() && step == 1 && !opts.start_is_equilibrium {
            tracing::debug!("first step from a rough start: its solve goes on");
            let more = solver.solve(problem, fixed, &opts.step_newton)?;
            timings.newton.accumulate(&more.timings);
            iterations += more.iterations;
            final_rep = more;
        }
        if !final_rep.converged() {
            let bisected = bisect_step(
                problem,
                solver,
                control,
                goal,
                fixed,
                opts,
                final_rep,
                &mut last_good,
                &mut x,
                &mut sensitivity,
                &mut timings,
            )?;
            iterations += bisected.iterations;
            substeps = bisected.substeps;
            final_rep = bisected.last;
            if let Some(smallest_fraction) = bisected.failed_at_fraction {
                report.total_iterations += iterations;
                let record = record(
                    problem, solver, control, &mut g, step, &final_rep, iterations, predicted,
                    substeps, timings, t,
                );
                observer(&record);
                report.steps.push(record);
                report.failure = Some(ContinuationFailure {
                    step,
                    status: final_rep.status,
                    residual: final_rep.free_gradient_norm,
                    control_reached: last_good.vars()[control],
                    control_goal: bisected.failed_goal,
                    smallest_fraction,
                });
                report.wall_time_s = started.elapsed().as_secs_f64();
                return Ok(report);
            }
        }
        report.total_iterations += iterations;
        let t_save = Instant::now();
        last_good = problem.save_state();
        timings.state_saves += t_save.elapsed();
        let record = record(
            problem, solver, control, &mut g, step, &final_rep, iterations, predicted, substeps,
            timings, t,
        );
        observer(&record);
        report.steps.push(record);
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
        1,
        StepTimings {
            newton: rep.timings,
            ..StepTimings::default()
        },
        t,
    );
    observer(&record);
    report.steps.push(record);
    if !rep.converged() {
        report.failure = Some(ContinuationFailure {
            step: steps + 1,
            status: rep.status,
            residual: rep.free_gradient_norm,
            control_reached: last_good.vars()[control],
            control_goal: target,
            smallest_fraction: 1.0,
        });
    }
    report.wall_time_s = started.elapsed().as_secs_f64();
    Ok(report)
}

/// What the bisection of a failed step did.
struct Bisection {
    iterations: usize,
    /// Increments that converged.
    substeps: usize,
    /// The last solve (the one at `goal` when the step was completed).
    last: NewtonReport,
    /// `Some(fraction of a step)` of the smallest increment, which failed: the step is given up.
    failed_at_fraction: Option<f64>,
    /// The control value the last failing solve aimed at.
    failed_goal: f64,
}

/// Redoes a failed step from `last_good` (its start) to `goal` in bisected increments (see
/// [`continue_to`]). On success the problem is at the equilibrium at `goal`; on failure at the
/// iterate of the smallest increment's failed solve; `last_good` holds the last equilibrium
/// reached. `failed` is the report of the full step's solve.
#[allow(clippy::too_many_arguments)]
fn bisect_step<P: Problem + ?Sized>(
    problem: &mut P,
    solver: &mut NewtonSolver,
    control: usize,
    goal: f64,
    fixed: &[usize],
    opts: &ContinuationOptions,
    failed: NewtonReport,
    last_good: &mut SavedState,
    x: &mut [f64],
    sensitivity: &mut [f64],
    timings: &mut StepTimings,
) -> Result<Bisection, SolveError> {
    let full = goal - last_good.vars()[control];
    let mut out = Bisection {
        iterations: 0,
        substeps: 0,
        last: failed,
        failed_at_fraction: None,
        failed_goal: goal,
    };
    // A step of no length (or a non-finite one) has nothing to bisect.
    if full == 0.0 || !full.is_finite() {
        out.failed_at_fraction = Some(1.0);
        return Ok(out);
    }
    let mut increment = 0.5 * full;
    let t_restore = Instant::now();
    problem.restore_state(last_good);
    timings.state_saves += t_restore.elapsed();
    // After a restore the solver's factorisation is of the failed solve's last iterate.
    let mut reuse_factor = false;
    loop {
        let reached = last_good.vars()[control];
        let remaining = goal - reached;
        // The last increment lands exactly on `goal` (no round-off drift from repeated sums).
        let sub_goal = if remaining.abs() <= increment.abs() * (1.0 + 1e-12) {
            goal
        } else {
            reached + increment
        };
        let (rep, _) = advance(
            problem,
            solver,
            control,
            sub_goal,
            fixed,
            opts,
            x,
            sensitivity,
            reuse_factor,
            timings,
        )?;
        out.iterations += rep.iterations;
        // An increment lost in round-off makes no progress: a failure like any other.
        let converged = rep.converged() && sub_goal != reached;
        out.last = rep;
        if converged {
            out.substeps += 1;
            let t_save = Instant::now();
            *last_good = problem.save_state();
            timings.state_saves += t_save.elapsed();
            if sub_goal == goal {
                return Ok(out);
            }
            reuse_factor = true;
            increment = (2.0 * increment).clamp(-(0.5 * full).abs(), (0.5 * full).abs());
            continue;
        }
        tracing::debug!(
            from = reached,
            to = sub_goal,
            status = ?out.last.status,
            "bisected increment failed"
        );
        // The increment, not a shorter last remainder, decides when to give up.
        let fraction = increment.abs() / full.abs();
        if fraction <= MIN_STEP_FRACTION * (1.0 + 1e-12) {
            out.failed_at_fraction = Some(fraction);
            out.failed_goal = sub_goal;
            return Ok(out);
        }
        increment *= 0.5;
        let t_restore = Instant::now();
        problem.restore_state(last_good);
        timings.state_saves += t_restore.elapsed();
        reuse_factor = false;
    }
}

/// Sets the control variable to `goal` (zeroth order), optionally applies the first-order
/// prediction when it lowers the energy, and solves. `reuse_factor`: the solver's current
/// factorisation comes from a solve with these same fixed variables (so it may be reused).
/// The prediction's and the solve's times are added to `timings`.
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
    timings: &mut StepTimings,
) -> Result<(NewtonReport, bool), SolveError> {
    let t_predict = Instant::now();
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
                .factorise_free_hessian(problem, fixed, &opts.step_newton)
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
    if let Some(p) = opts.perturbation.as_ref().filter(|p| p.amplitude > 0.0) {
        x.copy_from_slice(problem.vars());
        p.apply(goal, x);
        problem.set_vars(x);
    }
    timings.prediction += t_predict.elapsed();
    let rep = solver.solve(problem, fixed, &opts.step_newton)?;
    timings.newton.accumulate(&rep.timings);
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
            start_is_equilibrium: true,
            perturbation: None,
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

    /// Runs the chain to t = 2 in 10 steps without prediction, with `niter` Newton iterations
    /// allowed per solve.
    fn run_capped(niter: usize) -> (Chain, ContinuationReport, Vec<StepRecord>) {
        let mut p = Chain::new(6);
        let mut solver = NewtonSolver::new();
        let control = p.n();
        let mut opts = options(Prediction::None);
        opts.step_newton.niter = niter;
        let mut seen = Vec::new();
        let rep = continue_to(
            &mut p,
            &mut solver,
            control,
            2.0,
            &[control],
            &opts,
            &mut |r| seen.push(r.clone()),
        )
        .unwrap();
        (p, rep, seen)
    }

    #[test]
    fn a_step_too_long_for_its_iteration_cap_is_bisected() {
        let (_, whole, _) = run_capped(100);
        let most = whole.steps[..10]
            .iter()
            .map(|s| s.iterations)
            .max()
            .unwrap();
        assert!(whole.steps.iter().all(|s| s.substeps == 1));
        // One iteration fewer than a whole step needs: some steps must be bisected, and each
        // shorter increment converges within the cap.
        let (mut p, rep, seen) = run_capped(most - 1);
        assert!(rep.failure.is_none(), "{:?}", rep.failure);
        assert!(rep.steps.iter().any(|s| s.substeps > 1));
        assert_eq!(seen.len(), 11);
        // The same equilibria at every step's end.
        for (a, b) in rep.steps.iter().zip(&whole.steps) {
            assert_eq!(a.control, b.control);
            assert!((a.energy - b.energy).abs() <= 1e-12 * b.energy.abs().max(1.0));
        }
        let mut g = vec![0.0; p.num_vars()];
        p.gradient(&mut g);
        let free: f64 = g[..p.n()].iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(free < 1e-10, "{free}");
    }

    #[test]
    fn a_step_that_fails_at_the_smallest_increment_reports_where_it_stopped() {
        // One iteration can never reach 1e−10 from a zeroth-order start: every increment fails,
        // down to 1/64 of the first step.
        let (_, rep, seen) = run_capped(1);
        let f = rep.failure.expect("the continuation must fail");
        assert_eq!(f.step, 1);
        assert_eq!(f.control_reached, 0.0);
        assert_eq!(f.smallest_fraction, MIN_STEP_FRACTION);
        assert!((f.control_goal - 0.2 * MIN_STEP_FRACTION).abs() < 1e-15);
        assert_eq!(f.status, NewtonStatus::IterationLimit);
        assert_eq!(seen.len(), 1);
        // The whole step, then halves, quarters, … down to 1/64: seven one-iteration solves.
        assert_eq!(seen[0].iterations, 7);
        assert_eq!(seen[0].substeps, 0);
    }
}
