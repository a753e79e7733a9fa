//! `[multigrid] precision = "f32"`: the matrix-free operator keeps its values rounded to f32,
//! and the multigrid cycle smooths and forms residuals with that operator Â while CG
//! multiplies with A. Checked on a real 3D state (the shipped dam break at l = 2 mm, two
//! steps in): Â is exactly symmetric (up to the round-off of an f64 product) and within f32
//! round-off of A; the cycle built on it is a symmetric positive definite preconditioner;
//! CG with it reaches the true tolerance on the assembled A; the f32 kernels agree with the
//! portable one; 1 and 2 threads give the same bits.

use crate::common::*;
use mph::linalg::{CgParams, LinearOperator, Precision, Preconditioner};
use mph::multigrid::{MgPreconditioner, Multigrid, MultigridParams};
use mph::physics::assembly::stream_system;
use mph::physics::matrix_free::{GatherKernel, PairOperator};
use mph::physics::Assembly;
use mph::simulation::Simulation;
use mph::solver::{LinearSolver, Method};

/// A of the step and its copy with f32 values for the cycle.
fn operators(sim: &Simulation<3>) -> (PairOperator<3>, PairOperator<3>) {
    let op = PairOperator::new(&sim.state(), &sim.fluid, sim.domain.as_ref());
    let mut single = op.clone();
    single.set_cycle_precision(Precision::F32);
    assert_eq!(single.cycle_precision(), Precision::F32);
    (op, single)
}

/// The shipped solver's multigrid (unsmoothed first transfer) with a small coarsest level,
/// so that the 1,000 particles make a hierarchy of several levels.
fn params(precision: Precision) -> MultigridParams {
    MultigridParams {
        smooth_fine_transfer: false,
        coarsest_size: 8,
        precision,
        ..MultigridParams::smoothed_chebyshev()
    }
}

/// The hierarchy of the step for the fine operator `fine` (A₁ streamed from the rows of A).
fn hierarchy(sim: &Simulation<3>, fine: &PairOperator<3>, p: &MultigridParams) -> Multigrid<3> {
    let diag = fine.block_diagonal();
    let level = mph::multigrid::FineLevel {
        operator: fine,
        block_diagonal: &diag,
    };
    let state = sim.state();
    let mut source = |agg: &[u32], nc: usize| {
        stream_system(
            &state,
            &sim.fluid,
            Some((agg, nc)),
            &mut Assembly::default(),
        )
    };
    Multigrid::build_matrix_free(level, &sim.row_cells(), &mut source, p).expect("SPD levels")
}

fn precondition(mg: &mut Multigrid<3>, fine: &PairOperator<3>, r: &[f64]) -> Vec<f64> {
    let mut z = vec![f64::NAN; r.len()];
    MgPreconditioner { fine, mg }.apply(r, &mut z);
    z
}

// Â is symmetric to the round-off of an f64 product (its rounded pair values are symmetric
// exactly: a value rounded differently on the two sides of a pair would show at 1e-8), and
// differs from A by f32 round-off, not more, not zero. Dropping the copy gives A again.
#[test]
fn single_precision_operator_is_symmetric_and_close_to_a() {
    let sim = dam_break_3d_prepared();
    let (op, mut single) = operators(&sim);
    let n = op.size();
    let mut rng = Rng::new(7);
    for _ in 0..3 {
        let (x, y) = (rng.vector(n, 1.0), rng.vector(n, 1.0));
        let ax = product(&op, &x);
        let (hx, hy) = (cycle_of(&single, &x), cycle_of(&single, &y));
        let scale = norm(&hx) * norm(&y) + norm(&hy) * norm(&x);
        let asym = (dot(&x, &hy) - dot(&y, &hx)).abs() / scale;
        assert!(asym <= 1e-13, "xᵀÂy − yᵀÂx = {asym:.2e} of ‖Âx‖‖y‖");
        let diff: Vec<f64> = hx.iter().zip(&ax).map(|(a, b)| a - b).collect();
        let rel = norm(&diff) / norm(&ax);
        println!("xᵀÂy − yᵀÂx {asym:.2e}; ‖Âx − Ax‖ = {rel:.2e} ‖Ax‖");
        assert!(rel > 1e-10 && rel < 1e-6, "‖Âx − Ax‖ / ‖Ax‖ = {rel:.2e}");
        // xᵀÂx > 0 and close to xᵀAx.
        let (q, qa) = (dot(&x, &hx), dot(&x, &ax));
        assert!(
            q > 0.0 && (q - qa).abs() <= 1e-6 * qa,
            "xᵀÂx {q} vs xᵀAx {qa}"
        );
        // CG's own product is A's, bit for bit.
        assert_eq!(product(&single, &x), ax, "apply must stay the f64 operator");
    }
    let with_copy = single.heap_bytes();
    single.set_cycle_precision(Precision::F64);
    assert_eq!(single.cycle_precision(), Precision::F64);
    let x = rng.vector(n, 1.0);
    assert_eq!(cycle_of(&single, &x), product(&op, &x));
    // `single` was cloned from `op` (a clone's capacities are its lengths).
    assert_eq!(
        single.heap_bytes(),
        op.clone().heap_bytes(),
        "the copy is freed"
    );
    assert!(with_copy > single.heap_bytes() + 4 * op.entry_counts().0);
}

// The f32 cycle, M = V-cycle of Â: xᵀMy = yᵀMx to round-off and xᵀMx > 0 (SPD, as CG
// requires); it differs from the f64 cycle by f32 round-off carried through the cycle.
#[test]
fn single_precision_cycle_is_symmetric_positive_definite() {
    let sim = dam_break_3d_prepared();
    let (op, single) = operators(&sim);
    let mut mg32 = hierarchy(&sim, &single, &params(Precision::F32));
    let mut mg64 = hierarchy(&sim, &op, &params(Precision::F64));
    assert!(mg32.levels.len() >= 2, "a real hierarchy:\n{mg32}");
    let n = op.size();
    let mut rng = Rng::new(11);
    for _ in 0..4 {
        let (x, y) = (rng.vector(n, 1.0), rng.vector(n, 1.0));
        let (mx, my) = (
            precondition(&mut mg32, &single, &x),
            precondition(&mut mg32, &single, &y),
        );
        let asym = (dot(&x, &my) - dot(&y, &mx)).abs() / (norm(&x) * norm(&my));
        assert!(asym <= 1e-10, "xᵀMy − yᵀMx = {asym:.2e}");
        let q = dot(&x, &mx);
        assert!(q > 0.0, "xᵀMx = {q}");
        let m64 = precondition(&mut mg64, &op, &x);
        let diff: Vec<f64> = mx.iter().zip(&m64).map(|(a, b)| a - b).collect();
        let rel = norm(&diff) / norm(&m64);
        println!("xᵀMy − yᵀMx {asym:.2e}; ‖M₃₂x − M₆₄x‖ = {rel:.2e} ‖M₆₄x‖");
        assert!(
            rel > 0.0 && rel < 1e-3,
            "f32 and f64 cycles differ by {rel:.2e}"
        );
    }
}

// CG (products with A in f64) preconditioned by the f32 cycle converges to the tolerance on
// the true residual of the assembled A, in about as many iterations as with the f64 cycle.
#[test]
fn cg_with_the_single_precision_cycle_reaches_the_tolerance() {
    let sim = dam_break_3d_prepared();
    let full = reassemble(&sim);
    let (a, b) = (&full.matrix, &full.rhs);
    let (op, single) = operators(&sim);
    let cg = CgParams {
        tolerance: 1e-8,
        max_iterations: 500,
    };
    let solve = |fine: &PairOperator<3>, precision| {
        let diag = fine.block_diagonal();
        let level = mph::multigrid::FineLevel {
            operator: fine,
            block_diagonal: &diag,
        };
        let state = sim.state();
        let mut source = |agg: &[u32], nc: usize| {
            stream_system(
                &state,
                &sim.fluid,
                Some((agg, nc)),
                &mut Assembly::default(),
            )
        };
        let mut solver = LinearSolver::<3>::new(Method::SaChebMgcg, cg, Some(params(precision)));
        let mut x = vec![0.0; b.len()];
        let report = solver
            .solve_matrix_free(
                level,
                &mut source,
                &sim.row_cells(),
                &sim.row_ids(),
                b,
                &mut x,
            )
            .expect("converges");
        (report, x)
    };
    let (r64, x64) = solve(&op, Precision::F64);
    let (r32, x32) = solve(&single, Precision::F32);
    for (r, x) in [(&r64, &x64), (&r32, &x32)] {
        let ax = matvec(a, x);
        let res: Vec<f64> = b.iter().zip(&ax).map(|(p, q)| p - q).collect();
        let true_res = norm(&res) / norm(b);
        println!("{} iterations, true residual {true_res:.2e}", r.iterations);
        assert!(
            !r.fallback && true_res < 1.01e-8,
            "{r:?}: true residual {true_res:e}"
        );
    }
    assert!(
        r32.iterations <= r64.iterations + 2,
        "f32 cycle: {} iterations against {}",
        r32.iterations,
        r64.iterations
    );
}

// The AVX2+FMA kernel on the f32 values agrees with the portable one on them to 1e-14 (both
// widen the same f32 values and compute in f64, grouped differently).
#[test]
fn single_precision_simd_kernel_agrees_with_portable() {
    if !GatherKernel::Avx2Fma.is_available() {
        println!("skipped: this CPU has no AVX2+FMA");
        return;
    }
    let sim = dam_break_3d_prepared();
    let (_, mut single) = operators(&sim);
    let x = Rng::new(13).vector(single.size(), 1.0);
    assert!(single.set_kernel(GatherKernel::Portable));
    let portable = cycle_of(&single, &x);
    assert!(single.set_kernel(GatherKernel::Avx2Fma));
    let simd = cycle_of(&single, &x);
    assert_eq!(simd, cycle_of(&single, &x), "deterministic");
    let diff: Vec<f64> = simd.iter().zip(&portable).map(|(a, b)| a - b).collect();
    let rel = norm(&diff) / norm(&portable);
    println!("‖Â_avx2 x − Â_portable x‖ = {rel:.2e} ‖Â x‖");
    assert!(
        diff.iter().any(|&d| d != 0.0),
        "identical bits: did AVX2 run?"
    );
    assert!(rel <= 1e-14, "kernels differ by {rel:.2e}");
}

// Â x and the f32 cycle give the same bits on 1 and 2 threads (the products are large
// enough to run in parallel).
#[test]
fn single_precision_cycle_is_thread_independent() {
    let sim = dam_break_3d_prepared();
    let x = Rng::new(17).vector(sim.fluid.rows() * 3, 1.0);
    let run = |threads| {
        in_pool(threads, || {
            let (_, single) = operators(&sim);
            assert!(
                single.entry_counts().0 > 20_000,
                "large enough for parallel products"
            );
            let mut mg = hierarchy(&sim, &single, &params(Precision::F32));
            (cycle_of(&single, &x), precondition(&mut mg, &single, &x))
        })
    };
    let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
    let ((h1, m1), (h2, m2)) = (run(1), run(2));
    assert_eq!(bits(&h1), bits(&h2), "Â x differs with 2 threads");
    assert_eq!(bits(&m1), bits(&m2), "the f32 cycle differs with 2 threads");
}

// A bad value is refused with the key named, exit code 2; f32 with an operator that keeps
// no f32 copy is refused too.
#[test]
fn bad_precision_is_exit_2() {
    let case = shipped_case("dam_break_3d.toml");
    for (set, expect) in [
        ("multigrid.precision=f16", "precision"),
        ("solver.operator=streamed", "multigrid.precision"),
    ] {
        let mut args = vec!["run", &case, "--quiet", "--set", set];
        if !set.starts_with("multigrid") {
            args.extend(["--set", "multigrid.precision=f32"]);
        }
        let o = mph(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{set}: {err}");
        assert!(err.contains(expect), "{set}: message names the key: {err}");
    }
}
