//! `mph import`: the authors' MphImplicit input (PARAMS.data, PARTICLES.grid) as a case:
//! `case.toml` plus one particle list per particle type. The file formats themselves (and
//! what is refused in them) are in [`crate::io::mph_implicit`].

use super::report;
use crate::case::{
    BlockKind, BlockSpec, Case, Coord, DomainSpec, MaterialSpec, SolverParams, ViscositySpec,
    WettingSpec,
};
use crate::error::{InputError, MphError, RunError};
use crate::io::atomic::write_atomic;
use crate::io::mph_implicit::{
    looks_like_grid, looks_like_params, parse_grid, Grid, GridParticle, Params,
};
use crate::io::particle_list::write_particle_list;
use crate::linalg::Precision;
use crate::multigrid::{material_contrast, MultigridOverrides, MultigridParams};
use crate::simulation::InitialGuess;
use crate::solver::{Method, OperatorMode};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

#[derive(clap::Args)]
pub struct Args {
    data: PathBuf,
    grid: PathBuf,
    /// Output directory for case.toml and the particle lists type<N>.csv.
    #[arg(long)]
    out: PathBuf,
}

pub fn main(args: Args) -> ExitCode {
    match import(&args.data, &args.grid, &args.out) {
        Ok(s) => {
            for n in &s.notes {
                eprintln!("mph: note: {n}");
            }
            let types: Vec<String> = s
                .types
                .iter()
                .map(|(t, n)| format!("type {t}: {n}"))
                .collect();
            println!(
                "mph: wrote {} ({}D; {}); run it with `mph run {}`",
                s.case_path.display(),
                s.dimension,
                types.join(", "),
                s.case_path.display()
            );
            ExitCode::SUCCESS
        }
        Err(e) => report(&e),
    }
}

/// Refuses a parameter file given where the particle file belongs, or the other way round
/// (the swapped pair otherwise fails with "unknown key `line 1: 0.0`"). The error names the
/// misplaced file: `x.grid: looks like a particle grid file, not a parameter file: …`.
fn check_order(
    data_text: &str,
    data_file: &str,
    grid_text: &str,
    grid_file: &str,
) -> Result<(), InputError> {
    const ORDER: &str = "the order is `mph import PARAMS.data PARTICLES.grid`";
    if looks_like_grid(data_text) {
        return Err(InputError::new(
            data_file,
            None,
            format!("looks like a particle grid file, not a parameter file: {ORDER}"),
        ));
    }
    if looks_like_params(grid_text) {
        return Err(InputError::new(
            grid_file,
            None,
            format!("looks like a parameter file, not a particle grid file: {ORDER}"),
        ));
    }
    Ok(())
}

/// What [`import`] wrote.
#[derive(Debug, Clone)]
pub struct ImportSummary {
    pub case_path: PathBuf,
    pub dimension: usize,
    /// (type, particle count) of each type present.
    pub types: Vec<(u32, usize)>,
    /// Accepted keys that have no effect, with why.
    pub notes: Vec<String>,
}

/// What [`convert`] makes of a `.data`/`.grid` pair.
#[derive(Debug, Clone)]
pub struct Converted {
    pub case: Case,
    /// (file name `type<N>.csv`, its particles) per block.
    pub lists: Vec<(String, Vec<GridParticle>)>,
    /// Accepted keys that have no effect, with why.
    pub notes: Vec<String>,
}

/// The reference code's HBP keys, checked for the types present.
const HBP_KEYS: [&str; 5] = [
    "PseudoplasticFlowConsistencyIndexK",
    "PseudoplasticFlowBehaviorIndexN",
    "PapanastasiouRegularizationIndexM",
    "MohrCoulombInterceptC",
    "MohrCoulombFrictionAnglePhi",
];

/// A type's `shear_viscosity` or `viscosity` table (exactly one is set).
type TypeViscosity = (Option<f64>, Option<ViscositySpec>);

/// Each type's viscosity: `ShearViscosity` (Newtonian), or the HBP keys in its place (a
/// Herschel–Bulkley table; a Newtonian μ = K where n = 1 and c = φ = 0, the same law). Errors
/// name the `.data` key, the line and the type.
fn import_viscosity(
    params: &Params,
    by_type: &BTreeMap<u32, Vec<GridParticle>>,
) -> Result<Vec<TypeViscosity>, InputError> {
    let given: Vec<&str> = HBP_KEYS.iter().copied().filter(|k| params.has(k)).collect();
    if given.is_empty() {
        let mu = params.required("ShearViscosity")?;
        return Ok(mu.into_iter().map(|m| (Some(m), None)).collect());
    }
    if params.has("ShearViscosity") {
        return Err(params.err(
            "ShearViscosity",
            format!(
                "given together with {}: the viscoplastic keys replace ShearViscosity, give one or the other",
                given.join(", ")
            ),
        ));
    }
    let k = params.required(HBP_KEYS[0])?;
    let or = |key: &str, default: f64| -> Result<Vec<f64>, InputError> {
        Ok(params.values(key)?.unwrap_or(vec![default; 4]))
    };
    let (n, m, c, phi) = (
        or(HBP_KEYS[1], 1.0)?,
        or(HBP_KEYS[2], 0.0)?,
        or(HBP_KEYS[3], 0.0)?,
        or(HBP_KEYS[4], 0.0)?,
    );
    for &t in by_type.keys() {
        let t = t as usize;
        let bad = |key: &str, what: String| Err(params.err(key, format!("type {t}: {what}")));
        if k[t] < 0.0 {
            return bad(HBP_KEYS[0], format!("consistency {} must be >= 0", k[t]));
        }
        if n[t] <= 0.0 {
            return bad(HBP_KEYS[1], format!("flow index {} must be > 0", n[t]));
        }
        if m[t] < 0.0 {
            return bad(HBP_KEYS[2], format!("regularisation {} must be >= 0", m[t]));
        }
        if c[t] < 0.0 {
            return bad(HBP_KEYS[3], format!("cohesion {} must be >= 0", c[t]));
        }
        if !(0.0..90.0).contains(&phi[t]) {
            return bad(
                HBP_KEYS[4],
                format!("friction angle {} must be in [0, 90) degrees", phi[t]),
            );
        }
        if (c[t] > 0.0 || phi[t] > 0.0) && m[t] <= 0.0 {
            return bad(
                HBP_KEYS[2],
                format!(
                    "must be > 0 with a yield stress (c = {}, φ = {}): mph regularises the plug, got {}",
                    c[t], phi[t], m[t]
                ),
            );
        }
    }
    Ok((0..4)
        .map(|t| {
            if n[t] == 1.0 && c[t] == 0.0 && phi[t] == 0.0 {
                (Some(k[t]), None)
            } else {
                (
                    None,
                    Some(ViscositySpec::HerschelBulkley {
                        consistency: k[t],
                        flow_index: n[t],
                        yield_stress: c[t],
                        friction_angle: phi[t],
                        regularisation: m[t],
                    }),
                )
            }
        })
        .collect())
}

/// Builds the case (with `file` blocks named `type<N>.csv`) for a parameter set and grid, and
/// the particle list of each block. `data_file`/`grid_file` name the inputs in errors.
pub fn convert(
    params: &Params,
    grid: &Grid,
    name: &str,
    grid_file: &str,
) -> Result<Converted, InputError> {
    let dim = grid.dimension();
    let mut notes = params.overridden.clone();
    let mut by_type: BTreeMap<u32, Vec<GridParticle>> = BTreeMap::new();
    for (i, p) in grid.particles.iter().enumerate() {
        let line = format!("line {}", i + 3);
        match p.kind {
            0..=3 => {}
            4 | 5 => return Err(InputError::new(grid_file, Some(&line), format!("particle type {} (the authors' extra walls/solids) is not supported: only types 0, 1 (fluid) and 2, 3 (walls with Wall2/Wall3 motion) can be imported", p.kind))),
            k => return Err(InputError::new(grid_file, Some(&line), format!("unknown particle type {k}: expected 0–3"))),
        }
        for k in 0..dim {
            let [lo, hi] = grid.bounds[k];
            if !(p.x[k] >= lo && p.x[k] < hi) {
                return Err(InputError::new(grid_file, Some(&line), format!("particle at {:?} lies outside the periodic domain [{lo}, {hi}) on axis {k}", p.x)));
            }
        }
        by_type.entry(p.kind).or_default().push(*p);
    }
    if !by_type.keys().any(|&k| k <= 1) {
        return Err(InputError::new(
            grid_file,
            None,
            "no fluid particle (type 0 or 1)",
        ));
    }
    let dt = params.required("Dt")?[0];
    if dt <= 0.0 {
        return Err(params.err("Dt", format!("must be > 0, got {dt}")));
    }
    let end = params.required("EndTime")?[0];
    if end <= grid.start_time {
        return Err(params.err(
            "EndTime",
            format!(
                "must be later than the grid's start time {}, got {end}",
                grid.start_time
            ),
        ));
    }
    let ratio_p = params.scalar_or("RadiusRatioP", 1.75)?;
    let ratio_v = params.scalar_or("RadiusRatioV", 3.5)?;
    let density = params.required("Density")?;
    let kappa = params.required("BulkModulus")?;
    let lambda = params.required("BulkViscosity")?;
    let viscosity = import_viscosity(params, &by_type)?;
    let sigma = params.values("SurfaceTension")?.unwrap_or(vec![0.0; 4]);
    for &k in by_type.keys() {
        let s = sigma[k as usize];
        if s < 0.0 {
            return Err(params.err(
                "SurfaceTension",
                format!("type {k} has surface tension {s}: must be >= 0"),
            ));
        }
    }
    let with_tension = by_type.keys().any(|&k| sigma[k as usize] > 0.0);
    // The reference defaults: h_a = 3.5 l, every interaction ratio 1.
    let ratio_a = params.scalar_or("RadiusRatioA", 3.5)?;
    if ratio_a < 1.0 {
        return Err(params.err("RadiusRatioA", format!("must be >= 1, got {ratio_a}")));
    }
    let mut ratio = [[1.0; 4]; 4];
    for a in 0..4 {
        let key = format!("InteractionRatio(Type{a})");
        if let Some(v) = params.values(&key)? {
            ratio[a].copy_from_slice(&v);
        }
    }
    let types: Vec<usize> = by_type.keys().map(|&k| k as usize).collect();
    let mut wetting = Vec::new();
    for &a in &types {
        let key = format!("InteractionRatio(Type{a})");
        for &b in &types {
            let r = ratio[a][b];
            if !(0.0..=1.0).contains(&r) {
                return Err(params.err(
                    &key,
                    format!("the ratio to type {b} is {r}: must be in [0, 1]"),
                ));
            }
            if a == b && r != 1.0 {
                return Err(params.err(&key, format!("the ratio of type {a} with itself is {r}: mph takes 1 (a material attracts its own kind fully)")));
            }
            if b > a && r != ratio[b][a] {
                return Err(params.err(&key, format!("the ratio to type {b} is {r} but InteractionRatio(Type{b}) gives {} back: mph's [[wetting]] ratios are symmetric", ratio[b][a])));
            }
            if b > a && r != 1.0 {
                wetting.push(WettingSpec {
                    materials: vec![format!("type{a}"), format!("type{b}")],
                    ratio: Some(r),
                    contact_angle: None,
                });
            }
        }
    }
    if !with_tension {
        if params.has("RadiusRatioA") {
            notes.push("RadiusRatioA: the attraction radius only acts through surface tension, which is 0: no effect".into());
        }
        if !wetting.is_empty() {
            notes.push("InteractionRatio(TypeN): only scales the attraction (surface tension), which is 0: no effect".into());
        }
        wetting.clear();
    }
    if params.has("OutputInterval") {
        notes.push("OutputInterval: the authors' text output; steps.csv has every step".into());
    }
    let gravity = params.required("Gravity")?;
    if dim == 2 && gravity[2] != 0.0 {
        return Err(params.err(
            "Gravity",
            format!(
                "the grid is 2D (all z = 0) but gravity has z component {}",
                gravity[2]
            ),
        ));
    }
    // The periodic axes must hold 3 buckets (cells of max(2 h_p, h_v)).
    let reach = (2.0 * ratio_p).max(ratio_v) * grid.spacing;
    for k in 0..dim {
        let extent = grid.bounds[k][1] - grid.bounds[k][0];
        if extent < 3.0 * reach {
            return Err(InputError::new(grid_file, Some("line 2"), format!("the periodic domain is {extent} m long on axis {k}, shorter than 3 interaction reaches ({} m); mph needs at least that", 3.0 * reach)));
        }
    }
    let cut = |v: &[f64]| v[..dim].to_vec();
    let mut materials = Vec::new();
    let mut blocks = Vec::new();
    let mut lists = Vec::new();
    for (&k, list) in &by_type {
        let i = k as usize;
        let mname = format!("type{k}");
        materials.push(MaterialSpec {
            name: mname.clone(),
            density: density[i],
            shear_viscosity: viscosity[i].0,
            viscosity: viscosity[i].1.clone(),
            bulk_viscosity: lambda[i],
            bulk_modulus: kappa[i],
            surface_tension: sigma[i],
        });
        let file = format!("{mname}.csv");
        let mut block = BlockSpec {
            name: Some(format!("type {k}")),
            kind: if k <= 1 {
                BlockKind::Fluid
            } else {
                BlockKind::Wall
            },
            material: mname,
            min: Vec::new(),
            max: Vec::new(),
            file: Some(file.clone()),
            velocity: None,
            angular_velocity: None,
            center: None,
        };
        if k >= 2 {
            let key = format!("Wall{k}");
            if let Some(w) = params.wall(&key)? {
                if dim == 2 && (w.velocity[2] != 0.0 || w.omega[0] != 0.0 || w.omega[1] != 0.0) {
                    return Err(params.err(
                        &key,
                        "a 2D grid allows only in-plane velocity and Omega about z",
                    ));
                }
                if w.velocity.iter().chain(&w.omega).any(|&v| v != 0.0) {
                    block.velocity = Some(cut(&w.velocity));
                    block.angular_velocity = Some(if dim == 2 {
                        vec![w.omega[2]]
                    } else {
                        w.omega.to_vec()
                    });
                    block.center = Some(cut(&w.center).into_iter().map(Coord::Value).collect());
                }
            }
        }
        blocks.push(block);
        lists.push((file, list.clone()));
    }
    // The fluid types' contrast decides the 3D operator, as it does for the shipped cases.
    let contrast = material_contrast(
        by_type
            .keys()
            .filter(|&&k| k <= 1)
            .map(|&k| (viscosity[k as usize].0.unwrap_or(0.0), lambda[k as usize])),
    );
    let (solver, multigrid, note) = recommended_solver(dim, ratio_p, ratio_v, contrast);
    notes.push(note);
    let case = Case {
        name: Some(name.to_string()),
        dimension: dim,
        spacing: grid.spacing,
        time_step: dt,
        end_time: end - grid.start_time,
        output_interval: params.scalar_or("VtkOutputInterval", 0.0)?,
        gravity: cut(&gravity),
        pressure_radius_ratio: ratio_p,
        viscosity_radius_ratio: ratio_v,
        wall_layers: 4,
        verlet_skin_ratio: crate::neighbor::VERLET_SKIN_RATIO,
        attraction_radius_ratio: if with_tension { ratio_a } else { 3.5 },
        wetting,
        solver,
        multigrid,
        guards: Default::default(),
        output: Default::default(),
        domain: Some(DomainSpec {
            min: (0..dim).map(|k| Coord::Value(grid.bounds[k][0])).collect(),
            max: (0..dim).map(|k| Coord::Value(grid.bounds[k][1])).collect(),
            periodic: vec![true; dim],
        }),
        materials,
        blocks,
        overlap: Default::default(),
    };
    Ok(Converted { case, lists, notes })
}

/// The solver of an imported case: `mph`'s recommended one for its dimension, as the shipped
/// cases set it, not the reference code's choices (an imported case is run to be compared, and
/// the comparison should be with `mph` at its best). With the note that says so and how to
/// get the reference's initial guess back.
///
/// - Both dimensions: `sa-cheb-mgcg`, tolerance 1e-6 (the reference's stopping rule), the
///   quadratic initial guess 3uₙ − 3uₙ₋₁ + uₙ₋₂ (the reference starts from uₙ: ~20 % more
///   iterations, docs/solver.md).
/// - 3D, one material or a contrast below the multigrid's threshold: the matrix-free operator
///   with the unsmoothed first transfer it needs, and the cycle's viscous operator within h_p
///   (`cases/dam_break_3d.toml`: 1.7× faster steps and 2.5× less memory than the assembled A,
///   docs/performance.md).
/// - 3D above the threshold: A assembled as its upper triangle with f32 cycle values
///   (`cases/inclusions_3d.toml`), because the contrast responses (rigid-body deflation, the
///   inclusions' blocks) read the assembled A.
fn recommended_solver(
    dim: usize,
    ratio_p: f64,
    ratio_v: f64,
    contrast: f64,
) -> (SolverParams, MultigridOverrides, String) {
    let mut solver = SolverParams {
        method: Method::SaChebMgcg,
        initial_guess: InitialGuess::Quadratic,
        ..SolverParams::default()
    };
    let mut multigrid = MultigridOverrides::default();
    let threshold = MultigridParams::smoothed_chebyshev().contrast_threshold;
    let what = if dim == 3 && contrast < threshold {
        solver.operator = OperatorMode::MatrixFree;
        multigrid.smooth_fine_transfer = Some(false);
        if ratio_p < ratio_v {
            multigrid.cycle_viscosity_radius_ratio = Some(ratio_p);
        }
        "the 3D matrix-free operator (solver.operator = \"matrix-free\")"
    } else if dim == 3 {
        solver.operator = OperatorMode::AssembledUpper;
        multigrid.precision = Some(Precision::F32);
        "the assembled upper triangle for the materials' contrast \
         (solver.operator = \"assembled-upper\")"
    } else {
        "the assembled operator"
    };
    let note = format!(
        "solver: mph's recommended settings, sa-cheb-mgcg with {what} and the quadratic \
         initial guess; the reference code starts each solve from the previous velocity \
         (add --set solver.initial_guess=previous to compare iteration by iteration)"
    );
    (solver, multigrid, note)
}

/// `mph import PARAMS.data PARTICLES.grid --out DIR`: writes `DIR/case.toml` and
/// `DIR/type<N>.csv`. Nothing is written if the inputs are refused.
pub fn import(data: &Path, grid: &Path, out_dir: &Path) -> Result<ImportSummary, MphError> {
    let data_file = data.display().to_string();
    let grid_file = grid.display().to_string();
    let read = |p: &Path, f: &str| {
        std::fs::read_to_string(p)
            .map_err(|e| MphError::Input(InputError::new(f, None, format!("cannot read: {e}"))))
    };
    let (data_text, grid_text) = (read(data, &data_file)?, read(grid, &grid_file)?);
    check_order(&data_text, &data_file, &grid_text, &grid_file)?;
    let params = Params::parse(&data_text, &data_file)?;
    let g = parse_grid(&grid_text, &grid_file)?;
    let name = data
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .filter(|s| !s.is_empty() && s != "." && s != "..")
        .unwrap_or_else(|| "imported".into());
    let Converted { case, lists, notes } = convert(&params, &g, &name, &grid_file)?;
    case.validate(&format!("{data_file} (converted)"))?;
    std::fs::create_dir_all(out_dir).map_err(|e| {
        MphError::Input(InputError::new(
            out_dir.display().to_string(),
            None,
            format!("cannot create the output directory: {e}"),
        ))
    })?;
    let dim = case.dimension;
    let write_err = |p: &Path, e: std::io::Error| {
        MphError::Run(RunError::new(format!(
            "could not write {}: {e}",
            p.display()
        )))
    };
    let mut types = Vec::new();
    for (file, list) in &lists {
        let path = out_dir.join(file);
        let result = if dim == 2 {
            let v: Vec<([f64; 2], [f64; 2])> = list
                .iter()
                .map(|p| ([p.x[0], p.x[1]], [p.v[0], p.v[1]]))
                .collect();
            write_particle_list::<2>(&path, &v)
        } else {
            let v: Vec<([f64; 3], [f64; 3])> = list.iter().map(|p| (p.x, p.v)).collect();
            write_particle_list::<3>(&path, &v)
        };
        result.map_err(|e| write_err(&path, e))?;
        types.push((list[0].kind, list.len()));
    }
    let case_path = out_dir.join("case.toml");
    let mut text = format!(
        "# Imported by `mph import` from {data_file} and {grid_file}.\n# The grid's start time {} is t = 0 here; end_time = EndTime − start time.\n",
        g.start_time
    );
    for n in &notes {
        text.push_str(&format!("# {n}\n"));
    }
    text.push_str(&case.to_toml_string());
    write_atomic(&case_path, |w| w.write_all(text.as_bytes()))
        .map_err(|e| write_err(&case_path, e))?;
    Ok(ImportSummary {
        case_path,
        dimension: dim,
        types,
        notes,
    })
}
