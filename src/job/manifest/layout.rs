//! The `[layout]` section: where the initial planar layout comes from — a reference linkage
//! file, a design file, inline curves, or a grid (with an optional Möbius map), rhombus or
//! radial generator. One validator per source; the shared keys (`subdivision`, `mult`,
//! `rest_state`, `check_intersections`) and the per-source key check are in `validate_layout`.

use std::path::PathBuf;

use serde::Deserialize;

use super::check::{count, finite, forbid, positive, required, Ctx, MAX_COUNT};
use crate::geom::network::Family;
use crate::job::error::JobError;
use crate::stages::layout::LayoutOptions;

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
    /// With `source = "reference"`: `"fit"` fits spline design variables to the stored linkage.
    pub design: Option<String>,
}

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawMobius {
    pub a: [f64; 2],
    pub b: [f64; 2],
    pub c: [f64; 2],
    pub d: [f64; 2],
}

/// Where the initial planar layout comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum LayoutSource {
    /// A linkage state exported from the authors' code (flat or deployed JSON).
    Reference {
        path: PathBuf,
        /// With `design = "fit"`: interior control points per segment of the fitted design.
        fit: Option<usize>,
    },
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
    /// The planarised layout of the job's `[surface]` (the `[flatten]` section's stage).
    Flatten,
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

pub(super) fn validate_layout(
    ctx: &Ctx,
    l: &RawLayout,
    inputs: &mut Vec<PathBuf>,
) -> Result<LayoutSpec, JobError> {
    let source = required(
        ctx,
        "layout.source",
        l.source.as_deref(),
        "\"reference\", \"curves\", \"grid\", \"rhombus\", \"radial\" or \"flatten\"",
    )?;
    let subdivision = l
        .subdivision
        .map(|v| {
            count(
                ctx,
                "layout.subdivision",
                v,
                LayoutOptions::MIN_SUBDIVISION as i64,
                LayoutOptions::MAX_SUBDIVISION as i64,
            )
        })
        .transpose()?;
    let mult = l
        .mult
        .map(|v| count(ctx, "layout.mult", v, 1, LayoutOptions::MAX_MULT as i64))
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
    let inline = l.path.is_none() && source == "curves";
    check_layout_keys(ctx, l, source, inline)?;

    let src = match source {
        "reference" => LayoutSource::Reference {
            path: layout_path(ctx, l, inputs)?,
            fit: reference_fit(ctx, l)?,
        },
        "curves" if !inline => LayoutSource::CurvesFile {
            path: layout_path(ctx, l, inputs)?,
        },
        "curves" => inline_curves(ctx, l)?,
        "grid" => grid(ctx, l)?,
        "rhombus" => rhombus(ctx, l)?,
        "flatten" => LayoutSource::Flatten,
        _ => radial(ctx, l)?,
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

/// Rejects the keys that `source` does not use (and an unknown `source`).
fn check_layout_keys(ctx: &Ctx, l: &RawLayout, source: &str, inline: bool) -> Result<(), JobError> {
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
        ("design", l.design.is_some()),
    ];
    let allowed: &[&str] = match source {
        "reference" if l.design.is_some() => &["path", "design", "interior_control_points"],
        "reference" => &["path", "design"],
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
        // The topology and grid are the [flatten] section's.
        "flatten" => &[],
        other => {
            return Err(ctx.err(
                "layout.source",
                format!("expected \"reference\", \"curves\", \"grid\", \"rhombus\", \"radial\" or \"flatten\", found \"{other}\""),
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
    Ok(())
}

/// `design = "fit"` of a reference layout: the interior control points per segment of the
/// fitted spline design (default 2, as the authors' dome models).
fn reference_fit(ctx: &Ctx, l: &RawLayout) -> Result<Option<usize>, JobError> {
    match l.design.as_deref() {
        None => Ok(None),
        Some("fit") => Ok(Some(interior_control_points(ctx, l, 2)?)),
        Some(other) => Err(ctx.err(
            "layout.design",
            format!("expected \"fit\" (fit spline design variables to the stored linkage), found \"{other}\""),
        )),
    }
}

/// `layout.interior_control_points`, or `default` when the job leaves it out.
fn interior_control_points(ctx: &Ctx, l: &RawLayout, default: i64) -> Result<usize, JobError> {
    count(
        ctx,
        "layout.interior_control_points",
        l.interior_control_points.unwrap_or(default),
        0,
        64,
    )
}

/// `layout.path` of a reference linkage or a design file, resolved and recorded as an input.
fn layout_path(ctx: &Ctx, l: &RawLayout, inputs: &mut Vec<PathBuf>) -> Result<PathBuf, JobError> {
    let p = required(
        ctx,
        "layout.path",
        l.path.as_deref(),
        "the path of a JSON or JSON.gz file",
    )?;
    let path = ctx.resolve_path("layout.path", p)?;
    inputs.push(path.clone());
    Ok(path)
}

/// `source = "curves"` without a `path`: joints, curves and families written in the job.
fn inline_curves(ctx: &Ctx, l: &RawLayout) -> Result<LayoutSource, JobError> {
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
    Ok(LayoutSource::InlineCurves {
        joints,
        curves,
        families,
        interior_control_points: interior_control_points(ctx, l, 1)?,
        offsets: l.offsets.clone(),
    })
}

/// Rows, columns and spacing, shared by the grid and rhombus generators.
fn lattice(ctx: &Ctx, l: &RawLayout) -> Result<(usize, usize, f64), JobError> {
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
    Ok((rows, columns, spacing))
}

fn grid(ctx: &Ctx, l: &RawLayout) -> Result<LayoutSource, JobError> {
    let (rows, columns, spacing) = lattice(ctx, l)?;
    let angle_deg = finite(ctx, "layout.angle_deg", l.angle_deg.unwrap_or(60.0))?;
    if !(angle_deg > 5.0 && angle_deg < 175.0) {
        return Err(ctx.err(
            "layout.angle_deg",
            format!("expected an angle between 5 and 175 degrees, found {angle_deg}"),
        ));
    }
    let mobius = mobius(ctx, l.mobius.as_ref())?;
    Ok(LayoutSource::Grid {
        rows,
        columns,
        spacing,
        angle_deg,
        interior_control_points: interior_control_points(ctx, l, 2)?,
        mobius,
    })
}

/// The grid's optional Möbius map; it must be finite and invertible.
fn mobius(ctx: &Ctx, raw: Option<&RawMobius>) -> Result<Option<MobiusSpec>, JobError> {
    let mobius = raw.map(|m| MobiusSpec {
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
            return Err(ctx.err("layout.mobius", "a·d − b·c = 0: the map is not invertible"));
        }
    }
    Ok(mobius)
}

fn rhombus(ctx: &Ctx, l: &RawLayout) -> Result<LayoutSource, JobError> {
    let (rows, columns, spacing) = lattice(ctx, l)?;
    Ok(LayoutSource::Rhombus {
        rows,
        columns,
        spacing,
        interior_control_points: interior_control_points(ctx, l, 2)?,
    })
}

fn radial(ctx: &Ctx, l: &RawLayout) -> Result<LayoutSource, JobError> {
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
    Ok(LayoutSource::Radial {
        spokes,
        rings,
        inner_radius,
        outer_radius,
        interior_control_points: interior_control_points(ctx, l, 2)?,
    })
}
