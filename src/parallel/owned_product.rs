//! The product of a rank's assembled owned rows of A (2D distributed multigrid), in the
//! layout one process multiplies by: the owned-owned part as its upper block triangle
//! (`SymmetricBlockCsr`, the one-process 2D kernel) plus the blocks of the ghost columns.
//!
//! Why: the owned rows as full block rows read every block of the owned-owned part twice
//! over the rank's rows (A_ij in row i and A_ji in row j), which the triangle reads once, and
//! the full-row product cost 1.4× one process's triangle per row (docs/parallel.md, session
//! 15's profile). The owned-owned part is a principal submatrix of the symmetric A (an owned
//! row is the one-process row), so its triangle holds all of it; the ghost columns have no
//! owned transpose on this rank and stay as rows.
//!
//! The sums run in another order than the full rows' (the triangle's, then the ghost
//! blocks): the same operator to round-off, as one process's triangle product is. The
//! layout is a function of the rows alone, so the bits do not depend on threads.

use crate::linalg::block_csr::{Block, BlockCsr};
use crate::linalg::sym_csr::SymmetricBlockCsr;
use std::sync::Mutex;

/// A rank's owned rows of A split into the owned-owned triangle and the ghost columns.
#[derive(Debug, Default)]
pub struct OwnedRows<const D: usize> {
    /// The owned-owned blocks with j ≥ i, rows and columns in the owned order.
    upper: SymmetricBlockCsr<D>,
    /// The owned rows that have ghost columns (owned indices, increasing) ...
    ghost_rows: Vec<u32>,
    /// ... and those blocks, one row per entry of `ghost_rows`, columns the local rows.
    ghost: BlockCsr<D>,
    /// The ghost part's product before it is added into y (the product takes `&self`).
    scratch: Mutex<Vec<f64>>,
}

impl<const D: usize> OwnedRows<D> {
    /// Splits `a_owned` (row k the owned row `owned_rows[k]`, its columns the local rows of
    /// `n_local` rows; `owned_rows` increasing). Panics if a row holds a local row past
    /// `n_local` or `owned_rows` is not increasing (a bug of the caller, not an input).
    pub fn new(a_owned: &BlockCsr<D>, owned_rows: &[u32], n_local: usize) -> Self {
        assert_eq!(a_owned.n, owned_rows.len(), "one row per owned row");
        assert!(
            owned_rows.windows(2).all(|w| w[0] < w[1]),
            "the owned rows increasing"
        );
        let mut owned_index = vec![u32::MAX; n_local];
        for (k, &r) in owned_rows.iter().enumerate() {
            owned_index[r as usize] = k as u32;
        }
        let n = owned_rows.len();
        let mut inner = BlockCsr::<D> {
            n,
            ncols: n,
            row_ptr: Vec::with_capacity(n + 1),
            col: Vec::with_capacity(a_owned.col.len()),
            val: Vec::with_capacity(a_owned.col.len()),
        };
        inner.row_ptr.push(0);
        let mut ghost = BlockCsr::<D> {
            n: 0,
            ncols: n_local,
            row_ptr: vec![0],
            col: Vec::new(),
            val: Vec::new(),
        };
        let mut ghost_rows = Vec::new();
        let mut row: Vec<(u32, Block<D>)> = Vec::new();
        for k in 0..n {
            row.clear();
            let before = ghost.col.len();
            for e in a_owned.row_ptr[k]..a_owned.row_ptr[k + 1] {
                let j = a_owned.col[e];
                match owned_index[j as usize] {
                    u32::MAX => {
                        ghost.col.push(j);
                        ghost.val.push(a_owned.val[e]);
                    }
                    o => row.push((o, a_owned.val[e])),
                }
            }
            // The triangle needs increasing columns; the owned order follows the local one,
            // so this only guards against rows assembled in another order.
            row.sort_by_key(|e| e.0);
            inner.col.extend(row.iter().map(|e| e.0));
            inner.val.extend(row.iter().map(|e| e.1));
            inner.row_ptr.push(inner.col.len());
            if ghost.col.len() > before {
                ghost_rows.push(k as u32);
                ghost.row_ptr.push(ghost.col.len());
            }
        }
        ghost.n = ghost_rows.len();
        let scratch = Mutex::new(vec![0.0; ghost.n * D]);
        Self {
            upper: SymmetricBlockCsr::new(&inner),
            ghost_rows,
            ghost,
            scratch,
        }
    }

    /// y = A x on the owned rows: `x` on the owned rows, `x_local` on the local rows (owned
    /// and ghosts, the exchanged x), y on the owned rows.
    pub fn product(&self, x: &[f64], x_local: &[f64], y: &mut [f64]) {
        assert_eq!(x_local.len(), self.ghost.ncols * D, "x on the local rows");
        if self.upper.rows() == 0 {
            return;
        }
        self.upper.spmv(x, y);
        if self.ghost.n == 0 {
            return;
        }
        let mut guard = self.scratch.lock().unwrap_or_else(|e| e.into_inner());
        let t = &mut guard[..];
        self.ghost.spmv(x_local, t);
        for (&k, tk) in self.ghost_rows.iter().zip(t.chunks_exact(D)) {
            let yk = &mut y[k as usize * D..k as usize * D + D];
            for (yv, tv) in yk.iter_mut().zip(tk) {
                *yv += tv;
            }
        }
    }

    /// Owned rows with ghost columns, and the ghost blocks (what the split leaves as rows).
    pub fn ghost_counts(&self) -> (usize, usize) {
        (self.ghost_rows.len(), self.ghost.col.len())
    }

    /// Blocks of the owned-owned triangle.
    pub fn upper_blocks(&self) -> usize {
        self.upper.block_count()
    }
}
