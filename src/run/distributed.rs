//! `mph run` on N MPI ranks (feature `mpi`; docs/parallel.md "Launching `mph run` under
//! MPI"): the one-process run's case, outputs and exit codes, with the time step of
//! [`crate::parallel::migrate::DistributedRun`] (the exact-sum Jacobi-CG).
//!
//! **Start.** Every rank reads the case (or the checkpoint), generates (or decodes) the
//! whole run's particles and keeps only its share ([`super::dist_setup`]: the particles of
//! its cells, with the one-process strain and pressure), before any neighbour list of the
//! whole run exists; nothing of the whole run stays after the set-up. A restart from a
//! checkpoint of any rank count (or of a one-process run) is the same code as a fresh start.
//!
//! **Outputs.** Rank 0 writes `case.toml`, `steps.csv`, `summary.json` and the `.pvtu` /
//! `.pvd` index; every rank its VTU piece of each frame
//! ([`crate::parallel::output::write_frame`]); checkpoints go through rank 0 in id order
//! ([`crate::parallel::checkpoint_dist`]), the same bytes on any rank count. The columns of
//! `steps.csv` are the one-process ones plus `ranks` and `imbalance`; every sum in them
//! (energies, dissipation) is an exact sum of the owned particles' shares, and every
//! maximum is exact, so a row is the same bits on any number of ranks.
//!
//! **Failures.** After every phase that can fail the ranks agree ([`agree`]: one
//! all-reduce of the lowest failing rank and its exit code), so a failure on one rank stops
//! all of them at the same point, with the same code, and only the failing rank says why.

use super::dist_setup::{take_share, whole_energies, RankShare};
use super::progress::{progress_bar, progress_message, BatchProgress};
use super::start::{check_restart_overrides, prepare_out_dir, remove_temp_debris};
use super::summary::RankMemory;
use super::summary::{RestartedFrom, Summary};
use super::{check_options, default_out_dir, io_err, RunOptions, RunSummary};
use crate::case::{blame_overrides, load_case, parse_case, Case, OnSolverFailure};
use crate::checkpoint::{self, Checkpoint, RunState};
use crate::error::{InputError, MphError, RunError};
use crate::guards::Guards;
use crate::io::atomic::write_atomic;
use crate::io::run_output::{same_directory, Frames, StepsCsv};
use crate::linalg::CgParams;
use crate::parallel::checkpoint_dist::{write_distributed, DEFAULT_BLOCK_IDS};
use crate::parallel::dist_multigrid;
use crate::parallel::distributed::GlobalReduction;
use crate::parallel::exact_cg::Reduction;
use crate::parallel::exact_sum::ExactSum;
use crate::parallel::migrate::{DistSolver, DistributedRun, StepStats};
use crate::parallel::output::{write_frame, PieceFrames};
use crate::parallel::status::{is_echo, report_line};
use crate::parallel::WorkWeights;
use crate::particles::Particles;
use crate::physics::energy::{kinetic_at, Energies};
use crate::physics::rheology::any_viscoplastic;
use crate::physics::terms::elasticity::elastic_at;
use crate::physics::terms::gravity::potential_at;
use crate::physics::Model;
use crate::setup::build_parts;
use crate::simulation::{PhaseTimes, StepReport};
use crate::solver::LinearSolver;
use crate::solver::{Method, OperatorMode, SolveReport};
use crate::vecd;
use mpi::collective::SystemOperation;
use mpi::traits::*;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

/// The columns a distributed run adds to `steps.csv`: the rank count and the step's
/// imbalance (largest rank's work over the mean, of the cut after the move).
pub const EXTRA_COLUMNS: [&str; 2] = ["ranks", "imbalance"];

/// Why the ranks stopped, the same on every rank: the lowest rank that failed and its exit
/// code; `error` is that failure, held by that rank only (the others print nothing).
#[derive(Debug)]
pub struct Stopped {
    pub rank: i32,
    pub code: i32,
    pub error: Option<MphError>,
}

/// Exit codes are below this; the agreed key is rank · CODES + code.
const CODES: i64 = 1024;
// Every exit code fits below the key stride of the ranks' agreement (checked by the compiler).
const _: () = {
    assert!((crate::error::EXIT_INPUT as i64) < CODES);
    assert!((crate::error::EXIT_RUN as i64) < CODES);
    assert!((crate::error::EXIT_INTERRUPTED as i64) < CODES);
};

/// The ranks agree on `r`: Ok on every rank if it is Ok on every rank, otherwise the lowest
/// failing rank's [`Stopped`] on all of them. Collective (one all-reduce).
pub fn agree<C: Communicator, T>(comm: &C, r: Result<T, MphError>) -> Result<T, Stopped> {
    let me = comm.rank();
    let key = match &r {
        Ok(_) => i64::MAX,
        Err(e) => i64::from(me) * CODES + i64::from(e.exit_code()),
    };
    let mut first = i64::MAX;
    comm.all_reduce_into(&key, &mut first, SystemOperation::min());
    if first == i64::MAX {
        return Ok(r.unwrap_or_else(|_| unreachable!("no rank failed")));
    }
    let rank = (first / CODES) as i32;
    Err(Stopped {
        rank,
        code: (first % CODES) as i32,
        error: r.err().filter(|_| me == rank),
    })
}

/// The outcome of a collective writer that already agreed ([`write_frame`],
/// [`write_distributed`]): every rank has an `Err`, the ranks that only stopped because
/// another failed saying `rank r: stopping: …`. Those are not failures of their own here, so
/// that only the failing rank reports. An output error is a run error (exit 3), as on one
/// process.
fn collective<C: Communicator>(comm: &C, r: Result<(), String>) -> Result<(), Stopped> {
    let echo = format!("rank {}: stopping:", comm.rank());
    let mine = match r {
        Err(e) if !e.starts_with(&echo) => Err(MphError::Run(RunError::new(e))),
        _ => Ok(()),
    };
    agree(comm, mine)
}

/// Runs the case of `opts` on the ranks of `comm` to its end time.
pub fn run_distributed<C: Communicator>(
    comm: &C,
    opts: &RunOptions,
) -> Result<RunSummary, Stopped> {
    agree(comm, check_options(opts))?;
    if !opts.dump_steps.is_empty() {
        let refused: Result<(), MphError> = Err(InputError::new(
            "--dump-system",
            None,
            "is not available on MPI ranks (each rank holds only its rows of A): dump the \
             system with a one-process `mph run`",
        )
        .into());
        agree(comm, refused)?;
    }
    let dimension = agree(comm, dimension_of(opts))?;
    match dimension {
        2 => run_dim::<C, 2>(comm, opts),
        _ => run_dim::<C, 3>(comm, opts),
    }
}

fn dimension_of(opts: &RunOptions) -> Result<usize, MphError> {
    if let Some(path) = &opts.restart {
        return Ok(checkpoint::read_dimension(path)?);
    }
    let case = load_case(&opts.case_path, &opts.overrides)?;
    match case.dimension {
        2 | 3 => Ok(case.dimension),
        d => Err(InputError::new(
            opts.case_path.display().to_string(),
            Some("dimension"),
            format!("must be 2 or 3, not {d}"),
        )
        .into()),
    }
}

/// What a rank runs with: the case, its share of the state at the start and the run loop's
/// bookkeeping.
struct Start<const D: usize> {
    case: Case,
    file: String,
    share: RankShare<D>,
    /// Completed steps and the energy dissipated so far (a restart's).
    step: usize,
    dissipated_total: f64,
    guards: Guards<D>,
    out_dir: PathBuf,
    state: RunState<D>,
    /// The checkpoint restarted from, and the directory it is in.
    restart: Option<(PathBuf, PathBuf)>,
    /// The preconditioner of every step's CG ([`check_supported`]).
    solver: DistSolver,
}

/// Refuses what the distributed step cannot do, before any output (surface tension,
/// viscoplastic materials, a solver the ranks do not have: never switched silently) and
/// returns the step's solver: the case's multigrid on the ranks
/// ([`crate::parallel::dist_multigrid`], one process's cycle; in 3D the matrix-free one), or
/// the exact Jacobi-CG.
fn check_supported<const D: usize>(
    case: &Case,
    model: &Model<D>,
    linear: &LinearSolver<D>,
    file: &str,
) -> Result<DistSolver, MphError> {
    let method = case.solver.method;
    let refuse = |why: String| -> Result<DistSolver, MphError> {
        Err(InputError::new(
            file,
            Some("solver.method"),
            format!(
                "is \"{}\", but {why}: set method = \"jacobi-cg\" under [solver] in the case, \
                 or add --set solver.method=jacobi-cg",
                method.name()
            ),
        )
        .into())
    };
    let solver = match (method, &linear.multigrid) {
        (Method::JacobiCg, _) => DistSolver::JacobiCg,
        (Method::Cg, _) | (_, None) => {
            return refuse("a run on MPI ranks has no unpreconditioned CG".to_string())
        }
        // The ranks' 3D multigrid is the shipped matrix-free one (`dist_multigrid`).
        (_, Some(_))
            if dist_multigrid::matrix_free_fine::<D>()
                && linear.operator != OperatorMode::MatrixFree =>
        {
            return Err(InputError::new(
                file,
                Some("solver.operator"),
                format!(
                    "is \"{}\", but the 3D multigrid on MPI ranks is the matrix-free one: set \
                     operator = \"matrix-free\" under [solver] (with \
                     multigrid.smooth_fine_transfer = false), or solver.method = \"jacobi-cg\"",
                    crate::case::variant_names::<OperatorMode>()[linear.operator as usize]
                ),
            )
            .into())
        }
        (_, Some(p)) => match dist_multigrid::supported(p) {
            Ok(()) => DistSolver::Multigrid(p.clone()),
            Err(e) => return refuse(format!("{e} on MPI ranks")),
        },
    };
    if model.surface.is_some() {
        return Err(InputError::new(
            file,
            Some("surface_tension"),
            "surface tension is not distributed yet (its normals need a second ghost \
             layer): run this case on one process",
        )
        .into());
    }
    if any_viscoplastic(model) {
        return Err(InputError::new(
            file,
            Some("material"),
            "viscoplastic materials are not distributed yet (their lagged viscosity needs \
             the ghosts' pressures): run this case on one process",
        )
        .into());
    }
    Ok(solver)
}

/// Every rank: the case or checkpoint read and this rank's share of it taken (no file
/// written). The whole run's particles exist only inside, before their neighbour lists.
fn load<const D: usize>(
    opts: &RunOptions,
    weights: WorkWeights,
    rank: usize,
    ranks: usize,
) -> Result<Start<D>, MphError> {
    if let Some(path) = &opts.restart {
        let file = path.display().to_string();
        // The solver is not part of the saved state: a checkpoint of a one-process run with
        // another solver may be continued with jacobi-cg.
        check_restart_overrides(&opts.overrides, &["solver.method"])?;
        let ckpt = checkpoint::read::<D>(path)?;
        let case = parse_case(&ckpt.case_toml, &file, &opts.overrides)?;
        let state = ckpt.run.clone();
        let (step, dissipated_total) = (ckpt.step, ckpt.dissipated_total);
        let parts = ckpt.restore_parts(&case, &file)?;
        let solver = check_supported(&case, &parts.model, &parts.solver, &file)?;
        let guards = Guards::with_positions(
            &case,
            parts.domain.as_ref(),
            &parts.particles.x,
            Some(state.guard_box),
        );
        // As `Checkpoint::restore`: a failure of the lists is a run error.
        let share = take_share(parts, weights, rank, ranks)?;
        let source_dir = match path.parent() {
            Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
            _ => PathBuf::from("."),
        };
        let out_dir = opts.out_dir.clone().unwrap_or_else(|| source_dir.clone());
        return Ok(Start {
            case,
            file,
            share,
            step,
            dissipated_total,
            guards,
            out_dir,
            state,
            restart: Some((path.clone(), source_dir)),
            solver,
        });
    }
    let file = opts.case_path.display().to_string();
    let case = load_case(&opts.case_path, &opts.overrides)?;
    let blame = |e: MphError| match e {
        MphError::Input(e) => MphError::Input(blame_overrides(e, &opts.overrides)),
        e => e,
    };
    let parts = build_parts::<D>(&case, &file).map_err(blame)?;
    let solver = check_supported(&case, &parts.model, &parts.solver, &file)?;
    let guards = Guards::with_positions(&case, parts.domain.as_ref(), &parts.particles.x, None);
    // As `build_simulation`: nothing has run yet, so a failure of the lists (a periodic
    // axis too short for the cells) is the set-up's fault, an input error.
    let share = take_share(parts, weights, rank, ranks)
        .map_err(|e| blame(MphError::Input(InputError::new(&file, None, e.message))))?;
    let out_dir = default_out_dir(opts, &case);
    let state = RunState {
        // The whole run's energy needs every rank's elastic shares: set by `run_dim`.
        initial_energy: f64::NAN,
        total_iterations: 0,
        unconverged_steps: 0,
        next_frame: 0.0,
        frames: Vec::new(),
        guard_box: guards.bounds,
    };
    Ok(Start {
        case,
        file,
        share,
        step: 0,
        dissipated_total: 0.0,
        guards,
        out_dir,
        state,
        restart: None,
        solver,
    })
}

impl<const D: usize> Start<D> {
    fn time(&self) -> f64 {
        self.step as f64 * self.share.model.dt
    }
}

/// Rank 0's files of the start: the directory, `case.toml`, `steps.csv` (continued on a
/// restart) and the frames taken over from the checkpoint's directory.
struct Files {
    steps: Option<StepsCsv>,
    frames: Vec<(f64, String)>,
    restarted_from: Option<RestartedFrom>,
}

fn open_files<const D: usize>(st: &mut Start<D>, opts: &RunOptions) -> Result<Files, MphError> {
    prepare_out_dir(&st.case, &st.file, &st.out_dir)?;
    let out_dir = &st.out_dir;
    let steps_path = out_dir.join("steps.csv");
    let Some((path, source_dir)) = &st.restart else {
        let steps = StepsCsv::create_with(&steps_path, &EXTRA_COLUMNS)
            .map_err(|e| io_err(&steps_path, e))?;
        return Ok(Files {
            steps: Some(steps),
            frames: Vec::new(),
            restarted_from: None,
        });
    };
    remove_temp_debris(out_dir);
    remove_temp_debris(&out_dir.join("frames"));
    let continues = same_directory(out_dir, source_dir);
    let step = st.step;
    let time = st.time();
    let (steps, first_row) = StepsCsv::resume_from_with(
        &source_dir.join("steps.csv"),
        &steps_path,
        step,
        &EXTRA_COLUMNS,
    )
    .map_err(|e| io_err(&steps_path, e))?;
    let listed = st.state.frames.len();
    let (frames, missing) =
        Frames::resume(out_dir, source_dir, std::mem::take(&mut st.state.frames))
            .map_err(|e| io_err(out_dir, e))?;
    let earlier_rows = match first_row {
        Some(1) => "complete",
        Some(_) => "partial",
        None if step == 0 => "complete",
        None => "missing",
    };
    if !opts.quiet {
        eprintln!(
            "mph: restarting from {} at step {step} (t = {:.6e} s) on the ranks, {}",
            path.display(),
            time,
            if continues {
                "continuing its directory".to_string()
            } else {
                format!(
                    "into {}: {} earlier frames linked or copied",
                    out_dir.display(),
                    listed - missing
                )
            }
        );
    }
    Ok(Files {
        steps: Some(steps),
        frames: frames.list().to_vec(),
        restarted_from: Some(RestartedFrom {
            checkpoint: path.display().to_string(),
            continued_in_place: continues,
            earlier_frames: listed - missing,
            earlier_frames_missing: missing,
            earlier_rows,
            first_row,
            source_dir: source_dir.display().to_string(),
            step,
            time,
        }),
    })
}

/// The run's global diagnostics after a step, from every rank's owned particles: exact sums
/// and exact maxima, so the same bits on any number of ranks.
fn diagnostics<C: Communicator, const D: usize>(
    comm: &C,
    model: &Model<D>,
    mine: &Particles<D>,
) -> (Energies, f64, f64) {
    let mut parts = [ExactSum::new(), ExactSum::new(), ExactSum::new()];
    let (mut max_speed, mut front) = (0.0f64, f64::NEG_INFINITY);
    for i in 0..mine.len() {
        parts[0].add(kinetic_at(model, mine, i));
        parts[1].add(potential_at(model, mine, i));
        parts[2].add(elastic_at(model, mine, i));
        // As `Simulation::max_speed` and `Simulation::front_x`.
        if mine.kind[i].is_unknown() {
            max_speed = max_speed.max(vecd::norm(&mine.u[i]));
        }
        if mine.kind[i].moves_with_solution() {
            front = front.max(mine.x[i][0]);
        }
    }
    let mut sums = [0.0; 3];
    GlobalReduction::new(comm).sums(&parts, &mut sums);
    let local = [max_speed, front];
    let mut global = [0.0; 2];
    comm.all_reduce_into(&local[..], &mut global[..], SystemOperation::max());
    let energies = Energies {
        kinetic: sums[0],
        potential: sums[1],
        elastic: sums[2],
        // Surface tension is refused at the start.
        surface: 0.0,
    };
    (energies, global[0], global[1])
}

/// The slowest rank's time of each phase (what the step cost the run).
fn slowest<C: Communicator>(comm: &C, t: &PhaseTimes) -> PhaseTimes {
    let local = [t.neighbors, t.strain, t.assembly, t.setup, t.solve, t.post];
    let mut g = [0.0; 6];
    comm.all_reduce_into(&local[..], &mut g[..], SystemOperation::max());
    PhaseTimes {
        neighbors: g[0],
        strain: g[1],
        assembly: g[2],
        setup: g[3],
        solve: g[4],
        post: g[5],
    }
}

fn run_dim<C: Communicator, const D: usize>(
    comm: &C,
    opts: &RunOptions,
) -> Result<RunSummary, Stopped> {
    let wall_start = Instant::now();
    let (rank, size) = (comm.rank() as usize, comm.size() as usize);
    let weights = WorkWeights::default();
    let mut st = agree(comm, load::<D>(opts, weights, rank, size))?;
    let energies = whole_energies(comm, &st.share);
    if st.restart.is_none() {
        st.state.initial_energy = energies.mechanical();
    }
    // Rank 0's files first: an unusable output directory stops every rank before a step.
    let files = if rank == 0 {
        open_files(&mut st, opts).map(Some)
    } else {
        Ok(None)
    };
    let files = agree(comm, files)?;
    let (mut steps, restarted_from, earlier_frames) = match files {
        Some(f) => (f.steps, f.restarted_from, f.frames),
        None => (None, None, Vec::new()),
    };
    let Start {
        case,
        share,
        step: start_step,
        dissipated_total: start_dissipated,
        mut guards,
        out_dir,
        mut state,
        restart,
        solver,
        ..
    } = st;
    let start_time = start_step as f64 * share.model.dt;
    let frames = PieceFrames::new(&out_dir, rank, size)
        .map_err(|e| io_err(&out_dir, e))
        .map(|f| f.with_frames(earlier_frames));
    let mut frames = agree(comm, frames)?;
    // SIGINT/SIGTERM/SIGUSR1 on any rank stop all of them at the next step boundary
    // (`interrupts`); only rank 0 prints the signals' messages.
    crate::interrupt::set_collective(rank == 0);
    let signals = opts.handle_signals && crate::interrupt::install(&out_dir, start_step);
    let signals = agree_all(comm, signals);

    // The particles of this rank's cells (the rest of the share is the case's tables).
    let RankShare {
        model,
        solver: linear,
        walls,
        domain,
        initial_guess,
        mine,
        n_fluid,
        n_wall,
        transient_particles,
        local_particles,
        ..
    } = share;
    let owned_at_start = mine.len();
    let mut run =
        DistributedRun::from_share(mine, walls, domain, weights, initial_guess, start_step);
    let rss_after_setup_mb = crate::sysinfo::rss_mb();
    let mut peak_particles_held = local_particles;
    // As one process: a solve out of iterations goes on with its last iterate.
    run.accept_unconverged = case.solver.on_solver_failure == OnSolverFailure::Continue;
    let params = CgParams {
        tolerance: linear.params.tolerance,
        max_iterations: linear.params.max_iterations,
    };
    let model = &model;
    let write_frames = case.output_interval > 0.0;
    let eps = 1e-9 * case.time_step;
    let t_out = Instant::now();
    if restart.is_none() && write_frames {
        collective(comm, write_frame(comm, &mut frames, 0, 0.0, &run.mine))?;
        state.next_frame = case.output_interval;
    }
    let mut output_seconds = t_out.elapsed().as_secs_f64();

    let n_steps = (case.end_time / case.time_step).round() as usize;
    let mut summary = RunSummary {
        out_dir: out_dir.clone(),
        n_fluid,
        n_wall,
        steps: start_step,
        final_time: start_time,
        total_iterations: state.total_iterations,
        unconverged_steps: state.unconverged_steps,
        initial_energy: state.initial_energy,
        final_energy: energies.mechanical(),
        dissipated: start_dissipated,
        ..Default::default()
    };
    let mut dissipated_total = start_dissipated;
    let mut next_checkpoint = opts
        .checkpoint_interval
        .map(|dt| dt * ((start_time + eps) / dt).floor() + dt);
    let bar = progress_bar(
        n_steps.saturating_sub(start_step) as u64,
        opts.quiet || rank != 0,
    );
    let mut batch = if rank == 0 {
        BatchProgress::new(opts, &case, n_steps, start_step)
    } else {
        None
    };
    if let Some(b) = &batch {
        let name = case.display_name(&opts.case_path);
        b.start_line(&case, &name, &summary, D, restart.is_some());
    }
    let mut checkpoint_seconds = 0.0;
    let mut write_checkpoint = |run: &mut DistributedRun<D>,
                                state: &RunState<D>,
                                dissipated_total: f64|
     -> Result<PathBuf, Stopped> {
        let t = Instant::now();
        let path = out_dir.join(format!("checkpoint_{:06}.mphckpt", run.step));
        crate::interrupt::record_checkpoint_start(run.step, &path);
        let ckpt = Checkpoint {
            case_toml: case.to_toml_string(),
            step: run.step,
            dissipated_total,
            solver_fallbacks: linear.fallbacks,
            walls: run.walls.clone(),
            particles: std::mem::take(&mut run.mine),
            run: state.clone(),
        };
        let written = write_distributed(comm, &path, &ckpt, DEFAULT_BLOCK_IDS);
        run.mine = ckpt.particles;
        checkpoint_seconds += t.elapsed().as_secs_f64();
        let written = collective(comm, written).map(|()| path);
        if written.is_ok() {
            crate::interrupt::record_checkpoint_done();
        }
        written
    };

    let mut failure: Option<Stopped> = None;
    let mut interrupted = false;
    // Steps whose multigrid fell back to the Jacobi-CG on every rank (as one process counts).
    let mut fallbacks = 0usize;
    // Multigrid hierarchies built (the other multigrid steps reused a kept one).
    let mut hierarchy_builds = 0usize;
    while run.step < n_steps {
        // The state before the step, to keep when it fails (its checkpoint is written).
        let before = (run.mine.clone(), run.walls.clone(), run.step);
        let step = run.step + 1;
        let time = step as f64 * model.dt;
        let stepped = run.step_with(comm, model, &params, &solver);
        // A rank that stopped only because another failed inside the step (an echo) has
        // nothing to report: the failing rank's error is the one agreed on.
        let (own, stats) = match stepped {
            Ok(s) => (Ok(()), Some(s)),
            Err(e) if is_echo(comm.rank(), &e) => (Ok(()), None),
            Err(e) => {
                // The CG's errors name the step already.
                let what = if e.starts_with("step ") {
                    e
                } else {
                    format!("step {step}: {e}")
                };
                let e = RunError::new(format!("{what} (t = {time:.6e} s, on the ranks)"));
                (Err(MphError::Run(e)), None)
            }
        };
        let stats: StepStats = match agree(comm, own) {
            Ok(()) => stats.expect("an echo of a failure in the step: some rank failed"),
            Err(stop) => {
                (run.mine, run.walls, run.step) = before;
                failure = Some(stop);
                break;
            }
        };
        if stats.unconverged {
            summary.unconverged_steps += 1;
            state.unconverged_steps = summary.unconverged_steps;
            if summary.unconverged_steps == 1 && rank == 0 {
                bar.suspend(|| {
                    report_line(&format!(
                        "mph: warning: step {step}: the solver did not converge in {} \
                         iterations (relative residual {:.3e}); going on with its last \
                         iterate (solver.on_solver_failure = \"continue\"; such steps have \
                         converged = 0 in steps.csv)",
                        stats.iterations, stats.rel_residual
                    ))
                });
            }
        }
        dissipated_total += model.dt * stats.dissipation_rate;
        peak_particles_held = peak_particles_held.max(stats.owned + stats.ghosts);
        let (energies, max_speed, front_x) = diagnostics(comm, model, &run.mine);
        let times = slowest(comm, &stats.times);
        let report = StepReport {
            step,
            time,
            solve: SolveReport {
                iterations: stats.iterations,
                rel_residual: stats.rel_residual,
                setup_seconds: times.setup,
                solve_seconds: times.solve,
                fallback: stats.fallback,
                rebuilt: stats.hierarchy_built,
                ..SolveReport::default()
            },
            energies,
            dissipated: model.dt * stats.dissipation_rate,
            max_speed,
            front_x,
            times,
        };
        let non_finite = !max_speed.is_finite() || !energies.mechanical().is_finite();
        summary.steps = step;
        summary.final_time = time;
        summary.total_iterations += stats.iterations;
        fallbacks += usize::from(stats.fallback);
        hierarchy_builds += usize::from(stats.hierarchy_built);
        summary.times.add(&times);
        summary.final_energy = energies.mechanical();
        summary.dissipated = dissipated_total;
        state.total_iterations = summary.total_iterations;
        let t_out = Instant::now();
        if non_finite {
            // As one process: a step that reached non-finite values failed; keep the state
            // before it.
            (run.mine, run.walls, run.step) = before;
            failure = Some(Stopped {
                rank: 0,
                code: crate::error::EXIT_RUN,
                error: (rank == 0).then(|| {
                    MphError::Run(RunError::new(format!(
                        "step {step} (t = {time:.6e} s): non-finite velocities or energies"
                    )))
                }),
            });
            break;
        }
        let row = match steps.as_mut() {
            Some(csv) => csv
                .append_with(
                    &report,
                    dissipated_total,
                    summary.budget_residual(),
                    !stats.unconverged,
                    &format!("{size},{:e}", stats.imbalance),
                )
                .map_err(|e| io_err(&out_dir.join("steps.csv"), e)),
            None => Ok(()),
        };
        if let Err(stop) = agree(comm, row) {
            failure = Some(stop);
            break;
        }
        if write_frames && time >= state.next_frame - eps {
            if let Err(stop) =
                collective(comm, write_frame(comm, &mut frames, step, time, &run.mine))
            {
                failure = Some(stop);
                break;
            }
            while state.next_frame <= time + eps {
                state.next_frame += case.output_interval;
            }
        }
        // The guards on every rank's own particles; the wall-penetration guard judges the
        // closest fluid–wall pair of all ranks, held by the rank(s) at the least distance.
        let closest = closest_wall_distance(comm, run.closest_wall.as_ref());
        let contact = run.closest_wall.as_ref().filter(|c| c.distance == closest);
        let checked = guards
            .check_on_rank(&run.mine, contact, closest, step, time)
            .map(|warnings| {
                for w in warnings {
                    bar.suspend(|| report_line(&format!("mph: rank {rank}: warning: {w}")));
                }
            })
            .map_err(MphError::Run);
        if let Err(stop) = agree(comm, checked) {
            failure = Some(stop);
            break;
        }
        if let (Some(next), Some(dt)) = (next_checkpoint, opts.checkpoint_interval) {
            if time >= next - eps {
                state.frames = frames.list().to_vec();
                match write_checkpoint(&mut run, &state, dissipated_total) {
                    Ok(p) => {
                        summary.checkpoint = Some(p);
                        // A restart from here has no hierarchy yet: build the next one
                        // here too, as one process does after its checkpoints.
                        run.hierarchy.forget();
                    }
                    Err(stop) => {
                        failure = Some(stop);
                        break;
                    }
                }
                next_checkpoint = Some(dt * ((time + eps) / dt).floor() + dt);
            }
        }
        output_seconds += t_out.elapsed().as_secs_f64();
        bar.set_message(progress_message(&report, &summary));
        bar.inc(1);
        if let Some(b) = &mut batch {
            b.after_step(&report, &summary);
        }
        crate::interrupt::record_steps(step);
        // Not after the last step: that run is complete, whatever arrived.
        if signals && interrupts(comm) > 0 && run.step < n_steps {
            interrupted = true;
            break;
        }
    }
    bar.finish_and_clear();

    // The state to continue from: the final one with checkpoints on, the one before a
    // failed step, the one a guard stopped at (an output error keeps what is on disk).
    state.frames = frames.list().to_vec();
    let wanted = match &failure {
        None => interrupted || opts.checkpoint_interval.is_some(),
        Some(stop) => stop.code != crate::error::EXIT_INPUT,
    };
    let name = format!("checkpoint_{:06}.mphckpt", run.step);
    let have = summary
        .checkpoint
        .as_ref()
        .is_some_and(|p| p.ends_with(&name));
    if wanted && !have {
        summary.checkpoint = Some(out_dir.join(&name));
        state.total_iterations = summary.total_iterations;
        match write_checkpoint(&mut run, &state, dissipated_total) {
            Ok(p) => summary.checkpoint = Some(p),
            Err(stop) => {
                summary.checkpoint = None;
                failure.get_or_insert(stop);
            }
        }
    }

    // The guards' record over all ranks, for summary.json.
    let mut max_cfl = 0.0;
    comm.all_reduce_into(&guards.max_cfl, &mut max_cfl, SystemOperation::max());
    guards.max_cfl = max_cfl;
    let mut warnings = 0u64;
    comm.all_reduce_into(
        &(guards.warnings as u64),
        &mut warnings,
        SystemOperation::sum(),
    );
    guards.warnings = warnings as usize;
    summary.output_seconds = output_seconds;
    summary.checkpoint_seconds = checkpoint_seconds;
    summary.frames = frames.list().len();
    summary.wall_seconds = wall_start.elapsed().as_secs_f64();
    if interrupted && failure.is_none() {
        let message = interrupted_message(run.step, &out_dir, summary.checkpoint.as_deref(), size);
        failure = Some(Stopped {
            rank: 0,
            code: crate::error::EXIT_INTERRUPTED,
            error: (rank == 0).then_some(MphError::Interrupted(message)),
        });
    }
    let status = match &failure {
        None => "completed".to_string(),
        Some(Stopped {
            code: crate::error::EXIT_INTERRUPTED,
            ..
        }) => format!(
            "interrupted: {}",
            interrupted_message(run.step, &out_dir, summary.checkpoint.as_deref(), size)
        ),
        Some(stop) => format!(
            "failed on rank {} (exit {}); the state of step {} is kept{}",
            stop.rank,
            stop.code,
            run.step,
            summary
                .checkpoint
                .as_ref()
                .map(|p| format!(" in {}", p.display()))
                .unwrap_or_default()
        ),
    };
    // Quick-look pictures, as one process draws them (a failure only warns).
    let frame = gather_speed_frame(comm, &run.mine, run.step, run.step as f64 * model.dt);
    if let Some(frame) = frame {
        crate::render::after_run_of(&frame, &case, &out_dir);
    }
    let held = RankMemory {
        rank,
        setup_transient_particles: transient_particles,
        setup_local_particles: local_particles,
        owned_at_start,
        peak_particles_held,
        rss_after_setup_mb,
        peak_rss_mb: crate::sysinfo::peak_rss_mb(),
    };
    let rank_memory = gather_rank_memory(comm, &held);
    // The pre-flight estimate of the whole run (one process's), as one process reports it.
    let estimate = crate::memory::estimate(&crate::memory::EstimateInput {
        n_fluid: n_fluid as f64,
        n_wall: n_wall as f64,
        dimension: D,
        method: linear.method,
        operator: linear.operator,
        rc_ratio: model.coupling_radius() / model.spacing,
        hp_ratio: model.kp.radius / model.spacing,
        skin_ratio: model.neighbour_skin / model.spacing,
        run: true,
        frames: case.output_interval > 0.0,
    });
    let written = if rank == 0 {
        let path = out_dir.join("summary.json");
        write_atomic(&path, |w| {
            let mut s = Summary::with_estimate(
                &case,
                &estimate,
                &summary,
                &guards,
                &status,
                restarted_from.as_ref(),
            );
            s.ranks = Some(size);
            s.rank_memory = rank_memory.clone();
            s.solver_fallbacks = fallbacks;
            s.hierarchy_builds = hierarchy_builds;
            // The ranks multiply by A from the pair data (`PairOperator`): no assembled
            // matrix whatever the case's operator key says.
            s.operator = OperatorMode::MatrixFree;
            s.matrix_blocks = None;
            let json = serde_json::to_string_pretty(&s).map_err(std::io::Error::other)?;
            w.write_all(json.as_bytes())
        })
        .map_err(|e| io_err(&path, e))
    } else {
        Ok(())
    };
    if let Some(b) = &batch {
        b.end_line(&status, &summary);
    }
    let written = agree(comm, written);
    if let Some(stop) = failure {
        return Err(stop);
    }
    written?;
    Ok(summary)
}

/// Every rank's [`RankMemory`], in rank order, on rank 0 (None on the others): one gather.
fn gather_rank_memory<C: Communicator>(comm: &C, mine: &RankMemory) -> Option<Vec<RankMemory>> {
    let local = [
        mine.setup_transient_particles as f64,
        mine.setup_local_particles as f64,
        mine.owned_at_start as f64,
        mine.peak_particles_held as f64,
        mine.rss_after_setup_mb,
        mine.peak_rss_mb,
    ];
    let root = comm.process_at_rank(0);
    if comm.rank() != 0 {
        root.gather_into(&local[..]);
        return None;
    }
    let mut all = vec![0.0; local.len() * comm.size() as usize];
    root.gather_into_root(&local[..], &mut all[..]);
    Some(
        all.chunks_exact(local.len())
            .enumerate()
            .map(|(rank, v)| RankMemory {
                rank,
                // Counts are exact in f64.
                setup_transient_particles: v[0] as usize,
                setup_local_particles: v[1] as usize,
                owned_at_start: v[2] as usize,
                peak_particles_held: v[3] as usize,
                rss_after_setup_mb: v[4],
                peak_rss_mb: v[5],
            })
            .collect(),
    )
}

/// Every rank's particles as one [`crate::render::Frame`] of the speed, on rank 0 (None on
/// the others): id, x, y, z, |u| and the wall flag per particle, gathered and put in id
/// order, so that the discs are drawn in the same order, and the picture is the same, on
/// any number of ranks.
fn gather_speed_frame<C: Communicator, const D: usize>(
    comm: &C,
    mine: &Particles<D>,
    step: usize,
    time: f64,
) -> Option<crate::render::Frame> {
    const PER: usize = 6;
    let mut local = Vec::with_capacity(PER * mine.len());
    for i in 0..mine.len() {
        local.push(f64::from(mine.id[i]));
        local.extend(vecd::to3(&mine.x[i]));
        local.push(vecd::norm(&mine.u[i]));
        local.push(f64::from(u8::from(
            mine.kind[i] != crate::particles::Kind::Fluid,
        )));
    }
    let (all, _) = crate::parallel::halo::gather_to_root(comm, &local);
    if comm.rank() != 0 {
        return None;
    }
    let mut records: Vec<&[f64]> = all.chunks_exact(PER).collect();
    // Ids are exact in f64 (u32).
    records.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Some(crate::render::Frame {
        step,
        time,
        x: records.iter().map(|r| [r[1], r[2], r[3]]).collect(),
        value: records.iter().map(|r| r[4]).collect(),
        wall: records.iter().map(|r| r[5] != 0.0).collect(),
    })
}

/// The least fluid–wall distance over the ranks' closest pairs (∞ if no rank has one); one
/// all-reduce.
fn closest_wall_distance<C: Communicator, const D: usize>(
    comm: &C,
    mine: Option<&crate::guards::WallContact<D>>,
) -> f64 {
    let local = mine.map_or(f64::INFINITY, |c| c.distance);
    let mut least = f64::INFINITY;
    comm.all_reduce_into(&local, &mut least, SystemOperation::min());
    least
}

/// Whether the flag is true on every rank (one all-reduce).
fn agree_all<C: Communicator>(comm: &C, mine: bool) -> bool {
    let mut all = 0u8;
    comm.all_reduce_into(&u8::from(mine), &mut all, SystemOperation::min());
    all == 1
}

/// The most signals any rank has received (one all-reduce): a signal that reached one rank
/// only (`kill -INT` of one process) stops all of them at the same step.
fn interrupts<C: Communicator>(comm: &C) -> u64 {
    let mine = crate::interrupt::count() as u64;
    let mut most = 0u64;
    comm.all_reduce_into(&mine, &mut most, SystemOperation::max());
    most
}

/// The line of an interrupted distributed run (exit 130): where it stopped, what was kept,
/// how to go on (the one-process wording, with the launch).
fn interrupted_message(
    step: usize,
    out_dir: &std::path::Path,
    checkpoint: Option<&std::path::Path>,
    ranks: usize,
) -> String {
    let rows = format!(
        "steps.csv holds the rows up to step {step} in {}",
        out_dir.display()
    );
    match checkpoint {
        Some(p) => format!(
            "stopped after step {step} on {ranks} ranks; checkpoint {} written, {rows}; restart \
             with `mpirun -np N mph run --restart {}` (any N, or one process)",
            p.display(),
            p.display()
        ),
        None => format!(
            "stopped after step {step} on {ranks} ranks; the checkpoint could not be written, \
             {rows}"
        ),
    }
}
