//! The job edge: TOML manifests in, the batch runner, logging. Paths, formats and user-facing
//! messages live here and in `export`/`import`, never in the cores.

pub mod error;
pub mod guard;
pub mod log;
pub mod manifest;
pub mod outcome;
pub mod pipeline;
pub mod runner;
pub mod slurm;
