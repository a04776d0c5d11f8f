//! One discrete elastic rod (frames, curvature, stretch/bend/twist energies with analytic
//! derivatives) and cross-sections / materials (2D FEM torsion).

// Test-only: the rod benchmark and the single-rod problem of the analytic validation cases.
#[cfg(test)]
mod bench;
pub mod der;
#[cfg(test)]
pub(crate) mod harness;
pub mod material;
pub mod section;
pub mod stress;
