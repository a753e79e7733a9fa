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

#[cfg(test)]
mod tests {
    use super::*;

    /// Every key of the 2^(D·bits) grid once, and consecutive keys face neighbours: what
    /// makes it a Hilbert curve (a Morton order fails the second test).
    fn check_curve<const D: usize>(bits: u32) {
        let side = 1usize << bits;
        let n = side.pow(D as u32);
        let mut cell_at = vec![usize::MAX; n];
        for idx in 0..n {
            let mut rem = idx;
            let c: [usize; D] = std::array::from_fn(|_| {
                let v = rem % side;
                rem /= side;
                v
            });
            let key = hilbert_key(&c, bits) as usize;
            assert!(key < n, "key {key} of {c:?} out of range");
            assert_eq!(cell_at[key], usize::MAX, "key {key} given twice");
            cell_at[key] = idx;
        }
        let coords = |mut idx: usize| -> [usize; D] {
            std::array::from_fn(|_| {
                let v = idx % side;
                idx /= side;
                v
            })
        };
        for k in 1..n {
            let (a, b) = (coords(cell_at[k - 1]), coords(cell_at[k]));
            let steps: usize = (0..D).map(|d| a[d].abs_diff(b[d])).sum();
            assert_eq!(steps, 1, "keys {} and {k}: cells {a:?} and {b:?}", k - 1);
        }
    }

    #[test]
    fn the_2d_curve_visits_every_cell_once_by_face_steps() {
        for bits in 1..=5 {
            check_curve::<2>(bits);
        }
    }

    #[test]
    fn the_3d_curve_visits_every_cell_once_by_face_steps() {
        for bits in 1..=4 {
            check_curve::<3>(bits);
        }
    }

    #[test]
    fn bits_cover_the_largest_dimension() {
        assert_eq!(bits_for(&[1, 1]), 1);
        assert_eq!(bits_for(&[2, 1]), 1);
        assert_eq!(bits_for(&[3, 1]), 2);
        assert_eq!(bits_for(&[4, 5, 2]), 3);
        assert_eq!(bits_for(&[1024]), 10);
        assert_eq!(bits_for(&[1025]), 11);
    }
}
