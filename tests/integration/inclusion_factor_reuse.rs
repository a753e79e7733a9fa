//! The inclusions' block factors kept through a kept hierarchy's reuses (`[multigrid]
//! keep_inclusion_factors`, `PatchSmoother::reindex`), docs/solver.md "Material contrast in
//! 3D": on the small 3D inclusions case of `rigid_deflation`, a hierarchy built at step 1 and
//! refreshed at step 5 keeps the step-1 factors for the same particles, its cycle stays
//! symmetric positive definite for the step-5 A, the kept ω stays well inside the convergent
//! range (ω λ_max(M⁻¹A) < 2), and the iterations stay at the refactored ones.

use super::rigid_deflation::small_case;
use crate::common;

use mph::linalg::block_csr::BlockCsr;
use mph::linalg::{CgParams, Preconditioner};
use mph::multigrid::hierarchy::LevelSmoother;
use mph::multigrid::patch::PatchSmoother;
use mph::multigrid::{ContrastResponse, MgPreconditioner, Multigrid, MultigridParams};
use mph::simulation::Simulation;
use mph::solver::{LinearSolver, Method};

/// One step's system: A, b, the cell, position and stable id of every row.
struct Step {
    a: BlockCsr<3>,
    b: Vec<f64>,
    cells: Vec<[u32; 3]>,
    x: Vec<[f64; 3]>,
    ids: Vec<u32>,
}

fn system_after(steps: usize) -> Step {
    let mut sim: Simulation<3> = common::build::<3>(&small_case(), &[]);
    common::run_steps(&mut sim, steps);
    sim.prepare_step().expect("a prepared step");
    sim.ensure_matrix();
    let (a, b) = sim.system();
    let x = sim
        .fluid
        .particle
        .iter()
        .map(|&p| sim.particles.x[p as usize])
        .collect();
    Step {
        a: a.clone(),
        b: b.to_vec(),
        cells: sim.row_cells(),
        x,
        ids: sim.row_ids(),
    }
}

/// The 3D contrast response's parameters (deflation and inclusion blocks).
fn params(keep: bool) -> MultigridParams {
    MultigridParams {
        material_contrast: ContrastResponse::Off,
        rigid_deflation: true,
        inclusion_blocks: true,
        keep_inclusion_factors: keep,
        ..MultigridParams::smoothed_chebyshev()
    }
}

fn blocks_of(mg: &Multigrid<3>) -> &PatchSmoother {
    match &mg.levels[0].smoother {
        LevelSmoother::Blocks(_, b) => b,
        other => panic!("no inclusion blocks: {other:?}"),
    }
}

/// CG iterations of two solves with one solver (the second reuses the first's hierarchy).
fn iterations_built_then_kept(first: &Step, second: &Step, keep: bool) -> (usize, usize) {
    let mut solver = LinearSolver::new(
        Method::SaChebMgcg,
        CgParams {
            tolerance: 1e-6,
            max_iterations: 2000,
        },
        Some(params(keep)),
    );
    let mut counts = [0; 2];
    for (k, s) in [first, second].into_iter().enumerate() {
        let mut x = vec![0.0; s.b.len()];
        let report = solver
            .solve_at(&s.a, &s.cells, Some(&s.x), &s.ids, &s.b, &mut x)
            .expect("converges");
        assert!(!report.fallback);
        assert_eq!(report.rebuilt, k == 0, "built once, then kept (solve {k})");
        let r = common::matvec(&s.a, &x);
        let res: f64 = r
            .iter()
            .zip(&s.b)
            .map(|(p, q)| (p - q) * (p - q))
            .sum::<f64>()
            .sqrt();
        assert!(res <= 1.01e-6 * common::norm(&s.b), "{res}");
        counts[k] = report.iterations;
    }
    (counts[0], counts[1])
}

/// A hierarchy built at step 1, refreshed for the system `steps` steps later: whether the
/// blocks were kept (the step-1 factors, in the build's order, on the same particles), ω
/// λ_max(M⁻¹A) of the resulting blocks for the current A, and the refreshed hierarchy.
fn refreshed(first: &Step, later: &Step) -> (bool, f64, Multigrid<3>) {
    let p = params(true);
    let mut mg =
        Multigrid::build_at_positions(&first.a, &first.a, &first.cells, Some(&first.x), &p)
            .expect("SPD hierarchy");
    let built_p = mg.levels[0].p.clone();
    let built = blocks_of(&mg).clone();
    assert_eq!(built.patch_count(), 8, "one block per inclusion");
    let ids_of = |b: &PatchSmoother, ids: &[u32]| -> Vec<Vec<u32>> {
        (0..b.patch_count())
            .map(|k| b.patch_rows(k).iter().map(|&i| ids[i as usize]).collect())
            .collect()
    };
    let built_ids = ids_of(&built, &first.ids);
    // Build row of each current row, by stable id.
    let mut row_of_id = vec![u32::MAX; first.ids.iter().max().map_or(0, |&m| m as usize + 1)];
    for (r, &id) in first.ids.iter().enumerate() {
        row_of_id[id as usize] = r as u32;
    }
    let build_row: Vec<u32> = later.ids.iter().map(|&id| row_of_id[id as usize]).collect();
    assert!(build_row.iter().all(|&r| r != u32::MAX));
    mg.refresh_fine_level_at(
        &later.a,
        &later.a,
        &later.cells,
        Some(&later.x),
        &built_p,
        &build_row,
    )
    .expect("refresh");
    let now = blocks_of(&mg);
    // Kept: the same particles in the factors' order (a refactored block's rows are sorted
    // by the current rows instead).
    let kept = ids_of(now, &later.ids) == built_ids;
    let omega_lambda = now.omega * now.estimate_lambda_max(&later.a, 30);
    (kept, omega_lambda, mg)
}

fn assert_spd(mg: &mut Multigrid<3>, a: &BlockCsr<3>) {
    let n = a.scalar_rows();
    let mut rng = common::Rng::new(11);
    for _ in 0..4 {
        let x = rng.vector(n, 1.0);
        let y = rng.vector(n, 1.0);
        let (mut bx, mut by) = (vec![0.0; n], vec![0.0; n]);
        let mut pre = MgPreconditioner { fine: a, mg };
        pre.apply(&x, &mut bx);
        pre.apply(&y, &mut by);
        let (ybx, xby) = (common::dot(&y, &bx), common::dot(&x, &by));
        let scale = common::norm(&x) * common::norm(&bx);
        assert!((ybx - xby).abs() <= 1e-9 * scale, "{ybx} vs {xby}");
        assert!(common::dot(&x, &bx) > 0.0);
    }
}

/// One step after the build the factors are kept (the same particles, the step-1 factors);
/// four steps after it the current A has left them behind (ω λ_max(M₁⁻¹A₅) ≈ 3.3 measured,
/// a divergent block step) and they are refactored. Either way the refreshed blocks leave
/// ω λ_max(M⁻¹A) within the limit and the cycle symmetric positive definite.
#[test]
fn kept_inclusion_factors_follow_the_particles_while_they_converge() {
    let first = system_after(0);
    for (steps, expect_kept) in [(1, true), (4, false)] {
        let later = system_after(steps);
        assert_eq!(first.a.n, later.a.n, "the same fluid particles");
        let (kept, omega_lambda, mut mg) = refreshed(&first, &later);
        eprintln!(
            "{steps} step(s) after the build: kept {kept}, omega * lambda_max {omega_lambda:.3}"
        );
        assert_eq!(
            kept, expect_kept,
            "{steps} step(s): omega * lambda {omega_lambda}"
        );
        assert!(
            omega_lambda <= mph::multigrid::hierarchy::KEPT_BLOCKS_LIMIT * 1.01,
            "{omega_lambda}"
        );
        assert_spd(&mut mg, &later.a);
    }
}

/// Through the solver (the kept hierarchy mapped by particle ids): keeping the factors costs
/// no more than a few iterations against refactoring them, and meets the issue's ≤ 60.
#[test]
fn kept_inclusion_factors_keep_the_iterations() {
    let first = system_after(0);
    let later = system_after(4);
    let (built, kept) = iterations_built_then_kept(&first, &later, true);
    let (built2, refactored) = iterations_built_then_kept(&first, &later, false);
    eprintln!("step 1 {built} / {built2}, step 5 kept factors {kept}, refactored {refactored}");
    assert_eq!(built, built2, "the build is the same");
    assert!(kept <= 60, "{kept}");
    assert!(kept <= refactored + 5, "{kept} vs {refactored}");
}
