//! Viscoplastic rheology (docs/method.md §4.5): a Herschel–Bulkley viscosity with
//! Papanastasiou's regularisation and a Mohr–Coulomb yield stress, evaluated per particle once
//! per step and lagged, so that the shear-viscosity term stays a fixed quadratic dissipation
//! within the step and A stays SPD.
//!
//! Per particle i, from the previous step's velocities at the new positions:
//!
//!   D_i   = ½ Σ_{j, r<h_p} (u_ij ⊗ e_ij + e_ij ⊗ u_ij) |w'(r_ij, h_p)|     (u_ij = u_j − u_i)
//!   γ̇_i   = √(2 D_i : D_i)
//!   τ_y,i = c + tan φ · max(p̄_i, 0)      (p̄_i: the previous step's pressure, smoothed)
//!   μ_i   = K (γ̇_i + ε)^{n−1} + τ_y,i (1 − exp(−m (γ̇_i + ε))) / (γ̇_i + ε)
//!
//! Newtonian materials have no rheology: their μ is the material's, read where it is used, and
//! nothing here is computed in a run without a viscoplastic material (its bits are those of
//! the code without this module).

use super::model::Model;
use super::pairs::PairKernels;
use crate::neighbor::Neighbors;
use crate::particles::Particles;
use crate::vecd::{self, Vector};
use rayon::prelude::*;

/// ε of μ_i (1/s): keeps μ finite where γ̇ = 0 for a shear-thinning power law (n < 1), where
/// μ → K ε^{n−1}. With a yield stress the plateau K + m τ_y does not depend on it.
pub const STRAIN_RATE_FLOOR: f64 = 1e-10;

/// The parameters of a viscoplastic material (SI units; the case's `viscosity` table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Rheology {
    /// Consistency K (Pa·sⁿ).
    pub consistency: f64,
    /// Flow index n (> 0; 1: Bingham, < 1: shear thinning).
    pub flow_index: f64,
    /// Cohesion c (Pa): the yield stress at zero pressure.
    pub cohesion: f64,
    /// tan φ of the friction angle φ.
    pub friction: f64,
    /// Papanastasiou's regularisation m (s).
    pub regularisation: f64,
}

impl Rheology {
    /// τ_y = c + tan φ · max(p, 0) at pressure p (Pa): no yield stress gained in tension.
    #[inline]
    pub fn yield_stress(&self, pressure: f64) -> f64 {
        self.cohesion + self.friction * pressure.max(0.0)
    }

    /// μ = K (γ̇ + ε)^{n−1} + τ_y (1 − exp(−m (γ̇ + ε))) / (γ̇ + ε) (Pa·s) at strain rate γ̇
    /// (1/s) and yield stress τ_y (Pa). 1 − exp(−x) is formed as −expm1(−x), exact to
    /// rounding where m γ̇ is small (the plug).
    #[inline]
    pub fn viscosity(&self, strain_rate: f64, yield_stress: f64) -> f64 {
        let g = strain_rate + STRAIN_RATE_FLOOR;
        let power_law = self.consistency * g.powf(self.flow_index - 1.0);
        let plastic = if yield_stress > 0.0 {
            yield_stress * -(-self.regularisation * g).exp_m1() / g
        } else {
            0.0
        };
        power_law + plastic
    }
}

/// The strain-rate tensor D_i = ½ Σ_{j, r<h_p} (u_ij ⊗ e_ij + e_ij ⊗ u_ij) |w'(r_ij, h_p)|
/// over all neighbours within h_p (fluid and wall). For u = G x on a full lattice this is
/// sym(G) times the lattice factor (1/d) Σ r |w'(r, h_p)| (0.998 in 2D, 1.013 in 3D at
/// h_p = 1.75 l; 1 for the continuous integral, like n0).
pub fn strain_rate_tensor<const D: usize>(
    nbrs: &Neighbors<D>,
    pairs: &PairKernels<D>,
    x: &[Vector<D>],
    u: &[Vector<D>],
    i: usize,
) -> [[f64; D]; D] {
    let mut g = [[0.0; D]; D];
    for e in nbrs.pressure_range(i) {
        let j = nbrs.j[e] as usize;
        let du = vecd::sub(&u[j], &u[i]);
        let (ev, w) = (&nbrs.unit_vector(i, e, x), pairs.dwp[e]);
        for a in 0..D {
            for b in 0..D {
                g[a][b] += du[a] * ev[b] * w;
            }
        }
    }
    std::array::from_fn(|a| std::array::from_fn(|b| 0.5 * (g[a][b] + g[b][a])))
}

/// γ̇ = √(2 D : D) of a strain-rate tensor.
#[inline]
pub fn strain_rate_magnitude<const D: usize>(d: &[[f64; D]; D]) -> f64 {
    let dd: f64 = d.iter().flatten().map(|x| x * x).sum();
    (2.0 * dd).sqrt()
}

/// p̄_i: the pressure averaged over i and its fluid neighbours within h_p, weighted by
/// w(r, h_p) (i itself by w(0, h_p)). Smoothing keeps the particle-scale pressure noise of a
/// nearly incompressible flow out of the yield stress.
pub fn smoothed_pressure<const D: usize>(
    model: &Model<D>,
    particles: &Particles<D>,
    nbrs: &Neighbors<D>,
    i: usize,
) -> f64 {
    let kp = &model.kp;
    let self_weight = kp.w(0.0);
    let (mut sum, mut weight) = (self_weight * particles.pressure[i], self_weight);
    for e in nbrs.pressure_range(i) {
        let j = nbrs.j[e] as usize;
        if particles.kind[j].is_unknown() {
            let w = kp.w(nbrs.r[e]);
            sum += w * particles.pressure[j];
            weight += w;
        }
    }
    sum / weight
}

/// Whether any material of the model is viscoplastic (then the per-particle fields exist).
pub fn any_viscoplastic<const D: usize>(model: &Model<D>) -> bool {
    model.materials.iter().any(|m| m.rheology.is_some())
}

/// μ_i of particle i (Pa·s): the lagged value of a viscoplastic particle, the material's
/// constant otherwise. The shear-viscosity term and the matrix-free operator read μ here.
#[inline]
pub fn particle_viscosity<const D: usize>(
    model: &Model<D>,
    particles: &Particles<D>,
    i: usize,
) -> f64 {
    let m = model.material(particles, i);
    match m.rheology {
        None => m.shear_viscosity,
        Some(_) => particles.viscosity[i],
    }
}

/// Updates γ̇_i, τ_y,i and μ_i of every viscoplastic particle from the current velocities
/// (the previous step's, walls at their new positions) and the previous step's pressure, at
/// the current positions and lists (after the neighbour search of the step). The fields are
/// sized to the particles when some material is viscoplastic and left empty otherwise;
/// Newtonian particles hold their γ̇ (for the output), τ_y = 0 and their constant μ.
pub fn update<const D: usize>(
    model: &Model<D>,
    particles: &mut Particles<D>,
    nbrs: &Neighbors<D>,
    pairs: &PairKernels<D>,
) {
    if !any_viscoplastic(model) {
        return;
    }
    let n = particles.len();
    // Filled in place (taken out of `particles` while it is read): no per-step buffer.
    let mut strain_rate = std::mem::take(&mut particles.strain_rate);
    let mut yield_stress = std::mem::take(&mut particles.yield_stress);
    let mut viscosity = std::mem::take(&mut particles.viscosity);
    for v in [&mut strain_rate, &mut yield_stress, &mut viscosity] {
        v.resize(n, 0.0);
    }
    let p = &*particles;
    strain_rate
        .par_iter_mut()
        .zip(yield_stress.par_iter_mut())
        .zip(viscosity.par_iter_mut())
        .enumerate()
        .for_each(|(i, ((gamma_i, tau_i), mu_i))| {
            let gamma = strain_rate_magnitude(&strain_rate_tensor(nbrs, pairs, &p.x, &p.u, i));
            let m = model.material(p, i);
            let (tau, mu) = match &m.rheology {
                None => (0.0, m.shear_viscosity),
                Some(rh) => {
                    let tau = rh.yield_stress(smoothed_pressure(model, p, nbrs, i));
                    (tau, rh.viscosity(gamma, tau))
                }
            };
            (*gamma_i, *tau_i, *mu_i) = (gamma, tau, mu);
        });
    particles.strain_rate = strain_rate;
    particles.yield_stress = yield_stress;
    particles.viscosity = viscosity;
}
