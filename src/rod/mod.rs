//! One discrete elastic rod (frames, curvature, stretch/bend/twist energies with analytic
//! derivatives) and cross-sections / materials (2D FEM torsion).

pub mod bench;
pub mod der;
pub mod harness;
pub mod material;
pub mod section;
pub mod stress;
