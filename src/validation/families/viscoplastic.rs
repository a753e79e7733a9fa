//! `bingham-poiseuille` and `power-law-poiseuille`: the viscoplastic channel flows at 10, 20,
//! 40 particles across (10, 20 with `--quick`) — steadiness, steady profile and centre-line
//! speed against the analytic solutions, the plug half-width (Bingham), the regularisation
//! m varied at 20 across (Bingham), the CG iterations per step and the viscosity ratio the
//! solver met; writes `{name}_profiles.csv` and the `_steady` plot.

use super::ValidationFamily;
use crate::error::MphError;
use crate::validation::chart::Series;
use crate::validation::measure::observed_orders;
use crate::validation::output::{plot, write_csv};
use crate::validation::table::{at_most_pct, pct, row, Row};
use crate::validation::viscoplastic::{
    run_film, run_slump, run_viscoplastic, slump_law, FilmResult, SlumpResult, ViscoplasticFlow,
    ViscoplasticResult, SLUMP_MIN_HEIGHT, SLUMP_STOP_DECAY, SLUMP_WALL_GAP, WALL_SLIP,
};
use std::path::Path;

/// Bound on the steady-profile error against the effective analytic profile (walls
/// [`WALL_SLIP`] l out, law × the lattice factor), per l/H: above the measured 2.2–3.5
/// (Bingham: the yield surface resolved by l, h_v = 3.5 l wide pairs with harmonic-mean μ
/// across it) and 0.4–0.6 (power law); a law off by 10 % in K or τ_y breaks them at 40 across.
const BINGHAM_ERROR_PER_L_OVER_H: f64 = 4.0;
const POWER_LAW_ERROR_PER_L_OVER_H: f64 = 1.0;

/// A profile is steady if it changed by less than this over the last millisecond.
const STEADY_CHANGE_LIMIT: f64 = 1e-3;

pub struct Viscoplastic(pub ViscoplasticFlow);

impl ValidationFamily for Viscoplastic {
    fn name(&self) -> &'static str {
        match self.0 {
            ViscoplasticFlow::Bingham => "bingham-poiseuille",
            ViscoplasticFlow::PowerLaw => "power-law-poiseuille",
        }
    }

    fn run(&self, quick: bool, out: &Path) -> Result<Vec<Row>, MphError> {
        let command = &self.command(quick);
        let flow = self.0;
        let name = self.name();
        let case = match flow {
            ViscoplasticFlow::Bingham => "Bingham Poiseuille (τ_y/G = 0.4 H/2, m = 1e4 s)",
            ViscoplasticFlow::PowerLaw => "power-law Poiseuille (n = 0.5)",
        };
        let across: &[usize] = if quick { &[10, 20] } else { &[10, 20, 40] };
        let mut results: Vec<ViscoplasticResult> = across
            .iter()
            .map(|&n| run_viscoplastic(flow, n, &[]))
            .collect::<Result<_, _>>()?;
        // The regularisation at 20 across: m = 1e3 and 1e5 beside the case's 1e4.
        let mut by_m = Vec::new();
        if flow == ViscoplasticFlow::Bingham {
            for m in [1e3, 1e5] {
                let set = format!("material.0.viscosity.regularisation={m:e}");
                by_m.push(run_viscoplastic(flow, 20, &[set])?);
            }
        }
        let mut rows = Vec::new();
        let mut lines = Vec::new();
        let all: Vec<&ViscoplasticResult> = results.iter().chain(by_m.iter()).collect();
        for r in &all {
            let res = format!("l = H/{}, m = {:.0e} s", r.across, r.regularisation);
            let res = if flow == ViscoplasticFlow::PowerLaw {
                format!("l = H/{}", r.across)
            } else {
                res
            };
            let tol = match flow {
                ViscoplasticFlow::Bingham => BINGHAM_ERROR_PER_L_OVER_H,
                ViscoplasticFlow::PowerLaw => POWER_LAW_ERROR_PER_L_OVER_H,
            } / r.across as f64;
            rows.push(
                row(
                    case,
                    "is it steady? change of u_x(y) over the last 1 ms to 15 ms, L2 rel.",
                    "0",
                    format!("{:.1e}", r.steady_change),
                    format!("{:.1e}", r.steady_change),
                    res.clone(),
                    command,
                )
                .at_most(
                    &[r.steady_change],
                    STEADY_CHANGE_LIMIT,
                    format!("≤ {STEADY_CHANGE_LIMIT:.0e}"),
                ),
            );
            rows.push(row(
                case,
                "steady u_x(y), L2 rel.",
                "analytic",
                pct(r.error),
                pct(r.error),
                res.clone(),
                command,
            ));
            rows.push(
                row(
                    case,
                    "steady u_x(y), L2 rel.",
                    format!("analytic, walls {WALL_SLIP} l out, law × c (the Newtonian channel's errors)"),
                    pct(r.error_effective),
                    pct(r.error_effective),
                    res.clone(),
                    command,
                )
                .at_most(
                    &[r.error_effective],
                    tol,
                    format!("{} ({:.1} l/H)", at_most_pct(tol), tol * r.across as f64),
                ),
            );
            let centre = match flow {
                ViscoplasticFlow::Bingham => "plug speed (G/2K)(H/2 − y₀)²",
                ViscoplasticFlow::PowerLaw => "centre-line speed",
            };
            rows.push(row(
                case,
                centre,
                "analytic",
                pct(r.centre_error),
                pct(r.centre_error.abs()),
                res.clone(),
                command,
            ));
            if flow == ViscoplasticFlow::Bingham {
                rows.push(row(
                    case,
                    "plug half-width (layers with γ̇ < 5 % of the wall's) / (τ_y/G)",
                    "1",
                    format!("{:.3}", r.measured_plug),
                    pct(r.measured_plug - 1.0),
                    res.clone(),
                    command,
                ));
            }
            rows.push(row(
                case,
                "CG iterations per step: mean (max); μ_max/μ_min of the fluid",
                "—",
                format!(
                    "{:.1} ({}); {:.1e}",
                    r.mean_iterations, r.max_iterations, r.viscosity_ratio
                ),
                "—",
                res,
                command,
            ));
            for p in &r.profile {
                lines.push(format!(
                    "{},{},{},{},{},{}",
                    r.across, r.regularisation, p.0, p.1, p.2, p.3
                ));
            }
        }
        // The error against the analytic profile falls with l (first order, as the wall slip).
        let h: Vec<f64> = results.iter().map(|r| r.spacing).collect();
        let errs: Vec<f64> = results.iter().map(|r| r.error).collect();
        let orders = observed_orders(&h, &errs);
        rows.push(
            row(
                case,
                "observed order of the steady L2 error vs analytic",
                "1",
                orders
                    .iter()
                    .map(|o| format!("{o:.2}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                "—",
                across
                    .iter()
                    .map(|n| n.to_string())
                    .collect::<Vec<_>>()
                    .join(" → "),
                command,
            )
            .within(&orders, 0.5, 1.5, "each 0.5 … 1.5"),
        );
        write_csv(
            &out.join(format!("{name}_profiles.csv")),
            "across,regularisation,y,u_x,analytic,analytic_effective",
            &lines,
        )?;
        let mut series = Vec::new();
        for r in &all {
            series.push(Series::markers(
                match flow {
                    ViscoplasticFlow::Bingham => {
                        format!("{} across, m = {:.0e}", r.across, r.regularisation)
                    }
                    ViscoplasticFlow::PowerLaw => format!("{} across", r.across),
                },
                r.profile.iter().map(|p| (p.1, p.0)).collect(),
            ));
        }
        let finest = results.pop().expect("results");
        series.push(Series::line(
            "analytic",
            finest.profile.iter().map(|p| (p.2, p.0)).collect(),
        ));
        series.push(Series::line(
            format!(
                "analytic, walls {WALL_SLIP} l out, × c ({} across)",
                finest.across
            ),
            finest.profile.iter().map(|p| (p.3, p.0)).collect(),
        ));
        plot(
            quick,
            &out.join(format!("{name}_steady.png")),
            &format!("{case}: steady profile"),
            "u_x (m/s)",
            "y (m)",
            &series,
        )?;
        Ok(rows)
    }
}

/// Resolutions of `bingham-slump` (m): the law's h_max ≈ 11, 22 particles high (the first
/// with `--quick`).
const SLUMP_SPACINGS: [f64; 2] = [5.0e-3, 2.5e-3];
/// How long the slump runs on after it has stopped (s).
const SLUMP_AFTER: f64 = 5.0;
/// Bound on the RMS distance of the final surface from the law, in l: the surface is a
/// staircase of particles (±l/2), its two-spacing window reads high by |dh/dx| l ≤ a/(3l) · l
/// (≈ 0.3 l here) where h ≥ 3 l, and the front is known to ±l/2, which moves h by a l/(2h) ≤
/// 0.2 l: about 1 l together, with a margin of half of it.
const SLUMP_RMS_LIMIT: f64 = 1.5;

/// `bingham-slump`: a 2D Bingham column that slumps and stops in a shallow state; its final
/// surface against h = √(2τ_y(x_f − x)/(ρg)) with the measured front, the τ_y of a
/// least-squares fit of h², whether it stays stopped, and what the solver met. Writes
/// `bingham_slump_profiles.csv`, `bingham_slump_history.csv` and `bingham_slump_final.png`.
pub struct BinghamSlump;

impl ValidationFamily for BinghamSlump {
    fn name(&self) -> &'static str {
        "bingham-slump"
    }

    fn run(&self, quick: bool, out: &Path) -> Result<Vec<Row>, MphError> {
        let command = &self.command(quick);
        let spacings: &[f64] = if quick {
            &SLUMP_SPACINGS[..1]
        } else {
            &SLUMP_SPACINGS
        };
        let results: Vec<SlumpResult> = spacings
            .iter()
            .map(|&l| run_slump(l, SLUMP_AFTER, &[]))
            .collect::<Result<_, _>>()?;
        let first = &results[0];
        let case = format!(
            "Bingham slump 2D (τ_y = {} Pa, a = τ_y/ρg = {} mm, K + mτ_y = {:.0e} Pa·s)",
            first.yield_stress,
            first.a * 1e3,
            first.plug_viscosity
        );
        let case = case.as_str();
        let mut rows = Vec::new();
        for r in &results {
            let l = r.spacing;
            let p = &r.profile;
            let res = format!(
                "l = {:.2e} ({} fluid), layer h_max = {:.0} l",
                l,
                r.fluid_particles,
                r.layer_height / l
            );
            let part = format!(
                "x = {:.0}–{:.0} l ({} samples, h ≥ {SLUMP_MIN_HEIGHT} l, ≥ {SLUMP_WALL_GAP} l from the wall)",
                p.compared.0 / l,
                p.compared.1 / l,
                p.compared_count
            );
            rows.push(row(
                case,
                format!("is it shallow? final h_max / x_f (from {SLUMP_WALL_GAP} l off the wall)"),
                "≲ 0.2–0.3",
                format!("{:.3}", r.layer_height / p.front),
                "—",
                res.clone(),
                command,
            ));
            rows.push(
                row(
                    case,
                    format!("final surface h(x), L2 rel. over {part}; RMS of h − law in l"),
                    format!("√(2a(x_f − x)), x_f = {:.1} l measured", p.front / l),
                    format!("{}; {:.2} l", pct(p.error), p.rms_in_l),
                    format!("{:.2} l", p.rms_in_l),
                    res.clone(),
                    command,
                )
                .at_most(
                    &[p.rms_in_l],
                    SLUMP_RMS_LIMIT,
                    format!("RMS ≤ {SLUMP_RMS_LIMIT} l"),
                ),
            );
            rows.push(row(
                case,
                "τ_y implied by the least-squares line h² = 2a(x_f − x) (a, x_f free): over the compared part; its x_f; over its front half (x ≥ x_f/2)",
                format!("τ_y = {} Pa; x_f measured", r.yield_stress),
                format!(
                    "{:.1} Pa; x_f = {:.1} l; {:.1} Pa",
                    p.fitted_a * r.yield_stress / r.a,
                    p.fitted_front / l,
                    p.fitted_a_front_half * r.yield_stress / r.a
                ),
                pct(p.fitted_a / r.a - 1.0),
                res.clone(),
                command,
            ));
            // The regularised plug is a fluid of viscosity K + mτ_y: driven by at most the
            // hydrostatic head ρ g h over h it creeps at u_c ~ ρ g h² / (K + mτ_y), with h the
            // tallest material (the film the wall holds included: it drains fastest).
            let rho_g = r.yield_stress / r.a;
            let creep = rho_g * r.final_height * r.final_height / r.plug_viscosity;
            let shift_limit = 1.0 + creep * r.after / l;
            // A run that never stopped, or ended before the interval was over, checked nothing.
            let shift_in_l = if r.after >= 0.99 * SLUMP_AFTER {
                r.after_front_shift / l
            } else {
                f64::NAN
            };
            rows.push(
                row(
                    case,
                    format!(
                        "stopped stays stopped: front shift over {:.1} s after the stop (KE < {SLUMP_STOP_DECAY:.0e} of its peak at t = {:.2} s), in l",
                        r.after, r.stop_time
                    ),
                    "0 (creep u_c T)",
                    format!("{shift_in_l:.2} l"),
                    format!("{shift_in_l:.2} l"),
                    res.clone(),
                    command,
                )
                .at_most(
                    &[shift_in_l.abs()],
                    shift_limit,
                    format!("|·| ≤ 1 l + u_c T = {shift_limit:.2} l"),
                ),
            );
            rows.push(
                row(
                    case,
                    "max speed after the stop (the plug creeps: it is a fluid of viscosity K + mτ_y)",
                    format!("u_c = ρgh_top²/(K + mτ_y) = {creep:.1e} m/s, h_top = {:.0} l", r.final_height / l),
                    format!("{:.1e} m/s (peak {:.2} m/s)", r.after_max_speed, r.peak_speed),
                    format!("{:.2} u_c", r.after_max_speed / creep),
                    res.clone(),
                    command,
                )
                .at_most(&[r.after_max_speed / creep], 1.0, "≤ u_c"),
            );
            rows.push(row(
                case,
                "CG iterations per step: mean (max); largest μ_max/μ_min of the fluid",
                "—",
                format!(
                    "{:.1} ({}); {:.1e}",
                    r.mean_iterations, r.max_iterations, r.viscosity_ratio
                ),
                "—",
                res,
                command,
            ));
        }
        if results.len() > 1 {
            let h: Vec<f64> = results.iter().map(|r| r.spacing).collect();
            let errs: Vec<f64> = results.iter().map(|r| r.profile.error).collect();
            let orders = observed_orders(&h, &errs);
            rows.push(row(
                case,
                "observed order of the final-surface L2 error",
                "—",
                orders
                    .iter()
                    .map(|o| format!("{o:.2}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                "—",
                h.iter()
                    .map(|l| format!("{l:.2e}"))
                    .collect::<Vec<_>>()
                    .join(" → "),
                command,
            ));
        }
        let mut profile_lines = Vec::new();
        let mut history_lines = Vec::new();
        let mut series = Vec::new();
        for r in &results {
            for s in &r.profile.samples {
                profile_lines.push(format!("{:e},{:e},{:e},{:e}", r.spacing, s.0, s.1, s.2));
            }
            for h in &r.history {
                history_lines.push(format!(
                    "{:e},{:e},{:e},{:e},{:e}",
                    r.spacing, h.0, h.1, h.2, h.3
                ));
            }
            series.push(Series::markers(
                format!("surface, l = {:.2e} m", r.spacing),
                r.profile.samples.iter().map(|s| (s.0, s.1)).collect(),
            ));
            let front = r.profile.front;
            series.push(Series::line(
                format!("law, x_f = {:.3} m measured", front),
                (0..=200)
                    .map(|k| {
                        let x = front * k as f64 / 200.0;
                        (x, slump_law(x, front, r.a))
                    })
                    .collect(),
            ));
        }
        write_csv(
            &out.join("bingham_slump_profiles.csv"),
            "spacing,x,h,law",
            &profile_lines,
        )?;
        write_csv(
            &out.join("bingham_slump_history.csv"),
            "spacing,time,kinetic_energy,max_speed,front_x",
            &history_lines,
        )?;
        plot(
            quick,
            &out.join("bingham_slump_final.png"),
            &format!("{case}: final surface"),
            "x (m)",
            "h (m)",
            &series,
        )?;
        Ok(rows)
    }
}

/// H/H_c of `bingham-film` (the tilt sets H_c; H = 20 l): two below the threshold, three above
/// (the second and fourth with `--quick`).
const FILM_RATIOS: [f64; 5] = [0.5, 0.8, 1.25, 2.0, 3.0];
/// From this H/H_c on the plug speed is checked against the analytic one. Closer to H_c the
/// yielded layer H − H_c is within a pair length h_v = 3.5 l of the floor (4 l at 1.25 H_c)
/// and the film decelerates for as long as it is run (docs/validation.md, "Diagnosis: a
/// Bingham film on an incline"): those rows are the diagnosis, informational.
const FILM_CHECKED_FROM: f64 = 2.0;
/// Bound on |plug speed / analytic − 1| from [`FILM_CHECKED_FROM`] H_c on: measured −2.9 %
/// (2 H_c) and +1.0 % (3 H_c), the speed oscillating by ±5 % as the sheared lattice passes
/// the floor; a threshold 10 % high moves u_p by (1 − 0.1 H_c/Y)² − 1 = −19 % at 2 H_c, a K
/// 10 % high by −9 %.
const FILM_SPEED_LIMIT: f64 = 0.08;
/// Bound on |surface speed / regularised creep − 1| below H_c: measured +13.2 % and +12.8 %,
/// the lattice factor and the wall slip of a Newtonian film ((1 + 0.64 l/H)²/0.9404 − 1 =
/// +13.3 %); a plug viscosity off by 10 % moves it by 10 %.
const FILM_CREEP_LIMIT: f64 = 0.2;

/// `bingham-film`: a uniform Bingham layer on a no-slip floor under tilted gravity, the yield
/// criterion next to a wall. Its plug speed against ρ g sinθ (H − H_c)²/(2K) for H around
/// H_c = τ_y/(ρ g sinθ) (below H_c against the creep of the regularised law), and the threshold
/// the speeds imply. Writes `bingham_film_speeds.csv`.
pub struct BinghamFilm;

impl ValidationFamily for BinghamFilm {
    fn name(&self) -> &'static str {
        "bingham-film"
    }

    fn run(&self, quick: bool, out: &Path) -> Result<Vec<Row>, MphError> {
        let command = &self.command(quick);
        let ratios: Vec<f64> = if quick {
            vec![FILM_RATIOS[1], FILM_RATIOS[3]]
        } else {
            FILM_RATIOS.to_vec()
        };
        let results: Vec<FilmResult> = ratios
            .iter()
            .map(|&r| run_film(r, 20, &[]))
            .collect::<Result<_, _>>()?;
        let case = "Bingham film on an incline (H = 0.01 m, τ_y = 25 Pa, K + mτ_y = 5e5 Pa·s, floor μ = K + mτ_y)";
        let mut rows = Vec::new();
        let mut lines = Vec::new();
        for r in &results {
            let res = format!("H/H_c = {}, l = H/{}", r.ratio, r.across);
            let measured = format!(
                "{:.3e} m/s ({:.3e}–{:.3e})",
                r.speed, r.speed_min, r.speed_max
            );
            if r.analytic > 0.0 {
                let rel = r.speed / r.analytic - 1.0;
                let speed = row(
                    case,
                    "plug speed, mean over the second half of the run (range)",
                    format!("ρg sinθ (H − H_c)²/(2K) = {:.3e} m/s", r.analytic),
                    measured,
                    pct(rel),
                    res.clone(),
                    command,
                );
                rows.push(if r.ratio >= FILM_CHECKED_FROM {
                    speed.at_most(
                        &[rel.abs()],
                        FILM_SPEED_LIMIT,
                        at_most_pct(FILM_SPEED_LIMIT),
                    )
                } else {
                    speed
                });
                rows.push(row(
                    case,
                    "threshold implied by the plug speed, H − √(2Ku/(ρg sinθ)), / H_c",
                    "1",
                    format!("{:.3}", r.threshold),
                    pct(r.threshold - 1.0),
                    res.clone(),
                    command,
                ));
            } else {
                let rel = r.speed / r.regularised - 1.0;
                rows.push(
                    row(
                        case,
                        "surface speed below H_c (the regularised plug creeps)",
                        format!("0 (Bingham); regularised law: {:.3e} m/s", r.regularised),
                        measured,
                        pct(rel),
                        res.clone(),
                        command,
                    )
                    .at_most(
                        &[rel.abs()],
                        FILM_CREEP_LIMIT,
                        at_most_pct(FILM_CREEP_LIMIT),
                    ),
                );
            }
            rows.push(row(
                case,
                "CG iterations per step, mean",
                "—",
                format!("{:.1}", r.mean_iterations),
                "—",
                res,
                command,
            ));
            lines.push(format!(
                "{},{},{:e},{:e},{:e},{:e},{:e},{:e}",
                r.ratio,
                r.across,
                r.speed,
                r.speed_min,
                r.speed_max,
                r.analytic,
                r.regularised,
                r.threshold
            ));
        }
        write_csv(
            &out.join("bingham_film_speeds.csv"),
            "ratio,across,speed,speed_min,speed_max,analytic,regularised,threshold",
            &lines,
        )?;
        Ok(rows)
    }
}
