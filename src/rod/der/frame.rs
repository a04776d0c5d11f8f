//! Frame geometry of a discrete rod: parallel transport, curvature binormal, reference twist,
//! rest directors and the rotation rate ("holonomy") of the time-parallel reference frame.

use nalgebra::{Matrix3, Vector3};

type V3 = Vector3<f64>;

/// Below this value of `1 + a·b` the two tangents are treated as antiparallel, where the minimal
/// rotation is undefined; the transport then falls back to the identity (docs/design/MATH.md §2.2,
/// ref).
pub const ANTIPARALLEL_EPS: f64 = 1e-14;

/// Rest polylines whose z-extent is below this are "planar" and get `d2 = +ẑ` (docs/design/MATH.md
/// §2.3).
pub const PLANAR_Z_EXTENT: f64 = 1e-12;

/// Parallel transport `P_a^b(v)` of `v` from unit tangent `a` to unit tangent `b` (minimal rotation).
///
/// Returns `v` unchanged when `a == b` exactly, so that a state restored bit for bit reproduces
/// its frames bit for bit, and for (numerically) antiparallel tangents where the rotation is
/// singular (docs/design/MATH.md §2.2, pitfall 13).
#[inline]
pub fn parallel_transport(a: &V3, b: &V3, v: &V3) -> V3 {
    if a == b {
        return *v;
    }
    let c = a.dot(b);
    if 1.0 + c < ANTIPARALLEL_EPS {
        return *v;
    }
    let w = a.cross(b);
    w * (w.dot(v) / (1.0 + c)) + w.cross(v) + v * c
}

/// Curvature binormal `kb = 2 a×b/(1 + a·b)` of two consecutive unit tangents (|kb| = 2 tan(φ/2)).
#[inline]
pub fn curvature_binormal(a: &V3, b: &V3) -> V3 {
    a.cross(b) * (2.0 / (1.0 + a.dot(b)))
}

/// Reference twist at an interior vertex (docs/design/MATH.md §2.4): signed angle about `t_b` from
/// the spatially transported `P_{t_a}^{t_b}(u_a)` to `u_b`, taken as the 2π-representative closest
/// to the source reference twist `source_twist` (so it stays continuous through whole turns).
#[inline]
pub fn reference_twist(t_a: &V3, u_a: &V3, t_b: &V3, u_b: &V3, source_twist: f64) -> f64 {
    let w = parallel_transport(t_a, t_b, u_a);
    let sin = w.cross(u_b).dot(t_b).clamp(-1.0, 1.0);
    let cos = w.dot(u_b).clamp(-1.0, 1.0);
    let phi = sin.atan2(cos);
    let two_pi = 2.0 * std::f64::consts::PI;
    phi + two_pi * ((source_twist - phi) / two_pi).round()
}

/// Gradient with respect to the edge vector `e` (length `l`, tangent `t`) of the angle by which
/// the time-parallel reference frame `P_{ts}^{t}(us)` rotates about `t`:
/// `Λ = −(ts × t)/(l (1 + ts·t))`.
///
/// It vanishes at the source (`t == ts`), which is why the §2.7 gradient formulas hold there;
/// away from the source every `∂E/∂θ_j` adds `Λ_j ∂E/∂θ_j` to `∂E/∂e^j`, because a rotation of
/// the reference frame about the tangent is indistinguishable from a change of `θ_j`.
#[inline]
pub fn holonomy_gradient(ts: &V3, t: &V3, l: f64) -> V3 {
    if ts == t {
        return V3::zeros();
    }
    let c = ts.dot(t);
    if 1.0 + c < ANTIPARALLEL_EPS {
        // The transport is frozen to the identity there (see `parallel_transport`).
        return V3::zeros();
    }
    -ts.cross(t) / (l * (1.0 + c))
}

/// Cross-product matrix `[v]_×` (so that `[v]_× w = v × w`).
#[inline]
pub fn skew(v: &V3) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Rest directors `(u_j, v_j)` of a rest polyline (docs/design/MATH.md §2.3): `v_0 = ẑ` for a
/// planar polyline, otherwise `u_0` from the longer of `t^0×x̂`, `t^0×ŷ`; then spatially
/// transported along the rod. Returns `None` if an edge has zero length or the data are not finite.
pub fn rest_directors(points: &[V3]) -> Option<(Vec<V3>, Vec<V3>)> {
    let ne = points.len().checked_sub(1)?;
    if ne == 0 {
        return None;
    }
    let mut tangents = Vec::with_capacity(ne);
    for j in 0..ne {
        let e = points[j + 1] - points[j];
        let l = e.norm();
        if !(l > 0.0 && l.is_finite()) {
            return None;
        }
        tangents.push(e / l);
    }
    let (zmin, zmax) = points
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
            (lo.min(p.z), hi.max(p.z))
        });
    let t0 = tangents[0];
    let (u0, v0) = if zmax - zmin < PLANAR_Z_EXTENT {
        let v0 = V3::z();
        (v0.cross(&t0), v0)
    } else {
        let cx = t0.cross(&V3::x());
        let cy = t0.cross(&V3::y());
        let u0 = if cx.norm() >= cy.norm() { cx } else { cy }.normalize();
        (u0, t0.cross(&u0))
    };
    let mut us = Vec::with_capacity(ne);
    let mut vs = Vec::with_capacity(ne);
    us.push(u0);
    vs.push(v0);
    for j in 1..ne {
        let u = parallel_transport(&tangents[j - 1], &tangents[j], &us[j - 1]);
        let v = parallel_transport(&tangents[j - 1], &tangents[j], &vs[j - 1]);
        us.push(u);
        vs.push(v);
    }
    Some((us, vs))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Transport is a rotation taking `a` to `b`: it maps `a` to `b` exactly (up to round-off,
    /// 1e-14) and preserves lengths; equal tangents give the identity bit for bit.
    #[test]
    fn transport_maps_tangent_and_is_identity_on_equal() {
        let a = V3::new(1.0, 2.0, -0.5).normalize();
        let b = V3::new(-0.3, 1.0, 0.8).normalize();
        let pa = parallel_transport(&a, &b, &a);
        assert!((pa - b).norm() < 1e-14);
        let v = a.cross(&V3::x()).normalize();
        let pv = parallel_transport(&a, &b, &v);
        assert!((pv.norm() - 1.0).abs() < 1e-14);
        assert!(pv.dot(&b).abs() < 1e-14);
        assert_eq!(parallel_transport(&a, &a, &v), v);
        // Antiparallel: identity fallback.
        assert_eq!(parallel_transport(&a, &(-a), &v), v);
    }

    /// Planar rest directors are `v = ẑ`, `u = ẑ × t` on every edge (docs/design/MATH.md §2.3),
    /// exactly up to round-off of the transport (1e-14).
    #[test]
    fn planar_rest_directors_are_z_up() {
        let pts: Vec<V3> = (0..6)
            .map(|i| {
                let s = i as f64 * 0.4;
                V3::new(s.cos(), s.sin(), 0.0)
            })
            .collect();
        let (us, vs) = rest_directors(&pts).expect("valid polyline");
        for j in 0..5 {
            let t = (pts[j + 1] - pts[j]).normalize();
            assert!((vs[j] - V3::z()).norm() < 1e-14);
            assert!((us[j] - V3::z().cross(&t)).norm() < 1e-14);
        }
    }
}
