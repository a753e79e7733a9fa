//! `mph bench`: the cost of a whole run per fluid particle and time step, by phase, for a
//! case at several spacings and thread counts, next to the memory bandwidth the solve is
//! bound by (the fine-matrix product against a stream copy measured in the same process).

use crate::case::{load_case, Case};
use crate::error::{InputError, MphError};
use crate::linalg::sym_csr::SymmetricBlockCsr;
use crate::memory::MemoryUse;
use crate::setup::build_simulation;
use crate::simulation::{PhaseTimes, Simulation};
use crate::sysinfo::{cpu_seconds, peak_rss_mb, reset_peak_rss};
use std::path::PathBuf;
use std::time::Instant;

#[derive(Debug, Clone, Default)]
pub struct BenchOptions {
    pub case_path: PathBuf,
    pub overrides: Vec<String>,
    /// Spacings to run (empty: the case's own); Δt/l is kept as in the case.
    pub spacings: Vec<f64>,
    pub threads: Vec<usize>,
    /// Simulated end time (default: the case's).
    pub end_time: Option<f64>,
    pub out_dir: Option<PathBuf>,
    pub quiet: bool,
}

/// One (spacing, threads) run.
#[derive(Debug, Clone, Default)]
pub struct BenchRow {
    pub dimension: usize,
    pub spacing: f64,
    pub threads: usize,
    pub n_fluid: usize,
    pub steps: usize,
    pub mean_iterations: f64,
    /// Mean µs per fluid particle per step, by phase.
    pub per_particle: PhaseTimes,
    /// Whole step (phases + diagnostics), mean and median over the steps (µs/particle).
    pub step_mean: f64,
    pub step_median: f64,
    /// CPU time of all threads over the run (µs per particle per step): on a shared machine
    /// the wall clock includes time other processes held the cores; this does not.
    pub cpu: f64,
    /// Solve and setup time per step in units of one fine-matrix product.
    pub solve_spmvs: f64,
    pub setup_spmvs: f64,
    /// Effective bandwidth of the fine product (upper-triangle storage) and of a stream copy.
    pub spmv_gbs: f64,
    pub copy_gbs: f64,
    /// A copy of as many bytes as the matrix (cache-resident when the matrix is).
    pub copy_same_gbs: f64,
    pub peak_rss_mb: f64,
    /// What the run's data structures held at its end, by component (bytes, whole run).
    pub memory: MemoryUse,
    /// The pre-flight estimate of the same run (bytes), to compare with the peak.
    pub estimated_bytes: f64,
}

pub const BENCH_HEADER: &str = "dimension,spacing,threads,n_fluid,steps,mean_iterations,\
neighbors_us,strain_us,assembly_us,setup_us,solve_us,post_us,step_mean_us,step_median_us,cpu_us,\
solve_spmv_equivalents,setup_spmv_equivalents,spmv_gb_s,copy_gb_s,copy_same_size_gb_s,peak_rss_mb,bytes_per_fluid_particle,\
particles_b,neighbours_b,operator_b,hierarchy_b,vectors_b,measured_b,estimated_b";

impl BenchRow {
    pub fn csv_line(&self) -> String {
        let p = &self.per_particle;
        format!(
            "{},{:e},{},{},{},{:.2},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.3},{:.1},{:.1},{:.2},{:.2},{:.2},{:.1},{:.0},{}",
            self.dimension,
            self.spacing,
            self.threads,
            self.n_fluid,
            self.steps,
            self.mean_iterations,
            p.neighbors,
            p.strain,
            p.assembly,
            p.setup,
            p.solve,
            p.post,
            self.step_mean,
            self.step_median,
            self.cpu,
            self.solve_spmvs,
            self.setup_spmvs,
            self.spmv_gbs,
            self.copy_gbs,
            self.copy_same_gbs,
            self.peak_rss_mb,
            self.bytes_per_particle(),
            self.memory_per_particle()
                .iter()
                .map(|b| format!("{b:.0}"))
                .collect::<Vec<_>>()
                .join(",")
        )
    }

    /// Bytes per fluid particle: particles, neighbours, operator, hierarchy, vectors (the
    /// data structures at the end of the run), their sum, and the pre-flight estimate.
    pub fn memory_per_particle(&self) -> [f64; 7] {
        let n = self.n_fluid.max(1) as f64;
        let m = &self.memory;
        [
            m.particles / n,
            m.neighbours / n,
            m.operator / n,
            m.hierarchy / n,
            m.vectors / n,
            m.total() / n,
            self.estimated_bytes / n,
        ]
    }

    /// Peak resident memory of the run per fluid particle (the count is reset before each
    /// run; it includes the process's fixed ~10 MB, which dominates small cases).
    pub fn bytes_per_particle(&self) -> f64 {
        self.peak_rss_mb * 1024.0 * 1024.0 / self.n_fluid.max(1) as f64
    }
}

pub fn run_bench(opts: &BenchOptions) -> Result<Vec<BenchRow>, MphError> {
    let file = opts.case_path.display().to_string();
    let base = load_case(&opts.case_path, &opts.overrides)?;
    let mut spacings = if opts.spacings.is_empty() {
        vec![base.spacing]
    } else {
        opts.spacings.clone()
    };
    if spacings.iter().any(|l| !(l.is_finite() && *l > 0.0)) {
        return Err(InputError::new("--spacings", None, "give positive spacings").into());
    }
    if opts.threads.is_empty() || opts.threads.contains(&0) {
        return Err(InputError::new("--threads-list", None, "give thread counts ≥ 1").into());
    }
    // Coarse to fine.
    spacings.sort_by(|a, b| b.total_cmp(a));
    let dt_per_l = base.time_step / base.spacing;
    let mut rows = Vec::new();
    for &l in &spacings {
        let mut over = opts.overrides.clone();
        over.push(format!("spacing={l:e}"));
        over.push(format!("time_step={:e}", l * dt_per_l));
        over.push("output_interval=0".into());
        if let Some(t) = opts.end_time {
            over.push(format!("end_time={t:e}"));
        }
        let case = load_case(&opts.case_path, &over)?;
        for &threads in &opts.threads {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .map_err(|e| InputError::new("--threads-list", None, e.to_string()))?;
            let row = pool.install(|| match case.dimension {
                2 => bench_one::<2>(&case, &file, threads, opts.quiet),
                _ => bench_one::<3>(&case, &file, threads, opts.quiet),
            })?;
            if !opts.quiet {
                eprintln!("{}", format_row(&row));
            }
            rows.push(row);
            if let Some(dir) = &opts.out_dir {
                write_csv(dir, &rows)?;
            }
        }
    }
    Ok(rows)
}

fn write_csv(dir: &std::path::Path, rows: &[BenchRow]) -> Result<(), MphError> {
    std::fs::create_dir_all(dir).map_err(|e| {
        InputError::new(
            dir.display().to_string(),
            None,
            format!("cannot create: {e}"),
        )
    })?;
    let path = dir.join("bench.csv");
    crate::io::atomic::write_atomic(&path, |w| {
        use std::io::Write;
        writeln!(w, "{BENCH_HEADER}")?;
        for r in rows {
            writeln!(w, "{}", r.csv_line())?;
        }
        Ok(())
    })
    .map_err(|e| {
        MphError::Run(crate::error::RunError::new(format!(
            "writing {}: {e}",
            path.display()
        )))
    })
}

fn bench_one<const D: usize>(
    case: &Case,
    file: &str,
    threads: usize,
    quiet: bool,
) -> Result<BenchRow, MphError> {
    reset_peak_rss();
    let mut sim: Simulation<D> = build_simulation(case, file)?;
    let steps = ((case.end_time / case.time_step).round() as usize).max(1);
    let n_fluid = sim.fluid.rows();
    let mut sum = PhaseTimes::default();
    let mut step_seconds = Vec::with_capacity(steps);
    let mut iterations = 0usize;
    let start = Instant::now();
    let cpu_start = cpu_seconds();
    for _ in 0..steps {
        let t = Instant::now();
        let r = sim.step()?;
        step_seconds.push(t.elapsed().as_secs_f64());
        sum.add(&r.times);
        iterations += r.solve.iterations;
        if !quiet && r.step % 200 == 0 {
            eprintln!(
                "  l = {:e}, {threads} thread(s): step {}/{steps} ({:.0} s)",
                case.spacing,
                r.step,
                start.elapsed().as_secs_f64()
            );
        }
    }
    let cpu = cpu_seconds() - cpu_start;
    // Before the bandwidth probes below allocate their buffers.
    let peak_rss = peak_rss_mb();
    let memory = crate::memory::measure(&sim);
    let estimated_bytes = crate::memory::estimate_for(case, &sim, false).total();
    let us = |s: f64| s * 1e6 / (steps as f64 * n_fluid.max(1) as f64);
    step_seconds.sort_by(f64::total_cmp);
    let median = step_seconds[step_seconds.len() / 2];
    sim.ensure_matrix();
    let (a, _) = sim.system();
    let upper = SymmetricBlockCsr::new(a);
    let spmv_seconds = spmv_time(&upper, a.scalar_rows());
    let bandwidth = |bytes: usize, s: f64| bytes as f64 / s / 1e9;
    Ok(BenchRow {
        dimension: D,
        spacing: case.spacing,
        threads,
        n_fluid,
        steps,
        mean_iterations: iterations as f64 / steps as f64,
        per_particle: PhaseTimes {
            neighbors: us(sum.neighbors),
            strain: us(sum.strain),
            assembly: us(sum.assembly),
            setup: us(sum.setup),
            solve: us(sum.solve),
            post: us(sum.post),
        },
        step_mean: us(step_seconds.iter().sum()),
        step_median: median * 1e6 / n_fluid.max(1) as f64,
        cpu: us(cpu),
        solve_spmvs: sum.solve / steps as f64 / spmv_seconds,
        setup_spmvs: sum.setup / steps as f64 / spmv_seconds,
        spmv_gbs: bandwidth(upper.bytes() + 3 * a.scalar_rows() * 8, spmv_seconds),
        copy_gbs: copy_bandwidth(1 << 25),
        copy_same_gbs: copy_bandwidth(upper.bytes() / 8),
        peak_rss_mb: peak_rss,
        memory,
        estimated_bytes,
    })
}

/// Fastest of repeated fine products (the minimum filters out a shared machine's noise).
fn spmv_time<const D: usize>(a: &SymmetricBlockCsr<D>, n: usize) -> f64 {
    let x: Vec<f64> = (0..n).map(|i| 1.0 + (i % 7) as f64).collect();
    let mut y = vec![0.0; n];
    (0..30)
        .map(|_| {
            let t = Instant::now();
            a.spmv(&x, &mut y);
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min)
}

/// A parallel copy of n doubles (2^25 = 256 MB: far beyond the caches), bytes read +
/// written per second, fastest of 5.
fn copy_bandwidth(n: usize) -> f64 {
    use rayon::prelude::*;
    let n = n.max(1);
    let src = vec![1.0f64; n];
    let mut dst = vec![0.0f64; n];
    let best = (0..5)
        .map(|_| {
            let t = Instant::now();
            dst.par_chunks_mut(1 << 16)
                .zip(src.par_chunks(1 << 16))
                .for_each(|(d, s)| d.copy_from_slice(s));
            t.elapsed().as_secs_f64()
        })
        .fold(f64::INFINITY, f64::min);
    std::hint::black_box(&dst);
    2.0 * 8.0 * n as f64 / best / 1e9
}

pub fn table_header() -> String {
    format!(
        "{:>3} {:>9} {:>3} {:>8} {:>5} {:>6} | {:>7} {:>7} {:>7} {:>7} {:>7} {:>7} | {:>7} {:>7} {:>7} | {:>6} {:>6} | {:>6} {:>6} {:>6} | {:>8}",
        "D", "spacing", "thr", "fluid", "steps", "iters",
        "neigh", "strain", "assem", "setup", "solve", "post", "step", "median", "cpu",
        "solveS", "setupS", "SpMV", "copy", "copyA", "B/part"
    )
}

pub fn format_row(r: &BenchRow) -> String {
    let p = &r.per_particle;
    format!(
        "{:>3} {:>9.3e} {:>3} {:>8} {:>5} {:>6.1} | {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} {:>7.2} | {:>7.2} {:>7.2} {:>7.2} | {:>6.0} {:>6.0} | {:>6.1} {:>6.1} {:>6.1} | {:>8.0}",
        r.dimension, r.spacing, r.threads, r.n_fluid, r.steps, r.mean_iterations,
        p.neighbors, p.strain, p.assembly, p.setup, p.solve, p.post, r.step_mean, r.step_median, r.cpu,
        r.solve_spmvs, r.setup_spmvs, r.spmv_gbs, r.copy_gbs, r.copy_same_gbs, r.bytes_per_particle()
    )
}

pub fn memory_header() -> String {
    format!(
        "{:>3} {:>9} {:>3} {:>8} | {:>9} {:>10} {:>8} {:>9} {:>7} | {:>8} {:>8} {:>8}",
        "D",
        "spacing",
        "thr",
        "fluid",
        "particles",
        "neighbours",
        "operator",
        "hierarchy",
        "vectors",
        "measured",
        "peak",
        "estimate"
    )
}

/// Bytes per fluid particle by component, next to the peak RSS and the pre-flight estimate.
pub fn format_memory_row(r: &BenchRow) -> String {
    let [p, nb, op, h, v, sum, est] = r.memory_per_particle();
    format!(
        "{:>3} {:>9.3e} {:>3} {:>8} | {:>9.0} {:>10.0} {:>8.0} {:>9.0} {:>7.0} | {:>8.0} {:>8.0} {:>8.0}",
        r.dimension, r.spacing, r.threads, r.n_fluid, p, nb, op, h, v, sum, r.bytes_per_particle(), est
    )
}

// The command line of `mph bench`.

#[derive(clap::Args)]
pub struct Args {
    case: PathBuf,
    /// Particle spacings (m), comma-separated; Δt/l is kept as in the case (default: the
    /// case's spacing).
    #[arg(long, value_delimiter = ',')]
    spacings: Vec<f64>,
    /// Thread counts to run each spacing with.
    #[arg(long, value_delimiter = ',', default_value = "1,2")]
    threads_list: Vec<usize>,
    /// Simulated end time (default: the case's).
    #[arg(long)]
    end_time: Option<f64>,
    /// Also write DIR/bench.csv.
    #[arg(long)]
    out: Option<PathBuf>,
    #[arg(long = "set", value_name = "KEY=VALUE")]
    set: Vec<String>,
    #[arg(long)]
    quiet: bool,
}

pub fn main(args: Args) -> std::process::ExitCode {
    let opts = BenchOptions {
        case_path: args.case,
        overrides: args.set,
        spacings: args.spacings,
        threads: args.threads_list,
        end_time: args.end_time,
        out_dir: args.out,
        quiet: args.quiet,
    };
    match run_bench(&opts) {
        Ok(rows) => {
            println!("µs per fluid particle per step (mean over the run; median of steps);");
            println!(
                "solveS/setupS: solve/setup per step in fine-SpMV equivalents; SpMV/copy in GB/s"
            );
            println!("{}", table_header());
            for r in &rows {
                println!("{}", format_row(r));
            }
            println!();
            println!("bytes per fluid particle by component (data structures at the end of the run), peak RSS, pre-flight estimate");
            println!("{}", memory_header());
            for r in &rows {
                println!("{}", format_memory_row(r));
            }
            std::process::ExitCode::SUCCESS
        }
        Err(e) => super::report(&e),
    }
}
