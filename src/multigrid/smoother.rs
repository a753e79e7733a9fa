//! Relaxations for one level: damped Jacobi, l1-Jacobi, Chebyshev. Each is a symmetric
//! operation (a polynomial in D⁻¹A, self-adjoint in the A inner product), so using the same
//! smoother before and after the coarse correction keeps the cycle symmetric positive
//! definite, as CG requires.

use super::params::{MultigridParams, SmootherKind};
use crate::linalg::block_csr::BlockCsr;
use crate::linalg::ops;

/// A smoother set up for one level's matrix.
#[derive(Debug, Clone)]
pub struct Smoother {
    kind: SmootherKind,
    /// 1/d for Jacobi and Chebyshev, 1/Σ|a_ij| for l1-Jacobi (per scalar row).
    inv_diag: Vec<f64>,
    omega: f64,
    sweeps: usize,
    degree: usize,
    lmax: f64,
    lmin: f64,
    /// Estimated ρ(D⁻¹A).
    pub rho: f64,
}

/// Scratch vectors of a smoother (length of the level).
#[derive(Debug, Clone, Default)]
pub struct SmootherWork {
    r: Vec<f64>,
    d: Vec<f64>,
}

impl SmootherWork {
    pub fn resize(&mut self, n: usize) {
        self.r.resize(n, 0.0);
        self.d.resize(n, 0.0);
    }
}

/// ρ(D⁻¹A) by power iteration (Rayleigh quotient vᵀAv / vᵀDv, a lower bound that converges
/// from below), from a fixed pseudo-random start so the result is reproducible.
pub fn spectral_radius<const D: usize>(
    a: &BlockCsr<D>,
    inv_diag: &[f64],
    iterations: usize,
) -> f64 {
    let n = a.scalar_rows();
    if n == 0 {
        return 1.0;
    }
    let mut v: Vec<f64> = (0..n)
        .map(|i| {
            let h = (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
            ((h >> 11) as f64 / (1u64 << 53) as f64) - 0.5
        })
        .collect();
    let mut w = vec![0.0; n];
    let mut lambda = 1.0;
    for _ in 0..iterations.max(1) {
        a.spmv(&v, &mut w);
        let vav = ops::dot(&v, &w);
        let vdv: f64 = v.iter().zip(inv_diag).map(|(x, di)| x * x / di).sum();
        lambda = vav / vdv;
        for ((wi, vi), di) in w.iter().zip(v.iter_mut()).zip(inv_diag) {
            *vi = wi * di;
        }
        let norm = ops::norm(&v);
        if norm == 0.0 || !norm.is_finite() {
            break;
        }
        v.iter_mut().for_each(|x| *x /= norm);
    }
    lambda
}

impl Smoother {
    pub fn new<const D: usize>(a: &BlockCsr<D>, params: &MultigridParams) -> Self {
        let mut diag = Vec::new();
        a.diagonal(&mut diag);
        let inv: Vec<f64> = diag
            .iter()
            .map(|&d| if d > 0.0 { 1.0 / d } else { 0.0 })
            .collect();
        let rho = spectral_radius(a, &inv, params.power_iterations);
        let mut s = Self {
            kind: params.smoother,
            inv_diag: inv,
            omega: 1.0,
            sweeps: params.sweeps.max(1),
            degree: params.chebyshev_degree.max(1),
            lmax: 1.0,
            lmin: 1.0,
            rho,
        };
        match params.smoother {
            SmootherKind::Jacobi => {
                s.omega = params.damping.unwrap_or(4.0 / (3.0 * rho));
            }
            SmootherKind::L1Jacobi => {
                let mut l1 = vec![0.0; a.scalar_rows()];
                for i in 0..a.n {
                    for k in a.row_ptr[i]..a.row_ptr[i + 1] {
                        for (r, row) in a.val[k].iter().enumerate() {
                            l1[i * D + r] += row.iter().map(|v| v.abs()).sum::<f64>();
                        }
                    }
                }
                s.inv_diag = l1
                    .iter()
                    .map(|&d| if d > 0.0 { 1.0 / d } else { 0.0 })
                    .collect();
                s.omega = params.damping.unwrap_or(1.0);
            }
            SmootherKind::Chebyshev => {
                // 10 % above the estimate: the Rayleigh quotient approaches ρ from below,
                // and Chebyshev amplifies eigenvalues above lmax.
                s.lmax = 1.1 * rho;
                s.lmin = s.lmax / params.chebyshev_ratio;
            }
        }
        s
    }

    /// Number of SpMVs with this level's matrix per application (for work estimates).
    pub fn spmv_count(&self) -> usize {
        match self.kind {
            SmootherKind::Jacobi | SmootherKind::L1Jacobi => self.sweeps,
            SmootherKind::Chebyshev => self.degree,
        }
    }

    /// Improves x for A x = b. `x_is_zero` skips the first residual's SpMV.
    pub fn apply<const D: usize>(
        &self,
        a: &BlockCsr<D>,
        b: &[f64],
        x: &mut [f64],
        x_is_zero: bool,
        w: &mut SmootherWork,
    ) {
        let n = b.len();
        w.resize(n);
        let SmootherWork { r, d } = w;
        let residual = |x: &[f64], r: &mut Vec<f64>, zero: bool| {
            if zero {
                r.copy_from_slice(b);
            } else {
                a.spmv(x, r);
                for (ri, bi) in r.iter_mut().zip(b) {
                    *ri = bi - *ri;
                }
            }
        };
        match self.kind {
            SmootherKind::Jacobi | SmootherKind::L1Jacobi => {
                let mut zero = x_is_zero;
                for _ in 0..self.sweeps {
                    residual(x, r, zero);
                    zero = false;
                    for ((xi, ri), di) in x.iter_mut().zip(r.iter()).zip(&self.inv_diag) {
                        *xi += self.omega * ri * di;
                    }
                }
            }
            SmootherKind::Chebyshev => {
                // Chebyshev iteration (Saad, Iterative Methods, Alg. 12.1) on D⁻¹A.
                let theta = 0.5 * (self.lmax + self.lmin);
                let delta = 0.5 * (self.lmax - self.lmin);
                let sigma = theta / delta;
                let mut rho_old = 1.0 / sigma;
                residual(x, r, x_is_zero);
                for ((di, ri), inv) in d.iter_mut().zip(r.iter()).zip(&self.inv_diag) {
                    *di = ri * inv / theta;
                }
                for k in 0..self.degree {
                    for (xi, di) in x.iter_mut().zip(d.iter()) {
                        *xi += di;
                    }
                    if k + 1 == self.degree {
                        break;
                    }
                    residual(x, r, false);
                    let rho = 1.0 / (2.0 * sigma - rho_old);
                    let c1 = rho * rho_old;
                    let c2 = 2.0 * rho / delta;
                    for ((di, ri), inv) in d.iter_mut().zip(r.iter()).zip(&self.inv_diag) {
                        *di = c1 * *di + c2 * ri * inv;
                    }
                    rho_old = rho;
                }
            }
        }
    }
}
