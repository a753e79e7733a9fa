//! A run with Verlet candidate lists against one searching afresh every step: the lists of
//! every step, and so every result, are the same bits (the particle order is the same: the
//! sort still runs every step).

use crate::common::{build, fresh_neighbors, in_pool, DAM_BREAK_3D};
use mph::neighbor::Neighbors;
use mph::simulation::Simulation;

/// Steps the shipped 3D dam break at l = 2e-3 with the given skin (in spacings), checking
/// after each step that the lists equal a fresh search of the same particles. Returns the
/// bits of each step's results and the number of searches.
fn run(skin_ratio: f64, steps: usize) -> (Vec<Vec<u64>>, usize) {
    // Δt = 8 ms: the particles move ~4x farther per step than in the shipped case, so the
    // candidates have to be searched again within the run.
    let mut sim: Simulation<3> = build(
        DAM_BREAK_3D,
        &["spacing=2e-3", "time_step=4e-3", "end_time=1"],
    );
    sim.verlet_skin = skin_ratio * sim.model.spacing;
    let mut out = Vec::new();
    for step in 0..steps {
        let r = sim.step().unwrap_or_else(|e| panic!("step {step}: {e:?}"));
        let fresh = fresh_neighbors(&sim, false);
        let n = &sim.nbrs;
        assert_eq!(n.near_start, fresh.near_start, "step {step}: near_start");
        assert_eq!(n.far_start, fresh.far_start, "step {step}: far_start");
        assert_eq!(n.j, fresh.j, "step {step}: j");
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&n.r), bits(&fresh.r), "step {step}: r");
        let e = |n: &Neighbors<3>| {
            n.stored_unit_vectors()
                .iter()
                .flatten()
                .map(|x| x.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(e(n), e(&fresh), "step {step}: e");
        let mut row = vec![
            r.solve.iterations as u64,
            r.energies.kinetic.to_bits(),
            r.energies.potential.to_bits(),
            r.energies.elastic.to_bits(),
            r.dissipated.to_bits(),
            r.max_speed.to_bits(),
            r.front_x.to_bits(),
        ];
        row.extend(sim.particles.x.iter().flatten().map(|v| v.to_bits()));
        out.push(row);
    }
    (out, sim.nbrs.searches())
}

#[test]
fn a_run_with_verlet_lists_gives_the_bits_of_a_fresh_search_every_step() {
    let steps = 8;
    let (fresh, _) = run(0.0, steps);
    let (verlet, searches) = run(0.3, steps);
    // The candidates were kept over steps, and searched again too.
    assert!(
        searches > 1 && searches < steps,
        "{searches} searches in {} updates",
        steps + 1
    );
    for (step, (a, b)) in verlet.iter().zip(&fresh).enumerate() {
        assert_eq!(
            a,
            b,
            "step {}: results of the run with Verlet lists",
            step + 1
        );
    }
}

#[test]
fn a_run_with_verlet_lists_is_the_same_on_one_and_two_threads() {
    let (one, _) = in_pool(1, || run(0.3, 4));
    let (two, _) = in_pool(2, || run(0.3, 4));
    assert_eq!(one, two);
}
