//! The controller's linear model (1): `x⁺ = A x + B u + d + w`, `y = C x + D u`.

use nalgebra::DMatrix;
use thiserror::Error;

use crate::linalg::{all_finite, is_stabilizable, matrix_rank};

/// Why a model was rejected. `what` names the matrix (as the scenario key `model.A`, ...).
#[derive(Debug, Error, Clone, PartialEq)]
pub enum ModelError {
    /// A matrix has the wrong shape.
    #[error("{what}: expected a {expected_rows}x{expected_cols} matrix, found {rows}x{cols}")]
    Shape {
        /// Which matrix.
        what: String,
        /// Rows it must have.
        expected_rows: usize,
        /// Columns it must have.
        expected_cols: usize,
        /// Rows it has.
        rows: usize,
        /// Columns it has.
        cols: usize,
    },
    /// A matrix has a NaN or infinite entry.
    #[error("{what}: contains a NaN or infinite entry")]
    NonFinite {
        /// Which matrix.
        what: String,
    },
    /// A matrix has no rows or columns where some are required.
    #[error("{what}: must not be empty")]
    Empty {
        /// Which matrix.
        what: String,
    },
    /// (A, B) has an uncontrollable mode on or outside the unit circle.
    #[error("model.A, model.B: the pair (A, B) is not stabilizable (PBH test fails for an eigenvalue with |λ| >= 1)")]
    NotStabilizable,
    /// The target calculator (7) has no unique solution.
    #[error("model.C, model.D: rank condition of the target calculator (7) fails: rank [A-I B; C D] = {rank}, needs n + p = {needed} and p <= m (p = {p} outputs, m = {m} inputs)")]
    RankCondition {
        /// Rank found.
        rank: usize,
        /// Rank needed (n + p).
        needed: usize,
        /// Number of outputs.
        p: usize,
        /// Number of inputs.
        m: usize,
    },
}

/// A validated discrete-time linear model (1) of the controlled plant.
///
/// Invariants (checked by [`LinearModel::new`]): `A` is n×n, `B` is n×m, `C` is p×n, `D` is p×m,
/// all entries finite, (A, B) stabilizable, and the rank condition of the target calculator (7)
/// holds (`rank [A−I B; C D] = n + p`, `p ≤ m`).
#[derive(Debug, Clone)]
pub struct LinearModel {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
}

fn check_shape(what: &str, m: &DMatrix<f64>, rows: usize, cols: usize) -> Result<(), ModelError> {
    if m.nrows() != rows || m.ncols() != cols {
        return Err(ModelError::Shape {
            what: what.to_string(),
            expected_rows: rows,
            expected_cols: cols,
            rows: m.nrows(),
            cols: m.ncols(),
        });
    }
    if !all_finite(m) {
        return Err(ModelError::NonFinite {
            what: what.to_string(),
        });
    }
    Ok(())
}

impl LinearModel {
    /// Validates and builds the model (1).
    pub fn new(
        a: DMatrix<f64>,
        b: DMatrix<f64>,
        c: DMatrix<f64>,
        d: DMatrix<f64>,
    ) -> Result<Self, ModelError> {
        let n = a.nrows();
        if n == 0 {
            return Err(ModelError::Empty {
                what: "model.A".into(),
            });
        }
        check_shape("model.A", &a, n, n)?;
        let m = b.ncols();
        if m == 0 {
            return Err(ModelError::Empty {
                what: "model.B".into(),
            });
        }
        check_shape("model.B", &b, n, m)?;
        let p = c.nrows();
        if p == 0 {
            return Err(ModelError::Empty {
                what: "model.C".into(),
            });
        }
        check_shape("model.C", &c, p, n)?;
        check_shape("model.D", &d, p, m)?;
        if !is_stabilizable(&a, &b) {
            return Err(ModelError::NotStabilizable);
        }
        let rank = matrix_rank(&Self::target_matrix(&a, &b, &c, &d), 1e-10);
        if p > m || rank < n + p {
            return Err(ModelError::RankCondition {
                rank,
                needed: n + p,
                p,
                m,
            });
        }
        Ok(Self { a, b, c, d })
    }

    /// `[A − I, B; C, D]`, the matrix of the target calculator (7).
    fn target_matrix(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        c: &DMatrix<f64>,
        d: &DMatrix<f64>,
    ) -> DMatrix<f64> {
        let (n, m, p) = (a.nrows(), b.ncols(), c.nrows());
        let mut t = DMatrix::zeros(n + p, n + m);
        t.view_mut((0, 0), (n, n))
            .copy_from(&(a - DMatrix::identity(n, n)));
        t.view_mut((0, n), (n, m)).copy_from(b);
        t.view_mut((n, 0), (p, n)).copy_from(c);
        t.view_mut((n, n), (p, m)).copy_from(d);
        t
    }

    /// State matrix A.
    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }
    /// Input matrix B.
    pub fn b(&self) -> &DMatrix<f64> {
        &self.b
    }
    /// Output matrix C.
    pub fn c(&self) -> &DMatrix<f64> {
        &self.c
    }
    /// Feedthrough matrix D.
    pub fn d(&self) -> &DMatrix<f64> {
        &self.d
    }
    /// Number of states n.
    pub fn n_states(&self) -> usize {
        self.a.nrows()
    }
    /// Number of inputs m.
    pub fn n_inputs(&self) -> usize {
        self.b.ncols()
    }
    /// Number of outputs p.
    pub fn n_outputs(&self) -> usize {
        self.c.nrows()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dcdc() -> (DMatrix<f64>, DMatrix<f64>, DMatrix<f64>, DMatrix<f64>) {
        (
            DMatrix::from_row_slice(2, 2, &[0.98, 0.0075, -0.143, 0.976]),
            DMatrix::from_row_slice(2, 1, &[4.778, 0.115]),
            DMatrix::from_row_slice(1, 2, &[0.0, 1.0]),
            DMatrix::zeros(1, 1),
        )
    }

    #[test]
    fn dcdc_is_valid() {
        let (a, b, c, d) = dcdc();
        let m = LinearModel::new(a, b, c, d).unwrap();
        assert_eq!((m.n_states(), m.n_inputs(), m.n_outputs()), (2, 1, 1));
    }

    #[test]
    fn two_outputs_one_input_fails_rank() {
        let (a, b, _, _) = dcdc();
        let c = DMatrix::identity(2, 2);
        let d = DMatrix::zeros(2, 1);
        assert!(matches!(
            LinearModel::new(a, b, c, d),
            Err(ModelError::RankCondition { p: 2, m: 1, .. })
        ));
    }

    #[test]
    fn unstabilizable_is_rejected() {
        let a = DMatrix::from_row_slice(2, 2, &[1.2, 0.0, 0.0, 0.5]);
        let b = DMatrix::from_row_slice(2, 1, &[0.0, 1.0]);
        let c = DMatrix::from_row_slice(1, 2, &[0.0, 1.0]);
        let d = DMatrix::zeros(1, 1);
        assert_eq!(
            LinearModel::new(a, b, c, d).unwrap_err(),
            ModelError::NotStabilizable
        );
    }

    #[test]
    fn wrong_shape_names_matrix() {
        let (a, _, c, d) = dcdc();
        let b = DMatrix::from_row_slice(3, 1, &[1.0, 0.0, 0.0]);
        let e = LinearModel::new(a, b, c, d).unwrap_err();
        assert!(e.to_string().contains("model.B"), "{e}");
    }
}
