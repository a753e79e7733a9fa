//! Distributed memory (docs/parallel.md): the domain decomposition over the background
//! cells and the exact global sums, which need no MPI, and with the cargo feature `mpi` the
//! halo exchange between ranks, one time step's system distributed over them, solved by
//! a CG with exact sums (`exact_cg`, which needs no MPI either) preconditioned by Jacobi or
//! the distributed multigrid (`dist_multigrid`), and many steps with the
//! particles migrating between ranks (`migrate`); the frames and checkpoints of a
//! distributed run (`output`, `checkpoint_dist`: pure writers, MPI glue with the feature).

pub mod checkpoint_dist;
pub mod decomposition;
#[cfg(feature = "mpi")]
pub mod dist_level1;
#[cfg(feature = "mpi")]
pub mod dist_level2;
#[cfg(feature = "mpi")]
pub mod dist_multigrid;
#[cfg(feature = "mpi")]
pub mod distributed;
pub mod exact_cg;
pub mod exact_sum;
#[cfg(feature = "mpi")]
pub mod halo;
#[cfg(feature = "mpi")]
pub mod halo_rows;
pub mod hilbert;
#[cfg(feature = "mpi")]
pub mod kept_rows;
pub mod launch;
#[cfg(feature = "mpi")]
pub mod migrate;
pub mod output;
pub mod owned_product;
#[cfg(feature = "mpi")]
pub mod row_messages;
#[cfg(feature = "mpi")]
pub mod status;

pub use decomposition::{Decomposition, WorkWeights, DEFAULT_WALL_WEIGHT};
