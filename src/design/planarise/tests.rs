//! Finite-difference and analytic checks of the planarisation's geometric terms and flat
//! constraints (docs/design/MATH.md §9.4–§9.5).

use super::constraints::FlatConstraints;
use super::terms::{GeometricTerms, GeometricWeights, LengthScales};
use super::topology::PlanarisationTopology;
use crate::geom::layout::{regular_grid, RegularGrid};
use crate::testing::SplitMix64;

struct Fixture {
    topology: PlanarisationTopology,
    c: Vec<[f64; 2]>,
    x: Vec<[f64; 3]>,
    c0: Vec<[f64; 2]>,
    x0: Vec<[f64; 3]>,
}

/// A sheared 4 × 5 grid, its joints perturbed (flat `c`), and the same grid bent over a bump
/// and perturbed (surface `X`); the starting states differ from both, so every term is non-zero.
fn setup() -> Fixture {
    let design = regular_grid(&RegularGrid {
        n_u: 4,
        n_v: 5,
        spacing_u: 1.0,
        spacing_v: 1.1,
        angle: 1.2,
        interior_control_points: 1,
    })
    .unwrap();
    let topology = PlanarisationTopology::from_network(&design.network).unwrap();
    let mut rng = SplitMix64(7);
    let nj = topology.num_joints;
    let grid: Vec<[f64; 2]> = (0..nj).map(|j| design.joint_xy(j)).collect();
    let mut noise = |s: f64| s * rng.sym();
    let c: Vec<[f64; 2]> = grid
        .iter()
        .map(|p| [p[0] + noise(0.05), p[1] + noise(0.05)])
        .collect();
    let x: Vec<[f64; 3]> = grid
        .iter()
        .map(|p| {
            [
                1.05 * p[0] + noise(0.03),
                0.95 * p[1] + noise(0.03),
                0.4 * (0.8 * p[0]).sin() * (0.6 * p[1]).cos() + noise(0.03),
            ]
        })
        .collect();
    let c0: Vec<[f64; 2]> = c
        .iter()
        .map(|p| [p[0] + noise(0.02), p[1] + noise(0.02)])
        .collect();
    let x0: Vec<[f64; 3]> = x
        .iter()
        .map(|p| [p[0] + noise(0.02), p[1] + noise(0.02), p[2] + noise(0.02)])
        .collect();
    Fixture {
        topology,
        c,
        x,
        c0,
        x0,
    }
}

/// The topology of an `n_u × n_v` square grid (joint `(i, k)` = `i·n_v + k`).
fn square_topology(n_u: usize, n_v: usize) -> PlanarisationTopology {
    let design = regular_grid(&RegularGrid {
        n_u,
        n_v,
        ..RegularGrid::default()
    })
    .unwrap();
    PlanarisationTopology::from_network(&design.network).unwrap()
}

fn weights() -> GeometricWeights {
    GeometricWeights {
        length: 5e3,
        angle_spread: 5.0,
        mean_push: 1.0,
        boundary: 5e2,
        flat: 1e-1,
    }
}

/// Error of `an` against `fd` relative to `max(|fd|, 1e-3·‖fd‖∞)`.
fn worst_error(an: &[f64], fd: &[f64]) -> f64 {
    let inf = fd.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
    an.iter()
        .zip(fd)
        .map(|(a, f)| (a - f).abs() / f.abs().max(1e-3 * inf).max(f64::MIN_POSITIVE))
        .fold(0.0, f64::max)
}

#[test]
fn geometric_terms_match_central_differences() {
    let Fixture {
        topology,
        c,
        x,
        c0,
        x0,
    } = setup();
    let nj = topology.num_joints;
    let terms = GeometricTerms::new(topology, weights(), c0, x0);
    let (mut gc, mut gx) = (vec![0.0; 2 * nj], vec![0.0; 3 * nj]);
    let values = terms.evaluate(&c, &x, &mut gc, &mut gx);
    for (name, v) in [
        ("length", values.length),
        ("angle spread", values.angle_spread),
        ("mean push", values.mean_push),
        ("boundary", values.boundary),
        ("flat", values.flat),
    ] {
        assert!(v > 0.0 && v.is_finite(), "{name} = {v}");
    }
    let total = |c: &[[f64; 2]], x: &[[f64; 3]]| {
        let (mut a, mut b) = (vec![0.0; 2 * nj], vec![0.0; 3 * nj]);
        terms.evaluate(c, x, &mut a, &mut b).total()
    };
    let h = 1e-6;
    let mut fd_c = vec![0.0; 2 * nj];
    for (i, fd) in fd_c.iter_mut().enumerate() {
        let (mut cp, mut cm) = (c.clone(), c.clone());
        cp[i / 2][i % 2] += h;
        cm[i / 2][i % 2] -= h;
        *fd = (total(&cp, &x) - total(&cm, &x)) / (2.0 * h);
    }
    let mut fd_x = vec![0.0; 3 * nj];
    for (i, fd) in fd_x.iter_mut().enumerate() {
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[i / 3][i % 3] += h;
        xm[i / 3][i % 3] -= h;
        *fd = (total(&c, &xp) - total(&c, &xm)) / (2.0 * h);
    }
    let (ec, ex) = (worst_error(&gc, &fd_c), worst_error(&gx, &fd_x));
    eprintln!("geometric terms: worst relative gradient error {ec:.2e} (flat), {ex:.2e} (surface)");
    assert!(ec < 1e-6 && ex < 1e-6, "{ec:.2e} {ex:.2e}");
}

/// On the starting state with a surface equal to the lifted flat layout, every term but the
/// mean push vanishes, and the push is `w_mean` (zero mean increment).
#[test]
fn an_isometric_start_has_only_the_mean_push() {
    let Fixture { topology, c, .. } = setup();
    let nj = topology.num_joints;
    let x: Vec<[f64; 3]> = c.iter().map(|p| [p[0], p[1], 0.0]).collect();
    let terms = GeometricTerms::new(topology, weights(), c.clone(), x.clone());
    let (mut gc, mut gx) = (vec![0.0; 2 * nj], vec![0.0; 3 * nj]);
    let v = terms.evaluate(&c, &x, &mut gc, &mut gx);
    assert!(v.length.abs() < 1e-25 && v.angle_spread.abs() < 1e-25);
    assert_eq!((v.boundary, v.flat), (0.0, 0.0));
    assert!((v.mean_push - 1.0).abs() < 1e-12 && v.mean_relative_length_error < 1e-15);
}

/// The length scales are the longest surface polylines of each family.
#[test]
fn length_scales_are_the_longest_polylines_per_family() {
    let Fixture { topology, c, .. } = setup();
    let x: Vec<[f64; 3]> = c.iter().map(|p| [2.0 * p[0], 2.0 * p[1], 0.0]).collect();
    let s = LengthScales::of(&topology, &x);
    let longest = |family: crate::geom::network::Family| {
        topology
            .curves
            .iter()
            .filter(|(_, f)| *f == family)
            .map(|(js, _)| {
                js.windows(2)
                    .map(|w| {
                        let (a, b) = (x[w[0]], x[w[1]]);
                        ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
                    })
                    .sum::<f64>()
            })
            .fold(0.0, f64::max)
    };
    assert!((s.l_a - longest(crate::geom::network::Family::A)).abs() < 1e-12);
    assert!((s.l_b - longest(crate::geom::network::Family::B)).abs() < 1e-12);
    assert_eq!(s.l_min(), s.l_a.min(s.l_b));
}

#[test]
fn flat_constraints_match_central_differences_and_detect_inversion() {
    let Fixture {
        topology, c, c0, ..
    } = setup();
    let nj = topology.num_joints;
    let constraints = FlatConstraints::new(topology.quads.clone(), &c0, 0.02, 4.0, 3.0);
    let m = constraints.len();
    assert_eq!(m, 5 * 12);
    let mut values = vec![0.0; m];
    let mut jac = vec![0.0; m * 2 * nj];
    constraints.evaluate(&c, &mut values, Some(&mut jac));
    // The perturbed sheared grid is valid: every quad positive and every corner convex.
    assert!(values.iter().all(|&v| v > 0.0), "{values:?}");
    // Corner angles of a quad sum to 2π.
    for k in 0..12 {
        let sum: f64 = values[5 * k + 1..5 * k + 5].iter().sum();
        assert!(
            (sum - std::f64::consts::TAU).abs() < 1e-12,
            "quad {k}: {sum}"
        );
    }
    let h = 1e-5;
    let mut worst = 0.0_f64;
    for i in 0..2 * nj {
        let (mut cp, mut cm) = (c.clone(), c.clone());
        cp[i / 2][i % 2] += h;
        cm[i / 2][i % 2] -= h;
        let (mut vp, mut vm) = (vec![0.0; m], vec![0.0; m]);
        constraints.evaluate(&cp, &mut vp, None);
        constraints.evaluate(&cm, &mut vm, None);
        for r in 0..m {
            let fd = (vp[r] - vm[r]) / (2.0 * h);
            let an = jac[r * 2 * nj + i];
            worst = worst.max((fd - an).abs() / fd.abs().max(1e-3));
        }
    }
    eprintln!("flat constraints: worst Jacobian error {worst:.2e}");
    assert!(worst < 1e-6, "{worst:.2e}");

    // Folding one corner joint across its quad's diagonal inverts that quad.
    let q = topology.quads[0];
    let mut folded = c.clone();
    let (a, b, d) = (c[q[0]], c[q[1]], c[q[3]]);
    folded[q[0]] = [b[0] + d[0] - a[0], b[1] + d[1] - a[1]];
    constraints.evaluate(&folded, &mut values, None);
    assert!(values[0] < 0.0 && values[1] < 0.0, "{:?}", &values[..5]);
}

/// A bicubic 6 × 5 net over [0, 4] × [0, 3] with a bump: a smooth, non-developable surface.
pub(super) fn bump_surface() -> crate::geom::bspline::BSplineSurface {
    let (n_u, n_v) = (6, 5);
    let mut control = Vec::with_capacity(n_u * n_v);
    for i in 0..n_u {
        for k in 0..n_v {
            let (x, y) = (
                4.0 * i as f64 / (n_u - 1) as f64,
                3.0 * k as f64 / (n_v - 1) as f64,
            );
            let z = 1.2 * (-((x - 2.0).powi(2) + (y - 1.5).powi(2)) / 1.5).exp();
            control.push(nalgebra::Vector3::new(x, y, z));
        }
    }
    crate::geom::bspline::BSplineSurface::bicubic(n_u, n_v, control).unwrap()
}

/// The square start (MATH.md §9.6): uv on the grid, rows of flat length ℓ̄_A, columns of flat
/// length ℓ̄_B (the shear keeps the B sides), every quad positively oriented; the perturbation
/// is reproducible, keeps uv in [0, 1] and leaves pinned parameters alone.
#[test]
fn square_start_sizes_the_sheared_grid_by_the_surface_polylines() {
    use super::init::{perturb, rows_are_family_a, square_start, surface_joints};
    let (n_u, n_v) = (5, 6);
    let topology = square_topology(n_u, n_v);
    assert!(rows_are_family_a(&topology, n_v));
    let surface = bump_surface();
    let start = square_start(&topology, &surface, n_u, n_v).unwrap();
    assert_eq!(start.uv[n_v + 2], [0.25, 0.4]);
    let x = surface_joints(&surface, &start.uv).unwrap();
    let polyline = |js: &[usize], p: &dyn Fn(usize) -> [f64; 3]| -> f64 {
        js.windows(2)
            .map(|w| {
                let (a, b) = (p(w[0]), p(w[1]));
                ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2) + (a[2] - b[2]).powi(2)).sqrt()
            })
            .sum()
    };
    let flat = |j: usize| [start.flat[j][0], start.flat[j][1], 0.0];
    let surf = |j: usize| x[j];
    for family in [
        crate::geom::network::Family::A,
        crate::geom::network::Family::B,
    ] {
        let curves: Vec<&Vec<usize>> = topology
            .curves
            .iter()
            .filter(|(_, f)| *f == family)
            .map(|(js, _)| js)
            .collect();
        let mean_surface =
            curves.iter().map(|js| polyline(js, &surf)).sum::<f64>() / curves.len() as f64;
        for js in &curves {
            assert!((polyline(js, &flat) - mean_surface).abs() < 1e-12 * mean_surface);
        }
    }
    let constraints = FlatConstraints::new(topology.quads.clone(), &start.flat, 0.02, 4.0, 3.0);
    let mut values = vec![0.0; constraints.len()];
    constraints.evaluate(&start.flat, &mut values, None);
    assert!(values.iter().all(|&v| v > 0.0));

    let (mut a, mut b) = (start.clone(), start.clone());
    perturb(&mut a, 1123, &[7]);
    perturb(&mut b, 1123, &[7]);
    assert_eq!(a, b, "seeded");
    assert_ne!(a.flat, start.flat);
    assert_eq!(a.uv[7], start.uv[7], "pinned");
    assert!(a.uv.iter().flatten().all(|v| (0.0..=1.0).contains(v)));
    let moved = a
        .flat
        .iter()
        .zip(&start.flat)
        .map(|(p, q)| ((p[0] - q[0]).powi(2) + (p[1] - q[1]).powi(2)).sqrt())
        .fold(0.0, f64::max);
    let mean = start
        .flat
        .iter()
        .map(|p| (p[0] * p[0] + p[1] * p[1]).sqrt())
        .sum::<f64>()
        / 30.0;
    assert!(
        moved > 1e-3 * mean && moved < 6e-2 * mean,
        "{moved} vs {mean}"
    );

    // The square start needs the rows as A curves: a grid with swapped families is refused.
    let mut swapped = topology.clone();
    for (_, family) in &mut swapped.curves {
        *family = match family {
            crate::geom::network::Family::A => crate::geom::network::Family::B,
            crate::geom::network::Family::B => crate::geom::network::Family::A,
        };
    }
    assert!(square_start(&swapped, &surface, n_u, n_v).is_err());
}

/// The planarisation problem of `topology` on `surface`: the flat constraints fixed at
/// `constraint_start` (factorArea 0.02), E_eq with `rod` and `w_eq`, no pinned parameters.
#[allow(clippy::too_many_arguments)]
fn assemble_problem(
    topology: &PlanarisationTopology,
    surface: crate::geom::bspline::BSplineSurface,
    geometric: GeometricTerms,
    constraint_start: &[[f64; 2]],
    rod: crate::rod::der::RodMaterial,
    w_eq: f64,
    options: super::equilibrium::EquilibriumOptions,
    start: &super::init::PlanarStart,
) -> super::problem::PlanarisationProblem {
    let scales = geometric.scales();
    let constraints = FlatConstraints::new(
        topology.quads.clone(),
        constraint_start,
        0.02,
        scales.l_a,
        scales.l_b,
    );
    let curves = topology.curves.iter().map(|(js, _)| js.clone()).collect();
    let eq = super::equilibrium::EquilibriumTerm::new(
        topology.num_joints,
        curves,
        topology.quads.clone(),
        rod,
        w_eq,
        options,
    )
    .unwrap();
    super::problem::PlanarisationProblem::new(
        surface,
        geometric,
        constraints,
        Some(eq),
        start,
        Vec::new(),
    )
    .unwrap()
}

/// The whole planarisation objective, E_eq included, against central differences in every flat
/// coordinate and every surface parameter (the chain through S_u, S_v), and the constraint
/// Jacobian's columns: flat entries as the constraints', zero in uv.
#[test]
fn planarisation_objective_matches_central_differences() {
    use super::equilibrium::EquilibriumOptions;
    use super::init::{perturb, square_start, surface_joints};
    use crate::rod::der::RodMaterial;
    use crate::solve::optimise::OptProblem;

    let (n_u, n_v) = (4, 5);
    let topology = square_topology(n_u, n_v);
    let surface = bump_surface();
    let mut start = square_start(&topology, &surface, n_u, n_v).unwrap();
    let x0 = surface_joints(&surface, &start.uv).unwrap();
    let flat0 = start.flat.clone();
    // Evaluate away from the start so that E_flat and E_bnd are not at their minimum; keep uv
    // inside (0, 1) so that central differences stay on the surface.
    perturb(&mut start, 5, &[]);
    for p in &mut start.uv {
        for v in p.iter_mut() {
            *v = 0.02 + 0.96 * *v;
        }
    }
    let geometric = GeometricTerms::new(topology.clone(), weights(), flat0.clone(), x0);
    let rod = RodMaterial {
        stretch: 504.0,
        bend: [1.68, 60.48],
        twist: 2.0,
    };
    let options = EquilibriumOptions {
        theta_grad_tol: 1e-13,
        ..EquilibriumOptions::default()
    };
    let mut problem = assemble_problem(
        &topology, surface, geometric, &flat0, rod, 1e-1, options, &start,
    );
    let x: Vec<f64> = problem.start().to_vec();
    let n = x.len();
    let mut grad = vec![0.0; n];
    let f = problem.evaluate(&x, &mut grad).unwrap();
    let v = *problem.last_values().unwrap();
    assert!(v.equilibrium > 0.0 && v.geometric.total() > 0.0 && f.is_finite());
    let h = 1e-6;
    let mut fd = vec![0.0; n];
    let mut scratch = vec![0.0; n];
    for i in 0..n {
        let (mut xp, mut xm) = (x.clone(), x.clone());
        xp[i] += h;
        xm[i] -= h;
        fd[i] = (problem.evaluate(&xp, &mut scratch).unwrap()
            - problem.evaluate(&xm, &mut scratch).unwrap())
            / (2.0 * h);
    }
    let err = worst_error(&grad, &fd);
    eprintln!(
        "planarisation objective: worst relative gradient error {err:.2e} over {n} variables"
    );
    assert!(err < 1e-5, "{err:.2e}");

    let m = problem.num_constraints();
    let (mut g, mut jac) = (vec![0.0; m], vec![0.0; m * n]);
    problem.constraints(&x, &mut g, &mut jac).unwrap();
    let nj = topology.num_joints;
    assert!((0..m).all(|r| jac[r * n + 2 * nj..(r + 1) * n].iter().all(|&v| v == 0.0)));
    let mut lower = vec![f64::NEG_INFINITY; n];
    let mut upper = vec![f64::INFINITY; n];
    problem.bounds(&mut lower, &mut upper);
    assert!(lower[..2 * nj].iter().all(|v| v.is_infinite()));
    assert!(lower[2 * nj..].iter().all(|&v| v == 0.0) && upper[2 * nj..].iter().all(|&v| v == 1.0));
}

/// The saddle (tests/data/saddle, preprocessed as MATH.md §9.2) with the square 7 × 7 topology,
/// w_mean 1, w_flat 1e−5, factorArea 0.02 and the seeded start of §9.6, planarised with the given
/// `w_len`, `w_α`, `w_eq`, `w_bnd`; returns the result and its first and last values.
fn planarise_saddle(
    w_len: f64,
    w_alpha: f64,
    w_eq: f64,
    w_bnd: f64,
) -> (
    super::run::PlanarisationResult,
    super::problem::PlanarisationValues,
    super::problem::PlanarisationValues,
) {
    use super::equilibrium::EquilibriumOptions;
    use super::init::{perturb, square_start, surface_joints};
    use super::run::planarise;
    use crate::rod::der::RodMaterial;
    use crate::solve::optimise::OptimiserOptions;

    let surface = crate::testing::saddle_surface();
    let (n_u, n_v) = (7, 7);
    let topology = square_topology(n_u, n_v);
    let mut start = square_start(&topology, &surface, n_u, n_v).unwrap();
    perturb(&mut start, 1123, &[]);
    let x0 = surface_joints(&surface, &start.uv).unwrap();
    let weights = GeometricWeights {
        length: w_len,
        angle_spread: w_alpha,
        mean_push: 1.0,
        boundary: w_bnd,
        flat: 1e-5,
    };
    let geometric = GeometricTerms::new(topology.clone(), weights, start.flat.clone(), x0);
    let material = crate::testing::acrylic_material();
    let rod = RodMaterial {
        stretch: material.stretching_stiffness,
        bend: material.bending_stiffness,
        twist: material.twisting_stiffness,
    };
    let mut problem = assemble_problem(
        &topology,
        surface,
        geometric,
        &start.flat,
        rod,
        w_eq,
        EquilibriumOptions::default(),
        &start,
    );
    // The reference's saddle settings (MATH.md §9.7): ftol 1e−9 over 5 iterations, ≤ 1000.
    let options = OptimiserOptions {
        max_iterations: 1000,
        ftol: 1e-9,
        ftol_iters: 5,
        pgtol_relative: 1e-7,
        memory: 30,
        ..OptimiserOptions::default()
    };
    let result = planarise(&mut problem, &options, &mut |_, _| {}).unwrap();
    let first = result.rows.first().unwrap().values;
    let last = result.rows.last().unwrap().values;
    eprintln!(
        "saddle 7×7 square (w_len {w_len:e}, w_α {w_alpha}, w_eq {w_eq:e}, w_bnd {w_bnd:e}): {:?} after {} iterations ({} evaluations) in {:.1} s; E_eq {:.3e} → {:.3e} (‖r‖ {:.3e} → {:.3e}); mean length error {:.2} % → {:.2} %; min constraint {:.3e}; objective {:.4e} → {:.4e}; final terms {:?}",
        result.status,
        result.iterations,
        result.evaluations,
        result.wall_time_s,
        first.equilibrium,
        last.equilibrium,
        first.residual_force,
        last.residual_force,
        100.0 * first.geometric.mean_relative_length_error,
        100.0 * last.geometric.mean_relative_length_error,
        result.min_constraint,
        first.objective,
        last.objective,
        last.geometric,
    );
    (result, first, last)
}

/// With the saddle-square weights of MATH.md §9.9 (w_len 5e3, w_α 5, w_eq 1e−1, w_bnd 5e2) in
/// the reference normalisation of §9.4, the planarisation converges with every quad and corner
/// constraint satisfied and the residual-force term 34× below its start, but the terms balance
/// at a mean segment-length error of 4.5 % (16.5 % at the start), above issue 12's 2 %: the
/// boundary pinning and the angle terms hold the lengths back. Measured: with only E_len and
/// E_eq the error falls to 0.01 %; with w_len ×10 (next test) to 1.7 %. Which of the inferred
/// weights or the normalisation differs from the reference is open (recorded in the issue).
#[test]
fn saddle_square_planarisation_with_the_documented_weights() {
    let (result, first, last) = planarise_saddle(5e3, 5.0, 1e-1, 5e2);
    assert!(result.status.is_converged(), "{:?}", result.status);
    assert!(result.min_constraint >= 0.0, "{}", result.min_constraint);
    assert!(last.equilibrium * 10.0 <= first.equilibrium);
    assert!(first.geometric.mean_relative_length_error > 0.15);
    assert!(last.geometric.mean_relative_length_error < 0.05);
}

/// A ten times stronger length term brings the saddle's mean segment-length error below 2 %
/// with the residual-force term still more than 10× below its start.
#[test]
fn saddle_square_planarisation_with_a_stronger_length_term_meets_the_length_bound() {
    let (result, first, last) = planarise_saddle(5e4, 5.0, 1e-1, 5e2);
    assert!(result.min_constraint >= 0.0, "{}", result.min_constraint);
    assert!(last.geometric.mean_relative_length_error <= 0.02);
    assert!(last.equilibrium * 10.0 <= first.equilibrium);
}
