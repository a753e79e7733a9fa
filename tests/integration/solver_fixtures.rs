//! The solvers on small dumped systems under `tests/data` (written by `mph run --dump-system`
//! from the 2D and 3D dam breaks), so that solver properties are tested without running the
//! physics first: every smoother × cycle × prolongator combination must give an SPD cycle
//! and converge far faster than plain CG, and the solution must satisfy the system when its
//! residual is recomputed independently of the solver.

use crate::common::dot;
use mph::linalg::block_csr::BlockCsr;
use mph::linalg::{cg, CgParams, CgWorkspace, Identity, Preconditioner};
use mph::multigrid::{Cycle, MgPreconditioner, Multigrid, MultigridParams, SmootherKind};
use mph::solve_system::{read_dump, DumpedSystem};
use mph::solver::{LinearSolver, Method};
use std::path::Path;

const FIXTURE_2D: &str = "tests/data/dam_break_2d_l2e-3_step3";
const FIXTURE_3D: &str = "tests/data/dam_break_3d_l5e-3_step3";

fn load<const D: usize>(dir: &str) -> DumpedSystem<D> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(dir);
    read_dump::<D>(&path).unwrap_or_else(|e| panic!("{dir}: {e}"))
}

fn spmv<const D: usize>(a: &BlockCsr<D>, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; a.n * D];
    a.spmv(x, &mut y);
    y
}

/// ‖b − A x‖ / ‖b‖ with the full block-CSR product (not the solver's triangle product).
fn true_residual<const D: usize>(a: &BlockCsr<D>, b: &[f64], x: &[f64]) -> f64 {
    let ax = spmv(a, x);
    let r: Vec<f64> = b.iter().zip(&ax).map(|(b, ax)| b - ax).collect();
    (dot(&r, &r) / dot(b, b)).sqrt()
}

const TOLERANCE: f64 = 1e-6;

fn pcg<const D: usize>(sys: &DumpedSystem<D>, pre: &mut dyn Preconditioner) -> usize {
    let mut x = sys.x0.clone();
    let params = CgParams {
        tolerance: TOLERANCE,
        max_iterations: 5000,
    };
    let info = cg(
        &sys.a,
        pre,
        &sys.b,
        &mut x,
        &params,
        &mut CgWorkspace::default(),
    )
    .expect("CG converges");
    let r = true_residual(&sys.a, &sys.b, &x);
    // CG's recurrence residual drifts from the true one by round-off only.
    assert!(
        r < 1.5 * TOLERANCE,
        "true residual {r:.3e} after {} its",
        info.iterations
    );
    info.iterations
}

/// yᵀBx = xᵀBy and xᵀBx > 0 on random vectors: what CG needs of a preconditioner.
fn assert_spd<const D: usize>(a: &BlockCsr<D>, mg: &mut Multigrid<D>, label: &str) {
    let n = a.n * D;
    let mut pre = MgPreconditioner { fine: a, mg };
    crate::common::assert_symmetric_positive(&mut pre, n, 17, 4, &format!("{label}: cycle"));
}

/// Every combination on one fixture; returns (label, iterations) for the report.
/// Largest accepted iterations / plain-CG iterations: from the counts measured when the
/// fixtures were made (2D / 3D: Jacobi 0.41 / 0.52, l1-Jacobi 0.53 / 0.65, Chebyshev 0.24 /
/// 0.37, vertex patches 0.09), with ~15 % headroom. Jacobi-CG itself is at 1.0 / 1.17.
fn max_ratio(smoother: SmootherKind, patch: bool) -> f64 {
    match (patch, smoother) {
        (true, _) => 0.15,
        (false, SmootherKind::Jacobi) => 0.6,
        (false, SmootherKind::L1Jacobi) => 0.75,
        (false, SmootherKind::Chebyshev) => 0.45,
    }
}

fn combinations<const D: usize>(dir: &str) -> Vec<(String, usize)> {
    let sys = load::<D>(dir);
    let plain = pcg(&sys, &mut Identity);
    let mut seen = Vec::new();
    let patches: &[bool] = if D == 2 { &[false, true] } else { &[false] };
    for smoother in [
        SmootherKind::Jacobi,
        SmootherKind::L1Jacobi,
        SmootherKind::Chebyshev,
    ] {
        for cycle in [Cycle::V, Cycle::W] {
            for smoothed_levels in [0, usize::MAX] {
                for &patch_smoother in patches {
                    let params = MultigridParams {
                        smoother,
                        cycle,
                        smoothed_levels,
                        patch_smoother,
                        // Small fixtures: keep several levels so the cycle is exercised.
                        coarsest_size: 4,
                        ..MultigridParams::paper()
                    };
                    let label = format!(
                        "{dir}: {} {cycle:?}-cycle smoothed_levels={} patch={patch_smoother}",
                        smoother.name(),
                        smoothed_levels.min(99)
                    );
                    let mut mg =
                        Multigrid::build(&sys.a, &sys.cells, &params).expect("SPD hierarchy");
                    assert!(!mg.levels.is_empty(), "{label}: at least two levels");
                    assert_spd(&sys.a, &mut mg, &label);
                    let its = pcg(
                        &sys,
                        &mut MgPreconditioner {
                            fine: &sys.a,
                            mg: &mut mg,
                        },
                    );
                    assert!(
                        (its as f64) < max_ratio(smoother, patch_smoother) * plain as f64,
                        "{label}: {its} iterations, plain CG {plain}"
                    );
                    seen.push((label, its));
                }
            }
        }
    }
    eprintln!("plain CG: {plain}");
    for (l, its) in &seen {
        eprintln!("{l}: {its}");
    }
    seen
}

#[test]
fn every_smoother_cycle_and_prolongator_is_spd_and_beats_cg_in_2d() {
    let seen = combinations::<2>(FIXTURE_2D);
    assert_eq!(seen.len(), 24);
}

#[test]
fn every_smoother_cycle_and_prolongator_is_spd_and_beats_cg_in_3d() {
    let seen = combinations::<3>(FIXTURE_3D);
    assert_eq!(seen.len(), 12);
}

/// Each named method through `LinearSolver` (what `mph run` and `mph solve-system` use),
/// checked against an independently computed residual, with iteration counts that pin the
/// shipped solver's quality on these systems.
#[test]
fn named_methods_solve_the_fixtures() {
    fn check<const D: usize>(dir: &str, bounds: &[(Method, usize)]) {
        let sys = load::<D>(dir);
        let ids: Vec<u32> = (0..sys.a.n as u32).collect();
        for &(method, bound) in bounds {
            let params = CgParams {
                tolerance: TOLERANCE,
                max_iterations: 5000,
            };
            let mut solver = LinearSolver::<D>::new(method, params, None);
            let mut x = sys.x0.clone();
            let report = solver
                .solve(&sys.a, &sys.cells, &ids, &sys.b, &mut x)
                .unwrap_or_else(|e| panic!("{dir} {}: {e}", method.name()));
            assert!(!report.fallback, "{dir} {}: no fallback", method.name());
            let r = true_residual(&sys.a, &sys.b, &x);
            assert!(
                r < 1.5 * TOLERANCE,
                "{dir} {}: residual {r:.3e}",
                method.name()
            );
            assert!(
                report.iterations <= bound,
                "{dir} {}: {} iterations > {bound}",
                method.name(),
                report.iterations
            );
        }
    }
    check::<2>(
        FIXTURE_2D,
        &[
            (Method::Cg, 260),
            (Method::JacobiCg, 260),
            (Method::SaChebMgcg, 45),
        ],
    );
    check::<3>(
        FIXTURE_3D,
        &[
            (Method::Cg, 150),
            (Method::JacobiCg, 170),
            (Method::SaChebMgcg, 45),
        ],
    );
}
