//! Simple-polygon utilities for cross-sections: validation, orientation, exact polynomial
//! moments (Green's theorem) and point-in-polygon.

use nalgebra::Vector2;

use super::SectionError;

/// 2D cross product `a × b` (z component).
#[inline]
pub(crate) fn cross(a: Vector2<f64>, b: Vector2<f64>) -> f64 {
    a.x * b.y - a.y * b.x
}

/// Twice the signed area of triangle `(a, b, c)`; positive when counter-clockwise.
#[inline]
pub(crate) fn orient(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>) -> f64 {
    cross(b - a, c - a)
}

/// Signed area of a closed polygon (positive when counter-clockwise).
pub fn signed_area(poly: &[Vector2<f64>]) -> f64 {
    let n = poly.len();
    let mut s = 0.0;
    for i in 0..n {
        s += cross(poly[i], poly[(i + 1) % n]);
    }
    0.5 * s
}

/// Exact moments of a polygon up to second order: `∫1, ∫x, ∫y, ∫x², ∫y², ∫xy` (signed by
/// orientation). The formulas are Green's theorem applied edge by edge; they are exact for
/// polynomials, so the only error is floating-point rounding.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PolygonMoments {
    pub area: f64,
    pub mx: f64,
    pub my: f64,
    pub mxx: f64,
    pub myy: f64,
    pub mxy: f64,
}

/// Computes [`PolygonMoments`] of a closed polygon.
pub fn moments(poly: &[Vector2<f64>]) -> PolygonMoments {
    let n = poly.len();
    let (mut a, mut mx, mut my, mut mxx, mut myy, mut mxy) = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0);
    for i in 0..n {
        let p = poly[i];
        let q = poly[(i + 1) % n];
        let c = cross(p, q);
        a += c;
        mx += (p.x + q.x) * c;
        my += (p.y + q.y) * c;
        mxx += (p.x * p.x + p.x * q.x + q.x * q.x) * c;
        myy += (p.y * p.y + p.y * q.y + q.y * q.y) * c;
        mxy += (p.x * q.y + 2.0 * p.x * p.y + 2.0 * q.x * q.y + q.x * p.y) * c;
    }
    PolygonMoments {
        area: a / 2.0,
        mx: mx / 6.0,
        my: my / 6.0,
        mxx: mxx / 12.0,
        myy: myy / 12.0,
        mxy: mxy / 24.0,
    }
}

/// Even–odd point-in-polygon test. Points exactly on the boundary may go either way; callers only
/// ask about triangle centroids and circumcentres, which are never on the boundary of a
/// conforming mesh.
pub fn contains(poly: &[Vector2<f64>], p: Vector2<f64>) -> bool {
    let n = poly.len();
    let mut inside = false;
    let mut j = n - 1;
    for i in 0..n {
        let (a, b) = (poly[i], poly[j]);
        if (a.y > p.y) != (b.y > p.y) {
            let x = a.x + (p.y - a.y) / (b.y - a.y) * (b.x - a.x);
            if p.x < x {
                inside = !inside;
            }
        }
        j = i;
    }
    inside
}

/// Do the closed segments `[a, b]` and `[c, d]` intersect (including touching and overlap)?
fn segments_intersect(a: Vector2<f64>, b: Vector2<f64>, c: Vector2<f64>, d: Vector2<f64>) -> bool {
    // Relative tolerance so that "touching" is detected robustly at any scale.
    let scale = (b - a).norm().max((d - c).norm());
    let eps = 1e-12 * scale * scale;
    let o1 = orient(a, b, c);
    let o2 = orient(a, b, d);
    let o3 = orient(c, d, a);
    let o4 = orient(c, d, b);
    let sgn = |v: f64| {
        if v > eps {
            1
        } else if v < -eps {
            -1
        } else {
            0
        }
    };
    let (s1, s2, s3, s4) = (sgn(o1), sgn(o2), sgn(o3), sgn(o4));
    if s1 * s2 < 0 && s3 * s4 < 0 {
        return true;
    }
    let on_seg = |p: Vector2<f64>, q: Vector2<f64>, r: Vector2<f64>| {
        // r collinear with pq: is it within the bounding box of pq?
        r.x >= p.x.min(q.x) - 1e-12 * scale
            && r.x <= p.x.max(q.x) + 1e-12 * scale
            && r.y >= p.y.min(q.y) - 1e-12 * scale
            && r.y <= p.y.max(q.y) + 1e-12 * scale
    };
    (s1 == 0 && on_seg(a, b, c))
        || (s2 == 0 && on_seg(a, b, d))
        || (s3 == 0 && on_seg(c, d, a))
        || (s4 == 0 && on_seg(c, d, b))
}

/// Validates a simple polygon and returns it counter-clockwise. Rejects fewer than three
/// vertices, non-finite coordinates, repeated consecutive vertices, edges that fold back onto
/// their neighbour, self-intersections and zero area. O(n²) in the number of vertices, which is
/// fine for section outlines (≤ a few thousand points).
pub fn validate_simple_polygon(points: &[Vector2<f64>]) -> Result<Vec<Vector2<f64>>, SectionError> {
    let n = points.len();
    if n < 3 {
        return Err(SectionError::Polygon(format!(
            "a polygon needs at least 3 vertices, got {n}"
        )));
    }
    if points.iter().any(|p| !p.x.is_finite() || !p.y.is_finite()) {
        return Err(SectionError::Polygon("non-finite vertex coordinate".into()));
    }
    let (mut lo, mut hi) = (points[0], points[0]);
    for p in points {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    let diam = (hi - lo).norm();
    if diam <= 0.0 {
        return Err(SectionError::Polygon("all vertices coincide".into()));
    }
    for i in 0..n {
        let a = points[i];
        let b = points[(i + 1) % n];
        if (b - a).norm() <= 1e-12 * diam {
            return Err(SectionError::Polygon(format!(
                "vertices {i} and {} coincide",
                (i + 1) % n
            )));
        }
        // Fold-back: the next edge reverses onto this one (a zero-width spike).
        let c = points[(i + 2) % n];
        let (u, v) = (b - a, c - b);
        if cross(u, v).abs() <= 1e-12 * u.norm() * v.norm() && u.dot(&v) < 0.0 {
            return Err(SectionError::Polygon(format!(
                "edges at vertex {} fold back onto each other",
                (i + 1) % n
            )));
        }
    }
    for i in 0..n {
        let (a, b) = (points[i], points[(i + 1) % n]);
        for j in (i + 1)..n {
            // Skip the edge itself and its two neighbours (they share an endpoint).
            if j == i || (j + 1) % n == i || (i + 1) % n == j {
                continue;
            }
            let (c, d) = (points[j], points[(j + 1) % n]);
            if segments_intersect(a, b, c, d) {
                return Err(SectionError::Polygon(format!(
                    "edges {i} and {j} intersect (polygon is not simple)"
                )));
            }
        }
    }
    let area = signed_area(points);
    if area.abs() <= 1e-12 * diam * diam {
        return Err(SectionError::Polygon("polygon has zero area".into()));
    }
    let mut out = points.to_vec();
    if area < 0.0 {
        out.reverse();
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(x: f64, y: f64) -> Vector2<f64> {
        Vector2::new(x, y)
    }

    #[test]
    fn rectangle_moments_are_exact() {
        // Closed forms for a w × t rectangle centred at (cx, cy); 1e-15 relative is a few ulps.
        let (w, t, cx, cy) = (1.0, 0.2, 0.3, -0.7);
        let p = [
            v(cx - w / 2.0, cy - t / 2.0),
            v(cx + w / 2.0, cy - t / 2.0),
            v(cx + w / 2.0, cy + t / 2.0),
            v(cx - w / 2.0, cy + t / 2.0),
        ];
        let m = moments(&p);
        let a = w * t;
        assert!((m.area - a).abs() < 1e-15);
        assert!((m.mx - a * cx).abs() < 1e-15);
        assert!((m.my - a * cy).abs() < 1e-15);
        assert!((m.mxx - (w * w * w * t / 12.0 + a * cx * cx)).abs() < 1e-15);
        assert!((m.myy - (w * t * t * t / 12.0 + a * cy * cy)).abs() < 1e-15);
        assert!((m.mxy - a * cx * cy).abs() < 1e-15);
    }

    #[test]
    fn validation_rejects_bad_polygons_and_orients_ccw() {
        let bow = [v(0.0, 0.0), v(1.0, 1.0), v(1.0, 0.0), v(0.0, 1.0)];
        assert!(validate_simple_polygon(&bow).is_err());
        let line = [v(0.0, 0.0), v(1.0, 0.0), v(2.0, 0.0)];
        assert!(validate_simple_polygon(&line).is_err());
        let dup = [v(0.0, 0.0), v(1.0, 0.0), v(1.0, 0.0), v(0.0, 1.0)];
        assert!(validate_simple_polygon(&dup).is_err());
        let cw = [v(0.0, 0.0), v(0.0, 1.0), v(1.0, 1.0), v(1.0, 0.0)];
        let ccw = validate_simple_polygon(&cw).unwrap();
        assert!(signed_area(&ccw) > 0.0);
        assert!((signed_area(&ccw) - 1.0).abs() < 1e-15);
        assert!(contains(&ccw, v(0.5, 0.5)));
        assert!(!contains(&ccw, v(1.5, 0.5)));
    }
}
