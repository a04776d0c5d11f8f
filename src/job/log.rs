//! Logging set-up: a concise stderr log, plus a full log file per job.
//!
//! Every job runs inside a `tracing` span named `job` with the job's `name`; the runner
//! registers the job's log file first ([`register_job_log`]), the [`JobLogLayer`] opens it when
//! the span is created and appends every event recorded inside the span (DEBUG and above).

use std::fmt::Write as _;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use tracing::field::{Field, Visit};
use tracing::span::{Attributes, Id};
use tracing::{Event, Subscriber};
use tracing_subscriber::layer::Context;
use tracing_subscriber::registry::LookupSpan;
use tracing_subscriber::Layer;

/// Name of the span that scopes one job.
pub const JOB_SPAN: &str = "job";

struct JobLogFile {
    out: Arc<Mutex<BufWriter<File>>>,
    started: Instant,
}

/// Routes events inside a `job` span to that job's log file.
pub struct JobLogLayer;

/// Log files of the jobs about to start, by job name. The runner registers the path before it
/// opens the job's span, so the span itself carries only the job name (which the stderr log
/// shows).
static PENDING_LOGS: Mutex<Vec<(String, PathBuf)>> = Mutex::new(Vec::new());

/// Registers where the log of the next `job` span named `name` goes.
pub fn register_job_log(name: &str, path: &std::path::Path) {
    if let Ok(mut pending) = PENDING_LOGS.lock() {
        pending.retain(|(n, _)| n != name);
        pending.push((name.to_string(), path.to_path_buf()));
    }
}

fn take_job_log(name: &str) -> Option<PathBuf> {
    let mut pending = PENDING_LOGS.lock().ok()?;
    let i = pending.iter().position(|(n, _)| n == name)?;
    Some(pending.swap_remove(i).1)
}

#[derive(Default)]
struct NameVisitor(Option<String>);

impl Visit for NameVisitor {
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "name" {
            self.0 = Some(value.to_string());
        }
    }
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "name" {
            self.0 = Some(format!("{value:?}").trim_matches('"').to_string());
        }
    }
}

#[derive(Default)]
struct LineVisitor {
    message: String,
    fields: String,
}

impl Visit for LineVisitor {
    fn record_debug(&mut self, field: &Field, value: &dyn std::fmt::Debug) {
        if field.name() == "message" {
            let _ = write!(self.message, "{value:?}");
        } else {
            let _ = write!(self.fields, " {}={value:?}", field.name());
        }
    }
    fn record_str(&mut self, field: &Field, value: &str) {
        if field.name() == "message" {
            self.message.push_str(value);
        } else {
            let _ = write!(self.fields, " {}={value}", field.name());
        }
    }
}

impl<S> Layer<S> for JobLogLayer
where
    S: Subscriber + for<'a> LookupSpan<'a>,
{
    fn on_new_span(&self, attrs: &Attributes<'_>, id: &Id, ctx: Context<'_, S>) {
        if attrs.metadata().name() != JOB_SPAN {
            return;
        }
        let mut visitor = NameVisitor::default();
        attrs.record(&mut visitor);
        let Some(path) = visitor.0.as_deref().and_then(take_job_log) else {
            return;
        };
        let Some(span) = ctx.span(id) else {
            return;
        };
        // A log that cannot be created must not fail the job; the stderr log still has it all.
        if let Ok(file) = File::create(&path) {
            span.extensions_mut().insert(JobLogFile {
                out: Arc::new(Mutex::new(BufWriter::new(file))),
                started: Instant::now(),
            });
        }
    }

    fn on_event(&self, event: &Event<'_>, ctx: Context<'_, S>) {
        let Some(scope) = ctx.event_scope(event) else {
            return;
        };
        for span in scope.from_root() {
            let ext = span.extensions();
            if let Some(log) = ext.get::<JobLogFile>() {
                let mut v = LineVisitor::default();
                event.record(&mut v);
                let meta = event.metadata();
                if let Ok(mut out) = log.out.lock() {
                    let _ = writeln!(
                        out,
                        "{:>9.3}s {:>5} {}: {}{}",
                        log.started.elapsed().as_secs_f64(),
                        meta.level(),
                        meta.target(),
                        v.message,
                        v.fields
                    );
                }
                return;
            }
        }
    }

    fn on_close(&self, id: Id, ctx: Context<'_, S>) {
        if let Some(span) = ctx.span(&id) {
            if let Some(log) = span.extensions().get::<JobLogFile>() {
                if let Ok(mut out) = log.out.lock() {
                    let _ = out.flush();
                }
            }
        }
    }
}

/// A stderr writer that suspends the progress bars while it prints, so log lines and bars do
/// not overwrite each other.
#[derive(Clone)]
pub struct SuspendingStderr {
    pub bars: indicatif::MultiProgress,
}

pub struct SuspendingWriter {
    bars: indicatif::MultiProgress,
    buf: Vec<u8>,
}

impl Write for SuspendingWriter {
    fn write(&mut self, data: &[u8]) -> std::io::Result<usize> {
        self.buf.extend_from_slice(data);
        Ok(data.len())
    }
    fn flush(&mut self) -> std::io::Result<()> {
        if !self.buf.is_empty() {
            let buf = std::mem::take(&mut self.buf);
            self.bars.suspend(|| {
                let _ = std::io::stderr().write_all(&buf);
            });
        }
        Ok(())
    }
}

impl Drop for SuspendingWriter {
    fn drop(&mut self) {
        let _ = self.flush();
    }
}

impl<'a> tracing_subscriber::fmt::MakeWriter<'a> for SuspendingStderr {
    type Writer = SuspendingWriter;
    fn make_writer(&'a self) -> Self::Writer {
        SuspendingWriter {
            bars: self.bars.clone(),
            buf: Vec::new(),
        }
    }
}

/// Installs the global subscriber: stderr at the level named by `RUST_LOG` (a plain level such
/// as `warn`, `info`, `debug`; default `info`), job files at DEBUG.
pub fn init(bars: &indicatif::MultiProgress) {
    use tracing_subscriber::filter::LevelFilter;
    use tracing_subscriber::prelude::*;
    let level = std::env::var("RUST_LOG")
        .ok()
        .and_then(|s| s.trim().parse::<LevelFilter>().ok())
        .unwrap_or(LevelFilter::INFO);
    let stderr = tracing_subscriber::fmt::layer()
        .with_writer(SuspendingStderr { bars: bars.clone() })
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .without_time()
        .with_filter(level);
    let files = JobLogLayer.with_filter(LevelFilter::DEBUG);
    let _ = tracing_subscriber::registry()
        .with(stderr)
        .with(files)
        .try_init();
}
