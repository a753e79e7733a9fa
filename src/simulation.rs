//! The time loop of docs/method.md §5: move, find neighbours, strain, assemble, solve.
//! [`Simulation`] owns all state and buffers; [`Simulation::step`] advances one Δt.

use crate::error::{RunError, StepError};
use crate::linalg::block_csr::{Block, BlockCsr};
use crate::linalg::sym_csr::SymmetricBlockCsr;
use crate::linalg::{CgError, LinearOperator, Precision};
use crate::multigrid::{CoarseModes, FineLevel};
use crate::neighbor::{Domain, Grid, Neighbors};
use crate::particles::{Particles, WallMotion, NO_MOTION};
use crate::physics::assembly::{assemble_rhs, assemble_upper, stream_system};
use crate::physics::energy::{energies, Energies};
use crate::physics::matrix_free::PairOperator;
use crate::physics::operators;
use crate::physics::rheology;
use crate::physics::{assemble, Assembly, FluidIndex, Model, PairKernels, State};
use crate::solver::{LinearSolver, OperatorMode, SolveReport};
use crate::vecd::{self, Vector};
use std::time::Instant;

/// How the solver's initial guess is formed (`solver.initial_guess` of a case, by these
/// serde names: `previous`, `zero`, `extrapolate`, `quadratic`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum InitialGuess {
    /// The previous velocity (the paper's choice).
    #[default]
    Previous,
    Zero,
    /// 2 uₙ − uₙ₋₁.
    Extrapolate,
    /// 3 uₙ − 3 uₙ₋₁ + uₙ₋₂.
    Quadratic,
}

/// The fine operator A of a step in the streamed mode (`solver.operator = "streamed"`):
/// built from the step's state, it multiplies by A and gives A's diagonal blocks, without the
/// simulation storing A as a block CSR.
pub trait FineOperator<const D: usize>: Send + Sync {
    /// A at the state `s` (positions, pair kernels, strain, materials), rows `fluid`.
    fn build(&mut self, s: &State<D>, fluid: &FluidIndex, domain: Option<&Domain<D>>);
    fn operator(&self) -> &dyn LinearOperator;
    /// A's diagonal block of every fluid row.
    fn block_diagonal(&self) -> &[Block<D>];
    /// Heap bytes held between steps.
    fn heap_bytes(&self) -> usize;
}

/// The stand-in fine operator until a matrix-free one replaces it: A assembled row by row,
/// kept as its upper block triangle only (the full block CSR is freed after each build), so
/// it holds what the assembled mode's solver holds. It makes the streamed path testable end
/// to end: its products are those of the assembled mode, bit for bit.
#[derive(Debug, Default)]
pub struct AssembledUpper<const D: usize> {
    upper: SymmetricBlockCsr<D>,
    diagonal: Vec<Block<D>>,
}

impl<const D: usize> FineOperator<D> for AssembledUpper<D> {
    fn build(&mut self, s: &State<D>, fluid: &FluidIndex, _domain: Option<&Domain<D>>) {
        let mut full = Assembly::default();
        assemble(s, fluid, &mut full);
        self.upper.assign_upper(&full.matrix);
        let a = &full.matrix;
        self.diagonal.clear();
        self.diagonal.extend((0..a.n).map(|i| {
            let k = a.find(i, i).expect("the diagonal block is in the pattern");
            a.val[k]
        }));
    }
    fn operator(&self) -> &dyn LinearOperator {
        &self.upper
    }
    fn block_diagonal(&self) -> &[Block<D>] {
        &self.diagonal
    }
    fn heap_bytes(&self) -> usize {
        self.upper.heap_bytes() + crate::memory::vec_bytes(&self.diagonal)
    }
}

/// The matrix-free fine operator: A applied from the pair data of the step
/// ([`PairOperator`]), with its diagonal blocks for the smoothers.
#[derive(Debug, Default)]
pub struct MatrixFree<const D: usize> {
    op: PairOperator<D>,
    diagonal: Vec<Block<D>>,
}

impl<const D: usize> FineOperator<D> for MatrixFree<D> {
    fn build(&mut self, s: &State<D>, fluid: &FluidIndex, domain: Option<&Domain<D>>) {
        self.op.rebuild(s, fluid, domain);
        self.op.block_diagonal_into(&mut self.diagonal);
    }
    fn operator(&self) -> &dyn LinearOperator {
        &self.op
    }
    fn block_diagonal(&self) -> &[Block<D>] {
        &self.diagonal
    }
    fn heap_bytes(&self) -> usize {
        self.op.heap_bytes() + crate::memory::vec_bytes(&self.diagonal)
    }
}

/// The fine operator of a mode that does not keep A; `precision` that of the copy of its
/// data the multigrid cycle reads, `cycle_radius` the radius of the cycle's viscous
/// operator (matrix-free only: the assembled triangle has neither).
fn new_fine_operator<const D: usize>(
    mode: OperatorMode,
    precision: Precision,
    cycle_radius: Option<f64>,
) -> Box<dyn FineOperator<D>> {
    match mode {
        OperatorMode::MatrixFree => {
            let mut fine = MatrixFree::<D>::default();
            fine.op.set_cycle_precision(precision);
            fine.op.set_cycle_viscosity_radius(cycle_radius);
            Box::new(fine)
        }
        _ => Box::new(AssembledUpper::<D>::default()),
    }
}

pub use crate::neighbor::VERLET_SKIN_RATIO;

/// Wall-clock seconds spent in each phase of a step.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct PhaseTimes {
    /// Moving particles, bucket sort, neighbour lists.
    pub neighbors: f64,
    /// Strain.
    pub strain: f64,
    /// Assembly of A and b.
    pub assembly: f64,
    /// Preconditioner setup.
    pub setup: f64,
    /// CG iterations.
    pub solve: f64,
    /// Pressure, energies, diagnostics.
    pub post: f64,
}

impl PhaseTimes {
    pub fn total(&self) -> f64 {
        self.neighbors + self.strain + self.assembly + self.setup + self.solve + self.post
    }

    pub fn add(&mut self, o: &PhaseTimes) {
        self.neighbors += o.neighbors;
        self.strain += o.strain;
        self.assembly += o.assembly;
        self.setup += o.setup;
        self.solve += o.solve;
        self.post += o.post;
    }
}

/// What one step did and the state it reached.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct StepReport {
    pub step: usize,
    /// Simulated time at the end of the step (s).
    pub time: f64,
    pub solve: SolveReport,
    pub energies: Energies,
    /// Energy dissipated in this step, Δt · 2R(u_{n+1}) (J or J/m).
    pub dissipated: f64,
    pub max_speed: f64,
    /// Largest x of any fluid particle (m).
    pub front_x: f64,
    pub times: PhaseTimes,
}

/// The whole state of a run.
pub struct Simulation<const D: usize> {
    pub model: Model<D>,
    pub particles: Particles<D>,
    pub walls: Vec<WallMotion<D>>,
    pub domain: Option<Domain<D>>,
    pub grid: Grid<D>,
    pub nbrs: Neighbors<D>,
    /// Kernel values of every neighbour entry, rebuilt with the lists.
    pub pairs: PairKernels<D>,
    pub fluid: FluidIndex,
    /// A and b of the step; in the streamed mode b only (A is assembled into it on request
    /// by [`Self::ensure_matrix`]).
    pub assembly: Assembly<D>,
    /// The fine operator of the streamed mode (built at its first step).
    fine: Option<Box<dyn FineOperator<D>>>,
    pub solver: LinearSolver<D>,
    pub initial_guess: InitialGuess,
    /// Completed steps.
    pub step: usize,
    /// Σ of the dissipated energy so far (J or J/m).
    pub dissipated_total: f64,
    /// Solver unknowns of the last step: initial guess and solution (length D · rows).
    pub last_x0: Vec<f64>,
    pub last_x: Vec<f64>,
    /// Cell and stable id of each block row, handed to the solver (reused every step).
    row_cells: Vec<[u32; D]>,
    row_ids: Vec<u32>,
    /// Position of each block row, handed to the solver when its coarse modes are affine.
    row_positions: Vec<[f64; D]>,
    /// Skin of the Verlet candidate lists (m); 0 searches afresh every step. Either way the
    /// lists, and so the results, are the same bits.
    pub verlet_skin: f64,
}

impl<const D: usize> Simulation<D> {
    /// Sets up a run from particles at t = 0: sorts them, finds neighbours and computes the
    /// strain and pressure of the initial state (for frame 0 and the first energies).
    pub fn new(
        model: Model<D>,
        particles: Particles<D>,
        walls: Vec<WallMotion<D>>,
        domain: Option<Domain<D>>,
        solver: LinearSolver<D>,
        initial_guess: InitialGuess,
    ) -> Result<Self, RunError> {
        let mut sim = Self {
            model,
            particles,
            walls,
            domain,
            grid: Grid::default(),
            nbrs: Neighbors::default(),
            pairs: PairKernels::default(),
            fluid: FluidIndex::default(),
            assembly: Assembly::default(),
            fine: None,
            solver,
            initial_guess,
            step: 0,
            dissipated_total: 0.0,
            last_x0: Vec::new(),
            last_x: Vec::new(),
            row_cells: Vec::new(),
            row_ids: Vec::new(),
            row_positions: Vec::new(),
            verlet_skin: 0.0,
        };
        sim.verlet_skin = sim.model.neighbour_skin;
        sim.set_wall_velocities();
        sim.update_neighbors()?;
        operators::strain(&sim.model, &sim.nbrs, &mut sim.particles.strain);
        sim.update_pressure();
        // μ, γ̇, τ_y of the initial state for frame 0 (each step recomputes them).
        rheology::update(&sim.model, &mut sim.particles, &sim.nbrs, &sim.pairs);
        Ok(sim)
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.step as f64 * self.model.dt
    }

    /// What the terms read: the current model, particles, lists and pair kernels.
    pub fn state(&self) -> State<'_, D> {
        State {
            model: &self.model,
            particles: &self.particles,
            nbrs: &self.nbrs,
            pairs: &self.pairs,
        }
    }

    pub fn energies(&self) -> Energies {
        energies(&self.state())
    }

    pub fn max_speed(&self) -> f64 {
        (0..self.particles.len())
            .filter(|&i| self.particles.kind[i].is_unknown())
            .map(|i| vecd::norm(&self.particles.u[i]))
            .fold(0.0, f64::max)
    }

    pub fn front_x(&self) -> f64 {
        (0..self.particles.len())
            .filter(|&i| self.particles.kind[i].moves_with_solution())
            .map(|i| self.particles.x[i][0])
            .fold(f64::NEG_INFINITY, f64::max)
    }

    /// The system of the last step: A and b. In the streamed mode A is there only after
    /// [`Self::ensure_matrix`].
    pub fn system(&self) -> (&BlockCsr<D>, &[f64]) {
        (&self.assembly.matrix, &self.assembly.rhs)
    }

    /// In the streamed mode, assembles the A of the last prepared step for those who need
    /// the matrix itself (`--dump-system`, the residual of an accepted unconverged iterate,
    /// `mph bench`/`mph scaling`); b stays the streamed one. A depends on the positions,
    /// pair kernels, strain and materials, none of which change after the step's assembly,
    /// so this is the A the step solved with. Nothing to do in the assembled mode.
    pub fn ensure_matrix(&mut self) {
        if self.solver.operator == OperatorMode::Assembled || self.fluid.rows() == 0 {
            return;
        }
        if self.assembly.matrix.n == self.fluid.rows() && !self.assembly.matrix.val.is_empty() {
            return;
        }
        let mut full = Assembly::default();
        assemble(&self.state(), &self.fluid, &mut full);
        self.assembly.matrix = full.matrix;
    }

    /// Blocks of the full A of the last step, if the step assembled A's rows (the assembled
    /// modes; in `assembled-upper` counted from its triangle, both halves).
    pub fn matrix_blocks(&self) -> Option<usize> {
        match self.solver.operator {
            OperatorMode::Assembled => Some(self.assembly.matrix.block_count()),
            OperatorMode::AssembledUpper => Some(self.solver.upper_full_block_count()),
            OperatorMode::Streamed | OperatorMode::MatrixFree => None,
        }
    }

    /// Heap bytes of the streamed mode's fine operator (0 in the assembled mode).
    pub fn fine_operator_bytes(&self) -> usize {
        self.fine.as_ref().map_or(0, |f| f.heap_bytes())
    }

    /// Heap bytes of the per-row buffers handed to the solver (cells, ids) and of the last
    /// step's initial guess and solution, for [`crate::memory::measure`].
    pub fn row_buffer_bytes(&self) -> (usize, usize) {
        use crate::memory::vec_bytes as b;
        (
            b(&self.row_cells) + b(&self.row_ids) + b(&self.row_positions),
            b(&self.last_x0) + b(&self.last_x),
        )
    }

    /// The cell of every block row (fluid particle) the solver aggregates by: its background
    /// cell, or with `multigrid.first_aggregate_split` its sub-cell of that cell
    /// ([`Grid::sub_cell_coords`]; the coarser levels merge the sub-cells back into cells).
    pub fn row_cells(&self) -> Vec<[u32; D]> {
        let mut out = Vec::new();
        self.fill_row_cells(&mut out);
        out
    }

    fn fill_row_cells(&self, out: &mut Vec<[u32; D]>) {
        out.clear();
        let split = (self.solver.multigrid.as_ref()).map_or([1; 3], |p| p.first_aggregate_split);
        let split: [u32; D] = std::array::from_fn(|k| split[k]);
        let x = &self.particles.x;
        out.extend(self.fluid.particle.iter().map(|&p| {
            let c = self.grid.coords(self.grid.cell_of[p as usize] as usize);
            self.grid.sub_cell_coords(&x[p as usize], &c, &split)
        }));
    }

    /// Stable particle id of every block row.
    pub fn row_ids(&self) -> Vec<u32> {
        let mut out = Vec::new();
        self.fill_row_ids(&mut out);
        out
    }

    fn fill_row_ids(&self, out: &mut Vec<u32>) {
        out.clear();
        out.extend(
            self.fluid
                .particle
                .iter()
                .map(|&p| self.particles.id[p as usize]),
        );
    }

    fn set_wall_velocities(&mut self) {
        set_wall_velocities(&mut self.particles, &self.walls);
    }

    fn update_neighbors(&mut self) -> Result<(), RunError> {
        let rc = self.model.coupling_radius();
        self.grid.build_by_id(
            &self.particles.x,
            &self.particles.id,
            rc,
            self.domain.as_ref(),
        )?;
        let order = self.grid.order();
        self.particles.permute(order);
        self.fluid.build(&self.particles);
        let kinds = &self.particles.kind;
        let (hp, wall_rc) = (self.model.kp.radius, self.model.wall_list_radius());
        // Walls only need their pressure-radius neighbours (strain, C, D; with surface
        // tension their attraction radius); fluid particles need every particle they couple
        // to through A. Filtered from Verlet candidates: the same lists as a fresh search.
        let skin = self.verlet_skin;
        // The assembled and streamed operators read each pair's unit vector once per pair of
        // a row's neighbours: stored for them; the matrix-free one forms them (same bits).
        self.nbrs
            .set_keep_unit_vectors(self.solver.operator != OperatorMode::MatrixFree);
        self.nbrs.update(
            &self.grid,
            order,
            &self.particles.x,
            self.domain.as_ref(),
            |i| {
                if kinds[i].has_coupling_list() {
                    rc
                } else {
                    wall_rc
                }
            },
            hp,
            skin,
        );
        self.pairs.build(&self.model, &self.nbrs, &self.particles.x);
        Ok(())
    }

    fn update_pressure(&mut self) {
        self.particles.pressure = operators::pressure(&self.state(), &self.particles.u);
    }

    /// Advances one time step Δt.
    pub fn step(&mut self) -> Result<StepReport, StepError> {
        let mut times = self.prepare_step()?;
        let mut x = std::mem::take(&mut self.last_x);
        x.clone_from(&self.last_x0);
        let step = self.step + 1;
        let time = step as f64 * self.model.dt;
        let rows = self.fluid.rows();
        let (mut cells, mut ids) = (
            std::mem::take(&mut self.row_cells),
            std::mem::take(&mut self.row_ids),
        );
        self.fill_row_cells(&mut cells);
        self.fill_row_ids(&mut ids);
        let wants_positions = (self.solver.multigrid.as_ref())
            .is_some_and(|p| p.coarse_modes == CoarseModes::Affine || p.rigid_deflation);
        let mut positions = std::mem::take(&mut self.row_positions);
        positions.clear();
        if wants_positions {
            let x = &self.particles.x;
            positions.extend(self.fluid.particle.iter().map(|&p| x[p as usize]));
        }
        let solved = match (self.solver.operator, &self.fine) {
            (OperatorMode::Streamed | OperatorMode::MatrixFree, Some(fine)) => {
                let fine = FineLevel {
                    operator: fine.operator(),
                    block_diagonal: fine.block_diagonal(),
                };
                let state = State {
                    model: &self.model,
                    particles: &self.particles,
                    nbrs: &self.nbrs,
                    pairs: &self.pairs,
                };
                let fluid = &self.fluid;
                // A₁ = P₀ᵀ A P₀ streamed from the rows of A, asked for only by the solves
                // that build a hierarchy (its b, streamed again, is dropped).
                let mut coarse = |agg: &[u32], n_coarse: usize| {
                    stream_system(
                        &state,
                        fluid,
                        Some((agg, n_coarse)),
                        &mut Assembly::default(),
                    )
                };
                self.solver.solve_matrix_free(
                    fine,
                    &mut coarse,
                    &cells,
                    &ids,
                    &self.assembly.rhs,
                    &mut x,
                )
            }
            (OperatorMode::Streamed | OperatorMode::MatrixFree, None) => {
                unreachable!("prepare_step builds the fine operator")
            }
            (OperatorMode::AssembledUpper, _) => self.solver.solve_upper_at(
                &cells,
                wants_positions.then_some(&positions[..]),
                &ids,
                &self.assembly.rhs,
                &mut x,
            ),
            (OperatorMode::Assembled, _) => self.solver.solve_at(
                &self.assembly.matrix,
                &cells,
                wants_positions.then_some(&positions[..]),
                &ids,
                &self.assembly.rhs,
                &mut x,
            ),
        };
        self.row_positions = positions;
        (self.row_cells, self.row_ids) = (cells, ids);
        let solve = match solved {
            Ok(s) => s,
            Err(e) => {
                // Keep the failed iterate next to A, b and x0 for `--dump-system` (and for
                // `on_solver_failure = "continue"` after `NotConverged`).
                self.last_x = x;
                return Err(match e {
                    // CG checks the abort flag first in each iteration: that is why it stopped.
                    _ if crate::interrupt::abort_requested() => {
                        StepError::Interrupted { step, time }
                    }
                    CgError::NotConverged {
                        iterations,
                        rel_residual,
                    } => StepError::NotConverged {
                        step,
                        time,
                        rows,
                        iterations,
                        rel_residual,
                    },
                    CgError::NotPositiveDefinite { iterations } => StepError::NotPositiveDefinite {
                        step,
                        time,
                        rows,
                        iterations,
                    },
                    CgError::NonFinite { iterations } => StepError::NonFinite {
                        step,
                        time,
                        solve: Some((rows, iterations)),
                    },
                });
            }
        };
        times.setup = solve.setup_seconds;
        times.solve = solve.solve_seconds;
        self.finish_step(x, solve, times)
    }

    /// Steps 1–5 of docs/method.md §5 up to the linear system: move, buckets, strain, assembly of
    /// A and b, and the initial guess in `last_x0`. Then solve, and call [`Self::finish_step`].
    pub fn prepare_step(&mut self) -> Result<PhaseTimes, StepError> {
        let dt = self.model.dt;
        let mut times = PhaseTimes::default();
        let t0 = Instant::now();
        // 1. Move: symplectic Euler for fluid, rigid motion for walls.
        move_particles(&mut self.particles, &self.walls, self.domain.as_ref(), dt);
        for w in &mut self.walls {
            w.advance_center(dt);
        }
        self.set_wall_velocities();

        // 2. Buckets and neighbour lists.
        self.update_neighbors().map_err(|e| StepError::Neighbors {
            step: self.step + 1,
            time: (self.step + 1) as f64 * dt,
            message: e.message,
        })?;
        times.neighbors = t0.elapsed().as_secs_f64();

        // 3. Strain at the new positions.
        let t1 = Instant::now();
        operators::strain(&self.model, &self.nbrs, &mut self.particles.strain);
        // Viscoplastic μ_i, lagged: the previous step's velocities and pressure at the new
        // positions (docs/method.md §4.5; nothing to do without a viscoplastic material).
        rheology::update(&self.model, &mut self.particles, &self.nbrs, &self.pairs);
        times.strain = t1.elapsed().as_secs_f64();

        // 4–5. u* = u + Δt g and the implicit system.
        let t2 = Instant::now();
        let state = State {
            model: &self.model,
            particles: &self.particles,
            nbrs: &self.nbrs,
            pairs: &self.pairs,
        };
        match self.solver.operator {
            OperatorMode::Assembled => assemble(&state, &self.fluid, &mut self.assembly),
            OperatorMode::AssembledUpper => assemble_upper(
                &state,
                &self.fluid,
                &mut self.assembly,
                self.solver.upper_mut(),
            ),
            mode @ (OperatorMode::Streamed | OperatorMode::MatrixFree) => {
                // b alone (the bits the rows of A would give it), the fine operator built
                // its own way; A₁ is streamed by the solve if it builds a hierarchy.
                assemble_rhs(&state, &self.fluid, &mut self.assembly);
                let mg = self.solver.multigrid.as_ref();
                let precision = mg.map(|p| p.precision).unwrap_or_default();
                // h_c = h_v is A itself: no second viscous operator (the same bits as without
                // the key, no memory for it).
                let (spacing, hv) = (self.model.spacing, self.model.kv.radius);
                let cycle_radius = mg
                    .and_then(|p| p.cycle_viscosity_radius_ratio)
                    .map(|r| r * spacing)
                    .filter(|&hc| hc != hv);
                self.fine
                    .get_or_insert_with(|| new_fine_operator(mode, precision, cycle_radius))
                    .build(&state, &self.fluid, self.domain.as_ref());
            }
        }
        if self.solver.operator.is_assembled() {
            // A holds what the unit vectors were kept for: the solve's peak need not.
            self.nbrs.release_unit_vectors();
        }
        times.assembly = t2.elapsed().as_secs_f64();

        let rows = self.fluid.rows();
        let mut x = std::mem::take(&mut self.last_x0);
        x.clear();
        x.resize(rows * D, 0.0);
        for (r, &pi) in self.fluid.particle.iter().enumerate() {
            let guess = initial_guess(self.initial_guess, &self.particles, pi as usize);
            x[r * D..r * D + D].copy_from_slice(&guess);
        }
        self.last_x0 = x;
        Ok(times)
    }

    /// Step 6 and the diagnostics: takes the solution `x` of the prepared system.
    pub fn finish_step(
        &mut self,
        x: Vec<f64>,
        solve: SolveReport,
        times: PhaseTimes,
    ) -> Result<StepReport, StepError> {
        let dt = self.model.dt;
        let step = self.step + 1;
        let time = step as f64 * dt;
        // 6. New fluid velocities.
        let t3 = Instant::now();
        for (r, &pi) in self.fluid.particle.iter().enumerate() {
            set_velocity(&mut self.particles, pi as usize, &x[r * D..r * D + D]);
        }
        self.last_x = x;
        self.step = step;
        self.update_pressure();
        let dissipated = dt * operators::dissipation_rate(&self.state(), &self.particles.u);
        self.dissipated_total += dissipated;
        let energies = self.energies();
        let report = StepReport {
            step,
            time,
            solve,
            energies,
            dissipated,
            max_speed: self.max_speed(),
            front_x: self.front_x(),
            times: PhaseTimes {
                post: t3.elapsed().as_secs_f64(),
                ..times
            },
        };
        if !report.max_speed.is_finite() || !energies.mechanical().is_finite() {
            return Err(StepError::NonFinite {
                step,
                time,
                solve: None,
            });
        }
        Ok(report)
    }
}

// The per-particle updates of a step, as free functions so that a distributed run
// (`parallel::migrate`) advances its owned particles with the same operations.

/// Step 1 of docs/method.md §5: symplectic Euler for fluid, rigid motion for walls, and the
/// wrap into a periodic box (recorded in `unwrap`). The walls' centres are advanced by the
/// caller, once per step.
pub fn move_particles<const D: usize>(
    p: &mut Particles<D>,
    walls: &[WallMotion<D>],
    domain: Option<&Domain<D>>,
    dt: f64,
) {
    for i in 0..p.len() {
        if p.kind[i].moves_with_solution() {
            let u = p.u[i];
            vecd::axpy(&mut p.x[i], dt, &u);
        } else if p.motion[i] != NO_MOTION {
            let w = &walls[p.motion[i] as usize];
            if !w.is_fixed() {
                p.x[i] = w.advance_point(&p.x[i], dt);
            }
        }
        if let Some(d) = domain {
            let shift = d.wrap(&mut p.x[i]);
            vecd::axpy(&mut p.unwrap[i], -1.0, &shift);
        }
    }
}

/// The prescribed velocity of every moving wall particle at its position.
pub fn set_wall_velocities<const D: usize>(p: &mut Particles<D>, walls: &[WallMotion<D>]) {
    for i in 0..p.len() {
        if p.motion[i] != NO_MOTION {
            p.u[i] = walls[p.motion[i] as usize].velocity_at(&p.x[i]);
        }
    }
}

/// The solver's initial guess for fluid particle i.
pub fn initial_guess<const D: usize>(guess: InitialGuess, p: &Particles<D>, i: usize) -> Vector<D> {
    match guess {
        InitialGuess::Previous => p.u[i],
        InitialGuess::Zero => [0.0; D],
        InitialGuess::Extrapolate => std::array::from_fn(|k| 2.0 * p.u[i][k] - p.u_prev[i][k]),
        InitialGuess::Quadratic => {
            std::array::from_fn(|k| 3.0 * (p.u[i][k] - p.u_prev[i][k]) + p.u_prev2[i][k])
        }
    }
}

/// Step 6: fluid particle i takes the solution `x` (D values) as its velocity; the two
/// previous ones are kept for the initial guess.
pub fn set_velocity<const D: usize>(p: &mut Particles<D>, i: usize, x: &[f64]) {
    p.u_prev2[i] = p.u_prev[i];
    p.u_prev[i] = p.u[i];
    p.u[i] = std::array::from_fn(|k| x[k]);
}
