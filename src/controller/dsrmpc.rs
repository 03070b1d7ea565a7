//! DS-RMPC, the controller of the paper: the OCP (17) with the probabilistic tubes of
//! Proposition 2 and (15) for the mixed uncertainty d ∈ D, w ∈ W, the terminal set for
//! tracking of Section 4.3, and the offset-free setpoint shift (20) with an estimator.

use super::tracking::{ControllerKind, TrackingSpec};
use crate::design::{DesignError, FeedbackDesign, Problem};
use crate::sets::SupportFunction;
use crate::tightening::{probabilistic_tubes, TubeInput, Tubes};

/// The tubes η_i = η_i^d + η_i^w and μ_i for D and W.
pub(crate) fn tubes(problem: &Problem, fb: &FeedbackDesign) -> Result<Tubes, DesignError> {
    tubes_for(problem, fb, &problem.d_set as &dyn SupportFunction)
}

/// The tubes for a given deterministic set (D for DS-RMPC, {0} for stochastic MPC).
pub(crate) fn tubes_for(
    problem: &Problem,
    fb: &FeedbackDesign,
    d_set: &dyn SupportFunction,
) -> Result<Tubes, DesignError> {
    let s = &problem.controller;
    let c = &problem.constraints;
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
    Ok(probabilistic_tubes(
        &TubeInput {
            phi: &fb.phi,
            k: &fb.k,
            h: &c.h,
            eps_x: &c.eps_x,
            g: &c.g,
            eps_u: c.eps_u,
            d_set,
            d_radius: r2.sqrt(),
            w: &problem.w,
            exact_steps: s.horizon + s.terminal.terminal_horizon,
        },
        &s.tightening,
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
