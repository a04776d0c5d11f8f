//! The runner's isolation of failing jobs: a panic in one job and a job past its time limit
//! each become that job's failure, with its status record and error log, while the other jobs
//! of the batch finish.

use super::*;
use crate::job::manifest::parse_jobs;

/// A flat-only job (a 3 × 3 grid, no outputs but metrics): fast, and it reports several stages.
fn flat_job(name: &str) -> String {
    format!(
        r#"name = "{name}"
[material]
young_modulus = 2100.0
poisson_ratio = 0.35
cross_section = {{ shape = "rectangle", width = 1.0, thickness = 0.2 }}
[layout]
source = "grid"
rows = 3
columns = 3
spacing = 5.0
[output]
meshes = false
plots = false
report = false
"#
    )
}

fn expanded(names: &[&str]) -> Vec<ExpandedJob> {
    names
        .iter()
        .map(|name| {
            let file = PathBuf::from(format!("{name}.toml"));
            let mut jobs = parse_jobs(&file, &flat_job(name)).expect("a valid job");
            (file, Ok(jobs.remove(0)))
        })
        .collect()
}

/// Panics in the named job's first stage report; does nothing otherwise.
struct PanicIn(&'static str);

impl BatchObserver for PanicIn {
    fn job_started(&self, _: &str) {}
    fn job_stage(&self, name: &str, _: &str) {
        if name == self.0 {
            let empty: Vec<u8> = Vec::new();
            let _ = empty[std::hint::black_box(1)];
        }
    }
    fn job_finished(&self, _: &JobReport) {}
}

fn options(out_dir: &Path, jobs: usize, timeout_s: Option<f64>) -> RunOptions {
    RunOptions {
        out_dir: out_dir.to_path_buf(),
        jobs,
        force: false,
        shard: None,
        timeout_s,
    }
}

/// Everything `dir` holds (names only, hidden ones included), sorted; without error logs, which
/// only the CLI's log subscriber writes (checked in tests/cli.rs).
fn listing(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| !n.ends_with(".error.log"))
        .collect();
    names.sort();
    names
}

#[test]
fn a_panicking_job_fails_alone_and_the_batch_goes_on() {
    for jobs in [1, 2] {
        let tmp = tempfile::tempdir().unwrap();
        let reports = run_batch(
            expanded(&["before", "boom", "after"]),
            &options(tmp.path(), jobs, None),
            &PanicIn("boom"),
        );
        let outcome = |name: &str| &reports.iter().find(|r| r.name == name).unwrap().outcome;
        assert!(matches!(outcome("before"), Outcome::Done(_)), "{jobs} jobs");
        assert!(matches!(outcome("after"), Outcome::Done(_)), "{jobs} jobs");
        let Outcome::Failed(failure) = outcome("boom") else {
            panic!("the panicking job must fail");
        };
        assert_eq!(failure.kind(), "internal_error");
        let report = failure.report();
        assert!(report.contains("index out of bounds"), "{report}");
        assert!(report.contains("(at src/job/runner_tests.rs:"), "{report}");
        // Its failure record and log beside the results; no results folder, no leftovers.
        let status: serde_json::Value =
            serde_json::from_slice(&std::fs::read(tmp.path().join("boom.status.json")).unwrap())
                .unwrap();
        assert_eq!(status["failure"]["kind"], "internal_error");
        assert_eq!(listing(tmp.path()), ["after", "before", "boom.status.json"]);
    }
}

#[test]
fn a_job_past_its_time_limit_fails_without_results() {
    let tmp = tempfile::tempdir().unwrap();
    // A limit no job can keep: it stops at its first progress report.
    let reports = run_batch(
        expanded(&["slow"]),
        &options(tmp.path(), 1, Some(1e-9)),
        &PanicIn("none"),
    );
    let Outcome::Failed(failure) = &reports[0].outcome else {
        panic!("the job must time out");
    };
    assert_eq!(failure.kind(), "timed_out");
    let report = failure.report();
    assert!(
        report.starts_with(
            "slow.toml: job `slow` exceeded the wall-time limit of 0.000000001 s (--timeout) during "
        ),
        "{report}"
    );
    assert!(report.ends_with("; no results written"), "{report}");
    assert_eq!(listing(tmp.path()), ["slow.status.json"]);
    // The same job within a generous limit runs.
    let reports = run_batch(
        expanded(&["slow"]),
        &options(tmp.path(), 1, Some(3600.0)),
        &PanicIn("none"),
    );
    assert!(matches!(reports[0].outcome, Outcome::Done(_)));
    assert_eq!(listing(tmp.path()), ["slow"]);
}

/// A job file that did not validate records its failure under its file stem (its name is
/// unknown); once fixed, its job runs under its own name and the stem's record goes, while a
/// record of another file under the same stem stays.
#[test]
fn a_fixed_job_file_removes_the_record_of_its_invalid_version() {
    let tmp = tempfile::tempdir().unwrap();
    let file = PathBuf::from("draft.toml");
    let invalid = parse_jobs(&file, "name = \"renamed\"\n[layout]\nsource = 3\n");
    let invalid = (file.clone(), Err(invalid.expect_err("an invalid job")));
    let reports = run_batch(
        vec![invalid],
        &options(tmp.path(), 1, None),
        &PanicIn("none"),
    );
    assert!(matches!(reports[0].outcome, Outcome::Failed(_)));
    assert_eq!(listing(tmp.path()), ["draft.status.json"]);
    let mut fixed = parse_jobs(&file, &flat_job("renamed")).unwrap();
    let reports = run_batch(
        vec![(file.clone(), Ok(fixed.remove(0)))],
        &options(tmp.path(), 1, None),
        &PanicIn("none"),
    );
    assert!(matches!(reports[0].outcome, Outcome::Done(_)));
    assert_eq!(listing(tmp.path()), ["renamed"]);
    // Another file's record under that stem is not this file's to remove.
    let other = serde_json::json!({"format": "x", "job": "draft", "file": "elsewhere/draft.toml", "status": "failed"});
    std::fs::write(tmp.path().join("draft.status.json"), other.to_string()).unwrap();
    let mut again = parse_jobs(&file, &flat_job("renamed")).unwrap();
    let mut o = options(tmp.path(), 1, None);
    o.force = true;
    run_batch(vec![(file, Ok(again.remove(0)))], &o, &PanicIn("none"));
    assert_eq!(listing(tmp.path()), ["draft.status.json", "renamed"]);
}

/// A folder is read as a tree: every `*.toml` in it and its sub-folders, sorted, hidden folders
/// (the runner's staging folders among them) left out; a tree without one is an error.
#[test]
fn a_folder_of_job_files_is_read_with_its_sub_folders() {
    let tmp = tempfile::tempdir().unwrap();
    let root = tmp.path();
    for (path, text) in [
        ("a.toml", ""),
        ("sub/b.toml", ""),
        ("sub/deeper/c.toml", ""),
        (".hidden/d.toml", ""),
        ("sub/notes.md", ""),
    ] {
        let p = root.join(path);
        std::fs::create_dir_all(p.parent().unwrap()).unwrap();
        std::fs::write(p, text).unwrap();
    }
    let files = collect_job_files(&[root.to_path_buf()]).unwrap();
    let names: Vec<String> = files
        .iter()
        .map(|p| p.strip_prefix(root).unwrap().display().to_string())
        .collect();
    assert_eq!(names, ["a.toml", "sub/b.toml", "sub/deeper/c.toml"]);
    let empty = root.join("empty/inner");
    std::fs::create_dir_all(&empty).unwrap();
    assert!(collect_job_files(&[root.join("empty")]).is_err());
}
