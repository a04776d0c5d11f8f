//! One planarisation run (docs/design/MATH.md §9.7): the outer optimiser of the design
//! optimisation (bound-constrained L-BFGS in an augmented Lagrangian) on
//! [`PlanarisationProblem`], with a row per accepted iterate and the result's checks.

use std::time::Instant;

use super::problem::{PlanarisationProblem, PlanarisationValues};
use crate::solve::optimise::{
    Control, OptProblem, Optimiser, OptimiserError, OptimiserOptions, OptimiserStatus, Start,
};

/// One accepted iterate of the planarisation.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlanarisationRow {
    /// 0 = the start.
    pub iteration: usize,
    pub values: PlanarisationValues,
    /// Largest constraint violation `max(0, −g_i)`.
    pub max_violation: f64,
    /// `None` at the start (the optimiser reports it from the first iteration on).
    pub projected_gradient_norm: Option<f64>,
    pub evaluations: usize,
    pub wall_time_s: f64,
}

/// What a planarisation produced.
#[derive(Clone, Debug, PartialEq)]
pub struct PlanarisationResult {
    pub status: OptimiserStatus,
    pub rows: Vec<PlanarisationRow>,
    /// Final flat joints `c*`.
    pub flat: Vec<[f64; 2]>,
    /// Final unit surface parameters `(u*, v*)`.
    pub uv: Vec<[f64; 2]>,
    /// Final surface joints `S(u*, v*)`.
    pub surface_joints: Vec<[f64; 3]>,
    /// Smallest constraint value at the end (feasible when ≥ 0).
    pub min_constraint: f64,
    pub iterations: usize,
    pub evaluations: usize,
    pub failed_evaluations: usize,
    pub wall_time_s: f64,
}

/// Why a planarisation could not run.
#[derive(Debug, thiserror::Error)]
pub enum PlanariseError {
    #[error("optimiser: {0}")]
    Optimiser(#[from] OptimiserError),
    #[error("the start cannot be evaluated ({0})")]
    Start(String),
}

/// Runs the planarisation from the problem's start; `progress` sees the iteration and the
/// objective of every accepted iterate.
pub fn planarise(
    problem: &mut PlanarisationProblem,
    options: &OptimiserOptions,
    progress: &mut dyn FnMut(usize, f64),
) -> Result<PlanarisationResult, PlanariseError> {
    let clock = Instant::now();
    let optimiser = Optimiser::new(options.clone())?;
    let start = problem.start().to_vec();
    problem.clear_history();
    let mut records = Vec::new();
    let report = optimiser.run(problem, Start::Point(&start), &mut |record, _| {
        if record.accepted {
            progress(record.iteration, record.objective);
            records.push((*record, clock.elapsed().as_secs_f64()));
        }
        Control::Continue
    })?;
    let state = report
        .state
        .ok_or_else(|| PlanariseError::Start(format!("{:?}", report.status)))?;
    let values = problem.accepted_values().to_vec();
    let mut rows = Vec::with_capacity(values.len());
    if let Some(first) = values.first() {
        let m = problem.num_constraints();
        let mut g = vec![0.0; m];
        let mut jac = vec![0.0; m * start.len()];
        problem
            .constraints(&start, &mut g, &mut jac)
            .map_err(|e| PlanariseError::Start(e.to_string()))?;
        rows.push(PlanarisationRow {
            iteration: 0,
            values: *first,
            max_violation: g.iter().fold(0.0_f64, |v, &c| v.max(-c)),
            projected_gradient_norm: None,
            evaluations: 1,
            wall_time_s: 0.0,
        });
    }
    for ((record, time), v) in records.iter().zip(values.iter().skip(1)) {
        rows.push(PlanarisationRow {
            iteration: record.iteration,
            values: *v,
            max_violation: record.max_violation,
            projected_gradient_norm: Some(record.projected_gradient_norm),
            evaluations: record.evaluations,
            wall_time_s: *time,
        });
    }
    let (flat, uv) = problem.split(&state.x);
    let surface_joints = problem
        .surface_joints(&state.x)
        .ok_or_else(|| PlanariseError::Start("the final parameters leave the surface".into()))?;
    // The optimiser's state holds the constraint values at its final point.
    let g = &state.constraints;
    Ok(PlanarisationResult {
        status: report.status,
        rows,
        flat,
        uv,
        surface_joints,
        min_constraint: g.iter().copied().fold(f64::INFINITY, f64::min),
        iterations: state.iterations,
        evaluations: state.evaluations,
        failed_evaluations: state.failed_evaluations,
        wall_time_s: clock.elapsed().as_secs_f64(),
    })
}
