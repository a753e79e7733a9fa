//! Frames and checkpoints of a distributed run on real MPI ranks (docs/parallel.md "Output
//! and checkpoints"): `mpirun -np 1..4 --oversubscribe mph-io-check` on the 2D dam break and
//! a coarse 3D dam break, three frames (steps 0, 1, 2) and the checkpoint of step 2.
//! - the pieces of every frame together hold exactly the one-process frame's particles,
//!   every array bit for bit by id, and the `.pvtu`/`.pvd` are well-formed and list every
//!   piece and frame;
//! - the checkpoint is the same bytes on 1, 2, 3 and 4 ranks (and for another gathering
//!   round size), equals the whole one-process state in id order, and matches the
//!   one-process checkpoint field for field by id;
//! - a checkpoint written on 2 ranks, restored on 3 (and one written on 4, restored on 1)
//!   and written again, is the same bytes;
//! - `mph run --restart` on one process, without MPI, continues a 3-rank checkpoint as it
//!   continues the one-process checkpoint.
#![cfg(feature = "mpi")]

use crate::common;
use crate::common::{mpirun, shipped_case, temp_dir};
use mph::checkpoint::{self, Checkpoint};
use mph::io::vtk::{read_pvd, read_pvtu, read_vtu, VtuData};
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::time::Duration;

fn io_check(np: usize, args: &[String]) {
    let mut all = vec![
        "-np".to_string(),
        np.to_string(),
        env!("CARGO_BIN_EXE_mph-io-check").to_string(),
    ];
    all.extend(args.iter().cloned());
    let o = mpirun(&all, Duration::from_secs(300));
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "np = {np} {args:?}:\n{out}\n{err}");
    assert_eq!(
        out.lines().filter(|l| l.starts_with("rank ")).count(),
        np,
        "{out}"
    );
}

/// Every point of a frame by id: its position and every array's values, as bits.
fn by_id(v: &VtuData) -> HashMap<i64, Vec<u64>> {
    let (ids, _) = v.array("id").expect("an id array");
    let mut m = HashMap::new();
    for (i, &id) in ids.iter().enumerate() {
        let mut bits: Vec<u64> = v.points[i].iter().map(|x| x.to_bits()).collect();
        for (_, values, c) in &v.arrays {
            bits.extend(values[i * c..(i + 1) * c].iter().map(|x| x.to_bits()));
        }
        assert!(m.insert(id as i64, bits).is_none(), "id {id} twice");
    }
    m
}

/// Checks the distributed frames of `dir` against the one-process ones of `reference`.
fn check_frames(dist: &Path, reference: &Path, np: usize) {
    let series = read_pvd(&dist.join("particles.pvd")).expect("the .pvd");
    let one = read_pvd(&reference.join("particles.pvd")).expect("the reference .pvd");
    assert_eq!(series.len(), 3, "{series:?}");
    assert_eq!(series.len(), one.len());
    for ((t, pvtu), (t1, vtu)) in series.iter().zip(&one) {
        assert_eq!(t.to_bits(), t1.to_bits(), "frame times");
        assert!(pvtu.ends_with(".pvtu"), "{pvtu}");
        let index = read_pvtu(&dist.join(pvtu)).expect("a well-formed .pvtu");
        assert_eq!(index.pieces.len(), np, "{pvtu}: one piece per rank");
        let whole = read_vtu(&reference.join(vtu)).expect("the reference frame");
        let declared: Vec<(String, usize)> = index
            .arrays
            .iter()
            .map(|(n, _, c)| (n.clone(), *c))
            .collect();
        let arrays: Vec<(String, usize)> = whole
            .arrays
            .iter()
            .map(|(n, _, c)| (n.clone(), *c))
            .collect();
        assert_eq!(declared, arrays, "{pvtu} declares the frame's arrays");
        let mut union = HashMap::new();
        let frames_dir = dist.join(pvtu);
        let frames_dir = frames_dir.parent().expect("frames/");
        for piece in &index.pieces {
            let v = read_vtu(&frames_dir.join(piece)).expect("a piece");
            let names: Vec<(String, usize)> =
                v.arrays.iter().map(|(n, _, c)| (n.clone(), *c)).collect();
            assert_eq!(names, arrays, "{piece}: the frame's arrays");
            for (id, bits) in by_id(&v) {
                assert!(
                    union.insert(id, bits).is_none(),
                    "{pvtu}: id {id} in two pieces"
                );
            }
        }
        assert_eq!(
            union,
            by_id(&whole),
            "{pvtu}: the pieces hold the frame's bits"
        );
    }
}

/// Checks a distributed checkpoint against the one-process one, field by field by id.
fn check_checkpoint<const D: usize>(dist: &Path, reference: &Path) {
    let d: Checkpoint<D> = checkpoint::read(dist).expect("the distributed checkpoint reads");
    let r: Checkpoint<D> = checkpoint::read(reference).expect("the reference reads");
    assert_eq!(d.case_toml, r.case_toml);
    assert_eq!(d.step, r.step);
    assert_eq!(d.dissipated_total.to_bits(), r.dissipated_total.to_bits());
    assert_eq!(d.solver_fallbacks, r.solver_fallbacks);
    assert_eq!(d.walls, r.walls);
    assert_eq!(
        d.run.initial_energy.to_bits(),
        r.run.initial_energy.to_bits()
    );
    assert_eq!(d.run.total_iterations, r.run.total_iterations);
    assert_eq!(d.run.guard_box, r.run.guard_box);
    let (p, q) = (&d.particles, &r.particles);
    assert_eq!(p.len(), q.len());
    assert!(
        p.id.windows(2).all(|w| w[0] < w[1]),
        "particles in id order"
    );
    let at: HashMap<u32, usize> = (0..q.len()).map(|i| (q.id[i], i)).collect();
    for i in 0..p.len() {
        let j = at[&p.id[i]];
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&p.x[i]), bits(&q.x[j]), "x of id {}", p.id[i]);
        assert_eq!(bits(&p.u[i]), bits(&q.u[j]));
        assert_eq!(bits(&p.u_prev[i]), bits(&q.u_prev[j]));
        assert_eq!(bits(&p.u_prev2[i]), bits(&q.u_prev2[j]));
        assert_eq!(bits(&p.unwrap[i]), bits(&q.unwrap[j]));
        assert_eq!(p.strain[i].to_bits(), q.strain[j].to_bits());
        assert_eq!(p.pressure[i].to_bits(), q.pressure[j].to_bits());
        assert_eq!(
            (p.kind[i], p.material[i], p.motion[i]),
            (q.kind[j], q.material[j], q.motion[j])
        );
    }
}

/// The rows of steps.csv after the header: (step, iterations, kinetic energy).
fn steps(dir: &Path) -> Vec<(usize, usize, f64)> {
    let text = std::fs::read_to_string(dir.join("steps.csv")).expect("steps.csv");
    text.lines()
        .skip(1)
        .map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (
                f[0].parse().expect("step"),
                f[2].parse().expect("iterations"),
                f[4].parse().expect("kinetic energy"),
            )
        })
        .collect()
}

#[test]
fn frames_and_checkpoints_of_1_to_4_ranks_are_the_one_process_ones() {
    let base = temp_dir("mpi-io", "frames");
    // end_time: 4 steps, so that the restart below has two steps left to run.
    let cases = [
        (
            2,
            shipped_case("dam_break_2d.toml") + ",end_time=4e-3,output_interval=1e-3",
        ),
        (
            3,
            shipped_case("dam_break_3d.toml")
                + ",spacing=2e-3,time_step=2e-3,end_time=8e-3,output_interval=2e-3",
        ),
    ];
    for (c, (dim, spec)) in cases.iter().enumerate() {
        let mut bytes: Option<Vec<u8>> = None;
        let mut dirs: Vec<PathBuf> = Vec::new();
        for np in 1..=4 {
            let out = base.join(format!("case{c}_np{np}"));
            // Round sizes: 97 ids (many rounds, uneven) except on 3 ranks, which uses the
            // default: the bytes must not depend on it.
            let mut args = vec!["--out".to_string(), out.display().to_string()];
            if np != 3 {
                args.extend(["--block-ids".to_string(), "97".to_string()]);
            }
            args.push(spec.clone());
            io_check(np, &args);
            let dist = out.join("dist");
            let reference = out.join("reference");
            check_frames(&dist, &reference, np);
            let ckpt = dist.join("checkpoint_000002.mphckpt");
            let written = std::fs::read(&ckpt).expect("the checkpoint");
            let expected = std::fs::read(dist.join("expected.mphckpt")).expect("expected");
            assert!(
                written == expected,
                "np = {np}: not the id-ordered whole state"
            );
            if let Some(b) = &bytes {
                assert!(*b == written, "np = {np}: bytes differ from 1 rank's");
            }
            bytes = Some(written);
            let one = reference.join("checkpoint_000002.mphckpt");
            match dim {
                2 => check_checkpoint::<2>(&ckpt, &one),
                _ => check_checkpoint::<3>(&ckpt, &one),
            }
            dirs.push(out);
        }
        let bytes = bytes.expect("written");

        // Another rank count reads it and writes it again: the same bytes.
        for (from, np) in [(1usize, 3usize), (3, 1)] {
            let out = base.join(format!("case{c}_rewrite_{np}"));
            let ckpt = dirs[from].join("dist/checkpoint_000002.mphckpt");
            io_check(
                np,
                &[
                    "--out".into(),
                    out.display().to_string(),
                    "--block-ids".into(),
                    "50".into(),
                    "--rewrite".into(),
                    ckpt.display().to_string(),
                ],
            );
            let again = std::fs::read(out.join("rewritten.mphckpt")).expect("rewritten");
            assert!(
                again == bytes,
                "written on {} ranks, rewritten on {np}",
                from + 1
            );
        }

        // One process, no MPI: the 3-rank checkpoint continues as the one-process one does.
        let restart = |ckpt: PathBuf, out: PathBuf| {
            let o = common::mph(&[
                "run",
                "--restart",
                &ckpt.display().to_string(),
                "--out",
                &out.display().to_string(),
                "--quiet",
            ]);
            assert!(
                o.status.success(),
                "restart {}: {}",
                ckpt.display(),
                String::from_utf8_lossy(&o.stderr)
            );
            out
        };
        let from_ranks = restart(
            dirs[2].join("dist/checkpoint_000002.mphckpt"),
            base.join(format!("case{c}_restart_dist")),
        );
        let from_one = restart(
            dirs[2].join("reference/checkpoint_000002.mphckpt"),
            base.join(format!("case{c}_restart_one")),
        );
        let (a, b) = (steps(&from_ranks), steps(&from_one));
        assert_eq!(a.iter().map(|r| r.0).collect::<Vec<_>>(), vec![3, 4]);
        assert_eq!(a.len(), b.len());
        for (x, y) in a.iter().zip(&b) {
            // The particles' order within a cell may differ (id order against storage
            // order), so sums may round differently: the same state to round-off.
            assert!(x.1.abs_diff(y.1) <= 1, "iterations {x:?} {y:?}");
            assert!(
                (x.2 - y.2).abs() <= 1e-8 * y.2.abs(),
                "kinetic energy {x:?} {y:?}"
            );
        }
        // The restarted directory lists the distributed frames (their pieces linked) and
        // its own: every file the series names is there, with its pieces.
        for (_, name) in read_pvd(&from_ranks.join("particles.pvd")).expect("the .pvd") {
            let f = from_ranks.join(&name);
            assert!(f.is_file(), "{name} listed but missing");
            if name.ends_with(".pvtu") {
                for piece in read_pvtu(&f).expect("pvtu").pieces {
                    let p = f.parent().expect("dir").join(&piece);
                    read_vtu(&p).unwrap_or_else(|e| panic!("{piece}: {e}"));
                }
            }
        }
    }
    let _ = std::fs::remove_dir_all(&base);
}
