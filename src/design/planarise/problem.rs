//! The planarisation as an optimisation problem (docs/design/MATH.md §9): variables
//! `[c ; uv]` (flat joints, then unit surface parameters, 2 per joint each), the objective
//! `E_len + E_α + E_mean + E_eq + E_bnd + E_flat` with the surface joints `X = S(u, v)` and its
//! gradient chained through `S_u`, `S_v`, the flat constraints, and the bounds `uv ∈ [0, 1]`
//! (pinned parameters fixed). It implements [`OptProblem`], so the outer optimiser of the design
//! optimisation drives it.

use nalgebra::Vector3;

use super::constraints::FlatConstraints;
use super::equilibrium::EquilibriumTerm;
use super::init::{surface_joints, InitError, PlanarStart};
use super::terms::{GeometricTerms, GeometricValues};
use crate::geom::bspline::BSplineSurface;
use crate::solve::optimise::{EvalFailure, OptProblem};

/// Values of every term at one point.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PlanarisationValues {
    pub objective: f64,
    pub geometric: GeometricValues,
    /// `E_eq` (0 without the term).
    pub equilibrium: f64,
    /// `‖r‖`, the residual force norm of the surface joints (0 without the term).
    pub residual_force: f64,
}

/// The planarisation problem.
pub struct PlanarisationProblem {
    surface: BSplineSurface,
    geometric: GeometricTerms,
    constraints: FlatConstraints,
    equilibrium: Option<EquilibriumTerm>,
    pinned: Vec<usize>,
    start: Vec<f64>,
    last: Option<(Vec<f64>, PlanarisationValues)>,
    /// Values at the start and at every accepted iterate, in order.
    accepted: Vec<PlanarisationValues>,
}

/// A surface joint and its derivatives in the unit parameters u and v.
type SurfaceSample = ([f64; 3], Vector3<f64>, Vector3<f64>);

/// The surface joints of unit parameters and their derivatives in those parameters.
fn surface_with_derivatives(
    surface: &BSplineSurface,
    uv: &[[f64; 2]],
) -> Option<Vec<SurfaceSample>> {
    let ((u0, u1), (v0, v1)) = surface.domain();
    uv.iter()
        .map(|p| {
            let s = surface
                .evaluate(u0 + p[0] * (u1 - u0), v0 + p[1] * (v1 - v0))
                .ok()?;
            Some((
                [s.point.x, s.point.y, s.point.z],
                s.du * (u1 - u0),
                s.dv * (v1 - v0),
            ))
        })
        .collect()
}

impl PlanarisationProblem {
    /// The problem from its start (which also fixes the targets of `E_flat` and `E_bnd`, the
    /// length scales and the constraints' orientation and area bound). `pinned` joints keep
    /// their surface parameters.
    pub fn new(
        surface: BSplineSurface,
        geometric: GeometricTerms,
        constraints: FlatConstraints,
        equilibrium: Option<EquilibriumTerm>,
        start: &PlanarStart,
        pinned: Vec<usize>,
    ) -> Result<Self, InitError> {
        let nj = start.flat.len();
        if start.uv.len() != nj {
            return Err(InitError::Invalid(format!(
                "{nj} flat joints but {} surface parameters",
                start.uv.len()
            )));
        }
        if let Some(&j) = pinned.iter().find(|&&j| j >= nj) {
            return Err(InitError::Invalid(format!(
                "pinned joint {j} does not exist (there are {nj} joints)"
            )));
        }
        let mut x: Vec<f64> = start.flat.iter().flatten().copied().collect();
        x.extend(start.uv.iter().flatten());
        Ok(PlanarisationProblem {
            surface,
            geometric,
            constraints,
            equilibrium,
            pinned,
            start: x,
            last: None,
            accepted: Vec::new(),
        })
    }

    /// The starting variables `[c ; uv]`.
    pub fn start(&self) -> &[f64] {
        &self.start
    }

    /// Forgets the accepted values and the last evaluation (a new run starts from the start).
    pub fn clear_history(&mut self) {
        self.accepted.clear();
        self.last = None;
    }

    /// Values at the start and at every accepted iterate so far.
    pub fn accepted_values(&self) -> &[PlanarisationValues] {
        &self.accepted
    }

    /// The values of the last successful evaluation.
    pub fn last_values(&self) -> Option<&PlanarisationValues> {
        self.last.as_ref().map(|(_, v)| v)
    }

    fn num_joints(&self) -> usize {
        self.start.len() / 4
    }

    /// Splits `[c ; uv]` into flat joints and unit parameters.
    pub fn split(&self, x: &[f64]) -> (Vec<[f64; 2]>, Vec<[f64; 2]>) {
        let nj = self.num_joints();
        let pairs = |s: &[f64]| s.chunks_exact(2).map(|p| [p[0], p[1]]).collect::<Vec<_>>();
        (pairs(&x[..2 * nj]), pairs(&x[2 * nj..4 * nj]))
    }

    /// The surface joints of the variables `x`.
    pub fn surface_joints(&self, x: &[f64]) -> Option<Vec<[f64; 3]>> {
        let (_, uv) = self.split(x);
        surface_joints(&self.surface, &uv).ok()
    }
}

impl OptProblem for PlanarisationProblem {
    fn num_vars(&self) -> usize {
        self.start.len()
    }

    fn bounds(&self, lower: &mut [f64], upper: &mut [f64]) {
        let nj = self.num_joints();
        for i in 2 * nj..4 * nj {
            lower[i] = 0.0;
            upper[i] = 1.0;
        }
        for &j in &self.pinned {
            for k in 0..2 {
                let i = 2 * nj + 2 * j + k;
                lower[i] = self.start[i];
                upper[i] = self.start[i];
            }
        }
    }

    fn evaluate(&mut self, x: &[f64], grad: &mut [f64]) -> Result<f64, EvalFailure> {
        let nj = self.num_joints();
        let (c, uv) = self.split(x);
        let surface =
            surface_with_derivatives(&self.surface, &uv).ok_or(EvalFailure::OutOfDomain)?;
        let points: Vec<[f64; 3]> = surface.iter().map(|p| p.0).collect();
        let mut grad_x = vec![0.0; 3 * nj];
        let (grad_c, _) = grad.split_at_mut(2 * nj);
        let geometric = self.geometric.evaluate(&c, &points, grad_c, &mut grad_x);
        let mut values = PlanarisationValues {
            geometric,
            ..PlanarisationValues::default()
        };
        if let Some(eq) = &mut self.equilibrium {
            let v = eq
                .evaluate(&c, &points, true)
                .map_err(|_| EvalFailure::InnerSolveFailed)?;
            values.equilibrium = v.value;
            values.residual_force = v.residual_norm;
            for (g, d) in grad_c.iter_mut().zip(&v.grad_flat) {
                *g += d;
            }
            for (g, d) in grad_x.iter_mut().zip(&v.grad_surface) {
                *g += d;
            }
        }
        for (j, (_, du, dv)) in surface.iter().enumerate() {
            let g = Vector3::new(grad_x[3 * j], grad_x[3 * j + 1], grad_x[3 * j + 2]);
            grad[2 * nj + 2 * j] = g.dot(du);
            grad[2 * nj + 2 * j + 1] = g.dot(dv);
        }
        values.objective = values.geometric.total() + values.equilibrium;
        if !values.objective.is_finite() {
            return Err(EvalFailure::NonFinite);
        }
        if self.accepted.is_empty() && x == self.start.as_slice() {
            // The start is accepted by construction (the optimiser calls the hook after steps).
            self.accepted.push(values);
        }
        self.last = Some((x.to_vec(), values));
        Ok(values.objective)
    }

    fn num_constraints(&self) -> usize {
        self.constraints.len()
    }

    fn constraints(
        &mut self,
        x: &[f64],
        values: &mut [f64],
        jacobian: &mut [f64],
    ) -> Result<(), EvalFailure> {
        let nj = self.num_joints();
        let (c, _) = self.split(x);
        // The constraints depend on c only: their Jacobian rows have 2·nJ leading entries.
        let m = self.constraints.len();
        let mut flat_jac = vec![0.0; m * 2 * nj];
        self.constraints.evaluate(&c, values, Some(&mut flat_jac));
        let n = 4 * nj;
        for r in 0..m {
            jacobian[r * n..r * n + 2 * nj]
                .copy_from_slice(&flat_jac[r * 2 * nj..(r + 1) * 2 * nj]);
        }
        Ok(())
    }

    fn accept(&mut self, x: &[f64]) -> bool {
        if let Some((last_x, values)) = &self.last {
            if last_x.as_slice() == x {
                self.accepted.push(*values);
            }
        }
        // The terms keep no state that the hook changes (E_eq's θ warm start does not move
        // its value beyond the θ tolerance).
        false
    }
}
