//! Unit tests of `src/validation/measure.rs`.

use mph::validation::measure::*;

#[test]
fn orders_and_slopes_of_power_laws() {
    let h = [0.1, 0.05, 0.025];
    let e: Vec<f64> = h.iter().map(|h| 3.0 * h * h).collect();
    for p in observed_orders(&h, &e) {
        assert!((p - 2.0).abs() < 1e-12);
    }
    let pts: Vec<(f64, f64)> = (1..10).map(|t| (t as f64, (t as f64).powf(0.2))).collect();
    assert!((loglog_slope(&pts) - 0.2).abs() < 1e-12);
    assert!((l2_relative([(1.1, 1.0), (2.2, 2.0)]) - 0.1).abs() < 1e-12);
}
