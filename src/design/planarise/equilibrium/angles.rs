//! The quad corner angle `α_q` and the mean corner angle `ᾱ` of the equilibrium term, with
//! analytic gradients and Hessian-vector products (docs/design/MATH.md §9.3, §9.4).

use super::{surface_point, EquilibriumError, CORNER_EPS, V3};

/// The corner angle `α = atan2(|a×b|, a·b)` between two edge vectors, with its derivatives.
///
/// It is written through the primitives `A = |a|²`, `B = |b|²`, `c = a·b` as
/// `α = acos(c/√(AB))`, with `s = √(AB − c²) = |a×b|`:
/// `α_A = c/(2As)`, `α_B = c/(2Bs)`, `α_c = −1/s`, and
/// `α_AA = −c/(2A²s) − cB/(4As³)`, `α_BB = −c/(2B²s) − cA/(4Bs³)`, `α_AB = −c/(4s³)`,
/// `α_Ac = B/(2s³)`, `α_Bc = A/(2s³)`, `α_cc = −c/s³`. With `∇A = (2a, 0)`, `∇B = (0, 2b)`,
/// `∇c = (b, a)` and `∇²A = diag(2I, 0)`, `∇²B = diag(0, 2I)`, `∇²c = [[0, I], [I, 0]]` the chain
/// rule gives the gradient and Hessian in `(a, b)` exactly; they are smooth while `0 < α < π`.
#[derive(Debug, Clone, Copy)]
pub(in crate::design::planarise) struct CornerAngle {
    pub(in crate::design::planarise) value: f64,
    pub(super) a: V3,
    pub(super) b: V3,
    /// `(α_A, α_B, α_c)`.
    pub(super) d1: [f64; 3],
    /// Symmetric second derivatives in the order `(A, B, c)`.
    pub(super) d2: [[f64; 3]; 3],
}

impl CornerAngle {
    /// `None` if an edge is zero or the angle is (numerically) 0 or π.
    pub(in crate::design::planarise) fn new(a: V3, b: V3) -> Option<Self> {
        let (big_a, big_b) = (a.norm_squared(), b.norm_squared());
        let s = a.cross(&b).norm();
        let c = a.dot(&b);
        if s <= CORNER_EPS * (big_a * big_b).sqrt() {
            return None;
        }
        let s3 = s * s * s;
        let d1 = [c / (2.0 * big_a * s), c / (2.0 * big_b * s), -1.0 / s];
        let aa = -c / (2.0 * big_a * big_a * s) - c * big_b / (4.0 * big_a * s3);
        let bb = -c / (2.0 * big_b * big_b * s) - c * big_a / (4.0 * big_b * s3);
        let ab = -c / (4.0 * s3);
        let ac = big_b / (2.0 * s3);
        let bc = big_a / (2.0 * s3);
        let cc = -c / s3;
        Some(CornerAngle {
            value: s.atan2(c),
            a,
            b,
            d1,
            d2: [[aa, ab, ac], [ab, bb, bc], [ac, bc, cc]],
        })
    }

    /// `(∂α/∂a, ∂α/∂b)`.
    pub(in crate::design::planarise) fn gradient(&self) -> (V3, V3) {
        let [fa, fb, fc] = self.d1;
        (
            self.a * (2.0 * fa) + self.b * fc,
            self.b * (2.0 * fb) + self.a * fc,
        )
    }

    /// `∇²α (va, vb)`, split into its `a` and `b` parts.
    pub(super) fn hessian_times(&self, va: &V3, vb: &V3) -> (V3, V3) {
        let (a, b) = (&self.a, &self.b);
        let dp = [2.0 * a.dot(va), 2.0 * b.dot(vb), b.dot(va) + a.dot(vb)];
        let m = |row: usize| (0..3).map(|k| self.d2[row][k] * dp[k]).sum::<f64>();
        let (ma, mb, mc) = (m(0), m(1), m(2));
        let [fa, fb, fc] = self.d1;
        (
            a * (2.0 * ma) + b * mc + va * (2.0 * fa) + vb * fc,
            b * (2.0 * mb) + a * mc + vb * (2.0 * fb) + va * fc,
        )
    }
}

/// The mean `ᾱ(X)` of the quad corner angles at corner 1 between `X_2 − X_1` and `X_4 − X_1`
/// (MATH §9.3), with its gradient and Hessian-vector product in `X`.
pub(super) struct MeanAngle {
    pub(super) value: f64,
    /// `([corner 1, corner 2, corner 4], angle)` per quad.
    corners: Vec<([usize; 3], CornerAngle)>,
}

impl MeanAngle {
    pub(super) fn new(
        quads: &[[usize; 4]],
        surface: &[[f64; 3]],
    ) -> Result<Self, EquilibriumError> {
        let mut corners = Vec::with_capacity(quads.len());
        let mut sum = 0.0;
        for (qi, q) in quads.iter().enumerate() {
            let x1 = surface_point(surface, q[0]);
            let a = surface_point(surface, q[1]) - x1;
            let b = surface_point(surface, q[3]) - x1;
            let angle =
                CornerAngle::new(a, b).ok_or(EquilibriumError::DegenerateCorner { quad: qi })?;
            sum += angle.value;
            corners.push(([q[0], q[1], q[3]], angle));
        }
        Ok(MeanAngle {
            value: sum / quads.len() as f64,
            corners,
        })
    }

    /// `∇ᾱ` (3 values per joint); `a = X_2 − X_1`, `b = X_4 − X_1`, so `∂/∂X_1 = −∂/∂a − ∂/∂b`.
    pub(super) fn gradient(&self, num_joints: usize) -> Vec<f64> {
        let mut out = vec![0.0; 3 * num_joints];
        let w = 1.0 / self.corners.len() as f64;
        for ([j1, j2, j4], angle) in &self.corners {
            let (ga, gb) = angle.gradient();
            scatter_corner(&mut out, [*j1, *j2, *j4], &ga, &gb, w);
        }
        out
    }

    /// `∇²ᾱ v` (3 values per joint).
    pub(super) fn hessian_times(&self, num_joints: usize, v: &[f64]) -> Vec<f64> {
        let mut out = vec![0.0; 3 * num_joints];
        let w = 1.0 / self.corners.len() as f64;
        let at = |j: usize| V3::new(v[3 * j], v[3 * j + 1], v[3 * j + 2]);
        for ([j1, j2, j4], angle) in &self.corners {
            let v1 = at(*j1);
            let (ha, hb) = angle.hessian_times(&(at(*j2) - v1), &(at(*j4) - v1));
            scatter_corner(&mut out, [*j1, *j2, *j4], &ha, &hb, w);
        }
        out
    }
}

/// Adds `w·(−da − db, da, db)` to the joints `(j1, j2, j4)` of a corner.
fn scatter_corner(out: &mut [f64], [j1, j2, j4]: [usize; 3], da: &V3, db: &V3, w: f64) {
    for q in 0..3 {
        out[3 * j1 + q] -= w * (da[q] + db[q]);
        out[3 * j2 + q] += w * da[q];
        out[3 * j4 + q] += w * db[q];
    }
}
