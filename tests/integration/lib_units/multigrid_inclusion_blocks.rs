//! Unit tests of `src/multigrid/inclusion_blocks.rs`.

use mph::linalg::block_csr::BlockCsr;
use mph::multigrid::inclusion_blocks::*;
use mph::multigrid::params::MultigridParams;
use mph::multigrid::patch::PatchSmoother;
use mph::multigrid::patch::PatchWork;

/// A chain of scalar rows, diagonally dominant (SPD): rows in `stiff` ranges linked to the
/// next by −1e6, the others by −1.
fn chain(n: usize, stiff: &[std::ops::Range<usize>]) -> BlockCsr<1> {
    let link = |i: usize| {
        if stiff.iter().any(|r| r.contains(&i) && r.contains(&(i + 1))) {
            -1e6
        } else {
            -1.0
        }
    };
    let (mut row_ptr, mut col, mut val) = (vec![0], Vec::new(), Vec::new());
    for i in 0..n {
        let left = if i > 0 { link(i - 1) } else { 0.0 };
        let right = if i + 1 < n { link(i) } else { 0.0 };
        if i > 0 {
            col.push(i as u32 - 1);
            val.push([[left]]);
        }
        col.push(i as u32);
        val.push([[1.0 - left - right]]);
        if i + 1 < n {
            col.push(i as u32 + 1);
            val.push([[right]]);
        }
        row_ptr.push(col.len());
    }
    BlockCsr {
        n,
        ncols: n,
        row_ptr,
        col,
        val,
    }
}

#[test]
fn a_group_over_the_sparse_limit_is_reported_and_gets_no_block_while_a_small_one_does() {
    let params = MultigridParams {
        inclusion_blocks: true,
        ..MultigridParams::smoothed_chebyshev()
    };
    let n = 3 * MAX_SPARSE_BLOCK_ROWS;
    let big = 0..MAX_SPARSE_BLOCK_ROWS + 10;
    let small = n - 40..n;
    let a = chain(n, &[big.clone(), small.clone()]);
    // Each group with its rim: the one row beyond it linked by −1 (≥ 0.25 × the median
    // diagonal 3).
    assert_eq!(oversized_groups(&a, &params), vec![big.len() + 1]);
    let blocks = build(&a, &params, None)
        .unwrap()
        .expect("the small group's block");
    assert_eq!(blocks.patch_count(), 1);
    assert_eq!(blocks.row_count(), small.len() + 1);
    // Under the limit nothing is reported.
    let a = chain(n, std::slice::from_ref(&(0..100)));
    assert!(oversized_groups(&a, &params).is_empty());
}

/// At the largest dense limit a group over it gets a (sparse) block, one under it a
/// dense block.
#[test]
fn a_group_over_the_dense_limit_gets_a_sparse_block() {
    // Most rows outside the groups: the median diagonal is the matrix's (3), not a stiff
    // one, as in an inclusions case.
    let n = 3 * MAX_BLOCK_ROWS;
    let big = 0..MAX_BLOCK_ROWS + 10;
    let small = n - 40..n;
    let a = chain(n, &[big.clone(), small.clone()]);
    let params = MultigridParams {
        inclusion_blocks: true,
        inclusion_dense_rows: MAX_BLOCK_ROWS,
        ..MultigridParams::smoothed_chebyshev()
    };
    assert!(oversized_groups(&a, &params).is_empty());
    let blocks = build(&a, &params, Some(0.5)).unwrap().expect("blocks");
    assert_eq!(blocks.patch_count(), 2);
    assert_eq!(blocks.sparse_count(), 1);
    assert!(blocks.factor(0).is_sparse(), "the big group is block 0");
    assert!(!blocks.factor(1).is_sparse());
    assert_eq!(blocks.row_count(), big.len() + 1 + small.len() + 1);
}

/// A sparse block's step is ω A_p⁻¹ r_p on its rows to the rounding of its f32-stored
/// factor (checked against an f64 dense factor of the same block), and zero elsewhere.
#[test]
fn a_sparse_block_solves_its_block_exactly() {
    let n = 400;
    let group = 20..120;
    let a = chain(n, &[group.clone(), 250..290]);
    let params = MultigridParams {
        inclusion_blocks: true,
        inclusion_dense_rows: 50,
        ..MultigridParams::smoothed_chebyshev()
    };
    let omega = 0.7;
    let blocks = build(&a, &params, Some(omega)).unwrap().expect("blocks");
    assert_eq!(blocks.patch_count(), 2);
    assert!(blocks.factor(0).is_sparse() && !blocks.factor(1).is_sparse());
    let rows = blocks.patch_rows(0).to_vec();
    // The group and its rim rows on both sides.
    assert_eq!(rows, (19..=120).collect::<Vec<u32>>());
    let b: Vec<f64> = (0..n).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
    let mut x = vec![0.0; n];
    let mut w = PatchWork::default();
    blocks.apply::<1>(&a, &b, &mut x, true, &mut w);
    let m = rows.len();
    let mut dense = vec![0.0; m * m];
    for (li, &i) in rows.iter().enumerate() {
        for k in a.row_ptr[i as usize]..a.row_ptr[i as usize + 1] {
            if let Ok(lj) = rows.binary_search(&a.col[k]) {
                dense[li * m + lj] = a.val[k][0][0];
            }
        }
    }
    let mut want: Vec<f64> = rows.iter().map(|&i| b[i as usize]).collect();
    mph::linalg::dense::Cholesky::factor(dense, m)
        .unwrap()
        .solve_in_place(&mut want);
    let scale = want.iter().fold(0.0f64, |s, v| s.max(v.abs()));
    for (li, &i) in rows.iter().enumerate() {
        let got = x[i as usize];
        assert!(
            (got - omega * want[li]).abs() <= 1e-5 * scale,
            "row {i}: {got} vs {}",
            omega * want[li]
        );
    }
    // Rows outside both blocks are untouched.
    assert!(x[130..240].iter().all(|&v| v == 0.0));
}

/// A sparse factor that cannot be made (forced here by a byte limit of 0, as faer's out
/// of memory or index overflow would) leaves its block out, listed with its rows and
/// the reason, instead of a panic; the dense block beside it keeps its exact step, and
/// the unfactored block's rows get no correction.
#[test]
fn a_block_whose_sparse_factor_fails_is_left_out_and_listed() {
    let n = 400;
    let a = chain(n, &[20..120, 250..290]);
    let params = MultigridParams {
        inclusion_blocks: true,
        inclusion_dense_rows: 50,
        ..MultigridParams::smoothed_chebyshev()
    };
    let grown = grown_groups(&a, &params);
    let mut start = vec![0];
    let mut rows = Vec::new();
    for g in &grown {
        rows.extend_from_slice(g);
        start.push(rows.len());
    }
    let omega = 0.7;
    let blocks =
        PatchSmoother::from_patches_within(&a, start, rows, Some(omega), 10, 50, 0).unwrap();
    assert_eq!(blocks.patch_count(), 1, "the dense block only");
    assert_eq!(blocks.sparse_count(), 0);
    assert_eq!(blocks.patch_rows(0), (249..=290).collect::<Vec<u32>>());
    assert_eq!(blocks.unfactored.len(), 1);
    let left = &blocks.unfactored[0];
    assert_eq!((left.rows, left.first_row, left.last_row), (102, 19, 120));
    assert!(left.reason.contains("102×102"), "{}", left.reason);
    assert!(left.reason.contains("over the limit"), "{}", left.reason);
    // The same step as with both blocks on the dense block's rows, none on the other's.
    let both = build(&a, &params, Some(omega)).unwrap().expect("blocks");
    let b: Vec<f64> = (0..n).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
    let (mut x, mut x_both) = (vec![0.0; n], vec![0.0; n]);
    blocks.apply::<1>(&a, &b, &mut x, true, &mut PatchWork::default());
    both.apply::<1>(&a, &b, &mut x_both, true, &mut PatchWork::default());
    assert!(x[19..=120].iter().all(|&v| v == 0.0));
    assert_eq!(x[249..=290], x_both[249..=290]);
    assert!(x[249..=290].iter().any(|&v| v != 0.0));
}

#[test]
fn a_split_group_is_covered_by_disjoint_runs_within_the_limit() {
    let group: Vec<u32> = (0..1000u32).map(|i| 3 * i + 1).collect();
    for limit in [1, 7, 333, 334, 999, 1000, 5000] {
        let runs = split_group(&group, limit);
        assert_eq!(runs.len(), group.len().div_ceil(limit), "limit {limit}");
        assert!(runs.iter().all(|r| !r.is_empty() && r.len() <= limit));
        let (lo, hi) = runs.iter().fold((usize::MAX, 0), |(lo, hi), r| {
            (lo.min(r.len()), hi.max(r.len()))
        });
        assert!(hi - lo <= 1, "balanced: {lo}..{hi}");
        // Disjoint and covering, in order: the runs concatenate to the group.
        let joined: Vec<u32> = runs.concat();
        assert_eq!(joined, group);
    }
}

#[test]
fn with_splitting_an_oversized_group_gets_blocks_within_the_limit() {
    let n = 3 * MAX_BLOCK_ROWS;
    let big = 0..MAX_BLOCK_ROWS + 10;
    let a = chain(n, std::slice::from_ref(&big));
    let params = MultigridParams {
        inclusion_blocks: true,
        inclusion_split_rows: 1000,
        ..MultigridParams::smoothed_chebyshev()
    };
    assert!(oversized_groups(&a, &params).is_empty(), "all get blocks");
    let blocks = build(&a, &params, None).unwrap().expect("blocks");
    let rows = big.len() + 1; // the group and its one rim row
    assert_eq!(blocks.patch_count(), rows.div_ceil(1000));
    assert_eq!(blocks.row_count(), rows);
    let mut seen = vec![false; n];
    for p in 0..blocks.patch_count() {
        let pr = blocks.patch_rows(p);
        assert!(pr.len() <= 1000);
        for &i in pr {
            assert!(!seen[i as usize], "row {i} in two blocks");
            seen[i as usize] = true;
        }
    }
    assert!(seen[..rows].iter().all(|&s| s) && !seen[rows..].iter().any(|&s| s));
    // An exact solve of each run, damped: one step still reduces the A-norm of the error.
    let b: Vec<f64> = (0..n).map(|i| ((i * 7919) % 13) as f64 - 6.0).collect();
    let mut x = vec![0.0; n];
    let mut w = PatchWork::default();
    blocks.apply::<1>(&a, &b, &mut x, true, &mut w);
    let energy = |x: &[f64]| {
        // ½xᵀAx − bᵀx falls when the error's A-norm does.
        let mut ax = vec![0.0; n];
        a.spmv(x, &mut ax);
        0.5 * x.iter().zip(&ax).map(|(p, q)| p * q).sum::<f64>()
            - x.iter().zip(&b).map(|(p, q)| p * q).sum::<f64>()
    };
    assert!(energy(&x) < 0.0);
}

/// A kept block smoother re-indexed to a new row order acts on the same particles: with
/// A and the vectors permuted alike, its correction is the permuted one, to the bit.
#[test]
fn reindexed_blocks_act_on_the_same_particles() {
    let n = 400;
    let a = chain(n, &[20..120, 250..330]);
    let params = MultigridParams {
        inclusion_blocks: true,
        inclusion_split_rows: 50,
        ..MultigridParams::smoothed_chebyshev()
    };
    let mut blocks = build(&a, &params, None).unwrap().expect("blocks");
    // Current row i is build row build_row[i]: a fixed scramble.
    let build_row: Vec<u32> = (0..n as u32).map(|i| (i * 157 + 11) % n as u32).collect();
    let mut current = vec![0usize; n];
    for (i, &b) in build_row.iter().enumerate() {
        current[b as usize] = i;
    }
    // A' = Π A Πᵀ in the current numbering.
    let (mut row_ptr, mut col, mut val) = (vec![0], Vec::new(), Vec::new());
    for &b in &build_row {
        let b = b as usize;
        let mut entries: Vec<(u32, [[f64; 1]; 1])> = (a.row_ptr[b]..a.row_ptr[b + 1])
            .map(|k| (current[a.col[k] as usize] as u32, a.val[k]))
            .collect();
        entries.sort_unstable_by_key(|e| e.0);
        for (c, v) in entries {
            col.push(c);
            val.push(v);
        }
        row_ptr.push(col.len());
    }
    let a2 = BlockCsr {
        n,
        ncols: n,
        row_ptr,
        col,
        val,
    };
    let rhs: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
    let mut x = vec![0.0; n];
    let mut w = PatchWork::default();
    blocks.apply::<1>(&a, &rhs, &mut x, true, &mut w);
    blocks.reindex(&build_row);
    let rhs2: Vec<f64> = build_row.iter().map(|&b| rhs[b as usize]).collect();
    let mut x2 = vec![0.0; n];
    blocks.apply::<1>(&a2, &rhs2, &mut x2, true, &mut w);
    for (i, &b) in build_row.iter().enumerate() {
        assert_eq!(x2[i].to_bits(), x[b as usize].to_bits(), "row {i}");
    }
    // Without the re-indexing the same factors would act on other rows.
    assert!(x.iter().zip(&x2).any(|(p, q)| p != q));
}
