//! Unit tests of `src/parallel/decomposition.rs`.

use mph::neighbor::{Domain, Grid};
use mph::parallel::decomposition::*;
use mph::parallel::hilbert::{bits_for, hilbert_key};
use mph::particles::Kind;
use mph::vecd::Vector;

/// A grid over jittered points with an uneven density (denser on the left), sorted.
fn sorted_points<const D: usize>(
    n: usize,
    width: f64,
    domain: Option<&Domain<D>>,
) -> (Grid<D>, Vec<Vector<D>>, Vec<Kind>) {
    let mut s = 987654321u64;
    let mut rand = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 11) as f64 / (1u64 << 53) as f64
    };
    let x: Vec<Vector<D>> = (0..n)
        .map(|_| std::array::from_fn(|k| if k == 0 { rand().powi(2) } else { rand() }))
        .collect();
    let kinds: Vec<Kind> = (0..n)
        .map(|i| if i % 4 == 0 { Kind::Wall } else { Kind::Fluid })
        .collect();
    let mut grid = Grid::default();
    let order = grid.build(&x, width, domain).expect("grid").to_vec();
    let x = order.iter().map(|&o| x[o as usize]).collect();
    let kinds = order.iter().map(|&o| kinds[o as usize]).collect();
    (grid, x, kinds)
}

fn check_pieces<const D: usize>(grid: &Grid<D>, kinds: &[Kind], ranks: usize) {
    let w = WorkWeights::default();
    let dec = Decomposition::new(grid, kinds, w, ranks).expect("decomposition");
    // Every non-empty cell owned exactly once, no empty cell owned.
    let mut times = vec![0usize; grid.cell_count()];
    for r in 0..ranks {
        for &c in dec.owned_cells(r) {
            times[c] += 1;
            assert_eq!(dec.owner_of_cell(c), Some(r));
        }
    }
    for (c, &t) in times.iter().enumerate() {
        let filled = grid.cell_start[c + 1] > grid.cell_start[c];
        assert_eq!(t, filled as usize, "cell {c}");
    }
    // Pieces contiguous on the curve: owners along the curve never decrease.
    let owners: Vec<usize> = dec
        .cells
        .iter()
        .map(|&c| dec.owner_of_cell(c).unwrap())
        .collect();
    assert!(owners.windows(2).all(|p| p[0] <= p[1]), "{owners:?}");
    // The curve order is the Hilbert order of the cells.
    let bits = bits_for(&grid.dims);
    let keys: Vec<u64> = dec
        .cells
        .iter()
        .map(|&c| hilbert_key(&grid.coords(c), bits))
        .collect();
    assert!(keys.windows(2).all(|k| k[0] < k[1]));
    // Work adds up, and the imbalance bound holds.
    let total: u64 = kinds.iter().map(|&k| w.of(k)).sum();
    assert_eq!((0..ranks).map(|r| dec.rank_weight(r)).sum::<u64>(), total);
    let mean = total as f64 / ranks as f64;
    let largest = *dec.cell_weight.iter().max().unwrap() as f64;
    assert!(
        dec.imbalance() <= 1.0 + largest / mean + 1e-12,
        "ranks {ranks}: imbalance {} above 1 + {largest}/{mean}",
        dec.imbalance()
    );
    // Deterministic: the same input gives the same decomposition.
    assert_eq!(dec, Decomposition::new(grid, kinds, w, ranks).unwrap());
}

#[test]
fn pieces_own_every_cell_once_contiguously_and_within_the_balance_bound() {
    let (grid, _, kinds) = sorted_points::<2>(3000, 0.03, None);
    for ranks in [1, 2, 3, 4, 7, 16, 64] {
        check_pieces(&grid, &kinds, ranks);
    }
    let (grid, _, kinds) = sorted_points::<3>(4000, 0.08, None);
    for ranks in [1, 2, 3, 5, 8, 27] {
        check_pieces(&grid, &kinds, ranks);
    }
}

#[test]
fn more_ranks_than_cells_leaves_some_ranks_empty_but_owns_every_cell() {
    let (grid, _, kinds) = sorted_points::<2>(50, 0.5, None);
    let ranks = grid.cell_count() + 3;
    check_pieces(&grid, &kinds, ranks);
}

#[test]
fn bad_weights_and_zero_ranks_are_refused() {
    assert!(WorkWeights::with_wall_weight(-0.1).is_err());
    assert!(WorkWeights::with_wall_weight(1.5).is_err());
    assert!(WorkWeights::with_wall_weight(f64::NAN).is_err());
    let (grid, _, kinds) = sorted_points::<2>(50, 0.2, None);
    assert!(Decomposition::new(&grid, &kinds, WorkWeights::default(), 0).is_err());
}

/// Ghosts of every rank = the non-owned particles some owned particle has within its
/// cutoff, by brute force over all pairs (walls a smaller cutoff, as in a run).
fn check_ghosts<const D: usize>(domain: Option<Domain<D>>, n: usize, rc: f64, ranks: usize) {
    let (grid, x, kinds) = sorted_points::<D>(n, rc, domain.as_ref());
    let cutoff = |i: usize| if kinds[i] == Kind::Wall { 0.5 * rc } else { rc };
    let dec = Decomposition::new(&grid, &kinds, WorkWeights::default(), ranks).unwrap();
    let periodic = domain.as_ref().filter(|d| d.any_periodic());
    let mut wrapped = false;
    for r in 0..ranks {
        let ghosts = dec.ghost_particles(&grid, &x, domain.as_ref(), r, cutoff);
        let owned = |i: usize| dec.owner_of_particle(&grid, i) == r;
        let expect: Vec<usize> = (0..x.len())
            .filter(|&j| !owned(j))
            .filter(|&j| {
                (0..x.len()).any(|i| {
                    owned(i) && {
                        let d: Vector<D> = match periodic {
                            Some(p) => p.separation(&x[i], &x[j]),
                            None => std::array::from_fn(|k| x[j][k] - x[i][k]),
                        };
                        let r2: f64 = d.iter().map(|v| v * v).sum();
                        r2 > 0.0 && r2 < cutoff(i).powi(2)
                    }
                })
            })
            .collect();
        assert_eq!(ghosts, expect, "rank {r} of {ranks}");
        // The same set as the neighbour lists' own entries.
        let mut nbrs = mph::neighbor::Neighbors::default();
        nbrs.build(&grid, &x, domain.as_ref(), cutoff, 0.5 * rc);
        let mut listed: Vec<usize> = (0..x.len())
            .filter(|&i| owned(i))
            .flat_map(|i| {
                nbrs.range(i)
                    .map(|e| nbrs.j[e] as usize)
                    .collect::<Vec<_>>()
            })
            .filter(|&j| !owned(j))
            .collect();
        listed.sort_unstable();
        listed.dedup();
        assert_eq!(ghosts, listed, "rank {r} of {ranks}: against the lists");
        // Every ghost lies in a ghost cell.
        let cells = dec.ghost_cells(&grid, r);
        assert!(ghosts
            .iter()
            .all(|&j| cells.binary_search(&(grid.cell_of[j] as usize)).is_ok()));
        // Some ghost is reached only across the periodic boundary.
        if let Some(p) = periodic {
            wrapped |= ghosts.iter().any(|&j| {
                (0..x.len()).all(|i| {
                    !owned(i) || {
                        let r2: f64 = (0..D).map(|k| (x[j][k] - x[i][k]).powi(2)).sum();
                        r2 >= cutoff(i).powi(2)
                    }
                }) && p.any_periodic()
            });
        }
    }
    if periodic.is_some() {
        assert!(
            wrapped,
            "no ghost across the periodic axis: the test does not test it"
        );
    }
}

#[test]
fn ghosts_are_the_non_owned_particles_of_the_owned_lists_2d() {
    for ranks in [2, 3, 5] {
        check_ghosts::<2>(None, 1500, 0.06, ranks);
    }
}

#[test]
fn ghosts_are_the_non_owned_particles_of_the_owned_lists_2d_periodic() {
    let domain = Domain {
        min: [0.0, 0.0],
        max: [1.0, 1.0],
        periodic: [false, true],
    };
    for ranks in [2, 4] {
        check_ghosts::<2>(Some(domain.clone()), 1500, 0.06, ranks);
    }
}

#[test]
fn ghosts_are_the_non_owned_particles_of_the_owned_lists_3d_periodic() {
    let domain = Domain {
        min: [0.0, 0.0, 0.0],
        max: [1.0, 1.0, 1.0],
        periodic: [false, true, false],
    };
    for ranks in [2, 3] {
        check_ghosts::<3>(Some(domain.clone()), 2500, 0.15, ranks);
    }
    check_ghosts::<3>(None, 2500, 0.15, 4);
}
