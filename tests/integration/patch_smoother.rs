//! The vertex-patch smoother's fast solves (issue 14, docs/solver.md "Session 7"): the packed
//! Cholesky factor (`PackedCholesky`, rows contiguous for both sweeps, f32 or f64 entries,
//! portable and AVX2 kernels) against the row-major reference `Cholesky`, and the patch
//! smoother built with single-precision factors on the high-contrast fixture: symmetric,
//! positive definite, and the same with either kernel.

use crate::common::{dot, random_spd, Rng};
use mph::linalg::dense::{
    packed_row_start, Cholesky, FactorEntry, PackedCholesky, TriangularKernel,
};
use mph::multigrid::patch::{PatchSmoother, PatchWork};
use mph::solve_system::{read_dump, DumpedSystem};
use std::path::Path;

const FIXTURE: &str = "tests/data/inclusions_2d_small_l4e-2_step3";

/// The kernels this CPU runs (the AVX2 one is skipped, and said so, where it is missing).
fn kernels() -> Vec<TriangularKernel> {
    let mut k = vec![TriangularKernel::Portable];
    if TriangularKernel::Avx2Fma.is_available() {
        k.push(TriangularKernel::Avx2Fma);
    } else {
        eprintln!("no AVX2 + FMA on this CPU: only the portable kernel is checked");
    }
    k
}

/// The packed lower triangle (with the diagonal) of a row-major matrix.
fn packed(a: &[f64], n: usize) -> Vec<f64> {
    let mut p = Vec::with_capacity(packed_row_start(n));
    for i in 0..n {
        p.extend_from_slice(&a[i * n..i * n + i + 1]);
    }
    p
}

/// ‖S (x − y)‖ / ‖S y‖: the error of S x, the unknown of the well-conditioned M Mᵀ + n I.
fn scaled_error(x: &[f64], y: &[f64], s: &[f64]) -> f64 {
    let num: f64 = x
        .iter()
        .zip(y)
        .zip(s)
        .map(|((x, y), s)| (s * (x - y)).powi(2))
        .sum();
    let den: f64 = y.iter().zip(s).map(|(y, s)| (s * y).powi(2)).sum();
    (num / den).sqrt()
}

/// Sizes around the kernels' block lengths (4 and 16) and up to a large patch.
const SIZES: [usize; 12] = [1, 2, 3, 4, 5, 15, 16, 17, 33, 64, 101, 130];

/// With f64 entries the packed solve is the reference solve up to round-off, on every size
/// and with both kernels, for well-conditioned and graded (interface-like) matrices.
#[test]
fn the_packed_solve_equals_the_reference_solve() {
    let mut rng = Rng::new(3);
    for &n in &SIZES {
        for graded in [0.0, 3.0] {
            let (a, s) = random_spd(&mut rng, n, graded);
            let b = rng.vector(n, 1.0);
            let mut reference = b.clone();
            Cholesky::factor(a.clone(), n)
                .unwrap()
                .solve_in_place(&mut reference);
            let f = PackedCholesky::<f64>::factor(&mut packed(&a, n), n).unwrap();
            for kernel in kernels() {
                let mut x = b.clone();
                f.solve_in_place(kernel, &mut x);
                // The unscaled system's condition number is ~5: the two solves agree to a
                // few ulps of it (a wrong row offset or a missed tail entry is O(1)).
                let err = scaled_error(&x, &reference, &s);
                assert!(err < 1e-12, "n = {n}, graded {graded}, {kernel:?}: {err:e}");
            }
        }
    }
}

/// The AVX2 kernel and the portable one give the same solution up to round-off (they sum in
/// another order, with and without fused multiply-adds), for both storage types, and the
/// same factor.
#[test]
fn the_avx2_kernel_equals_the_portable_one() {
    if !TriangularKernel::Avx2Fma.is_available() {
        eprintln!("no AVX2 + FMA on this CPU: nothing to compare");
        return;
    }
    fn check<T: FactorEntry>(rng: &mut Rng) {
        for &n in &SIZES {
            let (a, s) = random_spd(rng, n, 3.0);
            let f = PackedCholesky::<T>::factor(&mut packed(&a, n), n).unwrap();
            let b = rng.vector(n, 1.0);
            let (mut x, mut y) = (b.clone(), b);
            f.solve_in_place(TriangularKernel::Portable, &mut x);
            f.solve_in_place(TriangularKernel::Avx2Fma, &mut y);
            let err = scaled_error(&y, &x, &s);
            assert!(err < 1e-13, "n = {n}: {err:e}");
        }
    }
    let mut rng = Rng::new(5);
    check::<f64>(&mut rng);
    check::<f32>(&mut rng);
    // The factorisation's dot products: the two kernels' factors agree entry by entry.
    for &n in &SIZES {
        let (a, _) = random_spd(&mut rng, n, 3.0);
        let p =
            PackedCholesky::<f64>::factor_with(TriangularKernel::Portable, &mut packed(&a, n), n)
                .unwrap();
        let v =
            PackedCholesky::<f64>::factor_with(TriangularKernel::Avx2Fma, &mut packed(&a, n), n)
                .unwrap();
        for i in 0..n {
            let ((rp, dp), (rv, dv)) = (p.row(i), v.row(i));
            assert!(
                (dp - dv).abs() <= 1e-13 * dp,
                "n = {n}: l_{i}{i} {dp} vs {dv}"
            );
            for (j, (x, y)) in rp.iter().zip(&rv).enumerate() {
                assert!((x - y).abs() <= 1e-12 * dp, "n = {n}: l_{i}{j} {x} vs {y}");
            }
        }
    }
}

/// With f32 entries the solve is the exact (f64) inverse of L̂ L̂ᵀ, L̂ the rounded factor:
/// L̂ L̂ᵀ x = b to round-off, so the patch inverse is symmetric positive definite; L̂ L̂ᵀ is
/// A to single precision only (the rounding is there, and small).
#[test]
fn the_single_precision_solve_inverts_the_rounded_factor() {
    let mut rng = Rng::new(7);
    for &n in &SIZES {
        let (a, _) = random_spd(&mut rng, n, 3.0);
        let f = PackedCholesky::<f32>::factor(&mut packed(&a, n), n).unwrap();
        // L̂ as an f64 matrix, from the stored entries.
        let mut l = vec![0.0; n * n];
        for i in 0..n {
            let (row, d) = f.row(i);
            for (j, v) in row.iter().enumerate() {
                assert_eq!(*v, f64::from(*v as f32), "entry ({i}, {j}) is an f32");
                l[i * n + j] = *v;
            }
            l[i * n + i] = d;
        }
        let llt = |x: &[f64]| -> Vec<f64> {
            let y: Vec<f64> = (0..n)
                .map(|k| (k..n).map(|i| l[i * n + k] * x[i]).sum())
                .collect();
            (0..n)
                .map(|i| (0..=i).map(|k| l[i * n + k] * y[k]).sum())
                .collect()
        };
        for kernel in kernels() {
            let b = rng.vector(n, 1.0);
            let mut x = b.clone();
            f.solve_in_place(kernel, &mut x);
            let r = llt(&x);
            let err =
                (r.iter().zip(&b).map(|(r, b)| (r - b).powi(2)).sum::<f64>() / dot(&b, &b)).sqrt();
            assert!(err < 1e-9, "n = {n}, {kernel:?}: ‖L̂L̂ᵀx − b‖/‖b‖ = {err:e}");
        }
        // Entry by entry, L̂L̂ᵀ − A is of the order of f32 rounding of the factor.
        let mut worst: f64 = 0.0;
        for i in 0..n {
            for j in 0..=i {
                let v: f64 = (0..=j).map(|k| l[i * n + k] * l[j * n + k]).sum();
                let scale = (a[i * n + i] * a[j * n + j]).sqrt();
                worst = worst.max((v - a[i * n + j]).abs() / scale);
            }
        }
        assert!(worst < 1e-5, "n = {n}: L̂L̂ᵀ differs from A by {worst:e}");
        if n >= 4 {
            assert!(
                worst > 1e-12,
                "n = {n}: the factor was not rounded ({worst:e})"
            );
        }
    }
}

#[test]
fn the_packed_factor_rejects_an_indefinite_matrix() {
    // [[1, 2], [2, 1]]: the second pivot is 1 − 4 < 0.
    let err = PackedCholesky::<f32>::factor(&mut [1.0, 2.0, 1.0], 2).unwrap_err();
    assert_eq!(err.index, 1);
    assert!(err.pivot < 0.0);
    let err = PackedCholesky::<f64>::factor(&mut [f64::NAN], 1).unwrap_err();
    assert_eq!(err.index, 0);
}

fn load() -> DumpedSystem<2> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(FIXTURE);
    read_dump::<2>(&path).unwrap_or_else(|e| panic!("{FIXTURE}: {e}"))
}

/// ω M⁻¹ b of a patch smoother (one step from x = 0).
fn smooth(s: &PatchSmoother, sys: &DumpedSystem<2>, b: &[f64]) -> Vec<f64> {
    let mut x = vec![0.0; b.len()];
    s.apply::<2>(&sys.a, b, &mut x, true, &mut PatchWork::default());
    x
}

/// The patch smoother with single-precision factors on the high-contrast fixture (μ ratio
/// 1e3, λ ratio 1e3): M⁻¹ = Σ_p R_pᵀ (L̂_p L̂_pᵀ)⁻¹ R_p is symmetric (yᵀM⁻¹x = xᵀM⁻¹y) and
/// positive definite (xᵀM⁻¹x > 0) on random vectors, and both kernels give it to
/// round-off. A smoothing step reduces the A-norm of the error (ω ≤ 1/λ_max(M⁻¹A)).
#[test]
fn the_single_precision_patch_smoother_is_spd_on_the_fixture() {
    let sys = load();
    let n = sys.a.n * 2;
    let mut s = PatchSmoother::new(&sys.a, &sys.cells, None, 15).unwrap();
    assert!(s.patch_count() > 10);
    assert!(s.omega > 0.0 && s.omega.is_finite());
    let mut rng = Rng::new(13);
    for _ in 0..6 {
        let (x, y) = (rng.vector(n, 1.0), rng.vector(n, 1.0));
        let mut by_kernel = Vec::new();
        for kernel in kernels() {
            s.set_kernel(kernel);
            let (mx, my) = (smooth(&s, &sys, &x), smooth(&s, &sys, &y));
            let (ymx, xmy) = (dot(&y, &mx), dot(&x, &my));
            let scale = (dot(&x, &mx) * dot(&y, &my)).sqrt();
            assert!(
                (ymx - xmy).abs() <= 1e-12 * scale,
                "{kernel:?}: not symmetric ({ymx} vs {xmy})"
            );
            assert!(
                dot(&x, &mx) > 0.0 && dot(&y, &my) > 0.0,
                "{kernel:?}: xᵀM⁻¹x ≤ 0"
            );
            by_kernel.push(mx);
        }
        if let [p, v] = &by_kernel[..] {
            let diff: f64 = p.iter().zip(v).map(|(p, v)| (p - v).powi(2)).sum();
            assert!(diff.sqrt() <= 1e-10 * dot(p, p).sqrt(), "kernels differ");
        }
    }
    // Error e = x* − x of A x = b from x = 0 with b = A x*: one step must not increase
    // ‖e‖_A (it would with a wrong patch inverse or a too large ω).
    s.set_kernel(TriangularKernel::best());
    let xs = rng.vector(n, 1.0);
    let mut b = vec![0.0; n];
    sys.a.spmv(&xs, &mut b);
    let x = smooth(&s, &sys, &b);
    let e: Vec<f64> = xs.iter().zip(&x).map(|(a, b)| a - b).collect();
    let mut ae = vec![0.0; n];
    sys.a.spmv(&e, &mut ae);
    let mut axs = vec![0.0; n];
    sys.a.spmv(&xs, &mut axs);
    let (after, before) = (dot(&e, &ae), dot(&xs, &axs));
    assert!(after < 0.9 * before, "‖e‖²_A {before:e} → {after:e}");
}

/// An entry beyond the f32 range is saturated, not turned into infinity: the solve stays
/// finite and (L̂L̂ᵀ)⁻¹ positive definite (no NaN carried into the smoother).
#[test]
fn the_single_precision_factor_saturates_instead_of_overflowing() {
    // l_21 = 5e39 > f32::MAX; l_22 = √(1e80 − 2.5e79) stays f64.
    let f = PackedCholesky::<f32>::factor(&mut [1.0, 5e39, 1e80], 2).unwrap();
    assert_eq!(f.row(1).0[0], f64::from(f32::MAX));
    let mut rng = Rng::new(17);
    for kernel in kernels() {
        for _ in 0..4 {
            let b = [rng.vector(1, 1.0)[0], 1e40 * rng.vector(1, 1.0)[0]];
            let mut x = b.to_vec();
            f.solve_in_place(kernel, &mut x);
            assert!(x.iter().all(|v| v.is_finite()), "{kernel:?}: {x:?}");
            assert!(dot(&x, &b) > 0.0, "{kernel:?}: bᵀ(L̂L̂ᵀ)⁻¹b ≤ 0");
        }
    }
}
