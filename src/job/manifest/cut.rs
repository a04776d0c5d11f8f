//! The `[cut]` section: laser-cut sheets of the flat state.

use serde::Deserialize;

use super::check::{positive, Ctx};
use crate::job::error::JobError;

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

pub(super) fn validate_cut(ctx: &Ctx, raw: &RawCut) -> Result<CutSpec, JobError> {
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
