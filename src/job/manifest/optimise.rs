//! The `[optimise]` section: the design optimisation's weights, target term, constraint,
//! design variables and stopping rules (docs/design/MATH.md §8, docs/jobs.md). The defaults and
//! ranges are the stage's own ([`OptimiseOptions`]); this file reads the keys, fills the stage's
//! options and maps the stage's refusal onto the key.

use std::path::PathBuf;

use serde::Deserialize;

use super::check::Ctx;
use super::deploy::{DeploySpec, RigidMode};
use crate::design::reduce::Symmetry;
use crate::job::error::JobError;
use crate::solve::options::OptionError;
use crate::stages::optimise::{BranchPolicy, FeatureJoints, OptimiseMethod, OptimiseOptions};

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
    /// Attraction weights of the stages before the last (which uses `deploy.attraction_weight`).
    pub attraction_schedule: Option<Vec<f64>>,
    pub min_step: Option<f64>,
    pub keep_trust_radius: Option<bool>,
    pub free_opening: Option<bool>,
    pub min_area: Option<f64>,
    /// `"tracked"`, `"guided"` or `"free"`.
    pub branch: Option<String>,
    pub branch_every: Option<i64>,
    /// `"lbfgs-al"` or `"sqp"`.
    pub method: Option<String>,
}

/// The `[optimise]` section.
#[derive(Clone, Debug, PartialEq)]
pub struct OptimiseSpec {
    /// Every key of the section on the stage's options (the stage's defaults for the keys not
    /// given), with the `[deploy]` settings the optimiser's attraction and re-solves take.
    pub options: OptimiseOptions,
    pub feature_joints: FeatureJoints,
    /// A linkage JSON whose joints are the target joints; `None` = the closest points on the
    /// target surface of the initial deployed joints.
    pub target_joints: Option<PathBuf>,
    /// Also open the optimised design freely (no pull onto the target) and report where it
    /// lands (attracted deployments only).
    pub free_opening: bool,
}

/// The job key of a design-optimisation option the stage refused: the optimiser's attraction
/// and re-solve tolerance come from `[deploy]`, the target mesh from the layout or surface,
/// everything else from `[optimise]`.
pub fn option_key(option: &str) -> String {
    match option {
        "attraction_weight" | "joint_weight" | "grad_tol" => format!("deploy.{option}"),
        "target surface" => "layout.path".into(),
        "optimise" => "optimise".into(),
        name => format!("optimise.{name}"),
    }
}

/// The job file's spelling of a symmetry (`"none"`, `"radial:N"`, `"mirror"`).
pub fn symmetry_name(symmetry: &Symmetry) -> String {
    match symmetry {
        Symmetry::None => "none".into(),
        Symmetry::Radial { order, .. } => format!("radial:{order}"),
        Symmetry::Mirror { .. } => "mirror".into(),
    }
}

/// A count as the stage's `usize`; the stage checks its range.
fn count(ctx: &Ctx, key: &str, v: Option<i64>, default: usize) -> Result<usize, JobError> {
    match v {
        None => Ok(default),
        Some(v) => usize::try_from(v)
            .map_err(|_| ctx.err(key, format!("expected an integer ≥ 0, found {v}"))),
    }
}

fn feature_joints(ctx: &Ctx, value: Option<&toml::Value>) -> Result<FeatureJoints, JobError> {
    Ok(match value {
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
    })
}

fn symmetry(ctx: &Ctx, value: Option<&str>) -> Result<Symmetry, JobError> {
    Ok(match value {
        None | Some("none") => Symmetry::None,
        Some("mirror") => Symmetry::Mirror {
            centre: None,
            direction: None,
        },
        Some(s) if s.starts_with("radial:") => match s["radial:".len()..].parse::<usize>() {
            Ok(order) if (2..=1000).contains(&order) => Symmetry::Radial {
                order,
                centre: None,
            },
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
    })
}

pub(super) fn validate_optimise(
    ctx: &Ctx,
    o: &RawOptimise,
    deploy: Option<&DeploySpec>,
    inputs: &mut Vec<PathBuf>,
) -> Result<OptimiseSpec, JobError> {
    let Some(deploy) = deploy else {
        return Err(ctx.err(
            "optimise",
            "the design optimisation needs a [deploy] section (the initial target angle and the deployment settings)",
        ));
    };
    let mut options = OptimiseOptions::default();
    let settings = &mut options.settings;
    let weights = &mut settings.weights;
    weights.target = o.w_t.unwrap_or(weights.target);
    weights.laplacian = o.w_ip.unwrap_or(weights.laplacian);
    weights.curvature = o.w_kappa.unwrap_or(weights.curvature);
    weights.rest_length = o.w_rl.unwrap_or(weights.rest_length);
    weights.flat_energy = o.gamma.unwrap_or(weights.flat_energy);
    settings.target_joint_weight = o
        .target_joint_weight
        .unwrap_or(settings.target_joint_weight);
    settings.feature_multiplier = o.feature_multiplier.unwrap_or(settings.feature_multiplier);
    settings.min_flat_angle = o.epsilon;
    settings.min_area = o.min_area;
    settings.symmetry = symmetry(ctx, o.symmetry.as_deref())?;
    settings.optimise_angle = o.optimise_angle.unwrap_or(settings.optimise_angle);
    settings.newton_iterations = count(
        ctx,
        "optimise.newton_iterations",
        o.newton_iterations,
        settings.newton_iterations,
    )?;
    // The optimiser's re-solves keep the deployment's tolerance and, for an attracted
    // deployment, its attraction (MATH.md §6.2, §8.8).
    settings.grad_tol = deploy.grad_tol;
    if deploy.rigid == RigidMode::Attract {
        settings.attraction_weight = deploy.attraction_weight;
        settings.attraction_joint_weight = deploy.joint_weight;
    }
    let optimiser = &mut options.optimiser;
    optimiser.max_iterations = count(
        ctx,
        "optimise.max_iterations",
        o.max_iterations,
        optimiser.max_iterations,
    )?;
    optimiser.ftol = o.ftol.unwrap_or(optimiser.ftol);
    optimiser.ftol_iters = count(
        ctx,
        "optimise.ftol_iters",
        o.ftol_iters,
        optimiser.ftol_iters,
    )?;
    optimiser.pgtol_relative = o.pgtol.unwrap_or(optimiser.pgtol_relative);
    optimiser.memory = count(
        ctx,
        "optimise.lbfgs_memory",
        o.lbfgs_memory,
        optimiser.memory,
    )?;
    optimiser.max_step = o.max_step.unwrap_or(optimiser.max_step);
    optimiser.min_step = o.min_step.unwrap_or(optimiser.min_step);
    optimiser.keep_trust_radius = o.keep_trust_radius.unwrap_or(optimiser.keep_trust_radius);
    if let Some(schedule) = &o.attraction_schedule {
        if deploy.rigid != RigidMode::Attract {
            return Err(ctx.err(
                "optimise.attraction_schedule",
                "a schedule of the deployed state's attraction needs deploy.rigid = \"attract\"",
            ));
        }
        options.attraction_schedule = schedule.clone();
    }
    options.checkpoint_every = count(
        ctx,
        "optimise.checkpoint_every",
        o.checkpoint_every,
        options.checkpoint_every,
    )?;
    if let Some(name) = &o.branch {
        options.branch = match name.as_str() {
            "tracked" => BranchPolicy::Tracked,
            "guided" => BranchPolicy::Guided,
            "free" => BranchPolicy::Free,
            other => {
                return Err(ctx.err(
                    "optimise.branch",
                    format!("expected \"tracked\", \"guided\" or \"free\", found {other:?}"),
                ))
            }
        };
    }
    if let Some(name) = &o.method {
        options.method = match name.as_str() {
            "lbfgs-al" => OptimiseMethod::LbfgsAugmentedLagrangian,
            "sqp" => OptimiseMethod::Sqp,
            other => {
                return Err(ctx.err(
                    "optimise.method",
                    format!("expected \"lbfgs-al\" or \"sqp\", found {other:?}"),
                ))
            }
        };
    }
    options.branch_every = count(
        ctx,
        "optimise.branch_every",
        o.branch_every,
        options.branch_every,
    )?;
    options
        .validate()
        .map_err(|e: OptionError| ctx.err(&option_key(e.option), e.reason))?;

    let target_joints = o
        .target_joints
        .as_deref()
        .map(|p| ctx.resolve_path("optimise.target_joints", p))
        .transpose()?;
    if let Some(p) = &target_joints {
        inputs.push(p.clone());
    }
    Ok(OptimiseSpec {
        options,
        feature_joints: feature_joints(ctx, o.feature_joints.as_ref())?,
        target_joints,
        free_opening: o.free_opening.unwrap_or(true),
    })
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use crate::job::manifest::parse_job;
    use crate::stages::optimise::{BranchPolicy, OptimiseMethod, OptimiseOptions};

    /// An inline curve network deployed to an angle, with `[optimise]` and `extra` keys.
    fn job(deploy: &str, optimise: &str) -> Result<super::OptimiseSpec, String> {
        let text = format!(
            r#"name = "small"
[material]
young_modulus = 2100.0
poisson_ratio = 0.35
cross_section = {{ shape = "rectangle", width = 1.0, thickness = 0.2 }}
[layout]
source = "curves"
joints = [[0.0, 0.0], [10.0, 0.0], [3.0, 8.0], [13.0, 8.0]]
curves = [[0, 1], [2, 3], [0, 2], [1, 3]]
families = ["A", "A", "B", "B"]
interior_control_points = 1
[deploy]
target_angle = 1.2
{deploy}
[optimise]
{optimise}
"#
        );
        parse_job(Path::new("small.toml"), &text)
            .map(|j| j.optimise.expect("an [optimise] section"))
            .map_err(|e| e.to_string())
    }

    /// A job file without optimise keys and a library caller of `stages::optimise` get the same
    /// optimiser: the stage's defaults are the manifest's.
    #[test]
    fn an_empty_section_gives_the_stage_defaults() {
        let spec = job("", "").unwrap();
        assert_eq!(spec.options, OptimiseOptions::default());
        assert_eq!(spec.options.optimiser.memory, 60);
        assert_eq!(spec.options.optimiser.pgtol_relative, 1e-3);
        assert_eq!(spec.options.optimiser.max_iterations, 5000);
    }

    /// Every key lands on its field of the stage's options; the attracted deployment's weights
    /// and tolerance become the optimiser's.
    #[test]
    fn keys_land_on_the_stage_options() {
        let spec = job(
            "rigid = \"attract\"\nattraction_weight = 2e-3\njoint_weight = 0.25\ngrad_tol = 3e-6",
            "w_T = 5.0\nw_ip = 6.0\nw_kappa = 7.0\nw_rl = 8.0\ngamma = 0.5\n\
             target_joint_weight = 0.3\nfeature_multiplier = 2.0\nepsilon = 0.2\n\
             symmetry = \"radial:3\"\noptimise_angle = false\nmax_iterations = 11\nftol = 1e-7\n\
             ftol_iters = 4\npgtol = 0.01\nnewton_iterations = 12\nlbfgs_memory = 13\n\
             max_step = 0.5\ncheckpoint_every = 14\nmin_step = 1e-9\nkeep_trust_radius = true\n\
             attraction_schedule = [0.1, 0.01]\nfree_opening = false\nmin_area = 0.05\n\
             branch = \"free\"\nbranch_every = 7",
        )
        .unwrap();
        let o = &spec.options;
        let w = &o.settings.weights;
        assert_eq!(
            [
                w.target,
                w.laplacian,
                w.curvature,
                w.rest_length,
                w.flat_energy
            ],
            [5.0, 6.0, 7.0, 8.0, 0.5]
        );
        assert_eq!(o.settings.target_joint_weight, 0.3);
        assert_eq!(o.settings.feature_multiplier, 2.0);
        assert_eq!(o.settings.min_flat_angle, Some(0.2));
        assert_eq!(super::symmetry_name(&o.settings.symmetry), "radial:3");
        assert!(!o.settings.optimise_angle);
        assert_eq!(o.settings.newton_iterations, 12);
        assert_eq!(o.settings.attraction_weight, 2e-3);
        assert_eq!(o.settings.attraction_joint_weight, 0.25);
        assert_eq!(o.settings.grad_tol, 3e-6);
        let opt = &o.optimiser;
        assert_eq!(
            (opt.max_iterations, opt.ftol_iters, opt.memory),
            (11, 4, 13)
        );
        assert_eq!(
            (opt.ftol, opt.pgtol_relative, opt.max_step),
            (1e-7, 0.01, 0.5)
        );
        assert_eq!(o.checkpoint_every, 14);
        assert_eq!((opt.min_step, opt.keep_trust_radius), (1e-9, true));
        assert_eq!(o.attraction_schedule, vec![0.1, 0.01]);
        assert_eq!(o.stage_weights(), vec![0.1, 0.01, 2e-3]);
        assert!(!spec.free_opening);
        assert_eq!(o.settings.min_area, Some(0.05));
        assert_eq!((o.branch, o.branch_every), (BranchPolicy::Free, 7));
        assert_eq!(o.method, OptimiseMethod::LbfgsAugmentedLagrangian);
        let sqp = job("", "method = \"sqp\"").unwrap();
        assert_eq!(sqp.options.method, OptimiseMethod::Sqp);
    }

    /// A job with `[optimise]` and no `deploy.rigid` attracts, with the optimiser's attraction
    /// (w_a = 1e−4, ω_J = 0.1) and the pop onto the target; an explicit pin stays pinned.
    #[test]
    fn an_optimisation_attracts_and_pulls_by_default() {
        use crate::job::manifest::RigidMode;
        let text = |rigid: &str| {
            format!(
                "name = \"d\"\n[material]\nyoung_modulus = 2100.0\npoisson_ratio = 0.35\n\
                 cross_section = {{ shape = \"rectangle\", width = 1.0, thickness = 0.2 }}\n\
                 [layout]\nsource = \"curves\"\njoints = [[0.0, 0.0], [10.0, 0.0], [3.0, 8.0], [13.0, 8.0]]\n\
                 curves = [[0, 1], [2, 3], [0, 2], [1, 3]]\nfamilies = [\"A\", \"A\", \"B\", \"B\"]\n\
                 interior_control_points = 1\n[deploy]\ntarget_angle = 1.2\n{rigid}\n[optimise]\n"
            )
        };
        let d = parse_job(Path::new("d.toml"), &text(""))
            .unwrap()
            .deploy
            .unwrap();
        assert_eq!(d.rigid, RigidMode::Attract);
        assert_eq!(d.pop_weight, Some(1.0));
        assert_eq!((d.attraction_weight, d.joint_weight), (1e-4, 0.1));
        let pinned = parse_job(Path::new("d.toml"), &text("rigid = \"pin-central-joint\""))
            .unwrap()
            .deploy
            .unwrap();
        assert_eq!(pinned.rigid, RigidMode::PinCentralJoint);
        assert_eq!(pinned.pop_weight, None);
    }

    /// The stage's ranges are the manifest's, reported on the key (once, in the stage's words).
    #[test]
    fn the_stage_ranges_are_reported_on_the_key() {
        for (keys, key, message) in [
            (
                "lbfgs_memory = 0",
                "optimise.lbfgs_memory",
                "expected an integer from 1 to 1000, found 0",
            ),
            (
                "lbfgs_memory = -2",
                "optimise.lbfgs_memory",
                "expected an integer ≥ 0, found -2",
            ),
            (
                "gamma = 2.0",
                "optimise.gamma",
                "expected a weight in [0, 1], found 2",
            ),
            (
                "w_T = -1.0",
                "optimise.w_T",
                "expected a number ≥ 0, found -1",
            ),
            (
                "newton_iterations = 0",
                "optimise.newton_iterations",
                "expected an integer from 1 to 1000000, found 0",
            ),
            (
                "checkpoint_every = 0",
                "optimise.checkpoint_every",
                "expected an integer from 1 to 1000000, found 0",
            ),
            (
                "max_iterations = 20000000",
                "optimise.max_iterations",
                "expected an integer from 0 to 10000000, found 20000000",
            ),
        ] {
            let e = job("", keys).unwrap_err();
            assert!(
                e.contains(&format!("key `{key}`: {message}")),
                "{keys}: {e}"
            );
        }
        let e = job("grad_tol = -1.0", "").unwrap_err();
        assert!(e.contains("key `deploy.grad_tol`"), "{e}");
        let e = job("rigid = \"attract\"", "attraction_schedule = [0.1, -1.0]").unwrap_err();
        assert!(
            e.contains("key `optimise.attraction_schedule`: expected positive finite weights, found -1 at position 2"),
            "{e}"
        );
        let e = job(
            "rigid = \"pin-central-joint\"",
            "attraction_schedule = [0.1]",
        )
        .unwrap_err();
        assert!(
            e.contains("key `optimise.attraction_schedule`") && e.contains("rigid = \"attract\""),
            "{e}"
        );
        let e = job("", "min_step = 2.0").unwrap_err();
        assert!(e.contains("key `optimise.min_step`"), "{e}");
        let e = job("", "branch = \"tracker\"").unwrap_err();
        assert!(
            e.contains(
                r#"key `optimise.branch`: expected "tracked", "guided" or "free", found "tracker""#
            ),
            "{e}"
        );
        let e = job("", "method = \"newton\"").unwrap_err();
        assert!(e.contains("key `optimise.method`"), "{e}");
        let e = job("", "branch_every = 0").unwrap_err();
        assert!(e.contains("key `optimise.branch_every`"), "{e}");
        let e = job("", "method = \"sqp\"\nbranch = \"guided\"").unwrap_err();
        assert!(e.contains("key `optimise.branch`"), "{e}");
    }
}
