//! Domain decomposition over the background cells (docs/parallel.md): the non-empty cells,
//! in Hilbert order ([`super::hilbert`]), are cut into `ranks` contiguous pieces of about
//! equal work; each rank owns the particles of its cells and needs, as ghosts, the other
//! particles its own ones have in their neighbour lists.
//!
//! Needs no MPI: every rank computes the same decomposition from the same cells (it is a
//! pure function of the grid and the kinds), and `mph partition` prints it for planning.

use super::hilbert::{bits_for, hilbert_key};
use crate::neighbor::{Domain, Grid};
use crate::particles::Kind;
use crate::physics::Model;
use crate::vecd::Vector;

/// The neighbour-list radius of each particle, as `Simulation` builds its lists: the
/// coupling radius max(2 h_p, h_v) for particles that receive every force, the wall list
/// radius (h_p) for the others. It is the ghost width.
pub fn list_cutoff<'a, const D: usize>(
    model: &Model<D>,
    kinds: &'a [Kind],
) -> impl Fn(usize) -> f64 + 'a {
    let (rc, wall_rc) = (model.coupling_radius(), model.wall_list_radius());
    move |i| {
        if kinds[i].has_coupling_list() {
            rc
        } else {
            wall_rc
        }
    }
}

/// Work of one particle in integer units, so that the cut points are exact and every rank
/// computes the same ones.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct WorkWeights {
    pub fluid: u64,
    pub wall: u64,
}

/// Units of work of a fluid particle: a wall particle's weight is a fraction of it in
/// thousandths.
pub const FLUID_UNITS: u64 = 1000;

/// A wall particle's work relative to a fluid particle's (docs/parallel.md "Weights"),
/// measured: the 3D dam break with 0.01 m walls (22,560 more wall particles for the same
/// 8,000 fluid ones) costs 41–44 µs more CPU per fluid particle-step than the shipped one
/// (`mph bench … --threads-list 1 --end-time 0.005`, two rounds), 15 µs per wall
/// particle-step against 300–310 for a fluid one: a wall has a neighbour list within h_p and
/// its pair kernels, but no row of A and no part in the solve.
pub const DEFAULT_WALL_WEIGHT: f64 = 0.05;

impl WorkWeights {
    /// A fluid particle [`FLUID_UNITS`], a wall particle `wall` of that (0 ≤ wall ≤ 1,
    /// rounded to a thousandth).
    pub fn with_wall_weight(wall: f64) -> Result<Self, String> {
        if !(0.0..=1.0).contains(&wall) {
            return Err(format!(
                "the wall weight must lie in [0, 1] (a fraction of a fluid particle's work), got {wall}"
            ));
        }
        Ok(Self {
            fluid: FLUID_UNITS,
            wall: (wall * FLUID_UNITS as f64).round() as u64,
        })
    }

    #[inline]
    pub fn of(&self, kind: Kind) -> u64 {
        if kind.is_unknown() {
            self.fluid
        } else {
            self.wall
        }
    }
}

impl Default for WorkWeights {
    fn default() -> Self {
        Self::with_wall_weight(DEFAULT_WALL_WEIGHT).expect("default weight in range")
    }
}

/// Marker in the owner map for an empty cell (owned by nobody).
const NO_OWNER: u32 = u32::MAX;

/// The cells of each rank.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Decomposition {
    pub ranks: usize,
    /// The non-empty cells (linear indices of the grid) in Hilbert order.
    pub cells: Vec<usize>,
    /// Work of each of `cells` (same order).
    pub cell_weight: Vec<u64>,
    /// Rank r owns `cells[piece_start[r]..piece_start[r + 1]]`.
    pub piece_start: Vec<usize>,
    /// Owner of every linear cell ([`NO_OWNER`] if empty).
    owner: Vec<u32>,
}

impl Decomposition {
    /// Cuts the non-empty cells of `grid` (particles already in cell order, `kinds` in the
    /// same order) into `ranks` pieces along the Hilbert curve.
    ///
    /// Cell k, whose work interval along the curve is [P_k, P_k + w_k) (P the prefix sum),
    /// goes to the rank whose share [r W/N, (r + 1) W/N) holds the interval's midpoint. The
    /// owners then never decrease along the curve (the pieces are contiguous), and each
    /// piece's cells lie within w_max/2 of its share at either end: its work is at most
    /// W/N + w_max, so the imbalance max/mean is at most 1 + w_max/(W/N). Integer
    /// arithmetic: the same cut on every rank and every machine.
    pub fn new<const D: usize>(
        grid: &Grid<D>,
        kinds: &[Kind],
        weights: WorkWeights,
        ranks: usize,
    ) -> Result<Self, String> {
        let cell_weights: Vec<(usize, u64)> = (0..grid.cell_count())
            .filter(|&c| grid.cell_start[c + 1] > grid.cell_start[c])
            .map(|c| {
                let w = (grid.cell_start[c]..grid.cell_start[c + 1])
                    .map(|i| weights.of(kinds[i]))
                    .sum();
                (c, w)
            })
            .collect();
        Self::from_cell_weights(grid, &cell_weights, ranks)
    }

    /// The same cut from the non-empty cells' work alone (`(linear cell, work)`, each cell
    /// once, any order): what a distributed run has once every rank has gathered the work of
    /// every rank's cells. `grid` gives only the lattice (dimensions, periodic axes).
    pub fn from_cell_weights<const D: usize>(
        grid: &Grid<D>,
        cell_weights: &[(usize, u64)],
        ranks: usize,
    ) -> Result<Self, String> {
        if ranks == 0 {
            return Err("the number of ranks must be at least 1".into());
        }
        let bits = bits_for(&grid.dims);
        if D as u32 * bits > 64 {
            return Err(format!(
                "the grid of {:?} cells is too large for a 64-bit Hilbert key",
                grid.dims
            ));
        }
        let n_cells = grid.cell_count();
        let mut keyed: Vec<(u64, usize, u64)> = cell_weights
            .iter()
            .map(|&(c, w)| (hilbert_key(&grid.coords(c), bits), c, w))
            .collect();
        // Keys are distinct (one per cell), so the order is total.
        keyed.sort_unstable();
        let cells: Vec<usize> = keyed.iter().map(|k| k.1).collect();
        let cell_weight: Vec<u64> = keyed.iter().map(|k| k.2).collect();
        let total: u64 = cell_weight.iter().sum();
        let n = ranks as u128;
        let mut piece_start = vec![0usize; ranks + 1];
        let mut owner = vec![NO_OWNER; n_cells];
        let mut prefix = 0u64;
        for (k, (&c, &w)) in cells.iter().zip(&cell_weight).enumerate() {
            // rank = floor((P + w/2) N / W) = floor((2P + w) N / (2W)), clamped.
            let rank = if total == 0 {
                // No work at all (walls of weight 0 only): deal the cells out evenly.
                (k as u128 * n / cells.len() as u128) as usize
            } else {
                ((((2 * prefix + w) as u128) * n) / (2 * total as u128)).min(n - 1) as usize
            };
            owner[c] = rank as u32;
            piece_start[rank + 1] = k + 1;
            prefix += w;
        }
        // Ranks that got no cell start where the previous piece ends.
        for r in 1..=ranks {
            piece_start[r] = piece_start[r].max(piece_start[r - 1]);
        }
        Ok(Self {
            ranks,
            cells,
            cell_weight,
            piece_start,
            owner,
        })
    }

    /// The cells of rank r, in Hilbert order.
    pub fn owned_cells(&self, r: usize) -> &[usize] {
        &self.cells[self.piece_start[r]..self.piece_start[r + 1]]
    }

    /// The rank owning linear cell `c`, `None` for an empty cell.
    #[inline]
    pub fn owner_of_cell(&self, c: usize) -> Option<usize> {
        match self.owner[c] {
            NO_OWNER => None,
            r => Some(r as usize),
        }
    }

    /// The rank owning particle i (which lies in a non-empty cell).
    #[inline]
    pub fn owner_of_particle<const D: usize>(&self, grid: &Grid<D>, i: usize) -> usize {
        self.owner[grid.cell_of[i] as usize] as usize
    }

    /// Work of rank r.
    pub fn rank_weight(&self, r: usize) -> u64 {
        self.cell_weight[self.piece_start[r]..self.piece_start[r + 1]]
            .iter()
            .sum()
    }

    /// Largest rank's work over the mean (1 = perfect balance).
    pub fn imbalance(&self) -> f64 {
        let total: u64 = self.cell_weight.iter().sum();
        if total == 0 {
            return 1.0;
        }
        let max = (0..self.ranks)
            .map(|r| self.rank_weight(r))
            .max()
            .unwrap_or(0);
        max as f64 * self.ranks as f64 / total as f64
    }

    /// The cells next to rank r's cells (their 3^D blocks, periodic axes wrapped) owned by
    /// another rank, in increasing linear index: where rank r's ghosts can lie, since the
    /// cells are at least one list radius wide.
    pub fn ghost_cells<const D: usize>(&self, grid: &Grid<D>, r: usize) -> Vec<usize> {
        let mut out = Vec::new();
        for &c in self.owned_cells(r) {
            grid.for_each_adjacent_cell(&grid.coords(c), |a| {
                if matches!(self.owner_of_cell(a), Some(o) if o != r) {
                    out.push(a);
                }
            });
        }
        out.sort_unstable();
        out.dedup();
        out
    }

    /// Rank r's ghosts: every particle owned by another rank that some particle i of rank r
    /// has in its neighbour list, i.e. within `cutoff(i)` (0 < r_ij, minimum image on the
    /// periodic axes, with the neighbour search's own arithmetic so that the set is that of
    /// the lists bit for bit). In increasing particle index.
    pub fn ghost_particles<const D: usize>(
        &self,
        grid: &Grid<D>,
        x: &[Vector<D>],
        domain: Option<&Domain<D>>,
        r: usize,
        cutoff: impl Fn(usize) -> f64,
    ) -> Vec<usize> {
        let periodic = domain.filter(|d| d.any_periodic());
        let mut out = Vec::new();
        for c in self.ghost_cells(grid, r) {
            for j in grid.cell_start[c]..grid.cell_start[c + 1] {
                let mut needed = false;
                grid.for_each_adjacent_cell(&grid.coords(c), |a| {
                    if needed || self.owner_of_cell(a) != Some(r) {
                        return;
                    }
                    for i in grid.cell_start[a]..grid.cell_start[a + 1] {
                        let rc = cutoff(i);
                        if within(periodic, &x[i], &x[j], rc * rc) {
                            needed = true;
                            return;
                        }
                    }
                });
                if needed {
                    out.push(j);
                }
            }
        }
        out
    }
}

/// Whether j is within the squared cutoff `rc2` of i, as `neighbor`'s search decides it:
/// d = x_j − x_i (minimum image), r² = Σ d_k² in axis order, 0 < r² < rc².
#[inline]
pub fn within<const D: usize>(
    periodic: Option<&Domain<D>>,
    xi: &Vector<D>,
    xj: &Vector<D>,
    rc2: f64,
) -> bool {
    let d: Vector<D> = match periodic {
        Some(domain) => domain.separation(xi, xj),
        None => std::array::from_fn(|k| xj[k] - xi[k]),
    };
    let r2: f64 = d.iter().map(|v| v * v).sum();
    r2 < rc2 && r2 > 0.0
}
