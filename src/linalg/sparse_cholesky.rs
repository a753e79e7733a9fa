//! Sparse Cholesky factorisation (faer's LLᵀ with an approximate-minimum-degree ordering)
//! for blocks too large for a dense factor: the near-rigid inclusions' blocks of
//! `multigrid.inclusion_blocks` past `multigrid.inclusion_dense_rows` rows (issue 14).
//!
//! Why sparse: a 3D inclusion block of n unknowns has a bounded number of entries per row,
//! and with a fill-reducing ordering its factor holds ~n^{4/3} entries and costs ~n² flops,
//! where the dense packed factor holds n²/2 and costs n³/6 (10,800 unknowns: 679 s of dense
//! factorisation for the 27 blocks at l = 0.02, docs/solver.md).
//!
//! Why the factor is computed in f64 and kept in f32 (the default, [`SparseCholesky`]): the
//! factors of the 27 inclusions at l = 0.02 are most of the run's memory (8.8 GB peak with
//! f64 values against 6.4 GB before the sparse blocks), and the solves stream them. faer
//! factors in f64 (exact to round-off); its values are then rounded to f32 into a copy of
//! faer's structure (supernodes or columns, u32 indices) and faer's numeric and symbolic
//! objects are dropped. The triangular solves are ours, reading the f32 entries and
//! accumulating in f64: the step is then the exact solve with L̂ L̂ᵀ, L̂ the rounded factor
//! (symmetric positive definite as long as L̂'s diagonal is positive), so the block Jacobi
//! step stays SPD, as with the packed f32 dense factors of the small patches.
//!
//! Why sequential: faer runs without its rayon feature here, so each factor and solve is
//! one thread's fixed sequence of operations (the same bits for any thread count); the
//! blocks are factored and solved in parallel over blocks by the caller.
//!
//! Why a failure is an error value, not a panic: the symbolic analysis can overflow u32
//! indices or run out of memory, the numeric factor can meet a non-positive pivot or not
//! fit the memory; the caller ([`crate::multigrid::patch`]) then leaves that one block
//! without a factor and reports it ([`SparseFactorError`]).

use crate::linalg::simd::SimdKernel;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{LltError, LltRegularization};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, SymbolicCholesky, SymbolicCholeskyRaw,
    SymmetricOrdering,
};
use faer::sparse::linalg::SupernodalThreshold;
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Par, Side};
use std::sync::Arc;

/// Why a sparse factor was not made.
#[derive(Debug, Clone, PartialEq)]
pub enum SparseFactorError {
    /// A pivot was not positive: the matrix is not (numerically) positive definite. `index`
    /// is the pivot's row in the caller's numbering.
    NotPositiveDefinite { index: usize },
    /// The factor could not be made with the resources at hand: faer's symbolic analysis
    /// failed (index overflow, out of memory), the values or the workspace could not be
    /// allocated, they exceed the caller's byte limit, or a rounded value does not fit f32.
    Resources { reason: String },
}

impl std::fmt::Display for SparseFactorError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SparseFactorError::NotPositiveDefinite { index } => {
                write!(f, "not positive definite (pivot of row {index})")
            }
            SparseFactorError::Resources { reason } => write!(f, "{reason}"),
        }
    }
}

/// The value type a factor is stored in: f32 (the default, half the bytes) or f64 (the
/// factor as faer computed it; for checks).
pub trait StoredValue: Copy + Send + Sync + std::fmt::Debug + 'static {
    /// The stored value of an f64 entry, None if it does not fit (not finite, or a
    /// diagonal entry that rounds to zero or subnormal).
    fn store(v: f64, diagonal: bool) -> Option<Self>;
    fn load(self) -> f64;
}

impl StoredValue for f32 {
    fn store(v: f64, diagonal: bool) -> Option<Self> {
        let s = v as f32;
        let fits = s.is_finite() && (!diagonal || s >= f32::MIN_POSITIVE);
        fits.then_some(s)
    }
    #[inline(always)]
    fn load(self) -> f64 {
        self as f64
    }
}

impl StoredValue for f64 {
    fn store(v: f64, diagonal: bool) -> Option<Self> {
        let fits = v.is_finite() && (!diagonal || v >= f64::MIN_POSITIVE);
        fits.then_some(v)
    }
    #[inline(always)]
    fn load(self) -> f64 {
        self
    }
}

/// A symmetric positive definite matrix's LLᵀ factor, P A Pᵀ = L Lᵀ with P the AMD ordering,
/// L's values stored as `T`. Shared (`Arc`): a factor is immutable once made, and a cloned
/// smoother reuses it.
#[derive(Clone)]
pub struct SparseCholesky<T: StoredValue = f32> {
    inner: Arc<Factor<T>>,
}

/// faer's two layouts of L, copied with u32 indices.
#[derive(Debug)]
enum Layout {
    /// Compressed columns, each column's diagonal entry first (checked at the copy).
    Columns { col_ptr: Vec<u32>, row: Vec<u32> },
    /// Supernodes: supernode s is columns `begin[s]..begin[s + 1]`, its rows below the
    /// diagonal block `pattern[pattern_ptr[s]..pattern_ptr[s + 1]]`; its values a dense
    /// column-major block of (columns + pattern) rows from `value_ptr[s]`, the diagonal
    /// block's lower triangle being L's (its upper triangle unused).
    Supernodes {
        begin: Vec<u32>,
        pattern_ptr: Vec<u32>,
        pattern: Vec<u32>,
        value_ptr: Vec<usize>,
    },
}

#[derive(Debug)]
struct Factor<T> {
    n: usize,
    /// `order[k]`: the caller's row at position k of the factor (P's forward array); None:
    /// the identity.
    order: Option<Vec<u32>>,
    layout: Layout,
    values: Vec<T>,
    /// The longest supernode column (rows of the diagonal block and below): the solves'
    /// local vector.
    longest_column: usize,
}

impl<T: StoredValue> std::fmt::Debug for SparseCholesky<T> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "SparseCholesky {{ n: {}, factor entries: {} }}",
            self.size(),
            self.factor_entries()
        )
    }
}

/// How faer chooses between its layouts (tests force each one).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum LayoutChoice {
    /// faer's flop-ratio heuristic (what the smoother uses).
    Auto,
    Columns,
    Supernodes,
}

impl<T: StoredValue> SparseCholesky<T> {
    /// Factors the n×n symmetric matrix given by its lower triangle with the diagonal in
    /// compressed rows: row i's columns (all ≤ i, increasing) are
    /// `cols[row_ptr[i]..row_ptr[i + 1]]`, their values in `values` alike. Only these
    /// entries are read (the ones the dense patch factor reads), so the factored matrix is
    /// the same whether or not A is symmetric to the bit. (Read as compressed columns,
    /// these arrays are the upper triangle: what faer is handed.)
    pub fn factor(
        n: usize,
        row_ptr: &[u32],
        cols: &[u32],
        values: &[f64],
    ) -> Result<Self, SparseFactorError> {
        Self::factor_within(n, row_ptr, cols, values, usize::MAX, LayoutChoice::Auto)
    }

    /// [`Self::factor`], refused with [`SparseFactorError::Resources`] before the numeric
    /// factorisation when its f64 values and faer's workspace would take more than
    /// `max_bytes` (the numeric factorisation's transient: what a block's factor costs at
    /// its peak), and with faer's layout as `layout` says.
    pub fn factor_within(
        n: usize,
        row_ptr: &[u32],
        cols: &[u32],
        values: &[f64],
        max_bytes: usize,
        layout: LayoutChoice,
    ) -> Result<Self, SparseFactorError> {
        assert_eq!(row_ptr.len(), n + 1, "one row start per row and the end");
        assert_eq!(cols.len(), values.len(), "one value per entry");
        assert!(
            (0..n).all(|i| cols[row_ptr[i] as usize..row_ptr[i + 1] as usize]
                .iter()
                .all(|&j| j as usize <= i)),
            "only the lower triangle"
        );
        let resources = |reason: String| SparseFactorError::Resources { reason };
        // Checked: the columns of each row increasing, within 0..n.
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, row_ptr, None, cols);
        let symbolic_params = CholeskySymbolicParams {
            supernodal_flop_ratio_threshold: match layout {
                LayoutChoice::Auto => SupernodalThreshold::AUTO,
                LayoutChoice::Columns => SupernodalThreshold::FORCE_SIMPLICIAL,
                LayoutChoice::Supernodes => SupernodalThreshold::FORCE_SUPERNODAL,
            },
            ..Default::default()
        };
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Upper,
            SymmetricOrdering::Amd,
            symbolic_params,
        )
        .map_err(|e| {
            resources(format!(
                "symbolic analysis of a {n}×{n} block failed: {e:?}"
            ))
        })?;
        let entries = symbolic.len_val();
        let scratch_req =
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default());
        let transient = entries
            .saturating_mul(std::mem::size_of::<f64>())
            .saturating_add(scratch_req.size_bytes());
        if transient > max_bytes {
            return Err(resources(format!(
                "a {n}×{n} block's factor needs {:.1} MB ({entries} entries in f64 and faer's \
                 workspace), over the limit of {:.1} MB",
                transient as f64 / 1e6,
                max_bytes as f64 / 1e6
            )));
        }
        let mut l: Vec<f64> = Vec::new();
        l.try_reserve_exact(entries).map_err(|_| {
            resources(format!(
                "out of memory for a {n}×{n} block's {entries} factor entries"
            ))
        })?;
        l.resize(entries, 0.0);
        let mut scratch = MemBuffer::try_new(scratch_req).map_err(|_| {
            resources(format!(
                "out of memory for a {n}×{n} block's factorisation workspace ({:.1} MB)",
                scratch_req.size_bytes() as f64 / 1e6
            ))
        })?;
        let a = SparseColMatRef::new(pattern, values);
        let result = symbolic.factorize_numeric_llt(
            &mut l,
            a,
            Side::Upper,
            LltRegularization::default(),
            Par::Seq,
            MemStack::new(&mut scratch),
            Default::default(),
        );
        drop(scratch);
        if let Err(LltError::NonPositivePivot { index }) = result {
            // The pivot's index in the caller's numbering.
            let index = symbolic
                .perm()
                .map_or(index, |p| p.arrays().0[index] as usize);
            return Err(SparseFactorError::NotPositiveDefinite { index });
        }
        Self::stored(&symbolic, &l)
    }

    /// L (faer's f64 values `l` on `symbolic`) copied into our layout as `T`.
    fn stored(symbolic: &SymbolicCholesky<u32>, l: &[f64]) -> Result<Self, SparseFactorError> {
        let n = symbolic.nrows();
        let order = symbolic.perm().map(|p| p.arrays().0.to_vec());
        let unfit = |k: usize| SparseFactorError::Resources {
            reason: format!(
                "a {n}×{n} block's factor entry {:e} does not fit the stored precision",
                l[k]
            ),
        };
        let mut values: Vec<T> = Vec::new();
        values
            .try_reserve_exact(l.len())
            .map_err(|_| SparseFactorError::Resources {
                reason: format!("out of memory for a {n}×{n} block's stored factor"),
            })?;
        let (layout, longest_column) = match symbolic.raw() {
            SymbolicCholeskyRaw::Simplicial(s) => {
                let col_ptr = s.col_ptr().to_vec();
                let row = s.row_idx().to_vec();
                for j in 0..n {
                    let (p0, p1) = (col_ptr[j] as usize, col_ptr[j + 1] as usize);
                    // The solves rely on it: faer stores each column's diagonal first.
                    assert!(
                        p1 > p0 && row[p0] as usize == j,
                        "column {j}: diagonal first"
                    );
                    for k in p0..p1 {
                        values.push(T::store(l[k], k == p0).ok_or_else(|| unfit(k))?);
                    }
                }
                (Layout::Columns { col_ptr, row }, 0)
            }
            SymbolicCholeskyRaw::Supernodal(s) => {
                let ns = s.n_supernodes();
                let mut begin = Vec::with_capacity(ns + 1);
                let mut pattern_ptr = Vec::with_capacity(ns + 1);
                let mut pattern = Vec::new();
                let mut value_ptr = Vec::with_capacity(ns + 1);
                pattern_ptr.push(0u32);
                value_ptr.push(0usize);
                let mut longest = 0;
                for k in 0..ns {
                    let node = s.supernode(k);
                    let start = node.start();
                    let end = s.supernode_end()[k] as usize;
                    let cols = end - start;
                    let rows = cols + node.pattern().len();
                    begin.push(start as u32);
                    pattern.extend_from_slice(node.pattern());
                    pattern_ptr.push(pattern.len() as u32);
                    let v0 = s.col_ptr_for_val()[k] as usize;
                    assert_eq!(s.col_ptr_for_val()[k + 1] as usize - v0, rows * cols);
                    for c in 0..cols {
                        for r in 0..rows {
                            let at = v0 + c * rows + r;
                            // The diagonal block's upper triangle is not L's: stored as 0.
                            let v = if r < c { 0.0 } else { l[at] };
                            values.push(T::store(v, r == c).ok_or_else(|| unfit(at))?);
                        }
                    }
                    value_ptr.push(values.len());
                    longest = longest.max(rows);
                }
                begin.push(n as u32);
                (
                    Layout::Supernodes {
                        begin,
                        pattern_ptr,
                        pattern,
                        value_ptr,
                    },
                    longest,
                )
            }
        };
        Ok(Self {
            inner: Arc::new(Factor {
                n,
                order,
                layout,
                values,
                longest_column,
            }),
        })
    }

    pub fn size(&self) -> usize {
        self.inner.n
    }

    /// Entries of L (what the solves stream).
    pub fn factor_entries(&self) -> usize {
        self.inner.values.len()
    }

    /// Whether faer chose supernodes (else compressed columns).
    pub fn is_supernodal(&self) -> bool {
        matches!(self.inner.layout, Layout::Supernodes { .. })
    }

    /// Solves A x = b in place (b: n values), with the stored factor: (L̂ L̂ᵀ) y = P b,
    /// x = Pᵀ y, every product accumulated in f64; with the fastest kernel this CPU runs
    /// (the same bits as the portable one: [`Self::solve_in_place_with`]).
    pub fn solve_in_place(&self, b: &mut [f64]) {
        self.solve_in_place_with(SimdKernel::best(), b);
    }

    /// [`Self::solve_in_place`] with the given kernel. Why a choice that does not change
    /// the result: the AVX2 kernel is the portable code compiled for AVX2 (four f64 lanes
    /// and the f32-to-f64 conversion four at a time instead of SSE2's two); Rust never
    /// contracts a product and a sum into an FMA on its own, and every element sees the
    /// same operations in the same order (the backward dot's four partial sums are the four
    /// lanes), so the two give the same bits — on any CPU, a run's result does not depend
    /// on which kernel ran (checked by `tests/integration/sparse_solve_kernels.rs`).
    ///
    /// Panics if `kernel` is not available on this CPU.
    pub fn solve_in_place_with(&self, kernel: SimdKernel, b: &mut [f64]) {
        assert!(
            kernel.is_available(),
            "{kernel:?} is not available on this CPU"
        );
        let f = &*self.inner;
        assert_eq!(b.len(), f.n);
        let mut y: Vec<f64> = match &f.order {
            Some(order) => order.iter().map(|&i| b[i as usize]).collect(),
            None => b.to_vec(),
        };
        match kernel {
            SimdKernel::Portable => sweeps(f, &mut y),
            // SAFETY: AVX2 and FMA checked above.
            #[cfg(target_arch = "x86_64")]
            SimdKernel::Avx2Fma => unsafe { sweeps_avx2(f, &mut y) },
            #[cfg(not(target_arch = "x86_64"))]
            SimdKernel::Avx2Fma => unreachable!("checked by is_available"),
        }
        match &f.order {
            Some(order) => {
                for (k, &i) in order.iter().enumerate() {
                    b[i as usize] = y[k];
                }
            }
            None => b.copy_from_slice(&y),
        }
    }

    /// Heap bytes of the factor: its values and index arrays (shared by clones).
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        let f = &*self.inner;
        let layout = match &f.layout {
            Layout::Columns { col_ptr, row } => b(col_ptr) + b(row),
            Layout::Supernodes {
                begin,
                pattern_ptr,
                pattern,
                value_ptr,
            } => b(begin) + b(pattern_ptr) + b(pattern) + b(value_ptr),
        };
        b(&f.values) + f.order.as_ref().map_or(0, b) + layout
    }
}

/// (L̂ L̂ᵀ) x = y in place (y in the factor's order): the forward then the backward sweep.
/// Inlined into both kernels' entry points, so that the AVX2 one is this code compiled with
/// AVX2 ([`SparseCholesky::solve_in_place_with`]).
#[inline(always)]
fn sweeps<T: StoredValue>(f: &Factor<T>, y: &mut [f64]) {
    match &f.layout {
        Layout::Columns { col_ptr, row } => {
            columns_forward(col_ptr, row, &f.values, y);
            columns_backward(col_ptr, row, &f.values, y);
        }
        Layout::Supernodes {
            begin,
            pattern_ptr,
            pattern,
            value_ptr,
        } => {
            let mut local = vec![0.0; f.longest_column];
            let nodes = begin.len() - 1;
            for s in 0..nodes {
                let node = Supernode::new(s, begin, pattern_ptr, pattern, value_ptr);
                node.forward(&f.values, y, &mut local);
            }
            for s in (0..nodes).rev() {
                let node = Supernode::new(s, begin, pattern_ptr, pattern, value_ptr);
                node.backward(&f.values, y, &mut local);
            }
        }
    }
}

/// [`sweeps`] compiled for AVX2 and FMA.
///
/// # Safety
/// The CPU runs AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn sweeps_avx2<T: StoredValue>(f: &Factor<T>, y: &mut [f64]) {
    sweeps(f, y);
}

/// L y = b by columns (diagonal first in each column), in place.
#[inline(always)]
fn columns_forward<T: StoredValue>(col_ptr: &[u32], row: &[u32], l: &[T], y: &mut [f64]) {
    for j in 0..y.len() {
        let (p0, p1) = (col_ptr[j] as usize, col_ptr[j + 1] as usize);
        let v = y[j] / l[p0].load();
        y[j] = v;
        for k in p0 + 1..p1 {
            y[row[k] as usize] -= l[k].load() * v;
        }
    }
}

/// Lᵀ x = y by columns, in place.
#[inline(always)]
fn columns_backward<T: StoredValue>(col_ptr: &[u32], row: &[u32], l: &[T], y: &mut [f64]) {
    for j in (0..y.len()).rev() {
        let (p0, p1) = (col_ptr[j] as usize, col_ptr[j + 1] as usize);
        let mut s = 0.0;
        for k in p0 + 1..p1 {
            s += l[k].load() * y[row[k] as usize];
        }
        y[j] = (y[j] - s) / l[p0].load();
    }
}

/// One supernode of [`Layout::Supernodes`]: columns `start..start + cols`, the rows below
/// its diagonal block `pattern`, its values `values[value_start..]`, column-major, `rows`
/// per column.
struct Supernode<'a> {
    start: usize,
    cols: usize,
    rows: usize,
    pattern: &'a [u32],
    value_start: usize,
}

impl<'a> Supernode<'a> {
    fn new(
        s: usize,
        begin: &[u32],
        pattern_ptr: &[u32],
        pattern: &'a [u32],
        value_ptr: &[usize],
    ) -> Self {
        let (start, end) = (begin[s] as usize, begin[s + 1] as usize);
        let pattern = &pattern[pattern_ptr[s] as usize..pattern_ptr[s + 1] as usize];
        Self {
            start,
            cols: end - start,
            rows: end - start + pattern.len(),
            pattern,
            value_start: value_ptr[s],
        }
    }

    /// Its part of L y = b: the diagonal block's forward substitution, then the rows below
    /// updated (gathered into `local`, column axpys over contiguous values, scattered once).
    /// Four columns at a time: their values are found in the panel's 4×4 triangle first,
    /// then each row below takes the four updates in column order in one pass (a quarter
    /// of the loads and stores of `local`). Every entry sees the same operations in the
    /// same order as one column after the other, so the bits are those of column by column.
    #[inline(always)]
    fn forward<T: StoredValue>(&self, l: &[T], y: &mut [f64], local: &mut [f64]) {
        let (c, r) = (self.cols, self.rows);
        let local = &mut local[..r];
        local[..c].copy_from_slice(&y[self.start..self.start + c]);
        local[c..].fill(0.0);
        let column = |j: usize| &l[self.value_start + j * r..self.value_start + (j + 1) * r];
        let mut j0 = 0;
        while j0 + 4 <= c {
            let mut v = [0.0; 4];
            for (q, vq) in v.iter_mut().enumerate() {
                let j = j0 + q;
                let col = column(j);
                *vq = local[j] / col[j].load();
                local[j] = *vq;
                for (x, e) in local[j + 1..j0 + 4].iter_mut().zip(&col[j + 1..j0 + 4]) {
                    *x -= e.load() * *vq;
                }
            }
            let (c0, c1, c2, c3) = (column(j0), column(j0 + 1), column(j0 + 2), column(j0 + 3));
            let below = j0 + 4..r;
            for ((((x, e0), e1), e2), e3) in local[below.clone()]
                .iter_mut()
                .zip(&c0[below.clone()])
                .zip(&c1[below.clone()])
                .zip(&c2[below.clone()])
                .zip(&c3[below])
            {
                let mut s = *x;
                s -= e0.load() * v[0];
                s -= e1.load() * v[1];
                s -= e2.load() * v[2];
                s -= e3.load() * v[3];
                *x = s;
            }
            j0 += 4;
        }
        for j in j0..c {
            let col = column(j);
            let v = local[j] / col[j].load();
            local[j] = v;
            for (x, e) in local[j + 1..].iter_mut().zip(&col[j + 1..]) {
                *x -= e.load() * v;
            }
        }
        y[self.start..self.start + c].copy_from_slice(&local[..c]);
        for (&i, &d) in self.pattern.iter().zip(&local[c..]) {
            y[i as usize] += d;
        }
    }

    /// Its part of Lᵀ x = y, columns in reverse: each a dot product of the column below the
    /// diagonal with the solution there (gathered into `local`).
    #[inline(always)]
    fn backward<T: StoredValue>(&self, l: &[T], y: &mut [f64], local: &mut [f64]) {
        let (c, r) = (self.cols, self.rows);
        let local = &mut local[..r];
        local[..c].copy_from_slice(&y[self.start..self.start + c]);
        for (x, &i) in local[c..].iter_mut().zip(self.pattern) {
            *x = y[i as usize];
        }
        for j in (0..c).rev() {
            let col = &l[self.value_start + j * r..self.value_start + (j + 1) * r];
            let s = dot(&col[j + 1..], &local[j + 1..]);
            local[j] = (local[j] - s) / col[j].load();
        }
        y[self.start..self.start + c].copy_from_slice(&local[..c]);
    }
}

/// Σ a_k b_k in f64 with four partial sums (a fixed order: the same bits every time; four
/// so that the loop vectorises, which one running sum would forbid). By chunks of four
/// (no index bounds to check in the loop, or the compiler keeps it scalar): partial sum m
/// takes the entries k ≡ m mod 4, then the tail (< 4 entries) is summed in order.
#[inline(always)]
fn dot<T: StoredValue>(a: &[T], b: &[f64]) -> f64 {
    let b = &b[..a.len()];
    let mut s = [0.0f64; 4];
    let (ca, cb) = (a.chunks_exact(4), b.chunks_exact(4));
    let (ra, rb) = (ca.remainder(), cb.remainder());
    for (x, y) in ca.zip(cb) {
        for m in 0..4 {
            s[m] += x[m].load() * y[m];
        }
    }
    let mut tail = 0.0;
    for (x, y) in ra.iter().zip(rb) {
        tail += x.load() * y;
    }
    (s[0] + s[1]) + (s[2] + s[3]) + tail
}
