//! `report.html`: one static page per job with its key numbers, plots and links to every
//! result file. No scripts and no external resources: it opens from the results folder.

use std::fmt::Write as _;

use super::metrics::Metrics;
use super::table::{html_escape, html_table};

/// A plot file of the results folder and its caption.
pub struct PlotRef<'a> {
    pub file: &'a str,
    pub caption: &'a str,
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #bbb;padding:4px 8px;text-align:right}\
th:first-child,td:first-child{text-align:left}figure{margin:1.5em 0}img{max-width:100%;border:1px solid #ddd}\
code{background:#f3f3f3;padding:1px 4px}";

/// The report page of a job.
pub fn report_html(
    m: &Metrics,
    description: Option<&str>,
    plots: &[PlotRef],
    files: &[String],
) -> String {
    let mut s = String::new();
    let name = html_escape(&m.job);
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{name}: cshell-batch report</title>\n<style>{STYLE}</style>\n</head>\n<body>\n<h1>{name}</h1>\n"
    );
    if let Some(d) = description {
        let _ = writeln!(s, "<p>{}</p>", html_escape(d));
    }
    let _ = writeln!(
        s,
        "<p>cshell-batch {}; lengths in {}; stresses in the unit of the material's Young's modulus. {} segments. Wall time {:.2} s on {} ({} logical cores, {} worker threads).</p>",
        html_escape(&m.tool_version),
        html_escape(&m.units),
        m.num_segments,
        m.wall_time_s,
        html_escape(&m.machine.cpu),
        m.machine.logical_cores,
        m.machine.threads
    );
    s.push_str("<h2>Key numbers</h2>\n");
    s.push_str(&html_table(std::slice::from_ref(m)));
    s.push_str("<p>n/a: not computed by this job's stages (the design optimisation gives Opt. Time, Tgt. Fit., Final En. and Final Obj.).</p>\n");
    if let Some(vm) = &m.von_mises {
        s.push_str("<h2>Von Mises stress</h2>\n<table>\n<tr><th>state</th><th>max</th><th>median</th><th>p90</th><th>p99</th></tr>\n");
        for (state, v) in vm {
            let _ = writeln!(
                s,
                "<tr><td>{}</td><td>{:.4}</td><td>{:.4}</td><td>{:.4}</td><td>{:.4}</td></tr>",
                html_escape(state),
                v.max,
                v.median,
                v.p90,
                v.p99
            );
        }
        s.push_str("</table>\n");
    }
    if let Some(d) = &m.target_deviation {
        let _ = writeln!(
            s,
            "<h2>Target deviation ({} state)</h2>\n<p>{} joints and {} centreline vertices; l0_T = {:.6} {}.</p>",
            html_escape(&d.state),
            d.joint_samples,
            d.centerline_samples,
            d.target_bbox_diagonal,
            html_escape(&m.units)
        );
        s.push_str("<table>\n<tr><th>samples</th><th>mean</th><th>median</th><th>std</th><th>min</th><th>max</th><th>p5</th><th>p95</th></tr>\n");
        for (label, st) in [
            (format!("all ({})", m.units), &d.absolute),
            ("all (% of l0_T)".to_string(), &d.percent),
            (format!("joints ({})", m.units), &d.joints_only),
        ] {
            let _ = writeln!(
                s,
                "<tr><td>{}</td><td>{:.4}</td><td>{:.4}</td><td>{:.4}</td><td>{:.4}</td><td>{:.4}</td><td>{:.4}</td><td>{:.4}</td></tr>",
                html_escape(&label),
                st.mean,
                st.median,
                st.std,
                st.min,
                st.max,
                st.p5,
                st.p95
            );
        }
        s.push_str("</table>\n");
    }
    if let Some(c) = &m.cut {
        let _ = writeln!(
            s,
            "<h2>Laser cutting</h2>\n<p>{} beams, {:.2} mm wide, on {} sheets of {} × {} mm.</p>",
            c.beams, c.beam_width_mm, c.sheets, c.sheet_mm[0], c.sheet_mm[1]
        );
    }
    if !plots.is_empty() {
        s.push_str("<h2>Plots</h2>\n");
        for p in plots {
            let f = html_escape(p.file);
            let _ = writeln!(
                s,
                "<figure><a href=\"{f}\"><img src=\"{f}\" alt=\"{c}\"></a><figcaption>{c}</figcaption></figure>",
                c = html_escape(p.caption)
            );
        }
    }
    s.push_str("<h2>Files</h2>\n<ul>\n");
    for f in files {
        let f = html_escape(f);
        let _ = writeln!(s, "<li><a href=\"{f}\"><code>{f}</code></a></li>");
    }
    s.push_str("</ul>\n</body>\n</html>\n");
    s
}
