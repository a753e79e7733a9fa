//! The distributed multigrid keeps its hierarchy for `multigrid.rebuild_interval` steps, as
//! one process does (docs/parallel.md "Hierarchy", "Kept for `rebuild_interval` steps"):
//! `mph run` of the 2D dam break with its shipped solver settings (`sa-cheb-mgcg`,
//! `rebuild_interval = 10`) at 4× the shipped Δt (24 steps, particles crossing the ranks'
//! cuts), on 1, 2 and 3 ranks against one process:
//! - the iterations of every step are one process's (±1), the values within 1e-8, no
//!   fallback, and `hierarchy_builds` of summary.json is one process's: 3 builds in 24
//!   steps (steps 1, 11, 21), not 24;
//! - with a checkpoint at step 12 the ranks build again at step 13, as one process does
//!   (its `forget_hierarchy`): 4 builds (1, 11, 13, 23); a 3-rank restart from the 2-rank
//!   checkpoint takes the uninterrupted run's iterations with builds of its own at steps
//!   13 and 23.
//!
//! Measured by hand: with the kept rows of P not sent along with their migrating particles
//! (`follow_migration` given no destinations), 3 ranks build 12 hierarchies in 20 steps
//! and differ from one process by up to 5 iterations per step: the test fails.
#![cfg(feature = "mpi")]

use crate::common::{mpirun, rel_diff, shipped_case, steps, temp_dir};
use std::path::Path;
use std::time::Duration;

const MPH: &str = env!("CARGO_BIN_EXE_mph");
const LIMIT: Duration = Duration::from_secs(240);
/// 24 steps of Δt = 4e-3, no frames; the case's own solver and `rebuild_interval`.
const SETS: [&str; 3] = ["time_step=4e-3", "end_time=0.096", "output_interval=0"];
const STEPS: usize = 24;

/// `mph --threads 1 run CASE ARGS` on `np` ranks (None: one process, no mpirun).
fn run(np: Option<usize>, extra: &[&str], out: &Path) {
    let mut args: Vec<String> = vec![
        "--threads".into(),
        "1".into(),
        "run".into(),
        shipped_case("dam_break_2d.toml"),
        "--quiet".into(),
    ];
    for s in SETS {
        args.extend(["--set".to_string(), s.to_string()]);
    }
    args.extend(extra.iter().map(|s| s.to_string()));
    args.extend(["--out".to_string(), out.display().to_string()]);
    let o = match np {
        Some(n) => {
            let mut all = vec!["-np".to_string(), n.to_string(), MPH.to_string()];
            all.extend(args);
            mpirun(&all, LIMIT)
        }
        None => std::process::Command::new(MPH)
            .args(&args)
            .output()
            .expect("mph runs"),
    };
    assert!(
        o.status.success(),
        "np = {np:?} {extra:?}: {:?}\n{}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

fn builds(dir: &Path) -> u64 {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    let s: serde_json::Value = serde_json::from_str(&text).expect("summary.json is JSON");
    s["hierarchy_builds"].as_u64().expect("hierarchy_builds")
}

/// Every step of `got` (from `first_step` on) against one process's `want`: the iterations
/// within 1, no fallback, the energies, dissipation, speed and front within 1e-8.
fn compare(what: &str, got: &Path, want: &Path, first_step: usize) {
    let (h, rows) = steps(got);
    let (hw, reference) = steps(want);
    let col = |h: &[String], name: &str| h.iter().position(|x| x == name).expect(name);
    let rows: Vec<_> = rows.into_iter().skip(first_step - 1).collect();
    let reference: Vec<_> = reference.into_iter().skip(first_step - 1).collect();
    assert_eq!(rows.len(), reference.len(), "{what}: steps");
    for (r, w) in rows.iter().zip(&reference) {
        assert_eq!(r[0], w[0], "{what}: step numbers");
        let it = |row: &[String], h: &[String]| row[col(h, "iterations")].parse::<i64>().unwrap();
        let (a, b) = (it(r, &h), it(w, &hw));
        assert!(
            (a - b).abs() <= 1,
            "{what}, step {}: {a} iterations, one process {b}",
            r[0]
        );
        assert_eq!(r[col(&h, "solver_fallback")], "0", "{what}, step {}", r[0]);
        for name in [
            "kinetic_energy",
            "potential_energy",
            "dissipated_energy",
            "max_speed",
            "front_x",
        ] {
            let v = |row: &[String], h: &[String]| row[col(h, name)].parse::<f64>().unwrap();
            let (a, b) = (v(r, &h), v(w, &hw));
            assert!(
                rel_diff(&[a], &[b]) < 1e-8,
                "{what}, step {}: {name} {a} vs {b}",
                r[0]
            );
        }
    }
}

#[test]
fn the_ranks_keep_the_hierarchy_for_rebuild_interval_steps_as_one_process() {
    let one = temp_dir("mpi-mg-keep", "one");
    run(None, &[], &one);
    assert_eq!(steps(&one).1.len(), STEPS);
    assert_eq!(builds(&one), 3, "one process builds at steps 1, 11, 21");

    // What the tolerance of ±1 tells apart: a hierarchy built every step (the ranks before
    // they kept one) takes up to 4 iterations more or fewer than the kept one.
    let every = temp_dir("mpi-mg-keep", "one-every-step");
    run(None, &["--set", "multigrid.rebuild_interval=1"], &every);
    assert_eq!(builds(&every), STEPS as u64);
    let iterations = |dir: &Path| -> Vec<i64> {
        let (h, rows) = steps(dir);
        let c = h.iter().position(|x| x == "iterations").unwrap();
        rows.iter().map(|r| r[c].parse().unwrap()).collect()
    };
    let widest = iterations(&one)
        .iter()
        .zip(iterations(&every))
        .map(|(a, b)| (a - b).abs())
        .max()
        .unwrap();
    assert!(widest >= 2, "kept and rebuilt differ by {widest} at most");

    for np in 1..=3 {
        let dir = temp_dir("mpi-mg-keep", &format!("np{np}"));
        run(Some(np), &[], &dir);
        compare(&format!("np = {np}"), &dir, &one, 1);
        assert_eq!(builds(&dir), 3, "np = {np}: builds at steps 1, 11, 21");
        let _ = std::fs::remove_dir_all(dir);
    }

    // Checkpoints at steps 12 and 24: one process forgets its hierarchy after each and
    // builds at step 13: builds at 1, 11, 13, 23.
    let ck = ["--checkpoint-interval", "0.048"];
    let one_ck = temp_dir("mpi-mg-keep", "one-ckpt");
    run(None, &ck, &one_ck);
    assert_eq!(
        builds(&one_ck),
        4,
        "one process builds at steps 1, 11, 13, 23"
    );
    let two_ck = temp_dir("mpi-mg-keep", "np2-ckpt");
    run(Some(2), &ck, &two_ck);
    compare("np = 2, checkpoint at 12", &two_ck, &one_ck, 1);
    assert_eq!(builds(&two_ck), 4, "np = 2: builds at steps 1, 11, 13, 23");
    let ckpt = two_ck.join("checkpoint_000012.mphckpt");
    assert!(ckpt.exists(), "the checkpoint of step 12");

    // Continued on 3 ranks: it starts with a build (step 13) and builds again at 23.
    let cont = temp_dir("mpi-mg-keep", "restart-np3");
    let all = vec![
        "-np".to_string(),
        "3".into(),
        MPH.to_string(),
        "--threads".into(),
        "1".into(),
        "run".into(),
        "--restart".into(),
        ckpt.display().to_string(),
        "--quiet".into(),
        "--out".into(),
        cont.display().to_string(),
    ];
    let o = mpirun(&all, LIMIT);
    assert!(
        o.status.success(),
        "restart on 3 ranks: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    compare("restart on 3 ranks", &cont, &one_ck, 13);
    assert_eq!(builds(&cont), 2, "the restart builds at steps 13 and 23");
    for d in [one, every, one_ck, two_ck, cont] {
        let _ = std::fs::remove_dir_all(d);
    }
}
