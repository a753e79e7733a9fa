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
//! diagonal block on, is one patch of [`PatchSmoother`], factored at the hierarchy's build
//! and kept through its reuses while it still converges for the current A
//! (`keep_inclusion_factors`, `super::hierarchy::KEPT_BLOCKS_LIMIT`), and the level's
//! smoother is the point smoother followed by these solves (the adjoint order after the
//! coarse correction, `super::hierarchy::LevelSmoother::Blocks`). The blocks are a
//! block Jacobi step over disjoint blocks (damped by ω = 1/λ_max(M⁻¹A) as the patches are):
//! symmetric positive definite, and the cycle stays SPD. A block whose sparse factor cannot
//! be made for lack of resources (faer out of memory, index overflow) is left out and the
//! run warns once ([`PatchSmoother::from_patches`] says why that and not exit 3).

use super::params::MultigridParams;
use super::patch::PatchSmoother;
use super::rigid::{frobenius, median_diagonal, stiff_groups};
use crate::linalg::dense::NotPositiveDefinite;
use crate::linalg::BlockRows;
use rayon::prelude::*;
use std::collections::HashMap;

/// Beyond this many rows in one group its dense factor (~(3·rows)²/2 single-precision
/// entries, ~(3·rows)³/6 flops) would cost more than it saves: the most that
/// `inclusion_dense_rows` may ask a dense factor for, and the largest run of
/// `inclusion_split_rows` ([`split_group`]; measured: cutting an inclusion costs most of what
/// its block gains, docs/solver.md). Larger groups get a sparse factor.
pub const MAX_BLOCK_ROWS: usize = 2500;

/// Beyond this many rows in one group even its sparse factor is not attempted: such a group
/// gets no block (and the run warns, [`oversized_groups`]). Why a limit at all: the sparse
/// factor of a 3D block grows as ~rows^{4/3} in memory and ~rows² in time; extrapolated
/// from the l = 0.02 inclusions (up to ~3,600 rows, ~120 MB each by the peak RSS, ~2 s of
/// CPU each by the setup time), a group of this size (the l = 0.01 ones, ~8× those) would
/// hold ~2 GB and take minutes (not measured).
pub const MAX_SPARSE_BLOCK_ROWS: usize = 30_000;

/// The block smoother of the stiff groups of `a` (None: A has none). `omega`: a kept
/// damping (None: estimated by power iteration, as the patch smoother's).
pub fn build<const D: usize>(
    a: &impl BlockRows<D>,
    params: &MultigridParams,
    omega: Option<f64>,
) -> Result<Option<PatchSmoother>, NotPositiveDefinite> {
    let grown = grown_groups(a, params);
    let mut start = vec![0usize];
    let mut rows = Vec::new();
    for g in &grown {
        let runs = match params.inclusion_split_rows {
            0 if g.len() > MAX_SPARSE_BLOCK_ROWS => continue,
            0 => vec![g.as_slice()],
            limit => split_group(g, limit),
        };
        for run in runs {
            rows.extend_from_slice(run);
            start.push(rows.len());
        }
    }
    if rows.is_empty() {
        return Ok(None);
    }
    PatchSmoother::from_patches(
        a,
        start,
        rows,
        omega,
        params.spectral_iterations,
        params.inclusion_dense_rows,
    )
    .map(Some)
}

/// The stiff groups of `a` with their rims: the candidate blocks.
pub fn grown_groups<const D: usize>(
    a: &impl BlockRows<D>,
    params: &MultigridParams,
) -> Vec<Vec<u32>> {
    let groups = stiff_groups(a, params.rigid_strength);
    if groups.is_empty() {
        return Vec::new();
    }
    let tau = params.inclusion_rim_strength * median_diagonal(a);
    with_rims(a, &groups, tau)
}

/// The row counts of the groups over [`MAX_SPARSE_BLOCK_ROWS`], which [`build`] leaves
/// without a block (the point smoother and the deflation alone then, at 4× the iterations
/// per step at l = 0.02): what the run warns about, so that a refined case does not lose
/// the blocks silently.
pub fn oversized_groups<const D: usize>(
    a: &impl BlockRows<D>,
    params: &MultigridParams,
) -> Vec<usize> {
    if params.inclusion_split_rows > 0 {
        // Split groups all get blocks.
        return Vec::new();
    }
    grown_groups(a, params)
        .iter()
        .map(Vec::len)
        .filter(|&n| n > MAX_SPARSE_BLOCK_ROWS)
        .collect()
}

/// A group (rows increasing) cut into the fewest contiguous runs of at most `limit` rows,
/// of sizes differing by at most one. Why contiguous runs: the rows are numbered in the
/// background cells' order, so a run of a group's sorted rows is a compact slab of the
/// inclusion, and the cuts between runs are few faces, not a scatter.
pub fn split_group(group: &[u32], limit: usize) -> Vec<&[u32]> {
    assert!(limit > 0, "a block holds at least one row");
    let pieces = group.len().div_ceil(limit).max(1);
    let (base, extra) = (group.len() / pieces, group.len() % pieces);
    let mut out = Vec::with_capacity(pieces);
    let mut at = 0;
    for k in 0..pieces {
        let len = base + usize::from(k < extra);
        out.push(&group[at..at + len]);
        at += len;
    }
    out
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
fn with_rims<const D: usize>(
    a: &impl BlockRows<D>,
    groups: &[Vec<u32>],
    tau: f64,
) -> Vec<Vec<u32>> {
    let mut member = vec![u32::MAX; a.rows()];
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
                a.for_each_block(i, |j, b| {
                    let f = frobenius(b);
                    if member[j as usize] == u32::MAX && f >= tau {
                        let e = best.entry(j).or_insert(f);
                        *e = e.max(f);
                    }
                });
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
