//! The optimise stage at the job edge (docs/design/MATH.md §8): the initial design's deployment
//! (`initial_deployed.json`), the optimisation with its progress, checkpoint and
//! `optimisation.csv`, the optimised design as a curves file, and the optimised design's flat
//! state and deployment — the states the stress, mesh and cut outputs then describe.

use std::path::{Path, PathBuf};
use std::time::Instant;

use nalgebra::Vector3;

use crate::design::optimise::TargetTerm;
use crate::design::spline_map::SplineMapOptions;
use crate::export::atomic::write_json_atomic;
use crate::export::cshell::{write_cshell_design, CShellExtras};
use crate::export::metrics::{
    AttractionStageMetrics, FreeOpeningMetrics, OptimisationMetrics, StagePart,
};
use crate::geom::mesh::TriMesh;
use crate::geom::network::PlanarDesign;
use crate::job::manifest::{option_key, symmetry_name, DeploySpec, Job, OptimiseSpec, RigidMode};
use crate::job::outcome::{InStage, JobFailure, Stage, StageError};
use crate::job::pipeline::deploy::{
    deploy_quietly, deployed_deviation, run_deploy, write_deployed_state, DeployRun, Pull,
    TrackedState,
};
use crate::job::pipeline::{flat, write_file, StageObserver};
use crate::linkage::flat_design::FlatDesign;
use crate::linkage::model::Linkage;
use crate::rod::material::Material;
use crate::stages::deploy::{flat_equilibrium, linkage_from_design, DeployResult};
use crate::stages::layout::{flat_design_from_planar, LayoutOptions};
use crate::stages::optimise::{
    closest_target_joints, optimise, redeployment_differences_percent, BranchPolicy,
    OptimiseCheckpoint, OptimiseInput, OptimiseResult, OptimiseStageError, Redeploy,
    REDEPLOYMENT_TOLERANCE_PERCENT,
};

/// A checkpoint on disk: the job hash it belongs to and the stage's checkpoint.
#[derive(serde::Serialize, serde::Deserialize)]
struct CheckpointFile {
    job_hash: String,
    checkpoint: OptimiseCheckpoint,
}

/// What the optimise chain hands back to the pipeline.
pub struct OptimisedDesign {
    pub flat: FlatDesign,
    /// Flat equilibrium of the optimised design.
    pub flat_state: Linkage,
    /// The re-deployment of the optimised design from its flat state with the job's settings
    /// (a check: the optimiser's tracked state is what the outputs describe).
    pub redeployed: DeployResult,
    /// The initial design's deployment (Sim. Time of Table 1 is its continuation).
    pub initial: DeployResult,
    pub metrics: OptimisationMetrics,
    pub result: OptimiseResult,
    /// Where the chain's time went: the initial deployment (set-up, flat pre-solve and the
    /// continuation whose time is Sim. Time), the optimisation (Opt. Time), the redeployments.
    pub stage_parts: Vec<StagePart>,
}

/// Everything the chain needs from the pipeline.
pub struct ChainInputs<'a> {
    pub spec: &'a OptimiseSpec,
    pub deploy: &'a DeploySpec,
    pub flat: &'a FlatDesign,
    pub material: &'a Material,
    pub target_mesh: Option<TriMesh>,
    pub checkpoint: Option<&'a Path>,
    pub job_hash: &'a str,
    /// The target joints the layout brings (a flatten layout's, or a curves file's stored ones).
    pub layout_targets: Option<Vec<Vector3<f64>>>,
    /// The initial design's target angle (the job's, or the planarisation's).
    pub target_angle: f64,
}

fn invalid(job: &Job, key: &str, message: impl std::fmt::Display) -> JobFailure {
    JobFailure::stage_bare(
        Stage::Optimise,
        StageError::Invalid(format!("{}: {message}", job.at_key(key))),
    )
}

/// The target joints the job names (`optimise.target_joints`), checked against the layout.
fn file_target_joints(
    job: &Job,
    spec: &OptimiseSpec,
    num_joints: usize,
) -> Result<Option<Vec<Vector3<f64>>>, JobFailure> {
    let Some(path) = &spec.target_joints else {
        return Ok(None);
    };
    let joints =
        super::deploy::read_joint_positions(job, "optimise.target_joints", path, Stage::Optimise)?;
    if joints.len() != num_joints {
        return Err(invalid(
            job,
            "optimise.target_joints",
            format!(
                "{} joints in the file, the layout has {num_joints}",
                joints.len()
            ),
        ));
    }
    Ok(Some(joints))
}

fn read_checkpoint(path: Option<&Path>, job_hash: &str) -> Option<OptimiseCheckpoint> {
    let path = path?;
    let text = std::fs::read(path).ok()?;
    match serde_json::from_slice::<CheckpointFile>(&text) {
        Ok(c) if c.job_hash == job_hash => {
            tracing::info!(
                file = %path.display(),
                iteration = c.checkpoint.optimiser.iterations,
                "resuming the optimisation from its checkpoint"
            );
            Some(c.checkpoint)
        }
        Ok(_) => {
            tracing::info!(file = %path.display(), "ignoring the checkpoint of another version of the job");
            None
        }
        Err(e) => {
            tracing::warn!(file = %path.display(), "ignoring an unreadable checkpoint: {e}");
            None
        }
    }
}

/// The whole chain: initial deployment of `linkage` (built from the layout) → optimisation →
/// optimised design's flat state and deployment.
pub fn run_optimise_chain(
    job: &Job,
    inputs: ChainInputs<'_>,
    linkage: Linkage,
    dir: &Path,
    observer: &dyn StageObserver,
) -> Result<OptimisedDesign, JobFailure> {
    let ChainInputs {
        spec,
        deploy,
        flat,
        material,
        ref target_mesh,
        checkpoint,
        job_hash,
        target_angle,
        ..
    } = inputs;
    let design = flat.design.as_ref().ok_or_else(|| {
        invalid(
            job,
            "layout",
            "the design optimisation needs spline design variables",
        )
    })?;
    let mesh = target_mesh.clone().ok_or_else(|| {
        invalid(
            job,
            "optimise",
            "the design optimisation needs a target surface: add a [surface] section or use a layout file that stores one",
        )
    })?;
    let spline = SplineMapOptions {
        subdivision: flat.subdivision,
        mult: flat.mult.unwrap_or(SplineMapOptions::default().mult),
    };

    let mut stage_parts = Vec::new();
    let mut timed_part = |name: &str, since: Instant| {
        stage_parts.push(StagePart {
            name: name.to_string(),
            wall_time_s: since.elapsed().as_secs_f64(),
        })
    };
    let part_started = Instant::now();
    let (flat_state, initial, target) =
        initial_deployment(job, &inputs, linkage, &mesh, dir, observer)?;
    timed_part("initial deployment", part_started);
    let joints = target.joints.clone();
    let stage_weights = spec.options.stage_weights();
    let through = stage_weights[..stage_weights.len() - 1].to_vec();
    let redeploy = branch_redeployment(
        job,
        spec.options.branch,
        deploy,
        material,
        spline,
        &mesh,
        &joints,
        &through,
    );
    let input = OptimiseInput {
        design,
        spline,
        flat: flat_state,
        deployed: initial.linkage.clone(),
        target_angle,
        target,
        check_intersections: job.layout.check_intersections,
        redeploy,
    };
    let part_started = Instant::now();
    let result = run_optimisation(job, spec, input, checkpoint, job_hash, observer)?;
    timed_part("optimisation", part_started);
    tracing::info!(
        status = ?result.status,
        iterations = result.iterations,
        evaluations = result.evaluations,
        failed = result.failed_evaluations,
        wall_time_s = result.wall_time_s,
        final_objective_percent = result.final_objective_percent(),
        target_fit_percent = result.target_fit_percent(),
        final_energy_percent = result.final_energy_percent(),
        "design optimised"
    );
    write_file(
        dir,
        "optimisation.csv",
        optimisation_csv(&result).as_bytes(),
    )?;
    let joints_arr: Vec<[f64; 3]> = joints.iter().map(|p| [p.x, p.y, p.z]).collect();
    let path = dir.join("optimised_design.json");
    write_cshell_design(
        &path,
        &result.design,
        &CShellExtras {
            alpha_target: result.target_angle,
            subdivision: spline.subdivision,
            mult: spline.mult,
            init_e0: None,
            target: Some((&mesh, &joints_arr)),
        },
    )
    .in_stage_bare(Stage::Optimise)?;

    let (optimised_flat, optimised_linkage, flat_state) =
        fabricated_design(job, &result, spline, material)?;
    // The optimiser's equilibrium of the optimised design is the state the outputs describe:
    // it is the one the objective, Tgt. Fit. and Final En. were measured on, reached by tracking
    // the initial deployed state through the design changes. The deployment of the optimised
    // design from its flat state is run as a check and recorded (`redeployed.json`) with the
    // optimiser's protocol, as a guided build would deploy it: opened, popped onto the target
    // with the optimiser's target joints, settled through the attraction schedule to the
    // working weight. Beside it the plain opening (`free_redeployed.json`): a continuation
    // from flat without the pull may take another branch of the buckling problem.
    let last = result.last();
    let newton_iterations = result.newton_iterations;
    let open_freely = deploy.rigid == RigidMode::Attract && spec.free_opening;
    let free_linkage = open_freely.then(|| optimised_linkage.clone());
    observer.stage("re-deploy optimised design");
    let redeploy_run = DeployRun {
        prefix: "re",
        target_joints: Some(joints),
        joint_weight: None,
        pull: Pull::Guided(through),
        ..DeployRun::to_angle(result.target_angle)
    };
    let part_started = Instant::now();
    let redeployed = run_deploy(
        job,
        deploy,
        optimised_linkage,
        target_mesh.clone(),
        &redeploy_run,
        dir,
        observer,
    )?;
    timed_part("redeployment (guided)", part_started);
    let (difference, mean_difference) =
        redeployment_differences_percent(&result.deployed, &redeployed.linkage);
    if difference > REDEPLOYMENT_TOLERANCE_PERCENT {
        tracing::warn!(
            difference_percent = difference,
            optimised_energy = last.terms.deployed_energy,
            redeployed_energy = redeployed.elastic_energy.total(),
            "the optimised design deployed from its flat state with the optimiser's pull reaches another equilibrium than the optimiser's (joints differ by more than 1 % of the bounding box); the outputs describe the optimiser's, redeployed.json the other"
        );
    }
    let part_started = Instant::now();
    let free_opening = match free_linkage {
        Some(linkage) => Some(free_opening(
            job,
            deploy,
            linkage,
            &mesh,
            &redeploy_run,
            &result.deployed,
            dir,
            observer,
        )?),
        None => None,
    };
    if free_opening.is_some() {
        timed_part("free opening", part_started);
    }
    write_deployed_state(
        job,
        &TrackedState {
            linkage: &result.deployed,
            average_angle: result.target_angle,
            flat_average_angle: redeployed.initial_average_angle,
            flat_energy: flat_state.energy_breakdown().total(),
            total_energy: last.terms.deployed_total_energy,
            gradient_norm: last.terms.deployed_gradient_norm,
            newton_iterations,
            wall_time_s: result.wall_time_s,
        },
        dir,
    )?;
    let metrics = optimisation_metrics(
        spec,
        design.q.len(),
        &result,
        Redeployment {
            difference_percent: difference,
            mean_difference_percent: mean_difference,
            energy: redeployed.elastic_energy.total(),
            free_opening,
        },
    );
    Ok(OptimisedDesign {
        flat: optimised_flat,
        flat_state,
        redeployed,
        initial,
        metrics,
        result,
        stage_parts,
    })
}

/// The initial design's deployment (`initial_deployed.json`), its flat equilibrium (which the
/// optimiser tracks and constrains, from the same linkage) and the target term: the job's target
/// joints (a file, or the flattening's), else the closest points on the target surface of the
/// initial deployed joints.
fn initial_deployment(
    job: &Job,
    inputs: &ChainInputs<'_>,
    linkage: Linkage,
    mesh: &TriMesh,
    dir: &Path,
    observer: &dyn StageObserver,
) -> Result<(Linkage, DeployResult, TargetTerm), JobFailure> {
    let (spec, deploy, flat) = (inputs.spec, inputs.deploy, inputs.flat);
    // The initial design's deployment, onto the job's or the layout's target joints. Without
    // any, the joint term of the attraction waits for the optimisation's targets (the closest
    // points of this state), which coincide with the surface term here, so the state is the
    // same; but only the facets of the target then hold the shell's sliding along it, and the
    // continuation needs several times more Newton iterations (docs/validation.md, "The default
    // job's initial deployment").
    let known_targets =
        file_target_joints(job, spec, flat.num_joints)?.or_else(|| inputs.layout_targets.clone());
    // The flat equilibrium the optimiser tracks (and constrains) starts from the same linkage.
    let flat_state = flat::relaxed_flat_state(job, &linkage)?;
    observer.stage("initial deploy");
    let initial = run_deploy(
        job,
        deploy,
        linkage,
        inputs.target_mesh.clone(),
        &DeployRun {
            prefix: "initial_",
            target_joints: known_targets.clone(),
            joint_weight: known_targets.is_none().then_some(0.0),
            ..DeployRun::to_angle(inputs.target_angle)
        },
        dir,
        observer,
    )?;
    let joints = known_targets.unwrap_or_else(|| closest_target_joints(mesh, &initial.linkage));
    let features = spec
        .feature_joints
        .flags(flat)
        .map_err(|(i, message)| invalid(job, &format!("optimise.feature_joints[{i}]"), message))?;
    let target = TargetTerm {
        mesh: mesh.clone(),
        joints,
        features,
    };

    Ok((flat_state, initial, target))
}

/// The optimisation with its progress and checkpoint file.
fn run_optimisation(
    job: &Job,
    spec: &OptimiseSpec,
    input: OptimiseInput<'_>,
    checkpoint: Option<&Path>,
    job_hash: &str,
    observer: &dyn StageObserver,
) -> Result<OptimiseResult, JobFailure> {
    observer.stage("optimise: set-up");
    let resume = read_checkpoint(checkpoint, job_hash);
    let mut save = |c: &OptimiseCheckpoint| {
        if let Some(path) = checkpoint {
            let file = CheckpointFile {
                job_hash: job_hash.to_string(),
                checkpoint: c.clone(),
            };
            if let Err(e) = write_json_atomic(path, &file, false) {
                tracing::warn!(file = %path.display(), "cannot write the optimisation checkpoint: {e}");
            }
        }
    };
    let mut progress = |r: &crate::stages::optimise::IterationRow| {
        observer.stage(&format!(
            "optimise: it {} J {:.5} Tgt. Fit. {:.1}%",
            r.iteration, r.terms.objective, r.target_fit_percent
        ));
        tracing::debug!(
            iteration = r.iteration,
            objective = r.terms.objective,
            target_fit_percent = r.target_fit_percent,
            energy = r.terms.deployed_energy,
            newton = r.terms.deployed_newton_iterations,
            "outer iteration"
        );
    };
    optimise(input, &spec.options, resume, &mut save, &mut progress).map_err(|e| {
        let key = error_key(&e);
        JobFailure::StageFailed {
            stage: Stage::Optimise,
            context: Some(job.at_key(&key)),
            source: e.into(),
        }
    })
}

/// The optimised design as it will be fabricated: its flat layout (refused if it overlaps
/// itself), its linkage and that linkage's flat equilibrium.
fn fabricated_design(
    job: &Job,
    result: &OptimiseResult,
    spline: SplineMapOptions,
    material: &Material,
) -> Result<(FlatDesign, Linkage, Linkage), JobFailure> {
    let flat = flat_design_from_planar(
        result.design.clone(),
        &LayoutOptions {
            spline,
            check_intersections: job.layout.check_intersections,
        },
    )
    .in_stage(Stage::Optimise, || {
        format!(
            "{}: the optimised design's flat layout is not fabricable",
            job.file.display()
        )
    })?;
    let linkage = linkage_from_design(&flat, material)
        .in_stage(Stage::Optimise, || job.at_key("optimise"))?;
    let (flat_state, _) =
        flat_equilibrium(linkage.clone()).in_stage(Stage::FlatEquilibrium, || {
            format!(
                "{}: the optimised design's flat equilibrium did not converge",
                job.file.display()
            )
        })?;
    Ok((flat, linkage, flat_state))
}

/// The redeployment from flat the optimiser's branch checks follow (`optimise.branch`): the
/// candidate design's linkage deployed with the guided protocol of the final check
/// (`redeployed.json`) or opened freely, without outputs.
#[allow(clippy::too_many_arguments)]
fn branch_redeployment<'a>(
    job: &'a Job,
    policy: BranchPolicy,
    deploy: &'a DeploySpec,
    material: &'a Material,
    spline: SplineMapOptions,
    mesh: &'a TriMesh,
    joints: &[Vector3<f64>],
    through: &[f64],
) -> Option<Box<Redeploy<'a>>> {
    let pull = match policy {
        BranchPolicy::Tracked => return None,
        BranchPolicy::Guided => Pull::Guided(through.to_vec()),
        BranchPolicy::Free => Pull::Free,
    };
    let joints = joints.to_vec();
    Some(Box::new(move |design: &PlanarDesign, angle: f64| {
        let flat = flat_design_from_planar(
            design.clone(),
            &LayoutOptions {
                spline,
                check_intersections: job.layout.check_intersections,
            },
        )
        .map_err(|e| format!("the design's flat layout: {e}"))?;
        let linkage = linkage_from_design(&flat, material).map_err(|e| e.to_string())?;
        let run = DeployRun {
            target_joints: Some(joints.clone()),
            pull: pull.clone(),
            ..DeployRun::to_angle(angle)
        };
        deploy_quietly(job, deploy, linkage, Some(mesh.clone()), &run)
            .map(|r| r.linkage)
            .map_err(|e| e.to_string())
    }))
}

/// The job key an optimisation failure is about.
fn error_key(e: &OptimiseStageError) -> String {
    use crate::design::optimise::DesignError;
    match e {
        OptimiseStageError::Setup(DesignError::Symmetry(_)) => "optimise.symmetry".into(),
        OptimiseStageError::Setup(DesignError::Settings(o)) | OptimiseStageError::Options(o) => {
            option_key(o.option)
        }
        OptimiseStageError::Setup(DesignError::Setup { .. }) => "deploy".into(),
        _ => "optimise".into(),
    }
}

/// The optimised design deployed again from flat: the guided redeployment's distance to the
/// optimiser's state and energy, and the free opening.
struct Redeployment {
    difference_percent: f64,
    mean_difference_percent: f64,
    energy: f64,
    free_opening: Option<FreeOpeningMetrics>,
}

/// The plain opening of the optimised design (no pull onto the target,
/// `free_redeployed.json`) and where it lands against the optimiser's state `optimised`.
#[allow(clippy::too_many_arguments)]
fn free_opening(
    job: &Job,
    deploy: &DeploySpec,
    linkage: Linkage,
    mesh: &TriMesh,
    guided: &DeployRun<'_>,
    optimised: &Linkage,
    dir: &Path,
    observer: &dyn StageObserver,
) -> Result<FreeOpeningMetrics, JobFailure> {
    observer.stage("free opening of the optimised design");
    let free = run_deploy(
        job,
        deploy,
        linkage,
        Some(mesh.clone()),
        &DeployRun {
            prefix: "free_re",
            pull: Pull::Free,
            ..guided.clone()
        },
        dir,
        observer,
    )?;
    let (max, mean) = redeployment_differences_percent(optimised, &free.linkage);
    let deviation = deployed_deviation(&free.linkage, mesh, "the optimised design's free opening");
    let opening = FreeOpeningMetrics {
        energy: free.elastic_energy.total(),
        difference_percent: max,
        mean_difference_percent: mean,
        target_deviation_mean_percent: deviation.as_ref().map(|d| d.all_percent.mean),
        target_deviation_max_percent: deviation.as_ref().map(|d| d.all_percent.max),
        optimised_branch: max <= REDEPLOYMENT_TOLERANCE_PERCENT,
    };
    tracing::info!(
        energy = opening.energy,
        difference_percent = max,
        optimised_branch = opening.optimised_branch,
        "free opening of the optimised design (no pull onto the target)"
    );
    Ok(opening)
}

fn optimisation_metrics(
    spec: &OptimiseSpec,
    n_q_full: usize,
    r: &OptimiseResult,
    redeployment: Redeployment,
) -> OptimisationMetrics {
    let (first, last) = (r.initial(), r.last());
    OptimisationMetrics {
        status: format!("{:?}", r.status),
        converged: r.status.is_converged(),
        iterations: r.iterations,
        evaluations: r.evaluations,
        failed_evaluations: r.failed_evaluations,
        n_q: r.num_design_vars,
        n_q_full,
        symmetry: symmetry_name(&spec.options.settings.symmetry),
        optimise_angle: spec.options.settings.optimise_angle,
        initial_objective: first.terms.objective,
        final_objective: last.terms.objective,
        initial_energy: first.terms.deployed_energy,
        final_energy: last.terms.deployed_energy,
        initial_max_deviation: first.max_deviation,
        final_max_deviation: last.max_deviation,
        initial_target_angle: first.terms.average_angle,
        final_target_angle: r.target_angle,
        final_flat_soft_min_angle: last.terms.flat_soft_min_angle,
        e0: r.normalisation.e0,
        l0: r.normalisation.l0,
        newton_iterations_per_evaluation: r.newton_iterations as f64 / r.evaluations.max(1) as f64,
        ms_per_evaluation: 1e3 * r.wall_time_s / r.evaluations.max(1) as f64,
        phase_s: [
            ("spline_map", r.phase_times.spline_map),
            ("deployed_solve", r.phase_times.deployed_solve),
            ("deployed_adjoint", r.phase_times.deployed_adjoint),
            ("flat", r.phase_times.flat),
            ("regularisers", r.phase_times.regularisers),
        ]
        .into_iter()
        .map(|(k, v)| (k.to_string(), v))
        .collect(),
        resumed: r.resumed,
        redeployment_difference_percent: redeployment.difference_percent,
        redeployment_mean_difference_percent: redeployment.mean_difference_percent,
        redeployed_energy: redeployment.energy,
        free_opening: redeployment.free_opening,
        attraction_stages: r
            .stages
            .iter()
            .map(|(w, s)| AttractionStageMetrics {
                attraction_weight: *w,
                status: format!("{s:?}"),
            })
            .collect(),
        branch: spec.options.branch.name().to_string(),
        branch_checks: r.branch_syncs.clone(),
    }
}

/// `optimisation.csv`: one row per outer iteration (0 = the initial design).
fn optimisation_csv(r: &OptimiseResult) -> String {
    let mut csv = String::from(
        "iteration,objective,energy_term,target_term,laplacian_term,curvature_term,flat_energy_term,rest_length_term,target_fit_percent,max_deviation,deployed_energy,flat_soft_min_angle,average_angle,projected_gradient_norm,step_norm,max_violation,deployed_newton_iterations,flat_newton_iterations,evaluations,failed_evaluations,wall_time_s\n",
    );
    for row in &r.rows {
        let t = &row.terms;
        csv.push_str(&format!(
            "{},{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},{:.12e},{:.6},{:.12e},{:.12e},{},{:.12e},{:.6e},{:.6e},{:.6e},{},{},{},{},{:.3}\n",
            row.iteration,
            t.objective,
            t.energy_term,
            t.target_term,
            t.laplacian_term,
            t.curvature_term,
            t.flat_energy_term,
            t.rest_length_term,
            row.target_fit_percent,
            row.max_deviation,
            t.deployed_energy,
            t.flat_soft_min_angle.map_or(String::new(), |a| format!("{a:.12e}")),
            t.average_angle,
            row.projected_gradient_norm,
            row.step_norm,
            row.max_violation,
            t.deployed_newton_iterations,
            t.flat_newton_iterations,
            row.evaluations,
            row.failed_evaluations,
            row.wall_time_s
        ));
    }
    csv
}

/// The checkpoint file of a job: beside its results folder, outside the staging folder, so a
/// killed job's rerun finds it.
pub fn checkpoint_path(out_dir: &Path, job_name: &str) -> PathBuf {
    out_dir.join(format!("{job_name}.optimise-checkpoint.json"))
}
