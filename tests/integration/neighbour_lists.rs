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

/// One list entry: (j, r, e).
type Entry = (u32, f64, Vector<3>);

/// The lists by brute force over all pairs: per particle, those with r < h_p and the others
/// within its cutoff, each in increasing j; r and e from the minimum image.
fn brute_force(
    x: &[Vector<3>],
    wall: &[bool],
    domain: Option<&Domain<3>>,
) -> Vec<(Vec<Entry>, Vec<Entry>)> {
    (0..x.len())
        .map(|i| {
            let cutoff = if wall[i] { HP } else { RC };
            let (mut near, mut far) = (Vec::new(), Vec::new());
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
                    near.push(entry);
                } else {
                    far.push(entry);
                }
            }
            (near, far)
        })
        .collect()
}

/// The same entries, bit for bit: j from the lists, r and e from `Neighbors::geometry`
/// (stored within h_p, formed from the positions beyond), which must agree with both
/// `Neighbors::distance` and the stored arrays.
fn assert_same_lists(
    got: &Neighbors<3>,
    x: &[Vector<3>],
    want: &[(Vec<Entry>, Vec<Entry>)],
    what: &str,
) {
    assert_eq!(got.particles(), want.len(), "{what}: particles");
    let bits = |e: &Entry| (e.0, e.1.to_bits(), e.2.map(f64::to_bits));
    let entries = |range: std::ops::Range<usize>, i: usize| -> Vec<Entry> {
        range
            .map(|e| {
                let (r, ev) = got.geometry(i, e, x);
                assert_eq!(got.distance(i, e, x).to_bits(), r.to_bits());
                (got.j[e], r, ev)
            })
            .collect()
    };
    for (i, (near, far)) in want.iter().enumerate() {
        let (got_near, got_far) = (
            entries(got.pressure_range(i), i),
            entries(got.far_range(i), i),
        );
        assert!(got.pressure_range(i).all(|e| got.is_near(e)));
        assert!(got.far_range(i).all(|e| !got.is_near(e)));
        let b = |v: &[Entry]| v.iter().map(bits).collect::<Vec<_>>();
        assert_eq!(b(&got_near), b(near), "{what}: pairs of {i} within h_p");
        assert_eq!(b(&got_far), b(far), "{what}: pairs of {i} beyond h_p");
        assert_eq!(got.len(i), near.len() + far.len());
    }
    // Only the entries within h_p keep their distance, and their unit vector if asked to.
    let n_near: usize = want.iter().map(|w| w.0.len()).sum();
    assert_eq!(got.r.len(), n_near, "{what}");
    let stored = got.stored_unit_vectors().len();
    assert!(
        stored == 0 || stored == n_near,
        "{what}: {stored} unit vectors"
    );
}

/// The same arrays, bit for bit.
fn assert_same_arrays(a: &Neighbors<3>, b: &Neighbors<3>, what: &str) {
    assert_eq!(a.near_start, b.near_start, "{what}: near_start");
    assert_eq!(a.far_start, b.far_start, "{what}: far_start");
    assert_eq!(a.j, b.j, "{what}: j");
    let r = |n: &Neighbors<3>| n.r.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    let e = |n: &Neighbors<3>| {
        let e = n.stored_unit_vectors().iter();
        e.map(|v| v.map(f64::to_bits)).collect::<Vec<_>>()
    };
    assert_eq!(r(a), r(b), "{what}: r");
    assert_eq!(e(a), e(b), "{what}: e");
}

/// The same entries with the same geometry bits, one list storing its unit vectors (all of
/// those within h_p) and the other forming them from the positions.
fn assert_same_geometry(formed: &Neighbors<3>, kept: &Neighbors<3>, x: &[Vector<3>], what: &str) {
    assert!(formed.stored_unit_vectors().is_empty(), "{what}");
    assert_eq!(kept.stored_unit_vectors().len(), kept.r.len(), "{what}");
    assert_eq!(formed.j, kept.j, "{what}: j");
    let bits = |n: &Neighbors<3>, i: usize, e: usize| {
        let (r, ev) = n.geometry(i, e, x);
        (
            r.to_bits(),
            ev.map(f64::to_bits),
            n.unit_vector(i, e, x).map(f64::to_bits),
        )
    };
    for i in 0..x.len() {
        for e in formed.pressure_range(i).chain(formed.far_range(i)) {
            assert_eq!(
                bits(formed, i, e),
                bits(kept, i, e),
                "{what}: entry {e} of {i}"
            );
        }
    }
    // The kept vectors cost 24 bytes per entry within h_p (plus the lists' 1/64 growth
    // room once they have grown), and nothing else differs.
    let (extra, needed) = (kept.heap_bytes() - formed.heap_bytes(), 24 * kept.r.len());
    assert!(
        extra >= needed && extra as f64 <= 1.02 * needed as f64,
        "{what}: {extra} heap bytes more for {needed} of unit vectors"
    );
}

#[test]
fn stored_and_formed_unit_vectors_are_the_same_bits() {
    for periodic in [true, false] {
        let (mut x, mut wall, domain) = dam_in_a_periodic_slab(1.0);
        let domain = periodic.then_some(domain);
        let mut formed = Neighbors::default();
        build(&mut x, &mut wall, domain.as_ref(), &mut formed);
        let (mut x2, mut wall2) = (x.clone(), wall.clone());
        let mut kept = Neighbors::default();
        kept.set_keep_unit_vectors(true);
        build(&mut x2, &mut wall2, domain.as_ref(), &mut kept);
        assert_eq!(x, x2);
        assert!(kept.r.len() > 1000);
        assert_same_geometry(&formed, &kept, &x, &format!("periodic {periodic}"));
        // A list that stops keeping them frees them at its next build.
        kept.set_keep_unit_vectors(false);
        build(&mut x2, &mut wall2, domain.as_ref(), &mut kept);
        assert!(kept.stored_unit_vectors().is_empty() && kept.heap_bytes() == formed.heap_bytes());
    }
}

#[test]
fn lists_match_brute_force_in_3d_with_walls_and_a_periodic_axis() {
    let (mut x, mut wall, domain) = dam_in_a_periodic_slab(1.0);
    let mut nbrs = Neighbors::default();
    build(&mut x, &mut wall, Some(&domain), &mut nbrs);
    let want = brute_force(&x, &wall, Some(&domain));
    assert_same_lists(&nbrs, &x, &want, "periodic slab");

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
        let far = nbrs.far_range(i).len();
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
    assert_same_lists(&nbrs, &x, &brute_force(&x, &wall, None), "bounding box");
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
    assert_same_arrays(&lists(2), &lists(1), "2 threads against 1");
}

#[test]
fn a_rebuild_overwrites_the_old_lists_and_keeps_only_what_the_largest_needs() {
    // Squeezing the fluid by 10 % raises the entries by about a third; spreading it lowers
    // them. Rebuild one `Neighbors` through spread → squeezed → spread → squeezed.
    let configs = [1.1, 0.9, 1.1, 0.9].map(dam_in_a_periodic_slab);
    let mut nbrs = Neighbors::default();
    let (mut entries, mut near_entries) = (Vec::new(), Vec::new());
    for (step, (x, wall, domain)) in configs.into_iter().enumerate() {
        let (mut x, mut wall) = (x, wall);
        build(&mut x, &mut wall, Some(&domain), &mut nbrs);
        assert_same_lists(&nbrs, &x, &brute_force(&x, &wall, Some(&domain)), "rebuilt");
        entries.push(nbrs.j.len());
        near_entries.push(nbrs.r.len());
        let most_entries = *entries.iter().max().unwrap();
        let most_near = *near_entries.iter().max().unwrap();
        // Not Vec's doubling: at most 2 % beyond the largest list any step needed.
        for (name, capacity, most) in [
            ("j", nbrs.j.capacity(), most_entries),
            ("r", nbrs.r.capacity(), most_near),
        ] {
            assert!(
                capacity as f64 <= 1.02 * most as f64,
                "step {step}: {name} holds {capacity} for {most}"
            );
        }
        let n = x.len();
        // Two start arrays, j of every entry, r of those within h_p (no unit vectors
        // unless asked for).
        assert!(nbrs.stored_unit_vectors().is_empty());
        let needed = 2 * 8 * (n + 1) + 4 * most_entries + 8 * most_near;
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

/// The skin of the Verlet tests: 0.3 l, as the runs use.
const SKIN: f64 = 0.3 * L;

/// Moves the fluid particles by up to `step` along each axis (deterministically), wrapping
/// them into the periodic domain as a time step does.
fn move_fluid(
    x: &mut [Vector<3>],
    wall: &[bool],
    domain: Option<&Domain<3>>,
    step: f64,
    s: &mut u64,
) {
    for (p, &is_wall) in x.iter_mut().zip(wall) {
        if !is_wall {
            for v in p.iter_mut() {
                *v += 2.0 * step * jitter(s);
            }
            if let Some(d) = domain {
                d.wrap(p);
            }
        }
    }
}

/// Sorts the particles as a step does and updates `nbrs` from its Verlet candidates;
/// returns whether it searched, and the fresh lists of the same particles.
fn update(
    x: &mut Vec<Vector<3>>,
    wall: &mut Vec<bool>,
    domain: Option<&Domain<3>>,
    nbrs: &mut Neighbors<3>,
    skin: f64,
    kept: Option<&mut Neighbors<3>>,
) -> (bool, Neighbors<3>) {
    let mut grid = Grid::default();
    let order = grid.build(x, RC, domain).expect("grid").to_vec();
    *x = order.iter().map(|&o| x[o as usize]).collect();
    *wall = order.iter().map(|&o| wall[o as usize]).collect();
    let kinds = wall.clone();
    let cutoff = |i: usize| if kinds[i] { HP } else { RC };
    let searched = nbrs.update(&grid, &order, x, domain, cutoff, HP, skin);
    if let Some(kept) = kept {
        assert_eq!(
            kept.update(&grid, &order, x, domain, cutoff, HP, skin),
            searched
        );
    }
    let mut fresh = Neighbors::default();
    fresh.build(&grid, x, domain, cutoff, HP);
    (searched, fresh)
}

/// Steps of 0.05 l per axis (the runs' CFL bound per step is about that in length) over
/// 16 steps: the filtered lists equal the fresh ones and brute force at every step, the
/// candidates serve several steps, and the search runs again when it must.
fn verlet_over_moving_steps(domain: Option<&Domain<3>>) {
    let (mut x, mut wall, _) = dam_in_a_periodic_slab(1.0);
    let mut nbrs = Neighbors::default();
    let mut kept = Neighbors::default();
    kept.set_keep_unit_vectors(true);
    let mut s = 7u64;
    let mut searches = Vec::new();
    for step in 0..16 {
        if step > 0 {
            move_fluid(&mut x, &wall, domain, 0.05 * L, &mut s);
        }
        let (searched, fresh) = update(&mut x, &mut wall, domain, &mut nbrs, SKIN, Some(&mut kept));
        assert_same_geometry(&nbrs, &kept, &x, &format!("step {step}: kept unit vectors"));
        if searched {
            searches.push(step);
        }
        assert_same_arrays(
            &nbrs,
            &fresh,
            &format!("step {step}: filtered against fresh"),
        );
        assert_same_lists(
            &nbrs,
            &x,
            &brute_force(&x, &wall, domain),
            &format!("step {step}"),
        );
    }
    // A particle can move √3 · 0.05 l per step: s/2 = 0.15 l is reached after 2 steps at
    // the earliest, and some particle gets there within a few.
    assert_eq!(searches[0], 0, "the first update searches");
    assert!(
        searches.len() >= 3 && searches.len() <= 8,
        "searches at steps {searches:?} of 16"
    );
    assert_eq!(nbrs.searches(), searches.len());
}

#[test]
fn verlet_lists_equal_fresh_lists_over_moving_steps_with_a_periodic_axis() {
    let (_, _, domain) = dam_in_a_periodic_slab(1.0);
    verlet_over_moving_steps(Some(&domain));
}

#[test]
fn verlet_lists_equal_fresh_lists_over_moving_steps_without_a_domain() {
    verlet_over_moving_steps(None);
}

#[test]
fn the_search_runs_again_once_a_particle_has_moved_half_the_skin() {
    let (mut x, mut wall, domain) = dam_in_a_periodic_slab(1.0);
    let d = Some(&domain);
    let mut nbrs = Neighbors::default();
    assert!(
        update(&mut x, &mut wall, d, &mut nbrs, SKIN, None).0,
        "first search"
    );
    assert!(
        !update(&mut x, &mut wall, d, &mut nbrs, SKIN, None).0,
        "nothing moved"
    );
    // One fluid particle in the middle of the block moves just under s/2, then past it
    // (along x, towards its neighbours; other particles keep still).
    let i = (0..x.len())
        .find(|&i| {
            !wall[i] && (x[i][0] - 4.0 * L).abs() < 0.5 * L && (x[i][2] - 4.0 * L).abs() < 0.5 * L
        })
        .expect("a particle in the block");
    // The sort moves particles around: find the moved one by its position.
    let find = |x: &[Vector<3>], at: Vector<3>| x.iter().position(|p| *p == at).expect("there");
    x[i][0] += 0.49 * SKIN;
    let at = x[i];
    let (searched, fresh) = update(&mut x, &mut wall, d, &mut nbrs, SKIN, None);
    assert!(!searched, "0.49 s: the candidates still hold every pair");
    assert_same_arrays(&nbrs, &fresh, "0.49 s");
    let i = find(&x, at);
    x[i][0] += 0.02 * SKIN;
    let at = x[i];
    let (searched, fresh) = update(&mut x, &mut wall, d, &mut nbrs, SKIN, None);
    assert!(searched, "0.51 s: the search must run again");
    assert_same_arrays(&nbrs, &fresh, "0.51 s");
    // A particle moving a whole skin in one step (here past the pairs it had) is caught too.
    let i = find(&x, at);
    x[i][0] += 1.5 * SKIN;
    let (searched, fresh) = update(&mut x, &mut wall, d, &mut nbrs, SKIN, None);
    assert!(searched, "1.5 s in one step");
    assert_same_arrays(&nbrs, &fresh, "1.5 s");
    assert_same_lists(&nbrs, &x, &brute_force(&x, &wall, d), "1.5 s");
}

#[test]
fn verlet_lists_are_the_same_on_one_and_two_threads() {
    let run = |threads: usize| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        pool.install(|| {
            let (mut x, mut wall, domain) = dam_in_a_periodic_slab(1.0);
            let mut nbrs = Neighbors::default();
            let mut s = 11u64;
            for _ in 0..4 {
                move_fluid(&mut x, &wall, Some(&domain), 0.05 * L, &mut s);
                update(&mut x, &mut wall, Some(&domain), &mut nbrs, SKIN, None);
            }
            nbrs
        })
    };
    assert_same_arrays(&run(2), &run(1), "Verlet lists, 2 threads against 1");
}

#[test]
fn cells_in_reach_cover_every_particle_within_reach() {
    // The candidates' reach (cutoff + skin) is beyond one cell: the cells found must hold
    // every particle within it, on the 3-cell periodic axis (which wraps onto itself) too.
    let (mut x, mut wall, domain) = dam_in_a_periodic_slab(1.0);
    let mut nbrs = Neighbors::default();
    build(&mut x, &mut wall, Some(&domain), &mut nbrs);
    let mut grid = Grid::default();
    grid.build(&x, RC, Some(&domain)).expect("grid");
    let mut cells = Vec::new();
    for reach in [RC + SKIN, HP + SKIN, 1.9 * RC] {
        for (i, xi) in x.iter().enumerate().step_by(7) {
            grid.cells_in_reach(
                &grid.coords(grid.cell_of[i] as usize),
                xi,
                reach,
                &mut cells,
            );
            assert!(
                cells.windows(2).all(|w| w[0] < w[1]),
                "increasing, each once"
            );
            for (j, xj) in x.iter().enumerate() {
                let d = domain.separation(xi, xj);
                let r = d.iter().map(|v| v * v).sum::<f64>().sqrt();
                if r < reach {
                    assert!(
                        cells.contains(&(grid.cell_of[j] as usize)),
                        "particle {i}: {j} at {r} < {reach} in a cell left out"
                    );
                }
            }
        }
    }
}
