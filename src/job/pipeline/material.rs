//! The material stage: the job's `[material]` (cross-section FEM) or the material a reference
//! linkage stores.

use crate::job::manifest::Job;
use crate::job::outcome::{InStage, JobFailure, Stage, StageError};
use crate::rod::material::{Material, StoredMaterial};
use crate::rod::section::{SectionOptions, SectionShape};

/// The job's material with another cross-section (`flatten.cross_section`).
pub fn build_material_with_section(
    job: &Job,
    section: &SectionShape,
) -> Result<Material, JobFailure> {
    let spec = job.material.as_ref().ok_or_else(|| {
        JobFailure::stage_bare(
            Stage::Material,
            StageError::Invalid(format!(
                "{}: needs [material]",
                job.at_key("flatten.cross_section")
            )),
        )
    })?;
    Material::with_options(
        spec.young_modulus,
        spec.poisson_ratio,
        section,
        &SectionOptions {
            stiff_axis: spec.stiff_axis,
            ..SectionOptions::default()
        },
    )
    .in_stage(Stage::Material, || job.at_key("flatten.cross_section"))
}

pub fn build_material(job: &Job, stored: Option<&StoredMaterial>) -> Result<Material, JobFailure> {
    let file = job.file.display();
    let material = match (&job.material, stored) {
        (Some(spec), _) => Material::with_options(
            spec.young_modulus,
            spec.poisson_ratio,
            &spec.cross_section,
            &SectionOptions {
                stiff_axis: spec.stiff_axis,
                ..SectionOptions::default()
            },
        )
        .in_stage(Stage::Material, || job.at_key("material"))?,
        (None, Some(stored)) => Material::from_stored(stored)
            .in_stage(Stage::Material, || format!("{file}: the stored material"))?,
        (None, None) => {
            return Err(JobFailure::stage_bare(
                Stage::Material,
                StageError::Invalid(format!(
                    "{}: missing; this layout source stores no material",
                    job.at_key("material")
                )),
            ))
        }
    };
    tracing::info!(
        EA = material.stretching_stiffness,
        GJ = material.twisting_stiffness,
        B1 = material.bending_stiffness[0],
        B2 = material.bending_stiffness[1],
        "material ready"
    );
    Ok(material)
}
