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

/// The differences between the results under `a` and under `b`, one line each (empty: the
/// runs agree).
pub fn compare_results(a: &Path, b: &Path) -> Result<Vec<String>> {
    let jobs_a = job_folders(a)?;
    let jobs_b = job_folders(b)?;
    let mut diffs = Vec::new();
    for only in jobs_a.symmetric_difference(&jobs_b) {
        let side = if jobs_a.contains(only) { a } else { b };
        diffs.push(format!("{}: only in {}", only.display(), side.display()));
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
                    let shown = found.len().min(5);
                    for d in &found[..shown] {
                        diffs.push(format!("{}/{record}: {d}", job.display()));
                    }
                    if found.len() > shown {
                        diffs.push(format!(
                            "{}/{record}: … and {} more differences",
                            job.display(),
                            found.len() - shown
                        ));
                    }
                }
                (has_a, _) => diffs.push(format!(
                    "{}/{record}: only in {}",
                    job.display(),
                    if has_a { a } else { b }.display()
                )),
            }
        }
    }
    Ok(diffs)
}

fn job_folders(root: &Path) -> Result<BTreeSet<PathBuf>> {
    anyhow::ensure!(root.is_dir(), "{}: not a results folder", root.display());
    let mut dirs = Vec::new();
    super::metrics::results_folders_under(root, super::metrics::RESULTS_DEPTH, &mut dirs);
    anyhow::ensure!(
        !dirs.is_empty(),
        "{}: no job results (metrics.json) in it",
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
            Vec::<String>::new()
        );

        job(
            b.path(),
            "s/x=1",
            &m2.replace("1.5", "1.5000001"),
            Some(r#"{"joints":[[0,2]]}"#),
        );
        job(b.path(), "s/x=2", m2, None);
        let diffs = compare_results(a.path(), b.path()).unwrap();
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
}
