//! Affine coarse modes: a tentative prolongator whose coarse space holds, on every aggregate,
//! every affine velocity field u(x) = a + G x — the translations, the rigid rotations and the
//! strain modes (`coarse_modes = "affine"`, docs/solver.md).
//!
//! Why: the piecewise-constant bucket prolongator represents only translations. A near-rigid
//! inclusion (viscosity 10³–10⁶ × its surroundings) has near-null modes of A that are its
//! rigid motions; its rotation is not in the constant coarse space, so the cycle cannot remove
//! it and CG pays for it with hundreds of iterations.
//!
//! The construction is the smoothed-aggregation one (Vaněk, Mandel, Brezina) with near-null
//! vectors B: on the particles B has 1 + D scalar columns, the constant and the D coordinates
//! (centred and scaled globally). Each vector mode is a scalar column times the D×D identity,
//! so P keeps the D×D block structure: a coarse node is a D-vector, an aggregate has up to
//! 1 + D of them. Per aggregate, B's rows are factored B_agg = Q R by Gram–Schmidt (twice, for
//! orthogonality to round-off); P₀ has the blocks Q_tj·I, and the coarse level's B is the
//! stack of the R's, so P₀ B_coarse = B exactly and the next level reproduces the same affine
//! fields (an affine function of a merged aggregate is affine on each sub-aggregate). A column
//! that is (numerically) a combination of the earlier ones — an aggregate of one particle, or
//! of collinear particles — is dropped, so P₀ has orthonormal, independent columns and the
//! Galerkin coarse operator stays SPD.

use super::smoother::Spectrum;
use crate::linalg::block_csr::BlockCsr;
use crate::linalg::block_ops::multiply_rows;
use crate::linalg::BlockRows;

/// A column whose part orthogonal to the kept ones is below this fraction of its norm is
/// dropped as dependent. Genuine modes of an aggregate sit far above it (the linear modes of a
/// cell are ~ cell size / domain size ≳ 1e-4 of the raw column), round-off far below.
const DEPENDENT: f64 = 1e-8;

/// The near-null vectors B on the nodes of one level: row i holds the 1 + D scalar modes at
/// node i (row-major, stride 1 + D).
#[derive(Debug, Clone)]
pub struct AffineModes<const D: usize> {
    values: Vec<f64>,
    /// The origin and length the particle coordinates were centred and scaled by.
    origin: [f64; D],
    scale: f64,
}

impl<const D: usize> AffineModes<D> {
    /// Modes per node: the constant and the D coordinates.
    pub const MODES: usize = D + 1;

    /// The modes on the particles at `positions`: 1 and (x_k − origin_k) / scale, with the
    /// mean position as origin and the largest extent as scale (only to keep the columns of
    /// similar size; the spanned space does not depend on them).
    pub fn on_particles(positions: &[[f64; D]]) -> Self {
        let n = positions.len().max(1) as f64;
        let origin: [f64; D] =
            std::array::from_fn(|k| positions.iter().map(|x| x[k]).sum::<f64>() / n);
        let extent = positions
            .iter()
            .flat_map(|x| (0..D).map(move |k| (x[k] - origin[k]).abs()))
            .fold(0.0, f64::max);
        let scale = if extent > 0.0 { extent } else { 1.0 };
        let m = Self::MODES;
        let mut values = Vec::with_capacity(positions.len() * m);
        for x in positions {
            values.push(1.0);
            values.extend((0..D).map(|k| (x[k] - origin[k]) / scale));
        }
        Self {
            values,
            origin,
            scale,
        }
    }

    /// B, row-major (nodes × (1 + D)).
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// The number of nodes of the level these modes live on.
    pub fn nodes(&self) -> usize {
        self.values.len() / Self::MODES
    }

    /// The coefficients of the affine field u(x) = a + G x in the particle modes: u_c is
    /// α_c0 · 1 + Σ_k α_ck (x_k − origin_k)/scale. Returned as α[mode][component].
    pub fn affine_coefficients(&self, a: &[f64; D], g: &[[f64; D]; D]) -> Vec<[f64; D]> {
        let mut alpha = vec![[0.0; D]; Self::MODES];
        for c in 0..D {
            alpha[0][c] = a[c] + (0..D).map(|k| g[c][k] * self.origin[k]).sum::<f64>();
            for k in 0..D {
                alpha[1 + k][c] = g[c][k] * self.scale;
            }
        }
        alpha
    }

    /// The tentative prolongator from the aggregates `agg` (aggregate of each node, numbered
    /// 0..agg_cells.len()) and the cell coordinates of its coarse nodes (each aggregate's
    /// coordinates once per node it keeps). Replaces the modes by the coarse level's.
    pub fn tentative(
        &mut self,
        agg: &[u32],
        agg_cells: &[[u32; D]],
    ) -> (BlockCsr<D>, Vec<[u32; D]>) {
        let m = Self::MODES;
        assert_eq!(agg.len(), self.nodes(), "one aggregate per node");
        let n_agg = agg_cells.len();
        // Members of each aggregate, in node order (counting sort: deterministic).
        let mut start = vec![0usize; n_agg + 1];
        for &a in agg {
            start[a as usize + 1] += 1;
        }
        for a in 0..n_agg {
            start[a + 1] += start[a];
        }
        let mut fill = start.clone();
        let mut members = vec![0u32; agg.len()];
        for (i, &a) in agg.iter().enumerate() {
            members[fill[a as usize]] = i as u32;
            fill[a as usize] += 1;
        }
        // Per node: its local index in its aggregate; per aggregate: the Q columns kept.
        let mut q = vec![0.0; agg.len() * m]; // Q, node-major, up to m columns
        let mut kept = vec![0usize; n_agg];
        let mut first_coarse = vec![0u32; n_agg + 1];
        let mut coarse_values = Vec::with_capacity(n_agg * m * m);
        let mut coarse_cells = Vec::with_capacity(n_agg * m);
        let mut col: Vec<f64> = Vec::new();
        for a in 0..n_agg {
            let rows = &members[start[a]..start[a + 1]];
            // Local Q (len × m, column-major) and R (m × m, row j = coarse node j).
            let mut qa: Vec<Vec<f64>> = Vec::with_capacity(m);
            let mut r = Vec::with_capacity(m);
            for j in 0..m {
                col.clear();
                col.extend(rows.iter().map(|&i| self.values[i as usize * m + j]));
                let norm0 = norm(&col);
                let mut coeff = vec![0.0; m];
                for _pass in 0..2 {
                    for (t, qt) in qa.iter().enumerate() {
                        let d = dot(qt, &col);
                        coeff[t] += d;
                        for (c, &qv) in col.iter_mut().zip(qt) {
                            *c -= d * qv;
                        }
                    }
                }
                let nrm = norm(&col);
                if nrm > DEPENDENT * norm0 && nrm > 0.0 {
                    coeff[qa.len()] = nrm;
                    col.iter_mut().for_each(|c| *c /= nrm);
                    qa.push(col.clone());
                }
                // R's column j: coeff (rows 0..qa.len()).
                r.push(coeff);
            }
            let k = qa.len();
            kept[a] = k;
            first_coarse[a + 1] = first_coarse[a] + k as u32;
            for (t, &i) in rows.iter().enumerate() {
                for (j, qj) in qa.iter().enumerate() {
                    q[i as usize * m + j] = qj[t];
                }
            }
            // Coarse node j of this aggregate has modes R[j][·] (R is upper triangular; the
            // column of a dropped mode still has its coefficients on the kept ones).
            for j in 0..k {
                coarse_values.extend((0..m).map(|mode| r[mode][j]));
                coarse_cells.push(agg_cells[a]);
            }
        }
        let n_coarse = first_coarse[n_agg] as usize;
        let mut p = BlockCsr::<D> {
            n: agg.len(),
            ncols: n_coarse,
            row_ptr: Vec::with_capacity(agg.len() + 1),
            col: Vec::with_capacity(agg.len() * m),
            val: Vec::with_capacity(agg.len() * m),
        };
        p.row_ptr.push(0);
        for (i, &a) in agg.iter().enumerate() {
            let a = a as usize;
            for j in 0..kept[a] {
                p.col.push(first_coarse[a] + j as u32);
                p.val.push(scalar_block(q[i * m + j]));
            }
            p.row_ptr.push(p.col.len());
        }
        self.values = coarse_values;
        (p, coarse_cells)
    }
}

/// P = P₀ − ω D⁻¹ A P₀ with ω = 4 / (3 ρ(D⁻¹A)), for a P₀ with any number of blocks per row
/// (the piecewise-constant case has its own, identical-bits path in the hierarchy).
pub fn smooth_prolongator<const D: usize>(
    a: &impl BlockRows<D>,
    p0: &BlockCsr<D>,
    spectrum: &Spectrum,
) -> BlockCsr<D> {
    let inv = &spectrum.inv_diag;
    let omega = 4.0 / (3.0 * spectrum.rho);
    let ap = multiply_rows(a, p0);
    let mut out = BlockCsr::<D> {
        n: ap.n,
        ncols: ap.ncols,
        row_ptr: Vec::with_capacity(ap.n + 1),
        col: Vec::with_capacity(ap.col.len()),
        val: Vec::with_capacity(ap.col.len()),
    };
    out.row_ptr.push(0);
    for i in 0..ap.n {
        let (mut k, k_end) = (ap.row_ptr[i], ap.row_ptr[i + 1]);
        let (mut t, t_end) = (p0.row_ptr[i], p0.row_ptr[i + 1]);
        // Merge the sorted columns of −ω D⁻¹ (A P₀) and P₀.
        while k < k_end || t < t_end {
            let ck = if k < k_end { ap.col[k] } else { u32::MAX };
            let ct = if t < t_end { p0.col[t] } else { u32::MAX };
            let mut blk = [[0.0; D]; D];
            if ck <= ct {
                for (r, row) in blk.iter_mut().enumerate() {
                    let s = -omega * inv[i * D + r];
                    for (c, v) in row.iter_mut().enumerate() {
                        *v = s * ap.val[k][r][c];
                    }
                }
                k += 1;
            }
            if ct <= ck {
                for (r, row) in blk.iter_mut().enumerate() {
                    for (c, v) in row.iter_mut().enumerate() {
                        *v += p0.val[t][r][c];
                    }
                }
                t += 1;
            }
            out.col.push(ck.min(ct));
            out.val.push(blk);
        }
        out.row_ptr.push(out.col.len());
    }
    out
}

fn scalar_block<const D: usize>(s: f64) -> [[f64; D]; D] {
    let mut b = [[0.0; D]; D];
    for (r, row) in b.iter_mut().enumerate() {
        row[r] = s;
    }
    b
}

fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}
