//! The halo exchange over MPI (docs/parallel.md "Halo"): which owned particles each rank
//! sends to which neighbour rank, where the ghosts it receives go, the exchange of a
//! per-particle field with non-blocking point-to-point messages, and global sums that do
//! not depend on the number of ranks.
//!
//! A rank's local particles are its owned ones first, then its ghosts grouped by the rank
//! that owns them (neighbour ranks in increasing order), each group in the order the rank
//! asked for them.

use super::exact_sum::{exact_dot, ExactSum, WORDS};
use mpi::collective::SystemOperation;
use mpi::traits::*;
use std::collections::HashMap;
use std::ops::Range;

/// Message tags of the plan's set-up and of the exchanges.
const TAG_COUNT: i32 = 1;
const TAG_IDS: i32 = 2;
const TAG_FIELD: i32 = 3;

/// Who sends what to whom.
#[derive(Debug, Clone, Default)]
pub struct HaloPlan {
    /// Particles this rank owns (local indices 0..owned).
    pub owned: usize,
    /// The ranks this one exchanges with, increasing.
    pub neighbours: Vec<i32>,
    /// Per neighbour: the local indices of the owned particles it needs, in the order it
    /// stores them.
    pub send: Vec<Vec<u32>>,
    /// Per neighbour: the local slots its particles go into (within owned..owned + ghosts).
    pub recv: Vec<Range<usize>>,
    /// Packing buffers of the sends, kept between exchanges.
    send_buffer: Vec<Vec<f64>>,
}

impl HaloPlan {
    /// Builds the plan from what this rank needs: `needed[n]` the ids of the particles it
    /// needs from `neighbours[n]` (the ranks owning a cell next to one of its cells: the
    /// relation is symmetric, so every neighbour expects a request, possibly empty).
    /// Sends each neighbour its request and receives theirs; `local_of_id` maps an id this
    /// rank owns to its local index (a request for a particle it does not own is an error,
    /// named with both ranks).
    pub fn new<C: Communicator>(
        comm: &C,
        owned: usize,
        neighbours: Vec<i32>,
        needed: &[Vec<u32>],
        local_of_id: &HashMap<u32, usize>,
    ) -> Result<Self, String> {
        assert_eq!(neighbours.len(), needed.len());
        let n = neighbours.len();
        // 1. Request sizes.
        let my_counts: Vec<u64> = needed.iter().map(|v| v.len() as u64).collect();
        let mut their_counts = vec![0u64; n];
        mpi::request::multiple_scope(2 * n, |scope, reqs| {
            for (k, &r) in neighbours.iter().enumerate() {
                let p = comm.process_at_rank(r);
                reqs.add(p.immediate_send_with_tag(scope, &my_counts[k..k + 1], TAG_COUNT));
            }
            for (slot, &r) in their_counts.chunks_mut(1).zip(&neighbours) {
                let p = comm.process_at_rank(r);
                reqs.add(p.immediate_receive_into_with_tag(scope, slot, TAG_COUNT));
            }
            let mut done = Vec::with_capacity(2 * n);
            reqs.wait_all(&mut done);
        });
        // 2. The requests themselves: ids.
        let mut requested: Vec<Vec<u32>> = their_counts
            .iter()
            .map(|&c| vec![0u32; c as usize])
            .collect();
        mpi::request::multiple_scope(2 * n, |scope, reqs| {
            for (k, &r) in neighbours.iter().enumerate() {
                let p = comm.process_at_rank(r);
                reqs.add(p.immediate_send_with_tag(scope, &needed[k][..], TAG_IDS));
            }
            for (buf, &r) in requested.iter_mut().zip(&neighbours) {
                let p = comm.process_at_rank(r);
                reqs.add(p.immediate_receive_into_with_tag(scope, &mut buf[..], TAG_IDS));
            }
            let mut done = Vec::with_capacity(2 * n);
            reqs.wait_all(&mut done);
        });
        let me = comm.rank();
        let send = requested
            .iter()
            .zip(&neighbours)
            .map(|(ids, &r)| {
                ids.iter()
                    .map(|id| {
                        local_of_id.get(id).map(|&l| l as u32).ok_or_else(|| {
                            format!(
                                "rank {r} asked rank {me} for particle {id}, which it does not own"
                            )
                        })
                    })
                    .collect::<Result<Vec<u32>, String>>()
            })
            .collect::<Result<Vec<_>, String>>()?;
        let mut recv = Vec::with_capacity(n);
        let mut next = owned;
        for ids in needed {
            recv.push(next..next + ids.len());
            next += ids.len();
        }
        Ok(Self {
            owned,
            neighbours,
            send,
            recv,
            send_buffer: vec![Vec::new(); n],
        })
    }

    /// Number of ghosts (local slots after the owned particles).
    pub fn ghosts(&self) -> usize {
        self.recv.last().map_or(0, |r| r.end - self.owned)
    }

    /// Bytes this rank receives per exchange of a field of `components` f64 per particle.
    pub fn recv_bytes(&self, components: usize) -> usize {
        self.ghosts() * components * 8
    }

    /// Sends the owned entries of `field` that the neighbours need and receives the ghosts'
    /// into their slots: all receives and sends posted at once (non-blocking), then waited
    /// for together, so no pair of ranks waits on the other's order.
    pub fn exchange<C: Communicator, const D: usize>(&mut self, comm: &C, field: &mut [[f64; D]]) {
        assert_eq!(
            field.len(),
            self.owned + self.ghosts(),
            "field of the local particles"
        );
        for (buf, idx) in self.send_buffer.iter_mut().zip(&self.send) {
            buf.clear();
            buf.extend(idx.iter().flat_map(|&i| field[i as usize]));
        }
        let n = self.neighbours.len();
        let ghosts = field[self.owned..].as_flattened_mut();
        let mut slots = Vec::with_capacity(n);
        let mut rest = ghosts;
        for r in &self.recv {
            let (mine, tail) = rest.split_at_mut(r.len() * D);
            slots.push(mine);
            rest = tail;
        }
        let (neighbours, buffers) = (&self.neighbours, &self.send_buffer);
        mpi::request::multiple_scope(2 * n, |scope, reqs| {
            for (slot, &r) in slots.into_iter().zip(neighbours) {
                let p = comm.process_at_rank(r);
                reqs.add(p.immediate_receive_into_with_tag(scope, slot, TAG_FIELD));
            }
            for (buf, &r) in buffers.iter().zip(neighbours) {
                let p = comm.process_at_rank(r);
                reqs.add(p.immediate_send_with_tag(scope, &buf[..], TAG_FIELD));
            }
            let mut done = Vec::with_capacity(2 * n);
            reqs.wait_all(&mut done);
        });
    }
}

/// Σ over all ranks of the values in each rank's `local` accumulator, rounded once: one
/// `MPI_Allreduce` (`MPI_SUM` on the accumulators' i64 words, exact and associative), so the
/// result is the same bits for any number of ranks and any split of the values.
pub fn global_sum<C: Communicator>(comm: &C, local: &ExactSum) -> f64 {
    let mine = local.to_words();
    let mut total = [0i64; WORDS];
    comm.all_reduce_into(&mine[..], &mut total[..], SystemOperation::sum());
    ExactSum::from_words(&total).value()
}

/// The dot product of two distributed vectors (each rank its owned entries): the same bits
/// as [`exact_dot`] of the whole vectors on one process.
pub fn global_dot<C: Communicator>(comm: &C, a: &[f64], b: &[f64]) -> f64 {
    global_sum(comm, &exact_dot(a, b))
}

/// Each rank's offset in a varcount buffer of these per-rank counts (exclusive prefix sums):
/// the displacements of `MPI_Gatherv` / `MPI_Alltoallv`.
pub fn displacements(counts: &[mpi::Count]) -> Vec<mpi::Count> {
    counts
        .iter()
        .scan(0, |acc, &n| {
            let d = *acc;
            *acc += n;
            Some(d)
        })
        .collect()
}

/// A real buffer behind empty sends (an empty `Vec`'s dangling pointer can be Open MPI's
/// `MPI_IN_PLACE`, see `checkpoint_dist`).
static DUMMY_F64: [f64; 1] = [0.0];

/// `v`, or an empty slice of a real buffer if `v` is empty (see [`DUMMY_F64`]).
pub fn sendable(v: &[f64]) -> &[f64] {
    if v.is_empty() {
        &DUMMY_F64[..0]
    } else {
        v
    }
}

/// Every rank's `mine` concatenated on rank 0 in rank order (counts first, then the values:
/// `MPI_Gather` + `MPI_Gatherv`), with the per-rank counts; the other ranks get two empty
/// vectors. Collective.
pub fn gather_to_root<C: Communicator>(comm: &C, mine: &[f64]) -> (Vec<f64>, Vec<mpi::Count>) {
    let root = comm.process_at_rank(0);
    let n = mine.len() as mpi::Count;
    if comm.rank() != 0 {
        root.gather_into(&n);
        root.gather_varcount_into(sendable(mine));
        return (Vec::new(), Vec::new());
    }
    let mut counts = vec![0 as mpi::Count; comm.size() as usize];
    root.gather_into_root(&n, &mut counts[..]);
    let displs = displacements(&counts);
    let total: usize = counts.iter().map(|&c| c as usize).sum();
    // One element more than received: a real buffer even when every rank sends nothing.
    let mut all = vec![0.0; total + 1];
    {
        let mut part = mpi::datatype::PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
        root.gather_varcount_into_root(sendable(mine), &mut part);
    }
    all.truncate(total);
    (all, counts)
}
