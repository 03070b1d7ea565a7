//! Support functions `sigma_S(d) = max_{x in S} d'x` and set operations built on them.

use std::fmt;

use nalgebra::{DMatrix, DVector};

use crate::linalg::all_finite;
use crate::sets::box_set::BoxSet;
use crate::sets::error::SetError;
use crate::sets::lp::{solve_lp, LpOutcome};
use crate::sets::polytope::HPolytope;
use crate::sets::validate::{check_direction, check_same_dim};

/// Tolerance of the redundancy removal that follows [`minkowski_sum`], relative to the sum's
/// size (its largest offset with unit rows): rows whose constraint is implied to within this
/// fraction of the size are dropped, in any units.
const MINKOWSKI_REDUNDANCY_TOL: f64 = 1e-9;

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

/// Outer approximation of `X + Y` by the given normals (rows of `normals`):
/// `{z : n_j'z <= sigma_X(n_j) + sigma_Y(n_j)}`.
///
/// The bound along every normal is tight (it is the exact support of `X + Y`), so the result
/// equals `X + Y` whenever the normals include all facet normals of the sum. A normal along
/// which the sum is unbounded gives no constraint and is omitted; with no normals the result
/// is `R^n`.
///
/// # Errors
/// [`SetError::DimensionMismatch`], [`SetError::NonFinite`] normals, [`SetError::Empty`] if
/// `X` or `Y` is empty, and errors of the support functions.
pub fn minkowski_sum_outer(
    x: &dyn SupportFunction,
    y: &dyn SupportFunction,
    normals: &DMatrix<f64>,
) -> Result<HPolytope, SetError> {
    let n = x.dim();
    check_same_dim("dimension of the second summand", n, y.dim())?;
    check_same_dim("columns of the normal matrix", n, normals.ncols())?;
    if !all_finite(normals) {
        return Err(SetError::NonFinite { what: "normals" });
    }
    let mut rows: Vec<usize> = Vec::with_capacity(normals.nrows());
    let mut offsets: Vec<f64> = Vec::with_capacity(normals.nrows());
    for (j, row) in normals.row_iter().enumerate() {
        let d = row.transpose();
        let (sx, sy) = (x.support(&d), y.support(&d));
        // Emptiness decides the result even when the other summand is unbounded.
        if sx == Err(SetError::Empty) || sy == Err(SetError::Empty) {
            return Err(SetError::Empty);
        }
        if let (Some(a), Some(b)) = (finite_support(sx)?, finite_support(sy)?) {
            rows.push(j);
            offsets.push(a + b);
        }
    }
    let mut a = DMatrix::<f64>::zeros(rows.len(), n);
    for (r, &j) in rows.iter().enumerate() {
        a.row_mut(r).copy_from(&normals.row(j));
    }
    HPolytope::new(a, DVector::from_vec(offsets))
}

/// `Some(value)` for a finite support value, `None` for `+inf`, other errors passed on.
pub(crate) fn finite_support(value: Result<f64, SetError>) -> Result<Option<f64>, SetError> {
    match value {
        Ok(v) => Ok(Some(v)),
        Err(SetError::Unbounded { .. }) => Ok(None),
        Err(e) => Err(e),
    }
}

/// Minkowski sum `P + Q` of two H-polytopes, computed as [`minkowski_sum_outer`] over the
/// union of both constraint normal sets, followed by [`HPolytope::remove_redundant`] with
/// tolerance `1e-9` times the sum's size (its largest offset with unit rows).
///
/// This is exact in two dimensions (every edge normal of a sum of polygons is an edge normal
/// of a summand) and whenever both sets share their normal directions, such as boxes.
/// In higher dimensions facets of the sum can have normals of neither summand; the result
/// is then an outer approximation that is still tight along every normal used.
///
/// # Errors
/// [`SetError::DimensionMismatch`], [`SetError::Empty`] if either set is empty, and
/// [`SetError::Solver`] if an LP fails.
pub fn minkowski_sum(p: &HPolytope, q: &HPolytope) -> Result<HPolytope, SetError> {
    check_same_dim("dimension of the second summand", p.dim(), q.dim())?;
    // Without any constraints, emptiness would go unnoticed by the support evaluations.
    if p.is_empty()? || q.is_empty()? {
        return Err(SetError::Empty);
    }
    let normals = p.intersect(q)?;
    let sum = minkowski_sum_outer(p, q, normals.a())?;
    let size = sum.with_unit_rows().b().amax().max(f64::MIN_POSITIVE);
    sum.remove_redundant(MINKOWSKI_REDUNDANCY_TOL * size)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn v(data: &[f64]) -> DVector<f64> {
        DVector::from_row_slice(data)
    }

    fn mat(rows: usize, cols: usize, data: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, data)
    }

    fn triangle() -> HPolytope {
        // Vertices (0, 0), (2, 0), (0, 1).
        HPolytope::new(
            mat(3, 2, &[-1.0, 0.0, 0.0, -1.0, 1.0, 2.0]),
            v(&[0.0, 0.0, 2.0]),
        )
        .unwrap()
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

    #[test]
    fn minkowski_sum_of_triangle_and_box_is_exact_in_2d() {
        let bx = BoxSet::symmetric(v(&[1.0, 1.0])).unwrap().to_polytope();
        let sum = minkowski_sum(&triangle(), &bx).unwrap();
        // The sum is a hexagon with the box's 4 normals and the hypotenuse normal.
        assert_eq!(sum.n_constraints(), 5);
        // Its vertices are the sums of vertices; check a few supports against them.
        let vertices = [
            [-1.0, -1.0],
            [3.0, -1.0],
            [3.0, 1.0],
            [1.0, 2.0],
            [-1.0, 2.0],
        ];
        for d in [[1.0, 0.3], [0.2, 1.0], [-1.0, 0.5], [0.7, -1.0], [1.0, 2.0]] {
            let dv = v(&d);
            let exact = vertices
                .iter()
                .map(|p| p[0] * d[0] + p[1] * d[1])
                .fold(f64::NEG_INFINITY, f64::max);
            assert!((sum.support(&dv).unwrap() - exact).abs() < 1e-7);
        }
    }

    #[test]
    fn minkowski_sum_outer_handles_unbounded_and_empty_summands() {
        let half = HPolytope::new(mat(1, 2, &[1.0, 0.0]), v(&[0.0])).unwrap();
        let bx = BoxSet::symmetric(v(&[1.0, 1.0])).unwrap();
        let normals = bx.to_polytope().a().clone();
        let outer = minkowski_sum_outer(&half, &bx, &normals).unwrap();
        // Only +e1 gives a finite bound: x1 <= 1.
        assert_eq!(outer.n_constraints(), 1);
        assert_eq!(outer.a().row(0), mat(1, 2, &[1.0, 0.0]).row(0));
        assert!((outer.b()[0] - 1.0).abs() < 1e-8);
        let empty = HPolytope::new(mat(1, 2, &[0.0, 0.0]), v(&[-1.0])).unwrap();
        assert_eq!(
            minkowski_sum_outer(&half, &empty, &normals),
            Err(SetError::Empty)
        );
        assert_eq!(
            minkowski_sum(&bx.to_polytope(), &empty),
            Err(SetError::Empty)
        );
        assert!(minkowski_sum_outer(&half, &bx, &mat(1, 3, &[1.0, 0.0, 0.0])).is_err());
    }
}
