//! Viscoplastic plane Poiseuille flows (`cases/validation/bingham_poiseuille_2d.toml`,
//! `power_law_poiseuille_2d.toml`): the channel of [`super::channel`] with a Bingham or a
//! power-law fluid, run to its steady state and compared with the analytic profiles. The
//! channel geometry (walls y = 0, y = H, periodic x, body force g_x) is the Newtonian one.
//! And the slump (`cases/validation/bingham_slump_2d.toml`): a Bingham column against a
//! wall that collapses and stops, its final surface against the shallow-layer law.

use super::analytic::lattice_viscosity_factor;
use super::channel::{channel_at, CHANNEL_HEIGHT};
use super::measure::{l2_relative, layer_profile, linear_fit, surface_heights};
use crate::case::{parse_case, ViscositySpec};
use crate::error::MphError;
use crate::setup::build_simulation;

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

pub const SLUMP_FILE: &str = "cases/validation/bingham_slump_2d.toml";
pub const SLUMP_CASE: &str = include_str!("../../cases/validation/bingham_slump_2d.toml");

/// The shallow-layer rest profile of a Bingham layer against a wall at x = 0, with a =
/// τ_y/(ρg): the basal stress ρ g h |dh/dx| equals τ_y everywhere, so h² = 2a(x_f − x); zero
/// beyond the front x_f.
pub fn slump_law(x: f64, front: f64, a: f64) -> f64 {
    (2.0 * a * (front - x)).max(0.0).sqrt()
}

/// The final surface of a slump against [`slump_law`].
#[derive(Debug, Clone)]
pub struct SlumpProfile {
    /// (x, measured h, law h with the measured front and the imposed a) per surface sample
    /// ([`surface_heights`]), from the wall to the front.
    pub samples: Vec<(f64, f64, f64)>,
    /// The front: the largest x of a fluid particle plus l/2, where the layer thins below
    /// one particle (m).
    pub front: f64,
    /// The compared part: samples at least [`SLUMP_WALL_GAP`] l from the wall with
    /// h ≥ [`SLUMP_MIN_HEIGHT`] l, as (first x, last x).
    pub compared: (f64, f64),
    /// Their number.
    pub compared_count: usize,
    /// ‖h − h_law‖₂ / ‖h_law‖₂ over the compared part.
    pub error: f64,
    /// The RMS of h − h_law there, in l.
    pub rms_in_l: f64,
    /// a = τ_y/(ρg) (m) and x_f (m) of the least-squares line h² = 2a(x_f − x) through the
    /// compared part (both free).
    pub fitted_a: f64,
    pub fitted_front: f64,
    /// a of the same fit over the compared samples in the front half (x ≥ x_f/2), where
    /// physics-extensions.md states the law ("near the front").
    pub fitted_a_front_half: f64,
}

/// Samples closer to the wall than this (in l) are not compared: particles within the
/// viscous reach h_v = 3.5 l of the rigid wall stick to it (its viscosity is the plug's).
pub const SLUMP_WALL_GAP: f64 = 4.0;
/// Only samples at least this high (in l) are compared: thinner, the layer is a few
/// particles and its surface a staircase of l.
pub const SLUMP_MIN_HEIGHT: f64 = 3.0;

/// Measures the surface of the fluid `points` (x, y) of spacing `l` on a floor at y = 0
/// against [`slump_law`] with `a` = τ_y/(ρg).
pub fn measure_slump_profile(points: &[(f64, f64)], l: f64, a: f64) -> SlumpProfile {
    let front = points.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max) + 0.5 * l;
    let samples: Vec<(f64, f64, f64)> = surface_heights(points, l)
        .into_iter()
        .map(|(x, h)| (x, h, slump_law(x, front, a)))
        .collect();
    let compared: Vec<(f64, f64, f64)> = samples
        .iter()
        .filter(|s| s.0 >= SLUMP_WALL_GAP * l && s.1 >= SLUMP_MIN_HEIGHT * l)
        .copied()
        .collect();
    let error = l2_relative(compared.iter().map(|s| (s.1, s.2)));
    let n = compared.len() as f64;
    let rms_in_l = (compared.iter().map(|s| (s.1 - s.2).powi(2)).sum::<f64>() / n).sqrt() / l;
    // h² = 2a x_f − 2a x: intercept c₀ = 2a x_f, slope c₁ = −2a.
    let squares: Vec<(f64, f64)> = compared.iter().map(|s| (s.0, s.1 * s.1)).collect();
    let (c0, c1) = linear_fit(&squares);
    let front_half: Vec<(f64, f64)> = squares
        .iter()
        .filter(|s| s.0 >= 0.5 * front)
        .copied()
        .collect();
    let fitted_a_front_half = -0.5 * linear_fit(&front_half).1;
    let first = compared.first().map_or(f64::NAN, |s| s.0);
    let last = compared.last().map_or(f64::NAN, |s| s.0);
    SlumpProfile {
        samples,
        front,
        compared: (first, last),
        compared_count: compared.len(),
        error,
        rms_in_l,
        fitted_a: -0.5 * c1,
        fitted_front: -c0 / c1,
        fitted_a_front_half,
    }
}

/// The slump is taken to have stopped once its kinetic energy has fallen below this fraction
/// of its peak (speeds ~1e-3 of the peak): at 1e-3 (3 % of the peak speed) the front still
/// moved by 2 l.
pub const SLUMP_STOP_DECAY: f64 = 1e-6;

#[derive(Debug, Clone)]
pub struct SlumpResult {
    pub spacing: f64,
    pub fluid_particles: usize,
    pub yield_stress: f64,
    /// a = τ_y/(ρg) (m).
    pub a: f64,
    /// K + m τ_y (Pa·s), the viscosity of the regularised plug.
    pub plug_viscosity: f64,
    /// Peak kinetic energy (J/m) and max speed over the run (m/s).
    pub peak_kinetic: f64,
    pub peak_speed: f64,
    /// When the kinetic energy first fell below [`SLUMP_STOP_DECAY`] of its peak (s; NaN if
    /// it never did), and the front then (m).
    pub stop_time: f64,
    pub stop_front: f64,
    /// The interval run after the stop (s), the front's displacement over it (m) and the
    /// largest max speed in it (m/s).
    pub after: f64,
    pub after_front_shift: f64,
    pub after_max_speed: f64,
    /// The largest height of the final surface (m): the tallest material, the particles the
    /// wall holds included.
    pub final_height: f64,
    /// The same from [`SLUMP_WALL_GAP`] l off the wall on: the layer's own height (m).
    pub layer_height: f64,
    pub profile: SlumpProfile,
    /// Mean CG iterations per step, and the largest.
    pub mean_iterations: f64,
    pub max_iterations: usize,
    /// Largest μ_max/μ_min among the fluid over the steps.
    pub viscosity_ratio: f64,
    /// (t, kinetic energy, max speed, front) every 0.1 s.
    pub history: Vec<(f64, f64, f64, f64)>,
}

/// Runs the slump at spacing `l` until it has stopped and then for `after` seconds more (or to
/// the case's end time, whichever is first), and measures its final surface.
pub fn run_slump(l: f64, after: f64, overrides: &[String]) -> Result<SlumpResult, MphError> {
    let mut all = vec![format!("spacing={l:e}")];
    all.extend_from_slice(overrides);
    let case = parse_case(SLUMP_CASE, SLUMP_FILE, &all)?;
    let mut sim = build_simulation::<2>(&case, SLUMP_FILE)?;
    let mat = &case.materials[0];
    let Some(ViscositySpec::HerschelBulkley {
        consistency: k,
        yield_stress: tau_y,
        regularisation: m,
        ..
    }) = mat.viscosity.clone()
    else {
        unreachable!("the slump case has a viscosity table")
    };
    let rho_g = mat.density * case.gravity[1].abs();
    let a = tau_y / rho_g;
    let dt = case.time_step;
    let total = (case.end_time / dt).round() as usize;
    let every = ((0.1 / dt).round() as usize).max(1);
    let (mut iterations, mut max_iterations, mut steps) = (0usize, 0usize, 0usize);
    let (mut peak_kinetic, mut peak_speed, mut ratio) = (0.0f64, 0.0f64, 0.0f64);
    let (mut stop_time, mut stop_front) = (f64::NAN, f64::NAN);
    let (mut last_time, mut last_front, mut after_speed) = (0.0, f64::NAN, 0.0f64);
    let mut history = Vec::new();
    while sim.step < total {
        let report = sim.step()?;
        steps += 1;
        iterations += report.solve.iterations;
        max_iterations = max_iterations.max(report.solve.iterations);
        let p = &sim.particles;
        let (lo, hi) = (0..p.len())
            .filter(|&i| p.kind[i].is_unknown())
            .fold((f64::MAX, 0.0f64), |(a, b), i| {
                (a.min(p.viscosity[i]), b.max(p.viscosity[i]))
            });
        ratio = ratio.max(hi / lo);
        let kinetic = report.energies.kinetic;
        peak_kinetic = peak_kinetic.max(kinetic);
        peak_speed = peak_speed.max(report.max_speed);
        if sim.step % every == 0 {
            history.push((report.time, kinetic, report.max_speed, report.front_x));
        }
        (last_time, last_front) = (report.time, report.front_x);
        if stop_time.is_nan() {
            if kinetic < SLUMP_STOP_DECAY * peak_kinetic {
                (stop_time, stop_front) = (report.time, report.front_x);
            }
        } else {
            after_speed = after_speed.max(report.max_speed);
            if report.time >= stop_time + after - 0.5 * dt {
                break;
            }
        }
    }
    let p = &sim.particles;
    let points: Vec<(f64, f64)> = (0..p.len())
        .filter(|&i| p.kind[i].is_unknown())
        .map(|i| (p.x[i][0], p.x[i][1]))
        .collect();
    let profile = measure_slump_profile(&points, l, a);
    let final_height = profile.samples.iter().map(|s| s.1).fold(0.0, f64::max);
    let layer_height = profile
        .samples
        .iter()
        .filter(|s| s.0 >= SLUMP_WALL_GAP * l)
        .map(|s| s.1)
        .fold(0.0, f64::max);
    Ok(SlumpResult {
        spacing: l,
        fluid_particles: points.len(),
        yield_stress: tau_y,
        a,
        plug_viscosity: k + m * tau_y,
        peak_kinetic,
        peak_speed,
        stop_time,
        stop_front,
        after: if stop_time.is_nan() {
            0.0
        } else {
            last_time - stop_time
        },
        after_front_shift: last_front - stop_front,
        after_max_speed: if stop_time.is_nan() {
            f64::NAN
        } else {
            after_speed
        },
        final_height,
        layer_height,
        profile,
        mean_iterations: iterations as f64 / steps.max(1) as f64,
        max_iterations,
        viscosity_ratio: ratio,
        history,
    })
}

pub const FILM_FILE: &str = "cases/validation/bingham_film_2d.toml";
pub const FILM_CASE: &str = include_str!("../../cases/validation/bingham_film_2d.toml");
/// The film's thickness H (m): its fluid block is 0 ≤ y ≤ H.
pub const FILM_THICKNESS: f64 = 0.01;

/// Steady plug (surface) speed of a Bingham film of thickness `h` on a no-slip floor, driven
/// along the floor by the body force `drive` = ρ g sinθ: the yielded layer y ≤ Y = h − τ_y/drive
/// carries u = (drive/K)(Y y − y²/2) and the plug above it moves at drive Y²/(2K); 0 if
/// h ≤ τ_y/drive (the layer never yields).
pub fn film_plug_speed(h: f64, drive: f64, k: f64, tau_y: f64) -> f64 {
    let yielded = (h - tau_y / drive).max(0.0);
    drive * yielded * yielded / (2.0 * k)
}

/// Steady surface speed of the same film with the regularised law the code solves,
/// τ = K γ̇ + τ_y (1 − e^{−m γ̇}): the stress τ(y) = drive (h − y) is known, so each γ̇(y) follows
/// by bisection (τ(γ̇) increases) and u(h) = ∫₀ʰ γ̇ dy by the midpoint rule. Below H_c it is the
/// creep of the regularised plug (for m γ̇ ≪ 1 a fluid of viscosity K + mτ_y), above it it tends
/// to [`film_plug_speed`] as m grows.
pub fn film_regularised_speed(h: f64, drive: f64, k: f64, tau_y: f64, m: f64) -> f64 {
    let stress = |rate: f64| k * rate + tau_y * (1.0 - (-m * rate).exp());
    let rate_at = |tau: f64| {
        // τ(γ̇) ≥ K γ̇, so γ̇ ≤ τ/K brackets the root.
        let (mut lo, mut hi) = (0.0, tau / k);
        for _ in 0..100 {
            let mid = 0.5 * (lo + hi);
            if stress(mid) > tau {
                hi = mid;
            } else {
                lo = mid;
            }
        }
        0.5 * (lo + hi)
    };
    let cells = 2000;
    let dy = h / cells as f64;
    (0..cells)
        .map(|c| rate_at(drive * (h - (c as f64 + 0.5) * dy)) * dy)
        .sum()
}

#[derive(Debug, Clone)]
pub struct FilmResult {
    /// H/H_c = ρ g H sinθ/τ_y, the tilt it was run at, and the resolution.
    pub ratio: f64,
    pub across: usize,
    pub spacing: f64,
    /// Mean, least and largest max fluid speed (the plug's: it is the fastest) over the
    /// second half of the run (m/s).
    pub speed: f64,
    pub speed_min: f64,
    pub speed_max: f64,
    /// [`film_plug_speed`] and [`film_regularised_speed`] (m/s).
    pub analytic: f64,
    pub regularised: f64,
    /// The threshold the measured speed implies: H − √(2K u/(ρ g sinθ)), over H_c.
    pub threshold: f64,
    pub mean_iterations: f64,
}

/// Runs the film at H/H_c = `ratio` (the tilt sinθ = ratio τ_y/(ρ g H)) with `across`
/// particles across H, to the case's end time with `overrides`, and measures its plug speed.
pub fn run_film(ratio: f64, across: usize, overrides: &[String]) -> Result<FilmResult, MphError> {
    let base = parse_case(FILM_CASE, FILM_FILE, overrides)?;
    let mat = &base.materials[0];
    let Some(ViscositySpec::HerschelBulkley {
        consistency: k,
        yield_stress: tau_y,
        regularisation: m,
        ..
    }) = mat.viscosity.clone()
    else {
        unreachable!("the film case has a viscosity table")
    };
    let g = base.gravity[0].hypot(base.gravity[1]);
    let sin = ratio * tau_y / (mat.density * g * FILM_THICKNESS);
    let cos = (1.0 - sin * sin).sqrt();
    let mut all = vec![
        format!("spacing={:e}", FILM_THICKNESS / across as f64),
        format!("gravity=[{:e},{:e}]", g * sin, -g * cos),
    ];
    all.extend_from_slice(overrides);
    let case = parse_case(FILM_CASE, FILM_FILE, &all)?;
    let mut sim = build_simulation::<2>(&case, FILM_FILE)?;
    let drive = mat.density * g * sin;
    let total = (case.end_time / case.time_step).round() as usize;
    let (mut iterations, mut speeds) = (0usize, Vec::new());
    while sim.step < total {
        let report = sim.step()?;
        iterations += report.solve.iterations;
        if 2 * sim.step > total {
            speeds.push(report.max_speed);
        }
    }
    let speed = speeds.iter().sum::<f64>() / speeds.len().max(1) as f64;
    let yielded = (2.0 * k * speed / drive).sqrt();
    Ok(FilmResult {
        ratio,
        across,
        spacing: case.spacing,
        speed,
        speed_min: speeds.iter().copied().fold(f64::MAX, f64::min),
        speed_max: speeds.iter().copied().fold(0.0, f64::max),
        analytic: film_plug_speed(FILM_THICKNESS, drive, k, tau_y),
        regularised: film_regularised_speed(FILM_THICKNESS, drive, k, tau_y, m),
        threshold: (FILM_THICKNESS - yielded) * drive / tau_y,
        mean_iterations: iterations as f64 / total.max(1) as f64,
    })
}
