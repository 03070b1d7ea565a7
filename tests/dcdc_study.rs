//! The DC-DC scenario of Section 5 with 1000 realizations: DS-RMPC tracks the mean output
//! without offset, respects each chance constraint per step within the binomial bound, never
//! violates the hard input constraints and never hits an infeasible OCP.

use dsmpc::scenario::Scenario;
use dsmpc::study::run_study;

#[test]
fn dsrmpc_dcdc_1000_realizations() {
    let mut scenario = Scenario::default_dcdc().expect("embedded scenario");
    scenario.simulation.runs = 1000;
    let study = run_study(&scenario, &["dsrmpc".to_string()], &|| {}).expect("study");
    let (name, st) = &study.statistics[0];
    assert_eq!(name, "dsrmpc");
    let runs = 1000.0;
    let t = scenario.simulation.steps;

    // Mean output over the last 10 of 40 steps within 0.02 of the setpoint (0).
    let mean_y: f64 = st.mean_output[t - 10..t].iter().map(|y| y[0]).sum::<f64>() / 10.0;
    assert!(mean_y.abs() <= 0.02, "mean output offset {mean_y}");

    // Per-step violation rate of each chance constraint, k >= 1.
    for (j, rates) in st.violation_rate.iter().enumerate() {
        let eps = scenario.problem.constraints.eps_x[j];
        let bound = eps + 3.0 * (eps * (1.0 - eps) / runs).sqrt();
        for (k, r) in rates.iter().enumerate().skip(1) {
            assert!(*r <= bound, "constraint {j}, step {k}: rate {r} > {bound}");
        }
    }
    assert_eq!(st.input_violations, 0);
    assert_eq!(st.infeasible_steps, 0);
}
