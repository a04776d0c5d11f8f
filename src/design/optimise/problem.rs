//! The design optimisation problem (docs/design/MATH.md §8): variables `[r ; ᾱ_t]` with
//! `q = S·r + b`, objective `J` of the reference form (§8.2) and the flat soft-minimum angle
//! constraint (§8.5) with their adjoint gradients (§8.6, term by term in `objective`),
//! chained through `p(q)` and `S` (§8.7), and equilibrium tracking (§8.8). It implements
//! [`OptProblem`], so any outer method of `solve::optimise` drives it.

use std::sync::{Arc, Mutex};

use thiserror::Error;

pub use super::objective::ObjectiveTerms;
use super::objective::{self, LaplacianTerm};
use super::quads::QuadAreaConstraint;
use super::settings::{DesignSettings, TargetTerm};
use super::tracking::{SolveInfo, TrackedEquilibrium};
use crate::design::reduce::{ReduceError, SymmetryReducer};
use crate::design::regularise::{ControlPointLaplacian, RegulariserError, RestCurvatureSmoothing};
use crate::design::spline_map::{SplineMap, SplineMapError, SplineMapOptions};
use crate::geom::network::PlanarDesign;
use crate::linkage::attraction::{Attraction, AttractionParams};
use crate::linkage::construct::RestLengthMap;
use crate::linkage::model::{Linkage, LinkageError, LinkageSnapshot};
use crate::linkage::problem::{LinkageProblem, SolveMode};
use crate::solve::optimise::{EvalFailure, OptProblem};
use crate::solve::{NewtonOptions, Problem, SolveError};

/// Why the design problem could not be set up.
#[derive(Debug, Error)]
pub enum DesignError {
    #[error(transparent)]
    Settings(#[from] crate::solve::options::OptionError),
    #[error("spline map: {0}")]
    Spline(#[from] SplineMapError),
    #[error("symmetry: {0}")]
    Symmetry(#[from] ReduceError),
    #[error("regulariser: {0}")]
    Regulariser(#[from] RegulariserError),
    #[error("linkage: {0}")]
    Linkage(#[from] LinkageError),
    #[error("solver: {0}")]
    Solve(#[from] SolveError),
    #[error("{0}")]
    Invalid(String),
    #[error(
        "the {state} equilibrium of the initial design could not be re-solved for the optimiser ({detail})"
    )]
    Setup { state: &'static str, detail: String },
}

/// Wall time spent in each phase of the evaluations so far (seconds).
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PhaseTimes {
    /// `p(q)` and its Jacobian.
    pub spline_map: f64,
    /// Deployed re-solve (restore, prediction, Newton, factorisation for the adjoint).
    pub deployed_solve: f64,
    /// Target term, sensitivity and adjoint back-solves, rest gradient and mixed product.
    pub deployed_adjoint: f64,
    /// Flat re-solve and its constraint adjoint.
    pub flat: f64,
    /// Regularisers and the chain rule to q and r.
    pub regularisers: f64,
}

/// Normalisations fixed when the optimiser is set up (MATH.md §8.2).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Normalisation {
    /// `E0 = E_total(x_3D)` of the initial design.
    pub e0: f64,
    /// `l0` = bounding-box diagonal of the deployed rod vertices.
    pub l0: f64,
    /// `rk0` = mean |κ̄1| (1 if below 1e−10).
    pub rk0: f64,
    /// `rl0` = Σ L_s of the initial design (our simplification of the reference's total edge
    /// length with shared joint edges counted once; it only scales `w_rl`).
    pub rl0: f64,
}

/// The last evaluation, kept so that the accept hook's re-evaluation at the same point only
/// recomputes `R_ip` with its refreshed anchors.
struct Evaluation {
    x: Vec<f64>,
    q: Vec<f64>,
    /// `J` without the `R_ip` term and its `q`-gradient.
    value: f64,
    grad_q: Vec<f64>,
    grad_angle: f64,
    /// `α_min − ε` and its `q`-gradient.
    constraint: Option<(f64, Vec<f64>)>,
    terms: ObjectiveTerms,
}

/// A resumable snapshot of the problem (see [`DesignProblem::checkpoint`]).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DesignCheckpoint {
    pub x: Vec<f64>,
    pub accepted_count: usize,
    pub deployed: LinkageSnapshot,
    pub flat: Option<LinkageSnapshot>,
    pub history: Vec<AcceptedIterate>,
    pub accepted_terms: ObjectiveTerms,
    /// Newton iterations of all re-solves up to the checkpoint.
    #[serde(default)]
    pub newton_iterations: usize,
}

/// One accepted iterate as the optimisation's observers see it.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct AcceptedIterate {
    /// Number of accepted iterates before this one (0 = the set-up point).
    pub index: usize,
    pub terms: ObjectiveTerms,
    /// The accept metric (see [`DesignProblem::set_accept_metric`]) of the deployed state.
    pub metric: Option<f64>,
}

/// A quantity of the accepted deployed state the caller wants per iterate (e.g. the largest
/// distance to the target surface, which needs every centreline vertex).
pub type AcceptMetric = Box<dyn FnMut(&Linkage) -> f64 + Send>;

/// Whether a trial design is admissible before any equilibrium is solved for it (e.g. its
/// flat layout does not intersect itself, so it can be cut); an inadmissible design is a failed
/// evaluation ([`EvalFailure::OutOfDomain`]) that the optimiser steps back from.
pub type DomainCheck = Box<dyn FnMut(&PlanarDesign) -> bool + Send>;

/// The design optimisation problem.
pub struct DesignProblem {
    structure: DesignStructure,
    /// The accepted iterate (what a checkpoint saves besides the tracked equilibria).
    accepted: AcceptedDesign,
    /// The deployed and (with a constraint or γ > 0) flat equilibria, tracked from accepted
    /// iterate to accepted iterate; each holds its own state and workspace.
    deployed: TrackedEquilibrium,
    flat: Option<TrackedEquilibrium>,
    workspace: DesignWorkspace,
}

/// What is built once for a run: the settings, the symmetry reducer, the rest-length map, the
/// regularisers, the target term, the control variable, the normalisations, the design as
/// projected onto its symmetry, and the start.
struct DesignStructure {
    settings: DesignSettings,
    reducer: SymmetryReducer,
    map: RestLengthMap,
    laplacian: ControlPointLaplacian,
    smoothing: RestCurvatureSmoothing,
    target: Attraction,
    control: usize,
    /// ᾱ_t when it is not a design variable.
    fixed_angle: f64,
    norm: Normalisation,
    design: PlanarDesign,
    start: Vec<f64>,
    /// The flat-quad non-inversion rows (`settings.min_area`), after the angle constraint.
    quads: Option<QuadAreaConstraint>,
}

/// The accepted iterate: its variables, how many were accepted, its terms and the `R_ip`
/// anchors (its control points). A plain clone saves it.
#[derive(Clone, Debug)]
struct AcceptedDesign {
    x: Vec<f64>,
    count: usize,
    terms: ObjectiveTerms,
    anchors: Vec<[f64; 2]>,
}

/// The run's scratch and records: the spline map (with its evaluation caches), the last
/// evaluation, phase times, the history of accepted iterates and its metric, and the Newton
/// iterations of the run a checkpoint came from.
struct DesignWorkspace {
    spline: SplineMap,
    last: Option<Evaluation>,
    times: PhaseTimes,
    history: Arc<Mutex<Vec<AcceptedIterate>>>,
    accept_metric: Option<AcceptMetric>,
    domain_check: Option<DomainCheck>,
    newton_before_resume: usize,
}

fn newton(grad_tol: f64, niter: usize) -> NewtonOptions {
    NewtonOptions {
        grad_tol,
        niter,
        // A re-solve starts next to an equilibrium, so a singular reduced Hessian is a genuine
        // mechanism only if it persists; the cap bounds it.
        under_constrained_patience: niter,
        ..NewtonOptions::default()
    }
}

/// Checks the settings, the target and the two linkages against the design, and builds the
/// design's spline map.
fn checked_spline_map(
    design: &PlanarDesign,
    spline_options: SplineMapOptions,
    [flat, deployed]: [&Linkage; 2],
    settings: &DesignSettings,
    target: &TargetTerm,
) -> Result<SplineMap, DesignError> {
    let nj = design.network.num_joints;
    settings.validate()?;
    target.validate(nj)?;
    if deployed.joints().len() != nj || flat.joints().len() != nj {
        return Err(DesignError::Invalid(format!(
            "the linkages have {} and {} joints, the design {nj}",
            flat.joints().len(),
            deployed.joints().len()
        )));
    }
    let spline = SplineMap::for_design(design, spline_options)?;
    if spline.num_params() != deployed.num_rest_params() {
        return Err(DesignError::Invalid(format!(
            "the design has {} rest parameters, the linkage {} (was it built from this design?)",
            spline.num_params(),
            deployed.num_rest_params()
        )));
    }
    Ok(spline)
}

/// The optimiser's weak attraction of the deployed state to the target (MATH.md §6.2): surface
/// and joint terms, no feature joints, l0 = the deployed bounding-box diagonal.
fn optimiser_attraction(
    deployed: &Linkage,
    target: &TargetTerm,
    settings: &DesignSettings,
) -> Result<Attraction, DesignError> {
    let sec = *deployed.section();
    Attraction::new(
        target.mesh.clone(),
        target.joints.clone(),
        &vec![false; deployed.joints().len()],
        AttractionParams {
            weight: settings.attraction_weight,
            joint_weight: settings.attraction_joint_weight,
            feature_multiplier: 1.0,
            l0: deployed.bbox_diagonal(),
            prefactor: sec.young_modulus * sec.area * deployed.total_segment_rest_length(),
        },
    )
    .ok_or_else(|| DesignError::Invalid("empty linkage or zero bounding box".into()))
}

/// The target term `T` of J (MATH.md §8.2): the attraction form with weight `w_T`, the target
/// joint weight `ω_J`, the feature multiplier `μ`, length scale `l0` and prefactor 1.
fn target_attraction(
    target: &TargetTerm,
    settings: &DesignSettings,
    l0: f64,
) -> Result<Attraction, DesignError> {
    Attraction::new(
        target.mesh.clone(),
        target.joints.clone(),
        &target.features,
        AttractionParams {
            weight: settings.weights.target,
            joint_weight: settings.target_joint_weight,
            feature_multiplier: settings.feature_multiplier,
            l0,
            prefactor: 1.0,
        },
    )
    .ok_or_else(|| DesignError::Invalid("target term: empty linkage".into()))
}

/// A set-up solve of one of the initial design's equilibria (moving the given state to the
/// optimiser's attraction and rest state); a solve that does not converge refuses the set-up.
fn setup_solve(
    mut problem: LinkageProblem,
    fixed: &[usize],
    options: &NewtonOptions,
    state: &'static str,
) -> Result<LinkageProblem, DesignError> {
    let report = crate::solve::NewtonSolver::new()
        .solve(&mut problem, fixed, options)
        .map_err(|e| DesignError::Setup {
            state,
            detail: e.to_string(),
        })?;
    if !report.converged() {
        return Err(DesignError::Setup {
            state,
            detail: format!(
                "Newton ended with {:?} after {} iterations, free-gradient norm {:.3e}",
                report.status, report.iterations, report.free_gradient_norm
            ),
        });
    }
    problem.begin_iteration();
    Ok(problem)
}

impl Normalisation {
    /// The normalisations of the start (MATH.md §8.2): `E0` and `l0` as given, `rk0` the mean
    /// absolute rest curvature of `p0` (1 for a straight design), `rl0` its total rest length.
    fn of_start(e0: f64, l0: f64, p0: &[f64], num_kappa: usize) -> Self {
        let mean_kappa =
            p0[..num_kappa].iter().map(|k| k.abs()).sum::<f64>() / num_kappa.max(1) as f64;
        Normalisation {
            e0,
            l0,
            rk0: if mean_kappa < 1e-10 { 1.0 } else { mean_kappa },
            rl0: p0[num_kappa..].iter().sum(),
        }
    }
}

impl DesignProblem {
    /// Sets up the optimisation of `design` (evaluated with `spline_options`) from its flat
    /// equilibrium `flat` and its deployed state `deployed` at the mean angle `target_angle`,
    /// both linkages built from the design (segment order = the network's, rest state `p(q)`).
    ///
    /// The design is first projected onto the symmetry (`q₀ = S·r₀ + b`); both states are then
    /// re-solved with its rest state `p(q₀)` and, for the deployed one, the optimiser's own weak
    /// attraction (l0 = the deployed bounding-box diagonal, MATH.md §6.2), which fixes `E0`.
    pub fn new(
        design: &PlanarDesign,
        spline_options: SplineMapOptions,
        flat: Linkage,
        deployed: Linkage,
        target_angle: f64,
        settings: DesignSettings,
        target: &TargetTerm,
    ) -> Result<Self, DesignError> {
        let settings_min_area = settings.min_area;
        if settings_min_area.is_some() {
            tracing::debug!(
                quads = super::quads::joint_grid_quads(&design.network).len(),
                "flat-quad non-inversion rows"
            );
        }
        let mut spline = checked_spline_map(
            design,
            spline_options,
            [&flat, &deployed],
            &settings,
            target,
        )?;
        let reducer = SymmetryReducer::new(design, &settings.symmetry)?;
        let r0 = reducer.reduce(&design.q)?;
        let q0 = reducer.expand(&r0)?;
        // A symmetric design keeps its rigid copies of curves for the whole run (q = S·r + b):
        // the spline map evaluates one curve per orbit.
        let copies = spline.detect_rigid_copies(&q0);
        tracing::debug!(
            copies,
            curves = design.network.curves.len(),
            "rigid curve copies"
        );
        let p0 = spline.p(&q0)?;
        let map = flat.rest_length_map().ok_or_else(|| {
            DesignError::Invalid("the flat linkage has no rest-length map".into())
        })?;

        let attraction = optimiser_attraction(&deployed, target, &settings)?;
        let l0 = deployed.bbox_diagonal();

        // The start must lie inside the angle bounds, and E0 belongs to the start.
        let target_angle = if settings.optimise_angle {
            target_angle.clamp(settings.angle_bounds[0], settings.angle_bounds[1])
        } else {
            target_angle
        };
        let mut deployed_problem = LinkageProblem::new(deployed, &[], Some(attraction))?;
        let control = deployed_problem.average_angle_system().average_angle_dof();
        let fixed = deployed_problem.fixed_vars(SolveMode::Attracted);
        deployed_problem.set_rest_params(&map, &p0)?;
        let mut x = deployed_problem.vars().to_vec();
        x[control] = target_angle;
        deployed_problem.set_vars(&x);
        let setup = |problem, fixed: &[usize], grad_tol, state| {
            setup_solve(
                problem,
                fixed,
                &newton(grad_tol, settings.setup_newton_iterations),
                state,
            )
        };
        let mut deployed_problem = setup(deployed_problem, &fixed, settings.grad_tol, "deployed")?;
        let e0 = deployed_problem.energy();
        if !(e0.is_finite() && e0 > 0.0) {
            return Err(DesignError::Invalid(format!(
                "the deployed energy of the initial design is {e0}; the objective is normalised by it"
            )));
        }
        let flat = if settings.needs_flat_state() {
            let mut problem = LinkageProblem::new(flat, &[], None)?;
            problem.set_rest_params(&map, &p0)?;
            let fixed = problem.fixed_vars(SolveMode::Flat);
            let problem = setup(problem, &fixed, settings.flat_grad_tol, "flat")?;
            Some(TrackedEquilibrium::new(
                problem,
                fixed,
                None,
                newton(settings.flat_grad_tol, settings.newton_iterations),
                settings.prediction,
            ))
        } else {
            None
        };
        let deployed = TrackedEquilibrium::new(
            deployed_problem,
            fixed,
            Some(control),
            newton(settings.grad_tol, settings.newton_iterations),
            settings.prediction,
        );

        let s = spline_options.subdivision;
        let num_kappa = spline.num_segments() * (s - 1);
        let norm = Normalisation::of_start(e0, l0, &p0, num_kappa);
        let target = target_attraction(target, &settings, l0)?;
        let laplacian = ControlPointLaplacian::new(&design.network);
        let anchors = laplacian.control_points(&q0)?;
        let smoothing = RestCurvatureSmoothing::new(&design.network, s);
        let mut start = r0;
        if settings.optimise_angle {
            start.push(target_angle);
        }
        let mut design = design.clone();
        design.q = q0;
        Ok(DesignProblem {
            accepted: AcceptedDesign {
                x: start.clone(),
                count: 0,
                terms: ObjectiveTerms::default(),
                anchors,
            },
            structure: DesignStructure {
                settings,
                reducer,
                map,
                laplacian,
                smoothing,
                target,
                control,
                fixed_angle: target_angle,
                norm,
                quads: settings_min_area.and_then(|f| QuadAreaConstraint::new(&design, f)),
                design,
                start,
            },
            deployed,
            flat,
            workspace: DesignWorkspace {
                spline,
                last: None,
                times: PhaseTimes::default(),
                history: Arc::new(Mutex::new(Vec::new())),
                accept_metric: None,
                domain_check: None,
                newton_before_resume: 0,
            },
        })
    }

    /// Sets the metric evaluated on the deployed state of every accepted iterate.
    pub fn set_accept_metric(&mut self, metric: AcceptMetric) {
        self.workspace.accept_metric = Some(metric);
    }

    /// Sets the admissibility test of trial designs (see [`DomainCheck`]).
    pub fn set_domain_check(&mut self, check: DomainCheck) {
        self.workspace.domain_check = Some(check);
    }

    /// The starting point `[r₀ ; ᾱ_t]`.
    pub fn start(&self) -> &[f64] {
        &self.structure.start
    }

    /// Number of design variables after the reduction (`n_q` of Table 1, ᾱ_t excluded).
    pub fn num_design_vars(&self) -> usize {
        self.structure.reducer.n_r()
    }

    /// Wall time per evaluation phase so far (this run; a resumed run starts from zero).
    pub fn phase_times(&self) -> PhaseTimes {
        self.workspace.times
    }

    /// The normalisations fixed at set-up.
    pub fn normalisation(&self) -> Normalisation {
        self.structure.norm
    }

    /// The history of accepted iterates (shared, so an observer of the outer optimiser can read
    /// it while the optimiser holds the problem).
    pub fn history(&self) -> Arc<Mutex<Vec<AcceptedIterate>>> {
        Arc::clone(&self.workspace.history)
    }

    /// Newton iterations of every re-solve so far (deployed and flat, failed evaluations
    /// included; a resumed run continues the count of its checkpoint).
    pub fn newton_iterations(&self) -> usize {
        self.workspace.newton_before_resume
            + self.deployed.total_iterations()
            + self.flat.as_ref().map_or(0, |f| f.total_iterations())
    }

    /// The design `q = S·r + b` of a variable vector, and its target angle.
    pub fn design_of(&self, x: &[f64]) -> Result<(PlanarDesign, f64), DesignError> {
        let (q, angle) = self
            .split(x)
            .map_err(|e| DesignError::Invalid(e.to_string()))?;
        let mut design = self.structure.design.clone();
        design.q = q;
        Ok((design, angle))
    }

    /// The last accepted point (the start until the first accepted step).
    pub fn accepted_point(&self) -> &[f64] {
        &self.accepted.x
    }

    /// The accepted deployed and flat equilibria (the flat one only if it is tracked).
    pub fn accepted_states(&self) -> (&Linkage, Option<&Linkage>) {
        (
            self.deployed.accepted(),
            self.flat.as_ref().map(|f| f.accepted()),
        )
    }

    /// Everything a resumed run needs besides the outer optimiser's own state: the accepted
    /// point, its equilibria and the history so far.
    pub fn checkpoint(&self) -> DesignCheckpoint {
        DesignCheckpoint {
            x: self.accepted.x.clone(),
            accepted_count: self.accepted.count,
            deployed: self.deployed.accepted().snapshot(),
            flat: self.flat.as_ref().map(|f| f.accepted().snapshot()),
            history: self
                .workspace
                .history
                .lock()
                .map(|h| h.clone())
                .unwrap_or_default(),
            accepted_terms: self.accepted.terms.clone(),
            newton_iterations: self.newton_iterations(),
        }
    }

    /// Restores a checkpoint of this problem (same design, settings and starting states): the
    /// warm starts, the prediction's factorisation, the `R_ip` anchors and the history become
    /// those of the checkpoint's accepted point.
    pub fn restore(&mut self, checkpoint: &DesignCheckpoint) -> Result<(), DesignError> {
        if checkpoint.x.len() != self.structure.start.len() {
            return Err(DesignError::Invalid(format!(
                "the checkpoint has {} variables, the problem {}",
                checkpoint.x.len(),
                self.structure.start.len()
            )));
        }
        let (q, _) = self
            .split(&checkpoint.x)
            .map_err(|e| DesignError::Invalid(e.to_string()))?;
        self.deployed
            .restore_accepted(&self.structure.map, &checkpoint.deployed)?;
        match (&mut self.flat, &checkpoint.flat) {
            (Some(t), Some(f)) => t.restore_accepted(&self.structure.map, f)?,
            (None, None) => {}
            _ => {
                return Err(DesignError::Invalid(
                    "the checkpoint's flat state does not match the settings".into(),
                ))
            }
        }
        self.accepted.anchors = self.structure.laplacian.control_points(&q)?;
        self.accepted.x = checkpoint.x.clone();
        self.accepted.count = checkpoint.accepted_count;
        self.accepted.terms = checkpoint.accepted_terms.clone();
        self.workspace.newton_before_resume = checkpoint
            .newton_iterations
            .saturating_sub(self.deployed.total_iterations())
            .saturating_sub(self.flat.as_ref().map_or(0, |f| f.total_iterations()));
        if let Ok(mut h) = self.workspace.history.lock() {
            *h = checkpoint.history.clone();
        }
        self.workspace.last = None;
        Ok(())
    }

    /// Starts a stage of an attraction schedule: scales the deployed state's working attraction
    /// by `factor`, settles the accepted equilibrium under it (up to the set-up's Newton cap)
    /// and evaluates and accepts the accepted point again, so that the stage starts from a
    /// committed state with its own history entry. Returns the settle's Newton iterations.
    pub fn scale_attraction(&mut self, factor: f64) -> Result<usize, DesignError> {
        self.deployed.scale_attraction(factor)?;
        self.settle_and_accept(&format!("settling under the attraction scaled by {factor}"))
    }

    /// Makes `state` (a deployed equilibrium of the accepted design reached another way, e.g.
    /// the design deployed again from flat) the tracked deployed equilibrium: it is settled
    /// under this problem's potential and the accepted point is evaluated and accepted again
    /// there, as after [`Self::scale_attraction`]. The L-BFGS memory of the outer optimiser no
    /// longer describes the objective; the caller restarts it. Returns the settle's Newton
    /// iterations.
    pub fn adopt_deployed(&mut self, state: &Linkage) -> Result<usize, DesignError> {
        let adopt_failed = |detail: String| DesignError::Setup {
            state: "deployed",
            detail: format!("adopting the redeployed equilibrium: {detail}"),
        };
        self.deployed
            .adopt_accepted(&self.structure.map, &state.snapshot())
            .map_err(|e| adopt_failed(e.to_string()))?;
        self.settle_and_accept("settling the redeployed equilibrium")
    }

    /// Settles the accepted deployed equilibrium at the accepted point (up to the set-up's
    /// Newton cap), then evaluates and accepts that point again so that the next run starts
    /// from a committed state with its own history entry.
    fn settle_and_accept(&mut self, what: &str) -> Result<usize, DesignError> {
        let settle_failed = |detail: String| DesignError::Setup {
            state: "deployed",
            detail: format!("{what}: {detail}"),
        };
        let x = self.accepted.x.clone();
        let (q, angle) = self.split(&x).map_err(|e| settle_failed(e.to_string()))?;
        let p = self
            .workspace
            .spline
            .p(&q)
            .map_err(|e| settle_failed(e.to_string()))?;
        let info = self
            .deployed
            .settle(
                &self.structure.map,
                &p,
                Some(angle),
                self.structure.settings.setup_newton_iterations,
            )
            .map_err(|e| settle_failed(e.to_string()))?;
        self.workspace.last = None;
        let mut gradient = vec![0.0; x.len()];
        self.evaluate(&x, &mut gradient)
            .map_err(|e| settle_failed(e.to_string()))?;
        if !self.accept(&x) {
            return Err(settle_failed(
                "the settled point could not be accepted".into(),
            ));
        }
        Ok(info.iterations)
    }

    /// Scales the working attraction as [`Self::scale_attraction`] does, without settling:
    /// for resuming a checkpoint of a later stage, whose [`Self::restore`] brings the
    /// equilibria.
    pub fn scale_attraction_for_resume(&mut self, factor: f64) -> Result<(), DesignError> {
        self.deployed.scale_attraction(factor)?;
        self.workspace.last = None;
        Ok(())
    }

    fn split(&self, x: &[f64]) -> Result<(Vec<f64>, f64), EvalFailure> {
        let nr = self.structure.reducer.n_r();
        let q = self
            .structure
            .reducer
            .expand(&x[..nr])
            .map_err(|_| EvalFailure::OutOfDomain)?;
        let angle = if self.structure.settings.optimise_angle {
            x[nr]
        } else {
            self.structure.fixed_angle
        };
        Ok((q, angle))
    }

    /// Solves both equilibria at `x` and computes `J` (without `R_ip`), its gradient and the
    /// constraint (MATH.md §8.6), term by term with the parts of [`objective`].
    fn evaluate_equilibria(&mut self, x: &[f64]) -> Result<Evaluation, EvalFailure> {
        let (q, angle) = self.split(x)?;
        let mut clock = std::time::Instant::now();
        let mut lap = |slot: &mut f64| {
            let now = std::time::Instant::now();
            *slot += (now - clock).as_secs_f64();
            clock = now;
        };
        let (p, jac) = self
            .workspace
            .spline
            .p_and_jacobian(&q)
            .map_err(|_| EvalFailure::OutOfDomain)?;
        lap(&mut self.workspace.times.spline_map);
        let w = self.structure.settings.weights;
        let norm = self.structure.norm;
        let mut terms = ObjectiveTerms {
            average_angle: angle,
            ..ObjectiveTerms::default()
        };
        let np = p.len();
        let mut grad_p = vec![0.0; np];

        // Deployed state: energy and target terms, their adjoint gradient. Failed re-solves
        // are timed too: they cost the most.
        let solved = self.deployed.solve(&self.structure.map, &p, Some(angle));
        lap(&mut self.workspace.times.deployed_solve);
        let SolveInfo {
            iterations,
            predicted,
            gradient_norm,
        } = solved?;
        terms.deployed_newton_iterations = iterations;
        terms.predicted = predicted;
        terms.deployed_gradient_norm = gradient_norm;
        let grad_angle = objective::deployed_terms(
            &mut self.deployed,
            &mut self.structure.target,
            &self.structure.map,
            self.structure.control,
            objective::energy_scale(&w, &norm),
            &mut terms,
            &mut grad_p,
        )?;
        lap(&mut self.workspace.times.deployed_adjoint);

        // R_κ on p; w_rl on the segment lengths.
        objective::curvature_term(
            &self.structure.smoothing,
            &p,
            &w,
            &norm,
            &mut terms,
            &mut grad_p,
        )?;
        let num_segments = self.workspace.spline.num_segments();
        objective::rest_length_term(&p, num_segments, &w, &norm, &mut terms, &mut grad_p);

        lap(&mut self.workspace.times.regularisers);
        // Flat state: γ term (envelope theorem) and the soft-minimum angle constraint.
        let mut constraint_p = None;
        if let Some(flat) = &mut self.flat {
            let solved = flat.solve(&self.structure.map, &p, None);
            if solved.is_err() {
                lap(&mut self.workspace.times.flat);
            }
            let info = solved?;
            terms.flat_newton_iterations = info.iterations;
            let linkage = flat.problem.linkage();
            objective::flat_energy_term(
                linkage,
                &self.structure.map,
                &w,
                &norm,
                &mut terms,
                &mut grad_p,
            )?;
            if let Some(eps) = self.structure.settings.min_flat_angle {
                constraint_p = Some(objective::flat_angle_constraint(
                    flat,
                    &self.structure.map,
                    eps,
                    self.structure.settings.soft_min_smoothing,
                    np,
                    &mut terms,
                )?);
            }
        }

        lap(&mut self.workspace.times.flat);
        let (grad_q, constraint) = objective::pull_back_to_q(&jac, &grad_p, constraint_p);
        lap(&mut self.workspace.times.regularisers);
        let value = terms.value_without_laplacian();
        Ok(Evaluation {
            x: x.to_vec(),
            q,
            value,
            grad_q,
            grad_angle,
            constraint,
            terms,
        })
    }

    /// `J` and its gradient from the last evaluation plus `R_ip` with the current anchors.
    fn finish(&mut self, grad: &mut [f64]) -> Result<f64, EvalFailure> {
        let eval = self
            .workspace
            .last
            .as_mut()
            .ok_or(EvalFailure::OutOfDomain)?;
        let laplacian = LaplacianTerm::new(
            &self.structure.laplacian,
            &eval.q,
            &self.accepted.anchors,
            &self.structure.settings.weights,
            &self.structure.norm,
        )
        .map_err(|_| EvalFailure::OutOfDomain)?;
        let grad_q = laplacian.add_gradient(&eval.grad_q);
        let grad_r = self
            .structure
            .reducer
            .pull_back(&grad_q)
            .map_err(|_| EvalFailure::OutOfDomain)?;
        let nr = grad_r.len();
        grad[..nr].copy_from_slice(&grad_r);
        if self.structure.settings.optimise_angle {
            grad[nr] = eval.grad_angle;
        }
        eval.terms.laplacian_term = laplacian.term();
        eval.terms.objective = eval.value + eval.terms.laplacian_term;
        Ok(eval.terms.objective)
    }

    /// The terms of the last successful evaluation.
    pub fn last_terms(&self) -> Option<&ObjectiveTerms> {
        self.workspace.last.as_ref().map(|e| &e.terms)
    }
}

impl OptProblem for DesignProblem {
    fn num_vars(&self) -> usize {
        self.structure.start.len()
    }

    fn bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
        if self.structure.settings.optimise_angle {
            let i = self.structure.reducer.n_r();
            lower[i] = self.structure.settings.angle_bounds[0];
            upper[i] = self.structure.settings.angle_bounds[1];
        }
    }

    fn evaluate(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, EvalFailure> {
        let cached = self.workspace.last.as_ref().is_some_and(|e| e.x == x);
        if !cached {
            self.workspace.last = None;
            if self.workspace.domain_check.is_some() {
                let (design, _) = self.design_of(x).map_err(|_| EvalFailure::OutOfDomain)?;
                if let Some(check) = self.workspace.domain_check.as_mut() {
                    if !check(&design) {
                        return Err(EvalFailure::OutOfDomain);
                    }
                }
            }
            let eval = self.evaluate_equilibria(x)?;
            self.workspace.last = Some(eval);
        }
        let value = self.finish(grad)?;
        // The starting point is accepted by construction (the optimiser calls the hook only
        // after steps): commit it so that the history starts there and the first re-solve
        // already has a prediction.
        if self.accepted.count == 0 && x == self.accepted.x.as_slice() {
            self.accept(x);
        }
        Ok(value)
    }

    fn num_constraints(&self) -> usize {
        usize::from(self.structure.settings.min_flat_angle.is_some())
            + self.structure.quads.as_ref().map_or(0, |c| c.len())
    }

    fn constraints(
        &mut self,
        x: &[f64],
        values: &mut [f64],
        jacobian: &mut [f64],
    ) -> Result<(), EvalFailure> {
        let n = x.len();
        let angle_rows = usize::from(self.structure.settings.min_flat_angle.is_some());
        if angle_rows == 1 {
            let eval = match &self.workspace.last {
                Some(e) if e.x == x => e,
                _ => {
                    let mut g = vec![0.0; n];
                    self.evaluate(x, &mut g)?;
                    self.workspace
                        .last
                        .as_ref()
                        .ok_or(EvalFailure::OutOfDomain)?
                }
            };
            if let Some((c, grad_q)) = &eval.constraint {
                values[0] = *c;
                let grad_r = self
                    .structure
                    .reducer
                    .pull_back(grad_q)
                    .map_err(|_| EvalFailure::OutOfDomain)?;
                jacobian[..grad_r.len()].copy_from_slice(&grad_r);
            }
        }
        if let Some(quads) = &self.structure.quads {
            // The quad rows depend on q alone: no equilibrium is needed.
            let (q, _) = self.split(x)?;
            let (rows, gradients) = quads.evaluate(&q);
            for (k, (value, grad_q)) in rows.iter().zip(&gradients).enumerate() {
                let row = angle_rows + k;
                values[row] = *value;
                let grad_r = self
                    .structure
                    .reducer
                    .pull_back(grad_q)
                    .map_err(|_| EvalFailure::OutOfDomain)?;
                jacobian[row * n..row * n + grad_r.len()].copy_from_slice(&grad_r);
            }
        }
        Ok(())
    }

    fn accept(&mut self, x: &[f64]) -> bool {
        let Some(eval) = self.workspace.last.as_ref().filter(|e| e.x == x) else {
            return false;
        };
        let Ok(anchors) = self.structure.laplacian.control_points(&eval.q) else {
            return false;
        };
        // The terms as the optimiser carries them on: R_ip with the refreshed anchors.
        let mut terms = eval.terms.clone();
        let Ok(laplacian) = LaplacianTerm::new(
            &self.structure.laplacian,
            &eval.q,
            &anchors,
            &self.structure.settings.weights,
            &self.structure.norm,
        ) else {
            return false;
        };
        terms.objective += laplacian.term() - terms.laplacian_term;
        terms.laplacian_term = laplacian.term();
        self.deployed.accept();
        if let Some(f) = &mut self.flat {
            f.accept();
        }
        let metric = self
            .workspace
            .accept_metric
            .as_mut()
            .map(|m| m(self.deployed.accepted()));
        self.accepted.anchors = anchors;
        self.accepted.terms = terms.clone();
        self.accepted.x = x.to_vec();
        if let Ok(mut h) = self.workspace.history.lock() {
            h.push(AcceptedIterate {
                index: self.accepted.count,
                terms,
                metric,
            });
        }
        self.accepted.count += 1;
        true
    }
}
