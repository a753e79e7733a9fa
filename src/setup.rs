//! Turning a validated [`Case`] into a ready-to-run [`Simulation`]: lattice-filled blocks,
//! the material table, wall motions, the domain and the solver.

use crate::case::{resolve_coords, BlockKind, Case};
use crate::error::{InputError, MphError};
use crate::io::particle_list::read_particle_list;
use crate::linalg::CgParams;
use crate::multigrid::{material_contrast, ContrastSetting};
use crate::neighbor::Domain;
use crate::particles::{Kind, Material, Particles, WallMotion, NO_MOTION};
use crate::physics::rheology::Rheology;
use crate::physics::terms::SurfaceModel;
use crate::physics::Model;
use crate::simulation::{InitialGuess, Simulation};
use crate::solver::{multigrid_params, LinearSolver};
use crate::vecd::Vector;

/// Builds the simulation of a case whose `dimension` is D. `file` names the case in errors.
pub fn build_simulation<const D: usize>(
    case: &Case,
    file: &str,
) -> Result<Simulation<D>, MphError> {
    let SetupParts {
        model,
        particles,
        walls,
        domain,
        solver,
        initial_guess,
    } = build_parts(case, file)?;
    // Nothing has run yet: a failure here (a periodic axis too short for the cells, a
    // domain far too large for the particles) is the set-up's fault, so an input error.
    let sim = Simulation::new(model, particles, walls, domain, solver, initial_guess)
        .map_err(|e| MphError::Input(InputError::new(file, None, e.message)))?;
    Ok(sim)
}

/// What a case sets up before any neighbour search: the model, the generated particles (in
/// creation order, ids = creation indices), the wall motions, the domain and the solver.
/// [`build_simulation`] sorts them and builds the lists; a distributed run keeps only a
/// rank's share of the particles (`run::dist_setup`).
pub struct SetupParts<const D: usize> {
    pub model: Model<D>,
    pub particles: Particles<D>,
    pub walls: Vec<WallMotion<D>>,
    pub domain: Option<Domain<D>>,
    pub solver: LinearSolver<D>,
    pub initial_guess: InitialGuess,
}

/// The parts of the case's set-up ([`SetupParts`]): everything of [`build_simulation`] but
/// the sort, the lists and the initial strain and pressure.
pub fn build_parts<const D: usize>(case: &Case, file: &str) -> Result<SetupParts<D>, MphError> {
    let err = |key: &str, msg: String| MphError::Input(InputError::new(file, Some(key), msg));
    let l = case.spacing;
    let t = case.wall_thickness();
    let materials: Vec<Material> = case
        .materials
        .iter()
        .map(|m| Material {
            name: m.name.clone(),
            density: m.density,
            shear_viscosity: m.newtonian_viscosity(),
            rheology: m.viscosity.as_ref().map(rheology),
            bulk_viscosity: m.bulk_viscosity,
            bulk_modulus: m.bulk_modulus,
        })
        .collect();
    let gravity: Vector<D> =
        vector(&case.gravity).ok_or_else(|| err("gravity", format!("needs {D} components")))?;
    let mut model = Model::new(
        l,
        case.time_step,
        gravity,
        case.pressure_radius_ratio,
        case.viscosity_radius_ratio,
        materials,
    );
    model.neighbour_skin = case.verlet_skin_ratio * l;
    // Surface tension only when a material has some: otherwise nothing of it is computed.
    if case.materials.iter().any(|m| m.surface_tension > 0.0) {
        let sigma: Vec<f64> = case.materials.iter().map(|m| m.surface_tension).collect();
        model = model.with_surface_tension(SurfaceModel::new(
            D,
            l,
            case.attraction_radius_ratio,
            &sigma,
            |a, b| case.wetting_ratio(a, b),
        ));
    }

    if let Some(w) = crate::preflight::capillary_warning(case, file) {
        eprintln!("mph: warning: {w}");
    }

    // Refuse a case the machine cannot hold before generating a single particle.
    let (mut n_fluid, mut n_wall) = (0.0, 0.0);
    for (b, block) in case.blocks.iter().enumerate() {
        if block.file.is_some() {
            // An explicit particle list: its size is that of the file, already on disk.
            continue;
        }
        let lo = resolve_coords(&block.min, t).map_err(|m| err(&format!("block.{b}.min"), m))?;
        let hi = resolve_coords(&block.max, t).map_err(|m| err(&format!("block.{b}.max"), m))?;
        let n = crate::preflight::box_count(&lo, &hi, l);
        match block.kind {
            BlockKind::Fluid => n_fluid += n,
            BlockKind::Wall => n_wall += n,
        }
    }
    let method = case.solver.method;
    crate::preflight::check_memory(
        file,
        l,
        &crate::memory::EstimateInput {
            n_fluid,
            n_wall,
            dimension: D,
            method,
            operator: case.solver.operator,
            rc_ratio: model.coupling_radius() / l,
            hp_ratio: model.kp.radius / l,
            skin_ratio: case.verlet_skin_ratio,
            run: true,
            frames: case.output_interval > 0.0,
        },
        &crate::memory::SolverExtras {
            cycle_f32: crate::preflight::planned_multigrid(case, D)
                .is_some_and(|p| p.precision == crate::linalg::Precision::F32),
            inclusion_factors: crate::preflight::inclusion_factors(case, D, l),
        },
    )?;

    let mut particles = Particles::<D>::default();
    // The block each particle (by id) came from, for the overlap check's message.
    let mut block_of: Vec<usize> = Vec::new();
    // Motion 0 is the shared fixed wall; moving walls get their own entry.
    let mut walls = vec![WallMotion::<D>::fixed()];
    for (b, block) in case.blocks.iter().enumerate() {
        let key = |k: &str| format!("block.{b}.{k}");
        // Particles of the block: a lattice-filled box, or the list of `file`.
        let listed = match &block.file {
            Some(path) => Some(read_particle_list::<D>(std::path::Path::new(path))?),
            None => None,
        };
        let (lo, hi): (Vector<D>, Vector<D>) = if listed.is_some() {
            ([0.0; D], [0.0; D])
        } else {
            let lo = resolve_coords(&block.min, t).map_err(|m| err(&key("min"), m))?;
            let hi = resolve_coords(&block.max, t).map_err(|m| err(&key("max"), m))?;
            match (vector(&lo), vector(&hi)) {
                (Some(a), Some(c)) => (a, c),
                _ => return Err(err(&key("min"), format!("needs {D} components"))),
            }
        };
        let material = model
            .materials
            .iter()
            .position(|m| m.name == block.material)
            .ok_or_else(|| {
                err(
                    &key("material"),
                    format!("no material named `{}`", block.material),
                )
            })? as u16;
        let velocity: Vector<D> = match &block.velocity {
            Some(v) => {
                vector(v).ok_or_else(|| err(&key("velocity"), format!("needs {D} components")))?
            }
            None => [0.0; D],
        };
        let (kind, motion) = match block.kind {
            BlockKind::Fluid => (Kind::Fluid, NO_MOTION),
            BlockKind::Wall => {
                let omega = match &block.angular_velocity {
                    None => [0.0; 3],
                    Some(w) if D == 2 && w.len() == 1 => [0.0, 0.0, w[0]],
                    Some(w) if D == 3 && w.len() == 3 => [w[0], w[1], w[2]],
                    Some(_) => {
                        return Err(err(
                            &key("angular_velocity"),
                            "needs 1 component in 2D, 3 in 3D".into(),
                        ))
                    }
                };
                let center: Vector<D> = match &block.center {
                    Some(c) => {
                        let c = resolve_coords(c, t).map_err(|m| err(&key("center"), m))?;
                        vector(&c)
                            .ok_or_else(|| err(&key("center"), format!("needs {D} components")))?
                    }
                    None => [0.0; D],
                };
                let m = WallMotion {
                    velocity,
                    omega,
                    center,
                };
                if m.is_fixed() {
                    (Kind::Wall, 0)
                } else {
                    walls.push(m);
                    (Kind::Wall, (walls.len() - 1) as u16)
                }
            }
        };
        // An unknown's velocity starts from the block's; a prescribed one comes from its motion.
        let initial_u = if kind.is_unknown() {
            velocity
        } else {
            [0.0; D]
        };
        match listed {
            Some(list) => {
                for (x, u) in list {
                    // Walls move with the block's rigid motion, not the file's velocities.
                    let u = if kind.is_unknown() { u } else { [0.0; D] };
                    particles.push(x, u, kind, material, motion);
                    block_of.push(b);
                }
            }
            None => fill_box(&lo, &hi, l, |x| {
                particles.push(x, initial_u, kind, material, motion);
                block_of.push(b);
            }),
        }
    }
    let policy = case.overlap;
    let keep =
        crate::preflight::find_overlaps(file, &particles.x, &block_of, &case.blocks, l, policy)?;
    if let Some(keep) = keep {
        let dropped = keep.iter().filter(|&&k| !k).count();
        particles = kept_particles(&particles, &keep);
        eprintln!(
            "mph: {file}: overlap = \"merge\": dropped {dropped} particle(s) closer than {} \
             spacings to a particle of an earlier block ({} remain)",
            crate::preflight::OVERLAP_FRACTION,
            particles.len()
        );
    }
    if particles.fluid_count() == 0 {
        return Err(MphError::Input(InputError::new(
            file,
            Some("block"),
            "the blocks contain no fluid particle (is every fluid block thinner than half a spacing?)",
        )));
    }

    let domain = match &case.domain {
        None => None,
        Some(d) => {
            let lo = resolve_coords(&d.min, t).map_err(|m| err("domain.min", m))?;
            let hi = resolve_coords(&d.max, t).map_err(|m| err("domain.max", m))?;
            let mut periodic = [false; D];
            for (k, p) in d.periodic.iter().enumerate().take(D) {
                periodic[k] = *p;
            }
            match (vector(&lo), vector(&hi)) {
                (Some(min), Some(max)) => Some(Domain { min, max, periodic }),
                _ => return Err(err("domain.min", format!("needs {D} components"))),
            }
        }
    };

    let initial_guess = case.solver.initial_guess;
    let mut mg = multigrid_params(method, &case.multigrid);
    if let Some(p) = mg.as_mut() {
        // The contrast of the materials the fluid particles are made of (docs/solver.md).
        let mut present = vec![false; model.materials.len()];
        for (k, &m) in particles.kind.iter().zip(&particles.material) {
            if k.is_unknown() {
                present[m as usize] = true;
            }
        }
        let contrast = material_contrast(
            (model.materials.iter().zip(&present))
                .filter(|(_, &p)| p)
                .map(|(m, _)| (m.shear_viscosity, m.bulk_viscosity)),
        );
        let setting = ContrastSetting {
            dimension: D,
            assembled: case.solver.operator.is_assembled(),
        };
        if let Some(line) = p.respond_to_contrast(contrast, setting, &case.multigrid) {
            eprintln!("mph: {file}: {line}");
        }
    }
    if D == 3 && mg.as_ref().is_some_and(|p| p.patch_smoother) {
        // A 3D vertex patch (8 cells) holds ~1,000 unknowns: dense factors of every patch
        // would take gigabytes already at l = 1e-3.
        return Err(err(
            "solver.method",
            "the vertex-patch smoother (patch-mgcg, multigrid.patch_smoother) is available in 2D only; use sa-cheb-mgcg in 3D".into(),
        ));
    }
    let mut solver = LinearSolver::new(
        method,
        CgParams {
            tolerance: case.solver.tolerance,
            max_iterations: case.solver.max_iterations,
        },
        mg,
    );
    solver.operator = case.solver.operator;
    Ok(SetupParts {
        model,
        particles,
        walls,
        domain,
        solver,
        initial_guess,
    })
}

/// The particles whose `keep` is true, renumbered (ids are creation indices).
fn kept_particles<const D: usize>(p: &Particles<D>, keep: &[bool]) -> Particles<D> {
    let mut out = Particles::<D>::default();
    for i in (0..p.len()).filter(|&i| keep[i]) {
        out.push(p.x[i], p.u[i], p.kind[i], p.material[i], p.motion[i]);
    }
    out
}

fn vector<const D: usize>(v: &[f64]) -> Option<Vector<D>> {
    if v.len() == D {
        Some(std::array::from_fn(|k| v[k]))
    } else {
        None
    }
}

/// Calls `f` with every lattice point (k + ½) l inside the box [lo, hi].
pub fn fill_box<const D: usize>(
    lo: &Vector<D>,
    hi: &Vector<D>,
    l: f64,
    mut f: impl FnMut(Vector<D>),
) {
    // Count of k with (k + ½) l < extent; the small slack absorbs round-off in extent / l.
    let counts: [usize; D] = std::array::from_fn(|k| {
        let n = ((hi[k] - lo[k]) / l - 0.5 - 1e-9).ceil();
        if n > 0.0 {
            n as usize
        } else {
            0
        }
    });
    let total: usize = counts.iter().product();
    for idx in 0..total {
        let mut rem = idx;
        let mut x = [0.0; D];
        for k in 0..D {
            let c = rem % counts[k];
            rem /= counts[k];
            x[k] = lo[k] + (c as f64 + 0.5) * l;
        }
        f(x);
    }
}

/// The model's form of a case's viscosity table (the friction angle as tan φ).
fn rheology(spec: &crate::case::ViscositySpec) -> Rheology {
    match *spec {
        crate::case::ViscositySpec::HerschelBulkley {
            consistency,
            flow_index,
            yield_stress,
            friction_angle,
            regularisation,
        } => Rheology {
            consistency,
            flow_index,
            cohesion: yield_stress,
            friction: friction_angle.to_radians().tan(),
            regularisation,
        },
    }
}
