//! The scale example, `scenarios/masses.toml` (the oscillating masses of Wang & Boyd 2010:
//! n = 12, m = 3, N = 30): all four controllers of Fig. 1 design and run, the true mismatch
//! stays in D, hard input constraints hold, and DS-RMPC removes the offset that the persistent
//! force leaves the others.

use dsmpc::scenario::Scenario;

#[test]
fn masses_design_and_run_all_four_controllers() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/masses.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let mut s = Scenario::from_toml_str(&text, path).expect("scenario");
    assert_eq!(
        (s.problem.model.n_states(), s.problem.model.n_inputs()),
        (12, 3)
    );
    s.simulation.runs = 4;
    let study = dsmpc::study::Study::builder(&s).run().expect("study");
    assert!(
        study.skipped.is_empty(),
        "{:?}",
        study.skipped.iter().map(|k| &k.reason).collect::<Vec<_>>()
    );
    let names: Vec<&str> = study.statistics.iter().map(|(n, _)| n.as_str()).collect();
    assert_eq!(names, ["dsrmpc", "rtmpc", "smpc", "nominal"]);
    let offset = |n: &str| {
        let st = &study.statistics.iter().find(|(m, _)| m == n).unwrap().1;
        assert_eq!(st.input_violations, 0, "{n}");
        assert_eq!(st.infeasible_steps, 0, "{n}");
        assert_eq!(st.d_max_excursion, 0.0, "{n}: d left D");
        st.mean_output_offset[0].abs()
    };
    assert!(offset("dsrmpc") < 0.2 * offset("nominal"));
    assert!(offset("dsrmpc") < 0.2 * offset("smpc"));
}
