//! Unit tests of `src/solver.rs`.

use mph::solver::*;

#[test]
fn names_are_the_serde_names_and_read_back() {
    let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
    assert_eq!(
        names,
        ["cg", "jacobi-cg", "mgcg", "sa-cheb-mgcg", "patch-mgcg"]
    );
    for &m in Method::ALL {
        assert_eq!(Method::from_name(m.name()), Some(m));
    }
    assert_eq!(
        mph::case::variant_names::<Method>().len(),
        Method::ALL.len()
    );
    let err = Method::parse_list(&["mgcg".into(), "amg".into()]).unwrap_err();
    assert!(err.to_string().contains("amg") && err.to_string().contains("patch-mgcg"));
}
