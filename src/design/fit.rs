//! Fitting a spline design to a stored flat linkage (docs/design/MATH.md §8.11).
//!
//! A reference linkage (the authors' `flat_initial.json.gz`) stores joints, segments, rest
//! curvatures κ̄1 and segment rest lengths `L`, but not the spline design variables `q` of
//! MATH.md §1.2 that produced them. Design optimisation (§8) works on `q`, so an imported
//! linkage has to be turned back into a spline design first:
//!
//! 1. the curve network (§1.1) is recovered from the segments ([`FlatDesign::rod_chains`]): every
//!    rod becomes one curve, with the reference's own family labels and an orientation that
//!    keeps as many stored segment directions as possible;
//! 2. the joints are fixed (by default at the joint positions of the stored rest layout, see
//!    [`JointPlacement`]) and every segment gets the requested number of interior control points;
//! 3. the offsets `o` are found by a damped Gauss–Newton (Levenberg–Marquardt) least-squares fit
//!    of `p(q(o))` (§1.10) to the stored rest state, with the exact Jacobian of §1.13.
//!
//! With the joints fixed the fit decouples by curve (a curve's block of `p` depends only on its
//! own offsets, §1.13), so the normal equations are block-diagonal with one small dense block
//! per curve; one global damping parameter and one global acceptance test keep the iteration a
//! plain Levenberg–Marquardt method on the whole residual.

use std::collections::BTreeMap;
use std::ops::Range;

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use crate::design::spline_map::{SparseJacobian, SplineMap, SplineMapError, SplineMapOptions};
use crate::geom::network::{CurveNetwork, NetworkCurve, NetworkError, PlanarDesign};
use crate::linkage::flat_design::{FlatDesign, FlatDesignError};

#[cfg(test)]
pub(crate) mod tests;

/// Where the (fixed) joints of the fitted design are placed.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum JointPlacement {
    /// The joints of the stored *rest layout*: the midpoint of the joint edges of the stored rest
    /// polylines, averaged over the rods that continue through the joint (their joint edge is
    /// straightened and centred on the joint, MATH.md §1.7), or over all incident segment ends
    /// where no rod continues (a corner where every rod ends). For dome02 these are the joints
    /// of its design to 7·10⁻¹⁵. The reference files also store the joints of the flat *equilibrium*
    /// (`FlatDesign::joint_positions` after import), which moved away from it: by up to 1.7·10⁻³
    /// for dome02 and 0.13 for torus_symmetric (mean segment length 3.5), while the joint-edge
    /// midpoints of all segments at a joint agree to 10⁻¹⁴ in both models.
    #[default]
    RestPolylines,
    /// `FlatDesign::joint_positions` (xy). Right for a flat design made by the layout stage,
    /// whose joint positions are the design's own joints.
    Stored,
}

/// Settings of [`fit_design`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FitOptions {
    /// Interior control points per segment, the same on every segment (MATH.md §1.1; dome02
    /// and the torus use 2, shell02 4, planarisation outputs 1). 0 is allowed: the design then has no offsets and the "fit" only
    /// evaluates the spline through the joints.
    pub interior_control_points: usize,
    /// The spline map; its subdivision `S` must equal the stored linkage's.
    pub spline: SplineMapOptions,
    /// Where the joints go.
    pub joints: JointPlacement,
    /// Maximum number of accepted steps; reaching it counts as not converged.
    pub max_iterations: usize,
    /// Relative tolerance of both stopping tests: step `‖δ‖ ≤ tol·(‖o‖ + tol)` and gradient
    /// `|(Jᵀr)_i| ≤ tol·‖J_i‖·‖r‖` for every column `i` (the angle between the residual and
    /// every Jacobian column is within `tol` of 90°).
    pub tolerance: f64,
}

impl Default for FitOptions {
    /// Two interior control points per segment, the reference spline settings, joints of the
    /// rest layout, at most 100 iterations, tolerance 10⁻¹⁰.
    fn default() -> Self {
        FitOptions {
            interior_control_points: 2,
            spline: SplineMapOptions::default(),
            joints: JointPlacement::RestPolylines,
            max_iterations: 100,
            tolerance: 1e-10,
        }
    }
}

impl FitOptions {
    /// Upper limit of `interior_control_points` (far above any use; it only guards allocations).
    pub const MAX_INTERIOR_CONTROL_POINTS: usize = 64;

    /// Checks every option against its range; [`fit_design`] calls it first.
    pub fn validate(&self) -> Result<(), FitError> {
        let bad = |name: &'static str, reason: String| Err(FitError::Option { name, reason });
        if self.interior_control_points > Self::MAX_INTERIOR_CONTROL_POINTS {
            return bad(
                "interior_control_points",
                format!(
                    "{} is above the limit {}",
                    self.interior_control_points,
                    Self::MAX_INTERIOR_CONTROL_POINTS
                ),
            );
        }
        if self.spline.subdivision < 3 {
            return bad(
                "spline.subdivision",
                format!("S = {} is too small (need S ≥ 3)", self.spline.subdivision),
            );
        }
        if self.spline.mult == 0 {
            return bad("spline.mult", "must be at least 1".into());
        }
        if self.max_iterations == 0 {
            return bad("max_iterations", "must be at least 1".into());
        }
        if !(self.tolerance.is_finite() && self.tolerance > 0.0 && self.tolerance < 1.0) {
            return bad("tolerance", format!("{} is not in (0, 1)", self.tolerance));
        }
        Ok(())
    }
}

/// Why a design could not be fitted.
#[derive(Debug, Error, PartialEq)]
pub enum FitError {
    #[error("invalid fit option {name}: {reason}")]
    Option { name: &'static str, reason: String },
    #[error("subdivision mismatch: the stored linkage has S = {stored} edges per segment, the spline map uses S = {requested}")]
    Subdivision { stored: usize, requested: usize },
    #[error("segment {segment}: {what} has {got} entries, S = {subdivision} edges per segment need {expected}")]
    SegmentData {
        segment: usize,
        what: &'static str,
        got: usize,
        expected: usize,
        subdivision: usize,
    },
    #[error("segment {segment}: {what} is not finite")]
    NonFinite { segment: usize, what: &'static str },
    #[error("segment {segment}: rest length {length} is not positive")]
    NonPositiveLength { segment: usize, length: f64 },
    #[error("joint_positions has {given} entries for {num_joints} joints")]
    JointCount { given: usize, num_joints: usize },
    #[error("the rods do not form curves: {0}")]
    Rods(#[from] FlatDesignError),
    #[error("the recovered curve network is not a C-shell network: {0}")]
    Network(#[from] NetworkError),
    #[error("spline map failed: {0}")]
    SplineMap(#[from] SplineMapError),
}

/// Why the iteration stopped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FitStop {
    /// No interior control points: nothing to fit, the residuals are those of the joint-only
    /// splines.
    NoUnknowns,
    /// The residual vanished exactly.
    ExactFit,
    /// The step test of [`FitOptions::tolerance`] holds.
    SmallStep,
    /// The gradient test of [`FitOptions::tolerance`] holds.
    SmallGradient,
    /// No damping up to 10¹⁶ gives a decrease (and neither test holds).
    Stalled,
    /// `max_iterations` accepted steps were taken.
    MaxIterations,
}

impl FitStop {
    /// Whether the stop counts as convergence.
    pub fn converged(self) -> bool {
        !matches!(self, FitStop::Stalled | FitStop::MaxIterations)
    }
}

/// A fitted spline design and how well it reproduces the stored rest state.
#[derive(Clone, Debug, PartialEq)]
pub struct DesignFit {
    /// The design: one curve per rod (rod order), joints fixed, fitted offsets.
    pub design: PlanarDesign,
    /// Per segment of the design (its segment order, MATH.md §1.1): the stored segment it
    /// reproduces and whether it runs against the stored direction (its κ̄1 list is then the
    /// stored one reversed and negated).
    pub segment_map: Vec<(usize, bool)>,
    /// Accepted Gauss–Newton steps.
    pub iterations: usize,
    /// Whether a stopping test held (`stop.converged()`).
    pub converged: bool,
    pub stop: FitStop,
    /// max |κ̄1(q) − κ̄1_stored| over all rest-curvature entries (absolute, 1/length).
    pub kappa_max_abs: f64,
    /// RMS of the same differences.
    pub kappa_rms: f64,
    /// max |L(q) − L_stored| over all segments (absolute, length).
    pub length_max_abs: f64,
    /// RMS of the same differences.
    pub length_rms: f64,
    /// max |κ̄1_stored|, to put the curvature residuals in proportion.
    pub kappa_scale: f64,
    /// Mean stored segment length `L̄`, to put the length residuals in proportion (also the
    /// residual scaling of §8.11).
    pub length_scale: f64,
    /// `kappa_max_abs` of the initial guess (before any step).
    pub initial_kappa_max_abs: f64,
    /// `length_max_abs` of the initial guess.
    pub initial_length_max_abs: f64,
}

/// Fits a spline design to a flat design without spline variables (MATH.md §8.11).
///
/// * Topology: [`FlatDesign::rod_chains`], one curve per rod, `options.interior_control_points`
///   on every segment; the stored rest state is permuted (and reversed segments' κ̄1 lists
///   reversed and negated) into the design's segment order.
/// * Unknowns: the offsets only; the joints are fixed by `options.joints`.
/// * Residual: `r = W (p(q(o)) − p_stored)` with `W = L̄` on the curvature rows and `1/L̄` on the
///   length rows (`L̄` = mean stored segment length). Both blocks become dimensionless and
///   independent of the model's length unit: `κ·L̄` is a turning angle over a typical segment,
///   `ΔL/L̄` a relative length. Curvatures keep their natural weight of `S − 1` rows per segment
///   against one length row, because the shape is what the offsets control.
/// * Initial guess: the control points of a natural cubic spline lie on the curve (§1.4), so each
///   offset is read off the stored rest polyline: the signed distance along the chord's left
///   normal from the chord point at `λ_m = m/(n+1)` to where that normal line meets the polyline
///   (the nearest crossing; the nearest polyline vertex along the chord if none).
/// * Iteration: Levenberg–Marquardt, `(JᵀJ + λ·diag(JᵀJ)) δ = −Jᵀr` with the exact Jacobian of
///   §1.13 restricted to the offset columns. A step is accepted only if it lowers `½|r|²`
///   (a trial where the spline map fails counts as no decrease); then `λ ← λ/10`, else
///   `λ ← 10λ`, so the iteration cannot diverge. Stopping rules: see [`FitOptions::tolerance`].
///
/// The residuals reported in [`DesignFit`] are absolute and unweighted.
pub fn fit_design(flat: &FlatDesign, options: &FitOptions) -> Result<DesignFit, FitError> {
    fit_design_from(flat, options, InitialGuess::RestPolylines)
}

/// Where the iteration starts (the zero start exists for the tests of the damping).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum InitialGuess {
    RestPolylines,
    #[cfg_attr(not(test), allow(dead_code))]
    Zero,
}

fn fit_design_from(
    flat: &FlatDesign,
    options: &FitOptions,
    guess: InitialGuess,
) -> Result<DesignFit, FitError> {
    options.validate()?;
    let s_div = options.spline.subdivision;
    if flat.subdivision != s_div {
        return Err(FitError::Subdivision {
            stored: flat.subdivision,
            requested: s_div,
        });
    }
    check_segments(flat, s_div)?;
    if flat.joint_positions.len() != flat.num_joints {
        return Err(FitError::JointCount {
            given: flat.joint_positions.len(),
            num_joints: flat.num_joints,
        });
    }
    let chains = flat.rod_chains()?;
    let n_cp = options.interior_control_points;
    let network = CurveNetwork {
        num_joints: flat.num_joints,
        curves: chains
            .iter()
            .map(|c| NetworkCurve {
                joints: c.joints.clone(),
                family: c.family,
                interior_control_points: vec![n_cp; c.segments.len()],
            })
            .collect(),
    };
    let segment_map: Vec<(usize, bool)> = chains
        .iter()
        .flat_map(|c| c.segments.iter().copied())
        .collect();
    debug_assert_eq!(segment_map.len(), flat.segments.len());

    let joints = joint_positions(flat, options.joints);
    let nj = flat.num_joints;
    let mut q: Vec<f64> = joints.iter().flat_map(|p| [p[0], p[1]]).collect();
    q.resize(2 * nj + n_cp * segment_map.len(), 0.0);
    // Validates the network (families, crossings) and the chords before any work.
    let mut design = PlanarDesign::new(network, q)?;
    if guess == InitialGuess::RestPolylines {
        let initial = initial_offsets(flat, &design, &segment_map, n_cp);
        design.q[2 * nj..].copy_from_slice(&initial);
    }

    // The stored rest state in the design's segment order (MATH.md §1.10).
    let mut target = Vec::with_capacity(segment_map.len() * s_div);
    for &(s, reversed) in &segment_map {
        let k = &flat.segments[s].rest_kappa;
        if reversed {
            target.extend(k.iter().rev().map(|v| -v));
        } else {
            target.extend_from_slice(k);
        }
    }
    target.extend(
        segment_map
            .iter()
            .map(|&(s, _)| flat.segments[s].rest_length),
    );
    let num_kappa = segment_map.len() * (s_div - 1);
    let kappa_scale = target[..num_kappa]
        .iter()
        .fold(0.0, |m: f64, v| m.max(v.abs()));
    let length_scale = target[num_kappa..].iter().sum::<f64>() / segment_map.len() as f64;

    let map = SplineMap::for_design(&design, options.spline)?;
    let p0 = map.p(&design.q)?;
    let (initial_kappa_max_abs, _) = max_and_rms(&p0[..num_kappa], &target[..num_kappa]);
    let (initial_length_max_abs, _) = max_and_rms(&p0[num_kappa..], &target[num_kappa..]);

    let weights: Vec<f64> = (0..target.len())
        .map(|i| {
            if i < num_kappa {
                length_scale
            } else {
                1.0 / length_scale
            }
        })
        .collect();
    let problem = Problem {
        map: &map,
        target: &target,
        weights: &weights,
        blocks: offset_blocks(&map, &design),
        num_joint_vars: 2 * nj,
    };
    let outcome = problem.solve(design.q.clone(), p0, options)?;
    design.q = outcome.q;

    let (kappa_max_abs, kappa_rms) = max_and_rms(&outcome.p[..num_kappa], &target[..num_kappa]);
    let (length_max_abs, length_rms) = max_and_rms(&outcome.p[num_kappa..], &target[num_kappa..]);
    Ok(DesignFit {
        design,
        segment_map,
        iterations: outcome.iterations,
        converged: outcome.stop.converged(),
        stop: outcome.stop,
        kappa_max_abs,
        kappa_rms,
        length_max_abs,
        length_rms,
        kappa_scale,
        length_scale,
        initial_kappa_max_abs,
        initial_length_max_abs,
    })
}

/// Per-segment data must match `S` (S − 1 curvatures, S + 1 polyline points) and be finite,
/// with positive lengths.
fn check_segments(flat: &FlatDesign, s_div: usize) -> Result<(), FitError> {
    if flat.segments.is_empty() {
        return Err(FlatDesignError::NoSegments.into());
    }
    for (s, seg) in flat.segments.iter().enumerate() {
        for (what, got, expected) in [
            ("rest_kappa", seg.rest_kappa.len(), s_div - 1),
            ("rest_polyline", seg.rest_polyline.len(), s_div + 1),
        ] {
            if got != expected {
                return Err(FitError::SegmentData {
                    segment: s,
                    what,
                    got,
                    expected,
                    subdivision: s_div,
                });
            }
        }
        if !seg.rest_kappa.iter().all(|v| v.is_finite()) {
            return Err(FitError::NonFinite {
                segment: s,
                what: "rest_kappa",
            });
        }
        if !seg.rest_polyline.iter().flatten().all(|v| v.is_finite()) {
            return Err(FitError::NonFinite {
                segment: s,
                what: "rest_polyline",
            });
        }
        if !seg.rest_length.is_finite() {
            return Err(FitError::NonFinite {
                segment: s,
                what: "rest_length",
            });
        }
        if seg.rest_length <= 0.0 {
            return Err(FitError::NonPositiveLength {
                segment: s,
                length: seg.rest_length,
            });
        }
    }
    Ok(())
}

/// Joint xy according to `placement` (see [`JointPlacement`]). Segment ends are already checked
/// to name joints in range (by `rod_chains`). A joint no segment touches keeps its stored
/// position (the network validation then rejects it as isolated).
fn joint_positions(flat: &FlatDesign, placement: JointPlacement) -> Vec<[f64; 2]> {
    let stored: Vec<[f64; 2]> = flat.joint_positions.iter().map(|p| [p[0], p[1]]).collect();
    if placement == JointPlacement::Stored {
        return stored;
    }
    // Segment ends per (joint, rod): two ends mean the rod continues through the joint.
    let mut ends: BTreeMap<(usize, usize), usize> = BTreeMap::new();
    for seg in &flat.segments {
        for j in [seg.start_joint, seg.end_joint] {
            *ends.entry((j, seg.rod)).or_default() += 1;
        }
    }
    // Per joint: (sum, count) over continuing rods' ends and over all ends.
    let mut acc = vec![[[0.0f64; 3]; 2]; flat.num_joints];
    for seg in &flat.segments {
        let p = &seg.rest_polyline;
        let n = p.len();
        for (j, a, b) in [(seg.start_joint, 0, 1), (seg.end_joint, n - 2, n - 1)] {
            let mid = [0.5 * (p[a][0] + p[b][0]), 0.5 * (p[a][1] + p[b][1])];
            let continuing = ends[&(j, seg.rod)] >= 2;
            for (slot, take) in acc[j].iter_mut().zip([continuing, true]) {
                if take {
                    slot[0] += mid[0];
                    slot[1] += mid[1];
                    slot[2] += 1.0;
                }
            }
        }
    }
    acc.iter()
        .zip(stored)
        .map(|(a, fallback)| match a.iter().find(|s| s[2] > 0.0) {
            Some(s) => [s[0] / s[2], s[1] / s[2]],
            None => fallback,
        })
        .collect()
}

/// Offsets read off the stored rest polylines (the initial guess of [`fit_design`]), in the
/// order of MATH.md §1.2.
fn initial_offsets(
    flat: &FlatDesign,
    design: &PlanarDesign,
    segment_map: &[(usize, bool)],
    n_cp: usize,
) -> Vec<f64> {
    let mut out = Vec::with_capacity(segment_map.len() * n_cp);
    for (seg, &(s, _)) in design.network.segments().iter().zip(segment_map) {
        let a = design.joint_xy(seg.start_joint);
        let b = design.joint_xy(seg.end_joint);
        let len = (b[0] - a[0]).hypot(b[1] - a[1]);
        let tau = [(b[0] - a[0]) / len, (b[1] - a[1]) / len];
        let nu = [-tau[1], tau[0]];
        let poly: Vec<[f64; 2]> = flat.segments[s]
            .rest_polyline
            .iter()
            .map(|p| [p[0], p[1]])
            .collect();
        for m in 1..=n_cp {
            let lam = m as f64 / (n_cp + 1) as f64;
            let c = [a[0] + lam * (b[0] - a[0]), a[1] + lam * (b[1] - a[1])];
            out.push(normal_crossing(&poly, c, tau, nu));
        }
    }
    out
}

/// Signed distance `t` along `nu` from `c` to the nearest crossing of the line `c + t·nu` with
/// the polyline; without a crossing, the `nu`-component of the vertex nearest to `c` along `tau`.
fn normal_crossing(poly: &[[f64; 2]], c: [f64; 2], tau: [f64; 2], nu: [f64; 2]) -> f64 {
    let cross = |u: [f64; 2], v: [f64; 2]| u[0] * v[1] - u[1] * v[0];
    let mut best: Option<f64> = None;
    for w in poly.windows(2) {
        let e = [w[1][0] - w[0][0], w[1][1] - w[0][1]];
        let d = [w[0][0] - c[0], w[0][1] - c[1]];
        let den = cross(nu, e);
        if den.abs() <= 1e-300 {
            continue;
        }
        // c + t·nu = w0 + u·e  ⇒  t = (d × e)/(nu × e), u = (d × nu)/(nu × e).
        let t = cross(d, e) / den;
        let u = cross(d, nu) / den;
        if (0.0..=1.0).contains(&u) && best.is_none_or(|b| t.abs() < b.abs()) {
            best = Some(t);
        }
    }
    best.unwrap_or_else(|| {
        let along = |p: &[f64; 2]| ((p[0] - c[0]) * tau[0] + (p[1] - c[1]) * tau[1]).abs();
        poly.iter()
            .min_by(|p, r| along(p).total_cmp(&along(r)))
            .map_or(0.0, |p| (p[0] - c[0]) * nu[0] + (p[1] - c[1]) * nu[1])
    })
}

/// max |a − b| and RMS(a − b).
fn max_and_rms(a: &[f64], b: &[f64]) -> (f64, f64) {
    let mut max = 0.0f64;
    let mut sq = 0.0;
    for (x, y) in a.iter().zip(b) {
        let d = x - y;
        max = max.max(d.abs());
        sq += d * d;
    }
    (max, (sq / a.len().max(1) as f64).sqrt())
}

/// The rows of `p` and the offset columns of one curve: one diagonal block of `JᵀJ`.
struct Block {
    rows: Vec<usize>,
    /// Indices into the offset vector `o` (columns `2·nJ + i` of `∂p/∂q`).
    cols: Range<usize>,
}

/// One block per curve with at least one offset.
fn offset_blocks(map: &SplineMap, design: &PlanarDesign) -> Vec<Block> {
    let mut blocks = Vec::new();
    let mut first = 0;
    for (c, curve) in design.network.curves.iter().enumerate() {
        let n: usize = curve.interior_control_points.iter().sum();
        if n > 0 {
            blocks.push(Block {
                rows: map.kappa_rows(c).chain(map.length_rows(c)).collect(),
                cols: first..first + n,
            });
        }
        first += n;
    }
    blocks
}

/// The least-squares problem of [`fit_design`].
struct Problem<'a> {
    map: &'a SplineMap,
    target: &'a [f64],
    weights: &'a [f64],
    blocks: Vec<Block>,
    num_joint_vars: usize,
}

/// End state of [`Problem::solve`].
struct Outcome {
    q: Vec<f64>,
    p: Vec<f64>,
    iterations: usize,
    stop: FitStop,
}

/// Outcome of the inner (damping) loop of one iteration.
enum Attempt {
    /// A step lowered the objective; `small` if it passed the step test.
    Accepted {
        q: Vec<f64>,
        p: Vec<f64>,
        small: bool,
    },
    /// The first step passed the step test but did not lower the objective.
    SmallRejected,
    /// No damping up to `LAMBDA_MAX` lowered the objective.
    Stalled,
}

/// Initial, smallest and largest Levenberg–Marquardt damping.
const LAMBDA_INITIAL: f64 = 1e-3;
const LAMBDA_MIN: f64 = 1e-12;
const LAMBDA_MAX: f64 = 1e16;

impl Problem<'_> {
    /// Weighted residual `W (p − p_stored)`.
    fn residual(&self, p: &[f64]) -> Vec<f64> {
        p.iter()
            .zip(self.target)
            .zip(self.weights)
            .map(|((x, t), w)| w * (x - t))
            .collect()
    }

    /// `½|r|²` at `q`, or `None` when the spline map fails there.
    fn objective_at(&self, q: &[f64]) -> Option<(f64, Vec<f64>)> {
        let p = self.map.p(q).ok()?;
        let f = half_norm2(&self.residual(&p));
        f.is_finite().then_some((f, p))
    }

    /// Levenberg–Marquardt from `q` (whose `p` is `p`), see [`fit_design`].
    fn solve(
        &self,
        mut q: Vec<f64>,
        mut p: Vec<f64>,
        options: &FitOptions,
    ) -> Result<Outcome, FitError> {
        let tol = options.tolerance;
        let nj2 = self.num_joint_vars;
        if self.blocks.is_empty() {
            return Ok(Outcome {
                q,
                p,
                iterations: 0,
                stop: FitStop::NoUnknowns,
            });
        }
        let mut jac = self.map.jacobian_pattern();
        let mut lambda = LAMBDA_INITIAL;
        let mut iterations = 0;
        let stop = loop {
            if half_norm2(&self.residual(&p)) == 0.0 {
                break FitStop::ExactFit;
            }
            if iterations == options.max_iterations {
                break FitStop::MaxIterations;
            }
            // p at this q came from `p()`; the Jacobian pass recomputes it alongside.
            self.map.p_and_jacobian_into(&q, &mut p, &mut jac.values)?;
            let r = self.residual(&p);
            let f = half_norm2(&r);
            let r_norm = (2.0 * f).sqrt();
            let normals = self.normal_equations(&jac, &r, nj2);
            let small_gradient = normals
                .iter()
                .all(|(a, g)| (0..g.len()).all(|i| g[i].abs() <= tol * a[(i, i)].sqrt() * r_norm));
            if small_gradient {
                break FitStop::SmallGradient;
            }
            let o_norm = q[nj2..].iter().map(|v| v * v).sum::<f64>().sqrt();
            // The step test is applied to the first (least damped) step at this iterate: a
            // small step is still taken if it lowers the objective (at a zero-residual solution
            // it is the one that reaches round-off), otherwise the iterate is kept.
            let mut first_attempt = true;
            let attempt = loop {
                let Some(step) = damped_step(&normals, lambda) else {
                    lambda *= 10.0;
                    if lambda > LAMBDA_MAX {
                        break Attempt::Stalled;
                    }
                    continue;
                };
                let step_norm = step.iter().flatten().map(|v| v * v).sum::<f64>().sqrt();
                let small = first_attempt && step_norm <= tol * (o_norm + tol);
                first_attempt = false;
                let mut trial = q.clone();
                for (block, d) in self.blocks.iter().zip(&step) {
                    for (i, v) in block.cols.clone().zip(d.iter()) {
                        trial[nj2 + i] += v;
                    }
                }
                match self.objective_at(&trial) {
                    Some((f_new, p_new)) if f_new < f => {
                        lambda = (lambda * 0.1).max(LAMBDA_MIN);
                        break Attempt::Accepted {
                            q: trial,
                            p: p_new,
                            small,
                        };
                    }
                    _ if small => break Attempt::SmallRejected,
                    _ => {
                        lambda *= 10.0;
                        if lambda > LAMBDA_MAX {
                            break Attempt::Stalled;
                        }
                    }
                }
            };
            match attempt {
                Attempt::Stalled => break FitStop::Stalled,
                Attempt::SmallRejected => break FitStop::SmallStep,
                Attempt::Accepted {
                    q: trial,
                    p: p_new,
                    small,
                } => {
                    q = trial;
                    p = p_new;
                    iterations += 1;
                    if small {
                        break FitStop::SmallStep;
                    }
                }
            }
        };
        Ok(Outcome {
            q,
            p,
            iterations,
            stop,
        })
    }

    /// Per block `(JᵀJ, Jᵀr)` of the weighted residual, from the rows' offset columns.
    fn normal_equations(
        &self,
        jac: &SparseJacobian,
        r: &[f64],
        nj2: usize,
    ) -> Vec<(DMatrix<f64>, DVector<f64>)> {
        self.blocks
            .iter()
            .map(|block| {
                let n = block.cols.len();
                let lo = nj2 + block.cols.start;
                let mut jb = DMatrix::zeros(block.rows.len(), n);
                let mut rb = DVector::zeros(block.rows.len());
                for (i, &row) in block.rows.iter().enumerate() {
                    rb[i] = r[row];
                    let w = self.weights[row];
                    for k in jac.row_ptr[row]..jac.row_ptr[row + 1] {
                        let c = jac.col_idx[k];
                        if (lo..lo + n).contains(&c) {
                            jb[(i, c - lo)] = w * jac.values[k];
                        }
                    }
                }
                (jb.tr_mul(&jb), jb.tr_mul(&rb))
            })
            .collect()
    }
}

/// The Levenberg–Marquardt step per block, `(A + λ·diag(A)) δ = −g`; the diagonal is floored at
/// 10⁻¹² of the block's largest (a column without influence still gets a definite system).
/// `None` if a block is not positive definite (non-finite entries).
fn damped_step(normals: &[(DMatrix<f64>, DVector<f64>)], lambda: f64) -> Option<Vec<Vec<f64>>> {
    normals
        .iter()
        .map(|(a, g)| {
            let n = g.len();
            let dmax = (0..n).map(|i| a[(i, i)]).fold(0.0, f64::max);
            let floor = 1e-12 * dmax + f64::MIN_POSITIVE;
            let mut m = a.clone();
            for i in 0..n {
                m[(i, i)] += lambda * a[(i, i)].max(floor);
            }
            let chol = m.cholesky()?;
            let d = chol.solve(&(-g));
            d.iter()
                .all(|v| v.is_finite())
                .then(|| d.iter().copied().collect())
        })
        .collect()
}

fn half_norm2(r: &[f64]) -> f64 {
    0.5 * r.iter().map(|v| v * v).sum::<f64>()
}
