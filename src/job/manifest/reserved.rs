//! The reserved `[flatten]` section: its keys are parsed (and documented in docs/jobs.md), but
//! this version cannot run the stage yet.

use serde::Deserialize;

use super::check::Ctx;
use super::RawJob;
use crate::job::error::JobError;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawFlatten {
    pub topology: Option<String>,
    pub rows: Option<i64>,
    pub columns: Option<i64>,
    pub w_len: Option<f64>,
    pub w_alpha: Option<f64>,
    pub w_mean: Option<f64>,
    pub w_eq: Option<f64>,
    pub w_bnd: Option<f64>,
    pub w_flat: Option<f64>,
    pub factor_area: Option<f64>,
    pub max_iterations: Option<i64>,
}

/// Stages that this version cannot run yet are refused loudly rather than skipped.
pub(super) fn refuse_reserved(ctx: &Ctx, raw: &RawJob) -> Result<(), JobError> {
    for (present, stage) in [(raw.flatten.is_some(), "flatten")] {
        if present {
            return Err(ctx.err(
                stage,
                format!(
                    "the [{stage}] stage is not available in cshell-batch {} yet; remove the section to run the other stages",
                    env!("CARGO_PKG_VERSION")
                ),
            ));
        }
    }
    Ok(())
}
