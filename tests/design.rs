//! The offline design of DS-RMPC on the DC-DC scenario and its JSON export.

mod common;

use common::dsmpc;
use dsmpc::controller::{ControllerKind, TrackingDesign};
use dsmpc::linalg::spectral_radius;
use dsmpc::scenario::Scenario;

#[test]
fn derived_d_is_the_interval_bound() {
    let s = Scenario::default_dcdc().unwrap();
    let dsmpc::uncertainty::DisturbanceSet::Box(b) = &s.problem.d_set else {
        panic!("D is a box")
    };
    let expect_lo = [-0.076, -0.06];
    let expect_hi = [0.176, 0.16];
    for i in 0..2 {
        assert!((b.lower()[i] - expect_lo[i]).abs() < 1e-12);
        assert!((b.upper()[i] - expect_hi[i]).abs() < 1e-12);
    }
}

#[test]
fn design_quantities_are_consistent() {
    let s = Scenario::default_dcdc().unwrap();
    let d = TrackingDesign::new(&s.problem, ControllerKind::Dsrmpc).unwrap();
    let fb = &d.feedback;
    // LQR: Φ stable, P solves the Lyapunov equation of Section 4.1.
    assert!(fb.spectral_radius < 1.0);
    assert!((spectral_radius(&fb.phi) - fb.spectral_radius).abs() < 1e-12);
    let q = &s.problem.controller.q;
    let r = &s.problem.controller.r;
    let res = &fb.p - fb.phi.transpose() * &fb.p * &fb.phi - q - fb.k.transpose() * r * &fb.k;
    assert!(res.norm() < 1e-9 * fb.p.norm());
    // η_0 = 0, μ_0 = 0; η^d increasing, bounded by η̄^d.
    let t = d.tubes.as_ref().unwrap();
    assert!(t.eta[0].norm() == 0.0 && t.mu[0].norm() == 0.0);
    for i in 1..t.eta_d.len() {
        for j in 0..2 {
            assert!(t.eta_d[i][j] >= t.eta_d[i - 1][j] - 1e-15);
            assert!(t.eta_d[i][j] <= t.eta_bar_d[j] + 1e-12);
            assert!(t.eta[i][j] <= t.eta_bar[j] + 1e-9 || i < t.exact_steps);
        }
    }
    // η_1^d is the support of D along each row: D's upper bounds.
    assert!((t.eta_d[1][0] - 0.176).abs() < 1e-12);
    assert!((t.eta_d[1][1] - 0.16).abs() < 1e-12);
    // η_1^w is the 0.8-quantile of one truncated-Gaussian component (≈ uniform on [-0.1, 0.1]:
    // 0.06), estimated conservatively by the scenario approach.
    assert!(
        t.eta_w[1][0] > 0.058 && t.eta_w[1][0] < 0.066,
        "{}",
        t.eta_w[1][0]
    );
    // The terminal set is finitely determined and contains the origin with θ̃ = 0.
    let zero = nalgebra::DVector::zeros(d.terminal.a.ncols());
    assert!((&d.terminal.a * zero - &d.terminal.b).max() < 0.0);
}

#[test]
fn design_json_has_the_interface_keys() {
    let out = dsmpc(&["design", "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    for key in [
        "K",
        "P",
        "spectral_radius",
        "D",
        "eta",
        "eta_d",
        "eta_w",
        "mu",
        "terminal",
    ] {
        assert!(v.get(key).is_some(), "missing key {key}");
    }
    assert!(v["D"]["lower"].is_array() && v["D"]["upper"].is_array());
    assert!(v["terminal"]["constraints"].is_object());
    assert!(v["terminal"]["n_star"].is_u64());
    // One array per prediction step, one value per constraint row.
    let eta = v["eta"].as_array().unwrap();
    assert!(eta.len() > 5);
    // Two chance rows, then the operating region's four hard rows, whose η_1 is σ_{D⊕W}(h).
    assert_eq!(eta[1].as_array().unwrap().len(), 6);
    let rows = v["state_rows"].as_array().unwrap();
    assert_eq!(rows[2]["name"], "the region's x1 <= 3");
    assert_eq!(
        (rows[2]["hard"].as_bool(), rows[0]["hard"].as_bool()),
        (Some(true), Some(false))
    );
    let eta1_region = eta[1][2].as_f64().unwrap();
    assert!((eta1_region - (0.176 + 0.1)).abs() < 1e-12, "{eta1_region}");
    assert_eq!(
        v["controllers"]["dsrmpc"]["region"]["enforcement"],
        "enforced_at_feasible_steps"
    );
    assert_eq!(v["mu"][1].as_array().unwrap().len(), 2);
    // DC-DC's W is a box with independent truncated Gaussians: E[ww'] in closed form.
    assert_eq!(v["W_second_moment_exact"], true);
    assert_eq!(v["W_second_moment_margin"], 0.0);
    assert!(v["W_second_moment_beta"].is_null());
    assert_eq!(v["W_second_moment_samples"], 0);
}

#[test]
fn estimated_second_moment_is_reported_with_its_margin() {
    // The same W = [−0.1, 0.1]² written as a polytope: a truncated Gaussian on a polytope has
    // no exact method, so E[ww'] is a Monte Carlo estimate with the Hoeffding margin of
    // R = ‖(0.1, 0.1)‖ = √0.02.
    let text = common::dcdc_with(
        "lower = [-0.1, -0.1]\nupper = [0.1, 0.1]",
        "H = [[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]]\nh = [0.1, 0.1, 0.1, 0.1]",
    );
    let path = common::write_temp("design_estimated_moment", &text);
    let path = path.to_str().unwrap();
    let out = dsmpc(&["design", path, "--json"]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    let delta = dsmpc::uncertainty::second_moment_margin(0.02f64.sqrt(), 200_000, 2, 1e-6);
    assert_eq!(v["W_second_moment_exact"], false);
    let margin = v["W_second_moment_margin"].as_f64().unwrap();
    assert!(
        (margin - delta).abs() < 1e-15 * delta,
        "{margin} vs {delta}"
    );
    assert_eq!(v["W_second_moment_beta"], 1e-6);
    assert_eq!(v["W_second_moment_samples"], 200_000);
    let out = dsmpc(&["design", path]);
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(
        s.contains("Monte Carlo, 200000 samples; E[w w'] <= this + 4.818e-4 I with probability >= 1 - 1e-6"),
        "{s}"
    );
}

#[test]
fn design_text_prints_the_d_box() {
    let out = dsmpc(&["design"]);
    assert!(out.status.success());
    let s = String::from_utf8_lossy(&out.stdout);
    assert!(s.contains("-0.076000") && s.contains("0.176000"), "{s}");
    assert!(s.contains("N* ="));
    assert!(s.contains("E[w w'] =") && s.contains("  (exact)"), "{s}");
}
