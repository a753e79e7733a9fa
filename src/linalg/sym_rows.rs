//! Full rows of a symmetric block matrix read from its upper triangle alone.
//!
//! The multigrid build reads A by rows (the rigid deflation's stiff links and W = A Z, the
//! inclusions' blocks, the smoothed prolongator A P₀, the Galerkin product, the diagonal).
//! Kept as a full block CSR next to the upper triangle the products use, A costs ~1.7× the
//! triangle's bytes (3D, l = 0.02: 1.49 GB of 5.39 GB at the peak, docs/solver.md). A
//! [`SymmetricRows`] view gives the same rows from the triangle: row i is its lower blocks
//! A_ij = A_jiᵀ (j < i, found through a [`LowerIndex`] of 8 bytes per block against the
//! 72 of a 3×3 block) followed by the stored diagonal and upper blocks.
//!
//! The consumers are written once, generic over [`BlockRows`], which both the full
//! [`BlockCsr`] and the view implement: the same code, so with a full A the results are the
//! bits they were, and with the view they differ only where A's lower blocks differ from the
//! transposes of its upper ones (round-off: the assembly fills each row on its own).

use super::block_csr::{Block, BlockCsr};
use super::block_ops::transpose_block;
use super::sym_csr::SymmetricBlockCsr;

/// A square block matrix read by rows, columns increasing within a row.
pub trait BlockRows<const D: usize>: Sync {
    /// Block rows.
    fn rows(&self) -> usize;
    /// Block columns: the rows, but a block CSR need not be square (the ranks' owned rows
    /// of A have the local set's columns, owned and ghost).
    fn cols(&self) -> usize {
        self.rows()
    }
    /// Blocks of the full matrix (both triangles and the diagonal).
    fn full_block_count(&self) -> usize;
    /// Calls `f(j, A_ij)` for every stored block of row i, in increasing column j.
    fn for_each_block(&self, i: usize, f: impl FnMut(u32, &Block<D>));
    /// A_ii, if stored.
    fn diagonal_block(&self, i: usize) -> Option<&Block<D>>;
    /// y ← A x (scalar vectors of length rows · D).
    fn product(&self, x: &[f64], y: &mut [f64]);

    /// Scalar rows (rows · D).
    fn scalar_rows(&self) -> usize {
        self.rows() * D
    }

    /// The scalar diagonal (length rows · D; 0 where a row has no diagonal block).
    fn scalar_diagonal(&self, out: &mut Vec<f64>) {
        out.clear();
        out.resize(self.rows() * D, 0.0);
        for i in 0..self.rows() {
            if let Some(b) = self.diagonal_block(i) {
                for r in 0..D {
                    out[i * D + r] = b[r][r];
                }
            }
        }
    }
}

impl<const D: usize> BlockRows<D> for BlockCsr<D> {
    fn rows(&self) -> usize {
        self.n
    }
    fn cols(&self) -> usize {
        self.ncols
    }
    fn full_block_count(&self) -> usize {
        self.block_count()
    }
    #[inline]
    fn for_each_block(&self, i: usize, mut f: impl FnMut(u32, &Block<D>)) {
        let range = self.row_ptr[i]..self.row_ptr[i + 1];
        for (&j, b) in self.col[range.clone()].iter().zip(&self.val[range]) {
            f(j, b);
        }
    }
    fn diagonal_block(&self, i: usize) -> Option<&Block<D>> {
        self.find(i, i).map(|k| &self.val[k])
    }
    fn product(&self, x: &[f64], y: &mut [f64]) {
        self.spmv(x, y)
    }
}

/// Where the lower blocks of each row of an upper triangle are: row i's are
/// `ptr[i]..ptr[i + 1]`, block t being A_{col[t], i}, stored at `pos[t]` of the triangle
/// (the transpose of its pattern, columns increasing). Rebuilt whenever the triangle is.
#[derive(Debug, Clone, Default)]
pub struct LowerIndex {
    n: usize,
    /// Blocks of the triangle it was built for (a cheap check that it still matches).
    upper_blocks: usize,
    ptr: Vec<usize>,
    col: Vec<u32>,
    pos: Vec<u32>,
}

impl LowerIndex {
    /// The index of `upper`'s strictly upper blocks seen from their columns, reusing this
    /// one's storage. A counting sort over the rows in increasing order, so each row's lower
    /// blocks come out in increasing column.
    pub fn assign<const D: usize>(&mut self, upper: &SymmetricBlockCsr<D>) {
        let (n, row_ptr, col) = (upper.rows(), upper.row_ptr(), upper.col());
        assert!(
            u32::try_from(col.len()).is_ok(),
            "over 2^32 blocks in the triangle"
        );
        self.ptr.clear();
        self.ptr.resize(n + 1, 0);
        for i in 0..n {
            for &j in &col[row_ptr[i]..row_ptr[i + 1]] {
                if j as usize != i {
                    self.ptr[j as usize + 1] += 1;
                }
            }
        }
        for i in 0..n {
            self.ptr[i + 1] += self.ptr[i];
        }
        let total = self.ptr[n];
        self.col.clear();
        self.col.resize(total, 0);
        self.pos.clear();
        self.pos.resize(total, 0);
        // `next[j]`: the next free slot of row j (the row starts, advanced while filling).
        let mut next = self.ptr[..n].to_vec();
        for i in 0..n {
            for (k, &j) in col.iter().enumerate().take(row_ptr[i + 1]).skip(row_ptr[i]) {
                let j = j as usize;
                if j != i {
                    let t = next[j];
                    next[j] += 1;
                    self.col[t] = i as u32;
                    self.pos[t] = k as u32;
                }
            }
        }
        self.n = n;
        self.upper_blocks = col.len();
    }

    /// Heap bytes of the row starts, columns and positions.
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        b(&self.ptr) + b(&self.col) + b(&self.pos)
    }
}

/// The full rows of the symmetric matrix whose upper triangle is `upper` (see the module doc).
#[derive(Debug, Clone, Copy)]
pub struct SymmetricRows<'a, const D: usize> {
    upper: &'a SymmetricBlockCsr<D>,
    lower: &'a LowerIndex,
}

impl<'a, const D: usize> SymmetricRows<'a, D> {
    /// The view of `upper` through `lower`, which must have been built from it
    /// ([`LowerIndex::assign`]; checked on the sizes).
    pub fn new(upper: &'a SymmetricBlockCsr<D>, lower: &'a LowerIndex) -> Self {
        assert!(
            lower.n == upper.rows() && lower.upper_blocks == upper.block_count(),
            "the lower index was built for another triangle"
        );
        Self { upper, lower }
    }

    /// The stored triangle.
    pub fn upper(&self) -> &'a SymmetricBlockCsr<D> {
        self.upper
    }
}

impl<const D: usize> BlockRows<D> for SymmetricRows<'_, D> {
    fn rows(&self) -> usize {
        self.upper.rows()
    }
    fn full_block_count(&self) -> usize {
        self.upper.block_count() + self.lower.col.len()
    }
    #[inline]
    fn for_each_block(&self, i: usize, mut f: impl FnMut(u32, &Block<D>)) {
        let (lower, val) = (self.lower, self.upper.val());
        for t in lower.ptr[i]..lower.ptr[i + 1] {
            f(lower.col[t], &transpose_block(&val[lower.pos[t] as usize]));
        }
        let row_ptr = self.upper.row_ptr();
        let range = row_ptr[i]..row_ptr[i + 1];
        for (&j, b) in self.upper.col()[range.clone()].iter().zip(&val[range]) {
            f(j, b);
        }
    }
    fn diagonal_block(&self, i: usize) -> Option<&Block<D>> {
        let k = self.upper.row_ptr()[i];
        let stored = k < self.upper.row_ptr()[i + 1] && self.upper.col()[k] as usize == i;
        stored.then(|| &self.upper.val()[k])
    }
    fn product(&self, x: &[f64], y: &mut [f64]) {
        self.upper.spmv(x, y)
    }
}

/// The whole symmetric matrix of an upper block triangle, as a block CSR: each row's blocks
/// left of the diagonal are the transposed blocks above it in its column (for the code that
/// needs full rows of a matrix held, or received, as its triangle).
pub fn expand_upper<const D: usize>(upper: &SymmetricBlockCsr<D>) -> BlockCsr<D> {
    let mut lower = LowerIndex::default();
    lower.assign(upper);
    to_block_csr(&SymmetricRows::new(upper, &lower))
}

/// The full block CSR of the view's matrix (for tests and diagnostics: the full A that the
/// upper-only path never holds).
pub fn to_block_csr<const D: usize>(a: &impl BlockRows<D>) -> BlockCsr<D> {
    let n = a.rows();
    let mut out = BlockCsr {
        n,
        ncols: n,
        row_ptr: Vec::with_capacity(n + 1),
        col: Vec::new(),
        val: Vec::new(),
    };
    out.row_ptr.push(0);
    for i in 0..n {
        a.for_each_block(i, |j, b| {
            out.col.push(j);
            out.val.push(*b);
        });
        out.row_ptr.push(out.col.len());
    }
    out
}
