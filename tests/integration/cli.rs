//! The command-line contract of docs/cli.md, exercised through the real binary.

use crate::common;
use crate::common::mph;
use mph::io::mtx::{read_mtx_coordinate, read_mtx_vector};
use mph::io::vtk::read_vtu;
use std::path::{Path, PathBuf};

fn temp_dir(name: &str) -> PathBuf {
    common::temp_dir("cli", name)
}

fn case_2d() -> String {
    common::shipped_case("dam_break_2d.toml")
}

#[test]
fn run_writes_every_output_of_the_contract() {
    let out = temp_dir("outputs");
    let o = mph(&[
        "run",
        &case_2d(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        "end_time=0.01",
        "--set",
        "output_interval=0.005",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let steps = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let mut lines = steps.lines();
    let header = lines.next().unwrap();
    assert!(header.starts_with(
        "step,time,iterations,rel_residual,kinetic_energy,potential_energy,elastic_energy,\
         dissipated_energy,max_speed,front_x,step_seconds"
    ));
    let rows: Vec<&str> = lines.collect();
    assert_eq!(rows.len(), 10, "one row per step");
    let last: Vec<f64> = rows[9].split(',').map(|v| v.parse().unwrap()).collect();
    assert_eq!(last[0], 10.0);
    assert!((last[1] - 0.01).abs() < 1e-12);
    assert!(last[3] < 1e-6, "converged to the case tolerance");

    // Frames at t = 0, 0.005, 0.01, listed in the .pvd, readable, with the contract's fields.
    let pvd = std::fs::read_to_string(out.join("particles.pvd")).unwrap();
    assert_eq!(pvd.matches("<DataSet").count(), 3);
    let frame = read_vtu(&out.join("frames/particles_000010.vtu")).unwrap();
    assert_eq!(frame.points.len(), 816);
    for name in ["velocity", "pressure", "strain", "material", "type"] {
        assert!(frame.array(name).is_some(), "frame has {name}");
    }
    let case: toml::Table = std::fs::read_to_string(out.join("case.toml"))
        .unwrap()
        .parse()
        .unwrap();
    assert_eq!(case["end_time"].as_float(), Some(0.01));
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert_eq!(summary["n_fluid"], 400);
    assert_eq!(summary["unknowns"], 800);
    assert_eq!(summary["steps"], 10);
    assert!(summary["total_iterations"].as_u64().unwrap() > 0);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn dumped_system_is_symmetric_and_solved_by_the_dumped_solution() {
    let out = temp_dir("dump");
    let o = mph(&[
        "run",
        &case_2d(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        "end_time=0.003",
        "--set",
        "solver.tolerance=1e-10",
        "--dump-system",
        "2,3",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let dir = out.join("system_3");
    let (n, m, a) = read_mtx_coordinate(&dir.join("A.mtx")).unwrap();
    assert_eq!((n, m), (800, 800));
    let b = read_mtx_vector(&dir.join("b.mtx")).unwrap();
    let x = read_mtx_vector(&dir.join("x.mtx")).unwrap();
    let x0 = read_mtx_vector(&dir.join("x0.mtx")).unwrap();
    assert_eq!((b.len(), x.len(), x0.len()), (800, 800, 800));
    // Independent check of the solve, from the files alone.
    let mut ax = vec![0.0; n];
    let mut dense = std::collections::HashMap::new();
    for &(i, j, v) in &a {
        ax[i] += v * x[j];
        dense.insert((i, j), v);
    }
    let rnorm: f64 = ax
        .iter()
        .zip(&b)
        .map(|(p, q)| (p - q).powi(2))
        .sum::<f64>()
        .sqrt();
    let bnorm: f64 = b.iter().map(|v| v * v).sum::<f64>().sqrt();
    assert!(
        rnorm / bnorm < 1e-9,
        "dumped x solves the dumped system: {}",
        rnorm / bnorm
    );
    let amax = a.iter().map(|t| t.2.abs()).fold(0.0, f64::max);
    for (&(i, j), &v) in &dense {
        let vt = dense.get(&(j, i)).copied().unwrap_or(0.0);
        assert!(
            (v - vt).abs() <= 1e-12 * amax,
            "A[{i},{j}] = {v} but A[{j},{i}] = {vt}"
        );
    }
    let rows = std::fs::read_to_string(dir.join("rows.csv")).unwrap();
    assert_eq!(rows.lines().count(), 801);
    assert!(rows.starts_with("row,particle,component,x,y,z,material"));
    assert!(out.join("system_2/A.mtx").exists());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn unknown_key_is_exit_2_and_writes_nothing() {
    let out = temp_dir("unknown");
    let o = mph(&[
        "run",
        &case_2d(),
        "--out",
        out.to_str().unwrap(),
        "--set",
        "spacng=5e-4",
    ]);
    assert_eq!(o.status.code(), Some(2));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("spacng"), "message names the key: {err}");
    assert!(!out.exists(), "nothing written on invalid input");
}

#[test]
fn missing_case_file_is_exit_2() {
    let o = mph(&["run", "/nonexistent/case.toml", "--quiet"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("/nonexistent/case.toml"));
}

#[test]
fn non_converged_solve_is_exit_3_and_keeps_earlier_output() {
    let out = temp_dir("fail");
    // Five CG iterations cannot reach 1e-6 on this system (it needs hundreds).
    let o = mph(&[
        "run",
        &case_2d(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        "solver.max_iterations=5",
    ]);
    assert_eq!(o.status.code(), Some(3));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("step 1"), "message names the step: {err}");
    assert!(
        err.contains("residual"),
        "message gives the residual: {err}"
    );
    // What was written before the failure is intact and parseable.
    let steps = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    assert_eq!(steps.lines().count(), 1, "header only: no step completed");
    assert!(out.join("frames/particles_000000.vtu").exists());
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap();
    assert!(summary["status"].as_str().unwrap().starts_with("failed"));
    let _ = std::fs::remove_dir_all(&out);
}

/// Physics columns of steps.csv (everything but the wall-clock timings).
fn physics_columns(steps: &str) -> Vec<String> {
    steps
        .lines()
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let mut keep: Vec<&str> = f[..10].to_vec();
            keep.extend_from_slice(&f[15..]);
            keep.join(",")
        })
        .collect()
}

#[test]
fn results_are_bit_identical_across_runs_and_thread_counts() {
    // Reductions sum fixed chunks in a fixed order and rows are assembled independently,
    // so neither the schedule nor the number of threads may change a single bit.
    let mut outputs = Vec::new();
    for (k, threads) in ["1", "2", "2"].iter().enumerate() {
        let out = temp_dir(&format!("det{k}"));
        let o = mph(&[
            "--threads",
            threads,
            "run",
            &case_2d(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--set",
            "end_time=0.03",
            "--set",
            "output_interval=0.03",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let steps = std::fs::read_to_string(out.join("steps.csv")).unwrap();
        let frame = std::fs::read(out.join("frames/particles_000030.vtu")).unwrap();
        outputs.push((physics_columns(&steps), frame));
        let _ = std::fs::remove_dir_all(&out);
    }
    assert_eq!(outputs[0], outputs[1], "1 vs 2 threads");
    assert_eq!(outputs[1], outputs[2], "two runs with 2 threads");
}

#[test]
fn patch_smoother_in_3d_is_refused_with_exit_2() {
    let case = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases/dam_break_3d.toml")
        .display()
        .to_string();
    let out = temp_dir("patch3d");
    let o = mph(&[
        "run",
        &case,
        "--out",
        out.to_str().unwrap(),
        "--set",
        "solver.method=patch-mgcg",
        // The shipped 3D case is matrix-free, which refuses patches for its own reason (and
        // its short-range cycle operator, unless set back to A's radius).
        "--set",
        "solver.operator=assembled",
        "--set",
        "multigrid.cycle_viscosity_radius_ratio=3.5",
        "--set",
        "multigrid.smooth_fine_transfer=true",
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("solver.method"));
    assert!(!out.exists());
}
