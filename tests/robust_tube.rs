//! Robust tube MPC's tightening on a case worked out by hand.
//!
//! x⁺ = 0.9 x + u + d + w, K = −0.4 (so Φ = 0.5), D = [−0.5, 0.5], W = U[−0.5, 0.5]: Δ = [−1, 1],
//! F_∞ = [−2, 2]. Raković's α(s) = 0.5^s and E = (1 − α)⁻¹ ⊕_{i<s} 0.5^i Δ = [−2, 2] exactly.
//! With x ≤ 3 and |u| ≤ 2: X ⊖ E = {x ≤ 1}, U ⊖ KE = {|v| ≤ 2 − 0.8}.

use dsmpc::controller::{ControllerKind, TrackingDesign};
use dsmpc::scenario::Scenario;

const SCALAR: &str = r#"
name = "scalar"
[model]
A = [[0.9]]
B = [[1.0]]
C = [[1.0]]
[uncertainty.deterministic]
lower = [-0.5]
upper = [0.5]
[uncertainty.stochastic]
distribution = "uniform"
lower = [-0.5]
upper = [0.5]
[[constraints.state]]
h = [1.0]
f = 3.0
epsilon = 0.1
[constraints.input]
G = [[1.0], [-1.0]]
g = [2.0, 2.0]
epsilon = 0.1
[controller]
horizon = 3
Q = [[1.0]]
R = [[1.0]]
feedback = [[-0.4]]
rpi_epsilon = 1e-6
[simulation]
x0 = [0.0]
steps = 5
runs = 1
"#;

#[test]
fn tightened_sets_match_the_definitions() {
    let s = Scenario::from_toml_str(SCALAR, "scalar").unwrap();
    let d = TrackingDesign::new(&s.problem, ControllerKind::Rtmpc).unwrap();
    let e = d.rpi.as_ref().unwrap();
    // Stopping rule: the smallest s with 0.5^s <= ε/(ε + M(s)), M(s) = 2(1 − 0.5^s).
    let rule = |s: i32| {
        let a = 0.5f64.powi(s);
        a <= 1e-6 / (1e-6 + 2.0 * (1.0 - a))
    };
    assert!(rule(e.s as i32) && !rule(e.s as i32 - 1), "s = {}", e.s);
    assert!((e.alpha - 0.5f64.powi(e.s as i32)).abs() < 1e-15);
    assert!((e.m - 2.0 * (1.0 - 0.5f64.powi(e.s as i32))).abs() < 1e-12);
    assert!((e.bounding_box.lower()[0] + 2.0).abs() < 1e-7);
    assert!((e.bounding_box.upper()[0] - 2.0).abs() < 1e-7);
    // X ⊖ E and U ⊖ KE.
    assert!((d.state_bar[0] - 2.0).abs() < 1e-7, "{}", d.state_bar[0]);
    assert!((d.input_bar[0] - 0.8).abs() < 1e-7 && (d.input_bar[1] - 0.8).abs() < 1e-7);
    // The same back-off at every prediction step (robust tubes do not depend on i).
    assert!(d
        .state_backoff
        .iter()
        .skip(1)
        .all(|b| (b[0] - 2.0).abs() < 1e-7));
    // The QP's initial-state rows are E's H-representation: x − z_0 ∈ [−2, 2].
    assert!(d.c_offset == 1);
}

#[test]
fn design_json_reports_rpi_and_robust_tightening() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_small_d.toml");
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
        .args(["design", "--json", path])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    for k in ["s", "alpha", "M", "H", "h", "bounding_box"] {
        assert!(v["rpi"].get(k).is_some(), "rpi.{k}");
    }
    assert!(v["rpi"]["bounding_box"]["lower"].is_array());
    assert_eq!(v["robust_tightening"]["state"].as_array().unwrap().len(), 2);
    assert_eq!(v["robust_tightening"]["input"].as_array().unwrap().len(), 2);
    for c in ["dsrmpc", "rtmpc", "smpc", "nominal"] {
        assert!(v["controllers"].get(c).is_some(), "controllers.{c}");
    }
}

#[test]
fn design_says_plainly_when_robust_tubes_leave_no_room() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_dsmpc"))
        .args(["design"])
        .output()
        .unwrap();
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("rtmpc not designed") && s.contains("no room"),
        "{s}"
    );
}
