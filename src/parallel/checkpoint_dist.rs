//! Checkpoints that do not depend on the number of ranks (docs/parallel.md "Output and
//! checkpoints"): the one checkpoint format of `checkpoint`, with the particles in
//! increasing id order. Written by N ranks, the file is the same bytes for every N (and the
//! same as [`encode_in_id_order`] of the whole state on one process), so a run restarts
//! from it on any number of ranks, or with `mph run --restart` on one process without MPI.
//!
//! Rank 0 writes the file. The particle records travel to it in **rounds of ids**: round k
//! gathers from every rank the records of its particles with ids in
//! [k·B, (k + 1)·B) (B = [`DEFAULT_BLOCK_IDS`]), sorts them by id and appends them, so rank 0
//! holds at most B records at a time (ids are unique) — B × 145 bytes in 3D, 38 MB for the
//! default B = 2^18, whatever the total — and the CRC-32 is computed as the bytes stream
//! out. The other ranks hold their own records of one round. A record has a fixed size and
//! carries its id at a fixed offset, so records are sorted and checked without decoding.
//!
//! The pure parts ([`sorted_by_id`], [`block_records`], [`order_block`],
//! [`encode_in_id_order`]) need no MPI; [`write_distributed`] (feature `mpi`) is the glue.

use crate::checkpoint::{crc32, Checkpoint};
use crate::checkpoint::{encode_head, encode_particle, particle_record_bytes, record_id_offset};
use crate::particles::Particles;

/// Ids per gathering round: bounds what rank 0 holds at once (see the module text).
pub const DEFAULT_BLOCK_IDS: u64 = 1 << 18;

/// The indices of `p`'s particles in increasing id order.
pub fn sorted_by_id<const D: usize>(p: &Particles<D>) -> Vec<usize> {
    let mut order: Vec<usize> = (0..p.len()).collect();
    order.sort_unstable_by_key(|&i| p.id[i]);
    order
}

/// The records of the particles of `p` whose ids lie in `ids` (a half-open range), in id
/// order; `by_id` is [`sorted_by_id`] of `p`.
pub fn block_records<const D: usize>(
    p: &Particles<D>,
    by_id: &[usize],
    ids: std::ops::Range<u64>,
) -> Vec<u8> {
    let start = by_id.partition_point(|&i| u64::from(p.id[i]) < ids.start);
    let end = by_id.partition_point(|&i| u64::from(p.id[i]) < ids.end);
    let mut out = Vec::with_capacity((end - start) * particle_record_bytes(D));
    for &i in &by_id[start..end] {
        encode_particle(&mut out, p, i);
    }
    out
}

/// The id in a record of a `d`-dimensional checkpoint.
pub fn record_id(record: &[u8], d: usize) -> u32 {
    let at = record_id_offset(d);
    u32::from_le_bytes([record[at], record[at + 1], record[at + 2], record[at + 3]])
}

/// The records gathered from all ranks for one round (`bytes`, whole records of dimension
/// `d` one after another, in any order) sorted by id. An id that occurs twice (a particle
/// two ranks both claim to own) is an error naming it.
pub fn order_block(bytes: &[u8], d: usize) -> Result<Vec<u8>, String> {
    let size = particle_record_bytes(d);
    if !bytes.len().is_multiple_of(size) {
        return Err(format!(
            "{} bytes are not whole particle records of {size} bytes",
            bytes.len()
        ));
    }
    let mut records: Vec<&[u8]> = bytes.chunks_exact(size).collect();
    records.sort_unstable_by_key(|r| record_id(r, d));
    if let Some(w) = records
        .windows(2)
        .find(|w| record_id(w[0], d) == record_id(w[1], d))
    {
        return Err(format!(
            "particle id {} is held by two ranks",
            record_id(w[0], d)
        ));
    }
    Ok(records.concat())
}

/// The checkpoint file of `c` with its particles in increasing id order: what
/// [`write_distributed`] writes for the same state on any number of ranks. (One process's
/// own `checkpoint::write` keeps the storage order instead, which a bit-for-bit restart of
/// that process needs.)
pub fn encode_in_id_order<const D: usize>(c: &Checkpoint<D>) -> Vec<u8> {
    let p = &c.particles;
    let mut bytes = encode_head(c, p.len());
    for i in sorted_by_id(p) {
        encode_particle(&mut bytes, p, i);
    }
    let sum = crc32(&bytes);
    bytes.extend_from_slice(&sum.to_le_bytes());
    bytes
}

#[cfg(feature = "mpi")]
pub use glue::write_distributed;

#[cfg(feature = "mpi")]
mod glue {
    use super::{block_records, order_block, sorted_by_id};
    use crate::checkpoint::{encode_head, Checkpoint};
    use crate::io::atomic::write_atomic;
    use mpi::collective::SystemOperation;
    use mpi::datatype::PartitionMut;
    use mpi::traits::*;
    use mpi::Count;
    use std::io::{self, Write};
    use std::path::Path;

    /// A buffer to back empty sends.
    static DUMMY: [u8; 1] = [0];

    /// `bytes`, or an empty slice of `dummy` when it is empty. An empty `Vec<u8>`'s pointer
    /// is the dangling address 1, which is Open MPI's `MPI_IN_PLACE`: passed as a send
    /// buffer it makes `MPI_Gatherv` fail with MPI_ERR_ARG on a non-root rank (found on 4
    /// ranks, a round in which one rank owns no id), and on the root it would mean "in
    /// place". A slice of a real array has a real address.
    fn sendable<'a>(bytes: &'a [u8], dummy: &'a [u8; 1]) -> &'a [u8] {
        if bytes.is_empty() {
            &dummy[..0]
        } else {
            bytes
        }
    }

    /// Writes the checkpoint of a distributed run to `path` (on rank 0, atomically), with
    /// the particles in id order: `c` holds this rank's owned particles and the run's
    /// state, which is the same on every rank (rank 0's is written). `block_ids`: ids per
    /// round (see the module text). Collective; every rank returns the same outcome (an
    /// `Err` naming the rank that failed), and no rank is left waiting when one fails:
    /// rank 0 takes part in every round even after a write error.
    pub fn write_distributed<C: Communicator, const D: usize>(
        comm: &C,
        path: &Path,
        c: &Checkpoint<D>,
        block_ids: u64,
    ) -> Result<(), String> {
        assert!(block_ids > 0);
        let rank = comm.rank();
        let p = &c.particles;
        let mine = p.len() as u64;
        let mut total = 0u64;
        comm.all_reduce_into(&mine, &mut total, SystemOperation::sum());
        // One past the largest id (0 without particles): how many rounds there are.
        let end_mine = p.id.iter().map(|&i| u64::from(i) + 1).max().unwrap_or(0);
        let mut end = 0u64;
        comm.all_reduce_into(&end_mine, &mut end, SystemOperation::max());
        // The state the ranks share must be one state: a rank a step ahead would make the
        // file a mix of two.
        let step = c.step as u64;
        let (mut lo, mut hi) = (0u64, 0u64);
        comm.all_reduce_into(&step, &mut lo, SystemOperation::min());
        comm.all_reduce_into(&step, &mut hi, SystemOperation::max());
        if lo != hi {
            return Err(format!(
                "rank {rank}: the ranks are at steps {lo} to {hi}: no checkpoint written"
            ));
        }
        let rounds = end.div_ceil(block_ids);
        let by_id = sorted_by_id(p);
        let root = comm.process_at_rank(0);

        if rank != 0 {
            for k in 0..rounds {
                let mine = block_records(p, &by_id, k * block_ids..(k + 1) * block_ids);
                let count = mine.len() as Count;
                root.gather_into(&count);
                root.gather_varcount_into(sendable(&mine, &DUMMY));
            }
        } else {
            let size = comm.size() as usize;
            let rounds_run = std::cell::Cell::new(false);
            // Every round runs, whatever fails: the first error is kept and returned after.
            let run_rounds = |w: Option<&mut dyn Write>| -> Result<(), String> {
                rounds_run.set(true);
                let mut w = w;
                let mut first_error: Option<String> = None;
                if let Some(out) = w.as_deref_mut() {
                    if let Err(e) = out.write_all(&encode_head(c, total as usize)) {
                        first_error = Some(e.to_string());
                    }
                }
                let mut hasher = crc32fast::Hasher::new();
                hasher.update(&encode_head(c, total as usize));
                let mut written = 0u64;
                for k in 0..rounds {
                    let mine = block_records(p, &by_id, k * block_ids..(k + 1) * block_ids);
                    let count = mine.len() as Count;
                    let mut counts: Vec<Count> = vec![0; size];
                    root.gather_into_root(&count, &mut counts[..]);
                    let displs = crate::parallel::halo::displacements(&counts);
                    let sum: usize = counts.iter().map(|&n| n as usize).sum();
                    // One spare byte: never an empty buffer (see `sendable`).
                    let mut all = vec![0u8; sum + 1];
                    {
                        let mut part = PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
                        root.gather_varcount_into_root(sendable(&mine, &DUMMY), &mut part);
                    }
                    all.truncate(sum);
                    if first_error.is_some() {
                        continue;
                    }
                    match order_block(&all, D) {
                        Ok(block) => {
                            written +=
                                (block.len() / crate::checkpoint::particle_record_bytes(D)) as u64;
                            hasher.update(&block);
                            if let Some(out) = w.as_deref_mut() {
                                if let Err(e) = out.write_all(&block) {
                                    first_error = Some(e.to_string());
                                }
                            }
                        }
                        Err(e) => first_error = Some(e),
                    }
                }
                if let Some(e) = first_error {
                    return Err(e);
                }
                if written != total {
                    return Err(format!(
                        "gathered {written} particle records, the ranks own {total}"
                    ));
                }
                let sum = hasher.finalize();
                if let Some(out) = w {
                    out.write_all(&sum.to_le_bytes())
                        .map_err(|e| e.to_string())?;
                }
                Ok(())
            };
            let mut gather_error = None;
            let written = write_atomic(path, |w| {
                run_rounds(Some(w)).map_err(|e| {
                    gather_error = Some(e.clone());
                    io::Error::other(e)
                })
            });
            // The temporary file could not even be created: the others still send.
            let result = match written {
                Ok(()) => Ok(()),
                Err(e) => {
                    if !rounds_run.get() {
                        let _ = run_rounds(None);
                    }
                    Err(gather_error.unwrap_or_else(|| e.to_string()))
                }
            };
            let failed = i32::from(result.is_err());
            let mut flag = failed;
            root.broadcast_into(&mut flag);
            return result.map_err(|e| format!("rank 0: cannot write {}: {e}", path.display()));
        }
        let mut flag = 0i32;
        root.broadcast_into(&mut flag);
        if flag != 0 {
            return Err(format!(
                "rank {rank}: stopping: rank 0 could not write the checkpoint {}",
                path.display()
            ));
        }
        Ok(())
    }
}
