//! Tests of the spline-design fit (docs/design/MATH.md §8.11) on the reference linkages.

use std::time::Instant;

use super::*;
use crate::geom::network::Family;
use crate::import::cshell::read_cshell_design;
use crate::import::linkage::{read_reference_linkage, ReferenceLinkage};

pub(crate) use crate::testing::test_data as data;

fn reference(model: &str) -> ReferenceLinkage {
    read_reference_linkage(&data(&format!("{model}/flat_initial.json.gz"))).expect("linkage reads")
}

/// Fits and prints what the tests assert on (run with `--nocapture` to see it).
pub(crate) fn fit_and_report(label: &str, flat: &FlatDesign, options: &FitOptions) -> DesignFit {
    let t = Instant::now();
    let fit = fit_design(flat, options).expect("fit succeeds");
    eprintln!(
        "{label}: {:?} after {} iterations in {:.2?}; κ̄ max {:.3e} rms {:.3e} (scale {:.4e}, \
         initial max {:.3e}); L max {:.3e} rms {:.3e} (scale {:.4e}, initial max {:.3e})",
        fit.stop,
        fit.iterations,
        t.elapsed(),
        fit.kappa_max_abs,
        fit.kappa_rms,
        fit.kappa_scale,
        fit.initial_kappa_max_abs,
        fit.length_max_abs,
        fit.length_rms,
        fit.length_scale,
        fit.initial_length_max_abs,
    );
    fit
}

/// Every stored segment appears exactly once, and the family of each design segment is the
/// reference's own label (`segments_A` → A).
fn assert_map_and_families(fit: &DesignFit, labels: &[Option<Family>]) {
    let mut seen = vec![false; labels.len()];
    for (seg, &(s, _)) in fit.design.network.segments().iter().zip(&fit.segment_map) {
        assert!(!seen[s], "stored segment {s} mapped twice");
        seen[s] = true;
        assert_eq!(
            Some(fit.design.network.curves[seg.curve].family),
            labels[s],
            "segment {s}"
        );
    }
    assert!(seen.iter().all(|&x| x), "every stored segment is mapped");
}

/// Largest distance between corresponding control points of two designs on the same joints,
/// matching curves by their joint sequence (either direction). Panics if a curve of `a` has no
/// counterpart in `b`.
pub(crate) fn control_point_distance(
    a: &PlanarDesign,
    b: &PlanarDesign,
    spline: SplineMapOptions,
) -> f64 {
    let (ma, mb) = (
        SplineMap::for_design(a, spline).unwrap(),
        SplineMap::for_design(b, spline).unwrap(),
    );
    let (ca, cb) = (
        ma.control_points(&a.q).unwrap(),
        mb.control_points(&b.q).unwrap(),
    );
    let mut worst = 0.0f64;
    for (c, curve) in a.network.curves.iter().enumerate() {
        let rev: Vec<usize> = curve.joints.iter().rev().copied().collect();
        let (d, reversed) = b
            .network
            .curves
            .iter()
            .enumerate()
            .find_map(|(d, other)| {
                (other.joints == curve.joints)
                    .then_some((d, false))
                    .or((other.joints == rev).then_some((d, true)))
            })
            .unwrap_or_else(|| panic!("curve {c} has no counterpart"));
        let pa: Vec<[f64; 3]> = ma
            .curve_control_point_ids(c)
            .iter()
            .map(|&i| ca[i])
            .collect();
        let mut pb: Vec<[f64; 3]> = mb
            .curve_control_point_ids(d)
            .iter()
            .map(|&i| cb[i])
            .collect();
        if reversed {
            pb.reverse();
        }
        assert_eq!(pa.len(), pb.len(), "curve {c}: control-point count");
        for (x, y) in pa.iter().zip(&pb) {
            worst = worst.max((x[0] - y[0]).hypot(x[1] - y[1]));
        }
    }
    worst
}

/// dome02's flat linkage is the flat state of the design in `cshell_initial.json.gz` (2 interior
/// control points per segment), so the fit must find that design again.
///
/// Measured (debug profile = opt-level 2, 2 cores): SmallStep after 4 iterations, ~35 ms;
/// κ̄ max 3.2e-14 / rms 6.5e-15 (max |κ̄| 0.116), L max 1.2e-14 / rms 2.7e-15 (mean L 8.35);
/// initial guess κ̄ max 3.8e-3, L max 3.7e-3; joints within 7.2e-15 and control points within
/// 1.1e-14 of the design's. This is the round-off level of the map itself (MATH.md §1: the
/// stored rest state is reproduced to 4e-14). Bounds: ~10× the measurement.
#[test]
fn dome02_fit_recovers_the_design() {
    let r = reference("dome02");
    let flat = r.to_flat_design();
    let file = read_cshell_design(&data("dome02/cshell_initial.json.gz")).unwrap();
    let options = FitOptions::default();
    assert_eq!(options.spline, file.spline_map_options());
    let fit = fit_and_report("dome02", &flat, &options);
    assert!(fit.converged, "{:?}", fit.stop);
    assert!(fit.iterations <= 10);
    assert_map_and_families(&fit, &r.segment_families());
    // The reference stores the rest state of the design to round-off (MATH.md §1: 4e-14).
    assert!(fit.kappa_max_abs < 3e-13, "{}", fit.kappa_max_abs);
    assert!(fit.length_max_abs < 1e-13, "{}", fit.length_max_abs);
    assert!(fit.kappa_rms <= fit.kappa_max_abs && fit.length_rms <= fit.length_max_abs);
    // The initial guess is close but not exact; the iteration does the rest.
    assert!(fit.initial_kappa_max_abs > 1e3 * fit.kappa_max_abs);
    assert!(fit.initial_kappa_max_abs < 0.1 * fit.kappa_scale);

    // Same joints (rest layout = design joints), same offsets up to curve order/orientation.
    let dj = (0..flat.num_joints)
        .map(|j| {
            let (a, b) = (fit.design.joint_xy(j), file.design.joint_xy(j));
            (a[0] - b[0]).hypot(a[1] - b[1])
        })
        .fold(0.0, f64::max);
    let dc = control_point_distance(&fit.design, &file.design, options.spline);
    eprintln!("dome02: joints within {dj:.2e}, control points within {dc:.2e}");
    assert!(dj < 1e-13, "{dj}");
    assert!(dc < 1e-12, "{dc}");
    // dome02's segments follow its curves, so the recovered network is the design's own.
    assert_eq!(fit.design.network, file.design.network);
    assert!(fit
        .segment_map
        .iter()
        .enumerate()
        .all(|(i, &m)| m == (i, false)));
}

/// torus_symmetric (242 joints, 44 rods of 10 segments): the stored layout is fitted with two
/// interior control points per segment.
///
/// Measured (debug profile = opt-level 2, 2 cores): SmallStep after 4 iterations, ~0.56 s;
/// κ̄ max 5.3e-14 / rms 9.1e-15 (max |κ̄| 0.235), L max 6.2e-15 / rms 1.4e-15 (mean L 3.55);
/// initial guess κ̄ max 3.0e-3, L max 1.1e-3. So the torus's stored rest state, too, is the
/// image of a spline design with two interior control points per segment, to round-off.
/// Bounds: κ̄ below 2e-12 × max |κ̄| (4.7e-13, 9× the measurement), L below 2e-14 × mean L
/// (7.1e-14, 11×). With the joints at the stored flat-equilibrium positions instead (moved by
/// up to 0.13) the best fit is far worse: κ̄ max 4.4e-5, L max 1.1e-3 (SmallGradient, 4
/// iterations).
#[test]
fn torus_fit_reproduces_the_stored_rest_state() {
    let r = reference("torus_symmetric");
    let flat = r.to_flat_design();
    assert_eq!((flat.num_joints, flat.num_rods), (242, 44));
    let fit = fit_and_report("torus_symmetric", &flat, &FitOptions::default());
    assert!(fit.converged, "{:?}", fit.stop);
    assert_map_and_families(&fit, &r.segment_families());
    assert_eq!(fit.design.network.curves.len(), 44);
    assert!(fit
        .design
        .network
        .curves
        .iter()
        .all(|c| c.num_segments() == 10 && c.interior_control_points == vec![2; 10]));
    assert!(
        fit.kappa_max_abs < 2e-12 * fit.kappa_scale,
        "{}",
        fit.kappa_max_abs
    );
    assert!(
        fit.length_max_abs < 2e-14 * fit.length_scale,
        "{}",
        fit.length_max_abs
    );
    // The stored flat equilibrium moved the joints (by up to 0.13) away from the rest layout;
    // fixing the joints there instead leaves a real misfit, which the default avoids.
    let stored = FitOptions {
        joints: JointPlacement::Stored,
        ..FitOptions::default()
    };
    let off = fit_and_report("torus_symmetric, stored joints", &flat, &stored);
    assert!(off.converged);
    assert!(off.kappa_max_abs > 1e-5 && off.length_max_abs > 1e-4);
}

/// Without labels the families are derived by alternation and agree with the reference's; a
/// segment stored backwards is traversed reversed (its κ̄ list reversed and negated) and the fit
/// is unchanged.
#[test]
fn unlabelled_and_reversed_segments_fit_the_same() {
    let r = reference("dome02");
    let base = fit_design(&r.to_flat_design(), &FitOptions::default()).unwrap();

    let mut flat = r.to_flat_design();
    for seg in &mut flat.segments {
        seg.family = None;
    }
    let s = 3;
    let seg = &mut flat.segments[s];
    std::mem::swap(&mut seg.start_joint, &mut seg.end_joint);
    seg.rest_polyline.reverse();
    seg.rest_kappa.reverse();
    for k in &mut seg.rest_kappa {
        *k = -*k;
    }
    let fit = fit_design(&flat, &FitOptions::default()).unwrap();
    assert_map_and_families(&fit, &r.segment_families());
    assert_eq!(fit.segment_map[s], (s, true));
    assert_eq!(fit.design.network, base.design.network);
    let dq = fit
        .design
        .q
        .iter()
        .zip(&base.design.q)
        .map(|(a, b)| (a - b).abs())
        .fold(0.0, f64::max);
    assert!(dq < 1e-12, "{dq}");
    assert!(fit.kappa_max_abs < 3e-13 && fit.length_max_abs < 1e-13);
}

/// Zero interior control points are supported: no unknowns, the joint-only splines are
/// evaluated. dome02's curves are then visibly off (measured κ̄ max 5.5e-2 of 0.116, L max
/// 6.1e-2 of 8.35).
#[test]
fn zero_interior_control_points_only_evaluate() {
    let flat = reference("dome02").to_flat_design();
    let options = FitOptions {
        interior_control_points: 0,
        ..FitOptions::default()
    };
    let fit = fit_and_report("dome02, no interior control points", &flat, &options);
    assert_eq!(
        (fit.stop, fit.iterations, fit.converged),
        (FitStop::NoUnknowns, 0, true)
    );
    assert!(fit.design.offsets().is_empty());
    assert_eq!(fit.kappa_max_abs, fit.initial_kappa_max_abs);
    assert!(fit.kappa_max_abs > 1e-2 && fit.length_max_abs > 1e-2);
}

#[test]
fn bad_inputs_are_reported() {
    let flat = reference("dome02").to_flat_design();
    let default = FitOptions::default();

    let options = FitOptions {
        spline: SplineMapOptions {
            subdivision: 8,
            mult: 5,
        },
        ..default
    };
    let err = fit_design(&flat, &options).unwrap_err();
    assert_eq!(
        err,
        FitError::Subdivision {
            stored: 10,
            requested: 8
        }
    );
    assert!(err.to_string().contains("S = 10") && err.to_string().contains("S = 8"));

    let mut f = flat.clone();
    f.segments[0].start_joint = usize::MAX;
    let err = fit_design(&f, &default).unwrap_err();
    assert_eq!(err, FitError::Rods(FlatDesignError::FreeEnd { segment: 0 }));
    assert!(err.to_string().contains("free end"), "{err}");

    let mut f = flat.clone();
    f.segments[5].rest_kappa.pop();
    assert_eq!(
        fit_design(&f, &default).unwrap_err(),
        FitError::SegmentData {
            segment: 5,
            what: "rest_kappa",
            got: 8,
            expected: 9,
            subdivision: 10
        }
    );

    let mut f = flat.clone();
    f.segments[7].rest_length = -1.0;
    assert!(matches!(
        fit_design(&f, &default),
        Err(FitError::NonPositiveLength { segment: 7, .. })
    ));
    let mut f = flat.clone();
    f.segments[2].rest_kappa[4] = f64::NAN;
    assert!(matches!(
        fit_design(&f, &default),
        Err(FitError::NonFinite {
            segment: 2,
            what: "rest_kappa"
        })
    ));

    // Rod 0 (family A) labelled B: its joints then have two B rods and no A rod.
    let mut f = flat.clone();
    for seg in f.segments.iter_mut().filter(|s| s.rod == 0) {
        seg.family = Some(Family::B);
    }
    assert!(matches!(
        fit_design(&f, &default),
        Err(FitError::Network(_))
    ));

    for (options, name) in [
        (
            FitOptions {
                tolerance: 0.0,
                ..default
            },
            "tolerance",
        ),
        (
            FitOptions {
                tolerance: f64::NAN,
                ..default
            },
            "tolerance",
        ),
        (
            FitOptions {
                max_iterations: 0,
                ..default
            },
            "max_iterations",
        ),
        (
            FitOptions {
                interior_control_points: 65,
                ..default
            },
            "interior_control_points",
        ),
        (
            FitOptions {
                spline: SplineMapOptions {
                    subdivision: 10,
                    mult: 0,
                },
                ..default
            },
            "spline.mult",
        ),
    ] {
        let err = options.validate().unwrap_err();
        assert!(
            matches!(err, FitError::Option { name: n, .. } if n == name),
            "{err}"
        );
        assert_eq!(fit_design(&flat, &options).unwrap_err(), err);
    }
    assert_eq!(default.validate(), Ok(()));
}

/// An iteration cap is honoured and reported as not converged.
#[test]
fn iteration_cap_is_reported() {
    let flat = reference("dome02").to_flat_design();
    let options = FitOptions {
        max_iterations: 1,
        ..FitOptions::default()
    };
    let fit = fit_design(&flat, &options).unwrap();
    assert_eq!(
        (fit.stop, fit.iterations, fit.converged),
        (FitStop::MaxIterations, 1, false)
    );
    assert!(fit.kappa_max_abs < fit.initial_kappa_max_abs);
}

/// The damping makes the iteration safe from a poor start: from zero offsets (straight-chord
/// control points; κ̄ initially off by 0.29, L by 0.11) it still reaches dome02's design.
/// Measured: SmallStep after 5 iterations, κ̄ max 3.8e-14, L max 1.1e-14.
#[test]
fn damped_iteration_converges_from_zero_offsets() {
    let r = reference("dome02");
    let file = read_cshell_design(&data("dome02/cshell_initial.json.gz")).unwrap();
    let options = FitOptions::default();
    let t = Instant::now();
    let fit = fit_design_from(&r.to_flat_design(), &options, InitialGuess::Zero).unwrap();
    eprintln!(
        "dome02 from zero offsets: {:?} after {} iterations in {:.2?}; κ̄ max {:.3e} (initial \
         {:.3e}), L max {:.3e} (initial {:.3e})",
        fit.stop,
        fit.iterations,
        t.elapsed(),
        fit.kappa_max_abs,
        fit.initial_kappa_max_abs,
        fit.length_max_abs,
        fit.initial_length_max_abs
    );
    assert!(fit.converged, "{:?}", fit.stop);
    assert!(fit.kappa_max_abs < 3e-13 && fit.length_max_abs < 1e-13);
    let dc = control_point_distance(&fit.design, &file.design, options.spline);
    assert!(dc < 1e-12, "{dc}");
}

/// The fitted torus made exactly 22-fold symmetric has 42 of its 44 curves as rigid copies of
/// the two others; the spline map then evaluates only those two and must give the same `p` and
/// Jacobian as a map that evaluates every curve (to round-off: a copy's values are its
/// source's, computed from coordinates turned by 2πk/22). A design perturbed off the symmetry
/// is evaluated curve by curve again, bit for bit as without copies.
#[test]
fn rigid_copies_of_the_symmetric_torus_reproduce_the_full_spline_map() {
    use crate::design::reduce::{Symmetry, SymmetryReducer};
    let fit = fit_design(
        &reference("torus_symmetric").to_flat_design(),
        &FitOptions::default(),
    )
    .expect("fit succeeds");
    let reducer = SymmetryReducer::new(
        &fit.design,
        &Symmetry::Radial {
            order: 22,
            centre: None,
        },
    )
    .expect("the torus is 22-fold symmetric");
    let q = reducer
        .expand(&reducer.reduce(&fit.design.q).unwrap())
        .unwrap();
    let options = SplineMapOptions::default();
    let full = SplineMap::for_design(&fit.design, options).unwrap();
    let mut copies = full.clone();
    assert_eq!(copies.detect_rigid_copies(&q), 42);

    let (p_full, j_full) = full.p_and_jacobian(&q).unwrap();
    let (p_copy, j_copy) = copies.p_and_jacobian(&q).unwrap();
    let rel = |a: &[f64], b: &[f64]| {
        let scale = a.iter().fold(0.0_f64, |m, v| m.max(v.abs()));
        a.iter()
            .zip(b)
            .fold(0.0_f64, |m, (x, y)| m.max((x - y).abs()))
            / scale
    };
    let (dp, dj) = (rel(&p_full, &p_copy), rel(&j_full.values, &j_copy.values));
    eprintln!("symmetric torus: p differs by {dp:.2e}, the Jacobian by {dj:.2e} (relative to max)");
    assert!(dp < 1e-13 && dj < 1e-12, "p {dp:.2e}, Jacobian {dj:.2e}");
    assert_eq!(j_full.col_idx, j_copy.col_idx);

    // Off the symmetry every curve is evaluated again.
    let mut off = q.clone();
    off[2 * fit.design.network.num_joints + 3] += 1e-3;
    off[7] += 1e-3;
    let (p_full, j_full) = full.p_and_jacobian(&off).unwrap();
    let (p_copy, j_copy) = copies.p_and_jacobian(&off).unwrap();
    let broken = (0..44)
        .filter(|&c| copies.copy_at_for_tests(c, &off))
        .count();
    assert!(broken < 42, "the perturbation breaks some copies");
    // The copies that still hold give round-off differences only; the perturbed curves are
    // evaluated from their own coordinates.
    assert!(rel(&p_full, &p_copy) < 1e-13 && rel(&j_full.values, &j_copy.values) < 1e-12);
}
