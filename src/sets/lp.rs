//! A small linear-programming facade over Clarabel.

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
    ZeroConeT,
};
use nalgebra::{DMatrix, DVector};

use crate::linalg::{all_finite, dense_to_csc};
use crate::sets::error::SetError;

/// Clarabel's default gap and feasibility tolerances (1e-8) leave support values accurate
/// to only about 1e-8 relative; set operations compare such values, so ask for more.
const LP_TOLERANCE: f64 = 1e-10;

/// Result of a linear program `min c'x` subject to linear constraints.
#[derive(Debug, Clone, PartialEq)]
pub enum LpOutcome {
    /// An optimal (or almost optimal, as judged by the solver's reduced tolerances) solution.
    Optimal {
        /// The minimizer.
        x: DVector<f64>,
        /// The optimal value `c'x`.
        value: f64,
    },
    /// The constraints have no common solution.
    Infeasible,
    /// The constraints are feasible but `c'x` is unbounded below.
    Unbounded,
}

/// Solves `min c'x subject to A x <= b`.
///
/// Rows of `A` that are exactly zero are decided here (`0 <= b_i` either holds or makes the
/// problem infeasible) and are not passed to the solver. An `Unbounded` report from the
/// solver is confirmed by a feasibility solve, so a problem that is both infeasible and
/// dual infeasible is reported as `Infeasible`.
///
/// # Errors
/// [`SetError::DimensionMismatch`] / [`SetError::NonFinite`] for malformed data and
/// [`SetError::Solver`] when Clarabel stops without a solution or certificate.
pub fn solve_lp(
    c: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Result<LpOutcome, SetError> {
    let n = c.len();
    solve_lp_eq(c, a, b, &DMatrix::zeros(0, n), &DVector::zeros(0))
}

/// Solves `min c'x subject to A x <= b, A_eq x = b_eq`.
///
/// Exactly-zero rows are handled as in [`solve_lp`]; a zero equality row is infeasible
/// unless its right-hand side is exactly zero.
///
/// # Errors
/// As for [`solve_lp`].
pub fn solve_lp_eq(
    c: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    a_eq: &DMatrix<f64>,
    b_eq: &DVector<f64>,
) -> Result<LpOutcome, SetError> {
    let n = c.len();
    check_dim("columns of A", n, a.ncols())?;
    check_dim("length of b (rows of A)", a.nrows(), b.len())?;
    check_dim("columns of A_eq", n, a_eq.ncols())?;
    check_dim("length of b_eq (rows of A_eq)", a_eq.nrows(), b_eq.len())?;
    for (what, finite) in [
        ("c", c.iter().all(|v| v.is_finite())),
        ("A", all_finite(a)),
        ("b", b.iter().all(|v| v.is_finite())),
        ("A_eq", all_finite(a_eq)),
        ("b_eq", b_eq.iter().all(|v| v.is_finite())),
    ] {
        if !finite {
            return Err(SetError::NonFinite { what });
        }
    }

    let Some(ineq_rows) = nonzero_rows(a, b, |rhs| rhs >= 0.0) else {
        return Ok(LpOutcome::Infeasible);
    };
    let Some(eq_rows) = nonzero_rows(a_eq, b_eq, |rhs| rhs == 0.0) else {
        return Ok(LpOutcome::Infeasible);
    };

    let m_eq = eq_rows.len();
    let m_ineq = ineq_rows.len();
    let mut stacked = DMatrix::<f64>::zeros(m_eq + m_ineq, n);
    let mut rhs = Vec::with_capacity(m_eq + m_ineq);
    // Clarabel's cones are listed in row order, so equalities go first.
    for (k, &i) in eq_rows.iter().enumerate() {
        stacked.row_mut(k).copy_from(&a_eq.row(i));
        rhs.push(b_eq[i]);
    }
    for (k, &i) in ineq_rows.iter().enumerate() {
        stacked.row_mut(m_eq + k).copy_from(&a.row(i));
        rhs.push(b[i]);
    }
    let mut cones: Vec<SupportedConeT<f64>> = Vec::new();
    if m_eq > 0 {
        cones.push(ZeroConeT(m_eq));
    }
    if m_ineq > 0 {
        cones.push(NonnegativeConeT(m_ineq));
    }
    let problem = Prepared {
        a: dense_to_csc(&stacked),
        b: rhs,
        cones,
        n,
    };

    match problem.solve(c)? {
        Raw::Optimal(x) => {
            let value = c.dot(&x);
            Ok(LpOutcome::Optimal { x, value })
        }
        Raw::Infeasible => Ok(LpOutcome::Infeasible),
        Raw::DualInfeasible => {
            // With a zero objective the dual is always feasible, so this solve can only
            // return a point or a primal infeasibility certificate.
            match problem.solve(&DVector::zeros(n))? {
                Raw::Optimal(_) => Ok(LpOutcome::Unbounded),
                Raw::Infeasible => Ok(LpOutcome::Infeasible),
                Raw::DualInfeasible => Err(SetError::Solver {
                    reason: "feasibility problem with zero objective reported dual infeasible"
                        .to_string(),
                }),
            }
        }
    }
}

fn check_dim(what: &'static str, expected: usize, found: usize) -> Result<(), SetError> {
    if expected == found {
        Ok(())
    } else {
        Err(SetError::DimensionMismatch {
            what,
            expected,
            found,
        })
    }
}

/// Indices of the rows of `m` that are not exactly zero, or `None` if some zero row has a
/// right-hand side that `feasible_rhs` rejects.
fn nonzero_rows(
    m: &DMatrix<f64>,
    rhs: &DVector<f64>,
    feasible_rhs: impl Fn(f64) -> bool,
) -> Option<Vec<usize>> {
    let mut kept = Vec::with_capacity(m.nrows());
    for (i, (row, &r)) in m.row_iter().zip(rhs.iter()).enumerate() {
        if row.iter().any(|&v| v != 0.0) {
            kept.push(i);
        } else if !feasible_rhs(r) {
            return None;
        }
    }
    Some(kept)
}

/// Constraint data in Clarabel form: `A x + s = b`, `s` in the listed cones.
struct Prepared {
    a: CscMatrix<f64>,
    b: Vec<f64>,
    cones: Vec<SupportedConeT<f64>>,
    n: usize,
}

enum Raw {
    Optimal(DVector<f64>),
    Infeasible,
    DualInfeasible,
}

impl Prepared {
    fn solve(&self, c: &DVector<f64>) -> Result<Raw, SetError> {
        if self.b.is_empty() {
            // Clarabel is not needed (and not exercised) for an unconstrained LP.
            return Ok(if c.iter().all(|&v| v == 0.0) {
                Raw::Optimal(DVector::zeros(self.n))
            } else {
                Raw::DualInfeasible
            });
        }
        let settings = DefaultSettings::<f64> {
            verbose: false,
            tol_gap_abs: LP_TOLERANCE,
            tol_gap_rel: LP_TOLERANCE,
            tol_feas: LP_TOLERANCE,
            ..DefaultSettings::default()
        };
        let p = CscMatrix::<f64>::zeros((self.n, self.n));
        let q: Vec<f64> = c.iter().copied().collect();
        let mut solver = DefaultSolver::new(&p, &q, &self.a, &self.b, &self.cones, settings)
            .map_err(|e| SetError::Solver {
                reason: format!("Clarabel rejected the problem data: {e}"),
            })?;
        solver.solve();
        let status = solver.solution.status;
        match status {
            SolverStatus::Solved | SolverStatus::AlmostSolved => {
                let x = DVector::from_vec(solver.solution.x.clone());
                if x.iter().all(|v| v.is_finite()) {
                    Ok(Raw::Optimal(x))
                } else {
                    Err(SetError::Solver {
                        reason: format!("Clarabel reported {status:?} with a non-finite solution"),
                    })
                }
            }
            SolverStatus::PrimalInfeasible | SolverStatus::AlmostPrimalInfeasible => {
                Ok(Raw::Infeasible)
            }
            SolverStatus::DualInfeasible | SolverStatus::AlmostDualInfeasible => {
                Ok(Raw::DualInfeasible)
            }
            other => Err(SetError::Solver {
                reason: format!("Clarabel stopped with status {other:?}"),
            }),
        }
    }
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

    fn optimal(outcome: LpOutcome) -> (DVector<f64>, f64) {
        match outcome {
            LpOutcome::Optimal { x, value } => (x, value),
            other => panic!("expected an optimal solution, got {other:?}"),
        }
    }

    #[test]
    fn solves_a_small_lp() {
        // min x + y  s.t.  x >= 1, y >= 2, x + y <= 10.
        let a = mat(3, 2, &[-1.0, 0.0, 0.0, -1.0, 1.0, 1.0]);
        let (x, value) = optimal(solve_lp(&v(&[1.0, 1.0]), &a, &v(&[-1.0, -2.0, 10.0])).unwrap());
        assert!((value - 3.0).abs() < 1e-8);
        assert!((x - v(&[1.0, 2.0])).amax() < 1e-8);
    }

    #[test]
    fn detects_infeasibility_and_unboundedness() {
        let a = mat(2, 1, &[1.0, -1.0]);
        assert_eq!(
            solve_lp(&v(&[1.0]), &a, &v(&[0.0, -1.0])).unwrap(),
            LpOutcome::Infeasible
        );
        assert_eq!(
            solve_lp(&v(&[-1.0]), &mat(1, 1, &[-1.0]), &v(&[0.0])).unwrap(),
            LpOutcome::Unbounded
        );
    }

    #[test]
    fn infeasible_wins_over_unbounded_objective() {
        // x <= 0 and x >= 1 with a free y whose cost is unbounded: primal and dual infeasible.
        let a = mat(2, 2, &[1.0, 0.0, -1.0, 0.0]);
        assert_eq!(
            solve_lp(&v(&[0.0, -1.0]), &a, &v(&[0.0, -1.0])).unwrap(),
            LpOutcome::Infeasible
        );
    }

    #[test]
    fn zero_rows_are_decided_before_the_solver() {
        let a = mat(3, 1, &[0.0, 1.0, -1.0]);
        assert_eq!(
            solve_lp(&v(&[1.0]), &a, &v(&[-1e-300, 1.0, 1.0])).unwrap(),
            LpOutcome::Infeasible
        );
        let (x, value) = optimal(solve_lp(&v(&[1.0]), &a, &v(&[0.0, 1.0, 1.0])).unwrap());
        assert!((value + 1.0).abs() < 1e-8 && (x[0] + 1.0).abs() < 1e-8);
        // Only zero rows left: the LP is unconstrained.
        let zeros = DMatrix::zeros(2, 2);
        assert_eq!(
            solve_lp(&v(&[1.0, 0.0]), &zeros, &v(&[0.0, 3.0])).unwrap(),
            LpOutcome::Unbounded
        );
        let (x, value) = optimal(solve_lp(&v(&[0.0, 0.0]), &zeros, &v(&[0.0, 3.0])).unwrap());
        assert_eq!((x, value), (v(&[0.0, 0.0]), 0.0));
    }

    #[test]
    fn equality_constraints() {
        // min x1 + 2 x2  s.t.  x1 + x2 = 1, x >= 0.
        let a = mat(2, 2, &[-1.0, 0.0, 0.0, -1.0]);
        let aeq = mat(2, 2, &[1.0, 1.0, 0.0, 0.0]);
        let b = v(&[0.0, 0.0]);
        let (x, value) =
            optimal(solve_lp_eq(&v(&[1.0, 2.0]), &a, &b, &aeq, &v(&[1.0, 0.0])).unwrap());
        assert!((value - 1.0).abs() < 1e-8);
        assert!((x - v(&[1.0, 0.0])).amax() < 1e-8);
        assert_eq!(
            solve_lp_eq(&v(&[1.0, 2.0]), &a, &b, &aeq, &v(&[1.0, 0.5])).unwrap(),
            LpOutcome::Infeasible
        );
        // x1 + x2 = -1 contradicts x >= 0.
        assert_eq!(
            solve_lp_eq(&v(&[1.0, 2.0]), &a, &b, &aeq, &v(&[-1.0, 0.0])).unwrap(),
            LpOutcome::Infeasible
        );
    }

    #[test]
    fn malformed_data_is_an_error() {
        let a = mat(1, 2, &[1.0, 1.0]);
        assert!(matches!(
            solve_lp(&v(&[1.0]), &a, &v(&[1.0])),
            Err(SetError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            solve_lp(&v(&[1.0, 1.0]), &a, &v(&[1.0, 2.0])),
            Err(SetError::DimensionMismatch { .. })
        ));
        assert!(matches!(
            solve_lp(&v(&[1.0, f64::NAN]), &a, &v(&[1.0])),
            Err(SetError::NonFinite { what: "c" })
        ));
        assert!(matches!(
            solve_lp(&v(&[1.0, 1.0]), &a, &v(&[f64::INFINITY])),
            Err(SetError::NonFinite { what: "b" })
        ));
    }
}
