use super::*;
use crate::geom::layout::{radial_grid, regular_grid, RadialGrid, RegularGrid};
use crate::geom::network::{CurveNetwork, Family, NetworkCurve};

/// splitmix64, for seeded test vectors.
struct Rng(u64);

impl Rng {
    fn next_f64(&mut self) -> f64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [−1, 1).
    fn sym(&mut self) -> f64 {
        2.0 * self.next_f64() - 1.0
    }

    fn vec(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.sym()).collect()
    }
}

fn radial(n: usize, rings: usize, cp: usize) -> PlanarDesign {
    radial_grid(&RadialGrid {
        num_spokes: n,
        num_rings: rings,
        inner_radius: 10.0,
        outer_radius: 40.0,
        twist: 0.0,
        interior_control_points: cp,
    })
    .unwrap()
}

fn grid(n_u: usize, n_v: usize, cp: usize) -> PlanarDesign {
    regular_grid(&RegularGrid {
        n_u,
        n_v,
        spacing_u: 1.0,
        spacing_v: 1.0,
        angle: std::f64::consts::FRAC_PI_2,
        interior_control_points: cp,
    })
    .unwrap()
}

fn max_diff(a: &[f64], b: &[f64]) -> f64 {
    assert_eq!(a.len(), b.len());
    a.iter()
        .zip(b)
        .map(|(x, y)| (x - y).abs())
        .fold(0.0, f64::max)
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn rotation(phi: f64) -> [[f64; 2]; 2] {
    let (s, c) = phi.sin_cos();
    [[c, -s], [s, c]]
}

/// Radial grid: the rotation by 2π/N maps joint (r, k) to (r, k + 1).
fn radial_perm(n: usize, rings: usize) -> Vec<usize> {
    (0..rings)
        .flat_map(|r| (0..n).map(move |k| r * n + (k + 1) % n))
        .collect()
}

/// Control polygons of a design vector, as `geom::layout::control_polygons` (§1.3).
fn polygons(net: &CurveNetwork, q: &[f64]) -> Vec<Vec<[f64; 2]>> {
    let off = &q[2 * net.num_joints..];
    net.segments()
        .iter()
        .map(|seg| {
            let a = [q[2 * seg.start_joint], q[2 * seg.start_joint + 1]];
            let b = [q[2 * seg.end_joint], q[2 * seg.end_joint + 1]];
            let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
            let len = dx.hypot(dy);
            let nu = [-dy / len, dx / len];
            let n = seg.num_offsets;
            let mut poly = vec![a];
            for m in 1..=n {
                let lam = m as f64 / (n + 1) as f64;
                let o = off[seg.first_offset + m - 1];
                poly.push([a[0] + lam * dx + o * nu[0], a[1] + lam * dy + o * nu[1]]);
            }
            poly.push(b);
            poly
        })
        .collect()
}

/// The design vector of the congruent copy `x ↦ o + M(x − o)` of `q`, computed from control
/// polygons (independent of the reducer's sign rules): joint `j` goes to `perm[j]`, the image
/// polygon of each segment is re-expressed as offsets of the image segment.
fn transform_q(
    net: &CurveNetwork,
    q: &[f64],
    perm: &[usize],
    m: [[f64; 2]; 2],
    o: [f64; 2],
) -> Vec<f64> {
    let apply = |p: [f64; 2]| {
        let d = [p[0] - o[0], p[1] - o[1]];
        [
            o[0] + m[0][0] * d[0] + m[0][1] * d[1],
            o[1] + m[1][0] * d[0] + m[1][1] * d[1],
        ]
    };
    let mut out = vec![0.0; q.len()];
    for j in 0..net.num_joints {
        let c = apply([q[2 * j], q[2 * j + 1]]);
        out[2 * perm[j]] = c[0];
        out[2 * perm[j] + 1] = c[1];
    }
    let segs = net.segments();
    let polys = polygons(net, q);
    let nj2 = 2 * net.num_joints;
    for (s, seg) in segs.iter().enumerate() {
        let (pa, pb) = (perm[seg.start_joint], perm[seg.end_joint]);
        let family = net.curves[seg.curve].family;
        let t = segs
            .iter()
            .position(|u| {
                net.curves[u.curve].family == family
                    && ((u.start_joint, u.end_joint) == (pa, pb)
                        || (u.start_joint, u.end_joint) == (pb, pa))
            })
            .expect("image segment");
        let mut poly: Vec<[f64; 2]> = polys[s].iter().map(|&p| apply(p)).collect();
        if segs[t].start_joint != pa {
            poly.reverse();
        }
        let a = [
            out[2 * segs[t].start_joint],
            out[2 * segs[t].start_joint + 1],
        ];
        let b = [out[2 * segs[t].end_joint], out[2 * segs[t].end_joint + 1]];
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len = dx.hypot(dy);
        let nu = [-dy / len, dx / len];
        let n = seg.num_offsets;
        for mi in 1..=n {
            let lam = mi as f64 / (n + 1) as f64;
            let base = [a[0] + lam * dx, a[1] + lam * dy];
            out[nj2 + segs[t].first_offset + mi - 1] =
                (poly[mi][0] - base[0]) * nu[0] + (poly[mi][1] - base[1]) * nu[1];
        }
    }
    out
}

/// Group average `(1/N) Σ_k g^k q` of the cyclic group generated by `(perm, m)` about `o`.
fn group_average(
    net: &CurveNetwork,
    q: &[f64],
    perm: &[usize],
    m: [[f64; 2]; 2],
    o: [f64; 2],
    order: usize,
) -> Vec<f64> {
    let mut sum = q.to_vec();
    let mut cur = q.to_vec();
    for _ in 1..order {
        cur = transform_q(net, &cur, perm, m, o);
        for (s, c) in sum.iter_mut().zip(&cur) {
            *s += c;
        }
    }
    sum.iter().map(|s| s / order as f64).collect()
}

/// Random symmetric design: the projection of the layout plus random reduced offsets and joint
/// perturbations.
fn random_symmetric(red: &SymmetryReducer, design: &PlanarDesign, rng: &mut Rng) -> Vec<f64> {
    let mut r = red.reduce(&design.q).unwrap();
    for v in r.iter_mut() {
        *v += 0.3 * rng.sym();
    }
    red.expand(&r).unwrap()
}

fn torus_like() -> (PlanarDesign, SymmetryReducer) {
    let design = radial(22, 11, 2);
    let red = SymmetryReducer::new(
        &design,
        &Symmetry::Radial {
            order: 22,
            centre: None,
        },
    )
    .unwrap();
    (design, red)
}

#[test]
fn radial_torus_layout_has_62_reduced_variables_and_round_trips() {
    let (design, red) = torus_like();
    assert_eq!(design.network.num_joints, 242);
    assert_eq!(design.network.curves.len(), 44);
    assert_eq!(design.network.num_segments(), 440);
    // 11 joint orbits × 2 + 2 families × 10 segment orbits × 2 offsets (§8.7, Table 1).
    assert_eq!(red.n_r(), 62);
    assert_eq!(red.n_q(), 2 * 242 + 880);
    assert_eq!(red.joint_representative(22 * 5 + 7), Some(22 * 5));
    let a0 = red.asymmetry(&design.q).unwrap();
    eprintln!("radial layout asymmetry: {a0:?}");
    assert!(a0.joints < 1e-12 && a0.offsets == 0.0, "{a0:?}");

    let mut rng = Rng(1);
    let r = red
        .reduce(&design.q)
        .unwrap()
        .iter()
        .map(|v| v + 0.5 * rng.sym())
        .collect::<Vec<_>>();
    let q = red.expand(&r).unwrap();
    let r2 = red.reduce(&q).unwrap();
    let q2 = red.expand(&r2).unwrap();
    assert!(max_diff(&r, &r2) < 1e-12, "{}", max_diff(&r, &r2));
    assert!(max_diff(&q, &q2) < 1e-12, "{}", max_diff(&q, &q2));
    let a = red.asymmetry(&q).unwrap();
    eprintln!("random symmetric design asymmetry: {a:?}");
    assert!(a.joints < 1e-12 && a.offsets < 1e-12, "{a:?}");
}

#[test]
fn symmetric_designs_are_congruent_copies_of_themselves() {
    // The sign rules checked against geometry: a symmetric design must be invariant under its
    // symmetry when the image is computed from the rotated/reflected control polygons.
    let (design, red) = torus_like();
    let mut rng = Rng(2);
    let q = random_symmetric(&red, &design, &mut rng);
    let perm = radial_perm(22, 11);
    let img = transform_q(
        &design.network,
        &q,
        &perm,
        rotation(2.0 * std::f64::consts::PI / 22.0),
        red.centre(),
    );
    assert!(max_diff(&q, &img) < 1e-11, "{}", max_diff(&q, &img));

    for (nu, nv, cp, dir) in [
        (5, 4, 2, [1.0, 0.0]),
        (4, 3, 3, [1.0, 0.0]),
        (4, 3, 3, [0.0, 1.0]),
    ] {
        let design = grid(nu, nv, cp);
        let red = SymmetryReducer::new(
            &design,
            &Symmetry::Mirror {
                centre: None,
                direction: Some(dir),
            },
        )
        .unwrap();
        let q = random_symmetric(&red, &design, &mut rng);
        let (perm, f) = grid_mirror(nu, nv, dir);
        let img = transform_q(&design.network, &q, &perm, f, red.centre());
        assert!(max_diff(&q, &img) < 1e-12, "{}", max_diff(&q, &img));
    }
}

/// Joint permutation and reflection matrix of a regular grid mirrored about its middle row line
/// (`dir = +x`) or middle column line (`dir = +y`).
fn grid_mirror(nu: usize, nv: usize, dir: [f64; 2]) -> (Vec<usize>, [[f64; 2]; 2]) {
    let horizontal = dir[1] == 0.0;
    let perm = (0..nu)
        .flat_map(|i| {
            (0..nv).map(move |k| {
                if horizontal {
                    (nu - 1 - i) * nv + k
                } else {
                    i * nv + (nv - 1 - k)
                }
            })
        })
        .collect();
    let f = if horizontal {
        [[1.0, 0.0], [0.0, -1.0]]
    } else {
        [[-1.0, 0.0], [0.0, 1.0]]
    };
    (perm, f)
}

#[test]
fn symmetric_perturbation_stays_symmetric() {
    let (design, red) = torus_like();
    let mut rng = Rng(3);
    let q = random_symmetric(&red, &design, &mut rng);
    let dr = rng.vec(red.n_r(), 1e-3);
    let dq = red.apply_linear(&dr).unwrap();
    let q2: Vec<f64> = q.iter().zip(&dq).map(|(a, b)| a + b).collect();
    let a = red.asymmetry(&q2).unwrap();
    assert!(a.joints < 1e-12 && a.offsets < 1e-12, "{a:?}");
    let r = red.reduce(&q).unwrap();
    let r2 = red.reduce(&q2).unwrap();
    let moved: Vec<f64> = r2.iter().zip(&r).map(|(a, b)| a - b).collect();
    assert!(max_diff(&moved, &dr) < 1e-12);

    // A layout symmetric only to 0.01 (like the torus reference, 0.011 on a diagonal ~85) is
    // accepted, and its asymmetry is reported.
    let mut noisy = design.clone();
    for v in noisy.q[..2 * 242].iter_mut() {
        *v += 0.01 * rng.sym();
    }
    let red = SymmetryReducer::new(
        &noisy,
        &Symmetry::Radial {
            order: 22,
            centre: None,
        },
    )
    .unwrap();
    assert_eq!(red.n_r(), 62);
    let a = red.asymmetry(&noisy.q).unwrap();
    eprintln!("noisy (±0.01) layout asymmetry: {a:?}");
    assert!(a.joints > 1e-3 && a.joints < 0.02, "{a:?}");
}

#[test]
fn non_symmetric_design_is_detected_and_projected_least_squares() {
    let (design, red) = torus_like();
    let mut rng = Rng(4);
    let q: Vec<f64> = design.q.iter().map(|v| v + 0.2 * rng.sym()).collect();
    let a = red.asymmetry(&q).unwrap();
    eprintln!("non-symmetric design asymmetry: {a:?}");
    assert!(a.joints > 0.05 && a.offsets > 0.05, "{a:?}");
    let r = red.reduce(&q).unwrap();
    let p = red.expand(&r).unwrap();
    // Least squares: the residual is orthogonal to the columns of S; the projection is idempotent
    // and equals the group average.
    let res: Vec<f64> = q.iter().zip(&p).map(|(a, b)| a - b).collect();
    let normal = red.pull_back(&res).unwrap();
    assert!(normal.iter().all(|v| v.abs() < 1e-11), "{normal:?}");
    assert!(max_diff(&red.reduce(&p).unwrap(), &r) < 1e-12);
    let avg = group_average(
        &design.network,
        &q,
        &radial_perm(22, 11),
        rotation(2.0 * std::f64::consts::PI / 22.0),
        red.centre(),
        22,
    );
    assert!(max_diff(&avg, &p) < 1e-11, "{}", max_diff(&avg, &p));
}

#[test]
fn pull_back_is_the_exact_transpose() {
    let (_, radial_red) = torus_like();
    let design = grid(5, 4, 2);
    let mirror_red = SymmetryReducer::new(
        &design,
        &Symmetry::Mirror {
            centre: None,
            direction: None,
        },
    )
    .unwrap();
    let mut rng = Rng(5);
    for red in [&radial_red, &mirror_red] {
        for _ in 0..5 {
            let r = rng.vec(red.n_r(), 1.0);
            let dq = rng.vec(red.n_q(), 1.0);
            let lhs = dot(&red.apply_linear(&r).unwrap(), &dq);
            let rhs = dot(&r, &red.pull_back(&dq).unwrap());
            assert!((lhs - rhs).abs() < 1e-12 * (1.0 + lhs.abs()), "{lhs} {rhs}");
        }
    }
    // Entry by entry on the mirror grid: column c of S from apply_linear(e_c) equals row c of Sᵀ
    // from pull_back(e_i), and both match entries().
    let red = &mirror_red;
    let mut dense = vec![vec![0.0; red.n_r()]; red.n_q()];
    for (i, c, v) in red.entries() {
        dense[i][c] = v;
    }
    for c in 0..red.n_r() {
        let mut e = vec![0.0; red.n_r()];
        e[c] = 1.0;
        let col = red.apply_linear(&e).unwrap();
        for (v, row) in col.iter().zip(&dense) {
            assert_eq!(*v, row[c]);
        }
    }
    for i in 0..red.n_q() {
        let mut e = vec![0.0; red.n_q()];
        e[i] = 1.0;
        assert_eq!(red.pull_back(&e).unwrap(), dense[i]);
    }
}

#[test]
fn mirrored_regular_grids() {
    // (n_u, n_v, cp, direction, n_r): see the module docs for the cases.
    // 5×4, cp 2, mirror about the middle row (y = 0): rows 0↔4, 1↔3 (16 joint DOFs, A offsets
    // negated: 12), row 2 on the line (4 joints × 1 DOF, its A offsets forced to zero), B
    // segments 0↔3, 1↔2 reversed (2 × 2 per column × 4 columns = 16): 48.
    // 4×3, cp 3, about y = 0: 12 joint DOFs, A 12, B per column 3 (0↔2) + 2 (middle segment onto
    // itself reversed: o_0 = o_2, o_1 free) = 5 × 3 = 15: 39.
    // 4×3, cp 3, about x = 0: columns 0↔2 (8) + middle column on the line (4 × 1), A rows onto
    // themselves reversed (3 per row × 4 = 12), B column 0↔2 negated (9), column 1 zero: 33.
    let mut rng = Rng(6);
    for (nu, nv, cp, dir, n_r) in [
        (5, 4, 2, [1.0, 0.0], 48),
        (4, 3, 3, [1.0, 0.0], 39),
        (4, 3, 3, [0.0, 1.0], 33),
    ] {
        let design = grid(nu, nv, cp);
        let red = SymmetryReducer::new(
            &design,
            &Symmetry::Mirror {
                centre: None,
                direction: Some(dir),
            },
        )
        .unwrap();
        assert_eq!(red.n_r(), n_r, "{nu}×{nv} cp {cp} {dir:?}");
        let a0 = red.asymmetry(&design.q).unwrap();
        assert!(a0.joints < 1e-14 && a0.offsets == 0.0, "{a0:?}");
        // The projection of an arbitrary design is the average with its mirror image.
        let q: Vec<f64> = design.q.iter().map(|v| v + 0.2 * rng.sym()).collect();
        let a = red.asymmetry(&q).unwrap();
        assert!(a.joints > 0.01 && a.offsets > 0.01, "{a:?}");
        let (perm, f) = grid_mirror(nu, nv, dir);
        let avg = group_average(&design.network, &q, &perm, f, red.centre(), 2);
        let p = red.expand(&red.reduce(&q).unwrap()).unwrap();
        assert!(max_diff(&avg, &p) < 1e-12, "{}", max_diff(&avg, &p));
        let mirrored = transform_q(&design.network, &p, &perm, f, red.centre());
        assert!(max_diff(&mirrored, &p) < 1e-12);
    }

    // 5×4 about y = 0: joints of the middle row stay on the line, its A offsets are zero.
    let design = grid(5, 4, 2);
    let red = SymmetryReducer::new(
        &design,
        &Symmetry::Mirror {
            centre: None,
            direction: None,
        },
    )
    .unwrap();
    let q = red.expand(&rng.vec(red.n_r(), 1.0)).unwrap();
    let centre_y = red.centre()[1];
    for k in 0..4 {
        assert!((q[2 * (2 * 4 + k) + 1] - centre_y).abs() < 1e-15);
    }
    let seg = design.network.segments();
    for s in seg.iter().filter(|s| s.curve == 2) {
        for m in 0..s.num_offsets {
            assert_eq!(q[2 * 20 + s.first_offset + m], 0.0);
        }
    }
}

#[test]
fn identity_reducer() {
    let design = grid(3, 3, 1);
    let red = SymmetryReducer::new(&design, &Symmetry::None).unwrap();
    assert_eq!(red.n_r(), red.n_q());
    let q = Rng(7).vec(red.n_q(), 1.0);
    assert_eq!(red.expand(&q).unwrap(), q);
    assert_eq!(red.reduce(&q).unwrap(), q);
    assert_eq!(red.pull_back(&q).unwrap(), q);
    let a = red.asymmetry(&q).unwrap();
    assert_eq!((a.joints, a.offsets), (0.0, 0.0));
}

#[test]
fn non_symmetric_layouts_are_rejected() {
    let radial4 = Symmetry::Radial {
        order: 4,
        centre: None,
    };
    // A 3×4 rectangle has no 4-fold symmetry.
    let err = SymmetryReducer::new(&grid(3, 4, 1), &radial4).unwrap_err();
    assert!(matches!(err, ReduceError::NoImage { .. }), "{err}");
    eprintln!("{err}");

    // One joint of an 8-fold radial grid moved: the joint whose image would be joint 9 fails,
    // and the message names joint 9 as the nearest one.
    let mut design = radial(8, 3, 1);
    design.q[2 * 9] += 0.5;
    let err = SymmetryReducer::new(
        &design,
        &Symmetry::Radial {
            order: 8,
            centre: Some([0.0, 0.0]),
        },
    )
    .unwrap_err();
    eprintln!("{err}");
    match &err {
        ReduceError::NoImage { joint, nearest, .. } => {
            assert_eq!((*joint, *nearest), (8, 9), "{err}")
        }
        other => panic!("{other}"),
    }
    // Wrong order.
    let err = SymmetryReducer::new(
        &radial(8, 3, 1),
        &Symmetry::Radial {
            order: 3,
            centre: None,
        },
    )
    .unwrap_err();
    assert!(matches!(err, ReduceError::NoImage { .. }), "{err}");

    // A square grid: the joints are 4-fold symmetric, but rows (A) rotate onto columns (B).
    let err = SymmetryReducer::new(&grid(3, 3, 1), &radial4).unwrap_err();
    assert!(matches!(err, ReduceError::SegmentNoImage { .. }), "{err}");
    eprintln!("{err}");

    // Different interior control point counts on rotated segments.
    let d = radial(8, 3, 1);
    let mut net = d.network.clone();
    net.curves[0].interior_control_points[0] = 2;
    let mut q = d.q.clone();
    q.insert(2 * net.num_joints, 0.0);
    let d = PlanarDesign::new(net, q).unwrap();
    let err = SymmetryReducer::new(
        &d,
        &Symmetry::Radial {
            order: 8,
            centre: None,
        },
    )
    .unwrap_err();
    assert!(
        matches!(err, ReduceError::ControlPointMismatch { .. }),
        "{err}"
    );

    // Bad parameters and vector lengths.
    let design = grid(3, 3, 1);
    for (sym, opt) in [
        (
            Symmetry::Radial {
                order: 0,
                centre: None,
            },
            ReduceOptions::default(),
        ),
        (
            Symmetry::Mirror {
                centre: None,
                direction: Some([0.0, 0.0]),
            },
            ReduceOptions::default(),
        ),
        (
            Symmetry::Mirror {
                centre: Some([f64::NAN, 0.0]),
                direction: None,
            },
            ReduceOptions::default(),
        ),
        (Symmetry::None, ReduceOptions { tolerance: -1.0 }),
    ] {
        assert!(SymmetryReducer::with_options(&design, &sym, &opt).is_err());
    }
    let red = SymmetryReducer::new(
        &design,
        &Symmetry::Mirror {
            centre: None,
            direction: None,
        },
    )
    .unwrap();
    assert!(matches!(
        red.expand(&[0.0; 3]),
        Err(ReduceError::VectorLength { .. })
    ));
    assert!(red.reduce(&[0.0; 3]).is_err());
    assert!(red.pull_back(&[0.0; 3]).is_err());
    assert!(red.asymmetry(&[0.0; 3]).is_err());
}

#[test]
fn torus_reference_flat_layout_is_22_fold_symmetric() {
    // The reference flat state as a design of one-segment curves (2 interior control points
    // each, zero offsets); the family of a segment is that of the joints' rod A/B slots.
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/torus_symmetric/flat_initial.json.gz");
    let l = crate::import::linkage::read_reference_linkage(&path).unwrap();
    let mut is_a = vec![false; l.segments.len()];
    for j in &l.joints {
        for s in j.segments_a.iter().flatten() {
            is_a[*s] = true;
        }
    }
    let curves = l
        .segments
        .iter()
        .enumerate()
        .map(|(s, seg)| NetworkCurve {
            joints: vec![seg.start_joint.unwrap(), seg.end_joint.unwrap()],
            family: if is_a[s] { Family::A } else { Family::B },
            interior_control_points: vec![2],
        })
        .collect();
    let network = CurveNetwork {
        num_joints: l.joints.len(),
        curves,
    };
    let mut q: Vec<f64> = l.joints.iter().flat_map(|j| [j.pos[0], j.pos[1]]).collect();
    q.resize(network.num_design_vars(), 0.0);
    let design = PlanarDesign::new(network, q).unwrap();
    let red = SymmetryReducer::new(
        &design,
        &Symmetry::Radial {
            order: 22,
            centre: None,
        },
    )
    .unwrap();
    assert_eq!(red.n_r(), 62);
    let a = red.asymmetry(&design.q).unwrap();
    eprintln!("torus reference flat layout asymmetry: {a:?}");
    assert!(a.joints > 0.0 && a.joints < 0.02, "{a:?}");
}
