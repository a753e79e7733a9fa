//! Rows of a block CSR matrix as a message of f64 values: per row its length, then per
//! block its column and its D × D values (row-major). What the distributed multigrid sends
//! when a neighbour needs rows of a prolongator it does not own (the fine level's smoothed
//! P in 2D, P₁ in 3D). Columns and lengths fit an f64 exactly (both < 2⁵³).

use crate::linalg::block_csr::{Block, BlockCsr};

/// The rows `rows` of `p`, in that order, as one message.
pub fn pack_rows<const D: usize>(
    p: &BlockCsr<D>,
    rows: impl IntoIterator<Item = usize>,
) -> Vec<f64> {
    let mut out = Vec::new();
    for k in rows {
        let range = p.row_ptr[k]..p.row_ptr[k + 1];
        out.push(range.len() as f64);
        for e in range {
            out.push(p.col[e] as f64);
            out.extend(p.val[e].iter().flatten());
        }
    }
    out
}

/// Reads the next row of a message of [`pack_rows`] at `*at`, moving `*at` past it, as
/// (column, block) pairs; `None` if the message ends inside the row.
pub fn read_row<const D: usize>(buf: &[f64], at: &mut usize) -> Option<Vec<(u32, Block<D>)>> {
    let len = *buf.get(*at)? as usize;
    *at += 1;
    let mut row = Vec::with_capacity(len);
    for _ in 0..len {
        let e = buf.get(*at..*at + 1 + D * D)?;
        let block: Block<D> = std::array::from_fn(|i| std::array::from_fn(|j| e[1 + i * D + j]));
        row.push((e[0] as u32, block));
        *at += 1 + D * D;
    }
    Some(row)
}
