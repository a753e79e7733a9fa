//! Unit tests of `src/multigrid/hierarchy.rs`.

use mph::linalg::block_csr::BlockCsr;
use mph::linalg::sym_csr::SymmetricBlockCsr;
use mph::linalg::Preconditioner;
use mph::multigrid::fine_level::FineLevel;
use mph::multigrid::hierarchy::*;
use mph::multigrid::params::MultigridParams;
use mph::multigrid::MgPreconditioner;

/// A 2×2-block SPD matrix on an nx × ny grid (mass plus an anisotropic coupling of
/// neighbours), node (x, y) in cell (x / 3, y / 3), nodes numbered row by row (so the
/// rows of one cell are not contiguous).
fn grid_system(nx: usize, ny: usize) -> (BlockCsr<2>, Vec<[u32; 2]>) {
    let id = |x: usize, y: usize| (y * nx + x) as u32;
    let mut a = BlockCsr::<2> {
        n: nx * ny,
        ncols: nx * ny,
        row_ptr: vec![0],
        ..Default::default()
    };
    let mut cells = Vec::new();
    for y in 0..ny {
        for x in 0..nx {
            let mut row: Vec<(u32, [[f64; 2]; 2])> = Vec::new();
            let off = [[-1.0, -0.25], [-0.25, -0.5]];
            let mut diag = [[1.0, 0.1], [0.1, 2.0]];
            let near: Vec<(usize, usize)> = [(0, -1), (-1, 0), (1, 0), (0, 1)]
                .iter()
                .map(|&(dx, dy)| (x as i64 + dx, y as i64 + dy))
                .filter(|&(u, v)| u >= 0 && v >= 0 && u < nx as i64 && v < ny as i64)
                .map(|(u, v)| (u as usize, v as usize))
                .collect();
            for &(u, v) in &near {
                row.push((id(u, v), off));
                for r in 0..2 {
                    for c in 0..2 {
                        diag[r][c] -= off[r][c];
                    }
                }
            }
            row.push((id(x, y), diag));
            row.sort_by_key(|e| e.0);
            for (j, b) in row {
                a.col.push(j);
                a.val.push(b);
            }
            a.row_ptr.push(a.col.len());
            cells.push([(x / 3) as u32, (y / 3) as u32]);
        }
    }
    (a, cells)
}

#[test]
fn matrix_free_build_is_the_build_with_an_unsmoothed_fine_transfer() {
    let (a, cells) = grid_system(17, 13);
    let params = MultigridParams {
        smooth_fine_transfer: false,
        coarsest_size: 4,
        ..MultigridParams::smoothed_chebyshev()
    };
    let upper = SymmetricBlockCsr::new(&a);
    let assembled = Multigrid::build_with_fine_operator(&a, &upper, &cells, &params).unwrap();
    let diag: Vec<_> = (0..a.n).map(|i| a.val[a.find(i, i).unwrap()]).collect();
    let fine = FineLevel {
        operator: &upper,
        block_diagonal: &diag,
    };
    let mut source = &a;
    let mut free = Multigrid::build_matrix_free(fine, &cells, &mut source, &params).unwrap();
    assert!(assembled.levels.len() >= 3);
    assert_eq!(assembled.levels.len(), free.levels.len());
    assert_eq!(assembled.sizes[1..], free.sizes[1..]);
    assert_eq!(
        free.sizes[0],
        (a.n, 0),
        "the fine level's blocks are not known"
    );
    assert!(free.to_string().contains("not held"));
    assert!(assembled.operator_complexity().unwrap() > 1.0);
    for (x, y) in assembled.ops_upper.iter().zip(&free.ops_upper) {
        assert_eq!(x.parts(), y.parts());
    }
    for (x, y) in assembled.levels.iter().zip(&free.levels) {
        assert_eq!((&x.p.col, &x.p.val), (&y.p.col, &y.p.val));
    }
    // The level above the particles is smoothed: P₁ has more than one block per row.
    assert!(free.levels[1].p.block_count() > free.levels[1].p.n);
    // The same cycle, bit for bit.
    let r: Vec<f64> = (0..a.n * 2)
        .map(|i| ((i * 7919) % 13) as f64 - 6.0)
        .collect();
    let (mut z1, mut z2) = (vec![0.0; r.len()], vec![0.0; r.len()]);
    let mut mg = assembled;
    MgPreconditioner {
        fine: &upper,
        mg: &mut mg,
    }
    .apply(&r, &mut z1);
    MgPreconditioner {
        fine: &upper,
        mg: &mut free,
    }
    .apply(&r, &mut z2);
    assert_eq!(z1, z2);
    assert!(z1.iter().any(|v| *v != 0.0));
}
