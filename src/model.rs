//! The controller's linear model (1): `x⁺ = A x + B u + d + w`, `y = C x + D u`.

use nalgebra::DMatrix;
use thiserror::Error;

use crate::display::Num;
use crate::linalg::{all_finite, equilibrated, matrix_rank, pbh_test};

/// Relative singular-value threshold of the rank condition of (7).
const TARGET_RANK_TOL: f64 = 1e-10;

/// Why a model was rejected. `what` names the matrix (as the scenario key `model.A`, ...).
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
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
    #[error("model.A, model.B: the pair (A, B) is not stabilizable: for the eigenvalue λ = {} of A, \
        [A − λI, B] has rank < n to working precision (its n-th singular value is {:.3e} times its \
        largest, below 1e-8){}", complex(*.re, *.im), *.relative_singular_value, SCALE_ADVICE)]
    NotStabilizable {
        /// Real part of the eigenvalue at which the PBH test fails.
        re: f64,
        /// Its imaginary part.
        im: f64,
        /// The n-th singular value of `[A − λI, B]` over its largest.
        relative_singular_value: f64,
    },
    /// The target calculator (7) has no unique solution.
    #[error("model.C, model.D: rank condition of the target calculator (7) fails: rank [A-I B; C D] \
        = {rank}, needs n + p = {needed} and p <= m (p = {p} outputs, m = {m} \
        inputs){}", if *.badly_scaled { BADLY_SCALED } else { "" })]
    RankCondition {
        /// Rank found.
        rank: usize,
        /// Rank needed (n + p).
        needed: usize,
        /// Number of outputs.
        p: usize,
        /// Number of inputs.
        m: usize,
        /// The matrix has full rank after scaling its rows and columns: the data is badly
        /// scaled rather than singular, and the rank in these units is lost to rounding.
        badly_scaled: bool,
    },
}

/// Said with every rank verdict, which depends on the units of the data.
const SCALE_ADVICE: &str = "; if the entries of A and B span many orders of magnitude, rescale the states and inputs (x' = T x, u' = S u) so that they are of comparable size";

/// Said when the rank is full after equilibration.
const BADLY_SCALED: &str = "; after scaling its rows and columns it has full rank, so the data is \
    badly scaled rather than singular: the entries of A, B, C and D span too many orders of \
    magnitude for double precision in these units — rescale the states and inputs (x' = T x, u' = S \
    u) so that they are of comparable size";

fn complex(re: f64, im: f64) -> String {
    if im == 0.0 {
        Num(re).to_string()
    } else {
        format!(
            "{} {} {}i",
            Num(re),
            if im < 0.0 { "-" } else { "+" },
            Num(im.abs())
        )
    }
}

/// A validated discrete-time linear model (1) of the controlled plant.
///
/// Invariants (checked by [`LinearModel::new`]): `A` is n×n, `B` is n×m, `C` is p×n, `D` is p×m,
/// all entries finite, (A, B) stabilizable, and the rank condition of the target calculator (7)
/// holds (`rank [A−I B; C D] = n + p`, `p ≤ m`).
///
/// ```
/// use dsmpc::model::{LinearModel, ModelError};
/// use nalgebra::dmatrix;
///
/// let m = LinearModel::new(dmatrix![1.0, 0.1; 0.0, 1.0], dmatrix![0.0; 0.1],
///     dmatrix![1.0, 0.0], dmatrix![0.0])?;
/// assert_eq!((m.n_states(), m.n_inputs(), m.n_outputs()), (2, 1, 1));
/// // B with 3 rows for 2 states.
/// let e = LinearModel::new(dmatrix![1.0, 0.1; 0.0, 1.0], dmatrix![0.0; 0.1; 0.0],
///     dmatrix![1.0, 0.0], dmatrix![0.0]).unwrap_err();
/// assert!(matches!(e, ModelError::Shape { .. }));
/// assert_eq!(e.to_string(), "model.B: expected a 2x1 matrix, found 3x1");
/// # Ok::<(), ModelError>(())
/// ```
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
        if let Err(f) = pbh_test(&a, &b) {
            return Err(ModelError::NotStabilizable {
                re: f.re,
                im: f.im,
                relative_singular_value: f.relative_singular_value,
            });
        }
        let target = Self::target_matrix(&a, &b, &c, &d);
        let rank = matrix_rank(&target, TARGET_RANK_TOL);
        if p > m || rank < n + p {
            let badly_scaled =
                p <= m && matrix_rank(&equilibrated(&target), TARGET_RANK_TOL) == n + p;
            return Err(ModelError::RankCondition {
                rank,
                needed: n + p,
                p,
                m,
                badly_scaled,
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
        match LinearModel::new(a, b, c, d).unwrap_err() {
            ModelError::NotStabilizable {
                re,
                im,
                relative_singular_value,
            } => {
                assert!((re - 1.2).abs() < 1e-12 && im == 0.0);
                assert!(relative_singular_value < 1e-12);
            }
            other => panic!("{other}"),
        }
    }

    /// A = diag(1e9, 0.5) with the DC-DC B is controllable, but in these units B's column is
    /// below A's rounding: the refusal must give the numbers and say to rescale.
    #[test]
    fn scale_dependent_verdicts_say_so() {
        let b = DMatrix::from_row_slice(2, 1, &[4.778, 0.115]);
        let c = DMatrix::from_row_slice(1, 2, &[0.0, 1.0]);
        let d = DMatrix::zeros(1, 1);
        let a = DMatrix::from_row_slice(2, 2, &[1e9, 0.0, 0.0, 0.5]);
        let msg = LinearModel::new(a, b.clone(), c.clone(), d.clone())
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("λ = 1e9") && msg.contains("rescale the states"),
            "{msg}"
        );
        // In the states x1' = 1e9 x1 (B's first entry 4.778e9) the PBH test passes.
        let a = DMatrix::from_row_slice(2, 2, &[1e9, 0.0, 0.0, 0.5]);
        let b2 = DMatrix::from_row_slice(2, 1, &[4.778e9, 0.115]);
        assert!(crate::linalg::pbh_test(&a, &b2).is_ok());
        // A = [[0.98, 1e8], [0, 0.976]]: [A−I B; C D] is nonsingular (det 0.0023) but its
        // condition number is beyond double precision in these units.
        let a = DMatrix::from_row_slice(2, 2, &[0.98, 1e8, 0.0, 0.976]);
        match LinearModel::new(a, b.clone(), c.clone(), d.clone()).unwrap_err() {
            e @ ModelError::RankCondition {
                badly_scaled: true, ..
            } => assert!(e.to_string().contains("badly scaled rather than singular")),
            other => panic!("{other}"),
        }
        // More outputs than inputs is structural, never "badly scaled".
        let a = DMatrix::from_row_slice(2, 2, &[0.98, 0.0075, -0.143, 0.976]);
        let c2 = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 1.0]);
        let d2 = DMatrix::zeros(2, 1);
        assert!(matches!(
            LinearModel::new(a, b, c2, d2).unwrap_err(),
            ModelError::RankCondition {
                badly_scaled: false,
                ..
            }
        ));
    }

    #[test]
    fn wrong_shape_names_matrix() {
        let (a, _, c, d) = dcdc();
        let b = DMatrix::from_row_slice(3, 1, &[1.0, 0.0, 0.0]);
        let e = LinearModel::new(a, b, c, d).unwrap_err();
        assert!(e.to_string().contains("model.B"), "{e}");
    }
}
