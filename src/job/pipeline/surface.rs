//! The surface stage: the job's B-spline/NURBS target surface, tessellated, and
//! `target_surface.json`.

use std::path::Path;

use crate::export::metrics::SurfaceMetrics;
use crate::export::records::{write_record, MeshRecord, MESH_FORMAT};
use crate::geom::bspline::{preprocess_saddle, BSplineError, BSplineSurface};
use crate::geom::mesh::TriMesh;
use crate::geom::surface_examples::{
    double_bumps_net, three_bumps_net, DOUBLE_BUMPS_NET, THREE_BUMPS_NET,
};
use crate::job::manifest::{Job, SurfaceGenerator, SurfaceNet, SurfaceSpec};
use crate::job::outcome::{InStage, JobFailure, Stage, StageError};

/// The job key that gives the control net.
fn net_key(spec: &SurfaceSpec) -> &'static str {
    match spec.net {
        SurfaceNet::File(_) => "surface.path",
        SurfaceNet::Inline { .. } => "surface.control_points",
        SurfaceNet::Generator(_) => "surface.generator",
        SurfaceNet::Mesh { .. } => "surface.mesh",
    }
}

/// The job key a surface construction error is about.
fn surface_error_key(spec: &SurfaceSpec, e: &BSplineError) -> String {
    match e {
        BSplineError::Degree { degree } if *degree == spec.degree_v && *degree != spec.degree_u => {
            "surface.degree_v".into()
        }
        BSplineError::Degree { .. } => "surface.degree_u".into(),
        BSplineError::KnotCount { dir, .. }
        | BSplineError::NonFiniteKnot { dir, .. }
        | BSplineError::KnotsDecreasing { dir, .. }
        | BSplineError::EmptyDomain { dir } => format!("surface.knots_{dir}"),
        BSplineError::WeightCount { .. } | BSplineError::NonPositiveWeight { .. } => {
            "surface.weights".into()
        }
        BSplineError::TooFewSamples { .. } => "surface.tessellation".into(),
        _ => net_key(spec).into(),
    }
}

/// Builds a job's B-spline/NURBS target surface, refusing a degenerate net (one whose surface
/// has no area).
pub fn build_surface(job: &Job, spec: &SurfaceSpec) -> Result<BSplineSurface, JobFailure> {
    use nalgebra::Vector3;
    let (points, n_u, n_v) = match &spec.net {
        SurfaceNet::File(path) => {
            let net = crate::import::surface::read_control_net(path)
                .in_stage(Stage::Surface, || job.at_key("surface.path"))?;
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
        SurfaceNet::Generator(SurfaceGenerator::DoubleBumps) => {
            let (n_u, n_v) = DOUBLE_BUMPS_NET;
            (double_bumps_net(), n_u, n_v)
        }
        SurfaceNet::Generator(SurfaceGenerator::ThreeBumps) => {
            let (n_u, n_v) = THREE_BUMPS_NET;
            (three_bumps_net(), n_u, n_v)
        }
        SurfaceNet::Mesh { .. } => {
            return Err(JobFailure::stage_bare(
                Stage::Surface,
                StageError::Invalid(format!(
                    "{}: a target mesh is no parametric surface; this stage needs a control net",
                    job.at_key("surface.mesh")
                )),
            ))
        }
    };
    let points = if spec.preprocess_saddle {
        preprocess_saddle(&points)
    } else {
        points
    };
    let fail = |e: BSplineError| {
        let key = surface_error_key(spec, &e);
        JobFailure::stage(Stage::Surface, job.at_key(&key), e)
    };
    let knots = |given: &Option<Vec<f64>>, n: usize, p: usize| -> Result<Vec<f64>, JobFailure> {
        match given {
            Some(k) => Ok(k.clone()),
            None => crate::geom::bspline::clamped_uniform_knots(n, p).map_err(fail),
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
    .map_err(fail)?;
    let mesh = surface.tessellate(8, 8).map_err(fail)?;
    let area: f64 = mesh
        .faces()
        .iter()
        .map(|f| {
            let v = mesh.vertices();
            (v[f[1]] - v[f[0]]).cross(&(v[f[2]] - v[f[0]])).norm() / 2.0
        })
        .sum();
    let diagonal = mesh.bbox_diagonal();
    if area.is_nan() || area <= 1e-9 * diagonal * diagonal {
        let key = net_key(spec);
        return Err(JobFailure::stage(
            Stage::Surface,
            job.at_key(key),
            StageError::Invalid(format!(
                "the control net is degenerate: its surface has no area (area {area:.3e}, bounding-box diagonal {diagonal:.3e})"
            )),
        ));
    }
    Ok(surface)
}

/// Builds and tessellates a job's target surface.
pub fn build_target_surface(job: &Job, spec: &SurfaceSpec) -> Result<TriMesh, JobFailure> {
    if let SurfaceNet::Mesh { path, scale } = &spec.net {
        return read_target_mesh(job, path, *scale);
    }
    let surface = build_surface(job, spec)?;
    surface
        .tessellate(spec.tessellation, spec.tessellation)
        .in_stage(Stage::Surface, || job.at_key("surface.tessellation"))
}

/// A target mesh file, scaled into the job's units.
fn read_target_mesh(job: &Job, path: &Path, scale: f64) -> Result<TriMesh, JobFailure> {
    let file = crate::import::mesh_file::read_mesh_file(path)
        .in_stage(Stage::Surface, || job.at_key("surface.mesh"))?;
    let vertices: Vec<[f64; 3]> = file.vertices.iter().map(|v| v.map(|c| c * scale)).collect();
    TriMesh::from_arrays(&vertices, &file.triangles)
        .in_stage(Stage::Surface, || job.at_key("surface.mesh"))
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
        vertices: mesh.vertex_arrays(),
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
