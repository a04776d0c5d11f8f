//! Mesh outputs: `beams_<state>.{ply,obj}`, `centerlines_<state>.obj`, `stiffness_mode.ply`
//! and `target_surface.ply`.

use std::path::Path;

use crate::export::mesh::{
    beam_mesh, write_obj, write_obj_polylines, write_ply, BeamFields, PlyEncoding, PropertyMesh,
};
use crate::geom::mesh::TriMesh;
use crate::job::manifest::{Job, StressState};
use crate::job::outcome::{InStage, JobFailure, Stage, StageError};
use crate::linkage::model::Linkage;
use crate::rod::material::Material;
use crate::stages::stress::LinkageStress;

/// Writes `beams_<state>.{ply,obj}` (with `target_distances[state]`, the PLY carries the
/// distance to the target surface) and `centerlines_<state>.obj` for every state,
/// `stiffness_mode.ply` (the beams of the state whose stiffness was computed, with its lowest
/// mode as per-vertex `mode_x/y/z`) and `target_surface.ply` when there is a target surface.
/// The cross-section swept along `linkage`'s beams with `fields` (`what` names the beams in the
/// error, e.g. "the deployed beams").
fn swept_beams(
    job: &Job,
    linkage: &Linkage,
    material: &Material,
    rods: &[usize],
    fields: &BeamFields<'_>,
    what: &str,
) -> Result<PropertyMesh, JobFailure> {
    beam_mesh(linkage, &material.boundary_points, rods, fields).ok_or_else(|| {
        JobFailure::stage_bare(
            Stage::Meshes,
            StageError::Invalid(format!("{}: cannot sweep {what}", job.file.display())),
        )
    })
}

#[allow(clippy::too_many_arguments)]
pub fn write_meshes(
    job: &Job,
    material: &Material,
    rods: &[usize],
    states: &[(StressState, Linkage)],
    stresses: &[LinkageStress],
    target_distances: &[Option<Vec<Vec<f64>>>],
    target: Option<&TriMesh>,
    stiffness_mode: Option<(&Linkage, &[Vec<[f64; 3]>])>,
    dir: &Path,
) -> Result<(), JobFailure> {
    let encoding = if job.output.ply_ascii {
        PlyEncoding::Ascii
    } else {
        PlyEncoding::BinaryLittleEndian
    };
    for (((state, linkage), st), distance) in states.iter().zip(stresses).zip(target_distances) {
        let name = state.name();
        let fields = BeamFields {
            stress: Some(st),
            target_distance: distance.as_deref(),
            ..BeamFields::default()
        };
        let mesh = swept_beams(
            job,
            linkage,
            material,
            rods,
            &fields,
            &format!("the {name} beams"),
        )?;
        write_ply(&dir.join(format!("beams_{name}.ply")), &mesh, encoding)
            .in_stage_bare(Stage::Meshes)?;
        write_obj(&dir.join(format!("beams_{name}.obj")), &mesh).in_stage_bare(Stage::Meshes)?;
        write_obj_polylines(
            &dir.join(format!("centerlines_{name}.obj")),
            &linkage.centerline_polylines(),
        )
        .in_stage_bare(Stage::Meshes)?;
    }
    if let Some((linkage, mode)) = stiffness_mode {
        let fields = BeamFields {
            mode: Some(mode),
            ..BeamFields::default()
        };
        let mesh = swept_beams(
            job,
            linkage,
            material,
            rods,
            &fields,
            "the beams of the stiffness mode",
        )?;
        write_ply(&dir.join("stiffness_mode.ply"), &mesh, encoding).in_stage_bare(Stage::Meshes)?;
    }
    if let Some(t) = target {
        let mesh = PropertyMesh {
            vertices: t.vertex_arrays(),
            faces: t.faces().to_vec(),
            ..PropertyMesh::default()
        };
        write_ply(&dir.join("target_surface.ply"), &mesh, encoding).in_stage_bare(Stage::Meshes)?;
    }
    Ok(())
}
