//! cshell-batch: computational design of C-shells (Becker et al., ACM TOG 42(6), 2023).
//!
//! Layers, lowest first; a module may use itself and the modules of lower layers, never a
//! higher one. The order is written once, as the table `LAYERS` in `tests/layers.rs`, which
//! parses `src/` and fails on every violation (CI runs it first); the list below is a reading
//! aid, the table is authoritative:
//!
//! 1. `geom`, `solve` — geometry, and numerical engines that know nothing of rods; they may not
//!    use each other (geom stays solver-free);
//! 2. `rod` — one discrete elastic rod, cross-sections, materials, stresses;
//! 3. `linkage` — rods joined at rotational joints, the flat design they are built from;
//! 4. `design` — design variables and the map q → p(q);
//! 5. `import` — readers of the authors' files and of our inputs, into typed data;
//! 6. `stages` — layout, deploy, stress, deviation, cut: typed inputs and results, no I/O;
//! 7. `export` — the typed records and files a job writes;
//! 8. `job` — manifests, the pipeline of one job, the batch runner and its outcomes;
//!
//! and the CLI (`main.rs`) on top. Test code (`#[cfg(test)]` items and modules, and `testing`)
//! has one exception: it may also use `import`, to read its fixtures from `tests/data/`. The
//! geometry and physics cores do no I/O. The specification the code cites is in `docs/design/`
//! (MATH.md, VALIDATION.md, ARCHITECTURE.md).

pub mod design;
pub mod export;
pub mod geom;
pub mod import;
pub mod job;
pub mod linkage;
pub mod rod;
pub mod solve;
pub mod stages;
#[cfg(test)]
mod testing;
