//! Unit tests of `src/validation/capillary.rs`.

use mph::physics::terms::surface_tension::{law_contact_angle, law_ratio};
use mph::validation::capillary::*;

#[test]
fn law_and_its_inverse() {
    assert!((law_contact_angle(1.0)).abs() < 1e-6);
    assert!((law_contact_angle(0.0) - 180.0).abs() < 1e-6);
    assert!((law_contact_angle(0.5) - 60.0).abs() < 1e-9);
    assert!((law_contact_angle(1.0 - 0.5f64.sqrt()) - 90.0).abs() < 1e-9);
    for theta in [10.0, 45.0, 90.0, 120.0, 170.0] {
        assert!((law_contact_angle(law_ratio(theta)) - theta).abs() < 1e-9);
    }
}

#[test]
fn circle_fit_is_exact_on_a_circle_arc() {
    let (c, r) = ([0.3, -1.2], 2.5);
    let pts: Vec<[f64; 2]> = (0..20)
        .map(|k| {
            let a = 0.2 + 0.1 * k as f64;
            [c[0] + r * a.cos(), c[1] + r * a.sin()]
        })
        .collect();
    let (fc, fr) = fit_circle(&pts).unwrap();
    assert!((fc[0] - c[0]).abs() < 1e-9 && (fc[1] - c[1]).abs() < 1e-9);
    assert!((fr - r).abs() < 1e-9);
    assert!(fit_circle(&pts[..2]).is_none());
}
