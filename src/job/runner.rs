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
use super::guard::{run_guarded, Deadline};
use super::log::{register_job_log, JOB_SPAN};
use super::manifest::{parse_jobs_with, Job, KeyOverride};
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
    /// Run only this share of the expanded job list.
    pub shard: Option<Shard>,
    /// Wall-time limit of each job, in seconds (`--timeout`): a job past it is stopped at its
    /// next progress report and fails without results.
    pub timeout_s: Option<f64>,
}

/// The `I`-th of `N` equal shares of the expanded, sorted job list (`--shard I/N`, 1-based as
/// Slurm's array task ids): the jobs at positions `k` with `k mod N = I − 1`, so that a sweep
/// ordered by one value spreads its cheap and dear variants over all shares.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Shard {
    pub index: usize,
    pub count: usize,
}

impl Shard {
    /// Whether the job at `position` of the sorted list belongs to this share.
    pub fn holds(&self, position: usize) -> bool {
        Shard::index_of(position, self.count) == self.index
    }

    /// The (1-based) share of `count` that holds the job at `position`.
    pub fn index_of(position: usize, count: usize) -> usize {
        position % count + 1
    }
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let bad = || format!("expected I/N with 1 ≤ I ≤ N (e.g. 2/8), found `{s}`");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let index: usize = i.trim().parse().map_err(|_| bad())?;
        let count: usize = n.trim().parse().map_err(|_| bad())?;
        if index == 0 || count == 0 || index > count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

/// One entry of the expanded job list: the file, and its job (a variant of its sweep) or why
/// the file is not a valid job.
pub type ExpandedJob = (PathBuf, Result<Job, JobError>);

/// Every job of `files` (a sweep's variants each), sorted by name, with a later job whose name
/// an earlier one already has refused (their results would share a folder). This list is the
/// same for every shard of a run, whatever the order of the arguments.
///
/// `overrides` (`--set`) go into every job whose file has their section; one that no file has
/// the section for is an error of the whole batch (a misspelt section would otherwise pass
/// unnoticed).
pub fn expand_jobs(
    files: &[PathBuf],
    overrides: &[KeyOverride],
) -> Result<Vec<ExpandedJob>, String> {
    let mut list: Vec<ExpandedJob> = Vec::new();
    let mut applied = vec![false; overrides.len()];
    for file in files {
        let (parsed, used) = match std::fs::read_to_string(file) {
            Ok(text) => parse_jobs_with(file, &text, overrides),
            // Unread, the file cannot say which sections it has: its read error is the one to
            // report, not "no job has the section".
            Err(e) => (
                Err(JobError::new(file, format!("cannot read job file: {e}"))),
                vec![true; overrides.len()],
            ),
        };
        for (a, u) in applied.iter_mut().zip(used) {
            *a |= u;
        }
        match parsed {
            Ok(jobs) => list.extend(jobs.into_iter().map(|j| (file.clone(), Ok(j)))),
            Err(e) => list.push((file.clone(), Err(e))),
        }
    }
    // An override that no file has the section for is a typo; one that went into a file whose
    // jobs are invalid (or that may have, in a file that could not be read) is reported with
    // those jobs.
    if let Some((o, _)) = overrides.iter().zip(&applied).find(|(_, &a)| !a) {
        return Err(format!(
            "--set {}: none of the jobs has a [{}] section to set it in",
            o.key,
            o.section()
        ));
    }
    let name_of = |(file, job): &ExpandedJob| match job {
        Ok(j) => j.name.clone(),
        Err(_) => stem(file),
    };
    list.sort_by_key(name_of);
    // A sweep's variants live in the folder named after the sweep: a plain job of that name
    // would replace the folder, and the variants with it.
    let sweeps: HashMap<String, PathBuf> = list
        .iter()
        .filter_map(|(file, job)| {
            let base = job.as_ref().ok()?.sweep.as_ref()?.base.clone();
            Some((base, file.clone()))
        })
        .collect();
    let mut first_of_name: HashMap<String, PathBuf> = HashMap::new();
    for (file, job) in &mut list {
        let Ok(j) = job else { continue };
        if j.sweep.is_none() {
            if let Some(sweep_file) = sweeps.get(&j.name) {
                *job = Err(JobError::at_key(
                    file,
                    "name",
                    format!(
                        "job name `{}` is the name of the sweep in {}, whose variants' results are folders inside `{}/`; rename one",
                        j.name,
                        sweep_file.display(),
                        j.name
                    ),
                ));
                continue;
            }
        }
        match first_of_name.get(&j.name) {
            Some(other) => {
                *job = Err(JobError::at_key(
                    file,
                    "name",
                    format!(
                        "job name `{}` is already used by {}; results would collide",
                        j.name,
                        other.display()
                    ),
                ))
            }
            None => {
                first_of_name.insert(j.name.clone(), file.clone());
            }
        }
    }
    Ok(list)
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
            let mut found = Vec::new();
            toml_files_under(arg, &mut found)?;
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

/// Every `*.toml` file in `dir` and its sub-folders (hidden ones, `.name`, left out): `run`,
/// `check`, `status` and `slurm` read a folder the same way, the whole tree.
fn toml_files_under(dir: &Path, found: &mut Vec<PathBuf>) -> Result<()> {
    for entry in std::fs::read_dir(dir).with_context(|| format!("cannot list {}", dir.display()))? {
        let path = entry
            .with_context(|| format!("cannot list {}", dir.display()))?
            .path();
        let hidden = path
            .file_name()
            .and_then(|n| n.to_str())
            .is_some_and(|n| n.starts_with('.'));
        if hidden {
            continue;
        }
        if path.is_dir() {
            toml_files_under(&path, found)?;
        } else if path.is_file() && path.extension().is_some_and(|e| e == "toml") {
            found.push(path);
        }
    }
    Ok(())
}

/// Version of the set of files a job writes: raised whenever a results folder gains or changes
/// files, so that results written by an older build are not taken as up to date.
const RESULTS_LAYOUT: &str =
    "results-layout/3 (flatten outputs, the initial design's target deviation)";

/// SHA-256 over the tool version, the results layout, the job's text and every input file the
/// job reads, so that a changed input (not only a changed job file) reruns the job. A sweep
/// variant hashes its own text: adding a value to the sweep does not rerun the others.
pub fn job_hash(job: &Job) -> Result<String, JobFailure> {
    let mut h = Sha256::new();
    h.update(env!("CARGO_PKG_VERSION").as_bytes());
    h.update(RESULTS_LAYOUT.as_bytes());
    h.update((job.text.len() as u64).to_le_bytes());
    h.update(job.text.as_bytes());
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
    deadline: Option<&'a Deadline>,
}

impl StageObserver for JobStages<'_> {
    fn stage(&self, stage: &str) {
        tracing::debug!(stage, "stage started");
        self.observer.job_stage(self.name, stage);
        if let Some(d) = self.deadline {
            d.check(Some(stage));
        }
    }

    fn poll(&self) {
        if let Some(d) = self.deadline {
            d.check(None);
        }
    }
}

/// Takes the expanded jobs (validated, name clashes refused: `expand_jobs`), keeps the run's
/// shard of them, then runs the valid ones in parallel. Never stops at a failing job.
pub fn run_batch(
    expanded: Vec<ExpandedJob>,
    opts: &RunOptions,
    observer: &dyn BatchObserver,
) -> Vec<JobReport> {
    let work: Vec<ExpandedJob> = expanded
        .into_iter()
        .enumerate()
        .filter(|(k, _)| opts.shard.is_none_or(|s| s.holds(*k)))
        .map(|(_, entry)| entry)
        .collect();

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
    remove_invalid_file_record(&opts.out_dir, file, &job.name);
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
    warnings: &'a [String],
    wall_time_s: f64,
) -> StatusRecord<'a> {
    StatusRecord {
        format: STATUS_FORMAT,
        job: name,
        file: file.display().to_string(),
        status: match (failure, warnings.is_empty()) {
            (Some(_), _) => "failed",
            (None, true) => "done",
            (None, false) => "done with warnings",
        },
        warnings,
        failure: failure.map(|f| {
            let solver = f.solver_failure();
            FailureRecord {
                kind: f.kind(),
                stage: f.failed_stage().map(|s| s.name()),
                step: solver.as_ref().map(|s| s.step),
                steps: solver.as_ref().map(|s| s.steps),
                solver_status: solver.as_ref().map(|s| s.status.clone()),
                residual: solver.as_ref().map(|s| s.residual),
                angle_reached: solver.as_ref().and_then(|s| s.angle_reached),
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
        &[],
        report.wall_time_s,
    );
    let path = out_dir.join(format!("{}.status.json", report.name));
    // A sweep variant's name holds a folder (`sweep/key=value`).
    if std::fs::create_dir_all(path.parent().unwrap_or(out_dir)).is_ok() {
        if let Err(e) = write_record(&path, &record, true) {
            tracing::warn!("{e}");
        }
    }
}

/// A job file that did not validate left `<stem>.status.json` (its job's name was unknown);
/// once the file validates, that record no longer describes it. Removed only when it records
/// this very file, so that another job named like the stem keeps its own record.
fn remove_invalid_file_record(out_dir: &Path, file: &Path, name: &str) {
    let stem = stem(file);
    if stem == name {
        // The job's own record, which `run_job` replaces or removes.
        return;
    }
    let path = out_dir.join(format!("{stem}.status.json"));
    let Ok(bytes) = std::fs::read(&path) else {
        return;
    };
    let record: Option<serde_json::Value> = serde_json::from_slice(&bytes).ok();
    let this_file = file.display().to_string();
    if record
        .as_ref()
        .and_then(|r| r.get("file"))
        .and_then(|f| f.as_str())
        == Some(this_file.as_str())
    {
        let _ = std::fs::remove_file(&path);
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
        let deadline = opts.timeout_s.map(|limit| Deadline::new(started, limit));
        let stages = JobStages {
            name: &job.name,
            observer,
            deadline: deadline.as_ref(),
        };
        let checkpoint = crate::job::pipeline::checkpoint_path(&opts.out_dir, &job.name);
        let who = format!("{}: job `{}`", job.file.display(), job.name);
        let r = run_guarded(&who, deadline.as_ref(), || {
            execute(job, staged.path(), &hash, Some(&checkpoint), &stages)
        })
        .and_then(|m| {
            let record = status_record(
                &job.name,
                &job.file,
                None,
                &m.warnings,
                started.elapsed().as_secs_f64(),
            );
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

/// Where a job of the expanded list stands in a results folder.
#[derive(Clone, Debug, PartialEq)]
pub enum JobState {
    /// Complete results of this very job (same hash): a run would skip it.
    Done,
    /// Complete results of an older version of the job (its text or an input changed).
    Stale,
    /// The last run failed; the message of its `status.json`.
    Failed(String),
    /// No results yet (not run, or still running).
    Missing,
    /// The job file is not a valid job.
    Invalid(String),
}

/// The state of every job of the expanded list in `out_dir`, with the job's name.
pub fn job_states(expanded: &[ExpandedJob], out_dir: &Path) -> Vec<(String, JobState)> {
    expanded
        .iter()
        .map(|(file, job)| match job {
            Err(e) => (stem(file), JobState::Invalid(e.to_string())),
            Ok(job) => {
                let recorded = recorded_hash(&out_dir.join(&job.name));
                // A failure record is removed when the job next succeeds: if there is one,
                // the last run failed, whatever older results are still in place.
                let failed = failed_message(&out_dir.join(format!("{}.status.json", job.name)));
                let state = match (job_hash(job), recorded, failed) {
                    (Err(e), _, _) => JobState::Invalid(e.report()),
                    (Ok(h), Some(r), _) if r == h => JobState::Done,
                    (_, _, Some(message)) => JobState::Failed(message),
                    (_, Some(_), None) => JobState::Stale,
                    (_, None, None) => JobState::Missing,
                };
                (job.name.clone(), state)
            }
        })
        .collect()
}

/// The failure message of a `<name>.status.json` that records a failed run.
fn failed_message(status: &Path) -> Option<String> {
    let bytes = std::fs::read(status).ok()?;
    let v: serde_json::Value = serde_json::from_slice(&bytes).ok()?;
    if v.get("status")?.as_str()? != "failed" {
        return None;
    }
    Some(
        v.pointer("/failure/message")
            .and_then(|m| m.as_str())
            .unwrap_or("failed")
            .to_string(),
    )
}
#[cfg(test)]
#[path = "runner_tests.rs"]
mod tests;
