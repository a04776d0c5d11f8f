//! The cutting stage: laser-cut pieces of the flat state, nested onto sheets.
//!
//! Every rod (maximal chain of segments continuing through joints) is one piece: its flat
//! centreline offset by ± half the beam's in-plane width, widened around every joint, with a
//! hole at every joint for the pin. Pieces are expressed in the SVG frame (x right, y down, in
//! millimetres): the flat layout's (x, y) becomes (x, −y), so a piece seen on the sheet has the
//! handedness it has seen from above (+z). Nesting only rotates and translates pieces, so the
//! cut shapes are not mirrored.

use std::collections::HashMap;

use crate::geom::nesting::{quarter_turn, shelf_pack, skyline_pack, NestingError};
use crate::geom::outline::{
    arclengths, beam_outline, bounding_box, closest_arclength, min_area_rotation,
    point_at_arclength, polygons_closer_than, self_intersects, signed_area, trim, OutlineError,
    OutlineOptions, P2,
};
use crate::linkage::Linkage;
use crate::solve::options::{positive, OptionError};

/// Cutting parameters, lengths in millimetres.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CutOptions {
    /// Millimetres per model length unit.
    pub mm_per_unit: f64,
    /// In-plane beam width (the section's extent along d1, which lies in the flat plane).
    pub beam_width: f64,
    /// Width multiplier around joints (≥ 1).
    pub joint_widening: f64,
    pub hole_diameter: f64,
    pub sheet: [f64; 2],
    pub margin: f64,
    pub spacing: f64,
    /// Text height of the engraved labels.
    pub label_height: f64,
    pub nesting: Nesting,
}

impl CutOptions {
    /// Default sheet (width, height), mm.
    pub const DEFAULT_SHEET: [f64; 2] = [600.0, 400.0];
    pub const DEFAULT_MARGIN: f64 = 5.0;
    pub const DEFAULT_SPACING: f64 = 3.0;
    pub const DEFAULT_JOINT_WIDENING: f64 = 1.6;
    pub const DEFAULT_HOLE_DIAMETER: f64 = 3.0;

    /// Checks every option against its range; [`cut_layout`] calls it first.
    pub fn validate(&self) -> Result<(), OptionError> {
        positive("mm_per_unit", self.mm_per_unit)?;
        positive("beam_width", self.beam_width)?;
        check_joint_widening(self.joint_widening)?;
        positive("hole_diameter", self.hole_diameter)?;
        positive("sheet", self.sheet[0])?;
        positive("sheet", self.sheet[1])?;
        check_margin(self.margin, self.sheet)?;
        // Outlines one spacing apart must not share a cut line, so the spacing is positive.
        positive("spacing", self.spacing)?;
        positive("label_height", self.label_height)?;
        Ok(())
    }
}

/// The free border: a number ≥ 0 that leaves room on the sheet.
pub fn check_margin(margin: f64, sheet: [f64; 2]) -> Result<f64, OptionError> {
    if !(margin.is_finite() && margin >= 0.0) {
        return Err(OptionError::new(
            "margin",
            format!("expected a number ≥ 0 (mm), found {margin}"),
        ));
    }
    if 2.0 * margin >= sheet[0].min(sheet[1]) {
        return Err(OptionError::new(
            "margin",
            format!(
                "{margin} mm leaves no room on a {} × {} mm sheet",
                sheet[0], sheet[1]
            ),
        ));
    }
    Ok(margin)
}

/// The width multiplier around joints is a factor ≥ 1.
pub fn check_joint_widening(v: f64) -> Result<f64, OptionError> {
    if v.is_finite() && v >= 1.0 {
        Ok(v)
    } else {
        Err(OptionError::new(
            "joint_widening",
            format!("expected a factor ≥ 1, found {v}"),
        ))
    }
}

/// How pieces are arranged on the sheets (docs/jobs.md, `[cut] nesting`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Nesting {
    /// Skyline packing of the outlines: curved beams stack into each other's hollows.
    Skyline,
    /// Shelf packing of the pieces' minimum-area bounding rectangles.
    Shelf,
}

/// A text label: anchor point, baseline direction (degrees, SVG frame), text.
#[derive(Clone, Debug, PartialEq)]
pub struct Label {
    pub at: P2,
    pub angle_deg: f64,
    pub text: String,
}

/// One laser-cut beam.
#[derive(Clone, Debug, PartialEq)]
pub struct CutPiece {
    pub rod: usize,
    /// 'A' or 'B'.
    pub family: char,
    /// Cut loops: one for an open beam, two for a closed ring.
    pub loops: Vec<Vec<P2>>,
    /// Hole centres with their joint ids.
    pub holes: Vec<(P2, usize)>,
    pub hole_radius: f64,
    /// Beam label, then one label per joint.
    pub labels: Vec<Label>,
}

impl CutPiece {
    fn map(&self, f: &dyn Fn(P2) -> P2, turn_deg: f64) -> CutPiece {
        CutPiece {
            rod: self.rod,
            family: self.family,
            loops: self
                .loops
                .iter()
                .map(|l| l.iter().map(|&p| f(p)).collect())
                .collect(),
            holes: self.holes.iter().map(|&(p, j)| (f(p), j)).collect(),
            hole_radius: self.hole_radius,
            labels: self
                .labels
                .iter()
                .map(|l| Label {
                    at: f(l.at),
                    angle_deg: upright(l.angle_deg + turn_deg),
                    text: l.text.clone(),
                })
                .collect(),
        }
    }

    /// The loop enclosing the piece (the larger one of a ring).
    pub fn outer(&self) -> &[P2] {
        self.loops
            .iter()
            .max_by(|a, b| signed_area(a).abs().total_cmp(&signed_area(b).abs()))
            .map_or(&[], |l| l.as_slice())
    }

    fn points(&self) -> impl Iterator<Item = P2> + '_ {
        self.loops.iter().flatten().copied()
    }
}

/// Keeps text readable: a baseline angle in (−90°, 90°].
fn upright(deg: f64) -> f64 {
    let mut a = deg.rem_euclid(360.0);
    if a > 180.0 {
        a -= 360.0;
    }
    if a > 90.0 {
        a -= 180.0;
    } else if a <= -90.0 {
        a += 180.0;
    }
    a
}

/// The cut pieces in the flat layout's position and the same pieces nested on sheets.
#[derive(Clone, Debug, PartialEq)]
pub struct CutLayout {
    pub assembled: Vec<CutPiece>,
    /// Per sheet, its pieces in sheet coordinates.
    pub sheets: Vec<Vec<CutPiece>>,
    pub options: CutOptions,
}

#[derive(Debug, thiserror::Error)]
pub enum CutError {
    #[error(transparent)]
    InvalidOption(#[from] OptionError),
    #[error("beam {rod}: {source}")]
    Outline { rod: usize, source: OutlineError },
    #[error(
        "the joint holes ({diameter} mm) are as wide as the widened beam ({width:.3} mm) at the joints: reduce cut.hole_diameter or raise cut.joint_widening"
    )]
    HoleTooLarge { diameter: f64, width: f64 },
    #[error(
        "beam {rod} ({w:.1} × {h:.1} mm) does not fit the usable sheet area {uw:.1} × {uh:.1} mm (sheet minus margins) in either orientation: enlarge cut.sheet or reduce cut.margin"
    )]
    TooLarge {
        rod: usize,
        w: f64,
        h: f64,
        uw: f64,
        uh: f64,
    },
    #[error("{0}")]
    Sheet(NestingError),
    #[error("invalid rod map: {0}")]
    Rods(String),
    #[error(
        "nesting check failed: beams {a} and {b} come closer than cut.spacing on sheet {sheet}"
    )]
    Overlap { a: usize, b: usize, sheet: usize },
    #[error(
        "beam {rod}: its outline runs into itself (the beam doubles back within one width of itself); it cannot be cut in one piece"
    )]
    SelfOverlap { rod: usize },
    #[error("beam {rod}: its segments do not form one chain through the joints ({visited} of {total} reached)")]
    Broken {
        rod: usize,
        visited: usize,
        total: usize,
    },
}

/// A rod as one ordered flat centreline.
struct RodChain {
    rod: usize,
    family_b: bool,
    points: Vec<P2>,
    closed: bool,
    /// Joint ids along the rod.
    joints: Vec<usize>,
    /// The joints at the chain's start and end (`None` at a free end or for a ring).
    end_joints: [Option<usize>; 2],
}

fn close(a: P2, b: P2, tol: f64) -> bool {
    (a[0] - b[0]).hypot(a[1] - b[1]) <= tol
}

/// Chains every rod's segments in order. Consecutive segments of a rod share the joint edge
/// (both hold its two vertices), so the second copy is skipped.
fn rod_chains(
    linkage: &Linkage,
    rod_of_segment: &[usize],
    to_svg: &dyn Fn(P2) -> P2,
) -> Result<Vec<RodChain>, CutError> {
    let segments = linkage.segments();
    if rod_of_segment.len() != segments.len() {
        return Err(CutError::Rods(format!(
            "{} rod ids for {} segments",
            rod_of_segment.len(),
            segments.len()
        )));
    }
    let mut by_rod: std::collections::BTreeMap<usize, Vec<usize>> = Default::default();
    for (s, &r) in rod_of_segment.iter().enumerate() {
        by_rod.entry(r).or_default().push(s);
    }
    let tol = 1e-9 * linkage_scale(linkage);
    let mut chains = Vec::with_capacity(by_rod.len());
    for (&rod, segs) in &by_rod {
        // Segment ends of this rod at each joint.
        let mut at_joint: HashMap<usize, Vec<(usize, usize)>> = HashMap::new();
        for &s in segs {
            for (k, end) in segments[s].ends.iter().enumerate() {
                if let Some(e) = end {
                    at_joint.entry(e.joint).or_default().push((s, k));
                }
            }
        }
        let continues =
            |s: usize, k: usize| segments[s].ends[k].is_some_and(|e| at_joint[&e.joint].len() >= 2);
        // Start at an end where the rod does not continue; a rod without one is a ring.
        let start = segs
            .iter()
            .flat_map(|&s| [(s, 0), (s, 1)])
            .find(|&(s, k)| !continues(s, k));
        let closed = start.is_none();
        let (mut s, mut entry) = start.unwrap_or((segs[0], 0));
        let first = (s, entry);
        let mut points: Vec<P2> = Vec::new();
        let mut joints = Vec::new();
        let mut visited = 0;
        let family_b = segments[s].is_family_b();
        loop {
            visited += 1;
            let mut pts: Vec<P2> = segments[s]
                .rod
                .positions()
                .iter()
                .map(|p| to_svg([p.x, p.y]))
                .collect();
            if entry == 1 {
                pts.reverse();
            }
            let n = points.len();
            let skip = if n >= 2
                && pts.len() >= 2
                && close(pts[0], points[n - 2], tol)
                && close(pts[1], points[n - 1], tol)
            {
                2
            } else if n >= 1 && close(pts[0], points[n - 1], tol) {
                1
            } else {
                0
            };
            points.extend_from_slice(&pts[skip..]);
            if let Some(e) = segments[s].ends[entry] {
                if !joints.contains(&e.joint) {
                    joints.push(e.joint);
                }
            }
            let exit = 1 - entry;
            let Some(e) = segments[s].ends[exit] else {
                break;
            };
            if !joints.contains(&e.joint) {
                joints.push(e.joint);
            }
            let next = at_joint[&e.joint].iter().copied().find(|&(t, _)| t != s);
            match next {
                Some(nx) if nx != first && visited < segs.len() => (s, entry) = nx,
                _ => break,
            }
        }
        if visited != segs.len() {
            return Err(CutError::Broken {
                rod,
                visited,
                total: segs.len(),
            });
        }
        if closed {
            // The chain came back to its start: drop the repeated joint edge.
            let n = points.len();
            if n > 4 && close(points[n - 2], points[0], tol) && close(points[n - 1], points[1], tol)
            {
                points.truncate(n - 2);
            } else if n > 3 && close(points[n - 1], points[0], tol) {
                points.truncate(n - 1);
            }
        }
        let end_joints = if closed {
            [None, None]
        } else {
            let last = segs
                .iter()
                .flat_map(|&s| [(s, 0), (s, 1)])
                .rfind(|&(s, k)| !continues(s, k) && (s, k) != first);
            [
                segments[first.0].ends[first.1].map(|e| e.joint),
                last.and_then(|(s, k)| segments[s].ends[k].map(|e| e.joint)),
            ]
        };
        chains.push(RodChain {
            rod,
            family_b,
            points,
            closed,
            joints,
            end_joints,
        });
    }
    Ok(chains)
}

fn linkage_scale(linkage: &Linkage) -> f64 {
    let p = linkage.joint_positions();
    let (lo, hi) = bounding_box(p.iter().map(|v| [v.x, v.y]));
    (hi[0] - lo[0]).hypot(hi[1] - lo[1]).max(1e-300)
}

/// Builds the pieces of the flat `linkage` and nests them onto sheets. `rod_of_segment[s]`
/// is the rod id of segment `s`.
pub fn cut_layout(
    linkage: &Linkage,
    rod_of_segment: &[usize],
    options: &CutOptions,
) -> Result<CutLayout, CutError> {
    options.validate()?;
    let mm = options.mm_per_unit;
    let to_svg = |p: P2| [mm * p[0], -mm * p[1]];
    let outline = OutlineOptions::for_width(options.beam_width, options.joint_widening);
    let widened = options.beam_width * options.joint_widening;
    if options.hole_diameter >= widened {
        return Err(CutError::HoleTooLarge {
            diameter: options.hole_diameter,
            width: widened,
        });
    }
    let joint_positions: Vec<P2> = linkage
        .joint_positions()
        .iter()
        .map(|p| to_svg([p.x, p.y]))
        .collect();
    let chains = rod_chains(linkage, rod_of_segment, &to_svg)?;
    let mut assembled = Vec::with_capacity(chains.len());
    for chain in chains {
        assembled.push(cut_piece(chain, &joint_positions, &outline, options)?);
    }
    let sheets = nest(&assembled, options)?;
    check_spacing(&sheets, options.spacing)?;
    Ok(CutLayout {
        assembled,
        sheets,
        options: *options,
    })
}

/// The piece of one rod chain in assembled position: the centreline trimmed to the joint
/// centres at rod ends, the beam outline with its widened joints, the holes and the labels.
fn cut_piece(
    chain: RodChain,
    joint_positions: &[P2],
    outline: &OutlineOptions,
    options: &CutOptions,
) -> Result<CutPiece, CutError> {
    let mut points = chain.points;
    let s_of = |pts: &[P2], j: usize| closest_arclength(pts, chain.closed, joint_positions[j]);
    if !chain.closed {
        // A rod ending at a joint ends at the joint centre, so its round end cap is
        // concentric with the hole.
        let total = *arclengths(&points, false).last().unwrap_or(&0.0);
        let from = chain.end_joints[0].map_or(0.0, |j| s_of(&points, j));
        let to = chain.end_joints[1].map_or(total, |j| s_of(&points, j));
        if to > from {
            points = trim(&points, from, to);
        }
    }
    let joint_s: Vec<f64> = chain.joints.iter().map(|&j| s_of(&points, j)).collect();
    let loops = beam_outline(&points, chain.closed, &joint_s, outline).map_err(|source| {
        CutError::Outline {
            rod: chain.rod,
            source,
        }
    })?;
    if loops.iter().any(|l| self_intersects(l)) {
        return Err(CutError::SelfOverlap { rod: chain.rod });
    }
    let s = arclengths(&points, chain.closed);
    let baseline = Baseline {
        points: &points,
        closed: chain.closed,
        total: *s.last().unwrap_or(&0.0),
        beam_width: options.beam_width,
    };
    let family = if chain.family_b { 'B' } else { 'A' };
    let labels = piece_labels(
        &baseline,
        chain.rod,
        family,
        &chain.joints,
        &joint_s,
        options,
    );
    let holes = chain
        .joints
        .iter()
        .zip(&joint_s)
        .map(|(&j, &sj)| (baseline.at(sj).0, j))
        .collect();
    Ok(CutPiece {
        rod: chain.rod,
        family,
        loops,
        holes,
        hole_radius: 0.5 * options.hole_diameter,
        labels,
    })
}

/// A piece's centreline as the labels and holes are placed along it.
struct Baseline<'a> {
    points: &'a [P2],
    closed: bool,
    /// Total arclength.
    total: f64,
    beam_width: f64,
}

impl Baseline<'_> {
    /// Point and baseline direction (degrees) at arclength `t`.
    fn at(&self, t: f64) -> (P2, f64) {
        let (points, closed, total) = (self.points, self.closed, self.total);
        let eps = (0.25 * self.beam_width).min(0.25 * total);
        let a = point_at_arclength(points, closed, t - eps);
        let b = point_at_arclength(points, closed, t + eps);
        (
            point_at_arclength(points, closed, t),
            (b[1] - a[1]).atan2(b[0] - a[0]).to_degrees(),
        )
    }
}

/// The labels of a piece: the beam label (`R<rod> <family>`) in the middle of the longest
/// stretch between joints, and a `J<joint>` label beside every hole, towards the longer side
/// of the beam.
fn piece_labels(
    baseline: &Baseline,
    rod: usize,
    family: char,
    joints: &[usize],
    joint_s: &[f64],
    options: &CutOptions,
) -> Vec<Label> {
    let (closed, total) = (baseline.closed, baseline.total);
    let h = options.label_height;
    // The beam label sits in the middle of the longest stretch between joints.
    let mut stops: Vec<f64> = joint_s.to_vec();
    stops.push(0.0);
    stops.push(total);
    stops.sort_by(f64::total_cmp);
    let (mid, _) = stops
        .windows(2)
        .map(|w| (0.5 * (w[0] + w[1]), w[1] - w[0]))
        .fold(
            (0.5 * total, 0.0),
            |best, c| if c.1 > best.1 { c } else { best },
        );
    let (p, angle) = baseline.at(mid);
    let mut labels = vec![Label {
        at: p,
        angle_deg: upright(angle),
        text: format!("R{rod} {family}"),
    }];
    for (&j, &sj) in joints.iter().zip(joint_s) {
        // Beside the hole, towards the longer side of the beam.
        let dir = if !closed && sj > 0.5 * total {
            -1.0
        } else {
            1.0
        };
        let offset = 0.5 * options.hole_diameter + 0.3 * h;
        let (p, angle) = baseline.at(sj + dir * (offset + 0.9 * h));
        labels.push(Label {
            at: p,
            angle_deg: upright(angle),
            text: format!("J{j}"),
        });
    }
    labels
}

/// Nesting: each piece turned to its minimum-area rectangle, longer side along x, then packed
/// onto sheets by the chosen nesting. Returns the pieces per sheet.
fn nest(assembled: &[CutPiece], options: &CutOptions) -> Result<Vec<Vec<CutPiece>>, CutError> {
    let mut normalised = Vec::with_capacity(assembled.len());
    let mut sizes = Vec::with_capacity(assembled.len());
    for piece in assembled {
        let pts: Vec<P2> = piece.points().collect();
        let (angle, _) = min_area_rotation(&pts);
        let turned = rotate_to_origin(piece, angle);
        let (lo, hi) = bounding_box(turned.points());
        sizes.push([hi[0] - lo[0], hi[1] - lo[1]]);
        normalised.push(turned);
    }
    let too_large = |e: NestingError| match e {
        NestingError::TooLarge { item, w, h, uw, uh } => CutError::TooLarge {
            rod: assembled[item].rod,
            w,
            h,
            uw,
            uh,
        },
        other => CutError::Sheet(other),
    };
    let (sheet, margin, spacing) = (options.sheet, options.margin, options.spacing);
    // Per piece: sheet, quarter turns, and the corner its bounding box goes to.
    let placements: Vec<(usize, u8, P2)> = match options.nesting {
        Nesting::Shelf => shelf_pack(&sizes, sheet, margin, spacing)
            .map_err(too_large)?
            .iter()
            .map(|p| (p.sheet, u8::from(p.turned), p.corner))
            .collect(),
        Nesting::Skyline => {
            let loops: Vec<Vec<Vec<P2>>> = normalised.iter().map(|p| p.loops.clone()).collect();
            skyline_pack(&loops, sheet, margin, spacing)
                .map_err(too_large)?
                .iter()
                .map(|p| (p.sheet, p.quarter_turns, p.corner))
                .collect()
        }
    };
    let num_sheets = placements.iter().map(|p| p.0 + 1).max().unwrap_or(0);
    let mut sheets: Vec<Vec<CutPiece>> = vec![Vec::new(); num_sheets];
    for (piece, &(s, turns, c)) in normalised.iter().zip(&placements) {
        let turned = quarter_turn_to_origin(piece, turns);
        sheets[s].push(turned.map(&|p| [p[0] + c[0], p[1] + c[1]], 0.0));
    }
    Ok(sheets)
}

/// Both nestings keep the pieces `spacing` apart by construction; the outer outlines are
/// checked anyway (a piece inside another's ring counts as too close), because a cut file
/// with touching beams ruins a sheet. The tolerance absorbs the round-off of the moves.
fn check_spacing(sheets: &[Vec<CutPiece>], spacing: f64) -> Result<(), CutError> {
    let gap = spacing * (1.0 - 1e-9);
    for (k, sheet) in sheets.iter().enumerate() {
        for (i, a) in sheet.iter().enumerate() {
            for b in &sheet[i + 1..] {
                if polygons_closer_than(a.outer(), b.outer(), gap) {
                    return Err(CutError::Overlap {
                        a: a.rod,
                        b: b.rod,
                        sheet: k + 1,
                    });
                }
            }
        }
    }
    Ok(())
}

/// `piece` turned by `k` exact quarter turns and moved so that its bounding box starts at the
/// origin.
fn quarter_turn_to_origin(piece: &CutPiece, k: u8) -> CutPiece {
    let turned = piece.map(&|p| quarter_turn(p, k), 90.0 * f64::from(k % 4));
    let (lo, _) = bounding_box(turned.points());
    turned.map(&|p| [p[0] - lo[0], p[1] - lo[1]], 0.0)
}

/// `piece` rotated by `angle` (radians, counter-clockwise in a y-up reading of the
/// coordinates) and moved so that its bounding box starts at the origin.
fn rotate_to_origin(piece: &CutPiece, angle: f64) -> CutPiece {
    let (c, s) = (angle.cos(), angle.sin());
    let rot = move |p: P2| [c * p[0] - s * p[1], s * p[0] + c * p[1]];
    // In the y-down SVG frame this rotation turns text baselines by `angle` as well.
    let rotated = piece.map(&rot, angle.to_degrees());
    let (lo, _) = bounding_box(rotated.points());
    rotated.map(&|p| [p[0] - lo[0], p[1] - lo[1]], 0.0)
}

/// Cut options of a job in cm with 1 cm wide beams (10 mm) on the default 600 × 400 mm sheet,
/// skyline nesting, 4 mm labels: the fixture of this module's and the exporters' tests.
#[cfg(test)]
pub(crate) fn test_options_cm() -> CutOptions {
    CutOptions {
        mm_per_unit: 10.0,
        beam_width: 10.0,
        joint_widening: 1.6,
        hole_diameter: 3.0,
        sheet: [600.0, 400.0],
        margin: 5.0,
        spacing: 3.0,
        label_height: 4.0,
        nesting: Nesting::Skyline,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::outline::{point_in_polygon, self_intersects, signed_area};
    use crate::linkage::model::tests::load;

    fn options() -> CutOptions {
        test_options_cm()
    }

    /// dome02's stored flat state (cm, 1 cm wide beams): one piece per rod, every joint of a
    /// rod drilled once, holes inside their outlines, outlines simple, and the nested copies
    /// congruent to the assembled ones with the same orientation (rotated, never mirrored),
    /// inside their sheets and apart from each other.
    #[test]
    fn dome02_pieces_nest_without_overlap() {
        let (r, flat) = load("dome02", "flat_initial");
        let rods = r.rod_of_segment();
        for nesting in [Nesting::Skyline, Nesting::Shelf] {
            let layout = cut_layout(
                &flat,
                &rods,
                &CutOptions {
                    nesting,
                    ..options()
                },
            )
            .unwrap();
            let sheets = layout.sheets.len();
            // 16 congruent 357 × 161 mm arcs: two per sheet in shelves, stacked by skyline.
            let expected = if nesting == Nesting::Shelf { 8 } else { 4 };
            assert!(sheets <= expected, "{nesting:?}: {sheets} sheets");
            check_dome02_layout(&flat, &rods, &layout);
        }
    }

    fn check_dome02_layout(flat: &Linkage, rods: &[usize], layout: &CutLayout) {
        let num_rods = rods.iter().max().unwrap() + 1;
        assert_eq!(layout.assembled.len(), num_rods);
        // Every joint joins two rods: 2 × #J holes in all.
        let holes: usize = layout.assembled.iter().map(|p| p.holes.len()).sum();
        assert_eq!(holes, 2 * flat.joints().len());
        let nested: Vec<&CutPiece> = layout.sheets.iter().flatten().collect();
        assert_eq!(nested.len(), num_rods);
        for piece in &layout.assembled {
            assert_eq!(piece.loops.len(), 1, "dome02 has no closed rods");
            assert!(!self_intersects(&piece.loops[0]), "beam {}", piece.rod);
            for (c, j) in &piece.holes {
                assert!(
                    point_in_polygon(*c, &piece.loops[0]),
                    "hole J{j} of beam {}",
                    piece.rod
                );
            }
            let twin = nested.iter().find(|p| p.rod == piece.rod).unwrap();
            let (a, b) = (signed_area(&piece.loops[0]), signed_area(&twin.loops[0]));
            assert!(
                (a - b).abs() <= 1e-9 * a.abs(),
                "beam {}: area {a} vs {b}",
                piece.rod
            );
        }
        let [w, h] = layout.options.sheet;
        for sheet in &layout.sheets {
            for p in sheet {
                let (lo, hi) = bounding_box(p.points());
                assert!(lo[0] >= 5.0 - 1e-9 && lo[1] >= 5.0 - 1e-9, "{lo:?}");
                assert!(hi[0] <= w - 5.0 + 1e-9 && hi[1] <= h - 5.0 + 1e-9, "{hi:?}");
            }
            for (i, a) in sheet.iter().enumerate() {
                for b in &sheet[i + 1..] {
                    assert!(!polygons_closer_than(
                        a.outer(),
                        b.outer(),
                        3.0 * (1.0 - 1e-9)
                    ));
                }
            }
        }
    }

    #[test]
    fn oversized_beams_and_holes_are_refused() {
        let (r, flat) = load("dome02", "flat_initial");
        let rods = r.rod_of_segment();
        let small = CutOptions {
            sheet: [100.0, 80.0],
            ..options()
        };
        let err = cut_layout(&flat, &rods, &small).unwrap_err();
        assert!(matches!(err, CutError::TooLarge { .. }), "{err}");
        let holes = CutOptions {
            hole_diameter: 20.0,
            ..options()
        };
        let err = cut_layout(&flat, &rods, &holes).unwrap_err();
        assert!(matches!(err, CutError::HoleTooLarge { .. }), "{err}");
    }
}
