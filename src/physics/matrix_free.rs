//! The system matrix A = (ρ/Δt) I + K_μ + C Λ Cᵀ of docs/method.md §5.5 applied without
//! assembling it: y = A x from the pair data of the step.
//!
//! In 3D a row of the assembled A holds ~180 3×3 blocks in the interior (~13 KB per fluid
//! particle, plus ~7 KB for the upper triangle the solve multiplies with), and the products
//! of the solve are memory-bound. A is built from far less: K_μ is one scalar a_ij per pair
//! within h_v along e_ij (blocks a e eᵀ), and C Λ Cᵀ is C (pairs within h_p, ~26 per particle
//! in 3D) times a
//! diagonal times Cᵀ. This operator stores those and applies A in two gather passes:
//!
//!   1. t_m = λ_m (Cᵀ x)_m = λ_m (C[m,m]·x_m − Σ_{fluid j within h_p of m} C[m,j]·x_j) for
//!      every *node* m: the fluid rows, then every wall particle within h_p of a fluid one
//!      (x_m counts as zero there: prescribed velocities are in b, not in A);
//!   2. y_i = B_i x_i − Σ_{fluid j within h_v} g_ij dx_ij (dx_ij·x_j) + C[i,i] t_i
//!      + Σ_{nodes m within h_p of i} C[i,m] t_m for every fluid row i,
//!
//! with B_i = (ρ_i/Δt) I + Σ_{all j within h_v} a_ij e_ij e_ijᵀ (walls fold into it: their
//! velocity is zero in A x) and g_ij = a_ij / r_ij², so that g dx dxᵀ = a e eᵀ with
//! dx_ij = x_j − x_i formed from a row-ordered copy of the positions (minimum image on
//! periodic axes, as `neighbor::Domain::separation` forms it). Each output entry (t_m, y_i)
//! is one sequential sum written by one task: no scatter, no atomics, and the same bits for
//! any number of threads.
//!
//! Layout and bytes (3D; 2D in brackets), chosen for what each pass streams:
//! - K_μ: per entry a u32 fluid row and an f64 g_ij, in two arrays: **12 B per h_v entry**
//!   (178 fluid neighbours in the interior in 3D: 2.1 KB per row, against 13 KB of 3×3
//!   blocks). Storing e_ij or dx instead of re-forming dx from positions would cost 24 B more
//!   per entry; the positions (24 B per row) are gathered like x_j, from cache (rows are in
//!   bucket order, so a row's neighbours are a few runs of consecutive rows).
//! - C: per h_p entry a u32 node and the vector C[i,m] = e_im |w'(r_im, h_p)|: **28 B [20 B]
//!   per h_p entry**, stored once and read by both passes (a fluid row's list serves pass 1
//!   for that node and pass 2 for that row; a wall node keeps its own list of fluid
//!   neighbours for pass 1, since a gather for m must read m's list). Forming C from dx would
//!   save 16 B per entry but needs the wall positions and a kernel per pass; the 26 h_p
//!   entries are ~27% of the bytes, the 178 h_v entries most of the rest.
//! - per fluid row: B_i (a full D×D block, 72 B [32 B], so the diagonal product is one small
//!   matrix-vector product), C[i,i] (24 B [16 B]) and the position; per node: λ_m (8 B).
//!
//! Measured (`cargo bench --bench fine_operator`, 3D dam break at l = 1e-3, 145.5 K_μ and
//! 24.7 C entries per row with the free surface): 2.6 KB streamed per fluid row and product,
//! against 11.1 KB for the assembled A and 5.6 KB for its upper triangle.
//!
//! The lists keep the neighbour lists' order, so [`PairOperator::block_diagonal`] adds the
//! diagonal contributions in the assembly's order and gives its bits exactly.
//!
//! With `[multigrid] precision = "f32"` ([`PairOperator::set_cycle_precision`]) the operator
//! also keeps its values (not its indices) rounded once to f32, ~0.9 kB more per 3D row, and
//! [`LinearOperator::apply_for_preconditioner`] multiplies with the operator Â they define
//! (1.6 kB streamed per row instead of 2.6): the multigrid cycle smooths with Â, CG multiplies
//! with A. Arithmetic stays f64, so Â is symmetric exactly as A is (see `SingleValues`).
//!
//! With `[multigrid] cycle_viscosity_radius_ratio` ([`PairOperator::set_cycle_viscosity_radius`])
//! the operator also keeps K̂_μ: the shear viscosity's own pair formula and normalisation with
//! the kernel of a shorter radius h_c (its entries and B̂_i, built by the same code as K_μ's
//! from a model whose h_v is h_c), another consistent discretisation of μ∇²u. The
//! preconditioner's products and diagonal are then those of Â = (ρ/Δt) I + K̂_μ + C Λ Cᵀ: at
//! h_c = h_p a row has ~25 K̂_μ entries instead of ~145, and since C Λ Cᵀ dominates A by
//! λ/μ ~ 10³ on the rough modes the smoother damps, the cycle is hardly weaker (measured:
//! the same iterations, docs/performance.md session 7). Both are SPD (sums of positive
//! semi-definite pair terms plus the mass), so the cycle stays an SPD preconditioner.
//! For h_c ≤ h_p (the shipped R = 1.75) K̂_μ's entries are a subset of a fluid row's C list
//! in the same order, so K̂_μ keeps no lists of its own: one f32 coefficient per C entry
//! (`SharedShear`, zero for walls and pairs beyond h_c), and Â's product walks each row's C
//! list once for K̂_μ and C Λ Cᵀ's second pass together (docs/performance.md session 8).
//!
//! The K_μ gather loop has an AVX2+FMA kernel (four neighbours per step with gathered
//! positions and x), chosen at run time if the CPU has both; the portable kernel stays, and
//! the two agree to round-off (the sums are grouped differently). Each is deterministic.

use crate::kernel::Kernel;
use crate::linalg::block_csr::Block;
use crate::linalg::precond::{LinearOperator, Precision};
use crate::neighbor::Domain;
use crate::physics::model::{FluidIndex, Model, NOT_FLUID};
use crate::physics::terms::{add_outer, ShearViscosity, State};
use crate::vecd::{self, Vector};
use rayon::prelude::*;

/// The kernel of the K_μ gather loop: portable, or AVX2 gathers and FMA four neighbours per
/// step.
pub use crate::linalg::simd::SimdKernel as GatherKernel;

/// A applied from the pair data of one step (see the module documentation).
#[derive(Debug, Clone)]
pub struct PairOperator<const D: usize> {
    rows: usize,
    kernel: GatherKernel,
    /// Length of each periodic axis (minimum image), zero on the others.
    period: [f64; D],
    /// Position of each fluid row.
    pos: Vec<Vector<D>>,
    /// K_μ within h_v and the inertia: A's.
    shear: Shear<D>,
    /// The radius h_c of the cycle's viscous operator K̂_μ
    /// ([`Self::set_cycle_viscosity_radius`]); None: the cycle uses K_μ.
    cycle_radius: Option<f64>,
    /// With `cycle_radius`: K̂_μ, the same pair formula with the kernel of radius h_c.
    cycle_shear: Option<CycleShear<D>>,
    /// Whether K̂_μ goes on C's lists when h_c ≤ h_p ([`Self::set_cycle_shared_lists`]).
    cycle_shared: bool,
    /// C entries of node m: `c_start[m]..c_start[m + 1]`. Nodes are the fluid rows
    /// (0..rows: every h_p neighbour, fluid or wall, with C[i,m]) then the wall nodes (their
    /// fluid h_p neighbours j, with C[m,j]).
    c_start: Vec<usize>,
    c_node: Vec<u32>,
    c_vec: Vec<Vector<D>>,
    /// C[i,i] of each fluid row.
    c_self: Vec<Vector<D>>,
    /// λ of each node.
    lambda: Vec<f64>,
    /// Node of each particle (build scratch, kept to reuse its storage).
    node_of: Vec<u32>,
    /// Particle of each wall node (build scratch).
    wall_nodes: Vec<u32>,
    /// The precision of the values the preconditioner's products read
    /// ([`LinearOperator::apply_for_preconditioner`]).
    cycle_precision: Precision,
    /// With `cycle_precision` = f32: the values above rounded once to f32 (the index arrays
    /// are shared), for those products.
    single: Option<SingleValues<D>>,
}

/// The inertia and one viscous operator of a [`PairOperator`]: per fluid row B_i =
/// (ρ_i/Δt) I + Σ_{all j within h} a_ij e_ij e_ijᵀ, and the entries g_ij = a_ij / r_ij² of its
/// fluid neighbours within h, a_ij = 2(d+2) μ_ij |w'(r_ij, h)| / r_ij. A's has h = h_v; the
/// cycle's K̂_μ a shorter h_c (`[multigrid] cycle_viscosity_radius_ratio`).
#[derive(Debug, Clone, Default)]
struct Shear<const D: usize> {
    /// B_i of each fluid row.
    diag: Vec<Block<D>>,
    /// Entries of row i: `start[i]..start[i + 1]` (fluid j within h, μ_ij ≠ 0).
    start: Vec<usize>,
    col: Vec<u32>,
    /// g_ij = a_ij / r_ij².
    coef: Vec<f64>,
}

/// The cycle's viscous operator K̂_μ when it is not A's.
#[derive(Debug, Clone)]
enum CycleShear<const D: usize> {
    /// h_c > h_p: its own entries, laid out as K_μ's.
    Own(Shear<D>),
    /// h_c ≤ h_p: its entries are among C's (see [`SharedShear`]).
    Shared(SharedShear<D>),
}

/// K̂_μ for h_c ≤ h_p, stored on C's lists: within h_p a fluid row's C list holds every
/// neighbour in list order, so K̂_μ's entries are a subset of it in the same order, and one
/// f32 coefficient per C entry of the fluid rows (zero for walls, for pairs beyond h_c and
/// for μ_ij = 0) replaces K̂_μ's own u32 column, f64 coefficient and row pointer: 4 B per
/// C entry instead of 12 B per K̂_μ entry + 8 B per row, and the product walks one list
/// (the K̂_μ gather and C Λ Cᵀ's second pass fused: one x_j and position gather per entry).
///
/// f32 is enough: Â only preconditions (CG multiplies with A). g_ij rounds once, and
/// g_ij = g_ji bit for bit in f64, so the rounded operator is symmetric exactly; B̂_i adds
/// each fluid pair with the rounded coefficient (a = g r²), so every pair term stays the
/// positive semi-definite g (x_i − x_j)-form and Â = (ρ/Δt) I + (PSD) is SPD, as before.
#[derive(Debug, Clone, Default)]
struct SharedShear<const D: usize> {
    /// B̂_i of each fluid row.
    diag: Vec<Block<D>>,
    /// g_ij of C entry e of a fluid row (`c_start[i]..c_start[i + 1]`), 0 if not a K̂_μ pair.
    coef: Vec<f32>,
}

/// The per-pair and per-row values of a [`PairOperator`] rounded to f32, each once: the
/// operator Â they define is symmetric exactly as A is (C[m,i] = −C[i,m] and g_ij = g_ji
/// round to the same magnitudes, dx is formed from the rounded positions in f64, so
/// dx_ji = −dx_ij still; B_i is made symmetric before rounding), and close to A to f32
/// round-off, so positive definite.
#[derive(Debug, Clone)]
struct SingleValues<const D: usize> {
    pos: Vec<[f32; D]>,
    diag: Vec<[[f32; D]; D]>,
    mu_coef: Vec<f32>,
    c_vec: Vec<[f32; D]>,
    c_self: Vec<[f32; D]>,
    lambda: Vec<f32>,
}

/// What one product reads besides C's index arrays, in the precision `T` its values are
/// stored in.
struct Values<'a, T, const D: usize> {
    pos: &'a [[T; D]],
    diag: &'a [[[T; D]; D]],
    mu_start: &'a [usize],
    mu_col: &'a [u32],
    mu_coef: &'a [T],
    c_vec: &'a [[T; D]],
    c_self: &'a [[T; D]],
    lambda: &'a [T],
}

/// A stored value, read as f64 (all arithmetic is in f64).
trait Stored: Copy + Send + Sync {
    fn get(self) -> f64;

    /// The AVX2+FMA K_μ kernel for values stored as `Self`.
    ///
    /// # Safety
    /// As [`avx2::shear_row`].
    #[cfg(target_arch = "x86_64")]
    unsafe fn shear_row_avx2<const D: usize, const WRAP: bool>(
        col: &[u32],
        coef: &[Self],
        pos: &[[Self; D]],
        xs: &[Vector<D>],
        i: usize,
        period: &[f64; D],
    ) -> Vector<D>;

    /// The AVX2+FMA fused K̂_μ and C Λ Cᵀ kernel of a row's C list for values stored as
    /// `Self`.
    ///
    /// # Safety
    /// As [`avx2::short_row`].
    #[cfg(target_arch = "x86_64")]
    #[allow(clippy::too_many_arguments)]
    unsafe fn short_row_avx2<const D: usize, const WRAP: bool>(
        list: ShortList<'_, Self, D>,
        pos: &[[Self; D]],
        xs: &[Vector<D>],
        t: &[f64],
        i: usize,
        period: &[f64; D],
    ) -> Vector<D>;
}

/// One fluid row's C list with its K̂_μ coefficients (a [`SharedShear`] row), and the number
/// of fluid rows (the nodes below it are fluid rows, the others walls).
#[derive(Clone, Copy)]
pub(crate) struct ShortList<'a, T, const D: usize> {
    node: &'a [u32],
    c_vec: &'a [[T; D]],
    coef: &'a [f32],
    rows: usize,
}

impl Stored for f64 {
    #[inline(always)]
    fn get(self) -> f64 {
        self
    }

    #[cfg(target_arch = "x86_64")]
    unsafe fn shear_row_avx2<const D: usize, const WRAP: bool>(
        col: &[u32],
        coef: &[f64],
        pos: &[Vector<D>],
        xs: &[Vector<D>],
        i: usize,
        period: &[f64; D],
    ) -> Vector<D> {
        // SAFETY: the caller's contract.
        unsafe { avx2::shear_row::<D, WRAP>(col, coef, pos, xs, i, period) }
    }

    #[cfg(target_arch = "x86_64")]
    unsafe fn short_row_avx2<const D: usize, const WRAP: bool>(
        list: ShortList<'_, f64, D>,
        pos: &[Vector<D>],
        xs: &[Vector<D>],
        t: &[f64],
        i: usize,
        period: &[f64; D],
    ) -> Vector<D> {
        // SAFETY: the caller's contract.
        unsafe { avx2::short_row::<D, WRAP>(list, pos, xs, t, i, period) }
    }
}

impl Stored for f32 {
    #[inline(always)]
    fn get(self) -> f64 {
        f64::from(self)
    }

    #[cfg(target_arch = "x86_64")]
    unsafe fn shear_row_avx2<const D: usize, const WRAP: bool>(
        col: &[u32],
        coef: &[f32],
        pos: &[[f32; D]],
        xs: &[Vector<D>],
        i: usize,
        period: &[f64; D],
    ) -> Vector<D> {
        // SAFETY: the caller's contract.
        unsafe { avx2::shear_row_single::<D, WRAP>(col, coef, pos, xs, i, period) }
    }

    #[cfg(target_arch = "x86_64")]
    unsafe fn short_row_avx2<const D: usize, const WRAP: bool>(
        list: ShortList<'_, f32, D>,
        pos: &[[f32; D]],
        xs: &[Vector<D>],
        t: &[f64],
        i: usize,
        period: &[f64; D],
    ) -> Vector<D> {
        // SAFETY: the caller's contract.
        unsafe { avx2::short_row_single::<D, WRAP>(list, pos, xs, t, i, period) }
    }
}

/// Σ_k a_k b_k in the order of `vecd::dot` (the same bits for f64 data).
#[inline(always)]
fn dot_stored<T: Stored, const D: usize>(a: &[T; D], b: &Vector<D>) -> f64 {
    let mut s = 0.0;
    for k in 0..D {
        s += a[k].get() * b[k];
    }
    s
}

/// a += s b in the order of `vecd::axpy`.
#[inline(always)]
fn axpy_stored<T: Stored, const D: usize>(a: &mut Vector<D>, s: f64, b: &[T; D]) {
    for k in 0..D {
        a[k] += s * b[k].get();
    }
}

impl<const D: usize> SingleValues<D> {
    /// The values `op` (the cycle's f64 values) rounded to f32; None if one does not fit an
    /// f32 (then the preconditioner reads the f64 values). Collected anew each build, so the
    /// capacity is the length (the copy is ~1 kB per 3D row: no slack kept).
    fn of(op: &Values<'_, f64, D>) -> Option<Self> {
        fn round<const D: usize>(v: &[f64; D]) -> [f32; D] {
            std::array::from_fn(|k| v[k] as f32)
        }
        let v = Self {
            pos: op.pos.iter().map(round).collect(),
            // B_i made symmetric before rounding (its two triangles are summed in different
            // orders in f64), so that Â is symmetric exactly.
            diag: op
                .diag
                .iter()
                .map(|b| {
                    std::array::from_fn(|r| {
                        std::array::from_fn(|c| (0.5 * (b[r][c] + b[c][r])) as f32)
                    })
                })
                .collect(),
            mu_coef: op.mu_coef.iter().map(|&g| g as f32).collect(),
            c_vec: op.c_vec.iter().map(round).collect(),
            c_self: op.c_self.iter().map(round).collect(),
            lambda: op.lambda.iter().map(|&l| l as f32).collect(),
        };
        let finite = v.pos.iter().flatten().all(|x| x.is_finite())
            && v.diag.iter().flatten().flatten().all(|x| x.is_finite())
            && v.mu_coef.iter().all(|x| x.is_finite())
            && v.c_vec.iter().flatten().all(|x| x.is_finite())
            && v.c_self.iter().flatten().all(|x| x.is_finite())
            && v.lambda.iter().all(|x| x.is_finite());
        finite.then_some(v)
    }

    /// The f32 values, with the index arrays of the K_μ entries they were rounded from.
    fn values<'a>(&'a self, mu_start: &'a [usize], mu_col: &'a [u32]) -> Values<'a, f32, D> {
        Values {
            pos: &self.pos,
            diag: &self.diag,
            mu_start,
            mu_col,
            mu_coef: &self.mu_coef,
            c_vec: &self.c_vec,
            c_self: &self.c_self,
            lambda: &self.lambda,
        }
    }

    fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        b(&self.pos)
            + b(&self.diag)
            + b(&self.mu_coef)
            + b(&self.c_vec)
            + b(&self.c_self)
            + b(&self.lambda)
    }

    /// Bytes one product streams from these values.
    fn bytes(&self) -> usize {
        use std::mem::size_of;
        self.pos.len() * size_of::<[f32; D]>()
            + self.diag.len() * size_of::<[[f32; D]; D]>()
            + self.mu_coef.len() * 4
            + (self.c_vec.len() + self.c_self.len()) * size_of::<[f32; D]>()
            + self.lambda.len() * 4
    }
}

impl<const D: usize> Default for PairOperator<D> {
    fn default() -> Self {
        Self {
            rows: 0,
            kernel: GatherKernel::best_for_gathers(),
            period: [0.0; D],
            pos: Vec::new(),
            shear: Shear::default(),
            cycle_radius: None,
            cycle_shear: None,
            cycle_shared: true,
            c_start: Vec::new(),
            c_node: Vec::new(),
            c_vec: Vec::new(),
            c_self: Vec::new(),
            lambda: Vec::new(),
            node_of: Vec::new(),
            wall_nodes: Vec::new(),
            cycle_precision: Precision::F64,
            single: None,
        }
    }
}

impl<const D: usize> Shear<D> {
    /// The inertia and the viscous entries within the radius of `s.model.kv` (reusing the
    /// storage): counts, then the entries and B_i row by row in parallel.
    fn rebuild(&mut self, s: &State<D>, fluid: &FluidIndex) {
        let (model, particles, nbrs) = (s.model, s.particles, s.nbrs);
        let rows = fluid.rows();
        let h = model.kv.radius;
        // A radius within h_p reads only the entries that store r and e (the first part of
        // each list, in the same order).
        let near_only = h <= model.kp.radius;
        let entries = |pi: usize| {
            let far = if near_only { 0..0 } else { nbrs.far_range(pi) };
            nbrs.pressure_range(pi).chain(far)
        };
        let mu_of = |i: usize| ShearViscosity.particle_viscosity(s, i);
        let counts: Vec<usize> = fluid
            .particle
            .par_iter()
            .with_min_len(TASK_ROWS)
            .map(|&pi| {
                let (pi, mu_i) = (pi as usize, mu_of(pi as usize));
                entries(pi)
                    .filter(|&e| {
                        let j = nbrs.j[e] as usize;
                        nbrs.distance(pi, e, &particles.x) < h
                            && fluid.row_of[j] != NOT_FLUID
                            && ShearViscosity.pair_viscosity(s, mu_i, j) != 0.0
                    })
                    .count()
            })
            .collect();
        prefix_sum(&counts, &mut self.start);
        let total = self.start[rows];
        self.col.clear();
        self.col.resize(total, 0);
        self.coef.clear();
        self.coef.resize(total, 0.0);
        self.diag.clear();
        self.diag.resize(rows, [[0.0; D]; D]);
        let mu_parts = split_rows(&mut self.col, &self.start)
            .into_par_iter()
            .zip(split_rows(&mut self.coef, &self.start))
            .zip(self.diag.par_iter_mut());
        mu_parts
            .with_min_len(TASK_ROWS)
            .enumerate()
            .for_each(|(i, ((col, coef), b))| {
                let pi = fluid.particle[i] as usize;
                let mu_i = mu_of(pi);
                // The assembly's order: inertia, then the pairs in list order.
                let mass = model.material(particles, pi).density / model.dt;
                for r in 0..D {
                    b[r][r] += mass;
                }
                let mut slot = 0;
                for e in entries(pi) {
                    let (r, ev) = nbrs.geometry(pi, e, &particles.x);
                    if r >= h {
                        continue;
                    }
                    let j = nbrs.j[e] as usize;
                    let mu = ShearViscosity.pair_viscosity(s, mu_i, j);
                    if mu == 0.0 {
                        continue;
                    }
                    let a = ShearViscosity.coefficient(s, mu, r);
                    add_outer(b, a, &ev, &ev);
                    let row = fluid.row_of[j];
                    if row != NOT_FLUID {
                        col[slot] = row;
                        coef[slot] = a / (r * r);
                        slot += 1;
                    }
                }
            });
    }

    /// Heap bytes.
    fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        b(&self.diag) + b(&self.start) + b(&self.col) + b(&self.coef)
    }

    /// Bytes one product streams from these values and indices.
    fn bytes(&self) -> usize {
        self.col.len() * 4
            + self.coef.len() * 8
            + self.start.len() * 8
            + self.diag.len() * std::mem::size_of::<Block<D>>()
    }
}

impl<const D: usize> SharedShear<D> {
    /// B̂_i and the coefficients on C's fluid-row lists (`c_start`, the lists' first `rows`
    /// parts) for the radius of `s.model.kv` (≤ h_p); false if a rounded coefficient is not
    /// finite (then the caller keeps K̂_μ in f64 on its own lists).
    fn rebuild(&mut self, s: &State<D>, fluid: &FluidIndex, c_start: &[usize]) -> bool {
        let (model, particles, nbrs) = (s.model, s.particles, s.nbrs);
        let rows = fluid.rows();
        let h = model.kv.radius;
        debug_assert!(h <= model.kp.radius);
        self.coef.clear();
        self.coef.resize(c_start[rows], 0.0);
        self.diag.clear();
        self.diag.resize(rows, [[0.0; D]; D]);
        split_rows(&mut self.coef, &c_start[..=rows])
            .into_par_iter()
            .zip(self.diag.par_iter_mut())
            .with_min_len(TASK_ROWS)
            .enumerate()
            .for_each(|(i, (coef, b))| {
                let pi = fluid.particle[i] as usize;
                let mu_i = ShearViscosity.particle_viscosity(s, pi);
                // The order of `Shear::rebuild`: inertia, then the pairs in list order.
                let mass = model.material(particles, pi).density / model.dt;
                for r in 0..D {
                    b[r][r] += mass;
                }
                // A fluid row's C list is its whole h_p list, so entry e sits at slot e − start.
                for (slot, e) in nbrs.pressure_range(pi).enumerate() {
                    let (r, ev) = nbrs.geometry(pi, e, &particles.x);
                    if r >= h {
                        continue;
                    }
                    let j = nbrs.j[e] as usize;
                    let mu = ShearViscosity.pair_viscosity(s, mu_i, j);
                    if mu == 0.0 {
                        continue;
                    }
                    let a = ShearViscosity.coefficient(s, mu, r);
                    if fluid.row_of[j] == NOT_FLUID {
                        add_outer(b, a, &ev, &ev);
                    } else {
                        // The rounded coefficient on both sides of the pair term.
                        let g = (a / (r * r)) as f32;
                        coef[slot] = g;
                        add_outer(b, f64::from(g) * (r * r), &ev, &ev);
                    }
                }
            });
        self.coef.iter().all(|g| g.is_finite())
    }

    /// Heap bytes.
    fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        b(&self.diag) + b(&self.coef)
    }

    /// Bytes one product streams from these values (C's lists counted by the caller).
    fn bytes(&self) -> usize {
        self.coef.len() * 4 + self.diag.len() * std::mem::size_of::<Block<D>>()
    }
}

impl<const D: usize> CycleShear<D> {
    /// B̂_i of each fluid row.
    fn diag(&self) -> &[Block<D>] {
        match self {
            Self::Own(s) => &s.diag,
            Self::Shared(s) => &s.diag,
        }
    }

    fn heap_bytes(&self) -> usize {
        match self {
            Self::Own(s) => s.heap_bytes(),
            Self::Shared(s) => s.heap_bytes(),
        }
    }
}

/// Rows per parallel task in the build and the product (the results do not depend on it).
const TASK_ROWS: usize = 64;
/// Products with fewer K_μ entries run on the calling thread (waking the pool costs more).
const PARALLEL_ENTRIES: usize = 16_384;

impl<const D: usize> PairOperator<D> {
    /// The operator of the current step: `s` and `fluid` as the assembly reads them, `domain`
    /// the run's box (for its periodic axes).
    pub fn new(s: &State<D>, fluid: &FluidIndex, domain: Option<&Domain<D>>) -> Self {
        let mut op = Self::default();
        op.rebuild(s, fluid, domain);
        op
    }

    /// Rebuilds the operator for a new step, reusing the storage.
    pub fn rebuild(&mut self, s: &State<D>, fluid: &FluidIndex, domain: Option<&Domain<D>>) {
        let (model, particles, nbrs, pairs) = (s.model, s.particles, s.nbrs, s.pairs);
        let rows = fluid.rows();
        self.rows = rows;
        self.period = match domain {
            Some(d) => std::array::from_fn(|k| {
                if d.periodic[k] {
                    d.max[k] - d.min[k]
                } else {
                    0.0
                }
            }),
            None => [0.0; D],
        };
        self.pos.clear();
        self.pos
            .extend(fluid.particle.iter().map(|&p| particles.x[p as usize]));

        // Nodes: the fluid rows, then the walls within h_p of a fluid particle, in particle
        // order.
        self.node_of.clear();
        self.node_of.extend_from_slice(&fluid.row_of);
        self.wall_nodes.clear();
        for &pi in &fluid.particle {
            for e in nbrs.pressure_range(pi as usize) {
                let m = nbrs.j[e] as usize;
                if self.node_of[m] == NOT_FLUID {
                    // Marked; numbered below in particle order.
                    self.node_of[m] = NOT_FLUID - 1;
                }
            }
        }
        for (m, node) in self.node_of.iter_mut().enumerate() {
            if *node == NOT_FLUID - 1 {
                *node = (rows + self.wall_nodes.len()) as u32;
                self.wall_nodes.push(m as u32);
            }
        }
        let nodes = rows + self.wall_nodes.len();
        let particle_of_node = |m: usize| -> usize {
            if m < rows {
                fluid.particle[m] as usize
            } else {
                self.wall_nodes[m - rows] as usize
            }
        };

        self.shear.rebuild(s, fluid);

        // C: a fluid row lists all its h_p neighbours, a wall node its fluid ones.
        let node_of = &self.node_of;
        let counts: Vec<usize> = (0..nodes)
            .into_par_iter()
            .with_min_len(TASK_ROWS)
            .map(|m| {
                let p = particle_of_node(m);
                if m < rows {
                    nbrs.pressure_range(p).len()
                } else {
                    nbrs.pressure_range(p)
                        .filter(|&e| fluid.row_of[nbrs.j[e] as usize] != NOT_FLUID)
                        .count()
                }
            })
            .collect();
        prefix_sum(&counts, &mut self.c_start);
        let total = self.c_start[nodes];
        self.c_node.clear();
        self.c_node.resize(total, 0);
        self.c_vec.clear();
        self.c_vec.resize(total, [0.0; D]);
        split_rows(&mut self.c_node, &self.c_start)
            .into_par_iter()
            .zip(split_rows(&mut self.c_vec, &self.c_start))
            .with_min_len(TASK_ROWS)
            .enumerate()
            .for_each(|(m, (node, c))| {
                let p = particle_of_node(m);
                let mut slot = 0;
                for e in nbrs.pressure_range(p) {
                    let k = nbrs.j[e] as usize;
                    if m < rows || fluid.row_of[k] != NOT_FLUID {
                        node[slot] = node_of[k];
                        c[slot] = pairs.c(nbrs, &particles.x, p, e);
                        slot += 1;
                    }
                }
            });
        self.c_self.clear();
        self.c_self
            .extend(fluid.particle.iter().map(|&p| pairs.c_self[p as usize]));
        self.lambda.clear();
        self.lambda.extend((0..nodes).map(|m| {
            model
                .material(particles, particle_of_node(m))
                .bulk_viscosity
        }));
        self.rebuild_cycle_shear(s, fluid);

        if !self.kernel.is_available() || !gather_indices_fit::<D>(nodes) {
            self.kernel = GatherKernel::Portable;
        }
        self.round_single();
    }

    /// K̂_μ: the same formula with the kernel of radius h_c in place of h_v's (normalised as
    /// it is, by l^d / (S0 h_c^d)); on C's lists if h_c ≤ h_p (C is built).
    fn rebuild_cycle_shear(&mut self, s: &State<D>, fluid: &FluidIndex) {
        let Some(hc) = self.cycle_radius else {
            self.cycle_shear = None;
            return;
        };
        let short = Model {
            kv: Kernel::new(D, s.model.spacing, hc),
            ..s.model.clone()
        };
        let s = State {
            model: &short,
            ..*s
        };
        // The storage of the last step's kind is reused.
        let mut kept = self.cycle_shear.take();
        if self.cycle_shared && hc <= short.kp.radius {
            let mut shared = match kept.take() {
                Some(CycleShear::Shared(x)) => x,
                _ => SharedShear::default(),
            };
            if shared.rebuild(&s, fluid, &self.c_start) {
                self.cycle_shear = Some(CycleShear::Shared(shared));
                return;
            }
        }
        let mut own = match kept {
            Some(CycleShear::Own(x)) => x,
            _ => Shear::default(),
        };
        own.rebuild(&s, fluid);
        self.cycle_shear = Some(CycleShear::Own(own));
    }

    /// The precision of the values the preconditioner's products read: with `F32` the
    /// operator keeps them rounded to f32 besides its own (from now on, rebuilt with it).
    pub fn set_cycle_precision(&mut self, precision: Precision) {
        self.cycle_precision = precision;
        self.round_single();
    }

    /// The precision the preconditioner's products read now: f64 if f32 was asked for but a
    /// value does not fit an f32.
    pub fn cycle_precision(&self) -> Precision {
        if self.single.is_some() {
            Precision::F32
        } else {
            Precision::F64
        }
    }

    /// The radius h_c of the viscous operator K̂_μ of the preconditioner's products (from
    /// the next [`Self::rebuild`] on): Â = (ρ/Δt) I + K̂_μ + C Λ Cᵀ, K̂_μ the shear
    /// viscosity's pair formula with the kernel of radius h_c, within the lists' reach
    /// (h_c ≤ h_v). None: Â = A (and no second set of entries is kept).
    pub fn set_cycle_viscosity_radius(&mut self, radius: Option<f64>) {
        self.cycle_radius = radius;
    }

    /// Whether K̂_μ is kept on C's lists when h_c ≤ h_p, with f32 coefficients and the fused
    /// product (true, the default), or on its own lists in f64 with the two-list product of
    /// session 7 (false: the reference the tests and the bench compare with). From the next
    /// [`Self::rebuild`] on.
    pub fn set_cycle_shared_lists(&mut self, shared: bool) {
        self.cycle_shared = shared;
    }

    /// Whether K̂_μ is kept on C's lists now.
    pub fn cycle_on_shared_lists(&self) -> bool {
        matches!(self.cycle_shear, Some(CycleShear::Shared(_)))
    }

    /// The radius of the cycle's viscous operator, if it is not A's.
    pub fn cycle_viscosity_radius(&self) -> Option<f64> {
        self.cycle_radius
    }

    /// Fills (or drops) the f32 values for `cycle_precision`, from the cycle's f64 values.
    fn round_single(&mut self) {
        self.single = None;
        if self.cycle_precision == Precision::F32 {
            self.single = SingleValues::of(&match &self.cycle_shear {
                // Its coefficients are f32 already; B̂_i and the rest are rounded.
                Some(CycleShear::Shared(sh)) => self.values_parts(&sh.diag, &[], &[], &[]),
                _ => self.values_with(self.own_cycle_shear()),
            });
        }
    }

    /// The viscous operator of the preconditioner's products if it has its own lists: K̂_μ
    /// if kept so, else K_μ.
    fn own_cycle_shear(&self) -> &Shear<D> {
        match &self.cycle_shear {
            Some(CycleShear::Own(s)) => s,
            _ => &self.shear,
        }
    }

    /// B̂_i of the preconditioner's operator (A's B_i if Â = A).
    fn cycle_diag(&self) -> &[Block<D>] {
        self.cycle_shear
            .as_ref()
            .map_or(&self.shear.diag, CycleShear::diag)
    }

    /// A's f64 values.
    fn values(&self) -> Values<'_, f64, D> {
        self.values_with(&self.shear)
    }

    /// The f64 values with the viscous operator `shear`.
    fn values_with<'a>(&'a self, shear: &'a Shear<D>) -> Values<'a, f64, D> {
        self.values_parts(&shear.diag, &shear.start, &shear.col, &shear.coef)
    }

    /// The f64 values with these B_i and viscous entries.
    fn values_parts<'a>(
        &'a self,
        diag: &'a [Block<D>],
        mu_start: &'a [usize],
        mu_col: &'a [u32],
        mu_coef: &'a [f64],
    ) -> Values<'a, f64, D> {
        Values {
            pos: &self.pos,
            diag,
            mu_start,
            mu_col,
            mu_coef,
            c_vec: &self.c_vec,
            c_self: &self.c_self,
            lambda: &self.lambda,
        }
    }

    /// Number of fluid (block) rows.
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// K_μ entries (fluid pairs within h_v, each row's own) and C entries (h_p entries of the
    /// fluid rows and the wall nodes).
    pub fn entry_counts(&self) -> (usize, usize) {
        (self.shear.col.len(), self.c_node.len())
    }

    /// K̂_μ entries of the cycle's operator (fluid pairs within h_c), if it keeps its own.
    pub fn cycle_viscosity_entries(&self) -> Option<usize> {
        self.cycle_shear.as_ref().map(|s| match s {
            CycleShear::Own(s) => s.col.len(),
            CycleShear::Shared(s) => s.coef.iter().filter(|&&g| g != 0.0).count(),
        })
    }

    /// Wall particles within h_p of a fluid one (the nodes of C Λ Cᵀ besides the fluid rows).
    pub fn wall_nodes(&self) -> usize {
        self.wall_nodes.len()
    }

    /// The kernel of the K_μ loop.
    pub fn kernel(&self) -> GatherKernel {
        self.kernel
    }

    /// Uses `kernel` from now on; false (and unchanged) if this CPU cannot run it.
    pub fn set_kernel(&mut self, kernel: GatherKernel) -> bool {
        if kernel.is_available()
            && (kernel == GatherKernel::Portable || gather_indices_fit::<D>(self.rows))
        {
            self.kernel = kernel;
            true
        } else {
            false
        }
    }

    /// The D×D diagonal blocks of A, as the assembly forms them (the same terms in the same
    /// order, so the same bits): B_i, then λ_i C[i,i] C[i,i]ᵀ, then λ_m C[i,m] C[i,m]ᵀ over
    /// i's h_p neighbours in list order.
    pub fn block_diagonal(&self) -> Vec<Block<D>> {
        let mut out = Vec::new();
        self.block_diagonal_into(&mut out);
        out
    }

    /// [`Self::block_diagonal`] into `out`, reusing its storage (the simulation refills it
    /// every step).
    pub fn block_diagonal_into(&self, out: &mut Vec<Block<D>>) {
        self.block_diagonal_with(&self.shear.diag, out);
    }

    /// The diagonal blocks of the preconditioner's operator Â (those of A if Â = A).
    pub fn cycle_block_diagonal(&self) -> Vec<Block<D>> {
        let mut out = Vec::new();
        self.block_diagonal_with(self.cycle_diag(), &mut out);
        out
    }

    /// The diagonal blocks with the viscous operator `shear`.
    fn block_diagonal_with(&self, diag: &[Block<D>], out: &mut Vec<Block<D>>) {
        (0..self.rows)
            .into_par_iter()
            .with_min_len(TASK_ROWS)
            .map(|i| {
                let mut b = diag[i];
                let lambda = self.lambda[i];
                if lambda != 0.0 {
                    let cs = &self.c_self[i];
                    add_outer(&mut b, 1.0, &vecd::scale(cs, lambda), cs);
                }
                for e in self.c_start[i]..self.c_start[i + 1] {
                    let lambda = self.lambda[self.c_node[e] as usize];
                    if lambda != 0.0 {
                        // The assembly adds −λ_m C[i,m] C[m,i]ᵀ; C[m,i] = −C[i,m] exactly
                        // (the pair's separation is negated, r and |w'| are the same).
                        let c = &self.c_vec[e];
                        add_outer(&mut b, -1.0, &vecd::scale(c, lambda), &vecd::scale(c, -1.0));
                    }
                }
                b
            })
            .collect_into_vec(out);
    }

    /// Bytes one product streams: the K_μ and C entries, B_i, C[i,i], positions and λ, and the
    /// row pointers.
    pub fn bytes(&self) -> usize {
        self.shear.bytes() + self.c_bytes()
    }

    /// Bytes one product streams besides the viscous operator's: C, positions, λ.
    fn c_bytes(&self) -> usize {
        use std::mem::size_of;
        self.c_node.len() * 4
            + self.c_vec.len() * size_of::<Vector<D>>()
            + self.c_start.len() * 8
            + (self.c_self.len() + self.pos.len()) * size_of::<Vector<D>>()
            + self.lambda.len() * 8
    }

    /// Bytes one of the preconditioner's products streams
    /// ([`LinearOperator::apply_for_preconditioner`]): [`Self::bytes`] with the values in
    /// the cycle's precision and its viscous operator.
    pub fn cycle_bytes(&self) -> usize {
        let shear = self.own_cycle_shear();
        match (&self.cycle_shear, &self.single) {
            (Some(CycleShear::Shared(sh)), None) => sh.bytes() + self.c_bytes(),
            (Some(CycleShear::Shared(sh)), Some(v)) => {
                sh.coef.len() * 4 + self.c_node.len() * 4 + self.c_start.len() * 8 + v.bytes()
            }
            (_, None) => shear.bytes() + self.c_bytes(),
            (_, Some(v)) => {
                shear.col.len() * 4
                    + shear.start.len() * 8
                    + self.c_node.len() * 4
                    + self.c_start.len() * 8
                    + v.bytes()
            }
        }
    }

    /// Heap bytes of everything the operator keeps.
    pub fn heap_bytes(&self) -> usize {
        use crate::memory::vec_bytes as b;
        b(&self.pos)
            + self.shear.heap_bytes()
            + self.cycle_shear.as_ref().map_or(0, CycleShear::heap_bytes)
            + b(&self.c_start)
            + b(&self.c_node)
            + b(&self.c_vec)
            + b(&self.c_self)
            + b(&self.lambda)
            + b(&self.node_of)
            + b(&self.wall_nodes)
            + self.single.as_ref().map_or(0, SingleValues::heap_bytes)
    }

    /// Pass 1 at node m: λ_m (Cᵀ x)_m, the walls' velocities counted as zero.
    #[inline]
    fn scaled_c_transpose<T: Stored>(
        &self,
        v: &Values<'_, T, D>,
        m: usize,
        xs: &[Vector<D>],
    ) -> f64 {
        let lambda = v.lambda[m].get();
        if lambda == 0.0 {
            return 0.0;
        }
        let rows = self.rows;
        let mut s = if m < rows {
            dot_stored(&v.c_self[m], &xs[m])
        } else {
            0.0
        };
        let range = self.c_start[m]..self.c_start[m + 1];
        for (&k, c) in self.c_node[range.clone()].iter().zip(&v.c_vec[range]) {
            let k = k as usize;
            if k < rows {
                s -= dot_stored(c, &xs[k]);
            }
        }
        lambda * s
    }

    /// Pass 2 at fluid row i.
    #[inline]
    fn row_product<T: Stored>(
        &self,
        v: &Values<'_, T, D>,
        i: usize,
        xs: &[Vector<D>],
        t: &[f64],
    ) -> Vector<D> {
        let b = &v.diag[i];
        let xi = &xs[i];
        let mut y: Vector<D> = std::array::from_fn(|r| dot_stored(&b[r], xi));
        let range = v.mu_start[i]..v.mu_start[i + 1];
        let (col, coef) = (&v.mu_col[range.clone()], &v.mu_coef[range]);
        let shear = match (self.kernel, self.period.iter().any(|&p| p > 0.0)) {
            #[cfg(target_arch = "x86_64")]
            (GatherKernel::Avx2Fma, false) => {
                // SAFETY: the kernel is only selected where the CPU has AVX2 and FMA
                // (`set_kernel`, `rebuild`), every column is a fluid row (< rows = pos.len()
                // = xs.len(), built so and checked by `apply`) and rows·D fits an i32.
                unsafe { T::shear_row_avx2::<D, false>(col, coef, v.pos, xs, i, &self.period) }
            }
            #[cfg(target_arch = "x86_64")]
            (GatherKernel::Avx2Fma, true) => unsafe {
                // SAFETY: as above.
                T::shear_row_avx2::<D, true>(col, coef, v.pos, xs, i, &self.period)
            },
            (_, false) => shear_row::<T, D, false>(col, coef, v.pos, xs, i, &self.period),
            (_, true) => shear_row::<T, D, true>(col, coef, v.pos, xs, i, &self.period),
        };
        vecd::axpy(&mut y, 1.0, &shear);
        axpy_stored(&mut y, t[i], &v.c_self[i]);
        let range = self.c_start[i]..self.c_start[i + 1];
        for (&m, c) in self.c_node[range.clone()].iter().zip(&v.c_vec[range]) {
            axpy_stored(&mut y, t[m as usize], c);
        }
        y
    }

    /// Pass 2 at fluid row i of Â with K̂_μ on C's lists (`g`, a [`SharedShear`]): y_i =
    /// B̂_i x_i + C[i,i] t_i + Σ_{e in i's C list} (C[i,m] t_m − g_e dx_im (dx_im·x_m)), one
    /// walk over the list for both sums.
    #[inline]
    fn short_row_product<T: Stored>(
        &self,
        v: &Values<'_, T, D>,
        g: &[f32],
        i: usize,
        xs: &[Vector<D>],
        t: &[f64],
    ) -> Vector<D> {
        let b = &v.diag[i];
        let xi = &xs[i];
        let mut y: Vector<D> = std::array::from_fn(|r| dot_stored(&b[r], xi));
        axpy_stored(&mut y, t[i], &v.c_self[i]);
        let range = self.c_start[i]..self.c_start[i + 1];
        let list = ShortList {
            node: &self.c_node[range.clone()],
            c_vec: &v.c_vec[range.clone()],
            coef: &g[range],
            rows: self.rows,
        };
        let sum = match (self.kernel, self.period.iter().any(|&p| p > 0.0)) {
            #[cfg(target_arch = "x86_64")]
            (GatherKernel::Avx2Fma, false) => {
                // SAFETY: the kernel is only selected where the CPU has AVX2 and FMA
                // (`set_kernel`, `rebuild`); nodes < t.len() and fluid nodes < rows =
                // pos.len() = xs.len() (built so, checked by `apply`), and nodes·D fits an
                // i32.
                unsafe { T::short_row_avx2::<D, false>(list, v.pos, xs, t, i, &self.period) }
            }
            #[cfg(target_arch = "x86_64")]
            (GatherKernel::Avx2Fma, true) => unsafe {
                // SAFETY: as above.
                T::short_row_avx2::<D, true>(list, v.pos, xs, t, i, &self.period)
            },
            (_, false) => short_row::<T, D, false>(list, v.pos, xs, t, i, &self.period),
            (_, true) => short_row::<T, D, true>(list, v.pos, xs, t, i, &self.period),
        };
        vecd::axpy(&mut y, 1.0, &sum);
        y
    }

    /// y = A x with the values `v` (A's own, or their f32 copy for Â), on every row or on
    /// `rows` only (see [`Self::product_with`]).
    fn product<T: Stored>(
        &self,
        v: &Values<'_, T, D>,
        x: &[f64],
        y: &mut [f64],
        rows: Option<&RowSubset>,
    ) {
        self.product_with(v, x, y, rows, |i, xs, t| self.row_product(v, i, xs, t));
    }

    /// y = Â x with K̂_μ on C's lists (`g`) and the other values `v`.
    fn short_product<T: Stored>(
        &self,
        v: &Values<'_, T, D>,
        g: &[f32],
        x: &[f64],
        y: &mut [f64],
        rows: Option<&RowSubset>,
    ) {
        assert_eq!(g.len(), self.c_start[self.rows], "K̂_μ is on C's lists");
        self.product_with(v, x, y, rows, |i, xs, t| {
            self.short_row_product(v, g, i, xs, t)
        });
    }

    /// Pass 1 with the values `v`, then pass 2 by `row` (row i from x and t) on every row,
    /// or on the rows of `rows` only, y then holding those rows in that order, pass 1 then
    /// on the nodes those rows read only. A row of pass 2 reads x and t, never another
    /// row's result, and t at a node is a function of x alone, so a row's bits do not
    /// depend on which other rows or nodes are computed.
    fn product_with<T: Stored, F>(
        &self,
        v: &Values<'_, T, D>,
        x: &[f64],
        y: &mut [f64],
        rows: Option<&RowSubset>,
        row: F,
    ) where
        F: Fn(usize, &[Vector<D>], &[f64]) -> Vector<D> + Sync,
    {
        assert_eq!(x.len(), self.rows * D, "x has the operator's size");
        let out_rows = rows.map_or(self.rows, |r| r.rows.len());
        assert_eq!(
            y.len(),
            out_rows * D,
            "y has one entry per unknown of the rows"
        );
        assert_eq!(v.pos.len(), self.rows, "the operator is built");
        let (xs, _) = x.as_chunks::<D>();
        let nodes = v.lambda.len();
        // The size of the problem (A's entries) decides, for A and Â alike.
        let parallel = self.shear.col.len() >= PARALLEL_ENTRIES;
        let t: Vec<f64> = match rows {
            None if parallel => (0..nodes)
                .into_par_iter()
                .with_min_len(4 * TASK_ROWS)
                .map(|m| self.scaled_c_transpose(v, m, xs))
                .collect(),
            None => (0..nodes)
                .map(|m| self.scaled_c_transpose(v, m, xs))
                .collect(),
            Some(subset) => {
                assert_eq!(subset.node_count, nodes, "the subset is of this operator");
                let at = |&m: &u32| self.scaled_c_transpose(v, m as usize, xs);
                let values: Vec<f64> = if parallel {
                    subset
                        .nodes
                        .par_iter()
                        .with_min_len(4 * TASK_ROWS)
                        .map(at)
                        .collect()
                } else {
                    subset.nodes.iter().map(at).collect()
                };
                // The nodes no row of the subset reads stay 0 (never read).
                let mut t = vec![0.0; nodes];
                for (&m, &value) in subset.nodes.iter().zip(&values) {
                    t[m as usize] = value;
                }
                t
            }
        };
        let (ys, _) = y.as_chunks_mut::<D>();
        let row_of = |k: usize| rows.map_or(k, |r| r.rows[k] as usize);
        if parallel {
            ys.par_iter_mut()
                .with_min_len(TASK_ROWS)
                .enumerate()
                .for_each(|(k, yk)| *yk = row(row_of(k), xs, &t));
        } else {
            for (k, yk) in ys.iter_mut().enumerate() {
                *yk = row(row_of(k), xs, &t);
            }
        }
    }

    /// Â x (the cycle's operator, see [`LinearOperator::apply_for_preconditioner`]) on every
    /// row or on `rows` only.
    fn preconditioner_product(&self, x: &[f64], y: &mut [f64], rows: Option<&RowSubset>) {
        let shear = self.own_cycle_shear();
        match (&self.cycle_shear, &self.single) {
            (Some(CycleShear::Shared(sh)), Some(v)) => {
                self.short_product(&v.values(&[], &[]), &sh.coef, x, y, rows)
            }
            (Some(CycleShear::Shared(sh)), None) => {
                let v = self.values_parts(&sh.diag, &[], &[], &[]);
                self.short_product(&v, &sh.coef, x, y, rows)
            }
            (_, Some(v)) => self.product(&v.values(&shear.start, &shear.col), x, y, rows),
            (_, None) => self.product(&self.values_with(shear), x, y, rows),
        }
    }

    /// The rows `rows` (local fluid rows) with the nodes their pass 2 reads t at: each row
    /// itself and the nodes of its C list (fluid rows and wall nodes), increasing. What
    /// [`Self::apply_rows`] multiplies by; built once per operator build.
    pub fn row_subset(&self, rows: Vec<u32>) -> RowSubset {
        let nodes = self.lambda.len();
        let mut read = vec![false; nodes];
        for &i in &rows {
            let i = i as usize;
            read[i] = true;
            for &m in &self.c_node[self.c_start[i]..self.c_start[i + 1]] {
                read[m as usize] = true;
            }
        }
        let nodes_read = (0..nodes as u32).filter(|&m| read[m as usize]).collect();
        RowSubset {
            rows,
            nodes: nodes_read,
            node_count: nodes,
        }
    }

    /// y = A x on the rows of `rows` only, y holding them in that order (D entries per
    /// row), each row the bits [`LinearOperator::apply`] gives it, pass 1 on the nodes
    /// those rows read only. For a rank's operator over its owned and ghost rows
    /// (`parallel::distributed`): a ghost row is incomplete and would be thrown away, and
    /// the ghosts are ~30–45 % of the rows of a small piece, so computing them cost that
    /// much of every product; pass 1 at the nodes no owned row reads (the ghost layer
    /// beyond h_p of the owned rows, the walls far from them) was as dear again
    /// (docs/parallel.md, "Cost on the ranks against one process", session 15).
    pub fn apply_rows(&self, rows: &RowSubset, x: &[f64], y: &mut [f64]) {
        self.product(&self.values(), x, y, Some(rows))
    }

    /// [`Self::apply_rows`] with the cycle's operator Â.
    pub fn apply_rows_for_preconditioner(&self, rows: &RowSubset, x: &[f64], y: &mut [f64]) {
        self.preconditioner_product(x, y, Some(rows))
    }
}

/// Some rows of a [`PairOperator`] and the nodes of pass 1 they read
/// ([`PairOperator::row_subset`]): a product on those rows computes t at those nodes only.
#[derive(Debug, Clone, Default)]
pub struct RowSubset {
    rows: Vec<u32>,
    nodes: Vec<u32>,
    /// The operator's node count (a subset of another operator is refused).
    node_count: usize,
}

impl RowSubset {
    /// The rows, in the order a product on them returns them.
    pub fn rows(&self) -> &[u32] {
        &self.rows
    }

    /// The nodes pass 1 computes, increasing.
    pub fn nodes(&self) -> &[u32] {
        &self.nodes
    }
}

impl<const D: usize> LinearOperator for PairOperator<D> {
    fn size(&self) -> usize {
        self.rows * D
    }

    fn apply(&self, x: &[f64], y: &mut [f64]) {
        self.product(&self.values(), x, y, None)
    }

    /// Â x: the f32 values if the operator keeps them ([`Self::set_cycle_precision`]).
    /// Â x: with K̂_μ if the operator keeps it ([`Self::set_cycle_viscosity_radius`]), with
    /// the f32 values if it keeps them ([`Self::set_cycle_precision`]).
    fn apply_for_preconditioner(&self, x: &[f64], y: &mut [f64]) {
        self.preconditioner_product(x, y, None)
    }

    fn diagonal_for_preconditioner(&self) -> Option<Vec<f64>> {
        self.cycle_shear.as_ref()?;
        let blocks = self.cycle_block_diagonal();
        Some(
            blocks
                .iter()
                .flat_map(|b| (0..D).map(move |r| b[r][r]))
                .collect(),
        )
    }
}

/// Whether every index the AVX2 kernel forms (row · D + component) fits its i32 lanes.
fn gather_indices_fit<const D: usize>(rows: usize) -> bool {
    rows.saturating_mul(D) <= i32::MAX as usize
}

/// d − period · round(d / period), the nearest image along a periodic axis, with
/// `Domain::separation`'s shortcut: for the pairs within half a period (nearly all) round
/// gives ±0 and the result is d + 0, the same bits without the call to `round`, which the
/// baseline x86-64 target makes a libm call (14 % of a fully periodic 3D run's profile).
#[inline(always)]
pub fn nearest_image(d: f64, period: f64) -> f64 {
    let q = d / period;
    if q.abs() < 0.5 {
        d + 0.0
    } else {
        d - period * q.round()
    }
}

/// x_j − x_i under the periodic axes (the formula of `Domain::separation`, so the same bits).
#[inline(always)]
fn separation<const D: usize, const WRAP: bool>(
    a: &Vector<D>,
    b: &Vector<D>,
    period: &[f64; D],
) -> Vector<D> {
    std::array::from_fn(|k| {
        let mut d = b[k] - a[k];
        if WRAP && period[k] > 0.0 {
            d = nearest_image(d, period[k]);
        }
        d
    })
}

/// −Σ_j g_ij dx_ij (dx_ij·x_j) of row i, portable. Two partial sums, alternating, so
/// consecutive neighbours do not wait on each other's additions.
#[inline(always)]
fn shear_row<T: Stored, const D: usize, const WRAP: bool>(
    col: &[u32],
    coef: &[T],
    pos: &[[T; D]],
    xs: &[Vector<D>],
    i: usize,
    period: &[f64; D],
) -> Vector<D> {
    let wide = |p: &[T; D]| -> Vector<D> { std::array::from_fn(|k| p[k].get()) };
    let pi = wide(&pos[i]);
    let mut acc = [[0.0; D]; 2];
    let term = |acc: &mut Vector<D>, j: u32, g: T| {
        let j = j as usize;
        let dx = separation::<D, WRAP>(&pi, &wide(&pos[j]), period);
        let s = g.get() * vecd::dot(&dx, &xs[j]);
        for k in 0..D {
            acc[k] -= s * dx[k];
        }
    };
    let (c2, c_rest) = col.as_chunks::<2>();
    let (g2, g_rest) = coef.as_chunks::<2>();
    for (c, g) in c2.iter().zip(g2) {
        term(&mut acc[0], c[0], g[0]);
        term(&mut acc[1], c[1], g[1]);
    }
    for (&c, &g) in c_rest.iter().zip(g_rest) {
        term(&mut acc[0], c, g);
    }
    std::array::from_fn(|k| acc[0][k] + acc[1][k])
}

/// Σ_e (C[i,m] t_m − g_e dx_im (dx_im·x_m)) over row i's C list, portable, in list order
/// (the K̂_μ term only for fluid nodes with g_e ≠ 0).
#[inline(always)]
fn short_row<T: Stored, const D: usize, const WRAP: bool>(
    list: ShortList<'_, T, D>,
    pos: &[[T; D]],
    xs: &[Vector<D>],
    t: &[f64],
    i: usize,
    period: &[f64; D],
) -> Vector<D> {
    let wide = |p: &[T; D]| -> Vector<D> { std::array::from_fn(|k| p[k].get()) };
    let pi = wide(&pos[i]);
    let mut acc = [0.0; D];
    for ((&m, c), &g) in list.node.iter().zip(list.c_vec).zip(list.coef) {
        let m = m as usize;
        axpy_stored(&mut acc, t[m], c);
        if g != 0.0 && m < list.rows {
            let dx = separation::<D, WRAP>(&pi, &wide(&pos[m]), period);
            let s = f64::from(g) * vecd::dot(&dx, &xs[m]);
            for k in 0..D {
                acc[k] -= s * dx[k];
            }
        }
    }
    acc
}

#[cfg(target_arch = "x86_64")]
mod avx2 {
    use super::{nearest_image, ShortList};
    use crate::vecd::Vector;
    use std::arch::x86_64::*;

    /// −Σ_j g_ij dx_ij (dx_ij·x_j) of row i, four neighbours per step: their positions and x
    /// gathered one component at a time (index j·D + k), dx, the dot product and the update
    /// in FMA, one accumulator per component; the four lanes are summed at the end, then
    /// the last (< 4) neighbours are added one by one.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA; every `col` must be < `pos.len()` = `xs.len()`, and
    /// `pos.len() · D` must fit an i32.
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn shear_row<const D: usize, const WRAP: bool>(
        col: &[u32],
        coef: &[f64],
        pos: &[Vector<D>],
        xs: &[Vector<D>],
        i: usize,
        period: &[f64; D],
    ) -> Vector<D> {
        let pi = &pos[i];
        let pbase = pos.as_ptr().cast::<f64>();
        let xbase = xs.as_ptr().cast::<f64>();
        let mut acc = [_mm256_setzero_pd(); D];
        let pi_v: [__m256d; D] = std::array::from_fn(|k| _mm256_set1_pd(pi[k]));
        // Periodic axes only (a zero period marks the others).
        let len_v: [__m256d; D] = std::array::from_fn(|k| _mm256_set1_pd(period[k]));
        let (c4, c_rest) = col.as_chunks::<4>();
        let (g4, g_rest) = coef.as_chunks::<4>();
        for (c, g) in c4.iter().zip(g4) {
            // SAFETY: `c` holds four u32 (16 bytes), read unaligned.
            let j = _mm_loadu_si128(c.as_ptr().cast());
            let idx = match D {
                2 => _mm_add_epi32(j, j),
                3 => _mm_add_epi32(_mm_add_epi32(j, j), j),
                _ => _mm_mullo_epi32(j, _mm_set1_epi32(D as i32)),
            };
            let mut dot = _mm256_setzero_pd();
            let mut dx = [_mm256_setzero_pd(); D];
            for k in 0..D {
                // SAFETY: j·D + k < pos.len()·D, inside both arrays (caller's contract).
                let pk = _mm256_i32gather_pd::<8>(pbase.add(k), idx);
                let xk = _mm256_i32gather_pd::<8>(xbase.add(k), idx);
                let mut d = _mm256_sub_pd(pk, pi_v[k]);
                if WRAP && period[k] > 0.0 {
                    // d −= L round(d / L); lanes are never exactly half a period apart.
                    let q = _mm256_round_pd::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
                        _mm256_div_pd(d, len_v[k]),
                    );
                    d = _mm256_fnmadd_pd(len_v[k], q, d);
                }
                dx[k] = d;
                dot = _mm256_fmadd_pd(d, xk, dot);
            }
            let s = _mm256_mul_pd(_mm256_loadu_pd(g.as_ptr()), dot);
            for k in 0..D {
                acc[k] = _mm256_fnmadd_pd(s, dx[k], acc[k]);
            }
        }
        let mut out: Vector<D> = std::array::from_fn(|k| hsum(acc[k]));
        for (&c, &g) in c_rest.iter().zip(g_rest) {
            let c = c as usize;
            let mut dx = [0.0; D];
            let mut dot = 0.0;
            for k in 0..D {
                let mut d = pos[c][k] - pi[k];
                if WRAP && period[k] > 0.0 {
                    d = nearest_image(d, period[k]);
                }
                dx[k] = d;
                dot += d * xs[c][k];
            }
            let s = g * dot;
            for k in 0..D {
                out[k] -= s * dx[k];
            }
        }
        out
    }

    /// [`shear_row`] for positions and coefficients stored in f32: the same steps in f64,
    /// with the four positions of a component gathered as f32 and widened (exactly), the
    /// four coefficients loaded as f32 and widened.
    ///
    /// # Safety
    /// As [`shear_row`].
    #[target_feature(enable = "avx2,fma")]
    pub unsafe fn shear_row_single<const D: usize, const WRAP: bool>(
        col: &[u32],
        coef: &[f32],
        pos: &[[f32; D]],
        xs: &[Vector<D>],
        i: usize,
        period: &[f64; D],
    ) -> Vector<D> {
        let pi: Vector<D> = std::array::from_fn(|k| f64::from(pos[i][k]));
        let pbase = pos.as_ptr().cast::<f32>();
        let xbase = xs.as_ptr().cast::<f64>();
        let mut acc = [_mm256_setzero_pd(); D];
        let pi_v: [__m256d; D] = std::array::from_fn(|k| _mm256_set1_pd(pi[k]));
        let len_v: [__m256d; D] = std::array::from_fn(|k| _mm256_set1_pd(period[k]));
        let (c4, c_rest) = col.as_chunks::<4>();
        let (g4, g_rest) = coef.as_chunks::<4>();
        for (c, g) in c4.iter().zip(g4) {
            // SAFETY: `c` holds four u32 (16 bytes), read unaligned.
            let j = _mm_loadu_si128(c.as_ptr().cast());
            let idx = match D {
                2 => _mm_add_epi32(j, j),
                3 => _mm_add_epi32(_mm_add_epi32(j, j), j),
                _ => _mm_mullo_epi32(j, _mm_set1_epi32(D as i32)),
            };
            let mut dot = _mm256_setzero_pd();
            let mut dx = [_mm256_setzero_pd(); D];
            for k in 0..D {
                // SAFETY: j·D + k < pos.len()·D, inside both arrays (caller's contract).
                let pk = _mm256_cvtps_pd(_mm_i32gather_ps::<4>(pbase.add(k), idx));
                let xk = _mm256_i32gather_pd::<8>(xbase.add(k), idx);
                let mut d = _mm256_sub_pd(pk, pi_v[k]);
                if WRAP && period[k] > 0.0 {
                    let q = _mm256_round_pd::<{ _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC }>(
                        _mm256_div_pd(d, len_v[k]),
                    );
                    d = _mm256_fnmadd_pd(len_v[k], q, d);
                }
                dx[k] = d;
                dot = _mm256_fmadd_pd(d, xk, dot);
            }
            // SAFETY: `g` holds four f32 (16 bytes), read unaligned.
            let g = _mm256_cvtps_pd(_mm_loadu_ps(g.as_ptr()));
            let s = _mm256_mul_pd(g, dot);
            for k in 0..D {
                acc[k] = _mm256_fnmadd_pd(s, dx[k], acc[k]);
            }
        }
        let mut out: Vector<D> = std::array::from_fn(|k| hsum(acc[k]));
        for (&c, &g) in c_rest.iter().zip(g_rest) {
            let c = c as usize;
            let mut dx = [0.0; D];
            let mut dot = 0.0;
            for k in 0..D {
                let mut d = f64::from(pos[c][k]) - pi[k];
                if WRAP && period[k] > 0.0 {
                    d = nearest_image(d, period[k]);
                }
                dx[k] = d;
                dot += d * xs[c][k];
            }
            let s = f64::from(g) * dot;
            for k in 0..D {
                out[k] -= s * dx[k];
            }
        }
        out
    }

    /// Four lanes of f64 values at `base` + `idx` (in f64 units).
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn gather_f64(base: *const f64, idx: __m128i) -> __m256d {
        // SAFETY: the caller's indices are inside the array.
        unsafe { _mm256_i32gather_pd::<8>(base, idx) }
    }

    /// Four lanes of f32 values at `base` + `idx` (in f32 units), widened exactly.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn gather_f32(base: *const f32, idx: __m128i) -> __m256d {
        // SAFETY: the caller's indices are inside the array.
        unsafe { _mm256_cvtps_pd(_mm_i32gather_ps::<4>(base, idx)) }
    }

    /// Four consecutive f64 values.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn load_f64(p: *const f64) -> __m256d {
        // SAFETY: the caller's four values are inside the array.
        unsafe { _mm256_loadu_pd(p) }
    }

    /// Four consecutive f32 values, widened exactly.
    #[target_feature(enable = "avx2,fma")]
    #[inline]
    unsafe fn load_f32(p: *const f32) -> __m256d {
        // SAFETY: the caller's four values are inside the array.
        unsafe { _mm256_cvtps_pd(_mm_loadu_ps(p)) }
    }

    /// The fused kernel of a row's C list (`super::short_row`), four entries per step, for
    /// positions and C stored as `$t` (read by `$gather` and `$load`): t_m gathered by node;
    /// a wall node (m ≥ rows) reads row i's own position and x instead (dx = 0 exactly, and
    /// its g is 0), so no lane branches. In 3D the four C[i,m] (12 consecutive values) are
    /// three plain loads multiplied by t spread to match ([t0 t0 t0 t1], [t1 t1 t2 t2],
    /// [t2 t3 t3 t3]) into three interleaved accumulators, folded to x, y, z at the end
    /// (gathering them at stride 3 cost more than the loads and permutes); other D gather
    /// the components. The lanes are summed at the end, then the last (< 4) entries added one
    /// by one.
    macro_rules! short_row_kernel {
        ($(#[$doc:meta])* $name:ident, $t:ty, $gather:ident, $load:ident) => {
            $(#[$doc])*
            ///
            /// # Safety
            /// The CPU must have AVX2 and FMA; every node must be < `t.len()`, the fluid ones
            /// (< `list.rows`) < `pos.len()` = `xs.len()`, `i` < `list.rows`, and `t.len() ·
            /// D` must fit an i32.
            #[target_feature(enable = "avx2,fma")]
            pub unsafe fn $name<const D: usize, const WRAP: bool>(
                list: ShortList<'_, $t, D>,
                pos: &[[$t; D]],
                xs: &[Vector<D>],
                t: &[f64],
                i: usize,
                period: &[f64; D],
            ) -> Vector<D> {
                let pi: Vector<D> = std::array::from_fn(|k| f64::from(pos[i][k]));
                let pbase = pos.as_ptr().cast::<$t>();
                let xbase = xs.as_ptr().cast::<f64>();
                let mut acc = [_mm256_setzero_pd(); D];
                // 3D: C Λ Cᵀ's sum in interleaved lanes (x y z x | y z x y | z x y z).
                let mut mixed = [_mm256_setzero_pd(); 3];
                let pi_v: [__m256d; D] = std::array::from_fn(|k| _mm256_set1_pd(pi[k]));
                let len_v: [__m256d; D] = std::array::from_fn(|k| _mm256_set1_pd(period[k]));
                let rows_v = _mm_set1_epi32(list.rows as i32);
                let own_v = _mm_set1_epi32(i as i32);
                let d = D as i32;
                let c_idx = _mm_setr_epi32(0, d, 2 * d, 3 * d);
                let (n4, n_rest) = list.node.as_chunks::<4>();
                let (g4, g_rest) = list.coef.as_chunks::<4>();
                let (c4, c_rest) = list.c_vec.as_chunks::<4>();
                for ((n, g), c) in n4.iter().zip(g4).zip(c4) {
                    // SAFETY: `n` holds four u32 and `g` four f32 (16 bytes each), read
                    // unaligned.
                    let m = _mm_loadu_si128(n.as_ptr().cast());
                    let tm = _mm256_i32gather_pd::<8>(t.as_ptr(), m);
                    // Signed compare: nodes fit an i32 (caller's contract).
                    let fluid = _mm_cmpgt_epi32(rows_v, m);
                    let j = _mm_blendv_epi8(own_v, m, fluid);
                    let idx = match D {
                        2 => _mm_add_epi32(j, j),
                        3 => _mm_add_epi32(_mm_add_epi32(j, j), j),
                        _ => _mm_mullo_epi32(j, _mm_set1_epi32(d)),
                    };
                    let mut dot = _mm256_setzero_pd();
                    let mut dx = [_mm256_setzero_pd(); D];
                    for k in 0..D {
                        // SAFETY: j·D + k < pos.len()·D, inside both arrays.
                        let pk = $gather(pbase.add(k), idx);
                        let xk = _mm256_i32gather_pd::<8>(xbase.add(k), idx);
                        let mut dk = _mm256_sub_pd(pk, pi_v[k]);
                        if WRAP && period[k] > 0.0 {
                            let q = _mm256_round_pd::<
                                { _MM_FROUND_TO_NEAREST_INT | _MM_FROUND_NO_EXC },
                            >(_mm256_div_pd(dk, len_v[k]));
                            dk = _mm256_fnmadd_pd(len_v[k], q, dk);
                        }
                        dx[k] = dk;
                        dot = _mm256_fmadd_pd(dk, xk, dot);
                    }
                    let s = _mm256_mul_pd(_mm256_cvtps_pd(_mm_loadu_ps(g.as_ptr())), dot);
                    let cbase = c.as_ptr().cast::<$t>();
                    if D == 3 {
                        // SAFETY: the four entries' 12 components are inside `c`.
                        let (c0, c1, c2) = ($load(cbase), $load(cbase.add(4)), $load(cbase.add(8)));
                        let t0 = _mm256_permute4x64_pd::<0x40>(tm);
                        let t1 = _mm256_permute4x64_pd::<0xA5>(tm);
                        let t2 = _mm256_permute4x64_pd::<0xFE>(tm);
                        mixed[0] = _mm256_fmadd_pd(t0, c0, mixed[0]);
                        mixed[1] = _mm256_fmadd_pd(t1, c1, mixed[1]);
                        mixed[2] = _mm256_fmadd_pd(t2, c2, mixed[2]);
                    } else {
                        for k in 0..D {
                            // SAFETY: the four entries' D components are inside `c`.
                            let ck = $gather(cbase.add(k), c_idx);
                            acc[k] = _mm256_fmadd_pd(tm, ck, acc[k]);
                        }
                    }
                    for k in 0..D {
                        acc[k] = _mm256_fnmadd_pd(s, dx[k], acc[k]);
                    }
                }
                let mut out: Vector<D> = std::array::from_fn(|k| hsum(acc[k]));
                if D == 3 {
                    let mut m = [[0.0; 4]; 3];
                    for (lanes, v) in m.iter_mut().zip(&mixed) {
                        _mm256_storeu_pd(lanes.as_mut_ptr(), *v);
                    }
                    // Lane q of vector p holds component (4p + q) mod 3.
                    out[0] += (m[0][0] + m[0][3]) + (m[1][2] + m[2][1]);
                    out[1] += (m[0][1] + m[1][0]) + (m[1][3] + m[2][2]);
                    out[2] += (m[0][2] + m[1][1]) + (m[2][0] + m[2][3]);
                }
                for ((&m, c), &g) in n_rest.iter().zip(c_rest).zip(g_rest) {
                    let m = m as usize;
                    for k in 0..D {
                        out[k] += t[m] * f64::from(c[k]);
                    }
                    if g != 0.0 && m < list.rows {
                        let mut dx = [0.0; D];
                        let mut dot = 0.0;
                        for k in 0..D {
                            let mut dk = f64::from(pos[m][k]) - pi[k];
                            if WRAP && period[k] > 0.0 {
                                dk = nearest_image(dk, period[k]);
                            }
                            dx[k] = dk;
                            dot += dk * xs[m][k];
                        }
                        let s = f64::from(g) * dot;
                        for k in 0..D {
                            out[k] -= s * dx[k];
                        }
                    }
                }
                out
            }
        };
    }

    short_row_kernel!(
        /// The fused kernel with f64 positions and C.
        short_row,
        f64,
        gather_f64,
        load_f64
    );
    short_row_kernel!(
        /// The fused kernel with f32 positions and C (`precision = "f32"`).
        short_row_single,
        f32,
        gather_f32,
        load_f32
    );

    /// (a0 + a1) + (a2 + a3), a fixed order.
    #[inline(always)]
    unsafe fn hsum(a: __m256d) -> f64 {
        let lo = _mm256_castpd256_pd128(a);
        let hi = _mm256_extractf128_pd::<1>(a);
        let pair = _mm_add_pd(_mm_unpacklo_pd(lo, hi), _mm_unpackhi_pd(lo, hi));
        _mm_cvtsd_f64(_mm_add_sd(pair, _mm_unpackhi_pd(pair, pair)))
    }
}

/// out = [0, c0, c0 + c1, …].
fn prefix_sum(counts: &[usize], out: &mut Vec<usize>) {
    out.clear();
    out.reserve(counts.len() + 1);
    let mut total = 0;
    out.push(0);
    for &c in counts {
        total += c;
        out.push(total);
    }
}

/// `vals` split into one mutable slice per row of a CSR structure with pointers `start`.
fn split_rows<'a, T>(mut vals: &'a mut [T], start: &[usize]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(start.len().saturating_sub(1));
    for w in start.windows(2) {
        let (head, tail) = vals.split_at_mut(w[1] - w[0]);
        out.push(head);
        vals = tail;
    }
    out
}
