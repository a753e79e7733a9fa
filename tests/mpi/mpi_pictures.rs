//! The pictures of a run on MPI ranks: `final.png` and, with `[output] frame_images`, one
//! PNG per frame are drawn as one process draws them (rank 0 gathers the final particles in
//! id order; the frame images read the `.pvtu` frames and their pieces), the same bytes on
//! 1 and 3 ranks (Jacobi-CG: the same particles, bit for bit); `mph render` draws a frame of
//! a distributed run's directory, the same picture from either.
#![cfg(feature = "mpi")]

use crate::common::{mph, mpirun, shipped_case, temp_dir};
use std::path::Path;
use std::time::Duration;

const MPH: &str = env!("CARGO_BIN_EXE_mph");

fn run(np: usize, out: &Path) {
    let mut a: Vec<String> = ["-np", &np.to_string(), MPH, "--threads", "1", "run"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    a.push(shipped_case("dam_break_2d.toml"));
    for s in [
        "time_step=4e-3",
        "end_time=0.04",
        "output_interval=0.02",
        "solver.method=jacobi-cg",
        "output.frame_images=true",
    ] {
        a.extend(["--set".to_string(), s.to_string()]);
    }
    a.extend([
        "--quiet".to_string(),
        "--out".into(),
        out.display().to_string(),
    ]);
    let o = mpirun(&a, Duration::from_secs(240));
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{np} ranks: {:?}\n{err}", o.status);
    assert!(!err.contains("warning"), "{np} ranks: {err}");
}

fn png(path: &Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn final_picture_and_frame_images_of_a_distributed_run_are_the_same_on_any_rank_count() {
    let (one, three) = (
        temp_dir("mpi-pictures", "np1"),
        temp_dir("mpi-pictures", "np3"),
    );
    run(1, &one);
    run(3, &three);
    let a = png(&one.join("final.png"));
    // A PNG signature and a picture, not an empty file.
    assert!(
        a.starts_with(b"\x89PNG") && a.len() > 2_000,
        "{} bytes",
        a.len()
    );
    assert!(
        a == png(&three.join("final.png")),
        "final.png differs between 1 and 3 ranks"
    );
    for step in [0, 5, 10] {
        let name = format!("images/particles_{step:06}.png");
        assert!(
            png(&one.join(&name)) == png(&three.join(&name)),
            "{name} differs between 1 and 3 ranks"
        );
    }
    // `mph render` reads the `.pvtu` frames: the same picture from either directory.
    let render = |dir: &Path| {
        let pic = dir.join("render.png");
        let o = mph(&[
            "render",
            &dir.display().to_string(),
            "--out",
            &pic.display().to_string(),
            "--frames",
            "5",
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        png(&pic)
    };
    let r = render(&three);
    assert!(r.starts_with(b"\x89PNG") && r.len() > 2_000);
    assert!(
        r == render(&one),
        "mph render differs between 1 and 3 ranks"
    );
}
