//! The bucket-based geometric multigrid (BMG) preconditioner of the paper (docs/method.md §6) and
//! its stronger variants.
//!
//! Level 0 are the fluid particles, level 1 the background cells of the neighbour search
//! (restriction sums the velocity vectors of a cell's particles, paper eq. 5), then 2^d cells
//! make one coarse cell per level (eq. 6); P = Rᵀ, coarse operators are Galerkin products,
//! empty cells drop out, the coarsest level is solved by dense Cholesky. Options:
//! smoothing of the prolongator, the smoother, V- or W-cycle ([`MultigridParams`]).

pub mod affine;
pub mod cycle;
pub mod fine_level;
pub mod hierarchy;
pub mod inclusion_blocks;
pub mod params;
pub mod patch;
pub mod rigid;
pub mod smoother;

pub use cycle::MgPreconditioner;
pub use fine_level::{CoarseOperatorSource, FineLevel};
pub use hierarchy::Multigrid;
pub use params::{
    material_contrast, AggregateSplit, CoarseModes, ContrastResponse, ContrastSetting, Cycle,
    MultigridOverrides, MultigridParams, Precision, SmootherKind,
};
