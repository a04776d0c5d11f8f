//! The equilibrium residual term `E_eq` of the planarisation (docs/design/MATH.md §9.4, §9.7).
//!
//! Every curve (an open list of joints) is one discrete elastic rod (§2) whose vertices are its
//! joints: rest state = the flat polyline `c` lifted to z = 0 (rest lengths, signed rest
//! curvatures, planar rest directors), deformed vertices = the surface joints `X`, and the edge
//! angles `θ*` minimise the rod energy with the positions fixed. With `g = Σ_rods ∂E_rod/∂x` (a
//! force per joint), `ᾱ(X)` the mean quad corner angle and `λ* = (∇ᾱ·g)/|∇ᾱ|²`, the term is
//! `E_eq = (w_eq/(EA)²)·½‖g − λ*∇ᾱ‖²`: it is small when the surface joints are an equilibrium of
//! the rods under a single actuation torque conjugate to the mean opening angle.
//!
//! Model details and choices:
//!
//! * The twisting stiffness of the given material is multiplied by [`TWIST_STIFFNESS_FACTOR`]
//!   inside the term (§9.4, ref); `EA` in the normalisation is the given stretching stiffness.
//! * A curve with only two joints has a single edge and no bending or twisting stencil; it is
//!   modelled as a stretching bar (the DER stretching term alone, no angle).
//! * With a planar rest polyline the rod's rest state is fully described by the rest lengths
//!   `|c_{i+1} − c_i|` and the first rest-curvature components `κ̄1_i = 2 tan(φ_i/2)` of the
//!   signed turning angles `φ_i` (exactly `kb·ẑ` of §2.5 with `d2 = ẑ`): `κ̄2`, the rest twist and
//!   the rest angles are 0, and the energy does not read the rest directors. So a change of `c`
//!   is applied through `ElasticRod::set_rest_params` and differentiated through the analytic
//!   Jacobian of `(ē, κ̄1)` with respect to `c`.
//! * `θ*`: Newton in θ only, with a backtracking line search on the θ-dependent (bending +
//!   twisting) energy and a diagonal shift if the θθ block is not positive definite. It stops
//!   when the Euclidean norm of `∂E/∂θ` of the rod is at most
//!   [`EquilibriumOptions::theta_grad_tol`] (an absolute tolerance in energy units) at a point
//!   whose θθ block has no clearly negative eigenvalue; from a saddle or maximum (a symmetric
//!   start) it steps along the most negative eigenvector first.
//! * A rod that is straight on the surface has a flat θ mode (uniform rotation); its θ minimiser
//!   is not unique and `E_eq` is in general not differentiable there. The value is still
//!   well defined; the gradient uses the pseudo-inverse of the θθ block (a generalised
//!   derivative).
//! * Warm start: every rod keeps its state (angles and the time-parallel source frame) from the
//!   last successful evaluation; a new evaluation transports that frame to the new tangents
//!   (§2.3) and starts Newton from the old angles. The minimiser's material frame is a property of
//!   the geometry, not of the reference frame used to parametrise it, so the value and gradient
//!   depend on the warm start only through the stopping tolerance (as long as the same local
//!   minimum is found). If a tangent turned by nearly π since the last evaluation (where the
//!   transport is singular) the rod restarts from a space-parallel frame with θ = 0.
//! * Gradient (§9.7): `λ*` is held fixed (envelope: `∂E_eq/∂λ = 0` at `λ*`). `g` is the gradient
//!   of the reduced energy `min_θ E`, so per rod, with `H` the source-frame Hessian at `θ*` and
//!   `M = ∂(∇E)/∂p` the mixed derivative in the rest parameters `p`, the adjoint
//!   `H_θθ ζ = H_θx r` gives the weight vector `w = [r; −ζ]`, and then
//!   `dE_eq/dX = s·[Σ_rods (H w)_x − λ*·∇²ᾱ r]` and `dE_eq/dc = s·Σ_rods (∂p/∂c)ᵀ Mᵀ w` with
//!   `s = w_eq/(EA)²`. The corner angle's gradient and Hessian are analytic.
//! * Rods are solved and differentiated in parallel (rayon); contributions are summed in curve
//!   order, so results do not depend on the thread count.

use nalgebra::{Cholesky, DMatrix, DVector, Dyn, SymmetricEigen, Vector3};
use rayon::prelude::*;
use thiserror::Error;

use crate::rod::der::frame::rest_directors;
use crate::rod::der::{DenseSink, DerError, ElasticRod, RodMaterial, Stiffness};
use crate::solve::vector::dot;

pub(super) mod angles;
#[cfg(test)]
use angles::CornerAngle;
use angles::MeanAngle;

type V3 = Vector3<f64>;

/// Factor applied to the material's twisting stiffness inside the term (docs/design/MATH.md §9.4,
/// ref).
pub const TWIST_STIFFNESS_FACTOR: f64 = 10.0;

/// A rod restarts from a fresh space-parallel frame when `1 + t_source·t_new` of some edge falls
/// below this (the tangent turned by more than ≈ 177° since the last evaluation), because the
/// time-parallel transport degenerates there.
const TURN_RESET_EPS: f64 = 1e-3;

/// A flat interior corner with `1 + cos φ` below this is folded back onto itself: its rest
/// curvature `2 tan(φ/2)` is unbounded.
const FOLD_EPS: f64 = 1e-12;

/// A quad corner with `sin α` below this is degenerate (α ≈ 0 or π, where the unsigned angle is
/// not differentiable).
const CORNER_EPS: f64 = 1e-12;

/// A converged θ point is accepted as a minimum if the smallest θθ eigenvalue is at least
/// `−NEGATIVE_CURVATURE_TOL` times the largest magnitude.
const NEGATIVE_CURVATURE_TOL: f64 = 1e-8;

/// θθ eigenvalues below this fraction of the largest are treated as zero in the adjoint solve:
/// they belong to the uniform-rotation mode of a rod that is straight on the surface, along
/// which the energy is flat and the adjoint right-hand side vanishes (see `pseudo_solve`).
const PSEUDO_INVERSE_CUT: f64 = 1e-12;

/// Armijo constant of the θ line search.
const ARMIJO: f64 = 1e-4;

/// Relative slack of the line-search energy test: near convergence the energy decrease of a
/// Newton step is far below the rounding error of the energy sum, and such steps must not be
/// rejected.
const ROUNDOFF_SLACK: f64 = 1e-13;

/// Step halvings per line search before the θ solve is declared stalled.
const MAX_BACKTRACKS: usize = 40;

/// Options of the inner θ solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EquilibriumOptions {
    /// Stop when `‖∂E_rod/∂θ‖₂ ≤ theta_grad_tol` for the rod (absolute, energy units).
    pub theta_grad_tol: f64,
    /// Newton iterations per rod and evaluation before the solve is reported as failed.
    pub theta_max_iterations: usize,
}

impl Default for EquilibriumOptions {
    /// MATH §9.4: at most 50 iterations, gradient tolerance 10⁻⁷.
    fn default() -> Self {
        EquilibriumOptions {
            theta_grad_tol: 1e-7,
            theta_max_iterations: 50,
        }
    }
}

/// Result of one evaluation of `E_eq`.
#[derive(Debug, Clone, PartialEq)]
pub struct EquilibriumValue {
    /// `E_eq = (w_eq/(EA)²)·½‖r‖²`.
    pub value: f64,
    /// `‖r‖` (force units).
    pub residual_norm: f64,
    /// The optimal torque `λ* = (∇ᾱ·g)/|∇ᾱ|²`.
    pub lambda: f64,
    /// The mean quad corner angle `ᾱ(X)` (radians).
    pub mean_angle: f64,
    /// The residual force `r = g − λ*∇ᾱ`, 3 values per joint.
    pub residual: Vec<f64>,
    /// `dE_eq/dX`, 3 values per joint (empty unless a gradient was requested).
    pub grad_surface: Vec<f64>,
    /// `dE_eq/dc`, 2 values per joint (empty unless a gradient was requested).
    pub grad_flat: Vec<f64>,
    /// The largest number of Newton iterations any rod needed in this evaluation.
    pub theta_iterations: usize,
}

/// Why the term cannot be built or evaluated. `what` names the input (`"curve"`/`"quad"`,
/// `"flat"`/`"surface"`); `curve`, `quad` index the lists given to [`EquilibriumTerm::new`],
/// `edge` and `vertex` count within the curve.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum EquilibriumError {
    /// A curve or quad names a joint that does not exist.
    #[error("{what} {index} names joint {joint}, but there are only {num_joints} joints")]
    JointIndex {
        what: &'static str,
        index: usize,
        joint: usize,
        num_joints: usize,
    },
    /// A curve has fewer than two joints.
    #[error("curve {curve} has {len} joints; at least 2 are needed")]
    CurveTooShort { curve: usize, len: usize },
    /// A curve visits the same joint twice in a row, or a quad repeats a corner.
    #[error("{what} {index} repeats joint {joint}")]
    RepeatedJoint {
        what: &'static str,
        index: usize,
        joint: usize,
    },
    /// The mean corner angle needs at least one quad.
    #[error("the equilibrium term needs at least one quad")]
    NoQuads,
    /// A parameter is out of range.
    #[error("invalid parameter {name}: {reason}")]
    InvalidParameter { name: &'static str, reason: String },
    /// A position array has the wrong length.
    #[error("{what}: expected {expected} joints, got {got}")]
    Length {
        what: &'static str,
        expected: usize,
        got: usize,
    },
    /// An input position is NaN or infinite.
    #[error("non-finite {what} position of joint {joint}")]
    NonFinite { what: &'static str, joint: usize },
    /// An edge of a curve has zero length in the flat layout or on the surface.
    #[error("edge {edge} of curve {curve} has zero length in the {what} positions")]
    DegenerateEdge {
        what: &'static str,
        curve: usize,
        edge: usize,
    },
    /// The flat polyline folds back onto itself at an interior joint (turning angle ≈ π).
    #[error("curve {curve} folds back at its vertex {vertex} in the flat layout")]
    FoldedFlatCurve { curve: usize, vertex: usize },
    /// A quad corner angle is 0 or π on the surface, where it is not differentiable.
    #[error("quad {quad} has a degenerate corner angle (0 or π) on the surface")]
    DegenerateCorner { quad: usize },
    /// The θ solve of a rod did not reach the tolerance.
    #[error(
        "θ solve of curve {curve} failed after {iterations} iterations (|∂E/∂θ| = {grad_norm:e})"
    )]
    ThetaNotConverged {
        curve: usize,
        iterations: usize,
        grad_norm: f64,
    },
    /// The θ solve stopped at a stationary point with negative curvature from which no descent
    /// was found (or no iterations were left to look for one).
    #[error("θ solve of curve {curve} ended at a stationary point that is not a minimum")]
    ThetaNotMinimum { curve: usize },
    /// Unexpected error of the rod layer.
    #[error("rod layer: {0}")]
    Rod(#[from] DerError),
}

fn invalid(name: &'static str, reason: impl Into<String>) -> EquilibriumError {
    EquilibriumError::InvalidParameter {
        name,
        reason: reason.into(),
    }
}

/// The equilibrium term of the planarisation with the warm-start state of its rods.
#[derive(Debug, Clone)]
pub struct EquilibriumTerm {
    num_joints: usize,
    curves: Vec<Vec<usize>>,
    quads: Vec<[usize; 4]>,
    /// The material as given (its `stretch` is the `EA` of the normalisation).
    material: RodMaterial,
    /// The material the rods use: twisting stiffness × [`TWIST_STIFFNESS_FACTOR`].
    rod_material: RodMaterial,
    weight: f64,
    options: EquilibriumOptions,
    /// One slot per curve: `None` for two-joint curves (bars) and before the first evaluation;
    /// otherwise the rod of the last successful evaluation (the warm start).
    rods: Vec<Option<ElasticRod>>,
}

impl EquilibriumTerm {
    /// Validates the topology and parameters. `curves` are open joint lists (≥ 2 joints each),
    /// `quads` are `[corner 1, its A-neighbour, the opposite corner, its B-neighbour]` (MATH §9.3),
    /// `material` the rod material (its twisting stiffness is multiplied by 10 inside the term).
    pub fn new(
        num_joints: usize,
        curves: Vec<Vec<usize>>,
        quads: Vec<[usize; 4]>,
        material: RodMaterial,
        weight: f64,
        options: EquilibriumOptions,
    ) -> Result<Self, EquilibriumError> {
        for (ci, curve) in curves.iter().enumerate() {
            if curve.len() < 2 {
                return Err(EquilibriumError::CurveTooShort {
                    curve: ci,
                    len: curve.len(),
                });
            }
            for (k, &j) in curve.iter().enumerate() {
                if j >= num_joints {
                    return Err(EquilibriumError::JointIndex {
                        what: "curve",
                        index: ci,
                        joint: j,
                        num_joints,
                    });
                }
                if k > 0 && curve[k - 1] == j {
                    return Err(EquilibriumError::RepeatedJoint {
                        what: "curve",
                        index: ci,
                        joint: j,
                    });
                }
            }
        }
        if quads.is_empty() {
            return Err(EquilibriumError::NoQuads);
        }
        for (qi, quad) in quads.iter().enumerate() {
            if let Some(&j) = quad.iter().find(|&&j| j >= num_joints) {
                return Err(EquilibriumError::JointIndex {
                    what: "quad",
                    index: qi,
                    joint: j,
                    num_joints,
                });
            }
            if let Some(joint) =
                (1..4).find_map(|b| quad[..b].contains(&quad[b]).then_some(quad[b]))
            {
                return Err(EquilibriumError::RepeatedJoint {
                    what: "quad",
                    index: qi,
                    joint,
                });
            }
        }
        let stiffnesses = [material.bend[0], material.bend[1], material.twist];
        let stiffnesses_ok = stiffnesses.iter().all(|v| *v >= 0.0 && v.is_finite());
        if !(material.stretch > 0.0 && material.stretch.is_finite() && stiffnesses_ok) {
            return Err(invalid(
                "material",
                format!("{material:?}: need EA > 0 and finite bending/twisting stiffnesses ≥ 0"),
            ));
        }
        if !(weight >= 0.0 && weight.is_finite()) {
            return Err(invalid("weight", format!("{weight} is not finite and ≥ 0")));
        }
        check_options(&options)?;
        let rod_material = RodMaterial {
            twist: material.twist * TWIST_STIFFNESS_FACTOR,
            ..material
        };
        let rods = vec![None; curves.len()];
        Ok(EquilibriumTerm {
            num_joints,
            curves,
            quads,
            material,
            rod_material,
            weight,
            options,
            rods,
        })
    }

    /// Number of joints.
    pub fn num_joints(&self) -> usize {
        self.num_joints
    }

    /// The curves (joint lists).
    pub fn curves(&self) -> &[Vec<usize>] {
        &self.curves
    }

    /// The quads `[corner 1, A-neighbour, opposite, B-neighbour]`.
    pub fn quads(&self) -> &[[usize; 4]] {
        &self.quads
    }

    /// The material as given (before the twisting factor).
    pub fn material(&self) -> RodMaterial {
        self.material
    }

    /// The weight `w_eq`.
    pub fn weight(&self) -> f64 {
        self.weight
    }

    /// The θ-solve options.
    pub fn options(&self) -> EquilibriumOptions {
        self.options
    }

    /// Replace the θ-solve options.
    pub fn set_options(&mut self, options: EquilibriumOptions) -> Result<(), EquilibriumError> {
        check_options(&options)?;
        self.options = options;
        Ok(())
    }

    /// Forget the warm start: the next evaluation starts every rod from its rest frame, θ = 0.
    pub fn reset_warm_start(&mut self) {
        self.rods.iter_mut().for_each(|r| *r = None);
    }

    /// Evaluates `E_eq` at flat joints `flat` (nJ) and surface joints `surface` (nJ), with
    /// `dE_eq/dX` and `dE_eq/dc` if `with_gradient`. On success the rods' solved angles become
    /// the warm start of the next evaluation; on failure the warm start is left unchanged.
    pub fn evaluate(
        &mut self,
        flat: &[[f64; 2]],
        surface: &[[f64; 3]],
        with_gradient: bool,
    ) -> Result<EquilibriumValue, EquilibriumError> {
        let nj = self.num_joints;
        for (what, got) in [("flat", flat.len()), ("surface", surface.len())] {
            if got != nj {
                return Err(EquilibriumError::Length {
                    what,
                    expected: nj,
                    got,
                });
            }
        }
        let non_finite = |p: &[f64]| !p.iter().all(|v| v.is_finite());
        let bad_flat = flat.iter().position(|p| non_finite(p)).map(|j| ("flat", j));
        let bad_surface = || {
            surface
                .iter()
                .position(|p| non_finite(p))
                .map(|j| ("surface", j))
        };
        if let Some((what, joint)) = bad_flat.or_else(bad_surface) {
            return Err(EquilibriumError::NonFinite { what, joint });
        }

        let flat_geo: Vec<FlatPolyline> = self
            .curves
            .iter()
            .enumerate()
            .map(|(ci, joints)| FlatPolyline::new(ci, joints, flat))
            .collect::<Result<_, _>>()?;

        // Work on copies so that a failed evaluation leaves the warm start untouched.
        let mut rods = self.rods.clone();
        let (material, options) = (self.rod_material, self.options);
        let evals: Vec<RodEval> = rods
            .par_iter_mut()
            .zip(self.curves.par_iter())
            .zip(flat_geo.par_iter())
            .enumerate()
            .map(|(ci, ((slot, joints), geo))| {
                solve_rod(ci, joints, slot, geo, flat, surface, &material, &options)
            })
            .collect::<Result<_, _>>()?;

        // Joint forces g, mean angle and the optimal torque.
        let mut g = vec![0.0; 3 * nj];
        for (joints, ev) in self.curves.iter().zip(&evals) {
            for (k, &j) in joints.iter().enumerate() {
                for q in 0..3 {
                    g[3 * j + q] += ev.grad_x[k][q];
                }
            }
        }
        let mean = MeanAngle::new(&self.quads, surface)?;
        let grad_alpha = mean.gradient(nj);
        let ga2: f64 = grad_alpha.iter().map(|v| v * v).sum();
        let lambda = if ga2 > 0.0 {
            dot(&grad_alpha, &g) / ga2
        } else {
            0.0
        };
        let residual: Vec<f64> = g
            .iter()
            .zip(&grad_alpha)
            .map(|(gi, ai)| gi - lambda * ai)
            .collect();
        let r2 = dot(&residual, &residual);
        let scale = self.weight / (self.material.stretch * self.material.stretch);
        let max_iterations = evals.iter().map(|e| e.iterations).max().unwrap_or(0);

        let (grad_surface, grad_flat) = if with_gradient {
            let parts: Vec<(Vec<V3>, Vec<[f64; 2]>)> = rods
                .par_iter()
                .zip(self.curves.par_iter())
                .zip(evals.par_iter())
                .zip(flat_geo.par_iter())
                .map(|(((rod, joints), ev), geo)| {
                    adjoint_rod(joints, rod.as_ref(), ev, geo, &residual, &material)
                })
                .collect::<Result<_, _>>()?;
            let mut gs = mean.hessian_times(nj, &residual);
            gs.iter_mut().for_each(|v| *v *= -lambda);
            let mut gf = vec![0.0; 2 * nj];
            for (joints, (dx, dc)) in self.curves.iter().zip(&parts) {
                for (k, &j) in joints.iter().enumerate() {
                    for q in 0..3 {
                        gs[3 * j + q] += dx[k][q];
                    }
                    for q in 0..2 {
                        gf[2 * j + q] += dc[k][q];
                    }
                }
            }
            gs.iter_mut().for_each(|v| *v *= scale);
            gf.iter_mut().for_each(|v| *v *= scale);
            (gs, gf)
        } else {
            (Vec::new(), Vec::new())
        };

        self.rods = rods;
        Ok(EquilibriumValue {
            value: scale * 0.5 * r2,
            residual_norm: r2.sqrt(),
            lambda,
            mean_angle: mean.value,
            residual,
            grad_surface,
            grad_flat,
            theta_iterations: max_iterations,
        })
    }
}

fn check_options(options: &EquilibriumOptions) -> Result<(), EquilibriumError> {
    if !(options.theta_grad_tol > 0.0 && options.theta_grad_tol.is_finite()) {
        return Err(invalid(
            "theta_grad_tol",
            format!("{} is not positive and finite", options.theta_grad_tol),
        ));
    }
    Ok(())
}

fn surface_point(surface: &[[f64; 3]], j: usize) -> V3 {
    V3::new(surface[j][0], surface[j][1], surface[j][2])
}

/// The flat polyline of one curve and its rest parameters `p = [ē_0..ē_{ne−1}, κ̄1_1..κ̄1_{nv−2}]`
/// (the layout of `ElasticRod::rest_params`).
#[derive(Debug, Clone)]
struct FlatPolyline {
    /// Rest lengths `ē_j = |c_{j+1} − c_j|`.
    len: Vec<f64>,
    /// Unit edge directions.
    tan: Vec<[f64; 2]>,
    /// Rest curvatures `κ̄1_i = 2 tan(φ_i/2) = 2 (t_a × t_b)/(1 + t_a·t_b)` of the interior
    /// vertices `i = 1..nv−2` (entry `i − 1`), with `φ_i` the signed (counter-clockwise) turning
    /// angle. This is `kb_i·ẑ` of MATH §2.5, the value `ElasticRod::new` builds with `d2 = ẑ`.
    kappa: Vec<f64>,
}

impl FlatPolyline {
    fn new(curve: usize, joints: &[usize], flat: &[[f64; 2]]) -> Result<Self, EquilibriumError> {
        let ne = joints.len() - 1;
        let mut len = Vec::with_capacity(ne);
        let mut tan = Vec::with_capacity(ne);
        for e in 0..ne {
            let (p, q) = (flat[joints[e]], flat[joints[e + 1]]);
            let d = [q[0] - p[0], q[1] - p[1]];
            let l = d[0].hypot(d[1]);
            if l <= 0.0 {
                return Err(EquilibriumError::DegenerateEdge {
                    what: "flat",
                    curve,
                    edge: e,
                });
            }
            len.push(l);
            tan.push([d[0] / l, d[1] / l]);
        }
        let mut kappa = Vec::with_capacity(ne.saturating_sub(1));
        for i in 1..ne {
            let (a, b) = (tan[i - 1], tan[i]);
            let cross = a[0] * b[1] - a[1] * b[0];
            let chi = 1.0 + a[0] * b[0] + a[1] * b[1];
            if chi < FOLD_EPS {
                return Err(EquilibriumError::FoldedFlatCurve { curve, vertex: i });
            }
            kappa.push(2.0 * cross / chi);
        }
        Ok(FlatPolyline { len, tan, kappa })
    }

    fn rest_params(&self) -> Vec<f64> {
        let mut p = self.len.clone();
        p.extend_from_slice(&self.kappa);
        p
    }

    /// Pulls a rest-parameter gradient `pbar = ∂F/∂p` back to the curve's vertices:
    /// `out[k] = ∂F/∂c_k` (overwritten, one 2-vector per vertex).
    ///
    /// `∂ē_j/∂c_{j+1} = t_j = −∂ē_j/∂c_j`; with `perp(t) = (−t_y, t_x)` the turning angle has
    /// `∂φ_i/∂c_{i−1} = perp(t_a)/ē_a`, `∂φ_i/∂c_{i+1} = perp(t_b)/ē_b`, `∂φ_i/∂c_i` minus their
    /// sum, and `dκ̄/dφ = 1 + tan²(φ/2) = 1 + κ̄²/4`.
    fn pull_back(&self, pbar: &[f64], out: &mut [[f64; 2]]) {
        let ne = self.len.len();
        out.iter_mut().for_each(|v| *v = [0.0; 2]);
        for e in 0..ne {
            let t = self.tan[e];
            for q in 0..2 {
                out[e + 1][q] += pbar[e] * t[q];
                out[e][q] -= pbar[e] * t[q];
            }
        }
        for i in 1..ne {
            let k = self.kappa[i - 1];
            let w = pbar[ne + i - 1] * (1.0 + 0.25 * k * k);
            let (ta, tb) = (self.tan[i - 1], self.tan[i]);
            let na = [-ta[1] / self.len[i - 1], ta[0] / self.len[i - 1]];
            let nb = [-tb[1] / self.len[i], tb[0] / self.len[i]];
            for q in 0..2 {
                out[i - 1][q] += w * na[q];
                out[i + 1][q] += w * nb[q];
                out[i][q] -= w * (na[q] + nb[q]);
            }
        }
    }
}

/// The solved state of one rod: its joint forces and the derivatives the gradient needs.
struct RodEval {
    /// `∂E/∂x` per vertex at `θ*`.
    grad_x: Vec<V3>,
    /// Dense Hessian in the stand-alone DOF order (6 × 6 positions only for a bar), exact at the
    /// source frame, which is the solved state.
    hessian: DMatrix<f64>,
    kind: Kind,
    iterations: usize,
}

/// What the adjoint of a rod needs besides its Hessian.
enum Kind {
    /// A rod with angles: the eigen-decomposition of its θθ block at `θ*`.
    Rod {
        theta_eigen: SymmetricEigen<f64, Dyn>,
    },
    /// A two-joint bar: its surface edge vector `x_1 − x_0`.
    Bar { edge: V3 },
}

/// Stretching-bar stiffness block `k[(1/ē − 1/l)(I − t tᵀ) + (1/ē) t tᵀ]` (MATH §2.8).
fn bar_block(k: f64, rest: f64, l: f64, t: &V3) -> nalgebra::Matrix3<f64> {
    let tt = t * t.transpose();
    let id = nalgebra::Matrix3::identity();
    ((id - tt) * (1.0 / rest - 1.0 / l) + tt * (1.0 / rest)) * k
}

#[allow(clippy::too_many_arguments)]
fn solve_rod(
    curve: usize,
    joints: &[usize],
    slot: &mut Option<ElasticRod>,
    geo: &FlatPolyline,
    flat: &[[f64; 2]],
    surface: &[[f64; 3]],
    material: &RodMaterial,
    options: &EquilibriumOptions,
) -> Result<RodEval, EquilibriumError> {
    let x: Vec<V3> = joints.iter().map(|&j| surface_point(surface, j)).collect();
    let ne = joints.len() - 1;
    let mut tangents = Vec::with_capacity(ne);
    for e in 0..ne {
        let d = x[e + 1] - x[e];
        let l = d.norm();
        if l <= 0.0 {
            return Err(EquilibriumError::DegenerateEdge {
                what: "surface",
                curve,
                edge: e,
            });
        }
        tangents.push(d / l);
    }

    if ne == 1 {
        // A bar: E = ½ k (l/ē − 1)² ē, ∂E/∂x_1 = k (l/ē − 1) t = −∂E/∂x_0.
        let (k, rest, l) = (material.stretch, geo.len[0], (x[1] - x[0]).norm());
        let t = tangents[0];
        let f = t * (k * (l / rest - 1.0));
        let b = bar_block(k, rest, l, &t);
        let mut h = DMatrix::zeros(6, 6);
        for (r, c, sign) in [(0, 0, 1.0), (0, 3, -1.0), (3, 0, -1.0), (3, 3, 1.0)] {
            h.view_mut((r, c), (3, 3)).copy_from(&(b * sign));
        }
        return Ok(RodEval {
            grad_x: vec![-f, f],
            hessian: h,
            kind: Kind::Bar { edge: x[1] - x[0] },
            iterations: 0,
        });
    }

    let rod = match slot {
        Some(rod) => rod,
        None => {
            let rest: Vec<V3> = joints
                .iter()
                .map(|&j| V3::new(flat[j][0], flat[j][1], 0.0))
                .collect();
            slot.insert(ElasticRod::new(&rest, Stiffness::Homogeneous(*material))?)
        }
    };
    rod.set_rest_params(&geo.rest_params())?;

    // Warm start (module docs): transport the last source frame to the new tangents unless a
    // tangent turned by nearly π, in which case start afresh from a space-parallel frame.
    let turned = rod
        .source_frame()
        .0
        .iter()
        .zip(&tangents)
        .any(|(ts, t)| 1.0 + ts.dot(t) < TURN_RESET_EPS);
    if turned {
        let zeros = vec![0.0; ne];
        rod.set_state(&x, &zeros)?;
        // The edges are non-degenerate and finite, so the directors exist.
        let (us, vs) = rest_directors(&x).ok_or(DerError::DegenerateRestEdge(0))?;
        rod.set_source_frame(&tangents, &us, &vs, &zeros, &vec![0.0; ne + 1])?;
    } else {
        let theta = rod.thetas().to_vec();
        rod.set_state(&x, &theta)?;
    }
    let ThetaSolution {
        iterations,
        grad,
        hessian,
        theta_eigen,
    } = solve_theta(rod, curve, &x, options)?;

    let nv = ne + 1;
    let n = rod.num_dofs();
    let grad_x = (0..nv)
        .map(|k| V3::new(grad[3 * k], grad[3 * k + 1], grad[3 * k + 2]))
        .collect();
    Ok(RodEval {
        grad_x,
        hessian: DMatrix::from_row_slice(n, n, &hessian.data),
        kind: Kind::Rod { theta_eigen },
        iterations,
    })
}

/// A converged θ solve: the gradient and source-frame Hessian at `θ*` and the
/// eigen-decomposition of the θθ block.
struct ThetaSolution {
    iterations: usize,
    grad: Vec<f64>,
    hessian: DenseSink,
    theta_eigen: SymmetricEigen<f64, Dyn>,
}

/// Newton in θ with the positions `x` fixed (module docs).
///
/// A stationary point with a clearly negative θθ eigenvalue is a saddle or maximum; it occurs
/// when the start is symmetric (e.g. a rod that is straight in the flat layout and bends in
/// its stiff direction on the surface, where `∂E/∂θ = 0` at θ = 0 by symmetry). The solve then
/// steps along the most negative eigenvector until the energy drops and continues.
fn solve_theta(
    rod: &mut ElasticRod,
    curve: usize,
    x: &[V3],
    options: &EquilibriumOptions,
) -> Result<ThetaSolution, EquilibriumError> {
    let nv = rod.num_vertices();
    let ne = rod.num_edges();
    let n = rod.num_dofs();
    let mut grad = vec![0.0; n];
    let mut iterations = 0;
    loop {
        // The positions do not move, so this only makes the Hessian's position blocks exact
        // (MATH §2.10 rule 1); the θ problem itself is unchanged by it.
        rod.update_source_frame();
        let mut sink = DenseSink::new(n);
        rod.energy_gradient_hessian(&mut grad, &mut sink)?;
        let gt = DVector::from_column_slice(&grad[3 * nv..]);
        let gnorm = gt.norm();
        let htt = DMatrix::from_fn(ne, ne, |a, b| sink.get(3 * nv + a, 3 * nv + b));
        let fail = EquilibriumError::ThetaNotConverged {
            curve,
            iterations,
            grad_norm: gnorm,
        };
        let step = if gnorm <= options.theta_grad_tol {
            let eigen = SymmetricEigen::new(htt);
            let (lo, idx) =
                eigen
                    .eigenvalues
                    .iter()
                    .enumerate()
                    .fold(
                        (f64::INFINITY, 0),
                        |m, (i, &v)| if v < m.0 { (v, i) } else { m },
                    );
            let big = eigen.eigenvalues.amax();
            if lo >= -NEGATIVE_CURVATURE_TOL * big {
                return Ok(ThetaSolution {
                    iterations,
                    grad,
                    hessian: sink,
                    theta_eigen: eigen,
                });
            }
            if iterations >= options.theta_max_iterations {
                return Err(EquilibriumError::ThetaNotMinimum { curve });
            }
            let v = eigen.eigenvectors.column(idx).into_owned();
            // Unit step (a rotation of order one radian) along the descending sign.
            if gt.dot(&v) > 0.0 {
                -v
            } else {
                v
            }
        } else {
            if iterations >= options.theta_max_iterations || !gnorm.is_finite() {
                return Err(fail);
            }
            newton_step(htt, &gt).ok_or_else(|| fail.clone())?
        };
        let escape = gnorm <= options.theta_grad_tol;
        let slope = gt.dot(&step);
        let theta0 = rod.thetas().to_vec();
        let e0 = rod.energy_bend() + rod.energy_twist();
        let mut alpha = 1.0;
        let mut accepted = false;
        for _ in 0..MAX_BACKTRACKS {
            let trial: Vec<f64> = theta0
                .iter()
                .zip(step.iter())
                .map(|(t, s)| t + alpha * s)
                .collect();
            rod.set_state(x, &trial)?;
            let e = rod.energy_bend() + rod.energy_twist();
            // An escape step must decrease the energy for real; a Newton step may stay within
            // rounding of it (see `ROUNDOFF_SLACK`).
            let ok = if escape {
                e < e0 - ROUNDOFF_SLACK * e0.abs()
            } else {
                e <= e0 + ARMIJO * alpha * slope + ROUNDOFF_SLACK * e0.abs()
            };
            if ok {
                accepted = true;
                break;
            }
            alpha *= 0.5;
        }
        if !accepted {
            rod.set_state(x, &theta0)?;
            return Err(if escape {
                EquilibriumError::ThetaNotMinimum { curve }
            } else {
                fail
            });
        }
        iterations += 1;
    }
}

/// `H⁺ b` from an eigen-decomposition, dropping eigenvalues below [`PSEUDO_INVERSE_CUT`] of the
/// largest. For a positive definite `H` (every rod that is curved on the surface) this is
/// `H⁻¹ b`. A rod that is straight on the surface has a flat uniform-rotation mode; there the
/// θ minimiser is not unique, `E_eq` is not differentiable in general (the minimising frame
/// depends on the direction in which the rod starts to bend), and the value returned is the
/// minimum-norm adjoint, a generalised derivative.
fn pseudo_solve(eigen: &SymmetricEigen<f64, Dyn>, b: &DVector<f64>) -> DVector<f64> {
    let big = eigen.eigenvalues.amax();
    let mut out = DVector::zeros(b.len());
    for (i, &lam) in eigen.eigenvalues.iter().enumerate() {
        if lam > PSEUDO_INVERSE_CUT * big {
            let v = eigen.eigenvectors.column(i);
            out += v * (v.dot(b) / lam);
        }
    }
    out
}

/// Newton direction `−(H + μI)⁻¹ g` with the smallest shift `μ ∈ {0, 10⁻¹⁰·s, 10⁻⁹·s, …}` (`s` the
/// largest diagonal magnitude) that makes the matrix positive definite, so that the direction
/// is one of descent away from minima.
fn newton_step(mut h: DMatrix<f64>, g: &DVector<f64>) -> Option<DVector<f64>> {
    let n = h.nrows();
    let s = (0..n)
        .map(|i| h[(i, i)].abs())
        .fold(0.0, f64::max)
        .max(1e-300);
    let mut shift = 0.0;
    for _ in 0..30 {
        if let Some(ch) = Cholesky::new(h.clone()) {
            return Some(-ch.solve(g));
        }
        let next = if shift == 0.0 {
            1e-10 * s
        } else {
            10.0 * shift
        };
        for i in 0..n {
            h[(i, i)] += next - shift;
        }
        shift = next;
    }
    None
}

/// The gradient contribution of one rod (module docs): per vertex `(H w)_x` and the flat
/// gradient `(∂p/∂c)ᵀ Mᵀ w` with `w = [r; −ζ]`, `H_θθ ζ = H_θx r` (unscaled).
fn adjoint_rod(
    joints: &[usize],
    rod: Option<&ElasticRod>,
    ev: &RodEval,
    geo: &FlatPolyline,
    residual: &[f64],
    material: &RodMaterial,
) -> Result<(Vec<V3>, Vec<[f64; 2]>), EquilibriumError> {
    let nv = joints.len();
    let nx = 3 * nv;
    let mut r = DVector::zeros(nx);
    for (k, &j) in joints.iter().enumerate() {
        for q in 0..3 {
            r[3 * k + q] = residual[3 * j + q];
        }
    }
    let mut dc = vec![[0.0; 2]; nv];
    let (hw, pbar) = match &ev.kind {
        Kind::Rod { theta_eigen } => {
            // `solve_rod` creates the rod of every curve with three or more joints.
            let rod = rod.ok_or(DerError::TooFewVertices(nv))?;
            let h = &ev.hessian;
            let rhs = h.view((nx, 0), (nv - 1, nx)) * &r;
            let zeta = pseudo_solve(theta_eigen, &rhs);
            let mut w = DVector::zeros(h.nrows());
            w.rows_mut(0, nx).copy_from(&r);
            w.rows_mut(nx, nv - 1).copy_from(&(-zeta));
            let hw = h * &w;
            let mut pbar = vec![0.0; rod.num_rest_params()];
            rod.mixed_vjp(w.as_slice(), &mut pbar)?;
            (hw, pbar)
        }
        Kind::Bar { edge } => {
            // Bar: ∂(∂E/∂x_1)/∂ē = −k l/ē² t = −∂(∂E/∂x_0)/∂ē, with l t the surface edge.
            let hw = &ev.hessian * &r;
            let rest = geo.len[0];
            let v = edge * (-material.stretch / (rest * rest));
            let dr = V3::new(r[3] - r[0], r[4] - r[1], r[5] - r[2]);
            (hw, vec![dr.dot(&v)])
        }
    };
    geo.pull_back(&pbar, &mut dc);
    let dx = (0..nv)
        .map(|k| V3::new(hw[3 * k], hw[3 * k + 1], hw[3 * k + 2]))
        .collect();
    Ok((dx, dc))
}

#[cfg(test)]
mod tests;
