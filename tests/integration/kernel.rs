//! The weight function of docs/method.md §3 and the reference density n0, checked against
//! independently written formulas and lattice sums.

use mph::kernel::{reference_density, s0, Kernel};
use std::f64::consts::PI;

/// w(r, h) written out from docs/method.md §3, independently of `Kernel`.
fn w_formula(dim: usize, l: f64, h: f64, r: f64) -> f64 {
    let s0 = if dim == 2 { PI / 6.0 } else { 2.0 * PI / 15.0 };
    if r < h {
        l.powi(dim as i32) / (s0 * h.powi(dim as i32)) * (1.0 - r / h).powi(2)
    } else {
        0.0
    }
}

/// Σ over the lattice points of spacing l closer than h to the origin of f(r), origin
/// included if `with_origin`. Loops written here rather than with the crate's helper.
fn lattice_sum(dim: usize, l: f64, h: f64, with_origin: bool, f: impl Fn(f64) -> f64) -> f64 {
    let n = (h / l) as i64 + 2;
    let nz = if dim == 3 { n } else { 0 };
    let mut s = 0.0;
    for i in -n..=n {
        for j in -n..=n {
            for k in -nz..=nz {
                if i == 0 && j == 0 && k == 0 && !with_origin {
                    continue;
                }
                let r = l * ((i * i + j * j + k * k) as f64).sqrt();
                if r < h {
                    s += f(r);
                }
            }
        }
    }
    s
}

// S0 is the integral of h^-d (1 − r/h)² over the ball: check the closed forms by quadrature
// (midpoint rule with 1e5 intervals: error ~1e-10).
#[test]
fn s0_is_the_integral_of_the_unnormalised_weight() {
    let n = 100_000;
    for (dim, surface) in [(2, 2.0 * PI), (3, 4.0 * PI)] {
        let integral: f64 = (0..n)
            .map(|k| {
                let q = (k as f64 + 0.5) / n as f64;
                surface * (1.0 - q).powi(2) * q.powi(dim as i32 - 1) / n as f64
            })
            .sum();
        let rel = (integral - s0(dim)).abs() / s0(dim);
        assert!(
            rel < 1e-8,
            "{dim}D: S0 = {} vs quadrature {integral}",
            s0(dim)
        );
    }
}

// The lattice sum of w (origin included) approximates ∫ w dv / l^d = 1; it is only
// approximate at h = 1.75 l (observed +17.4% in 2D, +13.4% in 3D) and converges as h/l grows.
// Bounds are the observed errors plus ~10% headroom; the error must shrink monotonically.
#[test]
fn lattice_sum_of_w_converges_to_one() {
    let l = 1e-3;
    // (h/l, bound in 2D, bound in 3D); observed 2D: 0.1736, 0.0201, 0.00416, 0.00090;
    // 3D: 0.1335, 0.00796, 0.00105, 0.000154.
    let cases = [
        (1.75, 0.19, 0.147),
        (3.5, 0.022, 0.0088),
        (6.0, 0.0046, 0.00116),
        (10.0, 0.001, 0.00017),
    ];
    for dim in [2, 3] {
        let mut previous = f64::INFINITY;
        for &(ratio, bound2, bound3) in &cases {
            let h = ratio * l;
            let k = Kernel::new(dim, l, h);
            let sum = k.w(0.0) + lattice_sum(dim, l, h, false, |r| k.w(r));
            let err = (sum - 1.0).abs();
            let bound = if dim == 2 { bound2 } else { bound3 };
            println!("{dim}D h/l = {ratio}: lattice sum = {sum:.6}, |error| = {err:.3e}");
            assert!(
                err < bound,
                "{dim}D h/l = {ratio}: sum {sum}, bound {bound}"
            );
            assert!(err < previous, "{dim}D: error must shrink with h/l");
            previous = err;
        }
    }
}

// n0 must be exactly the lattice sum without the origin (same terms, so up to rounding of
// the summation order: 1e-13 relative), for the paper's radius and others, 2D and 3D.
#[test]
fn reference_density_is_the_lattice_sum_without_origin() {
    for dim in [2, 3] {
        for l in [1e-3, 2.5e-4] {
            for ratio in [1.75, 2.1, 3.5] {
                let h = ratio * l;
                let k = Kernel::new(dim, l, h);
                let n0 = reference_density(dim, l, &k);
                let direct = lattice_sum(dim, l, h, false, |r| w_formula(dim, l, h, r));
                let rel = (n0 - direct).abs() / direct;
                assert!(rel < 1e-13, "{dim}D l={l} h/l={ratio}: n0 {n0} vs {direct}");
            }
        }
    }
    // A known value: 2D, h = 1.75 l: w(0) (4 q1² + 4 q2²) with q = 1 − r/h.
    let k = Kernel::new(2, 1.0, 1.75);
    let q1: f64 = 1.0 - 1.0 / 1.75;
    let q2: f64 = 1.0 - 2f64.sqrt() / 1.75;
    let expected = 6.0 / (PI * 1.75 * 1.75) * 4.0 * (q1 * q1 + q2 * q2);
    assert!((reference_density(2, 1.0, &k) - expected).abs() < 1e-14);
}

// w matches the formula of §3 and w' matches a central difference of w (step 1e-6 h, so the
// truncation error is ~1e-12 relative and round-off ~1e-10: tolerance 1e-7).
#[test]
fn w_and_its_derivative() {
    for dim in [2, 3] {
        let l = 1e-3;
        for ratio in [1.75, 3.5] {
            let h = ratio * l;
            let k = Kernel::new(dim, l, h);
            let delta = 1e-6 * h;
            for t in [0.05, 0.2, 0.37, 0.5, 0.73, 0.9, 0.98] {
                let r = t * h;
                let w = w_formula(dim, l, h, r);
                assert!((k.w(r) - w).abs() <= 1e-14 * w, "{dim}D w({r})");
                let fd = (k.w(r + delta) - k.w(r - delta)) / (2.0 * delta);
                let dw = k.dw(r);
                assert!(dw < 0.0, "w' must be negative inside the radius");
                let rel = (dw - fd).abs() / dw.abs();
                assert!(rel < 1e-7, "{dim}D h/l={ratio} r/h={t}: w' {dw} vs FD {fd}");
            }
        }
    }
}

// w(h) = 0 and w = w' = 0 beyond h (compact support, C¹ at h); w is strictly decreasing on
// [0, h) on a fine grid of 1000 radii.
#[test]
fn w_has_compact_support_and_decreases() {
    for dim in [2, 3] {
        let l = 1e-3;
        let h = 1.75 * l;
        let k = Kernel::new(dim, l, h);
        assert_eq!(k.w(h), 0.0);
        assert_eq!(k.dw(h), 0.0);
        assert_eq!(k.w(1.5 * h), 0.0);
        assert_eq!(k.dw(1.5 * h), 0.0);
        // w'(r) → 0 as r → h: continuity of the force at the cut-off.
        assert!(k.dw(h * (1.0 - 1e-9)).abs() < 1e-8 * k.dw(0.0).abs());
        let mut prev = k.w(0.0);
        for s in 1..1000 {
            let w = k.w(h * s as f64 / 1000.0);
            assert!(w < prev && w > 0.0, "{dim}D: w not decreasing at step {s}");
            prev = w;
        }
    }
}
