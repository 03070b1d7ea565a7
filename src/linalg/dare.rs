//! Discrete algebraic Riccati equation by the structured doubling algorithm.

use nalgebra::{Cholesky, DMatrix};
use serde::{Deserialize, Serialize};

use crate::linalg::error::LinalgError;
use crate::linalg::helpers::{
    all_finite, asymmetry, is_stabilizable, max_abs, min_symmetric_eigenvalue, spectral_radius,
    symmetrize,
};
use crate::linalg::lyapunov::solve_discrete_lyapunov;

/// Relative asymmetry of `Q` and `R` tolerated before they are rejected.
const SYMMETRY_REL_TOL: f64 = 1e-10;
/// `Q` may have eigenvalues down to `-PSD_REL_TOL * max|Q_ij|`, which absorbs the rounding
/// of products such as `C'C`.
const PSD_REL_TOL: f64 = 1e-12;
/// Doubling/Newton steps stop once the relative Frobenius change of P is below this.
const CHANGE_REL_TOL: f64 = 1e-13;
/// Quadratic convergence needs a handful of steps; the cap only matters for problems with
/// closed-loop eigenvalues on the unit circle, where convergence degrades to linear.
const MAX_SDA_ITERATIONS: usize = 100;
/// Newton refinement converges quadratically from a stabilizing gain.
const MAX_NEWTON_ITERATIONS: usize = 50;
/// Accepted relative Frobenius residual of the returned P.
const RESIDUAL_TOL: f64 = 1e-9;
/// A closed loop counts as stabilized only if its spectral radius is below `1 - margin`.
/// Without a margin, the near-zero iterates of a problem whose only solution leaves a mode
/// on the unit circle would pass as stabilizing after rounding.
const STABILITY_MARGIN: f64 = 1e-9;

/// Stabilizing solution of a discrete algebraic Riccati equation.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DareSolution {
    /// The symmetric positive semidefinite solution P of
    /// `P = Q + A'PA - A'PB (R + B'PB)^{-1} B'PA`.
    pub p: DMatrix<f64>,
    /// The optimal gain `K = -(R + B'PB)^{-1} B'PA` for the convention `u = K x`, so that
    /// `A + BK` is Schur stable.
    pub k: DMatrix<f64>,
    /// Relative Frobenius residual `||P - Ric(P)||_F / (||P||_F + ||Q||_F + ||A'PA||_F)`.
    pub residual: f64,
    /// Doubling iterations used; if the Newton fallback was needed (see [`solve_dare`]), the
    /// doubling iterations of the regularized start plus the Newton iterations.
    pub iterations: usize,
}

/// Solves the discrete algebraic Riccati equation
/// `P = Q + A'PA - A'PB (R + B'PB)^{-1} B'PA` for its stabilizing solution and returns it
/// with the LQR gain `K = -(R + B'PB)^{-1} B'PA` (`u = Kx`, closed loop `A + BK`).
///
/// Requirements: `A` is `n x n`, `B` is `n x m` (n, m >= 1), `Q` is `n x n` symmetric
/// positive semidefinite, `R` is `m x m` symmetric positive definite, all finite, and
/// `(A, B)` is stabilizable (PBH test).
///
/// Method: the structured doubling algorithm (SDA, Chu–Fan–Lin 2005) on
/// `A_0 = A, G_0 = B R^{-1} B', H_0 = Q`:
/// `A_{k+1} = A_k (I + G_k H_k)^{-1} A_k`,
/// `G_{k+1} = G_k + A_k (I + G_k H_k)^{-1} G_k A_k'`,
/// `H_{k+1} = H_k + A_k' H_k (I + G_k H_k)^{-1} A_k`, with `H_k -> P` quadratically.
/// SDA needs `(Q, A)` detectable; when it is not (for example `Q = 0` with unstable `A`), it
/// converges to a non-stabilizing solution. In that case the solver falls back to Newton's
/// method (Hewer's iteration, each step a Lyapunov solve) started from the gain of the
/// regularized problem with `Q + delta I`, which converges to the stabilizing solution
/// whenever one exists.
///
/// Every returned solution has been verified: residual at most `1e-9`, `P` symmetric
/// positive semidefinite, and `rho(A + BK) < 1 - 1e-9`.
///
/// # Errors
/// [`LinalgError::DimensionMismatch`], [`LinalgError::ZeroDimension`],
/// [`LinalgError::NonFinite`], [`LinalgError::NotSymmetric`],
/// [`LinalgError::NotPositiveDefinite`] (R), [`LinalgError::NotPositiveSemidefinite`] (Q)
/// for bad input; [`LinalgError::NotStabilizable`] if `(A, B)` fails the PBH test;
/// [`LinalgError::NotStabilizing`], [`LinalgError::NotConverged`],
/// [`LinalgError::ResidualTooLarge`] or [`LinalgError::Singular`] if no verified
/// stabilizing solution was found (e.g. when `(Q, A)` has an unobservable mode on the unit
/// circle, in which case none exists).
pub fn solve_dare(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<DareSolution, LinalgError> {
    validate(a, b, q, r)?;
    let q = symmetrize(q);
    let r = symmetrize(r);
    let g = input_weight(b, &r)?;

    let first_error = match sda(a, &g, &q) {
        Ok(outcome) if outcome.converged() => {
            match verify(a, b, &q, &r, outcome.h, outcome.iterations) {
                Ok(solution) => return Ok(solution),
                Err(e) => e,
            }
        }
        Ok(outcome) => LinalgError::NotConverged {
            method: "structured doubling",
            iterations: outcome.iterations,
            relative_change: outcome.last_change,
        },
        Err(e) => e,
    };
    // The SDA error explains the failure better than the fallback's (e.g. it reports the
    // closed-loop spectral radius of the solution it found), so it is the one returned.
    newton_fallback(a, b, &q, &r, &g).map_err(|_| first_error)
}

fn dims_error(what: &'static str, rows: usize, cols: usize, m: &DMatrix<f64>) -> LinalgError {
    LinalgError::DimensionMismatch {
        what,
        expected_rows: rows,
        expected_cols: cols,
        found_rows: m.nrows(),
        found_cols: m.ncols(),
    }
}

fn validate(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
) -> Result<(), LinalgError> {
    let n = a.nrows();
    if n == 0 {
        return Err(LinalgError::ZeroDimension { what: "A" });
    }
    if !a.is_square() {
        return Err(dims_error("A", n, n, a));
    }
    let m = b.ncols();
    if b.nrows() != n {
        return Err(dims_error("B", n, m, b));
    }
    if m == 0 {
        return Err(LinalgError::ZeroDimension { what: "B" });
    }
    if q.shape() != (n, n) {
        return Err(dims_error("Q", n, n, q));
    }
    if r.shape() != (m, m) {
        return Err(dims_error("R", m, m, r));
    }
    for (what, mat) in [("A", a), ("B", b), ("Q", q), ("R", r)] {
        if !all_finite(mat) {
            return Err(LinalgError::NonFinite { what });
        }
    }
    for (what, mat) in [("Q", q), ("R", r)] {
        let asym = asymmetry(mat);
        if asym > SYMMETRY_REL_TOL * max_abs(mat) {
            return Err(LinalgError::NotSymmetric {
                what,
                asymmetry: asym,
            });
        }
    }
    let r_min = min_symmetric_eigenvalue(r);
    // Positive definiteness is judged relative to the scale of R, as a Cholesky factorization
    // of a numerically singular R would amplify rounding errors without bound.
    if r_min.is_nan() || r_min <= f64::EPSILON * m as f64 * max_abs(r) {
        return Err(LinalgError::NotPositiveDefinite {
            what: "R",
            min_eigenvalue: r_min,
        });
    }
    let q_min = min_symmetric_eigenvalue(q);
    if q_min.is_nan() || q_min < -PSD_REL_TOL * max_abs(q) {
        return Err(LinalgError::NotPositiveSemidefinite {
            what: "Q",
            min_eigenvalue: q_min,
        });
    }
    if !is_stabilizable(a, b) {
        return Err(LinalgError::NotStabilizable);
    }
    Ok(())
}

/// `G = B R^{-1} B'` through a Cholesky solve, symmetrized.
fn input_weight(b: &DMatrix<f64>, r: &DMatrix<f64>) -> Result<DMatrix<f64>, LinalgError> {
    let chol = Cholesky::new(r.clone()).ok_or(LinalgError::Singular { what: "R" })?;
    let r_inv_bt = chol.solve(&b.transpose());
    Ok(symmetrize(&(b * r_inv_bt)))
}

fn relative_change(new: &DMatrix<f64>, old: &DMatrix<f64>) -> f64 {
    let scale = new.norm();
    let diff = (new - old).norm();
    if scale == 0.0 {
        diff
    } else {
        diff / scale
    }
}

/// Last iterate of the doubling iteration.
struct SdaOutcome {
    /// `H_k`, the approximation of P.
    h: DMatrix<f64>,
    /// Doubling steps taken.
    iterations: usize,
    /// Relative Frobenius change of `H` in the last step.
    last_change: f64,
}

impl SdaOutcome {
    fn converged(&self) -> bool {
        self.last_change <= CHANGE_REL_TOL
    }
}

/// Runs SDA from `(A, G, H)`; the caller decides what an unconverged outcome means.
fn sda(a: &DMatrix<f64>, g: &DMatrix<f64>, h: &DMatrix<f64>) -> Result<SdaOutcome, LinalgError> {
    let n = a.nrows();
    let identity = DMatrix::<f64>::identity(n, n);
    let mut ak = a.clone();
    let mut gk = g.clone();
    let mut hk = h.clone();
    let mut iterations = 0;
    let mut change = f64::INFINITY;
    while iterations < MAX_SDA_ITERATIONS {
        iterations += 1;
        let lu = (&identity + &gk * &hk).lu();
        let singular = LinalgError::Singular {
            what: "I + G_k H_k in the doubling iteration",
        };
        let w_inv_a = lu.solve(&ak).ok_or_else(|| singular.clone())?;
        let w_inv_g = lu.solve(&gk).ok_or(singular)?;
        let h_next = symmetrize(&(&hk + ak.transpose() * &hk * &w_inv_a));
        let g_next = symmetrize(&(&gk + &ak * w_inv_g * ak.transpose()));
        let a_next = &ak * w_inv_a;
        if !all_finite(&h_next) || !all_finite(&g_next) || !all_finite(&a_next) {
            return Err(LinalgError::NotConverged {
                method: "structured doubling",
                iterations,
                relative_change: f64::NAN,
            });
        }
        change = relative_change(&h_next, &hk);
        hk = h_next;
        gk = g_next;
        ak = a_next;
        if change <= CHANGE_REL_TOL {
            break;
        }
    }
    Ok(SdaOutcome {
        h: hk,
        iterations,
        last_change: change,
    })
}

/// LQR gain `K = -(R + B'PB)^{-1} B'PA`.
fn gain(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> Result<DMatrix<f64>, LinalgError> {
    let bt_p = b.transpose() * p;
    let s = symmetrize(&(r + &bt_p * b));
    let chol = Cholesky::new(s).ok_or(LinalgError::Singular { what: "R + B'PB" })?;
    Ok(-chol.solve(&(bt_p * a)))
}

/// Checks a candidate P and packages it with its gain.
fn verify(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    p: DMatrix<f64>,
    iterations: usize,
) -> Result<DareSolution, LinalgError> {
    let p = symmetrize(&p);
    if !all_finite(&p) {
        return Err(LinalgError::NonFinite {
            what: "the computed Riccati solution",
        });
    }
    let k = gain(a, b, r, &p)?;
    let rho = spectral_radius(&(a + b * &k));
    if rho.is_nan() || rho >= 1.0 - STABILITY_MARGIN {
        return Err(LinalgError::NotStabilizing {
            spectral_radius: rho,
        });
    }
    let residual = riccati_residual(a, b, q, &p, &k);
    if residual.is_nan() || residual > RESIDUAL_TOL {
        return Err(LinalgError::ResidualTooLarge {
            what: "Riccati equation",
            residual,
            threshold: RESIDUAL_TOL,
        });
    }
    let p_min = min_symmetric_eigenvalue(&p);
    // P inherits rounding errors of order eps * ||P||, so a tiny negative eigenvalue of a
    // singular P (e.g. Q with a null space) is not a violation.
    if p_min.is_nan() || p_min < -1e-10 * max_abs(&p) {
        return Err(LinalgError::NotPositiveSemidefinite {
            what: "the computed Riccati solution P",
            min_eigenvalue: p_min,
        });
    }
    Ok(DareSolution {
        p,
        k,
        residual,
        iterations,
    })
}

/// Relative Frobenius residual of the Riccati equation, using that
/// `A'PB (R + B'PB)^{-1} B'PA = -A'PB K`.
fn riccati_residual(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    p: &DMatrix<f64>,
    k: &DMatrix<f64>,
) -> f64 {
    let at_p = a.transpose() * p;
    let at_p_a = &at_p * a;
    let res = p - q - &at_p_a - at_p * b * k;
    let scale = p.norm() + q.norm() + at_p_a.norm();
    if scale == 0.0 {
        res.norm()
    } else {
        res.norm() / scale
    }
}

/// Newton (Hewer) iteration `P_j` = Lyapunov solution for `A + B K_j` with weight
/// `Q + K_j' R K_j`, `K_{j+1}` = gain of `P_j`, started from the stabilizing gain of the
/// detectable problem with `Q + delta I`.
fn newton_fallback(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    q: &DMatrix<f64>,
    r: &DMatrix<f64>,
    g: &DMatrix<f64>,
) -> Result<DareSolution, LinalgError> {
    let n = a.nrows();
    // Any delta > 0 makes (Q + delta I, A) detectable; tying it to the data keeps the
    // regularized problem on the same scale as the original.
    let delta = q.norm().max(r.norm());
    let q_reg = q + DMatrix::<f64>::identity(n, n) * delta;
    let start = sda(a, g, &q_reg)?;
    let mut k = gain(a, b, r, &start.h)?;
    let mut p = start.h;
    let mut change = f64::INFINITY;
    let mut iterations = 0;
    while iterations < MAX_NEWTON_ITERATIONS {
        iterations += 1;
        let phi = a + b * &k;
        let weight = symmetrize(&(q + k.transpose() * r * &k));
        let p_next = solve_discrete_lyapunov(&phi, &weight)?;
        // The first Lyapunov solution belongs to the regularized start, not to this problem,
        // so its change from the start value says nothing about convergence.
        change = if iterations == 1 {
            f64::INFINITY
        } else {
            relative_change(&p_next, &p)
        };
        p = p_next;
        k = gain(a, b, r, &p)?;
        if change <= CHANGE_REL_TOL {
            break;
        }
    }
    if change <= CHANGE_REL_TOL {
        verify(a, b, q, r, p, start.iterations + iterations)
    } else {
        Err(LinalgError::NotConverged {
            method: "Newton refinement",
            iterations,
            relative_change: change,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn m(rows: usize, cols: usize, data: &[f64]) -> DMatrix<f64> {
        DMatrix::from_row_slice(rows, cols, data)
    }

    fn assert_close(actual: &DMatrix<f64>, expected: &DMatrix<f64>, tol: f64) {
        assert_eq!(actual.shape(), expected.shape());
        let err = (actual - expected).abs().max();
        assert!(
            err <= tol,
            "max abs error {err:e} > {tol:e}\n{actual}\n{expected}"
        );
    }

    fn check_solution(sol: &DareSolution, a: &DMatrix<f64>, b: &DMatrix<f64>) {
        assert!(sol.residual < 1e-12, "residual {}", sol.residual);
        assert_eq!(sol.p, sol.p.transpose());
        assert!(spectral_radius(&(a + b * &sol.k)) < 1.0);
    }

    #[test]
    fn dc_dc_converter_matches_scipy() {
        let a = m(2, 2, &[0.98, 0.0075, -0.143, 0.976]);
        let b = m(2, 1, &[4.778, 0.115]);
        let q = m(2, 2, &[1.0, 0.0, 0.0, 10.0]);
        let r = m(1, 1, &[1.0]);
        let sol = solve_dare(&a, &b, &q, &r).unwrap();
        let p_ref = m(
            2,
            2,
            &[
                1.8643180428934316,
                -4.728040290403786,
                -4.728040290403786,
                37.14385889688862,
            ],
        );
        let k_ref = m(1, 2, &[-0.27836643391363586, 0.4585249082463196]);
        assert_close(&sol.p, &p_ref, 1e-9);
        assert_close(&sol.k, &k_ref, 1e-9);
        check_solution(&sol, &a, &b);
        assert!(sol.iterations < 20, "SDA took {} steps", sol.iterations);
    }

    #[test]
    fn scalar_matches_closed_form() {
        // a = 2, b = q = r = 1: P^2 - 4P - 1 = 0, so P = 2 + sqrt(5) and K = -2P / (1 + P).
        let p_exact = 2.0 + 5.0_f64.sqrt();
        let sol = solve_dare(
            &m(1, 1, &[2.0]),
            &m(1, 1, &[1.0]),
            &m(1, 1, &[1.0]),
            &m(1, 1, &[1.0]),
        )
        .unwrap();
        assert!((sol.p[(0, 0)] - p_exact).abs() < 1e-12);
        assert!((sol.k[(0, 0)] + 2.0 * p_exact / (1.0 + p_exact)).abs() < 1e-12);
    }

    #[test]
    fn four_states_two_inputs_matches_scipy() {
        let a = m(
            4,
            4,
            &[
                0.9, 0.2, 0.0, 0.1, -0.1, 0.95, 0.3, 0.0, 0.0, 0.0, 0.8, 0.4, 0.05, 0.0, -0.3, 0.85,
            ],
        );
        let b = m(4, 2, &[1.0, 0.0, 0.5, 0.2, 0.0, 1.0, 0.1, -0.4]);
        let q = m(
            4,
            4,
            &[
                2.0, 0.3, 0.0, 0.0, 0.3, 1.0, 0.0, 0.0, 0.0, 0.0, 0.5, 0.0, 0.0, 0.0, 0.0, 3.0,
            ],
        );
        let r = m(2, 2, &[1.0, 0.2, 0.2, 0.5]);
        let sol = solve_dare(&a, &b, &q, &r).unwrap();
        let p_ref = m(
            4,
            4,
            &[
                3.242250253014747,
                -0.654280099499549,
                -0.16201644737352366,
                -0.7821800855726238,
                -0.654280099499549,
                2.9507966761026103,
                0.47319140381197766,
                0.9940927926829222,
                -0.16201644737352366,
                0.47319140381197766,
                0.835878172134128,
                0.007734405823688071,
                -0.7821800855726238,
                0.9940927926829222,
                0.007734405823688071,
                6.4487257493982275,
            ],
        );
        let k_ref = m(
            2,
            4,
            &[
                -0.5823198043891674,
                -0.3171941944299303,
                -0.004800665119561139,
                -0.19246060353354283,
                0.1398459391171468,
                -0.21370067850233557,
                -0.6582428057394004,
                0.6792579478424975,
            ],
        );
        assert_close(&sol.p, &p_ref, 1e-9);
        assert_close(&sol.k, &k_ref, 1e-9);
        check_solution(&sol, &a, &b);
    }

    #[test]
    fn unstable_open_loop_matches_scipy() {
        // Open-loop eigenvalues 1.1 +- 0.5i (modulus 1.208) and 0.7.
        let a = m(3, 3, &[1.1, 0.5, 0.0, -0.5, 1.1, 0.2, 0.0, 0.0, 0.7]);
        let b = m(3, 1, &[0.0, 1.0, 1.0]);
        let q = DMatrix::<f64>::identity(3, 3);
        let r = m(1, 1, &[0.5]);
        assert!(spectral_radius(&a) > 1.2);
        let sol = solve_dare(&a, &b, &q, &r).unwrap();
        let p_ref = m(
            3,
            3,
            &[
                8.929968219921172,
                3.402709258923429,
                0.1721399019205455,
                3.402709258923429,
                5.2430524220354195,
                -0.6054119246710901,
                0.1721399019205455,
                -0.6054119246710901,
                1.3435702142980444,
            ],
        );
        let k_ref = m(
            1,
            3,
            &[
                -0.27460331552170303,
                -1.172407255124914,
                -0.24579447911136856,
            ],
        );
        assert_close(&sol.p, &p_ref, 1e-9);
        assert_close(&sol.k, &k_ref, 1e-9);
        check_solution(&sol, &a, &b);
    }

    #[test]
    fn zero_state_weight_with_unstable_mode_uses_fallback() {
        // a = 2, b = r = 1, q = 0: P^2 = 3P, and the stabilizing root is P = 3, K = -1.5.
        // SDA alone stays at H = 0 here, so this exercises the Newton fallback.
        let sol = solve_dare(
            &m(1, 1, &[2.0]),
            &m(1, 1, &[1.0]),
            &m(1, 1, &[0.0]),
            &m(1, 1, &[1.0]),
        )
        .unwrap();
        assert!((sol.p[(0, 0)] - 3.0).abs() < 1e-12);
        assert!((sol.k[(0, 0)] + 1.5).abs() < 1e-12);
    }

    #[test]
    fn undetectable_unstable_mode_matches_scipy() {
        // The unstable mode 1.5 is invisible in Q = diag(0, 1).
        let a = m(2, 2, &[1.5, 0.0, 0.0, 0.5]);
        let b = m(2, 1, &[1.0, 1.0]);
        let q = m(2, 2, &[0.0, 0.0, 0.0, 1.0]);
        let r = m(1, 1, &[1.0]);
        let sol = solve_dare(&a, &b, &q, &r).unwrap();
        let p_ref = m(
            2,
            2,
            &[
                4.269972216464561,
                -0.8960055567070878,
                -0.8960055567070878,
                1.3207988886585822,
            ],
        );
        let k_ref = m(1, 2, &[-1.0546370308955313, -0.04426073951243954]);
        assert_close(&sol.p, &p_ref, 1e-9);
        assert_close(&sol.k, &k_ref, 1e-9);
    }

    #[test]
    fn solution_solves_closed_loop_lyapunov_equation() {
        // P also satisfies P - (A+BK)'P(A+BK) = Q + K'RK; an independent consistency check.
        let a = m(2, 2, &[0.98, 0.0075, -0.143, 0.976]);
        let b = m(2, 1, &[4.778, 0.115]);
        let q = m(2, 2, &[1.0, 0.0, 0.0, 10.0]);
        let r = m(1, 1, &[1.0]);
        let sol = solve_dare(&a, &b, &q, &r).unwrap();
        let phi = &a + &b * &sol.k;
        let weight = symmetrize(&(&q + sol.k.transpose() * &r * &sol.k));
        let p_lyap = solve_discrete_lyapunov(&phi, &weight).unwrap();
        assert_close(&p_lyap, &sol.p, 1e-10);
    }

    #[test]
    fn unstabilizable_pair_is_rejected() {
        let a = m(2, 2, &[1.2, 0.0, 0.0, 0.5]);
        let b = m(2, 1, &[0.0, 1.0]);
        let err = solve_dare(&a, &b, &DMatrix::identity(2, 2), &m(1, 1, &[1.0])).unwrap_err();
        assert_eq!(err, LinalgError::NotStabilizable);
    }

    #[test]
    fn unobservable_unit_circle_mode_has_no_stabilizing_solution() {
        // a = b = r = 1, q = 0: the only solution is P = 0, whose closed loop is A + BK = 1.
        let err = solve_dare(
            &m(1, 1, &[1.0]),
            &m(1, 1, &[1.0]),
            &m(1, 1, &[0.0]),
            &m(1, 1, &[1.0]),
        )
        .unwrap_err();
        assert!(
            matches!(err, LinalgError::NotStabilizing { spectral_radius } if spectral_radius >= 1.0 - 1e-12),
            "{err:?}"
        );
    }

    #[test]
    fn malformed_input_is_rejected() {
        let a = DMatrix::<f64>::identity(2, 2) * 0.5;
        let b = m(2, 1, &[1.0, 0.0]);
        let q = DMatrix::<f64>::identity(2, 2);
        let r = m(1, 1, &[1.0]);
        assert!(matches!(
            solve_dare(&m(2, 3, &[0.0; 6]), &b, &q, &r),
            Err(LinalgError::DimensionMismatch { what: "A", .. })
        ));
        assert!(matches!(
            solve_dare(&a, &m(3, 1, &[0.0; 3]), &q, &r),
            Err(LinalgError::DimensionMismatch { what: "B", .. })
        ));
        assert!(matches!(
            solve_dare(&a, &b, &DMatrix::identity(3, 3), &r),
            Err(LinalgError::DimensionMismatch { what: "Q", .. })
        ));
        assert!(matches!(
            solve_dare(&a, &b, &q, &DMatrix::identity(2, 2)),
            Err(LinalgError::DimensionMismatch { what: "R", .. })
        ));
        assert!(matches!(
            solve_dare(&a, &DMatrix::zeros(2, 0), &q, &DMatrix::zeros(0, 0)),
            Err(LinalgError::ZeroDimension { what: "B" })
        ));
        assert!(matches!(
            solve_dare(
                &DMatrix::zeros(0, 0),
                &DMatrix::zeros(0, 1),
                &DMatrix::zeros(0, 0),
                &r
            ),
            Err(LinalgError::ZeroDimension { what: "A" })
        ));
        let mut q_nan = q.clone();
        q_nan[(1, 1)] = f64::NAN;
        assert!(matches!(
            solve_dare(&a, &b, &q_nan, &r),
            Err(LinalgError::NonFinite { what: "Q" })
        ));
        assert!(matches!(
            solve_dare(&a, &b, &m(2, 2, &[1.0, 0.5, 0.0, 1.0]), &r),
            Err(LinalgError::NotSymmetric { what: "Q", .. })
        ));
        assert!(matches!(
            solve_dare(&a, &b, &m(2, 2, &[1.0, 0.0, 0.0, -0.1]), &r),
            Err(LinalgError::NotPositiveSemidefinite { what: "Q", .. })
        ));
        assert!(matches!(
            solve_dare(&a, &b, &q, &m(1, 1, &[0.0])),
            Err(LinalgError::NotPositiveDefinite { what: "R", .. })
        ));
    }
}
