//! Exact solves of the near-rigid inclusions' blocks on the particle level
//! (`[multigrid] inclusion_blocks`, issue 14, 3D).
//!
//! Why: with the inclusions' rigid modes deflated (`super::rigid`), what the point smoother
//! leaves in 3D is error inside and at the rim of each inclusion, where the inclusion's
//! viscosities (10³× the matrix's) couple the rows 10–100× more strongly than one median
//! diagonal (docs/solver.md, "Material contrast in 3D"). The 3D vertex patches remove it
//! but hold ~1,000 unknowns each everywhere; here only the inclusions get a block: each stiff
//! group of [`super::rigid::stiff_groups`] (an inclusion and the rim its bulk viscosity
//! reaches), grown by the rows linked to it from `inclusion_rim_strength` × the median
//! diagonal block on, is one patch of [`PatchSmoother`], factored once per build, and the level's
//! smoother is the point smoother followed by these solves (the adjoint order after the
//! coarse correction, `super::hierarchy::LevelSmoother::Blocks`). The blocks are a
//! block Jacobi step over disjoint blocks (damped by ω = 1/λ_max(M⁻¹A) as the patches are):
//! symmetric positive definite, and the cycle stays SPD.

use super::params::MultigridParams;
use super::patch::PatchSmoother;
use super::rigid::{frobenius, median_diagonal, stiff_groups};
use crate::linalg::block_csr::BlockCsr;
use crate::linalg::dense::NotPositiveDefinite;
use rayon::prelude::*;
use std::collections::HashMap;

/// Beyond this many rows in one group its dense factor (~(3·rows)²/2 single-precision
/// entries) would cost more than it saves: such a group gets no block.
pub const MAX_BLOCK_ROWS: usize = 2500;

/// The block smoother of the stiff groups of `a` (None: A has none). `omega`: a kept
/// damping (None: estimated by power iteration, as the patch smoother's).
pub fn build<const D: usize>(
    a: &BlockCsr<D>,
    params: &MultigridParams,
    omega: Option<f64>,
) -> Result<Option<PatchSmoother>, NotPositiveDefinite> {
    let groups = stiff_groups(a, params.rigid_strength);
    if groups.is_empty() {
        return Ok(None);
    }
    let tau = params.inclusion_rim_strength * median_diagonal(a);
    let grown = with_rims(a, &groups, tau);
    let mut start = vec![0usize];
    let mut rows = Vec::new();
    for g in grown.iter().filter(|g| g.len() <= MAX_BLOCK_ROWS) {
        rows.extend_from_slice(g);
        start.push(rows.len());
    }
    if rows.is_empty() {
        return Ok(None);
    }
    PatchSmoother::from_patches(a, start, rows, omega, params.spectral_iterations).map(Some)
}

/// Each group (rows increasing) with the rows outside every group that are linked to one of
/// its rows by a block of Frobenius norm ≥ `tau`; a row linked to several groups joins the one
/// of its strongest link (ties: the first group), so the blocks stay disjoint. Why a second,
/// lower threshold: the matrix particles the inclusion's bulk viscosity reaches only at the
/// edge of its kernel are coupled to it below a stiff link (which must stay high, or
/// neighbouring inclusions merge into one group and lose their own rigid modes) but far above
/// the matrix's own couplings; left out of the block, they keep the error at the rim (the
/// small test case: 211 iterations with the stiff groups alone, 48 with their rims). Why
/// disjoint: a block Jacobi step over disjoint blocks is the plainest SPD smoother; where
/// two rims touch, A still couples them, and ω (from λ_max) falls below 1 (0.45 at l = 0.04).
fn with_rims<const D: usize>(a: &BlockCsr<D>, groups: &[Vec<u32>], tau: f64) -> Vec<Vec<u32>> {
    let mut member = vec![u32::MAX; a.n];
    for (h, g) in groups.iter().enumerate() {
        for &i in g {
            member[i as usize] = h as u32;
        }
    }
    // Each rim row's strongest link to a group, found per group in parallel, merged in
    // group order (the same blocks whatever the thread count).
    let links: Vec<Vec<(u32, f64)>> = groups
        .par_iter()
        .map(|g| {
            let mut best: HashMap<u32, f64> = HashMap::new();
            for &i in g {
                let i = i as usize;
                for k in a.row_ptr[i]..a.row_ptr[i + 1] {
                    let j = a.col[k];
                    let f = frobenius(&a.val[k]);
                    if member[j as usize] == u32::MAX && f >= tau {
                        let e = best.entry(j).or_insert(f);
                        *e = e.max(f);
                    }
                }
            }
            let mut v: Vec<(u32, f64)> = best.into_iter().collect();
            v.sort_unstable_by_key(|p| p.0);
            v
        })
        .collect();
    let mut owner: HashMap<u32, (f64, usize)> = HashMap::new();
    for (h, v) in links.iter().enumerate() {
        for &(j, f) in v {
            let e = owner.entry(j).or_insert((f, h));
            if f > e.0 {
                *e = (f, h);
            }
        }
    }
    let mut out: Vec<Vec<u32>> = groups.to_vec();
    for (j, (_, h)) in owner {
        out[h].push(j);
    }
    for g in out.iter_mut() {
        g.sort_unstable();
    }
    out
}
