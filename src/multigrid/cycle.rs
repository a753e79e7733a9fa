//! The multigrid cycle as a CG preconditioner: z = B r with B symmetric positive definite
//! (same smoother before and after the coarse correction, exact coarsest solve).

use super::hierarchy::{LevelWork, Multigrid};
use super::params::Cycle;
use crate::linalg::{ops, ForPreconditioner, LinearOperator, Preconditioner};

/// Binds a hierarchy to the fine matrix it was built for (the fine matrix is not copied).
pub struct MgPreconditioner<'a, const D: usize> {
    /// The fine operator of the cycle's residuals and smoothing (the hierarchy was built
    /// from the same matrix, possibly in another storage).
    pub fine: &'a dyn LinearOperator,
    pub mg: &'a mut Multigrid<D>,
}

impl<const D: usize> Preconditioner for MgPreconditioner<'_, D> {
    fn apply(&mut self, r: &[f64], z: &mut [f64]) {
        let mg = &mut *self.mg;
        let mut work = std::mem::take(&mut mg.work);
        // The fine operator's copy for preconditioners (single-precision data if it keeps
        // one), for every fine-level product of the cycle: then the cycle is the symmetric
        // V-cycle of that operator, SPD, whatever precision it is in.
        let fine = ForPreconditioner(self.fine);
        match mg.deflation.take() {
            // The balancing preconditioner around the cycle (still SPD, `super::rigid`).
            Some(mut d) => {
                d.apply(r, z, |t, y| cycle(mg, &fine, 0, &mut work, t, y));
                mg.deflation = Some(d);
            }
            None => cycle(mg, &fine, 0, &mut work, r, z),
        }
        mg.work = work;
    }
}

/// x ← B_k b on level k, starting from x = 0.
fn cycle<const D: usize>(
    mg: &Multigrid<D>,
    a: &dyn LinearOperator,
    k: usize,
    work: &mut [LevelWork],
    b: &[f64],
    x: &mut [f64],
) {
    if k == mg.levels.len() {
        x.copy_from_slice(b);
        mg.coarse.solve_in_place(x);
        return;
    }
    let level = &mg.levels[k];
    // The coarse operator as its upper triangle: the same matrix (Galerkin products are
    // symmetric), in the faster storage.
    let coarse_op = &mg.ops_upper[k];
    let (w, deeper) = work.split_first_mut().expect("one work entry per level");
    let n = b.len();
    let nc = coarse_op.size();
    w.r.resize(n, 0.0);
    for v in [&mut w.bc, &mut w.xc, &mut w.rc, &mut w.ec] {
        v.resize(nc, 0.0);
    }

    x.fill(0.0);
    level.smoother.apply::<D>(a, b, x, true, w);
    a.apply(x, &mut w.r);
    ops::residual_from_product(b, &mut w.r);
    level.pt.spmv(&w.r, &mut w.bc);
    cycle(mg, coarse_op, k + 1, deeper, &w.bc, &mut w.xc);
    if mg.params.cycle == Cycle::W && k + 1 < mg.levels.len() {
        // Second coarse correction: B_c = 2B − B A_c B, still symmetric.
        coarse_op.spmv(&w.xc, &mut w.rc);
        ops::residual_from_product(&w.bc, &mut w.rc);
        cycle(mg, coarse_op, k + 1, deeper, &w.rc, &mut w.ec);
        ops::axpy(1.0, &w.ec, &mut w.xc);
    }
    // x += P x_c, reusing r as the prolongated correction.
    level.p.spmv(&w.xc, &mut w.r);
    ops::axpy(1.0, &w.r, x);
    level.smoother.apply::<D>(a, b, x, false, w);
}
