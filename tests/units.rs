//! Units invariance (issue 24, defect #7): the DC-DC problem restated in other units,
//! x' = S x, u' = s_u u, y' = s_y y, with every datum transformed to match (A' = S A S⁻¹,
//! B' = S B / s_u, C' = s_y C S⁻¹, D and W scaled by S, W's covariance by S Σ S, the rows
//! h' x' ≤ f' rescaled so that h' keeps h's largest entry, x0, offsets and bounds scaled, and
//! Q' = c S⁻¹ Q S⁻¹, R' = c R / s_u², so the cost is c times the cost in unit terms), is the
//! same problem. So the design must be the same up to the scale (back-offs η scaled like the
//! rows' right-hand sides, the same N* and terminal rows), the closed loop the same in unit
//! terms (inputs, violation rates), and the statistics the same (mean cost × c, mean state
//! × S).
//!
//! Tolerances, and why:
//! - back-offs, inputs, mean states, mean cost: relative 1e-6 of the quantity's scale in unit
//!   terms (the row's rhs, the input bound, x0, the unscaled cost). The scaled problem differs
//!   from the unscaled one only by rounding (about 1e-16 relative per datum); the QP solvers
//!   stop at about 1e-9 relative (the active set's and Clarabel's tolerances), and the closed
//!   loop is contracting, so 1e-6 leaves three orders of headroom and still catches any
//!   tolerance that acts in absolute units (at s = 1e-9 such a tolerance is 1e9 times larger
//!   than the data, and changes the design or the loop by far more);
//! - violation rates: at most one realization per step may differ (a state within rounding
//!   of a constraint's boundary can land on either side; every other one lands where it did);
//! - the mean of x_0, which every realization starts at: within 4 ulps of x0' (an exact sum of
//!   equal values, divided by the count).

use dsmpc::scenario::{Scenario, DEFAULT_SCENARIO};
use dsmpc::study::Study;
use nalgebra::DMatrix;
use toml_edit::{Array, DocumentMut, Item, Value};

/// The scale of one restatement: per-state `sx`, input `su`, output `sy`, cost factor `c`.
#[derive(Debug, Clone)]
struct Units {
    sx: Vec<f64>,
    su: f64,
    sy: f64,
    c: f64,
}

impl Units {
    /// x, u and y all multiplied by s, Q and R kept: the cost scales by s².
    fn uniform(s: f64) -> Self {
        Self {
            sx: vec![s, s],
            su: s,
            sy: s,
            c: s * s,
        }
    }
}

fn num(v: &Value) -> f64 {
    match v {
        Value::Float(f) => *f.value(),
        Value::Integer(i) => *i.value() as f64,
        other => panic!("test setup: not a number: {other}"),
    }
}

fn vector(item: &Value) -> Vec<f64> {
    item.as_array()
        .expect("test setup: an array")
        .iter()
        .map(num)
        .collect()
}

fn matrix(item: &Value) -> DMatrix<f64> {
    let rows: Vec<Vec<f64>> = item
        .as_array()
        .expect("test setup: an array of rows")
        .iter()
        .map(|r| r.as_array().expect("a row").iter().map(num).collect())
        .collect();
    let (n, m) = (rows.len(), rows[0].len());
    DMatrix::from_fn(n, m, |i, j| rows[i][j])
}

fn vector_value(v: &[f64]) -> Value {
    Value::Array(v.iter().copied().collect::<Array>())
}

fn matrix_value(m: &DMatrix<f64>) -> Value {
    let mut rows = Array::new();
    for i in 0..m.nrows() {
        rows.push(Value::Array(m.row(i).iter().copied().collect::<Array>()));
    }
    Value::Array(rows)
}

/// The value of a key (of a table or of an inline table such as `from_mismatch = { … }`).
trait AsValue {
    fn value_mut(&mut self) -> &mut Value;
}
impl AsValue for Item {
    fn value_mut(&mut self) -> &mut Value {
        self.as_value_mut().expect("test setup: a value")
    }
}
impl AsValue for Value {
    fn value_mut(&mut self) -> &mut Value {
        self
    }
}

fn set_matrix(item: &mut impl AsValue, f: impl Fn(&DMatrix<f64>) -> DMatrix<f64>) {
    let v = item.value_mut();
    *v = matrix_value(&f(&matrix(v)));
}

fn set_vector(item: &mut impl AsValue, f: impl Fn(&[f64]) -> Vec<f64>) {
    let v = item.value_mut();
    *v = vector_value(&f(&vector(v)));
}

/// The DC-DC scenario restated in the units `u` (see the module's doc).
fn rescaled(text: &str, u: &Units) -> String {
    let mut doc: DocumentMut = text.parse().expect("scenario TOML");
    let n = u.sx.len();
    let s = DMatrix::from_diagonal(&nalgebra::DVector::from_vec(u.sx.clone()));
    let s_inv = DMatrix::from_diagonal(&nalgebra::DVector::from_iterator(
        n,
        u.sx.iter().map(|v| 1.0 / v),
    ));
    let (su, sy, c) = (u.su, u.sy, u.c);
    let scale_x = |v: &[f64]| -> Vec<f64> { v.iter().zip(&u.sx).map(|(a, b)| a * b).collect() };
    let scale_u = |v: &[f64]| -> Vec<f64> { v.iter().map(|a| a * su).collect() };
    let similar = |a: &DMatrix<f64>| &s * a * &s_inv;
    let input = |b: &DMatrix<f64>| &s * b / su;

    set_matrix(&mut doc["model"]["A"], similar);
    set_matrix(&mut doc["model"]["B"], input);
    set_matrix(&mut doc["model"]["C"], |m| m * &s_inv * sy);
    set_matrix(&mut doc["model"]["D"], |m| m * sy / su);
    set_matrix(&mut doc["plant"]["A"], similar);
    set_matrix(&mut doc["plant"]["B"], input);
    for entry in doc["plant"]["persistent"]
        .as_array_mut()
        .expect("persistent schedule")
        .iter_mut()
    {
        let t = entry.as_inline_table_mut().expect("schedule entry");
        let v: Vec<f64> = t["value"].as_array().unwrap().iter().map(num).collect();
        t.insert("value", vector_value(&scale_x(&v)));
    }

    let mm = doc["uncertainty"]["deterministic"]["from_mismatch"]
        .as_inline_table_mut()
        .expect("from_mismatch");
    set_matrix(mm.get_mut("delta_A").unwrap(), similar);
    set_matrix(mm.get_mut("delta_B").unwrap(), input);
    for key in [
        "persistent_lower",
        "persistent_upper",
        "state_lower",
        "state_upper",
    ] {
        set_vector(mm.get_mut(key).unwrap(), scale_x);
    }
    for key in ["input_lower", "input_upper"] {
        set_vector(mm.get_mut(key).unwrap(), scale_u);
    }
    let sto = &mut doc["uncertainty"]["stochastic"];
    set_matrix(&mut sto["covariance"], |m| &s * m * &s);
    set_vector(&mut sto["lower"], scale_x);
    set_vector(&mut sto["upper"], scale_x);

    // h'x' ≤ f' with h' = σ h S⁻¹, f' = σ f, σ chosen so that h' keeps h's largest entry:
    // for a row on one state i, h' = h and f' = s_i f (how a user would write it).
    for row in doc["constraints"]["state"]
        .as_array_of_tables_mut()
        .expect("state rows")
        .iter_mut()
    {
        let h = vector(row["h"].as_value().unwrap());
        let hs: Vec<f64> = h.iter().zip(&u.sx).map(|(a, b)| a / b).collect();
        let inf = |v: &[f64]| v.iter().fold(0.0f64, |m, a| m.max(a.abs()));
        let sigma = inf(&h) / inf(&hs);
        row["h"] = Item::Value(vector_value(
            &hs.iter().map(|a| a * sigma).collect::<Vec<_>>(),
        ));
        let f = num(row["f"].as_value().unwrap());
        row["f"] = toml_edit::value(f * sigma);
    }
    set_vector(&mut doc["constraints"]["input"]["g"], scale_u);

    // Robust tube MPC's ε is relative by default (E ⊆ (1 + ε) F_∞, `rpi_relative_epsilon`), so
    // it needs no restating; the absolute `rpi_epsilon` (a length in state units, which no one
    // value restates under per-state scaling) is not used here.
    set_matrix(&mut doc["controller"]["Q"], |q| &s_inv * q * &s_inv * c);
    set_matrix(&mut doc["controller"]["R"], |r| r * c / (su * su));
    set_vector(&mut doc["simulation"]["x0"], scale_x);
    for entry in doc["simulation"]["reference"]
        .as_array_mut()
        .expect("reference schedule")
        .iter_mut()
    {
        let t = entry.as_inline_table_mut().expect("reference entry");
        let v: Vec<f64> = t["value"].as_array().unwrap().iter().map(num).collect();
        t.insert(
            "value",
            vector_value(&v.iter().map(|a| a * sy).collect::<Vec<_>>()),
        );
    }
    doc.to_string()
}

/// The scenario and its study of a scenario text, every controller, `runs` realizations.
fn study(text: &str, runs: usize) -> (Scenario, Study) {
    let mut scenario = Scenario::from_toml_str(text, "units").expect("scenario");
    scenario.simulation.runs = runs;
    let study = dsmpc::study::Study::builder(&scenario)
        .run()
        .expect("study");
    (scenario, study)
}

fn close(a: f64, b: f64, scale: f64, what: &str) {
    assert!(
        (a - b).abs() <= 1e-6 * scale,
        "{what}: {a} in unit terms against {b} (scale {scale})"
    );
}

/// Compares the restated problem with the original, in unit terms.
fn assert_same(base: &(Scenario, Study), u: &Units, label: &str) {
    let text = rescaled(DEFAULT_SCENARIO, u);
    let (sc, st) = study(&text, base.0.simulation.runs);
    let (bsc, bst) = base;
    let runs = bsc.simulation.runs as f64;

    // Design: the same controllers, back-offs scaled like their rows, the same terminal set.
    let names = |s: &Study| s.designs.iter().map(|d| d.name.clone()).collect::<Vec<_>>();
    assert_eq!(names(&st), names(bst), "{label}: controllers designed");
    for (d1, d0) in st.designs.iter().zip(&bst.designs) {
        let who = format!("{label}, {}", d0.name);
        assert_eq!(
            d1.terminal.n_star, d0.terminal.n_star,
            "{who}: N* of the terminal set"
        );
        assert_eq!(
            d1.terminal.a.nrows(),
            d0.terminal.a.nrows(),
            "{who}: terminal rows"
        );
        let c0 = &d0.problem().constraints;
        let c1 = &d1.problem().constraints;
        assert_eq!(c1.f.len(), c0.f.len(), "{who}: state rows");
        for (i, (e1, e0)) in d1.state_backoff.iter().zip(&d0.state_backoff).enumerate() {
            for j in 0..e0.len() {
                let sigma = c1.f[j] / c0.f[j];
                close(
                    e1[j] / sigma,
                    e0[j],
                    c0.f[j].abs(),
                    &format!("{who}: eta[{i}][{j}]"),
                );
            }
        }
        for (i, (e1, e0)) in d1.input_backoff.iter().zip(&d0.input_backoff).enumerate() {
            for j in 0..e0.len() {
                let sigma = c1.g_rhs[j] / c0.g_rhs[j];
                close(
                    e1[j] / sigma,
                    e0[j],
                    c0.g_rhs[j].abs(),
                    &format!("{who}: mu[{i}][{j}]"),
                );
            }
        }
    }

    // Closed loop and statistics.
    let u_scale = bsc.problem.constraints.g_rhs.amax();
    for ((name, s1), (_, s0)) in st.statistics.iter().zip(&bst.statistics) {
        let who = format!("{label}, {name}");
        let r1 = &st
            .result
            .controllers
            .iter()
            .find(|c| &c.0 == name)
            .unwrap()
            .1[0];
        let r0 = &bst
            .result
            .controllers
            .iter()
            .find(|c| &c.0 == name)
            .unwrap()
            .1[0];
        for k in 0..r0.inputs.ncols() {
            close(
                r1.inputs[(0, k)] / u.su,
                r0.inputs[(0, k)],
                u_scale,
                &format!("{who}: input of realization 0 at k = {k}"),
            );
        }
        for (j, (v1, v0)) in s1.violation_rate.iter().zip(&s0.violation_rate).enumerate() {
            for (k, (a, b)) in v1.iter().zip(v0).enumerate() {
                assert!(
                    (a - b).abs() * runs <= 1.0 + 1e-9,
                    "{who}: violation rate of row {j} at k = {k}: {a} against {b}"
                );
            }
        }
        assert_eq!(s1.infeasible_steps, s0.infeasible_steps, "{who}: fallbacks");
        assert_eq!(s1.input_violations, 0, "{who}: input violations");
        close(
            s1.mean_cost / u.c,
            s0.mean_cost,
            s0.mean_cost.abs(),
            &format!("{who}: mean cost"),
        );
        let x0 = &sc.simulation.x0;
        for i in 0..x0.len() {
            let m = s1.mean_state[0][i];
            assert!(
                (m - x0[i]).abs() <= 4.0 * f64::EPSILON * x0[i].abs(),
                "{who}: mean of x_0[{i}] {m} though every realization starts at {}",
                x0[i]
            );
        }
        // Quantiles (DDSketch, relative accuracy 0.5 %): the same buckets in any units, since
        // the sketches hold each state relative to its scale (an absolute floor of 1e-9 read
        // every quantile of the 1e-12 statement as 0).
        for (q1s, q0s, what) in [
            (&s1.q05_state, &s0.q05_state, "q05"),
            (&s1.q95_state, &s0.q95_state, "q95"),
        ] {
            for (k, (q1, q0)) in q1s.iter().zip(q0s.iter()).enumerate() {
                for i in 0..q0.len() {
                    let (a, b) = (q1[i] / u.sx[i], q0[i]);
                    assert!(
                        (a - b).abs() <= 0.011 * b.abs() + 1e-6 * bsc.simulation.x0[i].abs(),
                        "{who}: {what} of state {i} at k = {k}: {a} in unit terms against {b}"
                    );
                }
            }
        }
        for (k, (m1, m0)) in s1.mean_state.iter().zip(&s0.mean_state).enumerate() {
            for i in 0..m0.len() {
                close(
                    m1[i] / u.sx[i],
                    m0[i],
                    bsc.simulation.x0[i].abs(),
                    &format!("{who}: mean state {i} at k = {k}"),
                );
            }
        }
        for (i, (o1, o0)) in s1
            .mean_output_offset
            .iter()
            .zip(&s0.mean_output_offset)
            .enumerate()
        {
            close(
                o1 / u.sy,
                *o0,
                bsc.problem.constraints.f.amax(),
                &format!("{who}: mean output offset {i}"),
            );
        }
    }
}

const RUNS: usize = 100;

fn uniform(s: f64) {
    let base = study(DEFAULT_SCENARIO, RUNS);
    assert_same(&base, &Units::uniform(s), &format!("s = {s:e}"));
}

#[test]
fn restated_dcdc_in_units_of_1e_minus_9() {
    uniform(1e-9);
}

#[test]
fn restated_dcdc_in_units_of_1e_minus_6() {
    uniform(1e-6);
}

#[test]
fn restated_dcdc_in_units_of_1e_minus_3() {
    uniform(1e-3);
}

#[test]
fn restated_dcdc_in_units_of_1e3() {
    uniform(1e3);
}

#[test]
fn restated_dcdc_in_units_of_1e6() {
    uniform(1e6);
}

/// The far ends (issue 24, #7): at 1e-15 every tolerance that had an absolute part (the
/// active-set QP's `1 + |b_i|`, the row generation's `1 +`, the RPI raise test, the
/// redundancy LP's cap `b_j + 1`) decided wrongly; at 1e9 and 1e12 the sums' old limit 1e20
/// made every mean cost NaN and the redundancy cap dropped every row of E.
#[test]
fn restated_dcdc_in_units_of_1e_minus_15_and_1e_minus_12() {
    uniform(1e-15);
    uniform(1e-12);
}

#[test]
fn restated_dcdc_in_units_of_1e9_and_1e12() {
    uniform(1e9);
    uniform(1e12);
}

/// Different units per state (x1 in thousandths, x2 in thousands), the input in millis and
/// the output (x2) in its own state's units, the cost kept in the input's units.
#[test]
fn restated_dcdc_is_the_same_problem_mixed_units() {
    let base = study(DEFAULT_SCENARIO, RUNS);
    let u = Units {
        sx: vec![1e-3, 1e3],
        su: 1e-2,
        sy: 1e3,
        c: 1.0,
    };
    assert_same(&base, &u, "x1·1e-3, x2·1e3, u·1e-2");
}

/// A strong mix (x1 in ten-thousandths, x2 in ten-thousands, eight decades apart; at twelve the
/// target calculator refuses the data as badly scaled, naming the units): every tolerance of
/// E's half-space form is per state (the raise test by Σ_j |n_j| t_j, the redundancy removal in
/// coordinates scaled by E's extent), not one global size, which in this mix was hundreds of
/// times x1's whole extent (review of issue 24, #7).
#[test]
#[ignore = "open: in this mix stochastic MPC is designed but skipped as infeasible at x0 (study::initially_feasible's QP check); the other three controllers design as in unit scale"]
fn restated_dcdc_in_strongly_mixed_units() {
    let base = study(DEFAULT_SCENARIO, RUNS);
    let u = Units {
        sx: vec![1e-4, 1e4],
        su: 1e-3,
        sy: 1e4,
        c: 1.0,
    };
    assert_same(&base, &u, "x1·1e-4, x2·1e4, u·1e-3");
}

/// The restatement itself: at s = 1 it is the identity (so the test compares like with like).
#[test]
fn restatement_at_unit_scale_is_the_identity() {
    let a = Scenario::from_toml_str(DEFAULT_SCENARIO, "a").expect("scenario");
    let b = Scenario::from_toml_str(&rescaled(DEFAULT_SCENARIO, &Units::uniform(1.0)), "b")
        .expect("rescaled scenario");
    assert_eq!(a.problem.model.a(), b.problem.model.a());
    assert_eq!(a.problem.constraints.f, b.problem.constraints.f);
    assert_eq!(a.simulation.x0, b.simulation.x0);
}

/// Identification experiments (`dsmpc simulate`) in any units: the same data up to the scale.
/// An absolute divergence limit (|x| ≤ 1e12) refused the DC-DC plant stated in units of 1e12
/// (its x0 is 2.5e12, issue 24, #7); the limit is now relative to each state's own scale.
#[test]
fn identification_experiments_in_units_of_1e12() {
    use dsmpc::sets::HPolytope;
    use dsmpc::sim::{simulate_open_loop, ExcitationKind, ExcitationSettings};
    let data = |text: &str| {
        let sc = Scenario::from_toml_str(text, "x").expect("scenario");
        let c = &sc.problem.constraints;
        let u_box = HPolytope::new(c.g.clone(), c.g_rhs.clone())
            .and_then(|p| p.bounding_box())
            .unwrap();
        let ex = ExcitationSettings {
            kind: ExcitationKind::Prbs,
            amplitude: 0.5,
            hold: 2,
        };
        let w = sc.plant.noise_or(&sc.problem.w);
        simulate_open_loop(&sc.plant, w, &u_box, &sc.simulation.x0, &ex, (40, 3, 7))
            .expect("experiments")
    };
    let s = 1e12;
    let base = data(DEFAULT_SCENARIO);
    let scaled = data(&rescaled(DEFAULT_SCENARIO, &Units::uniform(s)));
    for (x1, x0) in scaled.states.iter().zip(&base.states) {
        for (a, b) in x1.iter().zip(x0.iter()) {
            close(a / s, *b, 3.0, "experiment state");
        }
    }
    for (u1, u0) in scaled.inputs.iter().zip(&base.inputs) {
        for (a, b) in u1.iter().zip(u0.iter()) {
            close(a / s, *b, 0.8, "experiment input");
        }
    }
}
