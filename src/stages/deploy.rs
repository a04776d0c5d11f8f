//! The deploy stage (MATH.md §7.7, VALIDATION.md §6.1): drive the average opening angle of a
//! flat linkage to a target by continuation, removing rigid motions by pinning the central
//! joint or by a weak attraction to the target surface.

use nalgebra::Vector3;
use thiserror::Error;

use crate::geom::mesh::TriMesh;
use crate::linkage::attraction::{Attraction, AttractionParams};
use crate::linkage::model::{EnergyBreakdown, Linkage, LinkageError};
use crate::linkage::problem::{LinkageProblem, SolveMode};
use crate::solve::continuation::{continue_to, ContinuationOptions, Prediction, StepRecord};
use crate::solve::{NewtonOptions, NewtonSolver, NewtonStatus, Problem, SolveError};

/// How rigid motions are removed.
#[derive(Clone, Debug)]
pub enum RigidHandling {
    /// Fix position and rotation of the central joint of the flat state.
    PinCentralJoint,
    /// Attract the joints to `mesh` (and to `targets` with share `joint_weight`) with weight
    /// `weight`; only the average angle is fixed.
    Attract {
        mesh: TriMesh,
        weight: f64,
        targets: Option<Vec<Vector3<f64>>>,
        joint_weight: f64,
    },
}

#[derive(Clone, Debug)]
pub struct DeployOptions {
    /// Absolute average opening angle to reach (radians).
    pub target_angle: f64,
    pub steps: usize,
    pub rigid: RigidHandling,
    pub grad_tol: f64,
    pub grad_tol_final: f64,
    pub newton_iters_per_step: usize,
    pub newton_iters_final: usize,
    pub prediction: Prediction,
}

/// The deployed state and the path that led there.
#[derive(Clone, Debug)]
pub struct DeployResult {
    /// Joint positions, in the input joint order.
    pub joint_positions: Vec<[f64; 3]>,
    pub average_angle: f64,
    /// Elastic energy (DER + barrier), attraction excluded.
    pub elastic_energy: EnergyBreakdown,
    /// Attraction energy at the end (0 in pinned mode).
    pub attraction_energy: f64,
    pub newton_iterations: usize,
    /// The continuation alone (steps + final solve), excluding set-up and any flat pre-solve.
    pub wall_time_s: f64,
    /// Per segment, its centreline vertices.
    pub centerlines: Vec<Vec<[f64; 3]>>,
    /// Per step, then the final solve.
    pub steps: Vec<StepRecord>,
    pub initial_average_angle: f64,
    /// Iterations of the flat pre-solve with the attraction on (attracted mode only).
    pub flat_presolve_iterations: Option<usize>,
    /// `‖g_free‖₂` at the end.
    pub final_gradient_norm: f64,
}

#[derive(Debug, Error)]
pub enum DeployError {
    #[error("linkage: {0}")]
    Linkage(#[from] LinkageError),
    #[error("solver: {0}")]
    Solve(#[from] SolveError),
    #[error("the target mesh or target joints do not fit the linkage ({0})")]
    Attraction(String),
    #[error(
        "deployment failed at step {step} of {steps}: Newton ended with {status:?}, free-gradient norm {residual:.3e}"
    )]
    StepFailed {
        step: usize,
        steps: usize,
        status: NewtonStatus,
        residual: f64,
    },
}

/// Deploys `linkage` (normally a flat state) to `opts.target_angle`. `observer` sees every
/// continuation record as it is produced.
pub fn deploy(
    linkage: Linkage,
    opts: &DeployOptions,
    observer: &mut dyn FnMut(&StepRecord),
) -> Result<DeployResult, DeployError> {
    let (attraction, mode) = match &opts.rigid {
        RigidHandling::PinCentralJoint => (None, SolveMode::Pinned),
        RigidHandling::Attract {
            mesh,
            weight,
            targets,
            joint_weight,
        } => {
            let nj = linkage.joints().len();
            let targets = match targets {
                Some(t) if t.len() != nj => {
                    return Err(DeployError::Attraction(format!(
                        "{} target joints for {nj} joints",
                        t.len()
                    )))
                }
                Some(t) => t.clone(),
                // Without targets the joint term has weight 0; any positions do.
                None => linkage.joint_positions(),
            };
            let sec = linkage.section();
            let params = AttractionParams {
                weight: *weight,
                joint_weight: if opts_has_targets(&opts.rigid) {
                    *joint_weight
                } else {
                    0.0
                },
                // μ = 1: the feature set does not matter (VALIDATION.md §6.1, inferred).
                feature_multiplier: 1.0,
                // l0 = bbox diagonal of the rod vertices of the state the attraction is
                // created on (the flat state, MATH.md §6.2).
                l0: linkage.bbox_diagonal(),
                prefactor: sec.young_modulus * sec.area * linkage.total_segment_rest_length(),
            };
            let features = vec![false; nj];
            let a = Attraction::new(mesh.clone(), targets, &features, params).ok_or_else(|| {
                DeployError::Attraction("empty linkage or zero bounding box".into())
            })?;
            (Some(a), SolveMode::Attracted)
        }
    };
    let mut problem = LinkageProblem::new(linkage, &[], attraction)?;
    // The pinned joint is the central joint of the flat state; fixed once for the whole run.
    let fixed = problem.fixed_vars(mode);
    let control = problem.average_angle_system().average_angle_dof();
    let initial_average_angle = problem.vars()[control];

    let step_newton = NewtonOptions {
        grad_tol: opts.grad_tol,
        niter: opts.newton_iters_per_step,
        ..NewtonOptions::default()
    };
    let final_newton = NewtonOptions {
        grad_tol: opts.grad_tol_final,
        niter: opts.newton_iters_final,
        ..NewtonOptions::default()
    };
    let mut solver = NewtonSolver::new();

    // With the attraction on, the flat state is re-solved first (the reference does the same).
    let flat_presolve_iterations = if mode == SolveMode::Attracted {
        let rep = solver.solve(&mut problem, &fixed, &step_newton)?;
        Some(rep.iterations)
    } else {
        None
    };

    let cont = ContinuationOptions {
        steps: opts.steps,
        step_newton,
        final_newton,
        prediction: opts.prediction,
    };
    let report = continue_to(
        &mut problem,
        &mut solver,
        control,
        opts.target_angle,
        &fixed,
        &cont,
        observer,
    )?;
    if let Some(f) = &report.failure {
        return Err(DeployError::StepFailed {
            step: f.step,
            steps: opts.steps,
            status: f.status,
            residual: f.residual,
        });
    }
    let final_gradient_norm = report
        .steps
        .last()
        .map_or(f64::NAN, |s| s.free_gradient_norm);
    let average_angle = problem.vars()[control];
    let total = problem.energy();
    let linkage = problem.into_linkage();
    let elastic_energy = linkage.energy_breakdown();
    Ok(DeployResult {
        joint_positions: linkage
            .joint_positions()
            .iter()
            .map(|p| [p.x, p.y, p.z])
            .collect(),
        average_angle,
        attraction_energy: total - elastic_energy.total(),
        elastic_energy,
        newton_iterations: report.total_iterations,
        wall_time_s: report.wall_time_s,
        centerlines: linkage
            .segments()
            .iter()
            .map(|s| s.rod.positions().iter().map(|p| [p.x, p.y, p.z]).collect())
            .collect(),
        steps: report.steps,
        initial_average_angle,
        flat_presolve_iterations,
        final_gradient_norm,
    })
}

fn opts_has_targets(rigid: &RigidHandling) -> bool {
    matches!(
        rigid,
        RigidHandling::Attract {
            targets: Some(_),
            ..
        }
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::align::aligned_deviation;
    use crate::import::linkage::read_reference_linkage;

    fn data(p: &str) -> std::path::PathBuf {
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("tests/data")
            .join(p)
    }

    /// VALIDATION.md §6: deploy dome02's flat state to the stored deployed mean angle in 30
    /// steps (pinned mode, gradTol 1e−5) and compare with the stored deployed state after a
    /// rigid alignment. Acceptance (issue): joints within 0.3 % of the joint bbox diagonal,
    /// energy within 0.5 %; VALIDATION §6.3 aims at 0.05 % and 1e−4.
    #[test]
    fn dome02_pinned_deployment_matches_the_reference() {
        let flat = read_reference_linkage(&data("dome02/flat_initial.json.gz")).unwrap();
        let deployed = read_reference_linkage(&data("dome02/deployed_initial.json.gz")).unwrap();
        let target = deployed
            .derived
            .as_ref()
            .unwrap()
            .average_actuated_joint_angle;
        let linkage = Linkage::from_reference(&flat).unwrap();
        let opts = DeployOptions {
            target_angle: target,
            steps: 30,
            rigid: RigidHandling::PinCentralJoint,
            grad_tol: 1e-5,
            grad_tol_final: 1e-5,
            newton_iters_per_step: 500,
            newton_iters_final: 1000,
            prediction: Prediction::FirstOrder,
        };
        let mut records = 0;
        let result = deploy(linkage, &opts, &mut |r| {
            records += 1;
            println!(
                "step {:2}: {:3} its, {:2} factorisations, phases {:?}, {:.1} ms",
                r.step,
                r.iterations,
                r.factorizations,
                r.phase_times_s.map(|t| (t * 1e4).round() / 10.0),
                r.wall_time_s * 1e3
            );
        })
        .unwrap();
        assert_eq!(records, 31);
        assert!((result.average_angle - target).abs() < 1e-12);
        let ours: Vec<Vector3<f64>> = result
            .joint_positions
            .iter()
            .map(|p| Vector3::new(p[0], p[1], p[2]))
            .collect();
        let theirs: Vec<Vector3<f64>> = deployed
            .joints
            .iter()
            .map(|j| Vector3::new(j.pos[0], j.pos[1], j.pos[2]))
            .collect();
        let diag = crate::geom::mesh::bbox_diagonal(&theirs);
        let (max, rms) = aligned_deviation(&ours, &theirs).unwrap();
        let e_ref = deployed.derived.as_ref().unwrap().elastic_energy.total;
        let e_rel = (result.elastic_energy.total() - e_ref).abs() / e_ref;
        println!(
            "dome02 pinned: {} Newton iterations, {:.3} s, joints max {:.5}% rms {:.5}% of bbox, energy {:.10} (rel. diff {:.2e})",
            result.newton_iterations,
            result.wall_time_s,
            100.0 * max / diag,
            100.0 * rms / diag,
            result.elastic_energy.total(),
            e_rel
        );
        assert!(max / diag < 0.003, "max deviation {}", max / diag);
        assert!(e_rel < 0.005, "energy {e_rel}");
    }
}
