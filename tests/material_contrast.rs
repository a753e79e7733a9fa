//! The multigrid under material contrast (issue 14): near-rigid inclusions (μ = 1e6 Pa·s) in a
//! matrix a thousand times softer. The fixture `tests/data/inclusions_2d_small_l4e-2_step3` is a
//! dumped system of the 3 × 3 lower-left squares of `cases/inclusions_2d.toml` (its `case.toml`
//! says how it was made). Checked here: the affine coarse modes reproduce every affine field
//! exactly, the cycle with them stays SPD, and they cut the iterations below a bound the
//! constant (piecewise-constant bucket) coarse space does not reach.

mod common;

use common::{dot, Rng};
use mph::linalg::block_csr::BlockCsr;
use mph::linalg::{cg, CgParams, CgWorkspace, Preconditioner};
use mph::multigrid::affine::AffineModes;
use mph::multigrid::hierarchy::aggregate;
use mph::multigrid::{CoarseModes, MgPreconditioner, Multigrid, MultigridParams};
use mph::solve_system::{read_dump, DumpedSystem};
use mph::solver::{LinearSolver, Method};
use std::path::Path;

const FIXTURE: &str = "tests/data/inclusions_2d_small_l4e-2_step3";
const TOLERANCE: f64 = 1e-6;

fn load() -> DumpedSystem<2> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join(FIXTURE);
    read_dump::<2>(&path).unwrap_or_else(|e| panic!("{FIXTURE}: {e}"))
}

fn spmv<const D: usize>(p: &BlockCsr<D>, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; p.n * D];
    p.spmv(x, &mut y);
    y
}

/// Iterations of a named method with `modes`, the solution checked by an independent residual.
fn iterations(sys: &DumpedSystem<2>, method: Method, modes: CoarseModes, coarsest: usize) -> usize {
    let mut params = method.multigrid_preset().expect("a multigrid method");
    params.coarse_modes = modes;
    params.coarsest_size = coarsest;
    let cg_params = CgParams {
        tolerance: TOLERANCE,
        max_iterations: 5000,
    };
    let mut solver = LinearSolver::<2>::new(method, cg_params, Some(params));
    let ids: Vec<u32> = (0..sys.a.n as u32).collect();
    let mut x = sys.x0.clone();
    let report = solver
        .solve_at(
            &sys.a,
            &sys.cells,
            Some(&sys.positions),
            &ids,
            &sys.b,
            &mut x,
        )
        .unwrap_or_else(|e| panic!("{} {modes:?}: {e}", method.name()));
    assert!(!report.fallback, "{} {modes:?}: no fallback", method.name());
    let ax = spmv(&sys.a, &x);
    let r: Vec<f64> = sys.b.iter().zip(&ax).map(|(b, ax)| b - ax).collect();
    let rel = (dot(&r, &r) / dot(&sys.b, &sys.b)).sqrt();
    assert!(
        rel < 1.5 * TOLERANCE,
        "{} {modes:?}: residual {rel:.3e}",
        method.name()
    );
    report.iterations
}

/// Measured when the fixture was made (default coarsest size: two levels / coarsest 8:
/// five levels): patch-mgcg 62 / 67 with constant modes, 25 / 50 with affine ones;
/// sa-cheb-mgcg (the shipped solver) 429 / 442 constant, 264 / 307 affine.
#[test]
fn affine_coarse_modes_cut_the_iterations_under_contrast() {
    let sys = load();
    let patch = |modes, coarsest| iterations(&sys, Method::PatchMgcg, modes, coarsest);
    let sa = |modes, coarsest| iterations(&sys, Method::SaChebMgcg, modes, coarsest);
    let (patch_const, patch_affine) = (
        patch(CoarseModes::Constant, 128),
        patch(CoarseModes::Affine, 128),
    );
    let (sa_const, sa_affine) = (sa(CoarseModes::Constant, 128), sa(CoarseModes::Affine, 128));
    eprintln!("two levels: patch {patch_const} → {patch_affine}, sa-cheb {sa_const} → {sa_affine}");
    // The bound the constant coarse space fails, with either smoother.
    assert!(patch_affine <= 35, "patch-mgcg affine: {patch_affine}");
    assert!(
        patch_const > 35 && sa_const > 35,
        "{patch_const}, {sa_const}"
    );
    assert!(
        (sa_affine as f64) < 0.75 * sa_const as f64,
        "sa-cheb-mgcg: affine {sa_affine} vs constant {sa_const}"
    );
    // A deep hierarchy (the affine modes carried through four coarsenings) keeps the gain.
    let (deep_const, deep_affine) = (
        patch(CoarseModes::Constant, 8),
        patch(CoarseModes::Affine, 8),
    );
    eprintln!("five levels: patch {deep_const} → {deep_affine}");
    assert!(
        deep_affine <= 58 && deep_const > 58,
        "{deep_const} → {deep_affine}"
    );
}

/// yᵀBx = xᵀBy and xᵀBx > 0 on random vectors, for the affine hierarchy with and without
/// prolongator smoothing, point and patch smoothers, V and W cycles, several levels deep;
/// then CG with it converges.
#[test]
fn the_affine_cycle_is_spd_and_converges() {
    let sys = load();
    let n = sys.a.n * 2;
    for base in [
        MultigridParams::smoothed_chebyshev(),
        MultigridParams::patch_w(),
        MultigridParams::paper(),
    ] {
        for smoothed_levels in [0, usize::MAX] {
            let params = MultigridParams {
                coarse_modes: CoarseModes::Affine,
                coarsest_size: 8,
                smoothed_levels,
                ..base.clone()
            };
            let label = format!(
                "{:?} {:?} smoothed {}",
                params.smoother,
                params.cycle,
                smoothed_levels.min(9)
            );
            let mut mg = Multigrid::build_at_positions(
                &sys.a,
                &sys.a,
                &sys.cells,
                Some(&sys.positions),
                &params,
            )
            .unwrap_or_else(|e| panic!("{label}: {e:?}"));
            assert!(
                mg.levels.len() >= 3,
                "{label}: a deep hierarchy ({} levels)",
                mg.levels.len()
            );
            // Up to 1 + d coarse nodes per cell; fewer only where a cell's particles are
            // too few (or collinear) to carry a linear mode.
            let cells = aggregate(&sys.cells, 0).1.len();
            assert!(
                mg.sizes[1].0 <= 3 * cells && mg.sizes[1].0 > 2 * cells,
                "{label}: {} nodes, {cells} cells",
                mg.sizes[1].0
            );
            let mut rng = Rng::new(5);
            let mut pre = MgPreconditioner {
                fine: &sys.a,
                mg: &mut mg,
            };
            for _ in 0..4 {
                let (x, y) = (rng.vector(n, 1.0), rng.vector(n, 1.0));
                let (mut bx, mut by) = (vec![0.0; n], vec![0.0; n]);
                pre.apply(&x, &mut bx);
                pre.apply(&y, &mut by);
                let (ybx, xby) = (dot(&y, &bx), dot(&x, &by));
                let scale = (dot(&x, &bx) * dot(&y, &by)).sqrt();
                assert!(
                    (ybx - xby).abs() <= 1e-9 * scale,
                    "{label}: not symmetric ({ybx} vs {xby})"
                );
                assert!(dot(&x, &bx) > 0.0, "{label}: xᵀBx ≤ 0");
            }
            let mut x = sys.x0.clone();
            let cg_params = CgParams {
                tolerance: TOLERANCE,
                max_iterations: 3000,
            };
            let info = cg(
                &sys.a,
                &mut pre,
                &sys.b,
                &mut x,
                &cg_params,
                &mut CgWorkspace::default(),
            )
            .unwrap_or_else(|e| panic!("{label}: {e}"));
            eprintln!("{label}: {} iterations", info.iterations);
        }
    }
}

/// The construction on the fixture's particles: for u(x) = a + G x (a
/// rigid rotation, then a general affine field), the coarse coefficients carried down four
/// levels of tentative prolongators give back u at every particle, to round-off; and the
/// hierarchy built with `coarse_modes = "affine"` and no smoothing uses exactly these P₀.
#[test]
fn the_affine_prolongator_reproduces_every_affine_field() {
    let sys = load();
    let x = &sys.positions;
    let fields: [([f64; 2], [[f64; 2]; 2]); 3] = [
        ([0.3, -0.7], [[0.0, -1.5], [1.5, 0.0]]), // rotation about a point + translation
        ([1.0, 2.0], [[0.4, -0.9], [2.2, -0.3]]), // general affine
        ([0.0, 0.0], [[1.0, 0.0], [0.0, 1.0]]),   // dilatation
    ];
    let mut modes = AffineModes::<2>::on_particles(x);
    let particle_modes = modes.clone();
    let mut cells = sys.cells.clone();
    let mut ps: Vec<BlockCsr<2>> = Vec::new();
    for level in 0..4 {
        let (agg, agg_cells) = aggregate(&cells, if level == 0 { 0 } else { 1 });
        let (p, coarse_cells) = modes.tentative(&agg, &agg_cells);
        assert_eq!(p.n, cells.len());
        assert!(p.ncols < p.n, "level {level} coarsens");
        ps.push(p);
        cells = coarse_cells;
    }
    let m = AffineModes::<2>::MODES;
    for (a, g) in &fields {
        let alpha = particle_modes.affine_coefficients(a, g);
        // Coarse vector: node j, component c = Σ_mode B_coarse[j][mode] α[mode][c].
        let b = modes.values();
        let mut v: Vec<f64> = (0..modes.nodes())
            .flat_map(|j| (0..2).map(move |c| (j, c)))
            .map(|(j, c)| (0..m).map(|mode| b[j * m + mode] * alpha[mode][c]).sum())
            .collect();
        for p in ps.iter().rev() {
            v = spmv(p, &v);
        }
        let mut worst: f64 = 0.0;
        for (i, xi) in x.iter().enumerate() {
            for c in 0..2 {
                let u = a[c] + g[c][0] * xi[0] + g[c][1] * xi[1];
                worst = worst.max((v[i * 2 + c] - u).abs());
            }
        }
        assert!(worst < 1e-12, "field {a:?} {g:?}: error {worst:.2e}");
    }
    // The hierarchy's own level-0 transfer is this P₀ (no smoothing).
    let params = MultigridParams {
        coarse_modes: CoarseModes::Affine,
        coarsest_size: 8,
        smoothed_levels: 0,
        ..MultigridParams::smoothed_chebyshev()
    };
    let mg = Multigrid::build_at_positions(&sys.a, &sys.a, &sys.cells, Some(x), &params).unwrap();
    assert_eq!(mg.levels[0].p.col, ps[0].col);
    assert_eq!(mg.levels[0].p.val, ps[0].val);
}

/// Without positions (a caller that has none) the affine option builds the constant hierarchy,
/// bit for bit.
#[test]
fn without_positions_the_modes_are_constant() {
    let sys = load();
    let affine = MultigridParams {
        coarse_modes: CoarseModes::Affine,
        ..MultigridParams::smoothed_chebyshev()
    };
    let constant = MultigridParams::smoothed_chebyshev();
    let a = Multigrid::build_at_positions(&sys.a, &sys.a, &sys.cells, None, &affine).unwrap();
    let c = Multigrid::build(&sys.a, &sys.cells, &constant).unwrap();
    assert_eq!(a.sizes, c.sizes);
    assert_eq!(a.levels[0].p.val, c.levels[0].p.val);
}

#[test]
fn coarse_modes_is_a_checked_option_of_solve_system() {
    let dir = format!("{}/{FIXTURE}", env!("CARGO_MANIFEST_DIR"));
    let o = common::mph(&[
        "solve-system",
        &dir,
        "--solvers",
        "patch-mgcg",
        "--mg",
        "coarse_modes=quadratic",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("coarse_modes") && err.contains("affine"),
        "{err}"
    );
    let o = common::mph(&[
        "solve-system",
        &dir,
        "--solvers",
        "patch-mgcg",
        "--mg",
        "coarse_modes=affine",
    ]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let its: usize = out
        .lines()
        .nth(1)
        .and_then(|l| l.split(',').nth(1))
        .and_then(|s| s.parse().ok())
        .expect("a CSV line");
    assert!(its <= 35, "{out}");
}
