//! Unit tests of `src/linalg/dense.rs`.

use mph::linalg::dense::*;

#[test]
fn solves_a_small_spd_system() {
    // A = M Mᵀ + n I for a fixed M.
    let n = 7;
    let m: Vec<f64> = (0..n * n).map(|k| ((k * 37 % 11) as f64) - 5.0).collect();
    let mut a = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let mut s = if i == j { n as f64 } else { 0.0 };
            for k in 0..n {
                s += m[i * n + k] * m[j * n + k];
            }
            a[i * n + j] = s;
        }
    }
    let x: Vec<f64> = (0..n).map(|i| i as f64 - 2.5).collect();
    let mut b: Vec<f64> = (0..n)
        .map(|i| (0..n).map(|j| a[i * n + j] * x[j]).sum())
        .collect();
    let c = Cholesky::factor(a, n).unwrap();
    c.solve_in_place(&mut b);
    for i in 0..n {
        assert!((b[i] - x[i]).abs() < 1e-10, "{} vs {}", b[i], x[i]);
    }
}

#[test]
fn rejects_an_indefinite_matrix() {
    let a = vec![1.0, 2.0, 2.0, 1.0];
    assert!(Cholesky::factor(a, 2).is_err());
}
