//! Fast versions of the validation suite (`docs/validation.md`; the long versions and the
//! plots come from `mph validate`). Each checks measured numbers against stated tolerances.

use crate::common::build;
use mph::particles::Kind;
use mph::physics::operators;
use mph::validation::analytic::lattice_viscosity_factor;
use mph::validation::channel::{run_channel, ChannelFlow, CHANNEL_HEIGHT, POISEUILLE_CASE};
use mph::validation::hydrostatic::run_hydrostatic;

/// A fully periodic box of fluid (no walls, no gravity) moving uniformly at `u`.
fn periodic_box(dim: usize, u: &str) -> String {
    let v = |a: &str| {
        if dim == 2 {
            format!("[{a}, {a}]")
        } else {
            format!("[{a}, {a}, {a}]")
        }
    };
    let periodic = if dim == 2 {
        "[true, true]"
    } else {
        "[true, true, true]"
    };
    format!(
        r#"
dimension = {dim}
spacing = 1e-3
time_step = 1e-3
end_time = 1.0
gravity = {zero}

[domain]
min = {zero}
max = {max}
periodic = {periodic}

[[material]]
name = "fluid"
density = 1000.0
shear_viscosity = 10.0
bulk_viscosity = 1e4
bulk_modulus = 1e6

[[block]]
kind = "fluid"
material = "fluid"
min = {zero}
max = {max}
velocity = {u}
"#,
        zero = v("0.0"),
        max = v("0.012"),
    )
}

/// A uniform flow through a fully periodic box stays uniform: every operator sees the same
/// complete lattice around every particle through the minimum image, so the strain stays at
/// its lattice value and all velocities stay equal, while the particles wrap around.
fn check_uniform_flow<const D: usize>(u: [f64; D]) {
    let text = periodic_box(D, &format!("{u:?}"));
    let mut sim = build::<D>(&text, &[]);
    let n = sim.particles.len();
    assert_eq!(n, 12usize.pow(D as u32));
    let mut wrapped = 0;
    for _ in 0..40 {
        sim.step().expect("step");
        let p = &sim.particles;
        for i in 0..n {
            for k in 0..D {
                assert!(
                    (p.u[i][k] - u[k]).abs() < 1e-9 * 0.3,
                    "particle {i}: u = {:?}, expected {u:?}",
                    p.u[i]
                );
            }
            assert!(
                (p.strain[i] - p.strain[0]).abs() < 1e-12,
                "strain {} vs {}",
                p.strain[i],
                p.strain[0]
            );
            assert!(
                p.pressure[i].abs() < 1e-6,
                "pressure {} in a uniform flow",
                p.pressure[i]
            );
        }
        wrapped = p
            .unwrap
            .iter()
            .filter(|s| s.iter().any(|&v| v != 0.0))
            .count();
    }
    assert!(wrapped > n / 2, "only {wrapped} of {n} particles wrapped");
}

#[test]
fn periodic_uniform_flow_stays_uniform() {
    check_uniform_flow::<2>([0.3, 0.1]);
    check_uniform_flow::<3>([0.2, -0.1, 0.25]);
}

// The discrete viscous force of u = (y², 0) on the particles of the periodic channel (walls
// included in the field) equals lattice_viscosity_factor · 2μ: 0.940 at h_v = 3.5 l, i.e. the
// operator is 6 % weak on a lattice, which is the amplitude plateau of the Poiseuille profile.
#[test]
fn lattice_viscosity_factor_matches_the_operator() {
    let factor = lattice_viscosity_factor(2, 3.5);
    assert!((factor - 0.9404).abs() < 1e-4, "factor {factor}");
    let sim = build::<2>(POISEUILLE_CASE, &[]);
    let mu = sim.model.materials[0].shear_viscosity;
    let u: Vec<[f64; 2]> = sim.particles.x.iter().map(|x| [x[1] * x[1], 0.0]).collect();
    let f = operators::viscous_force(&sim.state(), &u);
    let mut checked = 0;
    for i in (0..u.len()).filter(|&i| sim.particles.kind[i] == Kind::Fluid) {
        let ratio = f[i][0] / (2.0 * mu);
        assert!(
            (ratio - factor).abs() < 1e-9,
            "particle {i}: {ratio} vs {factor}"
        );
        assert!(f[i][1].abs() < 1e-9 * mu);
        checked += 1;
    }
    assert_eq!(checked, 120);
}

// Plane Poiseuille at 10 and 20 particles across: the steady profile approaches the analytic
// one with the lattice-corrected viscosity ν_eff = 0.940 ν at first order (the wall layers
// at rest act as a slip of ~0.6 l), so against the analytic profile with ν the error falls
// towards the 6.3 % amplitude plateau (1/0.940 − 1). Observed: 46.2 %, 25.3 % vs ν;
// 37.9 %, 18.2 % vs ν_eff.
#[test]
fn poiseuille_converges_to_the_lattice_corrected_profile() {
    let a = run_channel(ChannelFlow::Poiseuille, 10, &[]).expect("run");
    let b = run_channel(ChannelFlow::Poiseuille, 20, &[]).expect("run");
    let (ea, eb) = (a.steady(), b.steady());
    println!(
        "Poiseuille steady L2: 10 across {:.4} (ν_eff {:.4}), 20 across {:.4} (ν_eff {:.4})",
        ea.error, ea.error_effective, eb.error, eb.error_effective
    );
    let order = (ea.error_effective / eb.error_effective).log2();
    assert!((0.9..1.2).contains(&order), "order vs ν_eff {order}");
    assert!(eb.error < ea.error && eb.error > 1.0 / a.lattice_factor - 1.0);
    assert!(eb.error_effective < 0.2, "{}", eb.error_effective);
    // The profile is symmetric and parabola-like: centre fastest, no cross flow.
    let centre = eb.profile[9].1.max(eb.profile[10].1);
    assert!(eb.profile.iter().all(|p| p.1 > 0.0 && p.1 <= centre));
    let exact_centre = 1.0 * CHANNEL_HEIGHT * CHANNEL_HEIGHT / (8.0 * b.nu);
    assert!(
        centre > exact_centre,
        "particle walls slip: centre speed is above the analytic"
    );
    assert!(b.cross_flow < 1e-4);
}

// Couette with the top wall translating (its particles wrap around the periodic x): the
// steady profile is linear up to the walls' slip, converging at first order (observed 5.69 %
// and 3.00 % at 10 and 20 across); the start-up error decays with time.
#[test]
fn couette_converges_and_starts_up() {
    let a = run_channel(ChannelFlow::Couette, 10, &[]).expect("run");
    let b = run_channel(ChannelFlow::Couette, 20, &[]).expect("run");
    let order = (a.steady().error / b.steady().error).log2();
    println!(
        "Couette steady L2: {:.4}, {:.4}, order {order:.3}",
        a.steady().error,
        b.steady().error
    );
    assert!(b.steady().error < 0.035, "{}", b.steady().error);
    assert!((0.8..1.2).contains(&order), "order {order}");
    for w in b.snapshots.windows(2) {
        assert!(w[1].error < w[0].error, "start-up error must decay");
    }
}

// A 10 × 20 column settles to Ψ = ρg(H − y): two-layer averages within 2 % (observed 0.21 %);
// single particles carry the ±ρgl/2 odd–even mode (observed 4.5 % L2, amplitude 0.50 ρgl);
// the spurious velocity dies out (observed 1.9e-6 √(gH)).
#[test]
fn hydrostatic_tank_2d_at_20_layers() {
    let r = run_hydrostatic::<2>(&[]).expect("run");
    println!("{r:?}");
    assert_eq!(r.depth_layers, 20);
    assert!(
        r.layer_error < 0.02,
        "layer-averaged error {}",
        r.layer_error
    );
    assert!(r.raw_error < 0.06, "single-particle error {}", r.raw_error);
    assert!((0.4..0.6).contains(&r.odd_even), "odd-even {}", r.odd_even);
    assert!(r.final_speed < 1e-5, "spurious velocity {}", r.final_speed);
}

// The same in 3D, a 6 × 6 × 12 column (observed: layer-averaged 1.45 %, single 7.1 %,
// spurious velocity 2.4e-5 √(gH)).
#[test]
fn hydrostatic_tank_3d() {
    let r = run_hydrostatic::<3>(&[]).expect("run");
    println!("{r:?}");
    assert_eq!(r.depth_layers, 12);
    assert!(
        r.layer_error < 0.02,
        "layer-averaged error {}",
        r.layer_error
    );
    assert!(r.raw_error < 0.1, "single-particle error {}", r.raw_error);
    assert!(r.final_speed < 1e-4, "spurious velocity {}", r.final_speed);
}

// The rotating drum (a rotating wall ring): the generator reproduces the shipped case files,
// and after 3 ms (18 e-folds of the slowest mode) the fluid turns rigidly with the wall
// (observed: angular velocity 1.0003 ω, interior L2 error vs ω × x 0.024 %), its spin-up
// decaying at the analytic rate α₁²ν/R² within 5 % (observed 1.1 % faster).
#[test]
fn rotating_drum_spins_up_to_solid_body_rotation() {
    use mph::validation::drum::{run_drum, write_drum_case};
    let dir = crate::common::temp_dir("validation", "drum");
    write_drum_case(&dir).expect("write");
    for f in ["case.toml", "fluid.csv", "wall.csv"] {
        let shipped = std::fs::read_to_string(format!("cases/validation/rotating_drum_2d/{f}"))
            .expect("shipped drum case");
        assert_eq!(
            std::fs::read_to_string(dir.join(f)).unwrap(),
            shipped,
            "{f} differs"
        );
    }
    let r = run_drum(&dir, &["end_time=0.003".to_string()]).expect("run");
    let spin = r.spin_up.last().unwrap().1;
    println!(
        "drum: Ω/ω = {spin:.6}, L2 {:.3e} (interior {:.3e}), decay rate ratio {:.4}",
        r.error, r.error_interior, r.decay_rate_ratio
    );
    assert!((spin - 1.0).abs() < 1e-3, "fluid angular velocity {spin} ω");
    assert!(
        r.error_interior < 2e-3,
        "interior error {}",
        r.error_interior
    );
    assert!(
        (r.decay_rate_ratio - 1.0).abs() < 0.05,
        "decay rate {}",
        r.decay_rate_ratio
    );
}

// The 3D dam break at l = 2e-3 to 0.05 s: the energy budget closes (E + dissipated − E0 within
// 5 % of the dissipation and 1 % of E0; observed 3.6 % and 0.3 %; the O(Δt) residual is
// large against the little dissipated this early: `mph validate --case energy` reports
// 0.88 % of the dissipation at 0.2 s).
#[test]
fn dam_break_3d_energy_budget_closes() {
    use mph::validation::dam_break::{run_dam_break, DAM_BREAK_3D_CASE, DAM_BREAK_3D_FILE};
    let set: Vec<String> = ["spacing=2e-3", "time_step=2e-3", "end_time=0.05"]
        .iter()
        .map(|s| s.to_string())
        .collect();
    let run = run_dam_break::<3>(DAM_BREAK_3D_CASE, DAM_BREAK_3D_FILE, &set, 5).expect("run");
    let last = run.samples.last().unwrap();
    let residual = run.residual(last);
    println!(
        "3D budget at {} s: residual {residual:.3e}, dissipated {:.3e}",
        last.time, last.dissipated
    );
    assert!(last.energy < run.initial_energy());
    assert!(
        residual.abs() < 0.05 * last.dissipated,
        "residual {residual}"
    );
    assert!(
        residual.abs() < 0.01 * run.initial_energy(),
        "residual {residual}"
    );
}

// The 2D dam break front and column height at l = 2e-3, 1e-3, 5e-4 to 0.1 s: the largest
// difference between successive resolutions shrinks.
#[test]
fn dam_break_front_and_height_converge() {
    use mph::validation::dam_break::{max_difference, run_dam_break_2d};
    let runs: Vec<_> = [2e-3, 1e-3, 5e-4]
        .iter()
        .map(|&l| run_dam_break_2d(l, 0.1).expect("run"))
        .collect();
    let d1 = max_difference(&runs[0], &runs[1]);
    let d2 = max_difference(&runs[1], &runs[2]);
    println!("dam break differences: 2e-3/1e-3 {d1:?}, 1e-3/5e-4 {d2:?}");
    assert!(d2.0 < d1.0 && d2.1 < d1.1, "{d1:?} then {d2:?}");
}

// The late-time gravity current to 20 s (~3.5 min): `mph validate --case gravity-current`
// measured slope 0.212 over [10, 20] s and prefactor 1.430 (Huppert 1.411).
#[test]
#[ignore = "long: ~3.5 min; run with --ignored"]
fn gravity_current_approaches_huppert() {
    use mph::validation::dam_break::{
        huppert_fit, run_dam_break, GRAVITY_CURRENT_CASE, GRAVITY_CURRENT_FILE,
    };
    let run = run_dam_break::<2>(GRAVITY_CURRENT_CASE, GRAVITY_CURRENT_FILE, &[], 10).expect("run");
    let fit = huppert_fit(&run);
    println!("{fit:?}");
    assert!((fit.slope - 0.2).abs() < 0.03, "slope {}", fit.slope);
    assert!(
        (fit.prefactor / 1.411 - 1.0).abs() < 0.03,
        "prefactor {}",
        fit.prefactor
    );
}

// `mph validate` refuses an unknown case family with exit code 2 and names the known ones.
#[test]
fn validate_rejects_unknown_cases() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_mph"))
        .args(["validate", "--case", "poiseuile", "--out"])
        .arg(crate::common::temp_dir("validation", "unknown-case"))
        .output()
        .expect("run mph");
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("poiseuile") && err.contains("poiseuille, couette"),
        "{err}"
    );
}
