//! `metrics.json`: counts, timings and (later) the Table-1 numbers of a job. The job hash it
//! records lets a rerun skip jobs whose results are complete and whose inputs are unchanged.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

pub use crate::geom::mesh::DeviationStats;

pub const METRICS_FORMAT: &str = "cshell-batch-metrics/1";

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StageMetrics {
    pub wall_time_s: f64,
    /// When the stage began, in seconds from the job's start (orders the report's table).
    #[serde(default)]
    pub started_s: f64,
    /// Where a composite stage's time went (the optimise stage: the initial deployment, the
    /// optimisation, the redeployments); what the parts leave is the stage's own work.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub parts: Vec<StagePart>,
}

/// One timed part of a stage.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StagePart {
    pub name: String,
    pub wall_time_s: f64,
}

/// The tessellated target surface.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SurfaceMetrics {
    pub vertices: usize,
    pub faces: usize,
    pub bbox_diagonal: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Metrics {
    pub format: String,
    pub job: String,
    /// SHA-256 over the tool version, the job file and every input file it names.
    pub job_hash: String,
    /// Written last, after every other result file: `true` means the folder is complete.
    pub complete: bool,
    pub tool_version: String,
    pub units: String,
    pub num_joints: usize,
    pub num_rods: usize,
    pub num_segments: usize,
    /// Number of design variables (excluding the target angle); `None` without a spline design.
    pub n_q: Option<usize>,
    /// Present when the job has a `[surface]`.
    pub target_surface: Option<SurfaceMetrics>,
    /// "Sim. Time" (Table 1): wall time of the deployment continuation, excluding set-up and
    /// the flat pre-solve; `None` when the job does not deploy.
    pub sim_time_s: Option<f64>,
    /// "Opt. Time", "Tgt. Fit. (%)", "Final En. (%)", "Final Obj. (%)" (Table 1,
    /// docs/design/MATH.md §11.2): computed by the design optimisation; `None` (n/a) until a job
    /// optimises.
    pub opt_time_s: Option<f64>,
    pub target_fit_percent: Option<f64>,
    pub final_energy_percent: Option<f64>,
    pub final_objective_percent: Option<f64>,
    /// Distance of the deployed state to the target surface, when the job deploys and has a
    /// target surface.
    pub target_deviation: Option<DeviationMetrics>,
    /// Von Mises stress summaries per evaluated state (`"flat"`, `"deployed"`), when the job
    /// has a `[stress]` section.
    pub von_mises: Option<BTreeMap<String, StressMetrics>>,
    /// The laser-cut sheets, when written.
    pub cut: Option<CutMetrics>,
    /// The design optimisation (jobs with `[optimise]`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub optimisation: Option<OptimisationMetrics>,
    /// The planarisation of a surface into the flat layout (`layout.source = "flatten"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub flatten: Option<FlattenMetrics>,
    /// With `[optimise]`: the target deviation of the initial design's deployment (the
    /// optimised one is `target_deviation`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub initial_target_deviation: Option<DeviationMetrics>,
    /// The fit of spline design variables to a stored linkage (`design = "fit"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub design_fit: Option<FitMetrics>,
    /// With `deploy.stiffness = true`: the stiffness μ of the deployed state.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub stiffness: Option<StiffnessMetrics>,
    /// What the stages warned about and went on from (e.g. "deployment: flat pre-solve stopped
    /// at its cap after …"); absent when there was nothing.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub warnings: Vec<String>,
    /// A variant of a `[sweep]`: the sweep and the values this variant gives its keys.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweep: Option<SweepMetrics>,
    pub stages: BTreeMap<String, StageMetrics>,
    pub wall_time_s: f64,
    /// Where the timings were taken.
    #[serde(default)]
    pub machine: Machine,
}

/// The flatten stage (docs/design/MATH.md §9): its stop, the figures at the start and at the
/// end, and what the later stages take from it.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FlattenMetrics {
    pub topology: String,
    pub grid: [usize; 2],
    /// `"paper"` or `"reference"` weights (MATH.md §9.4).
    pub weights: String,
    pub status: String,
    pub converged: bool,
    pub iterations: usize,
    pub evaluations: usize,
    pub failed_evaluations: usize,
    pub wall_time_s: f64,
    pub initial_objective: f64,
    pub final_objective: f64,
    /// Mean relative segment-length error between the flat and the surface polylines (%).
    pub initial_length_error_percent: f64,
    pub final_length_error_percent: f64,
    /// `E_eq` and the residual force norm `‖r‖` of the surface joints.
    pub initial_equilibrium: f64,
    pub final_equilibrium: f64,
    pub initial_residual_force: f64,
    pub final_residual_force: f64,
    /// Smallest quad-area / corner-angle constraint value at the end (satisfied when ≥ 0).
    pub min_constraint: f64,
    pub constraints_satisfied: bool,
    /// `ᾱ_t` given to the deployment (rad) and the flat layout's mean joint angle.
    pub target_angle: f64,
    pub flat_mean_angle: f64,
    pub pinned_joints: Vec<usize>,
}

/// Target deviation statistics of one state (docs/design/MATH.md §11.2).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct DeviationMetrics {
    pub state: String,
    /// `l0_T`, the bounding-box diagonal of the target mesh's vertices.
    pub target_bbox_diagonal: f64,
    pub joint_samples: usize,
    pub centerline_samples: usize,
    /// Over all samples, in length units.
    pub absolute: DeviationStats,
    /// The same in % of `l0_T`.
    pub percent: DeviationStats,
    /// Over the joints only, in length units.
    pub joints_only: DeviationStats,
}

/// What the design optimisation did (docs/design/MATH.md §8, §11.2).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct OptimisationMetrics {
    /// The outer optimiser's stop reason.
    pub status: String,
    pub converged: bool,
    pub iterations: usize,
    pub evaluations: usize,
    pub failed_evaluations: usize,
    /// Design variables after the symmetric reduction (ᾱ_t excluded), and before.
    pub n_q: usize,
    pub n_q_full: usize,
    pub symmetry: String,
    pub optimise_angle: bool,
    pub initial_objective: f64,
    pub final_objective: f64,
    /// Deployed elastic energy (attraction excluded).
    pub initial_energy: f64,
    pub final_energy: f64,
    /// Largest distance of the deployed samples to the target surface.
    pub initial_max_deviation: f64,
    pub final_max_deviation: f64,
    pub initial_target_angle: f64,
    pub final_target_angle: f64,
    pub final_flat_soft_min_angle: Option<f64>,
    /// `E0` and `l0` of the objective.
    pub e0: f64,
    pub l0: f64,
    /// Newton iterations (both equilibria, every re-solve) and milliseconds per evaluation.
    pub newton_iterations_per_evaluation: f64,
    pub ms_per_evaluation: f64,
    /// Seconds per evaluation phase: spline map, deployed re-solve, deployed adjoint, flat
    /// state, regularisers and chain rule (this run).
    pub phase_s: BTreeMap<String, f64>,
    /// Whether the run resumed from a checkpoint of a killed run.
    pub resumed: bool,
    /// Largest joint distance between the optimiser's deployed state and the guided
    /// re-deployment of the optimised design (opened, popped onto the target, settled through
    /// the optimiser's attraction schedule to its working weight), in % of the bounding box.
    pub redeployment_difference_percent: f64,
    /// The same, the mean over the joints.
    #[serde(default)]
    pub redeployment_mean_difference_percent: f64,
    /// Elastic energy of the guided re-deployment.
    #[serde(default)]
    pub redeployed_energy: f64,
    /// The plain opening of the optimised design (no pull): what an unguided build reaches.
    #[serde(default)]
    pub free_opening: Option<FreeOpeningMetrics>,
    /// The attraction weight and the stop reason of every stage of the optimisation (one
    /// without an attraction schedule).
    #[serde(default)]
    pub attraction_stages: Vec<AttractionStageMetrics>,
    /// The deployed branch the optimiser followed (`optimise.branch`) and its checks of the
    /// accepted design deployed again from flat.
    #[serde(default)]
    pub branch: String,
    /// Each check as the stage recorded it.
    #[serde(default)]
    pub branch_checks: Vec<crate::stages::optimise::BranchSync>,
}

/// The plain opening of an optimised design, beside its guided re-deployment.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FreeOpeningMetrics {
    /// Elastic energy of the state the opening reaches.
    pub energy: f64,
    /// Largest and mean joint distance to the optimiser's state (% of the bounding box).
    pub difference_percent: f64,
    pub mean_difference_percent: f64,
    /// Its deviation from the target surface (mean and max over all samples, % of `l0_T`).
    pub target_deviation_mean_percent: Option<f64>,
    pub target_deviation_max_percent: Option<f64>,
    /// Whether it is the optimised branch (largest joint distance within 1 %).
    pub optimised_branch: bool,
}

/// One stage of an optimisation's attraction schedule.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct AttractionStageMetrics {
    pub attraction_weight: f64,
    pub status: String,
}

/// Residual of fitting spline design variables to a stored linkage.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct FitMetrics {
    pub interior_control_points: usize,
    pub n_q: usize,
    pub iterations: usize,
    pub converged: bool,
    pub kappa_max_abs: f64,
    pub kappa_rms: f64,
    pub length_max_abs: f64,
    pub length_rms: f64,
}

/// The stiffness of a deployed state (paper Fig. 18c): the smallest generalised eigenvalue of
/// `H v = μ M v` (docs/jobs.md, `deploy.stiffness`).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StiffnessMetrics {
    /// `"deployed"`, or `"redeployed"` for an optimised design (its deployment from flat).
    pub state: String,
    pub mu: f64,
    pub iterations: usize,
    pub residual: f64,
    pub converged: bool,
}

/// The sweep a job is a variant of (docs/jobs.md, "Sweeps").
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SweepMetrics {
    /// The job name of the sweep's file (the variants' common prefix).
    pub name: String,
    /// Position of the variant in the sweep's expansion (0-based).
    pub variant: usize,
    /// Swept key (dotted path) → the value this variant gives it.
    pub values: BTreeMap<String, serde_json::Value>,
}

/// The machine and thread count of a run.
#[derive(Clone, Debug, Default, Serialize, Deserialize, PartialEq)]
pub struct Machine {
    pub cpu: String,
    pub logical_cores: usize,
    /// Worker threads of the run's thread pool (shared by the jobs run at the same time).
    pub threads: usize,
}

impl Machine {
    /// The machine this process runs on.
    pub fn current() -> Self {
        let cpu = std::fs::read_to_string("/proc/cpuinfo")
            .ok()
            .and_then(|text| {
                text.lines()
                    .find(|l| l.starts_with("model name"))
                    .and_then(|l| l.split_once(':'))
                    .map(|(_, v)| v.trim().to_string())
            })
            .unwrap_or_else(|| "unknown".to_string());
        Machine {
            cpu,
            logical_cores: std::thread::available_parallelism().map_or(1, |n| n.get()),
            threads: rayon::current_num_threads(),
        }
    }
}

/// Von Mises stress over the reported centreline vertices of one state (material units).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StressMetrics {
    pub max: f64,
    pub median: f64,
    pub p90: f64,
    pub p99: f64,
}

/// The laser-cut output of the flat state.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CutMetrics {
    pub sheets: usize,
    pub beams: usize,
    /// Sheet width and height in mm.
    pub sheet_mm: [f64; 2],
    /// In-plane beam width in mm.
    pub beam_width_mm: f64,
    /// The SVG files, sheets first, then the assembled layout; then, with `cut_dxf`, the DXF
    /// files in the same order.
    pub files: Vec<String>,
}

/// The job hash recorded in a results folder, if the folder holds complete results.
pub fn recorded_hash(results_dir: &Path) -> Option<String> {
    let bytes = std::fs::read(results_dir.join("metrics.json")).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    if v.get("complete")?.as_bool()? {
        v.get("job_hash")?.as_str().map(str::to_string)
    } else {
        None
    }
}

/// Reads one results folder's `metrics.json`, refusing incomplete or foreign files.
pub fn read_metrics(results_dir: &Path) -> anyhow::Result<Metrics> {
    use anyhow::Context;
    let file = results_dir.join("metrics.json");
    let bytes = std::fs::read(&file).with_context(|| format!("cannot read {}", file.display()))?;
    let metrics: Metrics = serde_json::from_slice(&bytes)
        .with_context(|| format!("{}: not a {METRICS_FORMAT} file", file.display()))?;
    anyhow::ensure!(
        metrics.format == METRICS_FORMAT,
        "{}: format \"{}\", expected \"{METRICS_FORMAT}\"",
        file.display(),
        metrics.format
    );
    anyhow::ensure!(
        metrics.complete,
        "{}: the results are incomplete",
        file.display()
    );
    Ok(metrics)
}

/// The metrics of every result named by `paths`: a job's results folder (holding
/// `metrics.json`) or a folder of them (e.g. `results/`, whose job folders are taken in name
/// order). A path that is neither is an error.
pub fn collect_metrics(paths: &[std::path::PathBuf]) -> anyhow::Result<Vec<Metrics>> {
    // Every results folder once, with the folder it was read from.
    let mut out: Vec<(std::path::PathBuf, Metrics)> = Vec::new();
    let mut seen = std::collections::BTreeSet::new();
    for path in paths {
        if path.join("metrics.json").is_file() {
            if seen.insert(path.canonicalize().unwrap_or_else(|_| path.clone())) {
                out.push((path.clone(), read_metrics(path)?));
            }
            continue;
        }
        std::fs::read_dir(path).map_err(|e| {
            anyhow::anyhow!(
                "{}: {e}; expected a job's results folder or a folder of them",
                path.display()
            )
        })?;
        let mut dirs = Vec::new();
        results_folders_under(path, RESULTS_DEPTH, &mut dirs);
        dirs.sort();
        anyhow::ensure!(
            !dirs.is_empty(),
            "{}: no metrics.json in it or in its sub-folders; expected a job's results folder or a folder of them",
            path.display()
        );
        for d in dirs {
            if seen.insert(d.canonicalize().unwrap_or_else(|_| d.clone())) {
                let m = read_metrics(&d)?;
                out.push((d, m));
            }
        }
    }
    // Jobs of the same name from different folders (a job, and the same job in a test's or a
    // reproduction's results below the same root) are told apart by their folder.
    let mut count = std::collections::BTreeMap::new();
    for (_, m) in &out {
        *count.entry(m.job.clone()).or_insert(0usize) += 1;
    }
    Ok(out
        .into_iter()
        .map(|(dir, mut m)| {
            if count[&m.job] > 1 {
                m.job = format!("{} ({})", m.job, dir.display());
            }
            m
        })
        .collect())
}

/// How deep [`collect_metrics`] looks: a results folder holds jobs, a sweep's folder its
/// variants (`results/<sweep>/<key=value>/`).
pub(crate) const RESULTS_DEPTH: usize = 3;

/// The folders holding a `metrics.json` below `dir` (not `dir` itself), `depth` levels down.
/// Hidden folders are the runner's staging folders of unfinished jobs.
pub(crate) fn results_folders_under(dir: &Path, depth: usize, out: &mut Vec<std::path::PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for p in entries.filter_map(|e| e.ok().map(|e| e.path())) {
        let visible = p
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| !n.starts_with('.'));
        if !visible || !p.is_dir() {
            continue;
        }
        if p.join("metrics.json").is_file() {
            out.push(p);
        } else if depth > 1 {
            results_folders_under(&p, depth - 1, out);
        }
    }
}

#[cfg(test)]
impl Metrics {
    /// A complete record for tests: dome02-like counts; with `deployed`, a deployment's
    /// figures (deviation, stresses, stiffness), else none.
    pub(crate) fn sample_for_tests(name: &str, deployed: bool) -> Metrics {
        let stats = crate::geom::mesh::deviation_statistics(&[1.0, 2.0, 3.0]).unwrap();
        Metrics {
            format: METRICS_FORMAT.to_string(),
            job: name.to_string(),
            job_hash: String::new(),
            complete: true,
            tool_version: "0".to_string(),
            units: "cm".to_string(),
            num_joints: 56,
            num_rods: 16,
            num_segments: 96,
            n_q: deployed.then_some(304),
            target_surface: None,
            sim_time_s: deployed.then_some(75.5),
            opt_time_s: None,
            target_fit_percent: None,
            final_energy_percent: None,
            final_objective_percent: None,
            target_deviation: deployed.then(|| DeviationMetrics {
                state: "deployed".to_string(),
                target_bbox_diagonal: 10.0,
                joint_samples: 1,
                centerline_samples: 2,
                absolute: stats,
                percent: stats.scaled(10.0),
                joints_only: stats,
            }),
            von_mises: deployed.then(|| {
                [(
                    "deployed".to_string(),
                    StressMetrics {
                        max: 16.17,
                        median: 7.6,
                        p90: 12.0,
                        p99: 15.0,
                    },
                )]
                .into()
            }),
            cut: None,
            optimisation: None,
            design_fit: None,
            flatten: None,
            initial_target_deviation: None,
            warnings: Vec::new(),
            sweep: None,
            stiffness: deployed.then(|| crate::export::metrics::StiffnessMetrics {
                state: "deployed".to_string(),
                mu: 8.952065e-6,
                iterations: 4,
                residual: 1e-7,
                converged: true,
            }),
            stages: Default::default(),
            wall_time_s: 1.0,
            machine: Machine::default(),
        }
    }
}
