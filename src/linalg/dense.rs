//! Dense Cholesky factorisation for small SPD systems: the coarsest multigrid level
//! ([`Cholesky`], row-major) and the local patch solves ([`PackedCholesky`]: rows packed for
//! contiguous sweeps, f32 or f64 entries, AVX2 kernels). These are a few hundred unknowns at
//! most, where a plain factorisation is as fast as anything and needs no dependency.

/// L with A = L Lᵀ, stored row-major as the lower triangle of an n×n array, or packed
/// ([`Cholesky::factor_packed`]).
#[derive(Debug, Clone, Default)]
pub struct Cholesky {
    n: usize,
    l: Vec<f64>,
    /// The packed f64 factor and the kernel of its solves, instead of `l` (then empty).
    packed: Option<(PackedCholesky<f64>, TriangularKernel)>,
}

/// The matrix is not (numerically) positive definite: pivot `index` was `pivot`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NotPositiveDefinite {
    pub index: usize,
    pub pivot: f64,
}

impl Cholesky {
    /// Factors the symmetric n×n matrix given row-major (only the lower triangle is read).
    pub fn factor(mut a: Vec<f64>, n: usize) -> Result<Self, NotPositiveDefinite> {
        assert_eq!(a.len(), n * n);
        for j in 0..n {
            // Row j left of the diagonal already holds l_jk (k < j).
            let (upper, lower) = a.split_at_mut((j + 1) * n);
            let row_j = &mut upper[j * n..];
            let d = row_j[j] - row_j[..j].iter().map(|v| v * v).sum::<f64>();
            if !(d > 0.0 && d.is_finite()) {
                return Err(NotPositiveDefinite { index: j, pivot: d });
            }
            let d = d.sqrt();
            row_j[j] = d;
            let row_j = &upper[j * n..j * n + j];
            // Column j below the diagonal: l_ij = (a_ij − Σ_k l_ik l_jk) / l_jj.
            for row_i in lower.chunks_exact_mut(n) {
                let s = row_i[j]
                    - row_i[..j]
                        .iter()
                        .zip(row_j)
                        .map(|(p, q)| p * q)
                        .sum::<f64>();
                row_i[j] = s / d;
            }
        }
        Ok(Self {
            n,
            l: a,
            packed: None,
        })
    }

    /// The factor of the same matrix (given as for [`Self::factor`]) kept as a
    /// [`PackedCholesky<f64>`]: factored and solved with the fastest kernel of this CPU
    /// (four rows at a time in AVX2 + FMA, both sweeps contiguous). The solves are ~7× faster
    /// than the row-major ones on a 378-unknown level (perf of a whole run: 0.79 → 0.12 s),
    /// whose sequential sums are one dependent chain per row, and equal them to round-off,
    /// not bit for bit (the sums are split into partial sums):
    /// what the multigrid uses for an affine hierarchy's coarsest level (up to 384 block
    /// rows in 2D, (1 + D)² times the dense work of a constant one), while the constant
    /// hierarchies keep [`Self::factor`] and their results to the bit.
    pub fn factor_packed(a: Vec<f64>, n: usize) -> Result<Self, NotPositiveDefinite> {
        Self::factor_packed_with(TriangularKernel::best(), a, n)
    }

    /// [`Self::factor_packed`] with `kernel` (which must be available on this CPU): how the
    /// tests compare the kernels.
    pub fn factor_packed_with(
        kernel: TriangularKernel,
        a: Vec<f64>,
        n: usize,
    ) -> Result<Self, NotPositiveDefinite> {
        assert_eq!(a.len(), n * n);
        let mut lower = vec![0.0; packed_row_start(n)];
        for i in 0..n {
            let start = packed_row_start(i);
            lower[start..start + i + 1].copy_from_slice(&a[i * n..i * n + i + 1]);
        }
        drop(a);
        let factor = PackedCholesky::<f64>::factor_with(kernel, &mut lower, n)?;
        Ok(Self {
            n,
            l: Vec::new(),
            packed: Some((factor, kernel)),
        })
    }

    /// Whether this factor is the packed one ([`Self::factor_packed`]).
    pub fn is_packed(&self) -> bool {
        self.packed.is_some()
    }

    pub fn size(&self) -> usize {
        self.n
    }

    /// Solves A x = b in place.
    pub fn solve_in_place(&self, b: &mut [f64]) {
        if let Some((factor, kernel)) = &self.packed {
            factor.solve_in_place(*kernel, b);
            return;
        }
        let n = self.n;
        let l = &self.l;
        for i in 0..n {
            let row = &l[i * n..i * n + i];
            let mut s = b[i];
            for (k, lik) in row.iter().enumerate() {
                s -= lik * b[k];
            }
            b[i] = s / l[i * n + i];
        }
        for i in (0..n).rev() {
            let mut s = b[i];
            for k in i + 1..n {
                s -= l[k * n + i] * b[k];
            }
            b[i] = s / l[i * n + i];
        }
    }
}

/// How a packed factor's off-diagonal entries are stored: f64, or f32 (half the memory a
/// solve streams; the arithmetic stays f64 either way).
pub trait FactorEntry: Copy + Send + Sync + std::fmt::Debug + 'static {
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
    /// The AVX2 + FMA sweeps of [`PackedCholesky::solve_in_place`] for this storage.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    unsafe fn solve_avx2(f: &PackedCholesky<Self>, b: &mut [f64]);
}

impl FactorEntry for f64 {
    fn from_f64(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
    #[cfg(target_arch = "x86_64")]
    unsafe fn solve_avx2(f: &PackedCholesky<Self>, b: &mut [f64]) {
        // SAFETY: the caller's contract.
        unsafe { avx2::solve_f64(f, b) }
    }
}

impl FactorEntry for f32 {
    /// Rounded to nearest, saturated at the largest finite f32: L̂ stays a finite triangular
    /// factor with the f64 diagonal, so (L̂L̂ᵀ)⁻¹ stays SPD even for entries beyond f32.
    fn from_f64(v: f64) -> Self {
        v.clamp(-f64::from(f32::MAX), f64::from(f32::MAX)) as f32
    }
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
    #[cfg(target_arch = "x86_64")]
    unsafe fn solve_avx2(f: &PackedCholesky<Self>, b: &mut [f64]) {
        // SAFETY: the caller's contract.
        unsafe { avx2::solve_f32(f, b) }
    }
}

/// The loops of a packed triangular solve: portable (four independent partial sums, which
/// the compiler keeps in SSE2 registers) or AVX2 + FMA (sixteen lanes in flight).
pub use crate::linalg::simd::SimdKernel as TriangularKernel;

/// A Cholesky factor L (A = L Lᵀ) laid out for fast solves: the strict lower triangle packed
/// row by row (row i is l_i0..l_i,i−1, contiguous) in `T`, and 1/l_ii in f64. The forward
/// sweep takes a dot product with each row, the backward sweep (Lᵀ) subtracts a multiple of
/// each row, so both read the factor front to back and contiguously (the row-major
/// [`Cholesky`] reads a column per unknown on the way back). With `T = f32` the solve is an
/// exact f64 solve with the rounded factor L̂: it applies (L̂ L̂ᵀ)⁻¹, which is symmetric
/// positive definite whatever the rounding did (L̂ is triangular with a positive diagonal).
#[derive(Debug, Clone)]
pub struct PackedCholesky<T: FactorEntry> {
    n: usize,
    l: Vec<T>,
    inv_diag: Vec<f64>,
}

impl<T: FactorEntry> Default for PackedCholesky<T> {
    fn default() -> Self {
        Self {
            n: 0,
            l: Vec::new(),
            inv_diag: Vec::new(),
        }
    }
}

/// Start of row i of a packed strict lower triangle.
fn strict_row_start(i: usize) -> usize {
    i * i.saturating_sub(1) / 2
}

/// 1/l_ii from the pivot d = a_ii − Σ_k l_ik², or why the matrix is not positive definite.
fn inverse_pivot(i: usize, d: f64) -> Result<f64, NotPositiveDefinite> {
    if d > 0.0 && d.is_finite() {
        Ok(1.0 / d.sqrt())
    } else {
        Err(NotPositiveDefinite { index: i, pivot: d })
    }
}

/// Start of row i of a packed lower triangle with its diagonal (row i has i + 1 entries).
pub fn packed_row_start(i: usize) -> usize {
    i * (i + 1) / 2
}

impl<T: FactorEntry> PackedCholesky<T> {
    /// Factors the symmetric n×n matrix given as its packed lower triangle with the diagonal
    /// (row i: a_i0..a_ii, starting at [`packed_row_start`]`(i)`), in f64, overwriting
    /// `a` with the f64 factor; the factor is then stored (rounded) in `T`. The dot products
    /// use the fastest kernel of this CPU.
    pub fn factor(a: &mut [f64], n: usize) -> Result<Self, NotPositiveDefinite> {
        Self::factor_with(TriangularKernel::best(), a, n)
    }

    /// [`Self::factor`] with the dot products of `kernel` (which must be available).
    pub fn factor_with(
        kernel: TriangularKernel,
        a: &mut [f64],
        n: usize,
    ) -> Result<Self, NotPositiveDefinite> {
        assert!(
            kernel.is_available(),
            "{kernel:?} is not available on this CPU"
        );
        match kernel {
            TriangularKernel::Portable => Self::factor_by(a, n, dot_portable::<f64>),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has AVX2 and FMA (checked above); the factorisation passes
            // slices of equal length.
            TriangularKernel::Avx2Fma => unsafe { Self::factor_avx2(a, n) },
            #[cfg(not(target_arch = "x86_64"))]
            TriangularKernel::Avx2Fma => unreachable!("checked by is_available"),
        }
    }

    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn factor_avx2(a: &mut [f64], n: usize) -> Result<Self, NotPositiveDefinite> {
        assert_eq!(a.len(), packed_row_start(n));
        // SAFETY: AVX2 + FMA (the caller's contract); `a` holds n packed rows.
        let inv_diag = unsafe { avx2::factor_rows(a, n)? };
        Ok(Self::store(a, n, inv_diag))
    }

    #[inline(always)]
    fn factor_by(
        a: &mut [f64],
        n: usize,
        dot: impl Fn(&[f64], &[f64]) -> f64,
    ) -> Result<Self, NotPositiveDefinite> {
        assert_eq!(a.len(), packed_row_start(n));
        // Row-by-row (left-looking) Cholesky: l_ij = (a_ij − Σ_{k<j} l_ik l_jk) / l_jj
        // reads rows i and j from the front, both contiguous.
        let mut inv_diag = vec![0.0; n];
        for i in 0..n {
            let (done, rest) = a.split_at_mut(packed_row_start(i));
            let row_i = &mut rest[..i + 1];
            for j in 0..i {
                let row_j = &done[packed_row_start(j)..packed_row_start(j) + j];
                let s = row_i[j] - dot(&row_i[..j], row_j);
                row_i[j] = s * inv_diag[j];
            }
            inv_diag[i] = inverse_pivot(i, row_i[i] - dot(&row_i[..i], &row_i[..i]))?;
        }
        Ok(Self::store(a, n, inv_diag))
    }

    /// The f64 factor (packed with its diagonal) in this storage.
    fn store(a: &[f64], n: usize, inv_diag: Vec<f64>) -> Self {
        let mut l = Vec::with_capacity(strict_row_start(n));
        for i in 0..n {
            let start = packed_row_start(i);
            l.extend(a[start..start + i].iter().map(|&v| T::from_f64(v)));
        }
        Self { n, l, inv_diag }
    }

    pub fn size(&self) -> usize {
        self.n
    }

    /// Row i of the strict lower triangle, widened to f64, and l_ii (for checks).
    pub fn row(&self, i: usize) -> (Vec<f64>, f64) {
        let start = strict_row_start(i);
        let row = self.l[start..start + i]
            .iter()
            .map(|v| v.to_f64())
            .collect();
        (row, 1.0 / self.inv_diag[i])
    }

    /// Solves L Lᵀ x = b in place with `kernel` (which must be available on this CPU).
    pub fn solve_in_place(&self, kernel: TriangularKernel, b: &mut [f64]) {
        assert_eq!(b.len(), self.n);
        assert!(
            kernel.is_available(),
            "{kernel:?} is not available on this CPU"
        );
        match kernel {
            TriangularKernel::Portable => self.sweeps(b, dot_portable::<T>, axpy_portable::<T>),
            #[cfg(target_arch = "x86_64")]
            // SAFETY: the CPU has AVX2 and FMA (checked above).
            TriangularKernel::Avx2Fma => unsafe { T::solve_avx2(self, b) },
            #[cfg(not(target_arch = "x86_64"))]
            TriangularKernel::Avx2Fma => unreachable!("checked by is_available"),
        }
    }

    /// Forward (L y = b: a dot product per row) then backward (Lᵀ x = y: row i, once x_i is
    /// known, is subtracted from the unknowns before it) sweeps.
    #[inline(always)]
    fn sweeps(
        &self,
        b: &mut [f64],
        dot: impl Fn(&[T], &[f64]) -> f64,
        axpy: impl Fn(f64, &[T], &mut [f64]),
    ) {
        let n = self.n;
        for i in 0..n {
            let row = &self.l[strict_row_start(i)..strict_row_start(i) + i];
            let (before, rest) = b.split_at_mut(i);
            rest[0] = (rest[0] - dot(row, before)) * self.inv_diag[i];
        }
        for i in (0..n).rev() {
            let row = &self.l[strict_row_start(i)..strict_row_start(i) + i];
            let (before, rest) = b.split_at_mut(i);
            let x = rest[0] * self.inv_diag[i];
            rest[0] = x;
            axpy(x, row, before);
        }
    }

    /// Heap bytes of the packed factor.
    pub fn heap_bytes(&self) -> usize {
        crate::memory::vec_bytes(&self.l) + crate::memory::vec_bytes(&self.inv_diag)
    }
}

/// Σ row_k x_k with four partial sums (an order the compiler vectorises).
#[inline(always)]
fn dot_portable<T: FactorEntry>(row: &[T], x: &[f64]) -> f64 {
    let (r4, r_rest) = row.as_chunks::<4>();
    let (x4, x_rest) = x[..row.len()].as_chunks::<4>();
    let mut acc = [0.0f64; 4];
    for (r, x) in r4.iter().zip(x4) {
        for k in 0..4 {
            acc[k] += r[k].to_f64() * x[k];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (r, x) in r_rest.iter().zip(x_rest) {
        s += r.to_f64() * x;
    }
    s
}

/// y ← y − α row.
#[inline(always)]
fn axpy_portable<T: FactorEntry>(alpha: f64, row: &[T], y: &mut [f64]) {
    for (y, r) in y.iter_mut().zip(row) {
        *y -= alpha * r.to_f64();
    }
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{
        inverse_pivot, packed_row_start, strict_row_start, NotPositiveDefinite, PackedCholesky,
    };
    use std::arch::x86_64::*;

    /// Horizontal sum of four lanes.
    #[target_feature(enable = "avx2,fma")]
    fn hsum(v: __m256d) -> f64 {
        let pair = _mm_add_pd(_mm256_castpd256_pd128(v), _mm256_extractf128_pd::<1>(v));
        _mm_cvtsd_f64(_mm_add_sd(pair, _mm_unpackhi_pd(pair, pair)))
    }

    /// The left-looking factorisation of [`PackedCholesky::factor`] in place (rows packed
    /// with their diagonal, which keeps a_ii; returns 1/l_ii), four columns at a time: row
    /// i's entries j0..j0+4 are four dot products with rows j0..j0+4 over the columns before
    /// j0, run together (they share the loads of row i), then the 4×4 triangle in scalar code;
    /// one entry after the other, each would wait for the previous one's result.
    ///
    /// # Safety
    /// AVX2 and FMA; `a.len() == packed_row_start(n)`.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn factor_rows(
        a: &mut [f64],
        n: usize,
    ) -> Result<Vec<f64>, NotPositiveDefinite> {
        let mut inv_diag = vec![0.0; n];
        for i in 0..n {
            let si = packed_row_start(i);
            let mut j0 = 0;
            while j0 + 4 <= i {
                let sj: [usize; 4] = std::array::from_fn(|r| packed_row_start(j0 + r));
                let ap = a.as_ptr();
                let mut acc = [_mm256_setzero_pd(); 4];
                let mut k = 0;
                while k + 4 <= j0 {
                    // SAFETY: k + 4 <= j0 <= the length of rows i and j0..j0+4.
                    unsafe {
                        let x = _mm256_loadu_pd(ap.add(si + k));
                        for r in 0..4 {
                            acc[r] = _mm256_fmadd_pd(_mm256_loadu_pd(ap.add(sj[r] + k)), x, acc[r]);
                        }
                    }
                    k += 4;
                }
                let mut s: [f64; 4] = std::array::from_fn(|r| hsum(acc[r]));
                for (r, s) in s.iter_mut().enumerate() {
                    for kk in k..j0 {
                        *s = a[sj[r] + kk].mul_add(a[si + kk], *s);
                    }
                }
                for r in 0..4 {
                    let j = j0 + r;
                    let mut v = a[si + j] - s[r];
                    for kk in j0..j {
                        v -= a[si + kk] * a[sj[r] + kk];
                    }
                    a[si + j] = v * inv_diag[j];
                }
                j0 += 4;
            }
            for j in j0..i {
                let sj = packed_row_start(j);
                // SAFETY: AVX2 + FMA; both slices have length j.
                let s = a[si + j] - unsafe { dot_f64(&a[si..si + j], &a[sj..sj + j]) };
                a[si + j] = s * inv_diag[j];
            }
            let row = &a[si..si + i];
            // SAFETY: as above.
            inv_diag[i] = inverse_pivot(i, a[si + i] - unsafe { dot_f64(row, row) })?;
        }
        Ok(inv_diag)
    }

    /// Generates the dot product and the axpy of one storage type; `$load` reads four
    /// entries as f64 lanes.
    macro_rules! kernels {
        ($t:ty, $solve:ident, $dot:ident, $axpy:ident, $load:expr) => {
            /// Σ row_k x_k: four accumulators of four lanes, then blocks of four, then the
            /// last (< 4) entries one by one.
            ///
            /// # Safety
            /// AVX2 and FMA; `x.len() >= row.len()`.
            #[target_feature(enable = "avx2,fma")]
            pub(super) unsafe fn $dot(row: &[$t], x: &[f64]) -> f64 {
                let n = row.len();
                let (rp, xp) = (row.as_ptr(), x.as_ptr());
                let load = $load;
                let mut acc = [_mm256_setzero_pd(); 4];
                let mut k = 0;
                while k + 16 <= n {
                    for (a, acc) in acc.iter_mut().enumerate() {
                        let o = k + 4 * a;
                        // SAFETY: o + 4 <= n <= x.len().
                        *acc = unsafe {
                            _mm256_fmadd_pd(load(rp.add(o)), _mm256_loadu_pd(xp.add(o)), *acc)
                        };
                    }
                    k += 16;
                }
                while k + 4 <= n {
                    // SAFETY: k + 4 <= n.
                    acc[0] = unsafe {
                        _mm256_fmadd_pd(load(rp.add(k)), _mm256_loadu_pd(xp.add(k)), acc[0])
                    };
                    k += 4;
                }
                let mut s = hsum(_mm256_add_pd(
                    _mm256_add_pd(acc[0], acc[1]),
                    _mm256_add_pd(acc[2], acc[3]),
                ));
                for j in k..n {
                    s = f64::from(row[j]).mul_add(x[j], s);
                }
                s
            }

            /// y ← y − α row, four lanes at a time.
            ///
            /// # Safety
            /// AVX2 and FMA; `y.len() >= row.len()`.
            #[target_feature(enable = "avx2,fma")]
            unsafe fn $axpy(alpha: f64, row: &[$t], y: &mut [f64]) {
                let n = row.len();
                let (rp, yp) = (row.as_ptr(), y.as_mut_ptr());
                let load = $load;
                let a = _mm256_set1_pd(alpha);
                let mut k = 0;
                while k + 4 <= n {
                    // SAFETY: k + 4 <= n <= y.len().
                    unsafe {
                        let v = _mm256_fnmadd_pd(a, load(rp.add(k)), _mm256_loadu_pd(yp.add(k)));
                        _mm256_storeu_pd(yp.add(k), v);
                    }
                    k += 4;
                }
                for j in k..n {
                    y[j] = (-alpha).mul_add(f64::from(row[j]), y[j]);
                }
            }

            /// The forward and backward sweeps, four rows at a time: a row's dot product
            /// would wait on the previous row's result (a horizontal sum and a division's
            /// latency per row), so four rows' products over the unknowns before the block
            /// run together, sharing the loads of x, and the 4×4 diagonal block is then
            /// solved in scalar code. The backward sweep likewise solves the block's
            /// diagonal part first and subtracts its four rows from the unknowns before it in
            /// one pass. The first n mod 4 rows go one by one.
            ///
            /// # Safety
            /// AVX2 and FMA.
            #[target_feature(enable = "avx2,fma")]
            pub unsafe fn $solve(f: &PackedCholesky<$t>, b: &mut [f64]) {
                let n = f.n;
                let load = $load;
                let lp = f.l.as_ptr();
                let row = |i: usize| &f.l[strict_row_start(i)..strict_row_start(i) + i];
                let head = n % 4;
                // Forward: L y = b.
                for i in 0..head {
                    let (before, rest) = b.split_at_mut(i);
                    // SAFETY: AVX2 + FMA; `before` has the row's length.
                    rest[0] = (rest[0] - unsafe { $dot(row(i), before) }) * f.inv_diag[i];
                }
                let mut i0 = head;
                while i0 < n {
                    let starts: [usize; 4] = std::array::from_fn(|r| strict_row_start(i0 + r));
                    let bp = b.as_ptr();
                    let mut acc = [_mm256_setzero_pd(); 4];
                    let mut k = 0;
                    while k + 4 <= i0 {
                        // SAFETY: k + 4 <= i0 <= each row's length, and <= b.len().
                        unsafe {
                            let x = _mm256_loadu_pd(bp.add(k));
                            for r in 0..4 {
                                acc[r] = _mm256_fmadd_pd(load(lp.add(starts[r] + k)), x, acc[r]);
                            }
                        }
                        k += 4;
                    }
                    let mut s: [f64; 4] = std::array::from_fn(|r| hsum(acc[r]));
                    for (r, s) in s.iter_mut().enumerate() {
                        let l = row(i0 + r);
                        for j in k..i0 {
                            *s = f64::from(l[j]).mul_add(b[j], *s);
                        }
                    }
                    for r in 0..4 {
                        let i = i0 + r;
                        let l = row(i);
                        let mut v = b[i] - s[r];
                        for j in i0..i {
                            v -= f64::from(l[j]) * b[j];
                        }
                        b[i] = v * f.inv_diag[i];
                    }
                    i0 += 4;
                }
                // Backward: Lᵀ x = y, blocks from the last one.
                let mut i0 = n;
                while i0 > head {
                    i0 -= 4;
                    let starts: [usize; 4] = std::array::from_fn(|r| strict_row_start(i0 + r));
                    let mut x = [0.0; 4];
                    for r in (0..4).rev() {
                        let i = i0 + r;
                        x[r] = b[i] * f.inv_diag[i];
                        b[i] = x[r];
                        let l = row(i);
                        for j in i0..i {
                            b[j] -= x[r] * f64::from(l[j]);
                        }
                    }
                    let xv: [__m256d; 4] = std::array::from_fn(|r| _mm256_set1_pd(x[r]));
                    let bp = b.as_mut_ptr();
                    let mut k = 0;
                    while k + 4 <= i0 {
                        // SAFETY: k + 4 <= i0 <= each row's length, and <= b.len().
                        unsafe {
                            let mut y = _mm256_loadu_pd(bp.add(k));
                            for r in 0..4 {
                                y = _mm256_fnmadd_pd(xv[r], load(lp.add(starts[r] + k)), y);
                            }
                            _mm256_storeu_pd(bp.add(k), y);
                        }
                        k += 4;
                    }
                    for j in k..i0 {
                        for r in 0..4 {
                            b[j] = (-x[r]).mul_add(f64::from(row(i0 + r)[j]), b[j]);
                        }
                    }
                }
                for i in (0..head).rev() {
                    let (before, rest) = b.split_at_mut(i);
                    let x = rest[0] * f.inv_diag[i];
                    rest[0] = x;
                    // SAFETY: AVX2 + FMA; `before` has the row's length.
                    unsafe { $axpy(x, row(i), before) };
                }
            }
        };
    }

    kernels!(
        f64,
        solve_f64,
        dot_f64,
        axpy_f64,
        // SAFETY: callers read four entries inside the row.
        |p: *const f64| unsafe { _mm256_loadu_pd(p) }
    );
    kernels!(
        f32,
        solve_f32,
        dot_f32,
        axpy_f32,
        // SAFETY: callers read four entries inside the row; f32 → f64 is exact.
        |p: *const f32| unsafe { _mm256_cvtps_pd(_mm_loadu_ps(p)) }
    );
}

impl Cholesky {
    /// Heap bytes of the dense factor.
    pub fn heap_bytes(&self) -> usize {
        crate::memory::vec_bytes(&self.l) + self.packed.as_ref().map_or(0, |(f, _)| f.heap_bytes())
    }
}
