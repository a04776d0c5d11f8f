use super::*;
use crate::import::linkage::{read_reference_linkage, ReferenceLinkage};

pub(crate) fn load(model: &str, state: &str) -> (ReferenceLinkage, Linkage) {
    let p = format!(
        "{}/tests/data/{model}/{state}.json.gz",
        env!("CARGO_MANIFEST_DIR")
    );
    let r = read_reference_linkage(std::path::Path::new(&p)).unwrap();
    let l = r.to_linkage().unwrap();
    (r, l)
}

pub(crate) use crate::testing::Lcg;

/// Terminal vertices and angles regenerated from the joints equal the stored deformed state
/// (docs/design/VALIDATION.md §4: achieved 1.4e-14 on dome02). Coordinates are O(50), so 1e-12
/// absolute is ~2e-14 relative; the DOF vector equals the stored one exactly.
fn check_terminals(model: &str, state: &str) {
    let (r, l) = load(model, state);
    let mut max_x = 0.0f64;
    let mut max_t = 0.0f64;
    for (s, seg) in l.segments().iter().enumerate() {
        let ds = &r.segments[s].rod.deformed_state;
        for (v, p) in seg.rod.positions().iter().enumerate() {
            let q = V3::new(ds.points[v][0], ds.points[v][1], ds.points[v][2]);
            max_x = max_x.max((p - q).norm());
        }
        for (e, t) in seg.rod.thetas().iter().enumerate() {
            max_t = max_t.max((t - ds.thetas[e]).abs());
        }
    }
    println!("{model}/{state}: terminal vertices {max_x:e}, angles {max_t:e}");
    assert!(
        max_x < 1e-12,
        "{model}/{state}: vertices differ by {max_x:e}"
    );
    assert!(max_t < 1e-12, "{model}/{state}: angles differ by {max_t:e}");
    let d = r.derived.as_ref().unwrap();
    assert_eq!(l.num_dofs(), d.num_dofs);
}

#[test]
fn terminal_edges_reproduce_the_stored_states() {
    check_terminals("dome02", "flat_initial");
    check_terminals("dome02", "deployed_initial");
    check_terminals("shell02", "deployed_initial");
}

fn check_energy(model: &str, state: &str) {
    let (r, l) = load(model, state);
    let e = l.energy_breakdown();
    let want = &r.derived.as_ref().unwrap().elastic_energy;
    println!(
        "{model}/{state}: stretch {:e} bend {:e} twist {:e} barrier {:e} total {:.16e} (ref {:.16e})",
        e.stretch, e.bend, e.twist, e.barrier, e.total(), want.total
    );
    // docs/design/VALIDATION.md §4: energies to 1e-10 relative. Parts are compared relative to the
    // total, because the flat stretching/bending parts are tiny sums of cancelling round-off.
    let tol = 1e-10 * want.total.abs();
    for (name, ours, theirs) in [
        ("stretch", e.stretch, want.stretch),
        ("bend", e.bend, want.bend),
        ("twist", e.twist, want.twist),
        ("barrier", e.barrier, want.angle_penalty),
        ("total", e.total(), want.total),
    ] {
        assert!(
            (ours - theirs).abs() <= tol,
            "{model}/{state} {name}: {ours:e} vs {theirs:e}"
        );
    }
}

#[test]
fn energies_match_dome02_and_shell02() {
    for m in ["dome02", "shell02"] {
        check_energy(m, "flat_initial");
        check_energy(m, "deployed_initial");
    }
}

#[test]
fn energies_match_torus_and_flower() {
    for m in ["torus_symmetric", "flower01"] {
        check_energy(m, "flat_initial");
        check_energy(m, "deployed_initial");
    }
}

/// A random perturbation of a deployed state touching every DOF kind, with ω ≠ 0 on all joints.
pub(crate) fn perturbed(l: &Linkage, seed: u64, scale: f64) -> Vec<f64> {
    let mut rng = Lcg::new(seed);
    let mut x = l.dofs().to_vec();
    for v in x.iter_mut() {
        *v += scale * rng.next();
    }
    x
}

/// Indices of a sample of DOFs of every kind: free vertex coordinates and angles of a few
/// segments, and all 9 variables of a few joints.
pub(crate) fn sample_dofs(l: &Linkage) -> Vec<usize> {
    let mut idx = Vec::new();
    let lay = l.layout();
    for s in [0usize, 7, 31] {
        let d = &lay.segments[s];
        let fv = d.free_vertices();
        for v in [fv.start, fv.start + 1, fv.end - 1] {
            idx.extend((0..3).map(|c| d.vertex_dof(v, c)));
        }
        let fe = d.free_edges();
        idx.extend([d.edge_dof(fe.start), d.edge_dof(fe.end - 1)]);
    }
    for j in [0usize, 5, 23] {
        idx.extend(lay.joint_offset[j]..lay.joint_offset[j] + 9);
    }
    idx
}

/// Gradient vs central differences on a perturbed deployed dome02 state (ω ≠ 0, source frame
/// not updated, so the transport terms of the terminal angles matter). h = 1e-6 gives truncation
/// ~h²·E''' and round-off ~ε·E/h ≈ 1e-10·scale; the spec's bar is 1e-6 relative to the largest
/// gradient entry.
#[test]
fn gradient_matches_finite_differences() {
    let (_, mut l) = load("dome02", "deployed_initial");
    let x = perturbed(&l, 7, 1e-3);
    l.set_dofs(&x).unwrap();
    let mut g = vec![0.0; l.num_dofs()];
    l.energy_gradient(&mut g).unwrap();
    let gmax = g.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    let h = 1e-6;
    let mut worst = 0.0f64;
    for &i in &sample_dofs(&l) {
        let mut xp = x.clone();
        xp[i] += h;
        l.set_dofs(&xp).unwrap();
        let ep = l.energy();
        xp[i] -= 2.0 * h;
        l.set_dofs(&xp).unwrap();
        let em = l.energy();
        let fd = (ep - em) / (2.0 * h);
        let err = (fd - g[i]).abs() / gmax;
        worst = worst.max(err);
        assert!(err < 1e-6, "dof {i}: analytic {} vs fd {fd}", g[i]);
    }
    println!("gradient FD: worst relative error {worst:e} (|g|max {gmax:e})");
}

/// Hessian at the updated source vs central differences of the full gradient (no source
/// update inside the difference). Same step reasoning; 1e-5 relative to the largest entry of
/// the compared columns, as in docs/design/VALIDATION.md §5.
#[test]
fn hessian_matches_finite_differences_of_the_gradient() {
    let (_, mut l) = load("dome02", "deployed_initial");
    let x = perturbed(&l, 11, 1e-3);
    l.set_dofs(&x).unwrap();
    l.begin_iteration().unwrap();
    let x = l.dofs().to_vec();
    let n = l.num_dofs();
    let mut g = vec![0.0; n];
    let mut hv = vec![0.0; l.hessian_pattern().nnz()];
    l.energy_gradient_hessian(&mut g, &mut hv).unwrap();
    let pat = l.hessian_pattern().clone();
    let h = 1e-6;
    let mut worst = 0.0f64;
    let (mut gp, mut gm) = (vec![0.0; n], vec![0.0; n]);
    let mut col = vec![0.0; n];
    for &i in &sample_dofs(&l) {
        let mut xp = x.clone();
        xp[i] += h;
        l.set_dofs(&xp).unwrap();
        l.energy_gradient(&mut gp).unwrap();
        xp[i] -= 2.0 * h;
        l.set_dofs(&xp).unwrap();
        l.energy_gradient(&mut gm).unwrap();
        pat.column(&hv, i, &mut col);
        let scale = col.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for r in 0..n {
            let fd = (gp[r] - gm[r]) / (2.0 * h);
            let err = (fd - col[r]).abs() / scale;
            worst = worst.max(err);
            assert!(err < 1e-5, "H[{r},{i}] = {} vs fd {fd}", col[r]);
        }
    }
    println!("Hessian FD: worst relative error {worst:e}");
}

/// Rigid motions leave the energy unchanged and rotate position gradients (10⁻¹² relative,
/// docs/design/VALIDATION.md §5; round-off of sums of O(10³) terms stays well below).
#[test]
fn rigid_motion_invariance() {
    let (_, mut l) = load("dome02", "deployed_initial");
    let x = perturbed(&l, 3, 1e-3);
    l.set_dofs(&x).unwrap();
    let n = l.num_dofs();
    let mut g0 = vec![0.0; n];
    let e0 = l.energy_gradient(&mut g0).unwrap();
    let rot = nalgebra::Rotation3::new(V3::new(0.3, -0.5, 0.8)).into_inner();
    let tr = V3::new(5.0, -3.0, 2.0);
    l.apply_rigid_motion(&rot, &tr).unwrap();
    let mut g1 = vec![0.0; n];
    let e1 = l.energy_gradient(&mut g1).unwrap();
    println!("rigid motion: energy {e0:.16e} → {e1:.16e}");
    assert!((e1 - e0).abs() < 1e-12 * e0.abs());
    let gmax = g0.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (j, &o) in l.layout().joint_offset.iter().enumerate() {
        let gp0 = V3::new(g0[o], g0[o + 1], g0[o + 2]);
        let gp1 = V3::new(g1[o], g1[o + 1], g1[o + 2]);
        assert!((rot * gp0 - gp1).norm() < 1e-10 * gmax, "joint {j}");
        // α and length gradients are scalars.
        for k in 6..9 {
            assert!((g0[o + k] - g1[o + k]).abs() < 1e-10 * gmax);
        }
    }
}

/// The rotation reset and source update keep the energy (to round-off) and reset ω.
#[test]
fn begin_iteration_keeps_the_energy() {
    let (_, mut l) = load("dome02", "deployed_initial");
    let x = perturbed(&l, 5, 1e-3);
    l.set_dofs(&x).unwrap();
    let e0 = l.energy();
    l.begin_iteration().unwrap();
    let e1 = l.energy();
    // Folding ω changes the edge vectors by round-off only (1e-16 relative).
    assert!((e1 - e0).abs() < 1e-12 * e0, "{e0} vs {e1}");
    for &o in &l.layout().joint_offset {
        assert_eq!(&l.dofs()[o + 3..o + 6], &[0.0, 0.0, 0.0]);
    }
}

/// The assembly does not depend on the thread count (bitwise).
#[test]
fn assembly_is_thread_count_independent() {
    let (_, mut l) = load("dome02", "deployed_initial");
    let n = l.num_dofs();
    let nnz = l.hessian_pattern().nnz();
    let run = |l: &mut Linkage, threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        pool.install(|| {
            let mut g = vec![0.0; n];
            let mut v = vec![0.0; nnz];
            let e = l.energy_gradient_hessian(&mut g, &mut v).unwrap();
            (e, g, v)
        })
    };
    let a = run(&mut l, 1);
    let b = run(&mut l, 3);
    assert!(a == b);
}

/// Lumped mass metric: a uniform translation velocity v gives vᵀMv = (Σ ρ ē A)|v|²
/// (docs/design/VALIDATION.md §5), in linkage variables.
#[test]
fn mass_metric_translation() {
    let (_, mut l) = load("dome02", "deployed_initial");
    let n = l.num_dofs();
    let mut m = vec![0.0; l.hessian_pattern().nnz()];
    l.mass_values(&mut m).unwrap();
    let vel = V3::new(0.3, -0.4, 1.2);
    let mut v = vec![0.0; n];
    for d in &l.layout().segments {
        for vtx in d.free_vertices() {
            for c in 0..3 {
                v[d.vertex_dof(vtx, c)] = vel[c];
            }
        }
    }
    for &o in &l.layout().joint_offset {
        for c in 0..3 {
            v[o + c] = vel[c];
        }
    }
    let mut mv = vec![0.0; n];
    l.hessian_pattern().sym_matvec(&m, &v, &mut mv);
    let q: f64 = v.iter().zip(&mv).map(|(a, b)| a * b).sum();
    let area = l.section().area;
    let total: f64 = l
        .segments()
        .iter()
        .map(|s| {
            s.rod
                .rest_lengths()
                .iter()
                .zip(s.rod.densities())
                .map(|(e, r)| e * r)
                .sum::<f64>()
        })
        .sum::<f64>()
        * area;
    let want = total * vel.norm_squared();
    println!("mass: vᵀMv = {q:.15e}, expected {want:.15e}");
    assert!((q - want).abs() < 1e-12 * want);
}

/// Time of one full assembly (energy, gradient, Hessian) — printed, not asserted.
#[test]
fn assembly_timing() {
    for model in ["dome02", "flower01"] {
        time_assembly(model);
    }
}

fn time_assembly(model: &str) {
    let (_, mut l) = load(model, "deployed_initial");
    let n = l.num_dofs();
    let mut g = vec![0.0; n];
    let mut v = vec![0.0; l.hessian_pattern().nnz()];
    let reps = 10;
    // Best of `reps` (the machine is shared, so the minimum is the meaningful number), on the
    // default pool and on one thread.
    let mut best = [f64::INFINITY; 2];
    let one = rayon::ThreadPoolBuilder::new()
        .num_threads(1)
        .build()
        .unwrap();
    for _ in 0..reps {
        let t = std::time::Instant::now();
        l.energy_gradient_hessian(&mut g, &mut v).unwrap();
        best[0] = best[0].min(t.elapsed().as_secs_f64() * 1e3);
        let t = std::time::Instant::now();
        one.install(|| l.energy_gradient_hessian(&mut g, &mut v).unwrap());
        best[1] = best[1].min(t.elapsed().as_secs_f64() * 1e3);
    }
    println!(
        "{model}: {n} dofs, nnz {}, energy+gradient+Hessian {:.2} ms ({:.2} ms on one thread)",
        v.len(),
        best[0],
        best[1]
    );
}

/// Terminal-edge angles are unwrapped against the source angle (§4.3, pitfall 12): twisting a
/// joint about its A edge in steps of 1 rad, with a rotation reset and source update between
/// steps, advances the terminal angle of its A segments by s_X·1 rad per step, continuously past
/// 2π (a wrapped atan2 would jump by 2π). Exact up to round-off of the rotations (1e-12).
#[test]
fn terminal_angles_unwrap_through_whole_turns() {
    let (_, mut l) = load("dome02", "deployed_initial");
    let j = 5;
    let seg_end: Vec<(usize, usize, f64)> = l
        .segments()
        .iter()
        .enumerate()
        .flat_map(|(s, seg)| {
            seg.ends.iter().enumerate().filter_map(move |(k, e)| {
                e.filter(|e| e.joint == j && !e.rod_b)
                    .map(|e| (s, k, e.sign))
            })
        })
        .collect();
    assert!(!seg_end.is_empty());
    let theta_of = |l: &Linkage, s: usize, k: usize| {
        let seg = &l.segments()[s];
        let ne = seg.rod.num_edges();
        seg.rod.thetas()[if k == 0 { 0 } else { ne - 1 }]
    };
    let start: Vec<f64> = seg_end
        .iter()
        .map(|&(s, k, _)| theta_of(&l, s, k))
        .collect();
    let o = l.layout().joint_offset[j];
    for step in 1..=8 {
        let axis = l.joints()[j].edge_a().normalize();
        let mut x = l.dofs().to_vec();
        for c in 0..3 {
            x[o + 3 + c] = axis[c];
        }
        l.set_dofs(&x).unwrap();
        l.begin_iteration().unwrap();
        for (i, &(s, k, sign)) in seg_end.iter().enumerate() {
            let d = theta_of(&l, s, k) - start[i];
            assert!(
                (d - sign * step as f64).abs() < 1e-10,
                "step {step}: Δθ = {d}, expected {}",
                sign * step as f64
            );
        }
    }
    println!(
        "after 8 steps: Δθ = {:?}",
        seg_end
            .iter()
            .enumerate()
            .map(|(i, &(s, k, _))| theta_of(&l, s, k) - start[i])
            .collect::<Vec<_>>()
    );
}

/// Per-segment cost of the pieces of a Hessian evaluation (release build, one thread:
/// `cargo test --release --lib segment_hessian_costs -- --ignored --nocapture`).
#[test]
#[ignore = "timing report"]
fn segment_hessian_costs() {
    use std::time::Instant;
    let (_, mut l) = load("flower01", "deployed_initial");
    l.begin_iteration().unwrap();
    l.ensure_terminal_derivatives();
    let reps = 200;
    let ns = l.state.segments.len();
    let time = |f: &mut dyn FnMut()| {
        let t0 = Instant::now();
        for _ in 0..reps {
            f();
        }
        t0.elapsed().as_secs_f64() * 1e6 / (reps * ns) as f64
    };
    let Linkage {
        structure,
        state,
        workspace,
    } = &mut l;
    let (segments, maps, local_offsets) =
        (&state.segments, &structure.maps, &structure.local_offsets);
    let LinkageWorkspace {
        work,
        joint_duals,
        local_vals,
        ..
    } = workspace;
    let t_terminal = time(&mut || {
        for (seg, w) in segments.iter().zip(work.iter_mut()) {
            compute_terminal(seg, w, joint_duals);
        }
    });
    let mut rod_h = Vec::new();
    let mut local = Vec::new();
    let t_zero = time(&mut || {
        for (seg, m) in segments.iter().zip(maps.iter()) {
            let nr = seg.rod.num_dofs();
            let nl = m.num_local();
            rod_h.clear();
            rod_h.resize(nr * nr, 0.0);
            local.clear();
            local.resize(nl * nl, 0.0);
        }
    });
    let t_stencils = time(&mut || {
        for (seg, w) in segments.iter().zip(work.iter_mut()) {
            let nr = seg.rod.num_dofs();
            rod_h.clear();
            rod_h.resize(nr * nr, 0.0);
            w.energy = rod_stencils(&seg.rod, &mut w.rod_grad, Some(&mut rod_h));
        }
    });
    let t_gradient_stencils = time(&mut || {
        for (seg, w) in segments.iter().zip(work.iter_mut()) {
            w.energy = rod_stencils(&seg.rod, &mut w.rod_grad, None);
        }
    });
    let t_pull = time(&mut || {
        for (si, ((seg, w), m)) in segments
            .iter()
            .zip(work.iter_mut())
            .zip(maps.iter())
            .enumerate()
        {
            let nr = seg.rod.num_dofs();
            let nl = m.num_local();
            local.clear();
            local.resize(nl * nl, 0.0);
            pull_back_hessian(&rod_h, &mut local, &w.terminal, Some(&w.rod_grad), m, nr);
            let range = local_offsets[si]..local_offsets[si + 1];
            gather_local(&local, m, &mut local_vals[range]);
        }
    });
    let nnz = l.structure.pattern.nnz();
    let mut g = vec![0.0; l.structure.layout.num_dofs];
    let mut v = vec![0.0; nnz];
    let t0 = Instant::now();
    for _ in 0..reps {
        g.fill(0.0);
        v.fill(0.0);
        l.reduce(&mut g, Some(&mut v));
    }
    let t_reduce = t0.elapsed().as_secs_f64() * 1e6 / (reps * ns) as f64;
    println!(
        "flower01, µs per segment: terminal derivatives {t_terminal:.2}, zeroing {t_zero:.2}, \
         rod stencils with Hessian {t_stencils:.2} (gradient only {t_gradient_stencils:.2}), \
         pull-back + gather {t_pull:.2}, reduce {t_reduce:.2}"
    );
}
