//! The values of A's upper block triangle rounded once to f32, for the multigrid cycle's
//! products on the assembled path (`[multigrid] precision = "f32"`).
//!
//! Why: in 3D a stored block is 72 bytes of f64 values and 4 of column index, and the
//! product only streams them (docs/solver.md, "where a step goes": the fine products are
//! ~60 % of a contrast step). The cycle only preconditions, so its products may read A's
//! values in f32 (36 bytes a block): the cycle is then the exact V-cycle of Â, Â = A to
//! f32 round-off, still symmetric positive definite (see `LinearOperator::
//! apply_for_preconditioner`), while CG keeps multiplying with the f64 triangle and meets
//! its tolerance on A.
//!
//! Only the values are copied: the row pointers and column indices are those of the f64
//! [`SymmetricBlockCsr`] they were rounded from, and the product follows its chunks
//! exactly (the same chunk rows and windows, summed in the same order), so, as there, the
//! results are bit-identical for any number of threads. The arithmetic is f64: each value
//! is widened (exactly) as it is read.

use super::block_csr::Block;
use super::precond::LinearOperator;
use super::simd::SimdKernel;
use super::sym_csr::{windowed_product, SymmetricBlockCsr};
use std::sync::Mutex;

/// A block of f32 values.
pub type BlockF32<const D: usize> = [[f32; D]; D];

/// The f32 values of a [`SymmetricBlockCsr`], in its storage order.
#[derive(Debug)]
pub struct SymmetricValuesF32<const D: usize> {
    val: Vec<BlockF32<D>>,
    /// Block rows of the triangle the values were rounded from (checked at every product).
    n: usize,
    /// The chunk kernel's instruction set (the same arithmetic either way: the same bits).
    kernel: SimdKernel,
    /// One window of y per chunk, as the f64 product's.
    windows: Mutex<Vec<f64>>,
}

impl<const D: usize> Default for SymmetricValuesF32<D> {
    fn default() -> Self {
        Self {
            val: Vec::new(),
            n: 0,
            kernel: SimdKernel::best(),
            windows: Mutex::new(Vec::new()),
        }
    }
}

impl<const D: usize> Clone for SymmetricValuesF32<D> {
    /// The values; the product's scratch windows start empty (they are regrown on use).
    fn clone(&self) -> Self {
        Self {
            val: self.val.clone(),
            n: self.n,
            kernel: self.kernel,
            windows: Mutex::new(Vec::new()),
        }
    }
}

impl<const D: usize> SymmetricValuesF32<D> {
    /// Rounds the values of `upper` to f32, reusing this copy's storage. A diagonal block
    /// is made symmetric before rounding (its two triangles may differ in the last bit in
    /// f64), so that Â is symmetric exactly. False (and the copy emptied) if a value does
    /// not fit an f32: then the cycle must read the f64 values.
    pub fn assign(&mut self, upper: &SymmetricBlockCsr<D>) -> bool {
        let (row_ptr, col, val) = upper.parts();
        self.val.clear();
        // The blocks and the zero block pushed past the last (`reserve` of the blocks alone
        // made the last push double the capacity: 36 B per block more in the heap).
        self.val.reserve_exact(val.len() + 1);
        let mut finite = true;
        for i in 0..upper.rows() {
            for k in row_ptr[i]..row_ptr[i + 1] {
                let b = &val[k];
                let diagonal = col[k] as usize == i;
                let rounded: BlockF32<D> = std::array::from_fn(|r| {
                    std::array::from_fn(|c| {
                        let v = if diagonal {
                            0.5 * (b[r][c] + b[c][r])
                        } else {
                            b[r][c]
                        };
                        v as f32
                    })
                });
                finite &= rounded.iter().flatten().all(|v| v.is_finite());
                self.val.push(rounded);
            }
        }
        if !finite {
            self.val.clear();
            self.n = 0;
            return false;
        }
        // One zero block past the last: the 3D kernel reads each block row as 4 floats, the
        // last row's fourth from the next block.
        self.val.push([[0.0; D]; D]);
        self.n = upper.rows();
        let len = upper.rows().div_ceil(upper.chunk_rows().max(1)) * upper.window_rows() * D;
        let windows = self.windows.get_mut().unwrap_or_else(|e| e.into_inner());
        windows.resize(len, 0.0);
        true
    }

    /// Frees the values and the scratch windows (the kernel choice stays): the next
    /// [`Self::assign`] rounds them anew, as it does for every A anyway.
    pub fn release(&mut self) {
        self.val = Vec::new();
        self.n = 0;
        *self.windows.get_mut().unwrap_or_else(|e| e.into_inner()) = Vec::new();
    }

    /// The chunk kernel's instruction set (the fastest available by default; the portable
    /// one is the reference the tests compare it with). Panics if the CPU lacks it.
    pub fn set_kernel(&mut self, kernel: SimdKernel) {
        assert!(kernel.is_available(), "{kernel:?} is not available");
        self.kernel = kernel;
    }

    /// Whether the values are those of a triangle of `upper`'s shape (the same block rows
    /// and stored blocks).
    pub fn matches(&self, upper: &SymmetricBlockCsr<D>) -> bool {
        self.n == upper.rows() && self.val.len() == upper.block_count() + 1
    }

    /// Bytes of the f32 values.
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        let windows = self.windows.lock().map(|w| b(&w)).unwrap_or(0);
        b(&self.val) + windows
    }

    /// y ← Â x, Â the triangle `upper` (whose values these are, rounded) with these values.
    /// Panics if the values are not of `upper`'s shape ([`Self::matches`]).
    pub fn spmv(&self, upper: &SymmetricBlockCsr<D>, x: &[f64], y: &mut [f64]) {
        assert!(self.matches(upper), "the f32 values are of this triangle");
        let n = upper.rows();
        assert_eq!(x.len(), n * D, "x has the matrix's size");
        assert_eq!(y.len(), n * D, "y has the matrix's size");
        let (row_ptr, col, _) = upper.parts();
        // The stored blocks (the zero block past them is the 3D kernel's padding).
        let val = &self.val[..self.val.len() - 1];
        let padded = &self.val[..];
        let (xs, _) = x.as_chunks::<D>();
        let chunk_rows = upper.chunk_rows().max(1);
        let window_rows = upper.window_rows();
        let stride = window_rows * D;
        let mut guard = self.windows.lock().unwrap_or_else(|e| e.into_inner());
        // The triangle's chunks now (one window each), whatever they were at the rounding.
        guard.resize(n.div_ceil(chunk_rows) * stride, 0.0);
        let windows = &mut guard[..];
        let kernel = self.kernel;
        let chunk_task = |(c, w): (usize, &mut [f64])| {
            let (w, _) = w.as_chunks_mut::<D>();
            let first = c * chunk_rows;
            let rows = chunk_rows.min(n - first);
            match kernel {
                SimdKernel::Portable => chunk_product_f32(row_ptr, col, val, first, rows, xs, w),
                // SAFETY: the kernel is set only when the CPU has AVX2 and FMA
                // (`SimdKernel::best`, `set_kernel`); the function is the portable one.
                #[cfg(target_arch = "x86_64")]
                SimdKernel::Avx2Fma if D == 3 => {
                    let (padded, xs, w) = as_3d(padded, xs, w);
                    // SAFETY: the CPU has AVX2 and FMA (above); the triangle was built by
                    // `assign_upper`, so every column j of these rows has i ≤ j < n and lies
                    // in the chunk's window `w`, and `padded` ends with the padding block.
                    unsafe { avx2::chunk_product_3(row_ptr, col, padded, first, rows, xs, w) }
                }
                #[cfg(target_arch = "x86_64")]
                SimdKernel::Avx2Fma => unsafe {
                    chunk_product_f32_avx2(row_ptr, col, val, first, rows, xs, w)
                },
                #[cfg(not(target_arch = "x86_64"))]
                SimdKernel::Avx2Fma => unreachable!("checked by is_available"),
            }
        };
        // The f64 product's driver: the same windows, summed in the same order.
        windowed_product::<D>(
            (n, chunk_rows, window_rows),
            col.len(),
            windows,
            y,
            chunk_task,
        );
    }
}

/// The slices of a D = 3 product with their element types named for D = 3 (panics for
/// another D): the same memory, the lengths unchanged.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn as_3d<'a, const D: usize>(
    val: &'a [BlockF32<D>],
    xs: &'a [[f64; D]],
    w: &'a mut [[f64; D]],
) -> (&'a [BlockF32<3>], &'a [[f64; 3]], &'a mut [[f64; 3]]) {
    assert_eq!(D, 3);
    // SAFETY: D == 3, so the element types are identical and only their names change.
    unsafe {
        (
            std::slice::from_raw_parts(val.as_ptr().cast::<BlockF32<3>>(), val.len()),
            std::slice::from_raw_parts(xs.as_ptr().cast::<[f64; 3]>(), xs.len()),
            std::slice::from_raw_parts_mut(w.as_mut_ptr().cast::<[f64; 3]>(), w.len()),
        )
    }
}

/// The 3×3-block kernel with f32 values in AVX2 + FMA. Why by hand: compiled from the
/// portable code the block costs ~50 scalar operations (the compiler does not see the block
/// rows as vectors), and the product was bound by them, not by the halved bytes (12.0 ms
/// against 16.0 ms in f64 for the 1.2 M blocks at l = 0.04, docs/solver.md session 14).
/// Here a block row is one load of 4 floats (the fourth belongs to the next row or block:
/// multiplied by a zero lane of x, it adds nothing), widened to 4 doubles: B x_j is three
/// lane-wise FMAs into per-row accumulators (summed across lanes at the row's end), Bᵀ x_i
/// three multiply-adds of the rows by x_i's broadcast components. The sums are formed in
/// another order than the portable kernel's (per lane across the row's blocks), so the last
/// bits differ from it; the kernel is fixed per CPU (`SimdKernel::best`) and the chunks fixed
/// per matrix, so a case still gives the same bits for any thread count.
#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::BlockF32;
    use std::arch::x86_64::*;

    /// Rows first..first + rows of the product into the window `w`.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA. Every column j stored in these rows must satisfy
    /// i ≤ j < xs.len() for its row i, and j − first < w.len(); `val` must hold one more
    /// block than `col` (the padding). The lengths of the slices themselves are asserted.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn chunk_product_3(
        row_ptr: &[usize],
        col: &[u32],
        val: &[BlockF32<3>],
        first: usize,
        rows: usize,
        xs: &[[f64; 3]],
        w: &mut [[f64; 3]],
    ) {
        w.fill([0.0; 3]);
        assert!(first + rows < row_ptr.len() && row_ptr[first + rows] <= col.len());
        assert!(val.len() > col.len() && w.len() >= rows && first + rows <= xs.len());
        let xp = xs.as_ptr().cast::<f64>();
        let vp = val.as_ptr().cast::<f32>();
        let wp = w.as_mut_ptr().cast::<f64>();
        // SAFETY (all unchecked accesses below): k < row_ptr[first + rows] ≤ col.len() <
        // val.len(), so the 12 floats from 9k are inside `val` (the padding block past the
        // last); every column j satisfies j < xs.len() (x_j read as 3 lanes, the fourth
        // masked off) and j − first < w.len(); i < first + rows ≤ n.
        unsafe {
            let three = _mm256_setr_epi64x(-1, -1, -1, 0);
            let load_x = |j: usize| _mm256_maskload_pd(xp.add(3 * j), three);
            let block_rows = |k: usize| {
                let p = vp.add(9 * k);
                (
                    _mm256_cvtps_pd(_mm_loadu_ps(p)),
                    _mm256_cvtps_pd(_mm_loadu_ps(p.add(3))),
                    _mm256_cvtps_pd(_mm_loadu_ps(p.add(6))),
                )
            };
            for local in 0..rows {
                let i = first + local;
                let xi = load_x(i);
                let (xi0, xi1, xi2) = (
                    _mm256_broadcast_sd(&*xp.add(3 * i)),
                    _mm256_broadcast_sd(&*xp.add(3 * i + 1)),
                    _mm256_broadcast_sd(&*xp.add(3 * i + 2)),
                );
                let (mut lo, hi) = (row_ptr[i], row_ptr[i + 1]);
                // acc[r]: lane c holds Σ_blocks B[r][c] x_j[c]; two sets alternate so that
                // consecutive blocks do not wait on each other's adds.
                let mut a = [_mm256_setzero_pd(); 3];
                let mut b = [_mm256_setzero_pd(); 3];
                if lo < hi && *col.get_unchecked(lo) as usize == i {
                    let (r0, r1, r2) = block_rows(lo);
                    a = [
                        _mm256_mul_pd(r0, xi),
                        _mm256_mul_pd(r1, xi),
                        _mm256_mul_pd(r2, xi),
                    ];
                    lo += 1;
                }
                let block = |k: usize, acc: &mut [__m256d; 3]| {
                    let j = *col.get_unchecked(k) as usize;
                    let (r0, r1, r2) = block_rows(k);
                    let xj = load_x(j);
                    acc[0] = _mm256_fmadd_pd(r0, xj, acc[0]);
                    acc[1] = _mm256_fmadd_pd(r1, xj, acc[1]);
                    acc[2] = _mm256_fmadd_pd(r2, xj, acc[2]);
                    // y_j += Bᵀ x_i = row 0 · x_i0 + row 1 · x_i1 + row 2 · x_i2.
                    let t =
                        _mm256_fmadd_pd(r2, xi2, _mm256_fmadd_pd(r1, xi1, _mm256_mul_pd(r0, xi0)));
                    let wj = wp.add(3 * (j - first));
                    let t_lo = _mm256_castpd256_pd128(t);
                    let t_hi = _mm256_extractf128_pd(t, 1);
                    _mm_storeu_pd(wj, _mm_add_pd(_mm_loadu_pd(wj), t_lo));
                    _mm_store_sd(wj.add(2), _mm_add_sd(_mm_load_sd(wj.add(2)), t_hi));
                };
                let mut k = lo;
                while k + 1 < hi {
                    block(k, &mut a);
                    block(k + 1, &mut b);
                    k += 2;
                }
                if k < hi {
                    block(k, &mut a);
                }
                let wi = wp.add(3 * local);
                for r in 0..3 {
                    let s = _mm256_add_pd(a[r], b[r]);
                    let h = _mm_add_pd(_mm256_castpd256_pd128(s), _mm256_extractf128_pd(s, 1));
                    let sum = _mm_add_sd(h, _mm_unpackhi_pd(h, h));
                    *wi.add(r) += _mm_cvtsd_f64(sum);
                }
            }
        }
    }
}

/// [`chunk_product_f32`] compiled for AVX2: the widening of 4 values and the 4-lane products
/// in one instruction each. Rust does not contract a product and a sum into an FMA, so the
/// arithmetic, and every bit of the result, is the portable kernel's.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn chunk_product_f32_avx2<const D: usize>(
    row_ptr: &[usize],
    col: &[u32],
    val: &[BlockF32<D>],
    first: usize,
    rows: usize,
    xs: &[[f64; D]],
    w: &mut [[f64; D]],
) {
    chunk_product_f32(row_ptr, col, val, first, rows, xs, w)
}

/// Rows first..first + rows of the product with f32 values into the chunk's window `w`
/// (the f64 kernel's steps: the diagonal block, then two alternating row accumulators, each
/// block's transpose added into the window).
#[inline(always)]
fn chunk_product_f32<const D: usize>(
    row_ptr: &[usize],
    col: &[u32],
    val: &[BlockF32<D>],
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
            acc = block_times(&widen(&val[lo]), &xi);
            lo += 1;
        }
        let mut acc2 = [0.0; D];
        let (cols, vals) = (&col[lo..hi], &val[lo..hi]);
        let (c2, c_rest) = cols.as_chunks::<2>();
        let (v2, v_rest) = vals.as_chunks::<2>();
        for (c, v) in c2.iter().zip(v2) {
            let (j0, j1) = (c[0] as usize, c[1] as usize);
            let (b0, b1) = (widen(&v[0]), widen(&v[1]));
            add(&mut acc, &block_times(&b0, &xs[j0]));
            add(&mut w[j0 - first], &transpose_times(&b0, &xi));
            add(&mut acc2, &block_times(&b1, &xs[j1]));
            add(&mut w[j1 - first], &transpose_times(&b1, &xi));
        }
        for (&j, v) in c_rest.iter().zip(v_rest) {
            let j = j as usize;
            let b = widen(v);
            add(&mut acc, &block_times(&b, &xs[j]));
            add(&mut w[j - first], &transpose_times(&b, &xi));
        }
        for r in 0..D {
            w[local][r] += acc[r] + acc2[r];
        }
    }
}

#[inline(always)]
fn widen<const D: usize>(b: &BlockF32<D>) -> Block<D> {
    std::array::from_fn(|r| std::array::from_fn(|c| f64::from(b[r][c])))
}

#[inline(always)]
fn block_times<const D: usize>(b: &Block<D>, x: &[f64; D]) -> [f64; D] {
    std::array::from_fn(|r| {
        let mut t = b[r][0] * x[0];
        for c in 1..D {
            t += b[r][c] * x[c];
        }
        t
    })
}

#[inline(always)]
fn transpose_times<const D: usize>(b: &Block<D>, x: &[f64; D]) -> [f64; D] {
    std::array::from_fn(|c| {
        let mut t = b[0][c] * x[0];
        for r in 1..D {
            t += b[r][c] * x[r];
        }
        t
    })
}

/// acc += s, one add per component (the products were summed first: one latency per block).
#[inline(always)]
fn add<const D: usize>(acc: &mut [f64; D], s: &[f64; D]) {
    for r in 0..D {
        acc[r] += s[r];
    }
}

/// The assembled fine operator of a cycle in f32: CG's products with the f64 triangle,
/// the preconditioner's ([`LinearOperator::apply_for_preconditioner`]) with its f32 values.
#[derive(Clone, Copy)]
pub struct UpperWithF32Cycle<'a, const D: usize> {
    pub upper: &'a SymmetricBlockCsr<D>,
    pub values: &'a SymmetricValuesF32<D>,
}

impl<const D: usize> LinearOperator for UpperWithF32Cycle<'_, D> {
    fn size(&self) -> usize {
        self.upper.rows() * D
    }
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        self.upper.spmv(x, y)
    }
    fn apply_for_preconditioner(&self, x: &[f64], y: &mut [f64]) {
        self.values.spmv(self.upper, x, y)
    }
}
