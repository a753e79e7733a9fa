//! Level 1 of the 3D multigrid on the ranks (docs/parallel.md "Level 1 on the ranks",
//! `parallel::dist_level1`): `mpirun -np N --oversubscribe mph-dist-check --solver mgcg` on
//! the shipped 3D dam break (matrix-free `sa-cheb-mgcg`).
//! - At l = 2e-3 (as `mpi_mg_3d.rs` sets it up; level 1 is the coarsest there) on 1–4 ranks:
//!   the ranks' rows of A₁ together are one process's A₁, every cell once, and the
//!   distributed product y₁ = A₁x₁ (one exchange of the ghost cells, the owned rows) is one
//!   process's product of the streamed A₁ to 1e-12 relative, for a pseudo-random x₁ of the
//!   one-process cells.
//! - At l = 1e-3 (a level 2 below level 1) on 1–4 ranks: level 1 runs on the ranks, its
//!   Lanczos bound is one process's to 1e-12, the V-cycle with level 1 on the ranks is the
//!   cycle with level 1 on rank 0 (rank 0's one-process cycle from level 1 down, A₁
//!   gathered for the comparison) to 1e-10, and rank 0 receives under 3/4 of the values
//!   per cycle it receives with level 1 on rank 0. The build sends rank 0 no A₁: A₂ summed
//!   on rank 0 from the ranks' parts is one process's A₂ (same pattern, every block to
//!   1e-13 of its largest entry), and what rank 0 received at the build is exactly the
//!   parts' bytes. Then three steps advanced with migration and the kept hierarchy take
//!   the one-process iterations ±1 with level 1 staying on the ranks.
//! - Level 2 on the ranks (`dist_level2`, the same runs): A₂'s rows assembled on their
//!   owners are one process's rows to 1e-13 and rank 0's summed rows bit for bit, every
//!   aggregate on one rank; the distributed A₂ product and its Lanczos bound are one
//!   process's to 1e-12; rank 0 receives fewer bytes than its gather of the parts.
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

/// The check's level-2 lines (`dist_level2`, one per rank): every aggregate's row of A₂ on
/// exactly one rank, each one process's row (same pattern, blocks to 1e-13 of A₂'s largest
/// entry) and rank 0's row of the gathered sum bit for bit, the distributed product one
/// process's to 1e-12 and the Lanczos bound to 1e-12; on several ranks rank 0 receives
/// fewer bytes at the assembly than its gather of the parts (`gathered`).
fn level2_on_the_ranks(out: &str, np: usize, gathered: f64) {
    let lines: Vec<&str> = out
        .lines()
        .filter(|l| l.contains(": mgcg level 2: "))
        .collect();
    assert_eq!(lines.len(), np, "np = {np}:\n{out}");
    let total = number(lines[0], "here, ");
    let owned: f64 = lines.iter().map(|l| number(l, "mgcg level 2: ")).sum();
    assert_eq!(owned, total, "np = {np}: {lines:?}");
    assert!(total > 1.0, "{}", lines[0]);
    for l in &lines {
        assert!(l.ends_with(" 0 failures"), "np = {np}: {l}");
        assert!(number(l, "A2 rows deviation ") < 1e-13, "np = {np}: {l}");
        assert_eq!(number(l, "bit for bit "), total, "np = {np}: {l}");
        assert!(number(l, "A2 product deviation ") < 1e-12, "np = {np}: {l}");
        assert!(number(l, "(one process ") > 0.0, "{l}");
        assert!(number(l, ", deviation ") < 1e-12, "np = {np}: {l}");
        // One rank has no one to receive from; several ranks all exchange.
        let received = number(l, "assembly: received ");
        assert_eq!(received == 0.0, np == 1, "np = {np}: {l}");
    }
    let root = lines
        .iter()
        .find(|l| l.starts_with("rank 0 "))
        .expect("rank 0's level-2 line");
    if np > 1 {
        assert!(
            number(root, "assembly: received ") < gathered,
            "np = {np}: {root} (the gather: {gathered} B)"
        );
    }
    eprintln!("np = {np}: {root}");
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

#[test]
fn level_1_on_the_ranks_is_the_rank_0_cycle_and_takes_the_one_process_iterations() {
    // l = 1e-3: 252 level-1 cells, 64 level-2 aggregates below them.
    let case = shipped_case("dam_break_3d.toml") + ",spacing=1e-3";
    for np in 1..=4 {
        let n = np.to_string();
        let out = check(&["-np", &n, "--solver", "mgcg", "--steps", "1", &case]);
        let lines = level1_lines(&out, np);
        for l in &lines {
            assert!(l.contains("level 1 on the ranks: true"), "np = {np}: {l}");
            // No A₁ leaves the ranks at the build; every rank sends its part of A₂.
            assert_eq!(number(l, "build: A1 sent "), 0.0, "np = {np}: {l}");
            assert!(number(l, "A2 part sent ") > 0.0, "np = {np}: {l}");
            assert!(
                number(l, "deviation from level 1 on rank 0 ") < 1e-10,
                "{l}"
            );
            assert!(number(l, "(one process ") > 0.0, "{l}");
        }
        let root = lines
            .iter()
            .find(|l| l.starts_with("rank 0 "))
            .expect("rank 0's line");
        let ranks = number(root, "(rank 0 all ranks: ");
        let on_root = number(root, "with level 1 on rank 0 ");
        let on_root_all = field(root, "with level 1 on rank 0 ");
        let on_root_all: f64 = root
            .split(&format!("with level 1 on rank 0 {on_root_all} ("))
            .nth(1)
            .and_then(|r| r.split(')').next())
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(|| panic!("rank 0's values with level 1 on rank 0 in {root}"));
        assert!(on_root > 0.0, "{root}");
        // A₂ from the parts is one process's, and rank 0 received the parts and nothing else.
        let a2 = number(root, "A2 deviation ");
        assert!(a2 < 1e-13, "np = {np}: {root}");
        let received = number(root, "rank 0 received ");
        assert!(received > 0.0, "{root}");
        assert_eq!(received, number(root, "(all ranks "), "np = {np}: {root}");
        // Fewer values: level 2's partial sums instead of level 1's (2.3× fewer on 2
        // ranks, 1.7× on 3 at this size: P₁'s smoothing reaches the neighbours' level-2
        // aggregates, a layer as wide as a small rank's share).
        assert!(
            ranks > 0.0 && 4.0 * ranks < 3.0 * on_root_all,
            "np = {np}: {root}"
        );
        eprintln!("np = {np}: {root}");
        level2_on_the_ranks(&out, np, number(root, "rank 0 received "));
    }
    // Steps with migration (twice the shipped Δt/l) and the shipped kept hierarchy: the
    // one-process iterations, and level 1 stays on the ranks after the particles moved
    // (the values per cycle stay those of level 2).
    let case = case + ",time_step=2e-3";
    let out = check(&["-np", "2", "--solver", "mgcg", "--advance", "3", &case]);
    let steps: Vec<&str> = out.lines().filter(|l| l.contains(": step ")).collect();
    assert_eq!(steps.len(), 6, "{out}");
    for l in &steps {
        let its = number(l, "CG ") as i64;
        let one = number(l, "(one process ") as i64;
        assert!((its - one).abs() <= 1, "{l}");
        assert!(number(l, "velocity deviation ") < 1e-6, "{l}");
    }
    for rank in ["rank 0 ", "rank 1 "] {
        let values: Vec<f64> = steps
            .iter()
            .filter(|l| l.starts_with(rank))
            .map(|l| number(l, "coarse values per cycle "))
            .collect();
        assert!(
            values.iter().all(|&v| v > 0.0 && v <= 1.5 * values[0]),
            "{rank}: {values:?}"
        );
    }
    let migrated: u64 = out
        .lines()
        .filter(|l| l.contains(" advanced "))
        .map(|l| field(l, "migrated ").parse::<u64>().expect("a count"))
        .max()
        .expect("a summary");
    assert!(migrated > 0, "{out}");
}
