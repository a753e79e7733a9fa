//! The rows of a kept prolongator on the ranks, keyed by the particles' stable ids and sent
//! along when their particles migrate (docs/parallel.md "Hierarchy", "Kept for
//! `rebuild_interval` steps").
//!
//! One process keeps the build's smoothed P₀ and re-indexes its rows by particle id at every
//! reuse (`solver::KeptHierarchy::map_rows`). On the ranks a row must also be on the rank
//! that owns its particle now, and particles change ranks every step. **Why the rows travel
//! with the migration** rather than stay where they were built and be looked up: at the
//! migration the sending rank knows where each leaving particle goes (the owner of its new
//! cell), so its row can go in the same all-to-all pattern, to the one rank that needs it,
//! and nothing else moves (steps with no migration send nothing). Rows left on their build
//! rank would need a directory of which rank holds which id, and a request/reply round per
//! step to fetch the rows of the arriving particles: more messages for the same bytes.
//!
//! A row is its particle's id, its entries' columns (global level-1 aggregates, as numbered
//! at the build) and their D×D blocks, in the build's entry order, so that a reuse applies
//! exactly the build's P.

use super::halo::displacements;
use crate::linalg::block_csr::Block;
use crate::linalg::BlockCsr;
use mpi::datatype::{Partition, PartitionMut};
use mpi::traits::*;
use mpi::Count;

/// The kept rows of this rank, increasing by id.
#[derive(Debug, Clone, Default)]
pub struct KeptRows<const D: usize> {
    id: Vec<u32>,
    /// Entries of row k are `row_ptr[k]..row_ptr[k + 1]`.
    row_ptr: Vec<usize>,
    col: Vec<u32>,
    val: Vec<Block<D>>,
}

impl<const D: usize> KeptRows<D> {
    /// The rows of `p` (row k the particle `ids[k]`), sorted by id.
    pub fn new(ids: &[u32], p: &BlockCsr<D>) -> Self {
        assert_eq!(ids.len(), p.n, "one id per row of P");
        let mut order: Vec<usize> = (0..p.n).collect();
        order.sort_unstable_by_key(|&k| ids[k]);
        let mut out = Self {
            row_ptr: vec![0],
            ..Self::default()
        };
        for k in order {
            let range = p.row_ptr[k]..p.row_ptr[k + 1];
            out.id.push(ids[k]);
            out.col.extend_from_slice(&p.col[range.clone()]);
            out.val.extend_from_slice(&p.val[range]);
            out.row_ptr.push(out.col.len());
        }
        out
    }

    /// The row of particle `id`, if this rank holds it: its columns and blocks.
    pub fn row(&self, id: u32) -> Option<(&[u32], &[Block<D>])> {
        let k = self.id.binary_search(&id).ok()?;
        let range = self.row_ptr[k]..self.row_ptr[k + 1];
        Some((&self.col[range.clone()], &self.val[range]))
    }

    /// Sends the row of every particle i with `dest[i]` ≠ this rank (`ids[i]` its id; a
    /// particle without a row, a wall, sends nothing) to that rank and takes in the rows
    /// sent here: one all-to-all of the counts and one of the rows, the pattern of the
    /// particles' migration. Collective. Returns the bytes this rank sent.
    pub fn migrate<C: Communicator>(&mut self, comm: &C, ids: &[u32], dest: &[usize]) -> u64 {
        let (rank, size) = (comm.rank() as usize, comm.size() as usize);
        let mut out: Vec<Vec<f64>> = vec![Vec::new(); size];
        let mut leaving = vec![false; self.id.len()];
        for (&id, &to) in ids.iter().zip(dest) {
            if to == rank {
                continue;
            }
            let Ok(k) = self.id.binary_search(&id) else {
                continue;
            };
            leaving[k] = true;
            let range = self.row_ptr[k]..self.row_ptr[k + 1];
            // Ids and columns are u32: exact in an f64.
            let o = &mut out[to];
            o.push(f64::from(id));
            o.push(range.len() as f64);
            for e in range {
                o.push(f64::from(self.col[e]));
                o.extend(self.val[e].iter().flatten());
            }
        }
        let counts: Vec<Count> = out.iter().map(|o| o.len() as Count).collect();
        let mut theirs: Vec<Count> = vec![0; size];
        comm.all_to_all_into(&counts[..], &mut theirs[..]);
        // One spare element each: never an empty (dangling) buffer handed to MPI.
        let mut send: Vec<f64> = out.concat();
        let sent = send.len();
        send.push(0.0);
        let total: usize = theirs.iter().map(|&c| c as usize).sum();
        let mut recv = vec![0.0; total + 1];
        {
            let send_part = Partition::new(&send[..], &counts[..], displacements(&counts));
            let mut recv_part =
                PartitionMut::new(&mut recv[..], &theirs[..], displacements(&theirs));
            comm.all_to_all_varcount_into(&send_part, &mut recv_part);
        }
        recv.truncate(total);
        // The staying rows, then the arrived ones, re-sorted by id.
        let mut rows: Vec<(u32, Vec<(u32, Block<D>)>)> = Vec::new();
        for (k, &gone) in leaving.iter().enumerate() {
            if !gone {
                let range = self.row_ptr[k]..self.row_ptr[k + 1];
                let entries = range.map(|e| (self.col[e], self.val[e])).collect();
                rows.push((self.id[k], entries));
            }
        }
        let mut at = 0;
        while at < recv.len() {
            let id = recv[at] as u32;
            let len = recv[at + 1] as usize;
            at += 2;
            let mut entries = Vec::with_capacity(len);
            for _ in 0..len {
                let e = &recv[at..at + 1 + D * D];
                let block: Block<D> =
                    std::array::from_fn(|i| std::array::from_fn(|j| e[1 + i * D + j]));
                entries.push((e[0] as u32, block));
                at += 1 + D * D;
            }
            rows.push((id, entries));
        }
        rows.sort_unstable_by_key(|r| r.0);
        self.id.clear();
        self.row_ptr.clear();
        self.row_ptr.push(0);
        self.col.clear();
        self.val.clear();
        for (id, entries) in rows {
            self.id.push(id);
            for (c, b) in entries {
                self.col.push(c);
                self.val.push(b);
            }
            self.row_ptr.push(self.col.len());
        }
        (sent * 8) as u64
    }
}
