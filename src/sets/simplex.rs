//! A dense simplex method for the small LPs of set computations.
//!
//! Support functions, redundancy removal, the Gilbert–Tan test and Chebyshev balls all solve
//! `min c'x s.t. A x <= b (, A_eq x = b_eq)` with few variables (n ≲ 40), free `x`, and many
//! rows (up to a few thousand). They need exact vertex solutions of such LPs, which an
//! interior-point method only approaches. This solver works on the inequality form directly:
//! a basis is a set of n linearly independent active rows, the vertex is `x = A_B⁻¹ b_B` and
//! the multipliers are `λ = −A_B⁻ᵀ c`; each iteration costs one pass over the rows (O(mn)) and
//! a rank-one update of the explicit inverse `A_B⁻¹` (O(n²)).
//!
//! * **Start.** The artificial box `|x_j| ≤ M` is added as 2n rows; its vertex with
//!   `x_j = −M sign(c_j)` is dual feasible for every `c`, so no phase 1 is needed: the dual
//!   simplex (most violated row enters, Harris ratio test on λ) runs from there. With warm
//!   starts (same rows, new `c`) the previous vertex is primal feasible and the primal simplex
//!   (most negative multiplier leaves, Harris ratio test on the rows) continues from it.
//! * **The box is not part of the answer.** At an optimum where a box row carries a positive
//!   multiplier, the ray `d = A_B⁻¹ 1_box` along which the vertex moves as M grows is tested:
//!   if no real row blocks it, the LP is unbounded; otherwise M grows by 10⁴ (the dual simplex
//!   continues, since a change of b keeps λ). An infeasibility certificate (a Farkas ray) that
//!   uses box rows likewise only makes M grow; one that does not is a proof of infeasibility.
//! * **Scale.** Rows are equilibrated: columns scaled to unit max-norm, then rows to unit
//!   Euclidean norm, so the residuals are distances and the feasibility tolerance is relative
//!   to the data (`1e-10 · max_i |b_i|`); `c` is scaled to unit max-norm.
//! * **Pricing.** The dual simplex enters the most violated row (a distance, rows have unit
//!   norm). The primal simplex uses exact steepest-edge pricing: the basic row whose edge
//!   `d = −β_k` decreases the objective fastest per unit length, `max λ_k² / ‖β_k‖²`; the norms
//!   cost O(n²) per pivot, next to the O(mn) ratio test. Dantzig's rule (most negative λ_k) is
//!   scale-dependent and fails badly on bases with nearly parallel rows, where multipliers of
//!   10³…10⁶ belong to long edges along which the objective hardly changes.
//! * **Degeneracy.** Harris' two-pass ratio test picks the largest pivot among near-ties,
//!   relaxing the bounds by half the feasibility tolerance (so that a row it lets go slightly
//!   past its bound is still feasible after roundoff); after a run of iterations without
//!   progress the method switches to Bland's rule (smallest index; in the primal simplex only
//!   for the leaving row, the entering one stays the largest Harris pivot), and back as soon
//!   as the objective moves again. Rows that a pivot leaves violated by roundoff (or
//!   multipliers left negative) get their bound (or cost) shifted, EXPAND-style, and the shifts
//!   are removed at the end. The inverse is refactorized every `REFACTOR_EVERY` pivots and before
//!   the final check, which recomputes the vertex and multipliers from a fresh factorization
//!   and tests primal and dual feasibility again.

use nalgebra::DMatrix;

/// Relative primal feasibility tolerance: a row counts as satisfied when its residual, as a
/// distance (rows have unit norm), is at most this times the problem's scale `max |b_i|`.
const PRIMAL_TOL: f64 = 1e-11;
/// Dual feasibility tolerance on multipliers (c has unit max-norm, rows unit norm).
const DUAL_TOL: f64 = 1e-11;
/// Relative size of the objective perturbation of the dual simplex (c has unit max-norm).
const PERTURBATION: f64 = 1e-7;
/// Smallest pivot accepted in a ratio test relative to the largest eligible one.
const RELATIVE_PIVOT_TOL: f64 = 1e-7;
/// Smallest pivot element accepted in a ratio test.
const PIVOT_TOL: f64 = 1e-9;
/// Fraction of the feasibility tolerances by which Harris' ratio tests relax the bounds. It
/// must be below 1: a row (or multiplier) the test lets go up to the full tolerance past its
/// bound is pushed beyond it by the roundoff of the pivot, and each such row then needs a
/// bound shift.
const HARRIS_FRACTION: f64 = 0.5;
/// Steps of iterative refinement of the vertex and the multipliers after each pivot.
const REFINE_STEPS: usize = 1;
/// The explicit inverse is rebuilt from scratch after this many rank-one updates.
const REFACTOR_EVERY: usize = 40;
/// Iterations without a change of the objective before Bland's rule takes over.
const STALL_LIMIT: usize = 50;
/// First half-width of the artificial box, relative to the problem's scale.
const BOX_START: f64 = 1e3;
/// Growth factor of the box.
const BOX_GROWTH: f64 = 1e4;
/// Largest half-width of the box, relative to the problem's scale: an LP whose optimum only
/// exists beyond it is reported as unbounded (with a confirmed ray) or infeasible.
const BOX_CAP: f64 = 1e15;

/// What the simplex method found, in the caller's (unscaled) variables.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum SimplexOutcome {
    /// An optimal vertex.
    Optimal(Vec<f64>),
    /// No point satisfies the rows.
    Infeasible,
    /// The objective is unbounded below.
    Unbounded,
}

/// Why the simplex method gave up (the caller falls back to another solver).
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum SimplexFailure {
    /// The iteration cap was reached.
    IterationLimit(usize),
    /// The basis matrix became numerically singular and could not be repaired.
    SingularBasis,
    /// The final check failed repeatedly (residual, multiplier).
    Unverified(f64, f64),
    /// Neither repairs nor cold restarts restored a primal or dual feasible state.
    NoProgress,
}

/// The kind of a pivot.
#[derive(Clone, Copy, PartialEq, Eq)]
enum Step {
    None,
    Primal,
    Dual,
}

/// Repairs of a state that is neither primal nor dual feasible (bound or cost shifts) per
/// call before the method falls back to a cold restart: at least this many, and one per
/// `REPAIRS_PER_ROWS` rows more. On bases with nearly parallel rows (cond(A_B) of 10⁶…10⁸,
/// the Gilbert–Tan LPs) roundoff leaves a row violated after many primal pivots, so the
/// number of shifts needed grows with the length of the walk, i.e. with the number of rows.
const MAX_REPAIRS: usize = 50;
const REPAIRS_PER_ROWS: usize = 4;
/// Cold restarts per call (after the repairs ran out) before the method gives up. Each uses a
/// ten times larger objective perturbation, so that it does not retrace the previous path.
const MAX_RESTARTS: usize = 3;

/// Row `i` of the extended row set: a data row, or a box row `±e_j ≤ M`.
#[derive(Clone, Copy)]
enum Row {
    Data(usize),
    Box { var: usize, sign: f64 },
}

/// A prepared LP over fixed rows; `minimize` may be called for several objectives and warm
/// starts from the previous optimal basis.
pub(crate) struct DenseSimplex {
    n: usize,
    m: usize,
    /// m × n, row-major, equilibrated data rows.
    rows: Vec<f64>,
    rhs: Vec<f64>,
    is_eq: Vec<bool>,
    /// x_original = col_scale ∘ x_internal.
    col_scale: Vec<f64>,
    scale: f64,
    /// The part of the primal tolerance that grows with the vertex's magnitude (the rounding
    /// of `a'x` grows with |x|, e.g. when the box has grown); see [`Self::row_tol`].
    tol_x: f64,
    big_m: f64,
    // Basis state.
    basis: Vec<usize>,
    in_basis: Vec<bool>,
    /// A_B⁻¹, column-major: column k (contiguous) is β_k, the k-th column of the inverse.
    binv: Vec<f64>,
    x: Vec<f64>,
    lam: Vec<f64>,
    /// The objective being minimized now (perturbed during the dual simplex).
    c: Vec<f64>,
    /// The caller's objective, scaled.
    c_true: Vec<f64>,
    perturbed: bool,
    /// Bound shifts of the rows (extended row set): `rhs_of(i)` includes them. A primal step
    /// whose ratio test skips a row with a tiny `a_i'd` may leave that row violated by
    /// roundoff; the row's bound is then shifted to its activity (Gill et al.'s EXPAND / Harris
    /// bound shifting) and the shifts are removed, followed by dual simplex steps, at the end.
    shift: Vec<f64>,
    shifted: bool,
    work_w: Vec<f64>,
    work_d: Vec<f64>,
    /// Residuals of the iterative refinement (primal per basic position, dual per variable).
    work_rb: Vec<f64>,
    work_rc: Vec<f64>,
    /// Whether the basis is a vertex of the current rows (usable for a warm start).
    warm: bool,
    /// Pivots done in the last call (diagnostics).
    pub(crate) pivots: usize,
}

impl DenseSimplex {
    /// Prepares `A x ≤ b` (rows of `a_ineq`) and `A_eq x = b_eq`. Rows must be nonzero and all
    /// data finite (the caller checks).
    pub(crate) fn new(
        a_ineq: &DMatrix<f64>,
        b_ineq: &[f64],
        a_eq: &DMatrix<f64>,
        b_eq: &[f64],
    ) -> Self {
        let n = a_ineq.ncols();
        let m = a_ineq.nrows() + a_eq.nrows();
        let mut rows = vec![0.0; m * n];
        let mut rhs = Vec::with_capacity(m);
        let mut is_eq = Vec::with_capacity(m);
        for (r, (row, &bi)) in a_eq
            .row_iter()
            .zip(b_eq)
            .chain(a_ineq.row_iter().zip(b_ineq))
            .enumerate()
        {
            for j in 0..n {
                rows[r * n + j] = row[j];
            }
            rhs.push(bi);
            is_eq.push(r < a_eq.nrows());
        }
        // Equilibrate: columns to unit max-norm (x = S y), then rows to unit 2-norm.
        let mut col_scale = vec![1.0; n];
        for (j, s) in col_scale.iter_mut().enumerate() {
            let mx = (0..m).map(|r| rows[r * n + j].abs()).fold(0.0, f64::max);
            if mx > 0.0 && mx.is_finite() {
                *s = 1.0 / mx;
            }
        }
        for r in 0..m {
            let row = &mut rows[r * n..(r + 1) * n];
            for (v, s) in row.iter_mut().zip(&col_scale) {
                *v *= s;
            }
            let norm = row.iter().map(|v| v * v).sum::<f64>().sqrt();
            for v in row.iter_mut() {
                *v /= norm;
            }
            rhs[r] /= norm;
        }
        // The scale is the median offset: robust against rows that are nearly zero but not
        // exactly (e.g. `G K Φ^t` for large t), whose normalized offsets are huge and
        // never bind. The box starts at BOX_START times it and grows where it must.
        let mut offsets: Vec<f64> = rhs.iter().map(|v| v.abs()).filter(|v| *v > 0.0).collect();
        offsets.sort_by(f64::total_cmp);
        let scale = offsets.get(offsets.len() / 2).copied().unwrap_or(1.0);
        Self {
            n,
            m,
            rows,
            rhs,
            is_eq,
            col_scale,
            scale,
            tol_x: 0.0,
            big_m: BOX_START * scale,
            basis: vec![0; n],
            in_basis: vec![false; m + 2 * n],
            binv: vec![0.0; n * n],
            x: vec![0.0; n],
            lam: vec![0.0; n],
            c: vec![0.0; n],
            c_true: vec![0.0; n],
            perturbed: false,
            shift: vec![0.0; m + 2 * n],
            shifted: false,
            work_w: vec![0.0; n],
            work_d: vec![0.0; n],
            work_rb: vec![0.0; n],
            work_rc: vec![0.0; n],
            warm: false,
            pivots: 0,
        }
    }

    /// Appends inequality rows `a x ≤ b` (nonzero, finite; the caller checks), keeping the
    /// basis: the new rows are nonbasic, so the last optimal basis stays dual feasible for the
    /// last objective and the next solve of it starts warm (dual simplex steps on the rows the
    /// vertex violates). Rows are scaled with the existing column scaling.
    pub(crate) fn add_rows(&mut self, a: &DMatrix<f64>, b: &[f64]) {
        let (old_m, k) = (self.m, a.nrows());
        if k == 0 {
            return;
        }
        for (row, &bi) in a.row_iter().zip(b) {
            let start = self.rows.len();
            self.rows
                .extend(row.iter().zip(&self.col_scale).map(|(v, s)| v * s));
            let norm = self.rows[start..].iter().map(|v| v * v).sum::<f64>().sqrt();
            for v in &mut self.rows[start..] {
                *v /= norm;
            }
            self.rhs.push(bi / norm);
            self.is_eq.push(false);
        }
        self.m = old_m + k;
        // Box rows are indexed after the data rows: move their state up by k.
        for i in &mut self.basis {
            if *i >= old_m {
                *i += k;
            }
        }
        self.in_basis
            .splice(old_m..old_m, std::iter::repeat_n(false, k));
        self.shift.splice(old_m..old_m, std::iter::repeat_n(0.0, k));
    }

    fn row(&self, i: usize) -> Row {
        if i < self.m {
            Row::Data(i)
        } else {
            let k = i - self.m;
            Row::Box {
                var: k / 2,
                sign: if k.is_multiple_of(2) { 1.0 } else { -1.0 },
            }
        }
    }

    fn dot_row(&self, i: usize, v: &[f64]) -> f64 {
        match self.row(i) {
            Row::Data(r) => self.rows[r * self.n..(r + 1) * self.n]
                .iter()
                .zip(v)
                .map(|(a, b)| a * b)
                .sum(),
            Row::Box { var, sign } => sign * v[var],
        }
    }

    fn rhs_of(&self, i: usize) -> f64 {
        let base = if i < self.m { self.rhs[i] } else { self.big_m };
        base + self.shift[i]
    }

    /// Feasibility tolerance of row i (a distance: rows have unit norm): relative to the
    /// problem's scale, to the row's own offset and to the vertex's magnitude.
    fn row_tol(&self, i: usize) -> f64 {
        PRIMAL_TOL * (self.scale + self.rhs_of(i).abs()) + self.tol_x
    }

    fn is_box(&self, i: usize) -> bool {
        i >= self.m
    }

    fn is_equality(&self, i: usize) -> bool {
        i < self.m && self.is_eq[i]
    }

    /// Minimizes `c'x`. Returns the outcome in original variables.
    pub(crate) fn minimize(&mut self, c: &[f64]) -> Result<SimplexOutcome, SimplexFailure> {
        self.pivots = 0;
        // Internal objective: c_y = S c, scaled to unit max-norm.
        let mut cmax = 0.0_f64;
        for ((cj, &given), &s) in self.c.iter_mut().zip(c).zip(&self.col_scale) {
            *cj = given * s;
            cmax = cmax.max(cj.abs());
        }
        if cmax > 0.0 {
            for v in &mut self.c {
                *v /= cmax;
            }
        }
        self.c_true.copy_from_slice(&self.c);
        self.perturbed = false;
        self.clear_shifts();
        let was_warm = self.warm;
        if !was_warm {
            self.cold_start(1.0)?;
        }
        match self.iterate() {
            Err(_) if was_warm => {
                // A warm start that went wrong is retried cold once.
                self.cold_start(1.0)?;
                self.iterate()
            }
            other => other,
        }
    }

    /// The dual simplex from the box vertex is dual degenerate wherever multipliers vanish
    /// (every `c_j = 0` gives a box row with λ = 0, and nearly parallel rows give ties), and
    /// degenerate pivots can stall it for very long. The objective is therefore perturbed
    /// by deterministic amounts of relative size 1e-7 ... 2e-7 while the dual simplex runs
    /// (Wolfe's / Harris's cost shifting, as in production dual simplex codes); at the
    /// perturbed optimum the true objective is restored and primal simplex steps finish.
    /// `growth` scales the perturbation (1 except on cold restarts).
    fn perturb_objective(&mut self, growth: f64) {
        for j in 0..self.n {
            // A fixed low-discrepancy sequence: reproducible, distinct per coordinate.
            let frac = ((j as f64 + 1.0) * 0.618_033_988_749_894_9).fract();
            let delta = growth * PERTURBATION * (1.0 + frac);
            self.c[j] = self.c_true[j] + if self.c_true[j] < 0.0 { -delta } else { delta };
        }
        self.perturbed = true;
    }

    fn cold_start(&mut self, growth: f64) -> Result<(), SimplexFailure> {
        let n = self.n;
        self.perturb_objective(growth);
        self.clear_shifts();
        self.in_basis.iter_mut().for_each(|v| *v = false);
        self.binv.iter_mut().for_each(|v| *v = 0.0);
        for j in 0..n {
            // Minimizing: x_j at −M where c_j > 0 (row −e_j active), at +M otherwise.
            let (i, sign) = if self.c[j] > 0.0 {
                (self.m + 2 * j + 1, -1.0)
            } else {
                (self.m + 2 * j, 1.0)
            };
            self.basis[j] = i;
            self.in_basis[i] = true;
            self.binv[j * n + j] = sign;
        }
        self.update_primal_dual();
        // Equalities enter first, each by a dual step that keeps λ ≥ 0 on the inequalities.
        for r in 0..self.m {
            if self.is_eq[r] && !self.in_basis[r] {
                self.enter_equality(r)?;
            }
        }
        self.warm = true;
        Ok(())
    }

    /// Brings equality row r into the basis (it never leaves again).
    fn enter_equality(&mut self, r: usize) -> Result<(), SimplexFailure> {
        let n = self.n;
        let resid = self.dot_row(r, &self.x) - self.rhs[r];
        self.compute_w(r);
        // Orientation: as a violated `≤` row if possible; the other one otherwise.
        let preferred = if resid >= 0.0 { 1.0 } else { -1.0 };
        for orient in [preferred, -preferred] {
            if let Some(k) = self.ratio_dual(orient, false) {
                if orient < 0.0 {
                    let row = &mut self.rows[r * n..(r + 1) * n];
                    row.iter_mut().for_each(|v| *v = -*v);
                    self.rhs[r] = -self.rhs[r];
                    self.work_w.iter_mut().for_each(|v| *v = -*v);
                }
                self.pivot(k, r)?;
                return Ok(());
            }
        }
        // a_r lies in the span of the equalities already in the basis: dependent. Consistent
        // ones are kept out of the basis (they hold whenever the others do); the final check
        // decides inconsistent ones as infeasible.
        Ok(())
    }

    /// w = A_B⁻ᵀ a_i, i.e. w_k = β_k · a_i.
    fn compute_w(&mut self, i: usize) {
        let n = self.n;
        for k in 0..n {
            let beta = &self.binv[k * n..(k + 1) * n];
            self.work_w[k] = match self.row(i) {
                Row::Data(r) => beta
                    .iter()
                    .zip(&self.rows[r * n..(r + 1) * n])
                    .map(|(a, b)| a * b)
                    .sum(),
                Row::Box { var, sign } => sign * beta[var],
            };
        }
    }

    /// Harris ratio test of the dual simplex on `orient · w`: the basic position that leaves
    /// when a row enters, or `None` if no inequality multiplier limits the step.
    fn ratio_dual(&self, orient: f64, bland: bool) -> Option<usize> {
        let n = self.n;
        // Pivots small relative to the largest candidate make the basis ill-conditioned.
        let wmax = (0..n)
            .filter(|&k| !self.is_equality(self.basis[k]))
            .map(|k| orient * self.work_w[k])
            .fold(0.0_f64, f64::max);
        let piv_tol = PIVOT_TOL.max(RELATIVE_PIVOT_TOL * wmax);
        let mut theta_max = f64::INFINITY;
        for k in 0..n {
            let wk = orient * self.work_w[k];
            if wk > piv_tol && !self.is_equality(self.basis[k]) {
                let lk = self.lam[k].max(0.0);
                let bound = if bland {
                    lk / wk
                } else {
                    (lk + HARRIS_FRACTION * DUAL_TOL) / wk
                };
                theta_max = theta_max.min(bound);
            }
        }
        if !theta_max.is_finite() {
            return None;
        }
        let mut best: Option<(usize, f64)> = None;
        for k in 0..n {
            let wk = orient * self.work_w[k];
            if wk > piv_tol && !self.is_equality(self.basis[k]) {
                let ratio = self.lam[k].max(0.0) / wk;
                if ratio <= theta_max {
                    let better = match best {
                        None => true,
                        Some((kb, wb)) => {
                            if bland {
                                self.basis[k] < self.basis[kb]
                            } else {
                                wk > wb
                            }
                        }
                    };
                    if better {
                        best = Some((k, wk));
                    }
                }
            }
        }
        best.map(|(k, _)| k)
    }

    /// Replaces basic position k by row i; `work_w` must hold A_B⁻ᵀ a_i.
    fn pivot(&mut self, k: usize, i: usize) -> Result<(), SimplexFailure> {
        let n = self.n;
        let wk = self.work_w[k];
        if wk.abs() < PIVOT_TOL * 1e-3 {
            return Err(SimplexFailure::SingularBasis);
        }
        for v in &mut self.binv[k * n..(k + 1) * n] {
            *v /= wk;
        }
        for j in 0..n {
            if j != k {
                let wj = self.work_w[j];
                if wj != 0.0 {
                    for t in 0..n {
                        self.binv[j * n + t] -= wj * self.binv[k * n + t];
                    }
                }
            }
        }
        let old = self.basis[k];
        self.in_basis[old] = false;
        self.in_basis[i] = true;
        self.basis[k] = i;
        self.pivots += 1;
        if self.pivots.is_multiple_of(REFACTOR_EVERY) {
            self.refactor()?;
        }
        self.update_primal_dual();
        Ok(())
    }

    /// Rebuilds A_B⁻¹ from the basis rows.
    fn refactor(&mut self) -> Result<(), SimplexFailure> {
        let n = self.n;
        let mut ab = DMatrix::<f64>::zeros(n, n);
        for k in 0..n {
            match self.row(self.basis[k]) {
                Row::Data(r) => {
                    for j in 0..n {
                        ab[(k, j)] = self.rows[r * n + j];
                    }
                }
                Row::Box { var, sign } => ab[(k, var)] = sign,
            }
        }
        let inv = ab.try_inverse().ok_or(SimplexFailure::SingularBasis)?;
        if !inv.iter().all(|v| v.is_finite()) {
            return Err(SimplexFailure::SingularBasis);
        }
        // binv column k = column k of A_B⁻¹.
        for k in 0..n {
            for j in 0..n {
                self.binv[k * n + j] = inv[(j, k)];
            }
        }
        Ok(())
    }

    /// x = A_B⁻¹ b_B, λ = −A_B⁻ᵀ c.
    fn update_primal_dual(&mut self) {
        let n = self.n;
        self.x.iter_mut().for_each(|v| *v = 0.0);
        for k in 0..n {
            let bk = self.rhs_of(self.basis[k]);
            let beta = &self.binv[k * n..(k + 1) * n];
            let mut lk = 0.0;
            for ((xj, &bj), &cj) in self.x.iter_mut().zip(beta).zip(&self.c) {
                *xj += bj * bk;
                lk -= bj * cj;
            }
            self.lam[k] = lk;
        }
        // One step of iterative refinement each: x and λ from the explicit inverse alone have
        // residuals `A_B x − b_B` of order cond(A_B)·ε, and a nonbasic row nearly parallel to a
        // basic one (successive blocks of the Gilbert–Tan LPs differ by O(ρ^t)) inherits them
        // as an apparent violation. Refinement makes the basic residuals O(ε), so the
        // residuals of the nonbasic rows are determined by the data.
        for _ in 0..REFINE_STEPS {
            self.refine_primal_dual();
        }
        let xmax = self.x.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        self.tol_x = 1e-13 * xmax;
    }

    /// `x += A_B⁻¹ (b_B − A_B x)` and `λ += A_B⁻ᵀ (−c − A_Bᵀ λ)`.
    fn refine_primal_dual(&mut self) {
        let n = self.n;
        let mut rc = std::mem::take(&mut self.work_rc);
        for (j, v) in rc.iter_mut().enumerate() {
            *v = -self.c[j];
        }
        let mut rb = std::mem::take(&mut self.work_rb);
        for (k, rbk) in rb.iter_mut().enumerate() {
            let i = self.basis[k];
            *rbk = self.rhs_of(i) - self.dot_row(i, &self.x);
            let lk = self.lam[k];
            match self.row(i) {
                Row::Data(r) => {
                    for (v, a) in rc.iter_mut().zip(&self.rows[r * n..(r + 1) * n]) {
                        *v -= lk * a;
                    }
                }
                Row::Box { var, sign } => rc[var] -= lk * sign,
            }
        }
        for (k, &rbk) in rb.iter().enumerate() {
            let beta = &self.binv[k * n..(k + 1) * n];
            let mut dl = 0.0;
            for ((xj, &bj), &rj) in self.x.iter_mut().zip(beta).zip(rc.iter()) {
                *xj += bj * rbk;
                dl += bj * rj;
            }
            self.lam[k] += dl;
        }
        self.work_rc = rc;
        self.work_rb = rb;
    }

    /// The most violated nonbasic row (or, in Bland mode, the violated one of smallest index).
    fn most_violated(&self, bland: bool) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        for i in 0..self.m + 2 * self.n {
            if self.in_basis[i] {
                continue;
            }
            let mut r = self.dot_row(i, &self.x) - self.rhs_of(i);
            if self.is_equality(i) {
                r = r.abs();
            }
            if r > self.row_tol(i) {
                if bland {
                    return Some(i);
                }
                if best.is_none_or(|(_, rb)| r > rb) {
                    best = Some((i, r));
                }
            }
        }
        best.map(|(i, _)| i)
    }

    /// The basic inequality with a negative multiplier that leaves in a primal step: by
    /// steepest edge, the largest `λ_k² / ‖β_k‖²` (the objective's rate of decrease per unit
    /// step along the edge `d = −β_k`); in Bland mode the smallest row index.
    fn most_negative_multiplier(&self, bland: bool) -> Option<usize> {
        let n = self.n;
        let mut best: Option<(usize, f64)> = None;
        for k in 0..n {
            let lk = self.lam[k];
            if self.is_equality(self.basis[k]) || lk >= -DUAL_TOL {
                continue;
            }
            let score = if bland {
                -(self.basis[k] as f64)
            } else {
                let norm2: f64 = self.binv[k * n..(k + 1) * n].iter().map(|v| v * v).sum();
                lk * lk / norm2.max(f64::MIN_POSITIVE)
            };
            if best.is_none_or(|(_, sb)| score > sb) {
                best = Some((k, score));
            }
        }
        best.map(|(k, _)| k)
    }

    fn clear_shifts(&mut self) {
        if self.shifted {
            self.shift.iter_mut().for_each(|v| *v = 0.0);
            self.shifted = false;
        }
    }

    /// Shifts the bound of every violated nonbasic row to its activity (primal feasibility
    /// restored without moving the vertex).
    fn shift_violated_bounds(&mut self) {
        for i in 0..self.m + 2 * self.n {
            if self.in_basis[i] {
                continue;
            }
            let r = self.dot_row(i, &self.x) - self.rhs_of(i);
            let bad = if self.is_equality(i) {
                r.abs() > self.row_tol(i)
            } else {
                r > self.row_tol(i)
            };
            if bad {
                self.shift[i] += r;
                self.shifted = true;
            }
        }
    }

    /// Shifts the objective so that every negative multiplier of a basic inequality becomes
    /// zero (`c += λ_k a_{B_k}` sets λ_k to 0 and leaves the others): dual feasibility restored
    /// without moving the basis. The true objective is restored at the shifted optimum.
    fn shift_negative_costs(&mut self) {
        let n = self.n;
        for k in 0..n {
            let lk = self.lam[k];
            if self.is_equality(self.basis[k]) || lk >= -DUAL_TOL {
                continue;
            }
            match self.row(self.basis[k]) {
                Row::Data(r) => {
                    for j in 0..n {
                        self.c[j] += lk * self.rows[r * n + j];
                    }
                }
                Row::Box { var, sign } => self.c[var] += lk * sign,
            }
        }
        self.perturbed = true;
        self.update_primal_dual();
    }

    fn objective(&self) -> f64 {
        self.c.iter().zip(&self.x).map(|(a, b)| a * b).sum()
    }

    fn iterate(&mut self) -> Result<SimplexOutcome, SimplexFailure> {
        let n = self.n;
        let cap = 50 * (self.m + 2 * n) + 1000;
        let mut bland = false;
        let mut stall = 0usize;
        let mut last_obj = f64::NAN;
        let mut checks = 0usize;
        // The kind of the last pivot (to repair a state that is neither primal nor dual
        // feasible), the number of such repairs and of cold restarts.
        let mut last_step = Step::None;
        let mut repairs = 0usize;
        let max_repairs = MAX_REPAIRS + (self.m + 2 * n) / REPAIRS_PER_ROWS;
        let mut restarts = 0usize;
        self.update_primal_dual();
        for _ in 0..cap {
            let obj = self.objective();
            if (obj - last_obj).abs() <= 1e-14 * (1.0 + obj.abs()) {
                stall += 1;
                if stall > STALL_LIMIT {
                    bland = true;
                }
            } else {
                // Bland's rule is only needed within a run of degenerate pivots (a cycle never
                // changes the objective); it is far too slow to keep (thousands of pivots for
                // the dual simplex on a few hundred rows).
                stall = 0;
                bland = false;
            }
            last_obj = obj;

            let dual_bad = self.most_negative_multiplier(bland);
            let violated = self.most_violated(bland);
            match (violated, dual_bad) {
                (Some(i), None) => {
                    // Dual simplex step: row i enters.
                    self.compute_w(i);
                    let orient =
                        if self.is_equality(i) && self.dot_row(i, &self.x) - self.rhs_of(i) < 0.0 {
                            -1.0
                        } else {
                            1.0
                        };
                    match self.ratio_dual(orient, bland) {
                        Some(k) => {
                            if orient < 0.0 {
                                let row = &mut self.rows[i * n..(i + 1) * n];
                                row.iter_mut().for_each(|v| *v = -*v);
                                self.rhs[i] = -self.rhs[i];
                                self.shift[i] = -self.shift[i];
                                self.work_w.iter_mut().for_each(|v| *v = -*v);
                            }
                            self.pivot(k, i)?;
                            last_step = Step::Dual;
                        }
                        None if self.shifted => {
                            // The shifted bounds may be what is infeasible: remove them.
                            self.clear_shifts();
                            self.update_primal_dual();
                            last_step = Step::None;
                        }
                        None => {
                            // Farkas ray y = (1 at i, −orient·w on the basis). If it uses a box
                            // row the infeasibility may be the box's: let the box grow.
                            let uses_box = (0..n).any(|k| {
                                self.is_box(self.basis[k]) && orient * self.work_w[k] < -PIVOT_TOL
                            });
                            if uses_box && self.big_m < BOX_CAP * self.scale {
                                self.big_m *= BOX_GROWTH;
                                self.update_primal_dual();
                                continue;
                            }
                            self.warm = false;
                            return Ok(SimplexOutcome::Infeasible);
                        }
                    }
                }
                (None, Some(k)) => {
                    // Primal simplex step: basic row k leaves along d = −β_k.
                    for j in 0..n {
                        self.work_d[j] = -self.binv[k * n + j];
                    }
                    match self.ratio_primal() {
                        Some(i) => {
                            self.compute_w(i);
                            self.pivot(k, i)?;
                            last_step = Step::Primal;
                        }
                        None => {
                            // Only possible if d vanished numerically: rebuild and retry.
                            self.refactor()?;
                            self.update_primal_dual();
                            bland = true;
                        }
                    }
                }
                (Some(_), Some(_)) if repairs < max_repairs && last_step != Step::None => {
                    // Neither primal nor dual feasible after a pivot: the pivot's ratio test
                    // left a row violated (a primal step) or a multiplier negative (a dual
                    // step) by roundoff. Restarting would retrace the same path; shifting the
                    // offending bounds or costs keeps the basis and the current phase.
                    // `last_step` stays: a cost shift recomputes λ, whose roundoff can leave
                    // the multiplier slightly negative again, and then it is repeated.
                    repairs += 1;
                    if last_step == Step::Primal {
                        self.shift_violated_bounds();
                    } else {
                        self.shift_negative_costs();
                    }
                }
                (Some(_), Some(_)) if restarts < MAX_RESTARTS => {
                    // Neither primal nor dual feasible and no repair left: restart from the
                    // dual-feasible box vertex, with a larger perturbation (another path).
                    // Not with Bland's rule: from the box it takes tens of thousands of pivots.
                    restarts += 1;
                    repairs = 0;
                    self.cold_start(10f64.powi(restarts as i32))?;
                    bland = false;
                    stall = 0;
                    last_step = Step::None;
                }
                (Some(_), Some(_)) => {
                    self.warm = false;
                    return Err(SimplexFailure::NoProgress);
                }
                (None, None) if self.perturbed => {
                    // Optimal for the perturbed objective: restore the true one.
                    self.c.copy_from_slice(&self.c_true);
                    self.perturbed = false;
                    self.update_primal_dual();
                    stall = 0;
                    bland = false;
                }
                (None, None) if self.shifted => {
                    // Optimal for the shifted bounds: remove the shifts; λ stays dual
                    // feasible and dual simplex steps restore primal feasibility.
                    self.clear_shifts();
                    self.update_primal_dual();
                    stall = 0;
                    bland = false;
                    last_step = Step::None;
                }
                (None, None) => {
                    // Optimal for the boxed problem. Box rows with a positive multiplier mean
                    // the optimum moves with M: unbounded if nothing real blocks that ray.
                    let box_active =
                        (0..n).any(|k| self.is_box(self.basis[k]) && self.lam[k] > DUAL_TOL);
                    // A box multiplier only means unboundedness if moving the box improves the
                    // objective: on a bounded objective with an unbounded optimal face (a cap
                    // row parallel to c) roundoff can leave box multipliers just above the
                    // tolerance on a ray along which c does not change.
                    let box_active = box_active && self.box_ray_improves();
                    if box_active {
                        if self.ray_is_free() {
                            return Ok(SimplexOutcome::Unbounded);
                        }
                        if self.big_m < BOX_CAP * self.scale {
                            self.big_m *= BOX_GROWTH;
                            self.update_primal_dual();
                            continue;
                        }
                        return Ok(SimplexOutcome::Unbounded);
                    }
                    // Final check from a fresh factorization.
                    self.refactor()?;
                    self.update_primal_dual();
                    if self.most_violated(false).is_none()
                        && self.most_negative_multiplier(false).is_none()
                    {
                        if self.inconsistent_equality() {
                            self.warm = false;
                            return Ok(SimplexOutcome::Infeasible);
                        }
                        let x = self
                            .x
                            .iter()
                            .zip(&self.col_scale)
                            .map(|(v, s)| v * s)
                            .collect();
                        return Ok(SimplexOutcome::Optimal(x));
                    }
                    checks += 1;
                    if checks > 5 {
                        let worst = self.worst_residual();
                        let lam = self.lam.iter().fold(0.0_f64, |a, &v| a.min(v));
                        self.warm = false;
                        return Err(SimplexFailure::Unverified(worst, lam));
                    }
                }
            }
        }
        self.warm = false;
        Err(SimplexFailure::IterationLimit(cap))
    }

    /// Harris ratio test of the primal simplex along `work_d` over the nonbasic rows: the
    /// largest pivot among the rows that block within the relaxed bounds. Also in Bland mode
    /// (which then only chooses the leaving row): the exact ratio test with the smallest index
    /// among ties takes whatever tiny pivot comes first, and at a degenerate vertex of nearly
    /// parallel rows a few such pivots made the basis singular to working precision (‖A_B⁻¹‖
    /// from 10⁷ to 10¹² in eight pivots of a captured LP), after which roundoff violations of
    /// order one had to be shifted away and the method ran into restarts.
    fn ratio_primal(&self) -> Option<usize> {
        let mut theta_max = f64::INFINITY;
        let total = self.m + 2 * self.n;
        for i in 0..total {
            if self.in_basis[i] || self.is_equality(i) {
                continue;
            }
            let ad = self.dot_row(i, &self.work_d);
            if ad > PIVOT_TOL {
                let slack = (self.rhs_of(i) - self.dot_row(i, &self.x)).max(0.0);
                let bound = (slack + HARRIS_FRACTION * self.row_tol(i)) / ad;
                theta_max = theta_max.min(bound);
            }
        }
        if !theta_max.is_finite() {
            return None;
        }
        let mut best: Option<(usize, f64)> = None;
        for i in 0..total {
            if self.in_basis[i] || self.is_equality(i) {
                continue;
            }
            let ad = self.dot_row(i, &self.work_d);
            if ad > PIVOT_TOL {
                let slack = (self.rhs_of(i) - self.dot_row(i, &self.x)).max(0.0);
                if slack / ad <= theta_max && best.is_none_or(|(_, ab)| ad > ab) {
                    best = Some((i, ad));
                }
            }
        }
        best.map(|(i, _)| i)
    }

    /// The ray `d = A_B⁻¹ 1_box` on which the vertex moves when the box grows, into
    /// `work_d`; its max-norm.
    fn box_ray(&mut self) -> f64 {
        let n = self.n;
        self.work_d.iter_mut().for_each(|v| *v = 0.0);
        for k in 0..n {
            if self.is_box(self.basis[k]) {
                for j in 0..n {
                    self.work_d[j] += self.binv[k * n + j];
                }
            }
        }
        self.work_d.iter().fold(0.0_f64, |a, v| a.max(v.abs()))
    }

    /// Whether the objective decreases along [`Self::box_ray`] by more than roundoff.
    fn box_ray_improves(&mut self) -> bool {
        let norm = self.box_ray();
        let cmax = self.c.iter().fold(0.0_f64, |a, v| a.max(v.abs()));
        let cd: f64 = self.c.iter().zip(&self.work_d).map(|(c, d)| c * d).sum();
        cd < -1e-9 * cmax * norm
    }

    /// Whether [`Self::box_ray`] is blocked by no data row.
    fn ray_is_free(&mut self) -> bool {
        let norm = self.box_ray();
        if norm == 0.0 {
            return false;
        }
        (0..self.m).all(|r| {
            let ad = self.dot_row(r, &self.work_d);
            if self.is_eq[r] {
                ad.abs() <= 1e-9 * norm
            } else {
                ad <= 1e-9 * norm
            }
        })
    }

    /// Whether an equality row left out of the basis (dependent) is violated by the vertex.
    fn inconsistent_equality(&self) -> bool {
        (0..self.m).any(|r| {
            self.is_eq[r]
                && !self.in_basis[r]
                && (self.dot_row(r, &self.x) - self.rhs[r]).abs() > self.row_tol(r)
        })
    }

    fn worst_residual(&self) -> f64 {
        (0..self.m)
            .map(|r| self.dot_row(r, &self.x) - self.rhs[r])
            .fold(0.0, f64::max)
    }
}
