//! The stress stage at the job edge: von Mises stresses of the evaluated states
//! (docs/design/MATH.md §10) and `stress.json`.

use std::collections::BTreeMap;
use std::path::Path;

use crate::export::metrics::StressMetrics;
use crate::export::records::{
    write_record, RodStressRecord, SegmentStressRecord, StateStressRecord, StressLocation,
    StressRecord, StressSummaryRecord, STRESS_FORMAT,
};
use crate::job::manifest::{Job, StressState};
use crate::job::outcome::{InStage, JobFailure, Stage, StageError};
use crate::linkage::model::Linkage;
use crate::rod::material::Material;
use crate::rod::stress::{SectionStress, VertexStress};
use crate::stages::stress::{linkage_stresses, LinkageStress};

/// Stresses of the given linkage states, in order.
pub fn state_stresses(
    job: &Job,
    material: &Material,
    rods: &[usize],
    states: &[(StressState, Linkage)],
) -> Result<Vec<LinkageStress>, JobFailure> {
    let file = job.file.display();
    let section = SectionStress::of_material(material);
    states
        .iter()
        .map(|(state, linkage)| {
            let st = linkage_stresses(linkage, &section, rods).ok_or_else(|| {
                JobFailure::stage_bare(
                    Stage::Stress,
                    StageError::Invalid(format!(
                        "{file}: the {} linkage has no vertices",
                        state.name()
                    )),
                )
            })?;
            tracing::info!(
                state = state.name(),
                max = st.summary.max,
                median = st.summary.median,
                "von Mises stress"
            );
            Ok(st)
        })
        .collect()
}

fn state_record(st: &LinkageStress) -> StateStressRecord {
    let segments = st
        .segments
        .iter()
        .map(|seg| {
            let pick = |f: fn(&VertexStress) -> f64| {
                seg.reported
                    .iter()
                    .map(|&v| f(&seg.vertices[v]))
                    .collect::<Vec<f64>>()
            };
            SegmentStressRecord {
                vertices: seg.reported.clone(),
                von_mises: pick(|v| v.von_mises),
                normal_max: pick(|v| v.normal_max),
                normal_min: pick(|v| v.normal_min),
                shear_max: pick(|v| v.shear_max),
                axial_strain: pick(|v| v.axial_strain),
                curvature_change: pick(|v| v.curvature_change),
                twist_rate: pick(|v| v.twist_rate),
            }
        })
        .collect();
    StateStressRecord {
        von_mises: (&st.summary).into(),
        max_location: StressLocation {
            segment: st.max_location.0,
            vertex: st.max_location.1,
        },
        per_rod: st
            .per_rod
            .iter()
            .map(|(rod, s)| RodStressRecord {
                rod: *rod,
                summary: StressSummaryRecord::from(s),
            })
            .collect(),
        segments,
    }
}

/// Writes `stress.json` for the states `[stress]` asks for; returns their summaries for
/// `metrics.json`.
pub fn write_stress(
    job: &Job,
    states: &[(StressState, Linkage)],
    stresses: &[LinkageStress],
    dir: &Path,
    wants: &dyn Fn(StressState) -> bool,
) -> Result<BTreeMap<String, StressMetrics>, JobFailure> {
    let mut summaries = BTreeMap::new();
    let mut records = BTreeMap::new();
    for ((state, _), st) in states.iter().zip(stresses) {
        if !wants(*state) {
            continue;
        }
        records.insert(state.name().to_string(), state_record(st));
        summaries.insert(
            state.name().to_string(),
            StressMetrics {
                max: st.summary.max,
                median: st.summary.median,
                p90: st.summary.p90,
                p99: st.summary.p99,
            },
        );
    }
    let record = StressRecord {
        format: STRESS_FORMAT,
        stress_unit: "the unit of the material's Young's modulus",
        states: records,
    };
    write_record(&dir.join("stress.json"), &record, job.output.pretty)
        .in_stage_bare(Stage::Stress)?;
    Ok(summaries)
}
