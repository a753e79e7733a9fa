//! The cycle's short-range K̂_μ on C's lists (h_c ≤ h_p, the shipped R = 1.75): its f32
//! coefficients aligned to C's fluid-row lists and the fused product (one walk over a row's C
//! list for K̂_μ and C Λ Cᵀ's second pass) against session 7's layout, K̂_μ on its own lists
//! in f64 with two walks (`PairOperator::set_cycle_shared_lists(false)`), on a real 3D state
//! (the shipped dam break at l = 2 mm, two steps in): the same Â to the f32 rounding of
//! K̂_μ's coefficients, symmetric and positive definite, the same diagonal to that rounding,
//! AVX2 equal to portable, 1 and 2 threads bit-identical, less memory, and CG with its cycle
//! reaching the tolerance on the assembled A in the same iterations.

use crate::common::*;
use mph::linalg::{LinearOperator, Precision, Preconditioner};
use mph::multigrid::MgPreconditioner;
use mph::physics::matrix_free::{GatherKernel, PairOperator};
use mph::simulation::Simulation;

/// A of the step with the cycle's K̂_μ at h_c = 1.75 l (= h_p), on C's lists or its own.
fn operator(sim: &Simulation<3>, shared: bool) -> PairOperator<3> {
    let mut op = PairOperator::default();
    op.set_cycle_viscosity_radius(Some(1.75 * sim.model.spacing));
    op.set_cycle_shared_lists(shared);
    op.rebuild(&sim.state(), &sim.fluid, sim.domain.as_ref());
    assert_eq!(op.cycle_on_shared_lists(), shared);
    op
}

// The fused Â equals session 7's Â to the f32 rounding of K̂_μ's coefficients (relative
// 2^-24 on a part of Â x that C Λ Cᵀ outweighs by ~10³, so ≤ 1e-8 of ‖Â x‖, and not zero:
// the coefficients are rounded), for random and smooth fields, while Â and A differ by
// ~1e-2: a missing, doubled or sign-flipped entry, or a wall read as fluid, breaks it. The
// same K̂_μ entries, the same diagonal blocks to the rounding, CG's product A bit for bit.
#[test]
fn fused_operator_is_the_two_list_operator_to_f32_rounding() {
    let sim = dam_break_3d_prepared();
    let own = operator(&sim, false);
    let fused = operator(&sim, true);
    assert_eq!(
        own.cycle_viscosity_entries(),
        fused.cycle_viscosity_entries()
    );
    let n = own.size();
    let mut rng = Rng::new(21);
    let smooth: Vec<f64> = (0..sim.fluid.rows())
        .flat_map(|i| {
            let p = sim.particles.x[sim.fluid.particle[i] as usize];
            [(p[2] / 0.02).sin(), (p[0] / 0.03).cos(), 0.1 * p[1]]
        })
        .collect();
    for x in [rng.vector(n, 1.0), rng.vector(n, 1.0), smooth] {
        let (h_own, h_fused) = (cycle_of(&own, &x), cycle_of(&fused, &x));
        let rel = rel_diff(&h_fused, &h_own);
        let from_a = rel_diff(&h_own, &product(&own, &x));
        println!("‖Â_fused x − Â x‖ {rel:.2e} ‖Â x‖ (‖Â x − A x‖ {from_a:.1e})");
        assert!(rel <= 1e-8, "fused Â differs by {rel:.2e}");
        assert!(rel > 0.0, "identical bits: are the coefficients f32?");
        assert!(from_a > 1e-4);
        assert_eq!(bits(&product(&fused, &x)), bits(&product(&own, &x)), "A");
    }
    let (d_own, d_fused) = (own.cycle_block_diagonal(), fused.cycle_block_diagonal());
    // Each entry moves by at most 2^-24 Σ_j a_ij ≤ 2^-24 tr B̂_i.
    for (a, b) in d_own.iter().zip(&d_fused) {
        let trace: f64 = (0..3).map(|r| a[r][r]).sum();
        for (ra, rb) in a.iter().zip(b) {
            for (&p, &q) in ra.iter().zip(rb) {
                assert!((p - q).abs() <= 1e-7 * trace, "{p} vs {q} (trace {trace})");
            }
        }
    }
    assert!(
        fused.heap_bytes() < own.heap_bytes(),
        "shared lists save memory"
    );
    assert!(
        fused.cycle_bytes() < own.cycle_bytes(),
        "and bytes per product"
    );
}

// The fused Â is symmetric (g_ij rounds to the same f32 as g_ji, C[m,i] = −C[i,m]) and
// positive definite, xᵀÂx ≥ (ρ/Δt)|x|²: B̂_i adds each fluid pair with its rounded
// coefficient, so every pair term stays positive semi-definite. With the f32 copy of the
// other values too.
#[test]
fn fused_operator_is_symmetric_positive_definite() {
    let sim = dam_break_3d_prepared();
    let mass = sim.model.materials[0].density / sim.model.dt;
    let mut single = operator(&sim, true);
    single.set_cycle_precision(Precision::F32);
    assert_eq!(single.cycle_precision(), Precision::F32);
    for op in [operator(&sim, true), single] {
        let n = op.size();
        let mut rng = Rng::new(23);
        for _ in 0..4 {
            let (x, y) = (rng.vector(n, 1.0), rng.vector(n, 1.0));
            let (hx, hy) = (cycle_of(&op, &x), cycle_of(&op, &y));
            let asym = (dot(&x, &hy) - dot(&y, &hx)).abs() / (norm(&hx) * norm(&y));
            let q = dot(&x, &hx);
            println!(
                "asym {asym:.1e}, xᵀÂx / (ρ/Δt)|x|² = {:.3}",
                q / (mass * dot(&x, &x))
            );
            assert!(asym < 1e-13, "xᵀÂy − yᵀÂx = {asym:.2e}");
            assert!(q >= mass * dot(&x, &x) * (1.0 - 1e-12), "xᵀÂx = {q}");
        }
    }
}

// The AVX2+FMA fused kernel (gathered t_m, C components, positions and x; wall nodes
// redirected to the row itself) agrees with the portable one to round-off, with f64 and with
// f32 values.
#[test]
fn fused_simd_kernel_agrees_with_portable() {
    if !GatherKernel::Avx2Fma.is_available() {
        println!("skipped: this CPU has no AVX2+FMA");
        return;
    }
    let sim = dam_break_3d_prepared();
    let mut single = operator(&sim, true);
    single.set_cycle_precision(Precision::F32);
    for mut op in [operator(&sim, true), single] {
        let x = Rng::new(29).vector(op.size(), 1.0);
        assert!(op.set_kernel(GatherKernel::Portable));
        let portable = cycle_of(&op, &x);
        assert!(op.set_kernel(GatherKernel::Avx2Fma));
        let simd = cycle_of(&op, &x);
        assert_eq!(bits(&simd), bits(&cycle_of(&op, &x)), "deterministic");
        let rel = rel_diff(&simd, &portable);
        println!("‖Â_avx2 x − Â_portable x‖ = {rel:.2e} ‖Â x‖");
        assert!(
            bits(&simd) != bits(&portable),
            "identical bits: did AVX2 run?"
        );
        assert!(rel <= 1e-14, "kernels differ by {rel:.2e}");
    }
}

// The fused Â x and the cycle on it give the same bits on 1 and 2 threads (the products
// are large enough to run in parallel).
#[test]
fn fused_cycle_is_thread_independent() {
    let sim = dam_break_3d_prepared();
    let x = Rng::new(31).vector(sim.fluid.rows() * 3, 1.0);
    let run = |threads| {
        in_pool(threads, || {
            let op = operator(&sim, true);
            assert!(op.entry_counts().0 > 20_000, "parallel products");
            let mut mg = short_cycle_hierarchy(&sim, &op);
            let mut z = vec![f64::NAN; x.len()];
            MgPreconditioner {
                fine: &op,
                mg: &mut mg,
            }
            .apply(&x, &mut z);
            (cycle_of(&op, &x), z)
        })
    };
    let ((h1, m1), (h2, m2)) = (run(1), run(2));
    assert_eq!(bits(&h1), bits(&h2), "Â x differs with 2 threads");
    assert_eq!(bits(&m1), bits(&m2), "the cycle differs with 2 threads");
}

// CG (products with A) preconditioned by the cycle of the fused Â reaches 1e-8 on the true
// residual of the assembled A, without fallback, in the iterations of session 7's Â (± 1).
#[test]
fn cg_with_the_fused_cycle_matches_the_two_list_cycle() {
    let sim = dam_break_3d_prepared();
    let full = reassemble(&sim);
    let (a, b) = (&full.matrix, &full.rhs);
    let solve = |fine: &PairOperator<3>| {
        let (report, x) = short_cycle_cg(&sim, fine, b);
        let ax = matvec(a, &x);
        let res: Vec<f64> = b.iter().zip(&ax).map(|(p, q)| p - q).collect();
        (report, norm(&res) / norm(b))
    };
    let (r_own, _) = solve(&operator(&sim, false));
    let (r, true_res) = solve(&operator(&sim, true));
    println!(
        "fused: {} iterations (two lists: {}), true residual {true_res:.2e}",
        r.iterations, r_own.iterations
    );
    assert!(!r.fallback && true_res < 1.01e-8, "{r:?}: {true_res:e}");
    assert!(r.iterations.abs_diff(r_own.iterations) <= 1);
}
