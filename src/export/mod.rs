//! Outputs: the typed JSON records a job writes (each with its format constant, documented in
//! docs/formats.md), metrics tables, meshes, laser-cut SVG, plots and the report. Every file is
//! written atomically.

use std::path::PathBuf;

pub mod atomic;
pub mod colour;
pub mod compare;
pub mod cshell;
pub mod cut_dxf;
pub mod cut_svg;
pub mod design_json;
pub mod glb;
pub mod mesh;
pub mod metrics;
pub mod paper_table;
pub mod planarised;
pub mod plot;
pub mod records;
pub mod report;
pub mod table;
pub mod viewer;
pub mod views;

/// Why an export failed.
#[derive(Debug, thiserror::Error)]
pub enum ExportError {
    #[error("cannot write {path}: {source}", path = path.display())]
    Write {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// The data handed to a writer is inconsistent (a bug in the caller, not in the inputs).
    #[error("{0}")]
    Invalid(String),
    #[error("plot: {0}")]
    Plot(String),
}

impl ExportError {
    /// Maps a serialisation error of the record destined for `path`.
    pub fn serialise(path: &std::path::Path) -> impl FnOnce(serde_json::Error) -> ExportError + '_ {
        move |e| ExportError::Invalid(format!("{}: {e}", path.display()))
    }

    /// Maps a file-system error of writing `path`.
    pub fn write(path: &std::path::Path) -> impl FnOnce(std::io::Error) -> ExportError + '_ {
        move |source| ExportError::Write {
            path: path.to_path_buf(),
            source,
        }
    }
}

/// Escapes text for XML and HTML (element content and double-quoted attributes).
pub fn escape_markup(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}
