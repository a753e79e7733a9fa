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
    run_viscoplastic, ViscoplasticFlow, ViscoplasticResult, WALL_SLIP,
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
