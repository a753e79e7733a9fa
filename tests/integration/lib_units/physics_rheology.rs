//! Unit tests of `src/physics/rheology.rs`.

use mph::physics::rheology::*;

fn bingham(k: f64, tau: f64, m: f64) -> Rheology {
    Rheology {
        consistency: k,
        flow_index: 1.0,
        cohesion: tau,
        friction: 0.0,
        regularisation: m,
    }
}

#[test]
fn newtonian_limit_is_the_consistency_exactly() {
    let rh = bingham(7.5, 0.0, 0.0);
    for g in [0.0, 1e-6, 1.0, 3.7e4] {
        assert_eq!(rh.viscosity(g, rh.yield_stress(1e5)), 7.5);
    }
}

#[test]
fn plateau_at_zero_strain_rate_is_k_plus_m_tau() {
    let rh = bingham(2.0, 30.0, 500.0);
    let mu0 = rh.viscosity(0.0, rh.yield_stress(0.0));
    // K + m τ_y (1 − m ε / 2 + …): the floor ε shifts it by 2.5e-8 relative here.
    assert!((mu0 - (2.0 + 500.0 * 30.0)).abs() < 1e-7 * mu0, "{mu0}");
    assert!(mu0 < 2.0 + 500.0 * 30.0);
    // Far above 1/m the plastic part is the Bingham τ_y/γ̇.
    let g = 1e3;
    let mu = rh.viscosity(g, 30.0);
    let bingham = 2.0 + 30.0 / (g + STRAIN_RATE_FLOOR);
    assert!((mu - bingham).abs() < 1e-12 * bingham, "{mu} vs {bingham}");
}

#[test]
fn power_law_without_yield_stress() {
    let rh = Rheology {
        consistency: 3.0,
        flow_index: 0.5,
        cohesion: 0.0,
        friction: 0.0,
        regularisation: 100.0,
    };
    for g in [0.1, 4.0, 250.0] {
        let want = 3.0 * (g + STRAIN_RATE_FLOOR).powf(-0.5);
        assert!((rh.viscosity(g, 0.0) - want).abs() < 1e-14 * want);
    }
    // Shear stress μ γ̇ = K γ̇ⁿ: doubling γ̇ multiplies it by 2ⁿ.
    let tau = |g: f64| rh.viscosity(g, 0.0) * g;
    assert!((tau(8.0) / tau(4.0) - 2f64.sqrt()).abs() < 1e-9);
}

#[test]
fn mohr_coulomb_yield_stress_grows_with_compression_only() {
    let rh = Rheology {
        consistency: 1.0,
        flow_index: 1.0,
        cohesion: 10.0,
        friction: 30f64.to_radians().tan(),
        regularisation: 10.0,
    };
    assert_eq!(rh.yield_stress(-500.0), 10.0);
    let want = 10.0 + 1200.0 / 3f64.sqrt();
    assert!((rh.yield_stress(1200.0) - want).abs() < 1e-12 * want);
}

#[test]
fn viscosity_is_positive_and_stress_increases_with_strain_rate() {
    // μ > 0 keeps K_μ positive semi-definite; τ = μ γ̇ non-decreasing is what makes the
    // regularised law a monotone (dissipative) one.
    let rh = Rheology {
        consistency: 0.3,
        flow_index: 0.6,
        cohesion: 12.0,
        friction: 0.4,
        regularisation: 50.0,
    };
    let tau_y = rh.yield_stress(100.0);
    let mut last = 0.0;
    for k in 0..200 {
        let g = 1e-4 * 1.1f64.powi(k);
        let mu = rh.viscosity(g, tau_y);
        assert!(mu > 0.0 && mu.is_finite());
        let tau = mu * g;
        assert!(tau >= last, "stress fell at γ̇ = {g}");
        last = tau;
    }
}

#[test]
fn strain_rate_magnitude_of_simple_shear() {
    // u = (s y, 0): D = [[0, s/2], [s/2, 0]], γ̇ = |s|.
    let d = [[0.0, 1.5], [1.5, 0.0]];
    assert!((strain_rate_magnitude(&d) - 3.0).abs() < 1e-15);
}
