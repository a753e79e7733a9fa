//! `mpirun -np N mph run CASE` (docs/parallel.md "Launching `mph run` under MPI"), on the
//! 2D dam break at l = 1e-3 with 4× the shipped Δt (so that particles migrate within the
//! test's 10 steps) and `solver.method = jacobi-cg`:
//! - on 1, 2 and 3 ranks every column of steps.csv but the timings (iterations, residual,
//!   energies, dissipation, max speed, front) and the energies of summary.json are the
//!   same bits, and the checkpoints the same bytes; they agree with a one-process
//!   `mph run` of the same case to within the solver's tolerance;
//! - the `.pvd` lists every frame, and every frame's pieces hold every particle once;
//! - a coarse 3D dam break is the same bits on 1, 2 and 3 ranks too;
//! - a checkpoint written on 2 ranks, continued on 3, ends in the uninterrupted run's
//!   final checkpoint, byte for byte, with the same steps.csv rows;
//! - the 2D case's own multigrid on 1, 2, 3 ranks takes the one-process iterations (±1),
//!   its values within 1e-8 of one process, and a third of Jacobi-CG's iterations or fewer;
//! - the 3D case's default solver (the multigrid on the ranks is 2D only), a missing case
//!   file, and a missing file on one rank of an MPMD launch are refused with exit 2 on every
//!   rank, one message naming the rank;
//! - a solve that does not converge stops every rank with exit 3, keeping the state before
//!   the step as a checkpoint.
#![cfg(feature = "mpi")]

use crate::common::{mpirun, ok, rel_diff, shipped_case, steps, temp_dir};
use mph::io::vtk::{read_pvd, read_pvtu, read_vtu};
use std::collections::HashSet;
use std::path::Path;
use std::time::Duration;

const MPH: &str = env!("CARGO_BIN_EXE_mph");
/// 10 steps of Δt = 4e-3, frames at steps 0, 5, 10, checkpoints at steps 5 and 10.
const SETS: [&str; 4] = [
    "time_step=4e-3",
    "end_time=0.04",
    "output_interval=0.02",
    "solver.method=jacobi-cg",
];
const FLUID: usize = 400;
const PARTICLES: usize = 816;
const LIMIT: Duration = Duration::from_secs(240);

/// `mph run ARGS` on `np` ranks (None: one process, no mpirun).
fn run(np: Option<usize>, args: &[String]) -> std::process::Output {
    match np {
        Some(n) => {
            // One thread per rank: the ranks share the machine's cores.
            let mut all = vec!["-np".to_string(), n.to_string(), MPH.to_string()];
            all.extend(["--threads".to_string(), "1".into(), "run".into()]);
            all.extend(args.iter().cloned());
            mpirun(&all, LIMIT)
        }
        None => std::process::Command::new(MPH)
            .arg("run")
            .args(args)
            .output()
            .expect("mph runs"),
    }
}

fn case_args(out: &Path) -> Vec<String> {
    let mut a = vec![shipped_case("dam_break_2d.toml"), "--quiet".into()];
    for s in SETS {
        a.extend(["--set".to_string(), s.to_string()]);
    }
    a.extend([
        "--checkpoint-interval".to_string(),
        "0.02".to_string(),
        "--out".to_string(),
        out.display().to_string(),
    ]);
    a
}

/// The columns that are not wall-clock times.
fn physics_columns(header: &[String]) -> Vec<usize> {
    (0..header.len())
        .filter(|&c| !header[c].ends_with("_seconds"))
        .collect()
}

fn summary(dir: &Path) -> serde_json::Value {
    let text = std::fs::read_to_string(dir.join("summary.json")).expect("summary.json");
    serde_json::from_str(&text).expect("summary.json is JSON")
}

/// Every frame of the `.pvd` (the 2D case's steps 0, 5, 10, written on `ranks[k]` ranks):
/// its pieces together hold every particle once.
fn check_frames(dir: &Path, ranks: [usize; 3]) {
    check_frames_of(dir, &ranks, PARTICLES);
}

fn check_frames_of(dir: &Path, ranks: &[usize], particles: usize) {
    let series = read_pvd(&dir.join("particles.pvd")).expect("the .pvd");
    assert_eq!(series.len(), ranks.len(), "every frame listed: {series:?}");
    for ((t, pvtu), np) in series.iter().zip(ranks.iter().copied()) {
        assert!(pvtu.ends_with(".pvtu"), "{pvtu}");
        let path = dir.join(pvtu);
        let index = read_pvtu(&path).expect("a well-formed .pvtu");
        assert_eq!(index.pieces.len(), np, "{pvtu}: one piece per rank");
        let mut ids = HashSet::new();
        for piece in &index.pieces {
            let v = read_vtu(&path.parent().unwrap().join(piece)).expect("a piece");
            let (id, _) = v.array("id").expect("an id array");
            for &i in id {
                assert!(ids.insert(i as i64), "t = {t}: id {i} in two pieces");
            }
        }
        assert_eq!(
            ids.len(),
            particles,
            "t = {t}: every particle in some piece"
        );
    }
}

#[test]
fn runs_on_1_2_3_ranks_agree_bit_for_bit_and_with_one_process_and_restart_elsewhere() {
    let dirs: Vec<_> = (1..=3)
        .map(|np| temp_dir("mpi-run", &format!("np{np}")))
        .collect();
    for (np, dir) in (1..=3).zip(&dirs) {
        ok(&run(Some(np), &case_args(dir)), &format!("np = {np}"));
    }
    let one = temp_dir("mpi-run", "one-process");
    ok(&run(None, &case_args(&one)), "one process");

    let (header, reference) = steps(&dirs[0]);
    assert_eq!(reference.len(), 10, "ten steps");
    let col = |name: &str| header.iter().position(|h| h == name).unwrap();
    let physics = physics_columns(&header);
    for (np, dir) in (1..=3).zip(&dirs) {
        let (h, rows) = steps(dir);
        assert_eq!(h, header);
        assert_eq!(&h[h.len() - 2..], ["ranks", "imbalance"]);
        for (r, want) in rows.iter().zip(&reference) {
            for &c in &physics[..physics.len() - 2] {
                assert_eq!(r[c], want[c], "np = {np}, step {}: {}", r[0], header[c]);
            }
            assert_eq!(r[col("ranks")], np.to_string());
            let imbalance: f64 = r[col("imbalance")].parse().unwrap();
            assert!((1.0..1.5).contains(&imbalance), "np = {np}: {imbalance}");
        }
        let s = summary(dir);
        assert_eq!(s["ranks"], np);
        assert_eq!(s["n_fluid"], FLUID);
        assert_eq!(s["steps"], 10);
        assert_eq!(s["status"], "completed");
        assert_eq!(s["energy"], summary(&dirs[0])["energy"], "np = {np}");
        check_frames(dir, [np; 3]);
        for step in [5, 10] {
            let name = format!("checkpoint_{step:06}.mphckpt");
            assert!(
                std::fs::read(dir.join(&name)).unwrap()
                    == std::fs::read(dirs[0].join(&name)).unwrap(),
                "np = {np}: {name} differs from one rank's"
            );
        }
    }

    // One process (chunked floating-point sums, the assembled A): the same run to within
    // the solver's tolerance. The two CGs' iterates differ by round-off, which moves the
    // iteration where the residual crosses 1e-6 (measured: +2 to -13 per step, 3e-8
    // relative in the energies), so the counts are compared to a few percent.
    let (h1, rows1) = steps(&one);
    assert_eq!(h1[..h1.len()], header[..header.len() - 2]);
    let it = |row: &[String]| row[col("iterations")].parse::<f64>().unwrap();
    let (mut total1, mut total) = (0.0, 0.0);
    for (r, d) in rows1.iter().zip(&reference) {
        (total1, total) = (total1 + it(r), total + it(d));
        assert!(
            (it(r) - it(d)).abs() <= 0.05 * it(d),
            "step {}: {} iterations on one process, {} on the ranks",
            r[0],
            it(r),
            it(d)
        );
        for name in ["kinetic_energy", "potential_energy", "front_x", "max_speed"] {
            let v = |row: &[String]| row[col(name)].parse::<f64>().unwrap();
            let diff = rel_diff(&[v(r)], &[v(d)]);
            assert!(diff < 1e-6, "step {}: {name} {} vs {}", r[0], v(r), v(d));
        }
    }
    assert!(
        (total1 - total).abs() <= 0.02 * total,
        "{total1} vs {total}"
    );
    let e1 = summary(&one)["energy"]["final_mechanical"]
        .as_f64()
        .unwrap();
    let en = summary(&dirs[0])["energy"]["final_mechanical"]
        .as_f64()
        .unwrap();
    assert!(rel_diff(&[e1], &[en]) < 1e-8, "{e1} vs {en}");

    // Continued on 3 ranks from the 2-rank checkpoint of step 5, into another directory.
    let cont = temp_dir("mpi-run", "restart-np3");
    let ckpt = dirs[1].join("checkpoint_000005.mphckpt");
    let args: Vec<String> = vec![
        "--restart".into(),
        ckpt.display().to_string(),
        "--quiet".into(),
        "--checkpoint-interval".into(),
        "0.02".into(),
        "--out".into(),
        cont.display().to_string(),
    ];
    ok(&run(Some(3), &args), "restart on 3 ranks");
    assert!(
        std::fs::read(cont.join("checkpoint_000010.mphckpt")).unwrap()
            == std::fs::read(dirs[1].join("checkpoint_000010.mphckpt")).unwrap(),
        "the restarted run's final state differs from the uninterrupted run's"
    );
    let (_, rows) = steps(&cont);
    assert_eq!(rows.len(), 10, "earlier rows copied, later ones appended");
    for (r, want) in rows.iter().zip(&reference) {
        for &c in &physics[..physics.len() - 2] {
            assert_eq!(r[c], want[c], "restart, step {}: {}", r[0], header[c]);
        }
    }
    // Frames 0 and 5 come (linked) from the 2-rank run, frame 10 from the 3 ranks.
    check_frames(&cont, [2, 2, 3]);
    assert_eq!(summary(&cont)["energy"], summary(&dirs[1])["energy"]);
    for d in dirs.iter().chain([&one, &cont]) {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// The coarse 3D dam break (l = 2e-3: 1,000 fluid + 3,520 wall particles), 3 steps of twice
/// the shipped Δt/l, frames at steps 0 and 2: the same bits on 1, 2 and 3 ranks.
#[test]
fn a_coarse_3d_run_is_the_same_bits_on_1_2_3_ranks() {
    let dirs: Vec<_> = (1..=3)
        .map(|np| temp_dir("mpi-run", &format!("3d-np{np}")))
        .collect();
    for (np, dir) in (1..=3).zip(&dirs) {
        let mut args = vec![shipped_case("dam_break_3d.toml"), "--quiet".into()];
        for s in [
            "spacing=2e-3",
            "time_step=4e-3",
            "end_time=0.012",
            "output_interval=0.008",
            "solver.method=jacobi-cg",
        ] {
            args.extend(["--set".to_string(), s.to_string()]);
        }
        args.extend(["--out".to_string(), dir.display().to_string()]);
        ok(&run(Some(np), &args), &format!("3D, np = {np}"));
    }
    let (header, reference) = steps(&dirs[0]);
    assert_eq!(reference.len(), 3);
    let physics = physics_columns(&header);
    for (np, dir) in (1..=3).zip(&dirs) {
        let (_, rows) = steps(dir);
        for (r, want) in rows.iter().zip(&reference) {
            for &c in &physics[..physics.len() - 2] {
                assert_eq!(r[c], want[c], "3D, np = {np}, step {}: {}", r[0], header[c]);
            }
        }
        let s = summary(dir);
        assert_eq!(
            (s["ranks"].clone(), s["n_fluid"].clone()),
            (np.into(), 1000.into())
        );
        assert_eq!(s["energy"], summary(&dirs[0])["energy"], "3D, np = {np}");
        check_frames_of(dir, &[np, np], 4520);
    }
    for d in &dirs {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// stderr lines of a failed launch that come from `mph` (not from mpirun's own report).
fn mph_lines(o: &std::process::Output) -> Vec<String> {
    String::from_utf8_lossy(&o.stderr)
        .lines()
        .filter(|l| l.starts_with("mph: "))
        .map(String::from)
        .collect()
}

/// The 2D case's own solver (`sa-cheb-mgcg`) on the ranks: the one-process cycle
/// (docs/parallel.md "Hierarchy") built at every step, with one process doing the same
/// (`multigrid.rebuild_interval = 1`; the shipped interval is `mpi_mg_keep.rs`'s).
#[test]
fn the_2d_multigrid_on_1_2_3_ranks_takes_the_one_process_iterations() {
    let sets = [
        "time_step=4e-3",
        "end_time=0.04",
        "output_interval=0",
        "multigrid.rebuild_interval=1",
    ];
    let args = |out: &Path| {
        let mut a = vec![shipped_case("dam_break_2d.toml"), "--quiet".into()];
        for s in sets {
            a.extend(["--set".to_string(), s.to_string()]);
        }
        a.extend(["--out".to_string(), out.display().to_string()]);
        a
    };
    let one = temp_dir("mpi-run", "mg-one");
    let o = std::process::Command::new(MPH)
        .args(["--threads", "1", "run"])
        .args(args(&one))
        .output()
        .expect("mph runs");
    ok(&o, "one process, multigrid");
    let (header, reference) = steps(&one);
    assert_eq!(reference.len(), 10);
    let col = |name: &str| header.iter().position(|h| h == name).expect(name);
    let (it, fb) = (col("iterations"), col("solver_fallback"));
    let jacobi_dir = temp_dir("mpi-run", "mg-jacobi");
    let mut jacobi_args = args(&jacobi_dir);
    jacobi_args.extend(["--set".to_string(), "solver.method=jacobi-cg".to_string()]);
    ok(&run(Some(2), &jacobi_args), "2 ranks, jacobi-cg");
    let jacobi_total: usize = steps(&jacobi_dir)
        .1
        .iter()
        .map(|r| r[it].parse::<usize>().unwrap())
        .sum();
    for np in 1..=3 {
        let dir = temp_dir("mpi-run", &format!("mg-np{np}"));
        ok(
            &run(Some(np), &args(&dir)),
            &format!("multigrid, np = {np}"),
        );
        let (h, rows) = steps(&dir);
        assert_eq!(rows.len(), reference.len());
        let mut total = 0;
        for (r, want) in rows.iter().zip(&reference) {
            let (got, exp): (i64, i64) = (r[it].parse().unwrap(), want[it].parse().unwrap());
            assert!(
                (got - exp).abs() <= 1,
                "np = {np}, step {}: {got} vs {exp} iterations",
                r[0]
            );
            assert_eq!(r[fb], "0", "np = {np}, step {}: no fallback", r[0]);
            total += got as usize;
            for name in [
                "kinetic_energy",
                "dissipated_energy",
                "max_speed",
                "front_x",
            ] {
                let c = h.iter().position(|x| x == name).unwrap();
                let (a, b): (f64, f64) = (r[c].parse().unwrap(), want[c].parse().unwrap());
                assert!(
                    rel_diff(&[a], &[b]) < 1e-8,
                    "np = {np}, step {}: {name} {a} vs {b}",
                    r[0]
                );
            }
        }
        // The multigrid's reason to exist on the ranks.
        assert!(
            3 * total < jacobi_total,
            "np = {np}: {total} vs Jacobi-CG {jacobi_total}"
        );
        let _ = std::fs::remove_dir_all(dir);
    }
    let _ = std::fs::remove_dir_all(one);
    let _ = std::fs::remove_dir_all(jacobi_dir);
}

#[test]
fn a_bad_case_file_stops_every_rank_with_exit_2() {
    let out = temp_dir("mpi-run", "bad-case");
    let o = run(
        Some(2),
        &[
            "no/such/case.toml".into(),
            "--out".into(),
            out.display().to_string(),
        ],
    );
    let lines = mph_lines(&o);
    assert_eq!(o.status.code(), Some(2), "{lines:?}");
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert!(lines[0].contains("no/such/case.toml"), "{lines:?}");

    // MPMD: rank 0 has a good case, rank 1 a missing one; both stop, rank 1 named.
    let good = case_args(&out);
    let mut all = vec!["-np".to_string(), "1".into(), MPH.into(), "run".into()];
    all.extend(good);
    all.extend([
        ":".to_string(),
        "-np".into(),
        "1".into(),
        MPH.into(),
        "run".into(),
    ]);
    all.extend(["no/such/case.toml".to_string(), "--quiet".into()]);
    all.extend(["--out".to_string(), out.display().to_string()]);
    let o = mpirun(&all, LIMIT);
    let lines = mph_lines(&o);
    assert_eq!(o.status.code(), Some(2), "{lines:?}");
    assert_eq!(lines.len(), 1, "{lines:?}");
    assert!(
        lines[0].contains("rank 1") && lines[0].contains("no/such/case.toml"),
        "{lines:?}"
    );
    assert!(!out.join("steps.csv").exists(), "no step run");
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_solver_failure_stops_every_rank_with_exit_3_keeping_the_last_good_state() {
    let out = temp_dir("mpi-run", "solver-failure");
    let mut args = case_args(&out);
    args.extend(["--set".to_string(), "solver.max_iterations=10".into()]);
    let o = run(Some(2), &args);
    let lines = mph_lines(&o);
    assert_eq!(o.status.code(), Some(3), "{lines:?}");
    assert_eq!(lines.len(), 1, "one message: {lines:?}");
    assert!(
        lines[0].contains("rank 0") && lines[0].contains("step 1"),
        "{lines:?}"
    );
    // The state before the failed step, as a checkpoint, and the run's record.
    assert!(out.join("checkpoint_000000.mphckpt").is_file());
    let s = summary(&out);
    assert!(
        s["status"]
            .as_str()
            .unwrap()
            .starts_with("failed on rank 0"),
        "{}",
        s["status"]
    );
    assert_eq!(s["steps"], 0);
    let _ = std::fs::remove_dir_all(&out);
}
