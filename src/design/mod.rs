//! Design variables `q` → rest quantities `p(q)` with the exact Jacobian; later objectives,
//! constraints and adjoint gradients.

pub mod regularise;
pub mod spline_map;
