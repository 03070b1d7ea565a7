//! Criterion benchmarks of every controller on the DC-DC scenarios:
//!
//! - `design/<scenario>/<controller>`: the whole offline design (`TrackingDesign::new`).
//! - `step/<scenario>/<controller>/<backend>`: one online step (`TrackingMpc::step`: estimator,
//!   setpoint shift, QP data, solve, input) on a fixed sequence of states recorded from closed
//!   loops of that controller on the scenario's true plant. The controller is stateful
//!   (estimator, warm start), so it is reset once at the first recorded state and then cycles
//!   through the sequence.
//!
//! Scenarios: the embedded DC-DC scenario (`Scenario::default_dcdc()`), `scenarios/dcdc_small_d.toml`
//! and, for the step benchmarks, the oscillating masses `scenarios/masses.toml` (n = 12, m = 3,
//! N = 30).
//!
//! Criterion reports the mean time per step over batches of steps. After each step benchmark
//! the same controller runs `PASSES` more passes over the sequence and the per-step wall times
//! of `StepReport::solve_time` (the whole step, timed inside `step`) give a per-step median and
//! 99th percentile, printed in a table at the end of each group.
//!
//! Diagnostics (DC-DC only), to explain the DS-RMPC/nominal ratio:
//! - `step_same_states/dcdc/<controller>`: every controller on DS-RMPC's recorded states;
//! - `step/dcdc/dsrmpc_no_estimator/<backend>`: DS-RMPC with `estimator = { kind = "none" }`
//!   (no estimator and no setpoint shift; the QP is DS-RMPC's).
//!
//! `cargo bench --bench controllers` (filter with e.g. `-- step/dcdc/`).

mod common;
use common::active_set_report;

use std::sync::Arc;
use std::time::Duration;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, SamplingMode};
use nalgebra::{DMatrix, DVector};

use dsmpc::controller::{Controller, ControllerKind, StepStatus, TrackingDesign, TrackingMpc};
use dsmpc::qp::QpBackend;
use dsmpc::scenario::Scenario;
use dsmpc::sim::{realization_rng, simulate};

/// Closed loops recorded per controller (40 steps each on the DC-DC scenarios).
const RECORDED_RUNS: u64 = 10;

const BACKENDS: [QpBackend; 2] = [QpBackend::ActiveSet, QpBackend::Clarabel];

/// Passes over the recorded sequence for the per-step quantiles.
const PASSES: usize = 50;

/// The embedded DC-DC scenario with the estimator switched off.
fn dcdc_without_estimator() -> Scenario {
    let text = include_str!("../scenarios/dcdc.toml");
    let key = r#"estimator = { kind = "kalman" }"#;
    assert!(
        text.contains(key),
        "scenarios/dcdc.toml names its estimator"
    );
    Scenario::from_toml_str(
        &text.replace(key, r#"estimator = { kind = "none" }"#),
        "scenarios/dcdc.toml without estimator",
    )
    .expect("the modified scenario is valid")
}

/// Per-step mean, median and 99th percentile (µs) of `StepReport::solve_time` over `PASSES`
/// passes of `ctrl` over the sequence.
fn step_quantiles(
    ctrl: &mut TrackingMpc,
    states: &[DVector<f64>],
    setpoints: &[DVector<f64>],
    u: &mut DVector<f64>,
) -> StepTimes {
    let mut t = Vec::with_capacity(PASSES * states.len());
    for _ in 0..PASSES {
        for (x, s) in states.iter().zip(setpoints) {
            let rep = ctrl.step(x, s, u).expect("step");
            t.push(rep.solve_time.as_secs_f64() * 1e6);
        }
    }
    t.sort_by(f64::total_cmp);
    let q = |p: f64| t[((t.len() - 1) as f64 * p).round() as usize];
    StepTimes {
        mean: t.iter().sum::<f64>() / t.len() as f64,
        median: q(0.5),
        p99: q(0.99),
    }
}

/// Per-step statistics in µs.
struct StepTimes {
    mean: f64,
    median: f64,
    p99: f64,
}

/// Benchmarks `ctrl` cycling through `states`, then measures its per-step quantiles.
fn bench_cycle(
    g: &mut criterion::BenchmarkGroup<'_, criterion::measurement::WallTime>,
    id: BenchmarkId,
    mut ctrl: TrackingMpc,
    states: &[DVector<f64>],
    setpoints: &[DVector<f64>],
) -> StepTimes {
    let mut u = DVector::zeros(ctrl.design().problem().model.n_inputs());
    ctrl.reset(&states[0]).expect("reset");
    let mut i = 0usize;
    g.bench_function(id, |b| {
        b.iter(|| {
            let rep = ctrl.step(&states[i], &setpoints[i], &mut u).expect("step");
            i += 1;
            if i == states.len() {
                i = 0;
            }
            rep
        })
    });
    step_quantiles(&mut ctrl, states, setpoints, &mut u)
}

fn print_quantiles(group: &str, rows: &[(String, StepTimes)]) {
    println!("\n{group}: per-step StepReport::solve_time over {PASSES} passes");
    println!(
        "{:<36} {:>10} {:>10} {:>10}",
        "benchmark", "mean us", "median us", "p99 us"
    );
    for (id, t) in rows {
        println!(
            "{id:<36} {:>10.3} {:>10.3} {:>10.3}",
            t.mean, t.median, t.p99
        );
    }
    println!();
}

fn scenarios() -> Vec<(&'static str, Scenario)> {
    let small_d = include_str!("../scenarios/dcdc_small_d.toml");
    vec![
        (
            "dcdc",
            Scenario::default_dcdc().expect("the embedded scenario is valid"),
        ),
        (
            "dcdc_small_d",
            Scenario::from_toml_str(small_d, "scenarios/dcdc_small_d.toml")
                .expect("scenarios/dcdc_small_d.toml is valid"),
        ),
    ]
}

/// The step benchmarks' scenarios: the DC-DC ones and the oscillating masses of Wang & Boyd
/// (`scenarios/masses.toml`, n = 12, m = 3, N = 30). The design benchmarks leave the masses out:
/// robust tube MPC's design there takes about 20 s (its gain search), `dsmpc bench` times it.
fn step_scenarios() -> Vec<(&'static str, Scenario)> {
    let mut v = scenarios();
    let masses = include_str!("../scenarios/masses.toml");
    v.push((
        "masses",
        Scenario::from_toml_str(masses, "scenarios/masses.toml")
            .expect("scenarios/masses.toml is valid"),
    ));
    v
}

/// The designs that succeed on `scenario`; the others are named with the reason.
fn designs(name: &str, scenario: &Scenario) -> Vec<Arc<TrackingDesign>> {
    ControllerKind::ALL
        .into_iter()
        .filter_map(|k| match TrackingDesign::new(&scenario.problem, k) {
            Ok(d) => Some(Arc::new(d)),
            Err(e) => {
                eprintln!(
                    "note: {} is not applicable on {name}, skipped: {e}",
                    k.name()
                );
                None
            }
        })
        .collect()
}

/// The states and setpoints of `RECORDED_RUNS` closed loops of `design` (active-set backend)
/// on the scenario's true plant, realization r using the disturbance stream r.
fn record_states(
    design: &Arc<TrackingDesign>,
    scenario: &Scenario,
) -> (Vec<DVector<f64>>, Vec<DVector<f64>>) {
    let pr = &scenario.problem;
    let sim = &scenario.simulation;
    let n = pr.model.n_states();
    let mut states = Vec::new();
    let mut setpoints = Vec::new();
    let mut fallbacks = 0usize;
    for r in 0..RECORDED_RUNS {
        let mut rng = realization_rng(sim.seed, r);
        let mut ws = DMatrix::zeros(n, sim.steps);
        let mut wk = DVector::zeros(n);
        for k in 0..sim.steps {
            pr.w.sample(&mut rng, &mut wk);
            ws.set_column(k, &wk);
        }
        let mut ctrl = TrackingMpc::builder(design.clone())
            .backend(QpBackend::ActiveSet)
            .build()
            .expect("controller setup");
        let real = simulate(
            &mut ctrl,
            &scenario.plant,
            pr.model.c(),
            pr.model.d(),
            sim,
            &ws,
        )
        .expect("closed loop");
        fallbacks += real.fallback.iter().filter(|&&f| f).count();
        for k in 0..sim.steps {
            states.push(real.states.column(k).into_owned());
            setpoints.push(real.setpoints.column(k).into_owned());
        }
    }
    if fallbacks > 0 {
        eprintln!(
            "note: {}: {fallbacks} of {} recorded steps used the fallback policy",
            design.name.as_str(),
            states.len()
        );
    }
    (states, setpoints)
}

fn bench_design(c: &mut Criterion) {
    for (name, scenario) in scenarios() {
        let mut g = c.benchmark_group(format!("design/{name}"));
        g.sample_size(10)
            .sampling_mode(SamplingMode::Flat)
            .warm_up_time(Duration::from_millis(500))
            .measurement_time(Duration::from_secs(3));
        for k in ControllerKind::ALL {
            if TrackingDesign::new(&scenario.problem, k).is_err() {
                continue; // named by `designs` in the step benchmarks
            }
            g.bench_function(k.name(), |b| {
                b.iter(|| TrackingDesign::new(&scenario.problem, k).expect("design"))
            });
        }
        g.finish();
    }
}

fn bench_step(c: &mut Criterion) {
    for (name, scenario) in step_scenarios() {
        let group = format!("step/{name}");
        let mut g = c.benchmark_group(&group);
        g.warm_up_time(Duration::from_secs(1))
            .measurement_time(Duration::from_secs(3));
        let mut rows = Vec::new();
        for design in designs(name, &scenario) {
            let (states, setpoints) = record_states(&design, &scenario);
            println!(
                "{group}/{}: {}",
                design.name.as_str(),
                active_set_report(&design, &states, &setpoints)
            );
            for backend in BACKENDS {
                let mut ctrl = TrackingMpc::builder(design.clone())
                    .backend(backend)
                    .build()
                    .expect("controller setup");
                ctrl.reset(&states[0]).expect("reset");
                let mut u = DVector::zeros(scenario.problem.model.n_inputs());
                // One untimed pass: counts the steps that do not end optimal.
                let mut fallbacks = 0usize;
                for (x, s) in states.iter().zip(&setpoints) {
                    let rep = ctrl.step(x, s, &mut u).expect("step");
                    fallbacks += usize::from(rep.status == StepStatus::Fallback);
                }
                if fallbacks > 0 {
                    eprintln!(
                        "note: {group}/{}/{}: {fallbacks} of {} steps of the cycle used the fallback policy",
                        design.name.as_str(),
                        backend.name(),
                        states.len()
                    );
                }
                let ctrl = TrackingMpc::builder(design.clone())
                    .backend(backend)
                    .build()
                    .expect("controller setup");
                let id = BenchmarkId::new(design.name.as_str(), backend.name());
                let t = bench_cycle(&mut g, id, ctrl, &states, &setpoints);
                rows.push((format!("{}/{}", design.name.as_str(), backend.name()), t));
            }
        }
        if name == "dcdc" {
            let sc = dcdc_without_estimator();
            let design =
                Arc::new(TrackingDesign::new(&sc.problem, ControllerKind::Dsrmpc).expect("design"));
            let (states, setpoints) = record_states(&design, &sc);
            for backend in BACKENDS {
                let ctrl = TrackingMpc::builder(design.clone())
                    .backend(backend)
                    .build()
                    .expect("controller setup");
                let id = BenchmarkId::new("dsrmpc_no_estimator", backend.name());
                let t = bench_cycle(&mut g, id, ctrl, &states, &setpoints);
                rows.push((format!("dsrmpc_no_estimator/{}", backend.name()), t));
            }
        }
        g.finish();
        print_quantiles(&group, &rows);
    }

    // Every controller on the same states: DS-RMPC's closed loops on the DC-DC scenario.
    let scenario = Scenario::default_dcdc().expect("the embedded scenario is valid");
    let all = designs("dcdc", &scenario);
    let reference = all
        .iter()
        .find(|d| d.kind == Some(ControllerKind::Dsrmpc))
        .expect("DS-RMPC design");
    let (states, setpoints) = record_states(reference, &scenario);
    let group = "step_same_states/dcdc";
    let mut g = c.benchmark_group(group);
    g.warm_up_time(Duration::from_secs(1))
        .measurement_time(Duration::from_secs(3));
    let mut rows = Vec::new();
    for design in &all {
        let ctrl = TrackingMpc::builder(design.clone())
            .backend(QpBackend::ActiveSet)
            .build()
            .expect("controller setup");
        let id = BenchmarkId::new(design.name.as_str(), QpBackend::ActiveSet.name());
        let t = bench_cycle(&mut g, id, ctrl, &states, &setpoints);
        rows.push((
            format!("{}/{}", design.name.as_str(), QpBackend::ActiveSet.name()),
            t,
        ));
    }
    g.finish();
    print_quantiles(group, &rows);
}

criterion_group!(benches, bench_step, bench_design);
criterion_main!(benches);
