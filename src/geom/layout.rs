//! Planar layout generators for forward exploration (docs/design/MATH.md §12): regular, rhombus and
//! radial grids of straight beams, Möbius transforms of straight-beam layouts (§12.2), and ring
//! layouts made of rotated copies of a generator curve (§12.3). Every generator returns a validated
//! [`PlanarDesign`] (joint xy, then perpendicular offsets of the interior control points, §1.2–1.3).
//!
//! Deviation from §12.1 for the radial topology (documented here and in the report): with the
//! joints of every ring at the same angles and A curves visiting `(r, a + r)`, B curves
//! `(r, b − r)`, each A segment crosses its neighbouring B segment in every cell without a joint
//! (the result is two interleaved, mutually crossing networks). We keep the index `r·N + k` and
//! the A rule `(r, (a + r) mod N)`, but place joint `(r, k)` at angle `(2k − r)·π/N` and let B
//! curve `b` visit `(r, b)`. Then A curves turn by `+π/N` and B curves by `−π/N` per ring, as in
//! the torus_symmetric reference layout, and the layout is an embedding. Counts are unchanged.

use nalgebra::Complex;
use thiserror::Error;

use super::network::{CurveNetwork, Family, NetworkCurve, NetworkError, PlanarDesign};

type C64 = Complex<f64>;

/// Errors of the layout generators.
#[derive(Debug, Error, PartialEq)]
pub enum LayoutError {
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
    #[error(
        "segment {segment} has non-zero offsets; a Möbius transform needs a straight-beam layout"
    )]
    NotStraight { segment: usize },
    #[error("Möbius map is singular (ad − bc = 0) or not finite")]
    SingularMobius,
    #[error(
        "the pole of the Möbius map (−d/c) lies {}; it must lie at least {required:.4} (10 % of the disk's radius) outside that disk: change c or d",
        if *distance < 0.0 {
            format!("{:.4} inside the layout's bounding disk", -distance)
        } else {
            format!("only {distance:.4} outside the layout's bounding disk")
        }
    )]
    PoleTooClose { distance: f64, required: f64 },
    #[error(
        "no control point on the curve of segment {segment} matches the chord fraction {lambda}"
    )]
    RootNotBracketed { segment: usize, lambda: f64 },
    #[error("generator curve is not finite at t = {t}")]
    NonFiniteGenerator { t: f64 },
    #[error("ring layout: {0}")]
    Ring(String),
    #[error("generated network is invalid: {0}")]
    Network(#[from] NetworkError),
}

fn invalid(name: &'static str, reason: impl Into<String>) -> LayoutError {
    LayoutError::InvalidParameter {
        name,
        reason: reason.into(),
    }
}

fn check_positive(name: &'static str, v: f64) -> Result<(), LayoutError> {
    if !(v > 0.0 && v.is_finite()) {
        return Err(invalid(
            name,
            format!("{v} is not a positive finite number"),
        ));
    }
    Ok(())
}

/// Straight segments (zero offsets) with `k` interior control points each.
fn straight_design(
    num_joints: usize,
    curves: Vec<(Vec<usize>, Family)>,
    k: usize,
    xy: Vec<[f64; 2]>,
) -> Result<PlanarDesign, LayoutError> {
    let curves: Vec<NetworkCurve> = curves
        .into_iter()
        .map(|(joints, family)| NetworkCurve {
            interior_control_points: vec![k; joints.len().saturating_sub(1)],
            joints,
            family,
        })
        .collect();
    let network = CurveNetwork { num_joints, curves };
    let mut q: Vec<f64> = xy.iter().flat_map(|p| [p[0], p[1]]).collect();
    q.resize(2 * num_joints + network.num_offsets(), 0.0);
    Ok(PlanarDesign::new(network, q)?)
}

/// Subtracts the centroid so layouts are centred at the origin (convenient for Möbius maps).
fn centre(xy: &mut [[f64; 2]]) {
    let n = xy.len().max(1) as f64;
    let cx = xy.iter().map(|p| p[0]).sum::<f64>() / n;
    let cy = xy.iter().map(|p| p[1]).sum::<f64>() / n;
    for p in xy.iter_mut() {
        p[0] -= cx;
        p[1] -= cy;
    }
}

/// Regular grid (§12.1): joint `(i, k)` has index `i·n_v + k`; family-A curves are the rows
/// `i = const`, family-B curves the columns `k = const`.
#[derive(Clone, Debug, PartialEq)]
pub struct RegularGrid {
    /// Number of rows (A curves), ≥ 2.
    pub n_u: usize,
    /// Number of columns (B curves), ≥ 2.
    pub n_v: usize,
    /// Distance between consecutive rows, measured along the B direction.
    pub spacing_u: f64,
    /// Distance between consecutive columns, measured along the A direction.
    pub spacing_v: f64,
    /// Angle between the A direction (x axis) and the B direction, in (0, π). π/2 gives a
    /// rectangular grid; C-shells want flat opening angles away from 0 and π (§12).
    pub angle: f64,
    /// Interior control points per segment (1 or 2 typically; 0 allowed).
    pub interior_control_points: usize,
}

impl Default for RegularGrid {
    fn default() -> Self {
        RegularGrid {
            n_u: 7,
            n_v: 7,
            spacing_u: 1.0,
            spacing_v: 1.0,
            angle: std::f64::consts::FRAC_PI_2,
            interior_control_points: 1,
        }
    }
}

/// Builds a regular grid of straight beams, centred at the origin.
pub fn regular_grid(p: &RegularGrid) -> Result<PlanarDesign, LayoutError> {
    if p.n_u < 2 || p.n_v < 2 {
        return Err(invalid(
            "n_u/n_v",
            format!("{} x {}: need at least 2 x 2", p.n_u, p.n_v),
        ));
    }
    check_positive("spacing_u", p.spacing_u)?;
    check_positive("spacing_v", p.spacing_v)?;
    if !(p.angle > 0.0 && p.angle < std::f64::consts::PI) {
        return Err(invalid("angle", format!("{} is not in (0, π)", p.angle)));
    }
    let (eb_x, eb_y) = (p.angle.cos(), p.angle.sin());
    let mut xy = Vec::with_capacity(p.n_u * p.n_v);
    for i in 0..p.n_u {
        for k in 0..p.n_v {
            let (a, b) = (k as f64 * p.spacing_v, i as f64 * p.spacing_u);
            xy.push([a + b * eb_x, b * eb_y]);
        }
    }
    centre(&mut xy);
    let mut curves = Vec::with_capacity(p.n_u + p.n_v);
    for i in 0..p.n_u {
        curves.push(((0..p.n_v).map(|k| i * p.n_v + k).collect(), Family::A));
    }
    for k in 0..p.n_v {
        curves.push(((0..p.n_u).map(|i| i * p.n_v + k).collect(), Family::B));
    }
    straight_design(p.n_u * p.n_v, curves, p.interior_control_points, xy)
}

/// Rhombus topology (§12.1): lattice points `(a, b)`, `0 ≤ a ≤ n_x`, `0 ≤ b ≤ n_y`, `a + b` even,
/// at `(a·spacing_x, b·spacing_y)`; A curves along `(1, 1)` (`a − b = const`), B curves along
/// `(1, −1)` (`a + b = const`), both ordered by increasing `a`. Lattice corners that would be
/// the only joint of a curve are dropped (repeatedly, until every curve has two joints). Joints
/// are numbered row by row (`b`, then `a`).
#[derive(Clone, Debug, PartialEq)]
pub struct RhombusGrid {
    /// Lattice extent in x (`a = 0..=n_x`), ≥ 2.
    pub n_x: usize,
    /// Lattice extent in y (`b = 0..=n_y`), ≥ 2.
    pub n_y: usize,
    /// Half-diagonal lengths of a lattice rhombus; equal values give a square lattice (90°).
    pub spacing_x: f64,
    pub spacing_y: f64,
    /// Interior control points per segment.
    pub interior_control_points: usize,
}

/// The joints of the rhombus topology as lattice points `(a, b)`, in the joint order of
/// [`rhombus_grid`]: `0 ≤ a ≤ n_x`, `0 ≤ b ≤ n_y`, `a + b` even, row by row, without the points
/// that would be alone on their A (`a − b`) or B (`a + b`) line.
pub fn rhombus_lattice(n_x: usize, n_y: usize) -> Vec<[usize; 2]> {
    let mut alive: Vec<(i64, i64)> = Vec::new();
    for b in 0..=n_y as i64 {
        for a in 0..=n_x as i64 {
            if (a + b) % 2 == 0 {
                alive.push((a, b));
            }
        }
    }
    // Drop points that are alone on their line, until none is.
    loop {
        let mut count_d = std::collections::HashMap::new();
        let mut count_s = std::collections::HashMap::new();
        for &(a, b) in &alive {
            *count_d.entry(a - b).or_insert(0usize) += 1;
            *count_s.entry(a + b).or_insert(0usize) += 1;
        }
        let before = alive.len();
        alive.retain(|&(a, b)| count_d[&(a - b)] >= 2 && count_s[&(a + b)] >= 2);
        if alive.len() == before {
            break;
        }
    }
    alive
        .iter()
        .map(|&(a, b)| [a as usize, b as usize])
        .collect()
}

/// Builds a rhombus grid of straight beams, centred at the origin.
pub fn rhombus_grid(p: &RhombusGrid) -> Result<PlanarDesign, LayoutError> {
    if p.n_x < 2 || p.n_y < 2 {
        return Err(invalid(
            "n_x/n_y",
            format!("{} x {}: need at least 2 x 2", p.n_x, p.n_y),
        ));
    }
    check_positive("spacing_x", p.spacing_x)?;
    check_positive("spacing_y", p.spacing_y)?;
    let alive: Vec<(i64, i64)> = rhombus_lattice(p.n_x, p.n_y)
        .into_iter()
        .map(|[a, b]| (a as i64, b as i64))
        .collect();
    if alive.is_empty() {
        return Err(invalid("n_x/n_y", "no joints survive the clipping"));
    }
    let index = |pt: (i64, i64)| alive.iter().position(|&q| q == pt);
    let mut curves = Vec::new();
    let mut ds: Vec<i64> = alive.iter().map(|q| q.0 - q.1).collect();
    ds.sort_unstable();
    ds.dedup();
    for d in ds {
        let mut pts: Vec<(i64, i64)> = alive.iter().copied().filter(|q| q.0 - q.1 == d).collect();
        pts.sort_unstable();
        curves.push((pts.iter().filter_map(|&q| index(q)).collect(), Family::A));
    }
    let mut ss: Vec<i64> = alive.iter().map(|q| q.0 + q.1).collect();
    ss.sort_unstable();
    ss.dedup();
    for s in ss {
        let mut pts: Vec<(i64, i64)> = alive.iter().copied().filter(|q| q.0 + q.1 == s).collect();
        pts.sort_unstable();
        curves.push((pts.iter().filter_map(|&q| index(q)).collect(), Family::B));
    }
    let mut xy: Vec<[f64; 2]> = alive
        .iter()
        .map(|&(a, b)| [a as f64 * p.spacing_x, b as f64 * p.spacing_y])
        .collect();
    centre(&mut xy);
    straight_design(alive.len(), curves, p.interior_control_points, xy)
}

/// Radial (ring) topology (§12.1, with the embedding fix described in the module docs): joint
/// `(r, k)`, ring `r = 0..n_r−1`, `k = 0..N−1`, index `r·N + k`, at radius
/// `ρ_r = ρ_in + r(ρ_out − ρ_in)/(n_r − 1)` and angle `(2k − r)π/N + r·twist`. A curve `a` visits
/// `(r, (a + r) mod N)`, B curve `b` visits `(r, b)`; curves listed A first, then B.
#[derive(Clone, Debug, PartialEq)]
pub struct RadialGrid {
    /// Number of curves per family `N` (≥ 3).
    pub num_spokes: usize,
    /// Number of rings `n_r` (≥ 2).
    pub num_rings: usize,
    /// Radius of ring 0 (> 0).
    pub inner_radius: f64,
    /// Radius of the last ring (> inner_radius).
    pub outer_radius: f64,
    /// Extra rotation per ring (radians); 0 gives mirror-symmetric families.
    pub twist: f64,
    /// Interior control points per segment.
    pub interior_control_points: usize,
}

/// Builds a radial grid of straight beams (centred at the origin by construction).
pub fn radial_grid(p: &RadialGrid) -> Result<PlanarDesign, LayoutError> {
    let (n, nr) = (p.num_spokes, p.num_rings);
    if n < 3 {
        return Err(invalid("num_spokes", format!("{n}: need at least 3")));
    }
    if nr < 2 {
        return Err(invalid("num_rings", format!("{nr}: need at least 2")));
    }
    check_positive("inner_radius", p.inner_radius)?;
    check_positive("outer_radius", p.outer_radius)?;
    if p.outer_radius <= p.inner_radius {
        return Err(invalid("outer_radius", "must exceed inner_radius"));
    }
    if !p.twist.is_finite() {
        return Err(invalid("twist", "not finite"));
    }
    let pi = std::f64::consts::PI;
    let mut xy = Vec::with_capacity(n * nr);
    for r in 0..nr {
        let rho = p.inner_radius + r as f64 * (p.outer_radius - p.inner_radius) / (nr - 1) as f64;
        for k in 0..n {
            let phi = (2.0 * k as f64 - r as f64) * pi / n as f64 + r as f64 * p.twist;
            xy.push([rho * phi.cos(), rho * phi.sin()]);
        }
    }
    let mut curves = Vec::with_capacity(2 * n);
    for a in 0..n {
        curves.push(((0..nr).map(|r| r * n + (a + r) % n).collect(), Family::A));
    }
    for b in 0..n {
        curves.push(((0..nr).map(|r| r * n + b).collect(), Family::B));
    }
    straight_design(n * nr, curves, p.interior_control_points, xy)
}

/// Control polygon of every segment in global segment order: start joint, interior control
/// points (§1.3: chord point plus offset along the left normal), end joint.
pub fn control_polygons(design: &PlanarDesign) -> Vec<Vec<[f64; 2]>> {
    let offsets = design.offsets();
    design
        .network
        .segments()
        .iter()
        .map(|seg| {
            let a = design.joint_xy(seg.start_joint);
            let b = design.joint_xy(seg.end_joint);
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len = dx.hypot(dy);
            // PlanarDesign::new rejects zero chords, so len > 0.
            let nu = [-dy / len, dx / len];
            let n = seg.num_offsets;
            let mut poly = Vec::with_capacity(n + 2);
            poly.push(a);
            for m in 1..=n {
                let lam = m as f64 / (n + 1) as f64;
                let o = offsets[seg.first_offset + m - 1];
                poly.push([a[0] + lam * dx + o * nu[0], a[1] + lam * dy + o * nu[1]]);
            }
            poly.push(b);
            poly
        })
        .collect()
}

/// A Möbius transform `f(z) = (a z + b)/(c z + d)` of the plane identified with ℂ (§12.2).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MobiusMap {
    pub a: C64,
    pub b: C64,
    pub c: C64,
    pub d: C64,
}

impl MobiusMap {
    /// Validates `ad − bc ≠ 0` (relative to the coefficient size) and finiteness.
    pub fn new(a: C64, b: C64, c: C64, d: C64) -> Result<Self, LayoutError> {
        let finite = [a, b, c, d]
            .iter()
            .all(|z| z.re.is_finite() && z.im.is_finite());
        let det = a * d - b * c;
        let scale = a.norm() * d.norm() + b.norm() * c.norm();
        let regular = det.norm() > 1e-14 * scale;
        if !finite || !regular {
            return Err(LayoutError::SingularMobius);
        }
        Ok(MobiusMap { a, b, c, d })
    }

    /// The unique Möbius map sending three distinct points `z_k` to three distinct points `w_k`.
    pub fn from_three_points(z: [C64; 3], w: [C64; 3]) -> Result<Self, LayoutError> {
        // T_z sends (z1, z2, z3) to (0, 1, ∞); f = T_w⁻¹ ∘ T_z.
        let to_std = |p: [C64; 3]| -> Result<MobiusMap, LayoutError> {
            let (p1, p2, p3) = (p[0], p[1], p[2]);
            MobiusMap::new(p2 - p3, -p1 * (p2 - p3), p2 - p1, -p3 * (p2 - p1))
        };
        let tz = to_std(z)?;
        let tw = to_std(w)?;
        tw.inverse().compose(&tz)
    }

    /// `f(z)`; `None` at the pole.
    pub fn apply(&self, z: C64) -> Option<C64> {
        let den = self.c * z + self.d;
        if den.norm() == 0.0 {
            return None;
        }
        Some((self.a * z + self.b) / den)
    }

    /// `f'(z) = (ad − bc)/(cz + d)²`.
    pub fn derivative(&self, z: C64) -> C64 {
        let den = self.c * z + self.d;
        (self.a * self.d - self.b * self.c) / (den * den)
    }

    /// The inverse map (adjugate matrix; same projective map up to scale).
    pub fn inverse(&self) -> MobiusMap {
        MobiusMap {
            a: self.d,
            b: -self.b,
            c: -self.c,
            d: self.a,
        }
    }

    /// `self ∘ other` (apply `other` first).
    pub fn compose(&self, other: &MobiusMap) -> Result<MobiusMap, LayoutError> {
        let (s, o) = (self, other);
        MobiusMap::new(
            s.a * o.a + s.b * o.c,
            s.a * o.b + s.b * o.d,
            s.c * o.a + s.d * o.c,
            s.c * o.b + s.d * o.d,
        )
    }

    /// The pole `−d/c`, `None` for an affine map.
    pub fn pole(&self) -> Option<C64> {
        (self.c.norm() > 0.0).then(|| -self.d / self.c)
    }
}

/// Parameter `t ∈ [t0, t1]` where the curve point's projection on the chord `wa → wb` is the
/// fraction `lambda` of the chord (§12.2): root of `g(t) = (γ(t) − wa)·τ − λ|wb − wa|`, found by
/// bisection (64 halvings reach the resolution of f64; layouts are built once, so robustness wins
/// over speed). `None` if `g` does not change sign on the interval.
fn chord_fraction_param(
    curve: &dyn Fn(f64) -> C64,
    t0: f64,
    t1: f64,
    wa: C64,
    wb: C64,
    lambda: f64,
) -> Option<f64> {
    let chord = wb - wa;
    let len = chord.norm();
    let tau = chord / len;
    let g = |t: f64| ((curve(t) - wa) * tau.conj()).re - lambda * len;
    let (mut lo, mut hi) = (t0, t1);
    let (glo, ghi) = (g(lo), g(hi));
    if !(glo.is_finite() && ghi.is_finite()) || glo > 0.0 || ghi < 0.0 {
        return None;
    }
    for _ in 0..64 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        let gm = g(mid);
        if !gm.is_finite() {
            return None;
        }
        if gm < 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(0.5 * (lo + hi))
}

/// Offsets of the interior control points of a segment whose curve is `curve` on `[t0, t1]`
/// from joint `wa` to joint `wb` (§12.2): control point `m` is the curve point on the
/// perpendicular to the chord at fraction `λ_m = m/(n+1)`; the offset is its signed distance along
/// the left normal.
fn curve_offsets(
    curve: &dyn Fn(f64) -> C64,
    (t0, t1): (f64, f64),
    (wa, wb): (C64, C64),
    n: usize,
    segment: usize,
    out: &mut Vec<f64>,
) -> Result<(), LayoutError> {
    let chord = wb - wa;
    let nu = C64::new(0.0, 1.0) * chord / chord.norm();
    for m in 1..=n {
        let lambda = m as f64 / (n + 1) as f64;
        let t = chord_fraction_param(curve, t0, t1, wa, wb, lambda)
            .ok_or(LayoutError::RootNotBracketed { segment, lambda })?;
        let base = wa + chord * lambda;
        out.push(((curve(t) - base) * nu.conj()).re);
    }
    Ok(())
}

/// Applies a Möbius map to a straight-beam layout (all offsets zero): joints are mapped, and the
/// interior control points are placed on the image arcs (§12.2). The pole must lie outside the
/// layout's bounding disk (centre = joint bbox centre) by at least 10% of its radius.
pub fn mobius_transform(
    design: &PlanarDesign,
    map: &MobiusMap,
) -> Result<PlanarDesign, LayoutError> {
    let map = MobiusMap::new(map.a, map.b, map.c, map.d)?;
    // PlanarDesign's fields are public, so re-check its invariants before indexing into q.
    let design = &PlanarDesign::new(design.network.clone(), design.q.clone())?;
    let segments = design.network.segments();
    for (s, seg) in segments.iter().enumerate() {
        let o = &design.offsets()[seg.first_offset..seg.first_offset + seg.num_offsets];
        if o.iter().any(|&x| x != 0.0) {
            return Err(LayoutError::NotStraight { segment: s });
        }
    }
    let nj = design.network.num_joints;
    let z: Vec<C64> = (0..nj)
        .map(|j| {
            let p = design.joint_xy(j);
            C64::new(p[0], p[1])
        })
        .collect();
    if let Some(pole) = map.pole() {
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for p in &z {
            lo = [lo[0].min(p.re), lo[1].min(p.im)];
            hi = [hi[0].max(p.re), hi[1].max(p.im)];
        }
        let c = C64::new(0.5 * (lo[0] + hi[0]), 0.5 * (lo[1] + hi[1]));
        // Straight segments lie in the convex hull of the joints, hence in this disk.
        let radius = z.iter().map(|p| (p - c).norm()).fold(0.0, f64::max);
        let distance = (pole - c).norm() - radius;
        let required = 0.1 * radius;
        let clear = distance >= required; // false for NaN too
        if !clear {
            return Err(LayoutError::PoleTooClose { distance, required });
        }
    }
    let w: Vec<C64> = z
        .iter()
        .map(|&p| map.apply(p).ok_or(LayoutError::SingularMobius))
        .collect::<Result<_, _>>()?;
    let mut q: Vec<f64> = w.iter().flat_map(|p| [p.re, p.im]).collect();
    for (s, seg) in segments.iter().enumerate() {
        let (za, zb) = (z[seg.start_joint], z[seg.end_joint]);
        let curve = |t: f64| {
            map.apply(za + (zb - za) * t)
                .unwrap_or(C64::new(f64::NAN, f64::NAN))
        };
        curve_offsets(
            &curve,
            (0.0, 1.0),
            (w[seg.start_joint], w[seg.end_joint]),
            seg.num_offsets,
            s,
            &mut q,
        )?;
    }
    Ok(PlanarDesign::new(design.network.clone(), q)?)
}

/// Ring layout by copying a generator curve around a circle (§12.3).
pub struct RingCopy<'a> {
    /// Generator `γ(t)`, `t ∈ [0, 1]`, from the inner to the outer radius.
    pub generator: &'a dyn Fn(f64) -> [f64; 2],
    /// Number of copies `N` per family (≥ 2).
    pub copies: usize,
    /// Polyline samples of the generator used to find intersections before refinement (≥ 8).
    pub samples: usize,
    /// Interior control points per segment.
    pub interior_control_points: usize,
}

/// One A–B intersection: parameters on the A curve and on the B curve.
#[derive(Clone, Copy, Debug)]
struct Hit {
    t: f64,
    tb: f64,
}

/// Family A = `{R(2πk/N) γ}`, family B = `{R(2πk/N) γ̄}` with `γ̄` the generator reflected in the
/// x axis. Joints are the A–B intersections (polyline crossings refined by Newton's method on
/// `γ_A(t) = γ_B(t')`), ordered along each curve by parameter; joint `r` of A curve `a` has index
/// `r·N + a`. Interior control points follow §12.2 (curve point on the chord's perpendicular).
/// Rotational symmetry is exact: intersections are computed for A curve 0 and rotated.
pub fn ring_copy(p: &RingCopy) -> Result<PlanarDesign, LayoutError> {
    let n = p.copies;
    if n < 2 {
        return Err(invalid("copies", format!("{n}: need at least 2")));
    }
    if p.samples < 8 {
        return Err(invalid(
            "samples",
            format!("{}: need at least 8", p.samples),
        ));
    }
    let gen = |t: f64| {
        let v = (p.generator)(t);
        C64::new(v[0], v[1])
    };
    let m = p.samples;
    let ts: Vec<f64> = (0..m).map(|i| i as f64 / (m - 1) as f64).collect();
    let poly: Vec<C64> = ts.iter().map(|&t| gen(t)).collect();
    if let Some(i) = poly
        .iter()
        .position(|z| !(z.re.is_finite() && z.im.is_finite()))
    {
        return Err(LayoutError::NonFiniteGenerator { t: ts[i] });
    }
    let scale = poly
        .iter()
        .map(|z| z.norm())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let rot = |k: usize| C64::from_polar(1.0, 2.0 * std::f64::consts::PI * k as f64 / n as f64);
    // (t on A_0, B curve index, t' on that B curve), sorted by t.
    let mut along_a0: Vec<(f64, usize, f64)> = Vec::new();
    for b in 0..n {
        let rb = rot(b);
        let curve_b = |t: f64| rb * gen(t).conj();
        let polyb: Vec<C64> = poly.iter().map(|z| rb * z.conj()).collect();
        let mut hits = polyline_hits(&poly, &polyb, &ts, scale);
        for h in hits.iter_mut() {
            refine_hit(&gen, &curve_b, h, scale);
        }
        hits.sort_by(|x, y| x.t.total_cmp(&y.t));
        let mut kept: Vec<Hit> = Vec::new();
        for h in hits {
            let dup = kept
                .iter()
                .any(|k| (k.t - h.t).abs() < 1e-6 && (k.tb - h.tb).abs() < 1e-6);
            if !dup {
                kept.push(h);
            }
        }
        along_a0.extend(kept.iter().map(|h| (h.t, b, h.tb)));
    }
    along_a0.sort_by(|x, y| x.0.total_cmp(&y.0));
    let nr = along_a0.len();
    if nr < 2 {
        return Err(LayoutError::Ring(format!(
            "A curves meet only {nr} B curve(s); need at least 2"
        )));
    }
    let nj = nr * n;
    let mut xy = vec![0.0; 2 * nj];
    for (r, &(t, _, _)) in along_a0.iter().enumerate() {
        let g = gen(t);
        for a in 0..n {
            let w = rot(a) * g;
            xy[2 * (r * n + a)] = w.re;
            xy[2 * (r * n + a) + 1] = w.im;
        }
    }
    // A curve a: joints r·N + a in r order (parameters t_r). B curve b: the joint of ring r lies
    // on A curve (b − b_r) mod N, ordered by t'_r.
    let mut curves = Vec::with_capacity(2 * n);
    let mut params: Vec<Vec<f64>> = Vec::with_capacity(2 * n);
    for a in 0..n {
        curves.push(NetworkCurve {
            joints: (0..nr).map(|r| r * n + a).collect(),
            family: Family::A,
            interior_control_points: vec![p.interior_control_points; nr - 1],
        });
        params.push(along_a0.iter().map(|h| h.0).collect());
    }
    let mut order: Vec<usize> = (0..nr).collect();
    order.sort_by(|&x, &y| along_a0[x].2.total_cmp(&along_a0[y].2));
    for b in 0..n {
        curves.push(NetworkCurve {
            joints: order
                .iter()
                .map(|&r| r * n + (b + n - along_a0[r].1) % n)
                .collect(),
            family: Family::B,
            interior_control_points: vec![p.interior_control_points; nr - 1],
        });
        params.push(order.iter().map(|&r| along_a0[r].2).collect());
    }
    let network = CurveNetwork {
        num_joints: nj,
        curves,
    };
    network.validate()?;
    let mut q = xy;
    let joint = |j: usize, q: &[f64]| C64::new(q[2 * j], q[2 * j + 1]);
    let mut offsets = Vec::with_capacity(network.num_offsets());
    let mut seg_index = 0;
    for (c, curve) in network.curves.iter().enumerate() {
        let k = c % n;
        let rk = rot(k);
        let is_a = curve.family == Family::A;
        let f = move |t: f64| {
            if is_a {
                rk * gen(t)
            } else {
                rk * gen(t).conj()
            }
        };
        for s in 0..curve.num_segments() {
            let (ja, jb) = (curve.joints[s], curve.joints[s + 1]);
            curve_offsets(
                &f,
                (params[c][s], params[c][s + 1]),
                (joint(ja, &q), joint(jb, &q)),
                curve.interior_control_points[s],
                seg_index,
                &mut offsets,
            )?;
            seg_index += 1;
        }
    }
    q.extend(offsets);
    Ok(PlanarDesign::new(network, q)?)
}

/// All crossings (and touching endpoints) of two polylines sampled at the same parameters.
fn polyline_hits(pa: &[C64], pb: &[C64], ts: &[f64], scale: f64) -> Vec<Hit> {
    let mut out = Vec::new();
    let tol = 1e-12 * scale;
    // Coinciding end points (tangential starts would be missed by the crossing test).
    for &(ia, ib) in &[
        (0, 0),
        (0, pb.len() - 1),
        (pa.len() - 1, 0),
        (pa.len() - 1, pb.len() - 1),
    ] {
        if (pa[ia] - pb[ib]).norm() <= tol {
            out.push(Hit {
                t: ts[ia],
                tb: ts[ib],
            });
        }
    }
    let cross = |u: C64, v: C64| u.re * v.im - u.im * v.re;
    for i in 0..pa.len() - 1 {
        let (a0, a1) = (pa[i], pa[i + 1]);
        let (alo, ahi) = (
            (a0.re.min(a1.re), a0.im.min(a1.im)),
            (a0.re.max(a1.re), a0.im.max(a1.im)),
        );
        for j in 0..pb.len() - 1 {
            let (b0, b1) = (pb[j], pb[j + 1]);
            if b0.re.max(b1.re) < alo.0 - tol
                || b0.re.min(b1.re) > ahi.0 + tol
                || b0.im.max(b1.im) < alo.1 - tol
                || b0.im.min(b1.im) > ahi.1 + tol
            {
                continue;
            }
            let (da, db) = (a1 - a0, b1 - b0);
            let den = cross(da, db);
            if den.abs() <= 1e-15 * da.norm() * db.norm() {
                continue;
            }
            let s = cross(b0 - a0, db) / den;
            let u = cross(b0 - a0, da) / den;
            let eps = 1e-9;
            if (-eps..=1.0 + eps).contains(&s) && (-eps..=1.0 + eps).contains(&u) {
                let s = s.clamp(0.0, 1.0);
                let u = u.clamp(0.0, 1.0);
                out.push(Hit {
                    t: ts[i] + s * (ts[i + 1] - ts[i]),
                    tb: ts[j] + u * (ts[j + 1] - ts[j]),
                });
            }
        }
    }
    out
}

/// Newton refinement of `γ_A(t) = γ_B(t')` with central-difference derivatives, parameters kept in
/// [0, 1]; a step is accepted only if it reduces the residual, so the polyline estimate is the
/// worst possible outcome.
fn refine_hit(ca: &dyn Fn(f64) -> C64, cb: &dyn Fn(f64) -> C64, h: &mut Hit, scale: f64) {
    let resid = |t: f64, tb: f64| ca(t) - cb(tb);
    let mut r = resid(h.t, h.tb);
    let step = 1e-7;
    let deriv = |f: &dyn Fn(f64) -> C64, t: f64| {
        let (t0, t1) = ((t - step).max(0.0), (t + step).min(1.0));
        (f(t1) - f(t0)) / (t1 - t0)
    };
    for _ in 0..30 {
        if r.norm() <= 1e-15 * scale {
            break;
        }
        let (ja, jb) = (deriv(ca, h.t), -deriv(cb, h.tb));
        // Solve [ja jb]·(dt, dtb) = −r (2×2 real system).
        let det = ja.re * jb.im - ja.im * jb.re;
        if det.abs() <= f64::MIN_POSITIVE || !det.is_finite() {
            break;
        }
        let dt = (-r.re * jb.im + r.im * jb.re) / det;
        let dtb = (-ja.re * r.im + ja.im * r.re) / det;
        let (nt, ntb) = ((h.t + dt).clamp(0.0, 1.0), (h.tb + dtb).clamp(0.0, 1.0));
        let nr = resid(nt, ntb);
        let improved = nr.norm() < r.norm();
        if !improved {
            break;
        }
        h.t = nt;
        h.tb = ntb;
        r = nr;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geom::intersect::{design_segments, first_crossing};
    use std::f64::consts::PI;

    fn c(re: f64, im: f64) -> C64 {
        C64::new(re, im)
    }

    fn joint(d: &PlanarDesign, j: usize) -> C64 {
        let p = d.joint_xy(j);
        c(p[0], p[1])
    }

    /// Valence histogram `[#valence 0, 1, 2, 3, 4]`.
    fn valence_histogram(d: &PlanarDesign) -> [usize; 5] {
        let mut h = [0; 5];
        for v in d.network.joint_valence() {
            h[v.min(4)] += 1;
        }
        h
    }

    /// No forbidden contact between control polygons (zero radius: polygons may meet only
    /// exactly at their joints, which are bit-identical end points).
    fn assert_embedded(d: &PlanarDesign) {
        let polys = control_polygons(d);
        let segs = design_segments(d, &polys).unwrap();
        assert_eq!(first_crossing(&segs, 0.0).unwrap(), None);
    }

    #[test]
    fn regular_grid_counts_valences_and_geometry() {
        let p = RegularGrid {
            n_u: 4,
            n_v: 5,
            spacing_u: 2.0,
            spacing_v: 1.5,
            angle: 1.2,
            interior_control_points: 2,
        };
        let d = regular_grid(&p).unwrap();
        let net = &d.network;
        assert_eq!(net.num_joints, 20);
        assert_eq!(net.curves.len(), 9);
        assert_eq!(net.num_segments(), 4 * 4 + 5 * 3);
        assert_eq!(d.q.len(), 2 * 20 + 2 * 31);
        // Corners 2, other boundary joints 3, interior 4 (§12.1).
        assert_eq!(valence_histogram(&d), [0, 0, 4, 10, 6]);
        assert!(d.offsets().iter().all(|&o| o == 0.0));
        // Joint (i, k) = i·n_v + k; A rows along x with spacing_v, B columns at `angle`.
        let along_a = joint(&d, 2 * 5 + 3) - joint(&d, 2 * 5 + 2);
        let along_b = joint(&d, 3 * 5 + 2) - joint(&d, 2 * 5 + 2);
        // Sums of a few products of O(1) numbers: round-off ~1e-15.
        assert!((along_a - c(1.5, 0.0)).norm() < 1e-14);
        assert!((along_b.norm() - 2.0).abs() < 1e-14);
        assert!(((along_b / along_a).arg() - 1.2).abs() < 1e-14);
        assert_eq!(net.curves[0].joints, vec![0, 1, 2, 3, 4]);
        assert_eq!(net.curves[4].joints, vec![0, 5, 10, 15]);
        assert_eq!(net.curves[4].family, Family::B);
        assert_embedded(&d);
        assert!(matches!(
            regular_grid(&RegularGrid {
                angle: PI,
                ..p.clone()
            }),
            Err(LayoutError::InvalidParameter { name: "angle", .. })
        ));
        assert!(regular_grid(&RegularGrid {
            n_u: 1,
            ..p.clone()
        })
        .is_err());
        assert!(regular_grid(&RegularGrid {
            spacing_u: f64::NAN,
            ..p
        })
        .is_err());
    }

    #[test]
    fn rhombus_counts_and_valences() {
        let d = rhombus_grid(&RhombusGrid {
            n_x: 6,
            n_y: 6,
            spacing_x: 1.0,
            spacing_y: 1.0,
            interior_control_points: 1,
        })
        .unwrap();
        // 25 even lattice points of 7 × 7 minus the 4 corners that would be alone on a curve.
        assert_eq!(d.network.num_joints, 21);
        // A lines a − b ∈ {−4..4 step 2}, B lines a + b ∈ {2..10 step 2}.
        assert_eq!(d.network.curves.len(), 10);
        // 8 side joints valence 2, 4 neighbours of removed corners valence 3, 9 interior 4.
        assert_eq!(valence_histogram(&d), [0, 0, 8, 4, 9]);
        // Equal spacings: the A direction (1, 1) and B direction (1, −1) are orthogonal.
        let a = &d.network.curves[2];
        let b = &d.network.curves[7];
        let ta = joint(&d, a.joints[1]) - joint(&d, a.joints[0]);
        let tb = joint(&d, b.joints[1]) - joint(&d, b.joints[0]);
        assert!((ta.re * tb.re + ta.im * tb.im).abs() < 1e-14);
        assert_embedded(&d);
    }

    #[test]
    fn radial_22_by_11_matches_torus_counts() {
        let d = radial_grid(&RadialGrid {
            num_spokes: 22,
            num_rings: 11,
            inner_radius: 10.0,
            outer_radius: 30.0,
            twist: 0.0,
            interior_control_points: 1,
        })
        .unwrap();
        let net = &d.network;
        // torus_symmetric: 242 joints, 44 rods of 11 joints, 44 valence-2 joints (§12.1).
        assert_eq!(net.num_joints, 242);
        assert_eq!(net.curves.len(), 44);
        assert!(net.curves.iter().all(|c| c.joints.len() == 11));
        assert_eq!(valence_histogram(&d), [0, 0, 44, 0, 198]);
        assert_eq!(net.num_segments(), 440);
        // A curves turn by +π/N per ring, B curves by −π/N; radii as specified.
        let a0 = &net.curves[0];
        let b0 = &net.curves[22];
        for r in 0..10 {
            let da = (joint(&d, a0.joints[r + 1]) / joint(&d, a0.joints[r])).arg();
            let db = (joint(&d, b0.joints[r + 1]) / joint(&d, b0.joints[r])).arg();
            assert!((da - PI / 22.0).abs() < 1e-14 && (db + PI / 22.0).abs() < 1e-14);
            assert!((joint(&d, a0.joints[r]).norm() - (10.0 + 2.0 * r as f64)).abs() < 1e-13);
        }
        assert_embedded(&d);
    }

    #[test]
    fn spec_radial_indexing_with_aligned_rings_is_not_an_embedding() {
        // Why radial_grid deviates from §12.1 as written: rings at equal angles with A curves
        // visiting (r, a + r) and B curves (r, b − r) put both diagonals into every cell, so A
        // and B segments cross without a joint. The intersection test must find that.
        let (n, nr) = (8, 3);
        let xy: Vec<[f64; 2]> = (0..nr)
            .flat_map(|r| {
                (0..n).map(move |k| {
                    let (rho, phi) = (1.0 + r as f64, 2.0 * PI * k as f64 / n as f64);
                    [rho * phi.cos(), rho * phi.sin()]
                })
            })
            .collect();
        let mut curves = Vec::new();
        for a in 0..n {
            curves.push(((0..nr).map(|r| r * n + (a + r) % n).collect(), Family::A));
        }
        for b in 0..n {
            curves.push((
                (0..nr).map(|r| r * n + (b + n - r) % n).collect(),
                Family::B,
            ));
        }
        let d = straight_design(n * nr, curves, 0, xy).unwrap();
        let polys = control_polygons(&d);
        let segs = design_segments(&d, &polys).unwrap();
        let hit = first_crossing(&segs, 1e-6)
            .unwrap()
            .expect("crossing expected");
        let (sa, sb) = (segs[hit.segment_a], segs[hit.segment_b]);
        assert_ne!(
            d.network.curves[sa.curve].family,
            d.network.curves[sb.curve].family
        );
    }

    #[test]
    fn planted_crossing_is_found() {
        let mut d = regular_grid(&RegularGrid {
            n_u: 4,
            n_v: 4,
            interior_control_points: 1,
            ..RegularGrid::default()
        })
        .unwrap();
        // Segment 4 = row 1, joints 5 → 6 (A). Offset 1.5 along its left normal (+y) pushes the
        // control point across row 2, one unit above.
        let seg = d.network.segments()[4];
        assert_eq!((seg.start_joint, seg.end_joint), (5, 6));
        let k = 2 * d.network.num_joints + seg.first_offset;
        d.q[k] = 1.5;
        let polys = control_polygons(&d);
        let segs = design_segments(&d, &polys).unwrap();
        let hit = first_crossing(&segs, 0.05)
            .unwrap()
            .expect("planted crossing");
        // Segments of row 2 are 6, 7, 8; the polygon's first edge (slope 3 from joint 5) crosses
        // segment 7 (joints 9 → 10) at joint 5 + (1/3, 1).
        assert_eq!(
            (hit.segment_a, hit.segment_b, hit.edge_a, hit.edge_b),
            (4, 7, 0, 0)
        );
        let j5 = d.joint_xy(5);
        assert!((hit.point[0] - (j5[0] + 1.0 / 3.0)).abs() < 1e-14);
        assert!((hit.point[1] - (j5[1] + 1.0)).abs() < 1e-14);
        d.q[k] = 0.4;
        let polys = control_polygons(&d);
        assert_eq!(
            first_crossing(&design_segments(&d, &polys).unwrap(), 0.0).unwrap(),
            None
        );
    }

    #[test]
    fn radial_validation() {
        let p = RadialGrid {
            num_spokes: 8,
            num_rings: 3,
            inner_radius: 1.0,
            outer_radius: 2.0,
            twist: 0.1,
            interior_control_points: 1,
        };
        assert!(radial_grid(&p).is_ok());
        assert!(radial_grid(&RadialGrid {
            num_spokes: 2,
            ..p.clone()
        })
        .is_err());
        assert!(radial_grid(&RadialGrid {
            outer_radius: 1.0,
            ..p.clone()
        })
        .is_err());
        assert!(radial_grid(&RadialGrid {
            inner_radius: 0.0,
            ..p
        })
        .is_err());
    }

    /// Tangent at `z1` of the circle (or line) through `z1, z2, z3`, oriented towards `z2`:
    /// `(z2 − z1)(z3 − z1)/(z3 − z2)` (exact for lines too, no centre needed).
    fn circle_tangent(z1: C64, z2: C64, z3: C64) -> C64 {
        let t = (z2 - z1) * (z3 - z1) / (z3 - z2);
        t / t.norm()
    }

    /// Per joint: unit tangents of the A and B curves leaving (or, at curve ends, entering) it,
    /// computed from each segment's polygon (start, first control point, end).
    fn joint_tangents(d: &PlanarDesign) -> Vec<[Option<C64>; 2]> {
        let polys = control_polygons(d);
        let mut out = vec![[None, None]; d.network.num_joints];
        for (seg, poly) in d.network.segments().iter().zip(&polys) {
            let fam = d.network.curves[seg.curve].family.index();
            let p: Vec<C64> = poly.iter().map(|x| c(x[0], x[1])).collect();
            let n = p.len();
            let start = circle_tangent(p[0], p[1], p[n - 1]);
            out[seg.start_joint][fam] = Some(start);
            if out[seg.end_joint][fam].is_none() {
                out[seg.end_joint][fam] = Some(-circle_tangent(p[n - 1], p[n - 2], p[0]));
            }
        }
        out
    }

    fn test_map() -> MobiusMap {
        MobiusMap::new(c(1.0, 0.2), c(0.3, 0.1), c(0.06, 0.03), c(1.0, 0.0)).unwrap()
    }

    #[test]
    fn mobius_preserves_joint_angles() {
        let grid = regular_grid(&RegularGrid {
            n_u: 6,
            n_v: 6,
            angle: 1.1,
            interior_control_points: 1,
            ..RegularGrid::default()
        })
        .unwrap();
        let map = test_map();
        let warped = mobius_transform(&grid, &map).unwrap();
        // The warp bends the beams noticeably (offsets up to ~1e-2 of a unit segment).
        let max_off = warped.offsets().iter().fold(0.0f64, |m, o| m.max(o.abs()));
        assert!(max_off > 1e-3, "offsets {max_off}");
        let before = joint_tangents(&grid);
        let after = joint_tangents(&warped);
        let mut worst = 0.0f64;
        for (j, (b, a)) in before.iter().zip(&after).enumerate() {
            let (Some(ba), Some(bb), Some(aa), Some(ab)) = (b[0], b[1], a[0], a[1]) else {
                panic!("joint {j} lacks a tangent");
            };
            // Conformal and orientation preserving: signed angles equal. Each tangent comes from
            // a 3-point circle through exact image points found by bisection to ~1e-16, so the
            // angles agree to ~1e-13; 1e-9 is the contract of §12.2.
            let d_angle = (bb / ba).arg() - (ab / aa).arg();
            assert!(d_angle.abs() < 1e-9, "joint {j}: {d_angle}");
            worst = worst.max(d_angle.abs());
        }
        eprintln!("Möbius: max joint-angle change {worst:e}, max |offset| {max_off:e}");
        // Joints are the images of the joints.
        for j in 0..grid.network.num_joints {
            let w = map.apply(joint(&grid, j)).unwrap();
            assert!((w - joint(&warped, j)).norm() < 1e-14);
        }
        assert_embedded(&warped);
    }

    #[test]
    fn mobius_control_points_lie_on_image_arcs() {
        let grid = regular_grid(&RegularGrid {
            n_u: 5,
            n_v: 4,
            interior_control_points: 3,
            ..RegularGrid::default()
        })
        .unwrap();
        let map = test_map();
        let warped = mobius_transform(&grid, &map).unwrap();
        let inv = map.inverse();
        for (seg, poly) in warped
            .network
            .segments()
            .iter()
            .zip(control_polygons(&warped))
        {
            let (za, zb) = (joint(&grid, seg.start_joint), joint(&grid, seg.end_joint));
            for p in &poly[1..poly.len() - 1] {
                // Pull the control point back: it must be on the original straight segment.
                let z = inv.apply(c(p[0], p[1])).unwrap();
                let s = (z - za) / (zb - za);
                assert!(s.im.abs() < 1e-13, "off the line by {}", s.im);
                assert!(s.re > 0.0 && s.re < 1.0);
            }
        }
    }

    #[test]
    fn mobius_errors_and_three_point_construction() {
        let grid = regular_grid(&RegularGrid::default()).unwrap();
        // Pole −d/c = 0.5 lies inside the layout.
        let bad = MobiusMap::new(c(1.0, 0.0), c(0.0, 0.0), c(1.0, 0.0), c(-0.5, 0.0)).unwrap();
        assert!(matches!(
            mobius_transform(&grid, &bad),
            Err(LayoutError::PoleTooClose { .. })
        ));
        assert_eq!(
            MobiusMap::new(c(1.0, 0.0), c(1.0, 0.0), c(1.0, 0.0), c(1.0, 0.0)),
            Err(LayoutError::SingularMobius)
        );
        let warped = mobius_transform(&grid, &test_map()).unwrap();
        assert!(matches!(
            mobius_transform(&warped, &test_map()),
            Err(LayoutError::NotStraight { .. })
        ));
        // Three-point correspondence: f(z_k) = w_k (round-off of a few complex products).
        let z = [c(0.0, 0.0), c(1.0, 0.0), c(0.0, 2.0)];
        let w = [c(0.1, 0.0), c(1.2, 0.3), c(-0.2, 2.5)];
        let f = MobiusMap::from_three_points(z, w).unwrap();
        for k in 0..3 {
            assert!((f.apply(z[k]).unwrap() - w[k]).norm() < 1e-14);
        }
        // Identity from identical triples; derivative by central differences.
        let id = MobiusMap::from_three_points(z, z).unwrap();
        assert!((id.apply(c(0.3, -0.7)).unwrap() - c(0.3, -0.7)).norm() < 1e-14);
        let m = test_map();
        let z0 = c(0.4, 0.3);
        let h = 1e-6;
        let fd = (m.apply(z0 + h).unwrap() - m.apply(z0 - h).unwrap()) / (2.0 * h);
        // O(h²|f'''|) + round-off ε/h: 1e-9 is ample.
        assert!((fd - m.derivative(z0)).norm() < 1e-9);
    }

    fn spiral(n: usize, nr: usize, square: bool) -> impl Fn(f64) -> [f64; 2] {
        move |t: f64| {
            let rho = if square {
                10.0 + 10.0 * t * t
            } else {
                10.0 + 10.0 * t
            };
            let phi = t * (nr - 1) as f64 * PI / n as f64;
            [rho * phi.cos(), rho * phi.sin()]
        }
    }

    #[test]
    fn ring_copy_of_linear_spiral_reproduces_radial_joints() {
        let (n, nr) = (12, 5);
        let g = spiral(n, nr, false);
        let d = ring_copy(&RingCopy {
            generator: &g,
            copies: n,
            samples: 200,
            interior_control_points: 2,
        })
        .unwrap();
        let radial = radial_grid(&RadialGrid {
            num_spokes: n,
            num_rings: nr,
            inner_radius: 10.0,
            outer_radius: 20.0,
            twist: 0.0,
            interior_control_points: 2,
        })
        .unwrap();
        assert_eq!(d.network.num_joints, n * nr);
        assert_eq!(d.network.curves.len(), 2 * n);
        assert_eq!(valence_histogram(&d), valence_histogram(&radial));
        // Ring-copy joint r·N + a is radial joint (r, a + r): A_a meets the rings at angles
        // (2a + r)π/N. Newton-refined intersections: residual ≤ 1e-15·scale, FD Jacobian only
        // slows convergence, so 1e-9 is a loose bound.
        let mut worst = 0.0f64;
        for r in 0..nr {
            for a in 0..n {
                let ours = joint(&d, r * n + a);
                let theirs = joint(&radial, r * n + (a + r) % n);
                assert!(
                    (ours - theirs).norm() < 1e-9,
                    "joint ({r},{a}): {ours} vs {theirs}"
                );
                worst = worst.max((ours - theirs).norm());
            }
        }
        let mut worst_cp = 0.0f64;
        // Same curves (as joint sequences, after the index map) → same topology.
        let map_j = |j: usize| (j / n) * n + (j % n + j / n) % n;
        for (c1, c2) in d.network.curves.iter().zip(&radial.network.curves) {
            let mapped: Vec<usize> = c1.joints.iter().map(|&j| map_j(j)).collect();
            assert_eq!(mapped, c2.joints);
        }
        // Interior control points lie on the spiral copies: radius gives t, then the angle must
        // match (bisection to ~1e-16 in t: 1e-10 is safe).
        for (seg, poly) in d.network.segments().iter().zip(control_polygons(&d)) {
            let curve = &d.network.curves[seg.curve];
            let k = seg.curve % n;
            for p in &poly[1..poly.len() - 1] {
                let z = c(p[0], p[1]);
                let t = (z.norm() - 10.0) / 10.0;
                let phi = t * (nr - 1) as f64 * PI / n as f64;
                let base = 2.0 * PI * k as f64 / n as f64;
                let expect = if curve.family == Family::A {
                    base + phi
                } else {
                    base - phi
                };
                let diff = (z / C64::from_polar(1.0, expect)).arg();
                assert!(diff.abs() < 1e-10, "control point off the curve by {diff}");
                worst_cp = worst_cp.max(diff.abs());
            }
        }
        eprintln!(
            "ring copy: max joint error {worst:e}, max control-point angle error {worst_cp:e}"
        );
        assert_embedded(&d);
    }

    #[test]
    fn ring_copy_of_curved_generator() {
        let (n, nr) = (10, 4);
        let g = spiral(n, nr, true);
        let d = ring_copy(&RingCopy {
            generator: &g,
            copies: n,
            samples: 300,
            interior_control_points: 1,
        })
        .unwrap();
        // ρ(t) = 10 + 10t² is the same for A and B, so joints sit at t = r/(n_r − 1).
        for r in 0..nr {
            let t = r as f64 / (nr - 1) as f64;
            for a in 0..n {
                assert!((joint(&d, r * n + a).norm() - (10.0 + 10.0 * t * t)).abs() < 1e-9);
            }
        }
        assert!(d.offsets().iter().any(|o| o.abs() > 1e-3));
        assert_embedded(&d);
        assert!(ring_copy(&RingCopy {
            generator: &g,
            copies: 1,
            samples: 300,
            interior_control_points: 1
        })
        .is_err());
        let nan = |_t: f64| [f64::NAN, 0.0];
        assert!(matches!(
            ring_copy(&RingCopy {
                generator: &nan,
                copies: 6,
                samples: 20,
                interior_control_points: 1
            }),
            Err(LayoutError::NonFiniteGenerator { .. })
        ));
    }
}
