//! The validation table: one [`Row`] per checked quantity, its PASS/FAIL [`Verdict`] against
//! the row's tolerance, the cell formatting the families share, and the table text with its
//! overall verdict (what `mph validate` prints and writes to `validation_table.md`).

/// Added to plot titles and the table of a `--quick` run, so that nobody takes its coarse,
/// short results for the documented ones.
pub const QUICK_MARK: &str = "QUICK RUN (--quick: coarser, shorter; not the documented results)";

/// The outcome of one row's acceptance check.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Every measured number lies within the row's tolerance.
    Pass,
    /// At least one measured number lies outside it, or is not finite.
    Fail,
    /// The row reports a number without an acceptance criterion (e.g. a front position).
    Info,
}

impl Verdict {
    pub fn label(self) -> &'static str {
        match self {
            Self::Pass => "PASS",
            Self::Fail => "FAIL",
            Self::Info => "—",
        }
    }
}

/// PASS if every value in `measured` is finite and within [`lo`, `hi`] (a NaN never
/// passes), FAIL otherwise. An empty `measured` is a FAIL: a check without numbers checked
/// nothing.
pub fn verdict(measured: &[f64], lo: f64, hi: f64) -> Verdict {
    let ok = !measured.is_empty()
        && measured
            .iter()
            .all(|v| v.is_finite() && *v >= lo && *v <= hi);
    if ok {
        Verdict::Pass
    } else {
        Verdict::Fail
    }
}

/// The number of rows whose check failed.
pub fn failures(rows: &[Row]) -> usize {
    rows.iter().filter(|r| r.verdict == Verdict::Fail).count()
}

/// One line for the end of the table: the overall verdict.
pub fn summary_line(rows: &[Row]) -> String {
    let checked = rows.iter().filter(|r| r.verdict != Verdict::Info).count();
    match failures(rows) {
        0 => format!("PASS: all {checked} checked rows are within their tolerance"),
        n => format!("FAIL: {n} of {checked} checked rows are outside their tolerance"),
    }
}

/// One row of the validation table.
#[derive(Debug, Clone, PartialEq)]
pub struct Row {
    pub case: String,
    pub quantity: String,
    pub reference: String,
    pub value: String,
    pub error: String,
    /// The acceptance tolerance in words ("≤ 2.00 %"), "—" for an informational row.
    pub tolerance: String,
    pub verdict: Verdict,
    pub resolution: String,
    pub command: String,
}

impl Row {
    pub fn markdown_header() -> &'static str {
        "| case | quantity | reference | value | error | tolerance | verdict | resolution | command |\n|---|---|---|---|---|---|---|---|---|"
    }

    pub fn markdown(&self) -> String {
        // A `|` inside a cell (|u|, |ΔE|) would end the cell.
        let e = |s: &str| s.replace('|', "\\|");
        format!(
            "| {} | {} | {} | {} | {} | {} | {} | {} | `{}` |",
            e(&self.case),
            e(&self.quantity),
            e(&self.reference),
            e(&self.value),
            e(&self.error),
            e(&self.tolerance),
            self.verdict.label(),
            e(&self.resolution),
            self.command
        )
    }

    /// Accepts the row if every value of `measured` lies in [`lo`, `hi`]; `tolerance`
    /// states the bound in the row's own units.
    pub fn within(
        mut self,
        measured: &[f64],
        lo: f64,
        hi: f64,
        tolerance: impl Into<String>,
    ) -> Row {
        self.verdict = verdict(measured, lo, hi);
        self.tolerance = tolerance.into();
        self
    }

    /// Accepts the row if every value of `measured` is at most `hi`.
    pub fn at_most(self, measured: &[f64], hi: f64, tolerance: impl Into<String>) -> Row {
        self.within(measured, f64::NEG_INFINITY, hi, tolerance)
    }
}

/// The table as printed and as written to [`TABLE_FILE`]: a quick-run marker first (for
/// `--quick`), the rows, then the overall verdict.
pub fn table_text(rows: &[Row], quick: bool) -> String {
    let mut t = String::new();
    if quick {
        t.push_str(&format!("**{QUICK_MARK}**\n\n"));
    }
    t.push_str(Row::markdown_header());
    t.push('\n');
    for r in rows {
        t.push_str(&r.markdown());
        t.push('\n');
    }
    t.push('\n');
    t.push_str(&summary_line(rows));
    if quick {
        t.push_str(" (quick run)");
    }
    t.push('\n');
    t
}

/// A row without an acceptance criterion ([`Verdict::Info`]); `within` / `at_most` add one.
pub fn row(
    case: &str,
    quantity: impl Into<String>,
    reference: impl Into<String>,
    value: impl Into<String>,
    error: impl Into<String>,
    resolution: impl Into<String>,
    command: &str,
) -> Row {
    Row {
        case: case.into(),
        quantity: quantity.into(),
        reference: reference.into(),
        value: value.into(),
        error: error.into(),
        tolerance: "—".into(),
        verdict: Verdict::Info,
        resolution: resolution.into(),
        command: command.into(),
    }
}

pub fn pct(v: f64) -> String {
    format!("{:.2} %", 100.0 * v)
}

/// "≤ 2.00 %" for a bound on a relative error given as a fraction.
pub fn at_most_pct(bound: f64) -> String {
    format!("≤ {}", pct(bound))
}
