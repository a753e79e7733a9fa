//! The system matrix stored as its upper block triangle, for the products of the solve.
//!
//! A is symmetric, so y = A x needs only the blocks A_ij with j ≥ i: each stored block adds
//! A_ij x_j to y_i and A_ijᵀ x_i to y_j. That halves the bytes read per product (block CSR
//! reads 36 B per 2×2 block): measured 0.294 ms instead of 0.376 ms for the 238,480-block
//! matrix of the 2D dam break at l = 2.5e-4 on one thread (docs/performance.md).
//!
//! Rows are processed in chunks of a fixed number of rows (set by the blocks per row), one
//! task per chunk. Each chunk accumulates into its own window of y (its rows and the rows
//! past them its transposed blocks reach); the windows are then summed into y in chunk
//! order. The chunk size does not depend on the thread count, so every sum is formed in the
//! same order: results are bit-identical for any number of threads.

use super::block_csr::{Block, BlockCsr};
use super::precond::LinearOperator;
use rayon::prelude::*;
use std::sync::Mutex;

/// Block rows per task, at most: 768 rows of the 2D matrices hold ~15k blocks.
pub const CHUNK_ROWS: usize = 768;
/// Blocks per task the chunk length aims at, for matrices with very long rows (shorter
/// chunks measured slower in 3D at l = 1e-3: their windows overlap more).
const CHUNK_BLOCKS: usize = 65_536;
/// Products of fewer stored blocks run on the calling thread (waking the pool costs more).
const PARALLEL_BLOCKS: usize = 8_192;

#[derive(Debug, Default)]
pub struct SymmetricBlockCsr<const D: usize> {
    n: usize,
    /// Upper-triangle blocks of row i (columns ≥ i, increasing): `row_ptr[i]..row_ptr[i+1]`.
    row_ptr: Vec<usize>,
    col: Vec<u32>,
    val: Vec<Block<D>>,
    /// Rows per chunk: set by the matrix's blocks per row, never by the thread count.
    chunk_rows: usize,
    /// Rows past its end that a chunk's transposed blocks reach, at most (the same window
    /// length for all chunks, so the buffer splits into equal slices).
    spill_rows: usize,
    /// One window of y per chunk (the product takes `&self`; the lock is uncontended).
    windows: Mutex<Vec<f64>>,
}

impl<const D: usize> Clone for SymmetricBlockCsr<D> {
    /// The matrix; the product's scratch windows start empty (they are regrown on use).
    fn clone(&self) -> Self {
        let len = self.windows.lock().map(|w| w.len()).unwrap_or(0);
        Self {
            n: self.n,
            row_ptr: self.row_ptr.clone(),
            col: self.col.clone(),
            val: self.val.clone(),
            chunk_rows: self.chunk_rows,
            spill_rows: self.spill_rows,
            windows: Mutex::new(vec![0.0; len]),
        }
    }
}

impl<const D: usize> SymmetricBlockCsr<D> {
    /// Takes the upper block triangle of `a`, which must be symmetric (only j ≥ i is read),
    /// reusing this matrix's storage.
    ///
    /// Everything the unchecked 2D kernel relies on (every stored column j of row i has
    /// i ≤ j < n; the windows cover the farthest column of each chunk) is checked on `a`
    /// before `self` is touched, so a refused matrix (a panic caught further up) leaves this
    /// one as it was: never a half-updated structure that safe code could multiply with.
    pub fn assign_upper(&mut self, a: &BlockCsr<D>) {
        assert_eq!(a.n, a.ncols, "a symmetric matrix is square");
        assert_eq!(
            a.row_ptr.len(),
            a.n + 1,
            "one row pointer per row and one more"
        );
        assert_eq!(a.col.len(), a.val.len(), "one column index per block");
        let n = a.n;
        let first_upper = |i: usize| {
            let (lo, hi) = (a.row_ptr[i], a.row_ptr[i + 1]);
            lo + a.col[lo..hi].partition_point(|&j| (j as usize) < i)
        };
        let stored: usize = (0..n).map(|i| a.row_ptr[i + 1] - first_upper(i)).sum();
        let (chunk_rows, spill_rows) =
            checked_layout(n, stored, |i| &a.col[first_upper(i)..a.row_ptr[i + 1]]);
        // Checked: commit. Nothing below can panic (short of running out of memory).
        self.n = n;
        self.row_ptr.clear();
        self.col.clear();
        self.val.clear();
        self.row_ptr.push(0);
        for i in 0..n {
            let (first, hi) = (first_upper(i), a.row_ptr[i + 1]);
            self.col.extend_from_slice(&a.col[first..hi]);
            self.val.extend_from_slice(&a.val[first..hi]);
            self.row_ptr.push(self.col.len());
        }
        self.chunk_rows = chunk_rows;
        self.spill_rows = spill_rows;
        let len = n.div_ceil(chunk_rows) * self.window_rows() * D;
        let windows = self.windows.get_mut().unwrap_or_else(|e| e.into_inner());
        windows.resize(len, 0.0);
    }

    pub fn new(a: &BlockCsr<D>) -> Self {
        let mut s = Self::default();
        s.assign_upper(a);
        s
    }

    /// Fills the triangle row by row without a full matrix: row i gets `lens[i]` blocks,
    /// which `fill` writes (it receives one (columns, blocks) pair of slices per row, in
    /// row order, to fill in any order or in parallel; columns must be increasing, the
    /// first the diagonal's, all in i..n). Storage is reused.
    ///
    /// Until the same checks as [`Self::assign_upper`]'s have passed on what `fill` wrote,
    /// this matrix is the empty one (never a half-written structure that the unchecked 2D
    /// kernel could multiply with); a refused fill panics and leaves it empty.
    pub fn assign_upper_rows(
        &mut self,
        lens: &[usize],
        fill: impl FnOnce(Vec<(&mut [u32], &mut [Block<D>])>),
    ) {
        let n = lens.len();
        let (mut row_ptr, mut col, mut val) = (
            std::mem::take(&mut self.row_ptr),
            std::mem::take(&mut self.col),
            std::mem::take(&mut self.val),
        );
        self.n = 0;
        self.spill_rows = 0;
        self.windows
            .get_mut()
            .unwrap_or_else(|e| e.into_inner())
            .clear();
        row_ptr.clear();
        row_ptr.reserve(n + 1);
        row_ptr.push(0);
        for &len in lens {
            row_ptr.push(row_ptr[row_ptr.len() - 1] + len);
        }
        let total = row_ptr[n];
        col.clear();
        col.resize(total, 0);
        val.clear();
        val.resize(total, [[0.0; D]; D]);
        {
            let mut rows = Vec::with_capacity(n);
            let (mut c_rest, mut v_rest) = (&mut col[..], &mut val[..]);
            for &len in lens {
                let (c, ct) = std::mem::take(&mut c_rest).split_at_mut(len);
                let (v, vt) = std::mem::take(&mut v_rest).split_at_mut(len);
                rows.push((c, v));
                (c_rest, v_rest) = (ct, vt);
            }
            fill(rows);
        }
        let (chunk_rows, spill_rows) =
            checked_layout(n, total, |i| &col[row_ptr[i]..row_ptr[i + 1]]);
        // Checked: commit.
        self.n = n;
        self.row_ptr = row_ptr;
        self.col = col;
        self.val = val;
        self.chunk_rows = chunk_rows;
        self.spill_rows = spill_rows;
        let len = n.div_ceil(chunk_rows) * self.window_rows() * D;
        let windows = self.windows.get_mut().unwrap_or_else(|e| e.into_inner());
        windows.resize(len, 0.0);
    }

    /// Block rows.
    pub fn rows(&self) -> usize {
        self.n
    }

    /// Row i's blocks are `row_ptr()[i]..row_ptr()[i + 1]` of [`Self::col`] and [`Self::val`].
    pub fn row_ptr(&self) -> &[usize] {
        &self.row_ptr
    }

    /// The column of every stored block (row by row, increasing, the diagonal first).
    pub fn col(&self) -> &[u32] {
        &self.col
    }

    /// The stored blocks.
    pub fn val(&self) -> &[Block<D>] {
        &self.val
    }

    /// Stored blocks (the upper triangle with the diagonal).
    pub fn block_count(&self) -> usize {
        self.col.len()
    }

    /// Bytes the product streams: blocks, column indices and row pointers.
    pub fn bytes(&self) -> usize {
        self.val.len() * std::mem::size_of::<Block<D>>()
            + self.col.len() * 4
            + self.row_ptr.len() * 8
    }

    /// y ← A x.
    pub fn spmv(&self, x: &[f64], y: &mut [f64]) {
        assert_eq!(x.len(), self.n * D, "x has the matrix's size");
        assert_eq!(y.len(), self.n * D, "y has the matrix's size");
        let (xs, _) = x.as_chunks::<D>();
        let mut guard = self.windows.lock().unwrap_or_else(|e| e.into_inner());
        let windows = &mut guard[..];
        let n = self.n;
        let chunk_rows = self.chunk_rows.max(1);
        let window_rows = self.window_rows();
        let chunk_task = |(c, w): (usize, &mut [f64])| {
            let (w, _) = w.as_chunks_mut::<D>();
            let first = c * chunk_rows;
            let rows = chunk_rows.min(n - first);
            chunk_product_dispatch(&self.row_ptr, &self.col, &self.val, first, rows, xs, w);
        };
        windowed_product::<D>(
            (n, chunk_rows, window_rows),
            self.col.len(),
            windows,
            y,
            chunk_task,
        );
    }

    /// Rows of y a chunk's window covers: its own rows and the farthest reach past them.
    pub fn window_rows(&self) -> usize {
        self.chunk_rows + self.spill_rows
    }

    /// Block rows per chunk of the product (the last chunk may be shorter).
    pub fn chunk_rows(&self) -> usize {
        self.chunk_rows
    }

    /// The stored triangle: row pointers, column indices and blocks (what a copy of the
    /// values in another precision shares the indices of, `super::sym_csr_f32`). Every
    /// column j of row i has i ≤ j < n and lies in its chunk's window.
    pub fn parts(&self) -> (&[usize], &[u32], &[Block<D>]) {
        (&self.row_ptr, &self.col, &self.val)
    }

    /// Rows `first..first + rows` of the product into `w`, that chunk's window of y
    /// ([`Self::window_rows`] long), with `kernel`: what [`Self::spmv`] does per chunk, for
    /// comparing the kernels. Panics if the chunk is not one of the matrix's, if `w` is
    /// short, or for [`ChunkKernel::Sse2`] unless D = 2.
    pub fn chunk_product_with(
        &self,
        kernel: ChunkKernel,
        first: usize,
        rows: usize,
        xs: &[[f64; D]],
        w: &mut [[f64; D]],
    ) {
        let chunk = self.chunk_rows.max(1);
        assert!(
            first.is_multiple_of(chunk) && rows == chunk.min(self.n - first),
            "one chunk"
        );
        assert!(
            xs.len() == self.n && w.len() >= self.window_rows(),
            "x and the window sized"
        );
        match kernel {
            ChunkKernel::Portable => {
                chunk_product(&self.row_ptr, &self.col, &self.val, first, rows, xs, w)
            }
            #[cfg(target_arch = "x86_64")]
            ChunkKernel::Sse2 => {
                assert_eq!(D, 2, "the SSE2 kernel is the 2D one");
                let (val2, xs2, w2) = as_2d(&self.val, xs, w);
                // SAFETY: the matrix was built by `assign_upper` and `w` covers the chunk's
                // window (asserted above), the kernel's contract.
                unsafe {
                    sse2::chunk_product_2(&self.row_ptr, &self.col, val2, first, rows, xs2, w2)
                };
            }
        }
    }
}

/// The chunking of a triangle of `n` rows holding `stored` blocks, whose row i has the
/// columns `cols(i)`: (rows per chunk, rows past its end a chunk's transposed blocks reach).
/// Panics unless every column j of row i has i ≤ j < n, what the unchecked 2D kernel relies
/// on (the windows then cover the farthest column of each chunk).
fn checked_layout<'a>(
    n: usize,
    stored: usize,
    cols: impl Fn(usize) -> &'a [u32],
) -> (usize, usize) {
    let per_row = (stored / n.max(1)).max(1);
    // At least four chunks, so that the coarse levels (a few hundred rows) are split
    // between threads too; a function of the matrix only, never of the thread count.
    let chunk_rows = (CHUNK_BLOCKS / per_row)
        .clamp(64, CHUNK_ROWS)
        .min(n.div_ceil(4).max(32));
    let mut spill_rows = 0;
    for i in 0..n {
        let cols = cols(i);
        if cols.is_empty() {
            continue;
        }
        // The largest column, not the last: the kernel relies on every column lying
        // inside the window and below n, whatever the order in a row.
        let max_col = cols.iter().copied().max().unwrap_or(0) as usize;
        let min_col = cols.iter().copied().min().unwrap_or(0) as usize;
        assert!(max_col < n, "column {max_col} outside a {n} row matrix");
        // Holds when a's rows are sorted (the partition above relies on it too).
        assert!(
            min_col >= i,
            "row {i} of the triangle has column {min_col} < {i}"
        );
        let chunk_end = ((i / chunk_rows + 1) * chunk_rows).min(n);
        spill_rows = spill_rows.max((max_col + 1).saturating_sub(chunk_end));
    }
    (chunk_rows, spill_rows)
}

/// The kernels of a chunk's product ([`SymmetricBlockCsr::chunk_product_with`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChunkKernel {
    /// Plain Rust for any D.
    Portable,
    /// The hand-written 2×2-block kernel that 2D products use on x86-64.
    #[cfg(target_arch = "x86_64")]
    Sse2,
}

/// The 2D kernel where it exists (x86-64), the generic one otherwise.
#[inline(always)]
fn chunk_product_dispatch<const D: usize>(
    row_ptr: &[usize],
    col: &[u32],
    val: &[Block<D>],
    first: usize,
    rows: usize,
    xs: &[[f64; D]],
    w: &mut [[f64; D]],
) {
    #[cfg(target_arch = "x86_64")]
    if D == 2 {
        let (val2, xs2, w2) = as_2d(val, xs, w);
        // SAFETY: the slices are the fields of a `SymmetricBlockCsr` set by `assign_upper`,
        // which checked that every stored column j of row i has i ≤ j < n and sized each
        // chunk's window `w` to the farthest column of its rows.
        unsafe { sse2::chunk_product_2(row_ptr, col, val2, first, rows, xs2, w2) };
        return;
    }
    chunk_product(row_ptr, col, val, first, rows, xs, w);
}

/// The slices of a D = 2 product with their element types named for D = 2 (panics for
/// another D): the same memory, the lengths unchanged.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn as_2d<'a, const D: usize>(
    val: &'a [Block<D>],
    xs: &'a [[f64; D]],
    w: &'a mut [[f64; D]],
) -> (&'a [Block<2>], &'a [[f64; 2]], &'a mut [[f64; 2]]) {
    assert_eq!(D, 2);
    // SAFETY: D == 2, so the element types are identical and only their names change.
    unsafe {
        (
            std::slice::from_raw_parts(val.as_ptr().cast::<Block<2>>(), val.len()),
            std::slice::from_raw_parts(xs.as_ptr().cast::<[f64; 2]>(), xs.len()),
            std::slice::from_raw_parts_mut(w.as_mut_ptr().cast::<[f64; 2]>(), w.len()),
        )
    }
}

/// The 2×2-block kernel with SSE2 (part of every x86-64 CPU, so no runtime detection).
/// Why by hand: the compiler's version spends ~35 instructions per block, four of them on
/// bounds checks, and chains every block's row sum on the previous one (one add latency per
/// block). Here a block costs 4 multiplies and 4 adds on pairs, and two accumulator pairs
/// alternate so consecutive blocks do not wait on each other.
#[cfg(target_arch = "x86_64")]
mod sse2 {
    use super::Block;
    use std::arch::x86_64::*;

    /// Rows first..first + rows of the product into the window `w` (as `chunk_product`).
    ///
    /// # Safety
    /// Every column j stored in these rows must satisfy i ≤ j < xs.len() for its row i, and
    /// j − first < w.len(): the invariant `SymmetricBlockCsr::assign_upper` establishes.
    /// The lengths of the slices themselves are asserted.
    pub(super) unsafe fn chunk_product_2(
        row_ptr: &[usize],
        col: &[u32],
        val: &[Block<2>],
        first: usize,
        rows: usize,
        xs: &[[f64; 2]],
        w: &mut [[f64; 2]],
    ) {
        w.fill([0.0; 2]);
        assert!(first + rows < row_ptr.len() && row_ptr[first + rows] <= col.len());
        assert!(col.len() == val.len() && w.len() >= rows);
        let xp = xs.as_ptr().cast::<f64>();
        let vp = val.as_ptr().cast::<f64>();
        let wp = w.as_mut_ptr().cast::<f64>();
        assert!(first + rows <= xs.len());
        // SAFETY (all unchecked accesses below): k < row_ptr[first + rows] ≤ col.len() =
        // val.len() (asserted above); every column j of these rows satisfies i ≤ j < n =
        // xs.len() and j − first < w.len() (the caller's contract); i < first + rows ≤ n.
        unsafe {
            for local in 0..rows {
                let i = first + local;
                let xi = _mm_loadu_pd(xp.add(2 * i));
                let xi0 = _mm_unpacklo_pd(xi, xi);
                let xi1 = _mm_unpackhi_pd(xi, xi);
                let (mut lo, hi) = (row_ptr[i], row_ptr[i + 1]);
                // acc_r holds the two products of block row r, summed at the end.
                let (mut a0, mut a1) = (_mm_setzero_pd(), _mm_setzero_pd());
                let (mut b0, mut b1) = (_mm_setzero_pd(), _mm_setzero_pd());
                if lo < hi && *col.get_unchecked(lo) as usize == i {
                    a0 = _mm_mul_pd(_mm_loadu_pd(vp.add(4 * lo)), xi);
                    a1 = _mm_mul_pd(_mm_loadu_pd(vp.add(4 * lo + 2)), xi);
                    lo += 1;
                }
                let block = |k: usize, acc0: &mut __m128d, acc1: &mut __m128d| {
                    let j = *col.get_unchecked(k) as usize;
                    let r0 = _mm_loadu_pd(vp.add(4 * k));
                    let r1 = _mm_loadu_pd(vp.add(4 * k + 2));
                    let xj = _mm_loadu_pd(xp.add(2 * j));
                    *acc0 = _mm_add_pd(*acc0, _mm_mul_pd(r0, xj));
                    *acc1 = _mm_add_pd(*acc1, _mm_mul_pd(r1, xj));
                    // y_j += Bᵀ x_i = row 0 · x_i0 + row 1 · x_i1.
                    let wj = wp.add(2 * (j - first));
                    let t = _mm_add_pd(_mm_mul_pd(r0, xi0), _mm_mul_pd(r1, xi1));
                    _mm_storeu_pd(wj, _mm_add_pd(_mm_loadu_pd(wj), t));
                };
                let mut k = lo;
                while k + 1 < hi {
                    block(k, &mut a0, &mut a1);
                    block(k + 1, &mut b0, &mut b1);
                    k += 2;
                }
                if k < hi {
                    block(k, &mut a0, &mut a1);
                }
                let (s0, s1) = (_mm_add_pd(a0, b0), _mm_add_pd(a1, b1));
                // [s0.0 + s0.1, s1.0 + s1.1] = (B x)_i summed over the row.
                let row = _mm_add_pd(_mm_unpacklo_pd(s0, s1), _mm_unpackhi_pd(s0, s1));
                let wi = wp.add(2 * local);
                _mm_storeu_pd(wi, _mm_add_pd(_mm_loadu_pd(wi), row));
            }
        }
    }
}

/// Rows first..first + rows of the product, accumulated into `w`, the window of y that
/// starts at row `first` (own rows, then the rows the transposed blocks reach; one buffer,
/// so the inner loop has no branch). A free function over plain slices: through `&self`
/// (which holds a Mutex, so is not `Freeze`) the compiler must assume every store may change
/// the matrix and reloads it, which cost 30 %.
#[inline(always)]
fn chunk_product<const D: usize>(
    row_ptr: &[usize],
    col: &[u32],
    val: &[Block<D>],
    first: usize,
    rows: usize,
    xs: &[[f64; D]],
    w: &mut [[f64; D]],
) {
    w.fill([0.0; D]);
    for local in 0..rows {
        let i = first + local;
        let xi = xs[i];
        let (mut lo, hi) = (row_ptr[i], row_ptr[i + 1]);
        let mut acc = [0.0; D];
        if lo < hi && col[lo] as usize == i {
            acc = block_times(&val[lo], &xi);
            lo += 1;
        }
        // Two accumulators alternate, so consecutive blocks' row sums do not wait on each
        // other (3D at l = 2e-3: solve 124.5 → 120.0 µs per particle and step, 1 thread).
        let mut acc2 = [0.0; D];
        let (cols, vals) = (&col[lo..hi], &val[lo..hi]);
        let (c2, c_rest) = cols.as_chunks::<2>();
        let (v2, v_rest) = vals.as_chunks::<2>();
        for (c, v) in c2.iter().zip(v2) {
            let (j0, j1) = (c[0] as usize, c[1] as usize);
            add_block_times(&mut acc, &v[0], &xs[j0]);
            add_transpose_times(&mut w[j0 - first], &v[0], &xi);
            add_block_times(&mut acc2, &v[1], &xs[j1]);
            add_transpose_times(&mut w[j1 - first], &v[1], &xi);
        }
        for (&j, b) in c_rest.iter().zip(v_rest) {
            let j = j as usize;
            add_block_times(&mut acc, b, &xs[j]);
            add_transpose_times(&mut w[j - first], b, &xi);
        }
        for r in 0..D {
            w[local][r] += acc[r] + acc2[r];
        }
    }
}

#[inline(always)]
fn block_times<const D: usize>(b: &Block<D>, x: &[f64; D]) -> [f64; D] {
    let mut s = [0.0; D];
    for r in 0..D {
        let mut t = b[r][0] * x[0];
        for c in 1..D {
            t += b[r][c] * x[c];
        }
        s[r] = t;
    }
    s
}

/// acc += b x. The products are summed first and added once, so consecutive blocks of a row
/// wait on one floating-point add each, not D (the row sum is a latency chain).
#[inline(always)]
fn add_block_times<const D: usize>(acc: &mut [f64; D], b: &Block<D>, x: &[f64; D]) {
    let s = block_times(b, x);
    for r in 0..D {
        acc[r] += s[r];
    }
}

/// acc += bᵀ x, with the same single add per component (here acc lives in memory).
#[inline(always)]
fn add_transpose_times<const D: usize>(acc: &mut [f64; D], b: &Block<D>, x: &[f64; D]) {
    let mut s = [0.0; D];
    for c in 0..D {
        let mut t = b[0][c] * x[0];
        for r in 1..D {
            t += b[r][c] * x[r];
        }
        s[c] = t;
    }
    for c in 0..D {
        acc[c] += s[c];
    }
}

impl<const D: usize> LinearOperator for SymmetricBlockCsr<D> {
    fn size(&self) -> usize {
        self.n * D
    }
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        self.spmv(x, y)
    }
}

impl<const D: usize> SymmetricBlockCsr<D> {
    /// Heap bytes of the stored triangle and the product's per-chunk windows of y.
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        let windows = self.windows.lock().map(|w| b(&w)).unwrap_or(0);
        b(&self.row_ptr) + b(&self.col) + b(&self.val) + windows
    }
}

/// The chunked triangle product's driver, shared by the f64 and f32 values
/// ([`super::sym_csr_f32`]): `chunk_task(c, window)` writes chunk c's rows' products (their
/// own rows and the rows above them they reach) into its window of `windows` (one window of
/// `window_rows · D` per chunk), in parallel unless the product is small; then each chunk of
/// y is its own window plus what the earlier chunks' windows reach of it, added in chunk
/// order, so the sums, and the bits, do not depend on the thread count. `shape` is (rows,
/// rows per chunk, rows per window); `blocks` the stored blocks (for the serial threshold).
pub(crate) fn windowed_product<const D: usize>(
    shape: (usize, usize, usize),
    blocks: usize,
    windows: &mut [f64],
    y: &mut [f64],
    chunk_task: impl Fn((usize, &mut [f64])) + Sync,
) {
    let (n, chunk_rows, window_rows) = shape;
    let stride = window_rows * D;
    // Serial below two chunks or a product too small to pay for waking the pool.
    let serial = n <= chunk_rows || blocks <= PARALLEL_BLOCKS;
    if serial {
        windows.chunks_mut(stride).enumerate().for_each(&chunk_task);
    } else {
        windows
            .par_chunks_mut(stride)
            .enumerate()
            .for_each(&chunk_task);
    }
    let windows = &*windows;
    let gather = |(t, yt): (usize, &mut [f64])| {
        // The chunk's own window first, then what earlier chunks reach, in chunk order.
        yt.copy_from_slice(&windows[t * stride..t * stride + yt.len()]);
        let lo_t = t * chunk_rows * D;
        // Only the last few chunks' windows reach this one.
        for c in t.saturating_sub(window_rows.div_ceil(chunk_rows))..t {
            let lo_c = c * chunk_rows * D;
            let to = (lo_t + yt.len()).min(lo_c + stride);
            if lo_t >= to {
                continue;
            }
            let src = &windows[c * stride + (lo_t - lo_c)..c * stride + (to - lo_c)];
            for (yv, s) in yt.iter_mut().zip(src) {
                *yv += s;
            }
        }
    };
    if serial {
        y.chunks_mut(chunk_rows * D).enumerate().for_each(gather);
    } else {
        y.par_chunks_mut(chunk_rows * D)
            .enumerate()
            .for_each(gather);
    }
}
