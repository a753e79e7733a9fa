//! `mph scaling`: the paper's Fig. 3 study. For each spacing (Δt/l kept as in the case) the
//! case runs to the requested time with its own solver; the linear system of the step that
//! reaches that time is then solved by every listed solver from the same initial guess.

use crate::case::{load_case, Case};
use crate::error::{InputError, MphError, RunError};
use crate::io::scaling_csv::write_csv;
// The rows are the library's too: `run_scaling` returns them.
pub use crate::io::scaling_csv::{read_csv, ScalingRow, SCALING_HEADER};
use crate::setup::build_simulation;
use crate::simulation::Simulation;
use crate::solver::{multigrid_params, LinearSolver, Method};
use crate::sysinfo::peak_rss_mb;
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Clone, Default)]
pub struct ScalingOptions {
    pub case_path: PathBuf,
    pub spacings: Vec<f64>,
    pub solvers: Vec<String>,
    /// Simulated time of the compared system; None = the case's end time; 0 = first step.
    pub at_time: Option<f64>,
    pub out_dir: PathBuf,
    pub overrides: Vec<String>,
    pub quiet: bool,
    /// Also write each compared system as `DIR/system_l<spacing>/` (Matrix Market, like
    /// `--dump-system`), for `mph solve-system`.
    pub dump_systems: bool,
}

pub fn run_scaling(opts: &ScalingOptions) -> Result<Vec<ScalingRow>, MphError> {
    let file = opts.case_path.display().to_string();
    let base = load_case(&opts.case_path, &opts.overrides)?;
    let methods = Method::parse_list(&opts.solvers)?;
    if opts.spacings.is_empty() || opts.spacings.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
        return Err(
            InputError::new("--spacings", None, "give positive spacings, e.g. 1e-3,5e-4").into(),
        );
    }
    if base.dimension == 3 && methods.contains(&Method::PatchMgcg) {
        return Err(InputError::new(
            "--solvers",
            None,
            "patch-mgcg is available in 2D only (3D vertex patches hold ~1,000 unknowns)",
        )
        .into());
    }
    let dt_per_l = base.time_step / base.spacing;
    let at_time = opts.at_time.unwrap_or(base.end_time);
    std::fs::create_dir_all(&opts.out_dir).map_err(|e| {
        InputError::new(
            file.clone(),
            None,
            format!(
                "cannot create output directory {}: {e}",
                opts.out_dir.display()
            ),
        )
    })?;
    let mut rows = Vec::new();
    for &l in &opts.spacings {
        let mut over = opts.overrides.clone();
        over.push(format!("spacing={l:e}"));
        over.push(format!("time_step={:e}", l * dt_per_l));
        over.push("output_interval=0".into());
        let case = load_case(&opts.case_path, &over)?;
        let new_rows = match case.dimension {
            2 => study_spacing::<2>(&case, &file, at_time, &methods, opts)?,
            _ => study_spacing::<3>(&case, &file, at_time, &methods, opts)?,
        };
        rows.extend(new_rows);
        write_csv(&opts.out_dir.join("scaling.csv"), &rows)
            .map_err(|e| RunError::new(format!("writing scaling.csv: {e}")))?;
    }
    let title = format!(
        "{}D, t = {at_time} s: CG iterations to |r|/|b| < {:e}",
        base.dimension, base.solver.tolerance
    );
    let series = super::plot_scaling::scaling_series(&[(String::new(), rows.clone())]);
    if let Err(e) = crate::plot::scaling_plot(&opts.out_dir.join("scaling.png"), &series, &title) {
        eprintln!("mph: warning: scaling.png not written: {e}");
    }
    Ok(rows)
}

fn study_spacing<const D: usize>(
    case: &Case,
    file: &str,
    at_time: f64,
    methods: &[Method],
    opts: &ScalingOptions,
) -> Result<Vec<ScalingRow>, MphError> {
    let quiet = opts.quiet;
    let mut sim: Simulation<D> = build_simulation(case, file)?;
    let target_step = ((at_time / case.time_step).round() as usize).max(1);
    let start = Instant::now();
    while sim.step + 1 < target_step {
        let r = sim.step()?;
        if !quiet && (r.step % 50 == 0) {
            eprintln!(
                "  l = {:e}: step {}/{} ({} it, {:.0} s)",
                case.spacing,
                r.step,
                target_step,
                r.solve.iterations,
                start.elapsed().as_secs_f64()
            );
        }
    }
    sim.prepare_step()?;
    sim.ensure_matrix();
    let mut solution: Option<Vec<f64>> = None;
    let cells = sim.row_cells();
    let (a, b) = sim.system();
    let mut rows = Vec::new();
    for &m in methods {
        let mut solver =
            LinearSolver::new(m, sim.solver.params, multigrid_params(m, &case.multigrid));
        let mut x = sim.last_x0.clone();
        let ids: Vec<u32> = (0..a.n as u32).collect();
        let res = solver.solve(a, &cells, &ids, b, &mut x);
        let (iterations, rel_residual, setup, solve, converged) = match res {
            Ok(r) => {
                solution.get_or_insert_with(|| x.clone());
                (
                    r.iterations,
                    r.rel_residual,
                    r.setup_seconds,
                    r.solve_seconds,
                    true,
                )
            }
            Err(crate::linalg::CgError::NotConverged {
                iterations,
                rel_residual,
            }) => (iterations, rel_residual, f64::NAN, f64::NAN, false),
            Err(e) => {
                eprintln!("mph: {} failed at l = {:e}: {e}", m.name(), case.spacing);
                (0, f64::NAN, f64::NAN, f64::NAN, false)
            }
        };
        let row = ScalingRow {
            spacing: case.spacing,
            n_fluid: sim.fluid.rows(),
            unknowns: sim.fluid.rows() * D,
            solver: m.name().to_string(),
            iterations,
            rel_residual,
            setup_seconds: setup,
            solve_seconds: solve,
            peak_rss_mb: peak_rss_mb(),
            step: target_step,
            converged,
        };
        if !quiet {
            eprintln!(
                "l = {:e}  n_fluid = {}  {:>14}: {:>5} iterations, residual {:.2e}, setup {:.3} s, solve {:.3} s",
                row.spacing, row.n_fluid, row.solver, row.iterations, row.rel_residual, setup, solve
            );
        }
        if !quiet {
            if let Some(h) = &solver.last_hierarchy {
                eprintln!("{h}");
            }
        }
        rows.push(row);
    }
    if opts.dump_systems {
        let dir = opts.out_dir.join(format!("system_l{:e}", case.spacing));
        // x.mtx: the first converged solution (the initial guess if none converged).
        let x = solution.as_deref().unwrap_or(&sim.last_x0);
        crate::io::run_output::dump_system_to(&sim, &dir, target_step, x)
            .map_err(|e| RunError::new(format!("writing {}: {e}", dir.display())))?;
    }
    Ok(rows)
}

// The command line of `mph scaling`.

#[derive(clap::Args)]
pub struct Args {
    case: PathBuf,
    /// Particle spacings (m), comma-separated; Δt/l is kept as in the case.
    #[arg(long, value_delimiter = ',', required = true)]
    spacings: Vec<f64>,
    /// Solvers to compare, comma-separated.
    #[arg(
        long,
        value_delimiter = ',',
        default_value = "cg,jacobi-cg,mgcg,sa-cheb-mgcg"
    )]
    solvers: Vec<String>,
    /// Simulated time of the compared system (default: the case's end time; 0: first step).
    #[arg(long)]
    at_time: Option<f64>,
    /// Output directory (default: out/scaling).
    #[arg(long, default_value = "out/scaling")]
    out: PathBuf,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    #[arg(long)]
    quiet: bool,
    /// Also write each compared system (Matrix Market) for `mph solve-system`.
    #[arg(long)]
    dump_systems: bool,
}

pub fn main(args: Args) -> std::process::ExitCode {
    let opts = ScalingOptions {
        dump_systems: args.dump_systems,
        case_path: args.case,
        spacings: args.spacings,
        solvers: args.solvers,
        at_time: args.at_time,
        out_dir: args.out.clone(),
        overrides: args.set,
        quiet: args.quiet,
    };
    match run_scaling(&opts) {
        Ok(rows) => {
            if !args.quiet {
                println!("{SCALING_HEADER}");
                for r in &rows {
                    println!("{}", r.csv_line());
                }
                println!(
                    "mph: wrote {}/scaling.csv and scaling.png",
                    args.out.display()
                );
            }
            std::process::ExitCode::SUCCESS
        }
        Err(e) => super::report(&e),
    }
}
