//! `metrics.json`: counts, timings and (later) the Table-1 numbers of a job. The job hash it
//! records lets a rerun skip jobs whose results are complete and whose inputs are unchanged.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

pub const METRICS_FORMAT: &str = "cshell-batch-metrics/1";

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StageMetrics {
    pub wall_time_s: f64,
}

/// The tessellated target surface.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct SurfaceMetrics {
    pub vertices: usize,
    pub faces: usize,
    pub bbox_diagonal: f64,
}

#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct Metrics {
    pub format: String,
    pub job: String,
    /// SHA-256 over the tool version, the job file and every input file it names.
    pub job_hash: String,
    /// Written last, after every other result file: `true` means the folder is complete.
    pub complete: bool,
    pub tool_version: String,
    pub units: String,
    pub num_joints: usize,
    pub num_rods: usize,
    pub num_segments: usize,
    /// Number of design variables (excluding the target angle); `None` without a spline design.
    pub n_q: Option<usize>,
    /// Present when the job has a `[surface]`.
    pub target_surface: Option<SurfaceMetrics>,
    /// "Sim. Time" (Table 1): wall time of the deployment continuation, excluding set-up and
    /// the flat pre-solve; `None` when the job does not deploy.
    pub sim_time_s: Option<f64>,
    /// Von Mises stress summaries per evaluated state (`"flat"`, `"deployed"`), when the job
    /// has a `[stress]` section.
    pub von_mises: Option<BTreeMap<String, StressMetrics>>,
    /// The laser-cut sheets, when written.
    pub cut: Option<CutMetrics>,
    pub stages: BTreeMap<String, StageMetrics>,
    pub wall_time_s: f64,
}

/// Von Mises stress over the reported centreline vertices of one state (material units).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct StressMetrics {
    pub max: f64,
    pub median: f64,
    pub p90: f64,
    pub p99: f64,
}

/// The laser-cut output of the flat state.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct CutMetrics {
    pub sheets: usize,
    pub beams: usize,
    /// Sheet width and height in mm.
    pub sheet_mm: [f64; 2],
    /// In-plane beam width in mm.
    pub beam_width_mm: f64,
    /// The SVG files, sheets first, then the assembled layout.
    pub files: Vec<String>,
}

/// The job hash recorded in a results folder, if the folder holds complete results.
pub fn recorded_hash(results_dir: &Path) -> Option<String> {
    let bytes = std::fs::read(results_dir.join("metrics.json")).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    if v.get("complete")?.as_bool()? {
        v.get("job_hash")?.as_str().map(str::to_string)
    } else {
        None
    }
}
