//! Error type of the set operations.

use crate::display::Num;
use thiserror::Error;

/// Why a set construction or set operation failed.
#[derive(Debug, Clone, PartialEq, Error)]
#[non_exhaustive]
pub enum SetError {
    /// Two objects that must live in the same space (or have matching shapes) do not.
    #[error("dimension mismatch for {what}: expected {expected}, found {found}")]
    DimensionMismatch {
        /// What was being matched.
        what: &'static str,
        /// Required size.
        expected: usize,
        /// Size that was passed.
        found: usize,
    },
    /// A set in R^0 was requested; all sets here need at least one coordinate.
    #[error("{what} must have dimension at least 1")]
    ZeroDimension {
        /// Which input is zero-dimensional.
        what: &'static str,
    },
    /// An input contains NaN or an infinity.
    #[error("{what} contains NaN or infinite entries")]
    NonFinite {
        /// Which input is non-finite.
        what: &'static str,
    },
    /// A box bound pair with `lower > upper`.
    #[error("invalid box: lower bound {} exceeds upper bound {} in entry {} (1-based)", Num(*.lower), Num(*.upper), .index + 1)]
    InvalidBox {
        /// Offending coordinate (0-based; messages show it 1-based, as the docs count entries).
        index: usize,
        /// Its lower bound.
        lower: f64,
        /// Its upper bound.
        upper: f64,
    },
    /// A combinator was given no operands.
    #[error("{what} needs at least one operand")]
    NoOperands {
        /// Which combinator.
        what: &'static str,
    },
    /// A tolerance was negative or not finite.
    #[error("tolerance {} for {what} must be finite and non-negative", Num(*.value))]
    InvalidTolerance {
        /// Which operation.
        what: &'static str,
        /// Value passed.
        value: f64,
    },
    /// The operation needs a nonempty set but the set is empty.
    #[error("the set is empty")]
    Empty,
    /// The set is unbounded in the given direction (a support value or bound is `+inf`).
    #[error("the set is unbounded in direction {direction:?}")]
    Unbounded {
        /// Direction along which the set extends to infinity.
        direction: Vec<f64>,
    },
    /// The LP solver failed (iteration limit, numerical trouble, or an unexpected status).
    #[error("LP solver failed: {reason}")]
    Solver {
        /// Description of the failure, including the solver status.
        reason: String,
    },
}
