//! Runs one validated job: builds its inputs from files, calls the stages, writes the results.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result};

use crate::design::spline_map::SplineMapOptions;
use crate::export::atomic::{write_atomic, write_json_atomic};
use crate::export::design_json::{design_json, MaterialOut};
use crate::export::metrics::{Metrics, StageMetrics, SurfaceMetrics, METRICS_FORMAT};
use crate::geom::bspline::{preprocess_saddle, BSplineSurface};
use crate::geom::mesh::TriMesh;
use crate::geom::network::{CurveNetwork, NetworkCurve, PlanarDesign};
use crate::job::manifest::{Job, LayoutSource, SurfaceNet, SurfaceSpec};
use crate::rod::material::{Material, StoredMaterial};
use crate::rod::section::SectionOptions;
use crate::stages::layout::{flat_design_from_planar, FlatDesign, LayoutOptions};

/// Receives the name of each stage as it starts (the CLI shows it on the job's progress bar).
pub trait StageObserver: Sync {
    fn stage(&self, stage: &str);
}

/// An observer that ignores everything (tests, library use).
pub struct Quiet;

impl StageObserver for Quiet {
    fn stage(&self, _stage: &str) {}
}

/// Default discretisation when neither the job nor the design file gives one (MATH.md §0, §1.5).
const DEFAULT_SUBDIVISION: usize = 10;
const DEFAULT_MULT: usize = 5;

/// Builds the planar design of a job whose layout is spline based.
fn planar_design(job: &Job) -> Result<(PlanarDesign, Option<usize>, Option<usize>)> {
    use crate::geom::layout;
    let icp = |n: usize, k: usize| vec![k; n];
    Ok(match &job.layout.source {
        LayoutSource::Reference { path } => anyhow::bail!(
            "{}: a reference linkage carries no spline design",
            path.display()
        ),
        LayoutSource::CurvesFile { path } => {
            let file = crate::import::cshell::read_cshell_design(path)?;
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
                Some(o) if o.len() != m => anyhow::bail!(
                    "{}: key `layout.offsets`: expected {m} offsets (one per interior control point), found {}",
                    job.file.display(),
                    o.len()
                ),
                Some(o) => q.extend_from_slice(o),
                None => q.extend(std::iter::repeat_n(0.0, m)),
            }
            let design = PlanarDesign::new(network, q)
                .with_context(|| format!("{}: key `layout.curves`", job.file.display()))?;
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
            })?;
            let design = match mobius {
                Some(m) => {
                    let c = |v: [f64; 2]| nalgebra::Complex::new(v[0], v[1]);
                    let map = layout::MobiusMap::new(c(m.a), c(m.b), c(m.c), c(m.d))?;
                    layout::mobius_transform(&grid, &map)?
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
            })?,
            None,
            None,
        ),
    })
}

/// The layout stage with its file inputs. Returns the flat design and, for reference
/// linkages, the material stored in the file.
pub fn build_flat_design(job: &Job) -> Result<FlatDesign> {
    Ok(build_flat_design_and_material(job)?.0)
}

fn build_flat_design_and_material(job: &Job) -> Result<(FlatDesign, Option<StoredMaterial>)> {
    if let LayoutSource::Reference { path } = &job.layout.source {
        let linkage = crate::import::linkage::read_reference_linkage(path)?;
        return Ok((
            linkage.to_flat_design(),
            Some(linkage.homogeneous_material.to_stored()),
        ));
    }
    let (design, file_subdivision, file_mult) = planar_design(job)?;
    let options = LayoutOptions {
        spline: SplineMapOptions {
            subdivision: job
                .layout
                .subdivision
                .or(file_subdivision)
                .unwrap_or(DEFAULT_SUBDIVISION),
            mult: job.layout.mult.or(file_mult).unwrap_or(DEFAULT_MULT),
        },
        check_intersections: job.layout.check_intersections,
    };
    let flat = flat_design_from_planar(design, &options)
        .with_context(|| format!("{}: key `layout`", job.file.display()))?;
    Ok((flat, None))
}

/// Builds and tessellates a job's target surface.
fn build_target_surface(job: &Job, spec: &SurfaceSpec) -> Result<TriMesh> {
    use nalgebra::Vector3;
    let (points, n_u, n_v) = match &spec.net {
        SurfaceNet::File(path) => {
            let net = crate::import::surface::read_control_net(path)?;
            (net.points, net.n_u, net.n_v)
        }
        SurfaceNet::Inline {
            points,
            size_u,
            size_v,
        } => (
            points
                .iter()
                .map(|p| Vector3::new(p[0], p[1], p[2]))
                .collect(),
            *size_u,
            *size_v,
        ),
    };
    let points = if spec.preprocess_saddle {
        preprocess_saddle(&points)
    } else {
        points
    };
    let context = || format!("{}: key `surface`", job.file.display());
    let knots = |given: &Option<Vec<f64>>, n: usize, p: usize| -> Result<Vec<f64>> {
        match given {
            Some(k) => Ok(k.clone()),
            None => crate::geom::bspline::clamped_uniform_knots(n, p).with_context(context),
        }
    };
    let surface = BSplineSurface::new(
        spec.degree_u,
        spec.degree_v,
        n_u,
        n_v,
        knots(&spec.knots_u, n_u, spec.degree_u)?,
        knots(&spec.knots_v, n_v, spec.degree_v)?,
        points,
        spec.weights.clone(),
    )
    .with_context(context)?;
    surface
        .tessellate(spec.tessellation, spec.tessellation)
        .with_context(context)
}

/// Runs every stage of `job`, writing into `dir` (a staging folder; the caller commits it).
/// `metrics.json` is written last and marks the folder complete.
pub fn execute(
    job: &Job,
    dir: &Path,
    job_hash: &str,
    observer: &dyn StageObserver,
) -> Result<Metrics> {
    let started = Instant::now();
    let mut stages = BTreeMap::new();

    let job_text = std::fs::read(&job.file)
        .with_context(|| format!("cannot read job file {}", job.file.display()))?;
    write_atomic(&dir.join("job.toml"), &job_text)?;

    observer.stage("layout");
    let t = Instant::now();
    let (flat, stored_material) = build_flat_design_and_material(job)?;
    stages.insert(
        "layout".to_string(),
        StageMetrics {
            wall_time_s: t.elapsed().as_secs_f64(),
        },
    );
    tracing::info!(
        joints = flat.num_joints,
        rods = flat.num_rods,
        segments = flat.segments.len(),
        "layout ready"
    );

    observer.stage("material");
    let t = Instant::now();
    let material = match (&job.material, &stored_material) {
        (Some(spec), _) => Material::with_options(
            spec.young_modulus,
            spec.poisson_ratio,
            &spec.cross_section,
            &SectionOptions {
                stiff_axis: spec.stiff_axis,
                ..SectionOptions::default()
            },
        )
        .with_context(|| format!("{}: key `material`", job.file.display()))?,
        (None, Some(stored)) => Material::from_stored(stored)
            .with_context(|| format!("{}: the stored material", job.file.display()))?,
        (None, None) => anyhow::bail!(
            "{}: key `material`: missing; this layout source stores no material",
            job.file.display()
        ),
    };
    stages.insert(
        "material".to_string(),
        StageMetrics {
            wall_time_s: t.elapsed().as_secs_f64(),
        },
    );
    tracing::info!(
        EA = material.stretching_stiffness,
        GJ = material.twisting_stiffness,
        B1 = material.bending_stiffness[0],
        B2 = material.bending_stiffness[1],
        "material ready"
    );

    let mut target_surface = None;
    if let Some(spec) = &job.surface {
        observer.stage("surface");
        let t = Instant::now();
        let mesh = build_target_surface(job, spec)?;
        tracing::info!(
            vertices = mesh.vertices().len(),
            faces = mesh.faces().len(),
            "target surface tessellated"
        );
        let value = serde_json::json!({
            "format": "cshell-batch-mesh/1",
            "V": mesh.vertices().iter().map(|v| [v.x, v.y, v.z]).collect::<Vec<_>>(),
            "F": mesh.faces(),
        });
        write_json_atomic(&dir.join("target_surface.json"), &value, job.output.pretty)?;
        target_surface = Some(SurfaceMetrics {
            vertices: mesh.vertices().len(),
            faces: mesh.faces().len(),
            bbox_diagonal: mesh.bbox_diagonal(),
        });
        stages.insert(
            "surface".to_string(),
            StageMetrics {
                wall_time_s: t.elapsed().as_secs_f64(),
            },
        );
    }

    if job.output.flat_json {
        observer.stage("write flat.json");
        let value = design_json(
            &job.name,
            job.units.name(),
            &flat,
            MaterialOut {
                spec: job.material.as_ref(),
                derived: Some(serde_json::json!({
                    "young_modulus": material.young_modulus,
                    "shear_modulus": material.shear_modulus,
                    "area": material.area,
                    "stretching_stiffness": material.stretching_stiffness,
                    "twisting_stiffness": material.twisting_stiffness,
                    "bending_stiffness": material.bending_stiffness,
                    "moment_of_inertia": material.moment_of_inertia,
                    "torsion_stress_coefficient": material.torsion_stress_coefficient,
                    "cross_section_height": material.cross_section_height,
                })),
            },
        )?;
        write_json_atomic(&dir.join("flat.json"), &value, job.output.pretty)?;
    }

    let metrics = Metrics {
        format: METRICS_FORMAT.to_string(),
        job: job.name.clone(),
        job_hash: job_hash.to_string(),
        complete: true,
        tool_version: env!("CARGO_PKG_VERSION").to_string(),
        units: job.units.name().to_string(),
        num_joints: flat.num_joints,
        num_rods: flat.num_rods,
        num_segments: flat.segments.len(),
        n_q: flat.n_q(),
        target_surface,
        stages,
        wall_time_s: started.elapsed().as_secs_f64(),
    };
    write_json_atomic(&dir.join("metrics.json"), &metrics, true)?;
    Ok(metrics)
}
