//! The layout stage at the job edge: the planar design a job names (a C-shell design file,
//! inline curves or a generator) through the spline map into the flat design, or a stored
//! reference linkage.

use crate::design::fit::{fit_design, FitOptions};
use crate::design::spline_map::SplineMapOptions;
use crate::export::metrics::FitMetrics;
use crate::geom::network::{CurveNetwork, NetworkCurve, PlanarDesign};
use crate::import::linkage::ReferenceLinkage;
use crate::job::manifest::{Job, LayoutSource};
use crate::job::outcome::{InStage, JobFailure, Stage, StageError};
use crate::linkage::flat_design::FlatDesign;
use crate::stages::flatten::Flattened;
use crate::stages::layout::{flat_design_from_planar, LayoutOptions};

/// The flat design of a job and, for reference layouts, the stored linkage it came from.
pub struct LayoutInput {
    pub flat: FlatDesign,
    pub reference: Option<ReferenceLinkage>,
    /// With `design = "fit"`: the residual of the spline design fitted to the stored linkage
    /// (the linkage is then built from `flat`, not from the stored state).
    pub fit: Option<FitMetrics>,
}

/// Builds the planar design of a job whose layout is spline based, with the subdivision and
/// oversampling factor its design file gives (if any).
fn planar_design(
    job: &Job,
    flattened: Option<&Flattened>,
) -> Result<(PlanarDesign, Option<usize>, Option<usize>), JobFailure> {
    use crate::geom::layout;
    let icp = |n: usize, k: usize| vec![k; n];
    Ok(match &job.layout.source {
        LayoutSource::Flatten => match flattened {
            Some(f) => (f.design.clone(), None, None),
            None => (
                super::flatten::run_flatten(job, &super::Quiet)?.design,
                None,
                None,
            ),
        },
        LayoutSource::Reference { path, .. } => {
            return Err(JobFailure::stage_bare(
                Stage::Layout,
                StageError::Invalid(format!(
                    "{}: a reference linkage carries no spline design",
                    path.display()
                )),
            ))
        }
        LayoutSource::CurvesFile { path } => {
            let file = crate::import::cshell::read_cshell_design(path)
                .in_stage(Stage::Layout, || job.at_key("layout.path"))?;
            (file.design, Some(file.subdivision), Some(file.mult))
        }
        LayoutSource::InlineCurves {
            joints,
            curves,
            families,
            interior_control_points,
            offsets,
        } => {
            let network = CurveNetwork {
                num_joints: joints.len(),
                curves: curves
                    .iter()
                    .zip(families)
                    .map(|(c, f)| NetworkCurve {
                        joints: c.clone(),
                        family: *f,
                        interior_control_points: icp(c.len() - 1, *interior_control_points),
                    })
                    .collect(),
            };
            let mut q: Vec<f64> = joints.iter().flat_map(|p| [p[0], p[1]]).collect();
            let m = network.num_offsets();
            match offsets {
                Some(o) if o.len() != m => {
                    return Err(JobFailure::stage_bare(
                        Stage::Layout,
                        StageError::Invalid(format!(
                            "{}: expected {m} offsets (one per interior control point), found {}",
                            job.at_key("layout.offsets"),
                            o.len()
                        )),
                    ))
                }
                Some(o) => q.extend_from_slice(o),
                None => q.extend(std::iter::repeat_n(0.0, m)),
            }
            let design = PlanarDesign::new(network, q)
                .in_stage(Stage::Layout, || job.at_key("layout.curves"))?;
            (design, None, None)
        }
        LayoutSource::Grid {
            rows,
            columns,
            spacing,
            angle_deg,
            interior_control_points,
            mobius,
        } => {
            let grid = layout::regular_grid(&layout::RegularGrid {
                n_u: *rows,
                n_v: *columns,
                spacing_u: *spacing,
                spacing_v: *spacing,
                angle: angle_deg.to_radians(),
                interior_control_points: *interior_control_points,
            })
            .in_stage(Stage::Layout, || {
                job.at_keys(&[
                    "layout.rows",
                    "layout.columns",
                    "layout.spacing",
                    "layout.angle_deg",
                ])
            })?;
            let design = match mobius {
                Some(m) => {
                    let c = |v: [f64; 2]| nalgebra::Complex::new(v[0], v[1]);
                    let at_keys = || job.at_key("layout.mobius");
                    let map = layout::MobiusMap::new(c(m.a), c(m.b), c(m.c), c(m.d))
                        .in_stage(Stage::Layout, at_keys)?;
                    layout::mobius_transform(&grid, &map).in_stage(Stage::Layout, at_keys)?
                }
                None => grid,
            };
            (design, None, None)
        }
        LayoutSource::Rhombus {
            rows,
            columns,
            spacing,
            interior_control_points,
        } => (
            layout::rhombus_grid(&layout::RhombusGrid {
                n_x: *columns,
                n_y: *rows,
                spacing_x: *spacing,
                spacing_y: *spacing,
                interior_control_points: *interior_control_points,
            })
            .in_stage(Stage::Layout, || {
                job.at_keys(&["layout.rows", "layout.columns", "layout.spacing"])
            })?,
            None,
            None,
        ),
        LayoutSource::Radial {
            spokes,
            rings,
            inner_radius,
            outer_radius,
            interior_control_points,
        } => (
            layout::radial_grid(&layout::RadialGrid {
                num_spokes: *spokes,
                num_rings: *rings,
                inner_radius: *inner_radius,
                outer_radius: *outer_radius,
                twist: 0.0,
                interior_control_points: *interior_control_points,
            })
            .in_stage(Stage::Layout, || {
                job.at_keys(&[
                    "layout.spokes",
                    "layout.rings",
                    "layout.inner_radius",
                    "layout.outer_radius",
                ])
            })?,
            None,
            None,
        ),
    })
}

/// The layout stage; for reference layouts also the imported linkage itself. A flatten layout
/// is planarised here.
pub fn build_layout(job: &Job) -> Result<LayoutInput, JobFailure> {
    build_layout_with(job, None)
}

/// The layout stage; `flattened` is the flatten stage's result of a flatten layout when the
/// caller ran it already.
pub fn build_layout_with(
    job: &Job,
    flattened: Option<&Flattened>,
) -> Result<LayoutInput, JobFailure> {
    if let LayoutSource::Reference { path, fit } = &job.layout.source {
        let linkage = crate::import::linkage::read_reference_linkage(path)
            .in_stage(Stage::Layout, || job.at_key("layout.path"))?;
        let stored = linkage.to_flat_design();
        let Some(interior_control_points) = *fit else {
            return Ok(LayoutInput {
                flat: stored,
                reference: Some(linkage),
                fit: None,
            });
        };
        let (flat, metrics) = fitted_design(job, &stored, interior_control_points)?;
        return Ok(LayoutInput {
            flat,
            reference: Some(linkage),
            fit: Some(metrics),
        });
    }
    let (design, file_subdivision, file_mult) = planar_design(job, flattened)?;
    let defaults = SplineMapOptions::default();
    let options = LayoutOptions {
        spline: SplineMapOptions {
            subdivision: job
                .layout
                .subdivision
                .or(file_subdivision)
                .unwrap_or(defaults.subdivision),
            mult: job.layout.mult.or(file_mult).unwrap_or(defaults.mult),
        },
        check_intersections: job.layout.check_intersections,
    };
    let flat = flat_design_from_planar(design, &options)
        .in_stage(Stage::Layout, || job.at_key("layout"))?;
    Ok(LayoutInput {
        flat,
        reference: None,
        fit: None,
    })
}

/// `design = "fit"`: spline design variables fitted to a stored flat linkage (docs/design/MATH.md
/// §8.11), evaluated into the flat design the later stages build their linkage from.
fn fitted_design(
    job: &Job,
    stored: &FlatDesign,
    interior_control_points: usize,
) -> Result<(FlatDesign, FitMetrics), JobFailure> {
    let context = || job.at_key("layout.design");
    let options = FitOptions {
        interior_control_points,
        spline: SplineMapOptions {
            subdivision: stored.subdivision,
            ..SplineMapOptions::default()
        },
        ..FitOptions::default()
    };
    let fit = fit_design(stored, &options).in_stage(Stage::Layout, context)?;
    tracing::info!(
        n_q = fit.design.q.len(),
        iterations = fit.iterations,
        converged = fit.converged,
        kappa_max = fit.kappa_max_abs,
        kappa_rms = fit.kappa_rms,
        length_max = fit.length_max_abs,
        length_rms = fit.length_rms,
        "spline design fitted to the stored linkage"
    );
    if !fit.converged {
        tracing::warn!(stop = ?fit.stop, "the design fit did not converge; its residual is in metrics.json");
    }
    let metrics = FitMetrics {
        interior_control_points,
        n_q: fit.design.q.len(),
        iterations: fit.iterations,
        converged: fit.converged,
        kappa_max_abs: fit.kappa_max_abs,
        kappa_rms: fit.kappa_rms,
        length_max_abs: fit.length_max_abs,
        length_rms: fit.length_rms,
    };
    let flat = flat_design_from_planar(
        fit.design,
        &LayoutOptions {
            spline: options.spline,
            check_intersections: job.layout.check_intersections,
        },
    )
    .in_stage(Stage::Layout, context)?;
    Ok((flat, metrics))
}
