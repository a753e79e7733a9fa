//! The operator and preconditioner traits CG is written against, and the two simplest
//! preconditioners (none, Jacobi). A multigrid preconditioner is one more implementation.

use super::block_csr::{Block, BlockCsr};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

/// y ← A x for a symmetric positive definite A.
pub trait LinearOperator: Sync {
    /// Number of scalar unknowns.
    fn size(&self) -> usize;
    fn apply(&self, x: &[f64], y: &mut [f64]);

    /// y ← Â x for the operator a preconditioner built on this one uses in its place: A
    /// itself unless the operator keeps a cheaper copy of its data (single precision, see
    /// [`Precision`]). Â is symmetric positive definite like A; a preconditioner that uses
    /// Â consistently (smoothing and residuals) is then SPD itself, and CG, which multiplies
    /// with [`apply`](Self::apply), converges to A's solution at full accuracy.
    fn apply_for_preconditioner(&self, x: &[f64], y: &mut [f64]) {
        self.apply(x, y)
    }

    /// The scalar diagonal of Â if it differs from A's (None: the same as A's). A smoother
    /// built on Â must divide by Â's diagonal, so that it is a polynomial in D̂⁻¹Â and the
    /// Lanczos estimate of ρ(D̂⁻¹Â) bounds what it damps (the f32 copy's diagonal is A's to
    /// f32 round-off and reports None).
    fn diagonal_for_preconditioner(&self) -> Option<Vec<f64>> {
        None
    }
}

/// An operator's [`LinearOperator::apply_for_preconditioner`] as an operator of its own
/// (what a multigrid cycle smooths and forms residuals with on its finest level).
#[derive(Clone, Copy)]
pub struct ForPreconditioner<'a>(pub &'a dyn LinearOperator);

impl LinearOperator for ForPreconditioner<'_> {
    fn size(&self) -> usize {
        self.0.size()
    }
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        self.0.apply_for_preconditioner(x, y)
    }
    fn diagonal_for_preconditioner(&self) -> Option<Vec<f64>> {
        self.0.diagonal_for_preconditioner()
    }
}

/// The precision of the data a preconditioner's fine-level products read (`f64`, `f32` in a
/// case file's `[multigrid] precision`). The Krylov vectors, CG's own products and the
/// coarsest direct solve stay in f64 whatever this says.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Precision {
    /// The operator's own data.
    #[default]
    F64,
    /// A copy of the operator's per-pair and per-row values rounded once to f32 (half the
    /// bytes per value), read and multiplied in f64.
    F32,
}

impl<const D: usize> LinearOperator for BlockCsr<D> {
    fn size(&self) -> usize {
        self.scalar_rows()
    }
    fn apply(&self, x: &[f64], y: &mut [f64]) {
        self.spmv(x, y)
    }
}

/// z ← M⁻¹ r for a symmetric positive definite M (so preconditioned CG stays valid).
pub trait Preconditioner {
    /// `&mut self` so a preconditioner can keep its work vectors between applications.
    fn apply(&mut self, r: &[f64], z: &mut [f64]);
}

/// No preconditioning: plain CG, the paper's baseline.
pub struct Identity;

impl Preconditioner for Identity {
    fn apply(&mut self, r: &[f64], z: &mut [f64]) {
        z.copy_from_slice(r);
    }
}

/// Point Jacobi: divide by the diagonal of A.
#[derive(Debug, Clone, Default)]
pub struct Jacobi {
    inv_diag: Vec<f64>,
}

impl Jacobi {
    pub fn new<const D: usize>(a: &BlockCsr<D>) -> Self {
        let mut j = Self::default();
        j.update(a);
        j
    }

    /// Recomputes the inverse diagonal for a new matrix, reusing the buffer.
    pub fn update<const D: usize>(&mut self, a: &impl super::BlockRows<D>) {
        a.scalar_diagonal(&mut self.inv_diag);
        self.invert();
    }

    /// The same from the diagonal blocks of A alone (an operator whose matrix is not held).
    pub fn update_from_blocks<const D: usize>(&mut self, blocks: &[Block<D>]) {
        self.inv_diag.clear();
        self.inv_diag
            .extend(blocks.iter().flat_map(|b| (0..D).map(move |r| b[r][r])));
        self.invert();
    }

    fn invert(&mut self) {
        for d in self.inv_diag.iter_mut() {
            *d = if *d > 0.0 { 1.0 / *d } else { 1.0 };
        }
    }
}

impl Preconditioner for Jacobi {
    fn apply(&mut self, r: &[f64], z: &mut [f64]) {
        z.par_chunks_mut(super::ops::CHUNK)
            .zip(r.par_chunks(super::ops::CHUNK))
            .zip(self.inv_diag.par_chunks(super::ops::CHUNK))
            .for_each(|((zc, rc), dc)| {
                for ((zi, ri), di) in zc.iter_mut().zip(rc).zip(dc) {
                    *zi = ri * di;
                }
            });
    }
}

impl Jacobi {
    /// Heap bytes of the inverted diagonal.
    pub fn heap_bytes(&self) -> usize {
        crate::memory::vec_bytes(&self.inv_diag)
    }
}
