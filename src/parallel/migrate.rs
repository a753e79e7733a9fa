//! Many time steps on N ranks (docs/parallel.md "Many steps: migration"): each rank advances
//! only the particles it owns, with the one-process update formulas
//! (`simulation::move_particles`, `set_velocity`, …); after the move the cut is recomputed
//! from every rank's per-cell work, every particle goes to the rank owning its new cell, the
//! halo is planned again, and the step's system is built and solved on the ranks
//! ([`super::distributed`], [`super::exact_cg`]).
//!
//! **Why the result is the one-process bits.** The one-process order is canonical (by cell,
//! by id within a cell: `Grid::build_by_id`), so the order in which a rank holds its
//! particles, migrated or not, does not matter: the local set is sorted the same way on the
//! same lattice. The per-particle updates are the one-process functions on the same values;
//! the sums of the solve are exact. Nothing depends on the number of ranks.
//!
//! **The cut, every step.** The cut is a pure function of the non-empty cells and their
//! work ([`Decomposition::from_cell_weights`]): every rank gathers the (cell, work) pairs of
//! every rank (one `MPI_Allgatherv`, 16 B per non-empty cell of a rank; a cell two ranks
//! hold particles of before the migration is summed, in integers) and computes the same
//! cut. Recomputing it every step is simpler than a threshold on the imbalance and keeps
//! the pieces within the bound 1 + w_max/(W/N) at every step; the gather is O(cells) per
//! rank, which is what limits it at scale (a threshold and a gather of the changed cells
//! only would be the next step).
//!
//! **Ghosts.** A rank offers each neighbour rank every particle of its cells next to that
//! neighbour's cells (the whole adjacent cells: a superset of the exact ghosts, since the
//! owner does not know the neighbour's positions); the neighbour requests them all through
//! [`HaloPlan::new`]. Extra ghosts only add rows that are computed and thrown away: the
//! owned rows' lists are complete either way (the cells are at least one list radius wide).

use super::decomposition::{Decomposition, WorkWeights};
use super::dist_multigrid::KeptHierarchy;
use super::distributed::{
    global_lattice, kind_code, kind_of_code, CycleOperator, GlobalReduction, LocalSet, LocalSystem,
    Traffic,
};
use super::exact_cg::Reduction;
use super::exact_cg::{exact_jacobi_cg, inverse_diagonal};
use super::exact_sum::ExactSum;
use super::halo::HaloPlan;
use super::status::{agree_in_step, is_echo, test_failure};
use crate::guards::{closest_wall_contact, WallContact};
use crate::linalg::{CgError, CgParams};
use crate::multigrid::MultigridParams;
use crate::neighbor::{Domain, Grid};
use crate::particles::{Particles, WallMotion};
use crate::physics::terms::dissipation_share;
use crate::physics::Model;
use crate::physics::{operators, State};
use crate::simulation::{
    initial_guess, move_particles, set_velocity, set_wall_velocities, InitialGuess, PhaseTimes,
    Simulation,
};
use mpi::datatype::{Partition, PartitionMut};
use mpi::traits::*;
use mpi::Count;
use std::collections::HashMap;
use std::time::Instant;

/// Message tags of the ghost offers (the halo plan uses 1–3, the row exchange 4).
const TAG_OFFER_COUNT: i32 = 5;
const TAG_OFFER_IDS: i32 = 6;

/// What one distributed step did on this rank.
#[derive(Debug, Clone, Copy, Default)]
pub struct StepStats {
    /// Particles owned after the migration, and ghosts received.
    pub owned: usize,
    pub ghosts: usize,
    /// Particles this rank sent to others / received, this step.
    pub sent: usize,
    pub received: usize,
    /// The migration's point-to-point part: non-empty messages and bytes sent.
    pub migration: Traffic,
    /// Bytes this rank contributed to the gather of the per-cell work.
    pub cell_gather_bytes: u64,
    /// The ghost offers (count and ids per neighbour).
    pub offers: Traffic,
    /// Largest rank's work over the mean, of this step's cut.
    pub imbalance: f64,
    pub neighbours: usize,
    pub iterations: usize,
    pub rel_residual: f64,
    /// Wall time of this rank's phases: `neighbors` the move, cut, migration and halo,
    /// `assembly` the local set and its system, `solve` the CG, `post` the new velocities,
    /// strain, pressure and dissipation.
    pub times: PhaseTimes,
    /// 2R(u_{n+1}) of the whole run (W or W/m): the owned particles' shares summed exactly
    /// over the ranks, so the same bits on any number of ranks.
    pub dissipation_rate: f64,
    /// The multigrid solve fell back to the Jacobi-CG (always false with Jacobi).
    pub fallback: bool,
    /// With the multigrid: the f64 this rank sends to rank 0 (and receives back) per
    /// cycle, and cycles applied.
    pub coarse_values_per_cycle: u64,
    pub cycles: u64,
    /// With the multigrid: the hierarchy was built this step (false: the kept one reused).
    pub hierarchy_built: bool,
    /// Bytes of kept rows of P this rank sent along with its migrating particles.
    pub kept_row_bytes: u64,
    /// The CG stopped at `max_iterations` and the step went on with its last iterate
    /// ([`DistributedRun::accept_unconverged`]); `rel_residual` is then its true residual.
    pub unconverged: bool,
}

/// The preconditioner of a distributed step's CG.
#[derive(Debug, Clone, PartialEq)]
pub enum DistSolver {
    /// Jacobi (the same bits as one process's exact Jacobi-CG).
    JacobiCg,
    /// The distributed multigrid ([`super::dist_multigrid`]) with these parameters (the
    /// case's `[solver] method` preset and `[multigrid]` keys): one process's iterations.
    Multigrid(MultigridParams),
}

/// This rank's share of a distributed run: its owned particles and the walls' motion (every
/// rank holds all walls and advances their centres alike).
pub struct DistributedRun<const D: usize> {
    pub mine: Particles<D>,
    pub walls: Vec<WallMotion<D>>,
    pub domain: Option<Domain<D>>,
    pub weights: WorkWeights,
    pub guess: InitialGuess,
    /// Completed steps.
    pub step: usize,
    /// The multigrid hierarchy kept between steps (`multigrid.rebuild_interval`); empty
    /// with the Jacobi-CG.
    pub hierarchy: KeptHierarchy<D>,
    /// `solver.on_solver_failure = "continue"`: a CG that runs out of iterations completes
    /// the step with its last iterate (if finite), as one process does; otherwise such a
    /// step fails.
    pub accept_unconverged: bool,
    /// The closest fluid–wall pair among this rank's owned fluid particles after the last
    /// step (the wall-penetration guard's input; the ranks agree on the closest).
    pub closest_wall: Option<WallContact<D>>,
}

/// f64 per migrating particle: x, u, u_prev, u_prev2, unwrap (D each), kind, material,
/// motion, id, strain, pressure.
fn record_len(d: usize) -> usize {
    5 * d + 6
}

impl<const D: usize> DistributedRun<D> {
    /// This rank's share of the whole state `sim` under the cut `dec`: the particles of its
    /// cells, every wall's motion, and `sim`'s completed steps.
    pub fn from_simulation(
        sim: &Simulation<D>,
        dec: &Decomposition,
        weights: WorkWeights,
        rank: usize,
    ) -> Self {
        DistributedRun {
            mine: select(&sim.particles, |i| {
                dec.owner_of_particle(&sim.grid, i) == rank
            }),
            walls: sim.walls.clone(),
            domain: sim.domain.clone(),
            weights,
            guess: sim.initial_guess,
            step: sim.step,
            // A start, also from a checkpoint, builds its first hierarchy, as one process.
            hierarchy: KeptHierarchy::default(),
            accept_unconverged: false,
            closest_wall: None,
        }
    }

    /// A run from this rank's particles `mine` (its cells' particles, with the strain and
    /// pressure of the state) after `step` completed steps: what a distributed set-up that
    /// never holds the whole state starts from (`run::dist_setup`).
    pub fn from_share(
        mine: Particles<D>,
        walls: Vec<WallMotion<D>>,
        domain: Option<Domain<D>>,
        weights: WorkWeights,
        guess: InitialGuess,
        step: usize,
    ) -> Self {
        DistributedRun {
            mine,
            walls,
            domain,
            weights,
            guess,
            step,
            hierarchy: KeptHierarchy::default(),
            accept_unconverged: false,
            closest_wall: None,
        }
    }

    /// Advances one step Δt with the exact Jacobi-CG; the caller compares or writes the
    /// result.
    pub fn step<C: Communicator>(
        &mut self,
        comm: &C,
        model: &Model<D>,
        params: &CgParams,
    ) -> Result<StepStats, String> {
        self.step_with(comm, model, params, &DistSolver::JacobiCg)
    }

    /// [`Self::step`] with the step's CG preconditioned by `solver`.
    ///
    /// **Failures.** An error that only this rank can detect (its particles' sort, the
    /// migration's records, the halo's requests, its local system) is agreed on
    /// ([`agree_in_step`]) before the step's next collective, so every rank returns an
    /// error from the same point: the failing rank its own, the others an echo
    /// (`super::status::is_echo`). The solvers' errors come from global sums and are the
    /// same on every rank.
    pub fn step_with<C: Communicator>(
        &mut self,
        comm: &C,
        model: &Model<D>,
        params: &CgParams,
        solver: &DistSolver,
    ) -> Result<StepStats, String> {
        let (rank, size) = (comm.rank() as usize, comm.size() as usize);
        let mut stats = StepStats::default();
        let t_move = Instant::now();
        // 1. Move, as one process does.
        let dt = model.dt;
        move_particles(&mut self.mine, &self.walls, self.domain.as_ref(), dt);
        for w in &mut self.walls {
            w.advance_center(dt);
        }
        set_wall_velocities(&mut self.mine, &self.walls);

        // 2. The cut of the new positions, from every rank's per-cell work.
        let lattice = global_lattice(comm, &self.mine.x, self.domain.as_ref());
        let rc = model.coupling_radius();
        let mut grid = Grid::default();
        let sorted = self.sort(&mut grid, rc, &lattice);
        agree_in_step(comm, sorted, "the sort of the moved particles")?;
        let mut mine_cells: Vec<u64> = Vec::new();
        for c in 0..grid.cell_count() {
            let range = grid.cell_start[c]..grid.cell_start[c + 1];
            if !range.is_empty() {
                let w: u64 = range.map(|i| self.weights.of(self.mine.kind[i])).sum();
                mine_cells.extend([c as u64, w]);
            }
        }
        stats.cell_gather_bytes = (mine_cells.len() * 8) as u64;
        let all = all_gather(comm, &mine_cells);
        let mut pairs: Vec<(usize, u64)> =
            all.chunks_exact(2).map(|p| (p[0] as usize, p[1])).collect();
        pairs.sort_unstable();
        let mut merged: Vec<(usize, u64)> = Vec::with_capacity(pairs.len());
        for (c, w) in pairs {
            match merged.last_mut() {
                Some(last) if last.0 == c => last.1 += w,
                _ => merged.push((c, w)),
            }
        }
        let dec = Decomposition::from_cell_weights(&grid, &merged, size)?;
        stats.imbalance = dec.imbalance();

        // 3. Migration: every particle to the owner of its cell.
        let dest: Vec<usize> = (0..self.mine.len())
            .map(|i| {
                dec.owner_of_cell(grid.cell_of[i] as usize)
                    .expect("a cell with a particle has an owner")
            })
            .collect();
        // A kept hierarchy's rows of P go where their particles go (`kept_rows`).
        stats.kept_row_bytes = self.hierarchy.follow_migration(comm, &self.mine.id, &dest);
        let migrated = self.migrate(comm, &dest).and_then(|moved| {
            self.sort(&mut grid, rc, &lattice)?;
            if let Some(i) = (0..self.mine.len())
                .find(|&i| dec.owner_of_cell(grid.cell_of[i] as usize) != Some(rank))
            {
                return Err(format!(
                    "after the migration particle id {} is not in a cell of rank {rank}",
                    self.mine.id[i]
                ));
            }
            test_failure(rank, self.step + 1)?;
            Ok(moved)
        });
        let (sent, received, traffic) = agree_in_step(comm, migrated, "the migration")?;
        stats.sent = sent;
        stats.received = received;
        stats.migration = traffic;

        // 4. The halo: offers of the adjacent cells' particles, then the plan.
        let mut neighbours: Vec<usize> = dec
            .ghost_cells(&grid, rank)
            .iter()
            .filter_map(|&c| dec.owner_of_cell(c))
            .collect();
        neighbours.sort_unstable();
        neighbours.dedup();
        let slot_of_rank: HashMap<usize, usize> = neighbours
            .iter()
            .enumerate()
            .map(|(k, &r)| (r, k))
            .collect();
        let mut offers: Vec<Vec<u32>> = vec![Vec::new(); neighbours.len()];
        let mut near: Vec<usize> = Vec::new();
        for c in 0..grid.cell_count() {
            let range = grid.cell_start[c]..grid.cell_start[c + 1];
            if range.is_empty() {
                continue;
            }
            near.clear();
            grid.for_each_adjacent_cell(&grid.coords(c), |a| {
                if let Some(o) = dec.owner_of_cell(a).filter(|&o| o != rank) {
                    near.push(slot_of_rank[&o]);
                }
            });
            near.sort_unstable();
            near.dedup();
            for &k in &near {
                offers[k].extend(range.clone().map(|i| self.mine.id[i]));
            }
        }
        let neighbours: Vec<i32> = neighbours.iter().map(|&r| r as i32).collect();
        let needed = exchange_ids(comm, &neighbours, &offers, &mut stats.offers);
        let local_of_id: HashMap<u32, usize> = self
            .mine
            .id
            .iter()
            .enumerate()
            .map(|(l, &id)| (id, l))
            .collect();
        let plan = HaloPlan::new(comm, self.mine.len(), neighbours, &needed, &local_of_id);
        let plan = agree_in_step(comm, plan, "the halo plan")?;
        stats.neighbours = plan.neighbours.len();
        stats.owned = plan.owned;
        stats.ghosts = plan.ghosts();

        // 5. The system on the owned and ghost particles, solved with exact sums.
        stats.times.neighbors = t_move.elapsed().as_secs_f64();
        let t_build = Instant::now();
        let set = LocalSet::gather(comm, plan, &self.mine);
        let mut set = agree_in_step(comm, set, "the gather of the ghosts")?;
        let cycle = match solver {
            DistSolver::Multigrid(mg) => super::dist_multigrid::cycle_operator(mg, model),
            DistSolver::JacobiCg => CycleOperator::default(),
        };
        let sys = LocalSystem::build_with_cycle(comm, &mut set, model, self.domain.as_ref(), cycle);
        let mut sys = agree_in_step(comm, sys, "the local system")?;
        let mut slot_of_local = vec![0usize; set.local_of_slot.len()];
        for (s, &l) in set.local_of_slot.iter().enumerate() {
            slot_of_local[l as usize] = s;
        }
        let mut x = vec![0.0; sys.size()];
        for (k, &r) in sys.owned_rows.iter().enumerate() {
            let l = sys.fluid.particle[r as usize] as usize;
            let g = initial_guess(self.guess, &set.particles, l);
            x[k * D..k * D + D].copy_from_slice(&g);
        }
        let b = std::mem::take(&mut sys.rhs);
        let mut reduction = GlobalReduction::new(comm);
        stats.times.assembly = t_build.elapsed().as_secs_f64();
        let t_solve = Instant::now();
        match solver {
            DistSolver::JacobiCg => {
                let inv = inverse_diagonal(&sys.owned_block_diagonal());
                let solved = {
                    let sys = &mut sys;
                    exact_jacobi_cg(
                        &mut |v, w| sys.apply(comm, v, w),
                        &inv,
                        &b,
                        &mut x,
                        params,
                        &mut reduction,
                    )
                };
                let solved = match solved {
                    Err(CgError::NotConverged { iterations, .. }) if self.accept_unconverged => {
                        self.unconverged(comm, &mut sys, &b, &x, iterations, &mut stats)
                    }
                    other => other.map(|s| (s.iterations, s.rel_residual)),
                }
                .map_err(|e| format!("step {}: distributed CG: {e}", self.step + 1))?;
                (stats.iterations, stats.rel_residual) = solved;
            }
            DistSolver::Multigrid(mg) => {
                let solved = super::dist_multigrid::solve(
                    comm,
                    &mut sys,
                    &set,
                    model,
                    params,
                    mg,
                    &b,
                    &mut x,
                    &mut self.hierarchy,
                    self.step + 1,
                )
                // An echo of another rank's failure in the build stays an echo.
                .map_err(|e| {
                    if is_echo(comm.rank(), &e) {
                        e
                    } else {
                        format!("step {}: {e}", self.step + 1)
                    }
                })?;
                stats.hierarchy_built = solved.built;
                stats.times.setup = solved.setup_seconds;
                stats.iterations = solved.iterations;
                stats.rel_residual = solved.rel_residual;
                if solved.not_converged {
                    let out_of_iterations = CgError::NotConverged {
                        iterations: solved.iterations,
                        rel_residual: solved.rel_residual,
                    };
                    let accepted = if self.accept_unconverged {
                        self.unconverged(comm, &mut sys, &b, &x, solved.iterations, &mut stats)
                    } else {
                        Err(out_of_iterations)
                    };
                    (stats.iterations, stats.rel_residual) = accepted.map_err(|e| {
                        format!("step {}: distributed multigrid CG: {e}", self.step + 1)
                    })?;
                }
                stats.fallback = solved.fallback;
                stats.coarse_values_per_cycle = solved.traffic.values_per_cycle;
                stats.cycles = solved.traffic.cycles;
            }
        }
        // The multigrid's set-up is its own phase, as on one process.
        stats.times.solve = t_solve.elapsed().as_secs_f64() - stats.times.setup;
        let t_post = Instant::now();

        // 6. New velocities of the owned fluid particles (slot = index in `mine`), also in
        // the local set for the diagnostics below.
        for (k, &r) in sys.owned_rows.iter().enumerate() {
            let l = sys.fluid.particle[r as usize] as usize;
            set_velocity(&mut self.mine, slot_of_local[l], &x[k * D..k * D + D]);
            set.particles.u[l] = self.mine.u[slot_of_local[l]];
        }

        // 7. What `Simulation::finish_step` computes after the velocities, on the owned
        // particles: the strain of this step's positions (the local set's; `mine` still
        // held the previous step's) and the pressure and dissipation of the new velocities,
        // which read the neighbours' new velocities: one exchange of the ghosts' u. An
        // owned particle's lists are complete, so its values are the one-process ones.
        set.refresh_velocities(comm);
        let state = State {
            model,
            particles: &set.particles,
            nbrs: &sys.nbrs,
            pairs: &sys.pairs,
        };
        let pressure = operators::pressure(&state, &set.particles.u);
        let mut shares = ExactSum::new();
        for (l, &owned) in set.owned.iter().enumerate() {
            if owned {
                let i = slot_of_local[l];
                self.mine.strain[i] = set.particles.strain[l];
                self.mine.pressure[i] = pressure[l];
                shares.add(dissipation_share(&state, &set.particles.u, l));
            }
        }
        let mut total = [0.0];
        reduction.sums(&[shares], &mut total);
        stats.dissipation_rate = model.volume * total[0];
        // An owned particle's lists are complete: its closest wall is the one-process one.
        self.closest_wall = closest_wall_contact(&set.particles, &sys.nbrs, |l| set.owned[l]);
        stats.times.post = t_post.elapsed().as_secs_f64();
        self.step += 1;
        Ok(stats)
    }

    /// The last iterate `x` of a CG that stopped after `iterations` without converging,
    /// accepted (`on_solver_failure = "continue"`) if its true residual ‖b − A x‖ / ‖b‖
    /// (exact sums over the ranks, the same on every rank) is finite, as one process
    /// accepts it: (iterations, that residual). Collective.
    fn unconverged<C: Communicator>(
        &self,
        comm: &C,
        sys: &mut LocalSystem<D>,
        b: &[f64],
        x: &[f64],
        iterations: usize,
        stats: &mut StepStats,
    ) -> Result<(usize, f64), CgError> {
        let mut ax = vec![0.0; x.len()];
        sys.apply(comm, x, &mut ax);
        let (mut r2, mut b2) = (ExactSum::new(), ExactSum::new());
        for (q, v) in ax.iter().zip(b) {
            r2.add((v - q) * (v - q));
            b2.add(v * v);
        }
        let mut sums = [0.0; 2];
        GlobalReduction::new(comm).sums(&[r2, b2], &mut sums);
        let rel_residual = if sums[1] > 0.0 {
            (sums[0] / sums[1]).sqrt()
        } else {
            sums[0].sqrt()
        };
        if !rel_residual.is_finite() {
            return Err(CgError::NotConverged {
                iterations,
                rel_residual,
            });
        }
        stats.unconverged = true;
        Ok((iterations, rel_residual))
    }

    /// Sorts `mine` canonically on the lattice (its cells in `grid.cell_of`).
    fn sort(&mut self, grid: &mut Grid<D>, rc: f64, lattice: &Domain<D>) -> Result<(), String> {
        let order = grid
            .build_by_id(&self.mine.x, &self.mine.id, rc, Some(lattice))
            .map_err(|e| e.message)?;
        self.mine.permute(order);
        Ok(())
    }

    /// Sends every particle i with `dest[i]` ≠ this rank to that rank (one all-to-all of the
    /// counts, one of the records) and appends those received, in rank order. Returns the
    /// particles sent, received, and the point-to-point traffic (non-empty parts).
    fn migrate<C: Communicator>(
        &mut self,
        comm: &C,
        dest: &[usize],
    ) -> Result<(usize, usize, Traffic), String> {
        let (rank, size) = (comm.rank() as usize, comm.size() as usize);
        let len = record_len(D);
        let p = &self.mine;
        let mut out: Vec<Vec<f64>> = vec![Vec::new(); size];
        let mut keep = Particles::<D>::default();
        for i in 0..p.len() {
            if dest[i] == rank {
                push_record_into(&mut keep, p, i);
                continue;
            }
            let o = &mut out[dest[i]];
            for v in [p.x[i], p.u[i], p.u_prev[i], p.u_prev2[i], p.unwrap[i]] {
                o.extend_from_slice(&v);
            }
            o.extend_from_slice(&[
                kind_code(p.kind[i]),
                p.material[i] as f64,
                p.motion[i] as f64,
                p.id[i] as f64,
                p.strain[i],
                p.pressure[i],
            ]);
        }
        let counts: Vec<Count> = out.iter().map(|o| o.len() as Count).collect();
        let mut their: Vec<Count> = vec![0; size];
        comm.all_to_all_into(&counts[..], &mut their[..]);
        let displs = super::halo::displacements;
        let send: Vec<f64> = out.concat();
        let mut recv = vec![0.0; their.iter().map(|&c| c as usize).sum()];
        {
            let send_part = Partition::new(&send[..], &counts[..], displs(&counts));
            let mut recv_part = PartitionMut::new(&mut recv[..], &their[..], displs(&their));
            comm.all_to_all_varcount_into(&send_part, &mut recv_part);
        }
        let traffic = Traffic {
            exchanges: 1,
            messages: counts.iter().filter(|&&c| c > 0).count() as u64,
            bytes: (send.len() * 8) as u64,
        };
        for r in recv.chunks_exact(len) {
            let vec = |k: usize| -> [f64; D] { std::array::from_fn(|c| r[k * D + c]) };
            let a = &r[5 * D..];
            let kind = kind_of_code(a[0])?;
            keep.push(vec(0), vec(1), kind, a[1] as u16, a[2] as u16);
            let j = keep.len() - 1;
            keep.u_prev[j] = vec(2);
            keep.u_prev2[j] = vec(3);
            keep.unwrap[j] = vec(4);
            keep.id[j] = a[3] as u32;
            keep.strain[j] = a[4];
            keep.pressure[j] = a[5];
        }
        self.mine = keep;
        Ok((send.len() / len, recv.len() / len, traffic))
    }
}

/// The particles of `p` that `keep` selects, every per-particle array (a rank's share of a
/// one-process state).
pub fn select<const D: usize>(p: &Particles<D>, keep: impl Fn(usize) -> bool) -> Particles<D> {
    let mut out = Particles::default();
    for i in (0..p.len()).filter(|&i| keep(i)) {
        push_record_into(&mut out, p, i);
    }
    out
}

/// Appends particle i of `p` to `to`, every per-particle array.
fn push_record_into<const D: usize>(to: &mut Particles<D>, p: &Particles<D>, i: usize) {
    to.push(p.x[i], p.u[i], p.kind[i], p.material[i], p.motion[i]);
    let j = to.len() - 1;
    to.u_prev[j] = p.u_prev[i];
    to.u_prev2[j] = p.u_prev2[i];
    to.unwrap[j] = p.unwrap[i];
    to.id[j] = p.id[i];
    to.strain[j] = p.strain[i];
    to.pressure[j] = p.pressure[i];
}

/// Every rank's `mine`, concatenated in rank order (one all-gather of the counts, one of the
/// values).
fn all_gather<C: Communicator>(comm: &C, mine: &[u64]) -> Vec<u64> {
    let size = comm.size() as usize;
    let n = mine.len() as Count;
    let mut counts = vec![0 as Count; size];
    comm.all_gather_into(&n, &mut counts[..]);
    let displs = super::halo::displacements(&counts);
    let mut all = vec![0u64; counts.iter().map(|&c| c as usize).sum()];
    {
        let mut part = PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
        comm.all_gather_varcount_into(mine, &mut part);
    }
    all
}

/// Sends `lists[k]` to `neighbours[k]` and receives theirs (a count, then the ids; empty
/// lists too, since every neighbour posts its receive), counting what this rank sent.
fn exchange_ids<C: Communicator>(
    comm: &C,
    neighbours: &[i32],
    lists: &[Vec<u32>],
    traffic: &mut Traffic,
) -> Vec<Vec<u32>> {
    let n = neighbours.len();
    let mine: Vec<u64> = lists.iter().map(|l| l.len() as u64).collect();
    let mut theirs = vec![0u64; n];
    mpi::request::multiple_scope(2 * n, |scope, reqs| {
        for (buf, &r) in theirs.chunks_mut(1).zip(neighbours) {
            let p = comm.process_at_rank(r);
            reqs.add(p.immediate_receive_into_with_tag(scope, buf, TAG_OFFER_COUNT));
        }
        for (k, &r) in neighbours.iter().enumerate() {
            let p = comm.process_at_rank(r);
            reqs.add(p.immediate_send_with_tag(scope, &mine[k..k + 1], TAG_OFFER_COUNT));
        }
        let mut done = Vec::with_capacity(2 * n);
        reqs.wait_all(&mut done);
    });
    let mut received: Vec<Vec<u32>> = theirs.iter().map(|&c| vec![0u32; c as usize]).collect();
    mpi::request::multiple_scope(2 * n, |scope, reqs| {
        for (buf, &r) in received.iter_mut().zip(neighbours) {
            let p = comm.process_at_rank(r);
            reqs.add(p.immediate_receive_into_with_tag(scope, &mut buf[..], TAG_OFFER_IDS));
        }
        for (list, &r) in lists.iter().zip(neighbours) {
            let p = comm.process_at_rank(r);
            reqs.add(p.immediate_send_with_tag(scope, &list[..], TAG_OFFER_IDS));
        }
        let mut done = Vec::with_capacity(2 * n);
        reqs.wait_all(&mut done);
    });
    let bytes: usize = lists.iter().map(|l| 8 + 4 * l.len()).sum();
    traffic.exchanges += 1;
    traffic.messages += 2 * n as u64;
    traffic.bytes += bytes as u64;
    received
}
