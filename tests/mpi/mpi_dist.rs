//! One time step's system on real MPI ranks (docs/parallel.md "Distributed system"):
//! `mpirun -np 1..4 --oversubscribe mph-dist-check` on the 2D dam break, the 3D dam break and
//! the periodic, wall-heavy 3D case, one step in. Every rank checks its owned rows of b, of
//! A's diagonal blocks and of y = A x against one process bit for bit, and that Jacobi-CG
//! with exact sums on the N ranks takes the one-process iterations to the same solution bits
//! (src/bin/mph-dist-check.rs); the test compares the printed iterations and Σ x² across
//! ranks and rank counts. Then many steps advanced on the ranks with particle migration
//! (`--advance K`): every rank checks its owned particles' positions and velocities against
//! one process advancing the same steps with the same solver, bit for bit, and the
//! iterations of every step; the test compares the iterations across rank counts and that
//! particles did migrate. And a rank with bad input stops every rank with exit 2, naming
//! itself, without a hang.
#![cfg(feature = "mpi")]

use crate::common::{mpirun, shipped_case};
use std::time::Duration;

/// The value after `key` in a printed line, up to the next separator.
fn field<'a>(line: &'a str, key: &str) -> &'a str {
    let rest = line
        .split(key)
        .nth(1)
        .unwrap_or_else(|| panic!("{key} in {line}"));
    rest.split([',', ';', ' ']).next().expect("a value")
}

#[test]
fn a_step_system_and_its_jacobi_cg_on_1_to_4_ranks_are_the_one_process_bits() {
    let small = ",spacing=2e-3,time_step=2e-3";
    let cases = [
        shipped_case("dam_break_2d.toml"),
        shipped_case("dam_break_3d.toml") + small,
        shipped_case("dam_break_3d_thick_walls.toml") + small,
    ];
    let mut per_np: Vec<Vec<(String, String)>> = Vec::new();
    for np in 1..=4 {
        let mut args = vec![
            "-np".to_string(),
            np.to_string(),
            env!("CARGO_BIN_EXE_mph-dist-check").to_string(),
            "--steps".into(),
            "1".into(),
        ];
        args.extend(cases.iter().cloned());
        let o = mpirun(&args, Duration::from_secs(300));
        let out = String::from_utf8_lossy(&o.stdout);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "np = {np}:\n{out}\n{err}");
        let lines: Vec<&str> = out.lines().filter(|l| l.starts_with("rank ")).collect();
        assert_eq!(lines.len(), np * cases.len(), "np = {np}:\n{out}");
        assert!(lines.iter().all(|l| l.ends_with(" 0 failures")), "{out}");
        // Every rank but on one process exchanges with some neighbour.
        if np > 1 {
            assert!(
                lines.iter().all(|l| field(l, "x per product ") != "0"),
                "{out}"
            );
        }
        let summary: Vec<(String, String)> = cases
            .iter()
            .map(|c| {
                let mut seen: Vec<(String, String)> = lines
                    .iter()
                    .filter(|l| l.contains(&format!(": {c}: ")))
                    .map(|l| (field(l, "CG ").to_string(), field(l, "Σx² ").to_string()))
                    .collect();
                assert_eq!(seen.len(), np, "np = {np}: {c}:\n{out}");
                seen.dedup();
                assert_eq!(seen.len(), 1, "np = {np}: {c}: ranks differ: {seen:?}");
                let it: usize = seen[0].0.parse().expect("iterations");
                assert!(it > 10, "{c}: a real solve takes iterations: {it}");
                seen[0].clone()
            })
            .collect();
        per_np.push(summary);
    }
    // The same iterations and Σ x² bits for every number of ranks.
    assert!(per_np.windows(2).all(|w| w[0] == w[1]), "{per_np:#?}");
}

#[test]
fn many_steps_with_migration_on_1_to_4_ranks_are_the_one_process_bits() {
    // (case, steps): small cases, few steps, Δt = 4 l/(m/s) (4× the shipped Δt/l) so that
    // particles cross cells within the few steps; all in one launch per rank count.
    let fast = ",spacing=2e-3,time_step=4e-3";
    let cases = [
        (shipped_case("dam_break_2d.toml") + ",time_step=4e-3", 10),
        (shipped_case("dam_break_3d.toml") + fast, 2),
        (shipped_case("dam_break_3d_thick_walls.toml") + fast, 2),
    ];
    let mut per_np: Vec<Vec<Vec<usize>>> = Vec::new();
    for np in 1..=4 {
        let mut summary = Vec::new();
        let mut migrated_total = 0;
        for (case, steps) in &cases {
            let args = vec![
                "-np".to_string(),
                np.to_string(),
                env!("CARGO_BIN_EXE_mph-dist-check").to_string(),
                "--advance".into(),
                steps.to_string(),
                case.clone(),
            ];
            let o = mpirun(&args, Duration::from_secs(300));
            let out = String::from_utf8_lossy(&o.stdout);
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(o.status.success(), "np = {np}: {case}:\n{out}\n{err}");
            let lines: Vec<&str> = out
                .lines()
                .filter(|l| l.starts_with("rank ") && l.contains(" advanced "))
                .collect();
            assert_eq!(lines.len(), np, "np = {np}: {case}:\n{out}");
            assert!(lines.iter().all(|l| l.ends_with(" 0 failures")), "{out}");
            // Each rank printed every step.
            let step_lines = out.lines().filter(|l| l.contains(": step ")).count();
            assert_eq!(step_lines, np * steps, "np = {np}: {case}:\n{out}");
            let mut seen: Vec<(String, String)> = lines
                .iter()
                .map(|l| {
                    (
                        // A comma-separated list: up to the `;`.
                        l.split(" iterations ")
                            .nth(1)
                            .and_then(|r| r.split(';').next())
                            .expect("iterations")
                            .to_string(),
                        field(l, "migrated ").to_string(),
                    )
                })
                .collect();
            seen.dedup();
            assert_eq!(seen.len(), 1, "np = {np}: {case}: ranks differ: {seen:?}");
            let (its, migrated) = seen.pop().expect("one");
            let migrated: u64 = migrated.parse().expect("a count");
            let its: Vec<usize> = its
                .split(',')
                .map(|i| i.parse().expect("a count"))
                .collect();
            assert_eq!(its.len(), *steps, "{case}: {its:?}");
            assert!(its.iter().all(|&i| i > 10), "{case}: real solves: {its:?}");
            if np == 1 {
                assert_eq!(migrated, 0, "{case}: one rank has nowhere to migrate to");
            }
            migrated_total += migrated;
            eprintln!("np = {np}: {case}: iterations {its:?}, {migrated} particles migrated");
            summary.push(its);
        }
        // On more ranks particles do change rank.
        if np > 1 {
            assert!(migrated_total > 0, "np = {np}: no particle migrated");
        }
        per_np.push(summary);
    }
    // The same iterations at every step for every number of ranks.
    assert!(per_np.windows(2).all(|w| w[0] == w[1]), "{per_np:#?}");
}

#[test]
fn a_rank_with_bad_input_stops_every_rank_with_exit_2_and_is_named() {
    let bin = env!("CARGO_BIN_EXE_mph-dist-check").to_string();
    let good = shipped_case("dam_break_2d.toml");
    let missing = shipped_case("no_such_case.toml");
    // MPMD: rank 0 reads a good case, rank 1 a missing one; the one-step check and the
    // many-step one.
    for mode in [vec![], vec!["--advance", "2"]] {
        let mut args: Vec<&str> = vec!["-np", "1", &bin];
        args.extend(&mode);
        args.extend([good.as_str(), ":", "-np", "1", &bin]);
        args.extend(&mode);
        args.push(&missing);
        let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
        let o = mpirun(&args, Duration::from_secs(120));
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{mode:?}: {err}");
        assert!(
            err.contains("mph-dist-check: rank 1: ") && err.contains("no_such_case.toml"),
            "{err}"
        );
        assert!(
            err.contains("rank 0: stopping: rank 1 could not use the case"),
            "{err}"
        );
        assert!(!err.contains("panicked"), "{err}");
    }
}
