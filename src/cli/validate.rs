//! `mph validate`: the validation suite of [`crate::validation::suite`] (docs/validation.md).

use super::report;
use crate::error::EXIT_RUN;
use crate::validation::suite::{failures, run_validate, table_text, ValidateOptions};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    /// Case families, comma-separated: all, hydrostatic, poiseuille, couette, energy,
    /// dam-break, gravity-current, drum, capillary, sessile, bingham-poiseuille,
    /// power-law-poiseuille, bingham-slump, bingham-film.
    #[arg(long = "case", value_delimiter = ',', default_value = "all")]
    cases: Vec<String>,
    /// Coarser, shorter versions (what `cargo test` checks).
    #[arg(long)]
    quick: bool,
    /// Output directory for CSV files, plots and the table (validation_table.md).
    #[arg(long, default_value = crate::validation::suite::DEFAULT_OUT_DIR)]
    out: PathBuf,
}

pub fn main(args: Args) -> ExitCode {
    let opts = ValidateOptions {
        cases: args.cases,
        quick: args.quick,
        out_dir: args.out.clone(),
    };
    match run_validate(&opts) {
        Ok(rows) => {
            print!("{}", table_text(&rows, args.quick));
            eprintln!(
                "mph: wrote CSV files, plots and the table to {}",
                args.out.display()
            );
            if failures(&rows) > 0 {
                ExitCode::from(EXIT_RUN as u8)
            } else {
                ExitCode::SUCCESS
            }
        }
        Err(e) => report(&e),
    }
}
