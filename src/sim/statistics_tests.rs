use super::*;
use crate::model::LinearModel;
use std::time::Duration;

fn ctx() -> StatsContext {
    let model = LinearModel::new(
        DMatrix::from_element(1, 1, 0.5),
        DMatrix::from_element(1, 1, 1.0),
        DMatrix::from_element(1, 1, 1.0),
        DMatrix::zeros(1, 1),
    )
    .unwrap();
    StatsContext {
        constraints: Constraints {
            h: DMatrix::from_element(1, 1, 1.0),
            f: DVector::from_element(1, 1.0),
            eps_x: vec![0.2],
            region_rows: 0,
            g: DMatrix::from_row_slice(2, 1, &[1.0, -1.0]),
            g_rhs: DVector::from_element(2, 1.0),
            eps_u: 0.2,
        },
        q: DMatrix::identity(1, 1),
        r: DMatrix::identity(1, 1),
        target: TargetCalculator::new(&model, &DMatrix::identity(1, 1)).unwrap(),
        tail_steps: 2,
        output_scales: Vec::new(),
        // Plant A = 0.6 against the model's 0.5: d_k = 0.1 x_k, D = [−0.05, 0.05], so d_k
        // leaves D where |x_k| > 0.5.
        mismatch: Some(MismatchMonitor::new(
            &crate::plant::Plant {
                a: DMatrix::from_element(1, 1, 0.6),
                b: DMatrix::from_element(1, 1, 1.0),
                persistent: Vec::new(),
                noise: None,
            },
            model.a(),
            model.b(),
            DisturbanceSet::Box(
                crate::sets::BoxSet::new(
                    DVector::from_element(1, -0.05),
                    DVector::from_element(1, 0.05),
                )
                .unwrap(),
            ),
        )),
        noise: Some(NoiseMonitor::new(DisturbanceSet::Box(
            crate::sets::BoxSet::new(
                DVector::from_element(1, -0.1),
                DVector::from_element(1, 0.1),
            )
            .unwrap(),
        ))),
        // The region D would be derived over for this mismatch: |x| <= 0.5, |u| <= 100.
        region: Some(RegionMonitor::new(
            crate::sets::BoxSet::new(
                DVector::from_element(1, -0.5),
                DVector::from_element(1, 0.5),
            )
            .unwrap(),
            crate::sets::BoxSet::new(
                DVector::from_element(1, -100.0),
                DVector::from_element(1, 100.0),
            )
            .unwrap(),
        )),
    }
}

fn real(seed: u64) -> Realization {
    let t = 6;
    let f = |k: usize| ((seed * 31 + k as u64 * 17) % 23) as f64 / 10.0 - 0.5;
    Realization {
        states: DMatrix::from_fn(1, t + 1, |_, k| f(k)),
        inputs: DMatrix::from_fn(1, t, |_, k| f(k + 3) - 0.5),
        outputs: DMatrix::from_fn(1, t + 1, |_, k| f(k)),
        setpoints: DMatrix::zeros(1, t + 1),
        nominal: None,
        disturbances: DMatrix::from_fn(1, t, |_, k| f(k + 1) * 0.3),
        fallback: (0..t)
            .map(|k| (seed + k as u64).is_multiple_of(5))
            .collect(),
        clipped_inputs: 0,
        step_times: (0..t)
            .map(|k| Duration::from_nanos(100 + seed * k as u64))
            .collect(),
    }
}

/// Found in review: a tampered accumulators.json whose nominal series had sums but no
/// counts passed `check` and then indexed out of bounds in `merge`.
#[test]
fn a_malformed_nominal_series_is_refused() {
    let c = ctx();
    let mut acc = ControllerAccumulator::default();
    for seed in 0..3 {
        let mut r = real(seed);
        r.nominal = Some(DMatrix::from_fn(1, 6, |_, k| k as f64 * 0.1));
        acc.add(&r, &c);
    }
    assert!(acc.check(6, 3).is_ok());
    let mut v = serde_json::to_value(&acc).unwrap();
    v["nominal"]["counts"] = serde_json::json!([]);
    let bad: ControllerAccumulator = serde_json::from_value(v).unwrap();
    assert!(bad.check(6, 3).unwrap_err().contains("nominal"));
    let mut v = serde_json::to_value(&acc).unwrap();
    v["nominal"]["sums"][0] = serde_json::json!([]);
    let bad: ControllerAccumulator = serde_json::from_value(v).unwrap();
    assert!(bad.check(6, 3).is_err());
}

#[test]
fn merging_equals_adding_everything_to_one() {
    let c = ctx();
    let mut whole = ControllerAccumulator::default();
    let (mut a, mut b) = (
        ControllerAccumulator::default(),
        ControllerAccumulator::default(),
    );
    let mon = TighteningMonitor {
        phi: DMatrix::from_element(1, 1, 0.5),
        rows: DMatrix::from_element(1, 1, 1.0),
        eta_w: vec![DVector::from_element(1, 0.2); 3],
    };
    for s in 0..20 {
        whole.add(&real(s), &c);
        whole.add_tightening(&real(s), &mon);
        let part = if s.is_multiple_of(3) { &mut a } else { &mut b };
        part.add(&real(s), &c);
        part.add_tightening(&real(s), &mon);
    }
    b.merge(&a);
    assert_eq!(whole.finish(), b.finish());
    let st = whole.finish();
    // Two windows of 3 steps per realization of 6; w_k ∈ [−0.15, 0.51] leaves W = ±0.1.
    assert_eq!(st.tightening_windows, 40);
    assert!(st.tightening_exceedance[0]
        .iter()
        .all(|&r| r > 0.0 && r < 1.0));
    assert!(st.w_outside_rate.iter().any(|&r| r > 0.0));
    assert!(whole.check(6, 20).is_ok());
    let mut v = serde_json::to_value(&whole).unwrap();
    v["tube_exceed"][0][0] = serde_json::json!(41);
    let bad: ControllerAccumulator = serde_json::from_value(v).unwrap();
    assert!(bad.check(6, 20).unwrap_err().contains("tube_"));
    // Some realization violates x <= 1, and the cumulative fraction is monotone.
    assert!(st.violated_by_step.last().copied().unwrap_or(0.0) > 0.0);
    assert!(st.violated_by_step.windows(2).all(|w| w[0] <= w[1]));
    // d_k = 0.1 x_k leaves D = [−0.05, 0.05] exactly where |x_k| > 0.5.
    let mut outside = [0usize; 6];
    let mut worst = 0.0_f64;
    for s in 0..20 {
        let r = real(s);
        for (k, o) in outside.iter_mut().enumerate() {
            let e = (0.1 * r.states[(0, k)]).abs() - 0.05;
            if e > MISMATCH_TOLERANCE * 0.05 {
                *o += 1;
            }
            worst = worst.max(e);
        }
    }
    let expected: Vec<f64> = outside.iter().map(|&c| c as f64 / 20.0).collect();
    assert_eq!(st.d_outside_rate, expected);
    assert!(expected.iter().any(|&r| r > 0.0));
    assert!((st.d_max_excursion - worst).abs() < 1e-15);
    // The region |x| <= 0.5 is left exactly where d leaves D (d = 0.1 x), counted with the
    // region's own tolerance: (x_k, u_k) outside by more than 1e-9 × 100.
    let mut region = [0usize; 6];
    for s in 0..20 {
        let r = real(s);
        for (k, o) in region.iter_mut().enumerate() {
            if r.states[(0, k)].abs() - 0.5 > MISMATCH_TOLERANCE * 100.0 {
                *o += 1;
            }
        }
    }
    let expected: Vec<f64> = region.iter().map(|&c| c as f64 / 20.0).collect();
    assert_eq!(st.region_outside_rate, expected);
    assert!(expected.iter().any(|&r| r > 0.0));
    assert!(st.region_max_excursion > 0.0);
}
