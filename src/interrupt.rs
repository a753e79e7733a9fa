//! SIGINT/SIGTERM, counted, each one hurrying the stop a little more, none losing the work:
//!
//! 1. The first signal asks the time loop to stop at the next step boundary: the current step
//!    finishes, its outputs and a checkpoint are written, exit 130.
//! 2. A second signal (Ctrl-C twice, or `timeout -s INT`, which sends two) abandons the step
//!    in progress: the solver stops at its next iteration ([`abort_requested`]), the run
//!    falls back to the state of the last completed step and checkpoints that, exit 130.
//! 3. A third signal exits at once, but only between two file writes (see
//!    [`crate::io::atomic::block_writes`]: a write in progress is finished, so no partial or
//!    temporary file remains), and prints what is on disk: the steps completed and the
//!    newest checkpoint.
//!
//! SIGUSR1 counts as one more signal of the same kind: a batch system's warning before its
//! time limit (SLURM's `--signal=USR1@120`) stops the run at the next step with its
//! checkpoint. It is also how a run on MPI ranks is stopped cleanly: `mpirun` forwards
//! SIGUSR1 to every rank at once, whereas on Ctrl-C Open MPI 4 sends the ranks SIGTERM and
//! kills them `odls_base_sigkill_timeout` seconds later (1 s by default), too soon for a step
//! and a checkpoint. On the ranks ([`set_collective`]) the stop is agreed at the step
//! boundary by all of them (`run::distributed`), a second signal does not abandon the step
//! (the ranks' solver has no common point to stop at mid-step), and only rank 0 speaks.
//!
//! Why not signal-hook's `flag::register_conditional_shutdown`: it calls `_exit` from the
//! handler on the second signal, wherever the run is — in the middle of a checkpoint write
//! that leaves a `.checkpoint_*.tmp.*` and no checkpoint, no summary and no message. Here
//! the signals are received by a thread of their own (signal-hook's iterator: the handler
//! only wakes it), which may lock, print and wait like any other code.

use crate::error::EXIT_INTERRUPTED;
use signal_hook::consts::{SIGINT, SIGTERM, SIGUSR1};
use signal_hook::iterator::Signals;
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::{Mutex, OnceLock};

/// Signals received since [`install`].
static COUNT: AtomicUsize = AtomicUsize::new(0);
/// Set by the second signal: the step in progress is to be abandoned.
static ABORT: AtomicBool = AtomicBool::new(false);
/// What the run has on disk, for the message of an immediate exit.
static KEPT: Mutex<Kept> = Mutex::new(Kept {
    out_dir: None,
    steps: 0,
    checkpoint: None,
    writing: None,
});
/// Set on MPI ranks ([`set_collective`]): the stop is agreed at step boundaries, nothing is
/// abandoned mid-step.
static COLLECTIVE: AtomicBool = AtomicBool::new(false);
/// On MPI ranks other than 0: the signals' messages are rank 0's to print.
static SILENT: AtomicBool = AtomicBool::new(false);
/// The handler thread is started once per process (handlers are per process).
static STARTED: OnceLock<bool> = OnceLock::new();

#[derive(Debug, Clone)]
struct Kept {
    out_dir: Option<PathBuf>,
    /// Steps whose row is in steps.csv.
    steps: usize,
    /// The newest complete checkpoint.
    checkpoint: Option<(usize, PathBuf)>,
    /// A checkpoint being written (complete once its write returns).
    writing: Option<(usize, PathBuf)>,
}

fn kept() -> std::sync::MutexGuard<'static, Kept> {
    KEPT.lock().unwrap_or_else(|e| e.into_inner())
}

/// Starts the signal thread (first call only) and clears the count, for a run writing to
/// `out_dir` that has `steps` completed steps. Returns false if the handlers could not be
/// installed: the signals then keep their default action (terminate), which loses only the
/// current step, since everything before it is on disk.
pub fn install(out_dir: &std::path::Path, steps: usize) -> bool {
    COUNT.store(0, Ordering::SeqCst);
    ABORT.store(false, Ordering::SeqCst);
    *kept() = Kept {
        out_dir: Some(out_dir.to_path_buf()),
        steps,
        checkpoint: None,
        writing: None,
    };
    *STARTED.get_or_init(|| {
        let Ok(mut signals) = Signals::new([SIGINT, SIGTERM, SIGUSR1]) else {
            return false;
        };
        std::thread::Builder::new()
            .name("mph-signals".into())
            .spawn(move || {
                for _ in signals.forever() {
                    on_signal(COUNT.fetch_add(1, Ordering::SeqCst) + 1);
                }
            })
            .is_ok()
    })
}

fn on_signal(n: usize) {
    let collective = COLLECTIVE.load(Ordering::SeqCst);
    let say = |m: &str| {
        if !SILENT.load(Ordering::SeqCst) {
            eprintln!("{m}");
        }
    };
    match n {
        1 if collective => say(
            "mph: interrupt: the ranks finish the current step together, then write a \
             checkpoint (a third interrupt exits at once)",
        ),
        1 => say(
            "mph: interrupt: finishing the current step, then writing a checkpoint \
             (interrupt again to abandon the step in progress)",
        ),
        2 if collective => say(
            "mph: second interrupt: on MPI ranks the step in progress is finished first, then \
             the checkpoint is written (a third interrupt exits at once)",
        ),
        2 => {
            ABORT.store(true, Ordering::SeqCst);
            say(
                "mph: second interrupt: abandoning the step in progress; the checkpoint of the \
                 last completed step is written (a third interrupt exits at once)",
            );
        }
        _ => exit_now(),
    }
}

/// Marks this process as one of the ranks of a distributed run (before [`install`]): the
/// second signal does not abandon the step, and only `speaks` (rank 0) prints.
pub fn set_collective(speaks: bool) {
    COLLECTIVE.store(true, Ordering::SeqCst);
    SILENT.store(!speaks, Ordering::SeqCst);
}

/// From now on a signal is counted but not reported: the run's outcome is decided and
/// reported. For a distributed run's teardown, where `mpirun` sends SIGTERM to the ranks
/// still finalising once one rank has exited with a failure code, and a line saying that
/// the ranks will finish the current step would contradict the failure just reported.
pub fn silence() {
    SILENT.store(true, Ordering::SeqCst);
}

/// The third signal: waits for a file write in progress to finish, blocks all further ones,
/// says what is on disk, exits 130.
fn exit_now() -> ! {
    let _gate = crate::io::atomic::block_writes();
    let k = kept().clone();
    let dir = k.out_dir.as_ref().map_or_else(
        || "the output directory".to_string(),
        |d| d.display().to_string(),
    );
    // A checkpoint whose write was in progress is complete now that the gate is ours.
    let ckpt = match (&k.writing, &k.checkpoint) {
        (Some(w), _) if w.1.exists() => Some(w.clone()),
        (_, c) => c.clone(),
    };
    let restart = match &ckpt {
        Some((step, path)) => format!(
            "the newest checkpoint is {} (step {step}); restart with `mph run --restart {}`",
            path.display(),
            path.display()
        ),
        None => "no checkpoint was written in this run; start again from the case".to_string(),
    };
    if !SILENT.load(Ordering::SeqCst) {
        eprintln!(
            "mph: interrupted: third interrupt, exiting at once; {} completed steps are in \
         {dir}/steps.csv (no file is left half-written); {restart}",
            k.steps
        );
    }
    std::process::exit(EXIT_INTERRUPTED)
}

/// Whether a signal arrived since [`install`].
pub fn requested() -> bool {
    COUNT.load(Ordering::SeqCst) > 0
}

/// Signals received since [`install`].
pub fn count() -> usize {
    COUNT.load(Ordering::SeqCst)
}

/// Whether the step in progress is to be abandoned (second signal). Checked by the solver
/// once per iteration; only ever set in a run that installed the handlers.
#[inline]
pub fn abort_requested() -> bool {
    ABORT.load(Ordering::Relaxed)
}

/// Records that `steps` steps are completed (their rows written).
pub fn record_steps(steps: usize) {
    kept().steps = steps;
}

/// Records that the checkpoint of `step` is about to be written to `path`.
pub fn record_checkpoint_start(step: usize, path: &std::path::Path) {
    kept().writing = Some((step, path.to_path_buf()));
}

/// Records that the checkpoint announced by [`record_checkpoint_start`] is complete.
pub fn record_checkpoint_done() {
    let mut k = kept();
    if let Some(w) = k.writing.take() {
        k.checkpoint = Some(w);
    }
}
