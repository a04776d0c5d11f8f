//! Symmetric sparse patterns and the sparse Cholesky wrapper.
//!
//! Every minor faer release has broken its sparse API, so faer is pinned (=0.24.4) and the
//! solvers use it only through the small types below. The one other faer user is the
//! cross-section torsion FEM (`rod::section::torsion`), a one-off solve per material that
//! calls faer's sparse Cholesky directly.
//!
//! Storage convention: the upper triangle (row ≤ col) in compressed sparse columns, rows sorted
//! inside every column, and the diagonal always present (it is then the last entry of its
//! column). The diagonal is forced because the Newton solver adds `τ·s·M` shifts and writes unit
//! diagonals for bound-active variables into the same pattern; a missing diagonal would change
//! the pattern, and with it the symbolic analysis, from one iteration to the next.

// `!(a > b)` is used on purpose throughout: it is also true when a value is NaN, which must
// count as failure (a NaN pivot, energy or tolerance). Index loops mirror the CSC formulas
// (col_ptr ranges) more clearly than iterator chains.
#![allow(clippy::neg_cmp_op_on_partial_ord, clippy::needless_range_loop)]

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt::factor::LltError;
use faer::linalg::cholesky::llt::factor::LltRegularization;
use faer::perm::PermRef;
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymbolicCholeskyRaw, SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMat, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};

/// Errors of the sparse layer.
#[derive(Debug, thiserror::Error, Clone, PartialEq)]
pub enum SparseError {
    /// An entry `(row, col)` lies outside an `n × n` matrix.
    #[error("sparse entry ({row}, {col}) outside a {n}x{n} matrix")]
    IndexOutOfRange {
        /// Row index.
        row: usize,
        /// Column index.
        col: usize,
        /// Matrix dimension.
        n: usize,
    },
    /// A value or vector slice has the wrong length.
    #[error("{what}: expected length {expected}, got {got}")]
    DimensionMismatch {
        /// What was being checked.
        what: &'static str,
        /// Expected length.
        expected: usize,
        /// Actual length.
        got: usize,
    },
    /// The numeric factorisation met a pivot that is not (sufficiently) positive.
    #[error("matrix is not positive definite (failing pivot {pivot:?} in permuted order)")]
    NotPositiveDefinite {
        /// Index of the failing pivot in the permuted order, when faer reports it.
        pivot: Option<usize>,
    },
    /// `solve_in_place` was called without a successful factorisation of the current values.
    #[error("no valid numeric factorisation available")]
    NotFactored,
    /// Symbolic analysis failed (index overflow or out of memory inside faer).
    #[error("symbolic analysis failed: {0}")]
    Analysis(String),
}

/// Symmetric sparsity pattern: upper triangle in CSC with sorted rows and a full diagonal.
///
/// Built once per problem; values live in plain `&[f64]` slices indexed by the slots of this
/// pattern, so assembly writes through precomputed slots (see [`SymmetricPattern::slot`]).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SymmetricPattern {
    n: usize,
    col_ptr: Vec<usize>,
    row_idx: Vec<usize>,
}

impl SymmetricPattern {
    /// Builds the pattern of an `n × n` symmetric matrix from `(row, col)` pairs.
    ///
    /// Either triangle (or both) may be given: `(i, j)` and `(j, i)` denote the same entry.
    /// Duplicates are merged and every diagonal entry is added.
    pub fn from_entries<It>(n: usize, entries: It) -> Result<Self, SparseError>
    where
        It: IntoIterator<Item = (usize, usize)>,
    {
        let mut pairs: Vec<(usize, usize)> = Vec::new();
        for (i, j) in entries {
            if i >= n || j >= n {
                return Err(SparseError::IndexOutOfRange { row: i, col: j, n });
            }
            // Stored as (col, row) with row ≤ col so that sorting groups columns.
            pairs.push((i.max(j), i.min(j)));
        }
        pairs.extend((0..n).map(|k| (k, k)));
        pairs.sort_unstable();
        pairs.dedup();
        let mut col_ptr = vec![0usize; n + 1];
        for &(c, _) in &pairs {
            col_ptr[c + 1] += 1;
        }
        for c in 0..n {
            col_ptr[c + 1] += col_ptr[c];
        }
        let row_idx = pairs.iter().map(|&(_, r)| r).collect();
        Ok(Self {
            n,
            col_ptr,
            row_idx,
        })
    }

    /// Matrix dimension.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Number of stored entries (upper triangle including the diagonal).
    pub fn nnz(&self) -> usize {
        self.row_idx.len()
    }

    /// Column pointers (length `n + 1`).
    pub fn col_ptr(&self) -> &[usize] {
        &self.col_ptr
    }

    /// Row indices of the stored entries (sorted inside each column, all ≤ the column).
    pub fn row_idx(&self) -> &[usize] {
        &self.row_idx
    }

    /// Slot of entry `(i, j)` (either order) in the value array, or `None` if not stored.
    ///
    /// Binary search inside one column: meant for precomputing scatter slots, not for the
    /// inner loop of an assembly.
    pub fn slot(&self, i: usize, j: usize) -> Option<usize> {
        let (r, c) = (i.min(j), i.max(j));
        if c >= self.n {
            return None;
        }
        let start = self.col_ptr[c];
        let col = &self.row_idx[start..self.col_ptr[c + 1]];
        col.binary_search(&r).ok().map(|k| start + k)
    }

    /// Slot of the diagonal entry `(k, k)`: the last entry of column `k`.
    #[inline]
    pub fn diag_slot(&self, k: usize) -> usize {
        self.col_ptr[k + 1] - 1
    }

    /// Sum of the diagonal values.
    pub fn trace(&self, values: &[f64]) -> f64 {
        (0..self.n).map(|k| values[self.diag_slot(k)]).sum()
    }

    /// Largest diagonal value.
    pub fn max_diag(&self, values: &[f64]) -> f64 {
        (0..self.n)
            .map(|k| values[self.diag_slot(k)])
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// Symmetric product `y = A x` (each stored off-diagonal entry acts twice).
    pub fn sym_matvec(&self, values: &[f64], x: &[f64], y: &mut [f64]) {
        debug_assert_eq!(values.len(), self.nnz());
        y[..self.n].fill(0.0);
        for j in 0..self.n {
            let xj = x[j];
            let mut acc = 0.0;
            for s in self.col_ptr[j]..self.col_ptr[j + 1] {
                let i = self.row_idx[s];
                let v = values[s];
                if i == j {
                    acc += v * xj;
                } else {
                    y[i] += v * xj;
                    acc += v * x[i];
                }
            }
            y[j] += acc;
        }
    }

    /// Writes column `j` of the full symmetric matrix into `out` (length `n`).
    ///
    /// Costs one pass over the pattern; used e.g. for the Hessian column of a pinned variable
    /// in a continuation predictor.
    pub fn column(&self, values: &[f64], j: usize, out: &mut [f64]) {
        out[..self.n].fill(0.0);
        // Upper part of column j is stored directly; the lower part is row j of the upper
        // triangle, spread over the later columns.
        for s in self.col_ptr[j]..self.col_ptr[j + 1] {
            out[self.row_idx[s]] = values[s];
        }
        for c in (j + 1)..self.n {
            if let Some(s) = self.slot(j, c) {
                out[c] = values[s];
            }
        }
    }

    /// Extracts the sub-pattern of the variables with `keep[i] == true`, with its index maps.
    pub fn sub_pattern(&self, keep: &[bool]) -> Result<SubPattern, SparseError> {
        if keep.len() != self.n {
            return Err(SparseError::DimensionMismatch {
                what: "sub_pattern mask",
                expected: self.n,
                got: keep.len(),
            });
        }
        let mut to_sub = vec![usize::MAX; self.n];
        let mut to_full = Vec::new();
        for (i, &k) in keep.iter().enumerate() {
            if k {
                to_sub[i] = to_full.len();
                to_full.push(i);
            }
        }
        let m = to_full.len();
        let mut col_ptr = Vec::with_capacity(m + 1);
        let mut row_idx = Vec::new();
        let mut src_slots = Vec::new();
        col_ptr.push(0);
        // Keeping variables in their original order preserves "rows sorted, diagonal last".
        for &c in &to_full {
            for s in self.col_ptr[c]..self.col_ptr[c + 1] {
                let r = to_sub[self.row_idx[s]];
                if r != usize::MAX {
                    row_idx.push(r);
                    src_slots.push(s);
                }
            }
            col_ptr.push(row_idx.len());
        }
        Ok(SubPattern {
            pattern: SymmetricPattern {
                n: m,
                col_ptr,
                row_idx,
            },
            src_slots,
            to_full,
            to_sub,
        })
    }
}

/// A principal sub-pattern (rows and columns of removed variables deleted) with index maps.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SubPattern {
    pattern: SymmetricPattern,
    src_slots: Vec<usize>,
    to_full: Vec<usize>,
    to_sub: Vec<usize>,
}

impl SubPattern {
    /// The reduced pattern.
    pub fn pattern(&self) -> &SymmetricPattern {
        &self.pattern
    }

    /// For each reduced variable, its index in the full problem.
    pub fn to_full(&self) -> &[usize] {
        &self.to_full
    }

    /// Reduced index of full variable `i`, or `None` if it was removed.
    pub fn to_sub(&self, i: usize) -> Option<usize> {
        match self.to_sub.get(i) {
            Some(&k) if k != usize::MAX => Some(k),
            _ => None,
        }
    }

    /// Copies the values of the kept entries from the full value array.
    ///
    /// Parallel in chunks for large patterns (a plain gather: the result does not depend on
    /// the number of threads).
    pub fn gather_values(&self, full: &[f64], sub: &mut [f64]) {
        use rayon::prelude::*;
        const CHUNK: usize = 1 << 14;
        sub.par_chunks_mut(CHUNK)
            .zip(self.src_slots.par_chunks(CHUNK))
            .for_each(|(dst, src)| {
                for (d, &s) in dst.iter_mut().zip(src) {
                    *d = full[s];
                }
            });
    }

    /// Restricts a full vector to the kept variables.
    pub fn gather_vec(&self, full: &[f64], sub: &mut [f64]) {
        for (dst, &i) in sub.iter_mut().zip(&self.to_full) {
            *dst = full[i];
        }
    }

    /// Writes a reduced vector into the kept positions of a full vector (others untouched).
    pub fn scatter_vec(&self, sub: &[f64], full: &mut [f64]) {
        for (&v, &i) in sub.iter().zip(&self.to_full) {
            full[i] = v;
        }
    }
}

/// Fill-reducing ordering of the symbolic analysis.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub enum FillOrdering {
    /// Approximate minimum degree (faer's AMD).
    #[default]
    Amd,
    /// The pattern's own variable order (good when it is already banded).
    Natural,
    /// An explicit elimination order: `order[k]` is the variable eliminated `k`-th. Must be a
    /// permutation of `0..n` (checked).
    Custom(Vec<usize>),
}

/// Simplicial (column by column) or supernodal (blocked) numeric factorisation.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum FactorKind {
    /// faer's heuristic: supernodal when flops per factor entry exceed a threshold.
    #[default]
    Auto,
    /// Always simplicial.
    Simplicial,
    /// Always supernodal.
    Supernodal,
}

/// How eagerly the supernodal analysis merges adjacent supernodes (trading explicit zeros in the
/// factor for larger dense blocks).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum SupernodeRelaxation {
    /// faer's thresholds: merge up to 4 columns always, 16 at < 80 % zeros, 48 at < 10 %, any
    /// size at < 5 %.
    #[default]
    Default,
    /// Only fundamental supernodes (no explicit zeros).
    Off,
    /// Twice faer's sizes and zero fractions: fewer, larger blocks.
    Wide,
}

impl SupernodeRelaxation {
    fn thresholds(self) -> Option<&'static [(usize, f64)]> {
        match self {
            SupernodeRelaxation::Default => {
                Some(&[(4, 1.0), (16, 0.8), (48, 0.1), (usize::MAX, 0.05)])
            }
            SupernodeRelaxation::Off => None,
            SupernodeRelaxation::Wide => Some(&[(8, 1.0), (32, 0.8), (96, 0.2), (usize::MAX, 0.1)]),
        }
    }
}

/// Options of [`SparseCholesky::analyze_with`].
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct CholeskyOptions {
    /// Fill-reducing ordering.
    pub ordering: FillOrdering,
    /// Factorisation kind.
    pub kind: FactorKind,
    /// Supernode merging of the supernodal kind.
    pub relaxation: SupernodeRelaxation,
}

/// A pattern renumbered in elimination order and stored in the triangle faer's numeric kernel
/// reads, with the maps between the two numberings.
///
/// faer's simplicial kernel reads the upper triangle and its supernodal kernel the lower one;
/// given the other triangle it transposes the matrix inside every numeric factorisation (3 % of a
/// flower01 deployment). Storing the kernel's triangle here makes that a plain scatter.
#[derive(Debug)]
struct Permuted {
    /// Which triangle `structure` holds.
    side: Side,
    /// The renumbered structure, checked by faer once (a per-factorisation check costs 1 %).
    structure: SymbolicSparseColMat<usize>,
    /// New index of every original variable.
    new_of: Vec<usize>,
    /// Slot in the renumbered storage of every original slot.
    slot_map: Vec<usize>,
    /// Values in the renumbered storage (scratch of `factorise`).
    values: Vec<f64>,
    /// Permuted right-hand side (scratch of `solve_in_place`).
    rhs: Vec<f64>,
}

impl Permuted {
    fn new(
        pattern: &SymmetricPattern,
        new_of: Vec<usize>,
        side: Side,
    ) -> Result<Self, SparseError> {
        let n = pattern.n();
        let (cp, ri) = (pattern.col_ptr(), pattern.row_idx());
        // Every stored entry as (column, row, original slot) in the target triangle.
        let mut entries = Vec::with_capacity(pattern.nnz());
        for c in 0..n {
            for s in cp[c]..cp[c + 1] {
                let (i, j) = (new_of[ri[s]], new_of[c]);
                let (col, row) = match side {
                    Side::Upper => (i.max(j), i.min(j)),
                    Side::Lower => (i.min(j), i.max(j)),
                };
                entries.push((col, row, s));
            }
        }
        entries.sort_unstable();
        if entries
            .windows(2)
            .any(|w| w[0].0 == w[1].0 && w[0].1 == w[1].1)
        {
            return Err(SparseError::Analysis(
                "renumbering is not a permutation".into(),
            ));
        }
        let mut col_ptr = vec![0usize; n + 1];
        let mut row_idx = Vec::with_capacity(entries.len());
        let mut slot_map = vec![0usize; entries.len()];
        for (k, &(col, row, s)) in entries.iter().enumerate() {
            col_ptr[col + 1] += 1;
            row_idx.push(row);
            slot_map[s] = k;
        }
        for c in 0..n {
            col_ptr[c + 1] += col_ptr[c];
        }
        Ok(Self {
            side,
            values: vec![0.0; row_idx.len()],
            rhs: vec![0.0; n],
            structure: SymbolicSparseColMat::new_checked(n, n, col_ptr, None, row_idx),
            new_of,
            slot_map,
        })
    }

    /// The renumbered pattern as an upper triangle (for the symbolic analysis).
    fn upper_pattern(&self) -> Result<SymmetricPattern, SparseError> {
        let n = self.rhs.len();
        let st = self.structure.as_ref();
        let mut entries = Vec::with_capacity(st.row_idx().len());
        for c in 0..n {
            for &r in st.row_idx_of_col_raw(c) {
                entries.push((r, c));
            }
        }
        SymmetricPattern::from_entries(n, entries)
    }
}

/// Inverse of the permutation `order` of `0..n`, or an error if it is not one (faer would
/// panic on an invalid permutation).
fn inverse_permutation(order: &[usize], n: usize) -> Result<Vec<usize>, SparseError> {
    if order.len() != n {
        return Err(SparseError::DimensionMismatch {
            what: "custom ordering",
            expected: n,
            got: order.len(),
        });
    }
    let mut inv = vec![usize::MAX; n];
    for (k, &i) in order.iter().enumerate() {
        if i >= n || inv[i] != usize::MAX {
            return Err(SparseError::Analysis(format!(
                "custom ordering is not a permutation (entry {k} = {i})"
            )));
        }
        inv[i] = k;
    }
    Ok(inv)
}

/// Sparse Cholesky `LLᵀ` with a fill-reducing (AMD) symbolic analysis done once per pattern.
///
/// Numeric refactorisations reuse the factor storage and one scratch buffer, so after
/// [`SparseCholesky::analyse`] neither `factorise` nor `solve_in_place` allocates on our side.
/// Single-threaded on purpose (docs/design/ARCHITECTURE.md: two threads gave no gain on 2 cores;
/// parallelism belongs to assembly and to independent jobs).
pub struct SparseCholesky {
    symbolic: SymbolicCholesky<usize>,
    /// The analysed matrix renumbered in elimination order (`None` for the natural order).
    /// faer would otherwise permute `A` (values *and* structure) inside every numeric
    /// factorisation; doing the renumbering once and scattering values through a slot map cut
    /// the numeric factorisation of a 10⁵-vertex rod from 144 ms to 105 ms median (rod::bench,
    /// docs/validation.md), at the price of a second symbolic analysis.
    permuted: Option<Permuted>,
    l_values: Vec<f64>,
    scratch: MemBuffer,
    /// Position of every diagonal entry `L_kk` (permuted order) inside `l_values`.
    l_diag_pos: Vec<usize>,
    n: usize,
    nnz: usize,
    factored: bool,
}

impl SparseCholesky {
    /// Symbolic analysis (AMD ordering, elimination tree, supernodes) of `pattern`.
    pub fn analyse(pattern: &SymmetricPattern) -> Result<Self, SparseError> {
        Self::analyze_with(pattern, &CholeskyOptions::default())
    }

    /// Symbolic analysis with an explicit fill-reducing ordering and factorisation kind (see
    /// [`CholeskyOptions`]; the defaults are those of [`SparseCholesky::analyse`]).
    pub fn analyze_with(
        pattern: &SymmetricPattern,
        options: &CholeskyOptions,
    ) -> Result<Self, SparseError> {
        let n = pattern.n();
        let sym =
            SymbolicSparseColMatRef::new_checked(n, n, pattern.col_ptr(), None, pattern.row_idx());
        let params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: match options.kind {
                FactorKind::Auto => SupernodalThreshold::AUTO,
                FactorKind::Simplicial => SupernodalThreshold::FORCE_SIMPLICIAL,
                FactorKind::Supernodal => SupernodalThreshold::FORCE_SUPERNODAL,
            },
            supernodal_params: faer::sparse::linalg::SymbolicSupernodalParams {
                relax: options.relaxation.thresholds(),
            },
            ..Default::default()
        };
        let symbolic = match &options.ordering {
            FillOrdering::Amd => {
                factorize_symbolic_cholesky(sym, Side::Upper, SymmetricOrdering::Amd, params)
            }
            FillOrdering::Natural => {
                factorize_symbolic_cholesky(sym, Side::Upper, SymmetricOrdering::Identity, params)
            }
            FillOrdering::Custom(order) => {
                let inverse = inverse_permutation(order, n)?;
                let perm = PermRef::new_checked(order, &inverse, n);
                factorize_symbolic_cholesky(
                    sym,
                    Side::Upper,
                    SymmetricOrdering::Custom(perm),
                    params,
                )
            }
        }
        .map_err(|e| SparseError::Analysis(format!("{e:?}")))?;
        // Renumber once in the elimination order found above (in the triangle the numeric kernel
        // reads) and analyse the renumbered pattern in its natural order: same elimination, hence
        // same fill and supernodes.
        let kernel_side = match symbolic.raw() {
            SymbolicCholeskyRaw::Simplicial(_) => Side::Upper,
            SymbolicCholeskyRaw::Supernodal(_) => Side::Lower,
        };
        let new_of = match symbolic.perm() {
            Some(perm) => Some(perm.arrays().1.to_vec()),
            None if kernel_side == Side::Lower => Some((0..n).collect()),
            None => None,
        };
        let (symbolic, permuted) = match new_of {
            None => (symbolic, None),
            Some(new_of) => {
                let permuted = Permuted::new(pattern, new_of, kernel_side)?;
                let upper = permuted.upper_pattern()?;
                let psym = SymbolicSparseColMatRef::new_checked(
                    n,
                    n,
                    upper.col_ptr(),
                    None,
                    upper.row_idx(),
                );
                let sym2 = factorize_symbolic_cholesky(
                    psym,
                    Side::Upper,
                    SymmetricOrdering::Identity,
                    params,
                )
                .map_err(|e| SparseError::Analysis(format!("{e:?}")))?;
                (sym2, Some(permuted))
            }
        };
        let req = StackReq::or(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
            symbolic.solve_in_place_scratch::<f64>(1, Par::Seq),
        );
        let scratch =
            MemBuffer::try_new(req).map_err(|e| SparseError::Analysis(format!("{e:?}")))?;
        let l_values = vec![0.0; symbolic.len_val()];
        let l_diag_pos = diagonal_positions(&symbolic);
        Ok(Self {
            symbolic,
            permuted,
            l_values,
            l_diag_pos,
            scratch,
            n,
            nnz: pattern.nnz(),
            factored: false,
        })
    }

    /// Dimension of the analysed matrix.
    pub fn n(&self) -> usize {
        self.n
    }

    /// Number of stored values of the factor `L` (fill-in indicator).
    pub fn factor_nnz(&self) -> usize {
        self.symbolic.len_val()
    }

    /// Whether faer chose the supernodal (blocked) factorisation for this pattern.
    pub fn is_supernodal(&self) -> bool {
        matches!(self.symbolic.raw(), SymbolicCholeskyRaw::Supernodal(_))
    }

    /// Whether the last `factorise` succeeded (and `solve_in_place` may be used).
    pub fn is_factored(&self) -> bool {
        self.factored
    }

    /// Numeric factorisation of the matrix with `values` in `pattern` (the analysed pattern).
    ///
    /// `min_pivot_rel` ≥ 0: a pivot `d_k ≤ min_pivot_rel · max_k A_kk` counts as a failure.
    /// faer itself only rejects `d_k ≤ 0`; for an exactly singular matrix (unpinned rigid
    /// motions) round-off makes the last pivot a tiny number of either sign, so without a
    /// relative threshold singular problems would "factor" at random. Pass 0 for the plain
    /// positivity test. On failure the factor is invalidated and
    /// [`SparseError::NotPositiveDefinite`] is returned.
    pub fn factorise(
        &mut self,
        pattern: &SymmetricPattern,
        values: &[f64],
        min_pivot_rel: f64,
    ) -> Result<(), SparseError> {
        self.factored = false;
        if pattern.n() != self.n || pattern.nnz() != self.nnz {
            return Err(SparseError::DimensionMismatch {
                what: "pattern of factorise",
                expected: self.nnz,
                got: pattern.nnz(),
            });
        }
        if values.len() != self.nnz {
            return Err(SparseError::DimensionMismatch {
                what: "values of factorise",
                expected: self.nnz,
                got: values.len(),
            });
        }
        if self.n == 0 {
            self.factored = true;
            return Ok(());
        }
        let max_diag = pattern.max_diag(values);
        if !(max_diag > 0.0) || !max_diag.is_finite() {
            // No positive diagonal (or NaN/inf): certainly not positive definite.
            return Err(SparseError::NotPositiveDefinite { pivot: None });
        }
        let (a, side) = match self.permuted.as_mut() {
            None => {
                let sym = SymbolicSparseColMatRef::new_checked(
                    self.n,
                    self.n,
                    pattern.col_ptr(),
                    None,
                    pattern.row_idx(),
                );
                (SparseColMatRef::new(sym, values), Side::Upper)
            }
            Some(p) => {
                for (&s, &v) in p.slot_map.iter().zip(values) {
                    p.values[s] = v;
                }
                (
                    SparseColMatRef::new(p.structure.as_ref(), &p.values),
                    p.side,
                )
            }
        };
        let stack = MemStack::new(&mut self.scratch);
        let result = self.symbolic.factorize_numeric_llt(
            &mut self.l_values,
            a,
            side,
            LltRegularization::default(),
            Par::Seq,
            stack,
            Default::default(),
        );
        match result {
            Ok(_) => {}
            Err(LltError::NonPositivePivot { index }) => {
                return Err(SparseError::NotPositiveDefinite { pivot: Some(index) });
            }
        }
        // Relative pivot test on the finished factor: pivot d_k = L_kk². (faer's own
        // "dynamic regularisation" would replace small pivots but does not report the count
        // through this API, so we inspect the diagonal of L instead; it costs O(n).)
        let eps = min_pivot_rel.max(0.0) * max_diag;
        if eps > 0.0 {
            for (k, &pos) in self.l_diag_pos.iter().enumerate() {
                let l = self.l_values[pos];
                if !(l * l > eps) {
                    return Err(SparseError::NotPositiveDefinite { pivot: Some(k) });
                }
            }
        }
        self.factored = true;
        Ok(())
    }

    /// Solves `A x = rhs` in place with the current factorisation.
    pub fn solve_in_place(&mut self, rhs: &mut [f64]) -> Result<(), SparseError> {
        if !self.factored {
            return Err(SparseError::NotFactored);
        }
        if rhs.len() != self.n {
            return Err(SparseError::DimensionMismatch {
                what: "rhs of solve_in_place",
                expected: self.n,
                got: rhs.len(),
            });
        }
        if self.n == 0 {
            return Ok(());
        }
        let llt = LltRef::new(&self.symbolic, &self.l_values);
        let stack = MemStack::new(&mut self.scratch);
        let n = self.n;
        match self.permuted.as_mut() {
            None => llt.solve_in_place_with_conj(
                Conj::No,
                MatMut::from_column_major_slice_mut(rhs, n, 1),
                Par::Seq,
                stack,
            ),
            Some(p) => {
                for (&k, &v) in p.new_of.iter().zip(rhs.iter()) {
                    p.rhs[k] = v;
                }
                llt.solve_in_place_with_conj(
                    Conj::No,
                    MatMut::from_column_major_slice_mut(&mut p.rhs, n, 1),
                    Par::Seq,
                    stack,
                );
                for (&k, v) in p.new_of.iter().zip(rhs.iter_mut()) {
                    *v = p.rhs[k];
                }
            }
        }
        Ok(())
    }
}

impl std::fmt::Debug for SparseCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // MemBuffer has no Debug; the scratch content is meaningless anyway.
        f.debug_struct("SparseCholesky")
            .field("n", &self.n)
            .field("nnz", &self.nnz)
            .field("factor_nnz", &self.l_values.len())
            .field("factored", &self.factored)
            .finish_non_exhaustive()
    }
}

/// Positions of the diagonal entries of `L` in faer's value array, in pivot order.
fn diagonal_positions(symbolic: &SymbolicCholesky<usize>) -> Vec<usize> {
    match symbolic.raw() {
        // Simplicial: column k of L starts with its diagonal entry.
        SymbolicCholeskyRaw::Simplicial(s) => {
            let cp = s.col_ptr();
            (0..s.ncols()).map(|k| cp[k]).collect()
        }
        // Supernodal: each supernode is a dense column-major block of
        // (ncols + off-diagonal rows) × ncols whose leading square is the diagonal block.
        SymbolicCholeskyRaw::Supernodal(s) => {
            let mut out = Vec::with_capacity(s.ncols());
            let begin = s.supernode_begin();
            let end = s.supernode_end();
            let off = s.col_ptr_for_val();
            let extra = s.nnz_per_super();
            for sn in 0..s.n_supernodes() {
                let ncols = end[sn] - begin[sn];
                let nrows = ncols + extra[sn];
                for j in 0..ncols {
                    out.push(off[sn] + j * nrows + j);
                }
            }
            out
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DMatrix;

    /// Deterministic uniform numbers in [0, 1) (tests must be reproducible).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((self.0 >> 11) as f64) / ((1u64 << 53) as f64)
        }
    }

    /// Random SPD matrix A = BᵀB + shift·I with a sparse B (`per_row` nonzeros per row of B),
    /// returned dense; `rows_b < n` with shift 0 gives a singular PSD matrix.
    fn random_gram(n: usize, rows_b: usize, per_row: usize, shift: f64, seed: u64) -> DMatrix<f64> {
        let mut rng = Lcg(seed);
        let mut b = DMatrix::<f64>::zeros(rows_b, n);
        for r in 0..rows_b {
            // A band plus random far entries: fill-in that AMD has to deal with.
            b[(r, r % n)] = 1.0 + rng.next();
            for _ in 0..per_row {
                let c = (rng.next() * n as f64) as usize % n;
                b[(r, c)] += 2.0 * rng.next() - 1.0;
            }
        }
        b.transpose() * &b + DMatrix::identity(n, n) * shift
    }

    /// Pattern and values of the upper triangle of a dense symmetric matrix.
    fn to_sparse(a: &DMatrix<f64>) -> (SymmetricPattern, Vec<f64>) {
        let n = a.nrows();
        let mut entries = Vec::new();
        for j in 0..n {
            for i in 0..=j {
                if a[(i, j)] != 0.0 {
                    entries.push((i, j));
                }
            }
        }
        let p = SymmetricPattern::from_entries(n, entries).unwrap();
        let mut v = vec![0.0; p.nnz()];
        for j in 0..n {
            for i in 0..=j {
                if let Some(s) = p.slot(i, j) {
                    v[s] = a[(i, j)];
                }
            }
        }
        (p, v)
    }

    /// Reconstruct-and-compare: A·(A⁻¹ E) = E for all unit vectors E, i.e. the factor
    /// reproduces A. Backward-stable Cholesky gives ‖A X − I‖ ≲ c·n·ε·‖A‖·‖X‖; we allow
    /// c·n = 100·n (generous for the growth of the triangular solves), checked per column.
    fn check_reconstruction(a: &DMatrix<f64>, chol: &mut SparseCholesky) -> f64 {
        let n = a.nrows();
        let a_norm = a.norm(); // Frobenius ≥ spectral: conservative scale
        let mut worst: f64 = 0.0;
        let mut col = vec![0.0; n];
        for j in 0..n {
            col.fill(0.0);
            col[j] = 1.0;
            chol.solve_in_place(&mut col).unwrap();
            let x = nalgebra::DVector::from_column_slice(&col);
            let mut r = a * &x;
            r[j] -= 1.0;
            let rel = r.norm() / (a_norm * x.norm());
            worst = worst.max(rel);
        }
        let tol = 100.0 * n as f64 * f64::EPSILON;
        println!("n = {n}: backward error {worst:.2e} (tol {tol:.1e})");
        assert!(worst < tol, "backward error {worst:e} > {tol:e}");
        worst
    }

    #[test]
    fn pattern_slots_matvec_column_and_subpattern_match_dense() {
        let a = random_gram(30, 30, 2, 0.5, 1);
        let (p, v) = to_sparse(&a);
        // Every stored value sits at the slot of its (i, j), in either order.
        for j in 0..30 {
            for i in 0..30 {
                match p.slot(i, j) {
                    Some(s) => assert_eq!(v[s], a[(i, j)]),
                    None => assert_eq!(a[(i, j)], 0.0),
                }
            }
        }
        let mut rng = Lcg(5);
        let x: Vec<f64> = (0..30).map(|_| rng.next() - 0.5).collect();
        let mut y = vec![0.0; 30];
        p.sym_matvec(&v, &x, &mut y);
        let yd = &a * nalgebra::DVector::from_column_slice(&x);
        // Same products summed in another order: agreement to a few ulps of the magnitude.
        for i in 0..30 {
            assert!((y[i] - yd[i]).abs() < 1e-13 * (1.0 + yd[i].abs()));
        }
        let mut c = vec![0.0; 30];
        p.column(&v, 7, &mut c);
        for i in 0..30 {
            assert_eq!(c[i], a[(i, 7)]);
        }
        // Remove every third variable: the sub-pattern's values are the dense sub-matrix.
        let keep: Vec<bool> = (0..30).map(|i| i % 3 != 1).collect();
        let sub = p.sub_pattern(&keep).unwrap();
        let mut sv = vec![0.0; sub.pattern().nnz()];
        sub.gather_values(&v, &mut sv);
        let idx = sub.to_full().to_vec();
        assert_eq!(idx.len(), 20);
        for (cj, &j) in idx.iter().enumerate() {
            for (ci, &i) in idx.iter().enumerate() {
                let expect = a[(i, j)];
                match sub.pattern().slot(ci, cj) {
                    Some(s) => assert_eq!(sv[s], expect),
                    None => assert_eq!(expect, 0.0),
                }
            }
            assert_eq!(sub.to_sub(j), Some(cj));
        }
        assert_eq!(sub.to_sub(1), None);
        assert!(SymmetricPattern::from_entries(3, [(0, 3)]).is_err());
    }

    #[test]
    fn cholesky_reconstructs_random_spd_simplicial_and_supernodal() {
        // Sparse (simplicial) and fairly dense (supernodal) cases, to exercise both code paths
        // of faer and of our pivot inspection.
        let mut saw = [false, false];
        for (n, per_row, seed) in [(80, 2, 11u64), (250, 25, 12u64)] {
            let a = random_gram(n, n, per_row, 1e-3, seed);
            let (p, v) = to_sparse(&a);
            let mut chol = SparseCholesky::analyse(&p).unwrap();
            chol.factorise(&p, &v, 1e-13).unwrap();
            saw[chol.is_supernodal() as usize] = true;
            let err = check_reconstruction(&a, &mut chol);
            assert!(err.is_finite());
        }
        assert_eq!(
            saw,
            [true, true],
            "both factorisation kinds should be tested"
        );
    }

    #[test]
    fn indefinite_and_singular_matrices_are_reported_not_panicking() {
        for (n, per_row, seed) in [(60, 2, 21u64), (250, 25, 22u64)] {
            // Indefinite: subtract more than the smallest eigenvalue.
            let a = random_gram(n, n, per_row, 0.0, seed);
            let lmin = a.clone().symmetric_eigen().eigenvalues.min();
            let ind = &a - DMatrix::identity(n, n) * (lmin + 0.5);
            let (p, v) = to_sparse(&ind);
            let mut chol = SparseCholesky::analyse(&p).unwrap();
            let r = chol.factorise(&p, &v, 0.0);
            assert!(
                matches!(r, Err(SparseError::NotPositiveDefinite { .. })),
                "{r:?}"
            );
            assert!(!chol.is_factored());
            let mut rhs = vec![1.0; n];
            assert_eq!(chol.solve_in_place(&mut rhs), Err(SparseError::NotFactored));
            // Singular PSD (rank n − 5): the relative pivot test must reject it, whatever the
            // sign round-off gives the last pivots.
            let s = random_gram(n, n - 5, per_row, 0.0, seed + 100);
            let (p, v) = to_sparse(&s);
            let mut chol = SparseCholesky::analyse(&p).unwrap();
            let r = chol.factorise(&p, &v, 1e-13);
            assert!(
                matches!(r, Err(SparseError::NotPositiveDefinite { .. })),
                "{r:?}"
            );
        }
        // Path-graph Laplacian (translation null space), n = 200.
        let n = 200;
        let entries = (0..n - 1).map(|i| (i, i + 1));
        let p = SymmetricPattern::from_entries(n, entries).unwrap();
        let mut v = vec![0.0; p.nnz()];
        for i in 0..n - 1 {
            v[p.slot(i, i + 1).unwrap()] = -1.0;
            v[p.diag_slot(i)] += 1.0;
            v[p.diag_slot(i + 1)] += 1.0;
        }
        let mut chol = SparseCholesky::analyse(&p).unwrap();
        assert!(chol.factorise(&p, &v, 1e-13).is_err());
        // A shift of 10⁻⁸ (the first τ of the Newton schedule) makes it factor: smallest
        // eigenvalue 10⁻⁸, pivot ratio ~10⁻⁸/2 ≫ 10⁻¹³.
        for k in 0..n {
            v[p.diag_slot(k)] += 1e-8;
        }
        chol.factorise(&p, &v, 1e-13).unwrap();
    }

    #[test]
    fn symbolic_analysis_is_reused_across_value_changes() {
        let n = 120;
        let a1 = random_gram(n, n, 3, 0.1, 31);
        let (p, v1) = to_sparse(&a1);
        let mut chol = SparseCholesky::analyse(&p).unwrap();
        chol.factorise(&p, &v1, 1e-13).unwrap();
        check_reconstruction(&a1, &mut chol);
        // New values in the same pattern: scale the off-diagonals and change the diagonal,
        // keep SPD by diagonal dominance.
        let mut a2 = a1.clone();
        for j in 0..n {
            for i in 0..n {
                if i != j {
                    a2[(i, j)] *= -0.7;
                }
            }
            let rs: f64 = (0..n).filter(|&i| i != j).map(|i| a2[(i, j)].abs()).sum();
            a2[(j, j)] = rs + 1.0 + j as f64 * 0.01;
        }
        let mut v2 = vec![0.0; p.nnz()];
        for j in 0..n {
            for i in 0..=j {
                if let Some(s) = p.slot(i, j) {
                    v2[s] = a2[(i, j)];
                }
            }
        }
        chol.factorise(&p, &v2, 1e-13).unwrap();
        check_reconstruction(&a2, &mut chol);
        // Back to the first values: bit-identical solution (deterministic refactorisation).
        let mut x1 = vec![1.0; n];
        chol.factorise(&p, &v1, 1e-13).unwrap();
        chol.solve_in_place(&mut x1).unwrap();
        let mut chol2 = SparseCholesky::analyse(&p).unwrap();
        chol2.factorise(&p, &v1, 1e-13).unwrap();
        let mut x2 = vec![1.0; n];
        chol2.solve_in_place(&mut x2).unwrap();
        assert_eq!(x1, x2);
        // Wrong-size inputs are errors, not panics.
        assert!(chol.factorise(&p, &v1[..5], 0.0).is_err());
        assert!(chol.solve_in_place(&mut [0.0; 3]).is_err());
    }
}
