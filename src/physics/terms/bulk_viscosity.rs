//! λ bulk viscosity: R_λ = ½ V Σ_m λ_m D_m², with D = −Cᵀ u the discrete divergence, so its
//! part of A is C Λ Cᵀ and its force is −C Ψ with Ψ = −λ D (docs/method.md §4–§5).
//!
//! Rows are gathered (no scatter): block (i,k) of C Λ Cᵀ is Σ_m λ_m C[i,m] C[k,m]ᵀ over the
//! particles m within h_p of both, visited from row i as m = i and i's neighbours within h_p,
//! then k among m's neighbours within h_p.

use super::{add_outer, Dissipation, Row, State};
use crate::physics::operators::pressure_force;
use crate::vecd::{self, Vector};

#[derive(Debug, Clone, Copy, Default)]
pub struct BulkViscosity;

impl BulkViscosity {
    /// D_i(u) = Σ_j (u_j − u_i)·e_ij |w'(r_ij, h_p)|.
    #[inline]
    pub fn divergence_at<const D: usize>(&self, s: &State<D>, u: &[Vector<D>], i: usize) -> f64 {
        let (nbrs, pairs) = (s.nbrs, s.pairs);
        let mut d = 0.0;
        for e in nbrs.pressure_range(i) {
            let j = nbrs.j[e] as usize;
            let du = vecd::sub(&u[j], &u[i]);
            d += vecd::dot(&du, &nbrs.unit_vector(i, e, &s.particles.x)) * pairs.dwp[e];
        }
        d
    }

    /// Ψ_i = −λ_i D_i for the given divergence D_i.
    #[inline]
    pub fn pressure<const D: usize>(&self, s: &State<D>, i: usize, divergence: f64) -> f64 {
        -s.model.material(s.particles, i).bulk_viscosity * divergence
    }
}

impl<const D: usize> Dissipation<D> for BulkViscosity {
    fn name(&self) -> &'static str {
        "bulk viscosity"
    }

    #[inline]
    fn add_to_row(&self, s: &State<D>, row: &mut Row<D>) {
        let (model, particles, nbrs, pairs) = (s.model, s.particles, s.nbrs, s.pairs);
        let pi = row.particle;
        let mut visit_m = |m: usize, c_im: Vector<D>| {
            let lambda = model.material(particles, m).bulk_viscosity;
            if lambda == 0.0 {
                return;
            }
            let a = vecd::scale(&c_im, lambda);
            if let Some(sl) = row.slot(m) {
                add_outer(&mut row.vals[sl], 1.0, &a, &pairs.c_self[m]);
            }
            for e in nbrs.pressure_range(m) {
                let k = nbrs.j[e] as usize;
                if let Some(sl) = row.slot(k) {
                    // C[k,m] = e_km |w'| = −e_mk |w'|
                    add_outer(
                        &mut row.vals[sl],
                        -1.0,
                        &a,
                        &pairs.c(nbrs, &particles.x, m, e),
                    );
                }
            }
        };
        visit_m(pi, pairs.c_self[pi]);
        for e in nbrs.pressure_range(pi) {
            visit_m(nbrs.j[e] as usize, pairs.c(nbrs, &particles.x, pi, e));
        }
    }

    /// −λ_m D_m of the known velocities (the unknown ones counted as zero).
    fn known_pressure(&self, s: &State<D>, m: usize) -> f64 {
        let (particles, nbrs, pairs) = (s.particles, s.nbrs, s.pairs);
        let known_u = |j: usize| -> Vector<D> {
            if particles.kind[j].is_unknown() {
                [0.0; D]
            } else {
                particles.u[j]
            }
        };
        let um = known_u(m);
        let mut div_known = 0.0;
        for e in nbrs.pressure_range(m) {
            let j = nbrs.j[e] as usize;
            div_known += vecd::dot(
                &vecd::sub(&known_u(j), &um),
                &pairs.c(nbrs, &particles.x, m, e),
            );
        }
        self.pressure(s, m, div_known)
    }

    fn add_force(&self, s: &State<D>, u: &[Vector<D>], f: &mut [Vector<D>]) {
        let psi: Vec<f64> = (0..u.len())
            .map(|i| self.pressure(s, i, self.divergence_at(s, u, i)))
            .collect();
        for (i, (fi, add)) in f.iter_mut().zip(pressure_force(s, &psi)).enumerate() {
            if s.particles.kind[i].is_unknown() {
                for k in 0..D {
                    fi[k] += add[k];
                }
            }
        }
    }

    /// λ_i D_i².
    #[inline]
    fn add_rate_at(&self, s: &State<D>, u: &[Vector<D>], i: usize, acc: &mut f64) {
        let d = self.divergence_at(s, u, i);
        *acc += s.model.material(s.particles, i).bulk_viscosity * d * d;
    }
}
