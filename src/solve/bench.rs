//! Timing of the sparse Cholesky on the sparsity of a discrete elastic rod.
//!
//! Compiled for tests only: the ignored test below prints the numbers
//! (`cargo test --release --lib solve::bench -- --ignored --nocapture`).

// Index loops mirror the CSC formulas (col_ptr ranges) more clearly than iterator chains.
#![allow(clippy::needless_range_loop)]

use std::time::{Duration, Instant};

use super::sparse::{SparseCholesky, SparseError, SymmetricPattern};

/// Timings of one symbolic analysis, numeric factorisation and solve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CholeskyBench {
    /// Number of rod vertices.
    pub vertices: usize,
    /// Matrix dimension (3 per vertex + 1 per edge).
    pub dofs: usize,
    /// Stored entries of the upper triangle.
    pub nnz: usize,
    /// Stored values of the factor.
    pub factor_nnz: usize,
    /// Symbolic analysis (AMD ordering + elimination tree).
    pub symbolic: Duration,
    /// Best numeric factorisation over the repetitions.
    pub numeric: Duration,
    /// Best solve over the repetitions.
    pub solve: Duration,
    /// Relative residual `‖Ax − b‖/‖b‖` of the last solve (sanity check).
    pub relative_residual: f64,
}

/// Sparsity of a DER rod Hessian with `nv` vertices: positions `x_i` (3 DOFs, index `3i..3i+3`)
/// coupled with `x_{i±1}, x_{i±2}`; twist angles `θ_j` (index `3nv + j`, one per edge) coupled
/// with the vertices `j−1 ..= j+2` and with `θ_{j±1}`.
pub fn der_rod_pattern(nv: usize) -> Result<SymmetricPattern, SparseError> {
    let ne = nv.saturating_sub(1);
    let n = 3 * nv + ne;
    let mut entries = Vec::new();
    for i in 0..nv {
        for j in i..(i + 3).min(nv) {
            for a in 0..3 {
                for b in 0..3 {
                    entries.push((3 * i + a, 3 * j + b));
                }
            }
        }
    }
    for e in 0..ne {
        let t = 3 * nv + e;
        let lo = e.saturating_sub(1);
        let hi = (e + 2).min(nv - 1);
        for v in lo..=hi {
            for a in 0..3 {
                entries.push((t, 3 * v + a));
            }
        }
        if e + 1 < ne {
            entries.push((t, t + 1));
        }
    }
    SymmetricPattern::from_entries(n, entries)
}

/// Fills `values` with a deterministic, strictly diagonally dominant (hence SPD) matrix.
pub fn fill_spd_values(pattern: &SymmetricPattern, values: &mut [f64], seed: u64) {
    let mut state = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let mut rnd = move || {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((state >> 11) as f64) / ((1u64 << 53) as f64) * 2.0 - 1.0
    };
    let n = pattern.n();
    let mut row_sum = vec![0.0; n];
    let (cp, ri) = (pattern.col_ptr(), pattern.row_idx());
    for c in 0..n {
        for s in cp[c]..cp[c + 1] {
            let r = ri[s];
            if r != c {
                let v = rnd();
                values[s] = v;
                row_sum[r] += v.abs();
                row_sum[c] += v.abs();
            }
        }
    }
    for (k, rs) in row_sum.iter().enumerate() {
        values[pattern.diag_slot(k)] = rs + 1.0 + 0.5 * rnd().abs();
    }
}

/// Benchmarks analysis, factorisation and solve on a rod with `nv ≥ 2` vertices, taking the
/// best of `reps ≥ 1` numeric factorisations and solves.
pub fn bench_der_rod_cholesky(nv: usize, reps: usize) -> Result<CholeskyBench, SparseError> {
    let nv = nv.max(2);
    let pattern = der_rod_pattern(nv)?;
    let mut values = vec![0.0; pattern.nnz()];
    fill_spd_values(&pattern, &mut values, 7);
    let t0 = Instant::now();
    let mut chol = SparseCholesky::analyse(&pattern)?;
    let symbolic = t0.elapsed();
    let n = pattern.n();
    let b: Vec<f64> = (0..n).map(|i| (0.37 * i as f64).sin()).collect();
    let mut x = b.clone();
    let mut numeric = Duration::MAX;
    let mut solve = Duration::MAX;
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        chol.factorise(&pattern, &values, 0.0)?;
        numeric = numeric.min(t.elapsed());
        x.copy_from_slice(&b);
        let t = Instant::now();
        chol.solve_in_place(&mut x)?;
        solve = solve.min(t.elapsed());
    }
    let mut ax = vec![0.0; n];
    pattern.sym_matvec(&values, &x, &mut ax);
    let res: f64 = ax
        .iter()
        .zip(&b)
        .map(|(a, b)| (a - b).powi(2))
        .sum::<f64>()
        .sqrt();
    let bn: f64 = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    Ok(CholeskyBench {
        vertices: nv,
        dofs: n,
        nnz: pattern.nnz(),
        factor_nnz: chol.factor_nnz(),
        symbolic,
        numeric,
        solve,
        relative_residual: res / bn,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pattern has the stencil's entry count: checked against a direct count.
    #[test]
    fn der_pattern_counts() {
        let nv = 6;
        let p = der_rod_pattern(nv).unwrap();
        // Upper-triangle entries: x-x blocks: nv diagonal 3x3 blocks (6 each, upper part),
        // (nv-1) + (nv-2) off-diagonal 3x3 blocks (9 each); θ-x: each edge couples to
        // min(e+2,nv-1) - max(e-1,0) + 1 vertices × 3; θ-θ: ne diagonals + ne-1 neighbours.
        let ne = nv - 1;
        let mut tx = 0;
        for e in 0..ne {
            tx += 3 * ((e + 2).min(nv - 1) - e.saturating_sub(1) + 1);
        }
        let expected = nv * 6 + (2 * nv - 3) * 9 + tx + ne + (ne - 1);
        assert_eq!(p.nnz(), expected);
        // Small benchmark run doubles as a correctness check: residual at round-off level
        // (diagonally dominant, condition number O(10)).
        let b = bench_der_rod_cholesky(50, 1).unwrap();
        assert!(b.relative_residual < 1e-12, "{}", b.relative_residual);
    }

    /// Prints timings for rods of 10⁴ and 10⁵ vertices (run with --release --ignored).
    #[test]
    #[ignore]
    fn bench_der_rod_factorisation() {
        for nv in [10_000usize, 100_000] {
            let b = bench_der_rod_cholesky(nv, 5).unwrap();
            println!(
                "DER rod nv={} dofs={} nnz={} L_nnz={}: symbolic {:.2} ms, numeric {:.2} ms, \
                 solve {:.2} ms, residual {:.1e}",
                b.vertices,
                b.dofs,
                b.nnz,
                b.factor_nnz,
                b.symbolic.as_secs_f64() * 1e3,
                b.numeric.as_secs_f64() * 1e3,
                b.solve.as_secs_f64() * 1e3,
                b.relative_residual
            );
            assert!(b.relative_residual < 1e-10);
        }
    }
}
