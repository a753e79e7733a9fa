//! A run's life seen from outside, through the real binary: progress lines in a batch log,
//! restarts that leave a valid dataset in whichever directory they write, and interrupts
//! (two or three signals in quick succession) that always keep a consistent directory and
//! say what they kept.

use crate::common;
use crate::common::mph;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn temp_dir(name: &str) -> PathBuf {
    common::temp_dir("lifecycle", name)
}

fn case_2d() -> String {
    common::shipped_case("dam_break_2d.toml")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// The small 2D dam break (l = Δt = 2e-3: 100 fluid particles, 10 steps per 0.02 s).
const SMALL: [&str; 4] = ["--set", "spacing=2e-3", "--set", "time_step=2e-3"];

/// Rows of steps.csv without the wall-clock columns (step_seconds … solve_seconds).
fn physics_rows(path: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            let mut keep: Vec<&str> = f[..10].to_vec();
            keep.extend_from_slice(&f[15..]);
            keep.join(",")
        })
        .collect()
}

/// The header is the first line and the step numbers are contiguous; returns them.
fn step_numbers(path: &Path) -> Vec<usize> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    assert_eq!(
        lines.next().unwrap(),
        mph::io::run_output::STEPS_HEADER,
        "header of {}",
        path.display()
    );
    let steps: Vec<usize> = lines
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    for w in steps.windows(2) {
        assert_eq!(w[1], w[0] + 1, "contiguous steps in {}", path.display());
    }
    steps
}

/// The files `particles.pvd` lists, each checked to exist in `dir`.
fn pvd_files_exist(dir: &Path) -> Vec<String> {
    let pvd = std::fs::read_to_string(dir.join("particles.pvd")).unwrap();
    let listed: Vec<String> = pvd
        .split("file=\"")
        .skip(1)
        .map(|s| s.split('"').next().unwrap().to_string())
        .collect();
    for f in &listed {
        let frame = mph::io::vtk::read_vtu(&dir.join(f))
            .unwrap_or_else(|e| panic!("{} lists {f}: {e}", dir.display()));
        assert!(!frame.points.is_empty(), "{f} has points");
    }
    listed
}

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

fn no_temp_files(dir: &Path) {
    for d in [dir.to_path_buf(), dir.join("frames")] {
        let Ok(entries) = std::fs::read_dir(&d) else {
            continue;
        };
        for e in entries {
            let name = e.unwrap().file_name().to_string_lossy().into_owned();
            assert!(
                !name.contains(".tmp"),
                "temporary file left: {}/{name}",
                d.display()
            );
        }
    }
}

// --- progress in a batch log --------------------------------------------------------------

#[test]
fn progress_lines_appear_on_a_non_terminal_stderr() {
    let out = temp_dir("progress");
    let case = case_2d();
    let mut args = vec![
        "run",
        case.as_str(),
        "--out",
        out.to_str().unwrap(),
        "--set",
        "end_time=0.02",
    ];
    args.extend_from_slice(&SMALL);
    args.extend_from_slice(&["--progress-interval", "0"]);
    // `Command::output` pipes stderr: not a terminal, as in a batch job.
    let o = mph(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    let lines: Vec<&str> = err.lines().filter(|l| l.starts_with("[mph] ")).collect();
    let start = lines[0];
    for needle in [
        "[mph] start case dam_break_2d",
        "particles 316 (fluid 100, wall 216)",
        "unknowns 200",
        "solver sa-cheb-mgcg",
        "steps 1..10",
        &format!("output {}", out.display()),
    ] {
        assert!(start.contains(needle), "{needle:?} in {start}");
    }
    // One line per step with --progress-interval 0, in the documented format.
    let steps: Vec<&str> = lines[1..lines.len() - 1].to_vec();
    assert_eq!(steps.len(), 10, "{err}");
    for (k, line) in steps.iter().enumerate() {
        let f: Vec<&str> = line.split("  ").collect();
        assert_eq!(f[0], format!("[mph] step {}/10", k + 1), "{line}");
        assert_eq!(
            f[1],
            format!("t={:.4}/0.0200 s", (k + 1) as f64 * 2e-3),
            "{line}"
        );
        let iters: Vec<&str> = f[2].split(' ').collect();
        assert_eq!(iters[0], "iters", "{line}");
        iters[1].parse::<usize>().unwrap();
        assert!(iters[2] == "(mean" && iters[3].ends_with(')'), "{line}");
        let rate = f[3]
            .strip_suffix(" steps/s")
            .or(f[3].strip_suffix(" s/step"));
        let rate = rate.unwrap_or_else(|| panic!("rate in {line}"));
        assert_eq!(
            rate.split('.').nth(1).map(str::len),
            Some(1),
            "rounded: {line}"
        );
        assert!(f[4].ends_with(" µs/particle-step"), "{line}");
        assert!(
            f[5].starts_with("elapsed ") && f[5].ends_with('s'),
            "{line}"
        );
        assert!(f[6].starts_with("ETA ") && f[6].ends_with('s'), "{line}");
    }
    let end = lines[lines.len() - 1];
    assert!(
        end.starts_with("[mph] end completed  step 10/10")
            && end.contains(&format!("results in {}", out.display())),
        "{end}"
    );

    // The default interval (10 s) prints the first step early and then rarely; --quiet none.
    let o = mph(&args[..args.len() - 2]);
    let err = stderr(&o);
    let n = err.lines().filter(|l| l.starts_with("[mph] step")).count();
    assert!((1..=2).contains(&n), "{err}");
    assert!(err.contains("[mph] step 1/10"), "{err}");
    let mut quiet = args.clone();
    quiet.push("--quiet");
    let o = mph(&quiet);
    assert!(!stderr(&o).contains("[mph]"), "{}", stderr(&o));
    let mut negative = args[..args.len() - 2].to_vec();
    negative.push("--progress-interval=-1");
    let o = mph(&negative);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("--progress-interval"));
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn rates_and_durations_are_rounded_for_people() {
    use mph::run::{format_duration, format_rate};
    assert_eq!(format_rate(74.0148), "74.0 steps/s");
    assert_eq!(format_rate(3.249), "3.2 steps/s");
    assert_eq!(format_rate(0.25), "4.0 s/step");
    assert_eq!(format_rate(0.0), "- steps/s");
    assert_eq!(format_rate(f64::NAN), "- steps/s");
    assert_eq!(format_duration(37.4), "37s");
    assert_eq!(format_duration(125.0), "2m05s");
    assert_eq!(format_duration(7380.0), "2h03m");
    assert_eq!(format_duration(f64::INFINITY), "0s");
}

// --- restarts -----------------------------------------------------------------------------

/// The uninterrupted run: to 0.04 s (20 steps), frames every 0.01 s, checkpoints every 0.02 s.
fn full_run(name: &str) -> PathBuf {
    let full = temp_dir(name);
    let case = case_2d();
    let mut args = vec![
        "run",
        case.as_str(),
        "--out",
        full.to_str().unwrap(),
        "--quiet",
        "--checkpoint-interval",
        "0.02",
        "--set",
        "end_time=0.04",
        "--set",
        "output_interval=0.01",
    ];
    args.extend_from_slice(&SMALL);
    let o = mph(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    full
}

fn restart(ckpt: &Path, out: Option<&Path>) -> Output {
    let mut args = vec![
        "run",
        "--restart",
        ckpt.to_str().unwrap(),
        "--quiet",
        "--checkpoint-interval",
        "0.02",
    ];
    if let Some(o) = out {
        args.extend_from_slice(&["--out", o.to_str().unwrap()]);
    }
    let o = mph(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    o
}

#[test]
fn restart_into_a_new_directory_writes_a_complete_dataset() {
    let full = full_run("new-full");
    let resumed = temp_dir("new-resumed");
    restart(&full.join("checkpoint_000010.mphckpt"), Some(&resumed));

    // Every frame listed is there; they are the uninterrupted run's frames, byte for byte.
    let listed = pvd_files_exist(&resumed);
    assert_eq!(listed, pvd_files_exist(&full));
    assert_eq!(listed.len(), 5, "frames at 0, 0.01, …, 0.04 s");
    for f in &listed {
        assert_eq!(
            std::fs::read(full.join(f)).unwrap(),
            std::fs::read(resumed.join(f)).unwrap(),
            "{f}"
        );
    }
    // steps.csv: the header and steps 1..=20, rows equal to the uninterrupted run's.
    assert_eq!(
        step_numbers(&resumed.join("steps.csv")),
        (1..=20).collect::<Vec<_>>()
    );
    assert_eq!(
        physics_rows(&resumed.join("steps.csv")),
        physics_rows(&full.join("steps.csv"))
    );
    let r = &summary(&resumed)["restarted_from"];
    assert_eq!(r["step"], 10);
    assert_eq!(r["earlier_rows"], "complete");
    assert_eq!(r["continued_in_place"], false);
    assert_eq!(r["earlier_frames"], 3);
    assert!(r["checkpoint"]
        .as_str()
        .unwrap()
        .ends_with("checkpoint_000010.mphckpt"));
    assert!((r["time"].as_f64().unwrap() - 0.02).abs() < 1e-12);
    assert!(summary(&full)["restarted_from"].is_null());
    let _ = std::fs::remove_dir_all(&full);
    let _ = std::fs::remove_dir_all(&resumed);
}

#[test]
fn restart_of_a_lone_checkpoint_lists_only_frames_that_exist() {
    let full = full_run("lone-full");
    // The checkpoint alone, away from its run's directory.
    let lone = temp_dir("lone-ckpt");
    std::fs::create_dir_all(&lone).unwrap();
    let ckpt = lone.join("checkpoint_000010.mphckpt");
    std::fs::copy(full.join("checkpoint_000010.mphckpt"), &ckpt).unwrap();
    let resumed = temp_dir("lone-resumed");
    let o = restart(&ckpt, Some(&resumed));
    assert!(stderr(&o).is_empty(), "--quiet: {}", stderr(&o));

    let listed = pvd_files_exist(&resumed);
    assert_eq!(
        listed,
        ["frames/particles_000015.vtu", "frames/particles_000020.vtu"],
        "only the frames written after the restart"
    );
    // The header, then the restarted steps only, equal to the uninterrupted run's.
    assert_eq!(
        step_numbers(&resumed.join("steps.csv")),
        (11..=20).collect::<Vec<_>>()
    );
    assert_eq!(
        physics_rows(&resumed.join("steps.csv")),
        physics_rows(&full.join("steps.csv"))[10..]
    );
    let r = &summary(&resumed)["restarted_from"];
    assert_eq!(r["earlier_rows"], "missing");
    assert_eq!(r["earlier_frames"], 0);
    assert_eq!(r["earlier_frames_missing"], 3);
    // A restart of this partial dataset into a third directory keeps it consistent too.
    let third = temp_dir("lone-third");
    restart(&resumed.join("checkpoint_000020.mphckpt"), Some(&third));
    assert_eq!(pvd_files_exist(&third), listed);
    assert_eq!(
        step_numbers(&third.join("steps.csv")),
        (11..=20).collect::<Vec<_>>()
    );
    assert_eq!(summary(&third)["restarted_from"]["earlier_rows"], "partial");
    for d in [&full, &lone, &resumed, &third] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn restart_in_place_gives_the_uninterrupted_runs_files() {
    let full = full_run("inplace-full");
    // A copy of the finished run, restarted from its middle in its own directory (the way a
    // run killed after step 10 and rows or frames beyond it would be continued).
    let copy = temp_dir("inplace-copy");
    std::fs::create_dir_all(copy.join("frames")).unwrap();
    for entry in walk(&full) {
        let rel = entry.strip_prefix(&full).unwrap();
        std::fs::copy(&entry, copy.join(rel)).unwrap();
    }
    restart(&copy.join("checkpoint_000010.mphckpt"), None);
    assert_eq!(
        std::fs::read_to_string(copy.join("particles.pvd")).unwrap(),
        std::fs::read_to_string(full.join("particles.pvd")).unwrap()
    );
    pvd_files_exist(&copy);
    assert_eq!(
        step_numbers(&copy.join("steps.csv")),
        (1..=20).collect::<Vec<_>>()
    );
    assert_eq!(
        physics_rows(&copy.join("steps.csv")),
        physics_rows(&full.join("steps.csv"))
    );
    let r = &summary(&copy)["restarted_from"];
    assert_eq!(r["continued_in_place"], true);
    assert_eq!(r["earlier_rows"], "complete");
    let _ = std::fs::remove_dir_all(&full);
    let _ = std::fs::remove_dir_all(&copy);
}

fn walk(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    for e in std::fs::read_dir(dir).unwrap() {
        let p = e.unwrap().path();
        if p.is_dir() {
            out.extend(walk(&p));
        } else {
            out.push(p);
        }
    }
    out
}

// --- interrupts ---------------------------------------------------------------------------

/// A run whose steps take a while (plain CG at l = 5e-4: ~1000 iterations per step, one
/// thread), so that signals 50 ms apart arrive within one step.
fn spawn_slow(out: &Path, extra: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_mph"))
        .args([
            "--threads",
            "1",
            "run",
            &case_2d(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--set",
            "spacing=5e-4",
            "--set",
            "time_step=5e-4",
            "--set",
            "solver.method=cg",
            "--set",
            "end_time=10",
            "--set",
            "output_interval=1e-3",
        ])
        .args(extra)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("spawn mph")
}

/// Waits until steps.csv has at least `rows` data rows.
fn wait_for_rows(out: &Path, rows: usize) {
    let t0 = Instant::now();
    loop {
        let n = std::fs::read_to_string(out.join("steps.csv"))
            .map(|s| s.lines().count().saturating_sub(1))
            .unwrap_or(0);
        if n >= rows {
            return;
        }
        assert!(t0.elapsed() < Duration::from_secs(300), "run too slow");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn send_int(child: &Child) {
    let ok = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .expect("kill runs")
        .success();
    assert!(ok, "kill -INT");
}

/// Waits for the child (killing it after a generous timeout) and returns its output.
fn finish(mut child: Child) -> Output {
    let t0 = Instant::now();
    while child.try_wait().unwrap().is_none() {
        if t0.elapsed() > Duration::from_secs(300) {
            let _ = child.kill();
            panic!("mph did not stop after the interrupts");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    child.wait_with_output().unwrap()
}

/// The checkpoint named in `err` (the path after `--restart `).
fn named_checkpoint(err: &str) -> PathBuf {
    let after = err
        .rsplit("--restart ")
        .next()
        .unwrap_or_else(|| panic!("no --restart in: {err}"));
    PathBuf::from(after.split('`').next().unwrap().trim())
}

/// Restarts `ckpt` in place for one more step and checks it succeeds.
fn restarts_for_one_step(ckpt: &Path) {
    let name = ckpt.file_stem().unwrap().to_string_lossy();
    let step: usize = name["checkpoint_".len()..].parse().unwrap();
    let o = mph(&[
        "--threads",
        "1",
        "run",
        "--restart",
        ckpt.to_str().unwrap(),
        "--quiet",
        "--set",
        &format!("end_time={}", (step + 1) as f64 * 5e-4),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
}

#[test]
fn two_quick_sigints_keep_a_checkpoint_and_say_so() {
    let out = temp_dir("two-sigints");
    let child = spawn_slow(&out, &[]);
    wait_for_rows(&out, 3);
    send_int(&child);
    std::thread::sleep(Duration::from_millis(50));
    send_int(&child);
    let o = finish(child);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{err}");
    no_temp_files(&out);
    let s = summary(&out);
    assert!(
        s["status"].as_str().unwrap().starts_with("interrupted"),
        "{s}"
    );
    let steps = s["steps"].as_u64().unwrap() as usize;
    let ckpt = out.join(format!("checkpoint_{steps:06}.mphckpt"));
    assert!(
        ckpt.exists(),
        "checkpoint of the last completed step: {err}"
    );
    assert_eq!(named_checkpoint(&err), ckpt, "{err}");
    assert!(
        err.contains(&format!("stopped after step {steps}")),
        "{err}"
    );
    assert_eq!(step_numbers(&out.join("steps.csv")).len(), steps);
    pvd_files_exist(&out);
    restarts_for_one_step(&ckpt);
    assert_eq!(step_numbers(&out.join("steps.csv")).len(), steps + 1);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn three_quick_sigints_exit_between_writes_naming_the_checkpoint() {
    let out = temp_dir("three-sigints");
    // A checkpoint every step: the third signal often arrives while one is being written.
    let child = spawn_slow(&out, &["--checkpoint-interval", "5e-4"]);
    wait_for_rows(&out, 3);
    // 5 ms apart: the third arrives while the run is still stopping, and exits at once.
    for _ in 0..3 {
        send_int(&child);
        std::thread::sleep(Duration::from_millis(5));
    }
    let o = finish(child);
    let err = stderr(&o);
    assert_eq!(o.status.code(), Some(130), "{err}");
    no_temp_files(&out);
    // Whichever stage the third signal caught, stderr names a checkpoint that restarts.
    assert!(err.contains("mph: interrupted: "), "{err}");
    let ckpt = named_checkpoint(&err);
    assert!(ckpt.exists(), "{err}");
    pvd_files_exist(&out);
    step_numbers(&out.join("steps.csv"));
    restarts_for_one_step(&ckpt);
    let _ = std::fs::remove_dir_all(&out);
}
