//! The canonical particle order (docs/parallel.md "Particle order"): after every sort the
//! particles of each cell are in increasing id, so the order, and with it every result of a
//! run, depends on the positions and ids alone and not on the order the particles came in.
//! A distributed run relies on it: a rank holding other particles in another order builds
//! the same order for the ones it has.

use crate::common::{build, Rng, DAM_BREAK_2D, DAM_BREAK_3D};
use mph::simulation::Simulation;

/// Every cell's particles in strictly increasing id.
fn assert_canonical<const D: usize>(sim: &Simulation<D>, what: &str) {
    let (g, id) = (&sim.grid, &sim.particles.id);
    for c in 0..g.cell_count() {
        let run = &id[g.cell_start[c]..g.cell_start[c + 1]];
        assert!(
            run.windows(2).all(|w| w[0] < w[1]),
            "{what}: cell {c} holds ids {run:?} out of order"
        );
    }
    assert!(g.cell_of.windows(2).all(|w| w[0] <= w[1]), "{what}: cells");
}

/// The bits of a run's state by particle id: position, velocity.
fn by_id<const D: usize>(sim: &Simulation<D>) -> Vec<(u32, Vec<u64>)> {
    let p = &sim.particles;
    let mut out: Vec<(u32, Vec<u64>)> = (0..p.len())
        .map(|i| {
            let bits = p.x[i].iter().chain(&p.u[i]).map(|v| v.to_bits()).collect();
            (p.id[i], bits)
        })
        .collect();
    out.sort_unstable_by_key(|e| e.0);
    out
}

/// The same case built again, its particles put in a random order before the first sort.
fn shuffled<const D: usize>(text: &str, overrides: &[&str], seed: u64) -> Simulation<D> {
    let Simulation {
        model,
        mut particles,
        walls,
        domain,
        solver,
        initial_guess,
        ..
    } = build::<D>(text, overrides);
    let n = particles.len();
    let mut order: Vec<u32> = (0..n as u32).collect();
    let mut rng = Rng::new(seed);
    for i in (1..n).rev() {
        order.swap(i, (rng.next_u64() % (i as u64 + 1)) as usize);
    }
    let before = particles.id.clone();
    particles.permute(&order);
    assert_ne!(
        particles.id, before,
        "the shuffle changed nothing: the test would be void"
    );
    Simulation::new(model, particles, walls, domain, solver, initial_guess).expect("rebuilt")
}

fn check<const D: usize>(text: &str, overrides: &[&str], steps: usize) {
    let mut a: Simulation<D> = build(text, overrides);
    let mut b: Simulation<D> = shuffled(text, overrides, 7);
    assert_canonical(&a, "t = 0");
    // Canonical order: the same particles at the same indices from the first sort on.
    assert_eq!(
        a.particles.id, b.particles.id,
        "t = 0: the order after the first sort"
    );
    for step in 1..=steps {
        let ra = a.step().unwrap_or_else(|e| panic!("step {step}: {e:?}"));
        let rb = b.step().unwrap_or_else(|e| panic!("step {step}: {e:?}"));
        assert_canonical(&a, &format!("step {step}"));
        assert_eq!(ra.solve.iterations, rb.solve.iterations, "step {step}");
        assert_eq!(by_id(&a), by_id(&b), "step {step}: positions, velocities");
    }
}

#[test]
fn a_shuffled_2d_dam_break_runs_the_same_bits_and_cells_hold_increasing_ids() {
    check::<2>(DAM_BREAK_2D, &[], 10);
}

#[test]
fn a_shuffled_3d_dam_break_runs_the_same_bits_and_cells_hold_increasing_ids() {
    check::<3>(DAM_BREAK_3D, &["spacing=2e-3", "time_step=2e-3"], 3);
}
