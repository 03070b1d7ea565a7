//! Conversion of dense matrices to Clarabel's compressed sparse column format.

use clarabel::algebra::CscMatrix;
use nalgebra::DMatrix;

/// Converts a dense matrix to CSC, storing every entry that is not exactly `0.0` (NaN and
/// infinities are kept so that the solver, not the conversion, rejects them).
pub fn dense_to_csc(m: &DMatrix<f64>) -> CscMatrix<f64> {
    to_csc_filtered(m, |_, _| true)
}

/// Converts the upper triangle (`i <= j`) of a dense square matrix to CSC, the form in which
/// Clarabel expects the quadratic cost matrix P. Entries below the diagonal are ignored, so
/// callers must pass a symmetric matrix; for a non-square matrix the entries with `i <= j`
/// are taken all the same.
pub fn dense_to_csc_upper(m: &DMatrix<f64>) -> CscMatrix<f64> {
    to_csc_filtered(m, |i, j| i <= j)
}

fn to_csc_filtered(m: &DMatrix<f64>, keep: impl Fn(usize, usize) -> bool) -> CscMatrix<f64> {
    let (rows, cols) = m.shape();
    let mut colptr = Vec::with_capacity(cols + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for (j, column) in m.column_iter().enumerate() {
        for (i, &v) in column.iter().enumerate() {
            if v != 0.0 && keep(i, j) {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    // Constructing the struct directly avoids `CscMatrix::new`, which asserts; the three
    // vectors are consistent by construction.
    CscMatrix {
        m: rows,
        n: cols,
        colptr,
        rowval,
        nzval,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clarabel::algebra::TriangularMatrixChecks;

    #[test]
    fn full_conversion_drops_exact_zeros_only() {
        let m = DMatrix::from_row_slice(3, 2, &[1.0, 0.0, 0.0, -2.0, 3.0, 1e-300]);
        let csc = dense_to_csc(&m);
        assert_eq!((csc.m, csc.n), (3, 2));
        assert_eq!(csc.colptr, vec![0, 2, 4]);
        assert_eq!(csc.rowval, vec![0, 2, 1, 2]);
        assert_eq!(csc.nzval, vec![1.0, 3.0, -2.0, 1e-300]);
        assert!(csc.check_format().is_ok());
    }

    #[test]
    fn upper_conversion_keeps_upper_triangle() {
        let m = DMatrix::from_row_slice(3, 3, &[4.0, 1.0, 0.0, 1.0, 5.0, 2.0, 0.0, 2.0, 6.0]);
        let csc = dense_to_csc_upper(&m);
        assert_eq!(csc.colptr, vec![0, 1, 3, 5]);
        assert_eq!(csc.rowval, vec![0, 0, 1, 1, 2]);
        assert_eq!(csc.nzval, vec![4.0, 1.0, 5.0, 2.0, 6.0]);
        assert!(csc.check_format().is_ok());
        assert!(csc.is_triu());
    }

    #[test]
    fn empty_and_zero_matrices() {
        let zero = dense_to_csc(&DMatrix::zeros(2, 3));
        assert_eq!(zero.colptr, vec![0, 0, 0, 0]);
        assert!(zero.rowval.is_empty() && zero.nzval.is_empty());
        let empty = dense_to_csc(&DMatrix::zeros(0, 0));
        assert_eq!(empty.colptr, vec![0]);
        assert!(empty.check_format().is_ok());
    }
}
