//! Laser-cut SVG files: one per sheet and one of the assembled flat layout.
//!
//! Millimetres throughout: `width`/`height` carry the `mm` unit and the `viewBox` spans the same
//! numbers, so one user unit is one millimetre. Two Inkscape layers (`inkscape:groupmode =
//! "layer"`): `cut` holds the beam outlines and joint holes as unfilled hairline strokes (pure
//! red, the colour laser drivers map to cutting by convention), `engrave` holds the labels as
//! filled black text.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use super::atomic::write_atomic;
use super::escape_markup as escape;
use super::ExportError;
use crate::stages::cut::{CutLayout, CutPiece};

/// Stroke width of the cut paths: 0.025 mm, the "hairline" most laser drivers expect.
const HAIRLINE_MM: f64 = 0.025;

/// A closed path; coordinates carry six decimals (a nanometre), so that the DXF files beside
/// the SVGs equal them to 1e−6 mm.
fn path_data(loop_: &[[f64; 2]]) -> String {
    let mut d = String::with_capacity(loop_.len() * 20);
    for (i, p) in loop_.iter().enumerate() {
        let _ = write!(
            d,
            "{}{:.6},{:.6} ",
            if i == 0 { "M" } else { "L" },
            p[0],
            p[1]
        );
    }
    d.push('Z');
    d
}

/// One SVG document of `pieces` on a `size` (mm) canvas whose top-left corner is `origin`.
fn document(
    pieces: &[CutPiece],
    origin: [f64; 2],
    size: [f64; 2],
    title: &str,
    label_height: f64,
    family_colours: bool,
) -> String {
    let mut s = String::new();
    s.push_str("<?xml version=\"1.0\" encoding=\"UTF-8\" standalone=\"no\"?>\n");
    let _ = writeln!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" xmlns:inkscape=\"http://www.inkscape.org/namespaces/inkscape\" version=\"1.1\" width=\"{w:.6}mm\" height=\"{h:.6}mm\" viewBox=\"{x:.6} {y:.6} {w:.6} {h:.6}\">",
        w = size[0],
        h = size[1],
        x = origin[0],
        y = origin[1],
    );
    let _ = writeln!(s, "  <title>{}</title>", escape(title));
    let stroke = |p: &CutPiece| {
        if family_colours && p.family == 'B' {
            "#0000ff"
        } else {
            "#ff0000"
        }
    };
    let _ = writeln!(
        s,
        "  <g id=\"cut\" inkscape:groupmode=\"layer\" inkscape:label=\"cut\" fill=\"none\" stroke-width=\"{HAIRLINE_MM}\">"
    );
    for p in pieces {
        let _ = writeln!(
            s,
            "    <g id=\"beam-{r}\" stroke=\"{c}\">",
            r = p.rod,
            c = stroke(p)
        );
        for (k, l) in p.loops.iter().enumerate() {
            let _ = writeln!(
                s,
                "      <path id=\"beam-{r}-outline-{k}\" d=\"{d}\"/>",
                r = p.rod,
                d = path_data(l)
            );
        }
        for (c, j) in &p.holes {
            let _ = writeln!(
                s,
                "      <circle id=\"beam-{r}-hole-j{j}\" cx=\"{x:.6}\" cy=\"{y:.6}\" r=\"{rad:.6}\"/>",
                r = p.rod,
                x = c[0],
                y = c[1],
                rad = p.hole_radius
            );
        }
        s.push_str("    </g>\n");
    }
    s.push_str("  </g>\n");
    let _ = writeln!(
        s,
        "  <g id=\"engrave\" inkscape:groupmode=\"layer\" inkscape:label=\"engrave\" fill=\"#000000\" stroke=\"none\" font-family=\"sans-serif\" font-size=\"{label_height:.3}\" text-anchor=\"middle\">"
    );
    for p in pieces {
        for l in &p.labels {
            // Baseline shifted by ~0.35 em so the text is centred on its anchor.
            let _ = writeln!(
                s,
                "    <text transform=\"translate({x:.4},{y:.4}) rotate({a:.3})\" y=\"{dy:.3}\">{t}</text>",
                x = l.at[0],
                y = l.at[1],
                a = l.angle_deg,
                dy = 0.35 * label_height,
                t = escape(&l.text)
            );
        }
    }
    s.push_str("  </g>\n</svg>\n");
    s
}

/// The SVG of sheet `index` (0-based) of `layout`.
pub fn sheet_svg(layout: &CutLayout, index: usize, job: &str) -> String {
    let o = &layout.options;
    document(
        &layout.sheets[index],
        [0.0, 0.0],
        o.sheet,
        &format!(
            "{job}: laser-cut sheet {} of {} ({} × {} mm)",
            index + 1,
            layout.sheets.len(),
            o.sheet[0],
            o.sheet[1]
        ),
        o.label_height,
        false,
    )
}

/// The SVG of every piece in its place in the flat layout (family B in blue), for reference.
pub fn assembled_svg(layout: &CutLayout, job: &str) -> String {
    let o = &layout.options;
    let (lo, hi) = crate::geom::outline::bounding_box(
        layout
            .assembled
            .iter()
            .flat_map(|p| p.loops.iter().flatten().copied()),
    );
    let m = o.margin;
    document(
        &layout.assembled,
        [lo[0] - m, lo[1] - m],
        [hi[0] - lo[0] + 2.0 * m, hi[1] - lo[1] + 2.0 * m],
        &format!("{job}: assembled flat layout (family A red, family B blue)"),
        o.label_height,
        true,
    )
}

/// Writes `cut_sheet_NN.svg` for every sheet and `cut_layout.svg`; returns the file names.
pub fn write_cut_files(
    dir: &Path,
    layout: &CutLayout,
    job: &str,
) -> Result<Vec<PathBuf>, ExportError> {
    let mut files = Vec::with_capacity(layout.sheets.len() + 1);
    for k in 0..layout.sheets.len() {
        let name = PathBuf::from(format!("cut_sheet_{:02}.svg", k + 1));
        let path = dir.join(&name);
        write_atomic(&path, sheet_svg(layout, k, job).as_bytes())
            .map_err(ExportError::write(&path))?;
        files.push(name);
    }
    let name = PathBuf::from("cut_layout.svg");
    let path = dir.join(&name);
    write_atomic(&path, assembled_svg(layout, job).as_bytes())
        .map_err(ExportError::write(&path))?;
    files.push(name);
    Ok(files)
}
