//! What the operating system says about this process and machine: peak resident memory,
//! CPU time of its threads, and the memory it may still use. Linux reads /proc (and the
//! cgroup files under /sys); elsewhere each reader gives its documented fallback.

/// Peak resident set size of this process (MB), from /proc; 0 where unavailable.
pub fn peak_rss_mb() -> f64 {
    status_mb("VmHWM:")
}

/// Resident set size of this process now (MB), from /proc; 0 where unavailable.
pub fn rss_mb() -> f64 {
    status_mb("VmRSS:")
}

/// A `kB` line of /proc/self/status in MB.
fn status_mb(key: &str) -> f64 {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with(key))
                .and_then(|l| l.split_whitespace().nth(1))
                .and_then(|v| v.parse::<f64>().ok())
        })
        .map(|kb| kb / 1024.0)
        .unwrap_or(0.0)
}

/// Restarts the kernel's peak-resident-memory count (VmHWM) of this process, so each row's
/// peak is its own run's (Linux: `echo 5 > /proc/self/clear_refs`; elsewhere a no-op and
/// the peak is the process's).
pub fn reset_peak_rss() {
    let _ = std::fs::write("/proc/self/clear_refs", "5");
}

/// CPU time of every thread of this process so far (s), from the scheduler's per-thread run
/// time (ns); 0 where /proc is not available.
pub fn cpu_seconds() -> f64 {
    let Ok(tasks) = std::fs::read_dir("/proc/self/task") else {
        return 0.0;
    };
    tasks
        .flatten()
        .filter_map(|t| std::fs::read_to_string(t.path().join("schedstat")).ok())
        .filter_map(|s| s.split_whitespace().next()?.parse::<f64>().ok())
        .sum::<f64>()
        * 1e-9
}

/// Memory this process may still use (bytes): the kernel's MemAvailable (free memory plus
/// what it can reclaim without swapping; MemTotal would count what other processes hold),
/// capped by a cgroup limit less the cgroup's usage where one is set (a container's limit
/// is what the OOM killer enforces). None where /proc is unreadable: then the check is
/// skipped rather than guessed.
pub fn available_memory() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let field = |name: &str| -> Option<f64> {
        let line = text.lines().find(|l| l.starts_with(name))?;
        let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
        Some(kb * 1024.0)
    };
    let mut avail = field("MemAvailable:").or_else(|| field("MemTotal:"))?;
    let read = |p: &str| -> Option<f64> { std::fs::read_to_string(p).ok()?.trim().parse().ok() };
    for (limit, usage) in [
        ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory.current"),
        (
            "/sys/fs/cgroup/memory/memory.limit_in_bytes",
            "/sys/fs/cgroup/memory/memory.usage_in_bytes",
        ),
    ] {
        // "max" (v2) does not parse; v1 writes "no limit" as a number near 2^63.
        if let (Some(l), Some(u)) = (read(limit), read(usage)) {
            if l < 1e18 {
                avail = avail.min((l - u).max(0.0));
            }
        }
    }
    Some(avail)
}
