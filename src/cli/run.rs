//! `mph run`: a case to its end time, through the time loop of [`crate::run`].

use super::report;
use crate::run::{run, RunOptions, RunSummary};
use std::collections::BTreeSet;
use std::path::PathBuf;
use std::process::ExitCode;

// No doc comment here: the subcommand's help line is the one on `Command::Run`.
#[derive(clap::Args)]
pub struct Args {
    /// The case file (TOML); not needed with --restart (the checkpoint holds the case).
    #[arg(required_unless_present = "restart", conflicts_with = "restart")]
    case: Option<PathBuf>,
    /// Continue the run saved in this checkpoint (in its directory unless --out is given).
    /// Only end_time, output_interval, guards.*, solver.on_solver_failure and
    /// solver.max_iterations may be changed with --set.
    #[arg(long, value_name = "CHECKPOINT")]
    restart: Option<PathBuf>,
    /// Write a checkpoint every this many simulated seconds (and at the end).
    #[arg(long, value_name = "SECONDS")]
    checkpoint_interval: Option<f64>,
    /// Output directory (default: out/<case name>).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Override a case key, e.g. --set spacing=5e-4 --set solver.method=cg.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// No progress bar and no summary on stdout.
    #[arg(long)]
    quiet: bool,
    /// Write the linear system of these steps (comma-separated) as Matrix Market.
    #[arg(long, value_delimiter = ',', value_name = "STEP[,STEP...]")]
    dump_system: Vec<usize>,
    /// When stderr is not a terminal: seconds of wall time between progress lines
    /// (default 10; 0 = after every step).
    #[arg(long, value_name = "SECONDS")]
    progress_interval: Option<f64>,
}

pub fn main(args: Args) -> ExitCode {
    let quiet = args.quiet;
    let opts = RunOptions {
        case_path: args.case.unwrap_or_default(),
        out_dir: args.out,
        overrides: args.set,
        quiet,
        dump_steps: args.dump_system.into_iter().collect::<BTreeSet<_>>(),
        restart: args.restart,
        checkpoint_interval: args.checkpoint_interval,
        handle_signals: true,
        progress_interval: args.progress_interval,
    };
    // Started by an MPI launcher: the case on the ranks (docs/parallel.md "Launching").
    #[cfg(feature = "mpi")]
    if crate::parallel::launch::mpi_launch().is_some() {
        return main_mpi(&opts);
    }
    // Without MPI, several ranks would each run the whole case into the same directory.
    #[cfg(not(feature = "mpi"))]
    if let Some((variable, ranks)) = crate::parallel::launch::multi_rank_launch() {
        eprintln!("mph: {}", crate::parallel::launch::refusal(variable, ranks));
        return ExitCode::from(crate::error::EXIT_INPUT as u8);
    }
    match run(&opts) {
        Ok(s) => {
            if !quiet {
                print_done(&s);
            }
            ExitCode::SUCCESS
        }
        Err(e) => report(&e),
    }
}

/// The line a completed run prints on stdout.
fn print_done(s: &RunSummary) {
    println!(
        "mph: {} steps to t = {:.4} s, {} fluid particles, {} solver iterations \
         ({:.1} per step), {:.2} s wall; energy budget residual {:.3e} \
         ({:.2e} of dissipated); output in {}",
        s.steps,
        s.final_time,
        s.n_fluid,
        s.total_iterations,
        s.total_iterations as f64 / s.steps.max(1) as f64,
        s.wall_seconds,
        s.budget_residual(),
        if s.dissipated > 0.0 {
            s.budget_residual() / s.dissipated
        } else {
            0.0
        },
        s.out_dir.display()
    );
}

/// Says once (from the lowest such rank) when ranks run more threads than their cores:
/// the launcher's binding would otherwise halve a hybrid run's speed silently
/// (`parallel::launch::binding_warning`). Collective: two small all-reduces.
#[cfg(feature = "mpi")]
fn warn_if_threads_share_cores<C: mpi::traits::Communicator>(comm: &C) {
    use mpi::collective::{CommunicatorCollectives, SystemOperation};
    let threads = rayon::current_num_threads();
    let cores = std::thread::available_parallelism().map_or(threads, |n| n.get());
    let short = threads > cores;
    let mut count = 0i32;
    comm.all_reduce_into(&i32::from(short), &mut count, SystemOperation::sum());
    let first = crate::parallel::status::first_failing_rank(comm, short);
    if first == Some(comm.rank()) {
        if let Some(w) =
            crate::parallel::launch::binding_warning(comm.rank(), threads, cores, count as usize)
        {
            crate::parallel::status::report_line(&format!("mph: {w}"));
        }
    }
}

/// `mph run` as one of the ranks of an MPI launch: every rank exits with the same code,
/// and only the rank that failed (the lowest, if several did) says why.
#[cfg(feature = "mpi")]
fn main_mpi(opts: &RunOptions) -> ExitCode {
    use mpi::traits::Communicator;
    let Some(universe) = mpi::initialize() else {
        eprintln!("mph: cannot initialise MPI (MPI_Init failed or ran already)");
        return ExitCode::from(crate::error::EXIT_RUN as u8);
    };
    let world = universe.world();
    let rank = world.rank();
    // A panic on one rank must not leave the others waiting: abort the job (exit 3).
    crate::parallel::status::abort_on_panic("mph", rank);
    warn_if_threads_share_cores(&world);
    let code = match crate::run::run_distributed(&world, opts) {
        Ok(s) => {
            if rank == 0 && !opts.quiet {
                print_done(&s);
            }
            0
        }
        Err(stop) => {
            if let Some(e) = &stop.error {
                crate::parallel::status::report_line(&format!("mph: rank {rank}: {e}"));
            }
            stop.code
        }
    };
    // Every rank has written and said what it had to: only then may one exit (with a failure
    // code mpirun signals the ranks still running, which would otherwise print an interrupt
    // notice after the failure, or lose rank 0's last writes). Signals after this are silent.
    mpi::collective::CommunicatorCollectives::barrier(&world);
    crate::interrupt::silence();
    // MPI_Finalize on every rank before any exits, so that mpirun sees N clean exits with
    // the same code rather than one rank gone while the others wait.
    drop(universe);
    ExitCode::from(code as u8)
}
