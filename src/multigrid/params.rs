//! Every tunable number of the multigrid, with the presets behind the solver names, and the
//! typed overrides a case's `[multigrid]` table (or `mph solve-system --mg`) applies to them.

use crate::error::InputError;
pub use crate::linalg::Precision;
use serde::{Deserialize, Serialize};

/// The relaxation used on every level but the coarsest (`jacobi`, `l1-jacobi`, `chebyshev`
/// in a case file).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum SmootherKind {
    /// Damped point Jacobi, x ← x + ω D⁻¹ r. The paper's choice. With `damping` = None the
    /// damping is ω = 4 / (3 ρ(D⁻¹A)), ρ from a Lanczos estimate: the textbook ω = 2/3 diverges
    /// here because ρ(D⁻¹A) ≈ 5 (docs/solver.md).
    Jacobi,
    /// l1-Jacobi: divide by Σ_j |a_ij| (ρ(D_l1⁻¹A) ≤ 1, so convergent for any SPD A and ω < 2).
    L1Jacobi,
    /// Chebyshev polynomial in D⁻¹A of the given degree on [ρ/ratio, ρ].
    Chebyshev,
}

impl SmootherKind {
    pub fn name(&self) -> &'static str {
        match self {
            Self::Jacobi => "jacobi",
            Self::L1Jacobi => "l1-jacobi",
            Self::Chebyshev => "chebyshev",
        }
    }
}

/// `v` or `w` in a case file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Cycle {
    V,
    W,
}

/// What each aggregate's coarse nodes represent (`constant`, `affine` in a case file).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum CoarseModes {
    /// One coarse node per aggregate: the piecewise-constant bucket prolongator (translations).
    Constant,
    /// 1 + d coarse nodes per aggregate: the constant and the d linear fields, so every
    /// affine velocity field (rigid rotations included) is in the coarse space
    /// ([`super::affine`]). Needs the rows' positions; without them it is `constant`.
    Affine,
}

/// What the multigrid does when the fluid's materials differ strongly in viscosity
/// (`material_contrast` in a case's `[multigrid]`, docs/solver.md "Material contrast").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ContrastResponse {
    /// Above `contrast_threshold`, switch on what the contrast needs and the operator mode
    /// allows (2D assembled: the vertex-patch smoother, affine coarse modes, W-cycle), reported once
    /// at start-up ([`MultigridParams::respond_to_contrast`]).
    Auto,
    /// Keep the preset whatever the materials.
    Off,
}

#[derive(Debug, Clone, PartialEq)]
pub struct MultigridParams {
    pub smoother: SmootherKind,
    /// Jacobi sweeps per pre- (and per post-) smoothing.
    pub sweeps: usize,
    /// Smoother damping; None = automatic (see [`SmootherKind`]).
    pub damping: Option<f64>,
    pub chebyshev_degree: usize,
    /// Chebyshev interval [ρ/ratio, ρ].
    pub chebyshev_ratio: f64,
    pub cycle: Cycle,
    /// Smooth the piecewise-constant bucket prolongator once: P = (I − ω D⁻¹A) P₀ with
    /// ω = 4/(3ρ(D⁻¹A)), on the first `smoothed_levels` transfers (usize::MAX: all).
    pub smoothed_levels: usize,
    /// Whether the first transfer (particles → cells) is among the smoothed ones. False keeps
    /// P₀ piecewise constant whatever `smoothed_levels` says for the coarser transfers: then
    /// A₁ = P₀ᵀ A P₀ is a block sum of A over pairs of cells, which can be formed while the
    /// rows of A are streamed, without ever storing A (see [`Self::fine_matrix_free`]).
    pub smooth_fine_transfer: bool,
    /// Solve directly once a level has at most this many block rows — on an affine level
    /// (`coarse_modes = "affine"`) this many aggregates, (1 + D) block rows each.
    pub coarsest_size: usize,
    pub max_levels: usize,
    /// Lanczos steps for the spectral estimates λ_max(D⁻¹A) (power iterations for patches).
    pub spectral_iterations: usize,
    /// Use the overlapping vertex-patch smoother on the particle level (level 0).
    pub patch_smoother: bool,
    /// Its damping ω; None = 1/λ_max(M⁻¹A) from power iteration.
    pub patch_damping: Option<f64>,
    /// Build the hierarchy on every this-many-th solve and reuse it in between, only
    /// re-indexing the particle level and rebuilding its smoother (see
    /// [`Multigrid::refresh_fine_level`](super::Multigrid::refresh_fine_level)). 1 = every solve.
    pub rebuild_interval: usize,
    /// The coarse space of the tentative prolongator.
    pub coarse_modes: CoarseModes,
    /// The precision of the fine operator's data inside the cycle (its smoothing and
    /// residuals); the fine operator decides whether it keeps such a copy (the matrix-free
    /// one does, see `physics::matrix_free`, and so does the assembled A's upper triangle,
    /// `linalg::sym_csr_f32`).
    pub precision: Precision,
    /// What to do under material contrast (see [`Self::respond_to_contrast`]).
    pub material_contrast: ContrastResponse,
    /// The contrast (largest ratio of shear or of bulk viscosities among the fluid's
    /// materials) from which `material_contrast = "auto"` acts.
    pub contrast_threshold: f64,

    /// The radius ratio h_c / l of the viscous operator K̂_μ in the cycle's fine-level
    /// products (the matrix-free operator's Â = (ρ/Δt) I + K̂_μ + C Λ Cᵀ, CG keeps A);
    /// None: the case's `viscosity_radius_ratio` (Â = A).
    pub cycle_viscosity_radius_ratio: Option<f64>,
    /// Deflate the rigid-body modes of the near-rigid inclusions found in A around the cycle
    /// ([`super::rigid`]); needs the assembled A and the rows' positions.
    pub rigid_deflation: bool,
    /// A block of A is a stiff link (inside an inclusion) from this many median diagonal
    /// blocks on (Frobenius norms).
    pub rigid_strength: f64,
    /// After the fine level's point smoother, solve each near-rigid inclusion's block of A
    /// exactly (its stiff group, [`super::inclusion_blocks`]); needs the assembled A.
    pub inclusion_blocks: bool,
    /// The inclusions' blocks also hold the rows linked to a stiff group by a block from
    /// this many median diagonal blocks on (below `rigid_strength`).
    pub inclusion_rim_strength: f64,
    /// Keep the inclusions' block factors (and their ω) from the hierarchy's build through
    /// its reuses (`rebuild_interval`), re-indexed to the current rows, instead of refactoring
    /// them on every solve ([`super::patch::PatchSmoother::reindex`]).
    pub keep_inclusion_factors: bool,
    /// 0: each group is one block (none over
    /// [`super::inclusion_blocks::MAX_SPARSE_BLOCK_ROWS`] rows); N > 0:
    /// every group over N rows is split into contiguous runs of its rows of at most N rows
    /// each, one block per run ([`super::inclusion_blocks::split_group`]).
    pub inclusion_split_rows: usize,
    /// The level-1 aggregates are the background cells split into `first_aggregate_split[k]`
    /// equal slabs along axis k (x, y, z; z unused in 2D): sub-cells, merged back into cells
    /// by the coarser levels (each merges 2 nodes per axis). All 1: the cells themselves.
    pub first_aggregate_split: [u32; 3],
    /// An inclusion block of more than this many rows gets a sparse Cholesky factor (f64,
    /// fill-reducing ordering), the others a dense packed one
    /// ([`super::patch::BlockFactor`]); at most [`super::inclusion_blocks::MAX_BLOCK_ROWS`].
    pub inclusion_dense_rows: usize,
}

/// The fluid's material contrast: the larger of max μ / min μ and max λ / min λ over the
/// materials of its particles (`(μ, λ)` per material present). Zero viscosities are left out
/// of the minimum (an inviscid material has no scale to compare); 1 without any pair.
pub fn material_contrast(materials: impl IntoIterator<Item = (f64, f64)>) -> f64 {
    let mut range = [(f64::INFINITY, 0.0f64); 2];
    for (mu, lambda) in materials {
        for (r, v) in range.iter_mut().zip([mu, lambda]) {
            if v > 0.0 && v.is_finite() {
                *r = (r.0.min(v), r.1.max(v));
            }
        }
    }
    range
        .iter()
        .filter(|r| r.1 > 0.0)
        .map(|r| r.1 / r.0)
        .fold(1.0, f64::max)
}

/// Where the fluid's contrast lands: dimension and whether the fine matrix is assembled.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ContrastSetting {
    pub dimension: usize,
    pub assembled: bool,
}

impl MultigridParams {
    /// Whether transfer k (from level k to k + 1) is the smoothed prolongator.
    pub fn smooths_transfer(&self, k: usize) -> bool {
        k < self.smoothed_levels && (k > 0 || self.smooth_fine_transfer)
    }

    /// Why this hierarchy cannot be built from the fine level's products and block diagonal
    /// alone (without the fine matrix), if it cannot: a smoothed first transfer needs A P₀,
    /// l1-Jacobi the absolute row sums of A, the patch smoother A's blocks within each patch.
    pub fn fine_matrix_free(&self) -> Result<(), String> {
        if self.smooths_transfer(0) {
            return Err("the first transfer is smoothed (needs the assembled A); \
                        set multigrid.smooth_fine_transfer = false"
                .into());
        }
        if self.patch_smoother {
            return Err("the patch smoother needs the assembled A; \
                        set multigrid.patch_smoother = false"
                .into());
        }
        if self.coarse_modes == CoarseModes::Affine {
            return Err("affine coarse modes are built from the assembled A; \
                        set multigrid.coarse_modes = \"constant\""
                .into());
        }
        if self.smoother == SmootherKind::L1Jacobi {
            return Err("l1-jacobi needs the row sums of the assembled A; \
                        use multigrid.smoother = \"jacobi\" or \"chebyshev\""
                .into());
        }
        if self.inclusion_blocks {
            return Err("the inclusions' blocks are read from the assembled A; \
                        set multigrid.inclusion_blocks = false"
                .into());
        }
        if self.rigid_deflation {
            return Err(
                "rigid-body deflation finds the inclusions in the assembled A; \
                        set multigrid.rigid_deflation = false"
                    .into(),
            );
        }
        Ok(())
    }

    /// Adapts these parameters to the fluid's material `contrast` ([`material_contrast`])
    /// and returns the line to report at start-up (None: below the threshold, or
    /// `material_contrast = "off"`). Keys the user set (`user`) are never changed.
    ///
    /// What it switches on (2D, assembled A): the vertex-patch smoother on the particles,
    /// affine coarse modes and the W-cycle, as `patch-mgcg` with `coarse_modes = "affine"`.
    ///
    /// Why (docs/solver.md, "Material contrast"): a near-rigid inclusion
    /// makes error that point smoothers cannot reduce (even an exact solve of the affine
    /// level 1 leaves `sa-cheb-mgcg` at 230 iterations on the l = 0.04 case) and whose
    /// coarse representation needs more than the constants; the vertex patches on the
    /// particles plus the affine coarse modes bring the whole 2D runs to 31–43 iterations
    /// per step. Neither exists where the operator mode or dimension cannot build it: 3D
    /// (dense 3D patches hold ~1,000 unknowns; affine 3D coarse operators are 16× denser)
    /// and a fine level without its matrix (`fine_matrix_free`). There the preset is kept
    /// and the line says so.
    pub fn respond_to_contrast(
        &mut self,
        contrast: f64,
        setting: ContrastSetting,
        user: &MultigridOverrides,
    ) -> Option<String> {
        if self.material_contrast == ContrastResponse::Off || contrast < self.contrast_threshold {
            return None;
        }
        let what = format!(
            "material contrast {contrast:.3e} (largest viscosity ratio of the fluid's \
             materials, multigrid.contrast_threshold = {:e})",
            self.contrast_threshold
        );
        if setting.dimension != 2 {
            return Some(self.respond_in_3d(&what, setting, user));
        }
        if !setting.assembled {
            return Some(format!(
                "{what}: kept the preset; the vertex-patch smoother and affine coarse modes \
                 need the assembled A (solver.operator = \"assembled\")"
            ));
        }
        let mut switched = Vec::new();
        if user.patch_smoother.is_none() && !self.patch_smoother {
            self.patch_smoother = true;
            switched.push("multigrid.patch_smoother = true");
        }
        if user.coarse_modes.is_none() && self.coarse_modes != CoarseModes::Affine {
            self.coarse_modes = CoarseModes::Affine;
            switched.push("multigrid.coarse_modes = \"affine\"");
        }
        // W: 28 instead of 39 iterations (l = 0.02, after impact) for less time per solve.
        if user.cycle.is_none() && self.cycle != Cycle::W {
            self.cycle = Cycle::W;
            switched.push("multigrid.cycle = \"w\"");
        }
        Some(if switched.is_empty() {
            format!("{what}: the multigrid parameters are kept as set")
        } else {
            format!(
                "{what}: switched on {} (set multigrid.material_contrast = \"off\" to keep \
                 the preset)",
                switched.join(", ")
            )
        })
    }

    /// The 3D part of [`Self::respond_to_contrast`]: rigid-body deflation of the inclusions
    /// and exact solves of their blocks after the fine point smoother (vertex patches hold
    /// ~1,000 unknowns in 3D everywhere, affine coarse operators are 16× denser;
    /// docs/solver.md, "Material contrast in 3D"); both need the assembled A.
    fn respond_in_3d(
        &mut self,
        what: &str,
        setting: ContrastSetting,
        user: &MultigridOverrides,
    ) -> String {
        if !setting.assembled {
            return format!(
                "{what}: kept the preset; the 3D response (rigid-body deflation of the \
                 inclusions) needs the assembled A (solver.operator = \"assembled-upper\" or \
                 \"assembled\"), \
                 expect hundreds of CG iterations per step"
            );
        }
        let mut switched = Vec::new();
        if user.rigid_deflation.is_none() && !self.rigid_deflation {
            self.rigid_deflation = true;
            switched.push("multigrid.rigid_deflation = true");
        }
        // The blocks take the deflated solve from 511 to 52 iterations at l = 0.04 (179 → 46
        // at l = 0.08) for a fifth of the solve time (docs/solver.md).
        if user.inclusion_blocks.is_none() && !self.inclusion_blocks {
            self.inclusion_blocks = true;
            switched.push("multigrid.inclusion_blocks = true");
        }
        if switched.is_empty() {
            format!("{what}: the multigrid parameters are kept as set")
        } else {
            format!(
                "{what}: switched on {} (set multigrid.material_contrast = \"off\" to keep \
                 the preset)",
                switched.join(", ")
            )
        }
    }

    /// The paper's BMG: piecewise-constant transfers, 2 sweeps of damped Jacobi, V-cycle.
    pub fn paper() -> Self {
        Self {
            smoother: SmootherKind::Jacobi,
            sweeps: 2,
            damping: None,
            chebyshev_degree: 3,
            chebyshev_ratio: 30.0,
            cycle: Cycle::V,
            smoothed_levels: 0,
            smooth_fine_transfer: true,
            coarsest_size: 128,
            max_levels: 25,
            spectral_iterations: 15,
            patch_smoother: false,
            patch_damping: None,
            rebuild_interval: 1,
            coarse_modes: CoarseModes::Constant,
            precision: Precision::F64,
            // The paper's method stays the paper's: no automatic switch.
            material_contrast: ContrastResponse::Off,
            contrast_threshold: 10.0,

            cycle_viscosity_radius_ratio: None,
            rigid_deflation: false,
            rigid_strength: 1.0,
            inclusion_blocks: false,
            inclusion_rim_strength: 0.25,
            keep_inclusion_factors: true,
            inclusion_split_rows: 0,
            first_aggregate_split: [1; 3],
            // Every block sparse: at l = 0.02 the 8 blocks under 2,500 rows factored densely
            // cost 279 s of CPU per build against 128 s with all 27 sparse, and at l = 0.04
            // (318-row blocks) sparse and dense are even (docs/solver.md).
            inclusion_dense_rows: 0,
        }
    }

    /// Smoothed prolongator, vertex-patch smoother on the particles, Chebyshev on the cells,
    /// W-cycle: the fewest iterations (docs/solver.md).
    pub fn patch_w() -> Self {
        Self {
            smoother: SmootherKind::Chebyshev,
            smoothed_levels: usize::MAX,
            cycle: Cycle::W,
            patch_smoother: true,
            rebuild_interval: 10,
            material_contrast: ContrastResponse::Auto,
            ..Self::paper()
        }
    }

    /// Smoothed bucket prolongator (on every level) with Chebyshev smoothing
    /// (docs/solver.md). Smoothing only the finest transfer lets the counts grow again once
    /// the hierarchy is deep (86 → 102 iterations from l = 1.25e-4 to 6.25e-5 at step 1;
    /// 80 → 81 when every transfer is smoothed).
    /// Degree 4 rather than 3: at t = 0.2 s of the dam break 46/46/49 iterations instead of
    /// 56/57/60 (l = 1e-3, 5e-4, 2.5e-4) for the same or less time.
    /// Interval [ρ/60, 1.1ρ] rather than [ρ/30, 1.1ρ]: mean iterations over the first 0.02 s
    /// of the dam break 39.0/37.8/29.1 → 36.5/36.0/28.2 at l = 1e-3/5e-4/1.25e-4, and
    /// 58.9 → 54.9 in 3D at l = 2e-3 (ρ/100 is no better than ρ/60).
    /// The hierarchy is rebuilt every 10 steps: on the dam break at l = 2.5e-4 to 0.05 s the
    /// mean iterations stay 28.4 (every step) / 28.4 (4) / 28.4 (10) / 28.5 (25) / 30.3 (100)
    /// while the setup falls from 4.09 to 1.19 µs per particle and step (docs/performance.md).
    /// Δt/l is fixed in the cases, so particles move the same fraction of a cell per step at
    /// every spacing.
    pub fn smoothed_chebyshev() -> Self {
        Self {
            smoother: SmootherKind::Chebyshev,
            chebyshev_degree: 4,
            chebyshev_ratio: 60.0,
            smoothed_levels: usize::MAX,
            rebuild_interval: 10,
            material_contrast: ContrastResponse::Auto,
            ..Self::paper()
        }
    }
}

/// `[multigrid]`: every key optional; absent keys keep the preset of the solver method
/// (see `docs/solver.md`).
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MultigridOverrides {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub smoother: Option<SmootherKind>,
    /// Jacobi sweeps per pre- and per post-smoothing.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub sweeps: Option<usize>,
    /// Smoother damping ω (default: 4 / (3 ρ(D⁻¹A)) for Jacobi, 1 for l1-Jacobi).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub damping: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chebyshev_degree: Option<usize>,
    /// Chebyshev smoothing interval [ρ/ratio, ρ].
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chebyshev_ratio: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cycle: Option<Cycle>,
    /// How many of the finest transfers use the smoothed prolongator.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub smoothed_levels: Option<usize>,
    /// false: the first transfer (particles → cells) stays piecewise constant, the coarser
    /// ones follow `smoothed_levels`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub smooth_fine_transfer: Option<bool>,
    /// Solve directly once a level has at most this many particles/cells.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coarsest_size: Option<usize>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_levels: Option<usize>,
    /// Lanczos steps for the spectral estimates.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub spectral_iterations: Option<usize>,
    /// Overlapping vertex-patch smoother on the particle level.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patch_smoother: Option<bool>,
    /// Its damping ω (default: 1/λ_max of the patch-preconditioned operator).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub patch_damping: Option<f64>,
    /// Build the hierarchy every this many steps and reuse it in between (1: every step).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rebuild_interval: Option<usize>,
    /// `constant` (the bucket prolongator) or `affine` (plus the linear fields per aggregate).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub coarse_modes: Option<CoarseModes>,
    /// `f64` or `f32`: the precision of the fine operator's data inside the cycle (with
    /// `solver.operator = "matrix-free"` or `"assembled"`; refused with `"streamed"`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision: Option<Precision>,
    /// `auto` (the `sa-cheb-mgcg` and `patch-mgcg` presets) or `off` (`mgcg`): switch on the
    /// contrast-robust options when the fluid's materials differ strongly.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub material_contrast: Option<ContrastResponse>,
    /// The viscosity ratio from which `auto` acts (default 10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contrast_threshold: Option<f64>,

    /// h_c / l of the cycle's viscous operator, in [pressure_radius_ratio,
    /// viscosity_radius_ratio] (with `solver.operator = "matrix-free"`; absent: the case's
    /// viscosity_radius_ratio).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cycle_viscosity_radius_ratio: Option<f64>,
    /// Rigid-body deflation of the near-rigid inclusions (assembled A only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rigid_deflation: Option<bool>,
    /// Stiff-link threshold of the deflation, in median diagonal blocks (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rigid_strength: Option<f64>,
    /// Exact solves of the inclusions' blocks after the fine point smoother (assembled A
    /// only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inclusion_blocks: Option<bool>,
    /// Rim threshold of the inclusions' blocks, in median diagonal blocks (default 0.25).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inclusion_rim_strength: Option<f64>,
    /// Keep the inclusions' block factors through a kept hierarchy's reuses (default true;
    /// false refactors them on every solve).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub keep_inclusion_factors: Option<bool>,
    /// Split the inclusions' groups into blocks of at most this many rows (0, the default:
    /// no split, a group over 30,000 rows gets no block); at most 2,500.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inclusion_split_rows: Option<usize>,
    /// Inclusion blocks over this many rows get a sparse factor, the others a dense one
    /// (default 0: all sparse; at most 2,500).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub inclusion_dense_rows: Option<usize>,
    /// Split each level-1 aggregate (a background cell) into sub-cells: one number for every
    /// axis, or one per axis (`[sx, sy]` in 2D, `[sx, sy, sz]` in 3D); each 1, 2 or 4.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub first_aggregate_split: Option<AggregateSplit>,
}

/// `multigrid.first_aggregate_split`: the same split along every axis, or one per axis.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[serde(
    untagged,
    expecting = "a split of every axis (1, 2 or 4) or one per axis ([sx, sy] or [sx, sy, sz])"
)]
pub enum AggregateSplit {
    Every(u32),
    Axes(Vec<u32>),
}

impl AggregateSplit {
    /// The slabs along x, y, z (axes not given: 1).
    pub fn per_axis(&self) -> [u32; 3] {
        match self {
            Self::Every(s) => [*s; 3],
            Self::Axes(v) => std::array::from_fn(|k| v.get(k).copied().unwrap_or(1)),
        }
    }

    /// The values as given (one, or one per axis).
    fn values(&self) -> &[u32] {
        match self {
            Self::Every(s) => std::slice::from_ref(s),
            Self::Axes(v) => v,
        }
    }
}

impl MultigridOverrides {
    pub fn is_empty(&self) -> bool {
        *self == Self::default()
    }

    /// Sets every key that is given on `p` (a preset); absent keys keep the preset's value.
    pub fn apply_to(&self, p: &mut MultigridParams) {
        fn set<T: Copy>(slot: &mut T, v: Option<T>) {
            if let Some(v) = v {
                *slot = v;
            }
        }
        set(&mut p.smoother, self.smoother);
        set(&mut p.sweeps, self.sweeps);
        set(&mut p.chebyshev_degree, self.chebyshev_degree);
        set(&mut p.chebyshev_ratio, self.chebyshev_ratio);
        set(&mut p.cycle, self.cycle);
        set(&mut p.smoothed_levels, self.smoothed_levels);
        set(&mut p.smooth_fine_transfer, self.smooth_fine_transfer);
        set(&mut p.coarsest_size, self.coarsest_size);
        set(&mut p.max_levels, self.max_levels);
        set(&mut p.spectral_iterations, self.spectral_iterations);
        set(&mut p.patch_smoother, self.patch_smoother);
        set(&mut p.rebuild_interval, self.rebuild_interval);
        set(&mut p.coarse_modes, self.coarse_modes);
        set(&mut p.precision, self.precision);
        set(&mut p.material_contrast, self.material_contrast);
        set(&mut p.contrast_threshold, self.contrast_threshold);
        set(&mut p.rigid_deflation, self.rigid_deflation);
        set(&mut p.rigid_strength, self.rigid_strength);
        set(&mut p.inclusion_blocks, self.inclusion_blocks);
        set(&mut p.inclusion_rim_strength, self.inclusion_rim_strength);
        set(&mut p.keep_inclusion_factors, self.keep_inclusion_factors);
        set(&mut p.inclusion_split_rows, self.inclusion_split_rows);
        set(&mut p.inclusion_dense_rows, self.inclusion_dense_rows);
        // The dampings are optional in the preset too (None = derived from a spectrum).
        if self.damping.is_some() {
            p.damping = self.damping;
        }
        if self.patch_damping.is_some() {
            p.patch_damping = self.patch_damping;
        }
        if self.cycle_viscosity_radius_ratio.is_some() {
            p.cycle_viscosity_radius_ratio = self.cycle_viscosity_radius_ratio;
        }
        if let Some(split) = &self.first_aggregate_split {
            p.first_aggregate_split = split.per_axis();
        }
    }

    /// Checks every value; errors name `prefix` + the key (`multigrid.` in a case file,
    /// nothing for `mph solve-system --mg`), so both places refuse the same values alike.
    pub fn validate(&self, file: &str, prefix: &str) -> Result<(), InputError> {
        let fail = |key: &str, message: String| {
            let key = format!("{prefix}{}", key.trim_start_matches("multigrid."));
            InputError::new(file, Some(&key), message)
        };
        let m = self;
        for (key, v) in [
            ("multigrid.sweeps", m.sweeps),
            ("multigrid.chebyshev_degree", m.chebyshev_degree),
            ("multigrid.coarsest_size", m.coarsest_size),
            ("multigrid.spectral_iterations", m.spectral_iterations),
            ("multigrid.rebuild_interval", m.rebuild_interval),
        ] {
            if v == Some(0) {
                return Err(fail(key, "must be at least 1".into()));
            }
        }
        if let Some(d) = m.damping {
            if !(d.is_finite() && d > 0.0 && d < 2.0) {
                return Err(fail(
                    "multigrid.damping",
                    format!("must be in (0, 2), got {d:?}"),
                ));
            }
        }
        if let Some(d) = m.patch_damping {
            if !(d.is_finite() && d > 0.0 && d < 2.0) {
                return Err(fail(
                    "multigrid.patch_damping",
                    format!("must be in (0, 2), got {d:?}"),
                ));
            }
        }
        if let Some(t) = m.contrast_threshold {
            if !(t.is_finite() && t >= 1.0) {
                return Err(fail(
                    "multigrid.contrast_threshold",
                    format!("must be finite and at least 1, got {t:?}"),
                ));
            }
        }
        // The range against the case's radii is checked with the case (`case::validate`).
        if let Some(r) = m.cycle_viscosity_radius_ratio {
            if !(r.is_finite() && r > 0.0) {
                return Err(fail(
                    "multigrid.cycle_viscosity_radius_ratio",
                    format!("must be finite and positive, got {r:?}"),
                ));
            }
        }
        if let Some(r) = m.rigid_strength {
            if !(r.is_finite() && r > 0.0) {
                return Err(fail(
                    "multigrid.rigid_strength",
                    format!("must be finite and positive, got {r:?}"),
                ));
            }
        }
        if let Some(r) = m.inclusion_rim_strength {
            if !(r.is_finite() && r > 0.0) {
                return Err(fail(
                    "multigrid.inclusion_rim_strength",
                    format!("must be finite and positive, got {r:?}"),
                ));
            }
        }
        if let Some(r) = m.inclusion_split_rows {
            let limit = super::inclusion_blocks::MAX_BLOCK_ROWS;
            if r > limit {
                return Err(fail(
                    "multigrid.inclusion_split_rows",
                    format!(
                        "must be at most {limit} (the rows of a dense inclusion block), got {r}"
                    ),
                ));
            }
        }
        if let Some(r) = m.inclusion_dense_rows {
            let limit = super::inclusion_blocks::MAX_BLOCK_ROWS;
            if r > limit {
                return Err(fail(
                    "multigrid.inclusion_dense_rows",
                    format!(
                        "must be at most {limit} (a dense factor of more rows costs minutes), \
                         got {r}"
                    ),
                ));
            }
        }
        if let Some(split) = &m.first_aggregate_split {
            let key = "multigrid.first_aggregate_split";
            // Powers of two: the coarser levels merge 2 nodes per axis, so the sub-cells of a
            // cell meet again after log2(s) levels and the cells' aggregates follow.
            if let Some(bad) = split.values().iter().find(|s| ![1, 2, 4].contains(*s)) {
                return Err(fail(
                    key,
                    format!("every split must be 1, 2 or 4, got {bad}"),
                ));
            }
            if let AggregateSplit::Axes(v) = split {
                if !(2..=3).contains(&v.len()) {
                    return Err(fail(
                        key,
                        format!(
                            "one split per axis ([sx, sy] or [sx, sy, sz]) or a single number, \
                             got {} values",
                            v.len()
                        ),
                    ));
                }
            }
        }
        if let Some(r) = m.chebyshev_ratio {
            if !(r.is_finite() && r > 1.0) {
                return Err(fail(
                    "multigrid.chebyshev_ratio",
                    format!("must be finite and > 1, got {r:?}"),
                ));
            }
        }
        Ok(())
    }
}
