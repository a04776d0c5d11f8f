//! Property tests of everything a job reads: the job parser on mutated shipped job files, and
//! the readers of reference linkages, C-shell design ("curves") files, surface control nets and
//! target meshes on mutated valid files (deleted keys, wrong types, huge, negative and zero
//! numbers, out-of-range indices, emptied and shortened arrays, and corrupt or truncated gzip),
//! each followed by what the pipeline does next with what was read (the flat design, the
//! linkage, the tessellated surface). The property: never a panic, and every error is one line
//! that names the file.
//!
//! `CSHELL_FUZZ_CASES` (a number) sets the cases per property; the suite's default keeps all of
//! them within seconds (`scripts/fuzz.sh` runs many more).

use std::path::{Path, PathBuf};

use proptest::prelude::*;
use serde_json::Value as Json;

use crate::job::manifest::{parse_jobs, Job, LayoutSource, SurfaceNet};
use crate::testing::SplitMix64;

/// Cases per property: `CSHELL_FUZZ_CASES`, else `default`.
fn cases(default: u32) -> u32 {
    std::env::var("CSHELL_FUZZ_CASES")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// A fixed seed (`CSHELL_FUZZ_SEED` changes it), so that the suite sees the same cases on every
/// run and machine.
fn config(default: u32) -> ProptestConfig {
    let seed = std::env::var("CSHELL_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(15);
    ProptestConfig {
        cases: cases(default),
        rng_seed: proptest::test_runner::RngSeed::Fixed(seed),
        // A failing case is reported as found; shrinking a seed gains little.
        max_shrink_iters: 64,
        failure_persistence: None,
        ..ProptestConfig::default()
    }
}

fn repo(path: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(path)
}

fn random_index(rng: &mut SplitMix64, n: usize) -> usize {
    ((rng.next_f64() * n as f64) as usize).min(n.saturating_sub(1))
}

/// One step of a path into a JSON or TOML tree.
#[derive(Clone, Debug)]
enum Step {
    Key(String),
    Index(usize),
}

/// The replacements a mutation puts at a node (besides deleting it).
const JSON_REPLACEMENTS: usize = 12;

fn json_replacement(kind: usize, old: &Json) -> Json {
    use serde_json::json;
    match kind {
        0 => json!("not a number"),
        1 => Json::Null,
        2 => json!(true),
        3 => json!([]),
        4 => json!({}),
        5 => json!(1e300),
        6 => json!(-1e300),
        7 => match old.as_f64() {
            Some(x) => json!(-x - 1.0),
            None => json!(-1),
        },
        8 => json!(1_000_000_007u64),
        9 => json!(u64::MAX),
        10 => json!(0),
        // A shortened array (or a one-element array in place of a scalar).
        _ => match old {
            Json::Array(items) => Json::Array(items[..items.len() / 2].to_vec()),
            other => Json::Array(vec![other.clone()]),
        },
    }
}

/// A random path from the root: at each container it stops with probability 1/4, else goes to
/// a random child (so shallow keys and deep numbers both get hit).
fn random_json_path(root: &Json, rng: &mut SplitMix64) -> Vec<Step> {
    let mut path = Vec::new();
    let mut node = root;
    loop {
        let next = match node {
            Json::Object(map) if !map.is_empty() && (path.is_empty() || rng.next_f64() > 0.25) => {
                let (k, v) = map.iter().nth(random_index(rng, map.len())).unwrap();
                Some((Step::Key(k.clone()), v))
            }
            Json::Array(items) if !items.is_empty() && rng.next_f64() > 0.25 => {
                let i = random_index(rng, items.len());
                Some((Step::Index(i), &items[i]))
            }
            _ => None,
        };
        let Some((step, child)) = next else {
            return path;
        };
        path.push(step);
        node = child;
    }
}

fn json_at<'a>(root: &'a mut Json, path: &[Step]) -> &'a mut Json {
    path.iter().fold(root, |node, step| match step {
        Step::Key(k) => &mut node[k.as_str()],
        Step::Index(i) => &mut node[*i],
    })
}

/// Applies `mutations` random mutations to a copy of `valid`.
fn mutate_json(valid: &Json, seed: u64, mutations: usize) -> Json {
    let mut rng = SplitMix64(seed);
    let mut doc = valid.clone();
    for _ in 0..mutations {
        let path = random_json_path(&doc, &mut rng);
        let kind = random_index(&mut rng, JSON_REPLACEMENTS + 1);
        match (kind, path.split_last()) {
            (0, Some((last, parent))) => match (json_at(&mut doc, parent), last) {
                (Json::Object(map), Step::Key(k)) => {
                    map.remove(k);
                }
                (Json::Array(items), Step::Index(i)) => {
                    items.remove(*i);
                }
                _ => {}
            },
            _ => {
                let node = json_at(&mut doc, &path);
                *node = json_replacement(kind.saturating_sub(1), node);
            }
        }
    }
    doc
}

fn gzip(bytes: &[u8]) -> Vec<u8> {
    use std::io::Write;
    let mut e = flate2::write::GzEncoder::new(Vec::new(), flate2::Compression::fast());
    e.write_all(bytes).unwrap();
    e.finish().unwrap()
}

/// How a case damages the file it writes.
#[derive(Clone, Debug)]
enum Damage {
    /// Mutated JSON values, written plain or gzipped.
    Values { seed: u64, count: usize, gz: bool },
    /// The valid gzip file cut at a fraction of its length.
    Truncated { fraction: f64 },
    /// Bytes of the valid file (gzip or, with `plain`, its JSON text) overwritten.
    Corrupted {
        seed: u64,
        bytes: usize,
        plain: bool,
    },
}

fn damage() -> impl Strategy<Value = Damage> {
    prop_oneof![
        6 => (any::<u64>(), 1usize..4, any::<bool>())
            .prop_map(|(seed, count, gz)| Damage::Values { seed, count, gz }),
        1 => (0.0f64..1.0).prop_map(|fraction| Damage::Truncated { fraction }),
        2 => (any::<u64>(), 1usize..16, any::<bool>())
            .prop_map(|(seed, bytes, plain)| Damage::Corrupted { seed, bytes, plain }),
    ]
}

/// A valid data file, kept as its JSON and its gzip bytes.
struct Valid {
    json: Json,
    text: Vec<u8>,
    gz: Vec<u8>,
}

impl Valid {
    fn load(path: &str) -> Valid {
        let gz = std::fs::read(repo(path)).unwrap();
        let text = crate::import::read_maybe_gz(&repo(path)).unwrap();
        Valid {
            json: serde_json::from_slice(&text).unwrap(),
            text,
            gz,
        }
    }

    fn damaged(&self, damage: &Damage) -> Vec<u8> {
        match damage {
            Damage::Values { seed, count, gz } => {
                let text = serde_json::to_vec(&mutate_json(&self.json, *seed, *count)).unwrap();
                if *gz {
                    gzip(&text)
                } else {
                    text
                }
            }
            Damage::Truncated { fraction } => {
                self.gz[..(*fraction * self.gz.len() as f64) as usize].to_vec()
            }
            Damage::Corrupted { seed, bytes, plain } => {
                let mut out = if *plain {
                    self.text.clone()
                } else {
                    self.gz.clone()
                };
                let mut rng = SplitMix64(*seed);
                for _ in 0..*bytes {
                    let at = random_index(&mut rng, out.len());
                    out[at] = (rng.next_f64() * 256.0) as u8;
                }
                out
            }
        }
    }
}

/// The property every error must have: one line, naming `file`, or naming the job file and
/// the key that names `file` (what the pipeline finds wrong with a file it has read, e.g. a
/// degenerate control net, is reported at the job key).
fn check_error(message: &str, file: &Path, job: Option<&Path>) -> Result<(), TestCaseError> {
    prop_assert!(!message.contains('\n'), "more than one line: {message}");
    let names_file = message.contains(&file.display().to_string());
    // `JOB:LINE:COL: key `…`` (or `JOB: key `…`` where the key has no line).
    let names_key = job.is_some_and(|j| {
        message
            .strip_prefix(&j.display().to_string())
            .and_then(|rest| rest.split_once(": key `"))
            .is_some_and(|(place, _)| place.chars().all(|c| c == ':' || c.is_ascii_digit()))
    });
    prop_assert!(
        names_file || names_key,
        "the error does not name {}: {message}",
        file.display()
    );
    Ok(())
}

/// A job in `dir` whose body is `body` (with `{file}` replaced by `data`), parsed.
fn job_with(dir: &Path, body: &str, data: &Path) -> Job {
    let file = dir.join("job.toml");
    let text = body.replace("{file}", &data.display().to_string());
    std::fs::write(&file, &text).unwrap();
    let mut jobs = parse_jobs(&file, &text).expect("the job itself is valid");
    jobs.remove(0)
}

/// Writes `bytes` as the data file, builds the job around it, and runs `then` on it.
fn with_damaged_file(
    valid: &Valid,
    damage: &Damage,
    body: &str,
    then: impl FnOnce(&Job) -> Result<(), String>,
) -> Result<(), TestCaseError> {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("data.json.gz");
    std::fs::write(&data, valid.damaged(damage)).unwrap();
    let job = job_with(dir.path(), body, &data);
    match then(&job) {
        Ok(()) => Ok(()),
        Err(message) => check_error(&message, &data, Some(&job.file)),
    }
}

const MATERIAL: &str = "[material]\nyoung_modulus = 2100.0\npoisson_ratio = 0.35\ncross_section = { shape = \"rectangle\", width = 1.0, thickness = 0.2 }\n";

thread_local! {
    static REFERENCE: Valid = Valid::load("tests/data/dome02/flat_initial.json.gz");
    static CSHELL: Valid = Valid::load("tests/data/dome02/cshell_initial.json.gz");
    static CONTROL_NET: Valid = Valid::load("tests/data/saddle/surface_control_points.json.gz");
    static MESH: Valid = Valid::load("tests/data/hexagon_x/attraction_mesh.json.gz");
}

proptest! {
    #![proptest_config(config(120))]

    /// A reference linkage as the layout: read, checked, turned into the flat design and into
    /// the linkage itself.
    #[test]
    fn damaged_reference_linkages_give_an_error_not_a_panic(d in damage()) {
        REFERENCE.with(|valid| with_damaged_file(
            valid,
            &d,
            "name = \"fuzz\"\n[layout]\nsource = \"reference\"\npath = \"{file}\"\n",
            |job| {
                let layout = super::build_layout(job).map_err(|e| e.report())?;
                if let Some(reference) = &layout.reference {
                    // A state the checks let through must build or fail cleanly; its error is
                    // about the model (the pipeline adds the file), so only "no panic" here.
                    let _ = reference.to_linkage();
                }
                Ok(())
            },
        ))?;
    }

    /// A C-shell design ("curves") file: read and evaluated into the flat design.
    #[test]
    fn damaged_curves_files_give_an_error_not_a_panic(d in damage()) {
        CSHELL.with(|valid| with_damaged_file(
            valid,
            &d,
            &format!("name = \"fuzz\"\n{MATERIAL}[layout]\nsource = \"curves\"\npath = \"{{file}}\"\n"),
            |job| super::build_layout(job).map(|_| ()).map_err(|e| e.report()),
        ))?;
    }

    /// A surface control net: read, built into the B-spline surface and tessellated.
    #[test]
    fn damaged_control_nets_give_an_error_not_a_panic(d in damage()) {
        CONTROL_NET.with(|valid| with_damaged_file(
            valid,
            &d,
            &format!("name = \"fuzz\"\n{MATERIAL}[layout]\nsource = \"grid\"\nrows = 3\ncolumns = 3\nspacing = 5.0\n[surface]\npath = \"{{file}}\"\n"),
            |job| {
                let Some(spec) = &job.surface else {
                    return Ok(());
                };
                assert!(matches!(spec.net, SurfaceNet::File(_)));
                super::surface::build_target_surface(job, spec)
                    .map(|_| ())
                    .map_err(|e| e.report())
            },
        ))?;
    }

    /// A target mesh file (`cshells-mesh-json/1`): read and validated.
    #[test]
    fn damaged_target_meshes_give_an_error_not_a_panic(d in damage()) {
        MESH.with(|valid| {
            let dir = tempfile::tempdir().unwrap();
            let data = dir.path().join("mesh.json.gz");
            std::fs::write(&data, valid.damaged(&d)).unwrap();
            match crate::import::surface::read_mesh_json(&data) {
                Ok(_) => Ok(()),
                Err(e) => check_error(&e.to_string(), &data, None),
            }
        })?;
    }
}

/// Every shipped job file, with its path (so that its relative data paths resolve).
fn shipped_jobs() -> Vec<(PathBuf, String)> {
    fn walk(dir: &Path, out: &mut Vec<(PathBuf, String)>) {
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .collect();
        entries.sort();
        for path in entries {
            if path.is_dir() {
                walk(&path, out);
            } else if path.extension().is_some_and(|e| e == "toml") {
                let text = std::fs::read_to_string(&path).unwrap();
                out.push((path, text));
            }
        }
    }
    let mut out = Vec::new();
    walk(&repo("jobs"), &mut out);
    out
}

/// The TOML replacements of the job mutations.
fn toml_replacement(kind: usize, old: &toml::Value) -> toml::Value {
    use toml::Value as T;
    match kind {
        0 => T::String("not a number".into()),
        1 => T::Boolean(true),
        2 => T::Array(Vec::new()),
        3 => T::Table(toml::Table::new()),
        4 => T::Float(f64::NAN),
        5 => T::Float(f64::INFINITY),
        6 => T::Float(-1e300),
        7 => T::Integer(i64::MAX),
        8 => T::Integer(-1),
        9 => T::Integer(0),
        10 => T::Integer(1_000_000_007),
        11 => match old {
            T::Integer(i) => T::Float(*i as f64 + 0.5),
            T::Float(x) => T::Integer(*x as i64),
            other => T::Array(vec![other.clone()]),
        },
        _ => match old {
            T::Array(items) => T::Array(items[..items.len() / 2].to_vec()),
            other => T::Array(vec![other.clone(), other.clone(), other.clone()]),
        },
    }
}

const TOML_REPLACEMENTS: usize = 13;

/// A random key path into a TOML table (stopping with probability 1/4 at each level below the
/// top, so whole sections get deleted or replaced too).
fn random_toml_path(root: &toml::Table, rng: &mut SplitMix64) -> Vec<Step> {
    let mut path = Vec::new();
    let first = root.iter().nth(random_index(rng, root.len()));
    let Some((k, mut node)) = first else {
        return path;
    };
    path.push(Step::Key(k.clone()));
    loop {
        if rng.next_f64() < 0.25 {
            return path;
        }
        let next = match node {
            toml::Value::Table(t) if !t.is_empty() => {
                let (k, v) = t.iter().nth(random_index(rng, t.len())).unwrap();
                (Step::Key(k.clone()), v)
            }
            toml::Value::Array(a) if !a.is_empty() => {
                let i = random_index(rng, a.len());
                (Step::Index(i), &a[i])
            }
            _ => return path,
        };
        path.push(next.0);
        node = next.1;
    }
}

/// Mutates a job's TOML in place.
fn mutate_toml(table: &mut toml::Table, rng: &mut SplitMix64) {
    let path = random_toml_path(table, rng);
    let Some((last, parent)) = path.split_last() else {
        return;
    };
    let kind = random_index(rng, TOML_REPLACEMENTS + 1);
    let mut container: Option<&mut toml::Value> = None;
    for step in parent {
        let next = match (container.take(), step) {
            (None, Step::Key(k)) => table.get_mut(k),
            (Some(toml::Value::Table(t)), Step::Key(k)) => t.get_mut(k),
            (Some(toml::Value::Array(a)), Step::Index(i)) => a.get_mut(*i),
            _ => None,
        };
        let Some(next) = next else { return };
        container = Some(next);
    }
    match (container, last) {
        (None, Step::Key(k)) => {
            if kind == 0 {
                table.remove(k);
            } else if let Some(v) = table.get_mut(k) {
                *v = toml_replacement(kind - 1, v);
            }
        }
        (Some(toml::Value::Table(t)), Step::Key(k)) => {
            if kind == 0 {
                t.remove(k);
            } else if let Some(v) = t.get_mut(k) {
                *v = toml_replacement(kind - 1, v);
            }
        }
        (Some(toml::Value::Array(a)), Step::Index(i)) => {
            if kind == 0 {
                a.remove(*i);
            } else {
                a[*i] = toml_replacement(kind - 1, &a[*i]);
            }
        }
        _ => {}
    }
}

proptest! {
    #![proptest_config(config(2000))]

    /// Every shipped job file, mutated 1–3 times (or with its text cut short): parsed and
    /// validated without a panic; an error is one line naming the file.
    #[test]
    fn mutated_job_files_give_an_error_not_a_panic(
        which in any::<usize>(),
        seed in any::<u64>(),
        count in 1usize..4,
        cut in proptest::option::weighted(0.1, 0.0f64..1.0),
    ) {
        thread_local! {
            static JOBS: Vec<(PathBuf, String)> = shipped_jobs();
        }
        JOBS.with(|jobs| {
            let (file, text) = &jobs[which % jobs.len()];
            let mutated = match cut {
                Some(fraction) => {
                    let mut end = (fraction * text.len() as f64) as usize;
                    while !text.is_char_boundary(end) {
                        end -= 1;
                    }
                    text[..end].to_string()
                }
                None => {
                    let mut table: toml::Table = text.parse().unwrap();
                    let mut rng = SplitMix64(seed);
                    for _ in 0..count {
                        mutate_toml(&mut table, &mut rng);
                    }
                    toml::to_string(&table).unwrap_or_default()
                }
            };
            match parse_jobs(file, &mutated) {
                Ok(jobs) => {
                    // What parsed names a layout the later stages can start from.
                    for job in &jobs {
                        if let LayoutSource::Reference { path, .. } | LayoutSource::CurvesFile { path } =
                            &job.layout.source
                        {
                            prop_assert!(path.is_file(), "{}", path.display());
                        }
                    }
                    Ok(())
                }
                Err(e) => check_error(&e.to_string(), file, None),
            }
        })?;
    }
}
