//! Sparse Cholesky factors of the inclusions' blocks (`[multigrid] inclusion_dense_rows`,
//! `BlockFactor::Sparse`, issue 14), docs/solver.md "Material contrast in 3D": on the small
//! 3D inclusions case of `rigid_deflation` (8 inclusions of ~200 rows), with the dense limit
//! lowered so that every block gets a sparse factor (as the groups over 2,500 rows do at
//! l = 0.02), each sparse block solve (its factor stored in f32) is the exact block solve
//! to f32 rounding, as the dense f32 one is, the blocks cut the iterations as the dense ones do (against the
//! no-block count those groups had before), and 1 and 2 threads give the same bits.

use super::rigid_deflation::{small_system, System3};
use crate::common;

use mph::linalg::block_csr::BlockCsr;
use mph::linalg::dense::Cholesky;
use mph::linalg::sparse_cholesky::SparseCholesky;
use mph::linalg::CgParams;
use mph::multigrid::inclusion_blocks;
use mph::multigrid::patch::{PatchSmoother, PatchWork};
use mph::multigrid::{ContrastResponse, MultigridParams};
use mph::solver::{LinearSolver, Method};

fn params(blocks: bool, dense_rows: usize) -> MultigridParams {
    MultigridParams {
        material_contrast: ContrastResponse::Off,
        rigid_deflation: true,
        inclusion_blocks: blocks,
        inclusion_dense_rows: dense_rows,
        ..MultigridParams::smoothed_chebyshev()
    }
}

/// CG iterations to 1e-6 and the solution.
fn solve(sys: &System3, params: MultigridParams) -> (usize, Vec<f64>) {
    let mut solver = LinearSolver::new(
        Method::SaChebMgcg,
        CgParams {
            tolerance: 1e-6,
            max_iterations: 5000,
        },
        Some(params),
    );
    let ids: Vec<u32> = (0..sys.a.n as u32).collect();
    let mut x = vec![0.0; sys.b.len()];
    let report = solver
        .solve_at(&sys.a, &sys.cells, Some(&sys.x), &ids, &sys.b, &mut x)
        .expect("converges");
    assert!(!report.fallback);
    let r = common::matvec(&sys.a, &x);
    let res: f64 = r
        .iter()
        .zip(&sys.b)
        .map(|(p, q)| (p - q) * (p - q))
        .sum::<f64>()
        .sqrt();
    assert!(res <= 1.01e-6 * common::norm(&sys.b), "{res}");
    (report.iterations, x)
}

/// One block step of `blocks` from x = 0 (ω M⁻¹ b).
fn block_step(blocks: &PatchSmoother, a: &BlockCsr<3>, b: &[f64]) -> Vec<f64> {
    let mut x = vec![0.0; b.len()];
    blocks.apply::<3>(a, b, &mut x, true, &mut PatchWork::default());
    x
}

/// A's block on the block rows `rows` (increasing), scalar and dense, row-major.
fn dense_block(a: &BlockCsr<3>, rows: &[u32]) -> Vec<f64> {
    let m = 3 * rows.len();
    let mut out = vec![0.0; m * m];
    for (li, &i) in rows.iter().enumerate() {
        for k in a.row_ptr[i as usize]..a.row_ptr[i as usize + 1] {
            if let Ok(lj) = rows.binary_search(&a.col[k]) {
                for r in 0..3 {
                    for c in 0..3 {
                        out[(3 * li + r) * m + 3 * lj + c] = a.val[k][r][c];
                    }
                }
            }
        }
    }
    out
}

/// The f64-stored sparse factor of a dense symmetric m×m block (row-major): its nonzero
/// lower triangle in compressed rows.
fn f64_sparse_factor(dense: &[f64], m: usize) -> SparseCholesky<f64> {
    let (mut row_ptr, mut cols, mut values) = (vec![0u32], Vec::new(), Vec::new());
    for i in 0..m {
        for j in 0..=i {
            let v = dense[i * m + j];
            if v != 0.0 || i == j {
                cols.push(j as u32);
                values.push(v);
            }
        }
        row_ptr.push(cols.len() as u32);
    }
    SparseCholesky::<f64>::factor(m, &row_ptr, &cols, &values).expect("SPD block")
}

#[test]
fn sparse_blocks_solve_exactly_and_cut_the_iterations_as_dense_ones_do() {
    let sys = small_system();
    let omega = Some(0.5);
    let sparse = inclusion_blocks::build(&sys.a, &params(true, 0), omega)
        .expect("SPD blocks")
        .expect("the inclusions' blocks");
    let dense = inclusion_blocks::build(&sys.a, &params(true, 2500), omega)
        .expect("SPD blocks")
        .expect("the inclusions' blocks");
    assert_eq!(sparse.patch_count(), 8, "one block per inclusion");
    assert_eq!(sparse.sparse_count(), 8);
    assert_eq!(dense.sparse_count(), 0);
    let n = sys.b.len();
    let mut rng = common::Rng::new(11);
    let r = rng.vector(n, 1.0);
    let xs = block_step(&sparse, &sys.a, &r);
    let xd = block_step(&dense, &sys.a, &r);
    let mut worst_sparse = 0.0f64;
    let mut worst_f32 = 0.0f64;
    let mut worst_f64_sparse = 0.0f64;
    for p in 0..8 {
        let rows = sparse.patch_rows(p).to_vec();
        assert_eq!(rows, dense.patch_rows(p), "the same blocks");
        let m = 3 * rows.len();
        let factor = Cholesky::factor(dense_block(&sys.a, &rows), m).expect("SPD block");
        let mut want: Vec<f64> = rows
            .iter()
            .flat_map(|&i| r[3 * i as usize..3 * i as usize + 3].to_vec())
            .collect();
        // The same block's sparse factor kept in f64 (what the smoother stored before).
        let mut exact_sparse = want.clone();
        f64_sparse_factor(&dense_block(&sys.a, &rows), m).solve_in_place(&mut exact_sparse);
        factor.solve_in_place(&mut want);
        let scale = want.iter().fold(0.0f64, |s, v| s.max(v.abs()));
        for (e, w) in exact_sparse.iter().zip(&want) {
            worst_f64_sparse = worst_f64_sparse.max((e - w).abs() / scale);
        }
        for (li, &i) in rows.iter().enumerate() {
            for c in 0..3 {
                let (s, d, w) = (
                    xs[3 * i as usize + c],
                    xd[3 * i as usize + c],
                    0.5 * want[3 * li + c],
                );
                worst_sparse = worst_sparse.max((s - w).abs() / (0.5 * scale));
                worst_f32 = worst_f32.max((d - w).abs() / (0.5 * scale));
            }
        }
    }
    eprintln!(
        "block solves against f64 dense Cholesky: sparse (f32-stored factor) \
         {worst_sparse:.1e}, dense f32 {worst_f32:.1e} (relative to the largest entry)"
    );
    // Both factors are stored in f32 (the sparse one since issue 14's memory fix): both
    // agree with the exact solve to their rounding. Measured: 1.3e-6 both (the f64-stored
    // sparse factor was at 4.3e-12).
    assert!(worst_sparse <= 1e-4, "sparse: {worst_sparse:e}");
    // The f64-stored sparse factor is the exact solve to round-off (measured 4.3e-12): the
    // f32-stored one differs from it by the f32 rounding alone.
    eprintln!("f64-stored sparse factor against dense f64 Cholesky: {worst_f64_sparse:.1e}");
    assert!(worst_f64_sparse <= 1e-9, "{worst_f64_sparse:e}");
    assert!(worst_f32 <= 1e-4, "dense f32: {worst_f32:e}");

    // Iterations: no blocks (what a group over the dense limit had before) against sparse
    // and dense blocks. Measured: 475, 49, 49.
    let (none, _) = solve(&sys, params(false, 2500));
    let (with_sparse, _) = solve(&sys, params(true, 0));
    let (with_dense, _) = solve(&sys, params(true, 2500));
    eprintln!(
        "small 3D inclusions: no blocks {none}, sparse blocks {with_sparse}, dense blocks \
         {with_dense}"
    );
    assert!(none > 400, "{none}");
    assert!(with_sparse <= 60, "{with_sparse}");
    // With the f64-stored sparse factors (session 11) this count was 49: the f32 storage
    // changes it by at most 2.
    assert!(with_sparse.abs_diff(49) <= 2, "{with_sparse}");
    assert!(
        with_sparse.abs_diff(with_dense) <= 2,
        "{with_sparse} vs {with_dense}"
    );
}

#[test]
fn sparse_blocks_give_the_same_bits_on_one_and_two_threads() {
    let sys = small_system();
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool");
        pool.install(|| {
            let blocks = inclusion_blocks::build(&sys.a, &params(true, 0), None)
                .expect("SPD blocks")
                .expect("blocks");
            let r = common::Rng::new(3).vector(sys.b.len(), 1.0);
            let step = block_step(&blocks, &sys.a, &r);
            let (iterations, x) = solve(&sys, params(true, 0));
            (blocks.omega, step, iterations, x)
        })
    };
    let (w1, s1, i1, x1) = run(1);
    let (w2, s2, i2, x2) = run(2);
    assert_eq!(w1.to_bits(), w2.to_bits(), "ω");
    assert_eq!(common::bits(&s1), common::bits(&s2), "block step");
    assert_eq!(i1, i2);
    assert_eq!(common::bits(&x1), common::bits(&x2), "solution");
}

/// A dense limit over 2,500 rows (minutes per dense factor) or negative exits with code 2
/// naming the key.
#[test]
fn a_bad_dense_limit_is_rejected_naming_the_key() {
    let root = env!("CARGO_MANIFEST_DIR");
    let fixture = format!("{root}/tests/data/dam_break_3d_l5e-3_step3");
    for kv in ["inclusion_dense_rows=2501", "inclusion_dense_rows=-1"] {
        let o = common::mph(&[
            "solve-system",
            &fixture,
            "--solvers",
            "sa-cheb-mgcg",
            "--mg",
            kv,
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{kv}: {err}");
        assert!(err.contains("inclusion_dense_rows"), "{kv}: {err}");
    }
}
