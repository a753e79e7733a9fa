//! Verification and validation: analytic references, measurements and the validation cases
//! of `cases/validation/`, shared by the fast tests (`tests/validation.rs`) and
//! `mph validate`, which also writes the CSV files and plots of `docs/validation/`.

pub mod analytic;
pub mod channel;
pub mod chart;
pub mod dam_break;
pub mod drum;
pub mod hydrostatic;
pub mod measure;
pub mod suite;
