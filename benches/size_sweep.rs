//! Criterion size sweep of DS-RMPC on random stabilizable systems: the offline design and the
//! online step (active-set backend, and Clarabel for comparison) for n states, m inputs and
//! horizon N.
//!
//! Each (n, m) gets its own seeded system, the same for every N: A with entries N(0, 1/n) scaled to
//! ρ(A) = 1.05, B with entries N(0, 1), C = the first m rows of I (p = m), D = 0; Q = I, R = I;
//! chance constraints |x_i| ≤ 10 (two rows per state, ε = 0.2), hard inputs |u_i| ≤ 5
//! (ε_u = 0.2), D = [−0.01, 0.01]^n, w uniform on [−0.01, 0.01]^n, default settings
//! otherwise.
//!
//! Up to 100 systems are drawn per (n, m) (seed + 10⁶·draw); a draw is rejected, with the
//! reason printed, when `LinearModel::new` rejects it or when the Kalman gains of the default
//! estimator (21) cannot be computed (checked up front, because the design computes them only
//! after the tubes and the terminal set). The latter happens for perfectly detectable
//! augmented models whenever nalgebra's Schur iteration does not converge on
//! `[A I; 0 I]ᵀ` (n-fold eigenvalue 1), which `is_stabilizable` reports as "not stabilizable"
//! (a library bug, see `docs/performance.md`). A combination whose design then fails is
//! skipped with the reason.
//!
//! The design of every combination is first run once in a child process (this executable,
//! re-run with `DSMPC_SWEEP_PROBE=n,m,N`) that is killed after a time budget, so that a
//! pathologically slow design is reported and excluded instead of hanging the sweep.
//!
//! Environment:
//! - `DSMPC_SWEEP=quick`: n ∈ {2, 4}, N ∈ {5, 10}; `full` (default): n ∈ {2, 4, 8, 16},
//!   N ∈ {5, 10, 20, 40}; m ∈ {1, 2, 4} with m ≤ n in both.
//! - `DSMPC_SWEEP_BUDGET_S`: the design time budget per combination in seconds (default 30).
//! - `DSMPC_SWEEP_DESIGN_BENCH_S`: designs slower than this (in the probe; default 2 s) are not
//!   repeated by criterion (10+ samples); the probe's single time is printed instead.
//!
//! `cargo bench --bench size_sweep`, `DSMPC_SWEEP=quick cargo bench --bench size_sweep`.

mod common;
use common::active_set_report;

use std::io::{Read, Write};
use std::process::{Command, Stdio};
use std::sync::Arc;
use std::time::{Duration, Instant};

use criterion::{BenchmarkId, Criterion, SamplingMode};
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use dsmpc::controller::{Controller, ControllerKind, StepStatus, TrackingDesign, TrackingMpc};
use dsmpc::design::{Constraints, ControllerSettings, Feedback, FeedbackName, Problem};
use dsmpc::estimator::{EstimatorSettings, KalmanEstimator};
use dsmpc::linalg::spectral_radius;
use dsmpc::model::LinearModel;
use dsmpc::plant::{Plant, ScheduleEntry};
use dsmpc::qp::QpBackend;
use dsmpc::sets::BoxSet;
use dsmpc::sim::{realization_rng, simulate, SimulationSettings};
use dsmpc::uncertainty::{DisturbanceSet, StochasticDisturbance, StochasticKind};

const PROBE_VAR: &str = "DSMPC_SWEEP_PROBE";
/// Steps per recorded closed loop, and recorded closed loops per combination.
const STEPS: usize = 40;
const RUNS: u64 = 2;

#[derive(Debug, Clone, Copy)]
struct Combo {
    n: usize,
    m: usize,
    horizon: usize,
}

impl Combo {
    fn id(self) -> String {
        format!("n{}_m{}_N{}", self.n, self.m, self.horizon)
    }
    /// The seed of the system: the same (A, B) for every horizon of a given (n, m).
    fn system_seed(self) -> u64 {
        (self.n as u64) * 10_000 + (self.m as u64) * 100
    }
    /// The seed of the recorded closed loops.
    fn loop_seed(self) -> u64 {
        self.system_seed() + self.horizon as u64
    }
}

fn env_f64(key: &str, default: f64) -> f64 {
    std::env::var(key)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn combos() -> Vec<Combo> {
    // `quick` by default so that a plain `cargo bench` stays short; `DSMPC_SWEEP=full` runs the
    // whole sweep (about 16 minutes on 2 cores).
    let mode = std::env::var("DSMPC_SWEEP").unwrap_or_else(|_| "quick".into());
    let (ns, hs): (&[usize], &[usize]) = match mode.as_str() {
        "quick" => (&[2, 4], &[5, 10]),
        "full" => (&[2, 4, 8, 16], &[5, 10, 20, 40]),
        other => panic!("DSMPC_SWEEP must be `quick` or `full`, found `{other}`"),
    };
    let mut out = Vec::new();
    for &n in ns {
        for m in [1, 2, 4] {
            if m > n {
                continue;
            }
            for &horizon in hs {
                out.push(Combo { n, m, horizon });
            }
        }
    }
    out
}

fn boxset(n: usize, r: f64) -> BoxSet {
    BoxSet::new(DVector::from_element(n, -r), DVector::from_element(n, r)).expect("box")
}

/// `[I; −I]` (2k × k) and the bound `r` on every row.
fn abs_rows(k: usize, r: f64) -> (DMatrix<f64>, DVector<f64>) {
    let mut h = DMatrix::zeros(2 * k, k);
    for i in 0..k {
        h[(i, i)] = 1.0;
        h[(k + i, i)] = -1.0;
    }
    (h, DVector::from_element(2 * k, r))
}

/// Random systems drawn per (n, m) before the combination is skipped (see [`problem`]).
/// The Kalman check rejects about 16 % of the draws for n = 4, 56 % for n = 8 and 94 % for
/// n = 16 (see the module documentation); a rejected draw costs milliseconds.
const MAX_DRAWS: u64 = 100;

/// The random problem of draw `draw` of a combination, or why it is rejected.
fn problem_draw(c: Combo, draw: u64) -> Result<Problem, String> {
    let (n, m) = (c.n, c.m);
    let mut rng = ChaCha8Rng::seed_from_u64(c.system_seed() + 1_000_000 * draw);
    let sd = (1.0 / n as f64).sqrt();
    let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
    let a0 = DMatrix::from_fn(n, n, |_, _| sd * normal());
    let rho = spectral_radius(&a0);
    if rho.is_nan() || rho <= 1e-9 {
        return Err(format!("random A has spectral radius {rho:.3e}"));
    }
    let a = a0 * (1.05 / rho);
    let b = DMatrix::from_fn(n, m, |_, _| normal());
    let cm = DMatrix::identity(m, n);
    let model = LinearModel::new(a, b, cm, DMatrix::zeros(m, m))
        .map_err(|e| format!("LinearModel::new rejected the model: {e}"))?;
    let w = StochasticDisturbance::new(
        DisturbanceSet::Box(boxset(n, 0.01)),
        StochasticKind::Uniform,
        "w",
    )
    .map_err(|e| format!("W rejected: {e}"))?;
    let estimator = EstimatorSettings::default();
    // The design builds the estimator last, after the (possibly long) tubes and terminal set;
    // its gains are checked first so that a rejected draw costs nothing.
    if let EstimatorSettings::Kalman { .. } = estimator {
        // The defaults for this W (a box of half-width 0.01 in every state).
        let (dv, mv) = dsmpc::estimator::default_kalman_variances(&vec![0.01; n]);
        KalmanEstimator::new_diagonal(model.a(), model.b(), w.second_moment(), &dv, &mv)
            .map_err(|e| format!("Kalman gains of the estimator (21) rejected: {e}"))?;
    }
    let (h, f) = abs_rows(n, 10.0);
    let (g, g_rhs) = abs_rows(m, 5.0);
    Ok(Problem {
        model,
        d_set: DisturbanceSet::Box(boxset(n, 0.01)),
        w,
        constraints: Constraints {
            eps_x: vec![0.2; h.nrows()],
            region_rows: 0,
            h,
            f,
            g,
            g_rhs,
            eps_u: 0.2,
        },
        controller: ControllerSettings {
            horizon: c.horizon,
            q: DMatrix::identity(n, n),
            r: DMatrix::identity(m, m),
            offset_weight: None,
            feedback: Feedback::Named(FeedbackName::Lqr),
            tube_feedback: None,
            dsrmpc_recursion: dsmpc::design::Recursion::Plain,
            estimator,
            tightening: Default::default(),
            terminal: Default::default(),
            offset_correction: Default::default(),
            rpi: Default::default(),
        },
    })
}

/// The problem of a combination: the first of `MAX_DRAWS` random draws that the model
/// validation and the estimator accept (with the draw index and the earlier draws' reasons),
/// or every draw's reason.
type Drawn = (u64, Problem, Vec<String>);
fn problem(c: Combo) -> Result<Drawn, Vec<String>> {
    let mut why = Vec::new();
    for draw in 0..MAX_DRAWS {
        match problem_draw(c, draw) {
            Ok(p) => return Ok((draw, p, why)),
            Err(e) => why.push(format!("draw {draw}: {e}")),
        }
    }
    Err(why)
}

fn design(p: &Problem) -> Result<TrackingDesign, String> {
    TrackingDesign::new(p, ControllerKind::Dsrmpc).map_err(|e| format!("design failed: {e}"))
}

/// Child mode: designs one combination and prints `ok <seconds>` or `skip <reason>`.
fn probe(spec: &str) {
    let v: Vec<usize> = spec
        .split(',')
        .map(|s| s.parse().expect("DSMPC_SWEEP_PROBE=n,m,N"))
        .collect();
    let c = Combo {
        n: v[0],
        m: v[1],
        horizon: v[2],
    };
    let (draw, p) = match problem(c) {
        Ok((draw, p, rejected)) => {
            for r in rejected {
                println!("note {}", r.replace('\n', " "));
            }
            let _ = std::io::stdout().flush();
            (draw, p)
        }
        Err(why) => {
            println!(
                "skip no usable draw of {MAX_DRAWS}: {}",
                summarize(&why).replace('\n', " ")
            );
            return;
        }
    };
    let t0 = Instant::now();
    match design(&p) {
        Ok(d) => {
            println!("ok {} {draw}", t0.elapsed().as_secs_f64());
            // Where the time went, for a probe run by hand (the parent reads the first line).
            if std::env::var_os("DSMPC_SWEEP_TIMINGS").is_some() {
                eprintln!("{:?}", d.timings);
            }
        }
        Err(e) => println!("skip draw {draw}: {}", e.replace('\n', " ")),
    }
}

/// Distinct reasons of rejected draws ("draw k: reason") with their counts.
fn summarize(why: &[String]) -> String {
    let mut reasons: Vec<(String, usize)> = Vec::new();
    for w in why {
        let r = w.split_once(": ").map(|(_, r)| r).unwrap_or(w).to_string();
        match reasons.iter_mut().find(|(x, _)| *x == r) {
            Some((_, k)) => *k += 1,
            None => reasons.push((r, 1)),
        }
    }
    reasons
        .iter()
        .map(|(r, k)| format!("{k}x {r}"))
        .collect::<Vec<_>>()
        .join("; ")
}

enum Probe {
    /// Design seconds and the draw used.
    Ok(f64, u64),
    Skip(String),
}

/// Runs the design of `c` in a child process, killed after `budget`.
fn probe_in_child(c: Combo, budget: Duration) -> Probe {
    let exe = std::env::current_exe().expect("current executable");
    let mut child = Command::new(exe)
        .env(PROBE_VAR, format!("{},{},{}", c.n, c.m, c.horizon))
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .expect("spawn the design probe");
    let t0 = Instant::now();
    let mut killed = false;
    loop {
        match child.try_wait().expect("wait for the design probe") {
            Some(_) => break,
            None if t0.elapsed() > budget => {
                let _ = child.kill();
                let _ = child.wait();
                killed = true;
                break;
            }
            None => std::thread::sleep(Duration::from_millis(20)),
        }
    }
    let mut out = String::new();
    child
        .stdout
        .take()
        .expect("piped stdout")
        .read_to_string(&mut out)
        .expect("probe output");
    let notes: Vec<String> = out
        .lines()
        .filter_map(|l| l.strip_prefix("note "))
        .map(str::to_string)
        .collect();
    if !notes.is_empty() {
        println!(
            "  {}: rejected {} draw(s): {}",
            c.id(),
            notes.len(),
            summarize(&notes)
        );
    }
    if killed {
        return Probe::Skip(format!(
            "the design takes more than {:.1} s (killed)",
            budget.as_secs_f64()
        ));
    }
    let line = out.lines().last().unwrap_or("").trim().to_string();
    if let Some(t) = line.strip_prefix("ok ") {
        let mut it = t.split_whitespace();
        let secs = it.next().and_then(|v| v.parse().ok()).unwrap_or(f64::NAN);
        let draw = it.next().and_then(|v| v.parse().ok()).unwrap_or(0);
        Probe::Ok(secs, draw)
    } else if let Some(r) = line.strip_prefix("skip ") {
        Probe::Skip(r.to_string())
    } else {
        Probe::Skip(format!("the design probe failed (output {line:?})"))
    }
}

/// States and setpoints of `RUNS` closed loops of DS-RMPC (active-set backend) on the model
/// itself plus a constant disturbance 0.005·1 ∈ D, from a random initial state (halved until
/// the first OCP is feasible) towards the setpoint 1.
fn record(c: Combo, p: &Problem, d: &Arc<TrackingDesign>) -> (Vec<DVector<f64>>, DVector<f64>) {
    let (n, m) = (c.n, c.m);
    let setpoint = DVector::from_element(m, 1.0);
    let mut rng = ChaCha8Rng::seed_from_u64(c.loop_seed() + 1);
    let mut x0 = DVector::from_fn(n, |_, _| rng.random_range(-2.0..2.0));
    for _ in 0..20 {
        let mut ctrl = TrackingMpc::builder(d.clone())
            .backend(QpBackend::Clarabel)
            .build()
            .expect("controller setup");
        ctrl.reset(&x0).expect("reset");
        let mut u = DVector::zeros(m);
        let rep = ctrl.step(&x0, &setpoint, &mut u).expect("step");
        if rep.status == StepStatus::Optimal {
            break;
        }
        x0 *= 0.5;
    }
    let plant = Plant {
        a: p.model.a().clone(),
        b: p.model.b().clone(),
        persistent: vec![ScheduleEntry {
            from_step: 0,
            value: vec![0.005; n],
        }],
        noise: None,
    };
    let sim = SimulationSettings {
        x0,
        steps: STEPS,
        runs: RUNS as usize,
        seed: c.loop_seed(),
        reference: vec![ScheduleEntry {
            from_step: 0,
            value: vec![1.0; m],
        }],
    };
    let mut states = Vec::new();
    let mut fallbacks = 0usize;
    for r in 0..RUNS {
        let mut rng = realization_rng(sim.seed, r);
        let mut ws = DMatrix::zeros(n, STEPS);
        let mut wk = DVector::zeros(n);
        for k in 0..STEPS {
            p.w.sample(&mut rng, &mut wk);
            ws.set_column(k, &wk);
        }
        let mut ctrl = TrackingMpc::builder(d.clone())
            .backend(QpBackend::ActiveSet)
            .build()
            .expect("controller setup");
        let real =
            simulate(&mut ctrl, &plant, p.model.c(), p.model.d(), &sim, &ws).expect("closed loop");
        fallbacks += real.fallback.iter().filter(|&&f| f).count();
        for k in 0..STEPS {
            states.push(real.states.column(k).into_owned());
        }
    }
    if fallbacks > 0 {
        eprintln!(
            "note: {}: {fallbacks} of {} recorded steps used the fallback policy",
            c.id(),
            states.len()
        );
    }
    (states, setpoint)
}

fn sweep(crit: &mut Criterion) {
    let budget = Duration::from_secs_f64(env_f64("DSMPC_SWEEP_BUDGET_S", 30.0));
    let bench_limit = env_f64("DSMPC_SWEEP_DESIGN_BENCH_S", 2.0);
    let mut accepted = Vec::new();
    println!(
        "size sweep: design probes (budget {:.1} s each)",
        budget.as_secs_f64()
    );
    for c in combos() {
        match probe_in_child(c, budget) {
            Probe::Ok(t, draw) => {
                let note = if draw > 0 {
                    format!(" (draw {draw})")
                } else {
                    String::new()
                };
                println!("  {}: design {t:.3} s{note}", c.id());
                accepted.push((c, t));
            }
            Probe::Skip(r) => println!("  {}: skipped: {r}", c.id()),
        }
    }

    let mut g = crit.benchmark_group("sweep_design");
    g.sample_size(10)
        .sampling_mode(SamplingMode::Flat)
        .warm_up_time(Duration::from_millis(1))
        .measurement_time(Duration::from_secs(2));
    for &(c, t) in &accepted {
        if t > bench_limit {
            println!(
                "note: sweep_design/{}: not repeated by criterion (probe design {t:.2} s > {bench_limit} s)",
                c.id()
            );
            continue;
        }
        let (_, p, _) = problem(c).expect("accepted by the probe");
        // Flat sampling: 10 samples of one design each, plus the warm-up.
        g.measurement_time(Duration::from_secs_f64((15.0 * t).max(1.0)));
        g.bench_function(c.id(), |b| b.iter(|| design(&p).expect("design")));
    }
    g.finish();

    let mut g = crit.benchmark_group("sweep_step");
    g.sample_size(10)
        .warm_up_time(Duration::from_millis(300))
        .measurement_time(Duration::from_secs(1));
    for &(c, _) in &accepted {
        let (_, p, _) = problem(c).expect("accepted by the probe");
        let d = Arc::new(design(&p).expect("accepted by the probe"));
        println!(
            "  {}: QP {} variables, {} constraints, N* = {}",
            c.id(),
            d.qp.n_variables(),
            d.qp.n_constraints(),
            d.terminal.n_star
        );
        let (states, setpoint) = record(c, &p, &d);
        let setpoints = vec![setpoint.clone(); states.len()];
        println!(
            "  {}: {}",
            c.id(),
            active_set_report(&d, &states, &setpoints)
        );
        for backend in [QpBackend::ActiveSet, QpBackend::Clarabel] {
            let mut ctrl = TrackingMpc::builder(d.clone())
                .backend(backend)
                .build()
                .expect("controller setup");
            ctrl.reset(&states[0]).expect("reset");
            let mut u = DVector::zeros(c.m);
            let mut i = 0usize;
            g.bench_function(BenchmarkId::new(backend.name(), c.id()), |b| {
                b.iter(|| {
                    let rep = ctrl.step(&states[i], &setpoint, &mut u).expect("step");
                    i += 1;
                    if i == states.len() {
                        i = 0;
                    }
                    rep
                })
            });
            // Per-step times of the whole step (`StepReport::solve_time`), continuing the cycle.
            let passes = if backend == QpBackend::ActiveSet {
                20
            } else {
                2
            };
            let mut t = Vec::with_capacity(passes * states.len());
            for _ in 0..passes {
                for x in &states {
                    let rep = ctrl.step(x, &setpoint, &mut u).expect("step");
                    t.push(rep.solve_time.as_secs_f64() * 1e6);
                }
            }
            t.sort_by(f64::total_cmp);
            let q = |p: f64| t[((t.len() - 1) as f64 * p).round() as usize];
            println!(
                "  {}/{}: per step mean {:.3} us, median {:.3} us, p99 {:.3} us ({} steps)",
                c.id(),
                backend.name(),
                t.iter().sum::<f64>() / t.len() as f64,
                q(0.5),
                q(0.99),
                t.len()
            );
        }
    }
    g.finish();
}

fn main() {
    if let Ok(spec) = std::env::var(PROBE_VAR) {
        probe(&spec);
        return;
    }
    let mut c = Criterion::default().configure_from_args();
    sweep(&mut c);
    c.final_summary();
}
