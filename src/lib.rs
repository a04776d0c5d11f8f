//! cshell-batch: computational design of C-shells (Becker et al., ACM TOG 42(6), 2023).
//!
//! Layers, lowest first (a lower layer never imports a higher one):
//! `geom` → `rod` → `linkage` → `solve` → `design` → `stages` → `job` / `export` / `import`.
//! The geometry and physics cores do no I/O; only `job`, `export` and `import` touch files.

pub mod design;
pub mod export;
pub mod geom;
pub mod import;
pub mod job;
pub mod linkage;
pub mod rod;
pub mod solve;
pub mod stages;
