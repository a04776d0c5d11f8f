//! The flatten stage at the job edge: the job's `[surface]` planarised with the `[flatten]`
//! options into the flat layout, and its outputs — `flatten.csv` (one row per iteration),
//! `planarised.json`, `planarised_flat.svg` and the figures of `metrics.json`.

use std::path::Path;

use crate::design::planarise::run::PlanarisationRow;
use crate::export::metrics::FlattenMetrics;
use crate::export::planarised::{planarised_svg, PlanarisedRecord, PLANARISED_FORMAT};
use crate::export::records::write_record;
use crate::geom::network::Family;
use crate::job::manifest::Job;
use crate::job::outcome::{InStage, JobFailure, Stage, StageError};
use crate::job::pipeline::{write_file, StageObserver};
use crate::stages::flatten::{flatten, FlattenTopology, Flattened, WeightConvention};

/// Runs the flatten stage of a job with `layout.source = "flatten"`.
pub fn run_flatten(job: &Job, observer: &dyn StageObserver) -> Result<Flattened, JobFailure> {
    let file = job.file.display();
    let (Some(options), Some(spec)) = (&job.flatten, &job.surface) else {
        return Err(JobFailure::stage_bare(
            Stage::Flatten,
            StageError::Invalid(format!(
                "{file}: layout.source = \"flatten\" needs [flatten] and [surface]"
            )),
        ));
    };
    let surface = super::surface::build_surface(job, spec)?;
    let material = match &job.flatten_cross_section {
        Some(section) => super::material::build_material_with_section(job, section)?,
        None => super::material::build_material(job, None)?,
    };
    let flattened = flatten(&surface, &material, options, &mut |iteration, objective| {
        observer.poll();
        if iteration % 10 == 0 {
            observer.stage(&format!("flatten: it {iteration} E {objective:.4e}"));
        }
    })
    .map_err(|e| {
        let key = match e.option() {
            "surface" => "surface".to_string(),
            "flatten" => "flatten".to_string(),
            option => format!("flatten.{option}"),
        };
        JobFailure::stage(Stage::Flatten, job.at_key(&key), e)
    })?;
    let p = &flattened.planarisation;
    if p.rows.is_empty() {
        return Err(JobFailure::stage_bare(
            Stage::Flatten,
            StageError::Invalid("the planarisation recorded no iterate".into()),
        ));
    }
    let (first, last) = (first_last(&p.rows).0.values, first_last(&p.rows).1.values);
    tracing::info!(
        status = ?p.status,
        iterations = p.iterations,
        evaluations = p.evaluations,
        wall_time_s = p.wall_time_s,
        length_error_percent = 100.0 * last.geometric.mean_relative_length_error,
        equilibrium_start = first.equilibrium,
        equilibrium_end = last.equilibrium,
        min_constraint = p.min_constraint,
        target_angle = flattened.target_angle,
        "surface planarised"
    );
    if p.min_constraint < 0.0 {
        tracing::warn!(
            min_constraint = p.min_constraint,
            "the planarised layout violates a quad or corner constraint"
        );
    }
    if !p.status.is_converged() {
        tracing::warn!(
            status = ?p.status,
            length_error_percent = 100.0 * last.geometric.mean_relative_length_error,
            "{}: the planarisation stopped at {} iterations before its objective settled; the layout is usable if its length error is small (the figures: the log's line above, a run's metrics.json → flatten); to run it until it settles raise flatten.max_iterations (the shipped surfaces settle after 1600–3200)",
            job.place_of("flatten.max_iterations"),
            p.iterations
        );
    }
    Ok(flattened)
}

/// The start and the last iterate ([`run_flatten`] refuses a run without rows).
fn first_last(rows: &[PlanarisationRow]) -> (&PlanarisationRow, &PlanarisationRow) {
    (&rows[0], &rows[rows.len() - 1])
}

/// `flatten.csv`: every term, the largest constraint violation, the length error and the
/// residual force of each accepted iterate (0 = the start).
fn flatten_csv(rows: &[PlanarisationRow]) -> String {
    let mut csv = String::from(
        "iteration,objective,length_term,angle_spread_term,mean_push_term,equilibrium_term,boundary_term,flat_term,max_violation,mean_length_error_percent,residual_force,mean_increment,projected_gradient_norm,evaluations,wall_time_s\n",
    );
    for r in rows {
        let v = &r.values;
        let g = &v.geometric;
        csv.push_str(&format!(
            "{},{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},{:.6e},{:.6},{:.12e},{:.12e},{},{},{:.4}\n",
            r.iteration,
            v.objective,
            g.length,
            g.angle_spread,
            g.mean_push,
            v.equilibrium,
            g.boundary,
            g.flat,
            r.max_violation,
            100.0 * g.mean_relative_length_error,
            v.residual_force,
            g.mean_increment,
            r.projected_gradient_norm
                .map_or(String::new(), |n| format!("{n:.6e}")),
            r.evaluations,
            r.wall_time_s
        ));
    }
    csv
}

/// Writes the flatten stage's files and returns its figures for `metrics.json`.
pub fn write_flatten_outputs(
    job: &Job,
    flattened: &Flattened,
    dir: &Path,
) -> Result<FlattenMetrics, JobFailure> {
    let p = &flattened.planarisation;
    let options = job.flatten.as_ref();
    let topology = match options.map(|o| o.topology) {
        Some(FlattenTopology::Rhombus) => "rhombus",
        _ => "square",
    };
    let grid = options.map_or([0, 0], |o| o.grid);
    write_file(dir, "flatten.csv", flatten_csv(&p.rows).as_bytes())?;
    let network = &flattened.design.network;
    let record = PlanarisedRecord {
        format: PLANARISED_FORMAT,
        units: job.units.name(),
        topology,
        grid,
        curves: network
            .curves
            .iter()
            .map(|c| {
                let family = match c.family {
                    Family::A => "A",
                    Family::B => "B",
                };
                (c.joints.as_slice(), family)
            })
            .collect(),
        flat_joints: &p.flat,
        uv: &p.uv,
        surface_joints: &p.surface_joints,
        grid_surface_joints: &flattened.grid_surface_joints,
        target_joints: flattened
            .target_joints
            .iter()
            .map(|t| [t.x, t.y, t.z])
            .collect(),
        target_angle: flattened.target_angle,
        pinned_joints: &flattened.pinned,
    };
    write_record(&dir.join("planarised.json"), &record, job.output.pretty)
        .in_stage_bare(Stage::Flatten)?;
    let segments: Vec<[usize; 2]> = network
        .curves
        .iter()
        .flat_map(|c| c.joints.windows(2).map(|w| [w[0], w[1]]))
        .collect();
    let svg = planarised_svg(&p.flat, &segments, job.units.to_mm());
    write_file(dir, "planarised_flat.svg", svg.as_bytes())?;

    let (first, last) = first_last(&p.rows);
    Ok(FlattenMetrics {
        topology: topology.to_string(),
        grid,
        weights: match options.map(|o| o.convention) {
            Some(WeightConvention::Reference) => "reference",
            _ => "paper",
        }
        .to_string(),
        status: format!("{:?}", p.status),
        converged: p.status.is_converged(),
        iterations: p.iterations,
        evaluations: p.evaluations,
        failed_evaluations: p.failed_evaluations,
        wall_time_s: p.wall_time_s,
        initial_objective: first.values.objective,
        final_objective: last.values.objective,
        initial_length_error_percent: 100.0 * first.values.geometric.mean_relative_length_error,
        final_length_error_percent: 100.0 * last.values.geometric.mean_relative_length_error,
        initial_equilibrium: first.values.equilibrium,
        final_equilibrium: last.values.equilibrium,
        initial_residual_force: first.values.residual_force,
        final_residual_force: last.values.residual_force,
        min_constraint: p.min_constraint,
        constraints_satisfied: p.min_constraint >= 0.0,
        target_angle: flattened.target_angle,
        flat_mean_angle: flattened.flat_mean_angle,
        pinned_joints: flattened.pinned.clone(),
    })
}

/// The flatten series for the plot: (iteration, mean length error %, residual force).
pub fn flatten_series(flattened: &Flattened) -> Vec<(f64, f64, f64)> {
    flattened
        .planarisation
        .rows
        .iter()
        .map(|r| {
            (
                r.iteration as f64,
                100.0 * r.values.geometric.mean_relative_length_error,
                r.values.residual_force,
            )
        })
        .collect()
}
