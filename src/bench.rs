//! `dsmpc bench`: per-step solve times of every controller with both QP backends on the same
//! recorded sequence of QPs, and the offline design times — in one process, side by side.

use std::sync::{Arc, Mutex};
use std::time::Instant;

use nalgebra::DVector;
use serde::Serialize;

use crate::controller::{TrackingDesign, TrackingMpc};
use crate::error::Error;
use crate::qp::{ActiveSetQp, ActiveSetSettings, ClarabelQp, QpError, QpSolver, QpStatus};
use crate::scenario::Scenario;
use crate::sim::{disturbance_sequence, simulate};
use crate::study::Study;

/// Timing statistics of one backend, in microseconds, over every solve of every pass (each
/// solve timed on its own, as an external solver's harness times its solves).
#[derive(Debug, Clone, Copy, Serialize)]
pub struct BackendTiming {
    /// Median per-solve time.
    pub median_us: f64,
    /// 99th percentile.
    pub p99_us: f64,
    /// Mean.
    pub mean_us: f64,
    /// The slowest solve.
    pub max_us: f64,
}

/// One controller's timings.
#[derive(Debug, Clone, Serialize)]
pub struct ControllerTiming {
    /// The active-set backend.
    pub fast: BackendTiming,
    /// Clarabel, on the first [`CLARABEL_INSTANCES`] instances.
    pub clarabel: BackendTiming,
    /// clarabel median / fast median.
    pub ratio: f64,
    /// QPs in the recorded sequence.
    pub qps: usize,
    /// Largest difference between the two backends' minimizers over the sequence.
    pub max_difference: f64,
    /// The active-set solver's iterations (additions plus removals) per solve: mean.
    pub mean_iterations: f64,
    /// The largest iteration count of one solve (the cap is 50·(variables + rows)).
    pub max_iterations: usize,
    /// QPs of the sequence that are infeasible (the closed loop's fallback steps).
    pub infeasible: usize,
}

/// The result of `dsmpc bench`.
#[derive(Debug, Clone, Serialize)]
pub struct BenchReport {
    /// Per controller.
    pub controllers: std::collections::BTreeMap<String, ControllerTiming>,
    /// Offline design time per controller, designed alone, in milliseconds (median of
    /// [`DESIGN_REPEATS`]).
    pub design_ms: std::collections::BTreeMap<String, f64>,
    /// Wall time of designing every controller together ([`TrackingDesign::new_many`]: in
    /// parallel, with the scenario samples shared), in milliseconds (median of
    /// [`DESIGN_REPEATS`]).
    pub design_all_ms: f64,
    /// DS-RMPC's median over the nominal MPC's, with the fast backend.
    pub dsrmpc_over_nominal: Option<f64>,
}

/// The instances Clarabel is timed on (the first of the sequence), and compared on.
pub const CLARABEL_INSTANCES: usize = 200;

/// The wall time Clarabel's timing may take per controller (seconds); at least one instance.
pub const CLARABEL_BUDGET_S: f64 = 10.0;

/// A design slower than this (ms) is timed once instead of [`DESIGN_REPEATS`] times.
pub const SLOW_DESIGN_MS: f64 = 2000.0;

/// Repetitions of each design timing (the median is reported).
pub const DESIGN_REPEATS: usize = 5;

/// The online data (q, b) of one QP.
type QpData = (DVector<f64>, DVector<f64>);

/// Records the (q, b) of every solve while delegating to the active-set solver (with the
/// controllers' own Clarabel retry behind it, as in any closed loop).
struct Recorder {
    inner: ActiveSetQp,
    log: Arc<Mutex<Vec<QpData>>>,
}

impl QpSolver for Recorder {
    fn solve(&mut self, q: &DVector<f64>, b: &DVector<f64>, y: &mut DVector<f64>) -> QpStatus {
        self.log
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .push((q.clone(), b.clone()));
        self.inner.solve(q, b, y)
    }
    fn n_variables(&self) -> usize {
        self.inner.n_variables()
    }
    fn n_constraints(&self) -> usize {
        self.inner.n_constraints()
    }
}

/// The `p`-quantile of sorted values (the nearest rank), NaN for none.
fn quantile(sorted: &[f64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

/// Times `solver` on `seq`, `repeats` passes in order; with a `budget` (seconds), it stops
/// after the instance that exhausts it (at least one is timed).
fn time_backend(
    solver: &mut dyn QpSolver,
    seq: &[QpData],
    repeats: usize,
    y: &mut DVector<f64>,
    budget: Option<f64>,
) -> (BackendTiming, Vec<DVector<f64>>) {
    let mut times = Vec::with_capacity(seq.len() * repeats);
    let mut sols = Vec::with_capacity(seq.len());
    let started = Instant::now();
    'passes: for r in 0..repeats {
        // Each pass starts without a warm start, as the DAQP harness's passes do.
        solver.reset_warm_start();
        for (q, b) in seq {
            if budget.is_some_and(|s| started.elapsed().as_secs_f64() > s) {
                break 'passes;
            }
            let t0 = Instant::now();
            let st = solver.solve(q, b, y);
            times.push(t0.elapsed().as_secs_f64() * 1e6);
            if r == 0 {
                sols.push(if st == QpStatus::Solved {
                    y.clone()
                } else {
                    DVector::from_element(y.len(), f64::NAN)
                });
            }
        }
    }
    times.sort_by(|a, b| a.total_cmp(b));
    let mean_us = times.iter().sum::<f64>() / times.len().max(1) as f64;
    (
        BackendTiming {
            median_us: quantile(&times, 0.5),
            p99_us: quantile(&times, 0.99),
            mean_us,
            max_us: times.last().copied().unwrap_or(f64::NAN),
        },
        sols,
    )
}

/// Runs the benchmark: for each controller, `runs` closed loops of the scenario record the QPs
/// (in the order met); the active-set solver then solves that sequence in order `repeats`
/// times, Clarabel its first [`CLARABEL_INSTANCES`] instances `max(1, repeats / 10)` times.
/// With a directory `qpseq`, each controller's recorded QPs are also written to
/// `<qpseq>/<controller>.qpseq` ([`write_qpseq`]); a directory that cannot be created or
/// written is an error about `qpseq`.
pub fn run_bench(
    scenario: &Scenario,
    runs: usize,
    repeats: usize,
    qpseq: Option<&std::path::Path>,
) -> Result<BenchReport, Error> {
    if let Some(dir) = qpseq {
        std::fs::create_dir_all(dir)
            .map_err(|e| qpseq_error(format!("cannot create {}: {e}", dir.display())))?;
    }
    let (design_ms, design_all_ms) = design_times(scenario);
    let kinds = &scenario.controllers;
    let (designs, _) = Study::builder(scenario).candidates(kinds).design()?;
    let mut controllers = std::collections::BTreeMap::new();
    for d in &designs {
        let timing = time_controller(d, scenario, runs, repeats, qpseq)?;
        controllers.insert(d.name.clone(), timing);
    }
    let dsrmpc_over_nominal = match (controllers.get("dsrmpc"), controllers.get("nominal")) {
        (Some(a), Some(b)) => Some(a.fast.median_us / b.fast.median_us),
        _ => None,
    };
    Ok(BenchReport {
        controllers,
        design_ms,
        design_all_ms,
        dsrmpc_over_nominal,
    })
}

/// The error about the `qpseq` directory.
fn qpseq_error(reason: String) -> Error {
    Error::from(crate::scenario::ScenarioError::Invalid {
        key: "qpseq".into(),
        reason,
    })
}

/// The median of up to [`DESIGN_REPEATS`] timings of `f` in milliseconds (one when the first
/// exceeds [`SLOW_DESIGN_MS`]); `None` when `f` fails.
fn median_ms(f: &dyn Fn() -> bool) -> Option<f64> {
    let mut t = Vec::with_capacity(DESIGN_REPEATS);
    for _ in 0..DESIGN_REPEATS {
        let t0 = Instant::now();
        if !f() {
            return None;
        }
        t.push(t0.elapsed().as_secs_f64() * 1e3);
        if t[0] > SLOW_DESIGN_MS {
            // One timing of a design this slow is enough; repeating it would dominate.
            break;
        }
    }
    t.sort_by(f64::total_cmp);
    Some(t[t.len() / 2])
}

/// The design times in milliseconds: per controller of the scenario that can be designed
/// (the four of Fig. 1 unless it lists others), and of all of them designed together.
fn design_times(scenario: &Scenario) -> (std::collections::BTreeMap<String, f64>, f64) {
    let mut design_ms = std::collections::BTreeMap::new();
    let kinds = &scenario.controllers;
    for &k in kinds {
        if let Some(ms) = median_ms(&|| TrackingDesign::new(&scenario.problem, k).is_ok()) {
            design_ms.insert(k.name().to_string(), ms);
        }
    }
    let design_all_ms = median_ms(&|| {
        let _ = TrackingDesign::new_many(&scenario.problem, kinds);
        true
    })
    .unwrap_or(f64::NAN);
    (design_ms, design_all_ms)
}

/// Records `runs` closed loops of design `d`, times both backends on the recorded QPs
/// (writing them to `<qpseq>/<name>.qpseq` with a directory) and compares their solutions.
fn time_controller(
    d: &Arc<TrackingDesign>,
    scenario: &Scenario,
    runs: usize,
    repeats: usize,
    qpseq: Option<&std::path::Path>,
) -> Result<ControllerTiming, Error> {
    let seq = record(d, scenario, runs)?;
    let qe = |e: QpError| Error::from(crate::design::DesignError::Qp(e));
    let mut fast =
        ActiveSetQp::new(&d.qp.hessian, &d.qp.a, ActiveSetSettings::default()).map_err(qe)?;
    let mut cl = ClarabelQp::new(&d.qp.hessian, &d.qp.a).map_err(qe)?;
    let mut y = DVector::zeros(d.qp.n_variables());
    let (tf, sf) = time_backend(&mut fast, &seq, repeats, &mut y, None);
    // Iterations and verdicts of one more pass, in the same order.
    fast.reset_warm_start();
    let (mut iters, mut max_iterations, mut infeasible) = (0usize, 0usize, 0usize);
    for (q, b) in &seq {
        if fast.solve(q, b, &mut y) == QpStatus::Infeasible {
            infeasible += 1;
        }
        iters += fast.iterations();
        max_iterations = max_iterations.max(fast.iterations());
    }
    if let Some(dir) = qpseq {
        let path = dir.join(format!("{}.qpseq", d.name));
        write_qpseq(&path, d, &seq, &sf)
            .map_err(|e| qpseq_error(format!("cannot write {}: {e}", path.display())))?;
    }
    // Clarabel on the first CLARABEL_INSTANCES instances, within CLARABEL_BUDGET_S: on
    // large QPs (robust tube MPC in generator form on the masses, 2169 variables) each of
    // its solves takes seconds, and the ratio needs no more.
    let head = &seq[..seq.len().min(CLARABEL_INSTANCES)];
    let (tc, sc) = time_backend(
        &mut cl,
        head,
        1.max(repeats / 10),
        &mut y,
        Some(CLARABEL_BUDGET_S),
    );
    let max_difference = sf
        .iter()
        .zip(sc.iter())
        .map(|(a, b)| {
            if a.iter().any(|v| v.is_nan()) || b.iter().any(|v| v.is_nan()) {
                0.0
            } else {
                (a - b).amax()
            }
        })
        .fold(0.0, f64::max);
    Ok(ControllerTiming {
        fast: tf,
        clarabel: tc,
        ratio: tc.median_us / tf.median_us,
        qps: seq.len(),
        max_difference,
        mean_iterations: iters as f64 / seq.len().max(1) as f64,
        max_iterations,
        infeasible,
    })
}

/// Writes the recorded QPs of `d` in the qpseq format (docs/performance.md, "The qpseq format"):
/// `qpseq n m K 1`, H and A row-major, then per instance q, b and the project's solution y
/// (NaN for an infeasible instance), every number in shortest round-trip form.
pub fn write_qpseq(
    path: &std::path::Path,
    d: &TrackingDesign,
    seq: &[QpData],
    sols: &[DVector<f64>],
) -> std::io::Result<()> {
    use std::io::Write;
    let mut f = std::io::BufWriter::new(std::fs::File::create(path)?);
    let (n, m) = (d.qp.n_variables(), d.qp.n_constraints());
    writeln!(f, "qpseq {n} {m} {} 1", seq.len())?;
    let row = |f: &mut std::io::BufWriter<std::fs::File>, v: &mut dyn Iterator<Item = f64>| {
        let line: Vec<String> = v.map(|x| format!("{x:e}")).collect();
        writeln!(f, "{}", line.join(" "))
    };
    for i in 0..n {
        row(&mut f, &mut (0..n).map(|j| d.qp.hessian[(i, j)]))?;
    }
    for i in 0..m {
        row(&mut f, &mut (0..n).map(|j| d.qp.a[(i, j)]))?;
    }
    for ((q, b), y) in seq.iter().zip(sols) {
        row(&mut f, &mut q.iter().copied())?;
        row(&mut f, &mut b.iter().copied())?;
        row(&mut f, &mut y.iter().copied())?;
    }
    f.flush()
}

fn record(d: &Arc<TrackingDesign>, scenario: &Scenario, runs: usize) -> Result<Vec<QpData>, Error> {
    let log = Arc::new(Mutex::new(Vec::new()));
    let pr = &scenario.problem;
    for r in 0..runs {
        let inner = ActiveSetQp::new(&d.qp.hessian, &d.qp.a, ActiveSetSettings::default())
            .map_err(crate::design::DesignError::Qp)?;
        let rec = Recorder {
            inner,
            log: log.clone(),
        };
        let mut ctrl = TrackingMpc::builder(d.clone())
            .solver(Box::new(rec))
            .build()?;
        let ws = disturbance_sequence(
            &pr.w,
            scenario.simulation.seed,
            r as u64,
            scenario.simulation.steps,
        );
        simulate(
            &mut ctrl,
            &scenario.plant,
            pr.model.c(),
            pr.model.d(),
            &scenario.simulation,
            &ws,
        )?;
    }
    let out = log.lock().unwrap_or_else(|e| e.into_inner()).clone();
    Ok(out)
}

/// The report as a table.
pub fn bench_table(r: &BenchReport) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let w = r
        .controllers
        .keys()
        .map(|n| n.len())
        .max()
        .unwrap_or(0)
        .max(9);
    let _ = writeln!(
        s,
        "{:<w$} {:>9} {:>9} {:>9} {:>9} {:>11} {:>11} {:>10} {:>7} {:>6} {:>9}",
        "controller",
        "med. us",
        "p99 us",
        "mean us",
        "max us",
        "iter mean",
        "clar. med",
        "ratio",
        "QPs",
        "infeas",
        "max |dy|"
    );
    for (name, t) in &r.controllers {
        let _ = writeln!(
            s,
            "{:<w$} {:>9.3} {:>9.3} {:>9.3} {:>9.1} {:>6.2}/{:<4} {:>11.1} {:>9.0}x {:>7} {:>6} {:>9.1e}",
            name,
            t.fast.median_us,
            t.fast.p99_us,
            t.fast.mean_us,
            t.fast.max_us,
            t.mean_iterations,
            t.max_iterations,
            t.clarabel.median_us,
            t.ratio,
            t.qps,
            t.infeasible,
            t.max_difference
        );
    }
    let _ = writeln!(
        s,
        "(active-set backend, each solve timed, over every pass; 'iter mean' = mean/max iterations; clar. med = Clarabel's median, ratio = medians; max |dy| against unpolished Clarabel)"
    );
    for (name, ms) in &r.design_ms {
        let _ = writeln!(s, "design {name}: {ms:.1} ms");
    }
    let _ = writeln!(
        s,
        "design of all controllers together (parallel, shared samples): {:.1} ms",
        r.design_all_ms
    );
    if let Some(x) = r.dsrmpc_over_nominal {
        let _ = writeln!(s, "DS-RMPC / nominal (fast, median): {x:.2}");
    }
    s
}
