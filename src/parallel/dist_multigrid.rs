//! The shipped multigrid preconditioner (`sa-cheb-mgcg`: on the assembled A in 2D, matrix-free
//! in 3D) on N ranks (docs/parallel.md "Hierarchy"): the same operator as the one-process
//! [`MgPreconditioner`] to round-off, so that CG takes the one-process iterations.
//!
//! **Level 0 (the particles) is distributed.** A rank holds the assembled rows of A of its
//! owned fluid particles (their columns are owned and ghost rows of the local set); the
//! smoother is the one-process [`Smoother`] (Chebyshev or damped Jacobi) applied with the
//! distributed product (one exchange of the ghost rows of x, then the owned rows) and the
//! owned part of D⁻¹. Its spectral bound is the one-process Lanczos estimate
//! ([`lanczos_max`]) run on the ranks: the same start vector (a hash of each scalar row's
//! one-process index), the distributed product, and inner products that are exact global
//! sums; it differs from the one-process estimate by round-off only (one process sums in
//! chunked floating point and multiplies by A's upper triangle).
//!
//! **Level 1 (the cells) is the first coarse level.** Its nodes are the non-empty cells of
//! the fluid, numbered as one process numbers them (`hierarchy::aggregate` with shift 0:
//! by cell, highest axis first): every rank gathers the (cell, fluid rows) pairs of all
//! ranks once per build, which gives every row its one-process index and every local row
//! (owned or ghost) its aggregate. A cell is owned whole by one rank (the decomposition cuts
//! between cells), so no aggregate of level 1 is split between ranks: the piecewise-constant
//! P₀ is local. The smoothed P = (I − ω D⁻¹A) P₀ of an owned row needs only the row's own
//! blocks of A and its neighbours' aggregates: local. The Galerkin product A₁ = Pᵀ A P
//! needs (A P)_i = Σ_j A_ij P_j over the row's neighbours j, ghosts included: the ghosts'
//! rows of P come from their owners through the row exchange (once per build, a variable
//! length message per neighbour). Each rank forms its part Σ_{i owned} P_iᵀ (A P)_i.
//!
//! **Levels 1..L are agglomerated on rank 0.** The ranks send their parts of A₁ as
//! (row, column, block) triplets to rank 0, which sums them (in rank order: deterministic)
//! and builds the rest of the hierarchy with the one-process code (`Multigrid::build` of A₁
//! on the cells shifted once, with the parameters shifted by one level). In a cycle each
//! rank pre-smooths, restricts its residual onto the aggregates its rows of P touch, and
//! sends those values to rank 0 (`MPI_Gatherv`); rank 0 sums them into r₁, runs the
//! one-process cycle from level 1 down, and sends every rank the values of e₁ on its
//! touched aggregates (`MPI_Scatterv`); each rank prolongs and post-smooths. The bytes per
//! cycle are the touched aggregates of all ranks (about the cells of the fluid, plus the
//! neighbours' cells P's smoothing reaches), twice: the scaling limit of this design, which
//! docs/parallel.md quantifies.
//!
//! **In 3D the fine level is matrix-free** ([`matrix_free_fine`]), as the shipped one-process
//! 3D solver's (`solver.operator = "matrix-free"`): no rows of A are assembled; CG multiplies
//! by the `LocalSystem`'s matrix-free A, the smoother, the cycle's residual and the Lanczos
//! bound by its copy Â (the short-range viscous operator of `cycle_viscosity_radius_ratio`,
//! f32 values with `precision = "f32"`: [`cycle_operator`]); P₀ is piecewise constant (the
//! first transfer unsmoothed), so no rows of P travel, and A₁ = P₀ᵀ A P₀ is streamed from the
//! rows of A, each rank the coarse rows of its own cells: the one-process A₁ bit for bit
//! (`streamed_coarse_part`). Levels 1..L, the cycle and the kept hierarchy are the 2D ones,
//! except that **level 1 runs on the ranks when there is a level 2** ([`super::dist_level1`]):
//! each rank keeps the rows of A₁ of its own cells with a halo of cells, smooths level 1
//! there (its bound from the distributed Lanczos), restricts to the level-2 aggregates its
//! rows of P₁ reach and sends those to rank 0, which runs the one-process cycle from level
//! 2 down — about 8× fewer values per cycle than level 1's. Then rank 0 never receives A₁:
//! each rank forms its part of A₂ = P₁ᵀA₁P₁ (`Level1::level2_part`), rank 0 adds the parts
//! in rank order and builds levels 2..L from A₂ with the one-process `Multigrid::build`
//! (the parameters shifted two levels). Without a level 2 (A₁ the coarsest) rank 0 gathers
//! A₁ as in 2D and level 1 stays there; a cycle with level 1 on rank 0 otherwise (the
//! check's comparison, a kept hierarchy whose cells lost their owners) gathers A₁ then,
//! once ([`DistMultigrid::run_level1_on_ranks`]). A kept
//! hierarchy's level 1 stays with the build's cell owners: rows of P₀ that migrated with
//! their particles send their cells' partial residuals to those owners and get the
//! corrections back (`dist_level1::ForeignCells`).
//!
//! What it refuses (the one-process options that need more than this): the patch smoother,
//! affine coarse modes, l1-Jacobi, the W-cycle, the inclusions' blocks and rigid-body
//! deflation, and a fine level no larger than `coarsest_size` (one dense solve on one
//! process).
//!
//! **Kept for `rebuild_interval` solves** ([`KeptHierarchy`]), as one process keeps its
//! own: rank 0's levels 1..L and, on every rank, the build's rows of P of its owned
//! particles by id ([`super::kept_rows`], sent along with their particles at the migration:
//! the sender knows the destination, so no directory and no request round are needed). A
//! reuse, decided alike on every rank (one all-reduce: every owned row has its kept row,
//! and as many rows as at the build), refreshes level 0 from the current A — the owned rows,
//! the one-process numbering, the distributed Lanczos bound and the smoother, as a build —
//! and recomputes the coarse gather/scatter pattern (the touched aggregates change with the
//! owned particles); it skips P's smoothing, the ghost rows' exchange, the Galerkin product
//! and the coarse build.

use super::dist_level1::{
    level2_aggregates, ForeignCells, Level1, Level1Rows, TAG_P1_COUNT, TAG_P1_ROWS,
};
use super::distributed::{CycleOperator, GlobalReduction, LocalSet, LocalSystem};
use super::exact_cg::{exact_jacobi_cg, exact_pcg, inverse_diagonal};
use super::halo::{displacements, gather_to_root, global_dot, sendable};
use super::kept_rows::KeptRows;
use super::owned_product::OwnedRows;
use super::row_messages::{pack_rows, read_row};
use super::status::{agree_in_step, test_failure_in};
use crate::linalg::block_csr::{Block, BlockCsr};
use crate::linalg::block_ops::{multiply, transpose};
use crate::linalg::sym_csr::SymmetricBlockCsr;
use crate::linalg::sym_rows::expand_upper;
use crate::linalg::{ops, CgError, CgParams, Preconditioner};
use crate::multigrid::hierarchy::smooth_prolongator;
use crate::multigrid::smoother::{lanczos_max, lanczos_start, Smoother, SmootherWork, Spectrum};
use crate::multigrid::SmootherKind;
use crate::multigrid::{CoarseModes, Cycle, MgPreconditioner, Multigrid, MultigridParams};
use crate::physics::assembly::stream_coarse_rows;
use crate::physics::{assemble, Assembly, Model, State};
use mpi::collective::SystemOperation;
use mpi::datatype::{Partition, PartitionMut};
use mpi::traits::*;
use mpi::Count;
use std::cell::RefCell;
use std::time::Instant;

/// Message tags of the exchange of P's ghost rows (the halo uses 1–3, rows 4, offers 5–6).
const TAG_P_COUNT: i32 = 9;
const TAG_P_ROWS: i32 = 10;

/// The build's one numerical failure (decided on rank 0, broadcast): the step falls back to
/// the exact Jacobi-CG, as one process falls back. Every other error of a build is a refusal
/// of the parameters or a bug, and fails the step.
const COARSE_NOT_DEFINITE: &str = "the coarse levels' Cholesky factor (rank 0) is not positive \
                                   definite";

/// What the coarse gather and scatter cost this rank.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CoarseTraffic {
    /// Cycles applied.
    pub cycles: u64,
    /// f64 this rank sends to rank 0 per cycle (its touched aggregates × D), and receives
    /// back.
    pub values_per_cycle: u64,
    /// On rank 0: the f64 it receives per cycle from all ranks together (and sends back).
    pub root_values_per_cycle: u64,
    /// Bytes of this rank's part of A₁ sent to rank 0 (at the build, or when a cycle with
    /// level 1 on rank 0 first needs it), and of P's ghost rows it sent to its neighbours.
    pub a1_bytes: u64,
    pub p_row_bytes: u64,
    /// With level 1 on the ranks: bytes of this rank's part of A₂ sent to rank 0 at the
    /// build, and of P₁'s ghost rows it sent to its neighbours.
    pub a2_bytes: u64,
    pub p1_row_bytes: u64,
    /// On rank 0: the bytes of coarse operators it received at the build (A₁'s parts, or
    /// with level 1 on the ranks A₂'s).
    pub root_build_bytes: u64,
    /// With level 1 on the ranks: the f64 this rank sends per cycle to the level-1 owners
    /// of cells its kept rows of P₀ reach but it does not own (and receives back).
    pub foreign_values_per_cycle: u64,
}

/// Why the distributed multigrid cannot run these parameters, if it cannot.
pub fn supported(params: &MultigridParams) -> Result<(), String> {
    let refuse = |what: &str| Err(format!("the distributed multigrid does not support {what}"));
    if params.patch_smoother {
        return refuse("the patch smoother (multigrid.patch_smoother = true)");
    }
    if params.coarse_modes == CoarseModes::Affine {
        return refuse("affine coarse modes (multigrid.coarse_modes = \"affine\")");
    }
    if params.smoother == SmootherKind::L1Jacobi {
        return refuse("l1-jacobi (multigrid.smoother = \"l1-jacobi\")");
    }
    if params.cycle == Cycle::W {
        return refuse("the W-cycle (multigrid.cycle = \"w\")");
    }
    if params.inclusion_blocks || params.rigid_deflation {
        return refuse("the inclusions' blocks or rigid-body deflation");
    }
    if params.first_aggregate_split != [1; 3] {
        // Its level 1 is the owned rows of each cell, consecutive in the local order.
        return refuse(
            "sub-cell aggregates (multigrid.first_aggregate_split; \
             --set multigrid.first_aggregate_split=1 runs the cell aggregates)",
        );
    }
    if params.max_levels == 0 {
        return refuse("multigrid.max_levels = 0 (one dense solve)");
    }
    Ok(())
}

/// Whether the ranks' fine level is matrix-free: in 3D, where the shipped one-process solver
/// is (`solver.operator = "matrix-free"`: the unsmoothed first transfer, A₁ streamed from the
/// rows of A, the cycle smoothing with the operator's copy Â), and not in 2D, whose shipped
/// solver smooths the first transfer of the assembled A.
pub fn matrix_free_fine<const D: usize>() -> bool {
    D == 3
}

/// The copy Â of the fine operator the ranks' cycle smooths with: what one process's
/// matrix-free fine operator keeps for these parameters (h_c = h_v is A itself: none).
pub fn cycle_operator<const D: usize>(params: &MultigridParams, model: &Model<D>) -> CycleOperator {
    if !matrix_free_fine::<D>() {
        return CycleOperator::default();
    }
    let (spacing, hv) = (model.spacing, model.kv.radius);
    CycleOperator {
        viscosity_radius: params
            .cycle_viscosity_radius_ratio
            .map(|r| r * spacing)
            .filter(|&hc| hc != hv),
        precision: params.precision,
    }
}

/// The parameters of the hierarchy below level 1 built as a hierarchy of its own (its level
/// 0 is level 1): transfer k of it is transfer k + 1 of the whole.
pub fn shifted_params(p: &MultigridParams) -> MultigridParams {
    MultigridParams {
        smoothed_levels: if p.smoothed_levels == usize::MAX {
            usize::MAX
        } else {
            p.smoothed_levels.saturating_sub(1)
        },
        smooth_fine_transfer: p.smooths_transfer(1),
        max_levels: p.max_levels - 1,
        ..p.clone()
    }
}

/// Rank 0's side of one coarse exchange: where each rank's values go in the coarse
/// right-hand side `r`, and the correction `x` they come back from.
struct Gathered<const D: usize> {
    /// Every rank's touched aggregates, concatenated in rank order, with counts and
    /// displacements in f64 (D per aggregate).
    touched_all: Vec<u32>,
    counts: Vec<Count>,
    displs: Vec<Count>,
    r: Vec<f64>,
    x: Vec<f64>,
    values: Vec<f64>,
}

impl<const D: usize> Gathered<D> {
    /// From the gathered touched lists (`gather_to_root` of every rank's aggregates) of a
    /// level of `nodes` aggregates.
    fn new(touched_all: &[f64], counts_agg: &[Count], nodes: usize) -> Self {
        let counts: Vec<Count> = counts_agg.iter().map(|&c| c * D as Count).collect();
        let displs = displacements(&counts);
        let total: usize = counts.iter().map(|&c| c as usize).sum();
        Self {
            touched_all: touched_all.iter().map(|&t| t as u32).collect(),
            counts,
            displs,
            r: vec![0.0; nodes * D],
            x: vec![0.0; nodes * D],
            // One spare element: never an empty buffer.
            values: vec![0.0; total + 1],
        }
    }

    /// f64 received from all ranks per exchange.
    fn total(&self) -> usize {
        self.counts.iter().map(|&c| c as usize).sum()
    }

    /// Rank 0's side: gathers every rank's partial sums on its touched aggregates (its own
    /// `mine`), adds them into `r` in rank order, `solve`s for `x`, and sends every rank
    /// `x` on its touched aggregates (its own into `back`).
    fn root_exchange<C: Communicator>(
        &mut self,
        comm: &C,
        mine: &[f64],
        back: &mut [f64],
        solve: impl FnOnce(&[f64], &mut [f64]),
    ) {
        let root_rank = comm.process_at_rank(0);
        {
            let mut part =
                PartitionMut::new(&mut self.values[..], &self.counts[..], &self.displs[..]);
            root_rank.gather_varcount_into_root(sendable(mine), &mut part);
        }
        self.r.fill(0.0);
        for (k, &g) in self.touched_all.iter().enumerate() {
            let g = g as usize;
            for c in 0..D {
                self.r[g * D + c] += self.values[k * D + c];
            }
        }
        solve(&self.r, &mut self.x);
        for (k, &g) in self.touched_all.iter().enumerate() {
            let g = g as usize;
            self.values[k * D..k * D + D].copy_from_slice(&self.x[g * D..g * D + D]);
        }
        let part = Partition::new(&self.values[..], &self.counts[..], &self.displs[..]);
        root_rank.scatter_varcount_into_root(&part, back);
    }
}

/// The other ranks' side of [`Gathered::root_exchange`].
fn leaf_exchange<C: Communicator>(comm: &C, mine: &[f64], back: &mut [f64]) {
    let root_rank = comm.process_at_rank(0);
    root_rank.gather_varcount_into(sendable(mine));
    root_rank.scatter_varcount_into(back);
}

/// A one-process hierarchy on rank 0 and its first level's operator (upper triangle), whose
/// cycle rank 0 runs from that level down.
struct RootHierarchy<const D: usize> {
    mg: Multigrid<D>,
    first: SymmetricBlockCsr<D>,
}

impl<const D: usize> RootHierarchy<D> {
    /// The one-process hierarchy of `a` (its rows in `cells`, coarsened as `Multigrid::build`
    /// coarsens them: the caller shifts the cells and the parameters to the level `a` is).
    fn build(
        a: &BlockCsr<D>,
        cells: &[[u32; D]],
        params: &MultigridParams,
    ) -> Result<Self, String> {
        let mg = Multigrid::build(a, cells, params).map_err(|_| COARSE_NOT_DEFINITE)?;
        Ok(Self {
            mg,
            first: SymmetricBlockCsr::new(a),
        })
    }

    /// x = B b, the V-cycle from the first level down.
    fn apply(&mut self, b: &[f64], x: &mut [f64]) {
        MgPreconditioner {
            fine: &self.first,
            mg: &mut self.mg,
        }
        .apply(b, x)
    }
}

/// Rank 0's part: the one-process hierarchy from level 1 down (A₁ gathered) or, with level 1
/// on the ranks, from level 2 down (A₂ from the ranks' parts); where each rank's level-1
/// values go in r₁ and, with level 1 on the ranks, its level-2 values in r₂.
struct RootLevels<const D: usize> {
    /// Levels 1..L: built at the build without a level 2; with level 1 on the ranks only
    /// when a cycle with level 1 on rank 0 needs it ([`DistMultigrid::gather_level1`]).
    from_level1: Option<RootHierarchy<D>>,
    /// Levels 2..L with level 1 on the ranks, and A₂ as summed (for the check).
    from_level2: Option<(RootHierarchy<D>, BlockCsr<D>)>,
    /// The level-1 cells (one-process order) and the hierarchy's parameters: what a later
    /// build of levels 1..L needs.
    cells: Vec<[u32; D]>,
    params: MultigridParams,
    level1: Gathered<D>,
    level2: Option<Gathered<D>>,
}

/// Every rank's (row, column, D×D block) triplets (`trip`: `gather_to_root`'s concatenation
/// in rank order) summed into one block CSR of `n` rows: the parts of one entry added in rank
/// order (a stable sort), so the same case and rank count give the same bits.
fn sum_in_rank_order<const D: usize>(trip: &[f64], n: usize) -> BlockCsr<D> {
    let mut entries: Vec<(u32, u32, Block<D>)> = trip
        .chunks_exact(2 + D * D)
        .map(|e| {
            let b: Block<D> = std::array::from_fn(|i| std::array::from_fn(|j| e[2 + i * D + j]));
            (e[0] as u32, e[1] as u32, b)
        })
        .collect();
    // Stable: the parts of one entry are summed in rank order.
    entries.sort_by_key(|e| (e.0, e.1));
    let mut a = BlockCsr::<D> {
        n,
        ncols: n,
        row_ptr: vec![0; n + 1],
        col: Vec::new(),
        val: Vec::new(),
    };
    let mut last: Option<(u32, u32)> = None;
    for (r, c, b) in entries {
        if last == Some((r, c)) {
            let v = a.val.last_mut().expect("an entry");
            for i in 0..D {
                for j in 0..D {
                    v[i][j] += b[i][j];
                }
            }
        } else {
            a.col.push(c);
            a.val.push(b);
            a.row_ptr[r as usize + 1] += 1;
            last = Some((r, c));
        }
    }
    for r in 0..n {
        a.row_ptr[r + 1] += a.row_ptr[r];
    }
    a
}

/// Whether one process's hierarchy of A₁ (`n1` cells, `n2` level-2 aggregates below them)
/// has a level 2: `Multigrid::build`'s condition for a first transfer, with the parameters
/// shifted to level 1 as rank 0 builds them. Every rank knows both counts from the build's
/// table, so all decide alike without rank 0's A₁.
fn has_level2(n1: usize, n2: usize, params: &MultigridParams) -> bool {
    let p = shifted_params(params);
    n1 > p.coarsest_size && p.max_levels > 0 && n2 < n1
}

/// The distributed multigrid of one step's system on this rank.
pub struct DistMultigrid<const D: usize> {
    /// Level 0's operator on the owned rows: assembled (2D; columns the local rows of the
    /// `LocalSystem`, owned and ghosts) or the system's matrix-free one (3D).
    fine: FineRows<D>,
    smoother: Smoother,
    /// The estimate of ρ(D⁻¹A) of level 0 (the one-process estimate to round-off).
    pub rho: f64,
    /// P on the owned rows, its columns the touched aggregates' positions in `touched`, and
    /// its transpose.
    p: BlockCsr<D>,
    pt: BlockCsr<D>,
    /// The level-1 aggregates this rank's rows of P reach, increasing.
    touched: Vec<u32>,
    /// One-process row of each owned row, and the cell of each owned row.
    pub global_rows: Vec<u32>,
    pub owned_cells: Vec<[u32; D]>,
    /// Rows and aggregates of level 0 and 1 over all ranks.
    pub global_size: (usize, usize),
    root: Option<RootLevels<D>>,
    /// Level 1 on the ranks (3D with a level 2: `super::dist_level1`), and whether this
    /// solve's cycle uses it (every rank's P₀ reaches only its own level-1 cells) or sends
    /// level 1 to rank 0 as without it.
    level1: Option<Level1<D>>,
    level1_active: bool,
    /// With level 1 on the ranks: whether rank 0 holds levels 1..L too (A₁ gathered for a
    /// cycle with level 1 on rank 0), the same on every rank.
    level1_gathered: bool,
    /// Position among the level-1 owned cells of each touched aggregate of P₀ (when active;
    /// u32::MAX: a foreign cell, see `foreign`).
    level1_pos: Vec<u32>,
    /// The level-1 owner of every cell (the build's).
    level1_owner: Vec<u32>,
    foreign: ForeignCells,
    r1: Vec<f64>,
    x1: Vec<f64>,
    /// The rows of A₁ of this rank's cells without a level 2 (3D; the product alone).
    level1_rows: Option<Level1Rows<D>>,
    /// The hierarchy from level 1 down as rank 0 prints it (empty on the other ranks).
    pub description: String,
    pub traffic: CoarseTraffic,
    work: SmootherWork,
    res: Vec<f64>,
    rc: Vec<f64>,
    xc: Vec<f64>,
}

/// Every rank's `mine`, concatenated in rank order.
fn all_gather_u64<C: Communicator>(comm: &C, mine: &[u64]) -> Vec<u64> {
    let size = comm.size() as usize;
    let n = mine.len() as Count;
    let mut counts = vec![0 as Count; size];
    comm.all_gather_into(&n, &mut counts[..]);
    let displs = displacements(&counts);
    let total: usize = counts.iter().map(|&c| c as usize).sum();
    // One spare element: never an empty buffer.
    let mut all = vec![0u64; total + 1];
    let spare = [0u64; 1];
    let send: &[u64] = if mine.is_empty() { &spare[..0] } else { mine };
    {
        let mut part = PartitionMut::new(&mut all[..], &counts[..], &displs[..]);
        comm.all_gather_varcount_into(send, &mut part);
    }
    all.truncate(total);
    all
}

/// The order of `hierarchy::aggregate`: highest axis first.
fn order_key<const D: usize>(c: &[u32; D]) -> [u32; D] {
    std::array::from_fn(|k| c[D - 1 - k])
}

/// Sends `sends[k]` to `neighbours[k]` and receives theirs (lengths first, with the tags
/// `(count, values)`), non-blocking.
pub fn exchange_variable<C: Communicator>(
    comm: &C,
    neighbours: &[i32],
    sends: &[Vec<f64>],
    (tag_count, tag_rows): (i32, i32),
) -> Vec<Vec<f64>> {
    let n = neighbours.len();
    let mine: Vec<u64> = sends.iter().map(|s| s.len() as u64).collect();
    let mut theirs = vec![0u64; n];
    mpi::request::multiple_scope(2 * n, |scope, reqs| {
        for (buf, &r) in theirs.chunks_mut(1).zip(neighbours) {
            let p = comm.process_at_rank(r);
            reqs.add(p.immediate_receive_into_with_tag(scope, buf, tag_count));
        }
        for (k, &r) in neighbours.iter().enumerate() {
            let p = comm.process_at_rank(r);
            reqs.add(p.immediate_send_with_tag(scope, &mine[k..k + 1], tag_count));
        }
        let mut done = Vec::with_capacity(2 * n);
        reqs.wait_all(&mut done);
    });
    // One spare element per buffer: never an empty (dangling) buffer.
    let mut received: Vec<Vec<f64>> = theirs.iter().map(|&c| vec![0.0; c as usize + 1]).collect();
    mpi::request::multiple_scope(2 * n, |scope, reqs| {
        for ((buf, &r), &c) in received.iter_mut().zip(neighbours).zip(&theirs) {
            let p = comm.process_at_rank(r);
            reqs.add(p.immediate_receive_into_with_tag(scope, &mut buf[..c as usize], tag_rows));
        }
        for (s, &r) in sends.iter().zip(neighbours) {
            let p = comm.process_at_rank(r);
            reqs.add(p.immediate_send_with_tag(scope, sendable(s), tag_rows));
        }
        let mut done = Vec::with_capacity(2 * n);
        reqs.wait_all(&mut done);
    });
    for (buf, &c) in received.iter_mut().zip(&theirs) {
        buf.truncate(c as usize);
    }
    received
}

/// Level 0's operator on this rank's owned rows.
enum FineRows<const D: usize> {
    /// The assembled rows (columns the local rows of the `LocalSystem`) as full block rows,
    /// which the build reads (dropped once it is done), and split for the product
    /// (`OwnedRows`: the owned-owned triangle and the ghost columns): 2D.
    Assembled(BlockCsr<D>, Box<OwnedRows<D>>),
    /// The `LocalSystem`'s matrix-free operator: CG multiplies by A, the cycle by its copy
    /// Â ([`LocalSystem::apply_for_preconditioner`]): 3D.
    MatrixFree,
}

impl<const D: usize> Default for FineRows<D> {
    fn default() -> Self {
        FineRows::Assembled(BlockCsr::default(), Box::default())
    }
}

impl<const D: usize> FineRows<D> {
    /// y = A x (the CG's product) on the owned rows.
    fn product<C: Communicator>(
        &self,
        comm: &C,
        sys: &mut LocalSystem<D>,
        x: &[f64],
        y: &mut [f64],
    ) {
        match self {
            FineRows::Assembled(_, rows) => rows.product(x, sys.local_x(comm, x), y),
            FineRows::MatrixFree => sys.apply(comm, x, y),
        }
    }

    /// The cycle's product on the owned rows: A, or Â where the operator keeps one.
    fn cycle_product<C: Communicator>(
        &self,
        comm: &C,
        sys: &mut LocalSystem<D>,
        x: &[f64],
        y: &mut [f64],
    ) {
        match self {
            FineRows::Assembled(_, rows) => rows.product(x, sys.local_x(comm, x), y),
            FineRows::MatrixFree => sys.apply_for_preconditioner(comm, x, y),
        }
    }
}

/// Level 0 of this step's system on this rank: what a build and a reuse of a kept
/// hierarchy both compute from the current A (its owned rows, the one-process numbering of
/// the rows, the spectral bound of the smoother).
struct Level0<const D: usize> {
    fine: FineRows<D>,
    /// The cell of each owned row.
    owned_cells: Vec<[u32; D]>,
    /// (cell, fluid rows) of every rank, in the order of `hierarchy::aggregate`: entry k is
    /// the level-1 aggregate k of a build now.
    table: Vec<([u32; D], u64)>,
    /// The first one-process row of each entry of `table`.
    offset: Vec<u64>,
    /// The rank owning each entry of `table` (its cell's fluid rows).
    owner: Vec<u32>,
    n_global: usize,
    global_rows: Vec<u32>,
    spectrum: Spectrum,
}

impl<const D: usize> Level0<D> {
    /// Collective: one all-gather of the cells, the Lanczos steps' exchanges and sums.
    fn new<C: Communicator>(
        comm: &C,
        sys: &mut LocalSystem<D>,
        set: &LocalSet<D>,
        model: &Model<D>,
        params: &MultigridParams,
    ) -> Result<Self, String> {
        supported(params)?;
        let fine = if matrix_free_fine::<D>() {
            if let Err(why) = params.fine_matrix_free() {
                return Err(format!(
                    "the distributed multigrid's 3D fine level is matrix-free: {why}"
                ));
            }
            FineRows::MatrixFree
        } else {
            let a_owned = assembled_owned_rows(sys, set, model);
            let rows = Box::new(OwnedRows::new(&a_owned, &sys.owned_rows, sys.fluid.rows()));
            FineRows::Assembled(a_owned, rows)
        };
        let rank = comm.rank();
        let n_owned = sys.owned_rows.len();

        // The cells of the owned rows and the one-process numbering of rows and cells.
        let owned_cells: Vec<[u32; D]> = sys
            .owned_rows
            .iter()
            .map(|&r| cell_of_row(sys, r as usize))
            .collect();
        // (cell, fluid rows, rank) of this rank's cells: the owned rows of a cell are consecutive
        // (the local order is by cell).
        let mut mine: Vec<u64> = Vec::new();
        let mut k = 0;
        while k < n_owned {
            let c = owned_cells[k];
            let start = k;
            while k < n_owned && owned_cells[k] == c {
                k += 1;
            }
            mine.extend(c.iter().map(|&v| v as u64));
            mine.push((k - start) as u64);
            mine.push(rank as u64);
        }
        let all = all_gather_u64(comm, &mine);
        let mut owned_table: Vec<([u32; D], u64, u32)> = all
            .chunks_exact(D + 2)
            .map(|e| (std::array::from_fn(|k| e[k] as u32), e[D], e[D + 1] as u32))
            .collect();
        owned_table.sort_by_key(|e| order_key(&e.0));
        let owner: Vec<u32> = owned_table.iter().map(|e| e.2).collect();
        let table: Vec<([u32; D], u64)> = owned_table.iter().map(|e| (e.0, e.1)).collect();
        if let Some(w) = table.windows(2).find(|w| w[0].0 == w[1].0) {
            return Err(format!(
                "rank {rank}: cell {:?} has fluid rows on two ranks: the distributed \
                 multigrid needs each cell owned whole",
                w[0].0
            ));
        }
        let n_agg = table.len();
        let mut offset = Vec::with_capacity(n_agg);
        let mut n_global = 0u64;
        for e in &table {
            offset.push(n_global);
            n_global += e.1;
        }
        let n_global = n_global as usize;
        if n_global <= params.coarsest_size || n_agg >= n_global {
            return Err(format!(
                "the distributed multigrid needs more fluid rows ({n_global}) than \
                 multigrid.coarsest_size ({}) and fewer cells ({n_agg}) than rows: \
                 use the Jacobi-CG on this case",
                params.coarsest_size
            ));
        }
        let mut level = Self {
            fine,
            owned_cells,
            table,
            offset,
            owner,
            n_global,
            global_rows: Vec::with_capacity(n_owned),
            spectrum: Spectrum {
                inv_diag: Vec::new(),
                rho: 1.0,
            },
        };
        let mut k = 0;
        while k < n_owned {
            let c = level.owned_cells[k];
            let g = level
                .agg_of(&c)
                .expect("this rank's cells are in the table") as usize;
            let mut at = level.offset[g];
            while k < n_owned && level.owned_cells[k] == c {
                level.global_rows.push(at as u32);
                at += 1;
                k += 1;
            }
        }

        // Level 0's spectrum, on the ranks: the one-process Lanczos start, exact sums, the
        // diagonal and the product of the operator the cycle smooths with.
        let diag = match &level.fine {
            FineRows::Assembled(a_owned, _) => assembled_diagonal(a_owned, &sys.owned_rows, rank),
            FineRows::MatrixFree => Ok(sys.owned_cycle_diagonal()),
        };
        // A local error (a bug) is agreed on before the Lanczos steps' exchanges.
        let diag = agree_in_step(comm, diag, "the multigrid's fine diagonal")?;
        let inv_diag: Vec<f64> = diag
            .iter()
            .map(|&d| if d > 0.0 { 1.0 / d } else { 0.0 })
            .collect();
        let start: Vec<f64> = level
            .global_rows
            .iter()
            .flat_map(|&g| (0..D).map(move |c| lanczos_start(g as usize * D + c)))
            .collect();
        let fine = &level.fine;
        let rho = lanczos_max(
            n_global * D,
            &mut |x, y| fine.cycle_product(comm, sys, x, y),
            &inv_diag,
            start,
            &mut |x, y| global_dot(comm, x, y),
            params.spectral_iterations,
        );
        level.spectrum = Spectrum { inv_diag, rho };
        Ok(level)
    }
    /// The level-1 aggregate of a build now of the cell `c`.
    fn agg_of(&self, c: &[u32; D]) -> Option<u32> {
        self.table
            .binary_search_by_key(&order_key(c), |e| order_key(&e.0))
            .ok()
            .map(|i| i as u32)
    }
}

/// The scalar diagonal of the assembled owned rows `a_owned` (their local rows `owned_rows`).
fn assembled_diagonal<const D: usize>(
    a_owned: &BlockCsr<D>,
    owned_rows: &[u32],
    rank: i32,
) -> Result<Vec<f64>, String> {
    let mut diag = Vec::with_capacity(owned_rows.len() * D);
    for (k, &r) in owned_rows.iter().enumerate() {
        let kk = a_owned.row_ptr[k]..a_owned.row_ptr[k + 1];
        let at = a_owned.col[kk.clone()]
            .iter()
            .position(|&c| c == r)
            .ok_or_else(|| format!("rank {rank}: owned row {k} has no diagonal block"))?;
        let block = a_owned.val[kk.start + at];
        diag.extend((0..D).map(|c| block[c][c]));
    }
    Ok(diag)
}

/// The rows of P of the owned rows from the kept rows of a build (`rows`, by id).
fn kept_prolongator<const D: usize>(
    sys: &LocalSystem<D>,
    set: &LocalSet<D>,
    rows: &KeptRows<D>,
    n_agg: usize,
    rank: i32,
) -> Result<BlockCsr<D>, String> {
    let mut p = BlockCsr::<D> {
        n: sys.owned_rows.len(),
        ncols: n_agg,
        row_ptr: vec![0],
        col: Vec::new(),
        val: Vec::new(),
    };
    for &r in &sys.owned_rows {
        let id = set.particles.id[sys.fluid.particle[r as usize] as usize];
        // The caller agreed on a reuse only if every owned row has its kept row.
        let (col, val) = rows
            .row(id)
            .ok_or_else(|| format!("rank {rank}: no kept row of P for id {id}"))?;
        p.col.extend_from_slice(col);
        p.val.extend_from_slice(val);
        p.row_ptr.push(p.col.len());
    }
    Ok(p)
}

/// The assembled rows of A of the owned rows (columns the local rows): the one-process
/// rows (the same gather, over the same neighbours in the same order).
fn assembled_owned_rows<const D: usize>(
    sys: &LocalSystem<D>,
    set: &LocalSet<D>,
    model: &Model<D>,
) -> BlockCsr<D> {
    let state = State {
        model,
        particles: &set.particles,
        nbrs: &sys.nbrs,
        pairs: &sys.pairs,
    };
    let mut asm = Assembly::default();
    assemble(&state, &sys.fluid, &mut asm);
    let a = &asm.matrix;
    let mut a_owned = BlockCsr::<D> {
        n: sys.owned_rows.len(),
        ncols: a.n,
        row_ptr: vec![0],
        col: Vec::new(),
        val: Vec::new(),
    };
    for &r in &sys.owned_rows {
        let range = a.row_ptr[r as usize]..a.row_ptr[r as usize + 1];
        a_owned.col.extend_from_slice(&a.col[range.clone()]);
        a_owned.val.extend_from_slice(&a.val[range]);
        a_owned.row_ptr.push(a_owned.col.len());
    }
    a_owned
}

/// The cell of local row `r` of `sys`.
fn cell_of_row<const D: usize>(sys: &LocalSystem<D>, r: usize) -> [u32; D] {
    let l = sys.fluid.particle[r] as usize;
    let c = sys.grid.coords(sys.grid.cell_of[l] as usize);
    std::array::from_fn(|k| c[k] as u32)
}

impl<const D: usize> DistMultigrid<D> {
    /// Builds the hierarchy of this step's system (`sys` over `set`), collectively. Errors
    /// are the same on every rank (a coarse factor that is not positive definite is
    /// decided on rank 0 and broadcast).
    pub fn build<C: Communicator>(
        comm: &C,
        sys: &mut LocalSystem<D>,
        set: &LocalSet<D>,
        model: &Model<D>,
        params: &MultigridParams,
    ) -> Result<Self, String> {
        Self::build_with_rows(comm, sys, set, model, params, 0).map(|(mg, _)| mg)
    }

    /// [`Self::build`], also returning the owned rows of P as built (columns the global
    /// level-1 aggregates, rows in the owned order): what a kept hierarchy keeps.
    ///
    /// `step` is the time step's number, for the test hook (`MPH_TEST_FAIL_RANK_STEP` with
    /// the phase `multigrid`) only. The local errors of the build (bugs: a local row in a
    /// cell no rank owns, a missing row of P, not inputs) are agreed on before the build's
    /// next collective, so that the failing rank returns its error and the others an echo
    /// (`status::agree_in_step`) instead of waiting for it.
    fn build_with_rows<C: Communicator>(
        comm: &C,
        sys: &mut LocalSystem<D>,
        set: &LocalSet<D>,
        model: &Model<D>,
        params: &MultigridParams,
        step: usize,
    ) -> Result<(Self, BlockCsr<D>), String> {
        let level = Level0::new(comm, sys, set, model, params)?;
        let rank = comm.rank();
        let n_local = sys.fluid.rows();
        let n_agg = level.table.len();
        let agg_local: Result<Vec<u32>, String> = (0..n_local)
            .map(|r| {
                let c = cell_of_row(sys, r);
                level.agg_of(&c).ok_or_else(|| {
                    format!(
                        "rank {rank}: local row {r} lies in cell {c:?}, which no rank owns \
                         fluid rows of"
                    )
                })
            })
            .collect();
        let agg_local = agg_local
            .and_then(|a| test_failure_in(rank as usize, step, Some("multigrid")).map(|()| a));
        let agg_local = agree_in_step(comm, agg_local, "the multigrid's aggregates")?;
        let part = match &level.fine {
            FineRows::Assembled(a_owned, _) => assembled_coarse_part(
                comm,
                sys,
                a_owned,
                &agg_local,
                n_agg,
                &level.spectrum,
                params,
            ),
            FineRows::MatrixFree => Ok(streamed_coarse_part(sys, set, model, &agg_local, n_agg)),
        };
        // Before the gather of A₁'s parts on rank 0.
        let (p_owned, triplets, p_row_bytes) =
            agree_in_step(comm, part, "the multigrid's coarse part")?;
        let spectrum = &level.spectrum;
        let matrix_free = matches!(level.fine, FineRows::MatrixFree);
        let cells: Vec<[u32; D]> = level.table.iter().map(|e| e.0).collect();
        let (level2, level2_cells) = level2_aggregates(&cells);
        let root_rank = comm.process_at_rank(0);
        let mut root = None;
        let mut description = String::new();
        let mut status = 0i32;
        let mut traffic = CoarseTraffic {
            p_row_bytes: p_row_bytes as u64,
            ..CoarseTraffic::default()
        };
        let (mut level1, mut level1_rows) = (None, None);
        let root_levels = |from_level1, from_level2| RootLevels {
            from_level1,
            from_level2,
            cells: cells.clone(),
            params: params.clone(),
            level1: Gathered::new(&[], &[], 0),
            level2: None,
        };
        if matrix_free && has_level2(n_agg, level2_cells.len(), params) {
            // 3D with a level 2: level 1 on the ranks (`dist_level1`), each rank its rows of
            // A₁ and of P₁; rank 0 gets the parts of A₂ = P₁ᵀA₁P₁, never A₁.
            let rows = Level1Rows::new(comm, &triplets, &level.owner, &set.plan.neighbours);
            let rows = agree_in_step(comm, rows, "the multigrid's level-1 rows")?;
            drop(triplets);
            let shifted = shifted_params(params);
            let l1 = Level1::new(comm, rows, &level2, level2_cells.len(), &shifted)?;
            let part = l1.level2_part(comm, |c, n, s| {
                exchange_variable(c, n, s, (TAG_P1_COUNT, TAG_P1_ROWS))
            });
            // Before the gather of A₂'s parts on rank 0.
            let part = agree_in_step(comm, part, "the multigrid's part of A2")?;
            traffic.a2_bytes = (part.triplets.len() * 8) as u64;
            traffic.p1_row_bytes = part.p_row_bytes as u64;
            let (trip, _) = gather_to_root(comm, &part.triplets);
            drop(part);
            if rank == 0 {
                traffic.root_build_bytes = (trip.len() * 8) as u64;
                // The parts are upper triangles: A₂'s full rows from the sum's triangle.
                let a2 = expand_upper(&SymmetricBlockCsr::new(&sum_in_rank_order::<D>(
                    &trip,
                    level2_cells.len(),
                )));
                drop(trip);
                // Levels 2..L as one process coarsens level 2 (its cells shifted once more,
                // the parameters two levels).
                let cells3: Vec<[u32; D]> =
                    level2_cells.iter().map(|c| c.map(|v| v >> 1)).collect();
                match RootHierarchy::build(&a2, &cells3, &shifted_params(&shifted)) {
                    Ok(h) => {
                        description = format!(
                            "level 1: {n_agg} cells on the ranks; levels from 2 down (A2 \
                             summed from the ranks' parts):\n{}",
                            h.mg
                        );
                        root = Some(root_levels(None, Some((h, a2))));
                    }
                    Err(_) => status = 1,
                }
            }
            root_rank.broadcast_into(&mut status);
            if status != 0 {
                return Err(COARSE_NOT_DEFINITE.into());
            }
            let touched_f: Vec<f64> = l1.touched.iter().map(|&t| t as f64).collect();
            let (all, counts) = gather_to_root(comm, &touched_f);
            if let Some(root) = &mut root {
                root.level2 = Some(Gathered::new(&all, &counts, level2_cells.len()));
            }
            level1 = Some(l1);
        } else {
            // Rank 0: A₁ from the parts and the hierarchy below.
            let (trip, _) = gather_to_root(comm, &triplets);
            traffic.a1_bytes = (triplets.len() * 8) as u64;
            if rank == 0 {
                traffic.root_build_bytes = (trip.len() * 8) as u64;
                let a1 = sum_in_rank_order::<D>(&trip, n_agg);
                drop(trip);
                let shifted_cells: Vec<[u32; D]> =
                    cells.iter().map(|c| c.map(|v| v >> 1)).collect();
                match RootHierarchy::build(&a1, &shifted_cells, &shifted_params(params)) {
                    Ok(h) => {
                        description = h.mg.to_string();
                        root = Some(root_levels(Some(h), None));
                    }
                    Err(_) => status = 1,
                }
            }
            root_rank.broadcast_into(&mut status);
            if status != 0 {
                return Err(COARSE_NOT_DEFINITE.into());
            }
            // 3D: the rows of A₁ of this rank's cells stay here too (A₁ is the coarsest).
            if matrix_free {
                let rows = Level1Rows::new(comm, &triplets, &level.owner, &set.plan.neighbours);
                level1_rows = Some(agree_in_step(comm, rows, "the multigrid's level-1 rows")?);
            }
        }
        let smoother = Smoother::from_spectrum(params, spectrum);
        let mut mg = Self {
            fine: FineRows::default(),
            smoother,
            rho: spectrum.rho,
            p: BlockCsr::default(),
            pt: BlockCsr::default(),
            touched: Vec::new(),
            global_rows: Vec::new(),
            owned_cells: Vec::new(),
            global_size: (level.n_global, n_agg),
            root,
            level1,
            level1_active: false,
            level1_gathered: false,
            level1_pos: Vec::new(),
            level1_owner: level.owner.clone(),
            foreign: ForeignCells::default(),
            r1: Vec::new(),
            x1: Vec::new(),
            level1_rows,
            description,
            traffic,
            work: SmootherWork::default(),
            res: Vec::new(),
            rc: Vec::new(),
            xc: Vec::new(),
        };
        mg.take_level0(level);
        mg.set_prolongator(comm, p_owned.clone())?;
        Ok((mg, p_owned))
    }

    /// Reuses this hierarchy for the current step's system (`sys` over `set`): level 0
    /// anew from the current A (its owned rows, the numbering, the smoother's Lanczos bound,
    /// as a build computes them), P the kept rows of the build (`rows`, found by the owned
    /// particles' ids), levels 1..L on rank 0 as built. What one process's
    /// `Multigrid::refresh_fine_level_at` does. Collective.
    fn refresh<C: Communicator>(
        &mut self,
        comm: &C,
        sys: &mut LocalSystem<D>,
        set: &LocalSet<D>,
        model: &Model<D>,
        params: &MultigridParams,
        rows: &KeptRows<D>,
    ) -> Result<(), String> {
        let level = Level0::new(comm, sys, set, model, params)?;
        let n_agg = self.global_size.1;
        let p = kept_prolongator(sys, set, rows, n_agg, comm.rank());
        // Before the gather of the touched aggregates (`set_prolongator`).
        let p = agree_in_step(comm, p, "the kept multigrid's rows of P")?;
        self.smoother = Smoother::from_spectrum(params, &level.spectrum);
        self.rho = level.spectrum.rho;
        self.global_size = (level.n_global, n_agg);
        self.traffic = CoarseTraffic::default();
        self.take_level0(level);
        self.set_prolongator(comm, p)
    }

    /// Level 0's parts the cycle keeps.
    fn take_level0(&mut self, level: Level0<D>) {
        self.fine = level.fine;
        // The full rows were the build's; the products use the split rows.
        if let FineRows::Assembled(a_owned, _) = &mut self.fine {
            *a_owned = BlockCsr::default();
        }
        self.global_rows = level.global_rows;
        self.owned_cells = level.owned_cells;
    }

    /// P of the owned rows (`p`, columns the global level-1 aggregates) in the numbering of
    /// the aggregates it touches, its transpose, and on rank 0 where each rank's values go
    /// in r₁: every rank's touched aggregates gathered. Collective; called whenever the
    /// owned rows change (every step: particles migrate). Fails only as
    /// [`Self::activate_level1`] does.
    fn set_prolongator<C: Communicator>(
        &mut self,
        comm: &C,
        mut p: BlockCsr<D>,
    ) -> Result<(), String> {
        let mut touched: Vec<u32> = p.col.clone();
        touched.sort_unstable();
        touched.dedup();
        for c in &mut p.col {
            *c = touched.binary_search(c).expect("a column of P is touched") as u32;
        }
        p.ncols = touched.len();
        self.pt = transpose(&p);
        self.p = p;
        let touched_f: Vec<f64> = touched.iter().map(|&t| t as f64).collect();
        let (touched_all, counts_agg) = gather_to_root(comm, &touched_f);
        self.traffic.values_per_cycle = (touched.len() * D) as u64;
        self.touched = touched;
        let n_agg = self.global_size.1;
        if let Some(root) = &mut self.root {
            root.level1 = Gathered::new(&touched_all, &counts_agg, n_agg);
            self.traffic.root_values_per_cycle = root.level1.total() as u64;
        }
        self.activate_level1(comm)
    }

    /// Whether this solve's cycle runs level 1 on the ranks: whenever there is a level 2.
    /// The level-1 rows stay with the build's cell owners; a kept hierarchy's rows of P₀
    /// that migrated to another rank reach cells that rank does not own, whose partial
    /// residuals then go to their owners ([`ForeignCells`], set up here, collectively).
    /// Should a cell have no owner holding its row (not expected), level 1 goes to rank 0
    /// as without a level 2, on every rank alike: rank 0 then gathers A₁ and builds levels
    /// 1..L ([`Self::gather_level1`]; its failure is the build's `COARSE_NOT_DEFINITE`).
    fn activate_level1<C: Communicator>(&mut self, comm: &C) -> Result<(), String> {
        self.level1_active = false;
        let Some(l1) = &self.level1 else {
            return Ok(());
        };
        match ForeignCells::new(comm, &self.touched, &l1.rows.owned, &self.level1_owner) {
            Some((pos, foreign)) => {
                self.level1_active = true;
                self.level1_pos = pos;
                self.traffic.values_per_cycle = (l1.touched.len() * D) as u64;
                self.traffic.foreign_values_per_cycle = (foreign.sent_cells() * D) as u64;
                self.foreign = foreign;
                if let Some(level2) = self.root.as_ref().and_then(|r| r.level2.as_ref()) {
                    self.traffic.root_values_per_cycle = level2.total() as u64;
                }
                Ok(())
            }
            None => self.gather_level1(comm),
        }
    }

    /// With level 1 on the ranks, levels 1..L on rank 0 from A₁ gathered there (the ranks'
    /// rows of A₁, summed in rank order as a build without a level 2 sums them), once: for
    /// cycles with level 1 on rank 0 (the check's comparison, and a kept hierarchy whose
    /// cells lost their owners). Collective; the same outcome on every rank.
    fn gather_level1<C: Communicator>(&mut self, comm: &C) -> Result<(), String> {
        let Some(l1) = &self.level1 else {
            return Ok(());
        };
        // Every rank holds the same state: rank 0's hierarchy exists on all or on none.
        if self.level1_gathered {
            return Ok(());
        }
        let triplets = l1.rows.triplets();
        self.traffic.a1_bytes += (triplets.len() * 8) as u64;
        let (trip, _) = gather_to_root(comm, &triplets);
        let mut status = 0i32;
        if let Some(root) = &mut self.root {
            let a1 = sum_in_rank_order::<D>(&trip, self.global_size.1);
            let cells: Vec<[u32; D]> = root.cells.iter().map(|c| c.map(|v| v >> 1)).collect();
            match RootHierarchy::build(&a1, &cells, &shifted_params(&root.params)) {
                Ok(h) => root.from_level1 = Some(h),
                Err(_) => status = 1,
            }
        }
        comm.process_at_rank(0).broadcast_into(&mut status);
        if status != 0 {
            return Err(COARSE_NOT_DEFINITE.into());
        }
        self.level1_gathered = true;
        Ok(())
    }

    /// On rank 0 with level 1 on the ranks: A₂ as summed from the ranks' parts (the check
    /// compares it with one process's).
    pub fn level2_operator(&self) -> Option<&BlockCsr<D>> {
        self.root
            .as_ref()
            .and_then(|r| r.from_level2.as_ref())
            .map(|(_, a2)| a2)
    }

    /// y = A x on the owned rows (one exchange of x's ghost rows, then the owned rows): the
    /// product of the CG around the cycle (the cycle's own is Â's where the fine operator
    /// keeps one).
    pub fn product<C: Communicator>(
        &self,
        comm: &C,
        sys: &mut LocalSystem<D>,
        x: &[f64],
        y: &mut [f64],
    ) {
        self.fine.product(comm, sys, x, y);
    }

    /// z = B r, one V-cycle (collective: every rank calls it together).
    pub fn apply<C: Communicator>(
        &mut self,
        comm: &C,
        sys: &mut LocalSystem<D>,
        r: &[f64],
        z: &mut [f64],
    ) {
        let n = r.len();
        let Self {
            fine,
            smoother,
            p,
            pt,
            root,
            level1,
            level1_active,
            level1_pos,
            foreign,
            r1,
            x1,
            work,
            res,
            rc,
            xc,
            traffic,
            ..
        } = self;
        let mut product = |x: &[f64], y: &mut [f64]| fine.cycle_product(comm, sys, x, y);
        z.fill(0.0);
        smoother.apply_with(&mut product, r, z, true, work);
        res.resize(n, 0.0);
        product(&*z, &mut res[..]);
        ops::residual_from_product(r, &mut res[..]);
        // One spare element: the buffers handed to MPI are never empty.
        let m = pt.n * D;
        rc.resize(m + 1, 0.0);
        xc.resize(m + 1, 0.0);
        pt.spmv(&res[..], &mut rc[..m]);
        match level1.as_mut().filter(|_| *level1_active) {
            // Level 1 here, levels 2..L on rank 0.
            Some(l1) => {
                let n1 = l1.rows.size();
                r1.clear();
                r1.resize(n1, 0.0);
                x1.resize(n1, 0.0);
                for (k, &at) in level1_pos.iter().enumerate() {
                    if at != u32::MAX {
                        let at = at as usize;
                        r1[at * D..at * D + D].copy_from_slice(&rc[k * D..k * D + D]);
                    }
                }
                foreign.add_partials::<C, D>(comm, &rc[..m], &mut r1[..]);
                let mut coarse = |r2: &[f64], x2: &mut [f64]| match root.as_mut() {
                    Some(RootLevels {
                        from_level2,
                        level2,
                        ..
                    }) => {
                        let (h, _) = from_level2.as_mut().expect("rank 0 holds levels 2..L");
                        level2
                            .as_mut()
                            .expect("rank 0 holds level 2's pattern")
                            .root_exchange(comm, r2, x2, |b, x| h.apply(b, x))
                    }
                    None => leaf_exchange(comm, r2, x2),
                };
                l1.cycle(comm, &r1[..], &mut x1[..], &mut coarse);
                for (k, &at) in level1_pos.iter().enumerate() {
                    if at != u32::MAX {
                        let at = at as usize;
                        xc[k * D..k * D + D].copy_from_slice(&x1[at * D..at * D + D]);
                    }
                }
                foreign.return_corrections::<C, D>(comm, &x1[..], &mut xc[..m]);
            }
            // Levels 1..L on rank 0.
            None => match root.as_mut() {
                Some(RootLevels {
                    from_level1,
                    level1: gathered,
                    ..
                }) => {
                    let h = from_level1.as_mut().expect("rank 0 holds levels 1..L");
                    gathered.root_exchange(comm, &rc[..m], &mut xc[..m], |b, x| h.apply(b, x))
                }
                None => leaf_exchange(comm, &rc[..m], &mut xc[..m]),
            },
        }
        // z += P e₁, then the post-smoothing.
        p.spmv(&xc[..m], &mut res[..]);
        ops::axpy(1.0, &res[..], z);
        smoother.apply_with(&mut product, r, z, false, work);
        traffic.cycles += 1;
    }

    /// The level-1 aggregates this rank exchanges with rank 0 per cycle without level 1 on
    /// the ranks.
    pub fn touched(&self) -> usize {
        self.touched.len()
    }

    /// Level 1 on the ranks (3D with a level 2) and the level-1 owner of every cell: what
    /// level 2 on the ranks is formed from (`super::dist_level2`, the check).
    pub fn level1(&self) -> Option<(&Level1<D>, &[u32])> {
        self.level1.as_ref().map(|l| (l, &self.level1_owner[..]))
    }

    /// Whether this solve's cycle runs level 1 on the ranks (3D with a level 2).
    pub fn level1_on_ranks(&self) -> bool {
        self.level1_active
    }

    /// The rows of A₁ of this rank's cells (3D): their one-process cell indices.
    pub fn level1_cells(&self) -> Option<&[u32]> {
        match (&self.level1, &self.level1_rows) {
            (Some(l1), _) => Some(&l1.rows.owned),
            (None, Some(rows)) => Some(&rows.owned),
            (None, None) => None,
        }
    }

    /// y₁ = A₁ x₁ on this rank's cells (3D; x₁ on the cells of [`Self::level1_cells`]).
    /// Collective.
    pub fn level1_product<C: Communicator>(&mut self, comm: &C, x: &[f64], y: &mut [f64]) {
        match (&mut self.level1, &mut self.level1_rows) {
            (Some(l1), _) => l1.rows.product(comm, x, y),
            (None, Some(rows)) => rows.product(comm, x, y),
            (None, None) => panic!("no level-1 rows on the ranks (2D)"),
        }
    }

    /// The level-1 smoother's bound ρ(D₁⁻¹A₁) estimated on the ranks (level 1 on the ranks).
    pub fn level1_rho(&self) -> Option<f64> {
        self.level1.as_ref().map(|l| l.rho)
    }

    /// Runs the following cycles with level 1 on the ranks (`on`, where it can: see
    /// [`Self::level1_on_ranks`]) or on rank 0 with levels 2..L (the path without a level
    /// 2, rank 0's one-process cycle from level 1 down, from A₁ gathered on rank 0 the
    /// first time): the check compares the two. Collective; fails as the build's coarse
    /// factor fails.
    pub fn run_level1_on_ranks<C: Communicator>(
        &mut self,
        comm: &C,
        on: bool,
    ) -> Result<(), String> {
        if on {
            self.activate_level1(comm)
        } else {
            self.gather_level1(comm)?;
            self.level1_active = false;
            self.traffic.values_per_cycle = (self.touched.len() * D) as u64;
            if let Some(root) = &self.root {
                self.traffic.root_values_per_cycle = root.level1.total() as u64;
            }
            Ok(())
        }
    }
}

/// The assembled (2D) level 0's prolongator and part of A₁: P = (I − ω D⁻¹A) P₀ on the owned
/// rows (or P₀ if the first transfer is unsmoothed), the ghosts' rows of P from their owners
/// (one exchange), and this rank's part Σ_{i owned} P_iᵀ (A P)_i of A₁ = Pᵀ A P as
/// (row, column, block) triplets of the global aggregates. Returns P, the triplets and the
/// bytes of P's rows this rank sent.
#[allow(clippy::too_many_arguments)]
fn assembled_coarse_part<C: Communicator, const D: usize>(
    comm: &C,
    sys: &LocalSystem<D>,
    a_owned: &BlockCsr<D>,
    agg_local: &[u32],
    n_agg: usize,
    spectrum: &Spectrum,
    params: &MultigridParams,
) -> Result<(BlockCsr<D>, Vec<f64>, usize), String> {
    let rank = comm.rank();
    let n_local = agg_local.len();
    let n_owned = sys.owned_rows.len();
    // P on the owned rows, in a numbering of the local rows with the owned rows first
    // (so that row k of A's owned rows and of P₀ is the same particle); the entries of
    // each row keep their order, so the sums of A P₀ run as on one process.
    let mut owned_index = vec![u32::MAX; n_local];
    for (k, &r) in sys.owned_rows.iter().enumerate() {
        owned_index[r as usize] = k as u32;
    }
    let mut renumber = owned_index.clone();
    let mut ghost_rows: Vec<u32> = Vec::new();
    for r in 0..n_local {
        if renumber[r] == u32::MAX {
            renumber[r] = (n_owned + ghost_rows.len()) as u32;
            ghost_rows.push(r as u32);
        }
    }
    let mut a_ren = a_owned.clone();
    for c in &mut a_ren.col {
        *c = renumber[*c as usize];
    }
    let eye: Block<D> =
        std::array::from_fn(|r| std::array::from_fn(|c| if r == c { 1.0 } else { 0.0 }));
    let mut p0 = BlockCsr::<D> {
        n: n_local,
        ncols: n_agg,
        row_ptr: (0..=n_local).collect(),
        col: vec![0; n_local],
        val: vec![eye; n_local],
    };
    for (r, &g) in agg_local.iter().enumerate() {
        p0.col[renumber[r] as usize] = g;
    }
    let p_owned = if params.smooths_transfer(0) {
        smooth_prolongator(&a_ren, &p0, spectrum)
    } else {
        BlockCsr {
            n: n_owned,
            ncols: n_agg,
            row_ptr: (0..=n_owned).collect(),
            col: p0.col[..n_owned].to_vec(),
            val: vec![eye; n_owned],
        }
    };

    // P's ghost rows from their owners: per row its length, then (column, block) pairs.
    let (neighbours, send_rows, recv_rows) = sys.row_exchange();
    let sends: Vec<Vec<f64>> = send_rows
        .iter()
        .map(|rows| {
            pack_rows(
                &p_owned,
                rows.iter().map(|&r| owned_index[r as usize] as usize),
            )
        })
        .collect();
    let p_row_bytes: usize = sends.iter().map(|s| s.len() * 8).sum();
    let received = exchange_variable(comm, neighbours, &sends, (TAG_P_COUNT, TAG_P_ROWS));
    let mut ghost_p: Vec<Option<Vec<(u32, Block<D>)>>> = vec![None; ghost_rows.len()];
    for (buf, rows) in received.iter().zip(recv_rows) {
        let mut at = 0;
        for &r in rows {
            let row = read_row::<D>(buf, &mut at).ok_or("a message of P's rows ended early")?;
            let g = renumber[r as usize] as usize - n_owned;
            ghost_p[g] = Some(row);
        }
    }
    let mut p_local = p_owned.clone();
    p_local.n = n_local;
    for (g, row) in ghost_p.into_iter().enumerate() {
        let row = row.ok_or_else(|| {
            format!(
                "rank {rank}: ghost row {} got no row of P from its owner",
                ghost_rows[g]
            )
        })?;
        for (c, b) in row {
            p_local.col.push(c);
            p_local.val.push(b);
        }
        p_local.row_ptr.push(p_local.col.len());
    }

    // This rank's part of A₁ = Pᵀ A P: Σ over the owned rows of P_iᵀ (A P)_i.
    let ap = multiply(&a_ren, &p_local);
    let part = multiply(&transpose(&p_owned), &ap);
    let mut triplets: Vec<f64> = Vec::new();
    for c1 in 0..part.n {
        for e in part.row_ptr[c1]..part.row_ptr[c1 + 1] {
            triplets.push(c1 as f64);
            triplets.push(part.col[e] as f64);
            triplets.extend(part.val[e].iter().flatten());
        }
    }
    Ok((p_owned, triplets, p_row_bytes))
}

/// The matrix-free (3D) level 0's prolongator and part of A₁, as one process's
/// `Multigrid::build_matrix_free` forms them: P₀ piecewise constant over the cells
/// (unsmoothed), and A₁ = P₀ᵀ A P₀ streamed from the rows of A (`stream_system`), each
/// rank the coarse rows of its own cells. A cell is owned whole by one rank, so coarse row
/// I is summed by its owner alone, from the same fine rows in the same (one-process) order,
/// each row's blocks in the same column order: the one-process bits, with no sum across
/// ranks. The rows are streamed in a local numbering of the aggregates the local rows
/// touch, the owned cells' rows only (a ghost cell's row would be incomplete: its fine rows
/// are not filled at all), and sent as triplets of
/// the global aggregates. Returns P, the triplets and 0 (no rows of P are exchanged).
fn streamed_coarse_part<const D: usize>(
    sys: &LocalSystem<D>,
    set: &LocalSet<D>,
    model: &Model<D>,
    agg_local: &[u32],
    n_agg: usize,
) -> (BlockCsr<D>, Vec<f64>, usize) {
    let n_owned = sys.owned_rows.len();
    // The local numbering: the touched global aggregates, increasing.
    let mut global_of: Vec<u32> = agg_local.to_vec();
    global_of.sort_unstable();
    global_of.dedup();
    let local_agg: Vec<u32> = agg_local
        .iter()
        .map(|g| global_of.binary_search(g).expect("a touched aggregate") as u32)
        .collect();
    let state = State {
        model,
        particles: &set.particles,
        nbrs: &sys.nbrs,
        pairs: &sys.pairs,
    };
    // The owned rows' aggregates (consecutive: the local order is by cell): the coarse
    // rows streamed; the ghost cells' rows would be incomplete.
    let mut owned_agg: Vec<u32> = sys
        .owned_rows
        .iter()
        .map(|&r| local_agg[r as usize])
        .collect();
    owned_agg.dedup();
    let mut wanted = vec![false; global_of.len()];
    for &la in &owned_agg {
        wanted[la as usize] = true;
    }
    let a1_local = stream_coarse_rows(
        &state,
        &sys.fluid,
        Some((&local_agg, global_of.len())),
        Some(&wanted),
        &mut Assembly::default(),
    );
    let mut triplets: Vec<f64> = Vec::new();
    let mut row: Vec<(u32, Block<D>)> = Vec::new();
    for &la in &owned_agg {
        let la = la as usize;
        row.clear();
        for e in a1_local.row_ptr[la]..a1_local.row_ptr[la + 1] {
            row.push((global_of[a1_local.col[e] as usize], a1_local.val[e]));
        }
        // The one-process row's column order (global aggregates increasing).
        row.sort_unstable_by_key(|e| e.0);
        for (c, b) in &row {
            triplets.push(global_of[la] as f64);
            triplets.push(*c as f64);
            triplets.extend(b.iter().flatten());
        }
    }
    let eye: Block<D> =
        std::array::from_fn(|r| std::array::from_fn(|c| if r == c { 1.0 } else { 0.0 }));
    let p_owned = BlockCsr {
        n: n_owned,
        ncols: n_agg,
        row_ptr: (0..=n_owned).collect(),
        col: sys
            .owned_rows
            .iter()
            .map(|&r| agg_local[r as usize])
            .collect(),
        val: vec![eye; n_owned],
    };
    (p_owned, triplets, 0)
}

/// One distributed multigrid solve.
#[derive(Debug, Clone, Copy, Default)]
pub struct MgSolve {
    pub iterations: usize,
    pub rel_residual: f64,
    /// The multigrid CG lost definiteness (or its coarse factor failed) and the step was
    /// solved with the exact Jacobi-CG instead, as one process falls back.
    pub fallback: bool,
    /// The hierarchy was built for this solve (false: a kept one was reused).
    pub built: bool,
    pub setup_seconds: f64,
    pub solve_seconds: f64,
    pub traffic: CoarseTraffic,
    /// Global rows of level 0 and 1.
    pub global_size: (usize, usize),
    /// The CG stopped at `max_iterations` (x holds its last iterate, `rel_residual` the
    /// recursive residual): an error unless the caller accepts it.
    pub not_converged: bool,
}

/// A distributed hierarchy kept between steps for `multigrid.rebuild_interval` solves, as
/// one process keeps its own (`solver::KeptHierarchy`): on every rank the build's rows of P
/// of its owned particles, by id ([`KeptRows`], moved along with the particles by
/// [`Self::follow_migration`]), and on rank 0 the coarse levels built from A₁. Every rank
/// holds the same decision state (`mg` present or not, `uses`), changed only by collective
/// outcomes, so the ranks always take the same branch.
#[derive(Default)]
pub struct KeptHierarchy<const D: usize> {
    mg: Option<DistMultigrid<D>>,
    rows: KeptRows<D>,
    /// Fluid rows over all ranks at the build.
    built_rows: u64,
    /// Solves that used it, the building one included.
    uses: usize,
}

impl<const D: usize> KeptHierarchy<D> {
    /// Drops the kept hierarchy: the next solve builds one (after a checkpoint, as one
    /// process's `LinearSolver::forget_hierarchy`, so that a restart from it and the
    /// uninterrupted run build at the same step).
    pub fn forget(&mut self) {
        *self = Self::default();
    }

    /// Sends the kept rows of the particles that leave this rank (`dest[i]` the new rank
    /// of the particle `ids[i]`) along with them; nothing when no hierarchy is kept.
    /// Collective (every rank holds the same state, so all call the all-to-alls or none).
    /// Returns the bytes sent.
    pub fn follow_migration<C: Communicator>(
        &mut self,
        comm: &C,
        ids: &[u32],
        dest: &[usize],
    ) -> u64 {
        if self.mg.is_some() {
            self.rows.migrate(comm, ids, dest)
        } else {
            0
        }
    }

    /// Whether this solve may reuse the kept hierarchy, the same answer on every rank: one
    /// was kept, it has served fewer than `rebuild_interval` solves, and the fluid rows are
    /// the same particles as at the build (`map_rows` on one process): every owned row's id
    /// has its kept row here, and the rows over all ranks are as many as at the build (the
    /// kept rows are the build's, one per id, so the sets are then equal). One all-reduce.
    fn reusable<C: Communicator>(
        &self,
        comm: &C,
        sys: &LocalSystem<D>,
        set: &LocalSet<D>,
        params: &MultigridParams,
    ) -> bool {
        if self.mg.is_none() || self.uses >= params.rebuild_interval {
            return false;
        }
        let missing = sys
            .owned_rows
            .iter()
            .filter(|&&r| {
                let id = set.particles.id[sys.fluid.particle[r as usize] as usize];
                self.rows.row(id).is_none()
            })
            .count();
        let mine = [missing as u64, sys.owned_rows.len() as u64];
        let mut all = [0u64; 2];
        comm.all_reduce_into(&mine[..], &mut all[..], SystemOperation::sum());
        all[0] == 0 && all[1] == self.built_rows
    }

    /// Builds a hierarchy for this step and keeps it if `rebuild_interval` > 1.
    fn build<C: Communicator>(
        &mut self,
        comm: &C,
        sys: &mut LocalSystem<D>,
        set: &LocalSet<D>,
        model: &Model<D>,
        params: &MultigridParams,
        step: usize,
    ) -> Result<(), String> {
        self.forget();
        let (mg, p) = DistMultigrid::build_with_rows(comm, sys, set, model, params, step)?;
        if params.rebuild_interval > 1 {
            let ids: Vec<u32> = sys
                .owned_rows
                .iter()
                .map(|&r| set.particles.id[sys.fluid.particle[r as usize] as usize])
                .collect();
            self.rows = KeptRows::new(&ids, &p);
        }
        self.built_rows = mg.global_size.0 as u64;
        self.mg = Some(mg);
        self.uses = 1;
        Ok(())
    }
}

/// Solves this step's system (`sys` over `set`, right-hand side `b` of the owned rows) with
/// CG preconditioned by the distributed multigrid, every inner product an exact global sum,
/// from the x given. The hierarchy is `kept`'s when one process would reuse it (see
/// [`KeptHierarchy`]) and built otherwise. As one process: a kept hierarchy that loses
/// definiteness is built afresh and the solve retried, and a build whose coarse factor is
/// not positive definite, or a CG that loses definiteness, falls back to the exact
/// Jacobi-CG and leaves nothing kept. Any other error of the build (refused parameters, or
/// a bug found on one rank and agreed on by all) is returned: the step fails on every rank
/// alike. `step` is the step's number, for the test hook only.
#[allow(clippy::too_many_arguments)]
pub fn solve<C: Communicator, const D: usize>(
    comm: &C,
    sys: &mut LocalSystem<D>,
    set: &LocalSet<D>,
    model: &Model<D>,
    params: &CgParams,
    mg_params: &MultigridParams,
    b: &[f64],
    x: &mut [f64],
    kept: &mut KeptHierarchy<D>,
    step: usize,
) -> Result<MgSolve, String> {
    let t0 = Instant::now();
    let x0 = x.to_vec();
    let mut out = MgSolve::default();
    let prepared = if kept.reusable(comm, sys, set, mg_params) {
        let KeptHierarchy { mg, rows, uses, .. } = &mut *kept;
        let mg = mg.as_mut().expect("reusable: kept");
        *uses += 1;
        mg.refresh(comm, sys, set, model, mg_params, rows)
    } else {
        out.built = true;
        kept.build(comm, sys, set, model, mg_params, step)
    };
    out.setup_seconds = t0.elapsed().as_secs_f64();
    let t1 = Instant::now();
    let mut reduction = GlobalReduction::new(comm);
    let mut result = match prepared {
        Ok(()) => pcg(comm, sys, kept, b, x, params, &mut reduction, &mut out),
        Err(e) if e == COARSE_NOT_DEFINITE => {
            kept.forget();
            Err(CgError::NotPositiveDefinite { iterations: 0 })
        }
        // Refused parameters (input errors of the run) and the build's agreed local errors.
        Err(e) => return Err(e),
    };
    if matches!(result, Err(CgError::NotPositiveDefinite { .. })) && !out.built {
        // A kept hierarchy may have aged past use: retry with a fresh one first.
        x.copy_from_slice(&x0);
        out.built = true;
        let t = Instant::now();
        let built = kept.build(comm, sys, set, model, mg_params, step);
        out.setup_seconds += t.elapsed().as_secs_f64();
        result = match built {
            Ok(()) => pcg(comm, sys, kept, b, x, params, &mut reduction, &mut out),
            Err(e) if e == COARSE_NOT_DEFINITE => {
                Err(CgError::NotPositiveDefinite { iterations: 0 })
            }
            Err(e) => return Err(e),
        };
    }
    let info = match result {
        Err(CgError::NotPositiveDefinite { .. }) => {
            out.fallback = true;
            kept.forget();
            x.copy_from_slice(&x0);
            let inv = inverse_diagonal(&sys.owned_block_diagonal());
            exact_jacobi_cg(
                &mut |v, w| sys.apply(comm, v, w),
                &inv,
                b,
                x,
                params,
                &mut reduction,
            )
        }
        // The last iterate is in x: the caller decides whether to go on with it
        // (`on_solver_failure`), so a solve out of iterations is reported, not an error.
        Err(CgError::NotConverged {
            iterations,
            rel_residual,
        }) => {
            out.not_converged = true;
            Ok(crate::linalg::CgInfo {
                iterations,
                rel_residual,
            })
        }
        other => other,
    }
    .map_err(|e| format!("distributed multigrid CG: {e}"))?;
    if mg_params.rebuild_interval <= 1 {
        // Nothing is reused: do not hold the hierarchy (nor move rows) between steps.
        kept.forget();
    }
    out.iterations = info.iterations;
    out.rel_residual = info.rel_residual;
    out.solve_seconds = t1.elapsed().as_secs_f64();
    Ok(out)
}

/// CG preconditioned by `kept`'s hierarchy (prepared for this system), its traffic in `out`.
#[allow(clippy::too_many_arguments)]
fn pcg<C: Communicator, const D: usize>(
    comm: &C,
    sys: &mut LocalSystem<D>,
    kept: &mut KeptHierarchy<D>,
    b: &[f64],
    x: &mut [f64],
    params: &CgParams,
    reduction: &mut GlobalReduction<'_, C>,
    out: &mut MgSolve,
) -> Result<crate::linalg::CgInfo, CgError> {
    let mg = kept.mg.as_mut().expect("a prepared hierarchy");
    mg.traffic.cycles = 0;
    out.global_size = mg.global_size;
    let cell = RefCell::new((&mut *mg, &mut *sys));
    let r = exact_pcg(
        &mut |v, w| {
            let mut g = cell.borrow_mut();
            let (mg, sys) = &mut *g;
            mg.product(comm, sys, v, w);
        },
        &mut |r, z| {
            let mut g = cell.borrow_mut();
            let (mg, sys) = &mut *g;
            mg.apply(comm, sys, r, z);
        },
        b,
        x,
        params,
        reduction,
    );
    out.traffic = cell.borrow().0.traffic;
    r
}
