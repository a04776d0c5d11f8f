//! Typed outcomes of a job: what failed (invalid input, a stage with its step, solver status
//! and residual, or file I/O), with the error sources kept, so that the batch summary and
//! `status.json` can say more than a message.

use std::error::Error as StdError;
use std::fmt;

use serde::Serialize;
use thiserror::Error;

use super::error::JobError;
use crate::export::ExportError;
use crate::geom::bspline::BSplineError;
use crate::geom::mesh::MeshError;
use crate::geom::network::NetworkError;
use crate::import::ImportError;
use crate::linkage::model::LinkageError;
use crate::rod::material::MaterialError;
use crate::stages::cut::CutError;
use crate::stages::deploy::DeployError;

/// The stages of a job, in pipeline order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    Layout,
    Material,
    Surface,
    /// The planarisation of the surface into the flat layout.
    Flatten,
    /// Building the linkage from the layout (and its clean rest state).
    Linkage,
    /// The flat equilibrium the flat-state outputs are evaluated on.
    FlatEquilibrium,
    Deploy,
    /// The design optimisation (and the optimised design's flat state and deployment).
    Optimise,
    Cut,
    Stress,
    Meshes,
    Plots,
    Report,
}

impl Stage {
    pub fn name(self) -> &'static str {
        match self {
            Stage::Layout => "layout",
            Stage::Material => "material",
            Stage::Surface => "surface",
            Stage::Flatten => "flatten",
            Stage::Linkage => "linkage",
            Stage::FlatEquilibrium => "flat equilibrium",
            Stage::Deploy => "deploy",
            Stage::Optimise => "optimise",
            Stage::Cut => "cut",
            Stage::Stress => "stress",
            Stage::Meshes => "meshes",
            Stage::Plots => "plots",
            Stage::Report => "report",
        }
    }
}

/// The error a stage ended with, by the layer it came from.
#[derive(Debug, Error)]
pub enum StageError {
    #[error(transparent)]
    Import(#[from] ImportError),
    #[error(transparent)]
    Network(#[from] NetworkError),
    #[error(transparent)]
    Generator(#[from] crate::geom::layout::LayoutError),
    #[error(transparent)]
    Layout(#[from] crate::stages::layout::LayoutStageError),
    #[error(transparent)]
    Material(#[from] MaterialError),
    #[error(transparent)]
    Surface(#[from] BSplineError),
    #[error(transparent)]
    Mesh(#[from] MeshError),
    #[error(transparent)]
    Flatten(#[from] crate::stages::flatten::FlattenError),
    #[error(transparent)]
    Linkage(#[from] LinkageError),
    #[error(transparent)]
    Deploy(#[from] DeployError),
    #[error(transparent)]
    DesignFit(#[from] crate::design::fit::FitError),
    #[error(transparent)]
    Optimise(#[from] crate::stages::optimise::OptimiseStageError),
    #[error(transparent)]
    Cut(#[from] CutError),
    #[error(transparent)]
    Export(#[from] ExportError),
    /// A condition the pipeline itself checks (e.g. a layout source without a material).
    #[error("{0}")]
    Invalid(String),
}

/// Why a job did not produce results.
#[derive(Debug)]
pub enum JobFailure {
    /// The job file does not parse or validate; nothing ran.
    InvalidInput(JobError),
    /// A stage failed. `context` names the job file and, where there is one, the key.
    StageFailed {
        stage: Stage,
        context: Option<String>,
        source: StageError,
    },
    /// Reading or writing a file failed.
    Io {
        context: String,
        source: std::io::Error,
    },
    /// The job panicked: a bug, caught so that the batch goes on. `job` names the file and
    /// the job; `message` is the panic's (with its source location when it was raised on the
    /// job's own thread).
    Internal { job: String, message: String },
    /// The job ran past the wall-time limit (`--timeout`) and was stopped; `during` is its
    /// last progress report (e.g. "deploy: step 3/30").
    TimedOut {
        job: String,
        limit_s: f64,
        during: Option<String>,
    },
}

impl From<JobError> for JobFailure {
    fn from(e: JobError) -> Self {
        JobFailure::InvalidInput(e)
    }
}

impl fmt::Display for JobFailure {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            JobFailure::InvalidInput(e) => e.fmt(f),
            JobFailure::StageFailed {
                context: Some(c), ..
            } => f.write_str(c),
            JobFailure::StageFailed {
                context: None,
                source,
                ..
            } => source.fmt(f),
            JobFailure::Io { context, .. } => f.write_str(context),
            JobFailure::Internal { job, message } => write!(
                f,
                "{job} hit an internal error (a bug; please report it with the job file): {message}"
            ),
            JobFailure::TimedOut {
                job,
                limit_s,
                during,
            } => {
                write!(
                    f,
                    "{job} exceeded the wall-time limit of {limit_s} s (--timeout)"
                )?;
                if let Some(during) = during {
                    write!(f, " during {during}")?;
                }
                f.write_str("; no results written")
            }
        }
    }
}

impl StdError for JobFailure {
    fn source(&self) -> Option<&(dyn StdError + 'static)> {
        match self {
            JobFailure::InvalidInput(_) => None,
            JobFailure::StageFailed {
                context: Some(_),
                source,
                ..
            } => Some(source),
            // Without a context the stage error is this error's own text; go on below it.
            JobFailure::StageFailed {
                context: None,
                source,
                ..
            } => source.source(),
            JobFailure::Io { source, .. } => Some(source),
            JobFailure::Internal { .. } | JobFailure::TimedOut { .. } => None,
        }
    }
}

/// A Newton solve that ended a stage: where, how and how far from equilibrium.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct SolverFailure {
    /// Continuation step (0 = the flat pre-solve; steps + 1 = the final solve).
    pub step: usize,
    pub steps: usize,
    pub status: String,
    /// `‖g_free‖₂` when the solver stopped.
    pub residual: f64,
    /// For an opening step that failed: the average angle of the last equilibrium reached.
    pub angle_reached: Option<f64>,
}

impl JobFailure {
    pub fn stage(stage: Stage, context: impl Into<String>, source: impl Into<StageError>) -> Self {
        JobFailure::StageFailed {
            stage,
            context: Some(context.into()),
            source: source.into(),
        }
    }

    /// A stage failure whose source error already names what failed.
    pub fn stage_bare(stage: Stage, source: impl Into<StageError>) -> Self {
        JobFailure::StageFailed {
            stage,
            context: None,
            source: source.into(),
        }
    }

    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        JobFailure::Io {
            context: context.into(),
            source,
        }
    }

    /// `"invalid_input"`, `"stage_failed"`, `"io"`, `"internal_error"` or `"timed_out"`.
    pub fn kind(&self) -> &'static str {
        match self {
            JobFailure::InvalidInput(_) => "invalid_input",
            JobFailure::StageFailed { .. } => "stage_failed",
            JobFailure::Io { .. } => "io",
            JobFailure::Internal { .. } => "internal_error",
            JobFailure::TimedOut { .. } => "timed_out",
        }
    }

    pub fn failed_stage(&self) -> Option<Stage> {
        match self {
            JobFailure::StageFailed { stage, .. } => Some(*stage),
            _ => None,
        }
    }

    /// The Newton solve that failed, when a solver ended the stage.
    pub fn solver_failure(&self) -> Option<SolverFailure> {
        let JobFailure::StageFailed {
            source: StageError::Deploy(failure),
            ..
        } = self
        else {
            return None;
        };
        let (step, steps, status, residual, angle_reached) = match failure {
            DeployError::StepFailed {
                step,
                steps,
                status,
                residual,
            } => (step, steps, status, residual, None),
            DeployError::OpeningFailed {
                step,
                steps,
                angle,
                status,
                residual,
                ..
            } => (step, steps, status, residual, Some(*angle)),
            _ => return None,
        };
        Some(SolverFailure {
            step: *step,
            steps: *steps,
            status: format!("{status:?}"),
            residual: *residual,
            angle_reached,
        })
    }

    /// The whole message on one line: this error and every source below it, joined by `: `.
    pub fn report(&self) -> String {
        let mut text = self.to_string();
        let mut next = self.source();
        while let Some(e) = next {
            // Many errors print their source in their own message too (`cannot read: {source}`);
            // a cause is said once.
            let cause = e.to_string();
            if !text.ends_with(&cause) {
                text.push_str(": ");
                text.push_str(&cause);
            }
            next = e.source();
        }
        text
    }
}

/// Attaches the failing stage (and a context naming the job file and key) to a stage error.
pub trait InStage<T> {
    fn in_stage(self, stage: Stage, context: impl FnOnce() -> String) -> Result<T, JobFailure>;
    fn in_stage_bare(self, stage: Stage) -> Result<T, JobFailure>;
}

impl<T, E: Into<StageError>> InStage<T> for Result<T, E> {
    fn in_stage(self, stage: Stage, context: impl FnOnce() -> String) -> Result<T, JobFailure> {
        self.map_err(|e| JobFailure::stage(stage, context(), e))
    }

    fn in_stage_bare(self, stage: Stage) -> Result<T, JobFailure> {
        self.map_err(|e| JobFailure::stage_bare(stage, e))
    }
}

/// Attaches a context to a file-system error.
pub trait IoContext<T> {
    fn io_context(self, context: impl FnOnce() -> String) -> Result<T, JobFailure>;
}

impl<T> IoContext<T> for std::io::Result<T> {
    fn io_context(self, context: impl FnOnce() -> String) -> Result<T, JobFailure> {
        self.map_err(|e| JobFailure::io(context(), e))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::NewtonStatus;

    #[test]
    fn report_joins_the_context_and_every_source() {
        let f = JobFailure::stage(
            Stage::Deploy,
            "job.toml: key `deploy`",
            DeployError::StepFailed {
                step: 3,
                steps: 30,
                status: NewtonStatus::IterationLimit,
                residual: 1.5e-2,
            },
        );
        assert_eq!(
            f.report(),
            "job.toml: key `deploy`: deployment failed at step 3 of 30: Newton ended with IterationLimit, free-gradient norm 1.500e-2"
        );
        assert_eq!(f.kind(), "stage_failed");
        assert_eq!(f.failed_stage(), Some(Stage::Deploy));
        let s = f.solver_failure().unwrap();
        assert_eq!(
            (s.step, s.steps, s.status.as_str()),
            (3, 30, "IterationLimit")
        );
        assert_eq!(s.residual, 1.5e-2);
    }

    #[test]
    fn a_bare_stage_error_is_not_repeated() {
        let f = JobFailure::stage_bare(Stage::Layout, StageError::Invalid("no layout".into()));
        assert_eq!(f.report(), "no layout");
        let io = JobFailure::io(
            "cannot write results/x/a.json",
            std::io::Error::other("disk full"),
        );
        assert_eq!(io.report(), "cannot write results/x/a.json: disk full");
        assert_eq!(io.kind(), "io");
        assert!(io.solver_failure().is_none());
        // A source that the error's own text already ends with is not repeated.
        let read = JobFailure::stage_bare(
            Stage::Layout,
            ImportError::Io {
                path: "bad.json.gz".into(),
                source: std::io::Error::other("unexpected end of file"),
            },
        );
        assert_eq!(
            read.report(),
            "bad.json.gz: cannot read: unexpected end of file"
        );
    }

    #[test]
    fn an_opening_failure_names_the_angle_reached() {
        let f = JobFailure::stage(
            Stage::Deploy,
            "job.toml: key `deploy`",
            DeployError::OpeningFailed {
                step: 4,
                steps: 10,
                angle: 0.35,
                target: 1.2,
                status: NewtonStatus::LineSearchFailed,
                residual: 2e-3,
                subdivision: 64,
            },
        );
        assert_eq!(
            f.report(),
            "job.toml: key `deploy`: deployment failed at step 4 of 10 at average angle 0.350000 rad (target 1.200000): Newton ended with LineSearchFailed, free-gradient norm 2.000e-3, after bisecting the step down to 1/64"
        );
        let s = f.solver_failure().unwrap();
        assert_eq!((s.step, s.angle_reached), (4, Some(0.35)));
    }

    #[test]
    fn panics_and_time_limits_are_failures_of_their_own_kind() {
        let p = JobFailure::Internal {
            job: "a.toml: job `a`".into(),
            message: "index out of bounds (at src/x.rs:3:5)".into(),
        };
        assert_eq!(p.kind(), "internal_error");
        assert_eq!(
            p.report(),
            "a.toml: job `a` hit an internal error (a bug; please report it with the job file): index out of bounds (at src/x.rs:3:5)"
        );
        let t = JobFailure::TimedOut {
            job: "a.toml: job `a`".into(),
            limit_s: 2.5,
            during: Some("optimise: it 4".into()),
        };
        assert_eq!(t.kind(), "timed_out");
        assert_eq!(
            t.report(),
            "a.toml: job `a` exceeded the wall-time limit of 2.5 s (--timeout) during optimise: it 4; no results written"
        );
    }
}
