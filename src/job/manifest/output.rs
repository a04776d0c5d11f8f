//! The `[output]` section: which result files a job writes.

use serde::Deserialize;

use super::check::Ctx;
use crate::job::error::JobError;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawOutput {
    pub flat_json: Option<bool>,
    pub pretty: Option<bool>,
    pub meshes: Option<bool>,
    pub cut_sheets: Option<bool>,
    pub cut_dxf: Option<bool>,
    pub plots: Option<bool>,
    pub report: Option<bool>,
    pub viewer: Option<bool>,
    pub ply: Option<String>,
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
    /// Write the same sheets and layout as DXF drawings too (with `cut_sheets`).
    pub cut_dxf: bool,
    /// Write the SVG plots (deployment curves, histograms).
    pub plots: bool,
    /// Write `report.html`.
    pub report: bool,
    /// Give the report its interactive 3D view (`viewer/`, `viewer_models.js`, ≈ 0.8 MB of
    /// scripts plus the models); needs `meshes` and `report`.
    pub viewer: bool,
}

/// `has_cut`: whether the job has a `[cut]` section (which turns the cut sheets on by default).
pub(super) fn validate_output(
    ctx: &Ctx,
    output: Option<&RawOutput>,
    has_cut: bool,
) -> Result<OutputSpec, JobError> {
    Ok(OutputSpec {
        flat_json: output.and_then(|o| o.flat_json).unwrap_or(true),
        pretty: output.and_then(|o| o.pretty).unwrap_or(false),
        meshes: output.and_then(|o| o.meshes).unwrap_or(true),
        // Cutting files only where asked for: a design larger than the default sheet is no
        // reason to fail a job that does not want them.
        cut_sheets: output.and_then(|o| o.cut_sheets).unwrap_or(has_cut),
        cut_dxf: output.and_then(|o| o.cut_dxf).unwrap_or(false),
        plots: output.and_then(|o| o.plots).unwrap_or(true),
        report: output.and_then(|o| o.report).unwrap_or(true),
        viewer: output.and_then(|o| o.viewer).unwrap_or(true),
        ply_ascii: match output.and_then(|o| o.ply.as_deref()) {
            None | Some("binary") => false,
            Some("ascii") => true,
            Some(other) => {
                return Err(ctx.err(
                    "output.ply",
                    format!("expected \"binary\" or \"ascii\", found \"{other}\""),
                ))
            }
        },
    })
}
