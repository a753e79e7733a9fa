//! Loading, overriding and validating case files: every bad input must come back as an
//! `InputError` naming the right file and key, and nothing may panic.

use mph::case::{
    load_case, parse_case, resolve_coords, BlockKind, Case, Coord, InitialGuess, Method,
};
use mph::error::{InputError, MphError};
use mph::setup::build_simulation;
use proptest::prelude::*;
use proptest::test_runner::{Config, TestRunner};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicUsize, Ordering};

/// A small valid 2D case: a fluid column with a left wall and a floor, walls `t` thick.
/// Kept ASCII so that byte offsets are character boundaries for the mutation test.
const VALID: &str = r#"
dimension = 2
spacing = 1e-3
time_step = 1e-3
end_time = 0.2
gravity = [0.0, -10.0]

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
max = [0.02, 0.02]

[[block]]
kind = "wall"
material = "fluid"
min = ["-t", "-t"]
max = [0.0, 0.04]

[[block]]
kind = "wall"
material = "fluid"
min = [0.0, "-t"]
max = [0.06, 0.0]
"#;

/// A case file in its own temporary directory, removed on drop.
struct TempCase {
    dir: PathBuf,
    path: PathBuf,
}

impl TempCase {
    fn new(text: &str) -> Self {
        static COUNTER: AtomicUsize = AtomicUsize::new(0);
        let n = COUNTER.fetch_add(1, Ordering::Relaxed);
        let dir = crate::common::temp_dir("case-input", &n.to_string());
        std::fs::create_dir_all(&dir).expect("create temp dir");
        let path = dir.join("dam.toml");
        std::fs::write(&path, text).expect("write case file");
        Self { dir, path }
    }

    fn path(&self) -> &Path {
        &self.path
    }

    fn file(&self) -> String {
        self.path.display().to_string()
    }
}

impl Drop for TempCase {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.dir);
    }
}

fn sets(args: &[&str]) -> Vec<String> {
    args.iter().map(|s| s.to_string()).collect()
}

/// `VALID` with `from` replaced by `to`; `from` must occur (once or more; all are replaced).
fn edited(from: &str, to: &str) -> String {
    assert!(VALID.contains(from), "test bug: {from:?} not in VALID");
    VALID.replace(from, to)
}

/// `VALID` with the first occurrence of `from` replaced by `to`.
fn edited_once(from: &str, to: &str) -> String {
    assert!(VALID.contains(from), "test bug: {from:?} not in VALID");
    VALID.replacen(from, to, 1)
}

fn load_ok(text: &str, overrides: &[&str]) -> Case {
    let case = TempCase::new(text);
    match load_case(case.path(), &sets(overrides)) {
        Ok(c) => c,
        Err(e) => panic!("expected the case to load, got: {e}"),
    }
}

/// Where an error must point.
enum Origin {
    /// The case file itself.
    File,
    /// A `--set` override.
    Set,
}

/// Loads `text` with `overrides`, expects an error at `from` with `key`, and returns it.
fn load_err(text: &str, overrides: &[&str], from: Origin, key: Option<&str>) -> InputError {
    let case = TempCase::new(text);
    let err = match load_case(case.path(), &sets(overrides)) {
        Ok(c) => panic!("expected an error for key {key:?}, got a case: {c:?}"),
        Err(e) => e,
    };
    let file = match from {
        Origin::File => case.file(),
        Origin::Set => "--set".to_string(),
    };
    assert_eq!(err.file, file, "wrong file in: {err}");
    assert_eq!(err.key.as_deref(), key, "wrong key in: {err}");
    assert!(!err.message.is_empty());
    err
}

fn has(err: &InputError, needle: &str) {
    assert!(
        err.to_string().contains(needle),
        "expected {needle:?} in the message: {err}"
    );
}

// --- valid input -------------------------------------------------------------------------

#[test]
fn valid_case_loads_with_defaults() {
    let case = load_ok(VALID, &[]);
    assert_eq!(case.dimension, 2);
    assert_eq!(case.spacing, 1e-3);
    assert_eq!(case.gravity, vec![0.0, -10.0]);
    assert_eq!(case.output_interval, 0.0);
    assert_eq!(case.pressure_radius_ratio, 1.75);
    assert_eq!(case.viscosity_radius_ratio, 3.5);
    assert_eq!(case.wall_layers, 4);
    assert_eq!(case.solver.method, Method::JacobiCg);
    assert_eq!(case.solver.tolerance, 1e-6);
    assert_eq!(case.solver.max_iterations, 20_000);
    assert_eq!(case.solver.initial_guess, InitialGuess::Previous);
    assert!(case.domain.is_none());
    assert_eq!(case.materials.len(), 1);
    assert_eq!(case.materials[0].bulk_modulus, 1e6);
    assert_eq!(case.blocks.len(), 3);
    assert_eq!(case.blocks[0].kind, BlockKind::Fluid);
    assert_eq!(case.blocks[1].kind, BlockKind::Wall);
    assert_eq!(case.blocks[1].min, vec![Coord::Expr("-t".into()); 2]);
}

#[test]
fn wall_thickness_and_display_name() {
    let case = load_ok(VALID, &[]);
    assert!((case.wall_thickness() - 4e-3).abs() < 1e-15);
    assert_eq!(
        case.display_name(Path::new("cases/dam_break_2d.toml")),
        "dam_break_2d"
    );
    let named = load_ok(VALID, &["name=my_run"]);
    assert_eq!(
        named.display_name(Path::new("cases/dam_break_2d.toml")),
        "my_run"
    );
    // A bare value that reads as another TOML type is taken as text where a string is wanted.
    let numeric = load_ok(VALID, &["name=2024"]);
    assert_eq!(numeric.name.as_deref(), Some("2024"));
}

#[test]
fn to_toml_string_round_trips() {
    let extra = format!(
        "name = \"round\"\n{VALID}\n[domain]\nmin = [\"-t\", -0.01]\nmax = [0.1, \"0.05 + 2*t\"]\nperiodic = [true, false]\n"
    );
    let extra = extra.replace(
        "max = [0.06, 0.0]",
        "max = [0.06, 0.0]\nvelocity = [0.5, 0.0]\nangular_velocity = [2.0]\ncenter = [0.03, \"-0.5t\"]",
    );
    let case = load_ok(&extra, &["solver.method=cg", "output_interval=0.01"]);
    assert!(case.domain.is_some() && case.blocks[2].center.is_some());
    let text = case.to_toml_string();
    let again = match parse_case(&text, "case.toml", &[]) {
        Ok(c) => c,
        Err(e) => panic!("case.toml does not load: {e}\n{text}"),
    };
    assert_eq!(again, case);
    // Defaults are written out, so case.toml is complete on its own.
    assert!(text.contains("pressure_radius_ratio") && text.contains("tolerance"));

    let plain = load_ok(VALID, &[]);
    let file = TempCase::new(&plain.to_toml_string());
    assert_eq!(load_case(file.path(), &[]), Ok(plain));
}

// --- overrides ---------------------------------------------------------------------------

#[test]
fn override_spacing_and_time_step() {
    let case = load_ok(
        VALID,
        &["spacing=5e-4", "time_step = 5e-4", "end_time=0.01"],
    );
    assert_eq!(case.spacing, 5e-4);
    assert_eq!(case.time_step, 5e-4);
    assert_eq!(case.end_time, 0.01);
    assert!((case.wall_thickness() - 2e-3).abs() < 1e-15);
}

#[test]
fn override_solver_method_as_bare_and_quoted_string() {
    assert_eq!(
        load_ok(VALID, &["solver.method=cg"]).solver.method,
        Method::Cg
    );
    assert_eq!(
        load_ok(VALID, &["solver.method=\"cg\""]).solver.method,
        Method::Cg
    );
}

#[test]
fn override_creates_missing_solver_table() {
    assert!(!VALID.contains("[solver]"));
    let case = load_ok(VALID, &["solver.tolerance=1e-9"]);
    assert_eq!(case.solver.tolerance, 1e-9);
    assert_eq!(case.solver.method, Method::JacobiCg);
}

#[test]
fn override_block_velocity_and_array_entries() {
    let case = load_ok(VALID, &["block.0.velocity=[1.0, 0.0]"]);
    assert_eq!(case.blocks[0].velocity, Some(vec![1.0, 0.0]));
    let case = load_ok(VALID, &["gravity.1=-9.81", "material.0.density=998"]);
    assert_eq!(case.gravity, vec![0.0, -9.81]);
    assert_eq!(case.materials[0].density, 998.0);
    // Later overrides win.
    assert_eq!(
        load_ok(VALID, &["spacing=2e-3", "spacing=3e-3"]).spacing,
        3e-3
    );
}

// --- unreadable or malformed input -------------------------------------------------------

#[test]
fn missing_file() {
    let path = std::env::temp_dir().join("mph-case-input-no-such-dir/missing.toml");
    let err = load_case(&path, &[]).expect_err("a missing file is an error");
    assert_eq!(err.file, path.display().to_string());
    assert_eq!(err.key, None);
    assert!(err.message.contains("cannot read"), "{err}");
}

#[test]
fn invalid_toml_reports_line_and_column() {
    let err = load_err(
        &edited("end_time = 0.2", "end_time = = 0.2"),
        &[],
        Origin::File,
        None,
    );
    has(&err, "line 5");
    has(&err, "column");
}

#[test]
fn missing_required_key() {
    load_err(
        &edited("time_step = 1e-3\n", ""),
        &[],
        Origin::File,
        Some("time_step"),
    );
    let err = load_err(
        &edited_once("kind = \"wall\"\n", ""),
        &[],
        Origin::File,
        Some("block.1.kind"),
    );
    has(&err, "missing field");
}

#[test]
fn unknown_top_level_key() {
    let err = load_err(
        &format!("spacingg = 1.0\n{VALID}"),
        &[],
        Origin::File,
        Some("spacingg"),
    );
    has(&err, "unknown field");
}

#[test]
fn unknown_key_in_block_names_its_index() {
    let text = edited("max = [0.06, 0.0]", "max = [0.06, 0.0]\ncolour = \"red\"");
    load_err(&text, &[], Origin::File, Some("block.2.colour"));
}

#[test]
fn wrong_type_in_file() {
    let err = load_err(
        &edited_once("kind = \"wall\"", "kind = \"solid\""),
        &[],
        Origin::File,
        Some("block.1.kind"),
    );
    has(&err, "solid");
    load_err(
        &edited("dimension = 2", "dimension = \"2\""),
        &[],
        Origin::File,
        Some("dimension"),
    );
    load_err(
        &edited("density = 1000.0", "density = true"),
        &[],
        Origin::File,
        Some("material.0.density"),
    );
}

#[test]
fn unknown_key_via_set() {
    let err = load_err(VALID, &["spacingg=1e-3"], Origin::Set, Some("spacingg"));
    has(&err, "unknown field");
    load_err(
        VALID,
        &["solver.methd=cg"],
        Origin::Set,
        Some("solver.methd"),
    );
    load_err(
        VALID,
        &["block.1.colour=red"],
        Origin::Set,
        Some("block.1.colour"),
    );
}

#[test]
fn malformed_set_without_equals() {
    let err = load_err(VALID, &["spacing"], Origin::Set, Some("spacing"));
    has(&err, "KEY=VALUE");
    load_err(VALID, &["=1"], Origin::Set, None);
    load_err(
        VALID,
        &["solver..method=cg"],
        Origin::Set,
        Some("solver..method"),
    );
}

#[test]
fn wrong_type_via_set() {
    let err = load_err(VALID, &["spacing=abc"], Origin::Set, Some("spacing"));
    has(&err, "abc");
    load_err(VALID, &["solver=cg"], Origin::Set, Some("solver"));
    load_err(
        VALID,
        &["block.0.velocity=fast"],
        Origin::Set,
        Some("block.0.velocity"),
    );
    load_err(
        VALID,
        &["solver.max_iterations=-5"],
        Origin::Set,
        Some("solver.max_iterations"),
    );
}

#[test]
fn bad_paths_via_set() {
    let err = load_err(
        VALID,
        &["block.3.velocity=[1.0, 0.0]"],
        Origin::Set,
        Some("block.3.velocity"),
    );
    has(&err, "out of range");
    load_err(
        VALID,
        &["block.x.kind=wall"],
        Origin::Set,
        Some("block.x.kind"),
    );
    load_err(
        VALID,
        &["spacing.value=1"],
        Origin::Set,
        Some("spacing.value"),
    );
    load_err(
        VALID,
        &["domain.0.min=1"],
        Origin::Set,
        Some("domain.0.min"),
    );
}

// --- non-physical values -----------------------------------------------------------------

#[test]
fn bad_spacing_time_step_end_time() {
    for key in ["spacing", "time_step", "end_time"] {
        for bad in ["0.0", "-1e-3", "nan", "inf", "-inf"] {
            let err = load_err(VALID, &[&format!("{key}={bad}")], Origin::Set, Some(key));
            has(&err, "> 0");
        }
    }
    load_err(
        &edited("spacing = 1e-3", "spacing = 0.0"),
        &[],
        Origin::File,
        Some("spacing"),
    );
    load_err(
        &edited("time_step = 1e-3", "time_step = -1e-3"),
        &[],
        Origin::File,
        Some("time_step"),
    );
    let err = load_err(
        &edited("end_time = 0.2", "end_time = nan"),
        &[],
        Origin::File,
        Some("end_time"),
    );
    has(&err, "NaN");
    load_err(
        VALID,
        &["output_interval=-1"],
        Origin::Set,
        Some("output_interval"),
    );
    load_err(VALID, &["dimension=4"], Origin::Set, Some("dimension"));
}

#[test]
fn bad_density_and_viscosity() {
    for bad in ["0.0", "-1000.0", "nan", "inf"] {
        let text = edited("density = 1000.0", &format!("density = {bad}"));
        load_err(&text, &[], Origin::File, Some("material.0.density"));
    }
    let text = edited("shear_viscosity = 10.0", "shear_viscosity = -10.0");
    let err = load_err(&text, &[], Origin::File, Some("material.0.shear_viscosity"));
    has(&err, "-10.0");
    load_err(
        VALID,
        &["material.0.bulk_viscosity=-1"],
        Origin::Set,
        Some("material.0.bulk_viscosity"),
    );
    load_err(
        VALID,
        &["material.0.bulk_modulus=nan"],
        Origin::Set,
        Some("material.0.bulk_modulus"),
    );
    // Zero viscosity and bulk modulus are allowed.
    load_ok(
        VALID,
        &["material.0.shear_viscosity=0", "material.0.bulk_modulus=0"],
    );
}

#[test]
fn radius_ratio_below_one() {
    let err = load_err(
        VALID,
        &["pressure_radius_ratio=0.9"],
        Origin::Set,
        Some("pressure_radius_ratio"),
    );
    has(&err, "0.9");
    let text = format!("viscosity_radius_ratio = 0.5\n{VALID}");
    load_err(&text, &[], Origin::File, Some("viscosity_radius_ratio"));
}

#[test]
fn verlet_skin_ratio_out_of_range() {
    for bad in ["-0.1", "2.5", "nan"] {
        let err = load_err(
            VALID,
            &[&format!("verlet_skin_ratio={bad}")],
            Origin::Set,
            Some("verlet_skin_ratio"),
        );
        has(&err, "[0, 2]");
    }
    let case = load_ok(VALID, &["verlet_skin_ratio=0"]);
    assert_eq!(case.verlet_skin_ratio, 0.0);
    assert_eq!(load_ok(VALID, &[]).verlet_skin_ratio, 0.3);
}

#[test]
fn bad_solver_settings() {
    let err = load_err(
        VALID,
        &["solver.method=mgcgx"],
        Origin::Set,
        Some("solver.method"),
    );
    has(&err, "mgcgx");
    has(&err, "jacobi-cg");
    let text = format!("{VALID}\n[solver]\nmethod = \"amg\"\n");
    load_err(&text, &[], Origin::File, Some("solver.method"));
    for bad in ["0", "1", "-1e-6", "nan"] {
        load_err(
            VALID,
            &[&format!("solver.tolerance={bad}")],
            Origin::Set,
            Some("solver.tolerance"),
        );
    }
    load_err(
        VALID,
        &["solver.max_iterations=0"],
        Origin::Set,
        Some("solver.max_iterations"),
    );
    load_err(
        VALID,
        &["solver.initial_guess=random"],
        Origin::Set,
        Some("solver.initial_guess"),
    );
}

#[test]
fn materials_must_exist_and_be_unique() {
    let text = edited_once(
        "material = \"fluid\"\nmin = [0.0, \"-t\"]",
        "material = \"steel\"\nmin = [0.0, \"-t\"]",
    );
    let err = load_err(&text, &[], Origin::File, Some("block.2.material"));
    has(&err, "steel");
    let twice = VALID.replacen(
        "[[block]]",
        "[[material]]\nname = \"fluid\"\ndensity = 1.0\nshear_viscosity = 0.0\nbulk_viscosity = 0.0\nbulk_modulus = 0.0\n\n[[block]]",
        1,
    );
    load_err(&twice, &[], Origin::File, Some("material.1.name"));
}

#[test]
fn no_fluid_block() {
    let text = edited_once("kind = \"fluid\"", "kind = \"wall\"");
    let err = load_err(&text, &[], Origin::File, Some("block"));
    has(&err, "fluid");
    load_err(VALID, &["block.0.kind=wall"], Origin::File, Some("block"));
}

#[test]
fn min_not_below_max() {
    let err = load_err(
        &edited("max = [0.02, 0.02]", "max = [0.0, 0.02]"),
        &[],
        Origin::File,
        Some("block.0.min"),
    );
    has(&err, "axis 0");
    load_err(
        VALID,
        &["block.1.max=[\"-t\", 0.04]"],
        Origin::Set,
        Some("block.1.min"),
    );
    // Coordinates follow the wall thickness: with 0 layers the walls are empty.
    load_err(VALID, &["wall_layers=0"], Origin::File, Some("block.1.min"));
}

#[test]
fn wrong_array_lengths() {
    let err = load_err(
        &edited("gravity = [0.0, -10.0]", "gravity = [0.0, -10.0, 0.0]"),
        &[],
        Origin::File,
        Some("gravity"),
    );
    has(&err, "2 entries");
    load_err(
        &edited("min = [0.0, 0.0]", "min = [0.0, 0.0, 0.0]"),
        &[],
        Origin::File,
        Some("block.0.min"),
    );
    load_err(
        VALID,
        &["block.2.max=[0.06]"],
        Origin::Set,
        Some("block.2.max"),
    );
    load_err(
        VALID,
        &["block.0.velocity=[1.0]"],
        Origin::Set,
        Some("block.0.velocity"),
    );
    load_err(VALID, &["gravity=[0.0, nan]"], Origin::Set, Some("gravity"));
}

#[test]
fn bad_coordinate_strings() {
    let err = load_err(
        &edited("min = [\"-t\", \"-t\"]", "min = [\"-t\", \"-x\"]"),
        &[],
        Origin::File,
        Some("block.1.min"),
    );
    has(&err, "\"-x\"");
    load_err(
        &edited("min = [0.0, 0.0]", "min = [0.0, true]"),
        &[],
        Origin::File,
        // The entry itself: a type error is located by serde down to the array index.
        Some("block.0.min.1"),
    );
}

#[test]
fn wall_only_keys() {
    let text = edited(
        "max = [0.02, 0.02]",
        "max = [0.02, 0.02]\nangular_velocity = [1.0]",
    );
    load_err(&text, &[], Origin::File, Some("block.0.angular_velocity"));
    load_err(
        VALID,
        &["block.0.center=[0.0, 0.0]"],
        Origin::Set,
        Some("block.0.center"),
    );
    load_err(
        VALID,
        &["block.1.angular_velocity=[1.0, 0.0, 0.0]"],
        Origin::Set,
        Some("block.1.angular_velocity"),
    );
    load_err(
        VALID,
        &["block.1.center=[0.0]"],
        Origin::Set,
        Some("block.1.center"),
    );
    load_ok(
        VALID,
        &[
            "block.1.angular_velocity=[1.0]",
            "block.1.center=[0.0, \"-t\"]",
        ],
    );
}

#[test]
fn domain_checks() {
    let with = |domain: &str| format!("{VALID}\n[domain]\n{domain}\n");
    load_ok(
        &with("min = [\"-t\", \"-t\"]\nmax = [0.1, 0.1]\nperiodic = [true, false]"),
        &[],
    );
    load_err(
        &with("min = [0.0, 0.0]\nmax = [0.1, 0.0]"),
        &[],
        Origin::File,
        Some("domain.min"),
    );
    load_err(
        &with("min = [0.0]\nmax = [0.1, 0.1]"),
        &[],
        Origin::File,
        Some("domain.min"),
    );
    load_err(
        &with("min = [0.0, 0.0]\nmax = [0.1, 0.1]\nperiodic = [true]"),
        &[],
        Origin::File,
        Some("domain.periodic"),
    );
    load_err(
        &with("min = [0.0, 0.0]\nmax = [0.1, 0.1]\nwrap = true"),
        &[],
        Origin::File,
        Some("domain.wrap"),
    );
}

#[test]
fn blocks_outside_the_domain() {
    // The left wall starts at x = -t, outside a domain starting at 0.
    let text = format!("{VALID}\n[domain]\nmin = [0.0, \"-t\"]\nmax = [0.1, 0.1]\n");
    let err = load_err(&text, &[], Origin::File, Some("block.1.min"));
    has(&err, "outside the [domain] on axis 0");
    // Moving the fluid block's top above the domain is blamed on the override.
    let text = format!("{VALID}\n[domain]\nmin = [\"-t\", \"-t\"]\nmax = [0.1, 0.1]\n");
    load_ok(&text, &[]);
    let err = load_err(
        &text,
        &["block.0.max=[0.02, 0.2]"],
        Origin::Set,
        Some("block.0.max"),
    );
    has(&err, "axis 1");
}

#[test]
fn bad_guards_and_solver_failure_policy() {
    load_ok(
        VALID,
        &[
            "guards.action=warn",
            "guards.cfl_limit=0.5",
            "guards.wall_distance=0",
            "solver.on_solver_failure=continue",
        ],
    );
    let err = load_err(
        VALID,
        &["solver.on_solver_failure=retry"],
        Origin::Set,
        Some("solver.on_solver_failure"),
    );
    has(&err, "continue");
    load_err(
        VALID,
        &["guards.action=ignore"],
        Origin::Set,
        Some("guards.action"),
    );
    for bad in ["0", "-1", "nan", "inf"] {
        load_err(
            VALID,
            &[&format!("guards.cfl_limit={bad}")],
            Origin::Set,
            Some("guards.cfl_limit"),
        );
    }
    for bad in ["-0.1", "1.0", "nan"] {
        load_err(
            VALID,
            &[&format!("guards.wall_distance={bad}")],
            Origin::Set,
            Some("guards.wall_distance"),
        );
    }
    load_err(
        VALID,
        &["guards.domain_margin=-1"],
        Origin::Set,
        Some("guards.domain_margin"),
    );
    let text = format!("{VALID}\n[guards]\ncfl = 1.0\n");
    load_err(&text, &[], Origin::File, Some("guards.cfl"));
}

// --- pre-flight checks of the set-up -----------------------------------------------------

/// Loads and builds `text`; the InputError of either stage, or None if it builds.
fn setup_err(text: &str, overrides: &[&str]) -> Option<InputError> {
    let case = match parse_case(text, "case.toml", &sets(overrides)) {
        Ok(c) => c,
        Err(e) => return Some(e),
    };
    match build_simulation::<2>(&case, "case.toml") {
        Ok(_) => None,
        Err(MphError::Input(e)) => Some(e),
        Err(e) => panic!("expected an input error, got {e}"),
    }
}

#[test]
fn fluid_overlapping_a_wall_is_refused_before_the_run() {
    assert_eq!(setup_err(VALID, &[]), None);
    // The fluid column shifted 2 mm into the left wall: lattice points coincide.
    let err = setup_err(VALID, &["block.0.min=[-0.002, 0.0]"]).expect("refused");
    assert_eq!(err.key.as_deref(), Some("block.0"));
    has(&err, "overlaps wall block 1");
    has(&err, "spacings apart");
    // Two fluid blocks on top of each other.
    let twice = VALID.replacen(
        "[[block]]",
        "[[block]]\nkind = \"fluid\"\nmaterial = \"fluid\"\nmin = [0.01, 0.01]\nmax = [0.03, 0.03]\n\n[[block]]",
        1,
    );
    let err = setup_err(&twice, &[]).expect("refused");
    has(&err, "overlaps fluid block");
}

#[test]
fn a_case_larger_than_the_machine_is_refused_without_allocating() {
    let t0 = std::time::Instant::now();
    // 4e10 fluid particles: terabytes. Counting them must not generate them.
    let err = setup_err(VALID, &["spacing=1e-7"]).expect("refused");
    assert!(t0.elapsed().as_secs_f64() < 5.0, "refused fast");
    assert_eq!(err.key.as_deref(), Some("spacing"));
    has(&err, "GB");
    // Absurdly many particles (1e20): no overflow, still refused with an estimate.
    let err = setup_err(VALID, &["spacing=1e-12"]).expect("refused");
    has(&err, "GB");
    let est = mph::preflight::memory_estimate(4e10, 1e6, 2, 3.5, 1.75);
    assert!(est > 1e13, "estimate {est}");
}

// --- coordinates -------------------------------------------------------------------------

#[test]
fn coord_resolve_examples() {
    let t = 0.004;
    let resolve = |s: &str| Coord::Expr(s.to_string()).resolve(t);
    let close = |a: f64, b: f64| (a - b).abs() < 1e-15;
    assert!(close(resolve("-t").unwrap(), -t));
    assert!(close(resolve("t").unwrap(), t));
    assert!(close(resolve("2t").unwrap(), 2.0 * t));
    assert!(close(resolve("0.06+t").unwrap(), 0.06 + t));
    assert!(close(resolve("0.04-2t").unwrap(), 0.04 - 2.0 * t));
    assert!(close(resolve("0.04 - 2*t").unwrap(), 0.04 - 2.0 * t));
    assert!(close(resolve(" -0.5 + 1.5 * t ").unwrap(), -0.5 + 1.5 * t));
    assert!(close(resolve("1e-3").unwrap(), 1e-3));
    assert!(close(resolve("1e-3+t").unwrap(), 1e-3 + t));
    assert_eq!(Coord::Value(0.25).resolve(t), Ok(0.25));
    for bad in [
        "", " ", "x", "t+", "t2", "2*", "*t", "0.06+", "--t", "1+2", "t+t", "nan", "1e", "2et",
        "0.1+*t",
    ] {
        let err = resolve(bad).expect_err(bad);
        assert!(err.contains(&format!("\"{bad}\"")), "{err}");
    }
    let coords = [Coord::Value(1.0), Coord::Expr("1-t".into())];
    assert_eq!(resolve_coords(&coords, 0.5), Ok(vec![1.0, 0.5]));
    let err = resolve_coords(&[Coord::Value(1.0), Coord::Expr("q".into())], 0.5).unwrap_err();
    assert!(err.contains("entry 1"), "{err}");
}

// --- nothing panics ----------------------------------------------------------------------

/// Characters that make TOML and coordinate strings interesting.
const ALPHABET: &str = "[a-z0-9t\\[\\]{}=\"'.,+*#_\\- \n\u{e9}]{0,12}";

#[test]
fn mutated_case_text_never_panics() {
    let file = TempCase::new(VALID);
    let mut runner = TestRunner::new(Config {
        cases: 512,
        ..Config::default()
    });
    let strategy = (0..VALID.len(), 0usize..24, ALPHABET);
    let result = runner.run(&strategy, |(start, len, insert)| {
        let mut text = VALID.to_string();
        text.replace_range(start..(start + len).min(VALID.len()), &insert);
        std::fs::write(file.path(), &text).expect("rewrite case file");
        if let Ok(case) = load_case(file.path(), &[]) {
            prop_assert_eq!(parse_case(&case.to_toml_string(), "x", &[]), Ok(case));
        }
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
}

/// Values that break cases in every way a user does: negative, zero, NaN, huge, tiny, wrong
/// types, unknown names.
const BAD_VALUES: &[&str] = &[
    "-1.0",
    "0",
    "0.0",
    "nan",
    "inf",
    "-inf",
    "1e300",
    "1e-300",
    "1e-5",
    "2",
    "3",
    "\"x\"",
    "\"t\"",
    "true",
    "[]",
    "[0.0]",
    "[1.0, 2.0, 3.0]",
    "[\"-t\", \"nan\"]",
    "{}",
    "\"wall\"",
    "\"fluid\"",
    "\"cg\"",
    "-0.02",
    "0.5",
    "1e-9",
];

/// Every `key = value` line of a case with its value replaced by one of [`BAD_VALUES`], or
/// deleted; several at once. Loading and building the result must give a case or an input
/// error, never a panic. (Cases that would generate more than 2e5 particles are only loaded:
/// building them would be slow, not wrong.)
#[test]
fn mutated_values_never_panic_in_load_or_setup() {
    let lines: Vec<&str> = VALID.lines().collect();
    let assignments: Vec<usize> = (0..lines.len())
        .filter(|&i| lines[i].contains(" = "))
        .collect();
    let mut runner = TestRunner::new(Config {
        cases: 128,
        ..Config::default()
    });
    let edit = (
        prop::sample::select(assignments),
        prop::option::weighted(0.85, prop::sample::select(BAD_VALUES)),
    );
    let strategy = prop::collection::vec(edit, 1..4);
    let result = runner.run(&strategy, |edits| {
        let mut lines: Vec<String> = lines.iter().map(|l| l.to_string()).collect();
        for (i, value) in edits {
            lines[i] = match value {
                Some(v) => {
                    let key = lines[i].split(" = ").next().unwrap_or("").to_string();
                    format!("{key} = {v}")
                }
                None => String::new(),
            };
        }
        let text = lines.join("\n");
        let outcome = std::panic::catch_unwind(|| {
            let case = match parse_case(&text, "case.toml", &[]) {
                Ok(c) => c,
                Err(e) => return Err(e.to_string()),
            };
            let t = case.wall_thickness();
            let mut n = 0.0;
            for b in &case.blocks {
                if let (Ok(lo), Ok(hi)) = (
                    mph::case::resolve_coords(&b.min, t),
                    mph::case::resolve_coords(&b.max, t),
                ) {
                    n += mph::preflight::box_count(&lo, &hi, case.spacing);
                }
            }
            if n > 2e5 {
                return Ok(());
            }
            let built = match case.dimension {
                2 => build_simulation::<2>(&case, "case.toml").map(drop),
                _ => build_simulation::<3>(&case, "case.toml").map(drop),
            };
            match built {
                Ok(()) => Ok(()),
                Err(MphError::Input(e)) => Err(e.to_string()),
                // Bad input must be exit 2, whatever stage finds it.
                Err(e) => Err(format!("NOT AN INPUT ERROR: {e}")),
            }
        });
        prop_assert!(outcome.is_ok(), "panicked on:\n{}", text);
        if let Ok(Err(message)) = outcome {
            prop_assert!(
                !message.is_empty() && !message.starts_with("NOT AN INPUT ERROR"),
                "{} on:\n{}",
                message,
                text
            );
        }
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
}

fn override_strategy() -> impl Strategy<Value = String> {
    let part = prop::sample::select(vec![
        "spacing",
        "solver",
        "method",
        "tolerance",
        "block",
        "material",
        "0",
        "1",
        "2",
        "3",
        "x",
        "velocity",
        "min",
        "max",
        "name",
        "gravity",
        "domain",
        "periodic",
        "kind",
        "center",
    ]);
    let value = prop_oneof![
        prop::sample::select(vec![
            "5e-4",
            "abc",
            "[1.0, 0.0]",
            "true",
            "\"cg\"",
            "cg",
            "{ a = 1 }",
            "-1",
            "nan",
            "inf",
            "[\"-t\", 1]",
            "",
            "[[1]]",
            "1979-05-27",
            "wall",
            "fluid",
            "[0.0, \"0.06+t\"]",
        ])
        .prop_map(str::to_string),
        ALPHABET.prop_map(|s| s),
    ];
    (
        prop::collection::vec(part, 1..4),
        prop::bool::weighted(0.9),
        value,
    )
        .prop_map(|(parts, with_eq, value)| {
            let key = parts.join(".");
            if with_eq {
                format!("{key}={value}")
            } else {
                key
            }
        })
}

#[test]
fn random_overrides_never_panic() {
    let file = TempCase::new(VALID);
    let mut runner = TestRunner::new(Config {
        cases: 512,
        ..Config::default()
    });
    let strategy = prop::collection::vec(override_strategy(), 0..4);
    let result = runner.run(&strategy, |overrides| {
        match load_case(file.path(), &overrides) {
            Ok(case) => {
                prop_assert_eq!(parse_case(&case.to_toml_string(), "x", &[]), Ok(case));
            }
            Err(e) => prop_assert!(!e.message.is_empty() && !e.file.is_empty()),
        }
        Ok(())
    });
    if let Err(e) = result {
        panic!("{e}");
    }
}

proptest! {
    /// Random strings never panic `Coord::resolve`, and `a + k*t` reads back as such.
    #[test]
    fn coord_resolve_total(s in "[-+*t0-9.e ]{0,10}", a in -10.0f64..10.0, k in 0.0f64..5.0) {
        let _ = Coord::Expr(s).resolve(0.1);
        let text = format!("{a} + {k}*t");
        let v = Coord::Expr(text.clone()).resolve(0.1);
        prop_assert!(matches!(v, Ok(x) if (x - (a + k * 0.1)).abs() < 1e-9), "{} -> {:?}", text, v);
    }
}

#[test]
fn multigrid_rebuild_interval_must_be_at_least_one() {
    let err = load_err(
        VALID,
        &["multigrid.rebuild_interval=0"],
        Origin::Set,
        Some("multigrid.rebuild_interval"),
    );
    has(&err, "at least 1");
    let case = load_ok(VALID, &["multigrid.rebuild_interval=3"]);
    assert_eq!(case.multigrid.rebuild_interval, Some(3));
}
