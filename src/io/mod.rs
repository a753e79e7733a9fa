//! Output files other tools read: ParaView frames, Matrix Market systems.
//!
//! Everything here writes through [`atomic::write_atomic`], because a run may be killed (or fail
//! with exit code 3) at any moment and the contract promises that whatever was written before
//! stays valid: a reader must never find a half-written file under its final name.

pub mod atomic;
pub mod mph_implicit;
pub mod mtx;
pub mod particle_list;
pub mod run_output;
pub mod vtk;
