//! The README's measured figures are the docs' measured ones: each is derived here from the
//! table it comes from (docs/table1.md, which scripts/reproduce-table.sh writes, and the
//! deployment-speed and default-job tables of docs/validation.md) and must appear in the README
//! word for word. When a table is re-measured this test fails and prints the README's new
//! phrases, so the two cannot drift apart.

use std::path::Path;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn read(path: &str) -> String {
    std::fs::read_to_string(Path::new(ROOT).join(path)).unwrap()
}

/// The cells of a Markdown table row, trimmed, without the outer pipes.
fn cells(row: &str) -> Vec<String> {
    row.trim()
        .trim_matches('|')
        .split('|')
        .map(|c| c.trim().trim_matches('*').to_string())
        .collect()
}

/// Our row of a model in docs/table1.md, by the start of its first cell, keyed by column title.
fn table1_row(table: &str, model: &str) -> std::collections::HashMap<String, String> {
    let header = table
        .lines()
        .find(|l| l.starts_with("| Model |"))
        .expect("docs/table1.md has its header row");
    let row = table
        .lines()
        .find(|l| l.starts_with(&format!("| {model}")) && l.contains("| ours |"))
        .unwrap_or_else(|| panic!("docs/table1.md has no row of ours for {model}"));
    cells(header).into_iter().zip(cells(row)).collect()
}

/// The rows of the first table in `text` after the line `header`, as cell lists.
fn rows_after(text: &str, header: &str) -> Vec<Vec<String>> {
    text.lines()
        .skip_while(|l| !l.starts_with(header))
        .skip(2)
        .take_while(|l| l.starts_with('|'))
        .map(cells)
        .collect()
}

/// A percentage cell rounded as the README quotes it.
fn rounded(cell: &str, decimals: usize) -> String {
    let value: f64 = cell
        .parse()
        .unwrap_or_else(|_| panic!("not a number: {cell}"));
    format!("{value:.decimals$}")
}

/// `MM:SS` with its leading zero dropped (`00:34` → `0:34`).
fn minutes(cell: &str) -> String {
    cell.strip_prefix('0').unwrap_or(cell).to_string()
}

/// The README's phrases, each from the docs' figure it quotes.
fn expected_phrases() -> Vec<String> {
    let table1 = read("docs/table1.md");
    let validation = read("docs/validation.md");
    let mut phrases = Vec::new();

    // The default job: the dome02 row of Table 1 and its wall time in validation.md.
    let dome = table1_row(&table1, "Dome");
    phrases.push(format!(
        "J falls to {} %, the deployed energy to {} %",
        rounded(&dome["Final Obj. (%)"], 0),
        rounded(&dome["Final En. (%)"], 0)
    ));
    let job_time = validation
        .split("default job goes from ")
        .nth(1)
        .and_then(|rest| rest.split(" s to ").nth(1))
        .and_then(|rest| rest.split(' ').next())
        .expect("validation.md records the default job's time");
    phrases.push(format!("{job_time} s measured"));

    // The Torus row.
    let torus = table1_row(&table1, "Torus");
    phrases.push(format!(
        "takes {} in the latest full table",
        minutes(&torus["Opt. Time"])
    ));
    phrases.push(format!(
        "to Tgt. Fit. {} %, Final En. {} % and a median target deviation of {} %",
        rounded(&torus["Tgt. Fit. (%)"], 1),
        rounded(&torus["Final En. (%)"], 1),
        torus["Tgt. dev. median (%)"]
    ));

    // The deployments against the authors' solver: the idle table and the latest one.
    let idle = rows_after(
        &validation,
        "| model | mode | reference s (Newton its) | ours s (its) | speed-up |",
    );
    assert_eq!(idle.len(), 4, "the idle speed table has the four models");
    let seconds = |cell: &str| cell.split(' ').next().unwrap().to_string();
    let idle_phrase: Vec<String> = idle
        .iter()
        .map(|r| format!("{} {} s vs {} s", r[0], seconds(&r[3]), seconds(&r[2])))
        .collect();
    phrases.push(format!("(idle: {};", idle_phrase.join(", ")));
    let latest_header =
        "| model | mode | Newton its | ms/it | time (s) | ref. time (s) | speed-up |";
    let latest_start = validation
        .rfind(latest_header)
        .expect("validation.md has a deployment re-measurement");
    let latest = rows_after(&validation[latest_start..], latest_header);
    assert_eq!(
        latest.len(),
        4,
        "the latest speed table has the four models"
    );
    let latest_phrase: Vec<String> = latest
        .iter()
        .map(|r| format!("{} {}", r[0], r[6]))
        .collect();
    phrases.push(format!(
        "the latest re-measurement {}",
        latest_phrase.join(", ")
    ));
    let speed_ups: Vec<f64> = idle
        .iter()
        .map(|r| &r[4])
        .chain(latest.iter().map(|r| &r[6]))
        .map(|c| c.trim_end_matches('×').parse::<f64>().unwrap())
        .collect();
    let (lo, hi) = speed_ups
        .iter()
        .fold((f64::INFINITY, 0.0f64), |(lo, hi), &s| {
            (lo.min(s), hi.max(s))
        });
    phrases.push(format!("{lo:.1}–{hi:.1}× faster"));
    phrases
}

#[test]
fn readme_figures_are_the_docs_measured_ones() {
    // The README wraps its lines: compare with every run of white space as one space.
    let readme = read("README.md")
        .split_whitespace()
        .collect::<Vec<_>>()
        .join(" ");
    let missing: Vec<String> = expected_phrases()
        .into_iter()
        .filter(|p| !readme.contains(p.as_str()))
        .collect();
    assert!(
        missing.is_empty(),
        "README.md does not quote the docs' measured figures; expected these phrases:\n  {}",
        missing.join("\n  ")
    );
}
