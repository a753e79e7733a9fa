//! Unit tests of `src/kernel.rs`.

use mph::kernel::*;

#[test]
fn w_vanishes_at_radius_and_is_positive_inside() {
    let k = Kernel::new(2, 1.0, 1.75);
    assert_eq!(k.w(1.75), 0.0);
    assert!(k.w(1.7) > 0.0);
    assert!(k.dw(1.0) < 0.0);
}
