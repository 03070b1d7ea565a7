//! The design corpus (issue 8): every system of `tests/common/corpus.rs` designed for every
//! controller kind.
//!
//! The corpus is a set of deterministic scenario texts (the double integrator of Raković et
//! al. 2005 at constraint scales from 1e-2 to 1e5, pure integrators and chains of integrators,
//! lightly damped and undamped oscillators, open-loop unstable systems, seeded random
//! stabilizable systems up to n = 16, ill-conditioned input matrices; explicit and LQR gains),
//! each parsed with `Scenario::from_toml_str` so that the scenario validation runs. Each
//! design of each controller (`ControllerKind::EVERY`) must either succeed or fail with a
//! documented, typed "not applicable" reason (a tightening that leaves no room, no
//! steady-state margin, an empty or not finitely determined terminal set, …); an LP or
//! solver failure, a numerical failure, a panic, or any other error fails the test, and the
//! panic message lists every such case.
//!
//! A second test re-checks the terminal sets of a deterministic sample of ten successful
//! designs (systems with n ≤ 8): the support of the set along each of its rows by
//! `HPolytope::support` against a direct Clarabel LP written here (1e-7 relative), and that
//! (z, θ̃) = (0, 0) is in the set when the tightened constraints admit the origin.
//!
//! Environment:
//! - `DSMPC_CORPUS_FILTER=substring` runs only the cases whose name contains it;
//! - `RAYON_NUM_THREADS=1` (and `--test-threads=1`) designs one case at a time, for per-design
//!   wall times without contention.
//!
//! Per-design wall times are printed with `eprintln!` (run with `-- --nocapture`).

mod common;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::{Duration, Instant};

use clarabel::algebra::CscMatrix;
use clarabel::solver::{
    DefaultSettings, DefaultSolver, IPSolver, NonnegativeConeT, SolverStatus, SupportedConeT,
};
use nalgebra::{DMatrix, DVector};
use rayon::prelude::*;

use common::corpus::{self, Case};
use dsmpc::controller::{ControllerKind, TrackingDesign};
use dsmpc::design::DesignError;
use dsmpc::linalg::LinalgError;
use dsmpc::scenario::{Scenario, ScenarioError};
use dsmpc::sets::{HPolytope, SetError, SupportFunction};
use dsmpc::terminal::TerminalError;
use dsmpc::tightening::RpiError;

/// The result of one design.
#[derive(Debug, Clone, PartialEq)]
enum Outcome {
    /// The design succeeded.
    Ok,
    /// A typed, documented reason why the controller cannot be built for this system.
    NotApplicable(String),
    /// An LP, solver or numerical failure, or a panic.
    SolverFailure(String),
    /// Any other error: a case the corpus (or the classification) does not expect.
    Unexpected(String),
}

impl Outcome {
    fn is_failure(&self) -> bool {
        matches!(self, Outcome::SolverFailure(_) | Outcome::Unexpected(_))
    }

    fn tag(&self) -> &'static str {
        match self {
            Outcome::Ok => "ok",
            Outcome::NotApplicable(_) => "n/a",
            Outcome::SolverFailure(_) => "SOLVER FAILURE",
            Outcome::Unexpected(_) => "UNEXPECTED",
        }
    }

    fn detail(&self) -> &str {
        match self {
            Outcome::Ok => "",
            Outcome::NotApplicable(s) | Outcome::SolverFailure(s) | Outcome::Unexpected(s) => s,
        }
    }
}

/// Substrings that mark an LP or solver failure in errors whose cause was turned into a
/// string on the way up (`RpiError::Set`, `TighteningError::Set`, scenario errors), and the
/// robust tube's half-space template for n ≥ 3 that fails to become invariant (with the
/// default `rpi_representation = "auto"` the generator form takes over, so it must not
/// surface).
const SOLVER_MARKERS: [&str; 4] = [
    "LP solver failed",
    "Clarabel",
    "returned Unbounded",
    "did not become invariant",
];

/// Classifies a design error (see [`Outcome`]). LP and solver failures are recognized by
/// their types first, then by [`SOLVER_MARKERS`] in the message; the not-applicable reasons
/// are matched by enum variant only.
fn classify(err: &DesignError) -> Outcome {
    let out = classify_inner(err);
    // The corpus' list and the library's `DesignError::is_not_applicable` must agree.
    if matches!(out, Outcome::NotApplicable(_)) && !err.is_not_applicable() {
        return Outcome::Unexpected(format!("not applicable by the corpus only: {err}"));
    }
    out
}

fn classify_inner(err: &DesignError) -> Outcome {
    let msg = err.to_string();
    match err {
        DesignError::Terminal(TerminalError::Lp(_))
        | DesignError::Set {
            cause: SetError::Solver { .. },
            ..
        }
        | DesignError::Rpi(RpiError::NotInvariant { .. }) => {
            return Outcome::SolverFailure(msg);
        }
        _ => {}
    }
    if SOLVER_MARKERS.iter().any(|m| msg.contains(m)) {
        return Outcome::SolverFailure(msg);
    }
    match err {
        // Numerical failures of DARE, Lyapunov, Kalman gains (Q = I ≻ 0 throughout the
        // corpus, so a non-stabilizing Riccati solution is numerical too).
        DesignError::Linalg {
            cause:
                LinalgError::NotConverged { .. }
                | LinalgError::ResidualTooLarge { .. }
                | LinalgError::Singular { .. }
                | LinalgError::NotStabilizing { .. }
                | LinalgError::NotSchurStable { .. },
            ..
        } => Outcome::SolverFailure(msg),
        DesignError::TighteningEmpties { .. } => {
            Outcome::NotApplicable(format!("TighteningEmpties: {msg}"))
        }
        DesignError::Terminal(TerminalError::NoSteadyStateMargin { .. }) => {
            Outcome::NotApplicable(format!("NoSteadyStateMargin: {msg}"))
        }
        DesignError::Terminal(TerminalError::NotFinitelyDetermined(_)) => {
            Outcome::NotApplicable(format!("NotFinitelyDetermined: {msg}"))
        }
        DesignError::Terminal(TerminalError::Empty) => {
            Outcome::NotApplicable(format!("TerminalEmpty: {msg}"))
        }
        DesignError::Rpi(RpiError::OriginNotInterior { .. }) => {
            Outcome::NotApplicable(format!("RpiOriginNotInterior: {msg}"))
        }
        DesignError::Rpi(RpiError::NoRoom(_)) => {
            Outcome::NotApplicable(format!("RpiNoRoom: {msg}"))
        }
        DesignError::Rpi(RpiError::SCap { .. }) => {
            Outcome::NotApplicable(format!("RpiSCap: {msg}"))
        }
        // The recursive tubes of Section 4.5: not applicable when what they wrap is.
        DesignError::RecursionDoesNotFit { cause, .. } => match classify_inner(cause) {
            Outcome::NotApplicable(why) => {
                Outcome::NotApplicable(format!("RecursionDoesNotFit ({why})"))
            }
            other => other,
        },
        // The library's own list must not hold more than the corpus accepts.
        e if e.is_not_applicable() => Outcome::Unexpected(format!(
            "is_not_applicable() but not classified by the corpus: {msg}"
        )),
        _ => Outcome::Unexpected(msg),
    }
}

/// A scenario that does not parse is a corpus bug, unless the validation's LPs failed.
fn classify_scenario(err: &ScenarioError) -> Outcome {
    let msg = format!("scenario: {err}");
    if SOLVER_MARKERS.iter().any(|m| msg.contains(m)) {
        Outcome::SolverFailure(msg)
    } else {
        Outcome::Unexpected(msg)
    }
}

fn panic_message(p: &(dyn std::any::Any + Send)) -> String {
    if let Some(s) = p.downcast_ref::<&str>() {
        (*s).to_string()
    } else if let Some(s) = p.downcast_ref::<String>() {
        s.clone()
    } else {
        "(non-string panic payload)".to_string()
    }
}

/// Parses a case (panics and errors become outcomes).
fn parse(case: &Case) -> Result<Scenario, Outcome> {
    match catch_unwind(AssertUnwindSafe(|| {
        Scenario::from_toml_str(&case.toml, &case.name)
    })) {
        Ok(Ok(s)) => Ok(s),
        Ok(Err(e)) => Err(classify_scenario(&e)),
        Err(p) => Err(Outcome::SolverFailure(format!(
            "panic while parsing: {}",
            panic_message(p.as_ref())
        ))),
    }
}

/// Designs one controller, with its wall time.
fn design(
    scenario: &Scenario,
    kind: ControllerKind,
) -> (Result<TrackingDesign, Outcome>, Duration) {
    let t0 = Instant::now();
    let res = catch_unwind(AssertUnwindSafe(|| {
        TrackingDesign::new(&scenario.problem, kind)
    }));
    let dt = t0.elapsed();
    let res = match res {
        Ok(Ok(d)) => {
            if std::env::var_os("DSMPC_CORPUS_TIMINGS").is_some() {
                eprintln!("{} {}: {:?}", scenario.name, kind.name(), d.timings);
            }
            Ok(d)
        }
        Ok(Err(e)) => Err(classify(&e)),
        Err(p) => Err(Outcome::SolverFailure(format!(
            "panic: {}",
            panic_message(p.as_ref())
        ))),
    };
    (res, dt)
}

/// One row of the report.
struct Row {
    case: String,
    n: usize,
    m: usize,
    kind: ControllerKind,
    outcome: Outcome,
    ms: f64,
}

fn short(s: &str, len: usize) -> String {
    let one_line = s.replace('\n', " ");
    if one_line.chars().count() <= len {
        one_line
    } else {
        let cut: String = one_line.chars().take(len).collect();
        format!("{cut}…")
    }
}

fn filter_note(filter: &Option<String>) -> String {
    match filter {
        Some(f) => format!(" ({}={f})", corpus::FILTER_VAR),
        None => String::new(),
    }
}

#[test]
fn every_design_succeeds_or_is_not_applicable() {
    let (cases, filter) = corpus::selected_cases();
    assert!(
        !cases.is_empty(),
        "no corpus case matches{}",
        filter_note(&filter)
    );
    if filter.is_none() {
        assert!(
            cases.len() >= 60,
            "the corpus has only {} systems",
            cases.len()
        );
    }
    let total = cases.len() * ControllerKind::EVERY.len();
    eprintln!(
        "design corpus: {} systems x {} controllers = {total} designs{}",
        cases.len(),
        ControllerKind::EVERY.len(),
        filter_note(&filter)
    );
    let done = AtomicUsize::new(0);
    let t_all = Instant::now();
    let rows: Vec<Row> = cases
        .par_iter()
        .flat_map_iter(|case| {
            let parsed = parse(case);
            let done = &done;
            ControllerKind::EVERY.into_iter().map(move |kind| {
                let (outcome, dt) = match &parsed {
                    Ok(s) => {
                        let (r, dt) = design(s, kind);
                        (r.err().unwrap_or(Outcome::Ok), dt)
                    }
                    Err(o) => (o.clone(), Duration::ZERO),
                };
                let ms = dt.as_secs_f64() * 1e3;
                let k = done.fetch_add(1, Ordering::Relaxed) + 1;
                eprintln!(
                    "[{k:>3}/{total}] {:<28} {:<8} {:>10.1} ms  {} {}",
                    case.name,
                    kind.name(),
                    ms,
                    outcome.tag(),
                    short(outcome.detail(), 110)
                );
                Row {
                    case: case.name.clone(),
                    n: case.n,
                    m: case.m,
                    kind,
                    outcome,
                    ms,
                }
            })
        })
        .collect();
    let wall = t_all.elapsed();

    // The table, in corpus order.
    eprintln!();
    eprintln!(
        "{:<28} {:>3} {:>3} {:<8} {:<15} {:>10}  reason",
        "case", "n", "m", "ctrl", "outcome", "ms"
    );
    for r in &rows {
        eprintln!(
            "{:<28} {:>3} {:>3} {:<8} {:<15} {:>10.1}  {}",
            r.case,
            r.n,
            r.m,
            r.kind.name(),
            r.outcome.tag(),
            r.ms,
            short(r.outcome.detail(), 90)
        );
    }
    eprintln!();
    for kind in ControllerKind::EVERY {
        let of = |pred: &dyn Fn(&Outcome) -> bool| {
            rows.iter()
                .filter(|r| r.kind == kind && pred(&r.outcome))
                .count()
        };
        eprintln!(
            "{:<8} ok {:>3}  n/a {:>3}  solver failures {:>3}  unexpected {:>3}",
            kind.name(),
            of(&|o| *o == Outcome::Ok),
            of(&|o| matches!(o, Outcome::NotApplicable(_))),
            of(&|o| matches!(o, Outcome::SolverFailure(_))),
            of(&|o| matches!(o, Outcome::Unexpected(_))),
        );
    }
    let mut by_time: Vec<&Row> = rows.iter().collect();
    by_time.sort_by(|a, b| b.ms.total_cmp(&a.ms));
    eprintln!();
    eprintln!("slowest designs:");
    for r in by_time.iter().take(15) {
        eprintln!(
            "  {:>10.1} ms  {:<28} {:<8} {}",
            r.ms,
            r.case,
            r.kind.name(),
            r.outcome.tag()
        );
    }
    let design_ms: f64 = rows.iter().map(|r| r.ms).sum();
    eprintln!(
        "total design time {:.1} s, wall time {:.1} s",
        design_ms / 1e3,
        wall.as_secs_f64()
    );

    let describe = |r: &Row| {
        format!(
            "  {} / {}: {}: {}",
            r.case,
            r.kind.name(),
            r.outcome.tag(),
            r.outcome.detail().replace('\n', " ")
        )
    };
    let lp = dsmpc::sets::lp_statistics();
    eprintln!(
        "LPs: {} solved, {} pivots, {} fell back to Clarabel",
        lp.solved, lp.pivots, lp.fallbacks
    );
    let failures: Vec<String> = rows
        .iter()
        .filter(|r| r.outcome.is_failure())
        .map(describe)
        .collect();
    assert!(
        failures.is_empty(),
        "{} of {} designs failed with an LP/solver/numerical failure, a panic or an unexpected error{}:\n{}",
        failures.len(),
        rows.len(),
        filter_note(&filter),
        failures.join("\n")
    );
}

/// Clarabel's tolerances for the reference LP, tried in turn until one solve reports
/// `Solved`: tighter than its defaults first (1e-8 leaves optimal values accurate to only
/// about 1e-8 relative), the defaults last, which are still ten times finer than the 1e-7
/// agreement checked.
const REFERENCE_LP_TOLERANCES: [f64; 3] = [1e-10, 1e-9, 1e-8];

/// `max d'x s.t. A x <= b` by Clarabel directly (dense A to CSC, `A x + s = b`, s ≥ 0).
fn clarabel_support(a: &DMatrix<f64>, b: &DVector<f64>, d: &DVector<f64>) -> Result<f64, String> {
    let (rows, cols) = a.shape();
    let mut colptr = Vec::with_capacity(cols + 1);
    let mut rowval = Vec::new();
    let mut nzval = Vec::new();
    colptr.push(0);
    for j in 0..cols {
        for i in 0..rows {
            let v = a[(i, j)];
            if v != 0.0 {
                rowval.push(i);
                nzval.push(v);
            }
        }
        colptr.push(rowval.len());
    }
    let a_csc = CscMatrix::new(rows, cols, colptr, rowval, nzval);
    let p = CscMatrix::<f64>::zeros((cols, cols));
    let q: Vec<f64> = d.iter().map(|v| -v).collect();
    let cones: [SupportedConeT<f64>; 1] = [NonnegativeConeT(rows)];
    let b_vec: Vec<f64> = b.iter().copied().collect();
    let mut statuses = Vec::new();
    for tol in REFERENCE_LP_TOLERANCES {
        let settings = DefaultSettings::<f64> {
            verbose: false,
            tol_gap_abs: tol,
            tol_gap_rel: tol,
            tol_feas: tol,
            ..DefaultSettings::default()
        };
        let mut solver = DefaultSolver::new(&p, &q, &a_csc, &b_vec, &cones, settings)
            .map_err(|e| format!("Clarabel rejected the reference LP: {e}"))?;
        solver.solve();
        match solver.solution.status {
            SolverStatus::Solved => return Ok(-solver.solution.obj_val),
            other => statuses.push(format!("{other:?} at tolerance {tol:e}")),
        }
    }
    Err(format!(
        "the reference Clarabel LP did not solve: {}",
        statuses.join(", ")
    ))
}

/// Relative agreement required between the two support values.
const SUPPORT_REL_TOL: f64 = 1e-7;

/// Checks the terminal set of one design; returns the problems found.
fn check_terminal(scenario: &Scenario, d: &TrackingDesign) -> Vec<String> {
    let mut problems = Vec::new();
    let t = &d.terminal;
    let poly = match HPolytope::new(t.a.clone(), t.b.clone()) {
        Ok(p) => p,
        Err(e) => return vec![format!("terminal set is not a valid H-polytope: {e}")],
    };
    let b_scale = t.b.amax();
    // Relative to the support value, with a floor at 1e-2 of the set's largest offset (so a
    // row through the origin is compared to the set's size, not to zero).
    let floor = 1e-2 * b_scale;
    for i in 0..t.a.nrows() {
        let dir: DVector<f64> = t.a.row(i).transpose();
        let ours = poly.support(&dir);
        let reference = clarabel_support(&t.a, &t.b, &dir);
        match (ours, reference) {
            (Ok(s), Ok(r)) => {
                let scale = r.abs().max(floor).max(f64::MIN_POSITIVE);
                let rel = (s - r).abs() / scale;
                if rel.is_nan() || rel > SUPPORT_REL_TOL {
                    problems.push(format!(
                        "row {i}: HPolytope::support = {s:.12e}, Clarabel = {r:.12e} (relative difference {rel:.2e} > {SUPPORT_REL_TOL:e})"
                    ));
                }
                // A row's own support cannot exceed its offset.
                let slack = s - t.b[i];
                if slack > SUPPORT_REL_TOL * t.b[i].abs().max(floor) {
                    problems.push(format!(
                        "row {i}: support {s:.12e} exceeds the row's offset {:.12e}",
                        t.b[i]
                    ));
                }
            }
            (Err(e), _) => problems.push(format!("row {i}: HPolytope::support failed: {e}")),
            (_, Err(e)) => problems.push(format!("row {i}: {e}")),
        }
    }
    // (z, θ̃) = (0, 0) is the origin with the steady state at the origin; it is in the
    // terminal set whenever the tightened constraints of the terminal rows admit the origin.
    let c = &scenario.problem.constraints;
    let (nh, n_hat) = (d.horizon, t.n_hat);
    let mut backoffs: Vec<(&DVector<f64>, &DVector<f64>)> = (nh..nh + n_hat)
        .map(|i| (&d.state_backoff[i], &d.input_backoff[i]))
        .collect();
    backoffs.push((&d.state_bar, &d.input_bar));
    let origin_feasible = backoffs.iter().all(|(sx, su)| {
        (&c.f - *sx).iter().all(|v| *v >= 0.0) && (&c.g_rhs - *su).iter().all(|v| *v >= 0.0)
    });
    if origin_feasible {
        let origin = DVector::zeros(t.a.ncols());
        match poly.contains(&origin, 1e-9 * b_scale.max(1.0)) {
            Ok(true) => {}
            Ok(false) => problems.push(format!(
                "(z, θ̃) = (0, 0) is not in the terminal set (smallest offset {:.6e})",
                t.b.min()
            )),
            Err(e) => problems.push(format!("containment check failed: {e}")),
        }
    }
    problems
}

/// Successful designs whose terminal sets are re-checked.
const RECHECK_DESIGNS: usize = 10;
/// Designs tried at most to find them.
const RECHECK_ATTEMPTS: usize = 40;
/// The sample is drawn from the systems with at most this many states (the larger ones are
/// designed by the corpus test already and would only repeat its cost here).
const RECHECK_MAX_STATES: usize = 8;

fn gcd(a: usize, b: usize) -> usize {
    if b == 0 {
        a
    } else {
        gcd(b, a % b)
    }
}

#[test]
fn terminal_sets_match_a_direct_clarabel_lp() {
    let (cases, filter) = corpus::selected_cases();
    let cases: Vec<Case> = cases
        .into_iter()
        .filter(|c| c.n <= RECHECK_MAX_STATES)
        .collect();
    assert!(
        !cases.is_empty(),
        "no corpus case with n <= {RECHECK_MAX_STATES} matches{}",
        filter_note(&filter)
    );
    // A deterministic sample spread over the corpus: case 0, s, 2s, … (mod len) with s coprime
    // to the length, the controller kinds taken in turn.
    let len = cases.len();
    let stride = (11..)
        .find(|s| gcd(*s, len) == 1)
        .expect("a coprime stride");
    let mut checked = Vec::new();
    let mut problems = Vec::new();
    let mut attempts = 0;
    for j in 0..len.min(RECHECK_ATTEMPTS) {
        if checked.len() >= RECHECK_DESIGNS {
            break;
        }
        attempts += 1;
        let case = &cases[(j * stride) % len];
        let kind = ControllerKind::EVERY[j % ControllerKind::EVERY.len()];
        let Ok(scenario) = parse(case) else {
            eprintln!("recheck: {} does not parse; skipped", case.name);
            continue;
        };
        let (res, dt) = design(&scenario, kind);
        let Ok(d) = res else {
            eprintln!(
                "recheck: {} / {} not designed ({}); skipped",
                case.name,
                kind.name(),
                res.err().map(|o| o.tag()).unwrap_or("")
            );
            continue;
        };
        let t0 = Instant::now();
        let found = check_terminal(&scenario, &d);
        eprintln!(
            "recheck: {} / {}: {} terminal rows, design {:.1} ms, check {:.1} ms, {} problems",
            case.name,
            kind.name(),
            d.terminal.a.nrows(),
            dt.as_secs_f64() * 1e3,
            t0.elapsed().as_secs_f64() * 1e3,
            found.len()
        );
        for p in found {
            problems.push(format!("  {} / {}: {p}", case.name, kind.name()));
        }
        checked.push(format!("{} / {}", case.name, kind.name()));
    }
    assert!(
        problems.is_empty(),
        "terminal-set re-check failed for {} rows:\n{}",
        problems.len(),
        problems.join("\n")
    );
    if filter.is_none() {
        assert!(
            checked.len() >= RECHECK_DESIGNS,
            "only {} of {attempts} sampled designs succeeded ({}); the re-check needs {RECHECK_DESIGNS}",
            checked.len(),
            checked.join(", ")
        );
    } else {
        eprintln!(
            "recheck{}: {} designs checked",
            filter_note(&filter),
            checked.len()
        );
    }
}
