//! Planar beam outlines for laser cutting and the polygon tests they need: a centreline offset
//! by a varying half width (widened around joints), round end caps, rotated bounding
//! rectangles and polygon overlap tests. Units are whatever the caller uses (mm for cutting).

use super::intersect::segments_meet;

pub type P2 = [f64; 2];

fn sub(a: P2, b: P2) -> P2 {
    [a[0] - b[0], a[1] - b[1]]
}

fn cross(a: P2, b: P2) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

fn norm(a: P2) -> f64 {
    a[0].hypot(a[1])
}

/// How a beam's cut outline is built from its centreline.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OutlineOptions {
    /// Half the in-plane width of the beam.
    pub half_width: f64,
    /// Width multiplier at a joint (≥ 1): the beam is `joint_widening × width` wide there.
    pub joint_widening: f64,
    /// Along the beam, the full widening holds within this distance of a joint centre and
    /// then tapers back to the plain width over the same distance again (a cosine blend).
    pub widening_reach: f64,
    /// Resampling step along the centreline.
    pub step: f64,
    /// Points on each half-circle end cap.
    pub cap_points: usize,
}

impl OutlineOptions {
    /// Defaults for a beam of in-plane width `width`: the widened pad is as long as it is
    /// wide (`reach` = the widened half width), the step a quarter of the width.
    pub fn for_width(width: f64, joint_widening: f64) -> Self {
        let half_width = 0.5 * width;
        OutlineOptions {
            half_width,
            joint_widening,
            widening_reach: half_width * joint_widening,
            step: 0.25 * width,
            cap_points: 16,
        }
    }

    /// Half width at arclength distance `d` from the nearest joint centre.
    pub fn half_width_at(&self, d: f64) -> f64 {
        let extra = self.half_width * (self.joint_widening - 1.0);
        let reach = self.widening_reach;
        let blend = if d <= reach {
            1.0
        } else if d < 2.0 * reach {
            0.5 * (1.0 + (std::f64::consts::PI * (d - reach) / reach).cos())
        } else {
            0.0
        };
        self.half_width + extra * blend
    }
}

/// Why an outline cannot be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum OutlineError {
    #[error("the centreline has fewer than two distinct points")]
    Degenerate,
    #[error(
        "the centreline bends with a radius of {radius:.3} at arclength {at:.3}, tighter than the beam's half width {half_width:.3} there: the offset outline would fold onto itself"
    )]
    Folds {
        radius: f64,
        at: f64,
        half_width: f64,
    },
}

/// Cumulative arclength of a polyline (`closed` adds the closing edge as a last entry).
pub fn arclengths(points: &[P2], closed: bool) -> Vec<f64> {
    let mut s = Vec::with_capacity(points.len() + 1);
    s.push(0.0);
    let n = points.len();
    let edges = if closed { n } else { n.saturating_sub(1) };
    for i in 0..edges {
        let d = norm(sub(points[(i + 1) % n], points[i]));
        s.push(s[i] + d);
    }
    s
}

/// The point at arclength `t` of a polyline with cumulative arclengths `s`.
fn point_at(points: &[P2], s: &[f64], t: f64) -> P2 {
    let n = points.len();
    let edges = s.len() - 1;
    let i = match s.partition_point(|&x| x <= t) {
        0 => 0,
        k => (k - 1).min(edges - 1),
    };
    let len = s[i + 1] - s[i];
    let u = if len > 0.0 {
        ((t - s[i]) / len).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let (a, b) = (points[i], points[(i + 1) % n]);
    [a[0] + u * (b[0] - a[0]), a[1] + u * (b[1] - a[1])]
}

/// The point at arclength `t` (wrapped around for a closed polyline, clamped otherwise).
pub fn point_at_arclength(points: &[P2], closed: bool, t: f64) -> P2 {
    let s = arclengths(points, closed);
    let total = *s.last().unwrap_or(&0.0);
    let t = if closed && total > 0.0 {
        t.rem_euclid(total)
    } else {
        t.clamp(0.0, total)
    };
    point_at(points, &s, t)
}

/// Projection of `p` on the closed segment `ab`: the parameter `u ∈ [0, 1]` of the closest
/// point and that point.
fn project_on_segment(p: P2, a: P2, b: P2) -> (f64, P2) {
    let ab = sub(b, a);
    let len2 = ab[0] * ab[0] + ab[1] * ab[1];
    let u = if len2 > 0.0 {
        (((p[0] - a[0]) * ab[0] + (p[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (u, [a[0] + u * ab[0], a[1] + u * ab[1]])
}

/// Arclength of the point of the polyline closest to `p`.
pub fn closest_arclength(points: &[P2], closed: bool, p: P2) -> f64 {
    let s = arclengths(points, closed);
    let n = points.len();
    let mut best = (f64::INFINITY, 0.0);
    for i in 0..s.len() - 1 {
        let (u, q) = project_on_segment(p, points[i], points[(i + 1) % n]);
        let d = norm(sub(p, q));
        if d < best.0 {
            best = (d, s[i] + u * (s[i + 1] - s[i]));
        }
    }
    best.1
}

/// The cut outline of one beam: for an open centreline one closed loop (left offset, end cap,
/// right offset, start cap); for a closed centreline two loops (the two offsets). `joints`
/// are the arclengths of the joint centres along the centreline (widening centres). Loops are
/// returned without repeating their first point.
pub fn beam_outline(
    centerline: &[P2],
    closed: bool,
    joints: &[f64],
    opts: &OutlineOptions,
) -> Result<Vec<Vec<P2>>, OutlineError> {
    let s = arclengths(centerline, closed);
    let total = *s.last().unwrap_or(&0.0);
    if centerline.len() < 2 || total <= 0.0 {
        return Err(OutlineError::Degenerate);
    }
    // Uniform resampling keeps the widening blend smooth whatever the input spacing.
    let intervals = ((total / opts.step).ceil() as usize).max(2);
    let h = total / intervals as f64;
    let count = if closed { intervals } else { intervals + 1 };
    let samples: Vec<P2> = (0..count)
        .map(|k| point_at(centerline, &s, k as f64 * h))
        .collect();
    let distance_to_joint = |t: f64| {
        joints
            .iter()
            .map(|&j| {
                let d = (t - j).abs();
                if closed {
                    d.min(total - d)
                } else {
                    d
                }
            })
            .fold(f64::INFINITY, f64::min)
    };
    let mut left = Vec::with_capacity(count);
    let mut right = Vec::with_capacity(count);
    let mut tangents = Vec::with_capacity(count);
    for k in 0..count {
        let (prev, next) = if closed {
            (samples[(k + count - 1) % count], samples[(k + 1) % count])
        } else {
            (
                samples[k.saturating_sub(1)],
                samples[(k + 1).min(count - 1)],
            )
        };
        let d = sub(next, prev);
        let l = norm(d);
        if l == 0.0 {
            return Err(OutlineError::Degenerate);
        }
        let t = [d[0] / l, d[1] / l];
        let n = [-t[1], t[0]];
        let w = opts.half_width_at(distance_to_joint(k as f64 * h));
        let p = samples[k];
        left.push([p[0] + w * n[0], p[1] + w * n[1]]);
        right.push([p[0] - w * n[0], p[1] - w * n[1]]);
        tangents.push((t, w));
        // Discrete curvature from the turning angle between neighbouring chords.
        let interior = closed || (k > 0 && k + 1 < count);
        if interior {
            let a = sub(p, prev);
            let b = sub(next, p);
            let turn = cross(a, b).atan2(a[0] * b[0] + a[1] * b[1]).abs();
            if turn > 0.0 {
                let radius = 0.5 * (norm(a) + norm(b)) / turn;
                if radius <= w {
                    return Err(OutlineError::Folds {
                        radius,
                        at: k as f64 * h,
                        half_width: w,
                    });
                }
            }
        }
    }
    if closed {
        right.reverse();
        return Ok(vec![left, right]);
    }
    let cap = |centre: P2, t: P2, w: f64, forward: bool, out: &mut Vec<P2>| {
        let n = [-t[1], t[0]];
        let m = opts.cap_points.max(2);
        for i in 1..m {
            let phi = std::f64::consts::PI * i as f64 / m as f64;
            let (c, sn) = (phi.cos(), phi.sin());
            // End: from +n through +t to −n; start: from −n through −t to +n.
            let sign = if forward { 1.0 } else { -1.0 };
            let v = [sign * (n[0] * c + t[0] * sn), sign * (n[1] * c + t[1] * sn)];
            out.push([centre[0] + w * v[0], centre[1] + w * v[1]]);
        }
    };
    let mut loop_ = left;
    let (t_end, w_end) = tangents[count - 1];
    cap(samples[count - 1], t_end, w_end, true, &mut loop_);
    loop_.extend(right.iter().rev());
    let (t_start, w_start) = tangents[0];
    cap(samples[0], t_start, w_start, false, &mut loop_);
    Ok(vec![loop_])
}

/// The part of a polyline between arclengths `from` and `to` (`from < to`), with the cut
/// points interpolated.
pub fn trim(points: &[P2], from: f64, to: f64) -> Vec<P2> {
    let s = arclengths(points, false);
    let mut out = vec![point_at(points, &s, from)];
    out.extend(
        points
            .iter()
            .zip(&s)
            .filter(|(_, &t)| t > from && t < to)
            .map(|(p, _)| *p),
    );
    out.push(point_at(points, &s, to));
    out
}

/// Signed area (positive counter-clockwise in a y-up frame).
pub fn signed_area(poly: &[P2]) -> f64 {
    let n = poly.len();
    0.5 * (0..n)
        .map(|i| cross(poly[i], poly[(i + 1) % n]))
        .sum::<f64>()
}

/// Convex hull (Andrew's monotone chain), counter-clockwise, without collinear points.
pub fn convex_hull(points: &[P2]) -> Vec<P2> {
    let mut pts = points.to_vec();
    pts.sort_by(|a, b| a[0].total_cmp(&b[0]).then(a[1].total_cmp(&b[1])));
    pts.dedup();
    if pts.len() < 3 {
        return pts;
    }
    let mut hull: Vec<P2> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &P2>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(
                    sub(hull[hull.len() - 1], hull[hull.len() - 2]),
                    sub(p, hull[hull.len() - 2]),
                ) <= 0.0
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    hull
}

/// The rotation angle that turns the minimum-area bounding rectangle of `points` axis-aligned
/// with its longer side along x, and that rectangle's size `(long, short)`. One side of the
/// minimum rectangle is collinear with a hull edge, so trying every hull edge finds it.
pub fn min_area_rotation(points: &[P2]) -> (f64, [f64; 2]) {
    let hull = convex_hull(points);
    let extents = |angle: f64| {
        let (c, s) = (angle.cos(), angle.sin());
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &hull {
            let q = [c * p[0] - s * p[1], s * p[0] + c * p[1]];
            for k in 0..2 {
                lo[k] = lo[k].min(q[k]);
                hi[k] = hi[k].max(q[k]);
            }
        }
        [hi[0] - lo[0], hi[1] - lo[1]]
    };
    let mut best = (0.0, extents(0.0));
    let area = |e: [f64; 2]| e[0] * e[1];
    for i in 0..hull.len() {
        let e = sub(hull[(i + 1) % hull.len()], hull[i]);
        let angle = -e[1].atan2(e[0]);
        let ext = extents(angle);
        if area(ext) < area(best.1) - 1e-12 * area(best.1).max(1e-300) {
            best = (angle, ext);
        }
    }
    let (mut angle, mut ext) = best;
    if ext[1] > ext[0] {
        angle += std::f64::consts::FRAC_PI_2;
        ext = [ext[1], ext[0]];
    }
    (angle, ext)
}

/// Axis-aligned bounding box `(min, max)`.
pub fn bounding_box(points: impl IntoIterator<Item = P2>) -> (P2, P2) {
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in points {
        for k in 0..2 {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
        }
    }
    (lo, hi)
}

/// Even-odd point-in-polygon test.
pub fn point_in_polygon(p: P2, poly: &[P2]) -> bool {
    let n = poly.len();
    let mut inside = false;
    for i in 0..n {
        let (a, b) = (poly[i], poly[(i + 1) % n]);
        if (a[1] > p[1]) != (b[1] > p[1]) {
            let x = a[0] + (p[1] - a[1]) * (b[0] - a[0]) / (b[1] - a[1]);
            if p[0] < x {
                inside = !inside;
            }
        }
    }
    inside
}

/// Whether two simple polygons overlap: their boundaries cross or one contains the other.
pub fn polygons_overlap(a: &[P2], b: &[P2]) -> bool {
    let (alo, ahi) = bounding_box(a.iter().copied());
    let (blo, bhi) = bounding_box(b.iter().copied());
    if alo[0] > bhi[0] || blo[0] > ahi[0] || alo[1] > bhi[1] || blo[1] > ahi[1] {
        return false;
    }
    let (na, nb) = (a.len(), b.len());
    for i in 0..na {
        let (p, q) = (a[i], a[(i + 1) % na]);
        let lo = [p[0].min(q[0]), p[1].min(q[1])];
        let hi = [p[0].max(q[0]), p[1].max(q[1])];
        if lo[0] > bhi[0] || hi[0] < blo[0] || lo[1] > bhi[1] || hi[1] < blo[1] {
            continue;
        }
        for j in 0..nb {
            if segments_meet(p, q, b[j], b[(j + 1) % nb]) {
                return true;
            }
        }
    }
    point_in_polygon(a[0], b) || point_in_polygon(b[0], a)
}

fn point_segment_distance(p: P2, a: P2, b: P2) -> f64 {
    norm(sub(p, project_on_segment(p, a, b).1))
}

/// Distance between the closed segments `ab` and `cd`.
pub fn segment_distance(a: P2, b: P2, c: P2, d: P2) -> f64 {
    if segments_meet(a, b, c, d) {
        return 0.0;
    }
    point_segment_distance(a, c, d)
        .min(point_segment_distance(b, c, d))
        .min(point_segment_distance(c, a, b))
        .min(point_segment_distance(d, a, b))
}

/// Whether two simple polygons come closer than `gap` to each other (overlapping ones
/// included).
pub fn polygons_closer_than(a: &[P2], b: &[P2], gap: f64) -> bool {
    let (alo, ahi) = bounding_box(a.iter().copied());
    let (blo, bhi) = bounding_box(b.iter().copied());
    if alo[0] > bhi[0] + gap
        || blo[0] > ahi[0] + gap
        || alo[1] > bhi[1] + gap
        || blo[1] > ahi[1] + gap
    {
        return false;
    }
    let (na, nb) = (a.len(), b.len());
    for i in 0..na {
        let (p, q) = (a[i], a[(i + 1) % na]);
        let lo = [p[0].min(q[0]) - gap, p[1].min(q[1]) - gap];
        let hi = [p[0].max(q[0]) + gap, p[1].max(q[1]) + gap];
        if lo[0] > bhi[0] || hi[0] < blo[0] || lo[1] > bhi[1] || hi[1] < blo[1] {
            continue;
        }
        for j in 0..nb {
            let (r, s) = (b[j], b[(j + 1) % nb]);
            if r[0].max(s[0]) < lo[0]
                || r[0].min(s[0]) > hi[0]
                || r[1].max(s[1]) < lo[1]
                || r[1].min(s[1]) > hi[1]
            {
                continue;
            }
            if segment_distance(p, q, r, s) < gap {
                return true;
            }
        }
    }
    point_in_polygon(a[0], b) || point_in_polygon(b[0], a)
}

/// Whether a closed polygon's boundary crosses itself (non-adjacent edges meet).
pub fn self_intersects(poly: &[P2]) -> bool {
    let n = poly.len();
    for i in 0..n {
        for j in i + 2..n {
            if i == 0 && j == n - 1 {
                continue;
            }
            if segments_meet(poly[i], poly[(i + 1) % n], poly[j], poly[(j + 1) % n]) {
                return true;
            }
        }
    }
    false
}

#[cfg(test)]
mod tests {
    use super::*;

    fn straight(len: f64, n: usize) -> Vec<P2> {
        (0..=n).map(|i| [len * i as f64 / n as f64, 0.0]).collect()
    }

    /// A straight beam without joints is a stadium: area = length × width + π (w/2)².
    #[test]
    fn straight_beam_is_a_stadium() {
        let opts = OutlineOptions {
            cap_points: 400,
            ..OutlineOptions::for_width(10.0, 1.0)
        };
        let loops = beam_outline(&straight(100.0, 7), false, &[], &opts).unwrap();
        assert_eq!(loops.len(), 1);
        let area = signed_area(&loops[0]).abs();
        let exact = 100.0 * 10.0 + std::f64::consts::PI * 25.0;
        assert!((area - exact).abs() / exact < 1e-4, "{area} vs {exact}");
        assert!(!self_intersects(&loops[0]));
        let (lo, hi) = bounding_box(loops[0].iter().copied());
        assert!((lo[0] + 5.0).abs() < 1e-9 && (hi[0] - 105.0).abs() < 1e-9);
        assert!((lo[1] + 5.0).abs() < 1e-9 && (hi[1] - 5.0).abs() < 1e-9);
    }

    /// The width doubles at a joint and the plain width returns beyond twice the reach.
    #[test]
    fn widening_around_a_joint() {
        let opts = OutlineOptions::for_width(10.0, 2.0);
        assert_eq!(opts.half_width_at(0.0), 10.0);
        assert_eq!(opts.half_width_at(opts.widening_reach), 10.0);
        assert!((opts.half_width_at(1.5 * opts.widening_reach) - 7.5).abs() < 1e-12);
        assert_eq!(opts.half_width_at(2.0 * opts.widening_reach), 5.0);
        let loops = beam_outline(&straight(200.0, 3), false, &[100.0], &opts).unwrap();
        let (lo, hi) = bounding_box(loops[0].iter().copied());
        assert!((hi[1] - 10.0).abs() < 1e-9 && (lo[1] + 10.0).abs() < 1e-9);
        assert!(!self_intersects(&loops[0]));
    }

    /// A closed circular centreline gives an annulus of the right area; a radius below the
    /// half width is refused.
    #[test]
    fn closed_ring_and_fold_detection() {
        let n = 720;
        let ring = |r: f64| -> Vec<P2> {
            (0..n)
                .map(|i| {
                    let a = std::f64::consts::TAU * i as f64 / n as f64;
                    [r * a.cos(), r * a.sin()]
                })
                .collect()
        };
        let opts = OutlineOptions {
            step: 0.5,
            ..OutlineOptions::for_width(10.0, 1.0)
        };
        let loops = beam_outline(&ring(50.0), true, &[], &opts).unwrap();
        assert_eq!(loops.len(), 2);
        let area = (signed_area(&loops[0]).abs() - signed_area(&loops[1]).abs()).abs();
        let exact = std::f64::consts::PI * (55.0f64.powi(2) - 45.0f64.powi(2));
        assert!((area - exact).abs() / exact < 1e-3, "{area} vs {exact}");
        let err = beam_outline(&ring(4.0), true, &[], &opts).unwrap_err();
        assert!(matches!(err, OutlineError::Folds { .. }), "{err}");
    }

    #[test]
    fn rotated_rectangle_is_found() {
        let angle = 0.3f64;
        let (c, s) = (angle.cos(), angle.sin());
        let rect: Vec<P2> = [[0.0, 0.0], [40.0, 0.0], [40.0, 10.0], [0.0, 10.0]]
            .iter()
            .map(|p| [c * p[0] - s * p[1], s * p[0] + c * p[1]])
            .collect();
        let (rot, ext) = min_area_rotation(&rect);
        assert!((ext[0] - 40.0).abs() < 1e-9 && (ext[1] - 10.0).abs() < 1e-9);
        let back = (rot + angle).rem_euclid(std::f64::consts::PI);
        assert!(back.abs() < 1e-9 || (back - std::f64::consts::PI).abs() < 1e-9);
    }

    #[test]
    fn overlap_tests() {
        let sq = |x: f64, y: f64, r: f64| vec![[x, y], [x + r, y], [x + r, y + r], [x, y + r]];
        assert!(polygons_overlap(&sq(0.0, 0.0, 2.0), &sq(1.0, 1.0, 2.0)));
        assert!(polygons_overlap(&sq(0.0, 0.0, 10.0), &sq(1.0, 1.0, 2.0)));
        assert!(!polygons_overlap(&sq(0.0, 0.0, 2.0), &sq(3.0, 0.0, 2.0)));
        // Interleaved bounding boxes, disjoint shapes: two L shapes.
        let l1 = vec![
            [0.0, 0.0],
            [4.0, 0.0],
            [4.0, 1.0],
            [1.0, 1.0],
            [1.0, 4.0],
            [0.0, 4.0],
        ];
        let l2 = vec![
            [2.0, 2.0],
            [5.0, 2.0],
            [5.0, 5.0],
            [1.5, 5.0],
            [1.5, 4.5],
            [2.0, 4.5],
        ];
        assert!(!polygons_overlap(&l1, &l2));
        assert!(self_intersects(&[
            [0.0, 0.0],
            [1.0, 1.0],
            [1.0, 0.0],
            [0.0, 1.0]
        ]));
    }
}
