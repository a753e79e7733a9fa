//! The particle level as the multigrid sees it when the fine matrix A is never held: its
//! products, its block diagonal, and a source of the first coarse operator A₁ = P₀ᵀ A P₀
//! that the caller forms its own way (the physics streams it from the rows of A, see
//! `physics::assembly::stream_coarse_system`). With P₀ piecewise constant over the cells,
//! A₁ is a block sum of A over pairs of cells, so it needs neither A nor A P₀; that is why
//! this path requires an unsmoothed first transfer
//! ([`MultigridParams::fine_matrix_free`](super::MultigridParams::fine_matrix_free)).

use super::hierarchy::piecewise_constant;
use crate::linalg::block_csr::{Block, BlockCsr};
use crate::linalg::block_ops::{galerkin, transpose};
use crate::linalg::LinearOperator;

/// The fine level without its matrix.
#[derive(Clone, Copy)]
pub struct FineLevel<'a, const D: usize> {
    /// y ← A x.
    pub operator: &'a dyn LinearOperator,
    /// A's diagonal block of every row (the Jacobi fallback's; the cycle's smoother reads
    /// [`Self::diagonal`]).
    pub block_diagonal: &'a [Block<D>],
}

impl<const D: usize> FineLevel<'_, D> {
    pub fn rows(&self) -> usize {
        self.block_diagonal.len()
    }

    /// The scalar diagonal (length D · rows) of the operator the cycle smooths with: the
    /// operator's [`LinearOperator::diagonal_for_preconditioner`] if it has one (a cheaper
    /// Â), else A's.
    pub fn diagonal(&self, out: &mut Vec<f64>) {
        if let Some(d) = self.operator.diagonal_for_preconditioner() {
            assert_eq!(d.len(), self.rows() * D, "one diagonal entry per unknown");
            *out = d;
            return;
        }
        out.clear();
        out.extend(
            self.block_diagonal
                .iter()
                .flat_map(|b| (0..D).map(move |r| b[r][r])),
        );
    }
}

/// Forms A₁ = P₀ᵀ A P₀ for the aggregation of the fine rows into cells: `agg[i]` is the
/// aggregate (coarse row) of fine row i, `n_coarse` the number of aggregates, P₀ the identity
/// block of row i in column agg[i]. Called only when a hierarchy is built.
pub trait CoarseOperatorSource<const D: usize> {
    fn coarse_operator(&mut self, agg: &[u32], n_coarse: usize) -> BlockCsr<D>;
}

/// The assembled A as a source: the Galerkin product with the explicit P₀ (what the
/// streamed source must reproduce; also the source of the tests).
impl<const D: usize> CoarseOperatorSource<D> for &BlockCsr<D> {
    fn coarse_operator(&mut self, agg: &[u32], n_coarse: usize) -> BlockCsr<D> {
        let p0 = piecewise_constant::<D>(agg, n_coarse);
        galerkin(&transpose(&p0), *self, &p0)
    }
}

/// Any closure `(agg, n_coarse) -> A₁` is a source.
impl<const D: usize, F: FnMut(&[u32], usize) -> BlockCsr<D>> CoarseOperatorSource<D> for F {
    fn coarse_operator(&mut self, agg: &[u32], n_coarse: usize) -> BlockCsr<D> {
        self(agg, n_coarse)
    }
}

/// The dense matrix of an operator of `n` scalar rows by its products with the unit vectors:
/// for a fine level small enough to be the coarsest (n ≤ coarsest_size blocks).
pub fn dense_of_operator(op: &dyn LinearOperator) -> Vec<f64> {
    let n = op.size();
    let mut m = vec![0.0; n * n];
    let (mut e, mut col) = (vec![0.0; n], vec![0.0; n]);
    for j in 0..n {
        e[j] = 1.0;
        op.apply(&e, &mut col);
        e[j] = 0.0;
        for (i, v) in col.iter().enumerate() {
            m[i * n + j] = *v;
        }
    }
    m
}
