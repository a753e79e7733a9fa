//! The library's unit tests, one module per source file (`linalg_sym_csr` tests
//! `src/linalg/sym_csr.rs`), through the crate's public items. They live here, not in
//! `#[cfg(test)]` modules of src/, so that the test build compiles the library once: the
//! library target has `test = false` in Cargo.toml.

mod kernel;
mod linalg_block_ops;
mod linalg_dense;
mod linalg_sparse_cholesky;
mod linalg_sym_csr;
mod multigrid_affine;
mod multigrid_hierarchy;
mod multigrid_inclusion_blocks;
mod multigrid_params;
mod neighbor;
mod parallel_decomposition;
mod parallel_exact_cg;
mod parallel_exact_sum;
mod parallel_hilbert;
mod parallel_launch;
mod physics_rheology;
mod render_draw;
mod solver;
mod validation_analytic;
mod validation_capillary;
mod validation_measure;
mod validation_suite;
mod validation_table;
mod validation_viscoplastic;

/// With the library's `test = false`, a `#[cfg(test)]` module under src/ would compile in no
/// build and its tests would never run: there must be none.
#[test]
fn no_unit_tests_left_in_src() {
    let mut offenders = Vec::new();
    let mut stack = vec![std::path::PathBuf::from(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/src"
    ))];
    while let Some(dir) = stack.pop() {
        for entry in std::fs::read_dir(&dir).expect("src/ is readable") {
            let path = entry.expect("a directory entry").path();
            if path.is_dir() {
                stack.push(path);
            } else if path.extension().is_some_and(|e| e == "rs") {
                let text = std::fs::read_to_string(&path).expect("a source file");
                if text.contains("#[cfg(test)]") || text.contains("#[test]") {
                    offenders.push(path.display().to_string());
                }
            }
        }
    }
    assert!(
        offenders.is_empty(),
        "unit tests under src/ never run (the library has `test = false`): move them to \
         tests/integration/lib_units/: {offenders:?}"
    );
}
