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
use super::sym_csr::SymmetricBlockCsr;
use rayon::prelude::*;
use std::sync::Mutex;

/// A block of f32 values.
pub type BlockF32<const D: usize> = [[f32; D]; D];

/// Products of fewer stored blocks run on the calling thread (as `SymmetricBlockCsr`).
const PARALLEL_BLOCKS: usize = 8_192;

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
        self.val.reserve(val.len());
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
        self.n = upper.rows();
        let len = upper.rows().div_ceil(upper.chunk_rows().max(1)) * upper.window_rows() * D;
        let windows = self.windows.get_mut().unwrap_or_else(|e| e.into_inner());
        windows.resize(len, 0.0);
        true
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
        self.n == upper.rows() && self.val.len() == upper.block_count()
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
        let val = &self.val[..];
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
                SimdKernel::Avx2Fma => unsafe {
                    chunk_product_f32_avx2(row_ptr, col, val, first, rows, xs, w)
                },
                #[cfg(not(target_arch = "x86_64"))]
                SimdKernel::Avx2Fma => unreachable!("checked by is_available"),
            }
        };
        let serial = n <= chunk_rows || col.len() <= PARALLEL_BLOCKS;
        if serial {
            windows.chunks_mut(stride).enumerate().for_each(chunk_task);
        } else {
            windows
                .par_chunks_mut(stride)
                .enumerate()
                .for_each(chunk_task);
        }
        let windows = &*windows;
        // The chunk's own window first, then what earlier chunks reach, in chunk order (the
        // f64 product's order).
        let gather = |(t, yt): (usize, &mut [f64])| {
            yt.copy_from_slice(&windows[t * stride..t * stride + yt.len()]);
            let lo_t = t * chunk_rows * D;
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
