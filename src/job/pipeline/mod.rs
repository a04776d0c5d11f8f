//! The pipeline of one job: [`execute`] orders the stage calls — layout, material, surface,
//! flat state, deploy, cut, stress, meshes, plots, tables and report — and gathers what they
//! produce into a [`JobResults`] record, from which `metrics.json` is written last. Each stage
//! has its own file here; the stages themselves (in `stages/`) do no I/O.

mod cut;
mod deploy;
mod flat;
mod flatten;
#[cfg(test)]
mod fuzz_tests;
mod layout;
mod material;
mod meshes;
pub(crate) mod optimise;
mod report;
mod stress;
mod surface;
mod views;

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

pub use self::layout::{build_layout, build_layout_with, LayoutInput};
pub use self::optimise::checkpoint_path;
use crate::export::atomic::write_json_atomic;
use crate::export::metrics::{
    CutMetrics, DeviationMetrics, FitMetrics, FlattenMetrics, Machine, Metrics,
    OptimisationMetrics, StageMetrics, StagePart, StiffnessMetrics, StressMetrics, SurfaceMetrics,
    SweepMetrics, METRICS_FORMAT,
};
use crate::geom::mesh::TriMesh;
use crate::import::linkage::ReferenceLinkage;
use crate::job::manifest::{Job, LayoutSource, StressState, SweepPoint};
use crate::job::outcome::{IoContext, JobFailure, Stage, StageError};
use crate::linkage::flat_design::FlatDesign;
use crate::linkage::model::Linkage;
use crate::rod::material::Material;
use crate::stages::deviation::TargetDeviation;

/// Receives the name of each stage as it starts and each progress report within it (the CLI
/// shows them on the job's progress bar; the runner checks the job's time limit there).
pub trait StageObserver: Sync {
    fn stage(&self, stage: &str);
    /// A progress point with nothing to show (e.g. every planarisation iteration).
    fn poll(&self) {}
}

/// An observer that ignores everything (tests, library use).
pub struct Quiet;

impl StageObserver for Quiet {
    fn stage(&self, _stage: &str) {}
}

/// What `cshell-batch check` verifies of a job without running its stages: every data file it
/// names is read and checked (the target surface tessellated, target-joint files read) and its
/// flat layout is built. Returns the flat layout.
pub fn check_inputs(job: &Job) -> Result<CheckedJob, JobFailure> {
    // A flatten layout builds (and planarises) its surface itself.
    if let (Some(spec), false) = (&job.surface, job.layout.source == LayoutSource::Flatten) {
        surface::build_target_surface(job, spec)?;
    }
    if let Some(path) = job.deploy.as_ref().and_then(|d| d.target_joints.as_ref()) {
        deploy::read_joint_positions(job, "deploy.target_joints", path, Stage::Deploy)?;
    }
    if let Some(path) = job.optimise.as_ref().and_then(|o| o.target_joints.as_ref()) {
        deploy::read_joint_positions(job, "optimise.target_joints", path, Stage::Optimise)?;
    }
    let layout = layout::build_layout(job)?;
    // An attracted deployment needs a target: the job's surface (or flattened surface), or one
    // its layout file stores.
    let attracted = job
        .deploy
        .as_ref()
        .is_some_and(|d| d.rigid == crate::job::manifest::RigidMode::Attract);
    if attracted
        && job.surface.is_none()
        && flat::target_mesh(job, None, layout.reference.as_ref())?.is_none()
    {
        return Err(deploy::attraction_without_target(job));
    }
    let opening = if needs_linkage(job) {
        Some(opening_range(job, &layout)?)
    } else {
        None
    };
    Ok(CheckedJob {
        flat: layout.flat,
        opening,
    })
}

/// What `check` learns of a job without running its stages.
pub struct CheckedJob {
    pub flat: FlatDesign,
    /// Where the flat linkage as built can be opened to (`None` without a linkage).
    pub opening: Option<OpeningRange>,
}

/// The admissible range of `deploy.target_angle` for a flat linkage: above its flat mean
/// opening angle (below it the linkage closes), and below the angle where two neighbouring
/// beams of one family touch. In a cell of the grid two beams of one family lie `ℓ·sin α`
/// apart, `ℓ` the other family's segment between them; at the shortest segment they touch when
/// that falls to the beam width, at `α = π − asin(w/ℓ)`. An estimate for an even opening: a
/// deployment opens its cells unevenly, and the deployment finds where it really locks.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OpeningRange {
    /// The flat linkage's mean opening angle (rad).
    pub flat: f64,
    /// Where neighbouring beams of one family would touch (rad).
    pub locks_at: f64,
    /// The shortest segment's rest length and the beams' width in the plane (job units).
    pub shortest_segment: f64,
    pub beam_width: f64,
}

/// The opening range of the job's flat linkage as the layout builds it (its average-angle
/// variable and where its beams lock); on the way the sheet is checked against its beams
/// ([`cut::check_sheet_fits`]).
fn opening_range(job: &Job, layout: &LayoutInput) -> Result<OpeningRange, JobFailure> {
    let stored_material = layout.reference.as_ref().map(|r| &r.homogeneous_material);
    let material = material::build_material(job, stored_material)?;
    let stored = match layout.fit {
        Some(_) => None,
        None => layout.reference.as_ref(),
    };
    let linkage = flat::build_linkage(job, &layout.flat, stored, &material)?;
    let rods: Vec<usize> = layout.flat.segments.iter().map(|s| s.rod).collect();
    cut::check_sheet_fits(job, &material, &rods, &linkage)?;
    let shortest_segment = linkage.min_segment_rest_length();
    let beam_width = cut::beam_width_in_plane(&material);
    let problem = crate::linkage::problem::LinkageProblem::new(linkage, &[], None)
        .map_err(|e| JobFailure::stage_bare(Stage::Layout, StageError::Invalid(e.to_string())))?;
    use crate::solve::problem::Problem;
    let flat = problem.vars()[problem.average_angle_system().average_angle_dof()];
    let locks_at = std::f64::consts::PI - (beam_width / shortest_segment).min(1.0).asin();
    Ok(OpeningRange {
        flat,
        locks_at,
        shortest_segment,
        beam_width,
    })
}

/// What a finished optimisation must tell its user in words: a design worse than the one it
/// started from (Tgt. Fit. or Final Obj. above 100 %), and an optimised state that the guided
/// redeployment from flat does not reach (farther than 1 % of the bounding box).
fn optimisation_warnings(o: &crate::export::metrics::OptimisationMetrics) -> Vec<String> {
    let mut warnings = Vec::new();
    let fit = 100.0 * o.final_max_deviation / o.initial_max_deviation;
    let objective = 100.0 * o.final_objective / o.initial_objective;
    if fit > 100.0 || objective > 100.0 {
        warnings.push(format!(
            "optimisation: the optimised design is worse than the initial one (Tgt. Fit. {fit:.1} %, Final Obj. {objective:.1} % of the initial; stop: {}); check the deployment's attraction (deploy.rigid = \"attract\") and the weights",
            o.status
        ));
    }
    let difference = o.redeployment_difference_percent;
    if difference > crate::stages::optimise::REDEPLOYMENT_TOLERANCE_PERCENT {
        warnings.push(format!(
            "optimisation: the optimised design deployed again from flat with the optimiser's pull lands {difference:.1} % of the bounding box from the optimised state (redeployed.json): a build may reach another shape than the one the results describe"
        ));
    }
    warnings
}

/// Wall time of every finished stage, for `metrics.json`.
struct StageClock {
    job_started: Instant,
    stages: BTreeMap<String, StageMetrics>,
}

impl StageClock {
    fn new(job_started: Instant) -> Self {
        StageClock {
            job_started,
            stages: BTreeMap::new(),
        }
    }

    /// Runs `stage`, recording its wall time under `name` when it succeeds.
    fn time<T>(
        &mut self,
        name: &str,
        stage: impl FnOnce() -> Result<T, JobFailure>,
    ) -> Result<T, JobFailure> {
        let started = Instant::now();
        let value = stage()?;
        self.stages.insert(
            name.to_string(),
            StageMetrics {
                wall_time_s: started.elapsed().as_secs_f64(),
                started_s: started.duration_since(self.job_started).as_secs_f64(),
                parts: Vec::new(),
            },
        );
        Ok(value)
    }

    /// Records where the time of the finished stage `name` went.
    fn set_parts(&mut self, name: &str, parts: Vec<StagePart>) {
        if let Some(stage) = self.stages.get_mut(name) {
            stage.parts = parts;
        }
    }
}

/// What the stages of one job produced, for `metrics.json`, the plots and the report.
#[derive(Default)]
pub struct JobResults {
    pub target_surface: Option<SurfaceMetrics>,
    /// "Sim. Time": the deployment continuation's wall time.
    pub sim_time_s: Option<f64>,
    pub target_deviation: Option<TargetDeviation>,
    pub von_mises: Option<BTreeMap<String, StressMetrics>>,
    pub cut: Option<CutMetrics>,
    /// (angle°, energy, torque) at the end of each continuation step.
    pub deployment_series: Option<Vec<(f64, f64, f64)>>,
    /// The von Mises values of the last evaluated state.
    pub stress_values: Option<(StressState, Vec<f64>)>,
    /// The design optimisation: its summary, Opt. Time and the Table-1 ratios.
    pub optimisation: Option<OptimisationMetrics>,
    pub opt_time_s: Option<f64>,
    pub ratios: Option<[f64; 3]>,
    /// (iteration, J, Tgt. Fit. %) of every outer iteration, for the convergence plot.
    pub optimisation_series: Option<Vec<(f64, f64, f64)>>,
    pub design_fit: Option<FitMetrics>,
    pub flatten: Option<FlattenMetrics>,
    /// (iteration, mean length error %, residual force) of every planarisation iterate.
    pub flatten_series: Option<Vec<(f64, f64, f64)>>,
    /// With `[optimise]`: the initial design's deployed target deviation.
    pub initial_target_deviation: Option<TargetDeviation>,
    pub stiffness: Option<StiffnessMetrics>,
    /// What a stage warned about and went on (e.g. a flat pre-solve that stopped at its cap).
    pub warnings: Vec<String>,
    /// The design views and the interactive view's models, for the report.
    pub design_views: views::DesignViews,
}

/// Writes `bytes` as `file` into the results folder `dir` (atomically); a failure names the
/// file.
fn write_file(dir: &Path, file: &str, bytes: &[u8]) -> Result<(), JobFailure> {
    let path = dir.join(file);
    crate::export::atomic::write_atomic(&path, bytes)
        .io_context(|| format!("cannot write {}", path.display()))
}

/// Whether any stage after the layout needs the linkage itself.
fn needs_linkage(job: &Job) -> bool {
    job.deploy.is_some() || job.stress.is_some() || job.output.meshes || job.output.cut_sheets
}

/// Runs every stage of `job`, writing into `dir` (a staging folder; the caller commits it).
/// `metrics.json` is written last and marks the folder complete.
///
/// `checkpoint` is where a design optimisation keeps its last accepted iterate (outside `dir`,
/// so that a killed job's rerun resumes from it).
pub fn execute(
    job: &Job,
    dir: &Path,
    job_hash: &str,
    checkpoint: Option<&Path>,
    observer: &dyn StageObserver,
) -> Result<Metrics, JobFailure> {
    let started = Instant::now();
    let mut clock = StageClock::new(started);
    let mut results = JobResults::default();

    write_file(dir, "job.toml", job.text.as_bytes())?;

    let flattened = if job.layout.source == LayoutSource::Flatten {
        observer.stage("flatten");
        let flattened = clock.time("flatten", || flatten::run_flatten(job, observer))?;
        results.flatten = Some(flatten::write_flatten_outputs(job, &flattened, dir)?);
        results.flatten_series = Some(flatten::flatten_series(&flattened));
        Some(flattened)
    } else {
        None
    };
    // The deployment's target angle, resolved once: the job's, or after flattening the
    // planarisation's (MATH.md §9.8) when the job gives none.
    let target_angle = match &job.deploy {
        None => None,
        Some(d) => Some(
            d.target_angle
                .or(flattened.as_ref().map(|f| f.target_angle))
                .ok_or_else(|| {
                    JobFailure::stage_bare(
                        Stage::Deploy,
                        StageError::Invalid(format!(
                            "{}: missing; expected the average opening angle to reach, in radians",
                            job.at_key("deploy.target_angle")
                        )),
                    )
                })?,
        ),
    };

    observer.stage("layout");
    let LayoutInput {
        flat,
        reference,
        fit,
    } = clock.time("layout", || build_layout_with(job, flattened.as_ref()))?;
    // A fitted design builds its own linkage; the stored one still gives material and surface.
    let fitted = fit.is_some();
    results.design_fit = fit;
    tracing::info!(
        joints = flat.num_joints,
        rods = flat.num_rods,
        segments = flat.segments.len(),
        "layout ready"
    );

    observer.stage("material");
    let stored = reference.as_ref().map(|r| &r.homogeneous_material);
    let material = clock.time("material", || material::build_material(job, stored))?;

    let mut surface_mesh = None;
    if let Some(spec) = &job.surface {
        observer.stage("surface");
        let (mesh, metrics) = clock.time("surface", || surface::run_surface(job, spec, dir))?;
        results.target_surface = Some(metrics);
        surface_mesh = Some(mesh);
    }

    if job.output.flat_json {
        // With [optimise], flat.json is the optimised design's (written by the chain).
        let file = if job.optimise.is_some() {
            "initial_flat.json"
        } else {
            "flat.json"
        };
        observer.stage(&format!("write {file}"));
        flat::write_flat_json(job, &flat, &material, dir, file)?;
    }

    if needs_linkage(job) {
        let has_surface = surface_mesh.is_some();
        let inputs = MechanicsInputs {
            flat: &flat,
            reference: reference.as_ref(),
            fitted,
            material: &material,
            surface: surface_mesh,
            checkpoint,
            job_hash,
            flatten_targets: flattened.as_ref().map(|f| f.target_joints.clone()),
            layout_targets: match &flattened {
                Some(f) => Some(f.target_joints.clone()),
                None => flat::stored_target_joints(job, has_surface)?,
            },
            target_angle,
        };
        mechanics(job, inputs, dir, observer, &mut clock, &mut results)?;
    }

    let mut plots = Vec::new();
    if job.output.plots {
        plots = clock.time("plots", || {
            report::write_plots(
                job,
                dir,
                results.deployment_series.as_deref(),
                results.target_deviation.as_ref(),
                results.stress_values.as_ref(),
                results.optimisation_series.as_deref(),
                results.flatten_series.as_deref(),
            )
        })?;
    }
    let design_views = std::mem::take(&mut results.design_views);
    let metrics = job_metrics(job, job_hash, &flat, results, clock, started);
    report::write_tables(&metrics, dir)?;
    if job.output.report {
        report::write_report(job, &metrics, &design_views, &plots, dir)?;
    }
    let path = dir.join("metrics.json");
    write_json_atomic(&path, &metrics, true)
        .io_context(|| format!("cannot write {}", path.display()))?;
    Ok(metrics)
}

/// What the stages that act on the linkage start from.
struct MechanicsInputs<'a> {
    flat: &'a FlatDesign,
    reference: Option<&'a ReferenceLinkage>,
    /// The layout is a spline design fitted to `reference`.
    fitted: bool,
    material: &'a Material,
    /// The job's tessellated `[surface]`, if any.
    surface: Option<TriMesh>,
    checkpoint: Option<&'a Path>,
    job_hash: &'a str,
    /// The flatten stage's target joints (a flatten layout).
    flatten_targets: Option<Vec<nalgebra::Vector3<f64>>>,
    /// The target joints the layout brings: the flatten stage's, or those a curves file stores
    /// with its target mesh ([`flat::stored_target_joints`]).
    layout_targets: Option<Vec<nalgebra::Vector3<f64>>>,
    /// The deployment's target angle (with `[deploy]`).
    target_angle: Option<f64>,
}

/// The stages that act on the linkage: flat equilibrium, deploy (with the target deviation) or
/// the design optimisation, cut sheets, stresses and meshes.
fn mechanics(
    job: &Job,
    inputs: MechanicsInputs<'_>,
    dir: &Path,
    observer: &dyn StageObserver,
    clock: &mut StageClock,
    results: &mut JobResults,
) -> Result<(), JobFailure> {
    let stored = if inputs.fitted {
        None
    } else {
        inputs.reference
    };
    let linkage = flat::build_linkage(job, inputs.flat, stored, inputs.material)?;
    let rods: Vec<usize> = inputs.flat.segments.iter().map(|s| s.rod).collect();
    cut::check_sheet_fits(job, inputs.material, &rods, &linkage)?;
    let target_mesh = flat::target_mesh(job, inputs.surface.clone(), inputs.reference)?;
    let mut run = StageRun {
        job,
        dir,
        observer,
        clock,
        results,
    };
    let states = match (&job.optimise, &job.deploy, inputs.target_angle) {
        (Some(spec), Some(deploy_spec), Some(target_angle)) => optimised_states(
            &mut run,
            &inputs,
            OptimiseJob {
                spec,
                deploy_spec,
                target_angle,
            },
            linkage,
            &target_mesh,
        )?,
        _ => deployed_states(&mut run, &inputs, linkage, &target_mesh)?,
    };
    state_outputs(&mut run, &inputs, states, target_mesh.as_ref())
}

/// Where a job's stages write, report and record.
struct StageRun<'a> {
    job: &'a Job,
    dir: &'a Path,
    observer: &'a dyn StageObserver,
    clock: &'a mut StageClock,
    results: &'a mut JobResults,
}

/// The design optimisation's sections of a job, with the resolved target angle.
struct OptimiseJob<'a> {
    spec: &'a crate::job::manifest::OptimiseSpec,
    deploy_spec: &'a crate::job::manifest::DeploySpec,
    target_angle: f64,
}

/// The states the linkage stages leave for the outputs.
#[derive(Default)]
struct MechanicsStates {
    states: Vec<(StressState, Linkage)>,
    /// With [optimise]: the initial design's deployed state, for the views' comparison.
    initial_deployed: Option<Linkage>,
    /// The state whose stiffness was computed and its lowest mode, for stiffness_mode.ply.
    stiffness_mode: Option<(Linkage, Vec<Vec<[f64; 3]>>)>,
}

/// With `[optimise]`: the optimise chain and its results; the states are the optimised
/// design's flat equilibrium and the optimiser's deployed equilibrium.
fn optimised_states(
    run: &mut StageRun<'_>,
    inputs: &MechanicsInputs<'_>,
    sections: OptimiseJob<'_>,
    linkage: Linkage,
    target_mesh: &Option<TriMesh>,
) -> Result<MechanicsStates, JobFailure> {
    let StageRun {
        job,
        dir,
        observer,
        ref mut clock,
        ref mut results,
    } = *run;
    let OptimiseJob {
        spec,
        deploy_spec,
        target_angle,
    } = sections;
    let (flat, material) = (inputs.flat, inputs.material);
    let mut out = MechanicsStates::default();
    observer.stage("optimise");
    let chain = clock.time("optimise", || {
        optimise::run_optimise_chain(
            job,
            optimise::ChainInputs {
                spec,
                deploy: deploy_spec,
                flat,
                material,
                target_mesh: target_mesh.clone(),
                checkpoint: inputs.checkpoint,
                job_hash: inputs.job_hash,
                layout_targets: inputs.layout_targets.clone(),
                target_angle,
            },
            linkage,
            dir,
            observer,
        )
    })?;
    clock.set_parts("optimise", chain.stage_parts.clone());
    if job.output.flat_json {
        flat::write_flat_json(job, &chain.flat, material, dir, "flat.json")?;
    }
    results.sim_time_s = Some(chain.initial.wall_time_s);
    results.deployment_series = Some(series(&chain.redeployed));
    results.stiffness = stiffness_metrics("redeployed", &chain.redeployed);
    push_deployment_warnings(&mut results.warnings, "initial deployment", &chain.initial);
    push_presolve_warning(&mut results.warnings, "re-deployment", &chain.redeployed);
    results
        .warnings
        .extend(optimisation_warnings(&chain.metrics));
    if job.output.meshes {
        out.stiffness_mode = chain
            .redeployed
            .stiffness
            .as_ref()
            .map(|k| (chain.redeployed.linkage.clone(), k.mode.clone()));
    }
    results.opt_time_s = Some(chain.result.wall_time_s);
    results.ratios = Some([
        chain.result.target_fit_percent(),
        chain.result.final_energy_percent(),
        chain.result.final_objective_percent(),
    ]);
    results.optimisation_series = Some(
        chain
            .result
            .rows
            .iter()
            .map(|r| (r.iteration as f64, r.terms.objective, r.target_fit_percent))
            .collect(),
    );
    results.optimisation = Some(chain.metrics);
    if let Some(mesh) = &target_mesh {
        results.target_deviation = clock.time("target deviation", || {
            Ok(deploy::deployed_deviation(
                &chain.result.deployed,
                mesh,
                "the optimised deployed state",
            ))
        })?;
        results.initial_target_deviation = deploy::deployed_deviation(
            &chain.initial.linkage,
            mesh,
            "the initial design's deployed state",
        );
    }
    out.initial_deployed = Some(chain.initial.linkage.clone());
    out.states.push((StressState::Flat, chain.flat_state));
    out.states
        .push((StressState::Deployed, chain.result.deployed));
    Ok(out)
}

/// Without `[optimise]`: the flat equilibrium where something needs it, and the deployment.
fn deployed_states(
    run: &mut StageRun<'_>,
    inputs: &MechanicsInputs<'_>,
    linkage: Linkage,
    target_mesh: &Option<TriMesh>,
) -> Result<MechanicsStates, JobFailure> {
    let StageRun {
        job,
        dir,
        observer,
        ref mut clock,
        ref mut results,
    } = *run;
    let wants = |s: StressState| job.stress.as_ref().is_some_and(|st| st.states.contains(&s));
    let mut out = MechanicsStates::default();
    // The flat equilibrium is solved for what needs it; the views show it when it exists.
    if wants(StressState::Flat) || job.output.meshes || job.output.cut_sheets {
        out.states
            .push((StressState::Flat, flat::relaxed_flat_state(job, &linkage)?));
    }
    if let (Some(spec), Some(target_angle)) = (&job.deploy, inputs.target_angle) {
        observer.stage("deploy");
        let result = clock.time("deploy", || {
            deploy::run_deploy(
                job,
                spec,
                linkage,
                target_mesh.clone(),
                &deploy::DeployRun {
                    target_joints: inputs.layout_targets.clone(),
                    ..deploy::DeployRun::to_angle(target_angle)
                },
                dir,
                observer,
            )
        })?;
        results.sim_time_s = Some(result.wall_time_s);
        results.deployment_series = Some(series(&result));
        results.stiffness = stiffness_metrics("deployed", &result);
        push_deployment_warnings(&mut results.warnings, "deployment", &result);
        if job.output.meshes {
            out.stiffness_mode = result
                .stiffness
                .as_ref()
                .map(|k| (result.linkage.clone(), k.mode.clone()));
        }
        if let Some(mesh) = &target_mesh {
            results.target_deviation = clock.time("target deviation", || {
                Ok(deploy::deployed_deviation(
                    &result.linkage,
                    mesh,
                    "the deployed state",
                ))
            })?;
        }
        out.states.push((StressState::Deployed, result.linkage));
    }
    Ok(out)
}

/// The outputs of the states: cut sheets, stresses, meshes and views.
fn state_outputs(
    run: &mut StageRun<'_>,
    inputs: &MechanicsInputs<'_>,
    mechanics: MechanicsStates,
    target_mesh: Option<&TriMesh>,
) -> Result<(), JobFailure> {
    let StageRun {
        job,
        dir,
        observer,
        ref mut clock,
        ref mut results,
    } = *run;
    let MechanicsStates {
        states,
        initial_deployed,
        stiffness_mode,
    } = mechanics;
    let material = inputs.material;
    let wants = |s: StressState| job.stress.as_ref().is_some_and(|st| st.states.contains(&s));
    // Rod (curve) id of every segment, for per-rod summaries, meshes and cut pieces.
    let rods: Vec<usize> = inputs.flat.segments.iter().map(|s| s.rod).collect();
    if job.output.cut_sheets {
        if let Some((_, linkage)) = states.iter().find(|(s, _)| *s == StressState::Flat) {
            observer.stage("cut sheets");
            results.cut = Some(clock.time("cut", || {
                cut::write_cut_sheets(job, material, &rods, linkage, dir)
            })?);
        }
    }
    if states.is_empty() || (job.stress.is_none() && !job.output.meshes && !job.output.plots) {
        return Ok(());
    }
    observer.stage("stress");
    let stresses = clock.time("stress", || {
        let stresses = stress::state_stresses(job, material, &rods, &states)?;
        if let (Some((state, _)), Some(st)) = (states.last(), stresses.last()) {
            let values = st.reported_von_mises().collect();
            results.stress_values = Some((*state, values));
        }
        if job.stress.is_some() {
            results.von_mises = Some(stress::write_stress(job, &states, &stresses, dir, &wants)?);
        }
        Ok(stresses)
    })?;
    // Per segment, per centreline vertex: the deployed states' distances to the target.
    let tree = target_mesh
        .filter(|_| job.output.meshes || job.output.plots)
        .map(|m| crate::geom::mesh::ClosestPointTree::new(m.clone()));
    let distances_of = |linkage: &Linkage| {
        tree.as_ref()
            .map(|t| crate::stages::deviation::centerline_vertex_distances(linkage, t))
    };
    let distances: Vec<Option<Vec<Vec<f64>>>> = states
        .iter()
        .map(|(state, linkage)| match state {
            StressState::Deployed => distances_of(linkage),
            StressState::Flat => None,
        })
        .collect();
    if job.output.meshes {
        observer.stage("meshes");
        clock.time("meshes", || {
            meshes::write_meshes(
                job,
                material,
                &rods,
                &states,
                &stresses,
                &distances,
                target_mesh,
                stiffness_mode.as_ref().map(|(l, m)| (l, m.as_slice())),
                dir,
            )
        })?;
    }
    if job.output.meshes || job.output.plots {
        observer.stage("views");
        results.design_views = clock.time("views", || {
            views::write_state_views(
                job,
                material,
                &rods,
                views::StateInputs {
                    states: &states,
                    stresses: &stresses,
                    distances: &distances,
                    initial_deployed: initial_deployed.as_ref().map(|l| (l, distances_of(l))),
                },
                &views::ViewContext {
                    target: target_mesh,
                    flatten_targets: inputs.flatten_targets.as_deref(),
                },
                dir,
            )
        })?;
    }
    Ok(())
}

/// (angle°, energy, torque) at the end of each continuation step.
fn series(result: &crate::stages::deploy::DeployResult) -> Vec<(f64, f64, f64)> {
    result
        .steps
        .iter()
        .map(|r| (r.control.to_degrees(), r.energy, r.torque))
        .collect()
}

fn deviation_metrics(state: &str, d: &TargetDeviation) -> DeviationMetrics {
    DeviationMetrics {
        state: state.to_string(),
        target_bbox_diagonal: d.target_bbox_diagonal,
        joint_samples: d.joint_distances.len(),
        centerline_samples: d.centerline_distances.len(),
        absolute: d.all,
        percent: d.all_percent,
        joints_only: d.joints,
    }
}

/// What a deployment from flat of the job's design must tell in words: a pre-solve stopped at
/// its cap, a state that stayed planar, a linkage closed instead of opened.
fn push_deployment_warnings(
    warnings: &mut Vec<String>,
    which: &str,
    result: &crate::stages::deploy::DeployResult,
) {
    push_presolve_warning(warnings, which, result);
    push_planar_warning(warnings, which, result);
    push_closing_warning(warnings, which, result);
}

/// A deployed state whose joints lie within this share of their bounding-box diagonal of
/// their best plane counts as planar: a shell of 0.1 % rise is no shell.
const PLANAR_EXTENT_SHARE: f64 = 1e-3;

/// Records a deployment that opened in its plane instead of buckling into a shell, with why:
/// the elastic energy its opening cost (a compatible linkage opens as a mechanism, for free).
fn push_planar_warning(
    warnings: &mut Vec<String>,
    which: &str,
    result: &crate::stages::deploy::DeployResult,
) {
    // The joint centres, not the centrelines: the two families' beams lie on layers a beam
    // thickness apart even in a flat linkage.
    let points: Vec<nalgebra::Vector3<f64>> = result
        .joint_positions
        .iter()
        .map(|p| nalgebra::Vector3::from(*p))
        .collect();
    let diagonal = crate::geom::mesh::bbox_diagonal(&points);
    let extent = crate::geom::mesh::out_of_plane_extent(&points);
    if diagonal > 0.0 && extent < PLANAR_EXTENT_SHARE * diagonal {
        // Why it stays flat: an opening that costs (next to) nothing is a mechanism; one that
        // costs energy bent the beams in their plane. The scale is the energy of bending every
        // beam, about its weaker axis, to a curvature of one over the diagonal.
        let linkage = &result.linkage;
        let section = linkage.section();
        let bending_scale = section.young_modulus
            * section.inertia[0].min(section.inertia[1])
            * linkage.total_segment_rest_length()
            / (diagonal * diagonal);
        let energy = result.elastic_energy.total();
        let why = if energy < 1e-6 * bending_scale {
            "the layout is a compatible linkage, a mechanism that opens in its plane without \
             bending its beams, as straight beams in a grid or rhombus layout are; curved beams \
             buckle into a shell (curve offsets, a Möbius-warped grid, the radial generator or a \
             flattened surface; docs/jobs.md)"
        } else {
            "its beams bent in their plane without buckling out of it: open it further (a \
             larger deploy.target_angle) or curve the beams more"
        };
        let message = format!(
            "{which}: the deployed state is planar (its joints out of their plane by {:.2e} of \
             their bounding box; elastic energy {energy:.2e}): {why}",
            extent / diagonal,
        );
        tracing::warn!("{message}");
        warnings.push(message);
    }
}

/// Records a deployment that closed its linkage instead of opening it: a target angle below the
/// flat mean angle folds the beams together (`check` prints the admissible range).
fn push_closing_warning(
    warnings: &mut Vec<String>,
    which: &str,
    result: &crate::stages::deploy::DeployResult,
) {
    if result.average_angle < result.initial_average_angle {
        let message = format!(
            "{which}: deploy.target_angle {:.4} lies below the flat mean opening angle {:.4}, so the deployment closed the linkage instead of opening it; choose a target above it (`cshell-batch check` prints the range)",
            result.average_angle, result.initial_average_angle
        );
        tracing::warn!("{message}");
        warnings.push(message);
    }
}

/// Records a deployment's flat pre-solve that stopped short of its tolerance.
fn push_presolve_warning(
    warnings: &mut Vec<String>,
    which: &str,
    result: &crate::stages::deploy::DeployResult,
) {
    if let Some(stop) = &result.presolve_stop {
        warnings.push(format!("{which}: {stop}"));
    }
}

/// `metrics.json` of a finished job.
fn job_metrics(
    job: &Job,
    job_hash: &str,
    flat: &FlatDesign,
    results: JobResults,
    clock: StageClock,
    started: Instant,
) -> Metrics {
    Metrics {
        format: METRICS_FORMAT.to_string(),
        job: job.name.clone(),
        job_hash: job_hash.to_string(),
        complete: true,
        tool_version: env!("CARGO_PKG_VERSION").to_string(),
        units: job.units.name().to_string(),
        num_joints: flat.num_joints,
        num_rods: flat.num_rods,
        num_segments: flat.segments.len(),
        // After the symmetric reduction when the design is optimised (Table 1's n_q).
        n_q: results.optimisation.as_ref().map(|o| o.n_q).or(flat.n_q()),
        target_surface: results.target_surface,
        sim_time_s: results.sim_time_s,
        opt_time_s: results.opt_time_s,
        target_fit_percent: results.ratios.map(|r| r[0]),
        final_energy_percent: results.ratios.map(|r| r[1]),
        final_objective_percent: results.ratios.map(|r| r[2]),
        target_deviation: results
            .target_deviation
            .as_ref()
            .map(|d| deviation_metrics("deployed", d)),
        initial_target_deviation: results
            .initial_target_deviation
            .as_ref()
            .map(|d| deviation_metrics("initial deployed", d)),
        flatten: results.flatten,
        von_mises: results.von_mises,
        cut: results.cut,
        optimisation: results.optimisation,
        design_fit: results.design_fit,
        stiffness: results.stiffness,
        warnings: results.warnings,
        sweep: job.sweep.as_ref().map(sweep_metrics),
        stages: clock.stages,
        wall_time_s: started.elapsed().as_secs_f64(),
        machine: Machine::current(),
    }
}

fn stiffness_metrics(
    state: &str,
    result: &crate::stages::deploy::DeployResult,
) -> Option<StiffnessMetrics> {
    result.stiffness.as_ref().map(|k| StiffnessMetrics {
        state: state.to_string(),
        mu: k.mu,
        iterations: k.iterations,
        residual: k.residual,
        converged: k.converged,
    })
}

fn sweep_metrics(point: &SweepPoint) -> SweepMetrics {
    SweepMetrics {
        name: point.base.clone(),
        variant: point.index,
        values: point
            .values
            .iter()
            .map(|v| (v.key.clone(), toml_to_json(&v.value)))
            .collect(),
    }
}

/// A TOML value as JSON (a date as its text; a non-finite float, which JSON lacks, as text).
fn toml_to_json(v: &toml::Value) -> serde_json::Value {
    use serde_json::Value as J;
    match v {
        toml::Value::String(s) => J::String(s.clone()),
        toml::Value::Integer(i) => J::from(*i),
        toml::Value::Float(x) => {
            serde_json::Number::from_f64(*x).map_or_else(|| J::String(x.to_string()), J::Number)
        }
        toml::Value::Boolean(b) => J::Bool(*b),
        toml::Value::Datetime(d) => J::String(d.to_string()),
        toml::Value::Array(items) => J::Array(items.iter().map(toml_to_json).collect()),
        toml::Value::Table(t) => J::Object(
            t.iter()
                .map(|(k, v)| (k.clone(), toml_to_json(v)))
                .collect(),
        ),
    }
}
