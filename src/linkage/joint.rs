//! Joint kinematics (docs/design/MATH.md §4.2): the 9 joint variables `(p, ω, α, len_A, len_B)` and
//! the stored frame `(t_s, n_s, sign_B)` give the joint-edge vectors `e_A`, `e_B` and the normal
//! `n`.
//!
//! Derivatives are needed only right after a rotation reset (ω folded into the frame, ω = 0),
//! where they have simple closed forms; values are needed at any ω (line-search trials).

use nalgebra::{Matrix3, Vector3};

/// Local joint variables that the edge vectors depend on: `[ω_x, ω_y, ω_z, α, len_A, len_B]`.
pub const NUM_LOCAL: usize = 6;
pub const OMEGA: usize = 0;
pub const ALPHA: usize = 3;
pub const LEN_A: usize = 4;
pub const LEN_B: usize = 5;

/// Rodrigues rotation `R(ω) v`, with Taylor expansions of `sin|ω|/|ω|` and `(1 − cos|ω|)/|ω|²`
/// for tiny angles so the map is smooth and exact at ω = 0 (docs/design/MATH.md §4.2).
pub fn rotate(omega: &Vector3<f64>, v: &Vector3<f64>) -> Vector3<f64> {
    let th2 = omega.norm_squared();
    let (s, c) = if th2 < 2e-6 {
        (1.0 - th2 / 6.0, 0.5 - th2 / 24.0)
    } else {
        let th = th2.sqrt();
        (th.sin() / th, (1.0 - th.cos()) / th2)
    };
    let cos = 1.0 - c * th2;
    v * cos + omega.cross(v) * s + omega * (omega.dot(v) * c)
}

/// Rotation of `v` by angle `phi` about the unit axis `n`, for `v ⟂ n`.
fn rotate_perp(n: &Vector3<f64>, phi: f64, v: &Vector3<f64>) -> Vector3<f64> {
    v * phi.cos() + n.cross(v) * phi.sin()
}

/// The stored state of one joint.
#[derive(Clone, Debug, PartialEq)]
pub struct JointState {
    pub position: Vector3<f64>,
    pub omega: Vector3<f64>,
    pub alpha: f64,
    pub len_a: f64,
    pub len_b: f64,
    /// Source bisector `t_s` (unit, ⟂ `n_s`).
    pub source_t: Vector3<f64>,
    /// Source normal `n_s` (unit).
    pub source_normal: Vector3<f64>,
    /// `±1`: orientation of rod B relative to the bisector construction.
    pub sign_b: f64,
}

/// Value and derivatives of a 3-vector function of the 6 local joint variables at ω = 0.
#[derive(Clone, Debug, PartialEq)]
pub struct VectorDerivatives {
    pub value: Vector3<f64>,
    /// `jacobian[k]` = ∂value/∂x_k.
    pub jacobian: [Vector3<f64>; NUM_LOCAL],
    /// `hessian[k][l]` = ∂²value/∂x_k∂x_l (symmetric).
    pub hessian: [[Vector3<f64>; NUM_LOCAL]; NUM_LOCAL],
}

impl VectorDerivatives {
    fn zero(value: Vector3<f64>) -> Self {
        VectorDerivatives {
            value,
            jacobian: [Vector3::zeros(); NUM_LOCAL],
            hessian: [[Vector3::zeros(); NUM_LOCAL]; NUM_LOCAL],
        }
    }
}

impl JointState {
    /// Unit direction of rod A's joint edge before the joint rotation: `R_{n_s}(−α/2) t_s`.
    pub fn unrotated_t_a(&self) -> Vector3<f64> {
        rotate_perp(&self.source_normal, -0.5 * self.alpha, &self.source_t)
    }

    /// Unit direction of rod B's joint edge before the joint rotation:
    /// `sign_B · R_{n_s}(+α/2) t_s`.
    pub fn unrotated_t_b(&self) -> Vector3<f64> {
        rotate_perp(&self.source_normal, 0.5 * self.alpha, &self.source_t) * self.sign_b
    }

    /// `e_A = len_A R(ω) t_A` (any ω).
    pub fn edge_a(&self) -> Vector3<f64> {
        rotate(&self.omega, &self.unrotated_t_a()) * self.len_a
    }

    /// `e_B = len_B R(ω) t_B` (any ω).
    pub fn edge_b(&self) -> Vector3<f64> {
        rotate(&self.omega, &self.unrotated_t_b()) * self.len_b
    }

    /// `n = R(ω) n_s` (any ω).
    pub fn normal(&self) -> Vector3<f64> {
        rotate(&self.omega, &self.source_normal)
    }

    /// Opening angle seen from the current edges: the counter-clockwise angle about `n` from
    /// `e_A` to `sign_B·e_B` (equals `alpha` by construction; used in consistency checks).
    pub fn measured_alpha(&self) -> f64 {
        let n = self.normal();
        let a = self.edge_a();
        let b = self.edge_b() * self.sign_b;
        a.cross(&b).dot(&n).atan2(a.dot(&b))
    }

    /// Folds the rotation into the frame (`t_s ← R(ω)t_s`, `n_s ← R(ω)n_s`) and sets ω = 0
    /// (docs/design/MATH.md §4.2, done before every Newton iteration). Edge vectors are unchanged.
    pub fn reset_rotation(&mut self) {
        if self.omega == Vector3::zeros() {
            return;
        }
        let t = rotate(&self.omega, &self.source_t);
        let n = rotate(&self.omega, &self.source_normal);
        // Re-orthonormalise against round-off accumulated over many resets.
        let n = n.normalize();
        let t = (t - n * n.dot(&t)).normalize();
        self.source_t = t;
        self.source_normal = n;
        self.omega = Vector3::zeros();
    }

    /// `e_A` or `e_B` with first and second derivatives at ω = 0 (the rotation must have been
    /// reset). Closed forms (docs/design/MATH.md §4.6): `∂e/∂ω_a = ê_a × e`, `∂e/∂α = ∓½ n × e`,
    /// `∂e/∂len = e/len`, `∂²e/∂ω_a∂ω_b = ½(ê_a e_b + ê_b e_a) − δ_ab e`, `∂²e/∂α² = −e/4`,
    /// `∂²e/∂ω_a∂y = ê_a × ∂e/∂y`, `∂²e/∂α∂len = ∂t/∂α`.
    pub fn edge_derivatives(&self, rod_b: bool) -> VectorDerivatives {
        debug_assert!(self.omega == Vector3::zeros(), "derivatives need ω = 0");
        let n = self.source_normal;
        let (t, len, len_slot, sign) = if rod_b {
            (self.unrotated_t_b(), self.len_b, LEN_B, 1.0)
        } else {
            (self.unrotated_t_a(), self.len_a, LEN_A, -1.0)
        };
        let e = t * len;
        let mut d = VectorDerivatives::zero(e);
        let basis = [Vector3::x(), Vector3::y(), Vector3::z()];
        let dt_dalpha = n.cross(&t) * (0.5 * sign);
        d.jacobian[ALPHA] = dt_dalpha * len;
        d.jacobian[len_slot] = t;
        for (a, ea) in basis.iter().enumerate() {
            d.jacobian[OMEGA + a] = ea.cross(&e);
        }
        for (a, ea) in basis.iter().enumerate() {
            for (b, eb) in basis.iter().enumerate() {
                let mut h = ea * e[b] * 0.5 + eb * e[a] * 0.5;
                if a == b {
                    h -= e;
                }
                d.hessian[OMEGA + a][OMEGA + b] = h;
            }
            let h_alpha = ea.cross(&d.jacobian[ALPHA]);
            d.hessian[OMEGA + a][ALPHA] = h_alpha;
            d.hessian[ALPHA][OMEGA + a] = h_alpha;
            let h_len = ea.cross(&t);
            d.hessian[OMEGA + a][len_slot] = h_len;
            d.hessian[len_slot][OMEGA + a] = h_len;
        }
        d.hessian[ALPHA][ALPHA] = -e * 0.25;
        d.hessian[ALPHA][len_slot] = dt_dalpha;
        d.hessian[len_slot][ALPHA] = dt_dalpha;
        d
    }

    /// `n` with derivatives at ω = 0: `∂n/∂ω_a = ê_a × n_s`,
    /// `∂²n/∂ω_a∂ω_b = ½(ê_a n_b + ê_b n_a) − δ_ab n_s`; α and the lengths do not move it.
    pub fn normal_derivatives(&self) -> VectorDerivatives {
        debug_assert!(self.omega == Vector3::zeros(), "derivatives need ω = 0");
        let n = self.source_normal;
        let mut d = VectorDerivatives::zero(n);
        let basis = [Vector3::x(), Vector3::y(), Vector3::z()];
        for (a, ea) in basis.iter().enumerate() {
            d.jacobian[OMEGA + a] = ea.cross(&n);
            for (b, eb) in basis.iter().enumerate() {
                let mut h = ea * n[b] * 0.5 + eb * n[a] * 0.5;
                if a == b {
                    h -= n;
                }
                d.hessian[OMEGA + a][OMEGA + b] = h;
            }
        }
        d
    }
}

/// Cross-product matrix `[v]_×` (so `[v]_× w = v × w`).
pub fn cross_matrix(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_joint() -> JointState {
        let n = Vector3::new(0.2, -0.3, 0.9).normalize();
        let t = Vector3::new(1.0, 0.4, 0.0);
        let t = (t - n * n.dot(&t)).normalize();
        JointState {
            position: Vector3::new(1.0, 2.0, 3.0),
            omega: Vector3::zeros(),
            alpha: 0.83,
            len_a: 1.3,
            len_b: 0.7,
            source_t: t,
            source_normal: n,
            sign_b: -1.0,
        }
    }

    /// Evaluates e_A, e_B, n at local variables x (ω, α, len_A, len_B) around the joint.
    fn eval(j: &JointState, x: &[f64; NUM_LOCAL]) -> [Vector3<f64>; 3] {
        let mut k = j.clone();
        k.omega = Vector3::new(x[0], x[1], x[2]);
        k.alpha = j.alpha + x[ALPHA];
        k.len_a = j.len_a + x[LEN_A];
        k.len_b = j.len_b + x[LEN_B];
        [k.edge_a(), k.edge_b(), k.normal()]
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let j = sample_joint();
        let analytic = [
            j.edge_derivatives(false),
            j.edge_derivatives(true),
            j.normal_derivatives(),
        ];
        // First derivatives by central differences (h = 1e-6: error ~1e-12 + ε/h ~ 1e-10);
        // second derivatives by the 4-point mixed stencil (h = 1e-4: error ~h² ~ 1e-8).
        let h1 = 1e-6;
        let h2 = 1e-4;
        for (f, d) in analytic.iter().enumerate() {
            assert!((eval(&j, &[0.0; 6])[f] - d.value).norm() < 1e-15);
            for k in 0..NUM_LOCAL {
                let mut xp = [0.0; 6];
                let mut xm = [0.0; 6];
                xp[k] = h1;
                xm[k] = -h1;
                let fd = (eval(&j, &xp)[f] - eval(&j, &xm)[f]) / (2.0 * h1);
                assert!(
                    (fd - d.jacobian[k]).norm() < 1e-8,
                    "f{f} ∂{k}: {fd} vs {}",
                    d.jacobian[k]
                );
                for l in 0..NUM_LOCAL {
                    let at = |sk: f64, sl: f64| {
                        let mut x = [0.0; 6];
                        x[k] += sk * h2;
                        x[l] += sl * h2;
                        eval(&j, &x)[f]
                    };
                    let fd2 = (at(1.0, 1.0) - at(1.0, -1.0) - at(-1.0, 1.0) + at(-1.0, -1.0))
                        / (4.0 * h2 * h2);
                    assert!(
                        (fd2 - d.hessian[k][l]).norm() < 1e-6,
                        "f{f} ∂{k}∂{l}: {fd2} vs {}",
                        d.hessian[k][l]
                    );
                }
            }
        }
    }

    #[test]
    fn alpha_is_the_angle_from_a_to_signed_b() {
        let mut j = sample_joint();
        for alpha in [0.1, 0.83, 1.6, 2.9] {
            j.alpha = alpha;
            assert!((j.measured_alpha() - alpha).abs() < 1e-13);
        }
    }

    #[test]
    fn rotation_reset_keeps_the_edges() {
        let mut j = sample_joint();
        j.omega = Vector3::new(0.3, -0.2, 0.5);
        let (a, b, n) = (j.edge_a(), j.edge_b(), j.normal());
        j.reset_rotation();
        assert_eq!(j.omega, Vector3::zeros());
        assert!((j.edge_a() - a).norm() < 1e-14);
        assert!((j.edge_b() - b).norm() < 1e-14);
        assert!((j.normal() - n).norm() < 1e-14);
    }

    #[test]
    fn rodrigues_is_a_rotation_and_smooth_at_zero() {
        let v = Vector3::new(0.3, -1.2, 0.7);
        for w in [
            Vector3::new(1e-5, 2e-5, -1e-5),
            Vector3::new(0.001, 0.0, 0.0009),
            Vector3::new(0.7, -0.4, 1.1),
        ] {
            let r = rotate(&w, &v);
            assert!((r.norm() - v.norm()).abs() < 1e-14);
            let exact = nalgebra::Rotation3::new(w) * v;
            assert!((r - exact).norm() < 1e-14, "{r} vs {exact}");
        }
        assert_eq!(cross_matrix(&v) * Vector3::x(), v.cross(&Vector3::x()));
    }
}
