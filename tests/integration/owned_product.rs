//! `parallel::owned_product::OwnedRows`, the 2D distributed multigrid's product of a rank's
//! assembled owned rows (docs/parallel.md, "The owned rows multiplied as a triangle and
//! the ghost columns (session 16)"): on the rows of the 2D dam break's A, split as a rank
//! would hold them (its owned rows, the others its ghosts), the split product equals the
//! full rows' block CSR product to round-off, its blocks are the full rows' (the owned-owned
//! part once as a triangle, the ghost columns as rows), and it repeats its bits.

use crate::common::{self, Rng, DAM_BREAK_2D};

use mph::linalg::block_csr::BlockCsr;
use mph::parallel::owned_product::OwnedRows;

/// The rows `owned` of `a` (its columns kept: the "local" rows are all of A's).
fn rows_of(a: &BlockCsr<2>, owned: &[u32]) -> BlockCsr<2> {
    let mut out = BlockCsr::<2> {
        n: owned.len(),
        ncols: a.n,
        row_ptr: vec![0],
        col: Vec::new(),
        val: Vec::new(),
    };
    for &r in owned {
        let range = a.row_ptr[r as usize]..a.row_ptr[r as usize + 1];
        out.col.extend_from_slice(&a.col[range.clone()]);
        out.val.extend_from_slice(&a.val[range]);
        out.row_ptr.push(out.col.len());
    }
    out
}

fn check_split(a: &BlockCsr<2>, owned: &[u32], rng: &mut Rng) {
    let a_owned = rows_of(a, owned);
    let rows = OwnedRows::new(&a_owned, owned, a.n);
    let (ghost_rows, ghost_blocks) = rows.ghost_counts();
    assert!(ghost_rows > 0 && ghost_rows <= owned.len(), "a real cut");
    // Every block of the owned rows is in the split once: the owned-owned ones as the
    // triangle (the diagonal once, the others for both of their rows) or a ghost block.
    assert_eq!(
        2 * rows.upper_blocks() - owned.len() + ghost_blocks,
        a_owned.block_count(),
        "the split holds the owned rows' blocks"
    );
    let x_local: Vec<f64> = (0..a.n * 2).map(|_| rng.symmetric()).collect();
    let x: Vec<f64> = owned
        .iter()
        .flat_map(|&r| [x_local[2 * r as usize], x_local[2 * r as usize + 1]])
        .collect();
    let mut want = vec![0.0; owned.len() * 2];
    a_owned.spmv(&x_local, &mut want);
    let mut got = vec![f64::NAN; owned.len() * 2];
    rows.product(&x, &x_local, &mut got);
    // Round-off of a row sum: relative to the row's Σ |A_ij| |x_j|.
    for k in 0..owned.len() {
        for c in 0..2 {
            let mut scale = 0.0;
            for e in a_owned.row_ptr[k]..a_owned.row_ptr[k + 1] {
                let j = a_owned.col[e] as usize;
                for d in 0..2 {
                    scale += (a_owned.val[e][c][d] * x_local[2 * j + d]).abs();
                }
            }
            let (g, w) = (got[2 * k + c], want[2 * k + c]);
            assert!(
                (g - w).abs() <= 1e-13 * scale,
                "row {k}.{c}: {g} against the full rows' {w} (scale {scale})"
            );
        }
    }
    let mut again = vec![0.0; owned.len() * 2];
    rows.product(&x, &x_local, &mut again);
    assert_eq!(
        common::bits(&again),
        common::bits(&got),
        "the same bits again"
    );
}

#[test]
fn the_split_owned_rows_multiply_as_the_full_rows() {
    let mut sim = common::build::<2>(DAM_BREAK_2D, &[]);
    common::run_steps(&mut sim, 2);
    sim.prepare_step().expect("a prepared step");
    sim.ensure_matrix();
    let a = sim.system().0;
    assert!(a.n > 300, "a real system");
    let n = a.n as u32;
    let mut rng = Rng::new(16);
    // The first half of the rows (by cell: one side of a cut), the second half, and a
    // scattered subset (many ghosts).
    check_split(a, &(0..n / 2).collect::<Vec<_>>(), &mut rng);
    check_split(a, &(n / 3..n).collect::<Vec<_>>(), &mut rng);
    check_split(
        a,
        &(0..n).filter(|r| r % 5 != 0).collect::<Vec<_>>(),
        &mut rng,
    );
}
