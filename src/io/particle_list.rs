//! Explicit particle lists for case blocks (`file = "fluid.csv"`): CSV, one particle per line,
//! header `x,y,vx,vy` (2D) or `x,y,z,vx,vy,vz` (3D), SI units. Numbers are written in Rust's
//! shortest round-trip form, so writing and reading back gives the same bits.

use crate::error::InputError;
use crate::io::atomic::write_atomic;
use crate::vecd::Vector;
use std::io::{self, Write};
use std::path::Path;

/// The header line of a particle list in dimension `dim`.
pub fn header(dim: usize) -> &'static str {
    if dim == 2 {
        "x,y,vx,vy"
    } else {
        "x,y,z,vx,vy,vz"
    }
}

/// Reads a particle list: positions and velocities. Errors name the file and the line.
pub fn read_particle_list<const D: usize>(
    path: &Path,
) -> Result<Vec<(Vector<D>, Vector<D>)>, InputError> {
    let file = path.display().to_string();
    let text = std::fs::read_to_string(path)
        .map_err(|e| InputError::new(&file, None, format!("cannot read the particle list: {e}")))?;
    let mut lines = text.lines().enumerate();
    let expected = header(D);
    match lines.next() {
        Some((_, h)) if h.trim().replace(' ', "") == expected => {}
        other => {
            return Err(InputError::new(
                &file,
                Some("line 1"),
                format!(
                    "expected the header `{expected}` ({D}D), got {:?}",
                    other.map(|(_, h)| h).unwrap_or("")
                ),
            ))
        }
    }
    let mut out = Vec::new();
    for (n, line) in lines {
        if line.trim().is_empty() {
            continue;
        }
        let key = format!("line {}", n + 1);
        let values: Vec<f64> = line
            .split(',')
            .map(|v| v.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|e| {
                InputError::new(&file, Some(&key), format!("not a number in {line:?}: {e}"))
            })?;
        if values.len() != 2 * D {
            return Err(InputError::new(
                &file,
                Some(&key),
                format!(
                    "expected {} values ({expected}), got {}",
                    2 * D,
                    values.len()
                ),
            ));
        }
        if let Some(v) = values.iter().find(|v| !v.is_finite()) {
            return Err(InputError::new(
                &file,
                Some(&key),
                format!("values must be finite, got {v}"),
            ));
        }
        out.push((
            std::array::from_fn(|k| values[k]),
            std::array::from_fn(|k| values[D + k]),
        ));
    }
    if out.is_empty() {
        return Err(InputError::new(&file, None, "the particle list is empty"));
    }
    Ok(out)
}

/// Writes a particle list (atomically).
pub fn write_particle_list<const D: usize>(
    path: &Path,
    particles: &[(Vector<D>, Vector<D>)],
) -> io::Result<()> {
    write_atomic(path, |w| {
        writeln!(w, "{}", header(D))?;
        for (x, u) in particles {
            let fields: Vec<String> = x.iter().chain(u.iter()).map(|v| format!("{v:?}")).collect();
            writeln!(w, "{}", fields.join(","))?;
        }
        Ok(())
    })
}
