//! `mph run`: load a case, run it to its end time, write the outputs of interface.md, and
//! report failures with the right exit code while keeping everything already written.

use crate::case::{load_case, Case};
use crate::error::{InputError, MphError, RunError};
use crate::io::atomic::write_atomic;
use crate::io::run_output::{dump_system, Frames, StepsCsv};
use crate::setup::build_simulation;
use crate::simulation::{PhaseTimes, Simulation};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use std::collections::BTreeSet;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Options of `mph run`.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    pub case_path: PathBuf,
    pub out_dir: Option<PathBuf>,
    pub overrides: Vec<String>,
    pub quiet: bool,
    /// Steps whose linear system is written as Matrix Market.
    pub dump_steps: BTreeSet<usize>,
}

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
}

impl RunSummary {
    /// E(t) + dissipated − E(0): zero for an exact energy balance.
    pub fn budget_residual(&self) -> f64 {
        self.final_energy + self.dissipated - self.initial_energy
    }
}

/// Runs `mph run` and returns the summary, or the error to report.
pub fn run(opts: &RunOptions) -> Result<RunSummary, MphError> {
    let file = opts.case_path.display().to_string();
    let case = load_case(&opts.case_path, &opts.overrides)?;
    let out_dir = opts
        .out_dir
        .clone()
        .unwrap_or_else(|| Path::new("out").join(case.display_name(&opts.case_path)));
    match case.dimension {
        2 => run_dim::<2>(&case, &file, &out_dir, opts),
        3 => run_dim::<3>(&case, &file, &out_dir, opts),
        d => {
            Err(InputError::new(file, Some("dimension"), format!("must be 2 or 3, not {d}")).into())
        }
    }
}

fn io_err(what: &Path, e: std::io::Error) -> MphError {
    MphError::Run(RunError::new(format!(
        "could not write {}: {e}",
        what.display()
    )))
}

fn run_dim<const D: usize>(
    case: &Case,
    file: &str,
    out_dir: &Path,
    opts: &RunOptions,
) -> Result<RunSummary, MphError> {
    let wall_start = Instant::now();
    // Build everything before touching the disk: invalid input writes nothing.
    let mut sim: Simulation<D> = build_simulation(case, file)?;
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
    })?;

    let n_steps = (case.end_time / case.time_step).round() as usize;
    let steps_path = out_dir.join("steps.csv");
    let mut steps = StepsCsv::create(&steps_path).map_err(|e| io_err(&steps_path, e))?;
    let mut frames = Frames::new(out_dir).map_err(|e| io_err(out_dir, e))?;
    let mut output_seconds = 0.0;
    let write_frames = case.output_interval > 0.0;
    let mut next_frame = 0.0;
    if write_frames {
        let t = Instant::now();
        frames.write(&sim).map_err(|e| io_err(out_dir, e))?;
        output_seconds += t.elapsed().as_secs_f64();
        next_frame += case.output_interval;
    }

    let e0 = sim.energies().mechanical();
    let n_fluid = sim.fluid.rows();
    let mut summary = RunSummary {
        out_dir: out_dir.to_path_buf(),
        n_fluid,
        n_wall: sim.particles.len() - n_fluid,
        initial_energy: e0,
        final_energy: e0,
        ..Default::default()
    };

    let bar = progress_bar(n_steps as u64, opts.quiet);
    let mut failure: Option<MphError> = None;
    for _ in 0..n_steps {
        let report = match sim.step() {
            Ok(r) => r,
            Err(e) => {
                // A requested dump of the failing step is the system the user needs to see.
                let failing = sim.step + 1;
                if opts.dump_steps.contains(&failing) {
                    if let Err(io) = dump_system(&sim, out_dir, failing) {
                        eprintln!("mph: could not dump the failing system: {io}");
                    }
                }
                failure = Some(MphError::Run(e));
                break;
            }
        };
        summary.steps = report.step;
        summary.final_time = report.time;
        summary.total_iterations += report.solve.iterations;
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
        let t_out = Instant::now();
        if let Err(e) = steps.append(&report, sim.dissipated_total, summary.budget_residual()) {
            failure = Some(io_err(&steps_path, e));
            break;
        }
        if opts.dump_steps.contains(&report.step) {
            if let Err(e) = dump_system(&sim, out_dir, report.step) {
                failure = Some(io_err(out_dir, e));
                break;
            }
        }
        // Frame times are multiples of the interval; the slack absorbs round-off in step · Δt.
        if write_frames && report.time >= next_frame - 1e-9 * case.time_step {
            if let Err(e) = frames.write(&sim) {
                failure = Some(io_err(out_dir, e));
                break;
            }
            while next_frame <= report.time + 1e-9 * case.time_step {
                next_frame += case.output_interval;
            }
        }
        output_seconds += t_out.elapsed().as_secs_f64();
        bar.set_message(progress_message(&report, &summary));
        bar.inc(1);
    }
    bar.finish_and_clear();
    summary.output_seconds = output_seconds;
    summary.frames = frames.count();
    summary.wall_seconds = wall_start.elapsed().as_secs_f64();
    let status = match &failure {
        None => "completed".to_string(),
        Some(e) => format!("failed: {e}"),
    };
    let summary_path = out_dir.join("summary.json");
    write_atomic(&summary_path, |w| {
        w.write_all(summary_json(case, &sim, &summary, &status).as_bytes())
    })
    .map_err(|e| io_err(&summary_path, e))?;
    match failure {
        None => Ok(summary),
        Some(MphError::Run(e)) => Err(MphError::Run(RunError::new(format!(
            "{}; outputs up to step {} are in {}",
            e.message,
            summary.steps,
            out_dir.display()
        )))),
        Some(e) => Err(e),
    }
}

/// Simulated time, this step's iterations, and the run's cost so far per particle and step
/// with the share of each phase (the same timers as summary.json).
fn progress_message(report: &crate::simulation::StepReport, s: &RunSummary) -> String {
    let t = &s.times;
    let total = t.total().max(1e-300);
    let pct = |x: f64| 100.0 * x / total;
    format!(
        "t = {:.4} s, {} it, {:.1} µs/particle/step (neighbours {:.0} %, assembly {:.0} %, setup {:.0} %, solve {:.0} %)",
        report.time,
        report.solve.iterations,
        total * 1e6 / (s.steps.max(1) * s.n_fluid.max(1)) as f64,
        pct(t.neighbors),
        pct(t.assembly + t.strain),
        pct(t.setup),
        pct(t.solve)
    )
}

fn progress_bar(len: u64, quiet: bool) -> ProgressBar {
    if quiet || !std::io::stderr().is_terminal() {
        return ProgressBar::hidden();
    }
    let bar = ProgressBar::with_draw_target(Some(len), ProgressDrawTarget::stderr());
    if let Ok(style) =
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {msg}  {per_sec}  ETA {eta}")
    {
        bar.set_style(style);
    }
    bar
}

fn summary_json<const D: usize>(
    case: &Case,
    sim: &Simulation<D>,
    s: &RunSummary,
    status: &str,
) -> String {
    let t = &s.times;
    let peak_rss = crate::scaling::peak_rss_mb();
    let v = serde_json::json!({
        "status": status,
        "case": case.name,
        "dimension": D,
        "spacing": case.spacing,
        "time_step": case.time_step,
        "solver": case.solver.method,
        "tolerance": case.solver.tolerance,
        "n_fluid": s.n_fluid,
        "n_wall": s.n_wall,
        "n_particles": s.n_fluid + s.n_wall,
        "unknowns": s.n_fluid * D,
        "matrix_blocks": sim.assembly.matrix.block_count(),
        "steps": s.steps,
        "final_time": s.final_time,
        "total_iterations": s.total_iterations,
        "solver_fallbacks": sim.solver.fallbacks,
        "mean_iterations": if s.steps > 0 { s.total_iterations as f64 / s.steps as f64 } else { 0.0 },
        "frames": s.frames,
        "wall_seconds": s.wall_seconds,
        "peak_rss_mb": peak_rss,
        "bytes_per_fluid_particle": peak_rss * 1024.0 * 1024.0 / s.n_fluid.max(1) as f64,
        "microseconds_per_fluid_particle_step":
            if s.steps > 0 { s.times.total() * 1e6 / (s.steps * s.n_fluid.max(1)) as f64 } else { 0.0 },
        "phase_seconds": {
            "neighbors": t.neighbors,
            "strain": t.strain,
            "assembly": t.assembly,
            "preconditioner_setup": t.setup,
            "solve": t.solve,
            "post": t.post,
            "output": s.output_seconds,
        },
        "energy": {
            "initial_mechanical": s.initial_energy,
            "final_mechanical": s.final_energy,
            "dissipated": s.dissipated,
            "budget_residual": s.budget_residual(),
            "budget_residual_relative_to_dissipated":
                if s.dissipated > 0.0 { s.budget_residual() / s.dissipated } else { 0.0 },
        },
    });
    serde_json::to_string_pretty(&v).unwrap_or_else(|e| format!("{{\"error\": \"{e}\"}}"))
}
