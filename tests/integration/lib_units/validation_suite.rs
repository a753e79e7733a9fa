//! Unit tests of `src/validation/suite.rs`.

use mph::validation::suite::*;

#[test]
fn families_keep_their_names_and_order() {
    assert_eq!(
        validation_cases(),
        [
            "hydrostatic",
            "poiseuille",
            "couette",
            "energy",
            "dam-break",
            "gravity-current",
            "drum",
            "capillary",
            "sessile",
            "bingham-poiseuille",
            "power-law-poiseuille",
            "bingham-slump",
            "bingham-film"
        ]
    );
}

#[test]
fn an_unknown_case_is_an_input_error_naming_case() {
    let err = select(&["nope".into()]).err().expect("unknown name");
    let text = err.to_string();
    assert!(text.contains("--case"), "{text}");
    assert!(text.contains("hydrostatic, poiseuille"), "{text}");
    let names: Vec<_> = select(&["drum".into(), "all".into()])
        .expect("known names")
        .iter()
        .map(|f| f.name())
        .collect();
    assert_eq!(names.len(), 14);
    assert_eq!(names[0], "drum");
}
