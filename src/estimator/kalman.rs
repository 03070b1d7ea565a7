//! The augmented-state disturbance estimator (21) with steady-state Kalman gains.

use nalgebra::{DMatrix, DVector};

use super::DisturbanceEstimator;
use crate::linalg::{add_mat_vec, mat_vec, solve_dare, LinalgError};

/// The estimator (21): `[x̂; d̂]_{k+1} = A_a [x̂; d̂]_k + B_a u_k + L (x_k − x̂_k)`, with
/// `A_a = [A I; 0 I]`, `B_a = [B; 0]` and `L = [L_x; L_d]` the steady-state Kalman predictor
/// gain `L = A_a Σ C_aᵀ (C_a Σ C_aᵀ + R_v)⁻¹`, `C_a = [I 0]`, Σ from the filter DARE.
#[derive(Debug, Clone)]
pub struct KalmanEstimator {
    aa: DMatrix<f64>,
    ba: DMatrix<f64>,
    l: DMatrix<f64>,
    state: DVector<f64>,
    next: DVector<f64>,
    innov: DVector<f64>,
    d_hat: DVector<f64>,
    n: usize,
}

impl KalmanEstimator {
    /// Gains for the model (A, B), stochastic second moment `w_cov` (E[ww']), and the
    /// variances σ_d² (random-walk model of d) and σ_v² (measurement noise).
    pub fn new(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        w_cov: &DMatrix<f64>,
        disturbance_variance: f64,
        measurement_variance: f64,
    ) -> Result<Self, LinalgError> {
        let n = a.nrows();
        Self::new_diagonal(
            a,
            b,
            w_cov,
            &vec![disturbance_variance; n],
            &vec![measurement_variance; n],
        )
    }

    /// As [`Self::new`] with a variance per state: `diag(disturbance)` for d's random walk and
    /// `diag(measurement)` for the measurement noise (both of length n).
    pub fn new_diagonal(
        a: &DMatrix<f64>,
        b: &DMatrix<f64>,
        w_cov: &DMatrix<f64>,
        disturbance: &[f64],
        measurement: &[f64],
    ) -> Result<Self, LinalgError> {
        let (n, m) = (a.nrows(), b.ncols());
        let mut aa = DMatrix::zeros(2 * n, 2 * n);
        aa.view_mut((0, 0), (n, n)).copy_from(a);
        aa.view_mut((0, n), (n, n))
            .copy_from(&DMatrix::identity(n, n));
        aa.view_mut((n, n), (n, n))
            .copy_from(&DMatrix::identity(n, n));
        let mut ba = DMatrix::zeros(2 * n, m);
        ba.view_mut((0, 0), (n, m)).copy_from(b);
        let mut ca = DMatrix::zeros(n, 2 * n);
        ca.view_mut((0, 0), (n, n))
            .copy_from(&DMatrix::identity(n, n));
        // The gain depends only on the ratios of the three covariances: dividing by the largest
        // keeps the Riccati iterates representable for variances of any magnitude.
        // The Riccati equation is solved in coordinates x̃ = T⁻¹x, d̃ = T⁻¹d with
        // T = diag(σ_d,i): the gain is the same mathematically, but states in very different
        // units (x1 in 1e-3, x2 in 1e3) made E[ww'] span 1e-12..1 and the solver's
        // stabilizability test fail. Then L = diag(T, T) L̃ T⁻¹.
        let t: Vec<f64> = disturbance
            .iter()
            .map(|v| {
                if *v > 0.0 && v.is_finite() {
                    v.sqrt()
                } else {
                    1.0
                }
            })
            .collect();
        let t_inv = DMatrix::from_diagonal(&DVector::from_iterator(n, t.iter().map(|v| 1.0 / v)));
        let t_mat = DMatrix::from_diagonal(&DVector::from_vec(t.clone()));
        let w_n = &t_inv * w_cov * &t_inv;
        let dist_n: Vec<f64> = disturbance
            .iter()
            .zip(&t)
            .map(|(v, s)| v / (s * s))
            .collect();
        let meas_n: Vec<f64> = measurement
            .iter()
            .zip(&t)
            .map(|(v, s)| v / (s * s))
            .collect();
        let mut aa_n = aa.clone();
        aa_n.view_mut((0, 0), (n, n))
            .copy_from(&(&t_inv * a * &t_mat));
        let largest = |v: &[f64]| v.iter().copied().fold(0.0f64, f64::max);
        let scale = w_n.amax().max(largest(&dist_n)).max(largest(&meas_n));
        let diag = |v: &[f64]| {
            DMatrix::from_diagonal(&DVector::from_iterator(n, v.iter().map(|x| x / scale)))
        };
        let mut qw = DMatrix::zeros(2 * n, 2 * n);
        qw.view_mut((0, 0), (n, n)).copy_from(&(w_n / scale));
        qw.view_mut((n, n), (n, n)).copy_from(&diag(&dist_n));
        let rv = diag(&meas_n);
        // Filter DARE by duality with the control DARE: (A_aᵀ, C_aᵀ).
        let sol = solve_dare(&aa_n.transpose(), &ca.transpose(), &qw, &rv)?;
        // The dual gain is K = −(R_v + C_a Σ C_aᵀ)⁻¹ C_a Σ A_aᵀ, so L̃ = −Kᵀ.
        let l_n = -sol.k.transpose();
        let mut l = DMatrix::zeros(2 * n, n);
        l.view_mut((0, 0), (n, n))
            .copy_from(&(&t_mat * l_n.view((0, 0), (n, n)) * &t_inv));
        l.view_mut((n, 0), (n, n))
            .copy_from(&(&t_mat * l_n.view((n, 0), (n, n)) * &t_inv));
        Ok(Self {
            aa,
            ba,
            l,
            state: DVector::zeros(2 * n),
            next: DVector::zeros(2 * n),
            innov: DVector::zeros(n),
            d_hat: DVector::zeros(n),
            n,
        })
    }

    /// The gain L = [L_x; L_d] (2n × n).
    pub fn gain(&self) -> &DMatrix<f64> {
        &self.l
    }
}

impl DisturbanceEstimator for KalmanEstimator {
    fn reset(&mut self, x0: &DVector<f64>) {
        self.state.fill(0.0);
        self.state.rows_mut(0, self.n).copy_from(x0);
        self.d_hat.fill(0.0);
    }
    fn observe(&mut self, x: &DVector<f64>) -> &DVector<f64> {
        debug_assert_eq!(x.len(), self.n);
        let n = self.n;
        let state = self.state.as_slice();
        for ((i, &xi), &si) in self.innov.iter_mut().zip(x.iter()).zip(&state[..n]) {
            *i = xi - si;
        }
        self.d_hat.as_mut_slice().copy_from_slice(&state[n..2 * n]);
        &self.d_hat
    }
    fn apply(&mut self, u: &DVector<f64>) {
        debug_assert_eq!(u.len(), self.ba.ncols());
        let next = self.next.as_mut_slice();
        mat_vec(&self.aa, self.state.as_slice(), 1.0, next);
        add_mat_vec(&self.ba, u.as_slice(), 1.0, next);
        add_mat_vec(&self.l, self.innov.as_slice(), 1.0, next);
        std::mem::swap(&mut self.state, &mut self.next);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gains_exist_for_a_system_with_repeated_unit_eigenvalues_in_the_augmented_model() {
        // [A I; 0 I] has the eigenvalue 1 three times; the Schur iteration needs a looser
        // tolerance here, which used to make the PBH test fail.
        let a = DMatrix::from_column_slice(
            3,
            3,
            &[
                0.06913160032186694,
                0.3784923125240329,
                0.7938313548893888,
                1.531758687195419,
                -0.569968141247028,
                0.06512572227775648,
                -1.073134447724339,
                0.5211169532670185,
                -0.5580579260406449,
            ],
        );
        let b = DMatrix::from_column_slice(
            3,
            1,
            &[-1.3084582909020703, 1.2091095022764238, 0.9861838036428177],
        );
        let w = DMatrix::identity(3, 3) * (1e-4 / 3.0);
        assert!(KalmanEstimator::new(&a, &b, &w, 1e-3, 1e-6).is_ok());
    }

    #[test]
    fn gains_exist_for_random_systems() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(5);
        for n in [3usize, 4, 8, 16] {
            for _ in 0..25 {
                let a =
                    DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0) / (n as f64).sqrt());
                let b = DMatrix::from_fn(n, 1, |_, _| rng.random_range(-1.0..1.0));
                let w = DMatrix::identity(n, n) * 1e-3;
                let e = KalmanEstimator::new(&a, &b, &w, 1e-3, 1e-6);
                assert!(e.is_ok(), "n = {n}: {:?}", e.err());
            }
        }
    }

    #[test]
    fn estimates_constant_disturbance_without_bias() {
        let a = DMatrix::from_row_slice(2, 2, &[0.98, 0.0075, -0.143, 0.976]);
        let b = DMatrix::from_row_slice(2, 1, &[4.778, 0.115]);
        let w = DMatrix::identity(2, 2) * 0.0033;
        let mut e = KalmanEstimator::new(&a, &b, &w, 1e-3, 1e-6).unwrap();
        let d = DVector::from_vec(vec![0.05, -0.02]);
        let mut x = DVector::from_vec(vec![1.0, 0.5]);
        e.reset(&x);
        let u = DVector::from_element(1, 0.0);
        for _ in 0..200 {
            e.observe(&x);
            e.apply(&u);
            // stable input-free trajectory with a constant disturbance
            x = (&a * &x) * 0.5 + &b * &u + &d;
        }
        // The model used by the estimator is not x⁺ = 0.5 A x + d, so d̂ converges to the
        // equivalent disturbance x − A x_prev − B u; check that instead.
        let x_prev = x.clone();
        let x_next = (&a * &x_prev) * 0.5 + &d;
        e.observe(&x_prev);
        e.apply(&u);
        let dh = e.observe(&x_next).clone();
        let equiv = &x_next - &a * &x_prev;
        assert!((dh - equiv).norm() < 1e-6);
    }
}
