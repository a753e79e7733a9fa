//! Shared helpers of the physics tests: building a simulation from case text, a tiny
//! deterministic PRNG, and vector/matrix utilities on the fluid unknowns.

// Each test binary uses a different subset of these helpers.
#![allow(dead_code)]

use mph::case::parse_case;
use mph::linalg::BlockCsr;
use mph::neighbor::Neighbors;
use mph::particles::Kind;
use mph::physics::{assemble, Assembly};
use mph::setup::build_simulation;
use mph::simulation::Simulation;
use mph::vecd::Vector;

/// Asserts that a spawned run succeeded, printing its status and output if not.
pub fn ok(o: &std::process::Output, what: &str) {
    assert!(
        o.status.success(),
        "{what}: {:?}\n{}\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

/// A run's steps.csv as (header, rows of fields).
pub fn steps(dir: &std::path::Path) -> (Vec<String>, Vec<Vec<String>>) {
    let text = std::fs::read_to_string(dir.join("steps.csv")).expect("steps.csv");
    let mut lines = text.lines();
    let header = lines.next().unwrap().split(',').map(String::from).collect();
    let rows = lines
        .map(|l| l.split(',').map(String::from).collect())
        .collect();
    (header, rows)
}

/// Runs this build's `mph` binary.
pub fn mph(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_mph"))
        .args(args)
        .output()
        .expect("the mph binary runs")
}

/// Runs `mpirun ARGS`, killed (and the test failed) if it takes longer than `limit`: a rank
/// waiting forever for one that stopped must not hang the suite.
pub fn mpirun(args: &[String], limit: std::time::Duration) -> std::process::Output {
    let mut child = std::process::Command::new("mpirun")
        .arg("--oversubscribe")
        .args(args)
        // Root in CI containers; harmless otherwise.
        .env("OMPI_ALLOW_RUN_AS_ROOT", "1")
        .env("OMPI_ALLOW_RUN_AS_ROOT_CONFIRM", "1")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("mpirun runs (install libopenmpi-dev openmpi-bin)");
    let start = std::time::Instant::now();
    while child.try_wait().expect("mpirun status").is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            panic!("mpirun {args:?} still running after {limit:?}: a rank hangs");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    child.wait_with_output().expect("mpirun output")
}

/// This test process's scratch root, `<system temp>/mph-tests-<pid>`: every [`temp_dir`] lives
/// under it. Its first use removes the roots of test processes that have ended (no
/// `/proc/<pid>`), so a run keeps its own outputs for inspection until the next run, and the
/// temp dir does not fill up run after run (it had reached ~1 GB). Elsewhere than Linux the
/// stale roots are left alone.
pub fn tests_root() -> std::path::PathBuf {
    static CLEANED: std::sync::Once = std::sync::Once::new();
    let tmp = std::env::temp_dir();
    CLEANED.call_once(|| remove_stale_roots(&tmp));
    tmp.join(format!("mph-tests-{}", std::process::id()))
}

fn remove_stale_roots(tmp: &std::path::Path) {
    if !std::path::Path::new("/proc/self").exists() {
        return;
    }
    let Ok(entries) = std::fs::read_dir(tmp) else {
        return;
    };
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = name.to_str().and_then(|n| n.strip_prefix("mph-tests-")) else {
            continue;
        };
        let alive = pid.parse::<u32>().is_err() || std::path::Path::new("/proc").join(pid).exists();
        if !alive {
            let _ = std::fs::remove_dir_all(e.path());
        }
    }
}

/// A fresh (removed if present, not created) directory under [`tests_root`], unique per test
/// binary (`prefix`) and test (`name`).
pub fn temp_dir(prefix: &str, name: &str) -> std::path::PathBuf {
    let d = tests_root().join(format!("{prefix}-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// Path of a case shipped in `cases/`.
pub fn shipped_case(file: &str) -> String {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("cases")
        .join(file)
        .display()
        .to_string()
}

/// The shipped 2D dam-break case (docs/method.md §7).
pub const DAM_BREAK_2D: &str = include_str!("../../cases/dam_break_2d.toml");
/// The shipped 3D dam-break case (docs/method.md §7).
pub const DAM_BREAK_3D: &str = include_str!("../../cases/dam_break_3d.toml");

/// Builds a simulation from case text with `--set`-style overrides (`"spacing=2e-3"`).
pub fn build<const D: usize>(text: &str, overrides: &[&str]) -> Simulation<D> {
    let overrides: Vec<String> = overrides.iter().map(|s| s.to_string()).collect();
    let case = parse_case(text, "test", &overrides).unwrap_or_else(|e| panic!("bad case: {e}"));
    assert_eq!(case.dimension, D, "case dimension");
    build_simulation::<D>(&case, "test").unwrap_or_else(|e| panic!("cannot build: {e:?}"))
}

/// Runs `n` steps, panicking on a failed step.
pub fn run_steps<const D: usize>(sim: &mut Simulation<D>, n: usize) {
    for _ in 0..n {
        sim.step().unwrap_or_else(|e| panic!("step failed: {e:?}"));
    }
}

/// SplitMix64: a tiny deterministic PRNG, enough for random test vectors.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed)
    }

    pub fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    pub fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Uniform in [−1, 1).
    pub fn symmetric(&mut self) -> f64 {
        2.0 * self.uniform() - 1.0
    }

    /// A vector of `n` entries uniform in [−scale, scale).
    pub fn vector(&mut self, n: usize, scale: f64) -> Vec<f64> {
        (0..n).map(|_| scale * self.symmetric()).collect()
    }
}

pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

pub fn max_abs(a: &[f64]) -> f64 {
    a.iter().fold(0.0, |m, v| m.max(v.abs()))
}

/// y = A x.
pub fn matvec<const D: usize>(a: &BlockCsr<D>, x: &[f64]) -> Vec<f64> {
    let mut y = vec![0.0; x.len()];
    a.spmv(x, &mut y);
    y
}

/// Frobenius norm of A (an upper bound of its 2-norm).
pub fn frobenius<const D: usize>(a: &BlockCsr<D>) -> f64 {
    a.val
        .iter()
        .flat_map(|b| b.iter().flat_map(|row| row.iter()))
        .map(|v| v * v)
        .sum::<f64>()
        .sqrt()
}

/// The fluid velocities of `u` as the solver's unknown vector (block row order).
pub fn fluid_vector<const D: usize>(sim: &Simulation<D>, u: &[Vector<D>]) -> Vec<f64> {
    let mut out = Vec::with_capacity(sim.fluid.rows() * D);
    for &p in &sim.fluid.particle {
        out.extend_from_slice(&u[p as usize]);
    }
    out
}

/// A per-particle velocity array: fluid velocities from the unknown vector `x`, walls their
/// prescribed velocities (`sim.particles.u`).
pub fn particle_velocities<const D: usize>(sim: &Simulation<D>, x: &[f64]) -> Vec<Vector<D>> {
    let mut u = sim.particles.u.clone();
    for (r, &p) in sim.fluid.particle.iter().enumerate() {
        u[p as usize] = std::array::from_fn(|k| x[r * D + k]);
    }
    u
}

/// A and b re-assembled on the current particles (u* = current velocities + Δt g).
pub fn reassemble<const D: usize>(sim: &Simulation<D>) -> Assembly<D> {
    let mut out = Assembly::default();
    assemble(&sim.state(), &sim.fluid, &mut out);
    out
}

/// Σ_fluid ρ V u and Σ_fluid ρ V |u|.
pub fn fluid_momentum<const D: usize>(sim: &Simulation<D>) -> (Vector<D>, f64) {
    let mut p = [0.0; D];
    let mut scale = 0.0;
    let v = sim.model.volume;
    for i in 0..sim.particles.len() {
        if sim.particles.kind[i] == Kind::Fluid {
            let rho = sim.model.material(&sim.particles, i).density;
            let u = &sim.particles.u[i];
            for k in 0..D {
                p[k] += rho * v * u[k];
            }
            scale += rho * v * mph::vecd::norm(u);
        }
    }
    (p, scale)
}

/// The shipped 3D dam break at l = 2e-3 (1,000 fluid particles), two steps in, the third
/// prepared: a real 3D state with walls and a free surface for the operator tests.
pub fn dam_break_3d_prepared() -> Simulation<3> {
    let mut sim = build::<3>(DAM_BREAK_3D, &["spacing=2e-3", "time_step=2e-3"]);
    run_steps(&mut sim, 2);
    sim.prepare_step().expect("a prepared step");
    sim
}

/// The bit patterns of a vector, to compare results bit for bit.
pub fn bits(v: &[f64]) -> Vec<u64> {
    v.iter().map(|f| f.to_bits()).collect()
}

/// ‖a − b‖ / ‖b‖.
pub fn rel_diff(a: &[f64], b: &[f64]) -> f64 {
    let d: Vec<f64> = a.iter().zip(b).map(|(p, q)| p - q).collect();
    norm(&d) / norm(b)
}

/// y = A x of an operator (NaN-filled first, so an entry it forgets to write shows).
pub fn product(op: &impl mph::linalg::LinearOperator, x: &[f64]) -> Vec<f64> {
    let mut y = vec![f64::NAN; x.len()];
    op.apply(x, &mut y);
    y
}

/// y = Â x, the product the multigrid cycle uses (NaN-filled first).
pub fn cycle_of(op: &impl mph::linalg::LinearOperator, x: &[f64]) -> Vec<f64> {
    let mut y = vec![f64::NAN; x.len()];
    op.apply_for_preconditioner(x, &mut y);
    y
}

/// Runs `f` on a rayon pool of `threads` threads.
pub fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .expect("a thread pool")
        .install(f)
}

/// The multigrid of the short-range cycle tests (tests/integration/short_range_cycle.rs,
/// tests/integration/fused_cycle_operator.rs): sa-cheb-mgcg with the unsmoothed first transfer the
/// matrix-free operator requires, and a small coarsest level so the fixture has levels.
pub fn short_cycle_params() -> mph::multigrid::MultigridParams {
    mph::multigrid::MultigridParams {
        smooth_fine_transfer: false,
        coarsest_size: 8,
        ..mph::multigrid::MultigridParams::smoothed_chebyshev()
    }
}

/// The hierarchy of the step on `fine` (A₁ = P₀ᵀ A P₀ streamed from the rows of A, as the
/// simulation does).
pub fn short_cycle_hierarchy(
    sim: &Simulation<3>,
    fine: &mph::physics::matrix_free::PairOperator<3>,
) -> mph::multigrid::Multigrid<3> {
    let diag = fine.block_diagonal();
    let level = mph::multigrid::FineLevel {
        operator: fine,
        block_diagonal: &diag,
    };
    let state = sim.state();
    let mut source = |agg: &[u32], nc: usize| {
        mph::physics::assembly::stream_system(
            &state,
            &sim.fluid,
            Some((agg, nc)),
            &mut Assembly::default(),
        )
    };
    mph::multigrid::Multigrid::build_matrix_free(
        level,
        &sim.row_cells(),
        &mut source,
        &short_cycle_params(),
    )
    .expect("SPD levels")
}

/// CG with products of A (tolerance 1e-8, at most 500 iterations) preconditioned by the
/// cycle on `fine`, as `LinearSolver::solve_matrix_free` runs it in a step: the report and x.
pub fn short_cycle_cg(
    sim: &Simulation<3>,
    fine: &mph::physics::matrix_free::PairOperator<3>,
    b: &[f64],
) -> (mph::solver::SolveReport, Vec<f64>) {
    let cg = mph::linalg::CgParams {
        tolerance: 1e-8,
        max_iterations: 500,
    };
    let diag = fine.block_diagonal();
    let level = mph::multigrid::FineLevel {
        operator: fine,
        block_diagonal: &diag,
    };
    let state = sim.state();
    let mut source = |agg: &[u32], nc: usize| {
        mph::physics::assembly::stream_system(
            &state,
            &sim.fluid,
            Some((agg, nc)),
            &mut Assembly::default(),
        )
    };
    let mut solver = mph::solver::LinearSolver::<3>::new(
        mph::solver::Method::SaChebMgcg,
        cg,
        Some(short_cycle_params()),
    );
    let mut x = vec![0.0; b.len()];
    let report = solver
        .solve_matrix_free(
            level,
            &mut source,
            &sim.row_cells(),
            &sim.row_ids(),
            b,
            &mut x,
        )
        .expect("converges");
    (report, x)
}

/// A fresh neighbour search of `sim`'s particles with the radii its own lists use (the
/// coupling radius for fluid rows, the wall list radius otherwise), storing the unit
/// vectors if `keep_unit_vectors`: what a kept or filtered list must equal.
pub fn fresh_neighbors<const D: usize>(
    sim: &Simulation<D>,
    keep_unit_vectors: bool,
) -> Neighbors<D> {
    let mut fresh = Neighbors::default();
    fresh.set_keep_unit_vectors(keep_unit_vectors);
    let kinds = &sim.particles.kind;
    let (rc, hp, wall_rc) = (
        sim.model.coupling_radius(),
        sim.model.kp.radius,
        sim.model.wall_list_radius(),
    );
    fresh.build(
        &sim.grid,
        &sim.particles.x,
        sim.domain.as_ref(),
        |i| {
            if kinds[i].has_coupling_list() {
                rc
            } else {
                wall_rc
            }
        },
        hp,
    );
    fresh
}

/// A random SPD matrix (row-major): M Mᵀ + n I, then scaled on both sides by s_i =
/// 10^(graded·u_i), u_i ∈ [−1, 1] (a patch straddling a material interface has rows a
/// thousand times apart). Returns the matrix and the scaling.
pub fn random_spd(rng: &mut Rng, n: usize, graded: f64) -> (Vec<f64>, Vec<f64>) {
    let m = rng.vector(n * n, 1.0);
    let s: Vec<f64> = (0..n)
        .map(|_| 10f64.powf(graded * (2.0 * rng.uniform() - 1.0)))
        .collect();
    let mut a = vec![0.0; n * n];
    for i in 0..n {
        for j in 0..n {
            let mut v = if i == j { n as f64 } else { 0.0 };
            for k in 0..n {
                v += m[i * n + k] * m[j * n + k];
            }
            a[i * n + j] = s[i] * v * s[j];
        }
    }
    (a, s)
}

/// Asserts that a preconditioner B is symmetric and positive on `rounds` pairs of random
/// vectors (seed `seed`): yᵀBx = xᵀBy to 1e-9 of √(xᵀBx · yᵀBy), and xᵀBx, yᵀBy > 0.
pub fn assert_symmetric_positive(
    pre: &mut dyn mph::linalg::Preconditioner,
    n: usize,
    seed: u64,
    rounds: usize,
    what: &str,
) {
    let mut rng = Rng::new(seed);
    for _ in 0..rounds {
        let (x, y) = (rng.vector(n, 1.0), rng.vector(n, 1.0));
        let (mut bx, mut by) = (vec![0.0; n], vec![0.0; n]);
        pre.apply(&x, &mut bx);
        pre.apply(&y, &mut by);
        let (ybx, xby) = (dot(&y, &bx), dot(&x, &by));
        let scale = (dot(&x, &bx) * dot(&y, &by)).sqrt();
        assert!(
            (ybx - xby).abs() <= 1e-9 * scale,
            "{what}: not symmetric ({ybx} vs {xby})"
        );
        assert!(dot(&x, &bx) > 0.0 && dot(&y, &by) > 0.0, "{what}: xᵀBx ≤ 0");
    }
}
