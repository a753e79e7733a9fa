//! Analytic reference solutions of the validation cases, and the lattice factor of the
//! discrete viscous operator that explains the Poiseuille plateau.

use crate::kernel::Kernel;
use std::f64::consts::PI;

/// Odd/all terms kept in the start-up series: the n-th term decays as exp(−n²π²νt/H²) and is
/// O(1/n³) (Poiseuille) or O(1/n) (Couette) at t = 0, so 2,000 terms are exact to far below
/// the errors measured for any t > 0 sampled.
const SERIES_TERMS: usize = 2000;

/// Plane Poiseuille start-up from rest between no-slip walls at y = 0 and y = H, body force g:
/// u(y, t) = (g H²/2ν) [η(1 − η) − Σ_{n odd} 8/(nπ)³ sin(nπη) exp(−n²π²νt/H²)], η = y/H.
pub fn poiseuille(y: f64, t: f64, height: f64, g: f64, nu: f64) -> f64 {
    let eta = y / height;
    let mut series = 0.0;
    for n in (1..SERIES_TERMS).step_by(2) {
        let k = n as f64 * PI;
        let decay = (-k * k * nu * t / (height * height)).exp();
        if decay < 1e-300 {
            break;
        }
        series += 8.0 / (k * k * k) * (k * eta).sin() * decay;
    }
    g * height * height / (2.0 * nu) * (eta * (1.0 - eta) - series)
}

/// Couette start-up from rest, wall y = 0 fixed and y = H moving at U from t = 0:
/// u(y, t) = U η − Σ_n 2U (−1)^(n+1)/(nπ) sin(nπη) exp(−n²π²νt/H²).
pub fn couette(y: f64, t: f64, height: f64, wall_speed: f64, nu: f64) -> f64 {
    let eta = y / height;
    let mut series = 0.0;
    for n in 1..SERIES_TERMS {
        let k = n as f64 * PI;
        let decay = (-k * k * nu * t / (height * height)).exp();
        if decay < 1e-300 {
            break;
        }
        let sign = if n % 2 == 1 { 1.0 } else { -1.0 };
        series += 2.0 * sign / k * (k * eta).sin() * decay;
    }
    wall_speed * (eta - series)
}

/// Huppert (1982), a 2D viscous gravity current of area A per unit width on a rigid floor in
/// the lubrication regime: x_N(t) = 1.411 (g A³ t / 3ν)^{1/5}.
pub fn huppert_front(t: f64, g: f64, area: f64, nu: f64) -> f64 {
    HUPPERT_PREFACTOR * huppert_scale(t, g, area, nu)
}

/// The similarity prefactor of [`huppert_front`].
pub const HUPPERT_PREFACTOR: f64 = 1.411;

/// (g A³ t / 3ν)^{1/5}, the length scale of the similarity solution.
pub fn huppert_scale(t: f64, g: f64, area: f64, nu: f64) -> f64 {
    (g * area.powi(3) * t / (3.0 * nu)).powf(0.2)
}

/// What the discrete shear-viscous force of docs/method.md §4 gives for a quadratic shear field
/// u = (y², 0[, 0]) on the full square/cubic lattice, divided by the continuum μ∇²u_x = 2μ.
///
/// f^v_x = 2(d+2) μ Σ_j y_j² (x_j/r_j)² |w'(r_j, h_v)| / r_j over the lattice offsets j. With
/// h_v fixed at a multiple of l this ratio does not depend on l: it is the amplitude factor by
/// which a converged steady viscous profile misses the analytic one (1/factor too large).
pub fn lattice_viscosity_factor(dim: usize, viscosity_radius_ratio: f64) -> f64 {
    let kernel = Kernel::new(dim, 1.0, viscosity_radius_ratio);
    let n = viscosity_radius_ratio.ceil() as i64 + 1;
    let kz = if dim == 3 { n } else { 0 };
    let mut sum = 0.0;
    for i in -n..=n {
        for j in -n..=n {
            for k in -kz..=kz {
                let (x, y, z) = (i as f64, j as f64, k as f64);
                let r = (x * x + y * y + z * z).sqrt();
                if r == 0.0 || r >= viscosity_radius_ratio {
                    continue;
                }
                sum += y * y * (x / r) * (x / r) * kernel.dw(r).abs() / r;
            }
        }
    }
    2.0 * (dim as f64 + 2.0) * sum / 2.0
}
