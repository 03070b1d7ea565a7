//! Issue 23, item 3: D derived over an operating region bounds the mismatch only there, so the
//! region's rows are hard rows of the OCP, tightened for D ⊕ W
//! ([`dsmpc::design::Constraints::with_region`]). Along closed loops of the model with
//! x⁺ = A x + B u + δ, δ drawn near the vertices of Δ = D ⊕ W (every d ∈ D, w ∈ W is allowed):
//! - after every feasible step, x⁺ lies in the region for *every* vertex δ of Δ (so d_{k+1} ∈ D
//!   is not an assumption but a consequence), for plain DS-RMPC and its recursive variants,
//!   which also never lose feasibility;
//! - without the region's rows the same loops leave the region (the check can fail).

mod common;

use std::sync::Arc;

use nalgebra::DVector;

use dsmpc::controller::{ControllerKind, RegionEnforcement, TrackingDesign};
use dsmpc::design::{Constraints, Problem};
use dsmpc::scenario::DeterministicSource;
use dsmpc::scenario::Scenario;

fn scenario() -> Scenario {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_recursive.toml");
    Scenario::from_file(std::path::Path::new(path)).unwrap()
}

/// The region's box of the scenario (its D is derived from a mismatch bound).
fn region(s: &Scenario) -> (DVector<f64>, DVector<f64>) {
    match &s.d_source {
        DeterministicSource::FromMismatch(b) => (
            b.state_region.lower().clone(),
            b.state_region.upper().clone(),
        ),
        _ => panic!("dcdc_recursive derives D over a region"),
    }
}

/// Closed loops of the model towards `setpoint` with δ near the corners of Δ
/// ([`common::delta::closed_loops`]); after each feasible step, the largest excess of
/// A x + B u + v over the region's box, over the vertices v of Δ. Returns (that excess,
/// infeasible steps).
fn worst_excess(s: &Scenario, d: &Arc<TrackingDesign>, setpoint: f64, runs: usize) -> (f64, usize) {
    let (_, _, verts) = common::delta::delta_box(s);
    let (rlo, rhi) = region(s);
    let model = &s.problem.model;
    let (n, m) = (model.n_states(), model.n_inputs());
    let mut worst = f64::NEG_INFINITY;
    let (_, infeasible) = common::delta::closed_loops(s, d, runs, setpoint, |x, y, _| {
        let u = &d.feedback.k * x + y.rows(d.c_offset, m);
        for v in &verts {
            let xn = model.a() * x + model.b() * &u + v;
            for i in 0..n {
                worst = worst.max(xn[i] - rhi[i]).max(rlo[i] - xn[i]);
            }
        }
    });
    (worst, infeasible)
}

/// The scenario's setpoint (2.7, under the chance row x2 <= 2.8) and one near the region's
/// lower edge in x2 (-0.9 against x2 >= -1), which the region's rows keep the plan away from.
const SETPOINTS: [f64; 2] = [2.7, -0.9];

#[test]
fn the_regions_rows_keep_every_successor_in_the_region() {
    let s = scenario();
    assert_eq!(s.problem.constraints.region_rows, 4);
    for kind in [
        ControllerKind::Dsrmpc,
        ControllerKind::DsrmpcRecursive,
        ControllerKind::DsrmpcFirstStep,
    ] {
        let d = Arc::new(TrackingDesign::new(&s.problem, kind).unwrap());
        let expected = if kind == ControllerKind::Dsrmpc {
            RegionEnforcement::EnforcedAtFeasibleSteps
        } else {
            RegionEnforcement::Enforced
        };
        assert_eq!(d.region_enforcement(), expected, "{}", kind.name());
        for sp in SETPOINTS {
            let (worst, infeasible) = worst_excess(&s, &d, sp, 20);
            eprintln!(
                "{} at {sp}: worst excess {worst:e}, {infeasible} infeasible",
                kind.name()
            );
            assert!(
                worst <= 1e-9,
                "{} at setpoint {sp}: a successor leaves the region by {worst:e}",
                kind.name()
            );
            if kind != ControllerKind::Dsrmpc {
                assert_eq!(infeasible, 0, "{} lost feasibility", kind.name());
            }
        }
    }
}

/// The same loops with the region's rows removed: successors leave the region, so the test
/// above can fail.
#[test]
fn without_the_regions_rows_the_loop_leaves_the_region() {
    let s = scenario();
    let c = &s.problem.constraints;
    let r = c.given_rows();
    let given = Constraints::new(
        c.h.rows(0, r).into_owned(),
        c.f.rows(0, r).into_owned(),
        c.eps_x[..r].to_vec(),
        c.g.clone(),
        c.g_rhs.clone(),
        c.eps_u,
    )
    .unwrap();
    let p = Problem::new(
        s.problem.model.clone(),
        s.problem.d_set.clone(),
        s.problem.w.clone(),
        given,
        s.problem.controller.clone(),
    )
    .unwrap();
    let d = Arc::new(TrackingDesign::new(&p, ControllerKind::DsrmpcRecursive).unwrap());
    assert_eq!(d.region_enforcement(), RegionEnforcement::NoRegion);
    let (worst, _) = worst_excess(&s, &d, SETPOINTS[1], 20);
    eprintln!("without the region's rows: worst excess {worst:e}");
    assert!(
        worst > 0.05,
        "without the region's rows the loop should leave the region; worst excess {worst:e}"
    );
}
