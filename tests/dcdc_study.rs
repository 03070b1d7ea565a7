//! The DC-DC scenario of Section 5 with 1000 realizations: DS-RMPC tracks the mean output
//! without offset, respects each chance constraint per step within the binomial bound, never
//! violates the hard input constraints and never hits an infeasible OCP.

use dsmpc::scenario::Scenario;

#[test]
fn dsrmpc_dcdc_1000_realizations() {
    let mut scenario = Scenario::default_dcdc().expect("embedded scenario");
    scenario.simulation.runs = 1000;
    let study = dsmpc::study::Study::builder(&scenario)
        .controllers(&[dsmpc::controller::ControllerKind::Dsrmpc])
        .run()
        .expect("study");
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

/// `scenarios/dcdc_paper.toml` (D = [−0.02, 0.15]², issue 10 item 4): all four controllers of
/// Fig. 1 run, the true mismatch stays in D, and the numbers are the paper's in kind: DS-RMPC
/// violates but stays within ε per step, robust tube MPC never violates at k ≥ 1 and keeps an
/// output offset, stochastic MPC violates in almost every realization in steps 1..8.
#[test]
fn paper_scenario_runs_all_four_controllers() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_paper.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let mut scenario = Scenario::from_toml_str(&text, path).expect("scenario");
    scenario.simulation.runs = 1000;
    let study = dsmpc::study::Study::builder(&scenario)
        .run()
        .expect("study");
    assert!(
        study.skipped.is_empty(),
        "skipped: {:?}",
        study.skipped.iter().map(|s| &s.reason).collect::<Vec<_>>()
    );
    let names: Vec<&str> = study.statistics.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["dsrmpc", "rtmpc", "smpc", "nominal"]);
    let runs = 1000.0;
    for (name, st) in &study.statistics {
        assert_eq!(st.d_max_excursion, 0.0, "{name}: d left D");
        assert_eq!(st.input_violations, 0, "{name}");
        assert_eq!(st.infeasible_steps, 0, "{name}");
        let worst = st
            .violation_rate_any
            .iter()
            .skip(1)
            .copied()
            .fold(0.0, f64::max);
        match name.as_str() {
            "dsrmpc" => {
                let eps: f64 = 0.2;
                assert!(worst > 0.05, "dsrmpc is not conservative here: {worst}");
                assert!(
                    worst <= eps + 3.0 * (eps * (1.0 - eps) / runs).sqrt(),
                    "{worst}"
                );
            }
            "rtmpc" => {
                assert_eq!(worst, 0.0);
                let t = st.mean_output.len();
                let offset: f64 = st.mean_output[t - 10..].iter().map(|y| y[0]).sum::<f64>() / 10.0;
                assert!(offset > 0.3, "rtmpc offset {offset}");
            }
            "smpc" => assert!(st.violated_by_step[8] > 0.9, "{}", st.violated_by_step[8]),
            _ => {}
        }
    }
}

/// Section 4.5 on `scenarios/dcdc_recursive.toml`: the scenario's own controller list runs the
/// three DS-RMPC variants; the plain tubes run into infeasible OCPs, both options into none, and
/// the first-step constraint costs less than the recursive tubes (README, docs/method.md).
#[test]
fn recursion_scenario_runs_the_three_variants() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_recursive.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let mut scenario = Scenario::from_toml_str(&text, path).expect("scenario");
    scenario.simulation.runs = 1000;
    let study = dsmpc::study::Study::builder(&scenario)
        .run()
        .expect("study");
    assert!(study.skipped.is_empty());
    let names: Vec<&str> = study.statistics.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["dsrmpc", "dsrmpc_recursive", "dsrmpc_first_step"]);
    let st = |n: &str| &study.statistics.iter().find(|(m, _)| m == n).unwrap().1;
    for (name, s) in &study.statistics {
        assert_eq!(s.d_max_excursion, 0.0, "{name}: d left D");
        assert_eq!(s.input_violations, 0, "{name}");
    }
    assert!(st("dsrmpc").infeasible_steps > 0);
    assert_eq!(st("dsrmpc_recursive").infeasible_steps, 0);
    assert_eq!(st("dsrmpc_first_step").infeasible_steps, 0);
    assert!(st("dsrmpc_first_step").mean_cost < st("dsrmpc_recursive").mean_cost);
}

/// A shard that does not split the study is refused by the library as by both front ends
/// (once, (5, 2) ran no realization and gave an empty study without an error).
#[test]
fn a_shard_that_does_not_split_the_study_is_refused() {
    use dsmpc::sim::ShardError;
    let mut scenario = Scenario::default_dcdc().expect("embedded scenario");
    scenario.simulation.runs = 2;
    let cases = [
        ((5, 2), ShardError::Index { index: 5, count: 2 }),
        ((0, 0), ShardError::Index { index: 0, count: 0 }),
        ((2, 3), ShardError::TooMany { count: 3, runs: 2 }),
    ];
    for ((index, count), expected) in cases {
        let e = dsmpc::study::Study::builder(&scenario)
            .shard(index, count)
            .run()
            .err()
            .unwrap_or_else(|| panic!("shard ({index}, {count}) was accepted"));
        assert_eq!(
            e,
            dsmpc::Error::Shard(expected.clone()),
            "({index}, {count})"
        );
        assert!(e.is_invalid_input());
        assert_eq!(e.to_string(), format!("shard: {expected}"));
    }
    assert_eq!(
        ShardError::TooMany { count: 3, runs: 2 }.to_string(),
        "N = 3 shards exceed the 2 realizations: shard 2 would be empty (N <= runs)"
    );
    // Every shard of a split study runs.
    let study = dsmpc::study::Study::builder(&scenario)
        .controllers(&[dsmpc::controller::ControllerKind::Nominal])
        .shard(1, 2)
        .run()
        .expect("shard 1/2 of 2");
    assert_eq!(study.result.runs_done, 1);
}

/// A model in absolute coordinates, whose origin violates a constraint (x2 >= 1, the setpoint
/// y = x2 = 2.2): the λ-scaled steady states are taken about an interior steady state, so the
/// controllers are designed (the design was refused with "the tightening leaves no margin for
/// steady states", although steady states with a margin exist), and DS-RMPC keeps its
/// promises and tracks without offset.
#[test]
fn a_model_whose_origin_violates_the_constraints_is_designed_and_tracks() {
    let text = include_str!("../scenarios/dcdc.toml")
        .replace(
            "[constraints.input]",
            "[[constraints.state]]\nh = [0.0, -1.0]\nf = -1.0\nepsilon = 0.2\n\n[constraints.input]",
        )
        .replace(
            "reference = [{ from_step = 0, value = [0.0] }]",
            "reference = [{ from_step = 0, value = [2.2] }]",
        );
    let mut scenario = Scenario::from_toml_str(&text, "shifted").expect("scenario");
    assert!(scenario.problem.constraints.f.iter().any(|f| *f == -1.0));
    scenario.simulation.runs = 300;
    let kinds = [
        dsmpc::controller::ControllerKind::Dsrmpc,
        dsmpc::controller::ControllerKind::Smpc,
    ];
    let study = dsmpc::study::Study::builder(&scenario)
        .controllers(&kinds)
        .run()
        .expect("designed and run");
    assert_eq!(study.statistics.len(), 2);
    for (name, st) in &study.statistics {
        assert_eq!(st.input_violations, 0, "{name}");
    }
    let (name, st) = &study.statistics[0];
    assert_eq!(name, "dsrmpc");
    assert_eq!(st.infeasible_steps, 0);
    let runs = 300.0;
    for (j, rates) in st.violation_rate.iter().enumerate() {
        let eps = scenario.problem.constraints.eps_x[j];
        let bound = eps + 3.0 * (eps * (1.0 - eps) / runs).sqrt();
        for (k, r) in rates.iter().enumerate().skip(1) {
            assert!(*r <= bound, "row {j}, step {k}: rate {r} > {bound}");
        }
    }
    let t = scenario.simulation.steps;
    let mean_y: f64 = st.mean_output[t - 10..t].iter().map(|y| y[0]).sum::<f64>() / 10.0;
    assert!((mean_y - 2.2).abs() <= 0.02, "mean output {mean_y}");
}
