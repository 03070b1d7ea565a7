//! Error type shared by the dense linear-algebra routines.

use crate::display::Num;
use thiserror::Error;

/// Why a linear-algebra routine could not produce a trustworthy result.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum LinalgError {
    /// An input matrix has the wrong shape for the problem.
    #[error("dimension mismatch for {what}: expected {expected_rows}x{expected_cols}, found {found_rows}x{found_cols}")]
    DimensionMismatch {
        /// Which input is malformed.
        what: &'static str,
        /// Required number of rows.
        expected_rows: usize,
        /// Required number of columns.
        expected_cols: usize,
        /// Number of rows that was passed.
        found_rows: usize,
        /// Number of columns that was passed.
        found_cols: usize,
    },
    /// An input has a zero dimension, for which the problem is not meaningful here.
    #[error("{what} has a zero dimension; the problem needs at least one state and one input")]
    ZeroDimension {
        /// Which input is empty.
        what: &'static str,
    },
    /// An input contains NaN or an infinity.
    #[error("{what} contains NaN or infinite entries")]
    NonFinite {
        /// Which input is non-finite.
        what: &'static str,
    },
    /// A matrix that must be symmetric is not (beyond a relative tolerance).
    #[error("{what} must be symmetric, but max |M - M'| = {asymmetry:e}")]
    NotSymmetric {
        /// Which input is asymmetric.
        what: &'static str,
        /// Largest absolute entry of `M - M'`.
        asymmetry: f64,
    },
    /// A matrix that must be positive definite is not.
    #[error("{what} must be positive definite, but its smallest eigenvalue is {min_eigenvalue:e}")]
    NotPositiveDefinite {
        /// Which input is not positive definite.
        what: &'static str,
        /// Smallest eigenvalue of the symmetric part.
        min_eigenvalue: f64,
    },
    /// A matrix that must be positive semidefinite is not.
    #[error(
        "{what} must be positive semidefinite, but its smallest eigenvalue is {min_eigenvalue:e}"
    )]
    NotPositiveSemidefinite {
        /// Which input or result is not positive semidefinite.
        what: &'static str,
        /// Smallest eigenvalue of the symmetric part.
        min_eigenvalue: f64,
    },
    /// The pair (A, B) has an uncontrollable mode on or outside the unit circle, so no
    /// stabilizing feedback exists.
    #[error("(A, B) is not stabilizable: some mode with |lambda| >= 1 is uncontrollable")]
    NotStabilizable,
    /// A matrix that had to be inverted during an iteration was numerically singular.
    #[error("{what} is numerically singular")]
    Singular {
        /// Which intermediate matrix could not be inverted.
        what: &'static str,
    },
    /// An iterative method hit its iteration cap before meeting its convergence test.
    #[error("{method} did not converge within {iterations} iterations (last relative change {relative_change:e})")]
    NotConverged {
        /// Name of the iteration.
        method: &'static str,
        /// Number of iterations performed.
        iterations: usize,
        /// Relative change at the last iteration.
        relative_change: f64,
    },
    /// The computed Riccati solution does not stabilize the closed loop.
    #[error(
        "the Riccati solution is not stabilizing: spectral radius of A + BK is {}",
        Num(*.spectral_radius)
    )]
    NotStabilizing {
        /// Spectral radius of the closed-loop matrix A + BK.
        spectral_radius: f64,
    },
    /// The computed solution does not satisfy its equation accurately enough.
    #[error("{what} residual {residual:e} exceeds the acceptance threshold {threshold:e}")]
    ResidualTooLarge {
        /// Which equation was checked.
        what: &'static str,
        /// Relative Frobenius residual that was obtained.
        residual: f64,
        /// Largest residual accepted.
        threshold: f64,
    },
    /// A matrix required to be Schur stable has spectral radius at least one.
    #[error("{what} must be Schur stable, but its spectral radius is {}", Num(*.spectral_radius))]
    NotSchurStable {
        /// Which matrix is unstable.
        what: &'static str,
        /// Its spectral radius (NaN if it could not be computed).
        spectral_radius: f64,
    },
}
