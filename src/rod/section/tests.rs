//! Section tests against VALIDATION.md §2 and analytic formulas.

use super::*;
use std::f64::consts::PI;

const E: f64 = 2100.0;

/// Saint-Venant rectangle series, `w ≥ t`:
/// `J = (w t³/3)[1 − (192/π⁵)(t/w) Σ_{n odd} tanh(nπw/(2t))/n⁵]`, summed until the terms stop
/// changing the sum.
pub(crate) fn rect_series_j(w: f64, t: f64) -> f64 {
    let (w, t) = if w >= t { (w, t) } else { (t, w) };
    let mut s = 0.0;
    let mut n = 1.0f64;
    loop {
        let term = (n * PI * w / (2.0 * t)).tanh() / n.powi(5);
        s += term;
        if term < 1e-18 * s {
            break;
        }
        n += 2.0;
    }
    w * t.powi(3) / 3.0 * (1.0 - 192.0 / PI.powi(5) * (t / w) * s)
}

/// Maximum unit-twist shear of a rectangle (mid-point of the long side), `w ≥ t`:
/// `τ_max/(Gθ) = t [1 − (8/π²) Σ_{n odd} 1/(n² cosh(nπw/(2t)))]`.
fn rect_series_max_shear(w: f64, t: f64) -> f64 {
    let (w, t) = if w >= t { (w, t) } else { (t, w) };
    let mut s = 0.0;
    let mut n = 1.0f64;
    while n < 10_001.0 {
        s += 1.0 / (n * n * (n * PI * w / (2.0 * t)).cosh());
        n += 2.0;
    }
    t * (1.0 - 8.0 / (PI * PI) * s)
}

fn rect(w: f64, t: f64) -> SectionShape {
    SectionShape::Rectangle {
        width: w,
        thickness: t,
    }
}

#[test]
fn series_formula_matches_validation_table() {
    // VALIDATION.md §2 quotes the series to 10 digits; 1e-9 relative checks our summation.
    for (w, t, j) in [
        (1.0, 0.2, 1.812637582 / 777.78),
        (0.3, 0.2, 0.365419990 / 777.78),
        (1.1, 0.2, 2.020044927 / 777.78),
        (0.5, 0.25, 1.389558802 / 777.78),
        (1.2, 0.2, 2.227452321 / 777.78),
    ] {
        let g = 2100.0 / 2.7;
        // The table's GJ used G = 2100/2.7 = 777.777…; undo the rounded 777.78 above.
        let j_table = j * 777.78 / g;
        let js = rect_series_j(w, t);
        assert!(
            (js - j_table).abs() < 1e-9 * j_table,
            "{w}x{t}: {js} vs {j_table}"
        );
    }
}

#[test]
fn reference_rectangles() {
    let g = E / (2.0 * 1.35);
    // (w, t, A, B1, B2, stored FEM GJ, stored τ_c) — VALIDATION.md §2 and the reference files.
    let cases = [
        (
            1.0,
            0.2,
            0.2,
            35.0,
            1.4,
            1.812661040591295,
            155.4584425626383,
        ),
        (
            0.3,
            0.2,
            0.06,
            0.945,
            0.42,
            0.3654211128000676,
            131.91367287932923,
        ),
        (
            1.1,
            0.2,
            0.22,
            46.585,
            1.54,
            2.020080480975892,
            155.5114461248015,
        ),
        (
            0.5,
            0.25,
            0.125,
            5.46875,
            1.3671875,
            1.3895693163106841,
            180.85816961699558,
        ),
    ];
    for (w, t, a, b1, b2, gj_ref, tc_ref) in cases {
        let s = SectionAnalysis::new(&rect(w, t), &SectionOptions::default()).unwrap();
        let p = &s.properties;
        // Polynomial moments are exact: 1e-12 relative leaves room for rounding only.
        assert!((p.area - a).abs() < 1e-12 * a, "A {}", p.area);
        assert!((E * p.area - E * a).abs() < 1e-12 * E * a);
        assert!((E * p.ixx - b1).abs() < 1e-12 * b1, "B1 {}", E * p.ixx);
        assert!((E * p.iyy - b2).abs() < 1e-12 * b2, "B2 {}", E * p.iyy);
        assert!((p.height - t).abs() < 1e-12 * t);
        let gj = g * s.torsion.j;
        let gj_series = g * rect_series_j(w, t);
        // VALIDATION.md §2: 5e-5 relative against both the series and the stored FEM value.
        let e_series = (gj - gj_series).abs() / gj_series;
        let e_ref = (gj - gj_ref).abs() / gj_ref;
        eprintln!(
            "{w}x{t}: GJ {gj:.9} series {gj_series:.9} (rel {e_series:.2e}) stored {gj_ref:.9} (rel {e_ref:.2e}); tau_c/G {:.6} series {:.6} stored {:.6}; nodes {} tris {}",
            s.torsion.max_vertex_shear,
            rect_series_max_shear(w, t),
            tc_ref / g,
            s.torsion.num_nodes,
            s.mesh.triangles.len()
        );
        assert!(e_series < 5e-5);
        assert!(e_ref < 5e-5);
        // τ_c: 1% (vertex averaging of a discontinuous P2 gradient, VALIDATION.md §2), against
        // the stored value and the analytic maximum shear.
        let tc = g * s.torsion.max_vertex_shear;
        assert!(
            (tc - tc_ref).abs() < 0.01 * tc_ref,
            "tau_c {tc} vs {tc_ref}"
        );
        let tc_series = g * rect_series_max_shear(w, t);
        assert!((tc - tc_series).abs() < 0.01 * tc_series);
        // The FEM is a Ritz method for min ∫|∇ψ + (−y, x)|², so J_h ≥ J (series).
        assert!(gj >= gj_series * (1.0 - 1e-12));
    }
}
