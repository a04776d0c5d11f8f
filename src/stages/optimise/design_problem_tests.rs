//! The design problem on dome02 (docs/design/VALIDATION.md): set-up normalisation against the
//! stored `initE0`, and the adjoint gradients of `J` and of the flat soft-minimum angle against
//! central finite differences.

use std::time::Instant;

use nalgebra::Vector3;

use crate::design::optimise::*;
use crate::geom::mesh::TriMesh;
use crate::solve::optimise::OptProblem;

use crate::testing::test_data as data;

/// dome02 from its design variables: the flat equilibrium and the pinned deployment to its
/// target angle (as the default job does, in reference rest mode), and the default settings with
/// the stored target mesh and joints and the torus weights.
pub(crate) struct Dome02 {
    pub design: crate::geom::network::PlanarDesign,
    pub spline: crate::design::spline_map::SplineMapOptions,
    pub flat: crate::linkage::model::Linkage,
    pub deployed: crate::linkage::model::Linkage,
    pub target_angle: f64,
    pub settings: DesignSettings,
    pub target: TargetTerm,
}

pub(crate) fn dome02_inputs() -> Dome02 {
    use crate::design::spline_map::SplineMapOptions;
    use crate::stages::deploy::{deploy, flat_equilibrium, linkage_from_design, DeployOptions};
    use crate::stages::layout::{flat_design_from_planar, LayoutOptions};
    let file =
        crate::import::cshell::read_cshell_design(&data("dome02/cshell_initial.json.gz")).unwrap();
    let spline = SplineMapOptions {
        subdivision: file.subdivision,
        mult: file.mult,
    };
    let flat = flat_design_from_planar(
        file.design.clone(),
        &LayoutOptions {
            spline,
            check_intersections: true,
        },
    )
    .unwrap();
    let material = crate::testing::dome02_material();
    let (flat_linkage, _) =
        flat_equilibrium(linkage_from_design(&flat, &material).unwrap()).unwrap();
    let opts = DeployOptions::reference_pinned(file.alpha_target, 30);
    let deployed = deploy(flat_linkage.clone(), &opts, &mut |_| {}).unwrap();
    let mesh = file.target_mesh.as_ref().unwrap();
    let target = TargetTerm {
        mesh: TriMesh::from_arrays(&mesh.vertices, &mesh.faces).unwrap(),
        joints: mesh
            .target_joints
            .iter()
            .map(|p| Vector3::new(p[0], p[1], p[2]))
            .collect(),
        features: vec![false; file.design.network.num_joints],
    };
    Dome02 {
        design: file.design,
        spline,
        flat: flat_linkage,
        deployed: deployed.linkage,
        target_angle: file.alpha_target,
        settings: DesignSettings {
            weights: ObjectiveWeights::TORUS,
            target_joint_weight: 0.1,
            feature_multiplier: 1.0,
            ..DesignSettings::default()
        },
        target,
    }
}

pub(crate) fn dome02_problem(tune: impl FnOnce(&mut DesignSettings)) -> DesignProblem {
    let mut d = dome02_inputs();
    tune(&mut d.settings);
    DesignProblem::new(
        &d.design,
        d.spline,
        d.flat,
        d.deployed,
        d.target_angle,
        d.settings,
        &d.target,
    )
    .unwrap()
}

/// `E0` of the set-up against the authors' stored `initE0` for dome02 (0.7250370069, MATH.md
/// §6.2). Our state is our own deployment re-solved with the weak attraction, with our FEM
/// torsion constant (7.7e−6 from the stored one): agreement to 1e−3 shows the attraction set-up
/// (l0, prefactor, ω_J, targets) is the authors'.
#[test]
fn dome02_setup_energy_matches_the_stored_init_e0() {
    let problem = dome02_problem(|_| {});
    let e0 = problem.normalisation().e0;
    let rel = (e0 - 0.7250370069).abs() / 0.7250370069;
    println!(
        "dome02 E0 {e0:.10} (stored 0.7250370069, rel {rel:.2e}); l0 {:.4}, rk0 {:.6}",
        problem.normalisation().l0,
        problem.normalisation().rk0
    );
    assert!(rel < 1e-3, "E0 {e0}");
    // MATH.md §8.2: rk0 = 0.0553466 for dome02.
    assert!((problem.normalisation().rk0 - 0.0553466).abs() < 1e-6);
}

/// `J` and the soft-minimum constraint at `x` from one evaluation.
fn objective_and_constraint(problem: &mut DesignProblem, x: &[f64]) -> (f64, f64) {
    let mut g = vec![0.0; x.len()];
    let j = problem.evaluate(x, &mut g).unwrap();
    let (mut c, mut jac) = (vec![0.0; 1], vec![0.0; x.len()]);
    problem.constraints(x, &mut c, &mut jac).unwrap();
    (j, c[0])
}

/// Central differences of `J` and of the constraint along coordinate `i` of `x`.
fn central_differences(problem: &mut DesignProblem, x: &[f64], i: usize, h: f64) -> (f64, f64) {
    let mut xp = x.to_vec();
    xp[i] += h;
    let (jp, cp) = objective_and_constraint(problem, &xp);
    xp[i] -= 2.0 * h;
    let (jm, cm) = objective_and_constraint(problem, &xp);
    ((jp - jm) / (2.0 * h), (cp - cm) / (2.0 * h))
}

/// The components checked: every one with `all`, else a spread sample of joints, offsets and
/// ᾱ_t.
fn components(n: usize, n_joint_vars: usize, all: bool) -> Vec<usize> {
    if all {
        return (0..n).collect();
    }
    let mut idx: Vec<usize> = (0..n_joint_vars).step_by(9).collect();
    idx.extend((n_joint_vars..n - 1).step_by(11));
    idx.push(n - 1);
    idx
}

/// The adjoint gradient of `J` and of the soft-minimum constraint against central differences
/// (MATH.md §8.6–§8.7). Tight re-solves (free-gradient norm 2e−10, just above the round-off floor of ~7e−11) make the equilibrium error
/// negligible against the differencing error (h = 1e−5 cm in q, 1e−6 rad in ᾱ_t; the
/// truncation error is ~h²·f''' ≈ 1e−10 relative). Error measure: |g − fd| / max(|fd|, 1e−3‖fd‖∞),
/// required ≤ 1e−5 (the acceptance).
fn check_gradients(all: bool) {
    let mut problem = dome02_problem(|s| {
        s.grad_tol = 2e-10;
        s.flat_grad_tol = 2e-10;
        s.newton_iterations = 100;
        s.min_flat_angle = Some(0.0);
    });
    let x0 = problem.start().to_vec();
    let n = x0.len();
    let mut g = vec![0.0; n];
    let started = Instant::now();
    let j0 = problem.evaluate(&x0, &mut g).unwrap();
    let (mut c, mut jac) = (vec![0.0; 1], vec![0.0; n]);
    problem.constraints(&x0, &mut c, &mut jac).unwrap();
    let terms = problem.last_terms().unwrap().clone();
    println!(
        "dome02 J {j0:.6} (E {:.6}, T {:.6}, R_ip {:.3e}, R_κ {:.6}), soft-min flat angle {:.6}, evaluation {:.2?}",
        terms.energy_term,
        terms.target_term,
        terms.laplacian_term,
        terms.curvature_term,
        terms.flat_soft_min_angle.unwrap(),
        started.elapsed()
    );
    // MATH.md §8.5: α_min(s = 0.01) = 0.357323 on the stored flat state.
    assert!((terms.flat_soft_min_angle.unwrap() - 0.357323).abs() < 1e-3);
    let n_joint_vars = 2 * 56;
    let idx = components(n, n_joint_vars, all);
    let g_scale = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let c_scale = jac.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let (mut worst_j, mut worst_c) = (0.0f64, 0.0f64);
    let started = Instant::now();
    for &i in &idx {
        let h = if i == n - 1 { 1e-6 } else { 1e-5 };
        let (fd_j, fd_c) = central_differences(&mut problem, &x0, i, h);
        let err = (g[i] - fd_j).abs() / fd_j.abs().max(1e-3 * g_scale);
        worst_j = worst_j.max(err);
        assert!(
            err <= 1e-5,
            "dJ/dx[{i}]: adjoint {} vs fd {fd_j} (rel {err:.2e})",
            g[i]
        );
        let err = (jac[i] - fd_c).abs() / fd_c.abs().max(1e-3 * c_scale);
        worst_c = worst_c.max(err);
        assert!(
            err <= 1e-5,
            "dα_min/dx[{i}]: adjoint {} vs fd {fd_c} (rel {err:.2e})",
            jac[i]
        );
    }
    println!(
        "dome02 adjoint vs central differences over {} components: J {worst_j:.2e}, α_min {worst_c:.2e} ({:.2?})",
        idx.len(),
        started.elapsed()
    );
}

/// Every component of q (304) and ᾱ_t (the acceptance).
#[test]
fn dome02_adjoint_gradients_match_finite_differences_in_every_component() {
    check_gradients(true);
}

/// A spread sample of 32 components, for quick runs while working on the objective
/// (`cargo test --lib design_problem_tests -- --ignored`).
#[test]
#[ignore]
fn dome02_adjoint_gradients_match_finite_differences() {
    check_gradients(false);
}

/// A domain check refuses a trial design before any equilibrium is solved for it
/// ([`EvalFailure::OutOfDomain`], no Newton iteration spent); the designs it admits evaluate as
/// before.
#[test]
fn a_refused_design_is_a_failed_evaluation_without_a_solve() {
    use crate::solve::optimise::EvalFailure;
    let mut problem = dome02_problem(|_| {});
    let start = problem.start().to_vec();
    let mut g = vec![0.0; start.len()];
    let j0 = problem.evaluate(&start, &mut g).unwrap();
    let admitted = {
        let (design, _) = problem.design_of(&start).unwrap();
        design.q
    };
    problem.set_domain_check(Box::new(move |d: &crate::geom::network::PlanarDesign| {
        d.q == admitted
    }));
    let mut moved = start.clone();
    moved[0] += 1e-3;
    let newton = problem.newton_iterations();
    assert_eq!(
        problem.evaluate(&moved, &mut g),
        Err(EvalFailure::OutOfDomain)
    );
    assert_eq!(problem.newton_iterations(), newton);
    // Re-solved from the accepted equilibrium: the same J to the solver's tolerance.
    let j = problem.evaluate(&start, &mut g).unwrap();
    assert!((j - j0).abs() <= 1e-9 * j0, "{j} against {j0}");
}
