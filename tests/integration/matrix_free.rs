//! The matrix-free operator (`physics::matrix_free::PairOperator`) against the assembled A of
//! `physics::assemble`, on channels that exercise every part of it: a periodic axis (pairs
//! across the boundary, minimum image), a fixed and a moving wall (wall nodes of C Λ Cᵀ,
//! walls folded into the diagonal of K_μ), two fluids of different ρ, μ, λ, and positions
//! jittered off the lattice.

// Index loops over the D components read like the formulas they check.
#![allow(clippy::needless_range_loop)]

use crate::common::*;
use mph::linalg::LinearOperator;
use mph::physics::matrix_free::{GatherKernel, PairOperator};
use mph::physics::terms::total_dissipation_rate;
use mph::simulation::Simulation;

/// A channel periodic along x between a fixed floor and a lid moving along x, two fluid
/// layers (light below, heavy above), 60×12 fluid particles in 2D and 12×8×5 in 3D (z open).
/// The floor is of the light fluid's material, the lid of one with μ = λ = 0 (so pairs with
/// μ_ij = 0 and nodes with λ = 0 occur, which the operator skips as the assembly does).
fn channel(dim: usize) -> String {
    let v = |a: &str, b: &str, c: &str| {
        if dim == 2 {
            format!("[{a}, {b}]")
        } else {
            format!("[{a}, {b}, {c}]")
        }
    };
    let (len, lid) = if dim == 2 {
        (0.06, "[1.0e-3, 0.0]")
    } else {
        (0.012, "[1.0e-3, 0.0, 2.0e-4]")
    };
    let (h1, h2) = if dim == 2 {
        (0.006, 0.012)
    } else {
        (0.004, 0.008)
    };
    let (lx, h1s, h2s) = (len.to_string(), h1.to_string(), h2.to_string());
    let top = format!("\"{h2}+t\"");
    format!(
        r#"
dimension = {dim}
spacing = 1e-3
time_step = 1e-3
end_time = 1.0
gravity = {g}
wall_layers = 4

[domain]
min = {dmin}
max = {dmax}
periodic = {per}

[[material]]
name = "light"
density = 1000.0
shear_viscosity = 10.0
bulk_viscosity = 1e4
bulk_modulus = 1e6

[[material]]
name = "heavy"
density = 2500.0
shear_viscosity = 0.7
bulk_viscosity = 3e3
bulk_modulus = 1e6

[[material]]
name = "slip"
density = 1000.0
shear_viscosity = 0.0
bulk_viscosity = 0.0
bulk_modulus = 1e6

[[block]]
kind = "fluid"
material = "light"
min = {zero}
max = {l1}

[[block]]
kind = "fluid"
material = "heavy"
min = {l2min}
max = {l2max}

[[block]]
kind = "wall"
material = "light"
min = {fmin}
max = {fmax}

[[block]]
kind = "wall"
material = "slip"
min = {tmin}
max = {tmax}
velocity = {lid}
"#,
        g = v("0.0", "-9.81", "0.0"),
        dmin = v("0.0", "\"-t\"", "-0.01"),
        dmax = v(&lx, &top, "0.015"),
        per = v("true", "false", "false"),
        zero = v("0.0", "0.0", "0.0"),
        l1 = v(&lx, &h1s, "0.005"),
        l2min = v("0.0", &h1s, "0.0"),
        l2max = v(&lx, &h2s, "0.005"),
        fmin = v("0.0", "\"-t\"", "0.0"),
        fmax = v(&lx, "0.0", "0.005"),
        tmin = v("0.0", &h2s, "0.0"),
        tmax = v(&lx, &top, "0.005"),
    )
}

/// The channel with every particle moved by up to ±0.1 l, then one step prepared (move,
/// lists, strain, assembly of A): the operator is built on that step's state.
fn prepared<const D: usize>(seed: u64) -> Simulation<D> {
    let mut sim = build::<D>(&channel(D), &[]);
    let l = sim.model.spacing;
    let mut rng = Rng::new(seed);
    for x in sim.particles.x.iter_mut() {
        for k in 0..D {
            x[k] += 0.1 * l * rng.symmetric();
        }
    }
    sim.prepare_step().expect("a prepared step");
    sim
}

fn operator<const D: usize>(sim: &Simulation<D>) -> PairOperator<D> {
    PairOperator::new(&sim.state(), &sim.fluid, sim.domain.as_ref())
}

fn apply(op: &impl LinearOperator, x: &[f64]) -> Vec<f64> {
    let mut y = vec![f64::NAN; x.len()];
    op.apply(x, &mut y);
    y
}

/// The parts of the channel the test relies on are there: pairs across the periodic
/// boundary, walls near the fluid that move, two fluid densities.
fn check_coverage<const D: usize>(sim: &Simulation<D>) {
    let d = sim.domain.as_ref().expect("a domain");
    let len = d.max[0] - d.min[0];
    let (p, nbrs) = (&sim.particles, &sim.nbrs);
    let wrapped = sim.fluid.particle.iter().any(|&i| {
        let i = i as usize;
        nbrs.range(i)
            .any(|e| (p.x[nbrs.j[e] as usize][0] - p.x[i][0]).abs() > 0.5 * len)
    });
    assert!(wrapped, "no pair across the periodic boundary");
    let moving_wall = (0..p.len()).any(|i| !p.kind[i].is_unknown() && p.u[i][0] != 0.0);
    assert!(moving_wall, "no moving wall");
    let densities: std::collections::BTreeSet<u64> = sim
        .fluid
        .particle
        .iter()
        .map(|&i| sim.model.material(p, i as usize).density.to_bits())
        .collect();
    assert_eq!(densities.len(), 2, "two fluids");
}

fn check_against_assembly<const D: usize>(seed: u64) {
    let sim = prepared::<D>(seed);
    check_coverage(&sim);
    let a = &sim.assembly.matrix;
    let op = operator(&sim);
    let n = a.scalar_rows();
    assert_eq!(op.size(), n);
    let norm_a = frobenius(a);
    // |A|, for the rounding bound of each row: |(A_mf x − A x)_i| ≤ ε (|A| |x|)_i.
    let mut abs_a = a.clone();
    for b in abs_a
        .val
        .iter_mut()
        .flat_map(|b| b.iter_mut().flat_map(|r| r.iter_mut()))
    {
        *b = b.abs();
    }
    let mut rng = Rng::new(seed + 1);
    let (mut worst, mut worst_row) = (0.0f64, 0.0f64);
    // Random vectors, and a smooth one (where K_μ and C Λ Cᵀ nearly cancel within rows).
    let smooth: Vec<f64> = (0..n).map(|k| 1.0 + 0.01 * (k / D) as f64).collect();
    for x in [rng.vector(n, 1.0), rng.vector(n, 1e-3), smooth] {
        let reference = matvec(a, &x);
        let y = apply(&op, &x);
        let diff: Vec<f64> = y.iter().zip(&reference).map(|(a, b)| a - b).collect();
        worst = worst.max(norm(&diff) / (norm_a * norm(&x)));
        let bound = matvec(&abs_a, &x.iter().map(|v| v.abs()).collect::<Vec<_>>());
        for (d, b) in diff.iter().zip(&bound) {
            worst_row = worst_row.max(d.abs() / b);
        }
    }
    let (mu, c) = op.entry_counts();
    println!(
        "{D}D: ‖A_mf x − A x‖ ≤ {worst:.2e} ‖A‖_F ‖x‖, row by row ≤ {worst_row:.2e} (|A||x|)_i \
         ({} rows, {mu} K_μ entries, {c} C entries, \
         {} assembled blocks)",
        op.rows(),
        a.block_count()
    );
    assert!(worst <= 1e-12, "{D}D: matrix-free A x differs: {worst:.3e}");
    assert!(
        worst_row <= 1e-12,
        "{D}D: a row of A x differs: {worst_row:.3e}"
    );

    // The diagonal blocks: the assembly's terms in the assembly's order, so its bits.
    let diag = op.block_diagonal();
    assert_eq!(diag.len(), a.n);
    for (i, b) in diag.iter().enumerate() {
        let k = a.find(i, i).expect("a diagonal block");
        assert_eq!(*b, a.val[k], "{D}D: diagonal block of row {i}");
    }
}

// A_mf x = A x (assembled, `BlockCsr::spmv`) within 1e-12 ‖A‖_F ‖x‖, and each row within
// 1e-12 (|A| |x|)_i (the scale of its rounding), for random and smooth x,
// 2D and 3D, on the periodic two-fluid channel with a moving lid; the diagonal blocks equal
// the assembled ones bit for bit.
#[test]
fn matrix_free_product_is_the_assembled_product() {
    check_against_assembly::<2>(11);
    check_against_assembly::<3>(12);
}

fn check_threads<const D: usize>(seed: u64) {
    let sim = prepared::<D>(seed);
    let n = sim.assembly.matrix.scalar_rows();
    let x = Rng::new(seed + 2).vector(n, 1.0);
    let mut kernels = vec![GatherKernel::Portable];
    if GatherKernel::Avx2Fma.is_available() {
        kernels.push(GatherKernel::Avx2Fma);
    }
    for kernel in kernels {
        let run = |threads| {
            in_pool(threads, || {
                let mut op = operator(&sim);
                assert!(op.set_kernel(kernel));
                // Large enough for the parallel products (16,384 K_μ entries and more).
                assert!(
                    op.entry_counts().0 > 20_000,
                    "{D}D: too small to run in parallel"
                );
                (apply(&op, &x), op.block_diagonal())
            })
        };
        let (y1, d1) = run(1);
        let (y2, d2) = run(2);
        let bits = |v: &[f64]| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
        assert_eq!(
            bits(&y1),
            bits(&y2),
            "{D}D {kernel:?}: A x differs with 2 threads"
        );
        assert_eq!(d1, d2, "{D}D {kernel:?}: diagonal differs with 2 threads");
    }
}

// Build and product on 1 and 2 threads give the same bits (each kernel).
#[test]
fn one_and_two_threads_give_the_same_bits() {
    check_threads::<2>(21);
    check_threads::<3>(22);
}

fn check_simd<const D: usize>(seed: u64) {
    let sim = prepared::<D>(seed);
    let mut op = operator(&sim);
    let n = op.size();
    let mut rng = Rng::new(seed + 3);
    let mut worst = 0.0f64;
    for x in [rng.vector(n, 1.0), rng.vector(n, 1.0)] {
        assert!(op.set_kernel(GatherKernel::Portable));
        let portable = apply(&op, &x);
        assert!(op.set_kernel(GatherKernel::Avx2Fma));
        let simd = apply(&op, &x);
        // Each kernel is deterministic.
        assert_eq!(simd, apply(&op, &x), "{D}D: AVX2 kernel not deterministic");
        let diff: Vec<f64> = simd.iter().zip(&portable).map(|(a, b)| a - b).collect();
        worst = worst.max(norm(&diff) / norm(&portable));
        // The kernels group the sums differently: identical bits would mean one ran twice.
        assert!(
            diff.iter().any(|&d| d != 0.0),
            "{D}D: identical bits, the AVX2 kernel did not run?"
        );
    }
    println!("{D}D: ‖A_avx2 x − A_portable x‖ ≤ {worst:.2e} ‖A x‖");
    assert!(
        worst <= 1e-14,
        "{D}D: AVX2 and portable differ by {worst:.3e}"
    );
}

// The AVX2+FMA K_μ kernel agrees with the portable one to 1e-14 of ‖A x‖ (on a CPU without
// AVX2+FMA: skipped, with a note).
#[test]
fn simd_kernel_agrees_with_portable() {
    if !GatherKernel::Avx2Fma.is_available() {
        println!("skipped: this CPU has no AVX2+FMA");
        return;
    }
    check_simd::<2>(31);
    check_simd::<3>(32);
}

fn check_symmetric_positive<const D: usize>(seed: u64) {
    let sim = prepared::<D>(seed);
    let op = operator(&sim);
    let n = op.size();
    let norm_a = frobenius(&sim.assembly.matrix);
    let mut rng = Rng::new(seed + 4);
    let state = sim.state();
    for _ in 0..3 {
        let (x, y) = (rng.vector(n, 1.0), rng.vector(n, 1.0));
        let (ax, ay) = (apply(&op, &x), apply(&op, &y));
        let asym = (dot(&x, &ay) - dot(&y, &ax)).abs() / (norm_a * norm(&x) * norm(&y));
        assert!(asym <= 1e-12, "{D}D: xᵀAy ≠ yᵀAx ({asym:.3e})");

        // xᵀAx = Σ (ρ/Δt)|x_i|² + 2R(x)/V with the walls at rest (the terms' own rates), so
        // > 0 and at least the inertia part.
        let quad = dot(&x, &ax);
        let mut inertia = 0.0;
        for (r, &p) in sim.fluid.particle.iter().enumerate() {
            let rho = sim.model.material(&sim.particles, p as usize).density;
            inertia += rho / sim.model.dt * (0..D).map(|k| x[r * D + k].powi(2)).sum::<f64>();
        }
        let mut u = particle_velocities(&sim, &x);
        for (i, v) in u.iter_mut().enumerate() {
            if !sim.particles.kind[i].is_unknown() {
                *v = [0.0; D];
            }
        }
        let rate = total_dissipation_rate(&state, &u) / sim.model.volume;
        assert!(quad > 0.0 && quad - inertia > 0.0, "{D}D: xᵀAx = {quad}");
        let err = (quad - inertia - rate).abs() / rate;
        println!("{D}D: xᵀAy − yᵀAx {asym:.2e} of ‖A‖‖x‖‖y‖, xᵀ(A − M)x vs 2R/V {err:.2e}");
        assert!(err < 1e-10, "{D}D: xᵀ(A − M)x ≠ 2R/V ({err:.3e})");
    }
}

// xᵀ(A y) = yᵀ(A x) within 1e-12 ‖A‖_F ‖x‖ ‖y‖; xᵀ A x > 0, and xᵀ(A − (ρ/Δt)I) x equals the
// dissipation rate 2R(x)/V of the terms (walls at rest) within 1e-10.
#[test]
fn operator_is_symmetric_positive_definite() {
    check_symmetric_positive::<2>(41);
    check_symmetric_positive::<3>(42);
}

// Rebuilding an operator of an earlier step on a new state (other positions, other list
// lengths) gives the bits of a fresh one: no data of the earlier step survives.
#[test]
fn rebuild_keeps_nothing_of_the_previous_step() {
    let mut sim = prepared::<3>(51);
    let mut op = operator(&sim);
    let before = op.entry_counts();
    let mut rng = Rng::new(52);
    let l = sim.model.spacing;
    for x in sim.particles.x.iter_mut() {
        for k in 0..3 {
            x[k] += 0.2 * l * rng.symmetric();
        }
    }
    sim.prepare_step().expect("a prepared step");
    op.rebuild(&sim.state(), &sim.fluid, sim.domain.as_ref());
    let fresh = operator(&sim);
    assert_ne!(op.entry_counts(), before, "the lists should have changed");
    assert_eq!(op.entry_counts(), fresh.entry_counts());
    let x = rng.vector(op.size(), 1.0);
    let bits = |v: Vec<f64>| v.iter().map(|f| f.to_bits()).collect::<Vec<_>>();
    assert_eq!(bits(apply(&op, &x)), bits(apply(&fresh, &x)));
    assert_eq!(op.block_diagonal(), fresh.block_diagonal());
}

/// The default kernel of the matrix-free products is `best_for_gathers`, which this CPU runs,
/// and it is the portable one exactly on AMD CPUs without AVX-512 (microcoded gathers),
/// checked against Linux's own report of the vendor and flags (an independent source from the
/// CPUID reads of `SimdKernel`).
#[test]
fn gather_kernel_choice_follows_the_cpu() {
    let chosen = GatherKernel::best_for_gathers();
    assert!(chosen.is_available());
    assert_eq!(PairOperator::<3>::default().kernel(), chosen);
    assert_eq!(PairOperator::<2>::default().kernel(), chosen);
    if !GatherKernel::Avx2Fma.is_available() {
        assert_eq!(chosen, GatherKernel::Portable);
        return;
    }
    let Ok(info) = std::fs::read_to_string("/proc/cpuinfo") else {
        return; // not Linux: nothing independent to compare with
    };
    let field = |name: &str| {
        info.lines()
            .find(|l| l.starts_with(name))
            .and_then(|l| l.split(':').nth(1))
            .map(str::trim)
            .unwrap_or("")
            .to_string()
    };
    let amd = field("vendor_id") == "AuthenticAMD";
    let avx512 = field("flags").split_whitespace().any(|f| f == "avx512f");
    let expected = if amd && !avx512 {
        GatherKernel::Portable
    } else {
        GatherKernel::Avx2Fma
    };
    assert_eq!(chosen, expected);
}

/// The rows of the channel's left half (x below the median of the fluid's x): a piece with
/// a cut through the fluid, as a rank's owned rows are among its ghost rows.
fn left_half<const D: usize>(sim: &Simulation<D>) -> Vec<u32> {
    let x = &sim.particles.x;
    let mut xs: Vec<f64> = sim
        .fluid
        .particle
        .iter()
        .map(|&p| x[p as usize][0])
        .collect();
    xs.sort_by(f64::total_cmp);
    let median = xs[xs.len() / 2];
    (0..sim.fluid.rows() as u32)
        .filter(|&r| x[sim.fluid.particle[r as usize] as usize][0] < median)
        .collect()
}

fn check_row_subset<const D: usize>(seed: u64) {
    use mph::linalg::precond::Precision;
    let sim = prepared::<D>(seed);
    let rows = left_half(&sim);
    let n = sim.fluid.rows() * D;
    let x = Rng::new(seed + 3).vector(n, 1.0);
    let l = sim.model.spacing;
    // A, Â on C's lists in f32 (the 3D shipped cycle's operator), Â with its own K̂_μ.
    let setups: [(Option<f64>, Precision); 3] = [
        (None, Precision::F64),
        (Some(1.5 * l), Precision::F32),
        (Some(2.5 * l), Precision::F64),
    ];
    for (radius, precision) in setups {
        let mut op = PairOperator::default();
        op.set_cycle_precision(precision);
        op.set_cycle_viscosity_radius(radius);
        op.rebuild(&sim.state(), &sim.fluid, sim.domain.as_ref());
        let subset = op.row_subset(rows.clone());
        assert_eq!(subset.rows(), &rows[..]);
        // Pass 1 skips nodes (the right half's beyond h_p of the cut), computes every row's own.
        let nodes = subset.nodes();
        assert!(nodes.is_sorted());
        assert!(rows.iter().all(|r| nodes.binary_search(r).is_ok()));
        assert!(
            nodes.len() < op.rows() + op.wall_nodes(),
            "{D}D: the subset reads every node"
        );
        let pick = |full: &[f64]| -> Vec<u64> {
            rows.iter()
                .flat_map(|&r| {
                    full[r as usize * D..r as usize * D + D]
                        .iter()
                        .map(|v| v.to_bits())
                })
                .collect()
        };
        let mut y = vec![f64::NAN; rows.len() * D];
        op.apply_rows(&subset, &x, &mut y);
        assert_eq!(
            bits(&y),
            pick(&apply(&op, &x)),
            "{D}D {radius:?}: A x on the rows"
        );
        let mut full = vec![f64::NAN; n];
        op.apply_for_preconditioner(&x, &mut full);
        op.apply_rows_for_preconditioner(&subset, &x, &mut y);
        assert_eq!(bits(&y), pick(&full), "{D}D {radius:?}: Â x on the rows");
    }
}

// The product on some rows (a rank's owned rows among its ghosts) with pass 1 on the nodes
// those rows read only gives those rows of the full product bit for bit, for A and Â; the
// nodes left out are not read by them (a node missing from the subset would change a row).
#[test]
fn product_on_some_rows_is_those_rows_of_the_full_product() {
    check_row_subset::<2>(31);
    check_row_subset::<3>(32);
}
