//! The deploy stage (docs/design/MATH.md §7.7, docs/design/VALIDATION.md §6.1): drive the average
//! opening angle of a flat linkage to a target by continuation, removing rigid motions by pinning
//! the central joint or by a weak attraction to the target surface.

use std::time::{Duration, Instant};

use nalgebra::Vector3;
use thiserror::Error;

use crate::geom::mesh::TriMesh;
use crate::geom::network::Family;
use crate::linkage::attraction::{Attraction, AttractionParams};
use crate::linkage::construct::linkage_from_flat_design;
use crate::linkage::flat_design::FlatDesign;
use crate::linkage::model::{EnergyBreakdown, Linkage, LinkageError, SectionData};
use crate::linkage::problem::{LinkageProblem, SolveMode};
use crate::rod::der::RodMaterial;
use crate::rod::material::Material;
use crate::solve::continuation::{
    continue_to, ContinuationOptions, ContinuationReport, Perturbation, Prediction, StepRecord,
    StepTimings,
};
use crate::solve::newton::Eigenpair;
use crate::solve::options::{count_in, positive, OptionError};
use crate::solve::{NewtonOptions, NewtonSolver, NewtonStatus, NewtonTimings, Problem, SolveError};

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
    /// With attraction: the weight of a first, strong deployment that "pops" the shape toward
    /// the surface; the state then settles at the target angle with the attraction's own weight
    /// (docs/design/MATH.md §9.8).
    pub pop_weight: Option<f64>,
    /// After a pop: the weights the popped state settles through, in order, before the
    /// attraction's own weight (an optimisation's attraction schedule, so that a redeployment
    /// follows the optimiser's protocol). Empty: one settle.
    pub settle_through: Vec<f64>,
    /// Also compute the deployed state's stiffness (the lowest mode of `H v = μ M v`).
    pub stiffness: bool,
    /// Amplitude (length units) of a seeded random perturbation of the joints' z coordinates
    /// before every opening step (`deploy.z_perturbation`): breaks a symmetric start, as the
    /// authors' deployment option does. 0: none.
    pub z_perturbation: f64,
    /// Seed of that perturbation (the job's `seed`).
    pub perturbation_seed: u64,
}

impl DeployOptions {
    /// Opening steps (docs/design/MATH.md §7.8) and their range.
    pub const DEFAULT_STEPS: usize = 30;
    pub const MAX_STEPS: usize = 100_000;
    /// Gradient tolerance of every solve (the reference's effective value, MATH.md §7.7).
    pub const DEFAULT_GRAD_TOL: f64 = 1e-5;
    pub const DEFAULT_NEWTON_ITERS_PER_STEP: usize = 500;
    pub const DEFAULT_NEWTON_ITERS_FINAL: usize = 1000;
    pub const MAX_NEWTON_ITERS: usize = 1_000_000;
    /// Attraction weight `w_a` of the authors' deployments (MATH.md §6.2).
    pub const DEFAULT_ATTRACTION_WEIGHT: f64 = 1e-5;
    /// The weak attraction after flattening (MATH.md §9.8, the saddle's 10⁻⁴).
    pub const FLATTENED_ATTRACTION_WEIGHT: f64 = 1e-4;
    /// The strong attraction of the "pop" deployment after flattening (MATH.md §9.8).
    pub const DEFAULT_POP_WEIGHT: f64 = 1.0;
    /// `ω_J` when target joints are given (MATH.md §6.2); 0 without them.
    pub const DEFAULT_JOINT_WEIGHT: f64 = 0.5;
    /// Seed of the z perturbation when the job names none.
    pub const DEFAULT_PERTURBATION_SEED: u64 = 1123;

    /// Checks every option against its range; [`deploy`] calls it first.
    pub fn validate(&self) -> Result<(), OptionError> {
        check_target_angle(self.target_angle)?;
        count_in("steps", self.steps, 1, Self::MAX_STEPS)?;
        positive("grad_tol", self.grad_tol)?;
        positive("grad_tol_final", self.grad_tol_final)?;
        if !(self.z_perturbation >= 0.0 && self.z_perturbation.is_finite()) {
            return Err(OptionError::new(
                "z_perturbation",
                format!(
                    "expected a finite number ≥ 0, found {}",
                    self.z_perturbation
                ),
            ));
        }
        if let Some(w) = self.pop_weight {
            positive("pop_weight", w)?;
        }
        for &w in &self.settle_through {
            positive("settle_through", w)?;
        }
        count_in(
            "newton_iters_per_step",
            self.newton_iters_per_step,
            1,
            Self::MAX_NEWTON_ITERS,
        )?;
        count_in(
            "newton_iters_final",
            self.newton_iters_final,
            0,
            Self::MAX_NEWTON_ITERS,
        )?;
        if let RigidHandling::Attract {
            weight,
            targets,
            joint_weight,
            ..
        } = &self.rigid
        {
            positive("attraction_weight", *weight)?;
            check_joint_weight(*joint_weight)?;
            if *joint_weight > 0.0 && targets.is_none() {
                return Err(OptionError::new(
                    "joint_weight",
                    "a joint weight needs target joints (the positions to attract the joints to)",
                ));
            }
        }
        Ok(())
    }
}

/// The target mean opening angle must lie in (0, π).
pub fn check_target_angle(v: f64) -> Result<f64, OptionError> {
    if v > 0.0 && v < std::f64::consts::PI {
        Ok(v)
    } else {
        Err(OptionError::new(
            "target_angle",
            format!("expected an angle in (0, π) radians, found {v}"),
        ))
    }
}

/// `ω_J`, the share of the attraction on target joints, lies in [0, 1].
pub fn check_joint_weight(v: f64) -> Result<f64, OptionError> {
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(OptionError::new(
            "joint_weight",
            format!("expected a weight in [0, 1], found {v}"),
        ))
    }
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
    /// Newton iterations of the flat pre-solve (pinned: central joint fixed, gradTol 1e−7;
    /// attracted: with the attraction on). 0 for a stored flat equilibrium.
    pub flat_presolve_iterations: usize,
    /// Elastic energy of the flat state after the pre-solve.
    pub flat_energy: f64,
    /// When the flat pre-solve stopped at its iteration cap short of its tolerance: where. The
    /// deployment then opened from where it stopped (the pre-solve is a starting guess).
    pub presolve_stop: Option<PresolveStop>,
    /// `‖g_free‖₂` at the end.
    pub final_gradient_norm: f64,
    /// The deployed linkage (for later stages: stresses, meshes).
    pub linkage: Linkage,
    /// With [`DeployOptions::stiffness`]: the stiffness of the deployed state.
    pub stiffness: Option<Stiffness>,
    /// Where the deployment's time went.
    pub profile: DeployProfile,
}

/// Where a deployment's time went, by phase (docs/validation.md, "Where the time goes").
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct DeployProfile {
    /// Building the problem: the average-angle change of variables and its Hessian pattern, and
    /// the first closest points of an attraction (the attraction itself is built before).
    pub setup: Duration,
    /// The flat pre-solve (the symbolic analysis of the reduced Hessian included).
    pub presolve: NewtonTimings,
    /// The opening steps, the final solve and a pop's settle solve, summed.
    pub continuation: StepTimings,
}

/// The stiffness of a deployed state (paper Fig. 18c): the smallest generalised eigenvalue `μ`
/// of `H v = μ M v`, `H` the elastic Hessian and `M` the lumped mass metric (MATH.md §2.9) in
/// the linkage's average-angle variables, with the opening angle and the central joint's
/// position and rotation fixed and no attraction (its small weight would otherwise be what
/// holds the rigid motions, and μ would measure it).
#[derive(Clone, Debug, PartialEq)]
pub struct Stiffness {
    pub mu: f64,
    /// The mode's displacement of every centreline vertex, per segment (as
    /// [`DeployResult::centerlines`]), scaled to a largest displacement of 1; its sign is
    /// arbitrary.
    pub mode: Vec<Vec<[f64; 3]>>,
    /// Inverse iterations and the final relative residual of `H v = μ M v`.
    pub iterations: usize,
    pub residual: f64,
    pub converged: bool,
}

impl Stiffness {
    /// Subspace iterations allowed, and the relative residual `‖H v − μ M v‖/(μ ‖M v‖)` that
    /// ends them. Round-off puts a floor of about ε‖H‖/(μ‖M‖) under that residual; measured on
    /// dome02 (μ = 9.0e−6) it stalls at 3.5e−8, where μ has long been stable to 9 digits.
    pub const MAX_ITERATIONS: usize = 300;
    pub const TOLERANCE: f64 = 1e-6;
}

/// A flat pre-solve that ended at its iteration cap, short of its tolerance.
#[derive(Clone, Debug, PartialEq)]
pub struct PresolveStop {
    pub iterations: usize,
    pub free_gradient_norm: f64,
}

impl std::fmt::Display for PresolveStop {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "flat pre-solve stopped at its cap after {} Newton iterations (free-gradient norm {:.3e}); deploying from where it stopped",
            self.iterations, self.free_gradient_norm
        )
    }
}

#[derive(Debug, Error)]
pub enum DeployError {
    #[error("linkage: {0}")]
    Linkage(#[from] LinkageError),
    #[error("solver: {0}")]
    Solve(#[from] SolveError),
    #[error(transparent)]
    InvalidOption(#[from] OptionError),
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
    /// An opening step failed even with its increment bisected down to
    /// [`MIN_STEP_FRACTION`](crate::solve::continuation::MIN_STEP_FRACTION) of a step.
    #[error(
        "deployment failed at step {step} of {steps} at average angle {angle:.6} rad (target {target:.6}): Newton ended with {status:?}, free-gradient norm {residual:.3e}, after bisecting the step down to 1/{subdivision}"
    )]
    OpeningFailed {
        step: usize,
        steps: usize,
        /// The average angle of the last equilibrium reached.
        angle: f64,
        /// The deployment's target angle.
        target: f64,
        status: NewtonStatus,
        residual: f64,
        /// The smallest increment tried was 1/`subdivision` of a step.
        subdivision: u32,
    },
}

#[cfg(test)]
impl DeployOptions {
    /// The reference deployments' settings (docs/design/VALIDATION.md §6) to `target_angle` in
    /// `steps` steps: pinned at the central joint, gradTol 1e−5 per step and final, 500 / 1000
    /// Newton iterations, first-order prediction, no pop, no perturbation.
    pub(crate) fn reference_pinned(target_angle: f64, steps: usize) -> Self {
        DeployOptions {
            target_angle,
            steps,
            rigid: RigidHandling::PinCentralJoint,
            grad_tol: 1e-5,
            grad_tol_final: 1e-5,
            newton_iters_per_step: 500,
            newton_iters_final: 1000,
            prediction: Prediction::FirstOrder,
            pop_weight: None,
            settle_through: Vec::new(),
            z_perturbation: 0.0,
            perturbation_seed: Self::DEFAULT_PERTURBATION_SEED,
            stiffness: false,
        }
    }
}

/// Floor of the persistent Hessian shift `β` in deployment solves (see [`deploy_newton_options`]).
const DEPLOY_SHIFT_FLOOR: f64 = 1e-13;

/// Deploys `linkage` (normally a flat state) to `opts.target_angle`. `observer` sees every
/// continuation record as it is produced.
pub fn deploy(
    linkage: Linkage,
    opts: &DeployOptions,
    observer: &mut dyn FnMut(&StepRecord),
) -> Result<DeployResult, DeployError> {
    opts.validate()?;
    let mut deployment = Deployment::new(linkage, opts)?;
    let start = deployment.flat_presolve()?;
    // A pop deployment opens with the strong attraction (the flat state above was relaxed with
    // the weak one: pulled hard toward a curved surface, a flat state has no equilibrium near it).
    let pop = match (opts.pop_weight, &opts.rigid) {
        (Some(pop), RigidHandling::Attract { weight, .. }) => Some((pop, *weight)),
        _ => None,
    };
    if let Some((pop, weight)) = pop {
        deployment.problem.scale_attraction(pop / weight);
    }
    let mut report = deployment.open(start.stop.is_none(), observer)?;
    if let Some((pop, weight)) = pop {
        let mut current = pop;
        for &next in opts.settle_through.iter().chain([&weight]) {
            deployment.settle(current, next, &mut report, observer)?;
            current = next;
        }
    }
    deployment.into_result(report, start)
}

/// The attraction that removes the rigid motions in attracted mode (built on the flat state,
/// docs/design/MATH.md §6.2), and the solve mode of `opts.rigid`.
fn rigid_handling(
    linkage: &Linkage,
    opts: &DeployOptions,
) -> Result<(Option<Attraction>, SolveMode), DeployError> {
    Ok(match &opts.rigid {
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
                // μ = 1: the feature set does not matter (docs/design/VALIDATION.md §6.1,
                // inferred).
                feature_multiplier: 1.0,
                // l0 = bbox diagonal of the rod vertices of the state the attraction is
                // created on (the flat state, docs/design/MATH.md §6.2).
                l0: linkage.bbox_diagonal(),
                prefactor: sec.young_modulus * sec.area * linkage.total_segment_rest_length(),
            };
            let features = vec![false; nj];
            let a = Attraction::new(mesh.clone(), targets, &features, params).ok_or_else(|| {
                DeployError::Attraction("empty linkage or zero bounding box".into())
            })?;
            (Some(a), SolveMode::Attracted)
        }
    })
}

/// Newton settings of the opening steps and of the final solve (a pop's settle solve too).
fn deploy_newton_options(opts: &DeployOptions) -> (NewtonOptions, NewtonOptions) {
    // At the onset of buckling the reduced Hessian is singular or slightly indefinite while the
    // gradient is already tiny; the solver must keep taking (negative-curvature) steps until the
    // Hessian is positive definite, as the reference does, instead of declaring the problem
    // under-constrained after a few shifted iterations. Fixed variables remove the rigid
    // motions here, so a genuine null space cannot occur; the iteration cap still bounds it.
    let patience = |niter: usize| niter.max(1);
    // Shift floor 1e−13 instead of the reference's 1e−10 (our choice): just past a buckling
    // bifurcation the reduced Hessian has a negative eigenvalue far below 1e−10·s, and with the
    // shift pinned at the floor each Newton step grows the buckling mode by only ~8 %
    // (flower01: 399 iterations in one step). A lower floor lets the shift settle just above
    // that eigenvalue, where the growth per step is large, while the branch taken is the one the
    // state already leans to (the reference's). 1e−13·s is still far above round-off.
    let step_newton = NewtonOptions {
        beta_min: DEPLOY_SHIFT_FLOOR,
        grad_tol: opts.grad_tol,
        niter: opts.newton_iters_per_step,
        under_constrained_patience: patience(opts.newton_iters_per_step),
        ..NewtonOptions::default()
    };
    let final_newton = NewtonOptions {
        beta_min: DEPLOY_SHIFT_FLOOR,
        grad_tol: opts.grad_tol_final,
        niter: opts.newton_iters_final,
        under_constrained_patience: patience(opts.newton_iters_final),
        ..NewtonOptions::default()
    };
    (step_newton, final_newton)
}

/// The flat state a deployment opens from, after its pre-solve.
struct FlatStart {
    iterations: usize,
    stop: Option<PresolveStop>,
    /// Elastic energy after the pre-solve.
    energy: f64,
    average_angle: f64,
}

/// One deployment between its phases: the problem, its solver (the symbolic analysis kept
/// from phase to phase), the variables fixed for the whole run and the Newton settings.
struct Deployment<'a> {
    opts: &'a DeployOptions,
    problem: LinkageProblem,
    solver: NewtonSolver,
    mode: SolveMode,
    fixed: Vec<usize>,
    control: usize,
    step_newton: NewtonOptions,
    final_newton: NewtonOptions,
    profile: DeployProfile,
}

impl<'a> Deployment<'a> {
    /// Sets up the problem: the attraction (in attracted mode), the fixed variables, the
    /// average-angle variable and the Newton settings.
    fn new(linkage: Linkage, opts: &'a DeployOptions) -> Result<Self, DeployError> {
        let (attraction, mode) = rigid_handling(&linkage, opts)?;
        let t_setup = Instant::now();
        let problem = LinkageProblem::new(linkage, &[], attraction)?;
        // The pinned joint is the central joint of the flat state; fixed once for the whole run.
        let fixed = problem.fixed_vars(mode);
        let control = problem.average_angle_system().average_angle_dof();
        let (step_newton, final_newton) = deploy_newton_options(opts);
        let solver = NewtonSolver::new();
        let profile = DeployProfile {
            setup: t_setup.elapsed(),
            ..DeployProfile::default()
        };
        Ok(Deployment {
            opts,
            problem,
            solver,
            mode,
            fixed,
            control,
            step_newton,
            final_newton,
            profile,
        })
    }

    /// The flat state is brought to equilibrium first: pinned mode with the central joint fixed
    /// at gradTol 1e−7 (a stored flat state takes 0 iterations, a new spline layout a few);
    /// attracted mode with the attraction on, as the reference does.
    fn flat_presolve(&mut self) -> Result<FlatStart, DeployError> {
        let problem = &mut self.problem;
        let (presolve_fixed, presolve_newton) = if self.mode == SolveMode::Attracted {
            (self.fixed.clone(), self.step_newton.clone())
        } else {
            (problem.fixed_vars(SolveMode::Flat), flat_newton_options())
        };
        let presolve = self
            .solver
            .solve(problem, &presolve_fixed, &presolve_newton)?;
        self.profile.presolve = presolve.timings;
        // The pre-solve only brings the flat state near equilibrium before it opens: when it
        // stops at its cap (the authors' driver goes on the same way), the opening steps start
        // from its last iterate, and only a failing opening step or final solve fails the
        // deployment. Any other stop (a failed line search, a non-finite state, a hopeless
        // indefiniteness) says the state is no starting point.
        let stop = match presolve.status {
            _ if presolve.converged() => None,
            // A flat linkage with a zero-energy mechanism (straight beams in a compatible
            // scissor grid) has a singular flat Hessian: its gradient is below the tolerance,
            // so it rests, and the opening steps (the mean angle held) pin the mechanism.
            NewtonStatus::UnderConstrained if self.mode != SolveMode::Attracted => None,
            NewtonStatus::IterationLimit => {
                let stop = PresolveStop {
                    iterations: presolve.iterations,
                    free_gradient_norm: presolve.free_gradient_norm,
                };
                tracing::warn!("{stop}");
                Some(stop)
            }
            status => {
                return Err(DeployError::StepFailed {
                    step: 0,
                    steps: self.opts.steps,
                    status,
                    residual: presolve.free_gradient_norm,
                })
            }
        };
        Ok(FlatStart {
            iterations: presolve.iterations,
            stop,
            energy: problem.linkage().energy_breakdown().total(),
            average_angle: problem.vars()[self.control],
        })
    }

    /// The continuation to the target angle: the opening steps and the final solve.
    fn open(
        &mut self,
        start_is_equilibrium: bool,
        observer: &mut dyn FnMut(&StepRecord),
    ) -> Result<ContinuationReport, DeployError> {
        let opts = self.opts;
        // The joints' z coordinates (those not fixed) take the perturbation.
        let perturbation = (opts.z_perturbation > 0.0).then(|| {
            let vars = self
                .problem
                .linkage()
                .layout()
                .joint_offset
                .iter()
                .map(|&o| o + 2)
                .filter(|i| !self.fixed.contains(i))
                .collect();
            Perturbation {
                vars,
                amplitude: opts.z_perturbation,
                seed: opts.perturbation_seed,
            }
        });
        let cont = ContinuationOptions {
            steps: opts.steps,
            step_newton: self.step_newton.clone(),
            final_newton: self.final_newton.clone(),
            prediction: opts.prediction,
            start_is_equilibrium,
            perturbation,
        };
        let report = continue_to(
            &mut self.problem,
            &mut self.solver,
            self.control,
            opts.target_angle,
            &self.fixed,
            &cont,
            observer,
        )?;
        if let Some(f) = &report.failure {
            if f.step > opts.steps || f.smallest_fraction >= 1.0 {
                // The final solve at the target angle (or a step of no length): nothing was
                // bisected.
                return Err(DeployError::StepFailed {
                    step: f.step,
                    steps: opts.steps,
                    status: f.status,
                    residual: f.residual,
                });
            }
            return Err(DeployError::OpeningFailed {
                step: f.step,
                steps: opts.steps,
                angle: f.control_reached,
                target: opts.target_angle,
                status: f.status,
                residual: f.residual,
                subdivision: (1.0 / f.smallest_fraction).round() as u32,
            });
        }
        Ok(report)
    }

    /// After a pop: the popped state (attraction weight `from`) settles at the target angle
    /// with the weight `weight`; the settle solve becomes one more record of `report`.
    fn settle(
        &mut self,
        from: f64,
        weight: f64,
        report: &mut ContinuationReport,
        observer: &mut dyn FnMut(&StepRecord),
    ) -> Result<(), DeployError> {
        let problem = &mut self.problem;
        let started = Instant::now();
        problem.scale_attraction(weight / from);
        let settle = self
            .solver
            .solve(problem, &self.fixed, &self.final_newton)?;
        if !settle.converged() {
            return Err(DeployError::StepFailed {
                step: self.opts.steps + 2,
                steps: self.opts.steps,
                status: settle.status,
                residual: settle.free_gradient_norm,
            });
        }
        let last = report.steps.last().cloned();
        report.total_iterations += settle.iterations;
        report.wall_time_s += started.elapsed().as_secs_f64();
        if let Some(last) = last {
            let mut g = vec![0.0; problem.num_vars()];
            problem.gradient(&mut g);
            report.steps.push(StepRecord {
                step: last.step + 1,
                torque: g[self.control],
                energy: settle.energy,
                iterations: settle.iterations,
                free_gradient_norm: settle.free_gradient_norm,
                status: settle.status,
                predicted: false,
                factorisations: settle.factorisations,
                substeps: 1,
                wall_time_s: started.elapsed().as_secs_f64(),
                timings: StepTimings {
                    newton: settle.timings,
                    ..StepTimings::default()
                },
                ..last
            });
            if let Some(settled) = report.steps.last() {
                observer(settled);
            }
        }
        Ok(())
    }

    /// The lowest mode of `H v = μ M v` of the deployed state without attraction and with the
    /// central joint pinned (see [`Stiffness`]), its direction in joint-angle variables.
    fn stiffness_mode(&mut self) -> Result<(Eigenpair, Vec<f64>), DeployError> {
        let problem = &mut self.problem;
        problem.scale_attraction(0.0);
        let fixed = problem.fixed_vars(SolveMode::Pinned);
        let pair = self.solver.smallest_generalised_eigenpair(
            problem,
            &fixed,
            &self.final_newton,
            Stiffness::MAX_ITERATIONS,
            Stiffness::TOLERANCE,
        )?;
        let mut direction = vec![0.0; pair.vector.len()];
        problem.to_joint_angle_direction(&pair.vector, &mut direction);
        Ok((pair, direction))
    }

    /// The deployed state, with its stiffness if asked for, and the path that led there.
    fn into_result(
        mut self,
        report: ContinuationReport,
        start: FlatStart,
    ) -> Result<DeployResult, DeployError> {
        let mut profile = self.profile;
        for s in &report.steps {
            profile.continuation.accumulate(&s.timings);
        }
        let final_gradient_norm = report
            .steps
            .last()
            .map_or(f64::NAN, |s| s.free_gradient_norm);
        let average_angle = self.problem.vars()[self.control];
        let total = self.problem.energy();
        let stiffness = if self.opts.stiffness {
            Some(self.stiffness_mode()?)
        } else {
            None
        };
        let linkage = self.problem.into_linkage();
        let stiffness = match stiffness {
            Some((pair, direction)) => Some(Stiffness {
                mu: pair.value,
                mode: mode_displacements(&linkage, &direction)?,
                iterations: pair.iterations,
                residual: pair.residual,
                converged: pair.converged,
            }),
            None => None,
        };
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
            centerlines: linkage.centerline_polylines(),
            steps: report.steps,
            initial_average_angle: start.average_angle,
            flat_presolve_iterations: start.iterations,
            flat_energy: start.energy,
            presolve_stop: start.stop,
            final_gradient_norm,
            linkage,
            stiffness,
            profile,
        })
    }
}

/// The centreline displacements of a variable direction (joint-angle variables) at `linkage`:
/// a central difference with a step of 1e−6 in the largest variable, exact to round-off for the
/// linear part, scaled so that the largest vertex displacement is 1.
fn mode_displacements(
    linkage: &Linkage,
    direction: &[f64],
) -> Result<Vec<Vec<[f64; 3]>>, LinkageError> {
    assert_eq!(
        direction.len(),
        linkage.dofs().len(),
        "a mode has one entry per variable"
    );
    let largest = direction.iter().fold(0.0_f64, |m, d| m.max(d.abs()));
    if largest == 0.0 {
        return Ok(linkage
            .segments()
            .iter()
            .map(|s| vec![[0.0; 3]; s.rod.positions().len()])
            .collect());
    }
    let h = 1e-6 / largest;
    let moved = |sign: f64| -> Result<Linkage, LinkageError> {
        let mut l = linkage.clone();
        let x: Vec<f64> = linkage
            .dofs()
            .iter()
            .zip(direction)
            .map(|(x, d)| x + sign * h * d)
            .collect();
        l.set_dofs(&x)?;
        Ok(l)
    };
    let (plus, minus) = (moved(1.0)?, moved(-1.0)?);
    let mut mode: Vec<Vec<[f64; 3]>> = plus
        .segments()
        .iter()
        .zip(minus.segments())
        .map(|(p, m)| {
            p.rod
                .positions()
                .iter()
                .zip(m.rod.positions())
                .map(|(a, b)| {
                    let d = (a - b) / (2.0 * h);
                    [d.x, d.y, d.z]
                })
                .collect()
        })
        .collect();
    let longest = mode
        .iter()
        .flatten()
        .map(|d| (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt())
        .fold(0.0_f64, f64::max);
    if longest > 0.0 {
        for d in mode.iter_mut().flatten() {
            for c in d.iter_mut() {
                *c /= longest;
            }
        }
    }
    Ok(mode)
}

/// Newton settings of a flat equilibrium (pinned central joint): gradTol 1e−7, ≤ 500
/// iterations (the reference's C-shell flat re-solve, docs/design/MATH.md §7.8).
fn flat_newton_options() -> NewtonOptions {
    NewtonOptions {
        grad_tol: 1e-7,
        niter: 500,
        ..NewtonOptions::default()
    }
}

/// The flat equilibrium of `linkage` (central joint pinned, gradTol 1e−7, ≤ 500 Newton
/// iterations, no attraction): the state a cut and assembled C-shell rests in before it is
/// opened. Returns the relaxed linkage and the Newton iterations (0 for a stored equilibrium).
/// A flat state with a zero-energy mechanism counts as relaxed once its gradient is below the
/// tolerance.
pub fn flat_equilibrium(linkage: Linkage) -> Result<(Linkage, usize), DeployError> {
    let mut problem = LinkageProblem::new(linkage, &[], None)?;
    let fixed = problem.fixed_vars(SolveMode::Flat);
    let report = NewtonSolver::new().solve(&mut problem, &fixed, &flat_newton_options())?;
    // A linkage with a zero-energy mechanism in its flat state (e.g. a grid of straight rods,
    // whose deployment costs no energy) ends "under-constrained": its gradient is below the
    // tolerance, but the Hessian is singular. That is still its resting state.
    if !(report.converged() || report.status == NewtonStatus::UnderConstrained) {
        return Err(DeployError::StepFailed {
            step: 0,
            steps: 0,
            status: report.status,
            residual: report.free_gradient_norm,
        });
    }
    Ok((problem.into_linkage(), report.iterations))
}

/// Clean mode (docs/design/MATH.md §1.14): the linkage as assembled becomes its own rest state.
/// Every rod's rest lengths, curvatures and twists become those of its current configuration, so
/// that configuration is an equilibrium without energy or stress, and the beams to cut are
/// exactly the shapes they have in it. Built from a spline design, the assembled linkage is
/// exactly planar (each rod on its layer, the second director the plane normal), so nothing
/// is left over; an imported state that is not quite planar keeps a residue where the two
/// corner curvatures of a vertex differ (a rest curvature per vertex cannot match both).
/// Reference mode instead keeps the design's rest quantities, whose flat state carries
/// stresses ~1e-3 of the deployed ones (docs/design/MATH.md §1.14 item 2). Returns the Newton
/// iterations of the flat solve that confirms the equilibrium.
pub fn stress_free_flat(mut linkage: Linkage) -> Result<(Linkage, usize), DeployError> {
    linkage.adopt_current_as_rest();
    flat_equilibrium(linkage)
}

/// Builds the linkage of a spline-based flat design (docs/design/MATH.md §4.7) with a homogeneous
/// material; the rods' deformed state is the rest layout, to be brought to equilibrium by the
/// flat pre-solve of [`deploy`].
pub fn linkage_from_design(flat: &FlatDesign, material: &Material) -> Result<Linkage, DeployError> {
    let design = flat.design.as_ref().ok_or_else(|| {
        DeployError::Linkage(LinkageError::Invalid(
            "the layout carries no spline design".into(),
        ))
    })?;
    let mut rod_is_b = vec![false; flat.num_rods];
    for (seg, info) in flat.segments.iter().zip(design.network.segments()) {
        rod_is_b[seg.rod] = design.network.curves[info.curve].family == Family::B;
    }
    let rod_material = RodMaterial {
        stretch: material.stretching_stiffness,
        bend: material.bending_stiffness,
        twist: material.twisting_stiffness,
    };
    let section = SectionData {
        area: material.area,
        inertia: material.moment_of_inertia,
        young_modulus: material.young_modulus,
        height: material.cross_section_height,
    };
    Ok(linkage_from_flat_design(flat, &rod_is_b, rod_material, section)?.0)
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

    /// (max, RMS) joint deviation after Kabsch, relative to the stored joints' bbox diagonal,
    /// and the relative elastic-energy difference, of `result` against a stored deployed state.
    fn compare_with_stored(
        result: &DeployResult,
        stored: &crate::import::linkage::ReferenceLinkage,
    ) -> (f64, f64, f64) {
        let ours: Vec<Vector3<f64>> = result
            .joint_positions
            .iter()
            .map(|p| Vector3::new(p[0], p[1], p[2]))
            .collect();
        let theirs: Vec<Vector3<f64>> = stored
            .joints
            .iter()
            .map(|j| Vector3::new(j.pos[0], j.pos[1], j.pos[2]))
            .collect();
        let diag = crate::geom::mesh::bbox_diagonal(&theirs);
        let (max, rms) = aligned_deviation(&ours, &theirs).unwrap();
        let e_ref = stored.derived.as_ref().unwrap().elastic_energy.total;
        let e_rel = (result.elastic_energy.total() - e_ref).abs() / e_ref;
        (max / diag, rms / diag, e_rel)
    }

    use crate::testing::test_data as data;

    /// Deploys `model`'s stored flat state to its stored deployed mean angle with the issue's
    /// reference settings (30 steps, pinned, gradTol 1e−5) and returns the result with its
    /// comparison against the stored deployed state (see [`compare_with_stored`]).
    fn deploy_reference_pinned(model: &str) -> (DeployResult, (f64, f64, f64)) {
        let flat = read_reference_linkage(&data(&format!("{model}/flat_initial.json.gz"))).unwrap();
        let deployed =
            read_reference_linkage(&data(&format!("{model}/deployed_initial.json.gz"))).unwrap();
        let target = deployed
            .derived
            .as_ref()
            .unwrap()
            .average_actuated_joint_angle;
        let linkage = flat.to_linkage().unwrap();
        let opts = DeployOptions::reference_pinned(target, 30);
        let mut records = 0;
        let result = deploy(linkage, &opts, &mut |r| {
            records += 1;
            println!(
                "{model} step {:2}: {:3} its, {:2} factorisations, {:.1} ms ({:.1} ms in Newton)",
                r.step,
                r.iterations,
                r.factorisations,
                r.wall_time_s * 1e3,
                r.timings.newton.total.as_secs_f64() * 1e3
            );
        })
        .unwrap();
        assert_eq!(records, 31);
        assert!((result.average_angle - target).abs() < 1e-12);
        let cmp = compare_with_stored(&result, &deployed);
        println!(
            "{model} pinned: {} Newton iterations, {:.3} s, joints max {:.5}% rms {:.5}% of bbox, energy {:.10} (rel. diff {:.2e})",
            result.newton_iterations,
            result.wall_time_s,
            100.0 * cmp.0,
            100.0 * cmp.1,
            result.elastic_energy.total(),
            cmp.2
        );
        (result, cmp)
    }

    /// `z_perturbation` moves the joints' z before every step's solve: the path changes (per-step
    /// Newton work and the states it passes through), the same seed repeats it bit for bit, and
    /// another seed gives another.
    #[test]
    fn a_seeded_z_perturbation_changes_the_path_and_its_seed_repeats_it() {
        let flat = read_reference_linkage(&data("dome02/flat_initial.json.gz")).unwrap();
        let deployed = read_reference_linkage(&data("dome02/deployed_initial.json.gz")).unwrap();
        let target = deployed
            .derived
            .as_ref()
            .unwrap()
            .average_actuated_joint_angle;
        let run = |amplitude: f64, seed: u64| {
            let linkage = flat.to_linkage().unwrap();
            let opts = DeployOptions {
                z_perturbation: amplitude,
                perturbation_seed: seed,
                ..DeployOptions::reference_pinned(target, 6)
            };
            let mut records = Vec::new();
            let result = deploy(linkage, &opts, &mut |r| records.push(r.energy.to_bits())).unwrap();
            (records, result.joint_positions)
        };
        let plain = run(0.0, 1);
        let a = run(0.05, 1);
        let again = run(0.05, 1);
        let other = run(0.05, 2);
        assert_eq!(a, again, "the same seed repeats the path bit for bit");
        assert_ne!(a.0, plain.0, "the perturbation changes the path");
        assert_ne!(a.0, other.0, "another seed gives another path");
        let negative = DeployOptions {
            z_perturbation: -1.0,
            ..DeployOptions::reference_pinned(1.0, 1)
        };
        assert_eq!(negative.validate().unwrap_err().option, "z_perturbation");
    }

    /// docs/design/VALIDATION.md §6 / issue 4: dome02's flat state deployed to the stored mean
    /// angle is within 0.3 % (joints, of the bbox diagonal, after Kabsch) and 0.5 % (elastic
    /// energy) of the stored deployed state. Measured: 0.0021 % and 1.5e−7.
    #[test]
    fn dome02_pinned_deployment_matches_the_reference() {
        let (_, (max, _, e_rel)) = deploy_reference_pinned("dome02");
        assert!(max < 0.003, "max deviation {max}");
        assert!(e_rel < 0.005, "energy {e_rel}");
    }

    /// The same for shell02 (buckles out of plane between steps 7 and 9). Measured: 0.083 %
    /// and 2.7e−6.
    #[test]
    fn shell02_pinned_deployment_matches_the_reference() {
        let (_, (max, _, e_rel)) = deploy_reference_pinned("shell02");
        assert!(max < 0.003, "max deviation {max}");
        assert!(e_rel < 0.005, "energy {e_rel}");
    }

    /// docs/design/VALIDATION.md §7 (L4): dome02 from its spline design variables → linkage → flat
    /// equilibrium (stored flat energy 4.663e−7 to 1e−3) → pinned deployment to alphaTar, against
    /// the stored deployed state (§6.3 thresholds: joints ≤ 0.05 %, energy ≤ 1e−4).
    #[test]
    fn dome02_from_design_variables_deploys_like_the_reference() {
        use crate::design::spline_map::SplineMapOptions;
        use crate::stages::layout::{flat_design_from_planar, LayoutOptions};
        let file =
            crate::import::cshell::read_cshell_design(&data("dome02/cshell_initial.json.gz"))
                .unwrap();
        let flat = flat_design_from_planar(
            file.design.clone(),
            &LayoutOptions {
                spline: SplineMapOptions {
                    subdivision: file.subdivision,
                    mult: file.mult,
                },
                check_intersections: true,
            },
        )
        .unwrap();
        let material = crate::testing::dome02_material();
        let linkage = linkage_from_design(&flat, &material).unwrap();
        let opts = DeployOptions::reference_pinned(file.alpha_target, 30);
        let result = deploy(linkage, &opts, &mut |_| {}).unwrap();
        // Our FEM GJ differs from the stored one by 7.7e−6 (docs/design/VALIDATION.md §2), which
        // moves the flat energy by a similar relative amount.
        let flat_rel = (result.flat_energy - 4.6632789854500293e-07).abs() / 4.6632789854500293e-07;
        let deployed = read_reference_linkage(&data("dome02/deployed_initial.json.gz")).unwrap();
        let (max, _, e_rel) = compare_with_stored(&result, &deployed);
        println!(
            "dome02 from q: flat presolve {} its, flat energy {:e} (rel {:.1e}); deployed joints max {:.4}%, energy rel {:.1e}",
            result.flat_presolve_iterations, result.flat_energy, flat_rel, 100.0 * max, e_rel
        );
        assert!(flat_rel < 1e-3, "flat energy {}", result.flat_energy);
        assert!(max < 0.0005, "joints {max}");
        assert!(e_rel < 1e-4, "energy {e_rel}");
    }
}
