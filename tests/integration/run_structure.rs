//! The run's structure: typed step errors steer the time loop, checkpoints of the current
//! and the previous format restart the same run.

use crate::common;
use crate::common::{mph, temp_dir};
use std::path::{Path, PathBuf};

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn fixture(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/checkpoint_v1")
        .join(name)
}

/// A small free-falling fluid block and a lone wall block flying off at 2 km/s: after a
/// few steps the background grid would need more cells than the neighbour search allows.
const RUNAWAY_WALL: &str = r#"
name = "runaway_wall"
dimension = 2
spacing = 1.0e-3
time_step = 1.0e-3
end_time = 0.02
output_interval = 0.0
gravity = [0.0, -10.0]
pressure_radius_ratio = 1.75
viscosity_radius_ratio = 3.5

[solver]
method = "jacobi-cg"
tolerance = 1.0e-6
on_solver_failure = "continue"

[guards]
action = "warn"

[[material]]
name = "fluid"
density = 1.0e3
shear_viscosity = 10.0
bulk_viscosity = 1.0e4
bulk_modulus = 1.0e6

[[block]]
name = "drop"
kind = "fluid"
material = "fluid"
min = [0.0, 0.0]
max = [0.006, 0.006]

[[block]]
name = "runaway"
kind = "wall"
material = "fluid"
min = [0.02, 0.0]
max = [0.024, 0.004]
velocity = [2000.0, 0.0]
"#;

/// On the old code a failed neighbour search left `sim.step` unchanged, which the loop read
/// as "the solve failed": with `on_solver_failure = "continue"` it then accepted the previous
/// step's solution as this step's unconverged solve and ran on. A typed step error stops.
#[test]
fn neighbour_failure_stops_even_with_continue_on_solver_failure() {
    let dir = temp_dir("run-structure", "runaway");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let case = dir.join("runaway.toml");
    std::fs::write(&case, RUNAWAY_WALL).unwrap();
    let out = dir.join("out");
    let o = mph(&[
        "run",
        case.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(3), "{err}");
    assert!(err.contains("neighbour search failed"), "{err}");
    assert!(err.contains("background cells"), "{err}");
    assert!(!err.contains("did not converge"), "{err}");
    let steps = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let rows: Vec<&str> = steps.lines().skip(1).collect();
    assert!(!rows.is_empty() && rows.len() < 20, "{steps}");
    // `converged` (column 17) is 1 on every row.
    assert!(
        rows.iter().all(|r| r.split(',').nth(17) == Some("1")),
        "{steps}"
    );
    let summary = std::fs::read_to_string(out.join("summary.json")).unwrap();
    assert!(summary.contains("\"unconverged_steps\": 0"), "{summary}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// steps.csv without the wall-clock columns (which differ from run to run).
fn without_timings(csv: &str) -> Vec<Vec<String>> {
    let header: Vec<&str> = csv.lines().next().unwrap_or("").split(',').collect();
    csv.lines()
        .map(|l| {
            l.split(',')
                .zip(&header)
                .filter(|(_, h)| !h.ends_with("_seconds"))
                .map(|(f, _)| f.to_string())
                .collect()
        })
        .collect()
}

/// A checkpoint written by the previous format (version 2, FNV-1a) restarts and gives the
/// steps of the restart made with the mph that wrote it. Since the particles are ordered by
/// id within each neighbour cell (docs/parallel.md, "Particle order") the sums of a row run
/// in another order than that mph's, so the steps agree to the solver's round-off, not bit
/// for bit: the same steps, times and flags, iterations within 1, the solver's residual
/// below its tolerance, and every energy, the speed and the front to 1e-7 relative (a field
/// of the old format read wrongly moves them by far more).
#[test]
fn version_2_checkpoint_restarts_to_the_same_result() {
    let out = temp_dir("run-structure", "v2-restart");
    let _ = std::fs::remove_dir_all(&out);
    let ckpt = fixture("checkpoint_000020.mphckpt");
    let bytes = std::fs::read(&ckpt).unwrap();
    assert_eq!(u32::from_le_bytes(bytes[8..12].try_into().unwrap()), 2);
    let o = mph(&[
        "run",
        "--restart",
        ckpt.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let got = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let want = std::fs::read_to_string(fixture("expected_steps.csv")).unwrap();
    let mut got = without_timings(&got);
    let want: Vec<Vec<String>> = want
        .lines()
        .map(|l| l.split(',').map(str::to_string).collect())
        .collect();
    // The fixture predates the last column, `surface_energy`: zero here (no surface tension).
    for (k, row) in got.iter_mut().enumerate() {
        let last = row.pop();
        assert_eq!(
            last.as_deref(),
            Some(if k == 0 { "surface_energy" } else { "0e0" })
        );
    }
    assert_eq!(got.len(), want.len(), "the same number of steps");
    assert_eq!(got[0], want[0], "the same columns");
    let header = &want[0];
    let column = |name: &str| header.iter().position(|h| h == name).unwrap();
    let energy_scale = |row: &[String]| -> f64 { row[column("potential_energy")].parse().unwrap() };
    let mut worst = 0.0f64;
    for (g, w) in got[1..].iter().zip(&want[1..]) {
        for (h, (gf, wf)) in header.iter().zip(g.iter().zip(w)) {
            let value = |f: &str| -> f64 { f.parse().unwrap_or_else(|_| panic!("{h}: {f}")) };
            match h.as_str() {
                "step" | "time" | "solver_fallback" | "converged" => assert_eq!(gf, wf, "{h}"),
                "iterations" => assert!((value(gf) - value(wf)).abs() <= 1.0, "{h}: {gf} vs {wf}"),
                "rel_residual" => assert!(value(gf) <= 1e-6 && value(wf) <= 1e-6, "{h}"),
                _ => {
                    // The budget residual is a difference of energies: relative to their size.
                    let scale = if h == "energy_budget_residual" {
                        energy_scale(w)
                    } else {
                        value(wf).abs()
                    };
                    let rel = (value(gf) - value(wf)).abs() / scale;
                    worst = worst.max(rel);
                    assert!(
                        rel <= 1e-7,
                        "{h} at step {}: {gf} vs {wf} ({rel:.1e})",
                        w[0]
                    );
                }
            }
        }
    }
    println!("largest relative difference {worst:.1e}");
    let _ = std::fs::remove_dir_all(&out);
}

/// One flipped byte is caught by the checksum of either format (exit 2, naming it).
#[test]
fn corrupted_byte_is_detected_in_both_checkpoint_versions() {
    let dir = temp_dir("run-structure", "corrupt");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let out = dir.join("v3");
    let o = mph(&[
        "run",
        common::shipped_case("dam_break_2d.toml").as_str(),
        "--quiet",
        "--set",
        "end_time=0.002",
        "--set",
        "spacing=2e-3",
        "--checkpoint-interval",
        "0.002",
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let v3 = std::fs::read(out.join("checkpoint_000002.mphckpt")).unwrap();
    assert_eq!(u32::from_le_bytes(v3[8..12].try_into().unwrap()), 3);
    let v2 = std::fs::read(fixture("checkpoint_000020.mphckpt")).unwrap();
    for (name, good) in [("v2", v2), ("v3", v3)] {
        for at in [20, good.len() / 2, good.len() - 1] {
            let mut bad = good.clone();
            bad[at] ^= 0x10;
            let path = dir.join(format!("bad_{name}.mphckpt"));
            std::fs::write(&path, &bad).unwrap();
            let o = mph(&["run", "--restart", path.to_str().unwrap(), "--quiet"]);
            let err = stderr(&o);
            assert_eq!(o.status.code(), Some(2), "{name} byte {at}: {err}");
            assert!(err.contains(&format!("bad_{name}.mphckpt")), "{err}");
            assert!(err.contains("checksum mismatch"), "{name} byte {at}: {err}");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// Damaged contents behind a valid checksum (a file pieced together, or damage the CRC
/// cannot see) are refused or restored, never a panic: the version 3 twin of robustness.rs's
/// `mutated_checkpoints_never_panic`, whose re-sealing uses the version 2 checksum.
#[test]
fn resealed_mutated_version_3_checkpoints_never_panic() {
    use mph::checkpoint::{self, Checkpoint, RunState};
    let text = std::fs::read_to_string(common::shipped_case("dam_break_2d.toml")).unwrap();
    let case = mph::case::parse_case(&text, "dam", &["spacing=2e-3".into()]).unwrap();
    let mut sim = mph::setup::build_simulation::<2>(&case, "dam").unwrap();
    sim.step().unwrap();
    let run = RunState {
        initial_energy: 0.0,
        total_iterations: 0,
        unconverged_steps: 0,
        next_frame: 0.0,
        frames: Vec::new(),
        guard_box: ([-1.0, -1.0], [1.0, 1.0]),
    };
    let good = checkpoint::encode(&Checkpoint::of(&sim, &case.to_toml_string(), &run));
    let dir = temp_dir("run-structure", "resealed");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.mphckpt");
    let body = good.len() - 4 - 16;
    // A fixed pseudo-random walk over the body: reproducible, and over every region.
    let mut seed: u64 = 0x9e37_79b9_7f4a_7c15;
    for _ in 0..48 {
        let mut bytes = good.clone();
        for _ in 0..3 {
            seed = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
            bytes[16 + (seed >> 33) as usize % body] = (seed >> 24) as u8;
        }
        let n = bytes.len();
        let sum = checkpoint::crc32(&bytes[..n - 4]);
        bytes[n - 4..].copy_from_slice(&sum.to_le_bytes());
        std::fs::write(&path, &bytes).unwrap();
        let outcome = std::panic::catch_unwind(|| {
            if let Ok(ckpt) = checkpoint::read::<2>(&path) {
                if let Ok(case) = mph::case::parse_case(&ckpt.case_toml, "m", &[]) {
                    let _ = ckpt.restore(&case, "m");
                }
            }
        });
        assert!(outcome.is_ok(), "a mutated checkpoint made mph panic");
    }
    let _ = std::fs::remove_dir_all(&dir);
}
