//! The case families of `mph validate`, one module each: a family runs its cases (through
//! the measurements of `validation::{hydrostatic, channel, dam_break, drum}`), turns the
//! results into table rows with their tolerances, and writes its own CSV files and plots.
//! The suite (`validation::suite`) only picks families by name and writes the table.

mod capillary;
mod channel;
mod dam_break;
mod drum;
mod energy;
mod gravity_current;
mod hydrostatic;
mod sessile;
mod viscoplastic;

use super::channel::ChannelFlow;
use super::table::Row;
use super::viscoplastic::ViscoplasticFlow;
use crate::error::MphError;
use std::path::Path;

/// One case family: the name `mph validate --case NAME` takes, and its run.
pub trait ValidationFamily {
    /// The name `--case` takes (and the one in each row's reproducing command).
    fn name(&self) -> &'static str;

    /// Runs the family's cases (coarser and shorter with `quick`), writes its CSV files and
    /// plots into `out`, and returns its table rows, each with its verdict.
    fn run(&self, quick: bool, out: &Path) -> Result<Vec<Row>, MphError>;

    /// The command that reproduces this family's rows, as the table shows it.
    fn command(&self, quick: bool) -> String {
        let quick = if quick { " --quick" } else { "" };
        format!("mph validate --case {}{quick}", self.name())
    }
}

/// Every family, in the order `--case all` runs them (and the table lists them).
pub fn all_families() -> Vec<Box<dyn ValidationFamily>> {
    vec![
        Box::new(hydrostatic::Hydrostatic),
        Box::new(channel::Channel(ChannelFlow::Poiseuille)),
        Box::new(channel::Channel(ChannelFlow::Couette)),
        Box::new(energy::Energy),
        Box::new(dam_break::DamBreakConvergence),
        Box::new(gravity_current::GravityCurrent),
        Box::new(drum::Drum),
        Box::new(capillary::Capillary),
        Box::new(sessile::Sessile),
        Box::new(viscoplastic::Viscoplastic(ViscoplasticFlow::Bingham)),
        Box::new(viscoplastic::Viscoplastic(ViscoplasticFlow::PowerLaw)),
        Box::new(viscoplastic::BinghamSlump),
        Box::new(viscoplastic::BinghamFilm),
    ]
}
