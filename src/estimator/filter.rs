//! The disturbance filter (22).

use nalgebra::{DMatrix, DVector};

use super::DisturbanceEstimator;
use crate::linalg::add_mat_vec;

/// `d̂_k = λ_f d̂_{k−1} + (1 − λ_f)(x_k − A x_{k−1} − B u_{k−1})` (22).
#[derive(Debug, Clone)]
pub struct FilterEstimator {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    lambda: f64,
    d_hat: DVector<f64>,
    x_prev: DVector<f64>,
    u_prev: DVector<f64>,
    pred: DVector<f64>,
    has_prev: bool,
}

impl FilterEstimator {
    /// For the model (A, B) and λ_f ∈ [0, 1) (checked by the scenario layer).
    pub fn new(a: &DMatrix<f64>, b: &DMatrix<f64>, lambda: f64) -> Self {
        let (n, m) = (a.nrows(), b.ncols());
        Self {
            a: a.clone(),
            b: b.clone(),
            lambda,
            d_hat: DVector::zeros(n),
            x_prev: DVector::zeros(n),
            u_prev: DVector::zeros(m),
            pred: DVector::zeros(n),
            has_prev: false,
        }
    }
}

impl DisturbanceEstimator for FilterEstimator {
    fn reset(&mut self, _x0: &DVector<f64>) {
        self.d_hat.fill(0.0);
        self.has_prev = false;
    }
    fn observe(&mut self, x: &DVector<f64>) -> &DVector<f64> {
        if self.has_prev {
            // pred = x_k − A x_{k−1} − B u_{k−1}
            self.pred.copy_from(x);
            let pred = self.pred.as_mut_slice();
            add_mat_vec(&self.a, self.x_prev.as_slice(), -1.0, pred);
            add_mat_vec(&self.b, self.u_prev.as_slice(), -1.0, pred);
            self.d_hat *= self.lambda;
            self.d_hat.axpy(1.0 - self.lambda, &self.pred, 1.0);
        }
        self.x_prev.copy_from(x);
        &self.d_hat
    }
    fn apply(&mut self, u: &DVector<f64>) {
        self.u_prev.copy_from(u);
        self.has_prev = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn converges_to_constant_disturbance() {
        let a = DMatrix::from_element(1, 1, 0.9);
        let b = DMatrix::from_element(1, 1, 1.0);
        let mut f = FilterEstimator::new(&a, &b, 0.5);
        let mut x = DVector::from_element(1, 1.0);
        f.reset(&x);
        let u = DVector::from_element(1, 0.1);
        for _ in 0..60 {
            f.observe(&x);
            f.apply(&u);
            x = &a * &x + &b * &u + DVector::from_element(1, 0.3);
        }
        let d = f.observe(&x)[0];
        assert!((d - 0.3).abs() < 1e-12, "{d}");
    }
}
