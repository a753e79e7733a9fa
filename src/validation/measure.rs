//! Measurements on a simulation state: layer profiles, relative L2 errors, observed orders
//! of convergence and log–log slopes.

use crate::particles::Kind;
use crate::simulation::Simulation;

/// Mean of velocity component `component` of the fluid particles in each layer of thickness
/// l across `axis` (layer k holds particles with k l ≤ x_axis − origin < (k + 1) l).
/// Returns (mean coordinate, mean velocity, count) per non-empty layer, lowest first.
pub fn layer_profile<const D: usize>(
    sim: &Simulation<D>,
    axis: usize,
    component: usize,
    origin: f64,
) -> Vec<(f64, f64, usize)> {
    let l = sim.model.spacing;
    let p = &sim.particles;
    let mut layers: Vec<(f64, f64, usize)> = Vec::new();
    for i in (0..p.len()).filter(|&i| p.kind[i] == Kind::Fluid) {
        let k = ((p.x[i][axis] - origin) / l).floor();
        if k < 0.0 {
            continue;
        }
        let k = k as usize;
        if layers.len() <= k {
            layers.resize(k + 1, (0.0, 0.0, 0));
        }
        layers[k].0 += p.x[i][axis];
        layers[k].1 += p.u[i][component];
        layers[k].2 += 1;
    }
    layers
        .into_iter()
        .filter(|l| l.2 > 0)
        .map(|(y, u, n)| (y / n as f64, u / n as f64, n))
        .collect()
}

/// ‖value − reference‖₂ / ‖reference‖₂ over paired samples.
pub fn l2_relative(pairs: impl IntoIterator<Item = (f64, f64)>) -> f64 {
    let (mut num, mut den) = (0.0, 0.0);
    for (v, r) in pairs {
        num += (v - r) * (v - r);
        den += r * r;
    }
    if den > 0.0 {
        (num / den).sqrt()
    } else {
        f64::NAN
    }
}

/// Observed orders between successive resolutions: log(e_k / e_{k+1}) / log(h_k / h_{k+1}).
pub fn observed_orders(h: &[f64], err: &[f64]) -> Vec<f64> {
    h.windows(2)
        .zip(err.windows(2))
        .map(|(h, e)| (e[0] / e[1]).ln() / (h[0] / h[1]).ln())
        .collect()
}

/// Least-squares slope of y against x.
pub fn linear_slope(points: &[(f64, f64)]) -> f64 {
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (sxy, sxx) = points.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
    });
    sxy / sxx
}

/// Least-squares slope of log y against log x.
pub fn loglog_slope(points: &[(f64, f64)]) -> f64 {
    let pts: Vec<(f64, f64)> = points
        .iter()
        .filter(|(x, y)| *x > 0.0 && *y > 0.0)
        .map(|(x, y)| (x.ln(), y.ln()))
        .collect();
    let n = pts.len() as f64;
    let (mx, my) = pts
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    let (sxy, sxx) = pts.iter().fold((0.0, 0.0), |(a, b), (x, y)| {
        (a + (x - mx) * (y - my), b + (x - mx) * (x - mx))
    });
    sxy / sxx
}

/// Free-surface height of a layer on a floor at y = 0, sampled every l from a wall at x = 0:
/// at x_k = (k + ½) l, the top edge (y + l/2) of the highest of `points` (x, y) with
/// |x − x_k| ≤ l. The window is two spacings wide so that a disordered surface, whose top
/// particles are about l apart, always has one in it; on a sloping surface this reads high by
/// at most |dh/dx| l. Samples run from the wall to the last one with a particle in its
/// window.
pub fn surface_heights(points: &[(f64, f64)], l: f64) -> Vec<(f64, f64)> {
    let right = points.iter().map(|p| p.0).fold(f64::NEG_INFINITY, f64::max);
    if !right.is_finite() {
        return Vec::new();
    }
    let count = ((right + l) / l).floor().max(0.0) as usize;
    let mut top = vec![f64::NEG_INFINITY; count];
    for &(x, y) in points {
        // Windows k with |x − (k + ½) l| ≤ l: k from ⌈x/l − 3/2⌉ to ⌊x/l + 1/2⌋.
        let lo = (x / l - 1.5).ceil().max(0.0) as usize;
        let hi = ((x / l + 0.5).floor().max(0.0) as usize).min(count.saturating_sub(1));
        for t in top.iter_mut().take(hi + 1).skip(lo) {
            *t = t.max(y + 0.5 * l);
        }
    }
    top.iter()
        .enumerate()
        .take_while(|(_, h)| h.is_finite())
        .map(|(k, &h)| ((k as f64 + 0.5) * l, h))
        .collect()
}

/// Least-squares straight line y = c₀ + c₁ x through `points`: (c₀, c₁).
pub fn linear_fit(points: &[(f64, f64)]) -> (f64, f64) {
    let slope = linear_slope(points);
    let n = points.len() as f64;
    let (mx, my) = points
        .iter()
        .fold((0.0, 0.0), |(a, b), (x, y)| (a + x / n, b + y / n));
    (my - slope * mx, slope)
}
