//! Terminal edges of a segment as functions of its joint (docs/design/MATH.md §4.3, §4.6).
//!
//! A segment end owned by joint `J` on rod `X` has the oriented terminal edge `E = s_X e_X`, the
//! vertices `x_tail = p − E/2 + o_X n`, `x_tip = p + E/2 + o_X n` and the material angle
//! `θ = atan2(−(σn)·u, (σn)·v)` with `(u, v)` the segment's source directors transported to the
//! tangent of `E`, unwrapped against the source angle.
//!
//! Values are computed with plain floats exactly as the rod computes its own frames (so the
//! rod's reference directors are bit-identical to the ones used here); derivatives with the
//! 6-variable duals of [`super::dual`], which are exact at any ω.

use nalgebra::Vector3;

use super::dual::{DVec3, Dual, N};
use super::joint::JointState;
use crate::rod::der::frame::{parallel_transport, ANTIPARALLEL_EPS};

type V3 = Vector3<f64>;

/// Rows of a terminal Jacobian: tail xyz, tip xyz, θ.
pub const TERMINAL_ROWS: usize = 7;
/// Columns of a terminal Jacobian: the joint's 9 variables `(p, ω, α, len_A, len_B)`.
pub const JOINT_COLS: usize = 9;

/// How a segment end hangs on its joint.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentEnd {
    /// Joint index.
    pub joint: usize,
    /// `false` = rod A, `true` = rod B.
    pub rod_b: bool,
    /// `s_X = ±1`: orientation of the segment relative to `e_X` (§4.1).
    pub sign: f64,
    /// Layer offset `o_X` along `n` (`+h/2` for A, `−h/2` for B).
    pub offset: f64,
    /// `σ = ±1`: the terminal edge's `d2` equals `σ n`.
    pub sigma: f64,
}

/// Joint edge vectors and normal as duals over `(ω, α, len_A, len_B)`.
#[derive(Clone, Copy, Debug)]
pub struct JointDuals {
    /// `e_A`, `e_B`.
    pub e: [DVec3; 2],
    /// `n`.
    pub n: DVec3,
}

/// Rodrigues rotation `R(ω) v` on duals, with the same small-angle series as
/// [`super::joint::rotate`] so that values and derivatives belong to the same function.
fn rotate_dual(omega: &DVec3, v: &DVec3) -> DVec3 {
    let th2 = omega.dot(omega);
    let (s, c) = if th2.v < 2e-6 {
        (
            Dual::constant(1.0) - th2.scale(1.0 / 6.0),
            Dual::constant(0.5) - th2.scale(1.0 / 24.0),
        )
    } else {
        let th = th2.sqrt();
        (
            th.sin() * th.recip(),
            (Dual::constant(1.0) - th.cos()) * th2.recip(),
        )
    };
    let cos = Dual::constant(1.0) - c * th2;
    v.mul(&cos)
        .add(&omega.cross(v).mul(&s))
        .add(&omega.mul(&(omega.dot(v) * c)))
}

/// Duals from the closed-form derivatives of [`JointState`] (valid at ω = 0).
fn from_closed_form(d: &super::joint::VectorDerivatives) -> DVec3 {
    let comp = |c: usize| {
        let mut x = Dual::constant(d.value[c]);
        for k in 0..N {
            x.g[k] = d.jacobian[k][c];
            for l in 0..N {
                x.h[k][l] = d.hessian[k][l][c];
            }
        }
        x
    };
    DVec3([comp(0), comp(1), comp(2)])
}

/// `e_A`, `e_B`, `n` of a joint with derivatives with respect to its local variables.
///
/// Right after a rotation reset (ω = 0, the Newton hot path) the closed forms of
/// [`JointState::edge_derivatives`] are used; otherwise the general Rodrigues map on duals.
pub fn joint_duals(j: &JointState) -> JointDuals {
    if j.omega == V3::zeros() {
        return JointDuals {
            e: [
                from_closed_form(&j.edge_derivatives(false)),
                from_closed_form(&j.edge_derivatives(true)),
            ],
            n: from_closed_form(&j.normal_derivatives()),
        };
    }
    joint_duals_rodrigues(j)
}

/// [`joint_duals`] through the Rodrigues map on duals (any ω).
pub fn joint_duals_rodrigues(j: &JointState) -> JointDuals {
    let omega = DVec3([
        Dual::variable(j.omega.x, 0),
        Dual::variable(j.omega.y, 1),
        Dual::variable(j.omega.z, 2),
    ]);
    let half = Dual::variable(j.alpha, 3).scale(0.5);
    let (c, s) = (half.cos(), half.sin());
    let ts = DVec3::constant(&j.source_t);
    let w = DVec3::constant(&j.source_normal.cross(&j.source_t));
    // t_A = R_{n_s}(−α/2) t_s, t_B = sign_B R_{n_s}(α/2) t_s (t_s ⟂ n_s).
    let ta = ts.mul(&c).sub(&w.mul(&s));
    let tb = ts.mul(&c).add(&w.mul(&s)).scale(j.sign_b);
    let ea = rotate_dual(&omega, &ta).mul(&Dual::variable(j.len_a, 4));
    let eb = rotate_dual(&omega, &tb).mul(&Dual::variable(j.len_b, 5));
    let n = rotate_dual(&omega, &DVec3::constant(&j.source_normal));
    JointDuals { e: [ea, eb], n }
}

/// Terminal-edge vertex positions `(x_tail, x_tip)` of an end from plain joint values.
pub fn terminal_positions(j: &JointState, end: &SegmentEnd) -> (V3, V3) {
    let ex = if end.rod_b { j.edge_b() } else { j.edge_a() };
    let e = ex * end.sign;
    let mid = j.position + j.normal() * end.offset;
    (mid - e * 0.5, mid + e * 0.5)
}

/// Shift `theta` by the multiple of 2π that brings it closest to `reference` (§4.3).
#[inline]
pub fn unwrap_to(theta: f64, reference: f64) -> f64 {
    let two_pi = 2.0 * std::f64::consts::PI;
    theta + two_pi * ((reference - theta) / two_pi).round()
}

/// The terminal material angle for tangent `t` (computed by the caller from the vertex
/// positions exactly as the rod does), normal `n`, and the edge's source frame.
pub fn terminal_theta(t: &V3, n: &V3, sigma: f64, src: (&V3, &V3, &V3), src_theta: f64) -> f64 {
    let u = parallel_transport(src.0, t, src.1);
    let v = parallel_transport(src.0, t, src.2);
    let s = n * sigma;
    unwrap_to((-s.dot(&u)).atan2(s.dot(&v)), src_theta)
}

/// Jacobian and Hessians of the 7 terminal rod scalars of one end w.r.t. its joint's 9
/// variables: `jac[r][c]`, `hess[r][k][l]` over the 6 local variables (p enters linearly).
#[derive(Clone, Copy, Debug)]
pub struct TerminalDerivatives {
    /// `∂(tail, tip, θ)/∂(p, ω, α, len_A, len_B)`.
    pub jac: [[f64; JOINT_COLS]; TERMINAL_ROWS],
    /// `∂²/∂q²` with `q = (ω, α, len_A, len_B)`.
    pub hess: [[[f64; N]; N]; TERMINAL_ROWS],
}

/// Derivatives of an end's terminal quantities (`src` = the terminal edge's source tangent and
/// directors). Exact for the path-dependent definition of θ at any state, except at the
/// antiparallel singularity of the transport, where θ is frozen like the rod's frame.
pub fn terminal_derivatives(
    jd: &JointDuals,
    end: &SegmentEnd,
    src: (&V3, &V3, &V3),
) -> TerminalDerivatives {
    let ex = jd.e[usize::from(end.rod_b)];
    let e = ex.scale(end.sign);
    let on = jd.n.scale(end.offset);
    let half = e.scale(0.5);
    let tail = on.sub(&half);
    let tip = on.add(&half);
    let mut out = TerminalDerivatives {
        jac: [[0.0; JOINT_COLS]; TERMINAL_ROWS],
        hess: [[[0.0; N]; N]; TERMINAL_ROWS],
    };
    for c in 0..3 {
        for (r, q) in [(c, &tail.0[c]), (3 + c, &tip.0[c])] {
            out.jac[r][c] = 1.0;
            out.jac[r][3..].copy_from_slice(&q.g);
            out.hess[r] = q.h;
        }
    }
    // θ through the transport of the source directors to t = E/|E|.
    let inv_len = e.dot(&e).sqrt().recip();
    let t = e.mul(&inv_len);
    let (ts, us, vs) = src;
    let c = t.dot_const(ts);
    if 1.0 + c.v >= ANTIPARALLEL_EPS {
        // b = ts × t = −(t × ts); P(w) = b (b·w)/(1 + c) + b × w + c w.
        let b = t.cross_const(ts).scale(-1.0);
        let inv = (Dual::constant(1.0) + c).recip();
        let transport = |w: &V3| -> DVec3 {
            let cw = DVec3([c.scale(w.x), c.scale(w.y), c.scale(w.z)]);
            b.mul(&(b.dot_const(w) * inv))
                .add(&b.cross_const(w))
                .add(&cw)
        };
        let u = transport(us);
        let v = transport(vs);
        let s = jd.n.scale(end.sigma);
        let theta = (-s.dot(&u)).atan2(&s.dot(&v));
        out.jac[6][3..].copy_from_slice(&theta.g);
        out.hess[6] = theta.h;
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample_joint(omega: V3) -> JointState {
        let n = Vector3::new(0.2, -0.3, 0.9).normalize();
        let t = Vector3::new(1.0, 0.4, 0.0);
        let t = (t - n * n.dot(&t)).normalize();
        JointState {
            position: Vector3::new(1.0, 2.0, 3.0),
            omega,
            alpha: 0.83,
            len_a: 1.3,
            len_b: 0.7,
            source_t: t,
            source_normal: n,
            sign_b: -1.0,
        }
    }

    /// The duals reproduce the closed forms of `JointState::edge_derivatives` at ω = 0 (to
    /// round-off: both are exact expressions of the same quantities).
    #[test]
    fn duals_match_closed_forms_at_zero_rotation() {
        let j = sample_joint(V3::zeros());
        let d = joint_duals_rodrigues(&j);
        for (k, cf) in [j.edge_derivatives(false), j.edge_derivatives(true)]
            .iter()
            .enumerate()
        {
            for c in 0..3 {
                assert!((d.e[k].0[c].v - cf.value[c]).abs() < 1e-15);
                for a in 0..N {
                    assert!((d.e[k].0[c].g[a] - cf.jacobian[a][c]).abs() < 1e-14);
                    for b in 0..N {
                        assert!((d.e[k].0[c].h[a][b] - cf.hessian[a][b][c]).abs() < 1e-14);
                    }
                }
            }
        }
        let nd = j.normal_derivatives();
        for c in 0..3 {
            for a in 0..N {
                assert!((d.n.0[c].g[a] - nd.jacobian[a][c]).abs() < 1e-14);
            }
        }
    }

    /// θ derivatives against central differences of `terminal_theta` at ω ≠ 0, with a source
    /// frame different from the current tangent (so the transport terms are exercised).
    /// h = 1e-5 for the FD of the dual gradient: truncation ~h² ≈ 1e-10, so 1e-7 is safe.
    #[test]
    fn theta_derivatives_match_finite_differences() {
        let j0 = sample_joint(V3::new(0.05, -0.1, 0.2));
        let end = SegmentEnd {
            joint: 0,
            rod_b: true,
            sign: -1.0,
            offset: -0.1,
            sigma: 1.0,
        };
        // Source frame: a slightly different tangent with a frame orthonormal to it.
        let e0 = j0.edge_b() * end.sign;
        let ts = (e0.normalize() + V3::new(0.05, 0.02, -0.03)).normalize();
        let us = ts.cross(&V3::new(0.3, 0.1, 1.0)).normalize();
        let vs = ts.cross(&us);
        let src = (&ts, &us, &vs);
        let eval = |x: &[f64; 6]| -> f64 {
            let mut j = j0.clone();
            j.omega += V3::new(x[0], x[1], x[2]);
            j.alpha += x[3];
            j.len_a += x[4];
            j.len_b += x[5];
            let (a, b) = terminal_positions(&j, &end);
            let e = b - a;
            terminal_theta(&(e / e.norm()), &j.normal(), end.sigma, src, 0.0)
        };
        let at = |x: &[f64; 6]| -> TerminalDerivatives {
            let mut j = j0.clone();
            j.omega += V3::new(x[0], x[1], x[2]);
            j.alpha += x[3];
            j.len_a += x[4];
            j.len_b += x[5];
            terminal_derivatives(&joint_duals(&j), &end, src)
        };
        let d = at(&[0.0; 6]);
        let h = 1e-6;
        for k in 0..6 {
            let mut xp = [0.0; 6];
            let mut xm = [0.0; 6];
            xp[k] = h;
            xm[k] = -h;
            let fd = (eval(&xp) - eval(&xm)) / (2.0 * h);
            assert!(
                (fd - d.jac[6][3 + k]).abs() < 1e-8,
                "θ,{k}: {fd} vs {}",
                d.jac[6][3 + k]
            );
            let h2 = 1e-5;
            xp[k] = h2;
            xm[k] = -h2;
            let (dp, dm) = (at(&xp), at(&xm));
            for l in 0..6 {
                let fd2 = (dp.jac[6][3 + l] - dm.jac[6][3 + l]) / (2.0 * h2);
                assert!((fd2 - d.hess[6][k][l]).abs() < 1e-7, "θ,{k}{l}");
                for r in 0..6 {
                    let fdr = (dp.jac[r][3 + l] - dm.jac[r][3 + l]) / (2.0 * h2);
                    assert!((fdr - d.hess[r][k][l]).abs() < 1e-7, "x{r},{k}{l}");
                }
            }
        }
        // At the source tangent, the spec's closed form ∂θ/∂α = 0 holds (§4.6).
        let mut j = sample_joint(V3::zeros());
        j.alpha = 0.9;
        let e = j.edge_b() * end.sign;
        let t = e.normalize();
        let u = t.cross(&j.source_normal).normalize();
        let v = t.cross(&u);
        let d = terminal_derivatives(&joint_duals(&j), &end, (&t, &u, &v));
        assert!(d.jac[6][3 + 3].abs() < 1e-14, "{}", d.jac[6][6]);
    }
}
