//! Readers for the reference data formats (authors' linkage JSON, C-shell design JSON,
//! B-spline control nets, meshes), plain or gzip-compressed. This is an edge module: paths and
//! file formats live here, the cores never see them.

pub mod cshell;
pub mod linkage;
pub mod mesh_file;
pub mod surface;

use std::io::Read;
use std::path::{Path, PathBuf};

use thiserror::Error;

#[derive(Debug, Error)]
pub enum ImportError {
    #[error("{path}: cannot read: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}: not valid JSON of the expected shape: {source}")]
    Json {
        path: PathBuf,
        #[source]
        source: serde_json::Error,
    },
    #[error("{path}: {message}")]
    Content { path: PathBuf, message: String },
}

impl ImportError {
    pub fn content(path: &Path, message: impl Into<String>) -> Self {
        ImportError::Content {
            path: path.to_path_buf(),
            message: message.into(),
        }
    }
}

/// Reads a file's bytes, transparently gunzipping it when it starts with the gzip magic number
/// (so `.json` and `.json.gz` are both accepted whatever their name says).
pub fn read_maybe_gz(path: &Path) -> Result<Vec<u8>, ImportError> {
    let io_err = |source| ImportError::Io {
        path: path.to_path_buf(),
        source,
    };
    let raw = std::fs::read(path).map_err(io_err)?;
    if raw.len() >= 2 && raw[0] == 0x1f && raw[1] == 0x8b {
        let mut out = Vec::with_capacity(raw.len() * 4);
        flate2::read::MultiGzDecoder::new(&raw[..])
            .read_to_end(&mut out)
            .map_err(io_err)?;
        Ok(out)
    } else {
        Ok(raw)
    }
}

/// Reads and deserialises a (possibly gzipped) JSON file.
pub fn read_json<T: serde::de::DeserializeOwned>(path: &Path) -> Result<T, ImportError> {
    let bytes = read_maybe_gz(path)?;
    serde_json::from_slice(&bytes).map_err(|source| ImportError::Json {
        path: path.to_path_buf(),
        source,
    })
}
