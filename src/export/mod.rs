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

/// Escapes text for XML and HTML (element content and double-quoted attributes).
pub fn escape_markup(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}
