//! μ shear viscosity: R_μ = ½ V Σ_pairs a_ij ((u_j − u_i)·e_ij)² with the pair coefficient
//! a_ij = 2(d+2) μ_ij |w'(r_ij, h_v)| / r_ij, μ_ij the harmonic mean of the two particles'
//! viscosities. Its part of A is K_μ (blocks a e eᵀ), its force f^v (docs/method.md §4).
//! A particle's μ is its material's, or for a viscoplastic material the value lagged from the
//! previous step (`physics::rheology`, §4.5): fixed within the step, so R_μ stays quadratic.
//!
//! Only particles with the coupling list (fluid) reach h_v; a pair of two of them is in both
//! lists, a pair with a wall only in the fluid particle's list.

use super::{add_outer, Dissipation, Row, State};
use crate::physics::model::harmonic_mean;
use crate::physics::rheology::particle_viscosity;
use crate::vecd::{self, Vector};

#[derive(Debug, Clone, Copy, Default)]
pub struct ShearViscosity;

impl ShearViscosity {
    /// μ_i of particle i: its material's, or its lagged viscoplastic value.
    #[inline]
    pub fn particle_viscosity<const D: usize>(&self, s: &State<D>, i: usize) -> f64 {
        particle_viscosity(s.model, s.particles, i)
    }

    /// μ_ij = the harmonic mean of the particles' shear viscosities.
    #[inline]
    pub fn pair_viscosity<const D: usize>(&self, s: &State<D>, mu_i: f64, j: usize) -> f64 {
        harmonic_mean(mu_i, self.particle_viscosity(s, j))
    }

    /// a = 2(d+2) μ |w'(r, h_v)| / r of a pair at distance r: the one place this is written.
    /// |w'(r, h_v)| is evaluated here (a polynomial of r) rather than stored per entry.
    #[inline]
    pub fn coefficient<const D: usize>(&self, s: &State<D>, mu: f64, r: f64) -> f64 {
        s.model.viscous_factor() * mu * s.model.kv.dw(r).abs() / r
    }

    /// What [`Dissipation::add_to_row`] adds to b for fluid particle i: the pull of its
    /// neighbours with known velocities, with the same operations in the same order (the same
    /// bits), without forming A's blocks. For operator modes that do not keep A.
    pub fn add_known_pull<const D: usize>(&self, s: &State<D>, i: usize, rhs: &mut Vector<D>) {
        let u = &s.particles.u;
        self.for_each_pair(s, i, |j, mu, r, ev| {
            if mu == 0.0 || s.particles.kind[j].is_unknown() {
                return;
            }
            let a = self.coefficient(s, mu, r);
            let pull = a * vecd::dot(ev, &u[j]);
            vecd::axpy(rhs, pull, ev);
        });
    }

    /// Calls `f(j, μ_ij, r_ij, e_ij)` for every entry of i's list within h_v.
    #[inline]
    fn for_each_pair<const D: usize>(
        &self,
        s: &State<D>,
        i: usize,
        mut f: impl FnMut(usize, f64, f64, &Vector<D>),
    ) {
        let mu_i = self.particle_viscosity(s, i);
        let hv = s.model.kv.radius;
        let x = &s.particles.x;
        for e in s.nbrs.range(i) {
            let (r, ev) = s.nbrs.geometry(i, e, x);
            if r >= hv {
                continue;
            }
            let j = s.nbrs.j[e] as usize;
            f(j, self.pair_viscosity(s, mu_i, j), r, &ev);
        }
    }
}

impl<const D: usize> Dissipation<D> for ShearViscosity {
    fn name(&self) -> &'static str {
        "shear viscosity"
    }

    #[inline]
    fn add_to_row(&self, s: &State<D>, row: &mut Row<D>) {
        let u = &s.particles.u;
        self.for_each_pair(s, row.particle, |j, mu, r, ev| {
            if mu == 0.0 {
                return;
            }
            let a = self.coefficient(s, mu, r);
            add_outer(&mut row.vals[row.diag], a, ev, ev);
            match row.slot(j) {
                Some(sl) => add_outer(&mut row.vals[sl], -a, ev, ev),
                None => {
                    // Known j: its velocity pulls on i.
                    let pull = a * vecd::dot(ev, &u[j]);
                    vecd::axpy(&mut row.rhs, pull, ev);
                }
            }
        });
    }

    fn add_force(&self, s: &State<D>, u: &[Vector<D>], f: &mut [Vector<D>]) {
        use rayon::prelude::*;
        f.par_iter_mut().enumerate().for_each(|(i, fi)| {
            if !s.particles.kind[i].has_coupling_list() {
                return;
            }
            self.for_each_pair(s, i, |j, mu, r, ev| {
                let du = vecd::sub(&u[j], &u[i]);
                let c = self.coefficient(s, mu, r);
                vecd::axpy(fi, c * vecd::dot(&du, ev), ev);
            });
        });
    }

    #[inline]
    fn add_rate_at(&self, s: &State<D>, u: &[Vector<D>], i: usize, acc: &mut f64) {
        let kind = &s.particles.kind;
        if !kind[i].has_coupling_list() {
            return;
        }
        self.for_each_pair(s, i, |j, mu, r, ev| {
            let dun = vecd::dot(&vecd::sub(&u[j], &u[i]), ev);
            // Pairs in both lists appear twice in this ordered sum, the others once.
            let weight = if kind[j].has_coupling_list() {
                0.5
            } else {
                1.0
            };
            *acc += weight * self.coefficient(s, mu, r) * dun * dun;
        });
    }
}
