//! Tensor-product B-spline and NURBS surfaces (docs/design/MATH.md §9.2): point and first
//! derivatives by Cox–de Boor recursion, clamped uniform knot vectors, tessellation into a triangle
//! mesh (§9.8 step 1), and the preprocessing of the saddle control net.
//!
//! Parameter policy: evaluation accepts parameters inside the knot domain `[t_p, t_n]` (for the
//! clamped uniform knots of the reference this is `[0, 1]`). Values outside by at most a tiny
//! relative slack ([`DOMAIN_SLACK`] of the domain width, round-off of an optimiser that honours
//! `[0, 1]` bounds) are clamped; anything further out, or non-finite, is rejected with
//! [`BSplineError::ParameterOutOfRange`]. Callers that want clamping of arbitrary values use
//! [`BSplineSurface::clamp_params`] first.

use nalgebra::Vector3;
use thiserror::Error;

use super::mesh::{MeshError, TriMesh};

/// Largest supported degree. The basis is evaluated into fixed-size stack arrays so that the hot
/// evaluation path never allocates; degree 3 is what the reference uses.
pub const MAX_DEGREE: usize = 7;

/// Relative tolerance (of the domain width) within which out-of-domain parameters are clamped.
pub const DOMAIN_SLACK: f64 = 1e-12;

/// Samples per direction of the reference tessellation (§9.8: 20 × 20 → 400 vertices, 722 faces).
pub const DEFAULT_TESSELLATION_SAMPLES: usize = 20;

/// Scale factor of the saddle preprocessing (§9.2).
pub const SADDLE_SCALE: f64 = 2.5;

/// Errors from building or evaluating a B-spline surface.
#[derive(Debug, Error, PartialEq)]
pub enum BSplineError {
    #[error("degree {degree} is not supported (1..={MAX_DEGREE})")]
    Degree { degree: usize },
    #[error("{n} control points in a direction of degree {degree}; need at least degree + 1")]
    TooFewControlPoints { n: usize, degree: usize },
    #[error("control net has {given} points, expected {n_u} x {n_v} = {}", n_u * n_v)]
    NetSize {
        given: usize,
        n_u: usize,
        n_v: usize,
    },
    #[error("control point {index} is not finite")]
    NonFiniteControlPoint { index: usize },
    #[error(
        "knot vector in direction {dir} has {given} knots, expected n + degree + 1 = {expected}"
    )]
    KnotCount {
        dir: char,
        given: usize,
        expected: usize,
    },
    #[error("knot {index} in direction {dir} is not finite")]
    NonFiniteKnot { dir: char, index: usize },
    #[error("knot vector in direction {dir} decreases at index {index}")]
    KnotsDecreasing { dir: char, index: usize },
    #[error("knot vector in direction {dir} has an empty domain [t_p, t_n]")]
    EmptyDomain { dir: char },
    #[error("{given} weights for {expected} control points")]
    WeightCount { given: usize, expected: usize },
    #[error("weight {index} is {value}; weights must be positive and finite")]
    NonPositiveWeight { index: usize, value: f64 },
    #[error("parameter {dir} = {value} lies outside the domain [{lo}, {hi}]")]
    ParameterOutOfRange {
        dir: char,
        value: f64,
        lo: f64,
        hi: f64,
    },
    #[error("tessellation needs at least 2 samples per direction, got {n_u} x {n_v}")]
    TooFewSamples { n_u: usize, n_v: usize },
    #[error("tessellation produced an invalid mesh: {0}")]
    Mesh(#[from] MeshError),
}

/// Clamped uniform knot vector for `n` control points of degree `p`: `p + 1` zeros, the interior
/// knots `k/(n − p)` for `k = 1..n−p−1`, `p + 1` ones (§9.2; for p = 3, n = 21: `k/18`).
pub fn clamped_uniform_knots(n: usize, degree: usize) -> Result<Vec<f64>, BSplineError> {
    check_degree(degree)?;
    if n < degree + 1 {
        return Err(BSplineError::TooFewControlPoints { n, degree });
    }
    let spans = n - degree;
    let mut knots = Vec::with_capacity(n + degree + 1);
    knots.extend(std::iter::repeat_n(0.0, degree + 1));
    knots.extend((1..spans).map(|k| k as f64 / spans as f64));
    knots.extend(std::iter::repeat_n(1.0, degree + 1));
    Ok(knots)
}

fn check_degree(degree: usize) -> Result<(), BSplineError> {
    if degree == 0 || degree > MAX_DEGREE {
        return Err(BSplineError::Degree { degree });
    }
    Ok(())
}

/// One parametric direction: degree, knots, number of control points.
#[derive(Clone, Debug, PartialEq)]
struct Direction {
    degree: usize,
    n: usize,
    knots: Vec<f64>,
}

/// Non-zero basis functions and their first derivatives at one parameter.
struct Basis {
    /// Index of the first non-zero basis function (`span − degree`).
    first: usize,
    value: [f64; MAX_DEGREE + 1],
    deriv: [f64; MAX_DEGREE + 1],
}

impl Direction {
    fn new(degree: usize, n: usize, knots: Vec<f64>, dir: char) -> Result<Self, BSplineError> {
        check_degree(degree)?;
        if n < degree + 1 {
            return Err(BSplineError::TooFewControlPoints { n, degree });
        }
        if knots.len() != n + degree + 1 {
            return Err(BSplineError::KnotCount {
                dir,
                given: knots.len(),
                expected: n + degree + 1,
            });
        }
        if let Some(index) = knots.iter().position(|k| !k.is_finite()) {
            return Err(BSplineError::NonFiniteKnot { dir, index });
        }
        if let Some(index) = knots.windows(2).position(|w| w[1] < w[0]) {
            return Err(BSplineError::KnotsDecreasing {
                dir,
                index: index + 1,
            });
        }
        if knots[degree] >= knots[n] {
            return Err(BSplineError::EmptyDomain { dir });
        }
        Ok(Direction { degree, n, knots })
    }

    fn domain(&self) -> (f64, f64) {
        (self.knots[self.degree], self.knots[self.n])
    }

    /// Validates/clamps a parameter per the module's policy.
    fn check_param(&self, t: f64, dir: char) -> Result<f64, BSplineError> {
        let (lo, hi) = self.domain();
        let slack = DOMAIN_SLACK * (hi - lo);
        if !(t >= lo - slack && t <= hi + slack) {
            return Err(BSplineError::ParameterOutOfRange {
                dir,
                value: t,
                lo,
                hi,
            });
        }
        Ok(t.clamp(lo, hi))
    }

    /// Knot span `i` with `t_i ≤ t < t_{i+1}`, `p ≤ i ≤ n − 1`; at the domain end the last
    /// non-empty span (so the surface is evaluated as a left limit there, as usual).
    fn span(&self, t: f64) -> usize {
        let (p, n, k) = (self.degree, self.n, &self.knots);
        if t >= k[n] {
            let mut i = n - 1;
            // Skip empty spans at the end; terminates because t_p < t_n.
            while i > p && k[i] >= k[i + 1] {
                i -= 1;
            }
            return i;
        }
        let (mut lo, mut hi) = (p, n);
        while hi - lo > 1 {
            let mid = (lo + hi) / 2;
            if t < k[mid] {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        lo
    }

    /// Cox–de Boor (triangular scheme): values of the `p + 1` non-zero basis functions of degree
    /// `p` and their first derivatives, the latter from the degree `p − 1` values via
    /// `N'_{s,p} = p (N_{s,p−1}/(t_{s+p} − t_s) − N_{s+1,p−1}/(t_{s+p+1} − t_{s+1}))`.
    fn basis(&self, t: f64) -> Basis {
        let p = self.degree;
        let i = self.span(t);
        let k = &self.knots;
        let mut n = [0.0; MAX_DEGREE + 1];
        let mut left = [0.0; MAX_DEGREE + 1];
        let mut right = [0.0; MAX_DEGREE + 1];
        let mut lower = [0.0; MAX_DEGREE + 1];
        n[0] = 1.0;
        for j in 1..=p {
            if j == p {
                lower[..p].copy_from_slice(&n[..p]);
            }
            left[j] = t - k[i + 1 - j];
            right[j] = k[i + j] - t;
            let mut saved = 0.0;
            for r in 0..j {
                let denom = right[r + 1] + left[j - r];
                // denom = t_{i+r+1} − t_{i+1−j+r} > 0 inside a non-empty span.
                let temp = n[r] / denom;
                n[r] = saved + right[r + 1] * temp;
                saved = left[j - r] * temp;
            }
            n[j] = saved;
        }
        let mut d = [0.0; MAX_DEGREE + 1];
        let pf = p as f64;
        for (r, dr) in d.iter_mut().enumerate().take(p + 1) {
            let s = i - p + r;
            let mut v = 0.0;
            if r >= 1 {
                let den = k[s + p] - k[s];
                if den > 0.0 {
                    v += lower[r - 1] / den;
                }
            }
            if r < p {
                let den = k[s + p + 1] - k[s + 1];
                if den > 0.0 {
                    v -= lower[r] / den;
                }
            }
            *dr = pf * v;
        }
        Basis {
            first: i - p,
            value: n,
            deriv: d,
        }
    }
}

/// Point and first partial derivatives of a surface at `(u, v)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SurfacePoint {
    /// S(u, v).
    pub point: Vector3<f64>,
    /// ∂S/∂u.
    pub du: Vector3<f64>,
    /// ∂S/∂v.
    pub dv: Vector3<f64>,
}

impl SurfacePoint {
    /// Unit normal `S_u × S_v / |S_u × S_v|`, or `None` where the surface is singular.
    pub fn normal(&self) -> Option<Vector3<f64>> {
        let n = self.du.cross(&self.dv);
        let len = n.norm();
        (len > 0.0 && len.is_finite()).then(|| n / len)
    }
}

/// Tensor-product B-spline (or NURBS, with weights) surface. Control net `n_u × n_v`, u-major
/// (control point `(iu, iv)` at index `iu·n_v + iv`).
#[derive(Clone, Debug, PartialEq)]
pub struct BSplineSurface {
    u: Direction,
    v: Direction,
    control: Vec<Vector3<f64>>,
    /// NURBS weights (same layout as `control`); `None` for a polynomial B-spline.
    weights: Option<Vec<f64>>,
}

impl BSplineSurface {
    /// General constructor: degrees, net size, knot vectors (length `n + p + 1`, non-decreasing,
    /// non-empty domain `[t_p, t_n]`), u-major control points and optional positive weights.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        degree_u: usize,
        degree_v: usize,
        n_u: usize,
        n_v: usize,
        knots_u: Vec<f64>,
        knots_v: Vec<f64>,
        control: Vec<Vector3<f64>>,
        weights: Option<Vec<f64>>,
    ) -> Result<Self, BSplineError> {
        let u = Direction::new(degree_u, n_u, knots_u, 'u')?;
        let v = Direction::new(degree_v, n_v, knots_v, 'v')?;
        if control.len() != n_u * n_v {
            return Err(BSplineError::NetSize {
                given: control.len(),
                n_u,
                n_v,
            });
        }
        if let Some(index) = control
            .iter()
            .position(|p| !p.iter().all(|c| c.is_finite()))
        {
            return Err(BSplineError::NonFiniteControlPoint { index });
        }
        if let Some(w) = &weights {
            if w.len() != control.len() {
                return Err(BSplineError::WeightCount {
                    given: w.len(),
                    expected: control.len(),
                });
            }
            // `!(x > 0)` also catches NaN.
            if let Some(index) = w.iter().position(|&x| !(x > 0.0 && x.is_finite())) {
                return Err(BSplineError::NonPositiveWeight {
                    index,
                    value: w[index],
                });
            }
        }
        Ok(BSplineSurface {
            u,
            v,
            control,
            weights,
        })
    }

    /// Polynomial B-spline with clamped uniform knots in both directions (the reference
    /// convention of §9.2 with `degree = 3`).
    pub fn clamped_uniform(
        degree_u: usize,
        degree_v: usize,
        n_u: usize,
        n_v: usize,
        control: Vec<Vector3<f64>>,
    ) -> Result<Self, BSplineError> {
        let ku = clamped_uniform_knots(n_u, degree_u)?;
        let kv = clamped_uniform_knots(n_v, degree_v)?;
        Self::new(degree_u, degree_v, n_u, n_v, ku, kv, control, None)
    }

    /// Bicubic surface with clamped uniform knots (the reference surfaces).
    pub fn bicubic(
        n_u: usize,
        n_v: usize,
        control: Vec<Vector3<f64>>,
    ) -> Result<Self, BSplineError> {
        Self::clamped_uniform(3, 3, n_u, n_v, control)
    }

    /// Degrees `(p, q)` in u and v.
    pub fn degrees(&self) -> (usize, usize) {
        (self.u.degree, self.v.degree)
    }

    /// Control-net size `(n_u, n_v)`.
    pub fn net_size(&self) -> (usize, usize) {
        (self.u.n, self.v.n)
    }

    /// Knot vector in u (`n_u + p + 1` knots).
    pub fn knots_u(&self) -> &[f64] {
        &self.u.knots
    }

    /// Knot vector in v (`n_v + q + 1` knots).
    pub fn knots_v(&self) -> &[f64] {
        &self.v.knots
    }

    /// Control points, u-major.
    pub fn control_points(&self) -> &[Vector3<f64>] {
        &self.control
    }

    /// NURBS weights (u-major), `None` for a polynomial surface.
    pub fn weights(&self) -> Option<&[f64]> {
        self.weights.as_deref()
    }

    /// Parameter domains `((u_lo, u_hi), (v_lo, v_hi))`; `[0, 1]²` for clamped uniform knots.
    pub fn domain(&self) -> ((f64, f64), (f64, f64)) {
        (self.u.domain(), self.v.domain())
    }

    /// Clamps arbitrary parameters into the domain (NaN maps to the lower end so that the result
    /// is always evaluable).
    pub fn clamp_params(&self, u: f64, v: f64) -> (f64, f64) {
        let c = |t: f64, (lo, hi): (f64, f64)| if t.is_nan() { lo } else { t.clamp(lo, hi) };
        (c(u, self.u.domain()), c(v, self.v.domain()))
    }

    /// Surface point `S(u, v)`.
    pub fn point(&self, u: f64, v: f64) -> Result<Vector3<f64>, BSplineError> {
        Ok(self.evaluate(u, v)?.point)
    }

    /// `S`, `S_u`, `S_v` at `(u, v)`. For NURBS, with `A = Σ N N w P` and `W = Σ N N w`,
    /// `S = A/W` and `S_u = (A_u − W_u S)/W` (quotient rule).
    pub fn evaluate(&self, u: f64, v: f64) -> Result<SurfacePoint, BSplineError> {
        let u = self.u.check_param(u, 'u')?;
        let v = self.v.check_param(v, 'v')?;
        let bu = self.u.basis(u);
        let bv = self.v.basis(v);
        let nv = self.v.n;
        let mut a = Vector3::zeros();
        let mut au = Vector3::zeros();
        let mut av = Vector3::zeros();
        let (mut w, mut wu, mut wv) = (0.0, 0.0, 0.0);
        for r in 0..=self.u.degree {
            let iu = bu.first + r;
            for s in 0..=self.v.degree {
                let idx = iu * nv + bv.first + s;
                let weight = self.weights.as_ref().map_or(1.0, |ws| ws[idx]);
                let p = &self.control[idx];
                let n = bu.value[r] * bv.value[s] * weight;
                let nu = bu.deriv[r] * bv.value[s] * weight;
                let nvv = bu.value[r] * bv.deriv[s] * weight;
                a += p * n;
                au += p * nu;
                av += p * nvv;
                w += n;
                wu += nu;
                wv += nvv;
            }
        }
        if self.weights.is_none() {
            // Partition of unity: W ≡ 1, W_u = W_v = 0 up to round-off; skip the division so
            // polynomial surfaces are evaluated exactly as the plain tensor-product sum.
            return Ok(SurfacePoint {
                point: a,
                du: au,
                dv: av,
            });
        }
        let point = a / w;
        Ok(SurfacePoint {
            point,
            du: (au - point * wu) / w,
            dv: (av - point * wv) / w,
        })
    }

    /// Tessellates the surface on an `n_u × n_v` grid of samples uniformly spaced over the
    /// domain (`u_i = i/(n_u − 1)` for `[0, 1]`), vertex `(i, k)` at index `i·n_v + k`, and every
    /// cell `(i, k)` split into `(a, b, c)`, `(a, c, d)` with `a = (i, k)`, `b = (i+1, k)`,
    /// `c = (i+1, k+1)`, `d = (i, k+1)` (§9.8 step 1; 20 × 20 gives 400 vertices, 722 faces).
    pub fn tessellate(&self, n_u: usize, n_v: usize) -> Result<TriMesh, BSplineError> {
        if n_u < 2 || n_v < 2 {
            return Err(BSplineError::TooFewSamples { n_u, n_v });
        }
        let ((u0, u1), (v0, v1)) = self.domain();
        let mut vertices = Vec::with_capacity(n_u * n_v);
        for i in 0..n_u {
            // Last sample set exactly to the domain end so no slack check can trip.
            let u = if i + 1 == n_u {
                u1
            } else {
                u0 + (u1 - u0) * (i as f64 / (n_u - 1) as f64)
            };
            for k in 0..n_v {
                let v = if k + 1 == n_v {
                    v1
                } else {
                    v0 + (v1 - v0) * (k as f64 / (n_v - 1) as f64)
                };
                vertices.push(self.point(u, v)?);
            }
        }
        let mut faces = Vec::with_capacity(2 * (n_u - 1) * (n_v - 1));
        for i in 0..n_u - 1 {
            for k in 0..n_v - 1 {
                let a = i * n_v + k;
                let b = (i + 1) * n_v + k;
                let c = (i + 1) * n_v + k + 1;
                let d = i * n_v + k + 1;
                faces.push([a, b, c]);
                faces.push([a, c, d]);
            }
        }
        Ok(TriMesh::new(vertices, faces)?)
    }

    /// The reference tessellation (20 × 20 samples).
    pub fn tessellate_default(&self) -> Result<TriMesh, BSplineError> {
        self.tessellate(DEFAULT_TESSELLATION_SAMPLES, DEFAULT_TESSELLATION_SAMPLES)
    }
}

/// Recentres a control net in xy (subtract the mean x and mean y), shifts z so that the minimum z
/// is 0, then scales all coordinates by `scale`. An empty net is returned unchanged.
pub fn recentre_and_scale(points: &[Vector3<f64>], scale: f64) -> Vec<Vector3<f64>> {
    if points.is_empty() {
        return Vec::new();
    }
    let n = points.len() as f64;
    let mx = points.iter().map(|p| p.x).sum::<f64>() / n;
    let my = points.iter().map(|p| p.y).sum::<f64>() / n;
    let mz = points.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
    points
        .iter()
        .map(|p| Vector3::new(p.x - mx, p.y - my, p.z - mz) * scale)
        .collect()
}

/// The saddle preprocessing of §9.2: [`recentre_and_scale`] with factor 2.5.
pub fn preprocess_saddle(points: &[Vector3<f64>]) -> Vec<Vector3<f64>> {
    recentre_and_scale(points, SADDLE_SCALE)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Deterministic pseudo-random numbers in [0, 1) (SplitMix64), so tests need no crate.
    pub(crate) struct Rng(u64);
    impl Rng {
        pub(crate) fn new(seed: u64) -> Self {
            Rng(seed)
        }
        pub(crate) fn next_f64(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^= z >> 31;
            (z >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    fn wavy_net(n_u: usize, n_v: usize) -> Vec<Vector3<f64>> {
        let mut out = Vec::new();
        for i in 0..n_u {
            for k in 0..n_v {
                let (x, y) = (i as f64, k as f64);
                out.push(Vector3::new(
                    x + 0.3 * (y * 0.7).sin(),
                    y + 0.2 * (x * 1.3).cos(),
                    (0.5 * x).sin() * (0.4 * y).cos() * 2.0,
                ));
            }
        }
        out
    }

    /// Checks S_u, S_v against central differences at random interior points.
    fn check_fd(s: &BSplineSurface, seed: u64) {
        let mut rng = Rng::new(seed);
        let h = 1e-6;
        for _ in 0..50 {
            let u = 0.01 + 0.98 * rng.next_f64();
            let v = 0.01 + 0.98 * rng.next_f64();
            let e = s.evaluate(u, v).unwrap();
            let fu = (s.point(u + h, v).unwrap() - s.point(u - h, v).unwrap()) / (2.0 * h);
            let fv = (s.point(u, v + h).unwrap() - s.point(u, v - h).unwrap()) / (2.0 * h);
            // Central differences: truncation h²/6·|S'''| ≲ 1e-12·1e3 (third derivatives of
            // these nets with knot spacing ≥ 1/4) plus round-off ε|S|/h ≈ 1e-16·10/1e-6, both
            // ~1e-9; 1e-6 relative leaves margin and is far below any formula error (O(1)).
            let scale = 1.0 + e.du.norm().max(e.dv.norm());
            assert!((fu - e.du).norm() < 1e-6 * scale, "S_u {fu} vs {}", e.du);
            assert!((fv - e.dv).norm() < 1e-6 * scale, "S_v {fv} vs {}", e.dv);
        }
    }

    #[test]
    fn derivatives_match_finite_differences_bicubic() {
        let s = BSplineSurface::bicubic(7, 6, wavy_net(7, 6)).unwrap();
        check_fd(&s, 1);
    }

    #[test]
    fn derivatives_match_finite_differences_nonuniform_nurbs() {
        // Non-uniform knots with an interior double knot in u, degrees (2, 3), random weights.
        let (nu, nv) = (6, 5);
        let ku = vec![0.0, 0.0, 0.0, 0.2, 0.55, 0.55, 1.0, 1.0, 1.0];
        let kv = clamped_uniform_knots(nv, 3).unwrap();
        let mut rng = Rng::new(7);
        let w: Vec<f64> = (0..nu * nv).map(|_| 0.5 + rng.next_f64()).collect();
        let s = BSplineSurface::new(2, 3, nu, nv, ku, kv, wavy_net(nu, nv), Some(w)).unwrap();
        check_fd(&s, 2);
    }

    #[test]
    fn clamped_knots_follow_reference_convention() {
        let k = clamped_uniform_knots(21, 3).unwrap();
        assert_eq!(k.len(), 25);
        assert_eq!(&k[..4], &[0.0; 4]);
        assert_eq!(&k[21..], &[1.0; 4]);
        for j in 1..=17 {
            // Same expression as §9.2, so exact equality is expected.
            assert_eq!(k[3 + j], j as f64 / 18.0);
        }
        // n = p + 1: Bézier knots, no interior knots.
        assert_eq!(
            clamped_uniform_knots(4, 3).unwrap(),
            vec![0., 0., 0., 0., 1., 1., 1., 1.]
        );
        assert_eq!(
            clamped_uniform_knots(3, 3),
            Err(BSplineError::TooFewControlPoints { n: 3, degree: 3 })
        );
    }

    #[test]
    fn knot_vector_validation() {
        let net = wavy_net(4, 4);
        let good = vec![0., 0., 0., 0., 1., 1., 1., 1.];
        let mk =
            |ku: Vec<f64>| BSplineSurface::new(3, 3, 4, 4, ku, good.clone(), net.clone(), None);
        assert!(matches!(
            mk(vec![0.0; 7]),
            Err(BSplineError::KnotCount {
                dir: 'u',
                given: 7,
                expected: 8
            })
        ));
        assert!(matches!(
            mk(vec![0., 0., 0., 0.5, 0.4, 1., 1., 1.]),
            Err(BSplineError::KnotsDecreasing { dir: 'u', index: 4 })
        ));
        assert!(matches!(
            mk(vec![0., 0., 0., f64::NAN, 1., 1., 1., 1.]),
            Err(BSplineError::NonFiniteKnot { dir: 'u', index: 3 })
        ));
        assert!(matches!(
            mk(vec![0.0; 8]),
            Err(BSplineError::EmptyDomain { dir: 'u' })
        ));
        assert!(matches!(
            BSplineSurface::bicubic(4, 4, wavy_net(4, 3)),
            Err(BSplineError::NetSize { given: 12, .. })
        ));
        let w = vec![1.0; 16];
        let mut bad = w.clone();
        bad[5] = 0.0;
        assert!(matches!(
            BSplineSurface::new(
                3,
                3,
                4,
                4,
                good.clone(),
                good.clone(),
                net.clone(),
                Some(bad)
            ),
            Err(BSplineError::NonPositiveWeight { index: 5, .. })
        ));
        assert!(
            BSplineSurface::new(3, 3, 4, 4, good.clone(), good.clone(), net.clone(), Some(w))
                .is_ok()
        );
        assert!(matches!(
            BSplineSurface::clamped_uniform(0, 3, 4, 4, net.clone()),
            Err(BSplineError::Degree { degree: 0 })
        ));
    }

    #[test]
    fn parameter_policy_and_domain_ends() {
        let s = BSplineSurface::bicubic(6, 6, wavy_net(6, 6)).unwrap();
        let net = s.control_points();
        // Clamped B-splines interpolate the corner control points exactly (the only non-zero
        // basis function at a clamped end is 1, computed without round-off).
        assert_eq!(s.point(0.0, 0.0).unwrap(), net[0]);
        assert_eq!(s.point(1.0, 1.0).unwrap(), net[35]);
        assert_eq!(s.point(1.0, 0.0).unwrap(), net[30]);
        // Tiny overshoot is clamped, larger is rejected, NaN is rejected.
        assert_eq!(s.point(1.0 + 1e-14, 0.0).unwrap(), net[30]);
        assert!(matches!(
            s.point(1.01, 0.0),
            Err(BSplineError::ParameterOutOfRange { dir: 'u', .. })
        ));
        assert!(matches!(
            s.point(0.5, f64::NAN),
            Err(BSplineError::ParameterOutOfRange { dir: 'v', .. })
        ));
        assert_eq!(s.clamp_params(-3.0, f64::NAN), (0.0, 0.0));
        // End derivative of a clamped curve: S_u(0, v) = p/(t_{p+1} − t_1)·(P_1 − P_0) along the
        // v = 0 boundary: 3/(1/3)·(P_{1,0} − P_{0,0}).
        let e = s.evaluate(0.0, 0.0).unwrap();
        let expect = (net[6] - net[0]) * 9.0;
        assert!((e.du - expect).norm() < 1e-12 * expect.norm());
        let e1 = s.evaluate(1.0, 1.0).unwrap();
        let expect1 = (net[35] - net[34]) * 9.0;
        assert!((e1.dv - expect1).norm() < 1e-12 * expect1.norm());
    }

    #[test]
    fn interior_full_multiplicity_knot_is_evaluable() {
        // A knot of multiplicity p + 1 in the interior splits the curve into two clamped
        // pieces; the point there must equal the shared control point (C⁻¹ joint).
        let ku = vec![0., 0., 0., 0.5, 0.5, 0.5, 1., 1., 1.];
        let kv = vec![0., 0., 1., 1.];
        let net: Vec<_> = (0..6)
            .flat_map(|i| (0..2).map(move |k| Vector3::new(i as f64, k as f64, (i * i) as f64)))
            .collect();
        let s = BSplineSurface::new(2, 1, 6, 2, ku, kv, net.clone(), None).unwrap();
        let p = s.point(0.5, 0.0).unwrap();
        assert!((p - net[3 * 2]).norm() < 1e-15);
        let p1 = s.point(1.0, 1.0).unwrap();
        assert!((p1 - net[11]).norm() < 1e-15);
    }

    #[test]
    fn affine_net_reproduces_plane_exactly() {
        // Control points at the Greville abscissae ξ_i = (t_{i+1}+…+t_{i+p})/p of an affine map
        // reproduce that map exactly (linear precision), so S(u,v) = O + u·a + v·b.
        let (nu, nv) = (8, 6);
        let ku = clamped_uniform_knots(nu, 3).unwrap();
        let kv = vec![0., 0., 0., 0.3, 0.35, 0.8, 1., 1., 1.];
        let greville =
            |k: &[f64], i: usize, p: usize| (1..=p).map(|j| k[i + j]).sum::<f64>() / p as f64;
        let o = Vector3::new(1.0, -2.0, 0.5);
        let a = Vector3::new(3.0, 0.5, 1.0);
        let b = Vector3::new(-0.5, 2.0, 0.7);
        let mut net = Vec::new();
        for i in 0..nu {
            for k in 0..nv {
                net.push(o + a * greville(&ku, i, 3) + b * greville(&kv, k, 2));
            }
        }
        let s = BSplineSurface::new(3, 2, nu, nv, ku, kv, net, None).unwrap();
        let n_exact = a.cross(&b).normalize();
        let mut rng = Rng::new(3);
        for _ in 0..100 {
            let (u, v) = (rng.next_f64(), rng.next_f64());
            let e = s.evaluate(u, v).unwrap();
            // Only round-off of sums of ~16 terms of size ~5: 1e-13 absolute.
            assert!((e.point - (o + a * u + b * v)).norm() < 1e-13);
            assert!((e.du - a).norm() < 1e-12);
            assert!((e.dv - b).norm() < 1e-12);
            assert!((e.normal().unwrap() - n_exact).norm() < 1e-13);
        }
    }

    /// Full circle of radius r in u (degree 2 NURBS, 9 control points, weights 1, √2/2, …;
    /// double interior knots), extruded linearly in v to height h.
    fn nurbs_cylinder(r: f64, h: f64) -> BSplineSurface {
        let c = std::f64::consts::FRAC_1_SQRT_2;
        let ring = [
            (1., 0., 1.),
            (1., 1., c),
            (0., 1., 1.),
            (-1., 1., c),
            (-1., 0., 1.),
            (-1., -1., c),
            (0., -1., 1.),
            (1., -1., c),
            (1., 0., 1.),
        ];
        let ku = vec![0., 0., 0., 0.25, 0.25, 0.5, 0.5, 0.75, 0.75, 1., 1., 1.];
        let kv = vec![0., 0., 1., 1.];
        let mut net = Vec::new();
        let mut w = Vec::new();
        for &(x, y, wi) in &ring {
            for k in 0..2 {
                net.push(Vector3::new(r * x, r * y, h * k as f64));
                w.push(wi);
            }
        }
        BSplineSurface::new(2, 1, 9, 2, ku, kv, net, Some(w)).unwrap()
    }

    #[test]
    fn nurbs_cylinder_has_exact_radius() {
        let r = 2.5;
        let s = nurbs_cylinder(r, 4.0);
        let mut rng = Rng::new(11);
        for _ in 0..200 {
            let (u, v) = (rng.next_f64(), rng.next_f64());
            let e = s.evaluate(u, v).unwrap();
            let rad = e.point.x.hypot(e.point.y);
            // Rational quadratics represent the circle exactly: only round-off remains.
            assert!((rad - r).abs() < 1e-14 * r, "radius {rad}");
            assert!((e.point.z - 4.0 * v).abs() < 1e-14);
            // Tangent S_u is perpendicular to the radius, S_v is the axis, the normal radial.
            let radial = Vector3::new(e.point.x, e.point.y, 0.0) / rad;
            assert!(e.du.dot(&radial).abs() < 1e-12 * e.du.norm());
            assert!((e.dv - Vector3::new(0.0, 0.0, 4.0)).norm() < 1e-13);
            assert!((e.normal().unwrap() - radial).norm() < 1e-12);
        }
        check_fd(&s, 12);
        // The quarter-circle split points sit exactly on the axes.
        let q = s.point(0.25, 0.0).unwrap();
        assert!((q - Vector3::new(0.0, r, 0.0)).norm() < 1e-15);
    }

    #[test]
    fn tessellation_layout() {
        let s = BSplineSurface::bicubic(5, 5, wavy_net(5, 5)).unwrap();
        let m = s.tessellate_default().unwrap();
        assert_eq!(m.vertices().len(), 400);
        assert_eq!(m.faces().len(), 722);
        // Vertex (i, k) = S(i/19, k/19).
        let p = s.point(3.0 / 19.0, 7.0 / 19.0).unwrap();
        assert_eq!(m.vertices()[3 * 20 + 7], p);
        assert_eq!(m.faces()[0], [0, 20, 21]);
        assert_eq!(m.faces()[1], [0, 21, 1]);
        assert!(matches!(
            s.tessellate(1, 5),
            Err(BSplineError::TooFewSamples { .. })
        ));
    }

    #[test]
    fn saddle_preprocessing_moments() {
        let net = wavy_net(5, 4);
        let out = preprocess_saddle(&net);
        let n = out.len() as f64;
        let mx: f64 = out.iter().map(|p| p.x).sum::<f64>() / n;
        let my: f64 = out.iter().map(|p| p.y).sum::<f64>() / n;
        let mz = out.iter().map(|p| p.z).fold(f64::INFINITY, f64::min);
        assert!(mx.abs() < 1e-13 && my.abs() < 1e-13);
        assert_eq!(mz, 0.0);
        // Differences scale by exactly 2.5 (up to round-off of the shift).
        let d0 = (net[7] - net[2]) * 2.5;
        assert!((out[7] - out[2] - d0).norm() < 1e-13);
        assert!(preprocess_saddle(&[]).is_empty());
    }
}
