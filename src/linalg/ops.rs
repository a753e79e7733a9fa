//! Vector kernels. Reductions sum fixed-size chunks and then add the partial sums in order,
//! so results are bit-identical whatever the thread count or scheduling.

use rayon::prelude::*;

/// Chunk length of the parallel kernels and of the deterministic reductions.
pub const CHUNK: usize = 4096;

pub fn dot(a: &[f64], b: &[f64]) -> f64 {
    debug_assert_eq!(a.len(), b.len());
    if a.len() <= CHUNK {
        // One chunk: the same sum as below, without waking the thread pool.
        return a.iter().zip(b).map(|(p, q)| p * q).sum();
    }
    let partial: Vec<f64> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(|(x, y)| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>())
        .collect();
    partial.iter().sum()
}

pub fn norm(a: &[f64]) -> f64 {
    dot(a, a).sqrt()
}

/// y ← y + alpha x
pub fn axpy(alpha: f64, x: &[f64], y: &mut [f64]) {
    if y.len() <= CHUNK {
        y.iter_mut().zip(x).for_each(|(yi, xi)| *yi += alpha * xi);
        return;
    }
    y.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK))
        .for_each(|(yc, xc)| {
            for (yi, xi) in yc.iter_mut().zip(xc) {
                *yi += alpha * xi;
            }
        });
}

/// y ← x + beta y
pub fn xpby(x: &[f64], beta: f64, y: &mut [f64]) {
    if y.len() <= CHUNK {
        y.iter_mut()
            .zip(x)
            .for_each(|(yi, xi)| *yi = xi + beta * *yi);
        return;
    }
    y.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK))
        .for_each(|(yc, xc)| {
            for (yi, xi) in yc.iter_mut().zip(xc) {
                *yi = xi + beta * *yi;
            }
        });
}

/// z ← x − y
pub fn sub_into(x: &[f64], y: &[f64], z: &mut [f64]) {
    if z.len() <= CHUNK {
        z.iter_mut()
            .zip(x.iter().zip(y))
            .for_each(|(zi, (xi, yi))| *zi = xi - yi);
        return;
    }
    z.par_chunks_mut(CHUNK)
        .zip(x.par_chunks(CHUNK).zip(y.par_chunks(CHUNK)))
        .for_each(|(zc, (xc, yc))| {
            for ((zi, xi), yi) in zc.iter_mut().zip(xc).zip(yc) {
                *zi = xi - yi;
            }
        });
}

/// True if every entry is finite.
pub fn all_finite(x: &[f64]) -> bool {
    x.par_chunks(CHUNK).all(|c| c.iter().all(|v| v.is_finite()))
}
