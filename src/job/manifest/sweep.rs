//! The `[sweep]` section: one job file that stands for many jobs. Each entry names a job key by
//! its dotted path and lists its values; the variants are the Cartesian product of the lists
//! (or, with `mode = "zip"`, the lists taken side by side). Every variant is an ordinary job:
//! its text is the file's with the swept values put in, and it is validated like any job, so a
//! wrong value is reported at the sweep entry that supplied it (docs/jobs.md, "Sweeps").

use std::path::Path;

use toml::{Table, Value};

use super::check::Ctx;
use super::{parse_job, Job};
use crate::job::error::{line_col, JobError};

/// One swept key and the value a variant gives it.
#[derive(Clone, Debug, PartialEq)]
pub struct SweptValue {
    /// Dotted key path, e.g. `deploy.target_angle`.
    pub key: String,
    pub value: Value,
}

/// The sweep a variant belongs to: the file's job name and the variant's values.
#[derive(Clone, Debug, PartialEq)]
pub struct SweepPoint {
    pub base: String,
    /// Position of the variant in the file's expansion (0-based).
    pub index: usize,
    pub values: Vec<SweptValue>,
}

/// The top-level keys of a job (the sections and the plain keys a sweep may set).
const JOB_KEYS: &[&str] = &[
    "description",
    "units",
    "seed",
    "material",
    "layout",
    "surface",
    "flatten",
    "deploy",
    "optimise",
    "stress",
    "cut",
    "output",
];

/// More variants than this is a typo in a list, not a plan.
const MAX_VARIANTS: usize = 100_000;

/// Parses a job file's text into its jobs: the job itself, or every variant of its `[sweep]`.
pub fn parse_jobs(file: &Path, text: &str) -> Result<Vec<Job>, JobError> {
    let ctx = Ctx { file, text };
    let table: Table = match text.parse() {
        Ok(t) => t,
        // Not TOML: the single-job parser reports it with its location.
        Err(_) => return parse_job(file, text).map(|job| vec![job]),
    };
    let Some(sweep) = table.get("sweep") else {
        return parse_job(file, text).map(|job| vec![job]);
    };
    let sweep = sweep.as_table().ok_or_else(|| {
        located(
            &ctx,
            ctx.err(
                "sweep",
                "expected a [sweep] table of `\"section.key\" = [values]`",
            ),
        )
    })?;
    let plan = SweepPlan::read(&ctx, sweep)?;
    let base_name = base_name(&ctx, &table)?;
    let mut base = table.clone();
    base.remove("sweep");

    let combos = plan.combinations();
    let mut names = std::collections::HashSet::with_capacity(combos.len());
    let mut jobs = Vec::with_capacity(combos.len());
    for (index, combo) in combos.iter().enumerate() {
        let mut doc = base.clone();
        let mut values = Vec::with_capacity(combo.len());
        let mut suffix = Vec::with_capacity(combo.len());
        for (entry, &i) in plan.entries.iter().zip(combo) {
            let value = entry.values[i].clone();
            set_path(&mut doc, &entry.path, value.clone())
                .map_err(|m| located(&ctx, ctx.err(&entry.sweep_key(), m)))?;
            suffix.push(format!("{}={}", entry.label, entry.value_labels[i]));
            values.push(SweptValue {
                key: entry.key.clone(),
                value,
            });
        }
        let name = format!("{base_name}/{}", suffix.join(","));
        if name.len() > 200 {
            return Err(located(
                &ctx,
                ctx.err(
                    "sweep",
                    format!("variant name `{name}` is longer than 200 characters; sweep fewer keys or shorter values"),
                ),
            ));
        }
        if !names.insert(name.clone()) {
            return Err(located(
                &ctx,
                ctx.err(
                    "sweep",
                    format!("two variants are both named `{name}`: a list repeats a value"),
                ),
            ));
        }
        // The name first: a TOML document lists its plain keys before its tables.
        let mut named = Table::new();
        named.insert("name".into(), Value::String(base_name.clone()));
        named.extend(doc.into_iter().filter(|(k, _)| k != "name"));
        let doc = named;
        // Nothing of how the file was named enters the text: the job hash is the same
        // whether a shard on a cluster or a local run read the file by another path.
        let variant_text = format!(
            "# Variant `{name}` of a sweep\n{}",
            toml::to_string(&doc).map_err(|e| ctx.err("sweep", e.to_string()))?
        );
        let mut job = parse_job(file, &variant_text)
            .map_err(|e| relocate(&ctx, &variant_text, &plan, combo, e))?;
        job.name = name.clone();
        job.text = variant_text;
        job.sweep = Some(SweepPoint {
            base: base_name.clone(),
            index,
            values,
        });
        jobs.push(job);
    }
    Ok(jobs)
}

/// Reads and parses a job file into its jobs (one, or the variants of its sweep).
pub fn load_jobs(file: &Path) -> Result<Vec<Job>, JobError> {
    let text = std::fs::read_to_string(file)
        .map_err(|e| JobError::new(file, format!("cannot read job file: {e}")))?;
    parse_jobs(file, &text)
}

fn base_name(ctx: &Ctx, table: &Table) -> Result<String, JobError> {
    match table.get("name") {
        Some(Value::String(s)) => Ok(s.clone()),
        // A name of the wrong type: the single-job parser says so with its location.
        Some(_) => Err(parse_job(ctx.file, ctx.text)
            .err()
            .unwrap_or_else(|| ctx.err("name", "expected a string"))),
        None => Ok(ctx
            .file
            .file_stem()
            .and_then(|s| s.to_str())
            .unwrap_or("job")
            .to_string()),
    }
}

/// A sweep entry: the path it sets and its values.
struct Entry {
    /// Dotted path as written (`deploy.target_angle`).
    key: String,
    path: Vec<String>,
    values: Vec<Value>,
    /// The name the variant names use for it: the last path segment, or the whole path when
    /// two entries share a last segment.
    label: String,
    /// How each value reads in the variant names.
    value_labels: Vec<String>,
}

impl Entry {
    fn sweep_key(&self) -> String {
        format!("sweep.{}", self.key)
    }
}

struct SweepPlan {
    zip: bool,
    entries: Vec<Entry>,
}

impl SweepPlan {
    fn read(ctx: &Ctx, sweep: &Table) -> Result<Self, JobError> {
        let err = |key: &str, m: String| located(ctx, ctx.err(key, m));
        let zip = match sweep.get("mode") {
            None => false,
            Some(Value::String(s)) if s == "product" => false,
            Some(Value::String(s)) if s == "zip" => true,
            Some(other) => {
                return Err(err(
                    "sweep.mode",
                    format!("expected \"product\" or \"zip\", found {other}"),
                ))
            }
        };
        let mut entries = Vec::new();
        collect_entries(ctx, sweep, &[], &mut entries)?;
        if entries.is_empty() {
            return Err(err(
                "sweep",
                "the sweep lists no keys; expected entries such as `\"deploy.target_angle\" = [1.2, 1.3]`".into(),
            ));
        }
        for e in &entries {
            if let Some((i, v)) = e
                .values
                .iter()
                .enumerate()
                .find(|(i, v)| e.values[..*i].contains(v))
            {
                return Err(err(
                    &e.sweep_key(),
                    format!(
                        "the list names {v} twice (value {}); each variant would run twice",
                        i + 1
                    ),
                ));
            }
            let first = e.path[0].as_str();
            if first == "name" {
                return Err(err(
                    &e.sweep_key(),
                    "the job name cannot be swept: the variants are named after it and their values".into(),
                ));
            }
            if !JOB_KEYS.contains(&first) {
                return Err(err(
                    &e.sweep_key(),
                    format!(
                        "`{first}` is not a job section or key; expected a path starting with one of {}",
                        JOB_KEYS.join(", ")
                    ),
                ));
            }
            if e.path.len() == 1 && !matches!(first, "description" | "units" | "seed") {
                return Err(err(
                    &e.sweep_key(),
                    format!(
                        "`{first}` is a section; name a key inside it, such as `{first}.<key>`"
                    ),
                ));
            }
        }
        // One path twice (`"a.b"` and a nested `a.b`), or a path inside another swept one:
        // one entry would silently overwrite the other's values.
        for (i, e) in entries.iter().enumerate() {
            if let Some(other) = entries[..i].iter().find(|o| {
                o.path == e.path || o.path.starts_with(&e.path) || e.path.starts_with(&o.path)
            }) {
                return Err(err(
                    &e.sweep_key(),
                    format!(
                        "overlaps the swept key `{}`: a key can be swept once, and not together with a key inside it",
                        other.key
                    ),
                ));
            }
        }
        if zip {
            let n = entries[0].values.len();
            if let Some(e) = entries.iter().find(|e| e.values.len() != n) {
                return Err(err(
                    &e.sweep_key(),
                    format!(
                        "mode = \"zip\" pairs the lists, which need one length: `{}` has {n} values, `{}` has {}",
                        entries[0].key,
                        e.key,
                        e.values.len()
                    ),
                ));
            }
        } else {
            let total = entries
                .iter()
                .try_fold(1usize, |acc, e| acc.checked_mul(e.values.len()));
            if total.is_none_or(|t| t > MAX_VARIANTS) {
                return Err(err(
                    "sweep",
                    format!("the product of the lists has more than {MAX_VARIANTS} variants"),
                ));
            }
        }
        let mut plan = SweepPlan { zip, entries };
        plan.assign_labels();
        Ok(plan)
    }

    fn assign_labels(&mut self) {
        let lasts: Vec<String> = self
            .entries
            .iter()
            .map(|e| e.path.last().cloned().unwrap_or_default())
            .collect();
        for (i, e) in self.entries.iter_mut().enumerate() {
            let shared = lasts.iter().filter(|l| **l == lasts[i]).count() > 1;
            e.label = if shared {
                e.key.clone()
            } else {
                lasts[i].clone()
            };
            e.value_labels = value_labels(&e.values);
        }
    }

    /// The value index of every entry, per variant: the product in odometer order (the last
    /// entry fastest), or the lists side by side.
    fn combinations(&self) -> Vec<Vec<usize>> {
        if self.zip {
            let n = self.entries[0].values.len();
            return (0..n).map(|i| vec![i; self.entries.len()]).collect();
        }
        let mut combos = vec![Vec::new()];
        for e in &self.entries {
            combos = combos
                .into_iter()
                .flat_map(|c| {
                    (0..e.values.len()).map(move |i| {
                        let mut c = c.clone();
                        c.push(i);
                        c
                    })
                })
                .collect();
        }
        combos
    }
}

/// Walks the sweep table: `"a.b" = [..]` and `a.b = [..]` (which TOML reads as nested tables)
/// both name the path `a.b`.
fn collect_entries(
    ctx: &Ctx,
    table: &Table,
    prefix: &[String],
    out: &mut Vec<Entry>,
) -> Result<(), JobError> {
    for (k, v) in table {
        if prefix.is_empty() && k == "mode" {
            continue;
        }
        let mut path = prefix.to_vec();
        path.extend(k.split('.').map(str::to_string));
        let key = path.join(".");
        let err = |m: String| located(ctx, ctx.err(&format!("sweep.{key}"), m));
        if path.iter().any(|s| s.is_empty() || s.contains('[')) {
            return Err(err(
                "expected a dotted path of section and key names, such as `deploy.target_angle`"
                    .into(),
            ));
        }
        match v {
            Value::Table(t) => collect_entries(ctx, t, &path, out)?,
            Value::Array(values) => {
                if values.is_empty() {
                    return Err(err("expected a non-empty list of values".into()));
                }
                out.push(Entry {
                    key,
                    path,
                    values: values.clone(),
                    label: String::new(),
                    value_labels: Vec::new(),
                });
            }
            other => {
                return Err(err(format!(
                    "expected a list of values, found {other}; write `{key} = [{other}]` for a single value"
                )))
            }
        }
    }
    Ok(())
}

/// The dotted paths a valid `[sweep]` table varies (its entries, quoted or nested).
pub(super) fn swept_paths(sweep: &Table) -> Vec<Vec<String>> {
    fn walk(table: &Table, prefix: &[String], out: &mut Vec<Vec<String>>) {
        for (k, v) in table {
            if prefix.is_empty() && k == "mode" {
                continue;
            }
            let mut path = prefix.to_vec();
            path.extend(k.split('.').map(str::to_string));
            match v {
                Value::Table(t) => walk(t, &path, out),
                _ => out.push(path),
            }
        }
    }
    let mut out = Vec::new();
    walk(sweep, &[], &mut out);
    out
}

/// Puts `value` at `path`, creating the tables on the way (a section the file does not have).
fn set_path(doc: &mut Table, path: &[String], value: Value) -> Result<(), String> {
    let (last, parents) = path.split_last().expect("a sweep path has a segment");
    let mut table = doc;
    for (depth, seg) in parents.iter().enumerate() {
        let entry = table
            .entry(seg.clone())
            .or_insert_with(|| Value::Table(Table::new()));
        table = entry.as_table_mut().ok_or_else(|| {
            format!(
                "`{}` is a value, not a table, in the job; the path cannot go inside it",
                path[..=depth].join(".")
            )
        })?;
    }
    table.insert(last.clone(), value);
    Ok(())
}

/// The readable form of every value of a list, as variant names show it. Values that read
/// alike (two tables with one shape) get a short digest of their content: unlike a position,
/// it stays when the list grows, so the other variants keep their names and results.
fn value_labels(values: &[Value]) -> Vec<String> {
    let texts: Vec<String> = values.iter().map(value_label).collect();
    texts
        .iter()
        .zip(values)
        .map(|(t, v)| {
            if texts.iter().filter(|u| *u == t).count() > 1 {
                format!("{t}-{}", digest(v))
            } else {
                t.clone()
            }
        })
        .collect()
}

/// How a value reads in a variant name: numbers in their shortest form (`6e4`, `1.2`),
/// strings as they are, a table by its string fields (`rectangle`), a list by its items.
fn value_label(v: &Value) -> String {
    let text = match v {
        Value::Integer(i) => i.to_string(),
        Value::Float(x) => short_float(*x),
        Value::String(s) => s.clone(),
        Value::Boolean(b) => b.to_string(),
        Value::Datetime(d) => d.to_string(),
        Value::Array(items) => items.iter().map(value_label).collect::<Vec<_>>().join(","),
        Value::Table(t) => {
            let strings: Vec<String> = t
                .values()
                .filter_map(|v| v.as_str().map(str::to_string))
                .collect();
            if strings.is_empty() {
                "table".into()
            } else {
                strings.join("-")
            }
        }
    };
    // A folder name: no separators, no spaces, no leading dot.
    let mut safe: String = text
        .chars()
        .map(|c| {
            if c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.' | '+' | ',') {
                c
            } else {
                '_'
            }
        })
        .collect();
    if safe.starts_with('.') {
        safe.insert(0, '_');
    }
    if safe.is_empty() {
        safe.push('_');
    }
    safe
}

/// Six hex digits of the SHA-256 of a value's TOML text.
fn digest(v: &Value) -> String {
    use sha2::{Digest, Sha256};
    let hash = Sha256::digest(v.to_string().as_bytes());
    hash.iter().take(3).map(|b| format!("{b:02x}")).collect()
}

fn short_float(x: f64) -> String {
    let plain = format!("{x}");
    let sci = format!("{x:e}");
    if sci.len() < plain.len() {
        sci
    } else {
        plain
    }
}

/// Finds the error's location in the job file when it has a key but no place yet.
fn located(ctx: &Ctx, mut e: JobError) -> JobError {
    if e.location.is_none() {
        if let Some(key) = &e.key {
            e.location = locate_sweep_aware(ctx, key);
        }
    }
    e
}

/// `sweep.deploy.target_angle` is the quoted key `"deploy.target_angle"` (or the nested
/// `deploy.target_angle`) inside `[sweep]`; every other key is an ordinary dotted path.
fn locate_sweep_aware(ctx: &Ctx, key: &str) -> Option<(usize, usize)> {
    let Some(inner) = key.strip_prefix("sweep.") else {
        return ctx.locate(key);
    };
    // The quoted form: find the line inside [sweep] that starts with the quoted path.
    let quoted = format!("\"{inner}\"");
    let mut in_sweep = false;
    let mut offset = 0;
    for line in ctx.text.split_inclusive('\n') {
        let trimmed = line.trim_start();
        if is_table_header(trimmed) {
            in_sweep = trimmed.starts_with("[sweep]");
        } else if in_sweep && (trimmed.starts_with(&quoted) || trimmed.starts_with(inner)) {
            let rest = trimmed
                .strip_prefix(&quoted)
                .or_else(|| trimmed.strip_prefix(inner))
                .unwrap_or("");
            if rest.trim_start().starts_with('=') {
                return Some(line_col(ctx.text, offset + line.len() - trimmed.len()));
            }
        }
        offset += line.len();
    }
    ctx.locate(key).or_else(|| ctx.locate("sweep"))
}

/// Whether a line opens a table (`[name]`), not a line of a multi-line list (`[1.0, 2.0],`).
fn is_table_header(line: &str) -> bool {
    let body = line.split('#').next().unwrap_or("").trim_end();
    body.strip_prefix('[')
        .and_then(|b| b.strip_suffix(']'))
        .is_some_and(|name| {
            !name.is_empty()
                && name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || "_-. \"'".contains(c))
        })
}

/// A variant's error, moved from the generated text to the job file: at the sweep entry when
/// the offending key is a swept one (naming the value), else at the key in the file.
fn relocate(
    ctx: &Ctx,
    variant_text: &str,
    plan: &SweepPlan,
    combo: &[usize],
    mut e: JobError,
) -> JobError {
    let variant = Ctx {
        file: ctx.file,
        text: variant_text,
    };
    let key = e.key.clone().or_else(|| {
        e.location
            .and_then(|(line, col)| offset_of(variant_text, line, col))
            .and_then(|o| variant.key_at(o))
    });
    e.location = None;
    let swept = key.as_deref().and_then(|k| {
        plan.entries.iter().zip(combo).find(|(entry, _)| {
            k == entry.key
                || k.starts_with(&format!("{}.", entry.key))
                || k.starts_with(&format!("{}[", entry.key))
        })
    });
    match swept {
        Some((entry, &i)) => {
            e.message = format!(
                "value {} of {} ({}): {}",
                i + 1,
                entry.values.len(),
                entry.values[i],
                e.message
            );
            e.key = Some(entry.sweep_key());
        }
        None => e.key = key,
    }
    located(ctx, e)
}

/// Byte offset of a 1-based line and character column.
fn offset_of(text: &str, line: usize, col: usize) -> Option<usize> {
    let start: usize = text
        .split_inclusive('\n')
        .take(line.checked_sub(1)?)
        .map(str::len)
        .sum();
    let rest = text.get(start..)?;
    Some(
        start
            + rest
                .char_indices()
                .nth(col.saturating_sub(1))
                .map_or(rest.len(), |(o, _)| o),
    )
}

#[cfg(test)]
#[path = "sweep_tests.rs"]
mod tests;
