//! `mph partition CASE --ranks N[,M…]`: how the case at t = 0 would be decomposed over N
//! MPI ranks (docs/parallel.md): per rank its cells, fluid and wall particles, work, ghosts
//! and halo bytes, with the imbalance and the ghost fraction. Needs no MPI: the planning
//! tool before an `mpirun`.

use super::finish;
use crate::case::{load_case, Case};
use crate::error::{InputError, MphError};
use crate::parallel::decomposition::list_cutoff;
use crate::parallel::{Decomposition, WorkWeights, DEFAULT_WALL_WEIGHT};
use crate::setup::build_simulation;
use crate::simulation::Simulation;
use std::fmt::Write as _;
use std::path::PathBuf;
use std::process::ExitCode;

// No doc comment here: the subcommand's help line is the one on `Command::Partition`.
#[derive(clap::Args)]
pub struct Args {
    /// The case file (TOML).
    case: PathBuf,
    /// Rank counts to decompose for, comma-separated (e.g. 2,4,64).
    #[arg(long, value_delimiter = ',', required = true, value_name = "N[,M...]")]
    ranks: Vec<usize>,
    /// Work of a wall particle as a fraction of a fluid particle's (docs/parallel.md).
    #[arg(long, default_value_t = DEFAULT_WALL_WEIGHT, value_name = "FRACTION")]
    wall_weight: f64,
    /// Override a case key, e.g. --set spacing=5e-4.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
}

/// One rank of a decomposition.
#[derive(Debug, Clone, PartialEq)]
pub struct RankRow {
    pub cells: usize,
    pub fluid: usize,
    pub wall: usize,
    /// Work in units of a fluid particle.
    pub work: f64,
    pub ghosts: usize,
    /// Ghosts whose velocity is an unknown: what an exchange of a velocity vector carries.
    pub fluid_ghosts: usize,
    /// Ranks it exchanges with.
    pub neighbours: usize,
}

/// A decomposition over `ranks` ranks.
#[derive(Debug, Clone, PartialEq)]
pub struct PartitionTable {
    pub ranks: usize,
    pub rows: Vec<RankRow>,
    pub imbalance: f64,
}

impl PartitionTable {
    /// Ghosts of all ranks over all particles.
    pub fn ghost_fraction(&self, particles: usize) -> f64 {
        self.rows.iter().map(|r| r.ghosts).sum::<usize>() as f64 / particles.max(1) as f64
    }

    /// Bytes received by rank r per exchange of one velocity vector (D f64 per fluid ghost;
    /// the walls' velocities are prescribed and travel once per step with the positions).
    pub fn halo_bytes(row: &RankRow, dimension: usize) -> usize {
        row.fluid_ghosts * dimension * 8
    }
}

/// The decompositions of the simulation's particles (at their current positions).
pub fn partition_tables<const D: usize>(
    sim: &Simulation<D>,
    ranks: &[usize],
    weights: WorkWeights,
) -> Result<Vec<PartitionTable>, String> {
    let p = &sim.particles;
    let cutoff = list_cutoff(&sim.model, &p.kind);
    ranks
        .iter()
        .map(|&n| {
            let dec = Decomposition::new(&sim.grid, &p.kind, weights, n)?;
            let rows = (0..n)
                .map(|r| {
                    let owned = dec.owned_cells(r);
                    let particles = owned
                        .iter()
                        .flat_map(|&c| sim.grid.cell_start[c]..sim.grid.cell_start[c + 1]);
                    let fluid = particles
                        .clone()
                        .filter(|&i| p.kind[i].is_unknown())
                        .count();
                    let all = particles.count();
                    let ghosts =
                        dec.ghost_particles(&sim.grid, &p.x, sim.domain.as_ref(), r, &cutoff);
                    let mut neighbours: Vec<usize> = dec
                        .ghost_cells(&sim.grid, r)
                        .iter()
                        .filter_map(|&c| dec.owner_of_cell(c))
                        .collect();
                    neighbours.sort_unstable();
                    neighbours.dedup();
                    RankRow {
                        cells: owned.len(),
                        fluid,
                        wall: all - fluid,
                        work: dec.rank_weight(r) as f64 / weights.fluid as f64,
                        fluid_ghosts: ghosts.iter().filter(|&&j| p.kind[j].is_unknown()).count(),
                        ghosts: ghosts.len(),
                        neighbours: neighbours.len(),
                    }
                })
                .collect();
            Ok(PartitionTable {
                ranks: n,
                rows,
                imbalance: dec.imbalance(),
            })
        })
        .collect()
}

fn tables<const D: usize>(
    case: &Case,
    args: &Args,
    file: &str,
    weights: WorkWeights,
) -> Result<String, MphError> {
    let sim = build_simulation::<D>(case, file)?;
    let tables = partition_tables(&sim, &args.ranks, weights)
        .map_err(|m| InputError::new("--ranks", None, m))?;
    let p = &sim.particles;
    let n = p.len();
    let fluid = p.fluid_count();
    let grid = &sim.grid;
    let filled = (0..grid.cell_count())
        .filter(|&c| grid.cell_start[c + 1] > grid.cell_start[c])
        .count();
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{} ({D}D) at t = 0: {fluid} fluid + {} wall particles; {filled} of {} background \
         cells hold particles (width {:.3e} m = the ghost width max(2 h_p, h_v)); work of a \
         wall particle {} of a fluid one",
        case.name.as_deref().unwrap_or(file),
        n - fluid,
        grid.cell_count(),
        sim.model.coupling_radius(),
        weights.wall as f64 / weights.fluid as f64,
    );
    for t in &tables {
        let halo: usize = t
            .rows
            .iter()
            .map(|r| PartitionTable::halo_bytes(r, D))
            .sum();
        let messages: usize = t.rows.iter().map(|r| r.neighbours).sum();
        let _ = writeln!(
            out,
            "\nranks {}: imbalance {:.3} (max/mean work), ghosts {:.1} % of the particles, \
             {:.1} kB and {messages} messages per exchange of one velocity vector",
            t.ranks,
            t.imbalance,
            100.0 * t.ghost_fraction(n),
            halo as f64 / 1e3,
        );
        let _ = writeln!(
            out,
            "{:>6} {:>8} {:>9} {:>9} {:>11} {:>8} {:>12} {:>10} {:>11}",
            "rank",
            "cells",
            "fluid",
            "wall",
            "work",
            "ghosts",
            "fluid ghosts",
            "neighbours",
            "halo bytes"
        );
        for (r, row) in t.rows.iter().enumerate() {
            let _ = writeln!(
                out,
                "{r:>6} {:>8} {:>9} {:>9} {:>11.1} {:>8} {:>12} {:>10} {:>11}",
                row.cells,
                row.fluid,
                row.wall,
                row.work,
                row.ghosts,
                row.fluid_ghosts,
                row.neighbours,
                PartitionTable::halo_bytes(row, D),
            );
        }
    }
    Ok(out)
}

fn partition(args: &Args) -> Result<(), MphError> {
    if let Some(&bad) = args.ranks.iter().find(|&&n| n == 0) {
        return Err(InputError::new(
            "--ranks",
            None,
            format!("rank counts must be at least 1, got {bad}"),
        )
        .into());
    }
    let weights = WorkWeights::with_wall_weight(args.wall_weight)
        .map_err(|m| InputError::new("--wall-weight", None, m))?;
    let file = args.case.display().to_string();
    let case = load_case(&args.case, &args.set)?;
    let text = match case.dimension {
        2 => tables::<2>(&case, args, &file, weights)?,
        _ => tables::<3>(&case, args, &file, weights)?,
    };
    print!("{text}");
    Ok(())
}

pub fn main(args: Args) -> ExitCode {
    finish(partition(&args))
}
