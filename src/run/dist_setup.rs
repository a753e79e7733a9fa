//! The set-up of a distributed run (docs/parallel.md "Set-up and restart on the ranks"):
//! from the whole run's particles (a case's generated lattice or a checkpoint's decoded
//! particles, in creation order) to this rank's share, with nothing of the whole run left
//! once it returns.
//!
//! **What stays.** The particles of this rank's cells (the cut of [`Decomposition::new`],
//! the one a whole-state start used), with the strain and pressure one process computes at
//! the start ([`crate::simulation::Simulation::new`]); the model, walls, domain and solver
//! (sizes of the case's tables, not of the particles); the particle counts, the whole
//! state's energies and the particles' bounding box (the guards' box).
//!
//! **Why the bits are one process's.** The whole particles are sorted canonically (by cell
//! of the one-process lattice, by id within a cell: `Grid::build_by_id`), as
//! `Simulation::new` sorts them. The rank then keeps its owned cells and the two rings of
//! cells around them (the *local set*) and builds its lists over those on the same lattice:
//! an owned particle's list lies in the first ring, and a first-ring particle's list, whose
//! strain the owned pressure reads, in the second; so the strain and pressure of every
//! owned particle are the one-process values, summed in the same order. The kinetic and
//! potential energies are the one-process loops over the whole sorted particles (they need
//! no neighbours); the elastic energy needs the strain, so the ranks send their owned
//! particles' non-zero shares with their canonical index to rank 0, which adds them in that
//! order (a zero share leaves a sum of non-negative shares unchanged): the one-process sum.
//!
//! **The transient.** Every rank holds the whole run's particles (creation order, then
//! sorted): 145 B of records per particle in 3D, ~20 B of the generator's and the sort's
//! indices, and one array's copy while `Particles::permute` reorders it (a restart also holds
//! the file's bytes while it decodes); nothing of their neighbour lists (the bulk of a
//! whole-state start: lists, pair kernels). A streamed generation (each rank generating only
//! the lattice points of its cells, after passes that find the box and count the points per
//! cell) and a restart reading the fixed-size records in chunks would remove it.

use crate::error::RunError;
use crate::neighbor::{Domain, Grid, Neighbors};
use crate::parallel::decomposition::list_cutoff;
use crate::parallel::migrate::select;
use crate::parallel::{Decomposition, WorkWeights};
use crate::particles::{Particles, WallMotion};
use crate::physics::energy::{kinetic_at, Energies};
use crate::physics::terms::elasticity::elastic_at;
use crate::physics::terms::gravity::potential_at;
use crate::physics::{operators, Model, PairKernels, State};
use crate::setup::SetupParts;
use crate::simulation::{set_wall_velocities, InitialGuess};
use crate::solver::LinearSolver;
use mpi::traits::*;

/// This rank's share of the run at its start.
pub struct RankShare<const D: usize> {
    pub model: Model<D>,
    pub solver: LinearSolver<D>,
    pub walls: Vec<WallMotion<D>>,
    pub domain: Option<Domain<D>>,
    pub initial_guess: InitialGuess,
    /// The particles of this rank's cells, in the canonical order, with the strain and
    /// pressure of the state.
    pub mine: Particles<D>,
    /// Particles of the whole run.
    pub n_fluid: usize,
    pub n_wall: usize,
    /// The whole run's kinetic and potential energies (the one-process sums); the elastic
    /// one is [`whole_elastic_energy`]'s.
    pub kinetic: f64,
    pub potential: f64,
    /// The canonical index (in the whole sorted state) and elastic energy of every owned
    /// particle whose share is not zero, for [`whole_elastic_energy`].
    elastic_shares: Vec<(u64, f64)>,
    /// Particles generated (or decoded) for the set-up and dropped, and of the local set.
    pub transient_particles: usize,
    pub local_particles: usize,
}

/// Takes rank `rank`'s share (of `ranks`) of the whole particles of `parts`, dropping the
/// rest (docs in the module). No MPI: every rank computes the same cut.
pub fn take_share<const D: usize>(
    parts: SetupParts<D>,
    weights: WorkWeights,
    rank: usize,
    ranks: usize,
) -> Result<RankShare<D>, RunError> {
    let SetupParts {
        model,
        mut particles,
        walls,
        domain,
        solver,
        initial_guess,
    } = parts;
    let transient_particles = particles.len();
    set_wall_velocities(&mut particles, &walls);
    let rc = model.coupling_radius();
    let mut grid = Grid::default();
    let order = grid.build_by_id(&particles.x, &particles.id, rc, domain.as_ref())?;
    particles.permute(order);
    // The one-process lattice, for the local set's lists: the domain, or the box of every
    // particle (what `Grid::build` takes without a domain).
    let lattice = domain
        .clone()
        .unwrap_or_else(|| bounding_domain(&particles.x));

    let n_fluid = particles.fluid_count();
    let n_wall = particles.len() - n_fluid;
    // `physics::energy::energies`' loops, on the same sorted particles.
    let (mut kinetic, mut potential) = (0.0, 0.0);
    for i in 0..particles.len() {
        kinetic += kinetic_at(&model, &particles, i);
        potential += potential_at(&model, &particles, i);
    }

    let dec = Decomposition::new(&grid, &particles.kind, weights, ranks).map_err(RunError::new)?;
    let ring = rings(&grid, &dec, rank);
    let near = |i: usize| ring[grid.cell_of[i] as usize] != FAR;
    let canonical: Vec<u64> = (0..particles.len() as u64)
        .filter(|&i| near(i as usize))
        .collect();
    let mut local = select(&particles, near);
    let mut owned: Vec<bool> = canonical
        .iter()
        .map(|&i| ring[grid.cell_of[i as usize] as usize] == OWNED)
        .collect();
    // Nothing of the whole run from here on.
    drop(ring);
    drop(grid);
    drop(particles);
    drop(dec);

    // The local set is a subset of a canonical order, so canonical itself on the same
    // lattice; sorted anyway if not (the permutation carries the flags along).
    let mut lgrid = Grid::default();
    let order = lgrid
        .build_by_id(&local.x, &local.id, rc, Some(&lattice))?
        .to_vec();
    let mut canonical = canonical;
    if order.iter().enumerate().any(|(i, &o)| o as usize != i) {
        local.permute(&order);
        canonical = order.iter().map(|&o| canonical[o as usize]).collect();
        owned = order.iter().map(|&o| owned[o as usize]).collect();
    }
    let mut nbrs = Neighbors::default();
    nbrs.build(
        &lgrid,
        &local.x,
        domain.as_ref(),
        list_cutoff(&model, &local.kind),
        model.kp.radius,
    );
    let mut pairs = PairKernels::default();
    pairs.build(&model, &nbrs, &local.x);
    operators::strain(&model, &nbrs, &mut local.strain);
    let state = State {
        model: &model,
        particles: &local,
        nbrs: &nbrs,
        pairs: &pairs,
    };
    let pressure = operators::pressure(&state, &local.u);
    local.pressure = pressure;
    let elastic_shares: Vec<(u64, f64)> = (0..local.len())
        .filter(|&l| owned[l])
        .map(|l| (canonical[l], elastic_at(&model, &local, l)))
        .filter(|&(_, e)| e != 0.0)
        .collect();
    let local_particles = local.len();
    let mine = select(&local, |l| owned[l]);
    Ok(RankShare {
        model,
        solver,
        walls,
        domain,
        initial_guess,
        mine,
        n_fluid,
        n_wall,
        kinetic,
        potential,
        elastic_shares,
        transient_particles,
        local_particles,
    })
}

/// The ring of each cell around rank `rank`'s cells: [`OWNED`], [`RING_1`] (adjacent to an
/// owned cell), [`RING_2`] (adjacent to those), or [`FAR`]. Periodic axes wrap, as the
/// lists do.
fn rings<const D: usize>(grid: &Grid<D>, dec: &Decomposition, rank: usize) -> Vec<u8> {
    let mut ring = vec![FAR; grid.cell_count()];
    for &c in dec.owned_cells(rank) {
        ring[c] = OWNED;
    }
    for mark in [RING_1, RING_2] {
        let inner: Vec<usize> = (0..ring.len()).filter(|&c| ring[c] < mark).collect();
        for c in inner {
            grid.for_each_adjacent_cell(&grid.coords(c), |a| {
                if ring[a] == FAR {
                    ring[a] = mark;
                }
            });
        }
    }
    ring
}

const OWNED: u8 = 0;
const RING_1: u8 = 1;
const RING_2: u8 = 2;
const FAR: u8 = 3;

/// The box of every position, as a domain without periodic axes (the lattice `Grid::build`
/// makes without a domain, from the same function).
fn bounding_domain<const D: usize>(x: &[[f64; D]]) -> Domain<D> {
    let (min, max, periodic) = crate::neighbor::bounding_box(x);
    Domain { min, max, periodic }
}

/// The whole run's energies at the start, the same bits on every rank and as one process:
/// the elastic shares gathered on rank 0 and added in the canonical order, then broadcast.
/// Collective.
pub fn whole_energies<C: Communicator, const D: usize>(comm: &C, share: &RankShare<D>) -> Energies {
    let local: Vec<f64> = share
        .elastic_shares
        .iter()
        .flat_map(|&(i, e)| [i as f64, e])
        .collect();
    let (all, _) = crate::parallel::halo::gather_to_root(comm, &local);
    let mut elastic = 0.0f64;
    if comm.rank() == 0 {
        // Canonical indices are exact in f64 (below 2^53) and distinct.
        let mut pairs: Vec<&[f64]> = all.chunks_exact(2).collect();
        pairs.sort_by(|a, b| a[0].total_cmp(&b[0]));
        for p in pairs {
            elastic += p[1];
        }
    }
    let root = comm.process_at_rank(0);
    root.broadcast_into(&mut elastic);
    Energies {
        kinetic: share.kinetic,
        potential: share.potential,
        elastic,
        // Surface tension is refused before the set-up.
        surface: 0.0,
    }
}
