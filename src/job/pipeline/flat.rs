//! The flat state at the job edge: `flat.json`, the linkage built from the layout (in clean
//! mode its own rest state), the target mesh its attraction and deviation use, and the flat
//! equilibrium the flat-state outputs are evaluated on.

use std::path::Path;

use crate::export::design_json::{design_json, MaterialOut};
use crate::export::records::write_record;
use crate::export::ExportError;
use crate::geom::mesh::TriMesh;
use crate::import::linkage::ReferenceLinkage;
use crate::job::manifest::{Job, LayoutSource};
use crate::job::outcome::{InStage, JobFailure, Stage};
use crate::linkage::flat_design::FlatDesign;
use crate::linkage::model::Linkage;
use crate::rod::material::Material;
use crate::stages::deploy::{flat_equilibrium, linkage_from_design, stress_free_flat};

/// Writes `file` (`flat.json`): the flat design with the job's material and its derived
/// stiffnesses.
pub fn write_flat_json(
    job: &Job,
    flat: &FlatDesign,
    material: &Material,
    dir: &Path,
    file: &str,
) -> Result<(), JobFailure> {
    let path = dir.join(file);
    let mut value = design_json(
        &job.name,
        job.units.name(),
        flat,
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
    )
    .map_err(ExportError::serialise(&path))
    .in_stage_bare(Stage::Layout)?;
    // In clean mode the simulated rest state is the assembled flat linkage, not the design's
    // rest quantities this file holds; the field says which one applies.
    value["rest_state"] = serde_json::json!(if job.layout.clean_rest_state {
        "clean"
    } else {
        "reference"
    });
    write_record(&path, &value, job.output.pretty).in_stage_bare(Stage::Layout)
}

/// The linkage of the layout: the stored one for reference layouts, else assembled from the
/// flat design; in clean mode relaxed into its own rest state.
pub fn build_linkage(
    job: &Job,
    flat: &FlatDesign,
    reference: Option<&ReferenceLinkage>,
    material: &Material,
) -> Result<Linkage, JobFailure> {
    let linkage = match reference {
        Some(r) => r.to_linkage().in_stage(Stage::Linkage, || {
            format!("{}: cannot build the linkage", job.at_key("layout.path"))
        })?,
        None => linkage_from_design(flat, material).in_stage(Stage::Linkage, || {
            format!("{}: cannot build the linkage", job.at_key("layout"))
        })?,
    };
    if !job.layout.clean_rest_state {
        return Ok(linkage);
    }
    let (clean, iterations) = stress_free_flat(linkage).in_stage(Stage::Linkage, || {
        format!(
            "{}: the clean flat state is not an equilibrium",
            job.at_key("layout.rest_state")
        )
    })?;
    tracing::info!(
        iterations,
        "clean rest state: the assembled flat linkage is its own rest state"
    );
    Ok(clean)
}

/// The attraction target and exported target surface: the job's `[surface]`, else the layout
/// file's stored target mesh.
pub fn target_mesh(
    job: &Job,
    surface: Option<TriMesh>,
    reference: Option<&ReferenceLinkage>,
) -> Result<Option<TriMesh>, JobFailure> {
    Ok(match (surface, reference, &job.layout.source) {
        (Some(m), _, _) => Some(m),
        (None, Some(r), _) => Some(
            TriMesh::from_arrays(&r.target_surface.vertices, &r.target_surface.faces)
                .in_stage(Stage::Surface, || {
                    format!("{}: the target surface", job.at_key("layout.path"))
                })?,
        ),
        (None, None, LayoutSource::CurvesFile { path }) => {
            match crate::import::cshell::read_cshell_design(path)
                .in_stage_bare(Stage::Surface)?
                .target_mesh
            {
                Some(m) => Some(
                    TriMesh::from_arrays(&m.vertices, &m.faces).in_stage(Stage::Surface, || {
                        format!("{}: the target mesh", job.at_key("layout.path"))
                    })?,
                ),
                None => None,
            }
        }
        _ => None,
    })
}

/// The target joints a curves file stores with its target mesh (`targetJP`), when that mesh is
/// the job's target (no `[surface]`): the authors' target joints of the design, which their
/// attracted deployment and optimisation use with `ω_J` (MATH.md §6.2 checks `initE0` with
/// them). `None` for other layouts, a file without them, or a job with its own surface.
pub fn stored_target_joints(
    job: &Job,
    has_surface: bool,
) -> Result<Option<Vec<nalgebra::Vector3<f64>>>, JobFailure> {
    let LayoutSource::CurvesFile { path } = &job.layout.source else {
        return Ok(None);
    };
    if has_surface {
        return Ok(None);
    }
    let file = crate::import::cshell::read_cshell_design(path).in_stage_bare(Stage::Surface)?;
    Ok(file
        .target_mesh
        .filter(|m| !m.target_joints.is_empty())
        .map(|m| {
            m.target_joints
                .iter()
                .map(|p| nalgebra::Vector3::new(p[0], p[1], p[2]))
                .collect()
        }))
}

/// The flat state as it rests once assembled: the flat equilibrium (the linkage as built from
/// a spline design is not exactly at equilibrium, docs/design/MATH.md §1.7).
pub fn relaxed_flat_state(job: &Job, linkage: &Linkage) -> Result<Linkage, JobFailure> {
    let (relaxed, iterations) =
        flat_equilibrium(linkage.clone()).in_stage(Stage::FlatEquilibrium, || {
            format!(
                "{}: the flat equilibrium did not converge",
                job.file.display()
            )
        })?;
    tracing::debug!(iterations, "flat equilibrium for stresses and meshes");
    Ok(relaxed)
}
