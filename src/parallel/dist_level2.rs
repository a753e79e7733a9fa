//! Level 2 of the 3D multigrid on the ranks (docs/parallel.md "Level 2 on the ranks
//! (session 16)"): an owner for every level-2 aggregate, the rows of A₂ assembled on their
//! owners from the ranks' parts, the level-2 halo, the distributed product and its Lanczos
//! bound. The first slice: the check (`mph-dist-check --solver mgcg`) builds it next to
//! rank 0's levels 2..L, which the cycle still uses.
//!
//! **Owner.** A level-2 aggregate (2×2×2 level-1 cells) is owned by the level-1 owner of
//! its lowest-index cell ([`level2_owners`]). Every rank evaluates the rule from the build's
//! table (the level-1 owner of every cell and the level-2 aggregate of every cell), so no
//! message decides it. The cells of one aggregate may have several owners; the rule picks
//! one of them, deterministically.
//!
//! **Assembly.** Each rank holds its part of A₂ = P₁ᵀA₁P₁ as its upper block triangle
//! (`Level1::level2_part`). Entry (r, c, B) goes to the owner of row r, and for c > r its
//! mirror (c, r, Bᵀ) to the owner of row c: one all-to-all of counts (P integers per rank),
//! then point-to-point messages to the ranks concerned only. The owner adds the
//! contributions of an entry in rank order (its own at its rank's place), as rank 0 adds the
//! gathered parts: the upper blocks are rank 0's sums bit for bit and the lower ones their
//! transposes, so an owned row is rank 0's row of the mirrored A₂, the same bits.
//!
//! **Halo.** A column of an owned row that another rank owns is a ghost. The pattern of A₂
//! is symmetric, so the ranks a rank needs ghosts from are the ranks that need its rows;
//! the set is nevertheless made symmetric by one all-to-all of flags, so that a rank never
//! waits for a request that does not come. Numbering as level 1's: owned aggregates first
//! (increasing), then the ghosts grouped by owner; each row keeps the one-process column
//! order, so a row's product sums in one process's order.

use super::dist_level1::swap;
use super::halo::HaloPlan;
use super::halo_rows::{inverse, HaloRows};
use crate::linalg::block_csr::{Block, BlockCsr};
use crate::linalg::block_ops::transpose_block;
use mpi::traits::*;
use std::collections::HashMap;

/// Message tag of the assembly's entries (the halo uses 1–3, rows 4, offers 5–6, P₀'s rows 9–10,
/// the foreign cells 11–13, P₁'s rows 14–15).
const TAG_A2_ENTRIES: i32 = 16;

/// The owner of every level-2 aggregate: the level-1 owner (`owner1[g]`, by level-1 cell)
/// of its lowest-index cell, `level2[g]` the aggregate of cell g (`n_level2` aggregates).
/// An aggregate with no cell (none is formed so) has owner `u32::MAX`.
pub fn level2_owners(level2: &[u32], n_level2: usize, owner1: &[u32]) -> Vec<u32> {
    let mut owner = vec![u32::MAX; n_level2];
    // Cells in increasing index: the first cell seen of an aggregate is its lowest.
    for (g, &a) in level2.iter().enumerate() {
        let slot = &mut owner[a as usize];
        if *slot == u32::MAX {
            *slot = owner1.get(g).copied().unwrap_or(u32::MAX);
        }
    }
    owner
}

/// The owned rows of A₂ and their halo: the distributed product.
pub struct Level2Rows<const D: usize> {
    /// The owned aggregates' rows (columns the local aggregates, owned then ghosts, in the
    /// one-process column order within a row) and their halo.
    pub rows: HaloRows<D>,
    /// Scalar rows of A₂ over all ranks.
    n_global: usize,
    /// Bytes of A₂'s entries this rank received from other ranks at the assembly (its own
    /// part's entries of its rows are not counted).
    pub received_bytes: usize,
    /// Bytes it sent to other ranks.
    pub sent_bytes: usize,
}

/// Entries as (row, column, D×D block) triplets of f64.
fn push_entry<const D: usize>(out: &mut Vec<f64>, r: u32, c: u32, b: &Block<D>) {
    out.push(r as f64);
    out.push(c as f64);
    out.extend(b.iter().flatten());
}

impl<const D: usize> Level2Rows<D> {
    /// Assembles the owned rows of A₂ from every rank's upper-triangle part (`part`: this
    /// rank's (row, column, block) triplets, column ≥ row, the one-process aggregates) with
    /// `owner2` the owner of every aggregate ([`level2_owners`]), then the halo plan.
    /// Collective (two all-to-alls of P integers, the entries and the halo's requests to
    /// the ranks concerned). A malformed part or an owned row without a diagonal block (a
    /// bug) is an error for the caller to agree on; the collective steps are made first.
    pub fn assemble<C: Communicator>(
        comm: &C,
        part: &[f64],
        owner2: &[u32],
    ) -> Result<Self, String> {
        let size = comm.size() as usize;
        let rank = comm.rank();
        let me = rank as usize;
        let mut problem: Option<String> = None;
        // 1. Each entry to its row's owner, and its mirror to the column's.
        let mut outgoing: Vec<Vec<f64>> = vec![Vec::new(); size];
        let destination = |row: u32, problem: &mut Option<String>| -> Option<usize> {
            match owner2.get(row as usize) {
                Some(&o) if (o as usize) < size => Some(o as usize),
                _ => {
                    problem.get_or_insert(format!(
                        "rank {rank}: level-2 row {row} of its part of A2 has no owner"
                    ));
                    None
                }
            }
        };
        for e in part.chunks_exact(2 + D * D) {
            let (r, c) = (e[0] as u32, e[1] as u32);
            let b: Block<D> = std::array::from_fn(|i| std::array::from_fn(|j| e[2 + i * D + j]));
            if let Some(o) = destination(r, &mut problem) {
                push_entry(&mut outgoing[o], r, c, &b);
            }
            if c != r {
                if let Some(o) = destination(c, &mut problem) {
                    push_entry(&mut outgoing[o], c, r, &transpose_block(&b));
                }
            }
        }
        let counts: Vec<u64> = outgoing
            .iter()
            .enumerate()
            .map(|(q, v)| if q == me { 0 } else { v.len() as u64 })
            .collect();
        let mut theirs = vec![0u64; size];
        comm.all_to_all_into(&counts[..], &mut theirs[..]);
        let to: Vec<i32> = (0..size)
            .filter(|&q| counts[q] > 0)
            .map(|q| q as i32)
            .collect();
        let sends: Vec<Vec<f64>> = to.iter().map(|&q| outgoing[q as usize].clone()).collect();
        let from: Vec<i32> = (0..size)
            .filter(|&q| theirs[q] > 0)
            .map(|q| q as i32)
            .collect();
        let mut recvs: Vec<Vec<f64>> = from
            .iter()
            .map(|&q| vec![0.0; theirs[q as usize] as usize])
            .collect();
        swap(comm, &to, &sends, &from, &mut recvs, TAG_A2_ENTRIES);
        let sent_bytes = sends.iter().map(|s| s.len() * 8).sum();
        let received_bytes = recvs.iter().map(|s| s.len() * 8).sum();
        // 2. The contributions in rank order, this rank's own at its place: a stable sort
        //    by (row, column) then adds each entry's parts in rank order.
        let mut entries: Vec<(u32, u32, Block<D>)> = Vec::new();
        let mut received = from.iter().zip(&recvs).peekable();
        for q in 0..size {
            let buf: &[f64] = if q == me {
                &outgoing[me]
            } else if received.peek().is_some_and(|(&f, _)| f as usize == q) {
                received.next().expect("peeked").1
            } else {
                continue;
            };
            entries.extend(buf.chunks_exact(2 + D * D).map(|e| {
                let b: Block<D> =
                    std::array::from_fn(|i| std::array::from_fn(|j| e[2 + i * D + j]));
                (e[0] as u32, e[1] as u32, b)
            }));
        }
        drop(outgoing);
        entries.sort_by_key(|e| (e.0, e.1));
        let mut summed: Vec<(u32, u32, Block<D>)> = Vec::with_capacity(entries.len());
        for (r, c, b) in entries {
            match summed.last_mut() {
                Some(last) if (last.0, last.1) == (r, c) => {
                    for i in 0..D {
                        for j in 0..D {
                            last.2[i][j] += b[i][j];
                        }
                    }
                }
                _ => summed.push((r, c, b)),
            }
        }
        let owned: Vec<u32> = (0..owner2.len() as u32)
            .filter(|&a| owner2[a as usize] == rank as u32)
            .collect();
        // 3. Ghost columns grouped by owner; the neighbour set made symmetric.
        let mut needed_by_rank: Vec<Vec<u32>> = vec![Vec::new(); size];
        for &(r, c, _) in &summed {
            if owned.binary_search(&r).is_err() {
                problem.get_or_insert(format!(
                    "rank {rank}: it received level-2 row {r}, which it does not own"
                ));
            } else if owned.binary_search(&c).is_err() {
                match owner2.get(c as usize) {
                    Some(&o) if (o as usize) < size && o != rank as u32 => {
                        needed_by_rank[o as usize].push(c)
                    }
                    _ => {
                        problem.get_or_insert(format!(
                            "rank {rank}: level-2 column {c} has no other owner"
                        ));
                    }
                }
            }
        }
        let flags: Vec<u64> = needed_by_rank
            .iter()
            .map(|v| u64::from(!v.is_empty()))
            .collect();
        let mut their_flags = vec![0u64; size];
        comm.all_to_all_into(&flags[..], &mut their_flags[..]);
        let neighbours: Vec<i32> = (0..size)
            .filter(|&q| flags[q] > 0 || their_flags[q] > 0)
            .map(|q| q as i32)
            .collect();
        let needed: Vec<Vec<u32>> = neighbours
            .iter()
            .map(|&q| {
                let mut v = std::mem::take(&mut needed_by_rank[q as usize]);
                v.sort_unstable();
                v.dedup();
                v
            })
            .collect();
        let local_of_id: HashMap<u32, usize> =
            owned.iter().enumerate().map(|(k, &g)| (g, k)).collect();
        let halo = HaloPlan::new(comm, owned.len(), neighbours, &needed, &local_of_id);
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
        // 4. The owned rows in the local numbering.
        let n = owned.len();
        let mut a = BlockCsr::<D> {
            n,
            ncols: n + ghosts.len(),
            row_ptr: Vec::with_capacity(n + 1),
            col: Vec::with_capacity(summed.len()),
            val: Vec::with_capacity(summed.len()),
        };
        a.row_ptr.push(0);
        let mut at = summed.iter().peekable();
        for &g in &owned {
            let mut diagonal = false;
            while let Some((_, c, b)) = at.next_if(|e| e.0 == g) {
                diagonal |= *c == g;
                a.col.push(local_of[c]);
                a.val.push(*b);
            }
            if !diagonal {
                return Err(format!(
                    "rank {rank}: its level-2 aggregate {g} has no diagonal block of A2"
                ));
            }
            a.row_ptr.push(a.col.len());
        }
        Ok(Self {
            rows: HaloRows::from_parts(owned, ghosts, a, halo),
            n_global: owner2.len() * D,
            received_bytes,
            sent_bytes,
        })
    }

    /// Scalar rows of the owned aggregates.
    pub fn size(&self) -> usize {
        self.rows.size()
    }

    /// y = A₂ x on the owned aggregates (x on the owned aggregates): one exchange of the
    /// ghosts' values, then the owned rows. Collective.
    pub fn product<C: Communicator>(&mut self, comm: &C, x: &[f64], y: &mut [f64]) {
        self.rows.product(comm, x, y)
    }

    /// The Lanczos estimate of ρ(D₂⁻¹A₂) on the ranks: one process's start vector of the
    /// level-2 scalar rows, the distributed product, exact global sums, so one process's
    /// estimate to round-off. Every owned row has its diagonal block ([`Self::assemble`]
    /// checks it), so the error is the aggregate's, should that ever change. Collective.
    pub fn spectral_bound<C: Communicator>(
        &mut self,
        comm: &C,
        iterations: usize,
    ) -> Result<f64, String> {
        let diag = self
            .rows
            .diagonal()
            .map_err(|g| format!("level-2 aggregate {g} has no diagonal block"))?;
        let inv_diag = inverse(&diag);
        Ok(self
            .rows
            .spectral_bound(comm, &inv_diag, self.n_global, iterations))
    }

    /// Bytes of one exchange this rank receives (the ghost aggregates' values).
    pub fn halo_bytes(&self) -> usize {
        self.rows.halo_bytes()
    }

    /// The owned rows as (row, (column, block) pairs) of the one-process aggregates, rows
    /// increasing and each row's columns in the one-process order: for the comparison with
    /// one process's A₂.
    pub fn global_rows(&self) -> Vec<(u32, Vec<(u32, Block<D>)>)> {
        let mut out: Vec<(u32, Vec<(u32, Block<D>)>)> = Vec::new();
        for (g, c, b) in self.rows.global_entries() {
            match out.last_mut() {
                Some((row, entries)) if *row == g => entries.push((c, *b)),
                _ => out.push((g, vec![(c, *b)])),
            }
        }
        out
    }
}
