//! A dense dual active-set QP solver (Goldfarb & Idnani 1983, in the numerically stable form of
//! Powell's and Turlach's `quadprog`): `min ½ yᵀHy + qᵀy s.t. A y ≤ b` for a fixed positive
//! definite H and fixed A, with q and b changing per solve.
//!
//! Offline: the Cholesky factor H = LLᵀ and J₀ = L⁻ᵀ. Online: start at the unconstrained
//! minimizer −H⁻¹q, then repeatedly add the most violated constraint — taking a dual step,
//! dropping blocking constraints, until it is satisfied — while maintaining the factorization
//! Jᵀ N_A = [R; 0] of the active normals by Givens rotations. Every iterate is dual feasible, so
//! the first primal feasible one is optimal; a violated constraint that no step can satisfy
//! certifies infeasibility. The workspace is allocated once; a solve allocates nothing.
//!
//! Warm start (as DAQP does with its LDLᵀ factors): the working set of the previous solve and
//! its factorization J, R are kept. The next solve starts from the minimizer on that working set
//! for the new q and b — x = x₀ + J₁v with Rᵀv = −(b_W + N_Wᵀx₀), x₀ = −H⁻¹q, multipliers
//! u = R⁻¹v — drops constraints with negative multipliers one at a time (Givens updates of R and
//! J), and continues with the dual method from that dual feasible point. When the working set is
//! still optimal that is a triangular solve and one scan of the rows. A warm solve that fails or
//! reports infeasibility is repeated cold (which certifies the verdict), and every
//! [`WARM_REFRESH`] warm solves one cold solve refreshes J from J₀ = L⁻ᵀ so that rounding in the
//! rotations cannot accumulate. On a cold start, the violated constraints active at the previous
//! solution are added first (any violated constraint is a valid choice for the dual method, so
//! this only changes the path, not the result).

use nalgebra::{DMatrix, DVector};

use super::{QpError, QpSolver, QpStatus};
use crate::linalg::mat_vec;

/// Settings of the active-set solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveSetSettings {
    /// Iteration cap (additions plus removals); reaching it returns [`QpStatus::Failed`], and
    /// the controllers then re-solve with Clarabel. Default 50·(n + m).
    pub max_iter: Option<usize>,
    /// A constraint counts as satisfied when `A_i y − b_i ≤ feas_tol (|b_i| + ‖A_i‖₁ ‖y‖_∞)`,
    /// relative to the magnitude of the row's terms, so the same QP stated in other units is
    /// solved alike (an absolute `1 +` accepted rows violated by 10 % of their size when the
    /// states were in units of 1e-9). Default 1e-10.
    pub feas_tol: f64,
}

impl Default for ActiveSetSettings {
    fn default() -> Self {
        Self {
            max_iter: None,
            feas_tol: 1e-10,
        }
    }
}

/// The Givens rotation that maps (a, b) to (h, 0): `Some((a/h, b/h, h))` with h = √(a² + b²),
/// `None` when a = b = 0. The pair is scaled by its larger entry first, and an entry below
/// 1e-100 of it counts as zero, so the squares are normal numbers and (c, s) is orthonormal to
/// rounding even when a or b is subnormal (where `hypot`'s subnormal result carries a few bits
/// only and the rotation would skew J). Non-finite input gives NaN, which fails the solve.
#[inline]
fn givens(a: f64, b: f64) -> Option<(f64, f64, f64)> {
    let big = a.abs().max(b.abs());
    if big == 0.0 {
        return None;
    }
    if !big.is_normal() {
        if !big.is_finite() {
            return Some((f64::NAN, f64::NAN, big));
        }
        // Subnormal: an exact power-of-two scaling makes both entries normal.
        let k = 2f64.powi(600);
        let (ea, eb) = (a * k, b * k);
        let h = (ea * ea + eb * eb).sqrt();
        return Some((ea / h, eb / h, h / k));
    }
    let inv = 1.0 / big;
    let (mut ea, mut eb) = (a * inv, b * inv);
    if ea.abs() < 1e-100 {
        ea = 0.0;
    }
    if eb.abs() < 1e-100 {
        eb = 0.0;
    }
    let hs = (ea * ea + eb * eb).sqrt();
    let ih = 1.0 / hs;
    Some((ea * ih, eb * ih, hs * big))
}

/// Folds d[jj] into d[jj − 1] by the rotation (cc, ss) of length h, with quadprog's sign
/// convention: the applied rotation has a nonnegative cosine, and d[jj − 1] becomes ±h with the
/// sign of its old value. Returns the (cosine, sine) to apply to J.
#[inline]
fn fold_into(d: &mut [f64], jj: usize, cc: f64, ss: f64, h: f64) -> (f64, f64) {
    d[jj] = 0.0;
    if cc < 0.0 {
        d[jj - 1] = -h;
        (-cc, -ss)
    } else {
        d[jj - 1] = h;
        (cc, ss)
    }
}

/// Applies the Givens reflection (cosine `cc`, sine `ss`) [t₁, t₂] ← [cc t₁ + ss t₂, ss t₁ − cc t₂]
/// to the adjacent columns `c` and `c + 1` of the n-row column-major matrix `j`, as contiguous
/// slices. (quadprog writes the second entry as ss/(1 + cc)·(t₁ + t₁') − t₂, one multiplication
/// fewer but one division more; at these sizes the division's latency is what costs.)
#[inline]
fn rotate_columns(j: &mut DMatrix<f64>, n: usize, c: usize, cc: f64, ss: f64) {
    let (left, right) = j.as_mut_slice().split_at_mut((c + 1) * n);
    let a_col = &mut left[c * n..];
    let b_col = &mut right[..n];
    for (t1, t2) in a_col.iter_mut().zip(b_col.iter_mut()) {
        let a = *t1 * cc + *t2 * ss;
        *t2 = ss * *t1 - cc * *t2;
        *t1 = a;
    }
}

/// Warm solves between two cold ones (which rebuild J from J₀ = L⁻ᵀ).
pub const WARM_REFRESH: usize = 1000;

/// The Goldfarb–Idnani solver with its workspace.
///
/// ```
/// use dsmpc::qp::{ActiveSetQp, ActiveSetSettings, QpSolver, QpStatus};
/// use nalgebra::{dmatrix, dvector, DVector};
///
/// // min ½‖y‖² − y1 − y2  s.t.  y1 + y2 ≤ 1: the minimizer is (0.5, 0.5).
/// let mut qp = ActiveSetQp::new(&dmatrix![1.0, 0.0; 0.0, 1.0], &dmatrix![1.0, 1.0],
///     ActiveSetSettings::default())?;
/// let mut y = DVector::zeros(2);
/// assert_eq!(qp.solve(&dvector![-1.0, -1.0], &dvector![1.0], &mut y), QpStatus::Solved);
/// assert!((y - dvector![0.5, 0.5]).amax() < 1e-12);
/// # Ok::<(), dsmpc::qp::QpError>(())
/// ```
#[derive(Debug, Clone)]
pub struct ActiveSetQp {
    n: usize,
    m: usize,
    /// −A, row-major (m × n): constraint i is n_iᵀy + b_i ≥ 0.
    nrm: Vec<f64>,
    /// ‖A_i‖₁ per row: with ‖y‖_∞ the magnitude of the row's term A_i y, for the relative
    /// feasibility test.
    row_l1: Vec<f64>,
    /// A (m × n, column-major): all slacks b − A y at once by one gemv, vectorized over rows.
    a: DMatrix<f64>,
    /// J₀ = L⁻ᵀ (n × n).
    j0: DMatrix<f64>,
    /// H⁻¹ (n × n), for the unconstrained start.
    hinv: DMatrix<f64>,
    settings: ActiveSetSettings,
    max_iter: usize,
    // workspace
    j: DMatrix<f64>,
    r: DMatrix<f64>,
    d: DVector<f64>,
    z: DVector<f64>,
    rr: Vec<f64>,
    /// Suffix sums of squares of d (the lengths of `add_constraint`'s rotations).
    tail2: Vec<f64>,
    /// 1 / R_ii for the working set, so that the triangular solves multiply instead of divide.
    rinv: Vec<f64>,
    u: Vec<f64>,
    active: Vec<usize>,
    is_active: Vec<bool>,
    was_active: Vec<bool>,
    s: DVector<f64>,
    x: DVector<f64>,
    np: DVector<f64>,
    /// x₀ = −H⁻¹q of the current solve.
    x0: DVector<f64>,
    /// The size of the working set at the end of the last successful solve, whose J, R and
    /// `active[..k]` are still valid (`None`: start cold).
    warm: Option<usize>,
    /// Working-set size when `run` returned.
    iq_end: usize,
    /// Warm solves since the last cold one.
    since_cold: usize,
    iterations: usize,
}

impl ActiveSetQp {
    /// Factors H (must be symmetric positive definite) and stores A.
    pub fn new(
        hessian: &DMatrix<f64>,
        a: &DMatrix<f64>,
        settings: ActiveSetSettings,
    ) -> Result<Self, QpError> {
        let n = hessian.nrows();
        if hessian.ncols() != n || a.ncols() != n || n == 0 {
            return Err(QpError::Setup(format!(
                "Hessian {}x{} and constraint matrix {}x{} do not match",
                hessian.nrows(),
                hessian.ncols(),
                a.nrows(),
                a.ncols()
            )));
        }
        if hessian.iter().chain(a.iter()).any(|v| !v.is_finite()) {
            return Err(QpError::Setup("non-finite QP data".into()));
        }
        let chol = hessian
            .clone()
            .cholesky()
            .ok_or_else(|| QpError::Setup("the Hessian is not positive definite".into()))?;
        let l = chol.l();
        let lt_inv = l
            .transpose()
            .try_inverse()
            .ok_or_else(|| QpError::Setup("the Cholesky factor is singular".into()))?;
        let hinv = &lt_inv * lt_inv.transpose();
        let m = a.nrows();
        let mut nrm = vec![0.0; m * n];
        let mut row_l1 = vec![0.0; m];
        for i in 0..m {
            for k in 0..n {
                nrm[i * n + k] = -a[(i, k)];
                row_l1[i] += a[(i, k)].abs();
            }
        }
        let max_iter = settings.max_iter.unwrap_or(50 * (n + m));
        Ok(Self {
            n,
            m,
            nrm,
            row_l1,
            a: a.clone(),
            j0: lt_inv,
            hinv,
            settings,
            max_iter,
            j: DMatrix::zeros(n, n),
            r: DMatrix::zeros(n, n),
            d: DVector::zeros(n),
            z: DVector::zeros(n),
            rr: vec![0.0; n],
            tail2: vec![0.0; n],
            rinv: vec![0.0; n],
            u: vec![0.0; n + 1],
            active: vec![0; n + 1],
            is_active: vec![false; m],
            was_active: vec![false; m],
            s: DVector::zeros(m),
            x: DVector::zeros(n),
            np: DVector::zeros(n),
            x0: DVector::zeros(n),
            warm: None,
            iq_end: 0,
            since_cold: 0,
            iterations: 0,
        })
    }

    /// Iterations of the last solve.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    fn forget(&mut self) {
        self.was_active.iter_mut().for_each(|w| *w = false);
        self.warm = None;
        self.since_cold = 0;
    }

    /// x₀ = −H⁻¹q into `self.x0`.
    fn unconstrained(&mut self, q: &DVector<f64>) {
        mat_vec(&self.hinv, q.as_slice(), -1.0, self.x0.as_mut_slice());
    }

    /// The start of a warm solve: the minimizer on the previous working set of `iq` rows for
    /// this q (x₀ in `self.x0`) and b, with the rows of negative multiplier dropped. Returns
    /// the size of the dual feasible working set; `self.x`, `self.u` hold its point.
    fn warm_start(&mut self, iq: usize, b: &DVector<f64>) -> usize {
        let n = self.n;
        let mut iq = iq;
        loop {
            // Rᵀ v = c, c_i = −(b_i + n_iᵀ x₀) (forward substitution; v in `rr`).
            for i in 0..iq {
                let row = self.active[i];
                let nr = &self.nrm[row * n..(row + 1) * n];
                let slack0 = b[row]
                    + nr.iter()
                        .zip(self.x0.iter())
                        .map(|(a, x)| a * x)
                        .sum::<f64>();
                let mut s = -slack0;
                for jj in 0..i {
                    s -= self.r[(jj, i)] * self.rr[jj];
                }
                self.rr[i] = s * self.rinv[i];
            }
            // u = R⁻¹ v (back substitution).
            for i in (0..iq).rev() {
                let mut s = self.rr[i];
                for jj in (i + 1)..iq {
                    s -= self.r[(i, jj)] * self.u[jj];
                }
                self.u[i] = s * self.rinv[i];
            }
            let mut worst: Option<(usize, f64)> = None;
            for (i, &v) in self.u[..iq].iter().enumerate() {
                if v < worst.map_or(0.0, |w| w.1) {
                    worst = Some((i, v));
                }
            }
            match worst {
                Some((pos, _)) => {
                    // delete_constraint shifts a candidate at position iq: none here.
                    self.active[iq] = self.active[iq - 1];
                    self.delete_constraint(pos, iq);
                    iq -= 1;
                }
                _ => break,
            }
        }
        // x = x₀ + J₁ v.
        self.x.copy_from(&self.x0);
        if iq > 0 {
            let v = nalgebra::DVectorView::from_slice(&self.rr[..iq], iq);
            self.x.gemv(1.0, &self.j.columns(0, iq), &v, 1.0);
        }
        self.u[iq] = 0.0;
        iq
    }

    fn slack(&self, i: usize, b: &DVector<f64>) -> f64 {
        let row = &self.nrm[i * self.n..(i + 1) * self.n];
        b[i] + row
            .iter()
            .zip(self.x.iter())
            .map(|(a, x)| a * x)
            .sum::<f64>()
    }

    /// d = Jᵀ n_p.
    fn compute_d(&mut self) {
        let n = self.n;
        let np = self.np.as_slice();
        for (di, col) in self.d.iter_mut().zip(self.j.as_slice().chunks_exact(n)) {
            *di = col.iter().zip(np).map(|(a, b)| a * b).sum();
        }
    }

    /// z = J₂ d₂ (the primal step direction in the null space of the active normals).
    fn update_z(&mut self, iq: usize) {
        let n = self.n;
        if iq == n {
            self.z.fill(0.0);
            return;
        }
        let z = self.z.as_mut_slice();
        z.fill(0.0);
        let cols = &self.j.as_slice()[iq * n..];
        for (col, &di) in cols.chunks_exact(n).zip(&self.d.as_slice()[iq..]) {
            for (zk, &jk) in z.iter_mut().zip(col) {
                *zk += jk * di;
            }
        }
    }

    /// r = R⁻¹ d₁ (the change of the active multipliers).
    fn update_r(&mut self, iq: usize) {
        for i in (0..iq).rev() {
            let mut s = 0.0;
            for jj in (i + 1)..iq {
                s += self.r[(i, jj)] * self.rr[jj];
            }
            self.rr[i] = (self.d[i] - s) * self.rinv[i];
        }
    }

    /// Appends n_p to the active set: rotate d so that only its first iq+1 entries are
    /// nonzero (applying the rotations to J), then d[..=iq] is R's new column.
    ///
    /// The rotation that folds d[jj] into d[jj−1] has the norm of the tail d[jj−1..] as its
    /// length. Those norms come from suffix sums of squares, so the square roots and the
    /// reciprocal of every rotation are independent of each other instead of a chain of
    /// `hypot` and two divisions per rotation. The tail is scaled by its largest entry first,
    /// and entries below 1e-100 of it are set to zero: every square is then a normal number,
    /// so each rotation is orthogonal to rounding. (A subnormal square, or a subnormal length
    /// from `hypot`, carries a few bits only and would skew J; the entries dropped change n_p
    /// by less than 1e-100 relative, far below rounding.)
    fn add_constraint(&mut self, iq: usize) -> bool {
        let n = self.n;
        if iq + 1 < n {
            let d = &mut self.d.as_mut_slice()[iq..];
            let big = d.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            if big.is_normal() {
                let scale = 1.0 / big;
                let tail2 = &mut self.tail2[iq..];
                let mut acc = 0.0;
                for (e, t) in d.iter_mut().zip(tail2.iter_mut()).rev() {
                    *e *= scale;
                    if e.abs() < 1e-100 {
                        *e = 0.0;
                    }
                    acc += *e * *e;
                    *t = acc;
                }
                for jj in (1..d.len()).rev() {
                    let h2 = tail2[jj - 1];
                    if h2 == 0.0 {
                        continue;
                    }
                    let h = h2.sqrt();
                    let inv = 1.0 / h;
                    let (cc, ss) = fold_into(d, jj, d[jj - 1] * inv, d[jj] * inv, h);
                    rotate_columns(&mut self.j, n, iq + jj - 1, cc, ss);
                }
                d[0] *= big;
            } else if big != 0.0 {
                // Non-finite (the solve then fails) or subnormal (the degeneracy test below
                // rejects the row): one rotation at a time.
                for jj in (1..d.len()).rev() {
                    let Some((cc, ss, h)) = givens(d[jj - 1], d[jj]) else {
                        continue;
                    };
                    let (cc, ss) = fold_into(d, jj, cc, ss, h);
                    rotate_columns(&mut self.j, n, iq + jj - 1, cc, ss);
                }
            }
        }
        for i in 0..=iq {
            self.r[(i, iq)] = self.d[i];
        }
        self.rinv[iq] = 1.0 / self.d[iq];
        let rnorm = (0..=iq).map(|i| self.r[(i, i)].abs()).fold(0.0, f64::max);
        self.d[iq].abs() > f64::EPSILON * rnorm.max(1.0) * 100.0
    }

    /// Removes the active constraint at position `pos` (0-based) and restores R's triangular
    /// form by Givens rotations (applied to J as well). `iq` is the number active before.
    fn delete_constraint(&mut self, pos: usize, iq: usize) {
        let n = self.n;
        let gone = self.active[pos];
        self.is_active[gone] = false;
        // Shift positions pos+1..=iq down by one; the candidate constraint's multiplier sits
        // at position iq and moves with them. R's columns are contiguous (column-major).
        self.active.copy_within(pos + 1..=iq, pos);
        self.u.copy_within(pos + 1..=iq, pos);
        self.u[iq] = 0.0;
        let rs = self.r.as_mut_slice();
        rs.copy_within((pos + 1) * n..iq * n, pos * n);
        rs[(iq - 1) * n..iq * n].fill(0.0);
        let iq = iq - 1;
        for jj in pos..iq {
            let Some((mut cc, mut ss, h)) = givens(self.r[(jj, jj)], self.r[(jj + 1, jj)]) else {
                continue;
            };
            self.r[(jj + 1, jj)] = 0.0;
            if cc < 0.0 {
                self.r[(jj, jj)] = -h;
                cc = -cc;
                ss = -ss;
            } else {
                self.r[(jj, jj)] = h;
            }
            for k in (jj + 1)..iq {
                let t1 = self.r[(jj, k)];
                let t2 = self.r[(jj + 1, k)];
                self.r[(jj, k)] = t1 * cc + t2 * ss;
                self.r[(jj + 1, k)] = ss * t1 - cc * t2;
            }
            rotate_columns(&mut self.j, n, jj, cc, ss);
        }
        for i in pos..iq {
            self.rinv[i] = 1.0 / self.r[(i, i)];
        }
    }

    /// The most violated constraint, preferring those active at the previous solution
    /// (`Ok(None)`: every row holds); `Err(())` when a slack is not finite (non-finite q or b).
    /// The slacks b − A x of all rows come from one gemv, which vectorizes over the rows.
    #[allow(clippy::result_unit_err)]
    fn pick(&mut self, b: &DVector<f64>) -> Result<Option<usize>, ()> {
        self.s.copy_from(b);
        let m = self.m;
        let s_all = self.s.as_mut_slice();
        for (col, &xk) in self.a.as_slice().chunks_exact(m).zip(self.x.as_slice()) {
            for (si, &aik) in s_all.iter_mut().zip(col) {
                *si -= aik * xk;
            }
        }
        let tol = self.settings.feas_tol;
        let xmax = self.x.amax();
        // A branch-free first pass (four lanes, so it vectorizes): is any row violated, and is
        // every slack finite (s·0 is NaN exactly for a non-finite s)? In most solves the answer
        // is "none violated" and the search below is skipped.
        let mut lo = [f64::INFINITY; 4];
        let mut bad = [0.0f64; 4];
        let (s_body, s_rest) = s_all.split_at(m - m % 4);
        let (b_body, b_rest) = b.as_slice().split_at(m - m % 4);
        let (l_body, l_rest) = self.row_l1.split_at(m - m % 4);
        for ((sv, bv), lv) in s_body
            .chunks_exact(4)
            .zip(b_body.chunks_exact(4))
            .zip(l_body.chunks_exact(4))
        {
            for l in 0..4 {
                let v = sv[l] + tol * (bv[l].abs() + lv[l] * xmax);
                lo[l] = if v < lo[l] { v } else { lo[l] };
                bad[l] += sv[l] * 0.0;
            }
        }
        for ((&sv, &bv), &lv) in s_rest.iter().zip(b_rest).zip(l_rest) {
            let v = sv + tol * (bv.abs() + lv * xmax);
            lo[0] = if v < lo[0] { v } else { lo[0] };
            bad[0] += sv * 0.0;
        }
        if bad.iter().any(|v| v.is_nan()) {
            return Err(());
        }
        if lo.iter().all(|&v| v >= 0.0) {
            return Ok(None);
        }
        let mut best: Option<(usize, f64)> = None;
        let mut best_warm: Option<(usize, f64)> = None;
        for i in 0..m {
            let s = self.s[i];
            if s < -tol * (b[i].abs() + self.row_l1[i] * xmax) && !self.is_active[i] {
                if best.map(|(_, v)| s < v).unwrap_or(true) {
                    best = Some((i, s));
                }
                if self.was_active[i] && best_warm.map(|(_, v)| s < v).unwrap_or(true) {
                    best_warm = Some((i, s));
                }
            }
        }
        Ok(best_warm.or(best).map(|(i, _)| i))
    }

    /// One solve, warm from the previous working set when `warm` is `Some`, else cold.
    fn run(&mut self, q: &DVector<f64>, b: &DVector<f64>, warm: Option<usize>) -> QpStatus {
        let n = self.n;
        self.unconstrained(q);
        let mut iq = match warm {
            Some(k) => self.warm_start(k, b),
            None => {
                self.j.copy_from(&self.j0);
                self.r.fill(0.0);
                self.u.iter_mut().for_each(|v| *v = 0.0);
                self.is_active.iter_mut().for_each(|v| *v = false);
                self.x.copy_from(&self.x0);
                0
            }
        };
        self.iterations = 0;
        loop {
            self.iq_end = iq;
            // Step 1: choose a violated constraint.
            let ip = match self.pick(b) {
                Ok(Some(ip)) => ip,
                Ok(None) if self.x.iter().all(|v| v.is_finite()) => return QpStatus::Solved,
                _ => return QpStatus::Failed,
            };
            self.np
                .as_mut_slice()
                .copy_from_slice(&self.nrm[ip * n..(ip + 1) * n]);
            self.u[iq] = 0.0;
            self.active[iq] = ip;
            let mut sp = self.s[ip];
            // Step 2: until n_p is satisfied (and added).
            loop {
                self.iterations += 1;
                if self.iterations > self.max_iter {
                    return QpStatus::Failed;
                }
                self.compute_d();
                self.update_z(iq);
                self.update_r(iq);
                // Partial (dual) step: the first active multiplier to reach zero.
                let mut t1 = f64::INFINITY;
                let mut l = usize::MAX;
                for k in 0..iq {
                    if self.rr[k] > 0.0 {
                        let t = self.u[k] / self.rr[k];
                        if t < t1 {
                            t1 = t;
                            l = k;
                        }
                    }
                }
                // Full (primal) step.
                let zz: f64 = self.z.iter().map(|v| v * v).sum();
                let zn: f64 = self.z.iter().zip(self.np.iter()).map(|(a, b)| a * b).sum();
                let t2 = if zz > f64::EPSILON * 1e3 && zn > 0.0 {
                    -sp / zn
                } else {
                    f64::INFINITY
                };
                let t = t1.min(t2);
                if !t.is_finite() {
                    // No step can satisfy n_p: the QP is infeasible.
                    return QpStatus::Infeasible;
                }
                if !t2.is_finite() {
                    // Dual step only, then drop the blocking constraint.
                    for k in 0..iq {
                        self.u[k] -= t * self.rr[k];
                    }
                    self.u[iq] += t;
                    self.delete_constraint(l, iq);
                    iq -= 1;
                    continue;
                }
                for k in 0..n {
                    self.x[k] += t * self.z[k];
                }
                for k in 0..iq {
                    self.u[k] -= t * self.rr[k];
                }
                self.u[iq] += t;
                if t == t2 {
                    if !self.add_constraint(iq) {
                        return QpStatus::Failed;
                    }
                    self.is_active[ip] = true;
                    iq += 1;
                    break;
                }
                // Partial step: drop the blocking constraint and continue with n_p.
                self.delete_constraint(l, iq);
                iq -= 1;
                sp = self.slack(ip, b);
                let scale = b[ip].abs() + self.row_l1[ip] * self.x.amax();
                if sp >= -self.settings.feas_tol * scale {
                    // n_p became satisfied by the partial step; it stays inactive.
                    break;
                }
            }
        }
    }
}

impl QpSolver for ActiveSetQp {
    fn solve(&mut self, q: &DVector<f64>, b: &DVector<f64>, y: &mut DVector<f64>) -> QpStatus {
        if q.len() != self.n || b.len() != self.m || y.len() != self.n {
            return QpStatus::Failed;
        }
        let warm = self.warm.filter(|_| self.since_cold < WARM_REFRESH);
        let mut st = self.run(q, b, warm);
        let mut iterations = self.iterations;
        if warm.is_some() {
            if st == QpStatus::Solved {
                self.since_cold += 1;
            } else {
                // A cold solve confirms an infeasibility verdict and recovers from a failure.
                st = self.run(q, b, None);
                iterations += self.iterations;
                self.since_cold = 0;
            }
        } else {
            self.since_cold = 0;
        }
        self.iterations = iterations;
        if st == QpStatus::Solved {
            y.copy_from(&self.x);
            // Remember the active set for the next solve.
            for i in 0..self.m {
                self.was_active[i] = self.is_active[i];
            }
            self.warm = Some(self.iq_end);
        } else {
            self.forget();
        }
        st
    }
    fn n_variables(&self) -> usize {
        self.n
    }
    fn n_constraints(&self) -> usize {
        self.m
    }
    fn reset_warm_start(&mut self) {
        self.forget();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::qp::ClarabelQp;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn small_qp() {
        let h = DMatrix::identity(2, 2);
        let a = DMatrix::from_row_slice(3, 2, &[1.0, 1.0, -1.0, 0.0, 0.0, -1.0]);
        let mut s = ActiveSetQp::new(&h, &a, Default::default()).unwrap();
        let mut y = DVector::zeros(2);
        let q = DVector::from_vec(vec![-1.0, -1.0]);
        assert_eq!(
            s.solve(&q, &DVector::from_vec(vec![1.0, 10.0, 10.0]), &mut y),
            QpStatus::Solved
        );
        assert!((y[0] - 0.5).abs() < 1e-14 && (y[1] - 0.5).abs() < 1e-14);
        assert_eq!(
            s.solve(&q, &DVector::from_vec(vec![-1.0, 0.0, 0.0]), &mut y),
            QpStatus::Infeasible
        );
    }

    fn random_qp(rng: &mut ChaCha8Rng, n: usize, m: usize) -> (DMatrix<f64>, DMatrix<f64>) {
        let g = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
        let h = &g * g.transpose() + DMatrix::identity(n, n) * 0.1;
        let a = DMatrix::from_fn(m, n, |_, _| rng.random_range(-1.0..1.0));
        (h, a)
    }

    #[test]
    fn agrees_with_clarabel_on_random_qps() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut solved = 0;
        let mut infeasible = 0;
        for trial in 0..300 {
            let n = 2 + trial % 7;
            let m = 1 + (trial * 7) % 25;
            let (h, mut a) = random_qp(&mut rng, n, m);
            // Some redundant (duplicated, scaled) rows to exercise degeneracy.
            if m > 3 {
                let row = a.row(0) * 2.0;
                a.set_row(1, &row);
            }
            let q = DVector::from_fn(n, |_, _| rng.random_range(-2.0..2.0));
            let mut b = DVector::from_fn(m, |_, _| rng.random_range(-0.5..1.0));
            if m > 3 {
                b[1] = 2.0 * b[0];
            }
            let mut fast = ActiveSetQp::new(&h, &a, Default::default()).unwrap();
            let mut cl = ClarabelQp::new(&h, &a).unwrap();
            let (mut y1, mut y2) = (DVector::zeros(n), DVector::zeros(n));
            let s1 = fast.solve(&q, &b, &mut y1);
            let s2 = cl.solve(&q, &b, &mut y2);
            assert_eq!(s1, s2, "trial {trial}: status");
            if s1 == QpStatus::Solved {
                solved += 1;
                let obj = |y: &DVector<f64>| 0.5 * (y.transpose() * &h * y)[(0, 0)] + q.dot(y);
                assert!((&y1 - &y2).amax() < 1e-7, "trial {trial}: {y1} vs {y2}");
                assert!((obj(&y1) - obj(&y2)).abs() < 1e-7 * (1.0 + obj(&y2).abs()));
                assert!((&a * &y1 - &b).max() < 1e-9 * (1.0 + b.amax()));
            } else {
                infeasible += 1;
            }
        }
        assert!(
            solved > 100 && infeasible > 10,
            "{solved} solved, {infeasible} infeasible"
        );
    }

    #[test]
    /// Slowly varying data, as in closed loop: the warm working set is kept (zero iterations
    /// when it stays optimal), rows leave it through negative multipliers and enter through
    /// violations, and every solution equals the cold one; infeasible instances agree too.
    fn warm_working_set_follows_changing_data() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (n, m) = (8, 40);
        let (h, a) = random_qp(&mut rng, n, m);
        let mut warm = ActiveSetQp::new(&h, &a, Default::default()).unwrap();
        let mut cold = ActiveSetQp::new(&h, &a, Default::default()).unwrap();
        let (mut zero_iter, mut left, mut infeasible) = (0, 0, 0);
        let mut prev_active = 0usize;
        for k in 0..2000 {
            let t = k as f64 * 0.01;
            let q = DVector::from_fn(n, |i, _| 4.0 * (t + i as f64).sin());
            let mut b = DVector::from_fn(m, |i, _| 0.5 + 0.3 * (0.7 * t + i as f64).cos());
            if k % 97 == 50 {
                // An infeasible instance: two opposite rows that cross.
                b[0] = -10.0;
            }
            let (mut y1, mut y2) = (DVector::zeros(n), DVector::zeros(n));
            cold.reset_warm_start();
            let s1 = warm.solve(&q, &b, &mut y1);
            let s2 = cold.solve(&q, &b, &mut y2);
            assert_eq!(s1, s2, "step {k}");
            if s1 == QpStatus::Solved {
                assert!((&y1 - &y2).amax() < 1e-9 * (1.0 + y2.amax()), "step {k}");
                zero_iter += (warm.iterations() == 0) as usize;
                let active = warm.iq_end;
                left += (active < prev_active) as usize;
                prev_active = active;
            } else {
                infeasible += 1;
            }
        }
        assert!(zero_iter > 1000, "{zero_iter}");
        assert!(left > 10, "{left}");
        assert!(infeasible > 0);
    }

    #[test]
    fn warm_start_gives_the_same_solution() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let (h, a) = random_qp(&mut rng, 6, 30);
        let mut warm = ActiveSetQp::new(&h, &a, Default::default()).unwrap();
        let mut cold = ActiveSetQp::new(&h, &a, Default::default()).unwrap();
        let b = DVector::from_element(30, 0.3);
        for k in 0..50 {
            let q = DVector::from_fn(6, |i, _| ((k + i) as f64 * 0.37).sin() * 3.0);
            let (mut y1, mut y2) = (DVector::zeros(6), DVector::zeros(6));
            cold.reset_warm_start();
            assert_eq!(warm.solve(&q, &b, &mut y1), cold.solve(&q, &b, &mut y2));
            assert!((&y1 - &y2).amax() < 1e-10);
        }
    }

    #[test]
    fn givens_is_orthonormal_for_tiny_and_subnormal_pairs() {
        let pairs = [
            (1.2622230692834733e-161, -3.318856657824906e-163),
            (-1.487e-321, -2.1e-322),
            (0.0, 2.5e-323),
            (1.0, 1e-200),
            (3.0, 4.0),
            (-1e300, 1e300),
            (1e-310, 1.0),
        ];
        for (a, b) in pairs {
            let (c, s, h) = givens(a, b).unwrap();
            assert!(
                (c * c + s * s - 1.0).abs() < 4.0 * f64::EPSILON,
                "({a:e}, {b:e})"
            );
            assert!(
                (c * a + s * b - h).abs() <= 4.0 * f64::EPSILON * h,
                "({a:e}, {b:e})"
            );
        }
        assert!(givens(0.0, 0.0).is_none());
        assert!(givens(f64::INFINITY, 1.0).unwrap().0.is_nan());
        assert!(givens(f64::NAN, 1.0).unwrap().0.is_nan());
    }

    /// The exact vectors d = Jᵀn_p met along DC-DC's DS-RMPC sequence when J drifted (see
    /// tests/qp_cross.rs, `long_warm_chains_match_cold_solves`): entries near 1e-161 and
    /// subnormal ones. The rotations must keep J Jᵀ = H⁻¹ and the length of d.
    #[test]
    fn add_constraint_keeps_j_exact_with_tiny_entries_of_d() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let (h, a) = random_qp(&mut rng, 6, 10);
        let mut s = ActiveSetQp::new(&h, &a, Default::default()).unwrap();
        let cases: [(usize, [f64; 6]); 2] = [
            (
                0,
                [
                    -0.5426934911919923,
                    0.0,
                    0.0,
                    -1.487e-321,
                    -2.1e-322,
                    2.5e-323,
                ],
            ),
            (
                1,
                [
                    0.15986200880795207,
                    -0.5426917233072249,
                    0.0,
                    1.2622230692834733e-161,
                    -3.318856657824906e-163,
                    0.0,
                ],
            ),
        ];
        for (iq, d) in cases {
            s.j.copy_from(&s.j0);
            s.r.fill(0.0);
            s.r[(0, 0)] = 1.0;
            s.d.copy_from_slice(&d);
            assert!(s.add_constraint(iq));
            let drift = (&s.j * s.j.transpose() - &s.hinv).amax() / s.hinv.amax();
            assert!(drift < 1e-14, "iq {iq}: J Jᵀ − H⁻¹ = {drift:e}");
            assert!(s.d.as_slice()[iq + 1..].iter().all(|v| *v == 0.0));
            let len0 = d.iter().map(|v| v * v).sum::<f64>().sqrt();
            assert!((s.d.norm() - len0).abs() < 1e-15 * len0);
        }
    }

    #[test]
    fn iteration_cap_reports_failure() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let (h, a) = random_qp(&mut rng, 5, 20);
        let mut s = ActiveSetQp::new(
            &h,
            &a,
            ActiveSetSettings {
                max_iter: Some(1),
                ..Default::default()
            },
        )
        .unwrap();
        let q = DVector::from_element(5, 10.0);
        let b = DVector::from_element(20, -0.1);
        let mut y = DVector::zeros(5);
        assert_eq!(s.solve(&q, &b, &mut y), QpStatus::Failed);
    }
}
