//! Stochastic MPC after Lorenzen et al. (2015/2017): probabilistic tubes for w alone (the
//! plant–model mismatch is not modelled), the first-step constraint for recursive feasibility,
//! and no target update (the setpoint is never shifted).

use nalgebra::DVector;

use super::tracking::TrackingSpec;
use crate::design::{DesignError, FeedbackDesign, Problem};
use crate::sets::BoxSet;
use crate::tightening::{ScenarioQuantiles, Tubes};

/// The tubes η_i^w, μ_i^w (D = {0}).
pub(crate) fn tubes(
    problem: &Problem,
    fb: &FeedbackDesign,
    shared: Option<&ScenarioQuantiles>,
) -> Result<Tubes, DesignError> {
    let n = fb.phi.nrows();
    let zero = BoxSet::new(DVector::zeros(n), DVector::zeros(n)).map_err(|e| DesignError::Set {
        context: "D = {0}".into(),
        cause: e,
    })?;
    super::dsrmpc::tubes_for(problem, fb, &zero, shared)
}

/// The stochastic MPC specification.
pub(crate) fn spec(t: &Tubes) -> TrackingSpec {
    TrackingSpec {
        state_backoff: t.eta.clone(),
        input_backoff: t.mu.clone(),
        state_bar: t.eta_bar.clone(),
        input_bar: t.mu_bar.clone(),
        initial_set: None,
        first_step: true,
        estimate_disturbance: false,
        recursion: None,
    }
}
