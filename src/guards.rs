//! Run-time guards (`[guards]`): the failures of a particle run that produce no NaN but a
//! wrong answer — particles escaping the domain, fluid penetrating a wall, a time step too
//! large for the velocities reached. Checked after every step; each violation names the
//! particle (by its stable id), the step, the time and the position.

use crate::case::{Case, GuardAction, GuardsSpec};
use crate::error::RunError;
use crate::neighbor::{Domain, Neighbors};
use crate::particles::Particles;
use crate::simulation::Simulation;
use crate::vecd::{self, Vector};
use rayon::prelude::*;

/// The three guards, in the order they are checked.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Guard {
    Domain,
    WallPenetration,
    Cfl,
}

impl Guard {
    fn index(self) -> usize {
        self as usize
    }
}

/// The guard settings of a run plus what they have seen.
#[derive(Debug, Clone)]
pub struct Guards<const D: usize> {
    stop: bool,
    cfl_limit: f64,
    /// Absolute distance (m); 0 = off.
    wall_distance: f64,
    spacing: f64,
    dt: f64,
    /// Particles must stay in [lo, hi] on the axes that are not periodic.
    pub bounds: (Vector<D>, Vector<D>),
    periodic: [bool; D],
    warned: [bool; 3],
    /// Largest Courant number Δt · max|u| / l seen (a measure for choosing `cfl_limit`).
    pub max_cfl: f64,
    /// Smallest fluid–wall distance seen, in spacings.
    pub min_wall_distance: f64,
    /// Violations reported as warnings (`action = "warn"`).
    pub warnings: usize,
}

/// The closest pair of a fluid particle and a wall particle: what the wall-penetration
/// guard judges. A distributed run finds it on each rank's owned particles
/// ([`closest_wall_contact`]) and the ranks agree on the closest.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallContact<const D: usize> {
    pub distance: f64,
    pub fluid_id: u32,
    pub fluid_x: Vector<D>,
    pub wall_id: u32,
    pub wall_x: Vector<D>,
}

/// The closest fluid–wall pair in `nbrs` over the fluid particles `i` of `p` that
/// `include(i)` admits (a rank's owned ones; the lists of those must be complete). Ties go
/// to the lower ids, so the pair does not depend on threads nor on the particles' order.
pub fn closest_wall_contact<const D: usize>(
    p: &Particles<D>,
    nbrs: &Neighbors<D>,
    include: impl Fn(usize) -> bool + Sync,
) -> Option<WallContact<D>> {
    let (i, j, distance) = (0..p.len())
        .into_par_iter()
        .filter(|&i| p.kind[i].moves_with_solution() && include(i))
        .filter_map(|i| {
            let (r, j) = nbrs
                .range(i)
                .filter(|&e| p.kind[nbrs.j[e] as usize].is_boundary())
                .map(|e| (nbrs.distance(i, e, &p.x), nbrs.j[e] as usize))
                .min_by(|a, b| a.0.total_cmp(&b.0).then(p.id[a.1].cmp(&p.id[b.1])))?;
            Some((i, j, r))
        })
        .min_by(|a, b| a.2.total_cmp(&b.2).then(p.id[a.0].cmp(&p.id[b.0])))?;
    Some(WallContact {
        distance,
        fluid_id: p.id[i],
        fluid_x: p.x[i],
        wall_id: p.id[j],
        wall_x: p.x[j],
    })
}

impl<const D: usize> Guards<D> {
    /// The guards of `case` for `sim` at its start. `bounds` is the stored guard box of a
    /// restarted run; otherwise it is the `[domain]`, or the bounding box of all particles
    /// grown by `domain_margin` times its size on every side.
    pub fn new(case: &Case, sim: &Simulation<D>, bounds: Option<(Vector<D>, Vector<D>)>) -> Self {
        Self::with_positions(case, sim.domain.as_ref(), &sim.particles.x, bounds)
    }

    /// [`Self::new`] from the parts it reads: the run's domain, the positions of every
    /// particle (read only without a domain and without `bounds`, for the box around
    /// them), and the saved box of a restart.
    pub fn with_positions(
        case: &Case,
        domain: Option<&Domain<D>>,
        positions: &[Vector<D>],
        bounds: Option<(Vector<D>, Vector<D>)>,
    ) -> Self {
        let g: &GuardsSpec = &case.guards;
        let (bounds, periodic) = match (domain, bounds) {
            (Some(d), _) => ((d.min, d.max), d.periodic),
            (None, Some(b)) => (b, [false; D]),
            (None, None) => {
                let mut lo = [f64::INFINITY; D];
                let mut hi = [f64::NEG_INFINITY; D];
                for x in positions {
                    for k in 0..D {
                        lo[k] = lo[k].min(x[k]);
                        hi[k] = hi[k].max(x[k]);
                    }
                }
                for k in 0..D {
                    // A flat set-up (one layer) still gets room to move.
                    let size = (hi[k] - lo[k]).max(case.spacing);
                    lo[k] -= g.domain_margin * size;
                    hi[k] += g.domain_margin * size;
                }
                ((lo, hi), [false; D])
            }
        };
        Self {
            stop: g.action == GuardAction::Stop,
            cfl_limit: g.cfl_limit,
            wall_distance: g.wall_distance * case.spacing,
            spacing: case.spacing,
            dt: case.time_step,
            bounds,
            periodic,
            warned: [false; 3],
            max_cfl: 0.0,
            min_wall_distance: f64::INFINITY,
            warnings: 0,
        }
    }

    /// Checks the state after a step. A violation is an error if `action = "stop"`; with
    /// `"warn"` the first violation of each guard is returned as a message and the run goes on.
    pub fn check(&mut self, sim: &Simulation<D>) -> Result<Vec<String>, RunError> {
        let found = [
            self.domain(&sim.particles),
            self.wall(sim),
            self.cfl(&sim.particles),
        ];
        self.report(found, sim.step, sim.time())
    }

    /// The three guards of a distributed run after step `step` at `time`: the domain and
    /// CFL guards on this rank's owned particles `p`, the wall-penetration guard on
    /// `contact` (the closest fluid–wall pair of all ranks if this rank holds it, None
    /// otherwise) with `closest` the distance of that pair, which every rank records.
    pub fn check_on_rank(
        &mut self,
        p: &Particles<D>,
        contact: Option<&WallContact<D>>,
        closest: f64,
        step: usize,
        time: f64,
    ) -> Result<Vec<String>, RunError> {
        if closest.is_finite() {
            self.min_wall_distance = self.min_wall_distance.min(closest / self.spacing);
        }
        let wall = contact.and_then(|c| self.wall_violation(c));
        let found = [self.domain(p), wall, self.cfl(p)];
        self.report(found, step, time)
    }

    fn report(
        &mut self,
        found: [Option<(Guard, String)>; 3],
        step: usize,
        time: f64,
    ) -> Result<Vec<String>, RunError> {
        let mut warnings = Vec::new();
        for found in found {
            let Some((guard, message)) = found else {
                continue;
            };
            let message = format!("step {step} (t = {time:.6e} s): {message}");
            if self.stop {
                return Err(RunError::new(message));
            }
            self.warnings += 1;
            if !self.warned[guard.index()] {
                self.warned[guard.index()] = true;
                warnings.push(format!(
                    "{message} (guards.action = \"warn\": further warnings of this kind are \
                     counted in summary.json only)"
                ));
            }
        }
        Ok(warnings)
    }

    fn domain(&self, p: &Particles<D>) -> Option<(Guard, String)> {
        let (lo, hi) = &self.bounds;
        // Written so that a NaN coordinate counts as outside.
        let inside = |x: f64, k: usize| x >= lo[k] && x <= hi[k];
        let i =
            (0..p.len()).find(|&i| (0..D).any(|k| !self.periodic[k] && !inside(p.x[i][k], k)))?;
        Some((
            Guard::Domain,
            format!(
                "{} particle {} left the domain: it is at {:?}, the domain is {:?} to {:?} \
                 ([domain], or the initial bounding box grown by guards.domain_margin)",
                p.kind[i].name(),
                p.id[i],
                p.x[i],
                lo,
                hi
            ),
        ))
    }

    fn wall(&mut self, sim: &Simulation<D>) -> Option<(Guard, String)> {
        let p = &sim.particles;
        let nbrs = &sim.nbrs;
        // The closest wall neighbour of each fluid particle. Ties go to the lower index, so
        // the reported particle does not depend on threads.
        let worst = (0..p.len())
            .into_par_iter()
            .filter(|&i| p.kind[i].moves_with_solution())
            .filter_map(|i| {
                let (r, j) = nbrs
                    .range(i)
                    .filter(|&e| p.kind[nbrs.j[e] as usize].is_boundary())
                    .map(|e| (nbrs.distance(i, e, &p.x), nbrs.j[e]))
                    .min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1)))?;
                Some((i, j as usize, r))
            })
            .min_by(|a, b| a.2.total_cmp(&b.2).then(a.0.cmp(&b.0)));
        let (i, j, r) = worst?;
        self.min_wall_distance = self.min_wall_distance.min(r / self.spacing);
        self.wall_violation(&WallContact {
            distance: r,
            fluid_id: p.id[i],
            fluid_x: p.x[i],
            wall_id: p.id[j],
            wall_x: p.x[j],
        })
    }

    /// The wall-penetration guard's verdict on the closest fluid–wall pair.
    fn wall_violation(&self, c: &WallContact<D>) -> Option<(Guard, String)> {
        if c.distance >= self.wall_distance {
            return None;
        }
        Some((
            Guard::WallPenetration,
            format!(
                "fluid particle {} at {:?} is {:.3} spacings from wall particle {} at {:?}, \
                 closer than guards.wall_distance = {}: the fluid has penetrated the wall \
                 (reduce time_step, or thicken the wall)",
                c.fluid_id,
                c.fluid_x,
                c.distance / self.spacing,
                c.wall_id,
                c.wall_x,
                self.wall_distance / self.spacing
            ),
        ))
    }

    fn cfl(&mut self, p: &Particles<D>) -> Option<(Guard, String)> {
        let worst = (0..p.len())
            .into_par_iter()
            .filter(|&i| p.kind[i].is_unknown())
            .map(|i| (i, vecd::norm(&p.u[i])))
            .max_by(|a, b| a.1.total_cmp(&b.1).then(b.0.cmp(&a.0)));
        let (i, speed) = worst?;
        let cfl = self.dt * speed / self.spacing;
        self.max_cfl = self.max_cfl.max(cfl);
        if cfl <= self.cfl_limit {
            return None;
        }
        Some((
            Guard::Cfl,
            format!(
                "fluid particle {} at {:?} moves at {speed:.3e} m/s: Courant number \
                 Δt·|u|/l = {cfl:.3} exceeds guards.cfl_limit = {} (reduce time_step)",
                p.id[i], p.x[i], self.cfl_limit
            ),
        ))
    }
}
