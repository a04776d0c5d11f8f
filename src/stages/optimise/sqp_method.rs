//! `optimise.method = "sqp"` (feature `sqp`): the design optimisation with the trust-region SQP
//! of `solve::sqp` (clarabel QP subproblems, dense damped BFGS) instead of the augmented-
//! Lagrangian L-BFGS, for the comparison issue 29 asks for (docs/validation.md). It runs the
//! stages of an attraction schedule as the default method does; it has no checkpoints, and its
//! rows are the accepted iterates (the SQP keeps no projected gradient).

use std::time::Instant;

use crate::design::optimise::DesignProblem;
use crate::solve::optimise::{Criterion, OptimiserStatus};
use crate::solve::sqp::{sqp, SqpOptions, SqpStatus};

use super::{
    start_row, IterationRow, OptimiseOptions, OptimiseResult, OptimiseStageError, StageCounts,
};

/// The SQP's status in the stage's terms, by the default method's rules: an `ftol` stop whose
/// streak saw failed trials is [`OptimiserStatus::Stalled`], a collapsed radius
/// [`OptimiserStatus::StepCollapsed`], and a failed QP ends the run as a stall.
fn status_of(status: SqpStatus, streak_failures: usize) -> OptimiserStatus {
    match status {
        SqpStatus::Converged if streak_failures > 0 => OptimiserStatus::Stalled,
        SqpStatus::Converged => OptimiserStatus::Converged(Criterion::ObjectiveChange),
        SqpStatus::RadiusCollapsed => OptimiserStatus::StepCollapsed,
        SqpStatus::IterationLimit => OptimiserStatus::IterationLimit,
        SqpStatus::QpFailed => OptimiserStatus::Stalled,
    }
}

/// Runs every stage of `options`' attraction schedule with the SQP on `problem` (set up at the
/// working weight, its start accepted).
pub(super) fn optimise_sqp(
    mut problem: DesignProblem,
    options: &OptimiseOptions,
    started: Instant,
) -> Result<OptimiseResult, OptimiseStageError> {
    let weights = options.stage_weights();
    let working = options.settings.attraction_weight;
    let epsilon = options.settings.min_flat_angle;
    let history = problem.history();
    let o = &options.optimiser;
    let sqp_options = SqpOptions {
        max_iterations: o.max_iterations,
        min_radius: o.min_step,
        ftol: o.ftol,
        ftol_iterations: o.ftol_iters,
        ..SqpOptions::default()
    };
    let mut rows: Vec<IterationRow> = Vec::new();
    let mut counts = StageCounts::default();
    let mut statuses = Vec::new();
    // Every accepted iterate since the last row becomes a row.
    let push_rows = |rows: &mut Vec<IterationRow>, counts: StageCounts| {
        let entries = history.lock().map(|h| h.clone()).unwrap_or_default();
        for entry in entries.iter().skip(rows.len()) {
            let max0 = rows.first().map(|r| r.max_deviation);
            let mut row = start_row(
                entry,
                epsilon,
                f64::NAN,
                started.elapsed().as_secs_f64(),
                counts,
                max0,
            );
            row.iteration = entry.index;
            rows.push(row);
        }
    };
    {
        let x0 = problem.accepted_point().to_vec();
        let mut g = vec![0.0; x0.len()];
        crate::solve::optimise::OptProblem::evaluate(&mut problem, &x0, &mut g)
            .map_err(|e| OptimiseStageError::InitialEvaluation(e.to_string()))?;
    }
    let mut previous = working;
    for (stage, &weight) in weights.iter().enumerate() {
        if weight != previous {
            problem.scale_attraction(weight / previous)?;
            previous = weight;
        }
        let x0 = problem.accepted_point().to_vec();
        let report = sqp(&mut problem, &x0, &sqp_options)
            .map_err(|e| OptimiseStageError::InitialEvaluation(e.to_string()))?;
        tracing::info!(
            stage = stage + 1,
            status = ?report.status,
            iterations = report.iterations,
            accepted = report.accepted,
            evaluations = report.evaluations,
            failed = report.failed_evaluations,
            streak_failures = report.streak_failures,
            qp_time_s = report.qp_time_s,
            "SQP stage"
        );
        counts.iterations += report.iterations;
        counts.evaluations += report.evaluations;
        counts.failed_evaluations += report.failed_evaluations;
        statuses.push(status_of(report.status, report.streak_failures));
        push_rows(&mut rows, counts);
    }
    if let Some(last) = rows.last_mut() {
        last.evaluations = counts.evaluations;
        last.failed_evaluations = counts.failed_evaluations;
    }
    let x = problem.accepted_point().to_vec();
    let (design, target_angle) = problem.design_of(&x)?;
    let deployed = problem.accepted_states().0.clone();
    Ok(OptimiseResult {
        status: *statuses.last().unwrap_or(&OptimiserStatus::IterationLimit),
        stages: weights.iter().copied().zip(statuses).collect(),
        num_design_vars: problem.num_design_vars(),
        normalisation: problem.normalisation(),
        rows,
        design,
        target_angle,
        deployed,
        iterations: counts.iterations,
        evaluations: counts.evaluations,
        failed_evaluations: counts.failed_evaluations,
        wall_time_s: started.elapsed().as_secs_f64(),
        resumed: false,
        phase_times: problem.phase_times(),
        newton_iterations: problem.newton_iterations(),
        branch_syncs: Vec::new(),
    })
}
