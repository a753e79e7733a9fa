//! Small fixed-size vector helpers on `[f64; D]`, so 2D and 3D share one code path.

/// A point or vector in D dimensions (m, m/s, …).
pub type Vector<const D: usize> = [f64; D];

#[inline]
pub fn zero<const D: usize>() -> Vector<D> {
    [0.0; D]
}

#[inline]
pub fn dot<const D: usize>(a: &Vector<D>, b: &Vector<D>) -> f64 {
    let mut s = 0.0;
    for k in 0..D {
        s += a[k] * b[k];
    }
    s
}

#[inline]
pub fn sub<const D: usize>(a: &Vector<D>, b: &Vector<D>) -> Vector<D> {
    std::array::from_fn(|k| a[k] - b[k])
}

#[inline]
pub fn add<const D: usize>(a: &Vector<D>, b: &Vector<D>) -> Vector<D> {
    std::array::from_fn(|k| a[k] + b[k])
}

#[inline]
pub fn scale<const D: usize>(a: &Vector<D>, s: f64) -> Vector<D> {
    std::array::from_fn(|k| a[k] * s)
}

/// a += s b
#[inline]
pub fn axpy<const D: usize>(a: &mut Vector<D>, s: f64, b: &Vector<D>) {
    for k in 0..D {
        a[k] += s * b[k];
    }
}

#[inline]
pub fn norm<const D: usize>(a: &Vector<D>) -> f64 {
    dot(a, a).sqrt()
}

/// Pads a D-vector to three components (z = 0 in 2D), e.g. for VTK output or cross products.
#[inline]
pub fn to3<const D: usize>(a: &Vector<D>) -> [f64; 3] {
    let mut out = [0.0; 3];
    out[..D].copy_from_slice(a);
    out
}

/// Keeps the first D components of a 3-vector.
#[inline]
pub fn from3<const D: usize>(a: &[f64; 3]) -> Vector<D> {
    std::array::from_fn(|k| a[k])
}

#[inline]
pub fn cross(a: &[f64; 3], b: &[f64; 3]) -> [f64; 3] {
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}
