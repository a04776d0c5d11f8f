//! `report.html`: one page per job with its key numbers, the design views, plots and links to
//! every result file. No external resources: it opens from the results folder, offline; the
//! only scripts are the interactive 3D view's, which the folder carries (`viewer/`).

use std::fmt::Write as _;

use super::escape_markup as html_escape;
use super::metrics::Metrics;
use super::table::{detail_tables, html_table, machine_note, units_note};
use super::viewer::{viewer_section, VIEWER_STYLE};

/// A plot file of the results folder and its caption.
pub struct PlotRef<'a> {
    pub file: &'a str,
    pub caption: &'a str,
}

/// The report's design section: the static views and, when written, the interactive view of
/// the `.glb` models.
pub struct DesignSection<'a> {
    pub views: &'a [PlotRef<'a>],
    pub viewer_models: Option<&'a [String]>,
}

const STYLE: &str = "body{font-family:sans-serif;max-width:1100px;margin:2em auto;padding:0 1em;color:#222}\
table{border-collapse:collapse;margin:1em 0}th,td{border:1px solid #bbb;padding:4px 8px;text-align:right}\
th:first-child,td:first-child{text-align:left}figure{margin:1.5em 0}img{max-width:100%;border:1px solid #ddd}\
code{background:#f3f3f3;padding:1px 4px}";

/// The report page of a job.
pub fn report_html(
    m: &Metrics,
    description: Option<&str>,
    design: &DesignSection,
    plots: &[PlotRef],
    files: &[String],
) -> String {
    let mut s = String::new();
    let name = html_escape(&m.job);
    let _ = write!(
        s,
        "<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n<title>{name}: cshell-batch report</title>\n<style>{STYLE}{VIEWER_STYLE}</style>\n</head>\n<body>\n<h1>{name}</h1>\n"
    );
    if let Some(d) = description {
        let _ = writeln!(s, "<p>{}</p>", html_escape(d));
    }
    let _ = writeln!(
        s,
        "<p>cshell-batch {}. {}</p>",
        html_escape(&m.tool_version),
        html_escape(&machine_note(m))
    );
    if !m.warnings.is_empty() {
        s.push_str("<h2>Warnings</h2>\n<p>The job finished with warnings:</p>\n<ul>\n");
        for w in &m.warnings {
            let _ = writeln!(s, "<li>{}</li>", html_escape(w));
        }
        s.push_str("</ul>\n");
    }
    s.push_str("<h2>Key numbers</h2>\n");
    s.push_str(&html_table(std::slice::from_ref(m)));
    let _ = writeln!(s, "<p>{}</p>", html_escape(&units_note(m)));
    if !design.views.is_empty() || design.viewer_models.is_some() {
        s.push_str("<h2>The design</h2>\n");
        figures(&mut s, design.views);
        if let Some(models) = design.viewer_models {
            s.push_str(&viewer_section(models));
        }
    }
    for t in detail_tables(m) {
        let _ = writeln!(s, "<h2>{}</h2>", html_escape(&t.title));
        if let Some(note) = &t.note {
            let _ = writeln!(s, "<p>{}</p>", html_escape(note));
        }
        s.push_str("<table>\n<tr>");
        for h in &t.header {
            let _ = write!(s, "<th>{}</th>", html_escape(h));
        }
        s.push_str("</tr>\n");
        for r in &t.rows {
            s.push_str("<tr>");
            for c in r {
                let _ = write!(s, "<td>{}</td>", html_escape(c));
            }
            s.push_str("</tr>\n");
        }
        s.push_str("</table>\n");
    }
    if let Some(c) = &m.cut {
        // Thumbnails of what goes to the laser cutter, each a link to its SVG.
        s.push_str("<h2>Cut sheets</h2>\n<div>\n");
        for f in c.files.iter().filter(|f| f.ends_with(".svg")) {
            let f = html_escape(f);
            let _ = writeln!(
                s,
                "<figure style=\"display:inline-block;margin:0.5em\"><a href=\"{f}\"><img src=\"{f}\" alt=\"{f}\" style=\"width:260px\"></a><figcaption><code>{f}</code></figcaption></figure>"
            );
        }
        s.push_str("</div>\n");
    }
    if !plots.is_empty() {
        s.push_str("<h2>Plots</h2>\n");
        figures(&mut s, plots);
    }
    s.push_str("<h2>Files</h2>\n<ul>\n");
    for f in files {
        let f = html_escape(f);
        let _ = writeln!(s, "<li><a href=\"{f}\"><code>{f}</code></a></li>");
    }
    s.push_str("</ul>\n</body>\n</html>\n");
    s
}

/// Each image with a link to its file and its caption.
fn figures(s: &mut String, images: &[PlotRef]) {
    for p in images {
        let f = html_escape(p.file);
        let _ = writeln!(
            s,
            "<figure><a href=\"{f}\"><img src=\"{f}\" alt=\"{c}\"></a><figcaption>{c}</figcaption></figure>",
            c = html_escape(p.caption)
        );
    }
}
