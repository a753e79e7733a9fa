//! `mpirun -np N mph-io-check --out DIR [--steps K] [--block-ids B] CASE[,KEY=VALUE...]`
//! and `mpirun -np N mph-io-check --out DIR [--block-ids B] --rewrite CHECKPOINT`: the
//! frames and checkpoints of a distributed run written on N ranks (built with `--features
//! mpi`; run by `tests/mpi/mpi_io.rs`; docs/parallel.md "Output and checkpoints").
//!
//! Write mode: every rank runs the case on its own (the one-process state), for steps 0..=K
//! keeps the particles it owns under the decomposition of that step and writes them as its
//! piece of the frame (`DIR/dist/frames/…`, `.pvtu` and `.pvd` by rank 0), then the
//! checkpoint of step K from its owned particles (`DIR/dist/checkpoint_<K>.mphckpt`,
//! gathered on rank 0 in rounds of B ids). Rank 0 also writes the one-process references:
//! the frames of `io::run_output::Frames` and the storage-order checkpoint in
//! `DIR/reference/`, and the whole state in id order (`DIR/dist/expected.mphckpt`, which the
//! distributed checkpoint must equal byte for byte). The test compares the files.
//!
//! Rewrite mode (a restart on another rank count): every rank reads the checkpoint,
//! restores the simulation from it, keeps the particles it owns under this rank count's
//! decomposition and writes the checkpoint again (`DIR/rewritten.mphckpt`), which must be
//! the same bytes.
//!
//! Exits 0 when everything was written, 1 when a write failed, 2 on bad input on any rank
//! (the ranks agree on the status first, and the messages name the rank).

use mph::case::{load_case, parse_case, Case};
use mph::checkpoint::{self, Checkpoint, RunState};
use mph::guards::Guards;
use mph::io::run_output::Frames;
use mph::parallel::checkpoint_dist::{encode_in_id_order, write_distributed, DEFAULT_BLOCK_IDS};
use mph::parallel::output::{write_frame, PieceFrames};
use mph::parallel::{Decomposition, WorkWeights};
use mph::particles::Particles;
use mph::setup::build_simulation;
use mph::simulation::Simulation;
use mpi::collective::SystemOperation;
use mpi::traits::*;
use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

/// Exit code of bad input (docs/cli.md's convention).
const BAD_INPUT: u8 = 2;

struct Args {
    out: PathBuf,
    steps: usize,
    block_ids: u64,
    rewrite: Option<PathBuf>,
    case: Option<String>,
}

fn parse_args() -> Result<Args, String> {
    let mut a = Args {
        out: PathBuf::new(),
        steps: 2,
        block_ids: DEFAULT_BLOCK_IDS,
        rewrite: None,
        case: None,
    };
    let mut out = None;
    let mut it = std::env::args().skip(1);
    while let Some(arg) = it.next() {
        let mut value = |what: &str| it.next().ok_or(format!("{arg} needs {what}"));
        match arg.as_str() {
            "--out" => out = Some(PathBuf::from(value("a directory")?)),
            "--steps" => {
                a.steps = value("a number")?
                    .parse()
                    .map_err(|_| "--steps needs a number")?
            }
            "--block-ids" => {
                a.block_ids = value("a number")?
                    .parse()
                    .ok()
                    .filter(|&b| b > 0)
                    .ok_or("--block-ids needs a positive number")?
            }
            "--rewrite" => a.rewrite = Some(PathBuf::from(value("a checkpoint")?)),
            _ if a.case.is_none() => a.case = Some(arg),
            _ => return Err(format!("unexpected argument {arg}")),
        }
    }
    a.out = out.ok_or("--out DIR is required")?;
    if a.case.is_some() == a.rewrite.is_some() {
        return Err("give either a case or --rewrite CHECKPOINT".into());
    }
    Ok(a)
}

fn main() -> ExitCode {
    let Some(universe) = mpi::initialize() else {
        eprintln!("mph-io-check: MPI could not be initialised");
        return ExitCode::from(BAD_INPUT);
    };
    let world = universe.world();
    let rank = world.rank();
    let args = parse_args();
    if let Err(u) = &args {
        eprintln!(
            "mph-io-check: rank {rank}: {u}\nusage: mpirun -np N mph-io-check --out DIR \
             [--steps K] [--block-ids B] (CASE[,KEY=VALUE...] | --rewrite CHECKPOINT)"
        );
    }
    if !agree(&world, args.is_err(), "its arguments") {
        return ExitCode::from(BAD_INPUT);
    }
    let args = args.expect("agreed");
    let result = match (&args.case, &args.rewrite) {
        (Some(spec), _) => {
            let mut parts = spec.split(',');
            let path = parts.next().unwrap_or_default().to_string();
            let overrides: Vec<String> = parts.map(str::to_string).collect();
            let loaded = load_case(Path::new(&path), &overrides).map_err(|e| e.to_string());
            input(&world, loaded, &format!("the case {path}")).and_then(|case| {
                match case.dimension {
                    2 => write_run::<2>(&world, &case, &path, &args),
                    _ => write_run::<3>(&world, &case, &path, &args),
                }
            })
        }
        (None, Some(ckpt)) => {
            let dim = checkpoint::read_dimension(ckpt).map_err(|e| e.to_string());
            input(&world, dim, "the checkpoint").and_then(|dim| match dim {
                2 => rewrite::<2>(&world, ckpt, &args),
                _ => rewrite::<3>(&world, ckpt, &args),
            })
        }
        (None, None) => unreachable!("parse_args requires one"),
    };
    let failed = match result {
        Ok(()) => 0u64,
        Err(Stop::Input) => return ExitCode::from(BAD_INPUT),
        Err(Stop::Failed(e)) => {
            eprintln!("mph-io-check: {e}");
            1
        }
    };
    let mut total = 0u64;
    world.all_reduce_into(&failed, &mut total, SystemOperation::sum());
    if total == 0 {
        ExitCode::SUCCESS
    } else {
        ExitCode::from(1)
    }
}

enum Stop {
    /// Bad input somewhere: every rank has agreed to stop.
    Input,
    /// A write failed (every rank knows: the writers agree on their outcome).
    Failed(String),
}

/// Every rank learns whether some rank failed before anything else is exchanged.
fn agree(world: &impl Communicator, failed: bool, what: &str) -> bool {
    mph::parallel::status::agree(world, failed, "mph-io-check", what)
}

/// `value`, once every rank has it; bad input anywhere stops all of them.
fn input<T>(world: &impl Communicator, value: Result<T, String>, what: &str) -> Result<T, Stop> {
    if let Err(e) = &value {
        mph::parallel::status::report_line(&format!("mph-io-check: rank {}: {e}", world.rank()));
    }
    if !agree(world, value.is_err(), what) {
        return Err(Stop::Input);
    }
    value.map_err(|_| Stop::Input)
}

/// The particles of `p` at `indices`, every array (this rank's part of the state).
fn subset<const D: usize>(p: &Particles<D>, indices: &[usize]) -> Particles<D> {
    let mut s = Particles::<D>::default();
    for &i in indices {
        s.push(p.x[i], p.u[i], p.kind[i], p.material[i], p.motion[i]);
        *s.id.last_mut().expect("pushed") = p.id[i];
        *s.u_prev.last_mut().expect("pushed") = p.u_prev[i];
        *s.u_prev2.last_mut().expect("pushed") = p.u_prev2[i];
        *s.unwrap.last_mut().expect("pushed") = p.unwrap[i];
        *s.strain.last_mut().expect("pushed") = p.strain[i];
        *s.pressure.last_mut().expect("pushed") = p.pressure[i];
    }
    if !p.viscosity.is_empty() {
        s.viscosity = indices.iter().map(|&i| p.viscosity[i]).collect();
        s.strain_rate = indices.iter().map(|&i| p.strain_rate[i]).collect();
        s.yield_stress = indices.iter().map(|&i| p.yield_stress[i]).collect();
    }
    s
}

/// The indices of the particles this rank owns under the decomposition of `sim`'s cells.
fn owned_indices<const D: usize>(
    world: &impl Communicator,
    sim: &Simulation<D>,
) -> Result<Vec<usize>, Stop> {
    let (rank, size) = (world.rank() as usize, world.size() as usize);
    let p = &sim.particles;
    let dec = Decomposition::new(&sim.grid, &p.kind, WorkWeights::default(), size)
        .map_err(|e| Stop::Failed(format!("rank {rank}: {e}")))?;
    Ok((0..p.len())
        .filter(|&i| dec.owner_of_particle(&sim.grid, i) == rank)
        .collect())
}

fn write_run<const D: usize>(
    world: &impl Communicator,
    case: &Case,
    path: &str,
    args: &Args,
) -> Result<(), Stop> {
    let (rank, size) = (world.rank() as usize, world.size() as usize);
    let built = build_simulation::<D>(case, path).map_err(|e| e.to_string());
    let mut sim = input(world, built, &format!("the case {path}"))?;
    let failed = |e: String| Stop::Failed(format!("rank {rank}: {e}"));
    let dist = args.out.join("dist");
    let reference = args.out.join("reference");
    let mut pieces = PieceFrames::new(&dist, rank, size).map_err(|e| failed(e.to_string()))?;
    let mut frames = if rank == 0 {
        Some(Frames::new(&reference).map_err(|e| failed(e.to_string()))?)
    } else {
        None
    };
    let mut run = RunState {
        initial_energy: sim.energies().mechanical(),
        total_iterations: 0,
        unconverged_steps: 0,
        next_frame: 0.0,
        frames: Vec::new(),
        guard_box: Guards::new(case, &sim, None).bounds,
    };
    let mut owned = Vec::new();
    // Wall time of the distributed writes (frames, checkpoint), for docs/parallel.md.
    let mut frame_seconds = 0.0;
    // The same on one process (rank 0): frames, storage-order checkpoint.
    let mut one_seconds = (0.0, 0.0);
    for s in 0..=args.steps {
        if s > 0 {
            let report = sim.step().map_err(|e| failed(format!("step: {e:?}")))?;
            run.total_iterations += report.solve.iterations;
        }
        owned = owned_indices(world, &sim)?;
        let mine = subset(&sim.particles, &owned);
        let t = Instant::now();
        write_frame(world, &mut pieces, sim.step, sim.time(), &mine).map_err(Stop::Failed)?;
        frame_seconds += t.elapsed().as_secs_f64();
        if let Some(f) = frames.as_mut() {
            let t = Instant::now();
            f.write(&sim).map_err(|e| failed(e.to_string()))?;
            one_seconds.0 += t.elapsed().as_secs_f64();
        }
    }
    run.next_frame = sim.time() + case.output_interval;
    run.frames = pieces.list().to_vec();
    let case_toml = case.to_toml_string();
    let whole = Checkpoint::of(&sim, &case_toml, &run);
    let name = format!("checkpoint_{:06}.mphckpt", sim.step);
    let mine = Checkpoint {
        particles: subset(&sim.particles, &owned),
        ..whole.clone()
    };
    let t = Instant::now();
    write_distributed(world, &dist.join(&name), &mine, args.block_ids).map_err(Stop::Failed)?;
    let checkpoint_seconds = t.elapsed().as_secs_f64();
    if let Some(f) = &frames {
        let expected = encode_in_id_order(&whole);
        std::fs::write(dist.join("expected.mphckpt"), expected)
            .map_err(|e| failed(e.to_string()))?;
        let one = RunState {
            frames: f.list().to_vec(),
            ..run.clone()
        };
        let t = Instant::now();
        checkpoint::write(
            &reference.join(&name),
            &Checkpoint::of(&sim, &case_toml, &one),
        )
        .map_err(|e| failed(e.to_string()))?;
        one_seconds.1 = t.elapsed().as_secs_f64();
        println!(
            "one process: frames {:.3} s; checkpoint {:.3} s",
            one_seconds.0, one_seconds.1
        );
    }
    println!(
        "rank {rank} of {size}: owned {} of {} particles; frames {} ({frame_seconds:.3} s); \
         checkpoint {} ({checkpoint_seconds:.3} s)",
        owned.len(),
        sim.particles.len(),
        pieces.list().len(),
        dist.join(&name).display()
    );
    Ok(())
}

fn rewrite<const D: usize>(
    world: &impl Communicator,
    path: &Path,
    args: &Args,
) -> Result<(), Stop> {
    let (rank, size) = (world.rank() as usize, world.size() as usize);
    let file = path.display().to_string();
    let read = checkpoint::read::<D>(path).map_err(|e| e.to_string());
    let ckpt = input(world, read, "the checkpoint")?;
    let case = parse_case(&ckpt.case_toml, &file, &[]).map_err(|e| e.to_string());
    let case = input(world, case, "the checkpoint's case")?;
    // The restored simulation gives the cells the decomposition is made of; the records
    // written are the checkpoint's own (a restore recomputes strain and pressure).
    let sim = ckpt
        .clone()
        .restore(&case, &file)
        .map_err(|e| e.to_string());
    let sim = input(world, sim, "the checkpoint's state")?;
    let index_of_id: HashMap<u32, usize> = (0..ckpt.particles.len())
        .map(|i| (ckpt.particles.id[i], i))
        .collect();
    let owned: Vec<usize> = owned_indices(world, &sim)?
        .iter()
        .map(|&i| index_of_id[&sim.particles.id[i]])
        .collect();
    let mine = Checkpoint {
        particles: subset(&ckpt.particles, &owned),
        ..ckpt.clone()
    };
    std::fs::create_dir_all(&args.out)
        .map_err(|e| Stop::Failed(format!("rank {rank}: {}: {e}", args.out.display())))?;
    let out = args.out.join("rewritten.mphckpt");
    write_distributed(world, &out, &mine, args.block_ids).map_err(Stop::Failed)?;
    println!(
        "rank {rank} of {size}: owned {} of {} particles; checkpoint {}",
        owned.len(),
        ckpt.particles.len(),
        out.display()
    );
    Ok(())
}
