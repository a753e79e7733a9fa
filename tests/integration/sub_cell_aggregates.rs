//! `[multigrid] first_aggregate_split`: the level-1 aggregates are the background cells split
//! into equal slabs along each axis (sub-cells), and the next level merges them back into
//! the cells. Checked on real 3D states (the shipped dam break at l = 2 mm, two steps in, and
//! a fluid layer periodic along x and y): the level-1 aggregates are exactly the non-empty
//! sub-cells, computed here from the positions and the grid alone, and level 2 has one node
//! per non-empty cell; the cycle stays symmetric positive definite; CG with it reaches the
//! tolerance on the true residual of the assembled A; runs through the hierarchy reuse
//! (`rebuild_interval`) give the same bits on 1 and 2 threads; bad values exit 2.

use crate::common::*;
use mph::linalg::{LinearOperator, Preconditioner};
use mph::multigrid::{MgPreconditioner, Multigrid};
use mph::physics::matrix_free::PairOperator;
use mph::simulation::Simulation;
use std::collections::BTreeSet;

/// The shipped 3D dam break at l = 2 mm with the level-1 cells split `split`, two steps in,
/// the third prepared.
fn dam_break(split: &str) -> Simulation<3> {
    let set = format!("multigrid.first_aggregate_split={split}");
    let mut sim = build::<3>(DAM_BREAK_3D, &["spacing=2e-3", "time_step=2e-3", &set]);
    run_steps(&mut sim, 2);
    sim.prepare_step().expect("a prepared step");
    sim
}

/// A of the step with the shipped cycle operator Â (K̂_μ within h_c = 1.75 l).
fn operator(sim: &Simulation<3>) -> PairOperator<3> {
    let mut op = PairOperator::default();
    op.set_cycle_viscosity_radius(Some(1.75 * sim.model.spacing));
    op.rebuild(&sim.state(), &sim.fluid, sim.domain.as_ref());
    op
}

/// The sub-cell of every fluid row, from its position and the grid's origin and widths only:
/// slab ⌊s (x − origin) / width⌋ along each axis, clamped to the grid's s · dims slabs.
fn sub_cells_from_positions(sim: &Simulation<3>, split: [u32; 3]) -> Vec<[u32; 3]> {
    let g = &sim.grid;
    sim.fluid
        .particle
        .iter()
        .map(|&p| {
            let x = sim.particles.x[p as usize];
            std::array::from_fn(|k| {
                let s = split[k] as f64;
                let slab = ((x[k] - g.origin[k]) / g.width[k] * s).floor();
                let last = (g.dims[k] as u32) * split[k] - 1;
                (slab.max(0.0) as u32).min(last)
            })
        })
        .collect()
}

fn precondition(mg: &mut Multigrid<3>, fine: &PairOperator<3>, r: &[f64]) -> Vec<f64> {
    let mut z = vec![f64::NAN; r.len()];
    MgPreconditioner { fine, mg }.apply(r, &mut z);
    z
}

/// Checks that level 1 of `mg` aggregates exactly the rows sharing a sub-cell of `split`
/// (a bijection between aggregates and non-empty sub-cells) and returns their count.
fn assert_aggregates_are_sub_cells(sim: &Simulation<3>, mg: &Multigrid<3>, split: [u32; 3]) {
    let sub = sub_cells_from_positions(sim, split);
    let distinct: BTreeSet<[u32; 3]> = sub.iter().copied().collect();
    assert_eq!(
        mg.sizes[1].0,
        distinct.len(),
        "level-1 rows vs non-empty sub-cells"
    );
    let agg = &mg.levels[0].p.col;
    let mut cell_of_agg = vec![None; mg.sizes[1].0];
    for (r, &a) in agg.iter().enumerate() {
        let seen = cell_of_agg[a as usize].get_or_insert(sub[r]);
        assert_eq!(*seen, sub[r], "aggregate {a} holds rows of two sub-cells");
    }
    // As many aggregates as sub-cells, each holding one sub-cell: a bijection.
    let held: BTreeSet<[u32; 3]> = cell_of_agg.iter().map(|c| c.unwrap()).collect();
    assert_eq!(held, distinct);
}

// The level-1 aggregates are the non-empty sub-cells (more of them than cells), level 2 is the
// cells again (2 × 2 × 2 sub-cells merge), and along one axis only the same holds for that axis.
#[test]
fn level_one_aggregates_are_the_non_empty_sub_cells() {
    for (text, split) in [("2", [2, 2, 2]), ("[1,1,2]", [1, 1, 2])] {
        let sim = dam_break(text);
        let op = operator(&sim);
        let mg = short_cycle_hierarchy(&sim, &op);
        assert!(mg.levels.len() >= 3, "a real hierarchy:\n{mg}");
        assert_aggregates_are_sub_cells(&sim, &mg, split);
        let cells: BTreeSet<[u32; 3]> =
            sub_cells_from_positions(&sim, [1; 3]).into_iter().collect();
        assert!(
            mg.sizes[1].0 > cells.len(),
            "split {text}: {} sub-cells, {} cells",
            mg.sizes[1].0,
            cells.len()
        );
        if split == [2, 2, 2] {
            assert_eq!(mg.sizes[2].0, cells.len(), "level 2 is the cells:\n{mg}");
        }
        println!("split {text}:\n{mg}");
    }
}

// The cycle on the sub-cell hierarchy, M: ⟨Mx, y⟩ = ⟨x, My⟩ to round-off and ⟨Mx, x⟩ > 0, so
// CG may use it; CG preconditioned by it (products of A) reaches the tolerance on the true
// residual of the assembled A.
#[test]
fn sub_cell_cycle_is_spd_and_cg_converges() {
    let mut sim = dam_break("2");
    let op = operator(&sim);
    let mut mg = short_cycle_hierarchy(&sim, &op);
    let n = op.size();
    let mut rng = Rng::new(5);
    for _ in 0..4 {
        let (x, y) = (rng.vector(n, 1.0), rng.vector(n, 1.0));
        let (mx, my) = (
            precondition(&mut mg, &op, &x),
            precondition(&mut mg, &op, &y),
        );
        let scale = norm(&mx) * norm(&y) + norm(&my) * norm(&x);
        let asym = (dot(&mx, &y) - dot(&x, &my)).abs() / scale;
        assert!(asym <= 1e-12, "⟨Mx,y⟩ − ⟨x,My⟩ = {asym:.2e} of the scale");
        assert!(dot(&mx, &x) > 0.0, "⟨Mx, x⟩ > 0");
    }
    sim.ensure_matrix();
    let (a, b) = sim.system();
    let (report, x) = short_cycle_cg(&sim, &op, b);
    let r: Vec<f64> = matvec(a, &x).iter().zip(b).map(|(p, q)| q - p).collect();
    let rel = norm(&r) / norm(b);
    println!("CG on the sub-cell hierarchy: {report:?}, true residual {rel:.2e}");
    assert!(rel <= 2e-8, "true relative residual {rel:.2e}");
    assert!(report.iterations > 0 && report.levels >= 3);
}

/// A fluid layer filling a box periodic along x and y (tests/integration/fused_cycle_periodic.rs
/// has the same), so that sub-cells lie on cells of a period-tiling width.
const PERIODIC_LAYER: &str = r#"
name = "periodic_layer"
dimension = 3
spacing = 2.0e-3
time_step = 2.0e-3
end_time = 1.0
gravity = [0.0, 0.0, -10.0]
pressure_radius_ratio = 1.75
viscosity_radius_ratio = 3.5

[solver]
method = "sa-cheb-mgcg"
tolerance = 1.0e-8
operator = "matrix-free"

[multigrid]
smooth_fine_transfer = false
cycle_viscosity_radius_ratio = 1.75
coarsest_size = 8
first_aggregate_split = 2

[domain]
min = [0.0, 0.0, -0.006]
max = [0.024, 0.024, 0.03]
periodic = [true, true, false]

[[material]]
name = "fluid"
density = 1.0e3
shear_viscosity = 10.0
bulk_viscosity = 1.0e4
bulk_modulus = 1.0e6

[[block]]
name = "layer"
kind = "fluid"
material = "fluid"
min = [0.0, 0.0, 0.0]
max = [0.024, 0.024, 0.008]

[[block]]
name = "floor"
kind = "wall"
material = "fluid"
min = [0.0, 0.0, -0.006]
max = [0.024, 0.024, 0.0]
"#;

// Whole steps with the split, through builds and reuses of the hierarchy (rebuild_interval
// 2: steps 1, 3 build, 2, 4 reuse), in the dam break and in the periodic layer (whose cells
// are stretched to tile the period): the same bits on 1 and 2 threads, and the periodic
// state's level-1 aggregates are its sub-cells.
#[test]
fn runs_with_sub_cells_are_the_same_bits_on_one_and_two_threads() {
    let cases: [(&str, Vec<&str>); 2] = [
        (
            DAM_BREAK_3D,
            vec![
                "spacing=2e-3",
                "time_step=2e-3",
                "multigrid.first_aggregate_split=2",
                "multigrid.rebuild_interval=2",
            ],
        ),
        (PERIODIC_LAYER, vec!["multigrid.rebuild_interval=2"]),
    ];
    for (text, sets) in cases {
        let run = |threads: usize| {
            in_pool(threads, || {
                let mut sim = build::<3>(text, &sets);
                let mut iterations = Vec::new();
                for _ in 0..4 {
                    let report = sim.step().unwrap_or_else(|e| panic!("step failed: {e:?}"));
                    iterations.push(report.solve.iterations);
                }
                (iterations, bits(&sim.last_x), sim)
            })
        };
        let (it1, x1, sim) = run(1);
        let (it2, x2, _) = run(2);
        println!("iterations per step {it1:?} (1 thread), {it2:?} (2 threads)");
        assert_eq!(it1, it2);
        assert!(x1 == x2, "1 and 2 threads differ");
        assert_eq!(sim.solver.hierarchy_builds, 2, "steps 1 and 3 build");
        assert!(it1.iter().all(|&i| i > 0 && i < 200), "{it1:?}");
    }
    let mut sim = build::<3>(PERIODIC_LAYER, &[]);
    run_steps(&mut sim, 2);
    sim.prepare_step().expect("a prepared step");
    assert!(
        sim.grid.periodic[0] && sim.grid.width[0] > 3.5 * sim.model.spacing,
        "the cells are stretched to tile the period"
    );
    let op = operator(&sim);
    let mg = short_cycle_hierarchy(&sim, &op);
    assert_aggregates_are_sub_cells(&sim, &mg, [2, 2, 2]);
}

// Splits that are not 1, 2 or 4, or the wrong number of axes, are refused with exit code 2
// naming the key, before the run starts.
#[test]
fn bad_splits_exit_2_naming_the_key() {
    let case = shipped_case("dam_break_3d.toml");
    for (value, says) in [
        ("3", "1, 2 or 4"),
        ("0", "1, 2 or 4"),
        ("[2,2]", "3D case"),
        ("[2,2,2,2]", "one split per axis"),
        ("-1", "one per axis"),
        ("[2,2,x]", "one per axis"),
    ] {
        let set = format!("multigrid.first_aggregate_split={value}");
        let out = mph(&["run", &case, "--quiet", "--set", &set]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{value}: {err}");
        assert!(
            err.contains("multigrid.first_aggregate_split") && err.contains(says),
            "{value}: {err}"
        );
    }
}

// What the option is for: on the same states (the 3D dam break and its thick-walls variant at
// l = 2 mm, three steps from the same start) the sub-cell hierarchy takes fewer CG iterations
// than the cells' (measured 68.3 → 54.0 and 65.0 → 53.3 per step; docs/performance.md,
// session 11, has the cost at the shipped spacings, where it does not pay on the dam break).
#[test]
fn sub_cells_take_fewer_iterations_than_cells() {
    let thick_walls = include_str!("../../cases/dam_break_3d_thick_walls.toml");
    for (name, text) in [("dam break", DAM_BREAK_3D), ("thick walls", thick_walls)] {
        let mean_iterations = |split: &str| {
            let set = format!("multigrid.first_aggregate_split={split}");
            let mut sim = build::<3>(text, &["spacing=2e-3", "time_step=2e-3", &set]);
            let total: usize = (0..3)
                .map(|_| {
                    let report = sim.step().unwrap_or_else(|e| panic!("step failed: {e:?}"));
                    assert!(report.solve.rel_residual <= 1e-6, "{name}: converged");
                    report.solve.iterations
                })
                .sum();
            total as f64 / 3.0
        };
        let (cells, sub_cells) = (mean_iterations("1"), mean_iterations("2"));
        println!(
            "{name}: {cells:.1} iterations per step with cells, {sub_cells:.1} with sub-cells"
        );
        assert!(
            sub_cells < 0.9 * cells,
            "{name}: {sub_cells:.1} with sub-cells vs {cells:.1} with cells"
        );
    }
}
