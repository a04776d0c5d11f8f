use super::*;
use nalgebra::{DMatrix, DVector};

type EnergyFn = Box<dyn Fn(&[f64]) -> f64>;
type GradFn = Box<dyn Fn(&[f64], &mut [f64])>;
/// Calls the sink with (i, j, value) for each unordered Hessian pair (i ≤ j) once.
type HessFn = Box<dyn Fn(&[f64], &mut dyn FnMut(usize, usize, f64))>;

/// A synthetic problem defined by closures, with an identity (or absent) metric.
struct TestProblem {
    x: Vec<f64>,
    pattern: SymmetricPattern,
    energy: EnergyFn,
    grad: GradFn,
    hess: HessFn,
    lb: Option<Vec<f64>>,
    identity_metric: bool,
    /// Diagonal metric overriding the identity when set.
    metric_diag: Option<Vec<f64>>,
    infinite_evals: usize,
    begin_calls: usize,
}

impl TestProblem {
    fn new(
        x0: Vec<f64>,
        entries: Vec<(usize, usize)>,
        energy: EnergyFn,
        grad: GradFn,
        hess: HessFn,
    ) -> Self {
        let n = x0.len();
        Self {
            x: x0,
            pattern: SymmetricPattern::from_entries(n, entries).unwrap(),
            energy,
            grad,
            hess,
            lb: None,
            identity_metric: true,
            metric_diag: None,
            infinite_evals: 0,
            begin_calls: 0,
        }
    }
}

impl Problem for TestProblem {
    fn num_vars(&self) -> usize {
        self.x.len()
    }
    fn vars(&self) -> &[f64] {
        &self.x
    }
    fn set_vars(&mut self, x: &[f64]) {
        self.x.copy_from_slice(x);
    }
    fn begin_iteration(&mut self) {
        self.begin_calls += 1;
    }
    fn energy(&mut self) -> f64 {
        let e = (self.energy)(&self.x);
        if !e.is_finite() {
            self.infinite_evals += 1;
        }
        e
    }
    fn gradient(&mut self, g: &mut [f64]) {
        (self.grad)(&self.x, g);
    }
    fn hessian_pattern(&self) -> &SymmetricPattern {
        &self.pattern
    }
    fn hessian_values(&mut self, values: &mut [f64]) {
        let p = &self.pattern;
        (self.hess)(&self.x, &mut |i, j, v| {
            let s = p.slot(i, j).expect("entry in pattern");
            values[s] += v;
        });
    }
    fn metric_values(&mut self, values: &mut [f64]) {
        if let Some(m) = &self.metric_diag {
            for (k, &v) in m.iter().enumerate() {
                values[self.pattern.diag_slot(k)] = v;
            }
        } else if self.identity_metric {
            for k in 0..self.pattern.n() {
                values[self.pattern.diag_slot(k)] = 1.0;
            }
        }
    }
    fn lower_bounds(&self) -> Option<&[f64]> {
        self.lb.as_deref()
    }
    fn characteristic_length(&self) -> f64 {
        1.0
    }
}

/// Prints the measured numbers of a solve (visible with --nocapture).
fn show(what: &str, r: &NewtonReport) {
    println!(
        "{what}: {:?} after {} its ({} factorisations, {} NC, {} GD), E = {:.3e}, \
         |g_free| = {:.1e}, shifts {:?}",
        r.status,
        r.iterations,
        r.factorisations,
        r.nc_steps,
        r.gd_steps,
        r.energy,
        r.free_gradient_norm,
        r.shifts
    );
}

fn opts(grad_tol: f64, niter: usize) -> NewtonOptions {
    NewtonOptions {
        grad_tol,
        niter,
        ..NewtonOptions::default()
    }
}

/// φ(s) = ½(s−1)² + ¼(s−1)⁴: a convex nonlinear spring of rest length 1.
fn phi(s: f64) -> (f64, f64, f64) {
    let u = s - 1.0;
    (
        0.5 * u * u + 0.25 * u.powi(4),
        u + u.powi(3),
        1.0 + 3.0 * u * u,
    )
}

/// Chain of `n` nodes on a line with springs φ between neighbours (translation invariant).
fn spring_chain(x0: Vec<f64>) -> TestProblem {
    let n = x0.len();
    let entries = (0..n - 1).map(|i| (i, i + 1)).collect();
    TestProblem::new(
        x0,
        entries,
        Box::new(|x| x.windows(2).map(|w| phi(w[1] - w[0]).0).sum()),
        Box::new(|x, g| {
            for i in 0..x.len() - 1 {
                let d = phi(x[i + 1] - x[i]).1;
                g[i] -= d;
                g[i + 1] += d;
            }
        }),
        Box::new(|x, h| {
            for i in 0..x.len() - 1 {
                let k = phi(x[i + 1] - x[i]).2;
                h(i, i, k);
                h(i + 1, i + 1, k);
                h(i, i + 1, -k);
            }
        }),
    )
}

/// E = ½ Σ a_i (x_i − c_i)²: Newton must land on c in exactly one step.
#[test]
fn convex_separable_quadratic_converges_in_one_iteration() {
    let n = 50;
    let a: Vec<f64> = (0..n).map(|i| 1.0 + 99.0 * (i as f64 / n as f64)).collect();
    let c: Vec<f64> = (0..n).map(|i| (0.3 * i as f64).sin()).collect();
    let (a1, c1, a2, c2, a3) = (a.clone(), c.clone(), a.clone(), c.clone(), a.clone());
    let mut p = TestProblem::new(
        vec![0.0; n],
        vec![],
        Box::new(move |x| {
            x.iter()
                .zip(&a1)
                .zip(&c1)
                .map(|((x, a), c)| 0.5 * a * (x - c) * (x - c))
                .sum()
        }),
        Box::new(move |x, g| {
            for i in 0..x.len() {
                g[i] = a2[i] * (x[i] - c2[i]);
            }
        }),
        Box::new(move |x, h| {
            for i in 0..x.len() {
                h(i, i, a3[i]);
            }
        }),
    );
    let mut solver = NewtonSolver::new();
    let r = solver.solve(&mut p, &[], &opts(1e-10, 20)).unwrap();
    show("convex_separable_quadratic_converges_in_one_iteration", &r);
    assert_eq!(r.status, NewtonStatus::Converged);
    assert_eq!(r.iterations, 1);
    assert_eq!(r.shifts[0], 0.0);
    // One exact Newton step on a diagonal quadratic: x = c up to one rounding of a/a.
    for i in 0..n {
        assert!((p.x[i] - c[i]).abs() < 1e-14, "{} vs {}", p.x[i], c[i]);
    }
    // Restarting at the minimiser: converged after 0 iterations (one probe factorisation).
    let r = solver.solve(&mut p, &[], &opts(1e-10, 20)).unwrap();
    show("convex_separable_quadratic_converges_in_one_iteration", &r);
    assert_eq!((r.status, r.iterations), (NewtonStatus::Converged, 0));
    assert_eq!(solver.symbolic_analyses(), 1);
}

/// Chain with both ends fixed at 0 and L: the minimiser stretches every spring equally,
/// x_i = i·L/(n−1). Fixed variables must not move at all. 31 solves reuse one analysis.
#[test]
fn nonlinear_spring_chain_with_fixed_ends() {
    let n = 40;
    let len = 60.0;
    let x0: Vec<f64> = (0..n)
        .map(|i| {
            let t = i as f64 / (n - 1) as f64;
            if i == n - 1 {
                len
            } else {
                t * len * 0.5 + 0.8 * (7.0 * t).sin()
            }
        })
        .collect();
    let mut p = spring_chain(x0);
    let fixed = [0, n - 1];
    let mut solver = NewtonSolver::new();
    let r = solver.solve(&mut p, &fixed, &opts(1e-11, 100)).unwrap();
    show("nonlinear_spring_chain_with_fixed_ends", &r);
    assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
    assert_eq!(p.x[0], 0.0);
    assert_eq!(p.x[n - 1], len);
    // ‖g‖ < 1e-11 and the chain's smallest stiffness eigenvalue ≳ k_min·π²/n² ≈ 6e-3
    // bound the position error by ~2e-9; allow 1e-8.
    for i in 0..n {
        let exact = i as f64 * len / (n - 1) as f64;
        assert!(
            (p.x[i] - exact).abs() < 1e-8,
            "x[{i}] = {} vs {exact}",
            p.x[i]
        );
    }
    assert!(r.iterations <= 15, "{} iterations", r.iterations);
    assert_eq!(p.begin_calls, r.iterations + 1);
    // Continuation-like reuse: move the end 30 times; the analysis is never redone.
    for step in 1..=30 {
        let mut x = p.x.clone();
        x[n - 1] = len + step as f64;
        p.set_vars(&x);
        let r = solver.solve(&mut p, &fixed, &opts(1e-11, 100)).unwrap();
        show("nonlinear_spring_chain_with_fixed_ends", &r);
        assert!(r.converged());
        let exact = (len + step as f64) / (n - 1) as f64;
        assert!((p.x[1] - exact).abs() < 1e-8);
    }
    assert_eq!(solver.symbolic_analyses(), 1);
}

/// Extended Rosenbrock function (Moré–Garbow–Hillstrom: independent 2-D Rosenbrock pairs
/// 100(x_{2i+1} − x_{2i}²)² + (1 − x_{2i})², a sparse block pattern) from the classic start
/// (−1.2, 1, ...): nonconvex, needs shifts and backtracking; unique minimiser all ones.
/// (The *chained* variant has a second local minimum near x_0 ≈ −1, hence this one.)
#[test]
fn rosenbrock_chain_needs_line_search_and_converges() {
    let n = 10;
    let x0: Vec<f64> = (0..n)
        .map(|i| if i % 2 == 0 { -1.2 } else { 1.0 })
        .collect();
    let entries = (0..n / 2).map(|i| (2 * i, 2 * i + 1)).collect();
    let mut p = TestProblem::new(
        x0,
        entries,
        Box::new(|x| {
            x.chunks(2)
                .map(|w| 100.0 * (w[1] - w[0] * w[0]).powi(2) + (1.0 - w[0]).powi(2))
                .sum()
        }),
        Box::new(|x, g| {
            for i in (0..x.len()).step_by(2) {
                let r = x[i + 1] - x[i] * x[i];
                g[i] += -400.0 * r * x[i] - 2.0 * (1.0 - x[i]);
                g[i + 1] += 200.0 * r;
            }
        }),
        Box::new(|x, h| {
            for i in (0..x.len()).step_by(2) {
                let r = x[i + 1] - x[i] * x[i];
                h(i, i, -400.0 * r + 800.0 * x[i] * x[i] + 2.0);
                h(i, i + 1, -400.0 * x[i]);
                h(i + 1, i + 1, 200.0);
            }
        }),
    );
    let mut backtracked = false;
    let mut solver = NewtonSolver::new();
    let r = solver
        .solve_observed(&mut p, &[], &opts(1e-10, 200), &mut |info| {
            backtracked |= info.step_length < 1.0;
        })
        .unwrap();
    show("rosenbrock", &r);
    assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
    assert!(backtracked, "this start needs the line search");
    // Minimiser's Hessian has smallest eigenvalue ~0.4 (dense check below), so
    // ‖x − 1‖ ≲ ‖g‖/0.4 < 1e-9; allow 1e-8.
    for &xi in &p.x {
        assert!((xi - 1.0).abs() < 1e-8, "{xi}");
    }
    let mut h = DMatrix::<f64>::zeros(n, n);
    (p.hess)(&p.x, &mut |i, j, v| {
        h[(i, j)] += v;
        if i != j {
            h[(j, i)] += v;
        }
    });
    assert!(h.symmetric_eigen().eigenvalues.min() > 0.1);
}

/// E = ½(x0 − c0)² + ½(x1 − c1)² + ½k(x0 − x1)² with x0 ≥ 0 and c0 < 0: the constrained
/// minimiser has x0 = 0 (active) and x1 = c1/(1 + k).
#[test]
fn lower_bound_active_at_the_minimiser() {
    let (c0, c1, k) = (-1.0, 2.0, 0.5);
    let mut p = TestProblem::new(
        vec![3.0, -1.0],
        vec![(0, 1)],
        Box::new(move |x| {
            0.5 * (x[0] - c0).powi(2) + 0.5 * (x[1] - c1).powi(2) + 0.5 * k * (x[0] - x[1]).powi(2)
        }),
        Box::new(move |x, g| {
            g[0] = (x[0] - c0) + k * (x[0] - x[1]);
            g[1] = (x[1] - c1) - k * (x[0] - x[1]);
        }),
        Box::new(move |_, h| {
            h(0, 0, 1.0 + k);
            h(1, 1, 1.0 + k);
            h(0, 1, -k);
        }),
    );
    p.lb = Some(vec![0.0, f64::NEG_INFINITY]);
    let r = NewtonSolver::new()
        .solve(&mut p, &[], &opts(1e-12, 50))
        .unwrap();
    show("lower_bound_active_at_the_minimiser", &r);
    assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
    assert_eq!(r.active_bounds, 1);
    assert_eq!(p.x[0], 0.0);
    // Exact arithmetic gives c1/(1+k); a quadratic needs only round-off tolerance.
    assert!((p.x[1] - c1 / (1.0 + k)).abs() < 1e-12, "{}", p.x[1]);
}

/// Same energy with c0 = 2 > 0, starting on the bound x0 = 0: the bound must release and
/// the unconstrained minimiser (solution of the 2×2 system) must be reached.
#[test]
fn lower_bound_releases() {
    let (c0, c1, k) = (2.0, -1.0, 0.5);
    let mut p = TestProblem::new(
        vec![0.0, -1.0 / (1.0 + k)],
        vec![(0, 1)],
        Box::new(move |x| {
            0.5 * (x[0] - c0).powi(2) + 0.5 * (x[1] - c1).powi(2) + 0.5 * k * (x[0] - x[1]).powi(2)
        }),
        Box::new(move |x, g| {
            g[0] = (x[0] - c0) + k * (x[0] - x[1]);
            g[1] = (x[1] - c1) - k * (x[0] - x[1]);
        }),
        Box::new(move |_, h| {
            h(0, 0, 1.0 + k);
            h(1, 1, 1.0 + k);
            h(0, 1, -k);
        }),
    );
    p.lb = Some(vec![0.0, f64::NEG_INFINITY]);
    let r = NewtonSolver::new()
        .solve(&mut p, &[], &opts(1e-12, 50))
        .unwrap();
    show("lower_bound_releases", &r);
    assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
    assert_eq!(r.active_bounds, 0);
    let h = DMatrix::from_row_slice(2, 2, &[1.0 + k, -k, -k, 1.0 + k]);
    let x = h.lu().solve(&DVector::from_vec(vec![c0, c1])).unwrap();
    assert!((p.x[0] - x[0]).abs() < 1e-12 && (p.x[1] - x[1]).abs() < 1e-12);
}

/// E = x⁴/4 − x²/2 + x + ½(y − x)² has a single minimiser, x = y = the real root of
/// x³ − x + 1 = 0; the start x = 0.1 has an indefinite Hessian.
#[test]
fn nonconvex_start_uses_shifts_and_reaches_the_minimum() {
    let mut p = TestProblem::new(
        vec![0.1, 0.1],
        vec![(0, 1)],
        Box::new(|x| x[0].powi(4) / 4.0 - x[0] * x[0] / 2.0 + x[0] + 0.5 * (x[1] - x[0]).powi(2)),
        Box::new(|x, g| {
            g[0] = x[0].powi(3) - x[0] + 1.0 - (x[1] - x[0]);
            g[1] = x[1] - x[0];
        }),
        Box::new(|x, h| {
            h(0, 0, 3.0 * x[0] * x[0] - 1.0 + 1.0);
            h(0, 1, -1.0);
            h(1, 1, 1.0);
        }),
    );
    let r = NewtonSolver::new()
        .solve(&mut p, &[], &opts(1e-12, 100))
        .unwrap();
    show("nonconvex_start_uses_shifts_and_reaches_the_minimum", &r);
    assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
    assert!(r.shifts[0] > 0.0, "start must need a shift: {:?}", r.shifts);
    assert_eq!(*r.shifts.last().unwrap(), 0.0);
    // Real root of x³ − x + 1 (Cardano): −(∛((9+√69)/18) + ∛((9−√69)/18)).
    let s69 = 69f64.sqrt();
    let root = -(((9.0 + s69) / 18.0).cbrt() + ((9.0 - s69) / 18.0).cbrt());
    assert!(
        (p.x[0] - root).abs() < 1e-12 && (p.x[1] - root).abs() < 1e-12,
        "{:?}",
        p.x
    );
}

fn double_well() -> TestProblem {
    // E = (x² − 1)²/4 + y²/2: saddle at the origin, minima at (±1, 0).
    TestProblem::new(
        vec![0.0, 0.0],
        vec![],
        Box::new(|x| (x[0] * x[0] - 1.0).powi(2) / 4.0 + x[1] * x[1] / 2.0),
        Box::new(|x, g| {
            g[0] = x[0].powi(3) - x[0];
            g[1] = x[1];
        }),
        Box::new(|x, h| {
            h(0, 0, 3.0 * x[0] * x[0] - 1.0);
            h(1, 1, 1.0);
        }),
    )
}

/// Starting exactly at the saddle (zero gradient): only the negative-curvature step can
/// leave it; the solver must end at a minimum (±1, 0), and never report convergence at
/// the saddle when the step is disabled.
#[test]
fn saddle_start_escapes_with_negative_curvature_step() {
    let mut p = double_well();
    let r = NewtonSolver::new()
        .solve(&mut p, &[], &opts(1e-12, 100))
        .unwrap();
    show("saddle_start_escapes_with_negative_curvature_step", &r);
    assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
    assert!(r.nc_steps >= 1);
    assert!(
        (p.x[0].abs() - 1.0).abs() < 1e-12 && p.x[1].abs() < 1e-12,
        "{:?}",
        p.x
    );
    let mut p = double_well();
    let o = NewtonOptions {
        negative_curvature: false,
        ..opts(1e-12, 100)
    };
    let r = NewtonSolver::new().solve(&mut p, &[], &o).unwrap();
    show("saddle_start_escapes_with_negative_curvature_step", &r);
    assert_ne!(r.status, NewtonStatus::Converged);
    assert_eq!(p.x, vec![0.0, 0.0]);
}

/// Just off the saddle of the double well (x = 10⁻⁶, no negative-curvature step, shift
/// held at τ = 10 with s = 1): each shifted step is d = −g/(H + 10) ≈ x/9, so plain steps
/// grow x by ≈ 1.11 per iteration (≈ 130 iterations to leave the saddle). Doubling the
/// accepted step while the energy falls (up to 64×) leaves it in a few, to the same
/// minimum x = +1 (the side it leans to).
#[test]
fn indefinite_steps_grow_while_the_energy_falls() {
    let solve = |grow: bool| {
        let mut p = double_well();
        p.x = vec![1e-6, 0.0];
        let o = NewtonOptions {
            negative_curvature: false,
            hessian_scaled_beta: false,
            beta: 10.0,
            beta_min: 10.0,
            grow_indefinite_steps: grow,
            ..opts(1e-12, 400)
        };
        let r = NewtonSolver::new().solve(&mut p, &[], &o).unwrap();
        show("indefinite_steps_grow_while_the_energy_falls", &r);
        assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
        assert!(
            (p.x[0] - 1.0).abs() < 1e-12 && p.x[1].abs() < 1e-12,
            "{:?}",
            p.x
        );
        r.iterations
    };
    let (grown, plain) = (solve(true), solve(false));
    assert!(plain > 100, "plain shifted steps: {plain} iterations");
    assert!(grown < 25, "grown steps: {grown} iterations");
}

/// Unpinned spring chain: translation null space. The springs do relax (all lengths 1),
/// but every factorisation needs a shift, so the status is UnderConstrained, never
/// Converged (docs/design/VALIDATION.md §5).
#[test]
fn translation_null_space_reports_under_constrained() {
    let n = 30;
    let x0: Vec<f64> = (0..n)
        .map(|i| 1.3 * i as f64 + 0.2 * (i as f64).sin())
        .collect();
    let mut p = spring_chain(x0);
    let r = NewtonSolver::new()
        .solve(&mut p, &[], &opts(1e-10, 200))
        .unwrap();
    show("translation_null_space_reports_under_constrained", &r);
    assert_eq!(r.status, NewtonStatus::UnderConstrained, "{r:?}");
    assert!(r.shifts.iter().all(|&t| t > 0.0));
    for w in p.x.windows(2) {
        assert!((w[1] - w[0] - 1.0).abs() < 1e-9);
    }
    // With an iteration budget too short for the patience, it is IndefiniteAtEnd or a
    // plain iteration limit — still not Converged.
    let mut p = spring_chain((0..n).map(|i| 1.3 * i as f64).collect());
    let r = NewtonSolver::new()
        .solve(&mut p, &[], &opts(1e-10, 3))
        .unwrap();
    show("translation_null_space_reports_under_constrained", &r);
    assert_ne!(r.status, NewtonStatus::Converged);
    // Pinning one node removes the null space: converged.
    let r = NewtonSolver::new()
        .solve(&mut p, &[0], &opts(1e-10, 200))
        .unwrap();
    show("translation_null_space_reports_under_constrained", &r);
    assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
}

/// E = x − ln x (+∞ for x ≤ 0), minimiser x = 1. From x = 10 the full Newton step lands
/// at x = −80: the line search must backtrack through infinite energies.
#[test]
fn infinite_energy_region_is_backtracked() {
    let mut p = TestProblem::new(
        vec![10.0],
        vec![],
        Box::new(|x| {
            if x[0] > 0.0 {
                x[0] - x[0].ln()
            } else {
                f64::INFINITY
            }
        }),
        Box::new(|x, g| g[0] = 1.0 - 1.0 / x[0]),
        Box::new(|x, h| h(0, 0, 1.0 / (x[0] * x[0]))),
    );
    let r = NewtonSolver::new()
        .solve(&mut p, &[], &opts(1e-12, 100))
        .unwrap();
    show("infinite_energy_region_is_backtracked", &r);
    assert_eq!(r.status, NewtonStatus::Converged, "{r:?}");
    assert!(p.infinite_evals >= 1);
    // g = 1 − 1/x < 1e-12 ⇒ |x − 1| < ~1e-12.
    assert!((p.x[0] - 1.0).abs() < 1e-11, "{}", p.x[0]);
}

/// factorise_free_hessian + solve_with_last_factor solve H_ff y = r_f exactly (dense LU as
/// the oracle); fixed entries come back as 0.
#[test]
fn last_factor_solves_the_free_block() {
    let n = 12;
    let x0: Vec<f64> = (0..n).map(|i| 1.1 * i as f64).collect();
    let mut p = spring_chain(x0);
    let fixed = [0usize, 7];
    let mut solver = NewtonSolver::new();
    let tau = solver
        .factorise_free_hessian(&mut p, &fixed, &NewtonOptions::default())
        .unwrap();
    assert_eq!(tau, 0.0);
    let mut h = DMatrix::<f64>::zeros(n, n);
    (p.hess)(&p.x, &mut |i, j, v| {
        h[(i, j)] += v;
        if i != j {
            h[(j, i)] += v;
        }
    });
    let free: Vec<usize> = (0..n).filter(|i| !fixed.contains(i)).collect();
    let hff = DMatrix::from_fn(free.len(), free.len(), |a, b| h[(free[a], free[b])]);
    let mut rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 0.7).cos()).collect();
    let rf = DVector::from_iterator(free.len(), free.iter().map(|&i| rhs[i]));
    let y = hff.lu().solve(&rf).unwrap();
    solver.solve_with_last_factor(&mut rhs).unwrap();
    assert_eq!((rhs[0], rhs[7]), (0.0, 0.0));
    // Condition number of this 10×10 chain block is O(100): 1e-12 relative is ample.
    for (a, &i) in free.iter().enumerate() {
        assert!(
            (rhs[i] - y[a]).abs() < 1e-12 * y.amax(),
            "{} vs {}",
            rhs[i],
            y[a]
        );
    }
    assert!(solver.solve_with_last_factor(&mut [0.0; 3]).is_err());
}

/// The Lanczos norm estimate is within its 1e-2 tolerance of the exact spectral
/// norm (dense symmetric eigen-decomposition as the oracle), for an indefinite matrix.
#[test]
fn lanczos_norm_matches_dense_spectral_norm() {
    let n = 40;
    let mut entries = Vec::new();
    for i in 0..n {
        entries.push((i, i));
        if i + 1 < n {
            entries.push((i, i + 1));
        }
        if i + 5 < n {
            entries.push((i, i + 5));
        }
    }
    let p = SymmetricPattern::from_entries(n, entries).unwrap();
    let mut v = vec![0.0; p.nnz()];
    let mut dense = DMatrix::<f64>::zeros(n, n);
    for c in 0..n {
        for s in p.col_ptr()[c]..p.col_ptr()[c + 1] {
            let r = p.row_idx()[s];
            let val = ((r * 7 + c * 3) as f64).sin() * if r == c { 3.0 } else { 1.0 };
            v[s] = val;
            dense[(r, c)] = val;
            dense[(c, r)] = val;
        }
    }
    let exact = dense.symmetric_eigen().eigenvalues.amax();
    let mask = vec![false; n];
    let (mut a, mut b, mut c) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    let est = lanczos_norm(
        &p,
        &v,
        &mask,
        &mut a,
        &mut b,
        &mut c,
        &NewtonOptions::default(),
    );
    println!("Lanczos ‖A‖₂ estimate {est} vs exact {exact}");
    // The spec's tolerance (1e-2 relative). Ritz values lie inside the spectrum, so the
    // estimate is also a lower bound up to round-off.
    assert!(
        est <= exact * (1.0 + 1e-10) && est > (1.0 - 1e-2) * exact,
        "{est} vs {exact}"
    );
}

#[test]
fn invalid_input_is_an_error_not_a_panic() {
    let mut p = spring_chain(vec![0.0, 1.0, 2.0]);
    let mut s = NewtonSolver::new();
    assert!(matches!(
        s.solve(&mut p, &[5], &NewtonOptions::default()),
        Err(SolveError::FixedIndexOutOfRange { index: 5, n: 3 })
    ));
    let bad = NewtonOptions {
        armijo_c1: 2.0,
        ..NewtonOptions::default()
    };
    assert!(s.solve(&mut p, &[], &bad).is_err());
    // Everything fixed: trivially converged, state untouched.
    let r = s
        .solve(&mut p, &[0, 1, 2], &NewtonOptions::default())
        .unwrap();
    show("invalid_input_is_an_error_not_a_panic", &r);
    assert_eq!((r.status, r.iterations), (NewtonStatus::Converged, 0));
}

/// Quadratic E = ½xᵀAx − bᵀx with variable 3 fixed: the equilibrium x_f(x_3) is affine, so
/// the first-order sensitivity must predict a re-solve after moving x_3 exactly (up to the
/// solves' round-off), and match the dense formula −A_ff⁻¹ A_f3.
#[test]
fn first_order_sensitivity_predicts_the_moved_equilibrium() {
    let n = 8;
    let mut a = DMatrix::<f64>::zeros(n, n);
    for i in 0..n {
        a[(i, i)] = 4.0 + i as f64 * 0.1;
        if i + 1 < n {
            a[(i, i + 1)] = -1.0;
            a[(i + 1, i)] = -1.0;
        }
        if i + 3 < n {
            a[(i, i + 3)] = 0.5;
            a[(i + 3, i)] = 0.5;
        }
    }
    let b: Vec<f64> = (0..n).map(|i| (i as f64).cos()).collect();
    let entries = (0..n)
        .flat_map(|i| (i..n).map(move |j| (i, j)))
        .filter(|&(i, j)| a[(i, j)] != 0.0)
        .collect();
    let (a1, a2, a3, b1, b2) = (a.clone(), a.clone(), a.clone(), b.clone(), b.clone());
    let mut p = TestProblem::new(
        vec![0.0; n],
        entries,
        Box::new(move |x| {
            let xv = DVector::from_column_slice(x);
            0.5 * xv.dot(&(&a1 * &xv)) - xv.dot(&DVector::from_column_slice(&b1))
        }),
        Box::new(move |x, g| {
            let gv = &a2 * DVector::from_column_slice(x) - DVector::from_column_slice(&b2);
            g.copy_from_slice(gv.as_slice());
        }),
        Box::new(move |_, h| {
            for j in 0..a3.ncols() {
                for i in 0..=j {
                    if a3[(i, j)] != 0.0 {
                        h(i, j, a3[(i, j)]);
                    }
                }
            }
        }),
    );
    let fixed = [3usize];
    let mut solver = NewtonSolver::new();
    assert!(solver
        .solve(&mut p, &fixed, &opts(1e-12, 10))
        .unwrap()
        .converged());
    let x0 = p.x.clone();
    let mut sens = vec![0.0; n];
    solver.first_order_sensitivity(3, &mut sens).unwrap();
    assert_eq!(solver.last_shift(), Some(0.0));
    let delta = 0.25;
    let mut x = x0.clone();
    x[3] += delta;
    p.set_vars(&x);
    assert!(solver
        .solve(&mut p, &fixed, &opts(1e-12, 10))
        .unwrap()
        .converged());
    let free: Vec<usize> = (0..n).filter(|&i| i != 3).collect();
    let aff = DMatrix::from_fn(n - 1, n - 1, |r, c| a[(free[r], free[c])]);
    let af3 = DVector::from_iterator(n - 1, free.iter().map(|&i| a[(i, 3)]));
    let dense = -aff.lu().solve(&af3).unwrap();
    // Well-conditioned 7×7 (diagonally dominant): 1e-12 covers both solves' round-off.
    for (k, &i) in free.iter().enumerate() {
        assert!((sens[i] - dense[k]).abs() < 1e-12);
        assert!((p.x[i] - (x0[i] + delta * sens[i])).abs() < 1e-12);
    }
    assert_eq!(sens[3], 0.0);
}

/// H = diag(1, −1) with metric diag(1, 0): no shift τ·s·M can fix the second pivot, so
/// the schedule must stop at τ > 10⁸⁰ with ShiftOverflow.
#[test]
fn hopeless_indefiniteness_reports_shift_overflow() {
    let mut p = TestProblem::new(
        vec![0.5, 0.5],
        vec![],
        Box::new(|x| 0.5 * x[0] * x[0] - 0.5 * x[1] * x[1]),
        Box::new(|x, g| {
            g[0] = x[0];
            g[1] = -x[1];
        }),
        Box::new(|_, h| {
            h(0, 0, 1.0);
            h(1, 1, -1.0);
        }),
    );
    p.metric_diag = Some(vec![1.0, 0.0]);
    let r = NewtonSolver::new()
        .solve(&mut p, &[], &opts(1e-10, 10))
        .unwrap();
    show("hopeless_indefiniteness_reports_shift_overflow", &r);
    assert_eq!(r.status, NewtonStatus::ShiftOverflow);
    // Attempts: τ = 0, then τ = 1e-8·4^k for every k with 1e-8·4^k ≤ 1e80, i.e.
    // k ≤ log₄(1e88) = 146.2 → k = 0..=146: 1 + 147 = 148 factorisations.
    assert_eq!(r.factorisations, 148);
    assert_eq!(p.x, vec![0.5, 0.5]);
}

#[test]
fn smallest_generalised_eigenpair_matches_a_dense_solve() {
    // A chain of springs of varied stiffness with varied masses, its first variable fixed:
    // H tridiagonal, M diagonal; μ_min from the dense symmetric problem M^{-1/2} H M^{-1/2}.
    let n = 30;
    let k: Vec<f64> = (0..n).map(|i| 1.0 + 0.3 * (i as f64 * 0.7).sin()).collect();
    let m: Vec<f64> = (0..n).map(|i| 0.5 + 0.2 * (i as f64 * 1.3).cos()).collect();
    let mut entries = Vec::new();
    for i in 0..n {
        entries.push((i, i));
        if i + 1 < n {
            entries.push((i, i + 1));
        }
    }
    let hess = {
        let k = k.clone();
        move |_x: &[f64], sink: &mut dyn FnMut(usize, usize, f64)| {
            // Spring i joins variable i to i + 1 (the last one's free end is 0-anchored).
            for i in 0..n {
                sink(i, i, k[i]);
                if i + 1 < n {
                    sink(i + 1, i + 1, k[i]);
                    sink(i, i + 1, -k[i]);
                }
            }
        }
    };
    let mut p = TestProblem::new(
        vec![0.0; n],
        entries,
        Box::new(|_| 0.0),
        Box::new(|_, g| g.fill(0.0)),
        Box::new(hess),
    );
    p.metric_diag = Some(m.clone());
    let mut solver = NewtonSolver::new();
    let opts = NewtonOptions::default();
    let pair = solver
        .smallest_generalised_eigenpair(&mut p, &[0], &opts, 2000, 1e-10)
        .unwrap();
    assert!(pair.converged, "{pair:?}");

    // Dense reference on the free variables 1..n.
    let mut h = DMatrix::<f64>::zeros(n, n);
    for i in 0..n {
        h[(i, i)] += k[i];
        if i + 1 < n {
            h[(i + 1, i + 1)] += k[i];
            h[(i, i + 1)] -= k[i];
            h[(i + 1, i)] -= k[i];
        }
    }
    let free = n - 1;
    let scaled = DMatrix::from_fn(free, free, |a, b| {
        h[(a + 1, b + 1)] / (m[a + 1] * m[b + 1]).sqrt()
    });
    let mu_min = scaled.symmetric_eigenvalues().min();
    assert!(
        (pair.value - mu_min).abs() <= 1e-9 * mu_min,
        "{} against {mu_min}",
        pair.value
    );
    // The mode is M-normalised, 0 on the fixed variable, and an eigenvector.
    assert_eq!(pair.vector[0], 0.0);
    let v = DVector::from_column_slice(&pair.vector);
    let mv: f64 = (0..n).map(|i| m[i] * v[i] * v[i]).sum();
    assert!((mv - 1.0).abs() < 1e-12);
    let hv = &h * &v;
    for i in 1..n {
        assert!((hv[i] - pair.value * m[i] * v[i]).abs() < 1e-7, "row {i}");
    }

    // An indefinite Hessian (an unstable state) has no stiffness: refused.
    let mut unstable = TestProblem::new(
        vec![0.0; 2],
        vec![(0, 0), (1, 1)],
        Box::new(|_| 0.0),
        Box::new(|_, g| g.fill(0.0)),
        Box::new(|_, sink| {
            sink(0, 0, 1.0);
            sink(1, 1, -1.0);
        }),
    );
    assert!(matches!(
        solver.smallest_generalised_eigenpair(&mut unstable, &[], &opts, 100, 1e-10),
        Err(SolveError::FactorisationFailed(_))
    ));
}
