//! The files of one run (docs/cli.md): `steps.csv` (flushed every step), VTK frames with
//! their `particles.pvd`, `--dump-system` folders. Every whole-file write is atomic, so a run
//! killed at any moment leaves every completed file readable.

use super::mtx::{write_mtx_coordinate, write_mtx_vector};
use super::vtk::{write_pvd, write_vtu, PointData};
use crate::particles::{Kind, Particles};
use crate::simulation::{Simulation, StepReport};
use crate::vecd;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::path::{Path, PathBuf};

/// Columns of `steps.csv`; the first eleven are the interface contract.
pub const STEPS_HEADER: &str = "step,time,iterations,rel_residual,kinetic_energy,potential_energy,\
elastic_energy,dissipated_energy,max_speed,front_x,step_seconds,neighbor_seconds,assembly_seconds,\
setup_seconds,solve_seconds,energy_budget_residual,solver_fallback,converged,surface_energy";

/// `steps.csv`, one row per step, flushed after each row.
pub struct StepsCsv {
    file: BufWriter<File>,
}

/// The header of `steps.csv` with `extra` columns after the standard ones.
fn header_with(extra: &[&str]) -> String {
    let mut h = STEPS_HEADER.to_string();
    for c in extra {
        h.push(',');
        h.push_str(c);
    }
    h
}

impl StepsCsv {
    pub fn create(path: &Path) -> io::Result<Self> {
        Self::create_with(path, &[])
    }

    /// `steps.csv` with `extra` columns after the standard ones (a distributed run's
    /// `ranks`, `imbalance`), whose values each row gives to [`StepsCsv::append_with`].
    pub fn create_with(path: &Path, extra: &[&str]) -> io::Result<Self> {
        let mut file = BufWriter::new(File::create(path)?);
        writeln!(file, "{}", header_with(extra))?;
        file.flush()?;
        Ok(Self { file })
    }

    /// Continues `steps.csv` after a restart from step `step`, in the same directory: see
    /// [`StepsCsv::resume_from`] with `source` = `path`.
    pub fn resume(path: &Path, step: usize) -> io::Result<(Self, Option<usize>)> {
        Self::resume_from(path, path, step)
    }

    /// Starts `path` for a run restarted from step `step`: the header, then the rows of the
    /// steps up to `step` taken from `source` (the same file when the restart continues its
    /// own directory) when they form a contiguous run of steps ending at `step` (dropping
    /// rows a later, interrupted attempt wrote, and a partial last line of a killed run);
    /// otherwise the header alone, so the file never has a gap. Written atomically, then
    /// opened for appending. Returns the first step kept (None: no earlier rows). A missing
    /// `source` counts as no earlier rows.
    pub fn resume_from(
        source: &Path,
        path: &Path,
        step: usize,
    ) -> io::Result<(Self, Option<usize>)> {
        Self::resume_from_with(source, path, step, &[])
    }

    /// [`StepsCsv::resume_from`] for a file with `extra` columns: only rows with all of
    /// them are kept (so a distributed restart drops a one-process run's rows and the other
    /// way round, rather than mixing two layouts in one file).
    pub fn resume_from_with(
        source: &Path,
        path: &Path,
        step: usize,
        extra: &[&str],
    ) -> io::Result<(Self, Option<usize>)> {
        let header = header_with(extra);
        let old = match std::fs::read_to_string(source) {
            Ok(s) => s,
            Err(e) if e.kind() == io::ErrorKind::NotFound => String::new(),
            Err(e) => return Err(super::atomic::with_path(source, e)),
        };
        let columns = header.split(',').count();
        let mut rows: Vec<(usize, &str)> = Vec::new();
        for line in old
            .lines()
            .skip(1)
            .filter(|l| l.split(',').count() == columns)
        {
            match line.split(',').next().and_then(|v| v.parse::<usize>().ok()) {
                Some(s) if s <= step => rows.push((s, line)),
                _ => break,
            }
        }
        let contiguous = rows.last().is_some_and(|&(s, _)| s == step)
            && rows.windows(2).all(|w| w[1].0 == w[0].0 + 1);
        if !contiguous {
            rows.clear();
        }
        super::atomic::write_atomic(path, |w| {
            writeln!(w, "{header}")?;
            for (_, line) in &rows {
                writeln!(w, "{line}")?;
            }
            Ok(())
        })?;
        let file = std::fs::OpenOptions::new().append(true).open(path)?;
        Ok((
            Self {
                file: BufWriter::new(file),
            },
            rows.first().map(|&(s, _)| s),
        ))
    }

    /// Appends the row of one step. `dissipated_total` is the cumulative dissipation and
    /// `budget_residual` = E(t) + dissipated − E(0).
    /// `converged` is false for a step whose solve stopped at `max_iterations` and went on
    /// (`solver.on_solver_failure = "continue"`).
    pub fn append(
        &mut self,
        r: &StepReport,
        dissipated_total: f64,
        budget_residual: f64,
        converged: bool,
    ) -> io::Result<()> {
        self.append_with(r, dissipated_total, budget_residual, converged, "")
    }

    /// [`StepsCsv::append`] with the values of the extra columns, already formatted and
    /// joined by commas (`""`: none).
    pub fn append_with(
        &mut self,
        r: &StepReport,
        dissipated_total: f64,
        budget_residual: f64,
        converged: bool,
        extra: &str,
    ) -> io::Result<()> {
        let t = &r.times;
        let sep = if extra.is_empty() { "" } else { "," };
        writeln!(
            self.file,
            "{},{:e},{},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{:e},{},{},{:e}{sep}{extra}",
            r.step,
            r.time,
            r.solve.iterations,
            r.solve.rel_residual,
            r.energies.kinetic,
            r.energies.potential,
            r.energies.elastic,
            dissipated_total,
            r.max_speed,
            r.front_x,
            t.total(),
            t.neighbors,
            t.assembly,
            t.setup,
            t.solve,
            budget_residual,
            u8::from(r.solve.fallback),
            u8::from(converged),
            r.energies.surface
        )?;
        self.file.flush()
    }
}

/// The VTK frames written so far and the `.pvd` that lists them.
pub struct Frames {
    dir: PathBuf,
    frames: Vec<(f64, String)>,
}

impl Frames {
    pub fn new(out_dir: &Path) -> io::Result<Self> {
        std::fs::create_dir_all(out_dir.join("frames"))?;
        Ok(Self {
            dir: out_dir.to_path_buf(),
            frames: Vec::new(),
        })
    }

    /// Continues the frames of a restarted run: `frames` are those written up to its
    /// checkpoint, in `source_dir` (the checkpoint's directory). When that is another
    /// directory, each frame still there is hard-linked (or copied) into `out_dir`. Frames
    /// that do not exist in `out_dir` afterwards are left out, so the `.pvd`, rewritten to list
    /// exactly the rest, never names a missing file. Returns the frames and how many of
    /// the listed ones were missing.
    pub fn resume(
        out_dir: &Path,
        source_dir: &Path,
        frames: Vec<(f64, String)>,
    ) -> io::Result<(Self, usize)> {
        std::fs::create_dir_all(out_dir.join("frames"))?;
        let same_dir = same_directory(out_dir, source_dir);
        let listed = frames.len();
        let mut kept = Vec::with_capacity(listed);
        for (t, name) in frames {
            // Names come from a checksummed checkpoint; still, never follow one out of the
            // directory.
            if name.contains("..") || Path::new(&name).is_absolute() {
                continue;
            }
            let dst = out_dir.join(&name);
            if !same_dir {
                let src = source_dir.join(&name);
                if src.is_file() {
                    // A distributed run's frame is a `.pvtu` and its pieces
                    // (parallel::output): the pieces come along, before the file naming them.
                    for piece in pvtu_pieces(&src) {
                        let (from, to) =
                            (frame_dir(&src).join(&piece), frame_dir(&dst).join(&piece));
                        if from.is_file() {
                            if let Some(parent) = to.parent() {
                                std::fs::create_dir_all(parent)?;
                            }
                            super::atomic::link_or_copy(&from, &to)?;
                        }
                    }
                    super::atomic::link_or_copy(&src, &dst)?;
                }
            }
            let complete = pvtu_pieces(&dst)
                .iter()
                .all(|piece| frame_dir(&dst).join(piece).is_file());
            if dst.is_file() && complete {
                kept.push((t, name));
            }
        }
        let missing = listed - kept.len();
        let f = Self {
            dir: out_dir.to_path_buf(),
            frames: kept,
        };
        write_pvd(&f.dir.join("particles.pvd"), &f.frames)?;
        Ok((f, missing))
    }

    pub fn count(&self) -> usize {
        self.frames.len()
    }

    /// (time, path relative to the output directory) of every frame written.
    pub fn list(&self) -> &[(f64, String)] {
        &self.frames
    }

    /// Whether the frame of `step` has been written.
    pub fn has_step(&self, step: usize) -> bool {
        let name = format!("frames/particles_{step:06}.vtu");
        self.frames.iter().any(|(_, n)| *n == name)
    }

    /// Writes the current particle state as `frames/particles_<step>.vtu` and rewrites the
    /// `.pvd` so it always lists exactly the frames on disk.
    pub fn write<const D: usize>(&mut self, sim: &Simulation<D>) -> io::Result<()> {
        let name = format!("frames/particles_{:06}.vtu", sim.step);
        let p = &sim.particles;
        FrameArrays::of(p).write(&self.dir.join(&name), p, !p.viscosity.is_empty())?;
        self.frames.push((sim.time(), name));
        write_pvd(&self.dir.join("particles.pvd"), &self.frames)
    }
}

/// The point arrays of a frame that are not stored as such in `Particles` (converted to
/// the VTU types). One place for the frame's arrays, so that a one-process frame and a
/// distributed run's pieces (`parallel::output`) hold the same arrays.
pub struct FrameArrays {
    points: Vec<[f64; 3]>,
    velocity: Vec<[f64; 3]>,
    material: Vec<i32>,
    kind: Vec<i32>,
    id: Vec<i32>,
}

impl FrameArrays {
    pub fn of<const D: usize>(p: &Particles<D>) -> Self {
        Self {
            points: p.x.iter().map(vecd::to3).collect(),
            velocity: p.u.iter().map(vecd::to3).collect(),
            material: p.material.iter().map(|&m| m as i32).collect(),
            kind: p
                .kind
                .iter()
                // The VTU `type` encoding (0 fluid, 1 wall); exhaustive, so a new kind needs
                // a code.
                .map(|&k| match k {
                    Kind::Fluid => 0,
                    Kind::Wall => 1,
                })
                .collect(),
            id: p.id.iter().map(|&i| i as i32).collect(),
        }
    }

    pub fn points(&self) -> &[[f64; 3]] {
        &self.points
    }

    /// The named point arrays of `p` (the particles these arrays were made of), in file
    /// order. `rheology`: with the μ, γ̇ and τ_y of a viscoplastic material (docs/method.md
    /// §4.5); Newtonian runs keep their frames as they were (the fields are not computed).
    /// It is a parameter rather than read from `p` because a rank holding no particle must
    /// still declare the arrays the other ranks write.
    pub fn fields<'a, const D: usize>(
        &'a self,
        p: &'a Particles<D>,
        rheology: bool,
    ) -> Vec<(&'static str, PointData<'a>)> {
        let mut fields = vec![
            ("velocity", PointData::Vector3(&self.velocity)),
            ("pressure", PointData::Scalar(&p.pressure)),
            ("strain", PointData::Scalar(&p.strain)),
            ("material", PointData::Int(&self.material)),
            ("type", PointData::Int(&self.kind)),
            ("id", PointData::Int(&self.id)),
        ];
        if rheology {
            fields.extend([
                ("viscosity", PointData::Scalar(&p.viscosity)),
                ("strain_rate", PointData::Scalar(&p.strain_rate)),
                ("yield_stress", PointData::Scalar(&p.yield_stress)),
            ]);
        }
        fields
    }

    /// Writes the frame of `p` to `path` (atomically).
    pub fn write<const D: usize>(
        &self,
        path: &Path,
        p: &Particles<D>,
        rheology: bool,
    ) -> io::Result<()> {
        write_vtu(path, &self.points, &self.fields(p, rheology))
    }
}

/// The pieces a `.pvtu` frame names (relative to its directory; none for a `.vtu` frame,
/// or a `.pvtu` that cannot be read, which then counts as complete only if it exists). A
/// piece naming a file outside the frames' directory is left out.
fn pvtu_pieces(frame: &Path) -> Vec<String> {
    if frame.extension().is_none_or(|e| e != "pvtu") {
        return Vec::new();
    }
    match super::vtk::read_pvtu(frame) {
        Ok(d) => d
            .pieces
            .into_iter()
            .filter(|p| !p.contains("..") && !Path::new(p).is_absolute())
            .collect(),
        Err(_) => Vec::new(),
    }
}

fn frame_dir(frame: &Path) -> &Path {
    frame.parent().unwrap_or(Path::new("."))
}

/// Whether `a` and `b` name the same existing directory.
pub fn same_directory(a: &Path, b: &Path) -> bool {
    match (std::fs::canonicalize(a), std::fs::canonicalize(b)) {
        (Ok(a), Ok(b)) => a == b,
        _ => false,
    }
}

/// Writes `dir/system_<step>/` with A, b, x0, x in Matrix Market format and `rows.csv`
/// mapping each scalar row to its particle, so outside tools can check or solve the system.
/// `step` is the step the system belongs to (the current one after a failed solve).
pub fn dump_system<const D: usize>(
    sim: &Simulation<D>,
    out_dir: &Path,
    step: usize,
) -> io::Result<PathBuf> {
    let dir = out_dir.join(format!("system_{step}"));
    dump_system_to(sim, &dir, step, &sim.last_x)?;
    Ok(dir)
}

/// Writes the current system (of step `step`) into `dir`, with `x` as its solution.
pub fn dump_system_to<const D: usize>(
    sim: &Simulation<D>,
    dir: &Path,
    step: usize,
    x: &[f64],
) -> io::Result<()> {
    std::fs::create_dir_all(dir)?;
    let (a, b) = sim.system();
    let n = a.scalar_rows();
    let about = format!(
        "mph step {} t = {:e} s: A U = b for the fluid velocities ({} per particle, rows in rows.csv)",
        step,
        step as f64 * sim.model.dt,
        D
    );
    write_mtx_coordinate(&dir.join("A.mtx"), n, n, &a.scalar_triplets(), &about)?;
    write_mtx_vector(&dir.join("b.mtx"), b, &about)?;
    write_mtx_vector(&dir.join("x0.mtx"), &sim.last_x0, &about)?;
    write_mtx_vector(&dir.join("x.mtx"), x, &about)?;
    super::atomic::write_atomic(&dir.join("rows.csv"), |w| {
        writeln!(
            w,
            "row,particle,component,x,y,z,material,cell_i,cell_j,cell_k"
        )?;
        let cells = sim.row_cells();
        for (r, &pi) in sim.fluid.particle.iter().enumerate() {
            let pi = pi as usize;
            let x = vecd::to3(&sim.particles.x[pi]);
            let mut cell = [0u32; 3];
            cell[..D].copy_from_slice(&cells[r]);
            for c in 0..D {
                writeln!(
                    w,
                    "{},{},{},{:e},{:e},{:e},{},{},{},{}",
                    r * D + c,
                    sim.particles.id[pi],
                    c,
                    x[0],
                    x[1],
                    x[2],
                    sim.particles.material[pi],
                    cell[0],
                    cell[1],
                    cell[2]
                )?;
            }
        }
        Ok(())
    })
}

/// The frame files (`mph export-grid`, `mph render`) `frames/particles_<step>.vtu` of a run directory, by step.
pub fn frame_files(dir: &Path) -> Vec<(usize, PathBuf)> {
    frame_files_ending(dir, "vtu")
}

/// The files `frames/particles_<step>.<ext>` of a run directory, by step (`pvtu`: the
/// frames of a run on MPI ranks).
pub fn frame_files_ending(dir: &Path, ext: &str) -> Vec<(usize, PathBuf)> {
    let suffix = format!(".{ext}");
    let mut out = Vec::new();
    if let Ok(entries) = std::fs::read_dir(dir.join("frames")) {
        for e in entries.flatten() {
            let name = e.file_name().to_string_lossy().into_owned();
            if let Some(step) = name
                .strip_prefix("particles_")
                .and_then(|s| s.strip_suffix(suffix.as_str()))
                .and_then(|s| s.parse::<usize>().ok())
            {
                out.push((step, e.path()));
            }
        }
    }
    out.sort();
    out
}
