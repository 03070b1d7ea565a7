//! Issue 23, item 7: identification statements that hold. Each test reproduces a finding with
//! its exact input.
//!
//! - `identify` on `run`'s trajectories.csv took the controllers of one realization as
//!   independent experiments, though they share its w: `dsmpc run scenarios/dcdc.toml --runs
//!   20 --steps 40`, identified with `--skip 5`, gave p[2] = 0.0899 ± 0.0080 at 99.9 %,
//!   excluding the true 0.1. Clustered by realization the interval covers it.
//! - Per-run offsets: the exchangeability bound 2n/(R + 1) for a new run, and the Bonferroni
//!   count with the R·n offsets.
//! - W's scenario bound ε_W carried into the promises that need w ∈ W.

mod common;

use common::dsmpc;
use dsmpc::scenario::Scenario;
use dsmpc::scenario::DEFAULT_SCENARIO;
use dsmpc::verify::{minimum_runs, verify};

fn scratch(name: &str) -> std::path::PathBuf {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn parameter<'a>(report: &'a serde_json::Value, name: &str) -> &'a serde_json::Value {
    report["parameters"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["name"] == name)
        .unwrap_or_else(|| panic!("no parameter {name}"))
}

fn f(v: &serde_json::Value) -> f64 {
    v.as_f64().unwrap()
}

/// The finding's exact input: `dsmpc run scenarios/dcdc.toml --runs 20 --steps 40` (4
/// controllers, so 80 experiments in 20 realizations), then `dsmpc identify trajectories.csv
/// --skip 5`. Clustered by realization (the default), p[2]'s 99.9 % interval covers the true
/// 0.1; with the rows taken as independent (the old intervals, `--clusters independent`) it is
/// 0.0899 ± 0.0080 and does not. The whiteness test, W's scenario count and the blocks'
/// samples count each realization's w once (700 transitions, not 2800).
#[test]
fn run_trajectories_are_clustered_by_realization_and_p2_covers_the_truth() {
    let dir = scratch("identify_clusters");
    let p = |f: &str| dir.join(f).to_str().unwrap().to_string();
    let scenario = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc.toml");
    let o = dsmpc(&[
        "run",
        scenario,
        "--runs",
        "20",
        "--steps",
        "40",
        "--out",
        &p("run"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let traj = p("run/trajectories.csv");
    let identify = |clusters: &str, tag: &str| {
        let o = dsmpc(&[
            "identify",
            &traj,
            "--skip",
            "5",
            "--model",
            scenario,
            "--clusters",
            clusters,
            "--out",
            &p(&format!("{tag}.toml")),
            "--merged",
            &p(&format!("{tag}_merged.toml")),
            "--report",
            &p(tag),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        let json: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join(tag).join("identify.json")).unwrap(),
        )
        .unwrap();
        (String::from_utf8_lossy(&o.stdout).to_string(), json)
    };

    // The old intervals: rows independent. The finding, exactly.
    let (_, naive) = identify("independent", "independent");
    let p2 = parameter(&naive, "p[2]");
    assert!((f(&p2["estimate"]) - 0.0899).abs() < 5e-5, "{p2}");
    assert!((f(&p2["half_width"]) - 0.0080).abs() < 5e-5, "{p2}");
    assert!(
        (f(&p2["estimate"]) - 0.1).abs() > f(&p2["half_width"]),
        "{p2}"
    );

    // Clustered by realization (the default).
    let (stdout, json) = identify("realization", "clustered");
    assert_eq!(json["cluster_by"], "realization");
    assert_eq!(json["clusters"], 20);
    assert_eq!(json["experiments"], 80);
    assert_eq!(json["realizations"], 20);
    assert_eq!(json["transitions"], 2800);
    assert_eq!(json["independent_transitions"], 700);
    assert_eq!(json["interval_dof"], serde_json::json!([19, 19]));
    let p2 = parameter(&json, "p[2]");
    let (est, half) = (f(&p2["estimate"]), f(&p2["half_width"]));
    assert!(
        (est - 0.1).abs() <= half,
        "p[2] = {est} ± {half} excludes 0.1"
    );
    // The clustered standard error against the classical one of the same fit.
    let ratio = f(&p2["std_error"]) / f(&p2["classical_std_error"]);
    assert!(ratio > 1.5, "{p2}");
    assert_eq!(
        p2["classical_std_error"],
        parameter(&naive, "p[2]")["std_error"]
    );
    // Every true parameter within its interval.
    for (name, truth) in [
        ("dA[1,1]", 0.02),
        ("dA[1,2]", 0.0),
        ("dB[1,1]", 0.02),
        ("p[1]", 0.1),
        ("dA[2,1]", 0.0),
        ("dA[2,2]", 0.02),
        ("dB[2,1]", 0.0),
        ("p[2]", 0.1),
    ] {
        let q = parameter(&json, name);
        assert!(
            (f(&q["estimate"]) - truth).abs() <= f(&q["half_width"]),
            "{name}: {q}"
        );
    }
    assert!(
        stdout.contains("20 clusters by realization, t with 19 degrees of freedom"),
        "{stdout}"
    );
    // Each realization's w once: the whiteness test (four copies of each w read as
    // correlation: Q = 93.7 and 119.8 against the critical 37.6 before), the support's count.
    for t in json["residuals"]["whiteness"].as_array().unwrap() {
        assert_eq!(t["white"], true, "{t}");
        assert_eq!(t["pairs"][0], 20 * 34);
    }
    for t in naive["residuals"]["whiteness"].as_array().unwrap() {
        assert_eq!(t["white"], true, "{t}");
    }
    assert_eq!(json["w"]["samples"], 700);
    // The blocks' samples: one experiment per realization, and ε_W as a key; the merged
    // scenario loads with both.
    let fragment = std::fs::read_to_string(p("clustered.toml")).unwrap();
    assert!(
        fragment.contains("(700 residuals: step i has floor(700/i) blocks")
            && fragment.contains("The samples are the residuals of one experiment per realization"),
        "{fragment}"
    );
    let eps = f(&json["w"]["violation_level"]);
    assert!(
        fragment.contains(&format!("outside_probability = {eps:?}")),
        "{fragment}"
    );
    let merged = std::fs::read_to_string(p("clustered_merged.toml")).unwrap();
    let sc = Scenario::from_toml_str(&merged, "merged").unwrap();
    assert_eq!(sc.problem.w.outside_probability(), Some(eps));
    assert_eq!(sc.problem.w.block_samples().unwrap().ncols(), 700);
}

/// Per-run offsets on 20 experiments (n = 2): the text report, identify.json and the
/// fragment's comment for p's range state that a new run's p leaves the range of the 20
/// experiments' offsets with probability at most 2·2/21 = 0.1905, and the Bonferroni count
/// takes the 40 offset intervals with the 6 slopes: 46, jointly 1 − 46 · 0.001 = 0.954.
#[test]
fn per_run_offsets_state_the_exchangeability_bound() {
    let dir = scratch("identify_per_run");
    let p = |f: &str| dir.join(f).to_str().unwrap().to_string();
    let o = dsmpc(&[
        "simulate",
        "--closed-loop",
        "--amplitude",
        "0.2",
        "--hold",
        "5",
        "--steps",
        "105",
        "--runs",
        "20",
        "--out",
        &p("data.csv"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = dsmpc(&[
        "identify",
        &p("data.csv"),
        "--skip",
        "5",
        "--offsets",
        "per-run",
        "--out",
        &p("id.toml"),
        "--report",
        &p("report"),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let stdout = String::from_utf8_lossy(&o.stdout);
    assert!(
        stdout.contains("its p leaves the range of the 20 experiments' offsets with probability <= 2 x 2 / (20 + 1) = 0.1905"),
        "{stdout}"
    );
    assert!(
        stdout.contains(
            "all 46 intervals that enter D hold with probability >= 1 - 46 x (1 - 0.999) = 0.9540"
        ),
        "{stdout}"
    );
    let json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("report/identify.json")).unwrap())
            .unwrap();
    assert_eq!(json["intervals_in_d"], 46);
    assert!((f(&json["joint_confidence"]) - 0.954).abs() < 1e-12);
    let nr = &json["new_run"];
    assert_eq!(
        (nr["experiments"].clone(), nr["components"].clone()),
        (20.into(), 2.into())
    );
    assert!((f(&nr["outside_range"]) - 4.0 / 21.0).abs() < 1e-15, "{nr}");
    assert!(
        (f(&nr["d_confidence"]) - (0.954 - 4.0 / 21.0)).abs() < 1e-12,
        "{nr}"
    );
    let fragment = std::fs::read_to_string(p("id.toml")).unwrap();
    assert!(fragment.contains("2 x 2 / (20 + 1) = 0.1905"), "{fragment}");
}

/// The DC-DC scenario with W declared from data: P[w ∉ W] ≤ 4.171e-4 (the bound `identify`
/// prints for 40 000 residuals and a box).
fn with_outside_probability(text: &str) -> String {
    let at = "upper = [0.1, 0.1]\n\n[[constraints.state]]";
    assert_eq!(text.matches(at).count(), 1);
    text.replacen(
        at,
        "upper = [0.1, 0.1]\noutside_probability = 4.171e-4\n\n[[constraints.state]]",
        1,
    )
}

/// `verify` and `design` state the promises that need every w ∈ W with probability
/// ≥ 1 − T·ε_W per run when `outside_probability` is set (T = 40: 1 − 40 · 4.171e-4 =
/// 0.9833), and as before without it.
#[test]
fn verify_and_design_state_the_robust_promises_with_t_eps_w() {
    let mut sc =
        Scenario::from_toml_str(&with_outside_probability(DEFAULT_SCENARIO), "eps").unwrap();
    assert_eq!(sc.problem.w.outside_probability(), Some(4.171e-4));
    sc.simulation.runs = 10;
    let report = verify(&sc, &[dsmpc::controller::ControllerKind::Rtmpc]).unwrap();
    let text = report.text();
    assert!(
        text.contains("no state constraint violated at any k >= 1 with probability >= 1 - T*eps_W = 1 - 40 x 4.171e-4 = 0.9833 per run"),
        "{text}"
    );
    let json = serde_json::to_value(&report).unwrap();
    assert_eq!(json["w_outside_probability"], 4.171e-4);
    assert_eq!(json["steps"], 40);
    let rt = json["promises"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["promise"] == "no state constraint violated at any k >= 1")
        .unwrap();
    assert!((f(&rt["probability"]) - (1.0 - 40.0 * 4.171e-4)).abs() < 1e-15);
    // The input promise needs no w ∈ W.
    let input = json["promises"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["promise"] == "no hard input violation")
        .unwrap();
    assert!(input["probability"].is_null());

    // Without the key: every w.
    let mut plain = Scenario::default_dcdc().unwrap();
    plain.simulation.runs = 10;
    let report = verify(&plain, &[dsmpc::controller::ControllerKind::Rtmpc]).unwrap();
    assert!(!report.text().contains("eps_W"), "{}", report.text());

    // Recursive feasibility (DS-RMPC with the first-step constraint).
    let recursive = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/scenarios/dcdc_recursive.toml"
    ))
    .unwrap();
    let mut sc = Scenario::from_toml_str(&with_outside_probability(&recursive), "rec").unwrap();
    sc.simulation.runs = minimum_runs(&sc.problem.constraints.eps_x, sc.simulation.steps);
    let report = verify(&sc, &[dsmpc::controller::ControllerKind::DsrmpcFirstStep]).unwrap();
    let text = report.text();
    assert!(
        text.contains("recursive feasibility: the OCP, feasible at x0, stays feasible (Section 4.5) with probability >= 1 - T*eps_W = 1 - 40 x 4.171e-4 = 0.9833 per run"),
        "{text}"
    );

    // design's text, through the binary.
    let dir = scratch("design_eps_w");
    let path = dir.join("eps.toml");
    std::fs::write(&path, with_outside_probability(DEFAULT_SCENARIO)).unwrap();
    let o = dsmpc(&["design", path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    assert!(
        out.contains("promise: no state constraint violated at any k >= 1, for every d in D and w in W with probability >= 1 - T*eps_W = 1 - 40 x 4.171e-4 = 0.9833 per run"),
        "{out}"
    );
    assert!(
        out.contains("hold with probability >= 1 - T*eps_W = 0.9833 per run of T = 40 steps"),
        "{out}"
    );
}

/// Found by the Python package's CLI-equality test: the cluster-robust errors of the offsets
/// summed over a HashMap, whose order changes with each process's hash seed, so the same data
/// gave reports that differed in the last digit (d_upper 0.4629941749844169 against
/// 0.462994174984417). Every identify of the same data must write the same report.
#[test]
fn identify_reports_the_same_numbers_in_every_process() {
    let dir = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("identify_repeat");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let data = dir.join("data.csv");
    let o = dsmpc(&[
        "simulate",
        "--closed-loop",
        "--amplitude",
        "0.2",
        "--hold",
        "5",
        "--steps",
        "505",
        "--runs",
        "4",
        "--out",
        data.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut reports = Vec::new();
    for i in 0..6 {
        let (out, report) = (
            dir.join(format!("id{i}.toml")),
            dir.join(format!("report{i}")),
        );
        let o = dsmpc(&[
            "identify",
            data.to_str().unwrap(),
            "--skip",
            "5",
            "--offset-includes-zero",
            "--region",
            "data",
            "--out",
            out.to_str().unwrap(),
            "--report",
            report.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        reports.push(std::fs::read_to_string(report.join("identify.json")).unwrap());
    }
    assert!(
        reports.iter().all(|r| *r == reports[0]),
        "the reports differ between processes"
    );
}
