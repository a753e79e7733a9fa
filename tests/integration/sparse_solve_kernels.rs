//! The inclusion blocks' sparse triangular solves and the kept factors' check (issue 14,
//! docs/solver.md "Material contrast in 3D", session 13), on the small 3D inclusions case of
//! `rigid_deflation` with every block sparse (as the l = 0.02 blocks are):
//! - the AVX2 kernel of `SparseCholesky::solve_in_place_with` gives the same bits as the
//!   portable one (it is the same code compiled for AVX2), for the f32-stored factors the
//!   smoother uses and for f64-stored ones in both of faer's layouts;
//! - the four-column panels of the supernodal forward sweep and the chunked backward dot
//!   still solve exactly: an f64-stored factor's solve equals a dense f64 Cholesky solve of
//!   the same block to round-off (a wrong panel update or a dropped tail entry would be off
//!   by far more);
//! - the check of kept factors (`PatchSmoother::check_lambda_max`, products with the solve's
//!   upper block triangle) is the build's estimate with `BlockCsr`'s full rows to round-off,
//!   and it sees the current A: for 4 A it is 4× the estimate, past `KEPT_BLOCKS_LIMIT`, so
//!   the kept factors would be refused.

use super::rigid_deflation::small_system;

use mph::linalg::block_csr::BlockCsr;
use mph::linalg::dense::Cholesky;
use mph::linalg::simd::SimdKernel;
use mph::linalg::sparse_cholesky::{LayoutChoice, SparseCholesky};
use mph::linalg::sym_csr::SymmetricBlockCsr;
use mph::multigrid::hierarchy::KEPT_BLOCKS_LIMIT;
use mph::multigrid::inclusion_blocks;
use mph::multigrid::patch::{BlockFactor, PatchSmoother};
use mph::multigrid::{ContrastResponse, MultigridParams};

fn params() -> MultigridParams {
    MultigridParams {
        material_contrast: ContrastResponse::Off,
        rigid_deflation: true,
        inclusion_blocks: true,
        inclusion_dense_rows: 0,
        ..MultigridParams::smoothed_chebyshev()
    }
}

fn sparse_blocks(a: &BlockCsr<3>) -> PatchSmoother {
    let blocks = inclusion_blocks::build(a, &params(), None)
        .expect("SPD blocks")
        .expect("the small case has inclusions");
    assert!(blocks.patch_count() >= 8, "{}", blocks.patch_count());
    assert_eq!(
        blocks.sparse_count(),
        blocks.patch_count(),
        "every block sparse"
    );
    blocks
}

/// A's block on the block rows `rows` (as the smoother orders them), scalar: its lower
/// triangle in compressed rows (what `SparseCholesky::factor` reads) and the dense matrix
/// (row-major).
fn block_of(a: &BlockCsr<3>, rows: &[u32]) -> (usize, Vec<u32>, Vec<u32>, Vec<f64>, Vec<f64>) {
    let m = rows.len() * 3;
    let mut local = vec![u32::MAX; a.n];
    for (li, &i) in rows.iter().enumerate() {
        local[i as usize] = li as u32;
    }
    let mut dense = vec![0.0; m * m];
    for (li, &i) in rows.iter().enumerate() {
        let i = i as usize;
        for k in a.row_ptr[i]..a.row_ptr[i + 1] {
            let lj = local[a.col[k] as usize];
            if lj == u32::MAX {
                continue;
            }
            for r in 0..3 {
                for c in 0..3 {
                    dense[(li * 3 + r) * m + lj as usize * 3 + c] = a.val[k][r][c];
                }
            }
        }
    }
    let (mut row_ptr, mut cols, mut values) = (vec![0u32], Vec::new(), Vec::new());
    for i in 0..m {
        for j in 0..=i {
            if dense[i * m + j] != 0.0 {
                cols.push(j as u32);
                values.push(dense[i * m + j]);
            }
        }
        row_ptr.push(cols.len() as u32);
    }
    (m, row_ptr, cols, values, dense)
}

fn rhs(m: usize) -> Vec<f64> {
    (0..m)
        .map(|i| ((i * 37) % 23) as f64 - 11.0 + 0.25 * (i % 7) as f64)
        .collect()
}

fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|x| x.to_bits()).collect()
}

/// Both kernels on one factor: the solution (the fastest kernel's), after checking that
/// the other gives the same bits.
fn solve_both<T>(f: &SparseCholesky<T>, b: &[f64]) -> Vec<f64>
where
    T: mph::linalg::sparse_cholesky::StoredValue,
{
    let mut portable = b.to_vec();
    f.solve_in_place_with(SimdKernel::Portable, &mut portable);
    if SimdKernel::Avx2Fma.is_available() {
        let mut fast = b.to_vec();
        f.solve_in_place_with(SimdKernel::Avx2Fma, &mut fast);
        assert_eq!(
            bits(&fast),
            bits(&portable),
            "AVX2 and portable solves differ"
        );
    } else {
        eprintln!("no AVX2 + FMA on this CPU: only the portable kernel was run");
    }
    let mut default = b.to_vec();
    f.solve_in_place(&mut default);
    assert_eq!(bits(&default), bits(&portable));
    portable
}

#[test]
fn both_kernels_give_the_same_bits_and_the_exact_block_solve() {
    let sys = small_system();
    let blocks = sparse_blocks(&sys.a);
    let mut supernodal = 0;
    let mut worst = 0.0f64;
    for p in 0..blocks.patch_count() {
        let rows = blocks.patch_rows(p).to_vec();
        let (m, row_ptr, cols, values, dense) = block_of(&sys.a, &rows);
        let b = rhs(m);
        // The smoother's own (f32-stored) factor.
        let BlockFactor::Sparse(f32_factor) = blocks.factor(p) else {
            panic!("block {p} is not sparse");
        };
        assert_eq!(f32_factor.size(), m);
        supernodal += usize::from(f32_factor.is_supernodal());
        solve_both(f32_factor, &b);
        // f64-stored factors in both layouts against the dense f64 Cholesky solve.
        let mut exact = b.clone();
        Cholesky::factor(dense, m)
            .expect("SPD block")
            .solve_in_place(&mut exact);
        let scale = exact.iter().fold(0.0f64, |s, x| s.max(x.abs()));
        for layout in [LayoutChoice::Supernodes, LayoutChoice::Columns] {
            let f = SparseCholesky::<f64>::factor_within(
                m,
                &row_ptr,
                &cols,
                &values,
                usize::MAX,
                layout,
            )
            .expect("SPD block");
            let x = solve_both(&f, &b);
            let err = x
                .iter()
                .zip(&exact)
                .fold(0.0f64, |s, (u, v)| s.max((u - v).abs()))
                / scale;
            worst = worst.max(err);
        }
    }
    eprintln!(
        "{} sparse blocks ({supernodal} supernodal by faer's choice); f64-stored sparse \
         against dense f64 Cholesky: {worst:.1e} relative",
        blocks.patch_count()
    );
    assert!(worst <= 1e-9, "{worst:e}");
}

#[test]
fn the_kept_factors_check_is_the_estimate_on_the_current_a() {
    let sys = small_system();
    let blocks = sparse_blocks(&sys.a);
    let iterations = params().spectral_iterations;
    let full = blocks.estimate_lambda_max(&sys.a, iterations);
    let upper = SymmetricBlockCsr::new(&sys.a);
    let check = blocks.check_lambda_max::<3>(&upper, iterations);
    eprintln!(
        "lambda_max(M^-1 A): full rows {full}, upper triangle {check}, omega {}",
        blocks.omega
    );
    // Exact block solves: M⁻¹A is the identity on each block plus the couplings between
    // blocks and to the rest (measured on this case, whose blocks do not touch: 1.0).
    assert!((0.9..10.0).contains(&full), "{full}");
    assert!((check - full).abs() <= 1e-10 * full, "{check} vs {full}");
    // ω is 1/λ_max of the build's A: the kept factors pass the check on that A.
    assert!((blocks.omega * check - 1.0).abs() <= 1e-9);
    assert!(blocks.omega * check <= KEPT_BLOCKS_LIMIT);
    // On 4 A (the same factors) λ_max is 4×: refused.
    let mut a4 = sys.a.clone();
    for v in a4.val.iter_mut() {
        for row in v.iter_mut() {
            for e in row.iter_mut() {
                *e *= 4.0;
            }
        }
    }
    let check4 = blocks.check_lambda_max::<3>(&SymmetricBlockCsr::new(&a4), iterations);
    assert!(
        (check4 - 4.0 * check).abs() <= 1e-9 * check4,
        "{check4} vs {check}"
    );
    assert!(blocks.omega * check4 > KEPT_BLOCKS_LIMIT);
}
