//! The Clarabel backend of [`QpSolver`]: the solver object is built once, and each solve only
//! overwrites q and b (Clarabel's data updating; presolve off so updates are allowed).

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSettingsBuilder, DefaultSolver, IPSolver, NonnegativeConeT,
    SolverStatus,
};
use nalgebra::{DMatrix, DVector};

use super::{QpError, QpSolver, QpStatus};
use crate::linalg::{dense_to_csc, dense_to_csc_upper};

/// Clarabel as a [`QpSolver`].
pub struct ClarabelQp {
    solver: DefaultSolver<f64>,
    q: Vec<f64>,
    b: Vec<f64>,
    n: usize,
    m: usize,
}

impl std::fmt::Debug for ClarabelQp {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClarabelQp")
            .field("n", &self.n)
            .field("m", &self.m)
            .finish()
    }
}

fn settings() -> DefaultSettings<f64> {
    // Tolerances tighter than Clarabel's defaults (1e-8) so that solutions agree with other
    // backends to about 1e-7 in the minimizer.
    DefaultSettingsBuilder::default()
        .verbose(false)
        .presolve_enable(false)
        .tol_gap_abs(1e-10)
        .tol_gap_rel(1e-10)
        .tol_feas(1e-10)
        .max_iter(200)
        .build()
        .unwrap_or_default()
}

impl ClarabelQp {
    /// Sets up `min ½ yᵀHy + qᵀy s.t. A y ≤ b` for fixed `hessian` (symmetric PSD) and `a`.
    pub fn new(hessian: &DMatrix<f64>, a: &DMatrix<f64>) -> Result<Self, QpError> {
        let n = hessian.nrows();
        if hessian.ncols() != n || a.ncols() != n {
            return Err(QpError::Setup(format!(
                "Hessian {}x{} and constraint matrix {}x{} do not match",
                hessian.nrows(),
                hessian.ncols(),
                a.nrows(),
                a.ncols()
            )));
        }
        let m = a.nrows();
        let p = dense_to_csc_upper(hessian);
        // Keep every entry structurally (zeros included would be dropped by the CSC helper,
        // which is fine: A is fixed; only q and b are updated).
        let acsc: CscMatrix<f64> = dense_to_csc(a);
        let q = vec![0.0; n];
        let b = vec![0.0; m];
        let cones = [NonnegativeConeT(m)];
        let solver = DefaultSolver::new(&p, &q, &acsc, &b, &cones, settings())
            .map_err(|e| QpError::Setup(e.to_string()))?;
        Ok(Self { solver, q, b, n, m })
    }
}

impl QpSolver for ClarabelQp {
    fn solve(&mut self, q: &DVector<f64>, b: &DVector<f64>, y: &mut DVector<f64>) -> QpStatus {
        if q.len() != self.n || b.len() != self.m || y.len() != self.n {
            return QpStatus::Failed;
        }
        self.q.copy_from_slice(q.as_slice());
        self.b.copy_from_slice(b.as_slice());
        if self.solver.update_q(&self.q).is_err() || self.solver.update_b(&self.b).is_err() {
            return QpStatus::Failed;
        }
        self.solver.solve();
        match self.solver.solution.status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                y.copy_from_slice(&self.solver.solution.x);
                QpStatus::Solved
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                QpStatus::Infeasible
            }
            _ => QpStatus::Failed,
        }
    }
    fn n_variables(&self) -> usize {
        self.n
    }
    fn n_constraints(&self) -> usize {
        self.m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solves_small_qp_and_detects_infeasibility() {
        // min ½(y1² + y2²) − y1 − y2  s.t.  y1 + y2 ≤ 1  → y = (0.5, 0.5).
        let h = DMatrix::identity(2, 2);
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 1.0, -1.0, 0.0, 0.0, -1.0]);
        let mut s = ClarabelQp::new(&h, &a).unwrap();
        let mut y = DVector::zeros(2);
        let q = DVector::from_vec(vec![-1.0, -1.0]);
        let st = s.solve(&q, &DVector::from_vec(vec![1.0, 10.0, 10.0]), &mut y);
        assert_eq!(st, QpStatus::Solved);
        assert!((y[0] - 0.5).abs() < 1e-8 && (y[1] - 0.5).abs() < 1e-8);
        // y1 + y2 ≤ −1 with y ≥ 0: infeasible.
        let st = s.solve(&q, &DVector::from_vec(vec![-1.0, 0.0, 0.0]), &mut y);
        assert_eq!(st, QpStatus::Infeasible);
        // And it recovers after an infeasible instance.
        let st = s.solve(&q, &DVector::from_vec(vec![1.0, 10.0, 10.0]), &mut y);
        assert_eq!(st, QpStatus::Solved);
    }
}
