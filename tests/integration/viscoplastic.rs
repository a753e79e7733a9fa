//! The viscoplastic viscosity (docs/method.md §4.5, `physics::rheology`): its case keys and
//! their errors, the strain rate of imposed linear fields on a lattice against the exact γ̇,
//! the Mohr–Coulomb yield stress from the smoothed pressure, the Newtonian limit bit for bit,
//! the matrix-free operator reading the lagged μ, and restart bits of a viscoplastic run.

// Index loops over the D components read like the formulas they check.
#![allow(clippy::needless_range_loop)]

use crate::common::*;
use mph::case::parse_case;
use mph::kernel::for_each_lattice_distance;
use mph::linalg::LinearOperator;
use mph::physics::matrix_free::PairOperator;
use mph::physics::rheology;
use mph::simulation::Simulation;

/// A 2D column of viscoplastic fluid (10 × 10 particles) on a floor, against a left wall.
fn column(viscosity: &str) -> String {
    format!(
        r#"
dimension = 2
spacing = 1e-3
time_step = 1e-3
end_time = 0.02
output_interval = 0.005
gravity = [0.0, -10.0]

[solver]
method = "sa-cheb-mgcg"

[[material]]
name = "paste"
density = 1000.0
{viscosity}
bulk_viscosity = 1e4
bulk_modulus = 1e6

[[material]]
name = "wall"
density = 1000.0
shear_viscosity = 5.0
bulk_viscosity = 1e4
bulk_modulus = 1e6

[[block]]
kind = "fluid"
material = "paste"
min = [0.0, 0.0]
max = [0.01, 0.01]

[[block]]
kind = "wall"
material = "wall"
min = ["-t", "-t"]
max = ["0.03+t", 0.0]

[[block]]
kind = "wall"
material = "wall"
min = ["-t", 0.0]
max = [0.0, 0.02]
"#
    )
}

const BINGHAM: &str = "viscosity = { model = \"herschel-bulkley\", consistency = 1.0, \
     yield_stress = 20.0, friction_angle = 10.0, regularisation = 100.0 }";

// --- case input ------------------------------------------------------------------------

fn error_key(viscosity: &str) -> (Option<String>, String) {
    match parse_case(&column(viscosity), "paste.toml", &[]) {
        Ok(_) => panic!("expected an error for {viscosity}"),
        Err(e) => {
            assert_eq!(e.file, "paste.toml");
            (e.key.clone(), e.to_string())
        }
    }
}

// Every bad viscosity names its key (material 0 is the paste).
#[test]
fn bad_viscosity_input_names_the_key() {
    let hb = |rest: &str| format!("viscosity = {{ model = \"herschel-bulkley\", {rest} }}");
    let cases = [
        (hb("consistency = -1.0"), "material.0.viscosity.consistency"),
        (
            hb("consistency = 1.0, flow_index = 0.0"),
            "material.0.viscosity.flow_index",
        ),
        (
            hb("consistency = 1.0, yield_stress = -3.0, regularisation = 1.0"),
            "material.0.viscosity.yield_stress",
        ),
        (
            hb("consistency = 1.0, friction_angle = 90.0, regularisation = 1.0"),
            "material.0.viscosity.friction_angle",
        ),
        (
            hb("consistency = 1.0, friction_angle = -5.0, regularisation = 1.0"),
            "material.0.viscosity.friction_angle",
        ),
        (
            hb("consistency = 1.0, yield_stress = 10.0"),
            "material.0.viscosity.regularisation",
        ),
        (
            hb("consistency = 1.0, friction_angle = 30.0, regularisation = 0.0"),
            "material.0.viscosity.regularisation",
        ),
        (
            format!("shear_viscosity = 3.0\n{}", hb("consistency = 1.0")),
            "material.0.viscosity",
        ),
        (String::new(), "material.0.shear_viscosity"),
    ];
    for (text, key) in cases {
        let (got, message) = error_key(&text);
        assert_eq!(got.as_deref(), Some(key), "{text:?}: {message}");
    }
    // Unknown models and parameters are refused by the parser, naming the table.
    let (got, message) = error_key("viscosity = { model = \"bingham\", consistency = 1.0 }");
    assert!(
        got.as_deref()
            .unwrap_or("")
            .starts_with("material.0.viscosity"),
        "{message}"
    );
    let (got, message) = error_key(&hb("consistency = 1.0, yield = 3.0"));
    assert!(
        got.as_deref()
            .unwrap_or("")
            .starts_with("material.0.viscosity"),
        "{message}"
    );
    // Both spellings of the model name are accepted.
    for name in ["herschel-bulkley", "herschel_bulkley"] {
        let text = column(&format!(
            "viscosity = {{ model = \"{name}\", consistency = 2.0, flow_index = 0.5 }}"
        ));
        parse_case(&text, "ok.toml", &[]).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

// The resolved case (case.toml of a run) keeps the model and loads back equal.
#[test]
fn resolved_case_round_trips_the_viscosity_table() {
    let case = parse_case(&column(BINGHAM), "paste.toml", &[]).expect("case");
    let again = parse_case(&case.to_toml_string(), "case.toml", &[]).expect("resolved");
    assert_eq!(case, again);
    assert!(case.to_toml_string().contains("herschel-bulkley"));
}

// --- the strain rate ---------------------------------------------------------------------

/// (1/d) Σ_lattice r |w'(r, h_p)|: what D_i gives for u = G x, per unit of sym(G).
fn lattice_factor<const D: usize>(sim: &Simulation<D>) -> f64 {
    let kp = sim.model.kp;
    let mut sum = 0.0;
    for_each_lattice_distance(D, sim.model.spacing, kp.radius, |r| {
        sum += r * kp.dw(r).abs()
    });
    sum / D as f64
}

/// A block of fluid alone (no walls, no gravity): 14² or 9³ particles.
fn lattice_block(dim: usize) -> String {
    let v = if dim == 2 {
        "0.014, 0.014"
    } else {
        "0.009, 0.009, 0.009"
    };
    let zero = if dim == 2 {
        "0.0, 0.0"
    } else {
        "0.0, 0.0, 0.0"
    };
    format!(
        r#"
dimension = {dim}
spacing = 1e-3
time_step = 1e-3
end_time = 1.0
gravity = [{zero}]

[[material]]
name = "paste"
density = 1000.0
viscosity = {{ model = "herschel-bulkley", consistency = 1.0, yield_stress = 5.0, friction_angle = 30.0, regularisation = 10.0 }}
bulk_viscosity = 1.0
bulk_modulus = 1.0

[[block]]
kind = "fluid"
material = "paste"
min = [{zero}]
max = [{v}]
"#
    )
}

/// Particles at least `reach` inside the block [0, L]^d.
fn interior<const D: usize>(sim: &Simulation<D>, reach: f64) -> Vec<usize> {
    let hi = sim
        .particles
        .x
        .iter()
        .flat_map(|x| x.iter().copied())
        .fold(0.0f64, f64::max)
        + 0.5 * sim.model.spacing;
    (0..sim.particles.len())
        .filter(|&i| {
            sim.particles.x[i]
                .iter()
                .all(|&c| c > reach && c < hi - reach)
        })
        .collect()
}

fn check_linear_fields<const D: usize>() {
    let mut sim = build::<D>(&lattice_block(D), &[]);
    let factor = lattice_factor(&sim);
    println!("{D}D lattice factor of D_i at h_p: {factor:.6}");
    assert!((factor - 1.0).abs() < 0.02, "{factor}");
    let inside = interior(&sim, sim.model.kp.radius);
    assert!(inside.len() >= 4, "{} interior particles", inside.len());
    // Simple shear, pure (incompressible) extension, and a general gradient.
    let mut fields: Vec<[[f64; D]; D]> = Vec::new();
    let mut shear = [[0.0; D]; D];
    shear[0][1] = 3.0;
    fields.push(shear);
    let mut ext = [[0.0; D]; D];
    ext[0][0] = 2.0;
    ext[1][1] = -2.0;
    fields.push(ext);
    let mut rng = Rng::new(5);
    fields.push(std::array::from_fn(|_| {
        std::array::from_fn(|_| rng.symmetric())
    }));
    for g in fields {
        for i in 0..sim.particles.len() {
            let x = sim.particles.x[i];
            sim.particles.u[i] = std::array::from_fn(|a| (0..D).map(|b| g[a][b] * x[b]).sum());
        }
        rheology::update(&sim.model, &mut sim.particles, &sim.nbrs, &sim.pairs);
        let sym: f64 = (0..D)
            .flat_map(|a| (0..D).map(move |b| (a, b)))
            .map(|(a, b)| (0.5 * (g[a][b] + g[b][a])).powi(2))
            .sum();
        let exact = (2.0 * sym).sqrt();
        for &i in &inside {
            let got = sim.particles.strain_rate[i];
            assert!(
                (got - factor * exact).abs() < 1e-10 * exact,
                "{D}D particle {i}: γ̇ {got} vs {factor} × {exact}"
            );
        }
        // A uniform translation has no strain rate anywhere; a rigid rotation none inside
        // (near the surface the one-sided neighbourhood is not isotropic).
        for (spin, on) in [
            (0.0, (0..sim.particles.len()).collect()),
            (2.0, inside.clone()),
        ] {
            for i in 0..sim.particles.len() {
                let x = sim.particles.x[i];
                sim.particles.u[i] = std::array::from_fn(|a| match a {
                    0 => 0.3 - spin * x[1],
                    1 => -0.1 + spin * x[0],
                    _ => 0.7,
                });
            }
            rheology::update(&sim.model, &mut sim.particles, &sim.nbrs, &sim.pairs);
            let worst = on
                .iter()
                .map(|&i: &usize| sim.particles.strain_rate[i])
                .fold(0.0f64, f64::max);
            assert!(
                worst < 1e-12,
                "{D}D rigid motion (ω = {spin}): γ̇ up to {worst}"
            );
        }
    }
}

// γ̇_i = √(2 D_i:D_i) of u = G x equals the exact √(2 sym G : sym G) times the lattice factor
// (1/d) Σ r|w'(r, h_p)| (computed here from the kernel; within 2% of 1) to 1e-10 on interior
// particles, for shear, extension and a random G in 2D and 3D; zero for a translation, and
// for a rotation inside.
#[test]
fn strain_rate_of_linear_fields_on_a_lattice() {
    check_linear_fields::<2>();
    check_linear_fields::<3>();
}

// τ_y = c + tan φ · max(p̄, 0): for a linear pressure field the smoothed p̄ of an interior
// particle is its own p (symmetric weights), so τ_y follows p exactly, and is c where p < 0;
// μ is the law at (γ̇, τ_y).
#[test]
fn yield_stress_follows_the_smoothed_compressive_pressure() {
    let mut sim = build::<2>(&lattice_block(2), &[]);
    let (c, tan_phi) = (5.0, 30f64.to_radians().tan());
    for i in 0..sim.particles.len() {
        let y = sim.particles.x[i][1];
        sim.particles.pressure[i] = 4e5 * (y - 0.006);
        sim.particles.u[i] = [0.5 * y, 0.0];
    }
    rheology::update(&sim.model, &mut sim.particles, &sim.nbrs, &sim.pairs);
    let rh = sim.model.materials[0].rheology.expect("viscoplastic");
    let inside = interior(&sim, sim.model.kp.radius);
    let (mut tension, mut compression) = (0, 0);
    for &i in &inside {
        let p = sim.particles.pressure[i];
        let want = c + tan_phi * p.max(0.0);
        let got = sim.particles.yield_stress[i];
        assert!(
            (got - want).abs() < 1e-9 * want,
            "τ_y {got} vs {want} at p = {p}"
        );
        let mu = rh.viscosity(sim.particles.strain_rate[i], got);
        assert_eq!(sim.particles.viscosity[i], mu);
        if p < 0.0 {
            tension += 1;
        } else if p > 0.0 {
            compression += 1;
        }
    }
    assert!(tension > 0 && compression > 0);
}

// The smoothing takes fluid neighbours only: a wall at an absurd pressure next to the paste
// changes no fluid particle's yield stress.
#[test]
fn yield_stress_ignores_wall_pressures() {
    let mut sim = build::<2>(&column(BINGHAM), &[]);
    let fluid: Vec<usize> = (0..sim.particles.len())
        .filter(|&i| sim.particles.kind[i].is_unknown())
        .collect();
    for &i in &fluid {
        sim.particles.pressure[i] = 100.0;
    }
    let mut before = sim.particles.clone();
    rheology::update(&sim.model, &mut before, &sim.nbrs, &sim.pairs);
    for i in 0..sim.particles.len() {
        if !sim.particles.kind[i].is_unknown() {
            sim.particles.pressure[i] = 1e12;
        }
    }
    rheology::update(&sim.model, &mut sim.particles, &sim.nbrs, &sim.pairs);
    for &i in &fluid {
        assert_eq!(sim.particles.yield_stress[i], before.yield_stress[i]);
        let want = 20.0 + 10f64.to_radians().tan() * 100.0;
        assert!((sim.particles.yield_stress[i] - want).abs() < 1e-12 * want);
    }
}

// --- the whole step ----------------------------------------------------------------------

// n = 1 and no yield stress is Newtonian with μ = K: the same bits, step after step.
#[test]
fn newtonian_limit_gives_the_newtonian_bits() {
    let mut newtonian = build::<2>(&column("shear_viscosity = 7.0"), &[]);
    let mut hb = build::<2>(
        &column("viscosity = { model = \"herschel-bulkley\", consistency = 7.0 }"),
        &[],
    );
    for _ in 0..8 {
        let a = newtonian.step().expect("step");
        let b = hb.step().expect("step");
        assert_eq!(a.solve.iterations, b.solve.iterations);
    }
    assert_eq!(newtonian.particles.x, hb.particles.x);
    assert_eq!(newtonian.particles.u, hb.particles.u);
    assert_eq!(newtonian.particles.pressure, hb.particles.pressure);
    assert!(
        newtonian.particles.viscosity.is_empty(),
        "no fields without a model"
    );
    assert!(hb.particles.viscosity.iter().all(|&m| m == 7.0 || m == 5.0));
}

// The matrix-free operator reads the same per-particle μ as the assembly: A_mf x = A x on a
// viscoplastic state whose μ_i spread over decades.
#[test]
fn matrix_free_operator_reads_the_lagged_viscosity() {
    let mut sim = build::<2>(&column(BINGHAM), &["solver.operator=assembled"]);
    run_steps(&mut sim, 5);
    sim.prepare_step().expect("prepared");
    let fluid_mu: Vec<f64> = sim
        .fluid
        .particle
        .iter()
        .map(|&p| sim.particles.viscosity[p as usize])
        .collect();
    let (lo, hi) = fluid_mu
        .iter()
        .fold((f64::MAX, 0.0f64), |(a, b), &m| (a.min(m), b.max(m)));
    println!("μ_i in [{lo:.3e}, {hi:.3e}]");
    assert!(hi > 10.0 * lo, "μ_i not spread: [{lo}, {hi}]");
    let a = &sim.assembly.matrix;
    let op = PairOperator::new(&sim.state(), &sim.fluid, sim.domain.as_ref());
    let n = a.scalar_rows();
    let x = Rng::new(3).vector(n, 1.0);
    let want = matvec(a, &x);
    let mut got = vec![0.0; n];
    op.apply(&x, &mut got);
    let diff: Vec<f64> = got.iter().zip(&want).map(|(a, b)| a - b).collect();
    let rel = norm(&diff) / (frobenius(a) * norm(&x));
    assert!(rel < 1e-12, "A_mf x differs from A x: {rel:e}");
}

// A viscoplastic run restarted from its checkpoint gives the bits of the uninterrupted run:
// steps.csv (timing columns aside) and the last frame, μ, γ̇ and τ_y included.
#[test]
fn restart_of_a_viscoplastic_run_gives_the_same_bits() {
    let dir = temp_dir("viscoplastic", "restart");
    std::fs::create_dir_all(&dir).expect("temp dir");
    let case = dir.join("paste.toml");
    std::fs::write(&case, column(BINGHAM)).expect("write case");
    let full = dir.join("full");
    let o = mph(&[
        "run",
        case.to_str().unwrap(),
        "--out",
        full.to_str().unwrap(),
        "--quiet",
        "--checkpoint-interval",
        "0.01",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let resumed = dir.join("resumed");
    let o = mph(&[
        "run",
        "--restart",
        full.join("checkpoint_000010.mphckpt").to_str().unwrap(),
        "--out",
        resumed.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let rows = |d: &std::path::Path| -> Vec<String> {
        let text = std::fs::read_to_string(d.join("steps.csv")).expect("steps.csv");
        let mut lines = text.lines();
        let header: Vec<&str> = lines.next().expect("header").split(',').collect();
        let keep: Vec<usize> = (0..header.len())
            .filter(|&k| !header[k].ends_with("_seconds"))
            .collect();
        lines
            .map(|l| {
                let f: Vec<&str> = l.split(',').collect();
                keep.iter().map(|&k| f[k]).collect::<Vec<_>>().join(",")
            })
            .filter(|l| l.split(',').next().and_then(|s| s.parse::<usize>().ok()) > Some(10))
            .collect()
    };
    let (a, b) = (rows(&full), rows(&resumed));
    assert_eq!(a.len(), 10);
    assert_eq!(a, b);
    let frame = |d: &std::path::Path| {
        mph::io::vtk::read_vtu(&d.join("frames/particles_000020.vtu")).expect("frame")
    };
    let (fa, fb) = (frame(&full), frame(&resumed));
    for name in ["velocity", "viscosity", "strain_rate", "yield_stress"] {
        let (va, _) = fa.array(name).unwrap_or_else(|| panic!("no {name}"));
        let (vb, _) = fb.array(name).expect("array");
        assert_eq!(va, vb, "{name}");
    }
}

// --- mph import ----------------------------------------------------------------------------

const DATA: &str = "cases/mph_implicit/dam_break_2d.data";
const GRID: &str = "cases/mph_implicit/dam_break_2d.grid";

/// The shipped .data with `ShearViscosity` replaced by `lines`.
fn hbp_data(dir: &std::path::Path, lines: &str) -> std::path::PathBuf {
    let data = std::fs::read_to_string(DATA).expect("data");
    let newtonian = "ShearViscosity      10.0   10.0   10.0   10.0";
    assert!(data.contains(newtonian));
    let path = dir.join("hbp.data");
    std::fs::write(&path, data.replace(newtonian, lines)).expect("write");
    path
}

// The reference code's HBP keys (4 values, one per type, in place of ShearViscosity) become
// a Herschel–Bulkley table for the viscoplastic type and `shear_viscosity = K` for a type
// with n = 1, c = φ = 0; the case builds with that rheology (φ as tan φ).
#[test]
fn import_maps_the_hbp_keys() {
    let dir = temp_dir("viscoplastic", "import");
    std::fs::create_dir_all(&dir).expect("dir");
    let data = hbp_data(
        &dir,
        "PseudoplasticFlowBehaviorIndexN     0.8  1.0  1.0  1.0\n\
         PseudoplasticFlowConsistencyIndexK  3.0  1.0  10.0 10.0\n\
         PapanastasiouRegularizationIndexM   200  0.0  0.0  0.0\n\
         MohrCoulombInterceptC               25.0 0.0  0.0  0.0\n\
         MohrCoulombFrictionAnglePhi         20.0 0.0  0.0  0.0",
    );
    let s = mph::cli::import::import(&data, std::path::Path::new(GRID), &dir.join("out"))
        .expect("import");
    let case = mph::case::load_case(&s.case_path, &[]).expect("load");
    let paste = &case.materials[0];
    assert_eq!(paste.shear_viscosity, None);
    assert_eq!(
        paste.viscosity,
        Some(mph::case::ViscositySpec::HerschelBulkley {
            consistency: 3.0,
            flow_index: 0.8,
            yield_stress: 25.0,
            friction_angle: 20.0,
            regularisation: 200.0,
        })
    );
    assert_eq!(case.materials[1].shear_viscosity, Some(10.0));
    assert_eq!(case.materials[1].viscosity, None);
    let sim = mph::setup::build_simulation::<2>(&case, "hbp").expect("build");
    let rh = sim.model.materials[0].rheology.expect("viscoplastic");
    assert_eq!(rh.cohesion, 25.0);
    assert!((rh.friction - 20f64.to_radians().tan()).abs() < 1e-15);
    assert!(sim.model.materials[1].rheology.is_none());
}

// Bad HBP input stops the import with the .data key, its line and the type named.
#[test]
fn import_refuses_bad_hbp_keys() {
    let dir = temp_dir("viscoplastic", "import-bad");
    std::fs::create_dir_all(&dir).expect("dir");
    let k = "PseudoplasticFlowConsistencyIndexK  3.0  1.0  10.0 10.0";
    let cases = [
        (
            format!("{k}\nMohrCoulombInterceptC 25.0 0.0 0.0 0.0"),
            "PapanastasiouRegularizationIndexM",
        ),
        (
            format!("{k}\nPseudoplasticFlowBehaviorIndexN 0.0 1.0 1.0 1.0"),
            "PseudoplasticFlowBehaviorIndexN",
        ),
        (
            format!("{k}\nMohrCoulombFrictionAnglePhi 95 0 0 0\nPapanastasiouRegularizationIndexM 1 1 1 1"),
            "MohrCoulombFrictionAnglePhi",
        ),
        (
            format!("{k}\nShearViscosity 1.0 1.0 1.0 1.0"),
            "ShearViscosity",
        ),
    ];
    for (lines, key) in cases {
        let data = hbp_data(&dir, &lines);
        let err = mph::cli::import::import(&data, std::path::Path::new(GRID), &dir.join("out"))
            .err()
            .unwrap_or_else(|| panic!("{lines}: imported"));
        let text = err.to_string();
        assert!(
            text.contains(key) && text.contains("hbp.data"),
            "{key}: {text}"
        );
        if key != "ShearViscosity" {
            assert!(text.contains("type 0"), "{text}");
        }
    }
}

// --- validation: the viscoplastic channels ---------------------------------------------------

// Bingham and power-law Poiseuille at 10 and 20 across: steady, the error against the
// analytic profile falls with l, and against the effective analytic profile (the Newtonian
// channel's wall slip and lattice factor) it is within the `mph validate` bounds (4 l/H
// Bingham, 1 l/H power law). A Newtonian fluid in the Bingham channel (τ_y = 0) would be
// 2.8 times faster at the centre and fail the Bingham bound.
#[test]
fn viscoplastic_channels_converge_to_the_analytic_profiles() {
    use mph::validation::viscoplastic::{run_viscoplastic, ViscoplasticFlow};
    for (flow, per_l) in [
        (ViscoplasticFlow::Bingham, 4.0),
        (ViscoplasticFlow::PowerLaw, 1.0),
    ] {
        let a = run_viscoplastic(flow, 10, &[]).expect("run");
        let b = run_viscoplastic(flow, 20, &[]).expect("run");
        println!(
            "{flow:?}: error {:.4} → {:.4}, effective {:.4} → {:.4}, plug {:.3} → {:.3}",
            a.error,
            b.error,
            a.error_effective,
            b.error_effective,
            a.measured_plug,
            b.measured_plug
        );
        for r in [&a, &b] {
            assert!(r.steady_change < 1e-3, "{flow:?}: not steady");
            assert!(
                r.error_effective < per_l / r.across as f64,
                "{flow:?} at {}: {}",
                r.across,
                r.error_effective
            );
        }
        assert!(b.error < 0.7 * a.error, "{flow:?}: error does not fall");
    }
    let newtonian = run_viscoplastic(
        ViscoplasticFlow::Bingham,
        20,
        &["material.0.viscosity.yield_stress=0".to_string()],
    )
    .expect("run");
    let bingham_bound = 4.0 / 20.0;
    let reference = mph::validation::viscoplastic::bingham_poiseuille(
        0.0,
        0.005 + 0.64 * 0.0005,
        1000.0,
        10.0 * mph::validation::analytic::lattice_viscosity_factor(2, 3.5),
        2.0 * mph::validation::analytic::lattice_viscosity_factor(2, 3.5),
    );
    let umax = newtonian.profile.iter().map(|p| p.1).fold(0.0, f64::max);
    assert!(
        (umax - reference).abs() / reference > bingham_bound,
        "a Newtonian fluid passes the Bingham check: {umax} vs {reference}"
    );
}

// --- validation: the slump's final-surface measurement ---------------------------------------

/// A particle layer built on a rest profile `h(x)` against a wall at x = 0: columns at
/// (k + ½) l, each filled from the floor with as many particles as round(h/l), every particle
/// shifted by a deterministic ±0.2 l in x and y (a disordered surface, not a lattice).
fn layer_on(h: impl Fn(f64) -> f64, l: f64, columns: usize) -> Vec<(f64, f64)> {
    let mut points = Vec::new();
    let mut seed = 12345u64;
    let mut jitter = || {
        seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        0.4 * l * (((seed >> 11) as f64) / ((1u64 << 53) as f64) - 0.5)
    };
    for k in 0..columns {
        let x = (k as f64 + 0.5) * l;
        let n = (h(x) / l).round() as usize;
        for j in 0..n {
            let y = (j as f64 + 0.5) * l;
            points.push((x + jitter(), y + jitter()));
        }
    }
    points
}

// The slump's surface measurement recovers the law from a layer built on it: the front to
// within l, the surface within 0.6 l RMS over h ≥ 3 l, and a = τ_y/(ρg) of the least-squares
// fit of h² to within 6 %. A layer built on a law with 1.5 a (a heap held by a 50 % stronger
// yield stress) is 1.5 a by the fit and far from the law with a; a wedge of the same volume
// and front (a friction-held heap) is far from it too.
#[test]
fn slump_profile_measurement_recovers_the_shallow_layer_law() {
    use mph::validation::viscoplastic::{measure_slump_profile, slump_law};
    let (l, a, front): (f64, f64, f64) = (5.0e-3, 5.0e-3, 0.3);
    let columns = (front / l).round() as usize;
    let on_law = layer_on(|x| slump_law(x, front, a), l, columns);
    let p = measure_slump_profile(&on_law, l, a);
    println!(
        "front {:.4} (law {front}), error {:.4}, rms {:.3} l, fitted a {:.5}, x_f {:.4}, compared {:?} ({})",
        p.front, p.error, p.rms_in_l, p.fitted_a, p.fitted_front, p.compared, p.compared_count
    );
    assert!((p.front - front).abs() < l, "front {}", p.front);
    assert!(p.rms_in_l < 0.6, "rms {} l", p.rms_in_l);
    assert!(p.error < 0.05, "error {}", p.error);
    assert!(
        (p.fitted_a / a - 1.0).abs() < 0.06,
        "fitted a {}",
        p.fitted_a
    );
    assert!(
        (p.fitted_front - front).abs() < 2.0 * l,
        "fitted x_f {}",
        p.fitted_front
    );
    // The compared part: from 4 l off the wall to where h falls below 3 l (the surface reads
    // up to ~0.8 l high there, where dh/dx = a/h = 1/3: up to 2.4 l further out).
    let h_min_x = front - (3.0 * l) * (3.0 * l) / (2.0 * a);
    assert!((p.compared.0 - 4.5 * l).abs() < 1e-9, "{:?}", p.compared);
    assert!((p.compared.1 - h_min_x).abs() < 3.0 * l, "{:?}", p.compared);

    let stronger = layer_on(|x| slump_law(x, front, 1.5 * a), l, columns);
    let q = measure_slump_profile(&stronger, l, a);
    assert!(
        (q.fitted_a / (1.5 * a) - 1.0).abs() < 0.06,
        "fitted a {}",
        q.fitted_a
    );
    // Above the 1.5 l bound of `mph validate --case bingham-slump`.
    assert!(
        q.rms_in_l > 1.5 && q.error > 0.15,
        "{} l, {}",
        q.rms_in_l,
        q.error
    );

    // A wedge with the law's volume (2/3) h_max x_f over the same run-out.
    let h_max = slump_law(0.0, front, a);
    let wedge = layer_on(|x| (4.0 / 3.0) * h_max * (1.0 - x / front), l, columns);
    let w = measure_slump_profile(&wedge, l, a);
    println!("1.5 a: {:.2} l; wedge: {:.2} l", q.rms_in_l, w.rms_in_l);
    assert!(w.rms_in_l > 1.5, "a wedge passes: {} l", w.rms_in_l);
}
