//! `capillary`: surface tension on a 2D viscous square relaxing to a disc at three spacings
//! (two with `--quick`): Laplace pressure against σ/R (error and observed order), mode-4 decay
//! rate against γ₄ = 2σ/(μR) (held to a tolerance at R ≥ 40 l, falling with l below), the
//! energy budget, and the final surface energy against 2πRσ; and (not with `--quick`) the
//! Laplace pressure 2σ/R of a lattice-filled 3D sphere at R = 10, 12, 14 l. Writes
//! `capillary.csv`, `capillary_sphere.csv` and `capillary.png`.

use super::ValidationFamily;
use crate::error::MphError;
use crate::validation::capillary::{run_capillary, run_sphere, CapillaryResult, FIT_WINDOW};
use crate::validation::chart::Series;
use crate::validation::measure::observed_orders;
use crate::validation::output::{plot, write_csv};
use crate::validation::table::{at_most_pct, pct, row, Row};
use std::path::Path;

/// Laplace pressure tolerance (relative): the reference constants make the flat-surface
/// tension 1.1–1.5 % above nominal (by face), and the error does not fall with l at fixed R
/// (measured 1.8–2.3 % at R = 10–40 l).
const LAPLACE_TOL: f64 = 0.05;
/// Mode-4 rate tolerance (relative) at R ≥ 40 l: the Stokes-limit rate is for Oh → ∞ (here
/// Oh ≈ 9) and infinitesimal amplitude. Coarser discs decay markedly slower (the surface
/// layer, 2 h_a thick, is a large part of them): their rows are the resolution study, with
/// the check that the error falls.
const GAMMA_TOL: f64 = 0.10;
/// The disc radius in spacings from which the mode-4 rate is held to [`GAMMA_TOL`].
const GAMMA_RESOLVED: f64 = 40.0;
/// The 3D sphere's radius (m) and its resolutions R/l (full set only: the finest costs
/// minutes).
const SPHERE_RADIUS: f64 = 0.01;
const SPHERE_RESOLUTIONS: [f64; 3] = [10.0, 12.0, 14.0];
/// Energy budget: explicit surface forces close it to O(Δt).
const BUDGET_TOL: f64 = 0.02;

fn res(r: &CapillaryResult) -> String {
    format!("R = {:.1} l, l = {:.1e}", r.radius / r.spacing, r.spacing)
}

/// The `capillary` family.
pub struct Capillary;

impl ValidationFamily for Capillary {
    fn name(&self) -> &'static str {
        "capillary"
    }

    fn run(&self, quick: bool, out: &Path) -> Result<Vec<Row>, MphError> {
        let command = &self.command(quick);
        let spacings: &[f64] = if quick {
            &[1e-3, 5e-4]
        } else {
            &[1e-3, 5e-4, 2.5e-4]
        };
        let case = "capillary square → disc 2D";
        let mut results = Vec::new();
        for &l in spacings {
            results.push(run_capillary(&[format!("spacing={l:e}")])?);
        }
        let mut rows = Vec::new();
        let errors: Vec<f64> = results
            .iter()
            .map(|r| (r.core_pressure - r.laplace).abs() / r.laplace)
            .collect();
        for (r, e) in results.iter().zip(&errors) {
            rows.push(
                row(
                    case,
                    format!(
                        "Laplace pressure: mean Ψ within R − 2h_a ({} particles)",
                        r.core_count
                    ),
                    format!("σ/R = {:.1} Pa", r.laplace),
                    format!("{:.1} Pa", r.core_pressure),
                    pct(*e),
                    res(r),
                    command,
                )
                .at_most(&[*e], LAPLACE_TOL, at_most_pct(LAPLACE_TOL)),
            );
        }
        let h: Vec<f64> = results.iter().map(|r| r.spacing).collect();
        let orders = observed_orders(&h, &errors);
        rows.push(row(
            case,
            "Laplace pressure: observed order of the error",
            "—",
            orders
                .iter()
                .map(|o| format!("{o:.2}"))
                .collect::<Vec<_>>()
                .join(", "),
            "—",
            format!("l = {h:?}"),
            command,
        ));
        let gamma_errors: Vec<f64> = results
            .iter()
            .map(|r| (r.gamma4 - r.gamma4_exact).abs() / r.gamma4_exact)
            .collect();
        for (r, &e) in results.iter().zip(&gamma_errors) {
            let line = row(
                case,
                format!(
                    "mode-4 decay rate (fit of the 4-fold moment from {:.0} % to {:.0} %)",
                    100.0 * FIT_WINDOW.1,
                    100.0 * FIT_WINDOW.0
                ),
                format!("γ₄ = 2σ/(μR) = {:.2} /s", r.gamma4_exact),
                format!("{:.2} /s", r.gamma4),
                pct(e),
                res(r),
                command,
            );
            rows.push(if r.radius / r.spacing >= GAMMA_RESOLVED {
                line.at_most(&[e], GAMMA_TOL, at_most_pct(GAMMA_TOL))
            } else {
                line
            });
        }
        // The error must fall with every refinement: ratios e_{k+1}/e_k below 1.
        let falls: Vec<f64> = gamma_errors.windows(2).map(|w| w[1] / w[0]).collect();
        rows.push(
            row(
                case,
                "mode-4 decay rate: error ratio at each halving of l",
                "< 1",
                falls
                    .iter()
                    .map(|f| format!("{f:.2}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                "—",
                format!("l = {h:?}"),
                command,
            )
            .within(&falls, 0.0, 0.999, "each < 1"),
        );
        for r in &results {
            rows.push(
                row(
                    case,
                    "energy budget |E(T) + dissipated − E(0)| / surface energy released",
                    "0",
                    pct(r.budget_error),
                    pct(r.budget_error),
                    res(r),
                    command,
                )
                .at_most(&[r.budget_error], BUDGET_TOL, at_most_pct(BUDGET_TOL)),
            );
        }
        for r in &results {
            rows.push(row(
                case,
                "surface energy: start / 4Lσ, end / 2πRσ",
                "1.011 (flat ⟨10⟩ face), 1",
                format!(
                    "{:.4}, {:.4}",
                    // The square's side is L = √π R.
                    r.surface_start / (4.0 * std::f64::consts::PI.sqrt() * r.radius * r.sigma),
                    r.surface_end / r.surface_circle
                ),
                "—",
                res(r),
                command,
            ));
        }
        if !quick {
            let case3 = "capillary sphere 3D (lattice-filled)";
            let mut spheres = Vec::new();
            for n in SPHERE_RESOLUTIONS {
                spheres.push(run_sphere(
                    SPHERE_RADIUS,
                    SPHERE_RADIUS / n,
                    &out.join("capillary_sphere"),
                    &[],
                )?);
            }
            let errors: Vec<f64> = spheres
                .iter()
                .map(|s| (s.core_pressure - s.laplace) / s.laplace)
                .collect();
            for (s, e) in spheres.iter().zip(&errors) {
                rows.push(
                    row(
                        case3,
                        format!(
                            "Laplace pressure: mean Ψ within R − 2h_a ({} particles), t = {:.2} s",
                            s.core_count,
                            s.history.last().map_or(0.0, |h| h.0)
                        ),
                        format!("2σ/R = {:.1} Pa", s.laplace),
                        format!("{:.1} Pa", s.core_pressure),
                        format!("{:+.2} %", 100.0 * e),
                        format!("R = {:.1} l, l = {:.2e}", s.radius / s.spacing, s.spacing),
                        command,
                    )
                    .at_most(&[e.abs()], LAPLACE_TOL, at_most_pct(LAPLACE_TOL)),
                );
            }
            let h: Vec<f64> = spheres.iter().map(|s| s.spacing).collect();
            let abs: Vec<f64> = errors.iter().map(|e| e.abs()).collect();
            rows.push(row(
                case3,
                "Laplace pressure: observed order of |error|",
                "—",
                observed_orders(&h, &abs)
                    .iter()
                    .map(|o| format!("{o:.2}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                "—",
                format!("R/l = {SPHERE_RESOLUTIONS:?}"),
                command,
            ));
            let mut lines = Vec::new();
            for s in &spheres {
                for &(t, p) in &s.history {
                    lines.push(format!("{:e},{t:e},{p:e},{:e}", s.spacing, s.laplace));
                }
            }
            write_csv(
                &out.join("capillary_sphere.csv"),
                "spacing,time,core_pressure,laplace",
                &lines,
            )?;
        }
        let mut lines = Vec::new();
        let mut moments = Vec::new();
        for r in &results {
            for &(t, m4, es) in &r.history {
                lines.push(format!("{:e},{t:e},{m4:e},{es:e}", r.spacing));
            }
            moments.push(Series::line(
                format!("M₄/M₄(0), {}", res(r)),
                r.history
                    .iter()
                    .filter(|h| h.1 > 1e-4)
                    .map(|h| (h.0, h.1.log10()))
                    .collect(),
            ));
        }
        if let Some(r) = results.last() {
            moments.push(Series::line(
                "exp(−γ₄ t), γ₄ = 2σ/(μR)",
                r.history
                    .iter()
                    .map(|h| (h.0, -r.gamma4_exact * h.0 / std::f64::consts::LN_10))
                    .filter(|p| p.1 > -4.0)
                    .collect(),
            ));
        }
        write_csv(
            &out.join("capillary.csv"),
            "spacing,time,moment4_ratio,surface_energy",
            &lines,
        )?;
        plot(
            quick,
            &out.join("capillary.png"),
            "Viscous square → disc under surface tension: 4-fold moment",
            "t (s)",
            "log10 M₄/M₄(0)",
            &moments,
        )?;
        Ok(rows)
    }
}
