//! Unit tests of `src/validation/table.rs`.

use mph::validation::table::*;

fn made_up(value: f64) -> Row {
    row("made-up", "error", "0", pct(value), pct(value), "—", "test").at_most(
        &[value],
        0.02,
        at_most_pct(0.02),
    )
}

#[test]
fn verdict_fails_outside_the_tolerance_and_on_nan() {
    assert_eq!(verdict(&[0.01], f64::NEG_INFINITY, 0.02), Verdict::Pass);
    assert_eq!(verdict(&[0.03], f64::NEG_INFINITY, 0.02), Verdict::Fail);
    assert_eq!(verdict(&[0.9, 1.3], 0.8, 1.2), Verdict::Fail);
    assert_eq!(verdict(&[0.9, 1.1], 0.8, 1.2), Verdict::Pass);
    assert_eq!(verdict(&[f64::NAN], f64::NEG_INFINITY, 0.02), Verdict::Fail);
    assert_eq!(verdict(&[], 0.0, 1.0), Verdict::Fail);
}

#[test]
fn a_row_outside_its_tolerance_fails_the_table() {
    let pass = made_up(0.01);
    let fail = made_up(0.05);
    assert_eq!(pass.verdict, Verdict::Pass);
    assert_eq!(fail.verdict, Verdict::Fail);
    assert!(fail.markdown().contains("| ≤ 2.00 % | FAIL |"));
    let info = row("made-up", "front", "—", "1 m", "—", "—", "test");
    let rows = vec![pass, fail, info];
    assert_eq!(failures(&rows), 1);
    let text = table_text(&rows, true);
    assert!(text.starts_with(&format!("**{QUICK_MARK}**")));
    assert!(text.contains("FAIL: 1 of 2 checked rows are outside their tolerance"));
    assert_eq!(failures(&rows[..1]), 0);
    assert!(table_text(&rows[..1], false).contains("PASS: all 1 checked rows"));
}
