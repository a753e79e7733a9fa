//! Unit tests of `src/linalg/block_ops.rs`.

use mph::linalg::block_csr::BlockCsr;
use mph::linalg::block_ops::*;

/// A rectangular matrix with a scattered pattern and distinct values.
fn sample(n: usize, ncols: usize, seed: usize) -> BlockCsr<2> {
    let mut m = BlockCsr {
        n,
        ncols,
        row_ptr: vec![0],
        col: Vec::new(),
        val: Vec::new(),
    };
    for i in 0..n {
        for j in 0..ncols {
            if (i * 7 + j * 3 + seed).is_multiple_of(5) {
                m.col.push(j as u32);
                let v = (i * 100 + j) as f64;
                m.val.push([[v, v + 0.25], [v + 0.5, v + 0.75]]);
            }
        }
        m.row_ptr.push(m.col.len());
    }
    m
}

#[test]
fn transpose_into_matches_the_definition_and_reuses_storage() {
    // Fill `out` with a larger, different matrix first: nothing of it may survive.
    let mut out = transpose(&sample(13, 9, 1));
    let a = sample(6, 11, 2);
    transpose_into(&a, &mut out);
    assert_eq!((out.n, out.ncols), (11, 6));
    assert_eq!(out.block_count(), a.block_count());
    for i in 0..a.n {
        for j in 0..a.ncols {
            match (a.find(i, j), out.find(j, i)) {
                (Some(k), Some(t)) => assert_eq!(out.val[t], transpose_block(&a.val[k])),
                (None, None) => {}
                other => panic!("block ({i}, {j}): {other:?}"),
            }
        }
    }
    for r in 0..out.n {
        let cols = &out.col[out.row_ptr[r]..out.row_ptr[r + 1]];
        assert!(cols.windows(2).all(|w| w[0] < w[1]), "row {r} sorted");
    }
}
