//! The multigrid under material contrast (issue 14): near-rigid inclusions (μ = 1e6 Pa·s) in a
//! matrix a thousand times softer. The fixture `tests/data/inclusions_2d_small_l4e-2_step3` is a
//! dumped system of the 3 × 3 lower-left squares of `cases/inclusions_2d.toml` (its `case.toml`
//! says how it was made). Checked here: the affine coarse modes reproduce every affine field
//! exactly, the cycle with them stays SPD, and they cut the iterations below a bound the
//! constant (piecewise-constant bucket) coarse space does not reach; the shipped default
//! switches itself to the contrast-robust options under contrast (`material_contrast =
//! "auto"`), which meets a bound the old default fails, and that cycle is SPD.

use crate::common;

use crate::common::dot;
use mph::linalg::block_csr::BlockCsr;
use mph::linalg::{cg, CgParams, CgWorkspace};
use mph::multigrid::affine::AffineModes;
use mph::multigrid::hierarchy::aggregate;
use mph::multigrid::{
    material_contrast, CoarseModes, ContrastResponse, ContrastSetting, Cycle, MgPreconditioner,
    Multigrid, MultigridOverrides, MultigridParams,
};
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
    iterations_with(sys, method, params)
}

/// Iterations of `method` with the multigrid parameters `params`, checked as above.
fn iterations_with(sys: &DumpedSystem<2>, method: Method, params: MultigridParams) -> usize {
    let modes = params.coarse_modes;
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
            let mut pre = MgPreconditioner {
                fine: &sys.a,
                mg: &mut mg,
            };
            common::assert_symmetric_positive(&mut pre, n, 5, 4, &label);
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

/// The fixture's materials: the matrix (μ = 1e3, λ = 1e6) and the inclusions (1e6, 1e9).
const FIXTURE_MATERIALS: [(f64, f64); 2] = [(1.0e3, 1.0e6), (1.0e6, 1.0e9)];

const ASSEMBLED_2D: ContrastSetting = ContrastSetting {
    dimension: 2,
    assembled: true,
};

/// What a case with the fixture's materials gets from the shipped `sa-cheb-mgcg`.
fn shipped_default_under_contrast(coarsest: usize) -> MultigridParams {
    let mut params = Method::SaChebMgcg.multigrid_preset().unwrap();
    assert_eq!(params.material_contrast, ContrastResponse::Auto);
    let contrast = material_contrast(FIXTURE_MATERIALS);
    assert_eq!(contrast, 1e3);
    let line = params
        .respond_to_contrast(contrast, ASSEMBLED_2D, &MultigridOverrides::default())
        .expect("a contrast of 1e3 is reported");
    assert!(line.contains("switched on"), "{line}");
    params.coarsest_size = coarsest;
    params
}

/// The solver a user gets by default on this contrast: at most 40 iterations with the default
/// coarsest size and 60 five levels deep, where the old default (the preset kept,
/// `material_contrast = "off"`) needs 429 and 442 (measured: 25 and 47 now).
#[test]
fn the_shipped_default_meets_the_iteration_bound_under_contrast() {
    let sys = load();
    for (coarsest, bound) in [(128, 40), (8, 60)] {
        let new = iterations_with(
            &sys,
            Method::SaChebMgcg,
            shipped_default_under_contrast(coarsest),
        );
        let old = iterations_with(
            &sys,
            Method::SaChebMgcg,
            MultigridParams {
                coarsest_size: coarsest,
                material_contrast: ContrastResponse::Off,
                ..MultigridParams::smoothed_chebyshev()
            },
        );
        eprintln!("coarsest {coarsest}: old default {old}, new default {new}");
        assert!(new <= bound, "coarsest {coarsest}: {new} > {bound}");
        assert!(
            old > bound,
            "coarsest {coarsest}: the old default met it ({old})"
        );
    }
}

/// The new default's cycle (patch smoother, affine modes, W-cycle, Chebyshev on the cells) is
/// symmetric positive definite: yᵀBx = xᵀBy, xᵀBx > 0 on random vectors, two and five levels
/// (`coarsest_size = 2`: it counts aggregates on the affine levels since session 16, and 8 of
/// them stop one level earlier than the 8 block rows that gave five levels before).
#[test]
fn the_shipped_default_under_contrast_is_spd() {
    let sys = load();
    let n = sys.a.n * 2;
    for coarsest in [128, 2] {
        let params = shipped_default_under_contrast(coarsest);
        assert!(params.patch_smoother && params.cycle == Cycle::W);
        let mut mg = Multigrid::build_at_positions(
            &sys.a,
            &sys.a,
            &sys.cells,
            Some(&sys.positions),
            &params,
        )
        .unwrap();
        assert!(mg.levels.len() >= if coarsest == 2 { 4 } else { 1 });
        let mut pre = MgPreconditioner {
            fine: &sys.a,
            mg: &mut mg,
        };
        common::assert_symmetric_positive(&mut pre, n, 11, 6, &format!("coarsest {coarsest}"));
    }
}

/// The contrast is the largest viscosity ratio (shear or bulk) of the materials; below the
/// threshold, with `off`, or for the paper's `mgcg` nothing changes; in 3D or without the
/// assembled A nothing changes but the line says why; keys the user set are kept.
#[test]
fn the_contrast_response_switches_only_what_the_setting_allows() {
    assert_eq!(material_contrast([(1e-3, 1.0), (1e-3, 1.0)]), 1.0);
    assert_eq!(material_contrast([(1.0, 1e6), (2.0, 1e3)]), 1e3);
    assert_eq!(
        material_contrast([(0.0, 1e6), (5.0, 1e6)]),
        1.0,
        "μ = 0 has no scale"
    );
    assert_eq!(material_contrast(std::iter::empty()), 1.0);
    let none = MultigridOverrides::default();
    let preset = MultigridParams::smoothed_chebyshev();
    let respond = |mut p: MultigridParams, c: f64, s: ContrastSetting, u: &MultigridOverrides| {
        let line = p.respond_to_contrast(c, s, u);
        (p, line)
    };
    // Below the threshold (10) and off: untouched, silent.
    assert_eq!(
        respond(preset.clone(), 9.9, ASSEMBLED_2D, &none),
        (preset.clone(), None)
    );
    let off = MultigridParams {
        material_contrast: ContrastResponse::Off,
        ..preset.clone()
    };
    assert_eq!(respond(off.clone(), 1e6, ASSEMBLED_2D, &none), (off, None));
    let paper = MultigridParams::paper();
    assert_eq!(
        respond(paper.clone(), 1e6, ASSEMBLED_2D, &none),
        (paper, None)
    );
    // 2D assembled: patches, affine, W.
    let (p, line) = respond(preset.clone(), 10.0, ASSEMBLED_2D, &none);
    assert!(p.patch_smoother && p.coarse_modes == CoarseModes::Affine && p.cycle == Cycle::W);
    assert!(line.unwrap().contains("patch_smoother"));
    // Matrix-free (2D and 3D): the preset kept, and the line says so (3D with the assembled
    // A gets the rigid-body deflation: tests/integration/rigid_deflation.rs).
    for (setting, why) in [
        (
            ContrastSetting {
                dimension: 3,
                assembled: false,
            },
            "assembled",
        ),
        (
            ContrastSetting {
                dimension: 2,
                assembled: false,
            },
            "assembled",
        ),
    ] {
        let (p, line) = respond(preset.clone(), 1e3, setting, &none);
        assert_eq!(p, preset);
        let line = line.expect("reported");
        assert!(
            line.contains("kept the preset") && line.contains(why),
            "{line}"
        );
    }
    // A key the user set is the user's.
    let user = MultigridOverrides {
        coarse_modes: Some(CoarseModes::Constant),
        cycle: Some(Cycle::V),
        ..Default::default()
    };
    let mut mine = preset.clone();
    user.apply_to(&mut mine);
    let (p, _) = respond(mine, 1e3, ASSEMBLED_2D, &user);
    assert!(p.patch_smoother && p.coarse_modes == CoarseModes::Constant && p.cycle == Cycle::V);
}

/// The shipped cases: the 2D inclusions case starts with the contrast-robust solver and says
/// so; the dam break (one fluid material) keeps the preset exactly; a threshold below 1 and a
/// matrix-free run forced to affine modes are refused with exit code 2.
#[test]
fn the_shipped_cases_get_the_response_at_start_up() {
    let root = env!("CARGO_MANIFEST_DIR");
    let load = |name: &str, sets: &[&str]| {
        let path = Path::new(root).join("cases").join(name);
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        let case = mph::case::load_case(&path, &sets).unwrap();
        mph::setup::build_simulation::<2>(&case, name)
            .unwrap()
            .solver
            .multigrid
            .clone()
            .unwrap()
    };
    let inclusions = load("inclusions_2d.toml", &[]);
    assert!(inclusions.patch_smoother && inclusions.coarse_modes == CoarseModes::Affine);
    let kept = load("inclusions_2d.toml", &["multigrid.material_contrast=off"]);
    let off = MultigridParams {
        material_contrast: ContrastResponse::Off,
        ..MultigridParams::smoothed_chebyshev()
    };
    assert_eq!(kept, off);
    let dam = load("dam_break_2d.toml", &[]);
    assert_eq!(dam, MultigridParams::smoothed_chebyshev());

    let case = format!("{root}/cases/inclusions_2d.toml");
    let o = common::mph(&[
        "run",
        &case,
        "--set",
        "multigrid.contrast_threshold=0.5",
        "--set",
        "end_time=2e-3",
        "--out",
        common::temp_dir("contrast", "threshold").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("contrast_threshold"), "{err}");
    let o = common::mph(&[
        "run",
        &case,
        "--set",
        "solver.operator=matrix-free",
        "--set",
        "multigrid.coarse_modes=affine",
        "--set",
        "multigrid.smooth_fine_transfer=false",
        "--set",
        "end_time=2e-3",
        "--out",
        common::temp_dir("contrast", "matrix_free")
            .to_str()
            .unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("affine"), "{err}");
}
