//! Exact solves of the near-rigid inclusions' blocks on the particle level
//! (`[multigrid] inclusion_blocks`, issue 14, 3D).
//!
//! Why: with the inclusions' rigid modes deflated (`super::rigid`), what the point smoother
//! leaves in 3D is error inside and at the rim of each inclusion, where the inclusion's
//! viscosities (10³× the matrix's) couple the rows 10–100× more strongly than one median
//! diagonal (docs/solver.md, "Material contrast in 3D"). The 3D vertex patches remove it
//! but hold ~1,000 unknowns each everywhere; here only the inclusions get a block: each stiff
//! group of [`super::rigid::stiff_groups`] (an inclusion and the rim its bulk viscosity
//! reaches) is one patch of [`PatchSmoother`], factored once per build, and the level's
//! smoother is the point smoother followed by these solves (the adjoint order after the
//! coarse correction, `super::hierarchy::LevelSmoother::Blocks`). The groups are disjoint,
//! so the blocks are a block Jacobi step (damped by ω = 1/λ_max(M⁻¹A) as the patches are):
//! symmetric positive definite, and the cycle stays SPD.

use super::params::MultigridParams;
use super::patch::PatchSmoother;
use super::rigid::stiff_groups;
use crate::linalg::block_csr::BlockCsr;
use crate::linalg::dense::NotPositiveDefinite;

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
    let mut start = vec![0usize];
    let mut rows = Vec::new();
    for g in groups.iter().filter(|g| g.len() <= MAX_BLOCK_ROWS) {
        rows.extend_from_slice(g);
        start.push(rows.len());
    }
    if rows.is_empty() {
        return Ok(None);
    }
    PatchSmoother::from_patches(a, start, rows, omega, params.spectral_iterations).map(Some)
}
