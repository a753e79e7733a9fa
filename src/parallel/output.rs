//! Frames of a distributed run (docs/parallel.md "Output and checkpoints"): every rank
//! writes the VTU *piece* of the particles it owns, rank 0 the `.pvtu` that lists the
//! pieces and the `.pvd` series that lists the `.pvtu` files, so that ParaView opens the
//! frames of N ranks as one time series, as it opens a one-process run's.
//!
//! Layout of frame `step` in the output directory:
//! `frames/particles_<step>.pvtu` and its pieces `frames/particles_<step>/rank_<r>.vtu`
//! (one directory per frame, so that a run on many ranks does not put ranks × frames files
//! in one directory; `io::run_output::frame_files` only lists the one-process `.vtu`
//! frames, so `mph render` does not mistake a piece for a frame).
//!
//! The writers are plain functions of "my particles", the rank and the number of ranks, so
//! that they run (and are tested) without MPI; [`write_frame`] (feature `mpi`) is the glue:
//! every rank writes its piece, the ranks agree that all pieces are on disk, and only then
//! rank 0 writes the `.pvtu` and the `.pvd`. Every file is written atomically, so a crash
//! leaves no half file, and the `.pvd` never lists a `.pvtu` whose pieces are not all there.

use crate::io::run_output::FrameArrays;
use crate::io::vtk::{write_pvd, write_pvtu};
use crate::particles::Particles;
use std::io;
use std::path::{Path, PathBuf};

/// `frames/particles_<step>.pvtu`, relative to the output directory (what the `.pvd` lists).
pub fn pvtu_name(step: usize) -> String {
    format!("frames/particles_{step:06}.pvtu")
}

/// The piece of `rank` in frame `step`, relative to the `.pvtu`'s directory (`frames/`),
/// as the `.pvtu` names it.
pub fn piece_source(step: usize, rank: usize) -> String {
    format!("particles_{step:06}/rank_{rank:04}.vtu")
}

/// The pieces of a frame written on `size` ranks, in rank order, as the `.pvtu` lists them.
pub fn piece_sources(step: usize, size: usize) -> Vec<String> {
    (0..size).map(|r| piece_source(step, r)).collect()
}

/// The frames of one rank of a distributed run, and (on rank 0) the series they form.
#[derive(Debug, Clone)]
pub struct PieceFrames {
    dir: PathBuf,
    rank: usize,
    size: usize,
    frames: Vec<(f64, String)>,
}

impl PieceFrames {
    /// The frames of rank `rank` of `size` writing into `out_dir` (whose `frames/` it
    /// creates: every rank does, so none depends on another's file system view).
    pub fn new(out_dir: &Path, rank: usize, size: usize) -> io::Result<Self> {
        assert!(rank < size, "rank {rank} of {size}");
        std::fs::create_dir_all(out_dir.join("frames"))?;
        Ok(Self {
            dir: out_dir.to_path_buf(),
            rank,
            size,
            frames: Vec::new(),
        })
    }

    /// The same, continuing a restarted run's `frames` (time, path), as
    /// `io::run_output::Frames::resume` kept them: the `.pvd` goes on listing them.
    pub fn with_frames(mut self, frames: Vec<(f64, String)>) -> Self {
        self.frames = frames;
        self
    }

    /// (time, `.pvtu` relative to the output directory) of every frame completed.
    pub fn list(&self) -> &[(f64, String)] {
        &self.frames
    }

    /// Writes this rank's piece of frame `step`: the VTU of `owned` (its owned particles,
    /// in any order), with the arrays of a one-process frame (`rheology` as in
    /// [`FrameArrays::fields`], the same on every rank).
    pub fn write_piece<const D: usize>(
        &self,
        step: usize,
        owned: &Particles<D>,
        rheology: bool,
    ) -> io::Result<()> {
        let path = self.dir.join("frames").join(piece_source(step, self.rank));
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        FrameArrays::of(owned).write(&path, owned, rheology)
    }

    /// Rank 0, once every rank's piece of frame `step` is on disk: writes its `.pvtu` and
    /// rewrites the `.pvd` to list every completed frame. `owned` only declares the arrays
    /// (their names and types, not their values; it may be empty).
    pub fn write_index<const D: usize>(
        &mut self,
        step: usize,
        time: f64,
        owned: &Particles<D>,
        rheology: bool,
    ) -> io::Result<()> {
        let name = pvtu_name(step);
        let arrays = FrameArrays::of(owned);
        write_pvtu(
            &self.dir.join(&name),
            &arrays.fields(owned, rheology),
            &piece_sources(step, self.size),
        )?;
        self.frames.push((time, name));
        write_pvd(&self.dir.join("particles.pvd"), &self.frames)
    }

    /// Records frame `step` as completed without writing anything (the ranks other than 0,
    /// so that every rank holds the same list, as a checkpoint stores it).
    pub fn record(&mut self, step: usize, time: f64) {
        self.frames.push((time, pvtu_name(step)));
    }
}

#[cfg(feature = "mpi")]
pub use glue::write_frame;

#[cfg(feature = "mpi")]
mod glue {
    use super::PieceFrames;
    use crate::particles::Particles;
    use mpi::collective::SystemOperation;
    use mpi::traits::*;

    /// Writes frame `step` at `time` of a distributed run: every rank its piece of `owned`,
    /// then, when every piece is on disk, rank 0 the `.pvtu` and the `.pvd`. Collective.
    /// The ranks agree on the outcome (two all-reduces), so all return the same `Ok` or an
    /// `Err` naming the lowest rank that failed; on an error the `.pvd` still lists only
    /// complete frames.
    pub fn write_frame<C: Communicator, const D: usize>(
        comm: &C,
        frames: &mut PieceFrames,
        step: usize,
        time: f64,
        owned: &Particles<D>,
    ) -> Result<(), String> {
        let rank = comm.rank();
        // Whether the viscoplastic arrays exist is a property of the case, but a rank
        // without particles cannot tell: any rank that has them decides.
        let mine = i32::from(!owned.viscosity.is_empty());
        let mut rheology = 0i32;
        comm.all_reduce_into(&mine, &mut rheology, SystemOperation::max());
        let rheology = rheology != 0;
        let piece = frames.write_piece(step, owned, rheology);
        agree(comm, piece.err(), &format!("its piece of frame {step}"))?;
        let index = if rank == 0 {
            frames.write_index(step, time, owned, rheology)
        } else {
            frames.record(step, time);
            Ok(())
        };
        agree(comm, index.err(), &format!("the index of frame {step}"))
    }

    /// Every rank learns whether some rank failed (`error` on this one): `Err` naming the
    /// lowest failing rank on all of them.
    fn agree<C: Communicator>(
        comm: &C,
        error: Option<std::io::Error>,
        what: &str,
    ) -> Result<(), String> {
        let first = crate::parallel::status::first_failing_rank(comm, error.is_some());
        match error {
            Some(e) => Err(format!("rank {}: cannot write {what}: {e}", comm.rank())),
            None => match first {
                Some(f) => Err(format!(
                    "rank {}: stopping: rank {f} could not write {what}",
                    comm.rank()
                )),
                None => Ok(()),
            },
        }
    }
}
