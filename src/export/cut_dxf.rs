//! Laser-cut DXF files beside the SVG ones (`[output] cut_dxf`): one per sheet and one of the
//! assembled flat layout, written with the `dxf` crate as AutoCAD 2000 drawings in millimetres
//! (`$INSUNITS` = 4). The beam outlines are closed lightweight polylines and the joint holes
//! circles on the layer `CUT`; the labels are middle-centred texts on the layer `ENGRAVE`.
//!
//! The geometry is the SVG's, with y turned up: a point `(x, y)` of the SVG (y down) is
//! `(x, top − y)` here, `top` the y of the SVG's lower edge (the sheet height for a sheet), so
//! that a drawing opens the way its SVG looks; a label's angle changes sign for the same reason.

use std::path::{Path, PathBuf};

use dxf::entities::{Circle, Entity, EntityType, LwPolyline, Text};
use dxf::enums::{AcadVersion, HorizontalTextJustification, Units, VerticalTextJustification};
use dxf::tables::Layer;
use dxf::{Color, Drawing, LwPolylineVertex, Point};

use super::atomic::write_atomic;
use super::ExportError;
use crate::stages::cut::{CutLayout, CutPiece};

/// The layer of the outlines and holes.
pub const CUT_LAYER: &str = "CUT";
/// The layer of the labels.
pub const ENGRAVE_LAYER: &str = "ENGRAVE";

/// AutoCAD colour indices: red cuts (as the SVG's), family B blue on the assembled layout,
/// white/black engraving.
const RED: u8 = 1;
const BLUE: u8 = 5;
const WHITE: u8 = 7;

fn entity(kind: EntityType, layer: &str, colour: Option<u8>) -> Entity {
    let mut e = Entity::new(kind);
    e.common.layer = layer.to_string();
    if let Some(c) = colour {
        e.common.color = Color::from_index(c);
    }
    e
}

/// One drawing of `pieces`, y turned up about `top`.
fn drawing(pieces: &[CutPiece], top: f64, label_height: f64, family_colours: bool) -> Drawing {
    let mut d = Drawing::new();
    d.header.version = AcadVersion::R2000;
    d.header.default_drawing_units = Units::Millimeters;
    for (name, colour) in [(CUT_LAYER, RED), (ENGRAVE_LAYER, WHITE)] {
        d.add_layer(Layer {
            name: name.to_string(),
            color: Color::from_index(colour),
            ..Default::default()
        });
    }
    let up = |p: [f64; 2]| [p[0], top - p[1]];
    for piece in pieces {
        let colour = (family_colours && piece.family == 'B').then_some(BLUE);
        for outline in &piece.loops {
            let mut poly = LwPolyline {
                vertices: outline
                    .iter()
                    .map(|&p| {
                        let [x, y] = up(p);
                        LwPolylineVertex {
                            x,
                            y,
                            ..Default::default()
                        }
                    })
                    .collect(),
                ..Default::default()
            };
            poly.set_is_closed(true);
            d.add_entity(entity(EntityType::LwPolyline(poly), CUT_LAYER, colour));
        }
        for (centre, _) in &piece.holes {
            let [x, y] = up(*centre);
            let circle = Circle::new(Point::new(x, y, 0.0), piece.hole_radius);
            d.add_entity(entity(EntityType::Circle(circle), CUT_LAYER, colour));
        }
        for label in &piece.labels {
            let [x, y] = up(label.at);
            // A justified text is placed by its alignment point; the first point is kept equal.
            let text = Text {
                location: Point::new(x, y, 0.0),
                second_alignment_point: Point::new(x, y, 0.0),
                horizontal_text_justification: HorizontalTextJustification::Center,
                vertical_text_justification: VerticalTextJustification::Middle,
                text_height: label_height,
                rotation: -label.angle_deg,
                value: label.text.clone(),
                ..Default::default()
            };
            d.add_entity(entity(EntityType::Text(text), ENGRAVE_LAYER, None));
        }
    }
    d
}

/// The DXF drawing of sheet `index` (0-based) of `layout`.
pub fn sheet_dxf(layout: &CutLayout, index: usize) -> Drawing {
    let o = &layout.options;
    drawing(&layout.sheets[index], o.sheet[1], o.label_height, false)
}

/// The DXF drawing of every piece in its place in the flat layout (family B in blue), turned up
/// about the lower edge of the layout SVG's canvas.
pub fn assembled_dxf(layout: &CutLayout) -> Drawing {
    let o = &layout.options;
    let (_, hi) = crate::geom::outline::bounding_box(
        layout
            .assembled
            .iter()
            .flat_map(|p| p.loops.iter().flatten().copied()),
    );
    drawing(&layout.assembled, hi[1] + o.margin, o.label_height, true)
}

fn write_drawing(path: &Path, d: &Drawing) -> Result<(), ExportError> {
    let mut bytes = Vec::new();
    d.save(&mut bytes).map_err(|e| {
        ExportError::write(path)(std::io::Error::other(format!("cannot write DXF: {e}")))
    })?;
    write_atomic(path, &bytes).map_err(ExportError::write(path))
}

/// Writes `cut_sheet_NN.dxf` for every sheet and `cut_layout.dxf`; returns the file names.
pub fn write_cut_dxf_files(dir: &Path, layout: &CutLayout) -> Result<Vec<PathBuf>, ExportError> {
    let mut files = Vec::with_capacity(layout.sheets.len() + 1);
    for k in 0..layout.sheets.len() {
        let name = PathBuf::from(format!("cut_sheet_{:02}.dxf", k + 1));
        write_drawing(&dir.join(&name), &sheet_dxf(layout, k))?;
        files.push(name);
    }
    let name = PathBuf::from("cut_layout.dxf");
    write_drawing(&dir.join(&name), &assembled_dxf(layout))?;
    files.push(name);
    Ok(files)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::stages::cut::Label;

    /// A sheet with one beam: an outline of awkward coordinates, two holes, two labels.
    fn layout() -> CutLayout {
        let piece = CutPiece {
            rod: 3,
            family: 'B',
            loops: vec![vec![
                [10.0 / 3.0, 20.123456789],
                [110.987654321, 20.5],
                [111.0, 35.25],
                [10.5, 34.0 + 1.0 / 7.0],
            ]],
            holes: vec![([20.0, 27.0], 4), ([100.0, 28.0], 9)],
            hole_radius: 1.5,
            labels: vec![
                Label {
                    at: [60.0, 27.5],
                    angle_deg: 12.5,
                    text: "B3".into(),
                },
                Label {
                    at: [20.0, 31.0],
                    angle_deg: -80.0,
                    text: "j4".into(),
                },
            ],
        };
        CutLayout {
            assembled: vec![piece.clone()],
            sheets: vec![vec![piece]],
            options: crate::stages::cut::test_options_cm(),
        }
    }

    fn reread(d: &Drawing) -> Drawing {
        let mut bytes = Vec::new();
        d.save(&mut bytes).unwrap();
        Drawing::load(&mut bytes.as_slice()).unwrap()
    }

    /// Written and read back, a sheet keeps its units, layers, closed outline (every corner to
    /// round-off, y turned up about the sheet height), its holes and its labels.
    #[test]
    fn a_sheet_reads_back_with_its_geometry_turned_up() {
        let layout = layout();
        let d = reread(&sheet_dxf(&layout, 0));
        assert_eq!(d.header.default_drawing_units, Units::Millimeters);
        let layers: Vec<String> = d.layers().map(|l| l.name.clone()).collect();
        assert!(layers.iter().any(|l| l == CUT_LAYER) && layers.iter().any(|l| l == ENGRAVE_LAYER));
        let piece = &layout.sheets[0][0];
        let (mut polylines, mut circles, mut texts) = (0, 0, 0);
        for e in d.entities() {
            match &e.specific {
                EntityType::LwPolyline(p) => {
                    polylines += 1;
                    assert_eq!(e.common.layer, CUT_LAYER);
                    assert!(p.is_closed());
                    assert_eq!(p.vertices.len(), piece.loops[0].len());
                    for (v, q) in p.vertices.iter().zip(&piece.loops[0]) {
                        assert!((v.x - q[0]).abs() < 1e-9 && (v.y - (400.0 - q[1])).abs() < 1e-9);
                    }
                }
                EntityType::Circle(c) => {
                    circles += 1;
                    assert_eq!(e.common.layer, CUT_LAYER);
                    assert_eq!(c.radius, 1.5);
                    assert!(piece
                        .holes
                        .iter()
                        .any(|(h, _)| h[0] == c.center.x && 400.0 - h[1] == c.center.y));
                }
                EntityType::Text(t) => {
                    texts += 1;
                    assert_eq!(e.common.layer, ENGRAVE_LAYER);
                    let label = piece.labels.iter().find(|l| l.text == t.value).unwrap();
                    assert_eq!(t.rotation, -label.angle_deg);
                    assert_eq!(t.text_height, 4.0);
                }
                other => panic!("unexpected entity {other:?}"),
            }
        }
        assert_eq!((polylines, circles, texts), (1, 2, 2));
    }

    /// The assembled layout colours family B blue and turns y up about the lower edge of the
    /// layout SVG's canvas (the outline's largest y plus the margin).
    #[test]
    fn the_assembled_layout_turns_up_about_its_canvas() {
        let layout = layout();
        let d = reread(&assembled_dxf(&layout));
        let top = 35.25 + 5.0;
        let poly = d
            .entities()
            .find_map(|e| match &e.specific {
                EntityType::LwPolyline(p) => Some((p.clone(), e.common.color.index())),
                _ => None,
            })
            .unwrap();
        assert_eq!(poly.1, Some(BLUE));
        assert!((poly.0.vertices[2].y - (top - 35.25)).abs() < 1e-12);
    }
}
