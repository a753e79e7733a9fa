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
    let chunk_dot = |(x, y): (&[f64], &[f64])| x.iter().zip(y).map(|(p, q)| p * q).sum::<f64>();
    // Partial sums in a stack buffer up to 64 chunks (2^18 entries): no allocation inside
    // the solver iterations for the problem sizes that are iteration-bound.
    const STACK: usize = 64;
    let chunks = a.len().div_ceil(CHUNK);
    if chunks <= STACK {
        let mut partial = [0.0; STACK];
        partial[..chunks]
            .par_iter_mut()
            .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
            .for_each(|(s, xy)| *s = chunk_dot(xy));
        return partial[..chunks].iter().sum();
    }
    let partial: Vec<f64> = a
        .par_chunks(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .map(chunk_dot)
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

/// Applies `f(y_i, a_i, b_i)` elementwise over fixed chunks, in parallel above one chunk.
fn zip3_mut(y: &mut [f64], a: &[f64], b: &[f64], f: impl Fn(&mut f64, f64, f64) + Sync) {
    if y.len() <= CHUNK {
        for ((yi, ai), bi) in y.iter_mut().zip(a).zip(b) {
            f(yi, *ai, *bi);
        }
        return;
    }
    y.par_chunks_mut(CHUNK)
        .zip(a.par_chunks(CHUNK).zip(b.par_chunks(CHUNK)))
        .for_each(|(yc, (ac, bc))| {
            for ((yi, ai), bi) in yc.iter_mut().zip(ac).zip(bc) {
                f(yi, *ai, *bi);
            }
        });
}

/// x ← x + ω (r ∘ s) (a diagonally scaled correction).
pub fn add_scaled(x: &mut [f64], omega: f64, r: &[f64], s: &[f64]) {
    zip3_mut(x, r, s, |xi, ri, si| *xi += omega * ri * si);
}

/// d ← c1 d + c2 (r ∘ s) (the Chebyshev direction update).
pub fn chebyshev_direction(d: &mut [f64], c1: f64, c2: f64, r: &[f64], s: &[f64]) {
    zip3_mut(d, r, s, |di, ri, si| *di = c1 * *di + c2 * ri * si);
}

/// One Chebyshev step fused into a single pass (three passes before): with `ax` = A x,
/// r = b − ax, d ← c1 d + c2 (r ∘ s), x ← x + d. Same operations per entry as the separate
/// kernels, so the same bits.
pub fn chebyshev_step(
    b: &[f64],
    ax: &[f64],
    s: &[f64],
    c1: f64,
    c2: f64,
    d: &mut [f64],
    x: &mut [f64],
) {
    let step = |(xc, dc): (&mut [f64], &mut [f64]), (bc, (ac, sc)): (&[f64], (&[f64], &[f64]))| {
        for i in 0..xc.len() {
            let r = bc[i] - ac[i];
            dc[i] = c1 * dc[i] + c2 * r * sc[i];
            xc[i] += dc[i];
        }
    };
    if x.len() <= CHUNK {
        step((x, d), (b, (ax, s)));
        return;
    }
    x.par_chunks_mut(CHUNK)
        .zip(d.par_chunks_mut(CHUNK))
        .zip(
            b.par_chunks(CHUNK)
                .zip(ax.par_chunks(CHUNK).zip(s.par_chunks(CHUNK))),
        )
        .for_each(|(xd, rest)| step(xd, rest));
}

/// r ← b − r (turns A x into the residual).
pub fn residual_from_product(b: &[f64], r: &mut [f64]) {
    if r.len() <= CHUNK {
        r.iter_mut().zip(b).for_each(|(ri, bi)| *ri = bi - *ri);
        return;
    }
    r.par_chunks_mut(CHUNK)
        .zip(b.par_chunks(CHUNK))
        .for_each(|(rc, bc)| rc.iter_mut().zip(bc).for_each(|(ri, bi)| *ri = bi - *ri));
}
