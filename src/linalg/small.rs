//! Matrix–vector products for the online step. At the sizes of an MPC step (a few to a few
//! hundred rows) nalgebra's general `gemv` spends much of its time in dispatch and checks; one
//! axpy per column of a column-major matrix vectorizes over the rows and has no call overhead.

use nalgebra::DMatrix;

/// out += alpha · M v, for a column-major M with `out.len()` rows and `v.len()` columns.
///
/// The lengths are the caller's invariant (workspaces sized once from M); a mismatch is
/// caught by the debug assertion and, in release builds, processes the common part only.
#[inline]
pub fn add_mat_vec(m: &DMatrix<f64>, v: &[f64], alpha: f64, out: &mut [f64]) {
    debug_assert_eq!(m.nrows(), out.len());
    debug_assert_eq!(m.ncols(), v.len());
    let rows = m.nrows();
    if rows == 0 {
        return;
    }
    for (col, &vk) in m.as_slice().chunks_exact(rows).zip(v) {
        let f = alpha * vk;
        for (o, &c) in out.iter_mut().zip(col) {
            *o += c * f;
        }
    }
}

/// out = alpha · M v (see [`add_mat_vec`]).
#[inline]
pub fn mat_vec(m: &DMatrix<f64>, v: &[f64], alpha: f64, out: &mut [f64]) {
    out.fill(0.0);
    add_mat_vec(m, v, alpha, out);
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::DVector;

    #[test]
    fn agrees_with_nalgebra() {
        let m = DMatrix::from_fn(5, 3, |i, j| (i * 3 + j) as f64 * 0.7 - 2.0);
        let v = DVector::from_vec(vec![1.5, -0.25, 3.0]);
        let mut out = DVector::from_element(5, 1.0);
        add_mat_vec(&m, v.as_slice(), -2.0, out.as_mut_slice());
        let expect = DVector::from_element(5, 1.0) - &m * &v * 2.0;
        assert!((out - &expect).amax() < 1e-14);
        let mut o2 = DVector::from_element(5, 9.0);
        mat_vec(&m, v.as_slice(), 1.0, o2.as_mut_slice());
        assert!((o2 - &m * &v).amax() < 1e-14);
        // No rows: nothing to do.
        let e = DMatrix::<f64>::zeros(0, 3);
        mat_vec(&e, v.as_slice(), 1.0, &mut []);
    }
}
