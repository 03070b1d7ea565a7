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
use dsmpc::study::run_study;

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
            let mut c = TrackingMpc::with_backend(d, backend).unwrap();
            let sp = DVector::from_vec(vec![0.0]);
            let mut u = DVector::zeros(1);
            // A feasible step first, so that a previous plan exists.
            let x0 = DVector::from_vec(vec![2.5, 2.8]);
            c.reset(&x0);
            let r = c.step(&x0, &sp, &mut u).unwrap();
            assert_eq!(r.status, StepStatus::Optimal, "{kind:?}");
            // Far beyond what the input bound can correct in one step: infeasible.
            let x = DVector::from_vec(vec![40.0, 40.0]);
            let r = c.step(&x, &sp, &mut u).unwrap();
            assert_eq!(r.status, StepStatus::Fallback, "{kind:?} {backend:?}");
            assert!(u[0].abs() <= 0.8 + 1e-9, "{kind:?}: u = {}", u[0]);
            // Without a previous plan as well.
            c.reset(&x);
            let r = c.step(&x, &sp, &mut u).unwrap();
            assert_eq!(r.status, StepStatus::Fallback);
            assert!(u[0].abs() <= 0.8 + 1e-9);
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
    let study = run_study(&s, &[], &|| {}).unwrap();
    let mut any = false;
    for (name, st) in &study.statistics {
        assert_eq!(st.input_violations, 0, "{name}");
        any |= st.infeasible_steps > 0;
    }
    assert!(any, "the scenario should make some OCP infeasible");
}

#[test]
fn verify_exits_1_when_a_promise_is_broken_and_0_when_all_hold() {
    // Stochastic MPC ignores D: on the shipped scenario (D ≠ {0}) it makes no chance
    // promise, so its violations are reported but break nothing (issue 10).
    let out = dsmpc(&["verify", "--runs", "300", "--controller", "smpc"]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    assert!(stdout.contains("[no promise (ignores D)] smpc"), "{stdout}");
    // Declaring D = {0} while the plant still differs from the model: now stochastic MPC
    // does promise, and the mismatch breaks the promise.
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
    assert_eq!(out.status.code(), Some(1), "{stdout}");
    assert!(stdout.contains("[BROKEN] smpc"), "{stdout}");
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
