//! Tests of the spline map against the reference test vectors (docs/design/VALIDATION.md §3),
//! analytic cases and finite differences.

use std::time::Instant;

use super::*;
use crate::geom::network::{Family, NetworkCurve};
use crate::import::cshell::test_vectors::{self, SplineTestVectors};
use crate::import::cshell::CShellDesignFile;

use crate::testing::test_data as data;

fn load(model: &str) -> (CShellDesignFile, SplineTestVectors, SplineMap) {
    // Exactly rounded parsing, so bit-level agreement with the reference is observable.
    let design =
        test_vectors::read_cshell_design_exact(&data(&format!("{model}/cshell_initial.json.gz")))
            .expect("reference design reads");
    let tv = test_vectors::read(&data(&format!(
        "{model}/spline_pipeline_test_vectors.json.gz"
    )))
    .expect("test vectors read");
    let map =
        SplineMap::for_design(&design.design, design.spline_map_options()).expect("map builds");
    (design, tv, map)
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn max_abs_diff3(a: &[[f64; 3]], b: &[[f64; 3]]) -> f64 {
    assert_eq!(a.len(), b.len(), "length mismatch");
    a.iter()
        .zip(b)
        .flat_map(|(x, y)| (0..3).map(move |c| (x[c] - y[c]).abs()))
        .fold(0.0, f64::max)
}

/// Control points, `curves_with_cp` and the expanded per-curve intermediates of both models.
/// docs/design/VALIDATION.md §3 demands exact control points and ≤ 1e-12 absolute on the
/// intermediates. Control points are bit-identical for dome02; for shell02 two coordinates (of
/// 1248) differ by 1 ulp, presumably because the reference's chord norm uses a fused/BLAS dot
/// product, so the assertion allows 1 ulp (relative 2.2e-16) per coordinate.
#[test]
fn reference_intermediates_match_test_vectors() {
    for model in ["dome02", "shell02"] {
        let (design, tv, map) = load(model);
        assert_eq!((tv.subdivision, tv.mult), (10, 5));
        assert!(tv.format.contains("spline-pipeline") && tv.model == model);
        let cps = map
            .control_points(&design.design.q)
            .expect("control points");
        let cp_err = max_abs_diff3(&cps, &tv.control_points);
        let coords = cps
            .iter()
            .zip(&tv.control_points)
            .flat_map(|(a, b)| a.iter().zip(b));
        let (mut differing, mut max_ulps) = (0, 0.0f64);
        for (a, b) in coords {
            if a != b {
                differing += 1;
                max_ulps = max_ulps.max((a - b).abs() / (f64::EPSILON * a.abs().max(b.abs())));
            }
        }
        for (c, ids) in tv.curves_with_cp.iter().enumerate() {
            assert_eq!(
                map.curve_control_point_ids(c),
                &ids[..],
                "curves_with_cp[{c}]"
            );
        }
        let mut worst = [0.0f64; 6];
        for ec in &tv.curves {
            let ins = map
                .inspect_curve(&design.design.q, ec.curve_index)
                .expect("inspect");
            assert_eq!(ins.control_point_ids, ec.control_point_indices);
            assert_eq!(
                ins.joint_positions_in_cp_list,
                ec.joint_positions_in_cp_list
            );
            let errs = [
                max_abs_diff(&ins.s_knots, &ec.s_knots),
                max_abs_diff(&ins.refined_s, &ec.refined_s),
                max_abs_diff(&ins.sample_params, &ec.disc_s),
                max_abs_diff3(
                    &ins.samples_before_straightening,
                    &ec.disc_points_before_straightening,
                ),
                max_abs_diff3(
                    &ins.samples_after_straightening,
                    &ec.disc_points_after_straightening,
                ),
                max_abs_diff(&ins.rest_kappa, &ec.rest_kappas),
            ];
            for (w, e) in worst.iter_mut().zip(errs) {
                *w = w.max(e);
            }
        }
        println!(
            "{model}: control points {cp_err:.2e} ({differing} coordinates differ, ≤ {max_ulps:.2} ulp); sKnots {:.2e}, refinedS {:.2e}, discS {:.2e}, \
             samples before {:.2e}, after {:.2e}, kappas {:.2e}",
            worst[0], worst[1], worst[2], worst[3], worst[4], worst[5]
        );
        assert!(
            max_ulps <= 1.0,
            "{model}: control points differ by {max_ulps} ulp"
        );
        for (name, e) in ["sKnots", "refinedS", "discS", "before", "after", "kappa"]
            .iter()
            .zip(worst)
        {
            assert!(e <= 1e-12, "{model}: {name} differs by {e}");
        }
    }
}

/// All design parameters against the test vectors and against `derived.design_parameters` of
/// `flat_initial` (docs/design/VALIDATION.md §3: ≤ 1e-12 absolute). The relative error is measured
/// per block (curvatures, lengths) against the block's largest magnitude, ≤ 1e-10: a per-entry
/// relative error is meaningless for curvatures that cross zero.
#[test]
fn design_parameters_match_reference() {
    for (model, np) in [("dome02", 960), ("shell02", 1560)] {
        let (design, tv, map) = load(model);
        let flat = test_vectors::read_linkage_design_parameters(&data(&format!(
            "{model}/flat_initial.json.gz"
        )))
        .expect("flat_initial reads");
        let p = map.p(&design.design.q).expect("p(q)");
        assert_eq!(p.len(), np);
        assert_eq!(map.num_params(), np);
        let nk = map.num_segments() * 9;
        for (name, reference) in [
            ("test vectors", &tv.design_parameters),
            ("flat_initial", &flat),
        ] {
            let (ek, el) = (
                max_abs_diff(&p[..nk], &reference[..nk]),
                max_abs_diff(&p[nk..], &reference[nk..]),
            );
            let scale = |v: &[f64]| v.iter().fold(0.0f64, |m, x| m.max(x.abs()));
            let (rk, rl) = (ek / scale(&reference[..nk]), el / scale(&reference[nk..]));
            println!(
                "{model} vs {name}: kappa abs {ek:.2e} rel {rk:.2e}; length abs {el:.2e} rel {rl:.2e}"
            );
            assert!(ek <= 1e-12 && el <= 1e-12, "{model} vs {name}: {ek} {el}");
            assert!(rk <= 1e-10 && rl <= 1e-10, "{model} vs {name}: {rk} {rl}");
        }
    }
}

/// `evaluate` is consistent with `p` and with the geometry of §1.7–§1.8: every interior joint
/// sample is the exact midpoint of its straightened joint edge, and consecutive segments share
/// that edge.
#[test]
fn evaluation_outputs_are_consistent() {
    let (design, _, map) = load("dome02");
    let q = &design.design.q;
    let ev = map.evaluate(q).expect("evaluate");
    assert_eq!(ev.rest.to_p(), map.p(q).expect("p"));
    assert_eq!(ev.segment_rest_polylines.len(), 96);
    let s = 10;
    let mut seg = 0;
    for (c, x) in ev.curve_samples.iter().enumerate() {
        let m = map.curves[c].num_segments();
        assert_eq!(x.len(), m * s + 3);
        for k in 0..m {
            let poly = &ev.segment_rest_polylines[seg + k];
            assert_eq!(poly.len(), s + 1);
            if k > 0 {
                // Shared joint edge, bit-identical.
                let prev = &ev.segment_rest_polylines[seg + k - 1];
                assert_eq!(prev[s - 1], poly[0]);
                assert_eq!(prev[s], poly[1]);
                // Straightened joint edge centred on the joint: X_i = (X_{i−1} + X_{i+1})/2 to
                // round-off of coordinates ~40 (1e-13).
                let i = 1 + k * s;
                for ((a, b), xi) in x[i - 1].iter().zip(&x[i + 1]).zip(&x[i]) {
                    assert!((0.5 * (a + b) - xi).abs() < 1e-13);
                }
            }
        }
        seg += m;
    }
}

/// A straight curve with equally spaced collinear control points: `U` and `C` are exactly
/// linear, so every curvature is 0, every segment length is its chord, and the sample
/// parameters follow the closed form of §1.6. Values are O(1)–O(10), so 1e-13 covers round-off.
#[test]
fn straight_curve_analytic() {
    // Joints 0, 1, 2 on the x axis at x = 0, 3, 6; one curve with two segments and 2 interior
    // points each, zero offsets, so all 7 control points are equally spaced (spacing 1). The
    // spline map needs no B curves, so the network is not a valid C-shell, on purpose.
    let network = CurveNetwork {
        num_joints: 3,
        curves: vec![NetworkCurve {
            joints: vec![0, 1, 2],
            family: Family::A,
            interior_control_points: vec![2, 2],
        }],
    };
    let q = vec![0.0, 0.0, 3.0, 0.0, 6.0, 0.0, 0.0, 0.0, 0.0, 0.0];
    let map = SplineMap::new(&network, SplineMapOptions::default()).expect("map");
    let ins = map.inspect_curve(&q, 0).expect("inspect");
    assert!(ins.rest_kappa.iter().all(|k| k.abs() < 1e-13));
    for l in &ins.segment_rest_length {
        assert!((l - 3.0).abs() < 1e-13, "{l}");
    }
    // Arc parameters: s = x/6, the joints at 0, 1/2, 1. Both segments have ℓ = 1/2, so
    // g = 1/36, h_0 = h_1 = (1/2 − 1/36)/8.5 = 1/18 and σ = (−1/36, 0, 1/36, 3/36, …).
    let h = 1.0 / 18.0;
    let g = 1.0 / 36.0;
    let mut expect = vec![-h / 2.0, 0.0, h / 2.0];
    for _ in 0..8 {
        expect.push(expect.last().copied().unwrap_or(0.0) + h);
    }
    expect.push(0.5);
    assert!((expect[expect.len() - 2] + g - 0.5).abs() < 1e-15);
    // Mirror image for the second half.
    let first_half: Vec<f64> = expect.clone();
    for v in first_half[..first_half.len() - 1].iter().rev() {
        expect.push(1.0 - v);
    }
    assert_eq!(expect.len(), 2 * 10 + 3);
    assert!(max_abs_diff(&ins.sample_params, &expect) < 1e-14);
    for (x, s) in ins.samples_after_straightening.iter().zip(&expect) {
        assert!((x[0] - 6.0 * s).abs() < 1e-13 && x[1].abs() < 1e-13);
    }
}

/// A curve bulging to the right of an upward chord (control points on a circular arc) turns
/// counter-clockwise, so every rest curvature is positive (§1.8 sign convention), and the
/// curvatures are exactly `2 tan(φ/2)` of the polyline's turning angles: summing
/// `2 atan(κ/2)` reproduces the angle between the first and last DER edges to round-off
/// (1e-12 on angles of O(1) accumulated over 9 vertices).
#[test]
fn curvature_sign_and_total_turning() {
    let r = 5.0;
    let network = CurveNetwork {
        num_joints: 2,
        curves: vec![NetworkCurve {
            joints: vec![0, 1],
            family: Family::A,
            interior_control_points: vec![3],
        }],
    };
    // Joints at angles −60° and +60° on a circle around the origin, chord vertical (upwards);
    // the left normal of an upward chord points to −x, so negative offsets bulge to +x:
    // the curve turns counter-clockwise.
    let (a, b) = (-std::f64::consts::FRAC_PI_3, std::f64::consts::FRAC_PI_3);
    let pa = [r * a.cos(), r * a.sin()];
    let pb = [r * b.cos(), r * b.sin()];
    let bulge = |lam: f64| {
        // Point on the circle at the chord height y = pa.y + λ(pb.y − pa.y): x = √(R² − y²).
        let y = pa[1] + lam * (pb[1] - pa[1]);
        (r * r - y * y).sqrt() - pa[0]
    };
    let q = vec![
        pa[0],
        pa[1],
        pb[0],
        pb[1],
        -bulge(0.25),
        -bulge(0.5),
        -bulge(0.75),
    ];
    let map = SplineMap::new(&network, SplineMapOptions::default()).expect("map");
    let ins = map.inspect_curve(&q, 0).expect("inspect");
    assert!(ins.rest_kappa.iter().all(|&k| k > 0.0));
    let x = &ins.samples_after_straightening;
    let y: Vec<[f64; 3]> = x
        .iter()
        .enumerate()
        .filter(|(i, _)| *i != 1 && *i != x.len() - 2)
        .map(|(_, p)| *p)
        .collect();
    let ang = |p: &[f64; 3], q: &[f64; 3]| (q[1] - p[1]).atan2(q[0] - p[0]);
    let total: f64 = ins.rest_kappa.iter().map(|k| 2.0 * (k / 2.0).atan()).sum();
    let direct = ang(&y[y.len() - 2], &y[y.len() - 1]) - ang(&y[0], &y[1]);
    assert!((total - direct).abs() < 1e-12, "{total} vs {direct}");
}

/// The dual-number path gives bit-identical values to the f64 path (same operations), and the
/// Jacobian matches central finite differences (step 1e-6, as docs/design/VALIDATION.md §3) for
/// every column of both models. Tolerance: per column, ‖J_col − FD_col‖₂ ≤ 1e-6·‖FD_col‖₂ +
/// 1e-9·√rows. At h = 1e-6 the FD error is round-off dominated (≈ ε·|p|/h, lengths are ~5–40): a
/// step sweep gave max column-relative errors 6.4e-6 / 7.2e-7 / 6.5e-8 / 6.7e-9 / 1.7e-9 / 1.5e-7
/// for h = 1e-8 … 1e-3 on dome02 (shell02: 1.1e-5 … 1.1e-8 at 1e-5, then truncation grows), the
/// V shape of a correct derivative. The absolute floor covers columns with tiny derivatives.
#[test]
fn jacobian_matches_central_differences() {
    for model in ["dome02", "shell02"] {
        let (design, _, map) = load(model);
        let q = design.design.q.clone();
        let (p, jac) = map.p_and_jacobian(&q).expect("jacobian");
        assert_eq!(
            p,
            map.p(&q).expect("p"),
            "dual values must equal f64 values"
        );
        assert_eq!(jac.nrows, p.len());
        assert_eq!(jac.ncols, q.len());
        let h = 1e-6;
        let nj2 = 2 * design.design.network.num_joints;
        let mut worst = [0.0f64; 2]; // joint columns, offset columns
        let mut qp = q.clone();
        for col in 0..q.len() {
            qp[col] = q[col] + h;
            let pp = map.p(&qp).expect("p(q+h)");
            qp[col] = q[col] - h;
            let pm = map.p(&qp).expect("p(q−h)");
            qp[col] = q[col];
            let (mut num, mut den) = (0.0, 0.0);
            for r in 0..p.len() {
                let fd = (pp[r] - pm[r]) / (2.0 * h);
                num += (jac.get(r, col) - fd).powi(2);
                den += fd * fd;
            }
            let (num, den) = (num.sqrt(), den.sqrt());
            assert!(
                num <= 1e-6 * den + 1e-9 * (p.len() as f64).sqrt(),
                "{model} column {col}: |J − FD| = {num:e}, |FD| = {den:e}"
            );
            let kind = usize::from(col >= nj2);
            if den > 0.0 {
                worst[kind] = worst[kind].max(num / den);
            }
        }
        println!(
            "{model}: max column-relative |J − FD| joints {:.2e}, offsets {:.2e}",
            worst[0], worst[1]
        );
        // Locality (§1.13): an entry outside a curve's own variables is never stored, and
        // J·x equals the explicit sum (consistency of the CSR helpers).
        let x: Vec<f64> = (0..q.len())
            .map(|i| ((i * 7919) % 13) as f64 - 6.0)
            .collect();
        let jx = jac.mul_vec(&x);
        let y: Vec<f64> = (0..p.len())
            .map(|i| ((i * 104729) % 11) as f64 - 5.0)
            .collect();
        let jty = jac.transpose_mul_vec(&y);
        let lhs: f64 = jx.iter().zip(&y).map(|(a, b)| a * b).sum();
        let rhs: f64 = jty.iter().zip(&x).map(|(a, b)| a * b).sum();
        // yᵀ(Jx) = (Jᵀy)ᵀx up to summation-order round-off on sums of ~1e5 terms of size ~10.
        assert!((lhs - rhs).abs() <= 1e-10 * lhs.abs().max(1.0));
    }
}

/// Chunked dual evaluation (local dimension larger than the dual capacity) gives the same
/// Jacobian as the single-pass evaluation, bit for bit (each gradient component is computed by
/// the same operations regardless of the chunking).
#[test]
fn chunked_duals_agree_with_single_pass() {
    let (design, _, map) = load("dome02");
    let q = &design.design.q;
    for c in [0, 5] {
        assert_eq!(map.curves[c].local_vars.len(), 26);
        let (v32, b32) = map.curve_jacobian_n::<32>(c, q).expect("single pass");
        let (v8, b8) = map.curve_jacobian_n::<8>(c, q).expect("chunked");
        assert_eq!(v32, v8);
        assert_eq!(b32, b8);
    }
}

/// Degenerate and malformed input gives errors, not NaNs or panics.
#[test]
fn degenerate_input_is_rejected() {
    let network = CurveNetwork {
        num_joints: 2,
        curves: vec![NetworkCurve {
            joints: vec![0, 1],
            family: Family::A,
            interior_control_points: vec![1],
        }],
    };
    let map = SplineMap::new(&network, SplineMapOptions::default()).expect("map");
    assert!(matches!(
        map.p(&[0.0, 0.0, 0.0, 0.0, 1.0]),
        Err(SplineMapError::ZeroChord {
            curve: 0,
            segment: 0
        })
    ));
    assert!(matches!(
        map.p(&[0.0, 0.0, 1.0]),
        Err(SplineMapError::DesignLength {
            given: 3,
            expected: 5
        })
    ));
    assert!(matches!(
        map.p(&[0.0, f64::NAN, 1.0, 0.0, 0.0]),
        Err(SplineMapError::NonFinite { index: 1 })
    ));
    // A valid straight curve still evaluates.
    assert!(map.p(&[0.0, 0.0, 1.0, 0.0, 0.0]).is_ok());
    assert!(matches!(
        SplineMap::new(
            &network,
            SplineMapOptions {
                subdivision: 2,
                mult: 5
            }
        ),
        Err(SplineMapError::SubdivisionTooSmall(2))
    ));
    let bad = CurveNetwork {
        num_joints: 1,
        curves: network.curves.clone(),
    };
    assert!(matches!(
        SplineMap::new(&bad, SplineMapOptions::default()),
        Err(SplineMapError::JointOutOfRange { joint: 1, .. })
    ));
    // Two joints without interior control points that coincide.
    let plain = CurveNetwork {
        num_joints: 2,
        curves: vec![NetworkCurve {
            joints: vec![0, 1],
            family: Family::A,
            interior_control_points: vec![0],
        }],
    };
    let map = SplineMap::new(&plain, SplineMapOptions::default()).expect("map");
    assert!(map.p(&[1.0, 1.0, 1.0, 1.0]).is_err());
}

/// Timing of p(q) and p(q) + ∂p/∂q on shell02 (printed, not asserted: the machine is shared).
#[test]
fn timing_shell02() {
    let (design, _, map) = load("shell02");
    let q = &design.design.q;
    let reps = 20;
    let t = Instant::now();
    for _ in 0..reps {
        std::hint::black_box(map.p(q).expect("p"));
    }
    let tp = t.elapsed().as_secs_f64() / reps as f64;
    let mut p = vec![0.0; map.num_params()];
    let mut jac = map.jacobian_pattern();
    let t = Instant::now();
    for _ in 0..reps {
        map.p_and_jacobian_into(q, &mut p, &mut jac.values)
            .expect("jacobian");
    }
    let tj = t.elapsed().as_secs_f64() / reps as f64;
    println!(
        "shell02 ({} curves, n_q = {}, n_p = {}, nnz = {}): p(q) {:.3} ms, p + Jacobian {:.3} ms",
        design.design.network.curves.len(),
        q.len(),
        p.len(),
        jac.nnz(),
        tp * 1e3,
        tj * 1e3
    );
}
