//! The tests on real MPI ranks (cargo feature `mpi`; each spawns `mpirun --oversubscribe`),
//! in one test binary. Without the feature this binary is empty, so the default
//! `cargo test` needs no MPI. Run them with
//! `cargo test --release --features mpi --test mpi`.

#[cfg(feature = "mpi")]
#[path = "../common/mod.rs"]
mod common;

mod mpi_binding;
mod mpi_build_failure;
mod mpi_dist;
mod mpi_dist_mg;
mod mpi_failures;
mod mpi_halo;
mod mpi_interrupt;
mod mpi_io;
mod mpi_level1;
mod mpi_mg_3d;
mod mpi_mg_keep;
mod mpi_pictures;
mod mpi_run;
mod mpi_setup_memory;
