//! Problems built in code rather than from TOML (issue 13, item 1): the constructors check
//! shapes, finiteness and definiteness and return typed errors naming the input by its scenario
//! key, and a problem changed field by field after construction gets an error from the design,
//! never a panic. A proptest drives random shapes and values through the public constructors.

use dsmpc::checks::InputError;
use dsmpc::controller::{ControllerKind, TrackingDesign};
use dsmpc::design::{Constraints, ControllerSettings, DesignError, Problem};
use dsmpc::estimator::EstimatorSettings;
use dsmpc::model::LinearModel;
use dsmpc::scenario::Scenario;
use dsmpc::sets::BoxSet;
use dsmpc::uncertainty::{DisturbanceSet, StochasticDisturbance, StochasticKind};
use nalgebra::{dmatrix, dvector, DMatrix, DVector};
use proptest::prelude::*;

fn dcdc() -> Problem {
    Scenario::default_dcdc().expect("dcdc").problem
}

fn input_key(e: &DesignError) -> &str {
    match e {
        DesignError::Input(InputError { key, .. }) => key,
        other => panic!("expected an input error, got {other}"),
    }
}

/// The report of issue 13: a 3×3 `Constraints.h` for a 2-state model made `TrackingDesign::new`
/// panic inside nalgebra ("Unable to copy from a matrix with a different shape", in
/// `probabilistic_tubes`).
#[test]
fn a_wrong_shape_set_field_by_field_is_an_error_not_a_panic() {
    let mut p = dcdc();
    p.constraints.h = DMatrix::identity(3, 3);
    p.constraints.f = dvector![2.0, 3.0, 1.0];
    p.constraints.eps_x = vec![0.2; 3];
    for kind in ControllerKind::EVERY {
        let e = TrackingDesign::new(&p, kind).expect_err("3 columns for 2 states");
        assert_eq!(input_key(&e), "constraints.state[0].h", "{kind:?}");
        assert!(e.to_string().contains("expected 2 entries"), "{e}");
    }
    // The constructor says the same.
    let err = Problem::new(
        p.model.clone(),
        p.d_set.clone(),
        p.w.clone(),
        p.constraints.clone(),
        p.controller.clone(),
    )
    .unwrap_err();
    assert_eq!(err.key, "constraints.state[0].h");
}

#[test]
fn each_field_changed_by_hand_is_caught_with_its_key() {
    type Change = Box<dyn Fn(&mut Problem)>;
    let cases: Vec<(&str, Change)> = vec![
        (
            "controller.Q",
            Box::new(|p| p.controller.q = DMatrix::identity(3, 3)),
        ),
        (
            "controller.R",
            Box::new(|p| p.controller.r = dmatrix![-1.0]),
        ),
        (
            "controller.T",
            Box::new(|p| p.controller.offset_weight = Some(dmatrix![1.0, 2.0; 3.0, 4.0])),
        ),
        ("controller.horizon", Box::new(|p| p.controller.horizon = 0)),
        (
            "controller.horizon",
            Box::new(|p| p.controller.horizon = 5000),
        ),
        (
            "controller.terminal.lambda",
            Box::new(|p| p.controller.terminal.lambda = 1.0),
        ),
        (
            "controller.rpi_relative_epsilon",
            Box::new(|p| p.controller.rpi.epsilon = f64::NAN),
        ),
        (
            "controller.rpi_epsilon",
            Box::new(|p| {
                p.controller.rpi.epsilon = f64::NAN;
                p.controller.rpi.accuracy = dsmpc::tightening::RpiAccuracy::Absolute;
            }),
        ),
        (
            "controller.rpi_max_s",
            Box::new(|p| p.controller.rpi.max_s = 0),
        ),
        (
            "controller.tightening.beta",
            Box::new(|p| p.controller.tightening.beta = 2.0),
        ),
        (
            "controller.tightening.max_samples",
            Box::new(|p| p.controller.tightening.max_samples = 0),
        ),
        (
            "controller.estimator.lambda",
            Box::new(|p| p.controller.estimator = EstimatorSettings::Filter { lambda: 1.0 }),
        ),
        (
            "controller.feedback",
            Box::new(|p| p.controller.feedback = dsmpc::design::Feedback::Matrix(vec![vec![1.0]])),
        ),
        (
            "constraints.state",
            Box::new(|p| p.constraints.eps_x.pop().map(|_| ()).unwrap_or(())),
        ),
        (
            "constraints.state[1].epsilon",
            Box::new(|p| p.constraints.eps_x[1] = 1.0),
        ),
        (
            "constraints.state[0].f",
            Box::new(|p| p.constraints.f[0] = f64::INFINITY),
        ),
        (
            "constraints.state[0].h",
            Box::new(|p| p.constraints.h.fill_row(0, 0.0)),
        ),
        (
            "constraints.input.G",
            Box::new(|p| p.constraints.g = dmatrix![1.0, 0.0; -1.0, 0.0]),
        ),
        (
            "constraints.input.g",
            Box::new(|p| p.constraints.g_rhs = dvector![1.0]),
        ),
        (
            "constraints.input.epsilon",
            Box::new(|p| p.constraints.eps_u = 1.5),
        ),
        (
            "constraints.input",
            Box::new(|p| p.constraints.g_rhs = dvector![-1.0, -1.0]),
        ),
        (
            "uncertainty.deterministic",
            Box::new(|p| {
                p.d_set =
                    DisturbanceSet::Box(BoxSet::new(DVector::zeros(3), DVector::zeros(3)).unwrap())
            }),
        ),
    ];
    for (key, change) in cases {
        let mut p = dcdc();
        change(&mut p);
        let e = TrackingDesign::new(&p, ControllerKind::Nominal).expect_err(key);
        assert_eq!(input_key(&e), key, "{e}");
        assert_eq!(p.validate().unwrap_err().key, key);
    }
}

#[test]
fn the_toml_path_and_the_api_give_the_same_message() {
    let text = dsmpc::scenario::DEFAULT_SCENARIO.replace("R = [[", "R = [[-");
    let toml_err = Scenario::from_toml_str(&text, "t").unwrap_err().to_string();
    let mut p = dcdc();
    p.controller.r = -p.controller.r.clone();
    let api_err = p.validate().unwrap_err().to_string();
    assert_eq!(toml_err, api_err);
    assert!(
        api_err.starts_with("controller.R: must be positive definite"),
        "{api_err}"
    );
}

/// The DC-DC problem assembled with the constructors designs as the TOML one does.
#[test]
fn constructors_rebuild_the_dcdc_problem() {
    let p = dcdc();
    let c = &p.constraints;
    let constraints = Constraints::new(
        c.h.clone(),
        c.f.clone(),
        c.eps_x.clone(),
        c.g.clone(),
        c.g_rhs.clone(),
        c.eps_u,
    )
    .expect("constraints");
    let mut settings = ControllerSettings::new(
        p.controller.horizon,
        p.controller.q.clone(),
        p.controller.r.clone(),
    )
    .expect("settings");
    settings.estimator = p.controller.estimator.clone();
    settings.tightening = p.controller.tightening.clone();
    settings.terminal = p.controller.terminal.clone();
    settings.offset_weight = p.controller.offset_weight.clone();
    let rebuilt = Problem::new(
        p.model.clone(),
        p.d_set.clone(),
        p.w.clone(),
        constraints,
        settings,
    )
    .expect("problem");
    let a = TrackingDesign::new(&p, ControllerKind::Dsrmpc).expect("toml design");
    let b = TrackingDesign::new(&rebuilt, ControllerKind::Dsrmpc).expect("api design");
    assert_eq!(a.feedback.k, b.feedback.k);
    assert_eq!(a.state_backoff, b.state_backoff);
    assert_eq!(a.terminal.a, b.terminal.a);
}

/// Entries: mostly ordinary numbers, sometimes a hostile one.
fn values() -> impl Strategy<Value = f64> {
    prop_oneof![
        200 => -2.0..2.0f64,
        10 => Just(0.0),
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(1e300),
        1 => Just(1e-300),
    ]
}

/// A dimension that is usually `want` and sometimes one off (or zero).
fn near(want: usize) -> impl Strategy<Value = usize> {
    prop_oneof![
        60 => Just(want),
        1 => Just(want + 1),
        1 => Just(want.saturating_sub(1)),
    ]
}

fn matrix(rows: usize, cols: usize) -> impl Strategy<Value = DMatrix<f64>> {
    (near(rows), near(cols)).prop_flat_map(|(r, c)| {
        proptest::collection::vec(values(), r * c).prop_map(move |v| DMatrix::from_vec(r, c, v))
    })
}

fn vector(len: usize) -> impl Strategy<Value = DVector<f64>> {
    near(len).prop_flat_map(|l| proptest::collection::vec(values(), l).prop_map(DVector::from_vec))
}

/// Everything a problem is built from, for n states, m inputs, p outputs, r state rows and
/// q input rows.
#[derive(Debug)]
struct Inputs {
    a: DMatrix<f64>,
    b: DMatrix<f64>,
    c: DMatrix<f64>,
    d: DMatrix<f64>,
    h: DMatrix<f64>,
    f: DVector<f64>,
    eps: Vec<f64>,
    g: DMatrix<f64>,
    g_rhs: DVector<f64>,
    eps_u: f64,
    q: DMatrix<f64>,
    r: DMatrix<f64>,
    horizon: usize,
    w_half: DVector<f64>,
    d_half: DVector<f64>,
}

fn inputs() -> impl Strategy<Value = Inputs> {
    (1usize..4, 1usize..3, 1usize..3, 0usize..4, 1usize..4).prop_flat_map(|(n, m, p, r, q)| {
        let p = p.min(m);
        (
            (matrix(n, n), matrix(n, m), matrix(p, n), matrix(p, m)),
            (matrix(r, n), vector(r), proptest::collection::vec(
                prop_oneof![40 => 0.05..0.5f64, 1 => Just(f64::NAN), 1 => Just(1.0)], r..=r)),
            // Input rows ±u_i bound every input; sometimes random rows.
            prop_oneof![
                3 => Just(DMatrix::from_fn(2 * m, m, |i, j| if i / 2 == j { if i % 2 == 0 { 1.0 } else { -1.0 } } else { 0.0 })),
                1 => matrix(q, m),
            ],
            (vector(2 * m).prop_map(|v| v.abs()), prop_oneof![10 => 0.01..0.5f64, 1 => Just(f64::NAN)]),
            (matrix(n, n).prop_map(|q| &q * q.transpose()), matrix(m, m).prop_map(|r| &r * r.transpose() + DMatrix::identity(r.nrows(), r.nrows()) * 0.1), 0usize..5),
            (vector(n).prop_map(|v| v.abs() * 0.01), vector(n).prop_map(|v| v.abs() * 0.01)),
        )
            .prop_map(|((a, b, c, d), (h, f, eps), g, (g_rhs, eps_u), (q, r, horizon), (w_half, d_half))| Inputs {
                a, b, c, d, h, f: f.abs() + DVector::repeat(f.len(), 0.5), eps, g, g_rhs, eps_u, q, r, horizon, w_half, d_half,
            })
    })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 128, ..ProptestConfig::default() })]

    /// Random shapes and values through every public constructor and, for those that pass,
    /// into designs with small limits, directly and after a field is changed by hand: each
    /// step returns Ok or a typed error, and never panics.
    #[test]
    fn random_inputs_never_panic(i in inputs(), tamper in 0usize..6) {
        let model = LinearModel::new(i.a, i.b, i.c, i.d);
        let constraints = Constraints::new(i.h, i.f, i.eps, i.g, i.g_rhs, i.eps_u);
        let settings = ControllerSettings::new(i.horizon, i.q, i.r);
        let w = BoxSet::new(-i.w_half.clone(), i.w_half.clone())
            .map_err(|e| e.to_string())
            .and_then(|bx| {
                StochasticDisturbance::new(DisturbanceSet::Box(bx), StochasticKind::Uniform, "w")
                    .map_err(|e| e.to_string())
            });
        let d_set = BoxSet::new(-i.d_half.clone(), i.d_half.clone()).map(DisturbanceSet::Box);
        if let (Ok(model), Ok(constraints), Ok(mut settings), Ok(w), Ok(d_set)) =
            (model, constraints, settings, w, d_set)
        {
            settings.terminal.max_n_star = 30;
            settings.terminal.terminal_horizon = 3;
            settings.tightening.max_samples = 20_000;
            if let Ok(mut problem) = Problem::new(model, d_set, w, constraints, settings) {
                match tamper {
                    0 => problem.constraints.h = DMatrix::identity(problem.model.n_states() + 1, problem.model.n_states() + 1),
                    1 => problem.controller.q = DMatrix::zeros(1, 3),
                    2 => problem.constraints.g = DMatrix::zeros(2, problem.model.n_inputs() + 1),
                    3 => problem.controller.r = DMatrix::from_element(problem.model.n_inputs(), problem.model.n_inputs(), f64::NAN),
                    _ => {}
                }
                for kind in [ControllerKind::Nominal, ControllerKind::Dsrmpc] {
                    let res = TrackingDesign::new(&problem, kind);
                    if tamper < 4 {
                        prop_assert!(matches!(res, Err(DesignError::Input(_))), "tamper {tamper}: {:?}", res.err());
                    }
                }
            }
        }
    }
}

/// `reset` with an initial state of the wrong length panicked inside the Kalman estimator
/// (`copy_from`); it is now an error and leaves the controller as it was.
#[test]
fn reset_with_a_wrong_length_is_an_error() {
    use dsmpc::controller::{Controller, ControllerError, TrackingMpc};
    let design = TrackingDesign::new(&dcdc(), ControllerKind::Dsrmpc).expect("design");
    let mut mpc = TrackingMpc::new(std::sync::Arc::new(design)).expect("controller");
    let err = mpc.reset(&dvector![1.0, 2.0, 3.0]).unwrap_err();
    assert!(
        matches!(
            err,
            ControllerError::Dimension {
                what: "x0",
                expected: 2,
                found: 3
            }
        ),
        "{err}"
    );
    mpc.reset(&dvector![2.5, 2.8]).expect("a right length");
    let mut u = DVector::zeros(1);
    mpc.step(&dvector![2.5, 2.8], &dvector![0.0], &mut u)
        .expect("step");
}

/// `new_many` (and so `design_all`, `run_study`, `verify`) drew the shared scenario samples of
/// DS-RMPC and stochastic MPC before any design checked the problem, and panicked in nalgebra
/// on a 3-column H for a 2-state model; every result is now the input error.
#[test]
fn new_many_checks_the_problem_before_the_shared_samples() {
    let mut p = dcdc();
    let r = p.constraints.h.nrows();
    p.constraints.h = DMatrix::from_element(r, 3, 1.0);
    let kinds = [
        ControllerKind::Dsrmpc,
        ControllerKind::Smpc,
        ControllerKind::Nominal,
    ];
    let results = TrackingDesign::new_many(&p, &kinds);
    assert_eq!(results.len(), 3);
    for res in &results {
        let e = res.as_ref().expect_err("3 columns for 2 states");
        assert_eq!(input_key(e), "constraints.state[0].h", "{e}");
    }
    let mut p = dcdc();
    p.constraints.g = DMatrix::identity(2, 2);
    for res in TrackingDesign::new_many(&p, &kinds) {
        assert_eq!(
            input_key(&res.expect_err("2 columns for 1 input")),
            "constraints.input.G"
        );
    }
}

/// No state constraints: H with no rows must still have n columns (later products use them);
/// the error says so instead of naming a row 0 that does not exist.
#[test]
fn an_empty_h_needs_n_columns() {
    let mut p = dcdc();
    p.constraints.h = DMatrix::zeros(0, 0);
    p.constraints.f = DVector::zeros(0);
    p.constraints.eps_x = vec![];
    let e = p.validate().unwrap_err();
    assert_eq!(e.key, "constraints.state");
    assert!(e.reason.contains("DMatrix::zeros(0, 2)"), "{e}");
    p.constraints.h = DMatrix::zeros(0, 2);
    // The default scenario's operating region adds four hard rows; without rows, none.
    let e = p.validate().unwrap_err();
    assert_eq!(e.key, "constraints.region_rows", "{e}");
    p.constraints.region_rows = 0;
    p.validate().expect("no state constraints");
    TrackingDesign::new(&p, ControllerKind::Nominal).expect("a design without state constraints");
}

/// A design's public fields changed after the design (on a clone) must not make the
/// controller panic: `TrackingMpc::new` refuses shapes that do not fit together, naming the
/// field, and every accepted one steps without a panic.
#[test]
fn a_design_changed_field_by_field_is_refused_not_a_panic() {
    use dsmpc::controller::{Controller, ControllerError, TrackingMpc};
    use std::sync::Arc;
    let p = dcdc();
    type Change = Box<dyn Fn(&mut TrackingDesign)>;
    for kind in [ControllerKind::Dsrmpc, ControllerKind::Rtmpc] {
        let base = TrackingDesign::new(&p, kind).expect("design");
        let cases: Vec<(&str, Change)> = vec![
            ("horizon", Box::new(|d| d.horizon = 0)),
            ("horizon", Box::new(|d| d.horizon = 1000)),
            ("c_offset", Box::new(|d| d.c_offset = 1000)),
            (
                "feedback.k",
                Box::new(|d| d.feedback.k = DMatrix::zeros(2, 2)),
            ),
            (
                "offset_gain",
                Box::new(|d| d.offset_gain = DMatrix::zeros(3, 2)),
            ),
            ("qp.b0", Box::new(|d| d.qp.b0 = DVector::zeros(1))),
            ("qp.f", Box::new(|d| d.qp.f = DMatrix::zeros(1, 1))),
            ("qp.e", Box::new(|d| d.qp.e = DMatrix::zeros(1, 1))),
            (
                "qp.hessian",
                Box::new(|d| d.qp.hessian = DMatrix::identity(2, 2)),
            ),
            (
                "nominal_start",
                Box::new(|d| {
                    d.nominal_start = Some(dsmpc::qp::Affine {
                        y: DMatrix::zeros(1, 1),
                        p: DMatrix::zeros(1, 1),
                    })
                }),
            ),
        ];
        for (field, change) in cases {
            let mut d = base.clone();
            change(&mut d);
            match TrackingMpc::new(Arc::new(d)) {
                Err(e) => {
                    let text = e.to_string();
                    assert!(text.contains(field), "{kind:?} {field}: {text}");
                    assert!(
                        matches!(
                            e,
                            ControllerError::Design { .. } | ControllerError::Setup(_)
                        ),
                        "{kind:?} {field}: {e:?}"
                    );
                }
                Ok(mut c) => {
                    let mut u = DVector::zeros(1);
                    let _ = c.step(&dvector![0.5, -0.5], &dvector![0.0], &mut u);
                }
            }
        }
    }
}
