//! Pure geometry: curve networks, natural cubic splines, B-spline surfaces, triangle meshes,
//! planar layout generators. No physics, no I/O.

pub mod align;
pub mod bspline;
pub mod intersect;
pub mod layout;
pub mod mesh;
pub mod nesting;
pub mod network;
pub mod outline;
pub mod scalar;
pub mod spline;
pub mod surface_examples;
pub mod sweep;
