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
use crate::linalg::block_csr::BlockCsr;
use crate::neighbor::Neighbors;
use crate::particles::Particles;
use crate::vecd;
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
/// current.
pub fn assemble<const D: usize>(s: &State<D>, fluid: &FluidIndex, out: &mut Assembly<D>) {
    // The order of the terms within a row is part of the result's bits: inertia and gravity,
    // K_μ, −C p, C Λ Cᵀ, then surface tension's force (explicit, from a per-particle buffer;
    // absent without surface tension, which leaves the bits of b as they were).
    let surface = SurfaceTension.fluid_force(s);
    assemble_rows(
        s,
        fluid,
        out,
        |m| Elasticity.pressure(s, m) + BulkViscosity.known_pressure(s, m),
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
    let pi = row.particle;
    vecd::axpy(&mut row.rhs, -p[pi], &s.pairs.c_self[pi]);
    for e in s.nbrs.pressure_range(pi) {
        let m = s.nbrs.j[e] as usize;
        vecd::axpy(&mut row.rhs, -p[m], &s.pairs.c(s.nbrs, e));
    }
}

/// The row driver: the known pressure of every particle, the pattern, then `fill` for every
/// row (values zeroed, b zero) in parallel.
fn assemble_rows<const D: usize>(
    s: &State<D>,
    fluid: &FluidIndex,
    out: &mut Assembly<D>,
    known_pressure: impl Fn(usize) -> f64 + Sync,
    fill: impl Fn(&mut Row<D>, &[f64]) + Sync,
) {
    let n_all = s.particles.len();
    out.known_pressure.clear();
    out.known_pressure.resize(n_all, 0.0);
    out.known_pressure
        .par_iter_mut()
        .enumerate()
        .for_each(|(m, p)| *p = known_pressure(m));
    let p = &out.known_pressure;

    build_pattern(s.particles, s.nbrs, fluid, &mut out.matrix);

    let rows = fluid.rows();
    out.rhs.clear();
    out.rhs.resize(rows * D, 0.0);
    let matrix = &mut out.matrix;
    let row_ptr = &matrix.row_ptr;
    let col = &matrix.col;
    let row_vals = split_rows_mut(&mut matrix.val, row_ptr);

    row_vals
        .into_par_iter()
        .zip(out.rhs.par_chunks_mut(D))
        .enumerate()
        .for_each_init(
            // Slot of each fluid row in the current row, set for the row's columns: an O(1)
            // lookup instead of a binary search per contribution (~130 per row in 2D).
            // Entries left from earlier rows are never trusted: a slot counts only if the
            // row's column there is the one looked up, so the map needs no reset.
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
            let pi = fluid.particle[i] as usize;
            let near = nbrs.pressure_range(pi);
            let mut a = near.clone().filter_map(fluid_row).peekable();
            let mut b = (near.end..nbrs.range(pi).end)
                .filter_map(fluid_row)
                .peekable();
            let mut own = Some(i as u32);
            for slot in out.iter_mut() {
                // The smallest of the three heads.
                let mut next = u32::MAX;
                for v in [a.peek().copied(), b.peek().copied(), own]
                    .into_iter()
                    .flatten()
                {
                    next = next.min(v);
                }
                if a.peek() == Some(&next) {
                    a.next();
                } else if b.peek() == Some(&next) {
                    b.next();
                } else {
                    own = None;
                }
                *slot = next;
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
