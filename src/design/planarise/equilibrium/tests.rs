//! Tests of the equilibrium term: rest state, rigid-motion invariance, optimality of `λ*`,
//! central finite differences of the full gradient, the analytic pieces (corner angle, flat
//! rest parameters) on their own, warm-start independence and the error paths.

use std::time::Instant;

use nalgebra::{Rotation3, Unit, Vector3};

use super::*;
use crate::geom::layout::{regular_grid, RegularGrid};

/// A 1.2 × 0.2 rectangle with E = 2100, ν = 0.35 (the planarisation material of MATH §9.8):
/// `EA`, `(E I_thin, E I_thick)`, `G J` with the rectangle series `J ≈ 0.00287`.
const MATERIAL: RodMaterial = RodMaterial {
    stretch: 504.0,
    bend: [60.48, 1.68],
    twist: 2.23,
};

const WEIGHT: f64 = 0.1;

struct Case {
    num_joints: usize,
    curves: Vec<Vec<usize>>,
    quads: Vec<[usize; 4]>,
    flat: Vec<[f64; 2]>,
    surface: Vec<[f64; 3]>,
}

/// A smooth deformation of the plane: a slight in-plane stretch/shear and a bump.
fn bump(p: &[f64; 2]) -> [f64; 3] {
    let (x, y) = (p[0], p[1]);
    [
        1.03 * x + 0.02 * y,
        0.97 * y,
        0.3 * x.sin() * (0.7 * y).cos(),
    ]
}

/// `n_u × n_v` sheared regular grid (joint `(i, k)` = `i·n_v + k`), its network's curves and
/// the quads `[(i,k), (i,k+1), (i+1,k+1), (i+1,k)]`. The flat joints are moved by a
/// deterministic perturbation of size `perturb` so that the rest curvatures are not zero; the
/// surface joints are the flat ones mapped by [`bump`].
fn grid_case(n_u: usize, n_v: usize, perturb: f64) -> Case {
    let design = regular_grid(&RegularGrid {
        n_u,
        n_v,
        spacing_u: 1.0,
        spacing_v: 1.0,
        angle: 1.1,
        interior_control_points: 0,
    })
    .expect("grid");
    let num_joints = design.network.num_joints;
    let curves: Vec<Vec<usize>> = design
        .network
        .curves
        .iter()
        .map(|c| c.joints.clone())
        .collect();
    let mut quads = Vec::new();
    for i in 0..n_u - 1 {
        for k in 0..n_v - 1 {
            quads.push([
                i * n_v + k,
                i * n_v + k + 1,
                (i + 1) * n_v + k + 1,
                (i + 1) * n_v + k,
            ]);
        }
    }
    let flat: Vec<[f64; 2]> = (0..num_joints)
        .map(|j| {
            let p = design.joint_xy(j);
            let t = j as f64;
            [
                p[0] + perturb * (1.3 * t).sin(),
                p[1] + perturb * (2.1 * t + 0.5).cos(),
            ]
        })
        .collect();
    let surface = flat.iter().map(bump).collect();
    Case {
        num_joints,
        curves,
        quads,
        flat,
        surface,
    }
}

fn term(case: &Case, tol: f64) -> EquilibriumTerm {
    EquilibriumTerm::new(
        case.num_joints,
        case.curves.clone(),
        case.quads.clone(),
        MATERIAL,
        WEIGHT,
        EquilibriumOptions {
            theta_grad_tol: tol,
            theta_max_iterations: 50,
        },
    )
    .expect("term")
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

fn rel(a: f64, b: f64) -> f64 {
    (a - b).abs() / a.abs().max(b.abs()).max(1e-300)
}

#[test]
fn lifted_flat_layout_is_at_rest() {
    let case = grid_case(4, 4, 0.05);
    let mut deformed = term(&case, 1e-13);
    let reference = deformed
        .evaluate(&case.flat, &case.surface, true)
        .expect("deformed");
    assert!(reference.value > 1e-6, "deformed E_eq {}", reference.value);

    let lifted: Vec<[f64; 3]> = case.flat.iter().map(|p| [p[0], p[1], 0.0]).collect();
    let mut t = term(&case, 1e-13);
    let v = t.evaluate(&case.flat, &lifted, true).expect("rest");
    println!(
        "rest: E_eq = {:e} (deformed {:e}), |r| = {:e}, |grad X| = {:e}, |grad c| = {:e}",
        v.value,
        reference.value,
        v.residual_norm,
        norm(&v.grad_surface),
        norm(&v.grad_flat)
    );
    assert!(v.value <= 1e-20 * reference.value, "E_eq {}", v.value);
    assert!(v.value <= 1e-20 * WEIGHT, "E_eq {}", v.value);
    assert!(norm(&v.grad_surface) <= 1e-10 * norm(&reference.grad_surface));
    assert!(norm(&v.grad_flat) <= 1e-10 * norm(&reference.grad_flat));
}

#[test]
fn rigid_motion_leaves_the_value_unchanged() {
    let case = grid_case(4, 5, 0.05);
    let mut t = term(&case, 1e-13);
    let v0 = t.evaluate(&case.flat, &case.surface, true).expect("base");
    let rot = Rotation3::from_axis_angle(&Unit::new_normalize(Vector3::new(0.3, -0.5, 0.8)), 0.9);
    let shift = Vector3::new(1.5, -2.0, 0.7);
    let moved: Vec<[f64; 3]> = case
        .surface
        .iter()
        .map(|p| {
            let q = rot * Vector3::new(p[0], p[1], p[2]) + shift;
            [q.x, q.y, q.z]
        })
        .collect();
    // Warm-started from the unmoved state (transported frames) and from a fresh term.
    let v_warm = t.evaluate(&case.flat, &moved, true).expect("warm");
    let v_cold = term(&case, 1e-13)
        .evaluate(&case.flat, &moved, true)
        .expect("cold");
    for v in [&v_warm, &v_cold] {
        println!(
            "rigid motion: E_eq {:.15e} vs {:.15e} (rel {:e}), λ {:e} vs {:e}",
            v.value,
            v0.value,
            rel(v.value, v0.value),
            v.lambda,
            v0.lambda
        );
        assert!(rel(v.value, v0.value) <= 1e-10);
        assert!(rel(v.lambda, v0.lambda) <= 1e-9);
        assert!(rel(v.mean_angle, v0.mean_angle) <= 1e-12);
        // The surface gradient rotates with the surface, the flat gradient is unchanged.
        let scale_s = norm(&v0.grad_surface);
        for j in 0..case.num_joints {
            let g0 = rot
                * Vector3::new(
                    v0.grad_surface[3 * j],
                    v0.grad_surface[3 * j + 1],
                    v0.grad_surface[3 * j + 2],
                );
            for q in 0..3 {
                assert!((v.grad_surface[3 * j + q] - g0[q]).abs() <= 1e-8 * scale_s);
            }
        }
        let scale_f = norm(&v0.grad_flat);
        for (a, b) in v.grad_flat.iter().zip(&v0.grad_flat) {
            assert!((a - b).abs() <= 1e-8 * scale_f);
        }
    }
}

#[test]
fn gradient_matches_central_differences() {
    let mut case = grid_case(4, 4, 0.05);
    // A two-joint curve (a bar, stretching only) across one quad's diagonal.
    case.curves.push(vec![0, 5]);
    let mut t = term(&case, 1e-13);
    let started = Instant::now();
    let v = t.evaluate(&case.flat, &case.surface, true).expect("eval");
    let eval_time = started.elapsed();
    println!(
        "FD case: E_eq = {:e}, |r| = {:e}, λ = {:e}, ᾱ = {}, θ iterations {}, {:?} per evaluation",
        v.value, v.residual_norm, v.lambda, v.mean_angle, v.theta_iterations, eval_time
    );
    let h = 1e-5;
    let nj = case.num_joints;
    let mut fd_s = vec![0.0; 3 * nj];
    let mut fd_f = vec![0.0; 2 * nj];
    for j in 0..nj {
        for q in 0..3 {
            let mut s = case.surface.clone();
            s[j][q] += h;
            let ep = t.evaluate(&case.flat, &s, false).expect("+").value;
            s[j][q] -= 2.0 * h;
            let em = t.evaluate(&case.flat, &s, false).expect("-").value;
            fd_s[3 * j + q] = (ep - em) / (2.0 * h);
        }
        for q in 0..2 {
            let mut f = case.flat.clone();
            f[j][q] += h;
            let ep = t.evaluate(&f, &case.surface, false).expect("+").value;
            f[j][q] -= 2.0 * h;
            let em = t.evaluate(&f, &case.surface, false).expect("-").value;
            fd_f[2 * j + q] = (ep - em) / (2.0 * h);
        }
    }
    for (name, fd, an) in [
        ("surface", &fd_s, &v.grad_surface),
        ("flat", &fd_f, &v.grad_flat),
    ] {
        let inf = fd.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let mut worst = 0.0f64;
        for (i, (a, b)) in fd.iter().zip(an.iter()).enumerate() {
            let err = (a - b).abs() / a.abs().max(1e-3 * inf);
            worst = worst.max(err);
            assert!(
                err <= 1e-6,
                "{name}[{i}]: fd {a:e} vs analytic {b:e} (err {err:e})"
            );
        }
        println!("FD {name}: max relative error {worst:e} (‖fd‖∞ = {inf:e})");
    }
}

#[test]
fn lambda_is_optimal() {
    let case = grid_case(5, 4, 0.05);
    let mut t = term(&case, 1e-13);
    let v = t.evaluate(&case.flat, &case.surface, false).expect("eval");
    let mean = MeanAngle::new(&case.quads, &case.surface).expect("angles");
    let ga = mean.gradient(case.num_joints);
    let along = dot(&ga, &v.residual);
    println!(
        "∇ᾱ·r = {along:e} (|∇ᾱ||r| = {:e})",
        norm(&ga) * v.residual_norm
    );
    assert!(along.abs() <= 1e-12 * norm(&ga) * v.residual_norm);
    // dE/dλ = −s ∇ᾱ·(g − λ∇ᾱ) vanishes at λ*, and λ* is the minimum along λ.
    let scale = WEIGHT / (MATERIAL.stretch * MATERIAL.stretch);
    let g: Vec<f64> = v
        .residual
        .iter()
        .zip(&ga)
        .map(|(r, a)| r + v.lambda * a)
        .collect();
    let e = |lam: f64| {
        let r: Vec<f64> = g.iter().zip(&ga).map(|(g, a)| g - lam * a).collect();
        0.5 * scale * dot(&r, &r)
    };
    assert!(rel(e(v.lambda), v.value) <= 1e-12);
    let d = 1e-3 * v.lambda.abs().max(1.0);
    let slope = (e(v.lambda + d) - e(v.lambda - d)) / (2.0 * d);
    let curvature = scale * dot(&ga, &ga);
    assert!(slope.abs() <= 1e-8 * curvature * v.lambda.abs().max(1.0));
    assert!(e(v.lambda + d) > v.value && e(v.lambda - d) > v.value);
}

#[test]
fn corner_angle_derivatives_match_finite_differences() {
    let a = V3::new(0.9, 0.2, -0.3);
    let b = V3::new(-0.4, 1.1, 0.5);
    let angle = CornerAngle::new(a, b).expect("angle");
    let expected = a.cross(&b).norm().atan2(a.dot(&b));
    assert!((angle.value - expected).abs() < 1e-15);
    let (ga, gb) = angle.gradient();
    let h = 1e-6;
    let x = [a, b];
    let grad = [ga, gb];
    for s in 0..2 {
        for q in 0..3 {
            let mut p = x;
            p[s][q] += h;
            let up = CornerAngle::new(p[0], p[1]).expect("+");
            p[s][q] -= 2.0 * h;
            let dn = CornerAngle::new(p[0], p[1]).expect("-");
            let fd = (up.value - dn.value) / (2.0 * h);
            assert!((fd - grad[s][q]).abs() < 1e-9, "gradient {s} {q}");
            // Column (s, q) of the Hessian from differences of the gradient.
            let (ua, ub) = up.gradient();
            let (da, db) = dn.gradient();
            let fd_col = [(ua - da) / (2.0 * h), (ub - db) / (2.0 * h)];
            let mut e = [V3::zeros(); 2];
            e[s][q] = 1.0;
            let (ha, hb) = angle.hessian_times(&e[0], &e[1]);
            for (fd_part, an_part) in fd_col.iter().zip([ha, hb]) {
                assert!((fd_part - an_part).norm() < 1e-8, "hessian {s} {q}");
            }
        }
    }
    // Nearly straight corners are refused.
    assert!(CornerAngle::new(a, a * 2.0).is_none());
    assert!(CornerAngle::new(a, -a).is_none());
}

#[test]
fn flat_rest_parameters_match_the_rod_and_their_jacobian() {
    let case = grid_case(4, 4, 0.08);
    let joints = &case.curves[1];
    let geo = FlatPolyline::new(1, joints, &case.flat).expect("geo");
    let rest: Vec<V3> = joints
        .iter()
        .map(|&j| V3::new(case.flat[j][0], case.flat[j][1], 0.0))
        .collect();
    let rod = ElasticRod::new(&rest, Stiffness::Homogeneous(MATERIAL)).expect("rod");
    for (a, b) in geo.rest_params().iter().zip(rod.rest_params()) {
        assert!((a - b).abs() <= 1e-14 * (1.0 + b.abs()), "{a} vs {b}");
    }
    assert!(rod.rest_kappas().iter().all(|k| k.y.abs() < 1e-15));
    assert!(rod.rest_twists().iter().all(|m| m.abs() < 1e-15));
    // Pull-back of a fixed weight vector against differences of w·p(c).
    let np = geo.rest_params().len();
    let w: Vec<f64> = (0..np).map(|i| (0.7 * i as f64 + 0.3).sin()).collect();
    let mut an = vec![[0.0; 2]; joints.len()];
    geo.pull_back(&w, &mut an);
    let h = 1e-6;
    for (k, &j) in joints.iter().enumerate() {
        for q in 0..2 {
            let mut f = case.flat.clone();
            f[j][q] += h;
            let up = dot(&w, &FlatPolyline::new(1, joints, &f).unwrap().rest_params());
            f[j][q] -= 2.0 * h;
            let dn = dot(&w, &FlatPolyline::new(1, joints, &f).unwrap().rest_params());
            let fd = (up - dn) / (2.0 * h);
            assert!(
                (fd - an[k][q]).abs() < 1e-8,
                "vertex {k} {q}: {fd} vs {}",
                an[k][q]
            );
        }
    }
}

#[test]
fn value_does_not_depend_on_the_warm_start() {
    let case = grid_case(4, 4, 0.05);
    let other: Vec<[f64; 3]> = case
        .surface
        .iter()
        .enumerate()
        .map(|(j, p)| [p[0], p[1] + 0.03 * (j as f64).cos(), 1.3 * p[2]])
        .collect();
    let mut warm = term(&case, 1e-12);
    warm.evaluate(&case.flat, &other, false).expect("other");
    let a = warm
        .evaluate(&case.flat, &case.surface, true)
        .expect("warm");
    let b = term(&case, 1e-12)
        .evaluate(&case.flat, &case.surface, true)
        .expect("cold");
    assert!(rel(a.value, b.value) <= 1e-10, "{} vs {}", a.value, b.value);
    let scale = norm(&b.grad_surface);
    for (x, y) in a.grad_surface.iter().zip(&b.grad_surface) {
        assert!((x - y).abs() <= 1e-9 * scale);
    }
    // Re-evaluating the solved state needs no Newton step.
    let c = warm
        .evaluate(&case.flat, &case.surface, false)
        .expect("again");
    assert_eq!(c.theta_iterations, 0);
    assert!(rel(c.value, a.value) <= 1e-12);
}

#[test]
fn invalid_input_is_reported() {
    let case = grid_case(3, 3, 0.0);
    let opts = EquilibriumOptions::default();
    let make = |curves: Vec<Vec<usize>>, quads: Vec<[usize; 4]>| {
        EquilibriumTerm::new(case.num_joints, curves, quads, MATERIAL, 1.0, opts)
    };
    assert!(matches!(
        make(vec![vec![0, 9]], case.quads.clone()),
        Err(EquilibriumError::JointIndex { joint: 9, .. })
    ));
    assert!(matches!(
        make(vec![vec![0]], case.quads.clone()),
        Err(EquilibriumError::CurveTooShort { curve: 0, len: 1 })
    ));
    assert!(matches!(
        make(vec![vec![0, 1, 1]], case.quads.clone()),
        Err(EquilibriumError::RepeatedJoint { .. })
    ));
    assert!(matches!(
        make(case.curves.clone(), vec![]),
        Err(EquilibriumError::NoQuads)
    ));
    assert!(matches!(
        make(case.curves.clone(), vec![[0, 1, 4, 12]]),
        Err(EquilibriumError::JointIndex { what: "quad", .. })
    ));
    let bad_tol = EquilibriumOptions {
        theta_grad_tol: 0.0,
        ..opts
    };
    assert!(EquilibriumTerm::new(
        9,
        case.curves.clone(),
        case.quads.clone(),
        MATERIAL,
        1.0,
        bad_tol
    )
    .is_err());

    let mut t = make(case.curves.clone(), case.quads.clone()).expect("term");
    assert!(matches!(
        t.evaluate(&case.flat[..8], &case.surface, false),
        Err(EquilibriumError::Length { what: "flat", .. })
    ));
    let mut nan = case.surface.clone();
    nan[4][2] = f64::NAN;
    assert!(matches!(
        t.evaluate(&case.flat, &nan, false),
        Err(EquilibriumError::NonFinite {
            what: "surface",
            joint: 4
        })
    ));
    let mut collapsed = case.flat.clone();
    collapsed[1] = collapsed[0];
    assert!(matches!(
        t.evaluate(&collapsed, &case.surface, false),
        Err(EquilibriumError::DegenerateEdge { what: "flat", .. })
    ));
    let mut collapsed = case.surface.clone();
    collapsed[4] = collapsed[3];
    assert!(matches!(
        t.evaluate(&case.flat, &collapsed, false),
        Err(EquilibriumError::DegenerateEdge {
            what: "surface",
            ..
        })
    ));

    // A θ solve without iterations fails on a deformed state and leaves the warm start alone.
    let good = t.evaluate(&case.flat, &case.surface, false).expect("good");
    let bent: Vec<[f64; 3]> = case
        .surface
        .iter()
        .map(|p| [p[0], p[1], p[2] + 0.2 * p[0] * p[1]])
        .collect();
    t.set_options(EquilibriumOptions {
        theta_grad_tol: 1e-12,
        theta_max_iterations: 0,
    })
    .expect("options");
    assert!(matches!(
        t.evaluate(&case.flat, &bent, false),
        Err(EquilibriumError::ThetaNotConverged { iterations: 0, .. })
    ));
    t.set_options(opts).expect("options");
    let again = t.evaluate(&case.flat, &case.surface, false).expect("again");
    assert_eq!(again.theta_iterations, 0);
    assert!(rel(again.value, good.value) <= 1e-14);
}

#[test]
fn symmetric_start_escapes_the_stiff_orientation() {
    // A rod straight in the flat layout that bends within the plane on the "surface": from the
    // planar rest frame (d2 = ẑ) the bending is in the stiff direction and ∂E/∂θ = 0 by
    // symmetry. The minimum turns the section so that it bends about its thin axis.
    let n = 6;
    let mut flat: Vec<[f64; 2]> = (0..n).map(|k| [k as f64, 0.0]).collect();
    let mut surface: Vec<[f64; 3]> = (0..n)
        .map(|k| {
            let phi = 0.15 * k as f64;
            [phi.sin() / 0.15, (1.0 - phi.cos()) / 0.15, 0.0]
        })
        .collect();
    // One joint off the curve for a quad.
    flat.push([0.0, 1.0]);
    surface.push([0.0, 1.0, 0.0]);
    let mut t = EquilibriumTerm::new(
        n + 1,
        vec![(0..n).collect()],
        vec![[0, 1, 2, n]],
        MATERIAL,
        WEIGHT,
        EquilibriumOptions {
            theta_grad_tol: 1e-12,
            theta_max_iterations: 50,
        },
    )
    .expect("term");
    let v = t.evaluate(&flat, &surface, true).expect("eval");
    assert!(v.theta_iterations > 0);
    let rod = t.rods[0].as_ref().expect("rod");
    let (_, d2) = rod.material_directors();
    for d in d2 {
        assert!(d.z.abs() < 1e-6, "d2 = {d:?}");
    }
    // Bending about the thin axis: the energy is that of the soft stiffness.
    let e_bend = rod.energy_bend();
    let kappa = 2.0 * (0.075f64).tan();
    let soft = (n - 2) as f64 * MATERIAL.bend[1] * kappa * kappa / 2.0;
    assert!(rel(e_bend, soft) < 1e-6, "{e_bend} vs {soft}");
}

#[test]
fn timing_on_a_larger_grid() {
    let case = grid_case(20, 20, 0.05);
    let mut t = term(&case, 1e-7);
    let started = Instant::now();
    let cold = t.evaluate(&case.flat, &case.surface, true).expect("cold");
    let cold_time = started.elapsed();
    let moved: Vec<[f64; 3]> = case
        .surface
        .iter()
        .map(|p| [p[0] + 1e-3 * p[1], p[1], p[2] * 1.01])
        .collect();
    let started = Instant::now();
    let warm = t.evaluate(&case.flat, &moved, true).expect("warm");
    let warm_time = started.elapsed();
    let started = Instant::now();
    let value_only = t.evaluate(&case.flat, &case.surface, false).expect("value");
    let value_time = started.elapsed();
    println!(
        "20 × 20 grid, 40 rods of 20 joints: cold {:?} ({} θ iterations), warm {:?} ({}), \
         value only {:?} ({})",
        cold_time,
        cold.theta_iterations,
        warm_time,
        warm.theta_iterations,
        value_time,
        value_only.theta_iterations
    );
    assert!(cold.value.is_finite() && warm.value.is_finite());
    assert!(rel(value_only.value, cold.value) <= 1e-6);
}
