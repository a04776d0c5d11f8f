//! Plots, the Table-1 style tables of one job (`metrics.md`, `metrics.csv`) and `report.html`.

use std::path::Path;

use crate::export::metrics::Metrics;
use crate::export::plot::{convergence_plot, deployment_plot, histogram_plot};
use crate::job::manifest::{Job, StressState};
use crate::job::outcome::{InStage, IoContext, JobFailure, Stage};
use crate::job::pipeline::views::DesignViews;
use crate::job::pipeline::write_file;
use crate::stages::deviation::TargetDeviation;

/// Writes the plots the job's results allow; returns `(file, caption)` of each.
pub fn write_plots(
    job: &Job,
    dir: &Path,
    deployment: Option<&[(f64, f64, f64)]>,
    deviation: Option<&TargetDeviation>,
    stress: Option<&(StressState, Vec<f64>)>,
    optimisation: Option<&[(f64, f64, f64)]>,
    flatten: Option<&[(f64, f64, f64)]>,
) -> Result<Vec<(String, String)>, JobFailure> {
    let units = job.units.name();
    let mut plots = Vec::new();
    let mut write = |file: &str, caption: String, svg: String| -> Result<(), JobFailure> {
        write_file(dir, file, svg.as_bytes())?;
        plots.push((file.to_string(), caption));
        Ok(())
    };
    if let Some(series) = deployment.filter(|s| !s.is_empty()) {
        let (angle, (energy, torque)): (Vec<f64>, (Vec<f64>, Vec<f64>)) =
            series.iter().map(|&(a, e, t)| (a, (e, t))).unzip();
        let caption = format!(
            "{}: energy and actuation torque along the deployment (end of each step; with rigid = \"attract\" the energy includes the attraction term)",
            job.name
        );
        let energy_unit = format!("MPa·{units}³");
        let title = format!(
            "{}: energy and actuation torque along the deployment",
            job.name
        );
        let svg = deployment_plot(&title, &angle, &energy, &torque, &energy_unit)
            .in_stage_bare(Stage::Plots)?;
        write("plot_deployment.svg", caption, svg)?;
    }
    if let Some(series) = flatten.filter(|s| !s.is_empty()) {
        let (iteration, (length, residual)): (Vec<f64>, (Vec<f64>, Vec<f64>)) =
            series.iter().map(|&(i, l, r)| (i, (l, r))).unzip();
        let caption = format!(
            "{}: planarisation, mean segment-length deviation between the flat and the surface polylines and residual force of the surface joints per iteration (paper Fig. 14, bottom)",
            job.name
        );
        let title = format!("{}: planarisation", job.name);
        let svg = crate::export::plot::flatten_plot(&title, &iteration, &length, &residual)
            .in_stage_bare(Stage::Plots)?;
        write("plot_flatten.svg", caption, svg)?;
    }
    if let Some(series) = optimisation.filter(|s| !s.is_empty()) {
        let (iteration, (objective, fit)): (Vec<f64>, (Vec<f64>, Vec<f64>)) =
            series.iter().map(|&(i, j, f)| (i, (j, f))).unzip();
        let caption = format!(
            "{}: design optimisation, objective J and Tgt. Fit. (largest distance to the target in % of the initial design's) per outer iteration",
            job.name
        );
        let title = format!("{}: design optimisation", job.name);
        let svg =
            convergence_plot(&title, &iteration, &objective, &fit).in_stage_bare(Stage::Plots)?;
        write("plot_optimisation.svg", caption, svg)?;
    }
    if let Some(d) = deviation {
        let percent: Vec<f64> = d
            .joint_distances
            .iter()
            .chain(&d.centerline_distances)
            .map(|v| 100.0 * v / d.target_bbox_diagonal)
            .collect();
        let caption = format!(
            "{}: distance of the deployed joints and centreline vertices to the target surface",
            job.name
        );
        let svg = histogram_plot(&caption, &percent, 30, "distance to the target (% of l0_T)")
            .in_stage_bare(Stage::Plots)?;
        write("plot_target_deviation.svg", caption, svg)?;
    }
    if let Some((state, values)) = stress.filter(|(_, v)| !v.is_empty()) {
        let caption = format!(
            "{}: von Mises stress of the {} state (per centreline vertex)",
            job.name,
            state.name()
        );
        let svg = histogram_plot(&caption, values, 30, "von Mises stress (MPa)")
            .in_stage_bare(Stage::Plots)?;
        write("plot_von_mises.svg", caption, svg)?;
    }
    Ok(plots)
}

/// Writes `metrics.md` and `metrics.csv`.
pub fn write_tables(metrics: &Metrics, dir: &Path) -> Result<(), JobFailure> {
    use crate::export::table::{csv_table, job_report_markdown};
    write_file(dir, "metrics.md", job_report_markdown(metrics).as_bytes())?;
    write_file(
        dir,
        "metrics.csv",
        csv_table(std::slice::from_ref(metrics)).as_bytes(),
    )
}

/// Writes `report.html`, linking every file of the results folder.
pub fn write_report(
    job: &Job,
    metrics: &Metrics,
    design: &DesignViews,
    plots: &[(String, String)],
    dir: &Path,
) -> Result<(), JobFailure> {
    use crate::export::report::{report_html, DesignSection, PlotRef};
    let mut files: Vec<String> = std::fs::read_dir(dir)
        .io_context(|| format!("cannot list {}", dir.display()))?
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_file())
        .filter_map(|e| e.file_name().to_str().map(str::to_string))
        .filter(|f| !f.starts_with('.'))
        .collect();
    // Written after the report: the metrics file, the status record and the job log.
    files.extend(["metrics.json", "status.json", "log.txt"].map(String::from));
    files.sort();
    files.dedup();
    let plot_refs: Vec<PlotRef> = plots
        .iter()
        .map(|(file, caption)| PlotRef { file, caption })
        .collect();
    let view_refs: Vec<PlotRef> = design
        .figures
        .iter()
        .map(|(file, caption)| PlotRef { file, caption })
        .collect();
    let section = DesignSection {
        views: &view_refs,
        viewer_models: design.viewer_models.as_deref(),
    };
    let html = report_html(
        metrics,
        job.description.as_deref(),
        &section,
        &plot_refs,
        &files,
    );
    write_file(dir, "report.html", html.as_bytes())
}
