//! `mph validate`: runs the validation cases, writes their CSV files and plots, and returns
//! the table of `docs/validation.md` (every number in it comes from here).

use super::analytic::HUPPERT_PREFACTOR;
use super::channel::{run_channel, ChannelFlow, ChannelResult, CHANNEL_HEIGHT};
use super::chart::{chart, Series};
use super::dam_break::{
    huppert_fit, max_difference, run_dam_break, run_dam_break_2d, DamBreakRun, DAM_BREAK_3D_CASE,
    DAM_BREAK_3D_FILE, GRAVITY_CURRENT_CASE, GRAVITY_CURRENT_FILE,
};
use super::hydrostatic::{run_hydrostatic, HydrostaticResult};
use super::measure::observed_orders;
use crate::error::{InputError, MphError, RunError};
use crate::io::atomic::write_atomic;
use std::io::Write;
use std::path::{Path, PathBuf};

/// The case families `mph validate --case NAME` knows, in the order `all` runs them.
pub const VALIDATION_CASES: &[&str] = &[
    "hydrostatic",
    "poiseuille",
    "couette",
    "energy",
    "dam-break",
    "gravity-current",
    "drum",
];

/// One row of the validation table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub case: String,
    pub quantity: String,
    pub reference: String,
    pub value: String,
    pub error: String,
    pub resolution: String,
    pub command: String,
}

impl Row {
    pub fn markdown_header() -> &'static str {
        "| case | quantity | reference | value | error | resolution | command |\n|---|---|---|---|---|---|---|"
    }

    pub fn markdown(&self) -> String {
        // A `|` inside a cell (|u|, |ΔE|) would end the cell.
        let e = |s: &str| s.replace('|', "\\|");
        format!(
            "| {} | {} | {} | {} | {} | {} | `{}` |",
            e(&self.case),
            e(&self.quantity),
            e(&self.reference),
            e(&self.value),
            e(&self.error),
            e(&self.resolution),
            self.command
        )
    }
}

#[derive(Debug, Clone)]
pub struct ValidateOptions {
    /// Names from [`VALIDATION_CASES`], or `all`.
    pub cases: Vec<String>,
    /// Coarser / shorter versions (the ones `cargo test` also checks).
    pub quick: bool,
    pub out_dir: PathBuf,
}

fn row(
    case: &str,
    quantity: impl Into<String>,
    reference: impl Into<String>,
    value: impl Into<String>,
    error: impl Into<String>,
    resolution: impl Into<String>,
    command: &str,
) -> Row {
    Row {
        case: case.into(),
        quantity: quantity.into(),
        reference: reference.into(),
        value: value.into(),
        error: error.into(),
        resolution: resolution.into(),
        command: command.into(),
    }
}

fn pct(v: f64) -> String {
    format!("{:.2} %", 100.0 * v)
}

fn io_error(path: &Path, e: impl std::fmt::Display) -> MphError {
    MphError::Run(RunError::new(format!(
        "could not write {}: {e}",
        path.display()
    )))
}

fn write_csv(path: &Path, header: &str, lines: &[String]) -> Result<(), MphError> {
    write_atomic(path, |w| {
        writeln!(w, "{header}")?;
        for l in lines {
            writeln!(w, "{l}")?;
        }
        Ok(())
    })
    .map_err(|e| io_error(path, e))
}

fn plot(path: &Path, title: &str, x: &str, y: &str, series: &[Series]) -> Result<(), MphError> {
    chart(path, title, x, y, series).map_err(|e| io_error(path, e))
}

/// Runs the selected cases; returns the table rows.
pub fn run_validate(opts: &ValidateOptions) -> Result<Vec<Row>, MphError> {
    let mut selected: Vec<&str> = Vec::new();
    for name in &opts.cases {
        if name == "all" {
            selected.extend_from_slice(VALIDATION_CASES);
        } else if let Some(n) = VALIDATION_CASES.iter().find(|n| *n == name) {
            selected.push(n);
        } else {
            return Err(MphError::Input(InputError::new(
                "--case",
                Some(name),
                format!(
                    "unknown validation case, expected all or one of: {}",
                    VALIDATION_CASES.join(", ")
                ),
            )));
        }
    }
    std::fs::create_dir_all(&opts.out_dir).map_err(|e| io_error(&opts.out_dir, e))?;
    let mut rows = Vec::new();
    for name in selected {
        let quick = if opts.quick { " --quick" } else { "" };
        let command = format!("mph validate --case {name}{quick}");
        let out = &opts.out_dir;
        rows.extend(match name {
            "hydrostatic" => hydrostatic(out, opts.quick, &command)?,
            "poiseuille" => channel(ChannelFlow::Poiseuille, out, opts.quick, &command)?,
            "couette" => channel(ChannelFlow::Couette, out, opts.quick, &command)?,
            "energy" => energy(out, opts.quick, &command)?,
            "dam-break" => dam_break_convergence(out, opts.quick, &command)?,
            "gravity-current" => gravity_current(out, opts.quick, &command)?,
            "drum" => drum(out, &command)?,
            _ => unreachable!("names come from VALIDATION_CASES"),
        });
    }
    Ok(rows)
}

fn hydrostatic_rows(r: &HydrostaticResult, command: &str, rows: &mut Vec<Row>) {
    let case = format!("hydrostatic tank {}D", r.dim);
    let res = format!("H = {} l, l = {:.0e}", r.depth_layers, r.spacing);
    rows.push(row(
        &case,
        "Ψ vs ρg(H−y), single interior particles, L2 rel.",
        "ρg(H−y)",
        pct(r.raw_error),
        pct(r.raw_error),
        res.clone(),
        command,
    ));
    rows.push(row(
        &case,
        "Ψ, layer means averaged over 2 adjacent layers, L2 rel.",
        "ρg(H−y)",
        pct(r.layer_error),
        pct(r.layer_error),
        res.clone(),
        command,
    ));
    rows.push(row(
        &case,
        "odd–even layer offset of Ψ (mean amplitude)",
        "0",
        format!("{:.3} ρgl", r.odd_even),
        format!("{:.3} ρgl", r.odd_even.abs()),
        res.clone(),
        command,
    ));
    rows.push(row(
        &case,
        "spurious velocity max|u|/√(gH) at the end (peak during settling)",
        "0",
        format!("{:.2e} ({:.2e})", r.final_speed, r.peak_speed),
        format!("{:.2e}", r.final_speed),
        res,
        command,
    ));
}

fn hydrostatic(out: &Path, quick: bool, command: &str) -> Result<Vec<Row>, MphError> {
    let spacings: &[f64] = if quick { &[1e-3] } else { &[2e-3, 1e-3, 5e-4] };
    let mut rows = Vec::new();
    let mut lines = Vec::new();
    let mut series = Vec::new();
    for &l in spacings {
        let r = run_hydrostatic::<2>(&[format!("spacing={l:e}")])?;
        hydrostatic_rows(&r, command, &mut rows);
        for p in &r.profile {
            lines.push(format!("2,{l:e},{},{},{}", p.0, p.1, p.2));
        }
        series.push(Series::markers(
            format!("2D, H = {} l (layer means)", r.depth_layers),
            r.profile.iter().map(|p| (p.1, p.0)).collect(),
        ));
        if l == 1e-3 {
            series.push(Series::line(
                "ρ g (H − y), 2D",
                r.profile.iter().map(|p| (p.2, p.0)).collect(),
            ));
        }
    }
    let r3 = run_hydrostatic::<3>(&[])?;
    hydrostatic_rows(&r3, command, &mut rows);
    for p in &r3.profile {
        lines.push(format!("3,{:e},{},{},{}", r3.spacing, p.0, p.1, p.2));
    }
    series.push(Series::markers(
        format!("3D, H = {} l (layer means)", r3.depth_layers),
        r3.profile.iter().map(|p| (p.1, p.0)).collect(),
    ));
    series.push(Series::line(
        "ρ g (H − z), 3D",
        r3.profile.iter().map(|p| (p.2, p.0)).collect(),
    ));
    write_csv(
        &out.join("hydrostatic.csv"),
        "dimension,spacing,y,pressure_layer_mean,exact",
        &lines,
    )?;
    plot(
        &out.join("hydrostatic.png"),
        "Hydrostatic tank: pressure vs height after settling (t = 0.2 s)",
        "Ψ (Pa)",
        "height y (m)",
        &series,
    )?;
    Ok(rows)
}

fn channel(
    flow: ChannelFlow,
    out: &Path,
    quick: bool,
    command: &str,
) -> Result<Vec<Row>, MphError> {
    let across: &[usize] = if quick { &[10, 20] } else { &[10, 20, 40] };
    let results: Vec<ChannelResult> = across
        .iter()
        .map(|&n| run_channel(flow, n, &[]))
        .collect::<Result<_, _>>()?;
    let name = flow.name();
    let case = match flow {
        ChannelFlow::Poiseuille => "Poiseuille (periodic x)",
        ChannelFlow::Couette => "Couette (moving wall, periodic x)",
    };
    let factor = results[0].lattice_factor;
    let mut rows = Vec::new();
    let mut lines = Vec::new();
    for r in &results {
        let s = r.steady();
        let res = format!("{} across, l = H/{}", r.across, r.across);
        rows.push(row(
            case,
            format!("steady u_x(y), L2 rel. (t = {:.3} s)", s.time),
            "analytic, ν",
            pct(s.error),
            pct(s.error),
            res.clone(),
            command,
        ));
        rows.push(row(
            case,
            "steady u_x(y), L2 rel.",
            format!("analytic, ν_eff = {factor:.4} ν"),
            pct(s.error_effective),
            pct(s.error_effective),
            res.clone(),
            command,
        ));
        if flow == ChannelFlow::Poiseuille {
            // Effective no-slip position from the centre speed: u_c = g (H/2 + δ)² / (2 ν_eff).
            let uc = s.profile.iter().map(|p| p.1).fold(0.0, f64::max);
            let ua = s.profile.iter().map(|p| p.3).fold(0.0, f64::max);
            let g_over_nu = 8.0 * ua / (CHANNEL_HEIGHT * CHANNEL_HEIGHT);
            let delta = (2.0 * uc / g_over_nu).sqrt() - 0.5 * CHANNEL_HEIGHT;
            rows.push(row(
                case,
                "effective wall slip δ (u_c = g(H/2+δ)²/2ν_eff)",
                "0",
                format!("{:.3} l", delta / r.spacing),
                format!("{:.3} l", delta / r.spacing),
                res.clone(),
                command,
            ));
        }
        for snap in &r.snapshots {
            if snap.time < s.time {
                rows.push(row(
                    case,
                    format!("start-up u_x(y, t = {:.1} ms), L2 rel.", 1e3 * snap.time),
                    "series, ν (ν_eff)",
                    format!("{} ({})", pct(snap.error), pct(snap.error_effective)),
                    pct(snap.error),
                    res.clone(),
                    command,
                ));
            }
            for p in &snap.profile {
                lines.push(format!(
                    "{},{},{},{},{},{}",
                    r.across, snap.time, p.0, p.1, p.2, p.3
                ));
            }
        }
        rows.push(row(
            case,
            "cross-flow max|u_y| / max|u_x| at the end",
            "0",
            format!("{:.2e}", r.cross_flow),
            format!("{:.2e}", r.cross_flow),
            res,
            command,
        ));
    }
    let h: Vec<f64> = results.iter().map(|r| r.spacing).collect();
    for (label, errs) in [
        (
            "ν",
            results.iter().map(|r| r.steady().error).collect::<Vec<_>>(),
        ),
        (
            "ν_eff",
            results
                .iter()
                .map(|r| r.steady().error_effective)
                .collect::<Vec<_>>(),
        ),
    ] {
        let orders = observed_orders(&h, &errs);
        let text: Vec<String> = orders.iter().map(|o| format!("{o:.2}")).collect();
        rows.push(row(
            case,
            format!("observed order of the steady L2 error vs analytic with {label}"),
            "—",
            text.join(", "),
            "—",
            across
                .iter()
                .map(|n| n.to_string())
                .collect::<Vec<_>>()
                .join(" → "),
            command,
        ));
    }
    write_csv(
        &out.join(format!("{name}_profiles.csv")),
        "across,time,y,u_x,analytic,analytic_nu_eff",
        &lines,
    )?;
    let mut series = Vec::new();
    for r in &results {
        series.push(Series::markers(
            format!("{} across", r.across),
            r.steady().profile.iter().map(|p| (p.1, p.0)).collect(),
        ));
    }
    let finest = results.last().expect("results");
    series.push(Series::line(
        "analytic (ν)",
        finest.steady().profile.iter().map(|p| (p.2, p.0)).collect(),
    ));
    series.push(Series::line(
        format!("analytic (ν_eff = {factor:.3} ν)"),
        finest.steady().profile.iter().map(|p| (p.3, p.0)).collect(),
    ));
    plot(
        &out.join(format!("{name}_steady.png")),
        &format!("{case}: steady profile"),
        "u_x (m/s)",
        "y (m)",
        &series,
    )?;
    let mut series = Vec::new();
    for snap in &finest.snapshots {
        series.push(Series::markers(
            format!("t = {:.1} ms ({} across)", 1e3 * snap.time, finest.across),
            snap.profile.iter().map(|p| (p.1, p.0)).collect(),
        ));
        series.push(Series::line(
            format!("series, t = {:.1} ms", 1e3 * snap.time),
            snap.profile.iter().map(|p| (p.2, p.0)).collect(),
        ));
    }
    plot(
        &out.join(format!("{name}_startup.png")),
        &format!("{case}: start-up from rest"),
        "u_x (m/s)",
        "y (m)",
        &series,
    )?;
    let conv = |f: &dyn Fn(&ChannelResult) -> f64| -> Vec<(f64, f64)> {
        results
            .iter()
            .map(|r| ((r.across as f64).log10(), f(r).log10()))
            .collect()
    };
    plot(
        &out.join(format!("{name}_convergence.png")),
        &format!("{case}: steady-profile error vs resolution"),
        "log10(particles across)",
        "log10(L2 relative error)",
        &[
            Series::line("vs analytic (ν)", conv(&|r| r.steady().error)),
            Series::line("vs analytic (ν_eff)", conv(&|r| r.steady().error_effective)),
        ],
    )?;
    Ok(rows)
}

fn energy_rows(run: &DamBreakRun, case: &str, command: &str, rows: &mut Vec<Row>) {
    let last = run.samples.last().expect("samples");
    let e0 = run.initial_energy();
    let residual = run.residual(last);
    let worst = run
        .samples
        .iter()
        .map(|s| run.residual(s).abs())
        .fold(0.0, f64::max);
    let res = format!("l = {:.0e}, {} fluid", run.spacing, run.fluid);
    rows.push(row(
        case,
        format!(
            "E(t) + dissipated − E(0) at t = {:.2} s, / dissipated",
            last.time
        ),
        "0",
        format!("{:.3e} J", residual),
        pct(residual.abs() / last.dissipated),
        res.clone(),
        command,
    ));
    rows.push(row(
        case,
        "worst |E + dissipated − E0| over the run, / E0",
        "0",
        format!("{worst:.3e} J"),
        pct(worst / e0),
        res.clone(),
        command,
    ));
    rows.push(row(
        case,
        "numerical dissipation E0 − E − dissipated, / (E0 − E) (< 0: E falls by less than the Rayleigh dissipation)",
        "0",
        format!("{:.3e} J", -residual),
        pct(-residual / (e0 - last.energy)),
        res.clone(),
        command,
    ));
    rows.push(row(
        case,
        "physical (Rayleigh) dissipation to the end, / E0",
        "—",
        format!("{:.3e} J", last.dissipated),
        pct(last.dissipated / e0),
        res,
        command,
    ));
}

fn energy(out: &Path, quick: bool, command: &str) -> Result<Vec<Row>, MphError> {
    let mut rows = Vec::new();
    let run2 = run_dam_break_2d(1e-3, 0.2)?;
    energy_rows(&run2, "energy budget, dam break 2D", command, &mut rows);
    let end3 = if quick { 0.05 } else { 0.2 };
    let run3 = run_dam_break::<3>(
        DAM_BREAK_3D_CASE,
        DAM_BREAK_3D_FILE,
        &[
            "spacing=2e-3".into(),
            "time_step=2e-3".into(),
            format!("end_time={end3}"),
        ],
        5,
    )?;
    energy_rows(&run3, "energy budget, dam break 3D", command, &mut rows);
    let mut lines = Vec::new();
    for (d, run) in [(2, &run2), (3, &run3)] {
        for s in &run.samples {
            lines.push(format!(
                "{d},{:e},{},{},{},{},{}",
                run.spacing,
                s.time,
                s.energy,
                s.dissipated,
                run.residual(s),
                s.front
            ));
        }
    }
    write_csv(
        &out.join("energy_budget.csv"),
        "dimension,spacing,time,mechanical_energy,dissipated,residual,front",
        &lines,
    )?;
    let e0 = run2.initial_energy();
    let pts = |f: &dyn Fn(&super::dam_break::Sample) -> f64| -> Vec<(f64, f64)> {
        run2.samples.iter().map(|s| (s.time, f(s) - e0)).collect()
    };
    plot(
        &out.join("energy_budget.png"),
        "Dam break 2D (l = 1e-3): energy budget, relative to E(0)",
        "t (s)",
        "J/m",
        &[
            Series::line("E(t) − E(0)", pts(&|s| s.energy)),
            Series::line("−dissipated(t)", pts(&|s| e0 - s.dissipated)),
            Series::line(
                "E + dissipated − E(0) (residual)",
                pts(&|s| s.energy + s.dissipated),
            ),
        ],
    )?;
    Ok(rows)
}

fn dam_break_convergence(out: &Path, quick: bool, command: &str) -> Result<Vec<Row>, MphError> {
    let (spacings, end): (&[f64], f64) = if quick {
        (&[2e-3, 1e-3], 0.2)
    } else {
        (&[1e-3, 5e-4, 2.5e-4], 0.2)
    };
    let runs: Vec<DamBreakRun> = spacings
        .iter()
        .map(|&l| run_dam_break_2d(l, end))
        .collect::<Result<_, _>>()?;
    let case = "dam break 2D convergence";
    let mut rows = Vec::new();
    for r in &runs {
        let last = r.samples.last().expect("samples");
        rows.push(row(
            case,
            format!("x_front, h at t = {:.2} s (volume edges)", last.time),
            "—",
            format!("{:.4} m, {:.4} m", last.front, last.height),
            "—",
            format!("l = {:.1e}", r.spacing),
            command,
        ));
    }
    for w in runs.windows(2) {
        let (df, dh) = max_difference(&w[0], &w[1]);
        rows.push(row(
            case,
            format!("max_t |Δx_front|, |Δh| to t = {end} s"),
            "→ 0",
            format!("{:.2e} m, {:.2e} m", df, dh),
            format!("{:.2} l, {:.2} l", df / w[0].spacing, dh / w[0].spacing),
            format!("l = {:.1e} vs {:.1e}", w[0].spacing, w[1].spacing),
            command,
        ));
    }
    let mut lines = Vec::new();
    let mut series = Vec::new();
    for r in &runs {
        for s in &r.samples {
            lines.push(format!(
                "{:e},{},{},{}",
                r.spacing, s.time, s.front, s.height
            ));
        }
        series.push(Series::line(
            format!("x_front, l = {:.1e}", r.spacing),
            r.samples.iter().map(|s| (s.time, s.front)).collect(),
        ));
        series.push(Series::line(
            format!("h, l = {:.1e}", r.spacing),
            r.samples.iter().map(|s| (s.time, s.height)).collect(),
        ));
    }
    write_csv(
        &out.join("dam_break_convergence.csv"),
        "spacing,time,front,height",
        &lines,
    )?;
    plot(
        &out.join("dam_break_convergence.png"),
        "Dam break 2D: front position and column height",
        "t (s)",
        "m",
        &series,
    )?;
    Ok(rows)
}

fn gravity_current(out: &Path, quick: bool, command: &str) -> Result<Vec<Row>, MphError> {
    // The case's own end time (20 s); --quick stops at 5 s.
    let set: Vec<String> = if quick {
        vec!["end_time=5".into()]
    } else {
        Vec::new()
    };
    let run = run_dam_break::<2>(GRAVITY_CURRENT_CASE, GRAVITY_CURRENT_FILE, &set, 10)?;
    let fit = huppert_fit(&run);
    let case = "viscous gravity current (Huppert 1982)";
    let res = format!("l = {:.0e}, t = {:.1} s", run.spacing, fit.time);
    let mut rows = vec![
        row(
            case,
            format!(
                "slope of log x_front vs log t over [{:.1}, {:.1}] s",
                fit.time / 2.0,
                fit.time
            ),
            "0.2",
            format!("{:.4}", fit.slope),
            format!("{:+.4}", fit.slope - 0.2),
            res.clone(),
            command,
        ),
        row(
            case,
            "prefactor x_front / (g A³ t/3ν)^{1/5} at the latest time",
            format!("{HUPPERT_PREFACTOR}"),
            format!("{:.4}", fit.prefactor),
            pct(fit.prefactor / HUPPERT_PREFACTOR - 1.0),
            res.clone(),
            command,
        ),
        row(
            case,
            "x_front at the latest time",
            format!("{:.4} m", fit.huppert_front),
            format!("{:.4} m", fit.front),
            pct(fit.front / fit.huppert_front - 1.0),
            res,
            command,
        ),
    ];
    let lines: Vec<String> = run
        .samples
        .iter()
        .map(|s| {
            let x_n =
                super::analytic::huppert_front(s.time, run.gravity, run.fluid_measure, run.nu);
            format!("{},{},{},{}", s.time, s.front, s.height, x_n)
        })
        .collect();
    write_csv(
        &out.join("gravity_current.csv"),
        "time,front,height,huppert_front",
        &lines,
    )?;
    let pts: Vec<(f64, f64)> = run
        .samples
        .iter()
        .filter(|s| s.time > 0.0)
        .map(|s| (s.time.log10(), s.front.log10()))
        .collect();
    let huppert: Vec<(f64, f64)> = run
        .samples
        .iter()
        .filter(|s| s.time >= 0.01)
        .map(|s| {
            let x = super::analytic::huppert_front(s.time, run.gravity, run.fluid_measure, run.nu);
            (s.time.log10(), x.log10())
        })
        .collect();
    plot(
        &out.join("gravity_current.png"),
        "Viscous gravity current: front vs time (log–log)",
        "log10 t (s)",
        "log10 x_front (m)",
        &[
            Series::line(format!("MPH-I, l = {:.0e}", run.spacing), pts),
            Series::line("Huppert: 1.411 (g A³ t / 3ν)^{1/5}", huppert),
        ],
    )?;
    rows.push(row(
        case,
        "area A (per unit width), ν",
        "—",
        format!("{:.3e} m², {:.3e} m²/s", run.fluid_measure, run.nu),
        "—",
        format!("l = {:.0e}", run.spacing),
        command,
    ));
    Ok(rows)
}

fn drum(out: &Path, command: &str) -> Result<Vec<Row>, MphError> {
    let r = super::drum::run_drum(&out.join("rotating_drum_2d"), &[])?;
    let case = "rotating drum 2D (rotating wall)";
    let res = format!(
        "R = {} l, {} fluid, t = {:.2} s",
        super::drum::DRUM_RADIUS / super::drum::DRUM_SPACING,
        r.fluid,
        r.time
    );
    let final_spin = r.spin_up.last().map(|s| s.1).unwrap_or(0.0);

    let rows = vec![
        row(
            case,
            "u vs ω × x, all fluid particles, L2 rel.",
            "ω × x",
            pct(r.error),
            pct(r.error),
            res.clone(),
            command,
        ),
        row(
            case,
            "u vs ω × x, r < R − 3l, L2 rel.",
            "ω × x",
            pct(r.error_interior),
            pct(r.error_interior),
            res.clone(),
            command,
        ),
        row(
            case,
            "fluid angular velocity Σ x×u / Σ|x|², / ω",
            "1",
            format!("{final_spin:.5}"),
            pct(final_spin - 1.0),
            res.clone(),
            command,
        ),
        row(
            case,
            "spin-up: decay rate of 1 − Ω/ω, / α₁²ν/R²",
            "1",
            format!("{:.3}", r.decay_rate_ratio),
            pct(r.decay_rate_ratio - 1.0),
            res,
            command,
        ),
    ];
    let lines: Vec<String> = r
        .spin_up
        .iter()
        .map(|s| format!("{},{}", s.0, s.1))
        .collect();
    write_csv(
        &out.join("drum_spin_up.csv"),
        "time,fluid_omega_over_omega",
        &lines,
    )?;
    let lines: Vec<String> = r
        .profile
        .iter()
        .map(|p| format!("{},{},{}", p.0, p.1, p.2))
        .collect();
    write_csv(&out.join("drum_profile.csv"), "r,u_theta,omega_r", &lines)?;
    plot(
        &out.join("drum.png"),
        "Rotating drum: azimuthal velocity at t = 0.02 s",
        "r (m)",
        "u_θ (m/s)",
        &[
            Series::markers(
                "MPH-I particles",
                r.profile.iter().map(|p| (p.0, p.1)).collect(),
            ),
            Series::line(
                "solid body ω r",
                r.profile.iter().map(|p| (p.0, p.2)).collect(),
            ),
        ],
    )?;
    plot(
        &out.join("drum_spin_up.png"),
        "Rotating drum: spin-up of the fluid",
        "t (s)",
        "fluid angular velocity / ω",
        &[Series::line("Σ x×u / Σ|x|² / ω", r.spin_up.clone())],
    )?;
    Ok(rows)
}
