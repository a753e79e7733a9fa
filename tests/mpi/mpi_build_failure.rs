//! A failure inside the distributed multigrid's build on one rank (docs/parallel.md
//! "Failures", "Inside a step"): the build's local errors — bugs such as a local row in a
//! cell no rank owns, a ghost without its row of P, not inputs — are agreed on before the
//! build's next collective, so every rank exits 3 with one message naming the failing rank
//! and the step, within the time limit, and the state before the step is kept. Without the
//! agreement the failing rank left the build while the others waited for it in the gather
//! of A₁'s parts on rank 0, or (before that) fell back to the Jacobi-CG alone: a hang.
//!
//! The failure is the test hook `MPH_TEST_FAIL_RANK_STEP=RANK:STEP:multigrid`, which fails
//! the build on RANK at step STEP between the build's collectives (where the local row's
//! aggregate is looked up). Cases: the 2D multigrid (assembled, P's rows exchanged) on 2
//! ranks at the first step, on 3 ranks with rank 0 (the root of the coarse levels) failing
//! a rebuild at step 2, and the 3D matrix-free multigrid (A₁ streamed) on 2 ranks.
#![cfg(feature = "mpi")]

use crate::common::{mpirun, shipped_case, steps, temp_dir};
use std::path::Path;
use std::time::Duration;

const MPH: &str = env!("CARGO_BIN_EXE_mph");
/// Long enough for a loaded machine, short against a hang (the helper kills mpirun then).
const LIMIT: Duration = Duration::from_secs(120);

/// `mph --threads 1 run CASE --set SETS… --out OUT` on `np` ranks with the hook at `hook`.
fn run_failing(np: usize, hook: &str, case: &str, sets: &[&str], out: &Path) -> Vec<String> {
    let mut args = vec![
        "-np".to_string(),
        np.to_string(),
        "-x".into(),
        format!("MPH_TEST_FAIL_RANK_STEP={hook}"),
        MPH.into(),
        "--threads".into(),
        "1".into(),
        "run".into(),
        shipped_case(case),
        "--quiet".into(),
    ];
    for s in sets {
        args.extend(["--set".to_string(), s.to_string()]);
    }
    args.extend(["--out".to_string(), out.display().to_string()]);
    let o = mpirun(&args, LIMIT);
    let lines: Vec<String> = String::from_utf8_lossy(&o.stderr)
        .lines()
        .filter(|l| l.starts_with("mph: "))
        .map(String::from)
        .collect();
    assert_eq!(o.status.code(), Some(3), "{hook} on {np} ranks: {lines:?}");
    lines
}

fn status(dir: &Path) -> String {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    let s: serde_json::Value = serde_json::from_str(&text).expect("summary.json is JSON");
    s["status"].as_str().expect("a status").to_string()
}

/// Exactly one message, from `rank`, naming the step and the hook's phase.
fn assert_one_message(lines: &[String], rank: usize, step: usize) {
    assert_eq!(lines.len(), 1, "one message: {lines:?}");
    let l = &lines[0];
    let hook = format!("step {step}: MPH_TEST_FAIL_RANK_STEP asked rank {rank} to fail");
    assert!(
        l.starts_with(&format!("mph: rank {rank}: "))
            && l.contains(&hook)
            && l.contains("in phase \"multigrid\""),
        "{l}"
    );
}

/// The 2D dam break at l = 1e-3 (400 fluid rows: more than the coarsest level's 128), the
/// shipped multigrid, Δt = 4e-3, no frames.
const SETS_2D: [&str; 4] = [
    "time_step=4e-3",
    "end_time=0.012",
    "output_interval=0",
    "multigrid.rebuild_interval=1",
];

#[test]
fn a_failure_in_the_2d_multigrid_build_on_one_rank_stops_every_rank_with_exit_3() {
    let out = temp_dir("mpi-build-failure", "2d-np2");
    let lines = run_failing(2, "1:1:multigrid", "dam_break_2d.toml", &SETS_2D, &out);
    assert_one_message(&lines, 1, 1);
    assert!(out.join("checkpoint_000000.mphckpt").is_file());
    assert!(status(&out).starts_with("failed on rank 1 (exit 3)"));

    // Rank 0, which gathers A₁ and builds the coarse levels, failing a later build.
    let out3 = temp_dir("mpi-build-failure", "2d-np3");
    let lines = run_failing(3, "0:2:multigrid", "dam_break_2d.toml", &SETS_2D, &out3);
    assert_one_message(&lines, 0, 2);
    assert!(out3.join("checkpoint_000001.mphckpt").is_file());
    assert_eq!(steps(&out3).1.len(), 1, "the good step's row");
    assert!(status(&out3).starts_with("failed on rank 0 (exit 3)"));
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&out3);
}

#[test]
fn a_failure_in_the_3d_multigrid_build_on_one_rank_stops_every_rank_with_exit_3() {
    let out = temp_dir("mpi-build-failure", "3d-np2");
    let sets = [
        "spacing=2e-3",
        "time_step=2e-3",
        "end_time=0.004",
        "output_interval=0",
    ];
    let lines = run_failing(2, "1:1:multigrid", "dam_break_3d.toml", &sets, &out);
    assert_one_message(&lines, 1, 1);
    assert!(out.join("checkpoint_000000.mphckpt").is_file());
    let _ = std::fs::remove_dir_all(&out);
}
