//! Physics checks of docs/method.md §8 on real states: symmetry and definiteness of A, A U − b
//! against the directly evaluated forces, momentum and energy conservation, hydrostatics,
//! the dam break's energy budget, and prescribed wall motions.

use crate::common::*;
use mph::particles::Kind;
use mph::physics::operators::{pressure, pressure_force, viscous_force};
use mph::simulation::Simulation;
use mph::vecd::{self, Vector};
use std::sync::OnceLock;

/// The 2D dam break of cases/dam_break_2d.toml after 8 steps (particles have moved).
fn dam_break_2d_state() -> &'static Simulation<2> {
    static STATE: OnceLock<Simulation<2>> = OnceLock::new();
    STATE.get_or_init(|| {
        let mut sim = build::<2>(DAM_BREAK_2D, &[]);
        run_steps(&mut sim, 8);
        sim
    })
}

/// The 3D dam break of cases/dam_break_3d.toml at l = 2e-3, Δt = 2e-3 (1,000 fluid
/// particles) after 3 steps, with its A assembled.
fn dam_break_3d_state() -> &'static Simulation<3> {
    static STATE: OnceLock<Simulation<3>> = OnceLock::new();
    STATE.get_or_init(|| {
        let mut sim = build::<3>(DAM_BREAK_3D, &["spacing=2e-3", "time_step=2e-3"]);
        assert_eq!(sim.particles.fluid_count(), 1000);
        run_steps(&mut sim, 3);
        // The shipped 3D case is matrix-free: assemble the A these checks read.
        sim.ensure_matrix();
        sim
    })
}

/// A case of one fluid block [0, extent]^dim without walls or gravity, solved to 1e-12.
fn free_block_case(
    dim: usize,
    spacing: f64,
    dt: f64,
    extent: f64,
    (lambda, mu, kappa): (f64, f64, f64),
) -> String {
    let point = |v: f64| format!("[{}]", vec![format!("{v:?}"); dim].join(", "));
    let (zero, max) = (point(0.0), point(extent));
    format!(
        r#"
dimension = {dim}
spacing = {spacing}
time_step = {dt}
end_time = 1.0
gravity = {zero}

[solver]
tolerance = 1e-12

[[material]]
name = "fluid"
density = 1000.0
shear_viscosity = {mu}
bulk_viscosity = {lambda}
bulk_modulus = {kappa}

[[block]]
kind = "fluid"
material = "fluid"
min = {zero}
max = {max}
"#
    )
}

// ---------------------------------------------------------------------------------------------
// 2. The matrix: symmetric positive definite on real dam-break states.
// ---------------------------------------------------------------------------------------------

/// Checks ‖A − Aᵀ‖, xᵀAy − yᵀAx and uᵀAu ≥ (ρ/Δt)|u|² (K_μ and CΛCᵀ are PSD) for random
/// vectors; returns (asymmetry, worst relative xᵀAy − yᵀAx, smallest uᵀAu / ((ρ/Δt)|u|²)).
fn check_spd<const D: usize>(sim: &Simulation<D>, seed: u64) -> (f64, f64, f64) {
    let a = &sim.assembly.matrix;
    let n = a.scalar_rows();
    assert_eq!(n, D * sim.particles.fluid_count());
    let mass = sim.model.materials[0].density / sim.model.dt;
    let fro = frobenius(a);
    let mut rng = Rng::new(seed);
    let (mut worst_sym, mut min_ratio) = (0.0f64, f64::INFINITY);
    for _ in 0..20 {
        let u = rng.vector(n, 1.0);
        let quad = dot(&u, &matvec(a, &u));
        assert!(quad > 0.0, "uᵀAu = {quad} is not positive");
        min_ratio = min_ratio.min(quad / (mass * dot(&u, &u)));
        let x = rng.vector(n, 1.0);
        let y = rng.vector(n, 1.0);
        let s = dot(&x, &matvec(a, &y)) - dot(&y, &matvec(a, &x));
        worst_sym = worst_sym.max(s.abs() / (norm(&x) * fro * norm(&y)));
    }
    println!(
        "{D}D: {} fluid particles, {:.1} blocks per row",
        a.n,
        a.block_count() as f64 / a.n as f64
    );
    (a.asymmetry(), worst_sym, min_ratio)
}

// A must be exactly symmetric (built from symmetric products: asymmetry only from rounding,
// < 1e-12 relative) and positive definite with uᵀAu ≥ (ρ/Δt)|u|² up to rounding (1e-12).
#[test]
fn matrix_is_symmetric_positive_definite_2d() {
    let (asym, sym, ratio) = check_spd(dam_break_2d_state(), 11);
    println!(
        "2D: asymmetry {asym:.3e}, |xᵀAy − yᵀAx| rel {sym:.3e}, min uᵀAu/(ρ/Δt|u|²) {ratio:.6}"
    );
    assert!(asym < 1e-12, "asymmetry {asym}");
    assert!(sym < 1e-12, "xᵀAy − yᵀAx relative {sym}");
    assert!(ratio > 1.0 - 1e-12, "uᵀAu below the mass term: {ratio}");
}

// Same as the 2D check on the 3D dam break (about 120 blocks per row at this state).
#[test]
fn matrix_is_symmetric_positive_definite_3d() {
    let (asym, sym, ratio) = check_spd(dam_break_3d_state(), 12);
    println!(
        "3D: asymmetry {asym:.3e}, |xᵀAy − yᵀAx| rel {sym:.3e}, min uᵀAu/(ρ/Δt|u|²) {ratio:.6}"
    );
    assert!(asym < 1e-12, "asymmetry {asym}");
    assert!(sym < 1e-12, "xᵀAy − yᵀAx relative {sym}");
    assert!(ratio > 1.0 - 1e-12, "uᵀAu below the mass term: {ratio}");
}

// ---------------------------------------------------------------------------------------------
// 3. A U − b = (ρ/Δt)(U − u*) − f^p(U) − f^v(U) with the forces evaluated directly.
// ---------------------------------------------------------------------------------------------

/// Returns max over rows of |A U − b − [(ρ/Δt)(U − u*) − f^p − f^v]|, max |b| and max |A U|.
fn consistency_error<const D: usize>(
    sim: &Simulation<D>,
    asm: &mph::physics::Assembly<D>,
    x: &[f64],
) -> (f64, f64, f64) {
    let model = &sim.model;
    let ax = matvec(&asm.matrix, x);
    let u = particle_velocities(sim, x);
    let psi = pressure(&sim.state(), &u);
    let fp = pressure_force(&sim.state(), &psi);
    let fv = viscous_force(&sim.state(), &u);
    let mut worst = 0.0f64;
    for (r, &p) in sim.fluid.particle.iter().enumerate() {
        let p = p as usize;
        let rho = model.material(&sim.particles, p).density;
        for k in 0..D {
            let ustar = sim.particles.u[p][k] + model.dt * model.gravity[k];
            let direct = rho / model.dt * (x[r * D + k] - ustar) - fp[p][k] - fv[p][k];
            worst = worst.max((ax[r * D + k] - asm.rhs[r * D + k] - direct).abs());
        }
    }
    (worst, max_abs(&asm.rhs), max_abs(&ax))
}

/// Re-assembles A, b on the current state and compares A U − b with the direct forces for
/// U = the current (solved) velocities and for U = random velocities.
fn check_consistency<const D: usize>(sim: &Simulation<D>, seed: u64) -> (f64, f64) {
    let asm = reassemble(sim);
    // A does not depend on the velocities: re-assembly reproduces the step's matrix exactly.
    assert_eq!(asm.matrix.col, sim.assembly.matrix.col);
    assert_eq!(asm.matrix.val, sim.assembly.matrix.val);
    // There is real work in both parts of b: gravity/inertia and the κ pressure.
    assert!(asm.known_pressure.iter().any(|&p| p > 0.0));

    let solved = fluid_vector(sim, &sim.particles.u);
    let (err, bmax, _) = consistency_error(sim, &asm, &solved);
    let rel_solved = err / bmax;

    let speed = sim.max_speed();
    let mut rng = Rng::new(seed);
    let random = rng.vector(solved.len(), speed);
    let (err, bmax, axmax) = consistency_error(sim, &asm, &random);
    let rel_random = err / bmax.max(axmax);
    (rel_solved, rel_random)
}

// The matrix form of §5 must reproduce the momentum equation with f^p, f^v of §4 exactly
// (rounding only): 1e-10 of max |b| for the solved U, of max(|AU|, |b|) for random U, whose
// λ term is ~1e4 times |b|.
#[test]
fn assembly_matches_direct_forces_2d() {
    let (solved, random) = check_consistency(dam_break_2d_state(), 21);
    println!("2D consistency: solved U {solved:.3e}, random U {random:.3e}");
    assert!(solved < 1e-10 && random < 1e-10);
}

// Same as the 2D check in 3D.
#[test]
fn assembly_matches_direct_forces_3d() {
    let (solved, random) = check_consistency(dam_break_3d_state(), 22);
    println!("3D consistency: solved U {solved:.3e}, random U {random:.3e}");
    assert!(solved < 1e-10 && random < 1e-10);
}

// ---------------------------------------------------------------------------------------------
// 4. Momentum: internal forces are pairwise antisymmetric.
// ---------------------------------------------------------------------------------------------

/// Builds a free fluid block (no walls, no gravity) with a drift plus random velocities.
fn random_free_block<const D: usize>(seed: u64) -> Simulation<D> {
    let text = free_block_case(
        D,
        1e-3,
        1e-3,
        if D == 2 { 0.012 } else { 0.006 },
        (1e4, 10.0, 1e6),
    );
    let mut sim = build::<D>(&text, &[]);
    let mut rng = Rng::new(seed);
    for i in 0..sim.particles.len() {
        let drift: Vector<D> = std::array::from_fn(|k| 0.01 / (k + 1) as f64);
        sim.particles.u[i] = std::array::from_fn(|k| drift[k] + 0.01 * rng.symmetric());
    }
    sim
}

/// Runs `steps` steps of a random free block and returns the largest relative change of the
/// total momentum, relative to Σ ρ V |u| at the start.
fn momentum_drift<const D: usize>(seed: u64, steps: usize) -> f64 {
    let mut sim = random_free_block::<D>(seed);
    let (p0, scale) = fluid_momentum(&sim);
    let mut worst = 0.0f64;
    for _ in 0..steps {
        let report = sim.step().expect("step");
        println!(
            "{D}D momentum step: {} CG iterations",
            report.solve.iterations
        );
        let (p, _) = fluid_momentum(&sim);
        let change: Vector<D> = vecd::sub(&p, &p0);
        worst = worst.max(vecd::norm(&change) / scale);
    }
    worst
}

// Without walls and gravity the total momentum is conserved up to the solver residual
// (tolerance 1e-12): relative change < 1e-9.
#[test]
fn momentum_is_conserved_without_walls() {
    let d2 = momentum_drift::<2>(31, 3);
    let d3 = momentum_drift::<3>(32, 2);
    println!("momentum drift: 2D {d2:.3e}, 3D {d3:.3e}");
    assert!(d2 < 1e-9 && d3 < 1e-9);
}

/// |Σ_i V (f^p_i + f^v_i)| relative to Σ_i V (|f^p_i| + |f^v_i|) for random velocities on a
/// moved state (one step taken, so the lattice is disturbed and compressed).
fn net_internal_force<const D: usize>(seed: u64) -> f64 {
    let mut sim = random_free_block::<D>(seed);
    sim.step().expect("step");
    let mut rng = Rng::new(seed + 100);
    let u: Vec<Vector<D>> = (0..sim.particles.len())
        .map(|_| std::array::from_fn(|_| 0.05 * rng.symmetric()))
        .collect();
    let psi = pressure(&sim.state(), &u);
    assert!(psi.iter().any(|&p| p != 0.0));
    let fp = pressure_force(&sim.state(), &psi);
    let fv = viscous_force(&sim.state(), &u);
    let mut total = [0.0; D];
    let mut scale = 0.0;
    for i in 0..u.len() {
        for k in 0..D {
            total[k] += sim.model.volume * (fp[i][k] + fv[i][k]);
        }
        scale += sim.model.volume * (vecd::norm(&fp[i]) + vecd::norm(&fv[i]));
    }
    vecd::norm(&total) / scale
}

// f^p and f^v are sums of pairwise antisymmetric terms, so their volume sum vanishes up to
// rounding (1e-12 relative to Σ V |f|).
#[test]
fn internal_forces_sum_to_zero() {
    let r2 = net_internal_force::<2>(41);
    let r3 = net_internal_force::<3>(42);
    println!("net internal force: 2D {r2:.3e}, 3D {r3:.3e}");
    assert!(r2 < 1e-12 && r3 < 1e-12);
}

// ---------------------------------------------------------------------------------------------
// 5. Energy conservation without dissipation.
// ---------------------------------------------------------------------------------------------

/// Max |E(t) − E(0)| / E(0) over t ≤ T for a free 2D block with λ = μ = 0, κ = 1e3 (c = 1
/// m/s) and a converging initial velocity that compresses it, at time step `dt`.
fn elastic_energy_drift(dt: f64, end: f64) -> (f64, f64) {
    let text = free_block_case(2, 1e-3, dt, 0.01, (0.0, 0.0, 1e3));
    let mut sim = build::<2>(&text, &[]);
    let centre = 0.005;
    for i in 0..sim.particles.len() {
        let x = sim.particles.x[i];
        sim.particles.u[i] = [-4.0 * (x[0] - centre), -4.0 * (x[1] - centre)];
    }
    let e0 = sim.energies().mechanical();
    let steps = (end / dt).round() as usize;
    let (mut drift, mut max_elastic) = (0.0f64, 0.0f64);
    for _ in 0..steps {
        let report = sim.step().expect("step");
        drift = drift.max((report.energies.mechanical() - e0).abs() / e0);
        max_elastic = max_elastic.max(report.energies.elastic / e0);
    }
    (drift, max_elastic)
}

// With λ = μ = 0 the scheme is symplectic Euler for E = kinetic + elastic: the energy error
// is O(Δt), so halving Δt must halve the max drift (ratio in [1.6, 2.4]); Δt ≤ 0.1 l/c.
#[test]
fn energy_is_conserved_to_first_order_without_dissipation() {
    let end = 0.01;
    let (d1, el) = elastic_energy_drift(1e-4, end);
    let (d2, _) = elastic_energy_drift(5e-5, end);
    let (d4, _) = elastic_energy_drift(2.5e-5, end);
    println!(
        "energy drift: dt=1e-4 {d1:.3e}, 5e-5 {d2:.3e}, 2.5e-5 {d4:.3e}; ratios {:.3}, {:.3}; \
         peak elastic/E0 {el:.3}",
        d1 / d2,
        d2 / d4
    );
    assert!(
        el > 0.1,
        "the block must be compressed (elastic energy {el} of E0)"
    );
    assert!(d1 < 0.05, "drift {d1}");
    for ratio in [d1 / d2, d2 / d4] {
        assert!((1.6..2.4).contains(&ratio), "drift ratio {ratio}");
    }
}

// ---------------------------------------------------------------------------------------------
// 6. Hydrostatics.
// ---------------------------------------------------------------------------------------------

const HYDROSTATIC_BOX: &str = r#"
dimension = 2
spacing = 1e-3
time_step = 1e-3
end_time = 1.0
gravity = [0.0, -10.0]
wall_layers = 4

[[material]]
name = "fluid"
density = 1000.0
shear_viscosity = 10.0
bulk_viscosity = 1e4
bulk_modulus = 1e6

[[block]]
kind = "fluid"
material = "fluid"
min = [0.0, 0.0]
max = [0.01, 0.02]

[[block]]
kind = "wall"
material = "fluid"
min = ["-t", "-t"]
max = [0.0, 0.03]

[[block]]
kind = "wall"
material = "fluid"
min = [0.01, "-t"]
max = ["0.01+t", 0.03]

[[block]]
kind = "wall"
material = "fluid"
min = [0.0, "-t"]
max = [0.01, 0.0]
"#;

// A 10×20 column at rest in a box settles (max speed → ~1e-6 sqrt(gH)) to Ψ = ρ g (H − y)
// with H = 0.02 m = 20 l, the top of the fluid's volume. Each layer carries an odd-even
// offset ±ρ g l/2 (the two-layer stencil of f^p does not see it: a static null mode), so
// single particles are held to 0.6 ρ g l and two-layer averages to 1% of ρ g (H − y).
#[test]
fn hydrostatic_pressure_in_a_box() {
    let mut sim = build::<2>(HYDROSTATIC_BOX, &[]);
    assert_eq!(sim.particles.fluid_count(), 200);
    let (g, rho, l): (f64, f64, f64) = (10.0, 1000.0, 1e-3);
    let h = 0.02;
    let v_ref = (g * h).sqrt();
    let (mut peak, mut peak_time, mut quiet_since) = (0.0f64, 0.0, 0.0);
    for _ in 0..200 {
        let report = sim.step().expect("step");
        if report.max_speed > peak {
            (peak, peak_time) = (report.max_speed, report.time);
        }
        if report.max_speed >= 1e-5 * v_ref {
            quiet_since = report.time;
        }
    }
    let final_speed = sim.max_speed();
    println!(
        "hydrostatics: peak speed {:.3e} sqrt(gH) at t = {peak_time}, below 1e-5 sqrt(gH) \
         after t = {quiet_since:.3}, final {:.3e} sqrt(gH)",
        peak / v_ref,
        final_speed / v_ref
    );
    assert!(peak < 1e-3 * v_ref, "peak speed {peak}");
    assert!(final_speed < 1e-5 * v_ref, "final speed {final_speed}");

    // Particles by (column, layer); they must still sit on their lattice sites.
    let p = &sim.particles;
    let mut site = [[usize::MAX; 20]; 10];
    for i in (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid) {
        let (c, r) = ((p.x[i][0] / l).floor(), (p.x[i][1] / l).floor());
        let off = vecd::norm(&[p.x[i][0] - (c + 0.5) * l, p.x[i][1] - (r + 0.5) * l]);
        assert!(off < 0.01 * l, "particle moved {off} off its site");
        site[c as usize][r as usize] = i;
    }
    let exact = |y: f64| rho * g * (h - y);
    // Interior: ≥ 3 layers from the side walls and the floor, ≥ 3 layers below the top layer.
    let (cols, rows) = (3..=6, 3..=16);
    let (mut worst_single, mut worst_pair, mut odd_even, mut n) = (0.0f64, 0.0f64, 0.0, 0.0);
    for c in cols {
        for r in rows.clone() {
            let (psi, y) = (p.pressure[site[c][r]], p.x[site[c][r]][1]);
            worst_single = worst_single.max((psi - exact(y)).abs() / (rho * g * l));
            odd_even += if r % 2 == 0 { 1.0 } else { -1.0 } * (psi - exact(y)) / (rho * g * l);
            n += 1.0;
            if r < *rows.end() {
                let (q, z) = (p.pressure[site[c][r + 1]], p.x[site[c][r + 1]][1]);
                let ym = 0.5 * (y + z);
                worst_pair = worst_pair.max((0.5 * (psi + q) - exact(ym)).abs() / exact(ym));
            }
        }
    }
    println!(
        "hydrostatics (H = {h}): worst single |Ψ − ρg(H−y)| = {worst_single:.3} ρgl, odd-even \
         amplitude {:.3} ρgl, worst two-layer average error {:.3e} of ρg(H−y)",
        odd_even / n,
        worst_pair
    );
    assert!(
        worst_single < 0.6,
        "single-particle deviation {worst_single} ρgl"
    );
    assert!(
        worst_pair < 0.01,
        "two-layer average off by {worst_pair} of ρg(H − y)"
    );
}

// ---------------------------------------------------------------------------------------------
// 7. The dam break's energy budget.
// ---------------------------------------------------------------------------------------------

// The 2D dam break of §7 to t = 0.2 s: E decreases, the front advances, and the budget
// residual E(t) + Σ dissipated − E(0) is < 1% of what was dissipated at 0.2 s (observed
// 0.33%) and < 0.2% of E(0) throughout (observed 0.11%). The residual is the O(Δt) error of
// symplectic Euler: the gravity part telescopes to Δt g·(P(t) − P(0)), printed alongside.
#[test]
fn dam_break_2d_energy_budget() {
    let mut sim = build::<2>(DAM_BREAK_2D, &[]);
    let e0 = sim.energies().mechanical();
    let front0 = sim.front_x();
    let (p0, _) = fluid_momentum(&sim);
    let (dt, g) = (sim.model.dt, sim.model.gravity);
    let steps = (0.2 / dt).round() as usize;
    let (mut worst_budget, mut iterations, mut front_prev) = (0.0f64, 0, front0);
    for _ in 0..steps {
        let report = sim.step().expect("step");
        iterations += report.solve.iterations;
        let budget = report.energies.mechanical() + sim.dissipated_total - e0;
        worst_budget = worst_budget.max(budget.abs() / e0);
        if report.step % 20 == 0 {
            let (p, _) = fluid_momentum(&sim);
            let gravity_term = dt * vecd::dot(&g, &vecd::sub(&p, &p0));
            println!(
                "t = {:.2}: E − E0 = {:.4e}, dissipated {:.4e}, residual {budget:.3e} ({:.2}% \
                 of dissipated), minus Δt g·ΔP: {:.3e}, front {:.4}, CG {}",
                report.time,
                report.energies.mechanical() - e0,
                sim.dissipated_total,
                100.0 * budget / sim.dissipated_total,
                budget - gravity_term,
                report.front_x,
                report.solve.iterations
            );
            assert!(report.front_x >= front_prev, "the front went back");
            front_prev = report.front_x;
        }
    }
    let e = sim.energies().mechanical();
    let residual = e + sim.dissipated_total - e0;
    println!(
        "dam break at 0.2 s: E0 = {e0:.5e}, E = {e:.5e}, dissipated {:.5e}, residual \
         {residual:.3e} = {:.2}% of dissipated (worst over the run {:.3}% of E0), front \
         {front0:.4} -> {:.4}, {iterations} CG iterations ({:.0} per step)",
        sim.dissipated_total,
        100.0 * residual / sim.dissipated_total,
        100.0 * worst_budget,
        sim.front_x(),
        iterations as f64 / steps as f64
    );
    assert!(e < e0, "mechanical energy must decrease");
    assert!(
        residual.abs() < 0.01 * sim.dissipated_total,
        "budget residual {residual}"
    );
    assert!(worst_budget < 2e-3, "budget residual {worst_budget} of E0");
    assert!(sim.front_x() > front0 + 0.005, "the front must advance");
    // Without the telescoped gravity term the residual nearly vanishes (observed 0.009%).
    let (p, _) = fluid_momentum(&sim);
    let rest = residual - dt * vecd::dot(&g, &vecd::sub(&p, &p0));
    assert!(
        rest.abs() < 2e-3 * sim.dissipated_total,
        "residual − Δt g·ΔP = {rest}"
    );
}

// ---------------------------------------------------------------------------------------------
// 8. Moving walls.
// ---------------------------------------------------------------------------------------------

const COUETTE: &str = r#"
dimension = 2
spacing = 1e-3
time_step = 1e-3
end_time = 1.0
gravity = [0.0, 0.0]
wall_layers = 4

[domain]
min = [0.0, "-t"]
max = [0.02, 0.01]
periodic = [true, false]

[[material]]
name = "fluid"
density = 1000.0
shear_viscosity = 10.0
bulk_viscosity = 1e4
bulk_modulus = 1e6

[[block]]
kind = "fluid"
material = "fluid"
min = [0.0, 0.0]
max = [0.02, 0.008]

[[block]]
kind = "wall"
material = "fluid"
min = [0.0, "-t"]
max = [0.02, 0.0]
velocity = [0.01, 0.0]
"#;

// A floor translating at U = 0.01 m/s under a periodic fluid layer drags it (Couette
// start-up): x momentum grows every step, every fluid velocity stays in (0, U), layer means
// decrease away from the floor, and the wall particles move rigidly at exactly U.
#[test]
fn translating_floor_drags_the_fluid() {
    let mut sim = build::<2>(COUETTE, &[]);
    let (wall_speed, period, steps) = (0.01, 0.02, 10);
    let wall_x0: Vec<(u32, f64)> = (0..sim.particles.len())
        .filter(|&i| sim.particles.kind[i] == Kind::Wall)
        .map(|i| (sim.particles.id[i], sim.particles.x[i][0]))
        .collect();
    let mut px_prev = 0.0;
    for _ in 0..steps {
        sim.step().expect("step");
        let (p, _) = fluid_momentum(&sim);
        assert!(
            p[0] > px_prev,
            "x momentum must grow: {} after {px_prev}",
            p[0]
        );
        px_prev = p[0];
    }
    let p = &sim.particles;
    let shift = wall_speed * steps as f64 * sim.model.dt;
    for &(id, x0) in &wall_x0 {
        let i = p.id.iter().position(|&j| j == id).expect("wall particle");
        assert_eq!(p.u[i], [wall_speed, 0.0]);
        let moved = (p.x[i][0] - x0).rem_euclid(period);
        assert!(
            (moved - shift).abs() < 1e-12,
            "wall moved {moved}, expected {shift}"
        );
    }
    // Mean x velocity per fluid layer, bottom first.
    let mut layers = [(0.0, 0); 8];
    for i in (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid) {
        let u = p.u[i][0];
        assert!(u > 0.0 && u < wall_speed, "fluid u_x = {u} outside (0, U)");
        let k = ((p.x[i][1] / 1e-3).floor() as usize).min(7);
        layers[k].0 += u;
        layers[k].1 += 1;
    }
    let means: Vec<f64> = layers
        .iter()
        .map(|(s, n)| s / *n as f64 / wall_speed)
        .collect();
    println!(
        "Couette start-up after {steps} steps, layer mean u_x / U (bottom first): {means:.4?}"
    );
    for w in means.windows(2) {
        assert!(
            w[0] > w[1],
            "velocity must decrease away from the moving floor"
        );
    }
}

/// A wall block [−3 mm, 3 mm]^D rotating with `omega` about the origin, and a small fluid
/// block beside it, no gravity.
fn rotating_wall_case(dim: usize, omega: &str) -> String {
    let v = |a: f64, b: f64, c: f64| {
        if dim == 2 {
            format!("[{a}, {b}]")
        } else {
            format!("[{a}, {b}, {c}]")
        }
    };
    format!(
        r#"
dimension = {dim}
spacing = 1e-3
time_step = 1e-3
end_time = 1.0
gravity = {zero}

[[material]]
name = "fluid"
density = 1000.0
shear_viscosity = 10.0
bulk_viscosity = 1e4
bulk_modulus = 1e6

[[block]]
kind = "fluid"
material = "fluid"
min = {fmin}
max = {fmax}

[[block]]
kind = "wall"
material = "fluid"
min = {wmin}
max = {wmax}
angular_velocity = {omega}
center = {zero}
"#,
        zero = v(0.0, 0.0, 0.0),
        fmin = v(0.005, -0.002, -0.002),
        fmax = v(0.009, 0.002, 0.002),
        wmin = v(-0.003, -0.003, -0.003),
        wmax = v(0.003, 0.003, 0.003),
    )
}

/// Steps a rotating wall and checks u = ω × x for its particles, |u| = |ω| r⊥ (r⊥ the
/// distance to the axis) and that r⊥ of each particle (by id) is preserved.
fn check_rotating_wall<const D: usize>(omega: [f64; 3]) {
    // 2D cases give ω_z only.
    let given = if D == 2 { &omega[2..] } else { &omega[..] };
    let text = rotating_wall_case(D, &format!("{given:?}"));
    let mut sim = build::<D>(&text, &[]);
    let w = vecd::norm(&omega);
    let axis = vecd::scale(&omega, 1.0 / w);
    let r_perp = |x: &Vector<D>| {
        let x3 = vecd::to3(x);
        vecd::norm(&vecd::sub(&x3, &vecd::scale(&axis, vecd::dot(&x3, &axis))))
    };
    let radii = |sim: &Simulation<D>| -> Vec<(u32, f64)> {
        let p = &sim.particles;
        let mut v: Vec<(u32, f64)> = (0..p.len())
            .filter(|&i| p.kind[i] == Kind::Wall)
            .map(|i| (p.id[i], r_perp(&p.x[i])))
            .collect();
        v.sort_by_key(|t| t.0);
        v
    };
    let r0 = radii(&sim);
    assert_eq!(r0.len(), 6usize.pow(D as u32));
    run_steps(&mut sim, 5);
    let p = &sim.particles;
    let mut worst = 0.0f64;
    for i in (0..p.len()).filter(|&i| p.kind[i] == Kind::Wall) {
        let r = r_perp(&p.x[i]);
        let expected: Vector<D> = vecd::from3(&vecd::cross(&omega, &vecd::to3(&p.x[i])));
        let speed = vecd::norm(&p.u[i]);
        assert!(
            (speed - w * r).abs() <= 1e-12 * w * 0.003,
            "speed {speed} vs |ω| r {}",
            w * r
        );
        worst = worst.max(vecd::norm(&vecd::sub(&p.u[i], &expected)));
    }
    assert!(worst < 1e-15, "wall velocity off ω × x by {worst}");
    for ((id0, a), (id1, b)) in r0.iter().zip(radii(&sim)) {
        assert_eq!(*id0, id1);
        assert!(
            (a - b).abs() < 1e-15,
            "distance to the axis changed {a} -> {b}"
        );
    }
}

// A rotating wall's particles move with u = ω × (x − c), so their speed is |ω| r⊥ (1e-12
// relative: rounding), and the exact rotation keeps r⊥ (1e-15 m) after 5 steps; 2D (clockwise)
// and 3D (tilted axis).
#[test]
fn rotating_wall_has_speed_omega_r() {
    check_rotating_wall::<2>([0.0, 0.0, -2.0]);
    check_rotating_wall::<3>([0.5, -1.0, 2.0]);
}

// Gravity along a periodic axis (a fluid layer sliding along a fixed periodic floor, from
// rest): the potential energy must follow the particles' unwrapped paths, so the energy
// budget stays continuous instead of jumping by ρ V g L each time a particle wraps. The
// known first-order symplectic-Euler term Δt g·(P − P0) is removed first (see the dam-break
// test), which leaves a residual far below one wrap's jump.
#[test]
fn energy_budget_is_continuous_across_periodic_wrapping() {
    let mut sim = build::<2>(
        COUETTE,
        &["gravity=[20.0, 0.0]", "block.1.velocity=[0.0, 0.0]"],
    );
    let e0 = sim.energies().mechanical();
    let (p0, _) = fluid_momentum(&sim);
    let g = sim.model.gravity;
    let dt = sim.model.dt;
    let jump = 1000.0 * sim.model.volume * 20.0 * 0.02;
    let mut worst: f64 = 0.0;
    for _ in 0..40 {
        let r = sim.step().expect("step");
        let (p, _) = fluid_momentum(&sim);
        let residual = r.energies.mechanical() + sim.dissipated_total
            - e0
            - dt * vecd::dot(&g, &vecd::sub(&p, &p0));
        worst = worst.max(residual.abs());
    }
    let wraps = sim.particles.unwrap.iter().filter(|u| u[0] != 0.0).count();
    assert!(
        wraps > 0,
        "the test must make particles cross the periodic boundary"
    );
    println!("periodic budget: {wraps} particles wrapped, worst residual {worst:.3e} J/m, one wrap would jump {jump:.3e}");
    // Observed 3.9e-5 (10 % of one jump; the implicit step's numerical dissipation) while 17
    // wraps without the fix would add 17 jumps.
    assert!(
        worst < 0.25 * jump,
        "budget residual {worst} vs wrap jump {jump}"
    );
}
