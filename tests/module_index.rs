//! docs/design/README.md's module index lists every production source file once: its tables'
//! first cells name files by their path below `src/` (one file per row), and every such path
//! exists. Test files (`tests.rs`, `*_tests.rs`) and the test support `src/testing.rs` may be
//! listed beside the file they test but need not be.

use std::collections::BTreeMap;
use std::path::Path;

fn source_files(dir: &Path, root: &Path, out: &mut Vec<String>) {
    let mut entries: Vec<_> = std::fs::read_dir(dir)
        .unwrap_or_else(|e| panic!("cannot read {}: {e}", dir.display()))
        .map(|e| e.expect("a directory entry").path())
        .collect();
    entries.sort();
    for path in entries {
        if path.is_dir() {
            source_files(&path, root, out);
        } else if path.extension().is_some_and(|x| x == "rs") {
            let rel = path.strip_prefix(root).expect("below src/");
            out.push(rel.to_string_lossy().replace('\\', "/"));
        }
    }
}

fn is_test_file(path: &str) -> bool {
    let name = path.rsplit('/').next().unwrap_or(path);
    name == "tests.rs" || name.ends_with("_tests.rs") || path == "testing.rs"
}

/// The paths in backticks of the first cell of every table row (`| `path` | …`).
fn listed_paths(index: &str) -> Vec<(usize, String)> {
    let mut out = Vec::new();
    for (n, line) in index.lines().enumerate() {
        let Some(rest) = line.strip_prefix('|') else {
            continue;
        };
        let first = rest.split('|').next().unwrap_or("");
        let mut parts = first.split('`');
        parts.next();
        while let Some(code) = parts.next() {
            if code.ends_with(".rs") {
                out.push((n + 1, code.to_string()));
            }
            parts.next();
        }
    }
    out
}

#[test]
fn the_module_index_lists_every_production_file_once() {
    let repo = Path::new(env!("CARGO_MANIFEST_DIR"));
    let src = repo.join("src");
    let mut files = Vec::new();
    source_files(&src, &src, &mut files);
    assert!(files.len() > 100, "only {} source files found", files.len());
    let index =
        std::fs::read_to_string(repo.join("docs/design/README.md")).expect("docs/design/README.md");
    let mut rows: BTreeMap<String, Vec<usize>> = BTreeMap::new();
    for (line, path) in listed_paths(&index) {
        rows.entry(path).or_default().push(line);
    }
    let mut problems = Vec::new();
    for (path, lines) in &rows {
        if !files.contains(path) {
            problems.push(format!(
                "line {lines:?}: `{path}` is no file below src/ (name it by its whole path)"
            ));
        } else if lines.len() > 1 {
            problems.push(format!(
                "`{path}` is listed {} times, on lines {lines:?}",
                lines.len()
            ));
        }
    }
    for path in files.iter().filter(|f| !is_test_file(f)) {
        if !rows.contains_key(path) {
            problems.push(format!("`{path}` is not listed"));
        }
    }
    assert!(
        problems.is_empty(),
        "docs/design/README.md's module index:\n  {}",
        problems.join("\n  ")
    );
}

#[test]
fn the_index_reader_finds_first_cells_only() {
    let rows = listed_paths(
        "| module | implements |\n|---|---|\n| `geom/a.rs` | uses `geom/b.rs` |\n| `x/c.rs`, `x/d.rs` | two |\ntext `e.rs`\n",
    );
    let paths: Vec<&str> = rows.iter().map(|(_, p)| p.as_str()).collect();
    assert_eq!(paths, ["geom/a.rs", "x/c.rs", "x/d.rs"]);
    assert!(is_test_file("design/fit/tests.rs"));
    assert!(is_test_file("job/manifest/sweep_tests.rs"));
    assert!(is_test_file("testing.rs"));
    assert!(!is_test_file("job/manifest/sweep.rs"));
}
