//! Level 1 of the 3D multigrid on the ranks (docs/parallel.md "Level 1 on the ranks"): the
//! rows of A₁ of a rank's own cells, the level-1 halo, the distributed product, and — when
//! the hierarchy has a level 2 — the level-1 smoother and the owned rows of the transfer
//! P₁ from level 2.
//!
//! **Why it is rank-local.** In 3D the first transfer P₀ is piecewise constant over the
//! cells and a cell is owned whole by one rank, so the level-1 residual of a cell is summed
//! by its owner alone, and each rank already streams the coarse rows of its own cells
//! (`streamed_coarse_part`). A₁ couples neighbouring cells only (a fine row couples within
//! one cell width), so the columns of an owned row are owned cells and the cells of the
//! neighbour ranks next to them: a halo of cells, set up with the particles' [`HaloPlan`]
//! (cells are ids, the neighbour ranks the particles' ones, which own every such cell).
//!
//! **Numbering.** Owned cells first (increasing one-process index), then the ghost cells
//! grouped by owner as the plan stores them. Every row keeps the one-process column order
//! (global index increasing), so a row's product and P₁'s smoothing sum in one process's
//! order: the product is one process's bits, P₁ its bits up to the spectral bound's
//! round-off.
//!
//! **The spectral bound** of D₁⁻¹A₁ is one process's Lanczos (`Spectrum::of` of A₁) run on
//! the ranks, as level 0's: the start vector of the one-process scalar rows, the distributed
//! product, exact global sums.
//!
//! **Level 2 spans ranks**: its aggregates are 2×2×2 cells (`hierarchy::aggregate` with
//! shift 1 over the whole level 1, which every rank knows from the build's table), and the
//! smoothed P₁ of an owned cell reaches its neighbours' level-2 aggregates. A rank restricts
//! onto the level-2 aggregates its rows of P₁ touch and sends those partial sums to rank 0,
//! which holds levels 2..L (`super::dist_multigrid`).
//!
//! **A₂ is formed on the ranks** ([`Level1::level2_part`]): A₂ = P₁ᵀA₁P₁ =
//! Σ_ranks Σ_{i owned} P₁(i,:)ᵀ (A₁P₁)(i,:), and (A₁P₁)(i,:) needs the rows of P₁ of the ghost
//! cells, which only their owners can form (a ghost's row of P₁ needs its whole row of A₁):
//! they travel once per build over the level-1 halo. Each rank sends rank 0 the upper block
//! triangle of its part (a part is not symmetric, but the upper triangle of the sum is the
//! sum of the parts' upper triangles: half the bytes) as (row, column, block) triplets in
//! increasing (row, column) order; rank 0 adds them in rank order and mirrors the triangle,
//! so A₁ and the P₁ of other ranks' cells never leave their ranks.

use super::halo::HaloPlan;
use super::halo_rows::{inverse, HaloRows};
use super::row_messages::{pack_rows, read_row};
use crate::linalg::block_csr::{Block, BlockCsr};
use crate::linalg::block_ops::{multiply, transpose};
use crate::linalg::ops;
use crate::multigrid::hierarchy::{aggregate, smooth_prolongator};
use crate::multigrid::smoother::{Smoother, SmootherWork, Spectrum};
use crate::multigrid::MultigridParams;
use mpi::traits::*;
use std::collections::HashMap;

/// The rows of A₁ of this rank's cells and their halo: the distributed product.
pub type Level1Rows<const D: usize> = HaloRows<D>;

impl<const D: usize> Level1Rows<D> {
    /// From this rank's coarse rows as (row, column, D×D block) triplets of the one-process
    /// cells, rows increasing and each row's columns increasing (`streamed_coarse_part`),
    /// `owner[g]` the rank owning cell g and `neighbours` the particles' neighbour ranks.
    /// Collective (the halo plan's two rounds of messages with the neighbours).
    pub fn new<C: Communicator>(
        comm: &C,
        triplets: &[f64],
        owner: &[u32],
        neighbours: &[i32],
    ) -> Result<Self, String> {
        let rank = comm.rank();
        let entries: Vec<(u32, u32, Block<D>)> = triplets
            .chunks_exact(2 + D * D)
            .map(|e| {
                let b: Block<D> =
                    std::array::from_fn(|i| std::array::from_fn(|j| e[2 + i * D + j]));
                (e[0] as u32, e[1] as u32, b)
            })
            .collect();
        let mut owned: Vec<u32> = entries.iter().map(|e| e.0).collect();
        owned.dedup();
        // Ghost columns grouped by owner, each group increasing.
        let mut needed: Vec<Vec<u32>> = vec![Vec::new(); neighbours.len()];
        let mut problem = None;
        for &(_, c, _) in &entries {
            if owned.binary_search(&c).is_ok() {
                continue;
            }
            let o = owner.get(c as usize).copied().unwrap_or(u32::MAX);
            match neighbours.iter().position(|&n| n as u32 == o) {
                Some(k) => needed[k].push(c),
                None => {
                    problem.get_or_insert(format!(
                        "rank {rank}: level-1 column {c} is owned by rank {o}, which is not a \
                         neighbour rank"
                    ));
                }
            }
        }
        for n in &mut needed {
            n.sort_unstable();
            n.dedup();
        }
        let local_of_id: HashMap<u32, usize> =
            owned.iter().enumerate().map(|(k, &g)| (g, k)).collect();
        // Every rank makes its requests (the neighbours expect one) before a local problem
        // is reported: the caller agrees on the outcome.
        let halo = HaloPlan::new(
            comm,
            owned.len(),
            neighbours.to_vec(),
            &needed,
            &local_of_id,
        );
        if let Some(p) = problem {
            return Err(p);
        }
        let halo = halo?;
        let ghosts: Vec<u32> = needed.concat();
        let mut local_of: HashMap<u32, u32> =
            local_of_id.iter().map(|(&g, &l)| (g, l as u32)).collect();
        for (k, &g) in ghosts.iter().enumerate() {
            local_of.insert(g, (owned.len() + k) as u32);
        }
        let n_owned = owned.len();
        let mut a = BlockCsr::<D> {
            n: n_owned,
            ncols: n_owned + ghosts.len(),
            row_ptr: vec![0],
            col: Vec::with_capacity(entries.len()),
            val: Vec::with_capacity(entries.len()),
        };
        let mut row = 0usize;
        for (r, c, b) in entries {
            while owned[row] != r {
                a.row_ptr.push(a.col.len());
                row += 1;
            }
            a.col.push(local_of[&c]);
            a.val.push(b);
        }
        while a.row_ptr.len() < n_owned + 1 {
            a.row_ptr.push(a.col.len());
        }
        Ok(Self::from_parts(owned, ghosts, a, halo))
    }

    /// The scalar diagonal of the owned rows, the missing block named.
    pub fn level1_diagonal(&self) -> Result<Vec<f64>, String> {
        self.diagonal()
            .map_err(|g| format!("level-1 cell {g} has no diagonal block"))
    }

    /// The owned rows as (row, column, D×D block) triplets of the one-process cells, rows
    /// increasing and each row's columns in the one-process order: what the build streamed
    /// (`Self::new`'s input), for the path that gathers A₁ on rank 0.
    pub fn triplets(&self) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.a.col.len() * (2 + D * D));
        for (g, c, b) in self.global_entries() {
            out.push(g as f64);
            out.push(c as f64);
            out.extend(b.iter().flatten());
        }
        out
    }
}

/// Level 1 with a level 2 below it: its rows, its smoother and the owned rows of P₁.
pub struct Level1<const D: usize> {
    pub rows: Level1Rows<D>,
    smoother: Smoother,
    /// The estimate of ρ(D₁⁻¹A₁) on the ranks (one process's to round-off).
    pub rho: f64,
    /// P₁ on the owned cells, its columns the positions in `touched` of the level-2
    /// aggregates it reaches, and its transpose.
    p: BlockCsr<D>,
    pt: BlockCsr<D>,
    /// The level-2 aggregates (one-process numbering) this rank's rows of P₁ reach,
    /// increasing.
    pub touched: Vec<u32>,
    /// Level-2 aggregates over all ranks.
    n_level2: usize,
    work: SmootherWork,
    x: Vec<f64>,
    res: Vec<f64>,
}

/// The level-2 aggregate of every level-1 cell (`cells`, in the one-process order of level
/// 1), as one process coarsens level 1, and the cells of the level-2 aggregates (the
/// level-1 cells' coordinates shifted once).
pub fn level2_aggregates<const D: usize>(cells: &[[u32; D]]) -> (Vec<u32>, Vec<[u32; D]>) {
    aggregate(cells, 1)
}

/// Message tags of the exchange of P₁'s ghost rows (the halo uses 1–3, rows 4, offers 5–6,
/// P₀'s rows 9–10, the foreign cells 11–13).
pub const TAG_P1_COUNT: i32 = 14;
pub const TAG_P1_ROWS: i32 = 15;

/// This rank's part of A₂ = P₁ᵀA₁P₁ ([`Level1::level2_part`]).
#[derive(Debug, Clone, Default)]
pub struct Level2Part {
    /// (row, column, D×D block) triplets of the level-2 aggregates (one-process numbering)
    /// of the upper block triangle (column ≥ row), (row, column) increasing.
    pub triplets: Vec<f64>,
    /// Bytes of P₁'s rows this rank sent to its neighbours (their ghost rows).
    pub p_row_bytes: usize,
}

impl<const D: usize> Level1<D> {
    /// The smoother from the distributed Lanczos bound and P₁ of the owned cells
    /// (`level2[g]` the level-2 aggregate of cell g; `params` those of the hierarchy from
    /// level 1 down, whose transfer 0 is P₁). Collective (the Lanczos steps).
    pub fn new<C: Communicator>(
        comm: &C,
        mut rows: Level1Rows<D>,
        level2: &[u32],
        n_level2: usize,
        params: &MultigridParams,
    ) -> Result<Self, String> {
        let diag = rows.level1_diagonal();
        let diag = super::status::agree_in_step(comm, diag, "the level-1 diagonal")?;
        let inv_diag = inverse(&diag);
        let n_global = level2.len() * D;
        let rho = rows.spectral_bound(comm, &inv_diag, n_global, params.spectral_iterations);
        let spectrum = Spectrum { inv_diag, rho };
        let smoother = Smoother::from_spectrum(params, &spectrum);
        // P₁'s tentative rows on the local cells (owned, then ghosts).
        let eye: Block<D> =
            std::array::from_fn(|r| std::array::from_fn(|c| if r == c { 1.0 } else { 0.0 }));
        let local_cells: Vec<u32> = rows.owned.iter().chain(&rows.ghosts).copied().collect();
        let n_local = local_cells.len();
        let p0 = BlockCsr::<D> {
            n: n_local,
            ncols: n_level2,
            row_ptr: (0..=n_local).collect(),
            col: local_cells.iter().map(|&g| level2[g as usize]).collect(),
            val: vec![eye; n_local],
        };
        let n_owned = rows.owned.len();
        let mut p = if params.smooths_transfer(0) {
            smooth_prolongator(&rows.a, &p0, &spectrum)
        } else {
            BlockCsr {
                n: n_owned,
                ncols: n_level2,
                row_ptr: (0..=n_owned).collect(),
                col: p0.col[..n_owned].to_vec(),
                val: vec![eye; n_owned],
            }
        };
        let mut touched: Vec<u32> = p.col.clone();
        touched.sort_unstable();
        touched.dedup();
        for c in &mut p.col {
            *c = touched.binary_search(c).expect("a column of P1 is touched") as u32;
        }
        p.ncols = touched.len();
        let pt = transpose(&p);
        Ok(Self {
            rows,
            smoother,
            rho,
            p,
            pt,
            touched,
            n_level2,
            work: SmootherWork::default(),
            x: Vec::new(),
            res: Vec::new(),
        })
    }

    /// This rank's part Σ_{i owned} P₁(i,:)ᵀ (A₁P₁)(i,:) of A₂ = P₁ᵀA₁P₁. The ghost cells'
    /// rows of P₁ come from their owners over the level-1 halo (once: per row its length,
    /// then (column, block) pairs, columns the one-process level-2 aggregates); then the two
    /// products of the owned rows. Collective with the neighbour ranks. A malformed message
    /// (a bug) is an error for the caller to agree on.
    pub fn level2_part<C: Communicator>(
        &self,
        comm: &C,
        exchange: impl FnOnce(&C, &[i32], &[Vec<f64>]) -> Vec<Vec<f64>>,
    ) -> Result<Level2Part, String> {
        let rank = comm.rank();
        let halo = &self.rows.halo;
        let n_owned = self.rows.owned.len();
        // P₁'s owned rows in the one-process numbering of level 2.
        let mut p = self.p.clone();
        for c in &mut p.col {
            *c = self.touched[*c as usize];
        }
        p.ncols = self.n_level2;
        let sends: Vec<Vec<f64>> = halo
            .send
            .iter()
            .map(|cells| pack_rows(&p, cells.iter().map(|&k| k as usize)))
            .collect();
        let p_row_bytes = sends.iter().map(|s| s.len() * 8).sum();
        let received = exchange(comm, &halo.neighbours, &sends);
        // P₁ on the local cells: the owned rows, then the ghosts in their slot order.
        let mut local = p.clone();
        let ended = || format!("rank {rank}: a message of P1's ghost rows ended early");
        for (buf, slots) in received.iter().zip(&halo.recv) {
            let mut at = 0;
            for _ in slots.clone() {
                for (c, b) in read_row::<D>(buf, &mut at).ok_or_else(ended)? {
                    local.col.push(c);
                    local.val.push(b);
                }
                local.row_ptr.push(local.col.len());
            }
            if at != buf.len() {
                return Err(format!(
                    "rank {rank}: a message of P1's ghost rows has {} values, {at} expected",
                    buf.len()
                ));
            }
        }
        local.n = local.row_ptr.len() - 1;
        if local.n != self.rows.a.ncols {
            return Err(format!(
                "rank {rank}: {} local rows of P1 for {} local cells",
                local.n, self.rows.a.ncols
            ));
        }
        debug_assert_eq!(n_owned, p.n);
        let ap = multiply(&self.rows.a, &local);
        let part = multiply(&transpose(&p), &ap);
        let mut triplets = Vec::with_capacity(part.col.len() * (2 + D * D));
        for r in 0..part.n {
            for e in part.row_ptr[r]..part.row_ptr[r + 1] {
                if (part.col[e] as usize) < r {
                    continue;
                }
                triplets.push(r as f64);
                triplets.push(part.col[e] as f64);
                triplets.extend(part.val[e].iter().flatten());
            }
        }
        Ok(Level2Part {
            triplets,
            p_row_bytes,
        })
    }

    /// Level 1 of the V-cycle on the owned cells: pre-smooths A₁ x₁ = r₁ from x₁ = 0,
    /// restricts the residual onto the touched level-2 aggregates, has `coarse` turn those
    /// partial sums into the level-2 correction on the same aggregates (the exchange with
    /// rank 0), prolongs and post-smooths. Returns x₁ in `x1`. Collective.
    pub fn cycle<C: Communicator>(
        &mut self,
        comm: &C,
        r1: &[f64],
        x1: &mut [f64],
        coarse: &mut dyn FnMut(&[f64], &mut [f64]),
    ) {
        let n = r1.len();
        let Self {
            rows,
            smoother,
            p,
            pt,
            work,
            res,
            x,
            ..
        } = self;
        let mut product = |v: &[f64], w: &mut [f64]| rows.product(comm, v, w);
        x1.fill(0.0);
        smoother.apply_with(&mut product, r1, x1, true, work);
        res.resize(n, 0.0);
        product(&*x1, &mut res[..]);
        ops::residual_from_product(r1, &mut res[..]);
        // One spare element: the buffers handed to MPI are never empty.
        let m = pt.n * D;
        let mut r2 = vec![0.0; m + 1];
        x.resize(m + 1, 0.0);
        pt.spmv(&res[..], &mut r2[..m]);
        coarse(&r2[..m], &mut x[..m]);
        p.spmv(&x[..m], &mut res[..]);
        ops::axpy(1.0, &res[..], x1);
        smoother.apply_with(&mut product, r1, x1, false, work);
    }
}

/// Message tags of the foreign cells' exchanges (the halo uses 1–3, rows 4, offers 5–6,
/// P's rows 9–10).
const TAG_FOREIGN_IDS: i32 = 11;
const TAG_FOREIGN_R: i32 = 12;
const TAG_FOREIGN_X: i32 = 13;

/// The level-1 cells a rank's rows of P₀ reach but another rank owns at level 1: a kept
/// hierarchy's rows of P₀ point to their build cells, and particles migrate between builds,
/// so a rank may hold rows of a cell whose level-1 row stayed with the build's owner. Their
/// partial residuals go to the owner, which adds them (in rank order) before level 1's
/// cycle, and the corrections come back.
#[derive(Debug, Default)]
pub struct ForeignCells {
    /// The level-1 owners this rank sends partial sums to, increasing, and per owner the
    /// positions of the cells among this rank's touched aggregates.
    to: Vec<i32>,
    send_at: Vec<Vec<u32>>,
    /// The ranks that send this rank partial sums, increasing, and per rank the positions
    /// of the cells among this rank's level-1 cells.
    from: Vec<i32>,
    recv_at: Vec<Vec<u32>>,
    send: Vec<Vec<f64>>,
    recv: Vec<Vec<f64>>,
}

/// Sends `sends[k]` to `to[k]` and receives `recvs[k]` (sized by the caller) from
/// `from[k]`, all non-blocking (also level 2's assembly, `super::dist_level2`).
pub fn swap<C: Communicator, T: Equivalence>(
    comm: &C,
    to: &[i32],
    sends: &[Vec<T>],
    from: &[i32],
    recvs: &mut [Vec<T>],
    tag: i32,
) {
    mpi::request::multiple_scope(to.len() + from.len(), |scope, reqs| {
        for (buf, &r) in recvs.iter_mut().zip(from) {
            let p = comm.process_at_rank(r);
            reqs.add(p.immediate_receive_into_with_tag(scope, &mut buf[..], tag));
        }
        for (buf, &r) in sends.iter().zip(to) {
            let p = comm.process_at_rank(r);
            reqs.add(p.immediate_send_with_tag(scope, &buf[..], tag));
        }
        let mut done = Vec::with_capacity(to.len() + from.len());
        reqs.wait_all(&mut done);
    });
}

impl ForeignCells {
    /// For this rank's touched level-1 aggregates `touched`, its level-1 cells `owned` and
    /// the level-1 owner of every cell `owner`: the position of each touched aggregate
    /// among `owned` (u32::MAX for a foreign one) and the exchange of the foreign ones.
    /// None (on every rank alike) if a cell has no owner that holds its row. Collective:
    /// one all-to-all of counts, then the cells' ids to their owners.
    pub fn new<C: Communicator>(
        comm: &C,
        touched: &[u32],
        owned: &[u32],
        owner: &[u32],
    ) -> Option<(Vec<u32>, Self)> {
        let size = comm.size() as usize;
        let rank = comm.rank() as u32;
        let mut pos = Vec::with_capacity(touched.len());
        let mut per_rank: Vec<Vec<(u32, u32)>> = vec![Vec::new(); size];
        let mut ok = true;
        for (k, &t) in touched.iter().enumerate() {
            match owned.binary_search(&t) {
                Ok(p) => pos.push(p as u32),
                Err(_) => {
                    pos.push(u32::MAX);
                    match owner.get(t as usize) {
                        Some(&o) if o != rank && (o as usize) < size => {
                            per_rank[o as usize].push((t, k as u32))
                        }
                        _ => ok = false,
                    }
                }
            }
        }
        let counts: Vec<u64> = per_rank.iter().map(|v| v.len() as u64).collect();
        let mut theirs = vec![0u64; size];
        comm.all_to_all_into(&counts[..], &mut theirs[..]);
        let mut me = Self::default();
        let mut ids: Vec<Vec<u32>> = Vec::new();
        for (o, cells) in per_rank.iter().enumerate() {
            if !cells.is_empty() {
                me.to.push(o as i32);
                ids.push(cells.iter().map(|e| e.0).collect());
                me.send_at.push(cells.iter().map(|e| e.1).collect());
            }
        }
        let mut asked: Vec<Vec<u32>> = Vec::new();
        for (r, &c) in theirs.iter().enumerate() {
            if c > 0 {
                me.from.push(r as i32);
                asked.push(vec![0u32; c as usize]);
            }
        }
        swap(comm, &me.to, &ids, &me.from, &mut asked, TAG_FOREIGN_IDS);
        for cells in &asked {
            let at: Option<Vec<u32>> = cells
                .iter()
                .map(|c| owned.binary_search(c).ok().map(|p| p as u32))
                .collect();
            match at {
                Some(at) => me.recv_at.push(at),
                None => {
                    ok = false;
                    me.recv_at.push(Vec::new());
                }
            }
        }
        let mine = i32::from(ok);
        let mut all = 0i32;
        comm.all_reduce_into(&mine, &mut all, mpi::collective::SystemOperation::min());
        if all != 1 {
            return None;
        }
        me.send = me.send_at.iter().map(|v| vec![0.0; v.len()]).collect();
        me.recv = me.recv_at.iter().map(|v| vec![0.0; v.len()]).collect();
        Some((pos, me))
    }

    /// Whether this rank exchanges any foreign cell.
    pub fn is_empty(&self) -> bool {
        self.to.is_empty() && self.from.is_empty()
    }

    /// The foreign cells this rank sends per cycle.
    pub fn sent_cells(&self) -> usize {
        self.send_at.iter().map(Vec::len).sum()
    }

    /// Sends the partial residuals `rc` (D per touched aggregate) of the foreign cells to
    /// their owners and adds the ones received into `r1` (D per level-1 cell), senders in
    /// increasing rank order. Collective with the ranks concerned.
    pub fn add_partials<C: Communicator, const D: usize>(
        &mut self,
        comm: &C,
        rc: &[f64],
        r1: &mut [f64],
    ) {
        for (buf, at) in self.send.iter_mut().zip(&self.send_at) {
            buf.clear();
            for &k in at {
                buf.extend_from_slice(&rc[k as usize * D..k as usize * D + D]);
            }
        }
        for (buf, at) in self.recv.iter_mut().zip(&self.recv_at) {
            buf.resize(at.len() * D, 0.0);
        }
        swap(
            comm,
            &self.to,
            &self.send,
            &self.from,
            &mut self.recv,
            TAG_FOREIGN_R,
        );
        for (buf, at) in self.recv.iter().zip(&self.recv_at) {
            for (v, &p) in buf.chunks_exact(D).zip(at) {
                for c in 0..D {
                    r1[p as usize * D + c] += v[c];
                }
            }
        }
    }

    /// Sends the corrections `x1` of the cells the other ranks sent partial sums of back to
    /// them, and receives this rank's foreign cells' corrections into `xc` (D per touched
    /// aggregate). Collective with the ranks concerned.
    pub fn return_corrections<C: Communicator, const D: usize>(
        &mut self,
        comm: &C,
        x1: &[f64],
        xc: &mut [f64],
    ) {
        for (buf, at) in self.recv.iter_mut().zip(&self.recv_at) {
            buf.clear();
            for &p in at {
                buf.extend_from_slice(&x1[p as usize * D..p as usize * D + D]);
            }
        }
        for (buf, at) in self.send.iter_mut().zip(&self.send_at) {
            buf.resize(at.len() * D, 0.0);
        }
        swap(
            comm,
            &self.from,
            &self.recv,
            &self.to,
            &mut self.send,
            TAG_FOREIGN_X,
        );
        for (buf, at) in self.send.iter().zip(&self.send_at) {
            for (v, &k) in buf.chunks_exact(D).zip(at) {
                xc[k as usize * D..k as usize * D + D].copy_from_slice(v);
            }
        }
    }
}
