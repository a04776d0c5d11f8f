//! Two results folders compared as records, not bytes: the same jobs, and for each the same
//! `metrics.json` and `deployed.json` apart from what a run cannot repeat (wall times and the
//! machine record). A sweep run on a cluster and the same sweep run locally must agree here.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use serde_json::Value;

/// The records compared in every job's folder (when either side has them).
const RECORDS: &[&str] = &["metrics.json", "deployed.json"];

/// Keys whose values change from run to run: durations (`…_s`, `…_ms`) and the machine record.
fn volatile(key: &str) -> bool {
    key == "machine" || key.ends_with("_s") || key.ends_with("_ms")
}

/// What [`compare_results`] found.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Comparison {
    /// One line per difference, the first five of each record's shown and the rest summed up
    /// in one "… and N more" line.
    pub lines: Vec<String>,
    /// Every difference, those summed up included.
    pub differences: usize,
}

/// The differences between the results under `a` and under `b` (none: the runs agree). Each
/// side is a results folder of jobs or one job's folder (holding `metrics.json` itself).
pub fn compare_results(a: &Path, b: &Path) -> Result<Comparison> {
    let jobs_a = job_folders(a)?;
    let jobs_b = job_folders(b)?;
    let mut diffs = Vec::new();
    let mut differences = 0;
    for only in jobs_a.symmetric_difference(&jobs_b) {
        let side = if jobs_a.contains(only) { a } else { b };
        diffs.push(format!("{}: only in {}", shown_name(only), side.display()));
        differences += 1;
    }
    for job in jobs_a.intersection(&jobs_b) {
        for record in RECORDS {
            let (pa, pb) = (a.join(job).join(record), b.join(job).join(record));
            match (pa.is_file(), pb.is_file()) {
                (false, false) => continue,
                (true, true) => {
                    let (va, vb) = (read(&pa)?, read(&pb)?);
                    let mut found = Vec::new();
                    diff_values(&va, &vb, "", &mut found);
                    differences += found.len();
                    let shown = found.len().min(5);
                    for d in &found[..shown] {
                        diffs.push(format!("{}/{record}: {d}", shown_name(job)));
                    }
                    if found.len() > shown {
                        diffs.push(format!(
                            "{}/{record}: … and {} more differences",
                            shown_name(job),
                            found.len() - shown
                        ));
                    }
                }
                (has_a, _) => {
                    differences += 1;
                    diffs.push(format!(
                        "{}/{record}: only in {}",
                        shown_name(job),
                        if has_a { a } else { b }.display()
                    ))
                }
            }
        }
    }
    Ok(Comparison {
        lines: diffs,
        differences,
    })
}

/// A job's folder relative to the compared folder (`.`: the compared folder is the job's).
fn shown_name(job: &Path) -> String {
    if job.as_os_str().is_empty() {
        ".".to_string()
    } else {
        job.display().to_string()
    }
}

/// The job folders under `root` relative to it: `root` itself when it holds `metrics.json`
/// (one job's folder), else the folders below it that do.
fn job_folders(root: &Path) -> Result<BTreeSet<PathBuf>> {
    anyhow::ensure!(root.is_dir(), "{}: not a results folder", root.display());
    if root.join("metrics.json").is_file() {
        return Ok(BTreeSet::from([PathBuf::new()]));
    }
    let mut dirs = Vec::new();
    super::metrics::results_folders_under(root, super::metrics::RESULTS_DEPTH, &mut dirs);
    anyhow::ensure!(
        !dirs.is_empty(),
        "{}: no job results (metrics.json) in it or in its sub-folders",
        root.display()
    );
    Ok(dirs
        .into_iter()
        .filter_map(|d| d.strip_prefix(root).ok().map(Path::to_path_buf))
        .collect())
}

fn read(path: &Path) -> Result<Value> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    serde_json::from_slice(&bytes).with_context(|| format!("{}: not JSON", path.display()))
}

fn diff_values(a: &Value, b: &Value, at: &str, out: &mut Vec<String>) {
    match (a, b) {
        (Value::Object(ma), Value::Object(mb)) => {
            let keys: BTreeSet<&String> = ma.keys().chain(mb.keys()).collect();
            for k in keys.into_iter().filter(|k| !volatile(k)) {
                let path = if at.is_empty() {
                    k.clone()
                } else {
                    format!("{at}.{k}")
                };
                match (ma.get(k), mb.get(k)) {
                    (Some(x), Some(y)) => diff_values(x, y, &path, out),
                    _ => out.push(format!("`{path}` is in one record only")),
                }
            }
        }
        (Value::Array(xa), Value::Array(xb)) if xa.len() == xb.len() => {
            for (i, (x, y)) in xa.iter().zip(xb).enumerate() {
                diff_values(x, y, &format!("{at}[{i}]"), out);
            }
        }
        _ if a == b => {}
        _ => out.push(format!("`{at}`: {} ≠ {}", short(a), short(b))),
    }
}

fn short(v: &Value) -> String {
    let s = v.to_string();
    if s.chars().count() > 60 {
        format!("{}…", s.chars().take(60).collect::<String>())
    } else {
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn job(root: &Path, name: &str, metrics: &str, deployed: Option<&str>) {
        let d = root.join(name);
        std::fs::create_dir_all(&d).unwrap();
        std::fs::write(d.join("metrics.json"), metrics).unwrap();
        if let Some(text) = deployed {
            std::fs::write(d.join("deployed.json"), text).unwrap();
        }
    }

    #[test]
    fn times_and_machine_are_ignored_everything_else_counts() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let m1 = r#"{"job":"s/x=1","energy":1.5,"wall_time_s":3.0,"stages":{"deploy":{"wall_time_s":1}},"machine":{"threads":1}}"#;
        let m2 = r#"{"job":"s/x=1","energy":1.5,"wall_time_s":9.0,"stages":{"deploy":{"wall_time_s":2}},"machine":{"threads":2}}"#;
        job(
            a.path(),
            "s/x=1",
            m1,
            Some(r#"{"joints":[[0,1]],"wall_time_s":1}"#),
        );
        job(
            b.path(),
            "s/x=1",
            m2,
            Some(r#"{"joints":[[0,1]],"wall_time_s":2}"#),
        );
        assert_eq!(
            compare_results(a.path(), b.path()).unwrap(),
            Comparison::default()
        );
        // One job's folder against the other's.
        assert_eq!(
            compare_results(&a.path().join("s/x=1"), &b.path().join("s/x=1")).unwrap(),
            Comparison::default()
        );

        job(
            b.path(),
            "s/x=1",
            &m2.replace("1.5", "1.5000001"),
            Some(r#"{"joints":[[0,2]]}"#),
        );
        job(b.path(), "s/x=2", m2, None);
        let found = compare_results(a.path(), b.path()).unwrap();
        assert_eq!(found.differences, 3, "{found:?}");
        let diffs = found.lines;
        assert_eq!(diffs.len(), 3, "{diffs:?}");
        assert!(diffs[0].starts_with("s/x=2: only in"), "{diffs:?}");
        assert!(
            diffs[1].contains("metrics.json: `energy`: 1.5 ≠ 1.5000001"),
            "{diffs:?}"
        );
        assert!(
            diffs[2].contains("deployed.json: `joints[0][1]`: 1 ≠ 2"),
            "{diffs:?}"
        );
    }

    /// Eight differences in one record: five shown and one line for the other three, and the
    /// count is eight.
    #[test]
    fn the_count_is_every_difference_the_summed_up_included() {
        let (a, b) = (tempfile::tempdir().unwrap(), tempfile::tempdir().unwrap());
        let record = |v: u32| {
            let keys: Vec<String> = (0..8).map(|k| format!("\"k{k}\":{v}")).collect();
            format!("{{{}}}", keys.join(","))
        };
        job(a.path(), "j", &record(1), None);
        job(b.path(), "j", &record(2), None);
        let found = compare_results(a.path(), b.path()).unwrap();
        assert_eq!(found.differences, 8);
        assert_eq!(found.lines.len(), 6, "{:?}", found.lines);
        assert!(found.lines[5].contains("… and 3 more differences"));
    }
}
