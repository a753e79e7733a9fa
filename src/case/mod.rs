//! The case format (TOML): geometry as axis-aligned blocks filled on the particle lattice,
//! materials, gravity, radius ratios, solver and output settings. All quantities in SI units.
//!
//! Loading applies `--set key=value` overrides (dotted paths) before deserialising, rejects
//! unknown keys, and validates every value; errors name the file, the key and the problem.

use crate::error::InputError;
pub use crate::multigrid::MultigridOverrides;
pub use crate::simulation::InitialGuess;
pub use crate::solver::Method;
use serde::{Deserialize, Serialize};
use std::path::Path;

/// A whole case, as read from the TOML file after `--set` overrides.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Case {
    /// Case name, used for the default output directory `out/<name>`. Default: file stem.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    /// Number of space dimensions, 2 or 3.
    pub dimension: usize,
    /// Particle spacing l (m).
    pub spacing: f64,
    /// Time step Δt (s).
    pub time_step: f64,
    /// Simulated end time (s).
    pub end_time: f64,
    /// Simulated time between VTK frames (s); 0 = no frames.
    #[serde(default)]
    pub output_interval: f64,
    /// Gravity vector (m/s²), `dimension` components.
    pub gravity: Vec<f64>,
    /// h_p / l, radius of density and pressure interactions over spacing.
    #[serde(default = "default_pressure_radius_ratio")]
    pub pressure_radius_ratio: f64,
    /// h_v / l, radius of shear-viscosity interactions over spacing.
    #[serde(default = "default_viscosity_radius_ratio")]
    pub viscosity_radius_ratio: f64,
    /// Wall thickness t in particle layers; block coordinates may refer to t (see [`Coord`]).
    #[serde(default = "default_wall_layers")]
    pub wall_layers: u32,
    /// s / l, the skin of the Verlet candidate lists over spacing (0 = search afresh every
    /// step): candidates within the cutoff plus s serve until a particle has moved s/2.
    /// Faster neighbour lists for more memory (docs/performance.md, "Session 8: neighbours").
    #[serde(
        default = "default_verlet_skin_ratio",
        skip_serializing_if = "is_default_verlet_skin_ratio"
    )]
    pub verlet_skin_ratio: f64,
    /// h_a / l, radius of the surface-tension attraction over spacing (only read when a
    /// material has `surface_tension`).
    #[serde(
        default = "default_attraction_radius_ratio",
        skip_serializing_if = "is_default_attraction_radius_ratio"
    )]
    pub attraction_radius_ratio: f64,
    /// `[[wetting]]`: the attraction ratio of pairs of materials (1 when not listed).
    #[serde(default, rename = "wetting", skip_serializing_if = "Vec::is_empty")]
    pub wetting: Vec<WettingSpec>,
    /// Linear solver settings.
    #[serde(default)]
    pub solver: SolverParams,
    /// `[multigrid]`: overrides of the multigrid preset chosen by `solver.method`.
    #[serde(default, skip_serializing_if = "MultigridOverrides::is_empty")]
    pub multigrid: MultigridOverrides,
    /// Optional fixed domain, needed for periodic directions.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub domain: Option<DomainSpec>,
    /// `[guards]`: run-time checks that stop (or warn about) a run going wrong.
    #[serde(default)]
    pub guards: GuardsSpec,
    /// `[output]`: optional extra outputs of a run.
    #[serde(default, skip_serializing_if = "OutputSpec::is_default")]
    pub output: OutputSpec,
    /// Materials, referred to by name from the blocks.
    #[serde(rename = "material")]
    pub materials: Vec<MaterialSpec>,
    /// Blocks of particles (fluid or wall).
    #[serde(rename = "block")]
    pub blocks: Vec<BlockSpec>,
    /// Particles of two blocks closer than half a spacing: `"refuse"` (default: exit 2,
    /// naming both blocks) or `"merge"` (keep the earlier block's particle, drop the other).
    #[serde(default, skip_serializing_if = "is_default_overlap")]
    pub overlap: crate::preflight::OverlapPolicy,
}

fn is_default_overlap(v: &crate::preflight::OverlapPolicy) -> bool {
    *v == crate::preflight::OverlapPolicy::default()
}

fn default_pressure_radius_ratio() -> f64 {
    1.75
}
fn default_viscosity_radius_ratio() -> f64 {
    3.5
}
fn default_wall_layers() -> u32 {
    4
}
fn default_verlet_skin_ratio() -> f64 {
    crate::neighbor::VERLET_SKIN_RATIO
}
fn is_default_verlet_skin_ratio(v: &f64) -> bool {
    *v == default_verlet_skin_ratio()
}
fn default_attraction_radius_ratio() -> f64 {
    3.5
}
fn is_default_attraction_radius_ratio(v: &f64) -> bool {
    *v == default_attraction_radius_ratio()
}
fn is_zero(v: &f64) -> bool {
    *v == 0.0
}

/// `[solver]`: which linear solver and when to stop. The named choices are enums, so an
/// unknown name is a deserialisation error (naming the key and listing the allowed values)
/// from serde alone; the names in the file are the serde names of the variants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SolverParams {
    /// `cg`, `jacobi-cg`, `mgcg`, `sa-cheb-mgcg` or `patch-mgcg` (see [`Method`]).
    #[serde(default = "default_method")]
    pub method: Method,
    /// Stop when ‖r‖₂/‖b‖₂ < tolerance.
    #[serde(default = "default_tolerance")]
    pub tolerance: f64,
    /// Give up (run failure, exit 3) after this many iterations.
    #[serde(default = "default_max_iterations")]
    pub max_iterations: usize,
    /// `previous` (the previous velocity, the paper's choice), `zero`, `extrapolate`
    /// (2 u_n − u_{n−1}) or `quadratic` (3 u_n − 3 u_{n−1} + u_{n−2}).
    #[serde(default)]
    pub initial_guess: InitialGuess,
    /// What a step whose solve does not reach the tolerance does (see [`OnSolverFailure`]).
    #[serde(default)]
    pub on_solver_failure: OnSolverFailure,
    /// `assembled` (A stored every step) or `streamed` (A never stored: see
    /// [`OperatorMode`](crate::solver::OperatorMode)).
    /// Not written when it is the default, so the case files written so far stay as they were.
    #[serde(
        default,
        skip_serializing_if = "crate::solver::OperatorMode::is_default"
    )]
    pub operator: crate::solver::OperatorMode,
}

/// `solver.on_solver_failure`: what a step whose solve does not reach the tolerance does.
/// A non-finite solution always stops.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum OnSolverFailure {
    /// Exit 3, after writing the last good frame and a checkpoint.
    #[default]
    Stop,
    /// Go on with the last iterate (the row in `steps.csv` says `converged = 0`).
    Continue,
}

fn default_method() -> Method {
    Method::JacobiCg
}
fn default_tolerance() -> f64 {
    1e-6
}
fn default_max_iterations() -> usize {
    20_000
}

impl Default for SolverParams {
    fn default() -> Self {
        Self {
            method: default_method(),
            tolerance: default_tolerance(),
            max_iterations: default_max_iterations(),
            initial_guess: InitialGuess::default(),
            on_solver_failure: OnSolverFailure::default(),
            operator: Default::default(),
        }
    }
}

/// `[guards]`: checks after every step for the ways a particle run goes wrong without a
/// NaN: particles leaving the domain, fluid penetrating walls, Δt too large for the flow.
/// The defaults never fire on the shipped dam breaks (README, "When a run fails").
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GuardsSpec {
    /// `stop` (exit 3 with a checkpoint) or `warn` (one message per guard, run goes on).
    #[serde(default)]
    pub action: GuardAction,
    /// Largest allowed Courant number Δt · max|u| / l.
    #[serde(default = "default_cfl_limit")]
    pub cfl_limit: f64,
    /// A fluid particle closer to a wall particle than this many spacings has penetrated
    /// the wall (0 turns the check off).
    #[serde(default = "default_wall_distance")]
    pub wall_distance: f64,
    /// Without a `[domain]`, particles must stay in the initial bounding box of all
    /// particles grown by this multiple of its size on every side.
    #[serde(default = "default_domain_margin")]
    pub domain_margin: f64,
}

/// `guards.action`: what a guard that fires does.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum GuardAction {
    /// Exit 3 with a checkpoint.
    #[default]
    Stop,
    /// One message per guard; the run goes on.
    Warn,
}
fn default_cfl_limit() -> f64 {
    1.0
}
fn default_wall_distance() -> f64 {
    0.25
}
fn default_domain_margin() -> f64 {
    1.0
}

impl Default for GuardsSpec {
    fn default() -> Self {
        Self {
            action: GuardAction::default(),
            cfl_limit: default_cfl_limit(),
            wall_distance: default_wall_distance(),
            domain_margin: default_domain_margin(),
        }
    }
}

/// `[output]`: extra outputs of `mph run` (the quick-look `final.png` is always written).
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct OutputSpec {
    /// Also draw every frame as `images/particles_<step>.png` at the end of the run.
    #[serde(default)]
    pub frame_images: bool,
}

impl OutputSpec {
    pub fn is_default(&self) -> bool {
        *self == Self::default()
    }
}

/// `[domain]`: a fixed box; periodic along the flagged axes (minimum-image distances).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DomainSpec {
    pub min: Vec<Coord>,
    pub max: Vec<Coord>,
    #[serde(default)]
    pub periodic: Vec<bool>,
}

/// `[[material]]`: per-particle physical constants.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct MaterialSpec {
    pub name: String,
    /// ρ (kg/m³).
    pub density: f64,
    /// μ (Pa·s) of a Newtonian material; a viscoplastic one gives `viscosity` instead.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shear_viscosity: Option<f64>,
    /// A strain-rate dependent viscosity in place of `shear_viscosity` (docs/method.md §4.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub viscosity: Option<ViscositySpec>,
    /// λ (Pa·s).
    pub bulk_viscosity: f64,
    /// κ (Pa).
    pub bulk_modulus: f64,
    /// σ (N/m): the surface tension of the material against empty space. A wall's σ is
    /// its own surface energy; with equal σ on liquid and wall the `[[wetting]]` ratio sets
    /// the contact angle.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub surface_tension: f64,
}

impl MaterialSpec {
    /// μ of a Newtonian material (Pa·s); 0 for a viscoplastic one (its μ is per particle).
    pub fn newtonian_viscosity(&self) -> f64 {
        self.shear_viscosity.unwrap_or(0.0)
    }
}

/// `viscosity = { model = "herschel-bulkley", … }` of a `[[material]]`: the
/// Herschel–Bulkley–Papanastasiou law with a Mohr–Coulomb yield stress,
/// μ = K (γ̇ + ε)^{n−1} + τ_y (1 − exp(−m (γ̇ + ε))) / (γ̇ + ε), τ_y = c + tan φ · max(p, 0).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "model", rename_all = "kebab-case", deny_unknown_fields)]
pub enum ViscositySpec {
    #[serde(alias = "herschel_bulkley")]
    HerschelBulkley {
        /// K (Pa·sⁿ): the viscosity of a Newtonian material when n = 1 and τ_y = 0.
        consistency: f64,
        /// n (> 0): 1 Bingham, < 1 shear thinning, > 1 shear thickening.
        #[serde(default = "one")]
        flow_index: f64,
        /// c (Pa): the yield stress at zero pressure (Mohr–Coulomb cohesion).
        #[serde(default)]
        yield_stress: f64,
        /// φ (degrees, in [0, 90)): the yield stress grows by tan φ per Pa of pressure.
        #[serde(default)]
        friction_angle: f64,
        /// Papanastasiou's m (s): the plug's viscosity is K + m τ_y; needed (> 0) with a
        /// yield stress. Larger is closer to the ideal plastic but stiffer.
        #[serde(default)]
        regularisation: f64,
    },
}

fn one() -> f64 {
    1.0
}

/// `[[wetting]]`: the weight r of each material's particles in the other's attraction sums
/// (1 = as its own kind: full wetting; 0 = no attraction; docs/method.md §4.4).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct WettingSpec {
    /// The two material names.
    pub materials: Vec<String>,
    /// r in [0, 1], the same both ways.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ratio: Option<f64>,
    /// Or the contact angle θ in degrees, [0, 180], for a liquid and a wall of equal σ:
    /// r = 1 − sin(θ/2), the law cos θ = 1 − 2(1 − r)² (docs/method.md §4.4).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub contact_angle: Option<f64>,
}

impl WettingSpec {
    /// The ratio r, given or converted from the contact angle (validated: one of them).
    pub fn ratio(&self) -> f64 {
        match (self.ratio, self.contact_angle) {
            (Some(r), _) => r,
            (None, Some(a)) => crate::physics::terms::surface_tension::law_ratio(a),
            (None, None) => 1.0,
        }
    }
}

/// What a block's particles are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BlockKind {
    Fluid,
    Wall,
}

impl BlockKind {
    /// The name in a case file (`fluid`, `wall`), for messages.
    pub fn name(self) -> &'static str {
        variant_names::<BlockKind>()[self as usize]
    }
}

/// `[[block]]`: an axis-aligned box filled with particles at (k + ½) l from its lower corner.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct BlockSpec {
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub name: Option<String>,
    pub kind: BlockKind,
    /// Name of a `[[material]]`.
    pub material: String,
    /// Box corners; not given when the particles come from `file`.
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub min: Vec<Coord>,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub max: Vec<Coord>,
    /// Instead of `min`/`max`: a particle list (CSV with header `x,y,vx,vy` or
    /// `x,y,z,vx,vy,vz`, see `io::particle_list`), relative to the case file's directory.
    /// Loading a case file makes the path absolute, so the resolved `case.toml` of a run
    /// still finds it. Wall particles take their velocity from the block's rigid motion.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub file: Option<String>,
    /// Fluid: initial velocity. Wall: translation velocity of the rigid wall (m/s).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub velocity: Option<Vec<f64>>,
    /// Wall only: angular velocity (rad/s) — 1 component (about z) in 2D, 3 in 3D.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub angular_velocity: Option<Vec<f64>>,
    /// Wall only: centre of rotation at t = 0 (m); it moves with `velocity`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub center: Option<Vec<Coord>>,
}

/// A coordinate: a number (m), or a string that adds a multiple of the wall thickness
/// t = wall_layers · spacing, e.g. `"-t"`, `"0.06+t"`, `"0.04-2t"`. This keeps walls a fixed
/// number of layers thick when `spacing` is overridden.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum Coord {
    Value(f64),
    Expr(String),
}

mod coord;
mod load;
mod validate;

pub use coord::resolve_coords;
pub use load::{
    blame_overrides, from_serde_name, load_case, parse_case, resolve_block_files, variant_names,
};
