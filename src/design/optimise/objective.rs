//! The design objective `J` term by term (docs/design/MATH.md §8.2), the flat soft-minimum angle
//! constraint (§8.5) and their adjoint gradients (§8.6), pulled back through `p(q)` (§8.7).
//! [`DesignProblem`](super::DesignProblem) solves the two equilibria and calls these parts in
//! order; the reduction `q = S·r + b` and the bookkeeping stay there.
//!
//! ```text
//! J = γ/E0·E(x_2D) + (1−γ)/E0·E_total(x_3D) + T(x_3D)
//!   + (w_rl/rl0)·Σ_s L_s + (w_κ/rk0²)·R_κ + (w_ip/l0²)·R_ip
//! ```
//!
//! Where every weight of [`ObjectiveWeights`] becomes a term of `J` (and of its gradient):
//!
//! | term | weight | part |
//! |---|---|---|
//! | `(1−γ)/E0·E_total(x_3D)` | `γ = flat_energy` | [`energy_scale`], [`deployed_energy_term`] |
//! | `T(x_3D)` | `w_T = target` | the target [`Attraction`] (see [`target_term`]) |
//! | `(w_κ/rk0²)·R_κ` | `w_κ = curvature` | [`curvature_term`] |
//! | `(w_rl/rl0)·Σ_s L_s` | `w_rl = rest_length` | [`rest_length_term`] |
//! | `(w_ip/l0²)·R_ip` | `w_ip = laplacian` | [`laplacian_scale`], [`LaplacianTerm`] |
//! | `γ/E0·E(x_2D)` | `γ = flat_energy` | [`flat_energy_term`] |
//! | `α_min − ε ≥ 0` | `ε = min_flat_angle`, `s = soft_min_smoothing` | [`flat_angle_constraint`] |
//!
//! The deployed terms reach the rest parameters `p` through the adjoint of the deployed
//! equilibrium ([`deployed_terms`]: §8.6 items 1–3), the flat ones through the envelope theorem
//! (`γ` term) and the adjoint of the flat equilibrium (constraint, §8.6 item 4); [`pull_back_to_q`]
//! applies `(∂p/∂q)ᵀ`, and `R_ip`, a function of `q`, is added after it.

use nalgebra::Vector3;

use super::problem::Normalisation;
use super::settings::ObjectiveWeights;
use super::tracking::TrackedEquilibrium;
use crate::design::regularise::{
    soft_min, ControlPointLaplacian, RegulariserError, RestCurvatureSmoothing,
};
use crate::design::spline_map::SparseJacobian;
use crate::linkage::attraction::Attraction;
use crate::linkage::construct::RestLengthMap;
use crate::linkage::model::Linkage;
use crate::linkage::problem::LinkageProblem;
use crate::solve::optimise::EvalFailure;
use crate::solve::vector::dot;
use crate::solve::{NewtonSolver, Problem};

type V3 = Vector3<f64>;

/// The values of every term of `J` at one design (MATH.md §8.2), and the state it led to.
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ObjectiveTerms {
    /// `J`.
    pub objective: f64,
    /// `(1−γ)/E0 · E_total(x_3D)`.
    pub energy_term: f64,
    /// `T(x_3D)`.
    pub target_term: f64,
    /// `(w_ip/l0²)·R_ip`.
    pub laplacian_term: f64,
    /// `(w_κ/rk0²)·R_κ`.
    pub curvature_term: f64,
    /// `γ/E0 · E(x_2D)`.
    pub flat_energy_term: f64,
    /// `(w_rl/rl0)·Σ L_s`.
    pub rest_length_term: f64,
    /// Elastic energy of the deployed state (DER + barrier, attraction excluded).
    pub deployed_energy: f64,
    /// The same with the optimiser's weak attraction (`E_total`).
    pub deployed_total_energy: f64,
    /// Flat soft-minimum joint angle (when the flat state is tracked).
    pub flat_soft_min_angle: Option<f64>,
    /// Target average angle ᾱ_t.
    pub average_angle: f64,
    /// Newton iterations of the deployed and the flat re-solve of this evaluation.
    pub deployed_newton_iterations: usize,
    pub flat_newton_iterations: usize,
    /// Whether the deployed re-solve kept the first-order prediction.
    pub predicted: bool,
    /// Free-gradient norm of the deployed equilibrium.
    pub deployed_gradient_norm: f64,
}

impl ObjectiveTerms {
    /// `J` without `(w_ip/l0²)·R_ip`: the terms of the two equilibria and of `p` (MATH.md §8.2),
    /// summed in this order.
    pub(super) fn value_without_laplacian(&self) -> f64 {
        self.energy_term
            + self.target_term
            + self.curvature_term
            + self.flat_energy_term
            + self.rest_length_term
    }
}

/// `(1−γ)/E0`, the factor of the deployed energy in `J` (MATH.md §8.2): here `γ`
/// (`w.flat_energy`) and `E0` enter the deployed energy term and its gradient.
pub(super) fn energy_scale(w: &ObjectiveWeights, norm: &Normalisation) -> f64 {
    (1.0 - w.flat_energy) / norm.e0
}

/// Everything of the deployed equilibrium `x_3D` (just re-solved in `deployed`) in `J` and its
/// gradient (MATH.md §8.2, §8.6 items 1–3): the energy term `(1−γ)/E0·E_total(x_3D)`
/// ([`deployed_energy_term`]) and the target term `T(x_3D)` ([`target_term`]) into `terms`;
/// their rest-parameter gradient `dJ/dp` (adjoint solve with the deployed factorisation,
/// [`deployed_rest_gradient`]) into `grad_p`, which must be zero on entry. Returns `dJ/dᾱ_t`
/// ([`target_angle_gradient`]). `energy_scale` is `(1−γ)/E0` ([`energy_scale`]).
pub(super) fn deployed_terms(
    deployed: &mut TrackedEquilibrium,
    target: &mut Attraction,
    map: &RestLengthMap,
    control: usize,
    energy_scale: f64,
    terms: &mut ObjectiveTerms,
    grad_p: &mut [f64],
) -> Result<f64, EvalFailure> {
    let g_total = deployed_energy_term(&mut deployed.problem, energy_scale, terms);
    let target_gradient = target_term(target, deployed.problem.linkage(), g_total.len(), terms);
    let grad_angle = target_angle_gradient(
        &mut deployed.solver,
        control,
        energy_scale,
        &g_total,
        &target_gradient,
    )?;
    deployed_rest_gradient(deployed, map, target_gradient, energy_scale, grad_p)?;
    Ok(grad_angle)
}

/// The energy term `(1−γ)/E0·E_total(x_3D)` of `J` (MATH.md §8.2; `energy_scale` =
/// [`energy_scale`]) at the equilibrium `problem` holds, with the deployed energies with and
/// without the weak attraction, into `terms`. Returns `∇E_total` in the problem's variables
/// (zero in the free ones at equilibrium; its `ᾱ` entry is the actuation torque).
pub(super) fn deployed_energy_term(
    problem: &mut LinkageProblem,
    energy_scale: f64,
    terms: &mut ObjectiveTerms,
) -> Vec<f64> {
    let e_total = problem.energy();
    let n = problem.num_vars();
    let mut g_total = vec![0.0; n];
    problem.gradient(&mut g_total);
    terms.deployed_energy = problem.linkage().energy_breakdown().total();
    terms.deployed_total_energy = e_total;
    terms.energy_term = energy_scale * e_total;
    g_total
}

/// The target term `T(x_3D)` of `J` (MATH.md §8.2) into `terms`, with the closest points of
/// the deployed joints updated first. `w_T` enters here: `target` is the attraction
/// `DesignProblem::new` builds from `settings.target` with weight `w_T` (`weights.target`), the
/// set-up `l0` and prefactor 1, so [`Attraction::energy`] is
/// `(w_T/l0²)·½[Σ_j W_j|p_j − x̂_j|² + Σ_j W_s|p_j − P(p_j)|²]`. Returns `∂T/∂x`, a vector of
/// `n` problem variables (the joint positions' slots filled): the right-hand side of the
/// adjoint solve, because `∇_f E_total = 0` at equilibrium (§8.6 item 1).
pub(super) fn target_term(
    target: &mut Attraction,
    linkage: &Linkage,
    n: usize,
    terms: &mut ObjectiveTerms,
) -> Vec<f64> {
    let positions: Vec<V3> = linkage.joint_positions();
    target.update(&positions);
    terms.target_term = target.energy(&positions);
    let mut rhs = vec![0.0; n];
    for (j, &o) in linkage.layout().joint_offset.iter().enumerate() {
        let g = target.gradient(j, &positions[j]);
        rhs[o..o + 3].copy_from_slice(g.as_slice());
    }
    rhs
}

/// `dJ/dᾱ_t = ∂J/∂ᾱ + ∂J/∂x_f · dx_f/dᾱ` with `dx_f/dᾱ = −H_ff⁻¹ H_{f,ᾱ}` from the deployed
/// factorisation (MATH.md §8.6 item 3): `∂J/∂ᾱ = (1−γ)/E0·∂E_total/∂ᾱ` (the torque,
/// `g_total[control]`), `∂J/∂x_f = ∂T/∂x` (`target_gradient`).
pub(super) fn target_angle_gradient(
    solver: &mut NewtonSolver,
    control: usize,
    energy_scale: f64,
    g_total: &[f64],
    target_gradient: &[f64],
) -> Result<f64, EvalFailure> {
    let mut sensitivity = vec![0.0; g_total.len()];
    solver
        .first_order_sensitivity(control, &mut sensitivity)
        .map_err(|_| EvalFailure::InnerSolveFailed)?;
    Ok(energy_scale * g_total[control] + dot(target_gradient, &sensitivity))
}

/// The deployed terms' `dJ/dp` into `grad_p` (zero on entry; MATH.md §8.6 items 1, 2, 5): the
/// adjoint solve `H_ff w = ∂T/∂x_f` (`target_gradient`) with the factorisation of the deployed
/// re-solve, then `dJ/dp = (1−γ)/E0·∂E_total/∂p − (∂²E_total/∂p∂x_f)ᵀ w`, the mixed product as
/// one directional derivative of `∂E/∂p` along `w` in joint-angle form.
pub(super) fn deployed_rest_gradient(
    deployed: &mut TrackedEquilibrium,
    map: &RestLengthMap,
    target_gradient: Vec<f64>,
    energy_scale: f64,
    grad_p: &mut [f64],
) -> Result<(), EvalFailure> {
    let n = target_gradient.len();
    let mut adjoint = target_gradient;
    deployed
        .solver
        .solve_with_last_factor(&mut adjoint)
        .map_err(|_| EvalFailure::InnerSolveFailed)?;
    let problem = &mut deployed.problem;
    let mut adjoint_ja = vec![0.0; n];
    problem.to_joint_angle_direction(&adjoint, &mut adjoint_ja);
    let linkage = problem.linkage();
    let mut mixed = vec![0.0; grad_p.len()];
    linkage
        .rest_mixed_vjp(map, &adjoint_ja, &mut mixed)
        .map_err(|_| EvalFailure::NonFinite)?;
    linkage
        .rest_gradient(map, grad_p)
        .map_err(|_| EvalFailure::NonFinite)?;
    for (g, m) in grad_p.iter_mut().zip(&mixed) {
        *g = energy_scale * *g - m;
    }
    Ok(())
}

/// The rest-curvature smoothing term `(w_κ/rk0²)·R_κ(p)` of `J` (MATH.md §8.2, §8.4) into
/// `terms`, and its gradient added to `grad_p`: `w_κ` (`w.curvature`) enters here.
pub(super) fn curvature_term(
    smoothing: &RestCurvatureSmoothing,
    p: &[f64],
    w: &ObjectiveWeights,
    norm: &Normalisation,
    terms: &mut ObjectiveTerms,
    grad_p: &mut [f64],
) -> Result<(), EvalFailure> {
    let mut g_kappa = vec![0.0; p.len()];
    let r_kappa = smoothing
        .value_and_gradient(p, &mut g_kappa)
        .map_err(|_| EvalFailure::NonFinite)?;
    let kappa_scale = w.curvature / (norm.rk0 * norm.rk0);
    terms.curvature_term = kappa_scale * r_kappa;
    for (g, k) in grad_p.iter_mut().zip(&g_kappa) {
        *g += kappa_scale * k;
    }
    Ok(())
}

/// The rest-length term `(w_rl/rl0)·Σ_s L_s` of `J` (MATH.md §8.2) into `terms`, and its
/// gradient added to `grad_p` (the last `num_segments` entries of `p` are the segment rest
/// lengths `L_s`): `w_rl` (`w.rest_length`) enters here; the term is left out when it is 0.
pub(super) fn rest_length_term(
    p: &[f64],
    num_segments: usize,
    w: &ObjectiveWeights,
    norm: &Normalisation,
    terms: &mut ObjectiveTerms,
    grad_p: &mut [f64],
) {
    let num_kappa = p.len() - num_segments;
    if w.rest_length > 0.0 {
        let scale = w.rest_length / norm.rl0;
        terms.rest_length_term = scale * p[num_kappa..].iter().sum::<f64>();
        grad_p[num_kappa..].iter_mut().for_each(|g| *g += scale);
    }
}

/// `w_ip/l0²`, the factor of `R_ip` in `J` (MATH.md §8.2): `w_ip` (`w.laplacian`) enters here.
pub(super) fn laplacian_scale(w: &ObjectiveWeights, norm: &Normalisation) -> f64 {
    w.laplacian / (norm.l0 * norm.l0)
}

/// The control-point Laplacian `R_ip(q)` (MATH.md §8.3) at a design with given anchors, and
/// its weight: the term `(w_ip/l0²)·R_ip` of `J` (§8.2) and its contribution to `dJ/dq` (§8.7).
pub(super) struct LaplacianTerm {
    /// `w_ip/l0²` ([`laplacian_scale`]).
    scale: f64,
    /// `R_ip`.
    value: f64,
    /// `∂R_ip/∂q`.
    gradient: Vec<f64>,
}

impl LaplacianTerm {
    /// Evaluates `R_ip` at `q` with the anchors of the last accepted iterate.
    pub(super) fn new(
        laplacian: &ControlPointLaplacian,
        q: &[f64],
        anchors: &[[f64; 2]],
        w: &ObjectiveWeights,
        norm: &Normalisation,
    ) -> Result<Self, RegulariserError> {
        let mut gradient = vec![0.0; q.len()];
        let value = laplacian.value_and_gradient(q, anchors, &mut gradient)?;
        Ok(LaplacianTerm {
            scale: laplacian_scale(w, norm),
            value,
            gradient,
        })
    }

    /// `(w_ip/l0²)·R_ip`.
    pub(super) fn term(&self) -> f64 {
        self.scale * self.value
    }

    /// `dJ/dq` of the other terms (`grad_q`) plus `(w_ip/l0²)·∂R_ip/∂q`.
    pub(super) fn add_gradient(&self, grad_q: &[f64]) -> Vec<f64> {
        grad_q
            .iter()
            .zip(&self.gradient)
            .map(|(g, l)| g + self.scale * l)
            .collect()
    }
}

/// The flat energy term `γ/E0·E(x_2D)` of `J` (MATH.md §8.2) at the flat equilibrium `linkage`
/// into `terms`, and its gradient `γ/E0·∂E/∂p` (envelope theorem: `∇_x E = 0` there, §8.6
/// item 2) added to `grad_p`: `γ` (`w.flat_energy`) enters here; the term is left out when it
/// is 0.
pub(super) fn flat_energy_term(
    linkage: &Linkage,
    map: &RestLengthMap,
    w: &ObjectiveWeights,
    norm: &Normalisation,
    terms: &mut ObjectiveTerms,
    grad_p: &mut [f64],
) -> Result<(), EvalFailure> {
    if w.flat_energy > 0.0 {
        let scale = w.flat_energy / norm.e0;
        terms.flat_energy_term = scale * linkage.energy_breakdown().total();
        let mut g_flat = vec![0.0; grad_p.len()];
        linkage
            .rest_gradient(map, &mut g_flat)
            .map_err(|_| EvalFailure::NonFinite)?;
        for (g, f) in grad_p.iter_mut().zip(&g_flat) {
            *g += scale * f;
        }
    }
    Ok(())
}

/// The flat soft-minimum angle constraint `α_min − ε ≥ 0` (MATH.md §8.5) at the flat
/// equilibrium `flat` (just re-solved), with `ε` = `eps` (`min_flat_angle`) and smoothing `s`
/// (`soft_min_smoothing`); `α_min` goes into `terms`. Its gradient with respect to the `num_p`
/// rest parameters comes from the flat adjoint (§8.6 item 4): softmax weights on the α slots
/// pulled back to the problem's variables, `H_2D σ = ∂α_min/∂x_2D` with the flat factorisation,
/// `dα_min/dp = −(∂²E/∂p∂x)|_{2D}ᵀ σ`. Returns `(α_min − ε, dα_min/dp)`.
pub(super) fn flat_angle_constraint(
    flat: &mut TrackedEquilibrium,
    map: &RestLengthMap,
    eps: f64,
    s: f64,
    num_p: usize,
    terms: &mut ObjectiveTerms,
) -> Result<(f64, Vec<f64>), EvalFailure> {
    let problem = &mut flat.problem;
    let linkage = problem.linkage();
    let angles: Vec<f64> = linkage.joints().iter().map(|j| j.alpha).collect();
    let (value, weights) = soft_min(&angles, s).ok_or(EvalFailure::NonFinite)?;
    terms.flat_soft_min_angle = Some(value);
    let n = problem.num_vars();
    let mut rhs = vec![0.0; n];
    for (j, wj) in weights.iter().enumerate() {
        rhs[linkage.layout().alpha_dof(j)] = *wj;
    }
    problem.pull_back_gradient(&mut rhs);
    flat.solver
        .solve_with_last_factor(&mut rhs)
        .map_err(|_| EvalFailure::InnerSolveFailed)?;
    let problem = &mut flat.problem;
    let mut sigma_ja = vec![0.0; n];
    problem.to_joint_angle_direction(&rhs, &mut sigma_ja);
    let mut d = vec![0.0; num_p];
    problem
        .linkage()
        .rest_mixed_vjp(map, &sigma_ja, &mut d)
        .map_err(|_| EvalFailure::NonFinite)?;
    d.iter_mut().for_each(|v| *v = -*v);
    Ok((value - eps, d))
}

/// The chain rule through `p(q)` (MATH.md §8.7): `dJ/dq = (∂p/∂q)ᵀ dJ/dp` for the objective
/// (without `R_ip`, which is a function of `q` and added later) and the constraint.
pub(super) fn pull_back_to_q(
    jac: &SparseJacobian,
    grad_p: &[f64],
    constraint_p: Option<(f64, Vec<f64>)>,
) -> (Vec<f64>, Option<(f64, Vec<f64>)>) {
    let grad_q = jac.transpose_mul_vec(grad_p);
    let constraint = constraint_p.map(|(c, d)| (c, jac.transpose_mul_vec(&d)));
    (grad_q, constraint)
}
