//! The fine-level operator of the solve, assembled or matrix-free, on the dam breaks at
//! l = 1e-3 (3D, then 2D) a few steps in: ns per fluid row for one product y = A x with
//! (a) the full block CSR (`BlockCsr::spmv`), (b) its upper triangle (`SymmetricBlockCsr`,
//! what the solver multiplies with), (c) `PairOperator` with the portable K_μ kernel and
//! (d) with the AVX2+FMA one, (e, f) the same with the f32 copy of its values the multigrid
//! cycle reads with `[multigrid] precision = "f32"`, (g, h) the cycle's short-range Â of
//! `[multigrid] cycle_viscosity_radius_ratio` (K̂_μ within h_c = 1.75 l, or
//! `MPH_BENCH_CYCLE_RATIO` · l); the bytes per fluid row each streams; and the cost per row of
//! building the matrix-free operator against assembling A (`physics::assemble`, the
//! `assem` column of `mph bench`), and of forming b alone (`assemble_rhs`, what the
//! streamed modes' steps do) against forming it from full rows of A. Single thread; medians of repeated runs, in thread CPU
//! time (the machines this runs on are shared) and, for the products, wall time too.
//!
//! Run: `cargo bench --bench fine_operator` (about a minute; `MPH_BENCH_STEPS=n` steps each
//! case n times first, default 10; `MPH_BENCH_THREADS=t` times on t threads, default 1).
//! A printed table, not criterion: the quantities are per row and per byte, and the 3D
//! system takes ~30 s to set up, too long to repeat per benchmark.

use mph::case::load_case;
use mph::linalg::sym_csr::SymmetricBlockCsr;
use mph::linalg::{LinearOperator, Precision};
use mph::physics::assembly::stream_system;
use mph::physics::matrix_free::{GatherKernel, PairOperator};
use mph::physics::{assemble, assemble_rhs};
use mph::setup::build_simulation;
use mph::simulation::Simulation;
use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

/// CPU time of the calling thread (s): on a shared machine the wall clock also counts the
/// time other processes held the core. Linux `clock_gettime(CLOCK_THREAD_CPUTIME_ID)`;
/// elsewhere None (the table then shows wall time only).
#[cfg(target_os = "linux")]
fn thread_cpu_seconds() -> Option<f64> {
    #[repr(C)]
    struct Timespec {
        sec: i64,
        nsec: i64,
    }
    extern "C" {
        fn clock_gettime(clock: i32, t: *mut Timespec) -> i32;
    }
    const CLOCK_THREAD_CPUTIME_ID: i32 = 3;
    let mut t = Timespec { sec: 0, nsec: 0 };
    // SAFETY: a valid pointer to a timespec (two 64-bit fields on 64-bit Linux).
    let ok = unsafe { clock_gettime(CLOCK_THREAD_CPUTIME_ID, &mut t) } == 0;
    ok.then_some(t.sec as f64 + t.nsec as f64 * 1e-9)
}

#[cfg(not(target_os = "linux"))]
fn thread_cpu_seconds() -> Option<f64> {
    None
}

/// Wall and thread CPU time of `f` (s).
fn wall_and_cpu(f: impl FnOnce()) -> (f64, f64) {
    let (t0, c0) = (Instant::now(), thread_cpu_seconds());
    f();
    let wall = t0.elapsed().as_secs_f64();
    let cpu = match (c0, thread_cpu_seconds()) {
        (Some(a), Some(b)) => b - a,
        _ => f64::NAN,
    };
    (wall, cpu)
}

fn env_usize(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

/// The case at spacing l (Δt = l s/m, as the shipped cases keep it), `steps` steps in, with
/// the next step's system assembled.
fn prepared<const D: usize>(file: &str, spacing: f64, steps: usize) -> Simulation<D> {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(file);
    let overrides = [
        format!("spacing={spacing:e}"),
        format!("time_step={spacing:e}"),
    ];
    let case = load_case(&path, &overrides).expect("the case loads");
    let mut sim = build_simulation::<D>(&case, "bench").expect("the case builds");
    for _ in 0..steps {
        sim.step().expect("a step");
    }
    sim.prepare_step().expect("a prepared step");
    sim
}

fn report<const D: usize>(file: &str, spacing: f64, steps: usize) {
    let t_setup = Instant::now();
    let sim = prepared::<D>(file, spacing, steps);
    let setup = t_setup.elapsed().as_secs_f64();
    let rows = sim.fluid.rows();
    let n = rows * D;
    let x: Vec<f64> = (0..n).map(|i| (i % 17) as f64 * 0.1 - 0.8).collect();
    let mut y = vec![0.0; n];
    let threads = env_usize("MPH_BENCH_THREADS", 1);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool");
    pool.install(|| {
        // The assembled A of the step (the matrix-free cases never assemble it themselves).
        let mut assembly = mph::physics::Assembly::default();
        assemble(&sim.state(), &sim.fluid, &mut assembly);
        let a = &assembly.matrix.clone();
        let upper = SymmetricBlockCsr::new(a);
        let domain = sim.domain.clone();
        let mut op = PairOperator::new(&sim.state(), &sim.fluid, domain.as_ref());

        // The operator is the matrix (a check, not a timing).
        let mut reference = vec![0.0; n];
        a.spmv(&x, &mut reference);
        op.apply(&x, &mut y);
        let diff = y
            .iter()
            .zip(&reference)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        let scale = reference.iter().fold(0.0f64, |m, v| m.max(v.abs()));

        // The products take turns, one of each per round, so that a change of the machine's
        // load (it is shared) hits them alike; medians over the rounds.
        let mut kernels = vec![GatherKernel::Portable];
        if GatherKernel::Avx2Fma.is_available() {
            kernels.push(GatherKernel::Avx2Fma);
        }
        let rounds = 21;
        // The same operator with its f32 copy, for the preconditioner's products.
        let mut single = op.clone();
        single.set_cycle_precision(Precision::F32);
        let mut approx = vec![0.0; n];
        single.apply_for_preconditioner(&x, &mut approx);
        let single_diff = approx
            .iter()
            .zip(&reference)
            .fold(0.0f64, |m, (a, b)| m.max((a - b).abs()));
        // The operator with the cycle's short-range K̂_μ (h_c = ratio · l).
        let ratio = std::env::var("MPH_BENCH_CYCLE_RATIO")
            .ok()
            .and_then(|v| v.parse::<f64>().ok())
            .unwrap_or(1.75);
        // Session 7's layout (K̂_μ on its own f64 lists, two list walks) and the fused one
        // (K̂_μ's f32 coefficients on C's lists, one walk; the default for h_c ≤ h_p).
        let mut short = PairOperator::default();
        short.set_cycle_viscosity_radius(Some(ratio * spacing));
        short.set_cycle_shared_lists(false);
        short.rebuild(&sim.state(), &sim.fluid, domain.as_ref());
        let mut fused = PairOperator::default();
        fused.set_cycle_viscosity_radius(Some(ratio * spacing));
        fused.rebuild(&sim.state(), &sim.fluid, domain.as_ref());
        let k = kernels.len();
        let mut times = vec![(Vec::new(), Vec::new()); 2 + 4 * k];
        // Round 0 warms up and is not kept.
        let mut timed = |round: usize, slot: usize, f: &mut dyn FnMut()| {
            let (wall, cpu) = wall_and_cpu(f);
            if round > 0 {
                times[slot].0.push(wall);
                times[slot].1.push(cpu);
            }
        };
        for round in 0..=rounds {
            timed(round, 0, &mut || a.spmv(black_box(&x), &mut y));
            timed(round, 1, &mut || upper.spmv(black_box(&x), &mut y));
            for (k, kernel) in kernels.iter().enumerate() {
                op.set_kernel(*kernel);
                timed(round, 2 + k, &mut || op.apply(black_box(&x), &mut y));
            }
            for (j, kernel) in kernels.iter().enumerate() {
                single.set_kernel(*kernel);
                timed(round, 2 + k + j, &mut || {
                    single.apply_for_preconditioner(black_box(&x), &mut y)
                });
            }
            for (j, kernel) in kernels.iter().enumerate() {
                short.set_kernel(*kernel);
                timed(round, 2 + 2 * k + j, &mut || {
                    short.apply_for_preconditioner(black_box(&x), &mut y)
                });
            }
            for (j, kernel) in kernels.iter().enumerate() {
                fused.set_kernel(*kernel);
                timed(round, 2 + 3 * k + j, &mut || {
                    fused.apply_for_preconditioner(black_box(&x), &mut y)
                });
            }
        }
        let median = |t: &mut Vec<f64>| {
            t.sort_by(f64::total_cmp);
            t[t.len() / 2]
        };
        let per_row = |s: f64| s * 1e9 / rows as f64;
        let mut lines = Vec::new();
        // Medians of thread CPU time and of wall time; GB/s from the CPU time.
        let mut line = |name: &str, (wall, cpu): &mut (Vec<f64>, Vec<f64>), bytes: usize| {
            let (wall, cpu) = (median(wall), median(cpu));
            lines.push(format!(
                "{name:<32} {:>9.1} {:>9.1} {:>10.0} {:>7.2}",
                per_row(cpu),
                per_row(wall),
                bytes as f64 / rows as f64,
                bytes as f64 / cpu / 1e9
            ));
        };
        let csr_bytes = a.val.len() * D * D * 8 + a.col.len() * 4 + a.row_ptr.len() * 8;
        line("(a) BlockCsr::spmv", &mut times[0], csr_bytes);
        line("(b) SymmetricBlockCsr (solver)", &mut times[1], upper.bytes());
        for (k, name) in ["(c) PairOperator, portable", "(d) PairOperator, AVX2+FMA"]
            .iter()
            .take(kernels.len())
            .enumerate()
        {
            line(name, &mut times[2 + k], op.bytes());
        }
        for (j, name) in ["(e) f32 data, portable", "(f) f32 data, AVX2+FMA"]
            .iter()
            .take(k)
            .enumerate()
        {
            line(name, &mut times[2 + k + j], single.cycle_bytes());
        }
        let short_names = [
            format!("(g) Â, h_c = {ratio} l, portable"),
            format!("(h) Â, h_c = {ratio} l, AVX2+FMA"),
        ];
        for (j, name) in short_names.iter().take(k).enumerate() {
            line(name, &mut times[2 + 2 * k + j], short.cycle_bytes());
        }
        let fused_names = ["(i) Â fused, portable", "(j) Â fused, AVX2+FMA"];
        for (j, name) in fused_names.iter().take(k).enumerate() {
            line(name, &mut times[2 + 3 * k + j], fused.cycle_bytes());
        }
        if kernels.len() == 1 {
            lines.push("(d, f, h, j) AVX2+FMA            (this CPU has no AVX2+FMA)".into());
        }
        op.set_kernel(GatherKernel::best());

        let state = sim.state();
        let (mut build, mut assem) = (Vec::new(), Vec::new());
        let (mut b_rows, mut b_alone) = (Vec::new(), Vec::new());
        for round in 0..=7 {
            let b = wall_and_cpu(|| op.rebuild(&state, &sim.fluid, domain.as_ref()));
            let a = wall_and_cpu(|| assemble(&state, &sim.fluid, &mut assembly));
            // b of the streamed modes: from full rows of A (until session 6) or alone.
            let r = wall_and_cpu(|| {
                stream_system(&state, &sim.fluid, None, &mut assembly);
            });
            let f = wall_and_cpu(|| assemble_rhs(&state, &sim.fluid, &mut assembly));
            if round > 0 {
                build.push(b.1);
                assem.push(a.1);
                b_rows.push(r.1);
                b_alone.push(f.1);
            }
        }
        let (build, assem) = (median(&mut build), median(&mut assem));
        let (b_rows, b_alone) = (median(&mut b_rows), median(&mut b_alone));
        let (mu, c) = op.entry_counts();
        let short_mu = short.cycle_viscosity_entries().unwrap_or(0);

        println!(
            "\n{file} at l = {spacing:e}: {rows} fluid rows after {steps} steps (set up in {setup:.0} s), \
             {threads} thread(s)"
        );
        println!(
            "  {:.1} assembled blocks per row; {:.1} K_μ entries (h_v, fluid) and {:.1} C \
             entries (h_p, fluid rows and {} wall nodes) per row",
            a.block_count() as f64 / rows as f64,
            mu as f64 / rows as f64,
            c as f64 / rows as f64,
            op.wall_nodes(),
        );
        println!(
            "  {:.1} K̂_μ entries (h_c = {ratio} l, fluid) per row for the cycle's Â",
            short_mu as f64 / rows as f64
        );
        println!(
            "  max |A_mf x − A x| = {:.1e}, max |Â x − A x| = {:.1e} (f32 data) of max |A x|",
            diff / scale,
            single_diff / scale
        );
        println!(
            "  {:<32} {:>9} {:>9} {:>10} {:>7}",
            "product y = A x", "cpu ns/row", "wall", "bytes/row", "GB/s"
        );
        for l in &lines {
            println!("  {l}");
        }
        println!(
            "  build of PairOperator {:.0} cpu ns/row, assembly of A {:.0} cpu ns/row \
             (ratio {:.2})",
            per_row(build),
            per_row(assem),
            build / assem
        );
        println!(
            "  b of the streamed modes: from the rows of A {:.0} cpu ns/row, alone \
             (assemble_rhs) {:.0} cpu ns/row",
            per_row(b_rows),
            per_row(b_alone),
        );
        println!(
            "  heap: PairOperator {:.0} B/row ({:.0} with its f32 copy, {:.0} with K̂_μ on \
             its own lists, {:.0} on C's), assembled A {:.0} B/row + triangle {:.0} B/row",
            op.heap_bytes() as f64 / rows as f64,
            single.heap_bytes() as f64 / rows as f64,
            short.heap_bytes() as f64 / rows as f64,
            fused.heap_bytes() as f64 / rows as f64,
            a.heap_bytes() as f64 / rows as f64,
            upper.heap_bytes() as f64 / rows as f64
        );
    });
}

fn main() {
    let steps = env_usize("MPH_BENCH_STEPS", 10);
    report::<3>("dam_break_3d.toml", 1e-3, steps);
    report::<2>("dam_break_2d.toml", 1e-3, steps);
    // 2D at l = 1e-3 has 400 rows: everything sits in cache. 25,600 rows do not.
    report::<2>("dam_break_2d.toml", 1.25e-4, steps);
}
