//! Which deployed equilibrium the design optimisation follows (`optimise.branch`, issue 29).
//!
//! The optimiser tracks one equilibrium of the deployed state from accepted design to accepted
//! design (MATH.md §8.8). Where the deployment has several stable branches (a snap-through
//! fold lies between them), that tracked branch need not be the one the design reaches when it
//! is deployed again from flat: the optimised design then promises a shape a build does not
//! give. With a branch policy other than [`BranchPolicy::Tracked`] the stage deploys the
//! accepted design again from flat every `branch_every` accepted iterates of the last stage
//! (and once more at its end), with the protocol the caller's [`Redeploy`] implements, and
//! when that state lies on another branch it becomes the tracked one and the outer optimiser
//! restarts from it (its L-BFGS pairs describe the old branch's objective).

use serde::{Deserialize, Serialize};

use crate::design::optimise::DesignProblem;
use crate::geom::network::PlanarDesign;
use crate::linkage::model::Linkage;

use super::{redeployment_differences_percent, OptimiseStageError, REDEPLOYMENT_TOLERANCE_PERCENT};

/// The deployed branch the optimisation follows.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BranchPolicy {
    /// The equilibrium tracked continuously from the initial design's deployment (no
    /// redeployments during the optimisation).
    #[default]
    Tracked,
    /// The state a guided build reaches: opened from flat, pulled onto the target and settled
    /// to the working attraction (the check `redeployed.json` records).
    Guided,
    /// The state the plain opening from flat reaches (no pull; `free_redeployed.json`).
    Free,
}

impl BranchPolicy {
    /// The job-file spelling.
    pub fn name(self) -> &'static str {
        match self {
            BranchPolicy::Tracked => "tracked",
            BranchPolicy::Guided => "guided",
            BranchPolicy::Free => "free",
        }
    }
}

/// Deploys a design (its planar curves and target angle) again from flat and returns the
/// deployed equilibrium, or why it could not.
pub type Redeploy<'a> = dyn FnMut(&PlanarDesign, f64) -> Result<Linkage, String> + 'a;

/// One comparison of the tracked equilibrium with the accepted design deployed from flat.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BranchSync {
    /// Outer iterations before it (all stages).
    pub iteration: usize,
    /// Largest joint distance between the two states, % of the tracked state's bounding-box
    /// diagonal (`None`: the redeployment failed).
    pub difference_percent: Option<f64>,
    /// Elastic energies of the tracked and the redeployed state.
    pub tracked_energy: f64,
    pub redeployed_energy: Option<f64>,
    /// Whether the redeployed state replaced the tracked one.
    pub adopted: bool,
    /// Why the redeployment failed.
    pub failure: Option<String>,
}

/// Where a run stands with its branch checks (part of the checkpoint).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BranchProgress {
    /// Accepted iterates since the last check.
    pub since: usize,
    /// Checks made after the last stage had ended.
    pub final_checks: usize,
    /// Outer iterations of the last stage's runs that an adoption ended: the restarted run
    /// has only the rest of `max_iterations`.
    pub iterations_before_restart: usize,
    pub syncs: Vec<BranchSync>,
}

/// At most this many checks after the last stage has ended: each adoption restarts the
/// optimiser, and a design whose branches keep swapping must still finish.
pub const MAX_FINAL_CHECKS: usize = 3;

/// Deploys the accepted design again and adopts that state when it lies on another branch
/// (farther than [`REDEPLOYMENT_TOLERANCE_PERCENT`] from the tracked one). A failed
/// redeployment is recorded and changes nothing; a state that cannot be adopted (its settle
/// under the optimiser's potential fails) is an error of the stage.
pub(super) fn synchronise(
    problem: &mut DesignProblem,
    redeploy: &mut Redeploy<'_>,
    iteration: usize,
) -> Result<BranchSync, OptimiseStageError> {
    let x = problem.accepted_point().to_vec();
    let (design, angle) = problem.design_of(&x)?;
    let tracked = problem.accepted_states().0;
    let tracked_energy = tracked.energy();
    let sync = match redeploy(&design, angle) {
        Err(failure) => BranchSync {
            iteration,
            difference_percent: None,
            tracked_energy,
            redeployed_energy: None,
            adopted: false,
            failure: Some(failure),
        },
        Ok(state) => {
            let (difference, _) = redeployment_differences_percent(tracked, &state);
            let adopted = difference > REDEPLOYMENT_TOLERANCE_PERCENT;
            let sync = BranchSync {
                iteration,
                difference_percent: Some(difference),
                tracked_energy,
                redeployed_energy: Some(state.energy()),
                adopted,
                failure: None,
            };
            if adopted {
                let settle = problem.adopt_deployed(&state)?;
                let (moved, _) =
                    redeployment_differences_percent(&state, problem.accepted_states().0);
                tracing::debug!(
                    moved_percent = moved,
                    settled_energy = problem.accepted_states().0.energy(),
                    "branch check: the adopted state settled under the optimiser's attraction"
                );
                tracing::info!(
                    iteration,
                    difference_percent = difference,
                    tracked_energy,
                    redeployed_energy = state.energy(),
                    settle_newton_iterations = settle,
                    "branch check: the design deployed from flat lies on another branch; the optimiser follows it"
                );
            }
            sync
        }
    };
    if let Some(failure) = &sync.failure {
        tracing::warn!(
            iteration,
            "branch check: the redeployment failed: {failure}"
        );
    }
    Ok(sync)
}
