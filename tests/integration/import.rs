//! The authors' MphImplicit file formats: `mph import` (.data + .grid → case), explicit
//! particle lists in case blocks, and `mph export-grid` round trips.

use mph::case::load_case;
use mph::cli::import::import;
use mph::error::MphError;
use mph::export_grid::{export_grid, ExportOptions};
use mph::io::mph_implicit::{parse_grid, write_grid, Params};
use mph::io::vtk::read_vtu;
use mph::run::{run, RunOptions};
use std::path::{Path, PathBuf};
use std::process::Command;

const DATA: &str = "cases/mph_implicit/dam_break_2d.data";
const GRID: &str = "cases/mph_implicit/dam_break_2d.grid";
/// The native case the shipped .grid was written from (`docs/validation.md`).
const NATIVE_SET: &[&str] = &[
    "spacing=2e-3",
    "time_step=2e-3",
    "domain={min=[-0.03,-0.03],max=[0.09,0.07],periodic=[true,true]}",
];

fn temp_dir(name: &str) -> PathBuf {
    let d = crate::common::temp_dir("import", name);
    std::fs::create_dir_all(&d).expect("temp dir");
    d
}

fn run_case(case: &Path, out: &Path, set: &[&str]) {
    run(&RunOptions {
        case_path: case.to_path_buf(),
        out_dir: Some(out.to_path_buf()),
        overrides: set.iter().map(|s| s.to_string()).collect(),
        quiet: true,
        ..Default::default()
    })
    .unwrap_or_else(|e| panic!("run {}: {e}", case.display()));
}

/// The physics columns of steps.csv (everything before the timings).
fn physics_columns(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("steps.csv")).expect("steps.csv");
    text.lines()
        .map(|l| l.split(',').take(10).collect::<Vec<_>>().join(","))
        .collect()
}

// The shipped .data/.grid pair (the 2D dam break at l = 2 mm) imports into a case whose run
// reproduces the native case's steps.csv exactly: same particles in the same order, the same
// periodic domain and materials, so the same bits.
#[test]
fn imported_dam_break_runs_like_the_native_case() {
    let dir = temp_dir("native");
    let summary = import(Path::new(DATA), Path::new(GRID), &dir.join("case")).expect("import");
    assert_eq!(summary.dimension, 2);
    assert_eq!(summary.types, vec![(0, 100), (2, 216)]);
    let short = ["end_time=0.04"];
    run_case(&summary.case_path, &dir.join("imported"), &short);
    let mut native: Vec<&str> = NATIVE_SET.to_vec();
    native.extend_from_slice(&short);
    run_case(
        Path::new("cases/dam_break_2d.toml"),
        &dir.join("native"),
        &native,
    );
    let (a, b) = (
        physics_columns(&dir.join("imported")),
        physics_columns(&dir.join("native")),
    );
    assert_eq!(a.len(), 21);
    assert_eq!(a, b, "imported and native runs differ");
}

// export-grid of a run's frame, then import: the particle state comes back bit for bit, and
// writing a parsed grid reproduces it.
#[test]
fn export_grid_of_a_frame_round_trips() {
    let dir = temp_dir("roundtrip");
    let first = import(Path::new(DATA), Path::new(GRID), &dir.join("case")).expect("import");
    let run_dir = dir.join("run");
    run_case(&first.case_path, &run_dir, &["end_time=0.02"]);
    let grid_path = dir.join("frame.grid");
    let grid = export_grid(&ExportOptions {
        input: run_dir.clone(),
        out: grid_path.clone(),
        ..Default::default()
    })
    .expect("export");
    assert!(
        (grid.start_time - 0.02).abs() < 1e-12,
        "time {}",
        grid.start_time
    );
    let text = std::fs::read_to_string(&grid_path).unwrap();
    let parsed = parse_grid(&text, "frame.grid").expect("parse");
    assert_eq!(parsed, grid);
    let again = dir.join("again.grid");
    write_grid(&again, &parsed).unwrap();
    assert_eq!(std::fs::read_to_string(&again).unwrap(), text);

    // Re-import and compare the particles with the frame, by id.
    let second = import(Path::new(DATA), &grid_path, &dir.join("case2")).expect("re-import");
    let case = load_case(&second.case_path, &[]).expect("load");
    assert!(
        (case.end_time - 0.18).abs() < 1e-12,
        "end time {}",
        case.end_time
    );
    let sim = mph::setup::build_simulation::<2>(&case, "case2").expect("build");
    let frame = read_vtu(&run_dir.join("frames/particles_000010.vtu")).expect("frame");
    let (id, _) = frame.array("id").unwrap();
    let (vel, _) = frame.array("velocity").unwrap();
    let mut by_id: Vec<usize> = (0..frame.points.len()).collect();
    by_id.sort_by(|&a, &b| id[a].total_cmp(&id[b]));
    let p = &sim.particles;
    let mut new: Vec<usize> = (0..p.len()).collect();
    new.sort_by_key(|&i| p.id[i]);
    assert_eq!(new.len(), by_id.len());
    for (&i, &f) in new.iter().zip(&by_id) {
        assert_eq!(
            [p.x[i][0], p.x[i][1]],
            [frame.points[f][0], frame.points[f][1]]
        );
        if p.kind[i] == mph::particles::Kind::Fluid {
            assert_eq!(p.u[i], [vel[3 * f], vel[3 * f + 1]]);
        }
    }
}

fn import_error(data: &str, grid: &str) -> String {
    let dir = temp_dir("bad");
    std::fs::write(dir.join("p.data"), data).unwrap();
    std::fs::write(dir.join("p.grid"), grid).unwrap();
    match import(&dir.join("p.data"), &dir.join("p.grid"), &dir.join("out")) {
        Err(MphError::Input(e)) => {
            assert!(!dir.join("out").exists(), "nothing is written on bad input");
            e.to_string()
        }
        other => panic!("expected an input error, got {other:?}"),
    }
}

const GOOD_GRID: &str = "0.0\n2 0.001 -0.01 0.01 -0.01 0.01 0.0 0.0\n0 0.0 0.0 0.0 0.0 0.0 0.0\n2 0.001 0.0 0.0 0.0 0.0 0.0\n";

// Bad or unsupported input is an input error naming the file, the line or key and the
// problem; nothing is written.
#[test]
fn bad_import_input_is_refused_with_a_clear_message() {
    let data = std::fs::read_to_string(DATA).unwrap();
    let cases: Vec<(String, String, &[&str])> = vec![
        (
            data.replace("SurfaceTension      0.0", "SurfaceTension      -0.07"),
            GOOD_GRID.into(),
            &["p.data", "SurfaceTension", "line 18", "type 0", ">= 0"],
        ),
        (
            data.replace("SurfaceTension      0.0 ", "SurfaceTension      0.07")
                .replace(
                    "InteractionRatio(Type0) 1.0 1.0 1.0",
                    "InteractionRatio(Type0) 1.0 1.0 1.5",
                ),
            GOOD_GRID.into(),
            &["p.data", "InteractionRatio(Type0)", "type 2", "[0, 1]"],
        ),
        (
            data.replace("SurfaceTension      0.0 ", "SurfaceTension      0.07")
                .replace(
                    "InteractionRatio(Type0) 1.0 1.0 1.0",
                    "InteractionRatio(Type0) 1.0 1.0 0.5",
                ),
            GOOD_GRID.into(),
            &["p.data", "InteractionRatio(Type0)", "symmetric"],
        ),
        (
            data.clone(),
            GOOD_GRID.replace("\n2 0.001 0.0", "\n4 0.001 0.0"),
            &["p.grid", "line 4", "type 4"],
        ),
        (
            data.clone(),
            GOOD_GRID.replace("2 0.001 -0.01", "3 0.001 -0.01"),
            &["p.grid", "line 2", "announces 3"],
        ),
        (
            format!("{data}\nCylinderRadius 1.0\n"),
            GOOD_GRID.into(),
            &["p.data", "CylinderRadius", "unknown key"],
        ),
        (
            data.replace("Dt                  0.002", "Dt abc"),
            GOOD_GRID.into(),
            &["p.data", "Dt", "not a finite number"],
        ),
        (
            data.clone(),
            GOOD_GRID.replace("0 0.0 0.0 0.0 0.0 0.0 0.0", "0 0.02 0.0 0.0 0.0 0.0 0.0"),
            &["p.grid", "line 3", "outside the periodic domain"],
        ),
        (
            data.replace("Gravity             0.0 -10.0 0.0", "Gravity 0 -10"),
            GOOD_GRID.into(),
            &["p.data", "Gravity", "expected 3 values"],
        ),
        (
            data.replace("Wall2 Center", "Wall2 Centre"),
            GOOD_GRID.into(),
            &["p.data", "Wall2", "Center"],
        ),
        (
            data.clone(),
            "0.0\n1 0.001 -0.001 0.001 -0.01 0.01 0 0\n0 0 0 0 0 0 0\n".into(),
            &["p.grid", "line 2", "shorter than 3"],
        ),
    ];
    for (d, g, expected) in cases {
        let msg = import_error(&d, &g);
        for e in expected {
            assert!(msg.contains(e), "message {msg:?} lacks {e:?}");
        }
    }
    // Params parse on its own too (no panic on odd lines).
    assert!(Params::parse("Dt\n", "x.data").is_err());
}

// A case block may list its particles in a file, relative to the case file; giving both a file
// and min/max, or a missing file, is an input error naming the block.
#[test]
fn case_blocks_read_particle_lists() {
    let dir = temp_dir("blocks");
    std::fs::write(
        dir.join("fluid.csv"),
        "x,y,vx,vy\n0.0005,0.0005,0.1,0.0\n0.0015,0.0005,0.0,0.0\n",
    )
    .unwrap();
    let case = |block: &str| {
        format!(
            "dimension = 2\nspacing = 1e-3\ntime_step = 1e-3\nend_time = 0.01\ngravity = [0.0, 0.0]\n\
             [[material]]\nname = \"f\"\ndensity = 1e3\nshear_viscosity = 1.0\nbulk_viscosity = 1.0\nbulk_modulus = 1.0\n\
             [[block]]\nkind = \"fluid\"\nmaterial = \"f\"\n{block}\n"
        )
    };
    std::fs::write(dir.join("ok.toml"), case("file = \"fluid.csv\"")).unwrap();
    let c = load_case(&dir.join("ok.toml"), &[]).expect("load");
    let sim = mph::setup::build_simulation::<2>(&c, "ok.toml").expect("build");
    assert_eq!(sim.particles.len(), 2);
    let fast = (0..2).find(|&i| sim.particles.id[i] == 0).unwrap();
    assert_eq!(sim.particles.u[fast], [0.1, 0.0]);
    for (block, key) in [
        (
            "file = \"fluid.csv\"\nmin = [0.0, 0.0]\nmax = [0.01, 0.01]",
            "block.0.file",
        ),
        ("file = \"missing.csv\"", "block.0.file"),
        (
            "file = \"fluid.csv\"\nvelocity = [1.0, 0.0]",
            "block.0.velocity",
        ),
    ] {
        std::fs::write(dir.join("bad.toml"), case(block)).unwrap();
        let e = load_case(&dir.join("bad.toml"), &[]).expect_err("must fail");
        assert_eq!(e.key.as_deref(), Some(key), "{e}");
    }
    std::fs::write(dir.join("fluid.csv"), "x,y,vx,vy\n0.0005,zero,0.1,0.0\n").unwrap();
    let c = load_case(&dir.join("ok.toml"), &[]).expect("load");
    match mph::setup::build_simulation::<2>(&c, "ok.toml") {
        Err(MphError::Input(e)) => {
            assert!(
                e.to_string().contains("fluid.csv") && e.to_string().contains("line 2"),
                "{e}"
            )
        }
        other => panic!("expected an input error, got {:?}", other.err()),
    }
}

// The command line: import, run and export-grid; a refused import exits with 2.
#[test]
fn import_and_export_grid_on_the_command_line() {
    let dir = temp_dir("cli");
    let mph = env!("CARGO_BIN_EXE_mph");
    let out = Command::new(mph)
        .args(["import", DATA, GRID, "--out"])
        .arg(dir.join("case"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let out = Command::new(mph)
        .args(["export-grid", "cases/dam_break_2d.toml", "--out"])
        .arg(dir.join("a.grid"))
        .args(NATIVE_SET.iter().take(3).flat_map(|s| ["--set", s]))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("a.grid")).unwrap(),
        std::fs::read_to_string(GRID).unwrap()
    );
    std::fs::write(dir.join("bad.data"), "Dt 0.001\nFoo 1\n").unwrap();
    let out = Command::new(mph)
        .arg("import")
        .arg(dir.join("bad.data"))
        .arg(GRID)
        .arg("--out")
        .arg(dir.join("bad"))
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("Foo"));
}

// A 2D state exported to `.grid` has a positive width on every axis (the reference 2D code
// divides its z-range into cells): x, y from the domain, z one spacing centred on the
// particles' layer at z = 0.
#[test]
fn exported_2d_grid_has_a_positive_width_on_every_axis() {
    let dir = temp_dir("zrange");
    let grid = export_grid(&ExportOptions {
        input: PathBuf::from("cases/dam_break_2d.toml"),
        overrides: NATIVE_SET.iter().take(3).map(|s| s.to_string()).collect(),
        out: dir.join("a.grid"),
        ..Default::default()
    })
    .expect("export");
    let parsed = parse_grid(
        &std::fs::read_to_string(dir.join("a.grid")).unwrap(),
        "a.grid",
    )
    .expect("parse");
    assert_eq!(parsed.dimension(), 2);
    for (k, [lo, hi]) in parsed.bounds.iter().enumerate() {
        assert!(hi - lo > 0.0, "axis {k}: [{lo}, {hi}]");
        assert!(
            parsed
                .particles
                .iter()
                .all(|p| p.x[k] >= *lo && p.x[k] < *hi),
            "axis {k}: a particle outside [{lo}, {hi})"
        );
    }
    assert_eq!(parsed.bounds[2], [-0.5 * grid.spacing, 0.5 * grid.spacing]);
    // The same holds without a [domain] (bounds from the particles' bounding box).
    let grid = export_grid(&ExportOptions {
        input: PathBuf::from("cases/dam_break_2d.toml"),
        overrides: vec!["spacing=4e-3".into()],
        out: dir.join("b.grid"),
        ..Default::default()
    })
    .expect("export without a domain");
    assert!(
        grid.bounds.iter().all(|[lo, hi]| hi > lo),
        "{:?}",
        grid.bounds
    );
}

// `.data` files as the reference reader takes them: CRLF line ends, `#` comment lines, and a
// repeated key whose last value counts (with a note saying so).
#[test]
fn data_files_with_crlf_comments_and_repeated_keys_import() {
    let data = std::fs::read_to_string(DATA).unwrap();
    let crlf = format!(
        "# a comment line\r\n{}\r\n#Dt 0.5\r\nDt 0.001\r\n",
        data.lines().collect::<Vec<_>>().join("\r\n")
    );
    assert!(crlf.contains("\r\n") && crlf.matches("Dt").count() == 3);
    let dir = temp_dir("crlf");
    std::fs::write(dir.join("p.data"), &crlf).unwrap();
    let summary = import(&dir.join("p.data"), Path::new(GRID), &dir.join("out")).expect("import");
    let case = load_case(&summary.case_path, &[]).expect("load");
    // The later `Dt 0.001` wins over the file's `Dt 0.002`; the commented `#Dt 0.5` is skipped.
    assert_eq!(case.time_step, 0.001);
    assert_eq!(case.end_time, 0.2);
    assert_eq!(case.materials[0].shear_viscosity, Some(10.0));
    assert_eq!(case.gravity, vec![0.0, -10.0]);
    assert!(
        summary
            .notes
            .iter()
            .any(|n| n.contains("Dt") && n.contains("last")),
        "{:?}",
        summary.notes
    );
    // Apart from Dt, the CRLF file gives the same case as the LF one.
    let lf = import(Path::new(DATA), Path::new(GRID), &dir.join("lf")).expect("import");
    let mut reference = load_case(&lf.case_path, &[]).expect("load");
    reference.time_step = 0.001;
    reference.name = case.name.clone();
    let strip = |c: &mph::case::Case| {
        let mut c = c.clone();
        for b in &mut c.blocks {
            b.file = b
                .file
                .as_ref()
                .map(|f| f.rsplit('/').next().unwrap().to_string());
        }
        c
    };
    assert_eq!(strip(&case), strip(&reference));
}

// `SurfaceTension`, `RadiusRatioA` and `InteractionRatio(TypeN)` map to the materials'
// `surface_tension`, `attraction_radius_ratio` and `[[wetting]]` (pairs with a ratio below 1);
// without them the reference defaults (3.5, ratios 1) hold.
#[test]
fn surface_tension_keys_are_imported() {
    let data = std::fs::read_to_string(DATA).unwrap();
    let dir = temp_dir("sigma");
    let with = data
        .replace(
            "SurfaceTension      0.0    0.0    0.0",
            "SurfaceTension      0.07   0.0    0.05",
        )
        .replace("RadiusRatioA        3.5", "RadiusRatioA        3.0")
        .replace(
            "InteractionRatio(Type0) 1.0 1.0 1.0",
            "InteractionRatio(Type0) 1.0 1.0 0.4",
        )
        .replace(
            "InteractionRatio(Type2) 1.0 1.0 1.0",
            "InteractionRatio(Type2) 0.4 1.0 1.0",
        );
    std::fs::write(dir.join("p.data"), &with).unwrap();
    let s = import(&dir.join("p.data"), Path::new(GRID), &dir.join("out")).expect("import");
    let case = load_case(&s.case_path, &[]).expect("load");
    let sigma: Vec<(String, f64)> = case
        .materials
        .iter()
        .map(|m| (m.name.clone(), m.surface_tension))
        .collect();
    assert_eq!(
        sigma,
        vec![("type0".to_string(), 0.07), ("type2".to_string(), 0.05)]
    );
    assert_eq!(case.attraction_radius_ratio, 3.0);
    assert_eq!(case.wetting.len(), 1);
    assert_eq!(case.wetting[0].materials, vec!["type0", "type2"]);
    assert_eq!(case.wetting[0].ratio, Some(0.4));
    assert_eq!(case.wetting_ratio(0, 1), 0.4);
    // The imported case builds, with surface tension on.
    let sim = mph::setup::build_simulation::<2>(&case, "p").expect("build");
    let a = sim.model.surface.as_ref().expect("surface tension on");
    assert!((a.radius - 3.0 * case.spacing).abs() < 1e-15);

    // Zero tension everywhere: the attraction keys have no effect and say so.
    let off = data
        .replace(
            "InteractionRatio(Type0) 1.0 1.0 1.0",
            "InteractionRatio(Type0) 1.0 1.0 0.4",
        )
        .replace(
            "InteractionRatio(Type2) 1.0 1.0 1.0",
            "InteractionRatio(Type2) 0.4 1.0 1.0",
        );
    std::fs::write(dir.join("q.data"), &off).unwrap();
    let s = import(&dir.join("q.data"), Path::new(GRID), &dir.join("off")).expect("import");
    let case = load_case(&s.case_path, &[]).expect("load");
    assert!(case.wetting.is_empty() && case.materials.iter().all(|m| m.surface_tension == 0.0));
    assert_eq!(case.attraction_radius_ratio, 3.5);
    assert!(
        s.notes.iter().any(|n| n.contains("InteractionRatio")),
        "{:?}",
        s.notes
    );
}

// A 3D pair imports into mph's recommended 3D solver (the shipped 3D case's: matrix-free
// operator, unsmoothed first transfer, the cycle's viscous operator within h_p, the
// quadratic guess), and the imported case runs bit-identically to the shipped case on the
// same particles and periodic box. With a contrast over the threshold it gets the
// assembled upper triangle that the contrast responses need.
#[test]
fn imported_3d_case_gets_the_recommended_3d_solver() {
    use mph::case::Coord;
    use mph::simulation::InitialGuess;
    use mph::solver::OperatorMode;
    let dir = temp_dir("three_d");
    let native_set = ["spacing=4e-3", "time_step=1e-3"];
    export_grid(&ExportOptions {
        input: PathBuf::from("cases/dam_break_3d.toml"),
        overrides: native_set.iter().map(|s| s.to_string()).collect(),
        out: dir.join("cube.grid"),
        ..Default::default()
    })
    .expect("export");
    let data = std::fs::read_to_string(DATA)
        .unwrap()
        .replace("Dt                  0.002", "Dt                  0.001")
        .replace("Gravity             0.0 -10.0 0.0", "Gravity 0.0 0.0 -10.0");
    std::fs::write(dir.join("cube.data"), &data).unwrap();
    let s = import(
        &dir.join("cube.data"),
        &dir.join("cube.grid"),
        &dir.join("case"),
    )
    .expect("import");
    assert_eq!(s.dimension, 3);
    let case = load_case(&s.case_path, &[]).expect("load");
    assert_eq!(case.solver.operator, OperatorMode::MatrixFree);
    assert_eq!(case.solver.initial_guess, InitialGuess::Quadratic);
    assert_eq!(case.multigrid.smooth_fine_transfer, Some(false));
    assert_eq!(case.multigrid.cycle_viscosity_radius_ratio, Some(1.75));

    // The shipped case on the imported box runs to the same bits.
    let domain = case.domain.as_ref().expect("a periodic box");
    let values = |c: &[Coord]| -> String {
        let v: Vec<String> = c
            .iter()
            .map(|c| match c {
                Coord::Value(v) => format!("{v:e}"),
                other => panic!("a number, not {other:?}"),
            })
            .collect();
        v.join(",")
    };
    let box_set = format!(
        "domain={{min=[{}],max=[{}],periodic=[true,true,true]}}",
        values(&domain.min),
        values(&domain.max)
    );
    let short = ["end_time=0.003", "output_interval=0"];
    run_case(&s.case_path, &dir.join("imported"), &short);
    let mut native: Vec<&str> = native_set.to_vec();
    native.extend_from_slice(&short);
    native.push(&box_set);
    native.push("verlet_skin_ratio=0.3");
    run_case(
        Path::new("cases/dam_break_3d.toml"),
        &dir.join("native"),
        &native,
    );
    let (a, b) = (
        physics_columns(&dir.join("imported")),
        physics_columns(&dir.join("native")),
    );
    assert_eq!(a.len(), 4);
    assert_eq!(a, b, "imported and native 3D runs differ");

    // Near-rigid fluid type 1 next to type 0: the contrast needs the assembled A.
    let contrast = data.replace(
        "ShearViscosity      10.0   10.0",
        "ShearViscosity      10.0   1.0e6",
    );
    assert_ne!(contrast, data);
    std::fs::write(dir.join("contrast.data"), &contrast).unwrap();
    let grid = std::fs::read_to_string(dir.join("cube.grid")).unwrap();
    // Half the fluid becomes type 1 (the grid's lines: `type x y z vx vy vz`).
    let mut fluid = 0;
    let relabelled: Vec<String> = grid
        .lines()
        .map(|l| {
            if l.starts_with("0 ") {
                fluid += 1;
                if fluid % 2 == 0 {
                    return format!("1{}", &l[1..]);
                }
            }
            l.to_string()
        })
        .collect();
    assert!(fluid > 0, "the grid lists fluid particles as type 0");
    std::fs::write(dir.join("two.grid"), relabelled.join("\n") + "\n").unwrap();
    let s = import(
        &dir.join("contrast.data"),
        &dir.join("two.grid"),
        &dir.join("c2"),
    )
    .expect("import");
    let case = load_case(&s.case_path, &[]).expect("load");
    assert_eq!(case.solver.operator, OperatorMode::AssembledUpper);
    assert_eq!(case.multigrid.precision, Some(mph::linalg::Precision::F32));
}
