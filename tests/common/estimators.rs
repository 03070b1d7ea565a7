//! A user's disturbance estimator for the integration tests (`tests/extension.rs`,
//! `tests/no_alloc.rs`), written against the public API only.

use nalgebra::{DMatrix, DVector};

use dsmpc::estimator::DisturbanceEstimator;
use dsmpc::linalg::add_mat_vec;

/// The mean of the last `window` residuals x_k − A x_{k−1} − B u_{k−1} (d̂ = 0 before the
/// first); allocates only in `new`.
pub struct MovingAverage {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    residuals: DMatrix<f64>,
    count: usize,
    x_prev: DVector<f64>,
    u_prev: DVector<f64>,
    has_prev: bool,
    residual: DVector<f64>,
    d_hat: DVector<f64>,
}

impl MovingAverage {
    pub fn new(a: &DMatrix<f64>, b: &DMatrix<f64>, window: usize) -> Self {
        let (n, m) = (a.nrows(), b.ncols());
        Self {
            a: a.clone(),
            b: b.clone(),
            residuals: DMatrix::zeros(n, window.max(1)),
            count: 0,
            x_prev: DVector::zeros(n),
            u_prev: DVector::zeros(m),
            has_prev: false,
            residual: DVector::zeros(n),
            d_hat: DVector::zeros(n),
        }
    }
}

impl DisturbanceEstimator for MovingAverage {
    fn reset(&mut self, _x0: &DVector<f64>) {
        self.count = 0;
        self.has_prev = false;
        self.d_hat.fill(0.0);
    }
    fn observe(&mut self, x: &DVector<f64>) -> &DVector<f64> {
        if self.has_prev {
            self.residual.copy_from(x);
            let r = self.residual.as_mut_slice();
            add_mat_vec(&self.a, self.x_prev.as_slice(), -1.0, r);
            add_mat_vec(&self.b, self.u_prev.as_slice(), -1.0, r);
            let window = self.residuals.ncols();
            self.residuals
                .set_column(self.count % window, &self.residual);
            self.count += 1;
            let filled = self.count.min(window);
            self.d_hat.fill(0.0);
            for j in 0..filled {
                self.d_hat += self.residuals.column(j);
            }
            self.d_hat /= filled as f64;
        }
        self.x_prev.copy_from(x);
        &self.d_hat
    }
    fn apply(&mut self, u: &DVector<f64>) {
        self.u_prev.copy_from(u);
        self.has_prev = true;
    }
}
