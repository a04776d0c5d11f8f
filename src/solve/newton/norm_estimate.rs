//! The scale estimate `‖A‖₂` of the Hessian modification (docs/design/MATH.md §7.3): Lanczos
//! iteration on the reduced values, with the extreme eigenvalues of the tridiagonal matrix by
//! Sturm bisection. Nothing here allocates.

// `!(a > b)` is used on purpose: it is also true when a value is NaN.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

use super::{dot, norm2, NewtonOptions};
use crate::solve::sparse::SymmetricPattern;

/// Largest-magnitude eigenvalue `‖A‖₂` of a symmetric matrix by Lanczos iteration; `mask`
/// marks rows excluded from the estimate. Stops when the extreme Ritz values change by less
/// than a tenth of `opts.norm_estimate_tol` (the margin keeps the *error*, not just the last
/// change, below the tolerance). Uses the three caller-owned vectors and no allocation.
pub(super) fn lanczos_norm(
    sp: &SymmetricPattern,
    values: &[f64],
    mask: &[bool],
    buf_a: &mut [f64],
    buf_b: &mut [f64],
    buf_c: &mut [f64],
    opts: &NewtonOptions,
) -> f64 {
    const MAX_LANCZOS: usize = 64;
    let mut alphas = [0.0_f64; MAX_LANCZOS];
    let mut betas = [0.0_f64; MAX_LANCZOS];
    let (mut q_prev, mut q, mut w) = (buf_a, buf_b, buf_c);
    for (k, x) in q.iter_mut().enumerate() {
        *x = if mask[k] {
            0.0
        } else {
            1.0 + 0.5 * (0.9 * k as f64 + 0.1).cos()
        };
    }
    let nq = norm2(q);
    if nq == 0.0 {
        return 0.0;
    }
    q.iter_mut().for_each(|x| *x /= nq);
    q_prev.fill(0.0);
    let mut beta_prev = 0.0;
    let mut est = 0.0;
    for j in 0..MAX_LANCZOS {
        sp.sym_matvec(values, q, w);
        for (x, &m) in w.iter_mut().zip(mask) {
            if m {
                *x = 0.0;
            }
        }
        let alpha = dot(q, w);
        for ((x, &a), &b) in w.iter_mut().zip(q.iter()).zip(q_prev.iter()) {
            *x -= alpha * a + beta_prev * b;
        }
        let beta = norm2(w);
        alphas[j] = alpha;
        let new_est = tridiagonal_abs_max(&alphas[..=j], &betas[..j]);
        if !new_est.is_finite() {
            return est;
        }
        let converged = j > 0 && (new_est - est).abs() <= 0.1 * opts.norm_estimate_tol * new_est;
        est = new_est;
        if converged || !(beta > 1e-14 * est.max(f64::MIN_POSITIVE)) {
            break;
        }
        betas[j] = beta;
        std::mem::swap(&mut q_prev, &mut q);
        std::mem::swap(&mut q, &mut w);
        q.iter_mut().for_each(|x| *x /= beta);
        beta_prev = beta;
    }
    est
}

/// `max |λ|` of the symmetric tridiagonal matrix (diagonal `a`, off-diagonal `b`), by Sturm
/// bisection for the two extreme eigenvalues (no allocation).
fn tridiagonal_abs_max(a: &[f64], b: &[f64]) -> f64 {
    let k = a.len();
    // Number of eigenvalues below x (Sturm sequence of the LDLᵀ pivots of T − xI).
    let count_below = |x: f64| -> usize {
        let mut cnt = 0;
        let mut d = 1.0;
        for i in 0..k {
            let off = if i > 0 { b[i - 1] * b[i - 1] / d } else { 0.0 };
            d = a[i] - x - off;
            if d == 0.0 {
                d = -f64::EPSILON * (a[i].abs() + x.abs() + f64::MIN_POSITIVE);
            }
            if d < 0.0 {
                cnt += 1;
            }
        }
        cnt
    };
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for i in 0..k {
        let r =
            if i > 0 { b[i - 1].abs() } else { 0.0 } + if i < b.len() { b[i].abs() } else { 0.0 };
        lo = lo.min(a[i] - r);
        hi = hi.max(a[i] + r);
    }
    let bisect = |target: usize| -> f64 {
        // Smallest x with count_below(x) ≥ target, i.e. the target-th eigenvalue (1-based).
        let (mut l, mut h) = (lo, hi);
        for _ in 0..200 {
            let mid = 0.5 * (l + h);
            if mid <= l || mid >= h {
                break;
            }
            if count_below(mid) >= target {
                h = mid;
            } else {
                l = mid;
            }
        }
        0.5 * (l + h)
    };
    let lmin = bisect(1);
    let lmax = bisect(k);
    lmin.abs().max(lmax.abs())
}
