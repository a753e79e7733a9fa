//! κ elasticity: E_el = Σ (κ/2) V max(ε, 0)² over all particles, with the strain
//! ε_i = Σ_j w(r_ij, h_p) − n0. Its force is the κ part of f^p: −C Ψ with Ψ = κ max(ε, 0).
//!
//! The implicit step applies it explicitly through the known pressure p_m (with the λ term's
//! wall part: one −C p).

use super::{Potential, State};
use crate::neighbor::Neighbors;
use crate::physics::model::Model;
use crate::physics::operators::pressure_force;
use crate::vecd::Vector;
use rayon::prelude::*;

#[derive(Debug, Clone, Copy, Default)]
pub struct Elasticity;

impl Elasticity {
    /// Ψ_m = κ_m max(ε_m, 0) (Pa).
    #[inline]
    pub fn pressure<const D: usize>(&self, s: &State<D>, m: usize) -> f64 {
        s.model.material(s.particles, m).bulk_modulus * s.particles.strain[m].max(0.0)
    }
}

/// ε_i = Σ_j w(r_ij, h_p) − n0 for every particle (> 0: compressed). The only reader of
/// w(r, h_p), so it is evaluated here rather than stored per pair.
pub fn strain<const D: usize>(model: &Model<D>, nbrs: &Neighbors<D>, out: &mut [f64]) {
    out.par_iter_mut().enumerate().for_each(|(i, eps)| {
        let mut s = 0.0;
        for e in nbrs.pressure_range(i) {
            s += model.kp.w(nbrs.r[e]);
        }
        *eps = s - model.n0;
    });
}

impl<const D: usize> Potential<D> for Elasticity {
    fn name(&self) -> &'static str {
        "elasticity"
    }

    fn energy(&self, s: &State<D>) -> f64 {
        let p = s.particles;
        let mut e = 0.0;
        for i in 0..p.len() {
            e += elastic_at(s.model, p, i);
        }
        e
    }

    fn add_force(&self, s: &State<D>, f: &mut [Vector<D>]) {
        let psi: Vec<f64> = (0..s.particles.len())
            .map(|m| self.pressure(s, m))
            .collect();
        for (fi, add) in f.iter_mut().zip(pressure_force(s, &psi)) {
            for k in 0..D {
                fi[k] += add[k];
            }
        }
    }
}

/// Particle i's elastic energy (κ/2) V max(ε, 0)² at its current strain: the term
/// [`Elasticity`]'s energy sums, public so that a distributed run sums its owned particles'
/// shares exactly across ranks.
pub fn elastic_at<const D: usize>(
    model: &crate::physics::Model<D>,
    p: &crate::particles::Particles<D>,
    i: usize,
) -> f64 {
    let kappa = model.material(p, i).bulk_modulus;
    let eps = p.strain[i].max(0.0);
    0.5 * kappa * model.volume * eps * eps
}
