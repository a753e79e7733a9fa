//! The named choices of a case (`solver.method`, `solver.initial_guess`,
//! `solver.on_solver_failure`, `guards.action`) are serde enums: an unknown name is refused by
//! the deserialiser alone, naming the key (in the file or on `--set`) and listing the allowed
//! names, and the resolved `case.toml` of a run writes the same names and loads back.

use crate::common::{mph, temp_dir};
use mph::case::{parse_case, GuardAction, InitialGuess, Method, OnSolverFailure};

/// A small valid 2D case.
const VALID: &str = r#"
dimension = 2
spacing = 2e-3
time_step = 1e-3
end_time = 0.002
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

/// Each key with a value it must refuse and every name it accepts.
const KEYS: &[(&str, &str, &str, &[&str])] = &[
    (
        "solver",
        "method",
        "amg",
        &["cg", "jacobi-cg", "mgcg", "sa-cheb-mgcg", "patch-mgcg"],
    ),
    (
        "solver",
        "initial_guess",
        "random",
        &["previous", "zero", "extrapolate", "quadratic"],
    ),
    (
        "solver",
        "on_solver_failure",
        "retry",
        &["stop", "continue"],
    ),
    ("guards", "action", "ignore", &["stop", "warn"]),
];

fn assert_names_key_and_values(message: &str, key: &str, bad: &str, allowed: &[&str]) {
    assert!(message.contains(key), "names the key {key}: {message}");
    assert!(
        message.contains(bad),
        "names the bad value {bad}: {message}"
    );
    for name in allowed {
        assert!(
            message.contains(&format!("`{name}`")),
            "lists the allowed value {name}: {message}"
        );
    }
}

/// The file's own table with one bad value, and the same value given by `--set`.
#[test]
fn unknown_names_are_input_errors_naming_key_and_allowed_values() {
    for &(table, field, bad, allowed) in KEYS {
        let key = format!("{table}.{field}");
        let text = format!("{VALID}\n[{table}]\n{field} = \"{bad}\"\n");
        let e = parse_case(&text, "case.toml", &[]).expect_err(&key);
        assert_eq!(e.file, "case.toml", "{e}");
        assert_eq!(e.key.as_deref(), Some(key.as_str()), "{e}");
        assert_names_key_and_values(&e.to_string(), &key, bad, allowed);

        let e = parse_case(VALID, "case.toml", &[format!("{key}={bad}")]).expect_err(&key);
        assert_eq!(e.file, "--set", "{e}");
        assert_eq!(e.key.as_deref(), Some(key.as_str()), "{e}");
        assert_names_key_and_values(&e.to_string(), &key, bad, allowed);
    }
}

/// A bare non-string value on `--set` (`solver.method=5`) is read as the name "5", so the
/// error is the same unknown-name error listing the allowed values.
#[test]
fn a_number_for_a_name_is_reported_as_an_unknown_name() {
    let e = parse_case(VALID, "case.toml", &["solver.method=5".into()]).unwrap_err();
    assert_eq!(e.file, "--set", "{e}");
    assert_eq!(e.key.as_deref(), Some("solver.method"), "{e}");
    assert_names_key_and_values(&e.to_string(), "solver.method", "5", &["cg", "mgcg"]);
}

#[test]
fn every_name_is_accepted_bare_and_quoted() {
    for &(table, field, _, allowed) in KEYS {
        for name in allowed {
            for value in [name.to_string(), format!("\"{name}\"")] {
                let set = format!("{table}.{field}={value}");
                parse_case(VALID, "case.toml", std::slice::from_ref(&set))
                    .unwrap_or_else(|e| panic!("{set}: {e}"));
            }
        }
    }
    let case = parse_case(
        VALID,
        "case.toml",
        &[
            "solver.method=cg".into(),
            "solver.initial_guess=quadratic".into(),
            "solver.on_solver_failure=continue".into(),
            "guards.action=warn".into(),
        ],
    )
    .unwrap();
    assert_eq!(case.solver.method, Method::Cg);
    assert_eq!(case.solver.initial_guess, InitialGuess::Quadratic);
    assert_eq!(case.solver.on_solver_failure, OnSolverFailure::Continue);
    assert_eq!(case.guards.action, GuardAction::Warn);
}

#[test]
fn defaults_are_the_documented_ones() {
    let case = parse_case(VALID, "case.toml", &[]).unwrap();
    assert_eq!(case.solver.method, Method::JacobiCg);
    assert_eq!(case.solver.initial_guess, InitialGuess::Previous);
    assert_eq!(case.solver.on_solver_failure, OnSolverFailure::Stop);
    assert_eq!(case.guards.action, GuardAction::Stop);
}

/// The resolved case writes the same strings a case file uses, and reads back equal, for
/// every value of every key.
#[test]
fn resolved_case_writes_the_names_and_round_trips() {
    for &(table, field, _, allowed) in KEYS {
        for name in allowed {
            let case =
                parse_case(VALID, "case.toml", &[format!("{table}.{field}={name}")]).unwrap();
            let text = case.to_toml_string();
            let line = format!("{field} = \"{name}\"");
            assert!(text.contains(&line), "{line} in:\n{text}");
            let back = parse_case(&text, "case.toml", &[]).unwrap();
            assert_eq!(back, case);
        }
    }
}

#[test]
fn cli_unknown_name_is_exit_2_naming_key_and_values_for_file_and_set() {
    let dir = temp_dir("typed_config", "cli_unknown");
    std::fs::create_dir_all(&dir).unwrap();
    for &(table, field, bad, allowed) in KEYS {
        let key = format!("{table}.{field}");
        let good = dir.join("good.toml");
        std::fs::write(&good, VALID).unwrap();
        let bad_file = dir.join(format!("bad_{field}.toml"));
        std::fs::write(
            &bad_file,
            format!("{VALID}\n[{table}]\n{field} = \"{bad}\"\n"),
        )
        .unwrap();
        let out = dir.join("out");
        let set = format!("{key}={bad}");
        for args in [
            vec!["run", bad_file.to_str().unwrap()],
            vec!["run", good.to_str().unwrap(), "--set", &set],
        ] {
            let mut args = args;
            args.extend(["--quiet", "--out", out.to_str().unwrap()]);
            let o = mph(&args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
            assert_names_key_and_values(&err, &key, bad, allowed);
            assert!(!out.exists(), "nothing written on invalid input");
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// A run's `case.toml` holds the names (not Rust variant names) and runs again as it is.
#[test]
fn cli_resolved_case_toml_runs_again() {
    let dir = temp_dir("typed_config", "cli_resolved");
    std::fs::create_dir_all(&dir).unwrap();
    let case = dir.join("case.toml");
    std::fs::write(&case, VALID).unwrap();
    let out = dir.join("out");
    let o = mph(&[
        "run",
        case.to_str().unwrap(),
        "--quiet",
        "--out",
        out.to_str().unwrap(),
        "--set",
        "solver.method=cg",
        "--set",
        "solver.initial_guess=extrapolate",
        "--set",
        "solver.on_solver_failure=continue",
        "--set",
        "guards.action=warn",
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let resolved = std::fs::read_to_string(out.join("case.toml")).unwrap();
    for line in [
        "method = \"cg\"",
        "initial_guess = \"extrapolate\"",
        "on_solver_failure = \"continue\"",
        "action = \"warn\"",
    ] {
        assert!(resolved.contains(line), "{line} in:\n{resolved}");
    }
    let again = dir.join("again");
    let o = mph(&[
        "run",
        out.join("case.toml").to_str().unwrap(),
        "--quiet",
        "--out",
        again.to_str().unwrap(),
    ]);
    assert_eq!(
        o.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert_eq!(
        std::fs::read_to_string(again.join("case.toml")).unwrap(),
        resolved
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Display names come from the serde names (`case::variant_names`), so they are the names a
/// case file uses.
#[test]
fn display_names_are_the_case_file_names() {
    use mph::case::{variant_names, BlockKind};
    assert_eq!(BlockKind::Fluid.name(), "fluid");
    assert_eq!(BlockKind::Wall.name(), "wall");
    assert_eq!(Method::SaChebMgcg.name(), "sa-cheb-mgcg");
    assert_eq!(variant_names::<GuardAction>(), ["stop", "warn"].as_slice());
    assert!(variant_names::<f64>().is_empty(), "not an enum");
}

/// `--solvers` reads the same serde names as `solver.method`: an unknown one is exit 2
/// listing them.
#[test]
fn cli_solvers_list_uses_the_same_names() {
    let fixture = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("tests/data/dam_break_2d_l2e-3_step3")
        .display()
        .to_string();
    let o = mph(&["solve-system", &fixture, "--solvers", "cg,amg"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert_names_key_and_values(
        &err,
        "--solvers",
        "amg",
        &["cg", "jacobi-cg", "mgcg", "sa-cheb-mgcg", "patch-mgcg"],
    );
}
