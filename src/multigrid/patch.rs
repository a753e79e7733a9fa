//! The overlapping vertex-patch smoother (additive Schwarz) for the particle level.
//!
//! A patch is the set of fluid particles in the 2^d background cells around one cell vertex
//! (~50 particles, ~100 unknowns in 2D). Each patch's block of A is factored once per step
//! (dense Cholesky in f64, patches in parallel) and its factor stored in single precision,
//! packed by rows ([`PackedCholesky`]): the solves stream half the bytes and run in AVX2 where
//! the CPU has it. One smoothing step is x ← x + ω Σ_p R_pᵀ (L̂_p L̂_pᵀ)⁻¹ R_p (b − A x), with
//! L̂_p the rounded factor: symmetric positive definite as with exact factors, so the cycle
//! stays SPD. It removes the locally divergence-free error that point smoothers leave
//! (docs/solver.md): the grad-div term's near-kernel is resolved inside each patch.

use crate::linalg::block_csr::Block;
use crate::linalg::dense::{
    packed_row_start, NotPositiveDefinite, PackedCholesky, TriangularKernel,
};
use crate::linalg::sparse_cholesky::{LayoutChoice, SparseCholesky, SparseFactorError};
use crate::linalg::{ops, BlockRows, LinearOperator};
use rayon::prelude::*;
use std::collections::HashMap;

/// A patch's dense factor: single-precision entries (the solve streams half the bytes of
/// f64, and it is most of a cycle's time), f64 arithmetic.
pub type PatchFactor = PackedCholesky<f32>;

/// One patch's exact solve: dense (packed f32) for the small patches, sparse (factored in
/// f64 with a fill-reducing ordering, stored in f32) for the blocks over the dense limit of
/// [`PatchSmoother::from_patches`] (the inclusions' blocks, whose dense factor would cost
/// O(n³) and n²/2 entries).
#[derive(Debug, Clone)]
pub enum BlockFactor {
    Dense(PatchFactor),
    Sparse(SparseCholesky),
}

impl BlockFactor {
    fn solve_in_place(&self, kernel: TriangularKernel, b: &mut [f64]) {
        match self {
            BlockFactor::Dense(f) => f.solve_in_place(kernel, b),
            BlockFactor::Sparse(f) => f.solve_in_place_with(kernel, b),
        }
    }

    pub fn is_sparse(&self) -> bool {
        matches!(self, BlockFactor::Sparse(_))
    }

    pub fn heap_bytes(&self) -> usize {
        match self {
            BlockFactor::Dense(f) => f.heap_bytes(),
            BlockFactor::Sparse(f) => f.heap_bytes(),
        }
    }
}

#[derive(Debug, Clone)]
pub struct PatchSmoother {
    /// Rows (block rows) of each patch, sorted: `rows[start[p]..start[p + 1]]`.
    start: Vec<usize>,
    rows: Vec<u32>,
    /// The same rows in the numbering of the build they are kept from (the hierarchy's
    /// build, `rebuild_interval`): what [`Self::reindex`] maps to the current rows.
    build_rows: Vec<u32>,
    factors: Vec<BlockFactor>,
    kernel: TriangularKernel,
    /// For each block row, the positions in the patch-local vector (`rows` index) where its
    /// patch solutions are found: `row_slots[row_start[i]..row_start[i + 1]]`.
    row_start: Vec<usize>,
    row_slots: Vec<u32>,
    pub omega: f64,
    /// The patches given to [`Self::from_patches`] whose sparse factor could not be made
    /// for lack of resources: left out of the smoother (see there).
    pub unfactored: Vec<UnfactoredPatch>,
}

/// A patch left without a factor, and why (what the run's warning names).
#[derive(Debug, Clone, PartialEq)]
pub struct UnfactoredPatch {
    /// Its block rows: how many, and the first and last (the numbering of the build).
    pub rows: usize,
    pub first_row: u32,
    pub last_row: u32,
    /// faer's or the allocator's reason ([`SparseFactorError::Resources`]).
    pub reason: String,
}

/// Scratch of one patch-smoother application: patch-local solutions, residual, correction.
#[derive(Debug, Clone, Default)]
pub struct PatchWork {
    local: Vec<f64>,
    r: Vec<f64>,
    z: Vec<f64>,
}

impl PatchSmoother {
    pub fn patch_count(&self) -> usize {
        self.factors.len()
    }

    /// Patches with a sparse factor.
    pub fn sparse_count(&self) -> usize {
        self.factors.iter().filter(|f| f.is_sparse()).count()
    }

    /// Patch p's factor.
    pub fn factor(&self, p: usize) -> &BlockFactor {
        &self.factors[p]
    }

    /// Rows over all patches (a row in several patches counts in each).
    pub fn row_count(&self) -> usize {
        self.rows.len()
    }

    /// The triangular-solve kernel (the fastest available is chosen at the build; the
    /// portable one is there for CPUs without AVX2 and to check the other against).
    pub fn set_kernel(&mut self, kernel: TriangularKernel) {
        assert!(
            kernel.is_available(),
            "{kernel:?} is not available on this CPU"
        );
        self.kernel = kernel;
    }

    /// Builds and factors the patches of `a`, whose row i lies in cell `cells[i]`.
    /// `damping` None: ω from a power-iteration estimate of λ_max(M⁻¹A) (ω = 1/λ_max); a kept
    /// hierarchy's refresh passes the ω of its build.
    pub fn new<const D: usize>(
        a: &impl BlockRows<D>,
        cells: &[[u32; D]],
        damping: Option<f64>,
        spectral_iterations: usize,
    ) -> Result<Self, NotPositiveDefinite> {
        // Rows of each non-empty cell.
        let mut cell_index: HashMap<[u32; D], usize> = HashMap::new();
        let mut cell_rows: Vec<Vec<u32>> = Vec::new();
        for (i, c) in cells.iter().enumerate() {
            let k = *cell_index.entry(*c).or_insert_with(|| {
                cell_rows.push(Vec::new());
                cell_rows.len() - 1
            });
            cell_rows[k].push(i as u32);
        }
        // Vertices: corners c + δ (δ ∈ {0,1}^D) of non-empty cells, in a fixed order.
        let corners = 1usize << D;
        let mut vertices: Vec<[u32; D]> = Vec::with_capacity(cell_rows.len() * corners);
        for c in cell_index.keys() {
            for m in 0..corners {
                vertices.push(std::array::from_fn(|k| c[k] + ((m >> k) & 1) as u32));
            }
        }
        vertices.sort_unstable_by_key(|v| std::array::from_fn::<u32, D, _>(|k| v[D - 1 - k]));
        vertices.dedup();

        let mut start = vec![0usize];
        let mut rows: Vec<u32> = Vec::new();
        for v in &vertices {
            let before = rows.len();
            for m in 0..corners {
                let mut c = *v;
                let mut inside = true;
                for (k, ck) in c.iter_mut().enumerate() {
                    let d = ((m >> k) & 1) as u32;
                    if *ck < d {
                        inside = false;
                    } else {
                        *ck -= d;
                    }
                }
                if inside {
                    if let Some(&ci) = cell_index.get(&c) {
                        rows.extend_from_slice(&cell_rows[ci]);
                    }
                }
            }
            rows[before..].sort_unstable();
            start.push(rows.len());
        }
        Self::from_patches(a, start, rows, damping, spectral_iterations, usize::MAX)
    }

    /// The smoother of given patches: patch p holds the block rows
    /// `rows[start[p]..start[p + 1]]`, increasing (any row sets, overlapping or not: the
    /// vertex patches of [`Self::new`], or the inclusions' blocks of
    /// `multigrid.inclusion_blocks`). `damping` as in [`Self::new`]. A patch of more than
    /// `dense_rows` block rows gets a sparse factor ([`BlockFactor::Sparse`]), the others a
    /// dense one. Each factor is made by one thread (patches in parallel), so the factors
    /// are the same bits for any thread count.
    ///
    /// A sparse factor that cannot be made for lack of resources (faer's symbolic analysis
    /// overflowing or out of memory, the values not allocatable, or over
    /// `max_sparse_bytes` at the numeric factorisation's peak) leaves its patch out: the
    /// smoother is the block Jacobi step over the other patches (still SPD: its rows are
    /// then the point smoother's alone), and the patch is listed in
    /// [`Self::unfactored`] for the run to warn about. Why not fail the solve: the other
    /// blocks still do their work (a group without a block costs iterations, not
    /// correctness: 96 instead of 23 at l = 0.02 with 19 of 27 inclusions unblocked,
    /// docs/solver.md), and the alternatives (Jacobi-CG for the step, or exit 3) lose far
    /// more. A non-positive pivot stays an error (`NotPositiveDefinite`, the caller's
    /// fallback), as for the dense factors.
    pub fn from_patches<const D: usize>(
        a: &impl BlockRows<D>,
        start: Vec<usize>,
        rows: Vec<u32>,
        damping: Option<f64>,
        spectral_iterations: usize,
        dense_rows: usize,
    ) -> Result<Self, NotPositiveDefinite> {
        Self::from_patches_within(
            a,
            start,
            rows,
            damping,
            spectral_iterations,
            dense_rows,
            usize::MAX,
        )
    }

    /// [`Self::from_patches`] with a byte limit per sparse factor (its f64 values and
    /// faer's workspace at the numeric factorisation): how a test forces the
    /// lack-of-resources path.
    pub fn from_patches_within<const D: usize>(
        a: &impl BlockRows<D>,
        start: Vec<usize>,
        rows: Vec<u32>,
        damping: Option<f64>,
        spectral_iterations: usize,
        dense_rows: usize,
        max_sparse_bytes: usize,
    ) -> Result<Self, NotPositiveDefinite> {
        let n_patches = start.len() - 1;
        // The large (sparse) patches first: they take the longest, and rayon's work
        // stealing then spreads the small ones around them.
        let mut order: Vec<usize> = (0..n_patches).collect();
        order.sort_by_key(|&p| std::cmp::Reverse(start[p + 1] - start[p]));
        type Made = Result<Result<BlockFactor, String>, NotPositiveDefinite>;
        let mut factors: Vec<(usize, Made)> = order
            .into_par_iter()
            .map(|p| {
                let pr = &rows[start[p]..start[p + 1]];
                if pr.len() > dense_rows {
                    let made = match sparse_factor(a, pr, max_sparse_bytes) {
                        Ok(f) => Ok(Ok(BlockFactor::Sparse(f))),
                        Err(SparseFactorError::Resources { reason }) => Ok(Err(reason)),
                        Err(SparseFactorError::NotPositiveDefinite { index }) => {
                            Err(NotPositiveDefinite {
                                index,
                                pivot: f64::NAN,
                            })
                        }
                    };
                    return (p, made);
                }
                let n = pr.len() * D;
                // The lower triangle of A_p, packed by rows: block (li, lj) with lj ≤ li.
                let mut m = vec![0.0; packed_row_start(n)];
                for (li, &i) in pr.iter().enumerate() {
                    a.for_each_block(i as usize, |j, b| {
                        if let Ok(lj) = pr[..=li].binary_search(&j) {
                            for r in 0..D {
                                let row = li * D + r;
                                for c in 0..D {
                                    let col = lj * D + c;
                                    if col <= row {
                                        m[packed_row_start(row) + col] = b[r][c];
                                    }
                                }
                            }
                        }
                    });
                }
                (
                    p,
                    PatchFactor::factor(&mut m, n).map(|f| Ok(BlockFactor::Dense(f))),
                )
            })
            .collect();
        factors.sort_unstable_by_key(|f| f.0);
        // The patches with a factor, in order; the others listed.
        let (mut kept_start, mut kept_rows) = (vec![0usize], Vec::with_capacity(rows.len()));
        let mut kept_factors = Vec::with_capacity(n_patches);
        let mut unfactored = Vec::new();
        for (p, made) in factors {
            let pr = &rows[start[p]..start[p + 1]];
            match made? {
                Ok(f) => {
                    kept_factors.push(f);
                    kept_rows.extend_from_slice(pr);
                    kept_start.push(kept_rows.len());
                }
                Err(reason) => unfactored.push(UnfactoredPatch {
                    rows: pr.len(),
                    first_row: pr[0],
                    last_row: pr[pr.len() - 1],
                    reason,
                }),
            }
        }
        let (start, rows, factors) = (kept_start, kept_rows, kept_factors);

        let (row_start, row_slots) = row_slots(a.rows(), &rows);
        let mut s = Self {
            start,
            build_rows: rows.clone(),
            rows,
            factors,
            kernel: TriangularKernel::best(),
            row_start,
            row_slots,
            omega: 1.0,
            unfactored,
        };
        s.omega = match damping {
            Some(w) => w,
            None if s.factors.is_empty() => 1.0,
            None => 1.0 / s.estimate_lambda_max(a, spectral_iterations),
        };
        Ok(s)
    }

    /// Frees the factors (and the patch lists) of a smoother about to be replaced: what
    /// is left smooths nothing (no patches). ω is kept.
    pub fn release_factors(&mut self) {
        self.start = vec![0];
        self.rows = Vec::new();
        self.build_rows = Vec::new();
        self.factors = Vec::new();
        self.row_start = Vec::new();
        self.row_slots = Vec::new();
    }

    /// Numbers the rows as in the build of a kept hierarchy (`build_row[i]`: the row that
    /// current row i had then), for blocks factored after that build: what [`Self::reindex`]
    /// starts from.
    pub fn number_as_built(&mut self, build_row: &[u32]) {
        for (b, &i) in self.build_rows.iter_mut().zip(&self.rows) {
            *b = build_row[i as usize];
        }
    }

    /// Keeps the factors (and ω) for the same particles in a new row order (`build_row[i]`:
    /// the row that current row i had at the build, a permutation): each patch holds the
    /// same particles, its factor is that of the build's matrix. Why this is still a sound
    /// smoother for the current A: M = blockdiag(L̂_p L̂_pᵀ) stays symmetric positive
    /// definite whatever A now is, so x ← x + ω M⁻¹ (b − A x) is symmetric, and it reduces
    /// the A-norm of the error as long as ω λ_max(M⁻¹A) < 2. That is not automatic: A may
    /// drift past it (the caller checks with [`Self::estimate_lambda_max`], see
    /// `super::hierarchy::KEPT_BLOCKS_LIMIT`).
    /// The patches' rows are no longer increasing (a patch's order is its factor's).
    pub fn reindex(&mut self, build_row: &[u32]) {
        let n = build_row.len();
        let mut current = vec![u32::MAX; n];
        for (i, &b) in build_row.iter().enumerate() {
            current[b as usize] = i as u32;
        }
        for (r, &b) in self.rows.iter_mut().zip(&self.build_rows) {
            *r = current[b as usize];
            assert!(*r != u32::MAX, "build row {b} has no current row");
        }
        (self.row_start, self.row_slots) = row_slots(n, &self.rows);
    }

    /// The rows of patch p (in its factor's order).
    pub fn patch_rows(&self, p: usize) -> &[u32] {
        &self.rows[self.start[p]..self.start[p + 1]]
    }

    /// An estimate of λ_max(M⁻¹A) for the current `a` (power iteration, `iterations` steps
    /// from a fixed pseudo-random vector): ω λ_max < 2 is what keeps a reused smoother
    /// convergent ([`Self::reindex`]).
    pub fn estimate_lambda_max<const D: usize>(
        &self,
        a: &impl BlockRows<D>,
        iterations: usize,
    ) -> f64 {
        self.power::<D, _>(
            |x, y| a.product(x, y),
            cold_start(a.scalar_rows()),
            iterations,
        )
    }

    /// The check of kept factors: [`Self::estimate_lambda_max`] with the products by `op`,
    /// any storage of the current A (the solve's upper block triangle, ~1.6× faster than
    /// `BlockCsr`'s full rows: the same A, so the same estimate up to the products'
    /// round-off). The start is the same fixed pseudo-random vector, not the last check's
    /// iterate: started from that, 5 iterations tracked λ_max well while A drifted slowly
    /// but lagged one step behind a new dominant direction (measured: 2.33 against the cold
    /// start's 3.48, so a smoother the cold check refactors was kept; docs/solver.md
    /// "Session 13"), and a check must not lag.
    pub fn check_lambda_max<const D: usize>(
        &self,
        op: &dyn LinearOperator,
        iterations: usize,
    ) -> f64 {
        self.power::<D, _>(|x, y| op.apply(x, y), cold_start(op.size()), iterations)
    }

    /// [`Self::check_lambda_max`] with the products after the first on the blocks' rows
    /// only: A_bb, the principal submatrix of `a` on the rows of the blocks (every patch's
    /// rows, the set S). Why that is the same iteration: M⁻¹ = R_Sᵀ M_b⁻¹ R_S reads a vector
    /// on S only and is zero off S, so after the first step v is zero off S; then (A v) on
    /// S is A_bb v_S, and the Rayleigh quotient (A v, M⁻¹A v) / (A v, v) only sums over S
    /// (its other terms are products with zeros). The nonzero eigenvalues of M⁻¹A are those
    /// of M_b⁻¹A_bb. The first product (from the cold start, nonzero everywhere) is `op`'s,
    /// so the estimate is the full check's up to the products' round-off.
    ///
    /// A_bb v_S is `a`'s own product of v (zero off S) with the rows off S set to zero,
    /// [`masked_product`]: no copy of A_bb (until session 14 it was copied into a triangle
    /// of its own for each check, 0.33 GB at l = 0.02, the peak of a reuse step). The sums
    /// are formed in the order of `a`'s product, not of the copy's, so the estimate is the
    /// copy's to round-off. `a` must be the A that `op` multiplies by (or the f64 values
    /// whose f32 rounding `op` reads).
    pub fn check_lambda_max_on_blocks<const D: usize>(
        &self,
        a: &impl BlockRows<D>,
        op: &dyn LinearOperator,
        iterations: usize,
    ) -> f64 {
        assert_eq!(op.size(), a.scalar_rows(), "op is an operator of a's size");
        if self.rows.is_empty() || iterations <= 1 {
            return self.check_lambda_max::<D>(op, iterations);
        }
        let mut in_blocks = vec![false; a.rows()];
        for &i in &self.rows {
            in_blocks[i as usize] = true;
        }
        let mut first = true;
        let product = |x: &[f64], y: &mut [f64]| {
            if std::mem::take(&mut first) {
                op.apply(x, y);
            } else {
                masked_product(a, &in_blocks, x, y);
            }
        };
        self.power::<D, _>(product, cold_start(op.size()), iterations)
    }

    /// z = M⁻¹ r = Σ_p R_pᵀ A_p⁻¹ R_p r.
    fn apply_inverse<const D: usize>(&self, r: &[f64], z: &mut [f64], local: &mut Vec<f64>) {
        local.resize(self.rows.len() * D, 0.0);
        let start = &self.start;
        let rows = &self.rows;
        let factors = &self.factors;
        let kernel = self.kernel;
        // Each patch writes its own part of the local vector; the parts are handed out by
        // recursive halving (no per-application allocation of slice handles).
        let solve_patch = |p: usize, loc: &mut [f64]| {
            for (li, &i) in rows[start[p]..start[p + 1]].iter().enumerate() {
                let i = i as usize;
                loc[li * D..li * D + D].copy_from_slice(&r[i * D..i * D + D]);
            }
            factors[p].solve_in_place(kernel, loc);
        };
        split_patches(
            0,
            factors.len(),
            local.as_mut_slice(),
            &|p| start[p] * D,
            &solve_patch,
        );
        let local = &*local;
        let row_start = &self.row_start;
        let row_slots = &self.row_slots;
        z.par_chunks_mut(D).enumerate().for_each(|(i, zi)| {
            zi.fill(0.0);
            for &slot in &row_slots[row_start[i]..row_start[i + 1]] {
                let s = slot as usize * D;
                for c in 0..D {
                    zi[c] += local[s + c];
                }
            }
        });
    }

    /// λ_max(M⁻¹A) by power iteration with the A-inner-product Rayleigh quotient, from
    /// `v` (`product`: y = A x).
    fn power<const D: usize, F: FnMut(&[f64], &mut [f64])>(
        &self,
        mut product: F,
        mut v: Vec<f64>,
        iterations: usize,
    ) -> f64 {
        let mut local = Vec::new();
        let n = v.len();
        let mut av = vec![0.0; n];
        let mut tv = vec![0.0; n];
        let mut lambda = 1.0;
        for _ in 0..iterations.max(1) {
            product(&v, &mut av);
            self.apply_inverse::<D>(&av, &mut tv, &mut local);
            let num = ops::dot(&av, &tv);
            let den = ops::dot(&av, &v);
            if den > 0.0 {
                lambda = num / den;
            }
            let norm = ops::norm(&tv);
            if norm == 0.0 || !norm.is_finite() {
                break;
            }
            for (vi, ti) in v.iter_mut().zip(&tv) {
                *vi = ti / norm;
            }
        }
        lambda
    }

    /// x ← x + ω M⁻¹ (b − A x); `x_is_zero` skips the residual's SpMV.
    pub fn apply<const D: usize>(
        &self,
        a: &dyn LinearOperator,
        b: &[f64],
        x: &mut [f64],
        x_is_zero: bool,
        w: &mut PatchWork,
    ) {
        let PatchWork { local, r, z } = w;
        r.resize(b.len(), 0.0);
        z.resize(b.len(), 0.0);
        if x_is_zero {
            r.copy_from_slice(b);
        } else {
            a.apply(x, r);
            ops::residual_from_product(b, r);
        }
        self.apply_inverse::<D>(r, z, local);
        ops::axpy(self.omega, z, x);
    }
}

/// The power iteration's fixed pseudo-random start (the same vector every time: the
/// estimate, and so ω, does not depend on anything but A and the factors).
fn cold_start(n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| {
            let h = (i as u64 + 7).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            ((h >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        })
        .collect()
}

/// y = A_SS x on the rows S (`inside[i]`), zero off them, for an x that is zero off S:
/// `a`'s product of x with the rows off S then zeroed (the columns off S multiply zeros, so
/// they add nothing). What [`PatchSmoother::check_lambda_max_on_blocks`] multiplies with.
pub fn masked_product<const D: usize>(
    a: &impl BlockRows<D>,
    inside: &[bool],
    x: &[f64],
    y: &mut [f64],
) {
    debug_assert!(x
        .chunks_exact(D)
        .zip(inside)
        .all(|(xi, &s)| s || xi.iter().all(|&v| v == 0.0)));
    a.product(x, y);
    for (yi, &s) in y.chunks_exact_mut(D).zip(inside) {
        if !s {
            yi.fill(0.0);
        }
    }
}

/// The sparse factor of A's block on the block rows `pr` (increasing): the lower triangle,
/// block (li, lj) with lj ≤ li expanded to scalars, as the dense patch reads it; refused
/// over `max_bytes` ([`SparseCholesky::factor_within`]).
fn sparse_factor<const D: usize>(
    a: &impl BlockRows<D>,
    pr: &[u32],
    max_bytes: usize,
) -> Result<SparseCholesky, SparseFactorError> {
    let n = pr.len() * D;
    let mut row_ptr: Vec<u32> = Vec::with_capacity(n + 1);
    row_ptr.push(0);
    let (mut cols, mut values) = (Vec::new(), Vec::new());
    // The row's blocks inside the patch with their patch positions (copies: a row read
    // from an upper triangle forms its lower blocks as it goes).
    let mut linked: Vec<(Block<D>, usize)> = Vec::new();
    for (li, &i) in pr.iter().enumerate() {
        // A's columns are increasing in each row, and so are their patch positions.
        linked.clear();
        a.for_each_block(i as usize, |j, b| {
            if let Ok(lj) = pr[..=li].binary_search(&j) {
                linked.push((*b, lj));
            }
        });
        for r in 0..D {
            let row = li * D + r;
            for (b, lj) in &linked {
                for c in 0..D {
                    let col = lj * D + c;
                    if col <= row {
                        cols.push(col as u32);
                        values.push(b[r][c]);
                    }
                }
            }
            let entries = u32::try_from(cols.len()).map_err(|_| SparseFactorError::Resources {
                reason: format!(
                    "a block of {} rows has over 2³² entries in its lower triangle",
                    pr.len()
                ),
            })?;
            row_ptr.push(entries);
        }
    }
    SparseCholesky::factor_within(n, &row_ptr, &cols, &values, max_bytes, LayoutChoice::Auto)
}

/// For each of `n` block rows, the positions in `rows` (the patch-local vector) where its
/// patch solutions are found: `(row_start, row_slots)`, row i's in
/// `row_slots[row_start[i]..row_start[i + 1]]`, increasing.
fn row_slots(n: usize, rows: &[u32]) -> (Vec<usize>, Vec<u32>) {
    let mut counts = vec![0usize; n + 1];
    for &i in rows {
        counts[i as usize + 1] += 1;
    }
    for i in 0..n {
        counts[i + 1] += counts[i];
    }
    let row_start = counts.clone();
    let mut next = counts;
    let mut row_slots = vec![0u32; rows.len()];
    for (slot, &i) in rows.iter().enumerate() {
        row_slots[next[i as usize]] = slot as u32;
        next[i as usize] += 1;
    }
    (row_start, row_slots)
}

/// Runs `f(p, part)` for patches lo..hi, where `part` is patch p's slice of `local` (which
/// starts at patch lo's offset; `offset(p)` is patch p's start in the full vector). Halves
/// the patch range in parallel down to a few patches per task.
fn split_patches<F, O>(lo: usize, hi: usize, local: &mut [f64], offset: &O, f: &F)
where
    F: Fn(usize, &mut [f64]) + Sync,
    O: Fn(usize) -> usize + Sync,
{
    const PATCHES_PER_TASK: usize = 16;
    if hi - lo <= PATCHES_PER_TASK {
        let mut rest = local;
        for p in lo..hi {
            let (head, tail) = rest.split_at_mut(offset(p + 1) - offset(p));
            f(p, head);
            rest = tail;
        }
        return;
    }
    let mid = lo + (hi - lo) / 2;
    let (left, right) = local.split_at_mut(offset(mid) - offset(lo));
    rayon::join(
        || split_patches(lo, mid, left, offset, f),
        || split_patches(mid, hi, right, offset, f),
    );
}

impl PatchSmoother {
    /// Heap bytes of the patch lists and their dense factors.
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        let factors: usize = self.factors.iter().map(BlockFactor::heap_bytes).sum();
        b(&self.start)
            + b(&self.rows)
            + b(&self.build_rows)
            + b(&self.factors)
            + factors
            + b(&self.row_start)
            + b(&self.row_slots)
    }
}

impl PatchWork {
    /// Heap bytes of the work vectors.
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        b(&self.local) + b(&self.r) + b(&self.z)
    }
}
