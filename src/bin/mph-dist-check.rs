//! `mpirun -np N mph-dist-check [--steps K | --advance K] CASE[,KEY=VALUE...]...`: one time
//! step's system built and solved on N ranks against one process, bit for bit, or K whole
//! steps advanced on the N ranks with particle migration against K one-process steps
//! (built with `--features mpi`; run by `tests/mpi/mpi_dist.rs`; docs/parallel.md "Distributed
//! system", "Many steps: migration").
//!
//! With `--advance K` every rank builds the case at t = 0, keeps the particles of its cells
//! (the cut at t = 0) and advances them K steps with `parallel::migrate` (the move, the cut
//! again, the migration, the halo, the system and its exact-sum Jacobi-CG), while it also
//! advances the whole case on its own with the same solver (`exact_jacobi_cg` with `Local`
//! sums) as the reference. After every step each rank checks that its owned particles'
//! positions and velocities are the reference's bits (by id), that the distributed CG took
//! the reference's iterations, and that every particle is owned by exactly one rank; it
//! prints the step's migration, halo and cut, then a summary line.
//!
//! Every rank runs the case on its own for K steps (default 2) and prepares the next: the
//! one-process state, b, the matrix-free A and their solve are the reference. It then keeps
//! its owned particles, gets its ghosts from their owners (positions, velocities,
//! attributes; then their owners' strain), builds the pair data, b and A over owned + ghost
//! particles, and checks on every rank that
//! - b and the diagonal blocks of A of its owned rows are the one-process bits;
//! - y = A x distributed (one exchange of x's ghost rows, the local product) is the
//!   one-process product on the owned rows, bit for bit;
//! - Jacobi-CG with exact sums on the N ranks takes the iterations of the same CG on one
//!   process and gives the same solution bits on the owned rows.
//!
//! Then prints per rank the traffic of each phase (messages and bytes it sent, all-reduces).
//!
//! With `--solver mgcg` (2D cases whose `[solver] method` is a multigrid method;
//! docs/parallel.md "Hierarchy") it also checks the distributed multigrid
//! (`parallel::dist_multigrid`): every owned row gets its one-process index and cell, the
//! distributed V-cycle applied to a vector equals the one-process `MgPreconditioner` to
//! 1e-10 relative, the spectral bound the one-process one to 1e-12, and the multigrid CG
//! takes the shipped one-process solver's iterations within 1, to its solution within 1e-6;
//! with `--advance K` the steps are solved by it and compared with `Simulation::step` (the
//! iterations within 1, the velocities to 1e-6 relative). On a 3D case (the shipped
//! matrix-free multigrid) the one-step check is level 1's on the ranks instead
//! (`level1_check`: the distributed A₁ product against one process's A₁, the level-1
//! bound, the cycle with level 1 on the ranks against level 1 on rank 0, and A₂ summed on
//! rank 0 from the ranks' parts against one process's A₂ with no A₁ sent at the build;
//! `level2_check`: A₂'s rows assembled on their level-2 owners against one process's A₂
//! and rank 0's bits, their distributed product and Lanczos bound); `--advance K`
//! compares the iterations and velocities with `Simulation::step` as in 2D.
//! Exits 0 if every check passed on every rank, 1 if one failed, 2 on bad input on any rank
//! (every rank agrees on the status before it communicates, so none waits for a rank that
//! has stopped, and the message names the rank that failed).

use mph::case::load_case;
use mph::linalg::precond::LinearOperator;
use mph::linalg::sym_csr::SymmetricBlockCsr;
use mph::linalg::Preconditioner;
use mph::linalg::{cg, CgParams, CgWorkspace, Jacobi};
use mph::multigrid::hierarchy::{aggregate, LevelSmoother};
use mph::multigrid::smoother::Spectrum;
use mph::multigrid::{MgPreconditioner, Multigrid, MultigridParams};
use mph::parallel::dist_multigrid::{self, DistMultigrid};
use mph::parallel::distributed::{GlobalReduction, LocalSet, LocalSystem};
use mph::parallel::exact_cg::{exact_jacobi_cg, inverse_diagonal, Local};
use mph::parallel::exact_sum::exact_dot;
use mph::parallel::halo::{global_dot, HaloPlan};
use mph::parallel::migrate::{DistSolver, DistributedRun};
use mph::parallel::{Decomposition, WorkWeights};
use mph::particles::Particles;
use mph::physics::assembly::stream_system;
use mph::physics::matrix_free::PairOperator;
use mph::physics::Assembly;
use mph::setup::build_simulation;
use mph::simulation::Simulation;
use mph::solver::{Method, SolveReport};
use mpi::collective::SystemOperation;
use mpi::traits::*;
use std::collections::HashMap;
use std::process::ExitCode;

/// Exit code of bad input (docs/cli.md's convention).
const BAD_INPUT: u8 = 2;

fn main() -> ExitCode {
    let Some(universe) = mpi::initialize() else {
        eprintln!("mph-dist-check: MPI could not be initialised");
        return ExitCode::from(BAD_INPUT);
    };
    let world = universe.world();
    let rank = world.rank();
    let mut args = std::env::args().skip(1).peekable();
    let mut steps = 2usize;
    let mut advance = None;
    let mut multigrid = false;
    let mut cases = Vec::new();
    let mut usage = None;
    while let Some(a) = args.next() {
        if a == "--steps" {
            match args.next().and_then(|v| v.parse().ok()) {
                Some(k) => steps = k,
                None => usage = Some("--steps needs a number".to_string()),
            }
        } else if a == "--solver" {
            match args.next().as_deref() {
                Some("mgcg") => multigrid = true,
                Some("jacobi") => multigrid = false,
                other => {
                    usage = Some(format!(
                        "--solver needs mgcg or jacobi, got {}",
                        other.unwrap_or("nothing")
                    ))
                }
            }
        } else if a == "--advance" {
            match args.next().and_then(|v| v.parse().ok()) {
                Some(k) => advance = Some(k),
                None => usage = Some("--advance needs a number".to_string()),
            }
        } else {
            cases.push(a);
        }
    }
    if cases.is_empty() {
        usage = Some("no case given".into());
    }
    if let Some(u) = &usage {
        eprintln!(
            "mph-dist-check: rank {rank}: {u}\nusage: mpirun -np N mph-dist-check [--solver mgcg|jacobi] [--steps K | --advance K] CASE[,KEY=VALUE...]..."
        );
    }
    if !agree(&world, usage.is_some(), "its arguments") {
        return ExitCode::from(BAD_INPUT);
    }
    let mut failures = 0u64;
    for spec in &cases {
        let mut parts = spec.split(',');
        let path = parts.next().unwrap_or_default().to_string();
        let overrides: Vec<String> = parts.map(str::to_string).collect();
        // Reading and building the case: bad input on any rank stops every rank.
        let loaded = load_case(std::path::Path::new(&path), &overrides).map_err(|e| e.to_string());
        if let Err(e) = &loaded {
            mph::parallel::status::report_line(&format!("mph-dist-check: rank {rank}: {e}"));
        }
        if !agree(&world, loaded.is_err(), &format!("the case {path}")) {
            return ExitCode::from(BAD_INPUT);
        }
        let case = loaded.expect("agreed");
        let mg = multigrid;
        let result = match (case.dimension, advance) {
            (2, Some(k)) => prepare::<2>(&world, &case, &path, 0)
                .and_then(|sim| advance_check(&world, sim, spec, k, mg)),
            (_, Some(k)) => prepare::<3>(&world, &case, &path, 0)
                .and_then(|sim| advance_check(&world, sim, spec, k, mg)),
            (2, None) => prepare::<2>(&world, &case, &path, steps)
                .and_then(|sim| sim_prepared(sim).and_then(|sim| check(&world, sim, spec, mg))),
            _ => prepare::<3>(&world, &case, &path, steps)
                .and_then(|sim| sim_prepared(sim).and_then(|sim| check(&world, sim, spec, mg))),
        };
        match result {
            Ok(f) => failures += f,
            Err(Stop::Input) => return ExitCode::from(BAD_INPUT),
            Err(Stop::Failed(e)) => {
                eprintln!("mph-dist-check: rank {rank}: {spec}: {e}");
                failures += 1;
            }
        }
    }
    let mut total = 0u64;
    world.all_reduce_into(&failures, &mut total, SystemOperation::sum());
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

/// Every rank learns whether some rank failed before anything else is exchanged.
fn agree(world: &impl Communicator, failed: bool, what: &str) -> bool {
    mph::parallel::status::agree(world, failed, "mph-dist-check", what)
}

/// The one-process state K steps in (every rank alike).
fn prepare<const D: usize>(
    world: &impl Communicator,
    case: &mph::case::Case,
    path: &str,
    steps: usize,
) -> Result<Simulation<D>, Stop> {
    let rank = world.rank();
    let built = build_simulation::<D>(case, path).map_err(|e| e.to_string());
    if let Err(e) = &built {
        eprintln!("mph-dist-check: rank {rank}: {e}");
    }
    if !agree(world, built.is_err(), &format!("the case {path}")) {
        return Err(Stop::Input);
    }
    let mut sim = built.expect("agreed");
    for _ in 0..steps {
        sim.step()
            .map_err(|e| Stop::Failed(format!("one-process step: {e:?}")))?;
    }
    Ok(sim)
}

/// The case's multigrid parameters for `--solver mgcg` (every rank alike): bad input if
/// the case's method is not a multigrid method or the distributed multigrid refuses them.
fn multigrid_params<const D: usize>(
    world: &impl Communicator,
    sim: &Simulation<D>,
    spec: &str,
) -> Result<MultigridParams, Stop> {
    let rank = world.rank();
    let params = match (&sim.solver.multigrid, sim.solver.method) {
        (_, Method::Cg | Method::JacobiCg) | (None, _) => Err(format!(
            "--solver mgcg needs a multigrid [solver] method in the case, not {}",
            sim.solver.method.name()
        )),
        (Some(p), _) => dist_multigrid::supported(p).map(|()| p.clone()),
    };
    if let Err(e) = &params {
        eprintln!("mph-dist-check: rank {rank}: {spec}: {e}");
    }
    if !agree(world, params.is_err(), &format!("the case {spec}")) {
        return Err(Stop::Input);
    }
    Ok(params.expect("agreed"))
}

/// `sim` with its next step prepared (moved, sorted, its system built).
fn sim_prepared<const D: usize>(mut sim: Simulation<D>) -> Result<Simulation<D>, Stop> {
    sim.prepare_step()
        .map_err(|e| Stop::Failed(format!("one-process step: {e:?}")))?;
    Ok(sim)
}

/// One one-process step solved with the exact-sum Jacobi-CG (the reference of a
/// distributed run): its iterations.
fn reference_step<const D: usize>(
    sim: &mut Simulation<D>,
    params: &CgParams,
) -> Result<usize, String> {
    let times = sim
        .prepare_step()
        .map_err(|e| format!("one-process step: {e:?}"))?;
    let op = PairOperator::new(&sim.state(), &sim.fluid, sim.domain.as_ref());
    let inv = inverse_diagonal(&op.block_diagonal());
    let mut x = sim.last_x0.clone();
    let r = exact_jacobi_cg(
        &mut |v, w| op.apply(v, w),
        &inv,
        &sim.assembly.rhs,
        &mut x,
        params,
        &mut Local,
    )
    .map_err(|e| format!("one-process exact CG: {e}"))?;
    let report = SolveReport {
        iterations: r.iterations,
        rel_residual: r.rel_residual,
        ..SolveReport::default()
    };
    sim.finish_step(x, report, times)
        .map_err(|e| format!("one-process step: {e:?}"))?;
    Ok(r.iterations)
}

/// `steps` steps on the ranks with migration against one process; the checks that failed.
fn advance_check<const D: usize>(
    world: &impl Communicator,
    mut sim: Simulation<D>,
    spec: &str,
    steps: usize,
    multigrid: bool,
) -> Result<u64, Stop> {
    let (rank, size) = (world.rank() as usize, world.size() as usize);
    let solver = if multigrid {
        DistSolver::Multigrid(multigrid_params(world, &sim, spec)?)
    } else {
        DistSolver::JacobiCg
    };
    let weights = WorkWeights::default();
    let dec =
        Decomposition::new(&sim.grid, &sim.particles.kind, weights, size).map_err(Stop::Failed)?;
    // A fresh case: sim.step = 0.
    let mut run = DistributedRun::from_simulation(&sim, &dec, weights, rank);
    let params = CgParams {
        tolerance: sim.solver.params.tolerance,
        max_iterations: sim.solver.params.max_iterations,
    };
    let mut failures = 0u64;
    let mut fail = |what: String| {
        if failures < 5 {
            eprintln!("mph-dist-check: rank {rank} of {size}: {spec}: {what}");
        }
        failures += 1;
    };
    let (mut iterations, mut migrated) = (Vec::new(), 0u64);
    let (mut max_imbalance, mut ghosts_max) = (1.0f64, 0usize);
    let t0 = std::time::Instant::now();
    // The distributed steps alone (after a barrier: the slowest rank's time) and the
    // one-process reference steps on this rank.
    let (mut dist_seconds, mut reference_seconds) = (0.0, 0.0);
    for step in 1..=steps {
        world.barrier();
        let t_step = std::time::Instant::now();
        let stats = run
            .step_with(world, &sim.model, &params, &solver)
            .map_err(|e| Stop::Failed(format!("distributed step {step}: {e}")))?;
        dist_seconds += t_step.elapsed().as_secs_f64();
        let t_step = std::time::Instant::now();
        let reference = match solver {
            DistSolver::JacobiCg => reference_step(&mut sim, &params).map_err(Stop::Failed)?,
            // The shipped one-process solver of the case (`Simulation::step`).
            DistSolver::Multigrid(_) => {
                sim.step()
                    .map_err(|e| Stop::Failed(format!("one-process step: {e:?}")))?
                    .solve
                    .iterations
            }
        };
        reference_seconds += t_step.elapsed().as_secs_f64();
        // Exact sums throughout with Jacobi; with the multigrid the preconditioner is the
        // one-process one to round-off, so the iterations may differ by one.
        let allowed = if multigrid { 1 } else { 0 };
        if stats.iterations.abs_diff(reference) > allowed {
            fail(format!(
                "step {step}: distributed CG took {} iterations, one process {reference}",
                stats.iterations
            ));
        }
        if stats.fallback {
            fail(format!(
                "step {step}: the distributed multigrid fell back to Jacobi-CG"
            ));
        }
        let p = &sim.particles;
        let index_of_id: HashMap<u32, usize> = (0..p.len()).map(|i| (p.id[i], i)).collect();
        let bits = |v: &[f64; D]| v.map(f64::to_bits);
        let mut differing = 0usize;
        let mut unknown = 0usize;
        // Largest |Δu|, |u|, |Δx| over the owned particles (the multigrid's comparison).
        let mut dev = [0.0f64; 3];
        let m = &run.mine;
        for i in 0..m.len() {
            match index_of_id.get(&m.id[i]) {
                Some(&g) => {
                    if bits(&m.x[i]) != bits(&p.x[g]) || bits(&m.u[i]) != bits(&p.u[g]) {
                        differing += 1;
                    }
                    for k in 0..D {
                        dev[0] = dev[0].max((m.u[i][k] - p.u[g][k]).abs());
                        dev[1] = dev[1].max(p.u[g][k].abs());
                        dev[2] = dev[2].max((m.x[i][k] - p.x[g][k]).abs());
                    }
                }
                None => unknown += 1,
            }
        }
        let mut all_dev = [0.0f64; 3];
        world.all_reduce_into(&dev[..], &mut all_dev[..], SystemOperation::max());
        let u_rel = all_dev[0] / all_dev[1].max(f64::MIN_POSITIVE);
        if multigrid {
            // CG stops at a relative residual of 1e-6 on both sides, along iterates that
            // differ by round-off: the velocities agree far below the tolerance.
            if u_rel > 1e-6 || all_dev[2] > 1e-9 {
                fail(format!(
                    "step {step}: velocities differ from one process by {u_rel:.3e} \
                     (relative), positions by {:.3e} m",
                    all_dev[2]
                ));
            }
            differing = 0;
        }
        if differing > 0 || unknown > 0 {
            fail(format!(
                "step {step}: {differing} of {} owned particles have other positions or \
                 velocities than on one process, {unknown} unknown ids",
                m.len()
            ));
        }
        // Every particle owned once: the counts and the sums of the ids add up.
        let mine = [m.len() as u64, m.id.iter().map(|&i| i as u64).sum::<u64>()];
        let mut all = [0u64; 2];
        world.all_reduce_into(&mine[..], &mut all[..], SystemOperation::sum());
        let want = [p.len() as u64, p.id.iter().map(|&i| i as u64).sum::<u64>()];
        if all != want {
            fail(format!(
                "step {step}: the ranks own {} particles (id sum {}), one process has {} ({})",
                all[0], all[1], want[0], want[1]
            ));
        }
        let mut sent = 0u64;
        world.all_reduce_into(&(stats.sent as u64), &mut sent, SystemOperation::sum());
        migrated += sent;
        iterations.push(stats.iterations);
        max_imbalance = max_imbalance.max(stats.imbalance);
        ghosts_max = ghosts_max.max(stats.ghosts);
        println!(
            "rank {rank} of {size}: {spec}: step {step}: {} owned, {} ghosts from {} ranks; \
             migration sent {} received {} particles, {} msgs {} B; cell work gather {} B; \
             ghost offers {} msgs {} B; imbalance {:.4}; CG {} iterations (one process {reference}); \
             velocity deviation {u_rel:.3e}; coarse values per cycle {} over {} cycles",
            stats.owned,
            stats.ghosts,
            stats.neighbours,
            stats.sent,
            stats.received,
            stats.migration.messages,
            stats.migration.bytes,
            stats.cell_gather_bytes,
            stats.offers.messages,
            stats.offers.bytes,
            stats.imbalance,
            stats.iterations,
            stats.coarse_values_per_cycle,
            stats.cycles,
        );
    }
    let seconds = t0.elapsed().as_secs_f64();
    let its: Vec<String> = iterations.iter().map(usize::to_string).collect();
    println!(
        "rank {rank} of {size}: {spec}: advanced {steps} steps: iterations {}; migrated {migrated}; \
         max imbalance {max_imbalance:.4}; max ghosts {ghosts_max}; seconds {seconds:.2} \
         (distributed steps {dist_seconds:.3}, one-process steps {reference_seconds:.3}); \
         {failures} failures",
        its.join(",")
    );
    Ok(failures)
}

/// The checks of one case on this rank; the number that failed.
fn check<const D: usize>(
    world: &impl Communicator,
    sim: Simulation<D>,
    spec: &str,
    multigrid: bool,
) -> Result<u64, Stop> {
    let (rank, size) = (world.rank() as usize, world.size() as usize);
    let mg_params = if multigrid {
        Some(multigrid_params(world, &sim, spec)?)
    } else {
        None
    };
    let p = &sim.particles;
    let grid = &sim.grid;
    let domain = sim.domain.as_ref();
    let model = &sim.model;
    let cutoff = mph::parallel::decomposition::list_cutoff(model, &p.kind);
    let dec =
        Decomposition::new(grid, &p.kind, WorkWeights::default(), size).map_err(Stop::Failed)?;

    // The decomposition and the halo plan, as mph-halo-check builds them.
    let owned: Vec<usize> = (0..p.len())
        .filter(|&i| dec.owner_of_particle(grid, i) == rank)
        .collect();
    let local_of_id: HashMap<u32, usize> = owned
        .iter()
        .enumerate()
        .map(|(l, &i)| (p.id[i], l))
        .collect();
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
    let plan = HaloPlan::new(world, owned.len(), neighbours, &needed, &local_of_id)
        .map_err(Stop::Failed)?;

    // This rank's own particles (what it would hold in a distributed run) and their places
    // in the one-process order.
    let mut mine = Particles::<D>::default();
    for &i in &owned {
        mine.push(p.x[i], p.u[i], p.kind[i], p.material[i], p.motion[i]);
        *mine.id.last_mut().expect("pushed") = p.id[i];
    }
    let mut set = LocalSet::gather(world, plan, &mine).map_err(Stop::Failed)?;
    // The copy Â the 3D multigrid's cycle smooths with, as a distributed run configures it
    // (none in 2D or without the multigrid).
    let cycle = mg_params
        .as_ref()
        .map(|p| dist_multigrid::cycle_operator(p, model))
        .unwrap_or_default();
    let mut sys = LocalSystem::build_with_cycle(world, &mut set, model, domain, cycle)
        .map_err(Stop::Failed)?;

    let mut failures = 0u64;
    let mut fail = |what: String| {
        if failures < 5 {
            eprintln!("mph-dist-check: rank {rank} of {size}: {spec}: {what}");
        }
        failures += 1;
    };
    // One-process row of each owned local row.
    let global_of_id: HashMap<u32, usize> = (0..p.len()).map(|i| (p.id[i], i)).collect();
    let rows: Vec<usize> = sys
        .owned_rows
        .iter()
        .map(|&r| {
            let local = sys.fluid.particle[r as usize] as usize;
            let g = global_of_id[&set.particles.id[local]];
            sim.fluid.row_of[g] as usize
        })
        .collect();
    let restrict = |v: &[f64]| -> Vec<f64> {
        rows.iter()
            .flat_map(|&r| v[r * D..r * D + D].iter().copied())
            .collect()
    };
    let differing = |a: &[f64], b: &[f64]| -> usize {
        a.iter()
            .zip(b)
            .filter(|(x, y)| x.to_bits() != y.to_bits())
            .count()
    };
    let ghost_strain_mismatch = (0..set.particles.len())
        .filter(|&l| {
            let g = global_of_id[&set.particles.id[l]];
            set.particles.strain[l].to_bits() != p.strain[g].to_bits()
        })
        .count();
    if ghost_strain_mismatch > 0 {
        fail(format!(
            "{ghost_strain_mismatch} local particles have another strain than on one process"
        ));
    }

    // b and the diagonal blocks.
    let b = restrict(&sim.assembly.rhs);
    let n = differing(&sys.rhs, &b);
    if n > 0 {
        fail(format!("{n} entries of b differ from one process"));
    }
    let serial_op = PairOperator::new(&sim.state(), &sim.fluid, domain);
    let serial_blocks = serial_op.block_diagonal();
    let blocks = sys.owned_block_diagonal();
    let n = blocks
        .iter()
        .zip(&rows)
        .filter(|(b, &r)| {
            b.as_flattened()
                .iter()
                .map(|v| v.to_bits())
                .ne(serial_blocks[r].as_flattened().iter().map(|v| v.to_bits()))
        })
        .count();
    if n > 0 {
        fail(format!("{n} diagonal blocks differ from one process"));
    }

    // The product, on a vector that differs per row and component.
    let total = serial_op.size();
    let x: Vec<f64> = (0..total)
        .map(|k| (0.37 * k as f64).sin() + 0.1 * (k % D) as f64)
        .collect();
    let mut y = vec![f64::NAN; total];
    serial_op.apply(&x, &mut y);
    let mut yd = vec![f64::NAN; sys.size()];
    sys.apply(world, &restrict(&x), &mut yd);
    let n = differing(&yd, &restrict(&y));
    if n > 0 {
        fail(format!(
            "{n} of {} entries of the distributed product differ from one process",
            yd.len()
        ));
    }
    let product_traffic = sys.rows_traffic;

    // Jacobi-CG with exact sums: one process, then the N ranks.
    let params = CgParams {
        tolerance: sim.solver.params.tolerance,
        max_iterations: sim.solver.params.max_iterations,
    };
    let mut xs = sim.last_x0.clone();
    let t0 = std::time::Instant::now();
    let serial = exact_jacobi_cg(
        &mut |v, w| serial_op.apply(v, w),
        &inverse_diagonal(&serial_blocks),
        &sim.assembly.rhs,
        &mut xs,
        &params,
        &mut Local,
    )
    .map_err(|e| Stop::Failed(format!("one-process exact CG: {e}")))?;
    let serial_seconds = t0.elapsed().as_secs_f64();
    // The library's Jacobi-CG (chunked sums): the same iterations to round-off.
    let t0 = std::time::Instant::now();
    let mut xl = sim.last_x0.clone();
    let mut jacobi = Jacobi::default();
    jacobi.update_from_blocks(&serial_blocks);
    let library = cg(
        &serial_op,
        &mut jacobi,
        &sim.assembly.rhs,
        &mut xl,
        &params,
        &mut CgWorkspace::default(),
    )
    .map_err(|e| Stop::Failed(format!("one-process linalg::cg: {e}")))?;

    let library_seconds = t0.elapsed().as_secs_f64();
    let mut xd = restrict(&sim.last_x0);
    world.barrier();
    let t0 = std::time::Instant::now();
    let inv = inverse_diagonal(&blocks);
    let mut reduction = GlobalReduction::new(world);
    let before = sys.rows_traffic;
    let distributed = {
        let sys = &mut sys;
        exact_jacobi_cg(
            &mut |v, w| sys.apply(world, v, w),
            &inv,
            &b,
            &mut xd,
            &params,
            &mut reduction,
        )
    }
    .map_err(|e| Stop::Failed(format!("distributed CG: {e}")))?;
    let distributed_seconds = t0.elapsed().as_secs_f64();
    if distributed.iterations != serial.iterations {
        fail(format!(
            "distributed CG took {} iterations, one process {}",
            distributed.iterations, serial.iterations
        ));
    }
    if distributed.rel_residual.to_bits() != serial.rel_residual.to_bits() {
        fail(format!(
            "distributed residual {:e}, one process {:e}",
            distributed.rel_residual, serial.rel_residual
        ));
    }
    let n = differing(&xd, &restrict(&xs));
    if n > 0 {
        fail(format!("{n} entries of the distributed solution differ"));
    }
    let checksum = global_dot(world, &xd, &xd);
    if checksum.to_bits() != exact_dot(&xs, &xs).value().to_bits() {
        fail("Σ x² over the ranks differs from one process".into());
    }
    let solve_traffic = Traffic3 {
        messages: sys.rows_traffic.messages - before.messages,
        bytes: sys.rows_traffic.bytes - before.bytes,
        products: sys.rows_traffic.exchanges - before.exchanges,
    };
    println!(
        "rank {rank} of {size}: {spec}: {} owned rows, {} ghost rows from {} ranks; \
         positions {} msgs {} B; other fields {} msgs {} B in {} exchanges; \
         x per product {} msgs {} B; CG {} iterations ({} with linalg::cg), {} products \
         {} msgs {} B, {} allreduces {} B; residual {:.3e}; seconds: exact CG {:.3}, linalg::cg {:.3}, \
         distributed {:.3}; Σx² {checksum:.17e}, {failures} failures",
        sys.owned_rows.len(),
        sys.ghost_rows(),
        set.plan.neighbours.len(),
        set.positions.messages,
        set.positions.bytes,
        set.fields.messages,
        set.fields.bytes,
        set.fields.exchanges,
        product_traffic.messages,
        product_traffic.bytes,
        distributed.iterations,
        library.iterations,
        solve_traffic.products,
        solve_traffic.messages,
        solve_traffic.bytes,
        reduction.allreduces,
        reduction.bytes,
        distributed.rel_residual,
        serial_seconds,
        library_seconds,
        distributed_seconds,
    );
    if let Some(mgp) = mg_params.as_ref().filter(|_| D == 3) {
        failures += level1_check(world, &sim, &mut sys, &set, &rows, mgp, spec)?;
    }
    if let Some(mgp) = mg_params.as_ref().filter(|_| D == 2) {
        let jacobi_iterations = distributed.iterations;
        let mg_fail = |what: String| {
            eprintln!("mph-dist-check: rank {rank} of {size}: {spec}: mgcg: {what}");
            1u64
        };
        let mut mg_failures = 0u64;
        // The one-process hierarchy, as the shipped solver builds it from the assembled A.
        let a = &sim.assembly.matrix;
        let upper = SymmetricBlockCsr::new(a);
        let cells = sim.row_cells();
        let ids = sim.row_ids();
        let mut mg1 = Multigrid::build_with_fine_operator(a, &upper, &cells, mgp)
            .map_err(|e| Stop::Failed(format!("one-process hierarchy: {e:?}")))?;
        let rho1 = match mg1.levels.first().map(|l| &l.smoother) {
            Some(LevelSmoother::Point(s)) => s.rho,
            _ => f64::NAN,
        };
        let mut z1 = vec![0.0; total];
        MgPreconditioner {
            fine: &upper,
            mg: &mut mg1,
        }
        .apply(&x, &mut z1);
        let t0 = std::time::Instant::now();
        let mut dm = DistMultigrid::build(world, &mut sys, &set, model, mgp)
            .map_err(|e| Stop::Failed(format!("distributed multigrid: {e}")))?;
        let build_seconds = t0.elapsed().as_secs_f64();
        // The one-process numbering of rows and cells.
        let numbered = dm
            .global_rows
            .iter()
            .zip(&rows)
            .filter(|(g, r)| **g as usize == **r)
            .count();
        let celled = dm
            .owned_cells
            .iter()
            .zip(&rows)
            .filter(|(c, r)| **c == cells[**r])
            .count();
        if numbered != rows.len() || celled != rows.len() {
            mg_failures += mg_fail(format!(
                "{} of {} owned rows have their one-process index, {celled} their cell",
                numbered,
                rows.len()
            ));
        }
        let mut zd = vec![f64::NAN; sys.size()];
        dm.apply(world, &mut sys, &restrict(&x), &mut zd);
        let z1r = restrict(&z1);
        let mut dev = [0.0f64; 2];
        for (a, b) in zd.iter().zip(&z1r) {
            dev[0] = dev[0].max((a - b).abs());
            dev[1] = dev[1].max(b.abs());
        }
        if zd.iter().any(|v| !v.is_finite()) {
            dev[0] = f64::INFINITY;
        }
        let mut all = [0.0f64; 2];
        world.all_reduce_into(&dev[..], &mut all[..], SystemOperation::max());
        let pre_rel = all[0] / all[1].max(f64::MIN_POSITIVE);
        if pre_rel.is_nan() || pre_rel > 1e-10 || all[1] == 0.0 {
            mg_failures += mg_fail(format!(
                "the distributed cycle differs from one process by {pre_rel:.3e} (relative)"
            ));
        }
        let rho_rel = (dm.rho - rho1).abs() / rho1;
        if rho_rel.is_nan() || rho_rel > 1e-12 {
            mg_failures += mg_fail(format!(
                "rho(D^-1 A) = {:e} on the ranks, {rho1:e} on one process",
                dm.rho
            ));
        }
        // The shipped one-process solver against the distributed multigrid CG.
        let mut solver = sim.solver.clone();
        let mut xs = sim.last_x0.clone();
        let t0 = std::time::Instant::now();
        let shipped = solver
            .solve_at(a, &cells, None, &ids, &sim.assembly.rhs, &mut xs)
            .map_err(|e| Stop::Failed(format!("one-process solve: {e}")))?;
        let shipped_seconds = t0.elapsed().as_secs_f64();
        let mut xd = restrict(&sim.last_x0);
        world.barrier();
        // A fresh hierarchy, as the cloned one-process solver builds one.
        let mut kept = dist_multigrid::KeptHierarchy::default();
        let solved = dist_multigrid::solve(
            world, &mut sys, &set, model, &params, mgp, &b, &mut xd, &mut kept, 0,
        )
        .map_err(|e| Stop::Failed(format!("distributed multigrid: {e}")))?;
        if solved.not_converged {
            return Err(Stop::Failed(format!(
                "distributed multigrid: no convergence in {} iterations",
                solved.iterations
            )));
        }
        if solved.iterations.abs_diff(shipped.iterations) > 1 || solved.fallback {
            mg_failures += mg_fail(format!(
                "the distributed multigrid CG took {} iterations (fallback {}), one process {}",
                solved.iterations, solved.fallback, shipped.iterations
            ));
        }
        let xsr = restrict(&xs);
        let mut dev = [0.0f64; 2];
        for (a, b) in xd.iter().zip(&xsr) {
            dev[0] = dev[0].max((a - b).abs());
            dev[1] = dev[1].max(b.abs());
        }
        world.all_reduce_into(&dev[..], &mut all[..], SystemOperation::max());
        let x_rel = all[0] / all[1].max(f64::MIN_POSITIVE);
        if x_rel.is_nan() || x_rel > 1e-6 {
            mg_failures += mg_fail(format!(
                "the solution differs from one process by {x_rel:.3e} (relative)"
            ));
        }
        let t = solved.traffic;
        println!(
            "rank {rank} of {size}: {spec}: mgcg {} iterations (one process {}, jacobi {}); \
             preconditioner deviation {pre_rel:.3e}; rho {:.6} (one process {rho1:.6}, \
             deviation {rho_rel:.3e}); solution deviation {x_rel:.3e}; {} rows, {} cells; \
             coarse values per cycle {} (rank 0 all ranks: {}), {} cycles; A1 part {} B; \
             P ghost rows {} B; seconds: build {build_seconds:.3}, setup {:.3}, solve {:.3}, \
             one process {shipped_seconds:.3}; {mg_failures} failures",
            solved.iterations,
            shipped.iterations,
            jacobi_iterations,
            dm.rho,
            dm.global_size.0,
            dm.global_size.1,
            t.values_per_cycle,
            t.root_values_per_cycle,
            t.cycles,
            t.a1_bytes,
            t.p_row_bytes,
            solved.setup_seconds,
            solved.solve_seconds,
        );
        if rank == 0 {
            println!("hierarchy below level 1 (rank 0):\n{}", dm.description);
        }
        failures += mg_failures;
    }
    Ok(failures)
}

/// The 3D multigrid's level 1 on the ranks (`--solver mgcg` on a 3D case; docs/parallel.md
/// "Level 1 on the ranks"): every rank's rows of A₁ are its cells' one-process rows
/// (the distributed product y₁ = A₁x₁ against one process's A₁, streamed as the shipped
/// solver streams it, to 1e-12 relative, for a pseudo-random x₁ of the one-process cells),
/// the level-1 bound ρ(D₁⁻¹A₁) of the ranks is one process's to 1e-12, and the V-cycle
/// with level 1 on the ranks equals the cycle with level 1 on rank 0 (its one-process
/// cycle from level 1 down) to 1e-10 relative. With level 1 on the ranks the build sends
/// rank 0 no A₁, rank 0 receives exactly the bytes of the ranks' parts of A₂, and A₂ summed
/// there is one process's A₂ (its hierarchy of the streamed A₁): the same pattern, every
/// entry to 1e-13 of the largest. Prints the coarse values per cycle of both and the build's
/// bytes.
fn level1_check<const D: usize>(
    world: &impl Communicator,
    sim: &Simulation<D>,
    sys: &mut LocalSystem<D>,
    set: &LocalSet<D>,
    rows: &[usize],
    mgp: &MultigridParams,
    spec: &str,
) -> Result<u64, Stop> {
    let (rank, size) = (world.rank(), world.size());
    let mut failures = 0u64;
    let mut fail = |what: String| {
        eprintln!("mph-dist-check: rank {rank} of {size}: {spec}: mgcg: {what}");
        failures += 1;
    };
    // The relative deviation max |a − b| / max |b| over all ranks.
    let deviation = |a: &[f64], b: &[f64]| -> f64 {
        let mut dev = [0.0f64; 2];
        for (x, y) in a.iter().zip(b) {
            dev[0] = dev[0].max((x - y).abs());
            dev[1] = dev[1].max(y.abs());
        }
        if a.iter().any(|v| !v.is_finite()) {
            dev[0] = f64::INFINITY;
        }
        let mut all = [0.0f64; 2];
        world.all_reduce_into(&dev[..], &mut all[..], SystemOperation::max());
        all[0] / all[1].max(f64::MIN_POSITIVE)
    };
    // One process's A₁, as the shipped matrix-free solver streams it.
    let cells = sim.row_cells();
    let (agg, coarse_cells) = aggregate(&cells, 0);
    let a1 = stream_system(
        &sim.state(),
        &sim.fluid,
        Some((&agg, coarse_cells.len())),
        &mut Assembly::default(),
    );
    let mut dm = DistMultigrid::build(world, sys, set, &sim.model, mgp)
        .map_err(|e| Stop::Failed(format!("distributed multigrid: {e}")))?;
    let mine = dm.level1_cells().expect("3D keeps level 1's rows").to_vec();
    let mut counted = 0u64;
    world.all_reduce_into(&(mine.len() as u64), &mut counted, SystemOperation::sum());
    if counted as usize != a1.n {
        fail(format!(
            "the ranks hold {counted} level-1 rows, one process's A1 has {}",
            a1.n
        ));
    }
    let x1: Vec<f64> = (0..a1.n * D)
        .map(|k| (0.61 * k as f64).sin() + 0.05 * (k % D) as f64)
        .collect();
    let mut y1 = vec![0.0; a1.n * D];
    a1.spmv(&x1, &mut y1);
    let pick = |v: &[f64]| -> Vec<f64> {
        mine.iter()
            .flat_map(|&g| v[g as usize * D..g as usize * D + D].iter().copied())
            .collect()
    };
    let mut yd = vec![f64::NAN; mine.len() * D];
    dm.level1_product(world, &pick(&x1), &mut yd);
    let product_rel = deviation(&yd, &pick(&y1));
    if product_rel.is_nan() || product_rel > 1e-12 {
        fail(format!(
            "the distributed A1 product differs from one process by {product_rel:.3e} (relative)"
        ));
    }
    let on_ranks = dm.level1_on_ranks();
    let mut line = format!(
        "rank {rank} of {size}: {spec}: mgcg level 1: {} cells here, {} in all; A1 product \
         deviation {product_rel:.3e}; level 1 on the ranks: {on_ranks}",
        mine.len(),
        a1.n
    );
    let mut level2_failures = 0u64;
    if let Some(rho) = dm.level1_rho() {
        let one = Spectrum::of(&a1, mgp.spectral_iterations).rho;
        let rho_rel = (rho - one).abs() / one;
        if rho_rel.is_nan() || rho_rel > 1e-12 {
            fail(format!(
                "level-1 rho {rho:e} on the ranks, {one:e} on one process"
            ));
        }
        // The cycle with level 1 on the ranks against level 1 on rank 0.
        let n = sys.size();
        let r: Vec<f64> = rows
            .iter()
            .flat_map(|&g| (0..D).map(move |c| ((g * D + c) as f64 * 0.37).sin()))
            .collect();
        let mut z_ranks = vec![f64::NAN; n];
        dm.apply(world, sys, &r, &mut z_ranks);
        let ranks_values = dm.traffic;
        // A₂ summed on rank 0 from the ranks' parts against one process's A₂ (its
        // hierarchy of the streamed A₁, as the shipped solver builds it from level 1 down).
        let a2_rel = if rank == 0 {
            let shifted_cells: Vec<[u32; D]> =
                coarse_cells.iter().map(|c| c.map(|v| v >> 1)).collect();
            let one = Multigrid::build(&a1, &shifted_cells, &dist_multigrid::shifted_params(mgp))
                .map_err(|e| Stop::Failed(format!("one-process hierarchy of A1: {e:?}")))?;
            // One process keeps A₂ as its triangle: compare the full rows.
            let one_a2 = (!one.ops_upper.is_empty()).then(|| one.coarse_operator(0));
            match (dm.level2_operator(), one_a2.as_ref()) {
                (Some(a2), Some(one)) => {
                    if a2.n != one.n || a2.row_ptr != one.row_ptr || a2.col != one.col {
                        f64::INFINITY
                    } else {
                        let (mut dev, mut max) = (0.0f64, 0.0f64);
                        for (x, y) in a2.val.iter().zip(&one.val) {
                            for (u, v) in x.as_flattened().iter().zip(y.as_flattened()) {
                                dev = dev.max((u - v).abs());
                                max = max.max(v.abs());
                            }
                        }
                        dev / max.max(f64::MIN_POSITIVE)
                    }
                }
                _ => f64::INFINITY,
            }
        } else {
            0.0
        };
        if a2_rel.is_nan() || a2_rel > 1e-13 {
            fail(format!(
                "A2 from the ranks' parts differs from one process's by {a2_rel:.3e} \
                 (relative; infinite: another pattern or none)"
            ));
        }
        if ranks_values.a1_bytes != 0 {
            fail(format!(
                "the build sent {} B of A1 to rank 0 with level 1 on the ranks",
                ranks_values.a1_bytes
            ));
        }
        let mut a2_sent = 0u64;
        world.all_reduce_into(&ranks_values.a2_bytes, &mut a2_sent, SystemOperation::sum());
        if rank == 0 && ranks_values.root_build_bytes != a2_sent {
            fail(format!(
                "rank 0 received {} B at the build, the ranks sent {a2_sent} B of A2's parts",
                ranks_values.root_build_bytes
            ));
        }
        // Level 2 on the ranks, formed from level 1 on the ranks before the cycle changes.
        let (f, level2_line) = level2_check(world, &dm, &a1, &coarse_cells, mgp)?;
        level2_failures = f;
        dm.run_level1_on_ranks(world, false)
            .map_err(|e| Stop::Failed(format!("levels 1..L on rank 0: {e}")))?;
        let mut z_root = vec![f64::NAN; n];
        dm.apply(world, sys, &r, &mut z_root);
        let root_values = dm.traffic;
        dm.run_level1_on_ranks(world, true)
            .map_err(|e| Stop::Failed(format!("level 1 on the ranks: {e}")))?;
        let cycle_rel = deviation(&z_ranks, &z_root);
        if cycle_rel.is_nan() || cycle_rel > 1e-10 {
            fail(format!(
                "the cycle with level 1 on the ranks differs from level 1 on rank 0 by \
                 {cycle_rel:.3e} (relative)"
            ));
        }
        if !on_ranks {
            fail("a fresh build does not run level 1 on the ranks".into());
        }
        line += &format!(
            "; level-1 rho {rho:.6} (one process {one:.6}, deviation {rho_rel:.3e}); cycle \
             deviation from level 1 on rank 0 {cycle_rel:.3e}; coarse values per cycle {} \
             (rank 0 all ranks: {}), with level 1 on rank 0 {} ({}); build: A1 sent {} B, \
             A2 part sent {} B (all ranks {a2_sent} B), P1 ghost rows sent {} B, rank 0 \
             received {} B; A2 deviation {a2_rel:.3e}; A1 rows gathered later for level 1 \
             on rank 0 {} B",
            ranks_values.values_per_cycle,
            ranks_values.root_values_per_cycle,
            root_values.values_per_cycle,
            root_values.root_values_per_cycle,
            ranks_values.a1_bytes,
            ranks_values.a2_bytes,
            ranks_values.p1_row_bytes,
            ranks_values.root_build_bytes,
            root_values.a1_bytes,
        );
        line += &level2_line;
    } else {
        line += "; level 1 is the coarsest (no level 2: it stays on rank 0)";
    }
    println!("{line}; {failures} failures");
    if rank == 0 {
        println!("hierarchy below level 1 (rank 0):\n{}", dm.description);
    }
    Ok(failures + level2_failures)
}

/// Level 2 on the ranks (docs/parallel.md "Level 2 on the ranks (session 16)"): the ranks'
/// parts of A₂ formed again from level 1 on the ranks and sent to the level-2 owners
/// (`dist_level2`) instead of rank 0. Every aggregate's row is on exactly one rank, every
/// owned row has one process's pattern and its blocks to 1e-13 of A₂'s largest entry, the
/// distributed product y₂ = A₂x₂ is one process's to 1e-12 relative and the Lanczos bound
/// of D₂⁻¹A₂ on the ranks one process's to 1e-12. Prints the assembly's bytes (what each
/// rank received, against rank 0's gather of the parts) and one `mgcg level 2:` line per
/// rank; returns the failures.
fn level2_check<const D: usize>(
    world: &impl Communicator,
    dm: &DistMultigrid<D>,
    a1: &mph::linalg::BlockCsr<D>,
    coarse_cells: &[[u32; D]],
    mgp: &MultigridParams,
) -> Result<(u64, String), Stop> {
    use mph::parallel::dist_level1::{level2_aggregates, TAG_P1_COUNT, TAG_P1_ROWS};
    use mph::parallel::dist_level2::{level2_owners, Level2Rows};
    use mph::parallel::status::agree_in_step;
    let (rank, size) = (world.rank(), world.size());
    let mut failures = 0u64;
    let mut fail = |what: String| {
        eprintln!("mph-dist-check: rank {rank} of {size}: mgcg level 2: {what}");
        failures += 1;
    };
    let Some((l1, owner1)) = dm.level1() else {
        return Err(Stop::Failed("no level 1 on the ranks for level 2".into()));
    };
    let part = l1.level2_part(world, |c, n, s| {
        dist_multigrid::exchange_variable(c, n, s, (TAG_P1_COUNT, TAG_P1_ROWS))
    });
    let part = agree_in_step(world, part, "the parts of A2").map_err(Stop::Failed)?;
    let (level2, cells2) = level2_aggregates(coarse_cells);
    let owner2 = level2_owners(&level2, cells2.len(), owner1);
    let rows2 = Level2Rows::<D>::assemble(world, &part.triplets, &owner2);
    let mut rows2 =
        agree_in_step(world, rows2, "A2's rows on their owners").map_err(Stop::Failed)?;
    // One process's A₂ on every rank (its hierarchy of the streamed A₁).
    let shifted_cells: Vec<[u32; D]> = coarse_cells.iter().map(|c| c.map(|v| v >> 1)).collect();
    let one = Multigrid::build(a1, &shifted_cells, &dist_multigrid::shifted_params(mgp))
        .map_err(|e| Stop::Failed(format!("one-process hierarchy of A1: {e:?}")))?;
    if one.ops_upper.is_empty() {
        return Err(Stop::Failed(
            "one process's hierarchy has no level 2".into(),
        ));
    }
    let one_a2 = one.coarse_operator(0);
    let mut counted = 0u64;
    world.all_reduce_into(
        &(rows2.rows.owned.len() as u64),
        &mut counted,
        SystemOperation::sum(),
    );
    if counted as usize != one_a2.n {
        fail(format!(
            "the ranks own {counted} level-2 rows, one process's A2 has {}",
            one_a2.n
        ));
    }
    // Every owned row against one process's row, relative to A₂'s largest entry.
    let largest = one_a2
        .val
        .iter()
        .flat_map(|b| b.as_flattened().iter())
        .fold(0.0f64, |m, v| m.max(v.abs()));
    let mut dev = 0.0f64;
    for (g, row) in rows2.global_rows() {
        let range = one_a2.row_ptr[g as usize]..one_a2.row_ptr[g as usize + 1];
        if row.len() != range.len()
            || row
                .iter()
                .zip(range.clone())
                .any(|(e, k)| e.0 != one_a2.col[k])
        {
            dev = f64::INFINITY;
            continue;
        }
        for ((_, b), k) in row.iter().zip(range) {
            for (u, v) in b.as_flattened().iter().zip(one_a2.val[k].as_flattened()) {
                dev = dev.max((u - v).abs());
            }
        }
    }
    let mut dev_all = 0.0f64;
    world.all_reduce_into(&dev, &mut dev_all, SystemOperation::max());
    let rows_rel = dev_all / largest.max(f64::MIN_POSITIVE);
    if rows_rel.is_nan() || rows_rel > 1e-13 {
        fail(format!(
            "the owned rows of A2 differ from one process's by {rows_rel:.3e} (relative; \
             infinite: another pattern)"
        ));
    }
    // Every owned row against rank 0's A₂ (the gathered parts summed there): the same bits.
    let mut packed: Vec<f64> = match dm.level2_operator() {
        Some(a2) if rank == 0 => {
            let mut v: Vec<f64> = vec![a2.n as f64];
            v.extend(a2.row_ptr.iter().map(|&p| p as f64));
            v.extend(a2.col.iter().map(|&c| c as f64));
            v.extend(a2.val.iter().flat_map(|b| b.as_flattened().iter().copied()));
            v
        }
        _ => Vec::new(),
    };
    let mut len = packed.len() as u64;
    let root = world.process_at_rank(0);
    root.broadcast_into(&mut len);
    packed.resize(len as usize + 1, 0.0);
    root.broadcast_into(&mut packed[..]);
    let mut bit_rows = 0u64;
    if len > 0 {
        let n = packed[0] as usize;
        let ptr = |i: usize| packed[1 + i] as usize;
        let nnz = ptr(n);
        let (cols, vals) = (1 + n + 1, 1 + n + 1 + nnz);
        for (g, row) in rows2.global_rows() {
            let g = g as usize;
            let same = g < n
                && row.len() == ptr(g + 1) - ptr(g)
                && row.iter().zip(ptr(g)..ptr(g + 1)).all(|((c, b), k)| {
                    packed[cols + k] as u32 == *c
                        && b.as_flattened()
                            .iter()
                            .enumerate()
                            .all(|(m, v)| v.to_bits() == packed[vals + k * D * D + m].to_bits())
                });
            bit_rows += u64::from(same);
        }
    }
    let mut bit_rows_all = 0u64;
    world.all_reduce_into(&bit_rows, &mut bit_rows_all, SystemOperation::sum());
    if bit_rows_all as usize != one_a2.n {
        fail(format!(
            "{bit_rows_all} of {} level-2 rows are rank 0's rows of A2 bit for bit",
            one_a2.n
        ));
    }
    // The distributed product against one process's.
    let x2: Vec<f64> = (0..one_a2.n * D)
        .map(|k| (0.43 * k as f64).cos() + 0.1 * (k % D) as f64)
        .collect();
    let mut y2 = vec![0.0; one_a2.n * D];
    one_a2.spmv(&x2, &mut y2);
    let pick = |v: &[f64]| -> Vec<f64> {
        rows2
            .rows
            .owned
            .iter()
            .flat_map(|&g| v[g as usize * D..g as usize * D + D].iter().copied())
            .collect()
    };
    let (x_mine, y_one) = (pick(&x2), pick(&y2));
    let mut y_ranks = vec![f64::NAN; rows2.size()];
    rows2.product(world, &x_mine, &mut y_ranks);
    let mut d = [0.0f64; 2];
    for (u, v) in y_ranks.iter().zip(&y_one) {
        d[0] = d[0].max(if u.is_finite() {
            (u - v).abs()
        } else {
            f64::INFINITY
        });
        d[1] = d[1].max(v.abs());
    }
    let mut d_all = [0.0f64; 2];
    world.all_reduce_into(&d[..], &mut d_all[..], SystemOperation::max());
    let product_rel = d_all[0] / d_all[1].max(f64::MIN_POSITIVE);
    if product_rel.is_nan() || product_rel > 1e-12 {
        fail(format!(
            "the distributed A2 product differs from one process's by {product_rel:.3e}"
        ));
    }
    let rho = rows2.spectral_bound(world, mgp.spectral_iterations);
    let rho = agree_in_step(world, rho, "the level-2 bound").map_err(Stop::Failed)?;
    let one_rho = Spectrum::of(&one_a2, mgp.spectral_iterations).rho;
    let rho_rel = (rho - one_rho).abs() / one_rho;
    if rho_rel.is_nan() || rho_rel > 1e-12 {
        fail(format!(
            "level-2 rho {rho:e} on the ranks, {one_rho:e} on one process"
        ));
    }
    let mut most = 0u64;
    world.all_reduce_into(
        &(rows2.received_bytes as u64),
        &mut most,
        SystemOperation::max(),
    );
    println!(
        "rank {rank} of {size}: mgcg level 2: {} aggregates here, {} in all, {} ghosts; A2 \
         rows deviation {rows_rel:.3e}, rows equal to rank 0's bit for bit {bit_rows_all}; A2 product deviation {product_rel:.3e}; level-2 rho \
         {rho:.6} (one process {one_rho:.6}, deviation {rho_rel:.3e}); assembly: received \
         {} B, sent {} B (most any rank received {most} B); level-2 halo {} B per exchange; \
         {failures} failures",
        rows2.rows.owned.len(),
        one_a2.n,
        rows2.rows.ghosts.len(),
        rows2.received_bytes,
        rows2.sent_bytes,
        rows2.halo_bytes(),
    );
    let line = format!(
        "; level 2 on the ranks: assembly received {} B",
        rows2.received_bytes
    );
    Ok((failures, line))
}

/// The row exchanges of the solve alone.
struct Traffic3 {
    messages: u64,
    bytes: u64,
    products: u64,
}
