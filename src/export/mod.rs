//! Outputs: the project's JSON design format, metrics tables, (later) meshes, SVG and plots.
//! Every file is written atomically.

pub mod atomic;
pub mod cut_svg;
pub mod design_json;
pub mod mesh;
pub mod metrics;
pub mod plot;
pub mod report;
pub mod table;
