//! Verification and validation: analytic references, measurements and the validation cases
//! of `cases/validation/`, shared by the fast tests (`tests/integration/validation.rs`) and
//! `mph validate`, which also writes the CSV files, plots and table (by default to
//! `out/validation/`; the committed `docs/validation/` only when asked with `--out`) and
//! gives each row a PASS/FAIL verdict against its stated tolerance.
//!
//! Runs and measurements: `hydrostatic`, `channel`, `dam_break`, `drum`, `capillary`, `viscoplastic` (with `analytic`
//! and `measure`). Reporting: `families` (one module per `--case` family: rows with
//! tolerances, CSV files, plots), `table` (rows, verdicts, table text), `output` (CSV and
//! plot writing), `chart` (the plots), `suite` (selects families, writes the table).

pub mod analytic;
pub mod capillary;
pub mod channel;
pub mod chart;
pub mod dam_break;
pub mod drum;
pub mod families;
pub mod hydrostatic;
pub mod measure;
mod output;
pub mod suite;
pub mod table;
pub mod viscoplastic;
