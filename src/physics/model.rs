//! Constants of a run (kernels, materials, Δt, gravity) and the numbering of the unknowns.

use super::terms::surface_tension::SurfaceModel;
use crate::kernel::{reference_density, Kernel};
use crate::particles::{Material, Particles};
use crate::vecd::Vector;

/// Everything the operators need that does not change during a run.
#[derive(Debug, Clone)]
pub struct Model<const D: usize> {
    /// Particle spacing l (m).
    pub spacing: f64,
    /// Particle volume V = l^D (m³; m² per unit depth in 2D).
    pub volume: f64,
    /// Time step Δt (s).
    pub dt: f64,
    /// Gravity (m/s²).
    pub gravity: Vector<D>,
    /// Weight function with the pressure radius h_p.
    pub kp: Kernel,
    /// Weight function with the viscosity radius h_v.
    pub kv: Kernel,
    /// Reference number density n0 (lattice sum of w(·, h_p)).
    pub n0: f64,
    pub materials: Vec<Material>,
    /// Skin s of the Verlet candidate lists (m; 0 = a fresh search every step).
    pub neighbour_skin: f64,
    /// Surface tension's attraction (kernels, coefficients, wetting ratios); `None` when no
    /// material has surface tension, and then nothing of it is computed.
    pub surface: Option<SurfaceModel>,
}

impl<const D: usize> Model<D> {
    pub fn new(
        spacing: f64,
        dt: f64,
        gravity: Vector<D>,
        pressure_radius_ratio: f64,
        viscosity_radius_ratio: f64,
        materials: Vec<Material>,
    ) -> Self {
        let kp = Kernel::new(D, spacing, pressure_radius_ratio * spacing);
        let kv = Kernel::new(D, spacing, viscosity_radius_ratio * spacing);
        let n0 = reference_density(D, spacing, &kp);
        Self {
            spacing,
            volume: spacing.powi(D as i32),
            dt,
            gravity,
            kp,
            kv,
            n0,
            materials,
            neighbour_skin: crate::neighbor::VERLET_SKIN_RATIO * spacing,
            surface: None,
        }
    }

    /// The model with surface tension (see [`SurfaceModel`]).
    pub fn with_surface_tension(mut self, surface: SurfaceModel) -> Self {
        self.surface = Some(surface);
        self
    }

    /// Radius of the neighbour lists of fluid particles and width of the buckets:
    /// max(2 h_p, h_v), because the λ term couples particles two pressure radii apart.
    /// With surface tension, also at least the attraction radius h_a.
    pub fn coupling_radius(&self) -> f64 {
        let rc = (2.0 * self.kp.radius).max(self.kv.radius);
        match &self.surface {
            Some(a) => rc.max(a.radius),
            None => rc,
        }
    }

    /// Radius of the neighbour lists of wall particles: h_p (strain, C, D), or with surface
    /// tension the coupling radius, because a wall's attraction density sums every particle
    /// within h_a, walls included.
    pub fn wall_list_radius(&self) -> f64 {
        match &self.surface {
            Some(_) => self.coupling_radius(),
            None => self.kp.radius,
        }
    }

    /// The viscous prefactor 2(d + 2) of f^v.
    pub fn viscous_factor(&self) -> f64 {
        2.0 * (D as f64 + 2.0)
    }

    #[inline]
    pub fn material(&self, particles: &Particles<D>, i: usize) -> &Material {
        &self.materials[particles.material[i] as usize]
    }
}

/// μ_ij = 2 μ_i μ_j / (μ_i + μ_j), zero if both are zero.
#[inline]
pub fn harmonic_mean(a: f64, b: f64) -> f64 {
    if a + b > 0.0 {
        2.0 * a * b / (a + b)
    } else {
        0.0
    }
}

/// Marker in [`FluidIndex::row_of`] for wall particles.
pub const NOT_FLUID: u32 = u32::MAX;

/// Numbering of the unknowns: fluid particles in (bucket) particle order.
#[derive(Debug, Clone, Default)]
pub struct FluidIndex {
    /// Particle of each block row.
    pub particle: Vec<u32>,
    /// Block row of each particle, or [`NOT_FLUID`].
    pub row_of: Vec<u32>,
}

impl FluidIndex {
    pub fn build<const D: usize>(&mut self, particles: &Particles<D>) {
        self.particle.clear();
        self.row_of.clear();
        self.row_of.resize(particles.len(), NOT_FLUID);
        for (i, k) in particles.kind.iter().enumerate() {
            if k.is_unknown() {
                self.row_of[i] = self.particle.len() as u32;
                self.particle.push(i as u32);
            }
        }
    }

    pub fn rows(&self) -> usize {
        self.particle.len()
    }
}

impl FluidIndex {
    /// Heap bytes of the row ↔ particle maps.
    pub fn heap_bytes(&self) -> usize {
        crate::memory::vec_bytes(&self.particle) + crate::memory::vec_bytes(&self.row_of)
    }
}
