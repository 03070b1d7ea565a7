//! Nominal tracking MPC: the same OCP without any tightening and without disturbance
//! estimation — the baseline for cost and time.

use nalgebra::DVector;

use super::TrackingSpec;
use crate::design::Problem;

/// The nominal specification: zero back-offs.
pub(crate) fn spec(problem: &Problem) -> TrackingSpec {
    let s = &problem.controller;
    let steps = s.horizon + s.terminal.terminal_horizon + 1;
    let r = problem.constraints.h.nrows();
    let q = problem.constraints.g.nrows();
    TrackingSpec {
        state_backoff: vec![DVector::zeros(r); steps],
        input_backoff: vec![DVector::zeros(q); steps],
        state_bar: DVector::zeros(r),
        input_bar: DVector::zeros(q),
        initial_set: None,
        first_step: false,
        estimate_disturbance: false,
        recursion: None,
    }
}
