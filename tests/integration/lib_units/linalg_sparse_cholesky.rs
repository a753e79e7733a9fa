//! Unit tests of `src/linalg/sparse_cholesky.rs`.

use mph::linalg::dense::Cholesky;
use mph::linalg::sparse_cholesky::*;

/// The lower triangle of a 3D 7-point Laplacian on an m³ grid plus `shift` on the
/// diagonal, in compressed rows, and the same matrix dense (row-major). `skew` varies
/// the off-diagonal entries (so that rounding them is not exact).
fn laplacian(m: usize, shift: f64) -> (usize, Vec<u32>, Vec<u32>, Vec<f64>, Vec<f64>) {
    let n = m * m * m;
    let id = |x: usize, y: usize, z: usize| x + m * (y + m * z);
    let (mut row_ptr, mut cols, mut values) = (vec![0u32], Vec::new(), Vec::new());
    let mut dense = vec![0.0; n * n];
    for z in 0..m {
        for y in 0..m {
            for x in 0..m {
                let j = id(x, y, z);
                // Off-diagonals −(1 + j/(3n)): not representable in f32, so the f32
                // factor differs from the f64 one (and the test sees the rounding).
                let off = -(1.0 + j as f64 / (3.0 * n as f64));
                let mut entries = vec![(j, 6.0 * 4.0 / 3.0 + shift)];
                if x > 0 {
                    entries.push((id(x - 1, y, z), off));
                }
                if y > 0 {
                    entries.push((id(x, y - 1, z), off));
                }
                if z > 0 {
                    entries.push((id(x, y, z - 1), off));
                }
                entries.sort_unstable_by_key(|e| e.0);
                for (i, v) in entries {
                    cols.push(i as u32);
                    values.push(v);
                    dense[i * n + j] = v;
                    dense[j * n + i] = v;
                }
                row_ptr.push(cols.len() as u32);
            }
        }
    }
    (n, row_ptr, cols, values, dense)
}

fn rhs(n: usize) -> Vec<f64> {
    (0..n).map(|i| ((i * 37) % 11) as f64 - 5.0).collect()
}

fn max_abs(v: &[f64]) -> f64 {
    v.iter().fold(0.0f64, |m, x| m.max(x.abs()))
}

const LAYOUTS: [LayoutChoice; 2] = [LayoutChoice::Columns, LayoutChoice::Supernodes];

#[test]
fn the_f64_sparse_solve_equals_the_dense_one_to_round_off_in_both_layouts() {
    let (n, row_ptr, cols, values, dense) = laplacian(7, 0.01);
    let mut xd = rhs(n);
    Cholesky::factor(dense, n).unwrap().solve_in_place(&mut xd);
    let scale = max_abs(&xd);
    for layout in LAYOUTS {
        let sparse =
            SparseCholesky::<f64>::factor_within(n, &row_ptr, &cols, &values, usize::MAX, layout)
                .unwrap();
        assert_eq!(sparse.is_supernodal(), layout == LayoutChoice::Supernodes);
        // The ordering reduces fill: far below the dense n(n + 1)/2.
        assert!(
            sparse.factor_entries() < n * (n + 1) / 4,
            "{layout:?}: {}",
            sparse.factor_entries()
        );
        let mut xs = rhs(n);
        sparse.solve_in_place(&mut xs);
        for (s, d) in xs.iter().zip(&xd) {
            assert!((s - d).abs() <= 1e-11 * scale, "{layout:?}: {s} vs {d}");
        }
    }
}

/// The stored f32 factor solves to f32 round-off of the f64 one (relative ~1e-6: the
/// rounding of L's entries, times a modest condition number), and it does round: the
/// two are not the same bits.
#[test]
fn the_f32_solve_equals_the_f64_one_to_f32_round_off_in_both_layouts() {
    let (n, row_ptr, cols, values, _) = laplacian(7, 0.01);
    for layout in LAYOUTS {
        let exact =
            SparseCholesky::<f64>::factor_within(n, &row_ptr, &cols, &values, usize::MAX, layout)
                .unwrap();
        let rounded =
            SparseCholesky::<f32>::factor_within(n, &row_ptr, &cols, &values, usize::MAX, layout)
                .unwrap();
        assert_eq!(exact.factor_entries(), rounded.factor_entries());
        let (mut x64, mut x32) = (rhs(n), rhs(n));
        exact.solve_in_place(&mut x64);
        rounded.solve_in_place(&mut x32);
        let scale = max_abs(&x64);
        let worst = x64
            .iter()
            .zip(&x32)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()))
            / scale;
        assert!(worst <= 2e-6, "{layout:?}: {worst:e}");
        assert!(
            worst > 1e-12,
            "{layout:?}: the f32 factor was not rounded ({worst:e})"
        );
        // Half the value bytes (the index arrays are shared in size).
        assert!(
            (rounded.heap_bytes() as f64) < 0.75 * exact.heap_bytes() as f64,
            "{layout:?}: {} vs {}",
            rounded.heap_bytes(),
            exact.heap_bytes()
        );
    }
}

#[test]
fn an_indefinite_matrix_is_reported_not_factored() {
    // Shift −8 leaves the Laplacian's negative eigenvalues: not positive definite.
    let (n, row_ptr, cols, values, _) = laplacian(4, -8.0);
    for layout in LAYOUTS {
        let e =
            SparseCholesky::<f32>::factor_within(n, &row_ptr, &cols, &values, usize::MAX, layout)
                .unwrap_err();
        match e {
            SparseFactorError::NotPositiveDefinite { index } => assert!(index < n),
            other => panic!("{layout:?}: {other:?}"),
        }
    }
}

/// A factor over the byte limit is refused with a reason naming the block's size and
/// the limit, not attempted (and not a panic); at a limit it fits, it is made.
#[test]
fn a_factor_over_the_byte_limit_is_refused_with_its_size() {
    let (n, row_ptr, cols, values, _) = laplacian(5, 0.01);
    let e =
        SparseCholesky::<f32>::factor_within(n, &row_ptr, &cols, &values, 1000, LayoutChoice::Auto)
            .unwrap_err();
    match &e {
        SparseFactorError::Resources { reason } => {
            assert!(reason.contains(&format!("{n}×{n}")), "{reason}");
            assert!(reason.contains("over the limit of 0.0 MB"), "{reason}");
        }
        other => panic!("{other:?}"),
    }
    assert!(SparseCholesky::<f32>::factor_within(
        n,
        &row_ptr,
        &cols,
        &values,
        1 << 30,
        LayoutChoice::Auto
    )
    .is_ok());
}

/// A factor entry beyond f32's range is refused (it would be an infinite or zero
/// pivot in the solves), not stored.
#[test]
fn a_factor_beyond_f32_range_is_refused() {
    let (n, row_ptr, cols, values, _) = laplacian(3, 0.01);
    let huge: Vec<f64> = values.iter().map(|v| v * 1e80).collect();
    let e = SparseCholesky::<f32>::factor(n, &row_ptr, &cols, &huge).unwrap_err();
    assert!(
        matches!(&e, SparseFactorError::Resources { reason } if reason.contains("does not fit")),
        "{e:?}"
    );
    assert!(SparseCholesky::<f64>::factor(n, &row_ptr, &cols, &huge).is_ok());
}
