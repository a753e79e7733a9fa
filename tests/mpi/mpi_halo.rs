//! The halo exchange on real MPI ranks (docs/parallel.md): `mpirun -np 1..4 --oversubscribe
//! mph-halo-check` on the 2D and 3D dam breaks and the periodic wall-heavy 3D case. Each
//! rank checks its ghosts' positions and velocities, its owned particles' neighbour lists
//! against the one-process lists, and the distributed dot product against the one-process
//! one bit for bit (src/bin/mph-halo-check.rs). MPI is initialised once per process, so the
//! test spawns processes.
#![cfg(feature = "mpi")]

use crate::common::{mpirun, shipped_case};

#[test]
fn owned_plus_ghost_particles_give_the_one_process_lists_and_dot_on_1_to_4_ranks() {
    let cases = [
        shipped_case("dam_break_2d.toml"),
        shipped_case("dam_break_3d.toml"),
        shipped_case("dam_break_3d_thick_walls.toml"),
    ];
    let mut dots: Vec<Vec<String>> = Vec::new();
    for np in 1..=4 {
        let o = std::process::Command::new("mpirun")
            .args(["-np", &np.to_string(), "--oversubscribe"])
            .arg(env!("CARGO_BIN_EXE_mph-halo-check"))
            .args(&cases)
            // Root in CI containers; harmless otherwise.
            .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
            .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
            .output()
            .expect("mpirun runs (install libopenmpi-dev openmpi-bin)");
        let out = String::from_utf8_lossy(&o.stdout);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(o.status.success(), "np = {np}:\n{out}\n{err}");
        // One line per rank and case, each with no failure.
        let lines: Vec<&str> = out.lines().filter(|l| l.starts_with("rank ")).collect();
        assert_eq!(lines.len(), np * cases.len(), "np = {np}:\n{out}");
        assert!(lines.iter().all(|l| l.ends_with(" 0 failures")), "{out}");
        for r in 0..np {
            let prefix = format!("rank {r} of {np}: ");
            assert_eq!(
                lines.iter().filter(|l| l.starts_with(&prefix)).count(),
                cases.len()
            );
        }
        // The dot product of each case, as printed (17 digits): the same on every rank.
        let per_case: Vec<String> = cases
            .iter()
            .map(|c| {
                let mut d: Vec<&str> = lines
                    .iter()
                    .filter(|l| l.contains(&format!(": {c}: ")))
                    .map(|l| l.split(", dot ").nth(1).unwrap().split(',').next().unwrap())
                    .collect();
                d.dedup();
                assert_eq!(
                    d.len(),
                    1,
                    "np = {np}: {c}: dots differ between ranks: {d:?}"
                );
                d[0].to_string()
            })
            .collect();
        dots.push(per_case);
    }
    // And the same for every rank count.
    assert!(dots.windows(2).all(|w| w[0] == w[1]), "{dots:?}");
}

// MPMD: rank 0 reads a good case, rank 1 a missing one. Before the ranks agreed on the
// status, rank 0 went on into the halo exchange and waited for rank 1 for ever; now both
// exit 2, rank 1 naming the file and rank 0 naming rank 1.
#[test]
fn a_rank_with_bad_input_stops_every_rank_with_exit_2_and_is_named() {
    let bin = env!("CARGO_BIN_EXE_mph-halo-check");
    let good = shipped_case("dam_break_2d.toml");
    let missing = shipped_case("no_such_case.toml");
    // A hang is the failure this test exists for: `mpirun` gives up after two minutes.
    let args: Vec<String> = ["-np", "1", bin, &good, ":", "-np", "1", bin, &missing]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let o = mpirun(&args, std::time::Duration::from_secs(120));
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(
        err.contains("mph-halo-check: rank 1: ") && err.contains("no_such_case.toml"),
        "{err}"
    );
    assert!(
        err.contains("rank 0: stopping: rank 1 could not use its case"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}
