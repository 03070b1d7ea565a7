//! DS-RMPC, the controller of the paper: the OCP (17) with the probabilistic tubes of
//! Proposition 2 and (15) for the mixed uncertainty d ∈ D, w ∈ W, the terminal set for
//! tracking of Section 4.3, and the offset-free setpoint shift (20) with an estimator.

use super::tracking::{ControllerKind, TrackingSpec};
use crate::design::{DesignError, FeedbackDesign, Problem};
use crate::sets::SupportFunction;
use crate::tightening::{
    probabilistic_tubes_with, scenario_quantiles, ScenarioQuantiles, TubeInput, Tubes,
};

/// The tubes η_i = η_i^d + η_i^w and μ_i for D and W (`shared`: the scenario samples'
/// quantiles, when computed beforehand for this problem and gain).
pub(crate) fn tubes(
    problem: &Problem,
    fb: &FeedbackDesign,
    shared: Option<&ScenarioQuantiles>,
) -> Result<Tubes, DesignError> {
    tubes_for(problem, fb, &problem.d_set as &dyn SupportFunction, shared)
}

/// The scenario samples' quantiles η_i^w of the problem (`None` for the Chebyshev method):
/// the part of the tubes that DS-RMPC and stochastic MPC have in common.
pub(crate) fn shared_quantiles(
    problem: &Problem,
    fb: &FeedbackDesign,
) -> Result<Option<ScenarioQuantiles>, DesignError> {
    let s = &problem.controller;
    s.tightening.validate("controller.tightening")?;
    Ok(scenario_quantiles(
        &tube_input(problem, fb, &problem.d_set, 0.0),
        &s.tightening,
    )?)
}

/// The tubes' input for the problem, its gain and a deterministic set with its radius bound.
fn tube_input<'a>(
    problem: &'a Problem,
    fb: &'a FeedbackDesign,
    d_set: &'a dyn SupportFunction,
    d_radius: f64,
) -> TubeInput<'a> {
    let (s, c) = (&problem.controller, &problem.constraints);
    TubeInput {
        phi: &fb.phi,
        k: &fb.k,
        h: &c.h,
        eps_x: &c.eps_x,
        g: &c.g,
        eps_u: c.eps_u,
        d_set,
        d_radius,
        w: &problem.w,
        exact_steps: s.horizon + s.terminal.terminal_horizon,
    }
}

/// The tubes for a given deterministic set (D for DS-RMPC, {0} for stochastic MPC).
pub(crate) fn tubes_for(
    problem: &Problem,
    fb: &FeedbackDesign,
    d_set: &dyn SupportFunction,
    shared: Option<&ScenarioQuantiles>,
) -> Result<Tubes, DesignError> {
    let s = &problem.controller;
    s.tightening.validate("controller.tightening")?;
    let n = fb.phi.nrows();
    // max_{d ∈ D} ‖d‖₂ ≤ ‖(max(|l_i|, |u_i|))_i‖ over the bounding box, by support functions.
    let mut r2 = 0.0;
    for i in 0..n {
        let mut e = nalgebra::DVector::zeros(n);
        e[i] = 1.0;
        let hi = d_set.support(&e).map_err(|e| DesignError::Set {
            context: "bounding box of D".into(),
            cause: e,
        })?;
        let lo = d_set.support(&(-&e)).map_err(|e| DesignError::Set {
            context: "bounding box of D".into(),
            cause: e,
        })?;
        r2 += hi.abs().max(lo.abs()).powi(2);
    }
    Ok(probabilistic_tubes_with(
        &tube_input(problem, fb, d_set, r2.sqrt()),
        &s.tightening,
        shared,
    )?)
}

/// The DS-RMPC specification: back-offs η_i, μ_i, estimator on.
pub(crate) fn spec(t: &Tubes) -> TrackingSpec {
    TrackingSpec {
        kind: ControllerKind::Dsrmpc,
        state_backoff: t.eta.clone(),
        input_backoff: t.mu.clone(),
        state_bar: t.eta_bar.clone(),
        input_bar: t.mu_bar.clone(),
        initial_set: None,
        first_step: false,
        estimate_disturbance: true,
    }
}
