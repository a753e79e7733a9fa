//! Rigid-body deflation of near-rigid inclusions in 3D (`[multigrid] rigid_deflation`,
//! `src/multigrid/rigid.rs`) and exact solves of their blocks (`[multigrid]
//! inclusion_blocks`, `src/multigrid/inclusion_blocks.rs`), docs/solver.md "Material contrast
//! in 3D".
//!
//! The system is a small 3D version of `cases/inclusions_3d.toml`, built in the test: a
//! 0.6 m cube of 3 × 3 × 3 cubes of 0.2 m at l = 0.05 (1,728 fluid particles), the 8 corner
//! cubes near-rigid (μ = 1e6 Pa·s, λ = 1e9 Pa·s) in a matrix a thousand times softer, falling
//! at 0.8 m/s onto a floor; its first step's A with the walls' rows left out.

use crate::common;

use mph::linalg::block_csr::BlockCsr;
use mph::linalg::{CgParams, Preconditioner};
use mph::multigrid::rigid::{stiff_groups, RigidDeflation};
use mph::multigrid::{
    ContrastResponse, ContrastSetting, MgPreconditioner, Multigrid, MultigridOverrides,
    MultigridParams,
};
use mph::solver::{LinearSolver, Method};
use std::fmt::Write;

/// The small 3D inclusions case (see the module doc).
pub(crate) fn small_case() -> String {
    let mut s = String::from(
        r#"name = "inclusions_3d_small"
dimension = 3
spacing = 0.05
time_step = 2.5e-3
end_time = 0.01
gravity = [0.0, 0.0, -1.0]
pressure_radius_ratio = 1.75
viscosity_radius_ratio = 3.5
wall_layers = 4

[solver]
method = "sa-cheb-mgcg"
operator = "assembled"
tolerance = 1.0e-6

[domain]
min = [-0.4, -0.4, -0.2]
max = [1.0, 1.0, 1.2]

[[material]]
name = "matrix"
density = 1.0e3
shear_viscosity = 1.0e3
bulk_viscosity = 1.0e6
bulk_modulus = 1.0e6

[[material]]
name = "inclusion"
density = 1.0
shear_viscosity = 1.0e6
bulk_viscosity = 1.0e9
bulk_modulus = 1.0e6

[[block]]
name = "floor"
kind = "wall"
material = "matrix"
min = [-0.4, -0.4, -0.2]
max = [1.0, 1.0, 0.0]
"#,
    );
    for i in 0..3 {
        for j in 0..3 {
            for k in 0..3 {
                let corner = i != 1 && j != 1 && k != 1;
                let lo = |c: usize| 0.2 * c as f64;
                let z = |c: usize| 0.1 + 0.2 * c as f64;
                writeln!(
                    s,
                    "\n[[block]]\nname = \"cube {i}{j}{k}\"\nkind = \"fluid\"\nmaterial = \"{}\"\n\
                     min = [{:.2}, {:.2}, {:.2}]\nmax = [{:.2}, {:.2}, {:.2}]\n\
                     velocity = [0.0, 0.0, -0.8]",
                    if corner { "inclusion" } else { "matrix" },
                    lo(i),
                    lo(j),
                    z(k),
                    lo(i + 1),
                    lo(j + 1),
                    z(k + 1)
                )
                .unwrap();
            }
        }
    }
    s
}

/// The first step's A, the cell and position of each row.
pub struct System3 {
    pub a: BlockCsr<3>,
    pub b: Vec<f64>,
    pub cells: Vec<[u32; 3]>,
    pub x: Vec<[f64; 3]>,
}

pub fn small_system() -> System3 {
    let mut sim = common::build::<3>(&small_case(), &[]);
    sim.prepare_step().expect("a prepared step");
    sim.ensure_matrix();
    let (a, b) = sim.system();
    let x = sim
        .fluid
        .particle
        .iter()
        .map(|&p| sim.particles.x[p as usize])
        .collect();
    System3 {
        a: a.clone(),
        b: b.to_vec(),
        cells: sim.row_cells(),
        x,
    }
}

/// The shipped 3D preset with the contrast response off, and the same with the deflation.
fn preset(deflation: bool) -> MultigridParams {
    MultigridParams {
        material_contrast: ContrastResponse::Off,
        rigid_deflation: deflation,
        ..MultigridParams::smoothed_chebyshev()
    }
}

/// The preset with the deflation and the inclusions' blocks (the 3D contrast response).
fn with_blocks() -> MultigridParams {
    MultigridParams {
        inclusion_blocks: true,
        ..preset(true)
    }
}

fn iterations(sys: &System3, params: MultigridParams) -> usize {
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
    // The answer, not only the count: the residual is what CG reported.
    let r = common::matvec(&sys.a, &x);
    let res: f64 = r
        .iter()
        .zip(&sys.b)
        .map(|(p, q)| (p - q) * (p - q))
        .sum::<f64>()
        .sqrt();
    assert!(res <= 1.01e-6 * common::norm(&sys.b), "{res}");
    report.iterations
}

/// Every inclusion is found, as one group holding its particles (and the matrix particles
/// its bulk viscosity reaches), and nothing else: a single fluid has no stiff link.
#[test]
fn the_groups_are_the_inclusions() {
    let sys = small_system();
    let groups = stiff_groups(&sys.a, 1.0);
    assert_eq!(groups.len(), 8, "one group per inclusion");
    for g in &groups {
        // 4³ inclusion particles, plus at most the layer of matrix particles around them.
        assert!(g.len() >= 64 && g.len() <= 6 * 6 * 6, "{}", g.len());
        // One inclusion each: the rows lie within one corner cube and its ring.
        let lo = g
            .iter()
            .map(|&i| sys.x[i as usize])
            .fold([f64::MAX; 3], |m, p| {
                std::array::from_fn(|k| m[k].min(p[k]))
            });
        let hi = g
            .iter()
            .map(|&i| sys.x[i as usize])
            .fold([f64::MIN; 3], |m, p| {
                std::array::from_fn(|k| m[k].max(p[k]))
            });
        for k in 0..3 {
            assert!(hi[k] - lo[k] < 0.2 + 2.0 * 0.05 + 1e-9, "{lo:?} {hi:?}");
        }
    }
    let dam = common::dam_break_3d_prepared();
    let mut dam = dam;
    dam.ensure_matrix();
    let (a, _) = dam.system();
    assert!(
        stiff_groups(a, 1.0).is_empty(),
        "a single fluid has no stiff link"
    );
    let x = vec![[0.0; 3]; a.n];
    assert!(RigidDeflation::build(a, &x, 1.0).is_none());
}

/// The shipped 3D preset needs over 600 iterations on the small case; the rigid-body
/// deflation of its inclusions removes a quarter of them.
#[test]
fn the_deflation_cuts_the_iterations_under_contrast() {
    let sys = small_system();
    let plain = iterations(&sys, preset(false));
    let deflated = iterations(&sys, preset(true));
    eprintln!("small 3D inclusions: sa-cheb-mgcg {plain}, with rigid deflation {deflated}");
    // Measured: 645 and 475 (the inclusions are 4 particles wide, a cell 3.5: the rest is
    // the grad-div error at their rims, docs/solver.md "Material contrast in 3D").
    assert!(plain > 600, "the preset is not contrast-robust: {plain}");
    assert!(deflated <= 540, "{deflated}");
}

/// The inclusions' blocks after the point smoother remove what the deflation leaves (the
/// error inside and at the rims of the inclusions): the count the deflated preset needs
/// (> 400) falls to the issue's ≤ 60.
#[test]
fn the_inclusion_blocks_meet_the_issue_target() {
    let sys = small_system();
    let deflated = iterations(&sys, preset(true));
    let blocks = iterations(&sys, with_blocks());
    eprintln!("small 3D inclusions: deflation {deflated}, deflation + inclusion blocks {blocks}");
    // Measured: 475 and 48 (session 9), 49 in session 11 with dense and with sparse block
    // factors alike; since session 12 the sparse factors are stored in f32, and the same
    // system's sparse-block count is 51 (`sparse_inclusion_blocks`) (211 with the stiff groups alone, inclusion_rim_strength = 1: the rim
    // rows below a stiff link must be in the blocks).
    assert!(
        deflated > 400,
        "the deflation alone leaves the rims: {deflated}"
    );
    assert!(blocks <= 60, "{blocks}");
    let no_rim = MultigridParams {
        inclusion_rim_strength: 1.0,
        ..with_blocks()
    };
    let core_only = iterations(&sys, no_rim);
    assert!(
        core_only > 2 * blocks,
        "the rims matter: {core_only} vs {blocks}"
    );
}

/// Symmetry and positivity of the cycle with `params` on random vectors, with B A z = z
/// for a rigid translation of one inclusion when the deflation is on.
fn assert_cycle_spd(sys: &System3, params: &MultigridParams, expect: &str) {
    let mut mg = Multigrid::build_at_positions(&sys.a, &sys.a, &sys.cells, Some(&sys.x), params)
        .expect("SPD hierarchy");
    assert!(mg.to_string().contains(expect), "{mg}");
    let n = sys.b.len();
    let mut rng = common::Rng::new(7);
    for _ in 0..4 {
        let x = rng.vector(n, 1.0);
        let y = rng.vector(n, 1.0);
        let (mut bx, mut by) = (vec![0.0; n], vec![0.0; n]);
        let mut pre = MgPreconditioner {
            fine: &sys.a,
            mg: &mut mg,
        };
        pre.apply(&x, &mut bx);
        pre.apply(&y, &mut by);
        let (ybx, xby) = (common::dot(&y, &bx), common::dot(&x, &by));
        let scale = common::norm(&x) * common::norm(&bx);
        assert!((ybx - xby).abs() <= 1e-9 * scale, "{ybx} vs {xby}");
        assert!(common::dot(&x, &bx) > 0.0);
    }
}

/// The cycle with the inclusions' blocks (point smoother then blocks before the coarse
/// correction, blocks then point smoother after) stays symmetric positive definite, with
/// and without the deflation around it.
#[test]
fn the_cycle_with_inclusion_blocks_is_spd() {
    let sys = small_system();
    assert_cycle_spd(&sys, &with_blocks(), "8 inclusion blocks");
    let no_deflation = MultigridParams {
        rigid_deflation: false,
        ..with_blocks()
    };
    assert_cycle_spd(&sys, &no_deflation, "8 inclusion blocks");
    // A single fluid has no block: the smoother is the preset's exactly.
    let mut dam = common::dam_break_3d_prepared();
    dam.ensure_matrix();
    let (a, _) = dam.system();
    let mg = Multigrid::build(a, &dam.row_cells(), &with_blocks()).expect("SPD hierarchy");
    assert!(!mg.to_string().contains("inclusion blocks"), "{mg}");
}

/// The deflated cycle is symmetric positive definite: yᵀBx = xᵀBy and xᵀBx > 0 on random
/// vectors, so CG may use it.
#[test]
fn the_deflated_cycle_is_spd() {
    let sys = small_system();
    let params = preset(true);
    let mut mg = Multigrid::build_at_positions(&sys.a, &sys.a, &sys.cells, Some(&sys.x), &params)
        .expect("SPD hierarchy");
    assert!(mg.deflation.is_some());
    assert!(mg
        .to_string()
        .contains("rigid-body deflation: 8 stiff groups"));
    let n = sys.b.len();
    let mut rng = common::Rng::new(7);
    for _ in 0..4 {
        let x = rng.vector(n, 1.0);
        let y = rng.vector(n, 1.0);
        let (mut bx, mut by) = (vec![0.0; n], vec![0.0; n]);
        let mut pre = MgPreconditioner {
            fine: &sys.a,
            mg: &mut mg,
        };
        pre.apply(&x, &mut bx);
        pre.apply(&y, &mut by);
        let (ybx, xby) = (common::dot(&y, &bx), common::dot(&x, &by));
        let scale = common::norm(&x) * common::norm(&bx);
        assert!((ybx - xby).abs() <= 1e-9 * scale, "{ybx} vs {xby}");
        assert!(common::dot(&x, &bx) > 0.0);
    }
    // B A z = z for a rigid translation of one inclusion (Q A z = z, (I − AQ) A z = 0).
    let groups = stiff_groups(&sys.a, 1.0);
    let mut z = vec![0.0; n];
    for &i in &groups[0] {
        z[i as usize * 3 + 2] = 1.0;
    }
    let az = common::matvec(&sys.a, &z);
    let mut baz = vec![0.0; n];
    MgPreconditioner {
        fine: &sys.a,
        mg: &mut mg,
    }
    .apply(&az, &mut baz);
    let err: f64 = baz
        .iter()
        .zip(&z)
        .map(|(p, q)| (p - q).abs())
        .fold(0.0, f64::max);
    assert!(err < 1e-7, "B A z = z for z in span Z: {err}");
}

/// The response: 3D with the assembled A switches the deflation on (never against the user),
/// 3D matrix-free keeps the preset and says why; contrast 1 changes nothing.
#[test]
fn the_3d_response_switches_the_deflation_on_where_it_can() {
    let user = MultigridOverrides::default();
    let assembled = ContrastSetting {
        dimension: 3,
        assembled: true,
    };
    let free = ContrastSetting {
        dimension: 3,
        assembled: false,
    };
    let base = MultigridParams::smoothed_chebyshev();
    let mut p = base.clone();
    let line = p.respond_to_contrast(1e3, assembled, &user).unwrap();
    assert!(p.rigid_deflation && p.inclusion_blocks, "{line}");
    assert!(
        line.contains("rigid_deflation") && line.contains("inclusion_blocks"),
        "{line}"
    );
    assert_eq!(
        MultigridParams {
            rigid_deflation: false,
            inclusion_blocks: false,
            ..p
        },
        base,
        "only the deflation and the blocks switch"
    );
    let mut p = base.clone();
    let line = p.respond_to_contrast(1e3, free, &user).unwrap();
    assert_eq!(p, base, "{line}");
    assert!(line.contains("solver.operator"), "{line}");
    let mut p = base.clone();
    assert!(p.respond_to_contrast(1.0, assembled, &user).is_none());
    assert_eq!(
        p, base,
        "contrast 1: the dam break keeps its preset exactly"
    );
    let mine = MultigridOverrides {
        rigid_deflation: Some(false),
        inclusion_blocks: Some(false),
        ..Default::default()
    };
    let mut p = base.clone();
    mine.apply_to(&mut p);
    p.respond_to_contrast(1e3, assembled, &mine);
    assert!(
        !p.rigid_deflation && !p.inclusion_blocks,
        "a key the user set is kept"
    );
}

/// The shipped 3D cases at start-up: the inclusions get the deflation, the dam break
/// (one material) its preset exactly; bad values exit with code 2 naming the key.
#[test]
fn the_shipped_3d_cases_and_bad_values() {
    let root = env!("CARGO_MANIFEST_DIR");
    let load = |name: &str| {
        let path = std::path::Path::new(root).join("cases").join(name);
        let case = mph::case::load_case(&path, &[]).unwrap();
        mph::setup::build_simulation::<3>(&case, name)
            .unwrap()
            .solver
            .multigrid
            .clone()
            .unwrap()
    };
    let inclusions = load("inclusions_3d.toml");
    assert!(inclusions.rigid_deflation && inclusions.inclusion_blocks);
    // One fluid material: contrast 1, nothing switched (its own [multigrid] keys aside).
    let dam = load("dam_break_3d.toml");
    assert!(
        !dam.rigid_deflation && !dam.patch_smoother && !dam.inclusion_blocks,
        "{dam:?}"
    );

    let fixture = format!("{root}/tests/data/dam_break_3d_l5e-3_step3");
    for (kv, key) in [
        ("rigid_strength=-1", "rigid_strength"),
        ("rigid_strength=nan", "rigid_strength"),
        ("rigid_deflation=3", "rigid_deflation"),
        ("inclusion_blocks=yes", "inclusion_blocks"),
        ("inclusion_rim_strength=0", "inclusion_rim_strength"),
        ("inclusion_rim_strength=inf", "inclusion_rim_strength"),
        ("inclusion_split_rows=2501", "inclusion_split_rows"),
        ("inclusion_split_rows=-1", "inclusion_split_rows"),
        ("keep_inclusion_factors=1", "keep_inclusion_factors"),
    ] {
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
        assert!(err.contains(key), "{kv}: {err}");
    }
    let case = format!("{root}/cases/inclusions_3d.toml");
    let o = common::mph(&[
        "run",
        &case,
        "--set",
        "solver.operator=matrix-free",
        "--set",
        "multigrid.smooth_fine_transfer=false",
        "--set",
        "multigrid.rigid_deflation=true",
        "--set",
        "end_time=2e-3",
        "--out",
        common::temp_dir("rigid", "matrix_free").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("solver.operator") && err.contains("deflation"),
        "{err}"
    );
    let o = common::mph(&[
        "run",
        &case,
        "--set",
        "solver.operator=matrix-free",
        "--set",
        "multigrid.smooth_fine_transfer=false",
        "--set",
        "multigrid.inclusion_blocks=true",
        "--set",
        "end_time=2e-3",
        "--out",
        common::temp_dir("rigid", "matrix_free_blocks")
            .to_str()
            .unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("solver.operator") && err.contains("inclusion_blocks"),
        "{err}"
    );
}
