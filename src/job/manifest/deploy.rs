//! The `[deploy]` section: the continuation to the target opening angle and its solver
//! settings.

use std::path::PathBuf;

use serde::Deserialize;

use super::check::{count, finite, forbid, positive, required, Ctx};
use crate::job::error::JobError;
use crate::solve::options::OptionError;
use crate::stages::deploy::{check_joint_weight, check_target_angle, DeployOptions};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawDeploy {
    pub target_angle: Option<f64>,
    pub steps: Option<i64>,
    pub rigid: Option<String>,
    pub attraction_weight: Option<f64>,
    pub target_joints: Option<String>,
    pub joint_weight: Option<f64>,
    pub grad_tol: Option<f64>,
    pub grad_tol_final: Option<f64>,
    pub newton_iters_per_step: Option<i64>,
    pub newton_iters_final: Option<i64>,
    pub prediction: Option<String>,
    pub z_perturbation: Option<f64>,
    pub pop_weight: Option<f64>,
    pub stiffness: Option<bool>,
}

/// How rigid motions are removed during deployment (docs/design/MATH.md §7.1, §7.6).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RigidMode {
    /// Fix position and rotation of the joint nearest the centroid of the flat joints.
    PinCentralJoint,
    /// Weak attraction to the target surface (and optional target joints); only ᾱ is fixed.
    Attract,
}

/// Start of each continuation step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PredictionMode {
    FirstOrder,
    None,
}

/// The `[deploy]` section (docs/design/MATH.md §7.7–§7.8).
#[derive(Clone, Debug, PartialEq)]
pub struct DeploySpec {
    /// Absolute average opening angle to reach (radians); `None` after flattening, where
    /// docs/design/MATH.md §9.8 gives it.
    pub target_angle: Option<f64>,
    pub steps: usize,
    pub rigid: RigidMode,
    /// Attraction weight `w_a` (with `rigid = "attract"`).
    pub attraction_weight: f64,
    /// Linkage JSON whose joint positions are the attraction targets `x_t`.
    pub target_joints: Option<PathBuf>,
    /// `ω_J`: share of the attraction on target joints (0.5 with target joints, else 0).
    pub joint_weight: f64,
    pub grad_tol: f64,
    pub grad_tol_final: f64,
    pub newton_iters_per_step: usize,
    pub newton_iters_final: usize,
    pub prediction: PredictionMode,
    /// Amplitude of a seeded random z perturbation of the joints before each step.
    pub z_perturbation: f64,
    /// Its seed: the job's `seed`, else [`DeployOptions::DEFAULT_PERTURBATION_SEED`].
    pub perturbation_seed: u64,
    /// Attraction weight of a first, strong deployment that "pops" the shape toward the
    /// surface before the deployment settles with `attraction_weight` (MATH.md §9.8).
    pub pop_weight: Option<f64>,
    /// Compute the deployed state's stiffness μ (paper Fig. 18c).
    pub stiffness: bool,
}

pub(super) fn validate_deploy(
    ctx: &Ctx,
    d: &RawDeploy,
    has_optimise: bool,
    flattened: bool,
    seed: Option<i64>,
    inputs: &mut Vec<PathBuf>,
) -> Result<DeploySpec, JobError> {
    let target_angle = target_angle(ctx, d, flattened)?;
    let steps = count(
        ctx,
        "deploy.steps",
        d.steps.unwrap_or(DeployOptions::DEFAULT_STEPS as i64),
        1,
        DeployOptions::MAX_STEPS as i64,
    )?;
    // A job that designs against its target (an optimisation, a flattened surface) attracts by
    // nature: pinned, nothing pulls its deployed state onto the target, and the optimisation
    // walks off (measured: Tgt. Fit. 148 % on a 5 × 5 inline surface, 37 % attracted).
    let inverse = has_optimise || flattened;
    let rigid = match d.rigid.as_deref() {
        None if inverse => RigidMode::Attract,
        None => RigidMode::PinCentralJoint,
        Some("pin-central-joint") => {
            if inverse {
                tracing::warn!(
                    "{}: deploy.rigid = \"pin-central-joint\" in a job with {}: nothing pulls the deployed state onto the target; \"attract\" (the default there) does",
                    ctx.file.display(),
                    if has_optimise { "[optimise]" } else { "a flattened layout" }
                );
            }
            RigidMode::PinCentralJoint
        }
        Some("attract") => RigidMode::Attract,
        Some(other) => {
            return Err(ctx.err(
                "deploy.rigid",
                format!("expected \"pin-central-joint\" or \"attract\", found \"{other}\""),
            ))
        }
    };
    let attraction = attraction(
        ctx,
        d,
        rigid == RigidMode::Attract,
        flattened,
        d.rigid.is_none() && has_optimise,
        inputs,
    )?;
    // With [optimise], the deployment's joint term uses the optimisation's target joints.
    if attraction.joint_weight > 0.0
        && attraction.target_joints.is_none()
        && !has_optimise
        && !flattened
    {
        return Err(ctx.err(
            "deploy.joint_weight",
            "a joint weight needs `target_joints` (the positions to attract the joints to)",
        ));
    }
    let newton = newton_settings(ctx, d)?;
    let prediction = match d.prediction.as_deref() {
        None | Some("first_order") => PredictionMode::FirstOrder,
        Some("none") => PredictionMode::None,
        Some(other) => {
            return Err(ctx.err(
                "deploy.prediction",
                format!("expected \"first_order\" or \"none\", found \"{other}\""),
            ))
        }
    };
    let z_perturbation = finite(
        ctx,
        "deploy.z_perturbation",
        d.z_perturbation.unwrap_or(0.0),
    )?;
    if z_perturbation < 0.0 {
        return Err(ctx.err(
            "deploy.z_perturbation",
            format!("expected a number ≥ 0, found {z_perturbation}"),
        ));
    }
    Ok(DeploySpec {
        target_angle,
        steps,
        rigid,
        attraction_weight: attraction.attraction_weight,
        target_joints: attraction.target_joints,
        joint_weight: attraction.joint_weight,
        grad_tol: newton.grad_tol,
        grad_tol_final: newton.grad_tol_final,
        newton_iters_per_step: newton.newton_iters_per_step,
        newton_iters_final: newton.newton_iters_final,
        prediction,
        z_perturbation,
        perturbation_seed: seed.map_or(DeployOptions::DEFAULT_PERTURBATION_SEED, |s| s as u64),
        pop_weight: attraction.pop_weight,
        stiffness: d.stiffness.unwrap_or(false),
    })
}

/// A refusal of the deploy stage's own ranges (DeployOptions), on the key it names.
fn stage_refusal(ctx: &Ctx, e: OptionError) -> JobError {
    ctx.err(&format!("deploy.{}", e.option), e.reason)
}

/// `deploy.target_angle`: required and finite, except after flattening, where the planarised
/// surface joints give it (MATH.md §9.8).
fn target_angle(ctx: &Ctx, d: &RawDeploy, flattened: bool) -> Result<Option<f64>, JobError> {
    let target_angle = match (d.target_angle, flattened) {
        (None, true) => None,
        (angle, _) => Some(finite(
            ctx,
            "deploy.target_angle",
            required(
                ctx,
                "deploy.target_angle",
                angle,
                "the average opening angle to reach, in radians",
            )?,
        )?),
    };
    // The ranges and defaults are the deploy stage's own (DeployOptions).
    if let Some(angle) = target_angle {
        check_target_angle(angle).map_err(|e| stage_refusal(ctx, e))?;
    }
    Ok(target_angle)
}

/// The attraction settings of `rigid = "attract"`.
struct Attraction {
    attraction_weight: f64,
    pop_weight: Option<f64>,
    target_joints: Option<PathBuf>,
    joint_weight: f64,
}

/// The attraction keys, only allowed with `rigid = "attract"` (`attract`); after flattening
/// with the saddle's weak attraction, the strong "pop" first and the flattened layout's own
/// target joints (MATH.md §9.8). An optimisation that attracts by default (`optimise_default`:
/// no `rigid` given) gets the optimiser's attraction (w_a = 1e−4, ω_J = 0.1) and the pop too. A
/// target-joints file is added to `inputs`.
fn attraction(
    ctx: &Ctx,
    d: &RawDeploy,
    attract: bool,
    flattened: bool,
    optimise_default: bool,
    inputs: &mut Vec<PathBuf>,
) -> Result<Attraction, JobError> {
    for (key, present) in [
        ("deploy.attraction_weight", d.attraction_weight.is_some()),
        ("deploy.pop_weight", d.pop_weight.is_some()),
        ("deploy.target_joints", d.target_joints.is_some()),
        ("deploy.joint_weight", d.joint_weight.is_some()),
    ] {
        forbid(ctx, key, present && !attract, "unless rigid = \"attract\"")?;
    }
    // After flattening: the saddle's weak attraction and the strong "pop" first (MATH.md §9.8).
    let attraction_weight = positive(
        ctx,
        "deploy.attraction_weight",
        d.attraction_weight
            .unwrap_or(if flattened || optimise_default {
                DeployOptions::FLATTENED_ATTRACTION_WEIGHT
            } else {
                DeployOptions::DEFAULT_ATTRACTION_WEIGHT
            }),
    )?;
    let pop_weight = match (d.pop_weight, (flattened || optimise_default) && attract) {
        (Some(0.0), _) => None,
        (Some(w), _) => Some(positive(ctx, "deploy.pop_weight", w)?),
        (None, true) => Some(DeployOptions::DEFAULT_POP_WEIGHT),
        (None, false) => None,
    };
    forbid(
        ctx,
        "deploy.target_joints",
        flattened && d.target_joints.is_some(),
        "with layout.source = \"flatten\" (the planarisation gives the target joints; see flatten.targets)",
    )?;
    let target_joints = d
        .target_joints
        .as_deref()
        .map(|p| ctx.resolve_path("deploy.target_joints", p))
        .transpose()?;
    if let Some(p) = &target_joints {
        inputs.push(p.clone());
    }
    // The flattened layout brings its target joints (the surface joints of the uv grid).
    let joint_weight = finite(
        ctx,
        "deploy.joint_weight",
        d.joint_weight
            .unwrap_or(if target_joints.is_some() || (flattened && attract) {
                DeployOptions::DEFAULT_JOINT_WEIGHT
            } else if optimise_default {
                OPTIMISER_JOINT_WEIGHT
            } else {
                0.0
            }),
    )?;
    check_joint_weight(joint_weight).map_err(|e| stage_refusal(ctx, e))?;
    Ok(Attraction {
        attraction_weight,
        pop_weight,
        target_joints,
        joint_weight,
    })
}

/// `ω_J` of the optimiser's deployed state (MATH.md §6.2, the authors' design optimisations).
const OPTIMISER_JOINT_WEIGHT: f64 = 0.1;

/// The Newton settings of the continuation steps and the final solve.
struct NewtonSettings {
    grad_tol: f64,
    grad_tol_final: f64,
    newton_iters_per_step: usize,
    newton_iters_final: usize,
}

/// `deploy.grad_tol[_final]` and `deploy.newton_iters_{per_step,final}` with the stage's
/// defaults and ranges (the final tolerance defaults to the per-step one).
fn newton_settings(ctx: &Ctx, d: &RawDeploy) -> Result<NewtonSettings, JobError> {
    let grad_tol = positive(
        ctx,
        "deploy.grad_tol",
        d.grad_tol.unwrap_or(DeployOptions::DEFAULT_GRAD_TOL),
    )?;
    let grad_tol_final = positive(
        ctx,
        "deploy.grad_tol_final",
        d.grad_tol_final.unwrap_or(grad_tol),
    )?;
    let newton_iters_per_step = count(
        ctx,
        "deploy.newton_iters_per_step",
        d.newton_iters_per_step
            .unwrap_or(DeployOptions::DEFAULT_NEWTON_ITERS_PER_STEP as i64),
        1,
        DeployOptions::MAX_NEWTON_ITERS as i64,
    )?;
    let newton_iters_final = count(
        ctx,
        "deploy.newton_iters_final",
        d.newton_iters_final
            .unwrap_or(DeployOptions::DEFAULT_NEWTON_ITERS_FINAL as i64),
        0,
        DeployOptions::MAX_NEWTON_ITERS as i64,
    )?;
    Ok(NewtonSettings {
        grad_tol,
        grad_tol_final,
        newton_iters_per_step,
        newton_iters_final,
    })
}
