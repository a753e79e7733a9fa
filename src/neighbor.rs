//! Neighbour search on background cells ("buckets", method.md §5 step 2).
//!
//! Cells have width ≥ max(2 h_p, h_v). Every step the particles are counting-sorted by cell,
//! so that particles of one cell are contiguous: this locality makes the neighbour loops
//! cache-friendly and is the finest level of the bucket multigrid. Neighbour lists are CSR,
//! each particle's list sorted by distance, so the pairs within the smaller pressure radius
//! h_p are a prefix of the list.

use crate::error::RunError;
use crate::vecd::Vector;
use rayon::prelude::*;

/// Optional fixed box with periodic axes (minimum-image convention).
#[derive(Debug, Clone, PartialEq)]
pub struct Domain<const D: usize> {
    pub min: Vector<D>,
    pub max: Vector<D>,
    pub periodic: [bool; D],
}

impl<const D: usize> Domain<D> {
    /// Shortest vector from a to b under the periodic axes.
    #[inline]
    pub fn separation(&self, a: &Vector<D>, b: &Vector<D>) -> Vector<D> {
        std::array::from_fn(|k| {
            let mut d = b[k] - a[k];
            if self.periodic[k] {
                let len = self.max[k] - self.min[k];
                d -= len * (d / len).round();
            }
            d
        })
    }

    /// Wraps a position into [min, max) along periodic axes; returns the shift applied.
    #[inline]
    pub fn wrap(&self, x: &mut Vector<D>) -> Vector<D> {
        let mut shift = [0.0; D];
        for k in 0..D {
            if self.periodic[k] {
                let len = self.max[k] - self.min[k];
                let old = x[k];
                x[k] = self.min[k] + (x[k] - self.min[k]).rem_euclid(len);
                if x[k] >= self.max[k] {
                    x[k] = self.min[k];
                }
                shift[k] = x[k] - old;
            }
        }
        shift
    }

    pub fn any_periodic(&self) -> bool {
        self.periodic.iter().any(|&p| p)
    }
}

/// The background cells of one step: geometry and the particles of each cell.
#[derive(Debug, Clone)]
pub struct Grid<const D: usize> {
    /// Lower corner (m).
    pub origin: Vector<D>,
    /// Cell width along each axis (m), ≥ the requested width.
    pub width: Vector<D>,
    /// Number of cells along each axis.
    pub dims: [usize; D],
    /// Particles of cell c are `cell_start[c]..cell_start[c + 1]` (after sorting).
    pub cell_start: Vec<usize>,
    /// Cell of each particle (after sorting: non-decreasing).
    pub cell_of: Vec<u32>,
    /// Periodic axes (copied from the domain).
    pub periodic: [bool; D],
}

/// The largest number of cells we accept per particle before calling the geometry broken
/// (a particle flying far away would otherwise make the grid, and memory, explode).
const MAX_CELLS_PER_PARTICLE: usize = 64;

impl<const D: usize> Default for Grid<D> {
    fn default() -> Self {
        Self {
            origin: [0.0; D],
            width: [1.0; D],
            dims: [1; D],
            cell_start: Vec::new(),
            cell_of: Vec::new(),
            periodic: [false; D],
        }
    }
}

impl<const D: usize> Grid<D> {
    pub fn cell_count(&self) -> usize {
        self.dims.iter().product()
    }

    /// Linear index of integer cell coordinates (x fastest).
    #[inline]
    pub fn linear(&self, c: &[usize; D]) -> usize {
        let mut idx = 0;
        for k in (0..D).rev() {
            idx = idx * self.dims[k] + c[k];
        }
        idx
    }

    /// Integer cell coordinates of a linear index.
    #[inline]
    pub fn coords(&self, mut idx: usize) -> [usize; D] {
        let mut c = [0; D];
        for k in 0..D {
            c[k] = idx % self.dims[k];
            idx /= self.dims[k];
        }
        c
    }

    /// Cell coordinates of a position, clamped to the grid. Clamping is safe: a particle
    /// outside the grid has all its neighbours in the outermost two layers of cells.
    #[inline]
    pub fn cell_coords(&self, x: &Vector<D>) -> [usize; D] {
        std::array::from_fn(|k| {
            let c = ((x[k] - self.origin[k]) / self.width[k]).floor();
            if c < 0.0 {
                0
            } else {
                (c as usize).min(self.dims[k] - 1)
            }
        })
    }

    /// Lays out cells of width ≥ `min_width` over the domain (if given) or the bounding box of
    /// `x`, then counting-sorts the particles by cell. Returns the permutation `order`
    /// (new index i holds old particle `order[i]`); the caller permutes its arrays with it.
    pub fn build(
        &mut self,
        x: &[Vector<D>],
        min_width: f64,
        domain: Option<&Domain<D>>,
    ) -> Result<Vec<u32>, RunError> {
        let n = x.len();
        let (lo, hi, periodic) = match domain {
            Some(d) => (d.min, d.max, d.periodic),
            None => bounding_box(x),
        };
        self.periodic = periodic;
        let mut total = 1usize;
        for k in 0..D {
            let extent = hi[k] - lo[k];
            if !extent.is_finite() {
                return Err(RunError::new(format!(
                    "particle positions are not finite along axis {k}"
                )));
            }
            let cells = if periodic[k] {
                // The cells must tile the period exactly; at least 3 so that the 3-cell
                // stencil never visits a cell twice.
                let c = (extent / min_width).floor() as usize;
                if c < 3 {
                    return Err(RunError::new(format!(
                        "periodic axis {k} is {extent} m long, shorter than 3 cells of {min_width} m"
                    )));
                }
                c
            } else {
                ((extent / min_width).floor() as usize + 1).max(1)
            };
            self.origin[k] = lo[k];
            self.width[k] = if periodic[k] {
                extent / cells as f64
            } else {
                min_width
            };
            self.dims[k] = cells;
            total = total.saturating_mul(cells);
        }
        if total > MAX_CELLS_PER_PARTICLE * n.max(1) + 1024 {
            return Err(RunError::new(format!(
                "the particles span {total} background cells for {n} particles: \
                 some particle has left the flow region (bounding box {lo:?} to {hi:?})"
            )));
        }

        // Counting sort by linear cell index; stable, so the order is deterministic.
        let cells: Vec<u32> = x
            .par_iter()
            .map(|p| self.linear(&self.cell_coords(p)) as u32)
            .collect();
        self.cell_start.clear();
        self.cell_start.resize(total + 1, 0);
        for &c in &cells {
            self.cell_start[c as usize + 1] += 1;
        }
        for c in 0..total {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        let mut next = self.cell_start.clone();
        let mut order = vec![0u32; n];
        for (i, &c) in cells.iter().enumerate() {
            let slot = &mut next[c as usize];
            order[*slot] = i as u32;
            *slot += 1;
        }
        self.cell_of.clear();
        self.cell_of
            .extend(order.iter().map(|&o| cells[o as usize]));
        Ok(order)
    }

    /// Calls `f(cell)` for each cell of the 3^D block around cell `c` (wrapping periodic axes),
    /// in increasing linear order when nothing wraps.
    pub fn for_each_adjacent_cell(&self, c: &[usize; D], mut f: impl FnMut(usize)) {
        let mut offs = [0i64; D];
        let total = 3usize.pow(D as u32);
        'outer: for t in 0..total {
            let mut rem = t;
            for o in offs.iter_mut() {
                *o = (rem % 3) as i64 - 1;
                rem /= 3;
            }
            let mut cc = [0usize; D];
            for k in 0..D {
                let v = c[k] as i64 + offs[k];
                let dim = self.dims[k] as i64;
                if self.periodic[k] {
                    cc[k] = v.rem_euclid(dim) as usize;
                } else if v < 0 || v >= dim {
                    continue 'outer;
                } else {
                    cc[k] = v as usize;
                }
            }
            f(self.linear(&cc));
        }
    }
}

fn bounding_box<const D: usize>(x: &[Vector<D>]) -> (Vector<D>, Vector<D>, [bool; D]) {
    let mut lo = [f64::INFINITY; D];
    let mut hi = [f64::NEG_INFINITY; D];
    for p in x {
        for k in 0..D {
            lo[k] = lo[k].min(p[k]);
            hi[k] = hi[k].max(p[k]);
            if !p[k].is_finite() {
                lo[k] = f64::NAN;
            }
        }
    }
    if x.is_empty() {
        lo = [0.0; D];
        hi = [0.0; D];
    }
    (lo, hi, [false; D])
}

/// CSR neighbour lists: for particle i, entries `start[i]..start[i + 1]`, sorted by distance.
#[derive(Debug, Clone, Default)]
pub struct Neighbors<const D: usize> {
    pub start: Vec<usize>,
    /// Neighbour index j.
    pub j: Vec<u32>,
    /// Distance r_ij (m).
    pub r: Vec<f64>,
    /// Unit vector e_ij from i towards j.
    pub e: Vec<Vector<D>>,
    /// The first `n_pressure[i]` entries of i's list have r < h_p.
    pub n_pressure: Vec<u32>,
}

/// One neighbour entry, used while building a list.
#[derive(Clone, Copy)]
struct Entry<const D: usize> {
    j: u32,
    r: f64,
    e: Vector<D>,
}

impl<const D: usize> Neighbors<D> {
    /// Entries of particle i with r < h_p.
    #[inline]
    pub fn pressure_range(&self, i: usize) -> std::ops::Range<usize> {
        self.start[i]..self.start[i] + self.n_pressure[i] as usize
    }

    /// All entries of particle i.
    #[inline]
    pub fn range(&self, i: usize) -> std::ops::Range<usize> {
        self.start[i]..self.start[i + 1]
    }

    /// Finds, for every particle, the others closer than `cutoff(i)` (particles already in
    /// cell order in `grid`), and marks which are closer than `pressure_radius`.
    pub fn build(
        &mut self,
        grid: &Grid<D>,
        x: &[Vector<D>],
        domain: Option<&Domain<D>>,
        cutoff: impl Fn(usize) -> f64 + Sync,
        pressure_radius: f64,
    ) {
        let n = x.len();
        let separation = |a: &Vector<D>, b: &Vector<D>| -> Vector<D> {
            match domain {
                Some(d) if d.any_periodic() => d.separation(a, b),
                _ => std::array::from_fn(|k| b[k] - a[k]),
            }
        };
        // Each chunk of particles builds its lists locally; concatenating the chunks in order
        // makes the result independent of scheduling.
        const CHUNK: usize = 2048;
        let chunks: Vec<(Vec<u32>, Vec<u32>, Vec<Entry<D>>)> = (0..n.div_ceil(CHUNK))
            .into_par_iter()
            .map(|c| {
                let lo = c * CHUNK;
                let hi = (lo + CHUNK).min(n);
                let mut counts = Vec::with_capacity(hi - lo);
                let mut npress = Vec::with_capacity(hi - lo);
                let mut entries = Vec::with_capacity((hi - lo) * 40);
                let mut local: Vec<Entry<D>> = Vec::with_capacity(256);
                for i in lo..hi {
                    local.clear();
                    let rc = cutoff(i);
                    let rc2 = rc * rc;
                    let xi = &x[i];
                    let ci = grid.coords(grid.cell_of[i] as usize);
                    grid.for_each_adjacent_cell(&ci, |cell| {
                        for j in grid.cell_start[cell]..grid.cell_start[cell + 1] {
                            if j == i {
                                continue;
                            }
                            let d = separation(xi, &x[j]);
                            let r2: f64 = d.iter().map(|v| v * v).sum();
                            if r2 < rc2 && r2 > 0.0 {
                                let r = r2.sqrt();
                                local.push(Entry {
                                    j: j as u32,
                                    r,
                                    e: std::array::from_fn(|k| d[k] / r),
                                });
                            }
                        }
                    });
                    local.sort_unstable_by(|a, b| a.r.total_cmp(&b.r).then(a.j.cmp(&b.j)));
                    counts.push(local.len() as u32);
                    npress.push(local.iter().take_while(|e| e.r < pressure_radius).count() as u32);
                    entries.extend_from_slice(&local);
                }
                (counts, npress, entries)
            })
            .collect();

        self.start.clear();
        self.start.reserve(n + 1);
        self.start.push(0);
        self.n_pressure.clear();
        self.j.clear();
        self.r.clear();
        self.e.clear();
        for (counts, npress, entries) in &chunks {
            for &c in counts {
                let last = *self.start.last().unwrap_or(&0);
                self.start.push(last + c as usize);
            }
            self.n_pressure.extend_from_slice(npress);
            self.j.extend(entries.iter().map(|e| e.j));
            self.r.extend(entries.iter().map(|e| e.r));
            self.e.extend(entries.iter().map(|e| e.e));
        }
    }
}
