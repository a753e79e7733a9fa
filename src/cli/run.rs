//! `mph run`: a case to its end time, through the time loop of [`crate::run`].

use super::report;
use crate::run::{run, RunOptions};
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
    // Several ranks would each run the whole case into the same directory (docs/parallel.md).
    if let Some((variable, ranks)) = crate::parallel::launch::multi_rank_launch() {
        eprintln!("mph: {}", crate::parallel::launch::refusal(variable, ranks));
        return ExitCode::from(crate::error::EXIT_INPUT as u8);
    }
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
    match run(&opts) {
        Ok(s) => {
            if !quiet {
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
            ExitCode::SUCCESS
        }
        Err(e) => report(&e),
    }
}
