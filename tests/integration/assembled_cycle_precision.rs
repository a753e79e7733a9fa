//! The time of a contrast step (issue 14, docs/solver.md "Material contrast in 3D: f32 cycle
//! products and a cheaper check (session 14)"), on the small 3D inclusions case of
//! `rigid_deflation`:
//! - `[multigrid] precision = "f32"` on the assembled path: the f32 values of A's upper
//!   triangle (`linalg::sym_csr_f32`) multiply as the f64 product of the rounded matrix
//!   (an independent path: `BlockCsr` with the rounded values) to round-off, within f32
//!   round-off of A, exactly symmetric, with the same bits on 1 and 2 threads; through the
//!   solver, CG still meets the tolerance on A, and the iterations stay at the f64 ones;
//! - the kept factors' check restricted to the blocks' rows
//!   (`PatchSmoother::check_lambda_max_on_blocks`) is the full check's estimate to
//!   round-off, and refuses the factors on 4 A as the full one does.

use super::rigid_deflation::small_system;
use crate::common;

use mph::linalg::block_csr::BlockCsr;
use mph::linalg::simd::SimdKernel;
use mph::linalg::sym_csr::SymmetricBlockCsr;
use mph::linalg::sym_csr_f32::{SymmetricValuesF32, UpperWithF32Cycle};
use mph::linalg::{CgParams, Precision};
use mph::multigrid::hierarchy::KEPT_BLOCKS_LIMIT;
use mph::multigrid::inclusion_blocks;
use mph::multigrid::{ContrastResponse, MultigridParams};
use mph::solver::{LinearSolver, Method};

/// The 3D contrast response's parameters (deflation and inclusion blocks), in `precision`.
fn params(precision: Precision) -> MultigridParams {
    MultigridParams {
        material_contrast: ContrastResponse::Off,
        rigid_deflation: true,
        inclusion_blocks: true,
        precision,
        ..MultigridParams::smoothed_chebyshev()
    }
}

/// `a` with every value rounded to f32 (diagonal blocks made symmetric first, as the copy
/// does), in f64: the matrix Â is meant to be.
fn rounded(a: &BlockCsr<3>) -> BlockCsr<3> {
    let mut r = a.clone();
    for i in 0..r.n {
        for k in r.row_ptr[i]..r.row_ptr[i + 1] {
            let b = a.val[k];
            let diagonal = r.col[k] as usize == i;
            for (rr, row) in r.val[k].iter_mut().enumerate() {
                for (c, e) in row.iter_mut().enumerate() {
                    let v = if diagonal {
                        0.5 * (b[rr][c] + b[c][rr])
                    } else {
                        b[rr][c]
                    };
                    *e = f64::from(v as f32);
                }
            }
        }
    }
    r
}

#[test]
fn the_f32_upper_product_is_the_rounded_matrix_product_on_any_thread_count() {
    let sys = small_system();
    let upper = SymmetricBlockCsr::new(&sys.a);
    let mut values = SymmetricValuesF32::default();
    assert!(values.assign(&upper), "the values fit an f32");
    assert!(values.matches(&upper));
    // The copy is the values alone: 36 B a 3D block, half the f64 triangle's values.
    assert!(values.heap_bytes() >= upper.block_count() * 36);
    assert!(values.heap_bytes() < upper.heap_bytes());
    let n = sys.a.scalar_rows();
    let mut rng = common::Rng::new(5);
    let hat = rounded(&sys.a);
    let op = UpperWithF32Cycle {
        upper: &upper,
        values: &values,
    };
    for _ in 0..3 {
        let x = rng.vector(n, 1.0);
        let y = rng.vector(n, 1.0);
        let ax = common::product(&op, &x);
        let ahx = common::cycle_of(&op, &x);
        // CG's product is the f64 triangle's, bit for bit.
        assert_eq!(
            common::bits(&ax),
            common::bits(&common::product(&upper, &x))
        );
        // Â x = (rounded A) x to the round-off of an f64 product.
        let d = common::rel_diff(&ahx, &common::matvec(&hat, &x));
        assert!(d <= 1e-13, "f32 product vs the rounded matrix: {d:e}");
        // Within f32 round-off of A (and not A itself: the rounding is real).
        let d = common::rel_diff(&ahx, &ax);
        eprintln!("|A^ x - A x| / |A x| = {d:e}");
        assert!(d <= 1e-6 && d > 0.0, "{d:e}");
        // Exactly symmetric up to the products' round-off.
        let (yax, xay) = (
            common::dot(&y, &ahx),
            common::dot(&x, &common::cycle_of(&op, &y)),
        );
        let scale = common::norm(&y) * common::norm(&ahx);
        assert!((yax - xay).abs() <= 1e-13 * scale, "{yax} vs {xay}");
    }
    // Each kernel: the rounded matrix's product to round-off, and the same bits on 1 and 2
    // threads (the matrix has several chunks and enough blocks for the parallel path).
    assert!(upper.rows() > 2 * upper.chunk_rows(), "several chunks");
    let x = rng.vector(n, 1.0);
    let reference = common::matvec(&hat, &x);
    for kernel in [SimdKernel::Portable, SimdKernel::Avx2Fma] {
        if !kernel.is_available() {
            continue;
        }
        values.set_kernel(kernel);
        let op = UpperWithF32Cycle {
            upper: &upper,
            values: &values,
        };
        let on = |threads: usize| common::in_pool(threads, || common::cycle_of(&op, &x));
        let one = on(1);
        let d = common::rel_diff(&one, &reference);
        assert!(d <= 1e-13, "{kernel:?}: {d:e}");
        assert_eq!(
            common::bits(&one),
            common::bits(&on(2)),
            "{kernel:?}: 1 vs 2 threads"
        );
    }
}

#[test]
fn a_value_beyond_f32_leaves_the_cycle_in_f64() {
    let sys = small_system();
    let mut a = sys.a.clone();
    a.val[0][0][0] = 1e300;
    let upper = SymmetricBlockCsr::new(&a);
    let mut values = SymmetricValuesF32::default();
    assert!(!values.assign(&upper), "1e300 does not fit an f32");
    assert!(!values.matches(&upper));
}

#[test]
fn the_solver_in_f32_meets_the_tolerance_on_a_with_the_f64_iterations() {
    let sys = small_system();
    let ids: Vec<u32> = (0..sys.a.n as u32).collect();
    let solve = |precision: Precision| {
        let mut solver = LinearSolver::new(
            Method::SaChebMgcg,
            CgParams {
                tolerance: 1e-6,
                max_iterations: 2000,
            },
            Some(params(precision)),
        );
        let mut x = vec![0.0; sys.b.len()];
        let report = solver
            .solve_at(&sys.a, &sys.cells, Some(&sys.x), &ids, &sys.b, &mut x)
            .expect("converges");
        assert!(!report.fallback);
        let r = common::matvec(&sys.a, &x);
        let res = common::rel_diff(&r, &sys.b);
        assert!(res <= 1.01e-6, "{precision:?}: true residual {res:e}");
        (report.iterations, solver.heap_bytes().operator, x)
    };
    let (it64, bytes64, x64) = solve(Precision::F64);
    let (it32, bytes32, x32) = solve(Precision::F32);
    eprintln!("iterations f64 {it64}, f32 {it32}; operator bytes {bytes64} / {bytes32}");
    assert!(it32 <= it64 + 2, "{it32} vs {it64}");
    // The f32 values are used (the iterates differ), and freed after the solve (they are
    // rounded anew for every A).
    assert_eq!(bytes32, bytes64);
    assert_ne!(common::bits(&x32), common::bits(&x64));
}

#[test]
fn the_check_on_the_blocks_rows_is_the_full_check() {
    let sys = small_system();
    let p = params(Precision::F64);
    let blocks = inclusion_blocks::build(&sys.a, &p, None)
        .expect("SPD blocks")
        .expect("the small case has inclusions");
    assert!(blocks.patch_count() >= 8, "{}", blocks.patch_count());
    assert!(
        blocks.row_count() < sys.a.n,
        "the blocks leave rows out: {} of {}",
        blocks.row_count(),
        sys.a.n
    );
    let iterations = p.spectral_iterations;
    let upper = SymmetricBlockCsr::new(&sys.a);
    let full = blocks.check_lambda_max::<3>(&upper, iterations);
    let restricted = blocks.check_lambda_max_on_blocks::<3>(&sys.a, &upper, iterations);
    eprintln!("lambda_max(M^-1 A): full {full}, on the blocks' rows {restricted}");
    assert!(
        (restricted - full).abs() <= 1e-10 * full,
        "{restricted} vs {full}"
    );
    assert!((blocks.omega * restricted - 1.0).abs() <= 1e-9);
    // Other iteration counts too (the first product is the full one, the rest restricted).
    for it in [2, 5] {
        let (f, r) = (
            blocks.check_lambda_max::<3>(&upper, it),
            blocks.check_lambda_max_on_blocks::<3>(&sys.a, &upper, it),
        );
        assert!((r - f).abs() <= 1e-10 * f, "{it} iterations: {r} vs {f}");
    }
    // On 4 A (the same factors) the estimate is 4×: refused, as by the full check.
    let mut a4 = sys.a.clone();
    for v in a4.val.iter_mut() {
        for row in v.iter_mut() {
            for e in row.iter_mut() {
                *e *= 4.0;
            }
        }
    }
    let upper4 = SymmetricBlockCsr::new(&a4);
    let check4 = blocks.check_lambda_max_on_blocks::<3>(&a4, &upper4, iterations);
    assert!(
        (check4 - 4.0 * full).abs() <= 1e-9 * check4,
        "{check4} vs {full}"
    );
    assert!(blocks.omega * check4 > KEPT_BLOCKS_LIMIT);
}
