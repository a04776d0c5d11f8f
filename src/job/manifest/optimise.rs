//! The `[optimise]` section: the design optimisation's weights, target term, constraint,
//! design variables and stopping rules (docs/design/MATH.md §8, docs/jobs.md).

use std::path::PathBuf;

use serde::Deserialize;

use super::check::{count, finite, positive, Ctx};
use crate::design::optimise::DesignSettings;
use crate::job::error::JobError;
use crate::solve::optimize::OptimizerOptions;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawOptimise {
    #[serde(rename = "w_T")]
    pub w_t: Option<f64>,
    pub w_ip: Option<f64>,
    pub w_kappa: Option<f64>,
    pub w_rl: Option<f64>,
    pub gamma: Option<f64>,
    pub target_joint_weight: Option<f64>,
    pub feature_multiplier: Option<f64>,
    /// `"none"`, `"boundary"` or a list of joint indices.
    pub feature_joints: Option<toml::Value>,
    pub target_joints: Option<String>,
    pub epsilon: Option<f64>,
    pub symmetry: Option<String>,
    pub optimise_angle: Option<bool>,
    pub max_iterations: Option<i64>,
    pub ftol: Option<f64>,
    pub ftol_iters: Option<i64>,
    pub pgtol: Option<f64>,
    pub newton_iterations: Option<i64>,
    pub lbfgs_memory: Option<i64>,
    pub max_step: Option<f64>,
    pub checkpoint_every: Option<i64>,
}

/// Which joints the target term weighs by `feature_multiplier`.
#[derive(Clone, Debug, PartialEq)]
pub enum FeatureJoints {
    None,
    /// Joints of valence ≤ 3 (the boundary of a grid-like layout).
    Boundary,
    List(Vec<usize>),
}

/// The symmetry imposed on the design.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SymmetrySpec {
    None,
    /// N-fold rotation about the joints' centroid.
    Radial(usize),
    /// Reflection about the horizontal line through the joints' centroid.
    Mirror,
}

/// The `[optimise]` section.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimiseSpec {
    pub w_t: f64,
    pub w_ip: f64,
    pub w_kappa: f64,
    pub w_rl: f64,
    pub gamma: f64,
    /// `ω_J` of the target term.
    pub target_joint_weight: f64,
    /// `μ`.
    pub feature_multiplier: f64,
    pub feature_joints: FeatureJoints,
    /// A linkage JSON whose joints are the target joints; `None` = the closest points on the
    /// target surface of the initial deployed joints.
    pub target_joints: Option<PathBuf>,
    /// Flat soft-minimum angle bound (rad); `None` = no constraint.
    pub epsilon: Option<f64>,
    pub symmetry: SymmetrySpec,
    pub optimise_angle: bool,
    pub max_iterations: usize,
    pub ftol: f64,
    pub ftol_iters: usize,
    /// Projected-gradient tolerance relative to the initial one.
    pub pgtol: f64,
    /// Newton iteration cap of every equilibrium re-solve.
    pub newton_iterations: usize,
    /// Curvature pairs the outer L-BFGS keeps.
    pub lbfgs_memory: usize,
    /// Largest length of a search direction in the design variables (∞: none).
    pub max_step: f64,
    /// Outer iterations between checkpoints.
    pub checkpoint_every: usize,
}

impl OptimiseSpec {
    /// Weights of the authors' set-up object when none are given are not what a user wants
    /// (w_κ = w_rl = 1); our defaults are the torus example's (MATH.md §8.10).
    pub const DEFAULT_W_T: f64 = 1e4;
    pub const DEFAULT_W_IP: f64 = 1e3;
    pub const DEFAULT_W_KAPPA: f64 = 9e-3;
    pub const DEFAULT_MAX_ITERATIONS: i64 = 5000;
    pub const DEFAULT_FTOL: f64 = 1e-5;
    pub const DEFAULT_FTOL_ITERS: i64 = 3;
    /// 1e−3 of the initial projected gradient (MATH.md §8.9 suggests 1e−2). Measured: with 1e−2
    /// the torus stops after 141 iterations at Tgt. Fit. 21.6 % and dome02 at J = 57.7 %, both
    /// while J still falls; 1e−3 gives 12.7 % (559 iterations) and 48.5 % (with an L-BFGS
    /// memory of 10; with the default 60 the torus converges by 1e−3 after 283–287 iterations).
    pub const DEFAULT_PGTOL: f64 = 1e-3;
    pub const DEFAULT_CHECKPOINT_EVERY: i64 = 10;
    /// Measured (docs/validation.md): 10 → 30 → 60 pairs take the torus from 559 to 396 to 287
    /// iterations and dome02 from 157 to 84 to 62, to the same optimum; the memory's O(m·n) cost
    /// per iteration is nothing beside one equilibrium re-solve.
    pub const DEFAULT_LBFGS_MEMORY: i64 = 60;
}

fn non_negative(ctx: &Ctx, key: &str, v: f64) -> Result<f64, JobError> {
    let v = finite(ctx, key, v)?;
    if v >= 0.0 {
        Ok(v)
    } else {
        Err(ctx.err(key, format!("expected a number ≥ 0, found {v}")))
    }
}

fn unit(ctx: &Ctx, key: &str, v: f64) -> Result<f64, JobError> {
    let v = finite(ctx, key, v)?;
    if (0.0..=1.0).contains(&v) {
        Ok(v)
    } else {
        Err(ctx.err(key, format!("expected a weight in [0, 1], found {v}")))
    }
}

pub(super) fn validate_optimise(
    ctx: &Ctx,
    o: &RawOptimise,
    has_deploy: bool,
    inputs: &mut Vec<PathBuf>,
) -> Result<OptimiseSpec, JobError> {
    if !has_deploy {
        return Err(ctx.err(
            "optimise",
            "the design optimisation needs a [deploy] section (the initial target angle and the deployment settings)",
        ));
    }
    let w_t = non_negative(
        ctx,
        "optimise.w_T",
        o.w_t.unwrap_or(OptimiseSpec::DEFAULT_W_T),
    )?;
    let w_ip = non_negative(
        ctx,
        "optimise.w_ip",
        o.w_ip.unwrap_or(OptimiseSpec::DEFAULT_W_IP),
    )?;
    let w_kappa = non_negative(
        ctx,
        "optimise.w_kappa",
        o.w_kappa.unwrap_or(OptimiseSpec::DEFAULT_W_KAPPA),
    )?;
    let w_rl = non_negative(ctx, "optimise.w_rl", o.w_rl.unwrap_or(0.0))?;
    let gamma = unit(ctx, "optimise.gamma", o.gamma.unwrap_or(0.0))?;
    let target_joint_weight = unit(
        ctx,
        "optimise.target_joint_weight",
        o.target_joint_weight
            .unwrap_or(DesignSettings::DEFAULT_TARGET_JOINT_WEIGHT),
    )?;
    let feature_multiplier = non_negative(
        ctx,
        "optimise.feature_multiplier",
        o.feature_multiplier.unwrap_or(1.0),
    )?;
    let feature_joints = match &o.feature_joints {
        None => FeatureJoints::None,
        Some(toml::Value::String(s)) if s == "none" => FeatureJoints::None,
        Some(toml::Value::String(s)) if s == "boundary" => FeatureJoints::Boundary,
        Some(toml::Value::Array(items)) => {
            let mut list = Vec::with_capacity(items.len());
            for (i, item) in items.iter().enumerate() {
                match item.as_integer() {
                    Some(j) if j >= 0 => list.push(j as usize),
                    _ => {
                        return Err(ctx.err(
                            &format!("optimise.feature_joints[{i}]"),
                            format!("expected a joint index (an integer ≥ 0), found {item}"),
                        ))
                    }
                }
            }
            FeatureJoints::List(list)
        }
        Some(other) => {
            return Err(ctx.err(
                "optimise.feature_joints",
                format!(
                    "expected \"none\", \"boundary\" or a list of joint indices, found {other}"
                ),
            ))
        }
    };
    let target_joints = o
        .target_joints
        .as_deref()
        .map(|p| ctx.resolve_path("optimise.target_joints", p))
        .transpose()?;
    if let Some(p) = &target_joints {
        inputs.push(p.clone());
    }
    let epsilon = o
        .epsilon
        .map(|e| {
            let e = finite(ctx, "optimise.epsilon", e)?;
            if e < std::f64::consts::PI {
                Ok(e)
            } else {
                Err(ctx.err(
                    "optimise.epsilon",
                    format!("expected an angle below π (rad), found {e}"),
                ))
            }
        })
        .transpose()?;
    let symmetry = match o.symmetry.as_deref() {
        None | Some("none") => SymmetrySpec::None,
        Some("mirror") => SymmetrySpec::Mirror,
        Some(s) if s.starts_with("radial:") => match s["radial:".len()..].parse::<usize>() {
            Ok(n) if (2..=1000).contains(&n) => SymmetrySpec::Radial(n),
            _ => {
                return Err(ctx.err(
                    "optimise.symmetry",
                    format!("expected \"radial:N\" with an order N from 2 to 1000, found \"{s}\""),
                ))
            }
        },
        Some(other) => {
            return Err(ctx.err(
                "optimise.symmetry",
                format!("expected \"none\", \"radial:N\" or \"mirror\", found \"{other}\""),
            ))
        }
    };
    let max_iterations = count(
        ctx,
        "optimise.max_iterations",
        o.max_iterations
            .unwrap_or(OptimiseSpec::DEFAULT_MAX_ITERATIONS),
        0,
        10_000_000,
    )?;
    let ftol = non_negative(
        ctx,
        "optimise.ftol",
        o.ftol.unwrap_or(OptimiseSpec::DEFAULT_FTOL),
    )?;
    let ftol_iters = count(
        ctx,
        "optimise.ftol_iters",
        o.ftol_iters.unwrap_or(OptimiseSpec::DEFAULT_FTOL_ITERS),
        1,
        1_000_000,
    )?;
    let pgtol = finite(
        ctx,
        "optimise.pgtol",
        o.pgtol.unwrap_or(OptimiseSpec::DEFAULT_PGTOL),
    )?;
    if !(0.0..1.0).contains(&pgtol) {
        return Err(ctx.err(
            "optimise.pgtol",
            format!(
                "expected a fraction of the initial projected gradient in [0, 1), found {pgtol}"
            ),
        ));
    }
    let newton_iterations = count(
        ctx,
        "optimise.newton_iterations",
        o.newton_iterations
            .unwrap_or(DesignSettings::DEFAULT_NEWTON_ITERATIONS as i64),
        1,
        1_000_000,
    )?;
    let lbfgs_memory = count(
        ctx,
        "optimise.lbfgs_memory",
        o.lbfgs_memory.unwrap_or(OptimiseSpec::DEFAULT_LBFGS_MEMORY),
        1,
        1000,
    )?;
    let max_step = match o.max_step {
        None => f64::INFINITY,
        Some(v) => positive(ctx, "optimise.max_step", v)?,
    };
    let checkpoint_every = count(
        ctx,
        "optimise.checkpoint_every",
        o.checkpoint_every
            .unwrap_or(OptimiseSpec::DEFAULT_CHECKPOINT_EVERY),
        1,
        1_000_000,
    )?;
    // The outer optimiser's own checks; the values above are already in range, so this only
    // guards against a future option the manifest does not check itself.
    let options = OptimizerOptions {
        max_iterations,
        ftol,
        ftol_iters,
        pgtol_relative: pgtol,
        memory: lbfgs_memory,
        max_step,
        ..OptimizerOptions::default()
    };
    options
        .validate()
        .map_err(|e| ctx.err("optimise", e.to_string()))?;
    Ok(OptimiseSpec {
        w_t,
        w_ip,
        w_kappa,
        w_rl,
        gamma,
        target_joint_weight,
        feature_multiplier,
        feature_joints,
        target_joints,
        epsilon,
        symmetry,
        optimise_angle: o.optimise_angle.unwrap_or(true),
        max_iterations,
        ftol,
        ftol_iters,
        pgtol,
        newton_iterations,
        lbfgs_memory,
        max_step,
        checkpoint_every,
    })
}
