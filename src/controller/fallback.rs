//! Projection of a candidate input onto the hard input set U = {u : G u ≤ g}, used by the
//! fallback policy so that an infeasible OCP never leads to a hard-constraint violation.

use nalgebra::{DMatrix, DVector};

use crate::qp::{ClarabelQp, QpError, QpSolver, QpStatus};

/// Euclidean projection onto `{u : G u ≤ g}`.
pub struct InputProjector {
    g: DMatrix<f64>,
    g_rhs: DVector<f64>,
    solver: ClarabelQp,
    q: DVector<f64>,
    out: DVector<f64>,
    gu: DVector<f64>,
}

impl std::fmt::Debug for InputProjector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("InputProjector").finish()
    }
}

impl InputProjector {
    /// For the hard input constraints G u ≤ g.
    pub fn new(g: &DMatrix<f64>, g_rhs: &DVector<f64>) -> Result<Self, QpError> {
        let m = g.ncols();
        Ok(Self {
            g: g.clone(),
            g_rhs: g_rhs.clone(),
            solver: ClarabelQp::new(&DMatrix::identity(m, m), g)?,
            q: DVector::zeros(m),
            out: DVector::zeros(m),
            gu: DVector::zeros(g.nrows()),
        })
    }

    /// Whether `u` satisfies G u ≤ g (to 1e-9).
    pub fn admissible(&mut self, u: &DVector<f64>) -> bool {
        self.max_violation(u) <= 1e-9
    }

    /// max_i (G u − g)_i.
    fn max_violation(&mut self, u: &DVector<f64>) -> f64 {
        self.gu.copy_from(&self.g_rhs);
        self.gu.gemv(1.0, &self.g, u, -1.0);
        self.gu.max()
    }

    /// Replaces `u` by its projection onto U when it is outside; returns false if U is empty
    /// or the projection failed (u is then left unchanged).
    pub fn project(&mut self, u: &mut DVector<f64>) -> bool {
        if self.admissible(u) {
            return true;
        }
        self.q.copy_from(u);
        self.q.neg_mut();
        match self.solver.solve(&self.q, &self.g_rhs, &mut self.out) {
            QpStatus::Solved => {
                u.copy_from(&self.out);
                // Interior-point solutions sit within the solver tolerance of the boundary.
                self.max_violation(u) <= 1e-7
            }
            _ => false,
        }
    }
}
