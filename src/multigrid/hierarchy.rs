//! Building the bucket hierarchy every time step: aggregation by cells, the (optionally
//! smoothed) prolongators, Galerkin coarse operators and the coarsest Cholesky factor.
//! Every part is O(N): one pass over the rows to aggregate, sparse products whose rows
//! have a bounded number of blocks.

use super::affine::{self, AffineModes};
use super::fine_level::{dense_of_operator, CoarseOperatorSource, FineLevel};
use super::inclusion_blocks;
use super::params::{CoarseModes, MultigridParams};
use super::patch::{PatchSmoother, PatchWork};
use super::rigid::RigidDeflation;
use super::smoother::{Smoother, SmootherWork, Spectrum};
use crate::linalg::block_csr::BlockCsr;
use crate::linalg::block_ops::{galerkin, multiply_rows, transpose, transpose_into};
use crate::linalg::dense::{Cholesky, NotPositiveDefinite};
use crate::linalg::sym_csr::SymmetricBlockCsr;
use crate::linalg::{BlockRows, ForPreconditioner, LinearOperator};
use std::fmt;

/// One level k < L: its transfer from level k + 1 and its smoother.
#[derive(Debug, Clone)]
pub struct Level<const D: usize> {
    /// Prolongation from level k + 1 to level k (rows n_k, columns n_{k+1}).
    pub p: BlockCsr<D>,
    /// Restriction Pᵀ.
    pub pt: BlockCsr<D>,
    pub smoother: LevelSmoother,
}

/// The relaxation of one level.
#[derive(Debug, Clone)]
pub enum LevelSmoother {
    Point(Smoother),
    Patch(PatchSmoother),
    /// The point smoother and exact solves of the inclusions' blocks
    /// (`inclusion_blocks`, [`super::inclusion_blocks`]).
    Blocks(Smoother, PatchSmoother),
}

impl LevelSmoother {
    /// Improves x for A x = b (symmetric: the same call before and after the coarse
    /// correction).
    pub fn apply<const D: usize>(
        &self,
        a: &dyn LinearOperator,
        b: &[f64],
        x: &mut [f64],
        x_is_zero: bool,
        w: &mut LevelWork,
    ) {
        match self {
            LevelSmoother::Point(s) => s.apply(a, b, x, x_is_zero, &mut w.smoother),
            LevelSmoother::Patch(s) => s.apply::<D>(a, b, x, x_is_zero, &mut w.patch),
            // The cycle pre-smooths from x = 0 and post-smooths from a nonzero x: point
            // then blocks before, blocks then point after (the adjoint order), so the
            // cycle stays symmetric.
            LevelSmoother::Blocks(s, blocks) => {
                if x_is_zero {
                    s.apply(a, b, x, true, &mut w.smoother);
                    blocks.apply::<D>(a, b, x, false, &mut w.patch);
                } else {
                    blocks.apply::<D>(a, b, x, false, &mut w.patch);
                    s.apply(a, b, x, false, &mut w.smoother);
                }
            }
        }
    }

    fn describe(&self) -> String {
        match self {
            LevelSmoother::Point(s) => format!("rho(D^-1 A) = {:.2}", s.rho),
            LevelSmoother::Patch(s) => {
                format!("{} patches, omega = {:.3}", s.patch_count(), s.omega)
            }
            LevelSmoother::Blocks(s, blocks) => format!(
                "rho(D^-1 A) = {:.2} + {} inclusion blocks ({} rows, {} sparse{}), omega = {:.3}",
                s.rho,
                blocks.patch_count(),
                blocks.row_count(),
                blocks.sparse_count(),
                match blocks.unfactored.len() {
                    0 => String::new(),
                    k => format!(", {k} left unfactored"),
                },
                blocks.omega
            ),
        }
    }
}

/// The largest ω λ_max(M⁻¹A) at which a kept hierarchy keeps the inclusions' block factors
/// of its build for the current A (`keep_inclusion_factors`): below 2 the block step still
/// reduces the A-norm of the error; 1.5 leaves room for the power iteration's estimate being
/// a lower bound and keeps the step close to the freshly damped one (ω λ_max = 1).
pub const KEPT_BLOCKS_LIMIT: f64 = 1.5;

/// The fine level's point smoother, with the inclusions' blocks when `inclusion_blocks` is
/// on and A has any ([`super::inclusion_blocks`]); `omega`: the blocks' damping of an earlier
/// build (None: estimated).
fn point_or_blocks<const D: usize>(
    a: &impl BlockRows<D>,
    params: &MultigridParams,
    spectrum: &Spectrum,
    omega: Option<f64>,
) -> Result<LevelSmoother, NotPositiveDefinite> {
    let point = Smoother::new(a, params, spectrum);
    if !params.inclusion_blocks {
        return Ok(LevelSmoother::Point(point));
    }
    Ok(match inclusion_blocks::build(a, params, omega)? {
        Some(blocks) => LevelSmoother::Blocks(point, blocks),
        None => LevelSmoother::Point(point),
    })
}

/// Work vectors of a level, reused across cycles and steps.
#[derive(Debug, Clone, Default)]
pub struct LevelWork {
    pub r: Vec<f64>,
    pub bc: Vec<f64>,
    pub xc: Vec<f64>,
    pub rc: Vec<f64>,
    pub ec: Vec<f64>,
    pub smoother: SmootherWork,
    pub patch: PatchWork,
}

/// The hierarchy for one matrix.
#[derive(Debug, Clone)]
pub struct Multigrid<const D: usize> {
    pub params: MultigridParams,
    /// Levels 0..L−1 (level 0 is the fine matrix, not stored here).
    pub levels: Vec<Level<D>>,
    /// Operators of levels 1..=L (index k − 1), as upper block triangles: what the cycle
    /// multiplies with (the products are ~1.6× faster, see [`SymmetricBlockCsr`]). The
    /// full block CSR the build forms them from is not kept (0.09 GB of the 3D inclusions
    /// at l = 0.02; [`Self::coarse_operator`] expands one).
    pub ops_upper: Vec<SymmetricBlockCsr<D>>,
    /// Dense factor of the coarsest operator (level L; the fine matrix if L = 0).
    pub coarse: Cholesky,
    pub work: Vec<LevelWork>,
    /// Block rows and blocks of every level, 0..=L.
    pub sizes: Vec<(usize, usize)>,
    /// The rigid-body deflation of the fine level's near-rigid inclusions
    /// (`rigid_deflation`), applied around the cycle ([`super::rigid`]); None: plain cycle.
    pub deflation: Option<RigidDeflation<D>>,
    /// What the last [`Self::refresh_fine_level_at`] did with the inclusions' block
    /// factors: Some(true) kept the build's, Some(false) refactored them; None: no refresh
    /// yet, or the level has no inclusions' blocks.
    pub kept_inclusion_factors: Option<bool>,
}

/// Groups nodes by their cell coordinates shifted right by `shift` bits (0: same cell,
/// 1: 2^d cells merge). Returns the aggregate of each node and the coordinates of each
/// aggregate, aggregates numbered in increasing order of their linear key.
pub fn aggregate<const D: usize>(cells: &[[u32; D]], shift: u32) -> (Vec<u32>, Vec<[u32; D]>) {
    let keys: Vec<[u32; D]> = cells
        .iter()
        .map(|c| std::array::from_fn(|k| c[k] >> shift))
        .collect();
    // Order by the highest axis first, then lower ones (matches the grid's linear index).
    let order_key = |c: &[u32; D]| -> [u32; D] { std::array::from_fn(|k| c[D - 1 - k]) };
    let mut order: Vec<u32> = (0..cells.len() as u32).collect();
    order.sort_by_key(|&i| (order_key(&keys[i as usize]), i));
    let mut agg = vec![0u32; cells.len()];
    let mut coarse: Vec<[u32; D]> = Vec::new();
    for &i in &order {
        let key = keys[i as usize];
        if coarse.last() != Some(&key) {
            coarse.push(key);
        }
        agg[i as usize] = (coarse.len() - 1) as u32;
    }
    (agg, coarse)
}

/// Piecewise-constant prolongation: row i holds the identity block in column agg[i].
pub fn piecewise_constant<const D: usize>(agg: &[u32], n_coarse: usize) -> BlockCsr<D> {
    let eye = identity_block::<D>();
    BlockCsr {
        n: agg.len(),
        ncols: n_coarse,
        row_ptr: (0..=agg.len()).collect(),
        col: agg.to_vec(),
        val: vec![eye; agg.len()],
    }
}

/// P = (I − ω D⁻¹ A) P₀ with ω = 4 / (3 ρ(D⁻¹A)): one damped-Jacobi step applied to the
/// aggregation, so coarse basis functions are smooth instead of piecewise constant.
pub fn smooth_prolongator<const D: usize>(
    a: &impl BlockRows<D>,
    p0: &BlockCsr<D>,
    spectrum: &Spectrum,
) -> BlockCsr<D> {
    let inv = &spectrum.inv_diag;
    let omega = 4.0 / (3.0 * spectrum.rho);
    let mut ap = multiply_rows(a, p0);
    for i in 0..ap.n {
        for k in ap.row_ptr[i]..ap.row_ptr[i + 1] {
            for r in 0..D {
                let s = -omega * inv[i * D + r];
                for c in 0..D {
                    ap.val[k][r][c] *= s;
                }
            }
            // + P₀: the identity block in the row's aggregate column.
            if ap.col[k] == p0.col[i] {
                for r in 0..D {
                    ap.val[k][r][r] += 1.0;
                }
            }
        }
    }
    ap
}

/// out = the rows of `p` taken in the order `src_row` (row i of out is row src_row[i]).
fn permute_rows_into<const D: usize>(p: &BlockCsr<D>, src_row: &[u32], out: &mut BlockCsr<D>) {
    out.n = src_row.len();
    out.ncols = p.ncols;
    out.row_ptr.clear();
    out.col.clear();
    out.val.clear();
    out.row_ptr.push(0);
    for &s in src_row {
        let (lo, hi) = (p.row_ptr[s as usize], p.row_ptr[s as usize + 1]);
        out.col.extend_from_slice(&p.col[lo..hi]);
        out.val.extend_from_slice(&p.val[lo..hi]);
        out.row_ptr.push(out.col.len());
    }
}

fn dense<const D: usize>(a: &impl BlockRows<D>) -> Vec<f64> {
    let n = a.scalar_rows();
    let mut m = vec![0.0; n * n];
    for i in 0..a.rows() {
        a.for_each_block(i, |j, b| {
            let j = j as usize;
            for r in 0..D {
                for c in 0..D {
                    m[(i * D + r) * n + j * D + c] = b[r][c];
                }
            }
        });
    }
    m
}

fn identity_block<const D: usize>() -> [[f64; D]; D] {
    std::array::from_fn(|r| std::array::from_fn(|c| if r == c { 1.0 } else { 0.0 }))
}

/// The point smoother of a fine level known by its products and diagonal only. Its spectrum
/// is that of the operator the cycle smooths with (the fine operator's copy for
/// preconditioners, [`ForPreconditioner`]).
fn fine_smoother<const D: usize>(fine: FineLevel<'_, D>, params: &MultigridParams) -> Smoother {
    let mut diag = Vec::new();
    fine.diagonal(&mut diag);
    let op = ForPreconditioner(fine.operator);
    let spectrum = Spectrum::from_diagonal(&diag, &op, params.spectral_iterations);
    Smoother::from_spectrum(params, &spectrum)
}

/// A hierarchy being built: the levels so far and the cells of the current coarsest nodes.
struct Coarsening<const D: usize> {
    levels: Vec<Level<D>>,
    ops: Vec<BlockCsr<D>>,
    sizes: Vec<(usize, usize)>,
    node_cells: Vec<[u32; D]>,
    /// The affine coarse modes of the current coarsest nodes (`coarse_modes = "affine"`);
    /// None: piecewise-constant transfers.
    affine: Option<AffineModes<D>>,
}

impl<const D: usize> Coarsening<D> {
    fn push(&mut self, level: Level<D>, coarse: BlockCsr<D>, coarse_cells: Vec<[u32; D]>) {
        self.sizes.push((coarse.n, coarse.block_count()));
        self.levels.push(level);
        self.ops.push(coarse);
        self.node_cells = coarse_cells;
    }

    /// The tentative prolongator of aggregation `agg` and the cells of its coarse nodes:
    /// piecewise constant, or 1 + d affine nodes per aggregate (`affine` then moves on to
    /// the coarse level's modes).
    fn tentative(
        affine: &mut Option<AffineModes<D>>,
        agg: &[u32],
        coarse_cells: Vec<[u32; D]>,
    ) -> (BlockCsr<D>, Vec<[u32; D]>) {
        match affine.as_mut() {
            Some(modes) => modes.tentative(agg, &coarse_cells),
            None => (
                piecewise_constant::<D>(agg, coarse_cells.len()),
                coarse_cells,
            ),
        }
    }

    /// P = (I − ωD⁻¹A) P₀ for the kind of P₀ this hierarchy uses.
    fn smooth(&self, a: &impl BlockRows<D>, p0: &BlockCsr<D>, spectrum: &Spectrum) -> BlockCsr<D> {
        match self.affine {
            Some(_) => affine::smooth_prolongator(a, p0, spectrum),
            None => smooth_prolongator(a, p0, spectrum),
        }
    }

    /// The block rows of a coarse level at or below which it is solved directly:
    /// `coarsest_size` counts aggregates, and an affine level has 1 + D nodes (block rows)
    /// per aggregate. Why not block rows: with affine modes the last coarsening (~64
    /// aggregates into ~20) gave the worst coarse correction of the hierarchy, and the level
    /// above it is nearly dense (44–100 % of its blocks nonzero at l = 0.04–0.01 in
    /// `cases/inclusions_2d.toml`), so smoothing it cost several dense products per visit
    /// where the direct solve costs about one; stopping there saved 17–43 % of the
    /// iterations on dumped systems and 23–28 % of a step's CPU time (docs/solver.md,
    /// "Material contrast in 2D: time per step (session 16)"). Constant modes: one node per
    /// aggregate, unchanged.
    fn direct_rows(&self, params: &MultigridParams) -> usize {
        match self.affine {
            Some(_) => params.coarsest_size.saturating_mul(AffineModes::<D>::MODES),
            None => params.coarsest_size,
        }
    }

    /// The dense factor of the coarsest coarse level (`a`: its n × n matrix): packed for the
    /// AVX2 solves on an affine hierarchy, whose coarsest level is up to (1 + D) times the
    /// rows of a constant one ([`Self::direct_rows`]), so its solve was 8 % of a step; the
    /// row-major factor otherwise, which keeps the constant hierarchies (the dam breaks)
    /// to the bit ([`Cholesky::factor_packed`]).
    fn factor_coarsest(&self, a: Vec<f64>, n: usize) -> Result<Cholesky, NotPositiveDefinite> {
        match self.affine {
            Some(_) => Cholesky::factor_packed(a, n),
            None => Cholesky::factor(a, n),
        }
    }

    /// Levels 2, 3, …: 2^d cells merge, from the last coarse operator, until a level is
    /// small enough for the direct solve ([`Self::direct_rows`]).
    fn coarsen(&mut self, params: &MultigridParams) {
        loop {
            let current = self.ops.last().expect("level 1 is built");
            let k = self.levels.len();
            if current.n <= self.direct_rows(params) || k >= params.max_levels {
                break;
            }
            let (agg, coarse_cells) = aggregate(&self.node_cells, 1);
            let (p0, coarse_cells) = Self::tentative(&mut self.affine, &agg, coarse_cells);
            if coarse_cells.len() >= current.n {
                break;
            }
            let spectrum = Spectrum::of(current, params.spectral_iterations);
            let p = if params.smooths_transfer(k) {
                self.smooth(current, &p0, &spectrum)
            } else {
                p0
            };
            let pt = transpose(&p);
            let coarse = galerkin(&pt, current, &p);
            let smoother = LevelSmoother::Point(Smoother::new(current, params, &spectrum));
            self.push(Level { p, pt, smoother }, coarse, coarse_cells);
        }
    }

    fn finish(self, coarse: Cholesky, params: &MultigridParams) -> Multigrid<D> {
        let work = vec![LevelWork::default(); self.levels.len()];
        // Each full operator is dropped as soon as its triangle is made.
        let ops_upper = (self.ops.into_iter())
            .map(|a| SymmetricBlockCsr::new(&a))
            .collect();
        Multigrid {
            params: params.clone(),
            levels: self.levels,
            ops_upper,
            coarse,
            work,
            sizes: self.sizes,
            deflation: None,
            kept_inclusion_factors: None,
        }
    }
}

impl<const D: usize> Multigrid<D> {
    /// Builds the hierarchy of `a`, whose row i lies in background cell `cells[i]`.
    pub fn build(
        a: &BlockCsr<D>,
        cells: &[[u32; D]],
        params: &MultigridParams,
    ) -> Result<Self, NotPositiveDefinite> {
        Self::build_with_fine_operator(a, a, cells, params)
    }

    /// The same, with the fine level's spectral estimate multiplying by `fine`, an operator
    /// equal to `a` in a faster storage (the upper triangle the iterations use).
    pub fn build_with_fine_operator(
        a: &impl BlockRows<D>,
        fine: &dyn LinearOperator,
        cells: &[[u32; D]],
        params: &MultigridParams,
    ) -> Result<Self, NotPositiveDefinite> {
        Self::build_at_positions(a, fine, cells, None, params)
    }

    /// The same, with the position of every row (what `coarse_modes = "affine"` needs; with
    /// None the coarse modes are constant).
    pub fn build_at_positions(
        a: &impl BlockRows<D>,
        fine: &dyn LinearOperator,
        cells: &[[u32; D]],
        positions: Option<&[[f64; D]]>,
        params: &MultigridParams,
    ) -> Result<Self, NotPositiveDefinite> {
        let mut h = Coarsening {
            levels: Vec::new(),
            ops: Vec::new(),
            sizes: vec![(a.rows(), a.full_block_count())],
            node_cells: cells.to_vec(),
            affine: match (params.coarse_modes, positions) {
                (CoarseModes::Affine, Some(x)) => Some(AffineModes::on_particles(x)),
                _ => None,
            },
        };
        // Level 0 → 1 groups particles by cell.
        let (agg, coarse_cells) = aggregate(cells, 0);
        let (p0, coarse_cells) = Coarsening::tentative(&mut h.affine, &agg, coarse_cells);
        if a.rows() > params.coarsest_size && params.max_levels > 0 && coarse_cells.len() < a.rows()
        {
            let spectrum = Spectrum::with_operator(a, fine, params.spectral_iterations);
            let p = if params.smooths_transfer(0) {
                h.smooth(a, &p0, &spectrum)
            } else {
                p0
            };
            let pt = transpose(&p);
            let coarse = galerkin(&pt, a, &p);
            let smoother = if params.patch_smoother {
                LevelSmoother::Patch(PatchSmoother::new(
                    a,
                    cells,
                    params.patch_damping,
                    params.spectral_iterations,
                )?)
            } else {
                point_or_blocks(a, params, &spectrum, None)?
            };
            h.push(Level { p, pt, smoother }, coarse, coarse_cells);
            h.coarsen(params);
        }
        let coarse = match h.ops.last() {
            Some(c) => h.factor_coarsest(dense(c), c.scalar_rows())?,
            None => Cholesky::factor(dense(a), a.scalar_rows())?,
        };
        let mut mg = h.finish(coarse, params);
        mg.refresh_deflation(a, positions);
        Ok(mg)
    }

    /// Rebuilds the rigid-body deflation for `a` (rows at `positions`) if the parameters ask
    /// for it: every solve, as the particles move and are re-sorted (it costs one pass over
    /// the stiff rows of A, far less than the hierarchy). Without positions: none.
    pub fn refresh_deflation(&mut self, a: &impl BlockRows<D>, positions: Option<&[[f64; D]]>) {
        // The old one goes first: the new one does not read it, and both alive were the
        // peak of a reuse step (0.03 GB at l = 0.02).
        self.deflation = None;
        self.deflation = match (self.params.rigid_deflation, positions) {
            (true, Some(x)) => RigidDeflation::build(a, x, self.params.rigid_strength),
            _ => None,
        };
    }

    /// Builds the hierarchy without the fine matrix: from its products and block diagonal
    /// (`fine`), the cell of each row, and the first coarse operator A₁ = P₀ᵀ A P₀ formed
    /// by `source` for the piecewise-constant P₀ of the cells (the first transfer is not
    /// smoothed: that would need A P₀). Level 1 onwards is built as by [`Self::build`] from
    /// A₁, so with the same A₁ the hierarchy is that of `build` with
    /// `smooth_fine_transfer = false`.
    ///
    /// Panics if `params` need the fine matrix ([`MultigridParams::fine_matrix_free`] says
    /// why): callers refuse such parameters when they read them.
    pub fn build_matrix_free(
        fine: FineLevel<'_, D>,
        cells: &[[u32; D]],
        source: &mut dyn CoarseOperatorSource<D>,
        params: &MultigridParams,
    ) -> Result<Self, NotPositiveDefinite> {
        if let Err(why) = params.fine_matrix_free() {
            panic!("a matrix-free fine level cannot be built: {why}");
        }
        let n = fine.rows();
        assert_eq!(cells.len(), n, "one cell per fine row");
        // The fine level's blocks are not known here: 0 (printed as such).
        let mut h = Coarsening {
            levels: Vec::new(),
            ops: Vec::new(),
            sizes: vec![(n, 0)],
            node_cells: cells.to_vec(),
            affine: None,
        };
        let (agg, coarse_cells) = aggregate(cells, 0);
        if n > params.coarsest_size && params.max_levels > 0 && coarse_cells.len() < n {
            let a1 = source.coarse_operator(&agg, coarse_cells.len());
            assert_eq!(a1.n, coarse_cells.len(), "A1 has one row per aggregate");
            let p = piecewise_constant::<D>(&agg, coarse_cells.len());
            let pt = transpose(&p);
            let smoother = LevelSmoother::Point(fine_smoother(fine, params));
            h.push(Level { p, pt, smoother }, a1, coarse_cells);
            h.coarsen(params);
        }
        let coarse = match h.ops.last() {
            Some(c) => Cholesky::factor(dense(c), c.scalar_rows())?,
            None => Cholesky::factor(dense_of_operator(fine.operator), fine.operator.size())?,
        };
        Ok(h.finish(coarse, params))
    }

    /// The operator of level k + 1 as a full block CSR, expanded from its triangle (the
    /// lower blocks the transposes of the upper ones): for inspection and tests.
    pub fn coarse_operator(&self, k: usize) -> BlockCsr<D> {
        crate::linalg::sym_rows::expand_upper(&self.ops_upper[k])
    }

    /// Reuses this hierarchy, built for an earlier matrix, for `a`: the fine rows are the
    /// same particles in another order (`build_row[i]` is the row that current row i had
    /// when `built_p` — the level-0 prolongator as built — was formed). Level 0's
    /// prolongator and restriction are re-indexed and its smoother is rebuilt from `a`;
    /// the coarse operators, their smoothers and the coarsest factor are kept. The cycle
    /// stays symmetric positive definite: its smoothing uses the current A, and any SPD
    /// coarse operator gives an SPD coarse correction (it is only less accurate than the
    /// Galerkin product of the current A).
    pub fn refresh_fine_level(
        &mut self,
        a: &impl BlockRows<D>,
        fine: &dyn LinearOperator,
        cells: &[[u32; D]],
        built_p: &BlockCsr<D>,
        build_row: &[u32],
    ) -> Result<(), NotPositiveDefinite> {
        self.refresh_fine_level_at(a, fine, cells, None, built_p, build_row)
    }

    /// [`Self::refresh_fine_level`] with the rows' positions, from which the rigid-body
    /// deflation (`rigid_deflation`) is rebuilt.
    pub fn refresh_fine_level_at(
        &mut self,
        a: &impl BlockRows<D>,
        fine: &dyn LinearOperator,
        cells: &[[u32; D]],
        positions: Option<&[[f64; D]]>,
        built_p: &BlockCsr<D>,
        build_row: &[u32],
    ) -> Result<(), NotPositiveDefinite> {
        self.refresh_deflation(a, positions);
        self.kept_inclusion_factors = None;
        assert_eq!(build_row.len(), a.rows(), "one build row per current row");
        assert_eq!(built_p.n, a.rows(), "the same particles");
        let Some(level) = self.levels.first_mut() else {
            // A single dense level has nothing to reuse: refactor.
            *self = Self::build_with_fine_operator(a, fine, cells, &self.params)?;
            return Ok(());
        };
        permute_rows_into(built_p, build_row, &mut level.p);
        transpose_into(&level.p, &mut level.pt);
        let params = &self.params;
        level.smoother = match &level.smoother {
            // The patches are refactored; ω is the build's (its power iteration cost more
            // than the factors, and it moves by < 1 % over a kept hierarchy's steps).
            LevelSmoother::Patch(built) => LevelSmoother::Patch(PatchSmoother::new(
                a,
                cells,
                params.patch_damping.or(Some(built.omega)),
                params.spectral_iterations,
            )?),
            LevelSmoother::Point(_) | LevelSmoother::Blocks(..) => {
                let spectrum = Spectrum::with_operator(a, fine, params.spectral_iterations);
                // The inclusions' blocks keep their factors and ω (the same particles,
                // re-indexed) while the current A leaves the kept smoother convergent with a
                // margin, ω λ_max(M⁻¹A) ≤ KEPT_BLOCKS_LIMIT (`PatchSmoother::reindex` says why
                // that is the condition); past it they are refactored below. Why a check and
                // not trust: the blocks' near-kernel (the inclusions' divergence-free motions
                // under λ = 1e9) moves with the particles, and on the small test case
                // ω λ_max reached 3.3 four steps after the build, a divergent smoother.
                if let LevelSmoother::Blocks(point, blocks) = &mut level.smoother {
                    if params.keep_inclusion_factors {
                        // In place: the re-indexing always starts from the build's numbering.
                        blocks.reindex(build_row);
                        let iterations = params.spectral_iterations;
                        let lambda = blocks.check_lambda_max_on_blocks::<D>(a, fine, iterations);
                        if blocks.omega * lambda <= KEPT_BLOCKS_LIMIT {
                            *point = Smoother::new(a, params, &spectrum);
                            self.sizes[0] = (a.rows(), a.full_block_count());
                            self.kept_inclusion_factors = Some(true);
                            return Ok(());
                        }
                    }
                }
                let omega = match &level.smoother {
                    LevelSmoother::Blocks(_, b) => Some(b.omega),
                    _ => None,
                };
                // The kept factors go before the new ones are made: both alive would double
                // the factors' bytes at this step (~1 GB at l = 0.02). If the new build
                // fails, the caller drops the hierarchy.
                if let LevelSmoother::Blocks(_, b) = &mut level.smoother {
                    b.release_factors();
                }
                let mut smoother = point_or_blocks(a, params, &spectrum, omega)?;
                // Blocks factored now are kept in the build's numbering, which later
                // refreshes map from.
                if let LevelSmoother::Blocks(_, b) = &mut smoother {
                    b.number_as_built(build_row);
                    self.kept_inclusion_factors = Some(false);
                }
                smoother
            }
        };
        self.sizes[0] = (a.rows(), a.full_block_count());
        Ok(())
    }

    /// [`Self::refresh_fine_level`] without the fine matrix, for a hierarchy built by
    /// [`Self::build_matrix_free`]: its P₀ is piecewise constant, so re-indexing it needs only
    /// the aggregate each current row had at the build (`agg[i]`, found by the caller from
    /// the row's stable particle id); the smoother is rebuilt from the new block diagonal.
    pub fn refresh_fine_level_matrix_free(
        &mut self,
        fine: FineLevel<'_, D>,
        agg: &[u32],
    ) -> Result<(), NotPositiveDefinite> {
        assert_eq!(agg.len(), fine.rows(), "one aggregate per current row");
        let Some(level) = self.levels.first_mut() else {
            // A single dense level has nothing to reuse: refactor.
            let n = fine.operator.size();
            self.coarse = Cholesky::factor(dense_of_operator(fine.operator), n)?;
            self.sizes[0] = (fine.rows(), 0);
            return Ok(());
        };
        let nc = level.p.ncols;
        let p = &mut level.p;
        p.n = agg.len();
        p.row_ptr.clear();
        p.row_ptr.extend(0..=agg.len());
        p.col.clear();
        p.col.extend_from_slice(agg);
        p.val.clear();
        p.val.resize(agg.len(), identity_block());
        p.ncols = nc;
        transpose_into(&level.p, &mut level.pt);
        level.smoother = LevelSmoother::Point(fine_smoother(fine, &self.params));
        self.sizes[0] = (fine.rows(), 0);
        Ok(())
    }

    /// Σ blocks over all levels / blocks of the fine matrix; None if the fine matrix was
    /// not held ([`Self::build_matrix_free`]).
    pub fn operator_complexity(&self) -> Option<f64> {
        let total: usize = self.sizes.iter().map(|s| s.1).sum();
        (self.sizes[0].1 > 0).then(|| total as f64 / self.sizes[0].1 as f64)
    }
}

impl<const D: usize> fmt::Display for Multigrid<D> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "level   rows(blocks)   nonzero blocks   blocks/row   smoother"
        )?;
        for (k, (n, nnz)) in self.sizes.iter().enumerate() {
            let smoother = self
                .levels
                .get(k)
                .map(|l| l.smoother.describe())
                .unwrap_or_else(|| "direct (Cholesky)".into());
            if k == 0 && *nnz == 0 {
                writeln!(
                    f,
                    "{k:>5} {n:>14} {:>16} {:>12}   {smoother}",
                    "not held", "-"
                )?;
            } else {
                writeln!(
                    f,
                    "{k:>5} {n:>14} {nnz:>16} {:>12.1}   {smoother}",
                    *nnz as f64 / (*n).max(1) as f64
                )?;
            }
        }
        if let Some(d) = &self.deflation {
            let (groups, columns) = d.size();
            writeln!(
                f,
                "rigid-body deflation: {groups} stiff groups, {columns} columns"
            )?;
        }
        match self.operator_complexity() {
            Some(c) => write!(f, "operator complexity {c:.2}"),
            None => write!(f, "operator complexity: fine matrix not held"),
        }
    }
}

impl<const D: usize> Multigrid<D> {
    /// The inclusions' blocks of the fine level left without a factor for lack of
    /// resources ([`PatchSmoother::from_patches`]): what the run warns about.
    pub fn unfactored_blocks(&self) -> &[super::patch::UnfactoredPatch] {
        match self.levels.first().map(|l| &l.smoother) {
            Some(LevelSmoother::Blocks(_, blocks)) => &blocks.unfactored,
            _ => &[],
        }
    }

    /// Heap bytes of the whole hierarchy: transfers, smoothers, coarse operators (both
    /// storages), the coarsest factor and the cycle's work vectors.
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        let levels: usize = self
            .levels
            .iter()
            .map(|l| {
                l.p.heap_bytes()
                    + l.pt.heap_bytes()
                    + match &l.smoother {
                        LevelSmoother::Point(s) => s.heap_bytes(),
                        LevelSmoother::Patch(s) => s.heap_bytes(),
                        LevelSmoother::Blocks(s, blocks) => s.heap_bytes() + blocks.heap_bytes(),
                    }
            })
            .sum();
        let upper: usize = self
            .ops_upper
            .iter()
            .map(SymmetricBlockCsr::heap_bytes)
            .sum();
        let work: usize = self
            .work
            .iter()
            .map(|w| {
                b(&w.r)
                    + b(&w.bc)
                    + b(&w.xc)
                    + b(&w.rc)
                    + b(&w.ec)
                    + w.smoother.heap_bytes()
                    + w.patch.heap_bytes()
            })
            .sum();
        b(&self.levels)
            + levels
            + b(&self.ops_upper)
            + upper
            + self.coarse.heap_bytes()
            + b(&self.work)
            + work
            + b(&self.sizes)
            + self
                .deflation
                .as_ref()
                .map_or(0, RigidDeflation::heap_bytes)
    }
}
