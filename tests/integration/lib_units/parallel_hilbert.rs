//! Unit tests of `src/parallel/hilbert.rs`.

use mph::parallel::hilbert::*;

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
