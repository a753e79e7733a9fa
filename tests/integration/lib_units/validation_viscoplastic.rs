//! Unit tests of `src/validation/viscoplastic.rs`.

use mph::validation::viscoplastic::*;

#[test]
fn film_plug_speed_has_its_threshold_and_is_newtonian_without_yield_stress() {
    let (h, k) = (0.01, 50.0);
    // τ_y = 0: the Newtonian half-Poiseuille film, surface speed ρ g sinθ H²/(2K).
    assert!((film_plug_speed(h, 5e3, k, 0.0) - 5e3 * h * h / (2.0 * k)).abs() < 1e-15);
    // H_c = τ_y/(ρ g sinθ) = 5 mm: nothing at or below it, (H − H_c)² above it.
    assert_eq!(film_plug_speed(h, 5e3, k, 50.0), 0.0);
    assert_eq!(film_plug_speed(h, 5e3, k, 60.0), 0.0);
    let u = film_plug_speed(h, 5e3, k, 25.0);
    assert!((u - 5e3 * 0.005 * 0.005 / (2.0 * k)).abs() < 1e-15, "{u}");
}

#[test]
fn film_regularised_speed_is_newtonian_without_yield_stress_and_tends_to_bingham() {
    let (h, k, drive) = (0.01, 50.0, 5e3);
    let newtonian = drive * h * h / (2.0 * k);
    let u = film_regularised_speed(h, drive, k, 0.0, 2e4);
    assert!((u / newtonian - 1.0).abs() < 1e-6, "{u} vs {newtonian}");
    // H = 2 H_c: the regularised film approaches the Bingham plug speed as m grows.
    let bingham = film_plug_speed(h, drive, k, 25.0);
    let errs: Vec<f64> = [1e2, 1e3, 1e4]
        .iter()
        .map(|&m| (film_regularised_speed(h, drive, k, 25.0, m) / bingham - 1.0).abs())
        .collect();
    assert!(
        errs[0] > errs[1] && errs[1] > errs[2] && errs[2] < 1e-2,
        "{errs:?}"
    );
    // Below H_c it creeps: slower than a fluid of viscosity K, faster than one of K + mτ_y.
    let creep = film_regularised_speed(h, 2e3, k, 25.0, 2e4);
    assert!(creep > 2e3 * h * h / (2.0 * (k + 2e4 * 25.0)), "{creep}");
    assert!(creep < 2e3 * h * h / (2.0 * k) * 1e-2, "{creep}");
}

#[test]
fn bingham_profile_is_continuous_with_zero_shear_at_the_plug_edge() {
    let (h, g, k, tau) = (0.005, 1000.0, 10.0, 2.0);
    let y0 = tau / g;
    assert_eq!(bingham_poiseuille(h, h, g, k, tau), 0.0);
    let plug = g / (2.0 * k) * (h - y0) * (h - y0);
    assert!((bingham_poiseuille(0.0, h, g, k, tau) - plug).abs() < 1e-15);
    // du/ds → 0 at s = y₀ (the stress there is exactly τ_y).
    let d = 1e-9;
    let slope = (bingham_poiseuille(y0 + d, h, g, k, tau) - plug) / d;
    assert!(slope.abs() < 1e-5, "{slope}");
    // τ_y = 0 is the Newtonian parabola.
    let s = 0.002;
    let newton = g / (2.0 * k) * (h * h - s * s);
    assert!((bingham_poiseuille(s, h, g, k, 0.0) - newton).abs() < 1e-15);
}

#[test]
fn power_law_profile_with_n_one_is_newtonian() {
    let (h, g, k) = (0.005, 1000.0, 10.0);
    for s in [0.0, 0.001, 0.004] {
        let newton = g / (2.0 * k) * (h * h - s * s);
        assert!((power_law_poiseuille(s, h, g, k, 1.0) - newton).abs() < 1e-15);
    }
    // Stress balance K (−du/ds)ⁿ = G s at s = h/2 for n = 0.5.
    let (n, s, d) = (0.5, 0.0025, 1e-8);
    let du = (power_law_poiseuille(s - d, h, g, k, n) - power_law_poiseuille(s + d, h, g, k, n))
        / (2.0 * d);
    assert!((k * du.powf(n) - g * s).abs() < 1e-6 * g * s);
}
