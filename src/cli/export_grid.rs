//! `mph export-grid`: a particle state in the authors' `.grid` layout (see
//! [`crate::io::mph_implicit`]), from a case at t = 0 or from a frame of a run's output.

use crate::case::{load_case, resolve_coords, Case};
use crate::error::{InputError, MphError, RunError};
use crate::io::mph_implicit::{grid_type, write_grid, Grid, GridParticle};
use crate::io::run_output::frame_files;
use crate::io::vtk::read_vtu;
use crate::particles::Kind;
use crate::setup::build_simulation;
use crate::vecd;
use std::path::{Path, PathBuf};

/// Options of `mph export-grid`.
#[derive(Debug, Clone, Default)]
pub struct ExportOptions {
    /// A case file (the state at t = 0) or a run's output directory (a frame of it).
    pub input: PathBuf,
    /// With a run directory: the step of the frame (default: the last frame).
    pub frame: Option<usize>,
    /// With a case file: `--set` overrides.
    pub overrides: Vec<String>,
    /// Without a `[domain]` in the case: the bounds are the particles' bounding box grown by
    /// this much (m) on every side; default 4 h_v, so nothing interacts across the periodic
    /// boundaries that the `.grid` format implies.
    pub margin: Option<f64>,
    pub out: PathBuf,
}

fn input_error(file: &str, message: String) -> MphError {
    MphError::Input(InputError::new(file, None, message))
}

/// Particles (type, position, velocity) in creation (id) order, and the time.
fn state_of_case<const D: usize>(case: &Case, file: &str) -> Result<Vec<GridParticle>, MphError> {
    let sim = build_simulation::<D>(case, file)?;
    let p = &sim.particles;
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_by_key(|&i| p.id[i]);
    Ok(order
        .into_iter()
        .map(|i| {
            let name = &sim.model.materials[p.material[i] as usize].name;
            GridParticle {
                kind: grid_type(name, p.kind[i] == Kind::Fluid),
                x: vecd::to3(&p.x[i]),
                v: vecd::to3(&p.u[i]),
            }
        })
        .collect())
}

fn state_of_frame(case: &Case, path: &Path) -> Result<Vec<GridParticle>, MphError> {
    let file = path.display().to_string();
    let data =
        read_vtu(path).map_err(|e| input_error(&file, format!("cannot read the frame: {e}")))?;
    let get = |name: &str, comps: usize| -> Result<&[f64], MphError> {
        match data.array(name) {
            Some((v, c)) if c == comps => Ok(v),
            _ => Err(input_error(
                &file,
                format!("the frame has no {comps}-component point array `{name}`"),
            )),
        }
    };
    let (velocity, kind, material, id) = (
        get("velocity", 3)?,
        get("type", 1)?,
        get("material", 1)?,
        get("id", 1)?,
    );
    let mut order: Vec<usize> = (0..data.points.len()).collect();
    order.sort_by(|&a, &b| id[a].total_cmp(&id[b]));
    order
        .into_iter()
        .map(|i| {
            let name = case
                .materials
                .get(material[i] as usize)
                .map(|m| m.name.as_str())
                .ok_or_else(|| {
                    input_error(
                        &file,
                        format!(
                            "point {i} has material {} but the case has {}",
                            material[i],
                            case.materials.len()
                        ),
                    )
                })?;
            Ok(GridParticle {
                kind: grid_type(name, kind[i] == 0.0),
                x: data.points[i],
                v: [velocity[3 * i], velocity[3 * i + 1], velocity[3 * i + 2]],
            })
        })
        .collect()
}

/// Writes the `.grid` file; returns it.
pub fn export_grid(opts: &ExportOptions) -> Result<Grid, MphError> {
    let (case, particles, time) = if opts.input.is_dir() {
        let case_path = opts.input.join("case.toml");
        let case = load_case(&case_path, &[])?;
        let all = frame_files(&opts.input);
        let (step, path) = match opts.frame {
            Some(s) => all.iter().find(|(k, _)| *k == s).cloned().ok_or_else(|| {
                input_error(
                    &opts.input.display().to_string(),
                    format!(
                        "no frame of step {s} in frames/ (have {:?})",
                        all.iter().map(|f| f.0).collect::<Vec<_>>()
                    ),
                )
            })?,
            None => all.last().cloned().ok_or_else(|| {
                input_error(
                    &opts.input.display().to_string(),
                    "no frames/particles_<step>.vtu: run with output_interval > 0".into(),
                )
            })?,
        };
        let particles = state_of_frame(&case, &path)?;
        let time = step as f64 * case.time_step;
        (case, particles, time)
    } else {
        let file = opts.input.display().to_string();
        let case = load_case(&opts.input, &opts.overrides)?;
        let particles = match case.dimension {
            2 => state_of_case::<2>(&case, &file)?,
            _ => state_of_case::<3>(&case, &file)?,
        };
        (case, particles, 0.0)
    };
    let dim = case.dimension;
    let mut bounds = [[0.0; 2]; 3];
    match &case.domain {
        Some(d) => {
            let t = case.wall_thickness();
            let lo = resolve_coords(&d.min, t).map_err(|m| input_error("case", m))?;
            let hi = resolve_coords(&d.max, t).map_err(|m| input_error("case", m))?;
            for k in 0..dim {
                bounds[k] = [lo[k], hi[k]];
            }
        }
        None => {
            let margin = opts
                .margin
                .unwrap_or(4.0 * case.viscosity_radius_ratio * case.spacing);
            for k in 0..dim {
                let lo = particles
                    .iter()
                    .map(|p| p.x[k])
                    .fold(f64::INFINITY, f64::min);
                let hi = particles
                    .iter()
                    .map(|p| p.x[k])
                    .fold(f64::NEG_INFINITY, f64::max);
                bounds[k] = [lo - margin, hi + margin];
            }
        }
    }
    // A 2D state is one layer at z = 0. The reference 2D code still divides its z-range into
    // cells, so a zero width gives it NaN: give the layer one spacing, centred on z = 0.
    for b in bounds.iter_mut().skip(dim) {
        *b = [-0.5 * case.spacing, 0.5 * case.spacing];
    }
    let grid = Grid {
        start_time: time,
        spacing: case.spacing,
        bounds,
        particles,
    };
    write_grid(&opts.out, &grid).map_err(|e| {
        MphError::Run(RunError::new(format!(
            "could not write {}: {e}",
            opts.out.display()
        )))
    })?;
    Ok(grid)
}

// The command line of `mph export-grid`.

#[derive(clap::Args)]
pub struct Args {
    /// A case file, or a run's output directory (with case.toml and frames/).
    input: PathBuf,
    /// The .grid file to write.
    #[arg(long)]
    out: PathBuf,
    /// With a run directory: the step of the frame (default: the last).
    #[arg(long)]
    frame: Option<usize>,
    /// With a case file: override a case key.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Without a [domain]: grow the bounding box by this much (m) for the periodic
    /// bounds (default 4 h_v).
    #[arg(long)]
    margin: Option<f64>,
}

pub fn main(args: Args) -> std::process::ExitCode {
    let opts = ExportOptions {
        input: args.input,
        frame: args.frame,
        overrides: args.set,
        margin: args.margin,
        out: args.out.clone(),
    };
    match export_grid(&opts) {
        Ok(g) => {
            println!(
                "mph: wrote {} ({} particles, t = {})",
                args.out.display(),
                g.particles.len(),
                g.start_time
            );
            std::process::ExitCode::SUCCESS
        }
        Err(e) => super::report(&e),
    }
}
