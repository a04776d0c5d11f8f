//! Design variables `q` → rest quantities `p(q)` with the exact Jacobian; symmetry reducers
//! `q = S·r + b`; the regularisers and the flat-angle constraint of the design objective; later
//! the objective and its adjoint gradient.

pub mod optimise;
pub mod reduce;
pub mod regularise;
pub mod spline_map;
