//! Choosing and running the linear solver of a step by name (`[solver] method`). A new
//! preconditioner is a new variant here and one type implementing
//! [`Preconditioner`](crate::linalg::Preconditioner); the physics does not change.

use crate::linalg::dense::NotPositiveDefinite;
use crate::linalg::sym_csr::SymmetricBlockCsr;
use crate::linalg::sym_csr_f32::{SymmetricValuesF32, UpperWithF32Cycle};
use crate::linalg::{
    cg, BlockCsr, BlockRows, CgError, CgParams, CgWorkspace, ForPreconditioner, Identity, Jacobi,
    LinearOperator, LowerIndex, Precision, SymmetricRows,
};
use crate::multigrid::{
    inclusion_blocks, CoarseOperatorSource, FineLevel, MgPreconditioner, Multigrid,
    MultigridOverrides, MultigridParams,
};
use serde::{Deserialize, Serialize};
use std::time::Instant;

/// The solvers `mph` offers: `solver.method` of a case and the names of `--solvers`. The
/// serde names (kebab-case) are the only list of names; [`Method::name`] reads them back.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// Conjugate gradients without preconditioning (the paper's baseline).
    Cg,
    /// CG preconditioned by the diagonal of A.
    JacobiCg,
    /// The paper's bucket-based geometric multigrid (BMG) preconditioned CG: piecewise-
    /// constant cell transfers, damped Jacobi (ω = 4/(3ρ(D⁻¹A))), V-cycle.
    Mgcg,
    /// BMG with the smoothed bucket prolongator and Chebyshev smoothing.
    SaChebMgcg,
    /// Smoothed prolongator, overlapping vertex-patch smoother on the particles, Chebyshev on
    /// the cells, W-cycle.
    PatchMgcg,
}

impl Method {
    pub const ALL: &'static [Method] = &[
        Method::Cg,
        Method::JacobiCg,
        Method::Mgcg,
        Method::SaChebMgcg,
        Method::PatchMgcg,
    ];

    /// The serde name (`jacobi-cg`), as in a case file.
    pub fn name(&self) -> &'static str {
        // serde lists the variants in declaration order, and the variants carry no data.
        crate::case::variant_names::<Method>()[*self as usize]
    }

    /// The method named `name` (a serde name), if there is one.
    pub fn from_name(name: &str) -> Option<Method> {
        crate::case::from_serde_name(name).ok()
    }

    /// Parses a `--solvers` list by the serde names; an unknown name is an input error
    /// listing the known ones.
    pub fn parse_list(names: &[String]) -> Result<Vec<Method>, crate::error::InputError> {
        names
            .iter()
            .map(|s| {
                crate::case::from_serde_name(s.trim())
                    .map_err(|message| crate::error::InputError::new("--solvers", None, message))
            })
            .collect()
    }

    /// The multigrid preset of this method, if it is a multigrid method.
    pub fn multigrid_preset(&self) -> Option<MultigridParams> {
        match self {
            Method::Cg | Method::JacobiCg => None,
            Method::Mgcg => Some(MultigridParams::paper()),
            Method::SaChebMgcg => Some(MultigridParams::smoothed_chebyshev()),
            Method::PatchMgcg => Some(MultigridParams::patch_w()),
        }
    }
}

/// How a step holds its fine operator A (`solver.operator` of a case, by these serde
/// names). The simulation reads it from the solver, which a checkpoint restore rebuilds from
/// the case.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OperatorMode {
    /// A assembled as a block CSR every step (the solver multiplies by its upper triangle).
    #[default]
    Assembled,
    /// A never stored by the step: b is streamed from the rows of A every step, the
    /// multigrid's A₁ = P₀ᵀ A P₀ on the steps that build a hierarchy, and the solver
    /// multiplies by the simulation's fine operator. Needs an unsmoothed first transfer
    /// (`multigrid.smooth_fine_transfer = false`) for the multigrid methods. Here the fine
    /// operator is A's upper triangle, assembled and then freed of the full matrix: the same
    /// products as the assembled mode, bit for bit (a diagnostic of the streamed hierarchy).
    Streamed,
    /// As `streamed`, with the matrix-free fine operator (`physics::matrix_free`): A is
    /// applied from per-pair data, never assembled (~4× fewer bytes per product in 3D).
    MatrixFree,
    /// A assembled as its upper block triangle only, straight into the solver's storage
    /// (`physics::assembly::assemble_upper`): the full block CSR never exists. The products
    /// are those of `assembled`, bit for bit; the multigrid build reads A's full rows
    /// through [`SymmetricRows`] (lower blocks as transposes of the upper ones, which differ
    /// from the assembled lower blocks by round-off). Everything the assembled mode offers
    /// (smoothed first transfer, rigid deflation, inclusions' blocks, patches) works; the
    /// full A is assembled on request only (`--dump-system`, `mph bench`). What the 3D
    /// contrast cases use: the operator's bytes −65 %, the peak RSS of
    /// `cases/inclusions_3d.toml` −27 % at l = 0.02 (docs/solver.md).
    AssembledUpper,
}

impl OperatorMode {
    /// Whether the solver receives A's rows (`assembled` and `assembled-upper`): what the
    /// multigrid features that read the fine matrix need.
    pub fn is_assembled(&self) -> bool {
        matches!(self, OperatorMode::Assembled | OperatorMode::AssembledUpper)
    }

    /// The default mode (not written into a case file).
    pub fn is_default(&self) -> bool {
        *self == OperatorMode::Assembled
    }
}

/// The preset of `method` with the keys of a `[multigrid]` table applied.
pub fn multigrid_params(method: Method, overrides: &MultigridOverrides) -> Option<MultigridParams> {
    let mut p = method.multigrid_preset()?;
    overrides.apply_to(&mut p);
    Some(p)
}

/// What one solve cost and achieved.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SolveReport {
    pub iterations: usize,
    pub rel_residual: f64,
    /// Building the preconditioner (s).
    pub setup_seconds: f64,
    /// CG iterations (s).
    pub solve_seconds: f64,
    /// Multigrid levels (0 without multigrid).
    pub levels: usize,
    /// The multigrid solve lost definiteness (or its setup failed) and the step was solved
    /// with Jacobi-CG instead.
    pub fallback: bool,
    /// The multigrid hierarchy was built for this solve (false: an earlier one was reused).
    pub rebuilt: bool,
}

/// A linear solver for the d×d block systems of dimension `D`, with what it keeps between
/// solves: CG workspace, the upper-triangle copy of A, and a multigrid hierarchy for reuse.
#[derive(Debug, Clone)]
pub struct LinearSolver<const D: usize> {
    pub method: Method,
    /// How the simulation hands A to the solver ([`Self::solve`] or
    /// [`Self::solve_matrix_free`]).
    pub operator: OperatorMode,
    pub params: CgParams,
    pub multigrid: Option<MultigridParams>,
    workspace: CgWorkspace,
    jacobi: Jacobi,
    /// The hierarchy of the last multigrid build (for inspection and logging).
    pub last_hierarchy: Option<String>,
    /// Set at the first hierarchy build when `inclusion_blocks` leaves inclusions without a
    /// block because they exceed [`inclusion_blocks::MAX_SPARSE_BLOCK_ROWS`]: (how many, the largest
    /// one's rows). The run takes it to warn once.
    pub oversized_inclusions: Option<(usize, usize)>,
    /// Set at the first build or refresh that leaves inclusions' blocks without a factor
    /// for lack of resources (`PatchSmoother::from_patches`): the run takes it to warn once.
    pub unfactored_inclusions: Option<Vec<crate::multigrid::patch::UnfactoredPatch>>,
    unfactored_reported: bool,
    /// Solves that fell back to Jacobi-CG (see [`SolveReport::fallback`]).
    pub fallbacks: usize,
    /// Multigrid hierarchies built (the other multigrid solves reused one).
    pub hierarchy_builds: usize,
    /// The upper-triangle copy of A the iterations multiply with (half the bytes of the full
    /// block CSR, see [`SymmetricBlockCsr`]), kept between solves so its storage is reused.
    upper: SymmetricBlockCsr<D>,
    /// The lower blocks' positions in `upper`, for reading A's full rows from it
    /// (`assembled-upper` only; empty otherwise).
    lower: LowerIndex,
    /// With `multigrid.precision = "f32"`: the values of `upper` rounded to f32, what the
    /// cycle's fine products read (CG keeps the f64 `upper`), held during a solve only;
    /// empty otherwise.
    upper_f32: SymmetricValuesF32<D>,
    kept: KeptHierarchy<D>,
    x0: Vec<f64>,
}

/// A hierarchy kept for reuse (`rebuild_interval` > 1), with what re-indexing it needs.
#[derive(Default)]
struct KeptHierarchy<const D: usize> {
    mg: Option<Multigrid<D>>,
    /// Block rows at the build.
    built_rows: usize,
    /// Level 0's prolongator as built, rows in the build's order (assembled path).
    built_p: BlockCsr<D>,
    /// The aggregate of each row at the build, rows in the build's order: what a
    /// piecewise-constant P₀ is (matrix-free path).
    built_agg: Vec<u32>,
    /// Build row of each stable row id (u32::MAX: not a row then).
    build_row_of_id: Vec<u32>,
    /// Solves that used it, the building one included.
    uses: usize,
    /// Scratch: build row of each current row.
    build_row: Vec<u32>,
    /// Scratch: build aggregate of each current row (matrix-free path).
    agg: Vec<u32>,
}

impl<const D: usize> KeptHierarchy<D> {
    /// Fills `build_row` for the current rows; false if the rows are not the same set of
    /// ids as at the build (particles appeared or left).
    fn map_rows(&mut self, ids: &[u32]) -> bool {
        if ids.len() != self.built_rows {
            return false;
        }
        self.build_row.clear();
        for &id in ids {
            match self.build_row_of_id.get(id as usize) {
                Some(&r) if r != u32::MAX => self.build_row.push(r),
                _ => return false,
            }
        }
        true
    }

    /// The hierarchy for this solve and whether it was built now: reused while it has been
    /// used fewer than `params.rebuild_interval` times and the rows are the same particles.
    fn prepare(
        &mut self,
        a: &impl BlockRows<D>,
        fine: &dyn LinearOperator,
        cells: &[[u32; D]],
        positions: Option<&[[f64; D]]>,
        ids: &[u32],
        params: &MultigridParams,
    ) -> Result<bool, NotPositiveDefinite> {
        if self.mg.is_some() && self.uses < params.rebuild_interval && self.map_rows(ids) {
            let mg = self.mg.as_mut().expect("checked above");
            mg.refresh_fine_level_at(a, fine, cells, positions, &self.built_p, &self.build_row)?;
            self.uses += 1;
            return Ok(false);
        }
        self.mg = None;
        let mg = Multigrid::build_at_positions(a, fine, cells, positions, params)?;
        if params.rebuild_interval > 1 {
            match mg.levels.first() {
                Some(l) => self.built_p.clone_from(&l.p),
                None => self.built_p.n = a.rows(),
            }
            self.remember_ids(ids);
        }
        self.mg = Some(mg);
        self.uses = 1;
        Ok(true)
    }

    /// [`Self::prepare`] without the fine matrix: a build asks `source` for A₁; a reuse
    /// re-indexes the piecewise-constant P₀ by the aggregates the rows' particles had at the
    /// build.
    fn prepare_matrix_free(
        &mut self,
        fine: FineLevel<'_, D>,
        source: &mut dyn CoarseOperatorSource<D>,
        cells: &[[u32; D]],
        ids: &[u32],
        params: &MultigridParams,
    ) -> Result<bool, NotPositiveDefinite> {
        if self.mg.is_some() && self.uses < params.rebuild_interval && self.map_rows(ids) {
            self.agg.clear();
            if !self.built_agg.is_empty() {
                let built = &self.built_agg;
                self.agg
                    .extend(self.build_row.iter().map(|&r| built[r as usize]));
            } else {
                self.agg.resize(ids.len(), 0);
            }
            let mg = self.mg.as_mut().expect("checked above");
            mg.refresh_fine_level_matrix_free(fine, &self.agg)?;
            self.uses += 1;
            return Ok(false);
        }
        self.mg = None;
        let mg = Multigrid::build_matrix_free(fine, cells, source, params)?;
        if params.rebuild_interval > 1 {
            self.built_agg.clear();
            if let Some(l) = mg.levels.first() {
                // P₀ piecewise constant: its column in row i is row i's aggregate.
                self.built_agg.extend_from_slice(&l.p.col);
            }
            self.remember_ids(ids);
        }
        self.mg = Some(mg);
        self.uses = 1;
        Ok(true)
    }

    /// Records the build row of every stable id.
    fn remember_ids(&mut self, ids: &[u32]) {
        self.built_rows = ids.len();
        let len = ids.iter().map(|&i| i as usize + 1).max().unwrap_or(0);
        self.build_row_of_id.clear();
        self.build_row_of_id.resize(len, u32::MAX);
        for (r, &id) in ids.iter().enumerate() {
            self.build_row_of_id[id as usize] = r as u32;
        }
    }

    /// Prepares the hierarchy of `system` (see [`Self::prepare`]).
    #[allow(clippy::too_many_arguments)]
    fn prepare_for(
        &mut self,
        system: &mut System<'_, D>,
        upper: &SymmetricBlockCsr<D>,
        lower: &LowerIndex,
        cycle_op: &dyn LinearOperator,
        cells: &[[u32; D]],
        positions: Option<&[[f64; D]]>,
        ids: &[u32],
        params: &MultigridParams,
    ) -> Result<bool, NotPositiveDefinite> {
        match system {
            // Affine coarse modes need the fine matrix (the matrix-free build's first
            // transfer is piecewise constant), so positions only reach the assembled build.
            System::Assembled(a) => self.prepare(*a, cycle_op, cells, positions, ids, params),
            System::Upper => {
                let rows = SymmetricRows::new(upper, lower);
                self.prepare(&rows, cycle_op, cells, positions, ids, params)
            }
            System::MatrixFree { fine, source } => {
                self.prepare_matrix_free(*fine, &mut **source, cells, ids, params)
            }
        }
    }
}

/// The system of one solve as the solver receives it.
enum System<'a, const D: usize> {
    /// The assembled A (the solver keeps its upper triangle for the products).
    Assembled(&'a BlockCsr<D>),
    /// A's upper triangle, assembled into the solver's own storage
    /// ([`LinearSolver::upper_mut`]); its full rows are read through [`SymmetricRows`].
    Upper,
    /// A through its products and block diagonal, and a source of A₁ for the multigrid.
    MatrixFree {
        fine: FineLevel<'a, D>,
        source: &'a mut dyn CoarseOperatorSource<D>,
    },
}

impl<const D: usize> System<'_, D> {
    /// The Jacobi preconditioner of A (`upper`, `lower`: the solver's triangle and its
    /// index, what [`System::Upper`] reads).
    fn update_jacobi(&self, jacobi: &mut Jacobi, upper: &SymmetricBlockCsr<D>, lower: &LowerIndex) {
        match self {
            System::Assembled(a) => jacobi.update(*a),
            System::Upper => jacobi.update(&SymmetricRows::new(upper, lower)),
            System::MatrixFree { fine, .. } => jacobi.update_from_blocks(fine.block_diagonal),
        }
    }
}

/// A clone starts without a kept hierarchy: it is storage, not state that changes results
/// (see [`LinearSolver::forget_hierarchy`]).
impl<const D: usize> Clone for KeptHierarchy<D> {
    fn clone(&self) -> Self {
        Self::default()
    }
}

impl<const D: usize> std::fmt::Debug for KeptHierarchy<D> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("KeptHierarchy")
            .field("levels", &self.mg.as_ref().map(|m| m.levels.len() + 1))
            .field("uses", &self.uses)
            .finish()
    }
}

impl<const D: usize> LinearSolver<D> {
    pub fn new(method: Method, params: CgParams, multigrid: Option<MultigridParams>) -> Self {
        Self {
            method,
            operator: OperatorMode::Assembled,
            params,
            multigrid: multigrid.or_else(|| method.multigrid_preset()),
            workspace: CgWorkspace::default(),
            jacobi: Jacobi::default(),
            last_hierarchy: None,
            oversized_inclusions: None,
            unfactored_inclusions: None,
            unfactored_reported: false,
            fallbacks: 0,
            hierarchy_builds: 0,
            upper: SymmetricBlockCsr::default(),
            lower: LowerIndex::default(),
            upper_f32: SymmetricValuesF32::default(),
            kept: KeptHierarchy::default(),
            x0: Vec::new(),
        }
    }

    /// Drops a kept hierarchy, so the next solve builds one. The run calls this after every
    /// checkpoint: a run restarted from it starts without a hierarchy, so the uninterrupted
    /// run must rebuild at the same step for both to stay identical bit for bit.
    pub fn forget_hierarchy(&mut self) {
        self.kept = KeptHierarchy::default();
    }

    /// Solves A x = b from the initial guess in x. `cells` gives the background cell of each
    /// block row (the multigrid's first aggregation), `ids` a stable identity of each row's
    /// particle (what lets a kept hierarchy follow the particles when they are re-sorted).
    pub fn solve(
        &mut self,
        a: &BlockCsr<D>,
        cells: &[[u32; D]],
        ids: &[u32],
        b: &[f64],
        x: &mut [f64],
    ) -> Result<SolveReport, CgError> {
        self.solve_at(a, cells, None, ids, b, x)
    }

    /// The same, with the position of each row's particle (`coarse_modes = "affine"` builds
    /// its coarse space from them; None: constant coarse modes).
    pub fn solve_at(
        &mut self,
        a: &BlockCsr<D>,
        cells: &[[u32; D]],
        positions: Option<&[[f64; D]]>,
        ids: &[u32],
        b: &[f64],
        x: &mut [f64],
    ) -> Result<SolveReport, CgError> {
        assert_eq!(ids.len(), a.n, "one id per block row");
        self.solve_system(System::Assembled(a), cells, positions, ids, b, x)
    }

    /// [`Self::solve_at`] for the A whose upper block triangle was assembled into
    /// [`Self::upper_mut`] (`solver.operator = "assembled-upper"`): the same products, the
    /// multigrid built from A's rows read off the triangle.
    pub fn solve_upper_at(
        &mut self,
        cells: &[[u32; D]],
        positions: Option<&[[f64; D]]>,
        ids: &[u32],
        b: &[f64],
        x: &mut [f64],
    ) -> Result<SolveReport, CgError> {
        assert_eq!(ids.len(), self.upper.rows(), "one id per block row");
        self.solve_system(System::Upper, cells, positions, ids, b, x)
    }

    /// The storage of A's upper triangle, for the assembly to write the next system into
    /// ([`Self::solve_upper_at`] solves it).
    pub fn upper_mut(&mut self) -> &mut SymmetricBlockCsr<D> {
        &mut self.upper
    }

    /// What the last reuse of the kept hierarchy did with the inclusions' block factors
    /// ([`Multigrid::kept_inclusion_factors`]; None after a build).
    pub fn kept_inclusion_factors(&self) -> Option<bool> {
        self.kept.mg.as_ref().and_then(|m| m.kept_inclusion_factors)
    }

    /// Blocks of the full A of the last `assembled-upper` system (both triangles).
    pub fn upper_full_block_count(&self) -> usize {
        SymmetricRows::new(&self.upper, &self.lower).full_block_count()
    }

    /// The same without the assembled A: `fine` multiplies by A and holds its diagonal
    /// blocks; `source` forms the multigrid's first coarse operator A₁ = P₀ᵀ A P₀ when a
    /// hierarchy is built (not on the solves that reuse a kept one). The first transfer is
    /// then piecewise constant: the multigrid parameters must pass
    /// [`MultigridParams::fine_matrix_free`] (checked when a case is read). With the same
    /// operator and parameters the iterates are those of [`Self::solve`] up to round-off.
    pub fn solve_matrix_free(
        &mut self,
        fine: FineLevel<'_, D>,
        source: &mut dyn CoarseOperatorSource<D>,
        cells: &[[u32; D]],
        ids: &[u32],
        b: &[f64],
        x: &mut [f64],
    ) -> Result<SolveReport, CgError> {
        assert_eq!(ids.len(), fine.rows(), "one id per block row");
        assert_eq!(
            fine.operator.size(),
            fine.rows() * D,
            "one diagonal block per row"
        );
        self.solve_system(System::MatrixFree { fine, source }, cells, None, ids, b, x)
    }

    fn solve_system(
        &mut self,
        mut system: System<'_, D>,
        cells: &[[u32; D]],
        positions: Option<&[[f64; D]]>,
        ids: &[u32],
        b: &[f64],
        x: &mut [f64],
    ) -> Result<SolveReport, CgError> {
        let t0 = Instant::now();
        match system {
            System::Assembled(a) => self.upper.assign_upper(a),
            System::Upper => self.lower.assign(&self.upper),
            System::MatrixFree { .. } => {}
        }
        // The cycle's f32 values of A, rounded anew for every A (CG keeps the f64 triangle).
        let wants_f32 = matches!(system, System::Assembled(_) | System::Upper)
            && !matches!(self.method, Method::Cg | Method::JacobiCg)
            && self
                .multigrid
                .as_ref()
                .is_some_and(|p| p.precision == Precision::F32);
        let cycle_f32 = wants_f32 && self.upper_f32.assign(&self.upper);
        if !cycle_f32 && self.upper_f32.heap_bytes() > 0 {
            self.upper_f32 = SymmetricValuesF32::default();
        }
        let (upper, lower) = (&self.upper, &self.lower);
        let with_f32 = UpperWithF32Cycle {
            upper,
            values: &self.upper_f32,
        };
        let op: &dyn LinearOperator = match &system {
            System::Assembled(_) | System::Upper if cycle_f32 => &with_f32,
            System::Assembled(_) | System::Upper => upper,
            System::MatrixFree { fine, .. } => fine.operator,
        };
        // What the hierarchy's spectral estimates and kept-factor checks multiply with: the
        // operator the cycle smooths with (A itself unless the f32 values are on).
        let cycle_op = ForPreconditioner(op);
        let mut identity = Identity;
        let mut mg_pre;
        let mut levels = 0;
        let mut build_failed = false;
        let mut rebuilt = false;
        let multigrid = match (self.method, &self.multigrid) {
            (Method::Cg | Method::JacobiCg, _) | (_, None) => None,
            (_, Some(params)) => Some(params),
        };
        let kept = &mut self.kept;
        let precond: &mut dyn crate::linalg::Preconditioner = match multigrid {
            None if self.method == Method::JacobiCg => {
                system.update_jacobi(&mut self.jacobi, upper, lower);
                &mut self.jacobi
            }
            None => &mut identity,
            Some(params) => {
                match kept.prepare_for(
                    &mut system,
                    upper,
                    lower,
                    &cycle_op,
                    cells,
                    positions,
                    ids,
                    params,
                ) {
                    Ok(built) => {
                        rebuilt = built;
                        let mg = kept.mg.as_mut().expect("prepared");
                        levels = mg.levels.len() + 1;
                        if !self.unfactored_reported && !mg.unfactored_blocks().is_empty() {
                            self.unfactored_reported = true;
                            self.unfactored_inclusions = Some(mg.unfactored_blocks().to_vec());
                        }
                        if built {
                            self.hierarchy_builds += 1;
                            self.last_hierarchy = Some(mg.to_string());
                            if self.hierarchy_builds == 1 && params.inclusion_blocks {
                                let sizes = match &system {
                                    System::Assembled(a) => {
                                        inclusion_blocks::oversized_groups(*a, params)
                                    }
                                    System::Upper => inclusion_blocks::oversized_groups(
                                        &SymmetricRows::new(upper, lower),
                                        params,
                                    ),
                                    System::MatrixFree { .. } => Vec::new(),
                                };
                                if let Some(&largest) = sizes.iter().max() {
                                    self.oversized_inclusions = Some((sizes.len(), largest));
                                }
                            }
                        }
                        mg_pre = MgPreconditioner { fine: op, mg };
                        &mut mg_pre
                    }
                    Err(_) => {
                        // A coarse or patch factorisation was not positive definite (round-off
                        // on a nearly singular block): this step falls back to Jacobi-CG.
                        kept.mg = None;
                        build_failed = true;
                        system.update_jacobi(&mut self.jacobi, upper, lower);
                        &mut self.jacobi
                    }
                }
            }
        };
        let setup_seconds = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        // The initial guess, kept for a retry (storage reused from solve to solve).
        let mut x0 = std::mem::take(&mut self.x0);
        x0.clear();
        if levels > 0 {
            x0.extend_from_slice(x);
        }
        let mut result = cg(op, precond, b, x, &self.params, &mut self.workspace);
        let mut fallback = false;
        let lost_definiteness = |r: &Result<_, CgError>| {
            levels > 0 && matches!(r, Err(CgError::NotPositiveDefinite { .. }))
        };
        if lost_definiteness(&result) && !rebuilt {
            // A kept hierarchy may have aged past use: retry with a fresh one first.
            x.copy_from_slice(&x0);
            kept.mg = None;
            let params = multigrid.expect("levels > 0 means multigrid");
            if kept
                .prepare_for(
                    &mut system,
                    upper,
                    lower,
                    &cycle_op,
                    cells,
                    positions,
                    ids,
                    params,
                )
                .is_ok()
            {
                self.hierarchy_builds += 1;
                rebuilt = true;
                let mg = kept.mg.as_mut().expect("prepared");
                let mut pre = MgPreconditioner { fine: op, mg };
                result = cg(op, &mut pre, b, x, &self.params, &mut self.workspace);
            }
        }
        if lost_definiteness(&result) {
            // The spectral estimates behind the smoother damping are lower bounds; if one
            // was too low the cycle can lose definiteness. Finish this step with Jacobi-CG
            // (always SPD) instead of failing the run, count it, and build afresh next time.
            kept.mg = None;
            x.copy_from_slice(&x0);
            system.update_jacobi(&mut self.jacobi, upper, lower);
            result = cg(
                op,
                &mut self.jacobi,
                b,
                x,
                &self.params,
                &mut self.workspace,
            );
            self.fallbacks += 1;
            fallback = true;
        }
        if build_failed {
            self.fallbacks += 1;
            fallback = true;
        }
        self.x0 = x0;
        // The f32 values are rounded anew for every A: held between solves they would sit
        // beside the next step's neighbour lists and assembly (0.4 GB of the 3D
        // inclusions at l = 0.02) for nothing but their storage's reuse.
        self.upper_f32.release();
        let info = result?;
        Ok(SolveReport {
            iterations: info.iterations,
            rel_residual: info.rel_residual,
            setup_seconds,
            solve_seconds: t1.elapsed().as_secs_f64(),
            levels,
            fallback,
            rebuilt,
        })
    }
}

/// Heap bytes a [`LinearSolver`] holds between solves, by what they are for.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolverBytes {
    /// The upper-triangle copy of A the iterations multiply with (in `assembled-upper`, A
    /// itself, and the index of its lower blocks).
    pub operator: usize,
    /// The kept multigrid hierarchy and what re-indexing it needs.
    pub hierarchy: usize,
    /// CG vectors, the Jacobi diagonal, the saved initial guess.
    pub vectors: usize,
}

impl<const D: usize> LinearSolver<D> {
    /// Heap bytes held between solves (zero for a part not built yet).
    pub fn heap_bytes(&self) -> SolverBytes {
        let k = &self.kept;
        SolverBytes {
            operator: self.upper.heap_bytes()
                + self.lower.heap_bytes()
                + self.upper_f32.heap_bytes(),
            hierarchy: k.mg.as_ref().map_or(0, Multigrid::heap_bytes)
                + k.built_p.heap_bytes()
                + crate::memory::vec_bytes(&k.built_agg)
                + crate::memory::vec_bytes(&k.agg)
                + crate::memory::vec_bytes(&k.build_row_of_id)
                + crate::memory::vec_bytes(&k.build_row),
            vectors: self.workspace.heap_bytes()
                + self.jacobi.heap_bytes()
                + crate::memory::vec_bytes(&self.x0),
        }
    }
}
