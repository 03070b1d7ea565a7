//! The paper's comparison on the DC-DC scenario with 1000 realizations: stochastic MPC has a
//! clear offset in the mean output where DS-RMPC has none; no controller violates a hard input
//! constraint; robust tube MPC with its own gain (`min_tightening`) never violates a state
//! constraint for k ≥ 1, with the LQR gain it is not applicable (and says why), and on the
//! documented small-mismatch variant it never violates either.

use dsmpc::scenario::Scenario;

fn stats<'a>(study: &'a dsmpc::study::Study, name: &str) -> &'a dsmpc::sim::ControllerStatistics {
    &study
        .statistics
        .iter()
        .find(|(n, _)| n == name)
        .unwrap_or_else(|| panic!("{name} did not run"))
        .1
}

#[test]
fn dcdc_comparison_1000_realizations() {
    let mut scenario = Scenario::default_dcdc().unwrap();
    scenario.simulation.runs = 1000;
    let study = dsmpc::study::Study::builder(&scenario).run().unwrap();
    let ds = stats(&study, "dsrmpc");
    let sm = stats(&study, "smpc");
    let t = scenario.simulation.steps;
    let tail = |s: &dsmpc::sim::ControllerStatistics| {
        s.mean_output[t - 10..t].iter().map(|y| y[0]).sum::<f64>() / 10.0
    };
    assert!(tail(ds).abs() <= 0.02, "DS-RMPC offset {}", tail(ds));
    assert!(
        tail(sm) > 0.1,
        "stochastic MPC should have a clear offset: {}",
        tail(sm)
    );
    for (name, s) in &study.statistics {
        assert_eq!(s.input_violations, 0, "{name}");
    }
    // Robust tube MPC with its own gain (`min_tightening`): E fits, and it never violates a
    // state constraint at k ≥ 1 (issue 10, item 1).
    let rt = stats(&study, "rtmpc");
    for (j, rates) in rt.violation_rate.iter().enumerate() {
        for (k, r) in rates.iter().enumerate().skip(1) {
            assert_eq!(*r, 0.0, "rtmpc violates constraint {j} at step {k}");
        }
    }
    assert_eq!(rt.infeasible_steps, 0);
    assert!(study.skipped.is_empty(), "{:?}", study.skipped);
    // Stochastic MPC ignores the mismatch: far more violations than DS-RMPC early on.
    let early =
        |s: &dsmpc::sim::ControllerStatistics| s.violation_rate_any[1..9].iter().sum::<f64>() / 8.0;
    assert!(
        early(sm) > early(ds) + 0.05,
        "smpc {} vs dsrmpc {}",
        early(sm),
        early(ds)
    );
}

/// With the LQR gain, E's extent along x1 exceeds the bound with the paper's mismatch:
/// robust tube MPC is reported as not applicable, with the numbers.
#[test]
fn robust_tube_mpc_with_the_lqr_gain_is_not_applicable() {
    let mut scenario = Scenario::default_dcdc().unwrap();
    scenario.problem.controller.tube_feedback = None;
    scenario.simulation.runs = 4;
    let study = dsmpc::study::Study::builder(&scenario).run().unwrap();
    let sk = study
        .skipped
        .iter()
        .find(|s| s.kind.name() == "rtmpc")
        .expect("rtmpc skipped");
    // One line of reason; E's extent against every constraint in the report below it.
    assert!(sk.reason.contains("constraints.state[0]") && !sk.reason.contains('\n'));
    let report = sk.report.as_deref().expect("the extent report");
    assert!(report.contains("constraints.state[0]") && report.contains("no room"));
    assert!(sk.explained().contains("no room"));
}

/// The gain `min_tightening` finds: the largest ratio of E's support to the bound drops from
/// 1.06 (LQR) to about 0.92, and it is never worse than the LQR gain it starts from.
#[test]
fn min_tightening_gain_fits_the_tube() {
    let scenario = Scenario::default_dcdc().unwrap();
    let pr = &scenario.problem;
    let lqr = dsmpc::design::feedback_design(pr).unwrap().k;
    let lqr_ratio = dsmpc::tube_gain::tightening_ratio(pr, &lqr);
    let (k, ratio) = dsmpc::tube_gain::min_tightening_gain(pr, &lqr);
    assert!(lqr_ratio > 1.0, "LQR ratio {lqr_ratio}");
    assert!(
        ratio < 0.95 && ratio <= lqr_ratio,
        "{ratio} vs LQR {lqr_ratio}"
    );
    assert!((dsmpc::tube_gain::tightening_ratio(pr, &k) - ratio).abs() < 1e-12);
    let fb = dsmpc::design::tube_feedback_design(pr).unwrap();
    assert!(
        (&fb.k - &k).amax() < 1e-12,
        "the design uses the gain found"
    );
}

#[test]
fn robust_tube_mpc_never_violates_on_small_mismatch_variant() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_small_d.toml");
    let mut scenario = Scenario::from_file(std::path::Path::new(path)).unwrap();
    scenario.simulation.runs = 1000;
    let study = dsmpc::study::Study::builder(&scenario).run().unwrap();
    assert!(study.skipped.is_empty(), "{:?}", study.skipped);
    let rt = stats(&study, "rtmpc");
    for (j, rates) in rt.violation_rate.iter().enumerate() {
        for (k, r) in rates.iter().enumerate().skip(1) {
            assert_eq!(*r, 0.0, "rtmpc violates constraint {j} at step {k}");
        }
    }
    assert_eq!(rt.infeasible_steps, 0);
    for (name, s) in &study.statistics {
        assert_eq!(s.input_violations, 0, "{name}");
    }
    // The nominal controller, for contrast, does violate (so the test is not vacuous).
    let nom = stats(&study, "nominal");
    assert!(nom.violation_rate_any[1..].iter().any(|r| *r > 0.05));
}
