//! Section 4.5: the guarantees of the two recursion options, checked constraint by constraint on
//! the shipped scenario where the plain tubes lose feasibility (`scenarios/dcdc_recursive.toml`).
//!
//! Along closed loops of the model x⁺ = A x + B u + δ with δ drawn from the vertices and the
//! interior of Δ = D ⊕ W:
//! - `tightening = "recursive"`: the shifted optimal plan (c_1, …, c_{N−1}, ũ − Kx̃; θ̃) satisfies
//!   every row of the next QP, for every vertex δ of Δ;
//! - `first_step_constraint = true`: the certificate (c', θ̃') with its own shift as the next
//!   certificate satisfies every row of the next QP, for every vertex δ of Δ;
//! - the plain design, on the same states, does run into infeasible QPs (so the scenario shows
//!   what the options are for).

mod common;

use std::sync::Arc;

use nalgebra::DVector;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use dsmpc::controller::{ControllerKind, TrackingDesign};
use dsmpc::scenario::Scenario;
use dsmpc::sets::{solve_lp, LpOutcome};

fn scenario() -> Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_recursive.toml");
    Scenario::from_file(std::path::Path::new(path)).unwrap()
}

/// The corners of the box D ⊕ W (both are boxes here).
fn delta_vertices(s: &Scenario) -> (DVector<f64>, DVector<f64>, Vec<DVector<f64>>) {
    common::delta::delta_box(s)
}

/// The plan (c_0..c_{N−1}, θ̃) starting at `off` in y, shifted by one step: c_1..c_{N−1}, then
/// the mode-2 offset ũ − K x̃, and θ̃ unchanged.
fn shifted(d: &TrackingDesign, y: &DVector<f64>, off: usize) -> DVector<f64> {
    let m = d.feedback.k.nrows();
    let nh = d.horizon;
    let nt = d.target().dim();
    let theta = y.rows(off + nh * m, nt).into_owned();
    let xs = d.target().mx() * &theta;
    let us = d.target().mu() * &theta;
    let tail = &us - &d.feedback.k * &xs;
    let mut out = DVector::zeros(nh * m + nt);
    out.rows_mut(0, (nh - 1) * m)
        .copy_from(&y.rows(off + m, (nh - 1) * m));
    out.rows_mut((nh - 1) * m, m).copy_from(&tail);
    out.rows_mut(nh * m, nt).copy_from(&theta);
    out
}

/// The largest violation of the QP's rows at state x by y, relative to 1 + |b|.
fn worst_row(d: &TrackingDesign, x: &DVector<f64>, theta: &DVector<f64>, y: &DVector<f64>) -> f64 {
    let mut p = DVector::zeros(x.len() + theta.len());
    p.rows_mut(0, x.len()).copy_from(x);
    p.rows_mut(x.len(), theta.len()).copy_from(theta);
    let mut q = DVector::zeros(d.qp.n_variables());
    let mut b = DVector::zeros(d.qp.n_constraints());
    d.qp.online_data(&p, &mut q, &mut b);
    let r = &d.qp.a * y - &b;
    (0..b.len())
        .map(|i| r[i] / (1.0 + b[i].abs()))
        .fold(f64::NEG_INFINITY, f64::max)
}

#[test]
fn recursive_tubes_keep_the_shifted_plan_feasible_for_every_vertex_of_delta() {
    let s = scenario();
    let d = Arc::new(TrackingDesign::new(&s.problem, ControllerKind::DsrmpcRecursive).unwrap());
    assert!(d.certificate.is_none());
    let (_, _, verts) = delta_vertices(&s);
    let m = s.problem.model.n_inputs();
    let mut worst = f64::NEG_INFINITY;
    let (feasible, infeasible) = common::delta::closed_loops(&s, &d, 20, 2.7, |x, y, theta| {
        let u = &d.feedback.k * x + y.rows(d.c_offset, m);
        let next = shifted(&d, y, d.c_offset);
        for v in &verts {
            let xn = s.problem.model.a() * x + s.problem.model.b() * &u + v;
            worst = worst.max(worst_row(&d, &xn, theta, &next));
        }
    });
    assert_eq!(infeasible, 0, "the recursive OCP lost feasibility");
    assert!(feasible == 800);
    assert!(worst <= 1e-9, "a shifted plan violates a row by {worst:e}");
}

#[test]
fn first_step_certificate_is_a_feasible_next_plan_for_every_vertex_of_delta() {
    let s = scenario();
    let d = Arc::new(TrackingDesign::new(&s.problem, ControllerKind::DsrmpcFirstStep).unwrap());
    let off = d.certificate.as_ref().expect("a certificate block").offset;
    let (_, _, verts) = delta_vertices(&s);
    let m = s.problem.model.n_inputs();
    let nc = d.qp.n_variables() - off;
    let mut worst = f64::NEG_INFINITY;
    let (feasible, infeasible) = common::delta::closed_loops(&s, &d, 20, 2.7, |x, y, theta| {
        let u = &d.feedback.k * x + y.rows(d.c_offset, m);
        // Next plan: the certificate; next certificate: its shift.
        let mut next = DVector::zeros(d.qp.n_variables());
        next.rows_mut(0, nc).copy_from(&y.rows(off, nc));
        next.rows_mut(off, nc).copy_from(&shifted(&d, y, off));
        for v in &verts {
            let xn = s.problem.model.a() * x + s.problem.model.b() * &u + v;
            worst = worst.max(worst_row(&d, &xn, theta, &next));
        }
    });
    assert_eq!(infeasible, 0, "the first-step OCP lost feasibility");
    assert!(feasible == 800);
    assert!(worst <= 1e-9, "a certificate violates a row by {worst:e}");
}

#[test]
fn plain_tubes_lose_feasibility_on_this_scenario() {
    let s = scenario();
    let d = Arc::new(TrackingDesign::new(&s.problem, ControllerKind::Dsrmpc).unwrap());
    let (feasible, infeasible) = common::delta::closed_loops(&s, &d, 20, 2.7, |_, _, _| {});
    assert!(feasible > 0);
    assert!(infeasible > 0, "the plain OCP never became infeasible");
}

/// The recursive terminal set shifts into itself: from every extreme point (z, θ̃) found by LPs
/// in random directions, (x̃ + Φ(z − x̃) + Φ^N δ, θ̃) is in the set again for every vertex δ of Δ
/// (the terminal rows of the shifted plan, Section 4.5).
#[test]
fn recursive_terminal_set_shifts_into_itself() {
    let s = scenario();
    let (_, _, verts) = delta_vertices(&s);
    for kind in [
        ControllerKind::DsrmpcRecursive,
        ControllerKind::DsrmpcFirstStep,
    ] {
        let d = TrackingDesign::new(&s.problem, kind).unwrap();
        let t = match kind {
            ControllerKind::DsrmpcRecursive => d.terminal.clone(),
            _ => d.certificate.clone().unwrap().terminal,
        };
        let n = d.feedback.phi.nrows();
        let nt = d.target().dim();
        let phi_n = d.feedback.phi.pow(d.horizon as u32);
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut worst = f64::NEG_INFINITY;
        for _ in 0..300 {
            let c = DVector::from_fn(n + nt, |_, _| rng.random::<f64>() - 0.5);
            let LpOutcome::Optimal { x: zt, .. } = solve_lp(&c, &t.a, &t.b).unwrap() else {
                panic!("the terminal set is bounded and nonempty");
            };
            let z = zt.rows(0, n).into_owned();
            let theta = zt.rows(n, nt).into_owned();
            let xs = d.target().mx() * &theta;
            for v in &verts {
                let zn = &xs + &d.feedback.phi * (&z - &xs) + &phi_n * v;
                let mut p = DVector::zeros(n + nt);
                p.rows_mut(0, n).copy_from(&zn);
                p.rows_mut(n, nt).copy_from(&theta);
                let r = &t.a * &p - &t.b;
                for i in 0..r.len() {
                    worst = worst.max(r[i] / (1.0 + t.b[i].abs()));
                }
            }
        }
        assert!(
            worst <= 1e-9,
            "{kind:?}: a shifted terminal point leaves the set by {worst:e}"
        );
    }
}

/// The scenario options select the same designs as the named variants.
#[test]
fn dsrmpc_options_select_the_variants() {
    let base = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/dcdc_recursive.toml"
    ))
    .unwrap();
    for (option, kind) in [
        (
            "tightening = \"recursive\"",
            ControllerKind::DsrmpcRecursive,
        ),
        (
            "first_step_constraint = true",
            ControllerKind::DsrmpcFirstStep,
        ),
    ] {
        let text = base.replace(
            "[simulation]",
            &format!("[controller.dsrmpc]\n{option}\n\n[simulation]"),
        );
        let s = Scenario::from_toml_str(&text, "options").unwrap();
        let by_option = TrackingDesign::new(&s.problem, ControllerKind::Dsrmpc).unwrap();
        let by_name = TrackingDesign::new(&s.problem, kind).unwrap();
        assert_eq!(by_option.recursion, by_name.recursion, "{option}");
        assert_eq!(by_option.qp.a, by_name.qp.a, "{option}");
        assert_eq!(by_option.qp.b0, by_name.qp.b0, "{option}");
        assert_eq!(by_option.qp.hessian, by_name.qp.hessian, "{option}");
    }
}

/// The largest violation, over the rows of the plain terminal set Z_f = {A_f y ≤ b_f},
/// y = (z, θ̃), of the image under the mode-2 step (z, θ̃) ↦ (x̃ + Φ(z − x̃), θ̃), x̃ = M_x θ̃:
/// max over Z_f of a_r T y − b_r, one LP per row (issue 23 item 3). ≤ 0 means Z_f maps into
/// itself.
fn terminal_invariance_excess(d: &TrackingDesign) -> (f64, usize) {
    let tf = &d.terminal;
    let n = d.feedback.phi.nrows();
    let nt = d.target().dim();
    let mx = d.target().mx();
    let mut t = nalgebra::DMatrix::<f64>::identity(n + nt, n + nt);
    t.view_mut((0, 0), (n, n)).copy_from(&d.feedback.phi);
    let ix = nalgebra::DMatrix::<f64>::identity(n, n) - &d.feedback.phi;
    t.view_mut((0, n), (n, nt)).copy_from(&(ix * mx));
    let mut worst = (f64::NEG_INFINITY, 0);
    for r in 0..tf.a.nrows() {
        let c: DVector<f64> = -(tf.a.row(r) * &t).transpose();
        match solve_lp(&c, &tf.a, &tf.b).unwrap() {
            LpOutcome::Optimal { value, .. } => {
                let excess = -value - tf.b[r];
                if excess > worst.0 {
                    worst = (excess, r);
                }
            }
            other => panic!("row {r}: {other:?}"),
        }
    }
    worst
}

/// Issue 23 item 3: on dcdc_recursive.toml the scenario quantiles are not monotone (μ_6 =
/// 0.12937 > μ_7 = 0.12821, η^w 0.1693 at i = 4 and 0.1678 at i = 5), and with the raw
/// quantiles the plain Z_f was exceeded by 5.8e-3 on row u0 at j = 1 of its own LP. The back-offs
/// are now running maxima: they never decrease, the raw quantiles are kept beside them, and
/// the plain terminal set maps into itself.
#[test]
fn plain_back_offs_are_monotone_and_the_terminal_set_is_invariant() {
    let s = scenario();
    for kind in [ControllerKind::Dsrmpc, ControllerKind::Smpc] {
        let d = TrackingDesign::new(&s.problem, kind).unwrap();
        let t = d.tubes.as_ref().unwrap();
        // The raw quantiles do dip here (the finding), so the test exercises the fix.
        if kind == ControllerKind::Dsrmpc {
            let dips = (2..t.mu_w_raw.len())
                .filter(|&i| {
                    (0..t.mu_w_raw[i].len()).any(|j| t.mu_w_raw[i][j] < t.mu_w_raw[i - 1][j])
                })
                .count();
            assert!(
                dips > 0,
                "the raw input quantiles no longer dip on this scenario"
            );
        }
        for i in 2..t.eta.len() {
            for j in 0..t.eta[i].len() {
                assert!(
                    t.eta[i][j] >= t.eta[i - 1][j],
                    "{kind:?} eta row {j} step {i}"
                );
                assert_eq!(t.eta[i][j], t.eta_d[i][j] + t.eta_w[i][j]);
                assert!(t.eta_w[i][j] >= t.eta_w_raw[i][j]);
            }
        }
        for i in 1..t.mu.len() {
            for j in 0..t.mu[i].len() {
                assert!(t.mu[i][j] >= t.mu[i - 1][j], "{kind:?} mu row {j} step {i}");
            }
        }
        let last = t.eta.len() - 1;
        assert!((0..t.eta_bar.len()).all(|j| t.eta_bar[j] >= t.eta[last][j]));
        assert!((0..t.mu_bar.len()).all(|j| t.mu_bar[j] >= t.mu[last][j]));
        let (excess, row) = terminal_invariance_excess(&d);
        assert!(
            excess <= 1e-9,
            "{kind:?}: the plain terminal set is exceeded by {excess:e} on its row {row}"
        );
    }
}

/// dcdc_recursive.toml without mismatch (D = {0}, the plant is the model) and the setpoint 3.2
/// above the chance constraint x2 <= 2.8 (issue 23, items 4 and 6): the plan presses against the
/// constraint at every step.
fn no_mismatch_above_the_constraint() -> Scenario {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/dcdc_recursive.toml"
    ))
    .unwrap();
    let start = text.find("[plant]").unwrap();
    let end = text.find("[uncertainty.stochastic]").unwrap();
    let text = format!("{}{}", &text[..start], &text[end..])
        .replace("value = [2.7]", "value = [3.2]")
        .replace(
            r#"controllers = ["dsrmpc", "dsrmpc_recursive", "dsrmpc_first_step"]"#,
            r#"controllers = ["dsrmpc", "smpc"]"#,
        );
    let s = Scenario::from_toml_str(&text, "no_mismatch").unwrap();
    assert_eq!(s.problem.d_set.bounding_box().unwrap().upper().amax(), 0.0);
    s
}

/// Stochastic MPC as Lorenzen et al. (2017): its certificate, a plan from z_1 meeting the
/// recursive back-offs for Δ = W, is a feasible next plan from every vertex of W.
#[test]
fn smpc_certificate_is_a_feasible_next_plan_for_every_vertex_of_w() {
    let s = no_mismatch_above_the_constraint();
    let d = Arc::new(TrackingDesign::new(&s.problem, ControllerKind::Smpc).unwrap());
    let off = d.certificate.as_ref().expect("a certificate block").offset;
    assert!(d.recursive_tubes.as_ref().unwrap().ignores_mismatch);
    let (_, _, verts) = delta_vertices(&s);
    let m = s.problem.model.n_inputs();
    let nc = d.qp.n_variables() - off;
    let mut worst = f64::NEG_INFINITY;
    let (feasible, infeasible) = common::delta::closed_loops(&s, &d, 20, 3.2, |x, y, theta| {
        let u = &d.feedback.k * x + y.rows(d.c_offset, m);
        let mut next = DVector::zeros(d.qp.n_variables());
        next.rows_mut(0, nc).copy_from(&y.rows(off, nc));
        next.rows_mut(off, nc).copy_from(&shifted(&d, y, off));
        for v in &verts {
            let xn = s.problem.model.a() * x + s.problem.model.b() * &u + v;
            worst = worst.max(worst_row(&d, &xn, theta, &next));
        }
    });
    assert_eq!(infeasible, 0, "stochastic MPC lost feasibility");
    assert_eq!(feasible, 800);
    assert!(worst <= 1e-9, "a certificate violates a row by {worst:e}");
}

/// The Monte Carlo case of issue 23 item 6: 2000 realizations of 40 steps. The one-candidate
/// check stochastic MPC had before gave 1440 infeasible steps; the plain DS-RMPC tubes (no
/// recursion) show the case is hard.
#[test]
fn smpc_is_recursively_feasible_without_mismatch() {
    let mut s = no_mismatch_above_the_constraint();
    s.simulation.runs = 2000;
    let names = ["dsrmpc".to_string(), "smpc".to_string()];
    let study = dsmpc::study::Study::builder(&s)
        .controllers(&names.iter().map(|n| n.parse().unwrap()).collect::<Vec<_>>())
        .run()
        .unwrap();
    let infeasible = |c: &str| {
        study
            .statistics
            .iter()
            .find(|(n, _)| n == c)
            .map(|(_, st)| st.infeasible_steps)
            .unwrap()
    };
    assert_eq!(infeasible("smpc"), 0);
    assert!(infeasible("dsrmpc") > 1000, "{}", infeasible("dsrmpc"));
}

/// The terminal set of every shipped scenario and every controller with constant mode-2
/// back-offs maps into itself under the mode-2 step. Regression (issue 24, #7): Gilbert–Tan's
/// test ran on rows with the back-offs η̄ as their right-hand sides instead of f − η̄; for
/// nominal MPC (η̄ = 0) the base set was the single point 0, every test passed at t = 0, and
/// N* was 0 whatever the system. On masses.toml the nominal terminal set was then exceeded by
/// 0.57 on its row 304 (not invariant), and the other controllers' N* was found for the
/// wrong set (43 on DC-DC, now 1, with the same 12 rows left after the redundancy removal).
#[test]
fn every_shipped_terminal_set_maps_into_itself() {
    let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios");
    let mut checked = 0;
    for name in [
        "dcdc.toml",
        "dcdc_paper.toml",
        "dcdc_recursive.toml",
        "dcdc_small_d.toml",
        "dcdc_tight_d.toml",
        "masses.toml",
        "tube_n3.toml",
    ] {
        let s = Scenario::from_file(&std::path::Path::new(dir).join(name)).unwrap();
        for kind in [
            ControllerKind::Nominal,
            ControllerKind::Dsrmpc,
            ControllerKind::Smpc,
        ] {
            let d = match TrackingDesign::new(&s.problem, kind) {
                Ok(d) => d,
                Err(e) if e.is_not_applicable() => continue,
                Err(e) => panic!("{name} {kind:?}: {e}"),
            };
            let (excess, row) = terminal_invariance_excess(&d);
            let scale = d.terminal.b.amax();
            assert!(
                excess <= 1e-9 * scale,
                "{name} {kind:?}: the terminal set (N* = {}) is exceeded by {excess:e} on its row {row}",
                d.terminal.n_star
            );
            checked += 1;
        }
    }
    assert!(checked >= 18, "only {checked} designs checked");
}
