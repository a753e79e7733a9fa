//! `summary.json`: what a run did, typed. The fields are in alphabetical order, as the file
//! has always listed them (it was built as a sorted JSON map), so the file stays the same.

use super::RunSummary;
use crate::case::Case;
use crate::guards::Guards;
use crate::simulation::Simulation;
use serde::Serialize;
use std::path::Path;

/// The whole of `summary.json`.
#[derive(Debug, Clone, Serialize)]
pub(super) struct Summary<'a> {
    pub bytes_per_fluid_particle: f64,
    pub case: Option<&'a str>,
    /// The last checkpoint written, if any.
    pub checkpoint: Option<String>,
    pub dimension: usize,
    pub energy: EnergySummary,
    /// The pre-flight estimate for this run's particle counts (MB), next to the peak.
    pub estimated_memory_mb: f64,
    pub estimated_memory_mb_by_component: MemoryComponents,
    pub final_time: f64,
    pub frames: usize,
    pub guards: GuardSummary,
    pub hierarchy_builds: usize,
    /// Stored blocks of A after the last step; `null` when the operator mode keeps no
    /// assembled matrix (`streamed`, `matrix-free`: the count would read 0).
    pub matrix_blocks: Option<usize>,
    pub mean_iterations: f64,
    pub microseconds_per_fluid_particle_step: f64,
    pub n_fluid: usize,
    pub n_particles: usize,
    pub n_wall: usize,
    /// `[solver] operator`: how the step applies A (`assembled`, `streamed`, `matrix-free`).
    pub operator: crate::solver::OperatorMode,
    pub peak_rss_mb: f64,
    pub phase_seconds: PhaseSeconds,
    /// Per rank of a distributed run, what it held (absent from a one-process run's file).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rank_memory: Option<Vec<RankMemory>>,
    /// MPI ranks of a distributed run (absent from a one-process run's file).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ranks: Option<usize>,
    /// Set when this run continues a checkpoint.
    pub restarted_from: Option<&'a RestartedFrom>,
    pub solver: &'a str,
    pub solver_fallbacks: usize,
    pub spacing: f64,
    /// `completed`, `interrupted: …` or `failed: …`.
    pub status: &'a str,
    pub steps: usize,
    pub time_step: f64,
    pub tolerance: f64,
    pub total_iterations: usize,
    pub unconverged_steps: usize,
    pub unknowns: usize,
    pub wall_seconds: f64,
}

/// What one rank of a distributed run held (docs/parallel.md "Set-up and restart on the
/// ranks"): particle records and resident memory, so that a rank holding the whole run shows.
#[derive(Debug, Clone, Copy, Serialize, Default)]
pub struct RankMemory {
    pub rank: usize,
    /// Particles of the whole run this rank generated (or decoded from the checkpoint) and
    /// dropped during the set-up: the one transient of the whole run's size.
    pub setup_transient_particles: usize,
    /// Particles of the set-up's local set (owned cells and two rings of cells around).
    pub setup_local_particles: usize,
    /// Particles owned after the set-up.
    pub owned_at_start: usize,
    /// The largest particle set held once the whole run's particles were dropped: the
    /// set-up's local set, or a step's owned + ghost particles (the step's saved copy of
    /// the owned ones comes on top).
    pub peak_particles_held: usize,
    /// Resident memory (VmRSS, MB) right after the set-up, and the peak (VmHWM) at the end.
    pub rss_after_setup_mb: f64,
    pub peak_rss_mb: f64,
}

/// The energy budget of method.md §8.
#[derive(Debug, Clone, Serialize)]
pub(super) struct EnergySummary {
    pub budget_residual: f64,
    pub budget_residual_relative_to_dissipated: f64,
    pub dissipated: f64,
    pub final_mechanical: f64,
    pub initial_mechanical: f64,
}

/// The estimate by component (MB), as `crate::memory` splits it.
#[derive(Debug, Clone, Serialize)]
pub(super) struct MemoryComponents {
    pub baseline: f64,
    pub hierarchy: f64,
    pub neighbours: f64,
    pub operator: f64,
    pub output: f64,
    pub particles: f64,
    pub vectors: f64,
}

/// What the guards saw.
#[derive(Debug, Clone, Serialize)]
pub(super) struct GuardSummary {
    pub max_cfl: f64,
    /// None when no fluid particle ever came near a wall particle.
    pub min_fluid_wall_distance: Option<f64>,
    pub warnings: usize,
}

/// Wall-clock seconds by phase.
#[derive(Debug, Clone, Serialize)]
pub(super) struct PhaseSeconds {
    pub assembly: f64,
    pub checkpoint: f64,
    pub neighbors: f64,
    pub output: f64,
    pub post: f64,
    pub preconditioner_setup: f64,
    pub solve: f64,
    pub strain: f64,
}

/// The checkpoint a restarted run continues and what it took over from its directory.
#[derive(Debug, Clone, Serialize)]
pub(super) struct RestartedFrom {
    pub checkpoint: String,
    pub continued_in_place: bool,
    pub earlier_frames: usize,
    pub earlier_frames_missing: usize,
    /// `complete`, `partial` or `missing`.
    pub earlier_rows: &'static str,
    /// The first step of the earlier rows copied, if any.
    pub first_row: Option<usize>,
    pub source_dir: String,
    pub step: usize,
    pub time: f64,
}

impl<'a> Summary<'a> {
    pub fn new<const D: usize>(
        case: &'a Case,
        sim: &Simulation<D>,
        s: &RunSummary,
        guards: &'a Guards<D>,
        status: &'a str,
        restarted_from: Option<&'a RestartedFrom>,
    ) -> Self {
        let estimate = crate::memory::estimate_for(case, sim, true);
        let mut out = Self::with_estimate(case, &estimate, s, guards, status, restarted_from);
        out.hierarchy_builds = sim.solver.hierarchy_builds;
        out.matrix_blocks = sim.matrix_blocks();
        out.solver_fallbacks = sim.solver.fallbacks;
        out
    }

    /// The summary of a run that holds no whole [`Simulation`] (a distributed one): the
    /// memory estimate given, no hierarchy builds, matrix or fallbacks (the caller sets
    /// them).
    pub fn with_estimate<const D: usize>(
        case: &'a Case,
        estimate: &crate::memory::MemoryUse,
        s: &RunSummary,
        guards: &'a Guards<D>,
        status: &'a str,
        restarted_from: Option<&'a RestartedFrom>,
    ) -> Self {
        let t = &s.times;
        let peak_rss = crate::sysinfo::peak_rss_mb();
        let per_step = |x: f64| if s.steps > 0 { x / s.steps as f64 } else { 0.0 };
        let mb = |b: f64| b / (1024.0 * 1024.0);
        Self {
            estimated_memory_mb: mb(estimate.total()),
            estimated_memory_mb_by_component: MemoryComponents {
                baseline: mb(estimate.baseline),
                hierarchy: mb(estimate.hierarchy),
                neighbours: mb(estimate.neighbours),
                operator: mb(estimate.operator),
                output: mb(estimate.output),
                particles: mb(estimate.particles),
                vectors: mb(estimate.vectors),
            },
            bytes_per_fluid_particle: peak_rss * 1024.0 * 1024.0 / s.n_fluid.max(1) as f64,
            case: case.name.as_deref(),
            checkpoint: s
                .checkpoint
                .as_deref()
                .map(|p: &Path| p.display().to_string()),
            dimension: D,
            energy: EnergySummary {
                budget_residual: s.budget_residual(),
                budget_residual_relative_to_dissipated: if s.dissipated > 0.0 {
                    s.budget_residual() / s.dissipated
                } else {
                    0.0
                },
                dissipated: s.dissipated,
                final_mechanical: s.final_energy,
                initial_mechanical: s.initial_energy,
            },
            final_time: s.final_time,
            frames: s.frames,
            guards: GuardSummary {
                max_cfl: guards.max_cfl,
                min_fluid_wall_distance: guards
                    .min_wall_distance
                    .is_finite()
                    .then_some(guards.min_wall_distance),
                warnings: guards.warnings,
            },
            hierarchy_builds: 0,
            matrix_blocks: None,
            mean_iterations: per_step(s.total_iterations as f64),
            microseconds_per_fluid_particle_step: if s.steps > 0 {
                t.total() * 1e6 / (s.steps * s.n_fluid.max(1)) as f64
            } else {
                0.0
            },
            n_fluid: s.n_fluid,
            n_particles: s.n_fluid + s.n_wall,
            n_wall: s.n_wall,
            operator: case.solver.operator,
            peak_rss_mb: peak_rss,
            phase_seconds: PhaseSeconds {
                assembly: t.assembly,
                checkpoint: s.checkpoint_seconds,
                neighbors: t.neighbors,
                output: s.output_seconds,
                post: t.post,
                preconditioner_setup: t.setup,
                solve: t.solve,
                strain: t.strain,
            },
            rank_memory: None,
            ranks: None,
            restarted_from,
            solver: case.solver.method.name(),
            solver_fallbacks: 0,
            spacing: case.spacing,
            status,
            steps: s.steps,
            time_step: case.time_step,
            tolerance: case.solver.tolerance,
            total_iterations: s.total_iterations,
            unconverged_steps: s.unconverged_steps,
            unknowns: s.n_fluid * D,
            wall_seconds: s.wall_seconds,
        }
    }
}
