//! Per-pair kernel values, computed once per step right after the neighbour lists, so that
//! every term reads w' instead of re-evaluating it (strain, C, D, f^p, f^v, K_μ, CΛCᵀ, the
//! dissipation rate used to evaluate it seven times over).
//!
//! Stored per neighbour entry within h_p (~20 of the ~180 entries of a 3D fluid list):
//! |w'(r, h_p)|, 8 bytes whatever the dimension (this replaced the assembly's C vectors
//! e |w'(r, h_p)|, D · 8 bytes per entry: 24 in 3D). Not stored, because they are cheap to
//! form where they are used: C's vectors e |w'(r, h_p)| (one product per component, the
//! same bits as the stored vectors had), w(r, h_p), which only the strain reads, once per
//! step, and |w'(r, h_v)|, a polynomial of r read only by the shear viscosity, which forms
//! it with μ_ij |w'(r, h_v)| / r in [`crate::physics::terms::shear_viscosity`] (μ_ij will
//! depend on the step: a strain-rate dependent viscosity); storing it cost 8 bytes on every
//! entry of the lists.

use super::model::Model;
use crate::neighbor::Neighbors;
use crate::vecd::{self, Vector};
use rayon::prelude::*;

/// Kernel values of the neighbour entries within h_p of the current step, and C's diagonal.
#[derive(Debug, Clone, Default)]
pub struct PairKernels<const D: usize> {
    /// |w'(r, h_p)| of each neighbour entry within h_p (indexed like `Neighbors::r`).
    pub dwp: Vec<f64>,
    /// C[m,m] = Σ_j e_mj |w'(r_mj, h_p)| of every particle.
    pub c_self: Vec<Vector<D>>,
}

impl<const D: usize> PairKernels<D> {
    /// Evaluates the kernels for the lists in `nbrs`, built from the positions `x` (reusing
    /// the storage).
    pub fn build(&mut self, model: &Model<D>, nbrs: &Neighbors<D>, x: &[Vector<D>]) {
        let kp = &model.kp;
        self.dwp.clear();
        self.dwp.resize(nbrs.r.len(), 0.0);
        self.dwp
            .par_iter_mut()
            .zip(nbrs.r.par_iter())
            .for_each(|(p, &r)| *p = kp.dw(r).abs());
        let n = nbrs.particles();
        self.c_self.clear();
        self.c_self.resize(n, [0.0; D]);
        let dwp = &self.dwp;
        self.c_self.par_iter_mut().enumerate().for_each(|(m, g)| {
            for e in nbrs.pressure_range(m) {
                vecd::axpy(g, 1.0, &vecd::scale(&nbrs.unit_vector(m, e, x), dwp[e]));
            }
        });
    }

    /// C's vector of entry e of particle i (i → j within h_p): C[i,j] = e_ij |w'(r_ij, h_p)|,
    /// `x` the positions of the lists.
    #[inline]
    pub fn c(&self, nbrs: &Neighbors<D>, x: &[Vector<D>], i: usize, e: usize) -> Vector<D> {
        vecd::scale(&nbrs.unit_vector(i, e, x), self.dwp[e])
    }
}

impl<const D: usize> PairKernels<D> {
    /// Heap bytes of the per-entry kernel values and C's diagonal.
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        b(&self.dwp) + b(&self.c_self)
    }
}
