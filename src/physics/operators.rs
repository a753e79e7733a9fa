//! The discrete operators of docs/method.md §4 evaluated directly (not through the matrix), built
//! from the terms: the pressure Ψ (κ and λ parts), the pressure coupling f^p = −C Ψ shared by
//! both, the viscous force and the dissipation rate. The matrix assembly is checked against
//! these, and they give the outputs (Ψ, energies).

use super::terms::{
    total_dissipation_rate, BulkViscosity, Dissipation, Elasticity, ShearViscosity, State,
};
use crate::vecd::{self, Vector};
use rayon::prelude::*;

pub use super::terms::elasticity::strain;

/// D_i(u) = Σ_j (u_j − u_i)·e_ij |w'(r_ij, h_p)| for every particle.
pub fn divergence<const D: usize>(s: &State<D>, u: &[Vector<D>]) -> Vec<f64> {
    (0..u.len())
        .into_par_iter()
        .map(|i| BulkViscosity.divergence_at(s, u, i))
        .collect()
}

/// Ψ_i = −λ_i D_i(u) + κ_i max(ε_i, 0) for every particle.
pub fn pressure<const D: usize>(s: &State<D>, u: &[Vector<D>]) -> Vec<f64> {
    (0..u.len())
        .into_par_iter()
        .map(|i| {
            let d = BulkViscosity.divergence_at(s, u, i);
            BulkViscosity.pressure(s, i, d) + Elasticity.pressure(s, i)
        })
        .collect()
}

/// f^p_i = −(C Ψ)_i = Σ_j (Ψ_i + Ψ_j) w'(r_ij, h_p) e_ij (force per volume) for every
/// particle.
pub fn pressure_force<const D: usize>(s: &State<D>, psi: &[f64]) -> Vec<Vector<D>> {
    let (nbrs, pairs, x) = (s.nbrs, s.pairs, &s.particles.x);
    (0..psi.len())
        .into_par_iter()
        .map(|i| {
            let mut f = [0.0; D];
            for e in nbrs.pressure_range(i) {
                let j = nbrs.j[e] as usize;
                // w' = −|w'|
                let ev = nbrs.unit_vector(i, e, x);
                vecd::axpy(&mut f, (psi[i] + psi[j]) * -pairs.dwp[e], &ev);
            }
            f
        })
        .collect()
}

/// f^v_i = 2(d+2) Σ_j μ_ij ((u_j − u_i)·e_ij) e_ij |w'(r_ij, h_v)| / r_ij for fluid particles
/// (zero for walls, whose lists stop at h_p).
pub fn viscous_force<const D: usize>(s: &State<D>, u: &[Vector<D>]) -> Vec<Vector<D>> {
    let mut f = vec![[0.0; D]; u.len()];
    ShearViscosity.add_force(s, u, &mut f);
    f
}

/// Rate of mechanical energy dissipation 2R (W, or W/m in 2D) of all dissipative terms:
/// V Σ_m λ_m D_m² + 2(d+2) V Σ_pairs μ_ij |w'(r, h_v)|/r ((u_j − u_i)·e_ij)².
/// Pairs are those with at least one fluid particle (a rigid wall has no relative normal
/// velocity between its own particles).
pub fn dissipation_rate<const D: usize>(s: &State<D>, u: &[Vector<D>]) -> f64 {
    total_dissipation_rate(s, u)
}
