//! Planarisation (docs/design/MATH.md §9): the flat layout and the surface parameters of a
//! C-shell whose deployment approximates a target surface. The topology of a grid-like network,
//! the geometric terms, the equilibrium residual `E_eq`, the flat constraints, the start, the
//! problem for the outer optimiser and one run of it (this layer is free of I/O; the flatten
//! stage composes it).

pub mod constraints;
pub mod equilibrium;
pub mod init;
pub mod problem;
pub mod run;
pub mod terms;
pub mod topology;

#[cfg(test)]
mod tests;
