//! Checks of a set-up before it runs, so that a case which cannot work fails in a second with
//! an input error rather than after hours (or by exhausting the machine's memory):
//! - the memory a case needs, estimated from the particle count of its blocks and the
//!   neighbour density of its radii, before any particle is generated;
//! - particles generated on top of each other (a fluid block overlapping a wall or another
//!   fluid block), which would give huge pressures in the first step.

use crate::error::InputError;
use crate::neighbor::Neighbors;
use crate::particles::{Kind, Particles};

/// Particles of one lattice-filled box [lo, hi] at spacing l, in floating point so that an
/// absurd case (spacing 1e-9 over metres) counts without overflowing.
pub fn box_count(lo: &[f64], hi: &[f64], l: f64) -> f64 {
    lo.iter()
        .zip(hi)
        .map(|(a, b)| ((b - a) / l - 0.5 - 1e-9).ceil().max(0.0))
        .product()
}

/// Rough peak memory of a run (bytes) with `n_fluid` fluid and `n_wall` wall particles in
/// dimension `dim`, coupling radius `rc_ratio` and pressure radius `hp_ratio` (in spacings).
///
/// Counted: the matrix (D×D f64 blocks plus a u32 column index per fluid neighbour within the
/// coupling radius), multigrid hierarchy and its workspace (+60 % of the matrix, measured on
/// the dam breaks), neighbour lists (index, distance, unit vector per entry), and per-particle
/// state and solver vectors. It errs low rather than high: it is a refusal threshold, not a
/// reservation.
pub fn memory_estimate(n_fluid: f64, n_wall: f64, dim: usize, rc_ratio: f64, hp_ratio: f64) -> f64 {
    let d = dim as f64;
    let ball = |r: f64| {
        if dim == 2 {
            std::f64::consts::PI * r * r
        } else {
            4.0 / 3.0 * std::f64::consts::PI * r * r * r
        }
    };
    let matrix = n_fluid * ball(rc_ratio) * (8.0 * d * d + 4.0);
    let multigrid = 0.6 * matrix;
    let entry = 4.0 + 8.0 + 8.0 * d;
    let neighbours = (n_fluid * ball(rc_ratio) + n_wall * ball(hp_ratio)) * entry;
    // x, u, u_prev, unwrap, strain, pressure, kind/material/motion/id; ~12 solver vectors.
    let per_particle = (n_fluid + n_wall) * (4.0 * 8.0 * d + 2.0 * 8.0 + 12.0);
    let vectors = n_fluid * d * 8.0 * 12.0;
    matrix + multigrid + neighbours + per_particle + vectors
}

/// Total RAM of the machine (bytes) from /proc/meminfo, or None where that cannot be read
/// (then the memory check is skipped rather than guessed).
pub fn total_memory() -> Option<f64> {
    let text = std::fs::read_to_string("/proc/meminfo").ok()?;
    let line = text.lines().find(|l| l.starts_with("MemTotal:"))?;
    let kb: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kb * 1024.0)
}

/// Refuses a case whose estimated memory exceeds the machine's, or (checked second, as the
/// less telling reason) whose particle count does not fit the 32-bit particle indices.
pub fn check_memory(
    file: &str,
    n_fluid: f64,
    n_wall: f64,
    dim: usize,
    rc_ratio: f64,
    hp_ratio: f64,
) -> Result<(), InputError> {
    let n = n_fluid + n_wall;
    let bytes = memory_estimate(n_fluid, n_wall, dim, rc_ratio, hp_ratio);
    let gb = |b: f64| b / 1e9;
    if let Some(total) = total_memory() {
        if bytes > total {
            return Err(InputError::new(
                file,
                Some("spacing"),
                format!(
                    "the case needs about {:.1} GB ({n:.3e} particles, {n_fluid:.3e} fluid), \
                     more than this machine's {:.1} GB of memory; use a coarser spacing or \
                     smaller blocks",
                    gb(bytes),
                    gb(total)
                ),
            ));
        }
    }
    if n >= f64::from(u32::MAX) {
        return Err(InputError::new(
            file,
            Some("spacing"),
            format!(
                "the blocks would hold {n:.3e} particles, more than the 2^32 particle indices \
                 allow (estimated memory {:.3e} GB); use a coarser spacing or smaller blocks",
                gb(bytes)
            ),
        ));
    }
    Ok(())
}

/// Two generated particles closer than this many spacings overlap (lattice neighbours are 1
/// spacing apart, so only blocks filled on top of each other come this close).
pub const OVERLAP_FRACTION: f64 = 0.5;

/// Finds a fluid particle closer than half a spacing to another particle (wall or fluid)
/// and names the two blocks. `block_of[id]` is the block each particle was generated from.
pub fn check_overlap<const D: usize>(
    file: &str,
    particles: &Particles<D>,
    nbrs: &Neighbors<D>,
    block_of: &[usize],
    spacing: f64,
) -> Result<(), InputError> {
    let limit = OVERLAP_FRACTION * spacing;
    for i in 0..particles.len() {
        if particles.kind[i] != Kind::Fluid {
            continue;
        }
        // The nearest neighbour (ties to the lower index).
        let Some(e) = nbrs.range(i).min_by(|&a, &b| {
            nbrs.r[a]
                .total_cmp(&nbrs.r[b])
                .then(nbrs.j[a].cmp(&nbrs.j[b]))
        }) else {
            continue;
        };
        if nbrs.r[e] >= limit {
            continue;
        }
        let j = nbrs.j[e] as usize;
        let bi = block_of.get(particles.id[i] as usize).copied().unwrap_or(0);
        let bj = block_of.get(particles.id[j] as usize).copied().unwrap_or(0);
        let what = if particles.kind[j] == Kind::Wall {
            "wall"
        } else {
            "fluid"
        };
        return Err(InputError::new(
            file,
            Some(&format!("block.{bi}")),
            format!(
                "fluid block {bi} overlaps {what} block {bj}: particles at {:?} and {:?} are \
                 {:.3} spacings apart (less than {OVERLAP_FRACTION}); move the fluid block \
                 off the wall or shrink it",
                particles.x[i],
                particles.x[j],
                nbrs.r[e] / spacing
            ),
        ));
    }
    Ok(())
}
