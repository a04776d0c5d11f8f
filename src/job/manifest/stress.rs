//! The `[stress]` section: which linkage states the stress stage evaluates.

use serde::Deserialize;

use super::check::Ctx;
use crate::job::error::JobError;

#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RawStress {
    pub states: Option<Vec<String>>,
}

/// A linkage state the stress stage evaluates.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StressState {
    /// The flat linkage as built from the layout (stress-free for a spline design).
    Flat,
    /// The deployed equilibrium (needs `[deploy]`).
    Deployed,
}

impl StressState {
    /// Name used in the job file and in `stress.json`.
    pub fn name(self) -> &'static str {
        match self {
            StressState::Flat => "flat",
            StressState::Deployed => "deployed",
        }
    }
}

/// The `[stress]` section (docs/design/MATH.md §10).
#[derive(Clone, Debug, PartialEq)]
pub struct StressSpec {
    /// States to evaluate, without repetition, in the order given.
    pub states: Vec<StressState>,
}

pub(super) fn validate_stress(
    ctx: &Ctx,
    raw: &RawStress,
    has_deploy: bool,
) -> Result<StressSpec, JobError> {
    let states = match &raw.states {
        None if has_deploy => vec![StressState::Flat, StressState::Deployed],
        None => vec![StressState::Flat],
        Some(list) => {
            let mut states = Vec::new();
            for name in list {
                let state = match name.as_str() {
                    "flat" => StressState::Flat,
                    "deployed" => StressState::Deployed,
                    other => {
                        return Err(ctx.err(
                            "stress.states",
                            format!("expected \"flat\" or \"deployed\", found \"{other}\""),
                        ))
                    }
                };
                if state == StressState::Deployed && !has_deploy {
                    return Err(ctx.err("stress.states", "\"deployed\" needs a [deploy] section"));
                }
                if !states.contains(&state) {
                    states.push(state);
                }
            }
            if states.is_empty() {
                return Err(ctx.err("stress.states", "must name at least one state"));
            }
            states
        }
    };
    Ok(StressSpec { states })
}
