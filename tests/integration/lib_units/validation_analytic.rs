//! Unit tests of `src/validation/analytic.rs`.

use mph::validation::analytic::*;

#[test]
fn start_up_series_start_at_rest_and_reach_the_steady_profiles() {
    let (h, g, nu) = (0.01, 1.0, 0.01);
    for eta in [0.1, 0.37, 0.5, 0.9] {
        let y = eta * h;
        assert!(poiseuille(y, 0.0, h, g, nu).abs() < 1e-9);
        let steady = g / (2.0 * nu) * y * (h - y);
        assert!((poiseuille(y, 1.0, h, g, nu) - steady).abs() < 1e-12);
        assert!(couette(y, 0.0, h, 1.0, nu).abs() < 2e-3);
        assert!((couette(y, 1.0, h, 1.0, nu) - eta).abs() < 1e-12);
    }
}

#[test]
fn lattice_factor_is_below_one() {
    let f2 = lattice_viscosity_factor(2, 3.5);
    let f3 = lattice_viscosity_factor(3, 3.5);
    assert!((0.9..1.0).contains(&f2), "{f2}");
    assert!((0.9..1.0).contains(&f3), "{f3}");
}
