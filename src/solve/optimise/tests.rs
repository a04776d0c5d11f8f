//! Tests of the outer optimiser on small problems with known solutions. Iteration counts are
//! printed (`cargo test --lib solve::optimise -- --nocapture`) and recorded in
//! docs/validation.md ("Outer optimiser").

// Index loops mirror the formulas of the small test problems.
#![allow(clippy::needless_range_loop)]

use super::auglag::{merit, psi};
use super::*;

/// Options for tests that check a solution to high accuracy: absolute projected-gradient
/// tolerance only.
fn tight() -> OptimiserOptions {
    OptimiserOptions {
        pgtol: 1e-10,
        pgtol_relative: 0.0,
        ftol: 0.0,
        max_iterations: 2000,
        ..OptimiserOptions::default()
    }
}

/// Runs from `start`, collecting every record.
fn run_collect<P: OptProblem>(
    opt: &Optimiser,
    problem: &mut P,
    start: Start<'_>,
) -> (OptimiserReport, Vec<IterationRecord>) {
    let mut records = Vec::new();
    let report = opt
        .run(problem, start, &mut |r, _| {
            records.push(*r);
            Control::Continue
        })
        .unwrap();
    (report, records)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

/// Chained Rosenbrock `Σ 100(x_{i+1} − x_i²)² + (1 − x_i)²`, minimum 0 at all ones.
struct Rosenbrock {
    n: usize,
}

impl OptProblem for Rosenbrock {
    fn num_vars(&self) -> usize {
        self.n
    }
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalFailure> {
        let mut f = 0.0;
        for i in 0..self.n - 1 {
            let a = x[i + 1] - x[i] * x[i];
            let b = 1.0 - x[i];
            f += 100.0 * a * a + b * b;
            g[i] += -400.0 * a * x[i] - 2.0 * b;
            g[i + 1] += 200.0 * a;
        }
        Ok(f)
    }
}

#[test]
fn rosenbrock_2d() {
    let opt = Optimiser::new(tight()).unwrap();
    let (report, records) = run_collect(&opt, &mut Rosenbrock { n: 2 }, Start::Point(&[-1.2, 1.0]));
    let st = report.state.unwrap();
    println!(
        "Rosenbrock 2D: {:?}, {} iterations, {} evaluations, |x - 1| = {:.1e}, f = {:.1e}",
        report.status,
        st.iterations,
        st.evaluations,
        max_abs_diff(&st.x, &[1.0, 1.0]),
        st.objective
    );
    assert_eq!(
        report.status,
        OptimiserStatus::Converged(Criterion::ProjectedGradient)
    );
    assert!(max_abs_diff(&st.x, &[1.0, 1.0]) < 1e-6);
    assert_eq!(records.len(), st.iterations);
    assert!(records.iter().all(|r| r.accepted));
    // Monotone merit (= objective without constraints), evaluations counted.
    assert!(records.windows(2).all(|w| w[1].objective <= w[0].objective));
    assert_eq!(records.last().unwrap().evaluations, st.evaluations);
}

#[test]
fn rosenbrock_10d() {
    let n = 10;
    let x0: Vec<f64> = (0..n)
        .map(|i| if i % 2 == 0 { -1.2 } else { 1.0 })
        .collect();
    let opt = Optimiser::new(tight()).unwrap();
    let report = opt.minimise(&mut Rosenbrock { n }, &x0).unwrap();
    let st = report.state.unwrap();
    println!(
        "Rosenbrock 10D: {:?}, {} iterations, {} evaluations, |x - 1| = {:.1e}",
        report.status,
        st.iterations,
        st.evaluations,
        max_abs_diff(&st.x, &vec![1.0; n])
    );
    assert!(report.status.is_converged());
    assert!(max_abs_diff(&st.x, &vec![1.0; n]) < 1e-6);
}

#[test]
fn default_options_stop_at_relative_projected_gradient() {
    let opt = Optimiser::new(OptimiserOptions::default()).unwrap();
    let report = opt
        .minimise(&mut Rosenbrock { n: 2 }, &[-1.2, 1.0])
        .unwrap();
    let st = report.state.unwrap();
    println!(
        "Rosenbrock 2D, defaults: {:?} after {} iterations",
        report.status, st.iterations
    );
    assert_eq!(
        report.status,
        OptimiserStatus::Converged(Criterion::RelativeProjectedGradient)
    );
    let pg = lbfgs::projected_gradient_norm(
        &st.x,
        &st.merit_gradient,
        &[f64::NEG_INFINITY; 2],
        &[f64::INFINITY; 2],
    );
    assert!(pg <= 1e-2 * st.initial_projected_gradient);
}

/// `½xᵀQx − bᵀx`, `Q` tridiagonal (4, −1), with `b` chosen so that the solution `x*` and the
/// bound multipliers `μ = ∇f(x*)` are known.
struct BoxQuadratic {
    b: Vec<f64>,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

fn q_times(x: &[f64], out: &mut [f64]) {
    let n = x.len();
    for i in 0..n {
        out[i] += 4.0 * x[i];
        if i > 0 {
            out[i] -= x[i - 1];
        }
        if i + 1 < n {
            out[i] -= x[i + 1];
        }
    }
}

impl OptProblem for BoxQuadratic {
    fn num_vars(&self) -> usize {
        self.b.len()
    }
    fn bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
        lower.copy_from_slice(&self.lower);
        upper.copy_from_slice(&self.upper);
    }
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalFailure> {
        q_times(x, g);
        let mut f = 0.0;
        for i in 0..x.len() {
            f += 0.5 * x[i] * g[i] - self.b[i] * x[i];
        }
        for i in 0..x.len() {
            g[i] -= self.b[i];
        }
        Ok(f)
    }
}

#[test]
fn bound_constrained_quadratic_ends_exactly_on_its_bounds() {
    let inf = f64::INFINITY;
    // x*: lower-active, interior, upper-active, free (unbounded), lower-active (half-bounded),
    // fixed (equal bounds).
    let x_star = [0.0, 0.3, 1.0, 0.5, 0.0, -0.2];
    let mu = [2.0, 0.0, -1.5, 0.0, 0.7, 0.4];
    let lower = vec![0.0, 0.0, 0.0, -inf, 0.0, -0.2];
    let upper = vec![1.0, 1.0, 1.0, inf, inf, -0.2];
    let mut qx = vec![0.0; 6];
    q_times(&x_star, &mut qx);
    let b: Vec<f64> = (0..6).map(|i| qx[i] - mu[i]).collect();
    let mut problem = BoxQuadratic { b, lower, upper };
    let opt = Optimiser::new(tight()).unwrap();
    let report = opt.minimise(&mut problem, &[0.5; 6]).unwrap();
    let st = report.state.unwrap();
    println!(
        "box quadratic: {:?}, {} iterations, {} evaluations, x = {:?}",
        report.status, st.iterations, st.evaluations, st.x
    );
    assert!(report.status.is_converged());
    // Active bounds hold exactly.
    assert_eq!(st.x[0], 0.0);
    assert_eq!(st.x[2], 1.0);
    assert_eq!(st.x[4], 0.0);
    assert_eq!(st.x[5], -0.2);
    assert!(max_abs_diff(&st.x, &x_star) < 1e-9);
    // Bound multipliers: the gradient on active bounds.
    assert!(max_abs_diff(&st.objective_gradient, &mu) < 1e-8);
}

/// `(x − 2)² + (y − 1)²` with one linear constraint `c = k − x − y ≥ 0`.
struct LinearlyConstrained {
    k: f64,
}

impl OptProblem for LinearlyConstrained {
    fn num_vars(&self) -> usize {
        2
    }
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalFailure> {
        g[0] = 2.0 * (x[0] - 2.0);
        g[1] = 2.0 * (x[1] - 1.0);
        Ok((x[0] - 2.0).powi(2) + (x[1] - 1.0).powi(2))
    }
    fn num_constraints(&self) -> usize {
        1
    }
    fn constraints(
        &mut self,
        x: &[f64],
        c: &mut [f64],
        jac: &mut [f64],
    ) -> Result<(), EvalFailure> {
        c[0] = self.k - x[0] - x[1];
        jac[0] = -1.0;
        jac[1] = -1.0;
        Ok(())
    }
}

fn constrained_options() -> OptimiserOptions {
    OptimiserOptions {
        pgtol: 1e-9,
        feasibility_tol: 1e-8,
        ..tight()
    }
}

#[test]
fn active_linear_constraint_reaches_the_kkt_point() {
    let opt = Optimiser::new(constrained_options()).unwrap();
    for x0 in [[0.0, 0.0], [3.0, 3.0]] {
        let (report, records) =
            run_collect(&opt, &mut LinearlyConstrained { k: 1.0 }, Start::Point(&x0));
        let st = report.state.unwrap();
        println!(
            "active constraint from {x0:?}: {:?}, {} iterations, {} rounds, penalty {}, x = {:?}, λ = {:?}",
            report.status, st.iterations, st.rounds, st.penalty, st.x, st.multipliers
        );
        assert_eq!(
            report.status,
            OptimiserStatus::Converged(Criterion::ProjectedGradient)
        );
        assert!(max_abs_diff(&st.x, &[1.0, 0.0]) < 1e-6);
        assert!((st.multipliers[0] - 2.0).abs() < 1e-6);
        assert!(records.last().unwrap().max_violation <= 1e-8);
        assert!(st.rounds >= 1);
    }
}

#[test]
fn inactive_linear_constraint_keeps_a_zero_multiplier() {
    let opt = Optimiser::new(constrained_options()).unwrap();
    let report = opt
        .minimise(&mut LinearlyConstrained { k: 5.0 }, &[0.0, 0.0])
        .unwrap();
    let st = report.state.unwrap();
    println!(
        "inactive constraint: {:?}, {} iterations, {} rounds",
        report.status, st.iterations, st.rounds
    );
    assert!(report.status.is_converged());
    assert!(max_abs_diff(&st.x, &[2.0, 1.0]) < 1e-9);
    assert_eq!(st.multipliers, vec![0.0]);
    assert_eq!(st.rounds, 0);
    assert_eq!(st.penalty, 10.0);
}

/// `x + y` subject to `2 − x² − y² ≥ 0` and `y ≥ −5` as a bound: KKT point `(−1, −1)`,
/// `λ = ½`.
struct Disc;

impl OptProblem for Disc {
    fn num_vars(&self) -> usize {
        2
    }
    fn bounds(&self, lower: &mut [f64], _upper: &mut [f64]) {
        lower[1] = -5.0;
    }
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalFailure> {
        g[0] = 1.0;
        g[1] = 1.0;
        Ok(x[0] + x[1])
    }
    fn num_constraints(&self) -> usize {
        1
    }
    fn constraints(
        &mut self,
        x: &[f64],
        c: &mut [f64],
        jac: &mut [f64],
    ) -> Result<(), EvalFailure> {
        c[0] = 2.0 - x[0] * x[0] - x[1] * x[1];
        jac[0] = -2.0 * x[0];
        jac[1] = -2.0 * x[1];
        Ok(())
    }
}

#[test]
fn nonlinear_constraint_reaches_the_kkt_point() {
    let opt = Optimiser::new(constrained_options()).unwrap();
    let report = opt.minimise(&mut Disc, &[0.0, 0.5]).unwrap();
    let st = report.state.unwrap();
    println!(
        "disc: {:?}, {} iterations, {} evaluations, {} rounds, x = {:?}, λ = {:?}",
        report.status, st.iterations, st.evaluations, st.rounds, st.x, st.multipliers
    );
    assert!(report.status.is_converged());
    assert!(max_abs_diff(&st.x, &[-1.0, -1.0]) < 1e-6);
    assert!((st.multipliers[0] - 0.5).abs() < 1e-6);
}

/// `x ≥ 1` and `x ≤ −1` together: no feasible point.
struct Incompatible;

impl OptProblem for Incompatible {
    fn num_vars(&self) -> usize {
        1
    }
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalFailure> {
        g[0] = 2.0 * x[0];
        Ok(x[0] * x[0])
    }
    fn num_constraints(&self) -> usize {
        2
    }
    fn constraints(
        &mut self,
        x: &[f64],
        c: &mut [f64],
        jac: &mut [f64],
    ) -> Result<(), EvalFailure> {
        c[0] = x[0] - 1.0;
        c[1] = -1.0 - x[0];
        jac[0] = 1.0;
        jac[1] = -1.0;
        Ok(())
    }
}

#[test]
fn incompatible_constraints_end_converged_infeasible() {
    let opt = Optimiser::new(OptimiserOptions {
        max_penalty: 1e6,
        ..constrained_options()
    })
    .unwrap();
    let report = opt.minimise(&mut Incompatible, &[0.3]).unwrap();
    let st = report.state.unwrap();
    println!(
        "incompatible: {:?}, {} iterations, {} rounds, penalty {}",
        report.status, st.iterations, st.rounds, st.penalty
    );
    assert!(matches!(
        report.status,
        OptimiserStatus::ConvergedInfeasible(_)
    ));
    assert!(!report.status.is_converged());
    assert_eq!(st.penalty, 1e6);
    assert!(st.x[0].abs() < 1e-6);
}

/// `Σ ln cosh(x_i − t_i)` (curvature nearly zero far from `t`, so the first quasi-Newton step
/// overshoots by orders of magnitude) whose evaluation fails where any `x_i > 3`.
struct FailingRegion {
    t: [f64; 2],
}

impl OptProblem for FailingRegion {
    fn num_vars(&self) -> usize {
        2
    }
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalFailure> {
        if x.iter().any(|&v| v > 3.0) {
            return Err(EvalFailure::InnerSolveFailed);
        }
        let mut f = 0.0;
        for i in 0..2 {
            let z: f64 = x[i] - self.t[i];
            // ln cosh z = ln(1 + 2 sinh²(z/2)), accurate near 0 (z stays below 10 here).
            f += (2.0 * (0.5 * z).sinh().powi(2)).ln_1p();
            g[i] = z.tanh();
        }
        Ok(f)
    }
}

#[test]
fn failed_evaluations_are_backtracked_out_of() {
    let opt = Optimiser::new(tight()).unwrap();
    let mut worst = f64::NEG_INFINITY;
    let report = opt
        .run(
            &mut FailingRegion { t: [1.0, 0.5] },
            Start::Point(&[-5.0, -4.0]),
            &mut |r, st| {
                assert!(r.accepted);
                worst = worst.max(st.x[0]).max(st.x[1]);
                Control::Continue
            },
        )
        .unwrap();
    let st = report.state.unwrap();
    println!(
        "failing region: {:?}, {} iterations, {} evaluations of which {} failed",
        report.status, st.iterations, st.evaluations, st.failed_evaluations
    );
    assert!(report.status.is_converged());
    assert!(st.failed_evaluations > 0);
    assert!(worst <= 3.0);
    assert!(max_abs_diff(&st.x, &[1.0, 0.5]) < 1e-6);
}

/// Evaluates only at its starting point.
struct FailsAway {
    x0: f64,
}

impl OptProblem for FailsAway {
    fn num_vars(&self) -> usize {
        1
    }
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalFailure> {
        if x[0] != self.x0 {
            return Err(EvalFailure::EnergyIncreased);
        }
        g[0] = 1.0;
        Ok(x[0])
    }
}

#[test]
fn failed_line_searches_re_plan_until_the_trust_radius_collapses() {
    let opt = Optimiser::new(tight()).unwrap();
    let (report, records) = run_collect(&opt, &mut FailsAway { x0: 0.5 }, Start::Point(&[0.5]));
    let st = report.state.unwrap();
    assert_eq!(report.status, OptimiserStatus::StepCollapsed);
    assert_eq!(st.x, vec![0.5]);
    // Every iteration's line search failed and re-planned with a radius below its shortest
    // trial, so the run tried more than one line search before giving up at the floor.
    assert!(records.len() >= 2, "{} records", records.len());
    assert!(records.iter().all(|r| !r.accepted && r.step_length == 0.0));
    assert_eq!(st.failed_evaluations, st.evaluations - 1);
    assert!(st.failed_evaluations > opt.options().max_backtracks);
    let floor = opt.options().min_step * (1.0 + 0.5);
    assert!(st.trust_radius.unwrap() >= floor);
    assert!(st.trust_radius.unwrap() < 1e-6);
}

/// `(x − 10)²`, whose evaluation fails beyond `x > 1`: the minimiser lies behind a wall the
/// steps can approach but never cross.
struct Wall;

impl OptProblem for Wall {
    fn num_vars(&self) -> usize {
        1
    }
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalFailure> {
        if x[0] > 1.0 {
            return Err(EvalFailure::InnerSolveFailed);
        }
        g[0] = 2.0 * (x[0] - 10.0);
        Ok((x[0] - 10.0).powi(2))
    }
}

#[test]
fn an_objective_change_stop_among_rejected_trials_is_a_stall() {
    for keep_trust_radius in [false, true] {
        let opt = Optimiser::new(OptimiserOptions {
            ftol: 1e-6,
            ftol_iters: 3,
            keep_trust_radius,
            ..tight()
        })
        .unwrap();
        let (report, _) = run_collect(&opt, &mut Wall, Start::Point(&[0.1]));
        let st = report.state.unwrap();
        println!(
            "wall, radius kept {keep_trust_radius}: {:?} at x = {} after {} iterations, {} of {} evaluations failed",
            report.status, st.x[0], st.iterations, st.failed_evaluations, st.evaluations
        );
        // The run either stalls on the ftol rule or collapses its radius at the wall; it never
        // calls the point converged, whose gradient is 18.
        assert!(
            matches!(
                report.status,
                OptimiserStatus::Stalled | OptimiserStatus::StepCollapsed
            ),
            "{:?}",
            report.status
        );
        assert!(!report.status.is_converged());
        assert!(st.x[0] <= 1.0 && st.x[0] > 0.99, "x = {}", st.x[0]);
        assert!(st.failed_evaluations > 0);
        if keep_trust_radius {
            // The rejections at the wall set (and shrank) the trust radius.
            assert!(st.trust_radius.unwrap() < 1e-2);
        }
    }
}

#[test]
fn the_trust_radius_shrinks_after_rejections_and_grows_after_clean_full_steps() {
    // Far from the failing region the steps are clean; the first rejection sets the radius to
    // the accepted step and later accepted steps never exceed the radius before them.
    let opt = Optimiser::new(OptimiserOptions {
        keep_trust_radius: true,
        ..tight()
    })
    .unwrap();
    let mut radii = Vec::new();
    let report = opt
        .run(
            &mut FailingRegion { t: [1.0, 0.5] },
            Start::Point(&[-5.0, -4.0]),
            &mut |r, st| {
                radii.push((r.step_norm, st.trust_radius));
                Control::Continue
            },
        )
        .unwrap();
    assert!(report.status.is_converged());
    assert!(radii.iter().any(|(_, r)| r.is_some()));
    for w in radii.windows(2) {
        if let (Some(before), (step, _)) = (w[0].1, w[1]) {
            assert!(
                step <= before * (1.0 + 1e-12),
                "step {step} over radius {before}"
            );
        }
    }
    // Without the kept radius an accepted step forgets it: the next iteration tries the full
    // direction again.
    let opt = Optimiser::new(tight()).unwrap();
    let report = opt
        .run(
            &mut FailingRegion { t: [1.0, 0.5] },
            Start::Point(&[-5.0, -4.0]),
            &mut |r, st| {
                assert!(r.accepted && st.trust_radius.is_none());
                Control::Continue
            },
        )
        .unwrap();
    assert!(report.status.is_converged());
}

#[test]
fn failing_start_is_reported() {
    let opt = Optimiser::new(tight()).unwrap();
    let report = opt
        .minimise(&mut FailingRegion { t: [0.0, 0.0] }, &[4.0, 0.0])
        .unwrap();
    assert_eq!(
        report.status,
        OptimiserStatus::InitialEvaluationFailed(EvalFailure::InnerSolveFailed)
    );
    assert!(report.state.is_none());
    // A problem returning NaN without reporting a failure.
    struct Nan;
    impl OptProblem for Nan {
        fn num_vars(&self) -> usize {
            1
        }
        fn evaluate(&mut self, _x: &[f64], _g: &mut [f64]) -> Result<f64, EvalFailure> {
            Ok(f64::NAN)
        }
    }
    let report = opt.minimise(&mut Nan, &[0.0]).unwrap();
    assert_eq!(
        report.status,
        OptimiserStatus::InitialEvaluationFailed(EvalFailure::NonFinite)
    );
}

/// Rosenbrock + 1: a non-zero minimum, so relative changes become small.
struct ShiftedRosenbrock;

impl OptProblem for ShiftedRosenbrock {
    fn num_vars(&self) -> usize {
        2
    }
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalFailure> {
        Ok(Rosenbrock { n: 2 }.evaluate(x, g)? + 1.0)
    }
}

#[test]
fn ftol_rule_stops_after_ftol_iters_small_changes() {
    for ftol_iters in [1, 3] {
        let opt = Optimiser::new(OptimiserOptions {
            ftol: 1e-3,
            ftol_iters,
            ..tight()
        })
        .unwrap();
        let (report, records) =
            run_collect(&opt, &mut ShiftedRosenbrock, Start::Point(&[-1.2, 1.0]));
        let st = report.state.unwrap();
        assert_eq!(
            report.status,
            OptimiserStatus::Converged(Criterion::ObjectiveChange)
        );
        // Independent replay of the rule on the recorded objectives.
        let mut previous = st.initial_objective;
        let mut streak = 0;
        let mut stop = None;
        for (k, r) in records.iter().enumerate() {
            let rel = (r.objective - previous).abs() / r.objective.abs().max(previous.abs());
            streak = if rel < 1e-3 { streak + 1 } else { 0 };
            previous = r.objective;
            if streak >= ftol_iters {
                stop = Some(k + 1);
                break;
            }
        }
        println!(
            "ftol 1e-3, ftol_iters {ftol_iters}: stopped after {} iterations",
            st.iterations
        );
        assert_eq!(stop, Some(records.len()));
        assert_eq!(st.ftol_streak, ftol_iters);
    }
}

#[test]
fn iteration_limit_is_reported() {
    for max_iterations in [0, 5] {
        let opt = Optimiser::new(OptimiserOptions {
            max_iterations,
            ..tight()
        })
        .unwrap();
        let (report, records) =
            run_collect(&opt, &mut Rosenbrock { n: 2 }, Start::Point(&[-1.2, 1.0]));
        let st = report.state.unwrap();
        assert_eq!(report.status, OptimiserStatus::IterationLimit);
        assert_eq!(st.iterations, max_iterations);
        assert_eq!(records.len(), max_iterations);
        if max_iterations == 0 {
            assert_eq!(st.evaluations, 1);
        }
    }
}

#[test]
fn merit_gradient_matches_central_differences() {
    // f = x0² x1 + sin x2; c0 = x0 x1 − 0.3 (penalty branch: c < λ/ρ), c1 = 2 + x2 − x0²
    // (constant branch: c ≥ λ/ρ), c2 = x1 + x2 (violated, λ = 0).
    let values = |x: &[f64], g: &mut [f64]| -> f64 {
        let (f, gf, c, jac) = (
            x[0] * x[0] * x[1] + x[2].sin(),
            [2.0 * x[0] * x[1], x[0] * x[0], x[2].cos()],
            [x[0] * x[1] - 0.3, 2.0 + x[2] - x[0] * x[0], x[1] + x[2]],
            [x[1], x[0], 0.0, -2.0 * x[0], 0.0, 1.0, 0.0, 1.0, 1.0],
        );
        merit(f, &gf, &c, &jac, &[1.5, 0.2, 0.0], 10.0, g)
    };
    let x = [0.7, -0.4, -0.1];
    let c = [x[0] * x[1] - 0.3, 2.0 + x[2] - x[0] * x[0], x[1] + x[2]];
    assert!(c[0] < 1.5 / 10.0 && c[1] > 0.2 / 10.0 && c[2] < 0.0);
    let mut g = [0.0; 3];
    values(&x, &mut g);
    let h = 1e-6;
    let mut scratch = [0.0; 3];
    let mut worst: f64 = 0.0;
    for i in 0..3 {
        let (mut xp, mut xm) = (x, x);
        xp[i] += h;
        xm[i] -= h;
        let fd = (values(&xp, &mut scratch) - values(&xm, &mut scratch)) / (2.0 * h);
        worst = worst.max((fd - g[i]).abs());
    }
    println!("merit gradient vs central differences: max error {worst:.1e}");
    assert!(worst < 1e-8);
    // ψ and ∂ψ/∂c are continuous at the switch c = λ/ρ.
    let (lambda, rho) = (1.5, 10.0);
    let kink = lambda / rho;
    let (a, da) = psi(kink - 1e-12, lambda, rho);
    let (b, db) = psi(kink + 1e-12, lambda, rho);
    assert!((a - b).abs() < 1e-11 && (da - db).abs() < 1e-10);
}

/// Rosenbrock on the disc `x² + y² ≤ 1.5`, box `x ≤ 0.95`, with a proximal term
/// `w/2·|x − anchor|²` whose anchor the accept hook moves to every accepted iterate.
struct ProximalRosenbrock {
    anchor: Vec<f64>,
    w: f64,
    accepted: usize,
}

impl OptProblem for ProximalRosenbrock {
    fn num_vars(&self) -> usize {
        2
    }
    fn bounds(&self, _lower: &mut [f64], upper: &mut [f64]) {
        upper[0] = 0.95;
    }
    fn evaluate(&mut self, x: &[f64], g: &mut [f64]) -> Result<f64, EvalFailure> {
        let mut f = Rosenbrock { n: 2 }.evaluate(x, g)?;
        for i in 0..2 {
            let d = x[i] - self.anchor[i];
            f += 0.5 * self.w * d * d;
            g[i] += self.w * d;
        }
        Ok(f)
    }
    fn num_constraints(&self) -> usize {
        1
    }
    fn constraints(
        &mut self,
        x: &[f64],
        c: &mut [f64],
        jac: &mut [f64],
    ) -> Result<(), EvalFailure> {
        c[0] = 1.5 - x[0] * x[0] - x[1] * x[1];
        jac[0] = -2.0 * x[0];
        jac[1] = -2.0 * x[1];
        Ok(())
    }
    fn accept(&mut self, x: &[f64]) -> bool {
        self.anchor.copy_from_slice(x);
        self.accepted += 1;
        true
    }
}

#[test]
fn resumed_run_repeats_the_uninterrupted_run_bit_for_bit() {
    let x0 = [-1.2, 1.0];
    let problem = || ProximalRosenbrock {
        anchor: x0.to_vec(),
        w: 1.0,
        accepted: 0,
    };
    let opt = Optimiser::new(constrained_options()).unwrap();
    let (full, full_records) = run_collect(&opt, &mut problem(), Start::Point(&x0));
    let full_state = full.state.unwrap();
    println!(
        "proximal Rosenbrock on a disc: {:?}, {} iterations, {} evaluations, {} rounds, x = {:?}, λ = {:?}",
        full.status,
        full_state.iterations,
        full_state.evaluations,
        full_state.rounds,
        full_state.x,
        full_state.multipliers
    );
    assert!(full.status.is_converged());
    assert!(full_state.rounds >= 2);
    // Constrained minimum of Rosenbrock on the disc: active constraint, positive multiplier.
    assert!(full_state.constraints[0].abs() < 1e-8 && full_state.multipliers[0] > 0.0);

    for k in [1, full_state.iterations / 2, full_state.iterations - 1] {
        // Interrupted after iteration k, checkpoint through JSON.
        let mut first = problem();
        let mut checkpoint = None;
        let interrupted = opt
            .run(&mut first, Start::Point(&x0), &mut |r, st| {
                if r.iteration == k {
                    checkpoint = Some(serde_json::to_string(st).unwrap());
                    Control::Stop
                } else {
                    Control::Continue
                }
            })
            .unwrap();
        assert_eq!(interrupted.status, OptimiserStatus::Interrupted);
        let state: OptimiserState = serde_json::from_str(&checkpoint.unwrap()).unwrap();
        assert_eq!(Some(&state), interrupted.state.as_ref());

        // A fresh problem restored to its state at the checkpoint (its anchor), then resumed.
        let mut second = problem();
        second.anchor = state.x.clone();
        let (resumed, records) = run_collect(&opt, &mut second, Start::State(Box::new(state)));
        assert_eq!(resumed.status, full.status);
        let resumed_state = resumed.state.unwrap();
        assert_eq!(
            serde_json::to_string(&resumed_state).unwrap(),
            serde_json::to_string(&full_state).unwrap(),
            "resume after iteration {k}"
        );
        assert_eq!(
            serde_json::to_string(&records).unwrap(),
            serde_json::to_string(&full_records[k..]).unwrap()
        );
        assert_eq!(first.accepted + second.accepted, full_state.iterations);
    }
}

#[test]
fn invalid_inputs_are_errors() {
    let opt = Optimiser::new(tight()).unwrap();
    assert_eq!(
        opt.minimise(&mut Rosenbrock { n: 2 }, &[1.0]),
        Err(OptimiserError::DimensionMismatch {
            what: "starting point",
            expected: 2,
            got: 1
        })
    );
    assert!(matches!(
        opt.minimise(&mut Rosenbrock { n: 2 }, &[1.0, f64::NAN]),
        Err(OptimiserError::NonFiniteInput { index: 1, .. })
    ));
    let mut crossed = BoxQuadratic {
        b: vec![0.0; 2],
        lower: vec![0.0, 1.0],
        upper: vec![1.0, 0.0],
    };
    assert!(matches!(
        opt.minimise(&mut crossed, &[0.5, 0.5]),
        Err(OptimiserError::InvalidBounds { index: 1, .. })
    ));
    // A state of another problem's size.
    let state = opt
        .minimise(&mut Rosenbrock { n: 2 }, &[0.0, 0.0])
        .unwrap()
        .state
        .unwrap();
    assert!(matches!(
        opt.run(
            &mut Rosenbrock { n: 3 },
            Start::State(Box::new(state)),
            &mut |_, _| Control::Continue
        ),
        Err(OptimiserError::DimensionMismatch {
            what: "state.x",
            ..
        })
    ));
}

#[test]
fn options_validation_names_the_option() {
    assert!(OptimiserOptions::default().validate().is_ok());
    type Edit = fn(&mut OptimiserOptions);
    let cases: [(&str, Edit); 16] = [
        ("memory", |o| o.memory = 0),
        ("ftol", |o| o.ftol = -1.0),
        ("ftol_iters", |o| o.ftol_iters = 0),
        ("pgtol", |o| o.pgtol = f64::NAN),
        ("pgtol_relative", |o| o.pgtol_relative = 1.0),
        ("feasibility_tol", |o| o.feasibility_tol = 0.0),
        ("armijo_c1", |o| o.armijo_c1 = 1.0),
        ("backtrack_factor", |o| o.backtrack_factor = 0.0),
        ("max_backtracks", |o| o.max_backtracks = 0),
        ("max_step", |o| o.max_step = 0.0),
        ("active_set_epsilon", |o| o.active_set_epsilon = -1e-3),
        ("initial_penalty", |o| o.initial_penalty = 0.0),
        ("penalty_growth", |o| o.penalty_growth = 1.0),
        ("max_penalty", |o| o.max_penalty = 1.0),
        ("violation_reduction", |o| o.violation_reduction = 1.5),
        ("ftol", |o| o.ftol = f64::INFINITY),
    ];
    for (name, edit) in cases {
        let mut o = OptimiserOptions::default();
        edit(&mut o);
        match Optimiser::new(o) {
            Err(OptimiserError::InvalidOption { name: got, .. }) => assert_eq!(got, name),
            other => panic!("{name}: expected InvalidOption, got {other:?}"),
        }
    }
}
