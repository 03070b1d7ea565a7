//! The LP facade of the set computations: the dense simplex method by default, Clarabel as
//! the fallback and the cross-check reference.

use std::sync::atomic::{AtomicU64, Ordering};

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
    ZeroConeT,
};
use nalgebra::{DMatrix, DVector};

use crate::linalg::{all_finite, dense_to_csc};
use crate::sets::error::SetError;
use crate::sets::simplex::{DenseSimplex, SimplexOutcome};
use serde::Serialize;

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

/// Solves `min c'x subject to A x <= b` by the dense simplex method of
/// the module `sets::simplex` (an exact vertex), falling back to Clarabel only if the simplex
/// method reports numerical failure (counted in [`lp_statistics`]).
///
/// Rows of `A` that are exactly zero are decided here (`0 <= b_i` either holds or makes the
/// problem infeasible) and are not passed to the solver.
///
/// # Errors
/// [`SetError::DimensionMismatch`] / [`SetError::NonFinite`] for malformed data and
/// [`SetError::Solver`] when both the simplex method and Clarabel fail.
pub fn solve_lp(
    c: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Result<LpOutcome, SetError> {
    let n = c.len();
    solve_lp_eq(c, a, b, &DMatrix::zeros(0, n), &DVector::zeros(0))
}

/// Solves `min c'x subject to A x <= b, A_eq x = b_eq` (as [`solve_lp`]).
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
    match PreparedLp::new_eq(a, b, a_eq, b_eq)? {
        Some(mut lp) => lp.minimize(c),
        None => Ok(LpOutcome::Infeasible),
    }
}

/// Counts of LPs solved: per design ([`metered`], in `DesignTimings::lp`) or since the
/// process started ([`lp_statistics`]).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct LpStatistics {
    /// LPs solved (any outcome).
    pub solved: u64,
    /// Simplex pivots over all of them.
    pub pivots: u64,
    /// LPs the simplex method could not finish, solved by Clarabel instead.
    pub fallbacks: u64,
}

static LP_SOLVED: AtomicU64 = AtomicU64::new(0);
static LP_PIVOTS: AtomicU64 = AtomicU64::new(0);
static LP_FALLBACKS: AtomicU64 = AtomicU64::new(0);

impl LpStatistics {
    /// The counts of `self` and `other` together.
    pub fn plus(self, other: Self) -> Self {
        Self {
            solved: self.solved + other.solved,
            pivots: self.pivots + other.pivots,
            fallbacks: self.fallbacks + other.fallbacks,
        }
    }
}

thread_local! {
    /// The open meters of this thread, innermost last: an LP counts in the innermost only. A
    /// design runs its LPs on its own thread (none inside a parallel loop), and a design that
    /// rayon runs on this thread while another one waits (work stealing) opens its own meter,
    /// so each design's counts are its own whatever else runs in the process.
    static METERS: std::cell::RefCell<Vec<LpStatistics>> = const { std::cell::RefCell::new(Vec::new()) };
}

/// Adds to the process counters and to this thread's innermost meter.
fn count(solved: u64, pivots: u64, fallbacks: u64) {
    LP_SOLVED.fetch_add(solved, Ordering::Relaxed);
    LP_PIVOTS.fetch_add(pivots, Ordering::Relaxed);
    LP_FALLBACKS.fetch_add(fallbacks, Ordering::Relaxed);
    METERS.with(|m| {
        if let Some(top) = m.borrow_mut().last_mut() {
            top.solved += solved;
            top.pivots += pivots;
            top.fallbacks += fallbacks;
        }
    });
}

/// Runs `f` and returns, with its result, the LPs it solved on this thread (not those of
/// other work in the process, nor of a metered call nested in it).
pub fn metered<R>(f: impl FnOnce() -> R) -> (R, LpStatistics) {
    /// Closes the meter also when `f` unwinds, so that a later meter is not read from it.
    struct Open;
    impl Drop for Open {
        fn drop(&mut self) {
            METERS.with(|m| {
                m.borrow_mut().pop();
            });
        }
    }
    METERS.with(|m| m.borrow_mut().push(LpStatistics::default()));
    let open = Open;
    let out = f();
    let stats = METERS
        .with(|m| m.borrow().last().copied())
        .unwrap_or_default();
    drop(open);
    (out, stats)
}

/// The LP counters since the process started (all threads).
pub fn lp_statistics() -> LpStatistics {
    LpStatistics {
        solved: LP_SOLVED.load(Ordering::Relaxed),
        pivots: LP_PIVOTS.load(Ordering::Relaxed),
        fallbacks: LP_FALLBACKS.load(Ordering::Relaxed),
    }
}

/// An LP over fixed rows, solved for several objectives; each solve after the first starts
/// from the previous optimal vertex (a warm start of the primal simplex method).
pub(crate) struct PreparedLp {
    simplex: Option<DenseSimplex>,
    /// Kept for the Clarabel fallback.
    a: DMatrix<f64>,
    b: DVector<f64>,
    a_eq: DMatrix<f64>,
    b_eq: DVector<f64>,
    n: usize,
}

impl PreparedLp {
    /// Prepares `A x <= b`. `Ok(None)` if a zero row makes the LP infeasible.
    pub(crate) fn new(a: &DMatrix<f64>, b: &DVector<f64>) -> Result<Option<Self>, SetError> {
        let n = a.ncols();
        Self::new_eq(a, b, &DMatrix::zeros(0, n), &DVector::zeros(0))
    }

    /// Prepares `A x <= b, A_eq x = b_eq`. `Ok(None)` if a zero row makes the LP infeasible.
    pub(crate) fn new_eq(
        a: &DMatrix<f64>,
        b: &DVector<f64>,
        a_eq: &DMatrix<f64>,
        b_eq: &DVector<f64>,
    ) -> Result<Option<Self>, SetError> {
        let n = a.ncols();
        check_dim("length of b (rows of A)", a.nrows(), b.len())?;
        check_dim("columns of A_eq", n, a_eq.ncols())?;
        check_dim("length of b_eq (rows of A_eq)", a_eq.nrows(), b_eq.len())?;
        for (what, finite) in [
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
            return Ok(None);
        };
        let Some(eq_rows) = nonzero_rows(a_eq, b_eq, |rhs| rhs == 0.0) else {
            return Ok(None);
        };
        let pick = |m: &DMatrix<f64>, v: &DVector<f64>, rows: &[usize]| {
            let mut out = DMatrix::<f64>::zeros(rows.len(), n);
            let mut rhs = DVector::<f64>::zeros(rows.len());
            for (k, &i) in rows.iter().enumerate() {
                out.row_mut(k).copy_from(&m.row(i));
                rhs[k] = v[i];
            }
            (out, rhs)
        };
        let (a, b) = pick(a, b, &ineq_rows);
        let (a_eq, b_eq) = pick(a_eq, b_eq, &eq_rows);
        let simplex = (n > 0).then(|| DenseSimplex::new(&a, b.as_slice(), &a_eq, b_eq.as_slice()));
        Ok(Some(Self {
            simplex,
            a,
            b,
            a_eq,
            b_eq,
            n,
        }))
    }

    /// Appends the rows `a x ≤ b`, keeping the last basis for a warm start (see
    /// [`DenseSimplex::add_rows`]). Zero rows with `b ≥ 0` are dropped; a zero row with
    /// `b < 0` makes the LP infeasible, reported as `Ok(false)`.
    ///
    /// # Errors
    /// Dimension mismatch or non-finite data.
    pub(crate) fn add_rows(
        &mut self,
        a: &DMatrix<f64>,
        b: &DVector<f64>,
    ) -> Result<bool, SetError> {
        check_dim("columns of the added rows", self.n, a.ncols())?;
        check_dim("length of b (added rows)", a.nrows(), b.len())?;
        if !a.iter().chain(b.iter()).all(|v| v.is_finite()) {
            return Err(SetError::NonFinite { what: "added rows" });
        }
        let keep: Vec<usize> = (0..a.nrows()).filter(|&i| a.row(i).amax() > 0.0).collect();
        if (0..a.nrows()).any(|i| a.row(i).amax() == 0.0 && b[i] < 0.0) {
            return Ok(false);
        }
        let ka = a.select_rows(&keep);
        let kb = b.select_rows(&keep);
        // Without variables (n = 0) every row is a zero row, handled above.
        if let Some(simplex) = self.simplex.as_mut() {
            simplex.add_rows(&ka, kb.as_slice());
        }
        let (r0, n) = (self.a.nrows(), self.n);
        let mut a_all = DMatrix::zeros(r0 + ka.nrows(), n);
        a_all.rows_mut(0, r0).copy_from(&self.a);
        a_all.rows_mut(r0, ka.nrows()).copy_from(&ka);
        self.a = a_all;
        let mut b_all = DVector::zeros(r0 + kb.len());
        b_all.rows_mut(0, r0).copy_from(&self.b);
        b_all.rows_mut(r0, kb.len()).copy_from(&kb);
        self.b = b_all;
        Ok(true)
    }

    /// Minimizes `c'x` over the prepared rows.
    pub(crate) fn minimize(&mut self, c: &DVector<f64>) -> Result<LpOutcome, SetError> {
        check_dim("length of c (columns of A)", self.n, c.len())?;
        if !c.iter().all(|v| v.is_finite()) {
            return Err(SetError::NonFinite { what: "c" });
        }
        count(1, 0, 0);
        let Some(simplex) = self.simplex.as_mut() else {
            return Ok(LpOutcome::Optimal {
                x: DVector::zeros(0),
                value: 0.0,
            });
        };
        if self.a.nrows() + self.a_eq.nrows() == 0 {
            return Ok(if c.iter().all(|&v| v == 0.0) {
                LpOutcome::Optimal {
                    x: DVector::zeros(self.n),
                    value: 0.0,
                }
            } else {
                LpOutcome::Unbounded
            });
        }
        let result = simplex.minimize(c.as_slice());
        count(0, simplex.pivots as u64, 0);
        match result {
            Ok(SimplexOutcome::Optimal(x)) => {
                let x = DVector::from_vec(x);
                let value = c.dot(&x);
                Ok(LpOutcome::Optimal { x, value })
            }
            Ok(SimplexOutcome::Infeasible) => {
                // An infeasible verdict ends a design ("empty set"), so it is confirmed: the
                // dual simplex method's Farkas ray rests on ratio tests with tolerances, and
                // on one degenerate 1001-row Gilbert–Tan LP it called a feasible LP
                // infeasible. Rare (a design stops there), so the cost does not matter.
                match solve_lp_eq_clarabel(c, &self.a, &self.b, &self.a_eq, &self.b_eq) {
                    Ok(LpOutcome::Infeasible) | Err(_) => Ok(LpOutcome::Infeasible),
                    Ok(other) => {
                        count(0, 0, 1);
                        Ok(other)
                    }
                }
            }
            Ok(SimplexOutcome::Unbounded) => Ok(LpOutcome::Unbounded),
            Err(failure) => {
                count(0, 0, 1);
                solve_lp_eq_clarabel(c, &self.a, &self.b, &self.a_eq, &self.b_eq).map_err(|e| {
                    SetError::Solver {
                        reason: format!(
                            "the simplex method failed ({failure:?}) and so did Clarabel: {e}"
                        ),
                    }
                })
            }
        }
    }
}

/// Solves `min c'x subject to A x <= b` with Clarabel (interior point, tolerances 1e-10):
/// the independent reference that tests cross-check the simplex method against.
///
/// # Errors
/// As for [`solve_lp`]; [`SetError::Solver`] when Clarabel stops without a solution or
/// certificate.
pub fn solve_lp_clarabel(
    c: &DVector<f64>,
    a: &DMatrix<f64>,
    b: &DVector<f64>,
) -> Result<LpOutcome, SetError> {
    let n = c.len();
    solve_lp_eq_clarabel(c, a, b, &DMatrix::zeros(0, n), &DVector::zeros(0))
}

/// [`solve_lp_clarabel`] with equality rows `A_eq x = b_eq`.
///
/// # Errors
/// As for [`solve_lp_clarabel`].
pub fn solve_lp_eq_clarabel(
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
    use crate::sets::fixtures::{mat, v};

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

    /// A bounded objective over an unbounded set (the cap row of Clarkson's redundancy LP is
    /// parallel to c, the optimal face is unbounded): optimal, never "unbounded". In 20
    /// dimensions with rows that bound only some directions, as in the terminal sets where
    /// roundoff once left box multipliers above the tolerance.
    #[test]
    fn bounded_objective_on_an_unbounded_face_is_optimal() {
        let n = 20;
        for seed in 0..20u64 {
            let mut x = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            let mut next = || {
                x = x
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                ((x >> 11) as f64 / (1u64 << 53) as f64) - 0.5
            };
            let c: Vec<f64> = (0..n).map(|_| next()).collect();
            // Rows with a'c < 0 (they do not bound c) plus the cap c'x <= 1.
            let mut rows = Vec::new();
            let mut rhs = Vec::new();
            for _ in 0..30 {
                let mut r: Vec<f64> = (0..n).map(|_| next()).collect();
                let rc: f64 = r.iter().zip(&c).map(|(a, b)| a * b).sum();
                if rc > 0.0 {
                    r.iter_mut().for_each(|v| *v = -*v);
                }
                rows.extend(r);
                rhs.push(1.0 + next().abs());
            }
            rows.extend(c.iter().copied());
            rhs.push(1.0);
            let a = DMatrix::from_row_slice(rhs.len(), n, &rows);
            let cv = DVector::from_vec(c.iter().map(|v| -v).collect());
            match solve_lp(&cv, &a, &DVector::from_vec(rhs)).unwrap() {
                LpOutcome::Optimal { value, .. } => {
                    assert!((value + 1.0).abs() < 1e-7, "seed {seed}: {value}")
                }
                other => panic!("seed {seed}: {other:?}"),
            }
        }
    }

    /// The Gilbert–Tan LP of the size sweep's n = 16, m = 4, N = 40 system (1002 rows of the
    /// row-generation working set, 20 columns) and the six objectives solved on it since it was
    /// built, in order (tests/data/warm_false_infeasible.txt). The warm-started dual simplex
    /// method called the sixth infeasible, and the design stopped with "the terminal set for
    /// tracking is empty"; Clarabel solves it. The infeasible verdict is now confirmed.
    #[test]
    fn warm_started_false_infeasibility_is_caught() {
        let text = include_str!("../../tests/data/warm_false_infeasible.txt");
        let (rows, objectives) = text.split_once("objectives\n").unwrap();
        let parse =
            |l: &str| -> Vec<f64> { l.split_whitespace().map(|v| v.parse().unwrap()).collect() };
        let rows: Vec<Vec<f64>> = rows.lines().map(parse).collect();
        let n = 20;
        let a = DMatrix::from_fn(rows.len(), n, |i, j| rows[i][j]);
        let b = DVector::from_fn(rows.len(), |i, _| rows[i][n]);
        let mut lp = PreparedLp::new(&a, &b).unwrap().unwrap();
        for (k, line) in objectives.lines().enumerate() {
            let c = DVector::from_vec(parse(line));
            let out = lp.minimize(&c).unwrap();
            let LpOutcome::Optimal { value, .. } = out else {
                panic!("objective {k}: {out:?}");
            };
            let LpOutcome::Optimal {
                value: reference, ..
            } = solve_lp_clarabel(&c, &a, &b).unwrap()
            else {
                panic!("objective {k}: Clarabel found no optimum");
            };
            assert!(
                (value - reference).abs() <= 1e-6 * (1.0 + reference.abs()),
                "objective {k}: {value} vs Clarabel {reference}"
            );
        }
    }

    /// Rows appended to a prepared LP (warm basis kept) give the same optima as the LP
    /// prepared with all rows at once, and a zero row with b < 0 makes it infeasible.
    #[test]
    fn added_rows_match_a_fresh_lp() {
        // A square |x| ≤ 2, then the cuts x1 + x2 ≤ 1 and x1 − 2 x2 ≤ 0.5.
        let a1 = mat(4, 2, &[1.0, 0.0, -1.0, 0.0, 0.0, 1.0, 0.0, -1.0]);
        let b1 = v(&[2.0, 2.0, 2.0, 2.0]);
        let a2 = mat(2, 2, &[1.0, 1.0, 1.0, -2.0]);
        let b2 = v(&[1.0, 0.5]);
        let mut lp = PreparedLp::new(&a1, &b1).unwrap().unwrap();
        let c = v(&[-1.0, -0.3]);
        let _ = lp.minimize(&c).unwrap();
        assert!(lp.add_rows(&a2, &b2).unwrap());
        let mut all_a = DMatrix::zeros(6, 2);
        all_a.rows_mut(0, 4).copy_from(&a1);
        all_a.rows_mut(4, 2).copy_from(&a2);
        let all_b = v(&[2.0, 2.0, 2.0, 2.0, 1.0, 0.5]);
        for c in [
            v(&[-1.0, -0.3]),
            v(&[0.2, -1.0]),
            v(&[1.0, 1.0]),
            v(&[-1.0, 0.0]),
        ] {
            let (_, warm) = optimal(lp.minimize(&c).unwrap());
            let (_, fresh) = optimal(solve_lp(&c, &all_a, &all_b).unwrap());
            assert!((warm - fresh).abs() < 1e-9, "{warm} vs {fresh}");
        }
        assert!(!lp.add_rows(&mat(1, 2, &[0.0, 0.0]), &v(&[-1.0])).unwrap());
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

#[cfg(test)]
mod cross_check {
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    use super::*;

    /// A random LP: `rows` random normals (some repeated, some scaled), offsets that make it
    /// feasible, infeasible or unbounded depending on the draw, and data spanning `scale`.
    fn random_lp(
        rng: &mut ChaCha8Rng,
        n: usize,
        rows: usize,
        scale: f64,
    ) -> (DVector<f64>, DMatrix<f64>, DVector<f64>) {
        let mut a = DMatrix::<f64>::zeros(rows, n);
        let mut b = DVector::<f64>::zeros(rows);
        let center: Vec<f64> = (0..n)
            .map(|_| rng.random_range(-1.0..1.0) * scale)
            .collect();
        for i in 0..rows {
            if i > 0 && rng.random_bool(0.1) {
                // A duplicate (possibly rescaled) row: degeneracy.
                let k = rng.random_range(0..i);
                let s = rng.random_range(0.1..10.0);
                let row = a.row(k) * s;
                a.row_mut(i).copy_from(&row);
                b[i] = b[k] * s;
                continue;
            }
            let row_scale = 10f64.powf(rng.random_range(-3.0..3.0));
            for j in 0..n {
                a[(i, j)] = rng.random_range(-1.0..1.0) * row_scale;
            }
            let at_center: f64 = (0..n).map(|j| a[(i, j)] * center[j]).sum();
            let norm = a.row(i).norm();
            b[i] = at_center + norm * scale * rng.random_range(-0.05..1.0);
        }
        let c = DVector::from_fn(n, |_, _| rng.random_range(-1.0..1.0));
        (c, a, b)
    }

    #[test]
    fn simplex_agrees_with_clarabel_on_random_lps() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut counts = [0usize; 3];
        let mut clarabel_failures = 0;
        for case in 0..600 {
            let n = rng.random_range(1..7);
            let rows = rng.random_range(1..40);
            let scale = 10f64.powf(rng.random_range(-3.0..4.0));
            let (c, a, b) = random_lp(&mut rng, n, rows, scale);
            let ours = solve_lp(&c, &a, &b).unwrap();
            let Ok(reference) = solve_lp_clarabel(&c, &a, &b) else {
                // Clarabel itself fails on some degenerate draws; the reference is missing.
                clarabel_failures += 1;
                continue;
            };
            match (&ours, &reference) {
                (
                    LpOutcome::Optimal { x, value },
                    LpOutcome::Optimal {
                        value: reference, ..
                    },
                ) => {
                    counts[0] += 1;
                    let tol = 1e-7 * (1.0 + reference.abs()) + 1e-7 * scale * c.amax();
                    assert!(
                        (value - reference).abs() <= tol,
                        "case {case}: value {value} vs Clarabel {reference}"
                    );
                    for i in 0..a.nrows() {
                        let r = a.row(i).dot(&x.transpose()) - b[i];
                        assert!(
                            r <= 1e-9 * a.row(i).norm() * (1.0 + scale),
                            "case {case}: row {i} violated by {r}"
                        );
                    }
                }
                (LpOutcome::Infeasible, LpOutcome::Infeasible) => counts[1] += 1,
                (LpOutcome::Unbounded, LpOutcome::Unbounded) => counts[2] += 1,
                _ => panic!("case {case}: simplex {ours:?} vs Clarabel {reference:?}"),
            }
        }
        eprintln!("optimal/infeasible/unbounded {counts:?}, Clarabel failures {clarabel_failures}");
        // The generator must exercise every outcome.
        assert!(counts.iter().all(|&k| k > 20), "{counts:?}");
        assert!(clarabel_failures < 30, "{clarabel_failures}");
        assert_eq!(lp_statistics().fallbacks, 0);
    }
}
