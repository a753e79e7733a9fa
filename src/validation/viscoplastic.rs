//! Viscoplastic plane Poiseuille flows (`cases/validation/bingham_poiseuille_2d.toml`,
//! `power_law_poiseuille_2d.toml`): the channel of [`super::channel`] with a Bingham or a
//! power-law fluid, run to its steady state and compared with the analytic profiles. The
//! channel geometry (walls y = 0, y = H, periodic x, body force g_x) is the Newtonian one.

use super::analytic::lattice_viscosity_factor;
use super::channel::{channel_at, CHANNEL_HEIGHT};
use super::measure::{l2_relative, layer_profile};
use crate::case::ViscositySpec;
use crate::error::MphError;

pub const BINGHAM_FILE: &str = "cases/validation/bingham_poiseuille_2d.toml";
pub const BINGHAM_CASE: &str = include_str!("../../cases/validation/bingham_poiseuille_2d.toml");
pub const POWER_LAW_FILE: &str = "cases/validation/power_law_poiseuille_2d.toml";
pub const POWER_LAW_CASE: &str =
    include_str!("../../cases/validation/power_law_poiseuille_2d.toml");

/// Steady Bingham plane Poiseuille velocity at distance s = |y − H/2| from the centre line:
/// the plug s < y₀ = τ_y/G moves at (G/2K)(h − y₀)², outside
/// u = (G/2K)(h² − s²) − (τ_y/K)(h − s), h = H/2 (zero at the walls).
pub fn bingham_poiseuille(s: f64, h: f64, g: f64, k: f64, tau_y: f64) -> f64 {
    let y0 = (tau_y / g).min(h);
    let s = s.abs().max(y0);
    g / (2.0 * k) * (h * h - s * s) - tau_y / k * (h - s)
}

/// Steady power-law plane Poiseuille velocity (τ = K γ̇ⁿ):
/// u = n/(n+1) (G/K)^{1/n} (h^{(n+1)/n} − s^{(n+1)/n}).
pub fn power_law_poiseuille(s: f64, h: f64, g: f64, k: f64, n: f64) -> f64 {
    let e = (n + 1.0) / n;
    n / (n + 1.0) * (g / k).powf(1.0 / n) * (h.powf(e) - s.abs().powf(e))
}

/// The effective no-slip wall of the particle walls, beyond their surface (in l): measured by
/// the Newtonian Poiseuille rows of docs/validation.md (0.640–0.653 l).
pub const WALL_SLIP: f64 = 0.64;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ViscoplasticFlow {
    Bingham,
    PowerLaw,
}

impl ViscoplasticFlow {
    fn case(self) -> (&'static str, &'static str) {
        match self {
            Self::Bingham => (BINGHAM_CASE, BINGHAM_FILE),
            Self::PowerLaw => (POWER_LAW_CASE, POWER_LAW_FILE),
        }
    }
}

#[derive(Debug, Clone)]
pub struct ViscoplasticResult {
    pub flow: ViscoplasticFlow,
    pub across: usize,
    pub spacing: f64,
    /// Papanastasiou's m of the run (s).
    pub regularisation: f64,
    /// Plug half-width τ_y/G (m; 0 for the power law).
    pub plug_half_width: f64,
    /// (y, layer mean u_x, analytic u_x, effective analytic) per fluid layer at the end; the
    /// effective one has the walls [`WALL_SLIP`] l further out and the whole law scaled by
    /// the lattice factor c of f^v (K → cK, τ_y → cτ_y), the two errors of the Newtonian
    /// channel, so what remains is the rheology's own.
    pub profile: Vec<(f64, f64, f64, f64)>,
    /// ‖u − u_analytic‖₂ / ‖u_analytic‖₂ over the layers at the end.
    pub error: f64,
    /// The same against the effective analytic profile.
    pub error_effective: f64,
    /// Centre-line speed against the analytic one (the plug speed for Bingham), relative.
    pub centre_error: f64,
    /// Half-width of the measured plug: the layers whose mean γ̇ is below 1/m, relative to
    /// τ_y/G ([`f64::NAN`] for the power law).
    pub measured_plug: f64,
    /// ‖u(T) − u(T − 1 ms)‖₂ / ‖u(T)‖₂ of the layer means.
    pub steady_change: f64,
    /// Mean CG iterations per step, and the largest.
    pub mean_iterations: f64,
    pub max_iterations: usize,
    /// Largest / smallest μ_i of the fluid at the end.
    pub viscosity_ratio: f64,
}

/// Runs `flow` at `across` fluid layers (spacing H / across) to the case's end time, with
/// `overrides` (`--set` syntax; e.g. the regularisation).
pub fn run_viscoplastic(
    flow: ViscoplasticFlow,
    across: usize,
    overrides: &[String],
) -> Result<ViscoplasticResult, MphError> {
    let (text, file) = flow.case();
    let (case, mut sim) = channel_at(text, file, across, overrides)?;
    let spacing = case.spacing;
    let mat = &case.materials[0];
    let Some(ViscositySpec::HerschelBulkley {
        consistency: k,
        flow_index: n,
        yield_stress: tau_y,
        regularisation: m,
        ..
    }) = mat.viscosity.clone()
    else {
        unreachable!("the viscoplastic cases have a viscosity table")
    };
    let g = mat.density * case.gravity[0];
    let h = 0.5 * CHANNEL_HEIGHT;
    let reference = |y: f64, h_eff: f64, c: f64| match flow {
        ViscoplasticFlow::Bingham => bingham_poiseuille(y - h, h_eff, g, c * k, c * tau_y),
        ViscoplasticFlow::PowerLaw => power_law_poiseuille(y - h, h_eff, g, c * k, n),
    };
    let c = lattice_viscosity_factor(2, case.viscosity_radius_ratio);
    let h_eff = h + WALL_SLIP * spacing;
    let dt = case.time_step;
    let total = (case.end_time / dt).round() as usize;
    let window = (1e-3 / dt).round() as usize;
    let (mut iterations, mut max_iterations) = (0usize, 0usize);
    let mut before_end = Vec::new();
    while sim.step < total {
        if sim.step + window == total {
            before_end = layer_profile(&sim, 1, 0, 0.0);
        }
        let report = sim.step()?;
        iterations += report.solve.iterations;
        max_iterations = max_iterations.max(report.solve.iterations);
    }
    let layers = layer_profile(&sim, 1, 0, 0.0);
    let profile: Vec<(f64, f64, f64, f64)> = layers
        .iter()
        .map(|&(y, u, _)| (y, u, reference(y, h, 1.0), reference(y, h_eff, c)))
        .collect();
    let error = l2_relative(profile.iter().map(|p| (p.1, p.2)));
    let error_effective = l2_relative(profile.iter().map(|p| (p.1, p.3)));
    let umax = profile.iter().map(|p| p.1).fold(0.0, f64::max);
    let centre = reference(h, h, 1.0);
    let centre_error = (umax - centre) / centre;
    let steady_change = if before_end.len() == layers.len() {
        l2_relative(layers.iter().zip(&before_end).map(|(a, b)| (b.1, a.1)))
    } else {
        f64::NAN
    };
    // The plug: layers whose mean strain rate is below 5 % of the analytic wall shear rate
    // (G h − τ_y)/K (the regularised plug is not rigid at these resolutions, so 1/m, where
    // the law leaves its plateau, is not reached; see docs/validation.md).
    let p = &sim.particles;
    let fluid: Vec<usize> = (0..p.len()).filter(|&i| p.kind[i].is_unknown()).collect();
    let measured_plug = if tau_y > 0.0 && m > 0.0 {
        let l = sim.model.spacing;
        let mut rates = vec![(0.0, 0usize); across + 1];
        for &i in &fluid {
            let k = ((p.x[i][1] / l).floor().max(0.0) as usize).min(across);
            rates[k].0 += p.strain_rate[i];
            rates[k].1 += 1;
        }
        let plug_layers = rates
            .iter()
            .filter(|r| r.1 > 0 && r.0 / (r.1 as f64) < 0.05 * (g * h - tau_y) / k)
            .count();
        0.5 * plug_layers as f64 * l / (tau_y / g)
    } else {
        f64::NAN
    };
    let (lo, hi) = fluid.iter().fold((f64::MAX, 0.0f64), |(a, b), &i| {
        (a.min(p.viscosity[i]), b.max(p.viscosity[i]))
    });
    Ok(ViscoplasticResult {
        flow,
        across,
        spacing,
        regularisation: m,
        plug_half_width: if tau_y > 0.0 { tau_y / g } else { 0.0 },
        profile,
        error,
        error_effective,
        centre_error,
        measured_plug,
        steady_change,
        mean_iterations: iterations as f64 / total as f64,
        max_iterations,
        viscosity_ratio: hi / lo,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bingham_profile_is_continuous_with_zero_shear_at_the_plug_edge() {
        let (h, g, k, tau) = (0.005, 1000.0, 10.0, 2.0);
        let y0 = tau / g;
        assert_eq!(bingham_poiseuille(h, h, g, k, tau), 0.0);
        let plug = g / (2.0 * k) * (h - y0) * (h - y0);
        assert!((bingham_poiseuille(0.0, h, g, k, tau) - plug).abs() < 1e-15);
        // du/ds → 0 at s = y₀ (the stress there is exactly τ_y).
        let d = 1e-9;
        let slope = (bingham_poiseuille(y0 + d, h, g, k, tau) - plug) / d;
        assert!(slope.abs() < 1e-5, "{slope}");
        // τ_y = 0 is the Newtonian parabola.
        let s = 0.002;
        let newton = g / (2.0 * k) * (h * h - s * s);
        assert!((bingham_poiseuille(s, h, g, k, 0.0) - newton).abs() < 1e-15);
    }

    #[test]
    fn power_law_profile_with_n_one_is_newtonian() {
        let (h, g, k) = (0.005, 1000.0, 10.0);
        for s in [0.0, 0.001, 0.004] {
            let newton = g / (2.0 * k) * (h * h - s * s);
            assert!((power_law_poiseuille(s, h, g, k, 1.0) - newton).abs() < 1e-15);
        }
        // Stress balance K (−du/ds)ⁿ = G s at s = h/2 for n = 0.5.
        let (n, s, d) = (0.5, 0.0025, 1e-8);
        let du = (power_law_poiseuille(s - d, h, g, k, n)
            - power_law_poiseuille(s + d, h, g, k, n))
            / (2.0 * d);
        assert!((k * du.powf(n) - g * s).abs() < 1e-6 * g * s);
    }
}
