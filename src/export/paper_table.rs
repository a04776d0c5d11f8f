//! The paper's Table 1 beside ours (docs/table1.md): a rows file names, for every row of the
//! paper we reproduce, our job and the paper's published figures; this module renders the two
//! side by side from the jobs' metrics, checks the paper's qualitative statements on our
//! numbers, and records or checks the figures of a run against stored values within bands (the
//! CI regression check of the inverse path). I/O-free: the callers read and write the files.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use super::metrics::Metrics;

/// The rows file (`scripts/table1/rows.toml`).
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RowsSpec {
    #[serde(rename = "row")]
    pub rows: Vec<RowSpec>,
    /// Rows of the paper we do not build, with the reason.
    #[serde(default, rename = "unsupported")]
    pub unsupported: Vec<Unsupported>,
    /// Statements of the paper checked on our rows.
    #[serde(default, rename = "claim")]
    pub claims: Vec<Claim>,
}

impl RowsSpec {
    /// Refuses a rows file whose models repeat or whose claims name a model it has no row for.
    pub fn validate(&self) -> Result<(), String> {
        let mut seen = std::collections::HashSet::new();
        for row in &self.rows {
            if !seen.insert(row.model.as_str()) {
                return Err(format!("model `{}` has two rows", row.model));
            }
        }
        for claim in &self.claims {
            for c in &claim.comparisons {
                for model in [&c.a, &c.b] {
                    if !seen.contains(model.as_str()) {
                        return Err(format!(
                            "claim \"{}\" names `{model}`, which is not a row's model",
                            claim.statement
                        ));
                    }
                }
            }
        }
        Ok(())
    }
}

/// One row: the paper's model name, our job (its name as in metrics.json, with a sweep
/// variant's suffix) and what our row is built from.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RowSpec {
    pub model: String,
    pub job: String,
    /// What our row is: the same input as the paper's, or our own of the same kind.
    pub ours: String,
    /// The paper's figures, when the model is in Table 1.
    pub paper: Option<PaperRow>,
}

/// A row of the paper's Table 1 (MATH.md §11.1) as published.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PaperRow {
    pub joints: usize,
    pub rods: usize,
    pub n_q: usize,
    /// `mm:ss` or `h:mm:ss`, as printed.
    pub sim_time: String,
    pub opt_time: String,
    pub target_fit: f64,
    pub final_energy: f64,
    pub final_objective: f64,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Unsupported {
    pub model: String,
    pub why: String,
}

/// A statement of the paper and the comparisons of our rows that make it hold.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Claim {
    pub statement: String,
    pub comparisons: Vec<Comparison>,
}

/// `a`'s figure `op` `b`'s figure, rows named by their model.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Comparison {
    pub a: String,
    pub figure: Figure,
    pub op: Order,
    pub b: String,
}

#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq, Eq, PartialOrd, Ord)]
#[serde(rename_all = "snake_case")]
pub enum Figure {
    TargetFit,
    FinalEnergy,
    FinalObjective,
    VonMisesMax,
    VonMisesMedian,
    StiffnessMu,
    DeviationMedian,
    DeviationMax,
}

impl Figure {
    /// The figures a regression band guards (Table 1's ratios).
    pub const BANDED: [Figure; 3] = [
        Figure::TargetFit,
        Figure::FinalEnergy,
        Figure::FinalObjective,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Figure::TargetFit => "Tgt. Fit. (%)",
            Figure::FinalEnergy => "Final En. (%)",
            Figure::FinalObjective => "Final Obj. (%)",
            Figure::VonMisesMax => "max σ_vM",
            Figure::VonMisesMedian => "median σ_vM",
            Figure::StiffnessMu => "μ",
            Figure::DeviationMedian => "Tgt. dev. median (%)",
            Figure::DeviationMax => "Tgt. dev. max (%)",
        }
    }

    /// The figure of a job's metrics, if its stages computed it.
    pub fn of(self, m: &Metrics) -> Option<f64> {
        let deployed_stress = || m.von_mises.as_ref()?.get("deployed");
        match self {
            Figure::TargetFit => m.target_fit_percent,
            Figure::FinalEnergy => m.final_energy_percent,
            Figure::FinalObjective => m.final_objective_percent,
            Figure::VonMisesMax => deployed_stress().map(|s| s.max),
            Figure::VonMisesMedian => deployed_stress().map(|s| s.median),
            Figure::StiffnessMu => m.stiffness.as_ref().map(|k| k.mu),
            Figure::DeviationMedian => m.target_deviation.as_ref().map(|d| d.percent.median),
            Figure::DeviationMax => m.target_deviation.as_ref().map(|d| d.percent.max),
        }
    }
}

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
pub enum Order {
    #[serde(rename = "<")]
    Less,
    #[serde(rename = ">")]
    Greater,
}

impl Order {
    fn holds(self, a: f64, b: f64) -> bool {
        match self {
            Order::Less => a < b,
            Order::Greater => a > b,
        }
    }

    fn symbol(self) -> &'static str {
        match self {
            Order::Less => "<",
            Order::Greater => ">",
        }
    }
}

/// Seconds of a time printed as `ss`, `mm:ss` or `h:mm:ss`.
pub fn parse_clock(text: &str) -> Option<f64> {
    let mut seconds = 0.0;
    for part in text.split(':') {
        let v: f64 = part.trim().parse().ok()?;
        seconds = seconds * 60.0 + v;
    }
    Some(seconds)
}

/// `h:mm:ss` or `mm:ss` (the paper's style), from seconds.
pub fn clock(seconds: f64) -> String {
    let s = seconds.round() as u64;
    let (h, m, s) = (s / 3600, (s / 60) % 60, s % 60);
    if h > 0 {
        format!("{h}:{m:02}:{s:02}")
    } else {
        format!("{m:02}:{s:02}")
    }
}

/// The rows with the metrics of their jobs (`None`: no results for the job).
pub fn match_rows<'a>(
    spec: &'a RowsSpec,
    metrics: &'a [Metrics],
) -> Vec<(&'a RowSpec, Option<&'a Metrics>)> {
    spec.rows
        .iter()
        .map(|row| (row, metrics.iter().find(|m| m.job == row.job)))
        .collect()
}

/// One evaluated comparison of a claim: its text and whether it holds (`None`: a figure is
/// missing).
pub struct ClaimCheck {
    pub text: String,
    pub holds: Option<bool>,
}

/// Every claim's comparisons evaluated on our rows.
pub fn evaluate_claims(
    spec: &RowsSpec,
    rows: &[(&RowSpec, Option<&Metrics>)],
) -> Vec<(String, Vec<ClaimCheck>)> {
    let value = |model: &str, figure: Figure| -> Option<f64> {
        let (_, m) = rows.iter().find(|(r, _)| r.model == model)?;
        figure.of((*m)?)
    };
    spec.claims
        .iter()
        .map(|claim| {
            let checks = claim
                .comparisons
                .iter()
                .map(|c| {
                    let (a, b) = (value(&c.a, c.figure), value(&c.b, c.figure));
                    let shown = |v: Option<f64>| v.map_or("n/a".to_string(), format_figure);
                    ClaimCheck {
                        text: format!(
                            "{} of {} ({}) {} {} ({})",
                            c.figure.name(),
                            c.a,
                            shown(a),
                            c.op.symbol(),
                            c.b,
                            shown(b)
                        ),
                        holds: a.zip(b).map(|(a, b)| c.op.holds(a, b)),
                    }
                })
                .collect();
            (claim.statement.clone(), checks)
        })
        .collect()
}

/// Four significant digits: ratios in percent and stresses read `12.34`, stiffnesses `5.594e-5`.
fn format_figure(v: f64) -> String {
    if v != 0.0 && (v.abs() < 1e-2 || v.abs() >= 1e5) {
        format!("{v:.3e}")
    } else {
        format!("{v:.2}")
    }
}

/// How the table was made, for its header.
pub struct TableContext<'a> {
    /// `full` or `quick`.
    pub mode: &'a str,
    /// The command that made it.
    pub command: &'a str,
    /// Jobs whose last run failed (their older results, if any, are not shown).
    pub failed_jobs: &'a [String],
}

/// docs/table1.md: our row above the paper's for every model, the optimisation times against the
/// paper's, the paper's statements checked, and the rows we do not build.
pub fn render_markdown(spec: &RowsSpec, metrics: &[Metrics], ctx: &TableContext) -> String {
    let rows = match_rows(spec, metrics);
    let mut s = String::new();
    write_preamble(&mut s, &rows, ctx);
    write_results_table(&mut s, &rows, ctx);
    write_row_descriptions(&mut s, &rows);
    write_time_comparison(&mut s, &rows);
    write_claims(&mut s, spec, &rows);
    write_unsupported(&mut s, spec);
    s
}

/// The table's rows: every model's spec with our metrics, if any.
type Rows<'a> = [(&'a RowSpec, Option<&'a Metrics>)];

/// The title, how the table was generated and what its columns mean, and our machines.
fn write_preamble(s: &mut String, rows: &Rows, ctx: &TableContext) {
    let _ = writeln!(s, "# The paper's Table 1, reproduced ({} mode)\n", ctx.mode);
    let _ = writeln!(
        s,
        "Generated by `{}`; do not edit by hand. Each model has our row above the paper's \
         (MATH.md §11.1; the paper's timings are from a 64-core Threadripper 3990X, the \
         optimisation on 12 threads). The definitions of the columns are those of MATH.md §11.2; \
         σ_vM is the deployed state's largest and median von Mises stress (MPa; for an \
         optimised design its tracked deployed state), μ the smallest generalised eigenvalue \
         of H v = μ M v (for an optimised design at its redeployment from flat), and the \
         target deviation is in % of the target's bounding-box diagonal.\n",
        ctx.command
    );
    let mut machines: Vec<String> = rows
        .iter()
        .filter_map(|(_, m)| m.map(|m| format!("{}, {} threads", m.machine.cpu, m.machine.threads)))
        .collect();
    machines.sort();
    machines.dedup();
    if !machines.is_empty() {
        let _ = writeln!(s, "Our machine: {}.\n", machines.join("; "));
    }
}

/// The table itself: our row above the paper's for every model.
fn write_results_table(s: &mut String, rows: &Rows, ctx: &TableContext) {
    let header = [
        "Model",
        "",
        "#J",
        "#R",
        "n_q",
        "Sim. Time",
        "Opt. Time",
        "Tgt. Fit. (%)",
        "Final En. (%)",
        "Final Obj. (%)",
        "μ",
        "max σ_vM",
        "median σ_vM",
        "Tgt. dev. median (%)",
        "optimiser stop",
    ];
    let _ = writeln!(s, "| {} |", header.join(" | "));
    let _ = writeln!(
        s,
        "|---|---|{}|",
        vec!["---:"; header.len() - 3].join("|") + "|---"
    );
    for (row, m) in rows {
        let ours = our_cells(row, *m, ctx, header.len() - 2);
        let _ = writeln!(s, "| {} | ours | {} |", row.model, ours.join(" | "));
        if let Some(p) = &row.paper {
            let _ = writeln!(
                s,
                "| | paper | {} | {} | {} | {} | {} | {:.2} | {:.2} | {:.2} | | | | | |",
                p.joints,
                p.rods,
                p.n_q,
                p.sim_time,
                p.opt_time,
                p.target_fit,
                p.final_energy,
                p.final_objective
            );
        }
    }
}

/// Our cells of a row after the model and `ours` columns (`n_cells` of them): the figures,
/// or why there are none.
fn our_cells(
    row: &RowSpec,
    m: Option<&Metrics>,
    ctx: &TableContext,
    n_cells: usize,
) -> Vec<String> {
    let na = || "n/a".to_string();
    match m {
        None => {
            let what = if ctx.failed_jobs.contains(&row.job) {
                format!("failed (`{}.status.json`)", row.job)
            } else {
                "no results".to_string()
            };
            let mut cells = vec![what];
            cells.resize(n_cells, String::new());
            cells
        }
        Some(m) => vec![
            m.num_joints.to_string(),
            m.num_rods.to_string(),
            m.n_q.map_or_else(na, |n| n.to_string()),
            m.sim_time_s.map_or_else(na, clock),
            m.opt_time_s.map_or_else(na, clock),
            m.target_fit_percent.map_or_else(na, |v| format!("{v:.2}")),
            m.final_energy_percent
                .map_or_else(na, |v| format!("{v:.2}")),
            m.final_objective_percent
                .map_or_else(na, |v| format!("{v:.2}")),
            Figure::StiffnessMu
                .of(m)
                .map_or_else(na, |v| format!("{v:.3e}")),
            Figure::VonMisesMax
                .of(m)
                .map_or_else(na, |v| format!("{v:.2}")),
            Figure::VonMisesMedian
                .of(m)
                .map_or_else(na, |v| format!("{v:.2}")),
            Figure::DeviationMedian
                .of(m)
                .map_or_else(na, |v| format!("{v:.3}")),
            m.optimisation
                .as_ref()
                .map_or_else(na, |o| o.status.clone()),
        ],
    }
}

/// What each of our rows is (job and description).
fn write_row_descriptions(s: &mut String, rows: &Rows) {
    let _ = writeln!(s, "\n## What our rows are\n");
    for (row, _) in rows {
        let _ = writeln!(s, "* **{}** (job `{}`): {}", row.model, row.job, row.ours);
    }
}

/// Our optimisation times against the paper's, per row and in total.
fn write_time_comparison(s: &mut String, rows: &Rows) {
    let _ = writeln!(s, "\n## Optimisation time against the paper's\n");
    let _ = writeln!(
        s,
        "| Model | ours | paper | paper / ours |\n|---|---:|---:|---:|"
    );
    let (mut total_ours, mut total_paper) = (0.0, 0.0);
    for (row, m) in rows {
        let ours = m.and_then(|m| m.opt_time_s);
        let paper = row.paper.as_ref().and_then(|p| parse_clock(&p.opt_time));
        if let (Some(o), Some(p)) = (ours, paper) {
            total_ours += o;
            total_paper += p;
            let _ = writeln!(
                s,
                "| {} | {} | {} | {:.1}× |",
                row.model,
                clock(o),
                clock(p),
                p / o
            );
        }
    }
    if total_ours > 0.0 {
        let _ = writeln!(
            s,
            "| **all rows above** | **{}** | **{}** | **{:.1}×** |",
            clock(total_ours),
            clock(total_paper),
            total_paper / total_ours
        );
    }
}

/// The paper's statements checked on our rows, with the verdict of every check.
fn write_claims(s: &mut String, spec: &RowsSpec, rows: &Rows) {
    let claims = evaluate_claims(spec, rows);
    if !claims.is_empty() {
        let _ = writeln!(s, "\n## The paper's statements on our rows\n");
        for (statement, checks) in &claims {
            let verdict = if checks.iter().any(|c| c.holds == Some(false)) {
                "**does not hold**"
            } else if checks.iter().any(|c| c.holds.is_none()) {
                "**not decided** (a figure is missing)"
            } else {
                "**holds**"
            };
            let _ = writeln!(s, "* {statement}: {verdict}");
            for c in checks {
                let mark = match c.holds {
                    Some(true) => "yes",
                    Some(false) => "no",
                    None => "n/a",
                };
                let _ = writeln!(s, "  * {} — {mark}", c.text);
            }
        }
    }
}

/// The rows of the paper we do not build, and why.
fn write_unsupported(s: &mut String, spec: &RowsSpec) {
    if !spec.unsupported.is_empty() {
        let _ = writeln!(s, "\n## Rows of the paper we do not build\n");
        for u in &spec.unsupported {
            let _ = writeln!(s, "* **{}**: {}", u.model, u.why);
        }
    }
}

/// The recorded figures of a run and the bands a later run must stay within.
#[derive(Clone, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Recording {
    pub mode: String,
    pub bands: Bands,
    /// Model → figure → value.
    pub rows: BTreeMap<String, BTreeMap<Figure, f64>>,
}

/// A figure may move by `max(absolute, relative · |recorded|)` (percentage points).
#[derive(Clone, Copy, Debug, Deserialize, Serialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Bands {
    pub absolute: f64,
    pub relative: f64,
}

impl Bands {
    pub fn allowed(&self, recorded: f64) -> f64 {
        self.absolute.max(self.relative * recorded.abs())
    }
}

/// The banded figures of every row; refused (with every gap, one line each) unless each row has
/// results with all its banded figures, so that a recording never leaves a row unguarded.
pub fn record(
    spec: &RowsSpec,
    metrics: &[Metrics],
    mode: &str,
    bands: Bands,
) -> Result<Recording, Vec<String>> {
    let mut rows = BTreeMap::new();
    let mut gaps = Vec::new();
    for (row, m) in match_rows(spec, metrics) {
        let Some(m) = m else {
            gaps.push(format!("{}: no results for job `{}`", row.model, row.job));
            continue;
        };
        let mut figures = BTreeMap::new();
        for f in Figure::BANDED {
            match f.of(m) {
                Some(v) if v.is_finite() => {
                    figures.insert(f, v);
                }
                _ => gaps.push(format!("{}: {} missing", row.model, f.name())),
            }
        }
        rows.insert(row.model.clone(), figures);
    }
    if !gaps.is_empty() {
        return Err(gaps);
    }
    Ok(Recording {
        mode: mode.to_string(),
        bands,
        rows,
    })
}

/// Every recorded figure that a run misses or moves outside its band, one line each (empty: the
/// run is within its bands).
pub fn check_bands(recording: &Recording, spec: &RowsSpec, metrics: &[Metrics]) -> Vec<String> {
    let rows = match_rows(spec, metrics);
    let mut problems = Vec::new();
    for (row, _) in &rows {
        if !recording.rows.contains_key(&row.model) {
            problems.push(format!(
                "{}: a row without recorded figures (record them again)",
                row.model
            ));
        }
    }
    for (model, figures) in &recording.rows {
        let Some((row, m)) = rows.iter().find(|(r, _)| &r.model == model) else {
            problems.push(format!("{model}: recorded, but not a row of the rows file"));
            continue;
        };
        let Some(m) = m else {
            problems.push(format!("{model}: no results for job `{}`", row.job));
            continue;
        };
        for (&figure, &recorded) in figures {
            let allowed = recording.bands.allowed(recorded);
            match figure.of(m) {
                None => problems.push(format!("{model}: {} missing", figure.name())),
                // A NaN is outside every band.
                Some(v) if (v - recorded).abs().is_nan() || (v - recorded).abs() > allowed => {
                    problems.push(format!(
                    "{model}: {} = {v:.3}, recorded {recorded:.3}, outside the band ±{allowed:.3}",
                    figure.name()
                ))
                }
                Some(_) => {}
            }
        }
    }
    problems
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::metrics::Metrics;

    const ROWS: &str = r#"
[[row]]
model = "Torus (16)"
job = "torus"
ours = "the authors' layout"
paper = { joints = 242, rods = 44, n_q = 62, sim_time = "00:42", opt_time = "19:40", target_fit = 10.71, final_energy = 14.20, final_objective = 5.26 }

[[row]]
model = "Other"
job = "other/w=1"
ours = "ours"

[[unsupported]]
model = "Bat (8)"
why = "not published"

[[claim]]
statement = "the torus fits better than the other"
comparisons = [{ a = "Torus (16)", figure = "target_fit", op = "<", b = "Other" }]
"#;

    fn metrics(job: &str, fit: f64, energy: f64, objective: f64, opt_s: f64) -> Metrics {
        let mut m = Metrics::sample_for_tests(job, false);
        m.target_fit_percent = Some(fit);
        m.final_energy_percent = Some(energy);
        m.final_objective_percent = Some(objective);
        m.opt_time_s = Some(opt_s);
        m
    }

    #[test]
    fn clocks_read_and_print_like_the_paper() {
        assert_eq!(parse_clock("19:40"), Some(1180.0));
        assert_eq!(parse_clock("1:05:42"), Some(3942.0));
        assert_eq!(parse_clock("00:42"), Some(42.0));
        assert_eq!(parse_clock("x:10"), None);
        assert_eq!(clock(78.4), "01:18");
        assert_eq!(clock(3942.0), "1:05:42");
    }

    #[test]
    fn the_table_puts_our_row_above_the_papers_and_totals_the_time_ratio() {
        let spec: RowsSpec = toml::from_str(ROWS).unwrap();
        let all = [
            metrics("torus", 12.14, 17.51, 2.11, 78.0),
            metrics("other/w=1", 50.0, 90.0, 40.0, 10.0),
        ];
        let md = render_markdown(
            &spec,
            &all,
            &TableContext {
                mode: "full",
                command: "scripts/reproduce-table.sh",
                failed_jobs: &[],
            },
        );
        let ours = md
            .lines()
            .position(|l| l.starts_with("| Torus (16) | ours |"))
            .unwrap();
        let paper = md.lines().nth(ours + 1).unwrap();
        assert!(
            paper.starts_with("| | paper | 242 | 44 | 62 | 00:42 | 19:40 | 10.71 | 14.20 | 5.26 |"),
            "{paper}"
        );
        assert!(md.contains("| 01:18 | 12.14 | 17.51 | 2.11 |"), "{md}");
        // 1180 s against 78 s; the row without a paper row is not in the ratio.
        assert!(
            md.contains("| **all rows above** | **01:18** | **19:40** | **15.1×** |"),
            "{md}"
        );
        assert!(
            md.contains("* the torus fits better than the other: **holds**"),
            "{md}"
        );
        assert!(md.contains("* **Bat (8)**: not published"));
        // A row without results says so instead of inventing figures.
        let failed = ["other/w=1".to_string()];
        let ctx = TableContext {
            mode: "quick",
            command: "x",
            failed_jobs: &[],
        };
        let md = render_markdown(&spec, &all[..1], &ctx);
        assert!(md.contains("| Other | ours | no results |"), "{md}");
        assert!(md.contains("**not decided**"), "{md}");
        let md = render_markdown(
            &spec,
            &all[..1],
            &TableContext {
                failed_jobs: &failed,
                ..ctx
            },
        );
        assert!(
            md.contains("| Other | ours | failed (`other/w=1.status.json`) |"),
            "{md}"
        );
        // A comparison that fails: the claim does not hold.
        let worse = [
            metrics("torus", 60.0, 17.51, 2.11, 78.0),
            metrics("other/w=1", 50.0, 90.0, 40.0, 10.0),
        ];
        let md = render_markdown(&spec, &worse, &ctx);
        assert!(md.contains("the other: **does not hold**"), "{md}");
        assert!(spec.validate().is_ok());
        let mut bad = spec.clone();
        bad.claims[0].comparisons[0].b = "Nothing".into();
        assert!(bad.validate().unwrap_err().contains("names `Nothing`"));
        let mut twice = spec.clone();
        twice.rows[1].model = "Torus (16)".into();
        assert!(twice.validate().unwrap_err().contains("two rows"));
    }

    #[test]
    fn a_figure_outside_its_band_fails_the_check() {
        let spec: RowsSpec = toml::from_str(ROWS).unwrap();
        let bands = Bands {
            absolute: 1.0,
            relative: 0.05,
        };
        let run = [
            metrics("torus", 12.0, 17.0, 2.0, 1.0),
            metrics("other/w=1", 50.0, 90.0, 40.0, 1.0),
        ];
        let recording = record(&spec, &run, "quick", bands).unwrap();
        // Recording a run with a row missing or a figure missing is refused.
        let gaps = record(&spec, &run[..1], "quick", bands).unwrap_err();
        assert_eq!(gaps, ["Other: no results for job `other/w=1`"]);
        let mut no_fit = run.clone();
        no_fit[0].target_fit_percent = None;
        let gaps = record(&spec, &no_fit, "quick", bands).unwrap_err();
        assert_eq!(gaps, ["Torus (16): Tgt. Fit. (%) missing"]);
        assert_eq!(recording.rows["Torus (16)"][&Figure::FinalEnergy], 17.0);
        // The recording survives its TOML form.
        let text = toml::to_string(&recording).unwrap();
        let back: Recording = toml::from_str(&text).unwrap();
        assert_eq!(back, recording);
        assert!(check_bands(&back, &spec, &run).is_empty());
        // Within the band: 90 ± 4.5 (relative) and 2 ± 1 (absolute).
        let near = [
            metrics("torus", 12.9, 17.0, 2.9, 1.0),
            metrics("other/w=1", 50.0, 94.4, 40.0, 1.0),
        ];
        assert!(check_bands(&back, &spec, &near).is_empty());
        let off = [
            metrics("torus", 12.0, 17.0, 3.2, 1.0),
            metrics("other/w=1", 50.0, 94.6, f64::NAN, 1.0),
        ];
        let problems = check_bands(&back, &spec, &off);
        assert_eq!(problems.len(), 3, "{problems:?}");
        assert!(problems[0].starts_with("Other: Final En. (%) = 94.600, recorded 90.000"));
        assert!(problems[1].starts_with("Other: Final Obj. (%) = NaN"));
        assert!(problems[2].starts_with("Torus (16): Final Obj. (%) = 3.200, recorded 2.000"));
        // A job without results fails the check too, and so does a row never recorded.
        let problems = check_bands(&back, &spec, &run[..1]);
        assert_eq!(problems, ["Other: no results for job `other/w=1`"]);
        let mut partial = back.clone();
        partial.rows.remove("Other");
        let problems = check_bands(&partial, &spec, &run);
        assert_eq!(
            problems,
            ["Other: a row without recorded figures (record them again)"]
        );
    }
}
