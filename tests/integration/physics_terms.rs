//! Generic checks of every term of the scheme (`physics::terms::{potentials, dissipations}`),
//! so that a new term is checked by being listed: each potential's force is −∇E (central
//! differences on a perturbed, compressed lattice with walls); each dissipation's assembled
//! part K reproduces its direct force (K U − b = −f(u), walls moving), V Uᵀ K U is its
//! dissipation rate, and K is symmetric positive semi-definite; the whole assembly is the sum
//! of all terms; the energies count every potential. Plus the pair kernels against the kernel.

// Index loops over the D components read like the formulas they check.
#![allow(clippy::needless_range_loop)]

use crate::common::*;
use mph::linalg::dense::Cholesky;
use mph::linalg::BlockCsr;
use mph::neighbor::{Grid, Neighbors};
use mph::particles::Particles;
use mph::physics::operators::strain;
use mph::physics::rheology;
use mph::physics::terms::{dissipations, potentials, total_dissipation_rate, State};
use mph::physics::{assemble, assemble_dissipation, Assembly, FluidIndex, Model, PairKernels};
use mph::vecd::Vector;

/// A fluid block of 8×6 (2D) or 5×5×5 (3D) particles on a wall floor and a left wall, with
/// gravity and all of λ, μ, κ and surface tension non-zero (the wall's σ differs from the
/// fluid's, and their wetting ratio is 0.6).
fn small_box(dim: usize) -> String {
    let v = |a: &str, b: &str, c: &str| {
        if dim == 2 {
            format!("[{a}, {b}]")
        } else {
            format!("[{a}, {b}, {c}]")
        }
    };
    let (fx, fy) = if dim == 2 {
        ("0.008", "0.006")
    } else {
        ("0.005", "0.005")
    };
    format!(
        r#"
dimension = {dim}
spacing = 1e-3
time_step = 1e-3
end_time = 1.0
gravity = {g}
wall_layers = 3

[[material]]
name = "fluid"
density = 1000.0
shear_viscosity = 10.0
bulk_viscosity = 1e4
bulk_modulus = 1e6
surface_tension = 0.07

[[material]]
name = "wall"
density = 1000.0
shear_viscosity = 10.0
bulk_viscosity = 1e4
bulk_modulus = 1e6
surface_tension = 0.03

[[wetting]]
materials = ["fluid", "wall"]
ratio = 0.6

[[block]]
kind = "fluid"
material = "fluid"
min = {zero}
max = {fmax}

[[block]]
kind = "wall"
material = "wall"
min = {floor_min}
max = {floor_max}

[[block]]
kind = "wall"
material = "wall"
min = {left_min}
max = {left_max}
"#,
        g = v("1.5", "-9.81", "0.7"),
        zero = v("0.0", "0.0", "0.0"),
        fmax = v(fx, fy, fx),
        floor_min = v("\"-t\"", "\"-t\"", "\"-t\""),
        floor_max = v(&format!("\"{fx}+t\""), "0.0", &format!("\"{fx}+t\"")),
        left_min = v("\"-t\"", "0.0", "\"-t\""),
        left_max = v("0.0", fy, &format!("\"{fx}+t\"")),
    )
}

/// Everything derived from positions: particles in cell order with their strain, the lists,
/// the pair kernels and the numbering of the unknowns (as the time step builds them).
struct Derived<const D: usize> {
    particles: Particles<D>,
    nbrs: Neighbors<D>,
    pairs: PairKernels<D>,
    fluid: FluidIndex,
}

impl<const D: usize> Derived<D> {
    fn new(model: &Model<D>, mut particles: Particles<D>) -> Self {
        let (rc, hp, wall_rc) = (
            model.coupling_radius(),
            model.kp.radius,
            model.wall_list_radius(),
        );
        let mut grid = Grid::default();
        let order = grid.build(&particles.x, rc, None).expect("grid").to_vec();
        particles.permute(&order);
        let mut nbrs = Neighbors::default();
        let kind = particles.kind.clone();
        nbrs.build(
            &grid,
            &particles.x,
            None,
            |i| {
                if kind[i].has_coupling_list() {
                    rc
                } else {
                    wall_rc
                }
            },
            hp,
        );
        let mut pairs = PairKernels::default();
        pairs.build(model, &nbrs, &particles.x);
        strain(model, &nbrs, &mut particles.strain);
        // The lagged viscoplastic μ of these velocities and pressures (nothing if Newtonian).
        rheology::update(model, &mut particles, &nbrs, &pairs);
        let mut fluid = FluidIndex::default();
        fluid.build(&particles);
        Self {
            particles,
            nbrs,
            pairs,
            fluid,
        }
    }

    fn state<'a>(&'a self, model: &'a Model<D>) -> State<'a, D> {
        State {
            model,
            particles: &self.particles,
            nbrs: &self.nbrs,
            pairs: &self.pairs,
        }
    }

    fn index_of(&self, id: u32) -> usize {
        self.particles.id.iter().position(|&i| i == id).expect("id")
    }
}

/// The small box with every particle jittered by up to ±0.15 l and the fluid compressed by
/// 3% towards its centre (so that the strain is positive inside), random velocities for all
/// particles (walls included: the terms do not assume rigid walls).
fn perturbed<const D: usize>(seed: u64) -> (Model<D>, Particles<D>) {
    perturbed_case::<D>(&small_box(D), seed)
}

/// The small box with a viscoplastic fluid: Herschel–Bulkley (shear thinning) with cohesion
/// and friction, so that the random velocities and pressures give μ_i spread over decades.
fn viscoplastic_box(dim: usize) -> String {
    let newtonian =
        "shear_viscosity = 10.0\nbulk_viscosity = 1e4\nbulk_modulus = 1e6\nsurface_tension = 0.07";
    let text = small_box(dim);
    assert!(text.contains(newtonian));
    text.replacen(
        newtonian,
        "viscosity = { model = \"herschel-bulkley\", consistency = 2.0, flow_index = 0.6, \
         yield_stress = 40.0, friction_angle = 25.0, regularisation = 300.0 }\n\
         bulk_viscosity = 1e4\nbulk_modulus = 1e6\nsurface_tension = 0.07",
        1,
    )
}

fn perturbed_case<const D: usize>(text: &str, seed: u64) -> (Model<D>, Particles<D>) {
    let sim = build::<D>(text, &[]);
    let l = sim.model.spacing;
    let mut p = sim.particles.clone();
    let mut rng = Rng::new(seed);
    let centre = 0.0025;
    for i in 0..p.len() {
        for k in 0..D {
            if p.kind[i].is_unknown() {
                p.x[i][k] = centre + 0.97 * (p.x[i][k] - centre);
            }
            p.x[i][k] += 0.15 * l * rng.symmetric();
            p.u[i][k] = 0.01 * rng.symmetric();
        }
        // Pressures of both signs: the friction term only takes compression.
        p.pressure[i] = 2e3 * rng.symmetric();
    }
    (sim.model.clone(), p)
}

fn check_potential_gradients<const D: usize>(seed: u64) {
    let (model, p) = perturbed::<D>(seed);
    let base = Derived::new(&model, p.clone());
    let h = 1e-6 * model.spacing;
    let mut rng = Rng::new(seed + 7);
    // A sample of fluid and wall particles, by id.
    let ids: Vec<u32> = (0..12)
        .map(|_| (rng.uniform() * p.len() as f64) as u32)
        .collect();
    for term in potentials::<D>() {
        let mut f = vec![[0.0; D]; p.len()];
        term.add_force(&base.state(&model), &mut f);
        let scale = f
            .iter()
            .flat_map(|v| v.iter())
            .fold(0.0f64, |m, v| m.max(v.abs()))
            * model.volume;
        assert!(scale > 0.0, "{}: no force at all", term.name());
        let mut worst = 0.0f64;
        for &id in &ids {
            for k in 0..D {
                let energy_at = |dx: f64| {
                    let mut q = p.clone();
                    let i = q.id.iter().position(|&j| j == id).expect("id");
                    q.x[i][k] += dx;
                    let d = Derived::new(&model, q);
                    term.energy(&d.state(&model))
                };
                let fd = -(energy_at(h) - energy_at(-h)) / (2.0 * h);
                let force = model.volume * f[base.index_of(id)][k];
                worst = worst.max((fd - force).abs() / scale);
            }
        }
        println!("{D}D {}: |F + ∂E/∂x| ≤ {worst:.2e} of max |F|", term.name());
        // Central differences of a piecewise-quadratic kernel with h = 1e-6 l: rounding only.
        assert!(worst < 1e-6, "{D}D {}: F ≠ −∇E ({worst})", term.name());
    }
}

// Each potential's force is minus the gradient of its energy (central differences with
// δ = 1e-6 l on 12 particles, fluid and wall, every component), within 1e-6 of max |F|.
#[test]
fn potential_forces_are_minus_energy_gradients() {
    check_potential_gradients::<2>(1);
    check_potential_gradients::<3>(2);
}

/// Dense matrix of a block CSR (small systems only).
fn dense<const D: usize>(a: &BlockCsr<D>) -> Vec<f64> {
    let n = a.scalar_rows();
    let mut out = vec![0.0; n * n];
    for (r, c, v) in a.scalar_triplets() {
        out[r * n + c] += v;
    }
    out
}

fn fluid_part<const D: usize>(fluid: &FluidIndex, f: &[Vector<D>]) -> Vec<f64> {
    fluid.particle.iter().flat_map(|&p| f[p as usize]).collect()
}

fn check_dissipations<const D: usize>(seed: u64) {
    check_dissipations_of::<D>(&small_box(D), seed);
}

fn check_dissipations_of<const D: usize>(text: &str, seed: u64) {
    let (model, p) = perturbed_case::<D>(text, seed);
    let d = Derived::new(&model, p);
    let s = d.state(&model);
    let u = d.particles.u.clone();
    let x = fluid_part(&d.fluid, &u);
    // The same velocities with the walls at rest.
    let mut u0 = u.clone();
    for (i, v) in u0.iter_mut().enumerate() {
        if !d.particles.kind[i].is_unknown() {
            *v = [0.0; D];
        }
    }
    let mut total_rate = 0.0;
    for term in dissipations::<D>() {
        let mut asm = Assembly::default();
        assemble_dissipation(term, &s, &d.fluid, &mut asm);
        let k = &asm.matrix;

        // K U − b = −f(u): the assembled part (matrix and the pull of the moving walls on b)
        // is the direct operator.
        let ku = matvec(k, &x);
        let mut f = vec![[0.0; D]; u.len()];
        term.add_force(&s, &u, &mut f);
        let f = fluid_part(&d.fluid, &f);
        let scale = max_abs(&ku).max(max_abs(&asm.rhs));
        assert!(scale > 0.0, "{}: empty contribution", term.name());
        let err = ku
            .iter()
            .zip(&asm.rhs)
            .zip(&f)
            .map(|((a, b), f)| (a - b + f).abs())
            .fold(0.0, f64::max);

        // V Uᵀ K U = 2R(u) with the walls at rest.
        let rate = term.dissipation_rate(&s, &u0);
        let quad = model.volume * dot(&x, &ku);
        total_rate += rate;

        // Symmetric, and K + δI positive definite for δ = 1e-10 max|K|: K is PSD.
        let asym = k.asymmetry();
        let n = k.scalar_rows();
        let mut a = dense(k);
        let kmax = max_abs(&a);
        for i in 0..n {
            a[i * n + i] += 1e-10 * kmax;
        }
        let psd = Cholesky::factor(a, n);
        println!(
            "{D}D {}: |KU − b + f| {:.2e} of max, V UᵀKU vs 2R {:.2e}, asymmetry {asym:.2e}, \
             {n} unknowns",
            term.name(),
            err / scale,
            (quad - rate).abs() / rate
        );
        assert!(err < 1e-10 * scale, "{}: K U − b ≠ −f ({err})", term.name());
        assert!(
            rate > 0.0 && (quad - rate).abs() < 1e-10 * rate,
            "{}: rate",
            term.name()
        );
        assert!(asym < 1e-12, "{}: asymmetry {asym}", term.name());
        assert!(psd.is_ok(), "{}: not PSD: {:?}", term.name(), psd.err());
    }
    // The step's dissipated energy is the sum of the terms' rates.
    let all = total_dissipation_rate(&s, &u0);
    assert!(
        (all - total_rate).abs() < 1e-12 * all,
        "{all} vs {total_rate}"
    );
}

// Each dissipation: assembled K U − b equals the direct −f(u) with moving walls (1e-10 of
// max |KU|, |b|), V UᵀKU equals its dissipation rate with walls at rest (1e-10 relative),
// K is symmetric (1e-12) and PSD (Cholesky of K + 1e-10 max|K| I); the total rate is the
// sum of the terms' rates.
#[test]
fn dissipation_contributions_match_their_direct_operators() {
    check_dissipations::<2>(3);
    check_dissipations::<3>(4);
}

// The same checks with a viscoplastic fluid (lagged μ_i from these velocities and pressures):
// K_μ with per-particle μ stays symmetric PSD and 2R ≥ 0 matches V UᵀKU. The μ_i must really
// be spread (a constant μ would not exercise the per-particle path).
#[test]
fn viscoplastic_dissipation_matches_its_direct_operator() {
    fn spread<const D: usize>(seed: u64) {
        let (model, p) = perturbed_case::<D>(&viscoplastic_box(D), seed);
        let d = Derived::new(&model, p);
        let mu: Vec<f64> = (0..d.particles.len())
            .filter(|&i| d.particles.kind[i].is_unknown())
            .map(|i| d.particles.viscosity[i])
            .collect();
        let (lo, hi) = mu
            .iter()
            .fold((f64::MAX, 0.0f64), |(a, b), &m| (a.min(m), b.max(m)));
        println!("{D}D viscoplastic μ_i in [{lo:.3e}, {hi:.3e}]");
        assert!(lo > 0.0 && hi > 3.0 * lo, "μ_i not spread: [{lo}, {hi}]");
    }
    spread::<2>(13);
    spread::<3>(14);
    check_dissipations_of::<2>(&viscoplastic_box(2), 13);
    check_dissipations_of::<3>(&viscoplastic_box(3), 14);
}

fn check_whole_system<const D: usize>(seed: u64) {
    let (model, p) = perturbed::<D>(seed);
    let d = Derived::new(&model, p);
    let s = d.state(&model);
    let mut asm = Assembly::default();
    assemble(&s, &d.fluid, &mut asm);
    // Any U: A U − b = (ρ/Δt)(U − u) − Σ_potentials f − Σ_dissipations f(U, walls' u).
    let mut rng = Rng::new(seed + 11);
    let x = rng.vector(d.fluid.rows() * D, 0.02);
    let mut v = d.particles.u.clone();
    for (r, &pi) in d.fluid.particle.iter().enumerate() {
        v[pi as usize] = std::array::from_fn(|k| x[r * D + k]);
    }
    let mut f = vec![[0.0; D]; v.len()];
    for t in potentials::<D>() {
        t.add_force(&s, &mut f);
    }
    for t in dissipations::<D>() {
        t.add_force(&s, &v, &mut f);
    }
    let ax = matvec(&asm.matrix, &x);
    let mut worst = 0.0f64;
    for (r, &pi) in d.fluid.particle.iter().enumerate() {
        let pi = pi as usize;
        let mass = model.material(&d.particles, pi).density / model.dt;
        for k in 0..D {
            let direct = mass * (x[r * D + k] - d.particles.u[pi][k]) - f[pi][k];
            worst = worst.max((ax[r * D + k] - asm.rhs[r * D + k] - direct).abs());
        }
    }
    let scale = max_abs(&ax).max(max_abs(&asm.rhs));
    println!("{D}D whole system: {:.2e} of max(|AU|, |b|)", worst / scale);
    assert!(worst < 1e-10 * scale, "A U − b misses a term: {worst}");
}

// The assembled system is inertia plus every listed term, nothing more or less (a term
// listed in terms::{potentials, dissipations} but not assembled fails here): 1e-10.
#[test]
fn assembly_is_the_sum_of_all_terms() {
    check_whole_system::<2>(5);
    check_whole_system::<3>(6);
}

// The mechanical energy of the budget is kinetic plus every listed potential (1e-12).
#[test]
fn energies_count_every_potential() {
    let sim = build::<2>(&small_box(2), &[]);
    let s = sim.state();
    let e = sim.energies();
    let sum: f64 = potentials::<2>().iter().map(|t| t.energy(&s)).sum();
    let rest = e.mechanical() - e.kinetic;
    assert!(sum != 0.0);
    assert!((rest - sum).abs() <= 1e-12 * sum.abs(), "{rest} vs {sum}");
}

// The pair kernels hold |w'(r, h_p)| of every entry within h_p exactly as the kernel gives
// it, and C[m,m] = Σ_j C[m,j].
#[test]
fn pair_kernels_are_the_kernel_values() {
    let (model, p) = perturbed::<3>(8);
    let d = Derived::new(&model, p);
    assert_eq!(d.pairs.dwp.len(), d.nbrs.r.len());
    for (e, &r) in d.nbrs.r.iter().enumerate() {
        assert!(r < model.kp.radius);
        assert_eq!(d.pairs.dwp[e], model.kp.dw(r).abs());
    }
    for m in 0..d.particles.len() {
        let mut g = [0.0; 3];
        for e in d.nbrs.pressure_range(m) {
            for k in 0..3 {
                g[k] += d.pairs.c(&d.nbrs, &d.particles.x, m, e)[k];
            }
        }
        assert_eq!(g, d.pairs.c_self[m]);
    }
}
