//! The design, as JSON (`dsmpc design --json`) and as readable text.

use std::fmt::Write;

use serde_json::{json, Value};

use super::{matrix_json, matrix_text, vector_json, vector_text, vectors_json};
use crate::controller::{Certificate, ControllerKind, TrackingDesign};
use crate::display::Num;
use crate::scenario::{DeterministicSource, Scenario};
use crate::tightening::RpiSet;
use crate::uncertainty::{DisturbanceSet, SecondMomentAccuracy};

/// The RPI set as JSON: `{"s", "alpha", "M", "H", "h", "exact_h", "representation",
/// "generators": {"G", "block_A", "block_b", "scale", "weights"} or null, "generator_reason",
/// "bounding_box": {"lower", "upper"}}`; in the generator form E = {Σ_i G_i ξ_i : block_A ξ_i ≤
/// block_b}, G = [G_0, …, G_{s−1}], and H, h are empty.
pub fn rpi_json(e: &RpiSet) -> Value {
    json!({
        "s": e.s,
        "alpha": e.alpha,
        "M": e.m,
        "H": matrix_json(&e.h_mat),
        "h": vector_json(&e.h_vec),
        "exact_h": e.exact_h,
        "representation": e.representation.name(),
        "generators": e.generators.as_ref().map(|g| json!({
            "G": matrix_json(&g.matrix),
            "block_A": matrix_json(&g.block_a),
            "block_b": vector_json(&g.block_b),
            "scale": vector_json(&g.scale),
            "weights": g.n_weights(),
        })),
        "generator_reason": e.generator_reason,
        "bounding_box": {
            "lower": vector_json(e.bounding_box.lower()),
            "upper": vector_json(e.bounding_box.upper()),
        },
    })
}

/// The terminal set: `{"constraints": {"H", "h"}, "n_star", ...}`.
fn terminal_json(d: &TrackingDesign) -> Value {
    json!({
        "constraints": {
            "H": matrix_json(&d.terminal.a),
            "h": vector_json(&d.terminal.b),
            "variables": "(z_N, theta_tilde)",
        },
        "rows": d.terminal.a.nrows(),
        "rows_before_reduction": d.terminal.rows_before_reduction,
        "n_star": d.terminal.n_star,
        "n_hat": d.terminal.n_hat,
        "lambda": d.terminal.lambda,
    })
}

/// The condensed QP's data.
fn qp_json(d: &TrackingDesign) -> Value {
    json!({
        "variables": d.qp.n_variables(),
        "constraints": d.qp.n_constraints(),
        "H": matrix_json(&d.qp.hessian),
        "F": matrix_json(&d.qp.f),
        "A": matrix_json(&d.qp.a),
        "b0": vector_json(&d.qp.b0),
        "E": matrix_json(&d.qp.e),
    })
}

/// One controller's offline quantities as JSON (back-offs per step, terminal set, QP).
pub fn controller_json(d: &TrackingDesign) -> Value {
    let mut v = json!({
        "kind": d.name,
        "state_backoff": vectors_json(&d.state_backoff),
        "input_backoff": vectors_json(&d.input_backoff),
        "state_backoff_bar": vector_json(&d.state_bar),
        "input_backoff_bar": vector_json(&d.input_bar),
        "first_step_constraint": d.first_step,
        "z0_free": d.c_offset > 0,
        "offset_gain": matrix_json(&d.offset_gain),
        "unconstrained_gain": matrix_json(&d.unconstrained_gain),
        "terminal": terminal_json(d),
        "admissible_setpoints": admissible_json(d),
        "qp": qp_json(d),
        "design_seconds": serde_json::to_value(&d.timings).unwrap_or(Value::Null),
        "lp": serde_json::to_value(d.timings.lp).unwrap_or(Value::Null),
        "guarantees": serde_json::to_value(d.guarantees()).unwrap_or(Value::Null),
    });
    if let Some(e) = &d.rpi {
        v["rpi"] = rpi_json(e);
    }
    if let Some(r) = d.recursion {
        v["recursion"] = Value::from(r.name());
    }
    let region = d.region_enforcement();
    if region != crate::controller::RegionEnforcement::NoRegion {
        v["region"] = json!({
            "enforcement": region.name(),
            "statement": region.statement(),
        });
    }
    if let Some(t) = &d.recursive_tubes {
        v["recursive_tubes"] = json!({
            "tau": vectors_json(&t.eta),
            "mu": vectors_json(&t.mu),
            "step_support_state": vectors_json(&t.step_x),
            "step_support_input": vectors_json(&t.step_u),
            "tau_bar": vector_json(&t.eta_bar),
            "mu_bar": vector_json(&t.mu_bar),
            "floor_state": vector_json(&t.eta_floor),
            "floor_input": vector_json(&t.mu_floor),
            "exact_steps": t.exact_steps,
            "delta": if t.ignores_mismatch { "W" } else { "D + W" },
        });
    }
    if let Some(Certificate {
        offset: off,
        terminal: ct,
    }) = &d.certificate
    {
        v["certificate"] = json!({
            "offset": off,
            "variables": "(c'_0, ..., c'_{N-1}, theta_tilde') after the plan",
            "terminal": {
                "H": matrix_json(&ct.a),
                "h": vector_json(&ct.b),
                "rows": ct.a.nrows(),
                "n_star": ct.n_star,
            },
            "ridge": crate::controller::CERTIFICATE_RIDGE,
        });
    }
    v
}

/// The qualification of a promise for every w ∈ W when W comes from data with a bound ε_W on
/// P[w ∉ W] (`uncertainty.stochastic.outside_probability`): " with probability >= 1 − T·ε_W
/// per run", T = `simulation.steps`; empty when W is sure.
pub fn w_premise_text(scenario: &Scenario) -> String {
    match scenario.problem.w.outside_probability() {
        None => String::new(),
        Some(eps) => {
            let t = scenario.simulation.steps;
            format!(
                " with probability >= 1 - T*eps_W = 1 - {t} x {eps:.3e} = {:.4} per run (W from data: P[w outside W] <= eps_W, uncertainty.stochastic.outside_probability; T = simulation.steps)",
                scenario.problem.w.inside_probability(t)
            )
        }
    }
}

/// The recursion of a DS-RMPC design (Section 4.5) as text: what it guarantees (qualified by
/// `w_premise`, [`w_premise_text`]), the recursive back-offs τ_i and μ_i with what one realized
/// step adds, and the certificate's size.
fn recursion_text(d: &TrackingDesign, w_premise: &str) -> String {
    let mut s = String::new();
    let Some(r) = d.recursion else {
        return s;
    };
    let what = match r {
        crate::design::Recursion::Plain => {
            "plain (Proposition 2): not recursively feasible; an infeasible OCP uses the fallback policy"
        }
        crate::design::Recursion::Recursive => {
            "recursive (Section 4.5, Kouvaritakis et al. 2010 Thm. 3): the back-offs below replace eta_i, mu_i; the shifted plan stays feasible for every d in D, w in W"
        }
        crate::design::Recursion::FirstStep
            if d.recursive_tubes.as_ref().is_some_and(|t| t.ignores_mismatch) =>
        {
            "first_step (Lorenzen et al. 2017, w alone): the plan keeps eta_i, mu_i; a certificate plan from z_1 meets the recursive back-offs below from every point of z_1 + W"
        }
        crate::design::Recursion::FirstStep => {
            "first_step: the plan keeps eta_i, mu_i; a certificate plan from z_1 meets the recursive back-offs below from every point of z_1 + D + W"
        }
    };
    let qualified = if r == crate::design::Recursion::Plain {
        ""
    } else {
        w_premise
    };
    let _ = writeln!(s, "recursion: {what}{qualified}");
    if let Some(t) = &d.recursive_tubes {
        let _ = writeln!(
            s,
            "  {:>3}  {:<28} {:<28} {:<28}",
            "i", "tau_i", "mu_i", "sigma_Delta(Phi'^i h_j)"
        );
        for i in 0..t.eta.len() {
            let _ = writeln!(
                s,
                "  {:>3}  {:<28} {:<28} {:<28}",
                i,
                vector_text(&t.eta[i]),
                vector_text(&t.mu[i]),
                vector_text(&t.step_x[i])
            );
        }
        let _ = writeln!(
            s,
            "  tau_bar = {}, mu_bar = {} (bounds of the growing tail beyond step {})",
            vector_text(&t.eta_bar),
            vector_text(&t.mu_bar),
            t.exact_steps
        );
    }
    if let Some(Certificate {
        offset: off,
        terminal: ct,
    }) = &d.certificate
    {
        let _ = writeln!(
            s,
            "  certificate: {} variables from y[{off}], its terminal set N* = {}, {} rows; ridge {:e}",
            d.qp.n_variables() - off,
            ct.n_star,
            ct.a.nrows(),
            crate::controller::CERTIFICATE_RIDGE
        );
    }
    s
}

/// `dsmpc design --json`: the DS-RMPC design at the top level (keys `K`, `P`,
/// `spectral_radius`, `D`, `eta`, `eta_d`, `eta_w`, `mu`, `terminal` are an interface; the tubes
/// are arrays over the prediction step i = 0..N+N̂ with one value per constraint row), robust
/// tube MPC's `rpi` and `robust_tightening`, and every controller under `controllers`. A
/// robust tube MPC among `skipped` is reported as `rtmpc_status`, with the E and tightening
/// its skip record holds (the report computes nothing).
pub fn design_json(
    scenario: &Scenario,
    designs: &[&TrackingDesign],
    skipped: &[crate::study::Skipped],
) -> Value {
    let mut ctrls = serde_json::Map::new();
    for d in designs {
        ctrls.insert(d.name.clone(), controller_json(d));
    }
    let main = designs
        .iter()
        .find(|d| d.kind == Some(ControllerKind::Dsrmpc))
        .or(designs.first());
    let mut v = match main {
        Some(d) => dsrmpc_json(scenario, d),
        None => json!({ "scenario": scenario.name }),
    };
    if let Some(rt) = designs
        .iter()
        .find(|d| d.kind == Some(ControllerKind::Rtmpc))
    {
        if let Some(e) = &rt.rpi {
            v["rpi"] = rpi_json(e);
        }
        v["robust_tightening"] = json!({
            "state": vector_json(&rt.state_bar),
            "input": vector_json(&rt.input_bar),
        });
    }
    if let Some(rt) = skipped.iter().find(|s| s.kind == ControllerKind::Rtmpc) {
        v["rtmpc_status"] = Value::from(rt.explained());
        // E and its tightening are still shown: they are why the controller cannot run.
        if let (None, Some(t)) = (v.get("rpi"), &rt.tube) {
            v["rpi"] = rpi_json(&t.rpi);
            v["robust_tightening"] = json!({
                "state": vector_json(&t.state),
                "input": vector_json(&t.input),
            });
        }
    }
    v["controllers"] = Value::Object(ctrls);
    if let Some(eps) = scenario.problem.w.outside_probability() {
        let t = scenario.simulation.steps;
        v["w_outside_probability"] = json!({
            "eps_w": eps,
            "steps": t,
            "robust_promise_probability": scenario.problem.w.inside_probability(t),
        });
    }
    v
}

/// DS-RMPC's offline quantities as JSON: the feedback, D and E[ww'], the tubes and their
/// parts, the target calculator, the terminal set and the QP.
fn dsrmpc_json(scenario: &Scenario, d: &TrackingDesign) -> Value {
    let pr = &scenario.problem;
    let dset = d_set_json(scenario);
    let zero: Vec<nalgebra::DVector<f64>> = vec![];
    let zb = nalgebra::DVector::<f64>::zeros(0);
    let t = TubeParts::of(d, &zero, &zb);
    let (moment_exact, moment_margin, moment_beta, moment_samples) =
        match pr.w.second_moment_accuracy() {
            SecondMomentAccuracy::Exact => (true, 0.0, None, 0),
            SecondMomentAccuracy::Estimated {
                samples,
                delta,
                beta,
                ..
            } => (false, delta, Some(beta), samples),
        };
    json!({
        "scenario": scenario.name,
        "controller": d.name,
        "state_rows": state_rows_json(&pr.constraints),
        "K": matrix_json(&d.feedback.k),
        "P": matrix_json(&d.feedback.p),
        "Phi": matrix_json(&d.feedback.phi),
        "spectral_radius": d.feedback.spectral_radius,
        "D": dset,
        "W_second_moment": matrix_json(pr.w.second_moment()),
        // Whether E[ww'] is exact; if not, the Chebyshev tubes use W_second_moment + margin·I,
        // an upper bound with probability 1 − beta.
        "W_second_moment_exact": moment_exact,
        "W_second_moment_margin": moment_margin,
        "W_second_moment_beta": moment_beta,
        "W_second_moment_samples": moment_samples,
        "eta": vectors_json(&d.state_backoff),
        "eta_d": vectors_json(t.eta_d),
        "eta_w": vectors_json(t.eta_w),
        "mu": vectors_json(&d.input_backoff),
        "mu_d": vectors_json(t.mu_d),
        "mu_w": vectors_json(t.mu_w),
        "eta_bar": vector_json(&d.state_bar),
        "mu_bar": vector_json(&d.input_bar),
        "eta_bar_d": vector_json(t.eta_bar_d),
        "eta_bar_w": vector_json(t.eta_bar_w),
        "mu_bar_d": vector_json(t.mu_bar_d),
        "mu_bar_w": vector_json(t.mu_bar_w),
        "eta_w_raw": d.tubes.as_ref().map(|t| vectors_json(&t.eta_w_raw)),
        "mu_w_raw": d.tubes.as_ref().map(|t| vectors_json(&t.mu_w_raw)),
        "tightening": {
            "method": pr.controller.tightening.method,
            "samples": t.samples,
            "discarded": t.discarded,
            "beta": pr.controller.tightening.beta,
            "exact_steps": t.exact_steps,
            "tail_steps": t.tail_steps,
            "source": d.tubes.as_ref().map(|t| t.source.name()),
            "sampled_steps": d.tubes.as_ref().map(|t| t.sampled_steps),
        },
        "target": {
            "M_x": matrix_json(d.target().mx()),
            "M_u": matrix_json(d.target().mu()),
            "N_theta": matrix_json(d.target().n_theta()),
        },
        "T": matrix_json(&d.offset_weight),
        "unconstrained_gain": matrix_json(&d.unconstrained_gain),
        "offset_gain": matrix_json(&d.offset_gain),
        "terminal": terminal_json(d),
        "admissible_setpoints": admissible_json(d),
        "qp": qp_json(d),
    })
}

/// The deterministic disturbance set D as JSON: a box with where it came from, or a polytope.
fn d_set_json(scenario: &Scenario) -> Value {
    match &scenario.problem.d_set {
        DisturbanceSet::Box(b) => json!({
            "lower": vector_json(b.lower()),
            "upper": vector_json(b.upper()),
            "source": match scenario.d_source {
                DeterministicSource::Zero => "zero",
                DeterministicSource::Box => "box",
                DeterministicSource::Polytope => "polytope",
                DeterministicSource::FromMismatch(_) => "from_mismatch",
            },
        }),
        DisturbanceSet::Polytope(p) => json!({
            "H": matrix_json(p.a()),
            "h": vector_json(p.b()),
            "source": "polytope",
        }),
    }
}

/// The state rows as JSON: name, normal, bound, ε, whether hard and whether of the operating
/// region.
fn state_rows_json(c: &crate::design::Constraints) -> Vec<Value> {
    (0..c.h.nrows())
        .map(|j| {
            json!({
                "name": c.state_row_name(j),
                "h": vector_json(&c.h.row(j).transpose()),
                "f": c.f[j],
                "epsilon": c.eps_x[j],
                "hard": c.eps_x[j] == 0.0,
                "region": j >= c.given_rows(),
            })
        })
        .collect()
}

/// The parts of the probabilistic tubes that [`dsrmpc_json`] reports: those of the design's
/// tubes, or empty ones (and zero counts) without tubes.
struct TubeParts<'a> {
    /// η's part from D per step.
    eta_d: &'a [nalgebra::DVector<f64>],
    /// η's part from w per step.
    eta_w: &'a [nalgebra::DVector<f64>],
    /// μ's part from D per step.
    mu_d: &'a [nalgebra::DVector<f64>],
    /// μ's part from w per step.
    mu_w: &'a [nalgebra::DVector<f64>],
    /// η̄'s part from D.
    eta_bar_d: &'a nalgebra::DVector<f64>,
    /// η̄'s part from w.
    eta_bar_w: &'a nalgebra::DVector<f64>,
    /// μ̄'s part from D.
    mu_bar_d: &'a nalgebra::DVector<f64>,
    /// μ̄'s part from w.
    mu_bar_w: &'a nalgebra::DVector<f64>,
    /// The number of samples of the tightening.
    samples: usize,
    /// The samples discarded per row.
    discarded: Vec<usize>,
    /// The steps computed exactly.
    exact_steps: usize,
    /// The step at which the tails are bounded.
    tail_steps: usize,
}

impl<'a> TubeParts<'a> {
    /// The parts of `d`'s tubes; without tubes, `zero` and `zb` (empty) stand for them.
    fn of(
        d: &'a TrackingDesign,
        zero: &'a [nalgebra::DVector<f64>],
        zb: &'a nalgebra::DVector<f64>,
    ) -> Self {
        match &d.tubes {
            Some(t) => TubeParts {
                eta_d: &t.eta_d,
                eta_w: &t.eta_w,
                mu_d: &t.mu_d,
                mu_w: &t.mu_w,
                eta_bar_d: &t.eta_bar_d,
                eta_bar_w: &t.eta_bar_w,
                mu_bar_d: &t.mu_bar_d,
                mu_bar_w: &t.mu_bar_w,
                samples: t.samples,
                discarded: t.discarded.clone(),
                exact_steps: t.exact_steps,
                tail_steps: t.tail_steps,
            },
            None => TubeParts {
                eta_d: zero,
                eta_w: zero,
                mu_d: zero,
                mu_w: zero,
                eta_bar_d: zb,
                eta_bar_w: zb,
                mu_bar_d: zb,
                mu_bar_w: zb,
                samples: 0,
                discarded: vec![],
                exact_steps: 0,
                tail_steps: 0,
            },
        }
    }
}

/// `{"lower": [...], "upper": [...]}` of [`TrackingDesign::admissible_setpoints`] (null for an
/// unbounded side).
fn admissible_json(d: &TrackingDesign) -> Value {
    let side = |v: &[f64]| -> Value {
        Value::Array(
            v.iter()
                .map(|x| {
                    serde_json::Number::from_f64(*x)
                        .map(Value::Number)
                        .unwrap_or(Value::Null)
                })
                .collect(),
        )
    };
    json!({
        "lower": side(&d.admissible_setpoints.lower),
        "upper": side(&d.admissible_setpoints.upper),
    })
}

/// The designs as readable text: DS-RMPC in full, then what differs for the others.
pub fn design_text(scenario: &Scenario, designs: &[&TrackingDesign], notes: &[String]) -> String {
    let mut s = String::new();
    if let Some(d) = designs
        .iter()
        .find(|d| d.kind == Some(ControllerKind::Dsrmpc))
    {
        s.push_str(&dsrmpc_text(scenario, d));
    }
    for d in designs
        .iter()
        .filter(|d| d.kind != Some(ControllerKind::Dsrmpc))
    {
        push_other_design_text(&mut s, scenario, d);
    }
    let _ = writeln!(s, "\n{}", timings_text(designs));
    for n in notes {
        let _ = writeln!(s, "\n{n}");
    }
    s
}

/// Appends the section of a design other than DS-RMPC: its own tube gain (robust tube MPC),
/// its tightening, the recursion, the terminal set, the QP and the admissible setpoints.
fn push_other_design_text(s: &mut String, scenario: &Scenario, d: &TrackingDesign) {
    let _ = writeln!(s, "\n== {} ({}) ==", d.label, d.name);
    if d.kind == Some(ControllerKind::Rtmpc) {
        if let Some(f) = &scenario.problem.controller.tube_feedback {
            push_tube_gain_text(s, scenario, d, f);
        }
    }
    push_tightening_text(s, scenario, d);
    if d.first_step {
        let _ = writeln!(
            s,
            "first-step constraint: on (robust one-step feasibility of the shifted plan)"
        );
    }
    s.push_str(&recursion_text(d, &w_premise_text(scenario)));
    s.push_str(&region_text(d));
    s.push_str(&guarantees_text(d));
    let _ = writeln!(
        s,
        "terminal set: N* = {}, {} rows; QP: {} variables, {} rows",
        d.terminal.n_star,
        d.terminal.a.nrows(),
        d.qp.n_variables(),
        d.qp.n_constraints()
    );
    let a = &d.admissible_setpoints;
    let ranges: Vec<String> = scenario
        .output_names
        .iter()
        .zip(a.lower.iter().zip(&a.upper))
        .map(|(name, (lo, hi))| {
            format!(
                "{} in [{:.4}, {:.4}]",
                crate::display::OneLine(name),
                crate::display::Num(*lo),
                crate::display::Num(*hi)
            )
        })
        .collect();
    let _ = writeln!(
        s,
        "admissible setpoints after tightening (steady states in the terminal set's rows): {}",
        ranges.join(", ")
    );
}

/// Appends robust tube MPC's own tube gain `f` (controller.rtmpc.feedback): how it was chosen,
/// K, ρ(Φ) and the largest tightening ratio.
fn push_tube_gain_text(
    s: &mut String,
    scenario: &Scenario,
    d: &TrackingDesign,
    f: &crate::design::Feedback,
) {
    let how = match f {
        crate::design::Feedback::Named(crate::design::FeedbackName::MinTightening) => {
            "min_tightening (Nelder-Mead from the LQR gain)"
        }
        crate::design::Feedback::Named(crate::design::FeedbackName::Lqr) => "lqr",
        crate::design::Feedback::Matrix(_) => "given",
    };
    let _ = writeln!(
        s,
        "own tube gain (controller.rtmpc.feedback = {how}): K = {}, spectral radius of Phi {:.6}, largest tightening ratio {:.4} (support of E or KE over the bound)",
        fmt_matrix_inline(&d.feedback.k),
        d.feedback.spectral_radius,
        crate::tube_gain::tightening_ratio(&scenario.problem, &d.feedback.k)
    );
}

/// Appends a design's tightening: the RPI set E and its supports (with robust tube MPC's
/// promise), the tubes for D + W or for w alone, or none.
fn push_tightening_text(s: &mut String, scenario: &Scenario, d: &TrackingDesign) {
    if let Some(e) = &d.rpi {
        push_rpi_text(s, scenario, d, e);
    } else if let (true, Some(t)) = (d.kind.is_some_and(ControllerKind::is_dsrmpc), &d.tubes) {
        let _ = writeln!(
            s,
            "tubes for D + W (those of dsrmpc): eta_1 = {}, eta_bar = {}, mu_1 = {}, mu_bar = {}",
            vector_text(&t.eta[1]),
            vector_text(&t.eta_bar),
            vector_text(&t.mu[1]),
            vector_text(&t.mu_bar)
        );
    } else if let Some(t) = &d.tubes {
        let _ = writeln!(
            s,
            "tubes for w alone: eta_1 = {}, eta_bar = {}, mu_1 = {}, mu_bar = {}",
            vector_text(&t.eta[1]),
            vector_text(&t.eta_bar),
            vector_text(&t.mu[1]),
            vector_text(&t.mu_bar)
        );
    } else {
        let _ = writeln!(s, "no tightening");
    }
}

/// Appends the RPI set `e` of design `d`: its form, bounding box and supports, and for robust
/// tube MPC its promise.
fn push_rpi_text(s: &mut String, scenario: &Scenario, d: &TrackingDesign, e: &RpiSet) {
    let form = match &e.generators {
        Some(g) => format!(
            "generator form, exact: {} weights xi replace z_0 in the QP, with {} rows; {}",
            g.n_weights(),
            g.n_rows(),
            e.generator_reason.as_deref().unwrap_or("")
        ),
        None => format!(
            "{} rows, {}",
            e.h_mat.nrows(),
            if e.exact_h {
                "exact H-representation"
            } else {
                "invariant outer template"
            }
        ),
    };
    let _ = writeln!(
        s,
        "RPI set E (Rakovic et al. 2005): s = {}, alpha = {:.3e}, M(s) = {:.4}, {form}",
        e.s, e.alpha, e.m,
    );
    let _ = writeln!(
        s,
        "  bounding box: lower = {}, upper = {}",
        vector_text(e.bounding_box.lower()),
        vector_text(e.bounding_box.upper())
    );
    let _ = writeln!(
        s,
        "  robust tightening: support of E along state rows = {}, of KE along input rows = {}",
        vector_text(&d.state_bar),
        vector_text(&d.input_bar)
    );
    if d.kind == Some(ControllerKind::Rtmpc) {
        let _ = writeln!(
            s,
            "promise: no state constraint violated at any k >= 1, for every d in D and w in W{}",
            w_premise_text(scenario)
        );
    }
}

/// Where each design's time went, in milliseconds, and the process's LP counters.
fn timings_text(designs: &[&TrackingDesign]) -> String {
    let mut s = String::from("== Design time (ms) ==\n");
    let _ = writeln!(
        s,
        "{:<8} {:>9} {:>10} {:>8} {:>12} {:>13} {:>8} {:>9}",
        "", "feedback", "tightening", "checks", "terminal N*", "terminal red.", "QP", "total"
    );
    for d in designs {
        let t = &d.timings;
        let _ = writeln!(
            s,
            "{:<8} {:>9.2} {:>10.2} {:>8.2} {:>12.2} {:>13.2} {:>8.2} {:>9.2}",
            d.name,
            t.feedback * 1e3,
            t.tightening * 1e3,
            t.checks * 1e3,
            t.terminal_n_star * 1e3,
            t.terminal_reduction * 1e3,
            t.qp * 1e3,
            t.total * 1e3
        );
    }
    let sharing: Vec<&str> = designs
        .iter()
        .filter(|d| d.timings.shared_samples > 0.0)
        .map(|d| d.name.as_str())
        .collect();
    if let Some(d) = designs.iter().find(|d| d.timings.shared_samples > 0.0) {
        let _ = writeln!(
            s,
            "scenario samples drawn once for {}: {:.2} ms (not in their rows)",
            sharing.join(" and "),
            d.timings.shared_samples * 1e3
        );
    }
    // The designs' own LPs, not the process's (which would depend on whatever else ran).
    let lp = designs
        .iter()
        .fold(crate::sets::LpStatistics::default(), |a, d| {
            a.plus(d.timings.lp)
        });
    let _ = write!(
        s,
        "LPs solved by these designs: {} ({} simplex pivots, {} fell back to Clarabel)",
        lp.solved, lp.pivots, lp.fallbacks
    );
    s
}

/// DS-RMPC's design as readable text: the feedback, the uncertainty, and with tubes the tubes,
/// the target calculator, the terminal set, the recursion and the QP.
fn dsrmpc_text(scenario: &Scenario, d: &TrackingDesign) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "scenario: {}", scenario.name);
    push_feedback_text(&mut s, d);
    push_uncertainty_text(&mut s, scenario);
    let Some(t) = &d.tubes else {
        return s;
    };
    push_tubes_text(&mut s, scenario, d, t);
    push_offline_text(&mut s, scenario, d);
    s
}

/// Appends the feedback section: K, P and ρ(Φ).
fn push_feedback_text(s: &mut String, d: &TrackingDesign) {
    let _ = writeln!(s, "\n== Feedback (u = K x, Phi = A + B K) ==");
    let _ = writeln!(s, "K =\n{}", matrix_text(&d.feedback.k));
    let _ = writeln!(
        s,
        "P (P - Phi'P Phi = Q + K'RK) =\n{}",
        matrix_text(&d.feedback.p)
    );
    let _ = writeln!(
        s,
        "spectral radius of Phi: {:.6}",
        d.feedback.spectral_radius
    );
}

/// Appends the uncertainty section: D (and the operating region it comes from), E[ww'] and
/// how exact it is, and W's outside probability when W comes from data.
fn push_uncertainty_text(s: &mut String, scenario: &Scenario) {
    let pr = &scenario.problem;
    let _ = writeln!(s, "\n== Uncertainty ==");
    match &pr.d_set {
        DisturbanceSet::Box(b) => push_d_box_text(s, scenario, b),
        DisturbanceSet::Polytope(p) => {
            let _ = writeln!(s, "D: polytope with {} rows", p.n_constraints());
        }
    }
    let _ = writeln!(s, "E[w w'] =\n{}", matrix_text(pr.w.second_moment()));
    let _ = match pr.w.second_moment_accuracy() {
        SecondMomentAccuracy::Exact => writeln!(s, "  (exact)"),
        SecondMomentAccuracy::Estimated {
            samples,
            delta,
            beta,
            radius,
        } => writeln!(
            s,
            // Four digits: δ and R are printed to be read, the JSON has them in full.
            "  (Monte Carlo, {samples} samples; E[w w'] <= this + {delta:.3e} I with probability >= 1 - {} (matrix Hoeffding, |w| <= {radius:.4e}); the Chebyshev tubes use the bound)",
            Num(beta),
        ),
    };
    if let Some(eps) = pr.w.outside_probability() {
        let _ = writeln!(
            s,
            "W from data: P[w outside W] <= eps_W = {eps:.3e} \
                (uncertainty.stochastic.outside_probability); the promises for every w in W (robust \
                tube MPC's constraints, recursive feasibility) hold with probability >= 1 - T*eps_W \
                = {:.4} per run of T = {} steps (union bound)",
            pr.w.inside_probability(scenario.simulation.steps),
            scenario.simulation.steps
        );
    }
}

/// Appends the box D `b`: where it came from and its bounds, and the operating region when it
/// is derived from the mismatch bound.
fn push_d_box_text(s: &mut String, scenario: &Scenario, b: &crate::sets::BoxSet) {
    let pr = &scenario.problem;
    let how = match &scenario.d_source {
        DeterministicSource::FromMismatch(_) => {
            "derived from the mismatch bound over the operating region (interval arithmetic)"
        }
        DeterministicSource::Zero => "D = {0}",
        _ => "given as a box",
    };
    let _ = writeln!(s, "D: box, {how}");
    let _ = writeln!(s, "  lower = {}", vector_text(b.lower()));
    let _ = writeln!(s, "  upper = {}", vector_text(b.upper()));
    if let DeterministicSource::FromMismatch(m) = &scenario.d_source {
        let _ = writeln!(
            s,
            "  operating region: states {} .. {}, inputs {} .. {}; U inside it and x0 inside it (checked at load); its {} rows are the hard state rows {}..{} of every OCP, below",
            vector_text(m.state_region.lower()),
            vector_text(m.state_region.upper()),
            vector_text(m.input_region.lower()),
            vector_text(m.input_region.upper()),
            pr.constraints.region_rows,
            pr.constraints.given_rows(),
            pr.constraints.h.nrows() - 1
        );
    }
}

/// Appends the tubes section: how the tubes were computed, the state rows, and the table of
/// eta_d, eta_w and mu per step with the bars.
fn push_tubes_text(
    s: &mut String,
    scenario: &Scenario,
    d: &TrackingDesign,
    t: &crate::tightening::Tubes,
) {
    let pr = &scenario.problem;
    let _ = writeln!(s, "\n== DS-RMPC tubes (Proposition 2, (15)) ==");
    if t.source == crate::uncertainty::TighteningSource::Blocks {
        let _ = writeln!(
            s,
            "method: blocks of the {} measured samples of w (uncertainty.stochastic.tightening = \
                \"blocks\"): step i's eta_w is an order statistic of floor({}/i) sums over disjoint \
                blocks, an upper bound of the true quantile with confidence 1 - beta per row and \
                step, beta = {:e}, for any law of independent w; steps 1..={} from the blocks (step \
                1 discards {:?} per row), later ones add the sure bound over W",
            t.samples, t.samples, pr.controller.tightening.beta, t.sampled_steps, t.discarded
        );
    } else {
        let _ = writeln!(
            s,
            "method: {:?}, samples S = {}, discarded per row = {:?}, beta = {:e}",
            pr.controller.tightening.method, t.samples, t.discarded, pr.controller.tightening.beta
        );
    }
    let _ = writeln!(
        s,
        "state rows (one entry per row in eta): {}",
        state_rows_text(pr)
    );
    s.push_str(&region_text(d));
    let _ = writeln!(
        s,
        "{:>4}  {:>34}  {:>34}  {:>24}",
        "i", "eta_d", "eta_w", "mu"
    );
    for i in 0..t.eta.len() {
        let _ = writeln!(
            s,
            "{:>4}  {:>34}  {:>34}  {:>24}",
            i,
            vector_text(&t.eta_d[i]),
            vector_text(&t.eta_w[i]),
            vector_text(&t.mu[i])
        );
    }
    let _ = writeln!(
        s,
        " bar  {:>34}  {:>34}  {:>24}",
        vector_text(&t.eta_bar_d),
        vector_text(&t.eta_bar_w),
        vector_text(&t.mu_bar)
    );
    let _ = writeln!(
        s,
        "(eta_bar, mu_bar bound every step i >= {}; tails bounded at step {})",
        t.exact_steps, t.tail_steps
    );
}

/// Appends the target calculator, the terminal set, the recursion (when not plain) and the QP.
fn push_offline_text(s: &mut String, scenario: &Scenario, d: &TrackingDesign) {
    let _ = writeln!(s, "\n== Target calculator (8) ==");
    let _ = writeln!(s, "M_x =\n{}", matrix_text(d.target().mx()));
    let _ = writeln!(s, "M_u =\n{}", matrix_text(d.target().mu()));
    let _ = writeln!(s, "offset weight T =\n{}", matrix_text(&d.offset_weight));
    let _ = writeln!(
        s,
        "setpoint shift (20): s = s_des - G_off d_hat, G_off =\n{}",
        matrix_text(&d.offset_gain)
    );
    let _ = writeln!(s, "\n== Terminal set for tracking Z_f^e (Section 4.3) ==");
    let _ = writeln!(
        s,
        "N_hat = {}, N* = {} (Gilbert-Tan), lambda = {}, rows = {} ({} before redundancy removal)",
        d.terminal.n_hat,
        d.terminal.n_star,
        d.terminal.lambda,
        d.terminal.a.nrows(),
        d.terminal.rows_before_reduction
    );
    if d.recursion
        .is_some_and(|r| r != crate::design::Recursion::Plain)
    {
        let _ = writeln!(s, "\n== Recursive feasibility (Section 4.5) ==");
        s.push_str(&recursion_text(d, &w_premise_text(scenario)));
    }
    let _ = writeln!(s, "\n== DS-RMPC OCP (17) as a QP ==");
    let _ = writeln!(
        s,
        "{} variables (c_0..c_{{N-1}}, theta_tilde), {} inequality rows",
        d.qp.n_variables(),
        d.qp.n_constraints()
    );
}

/// The state rows by name, with ε (or "hard" for ε = 0, whose back-off is the worst case).
fn state_rows_text(pr: &crate::design::Problem) -> String {
    let c = &pr.constraints;
    (0..c.h.nrows())
        .map(|j| {
            let e = c.eps_x[j];
            if e == 0.0 {
                format!("{j}: {} (hard)", c.state_row_name(j))
            } else {
                format!("{j}: {} (epsilon {})", c.state_row_name(j), Num(e))
            }
        })
        .collect::<Vec<_>>()
        .join("; ")
}

/// The promises the controller's family declares ([`crate::controller::Guarantee`]), one
/// line: what `dsmpc verify` tests.
fn guarantees_text(d: &TrackingDesign) -> String {
    use crate::controller::{Coverage, Guarantee};
    let covers = |c: Coverage| match c {
        Coverage::MismatchAndNoise => "for every d in D and w in W",
        Coverage::NoiseOnly => "for w in W when D = {0}",
    };
    let items: Vec<String> = d
        .guarantees()
        .iter()
        .map(|g| match *g {
            Guarantee::RobustStateConstraints => {
                "robust state constraints for every d in D and w in W".to_string()
            }
            Guarantee::ChanceConstraints { covers: c } => {
                format!("chance constraints {}", covers(c))
            }
            Guarantee::RecursiveFeasibility { covers: c } => {
                format!("recursive feasibility {}", covers(c))
            }
        })
        .collect();
    if items.is_empty() {
        return "guarantees: none declared\n".into();
    }
    format!(
        "guarantees (dsmpc verify tests each): {}\n",
        items.join("; ")
    )
}

/// What the design guarantees about the operating region of D, one line (empty without one).
fn region_text(d: &TrackingDesign) -> String {
    let r = d.region_enforcement();
    if r == crate::controller::RegionEnforcement::NoRegion {
        return String::new();
    }
    format!("operating region of D: {}: {}\n", r.name(), r.statement())
}

/// `[[a, b], [c, d]]`, rows as [`super::vector_text`] writes them.
fn fmt_matrix_inline(m: &nalgebra::DMatrix<f64>) -> String {
    let rows: Vec<String> = m
        .row_iter()
        .map(|r| super::vector_text(&r.transpose()))
        .collect();
    format!("[{}]", rows.join(", "))
}
