//! Criterion benchmarks: one DS-RMPC step and the whole offline design, on the DC-DC scenario.

use std::sync::Arc;

use criterion::{criterion_group, criterion_main, Criterion};
use nalgebra::DVector;

use dsmpc::controller::{Controller, ControllerKind, TrackingDesign, TrackingMpc};
use dsmpc::scenario::Scenario;

fn bench(c: &mut Criterion) {
    let scenario = Scenario::default_dcdc().expect("embedded scenario is valid");
    c.bench_function("dsrmpc_offline_design_dcdc", |b| {
        b.iter(|| TrackingDesign::new(&scenario.problem, ControllerKind::Dsrmpc).expect("design"))
    });
    let design =
        Arc::new(TrackingDesign::new(&scenario.problem, ControllerKind::Dsrmpc).expect("design"));
    let mut ctrl = TrackingMpc::new(design).expect("controller");
    // A fixed cycle of states from the operating region, so that the solver does real work.
    let states: Vec<DVector<f64>> = (0..16)
        .map(|i| {
            let t = i as f64 / 16.0 * std::f64::consts::TAU;
            DVector::from_vec(vec![1.5 * t.cos(), 2.0 * t.sin()])
        })
        .collect();
    let s = DVector::from_vec(vec![0.0]);
    let mut u = DVector::zeros(1);
    ctrl.reset(&states[0]);
    let mut i = 0usize;
    c.bench_function("dsrmpc_step_dcdc_clarabel", |b| {
        b.iter(|| {
            i = (i + 1) % states.len();
            ctrl.step(&states[i], &s, &mut u).expect("step")
        })
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
