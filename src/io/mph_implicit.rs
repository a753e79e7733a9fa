//! The file formats of the authors' reference code (Kondo's public MphImplicit): a parameter
//! file `*.data` and a particle file `*.grid`, read and written here; `mph import`
//! ([`crate::cli::import`]) converts a pair into our case format, and [`write_grid`] writes a
//! particle state in the `.grid` layout, so results can be compared particle by particle.
//!
//! `.grid`: line 1 the start time; line 2 `count spacing xmin xmax ymin ymax zmin zmax` (the
//! domain is periodic with these bounds, on every axis); then `type x y z vx vy vz` per
//! particle. Types 0, 1 are fluids, 2, 3 walls (rigid motion from `Wall2`/`Wall3` of the
//! `.data`); 4, 5 (the authors' further walls and solids) are refused. A file whose particles
//! all have z = 0 and vz = 0 is 2D.
//!
//! `.data`: `Key value…` per line, `#` starts a comment (the reference reader skips lines
//! that start with `#`; a `#` later in a line ends it here too). CRLF line ends are read, and
//! a repeated key takes its last value, as the reference reader does. Per-type keys have four values (types
//! 0–3). Everything that would change the physics but that `mph` does not model is refused
//! with a message naming the file, the line, the key and the value. `SurfaceTension` (per
//! type), `RadiusRatioA` (the attraction radius, default 3.5) and `InteractionRatio(TypeN)`
//! (the type-pair factors of the attraction, default 1) become the materials'
//! `surface_tension`, `attraction_radius_ratio` and `[[wetting]]` (symmetric ratios only;
//! with zero surface tension they have no effect).
//! The viscoplastic keys of the authors' HBP code, per type and in place of `ShearViscosity`
//! (`PseudoplasticFlowConsistencyIndexK` K, `PseudoplasticFlowBehaviorIndexN` n,
//! `PapanastasiouRegularizationIndexM` m, `MohrCoulombInterceptC` c,
//! `MohrCoulombFrictionAnglePhi` φ in degrees; K required, n = 1 and m = c = φ = 0 by
//! default), become a `viscosity = { model = "herschel-bulkley", … }` table, or
//! `shear_viscosity = K` for a type with n = 1 and c = φ = 0 (the same law, and the same bits).
//! `OutputInterval` (the authors' text output) is accepted and ignored: `steps.csv` has every
//! step.

use crate::error::InputError;
use crate::io::atomic::write_atomic;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// One particle of a `.grid` file.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GridParticle {
    pub kind: u32,
    pub x: [f64; 3],
    pub v: [f64; 3],
}

/// A whole `.grid` file.
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    pub start_time: f64,
    pub spacing: f64,
    /// [min, max] per axis.
    pub bounds: [[f64; 2]; 3],
    pub particles: Vec<GridParticle>,
}

impl Grid {
    /// 2 if every particle has z = 0 and vz = 0, else 3.
    pub fn dimension(&self) -> usize {
        if self
            .particles
            .iter()
            .all(|p| p.x[2] == 0.0 && p.v[2] == 0.0)
        {
            2
        } else {
            3
        }
    }
}

fn numbers(
    file: &str,
    line: usize,
    text: &str,
    want: usize,
    what: &str,
) -> Result<Vec<f64>, InputError> {
    let key = format!("line {line}");
    let values: Vec<f64> = text
        .split_whitespace()
        .map(str::parse::<f64>)
        .collect::<Result<_, _>>()
        .map_err(|e| {
            InputError::new(
                file,
                Some(&key),
                format!("{what}: not a number in {text:?}: {e}"),
            )
        })?;
    if values.len() != want {
        return Err(InputError::new(
            file,
            Some(&key),
            format!(
                "{what}: expected {want} values, got {} in {text:?}",
                values.len()
            ),
        ));
    }
    if let Some(v) = values.iter().find(|v| !v.is_finite()) {
        return Err(InputError::new(
            file,
            Some(&key),
            format!("{what}: {v} is not finite"),
        ));
    }
    Ok(values)
}

/// Parses a `.grid` file; `file` names it in errors.
pub fn parse_grid(text: &str, file: &str) -> Result<Grid, InputError> {
    let mut lines = text
        .lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty());
    let (n1, l1) = lines.next().ok_or_else(|| {
        InputError::new(file, None, "empty file: expected the start time on line 1")
    })?;
    let start_time = numbers(file, n1 + 1, l1, 1, "the start time")?[0];
    let (n2, l2) = lines.next().ok_or_else(|| {
        InputError::new(
            file,
            None,
            "expected `count spacing xmin xmax ymin ymax zmin zmax` on line 2",
        )
    })?;
    let head = numbers(
        file,
        n2 + 1,
        l2,
        8,
        "`count spacing xmin xmax ymin ymax zmin zmax`",
    )?;
    let key2 = format!("line {}", n2 + 1);
    if head[0] < 0.0 || head[0].fract() != 0.0 {
        return Err(InputError::new(
            file,
            Some(&key2),
            format!("the particle count must be a whole number, got {}", head[0]),
        ));
    }
    let count = head[0] as usize;
    let spacing = head[1];
    if spacing <= 0.0 {
        return Err(InputError::new(
            file,
            Some(&key2),
            format!("the spacing must be > 0, got {spacing}"),
        ));
    }
    let bounds = [[head[2], head[3]], [head[4], head[5]], [head[6], head[7]]];
    let mut particles = Vec::with_capacity(count);
    for (n, line) in lines {
        let v = numbers(file, n + 1, line, 7, "particle `type x y z vx vy vz`")?;
        if v[0] < 0.0 || v[0].fract() != 0.0 || v[0] > 1e6 {
            return Err(InputError::new(
                file,
                Some(&format!("line {}", n + 1)),
                format!("the particle type must be a whole number, got {}", v[0]),
            ));
        }
        particles.push(GridParticle {
            kind: v[0] as u32,
            x: [v[1], v[2], v[3]],
            v: [v[4], v[5], v[6]],
        });
    }
    if particles.len() != count {
        return Err(InputError::new(
            file,
            Some(&key2),
            format!(
                "line 2 announces {count} particles, the file lists {}",
                particles.len()
            ),
        ));
    }
    Ok(Grid {
        start_time,
        spacing,
        bounds,
        particles,
    })
}

/// Writes `grid` in the `.grid` layout (numbers in shortest round-trip form).
pub fn write_grid(path: &Path, grid: &Grid) -> std::io::Result<()> {
    write_atomic(path, |w| {
        writeln!(w, "{:?}", grid.start_time)?;
        let b = &grid.bounds;
        writeln!(
            w,
            "{} {:?} {:?} {:?} {:?} {:?} {:?} {:?}",
            grid.particles.len(),
            grid.spacing,
            b[0][0],
            b[0][1],
            b[1][0],
            b[1][1],
            b[2][0],
            b[2][1]
        )?;
        for p in &grid.particles {
            writeln!(
                w,
                "{} {:?} {:?} {:?} {:?} {:?} {:?}",
                p.kind, p.x[0], p.x[1], p.x[2], p.v[0], p.v[1], p.v[2]
            )?;
        }
        Ok(())
    })
}

/// Rigid motion of a wall type (`Wall2`/`Wall3`).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct WallParams {
    pub center: [f64; 3],
    pub velocity: [f64; 3],
    pub omega: [f64; 3],
}

/// The parameters of a `.data` file, with the line each came from.
#[derive(Debug, Clone, Default)]
pub struct Params {
    /// key → (values, line number).
    entries: BTreeMap<String, (Vec<String>, usize)>,
    file: String,
    /// Keys given more than once, with the lines (for the import's notes).
    pub overridden: Vec<String>,
}

/// Keys of `.data` files and their number of values.
const KEYS: &[(&str, usize)] = &[
    ("Dt", 1),
    ("OutputInterval", 1),
    ("VtkOutputInterval", 1),
    ("EndTime", 1),
    ("RadiusRatioA", 1),
    ("RadiusRatioP", 1),
    ("RadiusRatioV", 1),
    ("Density", 4),
    ("BulkModulus", 4),
    ("BulkViscosity", 4),
    ("ShearViscosity", 4),
    ("PseudoplasticFlowBehaviorIndexN", 4),
    ("PseudoplasticFlowConsistencyIndexK", 4),
    ("PapanastasiouRegularizationIndexM", 4),
    ("MohrCoulombInterceptC", 4),
    ("MohrCoulombFrictionAnglePhi", 4),
    ("SurfaceTension", 4),
    ("InteractionRatio(Type0)", 4),
    ("InteractionRatio(Type1)", 4),
    ("InteractionRatio(Type2)", 4),
    ("InteractionRatio(Type3)", 4),
    ("Gravity", 3),
    ("Wall2", 12),
    ("Wall3", 12),
];

impl Params {
    /// Whether the file sets `key`.
    pub fn has(&self, key: &str) -> bool {
        self.entries.contains_key(key)
    }

    /// Parses a `.data` file; `file` names it in errors.
    pub fn parse(text: &str, file: &str) -> Result<Self, InputError> {
        let mut entries = BTreeMap::new();
        let mut overridden = Vec::new();
        // `lines` strips a CRLF ending too, and `split_whitespace` any stray `\r`.
        for (n, raw) in text.lines().enumerate() {
            let line = raw.split('#').next().unwrap_or("");
            let mut tokens = line.split_whitespace();
            let Some(key) = tokens.next() else { continue };
            let values: Vec<String> = tokens.map(str::to_string).collect();
            let at = format!("line {}: {key}", n + 1);
            let Some(&(_, want)) = KEYS.iter().find(|(k, _)| *k == key) else {
                let known: Vec<&str> = KEYS.iter().map(|k| k.0).collect();
                return Err(InputError::new(
                    file,
                    Some(&at),
                    format!("unknown key (mph cannot tell whether it changes the physics); known keys: {}", known.join(", ")),
                ));
            };
            if values.len() != want {
                return Err(InputError::new(
                    file,
                    Some(&at),
                    format!("expected {want} values, got {}: {values:?}", values.len()),
                ));
            }
            // The reference reader keeps the last of repeated keys; so do we, and say so.
            if let Some((_, earlier)) = entries.insert(key.to_string(), (values, n + 1)) {
                overridden.push(format!(
                    "{key}: given on line {earlier} and again on line {}; the last is used, as the reference code does",
                    n + 1
                ));
            }
        }
        Ok(Self {
            entries,
            file: file.to_string(),
            overridden,
        })
    }

    /// An error at `key` (naming the file and the line it came from).
    pub fn err(&self, key: &str, message: impl Into<String>) -> InputError {
        let at = match self.entries.get(key) {
            Some((_, line)) => format!("line {line}: {key}"),
            None => key.to_string(),
        };
        InputError::new(&self.file, Some(&at), message)
    }

    /// The numbers of `key`, or None if absent.
    pub fn values(&self, key: &str) -> Result<Option<Vec<f64>>, InputError> {
        let Some((values, _)) = self.entries.get(key) else {
            return Ok(None);
        };
        values
            .iter()
            .map(|v| {
                v.parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| self.err(key, format!("not a finite number: {v:?}")))
            })
            .collect::<Result<Vec<_>, _>>()
            .map(Some)
    }

    pub fn required(&self, key: &str) -> Result<Vec<f64>, InputError> {
        self.values(key)?
            .ok_or_else(|| InputError::new(&self.file, Some(key), "missing (required)"))
    }

    pub fn scalar_or(&self, key: &str, default: f64) -> Result<f64, InputError> {
        Ok(self.values(key)?.map(|v| v[0]).unwrap_or(default))
    }

    /// `Wall2`/`Wall3`: `Center x y z Velocity vx vy vz Omega wx wy wz`.
    pub fn wall(&self, key: &str) -> Result<Option<WallParams>, InputError> {
        let Some((tokens, _)) = self.entries.get(key) else {
            return Ok(None);
        };
        let mut out = WallParams::default();
        for (label, slot, at) in [("Center", 0, 0), ("Velocity", 1, 4), ("Omega", 2, 8)] {
            if tokens[at] != label {
                return Err(self.err(key, format!("expected `Center x y z Velocity vx vy vz Omega wx wy wz`, found {:?} where `{label}` belongs", tokens[at])));
            }
            let mut v = [0.0; 3];
            for k in 0..3 {
                let t = &tokens[at + 1 + k];
                v[k] = t
                    .parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| self.err(key, format!("{label}: not a finite number: {t:?}")))?;
            }
            match slot {
                0 => out.center = v,
                1 => out.velocity = v,
                _ => out.omega = v,
            }
        }
        Ok(Some(out))
    }
}

/// Whether `text` starts the way a `.grid` file does: a line with one number (the start
/// time), then a line of numbers whose first is a whole number (the particle count).
pub fn looks_like_grid(text: &str) -> bool {
    let mut lines = text.lines().filter(|l| !l.trim().is_empty());
    let numbers = |l: &str| -> Option<Vec<f64>> {
        l.split_whitespace()
            .map(|t| t.parse::<f64>().ok())
            .collect()
    };
    let time = lines.next().and_then(numbers);
    let head = lines.next().and_then(numbers);
    matches!((time, head), (Some(t), Some(h)) if t.len() == 1 && h.len() >= 2 && h[0] >= 0.0 && h[0].fract() == 0.0)
}

/// Whether `text` starts the way a `.data` file does: its first line that is not blank or a
/// comment begins with a known key (`Dt 0.002`).
pub fn looks_like_params(text: &str) -> bool {
    text.lines()
        .map(|l| l.split('#').next().unwrap_or(""))
        .find_map(|l| l.split_whitespace().next())
        .is_some_and(|key| KEYS.iter().any(|(k, _)| *k == key))
}

/// The `.grid` type of a particle: N for a material named `type<N>` (an imported case), else
/// 0 for fluid and 2 for walls.
pub fn grid_type(material_name: &str, fluid: bool) -> u32 {
    material_name
        .strip_prefix("type")
        .and_then(|n| n.parse::<u32>().ok())
        .filter(|&n| n <= 5 && (n <= 1) == fluid)
        .unwrap_or(if fluid { 0 } else { 2 })
}
