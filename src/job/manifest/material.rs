//! The `[material]` section: elastic moduli, the cross-section (`material.cross_section`) and
//! the stiff axis, validated into [`MaterialSpec`] (defined in the rod layer).

use serde::Deserialize;

use super::check::{finite, forbid, positive, required, Ctx};
use super::layout::{LayoutSource, LayoutSpec};
use crate::job::error::JobError;
use crate::rod::material::MaterialSpec;
use crate::rod::section::{SectionShape, StiffAxis};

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

pub(super) fn validate_material(ctx: &Ctx, m: &RawMaterial) -> Result<MaterialSpec, JobError> {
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
    let cross_section = validate_cross_section(ctx, "material.cross_section", cs)?;
    Ok(MaterialSpec {
        young_modulus,
        poisson_ratio,
        cross_section,
        stiff_axis,
    })
}

/// A cross-section table at key `at` (`material.cross_section`, or `flatten.cross_section`).
pub(super) fn validate_cross_section(
    ctx: &Ctx,
    at: &str,
    cs: &RawCrossSection,
) -> Result<SectionShape, JobError> {
    let shape = required(
        ctx,
        &format!("{at}.shape"),
        cs.shape.as_deref(),
        "\"rectangle\", \"ellipse\", \"L\" or \"polygon\"",
    )?;
    let get = |name: &str, v: Option<f64>| -> Result<f64, JobError> {
        let key = format!("{at}.{name}");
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
                &format!("{at}.shape"),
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
                &format!("{at}.{name}"),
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
                    &format!("{at}.h1"),
                    format!("leg thicknesses must be smaller than the legs: need h1 < b and h2 < a, found h1 = {h1}, b = {b}, h2 = {h2}, a = {a}"),
                ));
            }
            SectionShape::LShape { a, b, h1, h2 }
        }
        _ => {
            let key = format!("{at}.points");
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

/// `[material]` against the layout source: a reference linkage file stores its own material,
/// every other source needs the section.
pub(super) fn check_material_use(
    ctx: &Ctx,
    material: Option<&MaterialSpec>,
    layout: &LayoutSpec,
) -> Result<(), JobError> {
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
    Ok(())
}
