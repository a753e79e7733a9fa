//! Verlet candidate lists: the neighbour lists of a step filtered from candidates found
//! within cutoff + skin at an earlier step, instead of searched afresh.
//!
//! Particles move ≲ 0.05 l per step (the CFL guard), so a pair closer than the cutoff now
//! was closer than cutoff + s when the candidates were found, as long as no particle has
//! moved more than s/2 since (r_then ≤ r_now + |Δx_i| + |Δx_j|). Each step then only
//! forms the distances of the candidates (≈ 1.3 × the entries of a fluid list, where a
//! fresh search visits ≈ 6 ×), and searches again when some particle has moved s/2.
//!
//! The particles are still counting-sorted by cell every step (the particle order, and with
//! it every result, is the one a fresh search each step gives): the candidates are carried
//! through that permutation and put back in increasing index. The filter keeps, in candidate
//! order, exactly the pairs the fresh search keeps, with the same operations, so the lists
//! are the fresh lists bit for bit, and every result of a run is unchanged.

use super::{separation, unit, Domain, Grid, Neighbors, CHUNK};
use crate::vecd::Vector;
use rayon::prelude::*;

/// What a candidate turned out to be at the current positions.
const OUT: u8 = 0;
const NEAR: u8 = 1;
const FAR: u8 = 2;

/// The candidates of every particle and the positions they were found at.
#[derive(Debug, Clone, Default)]
pub(super) struct Candidates<const D: usize> {
    /// Particle i's candidates are `j[start[i]..start[i + 1]]`, in increasing index.
    start: Vec<usize>,
    j: Vec<u32>,
    /// The positions of the search, in the current particle order.
    x_ref: Vec<Vector<D>>,
    /// The skin the candidates were found with (0: none yet).
    skin: f64,
    /// Work storage kept between steps: the permuted arrays before they are swapped in, the
    /// inverse permutation, and what each candidate is this step.
    spare_start: Vec<usize>,
    spare_j: Vec<u32>,
    spare_x: Vec<Vector<D>>,
    inverse: Vec<u32>,
    class: Vec<u8>,
    /// Searches done (the first included).
    pub(super) searches: usize,
}

impl<const D: usize> Candidates<D> {
    pub(super) fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        b(&self.start)
            + b(&self.j)
            + b(&self.x_ref)
            + b(&self.spare_start)
            + b(&self.spare_j)
            + b(&self.spare_x)
            + b(&self.inverse)
            + b(&self.class)
    }

    fn is_valid_for(&self, n: usize, skin: f64) -> bool {
        self.skin == skin && self.skin > 0.0 && self.start.len() == n + 1 && self.x_ref.len() == n
    }

    /// Carries the candidates through the step's sort: new index i holds old particle
    /// `order[i]`. Each list is mapped to the new indices and sorted again where a particle
    /// that changed cell broke the order (most entries keep their relative order: the sort
    /// is stable).
    fn permute(&mut self, order: &[u32]) {
        let n = order.len();
        if order.iter().enumerate().all(|(i, &o)| o as usize == i) {
            return;
        }
        self.inverse.clear();
        self.inverse.resize(n, 0);
        for (i, &o) in order.iter().enumerate() {
            self.inverse[o as usize] = i as u32;
        }
        self.spare_start.clear();
        self.spare_start.reserve(n + 1);
        self.spare_start.push(0);
        let mut total = 0;
        for &o in order {
            let o = o as usize;
            total += self.start[o + 1] - self.start[o];
            self.spare_start.push(total);
        }
        super::fit_length(&mut self.spare_j, total, 0);
        let (start, j, inverse) = (&self.start, &self.j, &self.inverse);
        let new_start = &self.spare_start;
        let mut parts = Vec::with_capacity(n.div_ceil(CHUNK));
        let mut rest = &mut self.spare_j[..];
        for lo in (0..n).step_by(CHUNK) {
            let hi = (lo + CHUNK).min(n);
            let (part, tail) =
                std::mem::take(&mut rest).split_at_mut(new_start[hi] - new_start[lo]);
            rest = tail;
            parts.push((lo..hi, part));
        }
        parts.into_par_iter().for_each(|(particles, part)| {
            let base = new_start[particles.start];
            for i in particles {
                let o = order[i] as usize;
                let out = &mut part[new_start[i] - base..new_start[i + 1] - base];
                for (slot, &jo) in out.iter_mut().zip(&j[start[o]..start[o + 1]]) {
                    *slot = inverse[jo as usize];
                }
                if !out.is_sorted() {
                    out.sort_unstable();
                }
            }
        });
        std::mem::swap(&mut self.start, &mut self.spare_start);
        std::mem::swap(&mut self.j, &mut self.spare_j);
        self.spare_x.clear();
        self.spare_x
            .extend(order.iter().map(|&o| self.x_ref[o as usize]));
        std::mem::swap(&mut self.x_ref, &mut self.spare_x);
    }

    /// Whether some particle has moved s/2 or more since the search (then a pair closer
    /// than the cutoff may be missing from the candidates). The margin of 1e-9 s covers the
    /// round-off of the distances.
    fn must_search(&self, x: &[Vector<D>], periodic: Option<&Domain<D>>) -> bool {
        let limit = 0.5 * self.skin * (1.0 - 1e-9);
        let limit2 = limit * limit;
        x.par_iter()
            .zip(self.x_ref.par_iter())
            .any(|(x, x0)| separation(periodic, x0, x).1 >= limit2)
    }

    /// Finds every particle's candidates: the others closer than `cutoff(i) + skin`.
    fn search(
        &mut self,
        grid: &Grid<D>,
        x: &[Vector<D>],
        periodic: Option<&Domain<D>>,
        cutoff: &(impl Fn(usize) -> f64 + Sync),
        skin: f64,
    ) {
        let n = x.len();
        self.skin = skin;
        self.searches += 1;
        // Visits the candidates of i in increasing index: the cells within reach in
        // increasing linear order hold consecutive particles.
        let visit = |i: usize, cells: &mut Vec<usize>, f: &mut dyn FnMut(usize)| {
            let reach = cutoff(i) + skin;
            let reach2 = reach * reach;
            let xi = &x[i];
            grid.cells_in_reach(&grid.coords(grid.cell_of[i] as usize), xi, reach, cells);
            for &cell in cells.iter() {
                for j in grid.cell_start[cell]..grid.cell_start[cell + 1] {
                    let r2 = separation(periodic, xi, &x[j]).1;
                    if j != i && r2 < reach2 {
                        f(j);
                    }
                }
            }
        };
        self.start.clear();
        self.start.resize(n + 1, 0);
        self.start[1..]
            .par_chunks_mut(CHUNK)
            .enumerate()
            .for_each(|(c, counts)| {
                let mut cells = Vec::new();
                for (k, count) in counts.iter_mut().enumerate() {
                    let mut m = 0;
                    visit(c * CHUNK + k, &mut cells, &mut |_| m += 1);
                    *count = m;
                }
            });
        for i in 0..n {
            self.start[i + 1] += self.start[i];
        }
        super::fit_length(&mut self.j, self.start[n], 0);
        let start = &self.start;
        let mut parts = Vec::with_capacity(n.div_ceil(CHUNK));
        let mut rest = &mut self.j[..];
        for lo in (0..n).step_by(CHUNK) {
            let hi = (lo + CHUNK).min(n);
            let (part, tail) = std::mem::take(&mut rest).split_at_mut(start[hi] - start[lo]);
            rest = tail;
            parts.push((lo..hi, part));
        }
        parts.into_par_iter().for_each(|(particles, part)| {
            let base = start[particles.start];
            let mut cells = Vec::new();
            for i in particles {
                let mut k = start[i] - base;
                visit(i, &mut cells, &mut |j| {
                    part[k] = j as u32;
                    k += 1;
                });
            }
        });
        self.x_ref.clear();
        self.x_ref.extend_from_slice(x);
    }
}

impl<const D: usize> Neighbors<D> {
    /// The lists of [`Neighbors::build`], bit for bit, from Verlet candidates kept from step
    /// to step with skin `skin` (m): call it after every sort of the particles, with the
    /// sort's permutation `order` (new index i holds old particle `order[i]`). `cutoff(i)`
    /// must be a property of the particle (it travels with it through the sorts). A skin of
    /// 0 searches afresh every time. Returns whether it searched.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        grid: &Grid<D>,
        order: &[u32],
        x: &[Vector<D>],
        domain: Option<&Domain<D>>,
        cutoff: impl Fn(usize) -> f64 + Sync,
        pressure_radius: f64,
        skin: f64,
    ) -> bool {
        if skin <= 0.0 {
            self.verlet = Candidates::default();
            self.build(grid, x, domain, cutoff, pressure_radius);
            return true;
        }
        let n = x.len();
        self.periodic = domain.filter(|d| d.any_periodic()).cloned();
        let periodic = self.periodic.clone();
        let mut verlet = std::mem::take(&mut self.verlet);
        let keep = verlet.is_valid_for(n, skin) && order.len() == n && {
            // The lists' j is rewritten below: its storage takes the permuted candidates,
            // and the old candidates' storage the new lists (one array fewer held).
            std::mem::swap(&mut verlet.spare_j, &mut self.j);
            verlet.permute(order);
            std::mem::swap(&mut verlet.spare_j, &mut self.j);
            !verlet.must_search(x, periodic.as_ref())
        };
        if !keep {
            verlet.search(grid, x, periodic.as_ref(), &cutoff, skin);
        }
        self.filter(&mut verlet, x, periodic.as_ref(), &cutoff, pressure_radius);
        self.verlet = verlet;
        !keep
    }

    /// Searches done by [`Neighbors::update`] so far.
    pub fn searches(&self) -> usize {
        self.verlet.searches
    }

    /// The lists from the candidates: pass 1 classifies each candidate (as the fresh search
    /// decides: 0 < r² < cutoff², near if √r² < h_p) and counts, pass 2 writes the entries,
    /// forming r and e again for those within h_p (the same operations, the same bits).
    fn filter(
        &mut self,
        verlet: &mut Candidates<D>,
        x: &[Vector<D>],
        periodic: Option<&Domain<D>>,
        cutoff: &(impl Fn(usize) -> f64 + Sync),
        pressure_radius: f64,
    ) {
        let n = x.len();
        let (cand_start, cand_j) = (&verlet.start, &verlet.j);
        super::fit_length(&mut verlet.class, cand_j.len(), OUT);
        super::fit_length(&mut self.near_start, n + 1, 0);
        super::fit_length(&mut self.far_start, n + 1, 0);
        {
            let mut parts = Vec::with_capacity(n.div_ceil(CHUNK));
            let mut rest = &mut verlet.class[..];
            let (mut near_rest, mut far_rest) =
                (&mut self.near_start[1..], &mut self.far_start[1..]);
            for lo in (0..n).step_by(CHUNK) {
                let hi = (lo + CHUNK).min(n);
                let (part, tail) =
                    std::mem::take(&mut rest).split_at_mut(cand_start[hi] - cand_start[lo]);
                let (near, near_tail) = std::mem::take(&mut near_rest).split_at_mut(hi - lo);
                let (far, far_tail) = std::mem::take(&mut far_rest).split_at_mut(hi - lo);
                (rest, near_rest, far_rest) = (tail, near_tail, far_tail);
                parts.push((lo..hi, part, near, far));
            }
            parts
                .into_par_iter()
                .for_each(|(particles, class, near, far)| {
                    let base = cand_start[particles.start];
                    let lo = particles.start;
                    for i in particles {
                        let rc = cutoff(i);
                        let rc2 = rc * rc;
                        let xi = &x[i];
                        let (mut n_near, mut n_far) = (0, 0);
                        let range = cand_start[i]..cand_start[i + 1];
                        let class = &mut class[range.start - base..range.end - base];
                        for (c, &j) in class.iter_mut().zip(&cand_j[range]) {
                            let r2 = separation(periodic, xi, &x[j as usize]).1;
                            *c = if r2 < rc2 && r2 > 0.0 {
                                if r2.sqrt() < pressure_radius {
                                    n_near += 1;
                                    NEAR
                                } else {
                                    n_far += 1;
                                    FAR
                                }
                            } else {
                                OUT
                            };
                        }
                        near[i - lo] = n_near;
                        far[i - lo] = n_far;
                    }
                });
        }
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
        super::fit_length(&mut self.j, entries, 0);
        super::fit_length(&mut self.r, n_near, 0.0);
        let keep_e = self.keep_e;
        super::fit_unit_vectors(&mut self.e, keep_e, n_near);
        let class = &verlet.class;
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
                let xi = &x[i];
                let (mut a, mut b) = (near_start[i] - near_base, far_start[i] - far_base);
                let range = cand_start[i]..cand_start[i + 1];
                for (&c, &j) in class[range.clone()].iter().zip(&cand_j[range]) {
                    if c == NEAR {
                        let (d, r2) = separation(periodic, xi, &x[j as usize]);
                        let rr = r2.sqrt();
                        jn[a] = j;
                        r[a] = rr;
                        if keep_e {
                            e[a] = unit(&d, rr);
                        }
                        a += 1;
                    } else if c == FAR {
                        jf[b] = j;
                        b += 1;
                    }
                }
            }
        });
    }
}
