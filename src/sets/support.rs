//! Support functions `sigma_S(d) = max_{x in S} d'x` and the lazy sets built on them alone
//! (linear images, Minkowski sums). The trait sits at the bottom of the set modules: each
//! concrete set implements it beside its definition, and the operations that build
//! polytopes from support values live in `minkowski.rs`.

use std::fmt;

use nalgebra::{DMatrix, DVector};

use crate::linalg::all_finite;
use crate::sets::error::SetError;
use crate::sets::validate::{check_direction, check_same_dim};

/// A convex set described by its support function `sigma_S(d) = sup_{x in S} d'x`.
pub trait SupportFunction {
    /// Dimension n of the ambient space `R^n`.
    fn dim(&self) -> usize;

    /// Evaluates `sigma_S(d) = max_{x in S} d'x`.
    ///
    /// # Errors
    /// [`SetError::Unbounded`] when the value is `+inf`, [`SetError::Empty`] when S is
    /// empty (the value would be `-inf`), [`SetError::DimensionMismatch`] /
    /// [`SetError::NonFinite`] for a bad direction, [`SetError::Solver`] if an LP fails.
    fn support(&self, direction: &DVector<f64>) -> Result<f64, SetError>;
}

/// Replaces the direction in an `Unbounded` error by the caller's direction, so the error
/// refers to the space the caller works in.
fn in_caller_direction(err: SetError, direction: &DVector<f64>) -> SetError {
    match err {
        SetError::Unbounded { .. } => SetError::Unbounded {
            direction: direction.iter().copied().collect(),
        },
        other => other,
    }
}

/// The linear image `M S = {M x : x in S}`, evaluated lazily through
/// `sigma_{MS}(d) = sigma_S(M'd)`.
pub struct LinearImage<'a> {
    matrix: DMatrix<f64>,
    set: &'a dyn SupportFunction,
}

impl<'a> LinearImage<'a> {
    /// Wraps `M S` for an `m x n` matrix `M` and a set `S` in `R^n`.
    ///
    /// # Errors
    /// [`SetError::DimensionMismatch`] if `M` has not `S.dim()` columns,
    /// [`SetError::ZeroDimension`] if `M` has no rows, [`SetError::NonFinite`].
    pub fn new(matrix: DMatrix<f64>, set: &'a dyn SupportFunction) -> Result<Self, SetError> {
        check_same_dim("columns of the map", set.dim(), matrix.ncols())?;
        if matrix.nrows() == 0 {
            return Err(SetError::ZeroDimension {
                what: "image of the linear map",
            });
        }
        if !all_finite(&matrix) {
            return Err(SetError::NonFinite { what: "linear map" });
        }
        Ok(Self { matrix, set })
    }

    /// The matrix M.
    pub fn matrix(&self) -> &DMatrix<f64> {
        &self.matrix
    }
}

impl fmt::Debug for LinearImage<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("LinearImage")
            .field("matrix", &self.matrix)
            .field("set_dim", &self.set.dim())
            .finish()
    }
}

impl SupportFunction for LinearImage<'_> {
    fn dim(&self) -> usize {
        self.matrix.nrows()
    }

    fn support(&self, direction: &DVector<f64>) -> Result<f64, SetError> {
        check_direction(self.matrix.nrows(), direction)?;
        self.set
            .support(&(self.matrix.transpose() * direction))
            .map_err(|e| in_caller_direction(e, direction))
    }
}

/// The Minkowski sum `S_1 + ... + S_k = {x_1 + ... + x_k : x_i in S_i}`, evaluated lazily
/// through `sigma(d) = sum_i sigma_{S_i}(d)`.
pub struct MinkowskiSum<'a> {
    parts: Vec<&'a dyn SupportFunction>,
}

impl<'a> MinkowskiSum<'a> {
    /// Wraps the sum of `parts`, which must all live in the same space.
    ///
    /// # Errors
    /// [`SetError::NoOperands`] for an empty list, [`SetError::DimensionMismatch`].
    pub fn new(parts: Vec<&'a dyn SupportFunction>) -> Result<Self, SetError> {
        let Some(first) = parts.first() else {
            return Err(SetError::NoOperands {
                what: "Minkowski sum",
            });
        };
        let dim = first.dim();
        for part in &parts {
            check_same_dim("dimension of a Minkowski summand", dim, part.dim())?;
        }
        Ok(Self { parts })
    }

    /// Number of summands (at least 1).
    pub fn n_parts(&self) -> usize {
        self.parts.len()
    }
}

impl fmt::Debug for MinkowskiSum<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("MinkowskiSum")
            .field("parts", &self.parts.len())
            .field("dim", &self.dim())
            .finish()
    }
}

impl SupportFunction for MinkowskiSum<'_> {
    fn dim(&self) -> usize {
        self.parts.first().map_or(0, |p| p.dim())
    }

    /// Sum of the parts' supports. An empty summand makes the sum empty even if another
    /// summand is unbounded, so every part is evaluated before `Unbounded` is reported.
    fn support(&self, direction: &DVector<f64>) -> Result<f64, SetError> {
        check_direction(self.dim(), direction)?;
        let mut total = 0.0;
        let mut unbounded = false;
        for part in &self.parts {
            match part.support(direction) {
                Ok(s) => total += s,
                Err(SetError::Unbounded { .. }) => unbounded = true,
                Err(e) => return Err(e),
            }
        }
        if unbounded {
            Err(SetError::Unbounded {
                direction: direction.iter().copied().collect(),
            })
        } else {
            Ok(total)
        }
    }
}

/// `Some(value)` for a finite support value, `None` for `+inf`, other errors passed on.
pub(crate) fn finite_support(value: Result<f64, SetError>) -> Result<Option<f64>, SetError> {
    match value {
        Ok(v) => Ok(Some(v)),
        Err(SetError::Unbounded { .. }) => Ok(None),
        Err(e) => Err(e),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sets::fixtures::{mat, triangle, v};
    use crate::sets::{BoxSet, HPolytope};

    #[test]
    fn linear_image_support() {
        let bx = BoxSet::symmetric(v(&[1.0, 2.0])).unwrap();
        // M maps the box onto the line x = y scaled, plus a shear.
        let m = mat(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        let image = LinearImage::new(m, &bx).unwrap();
        assert_eq!(image.dim(), 2);
        // sigma(d) = sigma_box(M'd), M'[1, 0] = [1, 1] -> 3, M'[0, 1] = [0, 1] -> 2.
        assert_eq!(image.support(&v(&[1.0, 0.0])).unwrap(), 3.0);
        assert_eq!(image.support(&v(&[0.0, 1.0])).unwrap(), 2.0);
        let projection = LinearImage::new(mat(1, 2, &[2.0, -1.0]), &bx).unwrap();
        assert_eq!(projection.support(&v(&[1.0])).unwrap(), 4.0);
        assert!(LinearImage::new(mat(2, 3, &[0.0; 6]), &bx).is_err());
        assert!(LinearImage::new(DMatrix::zeros(0, 2), &bx).is_err());
        let half = HPolytope::new(mat(1, 2, &[1.0, 0.0]), v(&[1.0])).unwrap();
        let swap = LinearImage::new(mat(1, 2, &[0.0, 1.0]), &half).unwrap();
        assert_eq!(
            swap.support(&v(&[1.0])),
            Err(SetError::Unbounded {
                direction: vec![1.0]
            })
        );
    }

    #[test]
    fn lazy_minkowski_sum_support() {
        let bx = BoxSet::symmetric(v(&[1.0, 1.0])).unwrap();
        let t = triangle();
        let sum = MinkowskiSum::new(vec![&bx, &t]).unwrap();
        assert_eq!(sum.n_parts(), 2);
        assert!((sum.support(&v(&[1.0, 1.0])).unwrap() - 4.0).abs() < 1e-8);
        assert!(matches!(
            MinkowskiSum::new(vec![]),
            Err(SetError::NoOperands { .. })
        ));
        let bx3 = BoxSet::symmetric(v(&[1.0, 1.0, 1.0])).unwrap();
        assert!(MinkowskiSum::new(vec![&bx, &bx3]).is_err());
        // Empty dominates unbounded.
        let half = HPolytope::new(mat(1, 2, &[1.0, 0.0]), v(&[1.0])).unwrap();
        let empty = HPolytope::new(mat(1, 2, &[0.0, 0.0]), v(&[-1.0])).unwrap();
        let with_empty = MinkowskiSum::new(vec![&half, &empty]).unwrap();
        assert_eq!(with_empty.support(&v(&[0.0, 1.0])), Err(SetError::Empty));
        let with_half = MinkowskiSum::new(vec![&half, &bx]).unwrap();
        assert!(matches!(
            with_half.support(&v(&[0.0, 1.0])),
            Err(SetError::Unbounded { .. })
        ));
    }
}
