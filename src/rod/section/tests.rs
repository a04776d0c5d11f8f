//! Section tests against docs/design/VALIDATION.md §2 and analytic formulas.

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
    // docs/design/VALIDATION.md §2 quotes the series to 10 digits; 1e-9 relative checks our
    // summation.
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
    // (w, t, A, B1, B2, stored FEM GJ, stored τ_c) — docs/design/VALIDATION.md §2 and the reference
    // files.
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
        // docs/design/VALIDATION.md §2: 5e-5 relative against both the series and the stored FEM
        // value.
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
        // τ_c: 1% (vertex averaging of a discontinuous P2 gradient, docs/design/VALIDATION.md §2),
        // against the stored value and the analytic maximum shear.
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

#[test]
fn ellipse_against_closed_forms() {
    let (a, b) = (0.5, 0.1);
    let s = SectionAnalysis::new(
        &SectionShape::Ellipse {
            semi_axis_a: a,
            semi_axis_b: b,
        },
        &SectionOptions::default(),
    )
    .unwrap();
    let p = &s.properties;
    let area = PI * a * b;
    let ixx = area * a * a / 4.0;
    let iyy = area * b * b / 4.0;
    let j = PI * a.powi(3) * b.powi(3) / (a * a + b * b);
    // docs/design/VALIDATION.md §2: 1e-4 relative; the 1000-gon is inscribed, so its area is short
    // by ≈ (2π/1000)²/6 ≈ 7e-6 relative and J by a few times that.
    let rel = |x: f64, y: f64| (x - y).abs() / y;
    eprintln!(
        "ellipse: A {:.3e} Ixx {:.3e} Iyy {:.3e} J {:.9} (exact {j:.9}, rel {:.2e}), nodes {}",
        rel(p.area, area),
        rel(p.ixx, ixx),
        rel(p.iyy, iyy),
        s.torsion.j,
        rel(s.torsion.j, j),
        s.torsion.num_nodes
    );
    assert!(rel(p.area, area) < 1e-4);
    assert!(rel(p.ixx, ixx) < 1e-4);
    assert!(rel(p.iyy, iyy) < 1e-4);
    assert!(rel(s.torsion.j, j) < 1e-4);
    assert!((p.height - 2.0 * b).abs() < 1e-12);
    // Shear at the end of the minor axis: τ_max/(Gθ) = 2 a² b / (a² + b²) (classical result).
    let smax = 2.0 * a * a * b / (a * a + b * b);
    assert!(rel(s.torsion.max_vertex_shear, smax) < 0.01);
}

#[test]
fn l_shape_properties() {
    let shape = SectionShape::LShape {
        a: 1.0,
        b: 1.0,
        h1: 0.2,
        h2: 0.2,
    };
    let s = SectionAnalysis::new(&shape, &SectionOptions::default()).unwrap();
    let p = &s.properties;
    // Closed forms from two rectangles [0,1]×[0,0.2] ∪ [0,0.2]×[0.2,1]:
    // A = 0.36, x̄ = ȳ = (0.2·0.5 + 0.16·0.1)/0.36 = 0.116/0.36.
    let c = 0.116 / 0.36;
    let ixx_c = (1.0 / 3.0 * 0.2 + 0.2f64.powi(3) / 3.0 * 0.8) - 0.36 * c * c; // ∫x² about centroid
    let ixy_c = (0.25 * 0.04 + 0.02 * (1.0 - 0.04) / 2.0) - 0.36 * c * c; // ∫xy about centroid
    let (l0, l1) = (ixx_c + ixy_c, ixx_c - ixy_c);
    // Exact moments: 1e-12.
    assert!((p.area - 0.36).abs() < 1e-12);
    assert!((p.centroid - V2::new(c, c)).norm() < 1e-12);
    assert!((ixx_c - 0.0314222).abs() < 1e-7 && (ixy_c + 0.0177778).abs() < 1e-7);
    assert!((l0 - 0.0136444).abs() < 1e-7 && (l1 - 0.0492).abs() < 1e-12);
    // d1 = (1, −1)/√2 (long axis), I11 = ∫y² = λ0, I22 = ∫x² = λ1, B = E(λ1, λ0).
    let d1 = p.axes.column(0).into_owned();
    assert!(
        (d1 - V2::new(1.0, -1.0) / 2f64.sqrt()).norm() < 1e-12,
        "{d1}"
    );
    assert!((p.axes.determinant() - 1.0).abs() < 1e-12);
    assert!((p.iyy - l0).abs() < 1e-12 && (p.ixx - l1).abs() < 1e-12);
    assert!(p.ixy.abs() < 1e-12);
    assert!((E * p.ixx - E * 0.0492).abs() < 1e-10);
}

#[test]
fn l_shape_torsion_converges_richardson() {
    let shape = SectionShape::LShape {
        a: 1.0,
        b: 1.0,
        h1: 0.2,
        h2: 0.2,
    };
    let opts = SectionOptions::default();
    // Max areas shrink by 4 per level, i.e. the mesh size halves.
    let areas = [4e-3, 1e-3, 2.5e-4, 6.25e-5];
    let js: Vec<f64> = areas
        .iter()
        .map(|&a| {
            SectionAnalysis::with_max_area(&shape, &opts, Some(a))
                .unwrap()
                .torsion
                .j
        })
        .collect();
    let d1 = js[1] - js[2];
    let d2 = js[2] - js[3];
    let p = (d1 / d2).log2();
    // The re-entrant 270° corner limits the warping function to r^(2/3): the energy (hence J)
    // error is ∝ h^(4/3). Extrapolate with that theoretical order; the observed order is only a
    // consistency check because Ruppert meshes of different sizes are not nested, which makes
    // successive differences noisy (observed 1.0–1.9 over such runs): accept [0.9, 2.2].
    let q = 2f64.powf(4.0 / 3.0);
    let j_inf = js[3] - d2 / (q - 1.0);
    // Roark's formula for an L (equal legs, no fillet): K1 + K2 + αD⁴.
    let k1 = 1.0 * 0.008 * (1.0 / 3.0 - 0.21 * 0.2 * (1.0 - 0.2f64.powi(4) / 12.0));
    let k2 = 0.8
        * 0.008
        * (1.0 / 3.0 - 0.105 * 0.25 * (1.0 - 0.2f64.powi(4) / (192.0 * 0.8f64.powi(4))));
    let dd = 2.0 * (0.4 - (2.0 * 0.2 * 0.2f64).sqrt());
    let roark = k1 + k2 + 0.07 * dd.powi(4);
    eprintln!("L: J {js:?}, observed order {p:.3}, J_inf(p=4/3) {j_inf:.9}, Roark {roark:.6}");
    assert!((0.9..2.2).contains(&p), "observed order {p}");
    // Ritz upper bounds decrease under refinement.
    assert!(js.windows(2).all(|w| w[1] < w[0]));
    // Finest mesh within 5e-4 relative of the extrapolated value (its estimated error is
    // d2/(q − 1) ≈ 1–3e-4 relative).
    assert!((js[3] - j_inf).abs() < 5e-4 * j_inf);
    // Roark's empirical formula claims a few per cent; 3% here.
    assert!((j_inf - roark).abs() < 0.03 * roark);
}

#[test]
fn rectangle_mesh_convergence_rate() {
    // P2 with convex corners: the warping function is H^(3−ε) at 90° corners, so J converges
    // like h⁴ (energy error ∝ h^{2k}, k = 2). Observed over three halvings of h.
    let (w, t) = (1.0, 0.2);
    let opts = SectionOptions::default();
    let exact = rect_series_j(w, t);
    let areas = [3.2e-3, 8e-4, 2e-4];
    let errs: Vec<f64> = areas
        .iter()
        .map(|&a| {
            let s = SectionAnalysis::with_max_area(&rect(w, t), &opts, Some(a)).unwrap();
            s.torsion.j - exact
        })
        .collect();
    let orders: Vec<f64> = errs.windows(2).map(|e| (e[0] / e[1]).log2()).collect();
    eprintln!("rect: errors {errs:?}, orders {orders:?}");
    // Non-nested meshes make the ratio noisy; the band [3, 5] separates h⁴ from h² (P1) clearly.
    for p in &orders {
        assert!((3.0..5.0).contains(p), "order {p}");
    }
    assert!(errs.iter().all(|&e| e > 0.0));
}

#[test]
fn swapped_rectangle_gives_same_material() {
    let opts = SectionOptions::default();
    let s1 = SectionAnalysis::new(&rect(1.0, 0.2), &opts).unwrap();
    let s2 = SectionAnalysis::new(&rect(0.2, 1.0), &opts).unwrap();
    let (p1, p2) = (&s1.properties, &s2.properties);
    // Exact moments: rounding only.
    assert!((p1.area - p2.area).abs() < 1e-15);
    assert!((p1.ixx - p2.ixx).abs() < 1e-15 && (p1.iyy - p2.iyy).abs() < 1e-15);
    assert!((p1.height - p2.height).abs() < 1e-15 && (p2.height - 0.2).abs() < 1e-15);
    // The rotated polygon starts at another corner, so the mesh may differ: J to the mesh
    // discretisation level (both are within 1e-5 of the series).
    assert!((s1.torsion.j - s2.torsion.j).abs() < 1e-5 * s1.torsion.j);
    assert!((p2.axes.determinant() - 1.0).abs() < 1e-15);
    // Stiff axis D2 swaps the roles of d1 and d2.
    let d2 = SectionAnalysis::new(
        &rect(1.0, 0.2),
        &SectionOptions {
            stiff_axis: StiffAxis::D2,
            ..opts
        },
    )
    .unwrap();
    assert!((d2.properties.ixx - p1.iyy).abs() < 1e-15);
    assert!((d2.properties.iyy - p1.ixx).abs() < 1e-15);
    assert!((d2.properties.height - 1.0).abs() < 1e-15);
    assert!((d2.torsion.j - s1.torsion.j).abs() < 1e-5 * s1.torsion.j);
}

#[test]
fn custom_polygon_cw_equals_rectangle_and_bad_inputs_fail() {
    let opts = SectionOptions::default();
    let cw = SectionShape::Polygon {
        points: vec![[0.0, 0.0], [0.0, 0.2], [1.0, 0.2], [1.0, 0.0]],
    };
    let s = SectionAnalysis::new(&cw, &opts).unwrap();
    let r = SectionAnalysis::new(&rect(1.0, 0.2), &opts).unwrap();
    assert!((s.properties.area - 0.2).abs() < 1e-15);
    assert!((s.properties.centroid - V2::new(0.5, 0.1)).norm() < 1e-15);
    assert!((s.properties.ixx - r.properties.ixx).abs() < 1e-15);
    assert!((s.torsion.j - r.torsion.j).abs() < 1e-5 * r.torsion.j);
    let bad = [
        rect(0.0, 0.2),
        rect(1.0, -0.2),
        rect(f64::NAN, 0.2),
        SectionShape::Ellipse {
            semi_axis_a: 0.5,
            semi_axis_b: 0.0,
        },
        SectionShape::LShape {
            a: 1.0,
            b: 1.0,
            h1: 1.0,
            h2: 0.2,
        },
        SectionShape::LShape {
            a: 1.0,
            b: 1.0,
            h1: 0.2,
            h2: 1.5,
        },
        SectionShape::Polygon {
            points: vec![[0.0, 0.0], [1.0, 1.0], [1.0, 0.0], [0.0, 1.0]],
        },
        SectionShape::Polygon {
            points: vec![[0.0, 0.0], [1.0, 0.0]],
        },
    ];
    for shape in bad {
        assert!(SectionAnalysis::new(&shape, &opts).is_err(), "{shape:?}");
    }
    assert!(SectionAnalysis::new(
        &rect(1.0, 0.2),
        &SectionOptions {
            max_area_fraction: 0.0,
            ..opts
        }
    )
    .is_err());
}

#[test]
fn boundary_points_lie_on_the_section_outline() {
    let s = SectionAnalysis::new(&rect(1.0, 0.2), &SectionOptions::default()).unwrap();
    let pts = s.boundary_points();
    let sh = s.boundary_shear();
    assert_eq!(pts.len(), sh.len());
    assert!(pts.len() > 4);
    for (p, s) in pts.iter().zip(&sh) {
        // On the outline up to rounding of midpoint splits.
        let on_x = (p.x.abs() - 0.5).abs() < 1e-15;
        let on_y = (p.y.abs() - 0.1).abs() < 1e-15;
        assert!(on_x || on_y, "{p}");
        // Traction-free boundary: s is tangential, and it vanishes at the convex corners. The
        // vertex average of a P2 gradient satisfies this only approximately: 2% of max|s| ≈ t
        // along the sides; 10% at the corners, where the gradient varies fastest.
        if on_x && on_y {
            assert!(s.norm() < 0.1 * 0.2, "{p}: {s}");
        } else {
            let n_comp = if on_x { s.x } else { s.y };
            assert!(n_comp.abs() < 0.02 * 0.2, "{p}: {s}");
        }
    }
}

/// Prints the convergence tables of docs/cross-sections.md
/// (`cargo test --lib rod::section::tests::convergence_table -- --ignored --nocapture`).
#[test]
#[ignore]
fn convergence_table() {
    let opts = SectionOptions::default();
    let exact = rect_series_j(1.0, 0.2);
    println!("| max area | triangles | P2 nodes | J | J − J_series | rel. error | order |");
    println!("|---|---|---|---|---|---|---|");
    let mut prev: Option<f64> = None;
    for k in 0..6 {
        let a = 3.2e-3 / 4f64.powi(k);
        let s = SectionAnalysis::with_max_area(&rect(1.0, 0.2), &opts, Some(a)).unwrap();
        let e = s.torsion.j - exact;
        let order = prev.map_or("–".to_string(), |p| format!("{:.2}", (p / e).log2()));
        println!(
            "| {a:.3e} | {} | {} | {:.12} | {e:.3e} | {:.2e} | {order} |",
            s.mesh.triangles.len(),
            s.torsion.num_nodes,
            s.torsion.j,
            e / exact
        );
        prev = Some(e);
    }
    let l = SectionShape::LShape {
        a: 1.0,
        b: 1.0,
        h1: 0.2,
        h2: 0.2,
    };
    println!();
    println!("| max area | triangles | P2 nodes | J | J_k − J_(k+1) | order |");
    println!("|---|---|---|---|---|---|");
    let mut js = Vec::new();
    let mut rows = Vec::new();
    for k in 0..6 {
        let a = 4e-3 / 4f64.powi(k);
        let s = SectionAnalysis::with_max_area(&l, &opts, Some(a)).unwrap();
        js.push(s.torsion.j);
        rows.push((a, s.mesh.triangles.len(), s.torsion.num_nodes));
    }
    for (k, (a, nt, nn)) in rows.iter().enumerate() {
        let d = js.get(k + 1).map(|n| js[k] - n);
        let order = if k + 2 < js.len() {
            format!(
                "{:.2}",
                ((js[k] - js[k + 1]) / (js[k + 1] - js[k + 2])).log2()
            )
        } else {
            "–".into()
        };
        println!(
            "| {a:.3e} | {nt} | {nn} | {:.12} | {} | {order} |",
            js[k],
            d.map_or("–".into(), |d| format!("{d:.3e}"))
        );
    }
    let n = js.len();
    let p = ((js[n - 3] - js[n - 2]) / (js[n - 2] - js[n - 1])).log2();
    let j_inf = js[n - 1] - (js[n - 2] - js[n - 1]) / (2f64.powf(p) - 1.0);
    let p43 = js[n - 1] - (js[n - 2] - js[n - 1]) / (2f64.powf(4.0 / 3.0) - 1.0);
    println!("\nRichardson (observed p = {p:.3}): J_inf = {j_inf:.9}; with p = 4/3: {p43:.9}");
    let t0 = std::time::Instant::now();
    let s = SectionAnalysis::new(
        &SectionShape::Ellipse {
            semi_axis_a: 0.5,
            semi_axis_b: 0.1,
        },
        &opts,
    )
    .unwrap();
    println!(
        "ellipse default: tris {}, nodes {}, J {:.9}, {:.3} s",
        s.mesh.triangles.len(),
        s.torsion.num_nodes,
        s.torsion.j,
        t0.elapsed().as_secs_f64()
    );
}
