//! `cshell-batch`: the command-line front end. Thin: parses arguments, shows progress, maps
//! outcomes to exit codes; all work happens in the library.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::Mutex;
use std::time::Duration;

use clap::{Parser, Subcommand};
use indicatif::{MultiProgress, ProgressBar, ProgressDrawTarget, ProgressStyle};

use cshell_batch::job::manifest::load_job;
use cshell_batch::job::outcome::JobFailure;
use cshell_batch::job::pipeline::build_flat_design;
use cshell_batch::job::runner::{
    collect_job_files, run_batch, BatchObserver, JobReport, Outcome, RunOptions,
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
    },
    /// Parse and validate jobs, including their layouts, without running the stages.
    Check {
        #[arg(required = true, value_name = "JOB")]
        files: Vec<PathBuf>,
    },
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
        Command::Check { files } => check(&files),
        Command::Table {
            results,
            csv,
            markdown,
        } => table(&results, csv, markdown),
        Command::Run {
            files,
            out,
            jobs,
            force,
        } => run(&files, out, jobs, force, multi),
    }
}

fn check(args: &[PathBuf]) -> ExitCode {
    let files = match collect_job_files(args) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    let mut failed = 0;
    for f in &files {
        let checked = load_job(f)
            .map_err(JobFailure::from)
            .and_then(|job| build_flat_design(&job).map(|flat| (job, flat)));
        match checked {
            Ok((job, flat)) => println!(
                "ok      {} ({}: {} joints, {} rods, {} segments)",
                f.display(),
                job.name,
                flat.num_joints,
                flat.num_rods,
                flat.segments.len()
            ),
            Err(e) => {
                failed += 1;
                eprintln!("error: {}", e.report());
            }
        }
    }
    println!("{} job(s) checked, {failed} invalid", files.len());
    if failed > 0 {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    }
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

fn run(args: &[PathBuf], out: PathBuf, jobs: usize, force: bool, multi: MultiProgress) -> ExitCode {
    let files = match collect_job_files(args) {
        Ok(f) => f,
        Err(e) => {
            eprintln!("error: {e:#}");
            return ExitCode::from(2);
        }
    };
    let bars = Bars {
        multi,
        bars: Mutex::new(Vec::new()),
    };
    let opts = RunOptions {
        out_dir: out,
        jobs,
        force,
    };
    let reports = run_batch(&files, &opts, &bars);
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
    for r in reports {
        match &r.outcome {
            Outcome::Done(m) => println!(
                "{:<width$}  {:<7}  {:>8.2}  {:>6}  {:>5}  {:>8}  {:>6}",
                r.name,
                "done",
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
}
