//! DS-RMPC, the controller of the paper: the OCP (17) with the probabilistic tubes of
//! Proposition 2 and (15) for the mixed uncertainty d ∈ D, w ∈ W, the terminal set for
//! tracking of Section 4.3, and the offset-free setpoint shift (20) with an estimator.

use super::TrackingSpec;
use crate::design::{DesignError, FeedbackDesign, Problem, Recursion};
use crate::sets::{MinkowskiSum, SupportFunction};
use crate::tightening::{
    probabilistic_tubes_with, recursive_tubes, scenario_quantiles, RecursiveInput, RecursiveTubes,
    ScenarioQuantiles, TubeInput, Tubes,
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
    let radius = radius_bound(d_set, "D")?;
    Ok(probabilistic_tubes_with(
        &tube_input(problem, fb, d_set, radius),
        &s.tightening,
        shared,
    )?)
}

/// An upper bound of max_{s ∈ S} ‖s‖₂: the norm of (max(|l_i|, |u_i|))_i over the bounding
/// box, by support functions.
fn radius_bound(set: &dyn SupportFunction, name: &str) -> Result<f64, DesignError> {
    let n = set.dim();
    let mut r2 = 0.0;
    for i in 0..n {
        let mut e = nalgebra::DVector::zeros(n);
        e[i] = 1.0;
        let err = |e| DesignError::Set {
            context: format!("bounding box of {name}"),
            cause: e,
        };
        let hi = set.support(&e).map_err(err)?;
        let lo = set.support(&(-&e)).map_err(err)?;
        r2 += hi.abs().max(lo.abs()).powi(2);
    }
    Ok(r2.sqrt())
}

/// Δ, the one-step disturbance set of the recursive tubes (lazy support sums): D ⊕ W, or W
/// alone with `ignores_mismatch` (stochastic MPC, which does not model d).
pub(crate) fn delta_set(
    problem: &Problem,
    ignores_mismatch: bool,
) -> Result<MinkowskiSum<'_>, DesignError> {
    let (sets, context): (Vec<&dyn SupportFunction>, _) = if ignores_mismatch {
        (vec![problem.w.set()], "W")
    } else {
        (vec![&problem.d_set, problem.w.set()], "D ⊕ W")
    };
    MinkowskiSum::new(sets).map_err(|e| DesignError::Set {
        context: context.into(),
        cause: e,
    })
}

/// The recursive back-offs of Section 4.5 for the plain tubes `plain` and Δ = D ⊕ W (W alone
/// with `ignores_mismatch`).
pub(crate) fn recursive(
    problem: &Problem,
    fb: &FeedbackDesign,
    plain: &Tubes,
    ignores_mismatch: bool,
) -> Result<RecursiveTubes, DesignError> {
    let delta = delta_set(problem, ignores_mismatch)?;
    let radius = radius_bound(&delta, if ignores_mismatch { "W" } else { "D ⊕ W" })?;
    let c = &problem.constraints;
    Ok(recursive_tubes(
        plain,
        &RecursiveInput {
            phi: &fb.phi,
            k: &fb.k,
            h: &c.h,
            g: &c.g,
            delta: &delta,
            delta_radius: radius,
            tail_tolerance: problem.controller.tightening.tail_tolerance,
            ignores_mismatch,
        },
    )?)
}

/// The DS-RMPC specification with `recursion`: back-offs η_i, μ_i (or the
/// recursive τ_i with [`Recursion::Recursive`]), estimator on.
pub(crate) fn spec(t: &Tubes, recursion: Recursion, rec: Option<RecursiveTubes>) -> TrackingSpec {
    let (state_backoff, input_backoff, state_bar, input_bar) = match (recursion, &rec) {
        (Recursion::Recursive, Some(r)) => (
            r.eta.clone(),
            r.mu.clone(),
            r.eta_bar.clone(),
            r.mu_bar.clone(),
        ),
        _ => (
            t.eta.clone(),
            t.mu.clone(),
            t.eta_bar.clone(),
            t.mu_bar.clone(),
        ),
    };
    TrackingSpec {
        state_backoff,
        input_backoff,
        state_bar,
        input_bar,
        initial_set: None,
        first_step: false,
        estimate_disturbance: true,
        recursion: rec
            .filter(|_| recursion != Recursion::Plain)
            .map(|r| (recursion, r)),
    }
}
