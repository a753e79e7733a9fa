//! Capillary relaxation (`cases/validation/capillary_square_2d.toml`): a 2D viscous square
//! without gravity or walls relaxes under surface tension to a disc of equal area. Measured:
//! the decay of its 4-fold shape moment against the Stokes-limit rate γ₄ = 2σ/(μR), the
//! Laplace pressure in the settled disc's core against σ/R, the surface energy released
//! against the energy dissipated, and the final surface energy against the circle's 2πRσ.

use super::measure::linear_slope;
use crate::case::parse_case;
use crate::error::{InputError, MphError};
use crate::particles::Kind;
use crate::setup::build_simulation;
use crate::simulation::Simulation;
use std::path::Path;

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

pub const SESSILE_FILE: &str = "cases/validation/capillary_sessile_2d.toml";
pub const SESSILE_CASE: &str = include_str!("../../cases/validation/capillary_sessile_2d.toml");

pub use crate::physics::terms::surface_tension::{law_contact_angle, law_ratio};

/// A circle through points by the algebraic (Kåsa) least squares: the centre and radius
/// minimising Σ (|x − c|² − R²)², exact for points on a circle. Coordinates are taken about
/// the points' mean, which keeps the 3×3 normal equations well conditioned.
pub fn fit_circle(points: &[[f64; 2]]) -> Option<([f64; 2], f64)> {
    let n = points.len() as f64;
    if points.len() < 3 {
        return None;
    }
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), p| (a + p[0] / n, b + p[1] / n));
    // x² + y² + D x + E y + F = 0 in the centred coordinates.
    let mut m = [[0.0; 3]; 3];
    let mut rhs = [0.0; 3];
    for p in points {
        let (x, y) = (p[0] - mx, p[1] - my);
        let row = [x, y, 1.0];
        let z = -(x * x + y * y);
        for a in 0..3 {
            for b in 0..3 {
                m[a][b] += row[a] * row[b];
            }
            rhs[a] += row[a] * z;
        }
    }
    let det = |m: &[[f64; 3]; 3]| {
        m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
            - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
            + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0])
    };
    let d = det(&m);
    if d.abs() < 1e-300 {
        return None;
    }
    // Cramer's rule: column k replaced by the right-hand side.
    let solve = |k: usize| {
        let mut mk = m;
        for a in 0..3 {
            mk[a][k] = rhs[a];
        }
        det(&mk) / d
    };
    let (dd, ee, ff) = (solve(0), solve(1), solve(2));
    let (cx, cy) = (-0.5 * dd, -0.5 * ee);
    let r2 = cx * cx + cy * cy - ff;
    (r2 > 0.0).then(|| ([cx + mx, cy + my], r2.sqrt()))
}

/// The cap fitted to a sessile drop at one instant.
#[derive(Debug, Clone, Copy)]
pub struct CapFit {
    /// Contact angle through the liquid (degrees): cos θ = −(y_c − y_w)/R.
    pub angle: f64,
    /// The radius of the free surface, R = (fit through the surface particles) + l/2 (m).
    pub radius: f64,
    /// Height of the circle's centre above the wall surface (m).
    pub center_height: f64,
    /// Surface particles fitted.
    pub points: usize,
}

/// Fits a circular cap to the free surface of the fluid above a wall whose surface is the
/// line y = `wall_y`. Surface particles are the farthest fluid particle from the drop's
/// centroid in each angular sector about it (the cap is convex: the farthest point of a
/// sector is on its boundary), 1.5 l of arc wide where the surface is nearest; only
/// those higher than `exclude` above the wall are kept (next to the wall the surface layer
/// feels the wall's attraction, and the cap is not circular within h_a of it). The circle
/// goes through particle centres, which sit about l/2 inside the surface: the surface's
/// radius is the fitted one plus l/2.
pub fn fit_cap(
    sim: &crate::simulation::Simulation<2>,
    spacing: f64,
    wall_y: f64,
    exclude: f64,
) -> Option<CapFit> {
    let p = &sim.particles;
    let fluid: Vec<usize> = (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid).collect();
    let n = fluid.len() as f64;
    let (cx, cy) = fluid.iter().fold((0.0, 0.0), |(a, b), &i| {
        (a + p.x[i][0] / n, b + p.x[i][1] / n)
    });
    let polar: Vec<(f64, f64, usize)> = fluid
        .iter()
        .map(|&i| {
            let (x, y) = (p.x[i][0] - cx, p.x[i][1] - cy);
            (y.atan2(x), x.hypot(y), i)
        })
        .collect();
    // The farthest particle of each of `bins` sectors.
    let farthest = |bins: usize| {
        let mut far: Vec<Option<(f64, usize)>> = vec![None; bins];
        for &(phi, r, i) in &polar {
            let b = (((phi + std::f64::consts::PI) / (2.0 * std::f64::consts::PI)) * bins as f64)
                .floor() as usize
                % bins;
            if far[b].is_none_or(|(best, j)| r > best || (r == best && i < j)) {
                far[b] = Some((r, i));
            }
        }
        far
    };
    let above = |i: usize| p.x[i][1] > wall_y + exclude;
    // Sectors narrow enough to hold about one surface particle where the surface is
    // nearest the centroid (1.5 l of arc there): a sector without a surface particle
    // would give an interior one.
    let nearest = farthest(32)
        .iter()
        .flatten()
        .filter(|q| above(q.1))
        .map(|q| q.0)
        .fold(f64::INFINITY, f64::min);
    if !nearest.is_finite() {
        return None;
    }
    let bins = ((2.0 * std::f64::consts::PI * nearest / (1.5 * spacing)).floor() as usize).max(8);
    let far = farthest(bins);
    let points: Vec<[f64; 2]> = far
        .iter()
        .flatten()
        .filter(|q| above(q.1))
        .map(|&(_, i)| [p.x[i][0], p.x[i][1]])
        .collect();
    let (c, r) = fit_circle(&points)?;
    let radius = r + 0.5 * spacing;
    let center_height = c[1] - wall_y;
    Some(CapFit {
        angle: (-center_height / radius)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees(),
        radius,
        center_height,
        points: points.len(),
    })
}

#[derive(Debug, Clone)]
pub struct SessileResult {
    pub spacing: f64,
    /// The liquid–wall wetting ratio r.
    pub ratio: f64,
    /// θ of the law cos θ = 1 − 2(1 − r)² (degrees).
    pub law_angle: f64,
    /// The cap fitted at the end.
    pub fit: CapFit,
    /// The mean fitted angle over the last fifth of the run (degrees) and its range there
    /// (max − min), a measure of how settled it is.
    pub angle: f64,
    pub angle_spread: f64,
    /// The drop's equal-area radius l √(n/π) (m), for scale.
    pub area_radius: f64,
    /// (t, fitted θ) every [`SESSILE_SAMPLE`] steps.
    pub history: Vec<(f64, f64)>,
}

/// Steps between two cap fits.
pub const SESSILE_SAMPLE: usize = 20;

/// Runs the sessile drop with wetting ratio `ratio` (`overrides` in `--set` syntax after it)
/// to its end time and fits its cap.
pub fn run_sessile(ratio: f64, overrides: &[String]) -> Result<SessileResult, MphError> {
    let mut all = vec![format!("wetting.0.ratio={ratio}")];
    all.extend_from_slice(overrides);
    let case = parse_case(SESSILE_CASE, SESSILE_FILE, &all)?;
    let mut sim = build_simulation::<2>(&case, SESSILE_FILE)?;
    let l = case.spacing;
    let exclude = 2.0 * case.attraction_radius_ratio * l;
    // The wall block's top face (its particles sit l/2 below it, the liquid's l/2 above).
    let wall_y = 0.0;
    let n = sim.particles.fluid_count();
    let steps = (case.end_time / case.time_step).round() as usize;
    let mut history = Vec::new();
    let fit_now = |sim: &crate::simulation::Simulation<2>| {
        fit_cap(sim, l, wall_y, exclude).ok_or_else(|| {
            MphError::Input(InputError::new(
                SESSILE_FILE,
                None,
                "the drop's surface could not be fitted by a circle",
            ))
        })
    };
    for s in 1..=steps {
        sim.step()?;
        if s % SESSILE_SAMPLE == 0 || s == steps {
            history.push((sim.time(), fit_now(&sim)?.angle));
        }
    }
    let fit = fit_now(&sim)?;
    let late: Vec<f64> = history
        .iter()
        .filter(|h| h.0 >= 0.8 * case.end_time)
        .map(|h| h.1)
        .collect();
    let angle = late.iter().sum::<f64>() / late.len().max(1) as f64;
    let spread = late.iter().cloned().fold(f64::NEG_INFINITY, f64::max)
        - late.iter().cloned().fold(f64::INFINITY, f64::min);
    Ok(SessileResult {
        spacing: l,
        ratio,
        law_angle: law_contact_angle(ratio),
        fit,
        angle,
        angle_spread: spread,
        area_radius: l * (n as f64 / std::f64::consts::PI).sqrt(),
        history,
    })
}

pub const SPHERE_FILE: &str = "cases/validation/capillary_sphere_3d.toml";
pub const SPHERE_CASE: &str = include_str!("../../cases/validation/capillary_sphere_3d.toml");

#[derive(Debug, Clone)]
pub struct SphereResult {
    pub spacing: f64,
    /// The equal-volume radius R = l (3n/(4π))^(1/3) of the n fluid particles (m).
    pub radius: f64,
    /// 2σ/R (Pa).
    pub laplace: f64,
    /// Mean Ψ of the particles within R − 2 h_a of the centre at the end (Pa).
    pub core_pressure: f64,
    pub core_count: usize,
    /// (t, mean core Ψ) every step.
    pub history: Vec<(f64, f64)>,
}

/// The lattice points (k + ½) l within `radius` of the origin, as a particle list at rest.
fn write_lattice_sphere(path: &Path, spacing: f64, radius: f64) -> Result<(), MphError> {
    let k = (radius / spacing).ceil() as i64 + 1;
    let mut text = String::from(crate::io::particle_list::header(3));
    text.push('\n');
    for a in -k..k {
        for b in -k..k {
            for c in -k..k {
                let x = [a, b, c].map(|q| (q as f64 + 0.5) * spacing);
                if x.iter().map(|v| v * v).sum::<f64>() < radius * radius {
                    text.push_str(&format!("{:?},{:?},{:?},0,0,0\n", x[0], x[1], x[2]));
                }
            }
        }
    }
    std::fs::write(path, text).map_err(|e| {
        MphError::Input(InputError::new(
            path.display().to_string(),
            None,
            e.to_string(),
        ))
    })
}

/// Mean Ψ over the fluid particles within `core` of the fluid's centroid, and their count.
fn core_pressure<const D: usize>(sim: &Simulation<D>, core: f64) -> (f64, usize) {
    let p = &sim.particles;
    let fluid: Vec<usize> = (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid).collect();
    let n = fluid.len() as f64;
    let mut c = [0.0; D];
    for &i in &fluid {
        for k in 0..D {
            c[k] += p.x[i][k] / n;
        }
    }
    let inside: Vec<f64> = fluid
        .iter()
        .filter(|&&i| crate::vecd::norm(&crate::vecd::sub(&p.x[i], &c)) < core)
        .map(|&i| p.pressure[i])
        .collect();
    (
        inside.iter().sum::<f64>() / inside.len().max(1) as f64,
        inside.len(),
    )
}

/// Runs a lattice-filled sphere of `radius` at `spacing` (the case's other keys, `overrides`
/// in `--set` syntax) to the case's end time; its particle list is written into `dir`.
pub fn run_sphere(
    radius: f64,
    spacing: f64,
    dir: &Path,
    overrides: &[String],
) -> Result<SphereResult, MphError> {
    let mut all = vec![format!("spacing={spacing:e}")];
    all.extend_from_slice(overrides);
    let mut case = parse_case(SPHERE_CASE, SPHERE_FILE, &all)?;
    std::fs::create_dir_all(dir).map_err(|e| {
        MphError::Input(InputError::new(
            dir.display().to_string(),
            None,
            e.to_string(),
        ))
    })?;
    let list = dir.join(format!("sphere_{:.0}l.csv", radius / spacing));
    write_lattice_sphere(&list, spacing, radius)?;
    let block = &mut case.blocks[0];
    block.file = Some(list.display().to_string());
    block.min.clear();
    block.max.clear();
    let mut sim = build_simulation::<3>(&case, SPHERE_FILE)?;
    let n = sim.particles.fluid_count();
    let r = spacing * (3.0 * n as f64 / (4.0 * std::f64::consts::PI)).cbrt();
    let core = r - 2.0 * case.attraction_radius_ratio * spacing;
    let sigma = case.materials[0].surface_tension;
    let steps = (case.end_time / case.time_step).round() as usize;
    let mut history = Vec::new();
    for _ in 0..steps {
        let s = sim.step()?;
        history.push((s.time, core_pressure(&sim, core).0));
    }
    let (core_pressure, core_count) = core_pressure(&sim, core);
    Ok(SphereResult {
        spacing,
        radius: r,
        laplace: 2.0 * sigma / r,
        core_pressure,
        core_count,
        history,
    })
}
