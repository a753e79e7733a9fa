//! The time loop: one step after the other, with its outputs, checkpoints and the ways it
//! stops (a failed step, a guard, an output error, an interrupt).

use super::progress::{progress_bar, progress_message, BatchProgress};
use super::snapshot::Snapshot;
use super::summary::{RestartedFrom, Summary};
use super::{io_err, RunOptions, RunSummary};
use crate::case::{Case, OnSolverFailure};
use crate::checkpoint::{self, Checkpoint, RunState};
use crate::error::{MphError, RunError, StepError};
use crate::guards::Guards;
use crate::interrupt;
use crate::io::atomic::write_atomic;
use crate::io::run_output::{dump_system, Frames, StepsCsv};
use crate::simulation::{PhaseTimes, Simulation, StepReport};
use crate::solver::SolveReport;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// How the time loop ended early.
enum Stop {
    /// The step failed (no convergence, non-finite values): the state before it is the last
    /// good one.
    StepFailed(RunError),
    /// A guard fired after a completed step: that step's state is kept for inspection.
    Guard(RunError),
    /// An output could not be written.
    Output(MphError),
    /// SIGINT/SIGTERM: stop after the step just completed.
    Interrupted,
    /// A second SIGINT/SIGTERM stopped the solve: the step in progress is abandoned and the
    /// state before it is the one kept.
    Abandoned,
}

/// Accepts the last iterate of a solve that stopped at `max_iterations`
/// (`on_solver_failure = "continue"`): completes the step with it, recording its residual.
/// None if the iterate is not usable (non-finite).
fn accept_unconverged<const D: usize>(
    sim: &mut Simulation<D>,
    seconds: f64,
) -> Option<Result<StepReport, StepError>> {
    let rows = sim.fluid.rows();
    let x = std::mem::take(&mut sim.last_x);
    if x.len() != rows * D || x.iter().any(|v| !v.is_finite()) {
        sim.last_x = x;
        return None;
    }
    sim.ensure_matrix();
    let (a, b) = sim.system();
    let mut ax = vec![0.0; x.len()];
    a.spmv(&x, &mut ax);
    let r2: f64 = ax.iter().zip(b).map(|(p, q)| (p - q) * (p - q)).sum();
    let b2: f64 = b.iter().map(|v| v * v).sum();
    let rel_residual = if b2 > 0.0 {
        (r2 / b2).sqrt()
    } else {
        r2.sqrt()
    };
    let solve = SolveReport {
        iterations: sim.solver.params.max_iterations,
        rel_residual,
        solve_seconds: seconds,
        ..SolveReport::default()
    };
    let times = PhaseTimes {
        solve: seconds,
        ..PhaseTimes::default()
    };
    Some(sim.finish_step(x, solve, times))
}

/// The time loop and the outputs it keeps up to date.
pub(super) struct Loop<'a, const D: usize> {
    pub case: &'a Case,
    pub out_dir: &'a Path,
    pub opts: &'a RunOptions,
    pub steps: StepsCsv,
    pub frames: Frames,
    pub guards: Guards<D>,
    pub state: RunState<D>,
    pub wall_start: Instant,
    pub checkpoint_seconds: f64,
    /// For summary.json: the checkpoint this run continues and what it took over.
    pub restarted_from: Option<RestartedFrom>,
}

impl<const D: usize> Loop<'_, D> {
    fn checkpoint(&mut self, sim: &Simulation<D>) -> Result<PathBuf, MphError> {
        let path = self
            .out_dir
            .join(format!("checkpoint_{:06}.mphckpt", sim.step));
        self.state.frames = self.frames.list().to_vec();
        let t = Instant::now();
        let ckpt = Checkpoint::of(sim, &self.case.to_toml_string(), &self.state);
        interrupt::record_checkpoint_start(sim.step, &path);
        checkpoint::write(&path, &ckpt).map_err(|e| io_err(&path, e))?;
        interrupt::record_checkpoint_done();
        self.checkpoint_seconds += t.elapsed().as_secs_f64();
        Ok(path)
    }

    pub fn run(&mut self, mut sim: Simulation<D>) -> Result<RunSummary, MphError> {
        let case = self.case;
        let opts = self.opts;
        let out_dir = self.out_dir;
        let n_steps = (case.end_time / case.time_step).round() as usize;
        let write_frames = case.output_interval > 0.0;
        let go_on = case.solver.on_solver_failure == OnSolverFailure::Continue;
        let eps = 1e-9 * case.time_step;
        let mut next_checkpoint = opts
            .checkpoint_interval
            .map(|dt| dt * ((sim.time() + eps) / dt).floor() + dt);
        let signals = opts.handle_signals && interrupt::install(out_dir, sim.step);
        let n_fluid = sim.fluid.rows();
        let mut summary = RunSummary {
            out_dir: out_dir.to_path_buf(),
            n_fluid,
            n_wall: sim.particles.len() - n_fluid,
            steps: sim.step,
            final_time: sim.time(),
            total_iterations: self.state.total_iterations,
            unconverged_steps: self.state.unconverged_steps,
            initial_energy: self.state.initial_energy,
            final_energy: sim.energies().mechanical(),
            dissipated: sim.dissipated_total,
            ..Default::default()
        };
        let mut snapshot = Snapshot::new();
        let mut output_seconds = 0.0;
        let bar = progress_bar(n_steps.saturating_sub(sim.step) as u64, opts.quiet);
        let mut batch = BatchProgress::new(opts, case, n_steps, sim.step);
        if let Some(b) = &batch {
            let name = case.display_name(&opts.case_path);
            b.start_line(case, &name, &summary, D, self.restarted_from.is_some());
        }
        let mut stop: Option<Stop> = None;
        while sim.step < n_steps {
            snapshot.save(&sim);
            let t_step = Instant::now();
            let (report, converged) = match sim.step() {
                Ok(r) => (r, true),
                Err(StepError::Interrupted { .. }) => {
                    stop = Some(Stop::Abandoned);
                    break;
                }
                Err(e) => {
                    // A requested dump of the failing step is the system the user needs to
                    // see; a failed neighbour search never assembled one.
                    let failing = e.step();
                    let assembled = !matches!(e, StepError::Neighbors { .. });
                    if assembled && opts.dump_steps.contains(&failing) {
                        sim.ensure_matrix();
                        if let Err(io) = dump_system(&sim, out_dir, failing) {
                            eprintln!("mph: could not dump the failing system: {io}");
                        }
                    }
                    // Only a solve that ran out of iterations may go on with its last iterate.
                    let retry = match e {
                        StepError::NotConverged { .. } if go_on => {
                            accept_unconverged(&mut sim, t_step.elapsed().as_secs_f64())
                        }
                        _ => None,
                    };
                    match retry {
                        Some(Ok(r)) => (r, false),
                        Some(Err(e2)) => {
                            stop = Some(Stop::StepFailed(e2.into()));
                            break;
                        }
                        None => {
                            stop = Some(Stop::StepFailed(e.into()));
                            break;
                        }
                    }
                }
            };
            if !converged {
                summary.unconverged_steps += 1;
                if summary.unconverged_steps == 1 {
                    bar.suspend(|| {
                        eprintln!(
                            "mph: warning: step {}: the solver did not converge in {} \
                             iterations (relative residual {:.3e}); going on with its last \
                             iterate (solver.on_solver_failure = \"continue\"; such steps have \
                             converged = 0 in steps.csv)",
                            report.step, report.solve.iterations, report.solve.rel_residual
                        )
                    });
                }
            }
            summary.steps = report.step;
            summary.final_time = report.time;
            summary.total_iterations += report.solve.iterations;
            if let Some((count, rows)) = sim.solver.oversized_inclusions.take() {
                bar.suspend(|| {
                    eprintln!(
                        "mph: warning: step {}: {count} near-rigid inclusion(s) of up to {rows} \
                         rows exceed the {} rows of a sparse inclusion block and get none \
                         (multigrid.inclusion_blocks): they are left to the point smoother and \
                         the rigid deflation, at more iterations per step (docs/solver.md, \
                         \"Material contrast in 3D\")",
                        report.step,
                        crate::multigrid::inclusion_blocks::MAX_SPARSE_BLOCK_ROWS
                    )
                });
            }
            if let Some(blocks) = sim.solver.unfactored_inclusions.take() {
                let largest = blocks.iter().max_by_key(|b| b.rows).expect("at least one");
                bar.suspend(|| {
                    eprintln!(
                        "mph: warning: step {}: {} near-rigid inclusion block(s) got no sparse \
                         factor (the largest: {} rows, block rows {}..={}: {}); they are left to \
                         the point smoother and the rigid deflation, at more iterations per \
                         step (multigrid.inclusion_blocks, docs/solver.md \"Material contrast \
                         in 3D\")",
                        report.step,
                        blocks.len(),
                        largest.rows,
                        largest.first_row,
                        largest.last_row,
                        largest.reason
                    )
                });
            }
            if report.solve.fallback && sim.solver.fallbacks == 1 {
                bar.suspend(|| {
                    eprintln!(
                        "mph: warning: step {}: the multigrid cycle lost definiteness; solved with \
                         jacobi-cg instead (counted as solver_fallbacks in summary.json)",
                        report.step
                    )
                });
            }
            summary.times.add(&report.times);
            summary.final_energy = report.energies.mechanical();
            summary.dissipated = sim.dissipated_total;
            self.state.total_iterations = summary.total_iterations;
            self.state.unconverged_steps = summary.unconverged_steps;
            let t_out = Instant::now();
            if let Err(e) = self.steps.append(
                &report,
                sim.dissipated_total,
                summary.budget_residual(),
                converged,
            ) {
                stop = Some(Stop::Output(io_err(&out_dir.join("steps.csv"), e)));
                break;
            }
            interrupt::record_steps(report.step);
            if opts.dump_steps.contains(&report.step) {
                sim.ensure_matrix();
                if let Err(e) = dump_system(&sim, out_dir, report.step) {
                    stop = Some(Stop::Output(io_err(out_dir, e)));
                    break;
                }
            }
            // Frame times are multiples of the interval; the slack absorbs round-off in step · Δt.
            if write_frames && report.time >= self.state.next_frame - eps {
                if let Err(e) = self.frames.write(&sim) {
                    stop = Some(Stop::Output(io_err(out_dir, e)));
                    break;
                }
                while self.state.next_frame <= report.time + eps {
                    self.state.next_frame += case.output_interval;
                }
            }
            // After this step's regular outputs, so that a stop keeps the frame cadence.
            match self.guards.check(&sim) {
                Ok(warnings) => {
                    for w in warnings {
                        bar.suspend(|| eprintln!("mph: warning: {w}"));
                    }
                }
                Err(e) => {
                    stop = Some(Stop::Guard(e));
                    break;
                }
            }
            if let (Some(next), Some(dt)) = (next_checkpoint, opts.checkpoint_interval) {
                if report.time >= next - eps {
                    match self.checkpoint(&sim) {
                        Ok(p) => {
                            summary.checkpoint = Some(p);
                            // A restart from here has no multigrid hierarchy yet: build the
                            // next one here too, so both runs stay identical bit for bit.
                            sim.solver.forget_hierarchy();
                        }
                        Err(e) => {
                            stop = Some(Stop::Output(e));
                            break;
                        }
                    }
                    next_checkpoint = Some(dt * ((report.time + eps) / dt).floor() + dt);
                }
            }
            output_seconds += t_out.elapsed().as_secs_f64();
            bar.set_message(progress_message(&report, &summary));
            bar.inc(1);
            if let Some(b) = &mut batch {
                b.after_step(&report, &summary);
            }
            // Not after the last step: that run is complete, whatever arrived.
            if signals && interrupt::requested() && sim.step < n_steps {
                stop = Some(Stop::Interrupted);
                break;
            }
        }
        bar.finish_and_clear();

        // Keep the state to continue from: the last good one after a failed step, the
        // current one after a guard or an interruption, the final one if checkpoints are on.
        let mut failure: Option<MphError> = None;
        match stop {
            None => {
                // With checkpoints on, the final state is one too (to extend the run later).
                let name = format!("checkpoint_{:06}.mphckpt", sim.step);
                let have_final = summary
                    .checkpoint
                    .as_ref()
                    .is_some_and(|p| p.ends_with(&name));
                if opts.checkpoint_interval.is_some() && !have_final {
                    summary.checkpoint = Some(self.checkpoint(&sim)?);
                }
            }
            Some(Stop::Output(e)) => failure = Some(e),
            Some(other) => {
                let (err, restore) = match other {
                    Stop::StepFailed(e) => (Some(e), true),
                    Stop::Guard(e) => (Some(e), false),
                    Stop::Abandoned => (None, true),
                    Stop::Interrupted | Stop::Output(_) => (None, false),
                };
                let abandoned = restore && err.is_none();
                if restore {
                    snapshot.restore(&mut sim);
                }
                if err.is_some() && !self.frames.has_step(sim.step) {
                    if let Err(e) = self.frames.write(&sim) {
                        eprintln!("mph: could not write the last frame: {e}");
                    }
                }
                let frame = self
                    .frames
                    .has_step(sim.step)
                    .then(|| out_dir.join(format!("frames/particles_{:06}.vtu", sim.step)));
                let written = match self.checkpoint(&sim) {
                    Ok(p) => {
                        summary.checkpoint = Some(p.clone());
                        Ok(p)
                    }
                    Err(e) => Err(e),
                };
                failure = Some(match err {
                    Some(e) => {
                        let mut kept: Vec<String> =
                            frame.iter().map(|f| f.display().to_string()).collect();
                        match &written {
                            Ok(p) => kept.push(p.display().to_string()),
                            Err(e) => eprintln!("mph: could not write a checkpoint: {e}"),
                        }
                        MphError::Run(RunError::new(format!(
                            "{}; the state of step {} (t = {:.6e} s) is kept in {}; outputs \
                             up to step {} are in {}",
                            e.message,
                            sim.step,
                            sim.time(),
                            if kept.is_empty() {
                                "no file".to_string()
                            } else {
                                kept.join(" and ")
                            },
                            summary.steps,
                            out_dir.display()
                        )))
                    }
                    None => MphError::Interrupted(interrupted_message(
                        &sim,
                        out_dir,
                        abandoned,
                        &written,
                        summary.checkpoint.as_deref(),
                    )),
                });
            }
        }
        summary.output_seconds = output_seconds;
        summary.checkpoint_seconds = self.checkpoint_seconds;
        summary.frames = self.frames.count();
        summary.wall_seconds = self.wall_start.elapsed().as_secs_f64();
        let status = match &failure {
            None => "completed".to_string(),
            Some(MphError::Interrupted(m)) => format!("interrupted: {m}"),
            Some(e) => format!("failed: {e}"),
        };
        // Quick-look pictures; a failure here only warns (the results above are complete).
        crate::render::after_run(&sim, case, out_dir);
        let summary_path = out_dir.join("summary.json");
        write_atomic(&summary_path, |w| {
            let summary = Summary::new(
                case,
                &sim,
                &summary,
                &self.guards,
                &status,
                self.restarted_from.as_ref(),
            );
            let json = serde_json::to_string_pretty(&summary).map_err(std::io::Error::other)?;
            w.write_all(json.as_bytes())
        })
        .map_err(|e| io_err(&summary_path, e))?;
        if let Some(b) = &batch {
            b.end_line(&status, &summary);
        }
        match failure {
            None => Ok(summary),
            Some(e) => Err(e),
        }
    }
}

/// The one line printed at exit 130: what was kept and how to go on.
fn interrupted_message<const D: usize>(
    sim: &Simulation<D>,
    out_dir: &Path,
    abandoned: bool,
    written: &Result<PathBuf, MphError>,
    newest: Option<&Path>,
) -> String {
    let what = if abandoned {
        format!(
            "the step in progress was abandoned (second interrupt); stopped after step {}",
            sim.step
        )
    } else {
        format!("stopped after step {}", sim.step)
    };
    let rows = format!(
        "steps.csv holds the rows up to step {} in {}",
        sim.step,
        out_dir.display()
    );
    match (written, newest) {
        (Ok(p), _) => format!(
            "{what} (t = {:.6e} s); checkpoint {} written, {rows}; restart with \
             `mph run --restart {}`",
            sim.time(),
            p.display(),
            p.display()
        ),
        (Err(e), Some(p)) => format!(
            "{what} (t = {:.6e} s); the checkpoint could not be written ({e}), {rows}; the \
             newest checkpoint is {}: restart with `mph run --restart {}`",
            sim.time(),
            p.display(),
            p.display()
        ),
        (Err(e), None) => format!(
            "{what} (t = {:.6e} s); the checkpoint could not be written ({e}) and there is no \
             earlier one, {rows}; start again from the case",
            sim.time()
        ),
    }
}
