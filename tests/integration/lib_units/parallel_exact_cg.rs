//! Unit tests of `src/parallel/exact_cg.rs`.

use mph::linalg::{CgError, CgParams};
use mph::parallel::exact_cg::*;

/// A 1D Laplacian plus a mass term, SPD; its solution of A x = A x* is x*.
fn laplacian(x: &[f64], y: &mut [f64]) {
    let n = x.len();
    for i in 0..n {
        let left = if i > 0 { x[i - 1] } else { 0.0 };
        let right = if i + 1 < n { x[i + 1] } else { 0.0 };
        y[i] = 2.5 * x[i] - left - right;
    }
}

#[test]
fn solves_an_spd_system_to_the_tolerance_and_reports_the_true_residual() {
    let n = 200;
    let exact: Vec<f64> = (0..n).map(|i| (0.1 * i as f64).sin()).collect();
    let mut b = vec![0.0; n];
    laplacian(&exact, &mut b);
    let mut x = vec![0.0; n];
    let params = CgParams {
        tolerance: 1e-12,
        max_iterations: 1000,
    };
    let info = exact_jacobi_cg(
        &mut laplacian,
        &vec![1.0 / 2.5; n],
        &b,
        &mut x,
        &params,
        &mut Local,
    )
    .unwrap();
    assert!(
        info.iterations > 10 && info.rel_residual < 1e-12,
        "{info:?}"
    );
    let err = x
        .iter()
        .zip(&exact)
        .map(|(a, e)| (a - e).abs())
        .fold(0.0, f64::max);
    assert!(err < 1e-10, "{err}");
}

#[test]
fn an_indefinite_operator_is_reported_not_solved() {
    let mut neg = |x: &[f64], y: &mut [f64]| {
        for (y, x) in y.iter_mut().zip(x) {
            *y = -x;
        }
    };
    let r = exact_jacobi_cg(
        &mut neg,
        &[1.0; 4],
        &[1.0, 2.0, 3.0, 4.0],
        &mut [0.0; 4],
        &CgParams::default(),
        &mut Local,
    );
    assert!(
        matches!(r, Err(CgError::NotPositiveDefinite { .. })),
        "{r:?}"
    );
}
