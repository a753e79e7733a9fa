//! Gravity: E_g = −Σ ρ V g·x over the particles with inertia, force ρ g per volume.
//!
//! The implicit step applies it in u* = u + Δt g, so that b = (ρ/Δt) u* (docs/method.md §5).

use super::{Potential, State};
use crate::vecd::{self, Vector};

#[derive(Debug, Clone, Copy, Default)]
pub struct Gravity;

impl Gravity {
    /// The body acceleration of particle i (m/s²), zero without inertia.
    #[inline]
    pub fn acceleration<const D: usize>(&self, s: &State<D>, i: usize) -> Vector<D> {
        if s.particles.kind[i].has_inertia() {
            s.model.gravity
        } else {
            [0.0; D]
        }
    }
}

impl<const D: usize> Potential<D> for Gravity {
    fn name(&self) -> &'static str {
        "gravity"
    }

    /// Zero at the origin; the position is unwrapped across periodic boundaries, so that the
    /// energy does not jump when a particle wraps.
    fn energy(&self, s: &State<D>) -> f64 {
        let (p, model) = (s.particles, s.model);
        let mut e = 0.0;
        for i in 0..p.len() {
            // e − a and e + (−a) are the same IEEE operation: the sum's bits are those of
            // the subtraction this loop did before `potential_at` existed.
            e += potential_at(model, p, i);
        }
        e
    }

    fn add_force(&self, s: &State<D>, f: &mut [Vector<D>]) {
        for (i, fi) in f.iter_mut().enumerate() {
            let rho = s.model.material(s.particles, i).density;
            vecd::axpy(fi, rho, &self.acceleration(s, i));
        }
    }
}

/// Particle i's gravitational potential energy (0 for a particle without inertia): the
/// term [`Gravity`]'s energy sums, public so that a distributed run sums its owned
/// particles' shares exactly across ranks.
pub fn potential_at<const D: usize>(
    model: &crate::physics::Model<D>,
    p: &crate::particles::Particles<D>,
    i: usize,
) -> f64 {
    if !p.kind[i].has_inertia() {
        return 0.0;
    }
    let rho = model.material(p, i).density;
    let x = vecd::add(&p.x[i], &p.unwrap[i]);
    -(rho * model.volume * vecd::dot(&model.gravity, &x))
}
