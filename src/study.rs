//! A Monte Carlo study of one or more controllers on a scenario: the library entry point
//! behind `dsmpc run`.

use std::fmt::Write as _;
use std::sync::Arc;

use nalgebra::DVector;

use crate::controller::{robust_tube, Controller, ControllerKind, TrackingDesign, TrackingMpc};
use crate::design::DesignError;
use crate::display::{Num, Nums};
use crate::error::Error;
use crate::plant::schedule_value;
use crate::qp::{ClarabelQp, QpBackend, QpSolver, QpStatus};
use crate::scenario::{Scenario, ScenarioError};
use crate::sim::{
    check_shard, monte_carlo, CancelFlag, ControllerFactory, ControllerStatistics, MismatchMonitor,
    MonteCarloOptions, MonteCarloResult, NoiseMonitor, RegionMonitor, StatsContext,
    TighteningMonitor,
};
use crate::terminal::TerminalError;

/// Steps averaged at the end of the horizon for the reported mean output offset.
pub const OFFSET_TAIL_STEPS: usize = 10;

/// Parses controller names (`dsrmpc`, `rtmpc`, `smpc`, `nominal`); empty means all.
#[deprecated(
    since = "0.2.0",
    note = "parse each name with `str::parse::<ControllerKind>()` (`FromStr`), in the front end's words"
)]
pub fn parse_controllers(names: &[String]) -> Result<Vec<ControllerKind>, Error> {
    if names.is_empty() {
        return Ok(ControllerKind::ALL.to_vec());
    }
    let kinds = names
        .iter()
        .map(|n| {
            ControllerKind::from_name(n).ok_or_else(|| {
                Error::from(ScenarioError::Invalid {
                    key: "--controller".into(),
                    reason: format!(
                        "unknown controller \"{n}\"; available: {}",
                        ControllerKind::names()
                    ),
                })
            })
        })
        .collect::<Result<Vec<_>, _>>()?;
    // A controller twice would print its row twice and key summary.json once,
    // as `simulation.controllers` refuses too.
    for (i, k) in kinds.iter().enumerate() {
        if kinds[..i].contains(k) {
            return Err(ScenarioError::Invalid {
                key: "--controller".into(),
                reason: format!(
                    "\"{}\" is given more than once; name each controller once",
                    k.name()
                ),
            }
            .into());
        }
    }
    Ok(kinds)
}

/// The controllers a study of `scenario` runs: those named (`--controller`), else the
/// scenario's own list (`[simulation] controllers`, default the four of Fig. 1).
#[deprecated(
    since = "0.2.0",
    note = "parse the names with `FromStr`; `Study::builder` takes the kinds, without them the scenario's"
)]
#[allow(deprecated)]
pub fn controllers_for(
    scenario: &Scenario,
    names: &[String],
) -> Result<Vec<ControllerKind>, Error> {
    if names.is_empty() {
        Ok(scenario.controllers.clone())
    } else {
        parse_controllers(names)
    }
}

/// A factory of fresh controller instances for a design, with the given QP backend.
pub fn factory(design: &Arc<TrackingDesign>, backend: QpBackend) -> ControllerFactory {
    let d = design.clone();
    ControllerFactory {
        name: design.name.clone(),
        make: Arc::new(move || {
            Ok(
                Box::new(TrackingMpc::builder(d.clone()).backend(backend).build()?)
                    as Box<dyn Controller>,
            )
        }),
        tightening: design.tubes.as_ref().map(|t| {
            Arc::new(TighteningMonitor::new(
                &design.feedback.phi,
                &design.problem().constraints.h,
                t,
                design.horizon,
            ))
        }),
    }
}

/// Whether the OCP of `design` is feasible at the scenario's x_0 and first setpoint: by the
/// active-set solver (its dual method certifies infeasibility), and by Clarabel only when that
/// one gives up. Clarabel on the dense condensed QP took 17 s of a 20 s design at N = 1000.
pub fn initially_feasible(design: &TrackingDesign, scenario: &Scenario) -> Result<bool, Error> {
    let setup = |e: crate::qp::QpError| Error::from(DesignError::Qp(e));
    let p_out = scenario.problem.model.n_outputs();
    let mut s = DVector::zeros(p_out);
    scenario.simulation.setpoint_into(0, &mut s);
    let mut theta = DVector::zeros(design.target().dim());
    design.target().theta_into(&s, &mut theta);
    let n = scenario.problem.model.n_states();
    let mut p = DVector::zeros(n + theta.len());
    p.rows_mut(0, n).copy_from(&scenario.simulation.x0);
    p.rows_mut(n, theta.len()).copy_from(&theta);
    let mut q = DVector::zeros(design.qp.n_variables());
    let mut b = DVector::zeros(design.qp.n_constraints());
    design.qp.online_data(&p, &mut q, &mut b);
    let mut y = DVector::zeros(design.qp.n_variables());
    let mut fast = crate::qp::ActiveSetQp::new(
        &design.qp.hessian,
        &design.qp.a,
        crate::qp::ActiveSetSettings::default(),
    )
    .map_err(setup)?;
    match fast.solve(&q, &b, &mut y) {
        QpStatus::Solved => Ok(true),
        QpStatus::Infeasible => Ok(false),
        QpStatus::Failed => {
            let mut qp = ClarabelQp::new(&design.qp.hessian, &design.qp.a).map_err(setup)?;
            Ok(qp.solve(&q, &b, &mut y) == QpStatus::Solved)
        }
    }
}

/// E and its robust tightening for the problem's tube gain, kept with a robust tube MPC that
/// was not run: they are why it could not be (reports show them; computed once, here).
#[derive(Debug, Clone)]
pub struct TubeEvidence {
    /// The RPI set E.
    pub rpi: crate::tightening::RpiSet,
    /// The support of E along each state row.
    pub state: DVector<f64>,
    /// The support of KE along each input row.
    pub input: DVector<f64>,
}

/// E and its tightening ([`robust_tube`]); `None` when E itself cannot be computed (the
/// design's error then says why).
pub fn tube_evidence(scenario: &Scenario) -> Option<TubeEvidence> {
    let (rpi, state, input) = robust_tube(&scenario.problem).ok()?;
    Some(TubeEvidence { rpi, state, input })
}

/// A plain account of the robust tube's extent against each constraint (for when robust
/// tube MPC cannot be used).
pub fn tube_extent_report(scenario: &Scenario, tube: &TubeEvidence) -> String {
    let pr = &scenario.problem;
    let mut out = String::new();
    let (e, sx, su) = (&tube.rpi, &tube.state, &tube.input);
    let c = &pr.constraints;
    let _ = writeln!(
        out,
        "  E (s = {}, alpha = {:.2e}) has bounding box lower = {:.4}, upper = {:.4}",
        e.s,
        e.alpha,
        Nums(e.bounding_box.lower().as_slice()),
        Nums(e.bounding_box.upper().as_slice())
    );
    for j in 0..c.h.nrows() {
        let _ =
            writeln!(
            out,
            "  {}: f = {:.4}, support of E along h = {:.4}, left for the nominal state: {:.4}{}",
            c.state_row_name(j),
            Num(c.f[j]),
            Num(sx[j]),
            Num(c.f[j] - sx[j]),
            if c.f[j] - sx[j] <= 0.0 { "  <- no room" } else { "" }
        );
    }
    for j in 0..c.g.nrows() {
        let _ = writeln!(
            out,
            "  constraints.input row {j}: g = {:.4}, support of KE = {:.4}, left for the nominal input: {:.4}{}",
            Num(c.g_rhs[j]),
            Num(su[j]),
            Num(c.g_rhs[j] - su[j]),
            if c.g_rhs[j] - su[j] <= 0.0 { "  <- no room" } else { "" }
        );
    }
    out
}

/// A controller that was not run, and why.
#[derive(Debug, Clone)]
pub struct Skipped {
    /// The controller.
    pub kind: ControllerKind,
    /// Why, in plain words (one line).
    pub reason: String,
    /// Details that explain the reason, several lines (robust tube MPC: E's extent against
    /// every constraint), if any.
    pub report: Option<String>,
    /// Robust tube MPC: E and its tightening, when they could be computed.
    pub tube: Option<TubeEvidence>,
}

impl Skipped {
    /// The reason and, indented below it, the report.
    pub fn explained(&self) -> String {
        match &self.report {
            Some(r) => format!("{}\n{}", self.reason, r.trim_end()),
            None => self.reason.clone(),
        }
    }
}

/// The result of a study.
#[derive(Debug, Clone)]
pub struct Study {
    /// The designs of the controllers that ran.
    pub designs: Vec<Arc<TrackingDesign>>,
    /// Controllers that could not run (robust tube MPC when its tubes leave no room).
    pub skipped: Vec<Skipped>,
    /// All realizations.
    pub result: MonteCarloResult,
    /// Statistics per controller, in the order of `designs`.
    pub statistics: Vec<(String, ControllerStatistics)>,
}

/// The first step at which the plant's persistent disturbance is nonzero, if any.
pub fn persistent_switch_step(scenario: &Scenario) -> Option<usize> {
    let mut steps: Vec<usize> = scenario
        .plant
        .persistent
        .iter()
        .map(|e| e.from_step)
        .collect();
    steps.sort_unstable();
    steps.into_iter().find(|&k| {
        schedule_value(&scenario.plant.persistent, k)
            .map(|v| v.iter().any(|x| *x != 0.0))
            .unwrap_or(false)
    })
}

/// Whether a design error means "this controller's tightening leaves no room" (so the
/// controller is reported as not applicable instead of failing the whole study).
fn is_conservatism(e: &DesignError) -> bool {
    // A tube gain search that finds no gain is the same verdict as tubes that leave no room.
    matches!(
        e,
        DesignError::TighteningEmpties { .. }
            | DesignError::TubeDoesNotFit { .. }
            | DesignError::Rpi(crate::tightening::RpiError::NoRoom(_))
            | DesignError::Rpi(crate::tightening::RpiError::Unstable(_))
            | DesignError::Terminal(TerminalError::NoSteadyStateMargin { .. })
            | DesignError::Terminal(TerminalError::Empty)
    )
}

/// Whether the error is about robust tube MPC's own gain (`[controller.rtmpc] feedback`,
/// which no other controller uses): not stabilizing, or too large. Among other controllers it
/// is skipped with that reason, as when its tube does not fit.
fn is_own_gain_unfit(e: &DesignError) -> bool {
    const KEY: &str = "controller.rtmpc.feedback";
    match e {
        DesignError::FeedbackNotStabilizing { key, .. } => key == KEY,
        DesignError::Settings { key, .. } => key == KEY,
        _ => false,
    }
}

/// Designs the controllers. Robust tube MPC is skipped with a plain reason when its tubes
/// leave no room or its OCP is infeasible at x_0, unless it is the only one requested; any other
/// design failure is an error. A controller whose OCP is infeasible at x_0 is an error when it
/// was asked for by name (`explicit`), and skipped otherwise.
#[deprecated(
    since = "0.2.0",
    note = "use `Study::builder(scenario).controllers(kinds).design()` (explicit) or `.candidates(kinds).design()`"
)]
pub fn design_all(
    scenario: &Scenario,
    kinds: &[ControllerKind],
    explicit: bool,
) -> Result<(Vec<Arc<TrackingDesign>>, Vec<Skipped>), Error> {
    design_controllers(scenario, kinds, explicit, &|_, _| {})
}

/// [`design_all`], calling `done(kind, seconds since the start)` as each design finishes.
#[deprecated(
    since = "0.2.0",
    note = "use `Study::builder(scenario).controllers(kinds).observer(done).design()`"
)]
pub fn design_all_observed(
    scenario: &Scenario,
    kinds: &[ControllerKind],
    explicit: bool,
    done: &(dyn Fn(ControllerKind, f64) + Sync),
) -> Result<(Vec<Arc<TrackingDesign>>, Vec<Skipped>), Error> {
    design_controllers(scenario, kinds, explicit, done)
}

fn design_controllers(
    scenario: &Scenario,
    kinds: &[ControllerKind],
    explicit: bool,
    done: &(dyn Fn(ControllerKind, f64) + Sync),
) -> Result<(Vec<Arc<TrackingDesign>>, Vec<Skipped>), Error> {
    let mut designs = Vec::new();
    let mut skipped = Vec::new();
    // The designs are independent (but for shared scenario samples): compute them in
    // parallel, then handle them in order.
    let results: Vec<Result<TrackingDesign, DesignError>> =
        TrackingDesign::new_many_observed(&scenario.problem, kinds, done);
    for (&k, res) in kinds.iter().zip(results) {
        match res {
            Ok(d) => {
                if initially_feasible(&d, scenario)? {
                    designs.push(Arc::new(d));
                } else {
                    let reason = format!(
                        "the OCP of {} is infeasible at the initial state x0 = {}",
                        k.name(),
                        Nums(scenario.simulation.x0.as_slice())
                    );
                    if explicit {
                        return Err(ScenarioError::Invalid {
                            key: "simulation.x0".into(),
                            reason,
                        }
                        .into());
                    }
                    let tube = (k == ControllerKind::Rtmpc)
                        .then(|| tube_evidence(scenario))
                        .flatten();
                    skipped.push(Skipped {
                        kind: k,
                        reason,
                        report: tube.as_ref().map(|t| tube_extent_report(scenario, t)),
                        tube,
                    });
                }
            }
            Err(e)
                if k == ControllerKind::Rtmpc
                    && (is_conservatism(&e) || is_own_gain_unfit(&e))
                    && !(explicit && kinds.len() == 1) =>
            {
                // A failed gain search already states its best tube; E with that search
                // would fail again with the same words.
                let tube = (!matches!(e, DesignError::TubeDoesNotFit { .. }))
                    .then(|| tube_evidence(scenario))
                    .flatten();
                skipped.push(Skipped {
                    kind: k,
                    reason: format!("robust tube MPC is not applicable: {e}"),
                    report: tube.as_ref().map(|t| tube_extent_report(scenario, t)),
                    tube,
                });
            }
            Err(e)
                if matches!(e, DesignError::RecursionDoesNotFit { .. })
                    && e.is_not_applicable()
                    && !(explicit && kinds.len() == 1) =>
            {
                skipped.push(Skipped {
                    kind: k,
                    reason: format!("not applicable: {e}"),
                    report: None,
                    tube: None,
                });
            }
            Err(e) => return Err(e.into()),
        }
    }
    Ok((designs, skipped))
}

/// Designs the named controllers and runs the scenario's Monte Carlo study.
#[deprecated(
    since = "0.2.0",
    note = "use `Study::builder(scenario).controllers(kinds).run()`"
)]
pub fn run_study(
    scenario: &Scenario,
    names: &[String],
    progress: &(dyn Fn() + Sync),
) -> Result<Study, Error> {
    by_names(scenario, names)?.progress(progress).run()
}

/// [`run_study`] with a chosen QP backend.
#[deprecated(
    since = "0.2.0",
    note = "use `Study::builder(scenario).controllers(kinds).backend(backend).run()`"
)]
pub fn run_study_with(
    scenario: &Scenario,
    names: &[String],
    backend: QpBackend,
    progress: &(dyn Fn() + Sync),
) -> Result<Study, Error> {
    by_names(scenario, names)?
        .backend(backend)
        .progress(progress)
        .run()
}

/// A builder for the names of the deprecated entry points: empty names mean the scenario's
/// own list.
#[allow(deprecated)]
fn by_names<'a>(scenario: &'a Scenario, names: &[String]) -> Result<StudyBuilder<'a>, Error> {
    let b = Study::builder(scenario);
    Ok(if names.is_empty() {
        b
    } else {
        b.controllers(&parse_controllers(names)?)
    })
}

/// The statistics context of a scenario.
pub fn stats_context(scenario: &Scenario) -> Result<StatsContext, Error> {
    let pr = &scenario.problem;
    Ok(StatsContext {
        constraints: pr.constraints.clone(),
        q: pr.controller.q.clone(),
        r: pr.controller.r.clone(),
        target: crate::target::TargetCalculator::new(&pr.model, &pr.controller.r)
            .map_err(DesignError::from)?,
        tail_steps: OFFSET_TAIL_STEPS,
        mismatch: Some(MismatchMonitor::new(
            &scenario.plant,
            pr.model.a(),
            pr.model.b(),
            pr.d_set.clone(),
        )),
        noise: Some(NoiseMonitor::new(pr.w.set().clone())),
        region: match &scenario.d_source {
            crate::scenario::DeterministicSource::FromMismatch(b) => Some(RegionMonitor::new(
                b.state_region.clone(),
                b.input_region.clone(),
            )),
            _ => None,
        },
        output_scales: crate::sim::output_scales(pr.model.c(), pr.model.d(), &pr.constraints),
    })
}

/// [`run_study`] with a chosen QP backend and Monte Carlo options (kept realizations, shard).
#[deprecated(
    since = "0.2.0",
    note = "use `Study::builder(scenario).controllers(kinds).backend(..).keep(..).shard(..).run()`"
)]
pub fn run_study_opts(
    scenario: &Scenario,
    names: &[String],
    backend: QpBackend,
    options: &MonteCarloOptions,
    progress: &(dyn Fn() + Sync),
) -> Result<Study, Error> {
    by_names(scenario, names)?
        .backend(backend)
        .options(options.clone())
        .progress(progress)
        .run()
}

/// [`run_study_opts`], calling `designed(kind, seconds)` as each offline design finishes.
#[deprecated(
    since = "0.2.0",
    note = "use `Study::builder(scenario).controllers(kinds).observer(designed).run()`"
)]
pub fn run_study_observed(
    scenario: &Scenario,
    names: &[String],
    backend: QpBackend,
    options: &MonteCarloOptions,
    progress: &(dyn Fn() + Sync),
    designed: &(dyn Fn(ControllerKind, f64) + Sync),
) -> Result<Study, Error> {
    by_names(scenario, names)?
        .backend(backend)
        .options(options.clone())
        .progress(progress)
        .observer(designed)
        .run()
}

fn no_progress() {}
fn no_observer(_: ControllerKind, _: f64) {}

/// How a study runs ([`Study::builder`]): which controllers, the QP backend, what the Monte
/// Carlo study keeps, and who is told of its progress.
///
/// ```
/// use dsmpc::controller::ControllerKind;
/// use dsmpc::scenario::Scenario;
/// use dsmpc::study::Study;
///
/// let mut scenario = Scenario::default_dcdc()?;
/// scenario.simulation.runs = 4;
/// let study = Study::builder(&scenario)
///     .controllers(&[ControllerKind::Dsrmpc, ControllerKind::Smpc])
///     .run()?;
/// let (name, stats) = &study.statistics[0];
/// assert_eq!(name, "dsrmpc");
/// // The mean output offset at the last step (the paper's offset-free claim).
/// assert!(stats.mean_output_offset[0].abs() < 0.05);
/// # Ok::<(), dsmpc::Error>(())
/// ```
pub struct StudyBuilder<'a> {
    scenario: &'a Scenario,
    kinds: Option<Vec<ControllerKind>>,
    named: bool,
    backend: QpBackend,
    options: MonteCarloOptions,
    progress: &'a (dyn Fn() + Sync),
    designed: &'a (dyn Fn(ControllerKind, f64) + Sync),
}

impl Study {
    /// A study of `scenario` with its `runs`, `steps` and `seed` (which the caller may have
    /// overridden), its own controllers (`[simulation] controllers`), the default backend
    /// and [`MonteCarloOptions::default`].
    pub fn builder(scenario: &Scenario) -> StudyBuilder<'_> {
        StudyBuilder {
            scenario,
            kinds: None,
            named: false,
            backend: QpBackend::default(),
            options: MonteCarloOptions::default(),
            progress: &no_progress,
            designed: &no_observer,
        }
    }
}

impl<'a> StudyBuilder<'a> {
    /// The controllers asked for by name: one that cannot be run is an error
    /// ([`Error::NotRun`], unless [`Self::allow_skip`]), and so is a sole one whose design
    /// fails or whose OCP is infeasible at x_0.
    pub fn controllers(mut self, kinds: &[ControllerKind]) -> Self {
        self.kinds = Some(kinds.to_vec());
        self.named = true;
        self
    }

    /// Controllers to run where they apply, as the scenario's own list is: each one that
    /// cannot be run is skipped with its reason ([`Study::skipped`]).
    pub fn candidates(mut self, kinds: &[ControllerKind]) -> Self {
        self.kinds = Some(kinds.to_vec());
        self.named = false;
        self
    }

    /// The QP backend of every controller.
    pub fn backend(mut self, backend: QpBackend) -> Self {
        self.backend = backend;
        self
    }

    /// Realizations with index below `keep` are kept whole ([`MonteCarloOptions::keep`]).
    pub fn keep(mut self, keep: usize) -> Self {
        self.options.keep = keep;
        self
    }

    /// Runs only the realizations r with r mod `count` = `index` ([`MonteCarloOptions::shard`]);
    /// [`Self::run`] refuses a shard that does not split the study ([`Error::Shard`]).
    pub fn shard(mut self, index: usize, count: usize) -> Self {
        self.options.shard = Some((index, count));
        self
    }

    /// Stops the study when `flag` is set ([`Error::Interrupted`]).
    pub fn cancel(mut self, flag: CancelFlag) -> Self {
        self.options.cancel = Some(flag);
        self
    }

    /// Lets a study of controllers asked for by name leave out those that cannot be run.
    pub fn allow_skip(mut self, allow: bool) -> Self {
        self.options.allow_skip = allow;
        self
    }

    /// Every Monte Carlo option at once.
    pub fn options(mut self, options: MonteCarloOptions) -> Self {
        self.options = options;
        self
    }

    /// Called as each realization finishes (from the thread that ran it).
    pub fn progress(mut self, progress: &'a (dyn Fn() + Sync)) -> Self {
        self.progress = progress;
        self
    }

    /// Called as `designed(kind, seconds since the start)` as each offline design finishes.
    pub fn observer(mut self, designed: &'a (dyn Fn(ControllerKind, f64) + Sync)) -> Self {
        self.designed = designed;
        self
    }

    fn kinds(&self) -> Vec<ControllerKind> {
        self.kinds
            .clone()
            .unwrap_or_else(|| self.scenario.controllers.clone())
    }

    /// Only the offline designs: those that can run, and the skipped ones with their reasons.
    pub fn design(&self) -> Result<(Vec<Arc<TrackingDesign>>, Vec<Skipped>), Error> {
        design_controllers(self.scenario, &self.kinds(), self.named, self.designed)
    }

    /// Designs the controllers and runs the Monte Carlo study.
    pub fn run(self) -> Result<Study, Error> {
        let scenario = self.scenario;
        let (backend, options, progress) = (self.backend, &self.options, self.progress);
        if let Some((index, count)) = options.shard {
            check_shard(index, count, scenario.simulation.runs)?;
        }
        let (designs, skipped) = self.design()?;
        if self.named && !skipped.is_empty() && !options.allow_skip {
            return Err(Error::NotRun {
                controllers: skipped.iter().map(|s| s.kind.name().to_string()).collect(),
                reasons: skipped.iter().map(|s| s.reason.clone()).collect(),
            });
        }
        if designs.is_empty() {
            let why: Vec<String> = skipped
                .iter()
                .map(|s| format!("{}: {}", s.kind.name(), s.reason))
                .collect();
            return Err(ScenarioError::Invalid {
                key: "simulation.x0".into(),
                reason: format!("no controller can be run ({})", why.join("; ")),
            }
            .into());
        }
        let factories: Vec<ControllerFactory> =
            designs.iter().map(|d| factory(d, backend)).collect();
        let pr = &scenario.problem;
        let ctx = stats_context(scenario)?;
        let result = monte_carlo(
            &factories,
            &scenario.plant,
            pr.model.c(),
            pr.model.d(),
            scenario.plant.noise_or(&pr.w),
            &scenario.simulation,
            &ctx,
            options,
            progress,
        )?;
        if result.interrupted {
            return Err(Error::Interrupted {
                done: result.runs_done,
                total: result.runs_expected,
            });
        }
        let statistics = result
            .accumulators
            .iter()
            .map(|(name, acc)| (name.clone(), acc.finish()))
            .collect();
        Ok(Study {
            designs,
            skipped,
            result,
            statistics,
        })
    }
}

/// A setpoint of `simulation.reference` that no admissible steady state reaches: no (x̄, ū) with (A − I)x̄ + Bū = 0, x̄ in X and ū in U has the output C x̄ + D ū equal
/// to it. Tracking MPC then settles at the admissible steady state closest in its offset cost,
/// with an offset that is no fault of the controller; this says so before the study.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct UnreachableSetpoint {
    /// The entry of `simulation.reference`.
    pub entry: usize,
    /// The setpoint.
    pub value: Vec<f64>,
    /// Per output, the smallest output an admissible steady state reaches (each output on its
    /// own; −inf when unbounded).
    pub lower: Vec<f64>,
    /// Per output, the largest.
    pub upper: Vec<f64>,
}

impl std::fmt::Display for UnreachableSetpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "simulation.reference[{}].value = {} is not the output of any steady state inside the \
                constraints (the steady states' outputs reach {} .. {}, each output on its own): \
                the controllers settle at an admissible one, with an offset",
            self.entry,
            Nums(&self.value),
            Nums(&self.lower),
            Nums(&self.upper)
        )
    }
}

/// The setpoints of the scenario that no steady state inside the (untightened) constraints
/// reaches: an LP per setpoint over θ of the steady states M_θ θ (8), and per output its range.
/// The check uses the model without offsets; a persistent disturbance moves the steady states.
pub fn unreachable_setpoints(scenario: &Scenario) -> Result<Vec<UnreachableSetpoint>, Error> {
    use crate::sets::{solve_lp_eq, LpOutcome};
    let pr = &scenario.problem;
    let c = &pr.constraints;
    let target = crate::target::TargetCalculator::new(&pr.model, &pr.controller.r)
        .map_err(|e| Error::from(DesignError::from(e)))?;
    let (nt, dim) = (target.n_theta(), target.dim());
    // H M_x θ ≤ f, G M_u θ ≤ g.
    let (a, b) = target.steady_state_rows(&c.h, &c.f, &c.g, &c.g_rhs);
    let lp_err = |e| {
        Error::from(DesignError::Set {
            context: "the admissible steady states' outputs".into(),
            cause: e,
        })
    };
    let p = nt.nrows();
    let mut out = Vec::new();
    let mut range: Option<(Vec<f64>, Vec<f64>)> = None;
    for (i, e) in scenario.simulation.reference.iter().enumerate() {
        let s = DVector::from_column_slice(&e.value);
        let reachable = !matches!(
            solve_lp_eq(&DVector::zeros(dim), &a, &b, nt, &s).map_err(lp_err)?,
            LpOutcome::Infeasible
        );
        if reachable {
            continue;
        }
        if range.is_none() {
            // No steady state at all inside the constraints: the ranges say nothing (±∞).
            range = Some(
                target
                    .output_ranges(&a, &b)
                    .map_err(lp_err)?
                    .unwrap_or_else(|| (vec![f64::NEG_INFINITY; p], vec![f64::INFINITY; p])),
            );
        }
        let (lower, upper) = range.clone().unwrap_or_default();
        out.push(UnreachableSetpoint {
            entry: i,
            value: e.value.clone(),
            lower,
            upper,
        });
    }
    Ok(out)
}

/// Where identification takes the operating region D is derived over when it is not given
/// (`dsmpc identify --region`, Python `identify(region=...)`).
#[cfg_attr(feature = "cli", derive(clap::ValueEnum))]
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum RegionSource {
    /// The model scenario's `from_mismatch` region (states and inputs), the default of the
    /// command line and of Python: the region the scenario says D holds over. A scenario
    /// without one falls back to [`RegionSource::Data`].
    #[cfg_attr(
        feature = "cli",
        value(
            help = "The model scenario's `from_mismatch` region (when it has none: the data's box for the states, U's bounding box for the inputs)"
        )
    )]
    #[default]
    Scenario,
    /// The bounding box of the data for the states, U's bounding box for the inputs.
    #[cfg_attr(
        feature = "cli",
        value(help = "The bounding box of the data (U's bounding box for the inputs)")
    )]
    Data,
}

/// The operating region identification derives D over, and a sentence saying where it came
/// from (for the fragment's comments): `states` and `inputs` given (each with the words that
/// name its source) win; otherwise `source` decides; inputs without a region take U's bounding
/// box (D must bound the mismatch for every input the controller may apply; a scenario whose U
/// reaches beyond its region's inputs is refused at load); what is still missing comes from the
/// data's bounding box. `None` (the data's box for both) only when nothing else exists. One
/// rule for the command line and Python ( Python once used the data's box by default
/// and its D did not contain the true one).
///
/// # Errors
/// [`crate::identify::IdentifyError`] when the data cannot be identified (only needed when part
/// of the region comes from the data).
pub fn identification_region(
    scenario: &Scenario,
    source: RegionSource,
    states: Option<(crate::sets::BoxSet, String)>,
    inputs: Option<(crate::sets::BoxSet, String)>,
    data: &crate::sim::IdentificationData,
    settings: &crate::identify::IdentifySettings,
) -> Result<(Option<crate::identify::OperatingRegion>, String), crate::identify::IdentifyError> {
    use crate::identify::{identify, OperatingRegion};
    let from_scenario = match (&scenario.d_source, source) {
        (crate::scenario::DeterministicSource::FromMismatch(mb), RegionSource::Scenario) => {
            Some((mb.state_region.clone(), mb.input_region.clone()))
        }
        _ => None,
    };
    let named = "the model scenario's from_mismatch".to_string();
    let states = states.or_else(|| from_scenario.as_ref().map(|r| (r.0.clone(), named.clone())));
    let u_box = crate::sets::HPolytope::new(
        scenario.problem.constraints.g.clone(),
        scenario.problem.constraints.g_rhs.clone(),
    )
    .and_then(|p| p.bounding_box())
    .ok();
    let inputs = inputs
        .or_else(|| from_scenario.as_ref().map(|r| (r.1.clone(), named.clone())))
        .or_else(|| {
            u_box.map(|b| {
                (
                    b,
                    "the bounding box of the model scenario's U (every input the controller may apply)"
                        .to_string(),
                )
            })
        });
    match (states, inputs) {
        (None, None) => Ok((None, "the bounding box of the data".to_string())),
        (s, i) => {
            let model = &scenario.problem.model;
            let data_box = || identify(model.a(), model.b(), data, settings, None);
            let (sb, st) = match s {
                Some(v) => v,
                None => (
                    data_box()?.mismatch.state_region.clone(),
                    "the data's bounding box".to_string(),
                ),
            };
            let (ib, it) = match i {
                Some(v) => v,
                None => (
                    data_box()?.mismatch.input_region.clone(),
                    "the data's bounding box".to_string(),
                ),
            };
            Ok((
                Some(OperatingRegion {
                    states: sb,
                    inputs: ib,
                }),
                format!("states from {st}, inputs from {it}"),
            ))
        }
    }
}

/// A setpoint of the scenario's reference schedule that a designed controller cannot reach
/// after its tightening (outside [`TrackingDesign::admissible_setpoints`]): the loop settles at
/// the closest admissible steady state, with an offset, although every step may be "optimal".
#[derive(Debug, Clone, PartialEq)]
pub struct UntrackableSetpoint {
    /// The controller's name.
    pub controller: String,
    /// The schedule entry (`simulation.reference[entry]`), the first such one.
    pub entry: usize,
    /// Its value.
    pub value: Vec<f64>,
    /// The admissible range per output, lower ends.
    pub lower: Vec<f64>,
    /// Upper ends.
    pub upper: Vec<f64>,
}

impl std::fmt::Display for UntrackableSetpoint {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} cannot reach simulation.reference[{}].value = {} after its tightening: its admissible steady-state outputs are {} .. {}; it settles at the closest admissible one, with an offset",
            self.controller,
            self.entry,
            Nums(&self.value),
            Nums(&self.lower),
            Nums(&self.upper)
        )
    }
}

/// For each design, the first entry of the scenario's reference schedule it cannot reach after
/// its tightening ( an unreachable setpoint was silent, every step "optimal").
pub fn untrackable_setpoints(
    scenario: &Scenario,
    designs: &[Arc<TrackingDesign>],
) -> Vec<UntrackableSetpoint> {
    let mut out = Vec::new();
    for d in designs {
        let a = &d.admissible_setpoints;
        if let Some((entry, e)) = scenario
            .simulation
            .reference
            .iter()
            .enumerate()
            .find(|(_, e)| !a.contains(&e.value))
        {
            out.push(UntrackableSetpoint {
                controller: d.name.clone(),
                entry,
                value: e.value.clone(),
                lower: a.lower.clone(),
                upper: a.upper.clone(),
            });
        }
    }
    out
}
