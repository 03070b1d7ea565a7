//! `dsmpc verify`: runs the Monte Carlo study and checks each controller's promise — the
//! [`Guarantee`]s its family declared ([`TrackingDesign::guarantees`]), which for the built-in
//! controllers are:
//!
//! - Robust tube MPC: no state constraint is violated at any step k ≥ 1. When W comes from data
//!   with a bound ε_W on P[w ∉ W] (`uncertainty.stochastic.outside_probability`), this promise
//!   and recursive feasibility, which need every w in W, are stated with probability at least
//!   1 − T·ε_W per run of T steps ([`Promise::probability`]).
//! - Chance-constrained controllers (DS-RMPC, stochastic MPC): at each step k ≥ 1 and for each
//!   state constraint, the number of violating realizations is consistent with a probability of
//!   at most ε: the exact binomial tail P[Bin(runs, ε) ≥ count] must not fall below
//!   δ/(T·r) (Bonferroni over the T steps and r constraints, family-wise level δ = 1%).
//! - Every controller: no hard input violation, no unhandled failure (the study would error).
//!   Infeasible OCPs handled by the fallback policy are reported, not counted as broken.

use std::fmt::Write as _;

use serde::Serialize;

use crate::controller::{ControllerKind, Coverage, Guarantee, RegionEnforcement, TrackingDesign};
use crate::display::Num;
use crate::error::Error;
use crate::scenario::Scenario;
use crate::sim::{CancelFlag, ControllerStatistics};
use crate::tightening::scenario_count::ln_binomial_cdf;

/// Family-wise level of the chance-constraint check.
pub const VERIFY_DELTA: f64 = 0.01;

/// One checked promise.
#[derive(Debug, Clone, Serialize)]
pub struct Promise {
    /// Controller.
    pub controller: String,
    /// What is promised.
    pub promise: String,
    /// Whether it held (true for a promise the controller does not make here).
    pub holds: bool,
    /// A premise of the promise did not hold during the study (see [`Promise::conditions`]):
    /// the promise is then conditional, reported but not broken.
    pub conditional: bool,
    /// The premises that did not hold, in words (short, for the label): "d left D" (the true
    /// mismatch left D), "N infeasible OCPs" (a promise made at feasible steps only), …
    pub conditions: Vec<String>,
    /// Whether the controller makes this promise for this scenario at all. Stochastic MPC
    /// ignores D, so with D ≠ {0} its chance constraints are not a promise: the row reports
    /// the evidence but cannot be broken.
    pub applies: bool,
    /// The evidence.
    pub detail: String,
    /// For a promise that needs every w in W, when W comes from data with a bound ε_W on
    /// P[w ∉ W] (`uncertainty.stochastic.outside_probability`): the probability per run with
    /// which the premise holds over the T steps, max(0, 1 − T·ε_W), so the promise holds with
    /// at least this probability. `None`: made for every w, W being sure.
    pub probability: Option<f64>,
}

/// The report.
#[derive(Debug, Clone, Serialize)]
pub struct VerifyReport {
    /// Realizations.
    pub runs: usize,
    /// T: the steps of each realization.
    pub steps: usize,
    /// ε_W, the bound on P[w ∉ W] of `uncertainty.stochastic.outside_probability` (W from
    /// data), if the scenario states one.
    pub w_outside_probability: Option<f64>,
    /// The checks.
    pub promises: Vec<Promise>,
    /// Controllers not run, and why.
    pub skipped: Vec<(String, String)>,
}

impl VerifyReport {
    /// Whether every promise made held.
    pub fn all_hold(&self) -> bool {
        self.promises
            .iter()
            .all(|p| p.holds || !p.applies || p.conditional)
    }

    /// As text.
    pub fn text(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(s, "verify: {} realizations", self.runs);
        for p in &self.promises {
            let qualified = match (p.probability, self.w_outside_probability) {
                (Some(prob), Some(eps)) => format!(
                    "{} with probability >= 1 - T*eps_W = 1 - {} x {:.3e} = {:.4} per run (W from data: P[w outside W] <= eps_W)",
                    p.promise, self.steps, eps, prob
                ),
                _ => p.promise.clone(),
            };
            let _ = writeln!(
                s,
                "  [{}] {:<8} {}: {}",
                match (p.applies, p.holds, p.conditional) {
                    (false, _, _) => "no promise (ignores D)".to_string(),
                    (true, true, false) => "ok".to_string(),
                    (true, true, true) =>
                        format!("holds; conditional: {}", p.conditions.join(", ")),
                    (true, false, true) => format!("conditional: {}", p.conditions.join(", ")),
                    (true, false, false) => "BROKEN".to_string(),
                },
                p.controller,
                qualified,
                p.detail
            );
        }
        for (c, r) in &self.skipped {
            let first = r.lines().next().unwrap_or("");
            let _ = writeln!(s, "  [skipped] {c}: {first}");
        }
        let _ = writeln!(
            s,
            "{}",
            if self.all_hold() && self.promises.iter().any(|p| !p.holds && p.conditional) {
                "no promise broken; some do not hold, and a premise of theirs failed (shown after 'conditional:')"
            } else if self.all_hold() && self.promises.iter().any(|p| p.conditional) {
                "every promise made holds; some rest on a premise that failed in this study (shown after 'conditional:')"
            } else if self.all_hold() {
                "every promise made holds"
            } else {
                "some promise is broken"
            }
        );
        s
    }
}

/// What a study saw of the premises every promise rests on: d ∈ D, w ∈ W and (x, u) in the
/// region D was derived over. `note` is the evidence for the detail, `list` the failed
/// premises in words for [`Promise::conditions`].
struct Premises {
    d_left: bool,
    w_left: bool,
    region_left: bool,
    note: String,
}

impl Premises {
    fn of(st: &ControllerStatistics) -> Self {
        let d_left = st.d_outside_rate.iter().any(|&r| r > 0.0);
        let mut note = if d_left {
            format!(
                "; the true mismatch left D (in up to {:.1} % of the realizations per step, largest excursion {})",
                100.0 * st.d_outside_rate.iter().copied().fold(0.0, f64::max),
                Num(st.d_max_excursion)
            )
        } else {
            String::new()
        };
        let w_left = st.w_outside_rate.iter().any(|&r| r > 0.0);
        if w_left {
            note.push_str(&format!(
                "; the plant's noise left W (in up to {:.1} % of the realizations per step, largest excursion {})",
                100.0 * st.w_outside_rate.iter().copied().fold(0.0, f64::max),
                Num(st.w_max_excursion)
            ));
        }
        // D holds only over its operating region: leaving it drops the premise of D even where
        // d_k happened to stay inside (which the check of d above would not see as a failure).
        let region_left = st.region_outside_rate.iter().any(|&r| r > 0.0);
        if region_left {
            note.push_str(&format!(
                "; (x_k, u_k) left the operating region D was derived over (in up to {:.1} % of the realizations per step, largest excursion {})",
                100.0 * st.region_outside_rate.iter().copied().fold(0.0, f64::max),
                Num(st.region_max_excursion)
            ));
        }
        Self {
            d_left,
            w_left,
            region_left,
            note,
        }
    }

    /// The failed premises, then `extra`.
    fn list(&self, extra: &[Option<String>]) -> Vec<String> {
        let mut c = Vec::new();
        if self.d_left {
            c.push("d left D".to_string());
        }
        if self.region_left {
            c.push("x left D's region".to_string());
        }
        if self.w_left {
            c.push("w left W".to_string());
        }
        c.extend(extra.iter().flatten().cloned());
        c
    }
}

/// The promises of one controller checked against its study statistics: no hard input
/// violation (every controller), the operating region when the design enforces it
/// ([`RegionEnforcement`]), and each [`Guarantee`] its family declared
/// ([`TrackingDesign::guarantees`]) — for a built-in controller and a user's family alike.
/// `st` must come from a Monte Carlo study of `design` on `scenario` with
/// `scenario.simulation.runs` realizations of `scenario.simulation.steps` steps.
pub fn promises_of(
    scenario: &Scenario,
    design: &TrackingDesign,
    name: &str,
    st: &ControllerStatistics,
) -> Vec<Promise> {
    let check = Check {
        scenario,
        name,
        st,
        premises: Premises::of(st),
        d_is_zero: scenario
            .problem
            .d_set
            .bounding_box()
            .map(|b| b.lower().amax() == 0.0 && b.upper().amax() == 0.0)
            .unwrap_or(false),
    };
    let mut promises = vec![Promise {
        controller: name.to_string(),
        promise: "no hard input violation".into(),
        holds: st.input_violations == 0,
        applies: true,
        conditional: false,
        conditions: Vec::new(),
        detail: format!(
            "{} violating steps; {} infeasible OCPs handled by the fallback policy",
            st.input_violations, st.infeasible_steps
        ),
        probability: None,
    }];
    if let Some((holds, conditions, detail)) = region_promise(design, st, &check.premises) {
        promises.push(check.w_sure(check.promise(
            "x_k stays in the operating region D was derived over, at every k >= 1",
            holds,
            true,
            conditions,
            detail,
        )));
    }
    let guarantees = design.guarantees();
    if guarantees.contains(&Guarantee::RobustStateConstraints) {
        promises.push(check.robust());
    }
    let recursive = guarantees.iter().find_map(|g| match g {
        Guarantee::RecursiveFeasibility { covers } => Some(*covers),
        _ => None,
    });
    if let Some(covers) = recursive {
        promises.push(check.recursive(covers));
    }
    let chance = guarantees.iter().find_map(|g| match g {
        Guarantee::ChanceConstraints { covers } => Some(*covers),
        _ => None,
    });
    if let Some(covers) = chance {
        promises.push(check.chance(covers, recursive.is_some()));
    }
    promises
}

/// The check of one controller's promises against its study statistics.
struct Check<'a> {
    scenario: &'a Scenario,
    name: &'a str,
    st: &'a ControllerStatistics,
    premises: Premises,
    /// D = {0}: the promises for w alone ([`Coverage::NoiseOnly`]) are made.
    d_is_zero: bool,
}

impl Check<'_> {
    /// A promise of this controller; one that is not made (`applies` false) holds.
    fn promise(
        &self,
        text: &str,
        holds: bool,
        applies: bool,
        conditions: Vec<String>,
        detail: String,
    ) -> Promise {
        Promise {
            controller: self.name.to_string(),
            promise: text.into(),
            holds: holds || !applies,
            applies,
            conditional: !conditions.is_empty(),
            conditions,
            detail,
            probability: None,
        }
    }

    /// A promise for every w ∈ W, qualified when W holds only in probability.
    fn w_sure(&self, mut p: Promise) -> Promise {
        let w = &self.scenario.problem.w;
        p.probability = w
            .outside_probability()
            .map(|_| w.inside_probability(self.scenario.simulation.steps));
        p
    }

    /// [`Guarantee::RobustStateConstraints`]: no state row violated at any k ≥ 1.
    fn robust(&self) -> Promise {
        let worst = self
            .st
            .violation_rate
            .iter()
            .flat_map(|r| r.iter().skip(1))
            .copied()
            .fold(0.0, f64::max);
        self.w_sure(self.promise(
            "no state constraint violated at any k >= 1",
            worst == 0.0,
            true,
            self.premises.list(&[]),
            format!(
                "largest per-step violation rate {:.4}{}",
                worst, self.premises.note
            ),
        ))
    }

    /// [`Guarantee::RecursiveFeasibility`]: no infeasible OCP.
    fn recursive(&self, covers: Coverage) -> Promise {
        let runs = self.scenario.simulation.runs;
        let infeasible = self.st.infeasible_steps;
        // Stochastic MPC's certificate covers z_1 + W only: with a mismatch the successor
        // state can leave it, and the promise is not made.
        let applies = covers.applies(self.d_is_zero);
        self.w_sure(self.promise(
            "recursive feasibility: the OCP, feasible at x0, stays feasible (Section 4.5)",
            infeasible == 0,
            applies,
            self.premises.list(&[]),
            if applies {
                format!(
                    "{infeasible} infeasible OCPs in {runs} realizations{}",
                    self.premises.note
                )
            } else {
                format!(
                    "{infeasible} infeasible OCPs in {runs} realizations; its certificate covers w only, and D is not {{0}}"
                )
            },
        ))
    }

    /// [`Guarantee::ChanceConstraints`] (11), at every step when the controller is also
    /// recursively feasible (`recursive`), else at the feasible steps.
    fn chance(&self, covers: Coverage, recursive: bool) -> Promise {
        let (sc, st) = (self.scenario, self.st);
        let (runs, steps) = (sc.simulation.runs, sc.simulation.steps);
        let c = &sc.problem.constraints;
        let (holds, detail) = chance_evidence(st, c, runs, steps);
        // Stochastic MPC designs for w alone: with a mismatch D ≠ {0} its tubes do not
        // cover d, and it promises nothing about the closed loop with d.
        let applies = covers.applies(self.d_is_zero);
        // Without a recursion guarantee, (11) bounds the violation probability of the
        // plan the OCP found: at a step where it was infeasible the fallback acts and
        // nothing is promised. The per-step ε is then a promise at feasible steps only.
        let infeasible = (!recursive && st.infeasible_steps > 0)
            .then(|| format!("{} infeasible OCPs", st.infeasible_steps));
        let (tube_failed, tube_note) = tightening_check(st, &c.eps_x, sc.plant.noise.is_some());
        let infeasible_note = if infeasible.is_some() {
            format!(
                "; the OCP was infeasible at {} of {} steps, where the fallback acted: epsilon is promised at feasible steps only",
                st.infeasible_steps,
                runs * steps
            )
        } else {
            String::new()
        };
        self.promise(
            "chance constraints P[h'x_k <= f] >= 1 - epsilon at every k >= 1",
            holds,
            applies,
            if applies {
                self.premises.list(&[infeasible, tube_failed])
            } else {
                Vec::new()
            },
            if applies {
                format!("{detail}{infeasible_note}{tube_note}{}", self.premises.note)
            } else {
                format!("{detail}; its tubes cover w only, and D is not {{0}}")
            },
        )
    }
}

/// The region's rows are hard rows tightened for D ⊕ W: x_k stays in the region (recursively
/// feasible designs) or does after every feasible step (plain DS-RMPC). Whether it held, the
/// failed premises and the evidence; `None` when the design does not enforce the region.
fn region_promise(
    design: &TrackingDesign,
    st: &ControllerStatistics,
    premises: &Premises,
) -> Option<(bool, Vec<String>, String)> {
    let region_enforcement = design.region_enforcement();
    if !matches!(
        region_enforcement,
        RegionEnforcement::Enforced | RegionEnforcement::EnforcedAtFeasibleSteps
    ) {
        return None;
    }
    let worst = st.region_outside_rate.iter().copied().fold(0.0, f64::max);
    let infeasible = (region_enforcement == RegionEnforcement::EnforcedAtFeasibleSteps
        && st.infeasible_steps > 0)
        .then(|| format!("{} infeasible OCPs", st.infeasible_steps));
    let mut c = Vec::new();
    if premises.d_left {
        c.push("d left D".to_string());
    }
    if premises.w_left {
        c.push("w left W".to_string());
    }
    c.extend(infeasible);
    Some((
        worst == 0.0,
        c,
        format!(
            "{}: largest per-step rate outside {:.4}, largest excursion {}",
            region_enforcement.name(),
            worst,
            Num(st.region_max_excursion)
        ),
    ))
}

/// The chance-constraint test (11): the least likely violation count over the rows with
/// ε_j > 0 and the steps k ≥ 1, against the Bonferroni threshold δ/(T·r). Whether it passed
/// and the evidence.
fn chance_evidence(
    st: &ControllerStatistics,
    c: &crate::design::Constraints,
    runs: usize,
    steps: usize,
) -> (bool, String) {
    let chance_rows = c.eps_x.iter().filter(|&&e| e > 0.0).count();
    let threshold = VERIFY_DELTA / (steps.max(1) * chance_rows.max(1)) as f64;
    let mut worst: Option<(usize, usize, usize, f64)> = None;
    for (j, rates) in st.violation_rate.iter().enumerate() {
        let eps = c.eps_x[j];
        if eps == 0.0 {
            continue;
        }
        for (k, r) in rates.iter().enumerate().skip(1) {
            let count = (r * runs as f64).round() as usize;
            let tail = binomial_upper_tail(count, runs, eps);
            if worst.map(|w| tail < w.3).unwrap_or(true) {
                worst = Some((j, k, count, tail));
            }
        }
    }
    match worst {
        Some((j, k, count, tail)) => (
            tail >= threshold,
            format!(
                "least likely: {} at k = {k}, {count}/{runs} violations (rate {:.3}, epsilon {}), P[Bin >= count] = {:.2e} vs threshold {:.2e}",
                c.state_row_name(j),
                count as f64 / runs as f64,
                Num(c.eps_x[j]),
                tail,
                threshold
            ),
        ),
        None => (true, "no steps".into()),
    }
}

/// `P[Bin(n, eps) ≥ c]`.
pub fn binomial_upper_tail(c: usize, n: usize, eps: f64) -> f64 {
    if c == 0 {
        return 1.0;
    }
    (1.0 - ln_binomial_cdf(c - 1, n, eps).exp()).max(0.0)
}

/// The fewest realizations with which the chance-constraint check can fail at all: with fewer,
/// even every realization violating at every step has P[Bin(runs, ε) ≥ runs] = ε^runs at or
/// above the threshold δ/(T·r), so the check would pass whatever the controller does.
pub fn minimum_runs(eps: &[f64], steps: usize) -> usize {
    let threshold = VERIFY_DELTA / (steps.max(1) * eps.len().max(1)) as f64;
    let worst = eps.iter().copied().fold(0.0f64, f64::max);
    if !(worst > 0.0 && worst < 1.0) {
        return 1;
    }
    // Smallest n with n ln ε < ln threshold.
    (threshold.ln() / worst.ln()).floor() as usize + 1
}

/// Runs the study of `controllers` (none: the scenario's own list) and checks the promises.
///
/// # Errors
/// A study too small to test ε ([`minimum_runs`]) when a chance-constrained controller
/// (DS-RMPC, stochastic MPC) is among those checked, as `simulation.runs`.
pub fn verify(scenario: &Scenario, controllers: &[ControllerKind]) -> Result<VerifyReport, Error> {
    verify_cancellable(scenario, controllers, None)
}

/// [`verify`], stopped by `cancel` (Ctrl-C in the command line): the running realizations
/// finish and the result is [`Error::Interrupted`], since a verdict on part of the
/// realizations would test the chance constraints at a level other than the one reported.
pub fn verify_cancellable(
    scenario: &Scenario,
    controllers: &[ControllerKind],
    cancel: Option<CancelFlag>,
) -> Result<VerifyReport, Error> {
    let kinds = if controllers.is_empty() {
        &scenario.controllers[..]
    } else {
        controllers
    };
    let chance = kinds
        .iter()
        .any(|k| k.is_dsrmpc() || *k == ControllerKind::Smpc);
    // The hard rows (ε = 0, the operating region's) are tested as a sure promise, not here.
    let chance_eps: Vec<f64> = scenario
        .problem
        .constraints
        .eps_x
        .iter()
        .copied()
        .filter(|&e| e > 0.0)
        .collect();
    let need = minimum_runs(&chance_eps, scenario.simulation.steps);
    if chance && scenario.simulation.runs < need {
        return Err(crate::scenario::ScenarioError::Invalid {
            key: "simulation.runs (or --runs)".into(),
            reason: format!(
                "{} realizations cannot test the chance constraints: even a violation at every step \
                    of every realization would be consistent with epsilon = {} at the level \
                    {VERIFY_DELTA} over {} steps and {} rows; use at least {need}",
                scenario.simulation.runs,
                chance_eps.iter().copied().fold(0.0f64, f64::max),
                scenario.simulation.steps,
                chance_eps.len(),
            ),
        }
        .into());
    }
    let mut builder = crate::study::Study::builder(scenario)
        .keep(0)
        // A promise of a controller asked for by name cannot be verified by leaving it out.
        .allow_skip(false);
    if let Some(flag) = cancel {
        builder = builder.cancel(flag);
    }
    if !controllers.is_empty() {
        builder = builder.controllers(controllers);
    }
    let study = builder.run()?;
    let mut promises = Vec::new();
    for (design, (name, st)) in study.designs.iter().zip(study.statistics.iter()) {
        promises.extend(promises_of(scenario, design, name, st));
    }
    let runs = scenario.simulation.runs;
    let steps = scenario.simulation.steps;
    let w_outside = scenario.problem.w.outside_probability();
    Ok(VerifyReport {
        runs,
        steps,
        w_outside_probability: w_outside,
        promises,
        skipped: study
            .skipped
            .iter()
            .map(|s| (s.kind.name().to_string(), s.reason.clone()))
            .collect(),
    })
}

/// The check of the distributional premise of (11) from the study's tightening monitor: the
/// least likely exceedance rate of η_i^w (row j, step i) under the premise, tested like the
/// violation rates (binomial tail against [`VERIFY_DELTA`] over the N·r tests; the windows are
/// disjoint, hence independent draws). Returns the condition when the premise failed and a note
/// for the detail (also when it held, if the plant draws its own noise).
fn tightening_check(
    st: &crate::sim::ControllerStatistics,
    eps: &[f64],
    own_noise: bool,
) -> (Option<String>, String) {
    let windows = st.tightening_windows;
    if windows == 0 || st.tightening_exceedance.is_empty() {
        return (None, String::new());
    }
    let tests = st
        .tightening_exceedance
        .iter()
        .map(Vec::len)
        .sum::<usize>()
        .max(1);
    let threshold = VERIFY_DELTA / tests as f64;
    let mut worst: Option<(usize, usize, usize, f64)> = None;
    for (j, rates) in st.tightening_exceedance.iter().enumerate() {
        // A hard row's η^w is the worst case over W: w ∈ W is checked by w_outside_rate.
        let Some(&e) = eps.get(j).filter(|&&e| e > 0.0) else {
            continue;
        };
        for (i, r) in rates.iter().enumerate() {
            let count = (r * windows as f64).round() as usize;
            let tail = binomial_upper_tail(count, windows, e);
            if worst.is_none_or(|w| tail < w.3) {
                worst = Some((j, i + 1, count, tail));
            }
        }
    }
    let Some((j, i, count, tail)) = worst else {
        return (None, String::new());
    };
    let failed = tail < threshold;
    let what = format!(
        "the w-part of the {i}-step error exceeded eta_w on constraints.state[{j}] in {count}/{windows} windows (rate {:.3}, epsilon {}, P[Bin >= count] = {:.2e} vs {:.2e})",
        count as f64 / windows as f64,
        Num(eps[j]),
        tail,
        threshold
    );
    if failed {
        (
            Some("w is not distributed as assumed (eta_w exceeded)".into()),
            format!("; {what}: the back-offs do not hold for the plant's noise"),
        )
    } else if own_noise {
        (
            None,
            format!("; the plant draws its own noise ([plant.noise]); its least likely tube test: {what}"),
        )
    } else {
        (None, String::new())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn promise(holds: bool, applies: bool, conditional: bool) -> Promise {
        Promise {
            controller: "dsrmpc".into(),
            promise: "p".into(),
            holds,
            conditional,
            conditions: if conditional {
                vec!["d left D".into()]
            } else {
                Vec::new()
            },
            applies,
            detail: String::new(),
            probability: None,
        }
    }

    /// Only a promise that is made, fails, and whose assumption d ∈ D held is broken.
    #[test]
    fn broken_conditional_and_absent_promises() {
        let report = |p: Vec<Promise>| VerifyReport {
            runs: 10,
            steps: 40,
            w_outside_probability: None,
            promises: p,
            skipped: Vec::new(),
        };
        assert!(!report(vec![promise(false, true, false)]).all_hold());
        assert!(report(vec![promise(false, true, false)])
            .text()
            .contains("[BROKEN]"));
        let conditional = report(vec![promise(false, true, true)]);
        assert!(conditional.all_hold());
        assert!(conditional.text().contains("[conditional: d left D]"));
        assert!(conditional.text().contains("no promise broken"));
        let absent = report(vec![promise(true, false, false)]);
        assert!(absent.all_hold() && absent.text().contains("[no promise (ignores D)]"));
        assert!(report(vec![promise(true, true, true)])
            .text()
            .contains("every promise made holds"));
    }

    #[test]
    fn minimum_runs_is_where_a_full_violation_becomes_detectable() {
        // ε = 0.2, T = 40, r = 2: threshold 1.25e-4, 0.2^5 = 3.2e-4 ≥ it, 0.2^6 = 6.4e-5 < it.
        assert_eq!(minimum_runs(&[0.2, 0.2], 40), 6);
        let t = VERIFY_DELTA / 80.0;
        assert!(binomial_upper_tail(5, 5, 0.2) >= t);
        assert!(binomial_upper_tail(6, 6, 0.2) < t);
    }

    #[test]
    fn upper_tail_matches_direct_sum() {
        // P[Bin(10, 0.3) >= 3] = 1 − 0.3827827864.
        assert!((binomial_upper_tail(3, 10, 0.3) - (1.0 - 0.382_782_786_4)).abs() < 1e-9);
        assert_eq!(binomial_upper_tail(0, 10, 0.3), 1.0);
    }
}
