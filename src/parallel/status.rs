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
