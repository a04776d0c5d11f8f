//! Planarisation (docs/design/MATH.md §9): the flat layout and the surface parameters of a
//! C-shell whose deployment approximates a target surface. The topology of a grid-like network,
//! the geometric terms, the flat constraints (this layer is free of I/O; the flatten stage
//! composes them).

pub mod constraints;
pub mod init;
pub mod terms;
pub mod topology;

#[cfg(test)]
mod tests;
