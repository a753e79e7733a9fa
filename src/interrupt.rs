//! SIGINT/SIGTERM: finish the current step, write a checkpoint, exit cleanly. A second signal
//! while the first is being handled exits at once (the user insists), with the same code.

use crate::error::EXIT_INTERRUPTED;
use signal_hook::consts::{SIGINT, SIGTERM};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

/// The process-wide flag, set by either signal. Installed once: handlers are per process.
static FLAG: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// Installs the handlers (first call only) and clears the flag. If the handlers cannot be
/// installed the signals keep their default action (terminate), which loses only the
/// current step, since everything before it is on disk.
pub fn install() -> Arc<AtomicBool> {
    let flag = FLAG.get_or_init(|| {
        let flag = Arc::new(AtomicBool::new(false));
        for sig in [SIGINT, SIGTERM] {
            // Order matters: the shutdown hook sees the flag before this signal sets it.
            let _ = signal_hook::flag::register_conditional_shutdown(
                sig,
                EXIT_INTERRUPTED,
                Arc::clone(&flag),
            );
            let _ = signal_hook::flag::register(sig, Arc::clone(&flag));
        }
        flag
    });
    flag.store(false, Ordering::SeqCst);
    Arc::clone(flag)
}

/// Whether a signal arrived since [`install`].
pub fn requested(flag: &AtomicBool) -> bool {
    flag.load(Ordering::SeqCst)
}
