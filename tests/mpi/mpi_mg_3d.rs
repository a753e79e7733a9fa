//! The shipped 3D solver on MPI ranks (docs/parallel.md "Hierarchy", "The 3D multigrid"):
//! `mph run` of the 3D dam break with its own solver settings (`sa-cheb-mgcg`, matrix-free A,
//! an unsmoothed first transfer with A₁ streamed from the rows of A, the cycle smoothing with
//! the short-range Â of `cycle_viscosity_radius_ratio = 1.75`), with `rebuild_interval = 4`
//! instead of the shipped 10 (a kept hierarchy and a rebuild in few steps), at l = 2e-3
//! (1,000 fluid particles) and twice the shipped Δt/l, 6 steps, on 1, 2 and 3 ranks against
//! one process:
//! - the iterations of every step are one process's (±1), the energies, dissipation, speed
//!   and front within 1e-8, no fallback, and the hierarchy is built at the steps one
//!   process builds it (1 and 5: `hierarchy_builds` = 2);
//! - the multigrid does its work: every step takes fewer than half Jacobi-CG's iterations
//!   of the same step (one process, the first step);
//! - what the ranks' 3D multigrid does not do is refused before any output, exit 2, naming
//!   the key: sub-cell first aggregates (the thick-walls case's
//!   `multigrid.first_aggregate_split = 2`) and an assembled 3D operator
//!   (`solver.operator`).
#![cfg(feature = "mpi")]

use crate::common::{mpirun, ok, rel_diff, shipped_case, steps, temp_dir};
use std::path::Path;
use std::time::Duration;

const MPH: &str = env!("CARGO_BIN_EXE_mph");
const LIMIT: Duration = Duration::from_secs(240);
const SETS: [&str; 5] = [
    "spacing=2e-3",
    "time_step=2e-3",
    "end_time=0.012",
    "output_interval=0",
    "multigrid.rebuild_interval=4",
];
const STEPS: usize = 6;

/// `mph --threads 1 run CASE ARGS` on `np` ranks (None: one process, no mpirun).
fn run(np: Option<usize>, case: &str, extra: &[&str], out: &Path) -> std::process::Output {
    let mut args: Vec<String> = vec![
        "--threads".into(),
        "1".into(),
        "run".into(),
        shipped_case(case),
        "--quiet".into(),
    ];
    for s in SETS {
        args.extend(["--set".to_string(), s.to_string()]);
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    args.extend(["--out".to_string(), out.display().to_string()]);
    match np {
        Some(n) => {
            // Oversubscribed ranks that busy-wait take each other's core: yield instead.
            let mut all: Vec<String> = ["--mca", "mpi_yield_when_idle", "1", "-np"]
                .map(String::from)
                .to_vec();
            all.extend([n.to_string(), MPH.to_string()]);
            all.extend(args);
            mpirun(&all, LIMIT)
        }
        None => std::process::Command::new(MPH)
            .args(&args)
            .output()
            .expect("mph runs"),
    }
}

fn column(dir: &Path, name: &str) -> Vec<String> {
    let (h, rows) = steps(dir);
    let c = h.iter().position(|x| x == name).expect(name);
    rows.iter().map(|r| r[c].clone()).collect()
}

fn iterations(dir: &Path) -> Vec<i64> {
    column(dir, "iterations")
        .iter()
        .map(|v| v.parse().unwrap())
        .collect()
}

fn builds(dir: &Path) -> u64 {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    let s: serde_json::Value = serde_json::from_str(&text).expect("summary.json is JSON");
    s["hierarchy_builds"].as_u64().expect("hierarchy_builds")
}

#[test]
fn the_shipped_3d_multigrid_on_1_2_3_ranks_takes_the_one_process_iterations() {
    let case = "dam_break_3d.toml";
    let one = temp_dir("mpi-mg-3d", "one");
    ok(&run(None, case, &[], &one), "one process");
    let want = iterations(&one);
    assert_eq!(want.len(), STEPS);
    assert_eq!(builds(&one), 2, "one process builds at steps 1 and 5");

    // The yardstick: Jacobi-CG's iterations on the first step.
    let jacobi = temp_dir("mpi-mg-3d", "jacobi");
    let first = [
        "--set",
        "end_time=0.002",
        "--set",
        "solver.method=jacobi-cg",
    ];
    ok(&run(None, case, &first, &jacobi), "one process, jacobi-cg");
    let jacobi_first = iterations(&jacobi)[0];
    assert!(
        want.iter().all(|&n| 2 * n < jacobi_first),
        "multigrid {want:?} against Jacobi-CG's {jacobi_first} on step 1"
    );

    for np in 1..=3 {
        let dir = temp_dir("mpi-mg-3d", &format!("np{np}"));
        ok(&run(Some(np), case, &[], &dir), &format!("np = {np}"));
        let got = iterations(&dir);
        assert_eq!(got.len(), STEPS, "np = {np}");
        for (k, (a, b)) in got.iter().zip(&want).enumerate() {
            assert!(
                (a - b).abs() <= 1,
                "np = {np}, step {}: {a} iterations, one process {b}",
                k + 1
            );
        }
        assert!(
            column(&dir, "solver_fallback").iter().all(|v| v == "0"),
            "np = {np}: a fallback to Jacobi-CG"
        );
        for name in [
            "kinetic_energy",
            "potential_energy",
            "dissipated_energy",
            "max_speed",
            "front_x",
        ] {
            let parse = |d: &Path| -> Vec<f64> {
                column(d, name).iter().map(|v| v.parse().unwrap()).collect()
            };
            let (a, b) = (parse(&dir), parse(&one));
            for (k, (x, y)) in a.iter().zip(&b).enumerate() {
                assert!(
                    rel_diff(&[*x], &[*y]) < 1e-8,
                    "np = {np}, step {}: {name} {x} against one process's {y}",
                    k + 1
                );
            }
        }
        assert_eq!(builds(&dir), 2, "np = {np}: builds at steps 1 and 5");
        let _ = std::fs::remove_dir_all(dir);
    }
    for d in [one, jacobi] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// stderr lines of a failed launch that come from `mph` (not from mpirun's own report).
fn mph_lines(o: &std::process::Output) -> Vec<String> {
    String::from_utf8_lossy(&o.stderr)
        .lines()
        .filter(|l| l.starts_with("mph: "))
        .map(String::from)
        .collect()
}

#[test]
fn what_the_ranks_3d_multigrid_does_not_do_is_refused_naming_the_key() {
    let refused = |case: &str, extra: &[&str], key: &str| {
        let out = temp_dir("mpi-mg-3d", &format!("refused-{key}"));
        let o = run(Some(2), case, extra, &out);
        let lines = mph_lines(&o);
        assert_eq!(o.status.code(), Some(2), "{key}: {lines:?}");
        assert_eq!(lines.len(), 1, "{key}: one message: {lines:?}");
        assert!(lines[0].contains(key), "{}", lines[0]);
        assert!(!out.exists(), "{key}: nothing written before the refusal");
    };
    refused(
        "dam_break_3d_thick_walls.toml",
        &[],
        "multigrid.first_aggregate_split",
    );
    refused(
        "dam_break_3d.toml",
        &[
            "--set",
            "solver.operator=assembled",
            "--set",
            "multigrid.cycle_viscosity_radius_ratio=3.5",
        ],
        "solver.operator",
    );
}
