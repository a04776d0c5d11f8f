//! The flatten stage on the shipped surfaces (measured numbers in docs/validation.md).

use super::*;

fn saddle() -> BSplineSurface {
    crate::testing::saddle_surface()
}

fn acrylic() -> Material {
    crate::testing::acrylic_material()
}

fn report(name: &str, f: &Flattened) {
    let p = &f.planarisation;
    let (first, last) = (
        p.rows.first().unwrap().values,
        p.rows.last().unwrap().values,
    );
    eprintln!(
        "{name}: {:?} after {} iterations ({} evaluations) in {:.2} s; E_eq {:.3e} → {:.3e}; length error {:.3} % → {:.3} %; min constraint {:.3e}; ᾱ_t {:.4}",
        p.status,
        p.iterations,
        p.evaluations,
        p.wall_time_s,
        first.equilibrium,
        last.equilibrium,
        100.0 * first.geometric.mean_relative_length_error,
        100.0 * last.geometric.mean_relative_length_error,
        p.min_constraint,
        f.target_angle
    );
}

/// The acceptance of issue 12 after flattening: every quad and corner constraint satisfied,
/// the mean segment-length error ≤ 2 % and `E_eq` at least 10× below its start.
fn assert_flattened(f: &Flattened) {
    let p = &f.planarisation;
    let (first, last) = (
        p.rows.first().unwrap().values,
        p.rows.last().unwrap().values,
    );
    assert!(p.min_constraint >= 0.0, "{}", p.min_constraint);
    assert!(
        last.geometric.mean_relative_length_error <= 0.02,
        "{}",
        last.geometric.mean_relative_length_error
    );
    assert!(
        10.0 * last.equilibrium <= first.equilibrium,
        "{} → {}",
        first.equilibrium,
        last.equilibrium
    );
    // The design: one interior control point per segment, zero offsets, joints at c*.
    let network = &f.design.network;
    assert_eq!(network.num_offsets(), network.num_segments());
    assert!(f.design.offsets().iter().all(|&o| o == 0.0));
    assert_eq!(f.design.joint_xy(0), p.flat[0]);
    // ᾱ_t = mean surface joint angle + 0.1 lies between the flat angle and π.
    assert!(f.target_angle > 0.1 && f.target_angle < std::f64::consts::PI);
    assert_eq!(f.target_joints.len(), network.num_joints);
}

/// Saddle, square 7 × 7 with the paper's default weights (measured: 1000 iterations, 16.5 % →
/// 0.14 % length error, E_eq 2.6e−2 → 4.7e−6).
#[test]
fn saddle_square_flattens_with_the_default_weights() {
    let options = FlattenOptions::new(FlattenTopology::Square, [7, 7]);
    let f = flatten(&saddle(), &acrylic(), &options, &mut |_, _| {}).unwrap();
    report("saddle square", &f);
    assert_flattened(&f);
    assert_eq!(f.design.network.num_joints, 49);
}

/// Saddle, rhombus topology on a 7 × 7 lattice (21 joints: the 25 even lattice points minus the 4 lone corners; measured 11.3 % → 0.009 %).
#[test]
fn saddle_rhombus_flattens_with_the_default_weights() {
    let options = FlattenOptions::new(FlattenTopology::Rhombus, [7, 7]);
    let f = flatten(&saddle(), &acrylic(), &options, &mut |_, _| {}).unwrap();
    report("saddle rhombus", &f);
    assert_flattened(&f);
    assert_eq!(f.design.network.num_joints, 21);
}

/// Given the iterations, the rhombus planarisation settles on its own ftol rule (measured: at
/// 1822 iterations, length error 0.0054 %): its objective falls towards zero, so the change is
/// measured against the starting objective too; relative to the current value alone it never
/// settled within 20000 iterations.
#[test]
fn saddle_rhombus_settles_on_its_ftol_given_the_iterations() {
    let mut options = FlattenOptions::new(FlattenTopology::Rhombus, [7, 7]);
    options.max_iterations = 5000;
    let f = flatten(&saddle(), &acrylic(), &options, &mut |_, _| {}).unwrap();
    report("saddle rhombus, 5000 iterations", &f);
    assert_flattened(&f);
    let p = &f.planarisation;
    assert!(p.status.is_converged(), "{:?}", p.status);
    assert!(
        p.iterations > 1000 && p.iterations < 5000,
        "{}",
        p.iterations
    );
}

/// Double bumps 8 × 5 with the highest joint's uv pinned and w_eq 1e−1 (the shipped job's
/// settings; with the default 1e−2 E_eq falls only 5.4×, recorded in docs/validation.md).
#[test]
fn double_bumps_flatten_with_the_shipped_settings() {
    let (n_u, n_v) = crate::geom::surface_examples::DOUBLE_BUMPS_NET;
    let surface =
        BSplineSurface::bicubic(n_u, n_v, crate::geom::surface_examples::double_bumps_net())
            .unwrap();
    let mut options = FlattenOptions::new(FlattenTopology::Square, [8, 5]);
    options.pin = FlattenPin::Highest;
    options.weights.equilibrium = 1e-1;
    let f = flatten(&surface, &acrylic(), &options, &mut |_, _| {}).unwrap();
    report("double bumps", &f);
    assert_flattened(&f);
    assert_eq!(f.pinned.len(), 1);
    let top = f.pinned[0];
    assert_eq!(f.planarisation.uv[top], f.start.uv[top]);
}

/// The paper convention converts E_len's and E_bnd's sums into the terms' means: the applied
/// length weight is w·2·N_s·(ℓ_min/l̄0)², the others unchanged; the reference convention passes
/// the weights through.
#[test]
fn paper_weights_convert_to_the_reference_normalisation() {
    let options = FlattenOptions::new(FlattenTopology::Square, [4, 4]);
    let (network, _) = topology_network(&options).unwrap();
    let topology = PlanarisationTopology::from_network(&network).unwrap();
    // A flat unit grid as the surface: every curve has length 3, ℓ_min = 3 = l̄0.
    let x: Vec<[f64; 3]> = (0..16)
        .map(|j| [(j % 4) as f64, (j / 4) as f64, 0.0])
        .collect();
    let w = applied_weights(&options, &topology, 3.0, &x);
    assert_eq!(topology.segments.len(), 24);
    assert!((w.length - 5e3 * 2.0 * 24.0).abs() < 1e-9);
    assert!((w.boundary - 5.0 * topology.curve_ends.len() as f64).abs() < 1e-12);
    assert_eq!(w.angle_spread, 5.0);
    assert_eq!(w.equilibrium, 1e-2);
    let reference = FlattenOptions {
        convention: WeightConvention::Reference,
        ..options
    };
    assert_eq!(
        applied_weights(&reference, &topology, 3.0, &x),
        reference.weights
    );
}

/// A net collapsed onto a line has no surface to flatten: one error naming the grid's start.
#[test]
fn a_collapsed_surface_is_refused() {
    let points: Vec<Vector3<f64>> = (0..16)
        .map(|i| Vector3::new((i / 4) as f64, 0.0, 0.0))
        .collect();
    let surface = BSplineSurface::bicubic(4, 4, points).unwrap();
    let options = FlattenOptions::new(FlattenTopology::Square, [4, 4]);
    let e = flatten(&surface, &acrylic(), &options, &mut |_, _| {}).unwrap_err();
    assert!(matches!(e, FlattenError::Start(_)), "{e}");
    assert_eq!(e.option(), "grid");
}

/// Grids outside the range are refused before anything runs.
#[test]
fn grid_out_of_range_is_refused() {
    let options = FlattenOptions::new(FlattenTopology::Square, [1, 7]);
    let e = flatten(&saddle(), &acrylic(), &options, &mut |_, _| {}).unwrap_err();
    assert_eq!(e.option(), "grid");
}

/// The solver choice of issue 12: the trust-region SQP with clarabel QPs against the
/// augmented-Lagrangian L-BFGS on the same saddle-square planarisation (same start, terms and
/// constraints). Both must end feasible within the length bound; the numbers are in
/// docs/validation.md. Ignored (about a minute):
/// `cargo test --release --features sqp -- --ignored sqp`.
#[cfg(feature = "sqp")]
#[test]
#[ignore]
fn sqp_and_augmented_lagrangian_on_the_saddle_square() {
    use crate::solve::optimise::OptProblem;
    use crate::solve::sqp::{sqp, SqpOptions};
    let options = FlattenOptions::new(FlattenTopology::Square, [7, 7]);
    let al = flatten(&saddle(), &acrylic(), &options, &mut |_, _| {}).unwrap();
    report("augmented Lagrangian", &al);
    let mut prepared = prepare(&saddle(), &acrylic(), &options).unwrap();
    let x0 = prepared.problem.start().to_vec();
    let r = sqp(&mut prepared.problem, &x0, &SqpOptions::default()).unwrap();
    let mut grad = vec![0.0; x0.len()];
    prepared.problem.evaluate(&r.x, &mut grad).unwrap();
    let v = *prepared.problem.last_values().unwrap();
    eprintln!(
        "SQP: {:?} after {} iterations ({} accepted, {} evaluations, {} failed) in {:.2} s ({:.2} s in clarabel); objective {:.6e} (AL {:.6e}); length error {:.3} %; E_eq {:.3e}; min constraint {:.3e}",
        r.status,
        r.iterations,
        r.accepted,
        r.evaluations,
        r.failed_evaluations,
        r.wall_time_s,
        r.qp_time_s,
        r.objective,
        al.planarisation.rows.last().unwrap().values.objective,
        100.0 * v.geometric.mean_relative_length_error,
        v.equilibrium,
        r.min_constraint
    );
    assert!(r.min_constraint >= -1e-8);
    assert!(v.geometric.mean_relative_length_error <= 0.02);
}
