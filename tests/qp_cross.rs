//! Cross-validation of the active-set solver against Clarabel on every controller's QPs along
//! Monte Carlo trajectories: same minimizer and objective within 1e-7, same infeasibility verdict.

use std::sync::{Arc, Mutex};

use nalgebra::{DMatrix, DVector};

use dsmpc::controller::{ControllerKind, TrackingDesign, TrackingMpc};
use dsmpc::qp::{ActiveSetQp, ClarabelQp, QpSolver, QpStatus};
use dsmpc::scenario::Scenario;
use dsmpc::sim::{disturbance_sequence, simulate};

#[derive(Default)]
struct Log {
    /// Entries of y before c_0: z_0, or E's generator weights (compared separately: the
    /// weights of one z_0 are told apart only by a small ridge, so they are ill-determined).
    skip: usize,
    max_dweights: f64,
    /// Offset of the certificate plan of the first-step constraint (compared separately: it
    /// does not enter the cost but for a ridge of 1e-6, so it is ill-determined too).
    certificate: Option<usize>,
    max_dcertificate: f64,
    solved: usize,
    infeasible: usize,
    max_dy: f64,
    max_dobj: f64,
    mismatched_status: usize,
}

/// Solves with both backends, compares, and hands the active-set result to the controller.
struct CrossCheck {
    fast: ActiveSetQp,
    reference: ClarabelQp,
    h: DMatrix<f64>,
    log: Arc<Mutex<Log>>,
    y_ref: DVector<f64>,
}

impl QpSolver for CrossCheck {
    fn solve(&mut self, q: &DVector<f64>, b: &DVector<f64>, y: &mut DVector<f64>) -> QpStatus {
        let s1 = self.fast.solve(q, b, y);
        let s2 = self.reference.solve(q, b, &mut self.y_ref);
        let mut log = self.log.lock().unwrap();
        if s1 != s2 {
            log.mismatched_status += 1;
        } else if s1 == QpStatus::Solved {
            log.solved += 1;
            let obj = |v: &DVector<f64>| 0.5 * (v.transpose() * &self.h * v)[(0, 0)] + q.dot(v);
            let scale = 1.0 + y.amax();
            let k = log.skip;
            let end = log.certificate.unwrap_or(y.len());
            let tail = end - k;
            let dy = (y.rows(k, tail) - self.y_ref.rows(k, tail)).amax() / scale;
            if end < y.len() {
                let dc = (y.rows(end, y.len() - end) - self.y_ref.rows(end, y.len() - end)).amax()
                    / scale;
                log.max_dcertificate = log.max_dcertificate.max(dc);
            }
            log.max_dy = log.max_dy.max(dy);
            if k > 0 {
                let dw = (y.rows(0, k) - self.y_ref.rows(0, k)).amax() / scale;
                log.max_dweights = log.max_dweights.max(dw);
            }
            log.max_dobj = log
                .max_dobj
                .max((obj(y) - obj(&self.y_ref)).abs() / (1.0 + obj(&self.y_ref).abs()));
        } else {
            log.infeasible += 1;
        }
        s1
    }
    fn n_variables(&self) -> usize {
        self.fast.n_variables()
    }
    fn n_constraints(&self) -> usize {
        self.fast.n_constraints()
    }
}

fn check(scenario: &Scenario, kind: ControllerKind, runs: usize) {
    let d = Arc::new(TrackingDesign::new(&scenario.problem, kind).unwrap());
    let log = Arc::new(Mutex::new(Log {
        skip: if d.rpi.as_ref().is_some_and(|e| e.generators.is_some()) {
            d.c_offset
        } else {
            0
        },
        certificate: d.certificate.as_ref().map(|c| c.offset),
        ..Log::default()
    }));
    let pr = &scenario.problem;
    for r in 0..runs {
        let cc = CrossCheck {
            fast: ActiveSetQp::new(&d.qp.hessian, &d.qp.a, Default::default()).unwrap(),
            reference: ClarabelQp::new(&d.qp.hessian, &d.qp.a)
                .unwrap()
                .polished(&d.qp.hessian, &d.qp.a),
            h: d.qp.hessian.clone(),
            log: log.clone(),
            y_ref: DVector::zeros(d.qp.n_variables()),
        };
        let mut ctrl = TrackingMpc::builder(d.clone())
            .solver(Box::new(cc))
            .build()
            .unwrap();
        let ws = disturbance_sequence(&pr.w, 7, r as u64, scenario.simulation.steps);
        simulate(
            &mut ctrl,
            &scenario.plant,
            pr.model.c(),
            pr.model.d(),
            &scenario.simulation,
            &ws,
        )
        .unwrap();
    }
    let l = log.lock().unwrap();
    assert_eq!(
        l.mismatched_status, 0,
        "{kind:?}: backends disagree on feasibility"
    );
    assert!(l.solved > 0, "{kind:?}");
    eprintln!(
        "{} {kind:?}: {} solved, {} infeasible, max |dy| = {:e}, max |dobj| = {:e}, max |d weights| = {:e}, max |d certificate| = {:e}",
        scenario.name, l.solved, l.infeasible, l.max_dy, l.max_dobj, l.max_dweights, l.max_dcertificate
    );
    assert!(l.max_dy < 1e-7, "{kind:?}: max |dy| = {:e}", l.max_dy);
    assert!(l.max_dobj < 1e-7, "{kind:?}: max |dobj| = {:e}", l.max_dobj);
}

#[test]
fn every_controller_agrees_with_clarabel_along_trajectories() {
    let dcdc = Scenario::default_dcdc().unwrap();
    for k in [
        ControllerKind::Dsrmpc,
        ControllerKind::Smpc,
        ControllerKind::Nominal,
    ] {
        check(&dcdc, k, 40);
    }
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_small_d.toml");
    let small = Scenario::from_file(std::path::Path::new(path)).unwrap();
    for k in ControllerKind::ALL {
        check(&small, k, 40);
    }
}

/// The DS-RMPC variants of Section 4.5 (the certificate plan doubles the QP), on the scenario
/// where the plain tubes run into infeasible OCPs: the verdicts must agree too.
#[test]
fn recursion_variants_agree_with_clarabel_along_trajectories() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_recursive.toml");
    let s = Scenario::from_file(std::path::Path::new(path)).unwrap();
    for k in [
        ControllerKind::Dsrmpc,
        ControllerKind::DsrmpcRecursive,
        ControllerKind::DsrmpcFirstStep,
    ] {
        check(&s, k, 40);
    }
}

/// Robust tube MPC with E in generator form (n = 3, where the half-space template fails).
#[test]
fn generator_form_tube_agrees_with_clarabel() {
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/tube_n3.toml");
    let s = Scenario::from_file(std::path::Path::new(path)).unwrap();
    check(&s, ControllerKind::Rtmpc, 2);
}

/// The (q, b) of every QP met, in order.
type Seen = Arc<Mutex<Vec<(DVector<f64>, DVector<f64>)>>>;

/// Records every QP a controller meets, solving it with the active-set solver.
struct Recorder {
    fast: ActiveSetQp,
    seen: Seen,
}

impl QpSolver for Recorder {
    fn solve(&mut self, q: &DVector<f64>, b: &DVector<f64>, y: &mut DVector<f64>) -> QpStatus {
        self.seen.lock().unwrap().push((q.clone(), b.clone()));
        self.fast.solve(q, b, y)
    }
    fn n_variables(&self) -> usize {
        self.fast.n_variables()
    }
    fn n_constraints(&self) -> usize {
        self.fast.n_constraints()
    }
    fn reset_warm_start(&mut self) {
        self.fast.reset_warm_start();
    }
}

/// A warm chain far longer than one realization (an embedded loop never resets; `bench` and
/// the criterion benches run 800 QPs in a row): the warm-started solver's J and R are updated
/// by rotations over hundreds of solves and must stay exact. Regression: the rotation lengths
/// once came from suffix sums of squares without scaling, and a subnormal square (entries of d
/// near 1e-161) skewed J by 1e-4 at the 200th solve of DS-RMPC's sequence, after which warm
/// solutions differed from cold ones by up to 1.8e-5 while both stayed "optimal".
#[test]
fn long_warm_chains_match_cold_solves() {
    let dcdc = Scenario::default_dcdc().unwrap();
    let pr = &dcdc.problem;
    for kind in [
        ControllerKind::Dsrmpc,
        ControllerKind::Smpc,
        ControllerKind::Nominal,
    ] {
        let d = Arc::new(TrackingDesign::new(pr, kind).unwrap());
        let seen = Arc::new(Mutex::new(Vec::new()));
        for r in 0..20u64 {
            let rec = Recorder {
                fast: ActiveSetQp::new(&d.qp.hessian, &d.qp.a, Default::default()).unwrap(),
                seen: seen.clone(),
            };
            let mut ctrl = TrackingMpc::builder(d.clone())
                .solver(Box::new(rec))
                .build()
                .unwrap();
            let ws = disturbance_sequence(&pr.w, dcdc.simulation.seed, r, dcdc.simulation.steps);
            simulate(
                &mut ctrl,
                &dcdc.plant,
                pr.model.c(),
                pr.model.d(),
                &dcdc.simulation,
                &ws,
            )
            .unwrap();
        }
        let seen = seen.lock().unwrap();
        let mut warm = ActiveSetQp::new(&d.qp.hessian, &d.qp.a, Default::default()).unwrap();
        let mut cold = ActiveSetQp::new(&d.qp.hessian, &d.qp.a, Default::default()).unwrap();
        let n = d.qp.n_variables();
        let (mut yw, mut yc) = (DVector::zeros(n), DVector::zeros(n));
        let mut worst = 0.0f64;
        for pass in 0..2 {
            for (i, (q, b)) in seen.iter().enumerate() {
                cold.reset_warm_start();
                let sw = warm.solve(q, b, &mut yw);
                assert_eq!(sw, cold.solve(q, b, &mut yc), "{kind:?} pass {pass} QP {i}");
                if sw == QpStatus::Solved {
                    let dy = (&yw - &yc).amax() / (1.0 + yc.amax());
                    worst = worst.max(dy);
                    assert!(
                        dy < 1e-9,
                        "{kind:?} pass {pass} QP {i}: warm and cold differ by {dy:e}"
                    );
                }
            }
        }
        eprintln!(
            "{kind:?}: {} QPs twice, max |warm - cold| = {worst:e}",
            seen.len()
        );
    }
}
