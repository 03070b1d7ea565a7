//! The target calculator (7)/(8): steady states `(x̄, ū) = M_θ θ`, outputs `s = N_θ θ`.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

use crate::linalg::null_space;
use crate::model::LinearModel;

/// Why the target calculator could not be built.
#[derive(Debug, Error, Clone, PartialEq)]
#[non_exhaustive]
pub enum TargetError {
    /// The steady-state manifold does not have the expected dimension m.
    #[error("target calculator (7): the steady states of (A, B) form a space of dimension {found}, expected m = {expected}")]
    ManifoldDimension {
        /// Dimension expected (m).
        expected: usize,
        /// Dimension found.
        found: usize,
    },
    /// The KKT system of (7) is singular.
    #[error("target calculator (7): the KKT system is singular")]
    Singular,
}

/// The parametrization (8) of the solutions of (7), after Limón et al. (2008).
///
/// `M_θ` spans the steady states `{(x, u) : (A − I)x + Bu = 0}` (dimension `n_θ = m`);
/// `N_θ = [C D] M_θ`. When `p = m` the basis is normalized so that `N_θ = I` and `θ = s`;
/// when `p < m` the map `θ = Θ s` solves (7) with the weight `R̄`.
#[derive(Debug, Clone)]
pub struct TargetCalculator {
    mx: DMatrix<f64>,
    mu: DMatrix<f64>,
    n_theta: DMatrix<f64>,
    theta_of_setpoint: DMatrix<f64>,
}

impl TargetCalculator {
    /// Builds (8) for `model`, with `r_bar` (m×m, positive definite) the input weight of (7).
    pub fn new(model: &LinearModel, r_bar: &DMatrix<f64>) -> Result<Self, TargetError> {
        let (n, m, p) = (model.n_states(), model.n_inputs(), model.n_outputs());
        let mut ab = DMatrix::zeros(n, n + m);
        ab.view_mut((0, 0), (n, n))
            .copy_from(&(model.a() - DMatrix::identity(n, n)));
        ab.view_mut((0, n), (n, m)).copy_from(model.b());
        let mut basis = null_space(&ab, 1e-10);
        if basis.ncols() != m {
            return Err(TargetError::ManifoldDimension {
                expected: m,
                found: basis.ncols(),
            });
        }
        let mut cd = DMatrix::zeros(p, n + m);
        cd.view_mut((0, 0), (p, n)).copy_from(model.c());
        cd.view_mut((0, n), (p, m)).copy_from(model.d());
        let mut n_theta = &cd * &basis;
        let theta_of_setpoint;
        if p == m {
            let inv = n_theta.clone().try_inverse().ok_or(TargetError::Singular)?;
            basis = &basis * inv;
            n_theta = DMatrix::identity(p, p);
            theta_of_setpoint = DMatrix::identity(p, p);
        } else {
            // KKT of min θ'M_u'R̄M_uθ s.t. N_θ θ = s; the pseudo-inverse picks a minimizer even
            // when M_u'R̄M_u is singular on the null space of N_θ.
            let mu = basis.rows(n, m).into_owned();
            let h = mu.transpose() * r_bar * &mu * 2.0;
            let nt = m + p;
            let mut kkt = DMatrix::zeros(nt, nt);
            kkt.view_mut((0, 0), (m, m)).copy_from(&h);
            kkt.view_mut((0, m), (m, p)).copy_from(&n_theta.transpose());
            kkt.view_mut((m, 0), (p, m)).copy_from(&n_theta);
            let pinv = kkt
                .pseudo_inverse(1e-12)
                .map_err(|_| TargetError::Singular)?;
            theta_of_setpoint = pinv.view((0, m), (m, p)).into_owned();
        }
        Ok(Self {
            mx: basis.rows(0, n).into_owned(),
            mu: basis.rows(n, m).into_owned(),
            n_theta,
            theta_of_setpoint,
        })
    }

    /// `M_x`: the state part of `M_θ` (n × n_θ).
    pub fn mx(&self) -> &DMatrix<f64> {
        &self.mx
    }
    /// `M_u`: the input part of `M_θ` (m × n_θ).
    pub fn mu(&self) -> &DMatrix<f64> {
        &self.mu
    }
    /// `N_θ` (p × n_θ).
    pub fn n_theta(&self) -> &DMatrix<f64> {
        &self.n_theta
    }
    /// Dimension of θ.
    pub fn dim(&self) -> usize {
        self.mx.ncols()
    }
    /// `θ` solving (7) for the setpoint `s` (writes into `theta`, no allocation).
    pub fn theta_into(&self, s: &DVector<f64>, theta: &mut DVector<f64>) {
        crate::linalg::mat_vec(
            &self.theta_of_setpoint,
            s.as_slice(),
            1.0,
            theta.as_mut_slice(),
        );
    }
    /// The map `s ↦ θ` (n_θ × p).
    pub fn theta_of_setpoint(&self) -> &DMatrix<f64> {
        &self.theta_of_setpoint
    }
    /// `(x̄, ū) = M_θ θ`.
    pub fn steady_state(&self, theta: &DVector<f64>) -> (DVector<f64>, DVector<f64>) {
        (&self.mx * theta, &self.mu * theta)
    }

    /// The steady states inside given bounds as rows over θ:
    /// `[H M_x; G M_u] θ ≤ [x_rhs; u_rhs]`.
    pub fn steady_state_rows(
        &self,
        h: &DMatrix<f64>,
        x_rhs: &DVector<f64>,
        g: &DMatrix<f64>,
        u_rhs: &DVector<f64>,
    ) -> (DMatrix<f64>, DVector<f64>) {
        let (rx, ru) = (h.nrows(), g.nrows());
        let mut a = DMatrix::zeros(rx + ru, self.dim());
        a.rows_mut(0, rx).copy_from(&(h * &self.mx));
        a.rows_mut(rx, ru).copy_from(&(g * &self.mu));
        let mut b = DVector::zeros(rx + ru);
        b.rows_mut(0, rx).copy_from(x_rhs);
        b.rows_mut(rx, ru).copy_from(u_rhs);
        (a, b)
    }

    /// Per output, the smallest and largest N_θ θ over the rows `a θ ≤ b` (±∞ for an
    /// unbounded side), two LPs per output; `None` when the rows admit no θ.
    ///
    /// # Errors
    /// [`crate::sets::SetError`] when an LP fails.
    #[allow(clippy::type_complexity)]
    pub fn output_ranges(
        &self,
        a: &DMatrix<f64>,
        b: &DVector<f64>,
    ) -> Result<Option<(Vec<f64>, Vec<f64>)>, crate::sets::SetError> {
        use crate::sets::{solve_lp, LpOutcome};
        let p = self.n_theta.nrows();
        let (mut lo, mut hi) = (vec![f64::NEG_INFINITY; p], vec![f64::INFINITY; p]);
        for j in 0..p {
            let row: DVector<f64> = self.n_theta.row(j).transpose();
            for (sign, slot) in [(1.0, &mut lo[j]), (-1.0, &mut hi[j])] {
                match solve_lp(&(&row * sign), a, b)? {
                    LpOutcome::Optimal { value, .. } => *slot = sign * value,
                    LpOutcome::Unbounded => {}
                    LpOutcome::Infeasible => return Ok(None),
                }
            }
        }
        Ok(Some((lo, hi)))
    }
}

/// The right-hand side of the admissible steady states `a θ ≤ b` scaled by `lambda` about a
/// centre θ_c strictly inside them: `λ b + (1 − λ) a θ_c`, the homothety with ratio λ that
/// makes the terminal set for tracking finitely determined (Limón et al. 2008). θ_c = 0 when
/// every `b_j > 0`, the scaling about the origin as the paper states it, exactly `λ b`;
/// otherwise (a model in absolute coordinates, whose origin violates the tightened
/// constraints) θ_c is the point of largest slack, every row normalized, found by an LP.
/// `None` when no θ has positive slack in every row.
///
/// # Errors
/// [`crate::sets::SetError`] when the LP fails.
pub fn scaled_steady_state_rhs(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    lambda: f64,
) -> Result<Option<DVector<f64>>, crate::sets::SetError> {
    if b.iter().all(|v| *v > 0.0) {
        return Ok(Some(b * lambda));
    }
    let (rows, nt) = (a.nrows(), a.ncols());
    // max t over (θ, t): â_j θ + t ≤ b̂_j (rows of unit norm), t ≤ cap, the cap keeping the LP
    // bounded when the steady states are; a row independent of θ needs b_j > 0 itself.
    let mut lp_a = DMatrix::zeros(rows + 1, nt + 1);
    let mut lp_b = DVector::zeros(rows + 1);
    let mut cap = 1.0_f64;
    for j in 0..rows {
        let norm = a.row(j).norm();
        if norm == 0.0 {
            if b[j] <= 0.0 {
                return Ok(None);
            }
            continue;
        }
        lp_a.view_mut((j, 0), (1, nt)).copy_from(&(a.row(j) / norm));
        lp_a[(j, nt)] = 1.0;
        lp_b[j] = b[j] / norm;
        cap = cap.max(lp_b[j].abs());
    }
    lp_a[(rows, nt)] = 1.0;
    lp_b[rows] = cap;
    let mut c = DVector::zeros(nt + 1);
    c[nt] = -1.0;
    match crate::sets::solve_lp(&c, &lp_a, &lp_b)? {
        crate::sets::LpOutcome::Optimal { x, .. } if x[nt] > 1e-9 * cap => {
            let theta_c = x.rows(0, nt).into_owned();
            Ok(Some(b * lambda + (a * theta_c) * (1.0 - lambda)))
        }
        _ => Ok(None),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The scaling about the origin when it is inside (exactly λ b, as the paper's), about the
    /// point of largest slack when it is not, and none without an interior point.
    #[test]
    fn steady_states_are_scaled_about_an_interior_point() {
        let a = nalgebra::dmatrix![1.0; -1.0];
        let inside = nalgebra::dvector![3.0, 1.0];
        assert_eq!(
            scaled_steady_state_rhs(&a, &inside, 0.99).unwrap(),
            Some(&inside * 0.99)
        );
        // θ ∈ [1, 3]: the origin is outside; the centre is 2, the scaled set [2 − λ, 2 + λ].
        let outside = nalgebra::dvector![3.0, -1.0];
        let b = scaled_steady_state_rhs(&a, &outside, 0.9).unwrap().unwrap();
        assert!(
            (b[0] - 2.9).abs() < 1e-12 && (b[1] + 1.1).abs() < 1e-12,
            "{b}"
        );
        // θ ∈ [1, 1] and a row without θ that the origin fails: no interior point.
        assert_eq!(
            scaled_steady_state_rhs(&a, &nalgebra::dvector![1.0, -1.0], 0.9).unwrap(),
            None
        );
        let flat = nalgebra::dmatrix![1.0; 0.0];
        assert_eq!(
            scaled_steady_state_rhs(&flat, &nalgebra::dvector![1.0, -1.0], 0.9).unwrap(),
            None
        );
    }

    #[test]
    fn dcdc_steady_state_is_consistent() {
        let model = LinearModel::new(
            DMatrix::from_row_slice(2, 2, &[0.98, 0.0075, -0.143, 0.976]),
            DMatrix::from_row_slice(2, 1, &[4.778, 0.115]),
            DMatrix::from_row_slice(1, 2, &[0.0, 1.0]),
            DMatrix::zeros(1, 1),
        )
        .unwrap();
        let t = TargetCalculator::new(&model, &DMatrix::identity(1, 1)).unwrap();
        let s = DVector::from_vec(vec![0.7]);
        let mut theta = DVector::zeros(1);
        t.theta_into(&s, &mut theta);
        let (x, u) = t.steady_state(&theta);
        let res = (model.a() - DMatrix::identity(2, 2)) * &x + model.b() * &u;
        assert!(res.norm() < 1e-12);
        assert!((x[1] - 0.7).abs() < 1e-12);
    }

    #[test]
    fn two_inputs_one_output_minimizes_input() {
        // x⁺ = 0.5x + u1 + u2, y = x: the cheapest steady input splits evenly under R̄ = I.
        let model = LinearModel::new(
            DMatrix::from_row_slice(1, 1, &[0.5]),
            DMatrix::from_row_slice(1, 2, &[1.0, 1.0]),
            DMatrix::from_row_slice(1, 1, &[1.0]),
            DMatrix::zeros(1, 2),
        )
        .unwrap();
        let t = TargetCalculator::new(&model, &DMatrix::identity(2, 2)).unwrap();
        let mut theta = DVector::zeros(2);
        t.theta_into(&DVector::from_vec(vec![2.0]), &mut theta);
        let (x, u) = t.steady_state(&theta);
        assert!((x[0] - 2.0).abs() < 1e-10);
        assert!(
            (u[0] - 0.5).abs() < 1e-10 && (u[1] - 0.5).abs() < 1e-10,
            "{u}"
        );
    }
}
