//! Preconditioned CG whose every inner product is an exact sum (docs/parallel.md
//! "Distributed CG"): Jacobi ([`exact_jacobi_cg`]) or any SPD preconditioner such as the
//! distributed multigrid ([`exact_pcg`]), written once for one process and for N ranks: the
//! caller hands it the product and the reduction, so the same code runs both ways and the
//! iterates are the same bits for any number of ranks.
//!
//! Why not `linalg::cg`: its dot products are chunked floating-point sums (`linalg::ops`),
//! whose bits depend on how the vector is split, and its operator is a `&self` product with
//! no room for the halo exchange a distributed product must do first. Taking the sums as a
//! parameter would change `linalg`'s hot loop for every one-process solve; this is ~100
//! lines beside it. The stopping rule, the breakdown checks and the recomputed final
//! residual are `linalg::cg`'s.
//!
//! Reductions: ‖r‖² and rᵀz are summed in one reduction (the two accumulators side by
//! side), pᵀq in another: **two reductions per iteration**, plus one at the start (bᵀb, rᵀr,
//! xᵀx) and one for the final residual. Exact sums make the fused reduction the same
//! numbers as three separate ones.
//!
//! The vector updates are plain element-wise loops (no FMA contraction in Rust, no SIMD
//! tail handled apart), so an element's bits do not depend on where the rank's slice
//! starts or how long it is.

use super::exact_sum::{exact_dot, ExactSum};
use crate::linalg::{CgError, CgInfo, CgParams};

/// Sums each rank's partial accumulators into `out` (one value per accumulator): on one
/// process `value()` of each, on N ranks one all-reduce of all of them.
pub trait Reduction {
    fn sums(&mut self, parts: &[ExactSum], out: &mut [f64]);
}

/// The sums of one process: each accumulator rounded.
pub struct Local;

impl Reduction for Local {
    fn sums(&mut self, parts: &[ExactSum], out: &mut [f64]) {
        for (o, p) in out.iter_mut().zip(parts) {
            *o = p.value();
        }
    }
}

/// Solves A x = b (this rank's rows of each vector) from the x given; `apply(x, y)` is y = A x
/// on this rank's rows (exchanging what it must), `inv_diag` the inverse of A's diagonal on
/// them (the Jacobi preconditioner, point-local).
pub fn exact_jacobi_cg(
    apply: &mut dyn FnMut(&[f64], &mut [f64]),
    inv_diag: &[f64],
    b: &[f64],
    x: &mut [f64],
    params: &CgParams,
    reduce: &mut dyn Reduction,
) -> Result<CgInfo, CgError> {
    assert_eq!(inv_diag.len(), b.len());
    exact_pcg(
        apply,
        &mut |r, z| jacobi(inv_diag, r, z),
        b,
        x,
        params,
        reduce,
    )
}

/// The same CG with any symmetric positive definite preconditioner `precondition(r, z)`
/// (z = M⁻¹ r on this rank's rows, communicating as it must: the distributed multigrid,
/// `super::dist_multigrid`). z is formed before the convergence test, as with Jacobi, so
/// that ‖r‖² and rᵀz travel in one reduction; with a multigrid this costs one cycle more
/// per solve (the z of the last iterate is not used) and saves one reduction per iteration.
pub fn exact_pcg(
    apply: &mut dyn FnMut(&[f64], &mut [f64]),
    precondition: &mut dyn FnMut(&[f64], &mut [f64]),
    b: &[f64],
    x: &mut [f64],
    params: &CgParams,
    reduce: &mut dyn Reduction,
) -> Result<CgInfo, CgError> {
    let n = b.len();
    assert_eq!(x.len(), n);
    let (mut r, mut z, mut q) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
    apply(x, &mut q);
    for i in 0..n {
        r[i] = b[i] - q[i];
    }
    let mut s = [0.0; 3];
    reduce.sums(
        &[exact_dot(b, b), exact_dot(&r, &r), exact_dot(x, x)],
        &mut s,
    );
    let (bnorm, mut rnorm) = (s[0].sqrt(), s[1].sqrt());
    if !bnorm.is_finite() || !s[2].is_finite() {
        return Err(CgError::NonFinite { iterations: 0 });
    }
    if bnorm == 0.0 {
        x.fill(0.0);
        return Ok(CgInfo {
            iterations: 0,
            rel_residual: 0.0,
        });
    }
    let target = params.tolerance * bnorm;
    let mut iterations = 0;
    if rnorm >= target {
        precondition(&r, &mut z);
        let mut p = z.clone();
        let mut one = [0.0];
        reduce.sums(&[exact_dot(&r, &z)], &mut one);
        let mut rz = one[0];
        loop {
            if !rz.is_finite() {
                return Err(CgError::NonFinite { iterations });
            }
            if rz <= 0.0 {
                return Err(CgError::NotPositiveDefinite { iterations });
            }
            apply(&p, &mut q);
            reduce.sums(&[exact_dot(&p, &q)], &mut one);
            let pq = one[0];
            if !pq.is_finite() {
                return Err(CgError::NonFinite { iterations });
            }
            if pq <= 0.0 {
                return Err(CgError::NotPositiveDefinite { iterations });
            }
            let alpha = rz / pq;
            for i in 0..n {
                x[i] += alpha * p[i];
                r[i] -= alpha * q[i];
            }
            iterations += 1;
            // z for the next direction before the convergence test, so that ‖r‖² and rᵀz
            // travel in one reduction (a Jacobi z costs no communication).
            precondition(&r, &mut z);
            let mut two = [0.0; 2];
            reduce.sums(&[exact_dot(&r, &r), exact_dot(&r, &z)], &mut two);
            rnorm = two[0].sqrt();
            if !rnorm.is_finite() {
                return Err(CgError::NonFinite { iterations });
            }
            if rnorm < target {
                break;
            }
            if iterations >= params.max_iterations {
                return Err(CgError::NotConverged {
                    iterations,
                    rel_residual: rnorm / bnorm,
                });
            }
            let beta = two[1] / rz;
            for i in 0..n {
                p[i] = z[i] + beta * p[i];
            }
            rz = two[1];
        }
    }
    // The true residual, as `linalg::cg` reports it.
    apply(x, &mut q);
    for i in 0..n {
        r[i] = b[i] - q[i];
    }
    let mut one = [0.0];
    reduce.sums(&[exact_dot(&r, &r)], &mut one);
    Ok(CgInfo {
        iterations,
        rel_residual: one[0].sqrt() / bnorm,
    })
}

/// z = D⁻¹ r.
fn jacobi(inv_diag: &[f64], r: &[f64], z: &mut [f64]) {
    for ((z, r), d) in z.iter_mut().zip(r).zip(inv_diag) {
        *z = d * r;
    }
}

/// The inverse diagonal of A from its diagonal blocks, as `linalg::Jacobi` forms it
/// (1 where an entry is not positive).
pub fn inverse_diagonal<const D: usize>(blocks: &[[[f64; D]; D]]) -> Vec<f64> {
    blocks
        .iter()
        .flat_map(|b| (0..D).map(move |k| b[k][k]))
        .map(|d| if d > 0.0 { 1.0 / d } else { 1.0 })
        .collect()
}
