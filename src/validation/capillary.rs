//! Capillary relaxation (`cases/validation/capillary_square_2d.toml`): a 2D viscous square
//! without gravity or walls relaxes under surface tension to a disc of equal area. Measured:
//! the decay of its 4-fold shape moment against the Stokes-limit rate γ₄ = 2σ/(μR), the
//! Laplace pressure in the settled disc's core against σ/R, the surface energy released
//! against the energy dissipated, and the final surface energy against the circle's 2πRσ.

use super::measure::linear_slope;
use crate::case::parse_case;
use crate::error::MphError;
use crate::particles::Kind;
use crate::setup::build_simulation;

pub const CAPILLARY_FILE: &str = "cases/validation/capillary_square_2d.toml";
pub const CAPILLARY_CASE: &str = include_str!("../../cases/validation/capillary_square_2d.toml");

/// The window of the decay fit: the 4-fold moment between these fractions of its initial
/// value (below the upper bound the shape is a small perturbation of a circle; above the
/// lower one it stands clear of the lattice's own 4-fold residue).
pub const FIT_WINDOW: (f64, f64) = (0.02, 0.3);

#[derive(Debug, Clone)]
pub struct CapillaryResult {
    pub spacing: f64,
    /// The equal-area radius R = l √(n/π) of the n fluid particles (m).
    pub radius: f64,
    /// σ (N/m).
    pub sigma: f64,
    /// σ/R (Pa).
    pub laplace: f64,
    /// Mean Ψ of the particles within R − 2 h_a of the centre at the end (Pa).
    pub core_pressure: f64,
    /// Particles in the core.
    pub core_count: usize,
    /// 2σ/(μR) (1/s).
    pub gamma4_exact: f64,
    /// The fitted decay rate of the 4-fold moment (1/s); NaN if the window was not crossed.
    pub gamma4: f64,
    /// E_s at t = 0 and at the end, and 2πRσ (J/m).
    pub surface_start: f64,
    pub surface_end: f64,
    pub surface_circle: f64,
    /// |E(T) + dissipated − E(0)| / (E_s(0) − E_s(T)).
    pub budget_error: f64,
    /// (t, M₄(t)/M₄(0), E_s(t)) every step.
    pub history: Vec<(f64, f64, f64)>,
}

/// M₄ = Σ Re((z − z_c)⁴) over the fluid particles, z = x + iy: linear in the amplitude of a
/// cos 4θ perturbation of a disc, zero for a disc.
fn moment4(sim: &crate::simulation::Simulation<2>) -> f64 {
    let p = &sim.particles;
    let fluid: Vec<usize> = (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid).collect();
    let n = fluid.len() as f64;
    let (cx, cy) = fluid.iter().fold((0.0, 0.0), |(a, b), &i| {
        (a + p.x[i][0] / n, b + p.x[i][1] / n)
    });
    fluid
        .iter()
        .map(|&i| {
            let (x, y) = (p.x[i][0] - cx, p.x[i][1] - cy);
            let (x2, y2) = (x * x, y * y);
            x2 * x2 - 6.0 * x2 * y2 + y2 * y2
        })
        .sum()
}

/// Runs the case (`overrides` in `--set` syntax) to its end time and measures it.
pub fn run_capillary(overrides: &[String]) -> Result<CapillaryResult, MphError> {
    let case = parse_case(CAPILLARY_CASE, CAPILLARY_FILE, overrides)?;
    let mut sim = build_simulation::<2>(&case, CAPILLARY_FILE)?;
    let l = case.spacing;
    let m = &case.materials[0];
    let (sigma, mu) = (m.surface_tension, m.newtonian_viscosity());
    let n = sim
        .particles
        .kind
        .iter()
        .filter(|k| **k == Kind::Fluid)
        .count();
    let radius = l * (n as f64 / std::f64::consts::PI).sqrt();
    let e0 = sim.energies();
    let m0 = moment4(&sim);
    let steps = (case.end_time / case.time_step).round() as usize;
    let mut history = vec![(0.0, 1.0, e0.surface)];
    for _ in 0..steps {
        let r = sim.step()?;
        history.push((r.time, moment4(&sim) / m0, r.energies.surface));
    }
    let fit: Vec<(f64, f64)> = history
        .iter()
        .filter(|h| h.1 > FIT_WINDOW.0 && h.1 < FIT_WINDOW.1)
        .map(|h| (h.0, h.1.ln()))
        .collect();
    let gamma4 = if fit.len() >= 3 {
        -linear_slope(&fit)
    } else {
        f64::NAN
    };
    let e1 = sim.energies();
    let released = e0.surface - e1.surface;
    let budget_error = (e1.mechanical() + sim.dissipated_total - e0.mechanical()).abs() / released;
    let p = &sim.particles;
    let fluid: Vec<usize> = (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid).collect();
    let nf = fluid.len() as f64;
    let (cx, cy) = fluid.iter().fold((0.0, 0.0), |(a, b), &i| {
        (a + p.x[i][0] / nf, b + p.x[i][1] / nf)
    });
    let core_radius = radius - 2.0 * case.attraction_radius_ratio * l;
    let core: Vec<f64> = fluid
        .iter()
        .filter(|&&i| (p.x[i][0] - cx).hypot(p.x[i][1] - cy) < core_radius)
        .map(|&i| p.pressure[i])
        .collect();
    Ok(CapillaryResult {
        spacing: l,
        radius,
        sigma,
        laplace: sigma / radius,
        core_pressure: core.iter().sum::<f64>() / core.len().max(1) as f64,
        core_count: core.len(),
        gamma4_exact: 2.0 * sigma / (mu * radius),
        gamma4,
        surface_start: e0.surface,
        surface_end: e1.surface,
        surface_circle: 2.0 * std::f64::consts::PI * radius * sigma,
        budget_error,
        history,
    })
}
