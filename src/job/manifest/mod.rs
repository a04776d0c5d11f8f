//! The TOML job manifest: raw serde structures (every key documented in docs/jobs.md), parsing
//! with precise locations, and validation into the typed [`Job`].
//!
//! Raw structures use flat optional fields plus `deny_unknown_fields` rather than serde-tagged
//! enums: tagged enums buffer their content and lose the source spans, and we want every error
//! to name its line and column.
//!
//! Each section has its own file with its raw structure, its typed spec and its validator;
//! `check` holds the shared location and value checks. `validate` only fixes the order in
//! which the sections are checked, which decides the error a job with several problems reports.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use self::check::Ctx;
use self::cut::validate_cut;
use self::deploy::validate_deploy;
use self::flatten::validate_flatten;
use self::layout::validate_layout;
use self::material::{check_material_use, validate_material};
use self::optimise::validate_optimise;
use self::output::validate_output;
use self::stress::validate_stress;
use self::surface::validate_surface;
use super::error::{line_col, JobError};

mod check;
mod cut;
mod deploy;
mod flatten;
mod layout;
mod material;
mod optimise;
mod output;
mod overrides;
mod stress;
mod surface;
mod sweep;

pub use self::cut::{CutSpec, RawCut};
pub use self::deploy::{DeploySpec, PredictionMode, RawDeploy, RigidMode};
pub use self::flatten::RawFlatten;
pub use self::layout::{LayoutSource, LayoutSpec, MobiusSpec, RawLayout, RawMobius};
pub use self::material::{RawCrossSection, RawMaterial};
pub use self::optimise::{option_key, symmetry_name, OptimiseSpec, RawOptimise};
pub use self::output::{OutputSpec, RawOutput};
pub use self::overrides::{parse_jobs_with, KeyOverride};
pub use self::stress::{RawStress, StressSpec, StressState};
pub use self::surface::{RawSurface, SurfaceGenerator, SurfaceNet, SurfaceSpec};
pub use self::sweep::{load_jobs, parse_jobs, SweepPoint, SweptValue};
/// Defined in the rod layer (the exporters use it too); re-exported for the job's users.
pub use crate::rod::material::MaterialSpec;

// ---------------------------------------------------------------------------------------------
// Raw file structure
// ---------------------------------------------------------------------------------------------

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawJob {
    pub name: Option<String>,
    pub description: Option<String>,
    pub units: Option<String>,
    pub seed: Option<i64>,
    pub material: Option<RawMaterial>,
    pub layout: Option<RawLayout>,
    pub surface: Option<RawSurface>,
    pub flatten: Option<RawFlatten>,
    pub deploy: Option<RawDeploy>,
    pub optimise: Option<RawOptimise>,
    pub stress: Option<RawStress>,
    pub cut: Option<RawCut>,
    pub output: Option<RawOutput>,
}

// ---------------------------------------------------------------------------------------------
// Typed, validated job
// ---------------------------------------------------------------------------------------------

/// Length unit declared by the job; the numbers in the job and its inputs are in this unit.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum LengthUnit {
    Mm,
    Cm,
    M,
}

impl LengthUnit {
    /// Millimetres per unit (fabrication exports are in mm).
    pub fn to_mm(self) -> f64 {
        match self {
            LengthUnit::Mm => 1.0,
            LengthUnit::Cm => 10.0,
            LengthUnit::M => 1000.0,
        }
    }

    pub fn name(self) -> &'static str {
        match self {
            LengthUnit::Mm => "mm",
            LengthUnit::Cm => "cm",
            LengthUnit::M => "m",
        }
    }
}

/// A validated job, ready for the pipeline.
#[derive(Clone, Debug, PartialEq)]
pub struct Job {
    pub file: PathBuf,
    pub name: String,
    pub description: Option<String>,
    pub units: LengthUnit,
    pub material: Option<MaterialSpec>,
    pub layout: LayoutSpec,
    pub surface: Option<SurfaceSpec>,
    /// The planarisation of `[flatten]` (with `layout.source = "flatten"`).
    pub flatten: Option<crate::stages::flatten::FlattenOptions>,
    /// `flatten.cross_section`: the section the planarisation's equilibrium term assumes, when
    /// it is not the material's (so that jobs differing only in their section share a layout).
    pub flatten_cross_section: Option<crate::rod::section::SectionShape>,
    pub deploy: Option<DeploySpec>,
    pub optimise: Option<OptimiseSpec>,
    pub stress: Option<StressSpec>,
    pub cut: CutSpec,
    pub output: OutputSpec,
    /// Files the job reads besides its own text (their contents enter the job hash).
    pub inputs: Vec<PathBuf>,
    /// The job's text: the file's, or for a sweep variant the file's with its values put in
    /// (written to the results as job.toml; it enters the job hash).
    pub text: String,
    /// For a variant of a `[sweep]`: the sweep's name and the variant's values.
    pub sweep: Option<SweepPoint>,
}

impl Job {
    /// `FILE:LINE:COL` of a dotted key in the job file as it stands on disk (the key's line, or
    /// its section's when the key is not written), for a problem found after parsing; the file
    /// alone when it cannot be read. The file, not `text`: a sweep variant's or an overridden
    /// job's text is rebuilt, and its lines are not the file's.
    pub fn place_of(&self, key: &str) -> String {
        let location = std::fs::read_to_string(&self.file).ok().and_then(|text| {
            Ctx {
                file: &self.file,
                text: &text,
            }
            .locate(key)
        });
        match location {
            Some((line, col)) => format!("{}:{line}:{col}", self.file.display()),
            None => self.file.display().to_string(),
        }
    }

    /// `FILE:LINE:COL: key `KEY`` for an error about one key found after parsing.
    pub fn at_key(&self, key: &str) -> String {
        format!("{}: key `{key}`", self.place_of(key))
    }

    /// `FILE:LINE:COL: keys `A`, `B`, …` for an error about several keys of one section, placed
    /// at the first of them.
    pub fn at_keys(&self, keys: &[&str]) -> String {
        let listed: Vec<String> = keys.iter().map(|k| format!("`{k}`")).collect();
        format!(
            "{}: keys {}",
            self.place_of(keys.first().copied().unwrap_or("")),
            listed.join(", ")
        )
    }
}

// ---------------------------------------------------------------------------------------------
// Parsing
// ---------------------------------------------------------------------------------------------

/// Parses and validates a job from its text; `file` names it in errors and anchors relative paths.
/// The text holds one job: a file with a `[sweep]` goes through [`parse_jobs`].
pub fn parse_job(file: &Path, text: &str) -> Result<Job, JobError> {
    let ctx = Ctx { file, text };
    let raw: RawJob = toml::from_str(text).map_err(|e| {
        let mut err = JobError::new(file, e.message().to_string());
        if let Some(span) = e.span() {
            err.location = Some(line_col(text, span.start));
            // serde's errors do not say which key they are about: find it from the span (for
            // an unknown field, the span is that key's).
            err.key = ctx.key_at(span.start).or_else(|| {
                // A document with a key given twice does not parse, so it has no keys to walk;
                // the span is then that key itself.
                if !e.message().contains("duplicate key") {
                    return None;
                }
                let token = text
                    .get(span.clone())?
                    .trim()
                    .trim_matches(['[', ']', '"', '\'']);
                (!token.is_empty() && !token.contains('\n')).then(|| token.to_string())
            });
        }
        err
    })?;
    validate(&ctx, raw).map_err(|mut e| {
        if e.location.is_none() {
            if let Some(key) = &e.key {
                e.location = ctx.locate(key);
            }
        }
        e
    })
}

// ---------------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------------

/// Validates the sections in a fixed order (the first failing check is the error reported).
fn validate(ctx: &Ctx, raw: RawJob) -> Result<Job, JobError> {
    let stem = ctx
        .file
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("job")
        .to_string();
    let name = raw.name.clone().unwrap_or(stem);
    validate_name(ctx, &name)?;
    let units = validate_units(ctx, raw.units.as_deref())?;
    validate_seed(ctx, raw.seed)?;

    let material = raw
        .material
        .as_ref()
        .map(|m| validate_material(ctx, m))
        .transpose()?;

    let raw_layout = raw.layout.as_ref().ok_or_else(|| {
        ctx.err(
            "layout",
            "missing [layout] section; expected source = \"reference\" | \"curves\" | \"grid\" | \"rhombus\" | \"radial\" | \"flatten\"",
        )
    })?;
    let mut inputs = Vec::new();
    let layout = validate_layout(ctx, raw_layout, &mut inputs)?;
    let flattened = layout.source == LayoutSource::Flatten;

    let deploy = raw
        .deploy
        .as_ref()
        .map(|d| {
            validate_deploy(
                ctx,
                d,
                raw.optimise.is_some(),
                flattened,
                raw.seed,
                &mut inputs,
            )
        })
        .transpose()?;

    check_material_use(ctx, material.as_ref(), &layout)?;

    let surface = raw
        .surface
        .as_ref()
        .map(|s| validate_surface(ctx, s, units, flattened, &mut inputs))
        .transpose()?;

    let flatten_cross_section = match (&raw.flatten, flattened) {
        (Some(f), true) => match &f.cross_section {
            Some(_) if raw.material.is_none() => {
                return Err(ctx.err(
                    "flatten.cross_section",
                    "needs a [material] section (its moduli go with the section)",
                ))
            }
            Some(cs) => Some(material::validate_cross_section(
                ctx,
                "flatten.cross_section",
                cs,
            )?),
            None => None,
        },
        _ => None,
    };
    let flatten = match (&raw.flatten, flattened) {
        (Some(f), true) => Some(validate_flatten(ctx, f, raw.seed)?),
        (None, true) => {
            return Err(ctx.err(
                "flatten",
                "layout.source = \"flatten\" needs a [flatten] section (at least `topology` and `grid`)",
            ))
        }
        (Some(_), false) => {
            return Err(ctx.err(
                "flatten",
                "a [flatten] section needs layout.source = \"flatten\" (the planarised layout is the job's layout)",
            ))
        }
        (None, false) => None,
    };
    if flattened && surface.is_none() {
        return Err(ctx.err(
            "surface",
            "layout.source = \"flatten\" needs a [surface] section: the target surface to flatten",
        ));
    }

    let optimise = raw
        .optimise
        .as_ref()
        .map(|o| validate_optimise(ctx, o, deploy.as_ref(), &mut inputs))
        .transpose()?;
    if optimise.is_some() {
        check_optimisable_layout(ctx, &layout)?;
    }

    let stress = raw
        .stress
        .as_ref()
        .map(|st| validate_stress(ctx, st, deploy.is_some()))
        .transpose()?;

    let output = validate_output(ctx, raw.output.as_ref(), raw.cut.is_some())?;

    let cut = raw
        .cut
        .as_ref()
        .map(|c| validate_cut(ctx, c))
        .transpose()?
        .unwrap_or_default();

    Ok(Job {
        file: ctx.file.to_path_buf(),
        name,
        description: raw.description,
        units,
        material,
        layout,
        surface,
        flatten,
        flatten_cross_section,
        deploy,
        optimise,
        stress,
        cut,
        output,
        inputs,
        text: ctx.text.to_string(),
        sweep: None,
    })
}

/// The design optimisation differentiates the spline design's rest state `p(q)`: it needs
/// design variables and the reference rest mode.
fn check_optimisable_layout(ctx: &Ctx, layout: &LayoutSpec) -> Result<(), JobError> {
    if let LayoutSource::Reference { fit: None, .. } = &layout.source {
        return Err(ctx.err(
            "layout.source",
            "the design optimisation needs spline design variables; a stored linkage has none: add design = \"fit\" to [layout] to fit them",
        ));
    }
    if layout.clean_rest_state {
        return Err(ctx.err(
            "layout.rest_state",
            "the design optimisation differentiates the design's rest state p(q); use rest_state = \"reference\" with [optimise]",
        ));
    }
    Ok(())
}

fn validate_units(ctx: &Ctx, units: Option<&str>) -> Result<LengthUnit, JobError> {
    Ok(match units {
        None => LengthUnit::Cm,
        Some(name) => parse_length_unit(ctx, "units", name)?,
    })
}

/// A length unit by its name, for the key `key`.
fn parse_length_unit(ctx: &Ctx, key: &str, name: &str) -> Result<LengthUnit, JobError> {
    Ok(match name {
        "cm" => LengthUnit::Cm,
        "mm" => LengthUnit::Mm,
        "m" => LengthUnit::M,
        other => {
            return Err(ctx.err(
                key,
                format!("expected \"mm\", \"cm\" or \"m\", found \"{other}\""),
            ))
        }
    })
}

fn validate_seed(ctx: &Ctx, seed: Option<i64>) -> Result<(), JobError> {
    if let Some(seed) = seed {
        if seed < 0 {
            return Err(ctx.err("seed", format!("expected an integer ≥ 0, found {seed}")));
        }
    }
    Ok(())
}

fn validate_name(ctx: &Ctx, name: &str) -> Result<(), JobError> {
    let ok = !name.is_empty()
        && name.len() <= 128
        && !name.starts_with('.')
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if ok {
        Ok(())
    } else {
        Err(ctx.err(
            "name",
            format!("`{name}` is not a usable results-folder name; use letters, digits, '-', '_' and '.' (not leading)"),
        ))
    }
}
