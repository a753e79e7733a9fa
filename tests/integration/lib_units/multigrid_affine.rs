//! Unit tests of `src/multigrid/affine.rs`.

use mph::multigrid::affine::*;

/// An aggregate of one particle keeps only the constant, two particles (always
/// collinear in 2D) keep two modes, three in general position keep all three.
#[test]
fn dependent_modes_are_dropped() {
    let x = [
        [0.1, 0.2],
        [0.5, 0.5],
        [0.6, 0.5],
        [0.5, 0.9],
        [0.9, 0.9],
        [0.7, 0.6],
    ];
    let mut m = AffineModes::<2>::on_particles(&x);
    let agg = [0, 1, 1, 2, 2, 2];
    let cells = [[0, 0], [1, 0], [2, 0]];
    let (p, coarse_cells) = m.tentative(&agg, &cells);
    assert_eq!(p.ncols, 1 + 2 + 3);
    assert_eq!(
        coarse_cells,
        vec![[0, 0], [1, 0], [1, 0], [2, 0], [2, 0], [2, 0]]
    );
    // Columns of P₀ are orthonormal: PᵀP = I (scalar parts).
    let mut gram = vec![0.0; p.ncols * p.ncols];
    for i in 0..p.n {
        for k in p.row_ptr[i]..p.row_ptr[i + 1] {
            for l in p.row_ptr[i]..p.row_ptr[i + 1] {
                gram[p.col[k] as usize * p.ncols + p.col[l] as usize] +=
                    p.val[k][0][0] * p.val[l][0][0];
            }
        }
    }
    for a in 0..p.ncols {
        for b in 0..p.ncols {
            let want = if a == b { 1.0 } else { 0.0 };
            assert!((gram[a * p.ncols + b] - want).abs() < 1e-13, "{a},{b}");
        }
    }
}
