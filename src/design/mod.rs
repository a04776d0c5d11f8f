//! Design variables `q` → rest quantities `p(q)` with the exact Jacobian; the fit of a spline
//! design to a stored linkage; symmetry reducers `q = S·r + b`; the regularisers and the
//! flat-angle constraint of the design objective; later the objective and its adjoint gradient.

pub mod fit;
pub mod reduce;
pub mod regularise;
pub mod spline_map;
