//! Batches on a Slurm cluster: the sbatch script of a job array whose tasks each run one shard
//! of the expanded job list (`cshell-batch run --shard $SLURM_ARRAY_TASK_ID/N`),
//! its submission, and the wait for its end. Every task writes into one shared results folder
//! with the runner's atomic writes, so `cshell-batch table` gathers the array's results as it
//! would a local run's.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{bail, Context, Result};

/// What the sbatch script asks of the cluster.
#[derive(Clone, Debug)]
pub struct ArraySpec {
    /// The `cshell-batch` executable the tasks run.
    pub executable: PathBuf,
    /// Job files (absolute), as the tasks pass them to `run`.
    pub job_files: Vec<PathBuf>,
    /// Results folder shared by the tasks (absolute).
    pub out_dir: PathBuf,
    /// Array tasks.
    pub tasks: usize,
    /// Number of jobs the files expand to (recorded in the script's header).
    pub jobs: usize,
    pub partition: Option<String>,
    /// Slurm's time limit per task (`--time`), e.g. `30:00`.
    pub time: Option<String>,
    pub cpus_per_task: usize,
    /// Passed on to every task's `run`.
    pub force: bool,
    /// `--set` overrides (`key=value`), passed on to every task's `run`.
    pub overrides: Vec<String>,
    /// Every job's wall-time limit in seconds, passed on as each task's `run --timeout`.
    pub job_timeout_s: Option<f64>,
}

impl ArraySpec {
    /// Folder of the script and the logs: hidden, so that no job's results folder (a job name
    /// never starts with a dot) can be it, and `table` does not look into it.
    pub fn slurm_dir(&self) -> PathBuf {
        self.out_dir.join(".slurm")
    }

    /// Folder of the tasks' logs (`<task id>-<array index>.log`).
    pub fn log_dir(&self) -> PathBuf {
        self.slurm_dir().join("logs")
    }
}

/// Single-quotes `s` for the shell.
fn quote(s: &str) -> String {
    format!("'{}'", s.replace('\'', r"'\''"))
}

fn quote_path(p: &Path) -> String {
    quote(&p.to_string_lossy())
}

/// The sbatch script of the array.
pub fn sbatch_script(spec: &ArraySpec) -> String {
    let mut s = String::from("#!/bin/bash\n");
    s += &format!(
        "# Written by cshell-batch slurm: {} job(s) in {} array task(s), each running one shard.\n",
        spec.jobs, spec.tasks
    );
    s += "#SBATCH --job-name=cshell-batch\n";
    s += &format!("#SBATCH --array=1-{}\n", spec.tasks);
    s += &format!("#SBATCH --cpus-per-task={}\n", spec.cpus_per_task);
    // `%` is a pattern character of sbatch's file names: a literal one is `%%`.
    s += &format!(
        "#SBATCH --output={}/%A-%a.log\n",
        spec.log_dir().display().to_string().replace('%', "%%")
    );
    if let Some(p) = &spec.partition {
        s += &format!("#SBATCH --partition={p}\n");
    }
    if let Some(t) = &spec.time {
        s += &format!("#SBATCH --time={t}\n");
    }
    s += "set -u\n";
    // The job's inner parallel loops use the task's cores, not the whole node's.
    s += "export RAYON_NUM_THREADS=\"${SLURM_CPUS_PER_TASK:-1}\"\n";
    // The share count is the array's size as written here, not SLURM_ARRAY_TASK_COUNT: a task
    // resubmitted alone (`sbatch --array=3`) must still run the 3rd of the original shares.
    s += &format!(
        "exec {} run --out {}{} --shard \"$SLURM_ARRAY_TASK_ID/{}\"",
        quote_path(&spec.executable),
        quote_path(&spec.out_dir),
        if spec.force { " --force" } else { "" },
        spec.tasks
    );
    if let Some(limit) = spec.job_timeout_s {
        s += &format!(" --timeout {limit}");
    }
    for o in &spec.overrides {
        s += &format!(" --set {}", quote(o));
    }
    for f in &spec.job_files {
        s += " \\\n    ";
        s += &quote_path(f);
    }
    s.push('\n');
    s
}

/// Submits the script with `sbatch --parsable` and returns the array's job id.
pub fn submit(script: &Path) -> Result<String> {
    let out = Command::new("sbatch")
        .arg("--parsable")
        .arg(script)
        .output()
        .context("cannot run sbatch (is Slurm installed and on PATH?)")?;
    if !out.status.success() {
        bail!(
            "sbatch refused {}: {}",
            script.display(),
            String::from_utf8_lossy(&out.stderr).trim()
        );
    }
    // `--parsable` prints `jobid` or `jobid;cluster`.
    let text = String::from_utf8_lossy(&out.stdout);
    let id = text.trim().split(';').next().unwrap_or("").to_string();
    if id.is_empty() || !id.chars().all(|c| c.is_ascii_digit()) {
        bail!("sbatch printed no job id: `{}`", text.trim());
    }
    Ok(id)
}

/// Polls `squeue` until no task of the array is pending or running (or `timeout` passes).
pub fn wait_for(job_id: &str, poll: Duration, timeout: Option<Duration>) -> Result<()> {
    let started = Instant::now();
    let mut failures = 0;
    loop {
        let out = Command::new("squeue")
            .args(["-h", "-j", job_id, "-o", "%i %T"])
            .output()
            .context("cannot run squeue")?;
        let text = String::from_utf8_lossy(&out.stdout);
        if out.status.success() {
            failures = 0;
            if text.trim().is_empty() {
                return Ok(());
            }
        } else {
            let err = String::from_utf8_lossy(&out.stderr);
            // A job id the controller no longer knows has ended; any other failure (the
            // controller busy or restarting) is retried a while.
            if err.contains("Invalid job id") {
                return Ok(());
            }
            failures += 1;
            if failures > 30 {
                bail!("squeue keeps failing: {}", err.trim());
            }
        }
        if timeout.is_some_and(|t| started.elapsed() > t) {
            bail!(
                "job array {job_id} still has tasks after {:?}: {}",
                timeout.unwrap_or_default(),
                text.trim().replace('\n', ", ")
            );
        }
        std::thread::sleep(poll);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_script_runs_one_shard_per_task_with_quoted_paths() {
        let spec = ArraySpec {
            executable: "/opt/bin/cshell-batch".into(),
            job_files: vec!["/jobs/a b.toml".into(), "/jobs/it's.toml".into()],
            out_dir: "/results".into(),
            tasks: 4,
            jobs: 10,
            partition: Some("debug".into()),
            time: Some("30:00".into()),
            cpus_per_task: 2,
            force: false,
            overrides: vec![
                "optimise.max_iterations=25".into(),
                "deploy.rigid=\"attract\"".into(),
            ],
            job_timeout_s: Some(5400.0),
        };
        let s = sbatch_script(&spec);
        assert!(s.starts_with("#!/bin/bash\n"));
        for line in [
            "#SBATCH --array=1-4",
            "#SBATCH --cpus-per-task=2",
            "#SBATCH --output=/results/.slurm/logs/%A-%a.log",
            "#SBATCH --partition=debug",
            "#SBATCH --time=30:00",
        ] {
            assert!(s.lines().any(|l| l == line), "{line} missing:\n{s}");
        }
        assert!(s.contains(
            "exec '/opt/bin/cshell-batch' run --out '/results' --shard \"$SLURM_ARRAY_TASK_ID/4\""
        ));
        assert!(s.contains(
            "--shard \"$SLURM_ARRAY_TASK_ID/4\" --timeout 5400 --set 'optimise.max_iterations=25' --set 'deploy.rigid=\"attract\"'"
        ));
        assert!(s.contains("'/jobs/a b.toml'"));
        assert!(s.contains(r"'/jobs/it'\''s.toml'"));
        // No partition or time limit unless asked.
        let bare = sbatch_script(&ArraySpec {
            partition: None,
            time: None,
            job_timeout_s: None,
            ..spec
        });
        assert!(!bare.contains("--partition") && !bare.contains("--time"));
    }
}
