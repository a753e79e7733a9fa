//! The multigrid hierarchy built without the assembled fine matrix (`solver.operator =
//! "streamed"`): the streamed A₁ = P₀ᵀ A P₀ and b against the assembled A (2D and 3D, walls,
//! a moving wall, two materials), their independence of the thread count, the matrix-free
//! solve and its kept-hierarchy refresh against the assembled solve, and whole runs in the
//! streamed mode against the assembled mode; b formed without the rows of A, bit for bit.

use crate::common::*;
use mph::linalg::block_csr::Block;
use mph::linalg::block_ops::{galerkin, transpose};
use mph::linalg::sym_csr::SymmetricBlockCsr;
use mph::linalg::{BlockCsr, CgParams};
use mph::multigrid::hierarchy::{aggregate, piecewise_constant};
use mph::multigrid::{CoarseOperatorSource, FineLevel, MultigridParams};
use mph::physics::assembly::{assemble_rhs, stream_coarse_rows, stream_system};
use mph::physics::Assembly;
use mph::simulation::Simulation;
use mph::solver::{LinearSolver, Method, OperatorMode, SolveReport};

/// Two fluid materials side by side (density 1000 and 3000, viscosities 10 and 40, bulk
/// viscosities 1e4 and 3e3) on a floor, against a fixed left wall and a right wall moving up,
/// so that b has viscous pulls from known velocities. 2D: 16×8 particles; 3D: 8×4×6 (z up).
fn case_text<const D: usize>() -> String {
    // 2D: (x, z); 3D: x along the flow, y the depth (open sides), z up.
    let vec: fn(&str, &str, &str) -> String = if D == 2 {
        |x, _y, z| format!("[{x}, {z}]")
    } else {
        |x, y, z| format!("[{x}, {y}, {z}]")
    };
    let blocks = if D == 2 {
        ("0.008", "0.016", "0.008")
    } else {
        ("0.004", "0.008", "0.006")
    };
    let (x1, x2, h) = blocks;
    let (y0, y1) = ("0.0", "0.004");
    format!(
        r#"
dimension = {D}
spacing = 1e-3
time_step = 1e-3
end_time = 1.0
gravity = {g}
wall_layers = 3

[solver]
method = "sa-cheb-mgcg"
tolerance = 1e-8

[multigrid]
smooth_fine_transfer = false
coarsest_size = 4

[[material]]
name = "light"
density = 1000.0
shear_viscosity = 10.0
bulk_viscosity = 1e4
bulk_modulus = 1e6

[[material]]
name = "heavy"
density = 3000.0
shear_viscosity = 40.0
bulk_viscosity = 3e3
bulk_modulus = 2e6

[[block]]
kind = "fluid"
material = "light"
min = {light_min}
max = {light_max}

[[block]]
kind = "fluid"
material = "heavy"
min = {heavy_min}
max = {heavy_max}

[[block]]
kind = "wall"
material = "light"
min = {floor_min}
max = {floor_max}

[[block]]
kind = "wall"
material = "light"
min = {left_min}
max = {left_max}

[[block]]
kind = "wall"
material = "heavy"
min = {right_min}
max = {right_max}
velocity = {up}
"#,
        g = vec("1.5", "0.7", "-9.81"),
        light_min = vec("0.0", y0, "0.0"),
        light_max = vec(x1, y1, h),
        heavy_min = vec(x1, y0, "0.0"),
        heavy_max = vec(x2, y1, h),
        floor_min = vec("\"-t\"", "\"-t\"", "\"-t\""),
        floor_max = vec(&format!("\"{x2}+t\""), &format!("\"{y1}+t\""), "0.0"),
        left_min = vec("\"-t\"", y0, "0.0"),
        left_max = vec("0.0", y1, h),
        right_min = vec(x2, y0, "0.0"),
        right_max = vec(&format!("\"{x2}+t\""), y1, h),
        up = vec("0.0", "0.0", "0.02"),
    )
}

/// A simulation of the two-material case after two steps (particles moved off the lattice).
fn moved<const D: usize>(overrides: &[&str]) -> Simulation<D> {
    let mut sim = build::<D>(&case_text::<D>(), overrides);
    run_steps(&mut sim, 2);
    sim
}

/// The aggregation of the fine rows into their cells, as the multigrid forms it.
fn cell_aggregation<const D: usize>(sim: &Simulation<D>) -> (Vec<u32>, usize) {
    let (agg, coarse) = aggregate(&sim.row_cells(), 0);
    (agg, coarse.len())
}

fn max_block_abs<const D: usize>(a: &BlockCsr<D>) -> f64 {
    a.val
        .iter()
        .flat_map(|b| b.iter().flatten())
        .fold(0.0, |m: f64, v| m.max(v.abs()))
}

fn check_streamed_coarse_operator<const D: usize>() {
    let sim = moved::<D>(&[]);
    let materials: std::collections::BTreeSet<u16> = sim
        .fluid
        .particle
        .iter()
        .map(|&p| sim.particles.material[p as usize])
        .collect();
    assert_eq!(materials.len(), 2, "both materials are unknowns");
    let (agg, nc) = cell_aggregation(&sim);
    assert!(
        nc > 4 && nc < agg.len(),
        "{nc} cells for {} rows",
        agg.len()
    );

    let full = reassemble(&sim);
    let p0 = piecewise_constant::<D>(&agg, nc);
    let reference = galerkin(&transpose(&p0), &full.matrix, &p0);

    let mut streamed = Assembly::default();
    let a1 = stream_system(&sim.state(), &sim.fluid, Some((&agg, nc)), &mut streamed);
    assert!(streamed.matrix.val.is_empty(), "A is not stored");
    assert_eq!(streamed.rhs, full.rhs, "b identical to the assembled b");
    assert_eq!(streamed.known_pressure, full.known_pressure);
    assert!(
        full.rhs.iter().any(|v| *v != 0.0),
        "b is not trivially zero"
    );

    assert_eq!((a1.n, a1.ncols), (reference.n, reference.ncols));
    assert_eq!(a1.row_ptr, reference.row_ptr, "A1's pattern");
    assert_eq!(a1.col, reference.col, "A1's pattern");
    let scale = max_block_abs(&reference);
    let worst = a1
        .val
        .iter()
        .zip(&reference.val)
        .flat_map(|(x, y)| x.iter().flatten().zip(y.iter().flatten()))
        .fold(0.0, |m: f64, (x, y)| m.max((x - y).abs()));
    assert!(
        worst <= 1e-13 * scale,
        "|A1 - P0'AP0| = {worst:e} of {scale:e}"
    );
    // A₁ is symmetric, as a Galerkin product of a symmetric A must be.
    assert!(
        a1.asymmetry() <= 1e-13 * scale,
        "A1 asymmetry {:e}",
        a1.asymmetry()
    );

    // Without an aggregation: b alone, the same bits.
    let mut rhs_only = Assembly::default();
    let none = stream_system(&sim.state(), &sim.fluid, None, &mut rhs_only);
    assert_eq!(none.n, 0);
    assert_eq!(rhs_only.rhs, full.rhs);

    // b without filling any row of A (what the streamed modes' steps use): the same bits.
    let mut direct = Assembly::default();
    assemble_rhs(&sim.state(), &sim.fluid, &mut direct);
    assert!(direct.matrix.val.is_empty());
    assert_eq!(direct.rhs, full.rhs, "b without the rows");
    assert_eq!(direct.known_pressure, full.known_pressure);
}

#[test]
fn streamed_coarse_operator_is_the_galerkin_product_2d() {
    check_streamed_coarse_operator::<2>();
}

#[test]
fn streamed_coarse_operator_is_the_galerkin_product_3d() {
    check_streamed_coarse_operator::<3>();
}

/// Streaming some coarse rows only (what a rank does with its owned cells): those rows are
/// the bits of the whole streaming, with their fine rows' b; the others are empty and their
/// fine rows' b is 0.
fn check_wanted_rows<const D: usize>() {
    let sim = moved::<D>(&[]);
    let (agg, nc) = cell_aggregation(&sim);
    let mut all_out = Assembly::default();
    let all = stream_system(&sim.state(), &sim.fluid, Some((&agg, nc)), &mut all_out);
    // Every other aggregate, so that wanted rows have unwanted neighbours.
    let wanted: Vec<bool> = (0..nc).map(|k| k % 2 == 0).collect();
    let mut some_out = Assembly::default();
    let some = stream_coarse_rows(
        &sim.state(),
        &sim.fluid,
        Some((&agg, nc)),
        Some(&wanted),
        &mut some_out,
    );
    assert_eq!(some.n, nc);
    for (k, &want) in wanted.iter().enumerate() {
        let (a, b) = (
            all.row_ptr[k]..all.row_ptr[k + 1],
            some.row_ptr[k]..some.row_ptr[k + 1],
        );
        if want {
            assert_eq!(all.col[a.clone()], some.col[b.clone()], "row {k}: columns");
            let bits = |v: &[Block<D>]| {
                v.iter()
                    .flat_map(|b| b.iter().flatten().map(|x| x.to_bits()))
                    .collect::<Vec<_>>()
            };
            assert_eq!(bits(&all.val[a]), bits(&some.val[b]), "row {k}: values");
        } else {
            assert!(b.is_empty(), "row {k} was not wanted");
        }
    }
    for (i, &k) in agg.iter().enumerate() {
        let (x, y) = (
            &all_out.rhs[i * D..i * D + D],
            &some_out.rhs[i * D..i * D + D],
        );
        if wanted[k as usize] {
            assert_eq!(x, y, "b of fine row {i}");
        } else {
            assert!(y.iter().all(|v| *v == 0.0), "b of fine row {i} not filled");
        }
    }
    assert!(wanted.iter().any(|w| !w) && all.val.len() > some.val.len());
}

#[test]
fn streaming_some_coarse_rows_gives_their_bits_2d() {
    check_wanted_rows::<2>();
}

#[test]
fn streaming_some_coarse_rows_gives_their_bits_3d() {
    check_wanted_rows::<3>();
}

fn check_thread_independence<const D: usize>() {
    let sim = moved::<D>(&[]);
    let (agg, nc) = cell_aggregation(&sim);
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("a thread pool");
        pool.install(|| {
            let mut out = Assembly::default();
            let a1 = stream_system(&sim.state(), &sim.fluid, Some((&agg, nc)), &mut out);
            (a1, out.rhs)
        })
    };
    let (a1, b1) = run(1);
    let (a2, b2) = run(2);
    let bits = |a: &BlockCsr<D>| -> Vec<u64> {
        a.val
            .iter()
            .flat_map(|b| b.iter().flatten().map(|v| v.to_bits()))
            .collect()
    };
    assert_eq!(a1.col, a2.col);
    assert_eq!(bits(&a1), bits(&a2), "A1 bit-identical on 1 and 2 threads");
    let bb = |b: &[f64]| b.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    assert_eq!(bb(&b1), bb(&b2), "b bit-identical on 1 and 2 threads");
}

#[test]
fn streamed_system_is_the_same_on_one_and_two_threads() {
    check_thread_independence::<2>();
    check_thread_independence::<3>();
}

/// The block diagonal of A.
fn block_diagonal<const D: usize>(a: &BlockCsr<D>) -> Vec<Block<D>> {
    (0..a.n).map(|i| a.val[a.find(i, i).unwrap()]).collect()
}

fn params(rebuild_interval: usize) -> MultigridParams {
    MultigridParams {
        smooth_fine_transfer: false,
        coarsest_size: 4,
        rebuild_interval,
        ..MultigridParams::smoothed_chebyshev()
    }
}

fn relative_residual<const D: usize>(a: &BlockCsr<D>, b: &[f64], x: &[f64]) -> f64 {
    let ax = matvec(a, x);
    let r: Vec<f64> = ax.iter().zip(b).map(|(p, q)| q - p).collect();
    norm(&r) / norm(b)
}

/// Solves the system of `sim` by the assembled path and the matrix-free one (fine operator:
/// the assembled upper triangle; A₁ from `source`), same parameters.
fn both_solves<const D: usize>(
    sim: &Simulation<D>,
    method: Method,
    mut source: impl CoarseOperatorSource<D>,
) -> ((SolveReport, Vec<f64>), (SolveReport, Vec<f64>)) {
    let full = reassemble(sim);
    let (a, b) = (&full.matrix, &full.rhs);
    let cells = sim.row_cells();
    let ids = sim.row_ids();
    let cg = CgParams {
        tolerance: 1e-8,
        max_iterations: 2000,
    };
    let mg = method.multigrid_preset().map(|_| params(1));
    let mut assembled = LinearSolver::<D>::new(method, cg, mg.clone());
    let mut x1 = vec![0.0; b.len()];
    let r1 = assembled
        .solve(a, &cells, &ids, b, &mut x1)
        .expect("solves");
    let upper = SymmetricBlockCsr::new(a);
    let diag = block_diagonal(a);
    let fine = FineLevel {
        operator: &upper,
        block_diagonal: &diag,
    };
    let mut matrix_free = LinearSolver::<D>::new(method, cg, mg);
    let mut x2 = vec![0.0; b.len()];
    let r2 = matrix_free
        .solve_matrix_free(fine, &mut source, &cells, &ids, b, &mut x2)
        .expect("solves");
    assert_eq!(
        matrix_free.heap_bytes().operator,
        0,
        "no copy of A in the solver"
    );
    for (r, x) in [(&r1, &x1), (&r2, &x2)] {
        let res = relative_residual(a, b, x);
        assert!(res < 1.01e-8, "{method:?}: true residual {res:e} ({r:?})");
    }
    ((r1, x1), (r2, x2))
}

fn check_matrix_free_solve<const D: usize>() {
    let sim = moved::<D>(&[]);
    let full = reassemble(&sim);
    // A₁ from the assembled A: the hierarchy of the assembled path, bit for bit.
    let ((r1, x1), (r2, x2)) = both_solves(&sim, Method::SaChebMgcg, &full.matrix);
    assert!(r1.levels >= 3, "a real hierarchy: {r1:?}");
    assert_eq!(r1.levels, r2.levels);
    assert_eq!(r1.iterations, r2.iterations);
    assert_eq!(x1, x2, "same A1, same bits");

    // A₁ streamed: equal to round-off, so the same answer to the solver tolerance.
    let state = sim.state();
    let fluid = &sim.fluid;
    let streamed = |agg: &[u32], nc: usize| {
        stream_system(&state, fluid, Some((agg, nc)), &mut Assembly::default())
    };
    let ((r1, x1), (r2, x2)) = both_solves(&sim, Method::SaChebMgcg, streamed);
    assert!(
        r1.iterations.abs_diff(r2.iterations) <= 1,
        "{r1:?} vs {r2:?}"
    );
    let diff: Vec<f64> = x1.iter().zip(&x2).map(|(p, q)| p - q).collect();
    assert!(
        norm(&diff) <= 1e-7 * norm(&x1),
        "|x1 - x2| / |x1| = {:e}",
        norm(&diff) / norm(&x1)
    );

    // Jacobi-CG needs only the diagonal: identical iterates.
    let ((r1, x1), (r2, x2)) = both_solves(&sim, Method::JacobiCg, &full.matrix);
    assert_eq!((r1.iterations, x1), (r2.iterations, x2));
}

#[test]
fn matrix_free_solve_matches_the_assembled_solve_2d() {
    check_matrix_free_solve::<2>();
}

#[test]
fn matrix_free_solve_matches_the_assembled_solve_3d() {
    check_matrix_free_solve::<3>();
}

/// A system small enough to be the coarsest level: the matrix-free build factors A from its
/// products with the unit vectors.
#[test]
fn matrix_free_solve_of_a_system_that_fits_the_coarsest_level() {
    let sim = moved::<2>(&[]);
    let full = reassemble(&sim);
    let (a, b) = (&full.matrix, &full.rhs);
    assert!(a.n < 200);
    let mg = MultigridParams {
        coarsest_size: 10_000,
        ..params(1)
    };
    let cg = CgParams {
        tolerance: 1e-10,
        max_iterations: 100,
    };
    let upper = SymmetricBlockCsr::new(a);
    let diag = block_diagonal(a);
    let fine = FineLevel {
        operator: &upper,
        block_diagonal: &diag,
    };
    let mut solver = LinearSolver::<2>::new(Method::SaChebMgcg, cg, Some(mg));
    let mut never = |_: &[u32], _: usize| -> BlockCsr<2> { panic!("no coarse level to form") };
    let mut x = vec![0.0; b.len()];
    let r = solver
        .solve_matrix_free(
            fine,
            &mut never,
            &sim.row_cells(),
            &sim.row_ids(),
            b,
            &mut x,
        )
        .expect("solves");
    assert_eq!((r.levels, r.iterations), (1, 1), "{r:?}");
    assert!(relative_residual(a, b, &x) < 1e-10);
}

/// A kept hierarchy (rebuild_interval > 1) follows the particles to a new row order: the
/// matrix-free refresh (aggregates by stable id) gives the assembled refresh's iterates.
#[test]
fn matrix_free_refresh_follows_the_rows_like_the_assembled_refresh() {
    let mut sim = moved::<2>(&[]);
    let cg = CgParams {
        tolerance: 1e-8,
        max_iterations: 2000,
    };
    let mut assembled = LinearSolver::<2>::new(Method::SaChebMgcg, cg, Some(params(5)));
    let mut matrix_free = LinearSolver::<2>::new(Method::SaChebMgcg, cg, Some(params(5)));
    let mut orders = Vec::new();
    for step in 0..3 {
        if step > 0 {
            // New positions, a new bucket order of the same particles.
            run_steps(&mut sim, 3);
        }
        let full = reassemble(&sim);
        let (a, b) = (&full.matrix, &full.rhs);
        let (cells, ids) = (sim.row_cells(), sim.row_ids());
        orders.push(ids.clone());
        let mut x1 = vec![0.0; b.len()];
        let r1 = assembled.solve(a, &cells, &ids, b, &mut x1).unwrap();
        let upper = SymmetricBlockCsr::new(a);
        let diag = block_diagonal(a);
        let fine = FineLevel {
            operator: &upper,
            block_diagonal: &diag,
        };
        let mut x2 = vec![0.0; b.len()];
        let mut source = a;
        let r2 = matrix_free
            .solve_matrix_free(fine, &mut source, &cells, &ids, b, &mut x2)
            .unwrap();
        assert_eq!(r1.rebuilt, step == 0, "built once, then refreshed");
        assert_eq!(r2.rebuilt, r1.rebuilt);
        assert_eq!(r1.iterations, r2.iterations, "step {step}");
        assert_eq!(x1, x2, "step {step}: the same refreshed hierarchy");
        assert!(relative_residual(a, b, &x2) < 1.01e-8);
    }
    assert_ne!(orders[0], orders[2], "the rows were re-sorted in between");
    assert_eq!(matrix_free.hierarchy_builds, 1);
}

/// Positions and velocities of every particle, by stable id, as bits.
fn state_bits<const D: usize>(sim: &Simulation<D>) -> Vec<(u32, Vec<u64>)> {
    let p = &sim.particles;
    let mut out: Vec<(u32, Vec<u64>)> = (0..p.len())
        .map(|i| {
            let bits = p.x[i].iter().chain(&p.u[i]).map(|v| v.to_bits()).collect();
            (p.id[i], bits)
        })
        .collect();
    out.sort();
    out
}

#[test]
fn streamed_run_with_jacobi_cg_is_the_assembled_run_bit_for_bit() {
    let set = ["solver.method=jacobi-cg"];
    let mut assembled = build::<2>(&case_text::<2>(), &set);
    let mut streamed = build::<2>(&case_text::<2>(), &[set[0], "solver.operator=streamed"]);
    assert_eq!(streamed.solver.operator, OperatorMode::Streamed);
    for _ in 0..4 {
        let r1 = assembled.step().unwrap();
        let r2 = streamed.step().unwrap();
        assert_eq!(r1.solve.iterations, r2.solve.iterations);
        assert!(streamed.assembly.matrix.val.is_empty(), "A is not kept");
    }
    assert_eq!(state_bits(&assembled), state_bits(&streamed));
    // `--dump-system` asks for A: it is the A the step solved with.
    streamed.ensure_matrix();
    let (a1, b1) = assembled.system();
    let (a2, b2) = streamed.system();
    assert_eq!((&a1.row_ptr, &a1.col), (&a2.row_ptr, &a2.col));
    assert_eq!(a1.val, a2.val);
    assert_eq!(b1, b2);
}

/// `mode`: the streamed mode with the assembled triangle (`streamed`) or the matrix-free
/// operator (`"matrix-free"`, whose products differ from the triangle's by round-off).
fn check_streamed_multigrid_run<const D: usize>(mode: &str) {
    // rebuild_interval 10 (the preset): 12 steps build, refresh, then build again.
    let mut assembled = build::<D>(&case_text::<D>(), &[]);
    let mut streamed = build::<D>(&case_text::<D>(), &[&format!("solver.operator={mode}")]);
    for step in 1..=12 {
        let r1 = assembled.step().unwrap();
        let r2 = streamed.step().unwrap();
        assert_eq!(r1.solve.rebuilt, r2.solve.rebuilt, "step {step}");
        assert!(r2.solve.levels >= 3 && !r2.solve.fallback, "{:?}", r2.solve);
        assert!(
            r1.solve.iterations.abs_diff(r2.solve.iterations) <= 1,
            "step {step}: {} vs {} iterations",
            r1.solve.iterations,
            r2.solve.iterations
        );
        assert!(streamed.assembly.matrix.val.is_empty(), "A is not kept");
    }
    assert_eq!(streamed.solver.hierarchy_builds, 2);
    assert_eq!(streamed.solver.heap_bytes().operator, 0);
    assert!(streamed.fine_operator_bytes() > 0);
    // The two runs differ by round-off in A₁ only: velocities agree to the tolerance.
    let u = |s: &Simulation<D>| fluid_vector(s, &s.particles.u);
    let (u1, u2) = (u(&assembled), u(&streamed));
    let diff: Vec<f64> = u1.iter().zip(&u2).map(|(p, q)| p - q).collect();
    assert!(
        norm(&diff) <= 1e-6 * norm(&u1),
        "|u1 - u2| / |u1| = {:e}",
        norm(&diff) / norm(&u1)
    );
}

#[test]
fn streamed_multigrid_run_follows_the_assembled_run_2d() {
    check_streamed_multigrid_run::<2>("streamed");
}

#[test]
fn matrix_free_run_follows_the_assembled_run_2d() {
    check_streamed_multigrid_run::<2>("\"matrix-free\"");
}

#[test]
fn matrix_free_run_follows_the_assembled_run_3d() {
    check_streamed_multigrid_run::<3>("\"matrix-free\"");
}

#[test]
fn streamed_multigrid_run_follows_the_assembled_run_3d() {
    check_streamed_multigrid_run::<3>("streamed");
}

#[test]
fn streamed_operator_refuses_what_needs_the_assembled_matrix() {
    let text = case_text::<2>();
    let parse = |sets: &[&str]| {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        mph::case::parse_case(&text, "case.toml", &sets)
    };
    parse(&["solver.operator=streamed"]).expect("unsmoothed first transfer: accepted");
    parse(&["solver.operator=streamed", "solver.method=mgcg"]).expect("the paper's BMG");
    parse(&["solver.operator=streamed", "solver.method=cg"]).expect("plain CG");
    for (sets, needle) in [
        (
            &[
                "solver.operator=streamed",
                "multigrid.smooth_fine_transfer=true",
            ][..],
            "smooth_fine_transfer",
        ),
        (
            &["solver.operator=streamed", "solver.method=patch-mgcg"][..],
            "patch",
        ),
        (
            &[
                "solver.operator=streamed",
                "multigrid.smoother=\"l1-jacobi\"",
            ][..],
            "l1-jacobi",
        ),
    ] {
        let err = parse(sets).expect_err("refused").to_string();
        assert!(
            err.contains("solver.operator") && err.contains(needle),
            "{sets:?}: {err}"
        );
    }
    let err = parse(&["solver.operator=\"matrix_free\""])
        .expect_err("unknown mode")
        .to_string();
    assert!(
        err.contains("solver.operator") && err.contains("matrix-free"),
        "{err}"
    );
}

/// The default stays `assembled` and is not written into a case file.
#[test]
fn assembled_is_the_default_operator_and_is_not_serialised() {
    let case = mph::case::parse_case(&case_text::<2>(), "case.toml", &[]).unwrap();
    assert_eq!(case.solver.operator, OperatorMode::Assembled);
    let text = toml::to_string(&case).unwrap();
    assert!(!text.contains("operator"), "{text}");
    let streamed = mph::case::parse_case(
        &case_text::<2>(),
        "case.toml",
        &["solver.operator=streamed".into()],
    )
    .unwrap();
    assert!(toml::to_string(&streamed)
        .unwrap()
        .contains("operator = \"streamed\""));
}

/// A streamed multigrid run is the same bit for bit on 1 and 2 threads (the streamed A₁ and
/// b are gathered per row, the products summed in fixed chunks).
#[test]
fn streamed_run_is_the_same_on_one_and_two_threads() {
    for mode in ["streamed", "\"matrix-free\""] {
        let run = |threads: usize| {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .expect("a thread pool");
            pool.install(|| {
                let set = format!("solver.operator={mode}");
                let mut sim = build::<3>(&case_text::<3>(), &[&set]);
                let its: Vec<usize> = (0..3)
                    .map(|_| sim.step().unwrap().solve.iterations)
                    .collect();
                (its, state_bits(&sim))
            })
        };
        assert_eq!(run(1), run(2), "{mode}");
    }
}
