//! Neighbour search on background cells ("buckets", docs/method.md §5.2).
//!
//! Cells have width ≥ max(2 h_p, h_v). Every step the particles are counting-sorted by cell,
//! so that particles of one cell are contiguous: this locality makes the neighbour loops
//! cache-friendly and is the finest level of the bucket multigrid. Neighbour lists are two
//! CSR blocks: the pairs within the smaller pressure radius h_p (with their r and e), then
//! the others (j only), each part in increasing neighbour index (the matrix pattern is a
//! merge of the two, with no sort).

use crate::error::RunError;

/// The default skin of the Verlet candidate lists, in particle spacings (case key
/// `verlet_skin_ratio`; docs/performance.md, "Session 8: neighbours"): particles move
/// ≲ 0.05 l per step, so candidates found within the cutoff plus this skin serve several steps.
pub const VERLET_SKIN_RATIO: f64 = 0.3;
use crate::vecd::Vector;
use rayon::prelude::*;

mod verlet;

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
            let d = b[k] - a[k];
            if self.periodic[k] {
                let len = self.max[k] - self.min[k];
                let q = d / len;
                // Most pairs lie within half a period: round(q) = ±0 there, and d − len·(±0)
                // is d + 0 (−0 becomes +0), without the call to `round` (a libm call that
                // showed in the profile of the wall-heavy case).
                if q.abs() < 0.5 {
                    d + 0.0
                } else {
                    d - len * q.round()
                }
            } else {
                d
            }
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
    /// Work storage of [`Grid::build`], kept so that re-sorting allocates nothing: the
    /// unsorted cells, the fill positions, and the permutation it returns.
    cells: Vec<u32>,
    next: Vec<usize>,
    order: Vec<u32>,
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
            cells: Vec::new(),
            next: Vec::new(),
            order: Vec::new(),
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

    /// Sub-cell coordinates of a particle at `x` in cell `c` (its `cell_of`), the cell split
    /// into `split[k]` equal slabs along axis k: `c[k] · split[k] + s` with s the slab of x,
    /// clamped to the cell (a particle outside the grid is in a clamped cell, so it lies in
    /// that cell's outermost slab). A pure function of the position and the grid, the same
    /// bits on any thread count. `split` all 1: the cell itself.
    #[inline]
    pub fn sub_cell_coords(&self, x: &Vector<D>, c: &[usize; D], split: &[u32; D]) -> [u32; D] {
        std::array::from_fn(|k| {
            let s = split[k];
            if s <= 1 {
                return c[k] as u32;
            }
            // The same expression as `cell_coords`, so the fraction is measured from the
            // cell the particle was sorted into.
            let t = (x[k] - self.origin[k]) / self.width[k] - c[k] as f64;
            let slab = (t * s as f64).floor();
            let slab = if slab < 0.0 {
                0
            } else {
                (slab as u32).min(s - 1)
            };
            c[k] as u32 * s + slab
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
    ) -> Result<&[u32], RunError> {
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
        let mut cells = std::mem::take(&mut self.cells);
        cells.clear();
        cells.resize(n, 0);
        cells
            .par_iter_mut()
            .zip(x.par_iter())
            .for_each(|(c, p)| *c = self.linear(&self.cell_coords(p)) as u32);
        self.cell_start.clear();
        self.cell_start.resize(total + 1, 0);
        for &c in &cells {
            self.cell_start[c as usize + 1] += 1;
        }
        for c in 0..total {
            self.cell_start[c + 1] += self.cell_start[c];
        }
        self.next.clone_from(&self.cell_start);
        self.order.clear();
        self.order.resize(n, 0);
        for (i, &c) in cells.iter().enumerate() {
            let slot = &mut self.next[c as usize];
            self.order[*slot] = i as u32;
            *slot += 1;
        }
        self.cell_of.clear();
        self.cell_of
            .extend(self.order.iter().map(|&o| cells[o as usize]));
        self.cells = cells;
        Ok(&self.order)
    }

    /// [`Grid::build`], then the particles of each cell in increasing `ids`: the canonical
    /// order, a function of the positions and ids alone (docs/parallel.md "Particle order").
    /// The counting sort keeps the previous order within a cell, so the result would depend
    /// on the history of the run; a rank of a distributed run, holding other particles in
    /// another order, could not reproduce it. Each cell's run is nearly sorted already (only
    /// the particles that entered the cell this step are out of place), so an insertion sort
    /// costs about one comparison per particle.
    pub fn build_by_id(
        &mut self,
        x: &[Vector<D>],
        ids: &[u32],
        min_width: f64,
        domain: Option<&Domain<D>>,
    ) -> Result<&[u32], RunError> {
        assert_eq!(ids.len(), x.len(), "one id per particle");
        self.build(x, min_width, domain)?;
        let order = &mut self.order;
        for w in self.cell_start.windows(2) {
            let run = &mut order[w[0]..w[1]];
            for k in 1..run.len() {
                let o = run[k];
                let id = ids[o as usize];
                let mut m = k;
                while m > 0 && ids[run[m - 1] as usize] > id {
                    run[m] = run[m - 1];
                    m -= 1;
                }
                run[m] = o;
            }
        }
        Ok(&self.order)
    }

    /// The permutation of the last [`Grid::build`] (new index i holds old particle
    /// `order()[i]`).
    pub fn order(&self) -> &[u32] {
        &self.order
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

    /// The cells of the 3^D block around `x`'s cell `c` (wrapping periodic axes) that can
    /// hold a particle within `cutoff` of `x`, in increasing linear order, and how many there
    /// are. Cells hold consecutive particles, so visiting them in this order meets the
    /// particles in increasing index: the lists come out sorted with no sort. (A periodic
    /// axis has at least 3 cells, so no cell appears twice.)
    ///
    /// A cell is left out when the box of the cell is farther than `cutoff` from `x`: a wall
    /// particle's h_p ball, half a cell wide, reaches 8 of the 27 cells in 3D. The test
    /// keeps a relative margin of 1e-6 on the squared distance, far above the round-off of
    /// the cell bounds and of the distances, so a left-out cell never holds a particle the
    /// full block would have listed: the lists are the same, bit for bit.
    pub fn adjacent_cells(
        &self,
        c: &[usize; D],
        x: &Vector<D>,
        cutoff: f64,
    ) -> ([usize; 27], usize) {
        // Squared distance from x to the lower and to the upper neighbour cell along each
        // axis: to the faces of its own cell (never negative: a particle clamped into the
        // grid's last cell lies beyond its upper face, where no cell is).
        let gap2: [[f64; 2]; D] = std::array::from_fn(|k| {
            let lo = self.origin[k] + c[k] as f64 * self.width[k];
            let hi = self.origin[k] + (c[k] + 1) as f64 * self.width[k];
            [(x[k] - lo).max(0.0).powi(2), (hi - x[k]).max(0.0).powi(2)]
        });
        let reach2 = cutoff * cutoff * (1.0 + 1e-6);
        let mut cells = [0usize; 27];
        let mut len = 0;
        'block: for t in 0..3usize.pow(D as u32) {
            let (mut rem, mut d2) = (t, 0.0);
            let mut cc = [0usize; D];
            for k in 0..D {
                let v = c[k] as i64 + (rem % 3) as i64 - 1;
                d2 += match rem % 3 {
                    0 => gap2[k][0],
                    2 => gap2[k][1],
                    _ => 0.0,
                };
                rem /= 3;
                let dim = self.dims[k] as i64;
                cc[k] = if self.periodic[k] {
                    v.rem_euclid(dim) as usize
                } else if v < 0 || v >= dim {
                    continue 'block;
                } else {
                    v as usize
                };
            }
            if d2 < reach2 {
                cells[len] = self.linear(&cc);
                len += 1;
            }
        }
        // Only a wrapped periodic axis breaks the order.
        if !cells[..len].is_sorted() {
            cells[..len].sort_unstable();
        }
        (cells, len)
    }

    /// The cells that can hold a particle within `reach` of `x` (in cell `c`), however many
    /// layers of cells that takes (the Verlet candidates reach beyond one cell), into `out`
    /// in increasing linear order, each once (a periodic axis with fewer cells than the
    /// block wraps onto itself). The same box test as [`Grid::adjacent_cells`].
    pub fn cells_in_reach(&self, c: &[usize; D], x: &Vector<D>, reach: f64, out: &mut Vec<usize>) {
        out.clear();
        let layers: [i64; D] =
            std::array::from_fn(|k| ((reach / self.width[k]).ceil() as i64).max(1));
        // Distance from x to the faces of its own cell along each axis.
        let faces: [[f64; 2]; D] = std::array::from_fn(|k| {
            let lo = self.origin[k] + c[k] as f64 * self.width[k];
            let hi = self.origin[k] + (c[k] + 1) as f64 * self.width[k];
            [(x[k] - lo).max(0.0), (hi - x[k]).max(0.0)]
        });
        let reach2 = reach * reach * (1.0 + 1e-6);
        let total: i64 = layers.iter().map(|&m| 2 * m + 1).product();
        'block: for t in 0..total {
            let (mut rem, mut d2) = (t, 0.0);
            let mut cc = [0usize; D];
            for k in 0..D {
                let side = 2 * layers[k] + 1;
                let o = rem % side - layers[k];
                rem /= side;
                let gap = match o {
                    0 => 0.0,
                    o if o < 0 => faces[k][0] + (-o - 1) as f64 * self.width[k],
                    o => faces[k][1] + (o - 1) as f64 * self.width[k],
                };
                d2 += gap * gap;
                let (v, dim) = (c[k] as i64 + o, self.dims[k] as i64);
                cc[k] = if self.periodic[k] {
                    v.rem_euclid(dim) as usize
                } else if v < 0 || v >= dim {
                    continue 'block;
                } else {
                    v as usize
                };
            }
            if d2 < reach2 {
                out.push(self.linear(&cc));
            }
        }
        if !out.is_sorted() {
            out.sort_unstable();
            out.dedup();
        }
    }
}

/// The box of the positions as `Grid::build` takes it without a domain: (min, max, no
/// periodic axis); a non-finite coordinate makes its axis' min NaN, no positions give a
/// zero box.
pub fn bounding_box<const D: usize>(x: &[Vector<D>]) -> (Vector<D>, Vector<D>, [bool; D]) {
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

/// Neighbour lists in two CSR blocks: first the entries with r < h_p of every particle
/// (particle i's are `near_start[i]..near_start[i + 1]`), then the others (i's are
/// `far_start[i]..far_start[i + 1]`, past all the near ones), each part in increasing j.
///
/// Only the near entries keep their geometry (`r`, `e`, indexed like `j`): they are read by
/// every pressure-radius loop (strain, C, D, f^p) several times per step. The far entries,
/// ~90 % of a 3D fluid list (h_p = 2.1 l against the coupling radius 3.1 l), are read only
/// by the shear viscosity, the matrix-free fine operator's build, surface tension and the
/// wall guard, which form r and e from the positions ([`Neighbors::geometry`]) with the
/// same operations as the search, so they get the same bits; storing them cost 8 (D + 1)
/// bytes per entry, 32 of the 36 bytes of a 3D entry.
///
/// Built in place in two passes over the particles: one counts each particle's entries
/// (within h_p and beyond), prefix sums turn the counts into the starts, and the second
/// writes each particle's entries straight into its final slices, so the lists hold no
/// storage but their own (see [`fit_length`]); the per-chunk entry buffers they were built
/// in before, kept between steps, took 63 % of the neighbour memory. Searching twice cost
/// 14 % (3D dam break) to 30 % (thick walls) more CPU time than one search into buffers;
/// leaving out the cells beyond the cutoff ([`Grid::adjacent_cells`]) more than pays for it.
#[derive(Debug, Clone, Default)]
pub struct Neighbors<const D: usize> {
    /// Particle i's entries within h_p are `near_start[i]..near_start[i + 1]`.
    pub near_start: Vec<usize>,
    /// Particle i's other entries are `far_start[i]..far_start[i + 1]`
    /// (`far_start[0]` = the number of near entries).
    pub far_start: Vec<usize>,
    /// Neighbour index j of every entry.
    pub j: Vec<u32>,
    /// Distance r_ij (m) of the near entries.
    pub r: Vec<f64>,
    /// Unit vector e_ij from i towards j of the near entries, when kept
    /// ([`Neighbors::set_keep_unit_vectors`]); empty otherwise, and [`Neighbors::geometry`]
    /// forms them from the positions with the search's own operations (the same bits).
    e: Vec<Vector<D>>,
    /// Whether the builds store `e`: 24 bytes per entry within h_p, the largest array of a
    /// 3D run (18 % of the peak of the 3D dam break at l = 1e-3), worth keeping only where
    /// the unit vectors are read many times per step (the assembled and streamed operators
    /// form C of every pair of a row's neighbours); the matrix-free operator reads each a
    /// handful of times per step.
    keep_e: bool,
    /// The domain the lists were built with if it has a periodic axis (minimum image), so
    /// that [`Neighbors::geometry`] separates the pairs the way the search did.
    periodic: Option<Domain<D>>,
    /// The Verlet candidates [`Neighbors::update`] filters the lists from.
    verlet: verlet::Candidates<D>,
}

/// Particles per parallel task of both passes. Each particle's list depends on nothing but
/// the positions, so the split only balances the threads; it does not change a bit.
const CHUNK: usize = 512;

/// Spare capacity taken when a list array must grow: 1/64 (1.6 %) of the new length, so
/// that a count creeping up from step to step reallocates rarely, where `Vec`'s own growth
/// would double the array.
const GROWTH_DIVISOR: usize = 64;

/// Sets `v` to `len` elements whose values the caller overwrites. The storage is kept when
/// it is large enough; otherwise it is replaced (the old one freed first: its contents are
/// not needed) by one of exactly `len` the first time, `len` plus [`GROWTH_DIVISOR`] spare
/// after, so the capacity stays within 1.6 % of the largest length ever asked for.
fn fit_length<T: Copy>(v: &mut Vec<T>, len: usize, fill: T) {
    if len > v.capacity() {
        // The first build allocates exactly; only a list that has grown takes spare room.
        let spare = if v.capacity() == 0 {
            0
        } else {
            len / GROWTH_DIVISOR
        };
        *v = Vec::new();
        v.reserve_exact(len + spare);
    }
    v.resize(len, fill);
}

/// Sizes the unit vectors `e` for `n_near` entries if they are kept, else frees them.
fn fit_unit_vectors<const D: usize>(e: &mut Vec<Vector<D>>, keep: bool, n_near: usize) {
    if keep {
        fit_length(e, n_near, [0.0; D]);
    } else {
        *e = Vec::new();
    }
}

/// x_j − x_i (minimum image under `periodic`) and its squared length: the one place the
/// search and [`Neighbors::geometry`] separate a pair, so both get the same bits.
#[inline]
fn separation<const D: usize>(
    periodic: Option<&Domain<D>>,
    xi: &Vector<D>,
    xj: &Vector<D>,
) -> (Vector<D>, f64) {
    let d = match periodic {
        Some(domain) => domain.separation(xi, xj),
        None => std::array::from_fn(|k| xj[k] - xi[k]),
    };
    let r2: f64 = d.iter().map(|v| v * v).sum();
    (d, r2)
}

/// The unit vector d / r.
#[inline]
fn unit<const D: usize>(d: &Vector<D>, r: f64) -> Vector<D> {
    std::array::from_fn(|k| d[k] / r)
}

/// What both passes search with: the one place that decides whether j is a neighbour of i
/// and on which side of h_p it lies, so that the fill pass finds exactly what the counting
/// pass counted.
struct Search<'a, const D: usize> {
    grid: &'a Grid<D>,
    x: &'a [Vector<D>],
    /// The domain if it has a periodic axis (minimum image), else plain differences.
    periodic: Option<&'a Domain<D>>,
    pressure_radius: f64,
}

impl<const D: usize> Search<'_, D> {
    /// Calls `f(j, d, r, near)` for every j ≠ i with 0 < r_ij < `cutoff`, in increasing j:
    /// d = x_j − x_i (minimum image), near = r < h_p.
    #[inline]
    fn for_each_neighbour(
        &self,
        i: usize,
        cutoff: f64,
        mut f: impl FnMut(usize, &Vector<D>, f64, bool),
    ) {
        let (grid, x) = (self.grid, self.x);
        let rc2 = cutoff * cutoff;
        let xi = &x[i];
        let ci = grid.coords(grid.cell_of[i] as usize);
        let (cells, n_cells) = grid.adjacent_cells(&ci, xi, cutoff);
        for &cell in &cells[..n_cells] {
            for j in grid.cell_start[cell]..grid.cell_start[cell + 1] {
                if j == i {
                    continue;
                }
                let (d, r2) = separation(self.periodic, xi, &x[j]);
                if r2 < rc2 && r2 > 0.0 {
                    let r = r2.sqrt();
                    f(j, &d, r, r < self.pressure_radius);
                }
            }
        }
    }

    /// Entries of particle i: (within h_p, the others).
    fn count(&self, i: usize, cutoff: f64) -> (usize, usize) {
        let (mut near, mut far) = (0, 0);
        self.for_each_neighbour(i, cutoff, |_, _, _, is_near| {
            if is_near {
                near += 1;
            } else {
                far += 1;
            }
        });
        (near, far)
    }

    /// Writes particle i's entries into its slices (of the lengths counted): those within
    /// h_p with their geometry (`e_near` empty: r only), the others' j only, each in the
    /// increasing j of the search.
    fn fill(
        &self,
        i: usize,
        cutoff: f64,
        j_near: &mut [u32],
        r_near: &mut [f64],
        e_near: &mut [Vector<D>],
        j_far: &mut [u32],
    ) {
        let (mut near, mut far) = (0, 0);
        self.for_each_neighbour(i, cutoff, |j, d, r, is_near| {
            if is_near {
                j_near[near] = j as u32;
                r_near[near] = r;
                if let Some(e) = e_near.get_mut(near) {
                    *e = unit(d, r);
                }
                near += 1;
            } else {
                j_far[far] = j as u32;
                far += 1;
            }
        });
        debug_assert_eq!(
            (near, far),
            (j_near.len(), j_far.len()),
            "particle {i}: recount"
        );
    }
}

impl<const D: usize> Neighbors<D> {
    /// Number of particles the lists were built for.
    #[inline]
    pub fn particles(&self) -> usize {
        self.near_start.len().saturating_sub(1)
    }

    /// Entries of particle i with r < h_p (they index `j`, `r`, `e`).
    #[inline]
    pub fn pressure_range(&self, i: usize) -> std::ops::Range<usize> {
        self.near_start[i]..self.near_start[i + 1]
    }

    /// Entries of particle i with r ≥ h_p (they index `j` only).
    #[inline]
    pub fn far_range(&self, i: usize) -> std::ops::Range<usize> {
        self.far_start[i]..self.far_start[i + 1]
    }

    /// All entries of particle i: those within h_p, then the others.
    #[inline]
    pub fn range(
        &self,
        i: usize,
    ) -> std::iter::Chain<std::ops::Range<usize>, std::ops::Range<usize>> {
        self.pressure_range(i).chain(self.far_range(i))
    }

    /// Number of entries of particle i.
    #[inline]
    pub fn len(&self, i: usize) -> usize {
        self.pressure_range(i).len() + self.far_range(i).len()
    }

    /// Whether entry `e` lies within h_p (and has its geometry stored).
    #[inline]
    pub fn is_near(&self, e: usize) -> bool {
        e < self.r.len()
    }

    /// (r_ij, e_ij) of entry `e` of particle i, `x` the positions the lists were built
    /// from: stored for the entries within h_p, formed from `x` for the others with the
    /// search's own operations (the same bits it had when it listed the pair).
    #[inline]
    pub fn geometry(&self, i: usize, e: usize, x: &[Vector<D>]) -> (f64, Vector<D>) {
        if self.is_near(e) {
            let r = self.r[e];
            if self.e.is_empty() {
                let d = separation(self.periodic.as_ref(), &x[i], &x[self.j[e] as usize]).0;
                (r, unit(&d, r))
            } else {
                (r, self.e[e])
            }
        } else {
            let (d, r2) = separation(self.periodic.as_ref(), &x[i], &x[self.j[e] as usize]);
            let r = r2.sqrt();
            (r, unit(&d, r))
        }
    }

    /// e_ij of entry `e` of particle i (see [`Neighbors::geometry`]).
    #[inline]
    pub fn unit_vector(&self, i: usize, e: usize, x: &[Vector<D>]) -> Vector<D> {
        self.geometry(i, e, x).1
    }

    /// The stored unit vectors of the entries within h_p (empty unless kept).
    pub fn stored_unit_vectors(&self) -> &[Vector<D>] {
        &self.e
    }

    /// Frees the stored unit vectors until the next build, which stores them again if they
    /// are kept: meanwhile [`Neighbors::geometry`] forms them from the positions (the same
    /// bits). For the assembled operators, which read them many times while A is assembled
    /// and a handful of times after (pressure, dissipation): 24 B per entry within h_p off
    /// the solve's peak (0.16 GB of the 3D inclusions at l = 0.02, docs/solver.md).
    pub fn release_unit_vectors(&mut self) {
        self.e = Vec::new();
    }

    /// Whether the next builds store the unit vectors of the entries within h_p (see the
    /// field `keep_e`); either way [`Neighbors::geometry`] returns the same bits.
    pub fn set_keep_unit_vectors(&mut self, keep: bool) {
        self.keep_e = keep;
    }

    /// r_ij of entry `e` of particle i (see [`Neighbors::geometry`]).
    #[inline]
    pub fn distance(&self, i: usize, e: usize, x: &[Vector<D>]) -> f64 {
        if self.is_near(e) {
            self.r[e]
        } else {
            separation(self.periodic.as_ref(), &x[i], &x[self.j[e] as usize])
                .1
                .sqrt()
        }
    }

    /// Finds, for every particle, the others closer than `cutoff(i)` (particles already in
    /// cell order in `grid`), and marks which are closer than `pressure_radius`. Reuses the
    /// storage of the previous build.
    pub fn build(
        &mut self,
        grid: &Grid<D>,
        x: &[Vector<D>],
        domain: Option<&Domain<D>>,
        cutoff: impl Fn(usize) -> f64 + Sync,
        pressure_radius: f64,
    ) {
        let n = x.len();
        self.periodic = domain.filter(|d| d.any_periodic()).cloned();
        let search = Search {
            grid,
            x,
            periodic: self.periodic.as_ref(),
            pressure_radius,
        };

        // Pass 1: each particle's counts in near_start[i + 1] and far_start[i + 1].
        fit_length(&mut self.near_start, n + 1, 0);
        fit_length(&mut self.far_start, n + 1, 0);
        self.near_start[1..]
            .par_chunks_mut(CHUNK)
            .zip(self.far_start[1..].par_chunks_mut(CHUNK))
            .enumerate()
            .for_each(|(c, (near, far))| {
                for (k, (near, far)) in near.iter_mut().zip(far).enumerate() {
                    let i = c * CHUNK + k;
                    (*near, *far) = search.count(i, cutoff(i));
                }
            });
        self.near_start[0] = 0;
        for i in 0..n {
            self.near_start[i + 1] += self.near_start[i];
        }
        let n_near = self.near_start[n];
        self.far_start[0] = n_near;
        for i in 0..n {
            self.far_start[i + 1] += self.far_start[i];
        }
        let entries = self.far_start[n];

        // Pass 2: every chunk of particles writes its entries into its own parts of the
        // arrays (disjoint slices, cut in order).
        fit_length(&mut self.j, entries, 0);
        fit_length(&mut self.r, n_near, 0.0);
        let keep_e = self.keep_e;
        fit_unit_vectors(&mut self.e, keep_e, n_near);
        let (near_start, far_start) = (&self.near_start, &self.far_start);
        let mut parts = Vec::with_capacity(n.div_ceil(CHUNK));
        let (j_near, j_far) = self.j.split_at_mut(n_near);
        let (mut jn_rest, mut r_rest, mut e_rest, mut jf_rest) =
            (j_near, &mut self.r[..], &mut self.e[..], j_far);
        for lo in (0..n).step_by(CHUNK) {
            let hi = (lo + CHUNK).min(n);
            let near = near_start[hi] - near_start[lo];
            let far = far_start[hi] - far_start[lo];
            let (jn, jnt) = std::mem::take(&mut jn_rest).split_at_mut(near);
            let (r, rt) = std::mem::take(&mut r_rest).split_at_mut(near);
            let (e, et) = std::mem::take(&mut e_rest).split_at_mut(if keep_e { near } else { 0 });
            let (jf, jft) = std::mem::take(&mut jf_rest).split_at_mut(far);
            (jn_rest, r_rest, e_rest, jf_rest) = (jnt, rt, et, jft);
            parts.push((lo..hi, jn, r, e, jf));
        }
        parts.into_par_iter().for_each(|(particles, jn, r, e, jf)| {
            let (near_base, far_base) = (near_start[particles.start], far_start[particles.start]);
            for i in particles {
                let near = near_start[i] - near_base..near_start[i + 1] - near_base;
                let far = far_start[i] - far_base..far_start[i + 1] - far_base;
                let e = if keep_e {
                    &mut e[near.clone()]
                } else {
                    &mut []
                };
                search.fill(
                    i,
                    cutoff(i),
                    &mut jn[near.clone()],
                    &mut r[near],
                    e,
                    &mut jf[far],
                );
            }
        });
    }
}

impl<const D: usize> Grid<D> {
    /// Heap bytes of the cell arrays and the sort's work storage.
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        b(&self.cell_start) + b(&self.cell_of) + b(&self.cells) + b(&self.next) + b(&self.order)
    }
}

impl<const D: usize> Neighbors<D> {
    /// Heap bytes of the lists (all the storage they keep).
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        b(&self.near_start)
            + b(&self.far_start)
            + b(&self.j)
            + b(&self.r)
            + b(&self.e)
            + self.verlet.heap_bytes()
    }
}
