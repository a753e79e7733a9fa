//! The affine hierarchy's coarsest level (docs/solver.md "Material contrast in 2D: time per
//! step (session 16)"): `coarsest_size` counts aggregates there (1 + D block rows each), so
//! the nearly dense last affine level is solved directly instead of smoothed and coarsened
//! once more, and that level's dense factor is the packed one (AVX2 solves). Checked: where
//! the coarsening stops with either coarse space (the constant one as before), the packed
//! factor solves as the row-major one to round-off, the affine cycle built this way is SPD,
//! and on the high-contrast fixture it needs no more iterations than the deeper hierarchy
//! the old rule built.

use crate::common::{assert_symmetric_positive, dot, random_spd, Rng};
use mph::linalg::dense::{Cholesky, TriangularKernel};
use mph::linalg::{cg, CgParams, CgWorkspace};
use mph::multigrid::affine::AffineModes;
use mph::multigrid::{CoarseModes, Cycle, MgPreconditioner, Multigrid, MultigridParams};
use mph::solve_system::{read_dump, DumpedSystem};
use std::path::Path;

const FIXTURE: &str = "tests/data/inclusions_2d_small_l4e-2_step3";

fn load() -> DumpedSystem<2> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(FIXTURE);
    read_dump::<2>(&path).unwrap_or_else(|e| panic!("{FIXTURE}: {e}"))
}

/// The shipped contrast response's multigrid (`sa-cheb-mgcg` with the vertex patches, affine
/// modes and the W-cycle) with `coarsest_size` and `modes`.
fn contrast_params(coarsest_size: usize, modes: CoarseModes) -> MultigridParams {
    MultigridParams {
        patch_smoother: true,
        coarse_modes: modes,
        cycle: Cycle::W,
        coarsest_size,
        ..MultigridParams::smoothed_chebyshev()
    }
}

fn build(sys: &DumpedSystem<2>, params: &MultigridParams) -> Multigrid<2> {
    Multigrid::build_at_positions(&sys.a, &sys.a, &sys.cells, Some(&sys.positions), params)
        .unwrap_or_else(|e| panic!("{params:?}: {e:?}"))
}

/// Affine: every smoothed coarse level has more than (1 + D) · coarsest_size block rows and
/// the coarsest at most that; constant: the same with coarsest_size itself (the rule before
/// session 16). The fine level is a particle level either way (coarsest_size rows).
#[test]
fn coarsening_stops_at_coarsest_size_aggregates() {
    let sys = load();
    let modes_per_aggregate = AffineModes::<2>::MODES;
    for coarsest in [4, 8, 16, 40] {
        for (modes, limit) in [
            (CoarseModes::Affine, coarsest * modes_per_aggregate),
            (CoarseModes::Constant, coarsest),
        ] {
            let mg = build(&sys, &contrast_params(coarsest, modes));
            let rows: Vec<usize> = mg.sizes.iter().map(|s| s.0).collect();
            let label = format!("{modes:?}, coarsest_size {coarsest}: rows {rows:?}");
            assert!(rows.len() >= 2, "{label}: the fixture coarsens");
            let last = *rows.last().unwrap();
            assert!(last <= limit, "{label}: the coarsest level is over {limit}");
            for &r in &rows[1..rows.len() - 1] {
                assert!(
                    r > limit,
                    "{label}: a smoothed coarse level of {r} ≤ {limit}"
                );
            }
            assert_eq!(mg.coarse.size(), last * 2, "{label}: the factor's size");
            // The packed factor on the affine hierarchies only: the constant ones (the dam
            // breaks) keep the row-major factor and their bits.
            assert_eq!(
                mg.coarse.is_packed(),
                modes == CoarseModes::Affine,
                "{label}"
            );
        }
    }
}

/// The packed factor's solve equals the row-major one to round-off (both kernels, sizes
/// around the kernels' block lengths and up to an affine coarsest level's), solves A x = b
/// to round-off, and refuses an indefinite matrix as the row-major one does.
#[test]
fn the_packed_coarse_factor_solves_as_the_row_major_one() {
    let mut kernels = vec![TriangularKernel::Portable];
    if TriangularKernel::Avx2Fma.is_available() {
        kernels.push(TriangularKernel::Avx2Fma);
    } else {
        eprintln!("no AVX2 + FMA on this CPU: only the portable kernel is checked");
    }
    let mut rng = Rng::new(11);
    for n in [1, 2, 3, 4, 5, 16, 17, 63, 200, 390] {
        for graded in [0.0, 2.0] {
            let (a, _) = random_spd(&mut rng, n, graded);
            let x: Vec<f64> = rng.vector(n, 1.0);
            let b: Vec<f64> = (0..n)
                .map(|i| (0..n).map(|j| a[i * n + j] * x[j]).sum())
                .collect();
            let mut reference = b.clone();
            Cholesky::factor(a.clone(), n)
                .unwrap()
                .solve_in_place(&mut reference);
            for &kernel in &kernels {
                let packed = Cholesky::factor_packed_with(kernel, a.clone(), n).unwrap();
                assert!(packed.is_packed() && packed.size() == n);
                let mut y = b.clone();
                packed.solve_in_place(&mut y);
                let diff: f64 = y.iter().zip(&reference).map(|(p, q)| (p - q).powi(2)).sum();
                let scale = dot(&reference, &reference).max(f64::MIN_POSITIVE);
                assert!(
                    diff.sqrt() <= 1e-9 * scale.sqrt(),
                    "n {n}, graded {graded}, {kernel:?}: packed vs row-major {:.2e}",
                    (diff / scale).sqrt()
                );
                // The residual of the packed solution, relative to b.
                let r: f64 = (0..n)
                    .map(|i| (b[i] - (0..n).map(|j| a[i * n + j] * y[j]).sum::<f64>()).powi(2))
                    .sum();
                assert!(
                    r.sqrt() <= 1e-10 * dot(&b, &b).sqrt(),
                    "n {n}, graded {graded}, {kernel:?}: residual"
                );
            }
        }
    }
    let indefinite = vec![1.0, 2.0, 2.0, 1.0];
    for &kernel in &kernels {
        assert!(Cholesky::factor_packed_with(kernel, indefinite.clone(), 2).is_err());
    }
}

/// The affine cycle with the direct coarsest level stays SPD (yᵀBx = xᵀBy, xᵀBx > 0 on
/// random vectors), and CG with it on the high-contrast fixture converges in no more
/// iterations than with the hierarchy the old rule built (coarsest_size block rows: one
/// level deeper here) — the direct solve of the nearly dense level is exact where the
/// smoothing and one more coarsening were not.
#[test]
fn the_direct_affine_coarsest_level_keeps_the_cycle_spd_and_the_iterations() {
    let sys = load();
    let n = sys.a.n * 2;
    let solve = |params: &MultigridParams| {
        let mut mg = build(&sys, params);
        let depth = mg.sizes.len();
        let mut pre = MgPreconditioner {
            fine: &sys.a,
            mg: &mut mg,
        };
        assert_symmetric_positive(&mut pre, n, 7, 4, "the affine cycle");
        let mut x = sys.x0.clone();
        let cg_params = CgParams {
            tolerance: 1e-6,
            max_iterations: 2000,
        };
        let info = cg(
            &sys.a,
            &mut pre,
            &sys.b,
            &mut x,
            &cg_params,
            &mut CgWorkspace::default(),
        )
        .expect("CG converges");
        (info.iterations, depth)
    };
    for coarsest in [8, 16] {
        let (new, new_depth) = solve(&contrast_params(coarsest, CoarseModes::Affine));
        // The old rule's hierarchy: coarsening an affine level down to coarsest_size block
        // rows is what coarsest_size / (1 + D) aggregates asks for now.
        let old_rule = (coarsest / AffineModes::<2>::MODES).max(1);
        let (old, old_depth) = solve(&contrast_params(old_rule, CoarseModes::Affine));
        eprintln!(
            "coarsest_size {coarsest}: {new} iterations ({new_depth} levels), \
             old rule {old} ({old_depth} levels)"
        );
        assert!(new_depth <= old_depth, "{new_depth} vs {old_depth} levels");
        assert!(new <= old + 1, "{new} iterations against {old}");
    }
}
