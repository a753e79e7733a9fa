//! Memory by component: what a run's data structures hold (measured from their `Vec`s) and
//! what a case will need (estimated before a particle exists, from constants measured that
//! way). The pre-flight check refuses a case whose estimate does not fit the machine.

use crate::case::Case;
use crate::simulation::Simulation;
use crate::solver::{Method, OperatorMode};

/// Heap bytes a `Vec` holds: its capacity, not its length (what the allocator handed out).
pub fn vec_bytes<T>(v: &Vec<T>) -> usize {
    v.capacity() * std::mem::size_of::<T>()
}

/// Bytes by component, measured from a run's data structures or estimated for a case.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MemoryUse {
    /// Particle state, background cells, fluid row numbering (and, in a run, the copy of
    /// the state kept to fall back to when a step fails).
    pub particles: f64,
    /// Neighbour lists and the per-entry kernel values computed from them.
    pub neighbours: f64,
    /// The system: A (full block CSR), its upper-triangle copy for the solve (or the
    /// triangle alone and its lower index, `assembled-upper`), b, and the per-particle and
    /// per-edge assembly arrays.
    pub operator: f64,
    /// The multigrid hierarchy (transfers, coarse operators, smoothers, cycle work vectors);
    /// zero for CG and Jacobi-CG.
    pub hierarchy: f64,
    /// Krylov and solver vectors: CG's four, the Jacobi diagonal, initial guesses.
    pub vectors: f64,
    /// Temporaries of writing a frame (positions, velocities and integer arrays widened for
    /// the VTU file); zero without frames.
    pub output: f64,
    /// The process itself: code, thread stacks, allocator (estimate only).
    pub baseline: f64,
}

impl MemoryUse {
    pub fn total(&self) -> f64 {
        self.particles
            + self.neighbours
            + self.operator
            + self.hierarchy
            + self.vectors
            + self.output
            + self.baseline
    }

    /// The components as (name, bytes), in the order of `mph bench`'s table and bench.csv.
    pub fn components(&self) -> [(&'static str, f64); 6] {
        [
            ("particles", self.particles),
            ("neighbours", self.neighbours),
            ("operator", self.operator),
            ("hierarchy", self.hierarchy),
            ("vectors", self.vectors),
            ("output", self.output),
        ]
    }
}

/// Measures what a simulation's data structures hold now (after a step: every buffer at the
/// size the run keeps it). Transients of a step (the Galerkin products' scratch, the
/// permutation's copy) are not held and so not counted.
pub fn measure<const D: usize>(sim: &Simulation<D>) -> MemoryUse {
    let (rows_bytes, last_x_bytes) = sim.row_buffer_bytes();
    let solver = sim.solver.heap_bytes();
    MemoryUse {
        particles: (sim.particles.heap_bytes()
            + sim.grid.heap_bytes()
            + sim.fluid.heap_bytes()
            + rows_bytes) as f64,
        // The lists and the per-entry kernel values computed from them.
        neighbours: (sim.nbrs.heap_bytes() + sim.pairs.heap_bytes()) as f64,
        operator: (sim.assembly.heap_bytes() + sim.fine_operator_bytes() + solver.operator) as f64,
        hierarchy: solver.hierarchy as f64,
        vectors: (solver.vectors + last_x_bytes) as f64,
        output: 0.0,
        baseline: 0.0,
    }
}

/// What the estimate of a case depends on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EstimateInput {
    pub n_fluid: f64,
    pub n_wall: f64,
    pub dimension: usize,
    pub method: Method,
    /// How the step holds A (`solver.operator`): the matrix-free modes keep no matrix.
    pub operator: OperatorMode,
    /// Coupling radius max(2 h_p, h_v) and pressure radius h_p, in spacings.
    pub rc_ratio: f64,
    pub hp_ratio: f64,
    /// Skin of the Verlet candidate lists in spacings (`verlet_skin_ratio`; 0 = none kept).
    pub skin_ratio: f64,
    /// For `mph run`: the copy of the state kept to fall back to, and frames if the case
    /// writes them. `mph bench` has neither.
    pub run: bool,
    pub frames: bool,
}

/// What the estimate of a contrast case adds to [`EstimateInput`]'s (zero: nothing).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct SolverExtras {
    /// The cycle reads A's upper triangle rounded to f32 (`multigrid.precision = "f32"` on
    /// an assembled operator): a copy of the values beside the f64 triangle during a solve.
    pub cycle_f32: bool,
    /// The near-rigid inclusions' sparse factors (`multigrid.inclusion_blocks`), estimated
    /// from the inclusions' sizes ([`InclusionFactors::of_blocks`]); zero without.
    pub inclusion_factors: InclusionFactors,
}

/// The inclusions' sparse block factors of a case: what they keep, and the transient of
/// factoring the largest (its f64 values, beside the stored f32 ones).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct InclusionFactors {
    pub kept: f64,
    pub largest_transient: f64,
}

impl InclusionFactors {
    /// The factors of blocks of `rows` block rows each (`dimension` unknowns per row).
    pub fn of_blocks(rows: impl IntoIterator<Item = f64>, dimension: usize) -> Self {
        let mut out = Self::default();
        for r in rows {
            let bytes = sparse_factor_bytes(r * dimension as f64);
            out.kept += bytes;
            out.largest_transient = out.largest_transient.max(2.0 * bytes);
        }
        out
    }
}

/// Bytes of the stored sparse factor (f32 values, u32 indices) of an inclusion's block of
/// `n` unknowns: the power law through the two measured 3D inclusion blocks, 1.893 MB at
/// n = 954 (l = 0.04) and 64.76 MB at n = 7,632 (l = 0.02; heaptrack, 27 blocks each,
/// docs/solver.md session 15), exponent ln(34.21) / ln 8 = 1.70, and never more than n²
/// entries (a block that is one supernode stores its whole square). The exponent is
/// the measured one, above nested dissection's asymptotic 4/3 for a 3D lattice: the blocks'
/// couplings reach 3.5 spacings, so at these sizes the factor is still filling towards
/// dense. Beyond l = 0.02 it is an extrapolation, likely an over-estimate (with 4/3 the
/// l = 0.01 blocks would hold half as much: still ~28 GB for the 27 inclusions).
pub fn sparse_factor_bytes(n: f64) -> f64 {
    const AT_7632: f64 = 64.76e6;
    let dense = 4.0 * n * n;
    dense.min(AT_7632 * (n / 7632.0).powf(FACTOR_FILL_EXPONENT))
}

/// The exponent of [`sparse_factor_bytes`] in the block's unknowns.
pub const FACTOR_FILL_EXPONENT: f64 = 1.699;

/// Lattice points k ≠ 0 of the unit lattice with |k| < r: the neighbours within r (in
/// spacings) of a particle inside a block.
pub fn lattice_neighbours(dimension: usize, r: f64) -> f64 {
    let m = r.ceil() as i64;
    let mut count = 0u64;
    let zs = if dimension == 3 { -m..=m } else { 0..=0 };
    for z in zs {
        for y in -m..=m {
            for x in -m..=m {
                let d2 = (x * x + y * y + z * z) as f64;
                if d2 > 0.0 && d2 < r * r {
                    count += 1;
                }
            }
        }
    }
    count as f64
}

/// The measured constants of the estimate, one per component, `[2D, 3D]`. Measured with
/// `mph bench` (memory table: heap bytes of each component's data structures after the
/// run) on the dam breaks, 2D at l = 2.5e-4 and 1.25e-4, 3D at l = 1e-3 and 5e-4 (2–3
/// steps, sa-cheb-mgcg unless named), taking the larger of the two spacings' values; see
/// docs/performance.md, "Memory by component". Change one here when a data structure
/// shrinks, and re-measure.
pub mod per {
    /// Particle state, background cells and fluid numbering, per particle (fluid or wall).
    pub const PARTICLE: [f64; 2] = [160.0, 245.0];
    /// The run's copy of the state (x, u, u_prev, u_prev2, unwrap, kind, material, motion,
    /// id, strain, pressure) to fall back to on a failed step, per particle: counted from
    /// the field sizes (5·8·D + 25 bytes; the copy is allocated at its exact length).
    pub const SNAPSHOT: [f64; 2] = [105.0, 145.0];
    /// Neighbour lists, per list entry (a fluid particle lists its lattice neighbours
    /// within the coupling radius, a wall particle those within h_p): the neighbour index j,
    /// 4 B, of every entry actually listed, fewer near free surfaces than the lattice count.
    /// The entries within h_p add [`PRESSURE_ENTRY`]. Both are the nominal sizes times the
    /// ratio of the measured neighbour bytes (lists, kernel values, C's diagonal) to the
    /// nominal ones, [`NOMINAL_FILL`].
    pub const NEIGHBOUR_ENTRY: [f64; 2] = [4.0 * NOMINAL_FILL[0], 4.0 * NOMINAL_FILL[1]];
    /// Per lattice entry within h_p of every particle (fluid or wall): r, e and
    /// |w'(r, h_p)|, 8 (D + 2) B (32 in 2D, 40 in 3D); the entries beyond h_p keep no
    /// geometry (it is formed from the positions where it is read).
    pub const PRESSURE_ENTRY: [f64; 2] = [32.0 * NOMINAL_FILL[0], 40.0 * NOMINAL_FILL[1]];
    /// The same with the matrix-free operator, whose lists keep no unit vectors (formed
    /// from the positions, `Neighbors::set_keep_unit_vectors`): r and |w'(r, h_p)|, 16 B.
    pub const PRESSURE_ENTRY_MATRIX_FREE: [f64; 2] =
        [16.0 * NOMINAL_FILL[0], 16.0 * NOMINAL_FILL[1]];
    /// Measured neighbour bytes over the nominal 4 B per lattice entry + 8 (D + 2) B per
    /// lattice entry within h_p, above 1 where the per-particle arrays (two list starts, C's
    /// diagonal) outweigh the entries missing at free surfaces: 2D 1.056 at l = 2.5e-4,
    /// 1.064 at 1.25e-4; 3D 0.897 at 1e-3, 0.933 at 5e-4 (`mph bench`, 2–4 steps; the
    /// larger of each pair is taken).
    pub const NOMINAL_FILL: [f64; 2] = [1.064, 0.933];
    /// Verlet candidates (`verlet_skin_ratio` > 0), per lattice point within a list's
    /// radius plus the skin: the candidate j, its class and the permuted copies (docs/
    /// performance.md, "Session 8: neighbours"): measured +409 B per fluid particle in 2D at
    /// l = 1e-3, +1,779 in 3D at l = 1e-3 and +1,691 at 5e-4 (skin 0.3 l, against skin 0),
    /// 6.6 B per 3D lattice candidate; rounded up.
    pub const CANDIDATE_ENTRY: [f64; 2] = [8.5, 7.0];
    /// A (full), its upper-triangle copy, b and the assembly's per-edge arrays, per block of
    /// a fluid row with all its lattice neighbours within the coupling radius (+1 diagonal).
    pub const OPERATOR_BLOCK: [f64; 2] = [90.0, 136.0];
    /// `solver.operator = "assembled-upper"`: A's upper triangle (the only copy), the index
    /// of its lower blocks (8 B per lower block), b and the assembly's per-particle arrays.
    /// Measured with `mph bench` against the assembled mode in the same binary (operator
    /// bytes per fluid particle): 2D dam break at l = 5e-4 1,977 → 838 B (0.424×), 3D
    /// inclusions at l = 0.04 18,961 → 6,625 B (0.349×); [`OPERATOR_BLOCK`] times those
    /// ratios, rounded up (docs/solver.md, "A kept as its upper triangle only").
    pub const OPERATOR_UPPER_BLOCK: [f64; 2] = [38.5, 48.0];
    /// The f32 copy of the triangle's values (`multigrid.precision = "f32"`), per block of
    /// [`OPERATOR_UPPER_BLOCK`]: 4 D² B per stored (upper) block, about half of the full
    /// blocks, plus the product's scratch windows. 3D: measured 419 MB at l = 0.02 (20.7 M
    /// full blocks: 20.2 B each) on the 3D inclusions, rounded up; 2D: counted (8 B per full
    /// block and the windows), not measured (the 2D cases keep f64).
    pub const CYCLE_F32_BLOCK: [f64; 2] = [9.0, 20.5];
    /// `solver.operator = "matrix-free"`: the pair operator (a u32 and an f64 per h_v entry,
    /// C per h_p entry, the diagonal blocks), b and the known pressures, per lattice entry of
    /// a fluid row (+1): measured 1,145 B per fluid particle in 2D at l = 2.5e-4 and
    /// 4,477 B in 3D at l = 1e-3 (2,915 at 5e-4), sa-cheb-mgcg with an unsmoothed first
    /// transfer. The "streamed" mode keeps A's upper triangle: half of `OPERATOR_BLOCK`.
    pub const OPERATOR_MATRIX_FREE_ENTRY: [f64; 2] = [30.1, 25.0];
    /// Multigrid hierarchy per fluid particle: the paper's mgcg (piecewise-constant
    /// transfers), the smoothed prolongator (sa-cheb-mgcg), and the vertex patches of
    /// patch-mgcg (2D only; peak RSS less the Jacobi-CG run's, as its factorisation's
    /// transients exceed what it keeps: 7.7 kB kept, 13.6 kB at the peak).
    pub const HIERARCHY_MGCG: [f64; 2] = [274.0, 420.0];
    pub const HIERARCHY_SMOOTHED: [f64; 2] = [1650.0, 4800.0];
    /// The same with the first transfer unsmoothed (what the matrix-free modes require):
    /// measured 347 B (2D, l = 2.5e-4) and 501 B (3D, l = 5e-4).
    pub const HIERARCHY_UNSMOOTHED_FINE: [f64; 2] = [350.0, 510.0];
    pub const HIERARCHY_PATCH: [f64; 2] = [13600.0, 13600.0];
    /// Solver vectors per fluid particle: 7 vectors of D doubles (CG's r, z, p, q, the
    /// Jacobi diagonal or saved guess, the step's guess and solution): measured 112 / 168.
    pub const VECTORS: [f64; 2] = [112.0, 168.0];
    /// Writing a frame, per particle: positions and velocities widened to 3 doubles,
    /// material, type and id as i32, the cell types as a byte (counted from the writer).
    pub const OUTPUT: f64 = 61.0;
    /// The process with nothing to simulate: peak RSS of the 2D dam break at l = 4e-3.
    pub const BASELINE: f64 = 7.0e6;
}

/// Estimated peak memory of a run, by component (bytes).
pub fn estimate(input: &EstimateInput) -> MemoryUse {
    estimate_with(input, &SolverExtras::default())
}

/// [`estimate`] with the f32 cycle values and the inclusions' factors of `extras`.
pub fn estimate_with(input: &EstimateInput, extras: &SolverExtras) -> MemoryUse {
    let d = usize::from(input.dimension == 3);
    let n = input.n_fluid + input.n_wall;
    let fluid_entries = lattice_neighbours(input.dimension, input.rc_ratio);
    let wall_entries = lattice_neighbours(input.dimension, input.hp_ratio);
    // Every particle's entries within h_p keep their geometry and |w'(r, h_p)|.
    let pressure_entries = wall_entries;
    let candidates = if input.skin_ratio > 0.0 {
        let s = input.skin_ratio;
        input.n_fluid * lattice_neighbours(input.dimension, input.rc_ratio + s)
            + input.n_wall * lattice_neighbours(input.dimension, input.hp_ratio + s)
    } else {
        0.0
    };
    let hierarchy = match input.method {
        Method::Cg | Method::JacobiCg => 0.0,
        Method::Mgcg => per::HIERARCHY_MGCG[d],
        Method::SaChebMgcg if !input.operator.is_assembled() => per::HIERARCHY_UNSMOOTHED_FINE[d],
        Method::SaChebMgcg => per::HIERARCHY_SMOOTHED[d],
        Method::PatchMgcg => per::HIERARCHY_PATCH[d],
    };
    let snapshot = if input.run { per::SNAPSHOT[d] } else { 0.0 };
    MemoryUse {
        particles: n * (per::PARTICLE[d] + snapshot),
        neighbours: per::NEIGHBOUR_ENTRY[d]
            * (input.n_fluid * fluid_entries + input.n_wall * wall_entries)
            + match input.operator {
                OperatorMode::MatrixFree => per::PRESSURE_ENTRY_MATRIX_FREE[d],
                _ => per::PRESSURE_ENTRY[d],
            } * n
                * pressure_entries
            + per::CANDIDATE_ENTRY[d] * candidates,
        operator: match input.operator {
            OperatorMode::Assembled => per::OPERATOR_BLOCK[d],
            OperatorMode::AssembledUpper => per::OPERATOR_UPPER_BLOCK[d],
            OperatorMode::Streamed => 0.5 * per::OPERATOR_BLOCK[d],
            OperatorMode::MatrixFree => per::OPERATOR_MATRIX_FREE_ENTRY[d],
        } * input.n_fluid
            * (fluid_entries + 1.0)
            + if extras.cycle_f32 && input.operator.is_assembled() {
                per::CYCLE_F32_BLOCK[d] * input.n_fluid * (fluid_entries + 1.0)
            } else {
                0.0
            },
        hierarchy: hierarchy * input.n_fluid
            + extras.inclusion_factors.kept
            + extras.inclusion_factors.largest_transient,
        vectors: per::VECTORS[d] * input.n_fluid,
        output: if input.frames { per::OUTPUT * n } else { 0.0 },
        baseline: per::BASELINE,
    }
}

/// The estimate for the particle counts and settings of a built simulation.
pub fn estimate_for<const D: usize>(case: &Case, sim: &Simulation<D>, run: bool) -> MemoryUse {
    let n_fluid = sim.fluid.rows() as f64;
    let input = EstimateInput {
        n_fluid,
        n_wall: sim.particles.len() as f64 - n_fluid,
        dimension: D,
        method: sim.solver.method,
        operator: sim.solver.operator,
        rc_ratio: sim.model.coupling_radius() / sim.model.spacing,
        hp_ratio: sim.model.kp.radius / sim.model.spacing,
        skin_ratio: sim.verlet_skin / sim.model.spacing,
        run,
        frames: run && case.output_interval > 0.0,
    };
    let extras = SolverExtras {
        cycle_f32: (sim.solver.multigrid.as_ref()).is_some_and(|p| {
            p.precision == crate::linalg::Precision::F32
                && !matches!(sim.solver.method, Method::Cg | Method::JacobiCg)
        }),
        inclusion_factors: match &sim.solver.multigrid {
            Some(p) if p.inclusion_blocks && sim.solver.operator.is_assembled() => {
                crate::preflight::inclusion_factors(case, D, sim.model.spacing)
            }
            _ => InclusionFactors::default(),
        },
    };
    estimate_with(&input, &extras)
}
