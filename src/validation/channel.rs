//! Plane Poiseuille and Couette flow between particle walls, periodic along x
//! (`cases/validation/poiseuille_2d.toml`, `couette_2d.toml`): start-up and steady profiles
//! against the analytic series, at a given number of particles across the channel.

use super::analytic::{couette, lattice_viscosity_factor, poiseuille};
use super::measure::{l2_relative, layer_profile};
use crate::case::{parse_case, Case};
use crate::error::MphError;
use crate::setup::build_simulation;
use crate::simulation::Simulation;

pub const POISEUILLE_FILE: &str = "cases/validation/poiseuille_2d.toml";
pub const POISEUILLE_CASE: &str = include_str!("../../cases/validation/poiseuille_2d.toml");
pub const COUETTE_FILE: &str = "cases/validation/couette_2d.toml";
pub const COUETTE_CASE: &str = include_str!("../../cases/validation/couette_2d.toml");

/// Channel height H (m) of both case files: the walls' effective surfaces are y = 0 and
/// y = H, half a spacing beyond the outermost fluid layers (where the lattice of wall
/// particles would continue it).
pub const CHANNEL_HEIGHT: f64 = 0.01;

/// Times (s) at which start-up profiles are compared; the run's end time is added.
pub const SNAPSHOT_TIMES: [f64; 4] = [5e-4, 1e-3, 2e-3, 4e-3];

/// The last stretch of the run (s) over which [`ChannelResult::steady_change`] measures
/// whether the final profile is still changing.
pub const STEADY_WINDOW: f64 = 1e-3;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ChannelFlow {
    Poiseuille,
    Couette,
}

impl ChannelFlow {
    pub fn name(self) -> &'static str {
        match self {
            Self::Poiseuille => "poiseuille",
            Self::Couette => "couette",
        }
    }

    fn case(self) -> (&'static str, &'static str) {
        match self {
            Self::Poiseuille => (POISEUILLE_CASE, POISEUILLE_FILE),
            Self::Couette => (COUETTE_CASE, COUETTE_FILE),
        }
    }
}

/// A profile at one time: layer mean u_x against the analytic solution with ν and with the
/// lattice-corrected ν_eff = c ν (c = [`lattice_viscosity_factor`]).
#[derive(Debug, Clone)]
pub struct Snapshot {
    pub time: f64,
    /// (y, mean u_x of the layer, analytic u_x, analytic with ν_eff) per fluid layer.
    pub profile: Vec<(f64, f64, f64, f64)>,
    /// ‖u − u_analytic‖₂ / ‖u_analytic‖₂ over the layers.
    pub error: f64,
    /// The same against the analytic solution with ν_eff.
    pub error_effective: f64,
}

#[derive(Debug, Clone)]
pub struct ChannelResult {
    pub flow: ChannelFlow,
    pub across: usize,
    pub spacing: f64,
    pub nu: f64,
    /// c of ν_eff = c ν.
    pub lattice_factor: f64,
    /// Snapshots at [`SNAPSHOT_TIMES`] and the end time (last).
    pub snapshots: Vec<Snapshot>,
    /// Largest |u_y| of any fluid particle at the end, relative to the largest u_x.
    pub cross_flow: f64,
    /// ‖u(T) − u(T − STEADY_WINDOW)‖₂ / ‖u(T)‖₂ of the layer means at the end time T: how
    /// far the final profile still is from the discrete steady state.
    pub steady_change: f64,
}

impl ChannelResult {
    pub fn steady(&self) -> &Snapshot {
        self.snapshots.last().expect("at least the final snapshot")
    }
}

/// A channel case file (`text`, named `file`) at `across` fluid layers between the walls
/// (spacing H / across), with `overrides` (`--set` syntax), and its simulation.
pub fn channel_at(
    text: &str,
    file: &str,
    across: usize,
    overrides: &[String],
) -> Result<(Case, Simulation<2>), MphError> {
    let spacing = CHANNEL_HEIGHT / across as f64;
    let mut all = vec![format!("spacing={spacing:e}")];
    all.extend_from_slice(overrides);
    let case = parse_case(text, file, &all)?;
    let sim = build_simulation::<2>(&case, file)?;
    Ok((case, sim))
}

/// Runs `flow` with `across` fluid layers between the walls (spacing H / across), to the
/// case's end time, plus any `overrides` (`--set` syntax).
pub fn run_channel(
    flow: ChannelFlow,
    across: usize,
    overrides: &[String],
) -> Result<ChannelResult, MphError> {
    let (text, file) = flow.case();
    let (case, mut sim) = channel_at(text, file, across, overrides)?;
    let spacing = case.spacing;
    let mat = &case.materials[0];
    let nu = mat.newtonian_viscosity() / mat.density;
    let factor = lattice_viscosity_factor(2, case.viscosity_radius_ratio);
    let g = case.gravity[0];
    let wall_speed = case
        .blocks
        .iter()
        .filter_map(|b| b.velocity.as_ref())
        .map(|v| v[0])
        .fold(0.0, f64::max);
    let reference = |y: f64, t: f64, nu: f64| match flow {
        ChannelFlow::Poiseuille => poiseuille(y, t, CHANNEL_HEIGHT, g, nu),
        ChannelFlow::Couette => couette(y, t, CHANNEL_HEIGHT, wall_speed, nu),
    };
    let dt = case.time_step;
    let total = (case.end_time / dt).round() as usize;
    let mut marks: Vec<usize> = SNAPSHOT_TIMES
        .iter()
        .map(|t| (t / dt).round() as usize)
        .filter(|&s| s > 0 && s < total)
        .collect();
    marks.push(total);
    let window = (STEADY_WINDOW / dt).round() as usize;
    let mut before_end: Vec<f64> = Vec::new();
    let mut snapshots = Vec::new();
    for &mark in &marks {
        if mark == total {
            while sim.step + window < total {
                sim.step()?;
            }
            before_end = layer_profile(&sim, 1, 0, 0.0)
                .into_iter()
                .map(|p| p.1)
                .collect();
        }
        while sim.step < mark {
            sim.step()?;
        }
        let t = sim.time();
        let profile: Vec<(f64, f64, f64, f64)> = layer_profile(&sim, 1, 0, 0.0)
            .into_iter()
            .map(|(y, u, _)| (y, u, reference(y, t, nu), reference(y, t, factor * nu)))
            .collect();
        snapshots.push(Snapshot {
            time: t,
            error: l2_relative(profile.iter().map(|p| (p.1, p.2))),
            error_effective: l2_relative(profile.iter().map(|p| (p.1, p.3))),
            profile,
        });
    }
    let last = snapshots.last().expect("the final snapshot");
    // Layers are the same before and after (the flow is along x; layers slide < 0.1 l).
    let steady_change = if before_end.len() == last.profile.len() {
        l2_relative(last.profile.iter().zip(&before_end).map(|(p, b)| (*b, p.1)))
    } else {
        f64::NAN
    };
    let p = &sim.particles;
    let (mut uy, mut ux) = (0.0f64, 0.0f64);
    for i in (0..p.len()).filter(|&i| p.kind[i] == crate::particles::Kind::Fluid) {
        uy = uy.max(p.u[i][1].abs());
        ux = ux.max(p.u[i][0].abs());
    }
    Ok(ChannelResult {
        flow,
        across,
        spacing,
        nu,
        lattice_factor: factor,
        snapshots,
        cross_flow: uy / ux,
        steady_change,
    })
}
