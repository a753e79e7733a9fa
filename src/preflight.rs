//! Checks of a set-up before it runs, so that a case which cannot work fails in a second with
//! an input error rather than after hours (or by exhausting the machine's memory):
//! - the memory a case needs, estimated by component ([`crate::memory`]) from the particle
//!   count of its blocks, its radii and its solver, before any particle is generated;
//! - particles generated on top of each other (any two blocks, fluid or wall, overlapping),
//!   which would give huge pressures in the first step or count a wall twice; refused, or
//!   merged on request (`overlap = "merge"`);
//! - a time step beyond the explicit surface force's capillary limit (a warning only: a
//!   viscous liquid carries it, see [`capillary_time_step`]).

use crate::case::{resolve_coords, BlockKind, BlockSpec, Case, MaterialSpec};
use crate::error::InputError;
use crate::memory::{self, EstimateInput, InclusionFactors, SolverExtras};
use crate::multigrid::{material_contrast, ContrastSetting, MultigridParams};
use crate::sysinfo::available_memory;
use crate::vecd::Vector;

/// Particles of one lattice-filled box [lo, hi] at spacing l, in floating point so that an
/// absurd case (spacing 1e-9 over metres) counts without overflowing.
pub fn box_count(lo: &[f64], hi: &[f64], l: f64) -> f64 {
    lo.iter()
        .zip(hi)
        .map(|(a, b)| ((b - a) / l - 0.5 - 1e-9).ceil().max(0.0))
        .product()
}

/// Estimated peak bytes of `mph run` with the recommended solver and frames: the total of
/// [`memory::estimate`] for a case given only its particle counts and radii (in spacings).
pub fn memory_estimate(n_fluid: f64, n_wall: f64, dim: usize, rc_ratio: f64, hp_ratio: f64) -> f64 {
    memory::estimate(&EstimateInput {
        n_fluid,
        n_wall,
        dimension: dim,
        method: crate::solver::Method::SaChebMgcg,
        operator: crate::solver::OperatorMode::Assembled,
        rc_ratio,
        hp_ratio,
        skin_ratio: crate::neighbor::VERLET_SKIN_RATIO,
        run: true,
        frames: true,
    })
    .total()
}

/// The multigrid parameters a case will solve with, the contrast response applied as the
/// set-up applies it, but from the materials of its fluid blocks (the check runs before any
/// particle exists). None: a solver without multigrid.
pub fn planned_multigrid(case: &Case, dim: usize) -> Option<MultigridParams> {
    let mut p = crate::solver::multigrid_params(case.solver.method, &case.multigrid)?;
    let contrast = material_contrast(
        fluid_materials(case).map(|m| (m.newtonian_viscosity(), m.bulk_viscosity)),
    );
    let setting = ContrastSetting {
        dimension: dim,
        assembled: case.solver.operator.is_assembled(),
    };
    // The line is the set-up's to print.
    let _ = p.respond_to_contrast(contrast, setting, &case.multigrid);
    Some(p)
}

/// The material of each lattice-filled fluid block (a block naming no known material is the
/// set-up's error to report, not this estimate's).
fn fluid_blocks(case: &Case) -> impl Iterator<Item = (&BlockSpec, &MaterialSpec)> {
    case.blocks
        .iter()
        .filter(|b| b.kind == BlockKind::Fluid)
        .filter_map(|b| {
            let m = case.materials.iter().find(|m| m.name == b.material)?;
            Some((b, m))
        })
}

fn fluid_materials(case: &Case) -> impl Iterator<Item = &MaterialSpec> {
    fluid_blocks(case).map(|(_, m)| m)
}

/// Block rows of an inclusion's block per particle of the inclusion: the stiff group and
/// the rim its couplings reach ([`crate::multigrid::inclusion_blocks`]); measured 318 / 125
/// = 2.544 at l = 0.04 and 68,696 / 27,000 = 2.544 at l = 0.02 on `cases/inclusions_3d.toml`.
pub const INCLUSION_BLOCK_GROWTH: f64 = 2.544;

/// The inclusions' sparse factors a case will hold with `multigrid.inclusion_blocks`: one
/// block per lattice-filled fluid block whose material is stiff (its shear or bulk
/// viscosity at least `multigrid.contrast_threshold` times the softest fluid material's),
/// of [`INCLUSION_BLOCK_GROWTH`] rows per particle, left out above
/// [`crate::multigrid::inclusion_blocks::MAX_SPARSE_BLOCK_ROWS`] as the build leaves them.
/// The bound it assumes: inclusion blocks that touch are separate groups here (the build
/// would merge them into one larger block, whose factor costs more than the two).
pub fn inclusion_factors(case: &Case, dim: usize, spacing: f64) -> InclusionFactors {
    let Some(p) = planned_multigrid(case, dim) else {
        return InclusionFactors::default();
    };
    if !p.inclusion_blocks || !case.solver.operator.is_assembled() {
        return InclusionFactors::default();
    }
    let softest = |f: fn(&MaterialSpec) -> f64| {
        fluid_materials(case)
            .map(f)
            .filter(|v| *v > 0.0)
            .fold(f64::INFINITY, f64::min)
    };
    let (mu0, lambda0) = (
        softest(MaterialSpec::newtonian_viscosity),
        softest(|m| m.bulk_viscosity),
    );
    let t = case.wall_thickness();
    let max_rows = crate::multigrid::inclusion_blocks::MAX_SPARSE_BLOCK_ROWS as f64;
    let rows = fluid_blocks(case).filter_map(|(b, m)| {
        let stiff = m.newtonian_viscosity() >= p.contrast_threshold * mu0
            || m.bulk_viscosity >= p.contrast_threshold * lambda0;
        if !stiff || b.file.is_some() {
            return None;
        }
        let lo = resolve_coords(&b.min, t).ok()?;
        let hi = resolve_coords(&b.max, t).ok()?;
        let rows = INCLUSION_BLOCK_GROWTH * box_count(&lo, &hi, spacing);
        (rows <= max_rows).then_some(rows)
    });
    InclusionFactors::of_blocks(rows, dim)
}

/// Share of the available memory a run may plan to use: the estimate is within about
/// ±20 % of the measured peak (tests/integration/first_hour_memory.rs), and the machine needs room for
/// the page cache of the files the run writes and for whatever else starts meanwhile.
pub const MEMORY_SAFETY: f64 = 0.8;

/// Refuses a case whose estimated memory exceeds [`MEMORY_SAFETY`] of the available
/// memory, naming the spacing that would fit, or (checked second, as the less telling
/// reason) whose particle count does not fit the 32-bit particle indices.
pub fn check_memory(
    file: &str,
    spacing: f64,
    input: &EstimateInput,
    extras: &SolverExtras,
) -> Result<(), InputError> {
    let n = input.n_fluid + input.n_wall;
    let n_fluid = input.n_fluid;
    let need = memory::estimate_with(input, extras);
    let bytes = need.total();
    let gb = |b: f64| b / 1e9;
    if let Some(avail) = available_memory() {
        let usable = MEMORY_SAFETY * avail;
        if bytes > usable {
            // Everything but the baseline and the inclusions' factors scales with the
            // particle count, ∝ l^-D; the factors as their blocks' fill, ∝ l^-(1.70 D)
            // (`memory::sparse_factor_bytes`): the spacing where the sum fits, by bisection
            // on the spacing's ratio s ≥ 1.
            let d = input.dimension as f64;
            let factors =
                extras.inclusion_factors.kept + extras.inclusion_factors.largest_transient;
            let linear = need.total() - need.baseline - factors;
            let at = |s: f64| {
                need.baseline
                    + linear * s.powf(-d)
                    + factors * s.powf(-memory::FACTOR_FILL_EXPONENT * d)
            };
            let (mut lo, mut hi) = (1.0f64, 2.0f64);
            while at(hi) > usable && hi < 1e6 {
                (lo, hi) = (hi, 2.0 * hi);
            }
            for _ in 0..60 {
                let mid = 0.5 * (lo + hi);
                if at(mid) > usable {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            let fit = spacing * hi * 1.01;
            let parts: Vec<String> = need
                .components()
                .iter()
                .filter(|(_, b)| *b > 0.0)
                .map(|(name, b)| format!("{name} {:.1}", gb(*b)))
                .collect();
            return Err(InputError::new(
                file,
                Some("spacing"),
                format!(
                    "the case needs about {:.1} GB ({n:.3e} particles, {n_fluid:.3e} fluid; \
                     GB by component: {}), but only {:.1} GB of memory is available \
                     ({:.0} % of the {:.1} GB free may be planned for); a spacing of \
                     {fit:.2e} or coarser would fit (now {spacing:e}), or use smaller blocks",
                    gb(bytes),
                    parts.join(", "),
                    gb(usable),
                    MEMORY_SAFETY * 100.0,
                    gb(avail)
                ),
            ));
        }
    }
    if n >= f64::from(u32::MAX) {
        return Err(InputError::new(
            file,
            Some("spacing"),
            format!(
                "the blocks would hold {n:.3e} particles, more than the 2^32 particle indices \
                 allow (estimated memory {:.3e} GB); use a coarser spacing or smaller blocks",
                gb(bytes)
            ),
        ));
    }
    Ok(())
}

/// Two generated particles closer than this many spacings overlap (lattice neighbours are 1
/// spacing apart, so only blocks filled on top of each other come this close; adjacent
/// blocks, whose facing layers are l apart, are never flagged).
pub const OVERLAP_FRACTION: f64 = 0.5;

/// What to do with overlapping particles (`overlap` in the case: `refuse` or `merge`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OverlapPolicy {
    /// Refuse the case (exit 2), naming both blocks and the overlap region.
    #[default]
    Refuse,
    /// Keep the earlier particle (the earlier block's) at each position, drop the other.
    Merge,
}

/// How blocks are named in messages: `wall block 2 ("floor")`.
fn block_label(blocks: &[BlockSpec], b: usize) -> String {
    let Some(block) = blocks.get(b) else {
        return format!("block {b}");
    };
    let kind = block.kind.name();
    match &block.name {
        Some(name) => format!("{kind} block {b} ({name:?})"),
        None => format!("{kind} block {b}"),
    }
}

/// Finds particles closer than [`OVERLAP_FRACTION`] · `spacing` to an earlier particle, in
/// O(N): a hash of cells as wide as that distance, so a close pair lies in neighbouring
/// cells. `block_of[i]` is the block particle i was generated from (particles in block
/// order). With [`OverlapPolicy::Refuse`] the first pair of blocks that overlap is refused:
/// both blocks, how many particles and the bounding box of the coincident ones. With
/// [`OverlapPolicy::Merge`] returns the particles to keep (each close to no earlier kept
/// one) — `None` when nothing overlaps.
///
/// Distances are Euclidean in the unwrapped coordinates (a periodic image is not looked at).
pub fn find_overlaps<const D: usize>(
    file: &str,
    x: &[Vector<D>],
    block_of: &[usize],
    blocks: &[BlockSpec],
    spacing: f64,
    policy: OverlapPolicy,
) -> Result<Option<Vec<bool>>, InputError> {
    use std::collections::HashMap;
    let limit = OVERLAP_FRACTION * spacing;
    let cell =
        |p: &Vector<D>| -> [i64; D] { std::array::from_fn(|k| (p[k] / limit).floor() as i64) };
    // Kept particles by cell, as linked lists: head per cell, next per particle.
    let mut head: HashMap<[i64; D], u32> = HashMap::with_capacity(x.len());
    let mut next = vec![u32::MAX; x.len()];
    let mut keep = vec![true; x.len()];
    let mut any = false;
    // Refusal: the first overlapping block pair, its count, box and closest pair.
    let mut pair: Option<(usize, usize)> = None;
    let mut count = 0usize;
    let mut lo = [f64::INFINITY; D];
    let mut hi = [f64::NEG_INFINITY; D];
    let mut closest: Option<(usize, usize, f64)> = None;
    let offsets = 3usize.pow(D as u32);
    for i in 0..x.len() {
        let c = cell(&x[i]);
        let mut close_to: Option<(usize, f64)> = None;
        for o in 0..offsets {
            let mut key = c;
            let mut rem = o;
            for k in 0..D {
                key[k] += (rem % 3) as i64 - 1;
                rem /= 3;
            }
            let mut j = head.get(&key).copied().unwrap_or(u32::MAX);
            while j != u32::MAX {
                let r = crate::vecd::norm(&crate::vecd::sub(&x[i], &x[j as usize]));
                if r < limit && close_to.is_none_or(|(_, best)| r < best) {
                    close_to = Some((j as usize, r));
                }
                j = next[j as usize];
            }
        }
        if let Some((j, r)) = close_to {
            any = true;
            match policy {
                OverlapPolicy::Merge => {
                    keep[i] = false;
                    continue;
                }
                OverlapPolicy::Refuse => {
                    let this = (block_of[j], block_of[i]);
                    if pair.is_none() {
                        pair = Some(this);
                    }
                    if pair == Some(this) {
                        count += 1;
                        for p in [&x[i], &x[j]] {
                            for k in 0..D {
                                lo[k] = lo[k].min(p[k]);
                                hi[k] = hi[k].max(p[k]);
                            }
                        }
                        if closest.is_none_or(|(_, _, best)| r < best) {
                            closest = Some((j, i, r));
                        }
                    }
                }
            }
        }
        next[i] = head.insert(c, i as u32).unwrap_or(u32::MAX);
    }
    if let (Some((a, b)), Some((j, i, r))) = (pair, closest) {
        let same = if a == b {
            format!(
                "{} has particles on top of each other",
                block_label(blocks, a)
            )
        } else {
            format!(
                "{} overlaps {}",
                block_label(blocks, a),
                block_label(blocks, b)
            )
        };
        return Err(InputError::new(
            file,
            Some(&format!("block.{a}")),
            format!(
                "{same}: {count} particle(s) of block {b} lie closer than {OVERLAP_FRACTION} \
                 spacings to one of block {a}, in the box {lo:?} to {hi:?} (closest: \
                 particles at {:?} and {:?} are {:.3} spacings apart); move or shrink a \
                 block so they only touch, or set overlap = \"merge\" to keep block {a}'s \
                 particle at each shared position",
                x[j],
                x[i],
                r / spacing
            ),
        ));
    }
    Ok(any.then_some(keep))
}

/// The capillary time-step limit of one liquid (docs/method.md §4.4, "Time step").
#[derive(Debug, Clone, PartialEq)]
pub struct CapillaryLimit {
    /// The fluid material it is for.
    pub material: String,
    /// Δt_σ = √(ρ l³ / (2πσ)) (s): the inviscid limit.
    pub inviscid: f64,
    /// τ_μ = 8 μ l / (π σ) (s): the limit the implicit viscosity alone would allow.
    pub viscous: f64,
    /// Δt_cap = ½ (τ_μ + √(τ_μ² + 4 Δt_σ²)) (s).
    pub limit: f64,
}

/// The smallest capillary limit over the materials of the fluid blocks, or `None` without
/// surface tension. The surface force is explicit, so the shortest capillary wave the
/// particles carry (wavelength 2l, k = π/l, ω² = σk³/ρ) limits the step. Brackbill's
/// Δt_σ = √(ρl³/(2πσ)) is within 11 % of that wave's explicit limit 2/ω, and the runs of
/// docs/method.md §4.4 become unstable between 2 and 4 Δt_σ without viscosity. The implicit
/// viscosity damps the wave at γ = 4νk² (the amplitude decays at 2νk²), which extends the
/// limit of x'' = −ω²x − γx' (damping implicit, force explicit) from ω²Δt² < 4 to
/// ω²Δt² < 4 + 2γΔt: Δt < (γ + √(γ² + 4ω²))/ω², i.e. Δt_cap above with τ_μ = 2γ/ω² and
/// 4/ω² rounded to Δt_σ². Δt_cap is Δt_σ for weak viscosity (τ_μ ≪ Δt_σ, a grid-scale
/// Ohnesorge number μ/√(ρσl) ≪ 1) and τ_μ when viscosity damps the capillary waves
/// (τ_μ ≫ Δt_σ). σ is the largest of the case (a neighbour's coefficient enters a
/// particle's force as much as its own).
pub fn capillary_time_step(case: &Case) -> Option<CapillaryLimit> {
    let sigma = case
        .materials
        .iter()
        .map(|m| m.surface_tension)
        .fold(0.0, f64::max);
    if sigma <= 0.0 {
        return None;
    }
    let l = case.spacing;
    case.materials
        .iter()
        .filter(|m| {
            case.blocks
                .iter()
                .any(|b| b.kind == BlockKind::Fluid && b.material == m.name)
        })
        .map(|m| {
            let inviscid = (m.density * l.powi(3) / (2.0 * std::f64::consts::PI * sigma)).sqrt();
            // A viscoplastic material counts as inviscid here (newtonian_viscosity is 0): its
            // yielded μ can fall far below its plateau where the fluid shears, so only the
            // inviscid limit is safe.
            let viscous = 8.0 * m.newtonian_viscosity() * l / (std::f64::consts::PI * sigma);
            CapillaryLimit {
                material: m.name.clone(),
                inviscid,
                viscous,
                limit: 0.5 * (viscous + (viscous * viscous + 4.0 * inviscid * inviscid).sqrt()),
            }
        })
        .min_by(|a, b| a.limit.total_cmp(&b.limit))
}

/// The warning printed at start-up when `time_step` exceeds [`capillary_time_step`]: a few
/// times beyond it the explicit surface force is unstable (measured in docs/method.md §4.4).
pub fn capillary_warning(case: &Case, file: &str) -> Option<String> {
    let c = capillary_time_step(case)?;
    let dt = case.time_step;
    (dt > c.limit).then(|| {
        format!(
            "{file}: time_step = {dt:e} s exceeds the capillary limit {:.3e} s of material \
             {:?} ({:.1}×): the surface force is explicit, Δt_σ = √(ρl³/(2πσ)) = {:.3e} s, \
             and its viscosity extends that only to ½(τ_μ + √(τ_μ² + 4Δt_σ²)) with \
             τ_μ = 8μl/(πσ) = {:.3e} s; within a few times the limit particle-scale \
             capillary waves grow (reduce time_step)",
            c.limit,
            c.material,
            dt / c.limit,
            c.inviscid,
            c.viscous
        )
    })
}
