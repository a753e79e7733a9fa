//! `mph`: Moving Particle Hydrodynamics for incompressible, highly viscous free-surface flow
//! (MPH-I), with an implicit velocity solve per time step.
//!
//! The modules mirror the method (see `docs/architecture.md`): [`kernel`] (§3), [`neighbor`]
//! (buckets), [`physics`] (§4–§5 operators and assembly), [`linalg`] (block CSR, CG),
//! [`simulation`] (the time step), [`case`] (input), [`io`] (file formats), [`cli`] (the
//! `mph` subcommands).

// Index loops over the D components read like the formulas they implement.
#![allow(clippy::needless_range_loop)]

pub mod case;
pub mod checkpoint;
pub mod cli;
pub mod error;
pub mod guards;
pub mod interrupt;
pub mod io;
pub mod kernel;
pub mod linalg;
pub mod memory;
pub mod multigrid;
pub mod neighbor;
pub mod parallel;
pub mod particles;
pub mod physics;
pub mod plot;
pub mod preflight;
pub mod render;
pub mod run;
pub mod setup;
pub mod simulation;
pub mod solver;
pub mod sysinfo;
pub mod validation;
pub mod vecd;

// Command modules that are library API too: tests read dumped systems and export grids
// through them, and a run's summary reads the peak RSS through `scaling`.
pub use cli::{export_grid, scaling, solve_system};
