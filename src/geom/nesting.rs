//! Nesting of beam outlines onto sheets: skyline packing of the outlines themselves (the
//! default) and shelf packing of their bounding rectangles.
//!
//! **Shelf packing** (first-fit decreasing height):
//! Every item is a rectangle (the rotated bounding box of a beam outline, longer side along
//! x). Items are sorted by decreasing height; each goes onto the first shelf, on any sheet,
//! that still has room for its width and is at least as tall; otherwise a new shelf opens on
//! the first sheet with room for its height, or a new sheet. An item too long for a sheet's
//! width but fitting when turned by 90° is turned. The boxes keep `spacing` between each
//! other and `margin` to the sheet edges, so outlines inside their boxes never overlap.

use super::outline::{bounding_box, P2};

/// Where one item went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    pub sheet: usize,
    /// Lower-left corner of the item's box on the sheet (before any turn, the box spans
    /// `size`; turned, it spans `[size[1], size[0]]`).
    pub corner: [f64; 2],
    /// Turned by 90° (the rotation `(x, y) → (−y, x)`: clockwise as seen in the y-down SVG
    /// frame).
    pub turned: bool,
}

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum NestingError {
    #[error(
        "item {item} is {w:.1} × {h:.1}, larger than the usable sheet area {uw:.1} × {uh:.1} (sheet minus margins) in either orientation"
    )]
    TooLarge {
        item: usize,
        w: f64,
        h: f64,
        uw: f64,
        uh: f64,
    },
    #[error("invalid sheet: {0}")]
    Sheet(String),
}

/// The sheet minus its margins, refused when nothing is left.
fn usable_area(sheet: [f64; 2], margin: f64, spacing: f64) -> Result<[f64; 2], NestingError> {
    let usable = [sheet[0] - 2.0 * margin, sheet[1] - 2.0 * margin];
    if usable[0] > 0.0 && usable[1] > 0.0 && spacing >= 0.0 {
        Ok(usable)
    } else {
        Err(NestingError::Sheet(format!(
            "{} × {} with margin {margin} and spacing {spacing} leaves no usable area",
            sheet[0], sheet[1]
        )))
    }
}

struct Shelf {
    sheet: usize,
    y: f64,
    height: f64,
    used: f64,
}

/// Packs items of the given sizes (`[width, height]`) onto sheets of size `sheet`.
pub fn shelf_pack(
    sizes: &[[f64; 2]],
    sheet: [f64; 2],
    margin: f64,
    spacing: f64,
) -> Result<Vec<Placement>, NestingError> {
    let usable = usable_area(sheet, margin, spacing)?;
    // Orientation first: as given if it fits, else turned.
    let mut oriented = Vec::with_capacity(sizes.len());
    for (item, &[w, h]) in sizes.iter().enumerate() {
        if w <= usable[0] && h <= usable[1] {
            oriented.push(([w, h], false));
        } else if h <= usable[0] && w <= usable[1] {
            oriented.push(([h, w], true));
        } else {
            return Err(NestingError::TooLarge {
                item,
                w,
                h,
                uw: usable[0],
                uh: usable[1],
            });
        }
    }
    let mut order: Vec<usize> = (0..sizes.len()).collect();
    order.sort_by(|&a, &b| {
        oriented[b].0[1]
            .total_cmp(&oriented[a].0[1])
            .then(oriented[b].0[0].total_cmp(&oriented[a].0[0]))
            .then(a.cmp(&b))
    });
    let mut shelves: Vec<Shelf> = Vec::new();
    // Height already taken on each sheet (shelves plus the spacing after each).
    let mut sheet_used: Vec<f64> = Vec::new();
    let mut placements = vec![
        Placement {
            sheet: 0,
            corner: [0.0; 2],
            turned: false,
        };
        sizes.len()
    ];
    for &item in &order {
        let ([w, h], turned) = oriented[item];
        let fits = |s: &Shelf| {
            let start = if s.used > 0.0 { s.used + spacing } else { 0.0 };
            h <= s.height && start + w <= usable[0]
        };
        let shelf = match shelves.iter().position(fits) {
            Some(k) => k,
            None => {
                let sheet_index = sheet_used
                    .iter()
                    .position(|&used| {
                        let start = if used > 0.0 { used + spacing } else { 0.0 };
                        start + h <= usable[1]
                    })
                    .unwrap_or_else(|| {
                        sheet_used.push(0.0);
                        sheet_used.len() - 1
                    });
                let used = sheet_used[sheet_index];
                let y = if used > 0.0 { used + spacing } else { 0.0 };
                sheet_used[sheet_index] = y + h;
                shelves.push(Shelf {
                    sheet: sheet_index,
                    y,
                    height: h,
                    used: 0.0,
                });
                shelves.len() - 1
            }
        };
        let s = &mut shelves[shelf];
        let x = if s.used > 0.0 { s.used + spacing } else { 0.0 };
        s.used = x + w;
        placements[item] = Placement {
            sheet: s.sheet,
            corner: [margin + x, margin + s.y],
            turned,
        };
    }
    Ok(placements)
}

/// Where one outline went in skyline packing: turned by `quarter_turns × 90°` (the
/// rotation `(x, y) → (−y, x)` per quarter turn, clockwise as seen in the y-down SVG frame) and then moved so that its bounding box's
/// minimum corner is at `corner` on sheet `sheet`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutlinePlacement {
    pub sheet: usize,
    pub quarter_turns: u8,
    pub corner: [f64; 2],
}

/// Turns a point by `k` quarter turns.
pub fn quarter_turn(p: P2, k: u8) -> P2 {
    match k % 4 {
        0 => p,
        1 => [-p[1], p[0]],
        2 => [-p[0], -p[1]],
        _ => [p[1], -p[0]],
    }
}

/// An outline's vertical extent per column, and its bounding-box size.
struct ColumnProfile {
    /// Per column: least and greatest y (infinite for an empty column).
    columns: Vec<(f64, f64)>,
    size: [f64; 2],
}

/// Per column of width `dx` (from the bounding box's minimum x), the exact least and
/// greatest y of the loops' boundary in that column, relative to the box's minimum corner.
/// In a vertical line the extreme points of a polygon lie on its boundary, so this is the
/// outline's vertical extent in each column.
fn column_profile(loops: &[Vec<P2>], dx: f64) -> ColumnProfile {
    let (lo, hi) = bounding_box(loops.iter().flatten().copied());
    let columns = (((hi[0] - lo[0]) / dx).floor() as usize) + 1;
    let mut prof = vec![(f64::INFINITY, f64::NEG_INFINITY); columns];
    for l in loops {
        for i in 0..l.len() {
            let (a, b) = (l[i], l[(i + 1) % l.len()]);
            let (a, b) = ([a[0] - lo[0], a[1] - lo[1]], [b[0] - lo[0], b[1] - lo[1]]);
            let (x0, x1) = (a[0].min(b[0]), a[0].max(b[0]));
            let y_at = |x: f64| {
                if b[0] == a[0] {
                    None
                } else {
                    Some(a[1] + (x - a[0]) * (b[1] - a[1]) / (b[0] - a[0]))
                }
            };
            let c0 = ((x0 / dx).floor() as usize).min(columns - 1);
            let c1 = ((x1 / dx).floor() as usize).min(columns - 1);
            for (c, slot) in prof.iter_mut().enumerate().take(c1 + 1).skip(c0) {
                let (u, v) = (x0.max(c as f64 * dx), x1.min((c + 1) as f64 * dx));
                let ys: [f64; 2] = match (y_at(u), y_at(v)) {
                    (Some(p), Some(q)) => [p, q],
                    _ => [a[1], b[1]],
                };
                for y in ys {
                    slot.0 = slot.0.min(y);
                    slot.1 = slot.1.max(y);
                }
            }
        }
    }
    ColumnProfile {
        columns: prof,
        size: [hi[0] - lo[0], hi[1] - lo[1]],
    }
}

/// Skyline (bottom-left) packing of outlines, each given as its cut loops. Every sheet keeps
/// per column of width `dx` the greatest y any placed outline reaches there, widened to the
/// neighbouring columns within `spacing`. A piece is tried in four quarter turns at every
/// column offset of every open sheet and goes where its bottom edge ends highest (then
/// leftmost): as low as its own column profile allows against that skyline, so curved beams
/// stack into each other's hollows instead of filling a rectangle each. Any two placed
/// outlines are at least `spacing` apart either vertically within a column or horizontally.
/// Pieces go in decreasing bounding-box area.
pub fn skyline_pack(
    pieces: &[Vec<Vec<P2>>],
    sheet: [f64; 2],
    margin: f64,
    spacing: f64,
) -> Result<Vec<OutlinePlacement>, NestingError> {
    let usable = usable_area(sheet, margin, spacing)?;
    const COLUMNS: usize = 1200;
    let columns = COLUMNS;
    let dx = usable[0] / COLUMNS as f64;
    let reach_cols = (spacing / dx).ceil() as usize + 1;
    // Column profiles of the four turns of every piece.
    let turned: Vec<Vec<ColumnProfile>> = pieces
        .iter()
        .map(|loops| {
            (0..4u8)
                .map(|k| {
                    let l: Vec<Vec<P2>> = loops
                        .iter()
                        .map(|l| l.iter().map(|&p| quarter_turn(p, k)).collect())
                        .collect();
                    column_profile(&l, dx)
                })
                .collect()
        })
        .collect();
    let mut order: Vec<usize> = (0..pieces.len()).collect();
    let area = |i: usize| turned[i][0].size[0] * turned[i][0].size[1];
    order.sort_by(|&a, &b| area(b).total_cmp(&area(a)).then(a.cmp(&b)));
    // Per sheet and column: the greatest y reached (relative to the usable area's top).
    let mut skylines: Vec<Vec<f64>> = Vec::new();
    let mut placements = vec![
        OutlinePlacement {
            sheet: 0,
            quarter_turns: 0,
            corner: [0.0; 2],
        };
        pieces.len()
    ];
    for &i in &order {
        let fits_any = turned[i]
            .iter()
            .any(|p| p.size[0] <= usable[0] && p.size[1] <= usable[1]);
        if !fits_any {
            let size = turned[i][0].size;
            return Err(NestingError::TooLarge {
                item: i,
                w: size[0],
                h: size[1],
                uw: usable[0],
                uh: usable[1],
            });
        }
        // Best (bottom, x, sheet, turn, y) over the open sheets; a new sheet if none fits.
        let mut best: Option<(f64, usize, usize, u8, f64)> = None;
        for (s, sky) in skylines.iter().enumerate() {
            for (k, profile) in turned[i].iter().enumerate() {
                let (prof, size) = (&profile.columns, profile.size);
                if size[0] > usable[0] || size[1] > usable[1] {
                    continue;
                }
                let width_cols = prof.len();
                if width_cols > columns {
                    continue;
                }
                for x in 0..=columns - width_cols {
                    let mut y = 0.0f64;
                    for (c, &(top, _)) in prof.iter().enumerate() {
                        if top.is_finite() && sky[x + c] > f64::NEG_INFINITY {
                            y = y.max(sky[x + c] + spacing - top);
                        }
                    }
                    let bottom = y + size[1];
                    if bottom > usable[1] {
                        continue;
                    }
                    let better = best.is_none_or(|b| (bottom, x) < (b.0, b.1));
                    if better {
                        best = Some((bottom, x, s, k as u8, y));
                    }
                }
            }
        }
        let (x, s, k, y) = match best {
            Some((_, x, s, k, y)) => (x, s, k, y),
            None => {
                skylines.push(vec![f64::NEG_INFINITY; columns]);
                let k = (0..4u8)
                    .find(|&k| {
                        let size = turned[i][k as usize].size;
                        size[0] <= usable[0] && size[1] <= usable[1]
                    })
                    .unwrap_or(0);
                (0, skylines.len() - 1, k, 0.0)
            }
        };
        let prof = &turned[i][k as usize].columns;
        let sky = &mut skylines[s];
        for (c, &(_, bottom)) in prof.iter().enumerate() {
            if bottom.is_finite() {
                let reach = y + bottom;
                let from = (x + c).saturating_sub(reach_cols);
                let to = (x + c + reach_cols).min(columns - 1);
                for v in &mut sky[from..=to] {
                    *v = v.max(reach);
                }
            }
        }
        placements[i] = OutlinePlacement {
            sheet: s,
            quarter_turns: k,
            corner: [margin + x as f64 * dx, margin + y],
        };
    }
    Ok(placements)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn boxes(sizes: &[[f64; 2]], p: &[Placement]) -> Vec<(usize, [f64; 4])> {
        sizes
            .iter()
            .zip(p)
            .map(|(s, p)| {
                let [w, h] = if p.turned { [s[1], s[0]] } else { *s };
                (
                    p.sheet,
                    [p.corner[0], p.corner[1], p.corner[0] + w, p.corner[1] + h],
                )
            })
            .collect()
    }

    #[test]
    fn boxes_stay_on_their_sheets_and_apart() {
        let sizes: Vec<[f64; 2]> = (0..40)
            .map(|i| [50.0 + 13.0 * (i % 7) as f64, 8.0 + 3.0 * (i % 5) as f64])
            .chain([[390.0, 20.0], [20.0, 500.0]])
            .collect();
        let (sheet, margin, spacing) = ([600.0, 400.0], 5.0, 3.0);
        let p = shelf_pack(&sizes, sheet, margin, spacing).unwrap();
        assert!(p[41].turned, "the 500 long item must be turned");
        let b = boxes(&sizes, &p);
        for (i, (si, a)) in b.iter().enumerate() {
            assert!(a[0] >= margin && a[1] >= margin);
            assert!(a[2] <= sheet[0] - margin + 1e-9 && a[3] <= sheet[1] - margin + 1e-9);
            for (sj, c) in &b[i + 1..] {
                if si == sj {
                    let apart = a[2] + spacing <= c[0] + 1e-9
                        || c[2] + spacing <= a[0] + 1e-9
                        || a[3] + spacing <= c[1] + 1e-9
                        || c[3] + spacing <= a[1] + 1e-9;
                    assert!(apart, "{a:?} and {c:?} closer than the spacing");
                }
            }
        }
        // 40 small items and two large ones fit on two sheets.
        let sheets = p.iter().map(|p| p.sheet).max().unwrap() + 1;
        assert!(sheets <= 2, "{sheets} sheets");
    }

    /// Congruent arcs stack into each other: far more per sheet than their bounding boxes
    /// allow, none overlapping, all on the sheet.
    #[test]
    fn skyline_stacks_arcs() {
        use crate::geom::outline::{beam_outline, polygons_overlap, OutlineOptions};
        let arc: Vec<P2> = (0..=80)
            .map(|i| {
                let a = 1.6 * (i as f64 / 80.0 - 0.5);
                [150.0 * a.sin(), 150.0 * a.cos()]
            })
            .collect();
        let piece = beam_outline(&arc, false, &[], &OutlineOptions::for_width(10.0, 1.0)).unwrap();
        let pieces = vec![piece; 30];
        let (sheet, margin, spacing) = ([600.0, 400.0], 5.0, 3.0);
        let p = skyline_pack(&pieces, sheet, margin, spacing).unwrap();
        let placed: Vec<(usize, Vec<P2>)> = pieces
            .iter()
            .zip(&p)
            .map(|(loops, pl)| {
                let turned: Vec<P2> = loops[0]
                    .iter()
                    .map(|&q| quarter_turn(q, pl.quarter_turns))
                    .collect();
                let (lo, _) = bounding_box(turned.iter().copied());
                let moved = turned
                    .iter()
                    .map(|q| [q[0] - lo[0] + pl.corner[0], q[1] - lo[1] + pl.corner[1]])
                    .collect();
                (pl.sheet, moved)
            })
            .collect();
        for (i, (si, a)) in placed.iter().enumerate() {
            let (lo, hi) = bounding_box(a.iter().copied());
            assert!(lo[0] >= margin - 1e-9 && lo[1] >= margin - 1e-9);
            assert!(hi[0] <= sheet[0] - margin + 1e-9 && hi[1] <= sheet[1] - margin + 1e-9);
            for (sj, b) in &placed[i + 1..] {
                assert!(si != sj || !polygons_overlap(a, b), "pieces overlap");
            }
        }
        // Shelf packing of the bounding boxes (≈ 225 × 56 mm) takes 12 per sheet; stacked,
        // all 30 share one sheet.
        let sheets = p.iter().map(|p| p.sheet).max().unwrap() + 1;
        assert_eq!(sheets, 1);
        let (lo, hi) = bounding_box(pieces[0][0].iter().copied());
        let boxes = vec![[hi[0] - lo[0], hi[1] - lo[1]]; 30];
        let shelves = shelf_pack(&boxes, sheet, margin, spacing).unwrap();
        assert_eq!(shelves.iter().map(|p| p.sheet).max().unwrap() + 1, 3);
    }

    #[test]
    fn too_large_items_are_reported() {
        let err =
            shelf_pack(&[[10.0, 10.0], [700.0, 500.0]], [600.0, 400.0], 5.0, 3.0).unwrap_err();
        assert!(
            matches!(err, NestingError::TooLarge { item: 1, .. }),
            "{err}"
        );
        assert!(shelf_pack(&[[1.0, 1.0]], [8.0, 8.0], 5.0, 0.0).is_err());
    }
}
