//! The dam break of docs/method.md §7 as a validation case: energy budget, resolution convergence
//! of the front x_front(t) and column height h(t), and the late-time viscous gravity current
//! against Huppert's (1982) similarity solution.

use super::analytic::{huppert_front, huppert_scale};
use super::measure::loglog_slope;
use crate::case::parse_case;
use crate::error::MphError;
use crate::particles::Kind;
use crate::setup::build_simulation;
use crate::simulation::Simulation;

pub const DAM_BREAK_2D_FILE: &str = "cases/dam_break_2d.toml";
pub const DAM_BREAK_2D_CASE: &str = include_str!("../../cases/dam_break_2d.toml");
pub const DAM_BREAK_3D_FILE: &str = "cases/dam_break_3d.toml";
pub const DAM_BREAK_3D_CASE: &str = include_str!("../../cases/dam_break_3d.toml");
pub const GRAVITY_CURRENT_FILE: &str = "cases/validation/gravity_current_2d.toml";
pub const GRAVITY_CURRENT_CASE: &str =
    include_str!("../../cases/validation/gravity_current_2d.toml");

/// The column height is measured over fluid particles this close to the left wall (m).
pub const HEIGHT_STRIP: f64 = 2e-3;

/// One sample of a dam-break run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sample {
    pub time: f64,
    /// Largest x of a fluid particle centre plus l/2: the front of the fluid volume (m).
    pub front: f64,
    /// Largest y (2D; z in 3D) of a fluid centre within [`HEIGHT_STRIP`] of the wall, + l/2.
    pub height: f64,
    /// Mechanical energy E (J, J/m in 2D).
    pub energy: f64,
    /// Cumulative dissipation of the Rayleigh function (J, J/m).
    pub dissipated: f64,
}

#[derive(Debug, Clone)]
pub struct DamBreakRun {
    pub dim: usize,
    pub spacing: f64,
    pub fluid: usize,
    pub samples: Vec<Sample>,
    /// Area (2D, m²) or volume (3D, m³) of the fluid, N l^d.
    pub fluid_measure: f64,
    pub nu: f64,
    pub gravity: f64,
}

impl DamBreakRun {
    pub fn initial_energy(&self) -> f64 {
        self.samples[0].energy
    }

    /// E(t) + dissipated(t) − E(0) at each sample: zero for an exact budget; its negative is
    /// the numerical (time-discretisation) dissipation beyond the Rayleigh function's.
    pub fn residual(&self, s: &Sample) -> f64 {
        s.energy + s.dissipated - self.initial_energy()
    }
}

fn sample<const D: usize>(sim: &Simulation<D>) -> Sample {
    let l = sim.model.spacing;
    let p = &sim.particles;
    let up = D - 1;
    let mut height = f64::NEG_INFINITY;
    for i in (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid) {
        if p.x[i][0] < HEIGHT_STRIP {
            height = height.max(p.x[i][up]);
        }
    }
    Sample {
        time: sim.time(),
        front: sim.front_x() + 0.5 * l,
        height: height + 0.5 * l,
        energy: sim.energies().mechanical(),
        dissipated: sim.dissipated_total,
    }
}

/// Runs a dam-break case text of dimension D with `overrides` to its end time, sampling every
/// `every` steps (and at the end).
pub fn run_dam_break<const D: usize>(
    text: &str,
    file: &str,
    overrides: &[String],
    every: usize,
) -> Result<DamBreakRun, MphError> {
    let case = parse_case(text, file, overrides)?;
    let mut sim = build_simulation::<D>(&case, file)?;
    let steps = (case.end_time / case.time_step).round() as usize;
    let mut samples = vec![sample(&sim)];
    for s in 1..=steps {
        sim.step()?;
        if s % every.max(1) == 0 || s == steps {
            samples.push(sample(&sim));
        }
    }
    let mat = &case.materials[0];
    let fluid = sim.particles.fluid_count();
    Ok(DamBreakRun {
        dim: D,
        spacing: case.spacing,
        fluid,
        samples,
        fluid_measure: fluid as f64 * sim.model.volume,
        nu: mat.newtonian_viscosity() / mat.density,
        gravity: crate::vecd::norm(&sim.model.gravity),
    })
}

/// The 2D benchmark at spacing l (Δt = l s/m as Table 1) to `end_time`.
pub fn run_dam_break_2d(spacing: f64, end_time: f64) -> Result<DamBreakRun, MphError> {
    let every = ((0.005 / spacing).round() as usize).max(1);
    run_dam_break::<2>(
        DAM_BREAK_2D_CASE,
        DAM_BREAK_2D_FILE,
        &[
            format!("spacing={spacing:e}"),
            format!("time_step={spacing:e}"),
            format!("end_time={end_time:e}"),
        ],
        every,
    )
}

/// Linear interpolation of a sampled quantity at time t.
pub fn interpolate(samples: &[Sample], t: f64, f: impl Fn(&Sample) -> f64) -> f64 {
    match samples.iter().position(|s| s.time >= t) {
        Some(0) => f(&samples[0]),
        Some(k) => {
            let (a, b) = (&samples[k - 1], &samples[k]);
            let w = (t - a.time) / (b.time - a.time);
            (1.0 - w) * f(a) + w * f(b)
        }
        None => f(samples.last().expect("samples")),
    }
}

/// max over t ∈ [0, end] of |q_a(t) − q_b(t)| for front and height, sampled at the times of
/// the coarser run `a`.
pub fn max_difference(a: &DamBreakRun, b: &DamBreakRun) -> (f64, f64) {
    let (mut front, mut height) = (0.0f64, 0.0f64);
    for s in &a.samples {
        front = front.max((s.front - interpolate(&b.samples, s.time, |q| q.front)).abs());
        height = height.max((s.height - interpolate(&b.samples, s.time, |q| q.height)).abs());
    }
    (front, height)
}

/// The late-time fit of a gravity-current run against Huppert's solution.
#[derive(Debug, Clone, Copy)]
pub struct HuppertFit {
    /// Latest time reached (s).
    pub time: f64,
    /// Least-squares slope of log x_front against log t over [time/2, time].
    pub slope: f64,
    /// x_front(time) / (g A³ t / 3ν)^{1/5}; Huppert: 1.411.
    pub prefactor: f64,
    /// Huppert's x_N at the latest time (m), and ours.
    pub huppert_front: f64,
    pub front: f64,
}

pub fn huppert_fit(run: &DamBreakRun) -> HuppertFit {
    let last = run.samples.last().expect("samples");
    let t = last.time;
    let pts: Vec<(f64, f64)> = run
        .samples
        .iter()
        .filter(|s| s.time >= 0.5 * t)
        .map(|s| (s.time, s.front))
        .collect();
    let area = run.fluid_measure;
    HuppertFit {
        time: t,
        slope: loglog_slope(&pts),
        prefactor: last.front / huppert_scale(t, run.gravity, area, run.nu),
        huppert_front: huppert_front(t, run.gravity, area, run.nu),
        front: last.front,
    }
}
