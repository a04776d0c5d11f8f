//! The `[flatten]` section: the planarisation of the job's `[surface]` into the flat layout
//! (docs/design/MATH.md §9) — topology, grid, weights with their convention, seed, pinning,
//! iteration caps and what the later stages take from it.

use serde::Deserialize;

use super::check::{count, finite, required, Ctx};
use crate::job::error::JobError;
use crate::stages::flatten::{
    FlattenOptions, FlattenPin, FlattenTargets, FlattenTopology, FlattenWeights, WeightConvention,
};

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFlatten {
    pub topology: Option<String>,
    pub grid: Option<Vec<i64>>,
    pub weights: Option<String>,
    pub w_len: Option<f64>,
    pub w_alpha: Option<f64>,
    pub w_mean: Option<f64>,
    pub w_eq: Option<f64>,
    pub w_bnd: Option<f64>,
    pub w_flat: Option<f64>,
    pub factor_area: Option<f64>,
    pub seed: Option<i64>,
    pub pin: Option<String>,
    pub max_iterations: Option<i64>,
    pub ftol: Option<f64>,
    pub ftol_iters: Option<i64>,
    /// The old name of `ftol_iters` (accepted with a warning: `[optimise]` spells it
    /// `ftol_iters`).
    pub ftol_iterations: Option<i64>,
    pub interior_control_points: Option<i64>,
    pub angle_offset: Option<f64>,
    pub targets: Option<String>,
    pub cross_section: Option<super::RawCrossSection>,
}

/// `choice` must be one of `options` (the first is the default).
fn choose<T: Copy>(
    ctx: &Ctx,
    key: &str,
    value: Option<&str>,
    options: &[(&str, T)],
) -> Result<T, JobError> {
    let Some(value) = value else {
        return Ok(options[0].1);
    };
    options
        .iter()
        .find(|(name, _)| *name == value)
        .map(|(_, v)| *v)
        .ok_or_else(|| {
            let names: Vec<String> = options.iter().map(|(n, _)| format!("\"{n}\"")).collect();
            ctx.err(
                key,
                format!("expected {}, found \"{value}\"", names.join(" or ")),
            )
        })
}

/// Validates `[flatten]`; `seed` is the job's top-level seed (the default of `flatten.seed`).
pub(super) fn validate_flatten(
    ctx: &Ctx,
    f: &RawFlatten,
    seed: Option<i64>,
) -> Result<FlattenOptions, JobError> {
    let (topology, counts) = topology_and_grid(ctx, f)?;
    let mut options = FlattenOptions::new(topology, counts);
    read_weights(ctx, f, &mut options)?;
    read_solver_settings(ctx, f, seed, &mut options)?;
    options.interior_control_points = count(
        ctx,
        "flatten.interior_control_points",
        f.interior_control_points.unwrap_or(1),
        0,
        20,
    )?;
    options.angle_offset = finite(
        ctx,
        "flatten.angle_offset",
        f.angle_offset
            .unwrap_or(FlattenOptions::DEFAULT_ANGLE_OFFSET),
    )?;
    options.targets = choose(
        ctx,
        "flatten.targets",
        f.targets.as_deref(),
        &[
            ("planarised", FlattenTargets::Planarised),
            ("initial", FlattenTargets::Initial),
        ],
    )?;
    // The stage's own range checks (one home for each range).
    options
        .validate()
        .map_err(|e| ctx.err(&format!("flatten.{}", e.option), e.reason))?;
    Ok(options)
}

/// `flatten.topology` (required) and `flatten.grid` (two counts in range; a rhombus lattice
/// needs at least 3 × 3 points).
fn topology_and_grid(ctx: &Ctx, f: &RawFlatten) -> Result<(FlattenTopology, [usize; 2]), JobError> {
    let topology = choose(
        ctx,
        "flatten.topology",
        Some(required(
            ctx,
            "flatten.topology",
            f.topology.as_deref(),
            "\"square\" or \"rhombus\"",
        )?),
        &[
            ("square", FlattenTopology::Square),
            ("rhombus", FlattenTopology::Rhombus),
        ],
    )?;
    let grid = required(
        ctx,
        "flatten.grid",
        f.grid.as_ref(),
        "[n_u, n_v]: joints (square) or lattice points (rhombus) along u and v",
    )?;
    if grid.len() != 2 {
        return Err(ctx.err(
            "flatten.grid",
            format!(
                "expected two counts [n_u, n_v], found {} values",
                grid.len()
            ),
        ));
    }
    let mut counts = [0usize; 2];
    for (i, &n) in grid.iter().enumerate() {
        counts[i] = count(
            ctx,
            &format!("flatten.grid[{i}]"),
            n,
            FlattenOptions::MIN_GRID as i64,
            FlattenOptions::MAX_GRID as i64,
        )?;
    }
    if topology == FlattenTopology::Rhombus && counts.iter().any(|&n| n < 3) {
        return Err(ctx.err(
            "flatten.grid",
            format!(
                "the rhombus topology needs at least 3 × 3 lattice points (found {} × {}): smaller lattices leave no cell",
                counts[0], counts[1]
            ),
        ));
    }
    Ok((topology, counts))
}

/// A weight: finite and ≥ 0, `default` when absent.
fn weight(ctx: &Ctx, key: &str, v: Option<f64>, default: f64) -> Result<f64, JobError> {
    let v = finite(ctx, key, v.unwrap_or(default))?;
    if v < 0.0 {
        return Err(ctx.err(key, format!("expected a weight ≥ 0, found {v}")));
    }
    Ok(v)
}

/// The weight convention, the term weights (the length term must be on) and the area factor.
fn read_weights(ctx: &Ctx, f: &RawFlatten, options: &mut FlattenOptions) -> Result<(), JobError> {
    options.convention = choose(
        ctx,
        "flatten.weights",
        f.weights.as_deref(),
        &[
            ("paper", WeightConvention::Paper),
            ("reference", WeightConvention::Reference),
        ],
    )?;
    let d = FlattenWeights::PAPER;
    options.weights = FlattenWeights {
        length: weight(ctx, "flatten.w_len", f.w_len, d.length)?,
        angle_spread: weight(ctx, "flatten.w_alpha", f.w_alpha, d.angle_spread)?,
        mean_push: weight(ctx, "flatten.w_mean", f.w_mean, d.mean_push)?,
        equilibrium: weight(ctx, "flatten.w_eq", f.w_eq, d.equilibrium)?,
        boundary: weight(ctx, "flatten.w_bnd", f.w_bnd, d.boundary)?,
        flat: weight(ctx, "flatten.w_flat", f.w_flat, d.flat)?,
    };
    if options.weights.length == 0.0 {
        return Err(ctx.err(
            "flatten.w_len",
            "the length term must be on (w_len > 0): without it the flat layout has no size",
        ));
    }
    options.factor_area = weight(
        ctx,
        "flatten.factor_area",
        f.factor_area,
        FlattenOptions::DEFAULT_FACTOR_AREA,
    )?;
    Ok(())
}

/// The seed (`flatten.seed`, else the job's), pinning and the optimiser's iteration caps and
/// objective-change test.
fn read_solver_settings(
    ctx: &Ctx,
    f: &RawFlatten,
    seed: Option<i64>,
    options: &mut FlattenOptions,
) -> Result<(), JobError> {
    let seed = f.seed.or(seed);
    if let Some(s) = seed {
        if s < 0 {
            return Err(ctx.err(
                "flatten.seed",
                format!("expected an integer ≥ 0, found {s}"),
            ));
        }
        options.seed = s as u64;
    }
    options.pin = choose(
        ctx,
        "flatten.pin",
        f.pin.as_deref(),
        &[("none", FlattenPin::None), ("highest", FlattenPin::Highest)],
    )?;
    options.max_iterations = count(
        ctx,
        "flatten.max_iterations",
        f.max_iterations
            .unwrap_or(FlattenOptions::DEFAULT_MAX_ITERATIONS as i64),
        1,
        FlattenOptions::MAX_ITERATIONS as i64,
    )?;
    if let Some(ftol) = f.ftol {
        let ftol = finite(ctx, "flatten.ftol", ftol)?;
        if ftol <= 0.0 {
            return Err(ctx.err(
                "flatten.ftol",
                format!("expected a positive number, found {ftol}"),
            ));
        }
        options.ftol = ftol;
    }
    let (key, value) = match (f.ftol_iters, f.ftol_iterations) {
        (Some(_), Some(_)) => {
            return Err(ctx.err(
                "flatten.ftol_iterations",
                "the old name of `flatten.ftol_iters`, which the section also sets: keep one",
            ))
        }
        (None, Some(v)) => {
            tracing::warn!(
                "{}: `flatten.ftol_iterations` is the old name of `flatten.ftol_iters` (as `[optimise]` spells it); it still works",
                ctx.file.display()
            );
            ("flatten.ftol_iterations", v)
        }
        (v, None) => (
            "flatten.ftol_iters",
            v.unwrap_or(FlattenOptions::DEFAULT_FTOL_ITERATIONS as i64),
        ),
    };
    options.ftol_iterations = count(ctx, key, value, 1, 1000)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use std::path::Path;

    use crate::job::manifest::parse_job;

    fn flatten_keys(keys: &str) -> Result<usize, String> {
        let text = format!(
            r#"name = "f"
[material]
young_modulus = 2100.0
poisson_ratio = 0.35
cross_section = {{ shape = "rectangle", width = 1.0, thickness = 0.2 }}
[surface]
path = "tests/data/saddle/surface_control_points.json.gz"
preprocess = "saddle"
[layout]
source = "flatten"
[flatten]
topology = "square"
grid = [7, 7]
{keys}
"#
        );
        parse_job(Path::new("f.toml"), &text)
            .map(|j| j.flatten.expect("a [flatten] section").ftol_iterations)
            .map_err(|e| e.to_string())
    }

    /// `ftol_iters` as `[optimise]` spells it; the old `ftol_iterations` still works; both at
    /// once is one clear error.
    #[test]
    fn ftol_iters_is_the_key_and_the_old_name_still_works() {
        assert_eq!(flatten_keys("ftol_iters = 7"), Ok(7));
        assert_eq!(flatten_keys("ftol_iterations = 8"), Ok(8));
        let e = flatten_keys("ftol_iters = 7\nftol_iterations = 8").unwrap_err();
        assert!(e.contains("key `flatten.ftol_iterations`"), "{e}");
        let e = flatten_keys("ftol_iters = 0").unwrap_err();
        assert!(e.contains("key `flatten.ftol_iters`"), "{e}");
    }
}
