//! The optimise stage (docs/design/MATH.md §8): the adjoint design optimisation of a spline
//! design from its flat and deployed equilibria, driven by the outer optimiser of
//! `solve::optimise`, with per-iteration records, checkpoints and the Table-1 ratios
//! (§11.2). No I/O: checkpoints go to the caller's callback, progress to its observer.
//!
//! The outer optimiser runs in chunks of at most `checkpoint_every` iterations: between chunks the
//! stage has the problem back and hands a checkpoint (outer state + accepted equilibria) to the
//! caller; the next chunk resumes from the optimiser's state, which repeats the uninterrupted run
//! (the optimiser neither re-evaluates nor calls the accept hook on resuming).

use std::time::Instant;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use nalgebra::Vector3;

use crate::design::optimise::{
    AcceptedIterate, DesignCheckpoint, DesignError, DesignProblem, DesignSettings, Normalisation,
    ObjectiveTerms, TargetTerm,
};
use crate::design::spline_map::SplineMapOptions;
use crate::geom::mesh::{ClosestPointTree, TriMesh};
use crate::geom::network::PlanarDesign;
use crate::linkage::flat_design::FlatDesign;
use crate::linkage::model::Linkage;
use crate::solve::optimise::lbfgs::projected_gradient_norm;
use crate::solve::optimise::{
    Control, IterationRecord, OptProblem, Optimiser, OptimiserError, OptimiserOptions,
    OptimiserState, OptimiserStatus, Start,
};
use crate::solve::options::{count_in, non_negative, positive, OptionError};
use crate::stages::deviation::target_deviation;
use crate::stages::layout::{flat_design_from_planar, LayoutOptions};

pub use branch::{BranchPolicy, BranchProgress, BranchSync, Redeploy};

/// Format tag of [`OptimiseCheckpoint`].
pub const CHECKPOINT_FORMAT: &str = "cshell-batch-optimise-checkpoint/1";

/// Options of the stage: the design settings (their defaults and ranges are
/// [`DesignSettings`]'s, the outer optimiser's settings with the defaults measured for this
/// problem (here) and the checkpoint interval. A job file's `[optimise]` keys are these fields
/// (docs/jobs.md), and [`Default`] gives a library caller the optimiser a job file gets.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimiseOptions {
    pub settings: DesignSettings,
    pub optimiser: OptimiserOptions,
    /// Outer iterations between checkpoints (≥ 1).
    pub checkpoint_every: usize,
    /// A continuation in the deployed state's working attraction (`optimise.attraction_schedule`):
    /// the weights of the optimisation stages run before the last one, which always uses the
    /// working weight `settings.attraction_weight`. Each stage starts from the previous
    /// stage's optimum, its equilibrium settled under the new weight. Empty: one stage.
    pub attraction_schedule: Vec<f64>,
    /// The deployed branch the optimisation follows (`optimise.branch`, see [`branch`]).
    pub branch: BranchPolicy,
    /// Accepted iterates of the last stage between two branch checks (≥ 1).
    pub branch_every: usize,
    /// The outer optimiser (`optimise.method`).
    pub method: OptimiseMethod,
}

/// The outer optimiser of the stage (`optimise.method`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum OptimiseMethod {
    /// The augmented-Lagrangian L-BFGS of `solve::optimise` with its trust-radius re-planning
    /// (checkpoints, branch checks).
    #[default]
    LbfgsAugmentedLagrangian,
    /// The trust-region SQP of `solve::sqp` (builds with the `sqp` feature only; no
    /// checkpoints or branch checks).
    Sqp,
}

impl OptimiseOptions {
    pub const DEFAULT_MAX_ITERATIONS: usize = 5000;
    /// 1e−3 of the initial projected gradient (MATH.md §8.9 suggests 1e−2). Measured: with 1e−2
    /// the torus stops after 141 iterations at Tgt. Fit. 21.6 % and dome02 at J = 57.7 %, both
    /// while J still falls; 1e−3 gives 12.7 % (559 iterations) and 48.5 % (with an L-BFGS
    /// memory of 10; with the default 60 the torus converges by 1e−3 after 283–287 iterations).
    pub const DEFAULT_PGTOL: f64 = 1e-3;
    /// Measured (docs/validation.md): 10 → 30 → 60 pairs take the torus from 559 to 396 to 287
    /// iterations and dome02 from 157 to 84 to 62, to the same optimum; the memory's O(m·n) cost
    /// per iteration is nothing beside one equilibrium re-solve.
    pub const DEFAULT_LBFGS_MEMORY: usize = 60;
    pub const DEFAULT_CHECKPOINT_EVERY: usize = 10;
    pub const DEFAULT_BRANCH_EVERY: usize = 10;
    /// Largest outer iteration cap, L-BFGS memory and count a job may ask for.
    pub const MAX_ITERATIONS: usize = 10_000_000;
    pub const MAX_LBFGS_MEMORY: usize = 1000;
    pub const MAX_COUNT: usize = 1_000_000;

    /// The attraction weight of every stage: the schedule's, then the working weight (unless
    /// the schedule already ends with it).
    pub fn stage_weights(&self) -> Vec<f64> {
        let mut weights = self.attraction_schedule.clone();
        if weights.last() != Some(&self.settings.attraction_weight) {
            weights.push(self.settings.attraction_weight);
        }
        weights
    }

    /// The outer optimiser's settings for design optimisation: the generic defaults of
    /// `solve::optimise` (MATH.md §8.9) with the iteration cap, tolerance and memory measured
    /// for this problem.
    pub fn default_optimiser() -> OptimiserOptions {
        OptimiserOptions {
            max_iterations: Self::DEFAULT_MAX_ITERATIONS,
            pgtol_relative: Self::DEFAULT_PGTOL,
            memory: Self::DEFAULT_LBFGS_MEMORY,
            ..OptimiserOptions::default()
        }
    }

    /// Checks every option; the option names are the job keys (`[optimise]`'s, or `[deploy]`'s
    /// for the optimiser's attraction: `attraction_weight`, `joint_weight`, `grad_tol`).
    pub fn validate(&self) -> Result<(), OptionError> {
        self.settings.validate()?;
        if self.attraction_schedule.len() > Self::MAX_COUNT {
            return Err(OptionError::new("attraction_schedule", "too many stages"));
        }
        let o = &self.optimiser;
        count_in("max_iterations", o.max_iterations, 0, Self::MAX_ITERATIONS)?;
        non_negative("ftol", o.ftol)?;
        count_in("ftol_iters", o.ftol_iters, 1, Self::MAX_COUNT)?;
        if !(0.0..1.0).contains(&o.pgtol_relative) {
            return Err(OptionError::new(
                "pgtol",
                format!(
                    "expected a fraction of the initial projected gradient in [0, 1), found {}",
                    o.pgtol_relative
                ),
            ));
        }
        count_in("lbfgs_memory", o.memory, 1, Self::MAX_LBFGS_MEMORY)?;
        if o.max_step != f64::INFINITY {
            positive("max_step", o.max_step)?;
        }
        count_in(
            "checkpoint_every",
            self.checkpoint_every,
            1,
            Self::MAX_COUNT,
        )?;
        count_in("branch_every", self.branch_every, 1, Self::MAX_COUNT)?;
        if self.method == OptimiseMethod::Sqp {
            if !cfg!(feature = "sqp") {
                return Err(OptionError::new(
                    "method",
                    "\"sqp\" needs a build with the `sqp` feature (cargo build --release --features sqp)",
                ));
            }
            if self.branch != BranchPolicy::Tracked {
                return Err(OptionError::new(
                    "branch",
                    "branch checks need method = \"lbfgs-al\"",
                ));
            }
        }
        for (i, &w) in self.attraction_schedule.iter().enumerate() {
            if !(w > 0.0 && w.is_finite()) {
                return Err(OptionError::new(
                    "attraction_schedule",
                    format!(
                        "expected positive finite weights, found {w} at position {}",
                        i + 1
                    ),
                ));
            }
        }
        // The outer optimiser's own checks cover the options no job key sets.
        o.validate().map_err(|e| match e {
            OptimiserError::InvalidOption { name, reason } => OptionError::new(
                match name {
                    "memory" => "lbfgs_memory",
                    "pgtol_relative" => "pgtol",
                    other => other,
                },
                reason,
            ),
            other => OptionError::new("optimise", other.to_string()),
        })
    }
}

impl Default for OptimiseOptions {
    fn default() -> Self {
        OptimiseOptions {
            settings: DesignSettings::default(),
            optimiser: Self::default_optimiser(),
            checkpoint_every: Self::DEFAULT_CHECKPOINT_EVERY,
            attraction_schedule: Vec::new(),
            branch: BranchPolicy::Tracked,
            branch_every: Self::DEFAULT_BRANCH_EVERY,
            method: OptimiseMethod::LbfgsAugmentedLagrangian,
        }
    }
}

/// Which joints the target term weighs by `feature_multiplier`.
#[derive(Clone, Debug, PartialEq)]
pub enum FeatureJoints {
    None,
    /// Joints of valence ≤ 3 (the boundary of a grid-like layout).
    Boundary,
    List(Vec<usize>),
}

impl FeatureJoints {
    /// Per joint of `flat`: whether it is a feature joint. A listed joint that does not exist
    /// is refused with its position in the list.
    pub fn flags(&self, flat: &FlatDesign) -> Result<Vec<bool>, (usize, String)> {
        let n = flat.num_joints;
        Ok(match self {
            FeatureJoints::None => vec![false; n],
            FeatureJoints::Boundary => {
                let mut valence = vec![0usize; n];
                for s in &flat.segments {
                    valence[s.start_joint] += 1;
                    valence[s.end_joint] += 1;
                }
                valence.iter().map(|&v| v <= 3).collect()
            }
            FeatureJoints::List(list) => {
                let mut flags = vec![false; n];
                for (i, &j) in list.iter().enumerate() {
                    if j >= n {
                        return Err((
                            i,
                            format!("joint {j} does not exist (the layout has {n} joints)"),
                        ));
                    }
                    flags[j] = true;
                }
                flags
            }
        })
    }
}

/// The target joints when no file names them: the closest points on the target surface of the
/// initial design's deployed joints (MATH.md §8.2).
pub fn closest_target_joints(mesh: &TriMesh, deployed: &Linkage) -> Vec<Vector3<f64>> {
    let tree = ClosestPointTree::new(mesh.clone());
    tree.closest_points(&deployed.joint_positions())
        .iter()
        .map(|c| c.point)
        .collect()
}

/// A redeployment whose joints lie farther than this from the optimiser's state (% of its
/// bounding-box diagonal) has reached another equilibrium.
pub const REDEPLOYMENT_TOLERANCE_PERCENT: f64 = 1.0;

/// The largest and the mean joint distance between two deployed states of one design, in % of
/// the first one's bounding-box diagonal: how far the optimised design's redeployment lands
/// from the optimiser's equilibrium.
pub fn redeployment_differences_percent(optimised: &Linkage, redeployed: &Linkage) -> (f64, f64) {
    let distances: Vec<f64> = optimised
        .joint_positions()
        .iter()
        .zip(redeployed.joint_positions())
        .map(|(p, q)| (p - q).norm())
        .collect();
    let max = distances.iter().copied().fold(0.0f64, f64::max);
    let mean = distances.iter().sum::<f64>() / distances.len().max(1) as f64;
    let scale = 100.0 / optimised.bbox_diagonal();
    (scale * max, scale * mean)
}

/// The design to optimise, its equilibria (both built from the design, rest state `p(q)`) and
/// the target.
pub struct OptimiseInput<'a> {
    pub design: &'a PlanarDesign,
    pub spline: SplineMapOptions,
    pub flat: Linkage,
    pub deployed: Linkage,
    pub target_angle: f64,
    pub target: TargetTerm,
    /// Refuse trial designs whose flat layout intersects itself (the layout's own check,
    /// `layout.check_intersections`): such a design cannot be cut, and the stage's caller
    /// would refuse it at the end.
    pub check_intersections: bool,
    /// The redeployment from flat that a branch policy other than
    /// [`BranchPolicy::Tracked`] follows (`None`: the tracked branch only).
    pub redeploy: Option<Box<Redeploy<'a>>>,
}

/// One outer iteration, as `optimisation.csv` records it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationRow {
    /// 0 = the initial design.
    pub iteration: usize,
    pub terms: ObjectiveTerms,
    /// Largest distance of the deployed samples to the target surface, and its ratio to the
    /// initial one (Tgt. Fit., %).
    pub max_deviation: f64,
    pub target_fit_percent: f64,
    pub projected_gradient_norm: f64,
    pub step_norm: f64,
    pub max_violation: f64,
    pub evaluations: usize,
    pub failed_evaluations: usize,
    /// Wall time since the start of the optimisation (s), resumed runs included.
    pub wall_time_s: f64,
}

/// Everything a killed optimisation needs to resume.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OptimiseCheckpoint {
    pub format: String,
    /// Written as `optimizer` before issue 28 renamed it; such checkpoints still resume.
    #[serde(alias = "optimizer")]
    pub optimiser: OptimiserState,
    pub design: DesignCheckpoint,
    pub rows: Vec<IterationRow>,
    pub elapsed_s: f64,
    /// The stage of the attraction schedule the optimiser state belongs to (0 without one).
    #[serde(default)]
    pub stage: usize,
    /// Outer iterations, evaluations and failed evaluations of the stages before it.
    #[serde(default)]
    pub before: StageCounts,
    /// How the stages before it ended.
    #[serde(default)]
    pub stage_statuses: Vec<OptimiserStatus>,
    /// The branch checks so far (`optimise.branch`).
    #[serde(default)]
    pub branch: BranchProgress,
}

/// Counts of the finished stages of an attraction schedule (and of the runs a branch adoption
/// restarted), added to the current run's own.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct StageCounts {
    pub iterations: usize,
    pub evaluations: usize,
    pub failed_evaluations: usize,
}

impl StageCounts {
    /// The counts of one run of the outer optimiser.
    fn of(state: &OptimiserState) -> Self {
        StageCounts {
            iterations: state.iterations,
            evaluations: state.evaluations,
            failed_evaluations: state.failed_evaluations,
        }
    }

    fn add(&mut self, other: StageCounts) {
        self.iterations += other.iterations;
        self.evaluations += other.evaluations;
        self.failed_evaluations += other.failed_evaluations;
    }
}

/// Result of the stage.
#[derive(Clone, Debug)]
pub struct OptimiseResult {
    /// How the last stage ended.
    pub status: OptimiserStatus,
    /// How every stage ended (one per stage of the attraction schedule, the last = `status`),
    /// with the attraction weight of each.
    pub stages: Vec<(f64, OptimiserStatus)>,
    /// Design variables after the symmetric reduction (`n_q` of Table 1, ᾱ_t excluded).
    pub num_design_vars: usize,
    pub normalisation: Normalisation,
    pub rows: Vec<IterationRow>,
    /// The optimised design and target angle.
    pub design: PlanarDesign,
    pub target_angle: f64,
    /// The optimiser's deployed equilibrium of the optimised design (with its weak attraction).
    pub deployed: Linkage,
    pub iterations: usize,
    pub evaluations: usize,
    pub failed_evaluations: usize,
    /// Opt. Time: the whole optimisation (set-up re-solves and resumed runs included).
    pub wall_time_s: f64,
    /// Whether the run resumed from a checkpoint.
    pub resumed: bool,
    /// Wall time per evaluation phase (this run).
    pub phase_times: crate::design::optimise::PhaseTimes,
    /// Newton iterations of every equilibrium re-solve (deployed and flat, failed evaluations
    /// included).
    pub newton_iterations: usize,
    /// Every branch check (`optimise.branch`; empty when the tracked branch is followed).
    pub branch_syncs: Vec<BranchSync>,
}

impl OptimiseResult {
    /// The first row (the stage always writes the initial design's row).
    pub fn initial(&self) -> &IterationRow {
        &self.rows[0]
    }

    /// The last row.
    pub fn last(&self) -> &IterationRow {
        &self.rows[self.rows.len() - 1]
    }

    /// Tgt. Fit. (%): max deviation optimised / initial (MATH.md §11.2).
    pub fn target_fit_percent(&self) -> f64 {
        self.last().target_fit_percent
    }

    /// Final En. (%): deployed elastic energy optimised / initial (attraction excluded).
    pub fn final_energy_percent(&self) -> f64 {
        100.0 * self.last().terms.deployed_energy / self.initial().terms.deployed_energy
    }

    /// Final Obj. (%): J optimised / initial.
    pub fn final_objective_percent(&self) -> f64 {
        100.0 * self.last().terms.objective / self.initial().terms.objective
    }
}

#[derive(Debug, Error)]
pub enum OptimiseStageError {
    #[error(transparent)]
    Setup(#[from] DesignError),
    #[error("outer optimiser: {0}")]
    Optimiser(#[from] OptimiserError),
    #[error("the initial design could not be evaluated: {0}")]
    InitialEvaluation(String),
    #[error("invalid option {}: {}", .0.option, .0.reason)]
    Options(#[from] OptionError),
    #[error("the checkpoint does not belong to this optimisation: {0}")]
    Checkpoint(String),
}

/// The row of a stage's start in `optimisation.csv` (row 0: the initial design as the optimiser
/// accepted it at its first evaluation; later stages: the previous optimum settled under the
/// stage's attraction), after `before`'s iterations and evaluations; `max0` is the initial
/// design's largest deviation (`None`: this is the initial design).
fn start_row(
    entry: &AcceptedIterate,
    epsilon: Option<f64>,
    projected_gradient_norm: f64,
    wall_time_s: f64,
    before: StageCounts,
    max0: Option<f64>,
) -> IterationRow {
    let max = entry.metric.unwrap_or(f64::NAN);
    IterationRow {
        iteration: before.iterations,
        max_deviation: max,
        target_fit_percent: max0.map_or(100.0, |m| 100.0 * max / m),
        projected_gradient_norm,
        step_norm: 0.0,
        max_violation: entry
            .terms
            .flat_soft_min_angle
            .zip(epsilon)
            .map_or(0.0, |(angle, bound)| (bound - angle).max(0.0)),
        evaluations: before.evaluations + 1,
        failed_evaluations: before.failed_evaluations,
        wall_time_s,
        terms: entry.terms.clone(),
    }
}

/// Runs the design optimisation. `resume` continues from a checkpoint of the same job;
/// `checkpoint` receives one after every chunk of iterations; `progress` sees every row.
///
/// With an attraction schedule the stages run one after the other on one problem: the
/// history, the rows and the counts go on across them, and each stage restarts the outer
/// optimiser (a fresh L-BFGS memory) from the previous stage's optimum.
pub fn optimise(
    input: OptimiseInput<'_>,
    options: &OptimiseOptions,
    resume: Option<OptimiseCheckpoint>,
    checkpoint: &mut dyn FnMut(&OptimiseCheckpoint),
    progress: &mut dyn FnMut(&IterationRow),
) -> Result<OptimiseResult, OptimiseStageError> {
    options.validate()?;
    let OptimiseInput {
        design,
        spline,
        flat,
        deployed,
        target_angle,
        target,
        check_intersections,
        mut redeploy,
    } = input;
    let follow_branch = options.branch != BranchPolicy::Tracked;
    if follow_branch && redeploy.is_none() {
        return Err(OptionError::new(
            "branch",
            format!(
                "\"{}\" needs a redeployment from flat, and the stage was given none",
                options.branch.name()
            ),
        )
        .into());
    }
    let started = Instant::now();
    let tree = ClosestPointTree::new(target.mesh.clone());
    let weights = options.stage_weights();
    let working = options.settings.attraction_weight;
    // Set up at the working weight: row 0 is then the initial design as without a schedule,
    // the reference of Tgt. Fit., Final En. and Final Obj.
    let mut problem = DesignProblem::new(
        design,
        spline,
        flat,
        deployed,
        target_angle,
        options.settings.clone(),
        &target,
    )?;
    let metric_tree = tree.clone();
    problem.set_accept_metric(Box::new(move |linkage: &Linkage| {
        target_deviation(linkage, &metric_tree).map_or(f64::NAN, |d| d.all.max)
    }));
    if check_intersections {
        let layout = LayoutOptions {
            spline,
            check_intersections: true,
        };
        problem.set_domain_check(Box::new(move |design: &PlanarDesign| {
            flat_design_from_planar(design.clone(), &layout).is_ok()
        }));
    }
    #[cfg(feature = "sqp")]
    if options.method == OptimiseMethod::Sqp {
        if resume.is_some() {
            tracing::warn!("the SQP keeps no checkpoints: the optimisation starts again");
        }
        return sqp_method::optimise_sqp(problem, options, started);
    }
    let history = problem.history();
    let optimiser = Optimiser::new(options.optimiser.clone())?;

    let mut stage = 0;
    let mut before = StageCounts::default();
    let mut statuses: Vec<OptimiserStatus> = Vec::new();
    let mut branch = BranchProgress::default();
    let (mut start, mut rows, elapsed_before, resumed) = match resume {
        Some(c) => {
            if c.format != CHECKPOINT_FORMAT {
                return Err(OptimiseStageError::Checkpoint(format!(
                    "format {:?}, expected {CHECKPOINT_FORMAT:?}",
                    c.format
                )));
            }
            if c.stage >= weights.len() || c.stage_statuses.len() != c.stage {
                return Err(OptimiseStageError::Checkpoint(format!(
                    "stage {} of an attraction schedule of {} stages",
                    c.stage + 1,
                    weights.len()
                )));
            }
            // The same sequence of scalings as the uninterrupted run, bit for bit.
            if weights.len() > 1 {
                problem.scale_attraction_for_resume(weights[0] / working)?;
            }
            for k in 1..=c.stage {
                problem.scale_attraction_for_resume(weights[k] / weights[k - 1])?;
            }
            problem.restore(&c.design)?;
            stage = c.stage;
            before = c.before;
            statuses = c.stage_statuses;
            branch = c.branch;
            (
                Some(Start::State(Box::new(c.optimiser))),
                c.rows,
                c.elapsed_s,
                true,
            )
        }
        None => (None, Vec::new(), 0.0, false),
    };
    let epsilon = options.settings.min_flat_angle;
    let wall = || elapsed_before + started.elapsed().as_secs_f64();
    // The row of a stage's start: the history entry after the last row's, accepted when the
    // start point was first evaluated (row 0: the initial design).
    let push_start_row = |rows: &mut Vec<IterationRow>, pg: f64, before: StageCounts| {
        let index = rows.len();
        let max0 = rows.first().map(|r| r.max_deviation);
        if let Some(entry) = history.lock().ok().and_then(|h| h.get(index).cloned()) {
            rows.push(start_row(&entry, epsilon, pg, wall(), before, max0));
        }
    };
    if weights.len() > 1 && !resumed {
        // Row 0 at the working weight, then the first stage's weight.
        let x0 = problem.accepted_point().to_vec();
        let mut gradient = vec![0.0; x0.len()];
        problem
            .evaluate(&x0, &mut gradient)
            .map_err(|e| OptimiseStageError::InitialEvaluation(e.to_string()))?;
        let (mut lower, mut upper) = (
            vec![f64::NEG_INFINITY; x0.len()],
            vec![f64::INFINITY; x0.len()],
        );
        problem.bounds(&mut lower, &mut upper);
        let pg = projected_gradient_norm(&x0, &gradient, &lower, &upper);
        push_start_row(&mut rows, pg, before);
        let settle = problem.scale_attraction(weights[0] / working)?;
        tracing::info!(
            stages = weights.len(),
            attraction_weight = weights[0],
            settle_newton_iterations = settle,
            "attraction schedule: first stage"
        );
    }
    loop {
        let last_stage = stage + 1 == weights.len();
        let check_branch = follow_branch && last_stage;
        if check_branch && branch.since >= options.branch_every {
            // Due after a chunk (and, resumed, before the next one: the same point either way).
            if let Some(redeploy) = redeploy.as_mut() {
                branch.since = 0;
                let pending = match &start {
                    Some(Start::State(s)) => StageCounts::of(s),
                    _ => StageCounts::default(),
                };
                let sync = branch::synchronise(
                    &mut problem,
                    redeploy,
                    before.iterations + pending.iterations,
                )?;
                if sync.adopted {
                    // The optimiser restarts from the adopted state.
                    before.add(pending);
                    branch.iterations_before_restart += pending.iterations;
                    start = None;
                }
                branch.syncs.push(sync);
            }
        }
        // A stage's start: a fresh run from the accepted point (after the settle, for a later
        // stage, or the adoption of another branch); a resumed chunk's start: the optimiser's
        // state.
        let x0 = problem.accepted_point().to_vec();
        let mut stage_start_row = start.is_none();
        let run_start = start.take().unwrap_or(Start::Point(&x0));
        let mut chunk = 0usize;
        let since_ref = &mut branch.since;
        let rows_ref = &mut rows;
        let mut observer = |record: &IterationRecord, state: &OptimiserState| -> Control {
            if stage_start_row {
                push_start_row(rows_ref, state.initial_projected_gradient, before);
                stage_start_row = false;
            }
            // One row per accepted iterate: an iteration whose line search failed moved
            // nowhere, and one whose accept hook refused adds no history entry.
            let entry = history
                .lock()
                .ok()
                .and_then(|h| h.last().cloned())
                .filter(|e| record.accepted && e.index == rows_ref.len());
            if let Some(entry) = entry {
                let max0 = rows_ref.first().map_or(f64::NAN, |r| r.max_deviation);
                let max = entry.metric.unwrap_or(f64::NAN);
                let row = IterationRow {
                    iteration: before.iterations + record.iteration,
                    terms: entry.terms,
                    max_deviation: max,
                    target_fit_percent: 100.0 * max / max0,
                    projected_gradient_norm: record.projected_gradient_norm,
                    step_norm: record.step_norm,
                    max_violation: record.max_violation,
                    evaluations: before.evaluations + record.evaluations,
                    failed_evaluations: before.failed_evaluations + record.failed_evaluations,
                    wall_time_s: wall(),
                };
                progress(&row);
                rows_ref.push(row);
                *since_ref += 1;
            }
            chunk += 1;
            if chunk >= options.checkpoint_every
                || (check_branch && *since_ref >= options.branch_every)
            {
                Control::Stop
            } else {
                Control::Continue
            }
        };
        let report = if branch.iterations_before_restart > 0 {
            // A run restarted after a branch adoption: the stage's iteration cap holds for
            // all its runs together.
            let mut rest = options.optimiser.clone();
            rest.max_iterations = rest
                .max_iterations
                .saturating_sub(branch.iterations_before_restart);
            Optimiser::new(rest)?.run(&mut problem, run_start, &mut observer)?
        } else {
            optimiser.run(&mut problem, run_start, &mut observer)?
        };
        let Some(state) = report.state else {
            let why = match report.status {
                OptimiserStatus::InitialEvaluationFailed(e) => e.to_string(),
                s => format!("{s:?}"),
            };
            return Err(OptimiseStageError::InitialEvaluation(why));
        };
        if stage_start_row {
            // Stopped before the first iteration (converged at the stage's start).
            push_start_row(&mut rows, state.initial_projected_gradient, before);
        }
        if report.status == OptimiserStatus::Interrupted {
            checkpoint(&OptimiseCheckpoint {
                format: CHECKPOINT_FORMAT.into(),
                optimiser: state.clone(),
                design: problem.checkpoint(),
                rows: rows.clone(),
                elapsed_s: wall(),
                stage,
                before,
                stage_statuses: statuses.clone(),
                branch: branch.clone(),
            });
            start = Some(Start::State(Box::new(state)));
            continue;
        }
        if check_branch && branch.final_checks < branch::MAX_FINAL_CHECKS {
            // The run has ended: the design it ends with must deploy onto the state it
            // describes, or the optimisation goes on from the branch it does deploy onto.
            if let Some(redeploy) = redeploy.as_mut() {
                branch.final_checks += 1;
                branch.since = 0;
                let sync = branch::synchronise(
                    &mut problem,
                    redeploy,
                    before.iterations + state.iterations,
                )?;
                let adopted = sync.adopted;
                branch.syncs.push(sync);
                if adopted {
                    before.add(StageCounts::of(&state));
                    branch.iterations_before_restart += state.iterations;
                    continue;
                }
            }
        }
        before.add(StageCounts::of(&state));
        statuses.push(report.status);
        if stage + 1 < weights.len() {
            stage += 1;
            let settle = problem.scale_attraction(weights[stage] / weights[stage - 1])?;
            tracing::info!(
                stage = stage + 1,
                stages = weights.len(),
                attraction_weight = weights[stage],
                previous_status = ?report.status,
                settle_newton_iterations = settle,
                "attraction schedule: next stage"
            );
            continue;
        }
        let x = problem.accepted_point().to_vec();
        let (design, target_angle) = problem.design_of(&x)?;
        let deployed = problem.accepted_states().0.clone();
        return Ok(OptimiseResult {
            status: report.status,
            stages: weights.iter().copied().zip(statuses).collect(),
            num_design_vars: problem.num_design_vars(),
            normalisation: problem.normalisation(),
            rows,
            design,
            target_angle,
            deployed,
            iterations: before.iterations,
            evaluations: before.evaluations,
            failed_evaluations: before.failed_evaluations,
            wall_time_s: wall(),
            resumed,
            phase_times: problem.phase_times(),
            newton_iterations: problem.newton_iterations(),
            branch_syncs: branch.syncs,
        });
    }
}

pub mod branch;
#[cfg(test)]
mod design_problem_tests;
#[cfg(feature = "sqp")]
mod sqp_method;

#[cfg(test)]
mod tests;
