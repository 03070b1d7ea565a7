//! Minkowski sums of polytopes computed from support values: the outer approximation by
//! given normals and the exact sum of two H-polytopes. These sit above both the support
//! functions and the polytopes, so neither of those modules depends on the other's users.

use nalgebra::{DMatrix, DVector};

use crate::linalg::all_finite;
use crate::sets::error::SetError;
use crate::sets::polytope::HPolytope;
use crate::sets::support::{finite_support, SupportFunction};
use crate::sets::validate::check_same_dim;

/// Tolerance of the redundancy removal that follows [`minkowski_sum`], relative to the sum's
/// size (its largest offset with unit rows): rows whose constraint is implied to within this
/// fraction of the size are dropped, in any units.
const MINKOWSKI_REDUNDANCY_TOL: f64 = 1e-9;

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
    use crate::sets::fixtures::{mat, triangle, v};
    use crate::sets::BoxSet;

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
