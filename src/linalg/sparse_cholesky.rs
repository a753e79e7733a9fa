//! Sparse Cholesky factorisation (faer's supernodal LLᵀ with an approximate-minimum-degree
//! ordering) for blocks too large for a dense factor: the near-rigid inclusions' blocks of
//! `multigrid.inclusion_blocks` past `multigrid.inclusion_dense_rows` rows (issue 14).
//!
//! Why sparse: a 3D inclusion block of n unknowns has a bounded number of entries per row,
//! and with a fill-reducing ordering its factor holds ~n^{4/3} entries and costs ~n² flops,
//! where the dense packed factor holds n²/2 and costs n³/6 (10,800 unknowns: 679 s of dense
//! factorisation for the 27 blocks at l = 0.02, docs/solver.md). Why f64: the factor is exact
//! to round-off, so the block step is the same SPD block Jacobi step as the dense one.
//! Why sequential: faer runs without its rayon feature here, so each factor and solve is
//! one thread's fixed sequence of operations (the same bits for any thread count); the
//! blocks are factored and solved in parallel over blocks by the caller.

use crate::linalg::dense::NotPositiveDefinite;
use faer::dyn_stack::{MemBuffer, MemStack};
use faer::linalg::cholesky::llt::factor::{LltError, LltRegularization};
use faer::sparse::linalg::cholesky::{
    factorize_symbolic_cholesky, CholeskySymbolicParams, LltRef, SymbolicCholesky,
    SymmetricOrdering,
};
use faer::sparse::{SparseColMatRef, SymbolicSparseColMatRef};
use faer::{Conj, MatMut, Par, Side};
use std::sync::Arc;

/// A symmetric positive definite matrix's LLᵀ factor, P A Pᵀ = L Lᵀ with P the AMD ordering.
/// Shared (`Arc`): a factor is immutable once made, and a cloned smoother reuses it.
#[derive(Clone)]
pub struct SparseCholesky {
    inner: Arc<Factor>,
}

struct Factor {
    symbolic: SymbolicCholesky<u32>,
    values: Vec<f64>,
}

impl std::fmt::Debug for SparseCholesky {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "SparseCholesky {{ n: {}, factor entries: {} }}",
            self.size(),
            self.factor_entries()
        )
    }
}

impl SparseCholesky {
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
    ) -> Result<Self, NotPositiveDefinite> {
        assert_eq!(row_ptr.len(), n + 1, "one row start per row and the end");
        assert_eq!(cols.len(), values.len(), "one value per entry");
        assert!(
            (0..n).all(|i| cols[row_ptr[i] as usize..row_ptr[i + 1] as usize]
                .iter()
                .all(|&j| j as usize <= i)),
            "only the lower triangle"
        );
        // Checked: the columns of each row increasing, within 0..n.
        let pattern = SymbolicSparseColMatRef::new_checked(n, n, row_ptr, None, cols);
        let symbolic = factorize_symbolic_cholesky(
            pattern,
            Side::Upper,
            SymmetricOrdering::Amd,
            CholeskySymbolicParams::default(),
        )
        .unwrap_or_else(|e| panic!("symbolic Cholesky of a {n}×{n} block: {e:?}"));
        let mut l = vec![0.0; symbolic.len_val()];
        let mut scratch = MemBuffer::new(
            symbolic.factorize_numeric_llt_scratch::<f64>(Par::Seq, Default::default()),
        );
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
        if let Err(LltError::NonPositivePivot { index }) = result {
            // The pivot's index in the caller's numbering; its value faer does not report.
            let index = symbolic
                .perm()
                .map_or(index, |p| p.arrays().0[index] as usize);
            return Err(NotPositiveDefinite {
                index,
                pivot: f64::NAN,
            });
        }
        Ok(Self {
            inner: Arc::new(Factor {
                symbolic,
                values: l,
            }),
        })
    }

    pub fn size(&self) -> usize {
        self.inner.symbolic.nrows()
    }

    /// Entries of L (what the solves stream).
    pub fn factor_entries(&self) -> usize {
        self.inner.values.len()
    }

    /// Solves A x = b in place (b: n values).
    pub fn solve_in_place(&self, b: &mut [f64]) {
        let n = self.size();
        assert_eq!(b.len(), n);
        let Factor { symbolic, values } = &*self.inner;
        let mut scratch = MemBuffer::new(symbolic.solve_in_place_scratch::<f64>(1, Par::Seq));
        LltRef::new(symbolic, values).solve_in_place_with_conj(
            Conj::No,
            MatMut::from_column_major_slice_mut(b, n, 1),
            Par::Seq,
            MemStack::new(&mut scratch),
        );
    }

    /// Heap bytes of the factor's values (its index arrays are ~1/4 of that again at most,
    /// and shared by clones).
    pub fn heap_bytes(&self) -> usize {
        crate::memory::vec_bytes(&self.inner.values)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::dense::Cholesky;

    /// The lower triangle of a 3D 7-point Laplacian on an m³ grid plus `shift` on the
    /// diagonal, in compressed rows, and the same matrix dense (row-major).
    fn laplacian(m: usize, shift: f64) -> (usize, Vec<u32>, Vec<u32>, Vec<f64>, Vec<f64>) {
        let n = m * m * m;
        let id = |x: usize, y: usize, z: usize| x + m * (y + m * z);
        let (mut row_ptr, mut cols, mut values) = (vec![0u32], Vec::new(), Vec::new());
        let mut dense = vec![0.0; n * n];
        for z in 0..m {
            for y in 0..m {
                for x in 0..m {
                    let j = id(x, y, z);
                    let mut entries = vec![(j, 6.0 + shift)];
                    if x > 0 {
                        entries.push((id(x - 1, y, z), -1.0));
                    }
                    if y > 0 {
                        entries.push((id(x, y - 1, z), -1.0));
                    }
                    if z > 0 {
                        entries.push((id(x, y, z - 1), -1.0));
                    }
                    entries.sort_unstable_by_key(|e| e.0);
                    for (i, v) in entries {
                        cols.push(i as u32);
                        values.push(v);
                        dense[i * n + j] = v;
                        dense[j * n + i] = v;
                    }
                    row_ptr.push(cols.len() as u32);
                }
            }
        }
        (n, row_ptr, cols, values, dense)
    }

    #[test]
    fn the_sparse_solve_equals_the_dense_one_to_round_off() {
        let (n, row_ptr, cols, values, dense) = laplacian(6, 0.01);
        let sparse = SparseCholesky::factor(n, &row_ptr, &cols, &values).unwrap();
        // The ordering reduces fill: far below the dense n(n + 1)/2.
        assert!(
            sparse.factor_entries() < n * (n + 1) / 4,
            "{}",
            sparse.factor_entries()
        );
        let dense = Cholesky::factor(dense, n).unwrap();
        let b: Vec<f64> = (0..n).map(|i| ((i * 37) % 11) as f64 - 5.0).collect();
        let mut xs = b.clone();
        sparse.solve_in_place(&mut xs);
        let mut xd = b.clone();
        dense.solve_in_place(&mut xd);
        let scale = xd.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (s, d) in xs.iter().zip(&xd) {
            assert!((s - d).abs() <= 1e-11 * scale, "{s} vs {d}");
        }
    }

    #[test]
    fn an_indefinite_matrix_is_reported_not_factored() {
        // Shift −6 leaves the Laplacian's negative eigenvalues: not positive definite.
        let (n, row_ptr, cols, values, _) = laplacian(4, -6.0);
        let e = SparseCholesky::factor(n, &row_ptr, &cols, &values).unwrap_err();
        assert!(e.index < n);
    }
}
