//! The terms of the scheme, one file each (docs/method.md §4): conservative terms are potential
//! energies of the positions with the force −∇E, applied explicitly; dissipative terms are
//! Rayleigh dissipation functions R(u) = ½ V uᵀ K u with the force −K u, applied implicitly
//! (K is their part of A). The energy budget, the assembly tests and the direct-operator tests
//! iterate over [`potentials`] and [`dissipations`], so a term listed there is checked
//! without touching them.
//!
//! Conventions: forces are per unit volume (the V of every particle cancels from the
//! momentum equation); energies and dissipation rates are totals (J and W, per metre of depth
//! in 2D). For a dissipation, `add_force(u)` gives f = −K u, and 2R(u) = −V uᵀ f = V uᵀ K u.
//!
//! Dispatch: the assembly calls the concrete terms (static dispatch, inlined into the row
//! loop); the lists of trait objects are for loops over terms, never over pairs.

pub mod bulk_viscosity;
pub mod elasticity;
pub mod gravity;
pub mod shear_viscosity;
pub mod surface_tension;

pub use bulk_viscosity::BulkViscosity;
pub use elasticity::Elasticity;
pub use gravity::Gravity;
pub use shear_viscosity::ShearViscosity;
pub use surface_tension::{SurfaceModel, SurfaceTension};

use super::model::{FluidIndex, Model, NOT_FLUID};
use super::pairs::PairKernels;
use crate::linalg::block_csr::Block;
use crate::neighbor::Neighbors;
use crate::particles::Particles;
use crate::vecd::Vector;

/// What the terms read: the constants, the particles, their neighbour lists and the pair
/// kernels of the current positions.
#[derive(Clone, Copy)]
pub struct State<'a, const D: usize> {
    pub model: &'a Model<D>,
    pub particles: &'a Particles<D>,
    pub nbrs: &'a Neighbors<D>,
    pub pairs: &'a PairKernels<D>,
}

/// A conservative term: a potential energy of the positions.
pub trait Potential<const D: usize>: Sync {
    fn name(&self) -> &'static str;
    /// E at the current positions (needs the current strain).
    fn energy(&self, s: &State<D>) -> f64;
    /// Adds the force per volume −∇_{x_i} E / V of every particle to `f`.
    fn add_force(&self, s: &State<D>, f: &mut [Vector<D>]);
}

/// A dissipative term: a Rayleigh function R(u) = ½ V uᵀ K u of the velocities, K symmetric
/// positive semi-definite and independent of u within a step.
pub trait Dissipation<const D: usize>: Sync {
    fn name(&self) -> &'static str;
    /// Adds K's blocks of block row `row` (columns: unknowns) and, to `row.rhs`, the part
    /// −K[i, known] u_known that prescribed velocities give.
    fn add_to_row(&self, s: &State<D>, row: &mut Row<D>);
    /// For a term whose force is −C Ψ: its part of the particle pressure Ψ_m from the known
    /// velocities alone. The assembly applies the sum over all terms as one −C p (one sum, not
    /// one per term), so this is the rest of the term's b.
    fn known_pressure(&self, _s: &State<D>, _m: usize) -> f64 {
        0.0
    }
    /// Adds the force per volume f = −K u at velocities `u` (all particles) to `f` for every
    /// particle with an unknown velocity.
    fn add_force(&self, s: &State<D>, u: &[Vector<D>], f: &mut [Vector<D>]);
    /// Adds particle i's share of 2R(u) / V to `acc` (summed over particles, in order, by
    /// [`Dissipation::dissipation_rate`] and [`total_dissipation_rate`]).
    fn add_rate_at(&self, s: &State<D>, u: &[Vector<D>], i: usize, acc: &mut f64);
    /// 2R(u) = V uᵀ K u: the rate of mechanical energy dissipation (W, or W/m in 2D).
    fn dissipation_rate(&self, s: &State<D>, u: &[Vector<D>]) -> f64 {
        rate_sum(s, u, |i, acc| self.add_rate_at(s, u, i, acc))
    }
}

/// Every potential of the scheme.
pub fn potentials<const D: usize>() -> [&'static dyn Potential<D>; 3] {
    [&Gravity, &Elasticity, &SurfaceTension]
}

/// Every dissipation of the scheme.
pub fn dissipations<const D: usize>() -> [&'static dyn Dissipation<D>; 2] {
    [&BulkViscosity, &ShearViscosity]
}

/// 2R(u) of all terms together, summed per particle then over particles (W or W/m).
pub fn total_dissipation_rate<const D: usize>(s: &State<D>, u: &[Vector<D>]) -> f64 {
    rate_sum(s, u, |i, acc| *acc = dissipation_share(s, u, i))
}

/// Particle i's share of 2R(u) / V over all dissipative terms: what
/// [`total_dissipation_rate`] sums. Public so that a distributed run sums the shares of its
/// owned particles (their lists are complete) exactly across ranks.
pub fn dissipation_share<const D: usize>(s: &State<D>, u: &[Vector<D>], i: usize) -> f64 {
    let mut acc = 0.0;
    for t in &dissipations::<D>() {
        t.add_rate_at(s, u, i, &mut acc);
    }
    acc
}

/// V Σ_i (per-particle shares, each summed by `add_at(i, acc)` from zero), in particle order.
fn rate_sum<const D: usize>(
    s: &State<D>,
    u: &[Vector<D>],
    add_at: impl Fn(usize, &mut f64) + Sync,
) -> f64 {
    use rayon::prelude::*;
    let per_particle: Vec<f64> = (0..u.len())
        .into_par_iter()
        .map(|i| {
            let mut acc = 0.0;
            add_at(i, &mut acc);
            acc
        })
        .collect();
    s.model.volume * per_particle.iter().sum::<f64>()
}

/// One block row of A under assembly: its values (in the row's column order), its part of b,
/// and an O(1) lookup from a particle to its column.
pub struct Row<'a, const D: usize> {
    /// Particle of the row.
    pub particle: usize,
    /// Slot of the diagonal block.
    pub diag: usize,
    pub vals: &'a mut [Block<D>],
    pub rhs: Vector<D>,
    cols: &'a [u32],
    slot_of: &'a [u32],
    fluid: &'a FluidIndex,
}

impl<'a, const D: usize> Row<'a, D> {
    /// `slot_of` must hold, for each column c of this row, its position: entries of other
    /// rows may remain (a slot counts only if the row's column there is the one looked up).
    pub fn new(
        particle: usize,
        vals: &'a mut [Block<D>],
        cols: &'a [u32],
        slot_of: &'a [u32],
        fluid: &'a FluidIndex,
    ) -> Self {
        let mut row = Self {
            particle,
            diag: 0,
            vals,
            rhs: [0.0; D],
            cols,
            slot_of,
            fluid,
        };
        row.diag = row
            .slot(particle)
            .expect("the diagonal block is in the pattern");
        row
    }

    /// Slot of particle k's column, or `None` if k's velocity is known.
    #[inline]
    pub fn slot(&self, k: usize) -> Option<usize> {
        let r = self.fluid.row_of[k];
        if r == NOT_FLUID {
            None
        } else {
            let s = self.slot_of[r as usize] as usize;
            (self.cols.get(s) == Some(&r)).then_some(s)
        }
    }
}

/// block += s · a bᵀ
#[inline]
pub fn add_outer<const D: usize>(block: &mut Block<D>, s: f64, a: &Vector<D>, b: &Vector<D>) {
    for r in 0..D {
        let sa = s * a[r];
        for c in 0..D {
            block[r][c] += sa * b[c];
        }
    }
}
