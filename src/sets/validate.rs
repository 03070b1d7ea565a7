//! Argument checks shared by the set operations.

use nalgebra::DVector;

use crate::sets::error::SetError;

/// A point (or direction) must have the set's dimension and finite entries.
pub(crate) fn check_vector(
    what: &'static str,
    dim: usize,
    v: &DVector<f64>,
) -> Result<(), SetError> {
    if v.len() != dim {
        return Err(SetError::DimensionMismatch {
            what,
            expected: dim,
            found: v.len(),
        });
    }
    if !v.iter().all(|x| x.is_finite()) {
        return Err(SetError::NonFinite { what });
    }
    Ok(())
}

/// Checks a point passed to a membership test.
pub(crate) fn check_point(dim: usize, x: &DVector<f64>) -> Result<(), SetError> {
    check_vector("point", dim, x)
}

/// Checks a direction passed to a support function.
pub(crate) fn check_direction(dim: usize, d: &DVector<f64>) -> Result<(), SetError> {
    check_vector("direction", dim, d)
}

/// Tolerances are absolute slacks and must be finite and non-negative.
pub(crate) fn check_tolerance(what: &'static str, tol: f64) -> Result<(), SetError> {
    if tol.is_finite() && tol >= 0.0 {
        Ok(())
    } else {
        Err(SetError::InvalidTolerance { what, value: tol })
    }
}

/// Both operands of a binary set operation must live in the same space.
pub(crate) fn check_same_dim(
    what: &'static str,
    expected: usize,
    found: usize,
) -> Result<(), SetError> {
    if expected == found {
        Ok(())
    } else {
        Err(SetError::DimensionMismatch {
            what,
            expected,
            found,
        })
    }
}
