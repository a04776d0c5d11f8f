//! Job-file errors that point at the offending place: file, line, column and key.

use std::fmt;
use std::path::{Path, PathBuf};

/// One user-facing problem with a job file. Displayed on one line as
/// `FILE:LINE:COL: key `KEY`: MESSAGE` (line/column/key where known).
#[derive(Debug, Clone, PartialEq)]
pub struct JobError {
    pub file: PathBuf,
    /// 1-based line and column of the offending key or value.
    pub location: Option<(usize, usize)>,
    /// Dotted key path, e.g. `material.young_modulus`.
    pub key: Option<String>,
    pub message: String,
}

impl JobError {
    pub fn new(file: &Path, message: impl Into<String>) -> Self {
        JobError {
            file: file.to_path_buf(),
            location: None,
            key: None,
            message: message.into(),
        }
    }

    pub fn at_key(file: &Path, key: impl Into<String>, message: impl Into<String>) -> Self {
        JobError {
            file: file.to_path_buf(),
            location: None,
            key: Some(key.into()),
            message: message.into(),
        }
    }
}

impl fmt::Display for JobError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if let Some((line, col)) = self.location {
            write!(f, ":{line}:{col}")?;
        }
        write!(f, ": ")?;
        if let Some(key) = &self.key {
            write!(f, "key `{key}`: ")?;
        }
        // Keep the report on one line whatever the underlying parser printed.
        let one_line = self
            .message
            .split('\n')
            .map(str::trim)
            .filter(|s| !s.is_empty())
            .collect::<Vec<_>>()
            .join("; ");
        write!(f, "{one_line}")
    }
}

impl std::error::Error for JobError {}

/// 1-based (line, column) of a byte offset in `text`; columns count characters.
pub fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let offset = offset.min(text.len());
    let before = &text[..floor_char_boundary(text, offset)];
    let line = before.matches('\n').count() + 1;
    let col = before
        .rsplit('\n')
        .next()
        .map(|s| s.chars().count())
        .unwrap_or(0)
        + 1;
    (line, col)
}

fn floor_char_boundary(text: &str, mut offset: usize) -> usize {
    while offset > 0 && !text.is_char_boundary(offset) {
        offset -= 1;
    }
    offset
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn line_and_column_are_one_based() {
        let text = "a = 1\nbb = 2\n";
        assert_eq!(line_col(text, 0), (1, 1));
        assert_eq!(line_col(text, 6), (2, 1));
        assert_eq!(line_col(text, 9), (2, 4));
    }

    #[test]
    fn display_is_one_line() {
        let mut e = JobError::at_key(Path::new("j.toml"), "material.young_modulus", "bad\nvalue");
        e.location = Some((3, 1));
        assert_eq!(
            e.to_string(),
            "j.toml:3:1: key `material.young_modulus`: bad; value"
        );
    }
}
