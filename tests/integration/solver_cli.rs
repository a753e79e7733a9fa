//! `mph solve-system` on the fixtures of `tests/data`: `--mg` goes through the same
//! validation as a case's `[multigrid]` table, and a solve that the coarsest level did
//! directly says so.

use crate::common::mph;

fn fixture() -> String {
    format!(
        "{}/tests/data/dam_break_2d_l2e-3_step3",
        env!("CARGO_MANIFEST_DIR")
    )
}

#[test]
fn a_bad_mg_value_is_refused_with_the_key_named() {
    for (arg, key, hint) in [
        ("smoother=chebychev", "smoother", "chebyshev"),
        ("smoother=foo", "smoother", "l1-jacobi"),
        ("cycle=x", "cycle", "`v` or `w`"),
        ("sweeps=0", "sweeps", "at least 1"),
        ("damping=2.5", "damping", "(0, 2)"),
        ("no_such_key=1", "no_such_key", "unknown"),
    ] {
        let o = mph(&["solve-system", &fixture(), "--solvers", "mgcg", "--mg", arg]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "--mg {arg}: {err}");
        assert!(err.contains("--mg"), "--mg {arg}: names the source: {err}");
        assert!(err.contains(key), "--mg {arg}: names the key: {err}");
        assert!(
            err.contains(hint),
            "--mg {arg}: says what is allowed: {err}"
        );
        assert!(o.stdout.is_empty(), "--mg {arg}: nothing solved");
    }
}

#[test]
fn valid_mg_values_are_applied() {
    // Jacobi instead of Chebyshev changes the iteration count of sa-cheb-mgcg: the override
    // reaches the solver rather than being parsed and dropped.
    let count = |extra: &[&str]| {
        let dir = fixture();
        let mut args = vec!["solve-system", dir.as_str(), "--solvers", "sa-cheb-mgcg"];
        args.extend_from_slice(extra);
        let o = mph(&args);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let out = String::from_utf8_lossy(&o.stdout).to_string();
        let row = out.lines().nth(1).expect("one result row").to_string();
        row.split(',').nth(1).unwrap().parse::<usize>().unwrap()
    };
    let default = count(&["--mg", "coarsest_size=4"]);
    let jacobi = count(&["--mg", "coarsest_size=4", "--mg", "smoother=jacobi"]);
    assert_ne!(default, jacobi, "the smoother override is applied");
}

#[test]
fn a_direct_coarsest_solve_is_reported_as_such() {
    // 100 block rows fit the default coarsest_size (128): one level, solved exactly.
    let o = mph(&["solve-system", &fixture(), "--solvers", "sa-cheb-mgcg"]);
    assert!(o.status.success());
    let out = String::from_utf8_lossy(&o.stdout);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(out.lines().next().unwrap().ends_with(",levels"));
    assert!(out.lines().nth(1).unwrap().ends_with(",1"), "{out}");
    assert!(err.contains("solved directly"), "{err}");
    // With several levels there is no such note.
    let o = mph(&[
        "solve-system",
        &fixture(),
        "--solvers",
        "sa-cheb-mgcg",
        "--mg",
        "coarsest_size=4",
    ]);
    assert!(!String::from_utf8_lossy(&o.stderr).contains("solved directly"));
}
