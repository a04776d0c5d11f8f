//! Nesting of rectangles onto sheets by shelf packing (first-fit decreasing height).
//!
//! Every item is a rectangle (the rotated bounding box of a beam outline, longer side along
//! x). Items are sorted by decreasing height; each goes onto the first shelf, on any sheet,
//! that still has room for its width and is at least as tall; otherwise a new shelf opens on
//! the first sheet with room for its height, or a new sheet. An item too long for a sheet's
//! width but fitting when turned by 90° is turned. The boxes keep `spacing` between each
//! other and `margin` to the sheet edges, so outlines inside their boxes never overlap.

/// Where one item went.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Placement {
    pub sheet: usize,
    /// Lower-left corner of the item's box on the sheet (before any turn, the box spans
    /// `size`; turned, it spans `[size[1], size[0]]`).
    pub corner: [f64; 2],
    /// Turned by 90° (counter-clockwise in the sheet's coordinates).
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
    let usable = [sheet[0] - 2.0 * margin, sheet[1] - 2.0 * margin];
    if !(usable[0] > 0.0 && usable[1] > 0.0 && spacing >= 0.0) {
        return Err(NestingError::Sheet(format!(
            "{} × {} with margin {margin} and spacing {spacing} leaves no usable area",
            sheet[0], sheet[1]
        )));
    }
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
