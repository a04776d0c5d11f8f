//! The TOML job manifest: raw serde structures (every key documented in docs/jobs.md), parsing
//! with precise locations, and validation into the typed [`Job`].
//!
//! Raw structures use flat optional fields plus `deny_unknown_fields` rather than serde-tagged
//! enums: tagged enums buffer their content and lose the source spans, and we want every error
//! to name its line and column.

use std::path::{Path, PathBuf};

use serde::Deserialize;

use super::error::{line_col, JobError};
use crate::rod::section::{SectionShape, StiffAxis};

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

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMaterial {
    pub young_modulus: Option<f64>,
    pub poisson_ratio: Option<f64>,
    pub cross_section: Option<RawCrossSection>,
    pub stiff_axis: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCrossSection {
    pub shape: Option<String>,
    pub width: Option<f64>,
    pub thickness: Option<f64>,
    pub semi_axis_a: Option<f64>,
    pub semi_axis_b: Option<f64>,
    pub a: Option<f64>,
    pub b: Option<f64>,
    pub h1: Option<f64>,
    pub h2: Option<f64>,
    pub points: Option<Vec<[f64; 2]>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawLayout {
    pub source: Option<String>,
    pub path: Option<String>,
    pub subdivision: Option<i64>,
    pub mult: Option<i64>,
    // inline curves
    pub joints: Option<Vec<[f64; 2]>>,
    pub curves: Option<Vec<Vec<i64>>>,
    pub families: Option<Vec<String>>,
    pub interior_control_points: Option<i64>,
    pub offsets: Option<Vec<f64>>,
    // generators
    pub rows: Option<i64>,
    pub columns: Option<i64>,
    pub spacing: Option<f64>,
    pub angle_deg: Option<f64>,
    pub spokes: Option<i64>,
    pub rings: Option<i64>,
    pub inner_radius: Option<f64>,
    pub outer_radius: Option<f64>,
    pub mobius: Option<RawMobius>,
    // checks
    pub check_intersections: Option<bool>,
    pub rest_state: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMobius {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub c: [f64; 2],
    pub d: [f64; 2],
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawSurface {
    pub path: Option<String>,
    pub control_points: Option<Vec<[f64; 3]>>,
    pub size_u: Option<i64>,
    pub size_v: Option<i64>,
    pub degree_u: Option<i64>,
    pub degree_v: Option<i64>,
    pub knots_u: Option<Vec<f64>>,
    pub knots_v: Option<Vec<f64>>,
    pub weights: Option<Vec<f64>>,
    pub preprocess: Option<String>,
    pub tessellation: Option<i64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFlatten {
    pub topology: Option<String>,
    pub rows: Option<i64>,
    pub columns: Option<i64>,
    pub w_len: Option<f64>,
    pub w_alpha: Option<f64>,
    pub w_mean: Option<f64>,
    pub w_eq: Option<f64>,
    pub w_bnd: Option<f64>,
    pub w_flat: Option<f64>,
    pub factor_area: Option<f64>,
    pub max_iterations: Option<i64>,
}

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
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawOptimise {
    pub w_t: Option<f64>,
    pub w_ip: Option<f64>,
    pub w_kappa: Option<f64>,
    pub w_rl: Option<f64>,
    pub gamma: Option<f64>,
    pub epsilon: Option<f64>,
    pub joint_weight: Option<f64>,
    pub feature_multiplier: Option<f64>,
    pub max_iterations: Option<i64>,
    pub ftol: Option<f64>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawStress {
    pub states: Option<Vec<String>>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawCut {
    pub sheet: Option<Vec<f64>>,
    pub margin: Option<f64>,
    pub spacing: Option<f64>,
    pub joint_widening: Option<f64>,
    pub hole_diameter: Option<f64>,
    pub label_height: Option<f64>,
    pub nesting: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawOutput {
    pub flat_json: Option<bool>,
    pub pretty: Option<bool>,
    pub meshes: Option<bool>,
    pub cut_sheets: Option<bool>,
    pub plots: Option<bool>,
    pub report: Option<bool>,
    pub ply: Option<String>,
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

#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct MaterialSpec {
    /// Young's modulus in MPa.
    pub young_modulus: f64,
    pub poisson_ratio: f64,
    pub cross_section: SectionShape,
    pub stiff_axis: StiffAxis,
}

/// Where the initial planar layout comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum LayoutSource {
    /// A linkage state exported from the authors' code (flat or deployed JSON).
    Reference { path: PathBuf },
    /// A C-shell design file (`cshells-cshell-params-json/1`).
    CurvesFile { path: PathBuf },
    /// Curves written inline in the job.
    InlineCurves {
        joints: Vec<[f64; 2]>,
        curves: Vec<Vec<usize>>,
        families: Vec<crate::geom::network::Family>,
        interior_control_points: usize,
        offsets: Option<Vec<f64>>,
    },
    Grid {
        rows: usize,
        columns: usize,
        spacing: f64,
        angle_deg: f64,
        interior_control_points: usize,
        mobius: Option<MobiusSpec>,
    },
    Rhombus {
        rows: usize,
        columns: usize,
        spacing: f64,
        interior_control_points: usize,
    },
    Radial {
        spokes: usize,
        rings: usize,
        inner_radius: f64,
        outer_radius: f64,
        interior_control_points: usize,
    },
}

/// Möbius map `f(z) = (a z + b)/(c z + d)`, complex numbers as `[re, im]`.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct MobiusSpec {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub c: [f64; 2],
    pub d: [f64; 2],
}

#[derive(Clone, Debug, PartialEq)]
pub struct LayoutSpec {
    pub source: LayoutSource,
    /// DER edges per segment (S); `None` = the design file's value, else 10.
    pub subdivision: Option<usize>,
    /// Oversampling factor of the constant-speed reparametrisation (μ); `None` = the design
    /// file's value, else 5.
    pub mult: Option<usize>,
    pub check_intersections: bool,
    /// `true`: clean mode, the assembled flat linkage is its own rest state (exactly
    /// stress-free, docs/design/MATH.md §1.14); `false`: the design's rest quantities (reference
    /// mode).
    pub clean_rest_state: bool,
}

/// Where a target surface's control net comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum SurfaceNet {
    /// A `cshells-surface-control-points-json/1` file (its net size is in the file).
    File(PathBuf),
    /// Inline control points, u-major (`index = iu·size_v + iv`).
    Inline {
        points: Vec<[f64; 3]>,
        size_u: usize,
        size_v: usize,
    },
}

/// A B-spline/NURBS target surface (docs/design/MATH.md §9.2).
#[derive(Clone, Debug, PartialEq)]
pub struct SurfaceSpec {
    pub net: SurfaceNet,
    pub degree_u: usize,
    pub degree_v: usize,
    /// Explicit knot vectors; `None` = clamped uniform.
    pub knots_u: Option<Vec<f64>>,
    pub knots_v: Option<Vec<f64>>,
    /// NURBS weights (one per control point); `None` = polynomial B-spline.
    pub weights: Option<Vec<f64>>,
    /// Apply the saddle example's normalisation (recentre in xy, min z = 0, scale 2.5).
    pub preprocess_saddle: bool,
    /// Samples per parameter direction of the tessellated target mesh.
    pub tessellation: usize,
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

/// A linkage state the stress stage evaluates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StressState {
    /// The flat linkage as built from the layout (stress-free for a spline design).
    Flat,
    /// The deployed equilibrium (needs `[deploy]`).
    Deployed,
}

impl StressState {
    /// Name used in the job file and in `stress.json`.
    pub fn name(self) -> &'static str {
        match self {
            StressState::Flat => "flat",
            StressState::Deployed => "deployed",
        }
    }
}

/// The `[stress]` section (docs/design/MATH.md §10).
#[derive(Clone, Debug, PartialEq)]
pub struct StressSpec {
    /// States to evaluate, without repetition, in the order given.
    pub states: Vec<StressState>,
}

/// The `[cut]` section: laser-cut sheets of the flat state. Lengths in millimetres.
#[derive(Clone, Debug, PartialEq)]
pub struct CutSpec {
    /// Sheet width and height.
    pub sheet: [f64; 2],
    /// Free border along the sheet edges.
    pub margin: f64,
    /// Minimum gap between two beams (skyline: between outlines; shelf: between boxes).
    pub spacing: f64,
    /// Beam width multiplier around joints (≥ 1).
    pub joint_widening: f64,
    pub hole_diameter: f64,
    /// Engraved text height; `None` = 40 % of the beam width, at most 5 mm.
    pub label_height: Option<f64>,
    /// `true`: skyline packing of the outlines; `false`: shelf packing of bounding boxes.
    pub skyline: bool,
}

impl Default for CutSpec {
    fn default() -> Self {
        CutSpec {
            sheet: [600.0, 400.0],
            margin: 5.0,
            spacing: 3.0,
            joint_widening: 1.6,
            hole_diameter: 3.0,
            label_height: None,
            skyline: true,
        }
    }
}

/// The `[deploy]` section (docs/design/MATH.md §7.7–§7.8).
#[derive(Clone, Debug, PartialEq)]
pub struct DeploySpec {
    /// Absolute average opening angle to reach (radians).
    pub target_angle: f64,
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
}

#[derive(Clone, Debug, PartialEq)]
pub struct OutputSpec {
    pub flat_json: bool,
    pub pretty: bool,
    /// Write the beam meshes and centrelines of the flat and deployed states (PLY and OBJ).
    pub meshes: bool,
    /// PLY encoding: binary little-endian (default) or ASCII.
    pub ply_ascii: bool,
    /// Write the laser-cut SVG sheets and the assembled layout SVG of the flat state.
    pub cut_sheets: bool,
    /// Write the SVG plots (deployment curves, histograms).
    pub plots: bool,
    /// Write `report.html`.
    pub report: bool,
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
    pub deploy: Option<DeploySpec>,
    pub stress: Option<StressSpec>,
    pub cut: CutSpec,
    pub output: OutputSpec,
    /// Files the job reads (their contents enter the job hash).
    pub inputs: Vec<PathBuf>,
}

// ---------------------------------------------------------------------------------------------
// Parsing
// ---------------------------------------------------------------------------------------------

/// Reads, parses and validates one job file.
pub fn load_job(file: &Path) -> Result<Job, JobError> {
    let text = std::fs::read_to_string(file)
        .map_err(|e| JobError::new(file, format!("cannot read job file: {e}")))?;
    parse_job(file, &text)
}

/// Parses and validates a job from its text; `file` names it in errors and anchors relative paths.
pub fn parse_job(file: &Path, text: &str) -> Result<Job, JobError> {
    let ctx = Ctx { file, text };
    let raw: RawJob = toml::from_str(text).map_err(|e| {
        let mut err = JobError::new(file, e.message().to_string());
        if let Some(span) = e.span() {
            err.location = Some(line_col(text, span.start));
            // serde's type errors do not say which key they are about: find it from the span.
            if !e.message().contains("unknown field") {
                err.key = ctx.key_at(span.start);
            }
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

struct Ctx<'a> {
    file: &'a Path,
    text: &'a str,
}

impl Ctx<'_> {
    fn err(&self, key: &str, message: impl Into<String>) -> JobError {
        JobError::at_key(self.file, key, message)
    }

    /// Finds the line/column of a dotted key path in the document (the key itself, or the
    /// closest existing parent table when the key is missing).
    fn locate(&self, key: &str) -> Option<(usize, usize)> {
        use toml::de::{DeTable, DeValue};
        let doc = DeTable::parse(self.text).ok()?;
        let mut table: &DeTable = doc.get_ref();
        let mut best: Option<usize> = None;
        let segments: Vec<&str> = key.split('.').collect();
        for (i, seg) in segments.iter().enumerate() {
            let (name, index) = split_index(seg);
            let (k, v) = table.iter().find(|(k, _)| k.get_ref().as_ref() == name)?;
            best = Some(k.span().start);
            let mut value = v;
            if let Some(idx) = index {
                if let DeValue::Array(items) = value.get_ref() {
                    if let Some(item) = items.get(idx) {
                        best = Some(item.span().start);
                        value = item;
                    }
                }
            }
            if i + 1 < segments.len() {
                match value.get_ref() {
                    DeValue::Table(t) => table = t,
                    _ => break,
                }
            }
        }
        best.map(|o| line_col(self.text, o))
    }

    /// The dotted path of the innermost key whose value contains byte `offset`.
    fn key_at(&self, offset: usize) -> Option<String> {
        use toml::de::{DeTable, DeValue};
        fn walk(table: &DeTable, offset: usize, prefix: &str) -> Option<String> {
            for (k, v) in table.iter() {
                let key = if prefix.is_empty() {
                    k.get_ref().to_string()
                } else {
                    format!("{prefix}.{}", k.get_ref())
                };
                // A table's span need not cover its body (a `[header]` table), so descend
                // into every table and match leaves by the span from key to value end.
                if let DeValue::Table(t) = v.get_ref() {
                    if let Some(deeper) = walk(t, offset, &key) {
                        return Some(deeper);
                    }
                }
                let start = k.span().start.min(v.span().start);
                let end = k.span().end.max(v.span().end);
                if start <= offset && offset < end {
                    return Some(key);
                }
            }
            None
        }
        let doc = DeTable::parse(self.text).ok()?;
        walk(doc.get_ref(), offset, "")
    }

    /// Resolves a path named in the job: relative to the job file's folder when it exists
    /// there, else relative to the working directory (so `tests/data/...` works from the
    /// repository root as well as from beside the job).
    fn resolve_path(&self, key: &str, value: &str) -> Result<PathBuf, JobError> {
        if value.trim().is_empty() {
            return Err(self.err(key, "expected a file path, found an empty string"));
        }
        let p = Path::new(value);
        if p.is_absolute() {
            return if p.is_file() {
                Ok(p.to_path_buf())
            } else {
                Err(self.err(key, format!("file `{value}` does not exist")))
            };
        }
        let beside = self
            .file
            .parent()
            .map(|d| d.join(p))
            .unwrap_or_else(|| p.to_path_buf());
        if beside.is_file() {
            return Ok(beside);
        }
        if p.is_file() {
            return Ok(p.to_path_buf());
        }
        Err(self.err(
            key,
            format!(
                "file `{value}` does not exist (looked in `{}` and in the working directory)",
                beside.parent().unwrap_or(Path::new(".")).display()
            ),
        ))
    }
}

fn split_index(seg: &str) -> (&str, Option<usize>) {
    if let Some(open) = seg.find('[') {
        let idx = seg[open + 1..].trim_end_matches(']').parse().ok();
        (&seg[..open], idx)
    } else {
        (seg, None)
    }
}

// ---------------------------------------------------------------------------------------------
// Validation helpers
// ---------------------------------------------------------------------------------------------

fn finite(ctx: &Ctx, key: &str, v: f64) -> Result<f64, JobError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ctx.err(key, format!("expected a finite number, found {v}")))
    }
}

fn positive(ctx: &Ctx, key: &str, v: f64) -> Result<f64, JobError> {
    let v = finite(ctx, key, v)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(ctx.err(key, format!("expected a positive number, found {v}")))
    }
}

fn count(ctx: &Ctx, key: &str, v: i64, min: i64, max: i64) -> Result<usize, JobError> {
    if v < min || v > max {
        Err(ctx.err(
            key,
            format!("expected an integer from {min} to {max}, found {v}"),
        ))
    } else {
        Ok(v as usize)
    }
}

fn required<T>(ctx: &Ctx, key: &str, v: Option<T>, what: &str) -> Result<T, JobError> {
    v.ok_or_else(|| ctx.err(key, format!("missing; expected {what}")))
}

/// Rejects keys that belong to another variant (e.g. `rows` with `source = "curves"`).
fn forbid(ctx: &Ctx, key: &str, present: bool, context: &str) -> Result<(), JobError> {
    if present {
        Err(ctx.err(key, format!("not used {context}; remove it")))
    } else {
        Ok(())
    }
}

const MAX_COUNT: i64 = 1_000_000;

// ---------------------------------------------------------------------------------------------
// Validation
// ---------------------------------------------------------------------------------------------

fn validate(ctx: &Ctx, raw: RawJob) -> Result<Job, JobError> {
    let stem = ctx
        .file
        .file_stem()
        .and_then(|s| s.to_str())
        .unwrap_or("job")
        .to_string();
    let name = raw.name.clone().unwrap_or(stem);
    validate_name(ctx, &name)?;

    let units = match raw.units.as_deref() {
        None | Some("cm") => LengthUnit::Cm,
        Some("mm") => LengthUnit::Mm,
        Some("m") => LengthUnit::M,
        Some(other) => {
            return Err(ctx.err(
                "units",
                format!("expected \"mm\", \"cm\" or \"m\", found \"{other}\""),
            ))
        }
    };
    if let Some(seed) = raw.seed {
        if seed < 0 {
            return Err(ctx.err("seed", format!("expected an integer ≥ 0, found {seed}")));
        }
    }

    let material = raw
        .material
        .as_ref()
        .map(|m| validate_material(ctx, m))
        .transpose()?;

    let raw_layout = raw.layout.as_ref().ok_or_else(|| {
        ctx.err(
            "layout",
            "missing [layout] section; expected source = \"reference\" | \"curves\" | \"grid\" | \"rhombus\" | \"radial\"",
        )
    })?;
    let mut inputs = vec![ctx.file.to_path_buf()];
    let layout = validate_layout(ctx, raw_layout, &mut inputs)?;

    let deploy = raw
        .deploy
        .as_ref()
        .map(|d| validate_deploy(ctx, d, &mut inputs))
        .transpose()?;

    let is_reference = matches!(layout.source, LayoutSource::Reference { .. });
    if material.is_some() && is_reference {
        return Err(ctx.err(
            "material",
            "not used with layout.source = \"reference\": the linkage file stores its material and stiffnesses; remove [material]",
        ));
    }
    if material.is_none() && !is_reference {
        return Err(ctx.err(
            "material",
            "missing [material] section; it is required unless layout.source = \"reference\" (whose file stores its material)",
        ));
    }

    let surface = raw
        .surface
        .as_ref()
        .map(|s| validate_surface(ctx, s, &mut inputs))
        .transpose()?;

    // Stages that this version cannot run yet are refused loudly rather than skipped.
    for (present, stage) in [
        (raw.flatten.is_some(), "flatten"),
        (raw.optimise.is_some(), "optimise"),
    ] {
        if present {
            return Err(ctx.err(
                stage,
                format!(
                    "the [{stage}] stage is not available in cshell-batch {} yet; remove the section to run the other stages",
                    env!("CARGO_PKG_VERSION")
                ),
            ));
        }
    }

    let stress = raw
        .stress
        .as_ref()
        .map(|st| validate_stress(ctx, st, deploy.is_some()))
        .transpose()?;

    let output = OutputSpec {
        flat_json: raw
            .output
            .as_ref()
            .and_then(|o| o.flat_json)
            .unwrap_or(true),
        pretty: raw.output.as_ref().and_then(|o| o.pretty).unwrap_or(false),
        meshes: raw.output.as_ref().and_then(|o| o.meshes).unwrap_or(true),
        // Cutting files only where asked for: a design larger than the default sheet is no
        // reason to fail a job that does not want them.
        cut_sheets: raw
            .output
            .as_ref()
            .and_then(|o| o.cut_sheets)
            .unwrap_or(raw.cut.is_some()),
        plots: raw.output.as_ref().and_then(|o| o.plots).unwrap_or(true),
        report: raw.output.as_ref().and_then(|o| o.report).unwrap_or(true),
        ply_ascii: match raw.output.as_ref().and_then(|o| o.ply.as_deref()) {
            None | Some("binary") => false,
            Some("ascii") => true,
            Some(other) => {
                return Err(ctx.err(
                    "output.ply",
                    format!("expected \"binary\" or \"ascii\", found \"{other}\""),
                ))
            }
        },
    };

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
        deploy,
        stress,
        cut,
        output,
        inputs,
    })
}

fn validate_cut(ctx: &Ctx, raw: &RawCut) -> Result<CutSpec, JobError> {
    let d = CutSpec::default();
    let sheet = match &raw.sheet {
        None => d.sheet,
        Some(v) if v.len() == 2 => [
            positive(ctx, "cut.sheet", v[0])?,
            positive(ctx, "cut.sheet", v[1])?,
        ],
        Some(v) => {
            return Err(ctx.err(
                "cut.sheet",
                format!("expected [width, height] in mm, found {} numbers", v.len()),
            ))
        }
    };
    let non_negative = |key: &str, v: Option<f64>, default: f64| -> Result<f64, JobError> {
        match v {
            None => Ok(default),
            Some(v) if v.is_finite() && v >= 0.0 => Ok(v),
            Some(v) => Err(ctx.err(key, format!("expected a number ≥ 0 (mm), found {v}"))),
        }
    };
    let margin = non_negative("cut.margin", raw.margin, d.margin)?;
    if 2.0 * margin >= sheet[0].min(sheet[1]) {
        return Err(ctx.err(
            "cut.margin",
            format!(
                "{margin} mm leaves no room on a {} × {} mm sheet",
                sheet[0], sheet[1]
            ),
        ));
    }
    let joint_widening = match raw.joint_widening {
        None => d.joint_widening,
        Some(v) if v.is_finite() && v >= 1.0 => v,
        Some(v) => {
            return Err(ctx.err(
                "cut.joint_widening",
                format!("expected a factor ≥ 1, found {v}"),
            ))
        }
    };
    let skyline = match raw.nesting.as_deref() {
        None | Some("skyline") => true,
        Some("shelf") => false,
        Some(other) => {
            return Err(ctx.err(
                "cut.nesting",
                format!("expected \"skyline\" or \"shelf\", found \"{other}\""),
            ))
        }
    };
    Ok(CutSpec {
        sheet,
        margin,
        // Outlines one spacing apart must not share a cut line, so the spacing is positive.
        spacing: raw
            .spacing
            .map(|v| positive(ctx, "cut.spacing", v))
            .transpose()?
            .unwrap_or(d.spacing),
        skyline,
        joint_widening,
        hole_diameter: raw
            .hole_diameter
            .map(|v| positive(ctx, "cut.hole_diameter", v))
            .transpose()?
            .unwrap_or(d.hole_diameter),
        label_height: raw
            .label_height
            .map(|v| positive(ctx, "cut.label_height", v))
            .transpose()?,
    })
}

fn validate_stress(ctx: &Ctx, raw: &RawStress, has_deploy: bool) -> Result<StressSpec, JobError> {
    let states = match &raw.states {
        None if has_deploy => vec![StressState::Flat, StressState::Deployed],
        None => vec![StressState::Flat],
        Some(list) => {
            let mut states = Vec::new();
            for name in list {
                let state = match name.as_str() {
                    "flat" => StressState::Flat,
                    "deployed" => StressState::Deployed,
                    other => {
                        return Err(ctx.err(
                            "stress.states",
                            format!("expected \"flat\" or \"deployed\", found \"{other}\""),
                        ))
                    }
                };
                if state == StressState::Deployed && !has_deploy {
                    return Err(ctx.err("stress.states", "\"deployed\" needs a [deploy] section"));
                }
                if !states.contains(&state) {
                    states.push(state);
                }
            }
            if states.is_empty() {
                return Err(ctx.err("stress.states", "must name at least one state"));
            }
            states
        }
    };
    Ok(StressSpec { states })
}

fn validate_deploy(
    ctx: &Ctx,
    d: &RawDeploy,
    inputs: &mut Vec<PathBuf>,
) -> Result<DeploySpec, JobError> {
    let target_angle = finite(
        ctx,
        "deploy.target_angle",
        required(
            ctx,
            "deploy.target_angle",
            d.target_angle,
            "the average opening angle to reach, in radians",
        )?,
    )?;
    if !(target_angle > 0.0 && target_angle < std::f64::consts::PI) {
        return Err(ctx.err(
            "deploy.target_angle",
            format!("expected an angle in (0, π) radians, found {target_angle}"),
        ));
    }
    let steps = count(ctx, "deploy.steps", d.steps.unwrap_or(30), 1, 100_000)?;
    let rigid = match d.rigid.as_deref() {
        None | Some("pin-central-joint") => RigidMode::PinCentralJoint,
        Some("attract") => RigidMode::Attract,
        Some(other) => {
            return Err(ctx.err(
                "deploy.rigid",
                format!("expected \"pin-central-joint\" or \"attract\", found \"{other}\""),
            ))
        }
    };
    let attract = rigid == RigidMode::Attract;
    for (key, present) in [
        ("deploy.attraction_weight", d.attraction_weight.is_some()),
        ("deploy.target_joints", d.target_joints.is_some()),
        ("deploy.joint_weight", d.joint_weight.is_some()),
    ] {
        forbid(ctx, key, present && !attract, "unless rigid = \"attract\"")?;
    }
    let attraction_weight = positive(
        ctx,
        "deploy.attraction_weight",
        d.attraction_weight.unwrap_or(1e-5),
    )?;
    let target_joints = d
        .target_joints
        .as_deref()
        .map(|p| ctx.resolve_path("deploy.target_joints", p))
        .transpose()?;
    if let Some(p) = &target_joints {
        inputs.push(p.clone());
    }
    let joint_weight = finite(
        ctx,
        "deploy.joint_weight",
        d.joint_weight
            .unwrap_or(if target_joints.is_some() { 0.5 } else { 0.0 }),
    )?;
    if !(0.0..=1.0).contains(&joint_weight) {
        return Err(ctx.err(
            "deploy.joint_weight",
            format!("expected a weight in [0, 1], found {joint_weight}"),
        ));
    }
    if joint_weight > 0.0 && target_joints.is_none() {
        return Err(ctx.err(
            "deploy.joint_weight",
            "a joint weight needs `target_joints` (the positions to attract the joints to)",
        ));
    }
    let grad_tol = positive(ctx, "deploy.grad_tol", d.grad_tol.unwrap_or(1e-5))?;
    let grad_tol_final = positive(
        ctx,
        "deploy.grad_tol_final",
        d.grad_tol_final.unwrap_or(grad_tol),
    )?;
    let newton_iters_per_step = count(
        ctx,
        "deploy.newton_iters_per_step",
        d.newton_iters_per_step.unwrap_or(500),
        1,
        1_000_000,
    )?;
    let newton_iters_final = count(
        ctx,
        "deploy.newton_iters_final",
        d.newton_iters_final.unwrap_or(1000),
        0,
        1_000_000,
    )?;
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
        attraction_weight,
        target_joints,
        joint_weight,
        grad_tol,
        grad_tol_final,
        newton_iters_per_step,
        newton_iters_final,
        prediction,
        z_perturbation,
    })
}

fn validate_surface(
    ctx: &Ctx,
    s: &RawSurface,
    inputs: &mut Vec<PathBuf>,
) -> Result<SurfaceSpec, JobError> {
    let net = match (&s.path, &s.control_points) {
        (Some(_), Some(_)) => {
            return Err(ctx.err(
                "surface.control_points",
                "give either `path` or inline `control_points`, not both",
            ))
        }
        (None, None) => {
            return Err(ctx.err(
                "surface",
                "missing control net; expected `path` (a control-point JSON file) or `control_points` with `size_u` and `size_v`",
            ))
        }
        (Some(p), None) => {
            forbid(ctx, "surface.size_u", s.size_u.is_some(), "with a `path` (the file gives the net size)")?;
            forbid(ctx, "surface.size_v", s.size_v.is_some(), "with a `path` (the file gives the net size)")?;
            let path = ctx.resolve_path("surface.path", p)?;
            inputs.push(path.clone());
            SurfaceNet::File(path)
        }
        (None, Some(points)) => {
            let size_u = count(
                ctx,
                "surface.size_u",
                required(ctx, "surface.size_u", s.size_u, "the number of control points in u")?,
                2,
                MAX_COUNT,
            )?;
            let size_v = count(
                ctx,
                "surface.size_v",
                required(ctx, "surface.size_v", s.size_v, "the number of control points in v")?,
                2,
                MAX_COUNT,
            )?;
            if points.len() != size_u * size_v {
                return Err(ctx.err(
                    "surface.control_points",
                    format!(
                        "expected size_u × size_v = {} points, found {}",
                        size_u * size_v,
                        points.len()
                    ),
                ));
            }
            for (i, p) in points.iter().enumerate() {
                for c in p {
                    finite(ctx, &format!("surface.control_points[{i}]"), *c)?;
                }
            }
            SurfaceNet::Inline {
                points: points.clone(),
                size_u,
                size_v,
            }
        }
    };
    let degree_u = count(ctx, "surface.degree_u", s.degree_u.unwrap_or(3), 1, 7)?;
    let degree_v = count(ctx, "surface.degree_v", s.degree_v.unwrap_or(3), 1, 7)?;
    for (key, knots) in [
        ("surface.knots_u", &s.knots_u),
        ("surface.knots_v", &s.knots_v),
    ] {
        if let Some(k) = knots {
            for (i, v) in k.iter().enumerate() {
                finite(ctx, &format!("{key}[{i}]"), *v)?;
            }
            if k.windows(2).any(|w| w[1] < w[0]) {
                return Err(ctx.err(key, "knots must be non-decreasing"));
            }
        }
    }
    if let Some(w) = &s.weights {
        for (i, v) in w.iter().enumerate() {
            positive(ctx, &format!("surface.weights[{i}]"), *v)?;
        }
    }
    let preprocess_saddle = match s.preprocess.as_deref() {
        None | Some("none") => false,
        Some("saddle") => true,
        Some(other) => {
            return Err(ctx.err(
                "surface.preprocess",
                format!("expected \"none\" or \"saddle\", found \"{other}\""),
            ))
        }
    };
    let tessellation = count(
        ctx,
        "surface.tessellation",
        s.tessellation.unwrap_or(20),
        2,
        10_000,
    )?;
    Ok(SurfaceSpec {
        net,
        degree_u,
        degree_v,
        knots_u: s.knots_u.clone(),
        knots_v: s.knots_v.clone(),
        weights: s.weights.clone(),
        preprocess_saddle,
        tessellation,
    })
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

fn validate_material(ctx: &Ctx, m: &RawMaterial) -> Result<MaterialSpec, JobError> {
    let young_modulus = positive(
        ctx,
        "material.young_modulus",
        required(
            ctx,
            "material.young_modulus",
            m.young_modulus,
            "Young's modulus in MPa",
        )?,
    )?;
    let poisson_ratio = finite(
        ctx,
        "material.poisson_ratio",
        required(
            ctx,
            "material.poisson_ratio",
            m.poisson_ratio,
            "Poisson's ratio, 0 < ν < 0.5",
        )?,
    )?;
    if !(poisson_ratio > 0.0 && poisson_ratio < 0.5) {
        return Err(ctx.err(
            "material.poisson_ratio",
            format!("expected 0 < ν < 0.5, found {poisson_ratio}"),
        ));
    }
    let stiff_axis = match m.stiff_axis.as_deref() {
        None | Some("d1") => StiffAxis::D1,
        Some("d2") => StiffAxis::D2,
        Some(other) => {
            return Err(ctx.err(
                "material.stiff_axis",
                format!("expected \"d1\" or \"d2\", found \"{other}\""),
            ))
        }
    };
    let cs = required(
        ctx,
        "material.cross_section",
        m.cross_section.as_ref(),
        "a table such as { shape = \"rectangle\", width = 1.0, thickness = 0.2 }",
    )?;
    let cross_section = validate_cross_section(ctx, cs)?;
    Ok(MaterialSpec {
        young_modulus,
        poisson_ratio,
        cross_section,
        stiff_axis,
    })
}

fn validate_cross_section(ctx: &Ctx, cs: &RawCrossSection) -> Result<SectionShape, JobError> {
    const K: &str = "material.cross_section";
    let shape = required(
        ctx,
        &format!("{K}.shape"),
        cs.shape.as_deref(),
        "\"rectangle\", \"ellipse\", \"L\" or \"polygon\"",
    )?;
    let get = |name: &str, v: Option<f64>| -> Result<f64, JobError> {
        let key = format!("{K}.{name}");
        positive(ctx, &key, required(ctx, &key, v, "a positive length")?)
    };
    let all = [
        ("width", cs.width.is_some()),
        ("thickness", cs.thickness.is_some()),
        ("semi_axis_a", cs.semi_axis_a.is_some()),
        ("semi_axis_b", cs.semi_axis_b.is_some()),
        ("a", cs.a.is_some()),
        ("b", cs.b.is_some()),
        ("h1", cs.h1.is_some()),
        ("h2", cs.h2.is_some()),
        ("points", cs.points.is_some()),
    ];
    let allowed: &[&str] = match shape {
        "rectangle" => &["width", "thickness"],
        "ellipse" => &["semi_axis_a", "semi_axis_b"],
        "L" => &["a", "b", "h1", "h2"],
        "polygon" => &["points"],
        other => {
            return Err(ctx.err(
                &format!("{K}.shape"),
                format!(
                    "expected \"rectangle\", \"ellipse\", \"L\" or \"polygon\", found \"{other}\""
                ),
            ))
        }
    };
    for (name, present) in all {
        if present && !allowed.contains(&name) {
            forbid(
                ctx,
                &format!("{K}.{name}"),
                true,
                &format!("by shape \"{shape}\""),
            )?;
        }
    }
    Ok(match shape {
        "rectangle" => SectionShape::Rectangle {
            width: get("width", cs.width)?,
            thickness: get("thickness", cs.thickness)?,
        },
        "ellipse" => SectionShape::Ellipse {
            semi_axis_a: get("semi_axis_a", cs.semi_axis_a)?,
            semi_axis_b: get("semi_axis_b", cs.semi_axis_b)?,
        },
        "L" => {
            let (a, b, h1, h2) = (
                get("a", cs.a)?,
                get("b", cs.b)?,
                get("h1", cs.h1)?,
                get("h2", cs.h2)?,
            );
            if h1 >= b || h2 >= a {
                return Err(ctx.err(
                    &format!("{K}.h1"),
                    format!("leg thicknesses must be smaller than the legs: need h1 < b and h2 < a, found h1 = {h1}, b = {b}, h2 = {h2}, a = {a}"),
                ));
            }
            SectionShape::LShape { a, b, h1, h2 }
        }
        _ => {
            let key = format!("{K}.points");
            let points = required(ctx, &key, cs.points.clone(), "a list of [x, y] corners")?;
            if points.len() < 3 {
                return Err(ctx.err(
                    &key,
                    format!("a polygon needs at least 3 corners, found {}", points.len()),
                ));
            }
            for (i, p) in points.iter().enumerate() {
                finite(ctx, &format!("{key}[{i}]"), p[0])?;
                finite(ctx, &format!("{key}[{i}]"), p[1])?;
            }
            SectionShape::Polygon { points }
        }
    })
}

fn validate_layout(
    ctx: &Ctx,
    l: &RawLayout,
    inputs: &mut Vec<PathBuf>,
) -> Result<LayoutSpec, JobError> {
    use crate::geom::network::Family;
    let source = required(
        ctx,
        "layout.source",
        l.source.as_deref(),
        "\"reference\", \"curves\", \"grid\", \"rhombus\" or \"radial\"",
    )?;
    let subdivision = l
        .subdivision
        .map(|v| count(ctx, "layout.subdivision", v, 3, 1000))
        .transpose()?;
    let mult = l
        .mult
        .map(|v| count(ctx, "layout.mult", v, 1, 1000))
        .transpose()?;
    if source == "reference" {
        forbid(
            ctx,
            "layout.subdivision",
            subdivision.is_some(),
            "with layout.source = \"reference\" (the file fixes its discretisation)",
        )?;
        forbid(
            ctx,
            "layout.mult",
            mult.is_some(),
            "with layout.source = \"reference\" (the file fixes its discretisation)",
        )?;
    }
    let icp_default = |d: i64| -> Result<usize, JobError> {
        count(
            ctx,
            "layout.interior_control_points",
            l.interior_control_points.unwrap_or(d),
            0,
            64,
        )
    };

    // Which keys each source accepts.
    let present = [
        ("path", l.path.is_some()),
        ("joints", l.joints.is_some()),
        ("curves", l.curves.is_some()),
        ("families", l.families.is_some()),
        (
            "interior_control_points",
            l.interior_control_points.is_some(),
        ),
        ("offsets", l.offsets.is_some()),
        ("rows", l.rows.is_some()),
        ("columns", l.columns.is_some()),
        ("spacing", l.spacing.is_some()),
        ("angle_deg", l.angle_deg.is_some()),
        ("spokes", l.spokes.is_some()),
        ("rings", l.rings.is_some()),
        ("inner_radius", l.inner_radius.is_some()),
        ("outer_radius", l.outer_radius.is_some()),
        ("mobius", l.mobius.is_some()),
    ];
    let inline = l.path.is_none() && source == "curves";
    let allowed: &[&str] = match source {
        "reference" => &["path"],
        "curves" if inline => &[
            "joints",
            "curves",
            "families",
            "interior_control_points",
            "offsets",
        ],
        "curves" => &["path"],
        "grid" => &[
            "rows",
            "columns",
            "spacing",
            "angle_deg",
            "interior_control_points",
            "mobius",
        ],
        "rhombus" => &["rows", "columns", "spacing", "interior_control_points"],
        "radial" => &[
            "spokes",
            "rings",
            "inner_radius",
            "outer_radius",
            "interior_control_points",
        ],
        other => {
            return Err(ctx.err(
                "layout.source",
                format!("expected \"reference\", \"curves\", \"grid\", \"rhombus\" or \"radial\", found \"{other}\""),
            ))
        }
    };
    for (name, is_present) in present {
        if is_present && !allowed.contains(&name) {
            let context = if source == "curves" && !inline {
                "with layout.source = \"curves\" and a `path` (inline curves need no path)"
                    .to_string()
            } else {
                format!("with layout.source = \"{source}\"")
            };
            forbid(ctx, &format!("layout.{name}"), true, &context)?;
        }
    }

    let src = match source {
        "reference" | "curves" if !inline => {
            let p = required(
                ctx,
                "layout.path",
                l.path.as_deref(),
                "the path of a JSON or JSON.gz file",
            )?;
            let path = ctx.resolve_path("layout.path", p)?;
            inputs.push(path.clone());
            if source == "reference" {
                LayoutSource::Reference { path }
            } else {
                LayoutSource::CurvesFile { path }
            }
        }
        "curves" => {
            let joints = required(
                ctx,
                "layout.joints",
                l.joints.clone(),
                "a list of [x, y] joint positions (or a `path`)",
            )?;
            for (i, j) in joints.iter().enumerate() {
                finite(ctx, &format!("layout.joints[{i}]"), j[0])?;
                finite(ctx, &format!("layout.joints[{i}]"), j[1])?;
            }
            let raw_curves = required(
                ctx,
                "layout.curves",
                l.curves.clone(),
                "a list of curves, each a list of joint indices",
            )?;
            if raw_curves.is_empty() {
                return Err(ctx.err(
                    "layout.curves",
                    "the layout is empty; expected at least one curve of each family",
                ));
            }
            let mut curves = Vec::with_capacity(raw_curves.len());
            for (c, curve) in raw_curves.iter().enumerate() {
                let key = format!("layout.curves[{c}]");
                if curve.len() < 2 {
                    return Err(ctx.err(
                        &key,
                        format!(
                            "curve {c} has {} joint(s); a curve needs at least two joints",
                            curve.len()
                        ),
                    ));
                }
                let mut idx = Vec::with_capacity(curve.len());
                for &j in curve {
                    if j < 0 || j as usize >= joints.len() {
                        return Err(ctx.err(
                            &key,
                            format!(
                                "joint index {j} is out of range; there are {} joints (0..{})",
                                joints.len(),
                                joints.len().saturating_sub(1)
                            ),
                        ));
                    }
                    idx.push(j as usize);
                }
                curves.push(idx);
            }
            let fam_raw = required(
                ctx,
                "layout.families",
                l.families.clone(),
                "one family (\"A\" or \"B\") per curve",
            )?;
            if fam_raw.len() != curves.len() {
                return Err(ctx.err(
                    "layout.families",
                    format!(
                        "expected one family per curve ({} curves), found {}",
                        curves.len(),
                        fam_raw.len()
                    ),
                ));
            }
            let mut families = Vec::with_capacity(fam_raw.len());
            for (i, f) in fam_raw.iter().enumerate() {
                families.push(match f.as_str() {
                    "A" | "a" | "0" => Family::A,
                    "B" | "b" | "1" => Family::B,
                    other => {
                        return Err(ctx.err(
                            &format!("layout.families[{i}]"),
                            format!("expected \"A\" or \"B\", found \"{other}\""),
                        ))
                    }
                });
            }
            if let Some(offsets) = &l.offsets {
                for (i, o) in offsets.iter().enumerate() {
                    finite(ctx, &format!("layout.offsets[{i}]"), *o)?;
                }
            }
            LayoutSource::InlineCurves {
                joints,
                curves,
                families,
                interior_control_points: icp_default(1)?,
                offsets: l.offsets.clone(),
            }
        }
        "grid" | "rhombus" => {
            let rows = count(
                ctx,
                "layout.rows",
                required(ctx, "layout.rows", l.rows, "the number of joint rows (≥ 2)")?,
                2,
                MAX_COUNT,
            )?;
            let columns = count(
                ctx,
                "layout.columns",
                required(
                    ctx,
                    "layout.columns",
                    l.columns,
                    "the number of joint columns (≥ 2)",
                )?,
                2,
                MAX_COUNT,
            )?;
            let spacing = positive(
                ctx,
                "layout.spacing",
                required(
                    ctx,
                    "layout.spacing",
                    l.spacing,
                    "the joint spacing in length units",
                )?,
            )?;
            if source == "grid" {
                let angle_deg = finite(ctx, "layout.angle_deg", l.angle_deg.unwrap_or(60.0))?;
                if !(angle_deg > 5.0 && angle_deg < 175.0) {
                    return Err(ctx.err(
                        "layout.angle_deg",
                        format!("expected an angle between 5 and 175 degrees, found {angle_deg}"),
                    ));
                }
                let mobius = l.mobius.as_ref().map(|m| MobiusSpec {
                    a: m.a,
                    b: m.b,
                    c: m.c,
                    d: m.d,
                });
                if let Some(m) = &mobius {
                    for (k, v) in [("a", m.a), ("b", m.b), ("c", m.c), ("d", m.d)] {
                        finite(ctx, &format!("layout.mobius.{k}"), v[0])?;
                        finite(ctx, &format!("layout.mobius.{k}"), v[1])?;
                    }
                    let det = [
                        m.a[0] * m.d[0] - m.a[1] * m.d[1] - (m.b[0] * m.c[0] - m.b[1] * m.c[1]),
                        m.a[0] * m.d[1] + m.a[1] * m.d[0] - (m.b[0] * m.c[1] + m.b[1] * m.c[0]),
                    ];
                    if det[0].hypot(det[1]) < 1e-12 {
                        return Err(
                            ctx.err("layout.mobius", "a·d − b·c = 0: the map is not invertible")
                        );
                    }
                }
                LayoutSource::Grid {
                    rows,
                    columns,
                    spacing,
                    angle_deg,
                    interior_control_points: icp_default(2)?,
                    mobius,
                }
            } else {
                LayoutSource::Rhombus {
                    rows,
                    columns,
                    spacing,
                    interior_control_points: icp_default(2)?,
                }
            }
        }
        _ => {
            let spokes = count(
                ctx,
                "layout.spokes",
                required(
                    ctx,
                    "layout.spokes",
                    l.spokes,
                    "the number of curves per family (≥ 3)",
                )?,
                3,
                MAX_COUNT,
            )?;
            let rings = count(
                ctx,
                "layout.rings",
                required(
                    ctx,
                    "layout.rings",
                    l.rings,
                    "the number of joint rings (≥ 2)",
                )?,
                2,
                MAX_COUNT,
            )?;
            let inner_radius = positive(
                ctx,
                "layout.inner_radius",
                required(ctx, "layout.inner_radius", l.inner_radius, "a radius")?,
            )?;
            let outer_radius = positive(
                ctx,
                "layout.outer_radius",
                required(ctx, "layout.outer_radius", l.outer_radius, "a radius")?,
            )?;
            if outer_radius <= inner_radius {
                return Err(ctx.err(
                    "layout.outer_radius",
                    format!("must exceed inner_radius ({inner_radius}), found {outer_radius}"),
                ));
            }
            LayoutSource::Radial {
                spokes,
                rings,
                inner_radius,
                outer_radius,
                interior_control_points: icp_default(2)?,
            }
        }
    };
    let clean_rest_state = match l.rest_state.as_deref() {
        None | Some("reference") => false,
        Some("clean") => true,
        Some(other) => {
            return Err(ctx.err(
                "layout.rest_state",
                format!("expected \"reference\" or \"clean\", found \"{other}\""),
            ))
        }
    };
    Ok(LayoutSpec {
        source: src,
        subdivision,
        mult,
        check_intersections: l.check_intersections.unwrap_or(true),
        clean_rest_state,
    })
}
