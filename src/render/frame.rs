//! One particle state to draw: positions, wall flags and the value of the drawn field, from a
//! frame file of a run (`frames/particles_<step>.vtu`) or from a simulation in memory.

use super::Field;
use crate::io::vtk::read_frame;
use crate::particles::Kind;
use crate::simulation::Simulation;
use crate::vecd;
use std::path::Path;

/// The particles of one frame as the renderer needs them.
#[derive(Debug, Clone, PartialEq)]
pub struct Frame {
    pub step: usize,
    /// Simulated time (s).
    pub time: f64,
    /// Positions (m); z = 0 in 2D.
    pub x: Vec<[f64; 3]>,
    pub wall: Vec<bool>,
    /// The field's value per particle (SI units; the material index for [`Field::Material`]).
    pub value: Vec<f64>,
}

impl Frame {
    /// Reads a frame written by `mph run` (the `.vtu` reader of [`crate::io::vtk`]).
    pub fn read(path: &Path, step: usize, time: f64, field: Field) -> Result<Frame, String> {
        let data = read_frame(path).map_err(|e| format!("cannot read the frame: {e}"))?;
        let n = data.points.len();
        let get = |name: &str, comps: usize| -> Result<&[f64], String> {
            match data.array(name) {
                Some((v, c)) if c == comps && v.len() == n * comps => Ok(v),
                _ => Err(format!(
                    "{}: the frame has no {comps}-component point array `{name}`",
                    path.display()
                )),
            }
        };
        let kind = get("type", 1)?;
        let value = match field {
            Field::Speed => get("velocity", 3)?
                .chunks_exact(3)
                .map(|u| (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt())
                .collect(),
            Field::Pressure => get("pressure", 1)?.to_vec(),
            Field::Strain => get("strain", 1)?.to_vec(),
            Field::Material => get("material", 1)?.to_vec(),
        };
        Ok(Frame {
            step,
            time,
            wall: kind.iter().map(|&k| k != 0.0).collect(),
            x: data.points,
            value,
        })
    }

    /// The current state of a simulation (for the quick-look picture at the end of a run,
    /// which must not depend on frames having been written).
    pub fn of_simulation<const D: usize>(sim: &Simulation<D>, field: Field) -> Frame {
        let p = &sim.particles;
        let value = match field {
            Field::Speed => p.u.iter().map(vecd::norm).collect(),
            Field::Pressure => p.pressure.clone(),
            Field::Strain => p.strain.clone(),
            Field::Material => p.material.iter().map(|&m| m as f64).collect(),
        };
        Frame {
            step: sim.step,
            time: sim.time(),
            x: p.x.iter().map(vecd::to3).collect(),
            wall: p.kind.iter().map(|&k| k != Kind::Fluid).collect(),
            value,
        }
    }
}

/// What all frames of a picture or an animation share: the bounding box of every particle and
/// the range of the field over the fluid, so axes and colours mean the same in every frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Extent {
    pub lo: [f64; 3],
    pub hi: [f64; 3],
    pub vmin: f64,
    pub vmax: f64,
}

impl Extent {
    pub const EMPTY: Extent = Extent {
        lo: [f64::INFINITY; 3],
        hi: [f64::NEG_INFINITY; 3],
        vmin: f64::INFINITY,
        vmax: f64::NEG_INFINITY,
    };

    /// With `robust`, the field's range is its 1st to 99th percentile over the fluid, so a
    /// few extreme particles (pressure and strain at the free surface) do not squeeze the
    /// colours of all the others into one end of the map.
    pub fn of(frame: &Frame, robust: bool) -> Extent {
        let mut e = Extent::EMPTY;
        for x in &frame.x {
            for k in 0..3 {
                e.lo[k] = e.lo[k].min(x[k]);
                e.hi[k] = e.hi[k].max(x[k]);
            }
        }
        let mut values: Vec<f64> = (0..frame.x.len())
            .filter(|&i| !frame.wall[i] && frame.value[i].is_finite())
            .map(|i| frame.value[i])
            .collect();
        if values.is_empty() {
            return e;
        }
        let n = values.len();
        let (lo, hi) = if robust {
            (n / 100, n - 1 - n / 100)
        } else {
            (0, n - 1)
        };
        // Order statistics: the same values whatever the selection algorithm does.
        e.vmin = *values.select_nth_unstable_by(lo, f64::total_cmp).1;
        e.vmax = *values.select_nth_unstable_by(hi, f64::total_cmp).1;
        e
    }

    /// Min and max are exact, so merging in any order gives the same result.
    pub fn merge(self, o: Extent) -> Extent {
        let mut e = self;
        for k in 0..3 {
            e.lo[k] = e.lo[k].min(o.lo[k]);
            e.hi[k] = e.hi[k].max(o.hi[k]);
        }
        e.vmin = e.vmin.min(o.vmin);
        e.vmax = e.vmax.max(o.vmax);
        e
    }
}
