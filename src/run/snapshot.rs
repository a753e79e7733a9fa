//! The state of a simulation before a step, put back when the step fails.

use crate::particles::{Particles, WallMotion};
use crate::simulation::Simulation;

/// The state of a simulation before a step, to fall back to when the step fails.
pub(super) struct Snapshot<const D: usize> {
    particles: Particles<D>,
    walls: Vec<WallMotion<D>>,
    step: usize,
    dissipated_total: f64,
}

impl<const D: usize> Snapshot<D> {
    /// Empty: [`Self::save`] fills it before every step, reusing its allocations.
    pub fn new() -> Self {
        Self {
            particles: Particles::default(),
            walls: Vec::new(),
            step: 0,
            dissipated_total: 0.0,
        }
    }

    pub fn save(&mut self, sim: &Simulation<D>) {
        copy_particles(&mut self.particles, &sim.particles);
        self.walls.clone_from(&sim.walls);
        self.step = sim.step;
        self.dissipated_total = sim.dissipated_total;
    }

    /// Puts the saved state back. Neighbour lists and the system stay those of the failed
    /// step; only frames and checkpoints (which read the particles) are written afterwards.
    pub fn restore(&self, sim: &mut Simulation<D>) {
        copy_particles(&mut sim.particles, &self.particles);
        sim.walls.clone_from(&self.walls);
        sim.step = self.step;
        sim.dissipated_total = self.dissipated_total;
    }
}

/// Copies every particle array, reusing `dst`'s allocations (this runs every step). The
/// exhaustive destructuring makes a new field of `Particles` a compile error here.
fn copy_particles<const D: usize>(dst: &mut Particles<D>, src: &Particles<D>) {
    let Particles {
        x,
        u,
        u_prev,
        u_prev2,
        kind,
        material,
        motion,
        id,
        strain,
        pressure,
        unwrap,
        viscosity,
        strain_rate,
        yield_stress,
    } = src;
    dst.x.clone_from(x);
    dst.u.clone_from(u);
    dst.u_prev.clone_from(u_prev);
    dst.u_prev2.clone_from(u_prev2);
    dst.kind.clone_from(kind);
    dst.material.clone_from(material);
    dst.motion.clone_from(motion);
    dst.id.clone_from(id);
    dst.strain.clone_from(strain);
    dst.pressure.clone_from(pressure);
    dst.unwrap.clone_from(unwrap);
    dst.viscosity.clone_from(viscosity);
    dst.strain_rate.clone_from(strain_rate);
    dst.yield_stress.clone_from(yield_stress);
}
