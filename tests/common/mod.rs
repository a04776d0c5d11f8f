//! Helpers and small job fragments shared by the end-to-end test crates.

#![allow(dead_code, unused_imports)] // each test crate uses its own subset

pub use std::path::{Path, PathBuf};
pub use std::process::{Command, Output};

pub const BIN: &str = env!("CARGO_BIN_EXE_cshell-batch");
pub const ROOT: &str = env!("CARGO_MANIFEST_DIR");

pub fn data(p: &str) -> String {
    format!("{ROOT}/tests/data/{p}")
}

/// The binary under test; `CSHELL_BATCH_BIN` overrides it (to record the malformed-job
/// snapshot with another build, see `malformed_jobs_give_one_clear_error_and_no_results`).
pub fn bin() -> String {
    std::env::var("CSHELL_BATCH_BIN").unwrap_or_else(|_| BIN.to_string())
}

pub fn run(args: &[&str], cwd: &Path) -> Output {
    Command::new(bin())
        .args(args)
        .current_dir(cwd)
        .env("RUST_LOG", "warn")
        .output()
        .expect("the binary runs")
}

pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

pub fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

/// A job written to a fresh temporary folder and run successfully into `<tmp>/r`.
pub struct RanJob {
    pub tmp: tempfile::TempDir,
    pub name: String,
}

impl RanJob {
    pub fn run(name: &str, body: &str) -> RanJob {
        let tmp = tempfile::tempdir().unwrap();
        let job = tmp.path().join(format!("{name}.toml"));
        std::fs::write(&job, body).unwrap();
        let out = tmp.path().join("r");
        let o = run(
            &["run", job.to_str().unwrap(), "--out", out.to_str().unwrap()],
            tmp.path(),
        );
        assert!(o.status.success(), "{name}: {}", stderr(&o));
        RanJob {
            tmp,
            name: name.to_string(),
        }
    }

    /// A JSON result file of the job.
    pub fn json(&self, file: &str) -> serde_json::Value {
        let path = self.tmp.path().join("r").join(&self.name).join(file);
        serde_json::from_slice(&std::fs::read(&path).unwrap()).unwrap()
    }
}

pub const MATERIAL: &str = r#"
[material]
young_modulus = 2100.0
poisson_ratio = 0.35
cross_section = { shape = "rectangle", width = 1.0, thickness = 0.2 }
"#;

/// A flatten layout of a 4 × 4 square grid (the `[surface]` is added per case).
pub const FLATTEN_LAYOUT: &str = r#"
[layout]
source = "flatten"
[flatten]
topology = "square"
grid = [4, 4]
"#;

/// A 4 × 4 bicubic patch: a gentle dome over [0, 30]² (one Bézier patch).
pub const SMALL_SURFACE: &str = r#"
[surface]
size_u = 4
size_v = 4
control_points = [
  [0.0, 0.0, 0.0], [0.0, 10.0, 1.0], [0.0, 20.0, 1.0], [0.0, 30.0, 0.0],
  [10.0, 0.0, 1.0], [10.0, 10.0, 4.0], [10.0, 20.0, 4.0], [10.0, 30.0, 1.0],
  [20.0, 0.0, 1.0], [20.0, 10.0, 4.0], [20.0, 20.0, 4.0], [20.0, 30.0, 1.0],
  [30.0, 0.0, 0.0], [30.0, 10.0, 1.0], [30.0, 20.0, 1.0], [30.0, 30.0, 0.0],
]
"#;

/// A degenerate net: every control point on the x axis (the "surface" is a segment).
pub const LINE_SURFACE: &str = r#"
[surface]
size_u = 4
size_v = 4
control_points = [
  [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0],
  [10.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 0.0, 0.0], [10.0, 0.0, 0.0],
  [20.0, 0.0, 0.0], [20.0, 0.0, 0.0], [20.0, 0.0, 0.0], [20.0, 0.0, 0.0],
  [30.0, 0.0, 0.0], [30.0, 0.0, 0.0], [30.0, 0.0, 0.0], [30.0, 0.0, 0.0],
]
"#;

/// A patch whose whole u = 0 edge collapses into one point: the grid's first row of joints
/// lands on one surface point.
pub const COLLAPSED_EDGE_SURFACE: &str = r#"
[surface]
size_u = 4
size_v = 4
control_points = [
  [0.0, 15.0, 0.0], [0.0, 15.0, 0.0], [0.0, 15.0, 0.0], [0.0, 15.0, 0.0],
  [10.0, 0.0, 1.0], [10.0, 10.0, 4.0], [10.0, 20.0, 4.0], [10.0, 30.0, 1.0],
  [20.0, 0.0, 1.0], [20.0, 10.0, 4.0], [20.0, 20.0, 4.0], [20.0, 30.0, 1.0],
  [30.0, 0.0, 0.0], [30.0, 10.0, 1.0], [30.0, 20.0, 1.0], [30.0, 30.0, 0.0],
]
"#;

/// A small valid inline layout: two A curves and two B curves crossing at 4 joints.
pub const INLINE_LAYOUT: &str = r#"
[layout]
source = "curves"
joints = [[0.0, 0.0], [10.0, 0.0], [3.0, 8.0], [13.0, 8.0]]
curves = [[0, 1], [2, 3], [0, 2], [1, 3]]
families = ["A", "A", "B", "B"]
interior_control_points = 1
"#;

/// A short deployment for the sweep tests.
pub const SWEEP_DEPLOY: &str = "[deploy]\ntarget_angle = 1.2\nsteps = 5\n";
