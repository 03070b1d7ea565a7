//! Discrete-time Lyapunov equation by Smith's doubling iteration.

use nalgebra::DMatrix;

use crate::linalg::error::LinalgError;
use crate::linalg::helpers::{all_finite, asymmetry, max_abs, spectral_radius, symmetrize};

/// Relative asymmetry of `Q` tolerated before it is rejected.
const SYMMETRY_REL_TOL: f64 = 1e-10;
/// Doubling stops once the neglected tail is below this fraction of the current sum.
const TAIL_REL_TOL: f64 = 1e-17;
/// Doubling steps allowed: after k steps the series holds 2^k terms, so 100 covers any
/// spectral radius that is distinguishable from 1 in double precision.
const MAX_DOUBLINGS: usize = 100;
/// Accepted relative Frobenius residual of the returned solution.
const RESIDUAL_TOL: f64 = 1e-10;

/// Solves the discrete Lyapunov equation `P - Phi' P Phi = Q` for a Schur-stable `Phi`
/// (spectral radius < 1) and symmetric `Q`, i.e. `P = sum_{j>=0} (Phi')^j Q Phi^j`.
///
/// Uses Smith's doubling `P_{k+1} = P_k + A_k' P_k A_k`, `A_{k+1} = A_k^2` (with `P_0 = Q`,
/// `A_0 = Phi`), which sums `2^k` terms of the series after `k` steps. The iteration stops
/// when `||A_k||_F^2 / (1 - ||A_k||_F^2) <= 1e-17`, a bound on the relative size of the
/// remaining tail. The result is symmetrized and its relative residual is verified.
///
/// Note the convention: scipy's `solve_discrete_lyapunov(a, q)` solves `X = a X a' + q`,
/// which is this equation with `a = Phi'`.
///
/// # Errors
/// Dimension, finiteness and symmetry violations; [`LinalgError::NotSchurStable`] if
/// `rho(Phi) >= 1`; [`LinalgError::NotConverged`] / [`LinalgError::ResidualTooLarge`] if the
/// iteration fails numerically.
pub fn solve_discrete_lyapunov(
    phi: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Result<DMatrix<f64>, LinalgError> {
    let n = phi.nrows();
    if n == 0 {
        return Err(LinalgError::ZeroDimension { what: "Phi" });
    }
    if !phi.is_square() {
        return Err(LinalgError::DimensionMismatch {
            what: "Phi",
            expected_rows: n,
            expected_cols: n,
            found_rows: phi.nrows(),
            found_cols: phi.ncols(),
        });
    }
    if q.shape() != (n, n) {
        return Err(LinalgError::DimensionMismatch {
            what: "Q",
            expected_rows: n,
            expected_cols: n,
            found_rows: q.nrows(),
            found_cols: q.ncols(),
        });
    }
    if !all_finite(phi) {
        return Err(LinalgError::NonFinite { what: "Phi" });
    }
    if !all_finite(q) {
        return Err(LinalgError::NonFinite { what: "Q" });
    }
    let asym = asymmetry(q);
    if asym > SYMMETRY_REL_TOL * max_abs(q) {
        return Err(LinalgError::NotSymmetric {
            what: "Q",
            asymmetry: asym,
        });
    }
    let rho = spectral_radius(phi);
    if rho.is_nan() || rho >= 1.0 {
        return Err(LinalgError::NotSchurStable {
            what: "Phi",
            spectral_radius: rho,
        });
    }

    let mut p = symmetrize(q);
    let mut ak = phi.clone();
    let mut converged = false;
    let mut tail = f64::INFINITY;
    for _ in 0..MAX_DOUBLINGS {
        // ||A_k||_F bounds ||A_k||_2, so the geometric tail bound below is rigorous.
        let alpha2 = ak.norm_squared();
        tail = if alpha2 < 1.0 {
            alpha2 / (1.0 - alpha2)
        } else {
            f64::INFINITY
        };
        if tail <= TAIL_REL_TOL {
            converged = true;
            break;
        }
        let increment = ak.transpose() * &p * &ak;
        p += increment;
        p = symmetrize(&p);
        ak = &ak * &ak;
        if !all_finite(&p) || !all_finite(&ak) {
            break;
        }
    }
    if !converged {
        return Err(LinalgError::NotConverged {
            method: "Smith doubling",
            iterations: MAX_DOUBLINGS,
            relative_change: tail,
        });
    }

    let residual = lyapunov_residual(phi, q, &p);
    if residual.is_nan() || residual > RESIDUAL_TOL {
        return Err(LinalgError::ResidualTooLarge {
            what: "Lyapunov equation",
            residual,
            threshold: RESIDUAL_TOL,
        });
    }
    Ok(p)
}

/// Relative Frobenius residual `||P - Phi'P Phi - Q|| / (||P|| + ||Phi'P Phi|| + ||Q||)`,
/// 0 when every term vanishes.
pub(crate) fn lyapunov_residual(phi: &DMatrix<f64>, q: &DMatrix<f64>, p: &DMatrix<f64>) -> f64 {
    let image = phi.transpose() * p * phi;
    let res = p - &image - q;
    let scale = p.norm() + image.norm() + q.norm();
    if scale == 0.0 {
        res.norm()
    } else {
        res.norm() / scale
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn max_abs_diff(a: &DMatrix<f64>, b: &DMatrix<f64>) -> f64 {
        (a - b).abs().max()
    }

    #[test]
    fn matches_scipy_reference() {
        let phi = DMatrix::from_row_slice(3, 3, &[0.5, 0.3, 0.0, -0.4, 0.6, 0.1, 0.0, 0.2, -0.3]);
        let q = DMatrix::from_row_slice(3, 3, &[2.0, 0.5, 0.0, 0.5, 1.0, 0.1, 0.0, 0.1, 0.7]);
        // scipy.linalg.solve_discrete_lyapunov(phi.T, q)
        let expected = DMatrix::from_row_slice(
            3,
            3,
            &[
                2.929020972062933,
                0.44043698392806774,
                -0.043037228867027766,
                0.4404369839280677,
                2.3308782663651693,
                0.18100390217601234,
                -0.04303722886702774,
                0.18100390217601237,
                0.7829104928935066,
            ],
        );
        let p = solve_discrete_lyapunov(&phi, &q).unwrap();
        assert!(max_abs_diff(&p, &expected) < 1e-9);
        assert_eq!(p, p.transpose());
    }

    #[test]
    fn slow_nonnormal_system_has_small_residual() {
        // Spectral radius 0.995 with a strong off-diagonal coupling makes the series long and
        // its partial sums non-monotone, the hard case for a doubling stopping rule.
        let mut phi = DMatrix::<f64>::zeros(5, 5);
        for i in 0..5 {
            phi[(i, i)] = 0.995 - 0.1 * i as f64;
            if i + 1 < 5 {
                phi[(i, i + 1)] = 0.5;
            }
        }
        let q = DMatrix::<f64>::identity(5, 5);
        let p = solve_discrete_lyapunov(&phi, &q).unwrap();
        assert!(lyapunov_residual(&phi, &q, &p) < 1e-13);
        let image = phi.transpose() * &p * &phi;
        assert!((&p - image - &q).abs().max() < 1e-9 * p.abs().max());
    }

    #[test]
    fn zero_weight_gives_zero_solution() {
        let phi = DMatrix::from_row_slice(2, 2, &[0.5, 1.0, 0.0, 0.2]);
        let p = solve_discrete_lyapunov(&phi, &DMatrix::zeros(2, 2)).unwrap();
        assert_eq!(p, DMatrix::zeros(2, 2));
    }

    #[test]
    fn rejects_unstable_and_malformed_input() {
        let unstable = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.5]);
        let q = DMatrix::<f64>::identity(2, 2);
        assert!(matches!(
            solve_discrete_lyapunov(&unstable, &q),
            Err(LinalgError::NotSchurStable { spectral_radius, .. }) if spectral_radius == 1.0
        ));
        let stable = DMatrix::from_row_slice(2, 2, &[0.5, 0.0, 0.0, 0.5]);
        assert!(matches!(
            solve_discrete_lyapunov(&stable, &DMatrix::identity(3, 3)),
            Err(LinalgError::DimensionMismatch { what: "Q", .. })
        ));
        let asym = DMatrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        assert!(matches!(
            solve_discrete_lyapunov(&stable, &asym),
            Err(LinalgError::NotSymmetric { .. })
        ));
        let mut nan = stable.clone();
        nan[(0, 1)] = f64::NAN;
        assert!(matches!(
            solve_discrete_lyapunov(&nan, &q),
            Err(LinalgError::NonFinite { what: "Phi" })
        ));
        assert!(matches!(
            solve_discrete_lyapunov(&DMatrix::zeros(0, 0), &DMatrix::zeros(0, 0)),
            Err(LinalgError::ZeroDimension { .. })
        ));
    }
}
