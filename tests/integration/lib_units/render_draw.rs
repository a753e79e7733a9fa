//! Unit tests of `src/render/draw.rs`.

use mph::render::draw::*;

#[test]
fn tick_labels_have_no_negative_zero() {
    assert_eq!(fixed(-0.001, 2), "0.00");
    assert_eq!(fixed(-0.01, 2), "-0.01");
    assert_eq!(fixed(-5.0, 0), "-5");
    assert_eq!(decimals(2.5), 0);
    assert_eq!(decimals(0.25), 1);
}

#[test]
fn every_drawn_colour_is_in_the_palette_exactly() {
    let p = palette();
    assert_eq!(p.len(), 256);
    assert!(p.contains(&WALL));
    let rgb: Vec<u8> = [
        WALL,
        [255; 3],
        [0; 3],
        lut(0),
        lut(LUT_LEVELS - 1),
        CATEGORICAL[3],
    ]
    .concat();
    let idx = to_indices(&rgb, &p);
    for (k, &i) in idx.iter().enumerate() {
        assert_eq!(p[i as usize], [rgb[3 * k], rgb[3 * k + 1], rgb[3 * k + 2]]);
    }
}
