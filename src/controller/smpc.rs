//! Stochastic MPC after Lorenzen et al. (2017): probabilistic tubes for w alone (the
//! plant–model mismatch is not modelled), recursive feasibility through the first-step
//! constraint (a certificate plan from every z_1 ⊕ W meeting the recursive back-offs, the
//! construction of `dsrmpc_first_step` with D = {0}), and no target update (the setpoint is
//! never shifted).

use nalgebra::DVector;

use super::TrackingSpec;
use crate::design::Recursion;
use crate::design::{DesignError, FeedbackDesign, Problem};
use crate::sets::BoxSet;
use crate::tightening::{RecursiveTubes, ScenarioQuantiles, Tubes};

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

/// The stochastic MPC specification: the plain tubes for the plan, the recursive ones `rec`
/// (for Δ = W) for the certificate.
pub(crate) fn spec(t: &Tubes, rec: RecursiveTubes) -> TrackingSpec {
    TrackingSpec {
        state_backoff: t.eta.clone(),
        input_backoff: t.mu.clone(),
        state_bar: t.eta_bar.clone(),
        input_bar: t.mu_bar.clone(),
        initial_set: None,
        first_step: false,
        estimate_disturbance: false,
        recursion: Some((Recursion::FirstStep, rec)),
    }
}
