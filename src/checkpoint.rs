//! Checkpoints: the complete state of a run in one versioned binary file, so that
//! `mph run --restart FILE` continues exactly where the run was (bit for bit).
//!
//! What is stored is everything that carries over from one step to the next and is not a
//! pure function of it: the resolved case (materials, radii, solver, guards), the step count,
//! the cumulative dissipation, the solver fallback count, the rigid-wall motions (their
//! centres move), every per-particle array in its *current storage order* (the bucket sort
//! is stable, so the order feeds into the next sort and thus into the floating-point sums),
//! and the bookkeeping of the run loop (initial energy, iterations, frames, guard box).
//! Derived data — cells, neighbour lists, the fluid numbering, strain and pressure of the
//! current positions — is rebuilt on load by [`Simulation::new`], which computes it from the
//! same inputs with the same code, hence the same bits. Nothing of the linear solver carries
//! over: the run forces a multigrid rebuild after every checkpoint (a restart starts without
//! a hierarchy, so the uninterrupted run must rebuild at the same step to stay bit-identical),
//! and the initial guess is formed from the particle velocities kept here.
//!
//! Layout (all integers and floats little-endian):
//! `"MPHCKPT\0"`, format version (u32), dimension (u32), the fields in the order of
//! [`encode`], then the CRC-32 (IEEE, as in zlib and PNG; u32) of every byte before it.
//! Version 2 files, identical but for an FNV-1a 64-bit checksum (u64) at the end, are
//! still read.

use crate::case::Case;
use crate::error::{InputError, MphError};
use crate::io::atomic::write_atomic;
use crate::particles::{Kind, Particles, WallMotion};
use crate::setup::{build_parts, SetupParts};
use crate::simulation::Simulation;
use crate::vecd::Vector;
use std::io::Write;
use std::path::Path;

/// First bytes of every checkpoint.
pub const MAGIC: &[u8; 8] = b"MPHCKPT\0";
/// Bumped whenever the layout changes; versions other than this and
/// [`FNV_FORMAT_VERSION`] are refused with a clear message.
pub const FORMAT_VERSION: u32 = 3;
/// The previous version: the same fields, sealed with FNV-1a 64 instead of CRC-32.
pub const FNV_FORMAT_VERSION: u32 = 2;

/// The run loop's bookkeeping that a restart needs to write the same outputs.
#[derive(Debug, Clone, PartialEq)]
pub struct RunState<const D: usize> {
    /// Mechanical energy at t = 0 (for `energy_budget_residual`).
    pub initial_energy: f64,
    /// Solver iterations summed over the completed steps.
    pub total_iterations: usize,
    /// Steps whose solve did not converge (`on_solver_failure = "continue"`).
    pub unconverged_steps: usize,
    /// Simulated time of the next frame (s).
    pub next_frame: f64,
    /// Frames written so far: (time, path relative to the output directory).
    pub frames: Vec<(f64, String)>,
    /// The box particles must stay in (see `guards`).
    pub guard_box: (Vector<D>, Vector<D>),
}

/// Everything in a checkpoint.
#[derive(Debug, Clone)]
pub struct Checkpoint<const D: usize> {
    /// The resolved case, as in `case.toml`.
    pub case_toml: String,
    pub step: usize,
    pub dissipated_total: f64,
    pub solver_fallbacks: usize,
    pub walls: Vec<WallMotion<D>>,
    pub particles: Particles<D>,
    pub run: RunState<D>,
}

impl<const D: usize> Checkpoint<D> {
    /// The checkpoint of a simulation's current state.
    pub fn of(sim: &Simulation<D>, case_toml: &str, run: &RunState<D>) -> Self {
        Self {
            case_toml: case_toml.to_string(),
            step: sim.step,
            dissipated_total: sim.dissipated_total,
            solver_fallbacks: sim.solver.fallbacks,
            walls: sim.walls.clone(),
            particles: sim.particles.clone(),
            run: run.clone(),
        }
    }

    /// Rebuilds the simulation: the model, domain and solver from `case` (the stored case,
    /// possibly with restart overrides), the state from the stored arrays, derived data
    /// recomputed. `file` names the checkpoint in errors.
    pub fn restore(self, case: &Case, file: &str) -> Result<Simulation<D>, MphError> {
        let (step, dissipated_total) = (self.step, self.dissipated_total);
        let parts = self.restore_parts(case, file)?;
        let mut sim = Simulation::new(
            parts.model,
            parts.particles,
            parts.walls,
            parts.domain,
            parts.solver,
            parts.initial_guess,
        )?;
        sim.step = step;
        sim.dissipated_total = dissipated_total;
        Ok(sim)
    }

    /// The saved particles and walls with the case's model, domain and solver, before any
    /// neighbour search ([`Self::restore`] builds the lists; a distributed restart keeps a
    /// rank's share first, `run::dist_setup`). The step and dissipated energy stay in `self`'s
    /// fields, read before the call.
    pub fn restore_parts(self, case: &Case, file: &str) -> Result<SetupParts<D>, MphError> {
        // The case's own particles are generated and dropped: only its model, domain and
        // solver are used (the checkpoint's particles replace them).
        let SetupParts {
            model,
            domain,
            mut solver,
            initial_guess,
            ..
        } = build_parts::<D>(case, file)?;
        // The checksum guards against damage, not against a file pieced together from two
        // runs: indices into the case's tables must be valid before anything uses them.
        let n_materials = model.materials.len();
        if let Some(i) = (0..self.particles.len())
            .find(|&i| usize::from(self.particles.material[i]) >= n_materials)
        {
            return Err(InputError::new(
                file,
                None,
                format!(
                    "corrupt checkpoint: particle {i} has material {} but the case has {n_materials}",
                    self.particles.material[i]
                ),
            )
            .into());
        }
        solver.fallbacks = self.solver_fallbacks;
        Ok(SetupParts {
            model,
            particles: self.particles,
            walls: self.walls,
            domain,
            solver,
            initial_guess,
        })
    }
}

/// CRC-32 of the bytes before the trailer (format version 3): detects truncated or
/// corrupted files (not an adversary).
pub fn crc32(bytes: &[u8]) -> u32 {
    crc32fast::hash(bytes)
}

/// FNV-1a, 64 bit: the checksum of format version 2, kept to read those files.
pub fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= u64::from(b);
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    h
}

/// Writes `ckpt` to `path` atomically (a killed run leaves the previous file or none).
pub fn write<const D: usize>(path: &Path, ckpt: &Checkpoint<D>) -> std::io::Result<()> {
    let bytes = encode(ckpt);
    write_atomic(path, |w| w.write_all(&bytes))
}

/// The file's bytes, checksum included.
pub fn encode<const D: usize>(c: &Checkpoint<D>) -> Vec<u8> {
    let p = &c.particles;
    let mut bytes = encode_head(c, p.len());
    bytes.reserve(p.len() * particle_record_bytes(D) + 4);
    for i in 0..p.len() {
        encode_particle(&mut bytes, p, i);
    }
    let sum = crc32(&bytes);
    bytes.extend_from_slice(&sum.to_le_bytes());
    bytes
}

/// Bytes of one particle's record in a checkpoint of dimension `d` (every record has this
/// size, so a writer can place and sort records without decoding them).
pub const fn particle_record_bytes(d: usize) -> usize {
    8 * 5 * d + 8 + 8 + 4 + 2 + 2 + 1
}

/// Where the particle's id (u32) starts within its record: after the five vectors, strain
/// and pressure.
pub const fn record_id_offset(d: usize) -> usize {
    8 * 5 * d + 16
}

/// Everything of the file before the particle records, ending with their count `n` (which
/// need not be `c.particles.len()`: a distributed writer holds only its own particles).
/// [`encode`] is this, the `n` records of [`encode_particle`], then the CRC-32 of it all.
pub fn encode_head<const D: usize>(c: &Checkpoint<D>, n: usize) -> Vec<u8> {
    let mut e = Encoder(Vec::new());
    e.0.extend_from_slice(MAGIC);
    e.u32(FORMAT_VERSION);
    e.u32(D as u32);
    e.str(&c.case_toml);
    e.u64(c.step as u64);
    e.f64(c.dissipated_total);
    e.u64(c.solver_fallbacks as u64);
    let r = &c.run;
    e.f64(r.initial_energy);
    e.u64(r.total_iterations as u64);
    e.u64(r.unconverged_steps as u64);
    e.f64(r.next_frame);
    e.u64(r.frames.len() as u64);
    for (t, name) in &r.frames {
        e.f64(*t);
        e.str(name);
    }
    e.vector(&r.guard_box.0);
    e.vector(&r.guard_box.1);
    e.u64(c.walls.len() as u64);
    for w in &c.walls {
        e.vector(&w.velocity);
        e.vector(&w.omega);
        e.vector(&w.center);
    }
    e.u64(n as u64);
    e.0
}

/// Appends the record of particle `i` of `p` ([`particle_record_bytes`] bytes).
pub fn encode_particle<const D: usize>(out: &mut Vec<u8>, p: &Particles<D>, i: usize) {
    let mut e = Encoder(std::mem::take(out));
    e.vector(&p.x[i]);
    e.vector(&p.u[i]);
    e.vector(&p.u_prev[i]);
    e.vector(&p.u_prev2[i]);
    e.vector(&p.unwrap[i]);
    e.f64(p.strain[i]);
    e.f64(p.pressure[i]);
    e.u32(p.id[i]);
    e.u16(p.material[i]);
    e.u16(p.motion[i]);
    // The on-disk kind code, the inverse of the decoder's match.
    e.0.push(match p.kind[i] {
        Kind::Fluid => 0,
        Kind::Wall => 1,
    });
    *out = e.0;
}

/// The dimension stored in a checkpoint, after checking magic, version and checksum.
pub fn read_dimension(path: &Path) -> Result<usize, InputError> {
    let (bytes, _) = read_verified(path)?;
    Ok(u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize)
}

/// Reads and verifies a checkpoint of dimension D.
pub fn read<const D: usize>(path: &Path) -> Result<Checkpoint<D>, InputError> {
    let (bytes, body_end) = read_verified(path)?;
    let file = path.display().to_string();
    let dim = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]) as usize;
    if dim != D {
        return Err(InputError::new(
            &file,
            None,
            format!("checkpoint of a {dim}D run, read as {D}D"),
        ));
    }
    decode(&bytes[16..body_end]).map_err(|m| {
        InputError::new(
            &file,
            None,
            format!("corrupt checkpoint (checksum matches, content does not): {m}"),
        )
    })
}

/// The whole file, with magic, version, dimension and checksum verified, and where the
/// checksum starts (the fields are `bytes[16..body_end]`).
fn read_verified(path: &Path) -> Result<(Vec<u8>, usize), InputError> {
    let file = path.display().to_string();
    let fail = |m: String| InputError::new(&file, None, m);
    let bytes =
        std::fs::read(path).map_err(|e| fail(format!("cannot read the checkpoint: {e}")))?;
    if bytes.len() < 24 || &bytes[..8] != MAGIC {
        return Err(fail(
            "not an mph checkpoint (it does not start with MPHCKPT)".to_string(),
        ));
    }
    let version = u32::from_le_bytes([bytes[8], bytes[9], bytes[10], bytes[11]]);
    let trailer = match version {
        FORMAT_VERSION => 4,
        FNV_FORMAT_VERSION => 8,
        _ => {
            return Err(fail(format!(
                "checkpoint format version {version}, but this mph reads versions \
                 {FNV_FORMAT_VERSION} and {FORMAT_VERSION}; restart it with the mph that wrote it"
            )))
        }
    };
    let body_end = bytes.len() - trailer;
    let (body, sum) = bytes.split_at(body_end);
    let intact = if version == FORMAT_VERSION {
        sum.try_into().ok().map(u32::from_le_bytes) == Some(crc32(body))
    } else {
        sum.try_into().ok().map(u64::from_le_bytes) == Some(fnv1a(body))
    };
    if !intact {
        return Err(fail(
            "corrupt checkpoint: checksum mismatch (truncated or damaged file)".to_string(),
        ));
    }
    let dim = u32::from_le_bytes([bytes[12], bytes[13], bytes[14], bytes[15]]);
    if dim != 2 && dim != 3 {
        return Err(fail(format!("checkpoint of dimension {dim}")));
    }
    Ok((bytes, body_end))
}

fn decode<const D: usize>(bytes: &[u8]) -> Result<Checkpoint<D>, String> {
    let mut d = Decoder { bytes, pos: 0 };
    let case_toml = d.str()?;
    let step = d.usize()?;
    let dissipated_total = d.f64()?;
    let solver_fallbacks = d.usize()?;
    let initial_energy = d.f64()?;
    let total_iterations = d.usize()?;
    let unconverged_steps = d.usize()?;
    let next_frame = d.f64()?;
    let n_frames = d.count(16)?;
    let mut frames = Vec::with_capacity(n_frames);
    for _ in 0..n_frames {
        let t = d.f64()?;
        frames.push((t, d.str()?));
    }
    let guard_box = (d.vector()?, d.vector()?);
    let n_walls = d.count(8 * (2 * D + 3))?;
    let mut walls = Vec::with_capacity(n_walls);
    for _ in 0..n_walls {
        walls.push(WallMotion {
            velocity: d.vector()?,
            omega: d.vector()?,
            center: d.vector()?,
        });
    }
    let n = d.count(particle_record_bytes(D))?;
    let mut p = Particles::<D>::default();
    for _ in 0..n {
        p.x.push(d.vector()?);
        p.u.push(d.vector()?);
        p.u_prev.push(d.vector()?);
        p.u_prev2.push(d.vector()?);
        p.unwrap.push(d.vector()?);
        p.strain.push(d.f64()?);
        p.pressure.push(d.f64()?);
        p.id.push(d.u32()?);
        p.material.push(d.u16()?);
        p.motion.push(d.u16()?);
        p.kind.push(match d.u8()? {
            0 => Kind::Fluid,
            1 => Kind::Wall,
            k => return Err(format!("particle kind {k}")),
        });
    }
    if d.pos != bytes.len() {
        return Err(format!("{} unread bytes at the end", bytes.len() - d.pos));
    }
    let max_motion = walls.len();
    if let Some(i) = (0..n).find(|&i| {
        let m = p.motion[i];
        m != crate::particles::NO_MOTION && usize::from(m) >= max_motion
    }) {
        return Err(format!(
            "particle {i} refers to wall motion {}",
            p.motion[i]
        ));
    }
    Ok(Checkpoint {
        case_toml,
        step,
        dissipated_total,
        solver_fallbacks,
        walls,
        particles: p,
        run: RunState {
            initial_energy,
            total_iterations,
            unconverged_steps,
            next_frame,
            frames,
            guard_box,
        },
    })
}

struct Encoder(Vec<u8>);

impl Encoder {
    fn u16(&mut self, v: u16) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u32(&mut self, v: u32) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn u64(&mut self, v: u64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn f64(&mut self, v: f64) {
        self.0.extend_from_slice(&v.to_le_bytes());
    }
    fn vector<const N: usize>(&mut self, v: &[f64; N]) {
        for &c in v {
            self.f64(c);
        }
    }
    fn str(&mut self, s: &str) {
        self.u64(s.len() as u64);
        self.0.extend_from_slice(s.as_bytes());
    }
}

/// Reads fields back; every read is bounds-checked, so a damaged file is an error, not a panic.
struct Decoder<'a> {
    bytes: &'a [u8],
    pos: usize,
}

impl Decoder<'_> {
    fn take<const N: usize>(&mut self) -> Result<[u8; N], String> {
        let end = self.pos.checked_add(N).filter(|&e| e <= self.bytes.len());
        let end = end.ok_or_else(|| format!("file ends early at byte {}", self.pos))?;
        let mut out = [0u8; N];
        out.copy_from_slice(&self.bytes[self.pos..end]);
        self.pos = end;
        Ok(out)
    }
    fn u8(&mut self) -> Result<u8, String> {
        Ok(self.take::<1>()?[0])
    }
    fn u16(&mut self) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.take()?))
    }
    fn u32(&mut self) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.take()?))
    }
    fn u64(&mut self) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.take()?))
    }
    fn usize(&mut self) -> Result<usize, String> {
        usize::try_from(self.u64()?).map_err(|e| e.to_string())
    }
    fn f64(&mut self) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.take()?))
    }
    fn vector<const N: usize>(&mut self) -> Result<[f64; N], String> {
        let mut v = [0.0; N];
        for c in &mut v {
            *c = self.f64()?;
        }
        Ok(v)
    }
    /// A count of items of at least `item_bytes` each, refused if the rest of the file is
    /// too short to hold them (so a damaged count cannot trigger a huge allocation).
    fn count(&mut self, item_bytes: usize) -> Result<usize, String> {
        let n = self.usize()?;
        let left = self.bytes.len() - self.pos;
        if n.checked_mul(item_bytes).is_none_or(|b| b > left) {
            return Err(format!("count {n} at byte {} exceeds the file", self.pos));
        }
        Ok(n)
    }
    fn str(&mut self) -> Result<String, String> {
        let n = self.count(1)?;
        let s = std::str::from_utf8(&self.bytes[self.pos..self.pos + n])
            .map_err(|e| e.to_string())?
            .to_string();
        self.pos += n;
        Ok(s)
    }
}
