//! Pipeline stages. Each takes typed inputs and returns typed results; none does file I/O or
//! prints. Progress is reported through `tracing` and the caller's callback.

pub mod cut;
pub mod deploy;
pub mod deviation;
pub mod flatten;
pub mod layout;
pub mod optimise;
pub mod options;
pub mod stress;
