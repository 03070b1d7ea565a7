//! The design, as JSON (`dsmpc design --json`) and as readable text.

use std::fmt::Write;

use serde_json::{json, Value};

use super::{matrix_json, matrix_text, vector_json, vector_text, vectors_json};
use crate::controller::DsrmpcDesign;
use crate::scenario::{DeterministicSource, Scenario};
use crate::uncertainty::DisturbanceSet;

/// `dsmpc design --json`. Keys `K`, `P`, `spectral_radius`, `D`, `eta`, `eta_d`, `eta_w`, `mu`,
/// `terminal` are an interface; the tubes are arrays over the prediction step i = 0..N+N̂ with
/// one value per constraint row.
pub fn design_json(scenario: &Scenario, d: &DsrmpcDesign) -> Value {
    let pr = &scenario.problem;
    let dset = match &pr.d_set {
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
    };
    let t = &d.tubes;
    json!({
        "scenario": scenario.name,
        "controller": "dsrmpc",
        "K": matrix_json(&d.feedback.k),
        "P": matrix_json(&d.feedback.p),
        "Phi": matrix_json(&d.feedback.phi),
        "spectral_radius": d.feedback.spectral_radius,
        "D": dset,
        "W_second_moment": matrix_json(pr.w.second_moment()),
        "eta": vectors_json(&t.eta),
        "eta_d": vectors_json(&t.eta_d),
        "eta_w": vectors_json(&t.eta_w),
        "mu": vectors_json(&t.mu),
        "mu_d": vectors_json(&t.mu_d),
        "mu_w": vectors_json(&t.mu_w),
        "eta_bar": vector_json(&t.eta_bar),
        "mu_bar": vector_json(&t.mu_bar),
        "eta_bar_d": vector_json(&t.eta_bar_d),
        "eta_bar_w": vector_json(&t.eta_bar_w),
        "mu_bar_d": vector_json(&t.mu_bar_d),
        "mu_bar_w": vector_json(&t.mu_bar_w),
        "tightening": {
            "method": pr.controller.tightening.method,
            "samples": t.samples,
            "discarded": t.discarded,
            "beta": pr.controller.tightening.beta,
            "exact_steps": t.exact_steps,
            "tail_steps": t.tail_steps,
        },
        "target": {
            "M_x": matrix_json(d.target().mx()),
            "M_u": matrix_json(d.target().mu()),
            "N_theta": matrix_json(d.target().n_theta()),
        },
        "T": matrix_json(&d.offset_weight),
        "unconstrained_gain": matrix_json(&d.unconstrained_gain),
        "offset_gain": matrix_json(&d.offset_gain),
        "terminal": {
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
        },
        "qp": {
            "variables": d.qp.n_variables(),
            "constraints": d.qp.n_constraints(),
            "H": matrix_json(&d.qp.hessian),
            "F": matrix_json(&d.qp.f),
            "A": matrix_json(&d.qp.a),
            "b0": vector_json(&d.qp.b0),
            "E": matrix_json(&d.qp.e),
        },
    })
}

/// The design as readable text.
pub fn design_text(scenario: &Scenario, d: &DsrmpcDesign) -> String {
    let pr = &scenario.problem;
    let mut s = String::new();
    let _ = writeln!(s, "scenario: {}", scenario.name);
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
    let _ = writeln!(s, "\n== Uncertainty ==");
    match &pr.d_set {
        DisturbanceSet::Box(b) => {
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
        }
        DisturbanceSet::Polytope(p) => {
            let _ = writeln!(s, "D: polytope with {} rows", p.n_constraints());
        }
    }
    let _ = writeln!(s, "E[w w'] =\n{}", matrix_text(pr.w.second_moment()));
    let t = &d.tubes;
    let _ = writeln!(s, "\n== Tubes (Proposition 2, (15)) ==");
    let _ = writeln!(
        s,
        "method: {:?}, samples S = {}, discarded per row = {:?}, beta = {:e}",
        pr.controller.tightening.method, t.samples, t.discarded, pr.controller.tightening.beta
    );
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
    let _ = writeln!(s, "\n== OCP (17) as a QP ==");
    let _ = writeln!(
        s,
        "{} variables (c_0..c_{{N-1}}, theta_tilde), {} inequality rows",
        d.qp.n_variables(),
        d.qp.n_constraints()
    );
    s
}
