//! Stopping `mpirun -np N mph run CASE` cleanly (docs/parallel.md "Launching `mph run` under
//! MPI", Interrupts): a SIGUSR1 to `mpirun` (which forwards it to every rank) or a SIGTERM
//! to one rank alone stops all ranks after the same step, with exit 130 on every rank, the
//! checkpoint of that step, `steps.csv` up to it, `summary.json` saying so, and one message
//! (rank 0's). Restarting from those checkpoints on other rank counts ends in the
//! uninterrupted run's final checkpoint, byte for byte (Jacobi-CG: the same bits on any rank
//! count).
#![cfg(feature = "mpi")]

use crate::common::{shipped_case, temp_dir};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

const MPH: &str = env!("CARGO_BIN_EXE_mph");
/// 50 steps of Δt = 4e-3 (particles migrate), no frames.
const SETS: [&str; 4] = [
    "time_step=4e-3",
    "end_time=0.2",
    "output_interval=0",
    "solver.method=jacobi-cg",
];
const STEPS: usize = 50;
const LIMIT: Duration = Duration::from_secs(240);

/// `mpirun -np N mph --threads 1 run CASE|--restart CKPT … --out OUT`, not waited for.
fn launch(np: usize, start: &[String], out: &Path) -> Child {
    let mut c = Command::new("mpirun");
    c.args([
        "--oversubscribe",
        "-np",
        &np.to_string(),
        MPH,
        "--threads",
        "1",
        "run",
    ])
    .args(start)
    .arg("--quiet");
    if start.first().is_some_and(|a| a != "--restart") {
        // A restart runs the case stored in its checkpoint.
        for s in SETS {
            c.args(["--set", s]);
        }
    }
    // Checkpoints "on" (a final one is written), none in between.
    c.args(["--checkpoint-interval", "10", "--out"])
        .arg(out)
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c.spawn()
        .expect("mpirun runs (install libopenmpi-dev openmpi-bin)")
}

fn case() -> Vec<String> {
    vec![shipped_case("dam_break_2d.toml")]
}

fn restart(ckpt: &Path) -> Vec<String> {
    vec!["--restart".to_string(), ckpt.display().to_string()]
}

/// Completed steps in OUT/steps.csv (rows after the header).
fn rows(out: &Path) -> usize {
    std::fs::read_to_string(out.join("steps.csv"))
        .map(|t| t.lines().count().saturating_sub(1))
        .unwrap_or(0)
}

/// Waits for the child, killed (and the test failed) past [`LIMIT`].
fn finish(mut child: Child, what: &str) -> std::process::Output {
    let start = Instant::now();
    while child.try_wait().expect("mpirun status").is_none() {
        if start.elapsed() > LIMIT {
            let _ = child.kill();
            panic!("{what}: still running after {LIMIT:?}: a rank hangs");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().expect("mpirun output")
}

/// Waits until `out` has at least `n` rows, then sends `signal` to `pid`.
fn signal_after(child: &mut Child, out: &Path, n: usize, signal: &str, pid: u32) {
    let start = Instant::now();
    while rows(out) < n {
        if child.try_wait().expect("status").is_some() {
            let o = child.stderr.take().map(std::io::read_to_string);
            panic!("the run ended before step {n}: {o:?}");
        }
        assert!(start.elapsed() < LIMIT, "no step {n} after {LIMIT:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
    let ok = Command::new("kill")
        .args([&format!("-{signal}"), &pid.to_string()])
        .status()
        .expect("kill runs");
    assert!(ok.success(), "kill -{signal} {pid}");
}

/// The pid of one rank of the run writing to `out` (a child process of `mpirun`).
fn one_rank(mpirun: u32) -> u32 {
    let start = Instant::now();
    loop {
        let o = Command::new("pgrep")
            .args(["-P", &mpirun.to_string(), "-f", "mph"])
            .output()
            .expect("pgrep runs");
        let text = String::from_utf8_lossy(&o.stdout).to_string();
        if let Some(pid) = text.lines().filter_map(|l| l.trim().parse().ok()).max() {
            return pid;
        }
        assert!(
            start.elapsed() < LIMIT,
            "no rank process under mpirun {mpirun}"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// The checks of an interrupted run: exit 130, stopped after some step k < STEPS with the
/// checkpoint of step k, k rows, the summary's status, one message. Returns k.
fn interrupted(o: &std::process::Output, out: &Path, what: &str) -> usize {
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(130), "{what}: {:?}\n{err}", o.status);
    let k = rows(out);
    assert!(
        k > 0 && k < STEPS,
        "{what}: stopped after {k} of {STEPS} steps\n{err}"
    );
    let ckpt = out.join(format!("checkpoint_{k:06}.mphckpt"));
    assert!(ckpt.exists(), "{what}: no {}\n{err}", ckpt.display());
    let summary = std::fs::read_to_string(out.join("summary.json")).expect("summary.json");
    let v: serde_json::Value = serde_json::from_str(&summary).expect("summary is JSON");
    let status = v["status"].as_str().expect("status");
    assert!(
        status.starts_with(&format!("interrupted: stopped after step {k} on ")),
        "{what}: {status}"
    );
    assert_eq!(v["steps"].as_u64(), Some(k as u64), "{what}");
    assert_eq!(
        err.matches(&format!("mph: rank 0: interrupted: stopped after step {k}"))
            .count(),
        1,
        "{what}: one message, rank 0's\n{err}"
    );
    assert!(
        !err.contains("rank 1:"),
        "{what}: only rank 0 speaks\n{err}"
    );
    k
}

#[test]
fn a_signal_stops_every_rank_after_the_same_step_with_a_checkpoint_to_restart_from() {
    let d = |n: &str| temp_dir("mpi-interrupt", n);
    let (whole, first, second, last) = (d("whole"), d("first"), d("second"), d("last"));

    // The uninterrupted run, 2 ranks.
    let o = finish(launch(2, &case(), &whole), "uninterrupted");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let end = std::fs::read(whole.join(format!("checkpoint_{STEPS:06}.mphckpt"))).expect("end");

    // SIGUSR1 to mpirun, forwarded to both ranks, after step 3.
    let mut child = launch(2, &case(), &first);
    let pid = child.id();
    signal_after(&mut child, &first, 3, "USR1", pid);
    let k1 = interrupted(&finish(child, "USR1 to mpirun"), &first, "USR1 to mpirun");

    // Continued on 3 ranks; SIGTERM to one of them alone, two steps later.
    let ckpt1 = first.join(format!("checkpoint_{k1:06}.mphckpt"));
    let mut child = launch(3, &restart(&ckpt1), &second);
    let rank_pid = one_rank(child.id());
    signal_after(&mut child, &second, k1 + 2, "TERM", rank_pid);
    let k2 = interrupted(
        &finish(child, "TERM to one rank"),
        &second,
        "TERM to one rank",
    );
    assert!(
        k2 > k1,
        "the restart went on from step {k1}: stopped at {k2}"
    );

    // Finished on one rank: the uninterrupted run's final checkpoint, byte for byte.
    let ckpt2 = second.join(format!("checkpoint_{k2:06}.mphckpt"));
    let o = finish(launch(1, &restart(&ckpt2), &last), "the rest");
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let got = std::fs::read(last.join(format!("checkpoint_{STEPS:06}.mphckpt"))).expect("end");
    assert!(
        got == end,
        "stopped at steps {k1} and {k2} and continued on 3 and 1 ranks, the final checkpoint \
         differs from the uninterrupted run's"
    );
}
