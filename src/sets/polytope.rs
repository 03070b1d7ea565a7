//! Polyhedra in halfspace form `{x : A x <= b}`.

use nalgebra::{DMatrix, DVector};

use crate::linalg::all_finite;
use crate::sets::box_set::BoxSet;
use crate::sets::error::SetError;
use crate::sets::lp::{solve_lp, LpOutcome, PreparedLp};
use crate::sets::support::SupportFunction;
use crate::sets::validate::{check_direction, check_point, check_same_dim, check_tolerance};

/// Recession directions are sought in `[-1, 1]^n`, so any nonzero one has a coordinate of
/// modulus 1; LP noise is far below this threshold, which makes the test robust.
const RECESSION_THRESHOLD: f64 = 0.5;

/// The polyhedron `{x in R^n : A x <= b}` (called a polytope even when unbounded).
///
/// Invariants (enforced by [`HPolytope::new`]): `n >= 1`, `b.len() == A.nrows()`, all
/// entries finite. Rows are not normalized. `A` may have no rows (the set is `R^n`), and
/// rows of `A` that are exactly zero are allowed: `0'x <= b_j` holds everywhere when
/// `b_j >= 0` and makes the set empty when `b_j < 0`, which is how an empty set is
/// represented (e.g. by [`HPolytope::remove_redundant`]). Emptiness is a property of the
/// value, checked by [`HPolytope::is_empty`], not a construction error.
///
/// ```
/// use dsmpc::sets::{HPolytope, SupportFunction};
/// use nalgebra::{dmatrix, dvector};
///
/// // The triangle x ≥ 0, y ≥ 0, x + y ≤ 1.
/// let p = HPolytope::new(dmatrix![-1.0, 0.0; 0.0, -1.0; 1.0, 1.0], dvector![0.0, 0.0, 1.0])?;
/// assert!(!p.is_empty()? && p.is_bounded()?);
/// assert!((p.support(&dvector![2.0, 1.0])? - 2.0).abs() < 1e-9);
/// assert!(p.contains(&dvector![0.2, 0.2], 0.0)?);
/// # Ok::<(), dsmpc::sets::SetError>(())
/// ```
#[derive(Debug, Clone, PartialEq)]
pub struct HPolytope {
    a: DMatrix<f64>,
    b: DVector<f64>,
}

impl HPolytope {
    /// Builds `{x : A x <= b}`.
    ///
    /// # Errors
    /// [`SetError::ZeroDimension`] if `A` has no columns, [`SetError::DimensionMismatch`] if
    /// `b.len() != A.nrows()`, [`SetError::NonFinite`] for non-finite entries.
    pub fn new(a: DMatrix<f64>, b: DVector<f64>) -> Result<Self, SetError> {
        if a.ncols() == 0 {
            return Err(SetError::ZeroDimension { what: "polytope" });
        }
        check_same_dim("length of b (rows of A)", a.nrows(), b.len())?;
        if !all_finite(&a) {
            return Err(SetError::NonFinite { what: "A" });
        }
        if !b.iter().all(|v| v.is_finite()) {
            return Err(SetError::NonFinite { what: "b" });
        }
        Ok(Self { a, b })
    }

    /// Builds a polytope from data that is valid by construction.
    pub(crate) fn from_parts_unchecked(a: DMatrix<f64>, b: DVector<f64>) -> Self {
        debug_assert!(a.ncols() > 0 && a.nrows() == b.len());
        Self { a, b }
    }

    /// The canonical empty set `{x in R^dim : 0'x <= -1}`.
    pub(crate) fn empty(dim: usize) -> Self {
        Self::from_parts_unchecked(DMatrix::zeros(1, dim), DVector::from_element(1, -1.0))
    }

    /// Constraint matrix A.
    pub fn a(&self) -> &DMatrix<f64> {
        &self.a
    }

    /// Right-hand side b.
    pub fn b(&self) -> &DVector<f64> {
        &self.b
    }

    /// Dimension n of the ambient space.
    pub fn dim(&self) -> usize {
        self.a.ncols()
    }

    /// Number of rows of A.
    pub fn n_constraints(&self) -> usize {
        self.a.nrows()
    }

    /// Whether `a_j'x <= b_j + tol` for every row j (`tol` is an absolute slack per row, so
    /// its meaning depends on the scaling of the rows).
    ///
    /// # Errors
    /// Dimension mismatch, non-finite `x`, or a negative/non-finite `tol`.
    pub fn contains(&self, x: &DVector<f64>, tol: f64) -> Result<bool, SetError> {
        check_point(self.dim(), x)?;
        check_tolerance("HPolytope::contains", tol)?;
        let ax = &self.a * x;
        Ok(ax.iter().zip(self.b.iter()).all(|(&l, &r)| l <= r + tol))
    }

    /// The set's rows prepared for several LPs (support values in many directions).
    pub(crate) fn prepared(&self) -> Result<PreparedLp, SetError> {
        PreparedLp::new(&self.a, &self.b)?.ok_or(SetError::Empty)
    }

    /// Intersection `{x : A1 x <= b1, A2 x <= b2}` (rows stacked, no simplification).
    ///
    /// # Errors
    /// [`SetError::DimensionMismatch`] if the dimensions differ.
    pub fn intersect(&self, other: &HPolytope) -> Result<HPolytope, SetError> {
        check_same_dim("dimension of the second polytope", self.dim(), other.dim())?;
        let (m1, m2, n) = (self.n_constraints(), other.n_constraints(), self.dim());
        let mut a = DMatrix::<f64>::zeros(m1 + m2, n);
        a.view_mut((0, 0), (m1, n)).copy_from(&self.a);
        a.view_mut((m1, 0), (m2, n)).copy_from(&other.a);
        let b = DVector::from_iterator(m1 + m2, self.b.iter().chain(other.b.iter()).copied());
        Ok(Self::from_parts_unchecked(a, b))
    }

    /// Chebyshev center: the center `x` and radius `r` of a largest Euclidean ball
    /// `{x + u : ||u||_2 <= r}` inside the set, from the LP
    /// `max r s.t. a_j'x + ||a_j||_2 r <= b_j, r >= 0`.
    ///
    /// Returns `Ok(None)` if the set is empty and `r = 0` if it is nonempty without interior.
    /// If the set contains balls of every radius (e.g. a halfspace), the radius is
    /// `f64::INFINITY` and the point is the center of some inscribed ball of radius 1.
    ///
    /// # Errors
    /// [`SetError::Solver`] if the LP fails.
    pub fn chebyshev_center(&self) -> Result<Option<(DVector<f64>, f64)>, SetError> {
        let n = self.dim();
        let m = self.n_constraints();
        // Variables (x, r); the last two rows are -r <= 0 and, for the fallback, r <= 1.
        let mut a = DMatrix::<f64>::zeros(m + 2, n + 1);
        let mut b = DVector::<f64>::zeros(m + 2);
        a.view_mut((0, 0), (m, n)).copy_from(&self.a);
        for j in 0..m {
            // Unit rows make r a Euclidean radius and keep rows of any scale representable.
            let (unit, offset) = unit_row(self.a.row(j).iter().copied(), self.b[j]);
            if unit.iter().all(|&v| v == 0.0) {
                b[j] = if offset < 0.0 { -1.0 } else { 0.0 };
                continue;
            }
            for (i, &v) in unit.iter().enumerate() {
                a[(j, i)] = v;
            }
            a[(j, n)] = 1.0;
            b[j] = offset;
        }
        a[(m, n)] = -1.0;
        a[(m + 1, n)] = 1.0;
        b[m + 1] = 1.0;
        let mut c = DVector::<f64>::zeros(n + 1);
        c[n] = -1.0;

        let uncapped_a = a.rows(0, m + 1).into_owned();
        let uncapped_b = b.rows(0, m + 1).into_owned();
        match solve_lp(&c, &uncapped_a, &uncapped_b)? {
            LpOutcome::Optimal { x, .. } => return Ok(Some(split_center(&x, n))),
            LpOutcome::Infeasible => return Ok(None),
            LpOutcome::Unbounded => {}
        }
        match solve_lp(&c, &a, &b)? {
            LpOutcome::Optimal { x, .. } => Ok(Some((x.rows(0, n).into_owned(), f64::INFINITY))),
            other => Err(SetError::Solver {
                reason: format!(
                    "Chebyshev LP with radius capped at 1 returned {other:?} although the uncapped one was unbounded"
                ),
            }),
        }
    }

    /// Whether the set is empty, decided by the feasibility of the Chebyshev-ball LP (up to
    /// the LP solver's feasibility tolerance of about 1e-10).
    ///
    /// # Errors
    /// [`SetError::Solver`] if the LP fails.
    pub fn is_empty(&self) -> Result<bool, SetError> {
        Ok(self.chebyshev_center()?.is_none())
    }

    /// Whether the set is bounded. The empty set is bounded. Otherwise the set is bounded
    /// iff its recession cone `{d : A d <= 0}` is `{0}`, decided by the `2n` LPs
    /// `max +-d_i s.t. A d <= 0, -1 <= d <= 1` (all optima must be 0).
    ///
    /// # Errors
    /// [`SetError::Solver`] if an LP fails.
    pub fn is_bounded(&self) -> Result<bool, SetError> {
        if self.is_empty()? {
            return Ok(true);
        }
        // The recession cone only depends on the normals' directions: unit rows keep the LP
        // well scaled whatever the magnitude of the data.
        let unit = self.with_unit_rows();
        let n = self.dim();
        let m = unit.n_constraints();
        let mut a = DMatrix::<f64>::zeros(m + 2 * n, n);
        a.view_mut((0, 0), (m, n)).copy_from(&unit.a);
        let mut b = DVector::<f64>::zeros(m + 2 * n);
        for i in 0..n {
            a[(m + i, i)] = 1.0;
            a[(m + n + i, i)] = -1.0;
            b[m + i] = 1.0;
            b[m + n + i] = 1.0;
        }
        // One LP per signed coordinate over the same rows: warm-started.
        let Some(mut lp) = PreparedLp::new(&a, &b)? else {
            return Err(SetError::Solver {
                reason: "recession-cone LP has a zero row with a negative offset".to_string(),
            });
        };
        for i in 0..n {
            for sign in [1.0, -1.0] {
                let mut c = DVector::<f64>::zeros(n);
                c[i] = -sign;
                match lp.minimize(&c)? {
                    LpOutcome::Optimal { value, .. } => {
                        if -value > RECESSION_THRESHOLD {
                            return Ok(false);
                        }
                    }
                    other => {
                        return Err(SetError::Solver {
                            reason: format!(
                                "recession-cone LP (feasible and bounded by construction) returned {other:?}"
                            ),
                        })
                    }
                }
            }
        }
        Ok(true)
    }

    /// The same set with unit-norm rows (zero rows kept as `0 <= -1` when they make the set
    /// empty and dropped otherwise; rows whose offset is beyond `f64`'s range after scaling
    /// dropped as vacuous). Scale-safe: rows of any magnitude, from `1e-300` to `1e300`, are
    /// normalized without underflow or overflow.
    pub fn with_unit_rows(&self) -> HPolytope {
        let n = self.dim();
        let mut rows: Vec<f64> = Vec::with_capacity(self.a.len());
        let mut offsets: Vec<f64> = Vec::with_capacity(self.b.len());
        for (row, &bj) in self.a.row_iter().zip(self.b.iter()) {
            let (unit, offset) = unit_row(row.iter().copied(), bj);
            if offset == f64::INFINITY || (unit.iter().all(|&v| v == 0.0) && offset >= 0.0) {
                continue;
            }
            if unit.iter().all(|&v| v == 0.0) || offset == f64::NEG_INFINITY {
                return Self::empty(n);
            }
            rows.extend(unit);
            offsets.push(offset);
        }
        Self::from_parts_unchecked(
            DMatrix::from_row_slice(offsets.len(), n, &rows),
            DVector::from_vec(offsets),
        )
    }

    /// Smallest axis-aligned box containing the set: `upper_i = sigma(e_i)`,
    /// `lower_i = -sigma(-e_i)` by `2n` LPs.
    ///
    /// # Errors
    /// [`SetError::Empty`] for an empty set, [`SetError::Unbounded`] (with the offending
    /// coordinate direction) for an unbounded one, [`SetError::Solver`] if an LP fails.
    pub fn bounding_box(&self) -> Result<BoxSet, SetError> {
        if self.is_empty()? {
            return Err(SetError::Empty);
        }
        let n = self.dim();
        let mut lower = DVector::<f64>::zeros(n);
        let mut upper = DVector::<f64>::zeros(n);
        let mut lp = self.prepared()?;
        for i in 0..n {
            let mut e = DVector::<f64>::zeros(n);
            e[i] = 1.0;
            let hi = support_of(&mut lp, &e)?;
            let lo = -support_of(&mut lp, &(-e))?;
            // For a set that is flat in coordinate i the two LP optima can cross by the
            // solver tolerance; the midpoint is then the best estimate of both bounds.
            if lo > hi {
                let mid = 0.5 * (lo + hi);
                lower[i] = mid;
                upper[i] = mid;
            } else {
                lower[i] = lo;
                upper[i] = hi;
            }
        }
        BoxSet::new(lower, upper)
    }

    /// Exact Pontryagin difference `P - Y = {x : x + Y subset of P}
    /// = {x : a_j'x <= b_j - sigma_Y(a_j)}`, one support evaluation per row of A.
    ///
    /// If `Y` is unbounded along some row normal, no translate of `Y` fits and the result
    /// is the empty set `{x : 0'x <= -1}`. The result may be empty in other cases too;
    /// check with [`HPolytope::is_empty`].
    ///
    /// # Errors
    /// [`SetError::DimensionMismatch`], [`SetError::Empty`] if `Y` is empty (the difference
    /// would be all of R^n, which almost certainly signals a modelling error), and errors
    /// of `Y`'s support function.
    pub fn pontryagin_difference(&self, y: &dyn SupportFunction) -> Result<HPolytope, SetError> {
        check_same_dim("dimension of the subtracted set", self.dim(), y.dim())?;
        let mut b = self.b.clone();
        for (j, row) in self.a.row_iter().enumerate() {
            match y.support(&row.transpose()) {
                Ok(s) => b[j] -= s,
                Err(SetError::Unbounded { .. }) => return Ok(Self::empty(self.dim())),
                Err(e) => return Err(e),
            }
        }
        Self::new(self.a.clone(), b)
    }
}

impl SupportFunction for HPolytope {
    fn dim(&self) -> usize {
        HPolytope::dim(self)
    }

    /// The LP `max d'x s.t. A x <= b`.
    fn support(&self, direction: &DVector<f64>) -> Result<f64, SetError> {
        check_direction(HPolytope::dim(self), direction)?;
        match solve_lp(&(-direction), self.a(), self.b())? {
            LpOutcome::Optimal { value, .. } => Ok(-value),
            LpOutcome::Infeasible => Err(SetError::Empty),
            LpOutcome::Unbounded => Err(SetError::Unbounded {
                direction: direction.iter().copied().collect(),
            }),
        }
    }
}

/// The box's halfspace form, defined here so that the box module needs nothing of the
/// polytope one.
impl BoxSet {
    /// The same set in halfspace form `[I; -I] x <= [upper; -lower]`.
    pub fn to_polytope(&self) -> HPolytope {
        let n = self.dim();
        let mut a = DMatrix::<f64>::zeros(2 * n, n);
        let mut b = DVector::<f64>::zeros(2 * n);
        for i in 0..n {
            a[(i, i)] = 1.0;
            b[i] = self.upper()[i];
            a[(n + i, i)] = -1.0;
            b[n + i] = -self.lower()[i];
        }
        HPolytope::from_parts_unchecked(a, b)
    }
}

impl From<&BoxSet> for HPolytope {
    /// The box's halfspace form, as [`BoxSet::to_polytope`].
    fn from(bx: &BoxSet) -> Self {
        bx.to_polytope()
    }
}

/// `sigma(d)` by a prepared (warm-started) LP over the set's rows.
pub(crate) fn support_of(lp: &mut PreparedLp, d: &DVector<f64>) -> Result<f64, SetError> {
    match lp.minimize(&(-d))? {
        LpOutcome::Optimal { value, .. } => Ok(-value),
        LpOutcome::Infeasible => Err(SetError::Empty),
        LpOutcome::Unbounded => Err(SetError::Unbounded {
            direction: d.iter().copied().collect(),
        }),
    }
}

/// Whether the hyperplane of `a'x <= b` misses the box `[lower, upper]` (bounds may be
/// infinite) with a margin of 1e-9 (1 + |b|): then the row is redundant for every set inside
/// the box. Strictly: the hyperplane of a facet touches the set, hence the box, while a row
/// that only touches the box may be the facet the box itself came from.
pub(crate) fn row_misses_box(
    row: impl Iterator<Item = f64>,
    b: f64,
    lower: &[f64],
    upper: &[f64],
) -> bool {
    let over_box: f64 = row
        .zip(lower.iter().zip(upper))
        .map(|(v, (&l, &u))| {
            if v > 0.0 {
                v * u
            } else if v < 0.0 {
                v * l
            } else {
                0.0
            }
        })
        .sum();
    over_box < b - 1e-9 * (1.0 + b.abs())
}

fn split_center(z: &DVector<f64>, n: usize) -> (DVector<f64>, f64) {
    // The LP enforces r >= 0 only up to its feasibility tolerance.
    (z.rows(0, n).into_owned(), z[n].max(0.0))
}

/// `(a / |a|, b / |a|)` computed through `a / max|a_i|`, so that neither the norm nor the
/// quotients underflow or overflow for rows of extreme magnitude. A zero row gives a zero
/// normal and `b` itself (its sign is what matters).
pub(super) fn unit_row(a: impl Iterator<Item = f64> + Clone, b: f64) -> (Vec<f64>, f64) {
    let amax = a.clone().fold(0.0_f64, |m, v| m.max(v.abs()));
    if amax == 0.0 {
        return (a.map(|_| 0.0).collect(), b);
    }
    let scaled: Vec<f64> = a.map(|v| v / amax).collect();
    let norm = scaled.iter().map(|v| v * v).sum::<f64>().sqrt();
    let unit = scaled.iter().map(|v| v / norm).collect();
    (unit, b / amax / norm)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sets::fixtures::{mat, triangle, v};

    fn unit_box(n: usize) -> HPolytope {
        BoxSet::symmetric(DVector::from_element(n, 1.0))
            .unwrap()
            .to_polytope()
    }

    #[test]
    fn construction_validates_data() {
        assert!(matches!(
            HPolytope::new(mat(2, 1, &[1.0, -1.0]), v(&[1.0])),
            Err(SetError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            HPolytope::new(DMatrix::zeros(1, 0), v(&[1.0])),
            Err(SetError::ZeroDimension { .. })
        ));
        assert!(matches!(
            HPolytope::new(mat(1, 1, &[f64::NAN]), v(&[1.0])),
            Err(SetError::NonFinite { what: "A" })
        ));
        assert!(matches!(
            HPolytope::new(mat(1, 1, &[1.0]), v(&[f64::INFINITY])),
            Err(SetError::NonFinite { what: "b" })
        ));
        // Zero rows and zero-row matrices are valid data.
        let p = HPolytope::new(mat(1, 2, &[0.0, 0.0]), v(&[-1.0])).unwrap();
        assert_eq!((p.dim(), p.n_constraints()), (2, 1));
        assert!(HPolytope::new(DMatrix::zeros(0, 3), DVector::zeros(0)).is_ok());
    }

    #[test]
    fn membership_and_intersection() {
        let triangle = HPolytope::new(
            mat(3, 2, &[-1.0, 0.0, 0.0, -1.0, 1.0, 1.0]),
            v(&[0.0, 0.0, 1.0]),
        )
        .unwrap();
        assert!(triangle.contains(&v(&[0.2, 0.3]), 0.0).unwrap());
        assert!(!triangle.contains(&v(&[0.6, 0.6]), 0.0).unwrap());
        assert!(triangle.contains(&v(&[0.6, 0.6]), 0.25).unwrap());
        assert!(triangle.contains(&v(&[0.6]), 0.0).is_err());
        let both = triangle.intersect(&unit_box(2)).unwrap();
        assert_eq!(both.n_constraints(), 7);
        assert_eq!(both.a().row(3), unit_box(2).a().row(0));
        assert!(triangle.intersect(&unit_box(3)).is_err());
    }

    #[test]
    fn chebyshev_center_of_unit_box() {
        let (center, radius) = unit_box(3).chebyshev_center().unwrap().unwrap();
        assert!(center.amax() < 1e-8);
        assert!((radius - 1.0).abs() < 1e-8);
    }

    #[test]
    fn chebyshev_center_of_triangle_and_flat_set() {
        // Right triangle with legs 1: inradius (2 - sqrt 2) / 2 at (r, r).
        let triangle = HPolytope::new(
            mat(3, 2, &[-1.0, 0.0, 0.0, -1.0, 1.0, 1.0]),
            v(&[0.0, 0.0, 1.0]),
        )
        .unwrap();
        let (center, radius) = triangle.chebyshev_center().unwrap().unwrap();
        let r = (2.0 - 2.0_f64.sqrt()) / 2.0;
        assert!((radius - r).abs() < 1e-8);
        assert!((center - v(&[r, r])).amax() < 1e-8);
        // A segment in the plane has no interior but is not empty.
        let segment = HPolytope::new(
            mat(4, 2, &[1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0]),
            v(&[1.0, 0.0, 0.0, 0.0]),
        )
        .unwrap();
        let (center, radius) = segment.chebyshev_center().unwrap().unwrap();
        assert!(radius < 1e-8);
        assert!(segment.contains(&center, 1e-8).unwrap());
        assert!(!segment.is_empty().unwrap());
    }

    #[test]
    fn halfspace_has_unbounded_radius_and_is_unbounded() {
        let half = HPolytope::new(mat(1, 2, &[1.0, 1.0]), v(&[2.0])).unwrap();
        let (center, radius) = half.chebyshev_center().unwrap().unwrap();
        assert_eq!(radius, f64::INFINITY);
        // The returned point is the center of an inscribed unit ball.
        assert!(center.sum() <= 2.0 - 2.0_f64.sqrt() + 1e-8);
        assert!(!half.is_bounded().unwrap());
        assert!(!half.is_empty().unwrap());
        assert!(matches!(
            half.bounding_box(),
            Err(SetError::Unbounded { .. })
        ));
        let whole_space = HPolytope::new(DMatrix::zeros(0, 2), DVector::zeros(0)).unwrap();
        assert!(!whole_space.is_bounded().unwrap());
        // A slab is unbounded along its face although its Chebyshev radius is finite.
        let slab = HPolytope::new(mat(2, 2, &[1.0, 0.0, -1.0, 0.0]), v(&[1.0, 1.0])).unwrap();
        let (_, radius) = slab.chebyshev_center().unwrap().unwrap();
        assert!((radius - 1.0).abs() < 1e-8);
        assert!(!slab.is_bounded().unwrap());
    }

    #[test]
    fn contradicting_halfspaces_are_empty() {
        let p = HPolytope::new(mat(2, 2, &[1.0, 1.0, -1.0, -1.0]), v(&[1.0, -2.0])).unwrap();
        assert!(p.is_empty().unwrap());
        assert_eq!(p.chebyshev_center().unwrap(), None);
        assert!(p.is_bounded().unwrap());
        assert_eq!(p.bounding_box(), Err(SetError::Empty));
        let by_zero_row = HPolytope::new(mat(2, 1, &[0.0, 1.0]), v(&[-1.0, 1.0])).unwrap();
        assert!(by_zero_row.is_empty().unwrap());
        assert!(!unit_box(2).is_empty().unwrap());
    }

    #[test]
    fn boundedness_of_box_and_triangle() {
        assert!(unit_box(3).is_bounded().unwrap());
        let triangle = HPolytope::new(
            mat(3, 2, &[-1.0, 0.0, 0.0, -1.0, 1.0, 1.0]),
            v(&[0.0, 0.0, 1.0]),
        )
        .unwrap();
        assert!(triangle.is_bounded().unwrap());
        let wedge = HPolytope::new(mat(2, 2, &[-1.0, 0.0, 0.0, -1.0]), v(&[0.0, 0.0])).unwrap();
        assert!(!wedge.is_bounded().unwrap());
    }

    #[test]
    fn redundant_rows_are_removed() {
        // Unit box plus x + y <= 3 (redundant), 2x <= 2 (duplicate of x <= 1 after scaling)
        // and the zero row 0 <= 5.
        let bx = unit_box(2);
        let extra = HPolytope::new(
            mat(3, 2, &[1.0, 1.0, 2.0, 0.0, 0.0, 0.0]),
            v(&[3.0, 2.0, 5.0]),
        )
        .unwrap();
        let p = bx.intersect(&extra).unwrap();
        let reduced = p.remove_redundant(1e-9).unwrap();
        assert_eq!(reduced.n_constraints(), 4);
        let mut rows: Vec<(Vec<f64>, f64)> = reduced
            .a()
            .row_iter()
            .zip(reduced.b().iter())
            .map(|(r, &b)| (r.iter().copied().collect(), b))
            .collect();
        rows.sort_by(|x, y| x.partial_cmp(y).unwrap());
        let expected = vec![
            (vec![-1.0, 0.0], 1.0),
            (vec![0.0, -1.0], 1.0),
            (vec![0.0, 1.0], 1.0),
            (vec![1.0, 0.0], 1.0),
        ];
        assert_eq!(rows, expected);
    }

    #[test]
    fn weakly_redundant_row_through_a_vertex_is_removed() {
        // x + y <= 2 touches the unit box only at the vertex (1, 1).
        let p = unit_box(2)
            .intersect(&HPolytope::new(mat(1, 2, &[1.0, 1.0]), v(&[2.0])).unwrap())
            .unwrap();
        assert_eq!(p.remove_redundant(1e-9).unwrap().n_constraints(), 4);
        // x + y <= 1.5 cuts a corner and must stay.
        let cut = unit_box(2)
            .intersect(&HPolytope::new(mat(1, 2, &[1.0, 1.0]), v(&[1.5])).unwrap())
            .unwrap();
        assert_eq!(cut.remove_redundant(1e-9).unwrap().n_constraints(), 5);
    }

    #[test]
    fn redundancy_removal_of_degenerate_inputs() {
        let empty = HPolytope::new(mat(2, 1, &[1.0, -1.0]), v(&[0.0, -1.0])).unwrap();
        let reduced = empty.remove_redundant(1e-9).unwrap();
        assert_eq!(reduced, HPolytope::empty(1));
        assert!(reduced.is_empty().unwrap());
        let trivial = HPolytope::new(mat(1, 2, &[0.0, 0.0]), v(&[1.0])).unwrap();
        assert_eq!(trivial.remove_redundant(1e-9).unwrap().n_constraints(), 0);
        assert!(matches!(
            unit_box(2).remove_redundant(-1.0),
            Err(SetError::InvalidTolerance { .. })
        ));
    }

    /// Rows of magnitude 1e-300 or 1e300 describe the same set as unit rows; the plain norm
    /// would underflow (or overflow) and call the box ±0.1 unbounded.
    #[test]
    fn unit_rows_at_extreme_scales() {
        for s in [1e-300, 1e-160, 1.0, 1e160, 1e300] {
            let p = HPolytope::new(
                mat(4, 2, &[s, 0.0, -s, 0.0, 0.0, s, 0.0, -s]),
                v(&[0.1 * s, 0.1 * s, 0.2 * s, 0.2 * s]),
            )
            .unwrap();
            let u = p.with_unit_rows();
            assert_eq!(u.n_constraints(), 4, "scale {s:e}");
            assert!(
                (u.b() - v(&[0.1, 0.1, 0.2, 0.2])).amax() < 1e-15,
                "scale {s:e}"
            );
            assert!(
                p.is_bounded().unwrap() && !p.is_empty().unwrap(),
                "scale {s:e}"
            );
            let (_, r) = p.chebyshev_center().unwrap().unwrap();
            assert!((r - 0.1).abs() < 1e-9, "scale {s:e}: radius {r}");
        }
        // A zero row with a negative offset empties the set; one with offset >= 0 is vacuous.
        let empty = HPolytope::new(mat(1, 2, &[0.0, 0.0]), v(&[-1.0])).unwrap();
        assert!(empty.with_unit_rows().is_empty().unwrap());
        let vacuous = HPolytope::new(mat(1, 2, &[0.0, 0.0]), v(&[1.0])).unwrap();
        assert_eq!(vacuous.with_unit_rows().n_constraints(), 0);
    }

    #[test]
    fn bounding_box_of_triangle() {
        let triangle = HPolytope::new(
            mat(3, 2, &[-1.0, -1.0, 1.0, 0.0, 0.0, 1.0]),
            v(&[0.0, 2.0, 3.0]),
        )
        .unwrap();
        // Vertices (2, -2), (2, 3) and (-3, 3).
        let bb = triangle.bounding_box().unwrap();
        assert!((bb.lower() - v(&[-3.0, -2.0])).amax() < 1e-8);
        assert!((bb.upper() - v(&[2.0, 3.0])).amax() < 1e-8);
    }

    #[test]
    fn pontryagin_difference_of_boxes() {
        let x = BoxSet::new(v(&[-2.0, -1.0]), v(&[3.0, 1.0]))
            .unwrap()
            .to_polytope();
        let y = BoxSet::new(v(&[-0.5, -0.25]), v(&[1.0, 0.25])).unwrap();
        let d = x.pontryagin_difference(&y).unwrap();
        // [l_x - l_y, u_x - u_y] = [-1.5, -0.75] x [2, 0.75].
        let bb = d.bounding_box().unwrap();
        assert!((bb.lower() - v(&[-1.5, -0.75])).amax() < 1e-8);
        assert!((bb.upper() - v(&[2.0, 0.75])).amax() < 1e-8);
        assert_eq!(d.b(), &v(&[2.0, 0.75, 1.5, 0.75]));
        // Subtracting the same box as a polytope (support by LP) gives the same offsets.
        let d_lp = x.pontryagin_difference(&y.to_polytope()).unwrap();
        assert!((d_lp.b() - d.b()).amax() < 1e-8);
        // Subtracting a box wider than X leaves nothing.
        let wide = BoxSet::symmetric(v(&[3.0, 0.1])).unwrap();
        assert!(x.pontryagin_difference(&wide).unwrap().is_empty().unwrap());
    }

    #[test]
    fn pontryagin_difference_with_unbounded_or_empty_operand() {
        let x = unit_box(2);
        let half = HPolytope::new(mat(1, 2, &[1.0, 0.0]), v(&[0.0])).unwrap();
        let d = x.pontryagin_difference(&half).unwrap();
        assert!(d.is_empty().unwrap());
        let empty = HPolytope::empty(2);
        assert_eq!(x.pontryagin_difference(&empty), Err(SetError::Empty));
        assert!(matches!(
            x.pontryagin_difference(&unit_box(3)),
            Err(SetError::DimensionMismatch { .. })
        ));
    }

    #[test]
    fn triangle_support_by_lp() {
        let t = triangle();
        // Maxima over the vertices (0, 0), (2, 0), (0, 1).
        for (d, expected) in [
            ([1.0, 1.0], 2.0),
            ([-1.0, 3.0], 3.0),
            ([-1.0, -1.0], 0.0),
            ([0.0, 0.0], 0.0),
        ] {
            let s = t.support(&v(&d)).unwrap();
            assert!(
                (s - expected).abs() < 1e-8,
                "direction {d:?}: {s} vs {expected}"
            );
        }
    }

    #[test]
    fn polytope_support_reports_unbounded_and_empty() {
        let half = HPolytope::new(mat(1, 2, &[1.0, 0.0]), v(&[1.0])).unwrap();
        assert!((half.support(&v(&[1.0, 0.0])).unwrap() - 1.0).abs() < 1e-8);
        assert_eq!(
            half.support(&v(&[0.0, 1.0])),
            Err(SetError::Unbounded {
                direction: vec![0.0, 1.0]
            })
        );
        let empty = HPolytope::new(mat(2, 1, &[1.0, -1.0]), v(&[0.0, -1.0])).unwrap();
        assert_eq!(empty.support(&v(&[1.0])), Err(SetError::Empty));
    }

    #[test]
    fn polytope_form_has_the_same_points() {
        let bx = BoxSet::new(v(&[-1.0, 0.0]), v(&[3.0, 1.0])).unwrap();
        let poly = bx.to_polytope();
        assert_eq!(poly.n_constraints(), 4);
        for point in [
            [3.0, 1.0],
            [-1.0, 0.5],
            [3.01, 0.5],
            [0.0, -0.01],
            [1.0, 0.2],
        ] {
            let x = v(&point);
            assert_eq!(
                poly.contains(&x, 0.0).unwrap(),
                bx.contains(&x, 0.0).unwrap()
            );
        }
    }
}
