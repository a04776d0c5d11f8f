//! The surface stage: the job's B-spline/NURBS target surface, tessellated, and
//! `target_surface.json`.

use std::path::Path;

use crate::export::metrics::SurfaceMetrics;
use crate::export::records::{write_record, MeshRecord, MESH_FORMAT};
use crate::geom::bspline::{preprocess_saddle, BSplineSurface};
use crate::geom::mesh::TriMesh;
use crate::job::manifest::{Job, SurfaceNet, SurfaceSpec};
use crate::job::outcome::{InStage, JobFailure, Stage};

/// Builds and tessellates a job's target surface.
pub fn build_target_surface(job: &Job, spec: &SurfaceSpec) -> Result<TriMesh, JobFailure> {
    use nalgebra::Vector3;
    let (points, n_u, n_v) = match &spec.net {
        SurfaceNet::File(path) => {
            let net =
                crate::import::surface::read_control_net(path).in_stage_bare(Stage::Surface)?;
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
    let knots = |given: &Option<Vec<f64>>, n: usize, p: usize| -> Result<Vec<f64>, JobFailure> {
        match given {
            Some(k) => Ok(k.clone()),
            None => {
                crate::geom::bspline::clamped_uniform_knots(n, p).in_stage(Stage::Surface, context)
            }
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
    .in_stage(Stage::Surface, context)?;
    surface
        .tessellate(spec.tessellation, spec.tessellation)
        .in_stage(Stage::Surface, context)
}

/// The surface stage: tessellates the surface and writes `target_surface.json`.
pub fn run_surface(
    job: &Job,
    spec: &SurfaceSpec,
    dir: &Path,
) -> Result<(TriMesh, SurfaceMetrics), JobFailure> {
    let mesh = build_target_surface(job, spec)?;
    tracing::info!(
        vertices = mesh.vertices().len(),
        faces = mesh.faces().len(),
        "target surface tessellated"
    );
    let record = MeshRecord {
        format: MESH_FORMAT,
        vertices: mesh.vertices().iter().map(|v| [v.x, v.y, v.z]).collect(),
        faces: mesh.faces().to_vec(),
    };
    write_record(&dir.join("target_surface.json"), &record, job.output.pretty)
        .in_stage_bare(Stage::Surface)?;
    let metrics = SurfaceMetrics {
        vertices: mesh.vertices().len(),
        faces: mesh.faces().len(),
        bbox_diagonal: mesh.bbox_diagonal(),
    };
    Ok((mesh, metrics))
}
