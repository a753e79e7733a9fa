//! The fused short-range cycle product (tests/integration/fused_cycle_operator.rs) on rows whose pairs
//! wrap around periodic axes. The shipped matrix-free 3D cases keep their fluid away from the
//! periodic boundaries (the thick-wall case wraps only wall–wall pairs), so the fused kernels'
//! minimum-image branch needs a state of its own: a fluid layer that fills a box periodic
//! along x and y, on a floor, two steps in.

use crate::common::*;
use mph::linalg::LinearOperator;
use mph::physics::matrix_free::{GatherKernel, PairOperator};
use mph::simulation::Simulation;

/// A fluid layer 0.024 × 0.024 × 0.008 m filling the period along x and y at l = 2 mm
/// (576 fluid particles), on a floor three layers thick. The period is 12 spacings (the
/// fewest that hold 3 background cells of 3.5 l), so rows within h_v of a side wrap.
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

fn prepared() -> Simulation<3> {
    let mut sim = build::<3>(PERIODIC_LAYER, &[]);
    run_steps(&mut sim, 2);
    sim.prepare_step().expect("a prepared step");
    sim
}

/// A of the step with the cycle's K̂_μ at h_c = h_p, fused on C's lists or on its own lists;
/// `wrap = false` builds it as if no axis were periodic (the minimum image left out).
fn operator(sim: &Simulation<3>, shared: bool, wrap: bool) -> PairOperator<3> {
    let mut op = PairOperator::default();
    op.set_cycle_viscosity_radius(Some(1.75 * sim.model.spacing));
    op.set_cycle_shared_lists(shared);
    let domain = if wrap { sim.domain.as_ref() } else { None };
    op.rebuild(&sim.state(), &sim.fluid, domain);
    assert_eq!(op.cycle_on_shared_lists(), shared);
    op
}

// Across periodic sides the fused Â equals the two-list Â to the f32 rounding of K̂_μ's
// coefficients, as it does away from them, and CG's A is the same bits. That the wrapped
// pairs are really in these rows shows in Â x moving by far more than the rounding when
// the minimum image is left out.
#[test]
fn fused_operator_wraps_like_the_two_list_operator() {
    let sim = prepared();
    assert_eq!(sim.fluid.rows(), 576);
    let (own, fused) = (operator(&sim, false, true), operator(&sim, true, true));
    let unwrapped = operator(&sim, true, false);
    let x = Rng::new(41).vector(own.size(), 1.0);
    let h_own = cycle_of(&own, &x);
    let h_fused = cycle_of(&fused, &x);
    let rel = rel_diff(&h_fused, &h_own);
    let wrap_effect = rel_diff(&cycle_of(&unwrapped, &x), &h_own);
    println!("‖Â_fused x − Â x‖ {rel:.2e} ‖Â x‖; without the minimum image {wrap_effect:.2e}");
    assert!(
        rel <= 1e-8,
        "fused Â differs by {rel:.2e} across periodic sides"
    );
    assert!(rel > 0.0, "identical bits: are the coefficients f32?");
    assert!(wrap_effect > 1e-3, "no pair wraps: the test case is wrong");
    assert_eq!(bits(&product(&fused, &x)), bits(&product(&own, &x)), "A");
}

// The AVX2+FMA fused kernel takes the same minimum image as the portable one.
#[test]
fn fused_simd_kernel_wraps_like_portable() {
    if !GatherKernel::Avx2Fma.is_available() {
        println!("skipped: this CPU has no AVX2+FMA");
        return;
    }
    let sim = prepared();
    let mut op = operator(&sim, true, true);
    let x = Rng::new(43).vector(op.size(), 1.0);
    assert!(op.set_kernel(GatherKernel::Portable));
    let portable = cycle_of(&op, &x);
    assert!(op.set_kernel(GatherKernel::Avx2Fma));
    let simd = cycle_of(&op, &x);
    let rel = rel_diff(&simd, &portable);
    println!("‖Â_avx2 x − Â_portable x‖ = {rel:.2e} ‖Â x‖");
    assert!(
        bits(&simd) != bits(&portable),
        "identical bits: did AVX2 run?"
    );
    assert!(
        rel <= 1e-14,
        "kernels differ by {rel:.2e} across periodic sides"
    );
}

/// The kernels' minimum image skips `round` within half a period: the same bits as
/// d − p·round(d/p) everywhere, signed zeros and the half-period ties included.
#[test]
fn nearest_image_is_the_rounding_formula_bit_for_bit() {
    use mph::physics::matrix_free::nearest_image;
    let formula = |d: f64, p: f64| d - p * (d / p).round();
    let mut rng = Rng::new(11);
    for &p in &[0.024, 1.0, 3.0e-3, 0.7] {
        let mut values = vec![0.0, -0.0, 0.5 * p, -0.5 * p, p, -p, 1.5 * p, -2.5 * p];
        values.extend((0..20_000).map(|_| 3.0 * p * rng.symmetric()));
        // Just inside and outside half a period.
        for k in 1..50 {
            let h = 0.5 * p;
            values.extend([
                h - k as f64 * f64::EPSILON * h,
                -(h + k as f64 * f64::EPSILON * h),
            ]);
        }
        for d in values {
            assert_eq!(
                nearest_image(d, p).to_bits(),
                formula(d, p).to_bits(),
                "d = {d:e}, period {p}"
            );
        }
    }
}
