//! "A user's first hour", item 10: `mph plot-scaling` keeps its files apart, `mph import`
//! recognises swapped arguments, and every plot shares one tick format per axis, a palette
//! that reads on white, real superscripts and reference lines in their samples' colour.

use crate::common;
use crate::common::mph;
use mph::cli::plot_scaling::scaling_series;
use mph::io::scaling_csv::{ScalingRow, SCALING_HEADER};
use mph::plot::{
    linear_ticks, log_ticks, source_names, superscripts, tick_labels, Stroke, PALETTE,
};
use mph::validation::chart::{legend, looks, Series};
use std::path::{Path, PathBuf};

fn temp_dir(name: &str) -> PathBuf {
    let d = common::temp_dir("first-hour", name);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn row(spacing: f64, solver: &str, iterations: usize) -> ScalingRow {
    ScalingRow {
        spacing,
        n_fluid: 100,
        unknowns: 200,
        solver: solver.into(),
        iterations,
        rel_residual: 1e-7,
        setup_seconds: 0.0,
        solve_seconds: 0.0,
        peak_rss_mb: 1.0,
        step: 1,
        converged: true,
    }
}

fn write_scaling_csv(path: &Path, rows: &[ScalingRow]) {
    let mut text = format!("{SCALING_HEADER}\n");
    for r in rows {
        text.push_str(&r.csv_line());
        text.push('\n');
    }
    std::fs::write(path, text).expect("write csv");
}

#[test]
fn scaling_series_are_one_per_file_and_solver() {
    let two_d = vec![
        row(1e-3, "cg", 500),
        row(1e-3, "mgcg", 100),
        row(5e-4, "cg", 900),
        row(5e-4, "mgcg", 120),
    ];
    let three_d = vec![row(2e-3, "cg", 400), row(1e-3, "cg", 800)];
    let series = scaling_series(&[("2d_t0".into(), two_d), ("3d_t0".into(), three_d)]);
    let labels: Vec<&str> = series.iter().map(|s| s.label.as_str()).collect();
    assert_eq!(labels, ["cg (2d_t0)", "mgcg (2d_t0)", "cg (3d_t0)"]);
    // The 2D and 3D cg lines are not merged: each has its own file's points only.
    assert_eq!(series[0].points, vec![(5e-4, 900.0), (1e-3, 500.0)]);
    assert_eq!(series[2].points, vec![(1e-3, 800.0), (2e-3, 400.0)]);
    assert_eq!((series[0].source, series[2].source), (0, 1));
    // One file: the legend is just the solver.
    let one = scaling_series(&[(String::new(), vec![row(1e-3, "cg", 5)])]);
    assert_eq!(one[0].label, "cg");
}

#[test]
fn source_names_come_from_file_stems_or_their_directories() {
    let p = |s: &str| PathBuf::from(s);
    assert_eq!(
        source_names(&[p("docs/scaling_2d_t0.2.csv"), p("docs/scaling_3d_t0.csv")]),
        ["2d_t0.2", "3d_t0"]
    );
    assert_eq!(
        source_names(&[p("out/a/scaling.csv"), p("out/b/scaling.csv")]),
        ["a/scaling", "b/scaling"]
    );
}

#[test]
fn plot_scaling_with_two_files_says_where_it_wrote() {
    let dir = temp_dir("plot-scaling");
    let (a, b) = (dir.join("scaling_2d.csv"), dir.join("scaling_3d.csv"));
    write_scaling_csv(&a, &[row(1e-3, "cg", 500), row(5e-4, "cg", 900)]);
    write_scaling_csv(&b, &[row(2e-3, "cg", 400), row(1e-3, "cg", 800)]);
    let png = dir.join("both.png");
    let o = mph(&[
        "plot-scaling",
        a.to_str().unwrap(),
        b.to_str().unwrap(),
        "--out",
        png.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        stdout.contains(&format!("mph: wrote {}", png.display())),
        "stdout: {stdout}"
    );
    assert!(stdout.contains("2 lines from 2 files"), "stdout: {stdout}");
    let bytes = std::fs::read(&png).expect("png written");
    assert_eq!(&bytes[1..4], b"PNG");
}

const DATA: &str = "cases/mph_implicit/dam_break_2d.data";
const GRID: &str = "cases/mph_implicit/dam_break_2d.grid";
const ORDER: &str = "the order is `mph import PARAMS.data PARTICLES.grid`";

fn import(data: &str, grid: &str, name: &str) -> (i32, String, PathBuf) {
    let out = temp_dir(name).join("imported");
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let (data, grid) = (root.join(data), root.join(grid));
    let o = mph(&[
        "import",
        data.to_str().unwrap(),
        grid.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    (o.status.code().unwrap_or(-1), stderr, out)
}

#[test]
fn import_with_swapped_files_says_which_is_which() {
    // Both swapped: the first argument is the grid.
    let (code, stderr, out) = import(GRID, DATA, "swapped");
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("dam_break_2d.grid: looks like a particle grid file, not a parameter file")
            && stderr.contains(ORDER),
        "{stderr}"
    );
    assert!(!out.exists(), "nothing written");
    // The parameter file in the grid's place (and the first argument right).
    let (code, stderr, out) = import(DATA, DATA, "params-as-grid");
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("dam_break_2d.data: looks like a parameter file, not a particle grid file")
            && stderr.contains(ORDER),
        "{stderr}"
    );
    assert!(!out.exists(), "nothing written");
    // The grid in the parameter file's place (and the second argument right).
    let (code, stderr, _) = import(GRID, GRID, "grid-as-params");
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("looks like a particle grid file"),
        "{stderr}"
    );
    // The right order still imports.
    let (code, stderr, out) = import(DATA, GRID, "right");
    assert_eq!(code, 0, "{stderr}");
    assert!(out.join("case.toml").exists());
}

/// (scientific?, decimals) of a tick label: the format it was written in.
fn format_of(label: &str) -> (bool, usize) {
    let mantissa = label.split('e').next().unwrap();
    let decimals = mantissa.split('.').nth(1).map_or(0, str::len);
    (label.contains('e'), decimals)
}

fn assert_one_format(labels: &[String]) {
    // Zero is written `0` on a scientific axis.
    let first = format_of(labels.iter().find(|l| *l != "0").unwrap());
    for l in labels.iter().filter(|l| *l != "0") {
        assert_eq!(format_of(l), first, "mixed formats on one axis: {labels:?}");
    }
    for (i, l) in labels.iter().enumerate() {
        assert!(!labels[..i].contains(l), "repeated label {l} in {labels:?}");
    }
}

#[test]
fn tick_labels_use_one_format_per_axis() {
    // [0, 0.01] in steps of 1e-3: the old labels mixed `0.010` and `9.00e-3`.
    let ticks = linear_ticks(0.0, 0.01, 11);
    assert_eq!(ticks.len(), 11);
    let labels = tick_labels(&ticks);
    assert_one_format(&labels);
    assert_eq!(labels[0], "0.000");
    assert_eq!(labels[9], "0.009");
    assert_eq!(labels[10], "0.010");
    // A log axis over [1e-5, 1e-1]: scientific for all.
    let ticks = log_ticks(1e-5, 1e-1, 10);
    assert_eq!(ticks.len(), 5);
    let labels = tick_labels(&ticks);
    assert_one_format(&labels);
    assert_eq!(labels, ["1e-5", "1e-4", "1e-3", "1e-2", "1e-1"]);
    // Small steps of a linear axis: scientific with a common mantissa precision.
    let labels = tick_labels(&linear_ticks(0.0, 1.3e-3, 8));
    assert_one_format(&labels);
    assert!(labels[1].contains('e'), "{labels:?}");
    assert_eq!(labels[0], "0");
    // Plain numbers stay plain.
    assert_eq!(
        tick_labels(&linear_ticks(-2.0, -1.0, 3)),
        ["-2.0", "-1.5", "-1.0"]
    );
}

/// WCAG 2 relative luminance, computed here independently of the library.
fn luminance([r, g, b]: [u8; 3]) -> f64 {
    let lin = |c: u8| {
        let c = c as f64 / 255.0;
        if c <= 0.04045 {
            c / 12.92
        } else {
            ((c + 0.055) / 1.055).powf(2.4)
        }
    };
    0.2126 * lin(r) + 0.7152 * lin(g) + 0.0722 * lin(b)
}

#[test]
fn every_palette_colour_has_3_to_1_contrast_on_white() {
    for c in PALETTE {
        let ratio = 1.05 / (luminance(c) + 0.05);
        assert!(
            ratio >= 3.0,
            "{c:?} has contrast {ratio:.2}:1 against white"
        );
    }
    for (i, c) in PALETTE.iter().enumerate() {
        assert!(!PALETTE[..i].contains(c), "{c:?} repeated");
    }
}

#[test]
fn labels_get_real_superscripts() {
    assert_eq!(
        superscripts("Huppert: 1.411 (g A³ t / 3ν)^{1/5}"),
        "Huppert: 1.411 (g A³ t / 3ν)¹ᐟ⁵"
    );
    assert_eq!(superscripts("m^2 s^-1"), "m² s⁻¹");
    assert_eq!(superscripts("x^{ab}"), "x^(ab)");
}

#[test]
fn a_reference_line_takes_the_colour_of_its_samples() {
    let pts = vec![(0.0, 0.0), (1.0, 1.0)];
    let series = [
        Series::markers("t = 1 ms", pts.clone()),
        Series::line("series, t = 1 ms", pts.clone()),
        Series::markers("t = 2 ms", pts.clone()),
        Series::line("series, t = 2 ms", pts.clone()),
    ];
    let l = looks(&series);
    assert_eq!(l[0].color, l[1].color);
    assert_eq!(l[2].color, l[3].color);
    assert_ne!(l[0].color, l[2].color);
    assert!(l[0].marker.is_some() && l[0].line.is_none());
    assert!(l[1].line.is_some() && l[1].marker.is_none());
    // The legend says which is numerical and which is the reference.
    let rows: Vec<String> = legend(&series).into_iter().map(|e| e.label).collect();
    assert!(rows[0].contains("markers: MPH-I (numerical)"), "{rows:?}");
    assert!(rows[1].contains("lines: reference"), "{rows:?}");
    // Two references after all the samples (analytic with ν and ν_eff) are nobody's pair:
    // colours of their own, the second dashed so that coinciding lines stay visible.
    let series = [
        Series::markers("10 across", pts.clone()),
        Series::markers("20 across", pts.clone()),
        Series::line("analytic (ν)", pts.clone()),
        Series::line("analytic (ν_eff)", pts.clone()),
    ];
    let l = looks(&series);
    let colours: Vec<_> = l.iter().map(|l| l.color).collect();
    for (i, c) in colours.iter().enumerate() {
        assert!(!colours[..i].contains(c), "{colours:?}");
    }
    assert_eq!(l[2].line, Some(Stroke::Solid));
    assert_eq!(l[3].line, Some(Stroke::Dashed));
}
