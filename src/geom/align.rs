//! Rigid (Kabsch) alignment of point sets, used to compare deployed shapes that differ by a
//! rigid motion (pinned-mode deployments fix an arbitrary joint frame, docs/design/MATH.md §7.6).

use nalgebra::{Matrix3, Rotation3, Vector3};

/// A proper rotation and a translation: `y = R x + t`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RigidMotion {
    pub rotation: Rotation3<f64>,
    pub translation: Vector3<f64>,
}

impl RigidMotion {
    pub fn apply(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.rotation * p + self.translation
    }
}

/// The rigid motion (no scaling, det R = +1) minimising `Σ |R a_i + t − b_i|²`.
/// Returns `None` for fewer than 3 points, mismatched lengths or non-finite input.
pub fn kabsch(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<RigidMotion> {
    if a.len() != b.len() || a.len() < 3 {
        return None;
    }
    let n = a.len() as f64;
    let ca = a.iter().sum::<Vector3<f64>>() / n;
    let cb = b.iter().sum::<Vector3<f64>>() / n;
    let mut h = Matrix3::zeros();
    for (p, q) in a.iter().zip(b) {
        h += (p - ca) * (q - cb).transpose();
    }
    if !h.iter().all(|v| v.is_finite()) {
        return None;
    }
    let svd = h.svd(true, true);
    let (u, v_t) = (svd.u?, svd.v_t?);
    let v = v_t.transpose();
    // Reflection guard: flip the axis of the smallest singular value if det(V Uᵀ) < 0.
    let d = (v * u.transpose()).determinant().signum();
    let mut correction = Matrix3::identity();
    correction[(2, 2)] = if d < 0.0 { -1.0 } else { 1.0 };
    let r = v * correction * u.transpose();
    let rotation = Rotation3::from_matrix_unchecked(r);
    Some(RigidMotion {
        rotation,
        translation: cb - rotation * ca,
    })
}

/// Deviation of `a` from `b` after aligning `a` onto `b`: (max, RMS) of the point distances.
pub fn aligned_deviation(a: &[Vector3<f64>], b: &[Vector3<f64>]) -> Option<(f64, f64)> {
    let m = kabsch(a, b)?;
    let mut max: f64 = 0.0;
    let mut sum = 0.0;
    for (p, q) in a.iter().zip(b) {
        let d = (m.apply(p) - q).norm();
        max = max.max(d);
        sum += d * d;
    }
    Some((max, (sum / a.len() as f64).sqrt()))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud() -> Vec<Vector3<f64>> {
        (0..20)
            .map(|i| {
                let t = i as f64;
                Vector3::new(t.sin() * 3.0, (1.7 * t).cos(), 0.1 * t * t - 2.0)
            })
            .collect()
    }

    #[test]
    fn recovers_a_known_motion() {
        let a = cloud();
        let r = Rotation3::from_euler_angles(0.3, -1.1, 2.4);
        let t = Vector3::new(1.0, -2.0, 0.5);
        let b: Vec<_> = a.iter().map(|p| r * p + t).collect();
        let m = kabsch(&a, &b).unwrap();
        assert!((m.rotation.matrix() - r.matrix()).norm() < 1e-12);
        assert!((m.translation - t).norm() < 1e-12);
        let (max, rms) = aligned_deviation(&a, &b).unwrap();
        assert!(max < 1e-12 && rms < 1e-12);
    }

    #[test]
    fn never_returns_a_reflection() {
        // A mirrored cloud cannot be matched by a proper rotation: the result must have det +1
        // and leave a residual.
        let a = cloud();
        let b: Vec<_> = a.iter().map(|p| Vector3::new(-p.x, p.y, p.z)).collect();
        let m = kabsch(&a, &b).unwrap();
        assert!((m.rotation.matrix().determinant() - 1.0).abs() < 1e-12);
        assert!(aligned_deviation(&a, &b).unwrap().0 > 0.1);
    }

    #[test]
    fn rejects_degenerate_input() {
        let a = cloud();
        assert!(kabsch(&a[..2], &a[..2]).is_none());
        assert!(kabsch(&a, &a[..5]).is_none());
    }
}
