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
//! Warm start: among the violated constraints, those active at the previous solution are
//! added first (any violated constraint is a valid choice for the dual method, so this only
//! changes the path, not the result).

use nalgebra::{DMatrix, DVector};

use super::{QpError, QpSolver, QpStatus};

/// Settings of the active-set solver.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveSetSettings {
    /// Iteration cap (additions plus removals); reaching it returns [`QpStatus::Failed`], and
    /// the controllers then re-solve with Clarabel. Default 50·(n + m).
    pub max_iter: Option<usize>,
    /// A constraint counts as satisfied when `A_i y − b_i ≤ feas_tol (1 + |b_i|)`. Default 1e-10.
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

/// The Goldfarb–Idnani solver with its workspace.
#[derive(Debug, Clone)]
pub struct ActiveSetQp {
    n: usize,
    m: usize,
    /// −A, row-major (m × n): constraint i is n_iᵀy + b_i ≥ 0.
    nrm: Vec<f64>,
    /// J₀ = L⁻ᵀ (n × n).
    j0: DMatrix<f64>,
    /// H⁻¹ (n × n), for the unconstrained start.
    hinv: DMatrix<f64>,
    settings: ActiveSetSettings,
    max_iter: usize,
    // workspace
    j: DMatrix<f64>,
    r: DMatrix<f64>,
    d: Vec<f64>,
    z: Vec<f64>,
    rr: Vec<f64>,
    u: Vec<f64>,
    active: Vec<usize>,
    is_active: Vec<bool>,
    was_active: Vec<bool>,
    s: Vec<f64>,
    x: Vec<f64>,
    np: Vec<f64>,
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
        for i in 0..m {
            for k in 0..n {
                nrm[i * n + k] = -a[(i, k)];
            }
        }
        let max_iter = settings.max_iter.unwrap_or(50 * (n + m));
        Ok(Self {
            n,
            m,
            nrm,
            j0: lt_inv,
            hinv,
            settings,
            max_iter,
            j: DMatrix::zeros(n, n),
            r: DMatrix::zeros(n, n),
            d: vec![0.0; n],
            z: vec![0.0; n],
            rr: vec![0.0; n],
            u: vec![0.0; n + 1],
            active: vec![0; n + 1],
            is_active: vec![false; m],
            was_active: vec![false; m],
            s: vec![0.0; m],
            x: vec![0.0; n],
            np: vec![0.0; n],
            iterations: 0,
        })
    }

    /// Iterations of the last solve.
    pub fn iterations(&self) -> usize {
        self.iterations
    }

    fn forget(&mut self) {
        self.was_active.iter_mut().for_each(|w| *w = false);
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
        for i in 0..n {
            let mut s = 0.0;
            for k in 0..n {
                s += self.j[(k, i)] * self.np[k];
            }
            self.d[i] = s;
        }
    }

    /// z = J₂ d₂ (the primal step direction in the null space of the active normals).
    fn update_z(&mut self, iq: usize) {
        let n = self.n;
        for k in 0..n {
            let mut s = 0.0;
            for i in iq..n {
                s += self.j[(k, i)] * self.d[i];
            }
            self.z[k] = s;
        }
    }

    /// r = R⁻¹ d₁ (the change of the active multipliers).
    fn update_r(&mut self, iq: usize) {
        for i in (0..iq).rev() {
            let mut s = 0.0;
            for jj in (i + 1)..iq {
                s += self.r[(i, jj)] * self.rr[jj];
            }
            self.rr[i] = (self.d[i] - s) / self.r[(i, i)];
        }
    }

    /// Appends n_p to the active set: rotate d so that only its first iq+1 entries are
    /// nonzero (applying the rotations to J), then d[..=iq] is R's new column.
    fn add_constraint(&mut self, iq: usize) -> bool {
        let n = self.n;
        for jj in ((iq + 1)..n).rev() {
            let mut cc = self.d[jj - 1];
            let mut ss = self.d[jj];
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            self.d[jj] = 0.0;
            ss /= h;
            cc /= h;
            if cc < 0.0 {
                cc = -cc;
                ss = -ss;
                self.d[jj - 1] = -h;
            } else {
                self.d[jj - 1] = h;
            }
            let xny = ss / (1.0 + cc);
            for k in 0..n {
                let t1 = self.j[(k, jj - 1)];
                let t2 = self.j[(k, jj)];
                let a = t1 * cc + t2 * ss;
                self.j[(k, jj - 1)] = a;
                self.j[(k, jj)] = xny * (t1 + a) - t2;
            }
        }
        for i in 0..=iq {
            self.r[(i, iq)] = self.d[i];
        }
        let rnorm = (0..=iq).map(|i| self.r[(i, i)].abs()).fold(0.0, f64::max);
        self.d[iq].abs() > f64::EPSILON * rnorm.max(1.0) * 100.0
    }

    /// Removes the active constraint at position `pos` (0-based) and restores R's triangular
    /// form by Givens rotations (applied to J as well). `iq` is the number active before.
    fn delete_constraint(&mut self, pos: usize, iq: usize) {
        let n = self.n;
        let gone = self.active[pos];
        self.is_active[gone] = false;
        for i in pos..iq - 1 {
            self.active[i] = self.active[i + 1];
            self.u[i] = self.u[i + 1];
            for k in 0..n {
                self.r[(k, i)] = self.r[(k, i + 1)];
            }
        }
        // The candidate constraint's multiplier sits at position iq; shift it down too.
        self.active[iq - 1] = self.active[iq];
        self.u[iq - 1] = self.u[iq];
        self.u[iq] = 0.0;
        for k in 0..n {
            self.r[(k, iq - 1)] = 0.0;
        }
        let iq = iq - 1;
        for jj in pos..iq {
            let mut cc = self.r[(jj, jj)];
            let mut ss = self.r[(jj + 1, jj)];
            let h = cc.hypot(ss);
            if h == 0.0 {
                continue;
            }
            cc /= h;
            ss /= h;
            self.r[(jj + 1, jj)] = 0.0;
            if cc < 0.0 {
                self.r[(jj, jj)] = -h;
                cc = -cc;
                ss = -ss;
            } else {
                self.r[(jj, jj)] = h;
            }
            let xny = ss / (1.0 + cc);
            for k in (jj + 1)..iq {
                let t1 = self.r[(jj, k)];
                let t2 = self.r[(jj + 1, k)];
                let a = t1 * cc + t2 * ss;
                self.r[(jj, k)] = a;
                self.r[(jj + 1, k)] = xny * (t1 + a) - t2;
            }
            for k in 0..n {
                let t1 = self.j[(k, jj)];
                let t2 = self.j[(k, jj + 1)];
                let a = t1 * cc + t2 * ss;
                self.j[(k, jj)] = a;
                self.j[(k, jj + 1)] = xny * (a + t1) - t2;
            }
        }
    }

    /// The most violated constraint, preferring those active at the previous solution.
    fn pick(&mut self, b: &DVector<f64>) -> Option<usize> {
        let mut best: Option<(usize, f64)> = None;
        let mut best_warm: Option<(usize, f64)> = None;
        for i in 0..self.m {
            if self.is_active[i] {
                continue;
            }
            let s = self.slack(i, b);
            self.s[i] = s;
            if s < -self.settings.feas_tol * (1.0 + b[i].abs()) {
                if best.map(|(_, v)| s < v).unwrap_or(true) {
                    best = Some((i, s));
                }
                if self.was_active[i] && best_warm.map(|(_, v)| s < v).unwrap_or(true) {
                    best_warm = Some((i, s));
                }
            }
        }
        best_warm.or(best).map(|(i, _)| i)
    }

    fn run(&mut self, q: &DVector<f64>, b: &DVector<f64>) -> QpStatus {
        let n = self.n;
        self.j.copy_from(&self.j0);
        self.r.fill(0.0);
        self.u.iter_mut().for_each(|v| *v = 0.0);
        self.is_active.iter_mut().for_each(|v| *v = false);
        // Unconstrained minimizer.
        for k in 0..n {
            let mut s = 0.0;
            for i in 0..n {
                s -= self.hinv[(k, i)] * q[i];
            }
            self.x[k] = s;
        }
        let mut iq = 0usize;
        self.iterations = 0;
        loop {
            // Step 1: choose a violated constraint.
            let Some(ip) = self.pick(b) else {
                return QpStatus::Solved;
            };
            self.np.copy_from_slice(&self.nrm[ip * n..(ip + 1) * n]);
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
                if sp >= -self.settings.feas_tol * (1.0 + b[ip].abs()) {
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
        if q.iter().chain(b.iter()).any(|v| !v.is_finite()) {
            return QpStatus::Failed;
        }
        let st = self.run(q, b);
        if st == QpStatus::Solved {
            y.copy_from_slice(&self.x);
            // Remember the active set for the next solve.
            for i in 0..self.m {
                self.was_active[i] = self.is_active[i];
            }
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
