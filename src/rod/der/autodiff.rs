//! Test-support oracle: second-order forward-mode AD (hyper-dual numbers) of the *full*
//! path-dependent stencil energy (docs/design/MATH.md §2.8): reference directors `P_{ts}^{t}(us)`
//! of the current tangents, reference twist from the transported director and `atan2`, unwrapped
//! against the source twist. Independent of the analytic formulas of `energy.rs`/`hessian.rs`.

use std::ops::{Add, Div, Mul, Neg, Sub};

use nalgebra::{SMatrix, SVector, Vector3};

use super::{BendingModel, ElasticRod};

/// Hyper-dual number `re + e1 ε1 + e2 ε2 + e12 ε1ε2` (ε1² = ε2² = 0): one evaluation gives a
/// value, two directional first derivatives and one exact mixed second derivative.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HD {
    pub re: f64,
    pub e1: f64,
    pub e2: f64,
    pub e12: f64,
}

impl HD {
    pub fn cst(v: f64) -> Self {
        HD {
            re: v,
            e1: 0.0,
            e2: 0.0,
            e12: 0.0,
        }
    }
    /// Apply a scalar function with value `f`, derivative `d1` and second derivative `d2`.
    fn chain(self, f: f64, d1: f64, d2: f64) -> Self {
        HD {
            re: f,
            e1: d1 * self.e1,
            e2: d1 * self.e2,
            e12: d1 * self.e12 + d2 * self.e1 * self.e2,
        }
    }
    pub fn sqrt(self) -> Self {
        let s = self.re.sqrt();
        self.chain(s, 0.5 / s, -0.25 / (s * self.re))
    }
    pub fn sin(self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(s, c, -s)
    }
    pub fn cos(self) -> Self {
        let (s, c) = self.re.sin_cos();
        self.chain(c, -s, -c)
    }
    pub fn atan(self) -> Self {
        let q = 1.0 / (1.0 + self.re * self.re);
        self.chain(self.re.atan(), q, -2.0 * self.re * q * q)
    }
    /// `atan2(self, x)` through `θ0 + atan((y x0 − x y0)/(x x0 + y y0))`, exact near (x0, y0).
    pub fn atan2(self, x: HD) -> Self {
        let (y0, x0) = (self.re, x.re);
        let th0 = y0.atan2(x0);
        let num = self * HD::cst(x0) - x * HD::cst(y0);
        let den = x * HD::cst(x0) + self * HD::cst(y0);
        let mut r = (num / den).atan();
        r.re = th0;
        r
    }
}

impl Add for HD {
    type Output = HD;
    fn add(self, o: HD) -> HD {
        HD {
            re: self.re + o.re,
            e1: self.e1 + o.e1,
            e2: self.e2 + o.e2,
            e12: self.e12 + o.e12,
        }
    }
}
impl Sub for HD {
    type Output = HD;
    fn sub(self, o: HD) -> HD {
        self + (-o)
    }
}
impl Neg for HD {
    type Output = HD;
    fn neg(self) -> HD {
        HD {
            re: -self.re,
            e1: -self.e1,
            e2: -self.e2,
            e12: -self.e12,
        }
    }
}
impl Mul for HD {
    type Output = HD;
    fn mul(self, o: HD) -> HD {
        HD {
            re: self.re * o.re,
            e1: self.e1 * o.re + self.re * o.e1,
            e2: self.e2 * o.re + self.re * o.e2,
            e12: self.e12 * o.re + self.e1 * o.e2 + self.e2 * o.e1 + self.re * o.e12,
        }
    }
}
impl Div for HD {
    type Output = HD;
    fn div(self, o: HD) -> HD {
        let r = 1.0 / o.re;
        self * o.chain(r, -r * r, 2.0 * r * r * r)
    }
}

/// Minimal 3-vector over hyper-duals.
#[derive(Debug, Clone, Copy)]
struct V([HD; 3]);

impl V {
    fn cst(v: &Vector3<f64>) -> V {
        V([HD::cst(v.x), HD::cst(v.y), HD::cst(v.z)])
    }
    fn dot(&self, o: &V) -> HD {
        self.0[0] * o.0[0] + self.0[1] * o.0[1] + self.0[2] * o.0[2]
    }
    fn cross(&self, o: &V) -> V {
        let (a, b) = (&self.0, &o.0);
        V([
            a[1] * b[2] - a[2] * b[1],
            a[2] * b[0] - a[0] * b[2],
            a[0] * b[1] - a[1] * b[0],
        ])
    }
    fn scale(&self, s: HD) -> V {
        V([self.0[0] * s, self.0[1] * s, self.0[2] * s])
    }
    fn add(&self, o: &V) -> V {
        V([self.0[0] + o.0[0], self.0[1] + o.0[1], self.0[2] + o.0[2]])
    }
    fn sub(&self, o: &V) -> V {
        V([self.0[0] - o.0[0], self.0[1] - o.0[1], self.0[2] - o.0[2]])
    }
}

/// Transport without the exact-equality shortcut (which would drop the derivative parts).
fn transport(a: &V, b: &V, v: &V) -> V {
    let c = a.dot(b);
    let w = a.cross(b);
    w.scale(w.dot(v) / (HD::cst(1.0) + c))
        .add(&w.cross(v))
        .add(&v.scale(c))
}

/// Everything a stencil energy needs besides its 11 variables.
struct StencilData {
    ts: [Vector3<f64>; 2],
    us: [Vector3<f64>; 2],
    vs: [Vector3<f64>; 2],
    ms: f64,
    rest_len: [f64; 2],
    kbar: [f64; 2],
    mbar: f64,
    bk: [f64; 2],
    beta: f64,
    model: BendingModel,
}

/// Full path-dependent bend + twist energy of one stencil as a function of its 11 variables.
fn stencil_energy(q: &[HD; 11], s: &StencilData) -> HD {
    let x0 = V([q[0], q[1], q[2]]);
    let x1 = V([q[3], q[4], q[5]]);
    let x2 = V([q[6], q[7], q[8]]);
    let th = [q[9], q[10]];
    let es = [x1.sub(&x0), x2.sub(&x1)];
    let ls = [es[0].dot(&es[0]).sqrt(), es[1].dot(&es[1]).sqrt()];
    let one = HD::cst(1.0);
    let ts = [es[0].scale(one / ls[0]), es[1].scale(one / ls[1])];
    let mut u = [V::cst(&s.us[0]); 2];
    let mut d1 = [V::cst(&s.us[0]); 2];
    let mut d2 = [V::cst(&s.us[0]); 2];
    for c in 0..2 {
        let tsrc = V::cst(&s.ts[c]);
        let uc = transport(&tsrc, &ts[c], &V::cst(&s.us[c]));
        let vc = transport(&tsrc, &ts[c], &V::cst(&s.vs[c]));
        let (sn, cs) = (th[c].sin(), th[c].cos());
        u[c] = uc;
        d1[c] = uc.scale(cs).add(&vc.scale(sn));
        d2[c] = vc.scale(cs).sub(&uc.scale(sn));
    }
    let chi = one + ts[0].dot(&ts[1]);
    let kb = ts[0].cross(&ts[1]).scale(HD::cst(2.0) / chi);
    let lbar = s.rest_len[0] + s.rest_len[1];
    let kap = |c: usize| [kb.dot(&d2[c]), -kb.dot(&d1[c])];
    let k = [kap(0), kap(1)];
    let mut e = HD::cst(0.0);
    match s.model {
        BendingModel::Bergou2008 => {
            for c in 0..2 {
                let w = HD::cst(s.rest_len[c] / (lbar * lbar));
                for m in 0..2 {
                    let dk = k[c][m] - HD::cst(s.kbar[m]);
                    e = e + w * HD::cst(s.bk[m]) * dk * dk;
                }
            }
        }
        BendingModel::Bergou2010 => {
            for m in 0..2 {
                let dk = (k[0][m] + k[1][m]) * HD::cst(0.5) - HD::cst(s.kbar[m]);
                e = e + HD::cst(s.bk[m] / lbar) * dk * dk;
            }
        }
    }
    // Reference twist: angle about t_b from P_{t_a}^{t_b}(u_a) to u_b, unwrapped against ms.
    let w = transport(&ts[0], &ts[1], &u[0]);
    let sin = w.cross(&u[1]).dot(&ts[1]);
    let cos = w.dot(&u[1]);
    let mut phi = sin.atan2(cos);
    let two_pi = 2.0 * std::f64::consts::PI;
    phi.re += two_pi * ((s.ms - phi.re) / two_pi).round();
    let m = th[1] - th[0] + phi - HD::cst(s.mbar);
    e + HD::cst(s.beta / lbar) * m * m
}

/// Stretching energy of one edge as a function of its 6 variables.
fn stretch_energy(q: &[HD; 6], rest_len: f64, k: f64) -> HD {
    let e = V([q[3] - q[0], q[4] - q[1], q[5] - q[2]]);
    let l = e.dot(&e).sqrt();
    let s = l / HD::cst(rest_len) - HD::cst(1.0);
    HD::cst(0.5 * k * rest_len) * s * s
}

/// Gradient and Hessian of `f` at `x0` by hyper-dual evaluations (N(N+1)/2 of them).
fn hd_derivatives<const N: usize>(
    x0: &[f64; N],
    f: impl Fn(&[HD; N]) -> HD,
) -> (SVector<f64, N>, SMatrix<f64, N, N>) {
    let mut g = SVector::<f64, N>::zeros();
    let mut h = SMatrix::<f64, N, N>::zeros();
    for p in 0..N {
        for r in p..N {
            let mut q = [HD::cst(0.0); N];
            for (k, qk) in q.iter_mut().enumerate() {
                *qk = HD::cst(x0[k]);
            }
            q[p].e1 = 1.0;
            q[r].e2 = 1.0;
            let v = f(&q);
            h[(p, r)] = v.e12;
            h[(r, p)] = v.e12;
            if r == p {
                g[p] = v.e1;
            }
        }
    }
    (g, h)
}

impl ElasticRod {
    fn stencil_data(&self, i: usize) -> StencilData {
        let (a, b) = (i - 1, i);
        StencilData {
            ts: [self.src_t[a], self.src_t[b]],
            us: [self.src_u[a], self.src_u[b]],
            vs: [self.src_v[a], self.src_v[b]],
            ms: self.src_twist[i],
            rest_len: [self.rest_len[a], self.rest_len[b]],
            kbar: [self.rest_kappa[i].x, self.rest_kappa[i].y],
            mbar: self.rest_twist[i],
            bk: [self.bend_k[i].x, self.bend_k[i].y],
            beta: self.twist_k[i],
            model: self.model,
        }
    }

    /// AD oracle: (energy, gradient, Hessian) of the bend/twist stencil at vertex `i`, in the
    /// local order `(x_{i−1}, x_i, x_{i+1}, θ_{i−1}, θ_i)`.
    pub(super) fn ad_bend_twist_stencil(
        &self,
        i: usize,
    ) -> (f64, SVector<f64, 11>, SMatrix<f64, 11, 11>) {
        let mut x0 = [0.0; 11];
        for k in 0..3 {
            x0[k] = self.x[i - 1][k];
            x0[3 + k] = self.x[i][k];
            x0[6 + k] = self.x[i + 1][k];
        }
        x0[9] = self.theta[i - 1];
        x0[10] = self.theta[i];
        let data = self.stencil_data(i);
        let q0: [HD; 11] = x0.map(HD::cst);
        let e = stencil_energy(&q0, &data).re;
        let (g, h) = hd_derivatives(&x0, |q| stencil_energy(q, &data));
        (e, g, h)
    }

    /// AD oracle of the whole rod: energy, gradient and Hessian (dense, row-major).
    pub(super) fn ad_full(&self) -> (f64, Vec<f64>, Vec<f64>) {
        let n = self.num_dofs();
        let mut g = vec![0.0; n];
        let mut h = vec![0.0; n * n];
        let mut e = 0.0;
        for j in 0..self.num_edges() {
            let mut x0 = [0.0; 6];
            for k in 0..3 {
                x0[k] = self.x[j][k];
                x0[3 + k] = self.x[j + 1][k];
            }
            let (rl, k) = (self.rest_len[j], self.density[j] * self.stretch_k[j]);
            e += stretch_energy(&x0.map(HD::cst), rl, k).re;
            let (gl, hl) = hd_derivatives(&x0, |q| stretch_energy(q, rl, k));
            let dofs: Vec<usize> = (0..6).map(|q| 3 * j + q).collect();
            for (p, &dp) in dofs.iter().enumerate() {
                g[dp] += gl[p];
                for (r, &dr) in dofs.iter().enumerate() {
                    h[dp * n + dr] += hl[(p, r)];
                }
            }
        }
        for i in 1..self.num_vertices() - 1 {
            let (el, gl, hl) = self.ad_bend_twist_stencil(i);
            e += el;
            let dofs = self.stencil_dofs(i);
            for (p, &dp) in dofs.iter().enumerate() {
                g[dp] += gl[p];
                for (r, &dr) in dofs.iter().enumerate() {
                    h[dp * n + dr] += hl[(p, r)];
                }
            }
        }
        (e, g, h)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Hyper-dual derivatives of a closed-form function against hand-computed derivatives
    /// (exact arithmetic up to round-off: 1e-14).
    #[test]
    fn hyper_dual_matches_closed_form() {
        // f(x, y) = atan2(y, x)·sqrt(x) + sin(x y)/y at (0.7, -1.3)
        let (x0, y0) = (0.7f64, -1.3f64);
        let f = |q: &[HD; 2]| q[1].atan2(q[0]) * q[0].sqrt() + (q[0] * q[1]).sin() / q[1];
        let (g, h) = hd_derivatives(&[x0, y0], f);
        let r2 = x0 * x0 + y0 * y0;
        let th = y0.atan2(x0);
        let (tx, ty) = (-y0 / r2, x0 / r2);
        let (txx, txy, tyy) = (
            2.0 * x0 * y0 / (r2 * r2),
            (y0 * y0 - x0 * x0) / (r2 * r2),
            -2.0 * x0 * y0 / (r2 * r2),
        );
        let s = x0.sqrt();
        let (c, sn) = ((x0 * y0).cos(), (x0 * y0).sin());
        let gx = tx * s + th * 0.5 / s + c;
        let gy = ty * s + (x0 * c * y0 - sn) / (y0 * y0);
        let hxx = txx * s + tx / s - th * 0.25 / (s * x0) - y0 * sn;
        let hxy = txy * s + ty * 0.5 / s - x0 * sn;
        // d/dy [x cos(xy)/y − sin(xy)/y²]
        let hyy = tyy * s + (-x0 * x0 * sn * y0 - x0 * c) / (y0 * y0) - x0 * c / (y0 * y0)
            + 2.0 * sn / (y0 * y0 * y0);
        for (a, b) in [
            (g[0], gx),
            (g[1], gy),
            (h[(0, 0)], hxx),
            (h[(0, 1)], hxy),
            (h[(1, 1)], hyy),
        ] {
            assert!((a - b).abs() < 1e-13 * (1.0 + b.abs()), "{a} vs {b}");
        }
    }
}
