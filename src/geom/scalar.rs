//! A minimal scalar abstraction so geometry pipelines can be written once and evaluated either on
//! plain `f64` or on forward-mode dual numbers (value + gradient), which gives exact Jacobians
//! (docs/design/MATH.md §1.13) without hand-derived derivative code.
//!
//! The dual type [`Dual<N>`] stores its gradient in an inline `[f64; N]` array: it is `Copy`, never
//! allocates, and the fixed trip count of every gradient loop lets the compiler vectorise it.
//! Callers whose number of independent variables `D` varies at run time pick the smallest
//! capacity `N ≥ D` from a few monomorphised sizes, or, when `D > N`, evaluate in
//! `⌈D/N⌉` passes seeding `N` directions at a time (see [`Dual::variable`]).

use std::fmt::Debug;
use std::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Neg, Sub, SubAssign};

/// The arithmetic a differentiable geometry routine may use.
///
/// Comparisons (interval selection, minima, degeneracy checks) are made on [`Scalar::value`]:
/// the branch taken is treated as locally constant when differentiating, which is exactly the
/// convention of docs/design/MATH.md §1.13.
pub trait Scalar:
    Copy
    + Debug
    + Send
    + Sync
    + 'static
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + Neg<Output = Self>
    + Add<f64, Output = Self>
    + Sub<f64, Output = Self>
    + Mul<f64, Output = Self>
    + Div<f64, Output = Self>
    + AddAssign
    + SubAssign
    + MulAssign
    + DivAssign
{
    /// A constant (zero gradient).
    fn from_f64(v: f64) -> Self;
    /// The real part.
    fn value(self) -> f64;
    /// Square root. The derivative is infinite at 0; callers must reject that case beforehand.
    fn sqrt(self) -> Self;
    /// `1 / self`.
    fn recip(self) -> Self {
        Self::from_f64(1.0) / self
    }
    /// Absolute value; the derivative at exactly 0 is taken from the `+` branch.
    fn abs(self) -> Self {
        if self.value() < 0.0 {
            -self
        } else {
            self
        }
    }
    /// The smaller of two values, chosen by value (ties pick `self`).
    fn min_by_value(self, other: Self) -> Self {
        if other.value() < self.value() {
            other
        } else {
            self
        }
    }
    /// Zero.
    fn zero() -> Self {
        Self::from_f64(0.0)
    }
}

impl Scalar for f64 {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        v
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        f64::sqrt(self)
    }
    #[inline(always)]
    fn recip(self) -> Self {
        1.0 / self
    }
}

/// Forward-mode dual number `re + Σ_i eps[i]·ε_i` with `N` independent infinitesimal directions.
///
/// Invariant: the gradient is the derivative of `re` with respect to the (up to `N`) seeded
/// variables; unseeded slots are zero.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Dual<const N: usize> {
    /// Value.
    pub re: f64,
    /// Gradient with respect to the seeded directions.
    pub eps: [f64; N],
}

impl<const N: usize> Dual<N> {
    /// A constant: zero gradient.
    #[inline(always)]
    pub fn constant(re: f64) -> Self {
        Dual { re, eps: [0.0; N] }
    }

    /// An independent variable with unit derivative in direction `slot` (`slot < N`).
    /// Passing `None` gives a constant, which is how a chunked evaluation leaves the variables
    /// of other chunks unseeded.
    #[inline]
    pub fn variable(re: f64, slot: Option<usize>) -> Self {
        let mut d = Self::constant(re);
        if let Some(s) = slot {
            d.eps[s] = 1.0;
        }
        d
    }

    /// `self·a + other·b` applied to both value and gradient (the chain rule of a function
    /// whose partial derivatives are `a` and `b`).
    #[inline(always)]
    fn chain2(re: f64, x: &Self, a: f64, y: &Self, b: f64) -> Self {
        let mut eps = [0.0; N];
        for ((e, xe), ye) in eps.iter_mut().zip(&x.eps).zip(&y.eps) {
            *e = a * xe + b * ye;
        }
        Dual { re, eps }
    }

    /// The value with the gradient scaled by `a` (chain rule of a unary function).
    #[inline(always)]
    fn chain1(re: f64, x: &Self, a: f64) -> Self {
        let mut eps = x.eps;
        for e in eps.iter_mut() {
            *e *= a;
        }
        Dual { re, eps }
    }
}

impl<const N: usize> Add for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, rhs: Self) -> Self {
        self.re += rhs.re;
        for (e, r) in self.eps.iter_mut().zip(&rhs.eps) {
            *e += r;
        }
        self
    }
}

impl<const N: usize> Sub for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, rhs: Self) -> Self {
        self.re -= rhs.re;
        for (e, r) in self.eps.iter_mut().zip(&rhs.eps) {
            *e -= r;
        }
        self
    }
}

impl<const N: usize> Mul for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, rhs: Self) -> Self {
        Self::chain2(self.re * rhs.re, &self, rhs.re, &rhs, self.re)
    }
}

impl<const N: usize> Div for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, rhs: Self) -> Self {
        // d(x/y) = dx/y − x·dy/y²; computing the quotient once keeps the value bit-identical to
        // the f64 evaluation (x/y), which the reference comparisons rely on.
        let inv = 1.0 / rhs.re;
        let q = self.re / rhs.re;
        Self::chain2(q, &self, inv, &rhs, -q * inv)
    }
}

impl<const N: usize> Neg for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn neg(mut self) -> Self {
        self.re = -self.re;
        for e in self.eps.iter_mut() {
            *e = -*e;
        }
        self
    }
}

impl<const N: usize> Add<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn add(mut self, rhs: f64) -> Self {
        self.re += rhs;
        self
    }
}

impl<const N: usize> Sub<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn sub(mut self, rhs: f64) -> Self {
        self.re -= rhs;
        self
    }
}

impl<const N: usize> Mul<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn mul(self, rhs: f64) -> Self {
        Self::chain1(self.re * rhs, &self, rhs)
    }
}

impl<const N: usize> Div<f64> for Dual<N> {
    type Output = Self;
    #[inline(always)]
    fn div(self, rhs: f64) -> Self {
        // Divide (rather than multiply by the reciprocal) so the value matches f64 exactly.
        let mut out = self;
        out.re = self.re / rhs;
        for e in out.eps.iter_mut() {
            *e /= rhs;
        }
        out
    }
}

macro_rules! assign_op {
    ($tr:ident, $f:ident, $op:tt) => {
        impl<const N: usize> $tr for Dual<N> {
            #[inline(always)]
            fn $f(&mut self, rhs: Self) {
                *self = *self $op rhs;
            }
        }
    };
}
assign_op!(AddAssign, add_assign, +);
assign_op!(SubAssign, sub_assign, -);
assign_op!(MulAssign, mul_assign, *);
assign_op!(DivAssign, div_assign, /);

impl<const N: usize> Scalar for Dual<N> {
    #[inline(always)]
    fn from_f64(v: f64) -> Self {
        Self::constant(v)
    }
    #[inline(always)]
    fn value(self) -> f64 {
        self.re
    }
    #[inline(always)]
    fn sqrt(self) -> Self {
        let r = self.re.sqrt();
        Self::chain1(r, &self, 0.5 / r)
    }
    #[inline(always)]
    fn recip(self) -> Self {
        let r = 1.0 / self.re;
        Self::chain1(r, &self, -r * r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A rational/irrational test function exercising every operation of the trait.
    fn f<T: Scalar>(x: T, y: T) -> T {
        let a = (x * y + 3.0) / (y - 0.5);
        let b = (x * x + y * y).sqrt() * 2.0 - x / 4.0;
        let mut c = a * b;
        c += x;
        c -= y.recip();
        c *= T::from_f64(1.5);
        c /= (-x).abs() + 1.0;
        c
    }

    #[test]
    fn dual_gradient_matches_analytic_partials() {
        // Analytic partials of g(x, y) = x·y/(x + y) at (x, y) = (2, 3):
        // ∂g/∂x = y²/(x+y)² = 9/25, ∂g/∂y = x²/(x+y)² = 4/25. Exact rationals, so the only
        // error is round-off of a handful of operations: 1e-15 is ~10 ulps.
        let x = Dual::<2>::variable(2.0, Some(0));
        let y = Dual::<2>::variable(3.0, Some(1));
        let g = x * y / (x + y);
        assert!((g.re - 1.2).abs() < 1e-15);
        assert!((g.eps[0] - 9.0 / 25.0).abs() < 1e-15);
        assert!((g.eps[1] - 4.0 / 25.0).abs() < 1e-15);
    }

    #[test]
    fn dual_matches_central_differences_and_f64_value() {
        let (x0, y0) = (0.7, 1.9);
        let x = Dual::<4>::variable(x0, Some(0));
        let y = Dual::<4>::variable(y0, Some(3));
        let d = f(x, y);
        // The dual value is computed with the same operations as f64: bit-identical.
        assert_eq!(d.re, f(x0, y0));
        // Central differences with h = 1e-5 have truncation error O(h²·f''') ~ 1e-10 and
        // round-off ~ 1e-16/h ~ 1e-11 for this O(1) smooth function, so 1e-8 is a safe bound.
        let h = 1e-5;
        let fx = (f(x0 + h, y0) - f(x0 - h, y0)) / (2.0 * h);
        let fy = (f(x0, y0 + h) - f(x0, y0 - h)) / (2.0 * h);
        assert!((d.eps[0] - fx).abs() < 1e-8, "{} vs {}", d.eps[0], fx);
        assert!((d.eps[3] - fy).abs() < 1e-8, "{} vs {}", d.eps[3], fy);
        assert_eq!(d.eps[1], 0.0);
        assert_eq!(d.eps[2], 0.0);
    }

    #[test]
    fn sqrt_and_recip_derivatives() {
        // d√x/dx = 1/(2√x) = 1/6 at x = 9; d(1/x)/dx = −1/x² = −1/81. Exact up to 1 ulp.
        let x = Dual::<1>::variable(9.0, Some(0));
        assert_eq!(x.sqrt().re, 3.0);
        assert!((x.sqrt().eps[0] - 1.0 / 6.0).abs() < 1e-16);
        assert!((x.recip().eps[0] + 1.0 / 81.0).abs() < 1e-17);
        let m = x.min_by_value(Dual::constant(10.0));
        assert_eq!(m.eps[0], 1.0);
    }
}
