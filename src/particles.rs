//! Particle state as a struct of arrays, and the rigid motions of walls.
//!
//! Particles are re-sorted into bucket order every step ([`Particles::permute`]); every
//! per-particle array lives here so that nothing is forgotten when they move.

use crate::physics::rheology::Rheology;
use crate::vecd::{self, Vector};

/// Whether a particle's velocity is an unknown (fluid) or prescribed (wall).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Fluid,
    Wall,
}

/// What each kind takes part in: the one place that says it, so that a new kind (a rigid
/// body, an inflow) is described here instead of in every `kind == Kind::Fluid` test.
impl Kind {
    /// Its velocity is an unknown of the implicit system (a block row of A); otherwise it is
    /// prescribed, and known velocities pull on the unknowns through b.
    #[inline]
    pub fn is_unknown(self) -> bool {
        self == Kind::Fluid
    }

    /// It moves with the solved velocity (symplectic Euler), not by a prescribed motion.
    #[inline]
    pub fn moves_with_solution(self) -> bool {
        self == Kind::Fluid
    }

    /// Its neighbour list reaches the coupling radius max(2 h_p, h_v), because it receives
    /// every force; the others only need the pairs within h_p (strain, C and D).
    #[inline]
    pub fn has_coupling_list(self) -> bool {
        self == Kind::Fluid
    }

    /// Its mass counts in the kinetic and gravitational energies of the budget (a prescribed
    /// motion is driven from outside and has no energy of its own).
    #[inline]
    pub fn has_inertia(self) -> bool {
        self == Kind::Fluid
    }

    /// It bounds the flow: fluid must not come closer than `guards.wall_distance`.
    #[inline]
    pub fn is_boundary(self) -> bool {
        self == Kind::Wall
    }

    /// Lower-case name for messages.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Fluid => "fluid",
            Kind::Wall => "wall",
        }
    }
}

/// Physical constants of one material (SI units).
#[derive(Debug, Clone, PartialEq)]
pub struct Material {
    pub name: String,
    /// ρ (kg/m³)
    pub density: f64,
    /// μ (Pa·s) of a Newtonian material (0 for a viscoplastic one, whose μ is per particle).
    pub shear_viscosity: f64,
    /// The viscoplastic law (docs/method.md §4.5); `None`: Newtonian with `shear_viscosity`.
    pub rheology: Option<Rheology>,
    /// λ (Pa·s)
    pub bulk_viscosity: f64,
    /// κ (Pa)
    pub bulk_modulus: f64,
}

/// Rigid motion of a wall: translation `velocity` plus rotation `omega` about `center`
/// (which itself moves with `velocity`). A fixed wall has both zero.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallMotion<const D: usize> {
    /// Translation velocity (m/s).
    pub velocity: Vector<D>,
    /// Angular velocity (rad/s); in 2D only the z component is used.
    pub omega: [f64; 3],
    /// Current centre of rotation (m).
    pub center: Vector<D>,
}

impl<const D: usize> WallMotion<D> {
    pub fn fixed() -> Self {
        Self {
            velocity: [0.0; D],
            omega: [0.0; 3],
            center: [0.0; D],
        }
    }

    /// Velocity of the wall material at position x: v + ω × (x − c).
    pub fn velocity_at(&self, x: &Vector<D>) -> Vector<D> {
        let rel = vecd::to3(&vecd::sub(x, &self.center));
        let rot = vecd::cross(&self.omega, &rel);
        vecd::add(&self.velocity, &vecd::from3(&rot))
    }

    /// Moves a wall point rigidly over one time step: exact rotation by |ω|Δt about the
    /// current centre, then translation by vΔt (so rotating walls do not spiral outwards).
    pub fn advance_point(&self, x: &Vector<D>, dt: f64) -> Vector<D> {
        let rel = vecd::to3(&vecd::sub(x, &self.center));
        let rotated = rotate(&rel, &self.omega, dt);
        let mut out = vecd::add(&self.center, &vecd::from3(&rotated));
        vecd::axpy(&mut out, dt, &self.velocity);
        out
    }

    /// Moves the centre of rotation with the translation, after all points have moved.
    pub fn advance_center(&mut self, dt: f64) {
        vecd::axpy(&mut self.center, dt, &self.velocity);
    }

    pub fn is_fixed(&self) -> bool {
        self.velocity.iter().all(|&v| v == 0.0) && self.omega.iter().all(|&w| w == 0.0)
    }
}

/// Rodrigues' rotation of `v` about the axis of `omega` by the angle |omega| dt.
fn rotate(v: &[f64; 3], omega: &[f64; 3], dt: f64) -> [f64; 3] {
    let w = vecd::norm(omega);
    if w == 0.0 {
        return *v;
    }
    let k = vecd::scale(omega, 1.0 / w);
    let (s, c) = (w * dt).sin_cos();
    let kxv = vecd::cross(&k, v);
    let kdv = vecd::dot(&k, v);
    std::array::from_fn(|a| v[a] * c + kxv[a] * s + k[a] * kdv * (1.0 - c))
}

/// Marker in [`Particles::motion`] for fluid particles.
pub const NO_MOTION: u16 = u16::MAX;

/// All particles (fluid and wall), struct of arrays.
#[derive(Debug, Clone, Default)]
pub struct Particles<const D: usize> {
    /// Position (m).
    pub x: Vec<Vector<D>>,
    /// Velocity (m/s); for walls, the prescribed velocity at the current time.
    pub u: Vec<Vector<D>>,
    /// Velocity one step earlier (for the extrapolated initial guess).
    pub u_prev: Vec<Vector<D>>,
    /// Velocity two steps earlier (for the quadratic initial guess).
    pub u_prev2: Vec<Vector<D>>,
    pub kind: Vec<Kind>,
    /// Index into the simulation's material table.
    pub material: Vec<u16>,
    /// Index into the simulation's wall motions; [`NO_MOTION`] for fluid.
    pub motion: Vec<u16>,
    /// Identity given at creation, stable across re-sorting.
    pub id: Vec<u32>,
    /// Volumetric strain ε at the current positions.
    pub strain: Vec<f64>,
    /// Pressure Ψ after the last solve (Pa).
    pub pressure: Vec<f64>,
    /// Total shift applied by periodic wrapping (m): x + unwrap is the particle's path,
    /// which the gravitational potential needs (it must not jump when a particle wraps).
    pub unwrap: Vec<Vector<D>>,
    /// Lagged viscosity μ_i (Pa·s), strain rate γ̇_i (1/s) and yield stress τ_y,i (Pa) of the
    /// step (docs/method.md §4.5): computed by `physics::rheology::update` before the
    /// assembly, and empty unless some material is viscoplastic.
    pub viscosity: Vec<f64>,
    pub strain_rate: Vec<f64>,
    pub yield_stress: Vec<f64>,
}

impl<const D: usize> Particles<D> {
    pub fn len(&self) -> usize {
        self.x.len()
    }

    pub fn is_empty(&self) -> bool {
        self.x.is_empty()
    }

    pub fn push(&mut self, x: Vector<D>, u: Vector<D>, kind: Kind, material: u16, motion: u16) {
        self.id.push(self.x.len() as u32);
        self.x.push(x);
        self.u.push(u);
        self.u_prev.push(u);
        self.u_prev2.push(u);
        self.kind.push(kind);
        self.material.push(material);
        self.motion.push(motion);
        self.strain.push(0.0);
        self.pressure.push(0.0);
        self.unwrap.push([0.0; D]);
    }

    pub fn fluid_count(&self) -> usize {
        self.kind.iter().filter(|k| k.is_unknown()).count()
    }

    /// Reorders every array so that new index i holds old particle `order[i]`.
    pub fn permute(&mut self, order: &[u32]) {
        permute_vec(&mut self.x, order);
        permute_vec(&mut self.u, order);
        permute_vec(&mut self.u_prev, order);
        permute_vec(&mut self.u_prev2, order);
        permute_vec(&mut self.kind, order);
        permute_vec(&mut self.material, order);
        permute_vec(&mut self.motion, order);
        permute_vec(&mut self.id, order);
        permute_vec(&mut self.strain, order);
        permute_vec(&mut self.pressure, order);
        permute_vec(&mut self.unwrap, order);
        // Recomputed every step before use; permuted so that outputs stay with their
        // particle in between.
        for v in [
            &mut self.viscosity,
            &mut self.strain_rate,
            &mut self.yield_stress,
        ] {
            if !v.is_empty() {
                permute_vec(v, order);
            }
        }
    }
}

/// Gathers `v[order[i]]` into place.
fn permute_vec<T: Copy>(v: &mut [T], order: &[u32]) {
    debug_assert_eq!(v.len(), order.len());
    let tmp: Vec<T> = order.iter().map(|&o| v[o as usize]).collect();
    v.copy_from_slice(&tmp);
}

impl<const D: usize> Particles<D> {
    /// Heap bytes of every per-particle array (`mph bench`'s memory by component).
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        b(&self.x)
            + b(&self.u)
            + b(&self.u_prev)
            + b(&self.u_prev2)
            + b(&self.kind)
            + b(&self.material)
            + b(&self.motion)
            + b(&self.id)
            + b(&self.strain)
            + b(&self.pressure)
            + b(&self.unwrap)
            + b(&self.viscosity)
            + b(&self.strain_rate)
            + b(&self.yield_stress)
    }
}
