//! `mpirun -np N mph-halo-check CASE...`: checks the decomposition and the halo exchange on
//! real MPI ranks (built with `--features mpi`; run by `tests/mpi/mpi_halo.rs`).
//!
//! Every rank builds the case at t = 0 on its own (the one-process state and neighbour
//! lists, the reference), decomposes it over the N ranks, keeps only its owned particles,
//! asks the owners for its ghosts (the halo plan) and receives their positions and
//! velocities by the halo exchange. It then checks that
//! - every ghost received the owner's positions and velocities, bit for bit;
//! - the neighbour lists built from owned + ghost particles alone give every owned particle
//!   the neighbours (by id), and the distances within h_p, of the one-process lists;
//! - the distributed dot product of the owned fluid velocities equals the one-process
//!   exact dot product bit for bit (and the plain chunked one to round-off).
//!
//! The velocities at t = 0 are zero, so the check first sets a smooth, particle-dependent
//! velocity field on the one-process state. Prints one line per rank and case; exits 1 if
//! any check failed on any rank, 2 on bad input.

use mph::case::load_case;
use mph::neighbor::{Grid, Neighbors};
use mph::parallel::decomposition::list_cutoff;
use mph::parallel::exact_sum::exact_dot;
use mph::parallel::exact_sum::ExactSum;
use mph::parallel::halo::{global_dot, global_sum, HaloPlan};
use mph::parallel::status::report_line;
use mph::parallel::{Decomposition, WorkWeights};
use mph::setup::build_simulation;
use mpi::traits::*;
use std::collections::HashMap;
use std::process::ExitCode;

fn main() -> ExitCode {
    let Some(universe) = mpi::initialize() else {
        eprintln!("mph-halo-check: MPI could not be initialised");
        return ExitCode::from(2);
    };
    let world = universe.world();
    let cases: Vec<String> = std::env::args().skip(1).collect();
    if cases.is_empty() {
        eprintln!("usage: mpirun -np N mph-halo-check CASE...");
        return ExitCode::from(2);
    }
    let mut failures = 0u64;
    for path in &cases {
        // Bad input on any rank stops every rank, before any exchange.
        let loaded = load_case(std::path::Path::new(path), &[]);
        if let Err(e) = &loaded {
            report_line(&format!("mph-halo-check: rank {}: {e}", world.rank()));
        }
        if !agree(&world, loaded.is_err(), "its case") {
            return ExitCode::from(2);
        }
        let case = loaded.expect("agreed");
        let result = match case.dimension {
            2 => check::<2>(&world, &case, path),
            _ => check::<3>(&world, &case, path),
        };
        match result {
            Ok(f) => failures += f,
            Err(Stop::Input) => return ExitCode::from(2),
            Err(Stop::Failed(e)) => {
                eprintln!("mph-halo-check: rank {}: {path}: {e}", world.rank());
                failures += 1;
            }
        }
    }
    // Every rank learns whether any rank failed, so all exit alike.
    let mut total = 0u64;
    world.all_reduce_into(
        &failures,
        &mut total,
        mpi::collective::SystemOperation::sum(),
    );
    if total == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

enum Stop {
    /// Bad input somewhere: every rank has agreed to stop.
    Input,
    /// A check could not run on this rank.
    Failed(String),
}

impl From<String> for Stop {
    fn from(e: String) -> Self {
        Stop::Failed(e)
    }
}

/// Every rank learns whether some rank failed before anything else is exchanged.
fn agree(world: &impl Communicator, failed: bool, what: &str) -> bool {
    mph::parallel::status::agree(world, failed, "mph-halo-check", what)
}

/// The checks of one case on this rank; the number of failed checks.
fn check<const D: usize>(
    world: &impl Communicator,
    case: &mph::case::Case,
    path: &str,
) -> Result<u64, Stop> {
    let (rank, size) = (world.rank() as usize, world.size() as usize);
    let built = build_simulation::<D>(case, path).map_err(|e| e.to_string());
    if let Err(e) = &built {
        report_line(&format!("mph-halo-check: rank {rank}: {path}: {e}"));
    }
    if !agree(world, built.is_err(), "its case") {
        return Err(Stop::Input);
    }
    let mut sim = built.expect("agreed");
    // A velocity field that differs from particle to particle and component to component.
    for (u, x) in sim.particles.u.iter_mut().zip(&sim.particles.x) {
        *u = std::array::from_fn(|k| (977.0 * x[k] + 0.3 * k as f64).sin() + 0.25 * x[0]);
    }
    let p = &sim.particles;
    let grid = &sim.grid;
    let domain = sim.domain.as_ref();
    let cutoff = list_cutoff(&sim.model, &p.kind);
    let dec = Decomposition::new(grid, &p.kind, WorkWeights::default(), size)?;

    // This rank's particles: the owned ones in the one-process order.
    let owned: Vec<usize> = (0..p.len())
        .filter(|&i| dec.owner_of_particle(grid, i) == rank)
        .collect();
    let local_of_id: HashMap<u32, usize> = owned
        .iter()
        .enumerate()
        .map(|(l, &i)| (p.id[i], l))
        .collect();
    // What it needs: its ghosts, grouped by owner, from the owners of its ghost cells.
    let ghosts = dec.ghost_particles(grid, &p.x, domain, rank, &cutoff);
    let mut neighbours: Vec<usize> = dec
        .ghost_cells(grid, rank)
        .iter()
        .filter_map(|&c| dec.owner_of_cell(c))
        .collect();
    neighbours.sort_unstable();
    neighbours.dedup();
    let needed: Vec<Vec<u32>> = neighbours
        .iter()
        .map(|&n| {
            ghosts
                .iter()
                .filter(|&&j| dec.owner_of_particle(grid, j) == n)
                .map(|&j| p.id[j])
                .collect()
        })
        .collect();
    let neighbours: Vec<i32> = neighbours.iter().map(|&n| n as i32).collect();
    let mut plan = HaloPlan::new(world, owned.len(), neighbours, &needed, &local_of_id)?;

    // Owned values only; the ghost slots start as NaN and must be filled by the exchange.
    let n_local = owned.len() + plan.ghosts();
    let mut ids: Vec<u32> = owned.iter().map(|&i| p.id[i]).collect();
    ids.extend(needed.iter().flatten());
    let mut x = vec![[f64::NAN; D]; n_local];
    let mut u = vec![[f64::NAN; D]; n_local];
    for (l, &i) in owned.iter().enumerate() {
        x[l] = p.x[i];
        u[l] = p.u[i];
    }
    plan.exchange(world, &mut x);
    plan.exchange(world, &mut u);

    let mut failures = 0u64;
    let mut fail = |what: String| {
        if failures < 5 {
            eprintln!("mph-halo-check: rank {rank} of {size}: {path}: {what}");
        }
        failures += 1;
    };
    let global_of_id: HashMap<u32, usize> = (0..p.len()).map(|i| (p.id[i], i)).collect();
    let bits = |v: &[f64; D]| v.map(f64::to_bits);
    for l in owned.len()..n_local {
        let g = global_of_id[&ids[l]];
        if bits(&x[l]) != bits(&p.x[g]) || bits(&u[l]) != bits(&p.u[g]) {
            fail(format!(
                "ghost {} received {:?} {:?}, owner has {:?} {:?}",
                ids[l], x[l], u[l], p.x[g], p.u[g]
            ));
        }
    }

    // Neighbour lists of the local particles alone (their own grid and order).
    let mut local_grid = Grid::default();
    let order = local_grid
        .build(&x, sim.model.coupling_radius(), domain)
        .map_err(|e| e.message)?
        .to_vec();
    let x_sorted: Vec<[f64; D]> = order.iter().map(|&o| x[o as usize]).collect();
    let id_sorted: Vec<u32> = order.iter().map(|&o| ids[o as usize]).collect();
    let is_owned: Vec<bool> = order.iter().map(|&o| (o as usize) < owned.len()).collect();
    let kind_sorted: Vec<_> = id_sorted
        .iter()
        .map(|id| p.kind[global_of_id[id]])
        .collect();
    let local_cutoff = list_cutoff(&sim.model, &kind_sorted);
    let mut nbrs = Neighbors::default();
    nbrs.build(
        &local_grid,
        &x_sorted,
        domain,
        &local_cutoff,
        sim.model.kp.radius,
    );
    let mut compared = 0usize;
    for i in (0..x_sorted.len()).filter(|&i| is_owned[i]) {
        let g = global_of_id[&id_sorted[i]];
        let near = |list: &Neighbors<D>, ids: &dyn Fn(usize) -> u32, i: usize| {
            let mut v: Vec<(u32, u64)> = list
                .pressure_range(i)
                .map(|e| (ids(list.j[e] as usize), list.r[e].to_bits()))
                .collect();
            v.sort_unstable();
            v
        };
        let far = |list: &Neighbors<D>, ids: &dyn Fn(usize) -> u32, i: usize| {
            let mut v: Vec<u32> = list.far_range(i).map(|e| ids(list.j[e] as usize)).collect();
            v.sort_unstable();
            v
        };
        let local_id = |j: usize| id_sorted[j];
        let serial_id = |j: usize| p.id[j];
        if near(&nbrs, &local_id, i) != near(&sim.nbrs, &serial_id, g)
            || far(&nbrs, &local_id, i) != far(&sim.nbrs, &serial_id, g)
        {
            fail(format!(
                "particle {} has other neighbours than on one process",
                id_sorted[i]
            ));
        }
        compared += 1;
    }
    // Every particle is some rank's owned particle exactly once.
    let mut all_owned = 0u64;
    world.all_reduce_into(
        &(compared as u64),
        &mut all_owned,
        mpi::collective::SystemOperation::sum(),
    );
    if all_owned != p.len() as u64 {
        fail(format!(
            "{all_owned} particles owned over all ranks, {} exist",
            p.len()
        ));
    }

    // The distributed dot product of the fluid velocities against the one-process one.
    let flat = |v: &[[f64; D]], take: &dyn Fn(usize) -> bool| -> Vec<f64> {
        (0..v.len())
            .filter(|&i| take(i))
            .flat_map(|i| v[i])
            .collect()
    };
    let mine = flat(&u[..owned.len()], &|l| p.kind[owned[l]].is_unknown());
    let distributed = global_dot(world, &mine, &mine);
    let everyone = flat(&p.u, &|i| p.kind[i].is_unknown());
    let serial = exact_dot(&everyone, &everyone).value();
    let plain = mph::linalg::ops::dot(&everyone, &everyone);
    if distributed.to_bits() != serial.to_bits() {
        fail(format!(
            "distributed dot {distributed:e} != one-process exact dot {serial:e}"
        ));
    }
    if (distributed - plain).abs() > 1e-12 * plain.abs() {
        fail(format!(
            "distributed dot {distributed:e} far from the chunked dot {plain:e}"
        ));
    }
    // A global sum of one value per rank: the rank numbers.
    let mut one = ExactSum::new();
    one.add(rank as f64);
    let ranks_sum = global_sum(world, &one);
    if ranks_sum != (size * (size - 1) / 2) as f64 {
        fail(format!("sum of the rank numbers {ranks_sum}"));
    }
    println!(
        "rank {rank} of {size}: {path}: {} owned, {} ghosts from {} ranks ({} B per velocity \
         exchange), {compared} lists compared, dot {distributed:.17e}, {failures} failures",
        owned.len(),
        plan.ghosts(),
        plan.neighbours.len(),
        plan.recv_bytes(D),
    );
    Ok(failures)
}
