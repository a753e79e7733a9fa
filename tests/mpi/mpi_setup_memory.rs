//! The distributed set-up and restart hold a rank's share, not the whole run
//! (docs/parallel.md "Set-up and restart on the ranks"), on the 2D dam break at
//! l = 2.5e-4 (8,016 particles) with `solver.method = jacobi-cg`, 2 steps on 3 ranks:
//! - every particle is owned by exactly one rank after the set-up, and no rank ever holds
//!   more than 60 % of the run's particles (its third and the rings of cells around it;
//!   a rank that kept the whole state would hold all of them);
//! - a restart on 3 ranks from the checkpoint of a run on 1 rank keeps only its share too,
//!   and ends in the uninterrupted 3-rank run's checkpoint, byte for byte, with the same
//!   steps.csv rows.
#![cfg(feature = "mpi")]

use crate::common::{mpirun, ok, shipped_case, steps, temp_dir};
use std::path::Path;
use std::time::Duration;

const MPH: &str = env!("CARGO_BIN_EXE_mph");
const SETS: [&str; 3] = [
    "spacing=2.5e-4",
    "output_interval=0",
    "solver.method=jacobi-cg",
];
const LIMIT: Duration = Duration::from_secs(240);
/// The most of the run's particles one of 3 ranks may hold: its third and two rings of
/// cells around it (measured 0.46-0.48 of the run on this case).
const MOST_HELD: f64 = 0.6;

fn run_on(np: usize, args: &[String]) -> std::process::Output {
    let mut all = vec!["-np".to_string(), np.to_string(), MPH.to_string()];
    all.extend(["--threads".to_string(), "1".into(), "run".into()]);
    all.extend(args.iter().cloned());
    mpirun(&all, LIMIT)
}

fn fresh_args(out: &Path, end_time: &str) -> Vec<String> {
    let mut a = vec![shipped_case("dam_break_2d.toml"), "--quiet".into()];
    for s in SETS {
        a.extend(["--set".to_string(), s.to_string()]);
    }
    a.extend([
        "--set".to_string(),
        format!("end_time={end_time}"),
        "--checkpoint-interval".to_string(),
        "1e-3".to_string(),
        "--out".to_string(),
        out.display().to_string(),
    ]);
    a
}

fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// Checks the ranks' record in `dir`'s summary.json (`np` ranks).
fn check_shares(dir: &Path, np: usize) {
    let s = summary(dir);
    let n = s["n_particles"].as_u64().expect("n_particles") as usize;
    let ranks = s["rank_memory"].as_array().expect("rank_memory per rank");
    assert_eq!(ranks.len(), np, "one record per rank: {ranks:?}");
    let get = |r: &serde_json::Value, k: &str| r[k].as_u64().expect(k) as usize;
    let owned: usize = ranks.iter().map(|r| get(r, "owned_at_start")).sum();
    assert_eq!(
        owned, n,
        "every particle owned by exactly one rank: {ranks:?}"
    );
    for r in ranks {
        let held = get(r, "peak_particles_held");
        let local = get(r, "setup_local_particles");
        assert!(
            get(r, "owned_at_start") > 0,
            "a rank without particles: {r}"
        );
        assert!(local >= get(r, "owned_at_start") && held >= local, "{r}");
        assert!(
            held as f64 <= MOST_HELD * n as f64,
            "rank {} held {held} of the run's {n} particles: more than its share and halo",
            r["rank"]
        );
        // The one documented transient of the whole run's size.
        assert_eq!(get(r, "setup_transient_particles"), n, "{r}");
        assert!(r["rss_after_setup_mb"].as_f64().expect("rss") > 0.0, "{r}");
    }
}

#[test]
fn ranks_hold_their_share_from_the_start_and_after_a_restart_from_one_rank() {
    let base = temp_dir("mpi_setup_memory", "share");
    let whole = base.join("three");
    let o = run_on(3, &fresh_args(&whole, "2e-3"));
    ok(&o, "2 steps on 3 ranks");
    check_shares(&whole, 3);

    // One step on 1 rank, continued on 3.
    let first = base.join("one");
    let o = run_on(1, &fresh_args(&first, "1e-3"));
    ok(&o, "1 step on 1 rank");
    let ckpt = first.join("checkpoint_000001.mphckpt");
    let cont = base.join("continued");
    let o = run_on(
        3,
        &[
            "--restart".to_string(),
            ckpt.display().to_string(),
            "--set".into(),
            "end_time=2e-3".into(),
            "--quiet".into(),
            "--checkpoint-interval".into(),
            "1e-3".into(),
            "--out".into(),
            cont.display().to_string(),
        ],
    );
    ok(&o, "the restart on 3 ranks");
    check_shares(&cont, 3);
    let name = "checkpoint_000002.mphckpt";
    let a = std::fs::read(whole.join(name)).expect("uninterrupted checkpoint");
    let b = std::fs::read(cont.join(name)).expect("continued checkpoint");
    assert!(a == b, "the continued run's final checkpoint differs");
    let (ha, ra) = steps(&whole);
    let (hb, rb) = steps(&cont);
    assert_eq!(ha, hb);
    // Not the timings, nor the rank count and imbalance (step 1 ran on 1 rank).
    let physics: Vec<usize> = (0..ha.len())
        .filter(|&c| !ha[c].ends_with("_seconds") && ha[c] != "ranks" && ha[c] != "imbalance")
        .collect();
    let row = |r: &Vec<String>| physics.iter().map(|&c| r[c].clone()).collect::<Vec<_>>();
    assert_eq!(ra.len(), 2);
    assert_eq!(rb.len(), 2, "the continued steps.csv holds both steps");
    for (x, y) in ra.iter().zip(&rb) {
        assert_eq!(row(x), row(y), "steps.csv rows differ");
    }
}
