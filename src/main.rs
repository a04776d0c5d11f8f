//! `cshell-batch`: the command-line front end. Thin: parses arguments, shows progress, maps
//! outcomes to exit codes; all work happens in the library.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Duration;

use clap::{Parser, Subcommand};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

use cshell_batch::job::error::JobError;
use cshell_batch::job::manifest::KeyOverride;
use cshell_batch::job::outcome::JobFailure;
use cshell_batch::job::pipeline::check_inputs;
use cshell_batch::job::runner::{
    collect_job_files, expand_jobs, job_states, run_batch, BatchObserver, ExpandedJob, JobReport,
    JobState, Outcome, RunOptions, Shard,
};

#[derive(Parser)]
#[command(
    name = "cshell-batch",
    version,
    about = "Batch pipeline for C-shells: flatten → deploy → optimise → stress"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run jobs (TOML files, or folders of them).
    Run {
        /// Job files, or folders whose *.toml files are jobs.
        #[arg(required = true, value_name = "JOB")]
        files: Vec<PathBuf>,
        /// Results folder; each job writes into OUT/<job name>/.
        #[arg(long, default_value = "results")]
        out: PathBuf,
        /// Number of jobs run at the same time.
        #[arg(long = "jobs", short = 'j', default_value_t = 1, value_name = "N")]
        jobs: usize,
        /// Rerun jobs whose results are complete and unchanged.
        #[arg(long)]
        force: bool,
        /// Run only the I-th of N equal shares of the expanded, sorted job list (1 ≤ I ≤ N).
        #[arg(long, value_name = "I/N")]
        shard: Option<Shard>,
        /// Wall-time limit of each job: a job still running after this many seconds stops at
        /// its next progress report and fails without results (the batch goes on).
        #[arg(long, value_name = "SECONDS", value_parser = positive_seconds)]
        timeout: Option<f64>,
        #[command(flatten)]
        overrides: Overrides,
    },
    /// Parse and validate jobs, including their layouts, without running the stages.
    Check {
        #[arg(required = true, value_name = "JOB")]
        files: Vec<PathBuf>,
        #[command(flatten)]
        overrides: Overrides,
    },
    /// Write (and with --submit, submit) an sbatch script for a Slurm job array whose tasks
    /// each run one shard of the jobs into one shared results folder.
    Slurm(SlurmArgs),
    /// List every job (each sweep variant) with its state in a results folder: done, stale,
    /// failed or missing.
    Status {
        #[arg(required = true, value_name = "JOB")]
        files: Vec<PathBuf>,
        #[arg(long, default_value = "results")]
        out: PathBuf,
        #[command(flatten)]
        overrides: Overrides,
    },
    /// Compare two results folders: the same jobs with the same metrics.json and deployed.json
    /// apart from times and the machine record.
    Compare {
        #[arg(value_name = "RESULTS_A")]
        a: PathBuf,
        #[arg(value_name = "RESULTS_B")]
        b: PathBuf,
    },
    /// Write the paper's Table 1 beside our rows (docs/table1.md) from a results folder and a
    /// rows file; record the banded figures of the run, or check them against a recording.
    PaperTable(PaperTableArgs),
    /// Print one Markdown table of results like the paper's Table 1.
    Table {
        /// Job results folders (holding metrics.json), or folders of them.
        #[arg(required = true, value_name = "RESULTS")]
        results: Vec<PathBuf>,
        /// Also write the table as CSV to this file.
        #[arg(long, value_name = "FILE")]
        csv: Option<PathBuf>,
        /// Also write the Markdown table to this file.
        #[arg(long, value_name = "FILE")]
        markdown: Option<PathBuf>,
    },
}

/// `--set KEY=VALUE`, repeatable.
#[derive(clap::Args, Clone, Default)]
struct Overrides {
    /// Set a job key in every job whose file has its section, e.g. `--set
    /// optimise.max_iterations=25` (the value in TOML; a bare word is a string). Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<KeyOverride>,
}

struct Bars {
    multi: MultiProgress,
    bars: Mutex<Vec<(String, ProgressBar)>>,
}

impl Bars {
    fn bar(&self, name: &str) -> Option<ProgressBar> {
        let bars = self.bars.lock().ok()?;
        bars.iter().find(|(n, _)| n == name).map(|(_, b)| b.clone())
    }
}

impl BatchObserver for Bars {
    fn job_started(&self, name: &str) {
        let bar = self.multi.add(ProgressBar::new_spinner());
        bar.set_style(
            ProgressStyle::with_template("{spinner} {prefix:.bold} {elapsed:>4} {msg}")
                .unwrap_or_else(|_| ProgressStyle::default_spinner()),
        );
        bar.set_prefix(name.to_string());
        bar.enable_steady_tick(Duration::from_millis(120));
        if let Ok(mut bars) = self.bars.lock() {
            bars.push((name.to_string(), bar));
        }
    }
    fn job_stage(&self, name: &str, stage: &str) {
        if let Some(bar) = self.bar(name) {
            bar.set_message(stage.to_string());
        }
    }
    fn job_finished(&self, report: &JobReport) {
        if let Some(bar) = self.bar(&report.name) {
            let msg = match &report.outcome {
                Outcome::Done(_) => "done".to_string(),
                Outcome::Skipped => "skipped (up to date)".to_string(),
                Outcome::Failed(_) => "FAILED".to_string(),
            };
            bar.finish_with_message(msg);
        }
    }
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let multi = if std::io::stderr().is_terminal() {
        MultiProgress::new()
    } else {
        MultiProgress::with_draw_target(ProgressDrawTarget::hidden())
    };
    cshell_batch::job::log::init(&multi);
    match cli.command {
        Command::Check { files, overrides } => check(&files, &overrides.set),
        Command::Table {
            results,
            csv,
            markdown,
        } => table(&results, csv, markdown),
        Command::Slurm(args) => slurm(args),
        Command::PaperTable(args) => paper_table(args),
        Command::Status {
            files,
            out,
            overrides,
        } => status(&files, &out, &overrides.set),
        Command::Compare { a, b } => compare(&a, &b),
        Command::Run {
            files,
            out,
            jobs,
            force,
            shard,
            timeout,
            overrides,
        } => {
            let opts = RunOptions {
                out_dir: out,
                jobs,
                force,
                shard,
                timeout_s: timeout,
            };
            run(&files, &overrides.set, opts, multi)
        }
    }
}

fn check(args: &[PathBuf], overrides: &[KeyOverride]) -> ExitCode {
    let (files, expanded) = match expanded_or_exit(args, overrides) {
        Ok(x) => x,
        Err(code) => return code,
    };
    let mut failed = 0;
    for (file, job) in &expanded {
        let checked = job
            .clone()
            .map_err(JobFailure::from)
            .and_then(|job| check_inputs(&job).map(|checked| (job, checked)));
        match checked {
            Ok((job, checked)) => {
                let flat = &checked.flat;
                println!(
                    "ok      {} ({}: {} joints, {} rods, {} segments)",
                    file.display(),
                    job.name,
                    flat.num_joints,
                    flat.num_rods,
                    flat.segments.len()
                );
                if let Some(line) = opening_angle_line(&job, checked.opening) {
                    println!("        {line}");
                }
            }
            Err(e) => {
                failed += 1;
                eprintln!("error: {}", e.report());
            }
        }
    }
    println!(
        "{} file(s), {} job(s) checked, {failed} invalid",
        files.len(),
        expanded.len()
    );
    if failed > 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
}

/// What `check` says of the opening: the flat layout's mean angle, the range of
/// `deploy.target_angle` that opens it (to where its beams would lock), and whether the job's
/// target lies in it.
fn opening_angle_line(
    job: &cshell_batch::job::manifest::Job,
    opening: Option<cshell_batch::job::pipeline::OpeningRange>,
) -> Option<String> {
    let o = opening?;
    let unit = job.units.name();
    let range = format!(
        "flat mean opening angle {:.4} rad: a deploy.target_angle between it and about {:.4} rad opens the linkage (there the beams of one family, {:.3} {unit} wide, would touch across the shortest segment, {:.3} {unit}, if it opened evenly); one below {:.4} closes it",
        o.flat, o.locks_at, o.beam_width, o.shortest_segment, o.flat
    );
    let target = job.deploy.as_ref().and_then(|d| d.target_angle);
    Some(match target {
        Some(t) if t < o.flat => format!("{range}; this job's {t:.4} closes it"),
        Some(t) if t > o.locks_at => format!(
            "{range}; this job's {t:.4} lies beyond it: its beams would lock before it is reached"
        ),
        Some(t) => format!(
            "{range}; this job's {t:.4} opens it by {:.4} rad",
            t - o.flat
        ),
        None => range,
    })
}

fn table(results: &[PathBuf], csv: Option<PathBuf>, markdown: Option<PathBuf>) -> ExitCode {
    use cshell_batch::export::atomic::write_atomic;
    use cshell_batch::export::table::{csv_table, markdown_table};
    let rows = match cshell_batch::export::metrics::collect_metrics(results) {
        Ok(rows) => rows,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    let md = markdown_table(&rows);
    print!("{md}");
    for (path, text) in [(csv, csv_table(&rows)), (markdown, md)] {
        if let Some(path) = path {
            if let Err(e) = write_atomic(&path, text.as_bytes()) {
                eprintln!("error: cannot write {}: {e}", path.display());
                return ExitCode::FAILURE;
            }
        }
    }
    ExitCode::SUCCESS
}

fn run(
    args: &[PathBuf],
    overrides: &[KeyOverride],
    opts: RunOptions,
    multi: MultiProgress,
) -> ExitCode {
    let expanded = match expanded_or_exit(args, overrides) {
        Ok((_, expanded)) => expanded,
        Err(code) => return code,
    };
    let bars = Bars {
        multi,
        bars: Mutex::new(Vec::new()),
    };
    let reports = run_batch(expanded, &opts, &bars);
    let _ = bars.multi.clear();
    print_summary(&reports);
    let failed: Vec<&JobReport> = reports
        .iter()
        .filter(|r| matches!(r.outcome, Outcome::Failed(_)))
        .collect();
    if failed.is_empty() {
        ExitCode::SUCCESS
    } else {
        eprintln!(
            "{} of {} job(s) failed: {}",
            failed.len(),
            reports.len(),
            failed
                .iter()
                .map(|r| r.name.as_str())
                .collect::<Vec<_>>()
                .join(", ")
        );
        ExitCode::FAILURE
    }
}

fn print_summary(reports: &[JobReport]) {
    let width = reports
        .iter()
        .map(|r| r.name.len())
        .max()
        .unwrap_or(3)
        .max(3);
    println!(
        "{:<width$}  {:<7}  {:>8}  {:>6}  {:>5}  {:>8}  {:>6}",
        "job", "status", "time (s)", "#J", "#R", "#segments", "n_q"
    );
    let mut warned = Vec::new();
    for r in reports {
        match &r.outcome {
            Outcome::Done(m) => println!(
                "{:<width$}  {:<7}  {:>8.2}  {:>6}  {:>5}  {:>8}  {:>6}",
                r.name,
                if m.warnings.is_empty() {
                    "done"
                } else {
                    warned.extend(m.warnings.iter().map(|w| (r.name.as_str(), w.as_str())));
                    "done*"
                },
                r.wall_time_s,
                m.num_joints,
                m.num_rods,
                m.num_segments,
                m.n_q.map_or("n/a".to_string(), |n| n.to_string())
            ),
            Outcome::Skipped => println!(
                "{:<width$}  {:<7}  {:>8.2}",
                r.name, "skipped", r.wall_time_s
            ),
            Outcome::Failed(e) => {
                println!(
                    "{:<width$}  {:<7}  {:>8.2}",
                    r.name, "FAILED", r.wall_time_s
                );
                eprintln!("error: {}", e.report());
            }
        }
    }
    if !warned.is_empty() {
        println!("* done with warnings (also in status.json, metrics.json and report.html):");
        for (job, warning) in warned {
            println!("  {job}: {warning}");
        }
    }
}

/// The options of `cshell-batch paper-table`.
#[derive(clap::Args)]
struct PaperTableArgs {
    /// Results folder of the rows' jobs.
    #[arg(value_name = "RESULTS")]
    results: PathBuf,
    /// The rows file: our job and the paper's figures per model (scripts/table1/rows.toml).
    #[arg(long, value_name = "FILE")]
    rows: PathBuf,
    /// Write the Markdown table to this file (else print it).
    #[arg(long, value_name = "FILE")]
    markdown: Option<PathBuf>,
    /// How the rows were run, for the table's title (`full` or `quick`).
    #[arg(long, default_value = "full")]
    mode: String,
    /// The command named in the table's header as the one that made it.
    #[arg(long, default_value = "cshell-batch paper-table")]
    command: String,
    /// Record the run's Tgt. Fit., Final En. and Final Obj. per row into this file.
    #[arg(long, value_name = "FILE")]
    record: Option<PathBuf>,
    /// With --record: the band's floor in percentage points.
    #[arg(long, default_value_t = 2.0, value_name = "POINTS")]
    band_absolute: f64,
    /// With --record: the band as a share of the recorded value.
    #[arg(long, default_value_t = 0.05, value_name = "SHARE")]
    band_relative: f64,
    /// Fail unless every figure recorded in this file is matched within its band.
    #[arg(long, value_name = "FILE")]
    check: Option<PathBuf>,
}

fn read_toml<T: serde::de::DeserializeOwned>(path: &std::path::Path) -> Result<T, String> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| format!("cannot read {}: {e}", path.display()))?;
    toml::from_str(&text).map_err(|e| format!("{}: {}", path.display(), e.to_string().trim()))
}

fn paper_table(a: PaperTableArgs) -> ExitCode {
    use cshell_batch::export::atomic::write_atomic;
    use cshell_batch::export::paper_table::{
        check_bands, record, render_markdown, Bands, Recording, RowsSpec, TableContext,
    };
    let spec: RowsSpec = match read_toml(&a.rows) {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return ExitCode::from(2);
        }
    };
    if let Err(e) = spec.validate() {
        eprintln!("error: {}: {e}", a.rows.display());
        return ExitCode::from(2);
    }
    let metrics =
        match cshell_batch::export::metrics::collect_metrics(std::slice::from_ref(&a.results)) {
            Ok(m) => m,
            Err(e) => {
                eprintln!("error: {e:#}");
                return ExitCode::from(2);
            }
        };
    // A job whose last run failed keeps its older results folder: those are not this run's.
    let failed_jobs: Vec<String> = spec
        .rows
        .iter()
        .map(|r| r.job.clone())
        .filter(|job| a.results.join(format!("{job}.status.json")).is_file())
        .collect();
    let metrics: Vec<_> = metrics
        .into_iter()
        .filter(|m| !failed_jobs.contains(&m.job))
        .collect();
    let md = render_markdown(
        &spec,
        &metrics,
        &TableContext {
            mode: &a.mode,
            command: &a.command,
            failed_jobs: &failed_jobs,
        },
    );
    let write = |path: &PathBuf, text: &str| {
        write_atomic(path, text.as_bytes()).map_err(|e| {
            eprintln!("error: cannot write {}: {e}", path.display());
            ExitCode::FAILURE
        })
    };
    match &a.markdown {
        Some(path) => {
            if let Err(code) = write(path, &md) {
                return code;
            }
        }
        None => print!("{md}"),
    }
    if let Some(path) = &a.record {
        let bands = Bands {
            absolute: a.band_absolute,
            relative: a.band_relative,
        };
        let recording = match record(&spec, &metrics, &a.mode, bands) {
            Ok(r) => r,
            Err(gaps) => {
                for g in &gaps {
                    eprintln!("record: {g}");
                }
                eprintln!("nothing recorded: every row needs its figures");
                return ExitCode::FAILURE;
            }
        };
        let serialised = match toml::to_string(&recording) {
            Ok(t) => t,
            Err(e) => {
                eprintln!("error: cannot serialise the recording: {e}");
                return ExitCode::FAILURE;
            }
        };
        let text = format!(
            "# Figures of `{}` ({} mode), recorded by `cshell-batch paper-table --record`: a later\n\
             # run passes `--check` when each is within max(absolute, relative · |value|).\n{}",
            a.results.display(),
            a.mode,
            serialised
        );
        if let Err(code) = write(path, &text) {
            return code;
        }
    }
    if let Some(path) = &a.check {
        let recording: Recording = match read_toml(path) {
            Ok(r) => r,
            Err(e) => {
                eprintln!("error: {e}");
                return ExitCode::from(2);
            }
        };
        let mut problems = check_bands(&recording, &spec, &metrics);
        if recording.mode != a.mode {
            problems.push(format!(
                "the recording is of {} mode, this table of {} mode",
                recording.mode, a.mode
            ));
        }
        if !problems.is_empty() {
            for p in &problems {
                eprintln!("band check: {p}");
            }
            eprintln!(
                "{} figure(s) outside the bands recorded in {}",
                problems.len(),
                path.display()
            );
            return ExitCode::FAILURE;
        }
        let figures: usize = recording.rows.values().map(|r| r.len()).sum();
        eprintln!(
            "band check: all {figures} figures of {} rows within the bands of {}",
            recording.rows.len(),
            path.display()
        );
    }
    ExitCode::SUCCESS
}

/// The options of `cshell-batch slurm`.
#[derive(clap::Args)]
struct SlurmArgs {
    /// Job files, or folders whose *.toml files are jobs.
    #[arg(required = true, value_name = "JOB")]
    files: Vec<PathBuf>,
    /// Results folder shared by the tasks; the script and the task logs go to OUT/.slurm/.
    #[arg(long, default_value = "results")]
    out: PathBuf,
    /// Array tasks (default: one per job; never more than the jobs).
    #[arg(long, value_name = "N")]
    tasks: Option<usize>,
    /// Slurm partition.
    #[arg(long, value_name = "P")]
    partition: Option<String>,
    /// Time limit per task, in Slurm's format (e.g. 30:00).
    #[arg(long, value_name = "T")]
    time: Option<String>,
    /// CPUs per task (the task's jobs use that many threads).
    #[arg(long, default_value_t = 1, value_name = "C")]
    cpus_per_task: usize,
    /// Where to write the script [default: OUT/.slurm/cshell-batch.sbatch].
    #[arg(long, value_name = "FILE")]
    script: Option<PathBuf>,
    /// Submit the script with sbatch and print the job id.
    #[arg(long)]
    submit: bool,
    /// Submit, wait until every task has ended, then report the jobs that failed.
    #[arg(long)]
    wait: bool,
    /// Give up waiting after this many seconds.
    #[arg(long, value_name = "SECONDS")]
    timeout: Option<u64>,
    /// Pass --force to every task's run.
    #[arg(long)]
    force: bool,
    /// Wall-time limit of each job in seconds, passed on as every task's `run --timeout`.
    #[arg(long, value_name = "SECONDS", value_parser = positive_seconds)]
    job_timeout: Option<f64>,
    /// Passed on to every task's run.
    #[command(flatten)]
    overrides: Overrides,
}

/// A wall-time limit: a finite number of seconds above 0.
fn positive_seconds(text: &str) -> Result<f64, String> {
    match text.trim().parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 => Ok(s),
        _ => Err(format!(
            "expected a number of seconds above 0 (e.g. 3600 or 0.5), found `{text}`"
        )),
    }
}

/// The job files' expansion, or the exit code after printing why there is none.
fn expanded_or_exit(
    args: &[PathBuf],
    overrides: &[KeyOverride],
) -> Result<(Vec<PathBuf>, Vec<ExpandedJob>), ExitCode> {
    let files = collect_job_files(args).map_err(|e| {
        eprintln!("error: {e:#}");
        ExitCode::from(2)
    })?;
    let expanded = expand_jobs(&files, overrides).map_err(|e| {
        eprintln!("error: {e}");
        ExitCode::from(2)
    })?;
    Ok((files, expanded))
}

fn slurm(a: SlurmArgs) -> ExitCode {
    use cshell_batch::job::slurm::{sbatch_script, submit, wait_for, ArraySpec};
    let (files, expanded) = match expanded_or_exit(&a.files, &a.overrides.set) {
        Ok(x) => x,
        Err(code) => return code,
    };
    // Invalid jobs would only fail on the cluster: refuse before anything is submitted.
    let invalid: Vec<&JobError> = expanded
        .iter()
        .filter_map(|(_, j)| j.as_ref().err())
        .collect();
    if !invalid.is_empty() {
        for e in &invalid {
            eprintln!("error: {e}");
        }
        eprintln!(
            "{} invalid job(s); nothing written or submitted",
            invalid.len()
        );
        return ExitCode::from(2);
    }
    let jobs = expanded.len();
    // One task per job by default, within Slurm's default MaxArraySize of 1001.
    let tasks = a.tasks.unwrap_or(jobs.min(1000)).clamp(1, jobs);
    let absolute = |p: &PathBuf| std::fs::canonicalize(p).unwrap_or_else(|_| p.clone());
    if let Err(e) = std::fs::create_dir_all(&a.out) {
        eprintln!("error: cannot create {}: {e}", a.out.display());
        return ExitCode::FAILURE;
    }
    let spec = ArraySpec {
        executable: std::env::current_exe()
            .map(|p| absolute(&p))
            .unwrap_or_else(|_| "cshell-batch".into()),
        job_files: files.iter().map(absolute).collect(),
        out_dir: absolute(&a.out),
        tasks,
        jobs,
        partition: a.partition,
        time: a.time,
        cpus_per_task: a.cpus_per_task.max(1),
        force: a.force,
        overrides: a.overrides.set.iter().map(KeyOverride::to_arg).collect(),
        job_timeout_s: a.job_timeout,
    };
    let script = a
        .script
        .unwrap_or_else(|| spec.slurm_dir().join("cshell-batch.sbatch"));
    let written = std::fs::create_dir_all(spec.log_dir()).and_then(|_| {
        if let Some(dir) = script.parent().filter(|d| !d.as_os_str().is_empty()) {
            std::fs::create_dir_all(dir)?;
        }
        cshell_batch::export::atomic::write_atomic(&script, sbatch_script(&spec).as_bytes())
    });
    if let Err(e) = written {
        eprintln!("error: cannot write {}: {e}", script.display());
        return ExitCode::FAILURE;
    }
    println!(
        "wrote {} ({jobs} job(s) in {tasks} array task(s))",
        script.display()
    );
    // --wait submits too.
    if !(a.submit || a.wait) {
        return ExitCode::SUCCESS;
    }
    let id = match submit(&script) {
        Ok(id) => id,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::FAILURE;
        }
    };
    println!(
        "submitted job array {id}; task logs in {}",
        spec.log_dir().display()
    );
    if !a.wait {
        return ExitCode::SUCCESS;
    }
    let timeout = a.timeout.map(Duration::from_secs);
    if let Err(e) = wait_for(&id, Duration::from_secs(1), timeout) {
        eprintln!("error: {e:#}");
        return ExitCode::FAILURE;
    }
    println!("job array {id} ended");
    let task_of = |position: usize| Shard::index_of(position, tasks);
    report_states(&expanded, &spec.out_dir, Some(&task_of))
}

fn status(args: &[PathBuf], out: &std::path::Path, overrides: &[KeyOverride]) -> ExitCode {
    match expanded_or_exit(args, overrides) {
        Ok((_, expanded)) => report_states(&expanded, out, None),
        Err(code) => code,
    }
}

/// Prints each job's state (and, after an array, its task); success when every job is done.
fn report_states(
    expanded: &[ExpandedJob],
    out: &std::path::Path,
    task_of: Option<&dyn Fn(usize) -> usize>,
) -> ExitCode {
    let states = job_states(expanded, out);
    let width = states.iter().map(|(n, _)| n.len()).max().unwrap_or(3);
    let mut not_done = 0;
    for (position, (name, state)) in states.iter().enumerate() {
        let (word, detail) = match state {
            JobState::Done => ("done", String::new()),
            JobState::Stale => ("stale", "results of an older version of the job".into()),
            JobState::Failed(m) => ("FAILED", m.clone()),
            JobState::Missing => ("missing", "no results".into()),
            JobState::Invalid(m) => ("INVALID", m.clone()),
        };
        if *state != JobState::Done {
            not_done += 1;
        }
        let task = task_of.map_or(String::new(), |t| format!("task {:>3}  ", t(position)));
        println!("{task}{name:<width$}  {word:<7}  {detail}");
    }
    println!(
        "{} job(s): {} done, {not_done} not done",
        states.len(),
        states.len() - not_done
    );
    if not_done == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::FAILURE
    }
}

fn compare(a: &std::path::Path, b: &std::path::Path) -> ExitCode {
    match cshell_batch::export::compare::compare_results(a, b) {
        Ok(found) if found.differences == 0 => {
            println!(
                "{} and {} hold the same jobs with the same metrics.json and deployed.json (times and machine aside)",
                a.display(),
                b.display()
            );
            ExitCode::SUCCESS
        }
        Ok(found) => {
            for d in &found.lines {
                println!("{d}");
            }
            eprintln!(
                "{} difference{}",
                found.differences,
                if found.differences == 1 { "" } else { "s" }
            );
            ExitCode::FAILURE
        }
        Err(e) => {
            eprintln!("error: {e:#}");
            ExitCode::from(2)
        }
    }
}
