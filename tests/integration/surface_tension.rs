//! Surface tension (docs/method.md §4.4): the kernel constants, −∇E_s with unsymmetric wetting
//! ratios, Newton's third law and zero torque, the flat-slab surface energy against the
//! realised tension σ_eff, and the case keys' bad input.

#![allow(clippy::needless_range_loop)]

use crate::common::*;
use mph::case::parse_case;
use mph::neighbor::{Grid, Neighbors};
use mph::particles::Particles;
use mph::physics::operators::strain;
use mph::physics::terms::{Potential, State, SurfaceModel, SurfaceTension};
use mph::physics::{FluidIndex, Model, PairKernels};

/// Lists, pair kernels and strain at the particles' positions (as a step builds them).
struct Derived<const D: usize> {
    particles: Particles<D>,
    nbrs: Neighbors<D>,
    pairs: PairKernels<D>,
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
        let kind = particles.kind.clone();
        let mut nbrs = Neighbors::default();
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
        let mut fluid = FluidIndex::default();
        fluid.build(&particles);
        Self {
            particles,
            nbrs,
            pairs,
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
}

fn vec_text(dim: usize, v: [&str; 3]) -> String {
    format!("[{}]", v[..dim].join(", "))
}

/// A liquid block (materials `liquid`, and a second liquid `oil` in its upper part) on a wall
/// floor (`wall`), all with surface tension: `sigma` for the liquid.
fn drop_on_floor(dim: usize, sigma: f64) -> String {
    let v = |a, b, c| vec_text(dim, [a, b, c]);
    format!(
        r#"
dimension = {dim}
spacing = 1e-3
time_step = 1e-3
end_time = 1.0
gravity = {g}
wall_layers = 4

[[material]]
name = "liquid"
density = 1000.0
shear_viscosity = 1.0
bulk_viscosity = 1e3
bulk_modulus = 1e5
surface_tension = {sigma}

[[material]]
name = "oil"
density = 900.0
shear_viscosity = 1.0
bulk_viscosity = 1e3
bulk_modulus = 1e5
surface_tension = 0.02

[[material]]
name = "wall"
density = 1000.0
shear_viscosity = 1.0
bulk_viscosity = 1e3
bulk_modulus = 1e5
surface_tension = 0.05

[[block]]
kind = "fluid"
material = "liquid"
min = {lo}
max = {mid}

[[block]]
kind = "fluid"
material = "oil"
min = {mid_lo}
max = {hi}

[[block]]
kind = "wall"
material = "wall"
min = {wlo}
max = {whi}
"#,
        g = v("0.0", "0.0", "0.0"),
        lo = v("0.0", "0.0", "0.0"),
        mid = v("0.006", "0.004", "0.005"),
        mid_lo = v("0.0", "0.004", "0.0"),
        hi = v("0.006", "0.007", "0.005"),
        wlo = v("\"-t\"", "\"-t\"", "\"-t\""),
        whi = v("\"0.006+t\"", "0.0", "\"0.006+t\""),
    )
}

/// The drop's particles jittered by ±0.2 l (walls too), with a surface model whose ratios are
/// unsymmetric (R[a][b] ≠ R[b][a]) and materials' σ all different.
fn jittered<const D: usize>(seed: u64) -> (Model<D>, Particles<D>) {
    let sim = build::<D>(&drop_on_floor(D, 0.07), &[]);
    let l = sim.model.spacing;
    let ratios = [[1.0, 0.7, 0.5], [0.4, 1.0, 0.8], [0.9, 0.3, 1.0]];
    let surface = SurfaceModel::new(D, l, 3.5, &[0.07, 0.02, 0.05], |a, b| ratios[a][b]);
    let model = sim.model.clone().with_surface_tension(surface);
    let mut p = sim.particles.clone();
    let mut rng = Rng::new(seed);
    for i in 0..p.len() {
        for k in 0..D {
            p.x[i][k] += 0.2 * l * rng.symmetric();
        }
    }
    (model, p)
}

fn check_gradient<const D: usize>(seed: u64) {
    let (model, p) = jittered::<D>(seed);
    let base = Derived::new(&model, p.clone());
    let mut f = vec![[0.0; D]; p.len()];
    SurfaceTension.add_force(&base.state(&model), &mut f);
    let scale = f.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs())) * model.volume;
    assert!(scale > 0.0);
    let h = 1e-6 * model.spacing;
    let mut rng = Rng::new(seed + 3);
    let mut worst = 0.0f64;
    for _ in 0..16 {
        let id = (rng.uniform() * p.len() as f64) as u32;
        for k in 0..D {
            let energy_at = |dx: f64| {
                let mut q = p.clone();
                let i = q.id.iter().position(|&j| j == id).unwrap();
                q.x[i][k] += dx;
                let d = Derived::new(&model, q);
                SurfaceTension.energy(&d.state(&model))
            };
            let fd = -(energy_at(h) - energy_at(-h)) / (2.0 * h);
            let i = base.particles.id.iter().position(|&j| j == id).unwrap();
            worst = worst.max((fd - model.volume * f[i][k]).abs() / scale);
        }
    }
    println!("{D}D surface tension, unsymmetric ratios: |F + ∂E/∂x| ≤ {worst:.2e} of max |F|");
    assert!(worst < 1e-6, "{D}D: F ≠ −∇E_s ({worst})");
}

// F = −∇E_s by central differences (δ = 1e-6 l) on 16 particles (liquid, oil, wall) of a
// jittered two-liquid drop on a floor, with three different σ and unsymmetric ratios, so
// that the force must use each neighbour's own coefficient B_j and ratio r_ji (B_i there, as
// in one version of the reference code, is not the gradient when the σ differ).
#[test]
fn force_is_minus_the_energy_gradient_with_unsymmetric_ratios() {
    check_gradient::<2>(11);
    check_gradient::<3>(12);
}

fn check_momentum<const D: usize>(seed: u64) {
    let (model, p) = jittered::<D>(seed);
    let d = Derived::new(&model, p);
    let mut f = vec![[0.0; D]; d.particles.len()];
    SurfaceTension.add_force(&d.state(&model), &mut f);
    let fmax = f.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs()));
    let mut total = [0.0; D];
    let mut torque = 0.0;
    for (x, fi) in d.particles.x.iter().zip(&f) {
        for k in 0..D {
            total[k] += fi[k];
        }
        torque += x[0] * fi[1] - x[1] * fi[0];
    }
    let size = 0.01;
    println!(
        "{D}D: |Σ F| {:.2e}, |Σ x × F| {torque:.2e} (max |F| {fmax:.2e})",
        mph::vecd::norm(&total)
    );
    assert!(mph::vecd::norm(&total) < 1e-12 * fmax * f.len() as f64);
    assert!(torque.abs() < 1e-12 * fmax * size * f.len() as f64);
}

// E_s depends on distances only, so the forces on all particles (walls included) sum to
// zero and have no torque about z, with unsymmetric ratios too: 1e-12 of N max |F|.
#[test]
fn forces_conserve_momentum_and_angular_momentum() {
    check_momentum::<2>(21);
    check_momentum::<3>(22);
}

// The constants of physics-extensions §1: the lattice sums N0a at h_a = 3.5 l, the
// coefficients A/σ, and the normalisation (1/V)∫ w_a dV = 1 (midpoint rule).
#[test]
fn attraction_constants() {
    let l = 1e-3;
    for (dim, n0a, a_over_sigma) in [(2, 0.97431, 5.4418), (3, 0.99070, 6.1522)] {
        let m = SurfaceModel::new(dim, l, 3.5, &[1.0], |_, _| 1.0);
        assert!((m.n0a - n0a).abs() < 1e-5, "{dim}D N0a {}", m.n0a);
        assert!(
            (m.coefficient[0] - a_over_sigma).abs() < 1e-4,
            "{dim}D A/σ {}",
            m.coefficient[0]
        );
        let h = m.radius;
        let n = 20000;
        let mut integral = 0.0;
        for s in 0..n {
            let r = (s as f64 + 0.5) / n as f64 * h;
            let shell = if dim == 2 {
                2.0 * std::f64::consts::PI * r
            } else {
                4.0 * std::f64::consts::PI * r * r
            };
            integral += m.wa(r) * shell * h / n as f64;
        }
        let v = l.powi(dim as i32);
        assert!(
            (integral / v - 1.0).abs() < 1e-6,
            "{dim}D ∫w_a {}",
            integral / v
        );
        // w_a' is the derivative of w_a, and changes sign at h_a/3.
        let r = 0.6 * h;
        let fd = (m.wa(r + 1e-9) - m.wa(r - 1e-9)) / 2e-9;
        assert!((fd - m.dwa(r)).abs() < 1e-6 * m.dwa(r).abs());
        assert!(m.dwa(0.3 * h) > 0.0 && m.dwa(0.34 * h) < 0.0);
    }
}

/// A liquid slab periodic in x (and z), `layers` thick in y, free above and below.
fn slab(dim: usize, layers: usize) -> String {
    let v = |a: &str, b: &str, c: &str| vec_text(dim, [a, b, c]);
    let periodic = if dim == 2 {
        "[true, false]"
    } else {
        "[true, false, true]"
    };
    let top = format!("{}", layers as f64 * 1e-3);
    format!(
        r#"
dimension = {dim}
spacing = 1e-3
time_step = 1e-3
end_time = 1.0
gravity = {g}

[domain]
min = {dmin}
max = {dmax}
periodic = {periodic}

[[material]]
name = "liquid"
density = 1000.0
shear_viscosity = 1.0
bulk_viscosity = 1e3
bulk_modulus = 1e5
surface_tension = 0.07

[[block]]
kind = "fluid"
material = "liquid"
min = {lo}
max = {hi}
"#,
        g = v("0.0", "0.0", "0.0"),
        dmin = v("0.0", "-0.01", "0.0"),
        dmax = v(
            "0.012",
            &format!("{}", layers as f64 * 1e-3 + 0.01),
            "0.012"
        ),
        lo = v("0.0", "0.0", "0.0"),
        hi = v("0.012", &top, "0.012"),
    )
}

// A flat slab with two free surfaces: E_s / (2 · area) is the realised tension σ_eff, 1.011 σ
// on the 2D ⟨10⟩ face and 0.998 σ on the 3D (100) face (physics-extensions §1.2; the
// reference constants I_N, I_X are coarse sums, hence not exactly σ). Independent of the
// thickness once the slab is thicker than 2 h_a.
#[test]
fn flat_slab_surface_energy_is_sigma_eff() {
    let sigma = 0.07;
    for (dim, expected) in [(2, 1.011), (3, 0.998)] {
        let mut ratios = Vec::new();
        for layers in [10, 16] {
            let e = if dim == 2 {
                build::<2>(&slab(2, layers), &[]).energies().surface
            } else {
                build::<3>(&slab(3, layers), &[]).energies().surface
            };
            let area = if dim == 2 { 0.012 } else { 0.012 * 0.012 };
            ratios.push(e / (2.0 * area) / sigma);
        }
        println!("{dim}D slab: σ_eff/σ = {ratios:?} (expected {expected})");
        assert!(
            (ratios[0] - expected).abs() < 1.5e-3,
            "{dim}D σ_eff/σ {}",
            ratios[0]
        );
        assert!((ratios[0] - ratios[1]).abs() < 1e-9, "{ratios:?}");
    }
}

// Bad surface-tension input: exit 2 naming the key.
#[test]
fn bad_surface_tension_input_names_the_key() {
    let base = drop_on_floor(2, 0.07);
    let dir = temp_dir("st", "bad");
    std::fs::create_dir_all(&dir).unwrap();
    let wetting = |m: &str, r: &str| format!("{base}\n[[wetting]]\nmaterials = {m}\nratio = {r}\n");
    for (text, key) in [
        (drop_on_floor(2, -0.07), "material.0.surface_tension"),
        (wetting(r#"["liquid", "wall"]"#, "1.5"), "wetting.0.ratio"),
        (wetting(r#"["liquid", "wall"]"#, "-0.1"), "wetting.0.ratio"),
        (
            wetting(r#"["liquid", "glass"]"#, "0.5"),
            "wetting.0.materials",
        ),
        (
            wetting(r#"["liquid", "liquid"]"#, "0.5"),
            "wetting.0.materials",
        ),
        (wetting(r#"["liquid"]"#, "0.5"), "wetting.0.materials"),
        (
            wetting(r#"["liquid", "wall"]"#, "0.5\ncontact_angle = 60.0"),
            "wetting.0.contact_angle",
        ),
        (
            format!(
                "{base}\n[[wetting]]\nmaterials = [\"liquid\", \"wall\"]\ncontact_angle = 190.0\n"
            ),
            "wetting.0.contact_angle",
        ),
        (
            format!("{base}\n[[wetting]]\nmaterials = [\"liquid\", \"wall\"]\n"),
            "wetting.0.ratio",
        ),
        (
            format!("attraction_radius_ratio = 0.5\n{base}"),
            "attraction_radius_ratio",
        ),
    ] {
        let path = dir.join("bad.toml");
        std::fs::write(&path, &text).unwrap();
        let out = mph(&[
            "run",
            path.to_str().unwrap(),
            "--quiet",
            "--out",
            dir.join("o").to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{key}: {err}");
        assert!(err.contains(key), "{key}: {err}");
    }
}

// Without surface tension nothing of it is computed: no model, zero energy, walls' lists stop
// at h_p as before (the existing cases keep their bits).
#[test]
fn no_surface_tension_no_term() {
    let sim = build::<2>(
        &drop_on_floor(2, 0.0)
            .replace("surface_tension = 0.02", "surface_tension = 0.0")
            .replace("surface_tension = 0.05", "surface_tension = 0.0"),
        &[],
    );
    assert!(sim.model.surface.is_none());
    assert_eq!(sim.energies().surface, 0.0);
    assert_eq!(sim.model.wall_list_radius(), sim.model.kp.radius);
    let with = build::<2>(&drop_on_floor(2, 0.07), &[]);
    assert!(with.energies().surface > 0.0);
}

/// A weakly viscous 2D square (water-like μ, σ = 1 N/m) at l = 1 mm: Δt_σ = 0.399 ms.
fn weak_drop(time_step: f64, viscosity: f64) -> String {
    format!(
        r#"
dimension = 2
spacing = 1.0e-3
time_step = {time_step:e}
end_time = {time_step:e}
gravity = [0.0, 0.0]

[[material]]
name = "water"
density = 1000.0
shear_viscosity = {viscosity:e}
bulk_viscosity = 1.0e4
bulk_modulus = 1.0e6
surface_tension = 1.0

[[block]]
kind = "fluid"
material = "water"
min = [-0.008, -0.008]
max = [0.008, 0.008]
"#
    )
}

// The capillary limit: Δt_σ = √(ρl³/(2πσ)) without viscosity, τ_μ = 8μl/(πσ) when viscosity
// dominates, and the warning exactly when time_step exceeds ½(τ_μ + √(τ_μ² + 4Δt_σ²)).
#[test]
fn capillary_time_step_limit_and_warning() {
    use mph::preflight::{capillary_time_step, capillary_warning};
    let case = |dt: f64, mu: f64| parse_case(&weak_drop(dt, mu), "drop.toml", &[]).unwrap();
    let dt_sigma = (1000.0f64 * 1e-9 / (2.0 * std::f64::consts::PI)).sqrt();
    let weak = capillary_time_step(&case(1e-4, 1e-3)).unwrap();
    assert_eq!(weak.material, "water");
    assert!((weak.inviscid - dt_sigma).abs() < 1e-12 * dt_sigma);
    assert!((weak.viscous - 8e-6 / std::f64::consts::PI).abs() < 1e-15);
    // Weak viscosity barely moves it; strong viscosity takes over (τ_μ ≫ Δt_σ).
    assert!(weak.limit > dt_sigma && weak.limit < 1.01 * dt_sigma);
    let viscous = capillary_time_step(&case(1e-4, 10.0)).unwrap();
    assert!((viscous.limit - viscous.viscous) / viscous.viscous < 1e-3);
    assert!(viscous.limit > 60.0 * dt_sigma);
    // Just below the limit: no warning; above: a warning naming the key, the material and
    // both time scales.
    assert!(capillary_warning(&case(0.99 * weak.limit, 1e-3), "drop.toml").is_none());
    let w = capillary_warning(&case(2.5 * dt_sigma, 1e-3), "drop.toml").expect("warns");
    for part in ["drop.toml", "time_step", "\"water\"", "2.5×", "3.989e-4"] {
        assert!(w.contains(part), "{part} missing in: {w}");
    }
    // The same step with a viscous liquid: the viscosity damps the capillary waves.
    assert!(capillary_warning(&case(2.5 * dt_sigma, 10.0), "drop.toml").is_none());
    // No surface tension, no limit.
    let dry = weak_drop(1.0, 1e-3).replace("surface_tension = 1.0", "");
    assert!(capillary_time_step(&parse_case(&dry, "dry.toml", &[]).unwrap()).is_none());
}

// `mph run` prints the warning at start-up (and runs: it is not an error).
#[test]
fn run_prints_the_capillary_warning() {
    let dir = temp_dir("st", "dt-warning");
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("drop.toml");
    std::fs::write(&path, weak_drop(1e-3, 1e-3)).unwrap();
    let out = mph(&[
        "run",
        path.to_str().unwrap(),
        "--quiet",
        "--out",
        dir.join("o").to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{err}");
    assert!(
        err.contains("mph: warning:") && err.contains("capillary limit"),
        "{err}"
    );
}

// None of the shipped cases (and the capillary family's finer spacings) trigger it, and some
// of them do have surface tension, so the check is not vacuous.
#[test]
fn shipped_cases_are_within_the_capillary_limit() {
    use mph::preflight::{capillary_time_step, capillary_warning};
    let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("cases");
    let mut files = Vec::new();
    let mut dirs = vec![root];
    while let Some(d) = dirs.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                dirs.push(p);
            } else if p.extension().is_some_and(|x| x == "toml") {
                files.push(p);
            }
        }
    }
    let mut with_tension = 0;
    for f in &files {
        let text = std::fs::read_to_string(f).unwrap();
        let name = f.display().to_string();
        let Ok(case) = parse_case(&text, &name, &[]) else {
            continue; // not a case file (e.g. a family's settings)
        };
        let fine = parse_case(&text, &name, &["spacing=2.5e-4".into()]).unwrap();
        if capillary_time_step(&case).is_some() {
            with_tension += 1;
        }
        for c in [&case, &fine] {
            assert_eq!(capillary_warning(c, &name), None);
        }
    }
    assert!(
        with_tension >= 2,
        "{with_tension} shipped cases with surface tension"
    );
}

/// A liquid slab (10 layers) over a wall slab (8 layers, thicker than h_a), periodic in x
/// (and z), the liquid's bottom `gap` spacings above the wall's top face, both with σ and a
/// liquid–wall ratio `ratio`.
fn slab_on_wall(dim: usize, ratio: f64, gap: f64) -> String {
    let v = |a: &str, b: &str, c: &str| vec_text(dim, [a, b, c]);
    let periodic = if dim == 2 {
        "[true, false]"
    } else {
        "[true, false, true]"
    };
    let (lo, hi) = (gap * 1e-3, (gap + 10.0) * 1e-3);
    format!(
        r#"
dimension = {dim}
spacing = 1e-3
time_step = 1e-3
end_time = 1.0
gravity = {g}

[domain]
min = {dmin}
max = {dmax}
periodic = {periodic}

[[material]]
name = "liquid"
density = 1000.0
shear_viscosity = 1.0
bulk_viscosity = 1e3
bulk_modulus = 1e5
surface_tension = 0.07

[[material]]
name = "wall"
density = 1000.0
shear_viscosity = 1.0
bulk_viscosity = 1e3
bulk_modulus = 1e5
surface_tension = 0.07

[[wetting]]
materials = ["liquid", "wall"]
ratio = {ratio}

[[block]]
kind = "wall"
material = "wall"
min = {wlo}
max = {whi}

[[block]]
kind = "fluid"
material = "liquid"
min = {flo}
max = {fhi}
"#,
        g = v("0.0", "0.0", "0.0"),
        dmin = v("0.0", "-0.01", "0.0"),
        dmax = v("0.012", "0.05", "0.012"),
        wlo = v("0.0", "-0.008", "0.0"),
        whi = v("0.012", "0.0", "0.012"),
        flo = v("0.0", &format!("{lo}"), "0.0"),
        fhi = v("0.012", &format!("{hi}"), "0.012"),
    )
}

/// The static contact angle of the discrete energy by Young–Dupré: the work of adhesion
/// W = σ_SV + σ_LV − σ_SL is the energy released per area when a flat liquid slab touches
/// the wall (from 20 spacings away, beyond h_a, to the lattice contact), and
/// cos θ = W/σ_LV − 1, σ_LV the liquid's own flat-surface energy.
fn young_dupre_angle(dim: usize, ratio: f64) -> f64 {
    let energy = |gap: f64| {
        if dim == 2 {
            build::<2>(&slab_on_wall(2, ratio, gap), &[])
                .energies()
                .surface
        } else {
            build::<3>(&slab_on_wall(3, ratio, gap), &[])
                .energies()
                .surface
        }
    };
    let area = if dim == 2 { 0.012 } else { 0.012 * 0.012 };
    let sigma_lv = if dim == 2 {
        build::<2>(&slab(2, 10), &[]).energies().surface
    } else {
        build::<3>(&slab(3, 10), &[]).energies().surface
    } / (2.0 * area);
    let work = (energy(20.0) - energy(0.0)) / area;
    (work / sigma_lv - 1.0).clamp(-1.0, 1.0).acos().to_degrees()
}

// The law cos θ = 1 − 2(1 − r)² is the discrete energy's own static angle on the lattice:
// a flat liquid slab in contact with the wall releases the work of adhesion that Young–Dupré
// turns into exactly the law's angle, for every ratio, in 2D and 3D (a ratio missing from g
// or n^a, or a wall coefficient other than the liquid's, breaks it).
#[test]
fn young_dupre_contact_angle_is_the_law() {
    use mph::physics::terms::surface_tension::law_contact_angle;
    for dim in [2, 3] {
        for r in [1.0, 0.75, 0.5, 1.0 - 0.5f64.sqrt(), 0.134, 0.0] {
            let theta = young_dupre_angle(dim, r);
            let law = law_contact_angle(r);
            println!("{dim}D r = {r:.4}: Young–Dupré θ = {theta:.6}°, law {law:.6}°");
            assert!(
                (theta - law).abs() < 1e-4,
                "{dim}D r = {r}: {theta} vs {law}"
            );
        }
    }
}

// `contact_angle` (degrees) in [[wetting]] is converted by the law: r = 1 − sin(θ/2).
#[test]
fn contact_angle_key_sets_the_ratio_by_the_law() {
    let text = format!(
        "{}\n[[wetting]]\nmaterials = [\"liquid\", \"wall\"]\ncontact_angle = 90.0\n",
        drop_on_floor(2, 0.07)
    );
    let case = parse_case(&text, "drop.toml", &[]).unwrap();
    let (l, w) = (
        case.materials
            .iter()
            .position(|m| m.name == "liquid")
            .unwrap(),
        case.materials
            .iter()
            .position(|m| m.name == "wall")
            .unwrap(),
    );
    let r = case.wetting_ratio(l, w);
    assert!((r - (1.0 - 0.5f64.sqrt())).abs() < 1e-15, "{r}");
    assert_eq!(case.wetting_ratio(w, l), r);
    // It survives the case.toml a run writes.
    let again = parse_case(&case.to_toml_string(), "case.toml", &[]).unwrap();
    assert_eq!(again.wetting_ratio(l, w), r);
    assert_eq!(again.wetting[0].contact_angle, Some(90.0));
}

// The 3D Laplace pressure: a lattice-filled sphere of R = 10 l after 5 steps has its core at
// 2σ/R within 3 % (the 3D constants; the 2D ones, or σ/R, are off by 12 % and 50 %).
// `mph validate --case capillary` runs it to 0.03 s at three resolutions.
#[test]
fn sphere_core_pressure_is_laplace_3d() {
    let dir = temp_dir("st", "sphere");
    let s = mph::validation::capillary::run_sphere(0.01, 1e-3, &dir, &["end_time=2.5e-3".into()])
        .expect("sphere runs");
    let e = (s.core_pressure - s.laplace) / s.laplace;
    println!(
        "R = {:.3} l: core {:.2} Pa over {} particles, 2σ/R = {:.2} Pa ({:+.2} %)",
        s.radius / s.spacing,
        s.core_pressure,
        s.core_count,
        s.laplace,
        100.0 * e
    );
    assert!(s.core_count > 100, "{}", s.core_count);
    assert!(e.abs() < 0.03, "{e}");
    let _ = std::fs::remove_dir_all(&dir);
}
