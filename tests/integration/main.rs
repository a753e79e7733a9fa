//! Every integration test of the default build, in one test binary: one link instead of
//! thirty-odd (each module was a binary of its own, ~50 MB linked against the whole crate,
//! which made the test build most of CI's time). Each module is one subject; its doc comment
//! says what it checks. Run one subject with `cargo test --release --test integration NAME::`.

#[path = "../common/mod.rs"]
mod common;

mod affine_coarsest;
mod assembled_cycle_precision;
mod canonical_order;
mod case_input;
mod cli;
mod cycle_precision;
mod dist_output;
mod first_hour_docs;
mod first_hour_memory;
mod first_hour_small;
mod fused_cycle_operator;
mod fused_cycle_periodic;
mod import;
mod inclusion_factor_reuse;
mod inclusion_memory;
mod io_formats;
mod kernel;
mod lib_units;
mod material_contrast;
mod matrix_free;
mod multigrid;
mod neighbour_lists;
mod owned_product;
mod partition;
mod patch_smoother;
mod physics;
mod physics_terms;
mod render;
mod rigid_deflation;
mod robustness;
mod run_lifecycle;
mod run_structure;
mod short_range_cycle;
mod solver_cli;
mod solver_fixtures;
mod sparse_inclusion_blocks;
mod sparse_solve_kernels;
mod streamed_hierarchy;
mod sub_cell_aggregates;
mod surface_tension;
mod typed_config;
mod upper_rows;
mod validation;
mod verlet_run;
mod viscoplastic;
