//! Run-time faults: an infeasible OCP is counted and handled by the fallback policy (the
//! shifted previous plan with the tube feedback, projected onto U); the hard input constraint
//! is never violated; `dsmpc verify` reports broken promises with exit status 1.

mod common;

use std::sync::Arc;

use nalgebra::DVector;

use common::{dcdc_with, dsmpc, write_temp};
use dsmpc::controller::{Controller, ControllerKind, StepStatus, TrackingDesign, TrackingMpc};
use dsmpc::qp::QpBackend;
use dsmpc::scenario::Scenario;

#[test]
fn infeasible_step_uses_the_fallback_and_respects_the_input_bound() {
    let s = Scenario::default_dcdc().unwrap();
    for backend in [QpBackend::ActiveSet, QpBackend::Clarabel] {
        for kind in [
            ControllerKind::Dsrmpc,
            ControllerKind::Smpc,
            ControllerKind::Nominal,
        ] {
            let d = Arc::new(TrackingDesign::new(&s.problem, kind).unwrap());
            let mut c = TrackingMpc::builder(d).backend(backend).build().unwrap();
            let sp = DVector::from_vec(vec![0.0]);
            let mut u = DVector::zeros(1);
            // A feasible step first, so that a previous plan exists.
            let x0 = DVector::from_vec(vec![2.5, 2.8]);
            c.reset(&x0).expect("reset");
            let r = c.step(&x0, &sp, &mut u).unwrap();
            assert_eq!(r.status, StepStatus::Optimal, "{kind:?}");
            // Far beyond what the input bound can correct in one step: infeasible.
            let x = DVector::from_vec(vec![40.0, 40.0]);
            let r = c.step(&x, &sp, &mut u).unwrap();
            assert_eq!(r.status, StepStatus::Fallback, "{kind:?} {backend:?}");
            assert!(u[0].abs() <= 0.8 + 1e-9, "{kind:?}: u = {}", u[0]);
            // Without a previous plan as well.
            c.reset(&x).expect("reset");
            let r = c.step(&x, &sp, &mut u).unwrap();
            assert_eq!(r.status, StepStatus::Fallback);
            assert!(u[0].abs() <= 0.8 + 1e-9);
        }
    }
}

/// Issue 25 #4: a NaN or infinite measurement (or setpoint) is an error that carries the safe
/// input policy — u is U's Chebyshev centre, never NaN — and leaves the estimator and warm
/// start alone (the next finite step equals that of a controller that never saw the reading);
/// a state of 1e16 gets an input inside U (was u = 1.8e15 against |u| <= 0.8), counted as
/// clipped. Every controller, both backends.
#[test]
fn non_finite_measurements_and_huge_states_give_inputs_inside_u() {
    use dsmpc::controller::ControllerError;
    let s = Scenario::default_dcdc().unwrap();
    let sp = DVector::from_vec(vec![0.0]);
    for backend in [QpBackend::ActiveSet, QpBackend::Clarabel] {
        for kind in [
            ControllerKind::Dsrmpc,
            ControllerKind::Rtmpc,
            ControllerKind::Smpc,
            ControllerKind::Nominal,
        ] {
            let d = Arc::new(TrackingDesign::new(&s.problem, kind).unwrap());
            let mut c = TrackingMpc::builder(d.clone())
                .backend(backend)
                .build()
                .unwrap();
            let mut clean = TrackingMpc::builder(d).backend(backend).build().unwrap();
            let x0 = DVector::from_vec(vec![2.5, 2.8]);
            let (mut u, mut uc) = (DVector::zeros(1), DVector::zeros(1));
            c.reset(&x0).unwrap();
            clean.reset(&x0).unwrap();
            c.step(&x0, &sp, &mut u).unwrap();
            clean.step(&x0, &sp, &mut uc).unwrap();
            for (x, what) in [
                (DVector::from_vec(vec![f64::NAN, 2.0]), "measured state"),
                (
                    DVector::from_vec(vec![1.0, f64::INFINITY]),
                    "measured state",
                ),
            ] {
                u[0] = 7.0;
                match c.step(&x, &sp, &mut u) {
                    Err(ControllerError::NonFiniteMeasurement { what: w }) => assert_eq!(w, what),
                    other => panic!("{kind:?}: {other:?}"),
                }
                assert!(
                    u[0].is_finite() && u[0].abs() < 1e-9,
                    "{kind:?}: safe u = {}",
                    u[0]
                );
            }
            let nan_sp = DVector::from_vec(vec![f64::NAN]);
            assert!(matches!(
                c.step(&x0, &nan_sp, &mut u),
                Err(ControllerError::NonFiniteMeasurement { what: "setpoint" })
            ));
            let x1 = DVector::from_vec(vec![2.2, 2.5]);
            c.step(&x1, &sp, &mut u).unwrap();
            clean.step(&x1, &sp, &mut uc).unwrap();
            assert!(
                (u[0] - uc[0]).abs() <= 1e-9,
                "{kind:?} {backend:?}: {} after the bad readings, {} without",
                u[0],
                uc[0]
            );
            let huge = DVector::from_vec(vec![1e16, 1e16]);
            c.step(&huge, &sp, &mut u).unwrap();
            assert!(u[0].abs() <= 0.8, "{kind:?} {backend:?}: u = {:e}", u[0]);
        }
    }
}

#[test]
fn infeasible_steps_are_counted_and_inputs_stay_admissible() {
    // A persistent disturbance ten times the one D was derived for pushes the state beyond
    // the region where the OCPs are feasible.
    let text = dcdc_with(
        "persistent = [{ from_step = 5, value = [0.1, 0.1] }]",
        "persistent = [{ from_step = 5, value = [1.0, 1.0] }]",
    );
    let mut s = Scenario::from_toml_str(&text, "big_disturbance").unwrap();
    s.simulation.runs = 50;
    let study = dsmpc::study::Study::builder(&s).run().unwrap();
    let mut any = false;
    for (name, st) in &study.statistics {
        assert_eq!(st.input_violations, 0, "{name}");
        any |= st.infeasible_steps > 0;
    }
    assert!(any, "the scenario should make some OCP infeasible");
}

#[test]
fn verify_tells_absent_and_conditional_promises_from_broken_ones() {
    // Stochastic MPC ignores D: on the shipped scenario (D ≠ {0}) it makes no chance
    // promise, so its violations are reported but break nothing (issue 10).
    let out = dsmpc(&["verify", "--runs", "300", "--controller", "smpc"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(stdout.contains("[no promise (ignores D)] smpc"), "{stdout}");
    // Declaring D = {0} while the plant still differs from the model: now stochastic MPC
    // does promise, its chance constraints fail, and the true mismatch left D = {0}: the
    // failure is reported as conditional on the assumption that broke, not as a broken
    // promise (issue 10, item 3).
    let text = dcdc_with(
        "from_mismatch = { delta_A = [[0.02, 0.0], [0.0, 0.02]], delta_B = [[0.02], [0.0]], persistent_lower = [0.0, 0.0], persistent_upper = [0.1, 0.1], state_lower = [-3.0, -3.0], state_upper = [3.0, 3.0], input_lower = [-0.8], input_upper = [0.8] }",
        "lower = [0.0, 0.0]\nupper = [0.0, 0.0]",
    );
    let zero_d = write_temp("verify_zero_d", &text);
    let out = dsmpc(&[
        "verify",
        zero_d.to_str().unwrap(),
        "--runs",
        "300",
        "--controller",
        "smpc",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(stdout.contains("[conditional: d left D] smpc"), "{stdout}");
    // (A broken promise, exit 1, is checked on the report in src/verify.rs: with d ∈ D no
    // shipped controller breaks one.)
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_small_d.toml");
    let out = dsmpc(&[
        "verify",
        path,
        "--runs",
        "300",
        "--controller",
        "dsrmpc",
        "--controller",
        "rtmpc",
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    // Invalid input is still status 2.
    let bad = write_temp("verify_bad", "name = 1");
    let out = dsmpc(&["verify", bad.to_str().unwrap()]);
    assert_eq!(out.status.code(), Some(2));
}

/// The true mismatch is checked against D (issue 10, item 3): with D = [−0.03, 0.03]² the DC-DC
/// plant's d_k = 0.02 x_k + [0.02; 0] u_k + p_k leaves D from step 0 (x_0 = [2.5, 2.8]); `run`
/// warns and reports it per controller, and `verify` calls the failed promises conditional
/// rather than broken (exit 0). With the shipped (derived) D it never leaves.
#[test]
fn mismatch_outside_d_is_reported_and_makes_promises_conditional() {
    let text = dcdc_with(
        "from_mismatch = { delta_A = [[0.02, 0.0], [0.0, 0.02]], delta_B = [[0.02], [0.0]], persistent_lower = [0.0, 0.0], persistent_upper = [0.1, 0.1], state_lower = [-3.0, -3.0], state_upper = [3.0, 3.0], input_lower = [-0.8], input_upper = [0.8] }",
        "lower = [-0.03, -0.03]\nupper = [0.03, 0.03]",
    );
    let small = write_temp("d_too_small", &text);
    let out_dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("d_too_small_run");
    let _ = std::fs::remove_dir_all(&out_dir);
    let out = dsmpc(&[
        "run",
        small.to_str().unwrap(),
        "--runs",
        "20",
        "--controller",
        "dsrmpc",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(
        stderr.contains("warning: dsrmpc: the true mismatch d_k left D"),
        "{stderr}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    let c = &summary["controllers"]["dsrmpc"];
    // d_0 = 0.02 x_0 = [0.05, 0.056]: outside by 0.026 in every realization.
    assert_eq!(c["d_outside_rate"][0].as_f64(), Some(1.0));
    assert!(c["d_max_excursion"].as_f64().unwrap() > 0.026 - 1e-12);

    let out = dsmpc(&["verify", small.to_str().unwrap(), "--runs", "300"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(
        stdout.contains("[conditional: d left D] dsrmpc"),
        "{stdout}"
    );
    assert!(!stdout.contains("BROKEN"), "{stdout}");

    // The shipped scenario: d_k stays in the derived D, nothing to warn about.
    let out_dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("d_derived_run");
    let _ = std::fs::remove_dir_all(&out_dir);
    let out = dsmpc(&["run", "--runs", "20", "--out", out_dir.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("left D"), "{stderr}");
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    for (name, c) in summary["controllers"].as_object().unwrap() {
        assert_eq!(c["d_max_excursion"].as_f64(), Some(0.0), "{name}");
    }
}

/// Issue 23 item 5: plain DS-RMPC's per-step ε follows only at steps where the OCP was feasible.
/// On dcdc_recursive.toml the plain tubes lose feasibility (479 fallback steps in 1000
/// realizations), and verify used to say [ok] unconditionally; the promise is now conditional
/// with the count, while the recursive and first-step variants keep the unconditional one.
#[test]
fn verify_marks_plain_dsrmpc_conditional_on_feasibility() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_recursive.toml");
    let out = dsmpc(&["verify", path, "--runs", "1000", "--json"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let chance = |c: &str| {
        v["promises"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["controller"] == c && p["promise"].as_str().unwrap().starts_with("chance"))
            .unwrap()
            .clone()
    };
    let plain = chance("dsrmpc");
    assert_eq!(plain["conditional"], true, "{plain}");
    let cond = plain["conditions"][0].as_str().unwrap();
    let count: usize = cond.split(' ').next().unwrap().parse().unwrap();
    assert!(count > 0 && cond.ends_with("infeasible OCPs"), "{cond}");
    for c in ["dsrmpc_recursive", "dsrmpc_first_step"] {
        let p = chance(c);
        assert_eq!(p["conditional"], false, "{p}");
        assert_eq!(p["holds"], true, "{p}");
    }
    let text = dsmpc(&["verify", path, "--runs", "1000", "--controller", "dsrmpc"]);
    let text = String::from_utf8_lossy(&text.stdout);
    assert!(
        text.contains(&format!(
            "[holds; conditional: {count} infeasible OCPs] dsrmpc"
        )),
        "{text}"
    );
}

/// Issue 23, item 3: D bounds the mismatch only over the region it was derived over. The
/// region's rows now keep the state inside whenever the premises hold (tests/region.rs), and x0
/// outside it is refused at load; what remains is monitoring the state when a premise fails.
/// On dcdc.toml with a plant whose persistent disturbance (3.0 on x1 from step 5) is far beyond
/// D, the loop leaves the region at step 6: `run` warns, summary.json reports
/// region_outside_rate, and verify marks the promises conditional on "x left D's region" (and
/// "d left D") instead of broken.
#[test]
fn leaving_the_operating_region_of_d_is_reported_and_makes_promises_conditional() {
    let text = dcdc_with(
        "persistent = [{ from_step = 5, value = [0.1, 0.1] }]",
        "persistent = [{ from_step = 5, value = [3.0, 0.0] }]",
    );
    let path = write_temp("region_left", &text);
    let out_dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("region_left_run");
    let _ = std::fs::remove_dir_all(&out_dir);
    let out = dsmpc(&[
        "run",
        path.to_str().unwrap(),
        "--runs",
        "20",
        "--controller",
        "dsrmpc",
        "--out",
        out_dir.to_str().unwrap(),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(
        stderr.contains("warning: dsrmpc: (x_k, u_k) left the operating region D was derived over"),
        "{stderr}"
    );
    let summary: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out_dir.join("summary.json")).unwrap())
            .unwrap();
    let c = &summary["controllers"]["dsrmpc"];
    let rate: Vec<f64> = c["region_outside_rate"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    // Inside until the disturbance lands (x_6), then outside in every realization.
    assert!(rate[..6].iter().all(|&r| r == 0.0), "{rate:?}");
    assert_eq!(rate[6], 1.0, "{rate:?}");
    assert!(c["region_max_excursion"].as_f64().unwrap() > 1.0);
    let out = dsmpc(&["verify", path.to_str().unwrap(), "--runs", "300"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(stdout.contains("x left D's region"), "{stdout}");
    assert!(
        stdout.contains("x_k stays in the operating region D was derived over"),
        "{stdout}"
    );
    assert!(!stdout.contains("BROKEN"), "{stdout}");
}

/// Issue 23, item 3: U ⊆ the region's inputs is checked. D derived over |u| <= 0.5 while the
/// controller may apply |u| <= 0.8: an error naming the region's input keys and the reason.
#[test]
fn inputs_beyond_the_region_of_d_are_an_error() {
    let text = dcdc_with(
        "input_lower = [-0.8], input_upper = [0.8]",
        "input_lower = [-0.5], input_upper = [0.5]",
    );
    let path = write_temp("region_inputs", &text);
    let out = dsmpc(&["design", path.to_str().unwrap()]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("uncertainty.deterministic.from_mismatch.input_lower, input_upper")
            && stderr.contains("U reaches u1 in [-0.8, 0.8], beyond the region's [-0.5, 0.5]"),
        "{stderr}"
    );
}

/// Found while building item 3: with U ⊆ the region's inputs checked, `identify` on a model
/// scenario without `from_mismatch` took the inputs' region from the data (|u| <= 1.55 here)
/// and its merged scenario (U = |u| <= 5) no longer loaded. The region's inputs now default to
/// U's bounding box, so D covers every input the controller may apply.
#[test]
fn identify_takes_the_regions_inputs_from_u() {
    let scenario = r#"name = "scalar"
[model]
A = [[0.5]]
B = [[1.0]]
C = [[1.0]]
D = [[0.0]]
[uncertainty.stochastic]
distribution = "uniform"
lower = [-0.1]
upper = [0.1]
[[constraints.state]]
h = [1.0]
f = 1.0
epsilon = 0.2
[constraints.input]
G = [[1.0], [-1.0]]
g = [5.0, 5.0]
epsilon = 0.2
[controller]
horizon = 5
Q = [[100.0]]
R = [[1.0]]
[simulation]
x0 = [0.0]
steps = 40
runs = 100
seed = 0
reference = [{ from_step = 0, value = [0.5] }]
"#;
    let model = write_temp("region_inputs_from_u", scenario);
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("region_inputs_from_u");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let data = dir.join("data.csv");
    let out = dsmpc(&[
        "simulate",
        model.to_str().unwrap(),
        "--closed-loop",
        "--amplitude",
        "0.2",
        "--steps",
        "400",
        "--runs",
        "5",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let merged = dir.join("merged.toml");
    let out = dsmpc(&[
        "identify",
        data.to_str().unwrap(),
        "--model",
        model.to_str().unwrap(),
        "--out",
        dir.join("fragment.toml").to_str().unwrap(),
        "--merged",
        merged.to_str().unwrap(),
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{stdout}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        stdout.contains("inputs from the bounding box of the model scenario's U"),
        "{stdout}"
    );
    let sc = dsmpc::scenario::Scenario::from_file(&merged).unwrap();
    match &sc.d_source {
        dsmpc::scenario::DeterministicSource::FromMismatch(m) => {
            assert_eq!(m.input_region.upper()[0], 5.0);
            assert_eq!(m.input_region.lower()[0], -5.0);
        }
        _ => panic!("D should come from the identified mismatch"),
    }
}

/// Issue 25 #2: a setpoint inside the constraints but beyond what a controller reaches after
/// its tightening (x2 = 2.5 against DS-RMPC's admissible outputs up to 1.88) is no longer
/// silent: the design states the range, each step says the setpoint was not admissible, `run`
/// warns once per controller that cannot reach it (not for those that can), and the loop does
/// settle at the range's end, which the warning promises.
#[test]
fn an_unreachable_setpoint_after_tightening_is_said() {
    let text = dcdc_with(
        "reference = [{ from_step = 0, value = [0.0] }]",
        "reference = [{ from_step = 0, value = [2.5] }]",
    );
    let s = Scenario::from_toml_str(&text, "high_setpoint").unwrap();
    let d = Arc::new(TrackingDesign::new(&s.problem, ControllerKind::Dsrmpc).unwrap());
    let hi = d.admissible_setpoints.upper[0];
    assert!(hi > 1.5 && hi < 2.5, "{hi}");
    let n = Arc::new(TrackingDesign::new(&s.problem, ControllerKind::Nominal).unwrap());
    assert!(n.admissible_setpoints.contains(&[2.5]));
    let mut c = TrackingMpc::new(d.clone()).unwrap();
    let (mut x, sp, mut u) = (
        DVector::from_vec(vec![0.5, 0.5]),
        DVector::from_vec(vec![2.5]),
        DVector::zeros(1),
    );
    c.reset(&x).unwrap();
    let a = s.problem.model.a().clone();
    let b = s.problem.model.b().clone();
    let mut last = None;
    for _ in 0..60 {
        let r = c.step(&x, &sp, &mut u).unwrap();
        last = Some(r.setpoint_admissible);
        x = &a * &x + &b * &u;
    }
    assert_eq!(last, Some(false));
    // The model's loop (no disturbance) settles at the admissible end, not at 2.5.
    assert!(
        (x[1] - hi).abs() < 0.05,
        "x2 = {} against the range's end {hi}",
        x[1]
    );

    let path = write_temp("high_setpoint", &text);
    let out = std::env::temp_dir().join("dsmpc_high_setpoint_out");
    let o = dsmpc(&[
        "run",
        path.to_str().unwrap(),
        "--runs",
        "2",
        "--steps",
        "5",
        "--quiet",
        "--force",
        "--out",
        out.to_str().unwrap(),
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{err}");
    assert!(
        err.contains("warning: dsrmpc cannot reach simulation.reference[0].value = [2.5] after its tightening"),
        "{err}"
    );
    assert!(!err.contains("nominal cannot reach"), "{err}");
    assert!(!err.contains("smpc cannot reach"), "{err}");
}
