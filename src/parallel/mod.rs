//! Distributed memory (docs/parallel.md): the domain decomposition over the background
//! cells and the exact global sums, which need no MPI, and with the cargo feature `mpi` the
//! halo exchange between ranks.

pub mod decomposition;
pub mod exact_sum;
#[cfg(feature = "mpi")]
pub mod halo;
pub mod hilbert;
pub mod launch;

pub use decomposition::{Decomposition, WorkWeights, DEFAULT_WALL_WEIGHT};
