//! Assembly of the implicit velocity system A U = b (docs/method.md §5, paper eq. 4):
//!
//!   A = (ρ/Δt) I + K_μ + C Λ Cᵀ,   b = (ρ/Δt) u* + (viscous pull of walls) − C p,
//!
//! with u* = u + Δt g, C[i,m] = e_im |w'(r_im, h_p)| (m ≠ i), C[i,i] = Σ_j e_ij |w'(r_ij, h_p)|,
//! and p_m = κ_m max(ε_m, 0) − λ_m D_m(wall velocities only). Each term's part of a row is
//! written in its file under [`super::terms`]; this module orders them and owns the pattern.
//! Rows are assembled independently (gathering, no scatter), so the assembly is parallel and
//! deterministic.

use super::model::FluidIndex;
use super::terms::{
    BulkViscosity, Dissipation, Elasticity, Gravity, Row, ShearViscosity, State, SurfaceTension,
};
use crate::linalg::block_csr::{Block, BlockCsr};
use crate::linalg::sym_csr::SymmetricBlockCsr;
use crate::neighbor::Neighbors;
use crate::particles::Particles;
use crate::vecd::{self, Vector};
use rayon::prelude::*;

/// The assembled system and the per-particle quantities it was built from.
#[derive(Debug, Clone, Default)]
pub struct Assembly<const D: usize> {
    pub matrix: BlockCsr<D>,
    /// Right-hand side b (length D · rows).
    pub rhs: Vec<f64>,
    /// Known part of the pressure p_m for every particle.
    pub known_pressure: Vec<f64>,
}

/// Builds A and b for the fluid velocities at the current positions. `particles.u` holds the
/// previous fluid velocities and the walls' prescribed velocities; `particles.strain` is
/// current. `out` decides what is kept of the rows: an [`Assembly`] stores A, a
/// [`Streamed`] sink only b and the block sums of A₁ = P₀ᵀ A P₀ (see [`stream_system`]).
pub fn assemble<const D: usize>(s: &State<D>, fluid: &FluidIndex, out: &mut impl RowSink<D>) {
    // The order of the terms within a row is part of the result's bits: inertia and gravity,
    // K_μ, −C p, C Λ Cᵀ, then surface tension's force (explicit, from a per-particle buffer;
    // absent without surface tension, which leaves the bits of b as they were).
    let surface = SurfaceTension.fluid_force(s);
    assemble_rows(
        s,
        fluid,
        out,
        |m| known_pressure(s, m),
        |row, p| {
            let pi = row.particle;
            let mass = s.model.material(s.particles, pi).density / s.model.dt;
            for r in 0..D {
                row.vals[row.diag][r][r] += mass;
            }
            // b starts from (ρ/Δt) u*, u* = u + Δt g.
            let (u, g) = (&s.particles.u[pi], Gravity.acceleration(s, pi));
            row.rhs = std::array::from_fn(|k| mass * (u[k] + s.model.dt * g[k]));
            ShearViscosity.add_to_row(s, row);
            subtract_known_pressure(s, row, p);
            BulkViscosity.add_to_row(s, row);
            if let Some(f) = &surface {
                vecd::axpy(&mut row.rhs, 1.0, &f[pi]);
            }
        },
    );
}

/// p_m of the known quantities: κ's pressure of the strain and λ's of the known velocities.
#[inline]
fn known_pressure<const D: usize>(s: &State<D>, m: usize) -> f64 {
    Elasticity.pressure(s, m) + BulkViscosity.known_pressure(s, m)
}

/// b alone, with the known pressures, into `out` (its matrix left empty): the sums
/// [`assemble`] adds to each row's b, in the same order and so with the same bits, without
/// forming A's blocks. For operator modes that do not keep A: in 3D a row's C Λ Cᵀ blocks are
/// ~600 outer products, its b a few dozen vector updates.
pub fn assemble_rhs<const D: usize>(s: &State<D>, fluid: &FluidIndex, out: &mut Assembly<D>) {
    let surface = SurfaceTension.fluid_force(s);
    let mut p = std::mem::take(&mut out.known_pressure);
    p.clear();
    p.resize(s.particles.len(), 0.0);
    p.par_iter_mut()
        .enumerate()
        .for_each(|(m, p)| *p = known_pressure(s, m));
    out.matrix = BlockCsr::default();
    out.rhs.clear();
    out.rhs.resize(fluid.rows() * D, 0.0);
    out.rhs
        .par_chunks_mut(D)
        .zip(fluid.particle.par_iter())
        .with_min_len(64)
        .for_each(|(rhs, &pi)| {
            let pi = pi as usize;
            let mass = s.model.material(s.particles, pi).density / s.model.dt;
            let (u, g) = (&s.particles.u[pi], Gravity.acceleration(s, pi));
            let mut b: Vector<D> = std::array::from_fn(|k| mass * (u[k] + s.model.dt * g[k]));
            ShearViscosity.add_known_pull(s, pi, &mut b);
            subtract_known_pressure_at(s, pi, &mut b, &p);
            if let Some(f) = &surface {
                vecd::axpy(&mut b, 1.0, &f[pi]);
            }
            rhs.copy_from_slice(&b);
        });
    out.known_pressure = p;
}

/// One dissipative term's part of the system alone: its matrix K (fluid blocks, in A's
/// pattern) and its part of b (what known velocities give). For tests and diagnostics: K U − b
/// must be the term's direct −f(U).
pub fn assemble_dissipation<const D: usize>(
    term: &dyn Dissipation<D>,
    s: &State<D>,
    fluid: &FluidIndex,
    out: &mut Assembly<D>,
) {
    assemble_rows(
        s,
        fluid,
        out,
        |m| term.known_pressure(s, m),
        |row, p| {
            term.add_to_row(s, row);
            subtract_known_pressure(s, row, p);
        },
    );
}

/// b −= Σ_m C[i,m] p_m over m = i and the neighbours m of i within h_p.
#[inline]
fn subtract_known_pressure<const D: usize>(s: &State<D>, row: &mut Row<D>, p: &[f64]) {
    subtract_known_pressure_at(s, row.particle, &mut row.rhs, p);
}

#[inline]
fn subtract_known_pressure_at<const D: usize>(
    s: &State<D>,
    pi: usize,
    rhs: &mut Vector<D>,
    p: &[f64],
) {
    vecd::axpy(rhs, -p[pi], &s.pairs.c_self[pi]);
    for e in s.nbrs.pressure_range(pi) {
        let m = s.nbrs.j[e] as usize;
        vecd::axpy(rhs, -p[m], &s.pairs.c(s.nbrs, &s.particles.x, pi, e));
    }
}

/// The row driver: the known pressure of every particle, then `fill` for every row (values
/// zeroed, b zero), handed to the sink.
fn assemble_rows<const D: usize>(
    s: &State<D>,
    fluid: &FluidIndex,
    out: &mut impl RowSink<D>,
    known_pressure: impl Fn(usize) -> f64 + Sync,
    fill: impl Fn(&mut Row<D>, &[f64]) + Sync,
) {
    let mut p = std::mem::take(out.known_pressure_mut());
    p.clear();
    p.resize(s.particles.len(), 0.0);
    p.par_iter_mut()
        .enumerate()
        .for_each(|(m, p)| *p = known_pressure(m));
    out.take_rows(s, fluid, &p, fill);
    *out.known_pressure_mut() = p;
}

/// What the assembly does with the rows of A it fills: store them ([`Assembly`]) or reduce
/// them as they come ([`Streamed`]). Rows are filled by one shared driver, so every term of
/// a row (present or future) reaches every sink in the same order.
pub trait RowSink<const D: usize> {
    /// The known pressure p_m of every particle (filled before the rows).
    fn known_pressure_mut(&mut self) -> &mut Vec<f64>;
    /// Calls `fill(row, p)` for every fluid row and keeps what this sink keeps of it.
    fn take_rows(
        &mut self,
        s: &State<D>,
        fluid: &FluidIndex,
        p: &[f64],
        fill: impl Fn(&mut Row<D>, &[f64]) + Sync,
    );
}

impl<const D: usize> RowSink<D> for Assembly<D> {
    fn known_pressure_mut(&mut self) -> &mut Vec<f64> {
        &mut self.known_pressure
    }

    /// The pattern, then every row in parallel, in place in A.
    fn take_rows(
        &mut self,
        s: &State<D>,
        fluid: &FluidIndex,
        p: &[f64],
        fill: impl Fn(&mut Row<D>, &[f64]) + Sync,
    ) {
        build_pattern(s.particles, s.nbrs, fluid, &mut self.matrix);

        let rows = fluid.rows();
        self.rhs.clear();
        self.rhs.resize(rows * D, 0.0);
        let matrix = &mut self.matrix;
        let row_ptr = &matrix.row_ptr;
        let col = &matrix.col;
        let row_vals = split_rows_mut(&mut matrix.val, row_ptr);

        row_vals
            .into_par_iter()
            .zip(self.rhs.par_chunks_mut(D))
            .enumerate()
            .for_each_init(
                // Slot of each fluid row in the current row, set for the row's columns: an
                // O(1) lookup instead of a binary search per contribution (~130 per row in
                // 2D). Entries left from earlier rows are never trusted: a slot counts only if
                // the row's column there is the one looked up, so the map needs no reset.
                || vec![u32::MAX; rows],
                |slot_of, (i, (vals, rhs))| {
                    let cols = &col[row_ptr[i]..row_ptr[i + 1]];
                    for (sl, &c) in cols.iter().enumerate() {
                        slot_of[c as usize] = sl as u32;
                    }
                    for v in vals.iter_mut() {
                        *v = [[0.0; D]; D];
                    }
                    let mut row = Row::new(fluid.particle[i] as usize, vals, cols, slot_of, fluid);
                    fill(&mut row, p);
                    rhs.copy_from_slice(&row.rhs);
                },
            );
    }
}

/// The system without A: b and the known pressures in `assembly` (its matrix left empty),
/// and, if an aggregation of the rows is given, A₁ = P₀ᵀ A P₀ for the piecewise-constant P₀
/// of that aggregation (`agg[i]`: aggregate of fluid row i, `n_coarse` aggregates).
pub struct Streamed<'a, const D: usize> {
    pub assembly: &'a mut Assembly<D>,
    pub aggregation: Option<(&'a [u32], usize)>,
    /// With an aggregation: the coarse rows to form (`wanted[I]`), the others left empty
    /// and their fine rows neither filled nor their b set (0); every row if `None`.
    pub wanted: Option<&'a [bool]>,
    /// A₁, when an aggregation was given.
    pub coarse: BlockCsr<D>,
}

/// b (and the known pressures) into `out`, A₁ = P₀ᵀ A P₀ too if `aggregation` is given,
/// without storing A: each row of A is filled into scratch by the same row fill as
/// [`assemble`] and reduced at once. Block (I, J) of A₁ is Σ of A's blocks (i, j) with
/// agg[i] = I and agg[j] = J; coarse row I is gathered from its fine rows in increasing
/// order, their blocks in column order, so the result does not depend on the thread count.
/// Scratch: one row per thread plus one lookup of 4 bytes per fluid row per thread.
pub fn stream_system<const D: usize>(
    s: &State<D>,
    fluid: &FluidIndex,
    aggregation: Option<(&[u32], usize)>,
    out: &mut Assembly<D>,
) -> BlockCsr<D> {
    stream_coarse_rows(s, fluid, aggregation, None, out)
}

/// [`stream_system`] forming only the coarse rows I with `wanted[I]` (all if `None`): each
/// of them the bits [`stream_system`] gives it (the same fine rows, fill and order), the
/// others empty, their fine rows not filled and their b left 0. For a rank, whose ghost
/// rows' coarse rows are incomplete and dropped: filling those fine rows was ~30 % of the
/// build's streaming on small pieces (docs/parallel.md, "Cost on the ranks").
pub fn stream_coarse_rows<const D: usize>(
    s: &State<D>,
    fluid: &FluidIndex,
    aggregation: Option<(&[u32], usize)>,
    wanted: Option<&[bool]>,
    out: &mut Assembly<D>,
) -> BlockCsr<D> {
    out.matrix = BlockCsr::default();
    let mut sink = Streamed {
        assembly: out,
        aggregation,
        wanted,
        coarse: BlockCsr::default(),
    };
    assemble(s, fluid, &mut sink);
    sink.coarse
}

/// b and the known pressures into `out` (its matrix left empty), A into `upper` as its upper
/// block triangle only: the full A is never allocated. Each row is filled by the same row
/// fill as [`assemble`] (in one thread's scratch, the pattern [`build_pattern`] gives it) and
/// its blocks j ≥ i copied out, so the triangle is the bits of
/// `SymmetricBlockCsr::new(&A)` for the A that [`assemble`] stores, and b is its b.
/// Scratch: one row per thread plus one lookup of 4 bytes per fluid row per thread.
pub fn assemble_upper<const D: usize>(
    s: &State<D>,
    fluid: &FluidIndex,
    out: &mut Assembly<D>,
    upper: &mut SymmetricBlockCsr<D>,
) {
    out.matrix = BlockCsr::default();
    let mut sink = UpperOnly {
        assembly: out,
        upper,
    };
    assemble(s, fluid, &mut sink);
}

/// The sink of [`assemble_upper`]: b and the known pressures in `assembly`, A's upper block
/// triangle in `upper`.
pub struct UpperOnly<'a, const D: usize> {
    pub assembly: &'a mut Assembly<D>,
    pub upper: &'a mut SymmetricBlockCsr<D>,
}

impl<const D: usize> RowSink<D> for UpperOnly<'_, D> {
    fn known_pressure_mut(&mut self) -> &mut Vec<f64> {
        &mut self.assembly.known_pressure
    }

    fn take_rows(
        &mut self,
        s: &State<D>,
        fluid: &FluidIndex,
        p: &[f64],
        fill: impl Fn(&mut Row<D>, &[f64]) + Sync,
    ) {
        let rows = fluid.rows();
        let rhs = &mut self.assembly.rhs;
        rhs.clear();
        rhs.resize(rows * D, 0.0);
        // Blocks j ≥ i of every row: the pattern's columns counted first (a pass over the
        // neighbour lists, far cheaper than the blocks), so the triangle is written in place.
        let lens: Vec<usize> = (0..rows)
            .into_par_iter()
            .with_min_len(256)
            .map(|i| {
                row_columns(s.particles, s.nbrs, fluid, i)
                    .filter(|&c| c as usize >= i)
                    .count()
            })
            .collect();
        self.upper.assign_upper_rows(&lens, |triangle_rows| {
            triangle_rows
                .into_par_iter()
                .zip(rhs.par_chunks_mut(D))
                .enumerate()
                .for_each_init(
                    || RowScratch::new(rows),
                    |scratch, (i, ((cols, vals), b))| {
                        b.copy_from_slice(&scratch.fill(s, fluid, i, p, &fill));
                        let first = scratch.cols.partition_point(|&c| (c as usize) < i);
                        cols.copy_from_slice(&scratch.cols[first..]);
                        vals.copy_from_slice(&scratch.vals[first..]);
                    },
                );
        });
    }
}

/// One row of A at a time: its pattern, values and the slot lookup of the pattern.
struct RowScratch<const D: usize> {
    slot_of: Vec<u32>,
    cols: Vec<u32>,
    vals: Vec<Block<D>>,
}

impl<const D: usize> RowScratch<D> {
    fn new(rows: usize) -> Self {
        Self {
            slot_of: vec![u32::MAX; rows],
            cols: Vec::new(),
            vals: Vec::new(),
        }
    }

    /// Fills fluid row i (pattern as [`build_pattern`] gives it) and returns its b.
    fn fill(
        &mut self,
        s: &State<D>,
        fluid: &FluidIndex,
        i: usize,
        p: &[f64],
        fill: &(impl Fn(&mut Row<D>, &[f64]) + Sync),
    ) -> Vector<D> {
        self.cols.clear();
        self.cols.extend(row_columns(s.particles, s.nbrs, fluid, i));
        for (sl, &c) in self.cols.iter().enumerate() {
            self.slot_of[c as usize] = sl as u32;
        }
        self.vals.clear();
        self.vals.resize(self.cols.len(), [[0.0; D]; D]);
        let mut row = Row::new(
            fluid.particle[i] as usize,
            &mut self.vals,
            &self.cols,
            &self.slot_of,
            fluid,
        );
        fill(&mut row, p);
        row.rhs
    }
}

/// One coarse row of A₁ being summed: its columns in order of appearance, their blocks, and
/// the slot of each aggregate (trusted only if the column there matches, as in a [`Row`]).
struct CoarseRowScratch<const D: usize> {
    slot_of: Vec<u32>,
    cols: Vec<u32>,
    vals: Vec<Block<D>>,
}

impl<const D: usize> CoarseRowScratch<D> {
    fn add(&mut self, j: u32, block: &Block<D>) {
        let sl = self.slot_of[j as usize] as usize;
        let sl = if self.cols.get(sl) == Some(&j) {
            sl
        } else {
            self.slot_of[j as usize] = self.cols.len() as u32;
            self.cols.push(j);
            self.vals.push([[0.0; D]; D]);
            self.cols.len() - 1
        };
        for r in 0..D {
            for c in 0..D {
                self.vals[sl][r][c] += block[r][c];
            }
        }
    }
}

/// Coarse row I of A₁: columns ascending with their blocks, and b of its fine rows.
type CoarseRow<const D: usize> = (Vec<u32>, Vec<Block<D>>, Vec<Vector<D>>);

impl<const D: usize> RowSink<D> for Streamed<'_, D> {
    fn known_pressure_mut(&mut self) -> &mut Vec<f64> {
        &mut self.assembly.known_pressure
    }

    fn take_rows(
        &mut self,
        s: &State<D>,
        fluid: &FluidIndex,
        p: &[f64],
        fill: impl Fn(&mut Row<D>, &[f64]) + Sync,
    ) {
        let rows = fluid.rows();
        let rhs = &mut self.assembly.rhs;
        rhs.clear();
        rhs.resize(rows * D, 0.0);
        let Some((agg, n_coarse)) = self.aggregation else {
            rhs.par_chunks_mut(D).enumerate().for_each_init(
                || RowScratch::new(rows),
                |scratch, (i, b)| b.copy_from_slice(&scratch.fill(s, fluid, i, p, &fill)),
            );
            return;
        };
        assert_eq!(agg.len(), rows, "one aggregate per fluid row");
        if let Some(w) = self.wanted {
            assert_eq!(w.len(), n_coarse, "one flag per aggregate");
        }
        let wanted = self.wanted;
        // The fine rows of each aggregate, in increasing order (a counting sort).
        let mut start = vec![0usize; n_coarse + 1];
        for &a in agg {
            start[a as usize + 1] += 1;
        }
        for k in 0..n_coarse {
            start[k + 1] += start[k];
        }
        let mut members = vec![0u32; rows];
        let mut next = start.clone();
        for (i, &a) in agg.iter().enumerate() {
            members[next[a as usize]] = i as u32;
            next[a as usize] += 1;
        }
        let coarse_rows: Vec<CoarseRow<D>> = (0..n_coarse)
            .into_par_iter()
            .map_init(
                || {
                    let acc = CoarseRowScratch {
                        slot_of: vec![u32::MAX; n_coarse],
                        cols: Vec::new(),
                        vals: Vec::new(),
                    };
                    (RowScratch::new(rows), acc)
                },
                |(row, acc), ci| {
                    if wanted.is_some_and(|w| !w[ci]) {
                        return (Vec::new(), Vec::new(), Vec::new());
                    }
                    acc.cols.clear();
                    acc.vals.clear();
                    let fine = &members[start[ci]..start[ci + 1]];
                    let mut b = Vec::with_capacity(fine.len());
                    for &i in fine {
                        b.push(row.fill(s, fluid, i as usize, p, &fill));
                        for (&c, v) in row.cols.iter().zip(&row.vals) {
                            acc.add(agg[c as usize], v);
                        }
                    }
                    let mut order: Vec<usize> = (0..acc.cols.len()).collect();
                    order.sort_unstable_by_key(|&k| acc.cols[k]);
                    let cols = order.iter().map(|&k| acc.cols[k]).collect();
                    let vals = order.iter().map(|&k| acc.vals[k]).collect();
                    (cols, vals, b)
                },
            )
            .collect();
        let coarse = &mut self.coarse;
        coarse.n = n_coarse;
        coarse.ncols = n_coarse;
        coarse.row_ptr.clear();
        coarse.row_ptr.push(0);
        coarse.col.clear();
        coarse.val.clear();
        for (ci, (cols, vals, b)) in coarse_rows.into_iter().enumerate() {
            coarse.col.extend_from_slice(&cols);
            coarse.val.extend_from_slice(&vals);
            coarse.row_ptr.push(coarse.col.len());
            for (&i, bi) in members[start[ci]..start[ci + 1]].iter().zip(&b) {
                let i = i as usize;
                rhs[i * D..i * D + D].copy_from_slice(bi);
            }
        }
    }
}

/// The columns of fluid row i in increasing order: i itself and every fluid neighbour within
/// the coupling radius, merged from the two sorted parts of i's neighbour list.
fn row_columns<'a, const D: usize>(
    particles: &'a Particles<D>,
    nbrs: &'a Neighbors<D>,
    fluid: &'a FluidIndex,
    i: usize,
) -> impl Iterator<Item = u32> + 'a {
    let fluid_row = move |e: usize| -> Option<u32> {
        let j = nbrs.j[e] as usize;
        particles.kind[j].is_unknown().then(|| fluid.row_of[j])
    };
    let pi = fluid.particle[i] as usize;
    let near = nbrs.pressure_range(pi);
    let mut a = near.clone().filter_map(fluid_row).peekable();
    let mut b = nbrs.far_range(pi).filter_map(fluid_row).peekable();
    let mut own = Some(i as u32);
    std::iter::from_fn(move || {
        // The smallest of the three heads.
        let next = [a.peek().copied(), b.peek().copied(), own]
            .into_iter()
            .flatten()
            .min()?;
        if a.peek() == Some(&next) {
            a.next();
        } else if b.peek() == Some(&next) {
            b.next();
        } else {
            own = None;
        }
        Some(next)
    })
}

/// The block sparsity of A: row i holds i itself and every fluid neighbour within the
/// coupling radius max(2 h_p, h_v) (which covers both the λ and the μ couplings). The two
/// parts of a neighbour list are each in increasing index and fluid rows are numbered in
/// particle order, so a row's columns are a merge of two sorted runs and i: no sort, and
/// the pattern is written in place (counted first, then filled row by row in parallel).
fn build_pattern<const D: usize>(
    particles: &Particles<D>,
    nbrs: &Neighbors<D>,
    fluid: &FluidIndex,
    matrix: &mut BlockCsr<D>,
) {
    let rows = fluid.rows();
    let fluid_row = |e: usize| -> Option<u32> {
        let j = nbrs.j[e] as usize;
        particles.kind[j].is_unknown().then(|| fluid.row_of[j])
    };
    matrix.n = rows;
    matrix.ncols = rows;
    matrix.row_ptr.clear();
    matrix.row_ptr.reserve(rows + 1);
    matrix.row_ptr.push(0);
    let mut total = 0;
    for &pi in &fluid.particle {
        total += 1 + nbrs
            .range(pi as usize)
            .filter(|&e| fluid_row(e).is_some())
            .count();
        matrix.row_ptr.push(total);
    }
    matrix.col.clear();
    matrix.col.resize(total, 0);
    split_rows_mut(&mut matrix.col, &matrix.row_ptr)
        .into_par_iter()
        .enumerate()
        .for_each(|(i, out)| {
            for (slot, c) in out.iter_mut().zip(row_columns(particles, nbrs, fluid, i)) {
                *slot = c;
            }
        });
    matrix.val.clear();
    matrix.val.resize(total, [[0.0; D]; D]);
}

/// Splits `vals` into one mutable slice per row of a CSR structure.
fn split_rows_mut<'a, T>(mut vals: &'a mut [T], row_ptr: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(row_ptr.len().saturating_sub(1));
    for w in row_ptr.windows(2) {
        let (head, tail) = vals.split_at_mut(w[1] - w[0]);
        out.push(head);
        vals = tail;
    }
    out
}

impl<const D: usize> Assembly<D> {
    /// Heap bytes of A, b and the known pressures.
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        self.matrix.heap_bytes() + b(&self.rhs) + b(&self.known_pressure)
    }
}
