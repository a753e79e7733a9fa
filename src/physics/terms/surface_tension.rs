//! Surface tension with wetting: a potential energy of the positions from the particles'
//! attraction (docs/method.md §4.4), with the force −∇E applied explicitly in u*, like the κ
//! term.
//!
//! Every particle i (fluid and wall) measures, over the others within the attraction radius
//! h_a, with pair weights r_ij = R[material i][material j] (the wetting ratios):
//!
//!   n^a_i = Σ_j r_ij w_a(r_ij),  w_a(r) = (15 l^d / π) h_a^−d (r/h_a)(1 − r/h_a)²
//!   g_i   = (h_a / R2) Σ_j r_ij w_g(r_ij) x_ij,  w_g = w(·, h_a), x_ij = x_j − x_i
//!
//! n^a falls short of its lattice value N0a near a free surface and g (≈ 0 in the bulk)
//! points into the liquid there. The energy
//!
//!   E_s = Σ_i (V / l) A_i [ ½ min(n^a_i − N0a, 0)² + ½ K² |g_i|² ]
//!
//! is, per unit area of a flat surface, (h_a/l) A (I_N + K² I_X) = σ with the coefficient
//! A = σ / ((h_a/l)(I_N + K² I_X)) of the material's surface tension σ. Its gradient, written
//! out in [`SurfaceTension::force_at`], holds for any σ and any (even unsymmetric) ratios;
//! tests/integration/physics_terms.rs checks it against finite differences.
//!
//! Walls take part in n^a and g (a wetting wall attracts the liquid) but their force is not
//! used: their motion is prescribed. The sums read the neighbour lists, so every particle's
//! list must reach h_a: [`crate::physics::Model::coupling_radius`] and
//! [`crate::physics::Model::wall_list_radius`] see to that when surface tension is on.

use super::{Potential, State};
use crate::kernel::{for_each_lattice_distance, Kernel};
use crate::vecd::{self, Vector};
use rayon::prelude::*;
use std::f64::consts::PI;

/// The reference code's constants of the flat-surface integrals, per dimension: K (weight of
/// the first moment), I_N = ½∫₀¹ D(ζ)² dζ, I_X = ½∫₀¹ G(ζ)² dζ. They are coarse Riemann sums
/// of the continuum integrals (the exact values are 0.025302, 0.230176 in 2D and 0.022047,
/// 0.238254 in 3D), so the realised tension is 1–2 % above the nominal σ; kept to reproduce
/// the reference runs.
pub fn reference_constants(dim: usize) -> (f64, f64, f64) {
    match dim {
        2 => (0.350778153, 0.024679383, 0.226126699),
        _ => (0.326976006, 0.021425779, 0.233977488),
    }
}

/// The contact angle (degrees) of a wetting ratio r between a liquid and a wall of equal σ:
/// cos θ = 1 − 2(1 − r)² (docs/method.md §4.4). It is the Young–Dupré angle of this energy
/// for a flat interface on the lattice exactly: the deficits there are (1 − r) times a free
/// surface's, so σ_SL = 2σ(1 − r)² (tests/integration/surface_tension.rs).
pub fn law_contact_angle(ratio: f64) -> f64 {
    (1.0 - 2.0 * (1.0 - ratio).powi(2)).acos().to_degrees()
}

/// The ratio of [`law_contact_angle`] θ (degrees, in [0, 180]): 1 − r = sin(θ/2).
pub fn law_ratio(angle: f64) -> f64 {
    1.0 - (0.5 * angle.to_radians()).sin()
}

/// The constants of surface tension in a run: the attraction kernels, the lattice value
/// N0a, the coefficient A of each material and the wetting ratios between materials.
#[derive(Debug, Clone, PartialEq)]
pub struct SurfaceModel {
    /// Attraction radius h_a (m).
    pub radius: f64,
    /// l: the energy is (V / l) A [...] per particle.
    spacing: f64,
    /// 15 l^d / (π h_a^d), the prefactor of w_a.
    wa_coef: f64,
    /// w_g = w(·, h_a), the kernel of the first moment.
    wg: Kernel,
    /// N0a = Σ_{lattice offsets ≠ 0} w_a(r).
    pub n0a: f64,
    /// R2 = (1/V)∫ w_g x₁² dV: h_a²/10 in 2D, 2h_a²/21 in 3D.
    r2: f64,
    /// K².
    k2: f64,
    /// A of each material (N/m): zero without surface tension.
    pub coefficient: Vec<f64>,
    /// R[a · n + b]: the weight of a material-b neighbour in a material-a particle's sums.
    ratio: Vec<f64>,
}

impl SurfaceModel {
    /// `sigma`: the surface tension of each material (N/m); `ratio(a, b)`: the wetting ratio
    /// of materials a and b (1 for a material with itself).
    pub fn new(
        dim: usize,
        spacing: f64,
        radius_ratio: f64,
        sigma: &[f64],
        ratio: impl Fn(usize, usize) -> f64,
    ) -> Self {
        let h = radius_ratio * spacing;
        let wa_coef = 15.0 * spacing.powi(dim as i32) / (PI * h.powi(dim as i32));
        let (k, i_n, i_x) = reference_constants(dim);
        let n = sigma.len();
        let mut model = Self {
            radius: h,
            spacing,
            wa_coef,
            wg: Kernel::new(dim, spacing, h),
            n0a: 0.0,
            r2: if dim == 2 {
                h * h / 10.0
            } else {
                2.0 * h * h / 21.0
            },
            k2: k * k,
            coefficient: sigma
                .iter()
                .map(|s| s / (radius_ratio * (i_n + k * k * i_x)))
                .collect(),
            ratio: (0..n * n).map(|ab| ratio(ab / n, ab % n)).collect(),
        };
        let mut n0a = 0.0;
        for_each_lattice_distance(dim, spacing, h, |r| n0a += model.wa(r));
        model.n0a = n0a;
        model
    }

    /// w_a(r), zero beyond h_a.
    #[inline]
    pub fn wa(&self, r: f64) -> f64 {
        let s = r / self.radius;
        if s < 1.0 {
            self.wa_coef * s * (1.0 - s) * (1.0 - s)
        } else {
            0.0
        }
    }

    /// w_a'(r) = dw_a/dr: positive below h_a/3 (close pairs repel), negative beyond.
    #[inline]
    pub fn dwa(&self, r: f64) -> f64 {
        let s = r / self.radius;
        if s < 1.0 {
            self.wa_coef * (1.0 - s) * (1.0 - 3.0 * s) / self.radius
        } else {
            0.0
        }
    }

    /// The wetting ratio R[a][b].
    #[inline]
    pub fn ratio(&self, a: usize, b: usize) -> f64 {
        self.ratio[a * self.coefficient.len() + b]
    }
}

/// The per-particle fields the energy and force are made of.
struct Fields<const D: usize> {
    /// min(n^a − N0a, 0).
    deficit: Vec<f64>,
    /// g.
    moment: Vec<Vector<D>>,
}

#[derive(Debug, Clone, Copy, Default)]
pub struct SurfaceTension;

impl SurfaceTension {
    /// min(n^a_i − N0a, 0) and g_i of every particle.
    fn fields<const D: usize>(&self, s: &State<D>, a: &SurfaceModel) -> Fields<D> {
        let (p, nbrs) = (s.particles, s.nbrs);
        let scale = a.radius / a.r2;
        let (deficit, moment) = (0..p.len())
            .into_par_iter()
            .map(|i| {
                let mi = p.material[i] as usize;
                let (mut n, mut g) = (0.0, [0.0; D]);
                for e in nbrs.range(i) {
                    let (r, ev) = nbrs.geometry(i, e, &p.x);
                    if r >= a.radius {
                        continue;
                    }
                    let rij = a.ratio(mi, p.material[nbrs.j[e] as usize] as usize);
                    n += rij * a.wa(r);
                    // x_ij = r e_ij
                    vecd::axpy(&mut g, rij * a.wg.w(r) * r, &ev);
                }
                ((n - a.n0a).min(0.0), vecd::scale(&g, scale))
            })
            .unzip();
        Fields { deficit, moment }
    }

    /// F_i / V = −∇_{x_i} E_s / V:
    ///   Σ_j [P_i r_ij + P_j r_ji] w_a'(r_ij) e_ij, P = (A/l) min(n^a − N0a, 0),
    /// − (h_a / (l R2)) Σ_j { q_ij w_g(r_ij) + e_ij (q_ij · x_ij) w_g'(r_ij) },
    ///   q_ij = B_j r_ji g_j − B_i r_ij g_i, B = K² A.
    fn force_at<const D: usize>(
        &self,
        s: &State<D>,
        a: &SurfaceModel,
        f: &Fields<D>,
        i: usize,
    ) -> Vector<D> {
        let (p, nbrs) = (s.particles, s.nbrs);
        let inv_l = 1.0 / a.spacing;
        let mi = p.material[i] as usize;
        let (pi, bi) = (
            a.coefficient[mi] * inv_l * f.deficit[i],
            a.k2 * a.coefficient[mi],
        );
        let mut out = [0.0; D];
        for e in nbrs.range(i) {
            let (r, ev) = nbrs.geometry(i, e, &p.x);
            if r >= a.radius {
                continue;
            }
            let j = nbrs.j[e] as usize;
            let mj = p.material[j] as usize;
            let (rij, rji) = (a.ratio(mi, mj), a.ratio(mj, mi));
            let ev = &ev;
            let pj = a.coefficient[mj] * inv_l * f.deficit[j];
            vecd::axpy(&mut out, (pi * rij + pj * rji) * a.dwa(r), ev);
            let bj = a.k2 * a.coefficient[mj];
            let q: Vector<D> =
                std::array::from_fn(|k| bj * rji * f.moment[j][k] - bi * rij * f.moment[i][k]);
            let c = -a.radius * inv_l / a.r2;
            vecd::axpy(&mut out, c * a.wg.w(r), &q);
            // x_ij = r e_ij
            vecd::axpy(&mut out, c * vecd::dot(&q, ev) * r * a.wg.dw(r), ev);
        }
        out
    }

    /// The force per volume of every particle with an unknown velocity (zero for the others),
    /// or `None` without surface tension: the assembly adds it to b.
    pub fn fluid_force<const D: usize>(&self, s: &State<D>) -> Option<Vec<Vector<D>>> {
        let a = s.model.surface.as_ref()?;
        let f = self.fields(s, a);
        let p = s.particles;
        Some(
            (0..p.len())
                .into_par_iter()
                .map(|i| {
                    if p.kind[i].is_unknown() {
                        self.force_at(s, a, &f, i)
                    } else {
                        [0.0; D]
                    }
                })
                .collect(),
        )
    }
}

impl<const D: usize> Potential<D> for SurfaceTension {
    fn name(&self) -> &'static str {
        "surface tension"
    }

    /// Every particle counts, walls included: a wall's own terms are constant while the
    /// wall is rigid and the liquid out of its reach, and counting them always keeps E_s
    /// smooth when liquid arrives.
    fn energy(&self, s: &State<D>) -> f64 {
        let Some(a) = s.model.surface.as_ref() else {
            return 0.0;
        };
        let f = self.fields(s, a);
        let p = s.particles;
        let mut e = 0.0;
        for i in 0..p.len() {
            let ai = a.coefficient[p.material[i] as usize];
            let (d, g) = (f.deficit[i], &f.moment[i]);
            e += s.model.volume / a.spacing * ai * 0.5 * (d * d + a.k2 * vecd::dot(g, g));
        }
        e
    }

    /// The true gradient for every particle, walls included (their force is not applied).
    fn add_force(&self, s: &State<D>, f: &mut [Vector<D>]) {
        let Some(a) = s.model.surface.as_ref() else {
            return;
        };
        let fields = self.fields(s, a);
        f.par_iter_mut().enumerate().for_each(|(i, fi)| {
            let add = self.force_at(s, a, &fields, i);
            vecd::axpy(fi, 1.0, &add);
        });
    }
}
