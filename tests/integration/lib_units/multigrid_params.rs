//! Unit tests of `src/multigrid/params.rs`.

use mph::multigrid::params::*;

#[test]
fn the_fine_transfer_is_smoothed_independently_of_the_coarser_ones() {
    let all = MultigridParams::smoothed_chebyshev();
    assert!((0..5).all(|k| all.smooths_transfer(k)));
    let coarse_only = MultigridParams {
        smooth_fine_transfer: false,
        ..all.clone()
    };
    assert!(!coarse_only.smooths_transfer(0));
    assert!((1..5).all(|k| coarse_only.smooths_transfer(k)));
    let first_two = MultigridParams {
        smoothed_levels: 2,
        smooth_fine_transfer: false,
        ..all
    };
    let smoothed: Vec<bool> = (0..4).map(|k| first_two.smooths_transfer(k)).collect();
    assert_eq!(smoothed, [false, true, false, false]);
    // The paper's BMG smooths nothing, whatever the fine-transfer switch says.
    assert!((0..5).all(|k| !MultigridParams::paper().smooths_transfer(k)));
}

#[test]
fn matrix_free_needs_an_unsmoothed_first_transfer_and_a_point_smoother() {
    assert!(MultigridParams::paper().fine_matrix_free().is_ok());
    let sa = MultigridParams::smoothed_chebyshev();
    assert!(sa
        .fine_matrix_free()
        .unwrap_err()
        .contains("smooth_fine_transfer"));
    let mut o = MultigridOverrides {
        smooth_fine_transfer: Some(false),
        ..Default::default()
    };
    let mut p = sa.clone();
    o.apply_to(&mut p);
    assert!(!p.smooth_fine_transfer && p.smoothed_levels == usize::MAX);
    assert!(p.fine_matrix_free().is_ok());
    o.smoother = Some(SmootherKind::L1Jacobi);
    o.apply_to(&mut p);
    assert!(p.fine_matrix_free().unwrap_err().contains("l1-jacobi"));
    let patch = MultigridParams {
        smooth_fine_transfer: false,
        ..MultigridParams::patch_w()
    };
    assert!(patch.fine_matrix_free().unwrap_err().contains("patch"));
}
