//! The neighbour lists of `mph::neighbor` against a brute-force search over all pairs, in 3D
//! with walls (which list only their h_p neighbours) and a periodic axis; the same lists for
//! any thread count; and the storage a rebuild keeps.

use mph::neighbor::{Domain, Grid, Neighbors};
use mph::vecd::Vector;

const L: f64 = 1.0e-3;
/// The coupling radius and the pressure radius of the cases (3.5 l and 1.75 l).
const RC: f64 = 3.5 * L;
const HP: f64 = 1.75 * L;

/// A deterministic pseudo-random number in [-0.5, 0.5).
fn jitter(s: &mut u64) -> f64 {
    *s = s
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    (*s >> 11) as f64 / (1u64 << 53) as f64 - 0.5
}

/// A periodic slab along y (12 l: three cells of the coupling radius, the fewest allowed):
/// a jittered fluid block on a 4-layer floor against a 4-layer left wall, as the 3D dam
/// break has. Returns the positions (in [min, max) along y) and which are walls.
fn dam_in_a_periodic_slab(squeeze: f64) -> (Vec<Vector<3>>, Vec<bool>, Domain<3>) {
    let domain = Domain {
        min: [-4.0 * L, 0.0, -4.0 * L],
        max: [12.0 * L, 12.0 * L, 12.0 * L],
        periodic: [false, true, false],
    };
    let mut s = 2024u64;
    let (mut x, mut wall) = (Vec::new(), Vec::new());
    for a in -4..12 {
        for b in 0..12 {
            for c in -4..10 {
                let p = [a as f64 + 0.5, b as f64 + 0.5, c as f64 + 0.5];
                let (is_wall, is_fluid) = (a < 0 || c < 0, a < 8 && c < 8);
                if is_wall {
                    x.push(p.map(|v| v * L));
                    wall.push(true);
                } else if is_fluid {
                    // Jittered by ±0.3 l and squeezed towards the corner: some fluid crosses
                    // the periodic boundary and is wrapped back.
                    let mut q: Vector<3> =
                        std::array::from_fn(|k| (p[k] * squeeze + 0.6 * jitter(&mut s)) * L);
                    domain.wrap(&mut q);
                    x.push(q);
                    wall.push(false);
                }
            }
        }
    }
    (x, wall, domain)
}

/// Sorts the particles into the grid's cells (as a step does) and builds their lists:
/// fluid particles out to the coupling radius, walls to h_p only.
fn build(
    x: &mut Vec<Vector<3>>,
    wall: &mut Vec<bool>,
    domain: Option<&Domain<3>>,
    nbrs: &mut Neighbors<3>,
) {
    let mut grid = Grid::default();
    let order = grid.build(x, RC, domain).expect("grid").to_vec();
    *x = order.iter().map(|&o| x[o as usize]).collect();
    *wall = order.iter().map(|&o| wall[o as usize]).collect();
    let kinds = wall.clone();
    nbrs.build(&grid, x, domain, |i| if kinds[i] { HP } else { RC }, HP);
}

/// The lists by brute force over all pairs: per particle, those with r < h_p, then the
/// others within its cutoff, each in increasing j; r and e from the minimum image.
fn brute_force(x: &[Vector<3>], wall: &[bool], domain: Option<&Domain<3>>) -> Neighbors<3> {
    let mut lists = Neighbors::default();
    lists.start.push(0);
    for i in 0..x.len() {
        let cutoff = if wall[i] { HP } else { RC };
        let mut far = Vec::new();
        let mut n_near = 0;
        for (j, xj) in x.iter().enumerate() {
            let d = match domain {
                Some(domain) => domain.separation(&x[i], xj),
                None => std::array::from_fn(|k| xj[k] - x[i][k]),
            };
            let r = d.iter().map(|v| v * v).sum::<f64>().sqrt();
            if j == i || r >= cutoff {
                continue;
            }
            let entry = (j as u32, r, d.map(|v| v / r));
            if r < HP {
                lists.j.push(entry.0);
                lists.r.push(entry.1);
                lists.e.push(entry.2);
                n_near += 1;
            } else {
                far.push(entry);
            }
        }
        for (j, r, e) in far {
            lists.j.push(j);
            lists.r.push(r);
            lists.e.push(e);
        }
        lists.n_pressure.push(n_near);
        lists.start.push(lists.j.len());
    }
    lists
}

/// Same lists, entry for entry and bit for bit.
fn assert_same_lists(got: &Neighbors<3>, want: &Neighbors<3>, what: &str) {
    assert_eq!(got.start, want.start, "{what}: list lengths (start)");
    assert_eq!(got.n_pressure, want.n_pressure, "{what}: pairs within h_p");
    for i in 0..got.n_pressure.len() {
        let range = got.range(i);
        assert_eq!(
            got.j[range.clone()],
            want.j[range.clone()],
            "{what}: j of {i}"
        );
        for e in range {
            assert_eq!(got.r[e].to_bits(), want.r[e].to_bits(), "{what}: r of {i}");
            for k in 0..3 {
                assert_eq!(
                    got.e[e][k].to_bits(),
                    want.e[e][k].to_bits(),
                    "{what}: e of {i}"
                );
            }
        }
    }
}

#[test]
fn lists_match_brute_force_in_3d_with_walls_and_a_periodic_axis() {
    let (mut x, mut wall, domain) = dam_in_a_periodic_slab(1.0);
    let mut nbrs = Neighbors::default();
    build(&mut x, &mut wall, Some(&domain), &mut nbrs);
    let want = brute_force(&x, &wall, Some(&domain));
    assert_same_lists(&nbrs, &want, "periodic slab");

    // The case exercises what it should: pairs across the periodic boundary, walls with
    // h_p lists only, fluid with pairs beyond h_p.
    let across = (0..x.len())
        .flat_map(|i| nbrs.range(i).map(move |e| (i, e)))
        .filter(|&(i, e)| (x[nbrs.j[e] as usize][1] - x[i][1]).abs() > RC)
        .count();
    assert!(
        across > 1000,
        "only {across} pairs across the periodic boundary"
    );
    for (i, &is_wall) in wall.iter().enumerate() {
        let far = nbrs.range(i).len() - nbrs.n_pressure[i] as usize;
        assert_eq!(
            is_wall,
            far == 0,
            "particle {i}: wall {is_wall} with {far} pairs beyond h_p"
        );
    }
}

#[test]
fn lists_match_brute_force_without_a_domain() {
    let (mut x, mut wall, _) = dam_in_a_periodic_slab(1.0);
    let mut nbrs = Neighbors::default();
    build(&mut x, &mut wall, None, &mut nbrs);
    assert_same_lists(&nbrs, &brute_force(&x, &wall, None), "bounding box");
}

#[test]
fn one_and_two_threads_give_the_same_lists() {
    let lists = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        pool.install(|| {
            let (mut x, mut wall, domain) = dam_in_a_periodic_slab(1.0);
            let mut nbrs = Neighbors::default();
            build(&mut x, &mut wall, Some(&domain), &mut nbrs);
            nbrs
        })
    };
    assert_same_lists(&lists(2), &lists(1), "2 threads against 1");
}

#[test]
fn a_rebuild_overwrites_the_old_lists_and_keeps_only_what_the_largest_needs() {
    // Squeezing the fluid by 10 % raises the entries by about a third; spreading it lowers
    // them. Rebuild one `Neighbors` through spread → squeezed → spread → squeezed.
    let configs = [1.1, 0.9, 1.1, 0.9].map(dam_in_a_periodic_slab);
    let mut nbrs = Neighbors::default();
    let mut entries = Vec::new();
    for (step, (x, wall, domain)) in configs.into_iter().enumerate() {
        let (mut x, mut wall) = (x, wall);
        build(&mut x, &mut wall, Some(&domain), &mut nbrs);
        assert_same_lists(&nbrs, &brute_force(&x, &wall, Some(&domain)), "rebuilt");
        entries.push(nbrs.j.len());
        let most_entries = *entries.iter().max().unwrap();
        // Not Vec's doubling: at most 2 % beyond the largest list any step needed.
        let slack = |capacity: usize| capacity as f64 / most_entries as f64;
        for (name, capacity) in [
            ("j", nbrs.j.capacity()),
            ("r", nbrs.r.capacity()),
            ("e", nbrs.e.capacity()),
        ] {
            assert!(
                slack(capacity) <= 1.02,
                "step {step}: {name} holds {capacity} for {most_entries}"
            );
        }
        let n = x.len();
        let needed = 8 * (n + 1) + 4 * n + (4 + 8 + 24) * most_entries;
        assert!(
            nbrs.heap_bytes() as f64 <= 1.02 * needed as f64,
            "step {step}: {} heap bytes for {needed} of lists",
            nbrs.heap_bytes()
        );
    }
    // The lists did have to grow (by more than Vec's doubling would hide) and shrink.
    assert!(
        entries[1] as f64 > 1.2 * entries[0] as f64 && entries[2] == entries[0],
        "entries per build: {entries:?}"
    );
}

#[test]
fn a_search_within_h_p_visits_only_the_cells_its_ball_reaches() {
    // Cells are as wide as the coupling radius, 2 h_p: an h_p ball reaches one neighbour
    // cell per axis (2^3 = 8 cells of 27), a coupling-radius ball at most all 27, and each
    // cell left out holds no particle within the cutoff (the brute-force tests check the
    // lists themselves).
    let (mut x, mut wall, domain) = dam_in_a_periodic_slab(1.0);
    let mut nbrs = Neighbors::default();
    build(&mut x, &mut wall, Some(&domain), &mut nbrs);
    // The grid of the sorted particles: they stay in order.
    let mut grid = Grid::default();
    let order = grid.build(&x, RC, Some(&domain)).expect("grid").to_vec();
    assert!(
        order.iter().enumerate().all(|(i, &o)| o as usize == i),
        "already sorted"
    );
    let (mut visited_hp, mut visited_rc) = (0, 0);
    for (i, xi) in x.iter().enumerate() {
        let c = grid.coords(grid.cell_of[i] as usize);
        for (cutoff, visited) in [(HP, &mut visited_hp), (RC, &mut visited_rc)] {
            let (cells, n) = grid.adjacent_cells(&c, xi, cutoff);
            *visited += n;
            if cutoff == HP {
                assert!(n <= 8, "particle {i}: {n} cells within h_p");
            }
            for cell in 0..grid.cell_count() {
                if cells[..n].contains(&cell) {
                    continue;
                }
                let members = grid.cell_start[cell]..grid.cell_start[cell + 1];
                for (j, xj) in x[members.clone()].iter().enumerate() {
                    let j = members.start + j;
                    let d = domain.separation(xi, xj);
                    let r = d.iter().map(|v| v * v).sum::<f64>().sqrt();
                    assert!(r >= cutoff, "particle {i}: {j} at {r} in a cell left out");
                }
            }
        }
    }
    // The h_p searches visit far fewer cells (the point of leaving cells out): 8 or fewer
    // against 27 less the corners and edges a coupling-radius ball misses.
    assert!(
        2 * visited_hp < visited_rc,
        "cells visited: {visited_hp} within h_p, {visited_rc} within the coupling radius"
    );
}
