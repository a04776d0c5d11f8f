//! Key overrides from the command line (`--set section.key=value`): one setting changed in every
//! job of a batch without editing the files, e.g. a lower iteration cap for a quick reproduction.
//! An override applies to each job whose file has the key's section; the job is then validated
//! as if the file had said so, and its text (hashed and written as job.toml) records the change.

use std::path::Path;
use std::str::FromStr;

use toml::{Table, Value};

use super::sweep::{parse_jobs, swept_paths};
use super::Job;
use crate::job::error::JobError;

/// One `--set KEY=VALUE`: a dotted key inside a job section and its TOML value.
#[derive(Clone, Debug, PartialEq)]
pub struct KeyOverride {
    /// Dotted path as written, e.g. `optimise.max_iterations`.
    pub key: String,
    path: Vec<String>,
    pub value: Value,
    /// The value as typed, for [`KeyOverride::to_arg`].
    raw: String,
}

impl KeyOverride {
    /// The section the key lives in (`optimise` for `optimise.max_iterations`).
    pub fn section(&self) -> &str {
        &self.path[0]
    }

    /// The override as the command line takes it back (`key=value`, the value as typed).
    pub fn to_arg(&self) -> String {
        format!("{}={}", self.key, self.raw)
    }
}

impl FromStr for KeyOverride {
    type Err = String;

    /// `section.key=value`: the value is read as TOML (`25`, `1e-3`, `true`, `"attract"`,
    /// `[8, 8]`, `{ shape = "ellipse", … }`); a bare word that is not TOML is taken as a string.
    fn from_str(arg: &str) -> Result<Self, Self::Err> {
        let (key, raw) = arg.split_once('=').ok_or_else(|| {
            format!("`{arg}`: expected KEY=VALUE, e.g. optimise.max_iterations=25")
        })?;
        let raw = raw.trim();
        let path: Vec<String> = key.split('.').map(|s| s.trim().to_string()).collect();
        // Stored as the path reads, whatever spaces were typed around the dots.
        let key = path.join(".");
        if path.len() < 2 || path.iter().any(|s| s.is_empty()) {
            return Err(format!(
                "`{key}`: expected a dotted key inside a job section, e.g. optimise.max_iterations"
            ));
        }
        if !is_section(&path[0]) {
            return Err(format!(
                "`{key}`: `{}` is not a job section (expected one of {})",
                path[0],
                SECTIONS.join(", ")
            ));
        }
        if raw.is_empty() {
            return Err(format!("`{arg}`: the value is empty"));
        }
        let value = match format!("v = {raw}").parse::<Table>() {
            Ok(mut t) => t
                .remove("v")
                .expect("the table has the key it was parsed with"),
            Err(_)
                if raw
                    .chars()
                    .all(|c| c.is_alphanumeric() || "-_.:/".contains(c)) =>
            {
                Value::String(raw.to_string())
            }
            Err(e) => {
                return Err(format!(
                    "`{arg}`: the value is not TOML ({})",
                    e.message().trim()
                ))
            }
        };
        Ok(KeyOverride {
            key,
            path,
            value,
            raw: raw.to_string(),
        })
    }
}

/// The sections an override may go into (the plain top-level keys are not overridable).
const SECTIONS: &[&str] = &[
    "material", "layout", "surface", "flatten", "deploy", "optimise", "stress", "cut", "output",
];

fn is_section(name: &str) -> bool {
    SECTIONS.contains(&name)
}

/// The jobs of a file's text with the overrides put in, and which of the overrides apply to
/// the file (those whose section it has, also when the jobs are invalid; all of them when the
/// text is not TOML). The file is validated as written first, so its own errors keep their lines; an
/// error the overrides cause names them.
pub fn parse_jobs_with(
    file: &Path,
    text: &str,
    overrides: &[KeyOverride],
) -> (Result<Vec<Job>, JobError>, Vec<bool>) {
    let doc: Option<Table> = text.parse().ok();
    // A text that is not TOML cannot say which sections it has: count every override as taken,
    // so that the file's own error is what the user sees, not "no job has the section".
    let applied: Vec<bool> = overrides
        .iter()
        .map(|o| {
            doc.as_ref()
                .is_none_or(|d| matches!(d.get(o.section()), Some(Value::Table(_))))
        })
        .collect();
    let jobs = match parse_jobs(file, text) {
        Ok(jobs) => jobs,
        Err(e) => return (Err(e), applied),
    };
    match (doc, applied.iter().any(|&a| a)) {
        (Some(doc), true) => {
            let result = apply(file, doc, overrides, &applied);
            (result, applied)
        }
        _ => (Ok(jobs), applied),
    }
}

/// The jobs of `doc` (a valid job file's table) with the applying overrides put in.
fn apply(
    file: &Path,
    mut doc: Table,
    overrides: &[KeyOverride],
    applied: &[bool],
) -> Result<Vec<Job>, JobError> {
    let applying: Vec<&KeyOverride> = overrides
        .iter()
        .zip(applied)
        .filter(|(_, &a)| a)
        .map(|(o, _)| o)
        .collect();
    if let Some(Value::Table(sweep)) = doc.get("sweep") {
        let swept = swept_paths(sweep);
        let overlap = |a: &[String], b: &[String]| a.iter().zip(b).all(|(x, y)| x == y);
        for o in &applying {
            if let Some(path) = swept.iter().find(|p| overlap(p, &o.path)) {
                return Err(JobError::at_key(
                    file,
                    format!("sweep.{}", path.join(".")),
                    format!(
                        "`--set {}` overrides what the sweep varies; sweep it or set it, not both",
                        o.key
                    ),
                ));
            }
        }
    }
    for o in &applying {
        let Some(Value::Table(section)) = doc.get_mut(o.section()) else {
            unreachable!("an applying override's section is a table of the file");
        };
        let mut table = section;
        for seg in &o.path[1..o.path.len() - 1] {
            let entry = table
                .entry(seg.clone())
                .or_insert_with(|| Value::Table(Table::new()));
            table = entry.as_table_mut().ok_or_else(|| {
                JobError::at_key(
                    file,
                    o.key.clone(),
                    format!(
                        "`--set {}`: `{seg}` is a value in the job, not a table",
                        o.key
                    ),
                )
            })?;
        }
        table.insert(o.path[o.path.len() - 1].clone(), o.value.clone());
    }
    let sets: Vec<String> = applying
        .iter()
        .map(|o| format!("--set {}", o.to_arg()))
        .collect();
    let header = format!(
        "# {} with {}\n",
        file.file_name()
            .map(|n| n.to_string_lossy())
            .unwrap_or_default(),
        sets.join(" ")
    );
    let changed = format!(
        "{header}{}",
        toml::to_string(&doc).map_err(|e| JobError::new(file, e.to_string()))?
    );
    let mut jobs = parse_jobs(file, &changed).map_err(|mut e| {
        // The location points into the rewritten text, not the file.
        e.location = None;
        e.message = format!("with {}: {}", sets.join(" "), e.message);
        e
    })?;
    // A sweep variant's text is rebuilt from the table: head it with the overrides too.
    for job in &mut jobs {
        if job.sweep.is_some() {
            job.text = format!("{header}{}", job.text);
        }
    }
    Ok(jobs)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A complete small job with an inline curve network (no files needed).
    const JOB: &str = r#"name = "j"
[material]
young_modulus = 2100.0
poisson_ratio = 0.35
cross_section = { shape = "rectangle", width = 1.0, thickness = 0.2 }
[layout]
source = "curves"
joints = [[0.0, 0.0], [10.0, 0.0], [3.0, 8.0], [13.0, 8.0]]
curves = [[0, 1], [2, 3], [0, 2], [1, 3]]
families = ["A", "A", "B", "B"]
interior_control_points = 1
[deploy]
target_angle = 1.2
steps = 30
"#;

    #[test]
    fn parses_values_as_toml_and_bare_words_as_strings() {
        let o: KeyOverride = "optimise.max_iterations=25".parse().unwrap();
        assert_eq!(o.value, Value::Integer(25));
        assert_eq!(o.section(), "optimise");
        let o: KeyOverride = "deploy.rigid=attract".parse().unwrap();
        assert_eq!(o.value, Value::String("attract".into()));
        let o: KeyOverride = "flatten.grid=[8, 8]".parse().unwrap();
        assert_eq!(o.to_arg(), "flatten.grid=[8, 8]");
        for bad in [
            "max_iterations=3",
            "optimise.max_iterations",
            "sweep.x=1",
            "name.x=1",
            "deploy.steps=",
            "deploy.x=[1,",
            "deploy..steps=3",
        ] {
            assert!(bad.parse::<KeyOverride>().is_err(), "{bad}");
        }
    }

    #[test]
    fn applies_only_to_jobs_with_the_section_and_records_itself_in_the_text() {
        let file = Path::new("/nowhere/j.toml");
        let steps: KeyOverride = "deploy.steps=12".parse().unwrap();
        let iterations: KeyOverride = "optimise.max_iterations=5".parse().unwrap();
        let (jobs, applied) = parse_jobs_with(file, JOB, &[steps.clone(), iterations.clone()]);
        let jobs = jobs.unwrap();
        assert_eq!(applied, vec![true, false]);
        assert_eq!(jobs.len(), 1);
        assert_eq!(jobs[0].deploy.as_ref().unwrap().steps, 12);
        assert!(jobs[0].optimise.is_none());
        assert!(jobs[0]
            .text
            .starts_with("# j.toml with --set deploy.steps=12\n"));
        assert_eq!(jobs[0].name, "j");
        // Without an applying override the text is the file's.
        let (jobs, applied) = parse_jobs_with(file, JOB, &[iterations]);
        let jobs = jobs.unwrap();
        assert_eq!(applied, vec![false]);
        assert_eq!(jobs[0].text, JOB);
    }

    #[test]
    fn a_wrong_value_names_the_override_and_a_swept_key_is_refused() {
        let file = Path::new("/nowhere/j.toml");
        let bad: KeyOverride = "deploy.steps=\"many\"".parse().unwrap();
        let (jobs, applied) = parse_jobs_with(file, JOB, &[bad]);
        let e = jobs.unwrap_err();
        assert!(
            e.to_string().contains("with --set deploy.steps=\"many\""),
            "{e}"
        );
        assert_eq!(e.key.as_deref(), Some("deploy.steps"));
        // It applied, though the job it gives is invalid.
        assert_eq!(applied, vec![true]);
        // A text that is not TOML reports its own error; the override counts as taken.
        let (jobs, applied) =
            parse_jobs_with(file, "name = ", &["deploy.steps=3".parse().unwrap()]);
        assert!(jobs.is_err());
        assert_eq!(applied, vec![true]);
        // Quoted, nested or enclosing: a swept key cannot be set as well.
        for (sweep, set) in [
            ("\"deploy.steps\" = [10, 20]", "deploy.steps=12"),
            ("deploy.steps = [10, 20]", "deploy . steps=12"),
            (
                "\"material.cross_section\" = [{ shape = \"rectangle\", width = 1.0, thickness = 0.3 }]",
                "material.cross_section.width=2.0",
            ),
        ] {
            let swept = format!("{JOB}[sweep]\n{sweep}\n");
            let o: KeyOverride = set.parse().unwrap();
            let e = parse_jobs_with(file, &swept, &[o]).0.unwrap_err();
            assert!(
                e.to_string().contains("overrides what the sweep varies"),
                "{sweep}: {e}"
            );
        }
        // A variant's text is headed by the overrides too.
        let swept = format!("{JOB}[sweep]\n\"deploy.target_angle\" = [1.1, 1.2]\n");
        let o: KeyOverride = "deploy.steps=12".parse().unwrap();
        let jobs = parse_jobs_with(file, &swept, &[o]).0.unwrap();
        assert_eq!(jobs.len(), 2);
        for job in &jobs {
            assert!(
                job.text
                    .starts_with("# j.toml with --set deploy.steps=12\n# Variant"),
                "{}",
                job.text
            );
            assert_eq!(job.deploy.as_ref().unwrap().steps, 12);
        }
    }
}
