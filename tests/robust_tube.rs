//! Robust tube MPC's tightening on a case worked out by hand.
//!
//! x⁺ = 0.9 x + u + d + w, K = −0.4 (so Φ = 0.5), D = [−0.5, 0.5], W = U[−0.5, 0.5]: Δ = [−1, 1],
//! F_∞ = [−2, 2]. Raković's α(s) = 0.5^s and E = (1 − α)⁻¹ ⊕_{i<s} 0.5^i Δ = [−2, 2] exactly.
//! With x ≤ 3 and |u| ≤ 2: X ⊖ E = {x ≤ 1}, U ⊖ KE = {|v| ≤ 2 − 0.8}.

mod common;

use dsmpc::controller::{ControllerKind, TrackingDesign};
use dsmpc::scenario::Scenario;

const SCALAR: &str = r#"
name = "scalar"
[model]
A = [[0.9]]
B = [[1.0]]
C = [[1.0]]
[uncertainty.deterministic]
lower = [-0.5]
upper = [0.5]
[uncertainty.stochastic]
distribution = "uniform"
lower = [-0.5]
upper = [0.5]
[[constraints.state]]
h = [1.0]
f = 3.0
epsilon = 0.1
[constraints.input]
G = [[1.0], [-1.0]]
g = [2.0, 2.0]
epsilon = 0.1
[controller]
horizon = 3
Q = [[1.0]]
R = [[1.0]]
feedback = [[-0.4]]
rpi_epsilon = 1e-6
[simulation]
x0 = [0.0]
steps = 5
runs = 1
"#;

#[test]
fn tightened_sets_match_the_definitions() {
    let s = Scenario::from_toml_str(SCALAR, "scalar").unwrap();
    let d = TrackingDesign::new(&s.problem, ControllerKind::Rtmpc).unwrap();
    let e = d.rpi.as_ref().unwrap();
    // Stopping rule: the smallest s with 0.5^s <= ε/(ε + M(s)), M(s) = 2(1 − 0.5^s).
    let rule = |s: i32| {
        let a = 0.5f64.powi(s);
        a <= 1e-6 / (1e-6 + 2.0 * (1.0 - a))
    };
    assert!(rule(e.s as i32) && !rule(e.s as i32 - 1), "s = {}", e.s);
    assert!((e.alpha - 0.5f64.powi(e.s as i32)).abs() < 1e-15);
    assert!((e.m - 2.0 * (1.0 - 0.5f64.powi(e.s as i32))).abs() < 1e-12);
    assert!((e.bounding_box.lower()[0] + 2.0).abs() < 1e-7);
    assert!((e.bounding_box.upper()[0] - 2.0).abs() < 1e-7);
    // X ⊖ E and U ⊖ KE.
    assert!((d.state_bar[0] - 2.0).abs() < 1e-7, "{}", d.state_bar[0]);
    assert!((d.input_bar[0] - 0.8).abs() < 1e-7 && (d.input_bar[1] - 0.8).abs() < 1e-7);
    // The same back-off at every prediction step (robust tubes do not depend on i).
    assert!(d
        .state_backoff
        .iter()
        .skip(1)
        .all(|b| (b[0] - 2.0).abs() < 1e-7));
    // The QP's initial-state rows are E's H-representation: x − z_0 ∈ [−2, 2].
    assert!(d.c_offset == 1);
}

#[test]
fn design_json_reports_rpi_and_robust_tightening() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_small_d.toml");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
        .args(["design", "--json", path])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in ["s", "alpha", "M", "H", "h", "bounding_box"] {
        assert!(v["rpi"].get(k).is_some(), "rpi.{k}");
    }
    assert!(v["rpi"]["bounding_box"]["lower"].is_array());
    // The two chance rows, then the operating region's four hard rows.
    assert_eq!(v["robust_tightening"]["state"].as_array().unwrap().len(), 6);
    assert_eq!(v["robust_tightening"]["input"].as_array().unwrap().len(), 2);
    for c in ["dsrmpc", "rtmpc", "smpc", "nominal"] {
        assert!(v["controllers"].get(c).is_some(), "controllers.{c}");
    }
}

#[test]
fn design_says_plainly_when_robust_tubes_leave_no_room() {
    // The shipped scenario without robust tube MPC's own gain: the LQR gain's E leaves no room.
    let text = dsmpc::scenario::DEFAULT_SCENARIO.replace(
        "[controller.rtmpc]           # robust tube MPC's own gain: with the LQR gain, E reaches x1 = 2.12 > 2\nfeedback = \"min_tightening\"",
        "",
    );
    assert_ne!(text, dsmpc::scenario::DEFAULT_SCENARIO, "test setup");
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let file = dir.join("dcdc_lqr_tube.toml");
    std::fs::write(&file, text).unwrap();
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
        .arg("design")
        .arg(&file)
        .output()
        .unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("rtmpc not designed") && s.contains("no room"),
        "{s}"
    );
    // The shipped scenario: its own gain, printed with the tightening ratio it reaches.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
        .args(["design", "--controller", "rtmpc"])
        .output()
        .unwrap();
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{s}");
    assert!(
        s.contains("own tube gain (controller.rtmpc.feedback = min_tightening"),
        "{s}"
    );
}

fn scenario_file(name: &str) -> Scenario {
    let path = format!("{}/scenarios/{name}", env!("CARGO_MANIFEST_DIR"));
    Scenario::from_file(std::path::Path::new(&path)).unwrap()
}

/// Issue 8, item 4: for n ≥ 3 a half-space template of E may not become invariant; `auto` then
/// keeps E in generator form, which is exact, so robust tube MPC exists for every n.
#[test]
fn generator_form_when_the_template_fails_n3() {
    use dsmpc::design::DesignError;
    use dsmpc::tightening::{RpiError, RpiRepresentation};
    let mut s = scenario_file("tube_n3.toml");
    s.problem.controller.rpi.representation = RpiRepresentation::Halfspaces;
    let err = TrackingDesign::new(&s.problem, ControllerKind::Rtmpc).unwrap_err();
    assert!(
        matches!(err, DesignError::Rpi(RpiError::NotInvariant { .. })),
        "{err}"
    );
    assert!(err.to_string().contains("generators"), "{err}");

    s.problem.controller.rpi.representation = RpiRepresentation::Auto;
    let d = TrackingDesign::new(&s.problem, ControllerKind::Rtmpc).unwrap();
    let e = d.rpi.as_ref().unwrap();
    assert_eq!(e.representation, RpiRepresentation::Generators);
    assert!(e
        .generator_reason
        .as_deref()
        .unwrap()
        .contains("did not become invariant"));
    let g = e.generators.as_ref().unwrap();
    let (n, m) = (3, 1);
    assert_eq!(g.n_weights(), e.s * n);
    // The weights replace z_0: y = (ξ, c_0..c_{N-1}, θ̃), and Ξ's rows (a box: 2n) per block.
    assert_eq!(d.c_offset, e.s * n);
    let nt = d.target().dim();
    assert_eq!(d.qp.n_variables(), e.s * n + d.horizon * m + nt);
    // The tightening is E's exact support.
    use dsmpc::sets::SupportFunction;
    let c = &s.problem.constraints;
    for j in 0..c.h.nrows() {
        let exact = e.support_exact(&c.h.row(j).transpose()).unwrap();
        assert!(
            (d.state_bar[j] - exact).abs() <= 1e-12 * (1.0 + exact),
            "row {j}"
        );
        assert_eq!(e.support(&c.h.row(j).transpose()).unwrap(), exact);
    }
    // Closed loop on the true plant (d = p_k ∈ D): the state constraints hold at every step of
    // every realization, and every OCP is feasible.
    s.simulation.runs = 8;
    let study = dsmpc::study::Study::builder(&s)
        .controllers(&[dsmpc::controller::ControllerKind::Rtmpc])
        .run()
        .unwrap();
    let (_, st) = &study.statistics[0];
    assert_eq!(st.infeasible_steps, 0);
    assert_eq!(st.input_violations, 0);
    for (k, r) in st.violation_rate_any.iter().enumerate().skip(1) {
        assert_eq!(*r, 0.0, "step {k}");
    }
}

/// In 2-D both representations are exact: the generator form gives the same tightening and,
/// up to its ridge, the same closed loop as the half-space form.
#[test]
fn generator_form_matches_halfspaces_in_2d() {
    use dsmpc::controller::{Controller, TrackingMpc};
    use dsmpc::tightening::RpiRepresentation;
    use std::sync::Arc;
    let mut s = scenario_file("dcdc_small_d.toml");
    let h = TrackingDesign::new(&s.problem, ControllerKind::Rtmpc).unwrap();
    assert_eq!(
        h.rpi.as_ref().unwrap().representation,
        RpiRepresentation::Halfspaces
    );
    s.problem.controller.rpi.representation = RpiRepresentation::Generators;
    let g = TrackingDesign::new(&s.problem, ControllerKind::Rtmpc).unwrap();
    assert!(g.rpi.as_ref().unwrap().generators.is_some());
    for (a, b) in h.state_bar.iter().zip(g.state_bar.iter()) {
        assert!((a - b).abs() <= 1e-7 * (1.0 + a.abs()), "{a} vs {b}");
    }
    for (a, b) in h.input_bar.iter().zip(g.input_bar.iter()) {
        assert!((a - b).abs() <= 1e-7 * (1.0 + a.abs()), "{a} vs {b}");
    }
    // Same first input from a grid of states inside the feasible region.
    let mut ch = TrackingMpc::new(Arc::new(h)).unwrap();
    let mut cg = TrackingMpc::new(Arc::new(g)).unwrap();
    let sp = nalgebra::DVector::from_element(1, 0.0);
    let (mut uh, mut ug) = (nalgebra::DVector::zeros(1), nalgebra::DVector::zeros(1));
    let mut compared = 0;
    for x1 in [-0.5, 0.0, 0.5, 1.0] {
        for x2 in [-1.0, 0.0, 1.0, 2.0] {
            let x = nalgebra::DVector::from_vec(vec![x1, x2]);
            ch.reset(&x).expect("reset");
            cg.reset(&x).expect("reset");
            let rh = ch.step(&x, &sp, &mut uh).unwrap();
            let rg = cg.step(&x, &sp, &mut ug).unwrap();
            assert_eq!(rh.qp_status, rg.qp_status, "x = {x}");
            if rh.qp_status == dsmpc::qp::QpStatus::Solved {
                // Measured: at most 1.1e-7; the ridge (1e-6 relative) bounds the difference.
                assert!(
                    (uh[0] - ug[0]).abs() <= 1e-6 * (1.0 + uh[0].abs()),
                    "x = {x}: {uh} vs {ug}"
                );
                compared += 1;
            }
        }
    }
    assert!(compared >= 8, "{compared}");
}

/// The nominal trajectory robust tube MPC plans from: at every optimal step x_k − z_0 ∈ E
/// (the tube's defining constraint), the simulator records z_0, and the statistics average it
/// (`mean_nominal_state`, which the phase plot centres the tube on). The other controllers
/// have no nominal state of their own.
#[test]
fn the_nominal_trajectory_is_recorded_and_inside_the_tube() {
    use dsmpc::controller::{Controller, TrackingMpc};
    use dsmpc::sim::{disturbance_sequence, simulate};
    use std::sync::Arc;
    let scenario = Scenario::default_dcdc().unwrap();
    let pr = &scenario.problem;
    let d = Arc::new(TrackingDesign::new(pr, ControllerKind::Rtmpc).unwrap());
    let e = d.rpi.as_ref().expect("E");
    assert!(e.generators.is_none(), "DC-DC's E is in half-space form");
    let mut checked = 0;
    for r in 0..5u64 {
        let mut c = TrackingMpc::new(d.clone()).unwrap();
        let ws = disturbance_sequence(
            &pr.w,
            scenario.simulation.seed,
            r,
            scenario.simulation.steps,
        );
        let real = simulate(
            &mut c,
            &scenario.plant,
            pr.model.c(),
            pr.model.d(),
            &scenario.simulation,
            &ws,
        )
        .unwrap();
        let z = real.nominal.as_ref().expect("rtmpc records z_0");
        for k in 0..real.inputs.ncols() {
            if real.fallback[k] {
                assert!(z[(0, k)].is_nan());
                continue;
            }
            let err = real.states.column(k) - z.column(k);
            let slack = &e.h_vec - &e.h_mat * &err;
            assert!(
                slack.min() > -1e-7,
                "run {r} step {k}: x − z_0 ∉ E by {}",
                -slack.min()
            );
            checked += 1;
        }
        assert!(c.nominal_state().is_some());
        // x_0 = [2.5, 2.8] is far outside X ⊖ E, so the plan starts elsewhere (and z_0 is not
        // a copy of x_k).
        assert!(
            (real.states.column(0) - z.column(0)).amax() > 0.1,
            "z_0 = x_0"
        );
    }
    assert!(checked > 100, "{checked}");
    let dsr = Arc::new(TrackingDesign::new(pr, ControllerKind::Dsrmpc).unwrap());
    let mut c = TrackingMpc::new(dsr).unwrap();
    let ws = disturbance_sequence(&pr.w, 0, 0, 5);
    let mut sim = scenario.simulation.clone();
    sim.steps = 5;
    let real = simulate(
        &mut c,
        &scenario.plant,
        pr.model.c(),
        pr.model.d(),
        &sim,
        &ws,
    )
    .unwrap();
    assert!(real.nominal.is_none() && c.nominal_state().is_none());
    // The statistic: defined for rtmpc only, one z_0 per step k < T.
    let mut s = scenario.clone();
    s.simulation.runs = 8;
    let study = dsmpc::study::Study::builder(&s).run().unwrap();
    for (name, st) in &study.statistics {
        if name == "rtmpc" {
            assert_eq!(st.mean_nominal_state.len(), s.simulation.steps);
            assert!(st
                .mean_nominal_state
                .iter()
                .flatten()
                .all(|v| v.is_finite()));
        } else {
            assert!(st.mean_nominal_state.is_empty(), "{name}");
        }
    }
}

/// The shipped scenario with robust tube MPC's own gain replaced by `feedback`.
fn dcdc_with_tube_gain(feedback: &str, extra_controller_key: &str) -> std::path::PathBuf {
    let text = dsmpc::scenario::DEFAULT_SCENARIO.replacen(
        "feedback = \"min_tightening\"",
        &format!("feedback = {feedback}"),
        1,
    );
    let text = text.replacen(
        "feedback = \"lqr\"",
        &format!("feedback = \"lqr\"\n{extra_controller_key}"),
        1,
    );
    assert_ne!(text, dsmpc::scenario::DEFAULT_SCENARIO, "test setup");
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR"));
    let tag: String = format!("{feedback}{extra_controller_key}")
        .chars()
        .map(|c| if c.is_ascii_alphanumeric() { c } else { '_' })
        .collect();
    let file = dir.join(format!("dcdc_tube_{tag}.toml"));
    std::fs::write(&file, text).unwrap();
    file
}

/// Issue 24 #11 and #13: robust tube MPC with a slow or unstable own gain. `feedback =
/// [[0.0, 0.0]]` (Φ = A, ρ = 0.978) once printed nothing in 400 s, `rpi_epsilon = 0.1` took
/// 62 s to say "no room", a non-stabilizing gain's message was printed twice and glued to the
/// next and named `controller.feedback`, and a study without --controller exited 2.
#[test]
fn slow_or_unstable_tube_gains_are_answered_at_once_and_once() {
    let design = |file: &std::path::Path, extra: &[&str]| {
        let o = common::dsmpc_within(
            &[
                &["design".as_ref(), file.as_os_str()],
                &extra.iter().map(|s| s.as_ref()).collect::<Vec<_>>()[..],
            ]
            .concat(),
            std::time::Duration::from_secs(60),
        );
        o.expect("the design did not end within 60 s")
    };
    for (feedback, extra) in [("[[0.0, 0.0]]", ""), ("[[0.0, 0.0]]", "rpi_epsilon = 0.1")] {
        let f = dcdc_with_tube_gain(feedback, extra);
        let (code, err) = design(&f, &["--controller", "rtmpc"]);
        assert_eq!(code, Some(2), "{feedback} {extra}: {err}");
        assert!(
            err.contains("leaves no room") && err.contains("s = "),
            "{err}"
        );
        // E's table against the constraints, then the error once, on its own line.
        assert_eq!(err.matches("leaves no room").count(), 1, "{err}");
        assert!(
            err.lines().last().unwrap().starts_with("error: the tube E"),
            "{err}"
        );
        // Among the others, robust tube MPC is skipped with that reason.
        let (code, err) = design(&f, &[]);
        assert_eq!(code, Some(0), "{err}");
    }
    let f = dcdc_with_tube_gain("[[1.0, 1.0]]", "");
    let (code, err) = design(&f, &["--controller", "rtmpc"]);
    assert_eq!(code, Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(
        err.starts_with("error: controller.rtmpc.feedback: "),
        "{err}"
    );
    let o = common::dsmpc(&["design", f.to_str().unwrap()]);
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(
        out.contains("rtmpc not designed") && out.contains("controller.rtmpc.feedback"),
        "{out}"
    );
    let f = dcdc_with_tube_gain("[[-1e300, 0.0]]", "");
    let (code, err) = design(&f, &["--controller", "rtmpc"]);
    assert_eq!(code, Some(2), "{err}");
    assert!(
        err.contains("controller.rtmpc.feedback: K is too large") && !err.contains("NaN"),
        "{err}"
    );
    let f = dcdc_with_tube_gain("\"min_tightening\"", "rpi_max_s = 1");
    let (code, err) = design(&f, &["--controller", "rtmpc"]);
    assert_eq!(code, Some(2), "{err}");
    assert_eq!(err.lines().count(), 1, "{err}");
    assert!(err.contains("rpi_max_s"), "{err}");
}

/// Issue 24 #11: the search for s is bounded by the ρ(Φ) estimate: a slow loop with a cap
/// far below the s it needs is refused at once, with the estimate.
#[test]
fn the_rpi_search_stops_early_with_its_estimate() {
    use dsmpc::sets::BoxSet;
    use dsmpc::tightening::{mrpi_outer, RpiError, RpiSettings};
    use dsmpc::uncertainty::DisturbanceSet;
    use nalgebra::{dmatrix, dvector, DMatrix};
    let phi = dmatrix![0.9999, 0.0; 0.0, 0.5];
    let delta = DisturbanceSet::Box(BoxSet::new(dvector![-1.0, -1.0], dvector![1.0, 1.0]).unwrap());
    let settings = RpiSettings {
        max_s: 1000,
        accuracy: dsmpc::tightening::RpiAccuracy::Absolute,
        ..Default::default()
    };
    match mrpi_outer(&phi, &delta, &DMatrix::zeros(0, 2), &settings) {
        Err(
            e @ RpiError::SCap {
                at,
                estimate: Some(est),
                ..
            },
        ) => {
            assert!(at < 100, "{e}");
            assert!(est > 100_000, "{e}");
            assert!(e.to_string().contains("would be needed"), "{e}");
        }
        other => panic!("{other:?}"),
    }
}
