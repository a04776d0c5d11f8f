//! The batch runner: expands job arguments, runs jobs in parallel, skips jobs whose results are
//! complete and unchanged, isolates failures, and reports one typed outcome per job (also
//! written as `status.json`).

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result};
use rayon::prelude::*;
use sha2::{Digest, Sha256};

use super::error::JobError;
use super::log::{register_job_log, JOB_SPAN};
use super::manifest::{load_job, Job};
use super::outcome::{InStage, IoContext, JobFailure, Stage};
use super::pipeline::{execute, StageObserver};
use crate::export::atomic::{write_atomic, StagedDir};
use crate::export::metrics::{recorded_hash, Metrics};
use crate::export::records::{write_record, FailureRecord, StatusRecord, STATUS_FORMAT};

#[derive(Clone, Debug)]
pub struct RunOptions {
    pub out_dir: PathBuf,
    /// Jobs run at the same time.
    pub jobs: usize,
    /// Rerun jobs even when their results are complete and unchanged.
    pub force: bool,
}

#[derive(Debug)]
pub enum Outcome {
    Done(Box<Metrics>),
    Skipped,
    Failed(Box<JobFailure>),
}

#[derive(Debug)]
pub struct JobReport {
    pub file: PathBuf,
    /// The job's name, or the file stem when the file did not parse.
    pub name: String,
    pub outcome: Outcome,
    pub wall_time_s: f64,
}

/// Receives per-job progress; implemented by the CLI's progress bars.
pub trait BatchObserver: Sync {
    fn job_started(&self, name: &str);
    fn job_stage(&self, name: &str, stage: &str);
    fn job_finished(&self, report: &JobReport);
}

/// Expands the command-line arguments: files are taken as they are, directories contribute
/// their `*.toml` files (sorted, not recursive). A missing path is an error.
pub fn collect_job_files(args: &[PathBuf]) -> Result<Vec<PathBuf>> {
    let mut files = Vec::new();
    for arg in args {
        if arg.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(arg)
                .with_context(|| format!("cannot list {}", arg.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file() && p.extension().is_some_and(|e| e == "toml"))
                .collect();
            found.sort();
            if found.is_empty() {
                anyhow::bail!("{}: folder holds no *.toml job files", arg.display());
            }
            files.extend(found);
        } else if arg.is_file() {
            files.push(arg.clone());
        } else {
            anyhow::bail!("{}: no such job file or folder", arg.display());
        }
    }
    Ok(files)
}

/// Version of the set of files a job writes: raised whenever a results folder gains or changes
/// files, so that results written by an older build are not taken as up to date.
const RESULTS_LAYOUT: &str =
    "results-layout/3 (flatten outputs, the initial design's target deviation)";

/// SHA-256 over the tool version, the results layout, the job file and every input file the
/// job reads, so that a changed input (not only a changed job file) reruns the job.
pub fn job_hash(job: &Job) -> Result<String, JobFailure> {
    let mut h = Sha256::new();
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    h.update(RESULTS_LAYOUT.as_bytes());
    for input in &job.inputs {
        let bytes =
            std::fs::read(input).io_context(|| format!("cannot read {}", input.display()))?;
        h.update((bytes.len() as u64).to_le_bytes());
        h.update(&bytes);
    }
    Ok(h.finalize().iter().map(|b| format!("{b:02x}")).collect())
}

fn stem(file: &Path) -> String {
    file.file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| file.display().to_string())
}

struct JobStages<'a> {
    name: &'a str,
    observer: &'a dyn BatchObserver,
}

impl StageObserver for JobStages<'_> {
    fn stage(&self, stage: &str) {
        tracing::debug!(stage, "stage started");
        self.observer.job_stage(self.name, stage);
    }
}

/// Validates every job first (so name clashes are known), then runs the valid ones in
/// parallel. Never stops at a failing job.
pub fn run_batch(
    files: &[PathBuf],
    opts: &RunOptions,
    observer: &dyn BatchObserver,
) -> Vec<JobReport> {
    let loaded: Vec<Result<Job, JobError>> = files.iter().map(|f| load_job(f)).collect();
    // Two jobs with one name would write one folder: refuse every job after the first.
    let mut first_of_name: HashMap<String, PathBuf> = HashMap::new();
    let mut work = Vec::with_capacity(files.len());
    for (file, job) in files.iter().zip(loaded) {
        let job = match job {
            Ok(job) => match first_of_name.get(&job.name) {
                Some(other) => Err(JobError::at_key(
                    file,
                    "name",
                    format!(
                        "job name `{}` is already used by {}; results would collide",
                        job.name,
                        other.display()
                    ),
                )),
                None => {
                    first_of_name.insert(job.name.clone(), file.clone());
                    Ok(job)
                }
            },
            Err(e) => Err(e),
        };
        work.push((file.clone(), job));
    }

    // One job at a time runs on a worker of the global rayon pool (sized by RAYON_NUM_THREADS),
    // not on the caller's thread: a Newton iteration opens some ten parallel loops, and from
    // outside the pool each would hand its work to a worker and sleep until it is done (a
    // futex wake-up and two context switches per loop, ~10 % of a dome02 deployment). Several
    // jobs at a time share a pool of that many threads, which then also carries their inner
    // parallel work.
    if opts.jobs <= 1 {
        return rayon::scope(|_| {
            work.iter()
                .map(|(file, job)| run_one(file, job, opts, observer))
                .collect()
        });
    }
    let run_all = || {
        work.par_iter()
            .map(|(file, job)| run_one(file, job, opts, observer))
            .collect::<Vec<_>>()
    };
    match rayon::ThreadPoolBuilder::new()
        .num_threads(opts.jobs)
        .build()
    {
        Ok(pool) => pool.install(run_all),
        Err(_) => run_all(),
    }
}

fn run_one(
    file: &Path,
    job: &Result<Job, JobError>,
    opts: &RunOptions,
    observer: &dyn BatchObserver,
) -> JobReport {
    let started = Instant::now();
    let report = |name: String, outcome: Outcome| JobReport {
        file: file.to_path_buf(),
        name,
        outcome,
        wall_time_s: started.elapsed().as_secs_f64(),
    };
    let job = match job {
        Ok(job) => job,
        Err(e) => {
            let failure = JobFailure::InvalidInput(e.clone());
            let r = report(stem(file), Outcome::Failed(Box::new(failure)));
            write_failure_status(&opts.out_dir, &r);
            observer.job_finished(&r);
            return r;
        }
    };
    observer.job_started(&job.name);
    let result = run_job(job, opts, observer, started);
    let r = match result {
        Ok(Some(metrics)) => report(job.name.clone(), Outcome::Done(Box::new(metrics))),
        Ok(None) => report(job.name.clone(), Outcome::Skipped),
        Err(e) => {
            tracing::error!(job = %job.name, "{}", e.report());
            let r = report(job.name.clone(), Outcome::Failed(Box::new(e)));
            write_failure_status(&opts.out_dir, &r);
            r
        }
    };
    observer.job_finished(&r);
    r
}

/// `status.json` of a job: done, or failed with what failed.
fn status_record<'a>(
    name: &'a str,
    file: &Path,
    failure: Option<&JobFailure>,
    wall_time_s: f64,
) -> StatusRecord<'a> {
    StatusRecord {
        format: STATUS_FORMAT,
        job: name,
        file: file.display().to_string(),
        status: if failure.is_some() { "failed" } else { "done" },
        failure: failure.map(|f| {
            let solver = f.solver_failure();
            FailureRecord {
                kind: f.kind(),
                stage: f.failed_stage().map(|s| s.name()),
                step: solver.as_ref().map(|s| s.step),
                steps: solver.as_ref().map(|s| s.steps),
                solver_status: solver.as_ref().map(|s| s.status.clone()),
                residual: solver.as_ref().map(|s| s.residual),
                message: f.report(),
            }
        }),
        wall_time_s,
    }
}

/// Writes `<name>.status.json` beside the failed job's error log, `<name>` being the file stem
/// for a job file that did not validate (best effort: the failure is reported on the console
/// either way).
fn write_failure_status(out_dir: &Path, report: &JobReport) {
    let Outcome::Failed(failure) = &report.outcome else {
        return;
    };
    let record = status_record(
        &report.name,
        &report.file,
        Some(failure),
        report.wall_time_s,
    );
    let path = out_dir.join(format!("{}.status.json", report.name));
    if std::fs::create_dir_all(out_dir).is_ok() {
        if let Err(e) = write_record(&path, &record, true) {
            tracing::warn!("{e}");
        }
    }
}

/// Runs one job unless its complete results are up to date. `Ok(None)` means skipped.
fn run_job(
    job: &Job,
    opts: &RunOptions,
    observer: &dyn BatchObserver,
    started: Instant,
) -> Result<Option<Metrics>, JobFailure> {
    let target = opts.out_dir.join(&job.name);
    let hash = job_hash(job)?;
    let error_log = opts.out_dir.join(format!("{}.error.log", job.name));
    let failure_status = opts.out_dir.join(format!("{}.status.json", job.name));
    if !opts.force && recorded_hash(&target).as_deref() == Some(hash.as_str()) {
        tracing::info!(job = %job.name, "results are complete and the job is unchanged: skipped");
        return Ok(None);
    }
    let staged = StagedDir::new(&target).io_context(|| {
        format!(
            "cannot create a results folder under {}",
            opts.out_dir.display()
        )
    })?;
    let log_path = staged.path().join("log.txt");
    register_job_log(&job.name, &log_path);
    let span = tracing::info_span!(JOB_SPAN, name = %job.name);
    let result = {
        let _entered = span.enter();
        tracing::info!(file = %job.file.display(), "job started");
        let stages = JobStages {
            name: &job.name,
            observer,
        };
        let checkpoint = crate::job::pipeline::checkpoint_path(&opts.out_dir, &job.name);
        let r = execute(job, staged.path(), &hash, Some(&checkpoint), &stages).and_then(|m| {
            let record = status_record(&job.name, &job.file, None, started.elapsed().as_secs_f64());
            write_record(&staged.path().join("status.json"), &record, true)
                .in_stage_bare(Stage::Report)?;
            Ok(m)
        });
        match &r {
            Ok(m) => tracing::info!(wall_time_s = m.wall_time_s, "job finished"),
            Err(e) => tracing::error!("job failed: {}", e.report()),
        }
        r
    };
    drop(span); // closes the job log before the folder moves
    match result {
        Ok(metrics) => {
            staged
                .commit()
                .io_context(|| format!("cannot move results into {}", target.display()))?;
            let _ = std::fs::remove_file(&error_log);
            let _ = std::fs::remove_file(&failure_status);
            // A finished optimisation needs no checkpoint any more.
            let _ = std::fs::remove_file(crate::job::pipeline::checkpoint_path(
                &opts.out_dir,
                &job.name,
            ));
            Ok(Some(metrics))
        }
        Err(e) => {
            // The failed job's log is kept beside (not inside) its results folder.
            if let Ok(log) = std::fs::read(&log_path) {
                let _ = write_atomic(&error_log, &log);
            }
            Err(e)
        }
    }
}
