//! The extension points, used from outside the crate through its public API only: a user's
//! controller family ([`ControllerFamily`]) and a user's disturbance estimator
//! ([`DisturbanceEstimator`]) plugged into the online controller.

use std::sync::Arc;

use nalgebra::{DMatrix, DVector};

use dsmpc::controller::{
    Controller, ControllerError, ControllerFamily, ControllerKind, Coverage, Guarantee,
    Specification, StepStatus, TrackingDesign, TrackingMpc, TrackingSpec,
};
use dsmpc::design::{DesignError, FeedbackDesign, Problem};
use dsmpc::estimator::{DisturbanceEstimator, EstimatorSettings};
use dsmpc::qp::QpBackend;
use dsmpc::scenario::Scenario;
#[path = "common/estimators.rs"]
mod estimators;
use estimators::MovingAverage;

use dsmpc::sim::{
    disturbance_sequence, monte_carlo, simulate, ControllerFactory, MonteCarloOptions,
};
use dsmpc::study::{factory, stats_context};
use dsmpc::verify::{promises_of, Promise};

/// A built-in's feedback and specification under another name, not claiming to be the built-in.
struct Renamed(ControllerKind);

impl ControllerFamily for Renamed {
    fn name(&self) -> &str {
        "my_dsrmpc"
    }
    fn label(&self) -> &str {
        "DS-RMPC under another name"
    }
    fn feedback(&self, problem: &Problem) -> Result<FeedbackDesign, DesignError> {
        self.0.feedback(problem)
    }
    fn specify(
        &self,
        problem: &Problem,
        fb: &FeedbackDesign,
    ) -> Result<Specification, DesignError> {
        self.0.specify(problem, fb)
    }
}

/// Constant back-offs η_i = β f, μ_i = β g (i ≥ 1; μ_0 = 0), with or without estimation.
struct FractionOfBounds {
    beta: f64,
    estimate: bool,
}

impl ControllerFamily for FractionOfBounds {
    fn name(&self) -> &str {
        "fraction"
    }
    fn label(&self) -> &str {
        "Constant fraction of the bounds"
    }
    fn specify(
        &self,
        problem: &Problem,
        _fb: &FeedbackDesign,
    ) -> Result<Specification, DesignError> {
        let c = &problem.constraints;
        let s = &problem.controller;
        let steps = s.horizon + s.terminal.terminal_horizon + 1;
        let eta = &c.f * self.beta;
        let mu = &c.g_rhs * self.beta;
        let mut input_backoff = vec![mu.clone(); steps];
        input_backoff[0].fill(0.0);
        Ok(Specification::new(TrackingSpec {
            state_backoff: vec![eta.clone(); steps],
            input_backoff,
            state_bar: eta,
            input_bar: mu,
            initial_set: None,
            first_step: false,
            estimate_disturbance: self.estimate,
            recursion: None,
        }))
    }
}

/// A family whose specification is whatever `edit` makes of a valid one.
struct Broken(fn(&mut TrackingSpec));

impl ControllerFamily for Broken {
    fn name(&self) -> &str {
        "broken"
    }
    fn label(&self) -> &str {
        "Broken"
    }
    fn specify(
        &self,
        problem: &Problem,
        fb: &FeedbackDesign,
    ) -> Result<Specification, DesignError> {
        let mut spec = FractionOfBounds {
            beta: 0.1,
            estimate: true,
        }
        .specify(problem, fb)?;
        (self.0)(&mut spec.tracking);
        Ok(spec)
    }
}

/// Returns `value` (of length `len`) from step `from` on, zero before.
struct Faulty {
    zero: DVector<f64>,
    value: DVector<f64>,
    from: usize,
    k: usize,
}

impl DisturbanceEstimator for Faulty {
    fn reset(&mut self, _x0: &DVector<f64>) {
        self.k = 0;
    }
    fn observe(&mut self, _x: &DVector<f64>) -> &DVector<f64> {
        self.k += 1;
        if self.k > self.from {
            &self.value
        } else {
            &self.zero
        }
    }
    fn apply(&mut self, _u: &DVector<f64>) {}
}

fn dcdc() -> Scenario {
    Scenario::default_dcdc().unwrap()
}

/// The inputs of one closed loop of `ctrl` on the scenario's plant (realization `run`).
fn inputs(ctrl: &mut dyn Controller, sc: &Scenario, run: u64) -> DMatrix<f64> {
    let pr = &sc.problem;
    let w = disturbance_sequence(&pr.w, sc.simulation.seed, run, sc.simulation.steps);
    simulate(
        ctrl,
        &sc.plant,
        pr.model.c(),
        pr.model.d(),
        &sc.simulation,
        &w,
    )
    .unwrap()
    .inputs
}

#[test]
fn a_user_family_takes_the_built_in_path() {
    let sc = dcdc();
    let builtin = TrackingDesign::new(&sc.problem, ControllerKind::Dsrmpc).unwrap();
    let user = TrackingDesign::from_family(&sc.problem, &Renamed(ControllerKind::Dsrmpc)).unwrap();
    assert_eq!(builtin.kind, Some(ControllerKind::Dsrmpc));
    assert_eq!(builtin.name, "dsrmpc");
    assert_eq!(builtin.label, ControllerKind::Dsrmpc.label());
    assert_eq!(user.kind, None);
    assert_eq!(user.name, "my_dsrmpc");
    assert_eq!(user.label, "DS-RMPC under another name");
    // The same OCP, bit for bit.
    assert_eq!(user.state_backoff, builtin.state_backoff);
    assert_eq!(user.input_backoff, builtin.input_backoff);
    assert_eq!(user.terminal.a, builtin.terminal.a);
    assert_eq!(user.terminal.b, builtin.terminal.b);
    assert_eq!(user.qp.hessian, builtin.qp.hessian);
    assert_eq!(user.qp.a, builtin.qp.a);
    assert_eq!(user.qp.b0, builtin.qp.b0);
    assert_eq!(user.offset_gain, builtin.offset_gain);
    assert!(user.tubes.is_some());
    // And the same closed loop, under the user's name.
    let (builtin, user) = (Arc::new(builtin), Arc::new(user));
    let mut a = TrackingMpc::new(builtin).unwrap();
    let mut b = TrackingMpc::new(user.clone()).unwrap();
    assert_eq!(b.name(), "my_dsrmpc");
    for run in 0..3 {
        assert_eq!(inputs(&mut a, &sc, run), inputs(&mut b, &sc, run));
    }
    assert_eq!(factory(&user, QpBackend::default()).name, "my_dsrmpc");
}

#[test]
fn a_user_family_is_designed_and_run() {
    let mut sc = dcdc();
    sc.simulation.runs = 8;
    let pr = &sc.problem;
    let beta = 0.1;
    let fam = FractionOfBounds {
        beta,
        estimate: true,
    };
    let d = Arc::new(TrackingDesign::from_family(pr, &fam).unwrap());
    assert_eq!((d.kind, d.name.as_str()), (None, "fraction"));
    let c = &pr.constraints;
    for i in 0..d.state_backoff.len() {
        assert_eq!(d.state_backoff[i], &c.f * beta);
    }
    assert_eq!(d.input_backoff[0], DVector::zeros(c.g.nrows()));
    assert_eq!(d.input_backoff[1], &c.g_rhs * beta);
    // Estimation on: the setpoint shift (20) has a nonzero G_off.
    assert!(d.offset_gain.amax() > 0.0);
    let off = TrackingDesign::from_family(
        pr,
        &FractionOfBounds {
            beta,
            estimate: false,
        },
    )
    .unwrap();
    assert_eq!(off.offset_gain.amax(), 0.0);
    // The OCP imposes the back-offs: from x0 (x0_1 = 2.5 > f_1 = 2) the plan's z_1 = A x0 + B u0
    // satisfies H z_1 <= (1 − β) f, and u0 the hard bound G u0 <= g (μ_0 = 0).
    let mut ctrl = TrackingMpc::new(d.clone()).unwrap();
    let mut s = DVector::zeros(pr.model.n_outputs());
    sc.simulation.setpoint_into(0, &mut s);
    let mut u = DVector::zeros(pr.model.n_inputs());
    let x0 = &sc.simulation.x0;
    ctrl.reset(x0).expect("reset");
    let rep = ctrl.step(x0, &s, &mut u).unwrap();
    assert_eq!(rep.status, StepStatus::Optimal);
    let z1 = pr.model.a() * x0 + pr.model.b() * &u;
    assert!(
        (&c.h * &z1 - &c.f * (1.0 - beta)).max() <= 1e-7,
        "z1 = {z1}"
    );
    assert!((&c.g * &u - &c.g_rhs).max() <= 1e-7, "u0 = {u}");
    // The nominal OCP's first move leaves z_1 above (1 − β) f: the back-off changed the input.
    let nominal = Arc::new(TrackingDesign::new(pr, ControllerKind::Nominal).unwrap());
    let mut un = DVector::zeros(pr.model.n_inputs());
    let mut n_ctrl = TrackingMpc::new(nominal).unwrap();
    n_ctrl.reset(x0).expect("reset");
    n_ctrl.step(x0, &s, &mut un).unwrap();
    let z1n = pr.model.a() * x0 + pr.model.b() * &un;
    assert!(
        (&c.h * &z1n - &c.f * (1.0 - beta)).max() > 1e-3,
        "z1 = {z1n}"
    );
    // A Monte Carlo study with a built-in, by the crate's own factories.
    let dsrmpc = Arc::new(TrackingDesign::new(pr, ControllerKind::Dsrmpc).unwrap());
    let result = monte_carlo(
        &[
            factory(&dsrmpc, QpBackend::default()),
            factory(&d, QpBackend::default()),
        ],
        &sc.plant,
        pr.model.c(),
        pr.model.d(),
        sc.plant.noise_or(&pr.w),
        &sc.simulation,
        &stats_context(&sc).unwrap(),
        &MonteCarloOptions::default(),
        &|| {},
    )
    .unwrap();
    let names: Vec<&str> = result
        .accumulators
        .iter()
        .map(|(n, _)| n.as_str())
        .collect();
    assert_eq!(names, ["dsrmpc", "fraction"]);
    let st = result.accumulators[1].1.finish();
    assert_eq!(st.input_violations, 0);
    assert_eq!(result.controllers[1].1.len(), 8);
}

#[test]
fn a_user_specification_that_does_not_fit_is_refused() {
    let sc = dcdc();
    let pr = &sc.problem;
    let settings = |d: Result<TrackingDesign, DesignError>| match d {
        Err(DesignError::Settings { key, reason }) => format!("{key}: {reason}"),
        Err(e) => panic!("unexpected error {e}"),
        Ok(_) => panic!("designed"),
    };
    type Edit = fn(&mut TrackingSpec);
    let cases: [(Edit, &str); 6] = [
        (|s| s.state_backoff.truncate(2), "state_backoff"),
        (
            |s| s.input_backoff[3] = DVector::zeros(5),
            "input_backoff[3]",
        ),
        (|s| s.state_backoff[1][0] = f64::NAN, "state_backoff[1]"),
        (|s| s.state_bar = DVector::zeros(1), "state_bar"),
        (|s| s.input_bar[0] = f64::INFINITY, "input_bar"),
        (
            |s| {
                s.initial_set = Some(dsmpc::controller::InitialSet::Halfspaces {
                    h: DMatrix::identity(3, 3),
                    rhs: DVector::zeros(3),
                })
            },
            "initial_set H",
        ),
    ];
    for (edit, what) in cases {
        let msg = settings(TrackingDesign::from_family(pr, &Broken(edit)));
        assert!(msg.starts_with(&format!("broken: {what}")), "{msg}");
    }
    // Back-offs larger than the bounds empty the tightened sets.
    let too_much = TrackingDesign::from_family(
        pr,
        &FractionOfBounds {
            beta: 1.5,
            estimate: true,
        },
    );
    assert!(
        matches!(too_much, Err(DesignError::TighteningEmpties { .. })),
        "{:?}",
        too_much.err()
    );
}

/// A feedback that does not fit is refused too.
struct BadFeedback(fn(&Problem, &mut FeedbackDesign));

impl ControllerFamily for BadFeedback {
    fn name(&self) -> &str {
        "bad_feedback"
    }
    fn label(&self) -> &str {
        "Bad feedback"
    }
    fn feedback(&self, problem: &Problem) -> Result<FeedbackDesign, DesignError> {
        let mut fb = dsmpc::design::feedback_design(problem)?;
        (self.0)(problem, &mut fb);
        Ok(fb)
    }
    fn specify(
        &self,
        problem: &Problem,
        fb: &FeedbackDesign,
    ) -> Result<Specification, DesignError> {
        ControllerKind::Nominal.specify(problem, fb)
    }
}

#[test]
fn a_user_feedback_that_does_not_fit_is_refused() {
    let sc = dcdc();
    let pr = &sc.problem;
    let r = TrackingDesign::from_family(pr, &BadFeedback(|_, fb| fb.k = DMatrix::zeros(2, 2)));
    assert!(
        matches!(&r, Err(DesignError::Settings { key, .. }) if key == "bad_feedback: feedback K"),
        "{:?}",
        r.err()
    );
    let r = TrackingDesign::from_family(pr, &BadFeedback(|_, fb| fb.p[(0, 1)] = f64::NAN));
    assert!(
        matches!(&r, Err(DesignError::Settings { key, .. }) if key == "bad_feedback: feedback P")
    );
    let r = TrackingDesign::from_family(pr, &BadFeedback(|_, fb| fb.phi *= 10.0));
    assert!(
        matches!(&r, Err(DesignError::Settings { key, .. }) if key == "bad_feedback: feedback Phi"),
        "{:?}",
        r.err()
    );
    // A consistent but unstable loop: K = [1 0] (Φ = A + BK has an eigenvalue near 5.8).
    let r = TrackingDesign::from_family(
        pr,
        &BadFeedback(|pr, fb| {
            fb.k = DMatrix::from_row_slice(1, 2, &[1.0, 0.0]);
            fb.phi = pr.model.a() + pr.model.b() * &fb.k;
        }),
    );
    assert!(
        matches!(r, Err(DesignError::FeedbackNotStabilizing { rho, .. }) if rho > 5.0),
        "{:?}",
        r.err()
    );
    // A negative terminal weight P (and so offset weight T = 100 P): a typed error, no panic.
    let r = TrackingDesign::from_family(pr, &BadFeedback(|_, fb| fb.p *= -1.0));
    assert!(
        matches!(&r, Err(DesignError::Settings { key, reason }) if key == "controller" && reason.contains("Hessian")),
        "{:?}",
        r.err()
    );
}

#[test]
fn a_user_estimator_replaces_the_built_in_one() {
    // With λ_f = 0 the filter (22) is d̂_k = x_k − A x_{k−1} − B u_{k−1}: the moving average of
    // one residual, computed the same way, gives the same inputs bit for bit.
    let mut sc = dcdc();
    sc.problem.controller.estimator = EstimatorSettings::Filter { lambda: 0.0 };
    let d = Arc::new(TrackingDesign::new(&sc.problem, ControllerKind::Dsrmpc).unwrap());
    let (a, b) = (sc.problem.model.a(), sc.problem.model.b());
    let mut builtin = TrackingMpc::new(d.clone()).unwrap();
    let mut user = TrackingMpc::builder(d.clone())
        .backend(QpBackend::default())
        .estimator(Box::new(MovingAverage::new(a, b, 1)))
        .build()
        .unwrap();
    for run in 0..3 {
        assert_eq!(inputs(&mut builtin, &sc, run), inputs(&mut user, &sc, run));
    }
    // A longer window is a different estimator, and the estimate matters: the inputs differ
    // once the persistent disturbance is on.
    let mut longer = TrackingMpc::builder(d)
        .backend(QpBackend::default())
        .estimator(Box::new(MovingAverage::new(a, b, 8)))
        .build()
        .unwrap();
    assert_ne!(inputs(&mut builtin, &sc, 0), inputs(&mut longer, &sc, 0));
}

#[test]
fn a_user_estimator_in_a_monte_carlo_study() {
    let mut sc = dcdc();
    sc.simulation.runs = 6;
    let pr = &sc.problem;
    let d = Arc::new(TrackingDesign::new(pr, ControllerKind::Dsrmpc).unwrap());
    let (a, b) = (pr.model.a().clone(), pr.model.b().clone());
    let make = {
        let d = d.clone();
        Arc::new(move || {
            Ok(Box::new(
                TrackingMpc::builder(d.clone())
                    .backend(QpBackend::default())
                    .estimator(Box::new(MovingAverage::new(&a, &b, 4)))
                    .build()?,
            ) as Box<dyn Controller>)
        })
    };
    let result = monte_carlo(
        &[ControllerFactory::new("dsrmpc_average", make)],
        &sc.plant,
        pr.model.c(),
        pr.model.d(),
        sc.plant.noise_or(&pr.w),
        &sc.simulation,
        &stats_context(&sc).unwrap(),
        &MonteCarloOptions::default(),
        &|| {},
    )
    .unwrap();
    assert_eq!(result.accumulators[0].0, "dsrmpc_average");
    let st = result.accumulators[0].1.finish();
    assert_eq!(st.input_violations, 0);
    assert_eq!(result.runs_done, 6);
}

#[test]
fn a_faulty_user_estimator_gives_an_error_not_a_panic() {
    // From a finite measurement, a wrong-length or non-finite estimate is a typed error.
    let sc = dcdc();
    let d = Arc::new(TrackingDesign::new(&sc.problem, ControllerKind::Dsrmpc).unwrap());
    let n = sc.problem.model.n_states();
    let x0 = &sc.simulation.x0;
    let s = DVector::zeros(sc.problem.model.n_outputs());
    let mut u = DVector::zeros(sc.problem.model.n_inputs());
    let faulty = |value: DVector<f64>| Faulty {
        zero: DVector::zeros(n),
        value,
        from: 2,
        k: 0,
    };
    let mut nan = DVector::zeros(n);
    nan[1] = f64::NAN;
    let cases = [
        (
            nan,
            ControllerError::NonFinite {
                what: "estimated disturbance",
            },
        ),
        (
            DVector::from_element(n, f64::NEG_INFINITY),
            ControllerError::NonFinite {
                what: "estimated disturbance",
            },
        ),
        (
            DVector::zeros(n + 1),
            ControllerError::Dimension {
                what: "estimated disturbance",
                expected: n,
                found: n + 1,
            },
        ),
    ];
    for (value, expected) in cases {
        let mut c = TrackingMpc::builder(d.clone())
            .backend(QpBackend::default())
            .estimator(Box::new(faulty(value)))
            .build()
            .unwrap();
        c.reset(x0).expect("reset");
        // The first two steps see d̂ = 0 and run.
        for _ in 0..2 {
            assert!(c.step(x0, &s, &mut u).is_ok());
        }
        u.fill(7.0);
        assert_eq!(c.step(x0, &s, &mut u).unwrap_err(), expected);
        // The input was left alone, and the error is reported in a closed loop too.
        assert!(u.iter().all(|&v| v == 7.0));
        let w = disturbance_sequence(&sc.problem.w, 0, 0, sc.simulation.steps);
        let r = simulate(
            &mut c,
            &sc.plant,
            sc.problem.model.c(),
            sc.problem.model.d(),
            &sc.simulation,
            &w,
        );
        assert_eq!(r.unwrap_err(), expected);
    }
    // Once the measured state is not finite (a diverged loop), the estimator is not asked:
    // the step answers with the safe input (issue 25 #4), an error that names the state.
    let mut c = TrackingMpc::builder(d)
        .backend(QpBackend::default())
        .estimator(Box::new(faulty(nan_value(n))))
        .build()
        .unwrap();
    c.reset(x0).expect("reset");
    for _ in 0..2 {
        assert!(c.step(x0, &s, &mut u).is_ok());
    }
    let mut diverged = x0.clone();
    diverged[0] = f64::INFINITY;
    assert!(matches!(
        c.step(&diverged, &s, &mut u),
        Err(dsmpc::controller::ControllerError::NonFiniteMeasurement {
            what: "measured state"
        })
    ));
    assert!(u.iter().all(|v| v.is_finite()));
}

fn nan_value(n: usize) -> DVector<f64> {
    DVector::from_element(n, f64::NAN)
}

/// Nominal MPC's specification (no back-off) claiming DS-RMPC's chance constraints: a promise
/// its OCP was not derived for, which `verify` must find broken from the closed loop.
struct Overclaiming;

impl ControllerFamily for Overclaiming {
    fn name(&self) -> &str {
        "overclaiming"
    }
    fn label(&self) -> &str {
        "Nominal MPC claiming chance constraints"
    }
    fn specify(
        &self,
        problem: &Problem,
        fb: &FeedbackDesign,
    ) -> Result<Specification, DesignError> {
        Ok(ControllerKind::Nominal
            .specify(problem, fb)?
            .with_guarantees(vec![Guarantee::ChanceConstraints {
                covers: Coverage::MismatchAndNoise,
            }]))
    }
}

/// The study of `designs` on `sc` and the promises `verify` checks for each.
fn checked_promises(sc: &Scenario, designs: &[Arc<TrackingDesign>]) -> Vec<Vec<Promise>> {
    let factories: Vec<ControllerFactory> = designs
        .iter()
        .map(|d| factory(d, QpBackend::default()))
        .collect();
    let result = monte_carlo(
        &factories,
        &sc.plant,
        sc.problem.model.c(),
        sc.problem.model.d(),
        sc.plant.noise_or(&sc.problem.w),
        &sc.simulation,
        &stats_context(sc).unwrap(),
        &MonteCarloOptions::default(),
        &|| {},
    )
    .unwrap();
    designs
        .iter()
        .zip(&result.accumulators)
        .map(|(d, (name, acc))| promises_of(sc, d, name, &acc.finish()))
        .collect()
}

/// A user's family is verified by the guarantees it declares, not by being a built-in: the
/// renamed DS-RMPC inherits DS-RMPC's promise, which holds; a family claiming chance
/// constraints for a nominal OCP is found broken; one declaring nothing gets only the input
/// promise.
#[test]
fn a_user_family_is_verified_by_its_declared_guarantees() {
    let mut sc = dcdc();
    sc.simulation.runs = 300;
    let pr = &sc.problem;
    let chance = Guarantee::ChanceConstraints {
        covers: Coverage::MismatchAndNoise,
    };
    let renamed = TrackingDesign::from_family(pr, &Renamed(ControllerKind::Dsrmpc)).unwrap();
    assert_eq!(renamed.guarantees(), [chance]);
    let over = TrackingDesign::from_family(pr, &Overclaiming).unwrap();
    let quiet = TrackingDesign::from_family(
        pr,
        &FractionOfBounds {
            beta: 0.1,
            estimate: true,
        },
    )
    .unwrap();
    assert!(quiet.guarantees().is_empty());
    let designs = [Arc::new(renamed), Arc::new(over), Arc::new(quiet)];
    let checked = checked_promises(&sc, &designs);
    let texts = |p: &[Promise]| p.iter().map(|p| p.promise.clone()).collect::<Vec<_>>();
    let chance_text = "chance constraints P[h'x_k <= f] >= 1 - epsilon at every k >= 1";
    assert_eq!(
        texts(&checked[0]),
        ["no hard input violation", chance_text],
        "{:?}",
        checked[0]
    );
    assert!(
        checked[0].iter().all(|p| p.holds && p.applies),
        "{:?}",
        checked[0]
    );
    let broken = &checked[1][1];
    assert_eq!(broken.promise, chance_text);
    assert!(
        broken.applies && !broken.holds && !broken.conditional,
        "{broken:?}"
    );
    assert_eq!(texts(&checked[2]), ["no hard input violation"]);
}

/// The built-in controllers declare what the paper proves for them.
#[test]
fn the_built_in_guarantees() {
    // The recursive variants need the smaller mismatch of this scenario to fit DC-DC.
    let path = concat!(env!("CARGO_MANIFEST_DIR"), "/scenarios/dcdc_recursive.toml");
    let text = std::fs::read_to_string(path).unwrap();
    let sc = Scenario::from_toml_str(&text, path).unwrap();
    let g = |k| {
        TrackingDesign::new(&sc.problem, k)
            .unwrap()
            .guarantees()
            .to_vec()
    };
    let (both, noise) = (Coverage::MismatchAndNoise, Coverage::NoiseOnly);
    assert_eq!(
        g(ControllerKind::Dsrmpc),
        [Guarantee::ChanceConstraints { covers: both }]
    );
    for k in [
        ControllerKind::DsrmpcRecursive,
        ControllerKind::DsrmpcFirstStep,
    ] {
        assert_eq!(
            g(k),
            [
                Guarantee::RecursiveFeasibility { covers: both },
                Guarantee::ChanceConstraints { covers: both }
            ]
        );
    }
    assert_eq!(
        g(ControllerKind::Smpc),
        [
            Guarantee::RecursiveFeasibility { covers: noise },
            Guarantee::ChanceConstraints { covers: noise }
        ]
    );
    assert_eq!(
        g(ControllerKind::Rtmpc),
        [Guarantee::RobustStateConstraints]
    );
    assert!(g(ControllerKind::Nominal).is_empty());
}
