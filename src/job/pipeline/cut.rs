//! The cut stage at the job edge: the flat state's beams nested onto laser-cut sheets
//! (`cut_sheet_NN.svg`, `cut_layout.svg`).

use std::path::Path;

use crate::export::metrics::CutMetrics;
use crate::job::manifest::Job;
use crate::job::outcome::{InStage, JobFailure, Stage};
use crate::linkage::model::Linkage;
use crate::rod::material::Material;
use crate::stages::cut::{cut_layout, CutOptions, Nesting};

/// Nests the flat state's beams onto sheets and writes the cutting files.
pub fn write_cut_sheets(
    job: &Job,
    material: &Material,
    rods: &[usize],
    linkage: &Linkage,
    dir: &Path,
) -> Result<CutMetrics, JobFailure> {
    let mm_per_unit = job.units.to_mm();
    // d2 is the joint normal, so the section's extent along d1 lies in the flat plane.
    let (lo, hi) = material
        .boundary_points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.x), hi.max(p.x))
        });
    let beam_width = (hi - lo) * mm_per_unit;
    let spec = &job.cut;
    let options = CutOptions {
        mm_per_unit,
        beam_width,
        joint_widening: spec.joint_widening,
        hole_diameter: spec.hole_diameter,
        sheet: spec.sheet,
        margin: spec.margin,
        spacing: spec.spacing,
        label_height: spec
            .label_height
            .unwrap_or_else(|| (0.4 * beam_width).min(5.0)),
        nesting: if spec.skyline {
            Nesting::Skyline
        } else {
            Nesting::Shelf
        },
    };
    let layout = cut_layout(linkage, rods, &options)
        .in_stage(Stage::Cut, || format!("{}: key `cut`", job.file.display()))?;
    let files = crate::export::cut_svg::write_cut_files(dir, &layout, &job.name)
        .in_stage_bare(Stage::Cut)?;
    tracing::info!(
        sheets = layout.sheets.len(),
        beams = layout.assembled.len(),
        beam_width_mm = beam_width,
        "laser-cut sheets written"
    );
    Ok(CutMetrics {
        sheets: layout.sheets.len(),
        beams: layout.assembled.len(),
        sheet_mm: spec.sheet,
        beam_width_mm: beam_width,
        files: files.iter().map(|f| f.display().to_string()).collect(),
    })
}
