//! Choosing and running the linear solver of a step by name (`[solver] method`). A new
//! preconditioner is a new variant here and one file implementing
//! [`Preconditioner`](crate::linalg::Preconditioner); the physics does not change.

use crate::linalg::{cg, BlockCsr, CgError, CgParams, CgWorkspace, Identity, Jacobi};
use std::time::Instant;

/// The solvers `mph` offers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Conjugate gradients without preconditioning (the paper's baseline).
    Cg,
    /// CG preconditioned by the diagonal of A.
    JacobiCg,
}

impl Method {
    pub const ALL: &'static [Method] = &[Method::Cg, Method::JacobiCg];

    pub fn name(&self) -> &'static str {
        match self {
            Method::Cg => "cg",
            Method::JacobiCg => "jacobi-cg",
        }
    }

    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL.iter().copied().find(|m| m.name() == name)
    }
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
}

/// A solver with its reusable workspace.
#[derive(Debug, Clone)]
pub struct LinearSolver {
    pub method: Method,
    pub params: CgParams,
    workspace: CgWorkspace,
    jacobi: Jacobi,
}

impl LinearSolver {
    pub fn new(method: Method, params: CgParams) -> Self {
        Self {
            method,
            params,
            workspace: CgWorkspace::default(),
            jacobi: Jacobi::default(),
        }
    }

    /// Solves A x = b from the initial guess in x.
    pub fn solve<const D: usize>(
        &mut self,
        a: &BlockCsr<D>,
        b: &[f64],
        x: &mut [f64],
    ) -> Result<SolveReport, CgError> {
        let t0 = Instant::now();
        let precond: &dyn crate::linalg::Preconditioner = match self.method {
            Method::Cg => &Identity,
            Method::JacobiCg => {
                self.jacobi.update(a);
                &self.jacobi
            }
        };
        let setup_seconds = t0.elapsed().as_secs_f64();
        let t1 = Instant::now();
        let info = cg(a, precond, b, x, &self.params, &mut self.workspace)?;
        Ok(SolveReport {
            iterations: info.iterations,
            rel_residual: info.rel_residual,
            setup_seconds,
            solve_seconds: t1.elapsed().as_secs_f64(),
        })
    }
}
