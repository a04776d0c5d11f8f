//! Typed records of the JSON files a job writes besides `flat.json` ([`super::design_json`]) and
//! `metrics.json` ([`super::metrics`]): `deployed.json`, `stress.json`, `target_surface.json`
//! and `status.json`. Each carries its format constant; docs/formats.md describes the fields.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use super::atomic::write_json_atomic;
use super::ExportError;
use crate::linkage::model::EnergyBreakdown;

pub const DEPLOYED_FORMAT: &str = "cshell-batch-deployed/1";
pub const STRESS_FORMAT: &str = "cshell-batch-stress/1";
pub const MESH_FORMAT: &str = "cshell-batch-mesh/1";
pub const STATUS_FORMAT: &str = "cshell-batch-status/1";

/// Writes a record atomically with its object keys in sorted order (as every JSON result has
/// been written since the first release, so that files of unchanged results stay identical).
pub fn write_record<T: Serialize>(
    path: &Path,
    record: &T,
    pretty: bool,
) -> Result<(), ExportError> {
    let value = serde_json::to_value(record).map_err(ExportError::serialise(path))?;
    write_json_atomic(path, &value, pretty).map_err(ExportError::write(path))
}

/// Elastic energy by type (DER + joint-angle barrier; attraction excluded).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EnergyRecord {
    pub total: f64,
    pub stretch: f64,
    pub bend: f64,
    pub twist: f64,
    pub barrier: f64,
}

impl From<&EnergyBreakdown> for EnergyRecord {
    fn from(e: &EnergyBreakdown) -> Self {
        EnergyRecord {
            total: e.total(),
            stretch: e.stretch,
            bend: e.bend,
            twist: e.twist,
            barrier: e.barrier,
        }
    }
}

/// `deployed.json`: the deployed state and how the deployment went.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct DeployedRecord<'a> {
    pub format: &'static str,
    /// `"pin-central-joint"` or `"attract"`.
    pub rigid: &'static str,
    pub initial_average_angle: f64,
    pub average_angle: f64,
    pub joint_positions: &'a [[f64; 3]],
    pub elastic_energy: EnergyRecord,
    pub attraction_energy: f64,
    pub newton_iterations: usize,
    pub flat_presolve_iterations: usize,
    /// Set when the flat pre-solve stopped short of its tolerance and the deployment opened from
    /// its last iterate.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub presolve_warning: Option<String>,
    pub flat_energy: f64,
    pub final_gradient_norm: f64,
    pub wall_time_s: f64,
    pub centerlines: &'a [Vec<[f64; 3]>],
}

/// Max, median and upper percentiles of von Mises stress.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StressSummaryRecord {
    pub max: f64,
    pub median: f64,
    pub p90: f64,
    pub p99: f64,
}

impl From<&crate::rod::stress::StressSummary> for StressSummaryRecord {
    fn from(s: &crate::rod::stress::StressSummary) -> Self {
        StressSummaryRecord {
            max: s.max,
            median: s.median,
            p90: s.p90,
            p99: s.p99,
        }
    }
}

/// A rod's summary in `stress.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct RodStressRecord {
    pub rod: usize,
    #[serde(flatten)]
    pub summary: StressSummaryRecord,
}

/// Per reported vertex of one segment (vertex indices in `vertices`), every stress field.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SegmentStressRecord {
    pub vertices: Vec<usize>,
    pub von_mises: Vec<f64>,
    pub normal_max: Vec<f64>,
    pub normal_min: Vec<f64>,
    pub shear_max: Vec<f64>,
    pub axial_strain: Vec<f64>,
    pub curvature_change: Vec<f64>,
    pub twist_rate: Vec<f64>,
}

#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct StressLocation {
    pub segment: usize,
    pub vertex: usize,
}

/// One evaluated state in `stress.json`.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StateStressRecord {
    pub von_mises: StressSummaryRecord,
    pub max_location: StressLocation,
    pub per_rod: Vec<RodStressRecord>,
    pub segments: Vec<SegmentStressRecord>,
}

/// `stress.json`: von Mises stresses per state (`"flat"`, `"deployed"`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StressRecord {
    pub format: &'static str,
    pub stress_unit: &'static str,
    pub states: BTreeMap<String, StateStressRecord>,
}

/// `target_surface.json`: the tessellated target surface (vertices `V`, triangles `F`).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct MeshRecord {
    pub format: &'static str,
    #[serde(rename = "V")]
    pub vertices: Vec<[f64; 3]>,
    #[serde(rename = "F")]
    pub faces: Vec<[usize; 3]>,
}

/// What failed, in `status.json` of a failed job.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct FailureRecord {
    /// `"invalid_input"`, `"stage_failed"` or `"io"`.
    pub kind: &'static str,
    /// The stage that failed (with `kind = "stage_failed"`).
    pub stage: Option<&'static str>,
    /// The continuation step where a Newton solve failed (0 = the flat pre-solve).
    pub step: Option<usize>,
    pub steps: Option<usize>,
    /// The solver's status, e.g. `"IterationLimit"`.
    pub solver_status: Option<String>,
    /// `‖g_free‖₂` when the solver stopped.
    pub residual: Option<f64>,
    /// For a failed opening step: the average angle of the last equilibrium reached.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub angle_reached: Option<f64>,
    /// The one-line error message the batch printed.
    pub message: String,
}

/// `status.json`: how a job's last run ended. Written inside the results folder of a job that
/// finished, and as `<name>.status.json` beside the error log of one that failed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct StatusRecord<'a> {
    pub format: &'static str,
    pub job: &'a str,
    pub file: String,
    /// `"done"`, `"done with warnings"` or `"failed"`.
    pub status: &'static str,
    pub failure: Option<FailureRecord>,
    /// What a job that finished must tell its user (a worse design than the start, a
    /// redeployment that lands elsewhere, a pre-solve at its cap); absent when there is nothing.
    #[serde(skip_serializing_if = "<[String]>::is_empty")]
    pub warnings: &'a [String],
    pub wall_time_s: f64,
}
