//! Products and transposes of block CSR matrices, for the Galerkin coarse operators
//! A_c = Pᵀ A P of the multigrid. Rows are computed independently with a dense column map,
//! in a fixed order, so results are deterministic and the cost is O(flops).

use super::block_csr::{Block, BlockCsr};
use super::sym_rows::BlockRows;
use rayon::prelude::*;

/// Bᵀ, with every block transposed.
pub fn transpose<const D: usize>(a: &BlockCsr<D>) -> BlockCsr<D> {
    let mut out = BlockCsr::default();
    transpose_into(a, &mut out);
    out
}

/// out = Aᵀ, reusing out's storage (the kept hierarchy re-forms Pᵀ every step).
pub fn transpose_into<const D: usize>(a: &BlockCsr<D>, out: &mut BlockCsr<D>) {
    out.n = a.ncols;
    out.ncols = a.n;
    // Row pointers of Aᵀ from the column counts of A; `out.row_ptr[c]` then serves as the
    // next free slot of row c while filling, and is shifted back afterwards.
    out.row_ptr.clear();
    out.row_ptr.resize(a.ncols + 1, 0);
    for &c in &a.col {
        out.row_ptr[c as usize + 1] += 1;
    }
    for c in 0..a.ncols {
        out.row_ptr[c + 1] += out.row_ptr[c];
    }
    out.col.clear();
    out.col.resize(a.col.len(), 0);
    out.val.clear();
    out.val.resize(a.col.len(), [[0.0; D]; D]);
    // Rows of A in increasing order, so the columns of each row of Aᵀ come out sorted.
    for i in 0..a.n {
        for k in a.row_ptr[i]..a.row_ptr[i + 1] {
            let c = a.col[k] as usize;
            let slot = out.row_ptr[c];
            out.row_ptr[c] += 1;
            out.col[slot] = i as u32;
            out.val[slot] = transpose_block(&a.val[k]);
        }
    }
    // Each row_ptr[c] now holds the end of row c, i.e. the start of row c + 1.
    for c in (1..=a.ncols).rev() {
        out.row_ptr[c] = out.row_ptr[c - 1];
    }
    out.row_ptr[0] = 0;
}

#[inline]
pub fn transpose_block<const D: usize>(b: &Block<D>) -> Block<D> {
    std::array::from_fn(|r| std::array::from_fn(|c| b[c][r]))
}

#[inline]
fn mul_add<const D: usize>(acc: &mut Block<D>, a: &Block<D>, b: &Block<D>) {
    for r in 0..D {
        for k in 0..D {
            let ark = a[r][k];
            for c in 0..D {
                acc[r][c] += ark * b[k][c];
            }
        }
    }
}

/// C = A B.
pub fn multiply<const D: usize>(a: &BlockCsr<D>, b: &BlockCsr<D>) -> BlockCsr<D> {
    assert_eq!(a.ncols, b.n, "inner dimensions of a block product");
    product_by_rows(a, b)
}

/// C = A B for an A read by rows ([`BlockRows`]: a full block CSR, square or not, or a
/// symmetric matrix's rows from its upper triangle), B with A's columns as rows.
pub fn multiply_rows<const D: usize>(a: &impl BlockRows<D>, b: &BlockCsr<D>) -> BlockCsr<D> {
    assert_eq!(a.cols(), b.n, "inner dimensions of a block product");
    product_by_rows(a, b)
}

/// C = A B, A's columns checked against B's rows by the caller (A need not be square: a
/// block CSR's rows are [`BlockRows`] rows whatever its column count).
fn product_by_rows<const D: usize>(a: &impl BlockRows<D>, b: &BlockCsr<D>) -> BlockCsr<D> {
    let n = a.rows();
    let ncols = b.ncols;
    const ROWS: usize = 64;
    let chunks: Vec<(Vec<usize>, Vec<u32>, Vec<Block<D>>)> = (0..n.div_ceil(ROWS))
        .into_par_iter()
        .map_init(
            || RowAccumulator::<D>::new(ncols),
            |acc, chunk| {
                let lo = chunk * ROWS;
                let hi = (lo + ROWS).min(n);
                let mut lens = Vec::with_capacity(hi - lo);
                let mut cols: Vec<u32> = Vec::new();
                let mut vals: Vec<Block<D>> = Vec::new();
                for i in lo..hi {
                    a.for_each_block(i, |j, aij| {
                        let j = j as usize;
                        for kb in b.row_ptr[j]..b.row_ptr[j + 1] {
                            mul_add(acc.entry(b.col[kb]), aij, &b.val[kb]);
                        }
                    });
                    lens.push(acc.drain_sorted(&mut cols, &mut vals));
                }
                (lens, cols, vals)
            },
        )
        .collect();
    let mut out = BlockCsr {
        n,
        ncols,
        row_ptr: Vec::with_capacity(n + 1),
        col: Vec::new(),
        val: Vec::new(),
    };
    out.row_ptr.push(0);
    for (lens, cols, vals) in chunks {
        for l in lens {
            let last = *out.row_ptr.last().unwrap_or(&0);
            out.row_ptr.push(last + l);
        }
        out.col.extend_from_slice(&cols);
        out.val.extend_from_slice(&vals);
    }
    out
}

/// One row of a sparse product: a dense block per column of the result, and the list of
/// columns touched. Rows of the products here have tens of blocks out of hundreds to
/// millions of columns; the dense array is reused for every row, so nothing is allocated or
/// cleared per row (only the touched columns are reset).
struct RowAccumulator<const D: usize> {
    dense: Vec<Block<D>>,
    touched: Vec<bool>,
    cols: Vec<u32>,
}

impl<const D: usize> RowAccumulator<D> {
    fn new(ncols: usize) -> Self {
        Self {
            dense: vec![[[0.0; D]; D]; ncols],
            touched: vec![false; ncols],
            cols: Vec::new(),
        }
    }

    #[inline]
    fn entry(&mut self, c: u32) -> &mut Block<D> {
        let ci = c as usize;
        if !self.touched[ci] {
            self.touched[ci] = true;
            self.dense[ci] = [[0.0; D]; D];
            self.cols.push(c);
        }
        &mut self.dense[ci]
    }

    /// Appends the row (columns increasing) and resets; returns its length.
    fn drain_sorted(&mut self, cols: &mut Vec<u32>, vals: &mut Vec<Block<D>>) -> usize {
        self.cols.sort_unstable();
        for &c in &self.cols {
            self.touched[c as usize] = false;
            cols.push(c);
            vals.push(self.dense[c as usize]);
        }
        let len = self.cols.len();
        self.cols.clear();
        len
    }
}

/// The Galerkin product Pᵀ A P (with `pt` = Pᵀ precomputed).
pub fn galerkin<const D: usize>(
    pt: &BlockCsr<D>,
    a: &impl BlockRows<D>,
    p: &BlockCsr<D>,
) -> BlockCsr<D> {
    multiply(pt, &multiply_rows(a, p))
}
