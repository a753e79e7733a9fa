//! Unit tests of `src/neighbor.rs`.

use mph::neighbor::*;
use mph::vecd::Vector;

/// Jittered lattice points, deterministic.
fn points(n_side: usize, spacing: f64) -> Vec<Vector<2>> {
    let mut s = 12345u64;
    let mut jitter = || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((s >> 11) as f64 / (1u64 << 53) as f64 - 0.5) * 0.6 * spacing
    };
    let mut x = Vec::new();
    for a in 0..n_side {
        for b in 0..n_side {
            x.push([
                (a as f64 + 0.5) * spacing + jitter(),
                (b as f64 + 0.5) * spacing + jitter(),
            ]);
        }
    }
    x
}

fn check(domain: Option<Domain<2>>) {
    let l = 1.0e-3;
    let (rc, hp) = (3.5 * l, 1.75 * l);
    let mut x = points(24, l);
    let mut grid = Grid::default();
    let order = grid.build(&x, rc, domain.as_ref()).expect("grid");
    x = order.iter().map(|&o| x[o as usize]).collect();
    let mut nbrs = Neighbors::default();
    // A smaller cutoff for every third particle, as walls get.
    let cutoff = |i: usize| if i.is_multiple_of(3) { hp } else { rc };
    nbrs.build(&grid, &x, domain.as_ref(), cutoff, hp);
    for i in 0..x.len() {
        let sep = |j: usize| -> Vector<2> {
            match &domain {
                Some(d) => d.separation(&x[i], &x[j]),
                None => [x[j][0] - x[i][0], x[j][1] - x[i][1]],
            }
        };
        let dist = |j: usize| (sep(j)[0].powi(2) + sep(j)[1].powi(2)).sqrt();
        let expect_near: Vec<u32> = (0..x.len())
            .filter(|&j| j != i && dist(j) < hp)
            .map(|j| j as u32)
            .collect();
        let expect_far: Vec<u32> = (0..x.len())
            .filter(|&j| j != i && dist(j) >= hp && dist(j) < cutoff(i))
            .map(|j| j as u32)
            .collect();
        let near: Vec<u32> = nbrs.pressure_range(i).map(|e| nbrs.j[e]).collect();
        let far: Vec<u32> = nbrs.far_range(i).map(|e| nbrs.j[e]).collect();
        // Brute force lists are in increasing j: so must both parts be.
        assert_eq!(near, expect_near, "particle {i}: pairs within h_p");
        assert_eq!(far, expect_far, "particle {i}: the other pairs");
        for e in nbrs.range(i) {
            let j = nbrs.j[e] as usize;
            let (r, ev) = nbrs.geometry(i, e, &x);
            assert!((r - dist(j)).abs() < 1e-15);
            assert_eq!(nbrs.distance(i, e, &x).to_bits(), r.to_bits());
            let d = sep(j);
            assert!((ev[0] * r - d[0]).abs() < 1e-15);
            assert!((ev[1] * r - d[1]).abs() < 1e-15);
        }
    }
}

#[test]
fn lists_match_brute_force_with_the_pressure_pairs_first() {
    check(None);
}

#[test]
fn lists_match_brute_force_across_periodic_boundaries() {
    check(Some(Domain {
        min: [0.0, 0.0],
        max: [0.024, 0.024],
        periodic: [true, false],
    }));
}
