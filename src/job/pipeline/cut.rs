//! The cut stage at the job edge: the flat state's beams nested onto laser-cut sheets
//! (`cut_sheet_NN.svg`, `cut_layout.svg`).

use std::path::Path;

use crate::export::metrics::CutMetrics;
use crate::job::manifest::Job;
use crate::job::outcome::{InStage, JobFailure, Stage};
use crate::linkage::model::Linkage;
use crate::rod::material::Material;
use crate::stages::cut::{cut_layout, CutError, CutOptions, Nesting};

/// Checks, before any expensive stage, that the beams of the design as given fit the job's
/// sheet (and that its holes fit its beams): the optimised design's beams are of the same size,
/// so a sheet too small for these fails the job now rather than after its optimisation. Only
/// those two failures are reported here; what depends on the final geometry (an outline that
/// overlaps itself) is left to the cut stage.
pub fn check_sheet_fits(
    job: &Job,
    material: &Material,
    rods: &[usize],
    linkage: &Linkage,
) -> Result<(), JobFailure> {
    if !job.output.cut_sheets {
        return Ok(());
    }
    match cut_layout(linkage, rods, &cut_options(job, material)) {
        Err(e @ (CutError::TooLarge { .. } | CutError::HoleTooLarge { .. })) => {
            Err(e).in_stage(Stage::Cut, || {
                format!(
                    "{}: key `cut.sheet` (checked on the design as given, before its deployment)",
                    job.place_of("cut.sheet")
                )
            })
        }
        _ => Ok(()),
    }
}

/// The beams' width in the flat plane (job units): d2 is the joint normal, so the section's
/// extent along d1.
pub fn beam_width_in_plane(material: &Material) -> f64 {
    let (lo, hi) = material
        .boundary_points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.x), hi.max(p.x))
        });
    hi - lo
}

/// The cut stage's options from `[cut]`, the job's units and the section's width.
fn cut_options(job: &Job, material: &Material) -> CutOptions {
    let mm_per_unit = job.units.to_mm();
    let beam_width = beam_width_in_plane(material) * mm_per_unit;
    let spec = &job.cut;
    CutOptions {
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
    }
}

/// Nests the flat state's beams onto sheets and writes the cutting files.
pub fn write_cut_sheets(
    job: &Job,
    material: &Material,
    rods: &[usize],
    linkage: &Linkage,
    dir: &Path,
) -> Result<CutMetrics, JobFailure> {
    let options = cut_options(job, material);
    let (spec, beam_width) = (&job.cut, options.beam_width);
    let layout = cut_layout(linkage, rods, &options).in_stage(Stage::Cut, || job.at_key("cut"))?;
    let mut files = crate::export::cut_svg::write_cut_files(dir, &layout, &job.name)
        .in_stage_bare(Stage::Cut)?;
    if job.output.cut_dxf {
        files.extend(
            crate::export::cut_dxf::write_cut_dxf_files(dir, &layout).in_stage_bare(Stage::Cut)?,
        );
    }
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
