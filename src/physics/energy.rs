//! Mechanical energies of docs/method.md §8 (J, or J/m in 2D): kinetic, and the potentials of
//! [`super::terms`].

use super::terms::{Elasticity, Gravity, Potential, State, SurfaceTension};
use crate::vecd;

#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Energies {
    /// Σ ½ ρ V |u|² over the particles with inertia
    pub kinetic: f64,
    /// Gravity's potential −Σ ρ V g·x (zero at the origin; x unwrapped across periodic
    /// boundaries)
    pub potential: f64,
    /// E_el = Σ_all (κ/2) V max(ε, 0)², whose gradient is the κ part of f^p
    pub elastic: f64,
    /// E_s of surface tension, walls' own terms included (zero without surface tension)
    pub surface: f64,
}

impl Energies {
    pub fn mechanical(&self) -> f64 {
        self.kinetic + self.potential + self.elastic + self.surface
    }
}

/// The energies at the current positions and velocities (the strain must be current). A new
/// potential gets its own field here (and a column in steps.csv); tests/integration/physics_terms.rs
/// checks that `mechanical()` counts every potential of [`super::terms::potentials`].
pub fn energies<const D: usize>(s: &State<D>) -> Energies {
    let (model, p) = (s.model, s.particles);
    let mut kinetic = 0.0;
    for i in 0..p.len() {
        kinetic += kinetic_at(model, p, i);
    }
    Energies {
        kinetic,
        potential: Gravity.energy(s),
        elastic: Elasticity.energy(s),
        surface: SurfaceTension.energy(s),
    }
}

/// Particle i's kinetic energy ½ ρ V |u|² (0 without inertia): what [`energies`] sums,
/// public so that a distributed run sums its owned particles' shares exactly across ranks.
pub fn kinetic_at<const D: usize>(
    model: &crate::physics::Model<D>,
    p: &crate::particles::Particles<D>,
    i: usize,
) -> f64 {
    if !p.kind[i].has_inertia() {
        return 0.0;
    }
    let u = &p.u[i];
    0.5 * model.material(p, i).density * model.volume * vecd::dot(u, u)
}
