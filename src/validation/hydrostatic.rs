//! Hydrostatic tank (`cases/validation/hydrostatic_2d.toml`, `hydrostatic_3d.toml`): a column
//! at rest in a closed box settles to Ψ = ρ g (H − y) with near-zero velocity.

use super::measure::l2_relative;
use crate::case::parse_case;
use crate::error::MphError;
use crate::particles::Kind;
use crate::setup::build_simulation;

pub const HYDROSTATIC_2D_FILE: &str = "cases/validation/hydrostatic_2d.toml";
pub const HYDROSTATIC_2D_CASE: &str = include_str!("../../cases/validation/hydrostatic_2d.toml");
pub const HYDROSTATIC_3D_FILE: &str = "cases/validation/hydrostatic_3d.toml";
pub const HYDROSTATIC_3D_CASE: &str = include_str!("../../cases/validation/hydrostatic_3d.toml");

/// Particles closer than this many spacings to a wall or to the free surface are left out of
/// the error: next to them the neighbourhood is truncated (surface) or mixed (wall).
pub const MARGIN_LAYERS: f64 = 2.0;

#[derive(Debug, Clone)]
pub struct HydrostaticResult {
    pub dim: usize,
    pub spacing: f64,
    /// H / l: fluid layers in the column.
    pub depth_layers: usize,
    /// ‖Ψ − ρg(H − y)‖₂ / ‖ρg(H − y)‖₂ over single interior particles.
    pub raw_error: f64,
    /// The same after averaging Ψ over horizontal layers and then over pairs of adjacent
    /// layers (which removes the ±ρgl/2 odd–even mode of the h_p = 1.75 l stencil).
    pub layer_error: f64,
    /// Odd–even amplitude: mean of (−1)^k (Ψ_k − ρg(H − y_k)) over interior layers, / (ρ g l).
    pub odd_even: f64,
    /// max |u| of the fluid at the end, / √(g H).
    pub final_speed: f64,
    /// The largest max |u| over the run, / √(g H).
    pub peak_speed: f64,
    /// (y, layer-mean Ψ, ρg(H − y)) per interior layer.
    pub profile: Vec<(f64, f64, f64)>,
}

/// Runs the hydrostatic case of dimension D (`overrides` in `--set` syntax) to its end time.
pub fn run_hydrostatic<const D: usize>(
    overrides: &[String],
) -> Result<HydrostaticResult, MphError> {
    let (text, file) = if D == 2 {
        (HYDROSTATIC_2D_CASE, HYDROSTATIC_2D_FILE)
    } else {
        (HYDROSTATIC_3D_CASE, HYDROSTATIC_3D_FILE)
    };
    let case = parse_case(text, file, overrides)?;
    let mut sim = build_simulation::<D>(&case, file)?;
    let vertical = D - 1;
    let g = -case.gravity[vertical];
    let rho = case.materials[0].density;
    let l = case.spacing;
    // The fluid volume's box at t = 0: particle centres ± l/2.
    let fluid: Vec<usize> = (0..sim.particles.len())
        .filter(|&i| sim.particles.kind[i] == Kind::Fluid)
        .collect();
    let mut lo = [f64::INFINITY; D];
    let mut hi = [f64::NEG_INFINITY; D];
    for &i in &fluid {
        for k in 0..D {
            lo[k] = lo[k].min(sim.particles.x[i][k] - 0.5 * l);
            hi[k] = hi[k].max(sim.particles.x[i][k] + 0.5 * l);
        }
    }
    let height = hi[vertical] - lo[vertical];
    let v_ref = (g * height).sqrt();
    let steps = (case.end_time / case.time_step).round() as usize;
    let mut peak = 0.0f64;
    for _ in 0..steps {
        peak = peak.max(sim.step()?.max_speed);
    }
    let exact = |y: f64| rho * g * (hi[vertical] - y);
    let p = &sim.particles;
    let margin = MARGIN_LAYERS * l;
    let interior = |x: &[f64; D]| (0..D).all(|k| x[k] - lo[k] > margin && hi[k] - x[k] > margin);
    let layers = ((hi[vertical] - lo[vertical]) / l).round() as usize;
    let mut sums = vec![(0.0, 0.0, 0usize); layers];
    let mut pairs = Vec::new();
    for i in (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid && interior(&p.x[i])) {
        let y = p.x[i][vertical];
        pairs.push((p.pressure[i], exact(y)));
        let k = (((y - lo[vertical]) / l).floor() as usize).min(layers - 1);
        sums[k].0 += y;
        sums[k].1 += p.pressure[i];
        sums[k].2 += 1;
    }
    let profile: Vec<(f64, f64, f64)> = sums
        .iter()
        .filter(|s| s.2 > 0)
        .map(|&(y, psi, n)| (y / n as f64, psi / n as f64, exact(y / n as f64)))
        .collect();
    let averaged: Vec<(f64, f64)> = profile
        .windows(2)
        .map(|w| {
            let y = 0.5 * (w[0].0 + w[1].0);
            (0.5 * (w[0].1 + w[1].1), exact(y))
        })
        .collect();
    let odd_even = profile
        .iter()
        .map(|&(y, psi, e)| {
            let k = ((y - lo[vertical]) / l).floor() as usize;
            if k.is_multiple_of(2) {
                psi - e
            } else {
                e - psi
            }
        })
        .sum::<f64>()
        / profile.len().max(1) as f64
        / (rho * g * l);
    Ok(HydrostaticResult {
        dim: D,
        spacing: l,
        depth_layers: layers,
        raw_error: l2_relative(pairs),
        layer_error: l2_relative(averaged),
        odd_even,
        final_speed: sim.max_speed() / v_ref,
        peak_speed: peak / v_ref,
        profile,
    })
}
