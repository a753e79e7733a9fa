//! `mph validate`: runs the selected case families (`validation::families`, one module each,
//! which write their own CSV files and plots), writes their rows as the table of
//! `docs/validation.md` (every number in it comes from the families) and returns them for
//! the overall verdict. The tolerances and why they are what they are: `docs/validation.md`
//! ("Acceptance").

use super::families::{all_families, ValidationFamily};
use super::output::io_error;
use crate::error::{InputError, MphError};
use crate::io::atomic::write_atomic;
use std::io::Write;
use std::path::PathBuf;

pub use super::table::{failures, summary_line, table_text, verdict, Row, Verdict, QUICK_MARK};

/// Where `mph validate` writes its CSV files, plots and table unless `--out` says otherwise:
/// a scratch directory, never the committed `docs/validation/`.
pub const DEFAULT_OUT_DIR: &str = "out/validation";

/// The table `mph validate` writes next to its CSV files and plots.
pub const TABLE_FILE: &str = "validation_table.md";

/// Written into the output directory by a `--quick` run (and removed by a full one).
pub const QUICK_MARKER_FILE: &str = "QUICK_RUN.txt";

/// The case family names `mph validate --case NAME` knows, in the order `all` runs them.
pub fn validation_cases() -> Vec<&'static str> {
    all_families().iter().map(|f| f.name()).collect()
}

#[derive(Debug, Clone)]
pub struct ValidateOptions {
    /// Names from [`validation_cases`], or `all`.
    pub cases: Vec<String>,
    /// Coarser / shorter versions (the ones `cargo test` also checks).
    pub quick: bool,
    pub out_dir: PathBuf,
}

/// The families `names` asks for, in the order given (`all` expands to every family);
/// an unknown name is an input error naming `--case`.
pub fn select(names: &[String]) -> Result<Vec<Box<dyn ValidationFamily>>, MphError> {
    let mut selected = Vec::new();
    for name in names {
        let mut families = all_families();
        if name == "all" {
            selected.append(&mut families);
        } else if let Some(i) = families.iter().position(|f| f.name() == name) {
            selected.push(families.swap_remove(i));
        } else {
            return Err(MphError::Input(InputError::new(
                "--case",
                Some(name),
                format!(
                    "unknown validation case, expected all or one of: {}",
                    validation_cases().join(", ")
                ),
            )));
        }
    }
    Ok(selected)
}

/// Runs the selected families; writes the table (and the quick-run marker); returns the rows.
pub fn run_validate(opts: &ValidateOptions) -> Result<Vec<Row>, MphError> {
    let families = select(&opts.cases)?;
    std::fs::create_dir_all(&opts.out_dir).map_err(|e| io_error(&opts.out_dir, e))?;
    let mut rows = Vec::new();
    for family in &families {
        rows.extend(family.run(opts.quick, &opts.out_dir)?);
    }
    let table = opts.out_dir.join(TABLE_FILE);
    let text = table_text(&rows, opts.quick);
    write_atomic(&table, |w| w.write_all(text.as_bytes())).map_err(|e| io_error(&table, e))?;
    // A marker file a directory listing shows next to the plots; a full run into the same
    // directory removes a stale one.
    let marker = opts.out_dir.join(QUICK_MARKER_FILE);
    if opts.quick {
        write_atomic(&marker, |w| writeln!(w, "{QUICK_MARK}")).map_err(|e| io_error(&marker, e))?;
    } else if marker.exists() {
        std::fs::remove_file(&marker).map_err(|e| io_error(&marker, e))?;
    }
    Ok(rows)
}
