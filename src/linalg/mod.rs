//! Linear algebra for the implicit velocity system: the d×d block-sparse matrix, vector
//! kernels with deterministic reductions, the operator/preconditioner traits and CG.

pub mod block_csr;
pub mod block_ops;
pub mod cg;
pub mod dense;
pub mod ops;
pub mod precond;
pub mod simd;
pub mod sparse_cholesky;
pub mod sym_csr;
pub mod sym_csr_f32;
pub mod sym_rows;

pub use block_csr::BlockCsr;
pub use cg::{cg, CgError, CgInfo, CgParams, CgWorkspace};
pub use precond::{ForPreconditioner, Identity, Jacobi, LinearOperator, Precision, Preconditioner};
pub use sym_rows::{BlockRows, LowerIndex, SymmetricRows};
