//! Issue 6 through the real binary: run failures are exit 3 with the step, time and the
//! particle named and the last good state kept; guards; checkpoints restart bit for bit;
//! SIGKILL leaves every completed output readable; SIGTERM stops cleanly with a checkpoint.

use crate::common;
use crate::common::mph;
use mph::io::vtk::read_vtu;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn temp_dir(name: &str) -> PathBuf {
    common::temp_dir("robust", name)
}

fn case_2d() -> String {
    common::shipped_case("dam_break_2d.toml")
}

/// `mph run` of the 2D dam break at l = Δt = 2e-3 (100 fluid particles, 10 steps per
/// 0.02 s) into `out`, with extra arguments.
fn run_small(out: &Path, extra: &[&str]) -> Output {
    let case = case_2d();
    let mut args = vec![
        "run",
        case.as_str(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        "spacing=2e-3",
        "--set",
        "time_step=2e-3",
    ];
    args.extend_from_slice(extra);
    mph(&args)
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn contains_all(text: &str, needles: &[&str]) {
    for n in needles {
        assert!(text.contains(n), "expected {n:?} in: {text}");
    }
}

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

fn summary(out: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).unwrap()).unwrap()
}

// --- run failures ------------------------------------------------------------------------

#[test]
fn solver_failure_stops_with_the_last_good_state_and_a_checkpoint_that_restarts() {
    let out = temp_dir("solver-stop");
    // Plain CG needs far more than 5 iterations.
    let o = run_small(
        &out,
        &[
            "--set",
            "end_time=0.02",
            "--set",
            "solver.method=cg",
            "--set",
            "solver.max_iterations=5",
        ],
    );
    assert_eq!(o.status.code(), Some(3));
    let err = stderr(&o);
    contains_all(
        &err,
        &[
            "step 1",
            "t = 2.000000e-3 s",
            "5 iterations",
            "relative residual",
            "checkpoint_000000.mphckpt",
            "particles_000000.vtu",
        ],
    );
    assert!(read_vtu(&out.join("frames/particles_000000.vtu")).is_ok());
    let ckpt = out.join("checkpoint_000000.mphckpt");
    assert!(ckpt.exists());
    assert!(summary(&out)["status"]
        .as_str()
        .unwrap()
        .starts_with("failed"));

    // Nothing is lost: with enough iterations the run continues from the checkpoint and
    // matches a run that never failed.
    let o = mph(&[
        "run",
        "--restart",
        ckpt.to_str().unwrap(),
        "--quiet",
        "--set",
        "solver.max_iterations=20000",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let clean = temp_dir("solver-clean");
    let o = run_small(
        &clean,
        &["--set", "end_time=0.02", "--set", "solver.method=cg"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(
        physics_rows(&out.join("steps.csv")),
        physics_rows(&clean.join("steps.csv"))
    );
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&clean);
}

/// The column of `converged` in steps.csv (`surface_energy` follows it).
const CONVERGED: usize = 17;

#[test]
fn solver_failure_can_continue_and_is_recorded_in_steps_csv() {
    let out = temp_dir("solver-continue");
    let o = run_small(
        &out,
        &[
            "--set",
            "end_time=0.01",
            "--set",
            "solver.method=cg",
            "--set",
            "solver.max_iterations=3",
            "--set",
            "solver.on_solver_failure=continue",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    contains_all(&stderr(&o), &["did not converge", "converged = 0"]);
    let text = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let mut lines = text.lines();
    assert!(lines
        .next()
        .unwrap()
        .ends_with(",solver_fallback,converged,surface_energy"));
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), 5);
    for r in &rows {
        assert_eq!(r[2], "3", "iterations");
        assert!(
            r[3].parse::<f64>().unwrap() > 1e-6,
            "residual above tolerance"
        );
        assert_eq!(r[CONVERGED], "0", "converged = 0");
    }
    assert_eq!(summary(&out)["unconverged_steps"], 5);
    // A converged run says 1.
    let ok = temp_dir("solver-converged");
    let o = run_small(&ok, &["--set", "end_time=0.004"]);
    assert!(o.status.success(), "{}", stderr(&o));
    let text = std::fs::read_to_string(ok.join("steps.csv")).unwrap();
    assert!(text
        .lines()
        .skip(1)
        .all(|l| l.split(',').nth(CONVERGED) == Some("1")));
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&ok);
}

#[test]
fn non_finite_solution_is_exit_3_naming_step_and_time() {
    let out = temp_dir("nan");
    // ρ/Δt · Δt g overflows: the right-hand side is infinite.
    let o = run_small(
        &out,
        &["--set", "end_time=0.01", "--set", "gravity=[0.0, -1e308]"],
    );
    assert_eq!(o.status.code(), Some(3));
    contains_all(
        &stderr(&o),
        &[
            "step 1",
            "t = 2.000000e-3 s",
            "non-finite",
            "checkpoint_000000",
        ],
    );
    assert!(read_vtu(&out.join("frames/particles_000000.vtu")).is_ok());
    let _ = std::fs::remove_dir_all(&out);
}

// --- guards ------------------------------------------------------------------------------

#[test]
fn cfl_guard_stops_naming_the_particle_and_can_warn_instead() {
    let out = temp_dir("cfl");
    // 5 m/s at l = Δt = 2e-3: Courant number about 5.
    let o = run_small(
        &out,
        &[
            "--set",
            "end_time=0.01",
            "--set",
            "block.0.velocity=[5.0, 0.0]",
        ],
    );
    assert_eq!(o.status.code(), Some(3));
    let err = stderr(&o);
    contains_all(
        &err,
        &[
            "step 1",
            "fluid particle",
            " at [",
            "Courant number",
            "guards.cfl_limit = 1",
            "checkpoint_000001.mphckpt",
        ],
    );
    // The offending state is kept for inspection.
    assert!(read_vtu(&out.join("frames/particles_000001.vtu")).is_ok());

    let warn = temp_dir("cfl-warn");
    let o = run_small(
        &warn,
        &[
            "--set",
            "end_time=0.01",
            "--set",
            "block.0.velocity=[5.0, 0.0]",
            "--set",
            "guards.action=warn",
        ],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let err = stderr(&o);
    assert_eq!(
        err.matches("Courant number").count(),
        1,
        "warned once: {err}"
    );
    let s = summary(&warn);
    assert!(s["guards"]["warnings"].as_u64().unwrap() >= 1);
    assert!(s["guards"]["max_cfl"].as_f64().unwrap() > 1.0);
    let _ = std::fs::remove_dir_all(&out);
    let _ = std::fs::remove_dir_all(&warn);
}

#[test]
fn wall_penetration_guard_stops_naming_both_particles() {
    let out = temp_dir("penetration");
    // Thrown at the floor at 1 m/s (Courant number 0.75, below the CFL limit): within two
    // steps fluid particles are pushed into the floor's first layer.
    let o = run_small(
        &out,
        &[
            "--set",
            "end_time=0.02",
            "--set",
            "block.0.velocity=[0.0, -1.0]",
        ],
    );
    assert_eq!(o.status.code(), Some(3));
    contains_all(
        &stderr(&o),
        &[
            "fluid particle",
            "from wall particle",
            "guards.wall_distance = 0.25",
            "penetrated",
            "t = ",
        ],
    );
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn domain_guard_stops_a_particle_leaving_the_domain() {
    // The floor ends at x = 0.03 and so does the domain: the flowing front leaves it.
    let text = std::fs::read_to_string(case_2d())
        .unwrap()
        .replace("max = [0.06, 0.0]", "max = [0.03, 0.0]")
        + "\n[domain]\nmin = [\"-t\", \"-t\"]\nmax = [0.03, 0.04]\n";
    let dir = temp_dir("domain");
    std::fs::create_dir_all(&dir).unwrap();
    let case = dir.join("short_floor.toml");
    std::fs::write(&case, text).unwrap();
    let out = dir.join("out");
    let o = mph(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        "spacing=2e-3",
        "--set",
        "time_step=2e-3",
        "--set",
        "end_time=0.2",
        "--set",
        "block.0.velocity=[1.0, 0.0]",
    ]);
    assert_eq!(o.status.code(), Some(3));
    contains_all(
        &stderr(&o),
        &["fluid particle", "left the domain", "it is at [", "step "],
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn without_a_domain_particles_must_stay_near_the_initial_bounding_box() {
    let out = temp_dir("bbox");
    // Thrown upwards at 3 m/s: out of the initial box of all particles, grown by 10 %, within
    // a few steps.
    let o = run_small(
        &out,
        &[
            "--set",
            "end_time=0.1",
            "--set",
            "block.0.velocity=[0.0, 3.0]",
            "--set",
            "guards.cfl_limit=100",
            "--set",
            "guards.domain_margin=0.1",
        ],
    );
    assert_eq!(o.status.code(), Some(3));
    let err = stderr(&o);
    contains_all(
        &err,
        &[
            "fluid particle",
            "left the domain",
            "guards.domain_margin",
            "step ",
        ],
    );
    let _ = std::fs::remove_dir_all(&out);
}

// --- checkpoints and restart -------------------------------------------------------------

#[test]
fn checkpoint_round_trips_byte_for_byte() {
    use mph::checkpoint::{self, Checkpoint, RunState};
    let text = std::fs::read_to_string(case_2d()).unwrap();
    let case = mph::case::parse_case(&text, "dam", &["spacing=2e-3".into()]).unwrap();
    let mut sim = mph::setup::build_simulation::<2>(&case, "dam").unwrap();
    for _ in 0..3 {
        sim.step().unwrap();
    }
    let run = RunState {
        initial_energy: 1.5,
        total_iterations: 7,
        unconverged_steps: 1,
        next_frame: 0.01,
        frames: vec![(0.0, "frames/particles_000000.vtu".into())],
        guard_box: ([-1.0, -2.0], [3.0, 4.0]),
    };
    let ckpt = Checkpoint::of(&sim, &case.to_toml_string(), &run);
    let bytes = checkpoint::encode(&ckpt);
    let dir = temp_dir("roundtrip");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("c.mphckpt");
    checkpoint::write(&path, &ckpt).unwrap();
    assert_eq!(std::fs::read(&path).unwrap(), bytes);
    assert_eq!(checkpoint::read_dimension(&path).unwrap(), 2);
    let back = checkpoint::read::<2>(&path).unwrap();
    assert_eq!(back.run, run);
    assert_eq!(back.step, 3);
    assert_eq!(checkpoint::encode(&back), bytes);
    assert!(checkpoint::read::<3>(&path)
        .unwrap_err()
        .message
        .contains("2D"));
    // Restored, the state steps on exactly like the original.
    let mut restored = back.restore(&case, "c").unwrap();
    let a = sim.step().unwrap();
    let b = restored.step().unwrap();
    assert_eq!(a.solve.iterations, b.solve.iterations);
    assert_eq!(a.energies, b.energies);
    assert_eq!(sim.particles.x, restored.particles.x);
    assert_eq!(sim.particles.u, restored.particles.u);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Runs `extra` to 0.04 s with checkpoints every 0.02 s, restarts a copy of the output from
/// the checkpoint at step 10, and checks rows after it and the final state are bit-identical.
fn restart_reproduces(name: &str, case: &str, extra: &[&str]) {
    let full = temp_dir(&format!("{name}-full"));
    let mut args = vec![
        "run",
        case,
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
    args.extend_from_slice(extra);
    let o = mph(&args);
    assert!(o.status.success(), "{}", stderr(&o));
    let ckpt = full.join("checkpoint_000010.mphckpt");
    let last = full.join("checkpoint_000020.mphckpt");
    assert!(ckpt.exists() && last.exists());

    // A fresh directory: steps.csv there gets the rows up to the checkpoint copied from the
    // checkpoint's directory, then the restarted ones (tests/integration/run_lifecycle.rs). One thread
    // (the first run used all cores): results do not depend on the thread count either.
    let resumed = temp_dir(&format!("{name}-resumed"));
    let o = mph(&[
        "--threads",
        "1",
        "run",
        "--restart",
        ckpt.to_str().unwrap(),
        "--out",
        resumed.to_str().unwrap(),
        "--quiet",
        "--checkpoint-interval",
        "0.02",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let a = physics_rows(&full.join("steps.csv"));
    let b = physics_rows(&resumed.join("steps.csv"));
    assert_eq!(a.len(), 20);
    assert_eq!(b.len(), 20);
    assert_eq!(a[10..], b[10..], "rows after the restart point");
    for f in ["frames/particles_000020.vtu", "checkpoint_000020.mphckpt"] {
        assert_eq!(
            std::fs::read(full.join(f)).unwrap(),
            std::fs::read(resumed.join(f)).unwrap(),
            "{f} bit-identical"
        );
    }

    // In place: a restart in the run's own directory keeps the rows up to the checkpoint,
    // rewrites the rest, and lists the frames consistently.
    let pvd = std::fs::read_to_string(full.join("particles.pvd")).unwrap();
    let o = mph(&["run", "--restart", ckpt.to_str().unwrap(), "--quiet"]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(physics_rows(&full.join("steps.csv")), a);
    assert_eq!(
        std::fs::read_to_string(full.join("particles.pvd")).unwrap(),
        pvd
    );
    let _ = std::fs::remove_dir_all(&full);
    let _ = std::fs::remove_dir_all(&resumed);
}

#[test]
fn restart_reproduces_the_uninterrupted_run_bit_for_bit() {
    restart_reproduces(
        "dam",
        &case_2d(),
        &["--set", "spacing=2e-3", "--set", "time_step=2e-3"],
    );
}

#[test]
fn restart_reproduces_a_run_that_reuses_its_hierarchy() {
    // 400 fluid particles, so there are coarse levels to keep. With a rebuild every 4 steps
    // the hierarchy is built at steps 1, 5, 9 and would be reused at step 11; the restart from step 10 starts without one, so the run must
    // rebuild after each checkpoint too.
    restart_reproduces(
        "reuse",
        &case_2d(),
        &[
            "--set",
            "spacing=1e-3",
            "--set",
            "time_step=2e-3",
            "--set",
            "multigrid.rebuild_interval=4",
        ],
    );
}

#[test]
fn restart_reproduces_the_quadratic_initial_guess() {
    // The quadratic guess reads u two steps back: the checkpoint must carry it.
    restart_reproduces(
        "quadratic",
        &case_2d(),
        &[
            "--set",
            "spacing=2e-3",
            "--set",
            "time_step=2e-3",
            "--set",
            "solver.initial_guess=quadratic",
        ],
    );
}

#[test]
fn restart_reproduces_moving_walls_and_periodic_wrapping() {
    // A paddle rotating about a moving centre and a translating floor under a periodic
    // layer: wall centres move and particles wrap, so the checkpoint must carry both.
    let text = r#"
dimension = 2
spacing = 2e-3
time_step = 2e-3
end_time = 0.04
gravity = [0.0, -10.0]
wall_layers = 3

[solver]
method = "sa-cheb-mgcg"
initial_guess = "extrapolate"

[domain]
min = [0.0, "-t"]
max = [0.04, 0.03]
periodic = [true, false]

[[material]]
name = "fluid"
density = 1000.0
shear_viscosity = 10.0
bulk_viscosity = 1e4
bulk_modulus = 1e6

[[block]]
kind = "fluid"
material = "fluid"
min = [0.0, 0.0]
max = [0.04, 0.012]
velocity = [0.05, 0.0]

[[block]]
kind = "wall"
material = "fluid"
min = [0.0, "-t"]
max = [0.04, 0.0]
velocity = [0.2, 0.0]

[[block]]
kind = "wall"
material = "fluid"
min = [0.016, 0.018]
max = [0.024, 0.024]
velocity = [0.1, 0.0]
angular_velocity = [5.0]
center = [0.02, 0.021]
"#;
    let dir = temp_dir("moving");
    std::fs::create_dir_all(&dir).unwrap();
    let case = dir.join("moving.toml");
    std::fs::write(&case, text).unwrap();
    restart_reproduces("moving", case.to_str().unwrap(), &[]);
    let _ = std::fs::remove_dir_all(&dir);
}

/// Damaged checkpoints whose checksum was recomputed (so the decoder itself sees the damage)
/// are refused or restored, never a panic.
#[test]
fn mutated_checkpoints_never_panic() {
    use mph::checkpoint::{self, Checkpoint, RunState};
    use proptest::prelude::*;
    use proptest::test_runner::{Config, TestRunner};
    use std::sync::atomic::{AtomicUsize, Ordering};
    let text = std::fs::read_to_string(case_2d()).unwrap();
    let case = mph::case::parse_case(&text, "dam", &["spacing=2e-3".into()]).unwrap();
    let mut sim = mph::setup::build_simulation::<2>(&case, "dam").unwrap();
    sim.step().unwrap();
    let run = RunState {
        initial_energy: 0.0,
        total_iterations: 0,
        unconverged_steps: 0,
        next_frame: 0.0,
        frames: Vec::new(),
        guard_box: ([-1.0, -1.0], [1.0, 1.0]),
    };
    let good = checkpoint::encode(&Checkpoint::of(&sim, &case.to_toml_string(), &run));
    let dir = temp_dir("mutated-ckpt");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("m.mphckpt");
    // Version 3: magic, version and dimension (16 bytes), the fields, a 4-byte CRC-32.
    assert_eq!(
        u32::from_le_bytes(good[8..12].try_into().unwrap()),
        checkpoint::FORMAT_VERSION
    );
    let trailer = 4;
    let body = 16..good.len() - trailer;
    let mut runner = TestRunner::new(Config {
        cases: 64,
        ..Config::default()
    });
    // Mutations tried, and those that got past the checksum to the decoder: if the re-seal
    // did not match the format, none would, and the test would test nothing.
    let tried = AtomicUsize::new(0);
    let decoded = AtomicUsize::new(0);
    let edit = (body.clone(), any::<u8>());
    let result = runner.run(&prop::collection::vec(edit, 1..5), |edits| {
        let mut bytes = good.clone();
        for (at, v) in edits {
            bytes[at] = v;
        }
        let n = bytes.len();
        let sum = checkpoint::crc32(&bytes[..n - trailer]);
        bytes[n - trailer..].copy_from_slice(&sum.to_le_bytes());
        std::fs::write(&path, &bytes).unwrap();
        tried.fetch_add(1, Ordering::Relaxed);
        let outcome = std::panic::catch_unwind(|| {
            let read = checkpoint::read::<2>(&path);
            if !matches!(&read, Err(e) if e.message.contains("checksum mismatch")) {
                decoded.fetch_add(1, Ordering::Relaxed);
            }
            if let Ok(ckpt) = read {
                if let Ok(case) = mph::case::parse_case(&ckpt.case_toml, "m", &[]) {
                    let _ = ckpt.restore(&case, "m");
                }
            }
        });
        prop_assert!(outcome.is_ok());
        Ok(())
    });
    let _ = std::fs::remove_dir_all(&dir);
    if let Err(e) = result {
        panic!("{e}");
    }
    let (tried, decoded) = (tried.into_inner(), decoded.into_inner());
    assert!(tried > 0);
    assert_eq!(
        decoded, tried,
        "every re-sealed mutation must pass the checksum and reach the decoder"
    );
}

#[test]
fn corrupt_or_foreign_checkpoints_are_input_errors() {
    let out = temp_dir("corrupt");
    let o = run_small(
        &out,
        &["--set", "end_time=0.004", "--checkpoint-interval", "0.004"],
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let good = std::fs::read(out.join("checkpoint_000002.mphckpt")).unwrap();
    let try_restart = |bytes: &[u8], needle: &str| {
        let path = out.join("bad.mphckpt");
        std::fs::write(&path, bytes).unwrap();
        let o = mph(&["run", "--restart", path.to_str().unwrap(), "--quiet"]);
        assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
        contains_all(&stderr(&o), &["bad.mphckpt", needle]);
    };
    let mut flipped = good.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x40;
    try_restart(&flipped, "checksum");
    try_restart(&good[..good.len() - 100], "checksum");
    let mut version = good.clone();
    version[8] = 99;
    try_restart(&version, "version 99");
    try_restart(
        b"not a checkpoint at all, just text",
        "not an mph checkpoint",
    );
    let o = mph(&["run", "--restart", "/nonexistent/x.mphckpt"]);
    assert_eq!(o.status.code(), Some(2));
    // The state cannot be re-interpreted with another spacing.
    let ckpt = out.join("checkpoint_000002.mphckpt");
    let o = mph(&[
        "run",
        "--restart",
        ckpt.to_str().unwrap(),
        "--set",
        "spacing=1e-3",
    ]);
    assert_eq!(o.status.code(), Some(2));
    contains_all(&stderr(&o), &["spacing", "cannot be changed on --restart"]);
    let o = run_small(&out, &["--checkpoint-interval=0"]);
    assert_eq!(o.status.code(), Some(2));
    contains_all(&stderr(&o), &["--checkpoint-interval"]);
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn unwritable_output_directory_is_exit_2_and_names_it() {
    let dir = temp_dir("unwritable");
    std::fs::create_dir_all(&dir).unwrap();
    // A regular file where a directory is needed: fails even for root.
    let blocker = dir.join("file");
    std::fs::write(&blocker, "x").unwrap();
    let out = blocker.join("out");
    let o = run_small(&out, &["--set", "end_time=0.004"]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    contains_all(&stderr(&o), &["output directory", "file/out"]);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_case_too_large_for_the_machine_is_exit_2_with_the_estimate() {
    let out = temp_dir("huge");
    let t0 = Instant::now();
    let o = mph(&[
        "run",
        &case_2d(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
        "--set",
        "spacing=1e-7",
    ]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(
        t0.elapsed() < Duration::from_secs(10),
        "refused before allocating"
    );
    contains_all(&stderr(&o), &["--set: key `spacing`", "GB", "particles"]);
    assert!(!out.exists(), "nothing written");
}

// --- kill and interrupt ------------------------------------------------------------------

/// Starts a long run (frames every step, checkpoints every 10 steps) in the background.
fn spawn_long(out: &Path) -> Child {
    Command::new(env!("CARGO_BIN_EXE_mph"))
        .args([
            "run",
            &case_2d(),
            "--out",
            out.to_str().unwrap(),
            "--quiet",
            "--set",
            "spacing=2e-3",
            "--set",
            "time_step=2e-3",
            "--set",
            "end_time=20",
            "--set",
            "output_interval=2e-3",
            "--checkpoint-interval",
            "0.02",
        ])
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
        assert!(t0.elapsed() < Duration::from_secs(120), "run too slow");
        std::thread::sleep(Duration::from_millis(20));
    }
}

fn send(child: &Child, signal: &str) {
    let ok = Command::new("kill")
        .args([signal, &child.id().to_string()])
        .status()
        .expect("kill runs")
        .success();
    assert!(ok, "kill {signal}");
}

fn newest_checkpoint(out: &Path) -> Option<PathBuf> {
    let mut all: Vec<PathBuf> = std::fs::read_dir(out)
        .ok()?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "mphckpt"))
        .collect();
    all.sort();
    all.pop()
}

#[test]
fn sigkill_leaves_every_completed_row_and_frame_readable() {
    let out = temp_dir("sigkill");
    let mut child = spawn_long(&out);
    wait_for_rows(&out, 25);
    send(&child, "-KILL");
    let status = child.wait().unwrap();
    assert!(!status.success());

    // steps.csv: every complete line parses; at most a trailing partial line.
    let text = std::fs::read_to_string(out.join("steps.csv")).unwrap();
    let columns = text.lines().next().unwrap().split(',').count();
    let complete: Vec<&str> = if text.ends_with('\n') {
        text.lines().skip(1).collect()
    } else {
        let v: Vec<&str> = text.lines().skip(1).collect();
        v[..v.len() - 1].to_vec()
    };
    assert!(complete.len() >= 25);
    for (k, line) in complete.iter().enumerate() {
        let f: Vec<&str> = line.split(',').collect();
        assert_eq!(f.len(), columns, "row {line}");
        assert_eq!(f[0].parse::<usize>().unwrap(), k + 1, "rows in order");
        assert!(f.iter().all(|v| v.parse::<f64>().is_ok()), "row {line}");
    }
    // Every frame the .pvd lists, and every finished frame file, is a complete VTU.
    let pvd = std::fs::read_to_string(out.join("particles.pvd")).unwrap();
    let listed: Vec<&str> = pvd
        .split("file=\"")
        .skip(1)
        .map(|s| s.split('"').next().unwrap())
        .collect();
    assert!(listed.len() >= 20, "{} frames listed", listed.len());
    for f in &listed {
        assert!(!f.contains(".tmp."), "temporary file listed: {f}");
        let frame = read_vtu(&out.join(f)).unwrap_or_else(|e| panic!("{f}: {e}"));
        assert_eq!(frame.points.len(), 316);
    }
    for entry in std::fs::read_dir(out.join("frames")).unwrap() {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if name.starts_with('.') {
            continue; // `.name.tmp.*`: an unfinished write, never a frame name
        }
        read_vtu(&path).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
    // And the newest checkpoint continues the run.
    let ckpt = newest_checkpoint(&out).expect("a checkpoint was written");
    let step: usize = ckpt.file_stem().unwrap().to_string_lossy()["checkpoint_".len()..]
        .parse()
        .unwrap();
    let o = mph(&[
        "run",
        "--restart",
        ckpt.to_str().unwrap(),
        "--quiet",
        "--set",
        &format!("end_time={}", (step + 5) as f64 * 2e-3),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    let rows = physics_rows(&out.join("steps.csv"));
    assert_eq!(rows.len(), step + 5);
    for dir in [out.clone(), out.join("frames")] {
        for entry in std::fs::read_dir(&dir).unwrap() {
            let name = entry.unwrap().file_name().to_string_lossy().into_owned();
            assert!(!name.contains(".tmp."), "restart removed debris: {name}");
        }
    }
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn sigterm_finishes_the_step_writes_a_checkpoint_and_exits_130() {
    interrupted_run_restarts("-TERM");
}

#[test]
fn sigint_finishes_the_step_writes_a_checkpoint_and_exits_130() {
    interrupted_run_restarts("-INT");
}

fn interrupted_run_restarts(signal: &str) {
    let out = temp_dir(&format!("signal{signal}"));
    let child = spawn_long(&out);
    wait_for_rows(&out, 5);
    send(&child, signal);
    let o = child.wait_with_output().unwrap();
    assert_eq!(o.status.code(), Some(130), "{}", stderr(&o));
    let err = stderr(&o);
    contains_all(&err, &["interrupted", "stopped after step", "--restart"]);
    let s = summary(&out);
    assert!(s["status"].as_str().unwrap().starts_with("interrupted"));
    let steps = s["steps"].as_u64().unwrap() as usize;
    let ckpt = out.join(format!("checkpoint_{steps:06}.mphckpt"));
    assert!(ckpt.exists(), "checkpoint of the last completed step");
    assert_eq!(physics_rows(&out.join("steps.csv")).len(), steps);
    let o = mph(&[
        "run",
        "--restart",
        ckpt.to_str().unwrap(),
        "--quiet",
        "--set",
        &format!("end_time={}", (steps + 3) as f64 * 2e-3),
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(physics_rows(&out.join("steps.csv")).len(), steps + 3);
    let _ = std::fs::remove_dir_all(&out);
}
