//! The offline design of the tracking MPC shared by every controller: the OCP (17) with per-step constraint
//! back-offs (η_i, μ_i), an artificial steady state θ̃ with the offset cost of (16), a terminal
//! set for tracking (Section 4.3), optionally a free nominal initial state (tube MPC) and a
//! first-step constraint (stochastic MPC), and the setpoint shift (20) with an estimator.
//! The controllers differ only in how the back-offs and options are chosen (see
//! `dsrmpc.rs`, `rtmpc.rs`, `smpc.rs`, `nominal.rs`).

use std::time::Instant;

use nalgebra::{DMatrix, DVector};
use serde::Serialize;

use super::admissible::{admissible_setpoints, AdmissibleSetpoints};
use super::certificate::{certificate_constraints, first_step_constraints, recursion_context};
use super::family::{ControllerFamily, Specification};
use super::guarantee::Guarantee;
use super::kind::ControllerKind;
use super::spec::{InitialSet, TrackingSpec, GENERATOR_RIDGE};
use super::spec_check::{check_feedback, check_spec, check_tightened};
use crate::design::{
    feedback_design, offset_matrix, DesignError, FeedbackDesign, OffsetCorrection, Problem,
    Recursion,
};
use crate::display::Num;
use crate::estimator::{
    Estimator, EstimatorSettings, FilterEstimator, KalmanEstimator, NoEstimator,
};
use crate::qp::{Affine, CondensedQp};
use crate::sets::MinkowskiSum;
use crate::target::TargetCalculator;
use crate::terminal::{terminal_set, TerminalInput, TerminalSet, TerminalTail};
use crate::tightening::{step_supports, tube_rows_of, RecursiveTubes, RpiSet, Tubes};

/// Wall-clock seconds of the parts of an offline design (printed by `dsmpc design`).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct DesignTimings {
    /// K, P (DARE and Lyapunov).
    pub feedback: f64,
    /// The tubes η_i, μ_i (DS-RMPC, SMPC) or the RPI set E and its tightening (robust tube
    /// MPC).
    pub tightening: f64,
    /// The nonemptiness checks of the tightened sets.
    pub checks: f64,
    /// N* by the Gilbert–Tan LPs.
    pub terminal_n_star: f64,
    /// The emptiness check and redundancy removal of the terminal set.
    pub terminal_reduction: f64,
    /// Condensing the OCP into the QP, and the offset correction.
    pub qp: f64,
    /// The whole design.
    pub total: f64,
    /// The scenario samples shared with another design of the same problem
    /// ([`TrackingDesign::new_many`]: DS-RMPC and stochastic MPC), drawn once before both and
    /// not included in `tightening` or `total`; 0 when not shared.
    pub shared_samples: f64,
    /// The LPs this design solved (its own, whatever else runs in the process). Not a time:
    /// reported beside the timings (`lp` in the design JSON), not among them.
    #[serde(skip)]
    pub lp: crate::sets::LpStatistics,
}

/// The certificate plan of DS-RMPC's first-step constraint ([`Recursion::FirstStep`],
/// Section 4.5): a second plan (c'_0, …, c'_{N−1}, θ̃') in the decision vector that certifies
/// the first step's recursive feasibility. Its terminal set and its place in y come together.
#[derive(Debug, Clone, Serialize)]
pub struct Certificate {
    /// The terminal set of the certificate plan: that of the recursive tubes.
    pub terminal: TerminalSet,
    /// Offset in y of the certificate plan (c'_0, …, c'_{N−1}, θ̃').
    pub offset: usize,
}

/// Everything a tracking MPC computes offline.
///
/// ```
/// use dsmpc::controller::{ControllerKind, TrackingDesign};
/// use dsmpc::scenario::Scenario;
///
/// let problem = Scenario::default_dcdc()?.problem;
/// let d = TrackingDesign::new(&problem, ControllerKind::Dsrmpc)?;
/// assert_eq!(d.name, "dsrmpc");
/// // The plan's back-off of the row x1 ≤ 2 at i = 1 is η_1 (Proposition 2), and the QP's
/// // variables are (c_0, …, c_4, θ̃): five inputs and the one parameter of the steady state.
/// let tubes = d.tubes.as_ref().expect("DS-RMPC has tubes");
/// assert_eq!(d.state_backoff[1][0], tubes.eta[1][0]);
/// assert_eq!((d.horizon, d.c_offset, d.qp.n_variables()), (5, 0, 6));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Debug, Clone, Serialize)]
pub struct TrackingDesign {
    /// Which built-in controller, `None` for a user's [`super::ControllerFamily`]
    /// ([`super::ControllerFamily::builtin`]).
    pub kind: Option<ControllerKind>,
    /// The controller's short name ([`super::ControllerFamily::name`]; for a built-in,
    /// [`ControllerKind::name`]): its key in every output.
    pub name: String,
    /// The controller's readable label ([`super::ControllerFamily::label`]).
    pub label: String,
    /// K, Φ, P, ρ(Φ).
    pub feedback: FeedbackDesign,
    /// The probabilistic tubes (DS-RMPC, SMPC).
    pub tubes: Option<Tubes>,
    /// The RPI set E (robust tube MPC).
    pub rpi: Option<RpiSet>,
    /// State back-offs used for i = 0..=N + N̂.
    pub state_backoff: Vec<DVector<f64>>,
    /// Input back-offs used for i = 0..=N + N̂.
    pub input_backoff: Vec<DVector<f64>>,
    /// Bound of the state back-offs beyond.
    pub state_bar: DVector<f64>,
    /// Bound of the input back-offs beyond.
    pub input_bar: DVector<f64>,
    /// Z_f^e over (z_N, θ̃).
    pub terminal: TerminalSet,
    /// The setpoints this design can reach: per output, the smallest and largest output N_θ θ
    /// of an admissible artificial steady state, H M_x θ ≤ λ(f − η̄), G M_u θ ≤ λ(g − μ̄) (the
    /// terminal set's steady-state rows, after tightening). A setpoint outside is tracked to
    /// the closest admissible one, with an offset (Limón et al. 2008).
    pub admissible_setpoints: AdmissibleSetpoints,
    /// The condensed OCP; y = (\[z_0 or ξ,\] c_0, …, c_{N−1}, θ̃), p = (x_k, θ_k).
    pub qp: CondensedQp,
    /// T of (16).
    pub offset_weight: DMatrix<f64>,
    /// The gain F of the unconstrained OCP, u = F x + F_θ θ (for the offset correction).
    pub unconstrained_gain: DMatrix<f64>,
    /// G_off of the setpoint shift s = s_des − G_off d̂ (20) (zero without estimation).
    pub offset_gain: DMatrix<f64>,
    /// N.
    pub horizon: usize,
    /// Offset of c_0 in y: n when z_0 is a decision variable, s·n when the generator weights
    /// of E replace it ([`InitialSet`]), else 0.
    pub c_offset: usize,
    /// The plan's nominal initial state z_0 as an affine map of (y, p), for the controllers
    /// whose z_0 is free within x_k ⊖ E (robust tube MPC); `None` when z_0 = x_k.
    pub nominal_start: Option<Affine>,
    /// Whether the one-candidate check ([`TrackingSpec::first_step`](super::TrackingSpec::first_step)) is imposed.
    pub first_step: bool,
    /// DS-RMPC's recursion (`None` for the other controllers).
    pub recursion: Option<Recursion>,
    /// The recursive tubes (Section 4.5), when the recursion uses them.
    pub recursive_tubes: Option<RecursiveTubes>,
    /// The certificate plan of the first-step constraint ([`Recursion::FirstStep`]).
    pub certificate: Option<Certificate>,
    /// Where the design's time went.
    pub timings: DesignTimings,
    /// What the controller promises ([`Specification::guarantees`]); read through
    /// [`TrackingDesign::guarantees`].
    pub(super) guarantees: Vec<Guarantee>,
    #[serde(skip)]
    pub(super) target: TargetCalculator,
    #[serde(skip)]
    pub(super) problem: Problem,
    #[serde(skip)]
    pub(super) estimator_proto: Estimator,
}

impl TrackingDesign {
    /// The offline design of the controller `kind` for `problem`.
    pub fn new(problem: &Problem, kind: ControllerKind) -> Result<Self, DesignError> {
        Self::from_family(problem, &kind)
    }

    /// The designs of several controllers for one problem, in parallel, in the order of
    /// `kinds`. DS-RMPC and stochastic MPC share their scenario samples (the quantiles η_i^w
    /// do not depend on D), which are drawn once, before both; each result equals that of
    /// [`TrackingDesign::new`].
    pub fn new_many(problem: &Problem, kinds: &[ControllerKind]) -> Vec<Result<Self, DesignError>> {
        Self::new_many_observed(problem, kinds, &|_, _| {})
    }

    /// [`TrackingDesign::new_many`], calling `done(kind, seconds)` as each design finishes (from
    /// the thread that made it), e.g. for progress output.
    pub fn new_many_observed(
        problem: &Problem,
        kinds: &[ControllerKind],
        done: &(dyn Fn(ControllerKind, f64) + Sync),
    ) -> Vec<Result<Self, DesignError>> {
        use rayon::prelude::*;
        // Before the shared samples, which use the problem's shapes.
        if let Err(e) = problem.validate() {
            return kinds.iter().map(|_| Err(e.clone().into())).collect();
        }
        let tubes_of = |k: &ControllerKind| k.is_dsrmpc() || *k == ControllerKind::Smpc;
        let started = Instant::now();
        // Errors here are left to the designs themselves, which report them in context.
        let shared = if kinds.iter().filter(|k| tubes_of(k)).count() >= 2 {
            feedback_design(problem)
                .ok()
                .and_then(|fb| super::dsrmpc::shared_quantiles(problem, &fb).ok().flatten())
        } else {
            None
        };
        let shared_seconds = started.elapsed().as_secs_f64();
        kinds
            .par_iter()
            .map(|&k| {
                let s = if tubes_of(&k) { shared.as_ref() } else { None };
                let res = Self::new_shared(problem, k, s);
                done(k, started.elapsed().as_secs_f64());
                let mut d = res?;
                if s.is_some() {
                    d.timings.shared_samples = shared_seconds;
                }
                Ok(d)
            })
            .collect()
    }

    fn new_shared(
        problem: &Problem,
        kind: ControllerKind,
        shared: Option<&crate::tightening::ScenarioQuantiles>,
    ) -> Result<Self, DesignError> {
        Self::design_with(problem, &kind, &|fb| {
            kind.specify_shared(problem, fb, shared)
        })
    }

    /// The design of `family` whose specification `specify` makes for the feedback: the path
    /// of every design, built-in ([`TrackingDesign::new`]) or not
    /// ([`TrackingDesign::from_family`]).
    pub(crate) fn design_with(
        problem: &Problem,
        family: &dyn ControllerFamily,
        specify: &dyn Fn(&FeedbackDesign) -> Result<Specification, DesignError>,
    ) -> Result<Self, DesignError> {
        // A problem built or changed field by field gets its errors here rather than a panic
        // inside a set computation.
        problem.validate()?;
        let started = Instant::now();
        let (design, lp) = crate::sets::metered(|| {
            let fb = family.feedback(problem)?;
            check_feedback(problem, family.name(), &fb)?;
            let feedback = started.elapsed().as_secs_f64();
            let specification = specify(&fb)?;
            let tightening = started.elapsed().as_secs_f64() - feedback;
            let mut design = Self::from_spec(problem, family, fb, specification)?;
            design.timings.feedback = feedback;
            design.timings.tightening = tightening;
            Ok::<_, DesignError>(design)
        });
        let mut design = design?;
        design.timings.lp = lp;
        design.timings.total = started.elapsed().as_secs_f64();
        Ok(design)
    }

    /// Builds the design of `family` from a specification made beforehand for the feedback
    /// `fb` (e.g. by [`ControllerFamily::specify`]): the terminal set for tracking, the
    /// condensed OCP (17), the offset gain of the setpoint shift (20) and the estimator of the
    /// settings when `specification.tracking.estimate_disturbance`. The specification and the
    /// feedback are checked against the problem first (lengths, finiteness); every tightened
    /// set must keep a point ([`DesignError::TighteningEmpties`] otherwise).
    pub fn from_spec(
        problem: &Problem,
        family: &dyn ControllerFamily,
        fb: FeedbackDesign,
        specification: Specification,
    ) -> Result<Self, DesignError> {
        let Specification {
            tracking: spec,
            tubes,
            rpi,
            guarantees,
        } = specification;
        let name = family.name();
        problem.validate()?;
        check_feedback(problem, name, &fb)?;
        check_spec(problem, name, &spec, tubes.as_ref(), rpi.as_ref())?;
        let kind = family.builtin();
        let s = &problem.controller;
        let model = &problem.model;
        let n_horizon = s.horizon;
        let target = TargetCalculator::new(model, &s.r)?;
        let started = Instant::now();
        check_tightened(problem, name, &spec, tubes.as_ref())?;
        let checks = started.elapsed().as_secs_f64();
        // Δ = D ⊕ W (or W alone for stochastic MPC's recursion).
        let delta = super::dsrmpc::delta_set(
            problem,
            spec.recursion
                .as_ref()
                .is_some_and(|(_, r)| r.ignores_mismatch),
        )?;
        let (terminal, certificate_terminal) =
            terminal_sets(problem, name, &fb, &target, &spec, &delta)?;
        let after_terminal = started.elapsed().as_secs_f64();
        let t_weight = match &s.offset_weight {
            Some(t) => t.clone(),
            None => &fb.p * 100.0,
        };
        let CondensedOcp {
            qp,
            nominal_start,
            c_offset: nz0,
            certificate_offset,
        } = condense(
            problem,
            &fb,
            &target,
            &spec,
            (&terminal, certificate_terminal.as_ref()),
            &delta,
            &t_weight,
        )?;

        let (unconstrained_gain, offset_gain, estimator_proto) =
            offset_correction(problem, &fb, &qp, nz0, spec.estimate_disturbance)?;
        // DS-RMPC names its recursion also when plain; a user's family by its specification.
        let recursion = match kind {
            Some(k) => k.recursion(problem.controller.dsrmpc_recursion),
            None => spec.recursion.as_ref().map(|(r, _)| *r),
        };
        let admissible_setpoints =
            admissible_setpoints(problem, &target, &spec.state_bar, &spec.input_bar)?;
        Ok(Self {
            kind,
            name: name.to_string(),
            label: family.label().to_string(),
            feedback: fb,
            tubes,
            rpi,
            state_backoff: spec.state_backoff,
            input_backoff: spec.input_backoff,
            state_bar: spec.state_bar,
            input_bar: spec.input_bar,
            qp,
            offset_weight: t_weight,
            unconstrained_gain,
            offset_gain,
            horizon: n_horizon,
            c_offset: nz0,
            nominal_start,
            first_step: spec.first_step,
            recursion,
            recursive_tubes: spec.recursion.map(|(_, r)| r),
            certificate: certificate_offset
                .zip(certificate_terminal)
                .map(|(offset, terminal)| Certificate { terminal, offset }),
            timings: DesignTimings {
                checks,
                terminal_n_star: terminal.n_star_seconds,
                terminal_reduction: terminal.reduction_seconds,
                qp: started.elapsed().as_secs_f64() - after_terminal,
                total: started.elapsed().as_secs_f64(),
                ..DesignTimings::default()
            },
            admissible_setpoints,
            terminal,
            target,
            guarantees,
            problem: problem.clone(),
            estimator_proto,
        })
    }

    /// The target calculator (8).
    pub fn target(&self) -> &TargetCalculator {
        &self.target
    }

    /// The problem this design was made for.
    pub fn problem(&self) -> &Problem {
        &self.problem
    }

    /// What the controller promises about the closed loop, as its family declared it
    /// ([`Specification::guarantees`]): what `verify` tests.
    pub fn guarantees(&self) -> &[Guarantee] {
        &self.guarantees
    }

    /// A fresh estimator for one closed loop.
    pub fn estimator(&self) -> Estimator {
        self.estimator_proto.clone()
    }
}

/// The setpoint shift (20) of a design: the gain F of the unconstrained OCP
/// (u = F x + F_θ θ), G_off of s = s_des − G_off d̂ for the settings' offset correction, and
/// the estimator of d̂ (zero and none when the specification does not estimate d).
fn offset_correction(
    problem: &Problem,
    fb: &FeedbackDesign,
    qp: &CondensedQp,
    nz0: usize,
    estimate: bool,
) -> Result<(DMatrix<f64>, DMatrix<f64>, Estimator), DesignError> {
    let model = &problem.model;
    let (n, m) = (model.n_states(), model.n_inputs());
    let umap = qp
        .unconstrained_map()
        .ok_or_else(|| DesignError::Settings {
            key: "controller".into(),
            reason: "the OCP Hessian is singular (check R > 0 and T > 0)".into(),
        })?;
    // u = K(x − z_0) + v_0 = K x + c_0 also when z_0 is free, so F = K + ∂c_0/∂x.
    let mut unconstrained_gain = fb.k.clone();
    unconstrained_gain += umap.view((nz0, 0), (m, n));
    let offset_gain = if estimate {
        match problem.controller.offset_correction {
            OffsetCorrection::ClosedLoop => offset_matrix(model, &unconstrained_gain)?,
            OffsetCorrection::Lqr => offset_matrix(model, &fb.k)?,
        }
    } else {
        DMatrix::zeros(model.n_outputs(), n)
    };
    let estimator = if estimate {
        build_estimator(problem)?
    } else {
        Estimator::None(NoEstimator::new(n))
    };
    Ok((unconstrained_gain, offset_gain, estimator))
}

/// The weight of ½ρ‖(c', θ̃')‖² on the certificate plan of [`Recursion::FirstStep`], relative
/// to the largest diagonal entry of the plan's Hessian block. The certificate does not enter
/// the cost (16); the ridge keeps the Hessian positive definite and picks the smallest
/// certificate. It never affects feasibility, and changes the plan only when a certificate row
/// binds, by a cost fraction of order ρ.
pub const CERTIFICATE_RIDGE: f64 = 1e-6;

/// Builds the estimator chosen in the settings.
pub(super) fn build_estimator(problem: &Problem) -> Result<Estimator, DesignError> {
    let model = &problem.model;
    Ok(match &problem.controller.estimator {
        EstimatorSettings::Kalman {
            disturbance_variance,
            measurement_variance,
        } => {
            let n = model.n_states();
            // The defaults are scaled to W's extent per state (see `default_kalman_variances`).
            let half: Vec<f64> = match problem.w.set().bounding_box() {
                Ok(bb) => (0..n)
                    .map(|i| 0.5 * (bb.upper()[i] - bb.lower()[i]))
                    .collect(),
                Err(_) => vec![f64::NAN; n],
            };
            let (dd, md) = crate::estimator::default_kalman_variances(&half);
            let dv = disturbance_variance.map_or(dd, |v| vec![v; n]);
            let mv = measurement_variance.map_or(md, |v| vec![v; n]);
            let largest = |v: &[f64]| v.iter().copied().fold(0.0f64, f64::max);
            Estimator::Kalman(
                KalmanEstimator::new_diagonal(
                    model.a(),
                    model.b(),
                    problem.w.second_moment(),
                    &dv,
                    &mv,
                )
                .map_err(|e| DesignError::Linalg {
                    context: format!(
                        "controller.estimator: Kalman gains of the estimator (21) for \
                                disturbance_variance = {} and measurement_variance = {} (largest \
                                per state{}) against E[ww'] (largest entry {})",
                        Num(largest(&dv)),
                        Num(largest(&mv)),
                        if disturbance_variance.is_none() || measurement_variance.is_none() {
                            "; omitted ones scaled to W's half-widths"
                        } else {
                            ""
                        },
                        Num(problem.w.second_moment().amax())
                    ),
                    cause: e,
                })?,
            )
        }
        EstimatorSettings::Filter { lambda } => {
            Estimator::Filter(FilterEstimator::new(model.a(), model.b(), *lambda))
        }
        EstimatorSettings::None => Estimator::None(NoEstimator::new(model.n_states())),
    })
}

impl TrackingDesign {
    /// The offline design of a controller family for `problem`: its feedback, its
    /// specification, then the terminal set, the condensed OCP (17) and the estimator of the
    /// settings (when the specification estimates d). Built-in and user families take the same
    /// path ([`TrackingDesign::new`] calls this with a [`ControllerKind`]).
    pub fn from_family(
        problem: &Problem,
        family: &dyn ControllerFamily,
    ) -> Result<Self, DesignError> {
        Self::design_with(problem, family, &|fb| family.specify(problem, fb))
    }
}

/// The terminal sets for tracking (Section 4.3) of a specification: Z_f^e for its back-offs
/// (with the recursive tubes' tail under [`Recursion::Recursive`]) and, under
/// [`Recursion::FirstStep`], the certificate plan's for the recursive tubes.
fn terminal_sets(
    problem: &Problem,
    name: &str,
    fb: &FeedbackDesign,
    target: &TargetCalculator,
    spec: &TrackingSpec,
    delta: &MinkowskiSum<'_>,
) -> Result<(TerminalSet, Option<TerminalSet>), DesignError> {
    let s = &problem.controller;
    let c = &problem.constraints;
    let n_horizon = s.horizon;
    let n_hat = s.terminal.terminal_horizon;
    // The supports of one step of Δ along the rows of the tail steps L + t (the recursive
    // tubes' growth beyond the exact steps).
    let l_steps = n_horizon + n_hat;
    let rows_l = tube_rows_of(&c.h, &c.g, &fb.k) * fb.phi.pow(l_steps as u32);
    let rec = spec.recursion.as_ref().map(|(_, r)| r);
    let next = |phi_t: &DMatrix<f64>,
                ex: &DVector<f64>,
                eu: &DVector<f64>|
     -> Result<(DVector<f64>, DVector<f64>), crate::sets::SetError> {
        let (sx, su) = step_supports(delta, &(&rows_l * phi_t), c.h.nrows())?;
        // Only called through `tail`, which exists only with recursive tubes.
        Ok(match rec {
            Some(r) => r.tail_next(ex, eu, &sx, &su),
            None => (ex.clone(), eu.clone()),
        })
    };
    let tail = rec.map(|r| TerminalTail {
        start_x: &r.eta[l_steps],
        start_u: &r.mu[l_steps],
        next: &next,
    });
    // Z_f^e for back-offs `state`, `input` (index i = 0..=L), bounds and tail.
    let terminal_for = |state: &[DVector<f64>],
                        input: &[DVector<f64>],
                        bar: (&DVector<f64>, &DVector<f64>),
                        tail: Option<TerminalTail<'_>>|
     -> Result<TerminalSet, crate::terminal::TerminalError> {
        let em: Vec<DVector<f64>> = (0..n_hat).map(|j| state[n_horizon + j].clone()).collect();
        let um: Vec<DVector<f64>> = (0..n_hat).map(|j| input[n_horizon + j].clone()).collect();
        terminal_set(
            &TerminalInput {
                phi: &fb.phi,
                k: &fb.k,
                h: &c.h,
                f: &c.f,
                g: &c.g,
                g_rhs: &c.g_rhs,
                region_rows: c.region_rows,
                mx: target.mx(),
                mu: target.mu(),
                eta_mode2: &em,
                mu_mode2: &um,
                eta_bar: bar.0,
                mu_bar: bar.1,
                tail,
            },
            &s.terminal,
        )
    };
    let terminal = terminal_for(
        &spec.state_backoff,
        &spec.input_backoff,
        (&spec.state_bar, &spec.input_bar),
        match &spec.recursion {
            Some((Recursion::Recursive, _)) => tail,
            _ => None,
        },
    )
    .map_err(|e| recursion_context(name, spec, Recursion::Recursive, e.into()))?;
    let certificate_terminal = match &spec.recursion {
        Some((Recursion::FirstStep, r)) => Some(
            terminal_for(&r.eta, &r.mu, (&r.eta_bar, &r.mu_bar), tail)
                .map_err(|e| recursion_context(name, spec, Recursion::FirstStep, e.into()))?,
        ),
        _ => None,
    };
    Ok((terminal, certificate_terminal))
}

/// The plan's nominal initial state z_0 as an affine map of (y, p): x_k, or a decision
/// variable of tube MPC with its constraint x_k − z_0 ∈ E pushed onto `constraints` (in
/// half-space form, or through the generator weights ξ in the first `nz0` entries of y).
fn initial_plan_state(
    initial_set: Option<&InitialSet>,
    x: &Affine,
    nz0: usize,
    constraints: &mut Vec<(Affine, DVector<f64>)>,
) -> Affine {
    let (n, ny, np) = (x.y.nrows(), x.y.ncols(), x.p.ncols());
    match initial_set {
        Some(InitialSet::Halfspaces { h, rhs }) => {
            let z0 = Affine::y_block(0, n, ny, np);
            constraints.push((x.sub(&z0).premul(h), rhs.clone()));
            z0
        }
        Some(InitialSet::Generators {
            matrix,
            block_a,
            block_b,
        }) => {
            for i in 0..nz0 / n {
                constraints.push((
                    Affine::y_block(i * n, n, ny, np).premul(block_a),
                    block_b.clone(),
                ));
            }
            let mut z0 = x.clone();
            z0.y.columns_mut(0, nz0).copy_from(&(-matrix));
            z0
        }
        None => x.clone(),
    }
}

/// The ridges that keep the Hessian positive definite where the cost (16) does not reach:
/// the certificate plan's variables from `certificate_offset` on ([`CERTIFICATE_RIDGE`]) and
/// the generator weights in the first `nz0` entries ([`GENERATOR_RIDGE`]), each relative to
/// the largest diagonal entry of the block it is scaled by.
fn add_ridges(
    qp: &mut CondensedQp,
    initial_set: Option<&InitialSet>,
    nz0: usize,
    certificate_offset: Option<usize>,
) {
    let ny = qp.hessian.nrows();
    if let Some(off) = certificate_offset {
        let top = (nz0..off).map(|j| qp.hessian[(j, j)]).fold(0.0, f64::max);
        let ridge = CERTIFICATE_RIDGE * top.max(f64::MIN_POSITIVE);
        for j in off..ny {
            qp.hessian[(j, j)] += ridge;
        }
    }
    if let Some(InitialSet::Generators { .. }) = initial_set {
        let top = (0..nz0).map(|j| qp.hessian[(j, j)]).fold(0.0, f64::max);
        let ridge = GENERATOR_RIDGE * top.max(f64::MIN_POSITIVE);
        for j in 0..nz0 {
            qp.hessian[(j, j)] += ridge;
        }
    }
}

/// The condensed OCP (17) of a specification, and where its blocks sit in y.
struct CondensedOcp {
    qp: CondensedQp,
    nominal_start: Option<Affine>,
    c_offset: usize,
    certificate_offset: Option<usize>,
}

/// Condenses the OCP (17) over y = (\[z_0 or ξ,\] c_0, …, c_{N−1}, θ̃\[, certificate\]) and
/// p = (x_k, θ_k): the stage and offset costs (16), the tightened rows of every step, the
/// terminal set, the first-step rows and the certificate's, and the ridges of the generator
/// weights and of the certificate.
fn condense(
    problem: &Problem,
    fb: &FeedbackDesign,
    target: &TargetCalculator,
    spec: &TrackingSpec,
    (terminal, certificate_terminal): (&TerminalSet, Option<&TerminalSet>),
    delta: &MinkowskiSum<'_>,
    t_weight: &DMatrix<f64>,
) -> Result<CondensedOcp, DesignError> {
    let s = &problem.controller;
    let model = &problem.model;
    let c = &problem.constraints;
    let (n, m) = (model.n_states(), model.n_inputs());
    let n_horizon = s.horizon;
    let nt = target.dim();
    // Condensed OCP (17).
    let nz0 = spec.initial_set.as_ref().map_or(0, |s0| s0.n_variables(n));
    let plan_vars = nz0 + n_horizon * m + nt;
    let certificate_offset = certificate_terminal.as_ref().map(|_| plan_vars);
    let ny = plan_vars + certificate_offset.map_or(0, |_| n_horizon * m + nt);
    let np = n + nt;
    let x = Affine::p_block(0, n, ny, np);
    let theta = Affine::p_block(n, nt, ny, np);
    let theta_t = Affine::y_block(nz0 + n_horizon * m, nt, ny, np);
    let x_t = theta_t.premul(target.mx());
    let u_t = theta_t.premul(target.mu());
    let x_bar = theta.premul(target.mx());
    let mut residuals = Vec::new();
    let mut constraints = Vec::new();
    let mut z = initial_plan_state(spec.initial_set.as_ref(), &x, nz0, &mut constraints);
    let nominal_start = spec.initial_set.as_ref().map(|_| z.clone());
    let mut zs = vec![z.clone()];
    let mut vs = Vec::new();
    for i in 0..n_horizon {
        let ci = Affine::y_block(nz0 + i * m, m, ny, np);
        let v = z.premul(&fb.k).add(&ci);
        residuals.push((z.sub(&x_t), s.q.clone()));
        residuals.push((v.sub(&u_t), s.r.clone()));
        if i >= 1 {
            constraints.push((z.premul(&c.h), &c.f - &spec.state_backoff[i]));
        }
        constraints.push((v.premul(&c.g), &c.g_rhs - &spec.input_backoff[i]));
        vs.push(v);
        z = z.premul(&fb.phi).add(&ci.premul(model.b()));
        zs.push(z.clone());
    }
    residuals.push((z.sub(&x_t), fb.p.clone()));
    residuals.push((x_bar.sub(&x_t), t_weight.clone()));
    let zt = Affine::vstack(&[z.clone(), theta_t.clone()], ny, np);
    constraints.push((zt.premul(&terminal.a), terminal.b.clone()));
    if spec.first_step {
        first_step_constraints(
            problem,
            fb,
            target,
            spec,
            terminal,
            (&zs, &vs, &x_t, &u_t, &theta_t),
            &mut constraints,
        )?;
    }
    if let (Some(off), Some(ct), Some((_, r))) =
        (certificate_offset, &certificate_terminal, &spec.recursion)
    {
        certificate_constraints(
            problem,
            fb,
            target,
            r,
            ct,
            delta,
            (&zs[1], off, ny, np),
            &mut constraints,
        )?;
    }
    let mut qp = CondensedQp::build(&residuals, &constraints, ny, np);
    add_ridges(&mut qp, spec.initial_set.as_ref(), nz0, certificate_offset);
    Ok(CondensedOcp {
        qp,
        nominal_start,
        c_offset: nz0,
        certificate_offset,
    })
}
