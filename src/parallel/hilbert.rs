//! The Hilbert curve over a grid of cells: the order in which the decomposition deals cells
//! out to ranks (docs/parallel.md).
//!
//! Why Hilbert and not Morton: consecutive cells on a Hilbert curve are always face
//! neighbours, so a contiguous piece of the curve is a connected, compact set of cells; a
//! Morton (Z-order) piece can jump across the domain and fall apart into several islands,
//! each with its own ghost layer. The halo, and so the communication, grows with the
//! surface of a piece.
//!
//! The key is computed with Skilling's transpose formulation ("Programming the Hilbert
//! curve", AIP Conf. Proc. 707, 2004), which works for any dimension: the coordinates are
//! turned, bit plane by bit plane from the most significant, into the "transposed" Hilbert
//! index, whose bits interleaved give the position along the curve.

/// Bits per axis a grid of `dims` cells needs: the smallest b with 2^b ≥ every dimension.
pub fn bits_for(dims: &[usize]) -> u32 {
    let largest = dims.iter().copied().max().unwrap_or(1).max(1);
    (usize::BITS - (largest - 1).leading_zeros()).max(1)
}

/// Position along the Hilbert curve of the cell with integer coordinates `c` (each below
/// 2^`bits`) in a D-dimensional grid of 2^`bits` cells per axis. Needs D · bits ≤ 64.
pub fn hilbert_key<const D: usize>(c: &[usize; D], bits: u32) -> u64 {
    debug_assert!(D as u32 * bits <= 64, "Hilbert key of {D} x {bits} bits");
    let mut x: [u64; D] = std::array::from_fn(|k| c[k] as u64);
    let top = 1u64 << (bits - 1);
    // Undo the excess work of a reflected Gray code, plane by plane from the top.
    let mut q = top;
    while q > 1 {
        let p = q - 1;
        for i in 0..D {
            if x[i] & q != 0 {
                x[0] ^= p; // invert the lower bits of the first axis
            } else {
                let t = (x[0] ^ x[i]) & p; // exchange the lower bits of axes 0 and i
                x[0] ^= t;
                x[i] ^= t;
            }
        }
        q >>= 1;
    }
    // Gray encode.
    for i in 1..D {
        x[i] ^= x[i - 1];
    }
    let mut t = 0;
    let mut q = top;
    while q > 1 {
        if x[D - 1] & q != 0 {
            t ^= q - 1;
        }
        q >>= 1;
    }
    for v in x.iter_mut() {
        *v ^= t;
    }
    // Interleave the transposed index: the top bit of axis 0 is the key's top bit.
    let mut key = 0u64;
    for b in (0..bits).rev() {
        for v in &x {
            key = (key << 1) | ((v >> b) & 1);
        }
    }
    key
}
