//! The deploy stage at the job edge: stage options from `[deploy]`, the continuation with
//! progress, `deployed.json`, `deployment.csv`, and the deployed state's target deviation.

use std::path::Path;

use crate::export::records::{write_record, DeployedRecord, DEPLOYED_FORMAT};
use crate::geom::mesh::{ClosestPointTree, TriMesh};
use crate::job::manifest::{DeploySpec, Job, PredictionMode, RigidMode};
use crate::job::outcome::{InStage, JobFailure, Stage, StageError};
use crate::job::pipeline::{write_file, StageObserver};
use crate::linkage::model::Linkage;
use crate::solve::continuation::Prediction;
use crate::stages::deploy::{deploy, DeployOptions, DeployResult, RigidHandling};
use crate::stages::deviation::{target_deviation, TargetDeviation};

/// What a deployment run of a job takes besides its `[deploy]` section: the target angle, the
/// file-name prefix of its outputs and, for the design optimisation and a flattened layout, the
/// target joints.
#[derive(Clone, Debug)]
pub struct DeployRun<'a> {
    /// The average opening angle to reach, resolved once per job (`[deploy] target_angle`, or
    /// the planarisation's after flattening), or the optimised design's.
    pub target_angle: f64,
    /// Prefix of `deployed.json` and `deployment.csv` (e.g. `initial_`).
    pub prefix: &'a str,
    /// Target joints instead of `[deploy] target_joints`.
    pub target_joints: Option<Vec<nalgebra::Vector3<f64>>>,
    /// `ω_J` instead of `[deploy] joint_weight` (0 while the optimisation's targets are unknown).
    pub joint_weight: Option<f64>,
    /// How the attraction pulls, instead of `[deploy] pop_weight` (attracted deployments).
    pub pull: Pull,
}

/// The pull of an attracted deployment onto its target.
#[derive(Clone, Debug, PartialEq)]
pub enum Pull {
    /// As `[deploy] pop_weight` says.
    AsJob,
    /// Pop with `[deploy] pop_weight` (its default when the job has none), then settle through
    /// these weights to the attraction's own: the optimiser's protocol for a guided build.
    Guided(Vec<f64>),
    /// No pop: the plain opening an unguided build performs.
    Free,
}

impl DeployRun<'_> {
    /// A run to `target_angle` with the `[deploy]` section as it is.
    pub fn to_angle(target_angle: f64) -> Self {
        DeployRun {
            target_angle,
            prefix: "",
            target_joints: None,
            joint_weight: None,
            pull: Pull::AsJob,
        }
    }
}

/// The optimiser's deployed equilibrium of the optimised design, as `deployed.json` records it.
pub struct TrackedState<'a> {
    pub linkage: &'a Linkage,
    pub average_angle: f64,
    /// Mean opening angle of the optimised design's flat equilibrium.
    pub flat_average_angle: f64,
    pub flat_energy: f64,
    /// With the optimiser's weak attraction.
    pub total_energy: f64,
    pub gradient_norm: f64,
    /// Newton iterations of all the optimisation's deployed re-solves.
    pub newton_iterations: usize,
    /// The optimisation's wall time.
    pub wall_time_s: f64,
}

/// The joint positions of a stored linkage (a target-joint file named by the job's `key`).
pub fn read_joint_positions(
    job: &Job,
    key: &str,
    path: &Path,
    stage: Stage,
) -> Result<Vec<nalgebra::Vector3<f64>>, JobFailure> {
    let linkage =
        crate::import::linkage::read_reference_linkage(path).in_stage(stage, || job.at_key(key))?;
    Ok(linkage
        .joints
        .iter()
        .map(|j| nalgebra::Vector3::new(j.pos[0], j.pos[1], j.pos[2]))
        .collect())
}

/// The failure of an attracted deployment without a target surface (found by `check` as well
/// as by the deploy stage).
pub fn attraction_without_target(job: &Job) -> JobFailure {
    JobFailure::stage_bare(
        Stage::Deploy,
        StageError::Invalid(format!(
            "{}: \"attract\" needs a target surface: add a [surface] section or use a layout file that stores one",
            job.at_key("deploy.rigid")
        )),
    )
}

/// The deploy stage's options from the job's `[deploy]` section (reads the target joints).
fn deploy_options(
    job: &Job,
    spec: &DeploySpec,
    target_mesh: Option<TriMesh>,
    run: &DeployRun<'_>,
) -> Result<DeployOptions, JobFailure> {
    let rigid = match spec.rigid {
        RigidMode::PinCentralJoint => RigidHandling::PinCentralJoint,
        RigidMode::Attract => {
            let mesh = target_mesh.ok_or_else(|| attraction_without_target(job))?;
            let targets = match (&run.target_joints, &spec.target_joints) {
                (Some(t), _) => Some(t.clone()),
                (None, Some(path)) => Some(read_joint_positions(
                    job,
                    "deploy.target_joints",
                    path,
                    Stage::Deploy,
                )?),
                (None, None) => None,
            };
            RigidHandling::Attract {
                mesh,
                weight: spec.attraction_weight,
                targets,
                joint_weight: run.joint_weight.unwrap_or(spec.joint_weight),
            }
        }
    };
    let (pop_weight, settle_through) = match (spec.rigid, &run.pull) {
        (RigidMode::PinCentralJoint, _) | (RigidMode::Attract, Pull::Free) => (None, Vec::new()),
        (RigidMode::Attract, Pull::AsJob) => (spec.pop_weight, Vec::new()),
        (RigidMode::Attract, Pull::Guided(through)) => (
            Some(spec.pop_weight.unwrap_or(DeployOptions::DEFAULT_POP_WEIGHT)),
            through.clone(),
        ),
    };
    Ok(DeployOptions {
        target_angle: run.target_angle,
        pop_weight,
        settle_through,
        z_perturbation: spec.z_perturbation,
        perturbation_seed: spec.perturbation_seed,
        stiffness: spec.stiffness,
        steps: spec.steps,
        rigid,
        grad_tol: spec.grad_tol,
        grad_tol_final: spec.grad_tol_final,
        newton_iters_per_step: spec.newton_iters_per_step,
        newton_iters_final: spec.newton_iters_final,
        prediction: match spec.prediction {
            PredictionMode::FirstOrder => Prediction::FirstOrder,
            PredictionMode::None => Prediction::None,
        },
    })
}

/// The deployment [`run_deploy`] runs, without its outputs or progress (the optimiser's branch
/// checks, `optimise.branch`).
pub fn deploy_quietly(
    job: &Job,
    spec: &DeploySpec,
    linkage: Linkage,
    target_mesh: Option<TriMesh>,
    run: &DeployRun<'_>,
) -> Result<DeployResult, JobFailure> {
    let opts = deploy_options(job, spec, target_mesh, run)?;
    deploy(linkage, &opts, &mut |_| {}).in_stage(Stage::Deploy, || job.at_key("deploy"))
}

/// The deploy stage with its outputs (`deployed.json`, `deployment.csv`).
pub fn run_deploy(
    job: &Job,
    spec: &DeploySpec,
    linkage: Linkage,
    target_mesh: Option<TriMesh>,
    run: &DeployRun<'_>,
    dir: &Path,
    observer: &dyn StageObserver,
) -> Result<DeployResult, JobFailure> {
    let opts = deploy_options(job, spec, target_mesh, run)?;
    let prefix = run.prefix;
    let steps = spec.steps;
    let result = deploy(linkage, &opts, &mut |r| {
        let label = if r.step > steps {
            format!("{prefix}deploy: final solve")
        } else {
            format!("{prefix}deploy: step {}/{steps}", r.step)
        };
        observer.stage(&label);
        tracing::debug!(
            step = r.step,
            angle = r.control,
            energy = r.energy,
            torque = r.torque,
            iterations = r.iterations,
            gradient = r.free_gradient_norm,
            factorisations = r.factorisations,
            evaluation_ms = r.timings.newton.evaluation.as_secs_f64() * 1e3,
            assembly_ms = r.timings.newton.assembly.as_secs_f64() * 1e3,
            factor_ms = r.timings.newton.factorisation.as_secs_f64() * 1e3,
            solve_ms = r.timings.newton.solve.as_secs_f64() * 1e3,
            line_search_ms = r.timings.newton.line_search.as_secs_f64() * 1e3,
            prediction_ms = r.timings.prediction.as_secs_f64() * 1e3,
            wall_ms = r.wall_time_s * 1e3,
            "continuation step"
        );
    })
    .in_stage(Stage::Deploy, || job.at_key("deploy"))?;
    tracing::info!(
        iterations = result.newton_iterations,
        wall_time_s = result.wall_time_s,
        energy = result.elastic_energy.total(),
        "deployed"
    );
    let record = DeployedRecord {
        format: DEPLOYED_FORMAT,
        rigid: match spec.rigid {
            RigidMode::PinCentralJoint => "pin-central-joint",
            RigidMode::Attract => "attract",
        },
        initial_average_angle: result.initial_average_angle,
        average_angle: result.average_angle,
        joint_positions: &result.joint_positions,
        elastic_energy: (&result.elastic_energy).into(),
        attraction_energy: result.attraction_energy,
        newton_iterations: result.newton_iterations,
        flat_presolve_iterations: result.flat_presolve_iterations,
        presolve_warning: result.presolve_stop.as_ref().map(|s| s.to_string()),
        flat_energy: result.flat_energy,
        final_gradient_norm: result.final_gradient_norm,
        wall_time_s: result.wall_time_s,
        centerlines: &result.centerlines,
    };
    write_record(
        &dir.join(format!("{prefix}deployed.json")),
        &record,
        job.output.pretty,
    )
    .in_stage_bare(Stage::Deploy)?;
    let mut csv = String::from(
        "step,average_angle,energy,torque,newton_iterations,free_gradient_norm,predicted,substeps\n",
    );
    for r in &result.steps {
        csv.push_str(&format!(
            "{},{:.17e},{:.17e},{:.17e},{},{:.6e},{},{}\n",
            r.step,
            r.control,
            r.energy,
            r.torque,
            r.iterations,
            r.free_gradient_norm,
            r.predicted,
            r.substeps
        ));
    }
    write_file(dir, &format!("{prefix}deployment.csv"), csv.as_bytes())?;
    Ok(result)
}

/// Writes `deployed.json` for a deployed state that no continuation of this job produced (the
/// design optimisation's tracked equilibrium of the optimised design).
pub fn write_deployed_state(
    job: &Job,
    state: &TrackedState<'_>,
    dir: &Path,
) -> Result<(), JobFailure> {
    let linkage = state.linkage;
    let joint_positions: Vec<[f64; 3]> = linkage
        .joint_positions()
        .iter()
        .map(|p| [p.x, p.y, p.z])
        .collect();
    let centerlines = linkage.centerline_polylines();
    let energy = linkage.energy_breakdown();
    let record = DeployedRecord {
        format: DEPLOYED_FORMAT,
        rigid: "attract",
        initial_average_angle: state.flat_average_angle,
        average_angle: state.average_angle,
        joint_positions: &joint_positions,
        elastic_energy: (&energy).into(),
        attraction_energy: state.total_energy - energy.total(),
        newton_iterations: state.newton_iterations,
        flat_presolve_iterations: 0,
        presolve_warning: None,
        flat_energy: state.flat_energy,
        final_gradient_norm: state.gradient_norm,
        wall_time_s: state.wall_time_s,
        centerlines: &centerlines,
    };
    write_record(&dir.join("deployed.json"), &record, job.output.pretty)
        .in_stage_bare(Stage::Optimise)
}

/// Distances of the deployed joints and centreline vertices to the target mesh; `which` names
/// the state in the log (the initial design's, the optimised one, a free opening).
pub fn deployed_deviation(
    linkage: &Linkage,
    mesh: &TriMesh,
    which: &str,
) -> Option<TargetDeviation> {
    let tree = ClosestPointTree::new(mesh.clone());
    let d = target_deviation(linkage, &tree)?;
    tracing::info!(
        mean_percent = d.all_percent.mean,
        max_percent = d.all_percent.max,
        "target deviation of {which}"
    );
    Some(d)
}
