//! Properties the multigrid preconditioners must have for CG to be valid and useful:
//! R = Pᵀ, Galerkin coarse operators, symmetric positive definite cycles, and iteration
//! counts far below plain CG — on real dam-break systems (2D and 3D) and on a synthetic
//! problem independent of the physics.

use crate::common::{build, dot, run_steps, Rng, DAM_BREAK_2D, DAM_BREAK_3D};
use mph::linalg::block_csr::BlockCsr;
use mph::linalg::{cg, CgParams, CgWorkspace, Identity, Preconditioner};
use mph::multigrid::hierarchy::aggregate;
use mph::multigrid::{MgPreconditioner, Multigrid, MultigridParams};

fn presets() -> Vec<(&'static str, MultigridParams)> {
    vec![
        ("paper", MultigridParams::paper()),
        ("smoothed_chebyshev", MultigridParams::smoothed_chebyshev()),
        ("patch_w", MultigridParams::patch_w()),
    ]
}

fn spmv<const D: usize>(a: &BlockCsr<D>, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; a.n * D];
    a.spmv(x, &mut y);
    y
}

/// Checks R = Pᵀ, A_c = Pᵀ A P (through random vectors) and symmetry on every level.
fn check_hierarchy<const D: usize>(a: &BlockCsr<D>, mg: &Multigrid<D>, rng: &mut Rng) {
    // The coarse operators as the cycle holds them (triangles), expanded to full rows.
    let ops: Vec<BlockCsr<D>> = (0..mg.levels.len())
        .map(|k| mg.coarse_operator(k))
        .collect();
    let mut fine = a;
    for (k, level) in mg.levels.iter().enumerate() {
        let coarse = &ops[k];
        // R = Pᵀ: xᵀ (P y) = (R x)ᵀ y.
        let x = rng.vector(level.p.n * D, 1.0);
        let y = rng.vector(level.p.ncols * D, 1.0);
        let lhs = dot(&x, &spmv(&level.p, &y));
        let rhs = dot(&spmv(&level.pt, &x), &y);
        assert!(
            (lhs - rhs).abs() <= 1e-12 * lhs.abs().max(1.0),
            "level {k}: R ≠ Pᵀ"
        );
        // Galerkin: y_cᵀ A_c x_c = (P y_c)ᵀ A (P x_c).
        let xc = rng.vector(coarse.n * D, 1.0);
        let yc = rng.vector(coarse.n * D, 1.0);
        let direct = dot(&yc, &spmv(coarse, &xc));
        let through = dot(&spmv(&level.p, &yc), &spmv(fine, &spmv(&level.p, &xc)));
        assert!(
            (direct - through).abs() <= 1e-10 * through.abs().max(direct.abs()),
            "level {}: A_c ≠ Pᵀ A P ({direct} vs {through})",
            k + 1
        );
        // Symmetry needs no check: the cycle holds A_c as its upper triangle, and the
        // Galerkin check above (independent x_c, y_c) tests both halves of its expansion.
        // The cycle multiplies with the upper-triangle copy: the same operator.
        let full = spmv(coarse, &xc);
        let mut upper = vec![0.0; full.len()];
        mg.ops_upper[k].spmv(&xc, &mut upper);
        let scale = full.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        for (p, q) in full.iter().zip(&upper) {
            assert!(
                (p - q).abs() <= 1e-11 * scale,
                "level {}: {p} vs {q}",
                k + 1
            );
        }
        fine = coarse;
    }
}

/// B = one cycle must be symmetric and positive definite (CG's requirement).
fn check_spd_preconditioner<const D: usize>(
    a: &BlockCsr<D>,
    mg: &mut Multigrid<D>,
    rng: &mut Rng,
    name: &str,
) {
    let n = a.n * D;
    let mut pre = MgPreconditioner { fine: a, mg };
    for _ in 0..5 {
        let x = rng.vector(n, 1.0);
        let y = rng.vector(n, 1.0);
        let mut bx = vec![0.0; n];
        let mut by = vec![0.0; n];
        pre.apply(&x, &mut bx);
        pre.apply(&y, &mut by);
        let (ybx, xby) = (dot(&y, &bx), dot(&x, &by));
        let scale = (dot(&x, &bx) * dot(&y, &by)).sqrt();
        assert!(
            (ybx - xby).abs() <= 1e-9 * scale,
            "{name}: cycle not symmetric: yᵀBx = {ybx}, xᵀBy = {xby}"
        );
        assert!(dot(&x, &bx) > 0.0, "{name}: xᵀBx ≤ 0");
    }
}

fn iterations<const D: usize>(a: &BlockCsr<D>, pre: &mut dyn Preconditioner, b: &[f64]) -> usize {
    let mut x = vec![0.0; b.len()];
    let params = CgParams {
        tolerance: 1e-6,
        max_iterations: 5000,
    };
    cg(a, pre, b, &mut x, &params, &mut CgWorkspace::default())
        .expect("CG converges")
        .iterations
}

fn check_dam_break<const D: usize>(text: &str, overrides: &[&str], max_ratio: f64) {
    let mut sim = build::<D>(text, overrides);
    run_steps(&mut sim, 3);
    sim.prepare_step().expect("prepared step");
    let cells = sim.row_cells();
    sim.ensure_matrix();
    let (a, b) = sim.system();
    let mut rng = Rng::new(11);
    let plain = iterations(a, &mut Identity, b);
    for (name, params) in presets() {
        if D == 3 && params.patch_smoother {
            continue; // 3D patches are ~1,000 unknowns: not a configuration we offer in 3D
        }
        let mut mg = Multigrid::build(a, &cells, &params).expect("SPD hierarchy");
        assert!(!mg.levels.is_empty(), "{name}: at least two levels");
        check_hierarchy(a, &mg, &mut rng);
        check_spd_preconditioner(a, &mut mg, &mut rng, name);
        let its = iterations(
            a,
            &mut MgPreconditioner {
                fine: a,
                mg: &mut mg,
            },
            b,
        );
        assert!(
            (its as f64) < max_ratio * plain as f64,
            "{name}: {its} iterations vs {plain} for plain CG"
        );
    }
}

#[test]
fn multigrid_on_the_2d_dam_break_is_spd_and_beats_cg() {
    // At l = 5e-4 plain CG needs ~1,000 iterations; every variant should need < 1/4 of that.
    check_dam_break::<2>(DAM_BREAK_2D, &["spacing=5e-4", "time_step=5e-4"], 0.25);
}

#[test]
fn multigrid_on_the_3d_dam_break_is_spd_and_beats_cg() {
    check_dam_break::<3>(DAM_BREAK_3D, &["spacing=2e-3", "time_step=2e-3"], 0.5);
}

#[test]
fn jacobi_damping_two_thirds_would_diverge_on_these_matrices() {
    // docs/solver.md: ρ(D⁻¹A) ≈ 5, so ω = 2/3 gives |1 − ωρ| > 1 — the
    // reason the damping is derived from the spectral estimate. Checked by running the
    // Jacobi error iteration e ← (I − ω D⁻¹A) e itself, not by arithmetic on ρ.
    use mph::multigrid::smoother::Spectrum;
    let mut sim = build::<2>(DAM_BREAK_2D, &[]);
    run_steps(&mut sim, 2);
    let a = &sim.assembly.matrix;
    let spectrum = Spectrum::of(a, 15);
    assert!(
        spectrum.rho > 3.0 && spectrum.rho < 8.0,
        "ρ(D⁻¹A) = {}",
        spectrum.rho
    );
    let growth = |omega: f64| {
        let mut rng = Rng::new(5);
        let mut e = rng.vector(a.n * 2, 1.0);
        let start = dot(&e, &e).sqrt();
        for _ in 0..60 {
            let ae = spmv(a, &e);
            for (k, v) in e.iter_mut().enumerate() {
                *v -= omega * spectrum.inv_diag[k] * ae[k];
            }
        }
        dot(&e, &e).sqrt() / start
    };
    let two_thirds = growth(2.0 / 3.0);
    let derived = growth(4.0 / (3.0 * spectrum.rho));
    assert!(
        two_thirds > 1e3,
        "ω = 2/3 must blow the error up: ×{two_thirds:.3e}"
    );
    assert!(derived < 1.0, "ω = 4/(3ρ) must not: ×{derived:.3e}");
}

#[test]
fn aggregation_groups_cells_and_merges_2_by_2() {
    let cells: Vec<[u32; 2]> = vec![[0, 0], [0, 0], [1, 0], [2, 0], [3, 1], [1, 1]];
    let (agg, coarse) = aggregate(&cells, 0);
    assert_eq!(agg, vec![0, 0, 1, 2, 4, 3]);
    assert_eq!(coarse, vec![[0, 0], [1, 0], [2, 0], [1, 1], [3, 1]]);
    let (agg2, coarse2) = aggregate(&coarse, 1);
    assert_eq!(agg2, vec![0, 0, 1, 0, 1]);
    assert_eq!(coarse2, vec![[0, 0], [1, 0]]);
}

/// A D×D-block 2D Laplacian on an m×m grid (5-point, Dirichlet) plus a small mass term,
/// with 2×2 nodes per "cell": a problem the bucket multigrid should solve in an
/// m-independent number of iterations.
fn block_laplacian(m: usize) -> (BlockCsr<2>, Vec<[u32; 2]>) {
    let n = m * m;
    let mut a = BlockCsr::<2> {
        n,
        ncols: n,
        ..Default::default()
    };
    a.row_ptr.push(0);
    let id = |s: f64| [[s, 0.0], [0.0, s]];
    for j in 0..m {
        for i in 0..m {
            let mut entries: Vec<(u32, [[f64; 2]; 2])> = vec![((j * m + i) as u32, id(4.0 + 1e-3))];
            if i > 0 {
                entries.push(((j * m + i - 1) as u32, id(-1.0)));
            }
            if i + 1 < m {
                entries.push(((j * m + i + 1) as u32, id(-1.0)));
            }
            if j > 0 {
                entries.push((((j - 1) * m + i) as u32, id(-1.0)));
            }
            if j + 1 < m {
                entries.push((((j + 1) * m + i) as u32, id(-1.0)));
            }
            entries.sort_by_key(|e| e.0);
            for (c, v) in entries {
                a.col.push(c);
                a.val.push(v);
            }
            a.row_ptr.push(a.col.len());
        }
    }
    let cells = (0..n)
        .map(|r| [((r % m) / 2) as u32, ((r / m) / 2) as u32])
        .collect();
    (a, cells)
}

#[test]
fn synthetic_laplacian_iterations_do_not_grow_with_size() {
    let mut counts = Vec::new();
    for m in [32, 64, 128] {
        let (a, cells) = block_laplacian(m);
        // A smooth right-hand side: the low frequencies are what CG alone is slow on.
        let b: Vec<f64> = (0..a.n * 2).map(|k| 1.0 + 0.1 * (k % 2) as f64).collect();
        let plain = iterations(&a, &mut Identity, &b);
        let mut mg = Multigrid::build(&a, &cells, &MultigridParams::smoothed_chebyshev()).unwrap();
        let mut rng = Rng::new(3);
        check_hierarchy(&a, &mg, &mut rng);
        check_spd_preconditioner(&a, &mut mg, &mut rng, "laplacian");
        let its = iterations(
            &a,
            &mut MgPreconditioner {
                fine: &a,
                mg: &mut mg,
            },
            &b,
        );
        counts.push((m, plain, its));
    }
    // Plain CG grows ~linearly in m; the multigrid count stays nearly flat.
    let (_, p0, m0) = counts[0];
    let (_, p2, m2) = counts[2];
    assert!(
        p2 as f64 > 2.5 * p0 as f64,
        "plain CG should grow: {counts:?}"
    );
    assert!((m2 as f64) < 1.5 * m0 as f64 && m2 < 30, "{counts:?}");
}

#[test]
fn a_cycle_that_loses_definiteness_falls_back_to_jacobi_cg() {
    // Jacobi damping 1.9 with ρ(D⁻¹A) ≈ 5 amplifies the top of the spectrum ~8×: the cycle is
    // indefinite and CG breaks down. The solver must still deliver the solution, flagged.
    use mph::solver::{LinearSolver, Method};
    let mut sim = build::<2>(DAM_BREAK_2D, &[]);
    run_steps(&mut sim, 2);
    sim.prepare_step().expect("prepared step");
    let cells = sim.row_cells();
    sim.ensure_matrix();
    let (a, b) = sim.system();
    let params = MultigridParams {
        damping: Some(1.9),
        ..MultigridParams::paper()
    };
    let cg_params = CgParams {
        tolerance: 1e-8,
        max_iterations: 5000,
    };
    let mut solver = LinearSolver::new(Method::Mgcg, cg_params, Some(params));
    let mut x = sim.last_x0.clone();
    let ids: Vec<u32> = (0..a.n as u32).collect();
    let report = solver
        .solve(a, &cells, &ids, b, &mut x)
        .expect("solved by the fallback");
    assert!(report.fallback, "the fallback must be reported");
    assert_eq!(solver.fallbacks, 1);
    assert!(report.rel_residual < 1e-8);

    // A kept hierarchy that loses definiteness is first replaced by a fresh one. Built on a
    // strongly diagonal matrix (where damping 1.9 is harmless), it is reused for A, fails,
    // is rebuilt (and fails again, the damping being the cause), and the step still solves.
    let mut shifted = a.clone();
    for i in 0..shifted.n {
        let k = shifted.find(i, i).expect("diagonal block");
        for r in 0..2 {
            shifted.val[k][r][r] *= 100.0;
        }
    }
    let params = MultigridParams {
        damping: Some(1.9),
        rebuild_interval: 5,
        ..MultigridParams::paper()
    };
    let mut solver = LinearSolver::new(Method::Mgcg, cg_params, Some(params));
    let mut x = sim.last_x0.clone();
    let first = solver
        .solve(&shifted, &cells, &ids, b, &mut x)
        .expect("the shifted system converges");
    assert!(first.rebuilt && !first.fallback);
    let mut x = sim.last_x0.clone();
    let second = solver
        .solve(a, &cells, &ids, b, &mut x)
        .expect("solved by the fallback");
    assert_eq!(
        solver.hierarchy_builds, 2,
        "the reused hierarchy was replaced"
    );
    assert!(second.rebuilt && second.fallback);
    assert!(second.rel_residual < 1e-8);

    // And the default damping does not need it.
    let mut solver = LinearSolver::new(Method::Mgcg, cg_params, None);
    let mut x = sim.last_x0.clone();
    let report = solver.solve(a, &cells, &ids, b, &mut x).expect("converges");
    assert!(!report.fallback);
}

/// A hierarchy built several steps earlier, re-indexed to the particles' new order, is still
/// an SPD preconditioner for the current matrix and nearly as good as a fresh one; and the
/// solver rebuilds it exactly every `rebuild_interval` steps.
#[test]
fn a_reused_hierarchy_follows_the_particles_and_stays_spd() {
    let overrides = ["spacing=5e-4", "time_step=5e-4"];
    let mut sim = build::<2>(DAM_BREAK_2D, &overrides);
    run_steps(&mut sim, 2);
    sim.prepare_step().expect("prepared step");
    let params = MultigridParams::smoothed_chebyshev();
    let old_ids = sim.row_ids();
    sim.ensure_matrix();
    let (a, _) = sim.system();
    let mut mg = Multigrid::build(a, &sim.row_cells(), &params).expect("SPD hierarchy");
    let built_p = mg.levels[0].p.clone();
    // Eight steps later the particles have moved and been re-sorted.
    run_steps(&mut sim, 8);
    sim.prepare_step().expect("prepared step");
    let ids = sim.row_ids();
    let cells = sim.row_cells();
    assert_ne!(
        ids, old_ids,
        "the rows were re-sorted, so re-indexing is exercised"
    );
    let build_row: Vec<u32> = ids
        .iter()
        .map(|id| {
            old_ids
                .iter()
                .position(|o| o == id)
                .expect("same particles") as u32
        })
        .collect();
    sim.ensure_matrix();
    let (a, b) = sim.system();
    mg.refresh_fine_level(a, a, &cells, &built_p, &build_row)
        .expect("SPD smoother");
    check_spd_preconditioner(a, &mut mg, &mut Rng::new(5), "reused");
    let reused = iterations(
        a,
        &mut MgPreconditioner {
            fine: a,
            mg: &mut mg,
        },
        b,
    );
    let mut fresh_mg = Multigrid::build(a, &cells, &params).expect("SPD hierarchy");
    let fresh = iterations(
        a,
        &mut MgPreconditioner {
            fine: a,
            mg: &mut fresh_mg,
        },
        b,
    );
    assert!(
        reused as f64 <= 1.15 * fresh as f64,
        "reused hierarchy: {reused} iterations, fresh: {fresh}"
    );
    // The re-indexing is what carries the coarse space: rows mapped to the wrong particles
    // (reversed) still give an SPD cycle, but a much weaker one.
    let reversed: Vec<u32> = build_row.iter().rev().copied().collect();
    mg.refresh_fine_level(a, a, &cells, &built_p, &reversed)
        .expect("SPD smoother");
    let scrambled = iterations(
        a,
        &mut MgPreconditioner {
            fine: a,
            mg: &mut mg,
        },
        b,
    );
    assert!(
        scrambled as f64 > 1.3 * reused as f64,
        "re-indexing must matter: {scrambled} vs {reused} iterations"
    );

    // The solver's schedule: built on the first solve, then every 4th.
    let mut sim = build::<2>(
        DAM_BREAK_2D,
        &[overrides[0], overrides[1], "multigrid.rebuild_interval=4"],
    );
    let rebuilt: Vec<bool> = (0..9)
        .map(|_| sim.step().expect("a step").solve.rebuilt)
        .collect();
    let t = true;
    let f = false;
    assert_eq!(rebuilt, [t, f, f, f, t, f, f, f, t]);
    sim.solver.forget_hierarchy();
    assert!(sim.step().expect("a step").solve.rebuilt);
}
