//! `[multigrid] cycle_viscosity_radius_ratio`: the matrix-free operator keeps a second
//! viscous operator K̂_μ, the shear viscosity's pair formula with a shorter kernel radius h_c,
//! and the multigrid cycle smooths and forms residuals with Â = (ρ/Δt) I + K̂_μ + C Λ Cᵀ while
//! CG multiplies with A. Checked on a real 3D state (the shipped dam break at l = 2 mm, two
//! steps in): Â equals the assembled system of the same state with h_v = h_c (an independent
//! code path) and is symmetric positive definite; with h_c = h_v it is A bit for bit; the
//! cycle built on it is symmetric positive definite; CG with it reaches the tolerance on the
//! true residual of the assembled A; 1 and 2 threads give the same bits; bad values exit 2.

use crate::common::*;
use mph::kernel::Kernel;
use mph::linalg::{LinearOperator, Precision, Preconditioner};
use mph::multigrid::{MgPreconditioner, Multigrid};
use mph::physics::assembly::assemble;
use mph::physics::matrix_free::{GatherKernel, PairOperator};
use mph::physics::model::Model;
use mph::physics::terms::State;
use mph::physics::Assembly;
use mph::simulation::Simulation;

/// A of the step, with the cycle's viscous operator at h_c = `ratio` · l.
fn operator(sim: &Simulation<3>, ratio: Option<f64>) -> PairOperator<3> {
    let mut op = PairOperator::default();
    op.set_cycle_viscosity_radius(ratio.map(|r| r * sim.model.spacing));
    op.rebuild(&sim.state(), &sim.fluid, sim.domain.as_ref());
    op
}

/// The shipped solver's multigrid (unsmoothed first transfer) with a small coarsest level,
/// so that the 1,000 particles make a hierarchy of several levels.
fn precondition(mg: &mut Multigrid<3>, fine: &PairOperator<3>, r: &[f64]) -> Vec<f64> {
    let mut z = vec![f64::NAN; r.len()];
    MgPreconditioner { fine, mg }.apply(r, &mut z);
    z
}

// Â x equals the assembled matrix of the same state with h_v replaced by h_c (the assembly's
// rows, an independent code path), to round-off (to the f32 rounding of K̂_μ's coefficients
// for h_c ≤ h_p, where they sit on C's lists: tests/integration/fused_cycle_operator.rs); Â is symmetric to round-off, and
// xᵀÂx ≥ (ρ/Δt)|x|² (K̂_μ and C Λ Cᵀ are sums of positive semi-definite pair terms), so it is
// positive definite; it differs from A (the viscous operators differ); CG's product stays A.
// The cycle's diagonal is Â's.
#[test]
fn short_operator_is_the_short_radius_system_and_spd() {
    let sim = dam_break_3d_prepared();
    let l = sim.model.spacing;
    let exact = operator(&sim, None);
    for ratio in [1.75, 2.5] {
        let op = operator(&sim, Some(ratio));
        // f32 coefficients on C's lists within h_p (1.75 l here), f64 on its own beyond.
        let shared = ratio <= 1.75;
        assert_eq!(op.cycle_on_shared_lists(), shared);
        let tol = if shared { 1e-8 } else { 1e-12 };
        let short = Model {
            kv: Kernel::new(3, l, ratio * l),
            ..sim.model.clone()
        };
        let mut reference = Assembly::default();
        let state = State {
            model: &short,
            ..sim.state()
        };
        assemble(&state, &sim.fluid, &mut reference);
        let a_hat = &reference.matrix;
        let (mu, c) = exact.entry_counts();
        let short_entries = op.cycle_viscosity_entries().expect("kept");
        println!("h_c = {ratio} l: {short_entries} K̂_μ entries against {mu} (C: {c})");
        assert!(short_entries < mu, "shorter lists");
        let n = op.size();
        let mass = sim.model.materials[0].density / sim.model.dt;
        let mut rng = Rng::new(5);
        for _ in 0..3 {
            let (x, y) = (rng.vector(n, 1.0), rng.vector(n, 1.0));
            let (hx, hy) = (cycle_of(&op, &x), cycle_of(&op, &y));
            let reference = matvec(a_hat, &x);
            let diff: Vec<f64> = hx.iter().zip(&reference).map(|(a, b)| a - b).collect();
            let rel = max_abs(&diff) / max_abs(&reference);
            let asym = (dot(&x, &hy) - dot(&y, &hx)).abs() / (norm(&hx) * norm(&y));
            let ax = product(&op, &x);
            let from_a: Vec<f64> = hx.iter().zip(&ax).map(|(a, b)| a - b).collect();
            let from_a = norm(&from_a) / norm(&ax);
            println!("  Âx vs assembled {rel:.1e}, asym {asym:.1e}, ‖Âx − Ax‖ {from_a:.1e}");
            assert!(rel < tol, "Âx differs from the assembled Â by {rel:.2e}");
            assert!(asym < 1e-13, "xᵀÂy − yᵀÂx = {asym:.2e}");
            assert!(from_a > 1e-6, "Â is not A");
            assert_eq!(bits(&ax), bits(&product(&exact, &x)), "CG's product is A's");
            let q = dot(&x, &hx);
            assert!(q >= mass * dot(&x, &x) * (1.0 - 1e-12), "xᵀÂx = {q}");
        }
        // A smooth field (a shear flow u_x = sin(z/L)) too, where C Λ Cᵀ does not dominate.
        let x: Vec<f64> = (0..sim.fluid.rows())
            .flat_map(|i| {
                let p = sim.particles.x[sim.fluid.particle[i] as usize];
                [(p[2] / 0.02).sin(), 0.0, 0.0]
            })
            .collect();
        assert!(dot(&x, &cycle_of(&op, &x)) >= mass * dot(&x, &x) * (1.0 - 1e-12));
        // The cycle's diagonal blocks are those of the assembled Â.
        let d = op.cycle_block_diagonal();
        // (The f32 rounding moves an entry by at most 2^-24 Σ_j a_ij ≤ 2^-24 tr B̂_i.)
        for (i, b) in d.iter().enumerate() {
            let k = a_hat.find(i, i).expect("diagonal block");
            let trace: f64 = (0..3).map(|r| b[r][r]).sum();
            let scale = if shared { trace } else { 0.0 };
            for (row, reference) in b.iter().zip(&a_hat.val[k]) {
                for (&p, &q) in row.iter().zip(reference) {
                    let bound = tol * q.abs().max(mass).max(scale);
                    assert!((p - q).abs() <= bound, "{p} vs {q}");
                }
            }
        }
        let scalar = op.diagonal_for_preconditioner().expect("Â's diagonal");
        assert_eq!(scalar.len(), n);
        assert!((0..n).all(|k| scalar[k] == d[k / 3][k % 3][k % 3]));
    }
}

// With h_c = h_v the second viscous operator is built by the same code as A's: Â x, its
// diagonal and the cycle are A's bit for bit.
#[test]
fn short_operator_at_the_viscosity_radius_is_a_exactly() {
    let sim = dam_break_3d_prepared();
    let exact = operator(&sim, None);
    let same = operator(&sim, Some(3.5));
    assert_eq!(same.cycle_viscosity_entries(), Some(exact.entry_counts().0));
    assert!(exact.diagonal_for_preconditioner().is_none());
    let x = Rng::new(3).vector(exact.size(), 1.0);
    assert_eq!(bits(&cycle_of(&same, &x)), bits(&product(&exact, &x)));
    assert_eq!(same.cycle_block_diagonal(), exact.block_diagonal());
    let mut mg_exact = short_cycle_hierarchy(&sim, &exact);
    let mut mg_same = short_cycle_hierarchy(&sim, &same);
    assert_eq!(
        bits(&precondition(&mut mg_same, &same, &x)),
        bits(&precondition(&mut mg_exact, &exact, &x))
    );
}

// The cycle with Â, M: xᵀMy = yᵀMx to round-off and xᵀMx > 0 (SPD, as CG requires), with
// A₁ = P₀ᵀ A P₀; it differs from the cycle with A.
#[test]
fn short_range_cycle_is_symmetric_positive_definite() {
    let sim = dam_break_3d_prepared();
    let exact = operator(&sim, None);
    let n = exact.size();
    let mut mg_exact = short_cycle_hierarchy(&sim, &exact);
    for ratio in [1.75, 2.5] {
        let op = operator(&sim, Some(ratio));
        let mut mg = short_cycle_hierarchy(&sim, &op);
        assert!(mg.levels.len() >= 2, "a real hierarchy:\n{mg}");
        let mut rng = Rng::new(11);
        for _ in 0..4 {
            let (x, y) = (rng.vector(n, 1.0), rng.vector(n, 1.0));
            let (mx, my) = (
                precondition(&mut mg, &op, &x),
                precondition(&mut mg, &op, &y),
            );
            let asym = (dot(&x, &my) - dot(&y, &mx)).abs() / (norm(&x) * norm(&my));
            let q = dot(&x, &mx);
            let me = precondition(&mut mg_exact, &exact, &x);
            let diff: Vec<f64> = mx.iter().zip(&me).map(|(a, b)| a - b).collect();
            let rel = norm(&diff) / norm(&me);
            println!("h_c = {ratio} l: xᵀMy − yᵀMx {asym:.2e}, xᵀMx {q:.3e}, ‖M̂x − Mx‖ {rel:.2e}");
            assert!(asym <= 1e-10, "xᵀMy − yᵀMx = {asym:.2e}");
            assert!(q > 0.0, "xᵀMx = {q}");
            assert!(rel > 1e-6, "the cycle uses Â");
        }
    }
}

// CG (products with A) preconditioned by the cycle of Â converges to the tolerance on the
// true residual of the assembled A without falling back to Jacobi-CG, alone and with the
// f32 copy of Â's values.
#[test]
fn cg_with_the_short_range_cycle_reaches_the_tolerance() {
    let sim = dam_break_3d_prepared();
    let full = reassemble(&sim);
    let (a, b) = (&full.matrix, &full.rhs);
    let solve = |fine: &PairOperator<3>| short_cycle_cg(&sim, fine, b);
    let (r_exact, _) = solve(&operator(&sim, None));
    let mut single = operator(&sim, Some(1.75));
    single.set_cycle_precision(Precision::F32);
    assert_eq!(single.cycle_precision(), Precision::F32);
    for (name, op) in [
        ("1.75", operator(&sim, Some(1.75))),
        ("2.5", operator(&sim, Some(2.5))),
        ("1.75, f32", single),
    ] {
        let (r, x) = solve(&op);
        let ax = matvec(a, &x);
        let res: Vec<f64> = b.iter().zip(&ax).map(|(p, q)| p - q).collect();
        let true_res = norm(&res) / norm(b);
        println!(
            "h_c = {name}: {} iterations (Â = A: {}), true residual {true_res:.2e}",
            r.iterations, r_exact.iterations
        );
        assert!(
            !r.fallback && true_res < 1.01e-8,
            "{r:?}: true residual {true_res:e}"
        );
        assert!(
            r.iterations <= 2 * r_exact.iterations,
            "{} iterations against {}",
            r.iterations,
            r_exact.iterations
        );
    }
}

// The AVX2+FMA kernel runs the short lists too and agrees with the portable one.
#[test]
fn short_operator_simd_kernel_agrees_with_portable() {
    if !GatherKernel::Avx2Fma.is_available() {
        println!("skipped: this CPU has no AVX2+FMA");
        return;
    }
    let sim = dam_break_3d_prepared();
    let mut op = operator(&sim, Some(1.75));
    let x = Rng::new(13).vector(op.size(), 1.0);
    assert!(op.set_kernel(GatherKernel::Portable));
    let portable = cycle_of(&op, &x);
    assert!(op.set_kernel(GatherKernel::Avx2Fma));
    let simd = cycle_of(&op, &x);
    let diff: Vec<f64> = simd.iter().zip(&portable).map(|(a, b)| a - b).collect();
    let rel = norm(&diff) / norm(&portable);
    assert!(
        diff.iter().any(|&d| d != 0.0),
        "identical bits: did AVX2 run?"
    );
    assert!(rel <= 1e-14, "kernels differ by {rel:.2e}");
}

// Â x and the cycle on it give the same bits on 1 and 2 threads (the products are large
// enough to run in parallel).
#[test]
fn short_range_cycle_is_thread_independent() {
    let sim = dam_break_3d_prepared();
    let x = Rng::new(17).vector(sim.fluid.rows() * 3, 1.0);
    let run = |threads| {
        in_pool(threads, || {
            let op = operator(&sim, Some(1.75));
            assert!(
                op.entry_counts().0 > 20_000,
                "large enough for parallel products"
            );
            let mut mg = short_cycle_hierarchy(&sim, &op);
            (cycle_of(&op, &x), precondition(&mut mg, &op, &x))
        })
    };
    let ((h1, m1), (h2, m2)) = (run(1), run(2));
    assert_eq!(bits(&h1), bits(&h2), "Â x differs with 2 threads");
    assert_eq!(bits(&m1), bits(&m2), "the cycle differs with 2 threads");
}

// Values outside [pressure_radius_ratio, viscosity_radius_ratio], non-positive or not a
// number, or a ratio below h_v's with an operator that has no separate cycle operator (a
// case's streamed or assembled operator, `mph solve-system`'s dumped A), are refused with the
// key named, exit code 2.
#[test]
fn bad_cycle_viscosity_radius_ratio_is_exit_2() {
    let case = shipped_case("dam_break_3d.toml");
    let key = "multigrid.cycle_viscosity_radius_ratio";
    for (extra, value, hint) in [
        (None, "1.5", "[1.75, 3.5]"),
        (None, "3.6", "[1.75, 3.5]"),
        (None, "-1.0", "positive"),
        (None, "nan", "positive"),
        (Some("solver.operator=streamed"), "2.0", "matrix-free"),
        (Some("solver.operator=assembled"), "2.0", "matrix-free"),
    ] {
        let set = format!("{key}={value}");
        let mut args = vec!["run", &case, "--quiet", "--set", &set];
        if let Some(e) = extra {
            args.extend(["--set", e]);
        }
        let o = mph(&args);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(key), "{args:?}: names the key: {err}");
        assert!(err.contains(hint), "{args:?}: says why: {err}");
    }
    // h_c = h_v is A itself: accepted with the assembled operator (the shipped case sets the
    // key, and can still be switched to another operator this way).
    let out = temp_dir("short_range_cycle", "assembled");
    let o = mph(&[
        "run",
        &case,
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "spacing=4e-3",
        "--set",
        "time_step=4e-3",
        "--set",
        "end_time=4e-3",
        "--set",
        "solver.operator=assembled",
        "--set",
        &format!("{key}=3.5"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let _ = std::fs::remove_dir_all(&out);
    let fixture = format!(
        "{}/tests/data/dam_break_2d_l2e-3_step3",
        env!("CARGO_MANIFEST_DIR")
    );
    let o = mph(&[
        "solve-system",
        &fixture,
        "--solvers",
        "mgcg",
        "--mg",
        "cycle_viscosity_radius_ratio=2.0",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "solve-system: {err}");
    assert!(err.contains("cycle_viscosity_radius_ratio") && err.contains("matrix-free"));
}
