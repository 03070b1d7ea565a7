//! Axis-aligned boxes `{x : lower <= x <= upper}`.

use nalgebra::DVector;

use crate::sets::error::SetError;
use crate::sets::support::SupportFunction;
use crate::sets::validate::{check_direction, check_point, check_tolerance};

/// The axis-aligned box `{x in R^n : lower_i <= x_i <= upper_i}` with finite bounds.
///
/// Invariants (enforced by [`BoxSet::new`]): `n >= 1`, all bounds finite, `lower <= upper`.
/// Degenerate boxes with `lower_i == upper_i` are allowed.
///
/// ```
/// use dsmpc::sets::{BoxSet, SupportFunction};
/// use nalgebra::dvector;
///
/// let w = BoxSet::new(dvector![-0.1, -0.2], dvector![0.1, 0.2])?;
/// // σ_W(h) = max_{w ∈ W} h'w.
/// assert!((w.support(&dvector![1.0, -1.0])? - 0.3).abs() < 1e-15);
/// assert!(BoxSet::new(dvector![1.0], dvector![0.0]).is_err());
/// # Ok::<(), dsmpc::sets::SetError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct BoxSet {
    lower: DVector<f64>,
    upper: DVector<f64>,
}

impl BoxSet {
    /// Builds the box `[lower, upper]`.
    ///
    /// # Errors
    /// [`SetError::DimensionMismatch`] if the lengths differ, [`SetError::ZeroDimension`] for
    /// empty vectors, [`SetError::NonFinite`] for non-finite bounds and
    /// [`SetError::InvalidBox`] if some `lower_i > upper_i`.
    pub fn new(lower: DVector<f64>, upper: DVector<f64>) -> Result<Self, SetError> {
        if lower.len() != upper.len() {
            return Err(SetError::DimensionMismatch {
                what: "upper bound of the box",
                expected: lower.len(),
                found: upper.len(),
            });
        }
        if lower.is_empty() {
            return Err(SetError::ZeroDimension { what: "box" });
        }
        if !lower.iter().all(|v| v.is_finite()) {
            return Err(SetError::NonFinite {
                what: "lower bound of the box",
            });
        }
        if !upper.iter().all(|v| v.is_finite()) {
            return Err(SetError::NonFinite {
                what: "upper bound of the box",
            });
        }
        if let Some((index, (&l, &u))) = lower
            .iter()
            .zip(upper.iter())
            .enumerate()
            .find(|(_, (l, u))| l > u)
        {
            return Err(SetError::InvalidBox {
                index,
                lower: l,
                upper: u,
            });
        }
        Ok(Self { lower, upper })
    }

    /// Builds the origin-symmetric box `[-h, h]` from half-widths `h >= 0`.
    ///
    /// # Errors
    /// As for [`BoxSet::new`] (a negative half-width is an [`SetError::InvalidBox`]).
    pub fn symmetric(half_widths: DVector<f64>) -> Result<Self, SetError> {
        Self::new(-&half_widths, half_widths)
    }

    /// Lower bounds.
    pub fn lower(&self) -> &DVector<f64> {
        &self.lower
    }

    /// Upper bounds.
    pub fn upper(&self) -> &DVector<f64> {
        &self.upper
    }

    /// Dimension n of the ambient space.
    pub fn dim(&self) -> usize {
        self.lower.len()
    }

    /// Center `(lower + upper) / 2`.
    pub fn center(&self) -> DVector<f64> {
        // Halving first cannot overflow even for bounds near f64::MAX.
        self.lower.scale(0.5) + self.upper.scale(0.5)
    }

    /// Whether `lower_i - tol <= x_i <= upper_i + tol` for all i.
    ///
    /// # Errors
    /// Dimension mismatch, non-finite `x`, or a negative/non-finite `tol`.
    pub fn contains(&self, x: &DVector<f64>, tol: f64) -> Result<bool, SetError> {
        check_point(self.dim(), x)?;
        check_tolerance("BoxSet::contains", tol)?;
        Ok(x.iter()
            .zip(self.lower.iter().zip(self.upper.iter()))
            .all(|(&xi, (&l, &u))| xi >= l - tol && xi <= u + tol))
    }

    /// Exact Minkowski sum `[l1 + l2, u1 + u2]` of two boxes.
    ///
    /// # Errors
    /// [`SetError::DimensionMismatch`], or [`SetError::NonFinite`] if a bound overflows.
    pub fn minkowski_sum(&self, other: &BoxSet) -> Result<BoxSet, SetError> {
        if other.dim() != self.dim() {
            return Err(SetError::DimensionMismatch {
                what: "dimension of the second box",
                expected: self.dim(),
                found: other.dim(),
            });
        }
        BoxSet::new(&self.lower + &other.lower, &self.upper + &other.upper)
    }

    /// Whether `|lower_i + upper_i| <= tol` for all i, i.e. the box equals its reflection
    /// `-B` up to `tol`.
    pub fn is_symmetric_about_origin(&self, tol: f64) -> bool {
        self.lower
            .iter()
            .zip(self.upper.iter())
            .all(|(&l, &u)| (l + u).abs() <= tol)
    }
}

impl SupportFunction for BoxSet {
    fn dim(&self) -> usize {
        BoxSet::dim(self)
    }

    /// Closed form `sum_i max(d_i l_i, d_i u_i)`.
    fn support(&self, direction: &DVector<f64>) -> Result<f64, SetError> {
        check_direction(BoxSet::dim(self), direction)?;
        Ok(direction
            .iter()
            .zip(self.lower().iter().zip(self.upper().iter()))
            .map(|(&d, (&l, &u))| (d * l).max(d * u))
            .sum())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sets::fixtures::v;

    #[test]
    fn construction_validates_bounds() {
        assert!(BoxSet::new(v(&[0.0, 1.0]), v(&[0.0, 2.0])).is_ok());
        assert_eq!(
            BoxSet::new(v(&[0.0, 3.0]), v(&[1.0, 2.0])),
            Err(SetError::InvalidBox {
                index: 1,
                lower: 3.0,
                upper: 2.0
            })
        );
        assert!(matches!(
            BoxSet::new(v(&[0.0]), v(&[1.0, 2.0])),
            Err(SetError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            BoxSet::new(v(&[f64::NEG_INFINITY]), v(&[1.0])),
            Err(SetError::NonFinite { .. })
        ));
        assert!(matches!(
            BoxSet::new(v(&[]), v(&[])),
            Err(SetError::ZeroDimension { .. })
        ));
        assert!(matches!(
            BoxSet::symmetric(v(&[1.0, -0.5])),
            Err(SetError::InvalidBox { index: 1, .. })
        ));
    }

    #[test]
    fn accessors_and_membership() {
        let bx = BoxSet::new(v(&[-1.0, 0.0]), v(&[3.0, 1.0])).unwrap();
        assert_eq!(bx.dim(), 2);
        assert_eq!(bx.center(), v(&[1.0, 0.5]));
        assert!(bx.contains(&v(&[3.0, 0.0]), 0.0).unwrap());
        assert!(!bx.contains(&v(&[3.1, 0.0]), 0.0).unwrap());
        assert!(bx.contains(&v(&[3.1, 0.0]), 0.2).unwrap());
        assert!(bx.contains(&v(&[1.0]), 0.0).is_err());
        assert!(bx.contains(&v(&[1.0, f64::NAN]), 0.0).is_err());
        assert!(bx.contains(&v(&[1.0, 0.5]), -1.0).is_err());
    }

    #[test]
    fn minkowski_sum_adds_bounds() {
        let a = BoxSet::new(v(&[-1.0, 0.0]), v(&[3.0, 1.0])).unwrap();
        let b = BoxSet::symmetric(v(&[0.5, 2.0])).unwrap();
        let s = a.minkowski_sum(&b).unwrap();
        assert_eq!(s.lower(), &v(&[-1.5, -2.0]));
        assert_eq!(s.upper(), &v(&[3.5, 3.0]));
        assert!(a
            .minkowski_sum(&BoxSet::symmetric(v(&[1.0])).unwrap())
            .is_err());
        let huge = BoxSet::new(v(&[0.0]), v(&[f64::MAX])).unwrap();
        assert!(matches!(
            huge.minkowski_sum(&huge),
            Err(SetError::NonFinite { .. })
        ));
    }

    #[test]
    fn origin_symmetry() {
        assert!(BoxSet::symmetric(v(&[1.0, 2.0]))
            .unwrap()
            .is_symmetric_about_origin(0.0));
        let shifted = BoxSet::new(v(&[-1.0, -2.0]), v(&[1.0, 2.1])).unwrap();
        assert!(!shifted.is_symmetric_about_origin(0.05));
        assert!(shifted.is_symmetric_about_origin(0.15));
    }

    #[test]
    fn box_support_closed_form() {
        let bx = BoxSet::new(v(&[-1.0, 2.0]), v(&[3.0, 5.0])).unwrap();
        assert_eq!(bx.support(&v(&[1.0, 1.0])).unwrap(), 8.0);
        assert_eq!(bx.support(&v(&[-1.0, 2.0])).unwrap(), 11.0);
        assert_eq!(bx.support(&v(&[0.0, -1.0])).unwrap(), -2.0);
        assert!(matches!(
            bx.support(&v(&[1.0])),
            Err(SetError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            bx.support(&v(&[1.0, f64::NAN])),
            Err(SetError::NonFinite { .. })
        ));
    }
}
