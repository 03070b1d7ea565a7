//! Bad scenario input: each case gives an error naming the key and the reason, exit status 2,
//! and no panic.

mod common;

use common::{dcdc_with, dsmpc, write_temp};
use dsmpc::scenario::Scenario;

/// Checks the library error and the CLI (`dsmpc design FILE`: exit 2, message on stderr).
fn rejects(name: &str, text: &str, needles: &[&str]) {
    let err = match Scenario::from_toml_str(text, name) {
        Err(e) => dsmpc::Error::from(e),
        Ok(s) => match dsmpc::controller::TrackingDesign::new(
            &s.problem,
            dsmpc::controller::ControllerKind::Dsrmpc,
        ) {
            Err(e) => dsmpc::Error::from(e),
            Ok(_) => panic!("{name}: scenario was accepted"),
        },
    };
    let msg = err.to_string();
    for n in needles {
        assert!(msg.contains(n), "{name}: '{msg}' does not mention '{n}'");
    }
    assert!(err.is_invalid_input());
    let path = write_temp(name, text);
    let out = dsmpc(&[
        "design",
        "--controller",
        "dsrmpc",
        path.to_str().expect("utf-8 path"),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{name}: stderr: {stderr}");
    assert!(!stderr.contains("panicked"), "{name}: {stderr}");
    for n in needles {
        assert!(stderr.contains(n), "{name}: stderr '{stderr}' lacks '{n}'");
    }
}

#[test]
fn wrong_dimensions() {
    rejects(
        "wrong_dimensions",
        &dcdc_with("B = [[4.778], [0.115]]", "B = [[4.778]]"),
        &["model.B", "expected 2 rows"],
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
        &["model.A", "ragged"],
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
        &["model.A", "not a finite number"],
    );
}

#[test]
fn probability_outside_unit_interval() {
    rejects(
        "probability",
        &dcdc_with("f = 3.0\nepsilon = 0.2", "f = 3.0\nepsilon = 1.5"),
        &["constraints.state[1].epsilon", "(0, 1)"],
    );
}

#[test]
fn empty_set() {
    let text = with_d(
        "H = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]\nh = [-1.0, -1.0, 1.0, 1.0]",
    );
    rejects("empty_set", &text, &["uncertainty.deterministic", "empty"]);
}

#[test]
fn unbounded_set() {
    let text = with_d("H = [[1.0, 0.0], [0.0, 1.0]]\nh = [1.0, 1.0]");
    rejects(
        "unbounded_set",
        &text,
        &["uncertainty.deterministic", "unbounded"],
    );
}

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
fn failed_rank_condition() {
    rejects(
        "rank_condition",
        &dcdc_with(
            "C = [[0.0, 1.0]]\nD = [[0.0]]",
            "C = [[1.0, 0.0], [0.0, 1.0]]\nD = [[0.0], [0.0]]",
        ),
        &["rank condition", "(7)"],
    );
}

#[test]
fn non_stabilizable_pair() {
    rejects(
        "not_stabilizable",
        &dcdc_with(
            "A = [[0.98, 0.0075], [-0.143, 0.976]]\nB = [[4.778], [0.115]]",
            "A = [[1.2, 0.0], [0.0, 0.5]]\nB = [[0.0], [1.0]]",
        ),
        &["not stabilizable"],
    );
}

#[test]
fn unknown_key() {
    rejects(
        "unknown_key",
        &dcdc_with("horizon = 5", "horizon = 5\nhorizn = 6"),
        &["unknown field `horizn`", "line"],
    );
}

#[test]
fn not_toml_gives_line_and_column() {
    rejects(
        "not_toml",
        &dcdc_with("horizon = 5", "horizon = = 5"),
        &["line 43", "column"],
    );
}

#[test]
fn missing_file() {
    let out = dsmpc(&["design", "/nonexistent/scenario.toml"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("/nonexistent/scenario.toml") && stderr.contains("cannot read"));
}

#[test]
fn unknown_controller_name() {
    let out = dsmpc(&["run", "--controller", "mpc9000", "--runs", "1", "--quiet"]);
    assert_eq!(out.status.code(), Some(2));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("--controller") && stderr.contains("mpc9000"),
        "{stderr}"
    );
}

#[test]
fn usage_error_exits_2() {
    let out = dsmpc(&["run", "--runs", "many"]);
    assert_eq!(out.status.code(), Some(2));
}
