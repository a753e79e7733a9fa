//! Where a run starts: a case (a fresh output directory) or a checkpoint (its own
//! directory continued, or a new self-contained one).

use super::summary::RestartedFrom;
use super::time_loop::Loop;
use super::{io_err, RunOptions, RunSummary};
use crate::case::{blame_overrides, parse_case, Case};
use crate::checkpoint::{self, RunState};
use crate::error::{InputError, MphError};
use crate::guards::Guards;
use crate::io::atomic::write_atomic;
use crate::io::run_output::{same_directory, Frames, StepsCsv};
use crate::setup::build_simulation;
use crate::simulation::Simulation;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Keys `--set` may change on a restart: they steer the run loop, not the state, so the
/// restarted run still continues the same physics.
const RESTART_KEYS: &[&str] = &[
    "end_time",
    "output_interval",
    "guards",
    "solver.on_solver_failure",
    "solver.max_iterations",
];

/// Creates the output directory and writes `case.toml`; failures are input errors (the
/// directory the user named is not usable), reported before any step runs.
pub(super) fn prepare_out_dir(case: &Case, file: &str, out_dir: &Path) -> Result<(), MphError> {
    std::fs::create_dir_all(out_dir).map_err(|e| {
        MphError::Input(InputError::new(
            file,
            None,
            format!("cannot create output directory {}: {e}", out_dir.display()),
        ))
    })?;
    let case_toml = out_dir.join("case.toml");
    write_atomic(&case_toml, |w| {
        w.write_all(case.to_toml_string().as_bytes())
    })
    .map_err(|e| {
        MphError::Input(InputError::new(
            file,
            None,
            format!(
                "output directory {} is not writable: {e}",
                out_dir.display()
            ),
        ))
    })
}

/// Refuses a `--set` on a restart of a key outside [`RESTART_KEYS`] and `also` (keys a
/// caller allows besides: the distributed run's `solver.method`).
pub(super) fn check_restart_overrides(overrides: &[String], also: &[&str]) -> Result<(), MphError> {
    for o in overrides {
        let key = o.split_once('=').map_or(o.as_str(), |(k, _)| k).trim();
        let allowed = RESTART_KEYS
            .iter()
            .chain(also)
            .any(|k| key == *k || key.strip_prefix(k).is_some_and(|r| r.starts_with('.')));
        if !allowed {
            let keys: Vec<&str> = RESTART_KEYS.iter().chain(also).copied().collect();
            return Err(InputError::new(
                "--set",
                Some(key),
                format!(
                    "cannot be changed on --restart (the saved state depends on it); \
                     allowed: {}",
                    keys.join(", ")
                ),
            )
            .into());
        }
    }
    Ok(())
}

pub(super) fn start_dim<const D: usize>(
    case: &Case,
    file: &str,
    out_dir: &Path,
    opts: &RunOptions,
) -> Result<RunSummary, MphError> {
    let wall_start = Instant::now();
    // Build everything before touching the disk: invalid input writes nothing.
    let sim: Simulation<D> = build_simulation(case, file).map_err(|e| match e {
        MphError::Input(e) => MphError::Input(blame_overrides(e, &opts.overrides)),
        e => e,
    })?;
    prepare_out_dir(case, file, out_dir)?;
    let steps_path = out_dir.join("steps.csv");
    let steps = StepsCsv::create(&steps_path).map_err(|e| io_err(&steps_path, e))?;
    let mut frames = Frames::new(out_dir).map_err(|e| io_err(out_dir, e))?;
    let mut next_frame = 0.0;
    if case.output_interval > 0.0 {
        frames.write(&sim).map_err(|e| io_err(out_dir, e))?;
        next_frame += case.output_interval;
    }
    let guards = Guards::new(case, &sim, None);
    let state = RunState {
        initial_energy: sim.energies().mechanical(),
        total_iterations: 0,
        unconverged_steps: 0,
        next_frame,
        frames: Vec::new(),
        guard_box: guards.bounds,
    };
    let mut lp = Loop {
        case,
        out_dir,
        opts,
        steps,
        frames,
        guards,
        state,
        wall_start,
        checkpoint_seconds: 0.0,
        restarted_from: None,
    };
    lp.run(sim)
}

pub(super) fn restart_dim<const D: usize>(
    path: &Path,
    opts: &RunOptions,
) -> Result<RunSummary, MphError> {
    let wall_start = Instant::now();
    let file = path.display().to_string();
    check_restart_overrides(&opts.overrides, &[])?;
    let ckpt = checkpoint::read::<D>(path)?;
    let case = parse_case(&ckpt.case_toml, &file, &opts.overrides)?;
    // Restart semantics. Into the checkpoint's own directory (no --out, or --out naming it),
    // the run continues that directory: steps.csv keeps its rows up to the checkpoint and
    // the rest is appended, particles.pvd lists the frames up to the checkpoint and later
    // frames are rewritten, so the directory ends up as the uninterrupted run's.
    // Into another directory, the result is a dataset of its own: the frames up to the
    // checkpoint are hard-linked (or copied) from the checkpoint's directory and steps.csv
    // starts with that directory's rows up to the checkpoint, when they are still there
    // (then the new directory is complete, as if the run had been made there); frames
    // that are gone are not listed, and without the earlier rows steps.csv holds the header
    // and the restarted steps. particles.pvd never names a file that is not in its
    // directory. summary.json records it under "restarted_from".
    let source_dir = match path.parent() {
        Some(p) if !p.as_os_str().is_empty() => p.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let out_dir = opts.out_dir.clone().unwrap_or_else(|| source_dir.clone());
    let mut state = ckpt.run.clone();
    let sim = ckpt.restore(&case, &file)?;
    prepare_out_dir(&case, &file, &out_dir)?;
    remove_temp_debris(&out_dir);
    remove_temp_debris(&out_dir.join("frames"));
    let continues = same_directory(&out_dir, &source_dir);
    let steps_path = out_dir.join("steps.csv");
    let (steps, first_row) =
        StepsCsv::resume_from(&source_dir.join("steps.csv"), &steps_path, sim.step)
            .map_err(|e| io_err(&steps_path, e))?;
    let listed = state.frames.len();
    let (frames, frames_missing) =
        Frames::resume(&out_dir, &source_dir, std::mem::take(&mut state.frames))
            .map_err(|e| io_err(&out_dir, e))?;
    let earlier_rows = match first_row {
        Some(1) => "complete",
        Some(_) => "partial",
        None if sim.step == 0 => "complete",
        None => "missing",
    };
    let restarted_from = RestartedFrom {
        checkpoint: path.display().to_string(),
        continued_in_place: continues,
        earlier_frames: listed - frames_missing,
        earlier_frames_missing: frames_missing,
        earlier_rows,
        first_row,
        source_dir: source_dir.display().to_string(),
        step: sim.step,
        time: sim.time(),
    };
    let guards = Guards::new(&case, &sim, Some(state.guard_box));
    if !opts.quiet {
        let mode = if continues {
            "continuing its directory".to_string()
        } else {
            format!(
                "into {}: {} earlier frames linked or copied{}, earlier steps.csv rows {}",
                out_dir.display(),
                listed - frames_missing,
                if frames_missing > 0 {
                    format!(" ({frames_missing} no longer exist and are not listed)")
                } else {
                    String::new()
                },
                match earlier_rows {
                    "complete" => "copied",
                    "partial" => "copied (the source starts later)",
                    _ => "not available (steps.csv starts after the checkpoint)",
                }
            )
        };
        eprintln!(
            "mph: restarting from {} at step {} (t = {:.6e} s), {mode}",
            path.display(),
            sim.step,
            sim.time()
        );
    }
    let mut lp = Loop {
        case: &case,
        out_dir: &out_dir,
        opts,
        steps,
        frames,
        guards,
        state,
        wall_start,
        checkpoint_seconds: 0.0,
        restarted_from: Some(restarted_from),
    };
    lp.run(sim)
}

/// Removes the temporary files (`.name.tmp.<pid>.<n>`, see `io::atomic`) that a killed run
/// left behind in `dir`. They are hidden and never listed as outputs; a restart tidies them.
/// Best effort: a file that cannot be removed is harmless.
pub(super) fn remove_temp_debris(dir: &Path) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.starts_with('.') && name.contains(".tmp.") {
            let _ = std::fs::remove_file(entry.path());
        }
    }
}
