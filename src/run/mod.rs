//! `mph run`: load a case, run it to its end time, write the outputs of docs/cli.md, and
//! report failures with the right exit code while keeping everything already written.
//!
//! - `start`: the simulation from a case or a checkpoint, and the output directory rules
//!   of a restart;
//! - `time_loop`: the steps, their outputs and checkpoints, and how a run stops;
//! - `snapshot`: the state before a step, to fall back to when it fails;
//! - `progress`: the terminal bar and the lines of a batch run;
//! - `summary`: `summary.json`, a typed record;
//! - `distributed` (feature `mpi`): the same run on N MPI ranks (docs/parallel.md);
//! - `dist_setup` (feature `mpi`): a rank's share of the set-up or restart, nothing of
//!   the whole run kept.

#[cfg(feature = "mpi")]
mod dist_setup;
#[cfg(feature = "mpi")]
mod distributed;
mod progress;
mod snapshot;
mod start;
mod summary;
mod time_loop;

#[cfg(feature = "mpi")]
pub use distributed::{run_distributed, Stopped};
pub use progress::{format_duration, format_rate};

use crate::case::load_case;
use crate::checkpoint;
use crate::error::{InputError, MphError, RunError};
use crate::simulation::PhaseTimes;
use start::{restart_dim, start_dim};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// Options of `mph run`.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// The case file (empty when restarting: the checkpoint holds the case).
    pub case_path: PathBuf,
    pub out_dir: Option<PathBuf>,
    pub overrides: Vec<String>,
    pub quiet: bool,
    /// Steps whose linear system is written as Matrix Market.
    pub dump_steps: BTreeSet<usize>,
    /// Continue the run saved in this checkpoint.
    pub restart: Option<PathBuf>,
    /// Simulated seconds between checkpoints (`--checkpoint-interval`); None = only on
    /// failure and interruption.
    pub checkpoint_interval: Option<f64>,
    /// Stop cleanly at the next step boundary on SIGINT/SIGTERM (the binary sets this; a
    /// library caller keeps its own signal handling).
    pub handle_signals: bool,
    /// Wall-clock seconds between the progress lines printed when stderr is not a terminal
    /// (`--progress-interval`; None = [`DEFAULT_PROGRESS_INTERVAL`], 0 = after every step).
    pub progress_interval: Option<f64>,
}

/// Seconds of wall time between two progress lines of a batch run.
pub const DEFAULT_PROGRESS_INTERVAL: f64 = 10.0;

/// What a finished run reports (also written as `summary.json`).
#[derive(Debug, Clone, Default)]
pub struct RunSummary {
    pub out_dir: PathBuf,
    pub steps: usize,
    pub final_time: f64,
    pub n_fluid: usize,
    pub n_wall: usize,
    pub total_iterations: usize,
    pub wall_seconds: f64,
    pub times: PhaseTimes,
    pub output_seconds: f64,
    pub initial_energy: f64,
    pub final_energy: f64,
    pub dissipated: f64,
    pub frames: usize,
    /// Steps whose solve did not converge and that went on anyway.
    pub unconverged_steps: usize,
    /// The last checkpoint written, if any.
    pub checkpoint: Option<PathBuf>,
    /// Wall time spent writing checkpoints (s).
    pub checkpoint_seconds: f64,
}

impl RunSummary {
    /// E(t) + dissipated − E(0): zero for an exact energy balance.
    pub fn budget_residual(&self) -> f64 {
        self.final_energy + self.dissipated - self.initial_energy
    }
}

/// Runs `mph run` and returns the summary, or the error to report.
pub fn run(opts: &RunOptions) -> Result<RunSummary, MphError> {
    check_options(opts)?;
    if let Some(path) = &opts.restart {
        return match checkpoint::read_dimension(path)? {
            2 => restart_dim::<2>(path, opts),
            _ => restart_dim::<3>(path, opts),
        };
    }
    let file = opts.case_path.display().to_string();
    let case = load_case(&opts.case_path, &opts.overrides)?;
    let out_dir = default_out_dir(opts, &case);
    match case.dimension {
        2 => start_dim::<2>(&case, &file, &out_dir, opts),
        3 => start_dim::<3>(&case, &file, &out_dir, opts),
        d => {
            Err(InputError::new(file, Some("dimension"), format!("must be 2 or 3, not {d}")).into())
        }
    }
}

/// `--out`, or `out/<case name>`.
fn default_out_dir(opts: &RunOptions, case: &crate::case::Case) -> PathBuf {
    opts.out_dir
        .clone()
        .unwrap_or_else(|| Path::new("out").join(case.display_name(&opts.case_path)))
}

/// The options that need no case: the intervals.
fn check_options(opts: &RunOptions) -> Result<(), MphError> {
    if let Some(dt) = opts.checkpoint_interval {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(InputError::new(
                "--checkpoint-interval",
                None,
                format!("must be a finite number of seconds > 0, got {dt:?}"),
            )
            .into());
        }
    }
    if let Some(dt) = opts.progress_interval {
        if !(dt.is_finite() && dt >= 0.0) {
            return Err(InputError::new(
                "--progress-interval",
                None,
                format!("must be a finite number of seconds >= 0, got {dt:?}"),
            )
            .into());
        }
    }
    Ok(())
}

pub(crate) fn io_err(what: &Path, e: std::io::Error) -> MphError {
    MphError::Run(RunError::new(format!(
        "could not write {}: {e}",
        what.display()
    )))
}
