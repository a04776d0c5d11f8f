//! Natural cubic splines in ℝ^D, generic over the scalar type (f64 or dual numbers), with exactly
//! the conventions of docs/design/MATH.md §1.4: knot derivatives from the natural tridiagonal
//! system, pieces `a + b f + c f² + d f³`, LEFT-sided interval selection with clamping, and cubic
//! extrapolation of the end pieces outside the knot range.

use thiserror::Error;

use super::scalar::Scalar;

/// Why a spline could not be built.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum SplineError {
    #[error("a spline needs at least two knots, got {0}")]
    TooFewKnots(usize),
    #[error("{knots} knots but {points} points")]
    LengthMismatch { knots: usize, points: usize },
    #[error("knots must increase strictly: t[{index}] = {next} does not exceed t[{prev_index}] = {prev}", prev_index = index - 1)]
    NonIncreasingKnots { index: usize, prev: f64, next: f64 },
    #[error("knot or point {index} is not finite")]
    NonFinite { index: usize },
}

/// `i(t) = clamp(ℓ(t) − 1, 0, n − 2)` with `ℓ(t)` = number of knots strictly less than `t`
/// (docs/design/MATH.md §1.4). A parameter equal to an interior knot `t_k` therefore uses piece `k
/// − 1`, and parameters outside the knot range use the first / last piece (extrapolation).
/// `knots` must hold at least two increasing values.
#[inline]
pub fn interval_index(knots: &[f64], t: f64) -> usize {
    let below = knots.partition_point(|&k| k < t);
    below.saturating_sub(1).min(knots.len().saturating_sub(2))
}

/// A natural cubic spline `P: ℝ → ℝ^D` through given points at given knots.
#[derive(Clone, Debug)]
pub struct NaturalCubicSpline<T: Scalar, const D: usize> {
    knots: Vec<T>,
    /// Real parts of the knots, for the interval search (comparisons are by value, §1.13).
    knot_values: Vec<f64>,
    /// Piece `i`: `[a_i, b_i, c_i, d_i]`, each in ℝ^D, in the local coordinate `f = t − t_i`.
    pieces: Vec<[[T; D]; 4]>,
}

impl<T: Scalar, const D: usize> NaturalCubicSpline<T, D> {
    /// Interpolates `points[i]` at `knots[i]`. Two knots give the straight line; three or more
    /// the natural cubic spline (zero second derivative at both ends).
    pub fn new(knots: &[T], points: &[[T; D]]) -> Result<Self, SplineError> {
        let n = knots.len();
        if n < 2 {
            return Err(SplineError::TooFewKnots(n));
        }
        if points.len() != n {
            return Err(SplineError::LengthMismatch {
                knots: n,
                points: points.len(),
            });
        }
        let knot_values: Vec<f64> = knots.iter().map(|k| k.value()).collect();
        for (i, (kv, p)) in knot_values.iter().zip(points).enumerate() {
            if !kv.is_finite() || p.iter().any(|c| !c.value().is_finite()) {
                return Err(SplineError::NonFinite { index: i });
            }
            // Compare by value: a zero or negative interval makes the system singular.
            if i > 0 && *kv <= knot_values[i - 1] {
                return Err(SplineError::NonIncreasingKnots {
                    index: i,
                    prev: knot_values[i - 1],
                    next: *kv,
                });
            }
        }

        let zero = [T::zero(); D];
        let h: Vec<T> = (0..n - 1).map(|i| knots[i + 1] - knots[i]).collect();
        let delta: Vec<[T; D]> = (0..n - 1)
            .map(|i| std::array::from_fn(|c| points[i + 1][c] - points[i][c]))
            .collect();

        let mut pieces = Vec::with_capacity(n - 1);
        if n == 2 {
            // Linear: P(t) = P_0 + (t − t_0)·Δ_0/h_0.
            let b: [T; D] = std::array::from_fn(|c| delta[0][c] / h[0]);
            pieces.push([points[0], b, zero, zero]);
        } else {
            let k = solve_knot_derivatives(&h, &delta);
            for i in 0..n - 1 {
                let inv_h = h[i].recip();
                let mut c_i = zero;
                let mut d_i = zero;
                for c in 0..D {
                    let slope = delta[i][c] / h[i];
                    // c_i = (3Δ_i/h_i − 2k_i − k_{i+1})/h_i, d_i = (−2Δ_i/h_i + k_i + k_{i+1})/h_i².
                    c_i[c] = (slope * 3.0 - k[i][c] * 2.0 - k[i + 1][c]) * inv_h;
                    d_i[c] = (k[i][c] + k[i + 1][c] - slope * 2.0) * inv_h * inv_h;
                }
                pieces.push([points[i], k[i], c_i, d_i]);
            }
        }
        Ok(NaturalCubicSpline {
            knots: knots.to_vec(),
            knot_values,
            pieces,
        })
    }

    /// The knots.
    pub fn knots(&self) -> &[T] {
        &self.knots
    }

    /// Index of the piece used for parameter value `t` (left-sided, clamped; see
    /// [`interval_index`]).
    #[inline]
    pub fn piece_index(&self, t: f64) -> usize {
        interval_index(&self.knot_values, t)
    }

    /// `P(t)`; outside the knot range the end cubic is extrapolated.
    #[inline]
    pub fn eval(&self, t: T) -> [T; D] {
        let i = self.piece_index(t.value());
        let f = t - self.knots[i];
        let [a, b, c, d] = &self.pieces[i];
        // Horner form a + f(b + f(c + f d)).
        std::array::from_fn(|j| a[j] + f * (b[j] + f * (c[j] + f * d[j])))
    }

    /// `P'(t) = b + 2c f + 3d f²`.
    #[inline]
    pub fn derivative(&self, t: T) -> [T; D] {
        let i = self.piece_index(t.value());
        let f = t - self.knots[i];
        let [_, b, c, d] = &self.pieces[i];
        std::array::from_fn(|j| b[j] + f * (c[j] * 2.0 + f * (d[j] * 3.0)))
    }

    /// The second derivative `P''(t) = 2c + 6d f` (used to check the natural end conditions).
    #[inline]
    pub fn second_derivative(&self, t: T) -> [T; D] {
        let i = self.piece_index(t.value());
        let f = t - self.knots[i];
        let [_, _, c, d] = &self.pieces[i];
        std::array::from_fn(|j| c[j] * 2.0 + f * (d[j] * 6.0))
    }
}

/// Solves the natural-spline tridiagonal system of docs/design/MATH.md §1.4 for the knot
/// derivatives `k_i` (`h.len() + 1 ≥ 3` knots) with the Thomas algorithm. The matrix is strictly
/// diagonally dominant (|2/h_0| > |1/h_0|, |2(1/h_{i−1} + 1/h_i)| > 1/h_{i−1} + 1/h_i), so
/// elimination without pivoting is stable.
fn solve_knot_derivatives<T: Scalar, const D: usize>(h: &[T], delta: &[[T; D]]) -> Vec<[T; D]> {
    let n = h.len() + 1;
    let inv_h: Vec<T> = h.iter().map(|&x| x.recip()).collect();
    // Right-hand side entries 3Δ_i/h_i² for every interval.
    let rhs_part: Vec<[T; D]> = (0..n - 1)
        .map(|i| std::array::from_fn(|c| delta[i][c] * inv_h[i] * inv_h[i] * 3.0))
        .collect();
    let row = |i: usize| -> (T, T, T, [T; D]) {
        // (lower, diagonal, upper, rhs) of row i.
        if i == 0 {
            (T::zero(), inv_h[0] * 2.0, inv_h[0], rhs_part[0])
        } else if i == n - 1 {
            (inv_h[n - 2], inv_h[n - 2] * 2.0, T::zero(), rhs_part[n - 2])
        } else {
            let r = std::array::from_fn(|c| rhs_part[i - 1][c] + rhs_part[i][c]);
            (inv_h[i - 1], (inv_h[i - 1] + inv_h[i]) * 2.0, inv_h[i], r)
        }
    };
    // Forward sweep: c'_i = c_i/m_i, d'_i = (r_i − a_i d'_{i−1})/m_i, m_i = b_i − a_i c'_{i−1}.
    let mut cp: Vec<T> = Vec::with_capacity(n);
    let mut dp: Vec<[T; D]> = Vec::with_capacity(n);
    for i in 0..n {
        let (a, b, c, r) = row(i);
        if i == 0 {
            let inv_m = b.recip();
            cp.push(c * inv_m);
            dp.push(std::array::from_fn(|j| r[j] * inv_m));
        } else {
            let inv_m = (b - a * cp[i - 1]).recip();
            cp.push(c * inv_m);
            let prev = dp[i - 1];
            dp.push(std::array::from_fn(|j| (r[j] - a * prev[j]) * inv_m));
        }
    }
    // Back substitution, in place in dp.
    for i in (0..n - 1).rev() {
        let next = dp[i + 1];
        for j in 0..D {
            dp[i][j] -= cp[i] * next[j];
        }
    }
    dp
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::scalar::Dual;

    #[test]
    fn interval_selection_is_left_sided_and_clamped() {
        let knots = [0.0, 1.0, 2.0, 3.0];
        assert_eq!(interval_index(&knots, -5.0), 0);
        assert_eq!(interval_index(&knots, 0.0), 0);
        assert_eq!(interval_index(&knots, 0.5), 0);
        // At an interior knot t_k the piece k−1 is used.
        assert_eq!(interval_index(&knots, 1.0), 0);
        assert_eq!(interval_index(&knots, 1.0 + 1e-15), 1);
        assert_eq!(interval_index(&knots, 2.0), 1);
        assert_eq!(interval_index(&knots, 3.0), 2);
        assert_eq!(interval_index(&knots, 7.0), 2);
    }

    #[test]
    fn straight_line_is_reproduced_including_extrapolation() {
        // Collinear points with non-uniform knots but positions linear in t: the natural spline
        // of linear data is that line (k_i = slope solves the system exactly), so the error is
        // pure round-off: 1e-14 on O(10) values.
        let knots = [0.0, 0.3, 1.1, 1.5, 2.6];
        let line = |t: f64| [2.0 - 3.0 * t, 0.5 + 4.0 * t, 7.0];
        let pts: Vec<[f64; 3]> = knots.iter().map(|&t| line(t)).collect();
        let s = NaturalCubicSpline::new(&knots, &pts).expect("valid spline");
        for &t in &[-0.7, 0.0, 0.2, 0.3, 0.77, 1.5, 2.2, 2.6, 3.4] {
            let p = s.eval(t);
            let d = s.derivative(t);
            let e = line(t);
            for c in 0..3 {
                assert!((p[c] - e[c]).abs() < 1e-14, "t={t} c={c}");
            }
            assert!((d[0] + 3.0).abs() < 1e-13 && (d[1] - 4.0).abs() < 1e-13 && d[2].abs() < 1e-13);
        }
    }

    #[test]
    fn three_point_system_matches_hand_solution() {
        // Knots 0, 1, 2 and values 0, 1, 0 (D = 1). The system
        //   2k0 + k1 = 3, k0 + 4k1 + k2 = 0, k1 + 2k2 = −3
        // has the solution k0 = 1.5, k1 = 0, k2 = −1.5; piece 0 is then
        //   P(t) = 1.5t − 0.5t³ (c0 = 0, d0 = −0.5). Exact binary fractions: tolerance 1e-15.
        let s = NaturalCubicSpline::new(&[0.0, 1.0, 2.0], &[[0.0], [1.0], [0.0]]).expect("valid");
        for &t in &[0.0, 0.25, 0.5, 1.0, 1.5, 2.0, 2.5, -0.5] {
            let exact = if t <= 1.0 {
                1.5 * t - 0.5 * t * t * t
            } else {
                // Symmetric: P(t) = P(2 − t).
                let u = 2.0 - t;
                1.5 * u - 0.5 * u * u * u
            };
            assert!((s.eval(t)[0] - exact).abs() < 1e-15, "t={t}");
        }
        assert!((s.derivative(0.0)[0] - 1.5).abs() < 1e-15);
        assert!(s.derivative(1.0)[0].abs() < 1e-15);
    }

    #[test]
    fn natural_end_conditions_interpolation_and_c2_continuity() {
        // Random-looking data; checks that hold for the exact spline, so tolerances only cover
        // round-off amplified by the condition of the tridiagonal system (≤ ~10) and by the
        // magnitude of the second derivatives (~10² here): 1e-11.
        let knots = [0.0, 0.13, 0.4, 0.41, 0.9, 1.0];
        let pts = [
            [0.0, 1.0],
            [0.3, -0.2],
            [1.1, 0.5],
            [1.15, 0.52],
            [0.2, 2.0],
            [-0.4, 1.0],
        ];
        let s = NaturalCubicSpline::new(&knots, &pts).expect("valid");
        for (t, p) in knots.iter().zip(&pts) {
            let v = s.eval(*t);
            assert!((v[0] - p[0]).abs() < 1e-14 && (v[1] - p[1]).abs() < 1e-14);
        }
        let d2a = s.second_derivative(0.0);
        let d2b = s.second_derivative(1.0);
        for c in 0..2 {
            assert!(
                d2a[c].abs() < 1e-11 && d2b[c].abs() < 1e-11,
                "{d2a:?} {d2b:?}"
            );
        }
        // C1 and C2 continuity at interior knots: compare the left piece at its right end with
        // the right piece at its left end.
        for k in 1..knots.len() - 1 {
            let (lp, rp) = (&s.pieces[k - 1], &s.pieces[k]);
            let h = knots[k] - knots[k - 1];
            for c in 0..2 {
                let d1_left = lp[1][c] + 2.0 * lp[2][c] * h + 3.0 * lp[3][c] * h * h;
                let d2_left = 2.0 * lp[2][c] + 6.0 * lp[3][c] * h;
                assert!((d1_left - rp[1][c]).abs() < 1e-11);
                assert!((d2_left - 2.0 * rp[2][c]).abs() < 1e-9 * (1.0 + d2_left.abs()));
            }
        }
    }

    #[test]
    fn two_knots_are_linear() {
        let s = NaturalCubicSpline::new(&[1.0, 3.0], &[[1.0, 2.0], [5.0, 0.0]]).expect("valid");
        let p = s.eval(4.0);
        assert_eq!(p, [7.0, -1.0]);
        assert_eq!(s.derivative(0.0), [2.0, -1.0]);
    }

    #[test]
    fn rejects_bad_input() {
        let p = [[0.0], [1.0], [2.0]];
        assert!(matches!(
            NaturalCubicSpline::new(&[0.0, 1.0, 1.0], &p),
            Err(SplineError::NonIncreasingKnots { index: 2, .. })
        ));
        assert!(matches!(
            NaturalCubicSpline::new(&[0.0], &p[..1]),
            Err(SplineError::TooFewKnots(1))
        ));
        assert!(matches!(
            NaturalCubicSpline::new(&[0.0, 1.0], &p),
            Err(SplineError::LengthMismatch { .. })
        ));
        assert!(matches!(
            NaturalCubicSpline::new(&[0.0, f64::NAN, 2.0], &p),
            Err(SplineError::NonFinite { index: 1 })
        ));
    }

    #[test]
    fn dual_derivative_wrt_data_matches_finite_differences() {
        // Differentiate P(0.37) and P'(0.37) with respect to a knot and a point coordinate.
        // Central differences (h = 1e-6) of this smooth map have error ~h²·|P'''| + ε/h ~ 1e-10;
        // 1e-7 absolute leaves margin for the larger third derivatives near the close knots.
        let knots = [0.0, 0.2, 0.45, 0.7, 1.0];
        let pts = [[0.0], [0.4], [0.1], [0.9], [0.5]];
        let build = |dk: f64, dp: f64| {
            let mut k = knots;
            let mut p = pts;
            k[2] += dk;
            p[3][0] += dp;
            let s = NaturalCubicSpline::new(&k, &p).expect("valid");
            (s.eval(0.37)[0], s.derivative(0.37)[0])
        };
        let kd: Vec<Dual<2>> = knots
            .iter()
            .enumerate()
            .map(|(i, &k)| Dual::variable(k, (i == 2).then_some(0)))
            .collect();
        let pd: Vec<[Dual<2>; 1]> = pts
            .iter()
            .enumerate()
            .map(|(i, p)| [Dual::variable(p[0], (i == 3).then_some(1))])
            .collect();
        let s = NaturalCubicSpline::new(&kd, &pd).expect("valid");
        let t = Dual::constant(0.37);
        let (v, d) = (s.eval(t)[0], s.derivative(t)[0]);
        let h = 1e-6;
        for slot in 0..2 {
            let (dk, dp) = if slot == 0 { (h, 0.0) } else { (0.0, h) };
            let (vp, dpv) = build(dk, dp);
            let (vm, dmv) = build(-dk, -dp);
            assert!((v.eps[slot] - (vp - vm) / (2.0 * h)).abs() < 1e-7);
            assert!((d.eps[slot] - (dpv - dmv) / (2.0 * h)).abs() < 1e-7);
        }
        assert_eq!(v.re, build(0.0, 0.0).0);
    }
}
