//! The `mph` command line (docs/cli.md): the parser, one module per subcommand with its
//! clap `Args` next to the code that runs it, and the error → exit code mapping.

pub mod bench;
pub mod export_grid;
pub mod import;
pub mod partition;
pub mod plot_scaling;
pub mod render;
pub mod run;
pub mod scaling;
pub mod solve_system;
pub mod validate;

use crate::error::{MphError, EXIT_INPUT};
use clap::{Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "mph",
    version,
    about = "MPH-I: implicit particle solver for viscous free-surface flow"
)]
pub struct Cli {
    /// Worker threads (default: all cores).
    #[arg(long, global = true)]
    pub threads: Option<usize>,
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Subcommand)]
pub enum Command {
    /// Run a case to its end time and write steps.csv, frames, summary.json.
    Run(run::Args),
    /// Solve a system written by --dump-system with each listed solver.
    SolveSystem(solve_system::Args),
    /// Redraw scaling.png from one or more scaling.csv files.
    PlotScaling(plot_scaling::Args),
    /// Convert the authors' MphImplicit input (PARAMS.data, PARTICLES.grid) into a case.
    Import(import::Args),
    /// Write a particle state in the authors' .grid layout: a case at t = 0, or a frame of
    /// a run's output directory.
    ExportGrid(export_grid::Args),
    /// Draw a run's frames: a PNG of one frame or a GIF animation (fluid coloured by a
    /// field, walls grey, axes in mm).
    Render(render::Args),
    /// Run the validation suite (docs/validation.md): CSV files, plots and the table.
    Validate(validate::Args),
    /// The paper's Fig. 3 study: iterations of each solver on the same system, per spacing.
    Scaling(scaling::Args),
    /// How the case at t = 0 would be decomposed over N MPI ranks: cells, particles, work,
    /// ghosts and halo bytes per rank (needs no MPI).
    Partition(partition::Args),
    /// Cost per fluid particle per step by phase, per spacing and thread count, with the
    /// fine-matrix product's memory bandwidth next to a stream copy's.
    Bench(bench::Args),
}

/// Parses the command line; on `--help`/`--version` or a usage error, prints it and gives
/// the exit code (0, or [`EXIT_INPUT`] for a usage error).
pub fn parse() -> Result<Cli, ExitCode> {
    Cli::try_parse().map_err(|e| {
        let _ = e.print();
        if e.use_stderr() {
            ExitCode::from(EXIT_INPUT as u8)
        } else {
            ExitCode::SUCCESS
        }
    })
}

/// Sizes rayon's global pool to `--threads` (left at all cores without it).
pub fn start_thread_pool(threads: Option<usize>) -> Result<(), ExitCode> {
    if let Some(n) = threads {
        if let Err(e) = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global()
        {
            eprintln!("mph: cannot start {n} threads: {e}");
            return Err(ExitCode::from(EXIT_INPUT as u8));
        }
    }
    Ok(())
}

impl Command {
    /// Runs the subcommand; its exit code.
    pub fn run(self) -> ExitCode {
        match self {
            Command::Run(a) => run::main(a),
            Command::SolveSystem(a) => solve_system::main(a),
            Command::PlotScaling(a) => plot_scaling::main(a),
            Command::Import(a) => import::main(a),
            Command::ExportGrid(a) => export_grid::main(a),
            Command::Render(a) => render::main(a),
            Command::Validate(a) => validate::main(a),
            Command::Scaling(a) => scaling::main(a),
            Command::Bench(a) => bench::main(a),
            Command::Partition(a) => partition::main(a),
        }
    }
}

/// Prints an error and gives its exit code (docs/cli.md: 2 input, 3 run, 130 interrupted).
pub fn report(e: &MphError) -> ExitCode {
    eprintln!("mph: {e}");
    ExitCode::from(e.exit_code() as u8)
}

/// Prints `result`'s error if any and gives the exit code: 0 on success.
pub fn finish(result: Result<(), MphError>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => report(&e),
    }
}
