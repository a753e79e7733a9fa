//! The distributed multigrid (docs/parallel.md "Hierarchy", `parallel::dist_multigrid`) on
//! real MPI ranks: `mpirun -np 1..4 --oversubscribe mph-dist-check --solver mgcg` on the
//! shipped 2D dam break (`sa-cheb-mgcg`, assembled A). Every rank checks that its rows get
//! their one-process index and cell, that the distributed V-cycle applied to a vector is the
//! one-process `MgPreconditioner` to round-off, that the spectral estimate is the
//! one-process one, and that the multigrid CG takes the shipped one-process solver's
//! iterations (±1); then several steps advanced with migration, each step's iterations
//! against the one-process run of the shipped solver and the velocities to round-off; the
//! test asserts the same per step on every rank and rank count, and far fewer iterations
//! than the exact Jacobi-CG of the same steps. A 3D case the ranks' multigrid does not run
//! (sub-cell first aggregates) is refused with exit 2 (the 3D checks: `mpi_level1.rs`).
#![cfg(feature = "mpi")]

use crate::common::{mpirun, shipped_case};
use std::time::Duration;

/// The value after `key` in a printed line, up to the next separator.
fn field<'a>(line: &'a str, key: &str) -> &'a str {
    let rest = line
        .split(key)
        .nth(1)
        .unwrap_or_else(|| panic!("{key} in {line}"));
    rest.split([',', ';', ' ', ')']).next().expect("a value")
}

fn number(line: &str, key: &str) -> f64 {
    field(line, key)
        .parse()
        .unwrap_or_else(|e| panic!("{key} in {line}: {e}"))
}

/// The per-step iterations of a summary line (`iterations 58,60,53; …`).
fn iterations_list(line: &str) -> Vec<usize> {
    line.split("iterations ")
        .nth(1)
        .and_then(|r| r.split(';').next())
        .unwrap_or_else(|| panic!("iterations in {line}"))
        .split(',')
        .map(|v| v.parse().expect("a count"))
        .collect()
}

fn check(args: &[&str]) -> String {
    let mut all: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    all.insert(2, env!("CARGO_BIN_EXE_mph-dist-check").to_string());
    let o = mpirun(&all, Duration::from_secs(300));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{args:?}:\n{out}\n{err}");
    out
}

/// The shipped case with the hierarchy built at every step, as the distributed multigrid
/// builds it (it does not keep a hierarchy between steps yet).
fn case_2d(extra: &str) -> String {
    shipped_case("dam_break_2d.toml") + ",multigrid.rebuild_interval=1" + extra
}

#[test]
fn the_distributed_cycle_is_the_one_process_cycle_and_takes_its_iterations() {
    let case = case_2d("");
    for np in 1..=4 {
        let n = np.to_string();
        let out = check(&["-np", &n, "--solver", "mgcg", "--steps", "3", &case]);
        let lines: Vec<&str> = out.lines().filter(|l| l.contains(": mgcg ")).collect();
        assert_eq!(lines.len(), np, "np = {np}:\n{out}");
        for l in &lines {
            assert!(l.ends_with(" 0 failures"), "np = {np}: {l}");
            // The cycle to round-off (the check on every rank fails above 1e-10).
            let dev = number(l, "preconditioner deviation ");
            assert!(dev < 1e-10, "np = {np}: {l}");
            let its = number(l, "mgcg ") as i64;
            let one = number(l, "(one process ") as i64;
            let jacobi = number(l, "jacobi ") as i64;
            assert!((its - one).abs() <= 1, "np = {np}: {l}");
            // A real hierarchy, and the reason for it.
            assert!(its > 3 && 3 * its < jacobi, "np = {np}: {l}");
            assert!(number(l, "rows, ") > 1.0, "{l}");
            if np > 1 {
                assert!(number(l, "coarse values per cycle ") > 0.0, "{l}");
            }
        }
        eprintln!("np = {np}: {}", lines[0]);
    }
}

#[test]
fn many_steps_with_migration_take_the_one_process_multigrid_iterations() {
    // Δt = 4 l/(m/s) as in tests/mpi_dist.rs, so that particles cross cells in few steps.
    let case = case_2d(",time_step=4e-3");
    let steps = 6;
    let s = steps.to_string();
    let mut jacobi_iterations: Vec<usize> = Vec::new();
    for np in [1, 2, 4] {
        let n = np.to_string();
        let out = check(&["-np", &n, "--solver", "mgcg", "--advance", &s, &case]);
        let step_lines: Vec<&str> = out.lines().filter(|l| l.contains(": step ")).collect();
        assert_eq!(step_lines.len(), np * steps, "np = {np}:\n{out}");
        let summaries: Vec<&str> = out.lines().filter(|l| l.contains(" advanced ")).collect();
        assert_eq!(summaries.len(), np, "np = {np}:\n{out}");
        assert!(
            summaries.iter().all(|l| l.ends_with(" 0 failures")),
            "{out}"
        );
        for l in &step_lines {
            let its = number(l, "CG ") as i64;
            let one = number(l, "(one process ") as i64;
            assert!((its - one).abs() <= 1, "np = {np}: {l}");
            assert!(number(l, "velocity deviation ") < 1e-6, "{l}");
        }
        // 2 ranks migrate nothing in these few steps (their cut lies where the fluid is
        // slow); 4 do.
        if np == 4 {
            let migrated: u64 = summaries
                .iter()
                .map(|l| field(l, "migrated ").parse::<u64>().expect("a count"))
                .max()
                .expect("a rank");
            assert!(migrated > 0, "np = {np}: no particle migrated:\n{out}");
        }
        if np == 2 {
            // The same steps with the exact Jacobi-CG: several times the iterations.
            let out = check(&["-np", &n, "--advance", &s, &case]);
            let line = out
                .lines()
                .find(|l| l.contains(" advanced "))
                .expect("a summary");
            jacobi_iterations = iterations_list(line);
            let line = summaries[0];
            let mg = iterations_list(line);
            assert_eq!(mg.len(), steps, "{line}");
            for (m, j) in mg.iter().zip(&jacobi_iterations) {
                assert!(
                    3 * m < *j,
                    "multigrid {mg:?} against Jacobi {jacobi_iterations:?}"
                );
            }
            eprintln!("multigrid {mg:?}, Jacobi {jacobi_iterations:?}");
        }
    }
    assert_eq!(jacobi_iterations.len(), steps);
}

#[test]
fn a_3d_case_the_ranks_cannot_run_is_refused_with_exit_2_and_a_reason() {
    // The thick-walls case ships sub-cell first aggregates (`first_aggregate_split = 2`),
    // which the ranks' level 1 (whole cells) does not do.
    let bin = env!("CARGO_BIN_EXE_mph-dist-check").to_string();
    let case = shipped_case("dam_break_3d_thick_walls.toml") + ",spacing=2e-3";
    let args: Vec<String> = ["-np", "2", &bin, "--solver", "mgcg", "--steps", "0", &case]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let o = mpirun(&args, Duration::from_secs(120));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("multigrid.first_aggregate_split"), "{err}");
    assert!(!err.contains("panicked"), "{err}");
}
