//! Bad input: one test per entry of the catalogue in `docs/errors.md`, named after the entry.
//! Each case gives an error naming the key and the reason, through the library and through the
//! binary (exit status 2, the message on stderr, no panic).

mod common;

use std::process::Output;

use common::{dcdc_with, dsmpc, write_temp};
use dsmpc::controller::ControllerKind;
use dsmpc::scenario::{Scenario, ScenarioError};

/// The library's error for `text`: validation, then the design of DS-RMPC requested by name
/// (as `--controller dsrmpc` does: an OCP infeasible at x0 is an error).
fn library_error(name: &str, text: &str) -> dsmpc::Error {
    match Scenario::from_toml_str(text, name) {
        Err(e) => dsmpc::Error::from(e),
        Ok(s) => match dsmpc::study::Study::builder(&s)
            .controllers(&[ControllerKind::Dsrmpc])
            .design()
        {
            Err(e) => e,
            Ok(_) => panic!("{name}: scenario was accepted"),
        },
    }
}

/// Exit status 2, no panic, and every needle on stderr.
fn check_cli(name: &str, out: &Output, needles: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name}: stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{name}: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{name}: stderr '{stderr}' lacks '{n}'");
    }
}

/// Checks the library error and `dsmpc <args> FILE` (`args` default: `design --controller
/// dsrmpc`).
fn rejects_with(name: &str, text: &str, args: &[&str], needles: &[&str]) {
    let err = library_error(name, text);
    let msg = err.to_string();
    for n in needles {
        assert!(msg.contains(n), "{name}: '{msg}' does not mention '{n}'");
    }
    assert!(err.is_invalid_input(), "{name}: {msg}");
    let path = write_temp(name, text);
    let mut all: Vec<&str> = args.to_vec();
    all.push(path.to_str().expect("utf-8 path"));
    check_cli(name, &dsmpc(&all), needles);
}

fn rejects(name: &str, text: &str, needles: &[&str]) {
    rejects_with(name, text, &["design", "--controller", "dsrmpc"], needles);
}

/// The DC-DC scenario with its `from_mismatch` line (the set D) replaced by `d`.
fn with_d(d: &str) -> String {
    let start = dsmpc::scenario::DEFAULT_SCENARIO
        .find("from_mismatch = {")
        .expect("scenario has from_mismatch");
    let end = start
        + dsmpc::scenario::DEFAULT_SCENARIO[start..]
            .find('\n')
            .expect("line end");
    let line = &dsmpc::scenario::DEFAULT_SCENARIO[start..end];
    dcdc_with(line, d)
}

/// An output directory for `dsmpc run` under the target directory (removed first), so that a
/// run that wrongly succeeds writes nothing into the working directory.
fn scratch_out(name: &str) -> String {
    let p = std::path::PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join(format!("{name}_out"));
    let _ = std::fs::remove_dir_all(&p);
    p.to_str().expect("utf-8 path").to_string()
}

const W_BOX: &str = "lower = [-0.1, -0.1]\nupper = [0.1, 0.1]";
const ESTIMATOR: &str = "estimator = { kind = \"kalman\" }";

// ---- Reading and parsing -------------------------------------------------------------------

#[test]
fn missing_file() {
    let err = Scenario::from_file(std::path::Path::new("/nonexistent/scenario.toml"))
        .expect_err("no such file");
    assert!(matches!(err, ScenarioError::Io { .. }), "{err}");
    assert!(dsmpc::Error::from(err).is_invalid_input());
    check_cli(
        "missing_file",
        &dsmpc(&["design", "/nonexistent/scenario.toml"]),
        &[
            "/nonexistent/scenario.toml",
            "cannot read the scenario file",
        ],
    );
}

#[test]
fn not_toml_gives_line_and_column() {
    rejects(
        "not_toml",
        &dcdc_with("horizon = 5", "horizon = = 5"),
        &["not_toml", "line 43, column 11", "invalid string"],
    );
}

#[test]
fn unknown_key() {
    rejects(
        "unknown_key",
        &dcdc_with("horizon = 5", "horizon = 5\nhorizn = 6"),
        &[
            "line 44, column 1",
            "controller.horizn: unknown field `horizn`",
            "expected one of `horizon`",
        ],
    );
}

#[test]
fn missing_key() {
    rejects(
        "missing_key",
        &dcdc_with("x0 = [2.5, 2.8]\n", ""),
        &["line 52, column 1", "simulation.x0: missing field `x0`"],
    );
}

#[test]
fn wrong_value_type() {
    rejects(
        "wrong_value_type",
        &dcdc_with("horizon = 5", "horizon = -1"),
        &[
            "line 43, column 11",
            "controller.horizon: invalid value: integer `-1`, expected a whole number (0, 1, 2, ...)",
        ],
    );
}

#[test]
fn unknown_estimator_kind() {
    rejects(
        "unknown_estimator_kind",
        &dcdc_with(ESTIMATOR, "estimator = { kind = \"luenberger\" }"),
        &[
            "line 47",
            "controller.estimator.kind: unknown variant `luenberger`",
            "expected one of `kalman`, `filter`, `none`",
        ],
    );
}

#[test]
fn unknown_feedback() {
    rejects(
        "unknown_feedback",
        &dcdc_with("feedback = \"lqr\"", "feedback = \"pole_placement\""),
        &[
            "controller.feedback: unknown feedback \"pole_placement\"",
            "expected \"lqr\", \"min_tightening\" or a gain matrix K",
        ],
    );
}

// ---- Values --------------------------------------------------------------------------------

#[test]
fn wrong_dimensions() {
    rejects(
        "wrong_dimensions",
        &dcdc_with("B = [[4.778], [0.115]]", "B = [[4.778]]"),
        &["model.B", "expected 2 rows (one per state), found 1"],
    );
}

#[test]
fn ragged_rows() {
    rejects(
        "ragged_rows",
        &dcdc_with(
            "A = [[0.98, 0.0075], [-0.143, 0.976]]",
            "A = [[0.98, 0.0075], [-0.143]]",
        ),
        &[
            "model.A",
            "ragged rows: row 2 has 1 entries but row 1 has 2",
        ],
    );
}

#[test]
fn empty_matrix() {
    rejects(
        "empty_matrix",
        &dcdc_with("G = [[1.0], [-1.0]]\ng = [0.8, 0.8]", "G = []\ng = []"),
        &["constraints.input.G", "must have at least one row"],
    );
}

#[test]
fn non_finite_number() {
    rejects(
        "non_finite",
        &dcdc_with(
            "A = [[0.98, 0.0075], [-0.143, 0.976]]",
            "A = [[0.98, nan], [-0.143, 0.976]]",
        ),
        &["model.A", "entry (1, 2) is not a finite number"],
    );
}

#[test]
fn q_not_symmetric() {
    rejects(
        "q_not_symmetric",
        &dcdc_with(
            "Q = [[1.0, 0.0], [0.0, 10.0]]",
            "Q = [[1.0, 0.5], [0.0, 10.0]]",
        ),
        &[
            "controller.Q",
            "must be symmetric",
            "entry (2, 1) = 0 but entry (1, 2) = 0.5",
        ],
    );
}

#[test]
fn q_not_positive_semidefinite() {
    rejects(
        "q_not_psd",
        &dcdc_with(
            "Q = [[1.0, 0.0], [0.0, 10.0]]",
            "Q = [[-1.0, 0.0], [0.0, 10.0]]",
        ),
        &["controller.Q", "must be positive semidefinite", "-1.000e0"],
    );
}

#[test]
fn r_not_positive_definite() {
    rejects(
        "r_not_pd",
        &dcdc_with("R = [[1.0]]", "R = [[0.0]]"),
        &[
            "controller.R",
            "must be positive definite (smallest eigenvalue 0.000e0)",
        ],
    );
}

#[test]
fn covariance_not_positive_definite() {
    rejects(
        "covariance_not_pd",
        &dcdc_with(
            "covariance = [[0.2, 0.0], [0.0, 0.2]]",
            "covariance = [[0.2, 0.0], [0.0, -0.2]]",
        ),
        &[
            "uncertainty.stochastic.covariance",
            "must be positive definite (smallest eigenvalue -2.000e-1)",
        ],
    );
}

#[test]
fn probability_outside_unit_interval() {
    rejects(
        "probability",
        &dcdc_with("f = 3.0\nepsilon = 0.2", "f = 3.0\nepsilon = 1.5"),
        &[
            "constraints.state[1].epsilon",
            "must lie in [0, 1) (a violation probability; 0 makes the row a hard constraint), got 1.5",
        ],
    );
    rejects(
        "probability",
        &dcdc_with(
            "epsilon = 0.2

[controller]",
            "epsilon = 0.0

[controller]",
        ),
        &[
            "constraints.input.epsilon",
            "a probability must lie in the open interval (0, 1), got 0",
        ],
    );
}

/// Issue 23, item 7: `uncertainty.stochastic.outside_probability` (ε_W, the bound on
/// P[w ∉ W] that `dsmpc identify` writes) must lie in [0, 1), and the plant's own noise has
/// none.
#[test]
fn outside_probability_out_of_range() {
    let w = "upper = [0.1, 0.1]\n\n[[constraints.state]]";
    for (value, shown) in [
        ("1.0", "got 1"),
        ("-1e-3", "got -0.001"),
        ("nan", "got NaN"),
    ] {
        rejects(
            &format!("outside_probability_{shown}"),
            &dcdc_with(
                w,
                &format!(
                    "upper = [0.1, 0.1]\noutside_probability = {value}\n\n[[constraints.state]]"
                ),
            ),
            &[
                "uncertainty.stochastic.outside_probability",
                &format!("a probability bound in [0, 1), {shown}"),
            ],
        );
    }
    // In [plant.noise]: the plant draws its noise inside its W.
    let noise = "[plant.noise]\ndistribution = \"uniform\"\nlower = [-0.1, -0.1]\nupper = [0.1, 0.1]\noutside_probability = 1e-4\n\n[[constraints.state]]";
    rejects(
        "outside_probability_plant_noise",
        &dcdc_with(w, &format!("upper = [0.1, 0.1]\n\n{noise}")),
        &[
            "plant.noise.outside_probability",
            "the plant's noise is what the plant draws",
        ],
    );
    // 0 and values below 1 are accepted and kept.
    for v in [0.0, 4.171e-4] {
        let text = dcdc_with(
            w,
            &format!("upper = [0.1, 0.1]\noutside_probability = {v:?}\n\n[[constraints.state]]"),
        );
        let sc = Scenario::from_toml_str(&text, "ok").unwrap();
        assert_eq!(sc.problem.w.outside_probability(), Some(v));
    }
}

#[test]
fn setting_out_of_range() {
    rejects(
        "setting_out_of_range",
        &dcdc_with(ESTIMATOR, "estimator = { kind = \"filter\", lambda = 1.0 }"),
        &["controller.estimator.lambda", "must lie in [0, 1), got 1"],
    );
    // The two readings of robust tube MPC's ε exclude each other (issue 24, #7).
    rejects(
        "setting_out_of_range",
        &dcdc_with(
            "horizon = 5",
            "horizon = 5\nrpi_epsilon = 1e-4\nrpi_relative_epsilon = 1e-4",
        ),
        &[
            "controller.rpi_relative_epsilon",
            "cannot be combined with controller.rpi_epsilon",
        ],
    );
    rejects(
        "setting_out_of_range",
        &dcdc_with("horizon = 5", "horizon = 5\nrpi_relative_epsilon = -1.0"),
        &[
            "controller.rpi_relative_epsilon",
            "must be positive and finite",
        ],
    );
}

#[test]
fn empty_set() {
    let text = with_d(
        "H = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]\nh = [-1.0, -1.0, 1.0, 1.0]",
    );
    rejects(
        "empty_set",
        &text,
        &[
            "uncertainty.deterministic",
            "the polytope H x <= h is empty",
        ],
    );
}

#[test]
fn unbounded_set() {
    let text = with_d("H = [[1.0, 0.0], [0.0, 1.0]]\nh = [1.0, 1.0]");
    rejects(
        "unbounded_set",
        &text,
        &[
            "uncertainty.deterministic",
            "the polytope H x <= h is unbounded",
        ],
    );
}

#[test]
fn set_description_ambiguous() {
    let text = with_d("lower = [0.0, 0.0]\nupper = [0.1, 0.1]\nH = [[1.0, 0.0]]\nh = [1.0]");
    rejects(
        "set_ambiguous",
        &text,
        &[
            "uncertainty.deterministic",
            "give exactly one of: lower/upper (a box), H/h (a polytope), from_mismatch",
        ],
    );
}

#[test]
fn w_does_not_contain_its_mean() {
    rejects(
        "w_no_mean",
        &dcdc_with(W_BOX, "lower = [0.05, -0.1]\nupper = [0.1, 0.1]"),
        &[
            "uncertainty.stochastic",
            "W does not contain the mean of w (which must be 0)",
            "lower[1] = 0.05",
        ],
    );
}

#[test]
fn w_not_symmetric_about_its_mean() {
    rejects(
        "w_asymmetric",
        &dcdc_with(
            W_BOX,
            "H = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]\nh = [0.1, 0.05, 0.1, 0.1]",
        ),
        &[
            "uncertainty.stochastic",
            "W is not symmetric about the mean of w (which must be 0)",
            "violates row 2 of H w <= h by 0.050000",
        ],
    );
}

#[test]
fn w_too_small_for_distribution() {
    // W = {0}: no Gaussian proposal ever lands in it.
    rejects(
        "w_too_small",
        &dcdc_with(W_BOX, "lower = [0.0, 0.0]\nupper = [0.0, 0.0]"),
        &[
            "uncertainty.stochastic",
            "the rejection sampler accepts only 0.00e0 of its proposals (minimum 1e-4)",
            "W is too small for this distribution",
        ],
    );
}

#[test]
fn unknown_distribution() {
    rejects(
        "unknown_distribution",
        &dcdc_with(
            "distribution = \"truncated_gaussian\"",
            "distribution = \"laplace\"",
        ),
        &[
            "uncertainty.stochastic.distribution",
            "unknown distribution \"laplace\"",
            "expected \"truncated_gaussian\", \"uniform\", \"beta\", \"mixture\" or \"empirical\"",
        ],
    );
}

#[test]
fn distribution_option_mismatch() {
    rejects(
        "distribution_option",
        &dcdc_with("covariance = [[0.2, 0.0], [0.0, 0.2]]\n", ""),
        &[
            "uncertainty.stochastic.covariance",
            "required for truncated_gaussian",
        ],
    );
}

#[test]
fn horizon_zero() {
    rejects(
        "horizon_zero",
        &dcdc_with("horizon = 5", "horizon = 0"),
        &["controller.horizon", "must be at least 1"],
    );
}

#[test]
fn horizon_too_large() {
    rejects(
        "horizon_too_large",
        &dcdc_with("horizon = 5", "horizon = 100000000"),
        &[
            "controller.horizon",
            "N = 100000000 is too large: at most 1000",
        ],
    );
}

#[test]
fn sample_count_too_large() {
    rejects(
        "sample_count_too_large",
        &dcdc_with(
            ESTIMATOR,
            "estimator = { kind = \"kalman\" }\ntightening = { samples = 1000000000000 }",
        ),
        &[
            "controller.tightening.samples",
            "1000000000000 samples exceed controller.tightening.max_samples = 2000000",
        ],
    );
}

#[test]
fn feedback_wrong_shape() {
    rejects(
        "feedback_wrong_shape",
        &dcdc_with("feedback = \"lqr\"", "feedback = [[-0.28]]"),
        &["controller.feedback", "K must be a 1x2 matrix", "found 1x1"],
    );
}

#[test]
fn schedule_value_wrong_length() {
    rejects(
        "schedule_value_wrong_length",
        &dcdc_with(
            "reference = [{ from_step = 0, value = [0.0] }]",
            "reference = [{ from_step = 0, value = [0.0, 1.0] }]",
        ),
        &[
            "simulation.reference[0].value",
            "expected 1 entries, found 2",
        ],
    );
}

#[test]
fn steps_or_runs_zero() {
    rejects(
        "steps_zero",
        &dcdc_with("steps = 40", "steps = 0"),
        &["simulation.steps", "must be at least 1"],
    );
}

#[test]
fn constraint_row_too_small_to_normalize() {
    // Not "the zero vector" (it is not), and not a division by zero later.
    rejects(
        "constraint_row_too_small_to_normalize",
        &dcdc_with("h = [1.0, 0.0]", "h = [1e-300, 0.0]"),
        &[
            "constraints.state[0].h",
            "largest entry 1e-300 is too small",
        ],
    );
}

#[test]
fn steps_or_runs_beyond_their_bound() {
    rejects(
        "steps_too_many",
        &dcdc_with("steps = 40", "steps = 100000000000"),
        &[
            "simulation.steps",
            "must be at most 10000000, got 100000000000",
        ],
    );
    rejects(
        "runs_too_many",
        &dcdc_with("runs = 100", "runs = 1000000000"),
        &[
            "simulation.runs",
            "must be at most 100000000, got 1000000000",
        ],
    );
    // Beyond TOML's integers (i64) the text does not parse at all; the key is still named.
    rejects(
        "runs_beyond_i64",
        &dcdc_with("runs = 100", "runs = 18446744073709551615"),
        &["simulation.runs", "number too large"],
    );
    rejects(
        "seed_beyond_i64",
        &dcdc_with("seed = 0", "seed = 18446744073709551615"),
        &["simulation.seed", "number too large"],
    );
}

#[test]
fn study_too_large() {
    rejects(
        "study_too_large",
        &dcdc_with("steps = 40", "steps = 10000000"),
        &[
            "simulation.runs",
            "100 realizations of 10000000 steps would need about",
            "GiB for the trajectories (at most 4 GiB)",
        ],
    );
}

// ---- Design ------------------------------------------------------------------------------

#[test]
fn non_stabilizable_pair() {
    rejects(
        "not_stabilizable",
        &dcdc_with(
            "A = [[0.98, 0.0075], [-0.143, 0.976]]\nB = [[4.778], [0.115]]",
            "A = [[1.2, 0.0], [0.0, 0.5]]\nB = [[0.0], [1.0]]",
        ),
        &["model.A, model.B", "the pair (A, B) is not stabilizable"],
    );
}

#[test]
fn failed_rank_condition() {
    rejects(
        "rank_condition",
        &dcdc_with(
            "C = [[0.0, 1.0]]\nD = [[0.0]]",
            "C = [[1.0, 0.0], [0.0, 1.0]]\nD = [[0.0], [0.0]]",
        ),
        &[
            "model.C, model.D",
            "rank condition of the target calculator (7) fails",
        ],
    );
}

#[test]
fn lqr_design_fails() {
    // The mode at 1 of A is not seen by Q: the Riccati equation has no stabilizing solution.
    rejects(
        "lqr_design_fails",
        &dcdc_with(
            "A = [[0.98, 0.0075], [-0.143, 0.976]]\nB = [[4.778], [0.115]]\nC = [[0.0, 1.0]]",
            "A = [[1.0, 0.0], [0.0, 0.5]]\nB = [[1.0], [1.0]]\nC = [[1.0, 0.0]]",
        )
        .replace(
            "Q = [[1.0, 0.0], [0.0, 10.0]]",
            "Q = [[0.0, 0.0], [0.0, 1.0]]",
        ),
        &[
            "LQR gain (DARE for controller.Q, controller.R)",
            "the Riccati solution is not stabilizing",
        ],
    );
}

#[test]
fn feedback_not_stabilizing() {
    rejects(
        "feedback_not_stabilizing",
        &dcdc_with("feedback = \"lqr\"", "feedback = [[0.0, 5.0]]"),
        &[
            "controller.feedback",
            "spectral radius 2.222009 >= 1",
            "K must stabilize (A, B)",
        ],
    );
}

#[test]
fn tightening_empties_a_constraint_set() {
    // A mismatch of ±2 on both states: the input tubes μ_i exceed the input bounds.
    let text = with_d("lower = [-2.0, -2.0]\nupper = [2.0, 2.0]");
    rejects(
        "tightening_empties",
        &text,
        &[
            "is empty after tightening",
            "constraints.input row 0",
            "relaxed by",
        ],
    );
}

#[test]
fn tightening_leaves_no_steady_state_margin() {
    // x1 <= -0.5: the tightened set is a nonempty half-plane that excludes the origin.
    rejects(
        "no_steady_state_margin",
        // With D given as a box: a derived D's region rows would empty the set first.
        &box_d(&dcdc_with(
            "h = [1.0, 0.0]\nf = 2.0",
            "h = [1.0, 0.0]\nf = -0.5",
        )),
        &[
            "constraints.state[0]",
            "the tightening leaves no margin for steady states: -0.5 - ",
            "<= 0",
        ],
    );
}

#[test]
fn scenario_approach_needs_too_many_samples() {
    rejects(
        "too_many_samples",
        &dcdc_with("f = 2.0\nepsilon = 0.2", "f = 2.0\nepsilon = 0.0000001"),
        &[
            "constraints.state[0].epsilon",
            "the scenario approach needs more than 2000000 samples",
        ],
    );
}

#[test]
fn recursion_options_conflict() {
    rejects(
        "recursion_options_conflict",
        &dcdc_with(
            "[controller.rtmpc]",
            "[controller.dsrmpc]\ntightening = \"recursive\"\nfirst_step_constraint = true\n\n[controller.rtmpc]",
        ),
        &[
            "controller.dsrmpc.first_step_constraint",
            "cannot be combined with tightening = \"recursive\"",
        ],
    );
}

#[test]
fn unknown_recursion() {
    rejects(
        "unknown_recursion",
        &dcdc_with(
            "[controller.rtmpc]",
            "[controller.dsrmpc]\ntightening = \"robust\"\n\n[controller.rtmpc]",
        ),
        &["controller.dsrmpc.tightening", "unknown variant `robust`"],
    );
}

#[test]
fn simulation_controllers_invalid() {
    let with = |list: &str| {
        dcdc_with(
            "reference = [{ from_step = 0, value = [0.0] }]",
            &format!("controllers = {list}\nreference = [{{ from_step = 0, value = [0.0] }}]"),
        )
    };
    rejects(
        "simulation_controllers_invalid",
        &with("[\"dsrmpc\", \"mpc9000\"]"),
        &[
            "simulation.controllers",
            "unknown controller \"mpc9000\"; available: dsrmpc, rtmpc, smpc, nominal, dsrmpc_recursive, dsrmpc_first_step",
        ],
    );
    rejects(
        "simulation_controllers_twice",
        &with("[\"dsrmpc\", \"dsrmpc\"]"),
        &["simulation.controllers", "names \"dsrmpc\" twice"],
    );
    rejects(
        "simulation_controllers_empty",
        &with("[]"),
        &["simulation.controllers", "is empty"],
    );
}

/// The recursive tubes grow towards the robust tube, which does not fit the derived D of
/// dcdc.toml (E reaches x1 = 2.08 > 2 with the LQR gain): a not-applicable reason, named.
#[test]
fn recursion_does_not_fit() {
    // x1 in [-1, 2]: the recursive tubes grow towards the robust tube's and leave no state for
    // the plan. (With x1 <= 2 alone they leave steady states with x1 < 0, and the variant is
    // designed: the λ-scaled steady states need an interior point, not the origin.)
    let lower =
        "[[constraints.state]]\nh = [-1.0, 0.0]\nf = 1.0\nepsilon = 0.2\n\n[constraints.input]";
    let text = dcdc_with(
        "[controller.rtmpc]",
        "[controller.dsrmpc]\ntightening = \"recursive\"\n\n[controller.rtmpc]",
    )
    .replacen("[constraints.input]", lower, 1);
    rejects(
        "recursion_does_not_fit",
        &text,
        &[
            "dsrmpc: the recursive tubes of Section 4.5",
            "leave no room",
            "is empty after tightening",
        ],
    );
    // In a study of several controllers the variant is skipped with that reason.
    let s = Scenario::from_toml_str(&dcdc_with("[constraints.input]", lower), "lower").unwrap();
    let (designs, skipped) = dsmpc::study::Study::builder(&s)
        .candidates(&[ControllerKind::Dsrmpc, ControllerKind::DsrmpcFirstStep])
        .design()
        .unwrap();
    assert_eq!(designs.len(), 1);
    assert_eq!(skipped.len(), 1);
    assert_eq!(skipped[0].kind, ControllerKind::DsrmpcFirstStep);
    assert!(
        skipped[0].reason.contains("not applicable"),
        "{}",
        skipped[0].reason
    );
}

/// dcdc.toml with D given as the paper's box instead of derived over an operating region.
fn box_d(text: &str) -> String {
    let line = text
        .lines()
        .find(|l| l.starts_with("from_mismatch = "))
        .expect("dcdc.toml derives D");
    text.replace(line, "lower = [-0.02, -0.02]\nupper = [0.15, 0.15]")
}

/// Issue 23, item 3: D derived over a region bounds the mismatch only there, so x0 must lie in
/// it (the OCP's region rows start at step 1).
#[test]
fn x0_outside_the_region_of_d() {
    rejects(
        "x0_outside_region",
        &dcdc_with("x0 = [2.5, 2.8]", "x0 = [2.5, 3.2]"),
        &[
            "simulation.x0",
            "x0[1] = 3.2 lies outside the operating region [-3, 3] over which D was derived",
        ],
    );
}

#[test]
fn initial_state_infeasible() {
    // With D given as a box (a derived D refuses an x0 outside its region at load).
    let text = box_d(&dcdc_with("x0 = [2.5, 2.8]", "x0 = [10.0, 10.0]"));
    let out = scratch_out("initial_state_infeasible");
    rejects_with(
        "initial_state_infeasible",
        &text,
        &[
            "run",
            "--controller",
            "dsrmpc",
            "--runs",
            "1",
            "--quiet",
            "--out",
            &out,
        ],
        &[
            "simulation.x0",
            "the OCP of dsrmpc is infeasible at the initial state x0 = [10, 10]",
        ],
    );
    assert!(
        !std::path::Path::new(&out).join("summary.json").exists(),
        "no study may be written"
    );
}

// ---- Command line ------------------------------------------------------------------------

#[test]
fn unknown_controller_name() {
    // The library's parse names no flag; the command line adds `--controller` (below).
    let err = "mpc9000"
        .parse::<ControllerKind>()
        .expect_err("unknown name");
    assert_eq!(
        err.to_string(),
        "unknown controller \"mpc9000\"; available: dsrmpc, rtmpc, smpc, nominal, dsrmpc_recursive, dsrmpc_first_step"
    );
    check_cli(
        "unknown_controller_name",
        &dsmpc(&[
            "run",
            "--controller",
            "mpc9000",
            "--runs",
            "1",
            "--quiet",
            "--out",
            &scratch_out("unknown_controller_name"),
        ]),
        &[
            "--controller",
            "unknown controller \"mpc9000\"",
            "available: dsrmpc, rtmpc, smpc, nominal",
        ],
    );
}

#[test]
fn unknown_solver_name() {
    check_cli(
        "unknown_solver_name",
        &dsmpc(&[
            "run",
            "--solver",
            "cplex",
            "--runs",
            "1",
            "--quiet",
            "--out",
            &scratch_out("unknown_solver_name"),
        ]),
        &[
            "--solver",
            "unknown solver \"cplex\"",
            "expected \"active-set\" or \"clarabel\"",
        ],
    );
}

#[test]
fn usage_error_exits_2() {
    check_cli(
        "usage_error",
        &dsmpc(&["run", "--runs", "many"]),
        &["--runs", "invalid value 'many'"],
    );
}

#[test]
fn bad_names() {
    let model = "[model]";
    assert_eq!(dsmpc::scenario::DEFAULT_SCENARIO.matches(model).count(), 1);
    let with = |line: &str| {
        dsmpc::scenario::DEFAULT_SCENARIO.replacen(model, &format!("{model}\n{line}\n#"), 1)
    };
    rejects(
        "bad_names",
        &with("state_names = [\"i_L\"]"),
        &[
            "model.state_names",
            "expected 2 names (one per state), found 1",
        ],
    );
    rejects(
        "bad_names_twice",
        &with("output_names = [\" \"]"),
        &["model.output_names", "name 1 is empty"],
    );
    rejects(
        "bad_names_duplicate",
        &with("state_names = [\"v\", \"v \"]"),
        &["model.state_names", "names 1 and 2 are both \"v\""],
    );
    rejects(
        "bad_names_control",
        &with("state_names = [\"a\", \"b\\u0007\"]"),
        &["model.state_names", "contains a control character"],
    );
}

/// The keys of issue 14: the empirical distribution's samples and the radii of from_mismatch.
#[test]
fn empirical_samples_and_mismatch_radii_are_checked() {
    let gauss = "distribution = \"truncated_gaussian\"\ncovariance = [[0.2, 0.0], [0.0, 0.2]]";
    for (name, w, needles) in [
        (
            "empirical_without_samples",
            "distribution = \"empirical\"",
            &["uncertainty.stochastic.samples", "required for empirical"][..],
        ),
        (
            "empirical_outside_w",
            "distribution = \"empirical\"\nsamples = [[0.05, 0.0], [-0.05, 0.2], [0.0, -0.2]]",
            &["uncertainty.stochastic.samples", "sample 2 lies outside W"][..],
        ),
        (
            "empirical_not_centred",
            "distribution = \"empirical\"\nsamples = [[0.05, 0.01], [-0.04, 0.01]]",
            &[
                "uncertainty.stochastic.samples",
                "mean of component 1",
                "mean zero",
            ][..],
        ),
        (
            "empirical_wrong_length",
            "distribution = \"empirical\"\nsamples = [[0.05], [-0.05]]",
            &[
                "uncertainty.stochastic.samples",
                "2 entries (one per state), found 1",
            ][..],
        ),
        (
            "samples_with_uniform",
            "distribution = \"uniform\"\nsamples = [[0.05, 0.0], [-0.05, 0.0]]",
            &[
                "uncertainty.stochastic.samples",
                "used only by the empirical distribution",
            ][..],
        ),
    ] {
        rejects(name, &dcdc_with(gauss, w), needles);
    }
    for (name, radius, needles) in [
        (
            "negative_radius",
            "delta_A_radius = [[0.0, -0.01], [0.0, 0.0]], ",
            &[
                "uncertainty.deterministic.from_mismatch.delta_A_radius",
                "a radius must be >= 0",
            ][..],
        ),
        (
            "radius_shape",
            "delta_B_radius = [[0.01, 0.0], [0.0, 0.0]], ",
            &["uncertainty.deterministic.from_mismatch.delta_B_radius"][..],
        ),
    ] {
        rejects(
            name,
            &dcdc_with(
                "from_mismatch = { ",
                &format!("from_mismatch = {{ {radius}"),
            ),
            needles,
        );
    }
}

/// An empirical W from the scenario file is what it says: its second moment is the samples'.
#[test]
fn empirical_distribution_loads_and_designs() {
    let text = dcdc_with(
        "distribution = \"truncated_gaussian\"\ncovariance = [[0.2, 0.0], [0.0, 0.2]]",
        "distribution = \"empirical\"\nsamples = [[0.1, 0.05], [-0.1, -0.05], [0.02, -0.08], [-0.02, 0.08]]",
    );
    let sc = dsmpc::scenario::Scenario::from_toml_str(&text, "empirical").unwrap();
    let m = sc.problem.w.second_moment();
    assert!((m[(0, 0)] - (0.02 + 0.0008) / 4.0).abs() < 1e-15);
    assert!((m[(0, 1)] - (0.01 - 0.0032) / 4.0).abs() < 1e-15);
    dsmpc::controller::TrackingDesign::new(&sc.problem, dsmpc::controller::ControllerKind::Dsrmpc)
        .unwrap();
}

/// The embedded list of shipped scenarios (`SHIPPED_SCENARIOS`, what Python's
/// `dsmpc.scenarios` loads) is exactly `scenarios/*.toml`: a file added there and not embedded
/// fails here; every one loads.
#[test]
fn shipped_scenarios_are_every_file_in_scenarios() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("scenarios");
    let mut files: Vec<(String, String)> = std::fs::read_dir(&dir)
        .unwrap()
        .filter_map(|e| e.ok())
        .map(|e| e.path())
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .map(|p| {
            (
                p.file_stem().unwrap().to_string_lossy().into_owned(),
                std::fs::read_to_string(&p).unwrap(),
            )
        })
        .collect();
    files.sort();
    let mut shipped: Vec<(String, String)> = dsmpc::scenario::SHIPPED_SCENARIOS
        .iter()
        .map(|(n, t)| (n.to_string(), t.to_string()))
        .collect();
    shipped.sort();
    assert_eq!(
        shipped.iter().map(|s| &s.0).collect::<Vec<_>>(),
        files.iter().map(|s| &s.0).collect::<Vec<_>>()
    );
    for ((name, text), (_, file)) in shipped.iter().zip(&files) {
        assert_eq!(text, file, "{name}");
        Scenario::from_toml_str(text, name).unwrap_or_else(|e| panic!("{name}: {e}"));
    }
}

/// State constraints that are not empty but miss the operating region D is derived over:
/// the error names the region, not "the state constraint set is empty" (which it is not).
#[test]
fn constraints_outside_the_operating_region() {
    let text = dcdc_with(
        "h = [1.0, 0.0]\nf = 2.0",
        "h = [1.0, 0.0]\nf = -20.0\nepsilon = 0.2\n\n[[constraints.state]]\nh = [-1.0, 0.0]\nf = 25.0",
    );
    rejects(
        "constraints_outside_the_operating_region",
        &text,
        &[
            "uncertainty.deterministic.from_mismatch.state_lower",
            "has no point in common with the state constraints",
        ],
    );
    // Rows that are empty by themselves are still said to be.
    let text = dcdc_with(
        "h = [1.0, 0.0]\nf = 2.0",
        "h = [1.0, 0.0]\nf = -20.0\nepsilon = 0.2\n\n[[constraints.state]]\nh = [-1.0, 0.0]\nf = 19.0",
    );
    rejects(
        "constraints_empty_by_themselves",
        &text,
        &["constraints.state: the state constraint set {x : H x <= f} is empty"],
    );
}
