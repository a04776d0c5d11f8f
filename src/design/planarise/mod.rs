//! Planarisation of a target surface into a flat C-shell layout (docs/design/MATH.md §9).

pub mod equilibrium;
