//! The paper's comparison on the DC-DC scenario with 1000 realizations: stochastic MPC has a
//! clear offset in the mean output where DS-RMPC has none; no controller violates a hard input
//! constraint; robust tube MPC is not applicable with the paper's mismatch (and says why), and
//! on the documented small-mismatch variant it never violates a state constraint for k ≥ 1.

use dsmpc::scenario::Scenario;
use dsmpc::study::run_study;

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
    let study = run_study(&scenario, &[], &|| {}).unwrap();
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
    // With the paper's mismatch, E's extent along x1 exceeds the bound: robust tube MPC is
    // reported as not applicable, with the numbers.
    let sk = study
        .skipped
        .iter()
        .find(|s| s.kind.name() == "rtmpc")
        .expect("rtmpc skipped");
    assert!(sk.reason.contains("constraints.state[0]") && sk.reason.contains("no room"));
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

#[test]
fn robust_tube_mpc_never_violates_on_small_mismatch_variant() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_small_d.toml");
    let mut scenario = Scenario::from_file(std::path::Path::new(path)).unwrap();
    scenario.simulation.runs = 1000;
    let study = run_study(&scenario, &[], &|| {}).unwrap();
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
