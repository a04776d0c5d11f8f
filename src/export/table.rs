//! Metric tables in the shape of the paper's Table 1 (docs/design/MATH.md §11): one row per job, as
//! Markdown and CSV. A value no stage computed is "n/a" (empty in CSV), never invented.

use std::fmt::Write as _;

use super::metrics::Metrics;

/// One table column: Markdown header, CSV header, and the cell of a job.
struct Column {
    markdown: &'static str,
    csv: &'static str,
    value: fn(&Metrics) -> Option<Cell>,
}

/// A cell: its Markdown text and its CSV text (full precision).
struct Cell {
    text: String,
    raw: String,
}

fn int(v: usize) -> Option<Cell> {
    Some(Cell {
        text: v.to_string(),
        raw: v.to_string(),
    })
}

fn num(v: f64, decimals: usize) -> Cell {
    Cell {
        text: format!("{v:.decimals$}"),
        raw: format!("{v}"),
    }
}

/// `m:ss.ss` above a minute, else seconds, like the paper's `mm:ss` but readable for the
/// sub-second runs of this tool.
fn duration(s: f64) -> Cell {
    // Rounded to centiseconds first, so that 59.996 s reads 1:00.00, not 60.00 s.
    let centis = (s * 100.0).round();
    let text = if centis >= 6000.0 {
        let minutes = (centis / 6000.0).floor();
        format!(
            "{}:{:05.2}",
            minutes as u64,
            (centis - 6000.0 * minutes) / 100.0
        )
    } else {
        format!("{:.2} s", centis / 100.0)
    };
    Cell {
        text,
        raw: format!("{s}"),
    }
}

fn deployed_von_mises(m: &Metrics) -> Option<&super::metrics::StressMetrics> {
    m.von_mises.as_ref()?.get("deployed")
}

const COLUMNS: &[Column] = &[
    Column {
        markdown: "Model",
        csv: "model",
        value: |m| {
            Some(Cell {
                text: m.job.clone(),
                raw: m.job.clone(),
            })
        },
    },
    Column {
        markdown: "#J",
        csv: "num_joints",
        value: |m| int(m.num_joints),
    },
    Column {
        markdown: "#R",
        csv: "num_rods",
        value: |m| int(m.num_rods),
    },
    Column {
        markdown: "n_q",
        csv: "n_q",
        value: |m| m.n_q.and_then(int),
    },
    Column {
        markdown: "Sim. Time",
        csv: "sim_time_s",
        value: |m| m.sim_time_s.map(duration),
    },
    Column {
        markdown: "Opt. Time",
        csv: "opt_time_s",
        value: |m| m.opt_time_s.map(duration),
    },
    Column {
        markdown: "Tgt. Fit. (%)",
        csv: "target_fit_percent",
        value: |m| m.target_fit_percent.map(|v| num(v, 2)),
    },
    Column {
        markdown: "Final En. (%)",
        csv: "final_energy_percent",
        value: |m| m.final_energy_percent.map(|v| num(v, 2)),
    },
    Column {
        markdown: "Final Obj. (%)",
        csv: "final_objective_percent",
        value: |m| m.final_objective_percent.map(|v| num(v, 2)),
    },
    Column {
        markdown: "max σ_vM",
        csv: "von_mises_max",
        value: |m| deployed_von_mises(m).map(|s| num(s.max, 3)),
    },
    Column {
        markdown: "median σ_vM",
        csv: "von_mises_median",
        value: |m| deployed_von_mises(m).map(|s| num(s.median, 3)),
    },
    Column {
        markdown: "μ",
        csv: "stiffness_mu",
        value: |m| {
            m.stiffness.as_ref().map(|k| Cell {
                text: format!("{:.4e}", k.mu),
                raw: format!("{}", k.mu),
            })
        },
    },
    Column {
        markdown: "Tgt. dev. mean (%)",
        csv: "target_deviation_mean_percent",
        value: |m| m.target_deviation.as_ref().map(|d| num(d.percent.mean, 3)),
    },
    Column {
        markdown: "Tgt. dev. max (%)",
        csv: "target_deviation_max_percent",
        value: |m| m.target_deviation.as_ref().map(|d| num(d.percent.max, 3)),
    },
];

/// The swept keys of any of `rows`, sorted: one column each after the model's name.
fn swept_keys(rows: &[Metrics]) -> Vec<&str> {
    let keys: std::collections::BTreeSet<&str> = rows
        .iter()
        .filter_map(|m| m.sweep.as_ref())
        .flat_map(|s| s.values.keys().map(String::as_str))
        .collect();
    keys.into_iter().collect()
}

/// A swept value as a cell: strings without quotes, anything else as JSON.
fn swept_cell(m: &Metrics, key: &str) -> Option<String> {
    let v = m.sweep.as_ref()?.values.get(key)?;
    Some(match v {
        serde_json::Value::String(s) => s.clone(),
        other => other.to_string(),
    })
}

/// The cells of one row: the model, the swept values, then the fixed columns.
fn row_cells<'a>(
    m: &'a Metrics,
    swept: &'a [&str],
    text: impl Fn(Option<Cell>) -> String + 'a,
    missing: &'a str,
) -> impl Iterator<Item = String> + 'a {
    let model = std::iter::once(text((COLUMNS[0].value)(m)));
    let values = swept
        .iter()
        .map(move |k| swept_cell(m, k).unwrap_or_else(|| missing.to_string()));
    let rest = COLUMNS[1..].iter().map(move |c| text((c.value)(m)));
    model.chain(values).chain(rest)
}

/// The table of `rows` as Markdown (with a header row and the alignment row); the keys a
/// sweep varied are columns after the model's name.
pub fn markdown_table(rows: &[Metrics]) -> String {
    let swept = swept_keys(rows);
    let mut s = String::new();
    let header: Vec<&str> = std::iter::once(COLUMNS[0].markdown)
        .chain(swept.iter().copied())
        .chain(COLUMNS[1..].iter().map(|c| c.markdown))
        .collect();
    let _ = writeln!(s, "| {} |", header.join(" | "));
    let align: Vec<&str> = (0..header.len())
        .map(|i| if i == 0 { "---" } else { "---:" })
        .collect();
    let _ = writeln!(s, "|{}|", align.join("|"));
    for m in rows {
        let cells: Vec<String> = row_cells(
            m,
            &swept,
            |c| c.map_or_else(|| "n/a".to_string(), |v| v.text),
            "n/a",
        )
        .map(|t| t.replace('|', "\\|"))
        .collect();
        let _ = writeln!(s, "| {} |", cells.join(" | "));
    }
    s
}

use super::escape_markup as html_escape;

/// The table of `rows` as an HTML `<table>`.
pub fn html_table(rows: &[Metrics]) -> String {
    let mut s = String::from("<table>\n<tr>");
    for c in COLUMNS {
        let _ = write!(s, "<th>{}</th>", html_escape(c.markdown));
    }
    s.push_str("</tr>\n");
    for m in rows {
        s.push_str("<tr>");
        for c in COLUMNS {
            let text = (c.value)(m).map_or_else(|| "n/a".to_string(), |v| v.text);
            let _ = write!(s, "<td>{}</td>", html_escape(&text));
        }
        s.push_str("</tr>\n");
    }
    s.push_str("</table>\n");
    s
}

fn csv_field(v: &str) -> String {
    if v.contains([',', '"', '\n']) {
        format!("\"{}\"", v.replace('"', "\"\""))
    } else {
        v.to_string()
    }
}

/// The table of `rows` as CSV; a value not computed is an empty field.
pub fn csv_table(rows: &[Metrics]) -> String {
    let swept = swept_keys(rows);
    let mut s = String::new();
    let header: Vec<String> = std::iter::once(COLUMNS[0].csv)
        .chain(swept.iter().copied())
        .chain(COLUMNS[1..].iter().map(|c| c.csv))
        .map(csv_field)
        .collect();
    let _ = writeln!(s, "{}", header.join(","));
    for m in rows {
        let cells: Vec<String> =
            row_cells(m, &swept, |c| c.map_or_else(String::new, |v| v.raw), "")
                .map(|t| csv_field(&t))
                .collect();
        let _ = writeln!(s, "{}", cells.join(","));
    }
    s
}

/// A titled table of a job's details, rendered by `metrics.md` and `report.html` alike.
pub struct DetailTable {
    pub title: String,
    /// A sentence under the title.
    pub note: Option<String>,
    pub header: Vec<&'static str>,
    pub rows: Vec<Vec<String>>,
}

/// The optimised design deployed again from flat: guided as the optimiser's protocol pulls it
/// (`redeployed.json`) and opened freely (`free_redeployed.json`), beside the optimiser's state.
fn redeployment_table(o: &super::metrics::OptimisationMetrics) -> DetailTable {
    let f3 = |v: f64| format!("{v:.3}");
    let mut rows = vec![
        vec![
            "optimiser's state (the outputs)".to_string(),
            f3(o.final_energy),
            "0".to_string(),
            "0".to_string(),
            "–".to_string(),
        ],
        vec![
            "guided: popped onto the target, settled".to_string(),
            f3(o.redeployed_energy),
            f3(o.redeployment_difference_percent),
            f3(o.redeployment_mean_difference_percent),
            "–".to_string(),
        ],
    ];
    let note = match &o.free_opening {
        Some(free) => {
            rows.push(vec![
                "free opening (no pull)".to_string(),
                f3(free.energy),
                f3(free.difference_percent),
                f3(free.mean_difference_percent),
                match (
                    free.target_deviation_mean_percent,
                    free.target_deviation_max_percent,
                ) {
                    (Some(mean), Some(max)) => format!("{mean:.3} / {max:.3}"),
                    _ => "–".to_string(),
                },
            ]);
            if free.optimised_branch {
                "An unguided opening reaches the optimised shape (joints within 1 % of the bounding box).".to_string()
            } else {
                format!(
                    "An unguided opening reaches another equilibrium (energy {:.3} against the optimiser's {:.3}), {:.2} % of the bounding box away: build the optimised shape with a pull onto the target (formwork, ties) or expect the free one.",
                    free.energy, o.final_energy, free.difference_percent
                )
            }
        }
        None => "Pinned deployment: the re-deployment opens without attraction.".to_string(),
    };
    DetailTable {
        title: "The optimised design deployed again from flat".to_string(),
        note: Some(note),
        header: vec![
            "state",
            "elastic energy",
            "largest joint distance (% of bbox)",
            "mean joint distance (% of bbox)",
            "target deviation mean / max (%)",
        ],
        rows,
    }
}

/// The detail tables of a job: von Mises stress per state, target deviation statistics, the
/// optimised design's re-deployments, the laser cutting summary and the stage times.
pub fn detail_tables(m: &Metrics) -> Vec<DetailTable> {
    let f4 = |v: f64| format!("{v:.4}");
    let mut tables = Vec::new();
    if let Some(vm) = &m.von_mises {
        tables.push(DetailTable {
            title: "Von Mises stress".to_string(),
            note: None,
            header: vec!["state", "max", "median", "p90", "p99"],
            rows: vm
                .iter()
                .map(|(state, v)| {
                    vec![state.clone(), f4(v.max), f4(v.median), f4(v.p90), f4(v.p99)]
                })
                .collect(),
        });
    }
    if let Some(f) = &m.flatten {
        tables.push(DetailTable {
            title: "Flatten (planarisation)".to_string(),
            note: Some(format!(
                "{} topology, grid {} × {}, {} weights: {} after {} iterations ({} evaluations) in {:.2} s; smallest constraint {:.3e} ({}); ᾱ_t = {:.4} rad.",
                f.topology,
                f.grid[0],
                f.grid[1],
                f.weights,
                f.status,
                f.iterations,
                f.evaluations,
                f.wall_time_s,
                f.min_constraint,
                if f.constraints_satisfied { "all satisfied" } else { "violated" },
                f.target_angle
            )),
            header: vec!["", "start", "end"],
            rows: vec![
                vec![
                    "mean segment-length error (%)".to_string(),
                    f4(f.initial_length_error_percent),
                    f4(f.final_length_error_percent),
                ],
                vec![
                    "E_eq".to_string(),
                    format!("{:.4e}", f.initial_equilibrium),
                    format!("{:.4e}", f.final_equilibrium),
                ],
                vec![
                    "residual force ‖r‖".to_string(),
                    format!("{:.4e}", f.initial_residual_force),
                    format!("{:.4e}", f.final_residual_force),
                ],
                vec![
                    "objective".to_string(),
                    format!("{:.4e}", f.initial_objective),
                    format!("{:.4e}", f.final_objective),
                ],
            ],
        });
    }
    for d in m.initial_target_deviation.iter().chain(&m.target_deviation) {
        let row = |name: String, st: &super::metrics::DeviationStats| {
            let mut r = vec![name];
            r.extend([st.mean, st.median, st.std, st.min, st.max, st.p5, st.p95].map(f4));
            r
        };
        tables.push(DetailTable {
            title: format!("Target deviation ({} state)", d.state),
            note: Some(format!(
                "{} joints and {} centreline vertices; l0_T (target bounding-box diagonal) = {:.6} {}.",
                d.joint_samples, d.centerline_samples, d.target_bbox_diagonal, m.units
            )),
            header: vec!["samples", "mean", "median", "std", "min", "max", "p5", "p95"],
            rows: vec![
                row(format!("all ({})", m.units), &d.absolute),
                row("all (% of l0_T)".to_string(), &d.percent),
                row(format!("joints ({})", m.units), &d.joints_only),
            ],
        });
    }
    if let Some(o) = &m.optimisation {
        tables.push(redeployment_table(o));
    }
    if let Some(c) = &m.cut {
        tables.push(DetailTable {
            title: "Laser cutting".to_string(),
            note: Some(format!(
                "{} beam{} ({:.2} mm wide) on {} sheet{} of {} × {} mm.",
                c.beams,
                if c.beams == 1 { "" } else { "s" },
                c.beam_width_mm,
                c.sheets,
                if c.sheets == 1 { "" } else { "s" },
                c.sheet_mm[0],
                c.sheet_mm[1]
            )),
            header: vec!["file"],
            rows: c.files.iter().map(|f| vec![f.clone()]).collect(),
        });
    }
    tables.push(stage_time_table(m));
    tables
}

/// The stages in the order they ran, a composite stage's parts under it (with the rest of its
/// time as its own row, so that the parts add up to it), then the stages' sum, the time outside
/// them and the job's wall time: every column adds up.
fn stage_time_table(m: &Metrics) -> DetailTable {
    let f4 = |v: f64| format!("{v:.4}");
    let mut stages: Vec<_> = m.stages.iter().collect();
    stages.sort_by(|a, b| a.1.started_s.total_cmp(&b.1.started_s));
    let mut rows = Vec::new();
    let mut sum = 0.0;
    for (stage, t) in &stages {
        sum += t.wall_time_s;
        rows.push(vec![stage.to_string(), f4(t.wall_time_s)]);
        if t.parts.is_empty() {
            continue;
        }
        let mut parts_sum = 0.0;
        for part in &t.parts {
            parts_sum += part.wall_time_s;
            rows.push(vec![format!("  · {}", part.name), f4(part.wall_time_s)]);
        }
        rows.push(vec![
            format!("  · the rest of {stage} (building the optimised design, writing its files)"),
            f4((t.wall_time_s - parts_sum).max(0.0)),
        ]);
    }
    rows.push(vec!["all stages".to_string(), f4(sum)]);
    rows.push(vec![
        "outside the stages (reading the job, writing the records and this report)".to_string(),
        f4((m.wall_time_s - sum).max(0.0)),
    ]);
    rows.push(vec!["the job's wall time".to_string(), f4(m.wall_time_s)]);
    let sim_time = m.sim_time_s.map(|t| {
        format!(
            " Sim. Time ({} s) is the initial deployment's continuation alone (its opening steps \
             and final solve), without its set-up and flat pre-solve; Opt. Time is the optimisation.",
            f4(t)
        )
    });
    DetailTable {
        title: "Stage times".to_string(),
        note: Some(format!(
            "Wall times in the order the stages ran; a stage's parts (·) add up to it.{}",
            sim_time.unwrap_or_default()
        )),
        header: vec!["stage", "wall time (s)"],
        rows,
    }
}

/// The sentence on units and missing values under a job's Table-1 row.
pub fn units_note(m: &Metrics) -> String {
    format!(
        "Lengths in {}; stresses in the unit of the material's Young's modulus. n/a: not computed by this job's stages (the design optimisation gives Opt. Time, Tgt. Fit., Final En. and Final Obj.). \
         In plain words: #J, #R = joints and rods (beams); n_q = the design variables the optimiser changes (joint positions, curve offsets, after any symmetry); \
         Sim. Time = the wall time of the initial design's deployment, Opt. Time = of the whole optimisation; \
         Tgt. Fit. = the largest distance of the deployed beams to the target surface after optimising, in % of that distance before; \
         Final En. = the deployed elastic energy after optimising, in % of before; Final Obj. = the optimiser's objective J after, in % of before (lower is better for all three); \
         μ = the deployed shell's stiffness against its softest deformation, the smallest eigenvalue of H v = μ M v (H the energy Hessian, M the beams' lumped mass at unit density), in the Young's modulus unit per squared length unit ({}: the squared angular frequency of that mode; larger is stiffer); \
         σ_vM = von Mises stress; Tgt. dev. = distance of the deployed beams to the target surface, mean and largest, in % of the target's bounding-box diagonal.",
        m.units,
        format_args!("here per {}²", m.units)
    )
}

/// The sentence on where the job ran.
pub fn machine_note(m: &Metrics) -> String {
    format!(
        "{} segments; {} wall time in all, on {} ({} logical cores, {} worker threads in the pool).",
        m.num_segments,
        duration(m.wall_time_s).text,
        m.machine.cpu,
        m.machine.logical_cores,
        m.machine.threads
    )
}

/// A job's `metrics.md`: its Table-1 row, then the details behind it.
pub fn job_report_markdown(m: &Metrics) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# {}\n", m.job);
    s.push_str(&markdown_table(std::slice::from_ref(m)));
    let _ = writeln!(s, "\n{}\n\n{}\n", units_note(m), machine_note(m));
    for t in detail_tables(m) {
        let _ = writeln!(s, "## {}\n", t.title);
        if let Some(note) = &t.note {
            let _ = writeln!(s, "{note}\n");
        }
        let _ = writeln!(s, "| {} |", t.header.join(" | "));
        let align: Vec<&str> = (0..t.header.len())
            .map(|i| if i == 0 { "---" } else { "---:" })
            .collect();
        let _ = writeln!(s, "|{}|", align.join("|"));
        for r in &t.rows {
            let _ = writeln!(s, "| {} |", r.join(" | "));
        }
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn metrics(name: &str, deployed: bool) -> Metrics {
        Metrics::sample_for_tests(name, deployed)
    }

    #[test]
    fn columns_and_missing_values() {
        let rows = [metrics("dome, v2", true), metrics("flat-only", false)];
        let md = markdown_table(&rows);
        let lines: Vec<&str> = md.lines().collect();
        assert_eq!(
            lines[0],
            "| Model | #J | #R | n_q | Sim. Time | Opt. Time | Tgt. Fit. (%) | Final En. (%) | Final Obj. (%) | max σ_vM | median σ_vM | μ | Tgt. dev. mean (%) | Tgt. dev. max (%) |"
        );
        assert_eq!(
            lines[2],
            "| dome, v2 | 56 | 16 | 304 | 1:15.50 | n/a | n/a | n/a | n/a | 16.170 | 7.600 | 8.9521e-6 | 20.000 | 30.000 |"
        );
        assert_eq!(lines[3].matches("n/a").count(), 11);
        let csv = csv_table(&rows);
        let lines: Vec<&str> = csv.lines().collect();
        assert_eq!(lines[0].split(',').count(), COLUMNS.len());
        assert_eq!(
            lines[1],
            "\"dome, v2\",56,16,304,75.5,,,,,16.17,7.6,0.000008952065,20,30"
        );
        assert_eq!(lines[2], "flat-only,56,16,,,,,,,,,,,");
        let report = job_report_markdown(&rows[0]);
        assert!(report.contains("## Target deviation (deployed state)"));
        assert!(report.contains("| deployed | 16.1700 |"));
    }
}
