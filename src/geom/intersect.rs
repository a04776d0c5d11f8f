//! Planar self-intersection test of a layout (docs/design/MATH.md §12: every layout must be an
//! injective flat embedding). Input: one 2D polyline per segment with its curve and joints. Rules:
//!
//! * segments that share a joint may touch or cross only within `joint_radius` of that joint
//!   (their polylines meet at the joint, and A/B rods pass over each other there);
//! * this holds for consecutive segments of one curve too, so a curve may not cross itself
//!   anywhere else; a segment's own non-adjacent edges may not touch at all, adjacent edges may
//!   not fold back onto each other;
//! * segments without a common joint may not touch at all.
//!
//! Orientation signs are exact (floating-point filter, then an exact expansion sum), so the
//! decision "touch or not" never depends on round-off. Candidate edge pairs come from a uniform
//! grid (about one cell per edge), so layouts with ~10⁴ edges take milliseconds.

use thiserror::Error;

use super::network::PlanarDesign;

/// One segment's polyline with its topology.
#[derive(Clone, Copy, Debug)]
pub struct SegmentPolyline<'a> {
    /// Curve the segment belongs to.
    pub curve: usize,
    pub start_joint: usize,
    pub end_joint: usize,
    /// At least two points, from the start joint to the end joint.
    pub points: &'a [[f64; 2]],
}

/// A forbidden contact between two segments (`segment_a ≤ segment_b`; equal for a segment that
/// intersects itself), naming the polyline edges and a contact point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Crossing {
    pub segment_a: usize,
    pub segment_b: usize,
    pub edge_a: usize,
    pub edge_b: usize,
    pub point: [f64; 2],
}

#[derive(Debug, Error, PartialEq)]
pub enum IntersectError {
    #[error("segment {segment} has {count} polyline point(s); need at least 2")]
    TooFewPoints { segment: usize, count: usize },
    #[error("segment {segment}, point {point} is not finite")]
    NonFinite { segment: usize, point: usize },
    #[error("joint radius {0} must be finite and non-negative")]
    InvalidRadius(f64),
    #[error("{given} polylines for {expected} segments")]
    PolylineCount { given: usize, expected: usize },
}

/// Pairs the design's segments (global order) with caller-supplied polylines.
pub fn design_segments<'a>(
    design: &PlanarDesign,
    polylines: &'a [Vec<[f64; 2]>],
) -> Result<Vec<SegmentPolyline<'a>>, IntersectError> {
    let segs = design.network.segments();
    if segs.len() != polylines.len() {
        return Err(IntersectError::PolylineCount {
            given: polylines.len(),
            expected: segs.len(),
        });
    }
    Ok(segs
        .iter()
        .zip(polylines)
        .map(|(s, p)| SegmentPolyline {
            curve: s.curve,
            start_joint: s.start_joint,
            end_joint: s.end_joint,
            points: p,
        })
        .collect())
}

// ---------------------------------------------------------------------------------------------
// Exact orientation predicate.

fn two_sum(a: f64, b: f64) -> (f64, f64) {
    let s = a + b;
    let bb = s - a;
    (s, (a - (s - bb)) + (b - bb))
}

fn two_prod(a: f64, b: f64) -> (f64, f64) {
    let p = a * b;
    (p, a.mul_add(b, -p))
}

/// Sign of `(a − c) × (b − c)`: +1 counter-clockwise, −1 clockwise, 0 collinear — exact.
pub fn orient2d(a: [f64; 2], b: [f64; 2], c: [f64; 2]) -> i32 {
    let l = (a[0] - c[0]) * (b[1] - c[1]);
    let r = (a[1] - c[1]) * (b[0] - c[0]);
    let det = l - r;
    // Shewchuk's first-stage bound (3 + 16ε)ε·(|l| + |r|) with ε = 2⁻⁵³.
    let eps = f64::EPSILON * 0.5;
    let bound = (3.0 + 16.0 * eps) * eps * (l.abs() + r.abs());
    if det > bound {
        return 1;
    }
    if -det > bound {
        return -1;
    }
    // Exact: expand into six products (c_x c_y cancels) and sum the 12 exact parts with
    // Shewchuk's grow-expansion; the sign is that of the largest non-zero component.
    let terms = [
        two_prod(a[0], b[1]),
        two_prod(-a[0], c[1]),
        two_prod(-c[0], b[1]),
        two_prod(-a[1], b[0]),
        two_prod(a[1], c[0]),
        two_prod(c[1], b[0]),
    ];
    let mut e = [0.0f64; 13];
    let mut len = 0usize;
    for (hi, lo) in terms {
        for x in [lo, hi] {
            let mut q = x;
            for comp in e.iter_mut().take(len) {
                let (s, h) = two_sum(q, *comp);
                *comp = h;
                q = s;
            }
            e[len] = q;
            len += 1;
        }
    }
    match e[..len].iter().rev().find(|&&v| v != 0.0) {
        Some(&v) if v > 0.0 => 1,
        Some(_) => -1,
        None => 0,
    }
}

/// Contact of two closed segments: none, one point, or a collinear overlap (two end points).
#[derive(Clone, Copy, Debug, PartialEq)]
enum Contact {
    Point([f64; 2]),
    Overlap([f64; 2], [f64; 2]),
}

fn on_segment_collinear(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> bool {
    p[0] >= a[0].min(b[0])
        && p[0] <= a[0].max(b[0])
        && p[1] >= a[1].min(b[1])
        && p[1] <= a[1].max(b[1])
}

/// Whether the closed segments `p1p2` and `q1q2` meet (crossing, touching or overlapping),
/// decided with the exact orientation predicate.
pub fn segments_meet(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> bool {
    segment_contact(p1, p2, q1, q2).is_some()
}

fn segment_contact(p1: [f64; 2], p2: [f64; 2], q1: [f64; 2], q2: [f64; 2]) -> Option<Contact> {
    let d1 = orient2d(q1, q2, p1);
    let d2 = orient2d(q1, q2, p2);
    let d3 = orient2d(p1, p2, q1);
    let d4 = orient2d(p1, p2, q2);
    if d1 * d2 < 0 && d3 * d4 < 0 {
        let r = [p2[0] - p1[0], p2[1] - p1[1]];
        let s = [q2[0] - q1[0], q2[1] - q1[1]];
        let den = r[0] * s[1] - r[1] * s[0];
        let t = ((q1[0] - p1[0]) * s[1] - (q1[1] - p1[1]) * s[0]) / den;
        let t = if t.is_finite() {
            t.clamp(0.0, 1.0)
        } else {
            0.5
        };
        return Some(Contact::Point([p1[0] + t * r[0], p1[1] + t * r[1]]));
    }
    if d1 == 0 && d2 == 0 && d3 == 0 && d4 == 0 {
        // Collinear (or degenerate): overlap of the projections on the dominant axis.
        let axis = if (p2[0] - p1[0]).abs() + (q2[0] - q1[0]).abs()
            >= (p2[1] - p1[1]).abs() + (q2[1] - q1[1]).abs()
        {
            0
        } else {
            1
        };
        let (pa, pb) = if p1[axis] <= p2[axis] {
            (p1, p2)
        } else {
            (p2, p1)
        };
        let (qa, qb) = if q1[axis] <= q2[axis] {
            (q1, q2)
        } else {
            (q2, q1)
        };
        let lo = if pa[axis] >= qa[axis] { pa } else { qa };
        let hi = if pb[axis] <= qb[axis] { pb } else { qb };
        if lo[axis] > hi[axis] {
            return None;
        }
        // Degenerate point segments: require the point to be on the other segment.
        if !(on_segment_collinear(lo, p1, p2) && on_segment_collinear(lo, q1, q2)) {
            return None;
        }
        return Some(if lo == hi {
            Contact::Point(lo)
        } else {
            Contact::Overlap(lo, hi)
        });
    }
    // Touching: an end point lies on the other segment.
    for (o, pt, a, b) in [
        (d1, p1, q1, q2),
        (d2, p2, q1, q2),
        (d3, q1, p1, p2),
        (d4, q2, p1, p2),
    ] {
        if o == 0 && on_segment_collinear(pt, a, b) {
            return Some(Contact::Point(pt));
        }
    }
    None
}

// ---------------------------------------------------------------------------------------------

struct Edge {
    seg: u32,
    index: u32,
    p0: [f64; 2],
    p1: [f64; 2],
    /// Cell range (inclusive) covered by the edge's bounding box.
    cx0: u32,
    cy0: u32,
    cx1: u32,
    cy1: u32,
}

fn dist2(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

/// Checks one pair of edges against the rules; returns the contact point of a violation.
fn violation(segs: &[SegmentPolyline], ea: &Edge, eb: &Edge, r2: f64) -> Option<[f64; 2]> {
    let (sa, sb) = (&segs[ea.seg as usize], &segs[eb.seg as usize]);
    if ea.seg == eb.seg {
        let gap = ea.index.abs_diff(eb.index);
        if gap == 1 {
            // Adjacent edges share a vertex; only a fold-back (collinear, opposite) is wrong.
            let (first, second) = if ea.index < eb.index {
                (ea, eb)
            } else {
                (eb, ea)
            };
            let u = [first.p1[0] - first.p0[0], first.p1[1] - first.p0[1]];
            let v = [second.p1[0] - second.p0[0], second.p1[1] - second.p0[1]];
            if orient2d(first.p0, first.p1, second.p1) == 0 && u[0] * v[0] + u[1] * v[1] < 0.0 {
                return Some(first.p1);
            }
            return None;
        }
        return segment_contact(ea.p0, ea.p1, eb.p0, eb.p1).map(|c| match c {
            Contact::Point(p) | Contact::Overlap(p, _) => p,
        });
    }
    let contact = segment_contact(ea.p0, ea.p1, eb.p0, eb.p1)?;
    // Shared joints, located at segment a's polyline end at that joint.
    let mut shared: [Option<[f64; 2]>; 2] = [None, None];
    let ends_a = [
        (sa.start_joint, sa.points[0]),
        (sa.end_joint, sa.points[sa.points.len() - 1]),
    ];
    for (k, (ja, pa)) in ends_a.into_iter().enumerate() {
        if ja == sb.start_joint || ja == sb.end_joint {
            shared[k] = Some(pa);
        }
    }
    let near = |p: [f64; 2]| shared.iter().flatten().any(|&j| dist2(p, j) <= r2);
    match contact {
        Contact::Point(p) => (!near(p)).then_some(p),
        Contact::Overlap(p, q) => {
            if near(p) && near(q) {
                None
            } else if near(p) {
                Some(q)
            } else {
                Some(p)
            }
        }
    }
}

/// Visits every violation (unordered) until `visit` returns `false`.
fn scan(
    segs: &[SegmentPolyline],
    joint_radius: f64,
    visit: &mut dyn FnMut(Crossing) -> bool,
) -> Result<(), IntersectError> {
    if !(joint_radius >= 0.0 && joint_radius.is_finite()) {
        return Err(IntersectError::InvalidRadius(joint_radius));
    }
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    let mut num_edges = 0usize;
    for (s, seg) in segs.iter().enumerate() {
        if seg.points.len() < 2 {
            return Err(IntersectError::TooFewPoints {
                segment: s,
                count: seg.points.len(),
            });
        }
        for (i, p) in seg.points.iter().enumerate() {
            if !(p[0].is_finite() && p[1].is_finite()) {
                return Err(IntersectError::NonFinite {
                    segment: s,
                    point: i,
                });
            }
            for k in 0..2 {
                lo[k] = lo[k].min(p[k]);
                hi[k] = hi[k].max(p[k]);
            }
        }
        num_edges += seg.points.len() - 1;
    }
    if num_edges == 0 {
        return Ok(());
    }
    // About one cell per edge, at most 2048 per axis.
    let w = (hi[0] - lo[0]).max(0.0);
    let h = (hi[1] - lo[1]).max(0.0);
    let mut cell =
        ((w.max(f64::MIN_POSITIVE) * h.max(f64::MIN_POSITIVE)) / num_edges as f64).sqrt();
    cell = cell.max(w.max(h) / 2048.0).max(f64::MIN_POSITIVE);
    let nx = ((w / cell).floor() as usize + 1).min(2048);
    let ny = ((h / cell).floor() as usize + 1).min(2048);
    let to_cell = |x: f64, k: usize, n: usize| -> u32 {
        (((x - lo[k]) / cell).floor().max(0.0) as usize).min(n - 1) as u32
    };
    let mut edges = Vec::with_capacity(num_edges);
    for (s, seg) in segs.iter().enumerate() {
        for (i, e) in seg.points.windows(2).enumerate() {
            let (p0, p1) = (e[0], e[1]);
            edges.push(Edge {
                seg: s as u32,
                index: i as u32,
                p0,
                p1,
                cx0: to_cell(p0[0].min(p1[0]), 0, nx),
                cy0: to_cell(p0[1].min(p1[1]), 1, ny),
                cx1: to_cell(p0[0].max(p1[0]), 0, nx),
                cy1: to_cell(p0[1].max(p1[1]), 1, ny),
            });
        }
    }
    // Bucket edges into cells (CSR layout: counts, prefix sums, fill).
    let mut start = vec![0u32; nx * ny + 1];
    for e in &edges {
        for cy in e.cy0..=e.cy1 {
            for cx in e.cx0..=e.cx1 {
                start[cy as usize * nx + cx as usize + 1] += 1;
            }
        }
    }
    for i in 0..nx * ny {
        start[i + 1] += start[i];
    }
    let mut fill = start.clone();
    let mut items = vec![0u32; start[nx * ny] as usize];
    for (ei, e) in edges.iter().enumerate() {
        for cy in e.cy0..=e.cy1 {
            for cx in e.cx0..=e.cx1 {
                let c = cy as usize * nx + cx as usize;
                items[fill[c] as usize] = ei as u32;
                fill[c] += 1;
            }
        }
    }
    let r2 = joint_radius * joint_radius;
    for cy in 0..ny {
        for cx in 0..nx {
            let c = cy * nx + cx;
            let bucket = &items[start[c] as usize..start[c + 1] as usize];
            for (k, &i) in bucket.iter().enumerate() {
                let ea = &edges[i as usize];
                for &j in &bucket[k + 1..] {
                    let eb = &edges[j as usize];
                    // Test each pair only in the first cell both cover.
                    if ea.cx0.max(eb.cx0) as usize != cx || ea.cy0.max(eb.cy0) as usize != cy {
                        continue;
                    }
                    if ea.p0[0].max(ea.p1[0]) < eb.p0[0].min(eb.p1[0])
                        || eb.p0[0].max(eb.p1[0]) < ea.p0[0].min(ea.p1[0])
                        || ea.p0[1].max(ea.p1[1]) < eb.p0[1].min(eb.p1[1])
                        || eb.p0[1].max(eb.p1[1]) < ea.p0[1].min(ea.p1[1])
                    {
                        continue;
                    }
                    if let Some(point) = violation(segs, ea, eb, r2) {
                        let (a, b) = if (ea.seg, ea.index) <= (eb.seg, eb.index) {
                            (ea, eb)
                        } else {
                            (eb, ea)
                        };
                        let keep_going = visit(Crossing {
                            segment_a: a.seg as usize,
                            segment_b: b.seg as usize,
                            edge_a: a.index as usize,
                            edge_b: b.index as usize,
                            point,
                        });
                        if !keep_going {
                            return Ok(());
                        }
                    }
                }
            }
        }
    }
    Ok(())
}

fn key(c: &Crossing) -> (usize, usize, usize, usize) {
    (c.segment_a, c.segment_b, c.edge_a, c.edge_b)
}

/// The first forbidden contact in the order (segment_a, segment_b, edge_a, edge_b), or `None`
/// if the layout is a valid embedding under the module's rules.
pub fn first_crossing(
    segs: &[SegmentPolyline],
    joint_radius: f64,
) -> Result<Option<Crossing>, IntersectError> {
    let mut best: Option<Crossing> = None;
    scan(segs, joint_radius, &mut |c| {
        if best.as_ref().is_none_or(|b| key(&c) < key(b)) {
            best = Some(c);
        }
        true
    })?;
    Ok(best)
}

/// Up to `limit` forbidden contacts, sorted as in [`first_crossing`] (the scan stops once
/// `limit` are found, so with a limit they are the first found, not necessarily the smallest).
pub fn crossings(
    segs: &[SegmentPolyline],
    joint_radius: f64,
    limit: usize,
) -> Result<Vec<Crossing>, IntersectError> {
    let mut out = Vec::new();
    if limit == 0 {
        return Ok(out);
    }
    scan(segs, joint_radius, &mut |c| {
        out.push(c);
        out.len() < limit
    })?;
    out.sort_by_key(key);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn orientation_is_exact_on_near_degenerate_input() {
        // Points on the line y = x with coordinates that are not exactly representable sums:
        // the naive determinant can have the wrong sign; the exact one must say collinear.
        let a = [0.1, 0.1];
        let b = [0.3, 0.3];
        let c = [1e17, 1e17];
        assert_eq!(orient2d(a, b, c), 0);
        assert_eq!(orient2d([0.0, 0.0], [1.0, 0.0], [0.5, 1e-300]), 1);
        assert_eq!(orient2d([0.0, 0.0], [1.0, 0.0], [0.5, -1e-300]), -1);
        // A point one ulp to the right of the line y = x (seen from a to b: clockwise).
        let p = [0.5 + f64::EPSILON, 0.5];
        assert_eq!(orient2d([12.0, 12.0], [24.0, 24.0], p), -1);
        assert_eq!(orient2d([12.0, 12.0], [24.0, 24.0], [0.5, 0.5]), 0);
    }

    #[test]
    fn orientation_matches_exact_integer_arithmetic() {
        // Oracle: coordinates are multiples of 2⁻³⁰ below 2⁸, so scaled by 2³⁰ they are exact
        // integers < 2³⁸ and the determinant is exact in i128. Points are placed on a line and
        // then nudged by a few units of 2⁻³⁰ (near-degenerate, where naive evaluation fails).
        let mut state = 99u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            state >> 34
        };
        let q = (1u64 << 30) as f64;
        let mut signs = [0usize; 3];
        for _ in 0..20000 {
            let a = [(rnd() % (1 << 37)) as i128, (rnd() % (1 << 37)) as i128];
            let d = [
                (rnd() % (1 << 20)) as i128 - (1 << 19),
                (rnd() % (1 << 20)) as i128 - (1 << 19),
            ];
            let t = (rnd() % 64) as i128;
            let b = [a[0] + d[0], a[1] + d[1]];
            let c = [
                a[0] + t * d[0] + (rnd() % 3) as i128 - 1,
                a[1] + t * d[1] + (rnd() % 3) as i128 - 1,
            ];
            let exact =
                ((a[0] - c[0]) * (b[1] - c[1]) - (a[1] - c[1]) * (b[0] - c[0])).signum() as i32;
            let f = |p: [i128; 2]| [p[0] as f64 / q, p[1] as f64 / q];
            assert_eq!(orient2d(f(a), f(b), f(c)), exact, "{a:?} {b:?} {c:?}");
            signs[(exact + 1) as usize] += 1;
        }
        // The set exercises all three outcomes.
        assert!(signs.iter().all(|&n| n > 100), "{signs:?}");
    }

    #[test]
    fn contact_kinds() {
        let c = segment_contact([0., 0.], [2., 2.], [0., 2.], [2., 0.]);
        assert_eq!(c, Some(Contact::Point([1.0, 1.0])));
        assert_eq!(
            segment_contact([0., 0.], [1., 0.], [1., 0.], [2., 1.]),
            Some(Contact::Point([1.0, 0.0]))
        );
        assert_eq!(
            segment_contact([0., 0.], [2., 0.], [1., 0.], [3., 0.]),
            Some(Contact::Overlap([1.0, 0.0], [2.0, 0.0]))
        );
        assert_eq!(
            segment_contact([0., 0.], [1., 0.], [2., 0.], [3., 0.]),
            None
        );
        assert_eq!(
            segment_contact([0., 0.], [1., 0.], [0., 1.], [1., 1.]),
            None
        );
    }

    fn seg(curve: usize, s: usize, e: usize, pts: &[[f64; 2]]) -> SegmentPolyline<'_> {
        SegmentPolyline {
            curve,
            start_joint: s,
            end_joint: e,
            points: pts,
        }
    }

    #[test]
    fn shared_joint_rules() {
        // Two segments meeting at joint 0 at the origin; B wiggles across A near the joint.
        let a = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]];
        let b_near = [[0.0, 0.0], [0.05, 0.02], [0.08, -0.02], [0.5, 1.0]];
        let b_far = [[0.0, 0.0], [0.5, 0.5], [0.9, -0.5], [1.5, 1.0]];
        let segs = [seg(0, 0, 1, &a), seg(1, 0, 2, &b_near)];
        // Crossing at x ≈ 0.065, inside a 0.1 radius: allowed; with radius 0.01: reported.
        assert_eq!(first_crossing(&segs, 0.1).unwrap(), None);
        let c = first_crossing(&segs, 0.01).unwrap().unwrap();
        assert_eq!((c.segment_a, c.segment_b, c.edge_a, c.edge_b), (0, 1, 0, 1));
        assert!((c.point[0] - 0.065).abs() < 1e-12 && c.point[1] == 0.0);
        let segs = [seg(0, 0, 1, &a), seg(1, 0, 2, &b_far)];
        let c = first_crossing(&segs, 0.1).unwrap().unwrap();
        // Edge (0.5,0.5)→(0.9,−0.5) meets y = 0 at x = 0.7.
        assert!((c.point[0] - 0.7).abs() < 1e-12);
        // Without a shared joint even the touching at the origin counts.
        let b_touch = [[0.0, 0.0], [0.0, 1.0]];
        let segs = [seg(0, 0, 1, &a), seg(1, 3, 2, &b_touch)];
        assert_eq!(
            first_crossing(&segs, 0.1).unwrap().unwrap().point,
            [0.0, 0.0]
        );
    }

    #[test]
    fn self_intersections() {
        // A loop inside one segment.
        let looped = [[0.0, 0.0], [2.0, 0.0], [1.0, 1.0], [1.0, -1.0]];
        let segs = [seg(0, 0, 1, &looped)];
        let c = first_crossing(&segs, 0.1).unwrap().unwrap();
        assert_eq!((c.segment_a, c.segment_b, c.edge_a, c.edge_b), (0, 0, 0, 2));
        // Fold-back of adjacent edges.
        let fold = [[0.0, 0.0], [2.0, 0.0], [1.0, 0.0]];
        assert!(first_crossing(&[seg(0, 0, 1, &fold)], 0.1)
            .unwrap()
            .is_some());
        // Consecutive segments of one curve crossing far from their shared joint.
        let s0 = [[0.0, 0.0], [2.0, 0.0]];
        let s1 = [[2.0, 0.0], [2.0, 1.0], [1.0, -1.0]];
        assert!(first_crossing(&[seg(0, 0, 1, &s0), seg(0, 1, 2, &s1)], 0.1)
            .unwrap()
            .is_some());
        let s1ok = [[2.0, 0.0], [3.0, 1.0]];
        assert_eq!(
            first_crossing(&[seg(0, 0, 1, &s0), seg(0, 1, 2, &s1ok)], 0.1).unwrap(),
            None
        );
    }

    #[test]
    fn input_validation() {
        let one = [[0.0, 0.0]];
        assert_eq!(
            first_crossing(&[seg(0, 0, 1, &one)], 0.1),
            Err(IntersectError::TooFewPoints {
                segment: 0,
                count: 1
            })
        );
        let nan = [[0.0, 0.0], [f64::NAN, 0.0]];
        assert_eq!(
            first_crossing(&[seg(0, 0, 1, &nan)], 0.1),
            Err(IntersectError::NonFinite {
                segment: 0,
                point: 1
            })
        );
        let ok = [[0.0, 0.0], [1.0, 0.0]];
        assert_eq!(
            first_crossing(&[seg(0, 0, 1, &ok)], -1.0),
            Err(IntersectError::InvalidRadius(-1.0))
        );
    }

    #[test]
    fn grid_agrees_with_brute_force_on_random_segments() {
        // Random short segments in a box: compare the set of violating pairs with an O(n²) scan.
        let mut state = 12345u64;
        let mut rnd = || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let polys: Vec<Vec<[f64; 2]>> = (0..300)
            .map(|_| {
                let (x, y) = (10.0 * rnd(), 10.0 * rnd());
                vec![[x, y], [x + rnd() - 0.5, y + rnd() - 0.5]]
            })
            .collect();
        let segs: Vec<SegmentPolyline> = polys
            .iter()
            .enumerate()
            .map(|(i, p)| seg(i, 2 * i, 2 * i + 1, p))
            .collect();
        let found = crossings(&segs, 0.0, usize::MAX).unwrap();
        let mut brute = Vec::new();
        for i in 0..polys.len() {
            for j in i + 1..polys.len() {
                if segment_contact(polys[i][0], polys[i][1], polys[j][0], polys[j][1]).is_some() {
                    brute.push((i, j));
                }
            }
        }
        let got: Vec<(usize, usize)> = found.iter().map(|c| (c.segment_a, c.segment_b)).collect();
        assert!(!brute.is_empty());
        assert_eq!(got, brute);
        assert_eq!(
            first_crossing(&segs, 0.0)
                .unwrap()
                .map(|c| (c.segment_a, c.segment_b)),
            Some(brute[0])
        );
    }
}
