//! A trust-region SQP for [`OptProblem`]s with inequality constraints and bounds, whose QP
//! subproblems clarabel solves: the alternative to the augmented-Lagrangian L-BFGS of
//! [`super::optimise`] that issue 12 asks to measure on the planarisation.
//!
//! Each iteration solves the elastic (ℓ1) QP
//!
//! `min ½dᵀBd + gᵀd + μΣt  s.t.  c + Jd + t ≥ 0, t ≥ 0, lo ≤ x + d ≤ hi, |d|∞ ≤ Δ`
//!
//! (always feasible), accepts the step when the ℓ1 merit `f + μΣmax(0, −c)` falls by at least a
//! tenth of the model's prediction, and updates `Δ` from that ratio. `B` is a dense damped-BFGS
//! (Powell) approximation of the Lagrangian's Hessian with the QP's multipliers. Dense `B` limits
//! it to a few hundred variables, which covers the planarisations of the shipped jobs.

use std::time::Instant;

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettingsBuilder, DefaultSolver, IPSolver, SolverStatus, SupportedConeT,
};

use super::optimise::{EvalFailure, OptProblem};

/// Options of [`sqp`].
#[derive(Clone, Debug, PartialEq)]
pub struct SqpOptions {
    pub max_iterations: usize,
    /// Initial trust radius (∞-norm of the step).
    pub initial_radius: f64,
    /// Stop once the radius falls below this.
    pub min_radius: f64,
    /// Stop when the relative merit change stays below `ftol` for `ftol_iterations` accepted
    /// steps while feasible to `feasibility_tol`.
    pub ftol: f64,
    pub ftol_iterations: usize,
    pub feasibility_tol: f64,
    /// Initial ℓ1 penalty `μ` (raised to twice the largest multiplier when needed).
    pub initial_penalty: f64,
}

impl Default for SqpOptions {
    fn default() -> Self {
        SqpOptions {
            max_iterations: 1000,
            initial_radius: 1e-1,
            min_radius: 1e-12,
            ftol: 1e-9,
            ftol_iterations: 5,
            feasibility_tol: 1e-8,
            initial_penalty: 10.0,
        }
    }
}

/// Why [`sqp`] stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SqpStatus {
    /// The merit stopped changing at a feasible point.
    Converged,
    /// The trust radius collapsed.
    RadiusCollapsed,
    IterationLimit,
    /// A QP subproblem had no solution (the elastic QP always has one: numerical trouble).
    QpFailed,
}

/// What [`sqp`] produced.
#[derive(Clone, Debug)]
pub struct SqpReport {
    pub status: SqpStatus,
    pub x: Vec<f64>,
    pub objective: f64,
    pub min_constraint: f64,
    pub iterations: usize,
    pub accepted: usize,
    pub evaluations: usize,
    pub failed_evaluations: usize,
    /// Failed trial evaluations since the `ftol` streak that ended the run began: a
    /// [`SqpStatus::Converged`] with some is a stall at a region the problem cannot evaluate,
    /// not a flat objective.
    pub streak_failures: usize,
    /// Time inside clarabel.
    pub qp_time_s: f64,
    pub wall_time_s: f64,
}

/// Why [`sqp`] could not run.
#[derive(Debug, thiserror::Error)]
pub enum SqpError {
    #[error("the start cannot be evaluated: {0:?}")]
    Start(EvalFailure),
    #[error("the QP subproblem could not be set up: {0}")]
    Setup(String),
}

/// Objective, gradient, constraints and their Jacobian (row-major) at one point.
struct Point {
    f: f64,
    g: Vec<f64>,
    c: Vec<f64>,
    jac: Vec<f64>,
}

fn evaluate<P: OptProblem + ?Sized>(problem: &mut P, x: &[f64]) -> Result<Point, EvalFailure> {
    let (n, m) = (problem.num_vars(), problem.num_constraints());
    let mut g = vec![0.0; n];
    let f = problem.evaluate(x, &mut g)?;
    let mut c = vec![0.0; m];
    let mut jac = vec![0.0; m * n];
    problem.constraints(x, &mut c, &mut jac)?;
    if !f.is_finite() || g.iter().chain(&c).chain(&jac).any(|v| !v.is_finite()) {
        return Err(EvalFailure::NonFinite);
    }
    Ok(Point { f, g, c, jac })
}

fn violation(c: &[f64]) -> f64 {
    c.iter().map(|&v| (-v).max(0.0)).sum()
}

/// A QP's step `d` and the multipliers of its linearised constraints.
type QpStep = (Vec<f64>, Vec<f64>);

/// The elastic QP at `x` in clarabel's form `min ½zᵀPz + qᵀz, Az + s = b, s ≥ 0` with
/// `z = [d; t]`; returns the step, the multipliers of the linearised constraints and the time.
#[allow(clippy::too_many_arguments)]
fn solve_qp(
    b_mat: &[f64],
    point: &Point,
    x: &[f64],
    lower: &[f64],
    upper: &[f64],
    radius: f64,
    penalty: f64,
    n: usize,
    m: usize,
) -> Result<Option<QpStep>, SqpError> {
    let nz = n + m;
    // P: upper triangle of B (column-major), zero on the slacks.
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for j in 0..nz {
        if j < n {
            for i in 0..=j {
                let v = b_mat[i * n + j];
                if v != 0.0 {
                    rowval.push(i);
                    nzval.push(v);
                }
            }
        }
        colptr.push(rowval.len());
    }
    let p = CscMatrix::new(nz, nz, colptr, rowval, nzval);
    let mut q = point.g.clone();
    q.extend(std::iter::repeat_n(penalty, m));
    // Rows: m linearised constraints (−J d − t ≤ c), m slacks (−t ≤ 0), n upper (d ≤ ·), n
    // lower (−d ≤ ·). Built column by column.
    let rows = 2 * m + 2 * n;
    let mut colptr = vec![0usize];
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    for j in 0..n {
        for i in 0..m {
            let v = point.jac[i * n + j];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(-v);
            }
        }
        rowval.push(2 * m + j);
        nzval.push(1.0);
        rowval.push(2 * m + n + j);
        nzval.push(-1.0);
        colptr.push(rowval.len());
    }
    for i in 0..m {
        rowval.push(i);
        nzval.push(-1.0);
        rowval.push(m + i);
        nzval.push(-1.0);
        colptr.push(rowval.len());
    }
    let a = CscMatrix::new(rows, nz, colptr, rowval, nzval);
    let mut b = point.c.clone();
    b.extend(std::iter::repeat_n(0.0, m));
    b.extend((0..n).map(|j| (upper[j] - x[j]).min(radius).max(0.0)));
    b.extend((0..n).map(|j| (x[j] - lower[j]).min(radius).max(0.0)));
    let cones = [SupportedConeT::NonnegativeConeT(rows)];
    let settings = DefaultSettingsBuilder::default()
        .verbose(false)
        .max_iter(200)
        .build()
        .map_err(|e| SqpError::Setup(format!("{e:?}")))?;
    let mut solver = DefaultSolver::new(&p, &q, &a, &b, &cones, settings)
        .map_err(|e| SqpError::Setup(format!("{e:?}")))?;
    solver.solve();
    if !matches!(
        solver.solution.status,
        SolverStatus::Solved | SolverStatus::AlmostSolved
    ) {
        return Ok(None);
    }
    let d = solver.solution.x[..n].to_vec();
    let lambda = solver.solution.z[..m].to_vec();
    Ok(Some((d, lambda)))
}

/// `∇f − Jᵀλ`.
fn lagrangian_gradient(point: &Point, lambda: &[f64], n: usize) -> Vec<f64> {
    let mut g = point.g.clone();
    for (i, &l) in lambda.iter().enumerate() {
        if l != 0.0 {
            for (gj, &jij) in g.iter_mut().zip(&point.jac[i * n..(i + 1) * n]) {
                *gj -= l * jij;
            }
        }
    }
    g
}

/// Damped BFGS update of the dense `B` (Powell's damping keeps it positive definite).
fn bfgs_update(b: &mut [f64], s: &[f64], y: &[f64], n: usize) {
    let bs: Vec<f64> = (0..n)
        .map(|i| (0..n).map(|j| b[i * n + j] * s[j]).sum())
        .collect();
    let sbs: f64 = s.iter().zip(&bs).map(|(a, b)| a * b).sum();
    let sy: f64 = s.iter().zip(y).map(|(a, b)| a * b).sum();
    if sbs.is_nan() || sbs <= 0.0 {
        return;
    }
    let theta = if sy >= 0.2 * sbs {
        1.0
    } else {
        0.8 * sbs / (sbs - sy)
    };
    let r: Vec<f64> = (0..n)
        .map(|i| theta * y[i] + (1.0 - theta) * bs[i])
        .collect();
    let sr: f64 = s.iter().zip(&r).map(|(a, b)| a * b).sum();
    if sr.is_nan() || sr <= 0.0 {
        return;
    }
    for i in 0..n {
        for j in 0..n {
            b[i * n + j] += r[i] * r[j] / sr - bs[i] * bs[j] / sbs;
        }
    }
}

/// Runs the SQP from `x0`.
pub fn sqp<P: OptProblem + ?Sized>(
    problem: &mut P,
    x0: &[f64],
    options: &SqpOptions,
) -> Result<SqpReport, SqpError> {
    let clock = Instant::now();
    let (n, m) = (problem.num_vars(), problem.num_constraints());
    let mut lower = vec![f64::NEG_INFINITY; n];
    let mut upper = vec![f64::INFINITY; n];
    problem.bounds(&mut lower, &mut upper);
    if let Some(i) = (0..n).find(|&i| lower[i].is_nan() || upper[i].is_nan() || lower[i] > upper[i])
    {
        return Err(SqpError::Setup(format!(
            "variable {i} has bounds [{}, {}]",
            lower[i], upper[i]
        )));
    }
    let mut x: Vec<f64> = x0
        .iter()
        .zip(lower.iter().zip(&upper))
        .map(|(&v, (&lo, &hi))| v.clamp(lo, hi))
        .collect();
    let mut point = evaluate(problem, &x).map_err(SqpError::Start)?;
    let mut evaluations = 1;
    let mut failed_evaluations = 0;
    // B starts as the identity; the trust region bounds the first steps, BFGS learns the scale.
    let mut b = vec![0.0; n * n];
    for i in 0..n {
        b[i * n + i] = 1.0;
    }
    let mut radius = options.initial_radius;
    let mut penalty = options.initial_penalty;
    let mut qp_time_s = 0.0;
    let mut streak = 0;
    let mut streak_failures = 0;
    let mut accepted = 0;
    let mut status = SqpStatus::IterationLimit;
    let mut iterations = 0;
    while iterations < options.max_iterations {
        iterations += 1;
        let started = Instant::now();
        let solved = solve_qp(&b, &point, &x, &lower, &upper, radius, penalty, n, m)?;
        qp_time_s += started.elapsed().as_secs_f64();
        let Some((d, qp_lambda)) = solved else {
            status = SqpStatus::QpFailed;
            break;
        };
        // The step was computed with this penalty: merit, prediction and ratio use it too; a
        // larger one for the multipliers takes effect from the next iteration.
        let max_lambda = qp_lambda.iter().fold(0.0_f64, |a, &l| a.max(l));
        let next_penalty = penalty.max(2.0 * max_lambda);
        let merit = point.f + penalty * violation(&point.c);
        let bd: Vec<f64> = (0..n)
            .map(|i| (0..n).map(|j| b[i * n + j] * d[j]).sum())
            .collect();
        let model_objective: f64 = point.g.iter().zip(&d).map(|(g, d)| g * d).sum::<f64>()
            + 0.5 * d.iter().zip(&bd).map(|(a, b)| a * b).sum::<f64>();
        let linearised: Vec<f64> = (0..m)
            .map(|i| point.c[i] + (0..n).map(|j| point.jac[i * n + j] * d[j]).sum::<f64>())
            .collect();
        let predicted = -model_objective + penalty * (violation(&point.c) - violation(&linearised));
        let step_norm = d.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        if predicted <= 1e-16 * merit.abs().max(1.0) || step_norm == 0.0 {
            // Nothing left to gain in the model: a KKT point of the ℓ1 merit.
            status = if violation(&point.c) <= options.feasibility_tol {
                SqpStatus::Converged
            } else {
                SqpStatus::RadiusCollapsed
            };
            break;
        }
        let trial: Vec<f64> = x
            .iter()
            .zip(&d)
            .zip(lower.iter().zip(&upper))
            .map(|((&xi, &di), (&lo, &hi))| (xi + di).clamp(lo, hi))
            .collect();
        evaluations += 1;
        let candidate = evaluate(problem, &trial);
        let ratio = match &candidate {
            Ok(p) => (merit - (p.f + penalty * violation(&p.c))) / predicted,
            Err(_) => {
                failed_evaluations += 1;
                streak_failures += 1;
                f64::NEG_INFINITY
            }
        };
        if ratio >= 0.1 {
            let new = candidate.unwrap_or_else(|_| unreachable!("a failed trial has ratio −∞"));
            let s: Vec<f64> = trial.iter().zip(&x).map(|(a, b)| a - b).collect();
            let y: Vec<f64> = lagrangian_gradient(&new, &qp_lambda, n)
                .iter()
                .zip(lagrangian_gradient(&point, &qp_lambda, n))
                .map(|(a, b)| a - b)
                .collect();
            bfgs_update(&mut b, &s, &y, n);
            let new_merit = new.f + penalty * violation(&new.c);
            let change = (merit - new_merit).abs() / merit.abs().max(new_merit.abs()).max(1e-300);
            x = trial;
            point = new;
            accepted += 1;
            if problem.accept(&x) {
                // The problem changed at x (warm starts, anchors): evaluate it again there.
                evaluations += 1;
                point = evaluate(problem, &x).map_err(SqpError::Start)?;
            }
            if ratio > 0.75 && step_norm >= 0.99 * radius {
                radius *= 2.0;
            }
            let feasible = violation(&point.c) <= options.feasibility_tol;
            streak = if change < options.ftol && feasible {
                streak + 1
            } else {
                streak_failures = 0;
                0
            };
            if streak >= options.ftol_iterations {
                status = SqpStatus::Converged;
                break;
            }
        } else {
            radius = 0.25 * step_norm.min(radius);
        }
        if (0.1..0.25).contains(&ratio) {
            radius *= 0.5;
        }
        penalty = next_penalty;
        if radius < options.min_radius {
            status = SqpStatus::RadiusCollapsed;
            break;
        }
    }
    Ok(SqpReport {
        status,
        objective: point.f,
        min_constraint: point.c.iter().copied().fold(f64::INFINITY, f64::min),
        x,
        iterations,
        accepted,
        evaluations,
        failed_evaluations,
        streak_failures,
        qp_time_s,
        wall_time_s: clock.elapsed().as_secs_f64(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// min (x−2)² + (y−1)² s.t. x + y ≤ 2 (as 2 − x − y ≥ 0), x ≥ 0, y ∈ [0, 0.25]: the
    /// constrained minimum (1.5, 0.5) is cut by y's bound to (1.75, 0.25) on the line.
    struct Quadratic;

    impl OptProblem for Quadratic {
        fn num_vars(&self) -> usize {
            2
        }
        fn bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
            lower[0] = 0.0;
            lower[1] = 0.0;
            upper[1] = 0.25;
        }
        fn evaluate(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, EvalFailure> {
            grad[0] = 2.0 * (x[0] - 2.0);
            grad[1] = 2.0 * (x[1] - 1.0);
            Ok((x[0] - 2.0).powi(2) + (x[1] - 1.0).powi(2))
        }
        fn num_constraints(&self) -> usize {
            1
        }
        fn constraints(
            &mut self,
            x: &[f64],
            values: &mut [f64],
            jacobian: &mut [f64],
        ) -> Result<(), EvalFailure> {
            values[0] = 2.0 - x[0] - x[1];
            jacobian[0] = -1.0;
            jacobian[1] = -1.0;
            Ok(())
        }
    }

    #[test]
    fn sqp_finds_the_constrained_minimum_of_a_quadratic() {
        let report = sqp(&mut Quadratic, &[0.0, 0.0], &SqpOptions::default()).unwrap();
        assert_eq!(report.status, SqpStatus::Converged, "{report:?}");
        assert!((report.x[0] - 1.75).abs() < 1e-6, "{:?}", report.x);
        assert!((report.x[1] - 0.25).abs() < 1e-6, "{:?}", report.x);
        assert!(report.min_constraint > -1e-8);
    }
}
