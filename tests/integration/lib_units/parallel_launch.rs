//! Unit tests of `src/parallel/launch.rs`.

use mph::parallel::launch::*;

#[test]
fn several_ranks_are_detected_from_any_launcher_and_one_is_not() {
    let env = |pairs: &'static [(&'static str, &'static str)]| {
        move |k: &str| {
            pairs
                .iter()
                .find(|(n, _)| *n == k)
                .map(|(_, v)| v.to_string())
        }
    };
    assert_eq!(multi_rank_launch_in(env(&[])), None);
    assert_eq!(
        multi_rank_launch_in(env(&[("OMPI_COMM_WORLD_SIZE", "1")])),
        None
    );
    assert_eq!(
        multi_rank_launch_in(env(&[("OMPI_COMM_WORLD_SIZE", "4")])),
        Some(("OMPI_COMM_WORLD_SIZE", 4))
    );
    assert_eq!(
        multi_rank_launch_in(env(&[("PMI_SIZE", "2")])),
        Some(("PMI_SIZE", 2))
    );
    assert_eq!(multi_rank_launch_in(env(&[("PMIX_SIZE", "junk")])), None);
    assert_eq!(
        launch_in(env(&[("OMPI_COMM_WORLD_SIZE", "1")])),
        Some(("OMPI_COMM_WORLD_SIZE", 1))
    );
    assert_eq!(launch_in(env(&[("PMI_SIZE", "0")])), None);
    assert!(refusal("PMI_SIZE", 3).contains("3 MPI ranks"));
    assert!(refusal("PMI_SIZE", 3).contains("--features mpi"));
}

#[test]
fn a_rank_with_more_threads_than_cores_is_warned_about_and_one_that_fits_is_not() {
    assert_eq!(binding_warning(0, 2, 2, 1), None);
    assert_eq!(binding_warning(0, 1, 4, 2), None);
    let w = binding_warning(1, 2, 1, 3).expect("2 threads on 1 core");
    assert!(
        w.contains("rank 1 (and 2 more ranks) runs 2 threads"),
        "{w}"
    );
    assert!(w.contains("on 1 core only"), "{w}");
    assert!(w.contains("--bind-to none"), "{w}");
}
