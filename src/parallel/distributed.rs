//! One time step's linear system on N ranks (docs/parallel.md "Distributed system"): each
//! rank's owned particles and their ghosts as one local particle set, the step's pair data,
//! b and the matrix-free A built over it by the one-process code, and the product y = A x
//! on the owned rows with one halo exchange of x.
//!
//! **Why the local set is in the one-process order.** Every sum of a row of A and b runs
//! over the row's neighbour list in increasing particle index (`neighbor::Neighbors`), and
//! floating-point sums depend on their order. The one-process order is canonical: by cell,
//! and by id within a cell (`Grid::build_by_id`), a function of the positions and ids
//! alone. The local cells are laid out on the global lattice (the same origin and width;
//! the box is an exact min/max all-reduce when the case has none) and sorted the same way,
//! so the local particles are the one-process ones in the one-process relative order, and
//! every owned row sums its terms in the one-process order: the same bits, whatever order
//! the particles arrived in (migrated or not).
//!
//! **Why owned + ghosts suffice for an owned row.** Row i reads its neighbours within
//! max(h_v, h_p) (K_μ, B_i, C) and, through C Λ Cᵀ and the pressures in b, the nodes m
//! within h_p and m's own neighbours within h_p: all within 2 h_p of i, inside the ghost
//! layer of width max(2 h_p, h_v). A ghost's own row is incomplete; it is computed and
//! thrown away. The strain a ghost needs its whole list for is computed by its owner and
//! exchanged. The check binary `mph-dist-check` verifies the claim bit for bit rather than
//! trusting it.

use super::exact_cg::Reduction;
use super::exact_sum::{ExactSum, WORDS};
use super::halo::HaloPlan;
use crate::linalg::precond::{LinearOperator, Precision};
use crate::neighbor::{Domain, Grid, Neighbors};
use crate::particles::{Kind, Particles};
use crate::physics::matrix_free::{PairOperator, RowSubset};
use crate::physics::model::{FluidIndex, Model, NOT_FLUID};
use crate::physics::rheology::any_viscoplastic;
use crate::physics::{assemble_rhs, Assembly, PairKernels, State};
use mpi::collective::SystemOperation;
use mpi::traits::*;

/// Message tag of the row exchanges (the halo plan uses 1–3).
const TAG_ROWS: i32 = 4;

/// What this rank sent in one kind of exchange: exchanges, messages (one per neighbour and
/// exchange, empty ones included: every neighbour posts its receive) and bytes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Traffic {
    pub exchanges: u64,
    pub messages: u64,
    pub bytes: u64,
}

impl Traffic {
    fn add(&mut self, messages: usize, bytes: usize) {
        self.exchanges += 1;
        self.messages += messages as u64;
        self.bytes += bytes as u64;
    }
}

/// The reduction of [`super::exact_cg`] over all ranks: one `MPI_Allreduce` (sum of i64)
/// of the accumulators' words side by side, counted.
pub struct GlobalReduction<'a, C: Communicator> {
    comm: &'a C,
    /// All-reduces made, and the bytes each rank contributed to them.
    pub allreduces: u64,
    pub bytes: u64,
    words: Vec<i64>,
    total: Vec<i64>,
}

impl<'a, C: Communicator> GlobalReduction<'a, C> {
    pub fn new(comm: &'a C) -> Self {
        Self {
            comm,
            allreduces: 0,
            bytes: 0,
            words: Vec::new(),
            total: Vec::new(),
        }
    }
}

impl<C: Communicator> Reduction for GlobalReduction<'_, C> {
    fn sums(&mut self, parts: &[ExactSum], out: &mut [f64]) {
        self.words.clear();
        for p in parts {
            self.words.extend_from_slice(&p.to_words());
        }
        self.total.clear();
        self.total.resize(self.words.len(), 0);
        self.comm
            .all_reduce_into(&self.words[..], &mut self.total[..], SystemOperation::sum());
        self.allreduces += 1;
        self.bytes += (self.words.len() * 8) as u64;
        for (o, w) in out.iter_mut().zip(self.total.chunks_exact(WORDS)) {
            let w: &[i64; WORDS] = w.try_into().expect("WORDS words per sum");
            *o = ExactSum::from_words(w).value();
        }
    }
}

/// Per-particle attributes a ghost arrives with once per halo build: kind, material,
/// motion and id (all exact in f64).
const ATTRIBUTES: usize = 4;

/// A particle kind as an f64 of a message.
pub(super) fn kind_code(k: Kind) -> f64 {
    match k {
        Kind::Fluid => 0.0,
        Kind::Wall => 1.0,
    }
}

/// The kind of a received code.
pub(super) fn kind_of_code(code: f64) -> Result<Kind, String> {
    match code {
        0.0 => Ok(Kind::Fluid),
        1.0 => Ok(Kind::Wall),
        _ => Err(format!("received an unknown particle kind {code}")),
    }
}

/// The lattice of the one-process cells: the run's box, or the box of all particles on all
/// ranks (min/max are exact, so every rank gets the one-process bounds).
pub fn global_lattice<C: Communicator, const D: usize>(
    comm: &C,
    x: &[[f64; D]],
    domain: Option<&Domain<D>>,
) -> Domain<D> {
    match domain {
        Some(d) => d.clone(),
        None => {
            let mut lo = [f64::INFINITY; D];
            let mut hi = [f64::NEG_INFINITY; D];
            for x in x {
                for k in 0..D {
                    lo[k] = lo[k].min(x[k]);
                    hi[k] = hi[k].max(x[k]);
                }
            }
            let (mut glo, mut ghi) = ([0.0; D], [0.0; D]);
            comm.all_reduce_into(&lo[..], &mut glo[..], SystemOperation::min());
            comm.all_reduce_into(&hi[..], &mut ghi[..], SystemOperation::max());
            Domain {
                min: glo,
                max: ghi,
                periodic: [false; D],
            }
        }
    }
}

/// A rank's owned particles and its ghosts, in the one-process order (once
/// [`LocalSystem::build`] has sorted them).
pub struct LocalSet<const D: usize> {
    pub plan: HaloPlan,
    /// Local index of each slot of the plan (owned slots first, then the ghosts by owner).
    pub local_of_slot: Vec<u32>,
    /// The local particles.
    pub particles: Particles<D>,
    /// Whether each local particle is owned.
    pub owned: Vec<bool>,
    /// The exchanges of particle data: positions, velocities, attributes, strain.
    pub positions: Traffic,
    pub fields: Traffic,
    /// Scratch in the plan's layout.
    slots: Vec<f64>,
}

impl<const D: usize> LocalSet<D> {
    /// The local set from this rank's owned particles (`owned`, in the plan's order) and
    /// the ghosts' data received from their owners by the plan, in the plan's slot order.
    pub fn gather<C: Communicator>(
        comm: &C,
        mut plan: HaloPlan,
        owned: &Particles<D>,
    ) -> Result<Self, String> {
        let n_owned = plan.owned;
        assert_eq!(owned.len(), n_owned);
        let n = n_owned + plan.ghosts();
        let mut positions = Traffic::default();
        let mut fields = Traffic::default();
        let mut x = vec![[f64::NAN; D]; n];
        let mut u = vec![[f64::NAN; D]; n];
        let mut attr = vec![[f64::NAN; ATTRIBUTES]; n];
        for i in 0..n_owned {
            x[i] = owned.x[i];
            u[i] = owned.u[i];
            attr[i] = [
                kind_code(owned.kind[i]),
                owned.material[i] as f64,
                owned.motion[i] as f64,
                owned.id[i] as f64,
            ];
        }
        plan.exchange(comm, &mut x);
        positions.add(plan.neighbours.len(), plan_send_bytes(&plan, D));
        plan.exchange(comm, &mut u);
        fields.add(plan.neighbours.len(), plan_send_bytes(&plan, D));
        plan.exchange(comm, &mut attr);
        fields.add(plan.neighbours.len(), plan_send_bytes(&plan, ATTRIBUTES));

        // Local index = slot for now; `LocalSystem::build` sorts them into the canonical
        // order.
        let local_of_slot: Vec<u32> = (0..n as u32).collect();
        let mut particles = Particles::default();
        let mut is_owned = Vec::with_capacity(n);
        for s in 0..n {
            let a = attr[s];
            let kind = kind_of_code(a[0]).map_err(|e| format!("slot {s}: {e}"))?;
            particles.push(x[s], u[s], kind, a[1] as u16, a[2] as u16);
            *particles.id.last_mut().expect("pushed") = a[3] as u32;
            is_owned.push(s < n_owned);
        }
        for s in 0..n_owned {
            particles.strain[s] = owned.strain[s];
            particles.u_prev[s] = owned.u_prev[s];
            particles.u_prev2[s] = owned.u_prev2[s];
            particles.unwrap[s] = owned.unwrap[s];
            particles.pressure[s] = owned.pressure[s];
        }
        Ok(Self {
            plan,
            local_of_slot,
            particles,
            owned: is_owned,
            positions,
            fields,
            slots: Vec::new(),
        })
    }

    /// Overwrites the ghosts' velocities (local order) with their owners' current ones (one
    /// exchange): after the solve, for the diagnostics that read neighbours' new velocities.
    pub fn refresh_velocities<C: Communicator>(&mut self, comm: &C) {
        let n = self.local_of_slot.len();
        let mut slots: Vec<[f64; D]> = self
            .local_of_slot
            .iter()
            .map(|&l| self.particles.u[l as usize])
            .collect();
        self.plan.exchange(comm, &mut slots);
        self.fields
            .add(self.plan.neighbours.len(), plan_send_bytes(&self.plan, D));
        for s in self.plan.owned..n {
            self.particles.u[self.local_of_slot[s] as usize] = slots[s];
        }
    }

    /// Overwrites the ghosts' entries of a per-particle scalar field (local order) with
    /// their owners' values.
    pub fn refresh_scalar<C: Communicator>(&mut self, comm: &C, field: &mut [f64]) {
        let n = self.local_of_slot.len();
        self.slots.clear();
        self.slots
            .extend(self.local_of_slot.iter().map(|&l| field[l as usize]));
        let mut slots: Vec<[f64; 1]> = self.slots.iter().map(|&v| [v]).collect();
        self.plan.exchange(comm, &mut slots);
        self.fields
            .add(self.plan.neighbours.len(), plan_send_bytes(&self.plan, 1));
        for s in self.plan.owned..n {
            field[self.local_of_slot[s] as usize] = slots[s][0];
        }
    }
}

/// Bytes this rank sends per exchange of `components` f64 per particle.
fn plan_send_bytes(plan: &HaloPlan, components: usize) -> usize {
    plan.send.iter().map(|s| s.len() * components * 8).sum()
}

/// The preconditioner's copy Â of the fine operator the local `PairOperator` keeps, as one
/// process's matrix-free fine operator keeps it (`[multigrid] cycle_viscosity_radius_ratio`
/// and `precision`): the default is none (Â = A, in f64).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct CycleOperator {
    /// h_c of Â's viscous operator, if it is not A's h_v.
    pub viscosity_radius: Option<f64>,
    pub precision: Precision,
}

/// The step's system on a rank: A over the local set (owned and ghost rows), b of the owned
/// rows, and the exchange of the ghost rows of x.
pub struct LocalSystem<const D: usize> {
    pub grid: Grid<D>,
    pub nbrs: Neighbors<D>,
    pub pairs: PairKernels<D>,
    pub fluid: FluidIndex,
    pub op: PairOperator<D>,
    /// Local rows of the owned fluid particles, increasing (= their one-process order).
    pub owned_rows: Vec<u32>,
    /// The owned rows with the nodes of the product's pass 1 they read: what the products
    /// on the owned rows compute.
    owned_subset: RowSubset,
    /// b of the owned rows.
    pub rhs: Vec<f64>,
    /// Per neighbour rank: the local rows it needs from this one, and the local rows its
    /// values go to, both in the plan's order of the particles.
    send_rows: Vec<Vec<u32>>,
    recv_rows: Vec<Vec<u32>>,
    neighbours: Vec<i32>,
    send_buffer: Vec<Vec<f64>>,
    recv_buffer: Vec<Vec<f64>>,
    /// x on the local rows.
    xl: Vec<f64>,
    /// The exchanges of x, one per product.
    pub rows_traffic: Traffic,
}

impl<const D: usize> LocalSystem<D> {
    /// Builds the step's lists, strain, pair data, b and A over `set` (which gets its
    /// strain: the owners' values on the ghosts). `domain` is the run's box, if any.
    pub fn build<C: Communicator>(
        comm: &C,
        set: &mut LocalSet<D>,
        model: &Model<D>,
        domain: Option<&Domain<D>>,
    ) -> Result<Self, String> {
        Self::build_with_cycle(comm, set, model, domain, CycleOperator::default())
    }

    /// [`Self::build`] with the operator also keeping the preconditioner's copy `cycle`
    /// (what [`Self::apply_for_preconditioner`] multiplies by).
    pub fn build_with_cycle<C: Communicator>(
        comm: &C,
        set: &mut LocalSet<D>,
        model: &Model<D>,
        domain: Option<&Domain<D>>,
        cycle: CycleOperator,
    ) -> Result<Self, String> {
        if model.surface.is_some() {
            return Err(
                "surface tension is not distributed yet (its normals need a second \
                        ghost layer): run this case on one process"
                    .into(),
            );
        }
        if any_viscoplastic(model) {
            return Err(
                "viscoplastic materials are not distributed yet (their lagged \
                        viscosity needs the ghosts' pressures): run this case on one process"
                    .into(),
            );
        }
        let n_owned = set.plan.owned;
        let owned_x = &set.particles.x[..n_owned];
        let lattice = global_lattice(comm, owned_x, domain);
        let rc = model.coupling_radius();
        let mut grid = Grid::default();
        // The canonical order (by cell of the global lattice, by id within a cell): the
        // one-process order of these particles.
        let order = grid
            .build_by_id(&set.particles.x, &set.particles.id, rc, Some(&lattice))
            .map_err(|e| e.message);
        // A failure of this rank's sort is agreed on before the strain's exchange below,
        // which the other ranks would otherwise wait in.
        let order = super::status::agree_in_step(comm, order, "the sort of the local set")?;
        if order.iter().enumerate().any(|(i, &o)| o as usize != i) {
            set.particles.permute(order);
            let was_owned = std::mem::take(&mut set.owned);
            set.owned = order.iter().map(|&o| was_owned[o as usize]).collect();
            // Slot s held local index l = local_of_slot[s]; l is now at new index inverse[l].
            let mut inverse = vec![0u32; order.len()];
            for (i, &o) in order.iter().enumerate() {
                inverse[o as usize] = i as u32;
            }
            for l in &mut set.local_of_slot {
                *l = inverse[*l as usize];
            }
        }
        let p = &mut set.particles;
        let mut nbrs = Neighbors::default();
        // The local systems assemble rows (2D), which read the unit vectors many times.
        nbrs.set_keep_unit_vectors(true);
        let cutoff = super::decomposition::list_cutoff(model, &p.kind);
        nbrs.build(&grid, &p.x, domain, cutoff, model.kp.radius);
        let mut pairs = PairKernels::default();
        pairs.build(model, &nbrs, &p.x);
        // Strain: the owners' (from complete lists), exchanged onto the ghosts.
        crate::physics::operators::strain(model, &nbrs, &mut p.strain);
        let mut strain = std::mem::take(&mut p.strain);
        set.refresh_scalar(comm, &mut strain);
        let p = &mut set.particles;
        p.strain = strain;

        let mut fluid = FluidIndex::default();
        fluid.build(p);
        let state = State {
            model,
            particles: p,
            nbrs: &nbrs,
            pairs: &pairs,
        };
        let mut assembly = Assembly::default();
        assemble_rhs(&state, &fluid, &mut assembly);
        // Configured before the build, in the order one process's fine operator is.
        let mut op = PairOperator::default();
        op.set_cycle_precision(cycle.precision);
        op.set_cycle_viscosity_radius(cycle.viscosity_radius);
        op.rebuild(&state, &fluid, domain);
        let owned_rows: Vec<u32> = (0..fluid.rows() as u32)
            .filter(|&r| set.owned[fluid.particle[r as usize] as usize])
            .collect();
        let rhs: Vec<f64> = owned_rows
            .iter()
            .flat_map(|&r| {
                assembly.rhs[r as usize * D..r as usize * D + D]
                    .iter()
                    .copied()
            })
            .collect();

        // The row exchange: the fluid particles of the plan's lists, in the plan's order (the
        // same filter on both sides keeps the two ends of every message in step).
        let row_of_slot = |s: usize| fluid.row_of[set.local_of_slot[s] as usize];
        let send_rows: Vec<Vec<u32>> = set
            .plan
            .send
            .iter()
            .map(|slots| {
                slots
                    .iter()
                    .map(|&s| row_of_slot(s as usize))
                    .filter(|&r| r != NOT_FLUID)
                    .collect()
            })
            .collect();
        let recv_rows: Vec<Vec<u32>> = set
            .plan
            .recv
            .iter()
            .map(|slots| {
                slots
                    .clone()
                    .map(row_of_slot)
                    .filter(|&r| r != NOT_FLUID)
                    .collect()
            })
            .collect();
        let neighbours = set.plan.neighbours.clone();
        let rows = fluid.rows();
        let owned_subset = op.row_subset(owned_rows.clone());
        Ok(Self {
            grid,
            nbrs,
            pairs,
            send_buffer: vec![Vec::new(); neighbours.len()],
            recv_buffer: recv_rows.iter().map(|r| vec![0.0; r.len() * D]).collect(),
            send_rows,
            recv_rows,
            neighbours,
            fluid,
            op,
            owned_subset,
            owned_rows,
            rhs,
            xl: vec![0.0; rows * D],
            rows_traffic: Traffic::default(),
        })
    }

    /// Unknowns of this rank (D per owned fluid row).
    pub fn size(&self) -> usize {
        self.owned_rows.len() * D
    }

    /// The diagonal blocks of A on the owned rows.
    pub fn owned_block_diagonal(&self) -> Vec<[[f64; D]; D]> {
        let all = self.op.block_diagonal();
        self.owned_rows.iter().map(|&r| all[r as usize]).collect()
    }

    /// y = A x on the owned rows: the ghost rows of x from their owners (one exchange), then
    /// the product's rows of the owned particles only.
    pub fn apply<C: Communicator>(&mut self, comm: &C, x: &[f64], y: &mut [f64]) {
        assert_eq!(y.len(), self.size());
        self.exchange_x(comm, x);
        // The owned rows only: a ghost row is incomplete (its list is cut by the layer).
        self.op.apply_rows(&self.owned_subset, &self.xl, y);
    }

    /// y = Â x on the owned rows (Â the preconditioner's copy of A, see [`CycleOperator`]):
    /// one exchange of x's ghost rows, as [`Self::apply`]. Â reaches no further than A.
    pub fn apply_for_preconditioner<C: Communicator>(
        &mut self,
        comm: &C,
        x: &[f64],
        y: &mut [f64],
    ) {
        assert_eq!(y.len(), self.size());
        self.exchange_x(comm, x);
        self.op
            .apply_rows_for_preconditioner(&self.owned_subset, &self.xl, y);
    }

    /// The scalar diagonal of Â on the owned rows (D per row): what one process's
    /// `FineLevel::diagonal` gives the cycle's smoother.
    pub fn owned_cycle_diagonal(&self) -> Vec<f64> {
        let rows = |d: Vec<f64>| -> Vec<f64> {
            self.owned_rows
                .iter()
                .flat_map(|&r| d[r as usize * D..r as usize * D + D].to_vec())
                .collect()
        };
        match self.op.diagonal_for_preconditioner() {
            Some(d) => rows(d),
            None => self
                .owned_block_diagonal()
                .iter()
                .flat_map(|b| (0..D).map(move |c| b[c][c]))
                .collect(),
        }
    }

    /// x on every local row (owned rows from `x`, ghost rows from their owners: one
    /// exchange), for a product by another operator over the local rows (the distributed
    /// multigrid multiplies by the assembled owned rows).
    pub fn local_x<C: Communicator>(&mut self, comm: &C, x: &[f64]) -> &[f64] {
        self.exchange_x(comm, x);
        &self.xl
    }

    /// The row exchange's lists: the neighbour ranks, and per neighbour the local rows sent
    /// to it and the local rows its values fill, in message order (what another exchange
    /// of per-row data, such as the rows of a prolongator, follows).
    pub fn row_exchange(&self) -> (&[i32], &[Vec<u32>], &[Vec<u32>]) {
        (&self.neighbours, &self.send_rows, &self.recv_rows)
    }

    /// Fills `xl` on the owned rows from `x` and on the ghost rows from their owners.
    fn exchange_x<C: Communicator>(&mut self, comm: &C, x: &[f64]) {
        assert_eq!(x.len(), self.size());
        for (k, &r) in self.owned_rows.iter().enumerate() {
            let r = r as usize;
            self.xl[r * D..r * D + D].copy_from_slice(&x[k * D..k * D + D]);
        }
        for (buf, rows) in self.send_buffer.iter_mut().zip(&self.send_rows) {
            buf.clear();
            for &r in rows {
                let r = r as usize;
                buf.extend_from_slice(&self.xl[r * D..r * D + D]);
            }
        }
        let n = self.neighbours.len();
        let (neighbours, sends) = (&self.neighbours, &self.send_buffer);
        mpi::request::multiple_scope(2 * n, |scope, reqs| {
            for (buf, &r) in self.recv_buffer.iter_mut().zip(neighbours) {
                let p = comm.process_at_rank(r);
                reqs.add(p.immediate_receive_into_with_tag(scope, &mut buf[..], TAG_ROWS));
            }
            for (buf, &r) in sends.iter().zip(neighbours) {
                let p = comm.process_at_rank(r);
                reqs.add(p.immediate_send_with_tag(scope, &buf[..], TAG_ROWS));
            }
            let mut done = Vec::with_capacity(2 * n);
            reqs.wait_all(&mut done);
        });
        let sent: usize = self.send_buffer.iter().map(|b| b.len() * 8).sum();
        self.rows_traffic.add(n, sent);
        for (buf, rows) in self.recv_buffer.iter().zip(&self.recv_rows) {
            for (k, &r) in rows.iter().enumerate() {
                let r = r as usize;
                self.xl[r * D..r * D + D].copy_from_slice(&buf[k * D..k * D + D]);
            }
        }
    }

    /// Ghost fluid rows this rank receives per product.
    pub fn ghost_rows(&self) -> usize {
        self.recv_rows.iter().map(Vec::len).sum()
    }
}
