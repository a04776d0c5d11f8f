//! Benchmark of one rod's Newton-iteration kernels on long random rods: energy + gradient +
//! Hessian assembly into the fixed pattern of [`RodHarness`], and the symbolic / numeric
//! sparse Cholesky of the shifted (SPD) Hessian under several orderings and factorisation kinds.
//!
//! Compiled for tests only: the ignored test below prints the numbers recorded in
//! `docs/validation.md` (`cargo test --release --lib rod::bench -- --ignored --nocapture`).

use std::time::{Duration, Instant};

use nalgebra::Vector3;

use super::der::{ElasticRod, RodMaterial, Stiffness};
use super::harness::{HarnessError, RodHarness, SectionMass};
use crate::solve::sparse::{CholeskyOptions, FactorKind, FillOrdering};
use crate::solve::{Problem, SparseCholesky, SparseError, SymmetricPattern};

type V3 = Vector3<f64>;

/// Timing of one (ordering, factorisation kind) variant.
#[derive(Debug, Clone, PartialEq)]
pub struct FactorTiming {
    /// Short description of the variant.
    pub label: &'static str,
    /// Median symbolic analysis time.
    pub symbolic: Duration,
    /// Median numeric factorisation time (wall clock).
    pub numeric: Duration,
    /// Fastest numeric factorisation (wall clock).
    pub numeric_min: Duration,
    /// Median on-CPU time of the numeric factorisation (excludes time spent waiting for a core
    /// on a shared machine), when the kernel exposes it.
    pub numeric_cpu: Option<Duration>,
    /// Median triangular solve time.
    pub solve: Duration,
    /// Stored values of the factor.
    pub factor_nnz: usize,
    /// Whether faer used the supernodal factorisation.
    pub supernodal: bool,
    /// `‖Ax − b‖/‖b‖` of a solve with the factor (sanity check).
    pub relative_residual: f64,
}

/// Result of [`bench_rod`].
#[derive(Debug, Clone, PartialEq)]
pub struct RodBench {
    /// Number of rod vertices.
    pub vertices: usize,
    /// Number of DOFs (`3 nv + ne`).
    pub dofs: usize,
    /// Stored upper-triangle entries of the Hessian pattern.
    pub nnz: usize,
    /// Repetitions each median is taken over.
    pub reps: usize,
    /// One-time cost of the harness construction (pattern + slot tables).
    pub setup: Duration,
    /// Median time of one fused energy + gradient + Hessian assembly.
    pub assembly: Duration,
    /// Median on-CPU time of the assembly, when available.
    pub assembly_cpu: Option<Duration>,
    /// Shift `τ` (times `max diag H / max M`) that made `H + τ·M` positive definite.
    pub shift: f64,
    /// Factorisation variants, the default one ([`SparseCholesky::analyse`]) first.
    pub factor: Vec<FactorTiming>,
}

/// Small deterministic generator (64-bit LCG, top 53 bits) so that benches are reproducible
/// without a random-number crate.
struct Lcg(u64);

impl Lcg {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((self.0 >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
    }
}

/// A "straight-ish" random rod with `nv ≥ 3` vertices: rest polyline along +x with unit edges
/// and small random transverse wiggles (so rest curvatures are non-zero in both directions),
/// anisotropic section; the current state is the rest state perturbed by 10⁻³ in positions and
/// 10⁻² in angles, so every Hessian term is generic.
pub fn random_rod(nv: usize, seed: u64) -> Result<ElasticRod, HarnessError> {
    let nv = nv.max(3);
    let mut rng = Lcg(seed ^ 0x9e37_79b9_7f4a_7c15);
    let pts: Vec<V3> = (0..nv)
        .map(|i| V3::new(i as f64, 0.05 * rng.next(), 0.05 * rng.next()))
        .collect();
    let mat = RodMaterial {
        stretch: 1e4,
        bend: [1.0, 2.5],
        twist: 0.8,
    };
    let mut rod = ElasticRod::new(&pts, Stiffness::Homogeneous(mat))?;
    let x: Vec<V3> = pts
        .iter()
        .map(|p| p + V3::new(rng.next(), rng.next(), rng.next()) * 1e-3)
        .collect();
    let theta: Vec<f64> = (0..nv - 1).map(|_| 1e-2 * rng.next()).collect();
    rod.set_state(&x, &theta)?;
    rod.update_source_frame();
    Ok(rod)
}

/// On-CPU time of the calling thread (`/proc/thread-self/schedstat`, first field, ns), or
/// `None` where the kernel does not expose it. The factorisation runs single-threaded on the
/// caller, so differences of this clock measure its CPU time even when other processes compete
/// for the two cores (wall-clock medians then overstate the cost by the run-queue wait).
pub fn thread_cpu_time() -> Option<Duration> {
    let s = std::fs::read_to_string("/proc/thread-self/schedstat").ok()?;
    let ns: u64 = s.split_whitespace().next()?.parse().ok()?;
    Some(Duration::from_nanos(ns))
}

/// Runs `f`, returning (wall time, CPU time if available).
fn timed<T>(f: impl FnOnce() -> T) -> (T, Duration, Option<Duration>) {
    let c0 = thread_cpu_time();
    let t = Instant::now();
    let r = f();
    let wall = t.elapsed();
    let cpu = match (c0, thread_cpu_time()) {
        (Some(a), Some(b)) => b.checked_sub(a),
        _ => None,
    };
    (r, wall, cpu)
}

fn median_opt(v: Vec<Option<Duration>>) -> Option<Duration> {
    let v: Option<Vec<Duration>> = v.into_iter().collect();
    v.filter(|v| !v.is_empty()).map(median)
}

fn median(mut v: Vec<Duration>) -> Duration {
    v.sort_unstable();
    v[v.len() / 2]
}

/// Elimination order that interleaves each vertex's position with the angle of the edge that
/// starts there: `(x_0, θ_0, x_1, θ_1, …)` — the rod's natural band order.
pub fn interleaved_order(nv: usize) -> Vec<usize> {
    let mut order = Vec::with_capacity(4 * nv);
    for i in 0..nv {
        order.extend([3 * i, 3 * i + 1, 3 * i + 2]);
        if i + 1 < nv {
            order.push(3 * nv + i);
        }
    }
    order
}

/// `P A Pᵀ` for the elimination order `order` (`order[k]` = old index of new variable `k`).
fn permuted(
    pattern: &SymmetricPattern,
    values: &[f64],
    order: &[usize],
) -> Result<(SymmetricPattern, Vec<f64>), SparseError> {
    let n = pattern.n();
    let mut new_of = vec![usize::MAX; n];
    for (k, &i) in order.iter().enumerate() {
        if i < n {
            new_of[i] = k;
        }
    }
    let (cp, ri) = (pattern.col_ptr(), pattern.row_idx());
    let mut entries = Vec::with_capacity(pattern.nnz());
    for c in 0..n {
        for &r in &ri[cp[c]..cp[c + 1]] {
            entries.push((new_of[r], new_of[c]));
        }
    }
    let p = SymmetricPattern::from_entries(n, entries)?;
    let mut v = vec![0.0; p.nnz()];
    for c in 0..n {
        for s in cp[c]..cp[c + 1] {
            let slot = p
                .slot(new_of[ri[s]], new_of[c])
                .ok_or(SparseError::NotFactored)?;
            v[slot] = values[s];
        }
    }
    Ok((p, v))
}

/// Times symbolic analysis, numeric factorisation and solve of `values` in `pattern`.
fn time_factor(
    label: &'static str,
    pattern: &SymmetricPattern,
    values: &[f64],
    options: &CholeskyOptions,
    reps: usize,
) -> Result<FactorTiming, SparseError> {
    let mut sym_t = Vec::with_capacity(reps);
    let mut num_t = Vec::with_capacity(reps);
    let mut num_c = Vec::with_capacity(reps);
    let mut sol_t = Vec::with_capacity(reps);
    let n = pattern.n();
    let b: Vec<f64> = (0..n).map(|i| (0.37 * i as f64).sin()).collect();
    let mut x = b.clone();
    let mut chol = None;
    for _ in 0..reps {
        let t = Instant::now();
        let c = SparseCholesky::analyze_with(pattern, options)?;
        sym_t.push(t.elapsed());
        chol = Some(c);
    }
    let mut chol = chol.ok_or(SparseError::NotFactored)?;
    for _ in 0..reps {
        let (r, wall, cpu) = timed(|| chol.factorise(pattern, values, 0.0));
        r?;
        num_t.push(wall);
        num_c.push(cpu);
        x.copy_from_slice(&b);
        let t = Instant::now();
        chol.solve_in_place(&mut x)?;
        sol_t.push(t.elapsed());
    }
    let mut ax = vec![0.0; n];
    pattern.sym_matvec(values, &x, &mut ax);
    let res = ax
        .iter()
        .zip(&b)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let bn = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    Ok(FactorTiming {
        label,
        symbolic: median(sym_t),
        numeric_min: num_t.iter().copied().min().unwrap_or_default(),
        numeric: median(num_t),
        numeric_cpu: median_opt(num_c),
        solve: median(sol_t),
        factor_nnz: chol.factor_nnz(),
        supernodal: chol.is_supernodal(),
        relative_residual: res / bn,
    })
}

/// Median time of the fused energy + gradient + Hessian assembly of a random rod with `nv`
/// vertices over `reps ≥ 1` repetitions.
pub fn time_assembly(nv: usize, reps: usize) -> Result<Duration, HarnessError> {
    let rod = random_rod(nv, 11)?;
    let mut h = RodHarness::new(rod, SectionMass::disc(0.1))?;
    h.begin_iteration();
    let mut grad = vec![0.0; h.num_vars()];
    let mut hess = vec![0.0; h.hessian_pattern().nnz()];
    let mut asm = Vec::with_capacity(reps.max(1));
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        let e = h.assemble(&mut grad, &mut hess)?;
        asm.push(t.elapsed());
        if !e.is_finite() {
            return Err(HarnessError::NonFinite("benchmark energy"));
        }
    }
    Ok(median(asm))
}

/// Benchmarks a random rod with `nv` vertices, medians over `reps ≥ 3` repetitions (fewer are
/// raised to 3).
pub fn bench_rod(nv: usize, reps: usize) -> Result<RodBench, HarnessError> {
    let reps = reps.max(3);
    let rod = random_rod(nv, 11)?;
    let t = Instant::now();
    let mut h = RodHarness::new(rod, SectionMass::disc(0.1))?;
    let setup = t.elapsed();
    h.begin_iteration();
    let n = h.num_vars();
    let pattern = h.hessian_pattern().clone();
    let mut grad = vec![0.0; n];
    let mut hess = vec![0.0; pattern.nnz()];
    let mut asm = Vec::with_capacity(reps);
    let mut asm_c = Vec::with_capacity(reps);
    for _ in 0..reps {
        let (e, wall, cpu) = timed(|| h.assemble(&mut grad, &mut hess));
        asm.push(wall);
        asm_c.push(cpu);
        if !e?.is_finite() {
            return Err(HarnessError::NonFinite("benchmark energy"));
        }
    }
    // Shifted Hessian H + τ·s·M (s = max diag H / max M), τ from 1e-8 ×4 until SPD: the free
    // rod has six rigid null modes and the perturbation makes it slightly indefinite.
    let mut mass = vec![0.0; pattern.nnz()];
    h.metric_values(&mut mass);
    let s = pattern.max_diag(&hess) / pattern.max_diag(&mass);
    let mut chol = SparseCholesky::analyse(&pattern)?;
    let mut tau = 1e-8;
    let mut values = vec![0.0; pattern.nnz()];
    loop {
        for ((v, hv), m) in values.iter_mut().zip(&hess).zip(&mass) {
            *v = hv + tau * s * m;
        }
        match chol.factorise(&pattern, &values, 0.0) {
            Ok(()) => break,
            Err(SparseError::NotPositiveDefinite { .. }) if tau < 1e10 => tau *= 4.0,
            Err(e) => return Err(e.into()),
        }
    }
    let nvtx = h.rod().num_vertices();
    let variants: [(&'static str, CholeskyOptions); 4] = [
        ("AMD, auto (default)", CholeskyOptions::default()),
        (
            "AMD, supernodal",
            CholeskyOptions {
                ordering: FillOrdering::Amd,
                kind: FactorKind::Supernodal,
                ..Default::default()
            },
        ),
        (
            "interleaved, simplicial",
            CholeskyOptions {
                ordering: FillOrdering::Custom(interleaved_order(nvtx)),
                kind: FactorKind::Simplicial,
                ..Default::default()
            },
        ),
        (
            "interleaved, supernodal",
            CholeskyOptions {
                ordering: FillOrdering::Custom(interleaved_order(nvtx)),
                kind: FactorKind::Supernodal,
                ..Default::default()
            },
        ),
    ];
    let mut factor = Vec::with_capacity(variants.len() + 1);
    // (The natural order of the stand-alone layout, x block then θ block, is not timed: θ_j
    // couples to x_j far away in that order and the factor fills in almost completely.)
    for (label, opts) in &variants {
        factor.push(time_factor(label, &pattern, &values, opts, reps)?);
    }
    // The same matrix with its variables renumbered in the interleaved band order and
    // factorised without reordering: faer then skips the per-factorisation permutation of A
    // (what a DOF layout that interleaves x_i and θ_i would give for free).
    let (pp, pv) = permuted(&pattern, &values, &interleaved_order(nvtx))?;
    factor.push(time_factor(
        "pre-permuted band, natural",
        &pp,
        &pv,
        &CholeskyOptions {
            ordering: FillOrdering::Natural,
            kind: FactorKind::Simplicial,
            ..Default::default()
        },
        reps,
    )?);
    Ok(RodBench {
        vertices: nvtx,
        dofs: n,
        nnz: pattern.nnz(),
        reps,
        setup,
        assembly: median(asm),
        assembly_cpu: median_opt(asm_c),
        shift: tau,
        factor,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The interleaved order is a permutation, the benchmark runs on a small rod, and every
    /// factorisation variant solves to round-off (residual ≤ 1e-10 for a shifted rod Hessian
    /// with condition number ≲ 10⁸: ε·κ ≈ 1e-8 worst case, measured ≈ 1e-13).
    #[test]
    fn small_rod_bench_is_consistent() {
        let order = interleaved_order(7);
        let mut seen = order.clone();
        seen.sort_unstable();
        assert_eq!(seen, (0..3 * 7 + 6).collect::<Vec<_>>());
        let b = bench_rod(200, 3).unwrap();
        assert_eq!(b.dofs, 4 * 200 - 1);
        for f in &b.factor {
            assert!(
                f.relative_residual < 1e-10,
                "{}: {}",
                f.label,
                f.relative_residual
            );
        }
        // The interleaved band order has no fill beyond the band: the factor has at most the
        // pattern's entries (AMD must not do worse than 2× that on a chain).
        let inter = b
            .factor
            .iter()
            .find(|f| f.label.starts_with("interleaved, simp"))
            .unwrap();
        assert!(
            inter.factor_nnz <= b.nnz,
            "{} > {}",
            inter.factor_nnz,
            b.nnz
        );
        assert!(b.factor[0].factor_nnz <= 2 * b.nnz);
    }

    /// Assembly time must be linear in the number of vertices: the per-vertex cost of a
    /// 20 000-vertex rod is within 3× that of a 2 000-vertex rod (generous: timing noise on a
    /// shared machine; a quadratic algorithm would be 10× off).
    #[test]
    fn assembly_is_linear() {
        let small = time_assembly(2_000, 5).unwrap().as_secs_f64() / 2e3;
        let large = time_assembly(20_000, 5).unwrap().as_secs_f64() / 2e4;
        let ratio = large / small;
        println!(
            "assembly per vertex: {:.1} ns (2k), {:.1} ns (20k), ratio {ratio:.2}",
            small * 1e9,
            large * 1e9
        );
        assert!(ratio < 3.0 && ratio > 1.0 / 3.0, "{ratio}");
    }

    /// Prints the benchmark for 10⁴ and 10⁵ vertices (run with `--release --ignored
    /// --nocapture`); numbers are recorded in docs/validation.md.
    #[test]
    #[ignore]
    fn bench_rod_kernels() {
        if let Ok(l) = std::fs::read_to_string("/proc/loadavg") {
            println!("load average: {}", l.trim());
        }
        for nv in [10_000usize, 100_000] {
            let b = bench_rod(nv, 7).unwrap();
            let ms = |d: Option<Duration>| d.map_or(f64::NAN, |d| d.as_secs_f64() * 1e3);
            println!(
                "rod nv={} dofs={} nnz={} (median of {}): setup {:.2} ms, assembly E+g+H {:.2} ms \
                 (cpu {:.2} ms, {:.0} ns/vertex), shift τ={:.1e}",
                b.vertices,
                b.dofs,
                b.nnz,
                b.reps,
                b.setup.as_secs_f64() * 1e3,
                b.assembly.as_secs_f64() * 1e3,
                ms(b.assembly_cpu),
                b.assembly.as_secs_f64() * 1e9 / b.vertices as f64,
                b.shift
            );
            for f in &b.factor {
                println!(
                    "    {:<26} symbolic {:8.2} ms, numeric {:8.2} ms (min {:.2}, cpu {:.2}), \
                     solve {:6.2} ms, L_nnz {}, supernodal {}, residual {:.1e}",
                    f.label,
                    f.symbolic.as_secs_f64() * 1e3,
                    f.numeric.as_secs_f64() * 1e3,
                    f.numeric_min.as_secs_f64() * 1e3,
                    ms(f.numeric_cpu),
                    f.solve.as_secs_f64() * 1e3,
                    f.factor_nnz,
                    f.supernodal,
                    f.relative_residual
                );
                assert!(f.relative_residual < 1e-10);
            }
        }
    }
}
