//! Static views of a C-shell as SVG: its beams' centrelines drawn in parallel projection (top,
//! front, oblique), coloured by a per-vertex value with a colour bar or by family, optionally
//! over the faintly filled target surface and with joint markers. A figure is a grid of panels;
//! panels of one frame group share their scale and centre, so that two states compare directly.
//!
//! Drawn by hand rather than with the plotting library: what a view needs is depth-sorted,
//! per-edge coloured polylines in an equal-aspect frame, which plotters' charts do not offer.

use std::fmt::Write as _;

use super::colour::{hex, ColourScale, Rgb, FAMILY_COLOURS, JOINT_COLOUR};
use super::escape_markup;
use crate::geom::mesh::TriMesh;

/// A parallel projection.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Projection {
    /// From above: x to the right, y up.
    Top,
    /// From the front (−y): x to the right, z up.
    Front,
    /// From 35° azimuth and 30° elevation.
    Oblique,
}

impl Projection {
    pub fn name(self) -> &'static str {
        match self {
            Projection::Top => "top",
            Projection::Front => "front",
            Projection::Oblique => "oblique",
        }
    }

    /// (screen x, screen y up, depth: larger is farther from the viewer).
    fn project(self, p: [f64; 3]) -> [f64; 3] {
        let (azimuth, elevation) = match self {
            Projection::Top => (0.0f64, 90.0f64),
            Projection::Front => (0.0, 0.0),
            Projection::Oblique => (35.0, 30.0),
        };
        let (sa, ca) = azimuth.to_radians().sin_cos();
        let (se, ce) = elevation.to_radians().sin_cos();
        let x1 = p[0] * ca - p[1] * sa;
        let y1 = p[0] * sa + p[1] * ca;
        [x1, p[2] * ce + y1 * se, y1 * ce - p[2] * se]
    }
}

/// How the beams of a scene are coloured.
#[derive(Clone, Debug, PartialEq)]
pub enum BeamColouring {
    /// One value per centreline vertex of every polyline, through the figure's colour scale.
    Values(Vec<Vec<f64>>),
    /// The family (0 = A, 1 = B) of every polyline.
    Families(Vec<u8>),
}

/// What one panel shows: beam centrelines, joints and a surface.
#[derive(Clone, Debug)]
pub struct Scene<'a> {
    /// Centreline vertices of every beam segment.
    pub polylines: Vec<Vec<[f64; 3]>>,
    pub colouring: BeamColouring,
    /// Joint positions, drawn as markers (empty: none).
    pub joints: Vec<[f64; 3]>,
    /// Drawn filled under the beams with `surface_opacity`.
    pub surface: Option<&'a TriMesh>,
    pub surface_opacity: f64,
}

/// One panel of a figure.
#[derive(Clone, Debug)]
pub struct Panel<'a> {
    pub caption: String,
    pub scene: &'a Scene<'a>,
    pub projection: Projection,
    /// Panels with the same frame group share scale and centre.
    pub frame: usize,
    /// The scene turned over (half a turn about the x axis) before it is projected: a shell
    /// computed as a bowl is drawn standing on its rim ([`stands_turned_over`]).
    pub turned_over: bool,
}

impl Panel<'_> {
    /// A point of the scene on the screen: (x, y up, depth).
    fn project(&self, p: [f64; 3]) -> [f64; 3] {
        let p = if self.turned_over {
            [p[0], -p[1], -p[2]]
        } else {
            p
        };
        self.projection.project(p)
    }
}

/// Whether a state with z up stands upside down, as a bowl: all round, its rim (the points in
/// the outer fifth of the horizontal distance from the centroid) lies above its middle (the
/// inner half) by a tenth of its height, in at least six of eight sectors around the centroid.
/// A C-shell's deployment may buckle either way, and a dome stands on its rim; a saddle, whose
/// rim rises on two sides only, or a level state is left as it is.
pub fn stands_turned_over(points: &[[f64; 3]]) -> bool {
    const SECTORS: usize = 8;
    if points.is_empty() {
        return false;
    }
    let n = points.len() as f64;
    let (cx, cy) = points
        .iter()
        .fold((0.0, 0.0), |(x, y), p| (x + p[0] / n, y + p[1] / n));
    let radius = |p: &[f64; 3]| (p[0] - cx).hypot(p[1] - cy);
    let r_max = points.iter().map(radius).fold(0.0, f64::max);
    let (z_lo, z_hi) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p[2]), hi.max(p[2]))
        });
    let (middle_sum, middle_count) = points
        .iter()
        .filter(|p| radius(p) <= 0.5 * r_max)
        .fold((0.0, 0usize), |(s, c), p| (s + p[2], c + 1));
    if middle_count == 0 || r_max == 0.0 {
        return false;
    }
    let middle = middle_sum / middle_count as f64;
    let mut rim = [(0.0, 0usize); SECTORS];
    for p in points.iter().filter(|p| radius(p) >= 0.8 * r_max) {
        let angle = (p[1] - cy).atan2(p[0] - cx) + std::f64::consts::PI;
        let sector = ((angle / std::f64::consts::TAU * SECTORS as f64) as usize).min(SECTORS - 1);
        rim[sector].0 += p[2];
        rim[sector].1 += 1;
    }
    let raised = rim
        .iter()
        .filter(|(sum, count)| *count > 0 && sum / *count as f64 - middle > 0.1 * (z_hi - z_lo))
        .count();
    raised >= SECTORS * 3 / 4
}

/// What the figure's legend explains.
#[derive(Clone, Debug, PartialEq)]
pub enum Legend {
    /// A colour bar of the scale, which colours every `Values` scene.
    Scale(ColourScale),
    /// The two family colours.
    Families,
}

/// A grid of panels, row by row, with a title and a legend on the right.
#[derive(Clone, Debug)]
pub struct Figure<'a> {
    pub title: String,
    pub rows: Vec<Vec<Panel<'a>>>,
    pub legend: Legend,
}

const PANEL_W: f64 = 380.0;
const PANEL_H: f64 = 300.0;
const MARGIN: f64 = 14.0;
const TITLE_H: f64 = 34.0;
const CAPTION_H: f64 = 20.0;
const LEGEND_W: f64 = 130.0;
const LINE_WIDTH: f64 = 1.8;
const JOINT_RADIUS: f64 = 2.4;
/// Colour levels per scale: consecutive edges of one level are drawn as one polyline.
const LEVELS: f64 = 64.0;

/// The figure as a standalone SVG document.
pub fn figure_svg(fig: &Figure) -> String {
    let columns = fig.rows.iter().map(Vec::len).max().unwrap_or(0).max(1);
    let width = MARGIN * 2.0 + columns as f64 * PANEL_W + LEGEND_W;
    let height = TITLE_H + fig.rows.len() as f64 * (PANEL_H + CAPTION_H) + MARGIN;
    let frames = frame_boxes(fig);
    let mut s = String::new();
    let _ = writeln!(
        s,
        "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{width:.0}\" height=\"{height:.0}\" viewBox=\"0 0 {width:.0} {height:.0}\" font-family=\"sans-serif\">"
    );
    let _ = writeln!(
        s,
        "<rect width=\"100%\" height=\"100%\" fill=\"white\"/>\n<text x=\"{MARGIN}\" y=\"22\" font-size=\"16\">{}</text>",
        escape_markup(&fig.title)
    );
    for (r, row) in fig.rows.iter().enumerate() {
        for (c, panel) in row.iter().enumerate() {
            let x0 = MARGIN + c as f64 * PANEL_W;
            let y0 = TITLE_H + r as f64 * (PANEL_H + CAPTION_H);
            let frame = frames
                .iter()
                .find(|f| f.0 == (panel.frame, panel.projection))
                .map(|f| f.1)
                .unwrap_or_default();
            draw_panel(&mut s, panel, &fig.legend, frame, x0, y0);
        }
    }
    draw_legend(
        &mut s,
        &fig.legend,
        MARGIN + columns as f64 * PANEL_W + 10.0,
        TITLE_H,
    );
    s.push_str("</svg>\n");
    s
}

/// Screen-space box of a frame group: centre and scale (pixels per length unit).
#[derive(Clone, Copy, Debug, Default)]
struct Frame {
    cx: f64,
    cy: f64,
    scale: f64,
}

fn frame_boxes(fig: &Figure) -> Vec<((usize, Projection), Frame)> {
    let mut boxes: Vec<((usize, Projection), [f64; 4])> = Vec::new();
    for panel in fig.rows.iter().flatten() {
        let key = (panel.frame, panel.projection);
        let idx = match boxes.iter().position(|b| b.0 == key) {
            Some(i) => i,
            None => {
                boxes.push((
                    key,
                    [
                        f64::INFINITY,
                        f64::INFINITY,
                        f64::NEG_INFINITY,
                        f64::NEG_INFINITY,
                    ],
                ));
                boxes.len() - 1
            }
        };
        let b = &mut boxes[idx].1;
        let scene = panel.scene;
        let surface_points = scene.surface.into_iter().flat_map(TriMesh::vertex_arrays);
        for p in scene
            .polylines
            .iter()
            .flatten()
            .copied()
            .chain(scene.joints.iter().copied())
            .chain(surface_points)
        {
            let q = panel.project(p);
            if q[0].is_finite() && q[1].is_finite() {
                b[0] = b[0].min(q[0]);
                b[1] = b[1].min(q[1]);
                b[2] = b[2].max(q[0]);
                b[3] = b[3].max(q[1]);
            }
        }
    }
    let (w, h) = (PANEL_W - 2.0 * MARGIN, PANEL_H - 2.0 * MARGIN);
    boxes
        .into_iter()
        .map(|(key, b)| {
            let frame = if b[0] > b[2] {
                Frame {
                    cx: 0.0,
                    cy: 0.0,
                    scale: 1.0,
                }
            } else {
                let (dx, dy) = ((b[2] - b[0]).max(1e-12), (b[3] - b[1]).max(1e-12));
                Frame {
                    cx: 0.5 * (b[0] + b[2]),
                    cy: 0.5 * (b[1] + b[3]),
                    scale: (w / dx).min(h / dy),
                }
            };
            (key, frame)
        })
        .collect()
}

fn draw_panel(s: &mut String, panel: &Panel, legend: &Legend, frame: Frame, x0: f64, y0: f64) {
    let to_screen = |q: [f64; 3]| {
        (
            x0 + 0.5 * PANEL_W + (q[0] - frame.cx) * frame.scale,
            y0 + 0.5 * PANEL_H - (q[1] - frame.cy) * frame.scale,
        )
    };
    let _ = writeln!(
        s,
        "<g><rect x=\"{x0:.1}\" y=\"{y0:.1}\" width=\"{PANEL_W}\" height=\"{PANEL_H}\" fill=\"none\" stroke=\"#ddd\"/>"
    );
    let scene = panel.scene;
    if let Some(mesh) = scene.surface {
        // One path of consistently oriented triangles: with the non-zero rule their union is
        // filled once, so overlapping layers of the surface do not darken it.
        let mut d = String::new();
        for f in mesh.faces() {
            let mut pts = f.map(|i| {
                let v = mesh.vertices()[i];
                to_screen(panel.project([v.x, v.y, v.z]))
            });
            let area = (pts[1].0 - pts[0].0) * (pts[2].1 - pts[0].1)
                - (pts[2].0 - pts[0].0) * (pts[1].1 - pts[0].1);
            if !area.is_finite() || area.abs() < 1e-9 {
                continue;
            }
            if area < 0.0 {
                pts.swap(1, 2);
            }
            let _ = write!(
                d,
                "M{:.1} {:.1}L{:.1} {:.1}L{:.1} {:.1}Z",
                pts[0].0, pts[0].1, pts[1].0, pts[1].1, pts[2].0, pts[2].1
            );
        }
        let _ = writeln!(
            s,
            "<path d=\"{d}\" fill=\"#7f9cc0\" fill-opacity=\"{:.2}\" fill-rule=\"nonzero\"/>",
            scene.surface_opacity
        );
    }
    // Runs of consecutive edges of one colour, drawn far to near.
    let mut runs: Vec<Run> = Vec::new();
    for (k, line) in scene.polylines.iter().enumerate() {
        let projected: Vec<[f64; 3]> = line.iter().map(|&p| panel.project(p)).collect();
        let mut current: Option<(Rgb, Vec<usize>)> = None;
        for e in 0..projected.len().saturating_sub(1) {
            let colour = edge_colour(&scene.colouring, legend, k, e);
            match &mut current {
                Some((c, idx)) if *c == colour => idx.push(e + 1),
                _ => {
                    if let Some((c, idx)) = current.take() {
                        runs.push(run(&projected, c, &idx, &to_screen));
                    }
                    current = Some((colour, vec![e, e + 1]));
                }
            }
        }
        if let Some((c, idx)) = current {
            runs.push(run(&projected, c, &idx, &to_screen));
        }
    }
    runs.sort_by(|a, b| b.depth.total_cmp(&a.depth));
    // The shared stroke attributes once per panel: a large shell has tens of thousands of runs.
    let _ = writeln!(
        s,
        "<g fill=\"none\" stroke-width=\"{LINE_WIDTH}\" stroke-linecap=\"round\" stroke-linejoin=\"round\">"
    );
    for Run { colour, points, .. } in &runs {
        let mut d = String::new();
        for (i, (x, y)) in points.iter().enumerate() {
            let _ = write!(d, "{}{x:.1} {y:.1}", if i == 0 { "M" } else { "L" });
        }
        let _ = writeln!(s, "<path d=\"{d}\" stroke=\"{}\"/>", hex(*colour));
    }
    s.push_str("</g>\n");
    for &j in &scene.joints {
        let (x, y) = to_screen(panel.project(j));
        if x.is_finite() && y.is_finite() {
            let _ = writeln!(
                s,
                "<circle cx=\"{x:.1}\" cy=\"{y:.1}\" r=\"{JOINT_RADIUS}\" fill=\"white\" stroke=\"{}\" stroke-width=\"1\"/>",
                hex(JOINT_COLOUR)
            );
        }
    }
    let _ = writeln!(
        s,
        "<text x=\"{:.1}\" y=\"{:.1}\" font-size=\"12\" text-anchor=\"middle\">{}</text></g>",
        x0 + 0.5 * PANEL_W,
        y0 + PANEL_H + 14.0,
        escape_markup(&panel.caption)
    );
}

/// Consecutive edges of one beam drawn in one colour.
struct Run {
    /// Mean depth of its vertices (the drawing order: far first).
    depth: f64,
    colour: Rgb,
    /// Screen points.
    points: Vec<(f64, f64)>,
}

/// The run through the vertices `idx`.
fn run(
    projected: &[[f64; 3]],
    colour: Rgb,
    idx: &[usize],
    to_screen: &impl Fn([f64; 3]) -> (f64, f64),
) -> Run {
    Run {
        depth: idx.iter().map(|&i| projected[i][2]).sum::<f64>() / idx.len() as f64,
        colour,
        points: idx.iter().map(|&i| to_screen(projected[i])).collect(),
    }
}

/// The colour of edge `e` of polyline `k`: the mean of its two vertex values, quantised to
/// [`LEVELS`] so that runs of similar colour merge.
fn edge_colour(colouring: &BeamColouring, legend: &Legend, k: usize, e: usize) -> Rgb {
    match (colouring, legend) {
        (BeamColouring::Families(f), _) => FAMILY_COLOURS[usize::from(f[k].min(1))],
        (BeamColouring::Values(v), Legend::Scale(scale)) => {
            let t = scale.fraction(0.5 * (v[k][e] + v[k][e + 1]));
            scale.map.at((t * LEVELS).round() / LEVELS)
        }
        (BeamColouring::Values(_), Legend::Families) => [90, 90, 90],
    }
}

fn draw_legend(s: &mut String, legend: &Legend, x: f64, y: f64) {
    match legend {
        Legend::Families => {
            for (i, name) in ["family A", "family B"].iter().enumerate() {
                let yy = y + 20.0 + 22.0 * i as f64;
                let _ = writeln!(
                    s,
                    "<line x1=\"{x:.1}\" y1=\"{yy:.1}\" x2=\"{:.1}\" y2=\"{yy:.1}\" stroke=\"{}\" stroke-width=\"3\"/><text x=\"{:.1}\" y=\"{:.1}\" font-size=\"12\">{name}</text>",
                    x + 24.0,
                    hex(FAMILY_COLOURS[i]),
                    x + 30.0,
                    yy + 4.0
                );
            }
            let yy = y + 64.0;
            let _ = writeln!(
                s,
                "<circle cx=\"{:.1}\" cy=\"{yy:.1}\" r=\"{JOINT_RADIUS}\" fill=\"white\" stroke=\"{}\"/><text x=\"{:.1}\" y=\"{:.1}\" font-size=\"12\">joint</text>",
                x + 12.0,
                hex(JOINT_COLOUR),
                x + 30.0,
                yy + 4.0
            );
        }
        Legend::Scale(scale) => {
            let (bar_w, bar_h) = (18.0, 220.0);
            let top = y + 30.0;
            let _ = writeln!(
                s,
                "<defs><linearGradient id=\"bar\" x1=\"0\" y1=\"1\" x2=\"0\" y2=\"0\">"
            );
            let anchors = scale.map.anchors();
            for (i, c) in anchors.iter().enumerate() {
                let _ = writeln!(
                    s,
                    "<stop offset=\"{:.4}\" stop-color=\"{}\"/>",
                    i as f64 / (anchors.len() - 1) as f64,
                    hex(*c)
                );
            }
            let _ = writeln!(
                s,
                "</linearGradient></defs><rect x=\"{x:.1}\" y=\"{top:.1}\" width=\"{bar_w}\" height=\"{bar_h}\" fill=\"url(#bar)\" stroke=\"#888\"/>"
            );
            for i in 0..=4 {
                let t = i as f64 / 4.0;
                let v = scale.min + t * (scale.max - scale.min);
                let yy = top + bar_h * (1.0 - t);
                let _ = writeln!(
                    s,
                    "<line x1=\"{:.1}\" y1=\"{yy:.1}\" x2=\"{:.1}\" y2=\"{yy:.1}\" stroke=\"#444\"/><text x=\"{:.1}\" y=\"{:.1}\" font-size=\"11\">{}</text>",
                    x + bar_w,
                    x + bar_w + 4.0,
                    x + bar_w + 7.0,
                    yy + 4.0,
                    tick(v)
                );
            }
            // The label, wrapped at spaces to the legend's width.
            let mut lines = vec![String::new()];
            for word in scale.label.split_whitespace() {
                let last = lines.last_mut().expect("one line");
                if !last.is_empty() && last.len() + word.len() > 18 {
                    lines.push(word.to_string());
                } else {
                    if !last.is_empty() {
                        last.push(' ');
                    }
                    last.push_str(word);
                }
            }
            for (i, line) in lines.iter().enumerate() {
                let _ = writeln!(
                    s,
                    "<text x=\"{x:.1}\" y=\"{:.1}\" font-size=\"12\">{}</text>",
                    top + bar_h + 20.0 + 15.0 * i as f64,
                    escape_markup(line)
                );
            }
        }
    }
}

/// A tick label with three significant digits.
fn tick(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let a = v.abs();
    if (1e-3..1e5).contains(&a) {
        let decimals = (2 - a.log10().floor() as i32).max(0) as usize;
        format!("{v:.decimals$}")
    } else {
        format!("{v:.2e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::export::colour::ColourMap;

    fn parse(svg: &str) -> roxmltree::Document<'_> {
        roxmltree::Document::parse(svg).expect("well-formed SVG")
    }

    /// A square of four beams at height 1 over a unit square surface.
    fn square_scene(surface: Option<&TriMesh>) -> Scene<'_> {
        let c = [
            [0.0, 0.0, 1.0],
            [1.0, 0.0, 1.0],
            [1.0, 1.0, 1.0],
            [0.0, 1.0, 1.0],
        ];
        Scene {
            polylines: (0..4).map(|i| vec![c[i], c[(i + 1) % 4]]).collect(),
            colouring: BeamColouring::Values((0..4).map(|i| vec![i as f64, i as f64]).collect()),
            joints: c.to_vec(),
            surface,
            surface_opacity: 0.1,
        }
    }

    #[test]
    fn projections_put_the_axes_where_they_belong() {
        let p = [1.0, 2.0, 3.0];
        let top = Projection::Top.project(p);
        assert!((top[0] - 1.0).abs() < 1e-12 && (top[1] - 2.0).abs() < 1e-12);
        assert!((top[2] + 3.0).abs() < 1e-12, "higher is nearer from above");
        let front = Projection::Front.project(p);
        assert!((front[0] - 1.0).abs() < 1e-12 && (front[1] - 3.0).abs() < 1e-12);
        assert!(
            (front[2] - 2.0).abs() < 1e-12,
            "+y is farther from the front"
        );
        // Parallel projections keep lengths across the view direction.
        let q = Projection::Oblique.project([1.0, 0.0, 0.0]);
        let r = Projection::Oblique.project([0.0, 0.0, 0.0]);
        let along = (q[0] - r[0]).hypot(q[1] - r[1]).hypot(q[2] - r[2]);
        assert!((along - 1.0).abs() < 1e-12);
    }

    #[test]
    fn a_figure_draws_every_beam_joint_and_the_colour_bar() {
        let mesh = TriMesh::from_arrays(
            &[
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [1.0, 1.0, 0.0],
                [0.0, 1.0, 0.0],
            ],
            &[[0, 1, 2], [0, 2, 3]],
        )
        .unwrap();
        let scene = square_scene(Some(&mesh));
        let scale = ColourScale::covering(ColourMap::Viridis, &[0.0, 3.0], "stress (MPa)");
        let fig = Figure {
            title: "square & <beams>".into(),
            rows: vec![[Projection::Top, Projection::Front, Projection::Oblique]
                .iter()
                .map(|&p| Panel {
                    caption: p.name().into(),
                    scene: &scene,
                    projection: p,
                    frame: 0,
                    turned_over: false,
                })
                .collect()],
            legend: Legend::Scale(scale.clone()),
        };
        let svg = figure_svg(&fig);
        let doc = parse(&svg);
        let count = |tag: &str| doc.descendants().filter(|n| n.has_tag_name(tag)).count();
        assert_eq!(count("circle"), 12, "4 joints in 3 panels");
        // Per panel: the surface path and one path per beam (each beam one colour).
        assert_eq!(count("path"), 3 * (1 + 4));
        let strokes: Vec<&str> = doc
            .descendants()
            .filter_map(|n| n.attribute("stroke"))
            .collect();
        assert!(strokes.contains(&hex(scale.colour(0.0)).as_str()));
        assert!(strokes.contains(&hex(scale.colour(3.0)).as_str()));
        assert!(svg.contains("square &amp; &lt;beams&gt;"));
        assert_eq!(count("stop"), ColourMap::Viridis.anchors().len());
        // The top view of the unit square: the beams span the same width as they are tall.
        let top_panel = doc
            .descendants()
            .filter(|n| n.has_tag_name("circle"))
            .take(4)
            .map(|n| {
                (
                    n.attribute("cx").unwrap().parse::<f64>().unwrap(),
                    n.attribute("cy").unwrap().parse::<f64>().unwrap(),
                )
            })
            .collect::<Vec<_>>();
        let w = top_panel
            .iter()
            .map(|p| p.0)
            .fold(f64::NEG_INFINITY, f64::max)
            - top_panel.iter().map(|p| p.0).fold(f64::INFINITY, f64::min);
        let h = top_panel
            .iter()
            .map(|p| p.1)
            .fold(f64::NEG_INFINITY, f64::max)
            - top_panel.iter().map(|p| p.1).fold(f64::INFINITY, f64::min);
        assert!((w - h).abs() < 0.2 && w > 100.0, "equal aspect: {w} × {h}");
    }

    #[test]
    fn panels_of_one_frame_share_their_scale() {
        let small = square_scene(None);
        let mut big = square_scene(None);
        for line in &mut big.polylines {
            for p in line {
                p[0] *= 2.0;
                p[1] *= 2.0;
            }
        }
        for j in &mut big.joints {
            j[0] *= 2.0;
            j[1] *= 2.0;
        }
        let width_of = |frame_small: usize| {
            let fig = Figure {
                title: String::new(),
                rows: vec![
                    vec![Panel {
                        caption: "small".into(),
                        scene: &small,
                        projection: Projection::Top,
                        frame: frame_small,
                        turned_over: false,
                    }],
                    vec![Panel {
                        caption: "big".into(),
                        scene: &big,
                        projection: Projection::Top,
                        frame: 0,
                        turned_over: false,
                    }],
                ],
                legend: Legend::Families,
            };
            let svg = figure_svg(&fig);
            let doc = parse(&svg);
            let xs: Vec<f64> = doc
                .descendants()
                .filter(|n| n.has_tag_name("circle"))
                .take(4)
                .map(|n| n.attribute("cx").unwrap().parse().unwrap())
                .collect();
            xs.iter().copied().fold(f64::NEG_INFINITY, f64::max)
                - xs.iter().copied().fold(f64::INFINITY, f64::min)
        };
        let shared = width_of(0);
        let own = width_of(1);
        assert!((own / shared - 2.0).abs() < 0.01, "{own} vs {shared}");
    }

    #[test]
    fn families_colour_the_beams_with_their_family_colour() {
        let mut scene = square_scene(None);
        scene.colouring = BeamColouring::Families(vec![0, 1, 0, 1]);
        let fig = Figure {
            title: String::new(),
            rows: vec![vec![Panel {
                caption: "flat".into(),
                scene: &scene,
                projection: Projection::Top,
                frame: 0,
                turned_over: false,
            }]],
            legend: Legend::Families,
        };
        let svg = figure_svg(&fig);
        assert_eq!(svg.matches(&hex(FAMILY_COLOURS[0])).count(), 2 + 1);
        assert_eq!(svg.matches(&hex(FAMILY_COLOURS[1])).count(), 2 + 1);
    }

    /// A grid of points on z = f(x, y) over the unit disk.
    fn sampled(f: impl Fn(f64, f64) -> f64) -> Vec<[f64; 3]> {
        let mut points = Vec::new();
        for i in -10..=10 {
            for j in -10..=10 {
                let (x, y) = (i as f64 / 10.0, j as f64 / 10.0);
                if x * x + y * y <= 1.0 {
                    points.push([x, y, f(x, y)]);
                }
            }
        }
        points
    }

    /// A bowl is turned over, a dome and a saddle (whose rim is level with its middle on
    /// average) are not, nor is a flat state or a lifted dome.
    #[test]
    fn only_a_bowl_is_turned_over() {
        assert!(stands_turned_over(&sampled(|x, y| x * x + y * y)));
        assert!(!stands_turned_over(&sampled(|x, y| 1.0 - x * x - y * y)));
        assert!(!stands_turned_over(&sampled(|x, y| 5.0 - x * x - y * y)));
        assert!(!stands_turned_over(&sampled(|x, y| x * x - y * y)));
        assert!(!stands_turned_over(&sampled(|_, _| 0.0)));
        assert!(!stands_turned_over(&[]));
    }

    /// Turned over, a panel draws the scene rotated half a turn about x: from the front, the
    /// top of the scene is at the bottom of the screen, and x stays where it was.
    #[test]
    fn a_turned_over_panel_rotates_about_x() {
        let scene = square_scene(None);
        let panel = |turned_over| Panel {
            caption: String::new(),
            scene: &scene,
            projection: Projection::Front,
            frame: 0,
            turned_over,
        };
        let p = [1.0, 2.0, 3.0];
        assert_eq!(panel(false).project(p)[..2], [1.0, 3.0]);
        let q = panel(true).project(p);
        assert!((q[0] - 1.0).abs() < 1e-12 && (q[1] + 3.0).abs() < 1e-12);
    }

    #[test]
    fn ticks_have_three_significant_digits() {
        assert_eq!(tick(12.345), "12.3");
        assert_eq!(tick(0.012345), "0.0123");
        assert_eq!(tick(1234.4), "1234");
        assert_eq!(tick(2.5e-6), "2.50e-6");
        assert_eq!(tick(0.0), "0");
    }
}
