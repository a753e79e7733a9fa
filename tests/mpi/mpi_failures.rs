//! Failures on the ranks (docs/parallel.md "Launching `mph run` under MPI", "Failures"):
//! no rank hangs, every rank exits with the documented code, one message names the rank.
//! - a failure inside a step that one rank alone detects (the test hook
//!   `MPH_TEST_FAIL_RANK_STEP=RANK:STEP`, after the migration) stops every rank with exit 3
//!   within the time limit, one message naming that rank and the step, the state before the
//!   step kept as a checkpoint;
//! - a panic on one rank (`RANK:STEP:panic`) aborts the whole job with exit 3, naming the
//!   rank, and the last checkpoint written stays;
//! - the wall-penetration guard on the ranks stops at the step and on the particle one
//!   process stops at (same message on 1, 2 and 3 ranks), and records the closest
//!   fluid–wall distance of one process in summary.json;
//! - `solver.on_solver_failure = "continue"` goes on with the last iterate on the ranks as
//!   one process does (steps with converged = 0, the same rows on 1 and 2 ranks), with the
//!   Jacobi-CG and with the distributed multigrid;
//! - `multigrid.first_aggregate_split = 2` is refused with exit 2, one message naming it.
//!
//! A 2D dam break at l = 2e-3 (100 fluid particles) keeps each launch to about a second.
#![cfg(feature = "mpi")]

use crate::common::{mpirun, ok, rel_diff, shipped_case, steps, temp_dir};
use std::path::Path;
use std::time::Duration;

const MPH: &str = env!("CARGO_BIN_EXE_mph");
/// Long enough for a loaded machine, short against a hang (the helper kills mpirun then).
const LIMIT: Duration = Duration::from_secs(90);
/// 5 steps of Δt = 4e-3 at l = 2e-3, no frames.
const SETS: [&str; 5] = [
    "spacing=2e-3",
    "time_step=4e-3",
    "end_time=0.02",
    "output_interval=0",
    "solver.method=jacobi-cg",
];

/// The arguments of `mph run` on the small case into `out`, with `extra` `--set`s.
fn case_args(out: &Path, extra: &[&str]) -> Vec<String> {
    let mut a = vec![shipped_case("dam_break_2d.toml"), "--quiet".into()];
    for s in SETS.iter().chain(extra) {
        a.extend(["--set".to_string(), s.to_string()]);
    }
    a.extend(["--out".to_string(), out.display().to_string()]);
    a
}

/// `mph run ARGS` on `np` ranks, one thread each, with the environment `env` exported to
/// every rank (`-x`).
fn run_on(np: usize, env: &[(&str, &str)], args: &[String]) -> std::process::Output {
    let mut all = vec!["-np".to_string(), np.to_string()];
    for (k, v) in env {
        all.extend(["-x".to_string(), format!("{k}={v}")]);
    }
    all.extend([
        MPH.to_string(),
        "--threads".into(),
        "1".into(),
        "run".into(),
    ]);
    all.extend(args.iter().cloned());
    mpirun(&all, LIMIT)
}

/// stderr lines that come from `mph` (not from mpirun's own report).
fn mph_lines(o: &std::process::Output) -> Vec<String> {
    String::from_utf8_lossy(&o.stderr)
        .lines()
        .filter(|l| l.starts_with("mph: "))
        .map(String::from)
        .collect()
}

fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// Rank 1 of 3 fails step 3 on its own, after the migration: the others would wait for it
/// in the halo's exchange without the agreement inside the step.
#[test]
fn a_failure_inside_a_step_on_one_rank_stops_every_rank_with_exit_3() {
    let out = temp_dir("mpi-failures", "in-step");
    let env = [("MPH_TEST_FAIL_RANK_STEP", "1:3")];
    let o = run_on(3, &env, &case_args(&out, &[]));
    let lines = mph_lines(&o);
    assert_eq!(o.status.code(), Some(3), "{lines:?}");
    assert_eq!(lines.len(), 1, "one message: {lines:?}");
    let l = &lines[0];
    assert!(
        l.starts_with("mph: rank 1: ") && l.contains("step 3: MPH_TEST_FAIL_RANK_STEP"),
        "{l}"
    );
    // The state before the failed step, kept as a checkpoint; the rows of the good steps.
    assert!(out.join("checkpoint_000002.mphckpt").is_file());
    assert_eq!(steps(&out).1.len(), 2);
    let s = summary(&out);
    let status = s["status"].as_str().unwrap();
    assert!(status.starts_with("failed on rank 1 (exit 3)"), "{status}");
    assert_eq!(s["steps"], 2);

    // The same step on the last of 2 ranks, continued from the checkpoint on one process
    // without the hook: the kept state is a good one.
    let out2 = temp_dir("mpi-failures", "in-step-np2");
    let env = [("MPH_TEST_FAIL_RANK_STEP", "1:1")];
    let o = run_on(2, &env, &case_args(&out2, &[]));
    let lines = mph_lines(&o);
    assert_eq!(o.status.code(), Some(3), "{lines:?}");
    assert_eq!(lines.len(), 1, "one message: {lines:?}");
    assert!(
        lines[0].starts_with("mph: rank 1: ") && lines[0].contains("step 1: "),
        "{lines:?}"
    );
    assert!(out2.join("checkpoint_000000.mphckpt").is_file());
    let resumed = std::process::Command::new(MPH)
        .args(["run", "--quiet", "--restart"])
        .arg(out.join("checkpoint_000002.mphckpt"))
        .output()
        .expect("mph runs");
    ok(&resumed, "one process from the kept checkpoint");
    assert_eq!(summary(&out)["steps"], 5);
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&out2);
}

/// A panic on rank 1 in step 3 aborts the job (MPI_Abort, exit 3) instead of leaving
/// rank 0 waiting; the checkpoint of step 2 stays.
#[test]
fn a_panic_on_one_rank_aborts_every_rank_with_exit_3() {
    let out = temp_dir("mpi-failures", "panic");
    let env = [("MPH_TEST_FAIL_RANK_STEP", "1:3:panic")];
    let mut args = case_args(&out, &[]);
    args.extend(["--checkpoint-interval".to_string(), "0.008".into()]);
    let o = run_on(2, &env, &args);
    let lines = mph_lines(&o);
    assert_eq!(o.status.code(), Some(3), "{lines:?}");
    assert!(
        lines
            .iter()
            .any(|l| l.starts_with("mph: rank 1: internal error") && l.contains("step 3")),
        "{lines:?}"
    );
    assert!(out.join("checkpoint_000002.mphckpt").is_file());
    let _ = std::fs::remove_dir_all(&out);
}

/// The text of a guard's message after `mph: `, an optional `rank r: ` and `run failed: `,
/// up to the one-process note of what is kept (`; the state of step …`).
fn guard_text(line: &str) -> String {
    let rest = line.strip_prefix("mph: ").expect("an mph line");
    let rest = match rest.strip_prefix("rank ") {
        Some(r) => r.split_once(": ").expect("rank r: …").1,
        None => rest,
    };
    let rest = rest.strip_prefix("run failed: ").unwrap_or(rest);
    rest.split("; the state of step")
        .next()
        .unwrap()
        .to_string()
}

/// `guards.wall_distance` just below the fluid's closest approach to the floor: the guard
/// fires at the same step on the same particle on one process and on 1, 2 and 3 ranks.
#[test]
fn the_wall_penetration_guard_stops_the_ranks_where_one_process_stops() {
    // The closest approach over the run, from a run that only warns.
    let warn = temp_dir("mpi-failures", "guard-warn");
    let one = std::process::Command::new(MPH)
        .args(["--threads", "1", "run"])
        .args(case_args(&warn, &["guards.action=warn"]))
        .output()
        .expect("mph runs");
    ok(&one, "one process, guards warn");
    let closest = summary(&warn)["guards"]["min_fluid_wall_distance"]
        .as_f64()
        .expect("one process records the closest fluid-wall distance");
    let warn2 = temp_dir("mpi-failures", "guard-warn-np2");
    ok(
        &run_on(2, &[], &case_args(&warn2, &["guards.action=warn"])),
        "2 ranks, guards warn",
    );
    let on_ranks = summary(&warn2)["guards"]["min_fluid_wall_distance"]
        .as_f64()
        .expect("the ranks record the closest fluid-wall distance");
    assert!(
        rel_diff(&[on_ranks], &[closest]) < 1e-6,
        "{on_ranks} vs {closest}"
    );

    // A limit the run crosses: one process stops, and so do the ranks.
    let limit = format!("guards.wall_distance={}", closest + 1e-3);
    let stop = temp_dir("mpi-failures", "guard-one");
    let o = std::process::Command::new(MPH)
        .args(["--threads", "1", "run"])
        .args(case_args(&stop, &[&limit]))
        .output()
        .expect("mph runs");
    let lines = mph_lines(&o);
    assert_eq!(o.status.code(), Some(3), "{lines:?}");
    let reference = guard_text(lines.last().expect("a message"));
    assert!(reference.contains("penetrated the wall"), "{reference}");
    // "step N (t = …): fluid particle ID at [x, y] is … from wall particle ID at …"
    let step = reference.split(' ').nth(1).unwrap().to_string();
    let wall = reference
        .split("wall particle ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .unwrap()
        .to_string();
    let particle = reference
        .split("fluid particle ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .unwrap()
        .to_string();
    let mut texts = Vec::new();
    for np in 1..=3 {
        let dir = temp_dir("mpi-failures", &format!("guard-np{np}"));
        let o = run_on(np, &[], &case_args(&dir, &[&limit]));
        let lines = mph_lines(&o);
        assert_eq!(o.status.code(), Some(3), "np = {np}: {lines:?}");
        assert_eq!(lines.len(), 1, "np = {np}: one message: {lines:?}");
        assert!(lines[0].starts_with("mph: rank "), "{lines:?}");
        let text = guard_text(&lines[0]);
        // The positions differ from one process's by the solvers' round-off (docs/parallel.md
        // "Compared with one process"): the step and the pair are the same.
        assert!(
            text.starts_with(&format!("step {step} "))
                && text.contains(&format!("fluid particle {particle} "))
                && text.contains(&format!("wall particle {wall} ")),
            "np = {np}: {text} vs one process's {reference}"
        );
        // A guard keeps the state it stopped at.
        assert!(dir
            .join(format!(
                "checkpoint_{:06}.mphckpt",
                step.parse::<usize>().unwrap()
            ))
            .is_file());
        texts.push(text);
        let _ = std::fs::remove_dir_all(&dir);
    }
    assert!(texts.windows(2).all(|w| w[0] == w[1]), "{texts:?}");
    for d in [warn, warn2, stop] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// `on_solver_failure = "continue"` with too few iterations: every step goes on with its
/// last iterate on the ranks, as on one process.
#[test]
fn continue_goes_on_with_the_last_iterate_on_the_ranks() {
    let sets = [
        "solver.max_iterations=10",
        "solver.on_solver_failure=continue",
    ];
    let one = temp_dir("mpi-failures", "continue-one");
    let o = std::process::Command::new(MPH)
        .args(["--threads", "1", "run"])
        .args(case_args(&one, &sets))
        .output()
        .expect("mph runs");
    ok(&o, "one process, continue");
    let (header, reference) = steps(&one);
    let col = |name: &str| header.iter().position(|h| h == name).expect(name);
    let mut rows_of = Vec::new();
    for np in [1, 2] {
        let dir = temp_dir("mpi-failures", &format!("continue-np{np}"));
        let o = run_on(np, &[], &case_args(&dir, &sets));
        ok(&o, &format!("np = {np}, continue"));
        let lines = mph_lines(&o);
        assert_eq!(lines.len(), 1, "one warning: {lines:?}");
        assert!(
            lines[0].contains("warning: step 1") && lines[0].contains("did not converge"),
            "{lines:?}"
        );
        let s = summary(&dir);
        assert_eq!(s["status"], "completed");
        assert_eq!(s["unconverged_steps"], 5);
        let (h, rows) = steps(&dir);
        assert_eq!(rows.len(), 5);
        for (r, want) in rows.iter().zip(&reference) {
            assert_eq!(r[col("converged")], "0", "np = {np}, step {}", r[0]);
            assert_eq!(r[col("iterations")], "10", "np = {np}, step {}", r[0]);
            for name in ["rel_residual", "kinetic_energy", "max_speed"] {
                let c = h.iter().position(|x| x == name).unwrap();
                let (a, b): (f64, f64) = (r[c].parse().unwrap(), want[col(name)].parse().unwrap());
                assert!(
                    rel_diff(&[a], &[b]) < 1e-6,
                    "np = {np}, step {}: {name} {a} vs one process {b}",
                    r[0]
                );
            }
            let residual: f64 = r[col("rel_residual")].parse().unwrap();
            assert!(residual > 1e-6, "not converged: {residual}");
        }
        rows_of.push(rows);
        let _ = std::fs::remove_dir_all(&dir);
    }
    // The same rows on 1 and 2 ranks, but for the timings and the rank count.
    let same: Vec<usize> = (0..header.len())
        .filter(|&c| !header[c].ends_with("_seconds") && header[c] != "ranks")
        .collect();
    for (a, b) in rows_of[0].iter().zip(&rows_of[1]) {
        for &c in &same {
            assert_eq!(a[c], b[c], "step {}: {}", a[0], header[c]);
        }
    }
    let _ = std::fs::remove_dir_all(&one);

    // The case's own solver (the distributed multigrid) out of iterations too, at the
    // shipped l (at 2e-3 the case has fewer fluid rows than multigrid.coarsest_size).
    let sets = [
        "spacing=1e-3",
        "solver.method=sa-cheb-mgcg",
        "solver.max_iterations=4",
        "solver.on_solver_failure=continue",
    ];
    let one = temp_dir("mpi-failures", "continue-mg-one");
    let o = std::process::Command::new(MPH)
        .args(["--threads", "1", "run"])
        .args(case_args(&one, &sets))
        .output()
        .expect("mph runs");
    ok(&o, "one process, multigrid, continue");
    let (header, reference) = steps(&one);
    let col = |name: &str| header.iter().position(|h| h == name).expect(name);
    let dir = temp_dir("mpi-failures", "continue-mg-np2");
    ok(
        &run_on(2, &[], &case_args(&dir, &sets)),
        "2 ranks, multigrid, continue",
    );
    assert_eq!(summary(&dir)["unconverged_steps"], 5);
    let (_, rows) = steps(&dir);
    assert_eq!(rows.len(), 5);
    for (r, want) in rows.iter().zip(&reference) {
        assert_eq!(r[col("converged")], "0", "step {}", r[0]);
        assert_eq!(r[col("iterations")], "4", "step {}", r[0]);
        for name in ["rel_residual", "kinetic_energy"] {
            let (a, b): (f64, f64) = (
                r[col(name)].parse().unwrap(),
                want[col(name)].parse().unwrap(),
            );
            assert!(
                rel_diff(&[a], &[b]) < 1e-6,
                "multigrid, step {}: {name} {a} vs one process {b}",
                r[0]
            );
        }
    }
    for d in [one, dir] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// The multigrid keys the distributed hierarchy does not have are refused before anything
/// is written.
#[test]
fn sub_cell_aggregates_are_refused_on_the_ranks_naming_the_key() {
    let out = temp_dir("mpi-failures", "split");
    let mut args = vec![shipped_case("dam_break_2d.toml"), "--quiet".into()];
    for s in ["spacing=2e-3", "multigrid.first_aggregate_split=2"] {
        args.extend(["--set".to_string(), s.to_string()]);
    }
    args.extend(["--out".to_string(), out.display().to_string()]);
    let o = run_on(2, &[], &args);
    let lines = mph_lines(&o);
    assert_eq!(o.status.code(), Some(2), "{lines:?}");
    assert_eq!(lines.len(), 1, "one message: {lines:?}");
    assert!(
        lines[0].contains("rank 0") && lines[0].contains("multigrid.first_aggregate_split"),
        "{lines:?}"
    );
    assert!(!out.exists(), "nothing written before the refusal");
}
