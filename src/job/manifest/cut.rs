//! The `[cut]` section: laser-cut sheets of the flat state.

use serde::Deserialize;

use super::check::{positive, Ctx};
use crate::job::error::JobError;
use crate::solve::options::OptionError;
use crate::stages::cut::{check_joint_widening, check_margin, CutOptions};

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
            sheet: CutOptions::DEFAULT_SHEET,
            margin: CutOptions::DEFAULT_MARGIN,
            spacing: CutOptions::DEFAULT_SPACING,
            joint_widening: CutOptions::DEFAULT_JOINT_WIDENING,
            hole_diameter: CutOptions::DEFAULT_HOLE_DIAMETER,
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
    // The ranges are the cut stage's own (CutOptions).
    let option = |e: OptionError| ctx.err(&format!("cut.{}", e.option), e.reason);
    let margin = check_margin(raw.margin.unwrap_or(d.margin), sheet).map_err(option)?;
    let joint_widening = match raw.joint_widening {
        None => d.joint_widening,
        Some(v) => check_joint_widening(v).map_err(option)?,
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
