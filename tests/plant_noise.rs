//! The plant's own noise (`[plant.noise]`): what the controller does not know. The closed-loop
//! check of a distribution is circular when the simulator draws w from the controller's own
//! assumption; these tests draw it from another law and assert that the study sees the
//! difference (issue 23, item 1).

mod common;

use common::{dcdc_with, dsmpc, write_temp};
use dsmpc::scenario::Scenario;
use dsmpc::uncertainty::StochasticKind;

const GAUSSIAN_W: &str = r#"distribution = "truncated_gaussian"
covariance = [[0.2, 0.0], [0.0, 0.2]]
lower = [-0.1, -0.1]
upper = [0.1, 0.1]"#;

/// dcdc.toml with the controller assuming a uniform w on ±0.1 and the plant drawing `plant`.
fn uniform_model_with_plant_noise(plant: &str) -> String {
    dcdc_with(
        GAUSSIAN_W,
        &format!(
            "distribution = \"uniform\"\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]\n\n[plant.noise]\n{plant}"
        ),
    )
}

fn chance_promise(v: &serde_json::Value, controller: &str) -> serde_json::Value {
    v["promises"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| {
            p["controller"] == controller && p["promise"].as_str().unwrap().starts_with("chance")
        })
        .unwrap()
        .clone()
}

#[test]
fn beta_and_mixture_distributions_parse_with_exact_moments() {
    let text = uniform_model_with_plant_noise(
        "distribution = \"beta\"\na = [0.5, 0.5]\nb = [0.5, 0.5]\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]",
    );
    let sc = Scenario::from_toml_str(&text, "test").unwrap();
    let noise = sc.plant.noise.as_ref().expect("the plant's own noise");
    assert!(matches!(noise.kind(), StochasticKind::Beta { .. }));
    // The arcsine law on ±0.1: E[w²] = 0.1²/2 (the model's uniform has 0.1²/3).
    let m = noise.second_moment();
    assert!((m[(0, 0)] - 0.005).abs() < 1e-12, "{m}");
    assert!(m[(0, 1)].abs() < 1e-15);
    assert!((sc.problem.w.second_moment()[(0, 0)] - 0.01 / 3.0).abs() < 1e-12);

    // A symmetric two-component mixture: ±0.05 with a narrow uniform around each.
    let mix = uniform_model_with_plant_noise(
        r#"distribution = "mixture"
lower = [-0.1, -0.1]
upper = [0.1, 0.1]
[[plant.noise.components]]
weight = 0.5
distribution = "uniform"
lower = [-0.1, -0.1]
upper = [0.0, 0.0]
[[plant.noise.components]]
weight = 0.5
distribution = "uniform"
lower = [0.0, 0.0]
upper = [0.1, 0.1]"#,
    );
    let sc = Scenario::from_toml_str(&mix, "test").unwrap();
    let m = sc.plant.noise.as_ref().unwrap().second_moment();
    // Each half is uniform on a box of width 0.1 centred at ±0.05: 0.05² + 0.1²/12.
    assert!((m[(0, 0)] - (0.0025 + 0.01 / 12.0)).abs() < 1e-12, "{m}");
}

#[test]
fn malformed_plant_noise_names_the_key() {
    let cases = [
        // Beta without b.
        (
            "distribution = \"beta\"\na = [0.5, 0.5]\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]",
            "plant.noise",
        ),
        // A beta parameter that is not positive.
        (
            "distribution = \"beta\"\na = [0.0, 0.5]\nb = [0.5, 0.5]\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]",
            "plant.noise",
        ),
        // Wrong dimension.
        (
            "distribution = \"uniform\"\nlower = [-0.1]\nupper = [0.1]",
            "plant.noise",
        ),
        // Mixture weights that do not sum to 1.
        (
            "distribution = \"mixture\"\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]\n[[plant.noise.components]]\nweight = 0.7\ndistribution = \"uniform\"",
            "plant.noise.components",
        ),
        // A mixture that is not centred.
        (
            "distribution = \"mixture\"\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]\n[[plant.noise.components]]\nweight = 1.0\ndistribution = \"uniform\"\nlower = [0.0, 0.0]\nupper = [0.1, 0.1]",
            "plant.noise",
        ),
        // Beta parameters given to a uniform.
        (
            "distribution = \"uniform\"\na = [0.5, 0.5]\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]",
            "plant.noise.a",
        ),
        // An unknown key.
        (
            "distribution = \"uniform\"\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]\nscale = 2.0",
            "scale",
        ),
    ];
    for (plant, key) in cases {
        let text = uniform_model_with_plant_noise(plant);
        let err = Scenario::from_toml_str(&text, "test")
            .err()
            .unwrap_or_else(|| panic!("accepted:\n{plant}"))
            .to_string();
        assert!(err.contains(key), "{plant}\n-> {err}");
    }
}

/// The measurement of issue 23: the controller assumes a uniform w on ±0.1, the plant draws the
/// arcsine law on the same box (more mass near the bounds). η_1^w is the 0.8-quantile of the
/// uniform, about 0.06; the arcsine exceeds it with probability 1/2 − asin(0.6)/π = 0.295 > ε.
/// The tightening monitor sees it, and verify makes the chance constraint conditional on the
/// distributional premise. The same scenario with the plant drawing the assumed law passes.
#[test]
fn verify_sees_plant_noise_the_controller_does_not_assume() {
    let arcsine = uniform_model_with_plant_noise(
        "distribution = \"beta\"\na = [0.5, 0.5]\nb = [0.5, 0.5]\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]",
    );
    let p = write_temp("plant_noise_arcsine", &arcsine);
    let args = [
        "verify",
        p.to_str().unwrap(),
        "--runs",
        "1000",
        "--controller",
        "dsrmpc",
        "--json",
    ];
    let out = dsmpc(&args);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let c = chance_promise(&v, "dsrmpc");
    assert_eq!(c["conditional"], true, "{c}");
    assert!(
        c["conditions"].as_array().unwrap().iter().any(|s| s
            .as_str()
            .unwrap()
            .starts_with("w is not distributed as assumed")),
        "{c}"
    );

    // The plant drawing exactly the assumed law: the same check passes.
    let same = uniform_model_with_plant_noise(
        "distribution = \"uniform\"\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]",
    );
    let p = write_temp("plant_noise_uniform", &same);
    let out = dsmpc(&[
        "verify",
        p.to_str().unwrap(),
        "--runs",
        "1000",
        "--controller",
        "dsrmpc",
        "--json",
    ]);
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(out.status.code(), Some(0), "{stdout}");
    let v: serde_json::Value = serde_json::from_str(&stdout).unwrap();
    let c = chance_promise(&v, "dsrmpc");
    let conds = c["conditions"].as_array().unwrap();
    assert!(
        !conds
            .iter()
            .any(|s| s.as_str().unwrap().starts_with("w is not")),
        "{c}"
    );
    assert!(
        c["detail"].as_str().unwrap().contains("[plant.noise]"),
        "{c}"
    );
}

/// The plant's noise on a wider box than the model's W: the study counts w_k ∉ W, and the
/// robust promises become conditional on it.
#[test]
fn plant_noise_outside_w_is_counted() {
    let wide = uniform_model_with_plant_noise(
        "distribution = \"uniform\"\nlower = [-0.2, -0.2]\nupper = [0.2, 0.2]",
    );
    let sc = Scenario::from_toml_str(&wide, "test").unwrap();
    let fifty = Scenario {
        simulation: dsmpc::sim::SimulationSettings {
            runs: 50,
            ..sc.simulation.clone()
        },
        ..sc.clone()
    };
    let study = dsmpc::study::Study::builder(&fifty)
        .controllers(&[dsmpc::controller::ControllerKind::Dsrmpc])
        .run()
        .unwrap();
    let st = &study.statistics[0].1;
    // Uniform on ±0.2 per coordinate: P[w ∉ [−0.1, 0.1]²] = 1 − 0.25 = 0.75.
    let mean = st.w_outside_rate.iter().sum::<f64>() / st.w_outside_rate.len() as f64;
    assert!((mean - 0.75).abs() < 0.05, "{mean}");
    assert!(
        (st.w_max_excursion - 0.1).abs() < 0.01,
        "{}",
        st.w_max_excursion
    );
    // With the assumed noise nothing leaves W.
    let base = Scenario::from_toml_str(&dcdc_with("runs = 100", "runs = 20"), "test").unwrap();
    let study = dsmpc::study::Study::builder(&base)
        .controllers(&[dsmpc::controller::ControllerKind::Dsrmpc])
        .run()
        .unwrap();
    let st = &study.statistics[0].1;
    assert!(st.w_outside_rate.iter().all(|&r| r == 0.0));
    assert_eq!(st.w_max_excursion, 0.0);
}
