//! The MPH-I physics of docs/method.md §4–§5: the per-pair kernel values of a step, the terms of
//! the scheme (potentials and dissipations, one file each), the directly evaluated
//! operators, the assembly of the implicit velocity system, and the energies.

pub mod assembly;
pub mod energy;
pub mod matrix_free;
pub mod model;
pub mod operators;
pub mod pairs;
pub mod rheology;
pub mod terms;

pub use assembly::{assemble, assemble_dissipation, assemble_rhs, Assembly};
pub use model::{FluidIndex, Model};
pub use pairs::PairKernels;
pub use terms::State;
