//! Second-order forward-mode dual numbers over the 6 local joint variables
//! `(ω_x, ω_y, ω_z, α, len_A, len_B)`.
//!
//! The terminal-edge quantities of a segment (`e`, `n`, and above all the material angle `θ`,
//! which depends on the joint through the time-parallel transport of the source directors,
//! docs/design/MATH.md §4.3/§4.6) are short closed-form expressions of these variables. Evaluating
//! them once with value, gradient and Hessian carried along gives the exact 7 × 6 Jacobian and the
//! seven 6 × 6 Hessians of §4.6 at *any* ω (not only right after a rotation reset), without
//! hand-derived second derivatives of the transport. Everything lives on the stack.

// Index loops mirror the mathematical definitions of the product and chain rules.
#![allow(clippy::needless_range_loop)]

use std::ops::{Add, Mul, Neg, Sub};

/// Number of independent variables.
pub const N: usize = 6;

/// A scalar with its gradient and (symmetric) Hessian with respect to the 6 local variables.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual {
    /// Value.
    pub v: f64,
    /// Gradient.
    pub g: [f64; N],
    /// Hessian (both triangles stored).
    pub h: [[f64; N]; N],
}

impl Dual {
    /// A constant.
    pub fn constant(v: f64) -> Self {
        Dual {
            v,
            g: [0.0; N],
            h: [[0.0; N]; N],
        }
    }

    /// The independent variable `k` with value `v`.
    pub fn variable(v: f64, k: usize) -> Self {
        let mut d = Self::constant(v);
        d.g[k] = 1.0;
        d
    }

    /// `f(self)` given `f`, `f'`, `f''` at `self.v` (chain rule).
    #[inline]
    fn chain(&self, f0: f64, f1: f64, f2: f64) -> Self {
        let mut r = Self::constant(f0);
        for i in 0..N {
            r.g[i] = f1 * self.g[i];
        }
        // Hessians are symmetric: compute the upper triangle and mirror it.
        for i in 0..N {
            for j in i..N {
                let v = f1 * self.h[i][j] + f2 * self.g[i] * self.g[j];
                r.h[i][j] = v;
                r.h[j][i] = v;
            }
        }
        r
    }

    /// Product with a plain scalar.
    #[inline]
    pub fn scale(&self, s: f64) -> Self {
        let mut r = *self;
        r.v *= s;
        for i in 0..N {
            r.g[i] *= s;
            for j in 0..N {
                r.h[i][j] *= s;
            }
        }
        r
    }

    /// `1/x`.
    pub fn recip(&self) -> Self {
        let inv = 1.0 / self.v;
        self.chain(inv, -inv * inv, 2.0 * inv * inv * inv)
    }

    /// `√x` (x > 0).
    pub fn sqrt(&self) -> Self {
        let s = self.v.sqrt();
        self.chain(s, 0.5 / s, -0.25 / (s * self.v))
    }

    /// `sin x`.
    pub fn sin(&self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(s, c, -s)
    }

    /// `cos x`.
    pub fn cos(&self) -> Self {
        let (s, c) = self.v.sin_cos();
        self.chain(c, -s, -c)
    }

    /// `atan2(y, x)` with `y = self`; derivatives of the angle, which are smooth away from the
    /// origin (the branch cut only shifts the value by 2π).
    pub fn atan2(&self, x: &Dual) -> Self {
        let (a, b) = (self.v, x.v);
        let r2 = a * a + b * b;
        let r4 = r2 * r2;
        // φ(a, b) = atan2(a, b): φ_a = b/r², φ_b = −a/r², φ_aa = −2ab/r⁴, φ_bb = 2ab/r⁴,
        // φ_ab = (a² − b²)/r⁴.
        let (pa, pb) = (b / r2, -a / r2);
        let (paa, pbb, pab) = (-2.0 * a * b / r4, 2.0 * a * b / r4, (a * a - b * b) / r4);
        let mut r = Self::constant(a.atan2(b));
        for i in 0..N {
            r.g[i] = pa * self.g[i] + pb * x.g[i];
        }
        for i in 0..N {
            for j in i..N {
                let v = pa * self.h[i][j]
                    + pb * x.h[i][j]
                    + paa * self.g[i] * self.g[j]
                    + pbb * x.g[i] * x.g[j]
                    + pab * (self.g[i] * x.g[j] + x.g[i] * self.g[j]);
                r.h[i][j] = v;
                r.h[j][i] = v;
            }
        }
        r
    }
}

impl Add for Dual {
    type Output = Dual;
    #[inline]
    fn add(self, o: Dual) -> Dual {
        let mut r = self;
        r.v += o.v;
        for i in 0..N {
            r.g[i] += o.g[i];
            for j in 0..N {
                r.h[i][j] += o.h[i][j];
            }
        }
        r
    }
}

impl Sub for Dual {
    type Output = Dual;
    #[inline]
    fn sub(self, o: Dual) -> Dual {
        self + (-o)
    }
}

impl Neg for Dual {
    type Output = Dual;
    #[inline]
    fn neg(self) -> Dual {
        self.scale(-1.0)
    }
}

impl Mul for Dual {
    type Output = Dual;
    #[inline]
    fn mul(self, o: Dual) -> Dual {
        let mut r = Dual::constant(self.v * o.v);
        for i in 0..N {
            r.g[i] = self.g[i] * o.v + self.v * o.g[i];
        }
        for i in 0..N {
            for j in i..N {
                let v = self.h[i][j] * o.v
                    + self.v * o.h[i][j]
                    + self.g[i] * o.g[j]
                    + o.g[i] * self.g[j];
                r.h[i][j] = v;
                r.h[j][i] = v;
            }
        }
        r
    }
}

/// A 3-vector of duals.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct DVec3(pub [Dual; 3]);

impl DVec3 {
    /// A constant vector.
    pub fn constant(v: &nalgebra::Vector3<f64>) -> Self {
        DVec3([
            Dual::constant(v.x),
            Dual::constant(v.y),
            Dual::constant(v.z),
        ])
    }

    /// Values.
    pub fn value(&self) -> nalgebra::Vector3<f64> {
        nalgebra::Vector3::new(self.0[0].v, self.0[1].v, self.0[2].v)
    }

    /// Dot product.
    pub fn dot(&self, o: &DVec3) -> Dual {
        self.0[0] * o.0[0] + self.0[1] * o.0[1] + self.0[2] * o.0[2]
    }

    /// Dot product with a constant vector.
    pub fn dot_const(&self, o: &nalgebra::Vector3<f64>) -> Dual {
        self.0[0].scale(o.x) + self.0[1].scale(o.y) + self.0[2].scale(o.z)
    }

    /// Cross product.
    pub fn cross(&self, o: &DVec3) -> DVec3 {
        let (a, b) = (&self.0, &o.0);
        DVec3([
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ])
    }

    /// Cross product with a constant vector (linear: no dual products).
    pub fn cross_const(&self, o: &nalgebra::Vector3<f64>) -> DVec3 {
        let a = &self.0;
        DVec3([
            a[1].scale(o.z) - a[2].scale(o.y),
            a[2].scale(o.x) - a[0].scale(o.z),
            a[0].scale(o.y) - a[1].scale(o.x),
        ])
    }

    /// Product with a dual scalar.
    pub fn mul(&self, s: &Dual) -> DVec3 {
        DVec3([self.0[0] * *s, self.0[1] * *s, self.0[2] * *s])
    }

    /// Product with a plain scalar.
    pub fn scale(&self, s: f64) -> DVec3 {
        DVec3([self.0[0].scale(s), self.0[1].scale(s), self.0[2].scale(s)])
    }

    /// Sum.
    pub fn add(&self, o: &DVec3) -> DVec3 {
        DVec3([self.0[0] + o.0[0], self.0[1] + o.0[1], self.0[2] + o.0[2]])
    }

    /// Difference.
    pub fn sub(&self, o: &DVec3) -> DVec3 {
        DVec3([self.0[0] - o.0[0], self.0[1] - o.0[1], self.0[2] - o.0[2]])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// f(x) = atan2(x0·x1 + sin x2, √(x3² + 1)) · cos(x4)/x5 checked against central differences
    /// of value (gradient) and of the dual gradient (Hessian). Steps 1e-6: truncation ~1e-12,
    /// round-off ~1e-10 for O(1) values, so 1e-7 absolute is a safe margin.
    #[test]
    fn derivatives_match_finite_differences() {
        let f = |x: &[f64; N]| -> Dual {
            let d: Vec<Dual> = (0..N).map(|k| Dual::variable(x[k], k)).collect();
            let y = d[0] * d[1] + d[2].sin();
            let r = (d[3] * d[3] + Dual::constant(1.0)).sqrt();
            y.atan2(&r) * d[4].cos() * d[5].recip()
        };
        let x0 = [0.3, -0.7, 1.1, 0.4, 0.2, 1.7];
        let base = f(&x0);
        let h = 1e-6;
        for k in 0..N {
            let mut xp = x0;
            let mut xm = x0;
            xp[k] += h;
            xm[k] -= h;
            let (fp, fm) = (f(&xp), f(&xm));
            let fd = (fp.v - fm.v) / (2.0 * h);
            assert!((fd - base.g[k]).abs() < 1e-7, "g{k}: {fd} vs {}", base.g[k]);
            for l in 0..N {
                let fd2 = (fp.g[l] - fm.g[l]) / (2.0 * h);
                assert!((fd2 - base.h[k][l]).abs() < 1e-7, "h{k}{l}");
            }
        }
    }
}
