//! Unit tests of `src/linalg/sym_csr.rs`.

use mph::linalg::block_csr::BlockCsr;
use mph::linalg::sym_csr::*;

/// A symmetric block matrix with couplings up to `reach` rows away (random-ish values).
fn banded<const D: usize>(n: usize, reach: usize) -> BlockCsr<D> {
    let value = |i: usize, j: usize, r: usize, c: usize| -> f64 {
        let (a, b, p, q) = if i < j || (i == j && r <= c) {
            (i, j, r, c)
        } else {
            (j, i, c, r)
        };
        let h = (a * 7919 + b * 104_729 + p * 31 + q * 17) % 1000;
        if a == b && p == q {
            10.0 + h as f64 * 1e-3
        } else {
            h as f64 * 1e-3 - 0.5
        }
    };
    let mut m = BlockCsr {
        n,
        ncols: n,
        row_ptr: vec![0],
        ..Default::default()
    };
    for i in 0..n {
        for j in i.saturating_sub(reach)..(i + reach + 1).min(n) {
            if (i + j) % 3 == 0 || i == j {
                m.col.push(j as u32);
                m.val.push(std::array::from_fn(|r| {
                    std::array::from_fn(|c| value(i, j, r, c))
                }));
            }
        }
        m.row_ptr.push(m.col.len());
    }
    m
}

fn check<const D: usize>(n: usize, reach: usize) {
    let a = banded::<D>(n, reach);
    assert!(a.asymmetry() == 0.0);
    let s = SymmetricBlockCsr::new(&a);
    let x: Vec<f64> = (0..n * D)
        .map(|k| ((k * 37) % 101) as f64 / 50.0 - 1.0)
        .collect();
    let (mut y_full, mut y_sym) = (vec![0.0; n * D], vec![1.0; n * D]);
    a.spmv(&x, &mut y_full);
    s.spmv(&x, &mut y_sym);
    let scale = y_full.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    for (p, q) in y_full.iter().zip(&y_sym) {
        assert!((p - q).abs() <= 1e-13 * scale, "{p} vs {q}");
    }
    // Repeated products reuse the spill buffer: same result bit for bit.
    let mut again = vec![0.0; n * D];
    s.spmv(&x, &mut again);
    assert_eq!(again, y_sym);
}

#[test]
fn matches_the_full_product_within_one_chunk() {
    // Up to 32 rows are one chunk.
    check::<2>(30, 7);
    check::<3>(31, 5);
}

#[test]
fn matches_the_full_product_across_chunks_and_long_reaches() {
    // Reaches shorter and longer than a chunk, several chunks, a ragged last chunk.
    check::<2>(5 * CHUNK_ROWS + 77, 40);
    check::<2>(3 * CHUNK_ROWS + 5, 2 * CHUNK_ROWS + 3);
    check::<3>(4 * CHUNK_ROWS + 1, 300);
    // Coarse-level sizes: a few hundred rows split into four chunks.
    check::<2>(529, 80);
    check::<2>(144, 143);
}

#[test]
#[should_panic(expected = "of the triangle has column")]
fn an_unsorted_row_is_refused_not_multiplied() {
    // The unchecked kernel relies on columns ≥ the row inside the triangle.
    let eye = [[1.0, 0.0], [0.0, 1.0]];
    let a = BlockCsr::<2> {
        n: 3,
        ncols: 3,
        // Row 1 is [0, 2, 0]: the partition keeps [2, 0], whose 0 lies below the row.
        row_ptr: vec![0, 1, 4, 5],
        col: vec![0, 0, 2, 0, 2],
        val: vec![eye; 5],
    };
    SymmetricBlockCsr::new(&a);
}

/// The SSE2 kernel against the portable one on the same chunks: equal to round-off (they
/// sum a block's two products in a different order), on rows with odd and even lengths,
/// with and without a diagonal block, and across chunk boundaries.
#[cfg(target_arch = "x86_64")]
#[test]
fn sse2_kernel_equals_the_portable_kernel() {
    let n = 3 * CHUNK_ROWS + 41;
    let mut a = banded::<2>(n, 90);
    // Drop the diagonal of every fifth row, so the kernel's "diagonal first" branch
    // is exercised both ways.
    let mut m = BlockCsr::<2> {
        n,
        ncols: n,
        row_ptr: vec![0],
        ..Default::default()
    };
    for i in 0..n {
        for k in a.row_ptr[i]..a.row_ptr[i + 1] {
            if !(i % 5 == 0 && a.col[k] as usize == i) {
                m.col.push(a.col[k]);
                m.val.push(a.val[k]);
            }
        }
        m.row_ptr.push(m.col.len());
    }
    a = m;
    let s = SymmetricBlockCsr::new(&a);
    let x: Vec<f64> = (0..n * 2).map(|k| (k as f64 * 0.731).cos()).collect();
    let (xs, _) = x.as_chunks::<2>();
    let window = s.window_rows();
    let mut checked = 0;
    for first in (0..n).step_by(s.chunk_rows()) {
        let rows = s.chunk_rows().min(n - first);
        let mut w_portable = vec![[7.0; 2]; window];
        let mut w_sse2 = vec![[-3.0; 2]; window];
        s.chunk_product_with(ChunkKernel::Portable, first, rows, xs, &mut w_portable);
        s.chunk_product_with(ChunkKernel::Sse2, first, rows, xs, &mut w_sse2);
        let scale = w_portable
            .iter()
            .flatten()
            .fold(0.0f64, |m, v| m.max(v.abs()));
        for (p, q) in w_portable.iter().flatten().zip(w_sse2.iter().flatten()) {
            assert!((p - q).abs() <= 1e-14 * scale, "{p} vs {q}");
        }
        checked += 1;
    }
    assert!(checked >= 4, "several chunks compared");
}

#[test]
fn a_refused_matrix_leaves_the_previous_one_intact() {
    // After a caught panic the structure must still be one the unchecked kernel can
    // multiply safely: the old matrix, not a mix of old and new.
    let good = banded::<2>(200, 9);
    let mut s = SymmetricBlockCsr::new(&good);
    let eye = [[1.0, 0.0], [0.0, 1.0]];
    let bad = BlockCsr::<2> {
        n: 3,
        ncols: 3,
        row_ptr: vec![0, 1, 4, 5],
        col: vec![0, 0, 2, 0, 2],
        val: vec![eye; 5],
    };
    let caught = std::panic::catch_unwind(std::panic::AssertUnwindSafe(|| {
        s.assign_upper(&bad);
    }));
    assert!(caught.is_err(), "the unsorted row is refused");
    let x: Vec<f64> = (0..400).map(|k| k as f64 * 0.01).collect();
    let (mut y_full, mut y_sym) = (vec![0.0; 400], vec![0.0; 400]);
    good.spmv(&x, &mut y_full);
    s.spmv(&x, &mut y_sym);
    for (p, q) in y_full.iter().zip(&y_sym) {
        assert!((p - q).abs() <= 1e-12 * p.abs().max(1.0), "{p} vs {q}");
    }
}

#[test]
fn same_bits_with_one_and_two_threads() {
    let a = banded::<2>(6 * CHUNK_ROWS + 11, 700);
    let s = SymmetricBlockCsr::new(&a);
    let x: Vec<f64> = (0..a.n * 2).map(|k| (k as f64 * 0.37).sin()).collect();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        let mut y = vec![0.0; x.len()];
        pool.install(|| s.spmv(&x, &mut y));
        y
    };
    assert_eq!(run(1), run(2));
}
