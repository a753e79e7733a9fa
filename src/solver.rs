//! Choosing and running the linear solver of a step by name (`[solver] method`). A new
//! preconditioner is a new variant here and one type implementing
//! [`Preconditioner`](crate::linalg::Preconditioner); the physics does not change.

use crate::case::MultigridSpec;
use crate::linalg::sym_csr::SymmetricBlockCsr;
use crate::linalg::{cg, BlockCsr, CgError, CgParams, CgWorkspace, Identity, Jacobi};
use crate::multigrid::{Cycle, MgPreconditioner, Multigrid, MultigridParams, SmootherKind};
use std::any::Any;
use std::time::Instant;

/// The solvers `mph` offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Conjugate gradients without preconditioning (the paper's baseline).
    Cg,
    /// CG preconditioned by the diagonal of A.
    JacobiCg,
    /// The paper's bucket-based geometric multigrid (BMG) preconditioned CG: piecewise-
    /// constant cell transfers, damped Jacobi (ω = 4/(3ρ(D⁻¹A))), V-cycle.
    Mgcg,
    /// BMG with the smoothed bucket prolongator and Chebyshev smoothing.
    SaChebMgcg,
    /// Smoothed prolongator, overlapping vertex-patch smoother on the particles, Chebyshev on
    /// the cells, W-cycle.
    PatchMgcg,
}

impl Method {
    pub const ALL: &'static [Method] = &[
        Method::Cg,
        Method::JacobiCg,
        Method::Mgcg,
        Method::SaChebMgcg,
        Method::PatchMgcg,
    ];

    pub fn name(&self) -> &'static str {
        match self {
            Method::Cg => "cg",
            Method::JacobiCg => "jacobi-cg",
            Method::Mgcg => "mgcg",
            Method::SaChebMgcg => "sa-cheb-mgcg",
            Method::PatchMgcg => "patch-mgcg",
        }
    }

    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL.iter().copied().find(|m| m.name() == name)
    }

    /// Parses a `--solvers` list; an unknown name is an input error listing the known ones.
    pub fn parse_list(names: &[String]) -> Result<Vec<Method>, crate::error::InputError> {
        names
            .iter()
            .map(|s| {
                Method::from_name(s).ok_or_else(|| {
                    let known: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                    crate::error::InputError::new(
                        "--solvers",
                        None,
                        format!("unknown solver `{s}`; known: {}", known.join(", ")),
                    )
                })
            })
            .collect()
    }

    /// The multigrid preset of this method, if it is a multigrid method.
    pub fn multigrid_preset(&self) -> Option<MultigridParams> {
        match self {
            Method::Cg | Method::JacobiCg => None,
            Method::Mgcg => Some(MultigridParams::paper()),
            Method::SaChebMgcg => Some(MultigridParams::smoothed_chebyshev()),
            Method::PatchMgcg => Some(MultigridParams::patch_w()),
        }
    }
}

/// The preset of `method` with the keys of a `[multigrid]` table applied.
pub fn multigrid_params(method: Method, spec: &MultigridSpec) -> Option<MultigridParams> {
    let mut p = method.multigrid_preset()?;
    if let Some(s) = spec.smoother.as_deref().and_then(SmootherKind::from_name) {
        p.smoother = s;
    }
    if let Some(v) = spec.sweeps {
        p.sweeps = v;
    }
    if spec.damping.is_some() {
        p.damping = spec.damping;
    }
    if let Some(v) = spec.chebyshev_degree {
        p.chebyshev_degree = v;
    }
    if let Some(v) = spec.chebyshev_ratio {
        p.chebyshev_ratio = v;
    }
    match spec.cycle.as_deref() {
        Some("v") => p.cycle = Cycle::V,
        Some("w") => p.cycle = Cycle::W,
        _ => {}
    }
    if let Some(v) = spec.smoothed_levels {
        p.smoothed_levels = v;
    }
    if let Some(v) = spec.coarsest_size {
        p.coarsest_size = v;
    }
    if let Some(v) = spec.max_levels {
        p.max_levels = v;
    }
    if let Some(v) = spec.spectral_iterations {
        p.spectral_iterations = v;
    }
    if let Some(v) = spec.patch_smoother {
        p.patch_smoother = v;
    }
    if spec.patch_damping.is_some() {
        p.patch_damping = spec.patch_damping;
    }
    Some(p)
}

/// What one solve cost and achieved.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SolveReport {
    pub iterations: usize,
    pub rel_residual: f64,
    /// Building the preconditioner (s).
    pub setup_seconds: f64,
    /// The iterations (s).
    pub solve_seconds: f64,
    /// Levels of the multigrid hierarchy (0 without multigrid).
    pub levels: usize,
    /// The multigrid cycle lost definiteness and Jacobi-CG solved this system instead.
    pub fallback: bool,
}

/// A solver with its reusable workspace.
#[derive(Debug, Clone)]
pub struct LinearSolver {
    pub method: Method,
    pub params: CgParams,
    pub multigrid: Option<MultigridParams>,
    workspace: CgWorkspace,
    jacobi: Jacobi,
    /// The hierarchy of the last multigrid solve (for inspection and logging).
    pub last_hierarchy: Option<String>,
    /// Solves that fell back to Jacobi-CG (see [`SolveReport::fallback`]).
    pub fallbacks: usize,
    upper: UpperTriangle,
}

/// The upper-triangle copy of A the iterations multiply with (half the bytes of the full
/// block CSR, see [`SymmetricBlockCsr`]), kept between solves so its storage is reused.
/// Type-erased because the solver serves 2D and 3D matrices.
#[derive(Default)]
struct UpperTriangle(Option<Box<dyn Any + Send + Sync>>);

impl UpperTriangle {
    fn assign<const D: usize>(&mut self, a: &BlockCsr<D>) -> &SymmetricBlockCsr<D> {
        if !matches!(&self.0, Some(b) if b.is::<SymmetricBlockCsr<D>>()) {
            self.0 = Some(Box::new(SymmetricBlockCsr::<D>::default()));
        }
        let sym = self
            .0
            .as_mut()
            .and_then(|b| b.downcast_mut::<SymmetricBlockCsr<D>>())
            .expect("storage of dimension D was just created");
        sym.assign_upper(a);
        sym
    }
}

impl Clone for UpperTriangle {
    /// Work storage only: a clone starts empty.
    fn clone(&self) -> Self {
        Self(None)
    }
}

impl std::fmt::Debug for UpperTriangle {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("UpperTriangle")
    }
}

impl LinearSolver {
    pub fn new(method: Method, params: CgParams, multigrid: Option<MultigridParams>) -> Self {
        Self {
            method,
            params,
            multigrid: multigrid.or_else(|| method.multigrid_preset()),
            workspace: CgWorkspace::default(),
            jacobi: Jacobi::default(),
            last_hierarchy: None,
            fallbacks: 0,
            upper: UpperTriangle::default(),
        }
    }

    /// Solves A x = b from the initial guess in x. `cells` gives the background cell of each
    /// block row (the multigrid's first aggregation).
    pub fn solve<const D: usize>(
        &mut self,
        a: &BlockCsr<D>,
        cells: &[[u32; D]],
        b: &[f64],
        x: &mut [f64],
    ) -> Result<SolveReport, CgError> {
        let t0 = Instant::now();
        let upper = self.upper.assign(a);
        let mut identity = Identity;
        let mut hierarchy;
        let mut mg_pre;
        let mut levels = 0;
        let mut build_failed = false;
        let precond: &mut dyn crate::linalg::Preconditioner = match (self.method, &self.multigrid) {
            (Method::Cg, _) => &mut identity,
            (Method::JacobiCg, _) => {
                self.jacobi.update(a);
                &mut self.jacobi
            }
            (_, Some(params)) => match Multigrid::build_with_fine_operator(a, upper, cells, params)
            {
                Ok(h) => {
                    hierarchy = h;
                    levels = hierarchy.levels.len() + 1;
                    self.last_hierarchy = Some(hierarchy.to_string());
                    mg_pre = MgPreconditioner {
                        fine: upper,
                        mg: &mut hierarchy,
                    };
                    &mut mg_pre
                }
                Err(_) => {
                    // A coarse or patch factorisation was not positive definite (round-off
                    // on a nearly singular block): this step falls back to Jacobi-CG.
                    build_failed = true;
                    self.jacobi.update(a);
                    &mut self.jacobi
                }
            },
            (_, None) => &mut identity,
        };
        let setup_seconds = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let x0 = if levels > 0 { x.to_vec() } else { Vec::new() };
        let mut result = cg(upper, precond, b, x, &self.params, &mut self.workspace);
        let mut fallback = false;
        if levels > 0 && matches!(result, Err(CgError::NotPositiveDefinite { .. })) {
            // The spectral estimates behind the smoother damping are lower bounds; if one
            // was too low the cycle can lose definiteness. Finish this step with Jacobi-CG
            // (always SPD) instead of failing the run, and count it.
            x.copy_from_slice(&x0);
            self.jacobi.update(a);
            result = cg(
                upper,
                &mut self.jacobi,
                b,
                x,
                &self.params,
                &mut self.workspace,
            );
            self.fallbacks += 1;
            fallback = true;
        }
        if build_failed {
            self.fallbacks += 1;
            fallback = true;
        }
        let info = result?;
        Ok(SolveReport {
            iterations: info.iterations,
            rel_residual: info.rel_residual,
            setup_seconds,
            solve_seconds: t1.elapsed().as_secs_f64(),
            levels,
            fallback,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn case_validation_knows_exactly_the_solvers_that_exist() {
        let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
        assert_eq!(names, crate::case::KNOWN_SOLVERS);
    }
}
