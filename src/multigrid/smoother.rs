//! Relaxations for one level: damped Jacobi, l1-Jacobi, Chebyshev. Each is a symmetric
//! operation (a polynomial in D⁻¹A, self-adjoint in the A inner product), so using the same
//! smoother before and after the coarse correction keeps the cycle symmetric positive
//! definite, as CG requires.

use super::params::{MultigridParams, SmootherKind};
use crate::linalg::block_csr::BlockCsr;
use crate::linalg::{ops, BlockRows, LinearOperator};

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

/// λ_max(D⁻¹A) by `iterations` steps of Lanczos on D^{-1/2} A D^{-1/2}, from a fixed
/// pseudo-random start (reproducible). The largest Ritz value converges much faster than a
/// power iteration of the same cost; it is still a lower bound, so callers add a margin.
pub fn spectral_radius(a: &dyn LinearOperator, inv_diag: &[f64], iterations: usize) -> f64 {
    let n = a.size();
    let start: Vec<f64> = (0..n).map(lanczos_start).collect();
    lanczos_max(
        n,
        &mut |x, y| a.apply(x, y),
        inv_diag,
        start,
        &mut |x, y| ops::dot(x, y),
        iterations,
    )
}

/// Entry `i` (a scalar row of the whole operator) of the Lanczos start vector: a fixed hash
/// of the row, so a rank holding some rows of a distributed operator builds its part of
/// the one-process start from the rows' one-process indices.
pub fn lanczos_start(i: usize) -> f64 {
    let h = (i as u64 + 1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    ((h >> 11) as f64 / (1u64 << 53) as f64) - 0.5
}

/// The Lanczos estimate of [`spectral_radius`] with the product and the inner product as
/// parameters (`n`: scalar rows of the whole operator; `apply`, `inv_diag` and `q` the
/// caller's rows; `dot` the inner product of the whole vectors): one process passes its
/// operator and `ops::dot`, the ranks of a distributed operator their product with its
/// exchange and a global sum. The arithmetic is that of [`spectral_radius`], step for step.
pub fn lanczos_max(
    n: usize,
    apply: &mut dyn FnMut(&[f64], &mut [f64]),
    inv_diag: &[f64],
    mut q: Vec<f64>,
    dot: &mut dyn FnMut(&[f64], &[f64]) -> f64,
    iterations: usize,
) -> f64 {
    if n == 0 {
        return 1.0;
    }
    let m = q.len();
    let sqrt_inv: Vec<f64> = inv_diag.iter().map(|d| d.sqrt()).collect();
    let norm = dot(&q, &q).sqrt();
    q.iter_mut().for_each(|v| *v /= norm);
    let mut q_prev = vec![0.0; m];
    let mut tmp = vec![0.0; m];
    let mut w = vec![0.0; m];
    let (mut alphas, mut betas) = (Vec::new(), Vec::new());
    let mut beta_prev = 0.0;
    for _ in 0..iterations.clamp(1, n) {
        // w = S q − β_{j−1} q_{j−1}, S = D^{-1/2} A D^{-1/2}
        for ((t, qi), si) in tmp.iter_mut().zip(&q).zip(&sqrt_inv) {
            *t = qi * si;
        }
        apply(&tmp, &mut w);
        for (((wi, si), qp), _) in w.iter_mut().zip(&sqrt_inv).zip(&q_prev).zip(0..) {
            *wi = *wi * si - beta_prev * qp;
        }
        let alpha = dot(&w, &q);
        ops::axpy(-alpha, &q, &mut w);
        let beta = dot(&w, &w).sqrt();
        alphas.push(alpha);
        if beta <= 1e-14 * alpha.abs() || !beta.is_finite() {
            break;
        }
        betas.push(beta);
        std::mem::swap(&mut q_prev, &mut q);
        for (qi, wi) in q.iter_mut().zip(&w) {
            *qi = wi / beta;
        }
        beta_prev = beta;
    }
    betas.truncate(alphas.len().saturating_sub(1));
    tridiagonal_max_eigenvalue(&alphas, &betas)
}

/// Largest eigenvalue of the symmetric tridiagonal matrix (diagonal `a`, off-diagonal `b`)
/// by bisection on the Sturm sequence count.
fn tridiagonal_max_eigenvalue(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len();
    let mut lo = f64::INFINITY;
    let mut hi = f64::NEG_INFINITY;
    for i in 0..n {
        let r = b.get(i).map_or(0.0, |v| v.abs()) + if i > 0 { b[i - 1].abs() } else { 0.0 };
        lo = lo.min(a[i] - r);
        hi = hi.max(a[i] + r);
    }
    // Number of eigenvalues below x.
    let count_below = |x: f64| -> usize {
        let mut count = 0;
        let mut d = 1.0;
        for i in 0..n {
            let off = if i > 0 { b[i - 1] * b[i - 1] } else { 0.0 };
            d = a[i] - x - if i > 0 { off / d } else { 0.0 };
            if d == 0.0 {
                d = -1e-300;
            }
            if d < 0.0 {
                count += 1;
            }
        }
        count
    };
    for _ in 0..100 {
        let mid = 0.5 * (lo + hi);
        if count_below(mid) >= n {
            hi = mid;
        } else {
            lo = mid;
        }
        if hi - lo <= 1e-12 * hi.abs() {
            break;
        }
    }
    hi
}

/// D⁻¹ (scalar diagonal) and the estimate of ρ(D⁻¹A) of one level, shared by its smoother
/// and the smoothing of its prolongator (one estimate per level and step).
#[derive(Debug, Clone)]
pub struct Spectrum {
    pub inv_diag: Vec<f64>,
    pub rho: f64,
}

impl Spectrum {
    pub fn of<const D: usize>(a: &BlockCsr<D>, iterations: usize) -> Self {
        Self::with_operator(a, a, iterations)
    }

    /// The same, with the products of the estimate done by `op`, an operator equal to `a`
    /// in a faster storage.
    pub fn with_operator<const D: usize>(
        a: &impl BlockRows<D>,
        op: &dyn LinearOperator,
        iterations: usize,
    ) -> Self {
        let mut diag = Vec::new();
        a.scalar_diagonal(&mut diag);
        Self::from_diagonal(&diag, op, iterations)
    }

    /// The same from the scalar diagonal of `op` alone (a level whose matrix is not held).
    pub fn from_diagonal(diag: &[f64], op: &dyn LinearOperator, iterations: usize) -> Self {
        let inv_diag: Vec<f64> = diag
            .iter()
            .map(|&d| if d > 0.0 { 1.0 / d } else { 0.0 })
            .collect();
        let rho = spectral_radius(op, &inv_diag, iterations);
        Self { inv_diag, rho }
    }
}

/// Σ_j |a_ij| of every scalar row: the l1-Jacobi divisor.
fn abs_row_sums<const D: usize>(a: &impl BlockRows<D>) -> Vec<f64> {
    let mut l1 = vec![0.0; a.scalar_rows()];
    for i in 0..a.rows() {
        a.for_each_block(i, |_, b| {
            for (r, row) in b.iter().enumerate() {
                l1[i * D + r] += row.iter().map(|v| v.abs()).sum::<f64>();
            }
        });
    }
    l1
}

impl Smoother {
    pub fn new<const D: usize>(
        a: &impl BlockRows<D>,
        params: &MultigridParams,
        spectrum: &Spectrum,
    ) -> Self {
        Self::with_row_sums(params, spectrum, || abs_row_sums(a))
    }

    /// A Jacobi or Chebyshev smoother from the level's spectrum alone, for a level whose
    /// matrix is not held. l1-Jacobi needs the matrix's row sums: callers refuse it first
    /// ([`MultigridParams::fine_matrix_free`]).
    pub fn from_spectrum(params: &MultigridParams, spectrum: &Spectrum) -> Self {
        Self::with_row_sums(params, spectrum, || {
            panic!("l1-Jacobi needs the level's matrix (refused by fine_matrix_free)")
        })
    }

    /// `l1_row_sums` is called for l1-Jacobi only.
    fn with_row_sums(
        params: &MultigridParams,
        spectrum: &Spectrum,
        l1_row_sums: impl FnOnce() -> Vec<f64>,
    ) -> Self {
        let inv = spectrum.inv_diag.clone(); // l1-Jacobi replaces it below
        let rho = spectrum.rho;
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
                s.inv_diag = l1_row_sums()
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

    /// Improves x for A x = b. `x_is_zero` skips the first residual's SpMV.
    pub fn apply(
        &self,
        a: &dyn LinearOperator,
        b: &[f64],
        x: &mut [f64],
        x_is_zero: bool,
        w: &mut SmootherWork,
    ) {
        self.apply_with(&mut |x, y| a.apply(x, y), b, x, x_is_zero, w)
    }

    /// [`Self::apply`] with the level's product as a closure (a distributed product
    /// exchanges its ghost rows first, which a `&self` operator cannot).
    pub fn apply_with(
        &self,
        a: &mut dyn FnMut(&[f64], &mut [f64]),
        b: &[f64],
        x: &mut [f64],
        x_is_zero: bool,
        w: &mut SmootherWork,
    ) {
        let n = b.len();
        w.resize(n);
        let SmootherWork { r, d } = w;
        let residual =
            |a: &mut dyn FnMut(&[f64], &mut [f64]), x: &[f64], r: &mut Vec<f64>, zero: bool| {
                if zero {
                    r.copy_from_slice(b);
                } else {
                    a(x, r);
                    ops::residual_from_product(b, r);
                }
            };
        match self.kind {
            SmootherKind::Jacobi | SmootherKind::L1Jacobi => {
                let mut zero = x_is_zero;
                for _ in 0..self.sweeps {
                    residual(a, x, r, zero);
                    zero = false;
                    ops::add_scaled(x, self.omega, r, &self.inv_diag);
                }
            }
            SmootherKind::Chebyshev => {
                // Chebyshev iteration (Saad, Iterative Methods, Alg. 12.1) on D⁻¹A.
                let theta = 0.5 * (self.lmax + self.lmin);
                let delta = 0.5 * (self.lmax - self.lmin);
                let sigma = theta / delta;
                let mut rho_old = 1.0 / sigma;
                residual(a, x, r, x_is_zero);
                ops::chebyshev_direction(d, 0.0, 1.0 / theta, r, &self.inv_diag);
                ops::axpy(1.0, d, x);
                for _ in 1..self.degree {
                    a(x, r);
                    let rho = 1.0 / (2.0 * sigma - rho_old);
                    let c1 = rho * rho_old;
                    let c2 = 2.0 * rho / delta;
                    ops::chebyshev_step(b, r, &self.inv_diag, c1, c2, d, x);
                    rho_old = rho;
                }
            }
        }
    }
}

impl Smoother {
    /// Heap bytes of the inverted diagonal.
    pub fn heap_bytes(&self) -> usize {
        crate::memory::vec_bytes(&self.inv_diag)
    }
}

impl SmootherWork {
    /// Heap bytes of the work vectors.
    pub fn heap_bytes(&self) -> usize {
        crate::memory::vec_bytes(&self.r) + crate::memory::vec_bytes(&self.d)
    }
}
