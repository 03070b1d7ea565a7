//! Unit tests of [`super::identify`].

use super::*;
use crate::plant::{Plant, ScheduleEntry};
use crate::sim::{simulate_open_loop, ExcitationKind, ExcitationSettings};
use crate::uncertainty::{DisturbanceSet, StochasticKind};
use nalgebra::{dmatrix, dvector};

/// A stable 2-state, 1-input model, its true plant (ΔA, ΔB, p known) and open-loop data.
fn setup(steps: usize, runs: usize) -> (DMatrix<f64>, DMatrix<f64>, IdentificationData) {
    let a = dmatrix![0.9, 0.1; -0.05, 0.8];
    let b = dmatrix![0.5; 1.0];
    let plant = Plant {
        a: &a + dmatrix![0.03, 0.0; 0.0, -0.02],
        b: &b + dmatrix![0.0; 0.1],
        persistent: vec![ScheduleEntry {
            from_step: 0,
            value: vec![0.05, -0.02],
        }],
        noise: None,
    };
    let w = StochasticDisturbance::new(
        DisturbanceSet::Box(BoxSet::new(dvector![-0.01, -0.02], dvector![0.01, 0.02]).unwrap()),
        StochasticKind::Uniform,
        "w",
    )
    .unwrap();
    let ubox = BoxSet::new(dvector![-1.0], dvector![1.0]).unwrap();
    let ex = ExcitationSettings {
        kind: ExcitationKind::Gaussian,
        amplitude: 1.0,
        hold: 1,
    };
    let data = simulate_open_loop(
        &plant,
        &w,
        &ubox,
        &dvector![0.0, 0.0],
        &ex,
        (steps, runs, 3),
    )
    .unwrap();
    (a, b, data)
}

fn param<'a>(r: &'a IdentificationReport, name: &str) -> &'a FittedParameter {
    r.parameters.iter().find(|p| p.name == name).unwrap()
}

#[test]
fn recovers_a_known_mismatch_within_its_intervals() {
    let (a, b, data) = setup(500, 4);
    let id = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
    let r = &id.report;
    for (name, truth) in [
        ("dA[1,1]", 0.03),
        ("dA[1,2]", 0.0),
        ("dA[2,1]", 0.0),
        ("dA[2,2]", -0.02),
        ("dB[1,1]", 0.0),
        ("dB[2,1]", 0.1),
        ("p[1]", 0.05),
        ("p[2]", -0.02),
    ] {
        let p = param(r, name);
        assert!((p.estimate - truth).abs() <= p.half_width, "{name}: {p:?}");
        assert!(p.half_width > 0.0 && p.half_width < 0.02, "{name}: {p:?}");
    }
    // W: uniform on ±(0.01, 0.02); the residuals' box is a little inside or outside.
    assert!((r.w.half_widths[0] - 0.01).abs() < 1e-3 && (r.w.half_widths[1] - 0.02).abs() < 2e-3);
    // Its second moment (whichever distribution auto chose) within 10 % of the truth's.
    let truth = [0.01_f64.powi(2) / 3.0, 0.02_f64.powi(2) / 3.0];
    for (i, t) in truth.iter().enumerate() {
        let m = id.w.second_moment()[(i, i)];
        assert!((m / t - 1.0).abs() < 0.1, "{i}: {m} ({})", r.w.reason);
    }
    assert_eq!(r.region_source, "data");
    assert_eq!(r.outside_region, 0.0);
    assert_eq!(r.implied_d_outside, 0.0);
    assert!(r.residuals.whiteness.iter().all(|t| t.white));
    // D contains the true d at every data point (true d = ΔA x + ΔB u + p).
    for (xs, us) in data.states.iter().zip(&data.inputs) {
        for k in 0..us.ncols() {
            let (x, u) = (xs.column(k), us.column(k));
            let d = dvector![0.03 * x[0] + 0.05, -0.02 * x[1] + 0.1 * u[0] - 0.02];
            assert!(id.d.contains(&d, 1e-12).unwrap(), "{d}");
        }
    }
}

#[test]
fn units_do_not_change_the_fit() {
    // x2 in units 1e4 times smaller: the same system, badly scaled.
    let (a, b, data) = setup(300, 2);
    let s = dmatrix![1.0, 0.0; 0.0, 1e4];
    let si = dmatrix![1.0, 0.0; 0.0, 1e-4];
    let scaled = IdentificationData {
        states: data.states.iter().map(|x| &s * x).collect(),
        inputs: data.inputs.clone(),
        realization: data.realization.clone(),
    };
    let plain = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
    let big = identify(
        &(&s * &a * &si),
        &(&s * &b),
        &scaled,
        &IdentifySettings::default(),
        None,
    )
    .unwrap();
    let (pa, ba) = (&plain.mismatch.delta_a, &big.mismatch.delta_a);
    let back = &si * ba * &s;
    assert!(
        (pa - &back).amax() < 1e-9 * (1.0 + pa.amax()),
        "{pa} vs {back}"
    );
    assert!((plain.report.conditioning[0] - big.report.conditioning[0]).abs() < 1e-9);
    assert!((big.d.upper()[1] / plain.d.upper()[1] - 1e4).abs() < 1e-4);
}

#[test]
fn poor_excitation_names_the_direction() {
    let (a, b, data) = setup(100, 1);
    // A constant input: with an offset fitted, u1 is absorbed by it.
    let mut flat = data.clone();
    flat.inputs[0].fill(0.3);
    let err = identify(&a, &b, &flat, &IdentifySettings::default(), None).unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, IdentifyError::Unexcited { row: 0, .. }),
        "{text}"
    );
    assert!(
        text.contains("cannot fit dB[1,1]: u1 does not vary in the data, so the offset absorbs it"),
        "{text}"
    );
    // A ridge does not make an unexcited parameter known.
    let ridge = IdentifySettings {
        ridge: 1e-3,
        ..Default::default()
    };
    assert!(matches!(
        identify(&a, &b, &flat, &ridge, None),
        Err(IdentifyError::Unexcited { .. })
    ));
    // Fixing the input's entries, or fitting no offset (u1 is then the offset), works.
    let fixed = IdentifySettings {
        free_delta_b: Some(vec![vec![false], vec![false]]),
        ..Default::default()
    };
    let id = identify(&a, &b, &flat, &fixed, None).unwrap();
    assert!(id
        .report
        .parameters
        .iter()
        .all(|p| !p.name.starts_with("dB")));
    assert_eq!(id.mismatch.delta_b_radius, DMatrix::zeros(2, 1));
    let no_offset = IdentifySettings {
        offsets: OffsetModel::None,
        ..Default::default()
    };
    assert!(identify(&a, &b, &flat, &no_offset, None).is_ok());
    // u = 0.5 x1 (feedback without dither): x1 and u1 are collinear.
    let mut fb = data.clone();
    for k in 0..fb.inputs[0].ncols() {
        fb.inputs[0][(0, k)] = 0.5 * fb.states[0][(0, k)];
    }
    let err = identify(&a, &b, &fb, &IdentifySettings::default(), None).unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(err, IdentifyError::RankDeficient { row: 0, .. }),
        "{text}"
    );
    assert!(
        text.contains("in the data 0.71·x1 - 0.71·u1 ≈ constant")
            || text.contains("in the data 0.71·u1 - 0.71·x1 ≈ constant"),
        "{text}"
    );
    // With a ridge it is fitted, and the report says what a ridge does.
    let id = identify(&a, &b, &fb, &ridge, None).unwrap();
    assert!(
        id.report.warnings.iter().any(|w| w.contains("a ridge")),
        "{:?}",
        id.report.warnings
    );
}

#[test]
fn bad_input_is_refused_with_its_name() {
    let (a, b, data) = setup(50, 1);
    let few = IdentificationData {
        states: vec![data.states[0].columns(0, 4).into_owned()],
        inputs: vec![data.inputs[0].columns(0, 3).into_owned()],
        realization: vec![],
    };
    let e = identify(&a, &b, &few, &IdentifySettings::default(), None).unwrap_err();
    assert!(
        matches!(
            e,
            IdentifyError::TooFewSamples {
                samples: 3,
                parameters: 4,
                ..
            }
        ),
        "{e}"
    );
    for (s, key) in [
        (
            IdentifySettings {
                confidence: 1.0,
                ..Default::default()
            },
            "confidence",
        ),
        (
            IdentifySettings {
                ridge: f64::NAN,
                ..Default::default()
            },
            "ridge",
        ),
        (
            IdentifySettings {
                support_beta: 0.0,
                ..Default::default()
            },
            "support_beta",
        ),
        (
            IdentifySettings {
                support_margin: -0.1,
                ..Default::default()
            },
            "support_margin",
        ),
        (
            IdentifySettings {
                free_delta_a: Some(vec![vec![true]]),
                ..Default::default()
            },
            "free_delta_a",
        ),
        (
            IdentifySettings {
                free_offsets: Some(vec![true]),
                ..Default::default()
            },
            "free_offsets",
        ),
    ] {
        let e = identify(&a, &b, &data, &s, None).unwrap_err();
        assert!(e.to_string().starts_with(&format!("{key}: ")), "{e}");
    }
    let mut wrong = data.clone();
    wrong.realization = vec![0, 1];
    let e = identify(&a, &b, &wrong, &IdentifySettings::default(), None).unwrap_err();
    assert!(
        e.to_string()
            .contains("2 realization indices for 1 experiments"),
        "{e}"
    );
    let mut nan = data.clone();
    nan.states[0][(1, 7)] = f64::NAN;
    let e = identify(&a, &b, &nan, &IdentifySettings::default(), None).unwrap_err();
    assert!(
        e.to_string().contains("step 6") || e.to_string().contains("step 7"),
        "{e}"
    );
    let skip_all = IdentifySettings {
        skip: 50,
        ..Default::default()
    };
    assert!(matches!(
        identify(&a, &b, &data, &skip_all, None),
        Err(IdentifyError::Data { .. })
    ));
    let wrong = OperatingRegion {
        states: BoxSet::new(dvector![-1.0], dvector![1.0]).unwrap(),
        inputs: BoxSet::new(dvector![-1.0], dvector![1.0]).unwrap(),
    };
    let e = identify(&a, &b, &data, &IdentifySettings::default(), Some(&wrong)).unwrap_err();
    assert!(e.to_string().starts_with("region: "), "{e}");
}

#[test]
fn per_run_offsets_span_the_experiments() {
    let (a, b, mut data) = setup(400, 2);
    // Experiment 1's states shifted by c = (0.04, 0) from step 1 on: the same plant around
    // another operating point, that is with another offset, about (I − A_p) c = (0.0028,
    // 0.002).
    let shifted = {
        let x = &data.states[1];
        let mut y = x.clone();
        for k in 1..x.ncols() {
            y[(0, k)] += 0.04;
        }
        y
    };
    data.states[1] = shifted;
    let s = IdentifySettings {
        offsets: OffsetModel::PerRun,
        ..Default::default()
    };
    let id = identify(&a, &b, &data, &s, None).unwrap();
    assert_eq!(id.report.offsets.len(), 2);
    let (p0, p1) = (&id.report.offsets[0], &id.report.offsets[1]);
    assert_eq!(p1.run, Some(1));
    assert!(p1.estimate[0] - p0.estimate[0] > 0.0005, "{p0:?} {p1:?}");
    for i in 0..2 {
        let lo = (p0.estimate[i] - p0.half_width[i]).min(p1.estimate[i] - p1.half_width[i]);
        let hi = (p0.estimate[i] + p0.half_width[i]).max(p1.estimate[i] + p1.half_width[i]);
        assert!((id.report.persistent_lower[i] - lo).abs() < 1e-15);
        assert!((id.report.persistent_upper[i] - hi).abs() < 1e-15);
    }
}

#[test]
fn polytope_support_contains_every_residual() {
    let (a, b, data) = setup(300, 2);
    let s = IdentifySettings {
        support: SupportShape::Polytope,
        ..Default::default()
    };
    let id = identify(&a, &b, &data, &s, None).unwrap();
    assert_eq!(id.report.w.decisions, 4);
    assert_eq!(id.report.w.polytope_h.len(), 8);
    for k in 0..id.residuals.nrows() {
        let e = DVector::from_fn(2, |i, _| id.residuals[(k, i)] - id.report.residuals.mean[i]);
        assert!(id.w.set().contains(&e, 1e-12), "{e}");
    }
    assert!(
        id.report.w.violation_level
            > crate::identify::stats::scenario_violation_level(id.report.transitions, 2, 1e-6)
    );
}

/// The offsets are eliminated exactly: the same estimates and standard errors as least
/// squares with one indicator column per experiment.
#[test]
fn per_run_offsets_equal_the_indicator_regression() {
    let (a, b, data) = setup(60, 3);
    let s = IdentifySettings {
        offsets: OffsetModel::PerRun,
        ..Default::default()
    };
    let id = identify(&a, &b, &data, &s, None).unwrap();
    let independent = identify(
        &a,
        &b,
        &data,
        &IdentifySettings {
            clusters: ClusterBy::Independent,
            ..s.clone()
        },
        None,
    )
    .unwrap();
    let n_rows = 3 * 60;
    for i in 0..2 {
        let mut x = DMatrix::zeros(n_rows, 6);
        let mut y = DVector::zeros(n_rows);
        let mut row = 0;
        for (e, (xs, us)) in data.states.iter().zip(&data.inputs).enumerate() {
            for k in 0..60 {
                let pred = &a * xs.column(k) + &b * us.column(k);
                y[row] = xs[(i, k + 1)] - pred[i];
                x[(row, 0)] = xs[(0, k)];
                x[(row, 1)] = xs[(1, k)];
                x[(row, 2)] = us[(0, k)];
                x[(row, 3 + e)] = 1.0;
                row += 1;
            }
        }
        let xtx_inv = (x.transpose() * &x).try_inverse().unwrap();
        let theta = &xtx_inv * x.transpose() * &y;
        let res = &y - &x * &theta;
        let s2 = res.norm_squared() / (n_rows - 6) as f64;
        let names = [
            format!("dA[{},1]", i + 1),
            format!("dA[{},2]", i + 1),
            format!("dB[{},1]", i + 1),
            format!("p[{}] run 0", i + 1),
            format!("p[{}] run 1", i + 1),
            format!("p[{}] run 2", i + 1),
        ];
        for (c, name) in names.iter().enumerate() {
            let p = param(&id.report, name);
            let se = (s2 * xtx_inv[(c, c)]).sqrt();
            assert!(
                (p.estimate - theta[c]).abs() < 1e-10,
                "{name}: {} vs {}",
                p.estimate,
                theta[c]
            );
            assert!(
                (p.classical_std_error / se - 1.0).abs() < 1e-8,
                "{name}: {} vs {se}",
                p.classical_std_error
            );
            let q = param(&independent.report, name);
            assert_eq!(q.std_error, q.classical_std_error, "{name}");
            assert_eq!(q.classical_std_error, p.classical_std_error, "{name}");
        }
    }
}

/// The dense indicator regression y = X β + e of one state row (columns x1, x2, u1, then
/// one offset column per group) and its CR1 sandwich clustered by `cluster` (per row):
/// (β̂, the sandwich's standard errors, s² = RSS/(N − p)).
fn dense_cr1(
    a: &DMatrix<f64>,
    b: &DMatrix<f64>,
    data: &IdentificationData,
    i: usize,
    per_run: bool,
    cluster: &dyn Fn(usize, usize) -> usize,
) -> (DVector<f64>, DVector<f64>, f64) {
    let runs = data.states.len();
    let rows: usize = data.inputs.iter().map(|u| u.ncols()).sum();
    let p = 3 + if per_run { runs } else { 1 };
    let mut x = DMatrix::zeros(rows, p);
    let mut y = DVector::zeros(rows);
    let mut ids = Vec::new();
    let mut row = 0;
    for (e, (xs, us)) in data.states.iter().zip(&data.inputs).enumerate() {
        for k in 0..us.ncols() {
            let pred = a * xs.column(k) + b * us.column(k);
            y[row] = xs[(i, k + 1)] - pred[i];
            x[(row, 0)] = xs[(0, k)];
            x[(row, 1)] = xs[(1, k)];
            x[(row, 2)] = us[(0, k)];
            x[(row, 3 + if per_run { e } else { 0 })] = 1.0;
            ids.push(cluster(e, k));
            row += 1;
        }
    }
    let g = ids.iter().max().unwrap() + 1;
    let xtx_inv = (x.transpose() * &x).try_inverse().unwrap();
    let beta = &xtx_inv * x.transpose() * &y;
    let res = &y - &x * &beta;
    let mut scores = DMatrix::zeros(p, g);
    for r in 0..rows {
        for c in 0..p {
            scores[(c, ids[r])] += x[(r, c)] * res[r];
        }
    }
    let factor = g as f64 / (g - 1) as f64 * (rows - 1) as f64 / (rows - p) as f64;
    let v = &xtx_inv * &scores * scores.transpose() * &xtx_inv * factor;
    let se = DVector::from_fn(p, |c, _| v[(c, c)].sqrt());
    (beta, se, res.norm_squared() / (rows - p) as f64)
}

/// Regression: the cluster-robust standard errors of the eliminated (FWL) fit equal
/// the CR1 sandwich of the dense indicator regression, clustered by realization (two
/// experiments sharing one) and by draw (realization, step), for a constant offset and
/// for per-run offsets; the intervals use t with G − 1 degrees of freedom. Per-run offsets
/// clustered by realization (each group inside one cluster, where the sandwich has nothing
/// on the group's mean) take s²/T_g for the mean, added to the slopes' part.
#[test]
fn cluster_robust_errors_equal_the_dense_sandwich() {
    let (a, b, mut data) = setup(60, 4);
    data.realization = vec![0, 0, 1, 2];
    let names = |i: usize, per_run: bool| {
        let mut v = vec![
            format!("dA[{},1]", i + 1),
            format!("dA[{},2]", i + 1),
            format!("dB[{},1]", i + 1),
        ];
        if per_run {
            v.extend((0..4).map(|r| format!("p[{}] run {r}", i + 1)));
        } else {
            v.push(format!("p[{}]", i + 1));
        }
        v
    };
    let realization = |e: usize, _k: usize| [0, 0, 1, 2][e];
    let draw = |e: usize, k: usize| [0, 0, 1, 2][e] * 60 + k;
    for (offsets, clusters, g) in [
        (OffsetModel::Constant, ClusterBy::Realization, 3),
        (OffsetModel::Constant, ClusterBy::Draw, 180),
        (OffsetModel::PerRun, ClusterBy::Draw, 180),
        (OffsetModel::PerRun, ClusterBy::Realization, 3),
    ] {
        let s = IdentifySettings {
            offsets,
            clusters,
            ..Default::default()
        };
        let id = identify(&a, &b, &data, &s, None).unwrap();
        assert_eq!((id.report.cluster_by, id.report.clusters), (clusters, g));
        assert_eq!(id.report.interval_dof, vec![g - 1; 2]);
        let t = stats::student_t_quantile(0.9995, g - 1);
        let per_run = offsets == OffsetModel::PerRun;
        for i in 0..2 {
            let (beta, se, s2) = match clusters {
                ClusterBy::Draw => dense_cr1(&a, &b, &data, i, per_run, &draw),
                _ => dense_cr1(&a, &b, &data, i, per_run, &realization),
            };
            for (c, name) in names(i, per_run).iter().enumerate() {
                let p = param(&id.report, name);
                assert!((p.estimate - beta[c]).abs() < 1e-10, "{name}");
                let want = if per_run && clusters == ClusterBy::Realization && c >= 3 {
                    (s2 / 60.0).sqrt() + se[c]
                } else {
                    se[c]
                };
                assert!(
                    (p.std_error / want - 1.0).abs() < 1e-8,
                    "{offsets:?} {clusters:?} {name}: {} vs {want}",
                    p.std_error
                );
                assert!((p.half_width / (t * p.std_error) - 1.0).abs() < 1e-12);
            }
        }
    }
    // One realization only: clustered by draw instead, and said so.
    data.realization = vec![0; 4];
    let id = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
    assert_eq!(
        (id.report.cluster_by, id.report.clusters),
        (ClusterBy::Draw, 60)
    );
    assert!(id
        .report
        .warnings
        .iter()
        .any(|w| w.contains("a single realization of w")));
    assert_eq!(id.report.realizations, 1);
    assert_eq!(id.report.independent_transitions, 60);
    assert_eq!(id.report.w.samples, 60);
}

/// Regression: with per-run offsets the hull of R = 20 experiments' intervals does not
/// cover a new run's p: by exchangeability it leaves the range of R values with
/// probability 2/(R + 1) per component, 2·2/21 = 0.1905 for n = 2, which the report, the
/// fragment's comment and identify.json state; and the Bonferroni count includes the R·n
/// offset intervals: 6 slopes + 40 offsets = 46, jointly 1 − 46 · 0.001 = 0.954.
#[test]
fn per_run_offsets_state_a_new_runs_coverage_and_count_every_interval() {
    let (a, b, data) = setup(30, 20);
    let s = IdentifySettings {
        offsets: OffsetModel::PerRun,
        ..Default::default()
    };
    let id = identify(&a, &b, &data, &s, None).unwrap();
    let r = &id.report;
    assert_eq!(r.intervals_in_d, 46);
    assert_eq!(r.parameters.len(), 46);
    let miss = 1.0 - 0.999;
    assert!((r.joint_confidence - (1.0 - 46.0 * miss)).abs() < 1e-15);
    assert!((r.joint_confidence - 0.954).abs() < 1e-12);
    let nr = r.new_run.as_ref().unwrap();
    assert_eq!((nr.experiments, nr.components), (20, 2));
    assert_eq!(nr.outside_range, 4.0 / 21.0);
    assert!((nr.outside_range - 0.190_476_190_476).abs() < 1e-12);
    assert!((nr.d_confidence - (0.954 - 4.0 / 21.0)).abs() < 1e-12);
    let json = serde_json::to_value(r).unwrap();
    assert_eq!(json["new_run"]["outside_range"], 4.0 / 21.0);
    assert_eq!(json["intervals_in_d"], 46);
    let source = FragmentSource {
        data: "data.csv".into(),
        scenario: "test".into(),
        region: "the data".into(),
    };
    let text = fragment_toml(&id, &source);
    assert!(
        text.contains("its p leaves the range of the\n# 20 experiments' true offsets with probability <= 2 x 2 / (20 + 1) = 0.1905"),
        "{text}"
    );
    assert!(
        text.contains("All 46 intervals that enter D") && text.contains("= 0.9540"),
        "{text}"
    );
    // A constant offset: 8 intervals (6 slopes, 2 offsets), no statement about new runs
    // beyond D's (p constant).
    let id = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
    assert_eq!(id.report.intervals_in_d, 8);
    assert!((id.report.joint_confidence - 0.992).abs() < 1e-12);
    assert!(id.report.new_run.is_none());
    assert!(!fragment_toml(&id, &source).contains("A new run"));
}

/// Reviewer's finding: an experiment left without transitions by `skip` had no offset to
/// fit and was reported as a rank-deficient regression.
#[test]
fn an_experiment_without_transitions_is_left_out_of_the_offsets() {
    let (a, b, mut data) = setup(200, 2);
    data.states.push(data.states[0].columns(0, 5).into_owned());
    data.inputs.push(data.inputs[0].columns(0, 4).into_owned());
    data.realization.push(2);
    let s = IdentifySettings {
        offsets: OffsetModel::PerRun,
        skip: 10,
        ..Default::default()
    };
    let id = identify(&a, &b, &data, &s, None).unwrap();
    assert_eq!(id.report.offsets.len(), 2);
    assert!(id
        .report
        .warnings
        .iter()
        .any(|w| w.contains("experiments [2] have no transitions")));
}

/// Reviewer's findings: lags beyond the data, and units beyond 1e±150.
#[test]
fn lags_and_magnitudes_out_of_range_are_refused() {
    let (a, b, data) = setup(100, 1);
    for lags in [95, 100_000_000_000] {
        let s = IdentifySettings {
            whiteness_lags: lags,
            ..Default::default()
        };
        let e = identify(&a, &b, &data, &s, None).unwrap_err();
        assert!(e.to_string().starts_with("whiteness_lags: "), "{e}");
    }
    let s = IdentifySettings {
        whiteness_lags: 90,
        ..Default::default()
    };
    let id = identify(&a, &b, &data, &s, None).unwrap();
    assert!(id
        .report
        .residuals
        .whiteness
        .iter()
        .all(|t| t.ljung_box.is_finite()));
    for factor in [1e160, 1e-170] {
        let scaled = IdentificationData {
            states: data.states.iter().map(|x| x * factor).collect(),
            inputs: data.inputs.clone(),
            realization: data.realization.clone(),
        };
        let e = identify(&a, &b, &scaled, &IdentifySettings::default(), None).unwrap_err();
        assert!(e.to_string().contains("rescale its units"), "{e}");
    }
}

/// Reviewer's finding (scenarios/masses.toml): components without noise get no extent in
/// W, and auto does not fail on them.
#[test]
fn components_without_noise_have_no_extent() {
    let a = dmatrix![0.9, 0.1; -0.05, 0.8];
    let b = dmatrix![0.5; 1.0];
    let plant = Plant {
        a: &a + dmatrix![0.03, 0.0; 0.0, 0.0],
        b: b.clone(),
        persistent: vec![],
        noise: None,
    };
    let w = StochasticDisturbance::new(
        DisturbanceSet::Box(BoxSet::new(dvector![0.0, -0.02], dvector![0.0, 0.02]).unwrap()),
        StochasticKind::Uniform,
        "w",
    )
    .unwrap();
    let ubox = BoxSet::new(dvector![-1.0], dvector![1.0]).unwrap();
    let ex = ExcitationSettings::default();
    let data =
        simulate_open_loop(&plant, &w, &ubox, &dvector![0.5, 0.0], &ex, (300, 2, 5)).unwrap();
    let id = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
    assert_eq!(id.report.w.noise_free, vec![0]);
    assert_eq!(id.report.w.half_widths[0], 0.0);
    assert_eq!(id.report.w.distribution, "uniform");
    let gauss = IdentifySettings {
        distribution: DistributionChoice::TruncatedGaussian,
        ..Default::default()
    };
    let e = identify(&a, &b, &data, &gauss, None).unwrap_err();
    assert!(
        matches!(e, IdentifyError::NoiseFree { component: 0 }),
        "{e}"
    );
    for support in [SupportShape::Box, SupportShape::Polytope] {
        let emp = IdentifySettings {
            distribution: DistributionChoice::Empirical,
            support,
            ..Default::default()
        };
        let id = identify(&a, &b, &data, &emp, None).unwrap();
        assert_eq!(id.w.second_moment()[(0, 0)], 0.0);
    }
}

/// Reviewer's finding: a polytope fitted to residuals on a line is flat.
#[test]
fn flat_residuals_are_refused_by_the_polytope_support() {
    let v: Vec<f64> = (0..200)
        .map(|k| ((k as f64 * 0.618).fract() - 0.5) * 0.02)
        .collect();
    let e = DMatrix::from_fn(200, 2, |k, _| v[k]);
    let run = vec![0; 200];
    let stats =
        noise::residual_statistics(&e, &run, 5, vec![true, true], &[false, false], &[true; 200]);
    let spec = |support| NoiseSpec {
        support,
        margin: 0.0,
        beta: 1e-6,
        distribution: DistributionChoice::Uniform,
        samples: 200,
    };
    let err = fit_w(&e, &stats, &spec(SupportShape::Polytope), &[1.0, 1.0]).unwrap_err();
    assert!(
        matches!(
            err,
            IdentifyError::FlatResiduals {
                first: 0,
                second: 1
            }
        ),
        "{err}"
    );
    assert!(fit_w(&e, &stats, &spec(SupportShape::Box), &[1.0, 1.0]).is_ok());
}

/// Second review: x1 shifted by 1e8 or 1e9 (a large operating point) was declared
/// unexcited and its noise rounding. The shift only moves the offset; the slopes and W stay.
#[test]
fn a_large_operating_point_keeps_the_excitation_and_the_noise() {
    let (a, b, data) = setup(300, 2);
    let plain = identify(&a, &b, &data, &IdentifySettings::default(), None).unwrap();
    for shift in [1e8, 1e9] {
        let moved = IdentificationData {
            states: data
                .states
                .iter()
                .map(|x| {
                    let mut y = x.clone();
                    y.row_mut(0).add_scalar_mut(shift);
                    y
                })
                .collect(),
            inputs: data.inputs.clone(),
            realization: data.realization.clone(),
        };
        let id = identify(&a, &b, &moved, &IdentifySettings::default(), None).unwrap();
        assert!(id.report.w.noise_free.is_empty(), "{shift}");
        let (p, q) = (&plain.mismatch.delta_a, &id.mismatch.delta_a);
        assert!((p - q).amax() < 1e-4, "{shift}: {p} vs {q}");
        let (wp, wq) = (plain.report.w.half_widths[0], id.report.w.half_widths[0]);
        assert!((wq / wp - 1.0).abs() < 0.01, "{shift}: {wp} vs {wq}");
    }
}
