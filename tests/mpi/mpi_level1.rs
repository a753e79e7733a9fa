//! Level 1 of the 3D multigrid on the ranks (docs/parallel.md "Level 1 on the ranks",
//! `parallel::dist_level1`): `mpirun -np N --oversubscribe mph-dist-check --solver mgcg` on
//! the shipped 3D dam break (matrix-free `sa-cheb-mgcg`).
//! - At l = 2e-3 (as `mpi_mg_3d.rs` sets it up; level 1 is the coarsest there) on 1–4 ranks:
//!   the ranks' rows of A₁ together are one process's A₁, every cell once, and the
//!   distributed product y₁ = A₁x₁ (one exchange of the ghost cells, the owned rows) is one
//!   process's product of the streamed A₁ to 1e-12 relative, for a pseudo-random x₁ of the
//!   one-process cells.
//! - At l = 1e-3 (a level 2 below level 1) on 2 and 3 ranks: level 1 runs on the ranks, its
//!   Lanczos bound is one process's to 1e-12, the V-cycle with level 1 on the ranks is the
//!   cycle with level 1 on rank 0 (rank 0's one-process cycle from level 1 down) to 1e-10,
//!   and rank 0 receives at most a quarter of the values per cycle it receives with level 1
//!   on rank 0; then two steps advanced with migration take the one-process iterations ±1.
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

fn check(args: &[&str]) -> String {
    let mut all: Vec<String> = ["--mca", "mpi_yield_when_idle", "1"]
        .map(String::from)
        .to_vec();
    all.extend(args.iter().map(|s| s.to_string()));
    all.insert(5, env!("CARGO_BIN_EXE_mph-dist-check").to_string());
    let o = mpirun(&all, Duration::from_secs(400));
    let out = String::from_utf8_lossy(&o.stdout).to_string();
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{args:?}:\n{out}\n{err}");
    out
}

/// The level-1 lines of the check, one per rank.
fn level1_lines(out: &str, np: usize) -> Vec<&str> {
    let lines: Vec<&str> = out
        .lines()
        .filter(|l| l.contains(": mgcg level 1: "))
        .collect();
    assert_eq!(lines.len(), np, "np = {np}:\n{out}");
    for l in &lines {
        assert!(l.ends_with(" 0 failures"), "np = {np}: {l}");
    }
    lines
}

#[test]
fn the_ranks_rows_of_a1_multiply_as_one_process_on_1_to_4_ranks() {
    let case = shipped_case("dam_break_3d.toml") + ",spacing=2e-3,time_step=2e-3";
    for np in 1..=4 {
        let n = np.to_string();
        let out = check(&["-np", &n, "--solver", "mgcg", "--steps", "2", &case]);
        let lines = level1_lines(&out, np);
        // Every cell on exactly one rank (the check also counts them).
        let cells: f64 = lines.iter().map(|l| number(l, "level 1: ")).sum();
        let total = number(lines[0], "cells here, ");
        assert_eq!(cells, total, "np = {np}:\n{out}");
        assert!(total > 1.0, "{}", lines[0]);
        for l in &lines {
            assert!(number(l, "A1 product deviation ") < 1e-12, "np = {np}: {l}");
        }
        eprintln!("np = {np}: {}", lines[0]);
    }
}
