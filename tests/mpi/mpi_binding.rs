//! A rank that runs more threads than the cores its launcher let it use says so
//! (docs/parallel.md "Cost on the ranks"): Open MPI binds a rank to one core when it starts
//! at most two, so `mpirun -np 1 mph --threads 2` ran both threads on one core at about half
//! the speed, silently. `--bind-to core` here makes the binding explicit (not the launcher's
//! default); `--bind-to none` gives the rank every core of the machine and no warning.
#![cfg(feature = "mpi")]

use crate::common::{mpirun, ok, shipped_case, temp_dir};
use std::time::Duration;

const MPH: &str = env!("CARGO_BIN_EXE_mph");
const LIMIT: Duration = Duration::from_secs(90);

/// The warnings of `mpirun --bind-to BIND -np 1 mph --threads 2 run` of a 2-step 2D case.
fn warnings(bind: &str) -> Vec<String> {
    let out = temp_dir("mpi-binding", bind);
    let args: Vec<String> = [
        "--bind-to",
        bind,
        "-np",
        "1",
        MPH,
        "--threads",
        "2",
        "run",
        &shipped_case("dam_break_2d.toml"),
        "--quiet",
        "--set",
        "spacing=2e-3",
        "--set",
        "end_time=0.002",
        "--set",
        "output_interval=0",
        "--set",
        "solver.method=jacobi-cg",
        "--out",
        &out.display().to_string(),
    ]
    .iter()
    .map(|s| s.to_string())
    .collect();
    let o = mpirun(&args, LIMIT);
    ok(&o, &format!("--bind-to {bind}"));
    let _ = std::fs::remove_dir_all(&out);
    String::from_utf8_lossy(&o.stderr)
        .lines()
        .filter(|l| l.starts_with("mph: warning: rank"))
        .map(String::from)
        .collect()
}

#[test]
fn a_rank_bound_to_fewer_cores_than_its_threads_is_warned_about() {
    let bound = warnings("core");
    assert_eq!(bound.len(), 1, "{bound:?}");
    assert!(
        bound[0].contains("rank 0 runs 2 threads but may run on 1 core only")
            && bound[0].contains("--bind-to none"),
        "{bound:?}"
    );
    // Unbound, the rank may use the machine's cores: no warning where it has two.
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    if cores >= 2 {
        let free = warnings("none");
        assert!(free.is_empty(), "{free:?}");
    }
}
