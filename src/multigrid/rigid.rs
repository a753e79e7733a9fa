//! Rigid-body deflation of near-rigid inclusions (`[multigrid] rigid_deflation`, issue 14).
//!
//! A near-rigid inclusion (viscosity 10³× its surroundings) makes its rigid motions
//! near-null modes of A: moving it rigidly costs only the surrounding matrix's viscosity, while
//! the diagonal of its rows is 10³× larger. Point smoothers cannot see such a mode and the
//! bucket coarse space holds it only where an inclusion fills whole aggregates (a rotation is
//! not piecewise constant), so each inclusion leaves up to d + d(d − 1)/2 (six in 3D) small
//! eigenvalues in the preconditioned operator, and CG pays hundreds of iterations for them.
//!
//! The inclusions are found in A itself: a stiff link is an off-diagonal block whose
//! Frobenius norm reaches `strength` × the median Frobenius norm of the diagonal blocks
//! (matrix-matrix couplings are well below one diagonal; couplings inside an inclusion, and
//! between it and the particles its bulk viscosity reaches, are 10–100× above). A group is a
//! connected component of stiff links with at least [`MIN_ROWS`] rows. Each group gets its
//! rigid modes Z_g (d translations, d(d − 1)/2 rotations about its centroid, orthonormalised,
//! dependent ones dropped), and the cycle M becomes the balancing preconditioner
//!
//!   B = Q + (I − Q A) M (I − A Q),   Q = Z E⁻¹ Zᵀ,   E = Zᵀ A Z,
//!
//! which is symmetric for any symmetric M and positive definite whenever M is (xᵀBx =
//! xᵀQx + yᵀMy with y = (I − AQ)x vanishes only for x = 0). W = A Z is kept, sparse (each
//! column lives on its group and the rows within A's reach of it), so B costs no product with
//! A beyond the cycle's: Zᵀr, two small dense solves, W s and Wᵀy.

use crate::linalg::dense::Cholesky;
use crate::linalg::BlockRows;
use rayon::prelude::*;
use std::collections::HashMap;

/// Smaller components are left to the multigrid (a few stiff rows are no inclusion).
pub const MIN_ROWS: usize = 8;

/// Beyond this many deflation columns the dense E would dominate the setup: no deflation.
pub const MAX_COLUMNS: usize = 3000;

#[derive(Debug, Clone)]
struct Group<const D: usize> {
    /// Its rows, increasing.
    rows: Vec<u32>,
    /// Columns of Z kept for it (≤ d + d(d − 1)/2).
    modes: usize,
    /// Z on its rows: `z[li * modes + m]`.
    z: Vec<[f64; D]>,
    /// Rows where A Z_g is not zero (its rows and their neighbours in A).
    reach: Vec<u32>,
    /// W = A Z_g on `reach`: `w[ri * modes + m]`.
    w: Vec<[f64; D]>,
    /// Its first column in E.
    col: usize,
}

/// The deflation space of one matrix and the factor of E = Zᵀ A Z.
#[derive(Debug, Clone)]
pub struct RigidDeflation<const D: usize> {
    groups: Vec<Group<D>>,
    e: Cholesky,
    /// Scratch of one application: Zᵀr then E⁻¹Zᵀr; Wᵀy then E⁻¹Wᵀy; (I − AQ) r.
    s: Vec<f64>,
    v: Vec<f64>,
    t: Vec<f64>,
}

/// The Frobenius norm of a block: what the stiff-link thresholds compare.
pub fn frobenius<const D: usize>(b: &[[f64; D]; D]) -> f64 {
    b.iter().flatten().map(|v| v * v).sum::<f64>().sqrt()
}

fn find(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let p = parent[i as usize];
        parent[i as usize] = parent[p as usize];
        i = p;
    }
    i
}

/// The median Frobenius norm of the diagonal blocks of `a` (n > 0): the scale of the
/// stiff-link thresholds.
pub fn median_diagonal<const D: usize>(a: &impl BlockRows<D>) -> f64 {
    let mut diag: Vec<f64> = (0..a.rows())
        .map(|i| a.diagonal_block(i).map_or(0.0, frobenius))
        .collect();
    let mid = a.rows() / 2;
    let (_, median, _) = diag.select_nth_unstable_by(mid, f64::total_cmp);
    *median
}

/// The groups of stiff links of `a` (see the module doc): rows of each, increasing; groups in
/// the order of their first row.
pub fn stiff_groups<const D: usize>(a: &impl BlockRows<D>, strength: f64) -> Vec<Vec<u32>> {
    let n = a.rows();
    if n == 0 {
        return Vec::new();
    }
    let tau = strength * median_diagonal(a);
    // Which blocks are stiff links, row by row in parallel; the unions sequentially (the same
    // components whatever the thread count).
    let strong: Vec<Vec<u32>> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut js = Vec::new();
            a.for_each_block(i, |j, b| {
                if j as usize > i && frobenius(b) >= tau {
                    js.push(j);
                }
            });
            js
        })
        .collect();
    let mut parent: Vec<u32> = (0..n as u32).collect();
    let mut linked = vec![false; n];
    for (i, js) in strong.iter().enumerate() {
        for &j in js {
            linked[i] = true;
            linked[j as usize] = true;
            let (ri, rj) = (find(&mut parent, i as u32), find(&mut parent, j));
            if ri != rj {
                // The smaller root wins: the result does not depend on the visiting order.
                let (lo, hi) = (ri.min(rj), ri.max(rj));
                parent[hi as usize] = lo;
            }
        }
    }
    let mut index_of_root: HashMap<u32, usize> = HashMap::new();
    let mut groups: Vec<Vec<u32>> = Vec::new();
    for i in 0..n as u32 {
        if !linked[i as usize] {
            continue;
        }
        let r = find(&mut parent, i);
        let g = *index_of_root.entry(r).or_insert_with(|| {
            groups.push(Vec::new());
            groups.len() - 1
        });
        groups[g].push(i);
    }
    groups.retain(|g| g.len() >= MIN_ROWS);
    groups
}

/// The rigid modes of the particles at `x`, orthonormal (Gram–Schmidt twice), dependent
/// ones dropped: `(modes, z)` with `z[li * modes + m]`.
fn rigid_modes<const D: usize>(x: &[[f64; D]]) -> (usize, Vec<[f64; D]>) {
    let n = x.len();
    let mut c = [0.0; D];
    for p in x {
        for k in 0..D {
            c[k] += p[k] / n as f64;
        }
    }
    let mut candidates: Vec<Vec<[f64; D]>> = Vec::new();
    for a in 0..D {
        candidates.push(
            (0..n)
                .map(|_| std::array::from_fn(|k| if k == a { 1.0 } else { 0.0 }))
                .collect(),
        );
    }
    for a in 0..D {
        for b in a + 1..D {
            // The rotation in the (a, b) plane: u_a = −(x_b − c_b), u_b = x_a − c_a.
            candidates.push(
                x.iter()
                    .map(|p| {
                        let mut u = [0.0; D];
                        u[a] = -(p[b] - c[b]);
                        u[b] = p[a] - c[a];
                        u
                    })
                    .collect(),
            );
        }
    }
    let dot = |u: &[[f64; D]], v: &[[f64; D]]| -> f64 {
        u.iter()
            .zip(v)
            .map(|(p, q)| p.iter().zip(q).map(|(s, t)| s * t).sum::<f64>())
            .sum()
    };
    let mut kept: Vec<Vec<[f64; D]>> = Vec::new();
    for mut u in candidates {
        let before = dot(&u, &u).sqrt();
        for _ in 0..2 {
            for q in &kept {
                let h = dot(q, &u);
                for (ui, qi) in u.iter_mut().zip(q) {
                    for k in 0..D {
                        ui[k] -= h * qi[k];
                    }
                }
            }
        }
        let after = dot(&u, &u).sqrt();
        if after > 1e-8 * before && after > 0.0 {
            for ui in u.iter_mut() {
                for v in ui.iter_mut() {
                    *v /= after;
                }
            }
            kept.push(u);
        }
    }
    let modes = kept.len();
    let mut z = vec![[0.0; D]; n * modes];
    for (m, q) in kept.iter().enumerate() {
        for (li, v) in q.iter().enumerate() {
            z[li * modes + m] = *v;
        }
    }
    (modes, z)
}

impl<const D: usize> RigidDeflation<D> {
    /// The deflation of `a`, whose row i's particle is at `positions[i]`; None without any
    /// group, beyond [`MAX_COLUMNS`], or if E is not numerically positive definite (the
    /// cycle then runs without it).
    pub fn build(a: &impl BlockRows<D>, positions: &[[f64; D]], strength: f64) -> Option<Self> {
        assert_eq!(positions.len(), a.rows(), "one position per block row");
        let rows_of = stiff_groups(a, strength);
        if rows_of.is_empty() {
            return None;
        }
        let mut groups: Vec<Group<D>> = rows_of
            .into_par_iter()
            .map(|rows| {
                let x: Vec<[f64; D]> = rows.iter().map(|&i| positions[i as usize]).collect();
                let (modes, z) = rigid_modes(&x);
                // W = A Z_g: column j of A is row j transposed (A is symmetric).
                let mut slot: HashMap<u32, usize> = HashMap::new();
                let mut reach = Vec::new();
                let mut w: Vec<[f64; D]> = Vec::new();
                for (li, &j) in rows.iter().enumerate() {
                    let j = j as usize;
                    a.for_each_block(j, |i, blk| {
                        let ri = *slot.entry(i).or_insert_with(|| {
                            reach.push(i);
                            w.resize(w.len() + modes, [0.0; D]);
                            reach.len() - 1
                        });
                        for m in 0..modes {
                            let zj = &z[li * modes + m];
                            let out = &mut w[ri * modes + m];
                            for (r, o) in out.iter_mut().enumerate() {
                                *o += (0..D).map(|c| blk[c][r] * zj[c]).sum::<f64>();
                            }
                        }
                    });
                }
                Group {
                    rows,
                    modes,
                    z,
                    reach,
                    w,
                    col: 0,
                }
            })
            .collect();
        let mut k = 0;
        for g in groups.iter_mut() {
            g.col = k;
            k += g.modes;
        }
        if k == 0 || k > MAX_COLUMNS {
            return None;
        }
        // E = Zᵀ W: row (h, b) of Z meets W_g on the rows of h inside g's reach.
        let mut member = vec![(u32::MAX, 0u32); a.rows()];
        for (h, g) in groups.iter().enumerate() {
            for (li, &i) in g.rows.iter().enumerate() {
                member[i as usize] = (h as u32, li as u32);
            }
        }
        let mut e = vec![0.0; k * k];
        for g in &groups {
            for (ri, &i) in g.reach.iter().enumerate() {
                let (h, li) = member[i as usize];
                if h == u32::MAX {
                    continue;
                }
                let hg = &groups[h as usize];
                for a_ in 0..g.modes {
                    let wv = &g.w[ri * g.modes + a_];
                    for b in 0..hg.modes {
                        let zv = &hg.z[li as usize * hg.modes + b];
                        let d: f64 = wv.iter().zip(zv).map(|(p, q)| p * q).sum();
                        e[(hg.col + b) * k + g.col + a_] += d;
                    }
                }
            }
        }
        for r in 0..k {
            for c in 0..r {
                let m = 0.5 * (e[r * k + c] + e[c * k + r]);
                e[r * k + c] = m;
                e[c * k + r] = m;
            }
        }
        let e = Cholesky::factor(e, k).ok()?;
        Some(Self {
            groups,
            e,
            s: Vec::new(),
            v: Vec::new(),
            t: Vec::new(),
        })
    }

    /// Groups (inclusions found) and deflation columns.
    pub fn size(&self) -> (usize, usize) {
        (self.groups.len(), self.e.size())
    }

    /// z = B r with B = Q + (I − QA) M (I − AQ), `inner(t, y)` computing y = M t.
    pub fn apply(&mut self, r: &[f64], z: &mut [f64], inner: impl FnOnce(&[f64], &mut [f64])) {
        let k = self.e.size();
        let Self { groups, e, s, v, t } = self;
        s.clear();
        s.resize(k, 0.0);
        for g in groups.iter() {
            for (li, &i) in g.rows.iter().enumerate() {
                let ri = &r[i as usize * D..i as usize * D + D];
                for m in 0..g.modes {
                    let zv = &g.z[li * g.modes + m];
                    s[g.col + m] += zv.iter().zip(ri).map(|(p, q)| p * q).sum::<f64>();
                }
            }
        }
        e.solve_in_place(s);
        // t = r − A Q r = r − W s.
        t.clear();
        t.extend_from_slice(r);
        for g in groups.iter() {
            for (ri, &i) in g.reach.iter().enumerate() {
                let ti = &mut t[i as usize * D..i as usize * D + D];
                for m in 0..g.modes {
                    let sm = s[g.col + m];
                    for (o, w) in ti.iter_mut().zip(&g.w[ri * g.modes + m]) {
                        *o -= w * sm;
                    }
                }
            }
        }
        inner(t, z);
        // z ← z − Q A z + Q r = z + Z (E⁻¹Zᵀr − E⁻¹Wᵀz).
        v.clear();
        v.resize(k, 0.0);
        for g in groups.iter() {
            for (ri, &i) in g.reach.iter().enumerate() {
                let zi = &z[i as usize * D..i as usize * D + D];
                for m in 0..g.modes {
                    let w = &g.w[ri * g.modes + m];
                    v[g.col + m] += w.iter().zip(zi).map(|(p, q)| p * q).sum::<f64>();
                }
            }
        }
        e.solve_in_place(v);
        for g in groups.iter() {
            for (li, &i) in g.rows.iter().enumerate() {
                let zi = &mut z[i as usize * D..i as usize * D + D];
                for m in 0..g.modes {
                    let c = s[g.col + m] - v[g.col + m];
                    for (o, zv) in zi.iter_mut().zip(&g.z[li * g.modes + m]) {
                        *o += zv * c;
                    }
                }
            }
        }
    }

    /// Heap bytes of the groups, E's factor and the scratch.
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        let groups: usize = self
            .groups
            .iter()
            .map(|g| b(&g.rows) + b(&g.z) + b(&g.reach) + b(&g.w))
            .sum();
        b(&self.groups) + groups + self.e.heap_bytes() + b(&self.s) + b(&self.v) + b(&self.t)
    }
}
