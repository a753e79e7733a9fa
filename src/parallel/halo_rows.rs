//! The owned rows of a coarse operator on the ranks with their halo: what levels 1 and 2 of
//! the 3D multigrid on the ranks share (`dist_level1`, `dist_level2`). Rows are the owned
//! nodes (cells, aggregates) in increasing one-process index; columns the local nodes, owned
//! then ghosts in the halo's slot order; each row keeps the one-process column order, so a
//! row's product sums in one process's order.

use super::halo::{global_dot, HaloPlan};
use crate::linalg::block_csr::{Block, BlockCsr};
use crate::multigrid::smoother::{lanczos_max, lanczos_start};
use mpi::traits::*;

/// A level's owned rows, their halo and the exchange buffer: the distributed product.
pub struct HaloRows<const D: usize> {
    /// One-process index of each owned node, increasing.
    pub owned: Vec<u32>,
    /// One-process index of each ghost node, in the halo's slot order.
    pub ghosts: Vec<u32>,
    /// The owned rows; columns the local nodes (owned, then ghosts).
    pub(super) a: BlockCsr<D>,
    pub(super) halo: HaloPlan,
    /// x on the local nodes, the exchange's buffer.
    local_x: Vec<[f64; D]>,
}

impl<const D: usize> HaloRows<D> {
    /// From rows already in the local numbering (`a.ncols` = owned + ghosts).
    pub(super) fn from_parts(
        owned: Vec<u32>,
        ghosts: Vec<u32>,
        a: BlockCsr<D>,
        halo: HaloPlan,
    ) -> Self {
        let local_x = vec![[0.0; D]; a.ncols];
        Self {
            owned,
            ghosts,
            a,
            halo,
            local_x,
        }
    }

    /// Scalar rows of the owned nodes.
    pub fn size(&self) -> usize {
        self.owned.len() * D
    }

    /// y = A x on the owned nodes (x on the owned nodes): one exchange of the ghosts'
    /// values, then the owned rows. Collective.
    pub fn product<C: Communicator>(&mut self, comm: &C, x: &[f64], y: &mut [f64]) {
        let n = self.owned.len();
        for (slot, v) in self.local_x[..n].iter_mut().zip(x.chunks_exact(D)) {
            slot.copy_from_slice(v);
        }
        self.halo.exchange(comm, &mut self.local_x);
        self.a.spmv(self.local_x.as_flattened(), y);
    }

    /// The scalar diagonal of the owned rows; Err(one-process index) of an owned node
    /// without its diagonal block.
    pub fn diagonal(&self) -> Result<Vec<f64>, u32> {
        let mut diag = Vec::with_capacity(self.size());
        for k in 0..self.a.n {
            // The columns are in the one-process order, not the local one: a linear search.
            let range = self.a.row_ptr[k]..self.a.row_ptr[k + 1];
            let at = self.a.col[range.clone()]
                .iter()
                .position(|&c| c as usize == k)
                .map(|e| range.start + e)
                .ok_or(self.owned[k])?;
            diag.extend((0..D).map(|c| self.a.val[at][c][c]));
        }
        Ok(diag)
    }

    /// The Lanczos estimate of ρ(D⁻¹A) on the ranks (`inv_diag` of the owned rows, of
    /// `n_global` scalar rows over all ranks): one process's start vector of the scalar rows,
    /// the distributed product, exact global sums, so one process's estimate to round-off.
    /// Collective.
    pub fn spectral_bound<C: Communicator>(
        &mut self,
        comm: &C,
        inv_diag: &[f64],
        n_global: usize,
        iterations: usize,
    ) -> f64 {
        let start: Vec<f64> = self
            .owned
            .iter()
            .flat_map(|&g| (0..D).map(move |c| lanczos_start(g as usize * D + c)))
            .collect();
        lanczos_max(
            n_global,
            &mut |x, y| self.product(comm, x, y),
            inv_diag,
            start,
            &mut |x, y| global_dot(comm, x, y),
            iterations,
        )
    }

    /// Bytes of one exchange this rank receives (the ghosts' values).
    pub fn halo_bytes(&self) -> usize {
        self.halo.recv_bytes(D)
    }

    /// The owned rows' entries as (row, column, block) of the one-process nodes, rows
    /// increasing and each row's columns in the one-process order.
    pub fn global_entries(&self) -> impl Iterator<Item = (u32, u32, &Block<D>)> + '_ {
        let n = self.owned.len();
        self.owned.iter().enumerate().flat_map(move |(k, &g)| {
            (self.a.row_ptr[k]..self.a.row_ptr[k + 1]).map(move |e| {
                let c = self.a.col[e] as usize;
                let global = if c < n {
                    self.owned[c]
                } else {
                    self.ghosts[c - n]
                };
                (g, global, &self.a.val[e])
            })
        })
    }
}

/// 1/d of each scalar diagonal entry, 0 where d ≤ 0 (the smoother's and Lanczos' D⁻¹).
pub fn inverse(diag: &[f64]) -> Vec<f64> {
    diag.iter()
        .map(|&d| if d > 0.0 { 1.0 / d } else { 0.0 })
        .collect()
}
