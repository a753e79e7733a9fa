//! The weight function of MPH (docs/method.md §3) and the reference number density n0.
//!
//! w(r, h) = (l^d / S0) h^-d (1 − r/h)² for r < h, with S0 = ∫_{r<h} h^-d (1 − r/h)² dv so that
//! the lattice sum of w (origin included) is close to 1.

use std::f64::consts::PI;

/// The weight function for one radius h in dimension `dim` at particle spacing `spacing`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Kernel {
    /// Influence radius h (m).
    pub radius: f64,
    /// Prefactor l^d / (S0 h^d), so that w(r) = coef (1 − r/h)².
    coef: f64,
}

/// S0 = ∫_{r<h} h^-d (1 − r/h)² dv: π/6 in 2D, 2π/15 in 3D.
pub fn s0(dim: usize) -> f64 {
    match dim {
        2 => PI / 6.0,
        3 => 2.0 * PI / 15.0,
        _ => panic!("dimension must be 2 or 3, got {dim}"),
    }
}

impl Kernel {
    pub fn new(dim: usize, spacing: f64, radius: f64) -> Self {
        let coef = spacing.powi(dim as i32) / (s0(dim) * radius.powi(dim as i32));
        Self { radius, coef }
    }

    /// w(r, h); zero outside the radius.
    #[inline]
    pub fn w(&self, r: f64) -> f64 {
        if r < self.radius {
            let q = 1.0 - r / self.radius;
            self.coef * q * q
        } else {
            0.0
        }
    }

    /// w'(r, h) = dw/dr (≤ 0); zero outside the radius.
    #[inline]
    pub fn dw(&self, r: f64) -> f64 {
        if r < self.radius {
            -2.0 * self.coef * (1.0 - r / self.radius) / self.radius
        } else {
            0.0
        }
    }
}

/// Calls `f` with the distance of every offset of the square/cubic lattice of spacing
/// `spacing` closer than `radius` to the origin, origin excluded.
pub fn for_each_lattice_distance(dim: usize, spacing: f64, radius: f64, mut f: impl FnMut(f64)) {
    let n = (radius / spacing).ceil() as i64 + 1;
    let kz = if dim == 3 { n } else { 0 };
    for i in -n..=n {
        for j in -n..=n {
            for k in -kz..=kz {
                if i == 0 && j == 0 && k == 0 {
                    continue;
                }
                let r = spacing * ((i * i + j * j + k * k) as f64).sqrt();
                if r < radius {
                    f(r);
                }
            }
        }
    }
}

/// The reference number density n0 = Σ_{lattice offsets ≠ 0} w(r, h): the strain ε is
/// measured against it, so a particle inside a perfect lattice is unstrained.
pub fn reference_density(dim: usize, spacing: f64, kernel: &Kernel) -> f64 {
    let mut n0 = 0.0;
    for_each_lattice_distance(dim, spacing, kernel.radius, |r| n0 += kernel.w(r));
    n0
}
