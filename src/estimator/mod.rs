//! Disturbance estimators for offset-free tracking (Section 4.4): the augmented-state
//! estimator (21) with Kalman gains, and the filter (22).

mod filter;
mod kalman;

pub use filter::FilterEstimator;
pub use kalman::KalmanEstimator;

use nalgebra::DVector;
use serde::{Deserialize, Serialize};

/// Which estimator, with its tuning (scenario key `controller.estimator`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum EstimatorSettings {
    /// The augmented-state estimator (21) `[x̂; d̂]⁺ = [A I; 0 I][x̂; d̂] + [B; 0]u + [L_x; L_d](x − x̂)`
    /// with the steady-state Kalman predictor gain for process noise covariance
    /// `diag(E[ww'], σ_d² I)` and measurement noise `σ_v² I`.
    Kalman {
        /// σ_d²: the variance of the random walk that models d (every state's). Omitted: scaled
        /// to W per state, see [`default_kalman_variances`] (1e-3 for the DC-DC's W).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        disturbance_variance: Option<f64>,
        /// σ_v²: the variance of the (state) measurement noise. Omitted: scaled to W per state,
        /// see [`default_kalman_variances`] (1e-6 for the DC-DC's W: x is measured).
        #[serde(default, skip_serializing_if = "Option::is_none")]
        measurement_variance: Option<f64>,
    },
    /// The filter (22) `d̂_k = λ_f d̂_{k−1} + (1 − λ_f)(x_k − A x_{k−1} − B u_{k−1})`.
    Filter {
        /// λ_f ∈ [0, 1).
        lambda: f64,
    },
    /// No estimation: d̂ = 0 (the setpoint is never shifted).
    None,
}

/// The default σ_d² of state i is `DEFAULT_DISTURBANCE_VARIANCE · (r_i / REFERENCE_HALF_WIDTH)²`.
pub const DEFAULT_DISTURBANCE_VARIANCE: f64 = 1e-3;
/// The default σ_v² of state i is `DEFAULT_MEASUREMENT_VARIANCE · (r_i / REFERENCE_HALF_WIDTH)²`.
pub const DEFAULT_MEASUREMENT_VARIANCE: f64 = 1e-6;
/// The half-width of W (the DC-DC's ‖w‖∞ ≤ 0.1) at which the defaults are the constants above.
pub const REFERENCE_HALF_WIDTH: f64 = 0.1;

/// The Kalman estimator's default variances per state, from the half-widths `r` of W's
/// bounding box: σ_d,i² = 1e-3 (r_i/0.1)² and σ_v,i² = 1e-6 (r_i/0.1)², i.e. a tenth and a
/// ten-thousandth of r_i². Scaled to the noise, not absolute: the estimator's gain depends on
/// the ratios of these to E[ww'], so constants tuned for one set of units silently lost
/// offset-free tracking in others (the DC-DC in units of 1e3..1e8: offsets of 0.36 instead of
/// 0.001). A state without noise (r_i = 0) takes the largest r_j; with W = {0}
/// the constants themselves (r = 0.1) are used.
pub fn default_kalman_variances(r: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let largest = r
        .iter()
        .copied()
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    let fallback = if largest > 0.0 {
        largest
    } else {
        REFERENCE_HALF_WIDTH
    };
    let ratio = |v: f64| {
        let v = if v.is_finite() && v > 0.0 {
            v
        } else {
            fallback
        };
        let q = v / REFERENCE_HALF_WIDTH;
        q * q
    };
    (
        r.iter()
            .map(|&v| DEFAULT_DISTURBANCE_VARIANCE * ratio(v))
            .collect(),
        r.iter()
            .map(|&v| DEFAULT_MEASUREMENT_VARIANCE * ratio(v))
            .collect(),
    )
}

impl Default for EstimatorSettings {
    fn default() -> Self {
        Self::Kalman {
            disturbance_variance: None,
            measurement_variance: None,
        }
    }
}

/// An online estimator of the deterministic disturbance d of the model
/// x_{k+1} = A x_k + B u_k + d + w_k, for the setpoint shift s_k = s_k^des − G_off d̂_k (20)
/// of the offset-free tracking MPC (Section 4.4). The built-ins are the augmented-state
/// estimator (21) ([`KalmanEstimator`]), the filter (22) ([`FilterEstimator`]) and
/// [`NoEstimator`]; the design's settings choose one ([`EstimatorSettings`]), and
/// `TrackingMpc::builder(design).estimator(..)` (in [`crate::controller`]) takes any other.
///
/// # Contract
///
/// A controller calls, for one closed loop:
///
/// 1. [`Self::reset`]`(x_0)` before the first step (and to restart);
/// 2. at every step k: [`Self::observe`]`(x_k)`, which returns d̂_k, then — if the step went
///    on to compute an input — [`Self::apply`]`(u_k)` with the input applied at k.
///
/// So `observe` sees x_k knowing x_0..x_{k−1} and u_0..u_{k−1}, e.g. to form the one-step
/// residual x_k − A x_{k−1} − B u_{k−1} of (22). A step that fails after `observe` (e.g. on
/// a wrong-length or non-finite d̂) does not call `apply`; call `reset` before using the
/// controller again.
///
/// - d̂_k has length n (the number of states, the dimension of d), and is finite for a finite
///   x_k; a step refuses any other length, and a user's estimate with a NaN or infinite entry
///   for a finite x_k, with an error instead of using it.
/// - `observe` and `apply` run inside the online step, which allocates nothing (it is meant
///   for an embedded loop): they must not allocate either. Allocate buffers in the
///   constructor (or in `reset`, which runs offline).
/// - None of the three may panic on finite input; measurements are in the model's units.
pub trait DisturbanceEstimator {
    /// Restarts from the initial state `x0`; a restarted estimator behaves like a fresh one
    /// (the built-ins return d̂ = 0 until they have seen a step).
    fn reset(&mut self, x0: &DVector<f64>);
    /// Takes the measurement x_k and returns the estimate d̂_k (length n) to use at step k.
    fn observe(&mut self, x: &DVector<f64>) -> &DVector<f64>;
    /// Records the input u_k applied at step k (after [`Self::observe`] of the same step).
    fn apply(&mut self, u: &DVector<f64>);
}

/// The estimator that always says d̂ = 0.
#[derive(Debug, Clone)]
pub struct NoEstimator {
    zero: DVector<f64>,
}

impl NoEstimator {
    /// For n states.
    pub fn new(n: usize) -> Self {
        Self {
            zero: DVector::zeros(n),
        }
    }
}

impl DisturbanceEstimator for NoEstimator {
    fn reset(&mut self, _x0: &DVector<f64>) {}
    fn observe(&mut self, _x: &DVector<f64>) -> &DVector<f64> {
        &self.zero
    }
    fn apply(&mut self, _u: &DVector<f64>) {}
}

/// A built-in estimator (the closed family chosen by [`EstimatorSettings`]; a user's own is any
/// other [`DisturbanceEstimator`]).
#[derive(Debug, Clone)]
pub enum Estimator {
    /// (21) with Kalman gains.
    Kalman(KalmanEstimator),
    /// (22).
    Filter(FilterEstimator),
    /// d̂ = 0.
    None(NoEstimator),
}

impl DisturbanceEstimator for Estimator {
    fn reset(&mut self, x0: &DVector<f64>) {
        match self {
            Self::Kalman(e) => e.reset(x0),
            Self::Filter(e) => e.reset(x0),
            Self::None(e) => e.reset(x0),
        }
    }
    fn observe(&mut self, x: &DVector<f64>) -> &DVector<f64> {
        match self {
            Self::Kalman(e) => e.observe(x),
            Self::Filter(e) => e.observe(x),
            Self::None(e) => e.observe(x),
        }
    }
    fn apply(&mut self, u: &DVector<f64>) {
        match self {
            Self::Kalman(e) => e.apply(u),
            Self::Filter(e) => e.apply(u),
            Self::None(e) => e.apply(u),
        }
    }
}
