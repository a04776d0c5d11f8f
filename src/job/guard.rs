//! What keeps one job from taking the batch down with it: a panic (a bug) in a job becomes
//! that job's failure, and a job that runs past its wall-time limit (`--timeout`) is stopped.
//!
//! The limit is checked cooperatively, at every progress report a stage makes (each
//! continuation step of a deployment, each planarisation iteration, each optimiser iteration):
//! the check unwinds the job's stack with a [`TimeLimitReached`] payload, which
//! [`run_guarded`] turns into [`JobFailure::TimedOut`]. Unwinding rather than threading a
//! "stop" result through every core keeps the cores free of batch concerns, and it drops
//! everything the job holds on the way, its staging folder included, so no partial results
//! remain. (`resume_unwind` does not run the panic hook, so nothing is printed.)

use std::any::Any;
use std::cell::{Cell, RefCell};
use std::panic::{catch_unwind, resume_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Mutex, Once};
use std::time::{Duration, Instant};

use super::outcome::JobFailure;

/// A job's wall-time limit.
#[derive(Debug)]
pub struct Deadline {
    started: Instant,
    limit: Duration,
    /// The last progress label, for the message.
    during: Mutex<String>,
}

/// The unwind payload of a job stopped at its limit.
#[derive(Debug)]
pub struct TimeLimitReached {
    pub during: String,
}

impl Deadline {
    pub fn new(started: Instant, limit_s: f64) -> Self {
        Deadline {
            started,
            // A limit beyond what a Duration holds (~5.8e11 years) is no limit.
            limit: Duration::try_from_secs_f64(limit_s).unwrap_or(Duration::MAX),
            during: Mutex::new(String::new()),
        }
    }

    pub fn limit_s(&self) -> f64 {
        self.limit.as_secs_f64()
    }

    /// Notes what the job is doing (`label`, when given) and stops the job if it is past its
    /// limit.
    pub fn check(&self, label: Option<&str>) {
        let during = {
            let mut during = self.during.lock().unwrap_or_else(|e| e.into_inner());
            if let Some(label) = label {
                during.clear();
                during.push_str(label);
            }
            if self.started.elapsed() <= self.limit {
                return;
            }
            during.clone()
        }; // the lock is released before unwinding (not poisoned)
        resume_unwind(Box::new(TimeLimitReached { during }));
    }
}

thread_local! {
    /// Set while this thread runs a job under [`run_guarded`]: its panics are the job's.
    static IN_JOB: Cell<bool> = const { Cell::new(false) };
    /// The message and location of the last panic raised on this thread (by the hook).
    static LAST_PANIC: RefCell<Option<(String, String)>> = const { RefCell::new(None) };
}

/// Jobs running under [`run_guarded`] in this process.
static GUARDED_JOBS: AtomicUsize = AtomicUsize::new(0);

/// Installs (once per process) a panic hook that keeps a job's panic off the console: the
/// job's failure line reports it. On the job's own thread it records the message and where the
/// panic was raised; a panic on a rayon worker while jobs run (a job's parallel loop, whose
/// panic reaches the job's thread as its payload) is not printed either. Elsewhere the previous
/// hook runs as before.
fn install_panic_hook() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        let previous = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            if IN_JOB.with(Cell::get) {
                let location = info.location().map(|l| l.to_string()).unwrap_or_default();
                let message = payload_message(info.payload());
                LAST_PANIC.with(|p| *p.borrow_mut() = Some((message, location)));
            } else if GUARDED_JOBS.load(Ordering::SeqCst) == 0
                || rayon::current_thread_index().is_none()
            {
                previous(info);
            }
        }));
    });
}

/// The text of a panic payload.
fn payload_message(payload: &(dyn Any + Send)) -> String {
    if let Some(s) = payload.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = payload.downcast_ref::<String>() {
        s.clone()
    } else {
        "a panic without a message".to_string()
    }
}

/// Runs `job` so that neither a panic nor its time limit escapes: both become its failure,
/// named by `name` (the job file and job, e.g. "a.toml: job `a`"). `deadline` is the limit
/// `job` checks (see [`Deadline::check`]).
pub fn run_guarded<T>(
    name: &str,
    deadline: Option<&Deadline>,
    job: impl FnOnce() -> Result<T, JobFailure>,
) -> Result<T, JobFailure> {
    install_panic_hook();
    let was_in_job = IN_JOB.with(|f| f.replace(true));
    GUARDED_JOBS.fetch_add(1, Ordering::SeqCst);
    LAST_PANIC.with(|p| p.borrow_mut().take());
    let outcome = catch_unwind(AssertUnwindSafe(job));
    GUARDED_JOBS.fetch_sub(1, Ordering::SeqCst);
    IN_JOB.with(|f| f.set(was_in_job));
    match outcome {
        Ok(result) => result,
        Err(payload) => {
            if let Some(stop) = payload.downcast_ref::<TimeLimitReached>() {
                return Err(JobFailure::TimedOut {
                    job: name.to_string(),
                    limit_s: deadline.map_or(0.0, Deadline::limit_s),
                    during: (!stop.during.is_empty()).then(|| stop.during.clone()),
                });
            }
            let mut message = payload_message(payload.as_ref());
            // Only a panic raised on this thread left its location here (one raised in a
            // parallel loop on another thread arrives with its message alone); the message must
            // match, as this thread may have run another job's parallel work meanwhile.
            if let Some((recorded, location)) = LAST_PANIC.with(|p| p.borrow_mut().take()) {
                if recorded == message && !location.is_empty() {
                    message.push_str(&format!(" (at {location})"));
                }
            }
            Err(JobFailure::Internal {
                job: name.to_string(),
                message,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_panic_becomes_the_jobs_failure_with_its_location() {
        let r: Result<(), _> = run_guarded("t", None, || {
            let v: Vec<usize> = Vec::new();
            let _ = v[std::hint::black_box(3)];
            Ok(())
        });
        let Err(JobFailure::Internal { message, .. }) = r else {
            panic!("expected an internal error, got {r:?}");
        };
        assert!(message.contains("index out of bounds"), "{message}");
        assert!(message.contains("(at src/job/guard.rs:"), "{message}");
        // The hook is restored for threads outside jobs.
        assert!(!IN_JOB.with(Cell::get));
    }

    #[test]
    fn a_job_past_its_limit_stops_at_its_next_check() {
        let deadline = Deadline::new(Instant::now(), 0.01);
        let checks = Cell::new(0);
        let r: Result<(), _> = run_guarded("t", Some(&deadline), || loop {
            checks.set(checks.get() + 1);
            deadline.check(Some("deploy: step 3/30"));
            std::thread::sleep(Duration::from_millis(2));
        });
        let Err(JobFailure::TimedOut {
            limit_s, during, ..
        }) = r
        else {
            panic!("expected a time-out, got {r:?}");
        };
        assert_eq!(limit_s, 0.01);
        assert_eq!(during.as_deref(), Some("deploy: step 3/30"));
        assert!(checks.get() >= 2);
        // Within the limit nothing happens.
        let relaxed = Deadline::new(Instant::now(), 60.0);
        assert_eq!(
            run_guarded("t", Some(&relaxed), || {
                relaxed.check(None);
                Ok(7)
            })
            .unwrap(),
            7
        );
    }
}
