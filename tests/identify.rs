//! Issue 14, item 4: D and W identified from DC-DC data of the true plant, then DS-RMPC
//! designed from them and run on the true plant.

use dsmpc::design::feedback_design;
use dsmpc::identify::{identify, Identification, IdentifySettings, OperatingRegion};
use dsmpc::scenario::Scenario;
use dsmpc::sets::{BoxSet, HPolytope};
use dsmpc::sim::{simulate_closed_loop, ExcitationKind, ExcitationSettings, IdentificationData};
use nalgebra::dvector;

/// DC-DC data: PRBS dither of 0.2 of U's half-range, held `hold` steps.
fn dcdc_data(hold: usize, steps: usize, runs: usize, seed: u64) -> (Scenario, IdentificationData) {
    let sc = Scenario::default_dcdc().expect("default scenario");
    let ex = ExcitationSettings {
        kind: ExcitationKind::Prbs,
        amplitude: 0.2,
        hold,
    };
    let data = closed_loop_data(&sc, &ex, (steps, runs, seed));
    (sc, data)
}

/// Dithered closed-loop experiments on the scenario's true plant with its feedback gain.
fn closed_loop_data(
    sc: &Scenario,
    ex: &ExcitationSettings,
    sizes: (usize, usize, u64),
) -> IdentificationData {
    let c = &sc.problem.constraints;
    let u_box = HPolytope::new(c.g.clone(), c.g_rhs.clone())
        .and_then(|p| p.bounding_box())
        .unwrap();
    let k = feedback_design(&sc.problem).unwrap().k;
    simulate_closed_loop(
        &sc.plant,
        sc.plant.noise_or(&sc.problem.w),
        &u_box,
        &sc.simulation.x0,
        &k,
        ex,
        sizes,
    )
    .unwrap()
}

fn dcdc_region() -> OperatingRegion {
    OperatingRegion {
        states: BoxSet::new(dvector![-3.0, -3.0], dvector![3.0, 3.0]).unwrap(),
        inputs: BoxSet::new(dvector![-0.8], dvector![0.8]).unwrap(),
    }
}

/// D and W of the DC-DC converter from `runs` closed-loop experiments of `steps` steps (PRBS
/// dither held `hold` steps, seed 1), the first 5 transitions of each dropped (p switches on
/// at step 5, so its range includes 0), over the scenario's region |x| ≤ 3, |u| ≤ 0.8.
fn identify_dcdc(hold: usize, steps: usize, runs: usize) -> (Scenario, Identification) {
    let (sc, data) = dcdc_data(hold, steps, runs, 1);
    let settings = IdentifySettings {
        skip: 5,
        offset_includes_zero: true,
        ..Default::default()
    };
    let id = identify(
        sc.problem.model.a(),
        sc.problem.model.b(),
        &data,
        &settings,
        Some(&dcdc_region()),
    )
    .unwrap();
    (sc, id)
}

/// 2000 transitions (10 experiments of 205 steps, PRBS dither ±0.16, the first 5 dropped): the
/// true parameters lie in their intervals and the true D in the identified D. (With this few
/// samples the intervals make D about twice the true D's width: DS-RMPC's tightened x1 bound
/// then leaves no steady state for y = 0; docs/identify.md shows how D shrinks with data.)
#[test]
fn dcdc_parameters_are_recovered_within_their_intervals() {
    let (sc, id) = identify_dcdc(1, 205, 10);
    let r = &id.report;
    assert_eq!(r.transitions, 2000);
    check_truth(&sc, &id);
    assert!(r.warnings.is_empty(), "{:?}", r.warnings);
}

/// The true mismatch of scenarios/dcdc.toml (ΔA = 0.02 I, ΔB = [0.02; 0], p = [0.1; 0.1])
/// within the reported intervals, W's second moment within 10 % of the true w's, and the true
/// D (from the true mismatch over the region) inside the identified D.
fn check_truth(sc: &Scenario, id: &Identification) {
    let r = &id.report;
    let truth = [
        ("dA[1,1]", 0.02),
        ("dA[1,2]", 0.0),
        ("dA[2,1]", 0.0),
        ("dA[2,2]", 0.02),
        ("dB[1,1]", 0.02),
        ("dB[2,1]", 0.0),
        ("p[1]", 0.1),
        ("p[2]", 0.1),
    ];
    assert_eq!(r.parameters.len(), truth.len());
    for (name, value) in truth {
        let p = r.parameters.iter().find(|p| p.name == name).unwrap();
        assert!(
            (p.estimate - value).abs() <= p.half_width,
            "{name}: {} ± {} misses {value}",
            p.estimate,
            p.half_width
        );
    }
    let truth_w = sc.problem.w.second_moment();
    let found = id.w.second_moment();
    for i in 0..2 {
        for j in 0..2 {
            let err = (found[(i, j)] - truth_w[(i, j)]).abs() / truth_w[(i, i)];
            assert!(
                err <= 0.1,
                "E[ww'][{i},{j}]: {} vs {}",
                found[(i, j)],
                truth_w[(i, j)]
            );
        }
    }
    let true_d = sc.problem.d_set.bounding_box().unwrap();
    for i in 0..2 {
        assert!(id.d.lower()[i] <= true_d.lower()[i] && true_d.upper()[i] <= id.d.upper()[i]);
    }
}

/// Item 4 of issue 14, end to end: 40 000 closed-loop transitions of the true DC-DC plant
/// (20 experiments of 2005 steps, PRBS dither ±0.16 held 5 steps, the first 5 transitions of
/// each dropped: p switches on at step 5), D and W identified, DS-RMPC designed from them and
/// run on the true plant for 1000 realizations.
#[test]
fn dsrmpc_on_identified_sets_meets_its_chance_constraints() {
    let (sc, id) = identify_dcdc(5, 2005, 20);
    let r = &id.report;
    assert_eq!(r.transitions, 40_000);

    check_truth(&sc, &id);
    assert!(id.d.upper()[0] < 0.25, "D = {:?}", id.d);

    let fragment = dsmpc::identify::fragment_toml(
        &id,
        &dsmpc::identify::FragmentSource {
            data: "simulated".into(),
            scenario: "dcdc".into(),
            region: "|x| <= 3, |u| <= 0.8".into(),
        },
    );
    let merged =
        dsmpc::identify::merge_fragment(dsmpc::scenario::DEFAULT_SCENARIO, &fragment).unwrap();
    let mut scenario = Scenario::from_toml_str(&merged, "merged").expect("merged scenario");
    // The fragment reproduces the identified sets and distribution exactly.
    assert_eq!(scenario.problem.d_set.bounding_box().unwrap(), id.d);
    assert_eq!(
        scenario.problem.w.set().bounding_box().unwrap(),
        id.w.set().bounding_box().unwrap()
    );
    assert_eq!(scenario.problem.w.kind(), id.w.kind());
    assert_eq!(scenario.problem.w.second_moment(), id.w.second_moment());
    scenario.simulation.runs = 1000;
    let study = dsmpc::study::Study::builder(&scenario)
        .controllers(&[dsmpc::controller::ControllerKind::Dsrmpc])
        .run()
        .expect("study");
    let (_, st) = &study.statistics[0];
    let runs = 1000.0;
    let t = scenario.simulation.steps;
    // The true d_k of the closed loops stays inside the identified D.
    assert_eq!(st.d_max_excursion, 0.0);
    for (j, rates) in st.violation_rate.iter().enumerate() {
        let eps = scenario.problem.constraints.eps_x[j];
        let bound = eps + 3.0 * (eps * (1.0 - eps) / runs).sqrt();
        for (k, rate) in rates.iter().enumerate().skip(1) {
            assert!(
                *rate <= bound,
                "constraint {j}, step {k}: rate {rate} > {bound}"
            );
        }
    }
    assert_eq!(st.input_violations, 0);
    assert_eq!(st.infeasible_steps, 0);
    let mean_y: f64 = st.mean_output[t - 10..t].iter().map(|y| y[0]).sum::<f64>() / 10.0;
    assert!(mean_y.abs() <= 0.01, "mean output offset {mean_y}");
}

/// Found on the identified D: robust tube MPC's `min_tightening` search finding no gain is
/// conservatism like tubes that leave no room, so a study of all controllers skips robust tube
/// MPC with the reason instead of failing (it failed with "no stabilizing gain ... keeps the
/// tube inside the constraints" before).
#[test]
fn a_study_skips_rtmpc_when_no_tube_gain_fits() {
    let text = dsmpc::scenario::DEFAULT_SCENARIO;
    let start = text.find("from_mismatch = {").unwrap();
    let end = start + text[start..].find('\n').unwrap();
    let merged = format!(
        "{}lower = [-0.1024, -0.0839]\nupper = [0.2043, 0.1857]{}",
        &text[..start],
        &text[end..]
    );
    let mut scenario = Scenario::from_toml_str(&merged, "wide D").unwrap();
    scenario.simulation.runs = 20;
    let study = dsmpc::study::Study::builder(&scenario)
        .run()
        .expect("study");
    let names: Vec<&str> = study.statistics.iter().map(|(n, _)| n.as_str()).collect();
    assert!(
        names.contains(&"dsrmpc") && !names.contains(&"rtmpc"),
        "{names:?}"
    );
    let skipped = study
        .skipped
        .iter()
        .find(|s| s.kind.name() == "rtmpc")
        .unwrap();
    assert!(
        skipped.reason.contains("min_tightening"),
        "{}",
        skipped.reason
    );
}

/// Reviewer's finding on `scenarios/masses.toml` (12 states, w on the six velocities only):
/// `auto` failed on the positions' rounding-level residuals. They are noise-free components
/// now, with no extent in W, as the scenario states its own W.
#[test]
fn masses_positions_are_noise_free() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/masses.toml");
    let sc = Scenario::from_file(std::path::Path::new(path)).unwrap();
    let data = closed_loop_data(&sc, &ExcitationSettings::default(), (2000, 5, 0));
    let id = identify(
        sc.problem.model.a(),
        sc.problem.model.b(),
        &data,
        // The force on mass 1 starts at step 10: before it, another regime.
        &IdentifySettings {
            skip: 10,
            ..Default::default()
        },
        None,
    )
    .unwrap();
    assert_eq!(id.report.w.noise_free, (0..6).collect::<Vec<_>>());
    let w_true = sc.problem.w.set().bounding_box().unwrap();
    for i in 6..12 {
        let hw = id.report.w.half_widths[i];
        // Slightly wider than the truth: the residuals carry the fit's error too.
        let truth = w_true.upper()[i];
        assert!(hw > 0.98 * truth && hw < 1.1 * truth, "x{}: {hw}", i + 1);
    }
}

/// A fast scalar loop (Φ ≈ 0.005, |u| <= 2) whose setpoint 1.0 lies beyond the chance constraint
/// x ≤ 0.2 (ε = 0.2): the steady state sits on the tightened row, so the per-step violation
/// rate is P[w > η̄] and shows whether η^w bounds the true quantile. The plant has no mismatch
/// and draws w from `noise` (its own law); the controller's w for the experiment is uniform.
fn pressing_scalar(noise: &str) -> String {
    format!(
        r#"name = "pressing_scalar"

[model]
A = [[0.5]]
B = [[1.0]]
C = [[1.0]]
D = [[0.0]]

[plant.noise]
{noise}

[uncertainty.stochastic]
distribution = "uniform"
lower = [-0.1]
upper = [0.1]

[[constraints.state]]
h = [1.0]
f = 0.2
epsilon = 0.2

[constraints.input]
G = [[1.0], [-1.0]]
g = [2.0, 2.0]
epsilon = 0.2

[controller]
horizon = 5
Q = [[100.0]]
R = [[1.0]]

[simulation]
x0 = [0.0]
steps = 40
runs = 2000
seed = 0
controllers = ["dsrmpc", "smpc"]
reference = [{{ from_step = 0, value = [1.0] }}]
"#
    )
}

/// identify → design → run for one plant noise: the per-step violation rates (k ≥ 1) of
/// DS-RMPC and stochastic MPC designed from 40 000 closed-loop residuals, with the tightening
/// `tightening` (and the uniform law when it is the distribution's).
fn violation_rates_after_identification(
    truth: &str,
    tightening: dsmpc::uncertainty::TighteningSource,
) -> Vec<(String, Vec<f64>)> {
    let sc = Scenario::from_toml_str(truth, "truth").unwrap();
    let ex = ExcitationSettings {
        kind: ExcitationKind::Prbs,
        amplitude: 0.5,
        hold: 5,
    };
    let data = closed_loop_data(&sc, &ex, (2000, 20, 0));
    // D over the states the data and the closed loops visit and over all of U (a region whose
    // inputs miss part of U is refused when the merged scenario loads).
    let region = OperatingRegion {
        states: BoxSet::new(dvector![-1.5], dvector![1.5]).unwrap(),
        inputs: BoxSet::new(dvector![-2.0], dvector![2.0]).unwrap(),
    };
    let settings = IdentifySettings {
        tightening,
        distribution: dsmpc::identify::DistributionChoice::Uniform,
        ..Default::default()
    };
    let id = identify(
        sc.problem.model.a(),
        sc.problem.model.b(),
        &data,
        &settings,
        Some(&region),
    )
    .unwrap();
    let fragment = dsmpc::identify::fragment_toml(
        &id,
        &dsmpc::identify::FragmentSource {
            data: "simulated".into(),
            scenario: "pressing_scalar".into(),
            region: "|x| <= 1.5, |u| <= 2".into(),
        },
    );
    let merged = dsmpc::identify::merge_fragment(truth, &fragment).unwrap();
    let scenario = Scenario::from_toml_str(&merged, "merged").unwrap();
    assert_eq!(scenario.problem.w.tightening(), tightening);
    // The plant keeps its own noise: the truth the controller does not know.
    assert!(scenario.plant.noise.is_some());
    let names = ["dsrmpc".to_string(), "smpc".to_string()];
    let study = dsmpc::study::Study::builder(&scenario)
        .controllers(&names.iter().map(|n| n.parse().unwrap()).collect::<Vec<_>>())
        .run()
        .unwrap();
    study
        .statistics
        .iter()
        .map(|(n, st)| (n.clone(), st.violation_rate[0][1..].to_vec()))
        .collect()
}

/// Issue 23, item 2: the tightening from data holds for the true law. For an arcsine and a
/// bimodal plant noise, the tubes from blocks of the residuals keep every per-step violation
/// rate within ε + 3σ_MC (2000 realizations), while the fitted uniform law on the same data,
/// the old default, violates more often than ε (measured with the same steps on the command line,
/// `simulate --closed-loop --amplitude 0.5 --hold 5 --steps 2000 --runs 20`, `identify
/// --state-lower=-1.5 --state-upper=1.5 [--tightening distribution --distribution uniform]`,
/// `run --runs 2000`: mean rate over k for DS-RMPC 21.6 % and 26.1 %, stochastic MPC 26.0 % and
/// 40.0 % (arcsine, bimodal), against 7.0 %, 0.4 %, 15.4 % and 13.9 % from data).
#[test]
fn tightening_from_data_holds_for_arcsine_and_bimodal_noise_where_the_fitted_law_fails() {
    use dsmpc::uncertainty::TighteningSource;
    let arcsine = "distribution = \"beta\"\na = [0.5]\nb = [0.5]\nlower = [-0.1]\nupper = [0.1]";
    let bimodal = r#"distribution = "mixture"
lower = [-0.1]
upper = [0.1]
[[plant.noise.components]]
weight = 0.5
distribution = "uniform"
lower = [-0.1]
upper = [-0.06]
[[plant.noise.components]]
weight = 0.5
distribution = "uniform"
lower = [0.06]
upper = [0.1]"#;
    let (eps, runs) = (0.2f64, 2000.0);
    let bound = eps + 3.0 * (eps * (1.0 - eps) / runs).sqrt();
    for (label, noise) in [("arcsine", arcsine), ("bimodal", bimodal)] {
        let truth = pressing_scalar(noise);
        for (c, rates) in violation_rates_after_identification(&truth, TighteningSource::Blocks) {
            for (k, r) in rates.iter().enumerate() {
                assert!(
                    *r <= bound,
                    "{label}, {c}, blocks: k = {}: {r} > {bound}",
                    k + 1
                );
            }
        }
        for (c, rates) in
            violation_rates_after_identification(&truth, TighteningSource::Distribution)
        {
            let mean = rates.iter().sum::<f64>() / rates.len() as f64;
            assert!(
                mean > eps,
                "{label}, {c}, fitted uniform: mean rate {mean} <= {eps}"
            );
            if c == "smpc" {
                let worst = rates.iter().copied().fold(0.0, f64::max);
                assert!(
                    worst > bound,
                    "{label}, smpc, fitted uniform: {worst} <= {bound}"
                );
            }
        }
    }
}
