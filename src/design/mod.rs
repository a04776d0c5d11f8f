//! Design variables `q` → rest quantities `p(q)` with the exact Jacobian; symmetry reducers
//! `q = S·r + b`; later objectives, constraints and adjoint gradients.

pub mod reduce;
pub mod spline_map;
