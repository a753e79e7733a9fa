//! The ranks agree on a failure before they exchange anything else (feature `mpi`).
//!
//! Why: a rank that stops on its own (bad input, a write error) leaves the others blocked
//! in their next exchange with it. Each rank therefore reports whether it failed, one
//! all-reduce (minimum of the failing ranks) tells every rank the lowest one that did, and
//! all of them stop alike, naming it.

use mpi::collective::SystemOperation;
use mpi::traits::*;
use std::io::Write;

/// Writes `line` and a newline to stderr in one `write`: `eprintln!` writes its pieces one
/// by one, and the ranks share one stderr, so their messages would interleave mid-line.
pub fn report_line(line: &str) {
    let mut bytes = Vec::with_capacity(line.len() + 1);
    bytes.extend_from_slice(line.as_bytes());
    bytes.push(b'\n');
    let _ = std::io::stderr().write_all(&bytes);
}

/// The lowest rank with `failed` set, on every rank (None if no rank failed).
pub fn first_failing_rank<C: Communicator>(comm: &C, failed: bool) -> Option<i32> {
    let size = comm.size();
    let mine = if failed { comm.rank() } else { size };
    let mut first = size;
    comm.all_reduce_into(&mine, &mut first, SystemOperation::min());
    (first < size).then_some(first)
}

/// True if no rank failed. A rank that did not fail itself but stops because another did
/// says so on stderr (`program: rank r: stopping: rank f could not use WHAT`); the failing
/// rank has printed its own reason.
pub fn agree<C: Communicator>(comm: &C, failed: bool, program: &str, what: &str) -> bool {
    match first_failing_rank(comm, failed) {
        None => true,
        Some(first) => {
            if !failed {
                report_line(&format!(
                    "{program}: rank {}: stopping: rank {first} could not use {what}",
                    comm.rank()
                ));
            }
            false
        }
    }
}

/// The start of the error a rank returns from a phase that another rank failed
/// ([`agree_in_step`]): `rank r: stopping:`, the convention of every collective writer, so
/// that the caller can tell a failure of its own from one it only takes part in.
pub fn echo_prefix(rank: i32) -> String {
    format!("rank {rank}: stopping:")
}

/// True if `error` (returned on rank `rank`) only echoes another rank's failure.
pub fn is_echo(rank: i32, error: &str) -> bool {
    error.starts_with(&echo_prefix(rank))
}

/// The ranks agree on a phase of a time step before its next collective: Ok on every rank
/// if no rank failed; otherwise the failing ranks return their own error and the others an
/// echo (`rank r: stopping: rank f failed in PHASE`, see [`is_echo`]). Collective (one
/// all-reduce). Why: an error that only one rank detects (its particles, its local lists)
/// would otherwise leave the other ranks waiting for it in the step's next exchange.
pub fn agree_in_step<C: Communicator, T>(
    comm: &C,
    r: Result<T, String>,
    phase: &str,
) -> Result<T, String> {
    match (first_failing_rank(comm, r.is_err()), r) {
        (None, r) => r,
        (Some(_), Err(e)) => Err(e),
        (Some(first), Ok(_)) => Err(format!(
            "{} rank {first} failed in {phase}",
            echo_prefix(comm.rank())
        )),
    }
}

/// The test hook `MPH_TEST_FAIL_RANK_STEP=RANK:STEP[:panic|:PHASE]` (docs/parallel.md
/// "Failures"): rank RANK fails step STEP on its own, with an error, or with a panic if
/// `:panic` is given. Without a phase it fails after the migration (where a particle in no
/// cell of its rank would be found): this function, called there. With a phase of
/// [`TEST_PHASES`] it fails inside that phase ([`test_failure_in`], called there). For the
/// tests of a failure that one rank alone detects; unset, it costs one look-up of the
/// environment per call. A malformed value is an error on every rank.
pub fn test_failure(rank: usize, step: usize) -> Result<(), String> {
    test_failure_in(rank, step, None)
}

/// The phases the test hook can fail in besides the migration: `multigrid`, the distributed
/// multigrid's build (between its collectives, where its local errors would be found).
pub const TEST_PHASES: [&str; 1] = ["multigrid"];

/// [`test_failure`] at `phase` (None: after the migration, also where a malformed value is
/// reported). The error does not start with `step`: the caller names the step.
pub fn test_failure_in(rank: usize, step: usize, phase: Option<&str>) -> Result<(), String> {
    const VAR: &str = "MPH_TEST_FAIL_RANK_STEP";
    let Ok(value) = std::env::var(VAR) else {
        return Ok(());
    };
    let parts: Vec<&str> = value.split(':').collect();
    let numbers = |r: &str, s: &str| r.parse::<usize>().ok().zip(s.parse::<usize>().ok());
    // (rank, step, phase, panic)
    let parsed = match parts[..] {
        [r, s] => numbers(r, s).map(|(r, s)| (r, s, None, false)),
        [r, s, "panic"] => numbers(r, s).map(|(r, s)| (r, s, None, true)),
        [r, s, p] if TEST_PHASES.contains(&p) => numbers(r, s).map(|(r, s)| (r, s, Some(p), false)),
        _ => None,
    };
    let Some((r, s, at, panics)) = parsed else {
        return if phase.is_none() {
            Err(format!(
                "{VAR} = {value:?}: expected RANK:STEP, RANK:STEP:panic or RANK:STEP:PHASE \
                 with PHASE one of {TEST_PHASES:?} (a test hook)"
            ))
        } else {
            Ok(())
        };
    };
    if (r, s, at) != (rank, step, phase) {
        return Ok(());
    }
    if panics {
        panic!("{VAR}: a panic on rank {rank} in step {step}, as asked (a test hook)");
    }
    let place = phase.map_or(String::new(), |p| format!(" in phase {p:?}"));
    Err(format!(
        "{VAR} asked rank {rank} to fail here{place} (a test hook)"
    ))
}

/// Makes a panic on any rank abort the whole job (`MPI_Abort`, exit 3) after printing
/// `PROGRAM: rank r: internal error: …` in one line: unwinding would reach
/// `MPI_Finalize` or leave the other ranks waiting in a collective for this one, and the
/// job would hang. The state kept is what is on disk (the last checkpoint written).
pub fn abort_on_panic(program: &'static str, rank: i32) {
    std::panic::set_hook(Box::new(move |info| {
        // One line: the ranks share stderr, and the tests read the `mph: ` lines.
        let what = info.to_string().replace('\n', " ");
        report_line(&format!(
            "{program}: rank {rank}: internal error (a bug: please report it): {what}; \
             aborting all ranks (exit {})",
            crate::error::EXIT_RUN
        ));
        mpi::topology::SimpleCommunicator::world().abort(crate::error::EXIT_RUN)
    }));
}
