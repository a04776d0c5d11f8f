//! Tests of the DER: finite differences, AD oracle, invariants and analytic cases
//! (docs/design/VALIDATION.md §1 V2, V12, §5).

use nalgebra::{Matrix3, Rotation3, Unit, Vector2, Vector3};

use super::*;

type V3 = Vector3<f64>;

/// Small deterministic generator (SplitMix64), so tests are reproducible without extra crates.
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }
    /// Uniform in [-1, 1).
    fn sym(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    }
    fn v3(&mut self) -> V3 {
        V3::new(self.sym(), self.sym(), self.sym())
    }
}

const MAT: RodMaterial = RodMaterial {
    stretch: 50.0,
    bend: [2.0, 0.7],
    twist: 1.1,
};

/// A curved, non-planar, twisted rest shape (perturbed helix with random rest angles), per-edge
/// materials and mixed densities; the state is then moved to a random non-planar twisted
/// configuration. If `off_source`, the source frame is left at an intermediate state so the
/// evaluation point is away from the source.
fn random_rod(nv: usize, seed: u64, model: BendingModel, off_source: bool) -> ElasticRod {
    let mut rng = Rng(seed);
    let rest: Vec<V3> = (0..nv)
        .map(|i| {
            let s = i as f64 * 0.45;
            V3::new(s.cos(), s.sin(), 0.25 * s) + rng.v3() * 0.05
        })
        .collect();
    let rest_theta: Vec<f64> = (0..nv - 1).map(|_| 0.4 * rng.sym()).collect();
    let mats: Vec<RodMaterial> = (0..nv - 1)
        .map(|_| RodMaterial {
            stretch: MAT.stretch * (1.0 + 0.3 * rng.sym()),
            bend: [
                MAT.bend[0] * (1.0 + 0.3 * rng.sym()),
                MAT.bend[1] * (1.0 + 0.3 * rng.sym()),
            ],
            twist: MAT.twist * (1.0 + 0.3 * rng.sym()),
        })
        .collect();
    let mut rod =
        ElasticRod::from_rest_state(&rest, &rest_theta, Stiffness::PerEdge(&mats)).expect("rod");
    rod.set_bending_model(model);
    let dens: Vec<f64> = (0..nv - 1)
        .map(|j| if j == 0 || j == nv - 2 { 0.5 } else { 1.0 })
        .collect();
    rod.set_densities(&dens).expect("densities");
    // Perturb the rest lengths slightly so stretching is active, and the rest curvature.
    let rl: Vec<f64> = rod
        .rest_lengths()
        .iter()
        .map(|l| l * (1.0 + 0.05 * rng.sym()))
        .collect();
    rod.set_rest_lengths(&rl).expect("rest lengths");
    let rk: Vec<Vector2<f64>> = rod
        .rest_kappas()
        .iter()
        .map(|k| k + Vector2::new(0.05 * rng.sym(), 0.05 * rng.sym()))
        .collect();
    rod.set_rest_kappas(&rk).expect("rest kappas");
    let step = |rod: &mut ElasticRod, rng: &mut Rng, amp: f64, tamp: f64| {
        let x: Vec<V3> = rod.positions().iter().map(|p| p + rng.v3() * amp).collect();
        let th: Vec<f64> = rod.thetas().iter().map(|t| t + tamp * rng.sym()).collect();
        rod.set_state(&x, &th).expect("state");
    };
    step(&mut rod, &mut rng, 0.12, 0.6);
    rod.update_source_frame();
    if off_source {
        step(&mut rod, &mut rng, 0.08, 0.4);
    }
    rod
}

fn energy_at(rod: &mut ElasticRod, dofs: &[f64]) -> f64 {
    rod.set_dofs(dofs).expect("dofs");
    rod.energy()
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0, |m, x| m.max(x.abs()))
}

fn max_abs_diff(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).fold(0.0, |m, (x, y)| m.max((x - y).abs()))
}

const MODELS: [BendingModel; 2] = [BendingModel::Bergou2008, BendingModel::Bergou2010];

/// Gradient vs central differences of the full path-dependent energy, away from the source
/// frame, over all positions and angles. Step 1e-6: truncation ~h²·E''' ≈ 1e-12 and round-off
/// ~ε·E/h ≈ 1e-10 relative to gradients of order 1–10, so 1e-6 relative is a safe bound
/// (VALIDATION §5) that still catches any missing term (those are O(1) relative).
#[test]
fn gradient_matches_finite_differences() {
    for model in MODELS {
        for seed in [1u64, 2, 3] {
            let mut rod = random_rod(7, seed, model, true);
            let g = rod.gradient();
            let x0 = rod.dofs();
            let h = 1e-6;
            let mut fd = vec![0.0; x0.len()];
            for k in 0..x0.len() {
                let mut xp = x0.clone();
                xp[k] += h;
                let ep = energy_at(&mut rod, &xp);
                xp[k] -= 2.0 * h;
                let em = energy_at(&mut rod, &xp);
                fd[k] = (ep - em) / (2.0 * h);
            }
            let rel = max_abs_diff(&g, &fd) / max_abs(&g);
            println!("{model:?} seed {seed}: gradient rel err {rel:.2e}");
            assert!(rel < 1e-6, "{model:?} seed {seed}: rel {rel}");
        }
    }
}

/// Hessian right after a source update vs central differences of the full gradient (no source
/// update inside the difference). Step 1e-6: error ~1e-9 relative; 1e-5 is VALIDATION §5's bound.
#[test]
fn hessian_matches_finite_differences_at_source() {
    for model in MODELS {
        for seed in [4u64, 5] {
            let mut rod = random_rod(7, seed, model, false);
            let hs = rod.hessian_dense();
            let x0 = rod.dofs();
            let n = x0.len();
            let h = 1e-6;
            let mut fd = vec![0.0; n * n];
            for k in 0..n {
                let mut xp = x0.clone();
                xp[k] += h;
                rod.set_dofs(&xp).expect("dofs");
                let gp = rod.gradient();
                xp[k] -= 2.0 * h;
                rod.set_dofs(&xp).expect("dofs");
                let gm = rod.gradient();
                for r in 0..n {
                    fd[r * n + k] = (gp[r] - gm[r]) / (2.0 * h);
                }
            }
            let rel = max_abs_diff(&hs.data, &fd) / max_abs(&hs.data);
            println!("{model:?} seed {seed}: Hessian vs FD rel err {rel:.2e}");
            assert!(rel < 1e-5, "{model:?} seed {seed}: rel {rel}");
        }
    }
}

/// Analytic energy, gradient (also away from the source) and source-frame Hessian vs the
/// hyper-dual AD oracle of the full path-dependent energy. AD is exact up to round-off, so the
/// agreement should be ~1e-13; 1e-10 relative (max-norm) leaves room for cancellation.
#[test]
fn derivatives_match_ad_oracle() {
    for model in MODELS {
        for seed in [6u64, 7, 8] {
            // Away from the source: energy and gradient.
            let rod = random_rod(6, seed, model, true);
            let (e_ad, g_ad, _) = rod.ad_full();
            let g = rod.gradient();
            let e = rod.energy();
            let rel_e = (e - e_ad).abs() / e.abs();
            let rel_g = max_abs_diff(&g, &g_ad) / max_abs(&g_ad);
            // At the source: Hessian.
            let mut rod = rod;
            rod.update_source_frame();
            let (_, _, h_ad) = rod.ad_full();
            let h = rod.hessian_dense();
            let rel_h = max_abs_diff(&h.data, &h_ad) / max_abs(&h_ad);
            println!("{model:?} seed {seed}: AD rel err energy {rel_e:.1e} grad {rel_g:.1e} Hessian {rel_h:.1e}");
            assert!(rel_e < 1e-12 && rel_g < 1e-10 && rel_h < 1e-10);
        }
    }
}

/// Per-stencil blocks against the oracle (this is the form the linkage consumes).
#[test]
fn stencil_blocks_match_ad_oracle() {
    let rod = {
        let mut r = random_rod(5, 11, BendingModel::Bergou2008, true);
        r.update_source_frame();
        r
    };
    for i in 1..4 {
        let s = rod.bend_twist_stencil(i, true);
        let (e, g, h) = rod.ad_bend_twist_stencil(i);
        let rel_e = ((s.bend_energy + s.twist_energy) - e).abs() / e.abs();
        let rel_g = (s.gradient - g).amax() / g.amax();
        let rel_h = (s.hessian - h).amax() / h.amax();
        // Same reasoning as `derivatives_match_ad_oracle`.
        assert!(
            rel_e < 1e-12 && rel_g < 1e-10 && rel_h < 1e-10,
            "{i}: {rel_e} {rel_g} {rel_h}"
        );
    }
}

/// ∂E/∂p (rest lengths, κ̄1) vs central differences; mixed derivative ∂(∇E)/∂p vs central
/// differences of the gradient; JVP and VJP are transposes of each other. Step 1e-6 as above.
#[test]
fn rest_derivatives_match_finite_differences() {
    for model in MODELS {
        let mut rod = random_rod(7, 21, model, true);
        let p0 = rod.rest_params();
        let np = p0.len();
        let n = rod.num_dofs();
        let gp_an = rod.rest_gradient();
        let h = 1e-6;
        let mut gp_fd = vec![0.0; np];
        let mut max_mixed_err: f64 = 0.0;
        let mut max_mixed: f64 = 0.0;
        for k in 0..np {
            let mut dp = vec![0.0; np];
            dp[k] = 1.0;
            let mut jv = vec![0.0; n];
            rod.mixed_jvp(&dp, &mut jv).expect("jvp");
            let mut p = p0.clone();
            p[k] += h;
            rod.set_rest_params(&p).expect("p");
            let ep = rod.energy();
            let gpl = rod.gradient();
            p[k] -= 2.0 * h;
            rod.set_rest_params(&p).expect("p");
            let em = rod.energy();
            let gmi = rod.gradient();
            rod.set_rest_params(&p0).expect("p");
            gp_fd[k] = (ep - em) / (2.0 * h);
            for r in 0..n {
                let fd = (gpl[r] - gmi[r]) / (2.0 * h);
                max_mixed_err = max_mixed_err.max((fd - jv[r]).abs());
                max_mixed = max_mixed.max(jv[r].abs());
            }
        }
        let rel_g = max_abs_diff(&gp_an, &gp_fd) / max_abs(&gp_an);
        let rel_m = max_mixed_err / max_mixed;
        println!("{model:?}: rest gradient rel err {rel_g:.2e}, mixed rel err {rel_m:.2e}");
        assert!(rel_g < 1e-6 && rel_m < 1e-6, "{rel_g} {rel_m}");
        // Transpose consistency: w·(J dp) = (Jᵀ w)·dp to round-off (1e-12 relative).
        let mut rng = Rng(99);
        let w: Vec<f64> = (0..n).map(|_| rng.sym()).collect();
        let dp: Vec<f64> = (0..np).map(|_| rng.sym()).collect();
        let mut jv = vec![0.0; n];
        let mut jtw = vec![0.0; np];
        rod.mixed_jvp(&dp, &mut jv).expect("jvp");
        rod.mixed_vjp(&w, &mut jtw).expect("vjp");
        let a: f64 = w.iter().zip(&jv).map(|(x, y)| x * y).sum();
        let b: f64 = jtw.iter().zip(&dp).map(|(x, y)| x * y).sum();
        assert!((a - b).abs() < 1e-12 * a.abs().max(1.0));
    }
}

/// Rest state has zero energy and zero gradient for straight, planar-curved and twisted helical
/// rest shapes (V12). Bound: energies are 0 up to round-off squared (~1e-30·EA·L), gradients
/// ~ε times stiffness/length; we allow 1e-14·EA·L and 1e-10·EA.
#[test]
fn rest_state_has_zero_energy_and_gradient() {
    let nv = 12;
    let straight: Vec<V3> = (0..nv).map(|i| V3::new(0.3 * i as f64, 0.0, 0.0)).collect();
    let arc: Vec<V3> = (0..nv)
        .map(|i| {
            let s = 0.3 * i as f64;
            V3::new(2.0 * s.sin(), 2.0 * (1.0 - s.cos()), 0.0)
        })
        .collect();
    let helix: Vec<V3> = (0..nv)
        .map(|i| {
            let s = 0.5 * i as f64;
            V3::new(s.cos(), s.sin(), 0.3 * s)
        })
        .collect();
    let twist: Vec<f64> = (0..nv - 1).map(|j| 0.37 * j as f64 - 0.2).collect();
    for model in MODELS {
        let mut cases = vec![
            ("straight", &straight, vec![0.0; nv - 1]),
            ("twisted straight", &straight, twist.clone()),
            ("arc", &arc, vec![0.0; nv - 1]),
            (
                "helix (torsion, transported frame)",
                &helix,
                vec![0.0; nv - 1],
            ),
            ("helix, rotated sections", &helix, vec![0.7; nv - 1]),
        ];
        // With rest angles that differ between the two edges of a curved corner, the two corner
        // curvatures differ by a rotation, and Bergou 2008's single shared κ̄_i
        // (docs/design/MATH.md §2.5) cannot match both; the vertex-averaged Bergou 2010 energy is
        // exactly zero there.
        if model == BendingModel::Bergou2010 {
            cases.push(("twisted helix", &helix, twist.clone()));
        }
        for (name, pts, th) in cases {
            let mut rod =
                ElasticRod::from_rest_state(pts, &th, Stiffness::Homogeneous(MAT)).expect("rod");
            rod.set_bending_model(model);
            let total_len: f64 = rod.rest_lengths().iter().sum();
            let e = rod.energy();
            let g = max_abs(&rod.gradient());
            println!("{model:?} {name}: E = {e:.1e}, |g|∞ = {g:.1e}");
            assert!(e <= 1e-14 * MAT.stretch * total_len, "{name}: {e}");
            assert!(g <= 1e-10 * MAT.stretch, "{name}: {g}");
        }
    }
}

/// Rigid motions of positions and frames leave the energy unchanged and rotate the position
/// gradient (angles unchanged), to 1e-12 relative (VALIDATION §5): only round-off differs.
#[test]
fn rigid_motion_invariance() {
    for model in MODELS {
        let mut rod = random_rod(8, 31, model, true);
        let e0 = rod.energy();
        let g0 = rod.gradient();
        let rot = Rotation3::from_axis_angle(&Unit::new_normalize(V3::new(0.3, -1.0, 0.5)), 2.1);
        let r: Matrix3<f64> = *rot.matrix();
        rod.apply_rigid_motion(&r, &V3::new(3.0, -7.0, 1.5));
        let e1 = rod.energy();
        let g1 = rod.gradient();
        let nv = rod.num_vertices();
        let mut g0r = g0.clone();
        for i in 0..nv {
            let v = r * V3::new(g0[3 * i], g0[3 * i + 1], g0[3 * i + 2]);
            g0r[3 * i..3 * i + 3].copy_from_slice(v.as_slice());
        }
        let rel_e = (e1 - e0).abs() / e0;
        let rel_g = max_abs_diff(&g1, &g0r) / max_abs(&g0);
        println!("{model:?}: rigid motion rel change energy {rel_e:.1e}, gradient {rel_g:.1e}");
        assert!(rel_e < 1e-12 && rel_g < 1e-12);
    }
}

/// VALIDATION V2(a): a naturally curved rod (rest turning angle 2π/N per interior vertex)
/// evaluated straight has E_N/E = ((N−1)/N)(tan(π/N)/(π/N))², E = 2π²B/L, to 1e-12 (both
/// models agree here since both corners have the same curvature; both signs of curvature).
#[test]
fn v2_naturally_curved_rod_straightened() {
    let b = 1.3;
    let len = 1.0;
    for n in [20usize, 50, 100] {
        for sign in [1.0, -1.0] {
            for model in MODELS {
                let l = len / n as f64;
                let dphi = sign * 2.0 * std::f64::consts::PI / n as f64;
                let mut pts = vec![V3::zeros()];
                for j in 0..n {
                    let ang = dphi * j as f64;
                    let p = pts[j] + V3::new(ang.cos(), ang.sin(), 0.0) * l;
                    pts.push(p);
                }
                let mat = RodMaterial {
                    stretch: 1e3,
                    bend: [b, b],
                    twist: 1.0,
                };
                let mut rod = ElasticRod::new(&pts, Stiffness::Homogeneous(mat)).expect("rod");
                rod.set_bending_model(model);
                let kbar = rod.rest_kappas()[n / 2].x;
                let expect_k = sign * 2.0 * (std::f64::consts::PI / n as f64).tan();
                assert!(
                    (kbar - expect_k).abs() < 1e-12,
                    "rest kappa {kbar} vs {expect_k}"
                );
                // Evaluate the straight configuration on a rod whose rest frame is the straight
                // line (jumping the arc's time-parallel frame to a line in one step would
                // transport through antiparallel tangents) but whose rest lengths and rest
                // curvatures are those of the arc: exactly V2's bookkeeping question.
                let straight: Vec<V3> = (0..=n).map(|i| V3::new(i as f64 * l, 0.0, 0.0)).collect();
                let kappas = rod.rest_kappas().to_vec();
                let rls = rod.rest_lengths().to_vec();
                let mut rod = ElasticRod::new(&straight, Stiffness::Homogeneous(mat)).expect("rod");
                rod.set_bending_model(model);
                rod.set_rest_kappas(&kappas).expect("kappa");
                rod.set_rest_lengths(&rls).expect("rest lengths");
                let e = rod.energy();
                let nf = n as f64;
                let q = (std::f64::consts::PI / nf).tan() / (std::f64::consts::PI / nf);
                let expect =
                    2.0 * std::f64::consts::PI.powi(2) * b / len * ((nf - 1.0) / nf) * q * q;
                println!(
                    "N={n} sign {sign} {model:?}: E_N/E = {:.12}",
                    e / (2.0 * std::f64::consts::PI.powi(2) * b / len)
                );
                assert!((e - expect).abs() < 1e-12 * expect, "{e} vs {expect}");
                assert!(rod.energy_twist().abs() < 1e-20);
            }
        }
    }
}

/// 2π bookkeeping of the reference twist: the last edge sweeps a cone of half-angle ψ = 120°
/// about the preceding edge in small steps with a source update after each; the reference twist
/// must follow the holonomy continuously to ±2π(1 − cos ψ) = ±3π (beyond ±π, so only correct
/// unwrapping gets there) and the energy must not jump. Tolerance 1e-4: the discrete path of
/// 4000 minimal rotations approximates the continuous holonomy with error O(Δφ²) ≈ 1e-6.
#[test]
fn reference_twist_unwraps_through_whole_turns() {
    let psi = 2.0 * std::f64::consts::PI / 3.0;
    let end = |phi: f64| {
        V3::new(
            2.0 + psi.cos(),
            psi.sin() * phi.cos(),
            psi.sin() * phi.sin(),
        )
    };
    let pts = vec![V3::zeros(), V3::x(), V3::x() * 2.0, end(0.0)];
    let mat = RodMaterial {
        stretch: 100.0,
        bend: [1.0, 1.0],
        twist: 1.0,
    };
    let mut rod = ElasticRod::new(&pts, Stiffness::Homogeneous(mat)).expect("rod");
    rod.set_rest_kappas(&[Vector2::zeros(); 4]).expect("kappa");
    let steps = 4000;
    let mut prev = rod.energy();
    let mut max_jump: f64 = 0.0;
    for s in 1..=steps {
        let phi = 2.0 * std::f64::consts::PI * s as f64 / steps as f64;
        let mut x = pts.clone();
        x[3] = end(phi);
        rod.set_state(&x, &[0.0; 3]).expect("state");
        let e = rod.energy();
        max_jump = max_jump.max((e - prev).abs());
        prev = e;
        rod.update_source_frame();
    }
    let m = rod.reference_twists()[2];
    let expect = 2.0 * std::f64::consts::PI * (1.0 - psi.cos());
    let e_twist = rod.energy_twist();
    let e_expect = expect * expect / 2.0; // β (3π)² / L̄ with L̄ = 2
    println!(
        "final reference twist {m:.8} (expected ±{expect:.8}), max energy step {max_jump:.2e}"
    );
    assert!((m.abs() - expect).abs() < 1e-4);
    assert!((e_twist - e_expect).abs() < 1e-4 * e_expect);
    // A 2π wrap would jump the twist energy by ~β((3π)² − π²)/L̄ ≈ 39; smooth steps are
    // bounded by dE ≈ (2βm/L̄)·dm ≤ 3π·(3π/4000) ≈ 2.2e-2.
    assert!(max_jump < 3e-2, "energy jump {max_jump}");
}

/// Lumped mass: for a uniform translation velocity v, vᵀ M v = Σ ρ_j ē_j A |v|² (VALIDATION §5),
/// exact up to round-off (1e-14 relative).
#[test]
fn lumped_mass_translation() {
    let rod = random_rod(9, 41, BendingModel::Bergou2008, false);
    let (a, i11, i22) = (0.2, 6.7e-4, 1.7e-2);
    let m = rod.lumped_mass(a, i11, i22);
    let v = V3::new(0.3, -1.2, 0.5);
    let nv = rod.num_vertices();
    let mut vmv = 0.0;
    for i in 0..nv {
        for k in 0..3 {
            vmv += m[3 * i + k] * v[k] * v[k];
        }
    }
    let expect: f64 = rod
        .rest_lengths()
        .iter()
        .zip(rod.densities())
        .map(|(l, r)| r * l * a)
        .sum::<f64>()
        * v.norm_squared();
    assert!((vmv - expect).abs() < 1e-14 * expect);
    // Angle entries: ρ ē (I11 + I22).
    let j = 3;
    let tj = m[rod.theta_dof(j)];
    let ej = rod.densities()[j] * rod.rest_lengths()[j] * (i11 + i22);
    assert!((tj - ej).abs() < 1e-15);
}

/// A non-positive rest length makes the energy +∞ (line searches then backtrack, §2.6).
#[test]
fn nonpositive_rest_length_gives_infinite_energy() {
    let mut rod = random_rod(5, 51, BendingModel::Bergou2008, false);
    let mut rl = rod.rest_lengths().to_vec();
    rl[2] = 0.0;
    rod.set_rest_lengths(&rl).expect("rest lengths");
    assert_eq!(rod.energy(), f64::INFINITY);
    assert!(matches!(
        ElasticRod::new(&[V3::zeros(), V3::x()], Stiffness::Homogeneous(MAT)),
        Err(DerError::TooFewVertices(2))
    ));
}

/// Timing (prints only): energy, gradient and Hessian assembly for a rod of 10⁴ vertices.
#[test]
fn timing_10k_vertices() {
    let nv = 10_000;
    let pts: Vec<V3> = (0..nv)
        .map(|i| {
            let s = i as f64 * 0.05;
            V3::new(s.cos(), s.sin(), 0.1 * s)
        })
        .collect();
    let mut rod = ElasticRod::new(&pts, Stiffness::Homogeneous(MAT)).expect("rod");
    let mut rng = Rng(7);
    let x: Vec<V3> = pts.iter().map(|p| p + rng.v3() * 0.01).collect();
    let th: Vec<f64> = (0..nv - 1).map(|_| 0.1 * rng.sym()).collect();
    rod.set_state(&x, &th).expect("state");
    rod.update_source_frame();
    let mut g = vec![0.0; rod.num_dofs()];
    let mut sink = TripletSink::default();
    sink.triplets.reserve(36 * (nv - 1) + 121 * (nv - 2));
    let t0 = std::time::Instant::now();
    let e = rod.energy();
    let t1 = std::time::Instant::now();
    rod.gradient_into(&mut g).expect("gradient");
    let t2 = std::time::Instant::now();
    rod.hessian_into(&mut sink);
    let t3 = std::time::Instant::now();
    // Summing sink: the cost of the stencil computations without memory traffic.
    struct Sum(f64);
    impl HessianSink for Sum {
        fn add(&mut self, _: usize, _: usize, v: f64) {
            self.0 += v;
        }
    }
    let mut sum = Sum(0.0);
    // Best of 5: the machine is shared, single runs are noisy.
    let mut best = f64::INFINITY;
    let mut e2 = 0.0;
    for _ in 0..5 {
        let t4 = std::time::Instant::now();
        e2 = rod
            .energy_gradient_hessian(&mut g, &mut sum)
            .expect("assembly");
        best = best.min((std::time::Instant::now() - t4).as_secs_f64() * 1e3);
    }
    let ms = |a: std::time::Instant, b: std::time::Instant| (b - a).as_secs_f64() * 1e3;
    println!(
        "nv = {nv}: energy {:.2} ms, gradient {:.2} ms, Hessian into triplets ({} entries) {:.2} ms, \
         fused energy+gradient+Hessian into a summing sink {:.2} ms (best of 5) (E = {e:.3e})",
        ms(t0, t1),
        ms(t1, t2),
        sink.triplets.len(),
        ms(t2, t3),
        best,
    );
    assert_eq!(sink.triplets.len(), 36 * (nv - 1) + 121 * (nv - 2));
    // The fused pass sums the same terms in a different order: equal to round-off.
    assert!((e2 - e).abs() < 1e-12 * e);
}

/// Step sweep of the finite-difference gradient check over 1e-8…1e-2 (VALIDATION §5): prints the
/// V-shaped error curve and asserts that its minimum is far below the 1e-6 bound, i.e. that the
/// agreement is limited by truncation/round-off and not by a wrong term (which would flatten the
/// V at an O(1)·h⁰ level).
#[test]
fn gradient_fd_step_sweep() {
    let mut rod = random_rod(6, 61, BendingModel::Bergou2008, true);
    let g = rod.gradient();
    let x0 = rod.dofs();
    let mut best = f64::INFINITY;
    for e in -8..=-2 {
        let h = 10f64.powi(e);
        let mut err: f64 = 0.0;
        for k in 0..x0.len() {
            let mut xp = x0.clone();
            xp[k] += h;
            let ep = energy_at(&mut rod, &xp);
            xp[k] -= 2.0 * h;
            let em = energy_at(&mut rod, &xp);
            err = err.max(((ep - em) / (2.0 * h) - g[k]).abs());
        }
        let rel = err / max_abs(&g);
        best = best.min(rel);
        println!("step 1e{e}: gradient FD rel err {rel:.2e}");
    }
    assert!(best < 1e-8);
}

/// Stencils are independent read-only evaluations: a parallel evaluation with rayon gives
/// bit-identical blocks (exact equality) to the serial one.
#[test]
fn stencils_evaluate_in_parallel() {
    use rayon::prelude::*;
    let rod = random_rod(40, 71, BendingModel::Bergou2008, false);
    let par: Vec<BendTwistStencil> = (1..rod.num_vertices() - 1)
        .into_par_iter()
        .map(|i| rod.bend_twist_stencil(i, true))
        .collect();
    for (k, s) in par.iter().enumerate() {
        let t = rod.bend_twist_stencil(k + 1, true);
        assert_eq!(s.gradient, t.gradient);
        assert_eq!(s.hessian, t.hessian);
        assert_eq!(s.dofs, t.dofs);
    }
}
