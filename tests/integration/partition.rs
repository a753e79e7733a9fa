//! `mph partition` (docs/cli.md, docs/parallel.md) and the refusal of a multi-rank
//! `mph run`: no MPI needed.

use crate::common::{build, mph, shipped_case, DAM_BREAK_2D, DAM_BREAK_3D};
use mph::cli::partition::partition_tables;
use mph::parallel::decomposition::list_cutoff;
use mph::parallel::{Decomposition, WorkWeights};
use mph::simulation::Simulation;

/// Per-rank rows that add up to the case and ghosts that match the neighbour lists.
fn check_tables<const D: usize>(sim: &Simulation<D>) {
    let p = &sim.particles;
    let tables = partition_tables(sim, &[1, 2, 3, 4], WorkWeights::default()).unwrap();
    for t in &tables {
        assert_eq!(t.rows.len(), t.ranks);
        let fluid: usize = t.rows.iter().map(|r| r.fluid).sum();
        let wall: usize = t.rows.iter().map(|r| r.wall).sum();
        assert_eq!(
            (fluid, fluid + wall),
            (p.fluid_count(), p.len()),
            "ranks {}",
            t.ranks
        );
        let work: f64 = t.rows.iter().map(|r| r.work).sum();
        let expect = p.fluid_count() as f64 + 0.05 * (p.len() - p.fluid_count()) as f64;
        assert!(
            (work - expect).abs() < 1e-6 * expect,
            "work {work} vs {expect}"
        );
        let max = t.rows.iter().map(|r| r.work).fold(0.0, f64::max);
        assert!((t.imbalance - max * t.ranks as f64 / work).abs() < 1e-9);
        // Within the bound of the cut: one cell's work above the mean.
        let dec = Decomposition::new(&sim.grid, &p.kind, WorkWeights::default(), t.ranks).unwrap();
        let largest = *dec.cell_weight.iter().max().unwrap() as f64 / 1000.0;
        let bound = 1.0 + largest * t.ranks as f64 / work;
        assert!(
            t.imbalance <= bound + 1e-12,
            "ranks {}: imbalance {} > {bound}",
            t.ranks,
            t.imbalance
        );
    }
    // One rank: no ghosts, no neighbours, balance 1.
    let one = &tables[0].rows[0];
    assert_eq!(
        (one.ghosts, one.neighbours, tables[0].imbalance),
        (0, 0, 1.0)
    );
    // The ghosts of each rank are the non-owned entries of its particles' lists in the
    // simulation's own neighbour lists.
    let cutoff = list_cutoff(&sim.model, &p.kind);
    for t in &tables[1..] {
        let dec = Decomposition::new(&sim.grid, &p.kind, WorkWeights::default(), t.ranks).unwrap();
        for (r, row) in t.rows.iter().enumerate() {
            let owned = |i: usize| dec.owner_of_particle(&sim.grid, i) == r;
            let mut listed: Vec<usize> = (0..p.len())
                .filter(|&i| owned(i))
                .flat_map(|i| sim.nbrs.range(i).map(|e| sim.nbrs.j[e] as usize))
                .filter(|&j| !owned(j))
                .collect();
            listed.sort_unstable();
            listed.dedup();
            let ghosts = dec.ghost_particles(&sim.grid, &p.x, sim.domain.as_ref(), r, &cutoff);
            assert_eq!(ghosts, listed, "ranks {}, rank {r}", t.ranks);
            assert_eq!(row.ghosts, listed.len());
            let fluid_ghosts = listed.iter().filter(|&&j| p.kind[j].is_unknown()).count();
            assert_eq!(row.fluid_ghosts, fluid_ghosts);
        }
    }
}

#[test]
fn tables_add_up_and_ghosts_are_the_lists_entries_2d() {
    check_tables(&build::<2>(DAM_BREAK_2D, &[]));
}

#[test]
fn tables_add_up_and_ghosts_are_the_lists_entries_3d() {
    check_tables(&build::<3>(
        DAM_BREAK_3D,
        &["spacing=2e-3", "time_step=2e-3"],
    ));
}

#[test]
fn tables_add_up_and_ghosts_are_the_lists_entries_3d_periodic() {
    let text = include_str!("../../cases/dam_break_3d_thick_walls.toml");
    check_tables(&build::<3>(text, &["spacing=2e-3", "time_step=2e-3"]));
}

#[test]
fn the_command_prints_a_table_per_rank_count() {
    let o = mph(&[
        "partition",
        &shipped_case("dam_break_2d.toml"),
        "--ranks",
        "1,3",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(out.contains("400 fluid + 416 wall particles"), "{out}");
    assert!(out.contains("ranks 1: imbalance 1.000"), "{out}");
    assert!(out.contains("ranks 3: imbalance"), "{out}");
    // Header and one row per rank in each table.
    let rows = out
        .lines()
        .filter(|l| {
            l.trim_start()
                .chars()
                .next()
                .is_some_and(|c| c.is_ascii_digit())
        })
        .count();
    assert_eq!(rows, 1 + 3, "{out}");
}

#[test]
fn bad_arguments_exit_2_naming_the_argument() {
    let case = shipped_case("dam_break_2d.toml");
    for (args, named) in [
        (vec!["--ranks", "0"], "--ranks"),
        (vec!["--ranks", "two"], "--ranks"),
        (
            vec!["--ranks", "2", "--wall-weight", "1.5"],
            "--wall-weight",
        ),
        (vec!["--ranks", "2", "--wall-weight=-1"], "--wall-weight"),
    ] {
        let mut all = vec!["partition", case.as_str()];
        all.extend(&args);
        let o = mph(&all);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(named), "{args:?}: {err}");
    }
    let o = mph(&["partition", "no/such/case.toml", "--ranks", "2"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("no/such/case.toml"));
}

// With the feature `mpi` the same start is a distributed run (tests/mpi_run.rs), and a
// pretend launcher environment without `mpirun` is not one MPI can start from.
#[cfg(not(feature = "mpi"))]
#[test]
fn run_refuses_to_start_as_one_of_several_ranks() {
    for var in ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE"] {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_mph"))
            .args([
                "run",
                &shipped_case("dam_break_2d.toml"),
                "--quiet",
                "--out",
            ])
            .arg(crate::common::temp_dir("partition", "refused"))
            .env(var, "4")
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{err}");
        assert!(err.contains("4 MPI ranks") && err.contains(var), "{err}");
        assert!(err.contains("--features mpi"), "{err}");
        assert!(!crate::common::temp_dir("partition", "refused").exists());
    }
}
