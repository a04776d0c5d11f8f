//! Shared helpers of the section validators: the parse context, which turns a dotted key into
//! its line and column, and the value checks (finite, positive, counts, required, forbidden).

use std::path::{Path, PathBuf};

use crate::job::error::{line_col, JobError};

pub(super) struct Ctx<'a> {
    pub(super) file: &'a Path,
    pub(super) text: &'a str,
}

impl Ctx<'_> {
    pub(super) fn err(&self, key: &str, message: impl Into<String>) -> JobError {
        JobError::at_key(self.file, key, message)
    }

    /// Finds the line/column of a dotted key path in the document (the key itself, or the
    /// closest existing parent table when the key is missing).
    pub(super) fn locate(&self, key: &str) -> Option<(usize, usize)> {
        use toml::de::{DeTable, DeValue};
        let doc = DeTable::parse(self.text).ok()?;
        let mut table: &DeTable = doc.get_ref();
        let mut best: Option<usize> = None;
        let segments: Vec<&str> = key.split('.').collect();
        for (i, seg) in segments.iter().enumerate() {
            let (name, index) = split_index(seg);
            // A missing key is located at its closest existing parent (the section's line).
            let Some((k, v)) = table.iter().find(|(k, _)| k.get_ref().as_ref() == name) else {
                break;
            };
            best = Some(k.span().start);
            let mut value = v;
            if let Some(idx) = index {
                if let DeValue::Array(items) = value.get_ref() {
                    if let Some(item) = items.get(idx) {
                        best = Some(item.span().start);
                        value = item;
                    }
                }
            }
            if i + 1 < segments.len() {
                match value.get_ref() {
                    DeValue::Table(t) => table = t,
                    _ => break,
                }
            }
        }
        best.map(|o| line_col(self.text, o))
    }

    /// The dotted path of the innermost key whose value contains byte `offset`.
    pub(super) fn key_at(&self, offset: usize) -> Option<String> {
        use toml::de::{DeTable, DeValue};
        fn walk(table: &DeTable, offset: usize, prefix: &str) -> Option<String> {
            for (k, v) in table.iter() {
                let key = if prefix.is_empty() {
                    k.get_ref().to_string()
                } else {
                    format!("{prefix}.{}", k.get_ref())
                };
                // A table's span need not cover its body (a `[header]` table), so descend
                // into every table and match leaves by the span from key to value end.
                if let DeValue::Table(t) = v.get_ref() {
                    if let Some(deeper) = walk(t, offset, &key) {
                        return Some(deeper);
                    }
                }
                let start = k.span().start.min(v.span().start);
                let end = k.span().end.max(v.span().end);
                if start <= offset && offset < end {
                    return Some(key);
                }
            }
            None
        }
        let doc = DeTable::parse(self.text).ok()?;
        walk(doc.get_ref(), offset, "")
    }

    /// Resolves a path named in the job: relative to the job file's folder when it exists
    /// there, else relative to the working directory (so `tests/data/...` works from the
    /// repository root as well as from beside the job).
    pub(super) fn resolve_path(&self, key: &str, value: &str) -> Result<PathBuf, JobError> {
        if value.trim().is_empty() {
            return Err(self.err(key, "expected a file path, found an empty string"));
        }
        let p = Path::new(value);
        if p.is_absolute() {
            return if p.is_file() {
                Ok(p.to_path_buf())
            } else {
                Err(self.err(key, format!("file `{value}` does not exist")))
            };
        }
        let beside = self
            .file
            .parent()
            .map(|d| d.join(p))
            .unwrap_or_else(|| p.to_path_buf());
        if beside.is_file() {
            return Ok(beside);
        }
        if p.is_file() {
            return Ok(p.to_path_buf());
        }
        Err(self.err(
            key,
            format!(
                "file `{value}` does not exist (looked in `{}` and in the working directory)",
                beside.parent().unwrap_or(Path::new(".")).display()
            ),
        ))
    }
}

fn split_index(seg: &str) -> (&str, Option<usize>) {
    if let Some(open) = seg.find('[') {
        let idx = seg[open + 1..].trim_end_matches(']').parse().ok();
        (&seg[..open], idx)
    } else {
        (seg, None)
    }
}

// ---------------------------------------------------------------------------------------------
// Validation helpers
// ---------------------------------------------------------------------------------------------

pub(super) fn finite(ctx: &Ctx, key: &str, v: f64) -> Result<f64, JobError> {
    if v.is_finite() {
        Ok(v)
    } else {
        Err(ctx.err(key, format!("expected a finite number, found {v}")))
    }
}

pub(super) fn positive(ctx: &Ctx, key: &str, v: f64) -> Result<f64, JobError> {
    let v = finite(ctx, key, v)?;
    if v > 0.0 {
        Ok(v)
    } else {
        Err(ctx.err(key, format!("expected a positive number, found {v}")))
    }
}

pub(super) fn count(ctx: &Ctx, key: &str, v: i64, min: i64, max: i64) -> Result<usize, JobError> {
    if v < min || v > max {
        Err(ctx.err(
            key,
            format!("expected an integer from {min} to {max}, found {v}"),
        ))
    } else {
        Ok(v as usize)
    }
}

pub(super) fn required<T>(ctx: &Ctx, key: &str, v: Option<T>, what: &str) -> Result<T, JobError> {
    v.ok_or_else(|| ctx.err(key, format!("missing; expected {what}")))
}

/// Rejects keys that belong to another variant (e.g. `rows` with `source = "curves"`).
pub(super) fn forbid(ctx: &Ctx, key: &str, present: bool, context: &str) -> Result<(), JobError> {
    if present {
        Err(ctx.err(key, format!("not used {context}; remove it")))
    } else {
        Ok(())
    }
}

pub(super) const MAX_COUNT: i64 = 1_000_000;

#[cfg(test)]
mod tests {
    use std::path::Path;

    use super::Ctx;

    /// A key that is there is located at itself; a missing one at its closest existing parent
    /// (the section's header), and a missing section at nothing.
    #[test]
    fn a_missing_key_is_located_at_its_section() {
        let text = "name = \"x\"\n[deploy]\nsteps = 30\n";
        let ctx = Ctx {
            file: Path::new("x.toml"),
            text,
        };
        assert_eq!(ctx.locate("deploy.steps"), Some((3, 1)));
        assert_eq!(ctx.locate("deploy.target_angle"), Some((2, 2)));
        assert_eq!(ctx.locate("optimise.w_T"), None);
    }
}
