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
