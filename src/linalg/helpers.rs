//! Small dense-matrix predicates and decompositions shared by the solvers.
//!
//! These functions take arbitrary user matrices, so every nalgebra decomposition is run
//! through its `try_*` form with an iteration budget and guarded against the shapes and
//! values (empty, non-square, NaN) on which nalgebra would assert or loop forever.

use nalgebra::{DMatrix, Schur, SymmetricEigen, SVD};

/// Iteration budget per matrix dimension for nalgebra's iterative decompositions; generous,
/// because hitting it only happens for non-finite input, which is filtered out beforehand.
const ITERATIONS_PER_DIM: usize = 1000;

/// Relative singular-value threshold of the PBH rank test in [`is_stabilizable`]. It is
/// looser than machine precision because eigenvalues of defective matrices are only
/// accurate to about the square root of machine precision.
const PBH_REL_TOL: f64 = 1e-8;

/// Modes with modulus at least this are treated as needing stabilization in the PBH test.
const PBH_UNIT_CIRCLE_MARGIN: f64 = 1e-9;

fn iteration_budget(dim: usize) -> usize {
    ITERATIONS_PER_DIM.saturating_mul(dim.saturating_add(1))
}

/// Returns `true` when every entry of `m` is finite (neither NaN nor infinite).
pub fn all_finite(m: &DMatrix<f64>) -> bool {
    m.iter().all(|v| v.is_finite())
}

/// Largest absolute entry `max_ij |m_ij - m_ji|` of `M - M'`; `+inf` for a non-square `m`
/// and NaN if `m` has non-finite entries.
pub(crate) fn asymmetry(m: &DMatrix<f64>) -> f64 {
    if !m.is_square() {
        return f64::INFINITY;
    }
    if !all_finite(m) {
        return f64::NAN;
    }
    let n = m.nrows();
    let mut worst = 0.0_f64;
    for j in 0..n {
        for i in 0..j {
            worst = worst.max((m[(i, j)] - m[(j, i)]).abs());
        }
    }
    worst
}

/// Largest absolute entry of `m` (0 for an empty matrix).
pub(crate) fn max_abs(m: &DMatrix<f64>) -> f64 {
    m.iter().fold(0.0_f64, |acc, v| acc.max(v.abs()))
}

/// The symmetric part `(M + M') / 2` of a square matrix.
pub(crate) fn symmetrize(m: &DMatrix<f64>) -> DMatrix<f64> {
    (m + m.transpose()) * 0.5
}

/// Returns `true` when `m` is square, finite and `max_ij |m_ij - m_ji| <= tol`
/// (an absolute tolerance; scale it with the matrix if needed).
pub fn is_symmetric(m: &DMatrix<f64>, tol: f64) -> bool {
    // A NaN asymmetry or tolerance compares false, which is the answer we want.
    asymmetry(m) <= tol
}

/// Spectral radius `max_i |lambda_i(M)|` computed from the complex eigenvalues of a real
/// Schur decomposition.
///
/// Returns NaN when `m` is not square, has non-finite entries, or the Schur iteration fails,
/// so that a test such as `spectral_radius(m) < 1.0` is `false` in every doubtful case.
/// The spectral radius of an empty (0x0) matrix is 0.
pub fn spectral_radius(m: &DMatrix<f64>) -> f64 {
    if !m.is_square() || !all_finite(m) {
        return f64::NAN;
    }
    if m.is_empty() {
        return 0.0;
    }
    match eigenvalues(m) {
        Some(ev) => ev.iter().fold(0.0_f64, |acc, z| acc.max(z.norm())),
        None => f64::NAN,
    }
}

/// The complex eigenvalues of a square finite matrix from a real Schur decomposition.
///
/// nalgebra's Schur iteration with the tolerance `f64::EPSILON` can fail to converge on
/// matrices with repeated eigenvalues (e.g. the estimator's `[A I; 0 I]`, whose eigenvalue 1
/// has multiplicity n), so looser deflation tolerances and larger budgets are tried in turn;
/// `None` only if all fail.
pub fn eigenvalues(m: &DMatrix<f64>) -> Option<Vec<nalgebra::Complex<f64>>> {
    if !m.is_square() || !all_finite(m) {
        return None;
    }
    let n = m.nrows();
    for (eps, factor) in [(f64::EPSILON, 1), (1e-14, 4), (1e-12, 16), (1e-10, 64)] {
        if let Some(schur) = Schur::try_new(m.clone(), eps, iteration_budget(n) * factor) {
            return Some(schur.complex_eigenvalues().iter().copied().collect());
        }
    }
    None
}

/// Singular values of `m` in descending order, or `None` for empty/non-finite input or
/// a failed SVD.
fn singular_values(m: &DMatrix<f64>) -> Option<Vec<f64>> {
    if m.is_empty() || !all_finite(m) {
        return None;
    }
    let budget = iteration_budget(m.nrows().max(m.ncols()));
    let svd = SVD::try_new(m.clone(), false, false, f64::EPSILON, budget)?;
    Some(svd.singular_values.iter().copied().collect())
}

/// Numerical rank of `m`: the number of singular values `sigma_i > rel_tol * sigma_max`.
///
/// Returns 0 for an empty matrix, a zero matrix, and (since no rank can be certified) for a
/// matrix with non-finite entries or an SVD that fails to converge.
pub fn matrix_rank(m: &DMatrix<f64>, rel_tol: f64) -> usize {
    match singular_values(m) {
        Some(sv) => rank_from_singular_values(&sv, rel_tol),
        None => 0,
    }
}

fn rank_from_singular_values(sv: &[f64], rel_tol: f64) -> usize {
    let sigma_max = sv.iter().fold(0.0_f64, |acc, &s| acc.max(s));
    if sigma_max <= 0.0 {
        return 0;
    }
    let threshold = rel_tol.max(0.0) * sigma_max;
    sv.iter().filter(|&&s| s > threshold).count()
}

/// Orthonormal basis of the null space `{x : M x = 0}` of an `r x c` matrix, as the columns
/// of a `c x k` matrix, where `k = c - rank` with rank counted as in [`matrix_rank`].
///
/// Wide matrices (`r < c`) are padded with zero rows to `c x c` before the SVD, because a
/// thin SVD of a wide matrix does not return the right singular vectors that span the null
/// space. A matrix with no rows has the identity as null-space basis. If `m` has non-finite
/// entries or the SVD fails, no basis can be certified and a `c x 0` matrix is returned.
pub fn null_space(m: &DMatrix<f64>, rel_tol: f64) -> DMatrix<f64> {
    let (rows, cols) = m.shape();
    if cols == 0 {
        return DMatrix::zeros(0, 0);
    }
    if rows == 0 {
        return DMatrix::identity(cols, cols);
    }
    if !all_finite(m) {
        return DMatrix::zeros(cols, 0);
    }
    let padded = if rows < cols {
        let mut p = DMatrix::zeros(cols, cols);
        p.view_mut((0, 0), (rows, cols)).copy_from(m);
        p
    } else {
        m.clone()
    };
    let budget = iteration_budget(padded.nrows());
    let Some(svd) = SVD::try_new(padded, false, true, f64::EPSILON, budget) else {
        return DMatrix::zeros(cols, 0);
    };
    let Some(v_t) = svd.v_t else {
        return DMatrix::zeros(cols, 0);
    };
    let sv: Vec<f64> = svd.singular_values.iter().copied().collect();
    let rank = rank_from_singular_values(&sv, rel_tol).min(cols);
    // `v_t` is `cols x cols` here because the padded matrix has at least `cols` rows, and
    // its rows are ordered like the (descending) singular values.
    v_t.rows(rank, cols - rank).transpose()
}

/// An eigenvalue of `A` on or outside the unit circle at which the PBH test fails.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PbhFailure {
    /// Real part of the eigenvalue λ.
    pub re: f64,
    /// Imaginary part of λ.
    pub im: f64,
    /// The n-th singular value of `[A − λI, B]` over its largest (NaN if the test could not
    /// be evaluated: malformed input or a failed eigenvalue or SVD computation).
    pub relative_singular_value: f64,
}

/// PBH test for stabilizability of the discrete-time pair `(A, B)`: for every eigenvalue
/// `lambda` of `A` with `|lambda| >= 1 - 1e-9`, the complex matrix `[A - lambda I, B]` must
/// have full row rank `n`.
///
/// The complex rank is evaluated as half the real rank of the `2n x 2(n+m)` real embedding
/// `[[Re, -Im], [Im, Re]]`, with a relative singular-value threshold of `1e-8`. Returns
/// `false` for malformed input (non-square `A`, row mismatch, empty `A`, non-finite entries)
/// or if the eigenvalues cannot be computed.
pub fn is_stabilizable(a: &DMatrix<f64>, b: &DMatrix<f64>) -> bool {
    pbh_test(a, b).is_ok()
}

/// [`is_stabilizable`] with the reason: the first eigenvalue at which the test fails and how
/// far below the threshold `1e-8` its relative singular value lies.
///
/// # Errors
/// A [`PbhFailure`] naming the eigenvalue (NaN fields for malformed input).
pub fn pbh_test(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Result<(), PbhFailure> {
    let malformed = PbhFailure {
        re: f64::NAN,
        im: f64::NAN,
        relative_singular_value: f64::NAN,
    };
    let n = a.nrows();
    if n == 0 || !a.is_square() || b.nrows() != n || !all_finite(a) || !all_finite(b) {
        return Err(malformed);
    }
    let m = b.ncols();
    let Some(eigs) = eigenvalues(a) else {
        return Err(malformed);
    };
    for lambda in eigs.iter() {
        if lambda.norm() < 1.0 - PBH_UNIT_CIRCLE_MARGIN {
            continue;
        }
        let mut embed = DMatrix::<f64>::zeros(2 * n, 2 * (n + m));
        for i in 0..n {
            for j in 0..n {
                let re = a[(i, j)] - if i == j { lambda.re } else { 0.0 };
                let im = if i == j { -lambda.im } else { 0.0 };
                embed[(i, j)] = re;
                embed[(i, n + m + j)] = -im;
                embed[(n + i, j)] = im;
                embed[(n + i, n + m + j)] = re;
            }
            for j in 0..m {
                embed[(i, n + j)] = b[(i, j)];
                embed[(n + i, n + m + n + j)] = b[(i, j)];
            }
        }
        let failure = |rel| PbhFailure {
            re: lambda.re,
            im: lambda.im,
            relative_singular_value: rel,
        };
        let Some(sv) = singular_values(&embed) else {
            return Err(failure(f64::NAN));
        };
        if rank_from_singular_values(&sv, PBH_REL_TOL) < 2 * n {
            // The embedding doubles every singular value of the complex matrix.
            let rel = if sv[0] > 0.0 {
                sv[2 * n - 1] / sv[0]
            } else {
                0.0
            };
            return Err(failure(rel));
        }
    }
    Ok(())
}

/// `D_r M D_c` with diagonal power-of-two scalings (so no rounding) that bring every nonzero
/// row and column to a largest magnitude near 1 (Ruiz equilibration). The rank is unchanged;
/// a matrix that is full rank only after equilibration is badly scaled, not singular.
pub fn equilibrated(m: &DMatrix<f64>) -> DMatrix<f64> {
    let mut e = m.clone();
    for _ in 0..40 {
        let mut worst = 0.0_f64;
        for mut row in e.row_iter_mut() {
            let amax = row.amax();
            if amax > 0.0 && amax.is_finite() {
                let s = (2.0_f64).powi(-(amax.sqrt().log2().round() as i32));
                row *= s;
                worst = worst.max((amax.log2()).abs());
            }
        }
        for mut col in e.column_iter_mut() {
            let amax = col.amax();
            if amax > 0.0 && amax.is_finite() {
                let s = (2.0_f64).powi(-(amax.sqrt().log2().round() as i32));
                col *= s;
                worst = worst.max((amax.log2()).abs());
            }
        }
        if worst <= 1.0 {
            break;
        }
    }
    e
}

/// Smallest eigenvalue of the symmetric part `(M + M') / 2` of a square matrix.
///
/// Returns NaN for a non-square matrix, non-finite entries, or a failed eigen-iteration, and
/// `+inf` (the minimum over no eigenvalues) for an empty matrix.
pub fn min_symmetric_eigenvalue(m: &DMatrix<f64>) -> f64 {
    if !m.is_square() || !all_finite(m) {
        return f64::NAN;
    }
    if m.is_empty() {
        return f64::INFINITY;
    }
    let budget = iteration_budget(m.nrows());
    match SymmetricEigen::try_new(symmetrize(m), f64::EPSILON, budget) {
        Some(eig) => eig
            .eigenvalues
            .iter()
            .fold(f64::INFINITY, |acc, &l| acc.min(l)),
        None => f64::NAN,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use approx::assert_abs_diff_eq;

    #[test]
    fn spectral_radius_sees_complex_eigenvalues() {
        // 0.9 times a rotation: eigenvalues 0.9 e^{+-i theta}, all real parts below 0.9.
        let (c, s) = (0.3_f64.cos(), 0.3_f64.sin());
        let m = DMatrix::from_row_slice(
            3,
            3,
            &[
                0.9 * c,
                -0.9 * s,
                0.0,
                0.9 * s,
                0.9 * c,
                0.0,
                0.0,
                0.0,
                -0.5,
            ],
        );
        assert_abs_diff_eq!(spectral_radius(&m), 0.9, epsilon = 1e-14);
    }

    #[test]
    fn spectral_radius_of_bad_input_is_nan() {
        let mut m = DMatrix::<f64>::identity(3, 3);
        m[(1, 2)] = f64::NAN;
        assert!(spectral_radius(&m).is_nan());
        assert!(spectral_radius(&DMatrix::zeros(2, 3)).is_nan());
        assert_eq!(spectral_radius(&DMatrix::zeros(0, 0)), 0.0);
    }

    #[test]
    fn rank_of_deficient_and_degenerate_matrices() {
        let m = DMatrix::from_row_slice(3, 3, &[1.0, 2.0, 3.0, 2.0, 4.0, 6.0, 1.0, 0.0, 1.0]);
        assert_eq!(matrix_rank(&m, 1e-12), 2);
        assert_eq!(matrix_rank(&DMatrix::identity(4, 4), 1e-12), 4);
        assert_eq!(matrix_rank(&DMatrix::zeros(3, 2), 1e-12), 0);
        assert_eq!(matrix_rank(&DMatrix::zeros(0, 2), 1e-12), 0);
        let wide = DMatrix::from_row_slice(2, 4, &[1.0, 0.0, 1.0, 0.0, 0.0, 1.0, 0.0, 1.0]);
        assert_eq!(matrix_rank(&wide, 1e-12), 2);
        // A tiny but nonzero singular value counts only if it clears the relative threshold.
        let nearly = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 1e-10]);
        assert_eq!(matrix_rank(&nearly, 1e-12), 2);
        assert_eq!(matrix_rank(&nearly, 1e-8), 1);
    }

    #[test]
    fn null_space_of_wide_matrix_is_orthonormal_and_annihilated() {
        let m = DMatrix::from_row_slice(2, 4, &[1.0, 2.0, 0.0, -1.0, 0.0, 1.0, 1.0, 3.0]);
        let ns = null_space(&m, 1e-12);
        assert_eq!(ns.shape(), (4, 2));
        assert!((&m * &ns).norm() < 1e-14);
        assert!((ns.transpose() * &ns - DMatrix::<f64>::identity(2, 2)).norm() < 1e-14);
    }

    #[test]
    fn null_space_of_tall_and_extreme_matrices() {
        let tall = DMatrix::from_row_slice(3, 2, &[1.0, 2.0, 2.0, 4.0, -1.0, -2.0]);
        let ns = null_space(&tall, 1e-12);
        assert_eq!(ns.shape(), (2, 1));
        assert!((&tall * &ns).norm() < 1e-14);
        assert_abs_diff_eq!(ns.norm(), 1.0, epsilon = 1e-14);
        assert_eq!(null_space(&DMatrix::identity(3, 3), 1e-12).shape(), (3, 0));
        assert_eq!(
            null_space(&DMatrix::zeros(2, 3), 1e-12),
            DMatrix::<f64>::identity(3, 3)
        );
        assert_eq!(
            null_space(&DMatrix::zeros(0, 2), 1e-12),
            DMatrix::<f64>::identity(2, 2)
        );
        let mut bad = DMatrix::<f64>::identity(2, 2);
        bad[(0, 0)] = f64::INFINITY;
        assert_eq!(null_space(&bad, 1e-12).shape(), (2, 0));
    }

    #[test]
    fn stabilizability_pbh() {
        let a = DMatrix::from_row_slice(2, 2, &[1.2, 0.0, 0.0, 0.5]);
        // The unstable mode 1.2 is not reached by this input...
        assert!(!is_stabilizable(
            &a,
            &DMatrix::from_row_slice(2, 1, &[0.0, 1.0])
        ));
        // ...but is by this one, while the uncontrollable mode 0.5 is already stable.
        assert!(is_stabilizable(
            &a,
            &DMatrix::from_row_slice(2, 1, &[1.0, 0.0])
        ));
        // A complex unstable pair that the input cannot touch.
        let rot = DMatrix::from_row_slice(3, 3, &[1.0, -1.0, 0.0, 1.0, 1.0, 0.0, 0.0, 0.0, 0.3]);
        assert!(!is_stabilizable(
            &rot,
            &DMatrix::from_row_slice(3, 1, &[0.0, 0.0, 1.0])
        ));
        assert!(is_stabilizable(
            &rot,
            &DMatrix::from_row_slice(3, 1, &[1.0, 0.0, 0.0])
        ));
        // Mode exactly on the unit circle must be controllable too.
        let marginal = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.2]);
        assert!(!is_stabilizable(
            &marginal,
            &DMatrix::from_row_slice(2, 1, &[0.0, 1.0])
        ));
        assert!(!is_stabilizable(&a, &DMatrix::zeros(3, 1)));
    }

    #[test]
    fn symmetry_and_min_eigenvalue() {
        let m = DMatrix::from_row_slice(2, 2, &[2.0, 1.0, 1.0 + 1e-12, 2.0]);
        assert!(is_symmetric(&m, 1e-11));
        assert!(!is_symmetric(&m, 1e-13));
        assert!(!is_symmetric(&DMatrix::zeros(2, 3), 1.0));
        assert_abs_diff_eq!(min_symmetric_eigenvalue(&m), 1.0, epsilon = 1e-11);
        let skewed = DMatrix::from_row_slice(2, 2, &[1.0, 4.0, 0.0, 1.0]);
        // Symmetric part [[1, 2], [2, 1]] has eigenvalues 3 and -1.
        assert_abs_diff_eq!(min_symmetric_eigenvalue(&skewed), -1.0, epsilon = 1e-14);
        assert!(min_symmetric_eigenvalue(&DMatrix::zeros(2, 3)).is_nan());
        assert_eq!(
            min_symmetric_eigenvalue(&DMatrix::zeros(0, 0)),
            f64::INFINITY
        );
    }

    #[test]
    fn finiteness() {
        let mut m = DMatrix::<f64>::zeros(2, 2);
        assert!(all_finite(&m));
        m[(0, 1)] = f64::NEG_INFINITY;
        assert!(!all_finite(&m));
        m[(0, 1)] = f64::NAN;
        assert!(!all_finite(&m));
    }
}
