//! Whether this process was started by an MPI launcher, read from the launcher's
//! environment (docs/parallel.md "Launching `mph run` under MPI"). With the feature `mpi`,
//! `mph run` started by `mpirun` (any number of ranks, one included) runs the case on the
//! ranks; without it, a start as several ranks is refused, since N copies would each run the
//! whole case into the same output directory. Read from the environment rather than from
//! MPI, so that the default build (no MPI library) can tell too, and no MPI is initialised
//! for a plain one-process `mph run`.

/// The variables the common launchers set to the number of ranks: Open MPI's `mpirun`, the
/// PMI launchers (MPICH/Hydra, Intel MPI, Slurm's `srun --mpi=pmi2`) and PMIx ones.
const SIZE_VARIABLES: [&str; 3] = ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_SIZE"];

/// The number of ranks the launcher started, if it says so and it is more than one:
/// (variable, value).
pub fn multi_rank_launch() -> Option<(&'static str, usize)> {
    multi_rank_launch_in(|k| std::env::var(k).ok())
}

/// [`multi_rank_launch`] over any environment (for the tests).
pub fn multi_rank_launch_in(var: impl Fn(&str) -> Option<String>) -> Option<(&'static str, usize)> {
    launch_in(var).filter(|&(_, n)| n > 1)
}

/// The number of ranks if a launcher started this process, one rank included:
/// (variable, value). `mpirun -np 1 mph run` is then a distributed run on one rank (the
/// exact-sum solver, the pieces and `.pvtu` files), the reference of the same run on N.
pub fn mpi_launch() -> Option<(&'static str, usize)> {
    launch_in(|k| std::env::var(k).ok())
}

pub fn launch_in(var: impl Fn(&str) -> Option<String>) -> Option<(&'static str, usize)> {
    SIZE_VARIABLES.iter().find_map(|&k| {
        let n: usize = var(k)?.trim().parse().ok()?;
        (n >= 1).then_some((k, n))
    })
}

/// The message `mph run` of a build without the feature `mpi` gives when started as
/// several ranks.
pub fn refusal(variable: &str, ranks: usize) -> String {
    format!(
        "started as one of {ranks} MPI ranks ({variable} = {ranks}), but this mph was built \
         without MPI: build it with `cargo build --release --features mpi` to run a case on \
         several ranks, or run one process (use --threads for the cores of one machine); \
         `mph partition CASE --ranks {ranks}` shows how the case would be decomposed \
         (docs/parallel.md)"
    )
}

/// The warning of a rank that runs more threads than the cores it may run on, if it does:
/// `threads` the rank's pool, `cores` the CPUs its affinity mask allows
/// (`std::thread::available_parallelism`, which reads the mask on Linux), `ranks` how many
/// ranks are in that case. Why: launchers bind ranks to cores — Open MPI binds each rank to
/// one core when it starts at most two — so `mpirun -np 1 mph --threads 2` runs both
/// threads on one core, at about half the speed the threads promise (measured in
/// docs/parallel.md "Cost on the ranks"), and nothing else says so.
pub fn binding_warning(rank: i32, threads: usize, cores: usize, ranks: usize) -> Option<String> {
    (threads > cores).then(|| {
        let others = match ranks {
            0 | 1 => String::new(),
            n => format!(" (and {} more ranks)", n - 1),
        };
        format!(
            "warning: rank {rank}{others} runs {threads} threads but may run on {cores} \
             core{s} only (the launcher bound it): its threads share {cores} core{s}; give \
             each rank as many cores as threads (Open MPI: `mpirun --bind-to none`, or \
             `--map-by slot:PE={threads}` to bind each rank to {threads} cores) or run \
             --threads {cores}",
            s = if cores == 1 { "" } else { "s" }
        )
    })
}
