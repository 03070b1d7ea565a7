//! Small inputs shared by the sets' unit tests.

use nalgebra::{DMatrix, DVector};

use super::HPolytope;

/// A vector from its entries.
pub(super) fn v(data: &[f64]) -> DVector<f64> {
    DVector::from_row_slice(data)
}

/// A `rows` × `cols` matrix from its entries, row by row.
pub(super) fn mat(rows: usize, cols: usize, data: &[f64]) -> DMatrix<f64> {
    DMatrix::from_row_slice(rows, cols, data)
}

/// The triangle with vertices (0, 0), (2, 0), (0, 1).
pub(super) fn triangle() -> HPolytope {
    HPolytope::new(
        mat(3, 2, &[-1.0, 0.0, 0.0, -1.0, 1.0, 2.0]),
        v(&[0.0, 0.0, 2.0]),
    )
    .unwrap()
}
