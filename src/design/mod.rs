//! Design variables `q` → rest quantities `p(q)` with the exact Jacobian; the fit of a spline
//! design to a stored linkage; symmetry reducers `q = S·r + b`; the regularisers and the
//! flat-angle constraint; the design objective with its adjoint gradients (`optimise`).

pub mod fit;
pub mod optimise;
pub mod planarise;
pub mod reduce;
pub mod regularise;
pub mod spline_map;
